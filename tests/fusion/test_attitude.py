"""Attitude: against EuRoC V1_01's ground truth, on x-io's magnetometer log, and on synthetic motion."""

from __future__ import annotations

import gzip
import math
import os
from pathlib import Path

import imufusion
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.fusion.attitude import (
    GRAVITY_MPS2,
    AttitudeEstimator,
    AttitudeSettings,
    estimate_attitude,
    find_static_window,
)
from headrig.fusion.attitude_metrics import score_attitude
from headrig.messages import ImuSample, MagneticField

XIO = Path(__file__).resolve().parents[1] / "data" / "imu" / "xio_fusion_sensor_data.csv.gz"
REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = Path(os.environ.get("HEADRIG_SHARED_DATA", REPO.parent / "shared" / "data"))


# --------------------------------------------------------------------------- EuRoC V1_01_easy


def load_euroc(shared: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Rotation]:
    root = shared / "stereo" / "euroc_v101_micro"
    imu_csv = root / "mav0" / "imu0" / "data.csv"
    gt_csv = root / "groundtruth" / "V1_01_easy_openvins_vicon2gt.csv"
    if not imu_csv.exists() or not gt_csv.exists():
        pytest.skip(f"EuRoC V1_01 IMU or ground truth not in {root}")
    # stamps are read as integers: float64 cannot hold 19-digit nanoseconds
    t = np.loadtxt(imu_csv, delimiter=",", comments="#", dtype=np.int64, usecols=0)
    imu = np.loadtxt(imu_csv, delimiter=",", comments="#", usecols=range(1, 7))
    tg = np.loadtxt(gt_csv, delimiter=",", comments="#", dtype=np.int64, usecols=0)
    q_wxyz = np.loadtxt(gt_csv, delimiter=",", comments="#", usecols=(4, 5, 6, 7))
    return t, imu[:, 3:6], imu[:, 0:3], tg, Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]])


@pytest.fixture(scope="module")
def euroc_score() -> dict[str, float]:
    # module scope: the 145 s run is shared by three tests (the conftest fixture is per test)
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings not available: {SHARED_DATA} does not exist (set HEADRIG_SHARED_DATA)")
    t, acc, gyr, tg, truth = load_euroc(SHARED_DATA)
    track = estimate_attitude(t, acc, gyr, None, AttitudeSettings())
    assert track.seed is not None and track.seed.end_ns - t[0] < 3e9, "the static start must be found"
    # the ground truth runs at 20 Hz on stamps of the 200 Hz IMU clock (rounded in the file by < 1 µs)
    idx = np.searchsorted(track.stamps_ns, tg - 1000)
    keep = (idx < len(track.stamps_ns)) & (tg >= track.stamps_ns[0])
    idx, tg, truth = idx[keep], tg[keep], truth[keep]
    assert np.all(np.abs(track.stamps_ns[idx] - tg) < 1000)
    assert len(tg) > 2800  # ~145 s of ground truth
    score = score_attitude(tg, track.rotations()[idx], truth, window_s=1.0).as_dict()
    score["gyro_bias_error_radps"] = float(np.linalg.norm(np.asarray(track.seed.gyro_bias_radps) -
                                                          np.array([-0.00224703, 0.0215352, 0.0770299])))
    print("EuRoC V1_01 attitude score:", {k: round(v, 4) for k, v in score.items()})
    return score


def test_euroc_tilt_error_after_frame_alignment(euroc_score: dict[str, float]) -> None:
    assert euroc_score["tilt_deg_median"] <= 0.8
    assert euroc_score["tilt_deg_p95"] <= 1.7
    # the alignment is what the issue predicts: the GT body sits ~2.5° off the IMU axes
    assert 1.0 < euroc_score["imu_to_body_deg"] < 4.0


def test_euroc_relative_rotation_over_one_second(euroc_score: dict[str, float]) -> None:
    assert euroc_score["relative_angle_deg_median"] <= 0.15
    assert euroc_score["relative_angle_deg_p95"] <= 0.6
    # the stricter, frame-dependent version stays within the same order
    assert euroc_score["relative_rotation_deg_median"] <= 0.5


