"""Planar-symmetry likelihood (paper IV-C, after Podolak et al. 2006) with ``scipy.spatial.cKDTree``.

A candidate plane (a line, for 2-D points) splits the points into two sides; each point is mirrored
through the plane and counts as matched when a measured point lies within ``tolerance_mm`` of its mirror
image (paper eq. 6). Points closer to the plane than half the tolerance would match themselves, so they
are left out of the count. The likelihood is the matched fraction.

:func:`find_symmetry` scans a coarse set of candidate planes (by default a grid of directions and offsets
around the centroid), all scored with one batched KD-tree query, and refines the best few with the
particle search of ``modelers.particle``. Works for 2-D points (a face's symmetry line) and 3-D points
(a cylinder's symmetry plane) alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from headrig.modelers.particle import maximise


@dataclass(frozen=True, slots=True, eq=False)
class Symmetry:
    """Mirror plane/line ``normal · p = offset_mm`` and its likelihood (matched fraction, 0…1)."""

    normal: np.ndarray
    offset_mm: float
    score: float

    def mirror(self, points: np.ndarray) -> np.ndarray:
        return mirror_points(points, self.normal, self.offset_mm)


def mirror_points(points: np.ndarray, normal: np.ndarray, offset_mm: float) -> np.ndarray:
    """Mirror N×D points through the plane ``normal · p = offset`` (normal of unit length)."""
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    return p - 2.0 * np.outer(p @ n - offset_mm, n)


class SymmetryScorer:
    """Scores many candidate planes against one point set with a single KD-tree.

    ``max_eval_points`` mirrored points (a random subset) are looked up per candidate; the tree holds all
    points, so the subset only costs precision, not matches.
    """

    def __init__(self, points: np.ndarray, tolerance_mm: float, rng: np.random.Generator,
                 max_eval_points: int = 600) -> None:
        self.points = np.asarray(points, dtype=np.float64)
        self.tolerance_mm = float(tolerance_mm)
        self.tree = cKDTree(self.points)
        if len(self.points) > max_eval_points:
            self.eval_points = self.points[rng.choice(len(self.points), max_eval_points, replace=False)]
        else:
            self.eval_points = self.points
        self.evaluations = 0
        self._grid = self._distance_grid() if self.points.shape[1] == 2 else None

    #: cells of the 2-D distance grid per tolerance (the match test is exact to ~0.15 tolerance)
    GRID_CELLS_PER_TOLERANCE = 5
    GRID_MAX_CELLS = 4_000_000

    def _distance_grid(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """For 2-D points, the distance from every cell of a fine grid to the nearest point (an exact
        Euclidean distance transform): one array lookup per mirrored point instead of a KD-tree query,
        which dominated face reconstruction. None when the points spread too far for a grid."""
        import cv2

        if len(self.points) == 0:
            return None
        cell = self.tolerance_mm / self.GRID_CELLS_PER_TOLERANCE
        lo = self.points.min(axis=0) - self.tolerance_mm - cell
        shape = np.ceil((self.points.max(axis=0) + self.tolerance_mm + cell - lo) / cell).astype(int) + 1
        if shape[0] * shape[1] > self.GRID_MAX_CELLS:
            return None
        occupied = np.full((shape[1], shape[0]), 255, np.uint8)
        ij = np.floor((self.points - lo) / cell).astype(int)
        occupied[ij[:, 1], ij[:, 0]] = 0
        distance = cv2.distanceTransform(occupied, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * cell
        return distance, lo, cell

    def _matched(self, mirrored: np.ndarray) -> np.ndarray:
        """Whether a measured point lies within the tolerance of each mirrored point."""
        if self._grid is not None:
            distance, lo, cell = self._grid
            ij = np.floor((mirrored - lo) / cell).astype(np.int64)
            h, w = distance.shape
            inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
            out = np.zeros(len(mirrored), bool)
            # a cell's distance is its corner's to the nearest point's corner: within ~0.15 tolerance
            out[inside] = distance[ij[inside, 1], ij[inside, 0]] <= self.tolerance_mm
            return out
        d, _ = self.tree.query(mirrored, k=1, distance_upper_bound=self.tolerance_mm)
        return np.isfinite(d)

    def scores(self, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Matched fraction for each candidate: ``normals`` C×D (unit rows), ``offsets`` C."""
        n = np.atleast_2d(np.asarray(normals, dtype=np.float64))
        rho = np.asarray(offsets, dtype=np.float64).reshape(-1)
        p = self.eval_points
        signed = p @ n.T - rho  # M×C
        mirrored = p[None, :, :] - 2.0 * signed.T[:, :, None] * n[:, None, :]  # C×M×D
        matched = self._matched(mirrored.reshape(-1, p.shape[1])).reshape(len(n), len(p))
        counted = np.abs(signed.T) > 0.5 * self.tolerance_mm
        self.evaluations += len(n)
        return (matched & counted).sum(axis=1) / max(len(p), 1)


