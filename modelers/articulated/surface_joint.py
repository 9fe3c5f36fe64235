"""The joint of a tracked planar surface whose visible part keeps changing.

A door front or drawer front is rarely seen whole all the time: the arm opening it covers part of it, the
image border or a grazing view cuts it, a closed front merges with the cabinet's face. The centre of the
visible region then jumps although the part did not move. Two things do not depend on visibility:

* the surface's **plane** — its normal and its offset (``n · x``), fitted to thousands of pixels;
* the centre's motion **while the visible region stays the same** (a *visibility segment*: consecutive
  observations whose ellipse axes agree; a jump or a drift of its size starts a new one).

So every model is fitted to the planes and to the centres segment by segment, each segment with its own
unknown offset on the part (radius, height and phase about a hinge; a line parallel to a slide):

* **rigid**: constant normal, plane offset and (per segment) centre;
* **prismatic**: constant normal; the centres of each segment on a line along the slide direction (the
  front normal or a free direction, whichever fits), the plane offset moving with the same travel;
* **revolute**: the normals turn about an axis ``u`` keeping a constant component along it; every plane
  stays at a constant distance from the axis line (its envelope); each segment's centres keep their
  radius, height and angle to the normal.

The joint type is the model with the lowest BIC (residual variances floored at the tracks' unmodelled
error, one configuration parameter per observation for the moving models), as Sturm et al. do for pose
tracks; a revolute joint must turn the normal by a real angle, a prismatic one translate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter
from scipy.optimize import least_squares

from headrig.modelers.articulated.joints import orthonormal_basis, signed_angle_about, unit

#: residual floors (the tracks' unmodelled error): normal angle, plane offset, centre position
FLOOR_RAD = float(np.radians(1.0))
FLOOR_PLANE_MM = 2.0
FLOOR_CENTRE_MM = 4.0


def renumber(segments: np.ndarray) -> np.ndarray:
    """Segment indices renumbered 0..S-1 in order of appearance (-1 stays)."""
    seg = np.asarray(segments, int)
    kept = np.unique(seg[seg >= 0])
    lut = {int(k): i for i, k in enumerate(kept)}
    return np.array([lut.get(int(k), -1) for k in seg], int)


def visibility_segments(sigmas: np.ndarray, jump: float = 0.06, drift: float = 0.12, min_len: int = 3
                        ) -> np.ndarray:
    """Per observation, the index of its visibility segment (-1: in a segment shorter than ``min_len``).

    ``sigmas``: n×2 in-plane ellipse axes (σ1, σ2). A new segment starts where either axis changes by more
    than ``jump`` from the previous observation or drifts more than ``drift`` from the segment's first.
    """
    s = np.asarray(sigmas, np.float64)
    n = len(s)
    seg = np.zeros(n, int)
    start = 0
    cur = 0
    for i in range(1, n):
        step = np.abs(s[i] / np.maximum(s[i - 1], 1e-6) - 1.0)
        total = np.abs(s[i] / np.maximum(s[start], 1e-6) - 1.0)
        if np.any(step > jump) or np.any(total > drift):
            cur += 1
            start = i
        seg[i] = cur
    counts = np.bincount(seg)
    seg[counts[seg] < min_len] = -1
    return renumber(seg)


@dataclass(slots=True)
class SurfaceJointFit:
    """A joint model of one or more surface tracks (axis in the tracks' frame, mm)."""

    joint: str                                  # rigid | prismatic | revolute
    axis_dir: np.ndarray
    axis_point: np.ndarray
    states: np.ndarray                          # per observation of the first track: rad or mm (0 at the first)
    residual_p75: dict[str, float] = field(default_factory=dict)   # centre_mm, plane_mm, normal_deg
    bic: dict[str, float] = field(default_factory=dict)
    sweep_deg: float = 0.0
    travel_mm: float = 0.0
    rms_mm: float = 0.0
    segments: int = 0
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))   # observations whose state is trusted

    def as_dict(self) -> dict[str, object]:
        return {"joint": self.joint, "bic": {k: round(v, 1) for k, v in self.bic.items()},
                "residual_p75": {k: round(v, 2) for k, v in self.residual_p75.items()},
                "sweep_deg": round(self.sweep_deg, 1), "travel_mm": round(self.travel_mm, 1),
                "visibility_segments": self.segments}


