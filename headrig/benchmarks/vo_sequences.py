"""Run the stereo VO over rendered walk sequences and evaluate it against their ground truth.

Used by ``headrig bench vo`` (speed), by the VO accuracy tests, and to produce the accuracy table in
docs/vo.md (``python -m headrig.benchmarks.vo_sequences --table``).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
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


@dataclass
class RenderedSequence:
    """Rendered stereo frames of a walk plus its IMU stream (render once, run the VO several ways)."""

    name: str
    rig: tr.StereoRig
    fps: float
    frames: list[tr.StereoFrame]
    imu: list[Any]


def render_sequence(scene_name: str, seed: int, resolution: str = "qvga", duration_s: float = 20.0,
                    **walk: Any) -> RenderedSequence:
    """Render a walk through ``scene_name`` (``walk``: options of :func:`textured_room.walk_trajectory`)."""
    width, height, fps = RESOLUTIONS[resolution]
    scene, lo, hi = tr.room_scene(scene_name, seed)
    traj = tr.walk_trajectory(lo, hi, seed, duration_s=duration_s + 1.0, **walk)
    rig = tr.StereoRig(width, height)
    frames = list(tr.stereo_frames(scene, traj, rig, fps, duration_s=duration_s))
    return RenderedSequence(f"{scene_name}/{resolution}/seed{seed}", rig, fps, frames, tr.imu_samples(traj, seed))


def run_vo(seq: RenderedSequence, use_imu: bool = True, config: VoConfig | None = None,
           threads: int = 1, frame_hook: Any = None) -> SequenceRun:
    """Run the VO over a rendered sequence; ``frame_hook(i, frame)`` may replace a frame (fault tests)."""
    import dataclasses

    cv2.setNumThreads(threads)
    cfg = dataclasses.replace(config or VoConfig(), use_imu=use_imu)
    rig = seq.rig
    vo = StereoOdometry(make_stereo(rig.width, rig.height, rig), t_head_camera=rig.t_head_camera, config=cfg)
    gyro = GyroIntegrator()
    frames: list[VoFrame] = []
    times: list[float] = []
    imu, imu_i = seq.imu, 0
    prev_stamp: int | None = None
    stamps, est_pos, est_q, gt_pos, gt_q = [], [], [], [], []
    for i, frame in enumerate(seq.frames):
        if frame_hook is not None:
            frame = frame_hook(i, frame)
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
                         attitude_world_imu=attitude, inertial=gyro)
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


def run_sequence(scene_name: str, seed: int, resolution: str = "qvga", duration_s: float = 20.0,
                 use_imu: bool = True, config: VoConfig | None = None, threads: int = 1) -> SequenceRun:
    """Render a walk through ``scene_name`` and run the VO on it (IMU seeding on or off)."""
    cfg = config or VoConfig(seed=seed)
    return run_vo(render_sequence(scene_name, seed, resolution, duration_s), use_imu, cfg, threads)


def write_sequence_log(path: str, scene_name: str, seed: int, resolution: str = "qvga",
                       duration_s: float = 5.0, t0_ns: int = 1_700_000_000_000_000_000) -> str:
    """Render a walk into an MCAP recording shaped like the simulator's: ``/stereo`` pairs,
    ``/stereo/*/camera_info``, ``/tf_static`` (head → camera_left, imu), ``/imu/data`` and
    ``/ground_truth/pose`` (world → head)."""
    from headrig.bus import Envelope
    from headrig.messages import FrameTransform, PoseStamped, StereoFramePair, TransformBatch
    from headrig.recorder import write_log

    width, height, fps = RESOLUTIONS[resolution]
    scene, lo, hi = tr.room_scene(scene_name, seed)
    traj = tr.walk_trajectory(lo, hi, seed, duration_s=duration_s + 1.0)
    rig = tr.StereoRig(width, height)
    calib = StereoCalibration.nominal(width, height, rig.hfov_deg, rig.baseline_m)
    info_l, info_r = calib.camera_infos(t0_ns)
    cam = rig.t_head_camera
    statics = TransformBatch((
        FrameTransform(t0_ns, "head", "camera_left", tuple(cam.translation.tolist()), cam.quat_xyzw()),
        FrameTransform(t0_ns, "head", "imu"),
    ), static=True)
    imu = tr.imu_samples(traj, seed, t0_ns=t0_ns)

    def envelopes() -> Iterator[Envelope]:
        start = min(t0_ns, imu[0].stamp_ns)
        yield Envelope("/tf_static", statics, start)
        yield Envelope("/stereo/left/camera_info", info_l, start)
        yield Envelope("/stereo/right/camera_info", info_r, start)
        i = 0
        for seq, frame in enumerate(tr.stereo_frames(scene, traj, rig, fps, t0_ns=t0_ns, duration_s=duration_s)):
            while i < len(imu) and imu[i].stamp_ns <= frame.stamp_ns:
                yield Envelope("/imu/data", imu[i], imu[i].stamp_ns + 1_000_000)
                i += 1
            pose = frame.pose_world_head
            arrival = frame.stamp_ns + 5_000_000
            yield Envelope("/ground_truth/pose", PoseStamped(frame.stamp_ns, "world",
                                                             tuple(pose.translation.tolist()), pose.quat_xyzw()),
                           arrival)
            yield Envelope("/stereo", StereoFramePair(frame.stamp_ns, frame.left, frame.right, "mono8", seq),
                           arrival)

    return str(write_log(path, envelopes()))


def evaluate_log(path: str, use_imu: bool = True, config: VoConfig | None = None) -> dict[str, Any]:
    """Run the VO node over a recording with ``/ground_truth/pose`` and grade it (``headrig eval``'s
    report plus fallback counts and the Sim(3) scale as a diagnostic)."""
    import dataclasses

    from headrig.odometry import OdometryStage
    from headrig.replay import read_log

    cv2.setNumThreads(1)
    cfg = dataclasses.replace(config or VoConfig(), use_imu=use_imu)
    stage = OdometryStage(cfg)
    gt = []
    out: list[Any] = []
    t0 = time.process_time()
    for env in read_log(path):
        if env.topic == "/ground_truth/pose":
            gt.append(env.message)
        if not use_imu and env.topic.startswith("/imu"):
            continue
        stage.handle(env, out.append)
    stage.close(out.append)
    cpu = time.process_time() - t0
    ref = metrics.Trajectory(np.array([p.stamp_ns for p in gt]), np.array([p.position_m for p in gt]),
                             np.array([p.orientation_xyzw for p in gt]))
    est = stage.trajectory()
    rep = metrics.evaluate(ref, est)
    r, e = metrics.associate_interpolated(ref, est)
    sim3 = metrics.ate(r, e, "sim3")
    rep["fallback_frames"] = sum(v for k, v in stage.statuses.items() if k not in ("ok", "init"))
    rep["keyframes"] = sum(f.keyframe for f in stage.frames)
    rep["ms_per_frame_median"] = 1e3 * cpu / max(len(stage.frames), 1)
    rep["sim3_scale"] = sim3.alignment.scale if sim3.alignment else float("nan")
    return rep


def run_sim_walk(scene: str, seed: int, resolution: str, duration_s: float = 20.0,
                 cache_dir: str = "/tmp/headrig-vo-sim") -> list[dict[str, Any]]:
    """Simulate a ``walk`` (cached by its arguments), run the VO with the IMU on and off, one row each."""
    from pathlib import Path

    from headrig.sim.simulation import Simulation

    root = Path(__file__).resolve().parents[2] / "recordings"
    scene_path = Path(scene) if scene.endswith(".toml") else root / f"{scene}.toml"
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    log = cache / f"walk-{scene_path.stem}-{resolution}-seed{seed}-{duration_s:g}s.mcap"
    if not log.exists():
        sim = Simulation.from_files(scene_path, mode="walk", seed=seed, resolution=resolution,
                                    duration_s=duration_s)
        sim.write(log)
    rows = []
    for imu in ("on", "off"):
        rep = evaluate_log(str(log), use_imu=(imu == "on"))
        rows.append({"scene": scene_path.stem, "resolution": resolution, "seed": seed, "imu": imu,
                     **_summary(rep), "sim3_scale": round(rep["sim3_scale"], 4)})
    return rows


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
    """Render each (scene, resolution, seed) once, run the VO with the IMU seeding on and off, print one
    JSON row per run (and a markdown table with ``--table``)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scene", action="append", default=None)
    parser.add_argument("--seed", type=int, action="append", default=None)
    parser.add_argument("--resolution", action="append", default=None, choices=sorted(RESOLUTIONS))
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--imu", choices=("on", "off", "both"), default="both")
    parser.add_argument("--table", action="store_true", help="also print a markdown table")
    parser.add_argument("--sim", action="store_true",
                        help="the simulator's walk (scenes from recordings/: office, hall) instead of the "
                             "textured-room renderer")
    args = parser.parse_args(argv)
    rows = []
    if args.sim:
        for scene in args.scene or ["office", "hall"]:
            for res in args.resolution or ["qvga", "vga"]:
                for seed in args.seed or [1, 2, 3]:
                    for row in run_sim_walk(scene, seed, res, args.duration):
                        rows.append(row)
                        print(json.dumps(row), flush=True)
    for scene in [] if args.sim else (args.scene or ["room", "hall"]):
        for res in args.resolution or ["qvga", "vga"]:
            for seed in args.seed or [0, 1, 2]:
                seq = render_sequence(scene, seed, res, args.duration)
                for imu in (["on", "off"] if args.imu == "both" else [args.imu]):
                    run = run_vo(seq, use_imu=(imu == "on"), config=VoConfig(seed=seed))
                    row = {"scene": scene, "resolution": res, "seed": seed, "imu": imu, **_summary(run.report())}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    if args.table:
        print("| scene | res | seed | path m | IMU on: drift % | °/m | ATE m | fallbacks "
              "| IMU off: drift % | °/m | ATE m | fallbacks |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        keyed = {(r["scene"], r["resolution"], r["seed"], r["imu"]): r for r in rows}
        for (scene, res, seed, imu), r in keyed.items():
            if imu != "on":
                continue
            off = keyed.get((scene, res, seed, "off"), {})
            print(f"| {scene} | {res} | {seed} | {r['path_m']} | {r['drift_pct']} | {r['drift_deg_per_m']} | "
                  f"{r['ate_rmse_m']} | {r['fallbacks']} | {off.get('drift_pct', '–')} | "
                  f"{off.get('drift_deg_per_m', '–')} | {off.get('ate_rmse_m', '–')} | {off.get('fallbacks', '–')} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
