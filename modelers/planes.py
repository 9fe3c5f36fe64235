"""Plane segment finder and rectangle finder (paper IV-B and IV-D), as particle filters.

Both maximise the paper's soft score ``v = Σ exp(−0.02 d²)`` (d in millimetres, i.e. a Gaussian kernel with
σ = 5 mm): for a plane, d is each point's distance to the plane; for a rectangle, each point's distance to
the rectangle's outline. The particle search (``modelers.particle``) finds the maximum; a least-squares
refit on the points that agree with it then gives RANSAC-level accuracy at a fraction of the cost
(reference note §3.3: 25 ms vs 117 ms for 3 000 points).

All lengths are millimetres. Points are N×3 (planes) or N×2 (rectangles) float arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from headrig.modelers.particle import maximise

#: The paper's likelihood factor: exp(−0.02 d²) with d in mm.
SCORE_FACTOR = 0.02


def soft_score(distances_mm: np.ndarray, axis: int = -1, factor: float = SCORE_FACTOR) -> np.ndarray:
    """``Σ exp(−0.02 d²)`` along ``axis`` (``factor`` replaces 0.02 for a wider kernel while annealing)."""
    d = np.asarray(distances_mm)
    return np.exp(-factor * d * d).sum(axis=axis)


# --------------------------------------------------------------------------- planes


@dataclass(frozen=True, slots=True, eq=False)
class Plane:
    """``normal · p = offset_mm`` with a unit normal; ``inliers`` indexes the points that support it."""

    normal: np.ndarray
    offset_mm: float
    inliers: np.ndarray
    score: float
    rms_mm: float
    band_mm: float = 12.0

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Signed distances (mm) of N×3 points from the plane."""
        return np.asarray(points, dtype=np.float64) @ self.normal - self.offset_mm

    def project(self, points: np.ndarray) -> np.ndarray:
        """N×3 points moved onto the plane along its normal."""
        p = np.asarray(points, dtype=np.float64)
        return p - np.outer(p @ self.normal - self.offset_mm, self.normal)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _normalise_plane_particles(p: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(p[:, :3], axis=1, keepdims=True)
    n = np.maximum(n, 1e-12)
    out = p.copy()
    out[:, :3] /= n
    out[:, 3] /= n[:, 0]
    return out


def plane_from_points_svd(points: np.ndarray, containing: np.ndarray | None = None
                          ) -> tuple[np.ndarray, float, float]:
    """Total-least-squares plane of N×3 points: (unit normal, offset, rms distance).

    With ``containing`` (a unit direction), the best plane that contains that direction.
    """
    p = np.asarray(points, dtype=np.float64)
    centre = p.mean(axis=0)
    d = p - centre
    if containing is not None:
        a = np.asarray(containing, float) / np.linalg.norm(containing)
        d = d - np.outer(d @ a, a)
        _, s, vt = np.linalg.svd(d, full_matrices=False)
        normal = vt[-2] - (vt[-2] @ a) * a  # vt[-1] is the (removed) axis itself
        normal /= np.linalg.norm(normal)
        rms = float(np.sqrt(np.mean((d @ normal) ** 2)))
        return normal, float(normal @ centre), rms
    _, s, vt = np.linalg.svd(d, full_matrices=False)
    normal = vt[-1]
    rms = float(s[-1] / np.sqrt(max(len(p), 1)))
    return normal, float(normal @ centre), rms


def find_plane(points: np.ndarray, rng: np.random.Generator, *, particles: int = 40, iterations: int = 25,
               max_points: int = 3000, inlier_mm: float = 12.0, normal_hint: np.ndarray | None = None,
               max_tilt_deg: float | None = None, min_inliers: int = 30,
               containing: np.ndarray | None = None, adaptive_band: bool = False,
               max_band_mm: float | None = None) -> Plane | None:
    """The plane segment finder: the plane maximising ``Σ exp(−0.02 d²)`` over ``points`` (N×3 mm).

    Particles start from random point triples (so each starts on a plane the data supports) and are
    annealed; the winner is refitted by SVD on the points within ``inlier_mm`` of it. With
    ``normal_hint`` and ``max_tilt_deg`` only planes whose normal is within that angle of the hint (either
    sign) are considered; with ``containing`` (a direction) only planes containing that direction within
    ``max_tilt_deg`` (default 5°), e.g. vertical planes for walls and furniture fronts. ``None`` if fewer
    than ``min_inliers`` points support the best plane. With ``adaptive_band`` the inlier band widens
    (up to ``max_band_mm``, default 5× ``inlier_mm``) to 2.5 robust standard deviations of the points around the plane, so a cloud
    made thick by depth noise is taken as one plane instead of several slices.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < max(3, min_inliers):
        return None
    sample = pts if len(pts) <= max_points else pts[rng.choice(len(pts), max_points, replace=False)]
    hint = None if normal_hint is None else np.asarray(normal_hint, float) / np.linalg.norm(normal_hint)
    cos_limit = None if max_tilt_deg is None else float(np.cos(np.radians(max_tilt_deg)))
    axis = None if containing is None else np.asarray(containing, float) / np.linalg.norm(containing)
    sin_limit = float(np.sin(np.radians(5.0 if max_tilt_deg is None else max_tilt_deg)))

    def admissible(normals: np.ndarray) -> np.ndarray:
        ok = np.ones(len(normals), bool)
        if hint is not None and cos_limit is not None:
            ok &= np.abs(normals @ hint) >= cos_limit
        if axis is not None:
            ok &= np.abs(normals @ axis) <= sin_limit
        return ok

    # Seeds: planes through random point triples, keeping the admissible ones (try a few rounds).
    seeds: list[np.ndarray] = []
    for _ in range(20):
        tri = sample[rng.integers(0, len(sample), size=(particles * 4, 3))]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        good = np.linalg.norm(normals, axis=1) > 1e-6
        normals = _unit_rows(normals[good])
        if axis is not None:  # make every seed contain the axis: project its normal
            normals = _unit_rows(normals - np.outer(normals @ axis, axis))
        ok = admissible(normals)
        normals, base = normals[ok], tri[good][ok, 0]
        seeds.extend(np.column_stack([normals, np.einsum("ij,ij->i", normals, base)]))
        if len(seeds) >= particles:
            break
    if not seeds:
        return None
    initial = np.asarray(seeds[:particles])

    extent = float(np.ptp(sample, axis=0).max())
    sigma = np.array([0.05, 0.05, 0.05, max(5.0, 0.01 * extent)])

    def constrain(p: np.ndarray) -> np.ndarray:
        if axis is not None:
            p = p.copy()
            p[:, :3] -= np.outer(p[:, :3] @ axis, axis)
        return _normalise_plane_particles(p)

    # Kernel annealing: with a noisy (thick) cloud a first pass with a kernel about as wide as the
    # refit band centres the plane in the slab; the paper's exp(−0.02 d²) then sharpens it.
    params = initial
    kernels = [5.0] if inlier_mm <= 15.0 else [inlier_mm / 2.0, 5.0]
    for kernel_mm in kernels:
        factor = SCORE_FACTOR * (5.0 / kernel_mm) ** 2

        def score(p: np.ndarray, factor: float = factor) -> np.ndarray:
            d = p[:, :3] @ sample.T - p[:, 3:4]
            return np.where(admissible(p[:, :3]), soft_score(d, axis=1, factor=factor), -np.inf)

        result = maximise(score, params, sigma, iterations, rng, shrink=0.8,
                          min_sigma=np.array([0.002, 0.002, 0.002, 0.5]), constrain=constrain, patience=8)
        params = np.repeat(result.params[None, :], len(initial), axis=0)
        params[1:] += rng.standard_normal((len(initial) - 1, 4)) * sigma * 0.3
        params = constrain(params)
    normal, offset = result.params[:3], float(result.params[3])
    # Refit on the inliers of the whole cloud (twice: the refit plane can gather a few more).
    band = inlier_mm
    for _ in range(2):
        if adaptive_band:
            near = pts @ normal - offset
            near = near[np.abs(near) < 5 * inlier_mm]
            if len(near) >= min_inliers:
                mad = float(np.median(np.abs(near - np.median(near)))) * 1.4826
                band = float(np.clip(2.5 * mad, inlier_mm, max_band_mm or 5 * inlier_mm))
        inliers = np.flatnonzero(np.abs(pts @ normal - offset) < band)
        if len(inliers) < max(3, min_inliers):
            return None
        new_normal, new_offset, _ = plane_from_points_svd(pts[inliers], axis)
        if not admissible(new_normal[None])[0]:
            break
        if new_normal @ normal < 0:
            new_normal, new_offset = -new_normal, -new_offset
        normal, offset = new_normal, new_offset
    inliers = np.flatnonzero(np.abs(pts @ normal - offset) < band)
    if len(inliers) < max(3, min_inliers):
        return None
    rms = float(np.sqrt(np.mean((pts[inliers] @ normal - offset) ** 2)))
    return Plane(normal, offset, inliers, float(soft_score(pts @ normal - offset)), rms, band)


def find_planes(points: np.ndarray, rng: np.random.Generator, max_planes: int = 4, min_inliers: int = 50,
                **kwargs: object) -> list[Plane]:
    """Several planes, found one after another on the points the previous ones did not explain.

    Each returned plane's ``inliers`` index the original ``points``.
    """
    pts = np.asarray(points, dtype=np.float64)
    remaining = np.arange(len(pts))
    planes: list[Plane] = []
    for _ in range(max_planes):
        if len(remaining) < min_inliers:
            break
        plane = find_plane(pts[remaining], rng, min_inliers=min_inliers, **kwargs)  # type: ignore[arg-type]
        if plane is None:
            break
        planes.append(Plane(plane.normal, plane.offset_mm, remaining[plane.inliers], plane.score,
                            plane.rms_mm, plane.band_mm))
        remaining = np.setdiff1d(remaining, remaining[plane.inliers], assume_unique=True)
    return planes


def plane_inverse_depth(points_cam: np.ndarray, iterations: int = 3) -> tuple[np.ndarray, float] | None:
    """Plane of N×3 camera-frame points (optical frame, z forward) fitted where stereo noise is isotropic.

    Stereo depth errors lie along the viewing rays and grow with z², so a total-least-squares normal tilts
    towards the rays. In inverse depth the noise is uniform: ``n·p = ρ`` becomes the linear
    ``1/z = (nx·x/z + ny·y/z + nz)/ρ``, fitted here by (Huber-reweighted) least squares. Returns
    (unit normal facing the camera, offset) in the camera frame, or None for a degenerate set.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    p = p[p[:, 2] > 1e-6]
    if len(p) < 6:
        return None
    a = np.column_stack([p[:, 0] / p[:, 2], p[:, 1] / p[:, 2], np.ones(len(p))])
    w_target = 1.0 / p[:, 2]
    weights = np.ones(len(p))
    coef = None
    for _ in range(max(1, iterations)):
        sw = np.sqrt(weights)
        coef, *_ = np.linalg.lstsq(a * sw[:, None], w_target * sw, rcond=None)
        resid = a @ coef - w_target
        scale = 1.4826 * float(np.median(np.abs(resid))) + 1e-12
        r = np.abs(resid) / (1.5 * scale)
        weights = np.where(r <= 1.0, 1.0, 1.0 / np.maximum(r, 1e-12))
    assert coef is not None
    norm = float(np.linalg.norm(coef))
    if norm < 1e-12:
        return None
    normal = coef / norm
    offset = 1.0 / norm
    # n·p = ρ with ρ > 0 here, i.e. the normal points away from the camera; flip it to face the camera.
    return -normal, -offset


def intersect_rays(origins: np.ndarray, points: np.ndarray, normal: np.ndarray, offset_mm: float
                   ) -> np.ndarray:
    """Where the rays from ``origins`` (N×3 or 3) through ``points`` (N×3) meet the plane.

    A stereo point's image position is precise and its depth is not: moving it along its own viewing ray
    onto a known plane discards the depth error (NaN rows for rays parallel to the plane).
    """
    o = np.broadcast_to(np.asarray(origins, dtype=np.float64), np.shape(points))
    d = np.asarray(points, dtype=np.float64) - o
    n = np.asarray(normal, dtype=np.float64)
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offset_mm - o @ n) / denom
    t = np.where(np.abs(denom) > 1e-9, t, np.nan)
    return o + d * t[:, None]


