"""``headrig bench modelers``: accuracy and speed of the laser modelers (room, door, table) through the rig
simulator, plus the cloud modelers' figures (``headrig.benchmarks.modelers_cloud``) under ``"cloud"``.

Each case is a simulated session (``headrig.sim.Simulation``) of one mode in one scene and seed: the devices'
twins behind the real decoders, the recording's message stream fed to a :class:`~headrig.modeling.ModelingSession`
with the head's world pose from the simulator's ground truth (``--poses-from-ground-truth``: the modelers are
judged apart from the odometry). Scenes: the three scene files in ``recordings/`` (office 9.75 x 5 m, small
office 4.2 x 3.4 m, hall 14 x 8 m) and generated rooms of random size with a random door and table
(:func:`generated_scene`). Door sessions render the stereo camera only when the knob is measured
(``--knob-cases``; rendering costs ~1.5 s per simulated second), else they run the lasers alone.

Reported per mode: every case's errors against the ground truth (mm and %), the medians and maxima, whether
each must-show target holds, and the time ``finish()`` took per model (median; the machine is shared, so
single times vary 2-3x). Targets (issue 7): room size ≤ 0.3 %, door width/height ≤ 0.5 %, door position
≤ 10 mm, knob height ≤ 30 mm, table size ≤ 2 %, table height ≤ 10 mm, ≤ 30 ms per model.

Options: ``--seeds N`` (2), ``--generated N`` generated scenes (2), ``--knob-cases N`` door sessions with
cameras (2), ``--modes room,door,table``, ``--no-cloud``, ``--cloud-seeds N`` (2).
"""

from __future__ import annotations

import argparse
import heapq
import statistics
import textwrap
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from headrig.bus import Envelope

MODES = ("room", "door", "table")
SCENES_DIR = Path(__file__).resolve().parents[2] / "recordings"
FILE_SCENES = ("office", "small_office", "hall")
TARGETS = {"room_size_pct": 0.3, "door_width_pct": 0.5, "door_height_pct": 0.5, "door_offset_mm": 10.0,
           "knob_height_mm": 30.0, "table_size_pct": 2.0, "table_height_mm": 10.0, "model_ms": 30.0}


def generated_scene(seed: int) -> Any:
    """A room of random size (4-9 x 3.5-6.5 m) with a random door and table, as a parsed scene.

    The door is on a random wall at a random offset, hinge and swing; the table stands in the half of the
    room away from the door, at a random yaw; the wearer starts at the room's centre.
    """
    from headrig.sim.scene import parse_scene

    rng = np.random.default_rng([seed, 7117])
    w, d = float(rng.uniform(4000, 9000)), float(rng.uniform(3500, 6500))
    h = float(rng.uniform(2400, 2900))
    wall = str(rng.choice(["x0", "x1", "y0", "y1"]))
    wall_len = d if wall[0] == "x" else w
    width = float(rng.uniform(750, 1000))
    offset = float(rng.uniform(350, wall_len - width - 350))
    dh = float(rng.uniform(2000, min(2300, h - 150)))
    knob = float(rng.uniform(880, 1060))
    hinge = str(rng.choice(["low", "high"]))
    swing = str(rng.choice(["in", "out"]))
    tw, td = float(rng.uniform(1000, min(1800, 0.3 * w + 200))), float(rng.uniform(650, 950))
    th, tyaw = float(rng.uniform(680, 760)), float(rng.uniform(-30, 30))
    # the table: in the half away from the door, clear of the centre where the wearer stands
    cx, cy = w / 2, d / 2
    if wall[0] == "x":
        tx = w * (0.72 if wall == "x0" else 0.28)
        ty = cy + float(rng.uniform(-0.15, 0.15)) * d
    else:
        tx = cx + float(rng.uniform(-0.15, 0.15)) * w
        ty = d * (0.74 if wall == "y0" else 0.26)
    text = f"""
    name = "generated{seed}"
    seed = {seed}
    [room]
    size_mm = [{w:.0f}, {d:.0f}, {h:.0f}]
    [operator]
    start_mm = [{cx:.0f}, {cy:.0f}]
    [[door]]
    wall = "{wall}"
    offset_mm = {offset:.0f}
    width_mm = {width:.0f}
    height_mm = {dh:.0f}
    knob_height_mm = {knob:.0f}
    hinge = "{hinge}"
    swing = "{swing}"
    [[table]]
    center_mm = [{tx:.0f}, {ty:.0f}]
    size_mm = [{tw:.0f}, {td:.0f}]
    height_mm = {th:.0f}
    yaw_deg = {tyaw:.1f}
    """
    return parse_scene(tomllib.loads(textwrap.dedent(text)), f"generated:{seed}")


