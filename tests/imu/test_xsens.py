"""Xsens MT codec against real MTi-300 captures and Xsens MT Manager's own decodes."""

from __future__ import annotations

import dataclasses
import random
import re
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headrig.drivers.imu import xsens
from headrig.errors import ProtocolError

DATA = Path(__file__).resolve().parents[1] / "data" / "imu"
GOLDEN_MD = DATA / "xsens_mti300_golden_packets.md"
STREAM_BIN = DATA / "xsens_mti300_mtdata2_stream.bin"
FRAMES_TSV = DATA / "xsens_mti300_frames.tsv"


def golden_packets() -> list[tuple[str, bytes, str]]:
    """(title, MTData2 payload, MT Manager's 'Decoded Info' line) for each packet in the upstream doc."""
    text = GOLDEN_MD.read_text()
    out = []
    for section in re.split(r"\n# ", text):
        raw = re.search(r"## Raw Data\s*```\s*([0-9A-F ]+?)\s*```", section)
        decoded = re.search(r"## Decoded Info\s*```\s*(\{.*?\})\s*```", section, re.S)
        if raw and decoded:
            out.append((section.splitlines()[0].strip(), bytes.fromhex(raw.group(1)), decoded.group(1)))
    return out


def reference_values(decoded: str) -> dict[str, tuple[float, ...]]:
    """MT Manager's values by item name, e.g. {'Acceleration': (ax, ay, az), 'PacketCounter': (42581,)}."""
    out: dict[str, tuple[float, ...]] = {}
    for m in re.finditer(r"\(([A-Za-z]+)(?:\|[A-Za-z|]+)?, \d+ bytes?, ([^()]*(?:\([^()]*\))?)\)", decoded):
        name, body = m.group(1), m.group(2).strip()
        if name == "StatusWord":
            out[name] = (int(body, 2),)
        elif ":" in body:
            out[name] = tuple(float(v) for v in re.findall(r":\s*(-?\d+(?:\.\d+)?)", body))
        else:
            out[name] = (float(body),)
    return out


GOLDEN = golden_packets()


def test_the_upstream_doc_holds_six_packets() -> None:
    assert len(GOLDEN) == 6


@pytest.mark.parametrize("title,payload,decoded", GOLDEN, ids=[g[0] for g in GOLDEN])
def test_mtdata2_decodes_to_mt_managers_values(title: str, payload: bytes, decoded: str) -> None:
    ref = reference_values(decoded)
    sample = xsens.decode_mtdata2(payload)
    assert sample.unknown_items == ()
    assert sample.packet_counter == ref["PacketCounter"][0]
    assert sample.sample_time_fine == ref["SampleTimeFine"][0]
    assert sample.status_word == ref["StatusWord"][0]

    def close(ours: tuple[float, ...] | None, theirs: tuple[float, ...]) -> None:
        assert ours is not None
        assert ours == pytest.approx(theirs, rel=2e-7, abs=6e-9)

    close(sample.quaternion_wxyz, ref["Quaternion"])
    assert sample.coordinates == "ENU"
    for name, attr in [("Acceleration", "accel_mps2"), ("RateOfTurn", "gyro_radps"), ("DeltaV", "delta_v_mps"),
                       ("FreeAcceleration", "free_accel_mps2"), ("DeltaQ", "delta_q_wxyz"),
                       ("MagneticField", "mag_au")]:
        if name in ref:
            close(getattr(sample, attr), ref[name])
        else:
            assert getattr(sample, attr) is None, f"{title}: {name} decoded but not in the packet"
    if "Temperature" in ref:
        assert sample.temperature_c == pytest.approx(ref["Temperature"][0])
    else:
        assert sample.temperature_c is None
    if "BaroPressure" in ref:
        assert sample.pressure_pa == ref["BaroPressure"][0]
    else:
        assert sample.pressure_pa is None


def stream_messages(chunks: list[bytes]) -> list[xsens.XsensMessage]:
    framer = xsens.XsensFramer()
    out = []
    for c in chunks:
        out.extend(framer.feed(c))
    out.extend(framer.flush())
    return out


def summary(msgs: list[xsens.XsensMessage]) -> list[tuple[int, bytes, bool]]:
    return [(m.mid, m.data, m.valid) for m in msgs]


STREAM = STREAM_BIN.read_bytes()


def test_the_stream_frames_into_the_six_golden_payloads() -> None:
    msgs = stream_messages([STREAM])
    assert [m.data for m in msgs] == [g[1] for g in GOLDEN]
    assert all(m.valid and m.mid == xsens.MID_MTDATA2 for m in msgs)
    assert [m.offset for m in msgs] == [0, 144, 281, 403, 554, 698]


