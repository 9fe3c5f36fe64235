"""`headrig bench batch`: wall time to re-process 8 logs with 1 and with 2 Dask workers, and the speed-up.

The logs are simulated sessions (``recordings/small_office.toml``, different seeds), made once and cached
under ``~/.cache/headrig/bench-batch`` (keyed by headrig version, mode and seed). Each task is what
``headrig batch`` runs: a full replay with the modeler of the log's mode and, when the visual-odometry stage is
installed, the trajectory. Each cluster is started and its workers' imports warmed before the clock starts.
Target: ≥ 1.7× with 2 workers on the 2-core machine (it needs the machine to
itself: other load on the cores eats the second worker's share).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import headrig
from headrig import registry

REPO = Path(__file__).resolve().parents[2]


def _cache_dir(mode: str, seconds: float) -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "headrig" / "bench-batch"
    return base / f"{headrig.__version__}-{mode}-{seconds:g}s"


def make_logs(n: int, mode: str, seconds: float, scene: Path) -> list[Path]:
    from headrig.sim.simulation import Simulation

    d = _cache_dir(mode, seconds)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in range(n):
        path = d / f"{mode}_seed{seed}.mcap"
        if not path.exists():
            sim = Simulation.from_files(scene, mode=mode, seed=seed, resolution="qvga", duration_s=seconds)
            tmp = sim.write(path.with_suffix(".tmp.mcap"))
            tmp.rename(path)
        paths.append(path)
    return paths


def _replay_argv(mode: str) -> list[str]:
    argv: list[str] = []
    if mode in registry.names(registry.MODELERS):
        argv += ["--modeler", mode]
    import argparse as _ap

    from headrig.cli import replay as replay_cli

    probe = _ap.ArgumentParser()
    replay_cli.add_arguments(probe)
    if any("--trajectory" in a.option_strings for a in probe._actions):
        argv += ["--trajectory", "{out}/trajectory.tum"]
    return argv


def _warm_up() -> None:
    """Import what a task uses (replay, every modeler and stage) so the clock measures work, not imports."""
    import headrig.cli.replay
    import headrig.modeling  # noqa: F401

    for table in (registry.MODELERS, registry.REPLAY_STAGES):
        for name in registry.names(table):
            registry.lookup(table, name, "plugin")


def run(argv: list[str]) -> dict[str, Any]:
    import logging

    from dask.distributed import Client, LocalCluster

    from headrig.batch import LogJob, run_batch

    for name in ("distributed", "dask"):
        logging.getLogger(name).setLevel(logging.ERROR)

    p = argparse.ArgumentParser(prog="headrig bench batch")
    p.add_argument("--logs", type=int, default=8)
    p.add_argument("--mode", default="articulated", help="simulated mode of the logs (default articulated)")
    p.add_argument("--seconds", type=float, default=6.0, help="length of each simulated log")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--scene", default=str(REPO / "recordings" / "small_office.toml"))
    args = p.parse_args(argv)
    logs = make_logs(args.logs, args.mode, args.seconds, Path(args.scene))
    jobs = [LogJob(path.stem, (str(path),)) for path in logs]
    replay_argv = _replay_argv(args.mode)
    walls: dict[int, list[float]] = {1: [], 2: []}
    statuses: dict[str, int] = {}
    for _ in range(args.repeats):
        for workers in (1, 2):
            out = Path(tempfile.mkdtemp(prefix="headrig-bench-batch-"))
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=40)
            client = Client(cluster)
            try:
                client.run(_warm_up)  # worker start-up and imports are not the batch's work
                t0 = time.perf_counter()
                results = run_batch(jobs, replay_argv, out, force=True, client=client)
                walls[workers].append(time.perf_counter() - t0)
                for r in results:
                    statuses[r["status"]] = statuses.get(r["status"], 0) + 1
            finally:
                client.close()
                cluster.close()
                shutil.rmtree(out, ignore_errors=True)
    w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
    return {
        "case": f"{args.logs}_logs_{args.mode}_{args.seconds:g}s_qvga",
        "replay_argv": replay_argv,
        "machine_cores": os.cpu_count(),
        "workers_1": {"wall_s": round(w1, 2)},
        "workers_2": {"wall_s": round(w2, 2)},
        "speedup": round(w1 / w2, 3),
        "task_statuses": statuses,
    }
