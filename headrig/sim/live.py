"""``headrig run --sim SCENE``: every device of the rig replaced by its twin behind the real transport, fed
live by the scene simulator, while the scripted wearer acts in real time.

:func:`start_sim` loads the scene, scripts the wearer (``mode``, default ``all``: every mode the scene has
something for, each started by its remote button) on the host clock from now, and registers one twin per
device:

* each URG: a :class:`~headrig.drivers.urg.twin.UrgTwin` (``urgtwin://NAME``) answering SCIP on its own
  drifting 24-bit clock, whose range source casts the scene's beams at the true time of each scan;
* the IMU: an :class:`~headrig.drivers.imu.twin.ImuTwin` (``imutwin://NAME``, Xsens or Witmotion as the
  device's ``protocol`` option says) sampling the IMU model at each sample's acquisition time;
* the remote: a :class:`~headrig.drivers.remote.twin.RemoteTwin` (``evtwin://NAME``) with the wearer's
  presses queued at their times;
* the stereo head: the scene renderer as ``twin://NAME`` (its exact calibration is published);
* a depth camera: the scene's depth model as ``twin://NAME`` on a ``depth`` device.

It returns the rig with every device's URL pointing at its twin (URG ``alternate_urls`` cleared, so a real
sensor on the machine is never opened by mistake; the stereo size and rate set to the rendered ones) and a
:class:`SimController`, whose :meth:`~SimController.stop` unregisters the twins. The daemon then runs the
real drivers, bus, recorder, mode manager and modelers unchanged.

``SCENE`` may end in ``#MODE`` (``recordings/office.toml#door``) to script one mode instead of ``all``.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np

from headrig.clock import monotonic_ns, now_ns
from headrig.config import DeviceConfig, RigConfig
from headrig.drivers.imu.twin import ImuTwin, TwinFaults
from headrig.errors import ConfigError

log = logging.getLogger(__name__)

#: the rendered stereo sizes and their rates (see headrig.sim.camera)
_RESOLUTION_OF_SIZE = {(320, 240): "qvga", (640, 480): "vga"}


def _split_scene(scene: str | Path) -> tuple[Path, str | None]:
    text = str(scene)
    if "#" in text:
        path, _, mode = text.rpartition("#")
        return Path(path), mode or None
    return Path(text), None


def rig_resolution(rig: RigConfig, default: str = "vga") -> str:
    """The rendered resolution a rig's stereo device asks for (``default`` when its options name no size;
    the stereo driver's own default is 640x480)."""
    stereo = next((d for d in rig.devices if d.enabled and d.kind == "stereo"), None)
    if stereo is None or ("width" not in stereo.options and "height" not in stereo.options):
        return default
    size = (int(stereo.options.get("width", 640)), int(stereo.options.get("height", 480)))
    if size not in _RESOLUTION_OF_SIZE:
        raise ConfigError(f"{rig.source or 'rig'}: device {stereo.name!r}: the simulator renders 320x240 or "
                          f"640x480, found {size[0]}x{size[1]}")
    return _RESOLUTION_OF_SIZE[size]


