"""Robust 2-D line extraction from ordered laser points, and small 1-D/2-D estimators the laser modelers share.

Line extraction is split-and-merge (Nguyen et al. 2007 found it the best speed/correctness trade-off of six
methods; ../shared/reference/modelers.md §3.4 measured ~1.4 ms per 1 081-beam scan here, against 34 ms for
sequential RANSAC and 4.3 ms for ``cv2.HoughLinesPointSet``):

1. **breakpoints** where consecutive returns are farther apart than a beam at that range and incidence can
   explain (the adaptive breakpoint detector of Borges & Aldon, plus the range noise), or where beams are
   missing;
2. **split** each run at the point farthest from the chord through its ends while that distance exceeds
   ``k_split`` range-noise sigmas (iterative end-point fit, the same test ``cv2.approxPolyDP`` makes);
3. **refit** every piece by total least squares, iteratively reweighted (Tukey biweight on the
   noise-normalised residual), so a few mixed pixels or a chair leg do not tilt a wall;
4. **merge** neighbouring pieces whose union still fits one line within the noise.

All lengths are millimetres. Noise follows the URG-04LX specification unless told otherwise:
``sigma(r) = max(10 mm, 1 % of r)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: URG-04LX datasheet accuracy: ±10 mm below 1 m, ±1 % of the range beyond.
URG_NOISE_FLOOR_MM = 10.0
URG_NOISE_FRACTION = 0.01


def range_sigma_mm(ranges_mm: np.ndarray, floor_mm: float = URG_NOISE_FLOOR_MM,
                   fraction: float = URG_NOISE_FRACTION) -> np.ndarray:
    """Range noise (one sigma, mm) of each return: the larger of a floor and a fraction of the range."""
    return np.maximum(floor_mm, fraction * np.asarray(ranges_mm, dtype=float))


@dataclass(frozen=True, slots=True)
class LineFit:
    """A total-least-squares line: points p with ``normal · p = offset``; ``direction`` ⟂ ``normal``."""

    centroid: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    offset: float
    rms_mm: float
    count: int

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of N×2 points from the line (positive on the ``normal`` side)."""
        return np.asarray(points, float) @ self.normal - self.offset

    def along(self, points: np.ndarray) -> np.ndarray:
        """Coordinates of N×2 points along ``direction``, from the centroid."""
        return (np.asarray(points, float) - self.centroid) @ self.direction


def fit_line(points: np.ndarray, weights: np.ndarray | None = None) -> LineFit:
    """Weighted total-least-squares line through N×2 points (N ≥ 2).

    The closed form of the 2×2 scatter matrix's principal direction, θ = ½·atan2(2 sxy, sxx − syy).
    """
    pts = np.asarray(points, dtype=float)
    w = np.ones(len(pts)) if weights is None else np.asarray(weights, dtype=float)
    wsum = float(w.sum())
    if len(pts) < 2 or wsum <= 0:
        raise ValueError(f"a line needs at least 2 weighted points, got {len(pts)} (weight {wsum})")
    cx, cy = (w @ pts / wsum).tolist()
    d = pts - (cx, cy)
    (sxx, sxy), (_, syy) = ((d.T * w) @ d / wsum).tolist()
    theta = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    c, s = math.cos(theta), math.sin(theta)
    normal = np.array([-s, c])
    centroid = np.array([cx, cy])
    # A canonical sign: the normal points away from the origin of the points' frame (the sensor), so
    # ``offset`` is the (positive) distance from the sensor to the line.
    offset = float(normal @ centroid)
    if offset < 0:
        normal, offset = -normal, -offset
    direction = np.array([-normal[1], normal[0]])
    minor = max(0.5 * (sxx + syy) - math.hypot(0.5 * (sxx - syy), sxy), 0.0)
    return LineFit(centroid, direction, normal, offset, math.sqrt(minor), len(pts))


def robust_fit_line(points: np.ndarray, sigma_mm: np.ndarray | float, iterations: int = 2,
                    tukey_c: float = 4.0) -> tuple[LineFit, np.ndarray]:
    """TLS line refit with Tukey-biweight reweighting on residual / sigma; returns (fit, weights)."""
    pts = np.asarray(points, dtype=float)
    sig = np.asarray(sigma_mm, dtype=float)
    if sig.ndim == 0:
        sig = np.full(len(pts), float(sig))
    weights = 1.0 / sig**2
    fit = fit_line(pts, weights)
    for _ in range(iterations):
        u = fit.distances(pts) / (tukey_c * sig)
        tukey = np.where(np.abs(u) < 1.0, (1.0 - u**2) ** 2, 0.0)
        if np.count_nonzero(tukey) < 2:
            break
        weights = tukey / sig**2
        fit = fit_line(pts, weights)
    return fit, weights


@dataclass(frozen=True, slots=True)
class Segment:
    """A line segment extracted from an ordered run of points ``[start, stop)`` of the input."""

    start: int
    stop: int
    fit: LineFit
    #: end points: the first and last inlier projected onto the fitted line
    p0: np.ndarray
    p1: np.ndarray

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    @property
    def count(self) -> int:
        return self.stop - self.start

    @property
    def angle_rad(self) -> float:
        """Direction of the normal, atan2(ny, nx)."""
        return float(np.arctan2(self.fit.normal[1], self.fit.normal[0]))


