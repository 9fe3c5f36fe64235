"""`headrig bench vo`: stereo visual odometry throughput on one core, QVGA and VGA, with time per stage.

Workload: a rendered walk through a textured room (fast head glances included), rgb8 pairs as the rig's
camera delivers them, with the IMU. OpenCV runs single-threaded (``cv2.setNumThreads(1)``). ``fps`` is
one-core throughput from the *process CPU time* per frame (so a busy shared machine, or a BLAS that
spreads over cores, cannot flatter or spoil it); ``fps_wall`` is from wall time. Per-stage times are
medians over the frames (wall clock); each figure is the median of ``--repeats`` runs.

Targets: ≥ 30 fps at QVGA and ≥ 15 fps at VGA (the camera's own rates; the 2009 paper ran at 5 fps).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import cv2
import numpy as np

from headrig.benchmarks import vo_sequences as seqs
from headrig.fusion.vo import GyroIntegrator, StereoOdometry, VoConfig, gravity_attitude

TARGET_FPS = {"qvga": 30.0, "vga": 15.0}


def _one_run(seq: seqs.RenderedSequence, rgb: list[tuple[np.ndarray, np.ndarray]], seed: int) -> dict[str, Any]:
    rig = seq.rig
    vo = StereoOdometry(seqs.make_stereo(rig.width, rig.height, rig), t_head_camera=rig.t_head_camera,
                        config=VoConfig(seed=seed))
    gyro = GyroIntegrator()
    imu_i = 0
    prev: int | None = None
    cpu, wall = [], []
    stages: dict[str, list[float]] = {}
    statuses: dict[str, int] = {}
    for frame, (left, right) in zip(seq.frames, rgb):
        while imu_i < len(seq.imu) and seq.imu[imu_i].stamp_ns <= frame.stamp_ns:
            gyro.add(seq.imu[imu_i])
            imu_i += 1
        c0, w0 = time.process_time(), time.perf_counter()
        rotation = gyro.rotation(prev, frame.stamp_ns) if prev is not None else None
        accel = gyro.mean_accel(frame.stamp_ns) if prev is None else None
        out = vo.process(frame.stamp_ns, left, right, imu_rotation=rotation,
                         attitude_world_imu=gravity_attitude(accel) if accel is not None else None)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        prev = frame.stamp_ns
        statuses[out.status] = statuses.get(out.status, 0) + 1
        if out.status != "init":
            for name, ms in out.stage_ms.items():
                stages.setdefault(name, []).append(ms)
    # the first frame (detection only) is not a steady-state frame
    return {"cpu_s": float(np.median(cpu[1:])), "wall_s": float(np.median(wall[1:])),
            "p95_wall_s": float(np.percentile(wall[1:], 95)),
            "stages_ms": {k: float(np.median(v)) for k, v in stages.items()}, "statuses": statuses}


def run(argv: list[str]) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="headrig bench vo", description=__doc__)
    parser.add_argument("--seconds", type=float, default=4.0, help="length of the rendered walk per resolution")
    parser.add_argument("--repeats", type=int, default=3, help="runs per resolution (medians are reported)")
    parser.add_argument("--resolution", action="append", choices=sorted(seqs.RESOLUTIONS), default=None)
    parser.add_argument("--scene", default="room")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    result: dict[str, Any] = {}
    for res in args.resolution or ["qvga", "vga"]:
        seq = seqs.render_sequence(args.scene, 0, res, duration_s=args.seconds)
        rgb = [(cv2.cvtColor(f.left, cv2.COLOR_GRAY2RGB), cv2.cvtColor(f.right, cv2.COLOR_GRAY2RGB))
               for f in seq.frames]
        runs = [_one_run(seq, rgb, seed) for seed in range(args.repeats)]
        cpu = float(np.median([r["cpu_s"] for r in runs]))
        wall = float(np.median([r["wall_s"] for r in runs]))
        stage_names = sorted({k for r in runs for k in r["stages_ms"]})
        result[res] = {
            "fps": round(1.0 / cpu, 1),
            "fps_wall": round(1.0 / wall, 1),
            "ms_per_frame_cpu": round(cpu * 1e3, 2),
            "ms_per_frame_wall": round(wall * 1e3, 2),
            "p95_ms_per_frame_wall": round(float(np.median([r["p95_wall_s"] for r in runs])) * 1e3, 2),
            "stages_ms": {k: round(float(np.median([r["stages_ms"].get(k, 0.0) for r in runs])), 2)
                          for k in stage_names},
            "target_fps": TARGET_FPS[res],
            "meets_target": bool(1.0 / cpu >= TARGET_FPS[res]),
            "frames": len(seq.frames),
            "size": f"{seq.rig.width}x{seq.rig.height}",
            "fallback_frames": int(np.median([sum(v for k, v in r["statuses"].items() if k not in ("ok", "init"))
                                              for r in runs])),
        }
    result["opencv_threads"] = cv2.getNumThreads()
    result["repeats"] = args.repeats
    return result
