"""Batch re-processing of a recording archive on Dask (a LocalCluster, or any dask.distributed scheduler).

One task per log: the parts of a split recording (``PREFIX_SESSION_000.mcap``, ``_001`` …) stay together, in
order, in one task. Each task is a plain ``headrig replay`` of the log with the requested consumers, writing
what ``headrig replay --out`` writes into ``RESULTS/<log name>/`` plus ``result.json``; the client gathers a
table (``results.jsonl`` and ``results.csv``). A log that fails — cut off, no usable data, an exception — is
reported with its reason and the others go on. A re-run skips logs whose ``result.json`` matches the log's
content hash, the headrig version and the arguments (failed logs are retried), unless ``force``.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import os
import re
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import headrig
from headrig.errors import ConfigError, HeadrigError

PART_RE = re.compile(r"^(?P<stem>.+)_(?P<part>\d{3})\.mcap$")


@dataclass(frozen=True)
class LogJob:
    """One task: a log name and its files in recording order."""

    name: str
    paths: tuple[str, ...]


def find_logs(spec: str | Path) -> list[LogJob]:
    """A directory (searched recursively) or a glob → one job per recording, split parts grouped."""
    text = str(spec)
    if Path(text).is_dir():
        files = sorted(str(p) for p in Path(text).rglob("*.mcap"))
    else:
        files = sorted(glob.glob(text, recursive=True))
        if not files and Path(text).is_file():
            files = [text]
    if not files:
        raise ConfigError(f"no logs found at {text!r} (expected a directory of .mcap files or a glob)")
    groups: dict[tuple[str, str], list[tuple[int, str]]] = {}
    for f in files:
        p = Path(f)
        m = PART_RE.match(p.name)
        key = (str(p.parent), m.group("stem")) if m else (str(p.parent), p.name)
        groups.setdefault(key, []).append((int(m.group("part")) if m else 0, f))
    jobs = []
    used: set[str] = set()
    for (parent, stem), parts in sorted(groups.items()):
        name = stem[:-5] if stem.endswith(".mcap") else stem
        unique = name
        k = 1
        while unique in used:  # same stem in two folders
            k += 1
            unique = f"{name}-{k}"
        used.add(unique)
        jobs.append(LogJob(unique, tuple(f for _, f in sorted(parts))))
        del parent
    return jobs


def content_hash(paths: Iterable[str]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(Path(path).name.encode())
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _key_figures(model: dict[str, Any]) -> dict[str, Any]:
    skip = {"mode", "ok", "reason", "stamp_ns", "files", "model_time_s"}
    return {k: v for k, v in model.items() if k not in skip and not isinstance(v, dict)}


def process_log(job: LogJob, replay_argv: list[str], results_dir: str, force: bool = False) -> dict[str, Any]:
    """Run one log (a Dask task). Never raises: failures come back as ``status = "failed"`` with a reason."""
    t0 = time.perf_counter()
    out_dir = Path(results_dir) / job.name
    result: dict[str, Any] = {"log": job.name, "files": list(job.paths), "version": headrig.__version__,
                              "status": "failed", "reason": "", "models": [], "warnings": []}
    try:
        digest = content_hash(job.paths)
        result["hash"] = digest
        previous = out_dir / "result.json"
        if not force and previous.exists():
            try:
                old = json.loads(previous.read_text())
            except json.JSONDecodeError:
                old = {}
            # failed logs are always retried: the failure may have been the worker's, not the log's
            if old.get("hash") == digest and old.get("version") == headrig.__version__ and \
                    old.get("argv") == replay_argv and old.get("status") != "failed":
                old["skipped"] = True
                return old
        import argparse

        from headrig.cli import replay as replay_cli

        parser = argparse.ArgumentParser(prog="headrig replay")
        replay_cli.add_arguments(parser)
        argv = [a.replace("{out}", str(out_dir)) for a in replay_argv]
        out_dir.mkdir(parents=True, exist_ok=True)
        try:
            args = parser.parse_args([*job.paths, *argv, "--out", str(out_dir), "--no-progress"])
        except SystemExit as exc:
            raise ConfigError(f"replay arguments {argv} are not valid for this headrig") from exc
        session, stats = replay_cli.run_replay(args)
        models = []
        for timed in session.outputs:
            obj = timed.output.result.to_json_dict()
            obj["model_time_s"] = round(timed.seconds, 6)
            obj["files"] = timed.files
            models.append(obj)
        result["models"] = models
        result["messages"] = stats.published
        result["log_duration_s"] = round(stats.log_duration_s, 3)
        result["warnings"] = list(stats.warnings) + [f"undecodable on {k}: {v}" for k, v in
                                                     stats.decode_errors.items()]
        if stats.published == 0:
            result["reason"] = "no usable data: the log holds no message headrig can decode"
        elif stats.truncated:
            result["status"] = "partial"
            result["reason"] = "log is cut off: processed up to the cut (`headrig salvage` repairs it)"
        else:
            result["status"] = "ok"
    except HeadrigError as exc:
        result["reason"] = str(exc)
    except Exception as exc:  # a bug must not take the whole batch down; keep the traceback for the report
        result["reason"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc()
    result["time_s"] = round(time.perf_counter() - t0, 3)
    result["argv"] = replay_argv
    result["skipped"] = False
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "result.json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    return result


def write_tables(results: list[dict[str, Any]], results_dir: str | Path) -> tuple[Path, Path]:
    """``results.jsonl`` (one object per log) and ``results.csv`` (one row per model, or per log without one)."""
    d = Path(results_dir)
    d.mkdir(parents=True, exist_ok=True)
    jsonl = d / "results.jsonl"
    with open(jsonl, "w") as fh:
        for r in results:
            fh.write(json.dumps({k: v for k, v in r.items() if k != "traceback"}, sort_keys=True) + "\n")
    csv_path = d / "results.csv"
    with open(csv_path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["log", "mode", "model_ok", "key_figures", "time_s", "status", "reason"])
        for r in results:
            status = "skipped (up to date)" if r.get("skipped") else r["status"]
            if not r.get("models"):
                writer.writerow([r["log"], "", "", "", r.get("time_s", ""), status, r.get("reason", "")])
            for model in r.get("models", []):
                writer.writerow([r["log"], model.get("mode", ""), model.get("ok", ""),
                                 json.dumps(_key_figures(model), sort_keys=True), model.get("model_time_s", ""),
                                 status, model.get("reason", "") or r.get("reason", "")])
    return jsonl, csv_path


def run_batch(
    jobs: list[LogJob],
    replay_argv: list[str],
    results_dir: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
    on_dashboard: Callable[[str], None] | None = None,
    client: Any = None,
) -> list[dict[str, Any]]:
    """Run ``jobs`` on Dask; returns the per-log results in job order (and writes the tables).

    ``client``: an existing ``dask.distributed.Client`` to use (it is left open); otherwise one is made for
    ``scheduler`` or for a new LocalCluster of ``workers`` processes, and closed at the end.
    """
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ConfigError("headrig batch needs Dask: pip install 'headrig[batch]'") from exc
    import logging

    if logging.getLogger().getEffectiveLevel() > logging.INFO:
        for name in ("distributed", "dask"):
            logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    own_client = client is None
    if client is None and scheduler:
        client = Client(scheduler)
    elif client is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=40)
        client = Client(cluster)
    try:
        if on_dashboard is not None and client.dashboard_link:
            on_dashboard(client.dashboard_link)
        futures = {client.submit(process_log, job, list(replay_argv), str(results_dir), force,
                                 key=f"headrig-{job.name}-{i}", pure=False): i for i, job in enumerate(jobs)}
        results: list[dict[str, Any] | None] = [None] * len(jobs)
        for done, future in enumerate(as_completed(futures), start=1):
            i = futures[future]
            try:
                results[i] = future.result()
            except Exception as exc:  # the worker process itself died (e.g. out of memory)
                results[i] = {"log": jobs[i].name, "files": list(jobs[i].paths), "status": "failed",
                              "reason": f"task failed on its worker: {type(exc).__name__}: {exc}", "models": []}
            if progress is not None:
                progress(done, len(jobs))
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    final = [r for r in results if r is not None]
    write_tables(final, results_dir)
    return final