def direction_grid(dimensions: int, count: int) -> np.ndarray:
    """Roughly uniform unit directions modulo sign: a half circle (2-D) or a Fibonacci hemisphere (3-D)."""
    if dimensions == 2:
        phi = np.arange(count) * np.pi / count
        return np.column_stack([np.cos(phi), np.sin(phi)])
    if dimensions != 3:
        raise ValueError(f"symmetry search needs 2-D or 3-D points, found {dimensions}-D")
    k = np.arange(count) + 0.5
    z = k / count  # upper hemisphere only: a plane's normal and its negation are the same plane
    r = np.sqrt(1 - z * z)
    golden = np.pi * (3 - np.sqrt(5))
    return np.column_stack([r * np.cos(golden * k), r * np.sin(golden * k), z])


def _normalise(p: np.ndarray, dims: int) -> np.ndarray:
    out = p.copy()
    n = np.linalg.norm(out[:, :dims], axis=1, keepdims=True)
    n = np.maximum(n, 1e-12)
    out[:, :dims] /= n
    out[:, dims] /= n[:, 0]
    return out


def find_symmetry(points: np.ndarray, rng: np.random.Generator, *, tolerance_mm: float = 4.0,
                  normals: np.ndarray | None = None, directions: int = 60, offsets: int = 9,
                  offset_range: float = 0.2, refine_top: int = 3, iterations: int = 12,
                  particles: int = 16, max_eval_points: int = 600) -> Symmetry | None:
    """The plane (or 2-D line) of best mirror symmetry of ``points`` (N×2 or N×3, mm).

    Candidates: each of ``normals`` (default :func:`direction_grid` with ``directions`` entries) at
    ``offsets`` offsets spread over ± ``offset_range`` of the points' extent along it, centred on the
    median. The ``refine_top`` best are refined by particle search over (normal, offset).
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 10:
        return None
    dims = pts.shape[1]
    scorer = SymmetryScorer(pts, tolerance_mm, rng, max_eval_points)
    cand = direction_grid(dims, directions) if normals is None else np.atleast_2d(normals).astype(float)
    cand = cand / np.linalg.norm(cand, axis=1, keepdims=True)
    proj = pts @ cand.T  # N×C
    centre = np.median(proj, axis=0)
    extent = np.percentile(proj, 95, axis=0) - np.percentile(proj, 5, axis=0)
    steps = np.linspace(-offset_range, offset_range, offsets) if offsets > 1 else np.zeros(1)
    all_normals = np.repeat(cand, len(steps), axis=0)
    all_offsets = (centre[:, None] + extent[:, None] * steps[None, :]).reshape(-1)
    coarse = scorer.scores(all_normals, all_offsets)
    order = np.argsort(-coarse)
    picked: list[int] = []
    for i in order:  # distinct starting planes: skip near-duplicates of ones already picked
        if all(abs(all_normals[i] @ all_normals[j]) < 0.995 or
               abs(all_offsets[i] - all_offsets[j]) > 4 * tolerance_mm for j in picked):
            picked.append(int(i))
        if len(picked) >= refine_top:
            break
    if not picked:
        return None

    def score(p: np.ndarray) -> np.ndarray:
        return scorer.scores(p[:, :dims], p[:, dims])

    best: Symmetry | None = None
    angle_step = np.pi / max(directions, 1)
    for i in picked:
        start = np.append(all_normals[i], all_offsets[i])
        sigma = np.append(np.full(dims, angle_step / 2), tolerance_mm)
        init = start + rng.standard_normal((particles, dims + 1)) * sigma
        init[0] = start
        res = maximise(score, _normalise(init, dims), sigma, iterations, rng, shrink=0.8,
                       constrain=lambda p: _normalise(p, dims), patience=5)
        if best is None or res.score > best.score:
            best = Symmetry(res.params[:dims].copy(), float(res.params[dims]), float(res.score))
    return best


def symmetry_score(points: np.ndarray, normal: np.ndarray, offset_mm: float, tolerance_mm: float = 4.0,
                   rng: np.random.Generator | None = None, max_eval_points: int = 5000) -> float:
    """The matched fraction of ``points`` for one mirror plane (convenience for tests and reports)."""
    scorer = SymmetryScorer(points, tolerance_mm, rng or np.random.default_rng(0), max_eval_points)
    return float(scorer.scores(np.asarray(normal, float)[None], np.array([offset_mm]))[0])
