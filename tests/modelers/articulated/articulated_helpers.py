"""Shared helpers of the articulated-modeler tests: feed a rendered sequence through the modeler."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from headrig.benchmarks.articulated_accuracy import arm_share_of_movable, feed_sequence
from headrig.modelers.articulated import ArticulatedModeler
from headrig.modelers.articulated.joints import axis_angle_error_deg, line_distance
from headrig.modelers.articulated.testscene import OBJ_PART, Sequence
from headrig.modelers.base import ModelOutput

REPO = Path(__file__).resolve().parents[3]
SHARED_ARTICULATION = REPO.parent / "shared" / "data" / "articulation" / "sturm_articulation"


def run_modeler(seq: Sequence, with_pose: bool = True, with_info: bool = True,
                options: dict | None = None, encoding: str = "16UC1") -> tuple[ArticulatedModeler, list[ModelOutput]]:
    """Feed the sequence (camera info, poses on the transform buffer, depth images) and finish."""
    return feed_sequence(seq, with_pose, with_info, options, encoding)


def axis_errors(model: dict, seq: Sequence) -> tuple[float, float]:
    """(axis angle error °, axis line distance mm) of a result against the ground truth."""
    ang = axis_angle_error_deg(np.array(model["axis_dir"]), seq.axis_dir)
    dist = line_distance(np.array(model["axis_point_mm"]), np.array(model["axis_dir"]), seq.axis_point_mm,
                         seq.axis_dir)
    return ang, dist


def arm_fraction_of_movable(modeler: ArticulatedModeler, seq: Sequence) -> tuple[float, int]:
    """Largest share of arm pixels in any surface classed movable, and how many surfaces were mostly
    arm (ground-truth object ids of the rendered frames)."""
    assert modeler.last_model is not None
    return arm_share_of_movable(modeler, seq)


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