def breakpoints(points: np.ndarray, ranges_mm: np.ndarray, beam_angle_rad: np.ndarray,
                sigma_mm: np.ndarray, lambda_deg: float = 10.0, max_missing_beams: int = 3) -> np.ndarray:
    """Indices i where a new run starts between point i-1 and i (Borges & Aldon's adaptive test).

    Two neighbours are one surface if their distance is below ``r·sin Δφ / sin(λ − Δφ) + 3σ``: the spacing a
    surface at incidence angle up to 90°−λ produces at range r, plus the noise. Runs also break where more
    than ``max_missing_beams`` beams in a row gave no return.
    """
    if len(points) < 2:
        return np.zeros(0, dtype=int)
    step = np.abs(np.diff(beam_angle_rad))
    lam = np.deg2rad(lambda_deg)
    r_prev = np.minimum(ranges_mm[:-1], ranges_mm[1:])
    dphi = np.minimum(step, lam * 0.9)
    limit = r_prev * np.sin(dphi) / np.sin(lam - dphi) + 3.0 * np.maximum(sigma_mm[:-1], sigma_mm[1:])
    gap = np.linalg.norm(np.diff(points, axis=0), axis=1)
    typical_step = np.median(step) if len(step) else 0.0
    missing = step > (max_missing_beams + 0.5) * typical_step if typical_step > 0 else np.zeros_like(gap, bool)
    return np.flatnonzero((gap > limit) | missing) + 1


class _Moments:
    """Prefix sums of weighted first and second moments: the TLS line of any index range in O(1)."""

    def __init__(self, points: np.ndarray, weights: np.ndarray) -> None:
        x, y, w = points[:, 0], points[:, 1], weights
        stack = np.column_stack([w, w * x, w * y, w * x * x, w * y * y, w * x * y])
        self.cum = np.vstack([np.zeros(6), np.cumsum(stack, axis=0)])

    def fit(self, a: int, b: int) -> tuple[float, float, float, float, float]:
        """(cx, cy, theta of the direction, rms across the line, weight) of points a..b-1."""
        sw, sx, sy, sxx, syy, sxy = (self.cum[b] - self.cum[a]).tolist()
        cx, cy = sx / sw, sy / sw
        vxx, vyy, vxy = sxx / sw - cx * cx, syy / sw - cy * cy, sxy / sw - cx * cy
        theta = 0.5 * math.atan2(2.0 * vxy, vxx - vyy)
        minor = max(0.5 * (vxx + vyy) - math.hypot(0.5 * (vxx - vyy), vxy), 0.0)
        return cx, cy, theta, math.sqrt(minor), sw


