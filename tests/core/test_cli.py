"""The CLI: one-line errors with exit 1, usage errors exit 2, info/salvage/replay on real files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from headrig import messages as m
from headrig.bus import Envelope
from headrig.recorder import McapLogWriter, write_log

T0 = 1_765_000_000_000_000_000


def _log(path: Path, n: int = 500) -> Path:
    envs = []
    for i in range(n):
        t = T0 + i * 8_000_000
        envs.append(Envelope("/imu/data", m.ImuSample(t, "imu", (0, 0, 9.8), (0, 0, 0), seq=i), t))
        if i % 12 == 0:
            envs.append(Envelope("/laser/horizontal/scan", m.LaserScan(
                t, "laser_horizontal", -1, 0.01, np.full(10, 1000.0, np.float32), 20, 5600), t))
    return write_log(path, envs, metadata={"recording": {"rig": "x"}})


def test_info_json(tmp_path: Path, cli) -> None:
    path = _log(tmp_path / "a.mcap")
    res = cli("info", path, "--json")
    assert res.code == 0, res
    info = json.loads(res.out)
    chans = {c["topic"]: c for c in info["channels"]}
    assert chans["/imu/data"]["messages"] == 500 and chans["/imu/data"]["type"] == "sensor_msgs/msg/Imu"
    assert abs(chans["/imu/data"]["rate_hz"] - 125) < 1
    assert abs(info["duration_s"] - 499 * 0.008) < 1e-6 and info["metadata"]["recording"]["rig"] == "x"
    assert info["truncated"] is False


def test_info_of_a_cut_off_file_says_so(tmp_path: Path, cli) -> None:
    data = _log(tmp_path / "a.mcap", 3000).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    res = cli("info", cut)
    assert res.code == 0 and "CUT OFF" in res.out
    res = cli("info", cut, "--json")
    assert json.loads(res.out)["truncated"] is True


def test_salvage_exit_codes(tmp_path: Path, cli) -> None:
    path = _log(tmp_path / "a.mcap", 3000)
    assert cli("salvage", path, "-o", tmp_path / "whole.mcap").code == 0
    cut = tmp_path / "b.mcap.active"
    cut.write_bytes(path.read_bytes()[:40_000])
    res = cli("salvage", cut, "--json")
    assert res.code == 3
    report = json.loads(res.out)
    assert report["output"].endswith("b.mcap") and report["messages"] > 0 and not report["complete"]


def test_errors_are_one_line_exit_1(tmp_path: Path, cli) -> None:
    notmcap = tmp_path / "x.mcap"
    notmcap.write_text("not a recording")
    for args in (("info", notmcap), ("replay", notmcap), ("salvage", notmcap), ("info", tmp_path / "nope.mcap"),
                 ("run", "--config", tmp_path / "missing.toml")):
        res = cli(*args)
        assert res.code == 1, (args, res)
        assert res.err.startswith("headrig: error: ") and res.err.count("\n") == 1, res.err
        assert "Traceback" not in res.err


def test_usage_errors_exit_2(cli) -> None:
    assert cli("frobnicate").code == 2
    assert cli("info").code == 2
    assert cli("replay", "x.mcap", "--speed", "fast").code == 2


def test_replay_with_unknown_modeler_is_a_clear_error(tmp_path: Path, cli) -> None:
    res = cli("replay", _log(tmp_path / "a.mcap"), "--modeler", "teapot")
    assert res.code == 1 and "unknown modeler 'teapot'" in res.err


def test_replay_record_writes_a_new_recording(tmp_path: Path, cli) -> None:
    src = _log(tmp_path / "a.mcap")
    res = cli("replay", src, "--record", tmp_path / "again.mcap", "--no-progress")
    assert res.code == 0, res
    assert "replayed" in res.out
    res = cli("info", tmp_path / "again.mcap", "--json")
    assert {c["topic"] for c in json.loads(res.out)["channels"]} == {"/imu/data", "/laser/horizontal/scan"}


def test_cut_off_active_file_replays_with_warning(tmp_path: Path, cli) -> None:
    w = McapLogWriter(tmp_path / "live.mcap", fsync=False)
    for i in range(2000):
        t = T0 + i * 8_000_000
        w.write(Envelope("/imu/data", m.ImuSample(t, "imu", (0, 0, 9.8), (0, 0, 0), seq=i), t))
        if i % 200 == 0:
            w.flush()
    w.abandon()
    res = cli("replay", tmp_path / "live.mcap.active", "--no-progress")
    assert res.code == 0 and "cut off" in res.out and "cut off" in res.err
