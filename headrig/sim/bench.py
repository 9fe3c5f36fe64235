"""``headrig bench sim``: how fast the whole simulated rig runs, per stereo resolution.

For each resolution the office scene is simulated for ``--seconds`` of session time (a ``walk``, so the
cameras see the whole room) and every message of the recording is produced — stereo pairs, both URG scans,
IMU, remote, ground truth — and, unless ``--no-write``, encoded and written to an MCAP file. Reported:
``realtime_factor`` (session seconds per wall second), ``realtime_factor_cpu`` (per CPU second of this
process: what one core does when the machine is shared), medians over ``--repeats``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any


def run(argv: list[str]) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="headrig bench sim")
    p.add_argument("--seconds", type=float, default=4.0, help="session seconds per run (default 4)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--resolutions", nargs="+", default=["qvga", "vga"])
    p.add_argument("--mode", default="walk")
    p.add_argument("--scene", default=None, help="scene file (default: recordings/office.toml)")
    p.add_argument("--no-write", action="store_true", help="generate the messages only, write no MCAP")
    args = p.parse_args(argv)
    from headrig.sim.demo import default_scene_path
    from headrig.sim.scene import load_scene
    from headrig.sim.simulation import Simulation
    from headrig.sim.world import World

    scene = load_scene(args.scene or default_scene_path())
    world = World(scene)
    out: dict[str, Any] = {"scene": scene.name, "mode": args.mode, "session_s": args.seconds,
                           "writes_mcap": not args.no_write}
    for res in args.resolutions:
        walls, cpus, msgs = [], [], 0
        for rep in range(args.repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            sim = Simulation(scene, args.mode, resolution=res, duration_s=args.seconds, seed=rep, world=world)
            if args.no_write:
                msgs = sum(1 for _ in sim.envelopes())
            else:
                with tempfile.TemporaryDirectory() as tmp:
                    sim.write(Path(tmp) / "bench.mcap")
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
        wall, cpu = statistics.median(walls), statistics.median(cpus)
        out[res] = {"realtime_factor": round(args.seconds / wall, 3), "realtime_factor_cpu": round(args.seconds / cpu, 3),
                    "wall_s": round(wall, 3), "cpu_s": round(cpu, 3)}
        if msgs:
            out[res]["messages"] = msgs
    return out
