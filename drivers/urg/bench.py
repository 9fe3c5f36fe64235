"""``headrig bench urg [--json] [--scans N] [--repeats R]``: URG decode throughput and clock accuracy.

Cases (one core, the calling thread):

* ``decode``: a recorded-style MD stream (682 ranges per scan, 2134 bytes each) fed to
  :class:`~headrig.drivers.urg.protocol.StreamDecoder` in 4 KiB reads, every reply framed, checked and
  decoded: ``scans_per_s`` (target ≥ 2000, i.e. ≥ 100× two sensors at 10 Hz);
* ``decode_to_laserscan``: the same plus building the published LaserScan (REP-117 ranges, angles, stamps);
* ``decode_bytewise``: the stream fed one byte per call (worst case for the incremental framer);
* ``encode``: the twin's side, :func:`~headrig.drivers.urg.protocol.encode_md_reply` per scan;
* ``clock``: :func:`~headrig.drivers.urg.clocksim.simulate`, 10 min at 10 Hz with a clock 50 ppm fast and
  jittery USB latency: step-0 time error of the estimator and of two baselines (µs).

Figures are medians over ``--repeats`` runs; on a shared machine they are noisy.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from typing import Any

import numpy as np

from .clocksim import simulate
from .protocol import URG_04LX, StreamDecoder, encode_md_reply, laser_scan_from_reply
from .twin import room_source


def _stream(n_scans: int) -> tuple[bytes, list[np.ndarray]]:
    source = room_source(seed=1)
    scans = [source(k * 100_000_000)[44:726] for k in range(n_scans)]
    # what the sensor sends after MD0044072501000: the acknowledgement, then one data reply per scan
    data = b"MD0044072501000\n00P\n\n"
    data += b"".join(encode_md_reply(v, (k * 100) % (1 << 24)) for k, v in enumerate(scans))
    return data, scans


def _time(fn: Any, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def run(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="headrig bench urg", description="URG decode throughput")
    parser.add_argument("--json", action="store_true", help="(the result is always printed as JSON last)")
    parser.add_argument("--scans", type=int, default=2000, help="scans in the test stream (default 2000)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per case; the median is reported")
    parser.add_argument("--no-clock", action="store_true", help="skip the clock simulation")
    args = parser.parse_args(argv or [])
    n = max(10, args.scans)
    data, scans = _stream(n)
    chunk = 4096

    def decode() -> int:
        dec = StreamDecoder()
        got = 0
        for i in range(0, len(data), chunk):
            for r in dec.feed(data[i:i + chunk]):
                if r.values is not None:
                    got += 1
        assert got == n, f"decoded {got} of {n} scans"
        return got

    def decode_scan() -> int:
        dec = StreamDecoder()
        got = 0
        for i in range(0, len(data), chunk):
            for r in dec.feed(data[i:i + chunk]):
                if r.values is not None:
                    laser_scan_from_reply(r, 0, "laser", got, URG_04LX)
                    got += 1
        return got

    small = data[: 2134 * 50 + 21]

    def bytewise() -> int:
        dec = StreamDecoder()
        got = 0
        for i in range(len(small)):
            got += len(dec.feed(small[i:i + 1]))
        return got

    def encode() -> int:
        for k, v in enumerate(scans):
            encode_md_reply(v, k * 100)
        return n

    repeats = max(1, args.repeats)
    t_decode = _time(decode, repeats)
    t_scan = _time(decode_scan, repeats)
    t_byte = _time(bytewise, max(1, repeats // 2))
    t_encode = _time(encode, repeats)
    result: dict[str, Any] = {
        "decode": {"scans_per_s": n / statistics.median(t_decode), "ranges_per_scan": 682,
                   "bytes_per_scan": 2134, "scans": n, "runs_s": t_decode, "target_scans_per_s": 2000},
        "decode_to_laserscan": {"scans_per_s": n / statistics.median(t_scan), "runs_s": t_scan},
        "decode_bytewise": {"scans_per_s": 50 / statistics.median(t_byte),
                            "mb_per_s": len(small) / statistics.median(t_byte) / 1e6},
        "encode": {"scans_per_s": n / statistics.median(t_encode)},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine(),
                    "note": "median of repeats, one thread, machine shared with other work"},
    }
    if not args.no_clock:
        t0 = time.perf_counter()
        sim = simulate(600.0, drift_ppm=50.0, seed=0)
        result["clock"] = {
            "case": "600 s at 10 Hz, device clock +50 ppm, USB 1 ms frames + 0.2 ms exp tail + 2 % spikes "
                    "up to 40 ms, unknown 2.5 ms firmware delay; errors after 30 s warm-up",
            "estimator_us": sim["estimator"],
            "naive_us": sim["naive"],
            "urg_node_ema_us": sim["ema"],
            "drift_ppm_estimated": sim["drift_ppm_estimated"],
            "tm_uncertainty_us": sim["tm_uncertainty_us"],
            "simulate_s": time.perf_counter() - t0,
        }
    return result


if __name__ == "__main__":
    import json

    print(json.dumps(run()))
