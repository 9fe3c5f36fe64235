"""``headrig bench articulated-accuracy``: the articulated modeler on random door and drawer configurations.

Each configuration is drawn by :func:`headrig.modelers.articulated.testscene.random_spec` from its seed (part
size, hinge side, travel, camera distance / height / side / roll / sway, 640×480 or 320×240, 5 mm depth
noise), rendered, fed through :class:`~headrig.modelers.articulated.ArticulatedModeler` exactly as a replay
would (CameraInfo, ``world`` ← camera poses on the transform buffer, 16UC1 depth images) and scored against
the issue's bounds:

* door: axis angle ≤ 1°, axis-line distance ≤ 10 mm; drawer: direction ≤ 1°, travel ≤ 10 mm;
* part width and height within 2 %; no surface that is mostly the operator's arm classed movable.

Seed ranges: the development set (seeds below :data:`HELD_OUT_FIRST_SEED`) is what the modeler was tuned on;
the held-out set (from :data:`HELD_OUT_FIRST_SEED`) is only evaluated. ``--first-seed`` picks the range.
The JSON line reports the pass rate, every configuration's errors and, for a failure, which bound failed or
the modeler's ``cannot model`` reason.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from headrig.fusion.transforms import TransformBuffer
from headrig.messages import CameraInfo, DepthImage, FrameTransform

#: seeds from here on were never used to tune the modeler
HELD_OUT_FIRST_SEED = 10_000
CAMERA_FRAME = "camera_depth"
BOUNDS = {"axis_angle_deg": 1.0, "axis_distance_mm": 10.0, "travel_mm": 10.0, "size_rel": 0.02, "arm_share": 0.5}


def camera_info(seq: Any) -> CameraInfo:
    """The rendered camera's CameraInfo (K and P)."""
    i = seq.intrinsics
    k = (i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0)
    p = (i.fx, 0.0, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0)
    return CameraInfo(seq.stamps_ns[0], CAMERA_FRAME, i.width, i.height, "plumb_bob", (0.0,) * 5, k, p=p)


def feed_sequence(seq: Any, with_pose: bool = True, with_info: bool = True, options: dict | None = None,
                  encoding: str = "16UC1") -> tuple[Any, list[Any]]:
    """Feed a rendered sequence to a new modeler (camera info, world poses, depth images) and finish it."""
    from headrig.modelers.articulated import ArticulatedModeler
    from headrig.modelers.base import ModelingContext

    tf = TransformBuffer()
    modeler = ArticulatedModeler(ModelingContext(transforms=tf, options=options or {}))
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


def arm_share_of_movable(modeler: Any, seq: Any) -> tuple[float, int]:
    """Largest median share of arm pixels in any surface track classed movable, and how many tracks were
    mostly arm (from the renderer's object ids)."""
    from headrig.modelers.articulated.testscene import OBJ_ARM

    model = modeler.last_model
    if model is None:
        return 0.0, 0
    worst, arm_tracks = 0.0, 0
    movable = set(model.movable_tracks)
    for t in model.tracks:
        shares = []
        for f, s in zip(t.frames, t.surfaces):
            fs = modeler.frame_surfaces(int(f))
            ids = seq.object_ids[modeler.frame_index(int(f))][:: fs.step, :: fs.step]
            sel = ids[fs.labels == s.label]
            if sel.size:
                shares.append(float(np.mean(sel == OBJ_ARM)))
        if not shares:
            continue
        share = float(np.median(shares))
        arm_tracks += share > 0.5
        if t.index in movable:
            worst = max(worst, share)
    return worst, arm_tracks


