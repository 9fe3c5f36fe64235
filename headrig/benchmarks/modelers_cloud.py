"""``headrig bench modelers_cloud``: speed and accuracy of the chair, furniture, box and cylinder modelers.

Speed (medians of repeats; the machine is shared, so single runs vary 2-3x):

* ``chair.pf_updates_per_s``: particle-filter updates of the abstract chair primitive on 2 000 edge points
  with 20 particles (the paper: ~10 fps);
* ``box.face_reconstruction_s``: one face (plane, ray projection, contour, symmetry line, rectangle;
  the paper: ~3 s); ``box.model_s``: a whole box from its views (the paper: ~30 s);
* ``*.model_s``: the time ``finish()`` takes per model (stereo edge extraction happens while frames
  arrive and is reported separately as ``edges_ms_per_frame``).

Accuracy on ray-cast scenes of random sizes, poses and colours (``headrig.benchmarks.cloud_scenes``):
chair armrests decided right and seat height error; furniture front width/height error and whether the
depth was measured when a side was seen; box edge errors; cylinder diameter and height errors. With
``--sim`` the office scene also goes through the rig simulator (VGA, poses from its ground truth): slow.

Options: ``--seeds N`` scenes per mode (default 4), ``--sim``, ``--modes chair,box,...``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from headrig.benchmarks import cloud_scenes as cs
from headrig.modelers.base import ModelingContext

MODES = ("chair", "furniture", "box", "cylinder")


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    a = np.abs(np.asarray(values, float))
    return {"median": round(float(np.median(a)), 2), "max": round(float(a.max()), 2)}


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "shared": True}


class _Timed:
    """Feeds a modeler like the session does and times edge extraction and ``finish()`` apart."""

    def __init__(self, modeler: Any) -> None:
        self.modeler = modeler
        self.feed_s = 0.0
        self.frames = 0

    def run(self, stream: Any) -> tuple[Any, float]:
        for topic, message, log_time in stream:
            if type(message).__name__ == "TransformBatch":
                self.modeler.context.transforms.add_message(message)
            t0 = time.perf_counter()
            self.modeler.feed(topic, message, log_time)
            self.feed_s += time.perf_counter() - t0
            self.frames += topic == "/stereo"
        t0 = time.perf_counter()
        (out,) = self.modeler.finish()
        return out, time.perf_counter() - t0


def chair_pf_rate(repeats: int = 5, updates: int = 100) -> float:
    from headrig.modelers.chair import chair_tracker

    rng = np.random.default_rng(0)
    # 2 000 points on and around a chair-sized object, as the tracker sees per frame
    pts = np.column_stack([rng.uniform(-300, 300, 2000), rng.uniform(-300, 300, 2000), rng.uniform(0, 1000, 2000)])
    init = np.column_stack([rng.normal(0, 50, 20), rng.normal(0, 50, 20), rng.uniform(-np.pi, np.pi, 20),
                            rng.uniform(400, 500, 20)])
    rates = []
    for _ in range(repeats):
        pf = chair_tracker(pts, init, rng)
        t0 = time.perf_counter()
        for _ in range(updates):
            pf.update()
        rates.append(updates / (time.perf_counter() - t0))
    return float(statistics.median(rates))


def bench_chair(seeds: int) -> dict[str, Any]:
    from headrig.modelers.chair import ChairModeler

    right, heights, backs, times, edges = 0, [], [], [], []
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        arms = seed % 2 == 0
        shots, truth = cs.random_chair_scene(rng, arms, frames=3)
        timed = _Timed(ChairModeler(ModelingContext()))
        out, secs = timed.run(cs.messages(cs.StereoRig(), shots, rng))
        r = out.result.to_json_dict()
        times.append(secs)
        edges.append(timed.feed_s / max(timed.frames, 1) * 1000)
        if r["ok"]:
            right += r["armrests"] is truth["armrests"]
            heights.append(r["seat_height_mm"] - truth["seat_height_mm"])
            backs.append(r["back_height_mm"] - truth["back_height_mm"])
    return {"runs": seeds, "armrests_right": right, "armrests_right_fraction": round(right / max(seeds, 1), 3),
            "seat_height_err_mm": _stats(heights), "back_height_err_mm": _stats(backs),
            "model_s": round(statistics.median(times), 3), "edges_ms_per_frame": round(statistics.median(edges), 1),
            "pf_updates_per_s": round(chair_pf_rate(), 1)}


def bench_furniture(seeds: int) -> dict[str, Any]:
    from headrig.modelers.furniture import FurnitureModeler

    widths, heights, depth_flag_right, depths, times, failed = [], [], 0, [], [], 0
    for seed in range(seeds):
        rng = np.random.default_rng(2000 + seed)
        side = seed % 2 == 0
        shots, truth = cs.random_furniture_scene(rng, side, frames=5)
        out, secs = _Timed(FurnitureModeler(ModelingContext())).run(cs.messages(cs.StereoRig(), shots, rng))
        times.append(secs)
        r = out.result.to_json_dict()
        if not r["ok"]:
            failed += 1
            continue
        (w, d, h), (tw, td, th) = r["size_mm"], truth["size_mm"]
        widths.append(100 * (w / tw - 1))
        heights.append(100 * (h / th - 1))
        depth_flag_right += r["depth_assumed"] is (not side)
        if side and not r["depth_assumed"]:
            depths.append(100 * (d / td - 1))
    return {"runs": seeds, "failed": failed, "front_width_err_pct": _stats(widths),
            "front_height_err_pct": _stats(heights), "depth_assumed_right": depth_flag_right,
            "measured_depth_err_pct": _stats(depths), "model_s": round(statistics.median(times), 3)}


def bench_box(seeds: int) -> dict[str, Any]:
    from headrig.modelers import box as box_module

    face_times: list[float] = []
    original: Callable[..., Any] = box_module.hold_faces

    def timed_faces(hold: Any, rng: Any, opt: Any) -> Any:
        t0 = time.perf_counter()
        faces = original(hold, rng, opt)
        if faces:
            face_times.append((time.perf_counter() - t0) / len(faces))
        return faces

    errors, within, times, failed = [], 0, [], 0
    box_module.hold_faces = timed_faces
    try:
        for seed in range(seeds):
            rng = np.random.default_rng(3000 + seed)
            shots, truth = cs.random_box_scene(rng, frames_per_face=3)
            out, secs = _Timed(box_module.BoxModeler(ModelingContext())).run(
                cs.messages(cs.StereoRig(), shots, rng, period_ns=100_000_000))
            times.append(secs)
            r = out.result.to_json_dict()
            if not r["ok"]:
                failed += 1
                continue
            err = np.subtract(sorted(r["size_mm"]), truth["size_sorted_mm"])
            errors += list(err)
            within += bool(np.all(np.abs(err) <= 5.0))
    finally:
        box_module.hold_faces = original
    return {"runs": seeds, "failed": failed, "edge_err_mm": _stats(errors), "boxes_within_5mm": within,
            "face_reconstruction_s": round(statistics.median(face_times), 3) if face_times else None,
            "model_s": round(statistics.median(times), 3)}


def bench_cylinder(seeds: int) -> dict[str, Any]:
    from headrig.modelers.cylinder import CylinderModeler

    diam, height, times, failed, within = [], [], [], 0, 0
    for seed in range(seeds):
        rng = np.random.default_rng(4000 + seed)
        shots, truth = cs.random_cylinder_scene(rng, frames=3)
        out, secs = _Timed(CylinderModeler(ModelingContext())).run(
            cs.messages(cs.StereoRig(), shots, rng, period_ns=100_000_000))
        times.append(secs)
        r = out.result.to_json_dict()
        if not r["ok"]:
            failed += 1
            continue
        dd, dh = r["diameter_mm"] - truth["diameter_mm"], r["height_mm"] - truth["height_mm"]
        diam.append(dd)
        height.append(dh)
        within += abs(dd) <= 3.0 and abs(dh) <= 5.0
    return {"runs": seeds, "failed": failed, "diameter_err_mm": _stats(diam), "height_err_mm": _stats(height),
            "within_3mm_diameter_5mm_height": within, "model_s": round(statistics.median(times), 3)}


def bench_sim(modes: list[str], rate_hz: float = 3.0) -> dict[str, Any]:
    """The office scene through the rig simulator (VGA), poses from its ground truth."""
    from headrig import registry
    from headrig.fusion.transforms import TransformBuffer
    from headrig.messages import PoseStamped, StereoFramePair
    from headrig.sim.groundtruth import models_for
    from headrig.sim.simulation import Simulation

    scene = Path(__file__).resolve().parents[2] / "recordings" / "office.toml"
    out: dict[str, Any] = {}
    for mode in modes:
        sim = Simulation.from_files(scene, mode=mode, seed=1, resolution="vga")
        truth = models_for(sim.ground_truth(), mode)[0]
        tf = TransformBuffer()
        tf.add_message(next(sim.envelopes()).message)
        modeler = registry.lookup(registry.MODELERS, mode, "modeler")(ModelingContext(transforms=tf))
        st = sim.sources.stereo
        if st is None or sim.rig.stereo is None:
            raise RuntimeError("the simulated rig has no stereo camera")
        frame = sim.rig.stereo.config.frame_id
        rate = rate_hz if mode in ("chair", "furniture") else 5.0
        for seg in (s for s in sim.session.segments if s.mode == mode):
            for t in np.arange(seg.start_s, seg.end_s, 1.0 / rate):
                stamp = sim._ns(t)
                pos, quat = sim.head_pose_world(t)
                tf.add_pose(PoseStamped(stamp, "world", pos, quat), "head")
                left, right = st.render(t)
                left_info, right_info = st.calibration.camera_infos(stamp, frame, "camera_right")
                modeler.feed("/stereo/left/camera_info", left_info, stamp)
                modeler.feed("/stereo/right/camera_info", right_info, stamp)
                modeler.feed("/stereo", StereoFramePair(stamp, left, right, "rgb8", left_frame_id=frame,
                                                        right_frame_id="camera_right"), stamp)
        t0 = time.perf_counter()
        (res,) = modeler.finish()
        out[mode] = {"model": res.result.to_json_dict(), "model_s": round(time.perf_counter() - t0, 3),
                     "truth": {k: v for k, v in truth.items() if k not in ("segments", "index")}}
    return out


def run(argv: list[str]) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="headrig bench modelers_cloud", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=4, help="scenes per mode (default 4)")
    parser.add_argument("--sim", action="store_true", help="also run the office scene through the simulator")
    parser.add_argument("--modes", default=",".join(MODES), help="comma-separated subset of " + ", ".join(MODES))
    args = parser.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    unknown = sorted(set(modes) - set(MODES))
    if unknown:
        parser.error(f"unknown mode(s) {', '.join(unknown)}; choose from {', '.join(MODES)}")
    table = {"chair": bench_chair, "furniture": bench_furniture, "box": bench_box, "cylinder": bench_cylinder}
    result: dict[str, Any] = {"machine": _machine(), "seeds": args.seeds}
    for mode in modes:
        result[mode] = table[mode](args.seeds)
    if args.sim:
        result["sim_office_vga"] = bench_sim(modes)
    return result
