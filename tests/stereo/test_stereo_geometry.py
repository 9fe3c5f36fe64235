"""Stereo geometry on real data (EuRoC, Middlebury) and on twin renders with exact depth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from stereo_synthetic import reference_calibration

from headrig.calibration_io import load_calibration
from headrig.drivers.stereo.twin import PatternRenderer
from headrig.fusion.calibration import StereoCalibration
from headrig.fusion.stereo import (
    DenseStereo,
    RectifiedGeometry,
    SparseStereo,
    SparseStereoMatcher,
    StereoRectifier,
    to_grey,
    triangulate,
)


def euroc_pairs(root: Path, count: int, step: int = 10) -> list[tuple[int, np.ndarray, np.ndarray]]:
    names = sorted((root / "mav0/cam0/data").glob("*.png"))[::step][:count]
    return [(int(p.stem), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE),
             cv2.imread(str(root / "mav0/cam1/data" / p.name), cv2.IMREAD_GRAYSCALE)) for p in names]


# --------------------------------------------------------------------------- EuRoC


def test_euroc_rectification_makes_epipolar_lines_horizontal(euroc_root: Path) -> None:
    rectifier = StereoRectifier(load_calibration(euroc_root / "mav0"))
    for _stamp, left, right in euroc_pairs(euroc_root, 3, step=40):
        lr, rr = rectifier.rectify(left, right)
        # an independent matcher (pyramidal KLT, free in 2-D) measures the vertical offsets
        pts = cv2.goodFeaturesToTrack(lr, 300, 0.01, 8)
        found, status, _err = cv2.calcOpticalFlowPyrLK(lr, rr, pts, None, winSize=(21, 21), maxLevel=3)
        ok = status.ravel() == 1
        dx = pts[ok, 0, 0] - found[ok, 0, 0]
        dy = found[ok, 0, 1] - pts[ok, 0, 1]
        good = (dx > 0) & (np.abs(dy) < 5)
        assert good.sum() > 150
        assert np.median(np.abs(dy[good])) <= 0.5
        # the raw images are not row-aligned: the test would notice a rectification that did nothing
        raw_pts = cv2.goodFeaturesToTrack(left, 300, 0.01, 8)
        raw_found, raw_status, _ = cv2.calcOpticalFlowPyrLK(left, right, raw_pts, None, winSize=(21, 21), maxLevel=3)
        raw_ok = raw_status.ravel() == 1
        raw_dy = raw_found[raw_ok, 0, 1] - raw_pts[raw_ok, 0, 1]
        assert np.median(np.abs(raw_dy)) > 2 * np.median(np.abs(dy[good]))


def test_euroc_median_depth_matches_the_scene(euroc_root: Path) -> None:
    stereo = SparseStereo(load_calibration(euroc_root / "mav0"))
    dense = DenseStereo(num_disparities=64)
    for _stamp, left, right in euroc_pairs(euroc_root, 2, step=50):
        lr, rr = stereo.rectify(left, right)
        depth = dense.depth_m(dense.compute(lr, rr), stereo.geometry)
        assert np.isfinite(depth).mean() > 0.6
        assert np.nanmedian(depth) == pytest.approx(2.2, abs=0.15)
        pts = cv2.goodFeaturesToTrack(lr, 300, 0.01, 8).reshape(-1, 2)
        res = stereo.match(lr, rr, pts)
        assert res.valid.mean() > 0.7
        assert 1.7 < np.median(res.points_m[res.valid, 2]) < 2.6
        # sparse and dense agree where both measured
        xi = np.round(pts[res.valid]).astype(int)
        sgbm = dense.compute(lr, rr)[xi[:, 1], xi[:, 0]]
        both = np.isfinite(sgbm)
        assert np.median(np.abs(res.disparity_px[res.valid][both] - sgbm[both])) < 0.3


# --------------------------------------------------------------------------- Middlebury


def non_occluded(gt: np.ndarray) -> np.ndarray:
    """Pixels with ground truth that the right camera also sees (z-buffer along each row)."""
    height, width = gt.shape
    valid = np.isfinite(gt)
    visible = np.zeros_like(valid)
    for y in range(height):
        row = gt[y]
        idx = np.flatnonzero(np.isfinite(row))
        xr = np.round(idx - row[idx]).astype(int)
        inside = (xr >= 0) & (xr < width)
        idx, xr = idx[inside], xr[inside]
        nearest = np.full(width, -np.inf)
        np.maximum.at(nearest, xr, row[idx])
        visible[y, idx] = row[idx] >= nearest[xr] - 1.0
    return valid & visible


def test_middlebury_sgbm_bad2_on_non_occluded_pixels(middlebury: dict[str, np.ndarray]) -> None:
    gt = middlebury["disparity"]
    disp = DenseStereo(num_disparities=64).compute(middlebury["left"], middlebury["right"])
    mask = non_occluded(gt)
    assert 0.75 < mask.mean() < 0.95
    # pixels SGBM left empty count as bad (Middlebury's "all" density, no filling)
    bad = ~(np.abs(disp - gt) <= 2.0)
    bad2 = bad[mask].mean()
    print(f"Middlebury Motorcycle quarter: SGBM bad-2.0 = {100 * bad2:.1f} % of non-occluded pixels, "
          f"coverage {100 * np.isfinite(disp)[mask].mean():.1f} %")
    assert bad2 <= 0.15


def test_middlebury_sparse_feature_disparity(middlebury: dict[str, np.ndarray]) -> None:
    gt = middlebury["disparity"]
    left, right = to_grey(middlebury["left"]), to_grey(middlebury["right"])
    pts = cv2.goodFeaturesToTrack(left, 300, 0.01, 7).reshape(-1, 2)
    disp, _score, status = SparseStereoMatcher(num_disparities=64).match(left, right, pts)
    xi = np.round(pts).astype(int)
    truth = gt[xi[:, 1], xi[:, 0]]
    ok = (status == 0) & np.isfinite(truth)
    assert ok.sum() > 150
    err = np.abs(disp[ok] - truth[ok])
    print(f"Middlebury sparse: {ok.sum()} features, median |error| {np.median(err):.3f} px")
    assert np.median(err) <= 0.5
    assert np.mean(err > 2.0) < 0.1


# --------------------------------------------------------------------------- twin renders (exact depth)


@pytest.mark.parametrize("size", [(320, 240), (640, 480), (752, 480)])
@pytest.mark.parametrize("seed", [0, 7])
def test_twin_sparse_and_dense_depth_against_truth(size: tuple[int, int], seed: int) -> None:
    renderer = PatternRenderer(*size, hfov_deg=81.2, baseline_m=0.09, seed=seed)
    stereo = SparseStereo(renderer.calibration)
    t_ns = seed * 1_000_000_000
    left, right = renderer(t_ns)
    truth = renderer.depth_m(t_ns)
    lr, rr = stereo.rectify(left, right)
    pts = cv2.goodFeaturesToTrack(lr, 300, 0.001, 5).reshape(-1, 2)
    res = stereo.match(lr, rr, pts)
    xi = np.round(pts).astype(int)
    z_true = truth[xi[:, 1], xi[:, 0]]
    # features on the board edge see two depths: judge the rest
    edge = cv2.dilate((cv2.Laplacian(truth, cv2.CV_32F) != 0).astype(np.uint8), np.ones((13, 13)))
    inner = res.valid & (edge[xi[:, 1], xi[:, 0]] == 0)
    assert inner.sum() > 100
    d_true = stereo.geometry.disparity_from_depth(z_true[inner])
    assert np.median(np.abs(res.disparity_px[inner] - d_true)) < 0.2
    rel = np.abs(res.points_m[inner, 2] - z_true[inner]) / z_true[inner]
    assert np.median(rel) < 0.02
    dense = DenseStereo()
    disp = dense.compute(lr, rr)
    good = np.isfinite(disp) & (edge == 0)
    d_dense_true = stereo.geometry.disparity_from_depth(truth)
    assert np.mean(np.abs(disp[good] - d_dense_true[good]) <= 1.0) > 0.9


# --------------------------------------------------------------------------- triangulation and points


def test_triangulation_recovers_points_and_its_covariance_is_honest() -> None:
    geom = RectifiedGeometry(400.0, 320.0, 240.0, 0.12, doffs_px=3.0)
    rng = np.random.default_rng(4)
    pts3 = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.7, 0.7, 200), rng.uniform(0.6, 6, 200)])
    x = geom.focal_px * pts3[:, 0] / pts3[:, 2] + geom.cx_px
    y = geom.focal_px * pts3[:, 1] / pts3[:, 2] + geom.cy_px
    d = geom.disparity_from_depth(pts3[:, 2])
    tri = triangulate(np.column_stack([x, y]), d, geom, sigma_disparity_px=0.25, sigma_pixel_px=0.3)
    assert np.allclose(tri.points_m, pts3, atol=1e-9)
    assert np.allclose(tri.sigma_z_m, pts3[:, 2] ** 2 * 0.25 / (400.0 * 0.12), rtol=1e-9)
    # Monte Carlo: the propagated covariance of a far point matches sampled noise within 10 %
    i = int(np.argmax(pts3[:, 2]))
    noisy_x = x[i] + rng.normal(0, 0.3, 20000)
    noisy_y = y[i] + rng.normal(0, 0.3, 20000)
    noisy_d = d[i] + rng.normal(0, 0.25 * 0.2, 20000)  # small noise: first order holds
    mc = triangulate(np.column_stack([noisy_x, noisy_y]), noisy_d, geom).points_m
    predicted = triangulate(np.array([[x[i], y[i]]]), d[i:i + 1], geom, 0.25 * 0.2, 0.3).covariance_m2[0]
    assert np.allclose(np.cov(mc.T), predicted, rtol=0.1, atol=1e-6)
    # a zero / negative disparity (at or beyond infinity) is no point
    bad = triangulate(np.array([[320.0, 240.0], [10.0, 10.0]]), np.array([-3.0, -5.0]), geom)
    assert np.all(np.isnan(bad.points_m[:, 2]))


def test_rectify_points_matches_projection() -> None:
    calib = reference_calibration()
    rect = StereoRectifier(calib)
    rng = np.random.default_rng(2)
    pts3 = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(0.8, 3, 50)])
    raw = cv2.projectPoints(pts3, np.zeros(3), np.zeros(3), calib.left.k, calib.left.opencv_distortion())[0]
    raw_r = cv2.projectPoints(pts3, cv2.Rodrigues(calib.rotation)[0], calib.translation_m, calib.right.k,
                              calib.right.opencv_distortion())[0]
    pl = rect.rectify_points(raw.reshape(-1, 2), "left")
    pr = rect.rectify_points(raw_r.reshape(-1, 2), "right")
    assert np.allclose(pl[:, 1], pr[:, 1], atol=1e-3)  # rows agree after rectification
    tri = triangulate(pl, pl[:, 0] - pr[:, 0], rect.geometry)
    assert np.allclose(rect.rect_to_left(tri.points_m), pts3, atol=1e-4)


def test_sparse_matcher_reports_why_features_fail() -> None:
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (200, 300), dtype=np.uint8), (0, 0), 1.0)
    img[:, 150:200] = 128  # flat band: no texture
    right = np.roll(img, -10, axis=1)  # every pixel shifted by 10 px
    matcher = SparseStereoMatcher(num_disparities=32, patch_px=9)
    pts = np.array([[100.0, 100.0], [2.0, 100.0], [175.0, 100.0], [250.5, 60.25]])
    disp, _score, status = matcher.match(img, right, pts)
    assert status.tolist()[:3] == [0, 1, 2]
    assert disp[0] == pytest.approx(10.0, abs=0.05)
    assert np.isnan(disp[1]) and np.isnan(disp[2])
    assert status[3] == 0 and disp[3] == pytest.approx(10.0, abs=0.1)
    # a disparity beyond the search range is not reported as a match at the range's end
    far = np.roll(img, -40, axis=1)
    _d, _s, st = matcher.match(img, far, pts[:1])
    assert st[0] != 0


def test_depth_image_encodings_and_point_cloud() -> None:
    geom = RectifiedGeometry(300.0, 160.0, 120.0, 0.1)
    disp = np.full((240, 320), 15.0, np.float32)
    disp[:10] = np.nan
    mm = DenseStereo.depth_image(disp, geom, 5, encoding="16UC1")
    m = DenseStereo.depth_image(disp, geom, 5, encoding="32FC1")
    assert mm.depth.dtype == np.uint16 and mm.depth[100, 100] == 2000 and mm.depth[0, 0] == 0
    assert m.depth.dtype == np.float32 and m.depth[100, 100] == pytest.approx(2.0) and np.isnan(m.depth[0, 0])
    assert np.allclose(mm.depth_mm()[50:], m.depth_mm()[50:])
    cloud = DenseStereo.point_cloud(disp, geom, 5, stride=4)
    assert cloud.points_m.shape[1] == 3 and np.allclose(cloud.points_m[:, 2], 2.0)
    with pytest.raises(ValueError, match="16UC1 or 32FC1"):
        DenseStereo.depth_image(disp, geom, 5, encoding="mono8")


def test_scaled_calibration_rectifies_like_the_full_one() -> None:
    calib = reference_calibration()
    half = calib.scaled(0.5)
    assert half.size == (320, 240)
    g_full = StereoRectifier(calib).geometry
    g_half = StereoRectifier(half).geometry
    assert g_half.focal_px == pytest.approx(g_full.focal_px / 2, rel=0.02)
    assert g_half.baseline_m == pytest.approx(g_full.baseline_m, rel=1e-9)
    assert isinstance(half, StereoCalibration)
