"""`headrig bench vo` runs and reports the documented shape (speed itself is for the benchmark, not CI)."""

from __future__ import annotations

import json


def test_bench_vo_shape(cli) -> None:  # type: ignore[no-untyped-def]
    res = cli("bench", "vo", "--json", "--seconds", "0.5", "--repeats", "1", "--resolution", "qvga")
    assert res.code == 0, res
    out = json.loads(res.out.strip().splitlines()[-1])
    q = out["qvga"]
    assert q["fps"] > 0 and q["frames"] == 15 and q["size"] == "320x240"
    assert {"rectify", "klt", "stereo", "motion", "keyframe"} <= set(q["stages_ms"])
    assert out["opencv_threads"] == 1