def _nll(res: np.ndarray, dims: int, floor: float) -> float:
    """n·dims·log σ̂² of residuals (n×dims or n), σ̂² floored."""
    r = np.asarray(res, np.float64).reshape(len(res), -1) if len(res) else np.zeros((0, dims))
    n = len(r)
    if n == 0:
        return 0.0
    var = max(float(np.sum(r ** 2)) / (n * dims), floor ** 2)
    return n * dims * float(np.log(var))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _robust_spread(g: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(g - np.median(g)))) if len(g) else 0.0


# --------------------------------------------------------------------------- revolute


@dataclass(slots=True)
class _Obs:
    centres: np.ndarray
    normals: np.ndarray
    segments: np.ndarray


def normal_rotation_axis(normals_list: list[np.ndarray]) -> np.ndarray:
    """The direction the normals of rigidly turning surfaces keep a constant component along: the null
    direction of their pooled scatter."""
    scatter = np.zeros((3, 3))
    for n in normals_list:
        c = n - n.mean(0)
        scatter += c.T @ c
    return np.linalg.eigh(scatter)[1][:, 0]


def _plane_axis_point(obs: list[_Obs], u: np.ndarray, base: np.ndarray) -> np.ndarray | None:
    """Axis point ⟂ u from the planes alone: n·a + ρ_k = n·c (linear least squares, Huber-reweighted)."""
    e1, e2 = orthonormal_basis(u)
    rows, rhs, k_of = [], [], []
    for k, o in enumerate(obs):
        rows.append(np.column_stack([o.normals @ e1, o.normals @ e2]))
        rhs.append(np.einsum("ij,ij->i", o.normals, o.centres - base))
        k_of.append(np.full(len(o.centres), k))
    a2 = np.concatenate(rows)
    b = np.concatenate(rhs)
    kk = np.concatenate(k_of)
    m = np.zeros((len(b), 2 + len(obs)))
    m[:, :2] = a2
    m[np.arange(len(b)), 2 + kk] = 1.0
    sv = np.linalg.svd(m, compute_uv=False)
    if sv[-1] < 1e-3 * sv[0]:
        return None
    w = np.ones(len(b))
    sol: np.ndarray = np.zeros(m.shape[1])
    for _ in range(5):
        sol = np.linalg.lstsq(m * w[:, None], b * w, rcond=None)[0]
        r = m @ sol - b
        scale = max(1.4826 * float(np.median(np.abs(r))), 0.5)
        w = 1.0 / np.sqrt(np.maximum(1.0, np.abs(r) / (1.5 * scale)))
    return base + sol[0] * e1 + sol[1] * e2


def _circle_axis_point(obs: list[_Obs], u: np.ndarray) -> np.ndarray:
    """Axis point ⟂ u from the longest visibility segment's centres (algebraic circle fit)."""
    best = None
    for o in obs:
        for s in np.unique(o.segments[o.segments >= 0]):
            c = o.centres[o.segments == s]
            if best is None or len(c) > len(best):
                best = c
    if best is None:
        best = obs[0].centres
    e1, e2 = orthonormal_basis(u)
    mean = best.mean(0)
    xy = np.column_stack([(best - mean) @ e1, (best - mean) @ e2])
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    sol = np.linalg.lstsq(a, np.sum(xy ** 2, axis=1), rcond=None)[0]
    return mean + sol[0] * e1 + sol[1] * e2


