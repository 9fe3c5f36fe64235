"""Closed-form rigid motion between 3-D point sets, inside Least-Median-of-Squares, plus refinement.

* :func:`rigid_dual_quaternion` — Walker, Shao & Volz (1991), "Estimating 3-D location parameters using
  dual number quaternions": rotation and translation together from the eigenvector of one 4×4 matrix.
  It reaches the same weighted least-squares optimum as the SVD (Arun / Umeyama) solution; a test holds
  it to that. :func:`rigid_dual_quaternion_batch` solves many minimal samples at once.
* :func:`lmeds_rigid` — LMedS (Rousseeuw 1984) with minimal 3-point hypotheses, or 1-point translation
  hypotheses when the rotation is known (the IMU's), the robust scale with the constant for the
  residual's dimension, a χ² inlier gate and a weighted refit on the inliers.
* :func:`refine_stereo_reprojection` — Gauss-Newton/LM on the stereo reprojection error of the previous
  frame's points in the current rectified pair (scipy ``least_squares``), with an optional rotation prior.

Convention: the transform maps ``source`` into ``target``: ``target ≈ R @ source + t``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

__all__ = [
    "CHI_GATE_99",
    "LMEDS_SCALE",
    "RigidFit",
    "StereoCamera",
    "lmeds_hypotheses_needed",
    "lmeds_rigid",
    "refine_stereo_reprojection",
    "rigid_dual_quaternion",
    "rigid_dual_quaternion_batch",
    "robust_scale",
]

#: σ̂ = c · √median(r²) is consistent for Gaussian residuals only with c = 1 / median(χ_k), k = residual
#: dimension: 1.4826 for scalars, 0.849 for 2-D reprojection norms, 0.650 for 3-D point distances.
#: (1.4826 on 3-D norms overestimates σ by 2.28× and lets outliers through the gate.)
LMEDS_SCALE = {k: 1.0 / math.sqrt(float(chi2.ppf(0.5, k))) for k in (1, 2, 3)}
#: inlier gate in units of σ̂: √χ²_k(0.99), i.e. 99 % of Gaussian inliers pass (3-D: 3.37 σ)
CHI_GATE_99 = {k: math.sqrt(float(chi2.ppf(0.99, k))) for k in (1, 2, 3)}
#: E[χ²₃ | χ²₃ ≤ χ²₃(0.99)] / 3: the inliers' mean square is this much below σ² because the gate cut the tail
_GATE_TRUNCATION = float(chi2.cdf(chi2.ppf(0.99, 3), 5) / 0.99)


# --------------------------------------------------------------------------- quaternion matrices


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices of (..., 3) vectors."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _q_left(v: np.ndarray) -> np.ndarray:
    """Q(p) for pure quaternions p = (v, 0) in (x, y, z, w) order: ``Q(p) @ q = p ⊗ q``."""
    out = np.zeros((*v.shape[:-1], 4, 4))
    out[..., :3, :3] = _skew(v)
    out[..., :3, 3] = v
    out[..., 3, :3] = -v
    return out


def _w_right(v: np.ndarray) -> np.ndarray:
    """W(p) for pure quaternions p = (v, 0): ``W(p) @ q = q ⊗ p``."""
    out = np.zeros((*v.shape[:-1], 4, 4))
    out[..., :3, :3] = -_skew(v)
    out[..., :3, 3] = v
    out[..., 3, :3] = -v
    return out


def _rotation_from_quat(r: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (x, y, z, w) → (..., 3, 3) rotation matrices (vectorised)."""
    x, y, z, w = r[..., 0], r[..., 1], r[..., 2], r[..., 3]
    out = np.empty((*r.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


# --------------------------------------------------------------------------- closed form


def rigid_dual_quaternion_batch(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None,
                                centre: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Walker's dual-quaternion solution for a batch: ``source``/``target`` (H, N, 3), ``weights`` (H, N)
    or (N,). Returns rotations (H, 3, 3) and translations (H, 3) minimising Σ w ‖y − (R x + t)‖².

    With the rotation quaternion r and the dual part s = t ⊗ r (points as full, not half, vectors),
    the residual of a point pair, multiplied on the right by r, is (Q(y) − W(x)) r − s. Walker's matrices
    C₁ = −2 Σ w Q(y)ᵀ W(x), C₂ = (Σ w) I and C₃ = 2 Σ w (W(x) − Q(y)) give s = −(C₂ + C₂ᵀ)⁻¹ C₃ r and
    leave r as the eigenvector of A = ½ [C₃ᵀ (C₂ + C₂ᵀ)⁻¹ C₃ − C₁ − C₁ᵀ] with the largest eigenvalue;
    then t = s ⊗ r̄ = W(r)ᵀ s.

    ``centre`` subtracts the weighted centroids first (then s = 0 and the method reduces to Horn's
    quaternion solution); the default solves Walker's full problem on the raw coordinates.
    """
    x = np.asarray(source, dtype=float)
    y = np.asarray(target, dtype=float)
    if x.ndim == 2:
        x, y = x[None], y[None]
    h, n = x.shape[:2]
    w = np.ones((h, n)) if weights is None else np.broadcast_to(np.asarray(weights, dtype=float), (h, n))
    wsum = w.sum(axis=1)
    if centre:
        x_mean = np.einsum("hn,hnk->hk", w, x) / wsum[:, None]
        y_mean = np.einsum("hn,hnk->hk", w, y) / wsum[:, None]
    else:
        x_mean = np.zeros((h, 3))
        y_mean = np.zeros((h, 3))
    xc = x - x_mean[:, None, :]
    yc = y - y_mean[:, None, :]
    q_y = _q_left(yc)
    w_x = _w_right(xc)
    c1 = -2.0 * np.einsum("hn,hnji,hnjk->hik", w, q_y, w_x)
    c3 = 2.0 * np.einsum("hn,hnij->hij", w, w_x - q_y)
    a = 0.5 * (np.einsum("hji,hjk->hik", c3, c3) / (2.0 * wsum)[:, None, None] - c1 - np.swapaxes(c1, 1, 2))
    _, vectors = np.linalg.eigh(a)
    r = vectors[..., -1]
    s = -np.einsum("hij,hj->hi", c3, r) / (2.0 * wsum)[:, None]
    # t = W(r)ᵀ s, vector part (the translation of the — possibly centred — coordinates)
    w_r = np.zeros((h, 4, 4))
    w_r[:, :3, :3] = r[:, 3, None, None] * np.eye(3) - _skew(r[:, :3])
    w_r[:, :3, 3] = r[:, :3]
    w_r[:, 3, :3] = -r[:, :3]
    w_r[:, 3, 3] = r[:, 3]
    t_centred = np.einsum("hji,hj->hi", w_r, s)[:, :3]
    rot = _rotation_from_quat(r)
    t = y_mean - np.einsum("hij,hj->hi", rot, x_mean) + t_centred
    return rot, t


def rigid_dual_quaternion(source: np.ndarray, target: np.ndarray,
                          weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3×3) and translation (3,) with ``target ≈ R @ source + t`` (weighted least squares)."""
    x = np.asarray(source, dtype=float)
    y = np.asarray(target, dtype=float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"need two N×3 arrays of the same shape, found {x.shape} and {y.shape}")
    if len(x) < 3:
        raise ValueError(f"a rigid transform needs at least 3 point pairs, found {len(x)}")
    rot, t = rigid_dual_quaternion_batch(x[None], y[None], None if weights is None else np.asarray(weights)[None])
    return rot[0], t[0]


# --------------------------------------------------------------------------- LMedS


def lmeds_hypotheses_needed(sample_size: int, outlier_fraction: float, confidence: float = 0.99) -> int:
    """m = log(1 − P) / log(1 − (1 − ε)^p): samples for one all-inlier sample with probability P."""
    good = (1.0 - outlier_fraction) ** sample_size
    if good >= 1.0:
        return 1
    if good <= 0.0:
        raise ValueError(f"outlier fraction {outlier_fraction} leaves no all-inlier sample")
    return max(1, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - good)))


def robust_scale(median_sq: float, n: int, sample_size: int, dim: int) -> float:
    """Rousseeuw's σ̂ = c_k · (1 + 5 / (n − p)) · √median(r²) for k-dimensional residual norms."""
    correction = 1.0 + 5.0 / max(n - sample_size, 1)
    return LMEDS_SCALE[dim] * correction * math.sqrt(max(median_sq, 0.0))


@dataclass(frozen=True, eq=False)
class RigidFit:
    """Result of :func:`lmeds_rigid`: ``target ≈ rotation @ source + translation``.

    ``sigma`` is the per-axis noise scale from the inliers of the refit (metres, or σ units when the
    residuals are Mahalanobis: ≈ 1 when the covariances are right), ``sigma_lmeds`` the LMedS scale of
    the winning hypothesis; ``inliers`` the points within the χ² gate; ``residuals`` of every point under
    the final transform (same units as ``sigma``).
    """

    rotation: np.ndarray
    translation: np.ndarray
    inliers: np.ndarray
    sigma: float
    median_sq: float
    hypotheses: int
    residuals: np.ndarray = field(repr=False)
    sigma_lmeds: float = float("nan")

    @property
    def inlier_count(self) -> int:
        return int(np.count_nonzero(self.inliers))


def _residuals_sq(rot: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray,
                  info: np.ndarray | None) -> np.ndarray:
    """Squared residuals (H, N) of hypotheses (H, 3, 3), (H, 3) on points (N, 3); ``info`` (N, 3, 3) is the
    inverse residual covariance for Mahalanobis distances (None: Euclidean)."""
    e = y[None] - (np.matmul(x[None], np.swapaxes(rot, 1, 2)) + t[:, None, :])
    e0, e1, e2 = e[..., 0], e[..., 1], e[..., 2]
    if info is None:
        return e0 * e0 + e1 * e1 + e2 * e2
    # eᵀ Λ e written out over the 6 distinct entries of the symmetric Λ (much faster than einsum)
    a = info
    return (a[:, 0, 0] * e0 * e0 + a[:, 1, 1] * e1 * e1 + a[:, 2, 2] * e2 * e2
            + 2.0 * (a[:, 0, 1] * e0 * e1 + a[:, 0, 2] * e0 * e2 + a[:, 1, 2] * e1 * e2))


def _triangle_ok(src: np.ndarray, min_area: float) -> np.ndarray:
    """Minimal samples (H, 3, 3) whose triangle is not degenerate (collinear points fix no rotation)."""
    cross = np.cross(src[:, 1] - src[:, 0], src[:, 2] - src[:, 0])
    return 0.5 * np.linalg.norm(cross, axis=1) > min_area


def _gauss_newton_mahalanobis(rot: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray,
                              info: np.ndarray, iterations: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Minimise Σ eᵀ Λ e, e = y − (R x + t), by Gauss-Newton from (R, t): the closed form is optimal only
    for isotropic weights, and stereo covariances are long thin ellipsoids along the viewing rays."""
    for _ in range(iterations):
        rx = x @ rot.T
        e = y - rx - t
        jac = np.zeros((len(x), 3, 6))
        jac[:, :, :3] = _skew(rx)  # d e / d ω for R ← exp(ω) R
        jac[:, :, 3:] = -np.eye(3)
        jt_info = np.matmul(np.swapaxes(jac, 1, 2), info)
        hessian = np.matmul(jt_info, jac).sum(axis=0)
        gradient = np.matmul(jt_info, e[:, :, None]).sum(axis=0)[:, 0]
        try:
            delta = -np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            break
        rot = Rotation.from_rotvec(delta[:3]).as_matrix() @ rot
        t = t + delta[3:]
        if np.linalg.norm(delta) < 1e-10:
            break
    return rot, t


def lmeds_rigid(source: np.ndarray, target: np.ndarray, *,
                covariances: np.ndarray | None = None,
                rotation: np.ndarray | None = None,
                extra_rotation: np.ndarray | None = None,
                rng: np.random.Generator | None = None,
                outlier_fraction: float = 0.5, confidence: float = 0.999,
                max_hypotheses: int = 300, min_triangle_area: float = 1e-4,
                refit: bool = True) -> RigidFit:
    """Robust rigid transform ``target ≈ R @ source + t`` by Least-Median-of-Squares.

    * 3-point hypotheses from Walker's closed form; with ``rotation`` given (e.g. the IMU's rotation
      since the last frame) 1-point translation hypotheses ``t = y − R x`` instead (7 samples reach
      P = 0.99 at 50 % outliers instead of 35).
    * ``extra_rotation`` (a rotation *prior*, e.g. the IMU's, that may be slightly off) adds 1-point
      hypotheses under it to the 3-point ones; the median decides which kind wins.
    * Residuals are 3-D distances, or Mahalanobis distances when ``covariances`` (N, 3, 3) of each pair's
      residual (source + target point noise) are given — stereo depth noise grows with Z², so this stops
      far points from dominating. Either way they are 3-D norms: σ̂ uses :data:`LMEDS_SCALE` [3] = 0.650.
    * Inliers: r ≤ √χ²₃(0.99) · σ̂; then a weighted closed-form refit on them (weights 1/trace Σ), and
      with a known rotation only the translation is refit.

    Raises ``ValueError`` with fewer than 3 (or 1 with a rotation) pairs.
    """
    x = np.asarray(source, dtype=float)
    y = np.asarray(target, dtype=float)
    n = len(x)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"need two N×3 arrays of the same shape, found {x.shape} and {y.shape}")
    sample_size = 1 if rotation is not None else 3
    if n < max(sample_size, 3):
        raise ValueError(f"LMedS needs at least {max(sample_size, 3)} point pairs, found {n}")
    rng = rng if rng is not None else np.random.default_rng(0)
    info = None
    weights = np.ones(n)
    if covariances is not None:
        cov = np.asarray(covariances, dtype=float).reshape(n, 3, 3)
        info = np.linalg.inv(cov)
        weights = 1.0 / np.trace(cov, axis1=1, axis2=2)

    m = min(max_hypotheses, lmeds_hypotheses_needed(sample_size, outlier_fraction, confidence))
    if rotation is not None:
        rot_known = np.asarray(rotation, dtype=float)
        idx = rng.choice(n, size=min(m, n), replace=False)
        rots = np.broadcast_to(rot_known, (len(idx), 3, 3))
        ts = y[idx] - x[idx] @ rot_known.T
    else:
        samples = rng.integers(0, n, size=(2 * m, 3))
        distinct = (samples[:, 0] != samples[:, 1]) & (samples[:, 0] != samples[:, 2]) & (samples[:, 1] != samples[:, 2])
        samples = samples[distinct]
        keep = _triangle_ok(x[samples], min_triangle_area) & _triangle_ok(y[samples], min_triangle_area)
        samples = samples[keep][:m]
        if len(samples) == 0:
            raise ValueError("LMedS: every minimal sample is degenerate (points nearly collinear)")
        rots, ts = rigid_dual_quaternion_batch(x[samples], y[samples])
        if extra_rotation is not None:
            r_prior = np.asarray(extra_rotation, dtype=float)
            idx = rng.choice(n, size=min(lmeds_hypotheses_needed(1, outlier_fraction, confidence), n),
                             replace=False)
            rots = np.concatenate([rots, np.broadcast_to(r_prior, (len(idx), 3, 3))])
            ts = np.concatenate([ts, y[idx] - x[idx] @ r_prior.T])
    res_sq = _residuals_sq(rots, ts, x, y, info)
    medians = np.median(res_sq, axis=1)
    best = int(np.argmin(medians))
    median_sq = float(medians[best])
    sigma_lmeds = robust_scale(median_sq, n, sample_size, 3)
    rot_best, t_best = rots[best].copy(), ts[best].copy()
    inliers = res_sq[best] <= (CHI_GATE_99[3] * max(sigma_lmeds, 1e-12)) ** 2
    sigma = sigma_lmeds
    dof = 3 if rotation is not None else 6
    if refit and np.count_nonzero(inliers) >= max(sample_size, 3):
        # Rousseeuw & Leroy's reweighting: least squares on the LMedS inliers, then the scale from the
        # inliers' residuals (LMedS's own σ̂ is biased high at large outlier fractions), then re-gate
        for _ in range(3):
            if rotation is not None:
                w = weights[inliers]
                t_best = (w[:, None] * (y[inliers] - x[inliers] @ rot_best.T)).sum(axis=0) / w.sum()
            else:
                rot_best, t_best = rigid_dual_quaternion(x[inliers], y[inliers], weights[inliers])
                if info is not None:
                    rot_best, t_best = _gauss_newton_mahalanobis(rot_best, t_best, x[inliers], y[inliers],
                                                                 info[inliers])
            new_sq = _residuals_sq(rot_best[None], t_best[None], x, y, info)[0]
            n_in = int(np.count_nonzero(inliers))
            sigma = math.sqrt(float(new_sq[inliers].sum()) / max(3 * n_in - dof, 1) / _GATE_TRUNCATION)
            new_inliers = new_sq <= (CHI_GATE_99[3] * max(sigma, 1e-12)) ** 2
            if np.count_nonzero(new_inliers) < max(sample_size, 3) or np.array_equal(new_inliers, inliers):
                break
            inliers = new_inliers
    final_sq = _residuals_sq(rot_best[None], t_best[None], x, y, info)[0]
    return RigidFit(rot_best, t_best, inliers, sigma, median_sq, len(rots), np.sqrt(final_sq), sigma_lmeds)


# --------------------------------------------------------------------------- reprojection refinement


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair: shared focal length and principal point (px), baseline (m).

    A point (X, Y, Z) in the left camera's optical frame projects to
    ``u_l = f X / Z + cx``, ``v = f Y / Z + cy``, ``u_r = u_l − f B / Z``.
    """

    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float

    def project(self, points: np.ndarray) -> np.ndarray:
        """N×3 points → N×3 ``(u_left, v, u_right)``."""
        p = np.asarray(points, dtype=float)
        inv_z = 1.0 / p[:, 2]
        u = self.focal_px * p[:, 0] * inv_z + self.cx_px
        v = self.focal_px * p[:, 1] * inv_z + self.cy_px
        return np.column_stack([u, v, u - self.focal_px * self.baseline_m * inv_z])

    def triangulate(self, u_left: np.ndarray, v: np.ndarray, disparity: np.ndarray) -> np.ndarray:
        """Rectified observations → N×3 points (m) in the left optical frame."""
        z = self.focal_px * self.baseline_m / np.asarray(disparity, dtype=float)
        x = (np.asarray(u_left, dtype=float) - self.cx_px) * z / self.focal_px
        y = (np.asarray(v, dtype=float) - self.cy_px) * z / self.focal_px
        return np.column_stack([x, y, z])

    def point_covariances(self, points: np.ndarray, sigma_px: float = 0.3) -> np.ndarray:
        """First-order 3×3 covariances of triangulated points when ``u_left``, ``v`` and ``u_right`` each
        carry independent pixel noise σ (so disparity noise is √2 σ, correlated with ``u_left``)."""
        p = np.asarray(points, dtype=float)
        d = self.focal_px * self.baseline_m / p[:, 2]
        b = self.baseline_m
        # Jacobian of (X, Y, Z) w.r.t. (u_left, v, u_right), with X = (u − cx) B / d, d = u_left − u_right
        jac = np.zeros((len(p), 3, 3))
        jac[:, :, 0] = -p / d[:, None]
        jac[:, :, 2] = p / d[:, None]
        jac[:, 0, 0] += b / d
        jac[:, 1, 1] = b / d
        return sigma_px**2 * jac @ np.swapaxes(jac, 1, 2)


def refine_stereo_reprojection(rotation: np.ndarray, translation: np.ndarray, points_prev: np.ndarray,
                               observations: np.ndarray, camera: StereoCamera, *,
                               rotation_prior: np.ndarray | None = None, prior_sigma_rad: float = 0.01,
                               sigma_px: float = 0.5, huber_px: float = 1.5,
                               max_evaluations: int = 30, return_covariance: bool = False,
                               point_covariances: np.ndarray | None = None) -> Any:
    """Refine ``p_cur = R p_prev + t`` on the reprojection error of ``points_prev`` (N×3, previous left
    optical frame) against ``observations`` (N×3 ``(u_left, v, u_right)`` in the current rectified pair).

    Huber loss at ``huber_px``; ``rotation_prior`` (the IMU's) adds a residual ``log(R R_priorᵀ) / σ``.
    ``point_covariances`` (N×3×3, of ``points_prev``) make the cost the Mahalanobis reprojection error:
    each residual is whitened by ``σ² I + J R Σ Rᵀ Jᵀ`` (evaluated at the initial motion), so a point whose
    depth is poorly known counts for what it tells, not for its pixel error alone.
    Returns the refined rotation and translation (and, with ``return_covariance``, the 6×6 covariance of
    the left perturbation ``(rotvec, Δt)``, from the Gauss-Newton Hessian at the solution).
    """
    x = np.asarray(points_prev, dtype=float)
    obs = np.asarray(observations, dtype=float)
    r0 = np.asarray(rotation, dtype=float)
    t0 = np.asarray(translation, dtype=float)
    prior = None if rotation_prior is None else Rotation.from_matrix(rotation_prior)

    f, b = camera.focal_px, camera.baseline_m
    n = len(x)

    def projection_jacobian(p: np.ndarray) -> np.ndarray:
        z = np.maximum(p[:, 2], 1e-3)
        inv_z = 1.0 / z
        d_proj = np.zeros((len(p), 3, 3))  # d (u, v, u_r) / d p
        d_proj[:, 0, 0] = f * inv_z
        d_proj[:, 0, 2] = -f * p[:, 0] * inv_z**2
        d_proj[:, 1, 1] = f * inv_z
        d_proj[:, 1, 2] = -f * p[:, 1] * inv_z**2
        d_proj[:, 2, 0] = f * inv_z
        d_proj[:, 2, 2] = (-f * p[:, 0] + f * b) * inv_z**2
        return d_proj

    # whitening of each point's residual: W with Wᵀ W = Σ_obs⁻¹
    if point_covariances is None:
        whiten = np.broadcast_to(np.eye(3) / sigma_px, (n, 3, 3))
    else:
        p0 = x @ r0.T + t0
        j0 = projection_jacobian(p0)
        cov_p = r0 @ np.asarray(point_covariances, dtype=float) @ r0.T
        sigma_obs = sigma_px**2 * np.eye(3) + j0 @ cov_p @ np.swapaxes(j0, 1, 2)
        try:
            whiten = np.swapaxes(np.linalg.cholesky(np.linalg.inv(sigma_obs)), 1, 2)
        except np.linalg.LinAlgError:
            whiten = np.broadcast_to(np.eye(3) / sigma_px, (n, 3, 3))

    def transform(params: np.ndarray) -> tuple[Rotation, np.ndarray]:
        rot = Rotation.from_rotvec(params[:3]) * Rotation.from_matrix(r0)
        return rot, x @ rot.as_matrix().T + (t0 + params[3:])

    def residuals(params: np.ndarray) -> np.ndarray:
        rot, p = transform(params)
        z = np.maximum(p[:, 2], 1e-3)  # a point behind the camera gets a large, finite error
        proj = camera.project(np.column_stack([p[:, :2], z]))
        res = np.matmul(whiten, (proj - obs)[:, :, None])[:, :, 0].reshape(-1)
        if prior is not None:
            res = np.concatenate([res, (rot * prior.inv()).as_rotvec() / prior_sigma_rad])
        return res

    def jacobian(params: np.ndarray) -> np.ndarray:
        # left perturbation: d p / d ω ≈ −[p − t]× (exact at ω = 0, which is where it matters)
        _rot, p = transform(params)
        d_p = np.zeros((n, 3, 6))
        d_p[:, :, :3] = -_skew(p - (t0 + params[3:]))
        d_p[:, :, 3:] = np.eye(3)
        jac = (whiten @ projection_jacobian(p) @ d_p).reshape(3 * n, 6)
        if prior is not None:
            jac = np.vstack([jac, np.hstack([np.eye(3) / prior_sigma_rad, np.zeros((3, 3))])])
        return jac

    sol = least_squares(residuals, np.zeros(6), jac=jacobian, method="trf", loss="huber",
                        f_scale=huber_px / sigma_px, max_nfev=max_evaluations)
    rot = (Rotation.from_rotvec(sol.x[:3]) * Rotation.from_matrix(r0)).as_matrix()
    t = t0 + sol.x[3:]
    if not return_covariance:
        return rot, t
    jac = jacobian(sol.x)
    # robust-loss weights make the covariance honest about down-weighted observations
    res = residuals(sol.x)
    k = huber_px / sigma_px
    w = np.where(np.abs(res) <= k, 1.0, k / np.maximum(np.abs(res), 1e-12))
    hessian = jac.T @ (jac * w[:, None])
    try:
        cov = np.linalg.inv(hessian)
    except np.linalg.LinAlgError:
        cov = np.full((6, 6), np.nan)
    return rot, t, cov

