"""The chair modeler end to end through the rig simulator: the office scene's armchair at VGA, the
simulator's own camera model (lens distortion, a slightly rotated right camera, blur, Bayer noise) and
the wearer stepping left and right in front of it.

The head's world pose comes from the simulator's ground truth, standing in for visual odometry (the
modeler reads poses from the transform buffer, whoever fills it). The hand-held box and cylinder and the
furniture run through the simulator in ``headrig bench modelers_cloud --sim`` (minutes of rendering).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

sim_module = pytest.importorskip("headrig.sim.simulation", reason="the rig simulator (headrig.sim) is not installed")

from headrig.fusion.transforms import TransformBuffer  # noqa: E402
from headrig.messages import PoseStamped, StereoFramePair  # noqa: E402
from headrig.modelers.base import ModelingContext  # noqa: E402
from headrig.modelers.chair import ChairModeler  # noqa: E402

SCENE = Path(__file__).resolve().parents[3] / "recordings" / "office.toml"
RATE_HZ = 2.0


@pytest.mark.slow
def test_office_chair_through_the_simulator() -> None:
    if not SCENE.is_file():
        pytest.skip(f"scene file {SCENE} not found")
    from headrig.sim.groundtruth import models_for

    sim = sim_module.Simulation.from_files(SCENE, mode="chair", seed=1, resolution="vga")
    truth = models_for(sim.ground_truth(), "chair")[0]
    tf = TransformBuffer()
    tf.add_message(next(sim.envelopes()).message)  # /tf_static: head → cameras
    modeler = ChairModeler(ModelingContext(transforms=tf))
    stereo = sim.sources.stereo
    assert stereo is not None and sim.rig.stereo is not None
    frame = sim.rig.stereo.config.frame_id
    fed = 0
    for seg in (s for s in sim.session.segments if s.mode == "chair"):
        for t in np.arange(seg.start_s, seg.end_s, 1.0 / RATE_HZ):
            stamp = sim._ns(t)
            pos, quat = sim.head_pose_world(t)
            tf.add_pose(PoseStamped(stamp, "world", pos, quat), "head")
            left, right = stereo.render(t)
            left_info, right_info = stereo.calibration.camera_infos(stamp, frame, "camera_right")
            modeler.feed("/stereo/left/camera_info", left_info, stamp)
            modeler.feed("/stereo/right/camera_info", right_info, stamp)
            modeler.feed("/stereo", StereoFramePair(stamp, left, right, "rgb8", seq=fed, left_frame_id=frame,
                                                    right_frame_id="camera_right"), stamp)
            fed += 1
    assert fed >= 10
    (out,) = modeler.finish()
    r = out.result.to_json_dict()
    assert r["ok"], r.get("reason")
    assert r["armrests"] is truth["armrests"]
    assert abs(r["seat_height_mm"] - truth["seat_height_mm"]) <= 20
    assert abs(r["back_height_mm"] - truth["back_height_mm"]) <= 30
    assert abs((r["yaw_deg"] - truth["yaw_deg"] + 180) % 360 - 180) <= 5
    assert np.hypot(*np.subtract(r["center_mm"], truth["center_mm"])) <= 60
    assert np.allclose(r["seat_size_mm"], truth["seat_size_mm"], atol=40)
