"""The incremental framer: bytes consumed, 0 = need more, resynchronisation, replies never half-used."""

from __future__ import annotations

import numpy as np

from headrig.drivers.urg import protocol as p

SCAN = p.encode_md_reply(np.arange(682) + 100, 5000)
SCAN2 = p.encode_md_reply(np.arange(682) + 200, 5100)


def test_returns_consumed_bytes_and_zero_when_incomplete():
    framer = p.Framer()
    assert framer.next_reply(b"") == (0, None)
    assert framer.next_reply(SCAN[:-1]) == (0, None)  # no terminator yet
    consumed, reply = framer.next_reply(SCAN + SCAN2[:100])
    assert consumed == len(SCAN) and reply is not None and reply.valid
    consumed, reply = framer.next_reply(b"\x00\x01garbage\n" + SCAN)
    assert reply is None and consumed == len(b"\x00\x01garbage\n")
    assert framer.counters.junk_runs == 1 and framer.counters.junk_bytes == consumed


def test_junk_glued_to_the_echo_is_trimmed():
    dec = p.StreamDecoder()
    replies = dec.feed(b"#%&MM" + SCAN)
    assert len(replies) == 1 and replies[0].valid and replies[0].echo.text == "MD0044072501000"
    assert dec.counters.junk_bytes == 5  # "#%&MM" before "MD0044..."


def test_lost_terminator_does_not_lose_the_next_reply():
    """A dropped LF of the empty line merges two replies; both come out, the first marked unterminated."""
    replies, counters = p.decode_stream(SCAN[:-1] + SCAN2)
    assert [r.timestamp_ms for r in replies] == [5000, 5100]
    assert all(r.valid for r in replies) and not replies[0].terminated and replies[1].terminated
    assert counters.unterminated == 1


def test_a_broken_line_invalidates_the_whole_reply():
    lines = SCAN.split(b"\n")
    lines[10] = lines[10][:20] + lines[10][21:]  # one byte lost inside a data line
    replies, counters = p.decode_stream(b"\n".join(lines) + SCAN2)
    assert [r.valid for r in replies] == [False, True]
    assert replies[0].values is None and "check character" in replies[0].error
    assert counters.invalid == 1 and counters.checksum_errors == 1
    # two data lines merged (their LF lost): structure is wrong even if sums could match
    merged = SCAN.replace(lines[5] + b"\n" + lines[6], lines[5] + lines[6])
    (bad,) = p.decode_stream(merged)[0]
    assert not bad.valid and bad.values is None


def test_too_few_values_is_invalid():
    short = p.encode_scan_reply(p.ScanRequest("MD", 44, 724, 1), 1, np.arange(681) + 50, "99", 0)
    relabelled = short.replace(b"MD0044072401000", b"MD0044072501000")
    (reply,) = p.decode_stream(relabelled)[0]
    assert not reply.valid and "682 values" in reply.error and "found 2043 characters" in reply.error


def test_endless_junk_is_dropped_in_bounded_steps():
    dec = p.StreamDecoder()
    rng = np.random.default_rng(0)
    junk = rng.integers(0x30, 0x6F, 20000).astype(np.uint8).tobytes()  # no LF at all
    assert dec.feed(junk) == []
    assert dec.pending <= p.MAX_REPLY_BYTES
    assert [r.valid for r in dec.feed(b"\n" + SCAN)] == [True]


def test_scip1_replies_and_cr():
    replies, _ = p.decode_stream(b"QT\nE\n\nSCIP2.0\n0\n\nV\n0\nVEND:Hokuyo\nSERI:H1\n\n")
    assert [(r.command, r.status, r.scip1) for r in replies] == [("QT", "E", True), ("SCIP2.0", "0", True),
                                                                 ("V", "0", True)]
    assert replies[2].fields == {"VEND": "Hokuyo", "SERI": "H1"}
    assert p.decode_reply(b"QT\r\n00P\r\n\n").ok


def test_flush_decodes_a_cut_off_tail():
    dec = p.StreamDecoder()
    assert dec.feed(SCAN[:-2]) == []
    (reply,) = dec.flush()
    assert reply.valid and not reply.terminated
    dec.feed(SCAN[:500])
    (cut,) = dec.flush()
    assert not cut.valid and cut.values is None


def test_unknown_echo_with_data_is_not_valid():
    raw = SCAN.replace(b"MD0044072501000", b"MD004407250100")
    (reply,) = p.decode_stream(raw)[0]
    assert not reply.valid and reply.command == "" and "no command" in reply.error
    # an undefined command's ordinary refusal is a valid reply carrying status 0E
    (refusal,) = p.decode_stream(b"XX\n0Ee\n\n")[0]
    assert refusal.valid and refusal.status == "0E" and not refusal.ok