def fit_revolute_surfaces(tracks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], u0: np.ndarray | None = None,
                          a0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray],
                                                                  float]:
    """Hinge axis shared by rigidly turning planar surfaces (centres mm, unit normals, visibility segments).

    Residuals per observation: the plane's distance from the axis minus the surface's (its envelope), the
    normal's component along the axis minus the surface's; per observation in a visibility segment: the
    centre's radius, height and angle to the normal minus the segment's. Solved with a soft-L1 loss twice,
    the second time with each group weighted by its own robust spread. Returns (axis direction, a point
    on it, the final residual groups (``plane_mm``, ``normal``, ``centre_mm`` n×3), cost).
    """
    obs = [_Obs(np.asarray(c, np.float64), np.asarray(n, np.float64), np.asarray(s, int)) for c, n, s in tracks]
    if u0 is None:
        u0 = normal_rotation_axis([o.normals for o in obs])
    u0 = unit(np.asarray(u0, np.float64))
    base = np.mean(np.concatenate([o.centres for o in obs]), axis=0)
    starts = []
    if a0 is not None:
        starts.append(np.asarray(a0, np.float64))
    else:
        plane_a = _plane_axis_point(obs, u0, base)
        if plane_a is not None:
            starts.append(plane_a)
        starts.append(_circle_axis_point(obs, u0))
    best: tuple[float, np.ndarray, np.ndarray, dict[str, np.ndarray]] | None = None
    for start in starts:
        u, a, groups, cost = _revolute_solve(obs, u0, start)
        if best is None or cost < best[0]:
            best = (cost, u, a, groups)
    assert best is not None
    cost, u, a, groups = best
    # the axis point nearest the observations' mean
    a = a + ((base - a) @ u) * u
    return u, a, groups, cost


