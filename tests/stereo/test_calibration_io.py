"""Calibration files: OpenCV FileStorage, ROS camera_info and Kalibr camchain load to the same numbers;
EuRoC sensor.yaml loads; bad files give clear errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from headrig.calibration_io import (
    from_kalibr_yaml,
    from_opencv_yaml,
    from_ros_yaml_pair,
    load_calibration,
    read_calibration,
    ros_yaml_pair,
    save_calibration,
    sniff_format,
    to_kalibr_yaml,
    to_opencv_yaml,
)
from headrig.errors import CalibrationError
from headrig.fusion.calibration import CameraModel, StereoCalibration


def make_calibration(seed: int, model: str = "plumb_bob", width: int = 640, height: int = 480) -> StereoCalibration:
    rng = np.random.default_rng(seed)

    def cam(name: str) -> CameraModel:
        f = rng.uniform(300, 900)
        k = [[f, 0, width / 2 + rng.uniform(-20, 20)], [0, f * rng.uniform(0.98, 1.02), height / 2 + rng.uniform(-20, 20)],
             [0, 0, 1]]
        if model == "equidistant":
            d = rng.uniform(-0.05, 0.05, 4)
        else:
            d = np.r_[rng.uniform(-0.3, 0.1), rng.uniform(-0.05, 0.1), rng.uniform(-1e-3, 1e-3, 2), 0.0]
        return CameraModel(width, height, k, d, model, name)

    rot = Rotation.from_euler("xyz", rng.uniform(-2, 2, 3), degrees=True).as_matrix()
    t = np.array([-rng.uniform(0.05, 0.3), rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005)])
    t_cam_imu = np.eye(4)
    t_cam_imu[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    t_cam_imu[:3, 3] = rng.uniform(-0.1, 0.1, 3)
    return StereoCalibration(cam("left"), cam("right"), rot, t, None, t_cam_imu, float(rng.uniform(-0.02, 0.02)))


def roundtrip_all(calib: StereoCalibration) -> dict[str, StereoCalibration]:
    left, right = ros_yaml_pair(calib)
    return {
        "opencv": from_opencv_yaml(to_opencv_yaml(calib)),
        "kalibr": from_kalibr_yaml(to_kalibr_yaml(calib)),
        "ros": from_ros_yaml_pair(left, right),
    }


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("model", ["plumb_bob", "equidistant"])
def test_all_three_formats_roundtrip_to_the_same_numbers(seed: int, model: str) -> None:
    calib = make_calibration(seed, model)
    loaded = roundtrip_all(calib)
    # OpenCV and Kalibr store every number: bit-identical
    for fmt in ("opencv", "kalibr"):
        assert loaded[fmt].allclose(calib, rtol=0, atol=0), fmt
        assert np.array_equal(loaded[fmt].t_cam_imu, calib.t_cam_imu)
        assert loaded[fmt].timeshift_cam_imu_s == calib.timeshift_cam_imu_s
    # ROS stores R, T only through the rectification (R = R2ᵀR1, T = R2ᵀ·P2 baseline): equal to ~1e-12
    assert loaded["ros"].allclose(calib, rtol=1e-10, atol=1e-12)
    # and all three rectify identically
    for fmt, other in loaded.items():
        assert other.rectify().allclose(calib.rectify(), rtol=1e-9, atol=1e-9), fmt


def test_chained_conversions_keep_the_numbers(tmp_path: Path) -> None:
    calib = make_calibration(11)
    save_calibration(calib, tmp_path / "a.yaml", "opencv")
    save_calibration(load_calibration(tmp_path / "a.yaml"), tmp_path / "ros", "ros")
    save_calibration(load_calibration(tmp_path / "ros"), tmp_path / "camchain.yaml", "kalibr")
    final = load_calibration(tmp_path / "camchain.yaml")
    assert final.allclose(calib, rtol=1e-10, atol=1e-12)
    assert sorted(p.name for p in (tmp_path / "ros").iterdir()) == ["left.yaml", "right.yaml"]


@settings(max_examples=25, deadline=None)
@given(fx=st.floats(50, 5000), cx=st.floats(0, 640, allow_subnormal=False), k1=st.floats(-1, 1), tx=st.floats(0.01, 2.0),
       yaw=st.floats(-10, 10))
def test_hypothesis_opencv_and_kalibr_are_exact(fx: float, cx: float, k1: float, tx: float, yaw: float) -> None:
    cam = CameraModel(640, 480, [[fx, 0, cx], [0, fx, 240], [0, 0, 1]], [k1, 0.0, 0.0, 0.0], "plumb_bob")
    rot = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
    calib = StereoCalibration(cam, cam, rot, np.array([-tx, 0.0, 0.0]))
    assert from_opencv_yaml(to_opencv_yaml(calib)).allclose(calib, rtol=0, atol=0)
    assert from_kalibr_yaml(to_kalibr_yaml(calib)).allclose(calib, rtol=0, atol=0)


def test_opencv_file_is_readable_by_cv2_filestorage(tmp_path: Path) -> None:
    calib = make_calibration(3)
    path = save_calibration(calib, tmp_path / "stereo.yaml", "opencv")[0]
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("M1").mat(), calib.left.k)
    assert np.array_equal(fs.getNode("T").mat().ravel(), calib.translation_m)
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()


def test_camera_info_right_projection_carries_baseline() -> None:
    calib = make_calibration(5)
    left, right = calib.camera_infos(123, "camera_left", "camera_right")
    assert left.stamp_ns == right.stamp_ns == 123
    assert left.frame_id == "camera_left" and right.frame_id == "camera_right"
    assert left.p[3] == 0.0
    assert right.p[3] == pytest.approx(-right.p[0] * calib.baseline_m, rel=1e-9)
    assert left.k == tuple(calib.left.k.ravel())


def test_euroc_sensor_yaml_loads(euroc_root: Path) -> None:
    bundle = read_calibration(euroc_root / "mav0")
    calib = bundle.calibration
    assert bundle.format == "euroc"
    assert [name for name, _ in bundle.files] == ["cam0/sensor.yaml", "cam1/sensor.yaml"]
    assert bundle.files[0][1] == (euroc_root / "mav0/cam0/sensor.yaml").read_bytes()
    assert calib.size == (752, 480)
    assert calib.left.fx == 458.654 and calib.right.cy == 255.238
    assert calib.left.d.tolist() == [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    assert calib.baseline_m == pytest.approx(0.1101, abs=2e-4)
    assert calib.translation_m[0] < 0  # the right camera is to the right: p_right = R p_left + T
    assert calib.rectify().focal_px == pytest.approx(436, abs=1)
    # T_cam_imu is the inverse of cam0's T_BS
    t_bs = np.array([0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
                     0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
                     -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
                     0.0, 0.0, 0.0, 1.0]).reshape(4, 4)
    assert np.allclose(calib.t_cam_imu @ t_bs, np.eye(4), atol=1e-12)
    # the two files given explicitly load the same
    again = load_calibration(euroc_root / "mav0/cam0/sensor.yaml", euroc_root / "mav0/cam1/sensor.yaml")
    assert again.allclose(calib, rtol=0, atol=0)
    # and it converts to every format without loss
    for fmt, other in roundtrip_all(calib).items():
        assert other.allclose(calib, rtol=1e-10, atol=1e-12), fmt


@pytest.mark.parametrize("text, message", [
    ("just: words\n", "not a calibration file"),
    ("cam0:\n  camera_model: omni\n", "cam1"),
    ("%YAML:1.0\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n",
     "missing matrix D1"),
])
def test_bad_files_raise_clear_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "calib.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=message):
        load_calibration(path)


def test_one_ros_file_needs_its_partner(tmp_path: Path) -> None:
    left, _right = ros_yaml_pair(make_calibration(1))
    (tmp_path / "left.yaml").write_text(left)
    with pytest.raises(CalibrationError, match="right camera"):
        load_calibration(tmp_path / "left.yaml")
    assert sniff_format(left) == "ros"


def test_kalibr_refuses_a_model_it_cannot_hold() -> None:
    calib = make_calibration(2)
    cam = CameraModel(640, 480, calib.left.k, [-0.2, 0.05, 0, 0, 0.01], "plumb_bob")
    with pytest.raises(CalibrationError, match="radtan"):
        to_kalibr_yaml(StereoCalibration(cam, cam, np.eye(3), [-0.1, 0, 0]))


def test_missing_file_and_folder_errors(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="does not exist"):
        load_calibration(tmp_path / "nope.yaml")
    with pytest.raises(CalibrationError, match="no calibration found"):
        load_calibration(tmp_path)
