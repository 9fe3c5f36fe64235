"""``headrig calibrate`` on synthetic checkerboard renders through a known, distorted stereo pair."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from stereo_synthetic import CheckerboardRenderer, reference_calibration

from headrig.calibration_io import load_calibration
from headrig.cli import calibrate
from headrig.fusion.calibration import BoardSpec, CalibrationModelError, calibrate_stereo


@pytest.fixture(scope="module")
def board_views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 pairs of a 9×6 board (30 mm squares) written as left/ + right/ PNGs."""
    root = tmp_path_factory.mktemp("views")
    renderer = CheckerboardRenderer(reference_calibration(), 9, 6, 0.03)
    (root / "left").mkdir()
    (root / "right").mkdir()
    for i, (rot, t) in enumerate(renderer.random_poses(12, seed=21)):
        left, right = renderer.render(rot, t)
        cv2.imwrite(str(root / "left" / f"view_{i:02d}.png"), left)
        cv2.imwrite(str(root / "right" / f"view_{i:02d}.png"), right)
    # one view with no board at all: it must be skipped, not break the run
    blank = np.full((480, 640), 128, np.uint8)
    cv2.imwrite(str(root / "left" / "view_99.png"), blank)
    cv2.imwrite(str(root / "right" / "view_99.png"), blank)
    return root


def test_calibrate_recovers_the_known_intrinsics_and_baseline(board_views: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "stereo.yaml"
    code = calibrate.run(["--folder", str(board_views), "--cols", "9", "--rows", "6", "--square-mm", "30",
                          "-o", str(out), "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["pairs_total"] == 13 and report["pairs_used"] == 12
    for key in ("rms_left_px", "rms_right_px", "rms_stereo_px"):
        assert 0 < report[key] < 0.3, key
    truth = reference_calibration()
    calib = load_calibration(out)
    for cam, ref in ((calib.left, truth.left), (calib.right, truth.right)):
        assert cam.fx == pytest.approx(ref.fx, rel=0.005)
        assert cam.fy == pytest.approx(ref.fy, rel=0.005)
        assert cam.cx == pytest.approx(ref.cx, abs=2.0)
        assert cam.cy == pytest.approx(ref.cy, abs=2.0)
    assert calib.baseline_m == pytest.approx(truth.baseline_m, rel=0.01)
    angle = np.degrees(np.arccos(np.clip((np.trace(calib.rotation.T @ truth.rotation) - 1) / 2, -1, 1)))
    assert angle < 0.3
    # the distortion is right where it matters: undistorted points agree across the image
    # (over the part of the image the board views covered; beyond it distortion is extrapolation)
    grid = np.stack(np.meshgrid(np.linspace(100, 540, 9), np.linspace(80, 400, 7)), -1).reshape(-1, 1, 2)
    a = cv2.undistortPoints(grid, calib.left.k, calib.left.opencv_distortion(), P=truth.left.k)
    b = cv2.undistortPoints(grid, truth.left.k, truth.left.opencv_distortion(), P=truth.left.k)
    assert np.max(np.linalg.norm(a - b, axis=2)) < 2.0  # the distortion itself is ~17 px there


@pytest.mark.parametrize("fmt", ["kalibr"])  # (every format's writer is covered in test_calibration_io)
def test_calibrate_writes_every_format(board_views: Path, tmp_path: Path, fmt: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / ("ros" if fmt == "ros" else "camchain.yaml")
    code = calibrate.run(["--left", str(board_views / "left" / "view_0*.png"),
                          "--right", str(board_views / "right" / "view_0*.png"),
                          "--square-mm", "30", "--format", fmt, "-o", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text
    calib = load_calibration(out)
    assert calib.baseline_m == pytest.approx(0.1, rel=0.02)


def test_calibrate_says_when_the_board_is_not_found(board_views: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    # a wrong board size: OpenCV finds nothing
    code = calibrate.run(["--left", str(board_views / "left" / "view_0[0-2].png"),
                          "--right", str(board_views / "right" / "view_0[0-2].png"),
                          "--cols", "8", "--rows", "5", "-o", str(tmp_path / "x.yaml")])
    assert code == 1
    err = capsys.readouterr().err
    assert "found in both images of 0 of 3 pairs" in err and "8x5" in err
    with pytest.raises(CalibrationModelError, match="no image pairs"):
        calibrate_stereo([], BoardSpec())


def test_side_by_side_inputs_are_split(board_views: Path, tmp_path: Path) -> None:
    for i, name in enumerate(sorted((board_views / "left").glob("view_0*.png"))[:6]):
        left = cv2.imread(str(name), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(board_views / "right" / name.name), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(tmp_path / f"sbs_{i}.png"), np.hstack([right, left]))  # swapped camera
    out = tmp_path / "sbs.yaml"
    assert calibrate.run(["--side-by-side", str(tmp_path / "sbs_*.png"), "--swap", "--square-mm", "30",
                          "-o", str(out)]) == 0
    assert load_calibration(out).translation_m[0] == pytest.approx(-0.1, rel=0.03)


def test_charuco_board_calibrates(tmp_path: Path) -> None:
    truth = reference_calibration()
    renderer = CheckerboardRenderer(truth, 7, 5, 0.04, charuco_marker_m=0.03)
    pairs = [renderer.render(rot, t) for rot, t in renderer.random_poses(8, seed=5)]
    result = calibrate_stereo(pairs, BoardSpec("charuco", 7, 5, 0.04, 0.03, "DICT_4X4_50"))
    assert result.pairs_used == 8
    assert result.rms_stereo_px < 0.5
    assert result.calibration.left.fx == pytest.approx(truth.left.fx, rel=0.01)
    assert result.calibration.baseline_m == pytest.approx(truth.baseline_m, rel=0.02)
