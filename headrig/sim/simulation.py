"""A simulated session: the scene, the scripted wearer, every sensor source, the ground truth and the
recording's message stream.

>>> sim = Simulation.from_files("recordings/office.toml", mode="door", resolution="qvga", seed=3)
>>> sim.sources.lasers["horizontal"](t_ns)     # raw URG values, steps 0..768   (UrgTwin range_source)
>>> sim.sources.imu(t_ns)                      # (accel_mps2, gyro_radps, mag_uT) (IMU twin sample_source)
>>> sim.sources.stereo(t_ns)                   # (left_rgb, right_rgb)            (stereo twin frame_source)
>>> sim.sources.remote_events(t0_ns, t1_ns)    # [(t_ns, key_name, value)]         (remote twin)
>>> sim.ground_truth()                         # the JSON written as MCAP metadata headrig.ground_truth
>>> for env in sim.envelopes(): ...            # bus Envelopes in log-time order (what a recording holds)

Times are on the simulated host clock: the session starts at ``t0_ns`` (fixed, so a seed reproduces a log
byte for byte). Device clocks drift against it like real crystals.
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
from headrig.errors import ConfigError
from headrig.messages import (
    DIAG_OK,
    CameraInfo,
    DepthImage,
    Diagnostics,
    DiagnosticStatus,
    ImuSample,
    LaserScan,
    MagneticField,
    ModeChange,
    PoseStamped,
    RemoteEvent,
    StereoFramePair,
)
from headrig.sim import laser as urg
from headrig.sim.behaviour import Session, build_session
from headrig.sim.camera import DepthRenderer, StereoRenderer
from headrig.sim.groundtruth import ground_truth
from headrig.sim.imu import ImuSource
from headrig.sim.rig import KEY_CODES, SimRig, load_sim_rig, matrix_to_quat_xyzw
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
                 t0_ns: int = DEFAULT_T0_NS, world: World | None = None) -> None:
        self.scene = scene
        self.rig = rig or load_sim_rig()
        self.mode = mode
        self.target = target
        self.resolution = resolution
        self.seed = scene.seed if seed is None else seed
        self.t0_ns = t0_ns
        self.world = world or World(scene)
        self.session = build_session(scene, self.world, self.rig, mode, target, duration_s, self.seed)
        self.sources = self._make_sources()

    @classmethod
    def from_files(cls, scene_path: str | Path, mode: str, rig_path: str | Path | None = None,
                   **kwargs: Any) -> Simulation:
        return cls(load_scene(scene_path), mode, load_sim_rig(rig_path), **kwargs)

    @property
    def duration_s(self) -> float:
        return self.session.duration_s

    def _make_sources(self) -> Sources:
        s, rig, ses = self.scene, self.rig, self.session
        lasers = {
            dev.config.name: urg.UrgRangeSource(self.world, ses.trajectory, ses.state_at, dev.mount, s.sensors.laser,
                                                _rng(self.seed, f"laser:{dev.config.name}"), self.t0_ns)
            for dev in rig.lasers
        }
        imu = None
        if rig.imu is not None:
            imu = ImuSource(ses.trajectory, rig.imu.mount, s.sensors.imu, s.magnetic, _rng(self.seed, "imu"),
                            self.t0_ns)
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
        w = self.scene.scene_to_world(pos)
        return (w[0] / 1000.0, w[1] / 1000.0, w[2] / 1000.0), matrix_to_quat_xyzw(rot)

    # ------------------------------------------------------------------ the recording

    def _ns(self, t_s: float) -> int:
        return self.t0_ns + round(t_s * 1e9)

    def _latency(self, rng: np.random.Generator, mean_ms: float, jitter_ms: float) -> int:
        # transport latency is never below a floor; its tail is one-sided (a gamma-ish spread)
        extra = abs(rng.normal(0.0, jitter_ms))
        return round(max(mean_ms - jitter_ms, 0.2) * 1e6 + extra * 1e6)

    def _laser_stream(self, name: str) -> Iterator[tuple[int, int, str, Any]]:
        src = self.sources.lasers[name]
        dev = next(d for d in self.rig.lasers if d.config.name == name)
        topic = self.rig.laser_topic(dev)
        m = self.scene.sensors.laser
        rng = _rng(self.seed, f"laser-timing:{name}")
        drift = rng.normal(0.0, m.clock_drift_sigma_ppm) * 1e-6
        phase = float(rng.uniform(0.0, urg.SCAN_PERIOD_S))
        counter0 = int(rng.integers(0, 1 << 23))
        period = urg.SCAN_PERIOD_S * (1.0 + drift)
        timing = self.scene.sensors.timing
        n = int((self.duration_s - phase - urg.SCAN_PERIOD_S) / period) + 1
        first = urg.FIRST_MEASURABLE
        last = urg.LAST_MEASURABLE
        angles = urg.step_angles_rad()
        last_arrival = 0
        for k in range(max(n, 0)):
            t_step0 = phase + k * period
            raw = src.scan(t_step0)
            values = raw[first:last + 1]
            ranges = urg.raw_to_ranges(values)
            codes = np.where(values < 20, values, 0).astype(np.uint16)
            stamp = self._ns(t_step0)
            done = t_step0 + (urg.LAST_STEP + 1) * urg.STEP_TIME_S
            arrival = max(self._ns(done) + self._latency(rng, timing.laser_latency_ms, timing.laser_jitter_ms),
                          last_arrival + 1)
            last_arrival = arrival
            device_ms = (counter0 + int(t_step0 * 1000.0 * (1.0 + drift))) % (1 << 24)
            scan = LaserScan(
                stamp_ns=stamp, frame_id=dev.config.frame_id, angle_min_rad=float(angles[first]),
                angle_increment_rad=2 * math.pi / urg.STEPS_PER_REV, ranges_mm=ranges,
                range_min_mm=m.range_min_mm, range_max_mm=m.range_max_mm, time_increment_s=urg.STEP_TIME_S,
                scan_time_s=urg.SCAN_PERIOD_S, seq=k, device_time_ms=device_ms, error_codes=codes)
            yield (arrival, 1, topic, scan)

    def _imu_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        src = self.sources.imu
        if src is None or self.rig.imu is None:
            return
        m = self.scene.sensors.imu
        rng = _rng(self.seed, "imu-timing")
        drift = rng.normal(0.0, m.clock_drift_sigma_ppm) * 1e-6
        dt = (1.0 / m.rate_hz) * (1.0 + drift)
        timing = self.scene.sensors.timing
        frame = self.rig.imu.config.frame_id
        noise = src.noise_summary()
        acov = tuple(float(x) for x in (np.eye(3) * noise["accel_white_mps2"] ** 2).ravel())
        gcov = tuple(float(x) for x in (np.eye(3) * noise["gyro_white_radps"] ** 2).ravel())
        mcov = tuple(float(x) for x in (np.eye(3) * noise["mag_noise_uT"] ** 2).ravel())
        n = int(self.duration_s / dt)
        last = 0
        for k in range(n):
            t = k * dt
            accel, gyro, mag = src.sample(t)
            stamp = self._ns(t)
            arrival = max(stamp + self._latency(rng, timing.imu_latency_ms, timing.imu_jitter_ms), last + 1)
            last = arrival
            dev_ns = round(k * (1e9 / m.rate_hz))
            yield (arrival, 2, "/imu/data", ImuSample(
                stamp, frame, tuple(map(float, accel)), tuple(map(float, gyro)), seq=k,  # type: ignore[arg-type]
                device_time_ns=dev_ns, accel_covariance=acov, gyro_covariance=gcov))
            yield (arrival, 3, "/imu/mag", MagneticField(stamp, frame, tuple(map(float, mag)), seq=k,  # type: ignore[arg-type]
                                                         device_time_ns=dev_ns, covariance=mcov))

    def _stereo_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        st = self.sources.stereo
        if st is None or self.rig.stereo is None:
            return
        m = self.scene.sensors.camera
        rng = _rng(self.seed, "stereo-timing")
        timing = self.scene.sensors.timing
        left_info, right_info = st.camera_infos()
        left_frame = self.rig.stereo.config.frame_id
        period = 1.0 / st.fps
        n = int((self.duration_s - period / 2) / period)
        dropped = 0
        last = 0
        for k in range(max(n, 0)):
            t = period / 2 + k * period
            if k > 0 and rng.random() < m.drop_per_1000 / 1000.0:
                dropped += 1
                continue
            left, right = st.render(t)
            stamp = self._ns(t)
            arrival = max(stamp + self._latency(rng, timing.camera_latency_ms, timing.camera_jitter_ms), last + 1)
            last = arrival
            yield (arrival, 4, "/stereo/left/camera_info", CameraInfo(stamp, left_frame, **left_info))
            yield (arrival, 5, "/stereo/right/camera_info", CameraInfo(stamp, "camera_right", **right_info))
            yield (arrival, 6, "/stereo", StereoFramePair(stamp, left, right, "rgb8", seq=k,
                                                          device_time_ns=round(t * 1e9),
                                                          left_frame_id=left_frame, right_frame_id="camera_right",
                                                          dropped_before=dropped))
            dropped = 0

    def _depth_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        dr = self.sources.depth
        if dr is None or self.rig.depth is None:
            return
        m = self.scene.sensors.depth
        info = dr.camera_info()
        frame = self.rig.depth.config.frame_id
        rng = _rng(self.seed, "depth-timing")
        period = 1.0 / m.rate_hz
        seq = 0
        last = 0
        for seg in self.session.segments:
            if seg.mode not in m.enabled_modes:
                continue
            k0 = math.ceil(seg.start_s / period)
            k1 = int(seg.end_s / period)
            for k in range(k0, k1 + 1):
                t = k * period
                depth = dr.render(t)
                stamp = self._ns(t)
                arrival = max(stamp + self._latency(rng, 25.0, 4.0), last + 1)
                last = arrival
                yield (arrival, 7, "/depth/camera_info", CameraInfo(stamp, frame, **info))
                yield (arrival, 8, "/depth/image", DepthImage(stamp, frame, depth, "16UC1", seq=seq))
                seq += 1

    def _remote_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        if self.rig.remote is None:
            return
        rng = _rng(self.seed, "remote-timing")
        timing = self.scene.sensors.timing
        keys = sorted(set(self.rig.buttons.values()), key=lambda k: KEY_CODES[k])
        actions = {key: action for action, key in self.rig.buttons.items()}
        state = dict.fromkeys(keys, 0)
        mode = "idle"
        name = self.rig.remote.config.name
        last = 0
        for seq, press in enumerate(self.session.presses):
            stamp = self._ns(press.t_s)
            arrival = max(stamp + self._latency(rng, timing.remote_latency_ms, timing.remote_jitter_ms), last + 1)
            last = arrival
            state[press.key] = press.value
            yield (arrival, 9, "/remote/joy", RemoteEvent(
                stamp, KEY_CODES[press.key], press.key, press.value, seq=seq, device=name,
                button_names=tuple(keys), buttons=tuple(state[k] for k in keys),
                button_codes=tuple(KEY_CODES[k] for k in keys)))
            action = actions.get(press.key, "")
            # the mode manager switches as the press arrives (a second press of a mode's button marks a
            # frame, e.g. the table's end frame, and keeps the mode)
            if press.value == 1 and action and action not in ("record_toggle", "snapshot") and action != mode:
                yield (arrival + 200_000, 10, "/headrig/mode",
                       ModeChange(arrival + 200_000, action, mode, reason=f"remote {press.key}"))
                mode = action

    def _ground_truth_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        n = int(self.duration_s * GROUND_TRUTH_RATE_HZ) + 1
        for k in range(n):
            t = k / GROUND_TRUTH_RATE_HZ
            pos, quat = self.head_pose_world(t)
            stamp = self._ns(t)
            yield (stamp, 0, "/ground_truth/pose", PoseStamped(stamp, "world", pos, quat))

    def _diagnostics_stream(self) -> Iterator[tuple[int, int, str, Any]]:
        for k in range(1, int(self.duration_s) + 1):
            stamp = self._ns(float(k))
            statuses = [DiagnosticStatus(f"headrig/device/{dev.config.name}", DIAG_OK, "streaming (simulated)",
                                         dev.config.name, (("kind", dev.config.kind), ("url", dev.config.url)))
                        for dev in (self.rig.stereo, *self.rig.lasers, self.rig.imu, self.rig.remote)
                        if dev is not None]
            yield (stamp, 11, "/diagnostics", Diagnostics(stamp, tuple(statuses)))

    def envelopes(self) -> Iterator[Envelope]:
        """Every message of the recording as bus envelopes, in log-time order."""
        st = self.sources.stereo
        baseline = self.scene.sensors.camera.baseline_mm
        right_rot = st.right_rot if st is not None else np.eye(3)
        yield Envelope("/tf_static", self.rig.transforms(self.t0_ns, baseline, right_rot), self.t0_ns)
        streams = [self._ground_truth_stream(), self._imu_stream(), self._remote_stream(), self._stereo_stream(),
                   self._depth_stream(), self._diagnostics_stream()]
        streams += [self._laser_stream(name) for name in self.sources.lasers]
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
                                           "duration_s": f"{self.duration_s:.3f}"}}

        def stream() -> Iterator[Envelope]:
            for env in self.envelopes():
                if progress is not None:
                    progress((env.log_time_ns - self.t0_ns) / 1e9, self.duration_s)
                yield env

        return write_log(path, stream(), metadata=metadata, image_format=image_format)


def check_mode(scene: Scene, mode: str) -> None:
    from headrig.sim.behaviour import MODES

    if mode not in MODES:
        raise ConfigError(f"unknown mode {mode!r} (known: {', '.join(MODES)})")


__all__ = ["DEFAULT_T0_NS", "Simulation", "Sources", "check_mode", "dataclasses"]
