"""Real SCIP byte streams: every capture decodes to its independently decoded ``.expected.json``; decoding is
the same whole, split at every offset, one byte at a time and behind random junk."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from headrig.drivers.urg.protocol import (
    Reply,
    ScanRequest,
    StreamDecoder,
    decode_stream,
    decode_unchecked_values,
    encode_scan_reply,
)


def shared_files(scip_dir: Path) -> list[Path]:
    return sorted(scip_dir.rglob("*.bin"))


def signature(replies: list[Reply]) -> list[tuple]:
    return [(r.raw, r.valid, r.error, r.status, r.timestamp_ms,
             None if r.values is None else tuple(r.values.tolist()), r.terminated) for r in replies]


def scan_reply(replies: list[Reply], echo: str) -> Reply:
    matches = [r for r in replies if r.echo.text == echo and r.status in ("00", "99") and r.scan]
    assert matches, f"no scan reply with echo {echo!r}"
    return matches[-1]


def test_every_shared_capture_matches_its_expected_json(scip_dir):
    files = shared_files(scip_dir)
    assert len(files) == 13
    checked = 0
    for path in files:
        replies, counters = decode_stream(path.read_bytes())
        assert replies, path.name
        assert counters.junk_bytes == 0, path.name
        expected_path = path.with_suffix(".expected.json")
        if not expected_path.exists():
            assert all(r.valid for r in replies), (path.name, [r.error for r in replies])
            continue
        expected = json.loads(expected_path.read_text())
        reply = scan_reply(replies, expected["echo"])
        assert reply.status == expected["status"]
        assert reply.scan.width == expected["encoding_chars"]
        assert (reply.scan.first_step, reply.scan.last_step, reply.scan.effective_cluster) == (
            expected["first_step"], expected["last_step"], expected["cluster"])
        assert reply.scan.n_values == expected["expected_values"]
        broken = bool(expected["data_lines_with_bad_checksum"]) or not expected["timestamp_checksum_ok"]
        if broken:
            assert not reply.valid and reply.values is None
            assert reply.error and reply.error.startswith(f"URG reply to {expected['echo']!r}")
            assert list(reply.bad_data_lines) == expected["data_lines_with_bad_checksum"]
            if not expected["timestamp_checksum_ok"]:
                assert "timestamp line" in reply.error
                assert reply.timestamp_ms is None
            else:
                assert "fail their check character" in reply.error
                assert reply.checksum_errors == len(expected["data_lines_with_bad_checksum"])
                assert reply.timestamp_ms == expected["timestamp_ms"]
            # the payload itself is still what the independent decoder read (forensics only)
            assert decode_unchecked_values(reply).tolist() == expected["ranges_mm"]
        else:
            assert reply.valid, reply.error
            assert reply.timestamp_ms == expected["timestamp_ms"]
            assert reply.values.tolist() == expected["ranges_mm"]
            assert int((reply.values < 20).sum()) == expected["n_error_codes_lt20"]
        assert reply.terminated == ("noterm" not in path.name)
        checked += 1
    assert checked == 7


def test_statuses_of_the_short_captures(scip_dir):
    def one(name: str) -> Reply:
        (path,) = scip_dir.rglob(name)
        replies, _ = decode_stream(path.read_bytes())
        assert len(replies) == 1
        return replies[0]

    bm = one("frmg5_urg04lx_ug01_BM_reply_status02_already_on.bin")
    assert bm.valid and bm.status == "02" and "already on" in bm.error
    again = one("A_urg04lx_ug01_SCIP2.0_reply_when_already_in_2.0.bin")
    assert again.command == "SCIP2.0" and again.status == "0E" and "already in SCIP 2.0" in again.error
    vv = one("frmg5_urg04lx_ug01_fw3.4.03_VV_reply.bin")
    assert vv.fields["SERI"] == "H1510998" and vv.fields["PROT"] == "SCIP 2.0"


def test_encoder_reproduces_real_captures_byte_for_byte(scip_dir):
    """Re-encoding what the decoder read gives back the sensor's exact bytes."""
    for name in ("A_urg04lx_ug01_H1620274_GD0044072501.bin", "B_urg04lx_GD0044072501.bin",
                 "C_urg04lx_GD0044072501.bin", "D_urg04lx_MS0044072501003_2char.bin"):
        (path,) = scip_dir.rglob(name)
        raw = path.read_bytes()
        (reply,) = decode_stream(raw)[0]
        scan = reply.scan
        assert isinstance(scan, ScanRequest)
        remaining = scan.count if scan.streaming else None
        assert encode_scan_reply(scan, reply.timestamp_ms, reply.values, reply.status, remaining) == raw


def test_licence_clear_fixtures(fixtures):
    """The copies in tests/data/urg work without ../shared (a fresh clone)."""
    names = sorted(p.name for p in fixtures.glob("*.bin"))
    assert names == ["wiki_urg04lx_II_reply.bin", "wiki_urg04lx_PP_reply.bin",
                     "wiki_urg04lx_fw3.1.00_VV_reply.bin"]
    stream = b"".join((fixtures / n).read_bytes() for n in names)
    replies, counters = decode_stream(stream)
    assert [r.command for r in replies] == ["II", "PP", "VV"] and all(r.ok for r in replies)
    assert replies[0].fields["TIME"] == "081615" and replies[2].fields["SERI"] == "H0614967"
    assert counters.as_dict()["invalid"] == 0


def corpus_stream(scip_dir: Path) -> bytes:
    # terminated captures only, so every reply boundary is in the stream itself
    parts = [p.read_bytes() for p in shared_files(scip_dir) if "noterm" not in p.name]
    return b"".join(parts)


def test_split_at_every_offset_gives_the_same_replies(scip_dir):
    stream = corpus_stream(scip_dir)
    whole, _ = decode_stream(stream)
    expected = signature(whole)
    assert len(whole) == 10
    for path in shared_files(scip_dir):
        raw = path.read_bytes()
        ref = signature(decode_stream(raw)[0])
        for cut in range(1, len(raw)):
            dec = StreamDecoder()
            got = dec.feed(raw[:cut]) + dec.feed(raw[cut:]) + dec.flush()
            assert signature(got) == ref, (path.name, cut)
    assert signature(decode_stream(stream, chunk_size=1)[0]) == expected
    assert signature(decode_stream(stream, chunk_size=7)[0]) == expected
    assert signature(decode_stream(stream, chunk_size=64)[0]) == expected


@pytest.mark.parametrize("seed", range(5))
def test_random_junk_between_replies_is_skipped(scip_dir, seed):
    rng = np.random.default_rng(seed)
    parts = [p.read_bytes() for p in shared_files(scip_dir) if "noterm" not in p.name]
    expected = signature(decode_stream(b"".join(parts))[0])
    noisy = bytearray()
    junk_total = 0
    for part in parts:
        junk = rng.integers(0, 256, int(rng.integers(1, 60))).astype(np.uint8).tobytes()
        # junk that itself ends in LF LF would be a (junk) reply of its own; SCIP gives no way to tell
        noisy += junk + part
        junk_total += len(junk)
    for chunk in (None, 1, 13):
        replies, counters = decode_stream(bytes(noisy), chunk_size=chunk)
        good = [r for r in replies if r.echo.command]
        assert signature(good) == expected, chunk
        assert counters.junk_bytes + sum(len(r.raw) for r in replies if not r.echo.command) == junk_total
