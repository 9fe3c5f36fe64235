"""Joint estimation from the trajectory of a part (paper section IV-D) and joint-type selection.

Revolute axis, two estimators:

* ``"bisector"`` — the paper's: planes perpendicular to the displacement of successive (key-frame)
  centres through their midpoints; the intersection lines of consecutive planes; the line whose distances
  to all centres are the most equal is the axis. Kept as a mode: with 5 mm of centre noise it is several
  degrees off (the planes of short baselines are noisy).
* ``"wide"`` (default) — a robust least-squares fit over the whole sequence: the axis direction starts
  from the common null direction of the centre scatter and the normal scatter; then the axis line, the
  circle of the centres, the constant distance from the axis to the surface plane (the plane's envelope,
  insensitive to where on the plane the centre is measured) and the constant angle between normal and
  axis are fitted together with a soft-L1 loss (``scipy.optimize.least_squares``).

Prismatic: a robust 3-D line (``cv2.fitLine``, Huber) through the centres; states = projections.

Joint type by model fit, as Sturm et al. (JAIR 2011): rigid, prismatic and revolute models are fitted
to a track of positions (optionally with orientations) and compared by BIC; a revolute fit must sweep
a real arc to win (a circle through a straight track only buys a tiny residual for two parameters).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


def unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~50 µs of argument handling per call; this runs inside least-squares residuals
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def orthonormal_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``u`` to a right-handed orthonormal basis (e1, e2, u)."""
    a = (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0)
    e1 = unit(_cross3(u, np.asarray(a)))
    e2 = _cross3(u, e1)
    return e1, e2


def signed_angle_about(u: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) rotating the projections of vectors ``a`` onto the plane ⟂ u into those of ``b``."""
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    pa = a - np.outer(a @ u, u)
    pb = b - np.outer(b @ u, u)
    return np.arctan2(np.cross(pa, pb) @ u, np.einsum("ij,ij->i", pa, pb))


def rotation_about(u: np.ndarray, angle_rad: float) -> np.ndarray:
    return Rotation.from_rotvec(unit(u) * angle_rad).as_matrix()


def line_distance(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> float:
    """Shortest distance between two 3-D lines (point-to-line when parallel)."""
    d1, d2 = unit(d1), unit(d2)
    c = np.cross(d1, d2)
    if np.linalg.norm(c) < 1e-9:
        return float(np.linalg.norm(np.cross(p2 - p1, d1)))
    return float(abs((p2 - p1) @ c) / np.linalg.norm(c))


def axis_angle_error_deg(d1: np.ndarray, d2: np.ndarray) -> float:
    """Sign-agnostic angle between two axis directions, 0–90°."""
    return float(np.degrees(np.arccos(min(1.0, abs(float(unit(d1) @ unit(d2)))))))


# --------------------------------------------------------------------------- fits


@dataclass(slots=True)
class RevoluteFit:
    axis_point: np.ndarray
    axis_dir: np.ndarray
    radius: float
    rms_mm: float
    method: str
    angles_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(slots=True)
class PrismaticFit:
    point: np.ndarray
    direction: np.ndarray
    states_mm: np.ndarray
    rms_mm: float


def fit_line(points: np.ndarray) -> PrismaticFit:
    """Robust (Huber) 3-D line through the points; states = signed positions along it."""
    pts = np.asarray(points, np.float64)
    line = cv2.fitLine(pts.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
    d = unit(line[:3].astype(np.float64))
    p = line[3:].astype(np.float64)
    # refine the point to the mean, direction with a weighted PCA (fitLine works in float32)
    rel = pts - p
    s = rel @ d
    perp = rel - np.outer(s, d)
    res = np.linalg.norm(perp, axis=1)
    w = 1.0 / np.maximum(1.0, res / (1.5 * max(np.median(res), 0.5)))
    mean = (pts * w[:, None]).sum(0) / w.sum()
    cov = ((pts - mean) * w[:, None]).T @ (pts - mean) / w.sum()
    d2 = np.linalg.eigh(cov)[1][:, -1]
    d = d2 if d2 @ d >= 0 else -d2
    s = (pts - mean) @ d
    if s[-1] < s[0]:
        d, s = -d, -s
    perp = (pts - mean) - np.outer(s, d)
    rms = float(np.sqrt(np.mean(np.sum(perp ** 2, axis=1))))
    return PrismaticFit(mean, d, s - s[0], rms)


def _circle_2d(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kåsa) circle fit, the start of the geometric fits."""
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    b = np.sum(xy ** 2, axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:2]
    r = float(np.sqrt(max(sol[2] + c @ c, 1e-9)))
    return c, r