def _split(points: np.ndarray, sigma_mm: np.ndarray, start: int, stop: int, k_split: float,
           min_points: int, out: list[tuple[int, int]]) -> None:
    """The split of one run, interval by interval (the direct form of :func:`_split_all`, kept as the
    reference the tests hold it to)."""
    stack = [(start, stop)]
    while stack:
        a, b = stack.pop()
        if b - a < min_points:
            continue
        # chord through the mean of the first and last three points: one noisy end point would tilt it
        e = min(3, (b - a) // 4) or 1
        p, q = points[a:a + e].mean(axis=0), points[b - e:b].mean(axis=0)
        chord = q - p
        norm = float(np.hypot(chord[0], chord[1]))
        seg = points[a:b]
        if norm < 1e-9:
            dist = np.linalg.norm(seg - p, axis=1)
        else:
            dist = np.abs((seg - p) @ np.array([-chord[1], chord[0]]) / norm)
        # A corner is a run of points off the chord, noise is point by point: test the distance averaged over
        # 5 neighbours against its own (√5 smaller) noise, so a single 3-sigma return does not split a wall.
        if b - a >= 5:
            smooth = np.convolve(dist, np.ones(5) / 5.0, mode="same")
            smooth[:2], smooth[-2:] = dist[:2], dist[-2:]
        else:
            smooth = dist
        ratio = smooth / (k_split * sigma_mm[a:b] / np.sqrt(5.0))
        i = int(np.argmax(ratio))
        if ratio[i] > 1.0 and 0 < i < b - a - 1:
            stack.append((a + i, b))
            stack.append((a, a + i + 1))
        else:
            out.append((a, b))


def _segment_from(points: np.ndarray, sigma_mm: np.ndarray, a: int, b: int, robust: bool) -> Segment:
    """One span's fit and end points (the direct form of :func:`_segments_from`, the tests' reference)."""
    part, sig = points[a:b], sigma_mm[a:b]
    if robust:
        fit, weights = robust_fit_line(part, sig, iterations=1)
        inl = np.flatnonzero(weights > 0)
    else:
        fit = fit_line(part, 1.0 / sig**2)
        inl = np.flatnonzero(np.abs(fit.distances(part)) < 3.0 * sig)
    if len(inl) == 0:
        inl = np.array([0, b - a - 1])
    first, last = part[inl[0]], part[inl[-1]]
    p0 = first - (float(first @ fit.normal) - fit.offset) * fit.normal
    p1 = last - (float(last @ fit.normal) - fit.offset) * fit.normal
    return Segment(a, b, fit, p0, p1)


def _fit_lines(x: np.ndarray, y: np.ndarray, w: np.ndarray, seg: np.ndarray, n_segs: int
               ) -> tuple[np.ndarray, ...]:
    """:func:`fit_line` of many point sets at once (``seg`` per point): centroids, normals, offsets, rms."""
    wsum = np.bincount(seg, w, n_segs)
    cx = np.bincount(seg, w * x, n_segs) / wsum
    cy = np.bincount(seg, w * y, n_segs) / wsum
    dx, dy = x - cx[seg], y - cy[seg]
    sxx = np.bincount(seg, w * dx * dx, n_segs) / wsum
    sxy = np.bincount(seg, w * dx * dy, n_segs) / wsum
    syy = np.bincount(seg, w * dy * dy, n_segs) / wsum
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    nx, ny = -np.sin(theta), np.cos(theta)
    offset = nx * cx + ny * cy
    flip = offset < 0                  # the canonical sign of fit_line: the normal away from the sensor
    nx, ny, offset = np.where(flip, -nx, nx), np.where(flip, -ny, ny), np.abs(offset)
    minor = np.maximum(0.5 * (sxx + syy) - np.hypot(0.5 * (sxx - syy), sxy), 0.0)
    return cx, cy, nx, ny, offset, np.sqrt(minor)


def _segments_from(points: np.ndarray, sigma_mm: np.ndarray, spans: list[tuple[int, int]], robust: bool
                   ) -> list[Segment]:
    """:func:`_segment_from` of every span ``[a, b)`` at once (one weighted TLS fit each, or with one
    Tukey reweighting when ``robust``); the end points are the first and last inlier on the line."""
    if not spans:
        return []
    bounds = np.array(spans, dtype=np.int64)
    lengths = bounds[:, 1] - bounds[:, 0]
    n_segs = len(spans)
    seg = np.repeat(np.arange(n_segs), lengths)
    idx = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths) + bounds[seg, 0]
    x, y, sig = points[idx, 0], points[idx, 1], sigma_mm[idx]
    w = 1.0 / sig**2
    cx, cy, nx, ny, off, rms = _fit_lines(x, y, w, seg, n_segs)
    if robust:
        u = (x * nx[seg] + y * ny[seg] - off[seg]) / (4.0 * sig)
        tukey = np.where(np.abs(u) < 1.0, (1.0 - u**2) ** 2, 0.0)
        refit = np.bincount(seg, tukey > 0, n_segs) >= 2
        w = np.where(refit[seg], tukey / sig**2, w)
        cx2, cy2, nx2, ny2, off2, rms2 = _fit_lines(x, y, w, seg, n_segs)
        cx, cy, nx, ny, off, rms = (np.where(refit, new, old) for new, old in
                                    zip((cx2, cy2, nx2, ny2, off2, rms2), (cx, cy, nx, ny, off, rms)))
        inlier = w > 0
    else:
        inlier = np.abs(x * nx[seg] + y * ny[seg] - off[seg]) < 3.0 * sig
    pos = np.arange(len(idx))
    first = np.full(n_segs, len(idx))
    last = np.full(n_segs, -1)
    np.minimum.at(first, seg[inlier], pos[inlier])
    np.maximum.at(last, seg[inlier], pos[inlier])
    starts = np.cumsum(lengths) - lengths
    none = last < 0                    # no inlier: the span's first and last point
    first = np.where(none, starts, first)
    last = np.where(none, starts + lengths - 1, last)
    out = []
    for i in range(n_segs):
        normal = np.array([nx[i], ny[i]])
        fit = LineFit(np.array([cx[i], cy[i]]), np.array([-ny[i], nx[i]]), normal, float(off[i]),
                      float(rms[i]), int(lengths[i]))
        p_first, p_last = points[idx[first[i]]], points[idx[last[i]]]
        p0 = p_first - (float(p_first @ normal) - fit.offset) * normal
        p1 = p_last - (float(p_last @ normal) - fit.offset) * normal
        out.append(Segment(int(bounds[i, 0]), int(bounds[i, 1]), fit, p0, p1))
    return out


def split_and_merge(points: np.ndarray, ranges_mm: np.ndarray, beam_angle_rad: np.ndarray,
                    sigma_mm: np.ndarray | None = None, k_split: float = 3.0, min_points: int = 6,
                    min_length_mm: float = 100.0, merge_angle_deg: float = 3.0,
                    robust: bool = True) -> list[Segment]:
    """Line segments in one scan's ordered returns.

    ``points`` N×2 (mm, in any frame where the scan is planar: the laser's own or levelled world x/y),
    ``ranges_mm`` and ``beam_angle_rad`` per point (the beam's angle in the scan, used for the breakpoint
    test), ``sigma_mm`` the range noise per point (default: URG-04LX spec). Returns the segments in scan
    order, each with at least ``min_points`` points and ``min_length_mm`` length. ``robust`` refits the
    final segments with Tukey reweighting (otherwise one weighted TLS fit each).
    """
    return split_and_merge_scans([(points, ranges_mm, beam_angle_rad, sigma_mm)], k_split, min_points,
                                 min_length_mm, merge_angle_deg, robust)[0]


