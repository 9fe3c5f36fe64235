"""fusion.rigid: Walker's dual-quaternion solver against SVD/Umeyama, LMedS with outliers, refinement."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.fusion import metrics, rigid

CAMERA = rigid.StereoCamera(focal_px=375.0, cx_px=320.0, cy_px=240.0, baseline_m=0.12)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(Rotation.from_matrix(a @ b.T).magnitude())


def _scene(seed: int, n: int = 200) -> np.ndarray:
    """Points in front of a camera, 1–8 m away, inside the view."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(1.0, 8.0, n)
    u = rng.uniform(10, 630, n)
    v = rng.uniform(10, 470, n)
    return CAMERA.triangulate(u, v, CAMERA.focal_px * CAMERA.baseline_m / z)


@pytest.mark.parametrize("seed", range(8))
def test_dual_quaternion_agrees_with_umeyama(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(int(rng.integers(3, 60)), 3)) * rng.uniform(0.1, 5, 3) + rng.normal(size=3) * 10
    rot = Rotation.random(random_state=seed).as_matrix()
    y = x @ rot.T + rng.normal(size=3) * 10 + rng.normal(size=x.shape) * rng.uniform(0, 0.2)
    w = rng.uniform(0.05, 3.0, len(x))
    for weights in (None, w):
        r_dq, t_dq = rigid.rigid_dual_quaternion(x, y, weights)
        ref = metrics.umeyama(x, y, weights=weights)
        assert _angle(r_dq, ref.rotation) < 1e-9
        np.testing.assert_allclose(t_dq, ref.translation, atol=1e-9)
        r_c, t_c = rigid.rigid_dual_quaternion_batch(x, y, weights, centre=True)
        assert _angle(r_c[0], ref.rotation) < 1e-9
        np.testing.assert_allclose(t_c[0], ref.translation, atol=1e-9)