def test_decoding_is_identical_split_at_every_offset() -> None:
    whole = summary(stream_messages([STREAM]))
    for cut in range(1, len(STREAM)):
        assert summary(stream_messages([STREAM[:cut], STREAM[cut:]])) == whole, f"cut at {cut}"


def test_decoding_is_identical_byte_by_byte() -> None:
    whole = summary(stream_messages([STREAM]))
    assert summary(stream_messages([bytes([b]) for b in STREAM])) == whole


@pytest.mark.parametrize("seed", range(5))
def test_decoding_is_identical_behind_junk_and_in_random_chunks(seed: int) -> None:
    rng = random.Random(seed)
    junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
    # junk full of false starts: preambles, bus ids and absurd lengths
    junk += bytes([0xFA, 0xFF, 0x36, 0xFF, 0x07]) + bytes([0xFA]) + bytes([0xFA, 0xFF, 0x36, 0x20, 1, 2])
    data = junk + STREAM
    chunks, pos = [], 0
    while pos < len(data):
        step = rng.randrange(1, 64)
        chunks.append(data[pos:pos + step])
        pos += step
    msgs = stream_messages(chunks)
    valid = [m for m in msgs if m.valid]
    assert [m.data for m in valid] == [g[1] for g in GOLDEN]
    assert [m.offset - len(junk) for m in valid] == [0, 144, 281, 403, 554, 698]
    # whatever junk looked like a frame was reported invalid, and lies inside the junk
    assert all(m.offset < len(junk) for m in msgs if not m.valid)


def test_wrong_checksum_is_reported_invalid_and_never_decoded() -> None:
    frames = [STREAM[0:144], STREAM[144:281], STREAM[281:403]]
    corrupt = bytearray(frames[1])
    corrupt[40] ^= 0x01  # one bit in the quaternion
    msgs = stream_messages([frames[0] + bytes(corrupt) + frames[2]])
    assert [m.valid for m in msgs] == [True, False, True]
    bad = msgs[1]
    assert bad.data == b""  # nothing of it is handed on
    assert "checksum" in bad.error and "0x36" in bad.error
    assert msgs[0].data == GOLDEN[0][1] and msgs[2].data == GOLDEN[2][1]


def test_lost_bytes_cost_only_the_damaged_message() -> None:
    frames = [STREAM[0:144], STREAM[144:281], STREAM[281:403]]
    damaged = frames[1][:60] + frames[1][75:]  # a USB overrun ate 15 bytes
    msgs = stream_messages([frames[0] + damaged + frames[2]])
    assert [m.data for m in msgs if m.valid] == [GOLDEN[0][1], GOLDEN[2][1]]
    assert sum(not m.valid for m in msgs) == 1


def test_documented_config_messages_and_their_transcription_errors() -> None:
    rows = [line.split("\t") for line in FRAMES_TSV.read_text().splitlines()[2:]]
    for name, mid, length, status, frame_hex in rows:
        msgs = stream_messages([bytes.fromhex(frame_hex)])
        assert len(msgs) == 1, name
        m = msgs[0]
        assert m.mid == int(mid, 16)
        assert m.valid == ("MISMATCH" not in status), name
        if m.valid:
            assert len(m.data) == int(length)


def test_extended_length_messages_round_trip() -> None:
    data = bytes(range(256)) * 3
    raw = xsens.encode_message(0x91, data)
    assert raw[3] == 0xFF and (raw[4] << 8 | raw[5]) == len(data)
    msgs = stream_messages([b"\x00\xfa" + raw + raw])
    assert [(m.mid, m.data) for m in msgs] == [(0x91, data), (0x91, data)]
    # the upstream EMTSData message uses the extended form; its checksum does not verify (see PROVENANCE)
    emts = next(r.split("\t")[4] for r in FRAMES_TSV.read_text().splitlines() if r.startswith("EMTSData"))
    (m,) = stream_messages([bytes.fromhex(emts)])
    assert not m.valid and m.mid == 0x91 and "1320 data bytes" in m.error


def test_unknown_items_are_skipped() -> None:
    payload = GOLDEN[0][1]
    extra = [(0x7010, b"\x01\x02\x03"), (0x5042, bytes(24)), (0xA010, b"")]
    sample = xsens.XsensSample(packet_counter=7, sample_time_fine=1234)
    data = xsens.encode_mtdata2(sample, extra_items=extra) + payload
    decoded = xsens.decode_mtdata2(data)
    assert decoded.unknown_items == (0x7010, 0x5042, 0xA010)
    assert decoded.accel_mps2 == xsens.decode_mtdata2(payload).accel_mps2


