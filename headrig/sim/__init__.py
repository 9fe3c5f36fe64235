"""The simulated rig: scene files, sensor models on the devices' specifications, the scripted wearer,
ground truth, the devices' twins behind the real decoders, and ``headrig simulate`` / ``headrig run --sim``
(:mod:`headrig.sim.live`) / ``headrig demo`` / ``headrig bench sim``.

Public API (see docs/sim.md):

* :func:`headrig.sim.scene.load_scene` — a scene TOML into frozen dataclasses;
* :class:`headrig.sim.simulation.Simulation` — one session: ``.sources`` (the twins' source callables:
  ``lasers[name](t_ns)``, ``imu(t_ns)``, ``stereo(t_ns)``, ``depth(t_ns)``, ``remote_events(t0, t1)``),
  ``.ground_truth()``, ``.device_streams()`` (:mod:`headrig.sim.devices`), ``.envelopes()`` (the
  recording's messages in log-time order) and ``.write(path)``;
* :func:`headrig.sim.live.start_sim` — twins for every device of a rig, fed live (``headrig run --sim``);
* :func:`headrig.sim.groundtruth.models_for` — the true model values of one mode in a ground-truth dict.

This module stays light (no numpy/OpenCV at import) so the CLI's help is fast.
"""

#: what the wearer can be scripted to do
MODES = ("room", "door", "table", "chair", "furniture", "box", "cylinder", "articulated", "walk", "all")
