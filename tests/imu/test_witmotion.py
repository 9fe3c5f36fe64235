"""Witmotion codec: 11-byte frames, 8-bit sums, burst assembly, resync."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headrig.drivers.imu import witmotion as wm

# A frame written out by hand from the vendor's layout: acceleration (1 g on z), temperature 25.00 °C.
# 55 51 | 00 00 | 00 00 | 00 08 (2048 counts = 16 g * 2048/32768 = 1 g) | C4 09 (2500) | sum
HAND_ACCEL = bytes.fromhex("5551 0000 0000 0008 C409") + bytes([(0x55 + 0x51 + 0x08 + 0xC4 + 0x09) & 0xFF])


def test_a_frame_written_by_hand_decodes() -> None:
    (frame,) = wm.WitmotionFramer().feed(HAND_ACCEL)
    assert frame.valid and frame.frame_type == wm.TYPE_ACCEL
    values = wm.decode_frame_values(frame.frame_type, frame.data)
    assert values["accel_mps2"] == pytest.approx((0.0, 0.0, wm.GRAVITY_MPS2))
    assert values["temperature_c"] == pytest.approx(25.0)
    assert wm.encode_frame(wm.TYPE_ACCEL, HAND_ACCEL[2:10]) == HAND_ACCEL


def burst(i: int) -> wm.WitmotionSample:
    t = i * 0.008
    return wm.WitmotionSample(
        accel_mps2=(0.3 * math.sin(t), -0.2, 9.7 + 0.1 * math.cos(3 * t)),
        gyro_radps=(0.5 * math.cos(t), 0.01 * i % 1.0, -0.2),
        mag_uT=(21.0, -4.5 + 0.1 * (i % 7), 42.0),
        temperature_c=24.5,
        device_time_ms=1_000_000 + 8 * i,
    )


STREAM = b"".join(wm.encode_sample(burst(i)) for i in range(40))


def decode(chunks: list[bytes]) -> tuple[list[wm.WitmotionSample], wm.WitmotionDecoder]:
    dec = wm.WitmotionDecoder()
    out = []
    for c in chunks:
        out.extend(dec.feed(c))
    out.extend(dec.flush())
    return out, dec


def test_bursts_assemble_into_samples() -> None:
    samples, dec = decode([STREAM])
    assert len(samples) == 40 and not dec.invalid_frames
    for i, s in enumerate(samples):
        assert s.frame_types == (0x50, 0x51, 0x52, 0x54)
        assert s.device_time_ms == 1_000_000 + 8 * i
        assert s.accel_mps2 == pytest.approx(burst(i).accel_mps2, abs=16 * 9.81 / 32768)
        assert s.gyro_radps == pytest.approx(burst(i).gyro_radps, abs=math.radians(2000) / 32768)
        assert s.mag_uT == pytest.approx(burst(i).mag_uT, abs=0.05)


def test_a_sample_is_emitted_when_its_last_frame_arrives() -> None:
    dec = wm.WitmotionDecoder()
    per_burst = len(wm.encode_sample(burst(0)))
    emitted = [len(dec.feed(STREAM[k * per_burst:(k + 1) * per_burst])) for k in range(5)]
    # the first burst's end is learned when the second begins; from then on no wait for the next burst
    assert emitted == [0, 2, 1, 1, 1]


def test_identical_split_at_every_offset_and_byte_by_byte() -> None:
    data = STREAM[: 11 * 4 * 8]
    whole, _ = decode([data])
    for cut in range(1, len(data)):
        assert decode([data[:cut], data[cut:]])[0] == whole, f"cut at {cut}"
    assert decode([bytes([b]) for b in data])[0] == whole


@pytest.mark.parametrize("seed", range(5))
def test_identical_behind_junk(seed: int) -> None:
    rng = random.Random(seed)
    junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) + b"\x55\x51\x55\x55\x53\x00"
    samples, dec = decode([junk + STREAM])
    whole, _ = decode([STREAM])
    # joining behind junk may cost the first burst (partial) but every later one is identical
    assert samples[-39:] == whole[-39:]
    assert all(f.offset < len(junk) for f in dec.invalid_frames)


def test_bad_sum_is_reported_invalid_and_its_burst_dropped() -> None:
    per_burst = len(wm.encode_sample(burst(0)))
    data = bytearray(STREAM[: per_burst * 6])
    bad_at = per_burst * 3 + 11 + 4  # inside the acceleration frame of burst 3
    data[bad_at] ^= 0x40
    samples, dec = decode([bytes(data)])
    assert len(dec.invalid_frames) == 1
    bad = dec.invalid_frames[0]
    assert bad.offset == per_burst * 3 + 11 and "sum" in bad.error
    full = (0x50, 0x51, 0x52, 0x54)
    # burst 3 lost its time and acceleration with the dropped group: what is left is marked partial
    assert [x.frame_types for x in samples] == [full, full, full, (0x52, 0x54), full, full]
    assert samples[3].accel_mps2 is None and samples[3].device_time_ms is None
    clean, _ = decode([STREAM[: per_burst * 6]])
    assert [x for k, x in enumerate(samples) if k != 3] == [x for k, x in enumerate(clean) if k != 3]


def test_configure_commands_choose_frames_and_rate() -> None:
    cmds = wm.configure_commands(125, with_mag=True)
    assert cmds[0] == wm.UNLOCK
    assert cmds[1] == bytes.fromhex("FFAA021700")  # RSW: time, accel, gyro, field = bits 0, 1, 2, 4
    assert cmds[2] == bytes.fromhex("FFAA030A00") and cmds[3] == bytes.fromhex("FFAA000000")


def test_rate_commands() -> None:
    cmds = wm.set_rate_commands(125)
    assert cmds[0] == bytes.fromhex("FFAA6988B5")
    assert cmds[1] == bytes.fromhex("FFAA030A00")
    with pytest.raises(ValueError, match="125"):
        wm.set_rate_commands(123)


i16 = st.integers(-32768, 32767)


@settings(max_examples=150, deadline=None)
@given(st.tuples(i16, i16, i16), st.tuples(i16, i16, i16), st.tuples(i16, i16, i16), st.integers(-5000, 9000),
       st.integers(0, 99 * 365 * 86_400_000), st.binary(max_size=30), st.integers(1, 23))
def test_encoder_decoder_round_trip(acc: tuple[int, int, int], gyr: tuple[int, int, int],
                                    mag: tuple[int, int, int], temp: int, t_ms: int, junk: bytes,
                                    chunk: int) -> None:
    ka = 16 * wm.GRAVITY_MPS2 / 32768
    kg = math.radians(2000) / 32768
    sample = wm.WitmotionSample(
        accel_mps2=tuple(v * ka for v in acc),  # type: ignore[arg-type]
        gyro_radps=tuple(v * kg for v in gyr),  # type: ignore[arg-type]
        mag_uT=tuple(v * 0.1 for v in mag),  # type: ignore[arg-type]
        temperature_c=temp / 100, device_time_ms=t_ms)
    raw = wm.encode_sample(sample)
    data = junk + raw + raw + raw
    samples, _ = decode([data[i:i + chunk] for i in range(0, len(data), chunk)])
    last = samples[-1]
    assert last.device_time_ms == t_ms
    assert last.accel_mps2 == pytest.approx(sample.accel_mps2, rel=1e-12)
    assert last.gyro_radps == pytest.approx(sample.gyro_radps, rel=1e-12)
    assert last.mag_raw == mag
    assert last.temperature_c == pytest.approx(temp / 100)
