"""``headrig bench stereo`` runs and reports the documented keys (timings themselves are not asserted)."""

from __future__ import annotations

import json

from headrig.registry import BENCHES, resolve


def test_bench_stereo_reports_both_sizes() -> None:
    run = resolve(BENCHES["stereo"])
    result = run(["--repeats", "2", "--features", "100"])
    json.dumps(result)
    for size in ("qvga", "vga"):
        entry = result[size]
        assert entry["rectify_sparse_ms"] > 0 and entry["sgbm_ms"] > 0
        assert entry["features"] == 100
        # the bench's scene is matchable: most features get a disparity
        assert entry["valid_fraction"] > 0.5
    assert result["threads"] == 1
