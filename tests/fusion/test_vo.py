"""fusion.vo on rendered walks with exact ground truth: accuracy, IMU seeding on vs off, fallbacks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.benchmarks import textured_room as tr
from headrig.benchmarks import vo_sequences as seqs
from headrig.fusion import metrics
from headrig.fusion.vo import GyroIntegrator, VoConfig, gravity_attitude
from headrig.messages import ImuSample


@pytest.fixture(scope="module")
def qvga_walk() -> seqs.RenderedSequence:
    return seqs.render_sequence("room", 0, "qvga", duration_s=4.0)


@pytest.fixture(scope="module")
def vga_glance() -> seqs.RenderedSequence:
    # a fast glance (50° out and back in 0.8 s, ~200 °/s peak) inside the first 2.5 s
    return seqs.render_sequence("hall", 1, "vga", duration_s=2.6, glance_every_s=2.0)


def _drift(run: seqs.SequenceRun) -> metrics.DriftResult:
    return metrics.kitti_drift(run.ground_truth, run.estimate, step_frames=1)


@pytest.mark.parametrize("use_imu", [True, False], ids=["imu", "no-imu"])
def test_qvga_walk_drift_within_target(qvga_walk: seqs.RenderedSequence, use_imu: bool) -> None:
    run = seqs.run_vo(qvga_walk, use_imu=use_imu)
    drift = _drift(run)
    assert run.path_length_m > 4.0
    assert drift.translation_pct < 1.0, drift
    assert drift.rotation_deg_per_m < 0.5, drift
    assert all(f.status in ("ok", "init") for f in run.frames)
    ate = metrics.ate(run.ground_truth, run.estimate)
    assert ate.translation_m.rmse < 0.03


def test_first_pose_takes_the_imu_attitude(qvga_walk: seqs.RenderedSequence) -> None:
    run = seqs.run_vo(qvga_walk, use_imu=True)
    gt0 = Rotation.from_quat(run.ground_truth.quats_xyzw[0])
    est0 = Rotation.from_quat(run.estimate.quats_xyzw[0])
    # roll and pitch come from gravity (accelerometer noise 0.03 m/s²): within a fraction of a degree
    up_err = np.degrees(np.arccos(np.clip(gt0.apply([0, 0, 1]) @ est0.apply([0, 0, 1]), -1, 1)))
    assert up_err < 0.5
    blind = seqs.run_vo(qvga_walk, use_imu=False)
    assert np.allclose(blind.estimate.quats_xyzw[0], [0, 0, 0, 1])


def test_fast_glance_needs_the_imu_and_is_flagged_without_it(vga_glance: seqs.RenderedSequence) -> None:
    rates = [np.linalg.norm(s.gyro_radps) for s in vga_glance.imu]
    assert np.degrees(max(rates)) > 150  # the sequence really has a fast head turn
    seeded = seqs.run_vo(vga_glance, use_imu=True)
    assert all(f.status in ("ok", "init") for f in seeded.frames)
    d = _drift(seeded)
    assert d.translation_pct < 1.0 and d.rotation_deg_per_m < 0.5, d
    blind = seqs.run_vo(vga_glance, use_imu=False)
    flagged = [f for f in blind.frames if f.status not in ("ok", "init")]
    # vision alone loses the glance: those frames must say so (never a silently wrong pose) ...
    assert flagged and all(f.status == "hold_fallback" and f.reason for f in flagged)
    # ... with a covariance that grows instead of shrinking
    i = blind.frames.index(flagged[0])
    assert np.trace(blind.frames[i].covariance[:3, :3]) > np.trace(blind.frames[i - 1].covariance[:3, :3])


@pytest.mark.parametrize("translation", ["zero", "inertial"])
def test_blind_frames_fall_back_to_imu_rotation(qvga_walk: seqs.RenderedSequence, translation: str) -> None:
    import dataclasses

    blank = range(40, 46)

    def cover_lens(i: int, frame: tr.StereoFrame) -> tr.StereoFrame:
        if i in blank:  # lens covered: a flat grey image has nothing to track
            grey = np.full_like(frame.left, 90)
            return tr.StereoFrame(frame.stamp_ns, grey, grey, frame.pose_world_head)
        return frame

    config = dataclasses.replace(VoConfig(), fallback_translation=translation)
    run = seqs.run_vo(qvga_walk, use_imu=True, config=config, frame_hook=cover_lens)
    statuses = [f.status for f in run.frames]
    assert [statuses[i] for i in blank] == ["imu_fallback"] * len(blank)
    assert all(run.frames[i].reason for i in blank)
    assert all(s in ("ok", "init") for i, s in enumerate(statuses) if i not in blank and i != blank[-1] + 1)
    gt = run.ground_truth.matrices()
    est = run.estimate.matrices()
    for i in blank:
        d_est = np.linalg.inv(est[i - 1]) @ est[i]
        d_gt = np.linalg.inv(gt[i - 1]) @ gt[i]
        assert Rotation.from_matrix(d_est[:3, :3] @ d_gt[:3, :3].T).magnitude() < np.radians(0.3)  # IMU rotation
        if translation == "zero":
            assert np.linalg.norm(d_est[:3, 3]) < 1e-9  # zero translation of the head, as asked
        assert np.trace(run.frames[i].covariance[:3, :3]) > np.trace(run.frames[blank[0] - 1].covariance[:3, :3])
    # over the 0.2 s outage the walker moves ~25 cm: dead reckoning keeps most of it, zero loses it all
    a, b = blank[0] - 1, blank[-1]
    moved_gt = np.linalg.norm(gt[b][:3, 3] - gt[a][:3, 3])
    moved_est = np.linalg.norm(est[b][:3, 3] - est[a][:3, 3])
    if translation == "inertial":
        assert abs(moved_est - moved_gt) < 0.3 * moved_gt
    else:
        assert moved_est < 0.02
    # it recovers: tracking restarts on the next textured frame and the rest of the walk is tracked
    assert statuses[-1] == "ok"


def test_gyro_integrator_constant_rate_and_gaps() -> None:
    gyro = GyroIntegrator()
    rate = np.array([0.1, -0.4, 0.9])
    for k in range(200):
        gyro.add(ImuSample(k * 8_000_000, "imu", (0.0, 0.0, 9.81), tuple(rate.tolist())))
    r = gyro.rotation(100_000_000, 700_000_000)
    assert r is not None
    np.testing.assert_allclose(r.as_rotvec(), rate * 0.6, atol=1e-9)
    assert gyro.rotation(0, 0) is not None
    assert gyro.rotation(100_000_000, 5_000_000_000) is None  # not covered: no guessing
    np.testing.assert_allclose(gyro.mean_accel(1_000_000_000), [0, 0, 9.81])


def test_preintegration_recovers_a_known_motion() -> None:
    # world: constant acceleration a while turning at a constant rate about z; the IMU reads f = Rᵀ(a - g)
    rate = np.array([0.0, 0.0, 0.8])
    accel_world = np.array([0.5, -0.2, 0.1])
    g = np.array([0.0, 0.0, -9.80665])
    gyro = GyroIntegrator()
    dt_ns = 2_000_000  # 500 Hz keeps the sample-hold error small
    for k in range(600):
        r = Rotation.from_rotvec(rate * k * dt_ns * 1e-9)
        f = r.inv().apply(accel_world - g)
        gyro.add(ImuSample(k * dt_ns, "imu", tuple(f.tolist()), tuple(rate.tolist())))
    t0, t1 = 100 * dt_ns, 500 * dt_ns
    pre = gyro.preintegrate(t0, t1)
    assert pre is not None
    rot, dv, dp = pre
    span = (t1 - t0) * 1e-9
    r0 = Rotation.from_rotvec(rate * t0 * 1e-9)
    np.testing.assert_allclose(rot.as_rotvec(), rate * span, atol=1e-9)
    # v1 - v0 = g Δt + R0 Δv and p1 - p0 - v0 Δt = ½ g Δt² + R0 Δp, with the true a
    np.testing.assert_allclose(g * span + r0.apply(dv), accel_world * span, atol=5e-3)
    np.testing.assert_allclose(0.5 * g * span**2 + r0.apply(dp), 0.5 * accel_world * span**2, atol=2e-3)
    assert gyro.preintegrate(t0, 10**10) is None


def test_gravity_attitude_levels_the_world() -> None:
    tilt = Rotation.from_euler("xyz", [12, -25, 40], degrees=True)  # R_world_imu
    accel_imu = tilt.inv().apply([0, 0, 9.81])
    est = gravity_attitude(accel_imu)
    np.testing.assert_allclose(est.apply(accel_imu), [0, 0, 9.81], atol=1e-9)
    with pytest.raises(ValueError, match="zero"):
        gravity_attitude(np.zeros(3))
