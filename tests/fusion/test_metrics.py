"""fusion.metrics against evo's reference values and against constructions with known answers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.fusion import metrics as m

REL = 1e-3  # PROVENANCE: "use as test expectations with a tolerance of about 1e-3 relative"


def _close(stats: m.ErrorStats, rmse: float, mean: float, median: float, maximum: float) -> None:
    assert stats.rmse == pytest.approx(rmse, rel=REL)
    assert stats.mean == pytest.approx(mean, rel=REL)
    assert stats.median == pytest.approx(median, rel=REL)
    assert stats.max == pytest.approx(maximum, rel=REL)


# --------------------------------------------------------------------------- evo reference values


@pytest.fixture
def evo_dir(stereo_data: Path) -> Path:
    return stereo_data / "evo_reference_trajectories"


def test_kitti00_ape_rpe_and_drift_match_reference(evo_dir: Path) -> None:
    gt = m.read_kitti(evo_dir / "KITTI_00_gt.txt")
    orb = m.read_kitti(evo_dir / "KITTI_00_ORB.txt")
    ref, est = m.associate(gt, orb)
    assert len(ref) == 4541
    _close(m.ate(ref, est, align="none").translation_m, 7.790289, 7.011750, 6.801632, 13.458509)
    _close(m.ate(ref, est, align="se3").translation_m, 1.303450, 1.156997, 1.065625, 3.587949)
    one = m.rpe(ref, est, 1, "frames")
    _close(one.translation_m, 0.028120, 0.019301, 0.014709, 0.302712)
    _close(one.rotation_deg, 0.114974, 0.059583, 0.041074, 2.196615)
    _close(m.rpe(ref, est, 100, "m").translation_m, 1.193976, 1.054478, 0.921494, 2.959638)
    drift = m.kitti_drift(ref, est, m.KITTI_SEGMENT_LENGTHS_M, step_frames=10)
    assert drift.segments == 3283
    assert drift.translation_pct == pytest.approx(0.6997, abs=1e-4)
    assert drift.rotation_deg_per_m == pytest.approx(0.002533, abs=1e-6)
    # KITTI 00 is 3.7 km: the scaled default lengths are KITTI's own
    assert m.default_segment_lengths(float(ref.path_lengths_m()[-1])) == m.KITTI_SEGMENT_LENGTHS_M


def test_kitti00_sptam_matches_reference(evo_dir: Path) -> None:
    ref, est = m.associate(m.read_kitti(evo_dir / "KITTI_00_gt.txt"), m.read_kitti(evo_dir / "KITTI_00_SPTAM.txt"))
    _close(m.ate(ref, est).translation_m, 3.738488, 3.490977, 3.642585, 7.768977)
    drift = m.kitti_drift(ref, est, m.KITTI_SEGMENT_LENGTHS_M, step_frames=10)
    assert drift.translation_pct == pytest.approx(1.4870, abs=1e-4)
    assert drift.rotation_deg_per_m == pytest.approx(0.005577, abs=1e-6)


def test_euroc_v102_se3_and_sim3_match_reference(evo_dir: Path) -> None:
    ref, est = m.associate(m.read_trajectory(evo_dir / "V102_groundtruth.csv"), m.read_trajectory(evo_dir / "V102.txt"))
    _close(m.ate(ref, est, "se3").translation_m, 0.091727, 0.081522, 0.077912, 0.255817)
    sim3 = m.ate(ref, est, "sim3")
    _close(sim3.translation_m, 0.083841, 0.074841, 0.071945, 0.226652)
    assert sim3.alignment is not None and sim3.alignment.scale != 1.0


def test_tum_pairs_match_reference(evo_dir: Path) -> None:
    ref, est = m.associate(m.read_tum(evo_dir / "freiburg1_xyz-groundtruth.txt"),
                           m.read_tum(evo_dir / "freiburg1_xyz-rgbdslam.txt"))
    _close(m.ate(ref, est).translation_m, 0.013470, 0.012024, 0.011183, 0.034760)
    _close(m.rpe(ref, est, 1, "m").translation_m, 0.022563, 0.021965, 0.021462, 0.032010)
    ref, est = m.associate(m.read_tum(evo_dir / "fr2_desk_groundtruth.txt"), m.read_tum(evo_dir / "fr2_desk_ORB.txt"))
    _close(m.ate(ref, est).translation_m, 0.008119, 0.007492, 0.007415, 0.024300)
    _close(m.ate(ref, est, "sim3").translation_m, 0.006123, 0.005586, 0.005305, 0.021477)


# --------------------------------------------------------------------------- constructions with known answers


def _walk(seed: int, n: int = 400, dt_ns: int = 33_333_333) -> m.Trajectory:
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0, 0.03, n))
    speed = 1.2 * dt_ns * 1e-9
    pos = np.column_stack([np.cumsum(speed * np.cos(heading)), np.cumsum(speed * np.sin(heading)),
                           1.6 + 0.02 * np.sin(np.arange(n) * 0.3)])
    rot = Rotation.from_euler("zyx", np.column_stack([heading, rng.normal(0, 0.05, n), rng.normal(0, 0.05, n)]))
    return m.Trajectory(np.arange(n, dtype=np.int64) * dt_ns + 1_700_000_000_000_000_000, pos, rot.as_quat())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_umeyama_recovers_a_known_similarity(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(50, 3)) * [3.0, 2.0, 1.0]
    rot = Rotation.random(random_state=seed).as_matrix()
    t = rng.normal(size=3) * 5
    s = float(rng.uniform(0.5, 2.0))
    y = s * x @ rot.T + t
    fit = m.umeyama(x, y, with_scale=True)
    np.testing.assert_allclose(fit.rotation, rot, atol=1e-10)
    np.testing.assert_allclose(fit.translation, t, atol=1e-9)
    assert fit.scale == pytest.approx(s, rel=1e-12)
    rigid = m.umeyama(x, x @ rot.T + t)
    assert np.linalg.det(rigid.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rigid.rotation, rot, atol=1e-10)


def test_umeyama_never_returns_a_reflection() -> None:
    x = np.random.default_rng(3).normal(size=(20, 3))
    mirrored = x * [1.0, 1.0, -1.0]
    assert np.linalg.det(m.umeyama(x, mirrored).rotation) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_rigidly_moved_estimate_has_zero_aligned_error(seed: int) -> None:
    gt = _walk(seed)
    rot = Rotation.from_euler("xyz", [10, -20, 75], degrees=True).as_matrix()
    est = gt.transformed(rot, np.array([3.0, -1.0, 0.5]))
    ref, est = m.associate(gt, est)
    assert m.ate(ref, est, "se3").translation_m.rmse < 1e-9
    assert m.ate(ref, est, "se3").rotation_deg.max < 1e-6
    assert m.ate(ref, est, "none").translation_m.rmse > 1.0
    for unit, delta in (("frames", 5), ("m", 1.0), ("s", 1.0)):
        assert m.rpe(ref, est, delta, unit, all_pairs=True).translation_m.max < 1e-9
    drift = m.kitti_drift(ref, est)
    assert drift.translation_pct < 1e-7 and drift.segments > 0


def test_scale_error_shows_as_drift_and_sim3_absorbs_it() -> None:
    gt = _walk(4)
    origin = gt.positions_m[0]
    est = m.Trajectory(gt.stamps_ns, origin + 1.02 * (gt.positions_m - origin), gt.quats_xyzw)
    drift = m.kitti_drift(gt, est)
    # every segment's translation error is exactly 2 % of its own end-to-end displacement ≤ its length
    assert 0.0 < drift.translation_pct <= 2.0 + 1e-9
    assert drift.rotation_deg_per_m < 1e-6  # arccos of the trace resolves ~1e-8 rad
    sim3 = m.ate(gt, est, "sim3")
    assert sim3.translation_m.rmse < 1e-9
    assert sim3.alignment is not None and sim3.alignment.scale == pytest.approx(1 / 1.02)
    assert m.ate(gt, est, "se3").translation_m.rmse > 1e-3


def test_constant_yaw_rate_error_gives_known_rotational_drift() -> None:
    walk = _walk(5)
    yaw_only = Rotation.from_euler("z", walk.rotations.as_euler("zyx")[:, :1])
    gt = m.Trajectory(walk.stamps_ns, walk.positions_m, yaw_only.as_quat())
    dist = gt.path_lengths_m()
    rate_deg_per_m = 0.3
    extra = Rotation.from_euler("z", rate_deg_per_m * dist[:, None], degrees=True)
    est = m.Trajectory(gt.stamps_ns, gt.positions_m, (gt.rotations * extra).as_quat())
    lengths = [2.0, 4.0]
    drift = m.kitti_drift(gt, est, segment_lengths_m=lengths, step_frames=1)
    # yaw-only rotations commute: each segment's error is rate × (its own path length), divided by L
    expected = []
    for length in lengths:
        for f in range(len(dist)):
            ahead = np.nonzero(dist > dist[f] + length)[0]
            if len(ahead):
                expected.append(rate_deg_per_m * (dist[ahead[0]] - dist[f]) / length)
    assert drift.segments == len(expected)
    assert drift.rotation_deg_per_m == pytest.approx(float(np.mean(expected)), rel=1e-6)


def test_rpe_per_second_pairs_are_one_second_apart() -> None:
    gt = _walk(6)
    est = m.Trajectory(gt.stamps_ns, gt.positions_m + np.linspace(0, 1, len(gt))[:, None] * [0.1, 0, 0],
                       gt.quats_xyzw)
    res = m.rpe(gt, est, 1.0, "s", all_pairs=True)
    # the estimate drifts 0.1 m over the sequence's length: per second that is 0.1 m / duration
    duration_s = (gt.stamps_ns[-1] - gt.stamps_ns[0]) * 1e-9
    assert res.translation_m.median == pytest.approx(0.1 / duration_s, rel=0.05)


def test_association_tolerates_offsets_and_drops_unmatched() -> None:
    gt = _walk(7, n=100)
    est = gt.subset(np.arange(0, 100, 3))
    shifted = m.Trajectory(est.stamps_ns + 4_000_000, est.positions_m, est.quats_xyzw)
    ref, e = m.associate(gt, shifted)
    assert len(e) == len(ref)
    assert len(ref) == len(est)
    np.testing.assert_array_equal(ref.stamps_ns, est.stamps_ns)
    ref, _ = m.associate(gt, shifted, max_diff_ns=3_000_000)
    assert len(ref) == 0
    ref, _ = m.associate(gt, shifted, max_diff_ns=1_000_000, offset_ns=-4_000_000)
    assert len(ref) == len(est)


def test_tum_round_trip_is_exact_in_time(tmp_path: Path) -> None:
    gt = _walk(8, n=50)
    path = tmp_path / "traj.tum"
    m.write_tum(path, gt, header="headrig test\nsecond line")
    back = m.read_tum(path)
    np.testing.assert_array_equal(back.stamps_ns, gt.stamps_ns)
    np.testing.assert_allclose(back.positions_m, gt.positions_m, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(back.quats_xyzw * gt.quats_xyzw, axis=1)), 1.0, atol=1e-9)
    assert m.read_trajectory(path).stamps_ns[0] == gt.stamps_ns[0]


def test_bad_files_say_what_is_wrong(tmp_path: Path) -> None:
    bad = tmp_path / "bad.tum"
    bad.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"bad.tum:2: TUM line needs 8 numbers"):
        m.read_tum(bad)
    bad.write_text("1 2 3\n")
    with pytest.raises(ValueError, match="cannot tell the format"):
        m.read_trajectory(bad)
    with pytest.raises(ValueError, match="associated"):
        m.ate(_walk(0, n=10), _walk(0, n=12))


def test_default_segment_lengths_scale_with_the_path() -> None:
    assert m.default_segment_lengths(20.0) == tuple(2.0 * k for k in range(1, 9))
    assert m.default_segment_lengths(55.0) == tuple(5.0 * k for k in range(1, 9))
    assert m.default_segment_lengths(9.0) == pytest.approx(tuple(0.5 * k for k in range(1, 9)))
    assert max(m.default_segment_lengths(13.0)) <= 0.8 * 13.0
    assert math.isclose(m.default_segment_lengths(1e5)[-1], 800.0)


def test_evaluate_reports_everything() -> None:
    gt = _walk(9)
    report = m.evaluate(gt, gt)
    assert report["ate"]["translation_m"]["rmse"] < 1e-9
    assert report["drift"]["translation_pct"] < 1e-7
    assert report["poses"]["associated"] == len(gt)
    assert report["path_length_m"] > 10


def test_interpolated_association_beats_nearest_on_a_dense_reference() -> None:
    # a 100 Hz ground truth turning at 200 °/s against 30 Hz estimates exactly on the true curve
    n = 1000
    t_ns = np.arange(n, dtype=np.int64) * 10_000_000
    yaw = np.radians(200.0) * t_ns * 1e-9
    gt = m.Trajectory(t_ns, np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(n)]),
                      Rotation.from_euler("z", yaw[:, None]).as_quat())
    est_t = np.arange(0, 9_900_000_000, 33_333_333, dtype=np.int64)
    est_yaw = np.radians(200.0) * est_t * 1e-9
    est = m.Trajectory(est_t, np.column_stack([np.cos(est_yaw), np.sin(est_yaw), np.zeros(len(est_t))]),
                       Rotation.from_euler("z", est_yaw[:, None]).as_quat())
    ref, e = m.associate_interpolated(gt, est)
    assert len(ref) == len(est)
    assert m.ate(ref, e, "none").rotation_deg.max < 1e-6
    # slerp + linear interpolation is exact for the rotation, near-exact for a 1 m circle's chord
    assert m.ate(ref, e, "none").translation_m.max < 2e-4
    near_ref, near_est = m.associate(gt, est)
    assert m.ate(near_ref, near_est, "none").rotation_deg.max > 0.5  # up to 5 ms apart at 200 °/s = 1°
    assert m.evaluate(gt, est)["sync"] == "interpolate"
