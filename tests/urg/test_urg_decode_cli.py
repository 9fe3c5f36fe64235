"""``headrig decode urg`` on raw captures and on recordings, and ``headrig bench urg``."""

from __future__ import annotations

import json
import time

import numpy as np

from headrig.bus import Bus
from headrig.config import DeviceConfig
from headrig.drivers.urg.driver import UrgDevice
from headrig.drivers.urg.protocol import values_from_ranges
from headrig.drivers.urg.twin import TwinFaults, UrgTwin, register_twin, unregister_twin
from headrig.recorder import write_log

REQUIRED = {"echo", "status", "valid", "error", "timestamp_ms", "first_step", "last_step", "cluster", "ranges_mm",
            "checksum_errors"}


def records(out: str) -> list[dict]:
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def test_json_for_identity_replies(cli, fixtures):
    res = cli("decode", "urg", fixtures / "wiki_urg04lx_fw3.1.00_VV_reply.bin", "--json")
    assert res.code == 0, res
    (rec,) = records(res.out)
    assert set(rec) >= REQUIRED
    assert rec["echo"] == "VV" and rec["status"] == "00" and rec["valid"] and rec["error"] is None
    assert rec["fields"]["SERI"] == "H0614967" and rec["ranges_mm"] is None and rec["first_step"] is None


def test_json_for_scans_matches_expected(cli, scip_dir):
    for path in sorted(scip_dir.rglob("*.bin")):
        res = cli("decode", "urg", path, "--json")
        assert res.code == 0, res
        recs = records(res.out)
        assert recs and all(set(r) >= REQUIRED for r in recs)
        expected_path = path.with_suffix(".expected.json")
        if not expected_path.exists():
            continue
        expected = json.loads(expected_path.read_text())
        rec = [r for r in recs if r["echo"] == expected["echo"] and r["status"] == expected["status"]][-1]
        assert (rec["first_step"], rec["last_step"], rec["cluster"]) == (
            expected["first_step"], expected["last_step"], expected["cluster"])
        assert rec["checksum_errors"] == len(expected["data_lines_with_bad_checksum"])
        if rec["valid"]:
            assert rec["ranges_mm"] == expected["ranges_mm"] and rec["error"] is None
            assert rec["timestamp_ms"] == expected["timestamp_ms"]
        else:
            assert (rec["ranges_mm"] is None and isinstance(rec["error"], str) and rec["error"].endswith(")")) or \
                "timestamp" in rec["error"]
            assert path.stem.split("_")[0] in ("E", "G")


def test_human_output_and_errors(cli, scip_dir, tmp_path):
    (path,) = scip_dir.rglob("E_*.bin")
    res = cli("decode", "urg", path)
    assert res.code == 0
    assert "INVALID" in res.out and "5 of 27 data lines fail their check character" in res.out
    assert "2 replies (1 valid, 1 invalid)" in res.out
    missing = cli("decode", "urg", tmp_path / "nope.bin")
    assert missing.code == 1 and "cannot read" in missing.err and len(missing.err.strip().splitlines()) == 1
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\xff" * 100)
    res = cli("decode", "urg", junk)
    assert res.code == 0 and "0 replies" in res.out and "200 junk bytes" in res.out


def test_decodes_the_raw_topic_of_a_recording(cli, tmp_path):
    """Record a twin session with the real driver, then decode /raw/<device> from the MCAP: the replies
    are the scans that were published, and the damaged ones are reported as invalid."""
    twin = UrgTwin(serial="H0000123", fast=True, faults=TwinFaults(bad_checksum_rate=0.1, seed=3), seed=6)
    url = register_twin("record-me", twin)
    try:
        bus = Bus()
        sub = bus.subscribe("rec", None, maxsize=100000)
        dev = UrgDevice(DeviceConfig("laser_horizontal", "urg", url, "laser_horizontal",
                                     options={"time_sync_exchanges": 3}), bus)
        dev.start()
        deadline = time.monotonic() + 10
        while dev.counters["scans"] < 40 and time.monotonic() < deadline:
            time.sleep(0.01)
        dev.stop()
    finally:
        unregister_twin("record-me")
    envelopes = []
    while (env := sub.get(0)) is not None:
        envelopes.append(env)
    envelopes.sort(key=lambda e: e.log_time_ns)
    path = write_log(tmp_path / "urg.mcap", envelopes)
    res = cli("decode", "urg", path, "--json")
    assert res.code == 0, res
    recs = records(res.out)
    assert {r["source"] for r in recs} == {"/raw/laser_horizontal"}
    assert [r["echo"] for r in recs[:3]] == ["QT", "SCIP2.0", "QT"]
    scans = [r for r in recs if r["status"] == "99"]
    valid = [r for r in scans if r["valid"]]
    published = [e.message for e in envelopes if e.topic == "/laser/horizontal/scan"]
    assert len(valid) >= len(published) >= 40
    by_ts = {r["timestamp_ms"]: r["ranges_mm"] for r in valid}
    for scan in published:
        assert by_ts[scan.device_time_ms] == values_from_ranges(scan.ranges_mm, scan.error_codes).tolist()
    assert sum(1 for r in scans if not r["valid"]) == dev.errors["checksum"]
    one = cli("decode", "urg", path, "--topic", "/raw/laser_horizontal")
    assert one.code == 0 and "/raw/laser_horizontal:" in one.out
    bad = cli("decode", "urg", path, "--topic", "/raw/nothing")
    assert bad.code == 1 and "no topic" in bad.err


def test_bench_prints_json_last(cli):
    res = cli("bench", "urg", "--json", "--scans", "60", "--repeats", "1", "--no-clock")
    assert res.code == 0, res
    result = json.loads(res.out.strip().splitlines()[-1])
    assert result["decode"]["scans_per_s"] > 0 and result["decode"]["ranges_per_scan"] == 682
    assert {"decode_to_laserscan", "decode_bytewise", "encode", "machine"} <= set(result)
    assert np.isfinite(result["encode"]["scans_per_s"])
