"""End to end: rendered opening sequences (doors and drawers of several sizes, hinge sides, camera
placements and seeds; 5 mm depth noise, dropouts, holes, grazing-angle loss, an arm) through the modeler."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from articulated_helpers import arm_fraction_of_movable, axis_errors, run_modeler

from headrig.modelers.articulated import ArticulatedModeler
from headrig.modelers.articulated.testscene import SceneSpec, render_sequence
from headrig.modelers.base import ModelingContext

DOORS = {
    "fridge-left": SceneSpec(seed=0, frames=50),
    "fridge-right": SceneSpec(hinge="right", camera_mm=(-300.0, -2000.0, 1450.0), seed=1, frames=50),
    "cabinet-small": SceneSpec(part_size_mm=(450.0, 40.0, 600.0), part_bottom_mm=300.0,
                               body_size_mm=(500.0, 500.0, 1000.0), camera_mm=(250.0, -1500.0, 1300.0),
                               travel=85.0, seed=2, frames=50),
    "tall-close-sway": SceneSpec(part_size_mm=(720.0, 60.0, 1350.0), part_bottom_mm=150.0,
                                 body_size_mm=(780.0, 700.0, 1800.0), camera_mm=(200.0, -1500.0, 1500.0),
                                 travel=100.0, hinge="right", head_sway_mm=40.0, seed=3, frames=40),
}
DRAWERS = {
    "drawer-small": SceneSpec(kind="prismatic", part_size_mm=(400.0, 25.0, 200.0), part_bottom_mm=500.0,
                              body_size_mm=(500.0, 550.0, 900.0), travel=250.0, camera_mm=(100.0, -1600.0, 1400.0),
                              seed=4, frames=50),
    "drawer-wide-side": SceneSpec(kind="prismatic", part_size_mm=(600.0, 35.0, 300.0), part_bottom_mm=800.0,
                                  body_size_mm=(700.0, 650.0, 1300.0), travel=400.0,
                                  camera_mm=(450.0, -1900.0, 1600.0), seed=5, frames=50),
    # a thin front nearly flush with the cabinet: merged with the cabinet's face while closed, its track
    # starts late and is followed back to the closed pose
    "drawer-flush-thin": SceneSpec(kind="prismatic", part_size_mm=(410.0, 33.0, 168.0), part_bottom_mm=575.0,
                                   body_size_mm=(560.0, 630.0, 1095.0), travel=211.0,
                                   camera_mm=(45.0, -1765.0, 1320.0), seed=22, frames=50),
}
_CACHE: dict[str, tuple] = {}


def modeled(name: str):
    """Render + model a named scene once per test session."""
    if name not in _CACHE:
        spec = {**DOORS, **DRAWERS}[name]
        seq = render_sequence(spec)
        modeler, outputs = run_modeler(seq)
        _CACHE[name] = (seq, modeler, outputs)
    return _CACHE[name]


def check_size(result: dict, seq) -> None:
    w, _t, h = result["part_size_mm"]
    assert abs(w / seq.part_size_mm[0] - 1) <= 0.02, (w, seq.part_size_mm)
    assert abs(h / seq.part_size_mm[2] - 1) <= 0.02, (h, seq.part_size_mm)


@pytest.mark.parametrize("name", list(DOORS))
def test_door_axis_size_and_arm(name):
    seq, modeler, outputs = modeled(name)
    assert len(outputs) == 1
    r = outputs[0].result.to_json_dict()
    assert r["ok"], r.get("reason")
    assert r["joint"] == "revolute"
    assert r["frame"] == "world"
    ang, dist = axis_errors(r, seq)
    assert ang <= 1.0, ang
    assert dist <= 10.0, dist
    # the axis points the way the door opens (right-hand rule), the range is what was seen
    assert np.dot(r["axis_dir"], seq.axis_dir) > 0
    assert 40.0 <= r["range_deg"] <= seq.spec.travel + 2.0
    check_size(r, seq)
    assert r["movable_surfaces"] >= 1
    worst_arm, _ = arm_fraction_of_movable(modeler, seq)
    assert worst_arm < 0.5


@pytest.mark.parametrize("name", list(DRAWERS))
def test_drawer_direction_travel_size_and_arm(name):
    seq, modeler, outputs = modeled(name)
    r = outputs[0].result.to_json_dict()
    assert r["ok"], r.get("reason")
    assert r["joint"] == "prismatic"
    ang, _ = axis_errors(r, seq)
    assert ang <= 1.0, ang
    assert abs(r["range_mm"] - seq.spec.travel) <= 10.0, r["range_mm"]
    assert np.dot(r["axis_dir"], seq.axis_dir) > 0          # opening direction
    check_size(r, seq)
    worst_arm, _ = arm_fraction_of_movable(modeler, seq)
    assert worst_arm < 0.5


def test_arm_is_segmented_somewhere_and_never_movable():
    """The arm must really be in the data as surfaces (else 'never movable' proves nothing)."""
    arm_surfaces = 0
    for name in list(DOORS) + list(DRAWERS):
        seq, modeler, _ = modeled(name)
        worst, n_arm = arm_fraction_of_movable(modeler, seq)
        assert worst < 0.5, name
        arm_surfaces += n_arm
    assert arm_surfaces >= 5


def test_result_keys_urdf_mesh_and_markers():
    _seq, _modeler, outputs = modeled("fridge-left")
    out = outputs[0]
    r = out.result.to_json_dict()
    for key in ("mode", "joint", "axis_point_mm", "axis_dir", "range_deg", "part_size_mm", "movable_surfaces"):
        assert key in r
    assert r["mode"] == "articulated" and len(r["axis_point_mm"]) == 3 and len(r["part_size_mm"]) == 3
    assert abs(np.linalg.norm(r["axis_dir"]) - 1.0) < 1e-3
    # URDF: parses, one joint, the estimated axis, limits from the observed range
    root = ET.fromstring(out.extra_files["part.urdf"])
    assert root.tag == "robot"
    assert {link.get("name") for link in root.findall("link")} == {"body", "part"}
    joints = root.findall("joint")
    assert len(joints) == 1 and joints[0].get("type") == "revolute"
    axis = np.array([float(v) for v in joints[0].find("axis").get("xyz").split()])
    assert np.allclose(axis, r["axis_dir"], atol=1e-4)
    origin = np.array([float(v) for v in joints[0].find("origin").get("xyz").split()])
    assert np.allclose(origin * 1000.0, r["axis_point_mm"], atol=0.5)
    limit = joints[0].find("limit")
    assert float(limit.get("lower")) == pytest.approx(0.0, abs=1e-6)
    assert float(limit.get("upper")) == pytest.approx(np.radians(r["range_deg"]), rel=1e-3)
    size = [float(v) for v in root.find("link[@name='part']/visual/geometry/box").get("size").split()]
    assert sorted(np.round(np.array(size) * 1000)) == sorted(np.round(r["part_size_mm"]))
    # mesh of the part: both sides, in world, on the part
    mesh = out.meshes[0]
    assert len(mesh.faces) > 1000 and mesh.faces.max() < len(mesh.vertices_mm)
    assert np.all(np.isfinite(mesh.vertices_mm))
    types = {m.marker_type for m in out.markers}
    assert {"cube", "line_list"} <= types
    assert out.top_view is not None and len(out.top_view.points_mm) > 100


def test_drawer_urdf_is_prismatic_in_metres():
    _seq, _, outputs = modeled("drawer-small")
    out = outputs[0]
    root = ET.fromstring(out.extra_files["part.urdf"])
    (joint,) = root.findall("joint")
    assert joint.get("type") == "prismatic"
    r = out.result.to_json_dict()
    assert float(joint.find("limit").get("upper")) == pytest.approx(r["range_mm"] / 1000.0, rel=1e-3)


def test_camera_frame_fallback_float_depth_and_default_intrinsics():
    """No pose, no CameraInfo, 32FC1 metres: the same door, reported in the camera frame, said so."""
    seq = render_sequence(SceneSpec(seed=11, frames=40, camera_mm=(0.0, -2000.0, 1150.0),
                                    look_at_mm=(0.0, 0.0, 1150.0)))
    _, outputs = run_modeler(seq, with_pose=False, with_info=False, encoding="32FC1")
    r = outputs[0].result.to_json_dict()
    assert r["ok"], r.get("reason")
    assert r["frame"] == "camera_depth"
    assert any("camera frame" in n for n in r["notes"])
    # compare in the camera frame: the camera looks straight at the body (optical y = -z world)
    rot, trans = seq.camera_poses[0]
    axis_cam = rot.T @ seq.axis_dir
    point_cam = rot.T @ (seq.axis_point_mm - trans)
    from headrig.modelers.articulated.joints import axis_angle_error_deg, line_distance

    assert axis_angle_error_deg(np.array(r["axis_dir"]), axis_cam) <= 1.0
    assert line_distance(np.array(r["axis_point_mm"]), np.array(r["axis_dir"]), point_cam, axis_cam) <= 10.0
    w, _, h = r["part_size_mm"]
    assert abs(w / 640.0 - 1) <= 0.02 and abs(h / 1000.0 - 1) <= 0.02


def test_paper_bisector_mode_runs_as_an_option():
    seq, _, _ = modeled("fridge-left")
    _, outputs = run_modeler(seq, options={"revolute_method": "bisector"})
    r = outputs[0].result.to_json_dict()
    assert r["ok"] and r["estimator"] == "bisector"
    ang, _ = axis_errors(r, seq)
    assert ang < 20.0            # noisier by design: the paper's successive bisector planes


def test_nothing_moving_is_a_clear_cannot_model():
    seq = render_sequence(SceneSpec(seed=12, frames=20, travel=0.0, arm=False))
    _, outputs = run_modeler(seq)
    r = outputs[0].result.to_json_dict()
    assert not r["ok"]
    assert r["reason"].startswith("cannot model: no surface was seen moving")


def test_too_few_frames_bad_encoding_and_unknown_options():
    modeler = ArticulatedModeler()
    from headrig.messages import DepthImage

    modeler.feed("/depth/image", DepthImage(1, "cam", np.zeros((480, 640), np.uint8), "mono8"), 1)
    for i in range(3):
        modeler.feed("/depth/image", DepthImage(i + 2, "cam", np.full((480, 640), 2000, np.uint16)), i + 2)
    (out,) = modeler.finish()
    assert not out.result.ok
    assert "at least 8 depth frames" in out.result.reason
    assert "rejected" in " ".join(out.result.model["notes"])
    with pytest.raises(ValueError, match="unknown option"):
        ArticulatedModeler(ModelingContext(options={"colour": 1}))
    with pytest.raises(ValueError, match="revolute_method"):
        ArticulatedModeler(ModelingContext(options={"revolute_method": "guess"}))


def test_registered_as_the_articulated_mode():
    from headrig import registry

    cls = registry.lookup(registry.MODELERS, "articulated", "modeler")
    assert cls is ArticulatedModeler and cls.mode == "articulated"