def score(result: dict[str, Any], seq: Any, modeler: Any | None = None) -> dict[str, Any]:
    """Errors of a result against the sequence's ground truth and the bounds it failed (``failed`` empty:
    every bound met)."""
    from headrig.modelers.articulated.joints import axis_angle_error_deg, line_distance

    out: dict[str, Any] = {"kind": seq.spec.kind, "failed": []}
    if not result.get("ok"):
        out["failed"].append("cannot model")
        out["reason"] = result.get("reason", "")
        return out
    if result["joint"] != seq.spec.kind:
        out["failed"].append(f"joint {result['joint']}")
    u = np.array(result["axis_dir"], float)
    out["axis_angle_deg"] = round(axis_angle_error_deg(u, seq.axis_dir), 3)
    if out["axis_angle_deg"] > BOUNDS["axis_angle_deg"]:
        out["failed"].append("axis angle")
    if float(u @ seq.axis_dir) <= 0:
        out["failed"].append("axis sign")
    if seq.spec.kind == "revolute":
        out["axis_distance_mm"] = round(line_distance(np.array(result["axis_point_mm"]), u, seq.axis_point_mm,
                                                      seq.axis_dir), 2)
        if out["axis_distance_mm"] > BOUNDS["axis_distance_mm"]:
            out["failed"].append("axis distance")
        out["range_deg"] = result.get("range_deg")
    else:
        out["travel_error_mm"] = round(float(result["range_mm"]) - float(seq.spec.travel), 1)
        if abs(out["travel_error_mm"]) > BOUNDS["travel_mm"]:
            out["failed"].append("travel")
    w, _t, h = result["part_size_mm"]
    out["width_error_pct"] = round(100 * (w / seq.part_size_mm[0] - 1), 2)
    out["height_error_pct"] = round(100 * (h / seq.part_size_mm[2] - 1), 2)
    if abs(out["width_error_pct"]) > 100 * BOUNDS["size_rel"]:
        out["failed"].append("width")
    if abs(out["height_error_pct"]) > 100 * BOUNDS["size_rel"]:
        out["failed"].append("height")
    if modeler is not None:
        arm, arm_tracks = arm_share_of_movable(modeler, seq)
        out["arm_tracks"] = arm_tracks
        if arm >= BOUNDS["arm_share"]:
            out["failed"].append("arm movable")
    return out


def describe_spec(spec: Any) -> dict[str, Any]:
    return {"seed": spec.seed, "kind": spec.kind, "part_mm": [round(v) for v in spec.part_size_mm],
            "travel": round(spec.travel, 1), "hinge": spec.hinge if spec.kind == "revolute" else None,
            "camera_mm": [round(v) for v in spec.camera_mm], "roll_deg": round(spec.roll_deg, 1),
            "sway_mm": round(spec.head_sway_mm), "image": f"{spec.width}x{spec.height}", "frames": spec.frames}


def evaluate(seed: int, kind: str | None = None) -> dict[str, Any]:
    """Render, model and score one random configuration."""
    from headrig.modelers.articulated.testscene import random_spec, render_sequence

    spec = random_spec(seed, kind)
    seq = render_sequence(spec)
    t0 = time.perf_counter()
    modeler, outputs = feed_sequence(seq)
    seconds = time.perf_counter() - t0
    result = outputs[0].result.to_json_dict()
    return {**describe_spec(spec), **score(result, seq, modeler), "model_s": round(seconds, 2)}


def run(argv: list[str]) -> dict[str, Any]:
    """``headrig bench articulated-accuracy [--count N] [--first-seed S] [--kind revolute|prismatic]``."""
    parser = argparse.ArgumentParser(prog="headrig bench articulated-accuracy")
    parser.add_argument("--count", type=int, default=30, help="configurations (default 30)")
    parser.add_argument("--first-seed", type=int, default=HELD_OUT_FIRST_SEED,
                        help=f"first seed (default {HELD_OUT_FIRST_SEED}: the held-out set)")
    parser.add_argument("--kind", choices=("revolute", "prismatic"), default=None,
                        help="only doors or only drawers (default: drawn per seed)")
    parser.add_argument("--json", action="store_true", help="accepted for symmetry; the result is JSON")
    parser.add_argument("--verbose", action="store_true", help="print each configuration as it is done")
    args = parser.parse_args(argv)
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.count):
        row = evaluate(seed, args.kind)
        rows.append(row)
        if args.verbose:
            import json

            print(json.dumps(row), flush=True)
    out: dict[str, Any] = {"first_seed": args.first_seed, "count": len(rows),
                           "held_out": args.first_seed >= HELD_OUT_FIRST_SEED, "bounds": BOUNDS}
    for kind in ("revolute", "prismatic"):
        sel = [r for r in rows if r["kind"] == kind]
        if not sel:
            continue
        ok = [r for r in sel if not r["failed"]]
        summary: dict[str, Any] = {"passed": len(ok), "of": len(sel)}
        for key in ("axis_angle_deg", "axis_distance_mm", "travel_error_mm", "width_error_pct", "height_error_pct"):
            vals = [abs(r[key]) for r in sel if key in r]
            if vals:
                summary[f"{key}_median"] = round(statistics.median(vals), 3)
                summary[f"{key}_max"] = round(max(vals), 3)
        out["doors" if kind == "revolute" else "drawers"] = summary
    out["passed"] = sum(not r["failed"] for r in rows)
    out["pass_rate"] = round(out["passed"] / max(len(rows), 1), 3)
    out["failures"] = [r for r in rows if r["failed"]]
    out["configurations"] = rows
    out["machine"] = {"cores": os.cpu_count()}
    return out


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(sys.argv[1:])))