def fit_circle_3d(points: np.ndarray, axis_hint: np.ndarray | None = None) -> RevoluteFit:
    """Geometric 3-D circle fit (robust): axis line through the centre, along the plane normal."""
    pts = np.asarray(points, np.float64)
    mean = pts.mean(0)
    if axis_hint is None:
        u = np.linalg.eigh(np.cov((pts - mean).T))[1][:, 0]
    else:
        u = unit(axis_hint)
    e1, e2 = orthonormal_basis(u)
    xy = np.column_stack([(pts - mean) @ e1, (pts - mean) @ e2])
    c2, r = _circle_2d(xy)

    def residuals(p: np.ndarray) -> np.ndarray:
        uu = unit(u + p[0] * e1 + p[1] * e2)
        centre = mean + p[2] * e1 + p[3] * e2
        rel = pts - centre
        ax = rel @ uu
        radial = np.linalg.norm(rel - np.outer(ax, uu), axis=1) - p[4]
        return np.concatenate([radial, ax - p[5]])

    x0 = np.array([0.0, 0.0, c2[0], c2[1], r, 0.0])
    sol = least_squares(residuals, x0, loss="soft_l1", f_scale=3.0, max_nfev=200)
    p = sol.x
    uu = unit(u + p[0] * e1 + p[1] * e2)
    centre = mean + p[2] * e1 + p[3] * e2
    res = residuals(p)
    rms = float(np.sqrt(np.mean(res[: len(pts)] ** 2 + res[len(pts):] ** 2)))
    angles = signed_angle_about(uu, pts[0] - centre, pts - centre)
    if angles[np.argmax(np.abs(angles))] < 0:
        uu, angles = -uu, -angles
    return RevoluteFit(centre, uu, float(abs(p[4])), rms, "circle", angles)


def estimate_revolute(centres: np.ndarray, normals: np.ndarray, method: str = "wide",
                      key_step: int = 5) -> RevoluteFit:
    """Hinge axis from a rigidly rotating surface's centres (mm) and unit normals, one per frame.

    ``method``: ``"wide"`` (default, robust, see module docstring) or ``"bisector"`` (the paper's).
    The axis direction is signed so that the observed opening is a positive rotation; ``angles_rad``
    are the per-frame rotations from the first frame, from the normals.
    """
    x = np.asarray(centres, np.float64)
    n = np.asarray(normals, np.float64)
    if len(x) < 3:
        raise ValueError(f"a revolute fit needs at least 3 observations, found {len(x)}")
    if method == "bisector":
        fit = _revolute_bisector(x, key_step)
    elif method == "wide":
        fit = _revolute_wide(x, n)
    else:
        raise ValueError(f"revolute method must be 'wide' or 'bisector', found {method!r}")
    u = fit.axis_dir
    angles = signed_angle_about(u, n[0], n)
    if abs(angles).max() < 1e-9 or not np.isfinite(angles).all():
        angles = signed_angle_about(u, x[0] - fit.axis_point, x - fit.axis_point)
    if angles[np.argmax(np.abs(angles))] < 0:
        u = -u
        angles = -angles
    fit.axis_dir = u
    fit.angles_rad = angles
    return fit