def merge_slices(planes: list[Plane], max_angle_deg: float = 3.0) -> list[Plane]:
    """Merge planes that are slices of one noisy slab (parallel, offsets within their bands); the
    first (strongest) plane of each group keeps its parameters and gathers the others' inliers."""
    out: list[Plane] = []
    cos_limit = float(np.cos(np.radians(max_angle_deg)))
    for plane in planes:
        for i, kept in enumerate(out):
            c = float(plane.normal @ kept.normal)
            offset = plane.offset_mm if c > 0 else -plane.offset_mm
            if abs(c) >= cos_limit and abs(offset - kept.offset_mm) < kept.band_mm + plane.band_mm:
                out[i] = Plane(kept.normal, kept.offset_mm, np.union1d(kept.inliers, plane.inliers),
                               kept.score + plane.score, kept.rms_mm, max(kept.band_mm, plane.band_mm))
                break
        else:
            out.append(plane)
    return out


def plane_axes(normal: np.ndarray, up: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Two in-plane unit axes (u, v): v is ``up`` projected into the plane when that is defined
    (so v points "up the face" and u runs horizontally), otherwise any orthonormal pair."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    ref = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    v = ref - (ref @ n) * n
    if np.linalg.norm(v) < 0.2:
        alt = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        v = alt - (alt @ n) * n
    v /= np.linalg.norm(v)
    u = np.cross(v, n)
    return u, v


def to_plane_2d(points: np.ndarray, origin: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """N×3 points → N×2 coordinates along the in-plane axes (u, v) from ``origin``."""
    d = np.asarray(points, dtype=np.float64) - origin
    return np.column_stack([d @ u, d @ v])


def largest_segment(points_2d: np.ndarray, cell_mm: float = 20.0, gap_cells: int = 2) -> np.ndarray:
    """Indices of the points in the largest connected region of the 2-D points (a plane *segment*).

    Points are binned on a ``cell_mm`` grid; occupied cells closer than ``gap_cells`` join one region.
    Separates e.g. a furniture front from a coplanar strip of wall far away.
    """
    p = np.asarray(points_2d, dtype=np.float64)
    if len(p) == 0:
        return np.zeros(0, dtype=np.intp)
    lo = p.min(axis=0)
    ij = np.floor((p - lo) / cell_mm).astype(np.int64)
    h, w = int(ij[:, 1].max()) + 1, int(ij[:, 0].max()) + 1
    if h * w > 25_000_000:
        return np.arange(len(p))
    grid: np.ndarray = np.zeros((h, w), np.uint8)
    grid[ij[:, 1], ij[:, 0]] = 255
    if gap_cells > 0:
        kernel = np.ones((2 * gap_cells + 1, 2 * gap_cells + 1), np.uint8)
        grid = cv2.dilate(grid, kernel)
    count, labels, _stats, _ = cv2.connectedComponentsWithStats(grid, connectivity=8)
    if count <= 2:
        return np.arange(len(p))
    point_labels = labels[ij[:, 1], ij[:, 0]]
    sizes = np.bincount(point_labels, minlength=count)
    sizes[0] = 0
    return np.flatnonzero(point_labels == int(np.argmax(sizes)))


def extremal_contour_points(points_2d: np.ndarray, strip_mm: float, isolation_mm: float = 15.0,
                            min_neighbours: int = 3, depth_mm: float = 6.0) -> np.ndarray:
    """Indices of the outline points of a 2-D point set: in each ``strip_mm`` strip across x (and across
    y), the points within ``depth_mm`` of the strip's extreme ends. Interior texture (door gaps, print)
    is dropped, and a stray cluster only affects its own strips. Isolated points are ignored."""
    from scipy.spatial import cKDTree

    p = np.asarray(points_2d, dtype=np.float64)
    if len(p) < 4:
        return np.arange(len(p))
    counts = cKDTree(p).query_ball_point(p, isolation_mm, return_length=True)
    solid = np.flatnonzero(counts > min_neighbours)
    if len(solid) < 4:
        solid = np.arange(len(p))
    q = p[solid]
    keep = np.zeros(len(q), bool)
    for along, across in ((0, 1), (1, 0)):
        strip = np.floor((q[:, across] - q[:, across].min()) / strip_mm).astype(np.int64)
        n_strips = int(strip.max()) + 1
        lo = np.full(n_strips, np.inf)
        hi = np.full(n_strips, -np.inf)
        np.minimum.at(lo, strip, q[:, along])
        np.maximum.at(hi, strip, q[:, along])
        keep |= (q[:, along] <= lo[strip] + depth_mm) | (q[:, along] >= hi[strip] - depth_mm)
    return solid[keep]


def hull_contour_points(points_2d: np.ndarray, band_mm: float, isolation_mm: float = 15.0,
                        min_neighbours: int = 4) -> np.ndarray:
    """Indices of the points within ``band_mm`` of the convex hull's boundary (the outline of a convex
    shape such as a rectangle even where one side is missing). Isolated points (fewer than
    ``min_neighbours`` within ``isolation_mm``) are ignored so one outlier cannot inflate the hull."""
    from scipy.spatial import ConvexHull, QhullError, cKDTree

    p = np.asarray(points_2d, dtype=np.float64)
    if len(p) < 4:
        return np.arange(len(p))
    counts = cKDTree(p).query_ball_point(p, isolation_mm, return_length=True)
    solid = np.flatnonzero(counts > min_neighbours)
    if len(solid) < 4:
        solid = np.arange(len(p))
    try:
        hull = ConvexHull(p[solid])
    except QhullError:
        return solid
    # hull.equations rows: (nx, ny, c) with n·p + c <= 0 inside; distance to the boundary = min over edges.
    eq = hull.equations
    dist = -(p[solid] @ eq[:, :2].T + eq[:, 2])
    return solid[dist.min(axis=1) <= band_mm]


def segment_labels(points_2d: np.ndarray, cell_mm: float, gap_cells: int) -> np.ndarray:
    """Connected-region label of each 2-D point (as in :func:`largest_segment`; labels from 1)."""
    p = np.asarray(points_2d, dtype=np.float64)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    lo = p.min(axis=0)
    ij = np.floor((p - lo) / cell_mm).astype(np.int64)
    h, w = int(ij[:, 1].max()) + 1, int(ij[:, 0].max()) + 1
    if h * w > 25_000_000:
        return np.ones(len(p), dtype=np.int64)
    grid: np.ndarray = np.zeros((h, w), np.uint8)
    grid[ij[:, 1], ij[:, 0]] = 255
    if gap_cells > 0:
        grid = cv2.dilate(grid, np.ones((2 * gap_cells + 1, 2 * gap_cells + 1), np.uint8))
    _, labels = cv2.connectedComponents(grid, connectivity=8)
    return labels[ij[:, 1], ij[:, 0]].astype(np.int64)


def segment_containing(points_2d: np.ndarray, targets_2d: np.ndarray, cell_mm: float, gap_cells: int
                       ) -> np.ndarray:
    """Indices of the connected region whose convex hull holds most of ``targets_2d`` (e.g. where the
    wearer's gaze met the plane); the largest region when no hull holds any."""
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points_2d, dtype=np.float64)
    labels = segment_labels(p, cell_mm, gap_cells)
    if len(p) == 0:
        return np.zeros(0, dtype=np.intp)
    ids, sizes = np.unique(labels, return_counts=True)
    best_id, best_key = ids[int(np.argmax(sizes))], (0, 0)
    t = np.atleast_2d(np.asarray(targets_2d, dtype=np.float64))
    for lab, size in zip(ids, sizes):
        if size < 4 or len(t) == 0:
            continue
        try:
            eq = ConvexHull(p[labels == lab]).equations
        except QhullError:
            continue
        inside = int(np.sum(np.all(t @ eq[:, :2].T + eq[:, 2] <= cell_mm, axis=1)))
        if (inside, size) > best_key and inside > 0:
            best_id, best_key = lab, (inside, int(size))
    return np.flatnonzero(labels == best_id)


def contour_points(points_2d: np.ndarray, cell_mm: float = 3.0, close_cells: int = 3,
                   band_mm: float | None = None) -> np.ndarray:
    """Indices of the points on the outer contour of a 2-D point set (texture inside is dropped).

    The points are drawn on a ``cell_mm`` grid, closed morphologically; the outer contour of the biggest
    blob is traced (``cv2.findContours``) and the points within ``band_mm`` of it kept. (A shape open on
    one side lets the contour run inside; for convex shapes :func:`hull_contour_points` avoids that.)
    """
    p = np.asarray(points_2d, dtype=np.float64)
    if len(p) < 3:
        return np.arange(len(p))
    band = 2.0 * cell_mm if band_mm is None else band_mm
    pad = close_cells + 2
    lo = p.min(axis=0) - pad * cell_mm
    ij = np.floor((p - lo) / cell_mm).astype(np.int64)
    h, w = int(ij[:, 1].max()) + pad + 1, int(ij[:, 0].max()) + pad + 1
    if h * w > 16_000_000:
        return np.arange(len(p))
    grid: np.ndarray = np.zeros((h, w), np.uint8)
    grid[ij[:, 1], ij[:, 0]] = 255
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_cells + 1, 2 * close_cells + 1))
    grid = cv2.morphologyEx(grid, cv2.MORPH_CLOSE, kernel)
    contours, _ = cv2.findContours(grid, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.arange(len(p))
    outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    outline_mm = (outline + 0.5) * cell_mm + lo
    from scipy.spatial import cKDTree

    d, _ = cKDTree(outline_mm).query(p, k=1)
    return np.flatnonzero(d <= band + 0.75 * cell_mm)


# --------------------------------------------------------------------------- rectangles


@dataclass(frozen=True, slots=True)
class Rectangle:
    """A rectangle in a 2-D frame: centre, size (``width`` along the rotated x axis) and angle.

    ``side_support`` is the fraction of each side's length (order: +x, +y, −x, −y sides, i.e. right,
    top, left, bottom for angle 0) that has points within 2σ of it: a side hidden by a hand scores low.
    """

    center: tuple[float, float]
    width: float
    height: float
    angle_rad: float
    score: float
    side_support: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def corners(self) -> np.ndarray:
        """4×2 corners, counter-clockwise from (+w/2, +h/2)."""
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        hw, hh = self.width / 2, self.height / 2
        local = np.array([[hw, hh], [-hw, hh], [-hw, -hh], [hw, -hh]])
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        return np.array([c, s]), np.array([-s, c])


def rectangle_signed_distance(points_2d: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Signed distance of each point to each rectangle's outline (positive outside, negative inside):
    ``params`` P×5 (cx, cy, w, h, angle) → P×N (mm)."""
    p = np.asarray(points_2d, dtype=np.float64)
    prm = np.atleast_2d(params)
    c, s = np.cos(prm[:, 4:5]), np.sin(prm[:, 4:5])
    dx = p[None, :, 0] - prm[:, 0:1]
    dy = p[None, :, 1] - prm[:, 1:2]
    qx = np.abs(c * dx + s * dy) - 0.5 * prm[:, 2:3]
    qy = np.abs(-s * dx + c * dy) - 0.5 * prm[:, 3:4]
    return np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)


def rectangle_score(points_2d: np.ndarray, params: np.ndarray, factor: float = SCORE_FACTOR,
                    containment: float = 0.0, outside_mm: float = 6.0) -> np.ndarray:
    """The rectangle likelihood ``Σ exp(−0.02 d²)`` per rectangle, minus ``containment`` per point lying
    more than ``outside_mm`` outside it (a face's rectangle must contain the face's points)."""
    d = rectangle_signed_distance(points_2d, params)
    score = np.exp(-factor * d * d).sum(axis=1)
    if containment > 0:
        score = score - containment * (d > outside_mm).sum(axis=1)
    return score


def rectangle_outline_distance(points_2d: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Distance of each point to the outline of each rectangle: ``params`` P×5 (cx, cy, w, h, angle)
    → P×N distances (mm)."""
    p = np.asarray(points_2d, dtype=np.float64)
    prm = np.atleast_2d(params)
    c, s = np.cos(prm[:, 4:5]), np.sin(prm[:, 4:5])
    dx = p[None, :, 0] - prm[:, 0:1]
    dy = p[None, :, 1] - prm[:, 1:2]
    x = c * dx + s * dy
    y = -s * dx + c * dy
    qx = np.abs(x) - 0.5 * prm[:, 2:3]
    qy = np.abs(y) - 0.5 * prm[:, 3:4]
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    return outside - inside


def _extent_rectangle(p: np.ndarray, angle_rad: float, pct: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    x = p @ np.array([c, s])
    y = p @ np.array([-s, c])
    x0, x1 = np.percentile(x, [pct, 100 - pct])
    y0, y1 = np.percentile(y, [pct, 100 - pct])
    mx, my = (x0 + x1) / 2, (y0 + y1) / 2
    return np.array([mx * c - my * s, mx * s + my * c, x1 - x0, y1 - y0, angle_rad])


def _initial_rectangles(points_2d: np.ndarray, angle_rad: float | None) -> np.ndarray:
    """Starting rectangles: the points' extents (trimmed by 1 % and 4 %, so a few outliers do not
    widen them) along the given angle, or along the minimum-area rectangle's angle; plus that rectangle."""
    p = np.asarray(points_2d, dtype=np.float64)
    (cx, cy), (w, h), deg = cv2.minAreaRect(p.astype(np.float32))
    angle = np.radians(deg) if angle_rad is None else angle_rad
    starts = [_extent_rectangle(p, angle, pct) for pct in (1.0, 4.0)]
    if angle_rad is None:
        starts.append(np.array([cx, cy, w, h, np.radians(deg)]))
    return np.asarray(starts)


def _side_support(points_2d: np.ndarray, params: np.ndarray, tol_mm: float, bins: int = 20
                  ) -> tuple[float, float, float, float]:
    cx, cy, w, h, a = params
    c, s = np.cos(a), np.sin(a)
    d = np.asarray(points_2d, dtype=np.float64) - (cx, cy)
    x = d @ np.array([c, s])
    y = d @ np.array([-s, c])
    out = []
    for along, across, half_len, half_off, sign in ((y, x, h / 2, w / 2, 1), (x, y, w / 2, h / 2, 1),
                                                    (y, x, h / 2, w / 2, -1), (x, y, w / 2, h / 2, -1)):
        near = (np.abs(across - sign * half_off) < tol_mm) & (np.abs(along) <= half_len)
        if half_len <= 0 or not near.any():
            out.append(0.0)
            continue
        idx = np.clip(((along[near] + half_len) / (2 * half_len) * bins).astype(int), 0, bins - 1)
        out.append(float(len(np.unique(idx))) / bins)
    return (out[0], out[1], out[2], out[3])


def find_rectangle(points_2d: np.ndarray, rng: np.random.Generator, *, angle_rad: float | None = None,
                   fix_angle: bool = False, axis_point: tuple[float, float] | None = None,
                   particles: int = 40, iterations: int = 40, max_points: int = 2500,
                   refine: bool = True, bottom: float | None = None,
                   containment: float = 0.0) -> Rectangle | None:
    """The rectangle finder: the rectangle maximising ``Σ exp(−0.02 d²)``, d = distance to its outline.

    Parameters (cx, cy, w, h, angle) are searched by the particle filter, started around the points'
    minimum-area rectangle (or, with ``angle_rad``, their extent along that direction). ``fix_angle``
    keeps the angle; ``axis_point`` (with ``angle_rad``) additionally keeps the centre on the line through
    that point along the rotated y axis (a face's symmetry line), so only the position along the line and
    the size are searched. A final robust least-squares fit on the points near the outline polishes the
    result to sub-millimetre precision. ``bottom`` (with ``fix_angle`` at angle 0) pins the −y side at that
    coordinate, e.g. a furniture front standing on the floor. ``containment`` > 0 charges that much per
    point left more than 6 mm outside (see :func:`rectangle_score`): for a face whose points all belong
    inside it, so an occluder's edge across the face (a hand's fingers) is not taken for its side.
    """
    pts = np.asarray(points_2d, dtype=np.float64)
    if len(pts) < 8:
        return None
    sample = pts if len(pts) <= max_points else pts[rng.choice(len(pts), max_points, replace=False)]
    starts = _initial_rectangles(sample, angle_rad)
    if axis_point is not None and angle_rad is not None:
        starts[:, :2] = _onto_line(starts[:, :2], axis_point, angle_rad)
    start = starts[0]
    size = max(float(start[2]), float(start[3]), 1.0)
    spread = np.array([0.04 * size, 0.04 * size, 0.06 * size, 0.06 * size, 0.04])
    init = starts[rng.integers(0, len(starts), particles)] + rng.standard_normal((particles, 5)) * spread
    init[:len(starts)] = starts
    locked_angle = fix_angle or axis_point is not None
    if locked_angle:
        init[:, 4] = start[4]
    if axis_point is not None and angle_rad is not None:
        init[:, :2] = _onto_line(init[:, :2], axis_point, angle_rad)

    def constrain(p: np.ndarray) -> np.ndarray:
        out = p.copy()
        out[:, 2:4] = np.abs(out[:, 2:4])
        if locked_angle:
            out[:, 4] = start[4]
        if axis_point is not None and angle_rad is not None:
            out[:, :2] = _onto_line(out[:, :2], axis_point, angle_rad)
        if bottom is not None:
            out[:, 1] = bottom + out[:, 3] / 2
        return out

    init = constrain(init)

    sigma = spread.copy()
    if locked_angle:
        sigma[4] = 0.0
    # Anneal the kernel: a wide one first (25 mm) so a side far from its start still pulls, then the
    # paper's exp(−0.02 d²) (σ = 5 mm) for the final fit.
    params = init
    for kernel_mm, share in ((25.0, 0.35), (12.0, 0.25), (5.0, 0.4)):
        factor = SCORE_FACTOR * (5.0 / kernel_mm) ** 2

        def score(p: np.ndarray, factor: float = factor) -> np.ndarray:
            return rectangle_score(sample, p, factor, containment)

        result = maximise(score, params, sigma * kernel_mm / 25.0 * 2.0, max(4, int(iterations * share)), rng,
                          shrink=0.85, min_sigma=np.where(sigma > 0, [0.3, 0.3, 0.3, 0.3, 0.002], 0.0),
                          constrain=constrain, patience=8)
        best = result.params
        params = best + rng.standard_normal((particles, 5)) * np.where(sigma > 0, kernel_mm / 10.0, 0.0) * \
            np.array([1, 1, 1, 1, 0.01])
        params[0] = best
        params = constrain(params)
    params = _scan_sides(sample, best, symmetric_x=axis_point is not None and angle_rad is not None,
                         fixed_bottom=bottom is not None, containment=containment)
    if refine and bottom is None:
        params = _refine_rectangle(pts, params, locked_angle, axis_point, angle_rad)
    return Rectangle((float(params[0]), float(params[1])), float(abs(params[2])), float(abs(params[3])),
                     float(params[4]), float(soft_score(rectangle_outline_distance(pts, params)[0])),
                     _side_support(pts, params, tol_mm=10.0))


def _scan_sides(points: np.ndarray, params: np.ndarray, symmetric_x: bool, rounds: int = 2,
                reach: float = 0.35, step_mm: float = 1.0, fixed_bottom: bool = False,
                containment: float = 0.0) -> np.ndarray:
    """Coordinate ascent on the exact score: each side's offset scanned over ± ``reach`` of the size.

    The particle search can settle on a side stuck to a few stray points; a 1-D scan per side sees the
    whole range at once. With ``symmetric_x`` the ±x sides move together (centre kept on the symmetry
    line).
    """
    best = np.asarray(params, dtype=np.float64).copy()
    c, s = np.cos(best[4]), np.sin(best[4])
    ax, ay = np.array([c, s]), np.array([-s, c])
    size = max(best[2], best[3], 1.0)
    shifts = np.arange(-reach * size, reach * size + step_mm, step_mm)
    for _ in range(rounds):
        sides = [(1, 0), (0, 1), (0, -1)] if symmetric_x else [(1, 0), (-1, 0), (0, 1), (0, -1)]
        if fixed_bottom:
            sides.remove((0, -1))
        for side in sides:
            cand = np.repeat(best[None, :], len(shifts), axis=0)
            if side[0]:
                if symmetric_x:
                    cand[:, 2] = best[2] + 2 * shifts
                else:
                    cand[:, 2] = best[2] + shifts
                    cand[:, :2] = best[:2] + np.outer(side[0] * shifts / 2, ax)
            else:
                cand[:, 3] = best[3] + shifts
                cand[:, :2] = best[:2] + np.outer(side[1] * shifts / 2, ay)
            valid = (cand[:, 2] > 1.0) & (cand[:, 3] > 1.0)
            scores = np.where(valid, rectangle_score(points, cand, containment=containment), -np.inf)
            best = cand[int(np.argmax(scores))]
    return best


def _onto_line(centres: np.ndarray, axis_point: tuple[float, float], angle_rad: float) -> np.ndarray:
    direction = np.array([-np.sin(angle_rad), np.cos(angle_rad)])
    base = np.asarray(axis_point, dtype=np.float64)
    t = (centres - base) @ direction
    return base + np.outer(t, direction)


def _refine_rectangle(points: np.ndarray, params: np.ndarray, locked_angle: bool,
                      axis_point: tuple[float, float] | None, angle_rad: float | None) -> np.ndarray:
    """Robust least squares of outline distances for the points near the found outline."""
    near = points[rectangle_outline_distance(points, params)[0] < 12.0]
    if len(near) < 8:
        return params
    fixed_line = axis_point is not None and angle_rad is not None
    direction = np.array([-np.sin(params[4]), np.cos(params[4])])
    base = np.asarray(axis_point if fixed_line else params[:2], dtype=np.float64)

    def unpack(x: np.ndarray) -> np.ndarray:
        if fixed_line:
            centre = base + x[0] * direction
            return np.array([centre[0], centre[1], x[1], x[2], params[4]])
        if locked_angle:
            return np.array([x[0], x[1], x[2], x[3], params[4]])
        return x

    if fixed_line:
        x0 = np.array([(params[:2] - base) @ direction, params[2], params[3]])
    elif locked_angle:
        x0 = params[:4].copy()
    else:
        x0 = params.copy()

    def residuals(x: np.ndarray) -> np.ndarray:
        return rectangle_outline_distance(near, unpack(x))[0]

    try:
        fit = least_squares(residuals, x0, loss="soft_l1", f_scale=3.0, max_nfev=60)
    except ValueError:
        return params
    out = unpack(fit.x)
    # Keep the refinement only if it did not wander off (a degenerate fit can collapse a side).
    if np.all(np.isfinite(out)) and abs(out[2] - params[2]) < 0.2 * max(params[2], 1) and \
            abs(out[3] - params[3]) < 0.2 * max(params[3], 1):
        return out
    return params
