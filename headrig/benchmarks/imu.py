"""`headrig bench imu`: decode + attitude throughput on one core, against the rig's 125 Hz IMU rate.

Workload: ``--seconds`` (default 60) of a simulated wearer's IMU (still, then looking around, with noise
and gyro bias), encoded byte for byte as an Xsens MTi (MTData2: counter, fine time, accel, gyro, field,
status; 69 bytes) and as a Witmotion WT901 (time, accel, gyro, field frames; 44 bytes), fed to the real
decoders in 4-sample chunks as a USB-serial read delivers them. Attitude is the real
:class:`~headrig.fusion.attitude.AttitudeEstimator` (Fusion AHRS + static seed + ENU rotation) per sample,
with the magnetometer. Also: input-event decoding of remote records. Each figure is the median of
``--repeats`` runs (the machine is shared: expect noise).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from typing import Any

import numpy as np

from headrig.drivers.imu.device import ImuDecoder
from headrig.drivers.imu.twin import encode_imu_stream, head_motion_source
from headrig.drivers.remote import protocol
from headrig.fusion.attitude import AttitudeEstimator, AttitudeSettings

RIG_RATE_HZ = 125.0


def _median_rate(fn: Any, count: int, repeats: int) -> tuple[float, float]:
    """(items per CPU second of this thread, items per wall second), medians over ``repeats``.

    CPU time is what "one core" means here; on a shared machine wall time also counts the other
    processes' turns, so it is reported beside it."""
    cpu, wall = [], []
    for _ in range(repeats):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        cpu.append(count / max(time.thread_time() - c0, 1e-9))
        wall.append(count / (time.perf_counter() - t0))
    return float(statistics.median(cpu)), float(statistics.median(wall))


def run(argv: list[str]) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="headrig bench imu")
    p.add_argument("--seconds", type=float, default=60.0, help="simulated IMU time per run")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    n = int(args.seconds * RIG_RATE_HZ)
    source = head_motion_source(seed=7, noise_accel_mps2=0.02, noise_gyro_radps=0.002, noise_mag_uT=0.1,
                                gyro_bias_radps=(0.004, -0.003, 0.006))
    streams = {proto: encode_imu_stream(proto, source, args.seconds, RIG_RATE_HZ) for proto in ("xsens", "witmotion")}
    chunks = {proto: [b"".join(raw for _, raw in packets[i:i + 4]) for i in range(0, len(packets), 4)]
              for proto, packets in streams.items()}

    def decode(proto: str) -> list[Any]:
        dec = ImuDecoder(proto, RIG_RATE_HZ)
        out: list[Any] = []
        for c in chunks[proto]:
            out.extend(dec.feed(c))
        if len(out) < n - 1:
            raise RuntimeError(f"{proto}: decoded {len(out)} of {n} samples")
        return out

    readings = decode("xsens")
    t_dev = np.array([r.device_time_ns for r in readings], dtype=np.int64) + 1_700_000_000_000_000_000
    acc = np.array([r.accel_mps2 for r in readings])
    gyr = np.array([r.gyro_radps for r in readings])
    mag = np.array([r.mag_uT for r in readings])

    def attitude() -> None:
        est = AttitudeEstimator(AttitudeSettings(nominal_rate_hz=RIG_RATE_HZ))
        for i in range(len(t_dev)):
            est.update_values(int(t_dev[i]), acc[i], gyr[i], mag[i])
        if not est.seeded:
            raise RuntimeError("attitude never found its static start")

    def both(proto: str) -> None:
        dec = ImuDecoder(proto, RIG_RATE_HZ)
        est = AttitudeEstimator(AttitudeSettings(nominal_rate_hz=RIG_RATE_HZ))
        t_base = 1_700_000_000_000_000_000
        for c in chunks[proto]:
            for r in dec.feed(c):
                est.update_values(t_base + (r.device_time_ns or 0), np.asarray(r.accel_mps2),
                                  np.asarray(r.gyro_radps), None if r.mag_uT is None else np.asarray(r.mag_uT))

    presses = [(k * 50_000_000, "KEY_VOLUMEUP", k % 2) for k in range(2000)]
    ev_bytes = b"".join(protocol.encode_events(protocol.key_packet(10**18 + t, 115, v, 0xC00E9))
                        for t, _, v in presses)
    ev_count = len(ev_bytes) // 24

    def events() -> None:
        dec = protocol.InputEventDecoder()
        for i in range(0, len(ev_bytes), 72):
            dec.feed(ev_bytes[i:i + 72])

    r = args.repeats

    def figures(rates: tuple[float, float], unit: str = "samples") -> dict[str, float]:
        cpu, wall = rates
        out: dict[str, float] = {f"{unit}_per_cpu_s": round(cpu), f"{unit}_per_wall_s": round(wall)}
        if unit == "samples":
            out["us_per_sample_cpu"] = round(1e6 / cpu, 2)
            out["x_realtime_125hz"] = round(cpu / RIG_RATE_HZ, 1)
            out["x_realtime_125hz_wall"] = round(wall / RIG_RATE_HZ, 1)
        return out

    return {
        "xsens_decode": figures(_median_rate(lambda: decode("xsens"), n, r)),
        "witmotion_decode": figures(_median_rate(lambda: decode("witmotion"), n, r)),
        "attitude_with_mag": figures(_median_rate(attitude, n, r)),
        "decode_plus_attitude": {
            "xsens": figures(_median_rate(lambda: both("xsens"), n, r)),
            "witmotion": figures(_median_rate(lambda: both("witmotion"), n, r)),
        },
        "input_events_decode": figures(_median_rate(events, ev_count, r), "events"),
        "target_x_realtime": 50,
        "samples_per_run": n,
        "repeats": r,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "processor": platform.machine()},
    }
