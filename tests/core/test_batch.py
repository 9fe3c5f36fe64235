"""headrig batch on a LocalCluster with 2 workers: good logs match a plain replay, bad logs are reported."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from headrig import messages as m
from headrig.batch import find_logs, process_log
from headrig.bus import Envelope
from headrig.recorder import McapLogWriter, write_log

pytest.importorskip("dask.distributed", reason="Dask (headrig[batch]) is not installed")

T0 = 1_765_000_000_000_000_000


def _log(path: Path, n: int, seed: int, flush_every: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    envs = []
    for i in range(n):
        t = T0 + i * 8_000_000
        envs.append(Envelope("/imu/data", m.ImuSample(t, "imu", tuple(rng.normal(0, 0.1, 3) + np.array([0, 0, 9.8])),
                                                       (0.0, 0.0, 0.0), seq=i), t))
        if i % 12 == 0:
            envs.append(Envelope("/laser/horizontal/scan", m.LaserScan(
                t, "laser_horizontal", -2.0, 0.006, rng.uniform(500, 4000, 682).astype(np.float32), 20, 5600), t))
    if not flush_every:
        return write_log(path, envs)
    writer = McapLogWriter(path, use_active_suffix=False, fsync=False)
    for i, env in enumerate(envs):
        writer.write(env)
        if i % flush_every == 0:
            writer.flush()  # as the recorder does every second
    return writer.close()


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    d = tmp_path / "archive"
    d.mkdir()
    _log(d / "alpha.mcap", 400, 1)
    _log(d / "beta.mcap", 300, 2)
    # a split recording: two parts, one task
    _log(d / "headrig_20261212-100000_000.mcap", 200, 3)
    _log(d / "headrig_20261212-100000_001.mcap", 200, 4)
    full = _log(tmp_path / "gamma.mcap", 3000, 5, flush_every=250).read_bytes()
    (d / "gamma_cut.mcap").write_bytes(full[: len(full) // 2])
    (d / "notes.mcap").write_text("this is not a recording")
    return d


def test_logs_are_grouped_into_recordings(archive: Path) -> None:
    jobs = {j.name: j for j in find_logs(archive)}
    assert set(jobs) == {"alpha", "beta", "headrig_20261212-100000", "gamma_cut", "notes"}
    assert [Path(p).name for p in jobs["headrig_20261212-100000"].paths] == [
        "headrig_20261212-100000_000.mcap", "headrig_20261212-100000_001.mcap"]


def test_batch_on_two_workers_matches_plain_replay_and_reports_bad_logs(archive: Path, tmp_path: Path, cli) -> None:
    out = tmp_path / "results"
    res = cli("batch", archive, "-o", out, "--workers", "2", "--json")
    assert res.code == 1 and "1 of 5 logs failed" in res.err  # notes.mcap
    results = {r["log"]: r for r in map(json.loads, res.out.splitlines())}
    assert results["alpha"]["status"] == "ok" and results["beta"]["status"] == "ok"
    assert results["headrig_20261212-100000"]["messages"] == 2 * (200 + 17)
    assert results["gamma_cut"]["status"] == "partial" and "cut off" in results["gamma_cut"]["reason"]
    assert results["notes"]["status"] == "failed" and "not an MCAP" in results["notes"]["reason"]
    # each good log's results equal a plain `headrig replay` of it
    for name in ("alpha", "beta"):
        plain = cli("replay", archive / f"{name}.mcap", "--json", "--no-progress")
        assert plain.code == 0
        plain_models = [json.loads(line) for line in plain.out.splitlines()]
        got = [{k: v for k, v in mdl.items() if k not in ("files", "model_time_s")} for mdl in results[name]["models"]]
        assert got == [{k: v for k, v in mdl.items() if k != "model_time_s"} for mdl in plain_models]
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["log"] for r in rows} == set(results)
    table = [json.loads(line)["log"] for line in (out / "results.jsonl").read_text().splitlines()]
    assert table == list(results)
    # a re-run skips what is up to date; --force re-runs
    again = cli("batch", archive, "-o", out, "--workers", "2", "--json")
    skipped = {r["log"]: r.get("skipped") for r in map(json.loads, again.out.splitlines())}
    assert skipped["alpha"] and skipped["beta"] and not skipped["notes"]


def test_changed_log_is_reprocessed(tmp_path: Path) -> None:
    log = _log(tmp_path / "a.mcap", 100, 1)
    (job,) = find_logs(log)
    first = process_log(job, [], str(tmp_path / "r"))
    assert process_log(job, [], str(tmp_path / "r"))["skipped"] is True
    _log(log, 120, 1)
    second = process_log(job, [], str(tmp_path / "r"))
    assert second["skipped"] is False and second["hash"] != first["hash"]
