"""VO on the real EuRoC V1_01_easy micro-excerpt (95 stereo pairs, 4.7 s, the MAV nearly at rest)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.fusion import metrics
from headrig.fusion.transforms import RigidTransform
from headrig.fusion.vo import GyroIntegrator, StereoOdometry, VoConfig, gravity_attitude
from headrig.messages import ImuSample


@pytest.fixture(scope="module")
def euroc_run(stereo_data: Path) -> tuple[metrics.Trajectory, metrics.Trajectory, list]:
    from headrig.calibration_io import from_euroc_sensor_yaml
    from headrig.fusion.stereo import SparseStereo

    root = stereo_data / "euroc_v101_micro"
    mav = root / "mav0"
    calib = from_euroc_sensor_yaml((mav / "cam0/sensor.yaml").read_text(), (mav / "cam1/sensor.yaml").read_text())
    stereo = SparseStereo(calib)
    assert calib.t_cam_imu is not None
    # head = the EuRoC body (IMU) frame; cam0's T_BS places the left camera on it
    vo = StereoOdometry(stereo, t_head_camera=RigidTransform.from_matrix(np.linalg.inv(calib.t_cam_imu)),
                        rect_rotation=stereo.rectifier.rectification.r1, config=VoConfig())
    imu = np.loadtxt(mav / "imu0/data.csv", delimiter=",", comments="#")
    imu_stamps = np.loadtxt(mav / "imu0/data.csv", delimiter=",", comments="#", usecols=0, dtype=np.int64)
    gyro = GyroIntegrator()
    k, prev = 0, None
    stamps, poses, frames = [], [], []
    cv2.setNumThreads(1)
    for left_path in sorted((mav / "cam0/data").glob("*.png")):
        right_path = mav / "cam1/data" / left_path.name
        if not right_path.exists():  # pair by timestamp (cam1/data.csv lists 4 rows with no image)
            continue
        stamp = int(left_path.stem)
        while k < len(imu_stamps) and imu_stamps[k] <= stamp:
            gyro.add(ImuSample(int(imu_stamps[k]), "imu", tuple(imu[k, 4:7]), tuple(imu[k, 1:4])))
            k += 1
        left = cv2.imread(str(left_path), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(right_path), cv2.IMREAD_GRAYSCALE)
        accel = gyro.mean_accel(stamp)
        frame = vo.process(stamp, left, right, imu_rotation=gyro.rotation(prev, stamp) if prev else None,
                           attitude_world_imu=gravity_attitude(accel) if prev is None and accel is not None else None)
        prev = stamp
        stamps.append(stamp)
        poses.append(frame.pose_world_head)
        frames.append(frame)
    est = metrics.Trajectory(np.array(stamps), np.array([p.translation for p in poses]),
                             np.array([p.quat_xyzw() for p in poses]))
    # the vicon2gt ground truth (PROVENANCE: the original's orientation is inaccurate)
    gt = metrics.read_tum(root / "groundtruth/V1_01_easy_openvins_vicon2gt_tum.txt")
    ref, est = metrics.associate(gt, est)
    return ref, est, frames


def test_drift_at_rest_under_5_mm(euroc_run: tuple[metrics.Trajectory, metrics.Trajectory, list]) -> None:
    ref, est, frames = euroc_run
    assert len(est) == 95
    assert all(f.status in ("ok", "init") for f in frames)
    g = ref.matrices()
    e = est.matrices()
    # motion since the first frame, estimate vs ground truth, at every frame of the 4.7 s
    errors = [np.linalg.norm((np.linalg.inv(np.linalg.inv(e[0]) @ e[i]) @ (np.linalg.inv(g[0]) @ g[i]))[:3, 3])
              for i in range(len(e))]
    assert max(errors) < 0.005
    assert (ref.stamps_ns[-1] - ref.stamps_ns[0]) * 1e-9 > 4.6


def test_imu_seeds_the_attitude(euroc_run: tuple[metrics.Trajectory, metrics.Trajectory, list]) -> None:
    ref, est, _ = euroc_run
    # world "up" seen from the body: ground truth (Vicon, z up) vs the VO's first pose (gravity from the IMU)
    up_gt = Rotation.from_quat(ref.quats_xyzw[0]).inv().apply([0.0, 0.0, 1.0])
    up_vo = Rotation.from_quat(est.quats_xyzw[0]).inv().apply([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(up_gt @ up_vo, -1, 1))) < 1.5
