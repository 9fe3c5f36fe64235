"""Run the stereo VO over rendered walk sequences and evaluate it against their ground truth.

Used by ``headrig bench vo`` (speed), by the VO accuracy tests, and to produce the accuracy table in
docs/vo.md (``python -m headrig.benchmarks.vo_sequences --table``).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from headrig.benchmarks import textured_room as tr
from headrig.fusion import metrics
from headrig.fusion.calibration import StereoCalibration
from headrig.fusion.stereo import SparseStereo
from headrig.fusion.transforms import RigidTransform
from headrig.fusion.vo import GyroIntegrator, StereoOdometry, VoConfig, VoFrame, gravity_attitude

RESOLUTIONS = {"qvga": (320, 240, 30.0), "vga": (640, 480, 15.0)}


@dataclass
class SequenceRun:
    estimate: metrics.Trajectory
    ground_truth: metrics.Trajectory
    frames: list[VoFrame]
    seconds_per_frame: list[float]
    path_length_m: float

    def report(self) -> dict[str, Any]:
        rep = metrics.evaluate(self.ground_truth, self.estimate)
        statuses = [f.status for f in self.frames]
        rep["fallback_frames"] = sum(s not in ("ok", "init") for s in statuses)
        rep["keyframes"] = sum(f.keyframe for f in self.frames)
        rep["median_inliers"] = float(np.median([f.inliers for f in self.frames[1:]])) if len(self.frames) > 1 else 0
        rep["ms_per_frame_median"] = 1e3 * float(np.median(self.seconds_per_frame))
        return rep


def make_stereo(width: int, height: int, rig: tr.StereoRig) -> SparseStereo:
    calib = StereoCalibration.nominal(width, height, rig.hfov_deg, rig.baseline_m)
    return SparseStereo(calib)


def run_sequence(scene_name: str, seed: int, resolution: str = "qvga", duration_s: float = 20.0,
                 use_imu: bool = True, config: VoConfig | None = None, threads: int = 1) -> SequenceRun:
    """Render a walk through ``scene_name`` and run the VO on it (IMU seeding on or off)."""
    cv2.setNumThreads(threads)
    width, height, fps = RESOLUTIONS[resolution]
    scene, lo, hi = tr.room_scene(scene_name, seed)
    traj = tr.walk_trajectory(lo, hi, seed, duration_s=duration_s + 1.0)
    rig = tr.StereoRig(width, height)
    imu = tr.imu_samples(traj, seed)
    gyro = GyroIntegrator()
    cfg = config or VoConfig(use_imu=use_imu, seed=seed)
    if config is not None and config.use_imu != use_imu:
        import dataclasses

        cfg = dataclasses.replace(config, use_imu=use_imu)
    vo = StereoOdometry(make_stereo(width, height, rig), t_head_camera=rig.t_head_camera, config=cfg)
    frames: list[VoFrame] = []
    times: list[float] = []
    imu_i = 0
    prev_stamp: int | None = None
    stamps, est_pos, est_q, gt_pos, gt_q = [], [], [], [], []
    for frame in tr.stereo_frames(scene, traj, rig, fps, duration_s=duration_s):
        while imu_i < len(imu) and imu[imu_i].stamp_ns <= frame.stamp_ns + 10_000_000:
            gyro.add(imu[imu_i])
            imu_i += 1
        rotation = gyro.rotation(prev_stamp, frame.stamp_ns) if prev_stamp is not None else None
        attitude = None
        if prev_stamp is None:
            accel = gyro.mean_accel(frame.stamp_ns)
            if accel is not None:
                attitude = gravity_attitude(accel, yaw_rad=_yaw(frame.pose_world_head))
        t0 = time.perf_counter()
        out = vo.process(frame.stamp_ns, frame.left, frame.right, imu_rotation=rotation,
                         attitude_world_imu=attitude)
        times.append(time.perf_counter() - t0)
        frames.append(out)
        prev_stamp = frame.stamp_ns
        stamps.append(frame.stamp_ns)
        est_pos.append(out.pose_world_head.translation)
        est_q.append(out.pose_world_head.quat_xyzw())
        gt_pos.append(frame.pose_world_head.translation)
        gt_q.append(frame.pose_world_head.quat_xyzw())
    est = metrics.Trajectory(np.asarray(stamps), np.asarray(est_pos), np.asarray(est_q))
    gt = metrics.Trajectory(np.asarray(stamps), np.asarray(gt_pos), np.asarray(gt_q))
    return SequenceRun(est, gt, frames, times, float(gt.path_lengths_m()[-1]))


def _yaw(pose: RigidTransform) -> float:
    """Heading of the head's x axis (what a magnetometer-aided attitude would give)."""
    x = pose.rotation[:, 0]
    return float(np.arctan2(x[1], x[0]))


def _summary(rep: dict[str, Any]) -> dict[str, float]:
    return {
        "path_m": round(rep["path_length_m"], 2),
        "drift_pct": round(rep["drift"]["translation_pct"], 3),
        "drift_deg_per_m": round(rep["drift"]["rotation_deg_per_m"], 4),
        "ate_rmse_m": round(rep["ate"]["translation_m"]["rmse"], 4),
        "fallbacks": rep["fallback_frames"],
        "keyframes": rep["keyframes"],
        "ms_per_frame": round(rep["ms_per_frame_median"], 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scene", action="append", default=None)
    parser.add_argument("--seed", type=int, action="append", default=None)
    parser.add_argument("--resolution", action="append", default=None, choices=sorted(RESOLUTIONS))
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--imu", choices=("on", "off", "both"), default="both")
    args = parser.parse_args(argv)
    rows = []
    for scene in args.scene or ["room", "hall"]:
        for res in args.resolution or ["qvga", "vga"]:
            for seed in args.seed or [0, 1, 2]:
                for imu in (["on", "off"] if args.imu == "both" else [args.imu]):
                    run = run_sequence(scene, seed, res, args.duration, use_imu=(imu == "on"))
                    row = {"scene": scene, "resolution": res, "seed": seed, "imu": imu,
                           **_summary(run.report())}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
