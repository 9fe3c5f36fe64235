"""A simulated session: the scene, the scripted wearer, every sensor source, the ground truth and the
recording's message stream.

>>> sim = Simulation.from_files("recordings/office.toml", mode="door", resolution="qvga", seed=3)
>>> sim.sources.lasers["horizontal"](t_ns)     # raw URG values, steps 0..768   (UrgTwin range_source)
>>> sim.sources.imu(t_ns)                      # (accel_mps2, gyro_radps, mag_uT) (IMU twin sample_source)
>>> sim.sources.stereo(t_ns)                   # (left_rgb, right_rgb)            (stereo twin frame_source)
>>> sim.sources.remote_events(t0_ns, t1_ns)    # [(t_ns, key_name, value)]         (remote twin)
>>> sim.ground_truth()                         # the JSON written as MCAP metadata headrig.ground_truth
>>> sim.device_streams()                       # each device's twin + driver host in virtual time
>>> for env in sim.envelopes(): ...            # bus Envelopes in log-time order (what a recording holds)

The recording is made of the devices' own output: each source feeds its device twin, whose bytes go through
the driver's decoder and clock model (:mod:`headrig.sim.devices`), so it holds what the live drivers would
publish, ``/raw/<device>`` bytes included. Times are on the simulated host clock: the session starts at
``t0_ns`` (fixed, so a seed reproduces a log byte for byte); ``start_s`` starts the recording later in the
session. Device clocks drift against the host's like real crystals.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headrig.bus import Envelope
from headrig.config import DeviceConfig
from headrig.errors import ConfigError
from headrig.messages import DIAG_OK, Diagnostics, DiagnosticStatus, PoseStamped
from headrig.sim import laser as urg
from headrig.sim.behaviour import Session, build_session
from headrig.sim.camera import DepthRenderer, StereoRenderer
from headrig.sim.groundtruth import ground_truth
from headrig.sim.imu import ImuSource
from headrig.sim.rig import SimRig, load_sim_rig, matrix_to_quat_xyzw
from headrig.sim.scene import Scene, load_scene
from headrig.sim.world import World

#: 2024-01-01T00:00:00Z: the simulated session's start on the host clock
DEFAULT_T0_NS = 1_704_067_200_000_000_000
GROUND_TRUTH_RATE_HZ = 100.0


def _rng(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, *name.encode()])


@dataclass
class Sources:
    """The sensor models shaped as the device twins' source callables."""

    lasers: dict[str, urg.UrgRangeSource]
    imu: ImuSource | None
    stereo: StereoRenderer | None
    depth: DepthRenderer | None
    session: Session
    t0_ns: int
    rig: SimRig

    def remote_events(self, t_from_ns: int, t_to_ns: int) -> list[tuple[int, str, int]]:
        """Key events (time, Linux key name, value 1 = down / 0 = up) with ``t_from <= t < t_to``."""
        out = []
        for p in self.session.presses:
            t = self.t0_ns + round(p.t_s * 1e9)
            if t_from_ns <= t < t_to_ns:
                out.append((t, p.key, p.value))
        return out


