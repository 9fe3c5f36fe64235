"""``headrig demo``: simulate the paper's office, record it, run every registered modeler over the
recording and print each model beside its ground truth, with the output files' paths."""

from __future__ import annotations

import argparse
import json
import math
import time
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


def default_scene_path() -> Path:
    """recordings/office.toml from the source tree, else the copy shipped in the package."""
    here = Path(__file__).resolve()
    for cand in (here.parents[2] / "recordings" / "office.toml", here.parent / "scenes" / "office.toml"):
        if cand.is_file():
            return cand
    raise FileNotFoundError("office.toml not found (looked in recordings/ and the package)")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.1f}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _error(est: Any, true: Any) -> str:
    if isinstance(true, bool) or isinstance(est, bool) or isinstance(true, str):
        return "ok" if est == true else "WRONG"
    if isinstance(true, int | float) and isinstance(est, int | float):
        d = float(est) - float(true)
        return f"{d:+.1f}" + (f" ({100 * d / true:+.2f} %)" if true else "")
    if isinstance(true, list) and isinstance(est, list) and len(true) == len(est):
        return "[" + ", ".join(_error(e, t) for e, t in zip(est, true)) + "]"
    return "?"


def compare_rows(mode: str, estimate: dict[str, Any] | None, truth: dict[str, Any]) -> list[list[str]]:
    rows = []
    for key in COMPARED.get(mode, ()):
        if key not in truth:
            continue
        est = None if estimate is None else estimate.get(key)
        rows.append([mode, key, _fmt(truth[key]), "-" if est is None else _fmt(est),
                     "-" if est is None else _error(est, truth[key])])
    return rows


def run_demo(args: argparse.Namespace) -> int:
    from headrig.sim.groundtruth import models_for
    from headrig.sim.simulation import Simulation

    scene_path = Path(args.scene) if args.scene else default_scene_path()
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    modes = args.modes
    registered = set(registry.names(registry.MODELERS))
    rows: list[list[str]] = []
    files: list[str] = []
    notes: list[str] = []
    t0 = time.monotonic()
    for mode in modes:
        sim = Simulation.from_files(scene_path, mode, resolution=args.resolution, seed=args.seed, target=0
                                    if mode not in ("room", "walk") else None)
        path = sim.write(out_dir / f"{sim.scene.name}_{mode}.mcap")
        files.append(str(path))
        gt = sim.ground_truth()
        truth = models_for(gt, mode)
        truth = truth[0] if truth else {}
        if mode not in registered:
            notes.append(f"{mode}: no modeler registered yet (headrig.registry.MODELERS) — recorded only")
            rows += compare_rows(mode, None, truth)
            continue
        estimate, extra = _run_modeler(path, mode, out_dir / f"{mode}_model")
        files += extra
        if estimate is None:
            notes.append(f"{mode}: the modeler gave no result")
        elif not estimate.get("ok", True):
            notes.append(f"{mode}: {estimate.get('reason', 'cannot model')}")
        rows += compare_rows(mode, estimate, truth)
    wall = time.monotonic() - t0
    header = ["mode", "quantity", "ground truth", "model", "error"]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(5)]
    print(f"headrig demo: {scene_path.name}, modes {', '.join(modes)} ({wall:.0f} s)")
    for r in [header, ["-" * w for w in widths], *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    for n in notes:
        print(f"note: {n}")
    print("files:")
    for f in files:
        print(f"  {f}")
    if args.json:
        print(json.dumps({"rows": rows, "files": files, "notes": notes}, sort_keys=True))
    return 0


def _run_modeler(path: Path, mode: str, out: Path) -> tuple[dict[str, Any] | None, list[str]]:
    """Replay a recording through the mode's modeler (following its /headrig/mode switches)."""
    from headrig.cli.replay import run_replay

    ns = argparse.Namespace(log=[str(path)], speed=None, remap=[], topics=None, modeler=[], out=str(out),
                            json=True, record=None, live=False, no_progress=True)
    for name in registry.names(registry.REPLAY_STAGES):
        module = registry.lookup(registry.REPLAY_STAGES, name, "replay stage")
        parser = argparse.ArgumentParser()
        module.add_arguments(parser)
        for k, v in vars(parser.parse_args([])).items():
            setattr(ns, k, v)
    session, _stats = run_replay(ns)
    best = None
    files: list[str] = []
    for timed in session.outputs:
        result = timed.output.result
        if result.mode == mode:
            best = result.to_json_dict()
            files += timed.files
    return best, files


__all__ = ["COMPARED", "compare_rows", "default_scene_path", "math", "run_demo"]
