"""input_event codec: kernel ABI layouts, framing that locks on behind junk, key tracking, debouncing."""

from __future__ import annotations

import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headrig.drivers.remote import protocol as p
from headrig.drivers.remote.keycodes import KEY_CODES

T0 = 1_700_000_123_456_789_000


def shutter_session(layout: p.Layout = "64") -> tuple[bytes, list[p.InputEvent]]:
    """What an AB Shutter3 sends for: volume-up press/release, enter press, two autorepeats, release."""
    events: list[p.InputEvent] = []
    for k, (code, value) in enumerate([(115, 1), (115, 0), (28, 1), (28, 2), (28, 2), (28, 0)]):
        events += p.key_packet(T0 + k * 150_000_000, code, value, scan_code=0xC00E9 if code == 115 else 0x70028)
    return p.encode_events(events, layout), events


def decode(chunks: list[bytes], layout: p.Layout = "64") -> list[p.DecodedEvent]:
    dec = p.InputEventDecoder(layout)
    out = []
    for c in chunks:
        out.extend(dec.feed(c))
    return out + dec.flush()


def test_the_64_bit_record_is_the_kernel_struct() -> None:
    ev = p.InputEvent(1_700_000_000, 123_456, p.EV_KEY, 115, 1)
    raw = p.encode_event(ev)
    assert len(raw) == 24 == struct.calcsize("llHHi")  # native struct input_event on this 64-bit machine
    assert raw == struct.pack("llHHi", 1_700_000_000, 123_456, 1, 115, 1)
    assert p.decode_record(raw) == ev
    assert len(p.encode_event(ev, "32")) == 16
    assert ev.time_ns == 1_700_000_000_123_456_000


def test_names_come_from_the_kernel_header() -> None:
    assert p.key_name(115) == "KEY_VOLUMEUP" and p.key_name(28) == "KEY_ENTER"
    assert p.key_code("BTN_A") == p.key_code("BTN_SOUTH") == 0x130
    assert KEY_CODES["KEY_PAGEDOWN"] == 109


@pytest.mark.parametrize("layout", ["64", "32"])
def test_a_session_decodes_whole_split_and_byte_by_byte(layout: p.Layout) -> None:
    raw, events = shutter_session(layout)
    whole = decode([raw], layout)
    assert [d.event for d in whole] == events and all(d.valid for d in whole)
    for cut in range(1, len(raw)):
        assert decode([raw[:cut], raw[cut:]], layout) == whole, f"cut at {cut}"
    assert decode([bytes([b]) for b in raw], layout) == whole


@pytest.mark.parametrize("seed", range(8))
def test_behind_junk_the_framer_locks_on_at_the_first_whole_packet(seed: int) -> None:
    rng = random.Random(seed)
    raw, events = shutter_session()
    junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 100)))
    # junk may also be the tail of a record or two from a stream joined mid-way
    junk += raw[5:24 * 2]
    decoded = decode([junk + raw])
    valid = [d for d in decoded if d.valid]
    assert [d.event for d in valid][-len(events):] == events
    assert valid[-len(events)].offset == len(junk)
    assert not any(d.offset >= len(junk) for d in decoded if not d.valid)


def test_an_implausible_record_is_reported_and_the_next_packet_found() -> None:
    raw, events = shutter_session()
    broken = bytearray(raw)
    bad = 24 * 4 + 8  # usec of the 5th record -> 2_000_000
    broken[bad:bad + 8] = struct.pack("<q", 2_000_000)
    decoded = decode([bytes(broken)])
    invalid = [d for d in decoded if not d.valid]
    assert len(invalid) == 1 and invalid[0].offset == 24 * 4 and "usec" in invalid[0].error
    valid = [d.event for d in decoded if d.valid]
    assert valid[:4] == events[:4]
    assert valid[-9:] == events[-9:]  # later packets are found again


def test_key_tracker_releases_changes_at_syn_report_and_handles_syn_dropped() -> None:
    tr = p.KeyTracker()
    out = []
    for e in p.key_packet(T0, 115, 1):
        out += tr.add(e)
    assert [(c.code, c.value) for c in out] == [(115, 1)] and tr.state == {115}
    # overflow: a release is lost inside the dropped run
    out = tr.add(p.InputEvent.at(T0 + 1, p.EV_SYN, p.SYN_DROPPED, 0))
    out += tr.add(p.InputEvent.at(T0 + 2, p.EV_KEY, 115, 0))
    out += tr.add(p.InputEvent.at(T0 + 2, p.EV_SYN, p.SYN_REPORT, 0))
    assert out == [] and tr.needs_resync
    changes = tr.resync([], T0 + 3)
    assert [(c.code, c.value) for c in changes] == [(115, 0)] and tr.state == set()


def test_debouncer_merges_bounces_and_keeps_separate_presses() -> None:
    deb = p.KeyDebouncer(50_000_000)
    ms = 1_000_000
    # a contact bounce at 8 ms (and its release), a held key with autorepeat, two presses 60 ms apart
    seq = [(0, 1), (5, 0), (8, 1), (12, 0), (200, 1), (201, 2), (300, 0), (320, 1), (330, 0), (380, 1),
           (390, 0), (395, 2)]
    accepted = [(t, v) for t, v in seq if deb.accept(p.KeyChange(T0 + t * ms, 28, v))]
    assert accepted == [(0, 1), (5, 0), (200, 1), (201, 2), (300, 0), (320, 1), (330, 0), (380, 1), (390, 0)]
    assert deb.suppressed == 1


events_st = st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from([1, 28, 115, 0x130, 0x2FF]),
                               st.sampled_from([0, 1, 2])), min_size=1, max_size=12)


@settings(max_examples=120, deadline=None)
@given(events_st, st.binary(max_size=60), st.integers(1, 40), st.sampled_from(["64", "32"]))
def test_encoder_decoder_round_trip(script: list[tuple[int, int, int]], junk: bytes, chunk: int,
                                    layout: p.Layout) -> None:
    events: list[p.InputEvent] = []
    t = T0 if layout == "64" else 1_700_000_000_000_000_000 // 1  # fits s32 seconds too
    for dt, code, value in script:
        t += dt * 1000
        events += p.key_packet(t, code, value)
    raw = p.encode_events(events, layout)
    data = junk + raw
    decoded = decode([data[i:i + chunk] for i in range(0, len(data), chunk)], layout)
    valid = [d.event for d in decoded if d.valid]
    assert valid[-len(events):] == events