def load_named_scene(name: str) -> Any:
    """``office`` / ``small_office`` / ``hall`` (recordings/NAME.toml) or ``generatedN``."""
    from headrig.sim.scene import load_scene

    if name.startswith("generated"):
        return generated_scene(int(name[len("generated"):]))
    return load_scene(SCENES_DIR / f"{name}.toml")


def sim_envelopes(sim: Any, cameras: bool) -> Iterator[Envelope]:
    """The simulated recording's messages in log-time order, optionally without the (slow) cameras: the
    same stream :meth:`Simulation.envelopes` gives for a rig whose cameras are unplugged."""
    devices = [d for d in sim.device_streams() if cameras or type(d).__name__ not in ("SimStereo", "SimDepth")]
    for topic, message in sim.static_messages(devices):
        yield Envelope(topic, message, sim.t_start_ns)
    streams = [sim._ground_truth_stream()] + [d.stream() for d in devices]
    for log_time, _order, topic, msg in heapq.merge(*streams, key=lambda e: (e[0], e[1])):
        yield Envelope(topic, msg, log_time)


def run_case(scene: Any, mode: str, seed: int, cameras: bool = False,
             duration_s: float | None = None) -> tuple[list[Any], list[dict[str, Any]]]:
    """Simulate ``mode`` in ``scene`` and run the modeling session over it (ground-truth head poses).

    Returns (the session's TimedOutputs, the ground-truth models of that mode).
    """
    from headrig.modeling import ModelingSession
    from headrig.pipeline import Pipeline
    from headrig.sim.groundtruth import models_for
    from headrig.sim.gt_poses import GroundTruthPoses
    from headrig.sim.simulation import Simulation

    sim = Simulation(scene, mode=mode, seed=seed, target=0, duration_s=duration_s)
    session = ModelingSession()
    pipeline = Pipeline([GroundTruthPoses(), session], lambda env: None)
    for env in sim_envelopes(sim, cameras):
        pipeline.push(env)
    pipeline.close()
    return session.outputs, models_for(sim.ground_truth(), mode)


def run_session(scene: Any, modes: list[str], seed: int) -> tuple[list[Any], dict[str, list[dict[str, Any]]]]:
    """Several modes one after another in one modeling session (e.g. room then door, so the door reports
    its wall and offset from the room model): each mode is its own simulated session, recorded on after
    the previous one (a later ``t0_ns``), all from the scene's start point (the same world frame).

    Returns (the session's TimedOutputs in order, ground-truth models per mode).
    """
    from headrig.modeling import ModelingSession
    from headrig.pipeline import Pipeline
    from headrig.sim.groundtruth import models_for
    from headrig.sim.gt_poses import GroundTruthPoses
    from headrig.sim.simulation import DEFAULT_T0_NS, Simulation

    session = ModelingSession()
    pipeline = Pipeline([GroundTruthPoses(), session], lambda env: None)
    truths: dict[str, list[dict[str, Any]]] = {}
    t0 = DEFAULT_T0_NS
    for mode in modes:
        sim = Simulation(scene, mode=mode, seed=seed, target=0, t0_ns=t0)
        for env in sim_envelopes(sim, cameras=False):
            pipeline.push(env)
        truths[mode] = models_for(sim.ground_truth(), mode)
        t0 = sim.t_end_ns + 10**9
    pipeline.close()
    return session.outputs, truths