def test_malformed_items_raise_protocol_errors() -> None:
    with pytest.raises(ProtocolError, match="says 12 bytes"):
        xsens.decode_mtdata2(bytes.fromhex("4020 0C") + bytes(8))
    with pytest.raises(ProtocolError, match="expected 12 bytes, found 8"):
        xsens.decode_mtdata2(bytes.fromhex("4020 08") + bytes(8))
    with pytest.raises(ProtocolError, match="trailing"):
        xsens.decode_mtdata2(bytes.fromhex("1020 02 0001 10"))


def test_command_builders_match_the_documented_bytes() -> None:
    assert bytes.fromhex("FAFF3000D1") == xsens.GOTO_CONFIG
    assert bytes.fromhex("FAFF1000F1") == xsens.GOTO_MEASUREMENT
    items = [(0x1020, 0xFFFF), (0x1060, 0xFFFF), (0x2010, 400), (0x4020, 400), (0x4010, 400), (0x4030, 400),
             (0x8020, 400), (0x8030, 400), (0xC020, 100), (0x0810, 10), (0x3010, 50), (0xE020, 0xFFFF)]
    documented = next(r.split("\t")[4] for r in FRAMES_TSV.read_text().splitlines()
                      if r.startswith("SetOutputConfiguration"))
    assert xsens.set_output_configuration(items) == bytes.fromhex(documented)
    assert xsens.parse_output_configuration(xsens.output_configuration(items)) == items


finite32 = st.floats(width=32, allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)
vec3 = st.tuples(finite32, finite32, finite32)


@st.composite
def samples(draw: st.DrawFn) -> xsens.XsensSample:
    maybe = lambda s: draw(st.one_of(st.none(), s))  # noqa: E731
    return xsens.XsensSample(
        packet_counter=maybe(st.integers(0, 0xFFFF)),
        sample_time_fine=maybe(st.integers(0, 0xFFFFFFFF)),
        accel_mps2=maybe(vec3), gyro_radps=maybe(vec3), mag_au=maybe(vec3),
        quaternion_wxyz=maybe(st.tuples(finite32, finite32, finite32, finite32)),
        free_accel_mps2=maybe(vec3), delta_v_mps=maybe(vec3),
        temperature_c=maybe(finite32), pressure_pa=maybe(st.integers(0, 0xFFFFFFFF)),
        status_word=maybe(st.integers(0, 0xFFFFFFFF)),
        coordinates=draw(st.sampled_from(["ENU", "NED", "NWU"])),
    )


@settings(max_examples=150, deadline=None)
@given(samples(), st.binary(max_size=40), st.integers(1, 50))
def test_encoder_decoder_round_trip(sample: xsens.XsensSample, junk: bytes, chunk: int) -> None:
    raw = xsens.encode_sample_message(sample)
    data = junk + raw + raw
    framer = xsens.XsensFramer()
    msgs = []
    for i in range(0, len(data), chunk):
        msgs.extend(framer.feed(data[i:i + chunk]))
    valid = [m for m in msgs if m.valid]
    assert len(valid) >= 2
    for m in valid[-2:]:
        decoded = xsens.decode_mtdata2(m.data)
        # the coordinate system travels only in orientation-type items
        has_orientation = sample.quaternion_wxyz is not None or sample.free_accel_mps2 is not None
        expected = sample if has_orientation else dataclasses.replace(sample, coordinates="ENU")
        assert decoded == expected


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-30000, 30000, allow_nan=False), min_size=1, max_size=4),
       st.sampled_from([xsens.PRECISION_FP1220, xsens.PRECISION_FP1632, xsens.PRECISION_FLOAT64]))
def test_fixed_point_and_double_formats_round_trip(values: list[float], precision: int) -> None:
    if precision == xsens.PRECISION_FP1220:
        values = [v / 16 for v in values]  # 12.20 holds ±2048
    back = xsens.decode_reals(xsens.encode_reals(values, precision), precision)
    resolution = {xsens.PRECISION_FP1220: 2 ** -20, xsens.PRECISION_FP1632: 2 ** -32, xsens.PRECISION_FLOAT64: 0}
    assert back == pytest.approx(values, abs=resolution[precision] + 1e-12)


def test_fp1632_layout_is_fraction_then_integer() -> None:
    # -1.5 = integer -2 + fraction 0.5
    assert xsens.encode_reals([-1.5], xsens.PRECISION_FP1632) == struct.pack(">Ih", 0x80000000, -2)
