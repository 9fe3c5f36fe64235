"""``headrig bench stereo``: per-frame cost of the stereo front end at QVGA and VGA, on one core.

For each size: the twin's pattern scene seen through a distorted, slightly toed-in pair (so rectification does
real work), ``features`` Shi-Tomasi corners (as VO would track), then the median over ``repeats`` frames of

* ``rectify_sparse_ms``: grey conversion + rectification of both images + sparse stereo (match along the
  row, sub-pixel, left-right check) + triangulation of the features;
* ``rectify_ms`` and ``sparse_ms``: the two parts of it;
* ``sgbm_ms``: dense SGBM on the rectified grey pair.

OpenCV runs with one thread (``cv2.setNumThreads(1)``); numbers on a shared machine are noisy, hence medians.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

SIZES = {"qvga": (320, 240), "vga": (640, 480)}


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _camera_maps(cam: Any, to_ideal: np.ndarray, k_ideal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maps that render what the distorted, rotated camera ``cam`` sees from an ideal pinhole image."""
    xs, ys = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    pix = np.stack([xs, ys], axis=-1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(pix, cam.k, cam.opencv_distortion(), R=to_ideal, P=k_ideal).reshape(
        cam.height, cam.width, 2)
    return ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32)


def bench_size(width: int, height: int, repeats: int, features: int, seed: int = 0) -> dict[str, Any]:
    from scipy.spatial.transform import Rotation

    from headrig.drivers.stereo.twin import PatternRenderer
    from headrig.fusion.stereo import DenseStereo, SparseStereo, to_grey

    renderer = PatternRenderer(width, height, 81.2, 0.09, seed)
    ideal = renderer.calibration
    # a real head is distorted and not quite parallel, so rectification does real work: the right camera
    # is turned by r_c about its centre (p_real = r_c @ p_ideal, hence R = r_c, T = r_c @ T_ideal)
    r_c = Rotation.from_euler("xyz", [0.3, -0.8, 0.2], degrees=True).as_matrix()
    calib = replace(ideal, left=replace(ideal.left, d=np.array([-0.2, 0.05, 0.0005, -0.0003, 0.0])),
                    right=replace(ideal.right, d=np.array([-0.19, 0.045, -0.0004, 0.0002, 0.0])),
                    rotation=r_c, translation_m=r_c @ ideal.translation_m)
    stereo = SparseStereo(calib)
    dense = DenseStereo(num_disparities=stereo.matcher.num_disparities)
    maps = [_camera_maps(calib.left, np.eye(3), ideal.left.k), _camera_maps(calib.right, r_c.T, ideal.right.k)]
    frames = []
    for i in range(min(repeats, 10)):
        ideal_l, ideal_r = renderer(int(i * 66_666_667))
        frames.append((cv2.remap(ideal_l, *maps[0], cv2.INTER_LINEAR),
                       cv2.remap(ideal_r, *maps[1], cv2.INTER_LINEAR)))
    left_r, _right_r = stereo.rectify(*frames[0])
    pts = cv2.goodFeaturesToTrack(left_r, features, 0.001, max(3, width // 80)).reshape(-1, 2)
    rect_ms, sparse_ms, total_ms, sgbm_ms, valid = [], [], [], [], []
    for i in range(repeats):
        left, right = frames[i % len(frames)]
        t0 = time.perf_counter()
        lr, rr = stereo.rectifier.rectify(to_grey(left), to_grey(right))
        t1 = time.perf_counter()
        res = stereo.match(lr, rr, pts)
        t2 = time.perf_counter()
        dense.compute(lr, rr)
        t3 = time.perf_counter()
        rect_ms.append((t1 - t0) * 1e3)
        sparse_ms.append((t2 - t1) * 1e3)
        total_ms.append((t2 - t0) * 1e3)
        sgbm_ms.append((t3 - t2) * 1e3)
        valid.append(float(np.mean(res.valid)))
    return {
        "rectify_sparse_ms": round(statistics.median(total_ms), 3),
        "rectify_ms": round(statistics.median(rect_ms), 3),
        "sparse_ms": round(statistics.median(sparse_ms), 3),
        "sgbm_ms": round(statistics.median(sgbm_ms), 3),
        "rectify_sparse_p90_ms": round(float(np.percentile(total_ms, 90)), 3),
        "features": len(pts),
        "valid_fraction": round(statistics.median(valid), 3),
        "num_disparities": stereo.matcher.num_disparities,
        "width": width,
        "height": height,
    }


def run(argv: list[str]) -> dict[str, Any]:
    """Benchmark entry for ``headrig bench stereo [--repeats N] [--features N] [--sizes qvga,vga]``."""
    parser = argparse.ArgumentParser(prog="headrig bench stereo")
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--features", type=int, default=300)
    parser.add_argument("--sizes", default="qvga,vga")
    parser.add_argument("--json", action="store_true", help="accepted for symmetry; the result is JSON")
    args = parser.parse_args(argv)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out: dict[str, Any] = {}
        for name in args.sizes.split(","):
            if name not in SIZES:
                raise SystemExit(f"unknown size {name!r} (known: {', '.join(SIZES)})")
            out[name] = bench_size(*SIZES[name], max(1, args.repeats), args.features)
    finally:
        cv2.setNumThreads(threads)
    out["threads"] = 1
    out["machine"] = {"cpu": _cpu_model(), "cores": os.cpu_count(), "opencv": cv2.__version__,
                      "numpy": np.__version__, "note": "medians; shared machine"}
    return out


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(sys.argv[1:])))
