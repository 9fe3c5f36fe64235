"""The imu benchmark runs end to end (its figures are for `headrig bench imu`, not asserted here)."""

from __future__ import annotations

import json


def test_bench_imu_prints_one_json_line(cli) -> None:
    r = cli("bench", "imu", "--json", "--seconds", "4", "--repeats", "1")
    assert r.code == 0, r
    result = json.loads(r.out.strip().splitlines()[-1])
    assert result["decode_plus_attitude"]["xsens"]["samples_per_cpu_s"] > 0
    assert result["samples_per_run"] == 500