class Simulation:
    """One simulated session of a scene in a mode (see the module docstring)."""

    def __init__(self, scene: Scene, mode: str, rig: SimRig | None = None, target: int | None = None,
                 resolution: str = "qvga", seed: int | None = None, duration_s: float | None = None,
                 t0_ns: int = DEFAULT_T0_NS, world: World | None = None, start_s: float = 0.0,
                 depth_resolution: str | None = None) -> None:
        if depth_resolution is not None:
            # the depth camera in another of its modes (a Kinect streams 640x480 or 320x240 at 30 Hz)
            from headrig.sim.camera import RESOLUTIONS

            if depth_resolution not in RESOLUTIONS:
                raise ConfigError(f"depth resolution must be one of {', '.join(RESOLUTIONS)}, found "
                                  f"{depth_resolution!r}")
            w, h = RESOLUTIONS[depth_resolution]
            scene = dataclasses.replace(scene, sensors=dataclasses.replace(
                scene.sensors, depth=dataclasses.replace(scene.sensors.depth, width=w, height=h)))
        self.scene = scene
        self.rig = rig or load_sim_rig()
        self.mode = mode
        self.target = target
        self.resolution = resolution
        self.seed = scene.seed if seed is None else seed
        self.t0_ns = t0_ns
        self.world = world or World(scene)
        self.session = build_session(scene, self.world, self.rig, mode, target, duration_s, self.seed)
        if not 0.0 <= start_s < self.session.duration_s:
            raise ConfigError(f"the recording must start inside the session (0 .. {self.session.duration_s:.1f} s), "
                              f"found start {start_s} s")
        #: the recording covers [start_s, duration_s] of the session (the devices come up at start_s)
        self.start_s = float(start_s)
        self.sources = self._make_sources()

    @classmethod
    def from_files(cls, scene_path: str | Path, mode: str, rig_path: str | Path | None = None,
                   **kwargs: Any) -> Simulation:
        return cls(load_scene(scene_path), mode, load_sim_rig(rig_path), **kwargs)

    @property
    def duration_s(self) -> float:
        return self.session.duration_s

    @property
    def imu_rate_hz(self) -> float:
        """The IMU's output rate: the rig's ``rate_hz`` option when it sets one, else the scene's."""
        if self.rig.imu is not None and "rate_hz" in self.rig.imu.config.options:
            return float(self.rig.imu.config.options["rate_hz"])
        return float(self.scene.sensors.imu.rate_hz)

    def _imu_config(self) -> DeviceConfig:
        assert self.rig.imu is not None
        cfg = self.rig.imu.config
        return dataclasses.replace(cfg, options={**cfg.options, "rate_hz": self.imu_rate_hz})

    def _make_sources(self) -> Sources:
        s, rig, ses = self.scene, self.rig, self.session
        lasers = {
            dev.config.name: urg.UrgRangeSource(self.world, ses.trajectory, ses.state_at, dev.mount, s.sensors.laser,
                                                _rng(self.seed, f"laser:{dev.config.name}"), self.t0_ns)
            for dev in rig.lasers
        }
        imu = None
        if rig.imu is not None:
            # the rate the driver asks of the device wins over the scene's (the noise per sample follows it)
            model = dataclasses.replace(s.sensors.imu, rate_hz=self.imu_rate_hz)
            imu = ImuSource(ses.trajectory, rig.imu.mount, model, s.magnetic, _rng(self.seed, "imu"), self.t0_ns)
        stereo = None
        if rig.stereo is not None:
            stereo = StereoRenderer(self.world, ses.trajectory, ses.state_at, rig.stereo.mount, s.sensors.camera,
                                    self.resolution, _rng(self.seed, "stereo"), self.t0_ns)
        depth = None
        if rig.depth is not None and any(seg.mode in s.sensors.depth.enabled_modes for seg in ses.segments):
            depth = DepthRenderer(self.world, ses.trajectory, ses.state_at, rig.depth.mount, s.sensors.depth,
                                  _rng(self.seed, "depth"), self.t0_ns)
        return Sources(lasers, imu, stereo, depth, ses, self.t0_ns, rig)

    # ------------------------------------------------------------------ ground truth

    def ground_truth(self) -> dict[str, Any]:
        return ground_truth(self)

    def head_pose_world(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """Head position (m) and orientation (xyzw) in ``world`` at a session time."""
        rot, pos = self.session.trajectory.pose(t_s)
        w = self.scene.scene_to_world([float(v) for v in pos])
        return (w[0] / 1000.0, w[1] / 1000.0, w[2] / 1000.0), matrix_to_quat_xyzw(rot)

    # ------------------------------------------------------------------ the recording

    def _ns(self, t_s: float) -> int:
        return self.t0_ns + round(t_s * 1e9)

    @property
    def t_end_ns(self) -> int:
        return self._ns(self.duration_s)

    @property
    def t_start_ns(self) -> int:
        """Where the recording starts on the host clock (``t0_ns`` unless ``start_s`` is set)."""
        return self._ns(self.start_s)

    def device_streams(self) -> list[Any]:
        """One virtual-time device (a :mod:`headrig.sim.devices` object) per rig device, in rig order."""
        from headrig.sim import devices as sd

        s, rig = self.scene, self.rig
        timing = s.sensors.timing
        t0, t1 = self.t_start_ns, self.t_end_ns
        out: list[Any] = []
        order = 2
        for i, dev in enumerate(rig.lasers):
            out.append(sd.SimUrg(dev.config, self.sources.lasers[dev.config.name], s.sensors.laser, timing,
                                 _rng(self.seed, f"urg-twin:{dev.config.name}"), t0, t1, f"H{i + 1:07d}", order))
            order += 2
        if rig.imu is not None and self.sources.imu is not None:
            out.append(sd.SimImu(self._imu_config(), self.sources.imu.sample, s.sensors.imu, timing,
                                 _rng(self.seed, "imu-twin"), self.t0_ns, t0, t1, order))
            order += 2
        if rig.remote is not None:
            presses = self.sources.remote_events(t0, t1 + 1)
            out.append(sd.SimRemote(rig.remote.config, presses, sd.remote_keys(dict(rig.modes.buttons)), rig.modes,
                                    timing, _rng(self.seed, "remote-timing"), self.mono_offset_ns, order,
                                    rig.source or "rig"))
            order += 2
        if rig.stereo is not None and self.sources.stereo is not None:
            out.append(sd.SimStereo(rig.stereo.config, self.sources.stereo, s.sensors.camera, timing,
                                    _rng(self.seed, "stereo-timing"), t0, t1, self.mono_offset_ns, order))
            order += 2
        if rig.depth is not None and self.sources.depth is not None:
            windows = [(max(self._ns(seg.start_s), t0), self._ns(seg.end_s)) for seg in self.session.segments
                       if seg.mode in s.sensors.depth.enabled_modes and self._ns(seg.end_s) > t0]
            out.append(sd.SimDepth(rig.depth.config, self.sources.depth, s.sensors.depth,
                                   _rng(self.seed, "depth-timing"), windows, self.mono_offset_ns, order))
        return out

    @property
    def mono_offset_ns(self) -> int:
        """Host UNIX time minus the host's monotonic clock (the machine booted an hour before the session)."""
        return self.t0_ns - 3600 * 10**9

    def static_messages(self, devices: list[Any]) -> list[tuple[str, Any]]:
        """What the daemon latches at start: ``/tf_static`` from the rig's extrinsics, then each device's own."""
        from headrig.daemon import static_transforms

        out: list[tuple[str, Any]] = [("/tf_static", static_transforms(self.rig.config, self.t_start_ns))]
        for dev in devices:
            static = getattr(dev, "static_messages", None)
            if static is not None:
                out += static(self.t_start_ns)
        return out

    def _ground_truth_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        from scipy.spatial.transform import Rotation

        n = int(self.duration_s * GROUND_TRUTH_RATE_HZ) + 1
        for k0 in range(math.ceil(self.start_s * GROUND_TRUTH_RATE_HZ), n, 200):
            ks = np.arange(k0, min(k0 + 200, n))
            times = ks / GROUND_TRUTH_RATE_HZ
            poses = self.session.trajectory.evaluate(times)
            quats = Rotation.from_matrix(poses.rot).as_quat()
            quats[quats[:, 3] < 0] *= -1
            offset = np.asarray(self.scene.scene_to_world((0.0, 0.0, 0.0)), float)
            pos_m = (poses.pos_mm + offset) / 1000.0
            for i, t in enumerate(times):
                stamp = self._ns(float(t))
                yield (stamp, 0, "/ground_truth/pose", PoseStamped(
                    stamp, "world", (float(pos_m[i, 0]), float(pos_m[i, 1]), float(pos_m[i, 2])),
                    (float(quats[i, 0]), float(quats[i, 1]), float(quats[i, 2]), float(quats[i, 3]))))

    def _diagnostics_stream(self, devices: list[Any]) -> Iterator[tuple[int, int, str, Any]]:
        period = max(0.05, self.rig.config.diagnostics_period_s)
        for k in range(int(self.start_s / period) + 1, int(self.duration_s / period) + 1):
            stamp = self._ns(k * period)
            statuses = [DiagnosticStatus(f"headrig/device/{dev.config.name}", DIAG_OK, "streaming",
                                         dev.config.name, (("kind", dev.config.kind), ("url", dev.config.url),
                                                           ("simulated", "true")))
                        for dev in self.rig.devices]
            yield (stamp, 1, "/diagnostics", Diagnostics(stamp, tuple(statuses)))

    def envelopes(self) -> Iterator[Envelope]:
        """Every message of the recording as bus envelopes, in log-time order."""
        devices = self.device_streams()
        for topic, message in self.static_messages(devices):
            yield Envelope(topic, message, self.t_start_ns)
        streams = [self._ground_truth_stream(), self._diagnostics_stream(devices)]
        streams += [dev.stream() for dev in devices]
        for log_time, _order, topic, msg in heapq.merge(*streams, key=lambda e: (e[0], e[1])):
            yield Envelope(topic, msg, log_time)

    def write(self, path: str | Path, image_format: str = "raw", progress: Any = None) -> Path:
        """Record the session to ``path`` through the spine's MCAP writer (with the ground truth)."""
        import json

        from headrig.recorder import write_log

        gt = self.ground_truth()
        metadata = {"headrig.ground_truth": {"json": json.dumps(gt, sort_keys=True)},
                    "headrig.simulation": {"scene": self.scene.name, "mode": self.mode, "seed": str(self.seed),
                                           "resolution": self.resolution,
                                           "duration_s": f"{self.duration_s:.3f}",
                                           "start_s": f"{self.start_s:.3f}"}}

        def stream() -> Iterator[Envelope]:
            for env in self.envelopes():
                if progress is not None:
                    progress((env.log_time_ns - self.t_start_ns) / 1e9, self.duration_s - self.start_s)
                yield env

        return write_log(path, stream(), metadata=metadata, image_format=image_format)


def check_mode(scene: Scene, mode: str) -> None:
    from headrig.sim.behaviour import MODES

    if mode not in MODES:
        raise ConfigError(f"unknown mode {mode!r} (known: {', '.join(MODES)})")


__all__ = ["DEFAULT_T0_NS", "Simulation", "Sources", "check_mode"]
