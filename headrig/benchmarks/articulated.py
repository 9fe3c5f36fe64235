"""``headrig bench articulated``: the articulated modeler's per-stage cost on a 640×480 depth sequence.

A 98-frame refrigerator-door opening (the paper's sequence length) is rendered by the modeler's test
scene (5 mm depth noise, dropouts, holes, an arm), then timed, median over frames (or repeats):

* ``region_growing_ms``: normals + edge mask + connected components + growth + ellipsoid fits per
  640×480 frame, on the default 2-pixel grid (paper: 100–110 ms on a 2.67 GHz 4-core CPU);
  ``region_growing_full_grid_ms``: the same on every pixel (``step = 1``);
* ``correspondence_ms``: per frame, shape-context descriptors of its surfaces + the gated similarity
  matrix against the previous frame + the assignment (paper: 20–40 ms);
* ``modeling_s``: everything after tracking for the 98 frames — reference, classification, joint,
  key frames, box, inliers, ICP (drawer only), mesh (paper: ~1.0 s);
* the model's axis errors on that sequence, for context.

Timings on a shared machine are noisy: medians, and the machine is reported.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from typing import Any

import cv2
import numpy as np


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run(argv: list[str]) -> dict[str, Any]:
    """Benchmark entry for ``headrig bench articulated [--frames N] [--repeats N] [--kind revolute|prismatic]``."""
    from headrig.modelers.articulated.correspondence import MatchParams, assign, describe, similarity_matrix
    from headrig.modelers.articulated.joints import axis_angle_error_deg, line_distance
    from headrig.modelers.articulated.model import (
        FrameData,
        ModelingParams,
        describe_model,
        model_part,
        track_frames,
    )
    from headrig.modelers.articulated.surfaces import RayGrid, SegmentationParams, extract_surfaces
    from headrig.modelers.articulated.testscene import SceneSpec, render_sequence

    parser = argparse.ArgumentParser(prog="headrig bench articulated")
    parser.add_argument("--frames", type=int, default=98)
    parser.add_argument("--repeats", type=int, default=5, help="repeats of the modelling step")
    parser.add_argument("--kind", choices=("revolute", "prismatic"), default="revolute")
    parser.add_argument("--json", action="store_true", help="accepted for symmetry; the result is JSON")
    args = parser.parse_args(argv)
    if args.kind == "revolute":
        spec = SceneSpec(frames=args.frames, seed=0)
    else:
        spec = SceneSpec(kind="prismatic", part_size_mm=(500.0, 30.0, 250.0), part_bottom_mm=700.0, travel=350.0,
                         body_size_mm=(600.0, 600.0, 1200.0), frames=args.frames, seed=0)
    seq = render_sequence(spec)
    seg = SegmentationParams()
    rays = RayGrid(seq.intrinsics, seg.step)
    grow_ms, grow_cpu_ms, surfaces = [], [], []
    for depth, stamp in zip(seq.depth_mm, seq.stamps_ns):
        t0, c0 = time.perf_counter(), time.process_time()
        fs = extract_surfaces(depth, seq.intrinsics, seg, rays, stamp, "camera_depth")
        grow_ms.append((time.perf_counter() - t0) * 1e3)
        grow_cpu_ms.append((time.process_time() - c0) * 1e3)
        surfaces.append(fs)
    full = SegmentationParams(step=1)
    full_rays = RayGrid(seq.intrinsics, 1)
    full_ms = []
    for depth in seq.depth_mm[:: max(1, len(seq.depth_mm) // 20)]:
        t0 = time.perf_counter()
        extract_surfaces(depth, seq.intrinsics, full, full_rays)
        full_ms.append((time.perf_counter() - t0) * 1e3)

    match = MatchParams()
    corr_ms = []
    prev = None
    for fs in surfaces:
        t0 = time.perf_counter()
        describe(fs.surfaces, match)
        if prev is not None:
            assign(similarity_matrix(prev, fs.surfaces, match), match.min_similarity)
        corr_ms.append((time.perf_counter() - t0) * 1e3)
        prev = fs.surfaces
    frames = [FrameData(fs, d, r, t) for fs, d, (r, t) in zip(surfaces, seq.depth_mm, seq.camera_poses)]
    t0 = time.perf_counter()
    tracking = track_frames(frames, match)
    tracking_s = time.perf_counter() - t0
    params = ModelingParams()
    model_s, model_cpu_s = [], []
    model = None
    for _ in range(max(1, args.repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        model = model_part(frames, tracking, params, np.array([0.0, 0.0, 1.0]))
        model_s.append(time.perf_counter() - t0)
        model_cpu_s.append(time.process_time() - c0)
    assert model is not None
    out: dict[str, Any] = {
        "frames": len(frames),
        "image": f"{seq.intrinsics.width}x{seq.intrinsics.height}",
        "region_growing_ms": round(statistics.median(grow_ms), 2),
        "region_growing_p90_ms": round(float(np.percentile(grow_ms, 90)), 2),
        "region_growing_cpu_ms": round(statistics.median(grow_cpu_ms), 2),   # all threads' CPU time
        "region_growing_full_grid_ms": round(statistics.median(full_ms), 2),
        "surfaces_per_frame": round(statistics.mean(len(fs.surfaces) for fs in surfaces), 1),
        "correspondence_ms": round(statistics.median(corr_ms), 3),
        "tracking_all_frames_s": round(tracking_s, 3),
        "modeling_s": round(statistics.median(model_s), 3),
        "modeling_runs_s": [round(v, 3) for v in model_s],
        # the process's own CPU time: what the wall time would be with a core to itself (the machine is
        # shared; BLAS and OpenCV threads aside, the modelling is single-threaded)
        "modeling_cpu_s": round(statistics.median(model_cpu_s), 3),
        "modeling_steps_ms": {k: round(v, 1) for k, v in model.timings_ms.items()},
        "paper": {"region_growing_ms": "100-110", "correspondence_ms": "20-40", "modeling_s": 1.0},
    }
    if model.ok:
        res = describe_model(model)
        out["model"] = res
        out["axis_angle_error_deg"] = round(axis_angle_error_deg(model.axis_dir, seq.axis_dir), 3)
        if model.joint == "revolute":
            out["axis_line_distance_mm"] = round(line_distance(model.axis_point, model.axis_dir, seq.axis_point_mm,
                                                               seq.axis_dir), 2)
        else:
            out["travel_error_mm"] = round(model.range_value - spec.travel, 2)
    else:
        out["model"] = {"ok": False, "reason": model.reason}
    out["machine"] = {"cpu": _cpu_model(), "cores": os.cpu_count(), "opencv": cv2.__version__,
                      "opencv_threads": cv2.getNumThreads(), "numpy": np.__version__,
                      "note": "medians; shared machine"}
    return out


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(sys.argv[1:])))