def fit_hinge(surfaces: list[tuple[np.ndarray, np.ndarray]], u0: np.ndarray, a0: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, list[float], float]:
    """Robust hinge-axis fit shared by one or more rigidly rotating surfaces (centres mm, unit normals).

    Per surface and frame four residuals: the centre's distance from the axis minus the surface's radius;
    its position along the axis minus the surface's height; the distance from the axis to the surface's
    plane (its envelope, insensitive to where on the plane the centre is measured) minus its offset; the
    normal's component along the axis minus its constant value. Solved twice with a soft-L1 loss: first
    with nominal weights, then with each residual group weighted by its own robust spread, so precise
    normals (thousands of points per frame) and centres shifted by occlusion or the image border each
    count for what they are worth. Returns (axis direction, axis point, per-surface radii, rms mm).
    """
    e1, e2 = orthonormal_basis(u0)

    def unpack(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return unit(u0 + q[0] * e1 + q[1] * e2), a0 + q[2] * e1 + q[3] * e2

    def groups(q: np.ndarray) -> list[np.ndarray]:
        u, a = unpack(q)
        out: list[list[np.ndarray]] = [[], [], [], []]
        for i, (x, n) in enumerate(surfaces):
            r, rho, h, kappa = q[4 + 4 * i: 8 + 4 * i]
            rel = x - a
            ax = rel @ u
            out[0].append(np.linalg.norm(rel - np.outer(ax, u), axis=1) - r)
            out[1].append(ax - h)
            out[2].append(np.einsum("ij,ij->i", n, rel) - rho)
            out[3].append(n @ u - kappa)
        return [np.concatenate(g) for g in out]

    def make_residuals(weights: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        def residuals(q: np.ndarray) -> np.ndarray:
            return np.concatenate([w * g for w, g in zip(weights, groups(q))])
        return residuals

    q0 = [0.0, 0.0, 0.0, 0.0]
    radii = []
    for x, n in surfaces:
        rel = x - a0
        ax = rel @ u0
        radius = float(np.median(np.linalg.norm(rel - np.outer(ax, u0), axis=1)))
        radii.append(radius)
        q0 += [radius, float(np.median(np.einsum("ij,ij->i", n, rel))), float(np.median(ax)),
               float(np.median(n @ u0))]
    scale = max(float(np.median(radii)), 50.0)
    nominal = np.array([1.0, 0.3, 2.0, 10.0 * scale])
    sol = least_squares(make_residuals(nominal), np.array(q0), loss="soft_l1", f_scale=3.0, max_nfev=300)
    floors = np.array([0.5, 0.5, 0.5, 2e-4])
    spread = np.array([1.4826 * np.median(np.abs(g - np.median(g))) for g in groups(sol.x)])
    weights = 1.0 / np.maximum(spread, floors)
    sol = least_squares(make_residuals(weights), sol.x, loss="soft_l1", f_scale=2.5, max_nfev=300)
    u, a = unpack(sol.x)
    g = groups(sol.x)
    rms = float(np.sqrt(np.mean(g[0] ** 2 + g[1] ** 2)))
    return u, a, [float(abs(sol.x[4 + 4 * i])) for i in range(len(surfaces))], rms


def _revolute_wide(x: np.ndarray, n: np.ndarray) -> RevoluteFit:
    xc = x - x.mean(0)
    nc = n - n.mean(0)
    cx = xc.T @ xc
    cn = nc.T @ nc
    m = cx / max(np.trace(cx), 1e-9) + cn / max(np.trace(cn), 1e-12)
    u0 = np.linalg.eigh(m)[1][:, 0]
    e1, e2 = orthonormal_basis(u0)
    mean = x.mean(0)
    xy = np.column_stack([xc @ e1, xc @ e2])
    c2, _ = _circle_2d(xy)
    a0 = mean + c2[0] * e1 + c2[1] * e2
    u, a, radii, rms = fit_hinge([(x, n)], u0, a0)
    # the axis point closest to the centres' mean (a canonical point on the line)
    a = a + ((mean - a) @ u) * u
    return RevoluteFit(a, u, radii[0], rms, "wide")


def _revolute_bisector(x: np.ndarray, key_step: int) -> RevoluteFit:
    keys = x[:: max(1, key_step)]
    if len(keys) < 3:
        keys = x[[0, len(x) // 2, -1]]
    v = np.diff(keys, axis=0)
    mid = keys[:-1] + 0.5 * v
    keep = np.linalg.norm(v, axis=1) > 1e-6
    v, mid = v[keep], mid[keep]
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for i in range(len(v) - 1):
        d = np.cross(v[i], v[i + 1])
        if np.linalg.norm(d) < 1e-9:
            continue
        d = unit(d)
        # a point on both planes (and on the plane ⟂ d through the centres' mean)
        a = np.array([v[i], v[i + 1], d])
        b = np.array([v[i] @ mid[i], v[i + 1] @ mid[i + 1], d @ x.mean(0)])
        p = np.linalg.solve(a, b)
        dist = np.linalg.norm(np.cross(x - p, d), axis=1)
        spread = float(np.std(dist))
        if best is None or spread < best[0]:
            best = (spread, p, d)
    if best is None:
        raise ValueError("the centres do not move along an arc (all displacement vectors parallel)")
    _, p, d = best
    dist = np.linalg.norm(np.cross(x - p, d), axis=1)
    return RevoluteFit(p, d, float(np.mean(dist)), float(np.std(dist)), "bisector")


def estimate_prismatic(centres: np.ndarray, plane_normal: np.ndarray | None = None,
                       plane_offsets: np.ndarray | None = None, noise_floor_mm: float = 5.0) -> PrismaticFit:
    """Direction and per-frame travel of a translating surface (direction signed: opening positive).

    With the surface's normal: a drawer usually slides along its front's normal, which the plane fit
    knows far better than any line through noisy centres. Both hypotheses are compared by BIC on the
    centres' distances from the line (variance floored at ``noise_floor_mm``: a few mm of centre bias
    from occlusion is no evidence of an oblique slide); the travel is then taken from the plane
    offsets (insensitive to where on the plane the centre is measured) when the direction is within 60°
    of the normal.
    """
    x = np.asarray(centres, np.float64)
    fit = fit_line(x)
    if plane_normal is not None:
        nrm = unit(np.asarray(plane_normal, np.float64))
        if nrm @ fit.direction < 0:
            nrm = -nrm
        mean = x.mean(0)

        def perp_var(d: np.ndarray) -> float:
            # robust per-axis variance of the 2-D offsets from the line: median |r|² = 2σ² ln 2
            rel = x - mean
            perp = rel - np.outer(rel @ d, d)
            sq = np.sum(perp ** 2, axis=1)
            return max(float(np.median(sq)) / (2 * np.log(2)), noise_floor_mm ** 2)

        n = len(x)
        bic_free = 2 * n * np.log(perp_var(fit.direction)) + 2 * np.log(n)
        bic_normal = 2 * n * np.log(perp_var(nrm))
        if bic_normal <= bic_free:
            s = (x - mean) @ nrm
            rel = x - mean
            perp = rel - np.outer(s, nrm)
            fit = PrismaticFit(mean, nrm, s - s[0], float(np.sqrt(np.mean(np.sum(perp ** 2, axis=1)))))
    if plane_normal is not None and plane_offsets is not None:
        cosang = float(unit(np.asarray(plane_normal, np.float64)) @ fit.direction)
        if abs(cosang) > 0.5:
            offs = np.asarray(plane_offsets, np.float64)
            fit.states_mm = (offs - offs[0]) / cosang
    if fit.states_mm[np.argmax(np.abs(fit.states_mm))] < 0:
        fit.direction = -fit.direction
        fit.states_mm = -fit.states_mm
    return fit


# --------------------------------------------------------------------------- model selection


@dataclass(slots=True)
class ModelChoice:
    """Outcome of the joint-type selection, with each model's fit."""

    joint: str                    # "rigid" | "prismatic" | "revolute"
    bic: dict[str, float]
    rms_mm: dict[str, float]
    p75_mm: dict[str, float] = field(default_factory=dict)   # 75th percentile of the residuals (robust)
    revolute: RevoluteFit | None = None
    prismatic: PrismaticFit | None = None
    arc_deg: float = 0.0

    def as_dict(self) -> dict[str, object]:
        return {"joint": self.joint, "bic": {k: round(v, 1) for k, v in self.bic.items()},
                "rms_mm": {k: round(v, 2) for k, v in self.rms_mm.items()}, "arc_deg": round(self.arc_deg, 1)}


def _gauss_nll(residuals: np.ndarray, dims: int, floor: float) -> float:
    """n·dims·log(σ̂²) of residual vectors (norms), σ̂² floored."""
    n = len(residuals)
    var = max(float(np.sum(residuals ** 2)) / (n * dims), floor ** 2)
    return n * dims * np.log(var)


def resample_by_path(points: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Indices of a track thinned to one sample per ``spacing_mm`` of travelled path.

    A track's dwell periods (the part held still, sensor jitter only) would otherwise outweigh its
    geometry in a fit.
    """
    keep = [0]
    last = points[0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - last) >= spacing_mm:
            keep.append(i)
            last = points[i]
    return np.asarray(keep)


def rotation_track(orientations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation axis ``u`` and per-sample angle (rad, from the first sample) of vectors fixed in a part.

    ``orientations``: n×k×3; k = 3 (the rows are a rotation's columns) or k = 1 (a surface normal, whose
    rotation about its own direction is unobservable: the axis is the normal scatter's null direction).
    """
    vec = np.asarray(orientations, np.float64)
    if vec.shape[1] >= 3:
        mats = np.transpose(vec[:, :3, :], (0, 2, 1))          # columns = part axes in the world
        rel = Rotation.from_matrix(mats @ mats[0].T)
        rv = rel.as_rotvec()
        u = np.linalg.eigh(rv.T @ rv)[1][:, -1]
        e1, _ = orthonormal_basis(u)
        # the angle about u: rotate a vector ⟂ u and measure its turn
        moved = rel.apply(np.tile(e1, (len(vec), 1)))
        angles = signed_angle_about(u, e1, moved)
    else:
        nrm = vec[:, 0, :]
        centred = nrm - nrm.mean(0)
        u = np.linalg.eigh(centred.T @ centred)[1][:, 0]
        angles = signed_angle_about(u, nrm[0], nrm)
    if angles[np.argmax(np.abs(angles))] < 0:
        u, angles = -u, -angles
    return u, angles


def _circle_about_axis(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Circle of positions about an axis of known direction: axis point, radius, residuals (n×2:
    radial, axial)."""
    e1, e2 = orthonormal_basis(u)
    mean = x.mean(0)
    xy = np.column_stack([(x - mean) @ e1, (x - mean) @ e2])
    c2, r0 = _circle_2d(xy)
    ax = (x - mean) @ u

    def residuals(p: np.ndarray) -> np.ndarray:
        d = xy - p[:2]
        return np.concatenate([np.hypot(d[:, 0], d[:, 1]) - p[2], ax - p[3]])

    sol = least_squares(residuals, np.array([c2[0], c2[1], r0, float(np.median(ax))]),
                        loss="soft_l1", f_scale=3.0, max_nfev=300)
    centre = mean + sol.x[0] * e1 + sol.x[1] * e2
    return centre, float(abs(sol.x[2])), residuals(sol.x).reshape(2, -1).T


def select_joint_model(positions_mm: np.ndarray, orientations: np.ndarray | None = None,
                       noise_floor_mm: float = 4.0, noise_floor_deg: float = 1.0,
                       min_arc_deg: float = 25.0, min_travel_mm: float = 20.0,
                       path_spacing_mm: float = 10.0) -> ModelChoice:
    """Choose rigid / prismatic / revolute for a track by BIC (Sturm et al., JAIR 2011).

    ``positions_mm``: n×3 positions of a point of the part. ``orientations``: optional n×k×3 unit
    vectors fixed in the part (k = 1: a surface normal; k = 3: the columns of its rotation).

    * rigid: constant position and orientation (3 + 3 parameters);
    * prismatic: positions on a line, constant orientation (4 + 3, plus one configuration per sample);
    * revolute: positions on a circle about an axis, the orientation turning about that axis
      (6 + 3, plus one configuration per sample; with orientations the axis direction is theirs).

    Residual variances are floored at ``noise_floor_*`` (the tracks' unmodelled error: below it two fits
    are equally good and the simpler model wins). The track is thinned to one sample per
    ``path_spacing_mm`` of path first, so dwell periods do not outweigh the motion. Without
    orientations a revolute model must sweep at least ``min_arc_deg``: real drawer and sliding-door
    tracks of a compliant gripper (Sturm's logs) curve by up to ~23° over their travel.
    """
    x_all = np.asarray(positions_mm, np.float64)
    if len(x_all) < 4:
        raise ValueError(f"model selection needs at least 4 observations, found {len(x_all)}")
    keep = resample_by_path(x_all, path_spacing_mm) if path_spacing_mm > 0 else np.arange(len(x_all))
    if len(keep) < 4:
        keep = np.arange(len(x_all))
    x = x_all[keep]
    vec = None if orientations is None else np.asarray(orientations, np.float64).reshape(
        len(x_all), -1, 3)[keep]
    n = len(x)
    log_n = np.log(n)
    bic: dict[str, float] = {}
    rms: dict[str, float] = {}
    p75: dict[str, float] = {}
    floor_rad = np.radians(noise_floor_deg)
    extra = 0 if vec is None else 3

    def orient_nll(ang: np.ndarray) -> float:
        return 0.0 if vec is None else _gauss_nll(ang, 1, floor_rad)

    const_ang = np.zeros(n)
    if vec is not None:
        ref = vec.mean(0)
        ref /= np.linalg.norm(ref, axis=1, keepdims=True)
        cosv = np.clip(np.einsum("nkj,kj->nk", vec, ref), -1, 1)
        const_ang = np.sqrt(np.mean(np.arccos(cosv) ** 2, axis=1))

    res = np.linalg.norm(x - np.median(x, axis=0), axis=1)
    bic["rigid"] = _gauss_nll(res, 3, noise_floor_mm) + orient_nll(const_ang) + (3 + extra) * log_n
    rms["rigid"] = float(np.sqrt(np.mean(res ** 2)))
    p75["rigid"] = float(np.percentile(res, 75))

    line = fit_line(x)
    perp = (x - line.point) - np.outer((x - line.point) @ line.direction, line.direction)
    res = np.linalg.norm(perp, axis=1)
    bic["prismatic"] = (_gauss_nll(res, 2, noise_floor_mm) + orient_nll(const_ang)
                        + (4 + extra + n) * log_n)
    rms["prismatic"] = float(np.sqrt(np.mean(res ** 2)))
    p75["prismatic"] = float(np.percentile(res, 75))
    travel = float(np.ptp(x @ line.direction))

    circ: RevoluteFit | None = None
    arc = 0.0
    try:
        if vec is None:
            circ = fit_circle_3d(x)
            rel = x - circ.axis_point
            ax = rel @ circ.axis_dir
            radial = np.linalg.norm(rel - np.outer(ax, circ.axis_dir), axis=1) - circ.radius
            res = np.hypot(radial, ax - np.median(ax))
            dims = 2
            ang_res = np.zeros(n)
            arc = float(np.degrees(np.ptp(circ.angles_rad)))
        else:
            u, angles = rotation_track(vec)
            centre, radius, resv = _circle_about_axis(x, u)
            res = np.linalg.norm(resv, axis=1)
            dims = resv.shape[1]
            circ = RevoluteFit(centre, u, radius, float(np.sqrt(np.mean(res ** 2))), "circle", angles)
            # what the rotation about u does not explain
            back = np.stack([vec[i] @ rotation_about(u, -angles[i]).T for i in range(n)])
            ref = back.mean(0)
            ref /= np.linalg.norm(ref, axis=1, keepdims=True)
            cosv = np.clip(np.einsum("nkj,kj->nk", back, ref), -1, 1)
            ang_res = np.sqrt(np.mean(np.arccos(cosv) ** 2, axis=1))
            arc = float(np.degrees(np.ptp(angles)))
        bic["revolute"] = (_gauss_nll(res, dims, noise_floor_mm) + orient_nll(ang_res)
                           + (6 + extra + n) * log_n)
        rms["revolute"] = float(np.sqrt(np.mean(res ** 2)))
        p75["revolute"] = float(np.percentile(res, 75))
        if vec is None and arc < min_arc_deg:
            bic["revolute"] = np.inf
    except (np.linalg.LinAlgError, ValueError):
        circ = None
    moving = max(travel, float(np.max(np.linalg.norm(x - x[0], axis=1)))) >= min_travel_mm
    candidates = {k: v for k, v in bic.items() if moving or k == "rigid"}
    joint = min(candidates, key=lambda k: candidates[k])
    return ModelChoice(joint, bic, rms, p75, circ, line, arc)


# --------------------------------------------------------------------------- Sturm's logs


def parse_track_text(text: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Parse one articulation log (Sturm et al.): lines of ``x y z [qx qy qz qw [w h]]`` in metres.

    Returns positions in mm (n×3) and, for pose logs, the unit quaternions (n×4, x y z w).
    Lines with another column count, or non-numeric, are rejected with a ValueError naming the line.
    """
    rows: list[list[float]] = []
    for number, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if len(parts) not in (3, 7, 9):
            raise ValueError(f"line {number}: expected 3, 7 or 9 numbers, found {len(parts)}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError as exc:
            raise ValueError(f"line {number}: not a number ({exc})") from None
    if not rows:
        raise ValueError("no track lines found")
    width = len(rows[0])
    if any(len(r) != width for r in rows):
        raise ValueError("lines with different column counts in one track")
    arr = np.asarray(rows)
    quats = arr[:, 3:7] if width >= 7 else None
    return arr[:, :3] * 1000.0, quats
