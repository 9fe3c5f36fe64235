"""`headrig bench recorder`: record rig-rate data through the real bus + recorder and measure its cost.

Workload (the paper's rig): VGA colour stereo at 15 fps (two 640×480 rgb8 images per pair), two URG scans of
682 ranges at 10 Hz, IMU at 125 Hz (+ magnetometer). Frames are pre-generated (noisy, textured, σ = 2 DN
sensor noise, so zstd cannot cheat on repeats) and published at real-time pace, so drops mean what they mean
live. ``cpu_s_per_s`` is the recorder's writer thread (encoding, compression, writing, fsync) per second of
data; ``process_cpu_s_per_s`` adds everything else in the process, the benchmark's own pacing loop included.
A second, unpaced pass measures the writer's headroom in MB/s.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from headrig.bus import Bus, Envelope
from headrig.clock import now_ns
from headrig.config import RecorderConfig
from headrig.messages import ImuSample, LaserScan, MagneticField, StereoFramePair
from headrig.recorder import Recorder


def _frames(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    h, w = 480, 640
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    base = 128 + 50 * np.sin(x / 13.0) * np.cos(y / 17.0) + 30 * np.sin((x + y) / 41.0)
    out = []
    for i in range(n):
        shifted = np.roll(base, 6 * i, axis=1)
        rgb = np.stack([shifted, 0.7 * shifted + 30, 255 - shifted], axis=-1)
        rgb += rng.normal(0, 2.0, rgb.shape).astype(np.float32)
        out.append(np.clip(rgb, 0, 255).astype(np.uint8))
    return out


def _schedule(seconds: float, t0: int, rng: np.random.Generator) -> list[tuple[int, str, Any]]:
    frames = _frames(16, rng)
    events: list[tuple[int, str, Any]] = []
    for i in range(int(seconds * 15)):
        t = t0 + int(i * 1e9 / 15)
        left = frames[i % len(frames)]
        right = frames[(i + 3) % len(frames)]
        events.append((t, "/stereo", StereoFramePair(t, left, right, "rgb8", seq=i)))
    for name, phase in (("horizontal", 0), ("vertical", 50_000_000)):
        for i in range(int(seconds * 10)):
            t = t0 + phase + int(i * 1e8)
            ranges = rng.uniform(200, 5000, 682).astype(np.float32)
            events.append((t, f"/laser/{name}/scan", LaserScan(
                t, f"laser_{name}", -2.0944, 0.006136, ranges, 20.0, 5600.0, 0.1 / 1024, 0.1, seq=i)))
    for i in range(int(seconds * 125)):
        t = t0 + i * 8_000_000
        events.append((t, "/imu/data", ImuSample(t, "imu", (0.1, 0.2, 9.8), (0.01, 0.02, 0.03), seq=i)))
        events.append((t, "/imu/mag", MagneticField(t, "imu", (20.0, 1.0, -40.0), seq=i)))
    events.sort(key=lambda e: e[0])
    return events


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _record(events: list[tuple[int, str, Any]], directory: Path, paced: bool, compression: str) -> dict[str, Any]:
    bus = Bus(backpressure=not paced)
    cfg = RecorderConfig(output_dir=str(directory), compression=compression,  # type: ignore[arg-type]
                         split_duration_s=3600,
                         queue_size=4096)
    rec = Recorder(bus, cfg, rig_name="bench").start()
    t_data0 = events[0][0]
    cpu0, wall0 = _cpu_s(), time.monotonic()
    for t, topic, msg in events:
        if paced:
            delay = (t - t_data0) / 1e9 - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
        bus.publish_envelope(Envelope(topic, msg, now_ns()))
    files = rec.stop()
    wall = time.monotonic() - wall0
    cpu = _cpu_s() - cpu0
    data_s = (events[-1][0] - t_data0) / 1e9
    size = sum(os.path.getsize(f) for f in files)
    return {
        "data_s": round(data_s, 3),
        "wall_s": round(wall, 3),
        "process_cpu_s": round(cpu, 3),
        "process_cpu_s_per_s": round(cpu / data_s, 4),
        "recorder_cpu_s": round(rec.stats.cpu_s, 3),
        "cpu_s_per_s": round(rec.stats.cpu_s / data_s, 4),
        "payload_MBps": round(rec.stats.payload_bytes / 1e6 / data_s, 2),
        "file_MB": round(size / 1e6, 1),
        "write_MBps": round(rec.stats.payload_bytes / 1e6 / wall, 1),
        "drops": rec._sub.total_drops() if rec._sub else 0,
        "messages": rec.stats.messages,
        "files": len(files),
    }


def run(argv: list[str]) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="headrig bench recorder")
    p.add_argument("--seconds", type=float, default=60.0, help="seconds of rig data (default 60)")
    p.add_argument("--compression", choices=("zstd", "none"), default="zstd")
    p.add_argument("--keep", metavar="DIR", help="keep the recording in DIR")
    args = p.parse_args(argv)
    rng = np.random.default_rng(7)
    events = _schedule(args.seconds, now_ns(), rng)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(args.keep) if args.keep else Path(tmp)
        paced = _record(events, directory / "paced", paced=True, compression=args.compression)
        fast_events = events[: max(1, len(events) * 10 // max(int(args.seconds), 1))] if args.seconds > 10 else events
        fast = _record(fast_events, directory / "fast", paced=False, compression=args.compression)
    return {
        "case": f"vga_rgb_stereo15_2x682scan10_imu125_{args.compression}",
        "machine_cores": os.cpu_count(),
        "cpu_s_per_s": paced["cpu_s_per_s"],
        "process_cpu_s_per_s": paced["process_cpu_s_per_s"],
        "drops": paced["drops"],
        "payload_MBps": paced["payload_MBps"],
        "file_MB": paced["file_MB"],
        "max_write_MBps": fast["write_MBps"],
        "paced": paced,
        "unpaced": fast,
    }
