"""``headrig bench sim``: how fast the whole simulated rig runs, per stereo resolution, on one core.

For each resolution and each benchmarked mode (default: walk, door, box — walking through the room, an
interaction with a visible hand and arm, a hand-held object close to the cameras) the office scene's
session is scripted in full and ``--seconds`` of it are recorded from the middle of the mode's segment:
every device through its twin's bytes and the real decoders (both URGs, the IMU, the remote, stereo pairs,
camera_info), ground truth, and, unless ``--no-write``, the MCAP file. OpenCV is held to one thread.

Reported per resolution: ``realtime_factor`` (session seconds per wall second), ``realtime_factor_cpu`` (per
CPU second of this process: what one core does when the machine is shared), both over all modes together,
medians over ``--repeats``; and per mode its own ``realtime_factor_cpu``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

DEFAULT_MODES = ("walk", "door", "box")


def _window(sim: Any, mode: str, seconds: float) -> float:
    """Where a ``seconds`` window centred on the mode's first segment starts."""
    seg = next((s for s in sim.session.segments if s.mode == mode), None)
    if seg is None:
        return 0.0
    mid = (seg.start_s + seg.end_s) / 2
    return max(0.0, min(mid - seconds / 2, sim.duration_s - seconds - 0.01))


def run(argv: list[str]) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="headrig bench sim")
    p.add_argument("--seconds", type=float, default=4.0, help="session seconds recorded per mode (default 4)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--resolutions", nargs="+", default=["qvga", "vga"])
    p.add_argument("--modes", nargs="+", default=list(DEFAULT_MODES))
    p.add_argument("--scene", default=None, help="scene file (default: recordings/office.toml)")
    p.add_argument("--no-write", action="store_true", help="generate the messages only, write no MCAP")
    p.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1: one core)")
    args = p.parse_args(argv)
    import cv2

    threads_before = cv2.getNumThreads()
    cv2.setNumThreads(args.threads)
    try:
        return _bench(args)
    finally:
        cv2.setNumThreads(threads_before)


def _bench(args: argparse.Namespace) -> dict[str, Any]:
    from headrig.sim.demo import default_scene_path
    from headrig.sim.scene import load_scene
    from headrig.sim.simulation import Simulation
    from headrig.sim.world import World

    scene = load_scene(args.scene or default_scene_path())
    world = World(scene)
    out: dict[str, Any] = {"scene": scene.name, "modes": args.modes, "session_s_per_mode": args.seconds,
                           "writes_mcap": not args.no_write, "opencv_threads": args.threads}
    for res in args.resolutions:
        walls, cpus, msgs = [], [], 0
        per_mode: dict[str, list[float]] = {m: [] for m in args.modes}
        for rep in range(args.repeats):
            wall_total = cpu_total = 0.0
            for mode in args.modes:
                probe = Simulation(scene, mode, resolution=res, seed=rep, world=world)
                start = _window(probe, mode, args.seconds)
                w0, c0 = time.perf_counter(), time.process_time()
                sim = Simulation(scene, mode, resolution=res, seed=rep, world=world, start_s=start,
                                 duration_s=start + args.seconds)
                if args.no_write:
                    msgs = sum(1 for _ in sim.envelopes())
                else:
                    with tempfile.TemporaryDirectory() as tmp:
                        sim.write(Path(tmp) / "bench.mcap")
                wall = time.perf_counter() - w0
                cpu = time.process_time() - c0
                wall_total += wall
                cpu_total += cpu
                per_mode[mode].append(args.seconds / cpu)
            walls.append(wall_total)
            cpus.append(cpu_total)
        session = args.seconds * len(args.modes)
        wall, cpu = statistics.median(walls), statistics.median(cpus)
        out[res] = {"realtime_factor": round(session / wall, 3), "realtime_factor_cpu": round(session / cpu, 3),
                    "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
                    "per_mode_realtime_factor_cpu": {m: round(statistics.median(v), 3) for m, v in per_mode.items()}}
        if msgs:
            out[res]["messages"] = msgs
    return out
