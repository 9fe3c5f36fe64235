"""``headrig demo``: simulate the paper's office, record it, run every registered modeler over the
recording and print each model beside its ground truth, with the output files' paths.

One recording per mode (``OUT/office_MODE.mcap``: the wearer presses the mode's button, acts, presses
``idle``), each replayed through the registry's modeler for that mode exactly as ``headrig replay`` does
(following the recording's ``/headrig/mode`` switches). Modes are simulated in parallel worker processes,
one per core. By default the modes with a registered modeler are run (``--modes`` picks others; a mode
without a modeler is recorded and its ground truth shown). ``--quick`` runs four short modes (room,
door, table, box).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headrig import registry

#: keys compared per mode (value keys of the modelers' JSON)
COMPARED = {
    "room": ("size_mm", "yaw_deg"),
    "door": ("width_mm", "height_mm", "knob_height_mm", "offset_mm", "wall", "hinge"),
    "table": ("size_mm", "height_mm", "center_mm", "yaw_deg"),
    "chair": ("armrests", "seat_height_mm", "seat_size_mm", "back_height_mm", "center_mm", "yaw_deg"),
    "furniture": ("size_mm", "depth_assumed"),
    "box": ("size_mm",),
    "cylinder": ("diameter_mm", "height_mm"),
    "articulated": ("joint", "axis_point_mm", "axis_dir", "range_deg", "range_mm", "part_size_mm"),
}
DEMO_MODES = ("room", "door", "table", "chair", "furniture", "box", "cylinder", "articulated")
#: rough relative cost of each mode's office session (CPU seconds at QVGA, the articulated one with its depth
#: camera), to start the longest first
_COST = {"room": 20, "door": 29, "table": 14, "chair": 18, "furniture": 14, "box": 25, "cylinder": 26,
         "articulated": 62, "walk": 30}
QUICK_MODES = ("room", "door", "table", "box")


def default_scene_path() -> Path:
    """recordings/office.toml from the source tree, else the copy shipped in the package."""
    here = Path(__file__).resolve()
    for cand in (here.parents[2] / "recordings" / "office.toml", here.parent / "scenes" / "office.toml"):
        if cand.is_file():
            return cand
    raise FileNotFoundError("office.toml not found (looked in recordings/ and the package)")


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.1f}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _error(est: Any, true: Any) -> str:
    if isinstance(true, bool) or isinstance(est, bool) or isinstance(true, str):
        return "ok" if est == true else "WRONG"
    if isinstance(true, int | float) and isinstance(est, int | float):
        d = float(est) - float(true)
        return f"{d:+.1f}" + (f" ({100 * d / true:+.1f} %)" if true else "")
    if isinstance(true, list | tuple) and isinstance(est, list | tuple) and len(true) == len(est):
        return "[" + ", ".join(_error(e, t) for e, t in zip(est, true)) + "]"
    return "?"


def compare_rows(mode: str, estimate: dict[str, Any] | None, truth: dict[str, Any]) -> list[list[str]]:
    """Table rows (mode, quantity, ground truth, model, error) for the compared keys the truth has."""
    rows = []
    for key in COMPARED.get(mode, ()):
        if key not in truth:
            continue
        est = None if estimate is None else estimate.get(key)
        rows.append([mode, key, _fmt(truth[key]), "-" if est is None else _fmt(est),
                     "-" if est is None else _error(est, truth[key])])
    return rows


@dataclass
class ModeResult:
    """What one worker did for one mode."""

    mode: str
    rows: list[list[str]]
    files: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    session_s: float = 0.0
    simulate_s: float = 0.0
    model_s: float = 0.0
    recording_bytes: int = 0


def demo_one(scene_path: str, mode: str, out_dir: str, resolution: str, seed: int | None,
             depth_resolution: str | None, ground_truth_poses: bool = True) -> ModeResult:
    """Simulate, record and model one mode (run in a worker process)."""
    import cv2

    from headrig.sim.groundtruth import models_for
    from headrig.sim.simulation import Simulation

    cv2.setNumThreads(1)
    out = Path(out_dir)
    t0 = time.perf_counter()
    sim = Simulation.from_files(scene_path, mode, resolution=resolution, seed=seed,
                                target=None if mode in ("room", "walk") else 0, depth_resolution=depth_resolution)
    path = sim.write(out / f"{sim.scene.name}_{mode}.mcap")
    simulate_s = time.perf_counter() - t0
    truths = models_for(sim.ground_truth(), mode)
    truth = truths[0] if truths else {}
    result = ModeResult(mode, [], [str(path)], session_s=sim.duration_s, simulate_s=simulate_s,
                        recording_bytes=path.stat().st_size)
    if mode not in registry.names(registry.MODELERS):
        result.notes.append(f"{mode}: no modeler registered (headrig.registry.MODELERS): recorded only")
        result.rows = compare_rows(mode, None, truth)
        return result
    t1 = time.perf_counter()
    estimate, files = run_modeler(path, mode, out / f"{mode}_model", ground_truth_poses)
    result.model_s = time.perf_counter() - t1
    result.files += files
    if estimate is None:
        result.notes.append(f"{mode}: the modeler gave no result")
    elif not estimate.get("ok", True):
        result.notes.append(f"{mode}: {estimate.get('reason', 'cannot model')}")
    result.rows = compare_rows(mode, estimate, truth)
    return result


def run_modeler(path: Path, mode: str, out: Path, ground_truth_poses: bool = True
                ) -> tuple[dict[str, Any] | None, list[str]]:
    """Replay a recording through the mode's modeler (following its /headrig/mode switches), as
    ``headrig replay LOG --out OUT [--poses-from-ground-truth]`` does; the last result of that mode and its
    exported files."""
    from headrig.cli.replay import add_arguments, run_replay

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    argv = [str(path), "--out", str(out), "--no-progress"]
    if ground_truth_poses:
        argv.append("--poses-from-ground-truth")
    ns = parser.parse_args(argv)
    session, _stats = run_replay(ns)
    best = None
    files: list[str] = []
    for timed in session.outputs:
        result = timed.output.result
        if result.mode == mode:
            best = result.to_json_dict()
            files = list(timed.files)
    return best, files


def choose_modes(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """The modes to run and notes about the choice."""
    registered = set(registry.names(registry.MODELERS))
    notes: list[str] = []
    if args.modes:
        return list(args.modes), notes
    pool = QUICK_MODES if args.quick else DEMO_MODES
    modes = [m for m in pool if m in registered]
    missing = [m for m in pool if m not in registered]
    if missing:
        notes.append(f"no modeler registered yet for {', '.join(missing)} (headrig.registry.MODELERS): "
                     "not simulated (pick them with --modes to record them anyway)")
    if not modes:
        modes = ["room"]
        notes.append("no modeler is registered at all: recording the room mode only, to show the simulation")
    return modes, notes


def run_demo(args: argparse.Namespace) -> int:
    scene_path = Path(args.scene) if args.scene else default_scene_path()
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    modes, notes = choose_modes(args)
    jobs = max(1, min(args.jobs or (os.cpu_count() or 1), len(modes)))
    t0 = time.monotonic()
    print(f"headrig demo: simulating {scene_path.name} ({', '.join(modes)}) in {jobs} process(es); "
          f"recordings and models go to {out_dir}/", flush=True)
    results: list[ModeResult] = []
    gt_poses = not args.own_poses
    if gt_poses:
        notes.append("head poses: the simulator's ground truth stands in for visual odometry "
                     "(--own-poses uses only what the recording and the registered stages give)")
    work = [(str(scene_path), m, str(out_dir), args.resolution, args.seed, args.depth_resolution, gt_poses)
            for m in modes]
    if jobs == 1:
        for job in work:
            results.append(demo_one(*job))
            print(f"  {job[1]}: done ({time.monotonic() - t0:.0f} s)", flush=True)
    else:
        import multiprocessing

        # the longest sessions first, so the workers finish together
        order = sorted(range(len(work)), key=lambda i: -_COST.get(work[i][1], 1.0))
        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as ex:
            futures = {i: ex.submit(demo_one, *work[i]) for i in order}
            for i in range(len(work)):
                results.append(futures[i].result())
                print(f"  {work[i][1]}: done ({time.monotonic() - t0:.0f} s)", flush=True)
    wall = time.monotonic() - t0
    rows = [r for res in results for r in res.rows]
    header = ["mode", "quantity", "ground truth", "model", "error"]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(5)]
    session_s = sum(r.session_s for r in results)
    print(f"\n{scene_path.name}: {session_s:.0f} s of simulated sessions in {wall:.0f} s")
    for r in [header, ["-" * w for w in widths], *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    for n in notes + [n for res in results for n in res.notes]:
        print(f"note: {n}")
    print("files:")
    for res in results:
        for f in res.files:
            size = Path(f).stat().st_size if Path(f).is_file() else 0
            print(f"  {f}" + (f"  ({size / 1e6:.0f} MB)" if size > 1e6 else ""))
    if args.json:
        print(json.dumps({"rows": rows, "files": [f for r in results for f in r.files],
                          "notes": notes + [n for r in results for n in r.notes], "wall_s": round(wall, 1),
                          "per_mode": {r.mode: {"session_s": round(r.session_s, 1), "simulate_s": round(r.simulate_s, 1),
                                                "model_s": round(r.model_s, 2)} for r in results}}, sort_keys=True))
    return 0


__all__ = ["COMPARED", "DEMO_MODES", "QUICK_MODES", "ModeResult", "choose_modes", "compare_rows",
           "default_scene_path", "demo_one", "math", "run_demo", "run_modeler"]
