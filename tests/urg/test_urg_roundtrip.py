"""Encoder → decoder round trips for random scans and parameters (hypothesis), and the framer's recovery."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from headrig.drivers.urg import protocol as p

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def scans(draw):
    command = draw(st.sampled_from(p.SCAN_COMMANDS))
    first = draw(st.integers(0, 768))
    last = draw(st.integers(first, 768))
    cluster = draw(st.integers(0, 99))
    streaming = command[0] == "M"
    skip = draw(st.integers(0, 9)) if streaming else 0
    count = draw(st.integers(0, 99)) if streaming else 0
    tag = draw(st.text(alphabet="abcXYZ019 ._+@", max_size=16))
    req = p.ScanRequest(command, first, last, cluster, skip, count, tag)
    top = 4095 if req.width == 2 else (1 << 18) - 1
    values = draw(st.lists(st.integers(0, top), min_size=req.n_values, max_size=req.n_values))
    timestamp = draw(st.integers(0, (1 << 24) - 1))
    remaining = draw(st.integers(0, 99)) if streaming else None
    return req, np.asarray(values, dtype=np.int64), timestamp, remaining


@SETTINGS
@given(scans())
def test_scan_round_trip(case):
    req, values, timestamp, remaining = case
    raw = p.encode_scan_reply(req, timestamp, values, remaining=remaining)
    reply = p.decode_reply(raw)
    assert reply.valid, reply.error
    assert reply.timestamp_ms == timestamp
    assert np.array_equal(reply.values, values)
    assert reply.scan.same_scan_as(req) and reply.echo.tag == req.tag
    if req.streaming:
        assert reply.status == "99" and reply.scan.count == remaining
    # every data line is 64 characters + check, except the last
    lines = raw.split(b"\n")[3:-2]
    assert all(len(ln) == 65 for ln in lines[:-1]) and 2 <= len(lines[-1]) <= 65
    # the stream framer agrees, in any chunking
    replies, counters = p.decode_stream(raw, chunk_size=max(1, len(raw) // 5))
    assert len(replies) == 1 and replies[0].raw == raw and counters.invalid == 0


@SETTINGS
@given(scans(), st.data())
def test_any_single_corruption_is_caught(case, data):
    """A changed byte in the status, timestamp or data lines never yields a valid scan with other values."""
    req, values, timestamp, remaining = case
    raw = bytearray(p.encode_scan_reply(req, timestamp, values, remaining=remaining))
    echo_end = raw.index(b"\n") + 1
    pos = data.draw(st.integers(echo_end, len(raw) - 3))
    new = data.draw(st.integers(0x30, 0x6F).filter(lambda b: b != raw[pos]))
    if raw[pos] == 0x0A:
        return  # replacing a line break is a framing change, covered by the drop test
    raw[pos] = new
    replies, _ = p.decode_stream(bytes(raw))
    for reply in replies:
        if reply.valid and reply.values is not None:
            raise AssertionError(f"corrupted byte {pos} decoded as a valid scan: {reply.echo.text}")


@SETTINGS
@given(scans(), st.data())
def test_a_dropped_byte_never_passes_as_a_different_scan(case, data):
    req, values, timestamp, remaining = case
    raw = p.encode_scan_reply(req, timestamp, values, remaining=remaining)
    pos = data.draw(st.integers(0, len(raw) - 1))
    cut = raw[:pos] + raw[pos + 1:]
    follow = p.encode_md_reply([300], 77, 384, 384)
    replies, _ = p.decode_stream(cut + follow)
    good = [r for r in replies if r.valid and r.values is not None]
    for r in good:
        same = r.timestamp_ms == timestamp and np.array_equal(r.values, values) and r.scan.same_scan_as(req)
        follower = r.timestamp_ms == 77 and r.values.tolist() == [300]
        assert same or follower, f"dropped byte {pos} produced a wrong valid scan"
    # the next reply is never lost to the damage of the one before
    assert any(r.timestamp_ms == 77 and r.valid for r in replies)


@SETTINGS
@given(st.lists(st.sampled_from(["VV", "PP", "II", "BM", "QT", "TM1", "MD", "GD"]), min_size=1, max_size=6),
       st.binary(max_size=30), st.integers(1, 50))
def test_mixed_streams_with_leading_junk(kinds, junk, chunk):
    parts = []
    for k in kinds:
        if k in ("VV", "PP", "II"):
            parts.append(p.encode_fields_reply(k, [("SERI", "H0000001"), ("STAT", "ok")]))
        elif k == "TM1":
            parts.append(p.encode_tm1_reply(123456))
        elif k == "MD":
            parts.append(p.encode_md_reply(np.arange(20, 702), 42))
        elif k == "GD":
            parts.append(p.encode_scan_reply(p.ScanRequest("GD", 0, 10, 1), 9, np.arange(20, 31)))
        else:
            parts.append(p.encode_reply(k, "00"))
    clean, _ = p.decode_stream(b"".join(parts))
    assert len(clean) == len(parts) and all(r.valid for r in clean)
    noisy, _ = p.decode_stream(junk + b"\n" + b"".join(parts), chunk_size=chunk)
    known = [r for r in noisy if r.echo.command]
    assert [r.raw for r in known[-len(parts):]] == [r.raw for r in clean]
