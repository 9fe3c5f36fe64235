"""Shared helpers of the articulated-modeler tests: feed a rendered sequence through the modeler."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from headrig.fusion.transforms import TransformBuffer
from headrig.messages import CameraInfo, DepthImage, FrameTransform
from headrig.modelers.articulated import ArticulatedModeler
from headrig.modelers.articulated.joints import axis_angle_error_deg, line_distance
from headrig.modelers.articulated.testscene import OBJ_ARM, OBJ_PART, Sequence
from headrig.modelers.base import ModelingContext, ModelOutput

CAMERA_FRAME = "camera_depth"
REPO = Path(__file__).resolve().parents[3]
SHARED_ARTICULATION = REPO.parent / "shared" / "data" / "articulation" / "sturm_articulation"


def camera_info(seq: Sequence) -> CameraInfo:
    i = seq.intrinsics
    k = (i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0)
    p = (i.fx, 0.0, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0)
    return CameraInfo(seq.stamps_ns[0], CAMERA_FRAME, i.width, i.height, "plumb_bob", (0.0,) * 5, k, p=p)


def run_modeler(seq: Sequence, with_pose: bool = True, with_info: bool = True,
                options: dict | None = None, encoding: str = "16UC1") -> tuple[ArticulatedModeler, list[ModelOutput]]:
    """Feed the sequence (camera info, poses on the transform buffer, depth images) and finish."""
    tf = TransformBuffer()
    ctx = ModelingContext(transforms=tf, options=options or {})
    modeler = ArticulatedModeler(ctx)
    if with_info:
        modeler.feed("/depth/camera_info", camera_info(seq), seq.stamps_ns[0])
    static = seq.spec.head_sway_mm <= 0
    for i, (depth, (rot, trans), stamp) in enumerate(zip(seq.depth_mm, seq.camera_poses, seq.stamps_ns)):
        if with_pose and (i == 0 or not static):
            q = Rotation.from_matrix(rot).as_quat()
            tf.add(FrameTransform(stamp, "world", CAMERA_FRAME, tuple(trans / 1000.0), tuple(q)), static=static)
        if encoding == "16UC1":
            msg = DepthImage(stamp, CAMERA_FRAME, depth, "16UC1", seq=i)
        else:
            d = depth.astype(np.float32) / 1000.0
            d[depth == 0] = np.nan
            msg = DepthImage(stamp, CAMERA_FRAME, d, "32FC1", seq=i)
        modeler.feed("/depth/image", msg, stamp)
    return modeler, modeler.finish()


def axis_errors(model: dict, seq: Sequence) -> tuple[float, float]:
    """(axis angle error °, axis line distance mm) of a result against the ground truth."""
    ang = axis_angle_error_deg(np.array(model["axis_dir"]), seq.axis_dir)
    dist = line_distance(np.array(model["axis_point_mm"]), np.array(model["axis_dir"]), seq.axis_point_mm,
                         seq.axis_dir)
    return ang, dist


def arm_fraction_of_movable(modeler: ArticulatedModeler, seq: Sequence) -> tuple[float, int]:
    """Largest share of arm pixels in any surface classed movable, and how many surfaces were mostly
    arm (ground-truth object ids of the rendered frames)."""
    model = modeler.last_model
    assert model is not None
    worst = 0.0
    arm_surfaces = 0
    for t in model.tracks:
        fractions = []
        for f, s in zip(t.frames, t.surfaces):
            fs = modeler._frames[f][0]
            step = fs.step
            ids = seq.object_ids[f][::step, ::step]
            sel = ids[fs.labels == s.label]
            if sel.size:
                fractions.append(float(np.mean(sel == OBJ_ARM)))
        if not fractions:
            continue
        frac = float(np.median(fractions))
        if frac > 0.5:
            arm_surfaces += 1
        if t.index in model.movable_tracks:
            worst = max(worst, frac)
    return worst, arm_surfaces


def part_fraction(modeler: ArticulatedModeler, seq: Sequence, track: int) -> float:
    model = modeler.last_model
    assert model is not None
    t = model.tracks[track]
    fr = []
    for f, s in zip(t.frames, t.surfaces):
        fs = modeler._frames[f][0]
        ids = seq.object_ids[f][:: fs.step, :: fs.step]
        fr.append(float(np.mean(ids[fs.labels == s.label] == OBJ_PART)))
    return float(np.median(fr))