def _pct(measured: float, truth: float) -> float:
    return 100.0 * (measured - truth) / truth


def compare(mode: str, result: dict[str, Any], truth: dict[str, Any]) -> dict[str, Any]:
    """Errors of one model against its ground truth (signed; mm and %)."""
    out: dict[str, Any] = {}
    if mode == "room":
        out["size_err_mm"] = [round(a - b, 1) for a, b in zip(result["size_mm"], truth["size_mm"])]
        out["size_err_pct"] = [round(_pct(a, b), 3) for a, b in zip(result["size_mm"], truth["size_mm"])]
    elif mode == "door":
        for key in ("width_mm", "height_mm"):
            if result.get(key) is not None:
                out[key.replace("_mm", "_err_mm")] = round(result[key] - truth[key], 1)
                out[key.replace("_mm", "_err_pct")] = round(_pct(result[key], truth[key]), 3)
        if result.get("offset_mm") is not None:
            out["offset_err_mm"] = round(result["offset_mm"] - truth["offset_mm"], 1)
        if result.get("knob_height_mm") is not None:
            out["knob_err_mm"] = round(result["knob_height_mm"] - truth["knob_height_mm"], 1)
        out["wall_right"] = result.get("wall") == truth["wall"]
        out["hinge_right"] = result.get("hinge") == truth["hinge"]
        out["swing_right"] = result.get("swing") == truth["swing"]
    elif mode == "table":
        out["size_err_mm"] = [round(a - b, 1) for a, b in zip(result["size_mm"], sorted(truth["size_mm"],
                                                                                         reverse=True))]
        out["size_err_pct"] = [round(_pct(a, b), 3) for a, b in zip(result["size_mm"],
                                                                     sorted(truth["size_mm"], reverse=True))]
        out["height_err_mm"] = round(result["height_mm"] - truth["height_mm"], 1)
        out["center_err_mm"] = round(float(np.hypot(*np.subtract(result["center_mm"], truth["center_mm"]))), 1)
        yaw = (result["yaw_deg"] - truth["yaw_deg"] + 90.0) % 180.0 - 90.0
        out["yaw_err_deg"] = round(yaw, 2)
    return out