def _revolute_solve(obs: list[_Obs], u0: np.ndarray, a0: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], float]:
    e1, e2 = orthonormal_basis(u0)
    seg_counts = [int(o.segments.max()) + 1 if np.any(o.segments >= 0) else 0 for o in obs]

    def unpack(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return unit(u0 + q[0] * e1 + q[1] * e2), a0 + q[2] * e1 + q[3] * e2

    def groups(q: np.ndarray) -> list[np.ndarray]:
        u, a = unpack(q)
        f1, f2 = orthonormal_basis(u)
        out: list[list[np.ndarray]] = [[], [], [], [], []]
        i = 4
        for o, ns in zip(obs, seg_counts):
            rho, kappa = q[i], q[i + 1]
            i += 2
            seg_p = q[i: i + 3 * ns].reshape(ns, 3)
            i += 3 * ns
            rel = o.centres - a
            out[0].append(np.einsum("ij,ij->i", o.normals, rel) - rho)
            out[1].append(o.normals @ u - kappa)
            sel = o.segments >= 0
            if not sel.any():
                continue
            r_sel = rel[sel]
            s = o.segments[sel]
            ax = r_sel @ u
            radial = r_sel - np.outer(ax, u)
            rad = np.hypot(radial @ f1, radial @ f2)
            phi = np.arctan2(radial @ f2, radial @ f1)
            nrm = o.normals[sel]
            theta = np.arctan2(nrm @ f2, nrm @ f1)
            out[2].append(rad - seg_p[s, 0])
            out[3].append(ax - seg_p[s, 1])
            out[4].append(seg_p[s, 0] * _wrap(phi - theta - seg_p[s, 2]))
        return [np.concatenate(g) if g else np.zeros(0) for g in out]

    q0 = [0.0, 0.0, 0.0, 0.0]
    f1, f2 = orthonormal_basis(u0)
    for o, ns in zip(obs, seg_counts):
        rel = o.centres - a0
        q0 += [float(np.median(np.einsum("ij,ij->i", o.normals, rel))), float(np.median(o.normals @ u0))]
        for s in range(ns):
            r_s = rel[o.segments == s]
            n_s = o.normals[o.segments == s]
            ax = r_s @ u0
            radial = r_s - np.outer(ax, u0)
            phi = np.arctan2(radial @ f2, radial @ f1)
            theta = np.arctan2(n_s @ f2, n_s @ f1)
            psi = float(np.angle(np.mean(np.exp(1j * (phi - theta)))))
            q0 += [float(np.median(np.hypot(radial @ f1, radial @ f2))), float(np.median(ax)), psi]

    def make(weights: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        def residuals(q: np.ndarray) -> np.ndarray:
            return np.concatenate([w * g for w, g in zip(weights, groups(q))])
        return residuals

    nominal = np.array([1.0, 1000.0, 0.3, 0.3, 0.3])
    sol = least_squares(make(nominal), np.array(q0), loss="soft_l1", f_scale=3.0, max_nfev=300)
    floors = np.array([0.5, 2e-4, 1.0, 1.0, 1.0])
    spread = np.array([_robust_spread(g) for g in groups(sol.x)])
    weights = 1.0 / np.maximum(spread, floors)
    sol = least_squares(make(weights), sol.x, loss="soft_l1", f_scale=2.5, max_nfev=300)
    u, a = unpack(sol.x)
    g = groups(sol.x)
    centre = np.column_stack([g[2], g[3], g[4]]) if len(g[2]) else np.zeros((0, 3))
    return u, a, {"plane_mm": g[0], "normal": g[1], "centre_mm": centre}, float(sol.cost)


# --------------------------------------------------------------------------- the model choice


def _per_segment_centred(c: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Centres minus their segment's mean (rows outside a segment dropped)."""
    sel = seg >= 0
    out = c[sel].copy()
    s = seg[sel]
    for k in np.unique(s):
        out[s == k] -= out[s == k].mean(0)
    return out


def _perp(v: np.ndarray, d: np.ndarray) -> np.ndarray:
    return v - np.outer(v @ d, d)


def thick_observations(sigmas: np.ndarray) -> np.ndarray:
    """Observations much thicker (σ3, across the plane) than the surface usually is: its region merged
    with a parallel plane nearby (a closed door front with the cabinet's face around it), which tilts and
    shifts the fitted plane."""
    s3 = np.asarray(sigmas, np.float64)[:, 2]
    med = float(np.median(s3))
    return s3 > max(1.6 * med, med + 2.0)


def select_surface_joint(centres: np.ndarray, normals: np.ndarray, sigmas: np.ndarray,
                         min_turn_deg: float = 20.0, min_travel_mm: float = 40.0) -> SurfaceJointFit:
    """Rigid, prismatic or revolute for one planar surface track, by BIC (see the module docstring).

    ``centres`` (mm), ``normals`` (unit, sign-consistent) and ``sigmas`` (n×3 ellipsoid axes: the in-plane
    ones give the visibility segments, the third the thickness), one row per observation. Observations
    much thicker than the surface usually is are left out of the fit and not trusted. Directions are
    signed so that the motion away from the first trusted observation is positive.
    """
    c = np.asarray(centres, np.float64)
    nrm = np.asarray(normals, np.float64)
    sig = np.asarray(sigmas, np.float64)
    thin = ~thick_observations(sig)
    if thin.all() or thin.sum() < 4:
        return _select(c, nrm, sig[:, :2], min_turn_deg, min_travel_mm)
    fit = _select(c[thin], nrm[thin], sig[thin, :2], min_turn_deg, min_travel_mm)
    # the states of every observation from the fitted joint; the thick ones are not trusted
    inl = np.zeros(len(c), bool)
    inl[thin] = fit.inliers
    first = int(np.argmax(inl)) if inl.any() else 0
    if fit.joint == "revolute":
        states = signed_angle_about(fit.axis_dir, nrm[first], nrm)
    elif fit.joint == "prismatic":
        mean_n = unit(nrm[thin].mean(0))
        offsets = c @ mean_n
        cos = float(mean_n @ fit.axis_dir)
        states = (offsets - offsets[first]) / cos if abs(cos) > 0.5 else (c - c[first]) @ fit.axis_dir
    else:
        states = np.zeros(len(c))
    fit.states = states
    fit.inliers = inl
    return fit


def _select(centres: np.ndarray, normals: np.ndarray, sigmas: np.ndarray, min_turn_deg: float,
            min_travel_mm: float) -> SurfaceJointFit:
    c = np.asarray(centres, np.float64)
    nrm = np.asarray(normals, np.float64)
    n = len(c)
    if n < 4:
        raise ValueError(f"a surface joint needs at least 4 observations, found {n}")
    seg = visibility_segments(sigmas)
    n_seg = int(seg.max()) + 1 if np.any(seg >= 0) else 0
    log_n = float(np.log(n))
    mean_n = unit(nrm.mean(0))
    # the plane's position along the mean normal at the visible centre: independent of where on the plane
    # the centre is, and of a fraction of a degree of normal noise (n_i · c would pick that up times the
    # distance from the origin)
    offsets = c @ mean_n
    dev = nrm - mean_n                               # ≈ angle vector (rad) for small deviations
    cen = _per_segment_centred(c, seg)
    bic: dict[str, float] = {}
    fits: dict[str, SurfaceJointFit] = {}

    # rigid
    res_c = cen
    bic["rigid"] = (_nll(dev, 2, FLOOR_RAD) + _nll(offsets - np.median(offsets), 1, FLOOR_PLANE_MM)
                    + _nll(res_c, 3, FLOOR_CENTRE_MM) + (3 + 1 + 3 * n_seg) * log_n)
    fits["rigid"] = SurfaceJointFit("rigid", mean_n, np.median(c, axis=0), np.zeros(n), inliers=np.ones(n, bool),
                                    residual_p75={
        "centre_mm": float(np.percentile(np.linalg.norm(res_c, axis=1), 75)) if len(res_c) else 0.0,
        "plane_mm": float(np.percentile(np.abs(offsets - np.median(offsets)), 75)),
        "normal_deg": float(np.degrees(np.percentile(np.linalg.norm(dev, axis=1), 75)))})

    # prismatic: along the front normal, or a free direction through the segments' centres
    travel_plane = float(np.ptp(offsets))
    candidates = [mean_n]
    if len(cen) >= 3:
        w = np.linalg.eigh(cen.T @ cen)[1][:, -1]
        candidates.append(w)
    best_p: tuple[float, SurfaceJointFit] | None = None
    for k, d in enumerate(candidates):
        d = unit(d)
        cos = float(d @ mean_n)
        if abs(cos) > 0.5:
            states = (offsets - offsets[0]) / cos
            cons_res = offsets - offsets                       # the offsets define the state
        else:
            # a slide within the front's plane: the state from the centres, the plane stays put
            states = (c - c[0]) @ d
            cons_res = offsets - np.median(offsets)
        sel = seg >= 0
        perp = _perp(cen, d)
        # along the slide, each segment's centres follow the state (plus the segment's own offset)
        along = (c[sel] @ d) - states[sel]
        for s_ in np.unique(seg[sel]):
            m = seg[sel] == s_
            along[m] -= np.median(along[m])
        cres = np.column_stack([perp, along]) if len(perp) else np.zeros((0, 4))
        extra = 0 if k == 0 else 2
        score = (_nll(dev, 2, FLOOR_RAD) + _nll(cons_res, 1, FLOOR_PLANE_MM) + _nll(cres, 3, FLOOR_CENTRE_MM)
                 + (3 + extra + 3 * n_seg + n) * log_n)
        if states[np.argmax(np.abs(states))] < 0:
            d, states = -d, -states
        # the state of an observation outside a visibility segment (a front merging with the cabinet's
        # face, a mis-associated strip) or whose normal strays is not trusted
        # (a state from the plane's offset does not depend on how much of the front is visible, so an
        # arm covering a changing share of it does not make it untrusted; one from the centres does)
        dev_deg = np.degrees(np.linalg.norm(dev, axis=1))
        inl = dev_deg <= max(3.0, 3.0 * float(np.median(dev_deg)))
        if abs(cos) <= 0.5:
            inl &= seg >= 0
        elif inl.sum() >= 5:
            # a slide is smooth in time: an observation far off the running median of its neighbours is
            # another surface the track picked up for a frame (the cabinet's face beside the front)
            idx = np.flatnonzero(inl)
            off = states[idx] - median_filter(states[idx], size=5, mode="nearest")
            spread = 1.4826 * float(np.median(np.abs(off)))
            inl[idx[np.abs(off) > max(15.0, 5.0 * spread)]] = False
        if inl.any():
            states = states - states[np.argmax(inl)]
        fit = SurfaceJointFit("prismatic", d, c[0].copy(), states, {
            "centre_mm": float(np.percentile(np.linalg.norm(cres, axis=1), 75)) if len(cres) else 0.0,
            "plane_mm": float(np.percentile(np.abs(cons_res), 75)),
            "normal_deg": float(np.degrees(np.percentile(np.linalg.norm(dev, axis=1), 75)))},
            travel_mm=float(np.ptp(states[inl])) if inl.any() else 0.0, segments=n_seg, inliers=inl)
        if best_p is None or score < best_p[0]:
            best_p = (score, fit)
    assert best_p is not None
    bic["prismatic"], fits["prismatic"] = best_p

    # revolute
    sweep = 0.0
    try:
        u, a, groups, _cost = fit_revolute_surfaces([(c, nrm, seg)])
        # an observation whose normal leaves the cone about the axis, or whose plane leaves the envelope,
        # is another surface the track picked up (an edge, the inner side)
        g_n, g_p = groups["normal"], groups["plane_mm"]
        inl = (np.abs(g_n - np.median(g_n)) <= max(np.sin(np.radians(3.0)), 4.0 * _robust_spread(g_n))) & (
            np.abs(g_p - np.median(g_p)) <= max(8.0, 4.0 * _robust_spread(g_p)))
        if 4 <= inl.sum() < n:
            # fitted again without them
            u, a, groups, _cost = fit_revolute_surfaces([(c[inl], nrm[inl], renumber(seg[inl]))], u, a)
            g_n, g_p = groups["normal"], groups["plane_mm"]
        first = int(np.argmax(inl)) if inl.any() else 0
        theta = signed_angle_about(u, nrm[first], nrm)
        if theta[inl][np.argmax(np.abs(theta[inl]))] < 0:
            u, theta = -u, -theta
        sweep = float(np.degrees(np.percentile(theta[inl], 95) - np.percentile(theta[inl], 5)))
        cres = groups["centre_mm"]
        score = (_nll(groups["normal"], 1, FLOOR_RAD) + _nll(groups["plane_mm"], 1, FLOOR_PLANE_MM)
                 + _nll(cres, 3, FLOOR_CENTRE_MM) + (4 + 2 + 3 * n_seg + n) * log_n)
        fit = SurfaceJointFit("revolute", u, a, theta, {
            "centre_mm": float(np.percentile(np.linalg.norm(cres, axis=1), 75)) if len(cres) else 0.0,
            "plane_mm": float(np.percentile(np.abs(groups["plane_mm"]), 75)),
            "normal_deg": float(np.degrees(np.percentile(np.abs(groups["normal"]), 75)))},
            sweep_deg=sweep, segments=n_seg, inliers=inl)
        fit.rms_mm = float(np.sqrt(np.mean(cres ** 2))) if len(cres) else 0.0
        bic["revolute"] = score if sweep >= min_turn_deg else np.inf
        fits["revolute"] = fit
    except (np.linalg.LinAlgError, ValueError):
        bic["revolute"] = np.inf
    moving = fits["prismatic"].travel_mm >= min_travel_mm or travel_plane >= min_travel_mm or sweep >= min_turn_deg
    allowed = {k: v for k, v in bic.items() if moving or k == "rigid"}
    joint = min(allowed, key=lambda k: allowed[k])
    out = fits[joint]
    out.bic = {k: float(v) for k, v in bic.items()}
    out.segments = n_seg
    out.sweep_deg = sweep
    return out
