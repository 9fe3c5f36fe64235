"""The VO node end to end: a recording in, /vo/odometry + /tf + a TUM trajectory out, graded by eval."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from headrig.benchmarks import vo_sequences as seqs
from headrig.bus import Envelope
from headrig.fusion import metrics
from headrig.fusion.transforms import RigidTransform
from headrig.messages import Odometry, StereoFramePair, TransformBatch
from headrig.odometry import OdometryStage
from headrig.replay import read_log


@pytest.fixture(scope="module")
def walk_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("vo") / "walk.mcap"
    return Path(seqs.write_sequence_log(str(path), "room", 3, "qvga", duration_s=3.0))


def test_replay_writes_a_trajectory_that_eval_grades(walk_log: Path, tmp_path: Path, cli) -> None:  # type: ignore[no-untyped-def]
    traj = tmp_path / "vo.tum"
    out = tmp_path / "replayed.mcap"
    res = cli("replay", walk_log, "--trajectory", traj, "--record", out, "--no-progress")
    assert res.code == 0, res
    est = metrics.read_tum(traj)
    assert len(est) == 90
    res = cli("eval", traj, "--gt", walk_log, "--json")
    assert res.code == 0, res
    report = json.loads(res.out.strip().splitlines()[-1])
    assert report["poses"]["associated"] == 90
    assert report["drift"]["translation_pct"] < 1.0
    assert report["drift"]["rotation_deg_per_m"] < 0.5
    assert report["ate"]["translation_m"]["rmse"] < 0.02
    # the recording of the replay carries the odometry and the world → head transforms at the camera rate
    odometry = [e.message for e in read_log(out, topics=["/vo/odometry"])]
    tfs = [e.message for e in read_log(out, topics=["/tf"])]
    assert len(odometry) == 90 and all(isinstance(o, Odometry) for o in odometry)
    assert odometry[-1].child_frame_id == "head" and odometry[-1].frame_id == "world"
    cov = np.asarray(odometry[-1].pose_covariance).reshape(6, 6)
    assert np.all(np.diag(cov) > 0) and np.allclose(cov, cov.T)
    assert all(isinstance(t, TransformBatch) and t.transforms[0].child_frame == "head" for t in tfs)
    assert len(tfs) == 90
    # the inlier stereo points go into a world map by the published poses: they lie inside the room
    from headrig.fusion.mapping import WorldMap

    world = WorldMap(voxel_m=0.05)
    for env in read_log(out, topics=["/tf", "/vo/points"]):
        world.handle(env.message)
    world.flush(force=True)
    pts = world.points("stereo")
    assert len(pts) > 200
    # the VO's world starts at the first head pose (gravity-levelled); the room's frame is the simulator's
    gt0 = next(iter(read_log(walk_log, topics=["/ground_truth/pose"]))).message
    t_room_head0 = RigidTransform.from_xyzw(gt0.position_m, gt0.orientation_xyzw)
    t_vo_head0 = RigidTransform.from_xyzw(odometry[0].position_m, odometry[0].orientation_xyzw)
    pts = (t_room_head0 @ t_vo_head0.inverse()).apply(pts)
    inside = np.all((pts > [-0.1, -0.1, -0.1]) & (pts < [6.1, 5.1, 2.7]), axis=1)
    assert inside.mean() > 0.97


def test_eval_reads_ground_truth_from_the_log(walk_log: Path, tmp_path: Path, cli) -> None:  # type: ignore[no-untyped-def]
    gt = [e.message for e in read_log(walk_log, topics=["/ground_truth/pose"])]
    traj = metrics.Trajectory(np.array([p.stamp_ns for p in gt]), np.array([p.position_m for p in gt]),
                              np.array([p.orientation_xyzw for p in gt]))
    metrics.write_tum(tmp_path / "gt.tum", traj)
    res = cli("eval", tmp_path / "gt.tum", "--gt", walk_log)
    assert res.code == 0 and "rmse 0.0000 m" in res.out, res
    res = cli("eval", tmp_path / "gt.tum", "--gt", walk_log, "--gt-topic", "/nothing")
    assert res.code == 1 and "no PoseStamped messages on /nothing" in res.err, res


def test_stage_without_imu_or_camera_info(walk_log: Path) -> None:
    envelopes = list(read_log(walk_log))
    # no IMU: vision alone still tracks the short walk
    stage = OdometryStage()
    out: list[Envelope] = []
    for env in envelopes:
        if env.topic != "/imu/data":
            stage.handle(env, out.append)
    stage.close(out.append)
    statuses = [e.message.status for e in out if e.topic == "/vo/odometry"]
    assert len(statuses) == 90 and statuses.count("ok") == 89
    # no camera_info: nothing is published (and nothing crashes); the calibration is needed
    stage = OdometryStage()
    out = []
    for env in envelopes:
        if "camera_info" not in env.topic:
            stage.handle(env, out.append)
    stage.close(out.append)
    assert not [e for e in out if e.topic == "/vo/odometry"]
    assert any(isinstance(e.message, StereoFramePair) for e in envelopes)


def test_vo_off_and_auto(walk_log: Path, tmp_path: Path, cli) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "off.mcap"
    assert cli("replay", walk_log, "--vo", "off", "--record", out, "--no-progress").code == 0
    assert not list(read_log(out, topics=["/vo/odometry"]))


def test_stage_creation_follows_the_options(walk_log: Path) -> None:
    import argparse

    from headrig import odometry

    def args(**kw: object) -> argparse.Namespace:
        base = {"vo": "auto", "trajectory": None, "vo_no_imu": False, "vo_fallback": "inertial",
                "log": [str(walk_log)], "poses_from_ground_truth": False}
        base.update(kw)
        return argparse.Namespace(**base)

    assert isinstance(odometry.create(args()), OdometryStage)  # stereo, no /vo/odometry of its own
    assert odometry.create(args(vo="off")) is None
    assert odometry.create(args(poses_from_ground_truth=True)) is None  # the ground truth stands in
    stage = odometry.create(args(vo="on", vo_no_imu=True, vo_fallback="zero"))
    assert stage is not None and not stage.config.use_imu and stage.config.fallback_translation == "zero"
