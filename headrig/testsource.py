"""A device that needs no hardware: publishes a deterministic IMU stream and laser scans at set rates.

Used by the spine's own tests (daemon start/stop, SIGKILL and salvage, diagnostics, backpressure) and as
the smallest example of a :class:`~headrig.device.Device`. Configure it as::

    [[device]]
    name = "pattern"
    kind = "pattern"
    options = { imu_hz = 125.0, scan_hz = 10.0, beams = 682 }
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from headrig.clock import monotonic_ns, now_ns
from headrig.device import Device
from headrig.messages import ImuSample, LaserScan

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class PatternOptions:
    """``imu_hz``/``scan_hz``: rates (0 = off); ``beams``: ranges per scan; ``fail_after_s``: raise a
    disconnect after this long (0 = never), to exercise reconnection."""

    imu_hz: float = 125.0
    scan_hz: float = 10.0
    beams: int = 682
    fail_after_s: float = 0.0


class PatternDevice(Device):
    """Publishes ``/imu/data`` (a slow sinusoidal wobble under gravity) and ``/laser/<name>/scan``."""

    kind = "pattern"
    Options = PatternOptions

    def __init__(self, config: Any, bus: Any, options: Any = None) -> None:
        super().__init__(config, bus, options)
        self._t0_mono = 0
        self._next_imu = 0
        self._next_scan = 0
        self._imu_seq = 0
        self._scan_seq = 0
        self._opened_mono = 0

    def open(self) -> None:
        self._t0_mono = self._t0_mono or monotonic_ns()
        self._opened_mono = monotonic_ns()
        self._next_imu = self._next_scan = monotonic_ns()

    def close(self) -> None:
        pass

    def poll(self) -> None:
        from headrig.errors import DeviceDisconnectedError

        opts: PatternOptions = self.options
        now_mono = monotonic_ns()
        if opts.fail_after_s and now_mono - self._opened_mono > opts.fail_after_s * 1e9:
            raise DeviceDisconnectedError(f"{self.name}: simulated disconnect after {opts.fail_after_s} s")
        due = []
        if opts.imu_hz > 0:
            due.append(self._next_imu)
        if opts.scan_hz > 0:
            due.append(self._next_scan)
        if not due:
            self.wait(0.1)
            return
        wait_s = (min(due) - now_mono) / 1e9
        if wait_s > 0 and self.wait(min(wait_s, 0.1)):
            return
        now_mono = monotonic_ns()
        stamp = now_ns()
        if opts.imu_hz > 0 and now_mono >= self._next_imu:
            self._next_imu += int(1e9 / opts.imu_hz)
            t = (now_mono - self._t0_mono) / 1e9
            self._imu_seq += 1
            self.emit("/imu/data", ImuSample(
                stamp_ns=stamp, frame_id=self.frame_id,
                accel_mps2=(0.2 * math.sin(t), 0.1 * math.cos(t), GRAVITY_MPS2),
                gyro_radps=(0.01 * math.cos(t), 0.0, 0.05 * math.sin(0.5 * t)),
                seq=self._imu_seq, device_time_ns=now_mono - self._t0_mono,
            ), stamp)
        if opts.scan_hz > 0 and now_mono >= self._next_scan:
            self._next_scan += int(1e9 / opts.scan_hz)
            self._scan_seq += 1
            n = opts.beams
            angles = np.linspace(-2.0944, 2.0944, n)
            ranges = (2000.0 / np.maximum(np.abs(np.cos(angles)), 0.3)).astype(np.float32)
            ranges[::97] = np.inf
            codes = np.zeros(n, dtype=np.uint16)
            codes[::97] = 1
            self.emit(f"/laser/{self.name}/scan", LaserScan(
                stamp_ns=stamp, frame_id=self.frame_id, angle_min_rad=-2.0944,
                angle_increment_rad=float(angles[1] - angles[0]), ranges_mm=ranges,
                range_min_mm=20.0, range_max_mm=5600.0, time_increment_s=0.1 / 1024,
                scan_time_s=1.0 / opts.scan_hz, seq=self._scan_seq,
                device_time_ms=(now_mono - self._t0_mono) // 1_000_000, error_codes=codes,
            ), stamp)
