"""Hand-held cylinder modeler (paper V-E): planar-symmetry detection, then cylinder fitting.

Per hold (a still view, :mod:`headrig.modelers.handheld`):

1. **Symmetry**: the visible part of a cylinder (side, rims, label) is mirror-symmetric about the plane
   through its axis and the eye, and about the plane halfway up it when both ends are in view. The
   planar-symmetry likelihood (paper IV-C, :mod:`headrig.modelers.symmetry`) finds the best plane; the
   candidates include every plane through the line of sight.
2. **Axis**: the axis lies in the symmetry plane (or is its normal); each direction is scored by how well
   the points projected along it fall on a circle.
3. **Refinement**: a robust least-squares fit of axis direction, axis position and radius to the points'
   distances from the axis (``scipy.optimize.least_squares``, soft-L1 loss), so the axis does not stay
   at the search's error. Points on the silhouette (seen at a grazing angle, where stereo is least sure)
   are left out of the final fit.
4. **Radius from the silhouette**: the viewing rays through the side's outline points are tangent to the
   cylinder; their median distance from the refined axis is the radius (image positions are precise,
   depths are not: the surface fit alone over-measured the radius by up to 5 mm).
5. **Height**: the gap-free extent of the surface points along the axis.

Across holds the diameter comes from the best-fitting view, the height from the tallest view that fits
nearly as well (a hand holding the can hides part of it, never adds to it).

Output keys: ``{"mode": "cylinder", "diameter_mm", "height_mm"}``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from headrig.messages import ModelResult
from headrig.modelers.base import ModelOutput, TopView
from headrig.modelers.cloud_common import cylinder_mesh
from headrig.modelers.edges import EdgeOptions
from headrig.modelers.handheld import Hold, find_holds
from headrig.modelers.symmetry import direction_grid, find_symmetry
from headrig.modelers.views import EdgeFrameModeler


@dataclass(frozen=True)
class CylinderOptions:
    """Cylinder modeler settings (``[modelers.cylinder]`` options)."""

    frame_interval_s: float = 0.1
    near_mm: float = 900.0
    min_points: int = 200
    min_radius_mm: float = 10.0
    max_radius_mm: float = 200.0
    seed: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class CylinderFit:
    """A cylinder in a hold's camera frame: axis through ``base`` along unit ``axis``, ``radius``,
    ``height`` from ``base``; ``inliers`` points within 3 mm of the surface, ``rms_mm`` their residual."""

    hold: int
    base: np.ndarray
    axis: np.ndarray
    radius_mm: float
    height_mm: float
    inliers: int
    rms_mm: float
    symmetry: float


def _frame_for(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = axis / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, ref)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def circle_search(xy: np.ndarray, rng: np.random.Generator, opt: CylinderOptions, hypotheses: int = 300
                  ) -> tuple[float, np.ndarray, float]:
    """Best circle through 2-D points with many outliers: random three-point circles scored by the
    paper's soft score ``Σ exp(−0.02 d²)`` (d = distance to the circle). Returns (score, centre, radius)."""
    from headrig.modelers.planes import soft_score

    if len(xy) < 3:
        return -np.inf, np.zeros(2), 0.0
    tri = xy[rng.integers(0, len(xy), size=(hypotheses, 3))]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d = 2 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    ok = np.abs(d) > 1e-9
    a, b, c, d = a[ok], b[ok], c[ok], d[ok]
    sa, sb, sc = (a * a).sum(1), (b * b).sum(1), (c * c).sum(1)
    ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
    uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    centres = np.column_stack([ux, uy])
    radii = np.linalg.norm(a - centres, axis=1)
    plausible = (radii >= opt.min_radius_mm) & (radii <= opt.max_radius_mm)
    centres, radii = centres[plausible], radii[plausible]
    if len(radii) == 0:
        return -np.inf, np.zeros(2), 0.0
    dist = np.abs(np.linalg.norm(xy[None, :, :] - centres[:, None, :], axis=2) - radii[:, None])
    scores = soft_score(dist, axis=1)
    best = int(np.argmax(scores))
    return float(scores[best]), centres[best], float(radii[best])


