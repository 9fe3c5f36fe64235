"""The laser modelers' fast numerics against their direct forms.

The opening-edge cost (``lines._edge_costs``: steps + sparse stretches) must equal the dense G×N evaluation
it replaced, for any rays (wall hits, rays through, no returns, rays parallel to the face) and grids
(ascending, descending, both wall hypotheses); batched split-and-merge must give each scan the segments a
scan-by-scan run of the first (interval by interval) form gives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from headrig.modelers.lines import (
    Segment,
    _edge_costs,
    _edge_costs_dense,
    _grouped_edge_costs,
    _Moments,
    _segment_from,
    _split,
    breakpoints,
    split_and_merge_scans,
)


def _rays(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    q = rng.uniform(-150, 150, n)
    sig = rng.uniform(10, 30, n)
    kind = rng.integers(0, 4, n)
    r = np.select([kind == 0, kind == 1, kind == 2],
                  [rng.normal(0, 1, n) * sig, np.full(n, np.inf), rng.uniform(-50, 300, n)],
                  rng.uniform(0, 60, n))
    k = np.where(rng.random(n) < 0.2, rng.uniform(-0.5, 1e-6, n), rng.uniform(0, 1.5, n))
    rate = np.maximum(rng.uniform(0, 1.2, n), 1e-3)
    return q, r, k, sig, rate


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("thickness", [0.0, 25.0, 40.0])
def test_edge_costs_equal_the_dense_sum(seed: int, thickness: float) -> None:
    rng = np.random.default_rng([seed, int(thickness)])
    for trial in range(60):
        q, r, k, sig, rate = _rays(rng, int(rng.integers(1, 120)))
        if trial % 2:
            q = np.round(q * 2) / 2            # crossings exactly on grid points
        step = float(rng.choice([0.5, 1.0, 2.0]))
        centre = rng.uniform(-50, 50)
        grid = np.arange(centre - 100, centre + 100 + step / 2, step)
        if trial % 3 == 0:
            grid = grid[::-1]
        fast = _edge_costs(q, r, k, sig, rate, grid, thickness)
        dense = _edge_costs_dense(q, r, k, sig, rate, grid, thickness)
        np.testing.assert_allclose(fast, dense, rtol=0, atol=1e-8)


def test_grouped_edge_costs_are_each_groups_own() -> None:
    rng = np.random.default_rng(11)
    for trial in range(40):
        n, groups = int(rng.integers(1, 300)), int(rng.integers(1, 8))
        q, r, k, sig, rate = _rays(rng, n)
        group = rng.integers(0, groups, n)
        grid = np.arange(-30, 30.25, 0.5) + rng.uniform(-50, 50)
        if trial % 2:
            grid = grid[::-1]
        costs = _grouped_edge_costs(q, r, k, sig, rate, grid, 40.0, group, groups)
        for g in range(groups):
            m = group == g
            np.testing.assert_allclose(costs[g], _edge_costs_dense(q[m], r[m], k[m], sig[m], rate[m], grid, 40.0),
                                       rtol=0, atol=1e-8)


def _room_scan(rng: np.random.Generator, w: float, d: float, x0: float, y0: float) -> tuple[np.ndarray, ...]:
    """One 240° scan of a w×d rectangle from (x0, y0), with URG-like noise and a few dropouts."""
    ang = np.deg2rad(-120 + 240 * np.arange(682) / 681) + rng.uniform(-np.pi, np.pi)
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (w - x0) / c, np.where(c < 0, -x0 / c, np.inf))
        ty = np.where(s > 0, (d - y0) / s, np.where(s < 0, -y0 / s, np.inf))
    rng_mm = np.minimum(tx, ty)
    rng_mm = rng_mm + rng.normal(0, 1, len(rng_mm)) * np.maximum(10.0, 0.01 * rng_mm)
    keep = (rng_mm < 5600) & (rng.random(len(rng_mm)) > 0.02)
    pts = np.column_stack([rng_mm * c, rng_mm * s])[keep]
    return pts, rng_mm[keep], ang[keep], np.maximum(10.0, 0.01 * rng_mm[keep])


def _one_scan_at_a_time(pts: np.ndarray, rng_mm: np.ndarray, ang: np.ndarray, sig: np.ndarray, min_points: int,
                        min_length_mm: float, robust: bool) -> list[Segment]:
    """Split-and-merge as it was written first: interval by interval, one fit per segment."""
    if len(pts) < min_points:
        return []
    bounds = np.concatenate([[0], breakpoints(pts, rng_mm, ang, sig), [len(pts)]]).astype(int)
    pieces = []
    for run_id in range(len(bounds) - 1):
        run: list[tuple[int, int]] = []
        _split(pts, sig, int(bounds[run_id]), int(bounds[run_id + 1]), 3.0, min_points, run)
        pieces += [(run_id, a, b) for a, b in sorted(run)]
    moments = _Moments(pts, 1.0 / sig**2)
    sig2_cum = np.concatenate([[0.0], np.cumsum(sig**2)])
    merged: list[tuple[int, int, int, float]] = []
    for run_id, a, b in pieces:
        theta = moments.fit(a, b)[2]
        if merged and merged[-1][0] == run_id and abs(math.cos(theta - merged[-1][3])) > math.cos(math.radians(3)):
            pa = merged[-1][1]
            _, _, jtheta, jrms, _ = moments.fit(pa, b)
            if jrms < 1.2 * math.sqrt((sig2_cum[b] - sig2_cum[pa]) / (b - pa)):
                merged[-1] = (run_id, pa, b, jtheta)
                continue
        merged.append((run_id, a, b, theta))
    segs = [_segment_from(pts, sig, a, b, robust) for _, a, b, _ in merged if b - a >= min_points]
    return [s for s in segs if s.length_mm >= min_length_mm]


@pytest.mark.parametrize("robust", [False, True])
def test_split_and_merge_of_many_scans_is_each_scans_own(robust: bool) -> None:
    rng = np.random.default_rng(5)
    scans = [_room_scan(rng, rng.uniform(3000, 8000), rng.uniform(3000, 6000), rng.uniform(800, 2500),
                        rng.uniform(800, 2500)) for _ in range(12)]
    scans.append((np.zeros((3, 2)), np.ones(3), np.zeros(3), np.ones(3)))     # too short: no segments
    batched = split_and_merge_scans(scans, min_points=8, min_length_mm=300.0, robust=robust)
    assert sum(len(b) for b in batched) > 12 * 3
    for scan, got in zip(scans, batched):
        alone = _one_scan_at_a_time(*scan, min_points=8, min_length_mm=300.0, robust=robust)
        assert [(g.start, g.stop) for g in got] == [(a.start, a.stop) for a in alone]
        for g, a in zip(got, alone):
            np.testing.assert_allclose(g.p0, a.p0, atol=1e-9)
            np.testing.assert_allclose(g.p1, a.p1, atol=1e-9)