def test_dual_quaternion_is_exact_without_noise_and_batches() -> None:
    rng = np.random.default_rng(11)
    rots = Rotation.random(50, random_state=11).as_matrix()
    ts = rng.normal(size=(50, 3))
    x = rng.normal(size=(50, 3, 3)) + np.array([0.0, 0.0, 4.0])
    y = np.einsum("hij,hnj->hni", rots, x) + ts[:, None]
    r, t = rigid.rigid_dual_quaternion_batch(x, y)
    assert max(_angle(a, b) for a, b in zip(r, rots)) < 1e-9
    np.testing.assert_allclose(t, ts, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_hypothesis_counts_match_the_table() -> None:
    # vo.md §4.2: P = 0.99
    assert rigid.lmeds_hypotheses_needed(3, 0.5, 0.99) == 35
    assert rigid.lmeds_hypotheses_needed(1, 0.5, 0.99) == 7
    assert rigid.lmeds_hypotheses_needed(3, 0.6, 0.99) == 70
    assert rigid.lmeds_hypotheses_needed(2, 0.6, 0.99) == 27
    assert rigid.lmeds_hypotheses_needed(3, 0.5, 0.999) == 52


def test_scale_constants_are_chi_medians() -> None:
    assert rigid.LMEDS_SCALE[1] == pytest.approx(1.4826, abs=1e-4)
    assert rigid.LMEDS_SCALE[2] == pytest.approx(0.849, abs=1e-3)
    assert rigid.LMEDS_SCALE[3] == pytest.approx(0.650, abs=1e-3)
    # the 3-D constant makes σ̂ consistent: median of |N(0, σ²I₃)| × 0.650 ≈ σ
    r = np.linalg.norm(np.random.default_rng(0).normal(scale=0.02, size=(200_000, 3)), axis=1)
    assert rigid.LMEDS_SCALE[3] * np.sqrt(np.median(r**2)) == pytest.approx(0.02, rel=0.01)


def _moved(seed: int, outlier_fraction: float, noise_m: float):
    rng = np.random.default_rng(seed)
    x = _scene(seed)
    rot = Rotation.from_rotvec(rng.normal(scale=0.1, size=3)).as_matrix()
    t = rng.normal(scale=0.2, size=3)
    y = x @ rot.T + t + rng.normal(scale=noise_m, size=x.shape)
    bad = rng.random(len(x)) < outlier_fraction
    y[bad] += rng.normal(scale=1.0, size=(int(bad.sum()), 3))
    return x, y, rot, t, bad


@pytest.mark.parametrize("seed", range(4))
def test_lmeds_recovers_motion_through_45_percent_outliers(seed: int) -> None:
    x, y, rot, t, bad = _moved(seed, 0.45, 0.01)
    fit = rigid.lmeds_rigid(x, y, rng=np.random.default_rng(seed))
    assert _angle(fit.rotation, rot) < np.radians(0.3)
    assert np.linalg.norm(fit.translation - t) < 0.01
    # the 3-D constant gives σ̂ near the true per-axis 1 cm (1.4826 would say ≈ 2.3 cm)
    assert 0.007 < fit.sigma < 0.016
    recall = np.count_nonzero(fit.inliers & ~bad) / np.count_nonzero(~bad)
    false_in = np.count_nonzero(fit.inliers & bad) / max(np.count_nonzero(bad), 1)
    assert recall > 0.9 and false_in < 0.05


@pytest.mark.parametrize("seed", range(3))
def test_one_point_translation_when_rotation_is_known(seed: int) -> None:
    x, y, rot, t, _ = _moved(seed + 10, 0.45, 0.01)
    fit = rigid.lmeds_rigid(x, y, rotation=rot, rng=np.random.default_rng(seed))
    assert fit.hypotheses <= 12  # 1-point samples: 10 for P = 0.999 at 50 % outliers
    np.testing.assert_array_equal(fit.rotation, rot)
    assert np.linalg.norm(fit.translation - t) < 0.005


def test_mahalanobis_residuals_with_stereo_covariances() -> None:
    rng = np.random.default_rng(5)
    x_true = _scene(5)
    rot = Rotation.from_rotvec([0.02, -0.05, 0.01]).as_matrix()
    t = np.array([0.05, 0.0, 0.3])
    y_true = x_true @ rot.T + t
    sigma_px = 0.3
    # noisy stereo observations in both frames → triangulated points with their own covariances
    def observe(p: np.ndarray) -> np.ndarray:
        obs = CAMERA.project(p) + rng.normal(scale=sigma_px, size=p.shape)
        return CAMERA.triangulate(obs[:, 0], obs[:, 1], obs[:, 0] - obs[:, 2])
    x, y = observe(x_true), observe(y_true)
    keep = (x[:, 2] > 0) & (y[:, 2] > 0)
    x, y = x[keep], y[keep]
    cov = CAMERA.point_covariances(y, sigma_px) + rot @ CAMERA.point_covariances(x, sigma_px) @ rot.T
    plain = rigid.lmeds_rigid(x, y, rng=np.random.default_rng(1))
    weighted = rigid.lmeds_rigid(x, y, covariances=cov, rng=np.random.default_rng(1))
    # whitened residuals are unit-variance: σ̂ ≈ 1, and the fit is better than unweighted
    assert 0.7 < weighted.sigma < 1.4
    err_w = np.linalg.norm(weighted.translation - t)
    err_p = np.linalg.norm(plain.translation - t)
    assert err_w < err_p
    assert err_w < 0.02


def test_reprojection_refinement_improves_the_closed_form() -> None:
    rng = np.random.default_rng(7)
    errors_before, errors_after = [], []
    for trial in range(5):
        x_true = _scene(100 + trial, n=150)
        rot = Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix()
        t = rng.normal(scale=0.1, size=3)
        y_true = x_true @ rot.T + t
        obs_prev = CAMERA.project(x_true) + rng.normal(scale=0.3, size=x_true.shape)
        obs_cur = CAMERA.project(y_true) + rng.normal(scale=0.3, size=x_true.shape)
        x = CAMERA.triangulate(obs_prev[:, 0], obs_prev[:, 1], obs_prev[:, 0] - obs_prev[:, 2])
        y = CAMERA.triangulate(obs_cur[:, 0], obs_cur[:, 1], obs_cur[:, 0] - obs_cur[:, 2])
        ok = (x[:, 2] > 0.3) & (y[:, 2] > 0.3)
        fit = rigid.lmeds_rigid(x[ok], y[ok], rng=np.random.default_rng(trial))
        _, t2 = rigid.refine_stereo_reprojection(fit.rotation, fit.translation, x[ok][fit.inliers],
                                                  obs_cur[ok][fit.inliers], CAMERA, sigma_px=0.3)
        errors_before.append(np.linalg.norm(fit.translation - t))
        errors_after.append(np.linalg.norm(t2 - t))
    assert np.median(errors_after) < 0.7 * np.median(errors_before)


def test_degenerate_and_short_inputs_raise() -> None:
    line = np.column_stack([np.linspace(0, 1, 10), np.zeros(10), np.full(10, 3.0)])
    with pytest.raises(ValueError, match="degenerate"):
        rigid.lmeds_rigid(line, line + np.array([0.1, 0.0, 0.0]))
    with pytest.raises(ValueError, match="at least 3"):
        rigid.lmeds_rigid(line[:2], line[:2])
    with pytest.raises(ValueError, match="same shape"):
        rigid.rigid_dual_quaternion(line, line[:5])
