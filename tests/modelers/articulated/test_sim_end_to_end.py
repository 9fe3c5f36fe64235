"""End to end through the rig simulator: the office scene's refrigerator door and the small office's drawer,
each opened by a helper, seen by the simulated head-mounted Kinect-like depth camera (its own noise,
quantisation, holes).

The head's world pose comes from the simulator's ground truth, standing in for visual odometry (the
modeler reads poses from the transform buffer, whoever fills it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

sim_module = pytest.importorskip("headrig.sim.simulation", reason="the rig simulator (headrig.sim) is not installed")

from headrig.fusion.transforms import TransformBuffer  # noqa: E402
from headrig.messages import CameraInfo, DepthImage, PoseStamped  # noqa: E402
from headrig.modelers.articulated import ArticulatedModeler  # noqa: E402
from headrig.modelers.articulated.joints import axis_angle_error_deg, line_distance  # noqa: E402
from headrig.modelers.base import ModelingContext  # noqa: E402

RECORDINGS = Path(__file__).resolve().parents[3] / "recordings"
RATE_HZ = 3.0      # every 10th depth frame of the 30 Hz camera: keeps each case at ~15 s


def simulate_and_model(scene: Path) -> tuple[dict, dict]:
    """Run the scene's articulated mode through the simulator's depth camera into the modeler."""
    from headrig.sim.groundtruth import models_for

    sim = sim_module.Simulation.from_files(scene, mode="articulated", seed=1)
    truth = models_for(sim.ground_truth(), "articulated")[0]
    tf = TransformBuffer()
    tf.add_message(next(sim.envelopes()).message)        # /tf_static: head → camera_depth
    modeler = ArticulatedModeler(ModelingContext(transforms=tf))
    depth = sim.sources.depth
    info = depth.camera_info()
    frame = sim.rig.depth.config.frame_id
    fed = 0
    for seg in (s for s in sim.session.segments if s.mode == "articulated"):
        for t in np.arange(seg.start_s, seg.end_s, 1.0 / RATE_HZ):
            stamp = sim._ns(t)
            pos, quat = sim.head_pose_world(t)
            tf.add_pose(PoseStamped(stamp, "world", pos, quat), "head")
            modeler.feed("/depth/camera_info", CameraInfo(stamp, frame, **info), stamp)
            modeler.feed("/depth/image", DepthImage(stamp, frame, depth.render(t), "16UC1", seq=fed), stamp)
            fed += 1
    assert fed >= 40
    (out,) = modeler.finish()
    r = out.result.to_json_dict()
    assert r["ok"], r.get("reason")
    assert r["frame"] == "world"
    return r, truth


def check_size(r: dict, truth: dict) -> None:
    w, _, h = r["part_size_mm"]
    tw, _, th = truth["part_size_mm"]
    assert abs(w / tw - 1) <= 0.02, (w, tw)
    assert abs(h / th - 1) <= 0.02, (h, th)


def test_office_refrigerator_door_through_the_simulator():
    scene = RECORDINGS / "office.toml"
    if not scene.is_file():
        pytest.skip(f"scene file {scene} not found")
    r, truth = simulate_and_model(scene)
    assert r["joint"] == truth["joint"] == "revolute"
    assert axis_angle_error_deg(np.array(r["axis_dir"]), np.array(truth["axis_dir"])) <= 1.0
    assert line_distance(np.array(r["axis_point_mm"]), np.array(r["axis_dir"]), np.array(truth["axis_point_mm"]),
                         np.array(truth["axis_dir"])) <= 10.0
    assert np.dot(r["axis_dir"], truth["axis_dir"]) > 0
    check_size(r, truth)
    # the helper hides the door front past ~50°: the observed range is what was seen, never more
    assert 40.0 <= r["range_deg"] <= truth["range_deg"] + 2.0


def test_small_office_drawer_through_the_simulator():
    """The helper stands in front of the drawer while pulling it: most frames show part of the front."""
    scene = RECORDINGS / "small_office.toml"
    if not scene.is_file():
        pytest.skip(f"scene file {scene} not found")
    r, truth = simulate_and_model(scene)
    assert r["joint"] == truth["joint"] == "prismatic"
    assert axis_angle_error_deg(np.array(r["axis_dir"]), np.array(truth["axis_dir"])) <= 1.0
    assert np.dot(r["axis_dir"], truth["axis_dir"]) > 0
    assert abs(r["range_mm"] - truth["range_mm"]) <= 10.0
    check_size(r, truth)