def _summary(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    a = np.abs(np.asarray(values, float))
    return {"median": round(float(np.median(a)), 3), "max": round(float(a.max()), 3), "n": len(a)}


def summarise(mode: str, cases: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians/maxima of |error| over the cases that gave a model, and the targets' verdicts."""
    ok = [c for c in cases if c.get("ok")]
    times = [c["model_ms"] for c in cases if "model_ms" in c]
    out: dict[str, Any] = {"cases": len(cases), "modeled": len(ok), "model_ms": _summary(times)}
    if mode == "room":
        out["size_err_pct"] = _summary([v for c in ok for v in c["err"]["size_err_pct"]])
        out["size_err_mm"] = _summary([v for c in ok for v in c["err"]["size_err_mm"]])
        checks = {"room_size_pct": out["size_err_pct"]}
    elif mode == "door":
        for key in ("width_err_pct", "height_err_pct", "offset_err_mm", "knob_err_mm", "width_err_mm",
                    "height_err_mm"):
            out[key] = _summary([c["err"][key] for c in ok if key in c["err"]])
        for key in ("wall_right", "hinge_right", "swing_right"):
            out[key] = f"{sum(bool(c['err'][key]) for c in ok)}/{len(ok)}"
        checks = {"door_width_pct": out["width_err_pct"], "door_height_pct": out["height_err_pct"],
                  "door_offset_mm": out["offset_err_mm"], "knob_height_mm": out["knob_err_mm"]}
    else:
        out["size_err_pct"] = _summary([v for c in ok for v in c["err"]["size_err_pct"]])
        out["height_err_mm"] = _summary([c["err"]["height_err_mm"] for c in ok])
        out["center_err_mm"] = _summary([c["err"]["center_err_mm"] for c in ok])
        checks = {"table_size_pct": out["size_err_pct"], "table_height_mm": out["height_err_mm"]}
    checks["model_ms"] = out["model_ms"]
    out["targets_met"] = {k: (bool(v) and v["max"] <= TARGETS[k]) for k, v in checks.items()}
    return out


def bench_laser(scenes: list[str], seeds: list[int], modes: list[str], knob_cases: int) -> dict[str, Any]:
    table: dict[str, list[dict[str, Any]]] = {m: [] for m in modes}
    knobs_left = knob_cases
    for name in scenes:
        scene = load_named_scene(name)
        for seed in seeds:
            for mode in modes:
                # the knob (stereo rendering) on the first seed of each scene in turn
                cameras = mode == "door" and seed == seeds[0] and knobs_left > 0
                knobs_left -= cameras
                t0 = time.perf_counter()
                outputs, truths = run_case(scene, mode, seed, cameras=cameras)
                case: dict[str, Any] = {"scene": name, "seed": seed, "cameras": cameras,
                                        "sim_s": round(time.perf_counter() - t0, 1)}
                if not outputs or not truths:
                    case.update(ok=False, reason="no model output")
                else:
                    timed = outputs[0]
                    r = timed.output.result.to_json_dict()
                    case["model_ms"] = round(timed.seconds * 1000.0, 1)
                    case["ok"] = bool(r["ok"])
                    if r["ok"]:
                        case["err"] = compare(mode, r, truths[0])
                        if mode == "door" and r.get("missing"):
                            case["missing"] = r["missing"]
                    else:
                        case["reason"] = r.get("reason")
                table[mode].append(case)
    return {mode: {"summary": summarise(mode, cases), "cases": cases} for mode, cases in table.items()}


def run(argv: list[str]) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="headrig bench modelers", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=2, help="seeds per scene (default 2)")
    parser.add_argument("--generated", type=int, default=2, help="generated scenes of random size (default 2)")
    parser.add_argument("--scenes", default=",".join(FILE_SCENES),
                        help="comma-separated scene files from recordings/ (default: all three)")
    parser.add_argument("--knob-cases", type=int, default=2,
                        help="door sessions rendered with the stereo camera for the knob (default 2)")
    parser.add_argument("--modes", default=",".join(MODES), help="subset of room,door,table")
    parser.add_argument("--no-cloud", action="store_true", help="skip the cloud modelers' bench")
    parser.add_argument("--cloud-seeds", type=int, default=2, help="scenes per cloud mode (default 2)")
    args = parser.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    if set(modes) - set(MODES):
        parser.error(f"unknown mode(s) {', '.join(sorted(set(modes) - set(MODES)))}; choose from room, door, table")
    from headrig.benchmarks.modelers_cloud import _machine
    from headrig.benchmarks.modelers_cloud import run as run_cloud

    scenes = [s for s in args.scenes.split(",") if s] + [f"generated{i + 1}" for i in range(args.generated)]
    t0 = time.perf_counter()
    result: dict[str, Any] = {"machine": _machine(), "targets": TARGETS, "scenes": scenes,
                              "seeds": list(range(1, args.seeds + 1)), "poses": "simulator ground truth"}
    result["laser"] = bench_laser(scenes, result["seeds"], modes, args.knob_cases)
    result["laser_wall_s"] = round(time.perf_counter() - t0, 1)
    times = [c["model_ms"] for m in result["laser"].values() for c in m["cases"] if "model_ms" in c]
    result["laser_model_ms_median"] = round(statistics.median(times), 1) if times else None
    if not args.no_cloud:
        result["cloud"] = run_cloud(["--seeds", str(args.cloud_seeds)])
    return result