def test_euroc_static_start_gyro_bias_and_yaw_drift_reported(euroc_score: dict[str, float],
                                                             record_property: object) -> None:
    # vicon2gt's gyro bias estimate at the first pose (4.4 °/s on z); the static window's mean is within
    # 0.1 °/s of it while the MAV's rotors already shake the IMU
    assert euroc_score["gyro_bias_error_radps"] < 2e-3
    # no magnetometer: yaw is free; report its drift (over 145 s it stays within a few degrees)
    assert abs(euroc_score["yaw_drift_deg"]) < 5.0
    record_property("euroc_yaw_drift_deg", euroc_score["yaw_drift_deg"])  # type: ignore[operator]


# --------------------------------------------------------------------------- x-io log with magnetometer


@pytest.fixture(scope="module")
def xio() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    with gzip.open(XIO, "rt") as fh:
        d = np.loadtxt(fh, delimiter=",", skiprows=1)
    t = np.round(d[:, 0] * 1e9).astype(np.int64)
    return t, d[:, 4:7] * GRAVITY_MPS2, np.radians(d[:, 1:4]), d[:, 7:10]


def reference_fusion_run(t: np.ndarray, acc: np.ndarray, gyr: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """x-io's filter used the way their example does (from identity, start-up ramp, NWU): w,x,y,z."""
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(imufusion.AhrsSettings(sample_rate=100.0, convention=imufusion.CONVENTION_NWU,
                                             gain=0.5, gyroscope_range=2000.0, acceleration_rejection=10.0,
                                             magnetic_rejection=10.0, rejection_timeout=500))
    for i in range(len(t)):
        if i:
            ahrs.set_sample_period((t[i] - t[i - 1]) / 1e9)
        ahrs.update(np.degrees(gyr[i]), acc[i] / GRAVITY_MPS2, mag[i])
    return np.asarray(ahrs.get_quaternion(), dtype=float)


def test_xio_static_window_gives_gravity_and_azimuth_within_one_degree(xio: tuple[np.ndarray, ...]) -> None:
    t, acc, gyr, mag = xio
    settings = AttitudeSettings()
    window = find_static_window(t, acc, gyr, settings)
    assert window is not None and (t[window[0]] - t[0]) < 2e9
    track = estimate_attitude(t, acc, gyr, mag, settings)
    seed = track.seed
    assert seed is not None and seed.azimuth_deg is not None
    # reference: Fusion run on its own over the first 9 s (still static), converged from identity
    end = int(np.searchsorted(t, t[0] + 9_000_000_000))
    w, x, y, z = reference_fusion_run(t[:end], acc[:end], gyr[:end], mag[:end])
    ref = Rotation.from_quat([x, y, z, w])  # IMU -> NWU
    ref_up = ref.inv().apply([0.0, 0.0, 1.0])
    gravity_error = math.degrees(math.acos(min(1.0, float(np.dot(ref_up, seed.gravity_up_imu)))))
    assert gravity_error < 1.0
    # azimuth of the IMU x axis, clockwise from north: in NWU, north = +x, west = +y
    x_axis = ref.apply([1.0, 0.0, 0.0])
    ref_azimuth = math.degrees(math.atan2(-x_axis[1], x_axis[0])) % 360.0
    diff = (seed.azimuth_deg - ref_azimuth + 180.0) % 360.0 - 180.0
    assert abs(diff) < 1.0
    # the ENU output agrees: x axis at azimuth a has ENU yaw 90° - a
    yaw0 = track.rotations()[0].as_euler("ZYX", degrees=True)[0]
    assert abs((yaw0 - (90.0 - seed.azimuth_deg) + 180.0) % 360.0 - 180.0) < 1.0


def test_xio_heading_drift_over_the_whole_log(xio: tuple[np.ndarray, ...], record_property: object) -> None:
    t, acc, gyr, mag = xio
    with_mag = estimate_attitude(t, acc, gyr, mag, AttitudeSettings())
    gyro_only = estimate_attitude(t, acc, gyr, None, AttitudeSettings())
    def wrap(deg: float) -> float:
        return (deg + 180.0) % 360.0 - 180.0

    # both runs start and end at rest, nearly level: compare yaw at the two ends (the rig turned
    # three times in between, which does not matter here)
    yaw_mag = with_mag.rotations()[[0, -1]].as_euler("ZYX", degrees=True)[:, 0]
    yaw_gyro = gyro_only.rotations()[[0, -1]].as_euler("ZYX", degrees=True)[:, 0]
    heading_change_mag = wrap(yaw_mag[1] - yaw_mag[0])
    gyro_drift = wrap((yaw_gyro[1] - yaw_gyro[0]) - heading_change_mag)
    print(f"x-io log: heading change start->end with magnetometer {heading_change_mag:.2f} deg, "
          f"gyro-only heading drift vs magnetometer {gyro_drift:.2f} deg over {(t[-1] - t[0]) / 1e9:.0f} s")
    record_property("xio_gyro_heading_drift_deg", gyro_drift)  # type: ignore[operator]
    # the log starts and ends at rest in about the same pose
    assert abs(heading_change_mag) < 5.0
    assert abs(gyro_drift) < 5.0
    # tilt stays consistent with the accelerometer whenever the log is quasi-static
    quiet = np.abs(np.linalg.norm(acc, axis=1) / GRAVITY_MPS2 - 1) < 0.02
    quiet &= np.linalg.norm(gyr, axis=1) < np.radians(5)
    up = with_mag.rotations().inv().apply([0.0, 0.0, 1.0])
    a = acc / np.linalg.norm(acc, axis=1)[:, None]
    err = np.degrees(np.arccos(np.clip(np.sum(up * a[with_mag.first_index:], axis=1), -1, 1)))
    err = err[quiet[with_mag.first_index:]]
    assert np.median(err) < 0.5


# --------------------------------------------------------------------------- synthetic


def still(rotation: Rotation, seconds: float = 3.0, rate: float = 125.0, noise: float = 0.0, seed: int = 0,
          field_uT: tuple[float, float, float] = (0.0, 20.0, -40.0)):
    """A motionless IMU at ``rotation`` (IMU -> ENU) under gravity and a field pointing north and down."""
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    t = (np.arange(n) * 1e9 / rate).astype(np.int64) + 1_700_000_000_000_000_000
    acc = np.tile(rotation.inv().apply([0.0, 0.0, GRAVITY_MPS2]), (n, 1)) + rng.normal(0, noise, (n, 3))
    mag = np.tile(rotation.inv().apply(field_uT), (n, 1)) + rng.normal(0, noise, (n, 3))
    gyr = rng.normal(0, noise * 0.01, (n, 3)) + np.array([0.01, -0.02, 0.005])  # a bias to find
    return t, acc, gyr, mag


@pytest.mark.parametrize("seed", range(6))
def test_static_pose_with_magnetometer_is_recovered_in_enu(seed: int) -> None:
    truth = Rotation.random(random_state=seed)
    t, acc, gyr, mag = still(truth, noise=0.02, seed=seed)
    track = estimate_attitude(t, acc, gyr, mag)
    err = np.degrees((track.rotations()[-1] * truth.inv()).magnitude())
    assert err < 0.5
    assert track.seed is not None
    assert np.allclose(track.seed.gyro_bias_radps, [0.01, -0.02, 0.005], atol=2e-3)


def test_a_flat_imu_facing_north_has_yaw_90_in_enu() -> None:
    # x axis to the north, z up: ENU yaw (from east, counter-clockwise) is +90°
    t, acc, gyr, mag = still(Rotation.from_euler("z", 90, degrees=True))
    track = estimate_attitude(t, acc, gyr, mag)
    assert track.rotations()[-1].as_euler("ZYX", degrees=True)[0] == pytest.approx(90.0, abs=0.2)
    assert track.seed is not None and track.seed.azimuth_deg == pytest.approx(0.0, abs=0.2)


def test_declination_turns_magnetic_into_true_north() -> None:
    # flat, x axis at magnetic north; 10° east declination: x points 10° east of true north (yaw 80°)
    t, acc, gyr, mag = still(Rotation.from_euler("z", 90, degrees=True))
    track = estimate_attitude(t, acc, gyr, mag, AttitudeSettings(declination_deg=10.0))
    assert track.rotations()[-1].as_euler("ZYX", degrees=True)[0] == pytest.approx(80.0, abs=0.2)
    assert track.rotations()[0].as_euler("ZYX", degrees=True)[0] == pytest.approx(80.0, abs=0.2)
    assert track.seed is not None and track.seed.azimuth_deg == pytest.approx(10.0, abs=0.2)


def test_a_turn_is_followed_and_streaming_equals_batch() -> None:
    rate = 200.0
    t, acc, gyr, _ = still(Rotation.identity(), seconds=2.0, rate=rate)
    n_turn = int(3 * rate)
    omega = math.radians(30.0)  # 30 °/s about z for 3 s = 90°
    t_turn = t[-1] + ((np.arange(1, n_turn + 1)) * 1e9 / rate).astype(np.int64)
    acc_turn = np.tile([0.0, 0.0, GRAVITY_MPS2], (n_turn, 1))
    gyr_turn = np.tile([0.01, -0.02, 0.005 + omega], (n_turn, 1))
    T = np.concatenate([t, t_turn])
    A = np.vstack([acc, acc_turn])
    G = np.vstack([gyr, gyr_turn])
    track = estimate_attitude(T, A, G)
    yaw = track.rotations().as_euler("ZYX", degrees=True)[:, 0]
    assert yaw[-1] - yaw[0] == pytest.approx(90.0, abs=0.5)
    est = AttitudeEstimator(AttitudeSettings(nominal_rate_hz=rate))
    outs = [est.update(ImuSample(int(T[i]), "imu", tuple(A[i]), tuple(G[i])), None) for i in range(len(T))]
    assert outs[0] is None  # collecting the static window
    assert outs[-1] is not None
    assert np.allclose(outs[-1].orientation_xyzw, track.orientations_xyzw[-1], atol=1e-6)


def test_streaming_accepts_magnetic_field_messages() -> None:
    truth = Rotation.from_euler("xyz", [10, -20, 135], degrees=True)
    t, acc, gyr, mag = still(truth, seconds=2.0)
    est = AttitudeEstimator()
    out = None
    for i in range(len(t)):
        out = est.update(ImuSample(int(t[i]), "imu", tuple(acc[i]), tuple(gyr[i])),
                         MagneticField(int(t[i]), "imu", tuple(mag[i])))
    assert out is not None and out.heading_from_magnetometer
    assert np.degrees((out.rotation() * truth.inv()).magnitude()) < 0.5


def test_no_static_window_falls_back_to_the_accelerometer() -> None:
    rate = 100.0
    n = int(7 * rate)
    t = (np.arange(n) * 1e9 / rate).astype(np.int64)
    phase = np.arange(n) / rate
    gyr = np.column_stack([0.5 * np.sin(phase * 3), 0.4 * np.cos(phase * 2), 0.3 * np.ones(n)])
    acc = np.tile([0.0, 0.0, GRAVITY_MPS2], (n, 1))
    est = AttitudeEstimator(AttitudeSettings(nominal_rate_hz=rate, max_seed_wait_s=5.0))
    outs = [est.update_values(int(t[i]), acc[i], gyr[i]) for i in range(n)]
    first = next(i for i, o in enumerate(outs) if o is not None)
    assert first == pytest.approx(5 * rate, abs=2)
    assert est.seed is not None and est.seed.gyro_bias_radps == (0.0, 0.0, 0.0)


def test_out_of_order_samples_are_refused() -> None:
    est = AttitudeEstimator()
    est.update_values(2_000, np.array([0, 0, 9.8]), np.zeros(3))
    est.update_values(3_000, np.array([0, 0, 9.8]), np.zeros(3))
    with pytest.raises(ValueError, match="time order"):
        est.update_values(1_000, np.array([0, 0, 9.8]), np.zeros(3))