def _axis_score(points: np.ndarray, axis: np.ndarray, rng: np.random.Generator, opt: CylinderOptions
                ) -> tuple[float, np.ndarray, float]:
    """How cylinder-like the points are about ``axis``: the best circle of their projection."""
    e1, e2 = _frame_for(axis)
    xy = np.column_stack([points @ e1, points @ e2])
    score, centre, radius = circle_search(xy, rng, opt)
    return score, centre[0] * e1 + centre[1] * e2, radius


def _dominant_lines(xy: np.ndarray, count: int = 2, bin_mm: float = 2.0) -> list[float]:
    """Directions (radians, 0…π) of the strongest straight lines among 2-D points (a Hough transform by
    projection histograms), the second at least 30° from the first."""
    best: list[tuple[int, float]] = []
    for ang in np.radians(np.arange(0.0, 180.0, 1.0)):
        normal = np.array([-np.sin(ang), np.cos(ang)])
        proj = xy @ normal
        hist, _ = np.histogram(proj, bins=max(int(np.ptp(proj) / bin_mm), 1))
        best.append((int(hist.max()), float(ang)))
    best.sort(reverse=True)
    out: list[float] = []
    for _, ang in best:
        if all(min(abs(ang - o), np.pi - abs(ang - o)) > np.radians(30) for o in out):
            out.append(ang)
        if len(out) >= count:
            break
    return out


