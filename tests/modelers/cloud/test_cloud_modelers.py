"""The chair, furniture, box and cylinder modelers end to end on rendered colour stereo.

Scenes come from ``headrig.benchmarks.cloud_scenes`` (a ray caster: random sizes, poses and colours, a
textured room, a hand hiding part of hand-held objects); the modelers get what the rig records
(``CameraInfo`` of both cameras, ``/tf_static``, world→head poses on ``/tf``, ``StereoFramePair`` s) and run
the real pipeline: rectification, SGBM + edge matching, the particle filters and the fits. The wider
statistics (many seeds: armrests decided right, error distributions) are in ``headrig bench
modelers_cloud``; the rig simulator's office scene is in ``test_cloud_sim.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from headrig.benchmarks import cloud_scenes as cs
from headrig.messages import CameraInfo, StereoFramePair
from headrig.modelers.base import ModelingContext
from headrig.modelers.box import BoxModeler, Face, compose_box
from headrig.modelers.chair import ChairModeler
from headrig.modelers.cylinder import CylinderModeler
from headrig.modelers.furniture import FurnitureModeler
from headrig.modelers.planes import Rectangle

RIG = cs.StereoRig()


def run(cls, shots, rng, period_ns: int = 200_000_000):
    modeler = cls(ModelingContext())
    (out,) = cs.run_modeler(modeler, cs.messages(RIG, shots, rng, period_ns=period_ns))
    return out.result.to_json_dict(), out


@pytest.mark.parametrize(("seed", "armrests"), [(0, True), (1, False)])
def test_chair(seed: int, armrests: bool) -> None:
    rng = np.random.default_rng(seed)
    shots, truth = cs.random_chair_scene(rng, armrests, frames=3)
    r, out = run(ChairModeler, shots, rng)
    assert r["ok"], r.get("reason")
    assert set(out.result.model) == {"mode", "armrests", "seat_height_mm", "seat_size_mm", "back_height_mm",
                                     "center_mm", "yaw_deg"}
    assert r["armrests"] is truth["armrests"]
    assert abs(r["seat_height_mm"] - truth["seat_height_mm"]) <= 20
    assert abs(r["back_height_mm"] - truth["back_height_mm"]) <= 30
    assert abs((r["yaw_deg"] - truth["yaw_deg"] + 180) % 360 - 180) <= 5
    assert np.hypot(*np.subtract(r["center_mm"], truth["center_mm"])) <= 60
    assert abs(r["seat_size_mm"][0] - truth["seat_size_mm"][0]) <= 40
    assert {m.name for m in out.meshes} >= {"chair_seat", "chair_back"}
    assert out.meshes[0].colors_rgb is not None


@pytest.mark.parametrize(("seed", "see_side"), [(0, True), (1, False)])
def test_furniture(seed: int, see_side: bool) -> None:
    rng = np.random.default_rng(seed)
    shots, truth = cs.random_furniture_scene(rng, see_side, frames=5)
    r, _ = run(FurnitureModeler, shots, rng)
    assert r["ok"], r.get("reason")
    width, depth, height = r["size_mm"]
    tw, td, th = truth["size_mm"]
    assert abs(width / tw - 1) <= 0.03 and abs(height / th - 1) <= 0.03
    assert r["depth_assumed"] is (not see_side)
    if see_side:
        assert abs(depth / td - 1) <= 0.5  # the side is seen obliquely from ~2 m
    else:
        assert depth == width


def test_hand_held_box() -> None:
    rng = np.random.default_rng(1)
    shots, truth = cs.random_box_scene(rng, frames_per_face=3)
    r, out = run(BoxModeler, shots, rng, period_ns=100_000_000)
    assert r["ok"], r.get("reason")
    assert set(out.result.model) == {"mode", "size_mm"}
    assert np.allclose(sorted(r["size_mm"]), truth["size_sorted_mm"], atol=5.0)


def test_hand_held_cylinder() -> None:
    rng = np.random.default_rng(5)
    shots, truth = cs.random_cylinder_scene(rng, frames=3)
    r, _ = run(CylinderModeler, shots, rng, period_ns=100_000_000)
    assert r["ok"], r.get("reason")
    assert abs(r["diameter_mm"] - truth["diameter_mm"]) <= 3.0
    assert abs(r["height_mm"] - truth["height_mm"]) <= 5.0


@pytest.mark.parametrize("cls", [ChairModeler, FurnitureModeler, BoxModeler, CylinderModeler])
def test_nothing_shown_is_a_clear_cannot_model(cls) -> None:
    (out,) = cls(ModelingContext()).finish()
    r = out.result.to_json_dict()
    assert not r["ok"] and r["reason"].startswith("cannot model: no stereo frames")


def test_without_poses_the_world_modelers_say_so() -> None:
    rng = np.random.default_rng(2)
    shots, _ = cs.random_chair_scene(rng, True, frames=1)
    modeler = ChairModeler(ModelingContext())
    left, right = RIG.camera_infos()
    modeler.feed("/stereo/left/camera_info", left, 0)
    modeler.feed("/stereo/right/camera_info", right, 0)
    l_img, r_img, _ = cs.render_pair(RIG, shots[0])
    modeler.feed("/stereo", StereoFramePair(1, l_img, r_img), 1)  # no /tf_static, no /tf
    (out,) = modeler.finish()
    assert not out.result.ok and "no camera pose" in out.result.reason


def test_pairs_without_camera_info_are_counted_in_the_reason() -> None:
    modeler = BoxModeler(ModelingContext())
    image = np.zeros((48, 64, 3), np.uint8)
    modeler.feed("/stereo", StereoFramePair(1, image, image), 1)
    (out,) = modeler.finish()
    assert "without camera_info" in out.result.reason


def _face(hold: int, lengths, normal, axes, vertical=(False, True), reliable=(True, True)) -> Face:
    rect = Rectangle((0.0, 0.0), lengths[0], lengths[1], 0.0, 1.0, (1.0, 1.0, 1.0, 1.0))
    return Face(hold, tuple(lengths), reliable, (np.asarray(axes[0], float), np.asarray(axes[1], float)),
                np.asarray(normal, float), np.zeros(3), rect, 0.8, 2000, 0.9, vertical)


def test_box_composition_rules() -> None:
    x, y, z = np.eye(3)
    one = compose_box([_face(0, (195.0, 280.0), -z, (x, -y))])
    assert isinstance(one, str) and "all three edge lengths" in one
    # a side and the top seen together share the top edge
    side = _face(0, (195.0, 280.0), -z, (x, -y))
    top = _face(0, (195.0, 70.0), -y, (x, z), vertical=(False, False))
    comp = compose_box([side, top])
    assert not isinstance(comp, str)
    assert sorted(comp.dims) == pytest.approx([70.0, 195.0, 280.0])
    # the hand hides the bottom of one view: a shorter vertical length still fits, and is not taken
    hidden = _face(1, (196.0, 240.0), -z, (x, -y))
    comp = compose_box([side, top, hidden])
    assert not isinstance(comp, str) and max(comp.dims) == pytest.approx(280.0)


def test_unknown_option_is_named() -> None:
    from headrig.errors import ModelError

    with pytest.raises(ModelError, match="unknown key"):
        ChairModeler(ModelingContext(options={"particels": 20}))


def test_camera_info_mismatch_is_reported_not_raised() -> None:
    modeler = CylinderModeler(ModelingContext())
    left, right = RIG.camera_infos()
    modeler.feed("/stereo/left/camera_info", left, 0)
    modeler.feed("/stereo/right/camera_info", CameraInfo(0, "camera_right", 320, 240, "plumb_bob", right.d,
                                                          right.k, right.r, right.p), 0)
    image = np.zeros((480, 640, 3), np.uint8)
    modeler.feed("/stereo", StereoFramePair(1, image, image), 1)
    (out,) = modeler.finish()
    assert not out.result.ok and "one image size" in out.result.reason


@pytest.mark.parametrize(("cls", "says"), [(ChairModeler, "no chair found"),
                                           (FurnitureModeler, "no furniture front"),
                                           (CylinderModeler, "no object held still")])
def test_object_never_shown_is_a_clear_cannot_model(cls, says: str) -> None:
    """A bare room (walls, floor) looked at for a while: the chair primitive still finds edge points to
    fill (wall seams, corners), but what it fits is no chair; the furniture's plane search finds a slab of
    the far wall's noisy points, which hides nothing behind it; nothing is held before the camera."""
    rng = np.random.default_rng(5000)
    scene = cs.Scene(cs.room(rng))
    shots = [cs.Shot(cs.look_at((rng.uniform(-500, 500), -1000.0, 1600.0), (rng.uniform(-800, 800), 2500.0, 900.0)),
                     scene) for _ in range(3)]
    r, _ = run(cls, shots, rng)
    assert not r["ok"]
    assert r["reason"].startswith(f"cannot model: {says}"), r["reason"]


def test_box_edge_is_the_consensus_of_faces_not_their_maximum() -> None:
    from headrig.modelers.box import consensus_length

    # two faces agree, one over-measured (the background continued its plane), one hand-shortened
    assert consensus_length([300.2, 269.2, 235.7], [266.6]) == pytest.approx(269.2)
    assert consensus_length([257.9, 257.7, 240.5, 234.8]) == pytest.approx(257.8)
    # the hand shortened two views alike, but the edge itself was measured twice, longer
    assert consensus_length([236.0, 238.0, 261.0, 262.0]) == pytest.approx(261.5)
    # no two faces agree: the longest measurement (the hand only shortens)
    assert consensus_length([240.0, 261.0]) == pytest.approx(261.0)
