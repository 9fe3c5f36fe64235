"""Run a benchmark; the last line of output is one JSON object (with --json) naming quantity, unit and case.

AREA is one of the installed benchmarks (recorder, urg, imu, stereo, vo, sim, modelers, articulated, ...).
Arguments after AREA go to the benchmark (e.g. ``--seconds 10``).
"""

from __future__ import annotations

import argparse
import json

from headrig import registry


def add_arguments(p: argparse.ArgumentParser) -> None:
    areas = registry.names(registry.BENCHES)
    p.add_argument("area", choices=areas, metavar="AREA", help="one of: " + ", ".join(areas))
    p.add_argument("--json", action="store_true", help="print only the JSON result line")
    p.add_argument("bench_args", nargs=argparse.REMAINDER, help="arguments for the benchmark")


def main(args: argparse.Namespace) -> int:
    run = registry.lookup(registry.BENCHES, args.area, "benchmark")
    bench_args = list(args.bench_args)
    as_json = args.json or "--json" in bench_args  # `headrig bench AREA --json` puts it after AREA
    bench_args = [a for a in bench_args if a != "--json"]
    result = run(bench_args)
    if not as_json:
        for key, value in result.items():
            print(f"{key}: {value}")
    print(json.dumps(result, sort_keys=True))
    return 0