def _axis_from_symmetry(points: np.ndarray, s: np.ndarray, rho: float, rng: np.random.Generator,
                        opt: CylinderOptions) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Axis, a point on it and the radius, from the symmetry plane ``s·p = rho`` through the axis.

    The points in the plane's slice show the cylinder's front generatrix (a line parallel to the axis)
    and a lid's diameter (perpendicular to it); for each candidate direction the axis lies in the plane
    behind the generatrix by the radius, found by a 1-D search on the soft score of the points' distances
    to the cylinder.
    """
    from headrig.modelers.planes import soft_score

    s = s / np.linalg.norm(s)
    b1, b2 = _frame_for(s)
    slab = points[np.abs(points @ s - rho) < 4.0]
    if len(slab) < 20:
        return None
    xy = np.column_stack([slab @ b1, slab @ b2])
    probe = points if len(points) <= 1500 else points[rng.choice(len(points), 1500, replace=False)]
    radii = np.arange(opt.min_radius_mm, opt.max_radius_mm, 0.5)
    best: tuple[float, np.ndarray, np.ndarray, float] | None = None
    for ang in _dominant_lines(xy):
        line = np.cos(ang) * b1 + np.sin(ang) * b2
        away = np.cross(s, line)
        away /= np.linalg.norm(away)
        if away @ np.median(slab, axis=0) < 0:
            away = -away  # away from the camera (the camera is at the origin of this frame)
        # The generatrix: the line's offset in the slice is the peak of the points' offsets across it.
        across = slab @ away
        hist, edges = np.histogram(across, bins=max(int(np.ptp(across) / 2.0), 1))
        k = int(np.argmax(hist))
        front = 0.5 * (edges[k] + edges[k + 1])
        mask = np.abs(across - front) < 2.0
        on_line = slab[mask] if mask.any() else slab
        g = rho * s + away * front + line * float(np.median(on_line @ line))
        e1, e2 = _frame_for(line)
        q = np.column_stack([(probe - g) @ e1, (probe - g) @ e2])
        w2 = np.array([away @ e1, away @ e2])
        centres = radii[:, None] * w2[None, :]
        dist = np.abs(np.linalg.norm(q[None, :, :] - centres[:, None, :], axis=2) - radii[:, None])
        scores = soft_score(dist, axis=1)
        i = int(np.argmax(scores))
        if best is None or scores[i] > best[0]:
            best = (float(scores[i]), line, g + away * radii[i], float(radii[i]))
    if best is None:
        return None
    return best[1], best[2], best[3]


def _refine(points: np.ndarray, axis0: np.ndarray, point0: np.ndarray, radius0: float,
            f_scale: float = 1.5) -> tuple[np.ndarray, np.ndarray, float]:
    e1, e2 = _frame_for(axis0)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        a = axis0 + x[0] * e1 + x[1] * e2
        a /= np.linalg.norm(a)
        return a, point0 + x[2] * e1 + x[3] * e2, x[4]

    def residuals(x: np.ndarray) -> np.ndarray:
        a, p0, r = unpack(x)
        d = points - p0
        return np.linalg.norm(d - np.outer(d @ a, a), axis=1) - r

    fit = least_squares(residuals, np.array([0.0, 0.0, 0.0, 0.0, radius0]), loss="soft_l1", f_scale=f_scale,
                        max_nfev=200)
    return unpack(fit.x)


def fit_cylinder(hold: Hold, rng: np.random.Generator, opt: CylinderOptions) -> CylinderFit | None:
    """The cylinder of one hold (steps 1-5 of the module docstring), or None."""
    pts = hold.points_mm
    if len(pts) < opt.min_points:
        return None
    sample = pts if len(pts) <= 4000 else pts[rng.choice(len(pts), 4000, replace=False)]
    view = np.median(sample, axis=0)
    view /= np.linalg.norm(view)
    v1, v2 = _frame_for(view)
    ang = np.arange(36) * np.pi / 36
    through_eye = np.outer(np.cos(ang), v1) + np.outer(np.sin(ang), v2)
    normals = np.vstack([through_eye, direction_grid(3, 80)])
    sym = find_symmetry(sample, rng, tolerance_mm=3.0, normals=normals, offsets=5, offset_range=0.15,
                        refine_top=3, iterations=10, particles=16, max_eval_points=500)
    # Also the symmetry planes containing the vertical (world up when the head's pose is known): a can is
    # usually held upright, and looked at from above its top and the hand holding it make a symmetric
    # blob along the line of sight that the free search can prefer. The better-fitting cylinder wins.
    up = np.asarray(hold.up, float) / np.linalg.norm(hold.up)
    u1, u2 = _frame_for(up)
    upright = np.outer(np.cos(ang), u1) + np.outer(np.sin(ang), u2)
    sym_up = find_symmetry(sample, rng, tolerance_mm=3.0, normals=upright, offsets=5, offset_range=0.15,
                           refine_top=3, iterations=10, particles=16, max_eval_points=500)
    fits = []
    for found_sym in (sym, sym_up):
        if found_sym is None:
            continue
        found = _axis_from_symmetry(sample, found_sym.normal, found_sym.offset_mm, rng, opt)
        if found is None:
            continue
        fit = _fit_from_start(hold, pts, *found, opt, found_sym.score)
        if fit is not None:
            fits.append(fit)
    if not fits:
        return None
    # The one explaining the most points on its surface, among those fitting about as tightly as the
    # tightest (a short stub along the line of sight fits a few points tightly).
    tight = min(f.rms_mm for f in fits)
    return max((f for f in fits if f.rms_mm <= 1.5 * tight), key=lambda f: f.inliers)


def _fit_from_start(hold: Hold, pts: np.ndarray, axis0: np.ndarray, point0: np.ndarray, radius0: float,
                    opt: CylinderOptions, sym_score: float) -> CylinderFit | None:
    # Refine: select the points near the current cylinder, fit, and again with a narrower band; from
    # the second round on without grazing silhouette points (where stereo is least sure).
    axis, point, radius = axis0, point0, radius0
    sight = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    for band, f_scale, need_facing in ((10.0, 1.5, False), (6.0, 1.0, True), (4.0, 1.0, True), (3.0, 1.0, True)):
        d = pts - point
        radial = d - np.outer(d @ axis, axis)
        dist = np.linalg.norm(radial, axis=1)
        sel = np.abs(dist - radius) < band
        if need_facing:
            facing = np.abs(np.einsum("ij,ij->i", radial / np.maximum(dist, 1e-9)[:, None], sight))
            sel &= facing > 0.35
        if sel.sum() < opt.min_points // 2:
            if band == 10.0:
                return None
            break
        axis, point, radius = _refine(pts[sel], axis, point, radius, f_scale=f_scale)
    extent = _surface_extent(pts, axis, point, radius)
    if extent is None:
        return None
    lo, hi, on = extent
    # The far rim's silhouette takes the depth of the lid just in front of it (inside the circle):
    # fit the radius once more away from the rims.
    d = pts - point
    t = d @ axis
    res = np.linalg.norm(d - np.outer(t, axis), axis=1) - radius
    sight = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    radial = d - np.outer(t, axis)
    facing = np.abs(np.einsum("ij,ij->i", radial / np.maximum(np.linalg.norm(radial, axis=1), 1e-9)[:, None],
                              sight))
    middle = (np.abs(res) < 6.0) & (t > lo + 10.0) & (t < hi - 10.0) & (facing > 0.35)
    if middle.sum() >= opt.min_points // 2:
        axis, point, radius = _refine(pts[middle], axis, point, radius, f_scale=1.0)
        extent = _surface_extent(pts, axis, point, radius)
        if extent is None:
            return None
        lo, hi, on = extent
    if on.sum() < opt.min_points // 2 or not (opt.min_radius_mm <= radius <= opt.max_radius_mm):
        return None
    d = pts - point
    res = np.linalg.norm(d - np.outer(d @ axis, axis), axis=1) - radius
    base = point + axis * lo
    silhouette = silhouette_radius(hold, axis, point, radius, lo, hi)
    if silhouette is not None:
        radius = silhouette
    return CylinderFit(hold.index, base, axis, float(radius), float(hi - lo), int(on.sum()),
                       float(np.sqrt(np.mean(res[on] ** 2))), sym_score)


def silhouette_radius(hold: Hold, axis: np.ndarray, point: np.ndarray, radius: float, lo: float, hi: float,
                      min_points: int = 30) -> float | None:
    """The radius from the silhouette: the median distance from the axis of the viewing rays through the
    side's outline points (seen at a grazing angle, within 6 mm of the fitted surface, away from the rims).

    Those rays are tangent to the cylinder, and a point's image position is precise where its depth is
    not; the surface fit's radius trades off against the axis' distance from the camera (only the front
    of the side is seen), which biased it outwards by up to 5 mm. None with too few outline points."""
    dists = []
    for view in hold.views:
        p = view.points_mm
        d = p - point
        t = d @ axis
        radial = d - np.outer(t, axis)
        dist = np.linalg.norm(radial, axis=1)
        sight = p - view.origin_mm
        sight /= np.maximum(np.linalg.norm(sight, axis=1, keepdims=True), 1e-9)
        facing = np.abs(np.einsum("ij,ij->i", radial / np.maximum(dist, 1e-9)[:, None], sight))
        outline = (np.abs(dist - radius) < 6.0) & (facing < 0.35) & (t > lo + 10.0) & (t < hi - 10.0)
        if not outline.any():
            continue
        ray = sight[outline]
        normal = np.cross(ray, axis)
        length = np.linalg.norm(normal, axis=1)
        ok = length > 0.2  # a ray along the axis has no distance to it
        dists.append(np.abs(normal[ok] @ (point - view.origin_mm)) / length[ok])
    found = np.concatenate(dists) if dists else np.zeros(0)
    if len(found) < min_points:
        return None
    return float(np.median(found))


def _surface_extent(pts: np.ndarray, axis: np.ndarray, point: np.ndarray, radius: float
                    ) -> tuple[float, float, np.ndarray] | None:
    """(low, high) along the axis of the points on the side surface, and the mask of those points.

    The ends are the first and last *dense* stretches (3 mm bins holding at least 5 % of the fullest
    one): a hand around the middle leaves a gap between the rims, stray points beyond them are sparse.
    """
    d = pts - point
    t = d @ axis
    res = np.linalg.norm(d - np.outer(t, axis), axis=1) - radius
    on = np.abs(res) < 3.0
    if on.sum() < 10:
        return None
    tv = t[on]
    lo0 = float(tv.min())
    idx = np.floor((tv - lo0) / 3.0).astype(int)
    counts = np.bincount(idx)
    dense = np.flatnonzero(counts >= max(3, 0.05 * counts.max()))
    if len(dense) == 0:
        return None
    first, last = dense[0], dense[-1]
    inside = tv[(idx >= first) & (idx <= last)]
    lo, hi = np.percentile(inside, [0.2, 99.8])
    return _rim(inside, float(lo), +1), _rim(inside, float(hi), -1), on


def _rim(t: np.ndarray, end: float, inward: int, reach_mm: float = 10.0) -> float:
    """Where a rim lies along the axis, near the extreme ``end`` of the side points ``t``: the peak of the
    rim's edge points (a ring seen edge-on is a dense cluster), not the extreme, which the points' noise
    along the axis pushes outwards by a few mm. The extreme when no rim cluster stands out (a hand
    hides that end: then the side's lines simply stop)."""
    from scipy.ndimage import gaussian_filter1d

    lo, hi = float(t.min()), float(t.max())
    if hi - lo < 4 * reach_mm:
        return end
    hist, edges = np.histogram(t, bins=max(int(np.ceil(hi - lo)), 3), range=(lo, hi))
    density = gaussian_filter1d(hist.astype(np.float64), 1.5)
    centres = 0.5 * (edges[:-1] + edges[1:])
    near = (centres - end) * inward
    window = (near >= -1.0) & (near <= reach_mm)
    middle = (centres > lo + 2 * reach_mm) & (centres < hi - 2 * reach_mm)
    if not window.any() or not middle.any():
        return end
    k = np.flatnonzero(window)[np.argmax(density[window])]
    if density[k] < 2.0 * np.median(density[middle]):
        return end
    return float(centres[k])


class CylinderModeler(EdgeFrameModeler):
    """Models a hand-held cylindrical object (a can, a bottle)."""

    mode = "cylinder"

    Options = CylinderOptions
    options: CylinderOptions

    def edge_options(self) -> EdgeOptions:
        return EdgeOptions(min_depth_mm=150.0, max_depth_mm=self.options.near_mm + 100)

    def finish(self) -> list[ModelOutput]:
        stamp, nothing = self.collect_frames("a cylinder")
        if nothing is not None:
            return [nothing]
        holds = find_holds(self.frames, self.context.transforms, near_mm=self.options.near_mm)
        if not holds:
            return [self.cannot_model(f"no object held still within {self.options.near_mm:.0f} mm of the "
                                      f"camera in {len(self.frames)} frame(s)", stamp)]
        rng = np.random.default_rng(self.options.seed)
        fits = [f for f in (fit_cylinder(h, rng, self.options) for h in holds) if f is not None]
        if not fits:
            return [self.cannot_model(f"no cylinder fits the points of the {len(holds)} still view(s)", stamp)]
        return [self._output(fits, holds, stamp)]

    def _output(self, fits: list[CylinderFit], holds: list[Hold], stamp: int) -> ModelOutput:
        # The diameter from the view the cylinder fitted best (a hand touching its side in another view
        # pulls that fit); the height from the tallest view that fitted nearly as well (a hand hides part
        # of the can, never adds to it; a view showing too little of the side fits worse and may tilt
        # the axis, which lengthens it).
        best = min(fits, key=lambda f: f.rms_mm / np.sqrt(max(f.inliers, 1)))
        diameter = 2 * best.radius_mm
        most = max(f.inliers for f in fits)
        sound = [f for f in fits if f.rms_mm <= 1.2 * best.rms_mm and f.inliers >= 0.7 * most] or [best]
        tallest = max(sound, key=lambda f: f.height_mm)
        model = {"mode": "cylinder", "diameter_mm": round(diameter, 1), "height_mm": round(tallest.height_mm, 1)}
        hold = next(h for h in holds if h.index == tallest.hold)
        base, axis = tallest.base, tallest.axis
        if hold.world_from_ref is not None:
            base = hold.world_from_ref.apply(base[None])[0]
            axis = hold.world_from_ref.rotation @ axis
        mesh = cylinder_mesh("cylinder", base, axis, diameter / 2, tallest.height_mm)
        ring = mesh.vertices_mm[:32, :2]
        view = TopView("cylinder", mesh.vertices_mm[:, :2], (np.vstack([ring, ring[:1]]),),
                       ((float(base[0]), float(base[1]), f"d {diameter:.0f} h {tallest.height_mm:.0f} mm"),))
        return ModelOutput(ModelResult(stamp, "cylinder", True, model), meshes=(mesh,), top_view=view)