def split_and_merge_scans(scans: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]],
                          k_split: float = 3.0, min_points: int = 6, min_length_mm: float = 100.0,
                          merge_angle_deg: float = 3.0, robust: bool = True) -> list[list[Segment]]:
    """:func:`split_and_merge` of many scans, each ``(points, ranges_mm, beam_angle_rad, sigma_mm)``.

    The splitting runs level by level over every run of every scan at once and the final fits are one
    vectorised pass, so the cost per scan is a few array operations, not a Python loop per segment.
    Segment indices are into each scan's own points.
    """
    prepared = []
    for points, ranges_mm, beam_angle_rad, sigma_mm in scans:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        rng = np.asarray(ranges_mm, dtype=float)
        sig = range_sigma_mm(rng) if sigma_mm is None else np.asarray(sigma_mm, dtype=float)
        prepared.append((pts, rng, np.asarray(beam_angle_rad, dtype=float), sig))
    sizes = np.array([len(p[0]) for p in prepared], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    out: list[list[Segment]] = [[] for _ in prepared]
    used = np.flatnonzero(sizes >= min_points)
    if not len(used):
        return out
    all_pts = np.concatenate([p[0] for p in prepared])
    all_sig = np.concatenate([p[3] for p in prepared])
    runs, run_scan = _runs_of(prepared, used, offsets)
    leaves = _split_all(all_pts, all_sig, runs, k_split, min_points)
    # leaves in scan order, each with its run (runs are disjoint and ordered)
    leaf_run = np.searchsorted(runs[:, 0], leaves[:, 0], "right") - 1
    cos_limit = math.cos(math.radians(merge_angle_deg))
    spans: list[tuple[int, int]] = []
    span_scan: list[int] = []
    leaf_scan = run_scan[leaf_run]
    bounds_by_scan = np.searchsorted(leaf_scan, np.arange(len(prepared) + 1), "left")
    for i, (pts, _rng, _ang, sig) in enumerate(prepared):
        lo_leaf, hi_leaf = int(bounds_by_scan[i]), int(bounds_by_scan[i + 1])
        if lo_leaf == hi_leaf:
            continue
        base = int(offsets[i])
        moments = _Moments(pts, 1.0 / sig**2)
        sig2_cum = np.concatenate([[0.0], np.cumsum(sig**2)])
        # Merge neighbours of one run (no breakpoint between them) that are one line within the noise.
        merged: list[tuple[int, int, int, float]] = []     # run, a, b, theta
        for run_id, a, b in zip(leaf_run[lo_leaf:hi_leaf].tolist(), (leaves[lo_leaf:hi_leaf, 0] - base).tolist(),
                                (leaves[lo_leaf:hi_leaf, 1] - base).tolist()):
            theta = moments.fit(a, b)[2]
            if merged and merged[-1][0] == run_id:
                _, pa, _, ptheta = merged[-1]
                if abs(math.cos(theta - ptheta)) > cos_limit:
                    _, _, jtheta, jrms, _ = moments.fit(pa, b)
                    noise = math.sqrt((sig2_cum[b] - sig2_cum[pa]) / (b - pa))
                    if jrms < 1.2 * noise:
                        merged[-1] = (run_id, pa, b, jtheta)
                        continue
            merged.append((run_id, a, b, theta))
        for _, a, b, _ in merged:
            if b - a >= min_points:
                spans.append((a + base, b + base))
                span_scan.append(i)
    for seg, i in zip(_segments_from(all_pts, all_sig, spans, robust), span_scan):
        if seg.length_mm >= min_length_mm:
            base = int(offsets[i])
            out[i].append(Segment(seg.start - base, seg.stop - base, seg.fit, seg.p0, seg.p1))
    return out


def _runs_of(prepared: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], used: np.ndarray,
             offsets: np.ndarray, lambda_deg: float = 10.0, max_missing_beams: int = 3
             ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`breakpoints` of the scans ``used`` at once: the runs between breakpoints as K×2 spans of the
    concatenated points (``offsets``: each scan's first index), and each run's scan."""
    pts = np.concatenate([prepared[i][0] for i in used])
    rng = np.concatenate([prepared[i][1] for i in used])
    ang = np.concatenate([prepared[i][2] for i in used])
    sig = np.concatenate([prepared[i][3] for i in used])
    sizes = np.array([len(prepared[i][0]) for i in used], dtype=np.int64)
    local_start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    # neighbour pairs within a scan: pair j joins point j and j+1 of the concatenation
    pair_scan = np.repeat(np.arange(len(used)), sizes - 1)
    pair = np.concatenate([np.arange(a, a + n - 1) for a, n in zip(local_start.tolist(), sizes.tolist())])
    step = np.abs(ang[pair + 1] - ang[pair])
    lam = np.deg2rad(lambda_deg)
    r_prev = np.minimum(rng[pair], rng[pair + 1])
    dphi = np.minimum(step, lam * 0.9)
    limit = r_prev * np.sin(dphi) / np.sin(lam - dphi) + 3.0 * np.maximum(sig[pair], sig[pair + 1])
    gap = np.linalg.norm(pts[pair + 1] - pts[pair], axis=1)
    # each scan's median step (np.median's: the mean of the middle two of an even count)
    order = np.lexsort((step, pair_scan))
    counts = sizes - 1
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    s_sorted = step[order]
    lo_mid = s_sorted[first + (counts - 1) // 2]
    hi_mid = s_sorted[first + counts // 2]
    typical = np.where(counts % 2 == 1, lo_mid, (lo_mid + hi_mid) / 2.0)
    typical_pair = typical[pair_scan]
    missing = (typical_pair > 0) & (step > (max_missing_beams + 0.5) * typical_pair)
    cut = pair[(gap > limit) | missing] + 1          # a new run starts at this point
    # runs: every scan's start and its cuts, in order, to the next start
    global_start = offsets[used]
    cut_scan = pair_scan[(gap > limit) | missing]
    starts = np.concatenate([local_start, cut])
    start_scan = np.concatenate([np.arange(len(used)), cut_scan])
    order = np.lexsort((starts, start_scan))
    starts, start_scan = starts[order], start_scan[order]
    ends = np.concatenate([starts[1:], [0]])
    last_of_scan = np.concatenate([start_scan[1:] != start_scan[:-1], [True]])
    ends = np.where(last_of_scan, (local_start + sizes)[start_scan], ends)
    shift = (global_start - local_start)[start_scan]
    return np.column_stack([starts + shift, ends + shift]), used[start_scan]


def _split_all(points: np.ndarray, sigma_mm: np.ndarray, runs: np.ndarray, k_split: float, min_points: int
               ) -> np.ndarray:
    """The split step of :func:`_split` for many runs at once, level by level: K×2 leaf spans [a, b),
    sorted. A span splits at its point farthest off the chord (smoothed over 5, in noise units) when that
    exceeds ``k_split``; both halves keep the split point."""
    leaves = []
    active = runs[(runs[:, 1] - runs[:, 0]) >= min_points]
    # each point's noise threshold and coordinates, gathered once per level below
    limit = k_split * sigma_mm / math.sqrt(5.0)
    px, py = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    while len(active):
        a, b = active[:, 0], active[:, 1]
        n = b - a
        # chord through the mean of the first and last three points: one noisy end point would tilt it
        e = np.minimum(3, n // 4)
        e = np.where(e == 0, 1, e)
        p = points[a].copy()
        q = points[b - e].copy()
        for k in (1, 2):
            more = (e > k)[:, None]
            p = p + np.where(more, points[np.minimum(a + k, b - 1)], 0.0)
            q = q + np.where(more, points[np.minimum(b - e + k, b - 1)], 0.0)
        p, q = p / e[:, None], q / e[:, None]
        chord = q - p
        norm = np.hypot(chord[:, 0], chord[:, 1])
        span_id = np.repeat(np.arange(len(a)), n)
        starts = np.cumsum(n) - n
        local = np.arange(int(n.sum())) - np.repeat(starts, n)
        idx = local + a[span_id]
        dx = px[idx] - p[:, 0][span_id]
        dy = py[idx] - p[:, 1][span_id]
        tiny = norm < 1e-9
        safe = np.where(tiny, 1.0, norm)
        dist = np.abs((dx * (-chord[:, 1])[span_id] + dy * chord[:, 0][span_id]) / safe[span_id])
        if tiny.any():
            dist = np.where(tiny[span_id], np.hypot(dx, dy), dist)
        # A corner is a run of points off the chord, noise is point by point: test the distance averaged
        # over 5 neighbours against its own (√5 smaller) noise, so one 3-sigma return does not split a wall.
        padded = np.concatenate([[0.0, 0.0], dist, [0.0, 0.0]])
        window = np.lib.stride_tricks.sliding_window_view(padded, 5)
        smooth = window.sum(axis=1) / 5.0
        n_of = n[span_id]
        end = (local < 2) | (local >= n_of - 2) | (n_of < 5)
        smooth = np.where(end, dist, smooth)
        ratio = smooth / limit[idx]
        best = np.maximum.reduceat(ratio, starts)
        at_best = ratio == best[span_id]
        i = np.minimum.reduceat(np.where(at_best, local, np.iinfo(np.int64).max), starts)
        split = (best > 1.0) & (i > 0) & (i < n - 1)
        leaves.append(active[~split])
        cut = a[split] + i[split]
        children = np.concatenate([np.column_stack([cut, b[split]]), np.column_stack([a[split], cut + 1])])
        active = children[(children[:, 1] - children[:, 0]) >= min_points]
    out = np.concatenate(leaves) if leaves else np.zeros((0, 2), np.int64)
    return out[np.lexsort((out[:, 1], out[:, 0]))]


# --------------------------------------------------------------------------- 1-D edges


@dataclass(frozen=True, slots=True)
class Edge:
    """Where a boundary lies on a line: ``position`` (midpoint of the bracket), ``low``/``high`` the last
    sample of one class and the first of the other, and how many samples disagree with it."""

    position: float
    low: float
    high: float
    errors: int
    samples: int

    @property
    def width(self) -> float:
        return self.high - self.low


def edge_between(positions: np.ndarray, inside: np.ndarray, inside_is_low: bool = True) -> Edge | None:
    """The threshold t that best separates two labelled sample sets on a line.

    ``inside`` samples are expected below t (``inside_is_low``) and the others above it. Among all
    thresholds the one with the fewest misplaced samples wins, and the result is the midpoint of the gap
    between its neighbouring samples, so an edge sampled by many scans at different phases is located to a
    fraction of one sample's spacing. None if either class is empty.
    """
    pos = np.asarray(positions, dtype=float)
    lab = np.asarray(inside, dtype=bool)
    if not inside_is_low:
        pos, lab = -pos, lab
    if not lab.any() or lab.all():
        return None
    order = np.argsort(pos, kind="stable")
    pos, lab = pos[order], lab[order]
    # errors(k) with the threshold between sample k-1 and k: outside samples before k + inside samples from k.
    outside_before = np.concatenate([[0], np.cumsum(~lab)])
    inside_from = np.concatenate([np.cumsum(lab[::-1])[::-1], [0]])
    errors = outside_before + inside_from
    best = int(errors.min())
    ks = np.flatnonzero(errors == best)
    # Several equally good thresholds: take the middle one (robust to one stray sample at either end).
    k = int(ks[len(ks) // 2])
    low = pos[k - 1] if k > 0 else pos[0]
    high = pos[k] if k < len(pos) else pos[-1]
    mid = 0.5 * (low + high)
    if not inside_is_low:
        mid, low, high = -mid, -high, -low
    return Edge(float(mid), float(low), float(high), best, len(pos))


# --------------------------------------------------------------------------- orientation histograms


def dominant_axis_angle(angles_rad: np.ndarray, weights: np.ndarray, period_rad: float = np.pi / 2,
                        window_rad: float = np.deg2rad(4.0)) -> float:
    """The dominant direction of a set of line angles modulo ``period`` (π/2 for a rectangle's walls).

    A weighted circular mean of ``angle·2π/period`` around the strongest histogram peak (so lines of other
    orientations do not pull it). Returns an angle in [-period/2, period/2).
    """
    ang = np.asarray(angles_rad, dtype=float)
    w = np.asarray(weights, dtype=float)
    if len(ang) == 0:
        raise ValueError("no line angles to take a dominant direction from")
    k = 2 * np.pi / period_rad
    folded = np.mod(ang * k + np.pi, 2 * np.pi) - np.pi          # in [-π, π)
    bins = 180
    hist, edges = np.histogram(folded, bins=bins, range=(-np.pi, np.pi), weights=w)
    # circular smoothing over ±window
    half = max(1, round(window_rad * k / (2 * np.pi / bins)))
    kernel = np.ones(2 * half + 1)
    smooth = np.convolve(np.concatenate([hist[-half:], hist, hist[:half]]), kernel, mode="valid")
    peak = 0.5 * (edges[int(np.argmax(smooth))] + edges[int(np.argmax(smooth)) + 1])
    for _ in range(3):
        diff = np.mod(folded - peak + np.pi, 2 * np.pi) - np.pi
        near = np.abs(diff) < window_rad * k
        if not near.any():
            break
        peak = peak + float(np.average(diff[near], weights=w[near]))
    peak = np.mod(peak + np.pi, 2 * np.pi) - np.pi
    return float(peak / k)


def rotation_2d(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


# --------------------------------------------------------------------------- edges of openings


@dataclass(frozen=True, slots=True)
class OpeningEdge:
    """An opening's edge located on a wall plane (see :func:`opening_edge`)."""

    position: float
    low: float            # the flat bottom of the cost: the edge lies in [low, high]
    high: float
    wall_hits: int        # rays that hit the wall within ``search`` of the edge, on the wall side
    opening_rays: int     # rays that entered the opening within ``search`` of the edge
    cost: float
    thickness: float = 0.0  # the wall hypothesis that won (min_wall_mm or 0)

    @property
    def measured(self) -> bool:
        return self.wall_hits >= 4 and self.opening_rays >= 4


def _edge_costs(q: np.ndarray, r: np.ndarray, k: np.ndarray, sig: np.ndarray, rate: np.ndarray,
                grid: np.ndarray, thickness: float, cap: float = 9.0) -> np.ndarray:
    """Total misfit of the rays for each candidate edge in ``grid`` (see :func:`opening_edge`).

    The same sums as :func:`_edge_costs_dense` without its G×N arrays (see :func:`_grouped_edge_costs`).
    """
    return _grouped_edge_costs(q, r, k, sig, rate, grid, thickness, None, 1, cap)[0]


def _grouped_edge_costs(q: np.ndarray, r: np.ndarray, k: np.ndarray, sig: np.ndarray, rate: np.ndarray,
                        grid: np.ndarray, thickness: float, group: np.ndarray | None, n_groups: int,
                        cap: float = 9.0) -> np.ndarray:
    """:func:`_edge_costs` of each group of rays (``group`` per ray in [0, n_groups)): n_groups×G.

    As a function of the edge position each ray's misfit is constant but for steps (where the ray changes
    sides, starts or stops having to meet the edge face, starts counting as stopped short) and a short
    stretch where its return is within 3σ of the predicted face. Steps are accumulated by index
    (``searchsorted`` + ``cumsum``), the stretches evaluated point by point: O((N + G) log G), not O(N·G).
    """
    grid = np.asarray(grid, dtype=float)
    n_grid = len(grid)
    q = np.asarray(q, float)
    gid = np.zeros(len(q), np.int64) if group is None else np.asarray(group, np.int64)
    if n_grid == 0 or len(q) == 0:
        return np.zeros((n_groups, n_grid))
    if n_grid > 1 and grid[0] > grid[-1]:
        return _grouped_edge_costs(q, r, k, sig, rate, grid[::-1], thickness, gid, n_groups, cap)[:, ::-1]
    if cap > 9.0 or (n_grid > 1 and np.any(np.diff(grid) < 0)):
        return np.stack([_edge_costs_dense(q[gid == g], np.asarray(r)[gid == g], np.asarray(k)[gid == g],
                                           np.asarray(sig)[gid == g], np.asarray(rate)[gid == g], grid,
                                           thickness, cap) for g in range(n_groups)])
    k, sb = np.asarray(k, float), np.asarray(sig, float)
    rb = np.where(np.isfinite(r), r, 1e9)
    rate = np.asarray(rate, float)
    width = n_grid + 1
    steps = np.zeros(n_groups * width)

    def step(rays: np.ndarray | slice, lo: np.ndarray | int, hi: np.ndarray, value: np.ndarray | float) -> None:
        """Add ``value`` at grid indices [lo, hi) of each of ``rays``."""
        base = gid[rays] * width
        vals = np.broadcast_to(value, base.shape)
        steps[:] += (np.bincount(base + lo, vals, len(steps)) - np.bincount(base + hi, vals, len(steps)))

    # the wall side, u = q - e <= 0, is e >= q
    j_wall = np.searchsorted(grid, q, "left")
    step(slice(None), j_wall, np.full(len(q), n_grid), np.minimum((rb / sb) ** 2, cap))
    face = (k > 1e-6) if thickness > 0 else np.zeros(len(q), bool)
    # no face to meet: inside the opening the ray must not stop at the plane
    plain = np.flatnonzero(~face)
    at_plane = np.minimum(np.maximum(3.0 - rb[plain] / sb[plain], 0.0) ** 2, cap)
    step(plain, 0, j_wall[plain], at_plane)
    out: np.ndarray = np.zeros(n_groups * n_grid)
    fi = np.flatnonzero(face)
    if len(fi):
        qf, kf, rf, sf, rtf, jw = q[fi], k[fi], rb[fi], sb[fi], rate[fi], j_wall[fi]
        # grid value at an index in [-1, n_grid] (the ends repeated: the predicates below are masked there)
        grid_ext = np.concatenate([grid, grid[-1:], grid[:1]])

        # must meet the face within the wall (u/k * rate <= thickness): e in [q - thickness*k/rate, q)
        def must(j: np.ndarray) -> np.ndarray:
            return ((qf - grid_ext[j]) / kf) * rtf <= thickness

        j_must = np.minimum(np.searchsorted(grid, qf - thickness * kf / rtf, "left"), jw)
        # the exact float boundary (the estimate is off by one rounding at most)
        j_must = np.where((j_must < jw) & ~must(j_must), j_must + 1, j_must)
        j_must = np.where((j_must > 0) & must(j_must - 1), j_must - 1, j_must)
        # there: the capped face misfit; a constant cap but near the predicted face
        step(fi, j_must, jw, cap)
        lo = np.maximum(np.searchsorted(grid, qf - kf * (rf + 3.0 * sf), "left") - 1, j_must)
        hi = np.minimum(np.searchsorted(grid, qf - kf * (rf - 3.0 * sf), "right") + 1, jw)
        span = np.maximum(hi - lo, 0)
        if span.any():
            ray = np.repeat(np.arange(len(fi)), span)
            j = np.arange(int(span.sum())) - np.repeat(np.cumsum(span) - span, span) + np.repeat(lo, span)
            pred = (qf[ray] - grid[j]) / kf[ray]
            val = np.minimum(((rf[ray] - pred) / sf[ray]) ** 2, cap) - cap
            out = np.bincount(gid[fi][ray] * n_grid + j, val, len(out))

        # beyond the wall's depth: a return short of the face but inside the wall is a (capped) misfit
        def short(j: np.ndarray) -> np.ndarray:
            return rf < (qf - grid_ext[j]) / kf - 3.0 * sf

        j_short = np.minimum(np.searchsorted(grid, qf - kf * (rf + 3.0 * sf), "left"), j_must)
        j_short = np.where((j_short > 0) & ~short(j_short - 1), j_short - 1, j_short)
        j_short = np.where((j_short < j_must) & short(j_short), j_short + 1, j_short)
        eligible = ~(rf * rtf > thickness)
        step(fi[eligible], 0, j_short[eligible], cap)
    return np.cumsum(steps.reshape(n_groups, width), axis=1)[:, :n_grid] + out.reshape(n_groups, n_grid)


def _edge_costs_dense(q: np.ndarray, r: np.ndarray, k: np.ndarray, sig: np.ndarray, rate: np.ndarray,
                      grid: np.ndarray, thickness: float, cap: float = 9.0) -> np.ndarray:
    """:func:`_edge_costs` evaluated directly on the G×N grid (the reference the fast form is tested
    against)."""
    u = q[None, :] - grid[:, None]                          # G×N, > 0: the ray crossed inside the opening
    rb = np.where(np.isfinite(r), r, 1e9)[None, :]
    sb = sig[None, :]
    wall_side = np.minimum((rb / sb) ** 2, cap)
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = np.where(k[None, :] > 1e-6, u / k[None, :], np.inf)
    # a return that is clearly a surface at the plane, inside the opening: unlikely if nothing is there
    at_plane = np.minimum(np.maximum(3.0 - rb / sb, 0.0) ** 2, cap)
    if thickness > 0:
        face_depth = np.where(np.isfinite(pred), pred, np.inf) * rate[None, :]
        must_hit = face_depth <= thickness                 # the edge face is met inside any wall
        finite_pred = np.where(np.isfinite(pred), pred, 0.0)
        on_face = np.minimum(((rb - finite_pred) / sb) ** 2, cap)
        stopped_deep = rb * rate[None, :] > thickness        # stopped beyond the wall: something else
        short = (rb < finite_pred - 3.0 * sb) & ~stopped_deep
        maybe = np.where(short, on_face, 0.0)
        open_side = np.where(must_hit, on_face, np.where(np.isfinite(pred), maybe, at_plane))
    else:
        open_side = at_plane
    return np.where(u <= 0, wall_side, open_side).sum(axis=1)


def opening_edge(q: np.ndarray, r: np.ndarray, k: np.ndarray, sigma: np.ndarray, coarse: float,
                 search: float = 150.0, step: float = 0.5, depth_rate: np.ndarray | None = None,
                 min_wall_mm: float = 40.0) -> OpeningEdge | None:
    """Where a wall ends and an opening begins, from the rays that cross the wall's plane near the edge.

    ``q``: each ray's crossing point on the wall plane, along the axis across the edge, increasing into the
    opening (the wall is at q < edge); ``r``: measured range minus the range to that crossing (≈ 0 for a
    wall return, larger for a ray that went through, +inf for no return); ``k``: how fast the ray, past the
    plane, moves back toward the wall side along q per mm of range (> 0: it will meet the edge's face, the
    jamb of a door or the soffit of its lintel); ``depth_rate``: how fast it goes deeper through the wall;
    ``sigma``: range noise.

    A ray crossing at u = q − e > 0 inside the opening that moves back at rate k meets the edge face
    u / k further on. Two hypotheses are scored, each ray's misfit a truncated square in noise units:

    * **a wall with depth** (at least ``min_wall_mm``): where the face is met within that depth the return
      must be there; beyond it, a return short of the face that is still inside the wall is a misfit and
      anything else is allowed (past the wall, e.g. the opened leaf of an outward door);
    * **a thin wall**: rays inside the opening must go through.

    On the wall side every ray must return at the plane. The edge is the best position of the better
    hypothesis on a fine grid (the middle of its flat minimum), so returns from the jamb pin the edge
    instead of biasing it, and an edge sampled by many scans is located to a fraction of the beam
    spacing. Rays stopped short of the plane (occluded) must be left out by the caller. None if there are
    no rays near ``coarse``.
    """
    q = np.asarray(q, float)
    near = np.abs(q - coarse) <= search
    if np.count_nonzero(near) < 2:
        return None
    q, r, k, sig = q[near], np.asarray(r, float)[near], np.asarray(k, float)[near], np.asarray(sigma, float)[near]
    rate = np.ones(len(q)) if depth_rate is None else np.maximum(np.asarray(depth_rate, float)[near], 1e-3)

    def flat_bounds(grid: np.ndarray, cost: np.ndarray) -> tuple[float, float, float]:
        i_min = int(np.argmin(cost))
        best_c = float(cost[i_min])
        lo_i = hi_i = i_min
        while lo_i > 0 and cost[lo_i - 1] <= best_c + 0.5:
            lo_i -= 1
        while hi_i < len(grid) - 1 and cost[hi_i + 1] <= best_c + 0.5:
            hi_i += 1
        return float(grid[lo_i]), float(grid[hi_i]), best_c

    # coarse to fine: a 2 mm grid over the whole search, then ``step`` around its best
    coarse_step = max(2.0, step)
    grid = np.arange(coarse - search, coarse + search + coarse_step / 2, coarse_step)
    best_cost, best_thickness, best_grid = np.inf, 0.0, grid
    for thickness in (min_wall_mm, 0.0):
        cost = _edge_costs(q, r, k, sig, rate, grid, thickness)
        if cost.min() < best_cost:
            best_cost, best_thickness, best_costs = float(cost.min()), thickness, cost
    low, high, _ = flat_bounds(best_grid, best_costs)
    fine = np.arange(low - 2 * coarse_step, high + 2 * coarse_step + step / 2, step)
    fine_cost = _edge_costs(q, r, k, sig, rate, fine, best_thickness)
    low, high, best_cost = flat_bounds(fine, fine_cost)
    edge = 0.5 * (low + high)
    hits = int(np.count_nonzero((q < edge) & (np.abs(r) < 3.0 * sig)))
    through = int(np.count_nonzero((q > edge) & ((r > 3.0 * sig) | ~np.isfinite(r))))
    return OpeningEdge(edge, low, high, hits, through, best_cost, best_thickness)