class SimController:
    """The running simulation: the twins it registered, the session clock, and a thread that logs what the
    wearer is doing. :meth:`stop` unregisters the twins (call it after the daemon stopped)."""

    def __init__(self, sim: Any, unregister: list[Any]) -> None:
        self.sim = sim
        self._unregister = unregister
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._narrate, name="sim-wearer", daemon=True)
        self._thread.start()

    @property
    def t0_ns(self) -> int:
        return int(self.sim.t0_ns)

    @property
    def elapsed_s(self) -> float:
        return (now_ns() - self.t0_ns) / 1e9

    @property
    def finished(self) -> bool:
        """The wearer's script is over (the wearer now stands still)."""
        return self.elapsed_s >= self.sim.duration_s

    def segment(self) -> Any:
        """The mode segment the wearer is in now (None between segments)."""
        return self.sim.session.segment_at(self.elapsed_s)

    def _narrate(self) -> None:
        segments = list(self.sim.session.segments)
        for seg in segments:
            if self._stop.wait(max(0.0, seg.start_s - self.elapsed_s)):
                return
            log.info("simulated wearer: %s #%d (%.0f s)", seg.mode, seg.target, seg.end_s - seg.start_s)
        if not self._stop.wait(max(0.0, self.sim.duration_s - self.elapsed_s)):
            log.info("simulated wearer: script finished after %.0f s; standing still", self.sim.duration_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for undo in self._unregister:
            undo()
        self._unregister.clear()


def start_sim(scene_path: str | Path, rig: RigConfig, mode: str | None = None, seed: int | None = None
              ) -> tuple[RigConfig, SimController]:
    """Register a twin for every device of ``rig`` fed by the scene's simulation, starting now; returns the
    rig pointing at the twins and the controller (see the module docstring)."""
    from headrig.drivers.depth import twin as depth_twin
    from headrig.drivers.imu.twin import register_twin as register_imu
    from headrig.drivers.imu.twin import unregister_twin as unregister_imu
    from headrig.drivers.remote.twin import RemoteTwin
    from headrig.drivers.remote.twin import register_twin as register_remote
    from headrig.drivers.remote.twin import unregister_twin as unregister_remote
    from headrig.drivers.stereo import twin as stereo_twin
    from headrig.drivers.urg.twin import UrgTwin
    from headrig.drivers.urg.twin import register_twin as register_urg
    from headrig.drivers.urg.twin import unregister_twin as unregister_urg
    from headrig.sim.devices import remote_keys
    from headrig.sim.rig import sim_rig_from_config
    from headrig.sim.scene import load_scene
    from headrig.sim.simulation import Simulation, check_mode

    path, path_mode = _split_scene(scene_path)
    mode = mode or path_mode or "all"
    scene = load_scene(path)
    check_mode(scene, mode)
    sim_rig = sim_rig_from_config(rig)
    # the wearer's clock starts now; the devices open in the first second, while the wearer stands still
    t0 = now_ns()
    mono0 = monotonic_ns()
    sim = Simulation(scene, mode, sim_rig, resolution=rig_resolution(rig), seed=seed, t0_ns=t0)
    rng = np.random.default_rng([sim.seed, 0x11FE])
    undo: list[Any] = []
    try:
        devices: list[DeviceConfig] = []
        for i, dev in enumerate(rig.devices):
            if not dev.enabled:
                devices.append(dev)
                continue
            name = dev.name
            if dev.kind == "urg":
                laser = scene.sensors.laser
                twin = UrgTwin(sim.sources.lasers[name], serial=str(dev.options.get("serial") or f"H{i + 1:07d}"),
                               drift_ppm=float(rng.normal(0.0, laser.clock_drift_sigma_ppm)),
                               counter_start_ms=int(rng.integers(0, 1 << 24)), seed=int(rng.integers(1 << 31)),
                               record=False)
                url = register_urg(name, twin)
                undo.append(lambda name=name: unregister_urg(name))
                devices.append(dataclasses.replace(dev, url=url, options={**dev.options, "alternate_urls": []}))
            elif dev.kind == "imu":
                source = sim.sources.imu
                assert source is not None
                protocol = str(dev.options.get("protocol", "xsens"))
                if protocol not in ("xsens", "witmotion"):
                    raise ConfigError(f"device {name!r}: the simulator's IMU twin speaks xsens or witmotion, "
                                      f"found protocol {protocol!r}")
                imu = LiveImuTwin(protocol, sim.imu_rate_hz, source, mono0,
                                  float(rng.normal(0.0, scene.sensors.imu.clock_drift_sigma_ppm)))
                url = register_imu(name, imu)
                undo.append(lambda name=name: unregister_imu(name))
                devices.append(dataclasses.replace(dev, url=url, options={**dev.options, "rate_hz": sim.imu_rate_hz}))
            elif dev.kind == "remote":
                keys = remote_keys(dict(rig.modes.buttons)) or ("KEY_ENTER",)
                remote = RemoteTwin(keys=keys, layout="32" if str(dev.options.get("layout", "64")) == "32" else "64")
                for t_ns, key, value in sim.sources.remote_events(t0, t0 + round(sim.duration_s * 1e9) + 1):
                    remote.push(mono0 + (t_ns - t0), key, value)
                url = register_remote(name, remote)
                undo.append(lambda name=name: unregister_remote(name))
                devices.append(dataclasses.replace(dev, url=url, options={**dev.options, "keys": list(keys)}))
            elif dev.kind == "stereo":
                renderer = sim.sources.stereo
                assert renderer is not None
                stereo_twin.register_twin(name, renderer)
                undo.append(lambda name=name: stereo_twin.unregister_twin(name))
                w, h = renderer.intr.width, renderer.intr.height
                options = {**dev.options, "width": w, "height": h, "fps": renderer.fps, "calibration": "",
                           "calibration_right": "", "realtime": True, "layout": "side_by_side",
                           "drop_probability": scene.sensors.camera.drop_per_1000 / 1000.0}
                devices.append(dataclasses.replace(dev, url=f"twin://{name}", options=options))
            elif dev.kind == "depth":
                source_d = sim.sources.depth
                if source_d is None:
                    from headrig.sim.camera import DepthRenderer
                    from headrig.sim.simulation import _rng

                    assert sim.rig.depth is not None
                    source_d = DepthRenderer(sim.world, sim.session.trajectory, sim.session.state_at, sim.rig.depth.mount,
                                             scene.sensors.depth, _rng(sim.seed, "depth"), t0)
                url = depth_twin.register_twin(name, source_d)
                undo.append(lambda name=name: depth_twin.unregister_twin(name))
                model = scene.sensors.depth
                devices.append(dataclasses.replace(dev, url=url, options={
                    **dev.options, "width": model.width, "height": model.height, "fps": model.rate_hz,
                    "hfov_deg": model.hfov_deg}))
            else:
                raise ConfigError(f"device {name!r}: the simulator has no twin for device kind {dev.kind!r}")
    except BaseException:
        for unregister in undo:
            unregister()
        raise
    log.info("simulating %s (%s, %.0f s of script) with %d device twins", path, mode, sim.duration_s, len(undo))
    return dataclasses.replace(rig, devices=tuple(devices)), SimController(sim, undo)


class LiveImuTwin(ImuTwin):
    """An IMU twin whose samples are the IMU model's at their acquisition times: the instant the twin's
    pacing makes each sample due, on the monotonic clock that read ``mono0_ns`` at the session's start."""

    def __init__(self, protocol: str, rate_hz: float, imu_source: Any, mono0_ns: int, drift_ppm: float = 0.0) -> None:
        super().__init__(protocol, rate_hz, source=self._sample, faults=TwinFaults(clock_drift_ppm=drift_ppm))
        self._imu_source = imu_source
        self._mono0_ns = mono0_ns
        self._acquired_mono = mono0_ns

    def sample_bytes(self, index: int) -> bytes:
        self._acquired_mono = self.due_mono_ns(index)
        return super().sample_bytes(index)

    def _sample(self, _device_time_ns: int) -> Any:
        return self._imu_source.sample((self._acquired_mono - self._mono0_ns) / 1e9)


__all__ = ["LiveImuTwin", "SimController", "start_sim"]
