"""``headrig decode xsens|witmotion FILE``: one line (or JSON object) per packet, SI units, ``valid`` flag.

FILE is a plain ``.bin``, a ``headrig capture`` (``.bin`` + ``.bin.times``: arrival times are printed), or
an MCAP recording (its ``/raw/<device>`` topics; ``--topic`` picks one).
"""

from __future__ import annotations

import json
import sys
from typing import Any, TextIO

from headrig.capture import RawChunk, raw_streams
from headrig.drivers.imu import witmotion, xsens

_MID_NAMES = {
    xsens.MID_MTDATA2: "MTData2", xsens.MID_GOTO_CONFIG: "GoToConfig", xsens.MID_GOTO_CONFIG_ACK: "GoToConfigAck",
    xsens.MID_GOTO_MEASUREMENT: "GoToMeasurement", xsens.MID_GOTO_MEASUREMENT_ACK: "GoToMeasurementAck",
    xsens.MID_SET_OUTPUT_CONFIGURATION: "SetOutputConfiguration",
    xsens.MID_OUTPUT_CONFIGURATION: "OutputConfiguration", xsens.MID_REQ_DID: "ReqDID",
    xsens.MID_DEVICE_ID: "DeviceID", xsens.MID_ERROR: "Error", xsens.MID_FIRMWARE_REV: "FirmwareRev",
    xsens.MID_INIT_MT: "InitMT", xsens.MID_INIT_MT_RESULTS: "InitMTResults",
}


def _streams(path: str, topic: str | None) -> list[tuple[str | None, list[tuple[int, RawChunk]]]]:
    """Per stream: (label for the output, [(offset in the stream, chunk)]). The label is the MCAP topic,
    or None for a byte file."""
    from headrig.replay import is_mcap

    labelled = is_mcap(path)
    out = []
    for source, chunks in raw_streams(path, topic).items():
        offset, with_offsets = 0, []
        for chunk in chunks:
            with_offsets.append((offset, chunk))
            offset += len(chunk.data)
        out.append((source if labelled else None, with_offsets))
    return out


def _arrival_for(chunks: list[tuple[int, RawChunk]], end_offset: int) -> int | None:
    """Arrival time of the chunk holding the packet's last byte (when the whole packet was in)."""
    lo, hi = 0, len(chunks) - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if chunks[mid][0] <= end_offset:
            lo = mid
        else:
            hi = mid - 1
    return chunks[lo][1].arrival_ns if chunks else None


def _emit(obj: dict[str, Any], as_json: bool, out: TextIO, text: str, label: str | None = None) -> None:
    if label is not None:
        obj = {"topic": label, **obj}
        text = f"{label} {text}"
    out.write((json.dumps(obj, sort_keys=False) if as_json else text) + "\n")


def _r(v: tuple[float, ...] | None, nd: int = 7) -> list[float] | None:
    return None if v is None else [round(float(x), nd) for x in v]


def decode_xsens(path: str, as_json: bool = False, out: TextIO = sys.stdout, topic: str | None = None) -> int:
    for label, chunks in _streams(path, topic):
        _decode_xsens_stream(chunks, label, as_json, out)
    return 0


def _decode_xsens_stream(chunks: list[tuple[int, RawChunk]], label: str | None, as_json: bool, out: TextIO) -> None:
    framer = xsens.XsensFramer()
    messages: list[xsens.XsensMessage] = []
    for _, chunk in chunks:
        messages.extend(framer.feed(chunk.data))
    messages.extend(framer.flush())
    fine = _Unwrap(xsens.SAMPLE_TIME_FINE_MODULUS)
    counts = {"valid": 0, "invalid": 0}
    for m in messages:
        obj: dict[str, Any] = {"offset": m.offset, "valid": m.valid, "mid": m.mid,
                               "message": _MID_NAMES.get(m.mid, f"0x{m.mid:02X}")}
        arrival = _arrival_for(chunks, m.offset + max(len(m.data), 1))
        if arrival is not None:
            obj["arrival_ns"] = arrival
        if not m.valid:
            counts["invalid"] += 1
            obj["error"] = m.error
            _emit(obj, as_json, out, f"@{m.offset} INVALID {m.error}", label)
            continue
        if m.mid != xsens.MID_MTDATA2:
            counts["valid"] += 1
            obj["data_hex"] = m.data.hex()
            _emit(obj, as_json, out, f"@{m.offset} {obj['message']} ({len(m.data)} bytes) {m.data.hex()}", label)
            continue
        try:
            s = xsens.decode_mtdata2(m.data)
        except Exception as exc:
            counts["invalid"] += 1
            obj.update(valid=False, error=str(exc))
            _emit(obj, as_json, out, f"@{m.offset} INVALID {exc}", label)
            continue
        counts["valid"] += 1
        device_ns = None if s.sample_time_fine is None else fine.unwrap(s.sample_time_fine) * xsens.SAMPLE_TIME_FINE_NS
        obj.update({
            "packet_counter": s.packet_counter, "sample_time_fine": s.sample_time_fine,
            "device_time_s": None if device_ns is None else device_ns / 1e9,
            "accel_mps2": _r(s.accel_mps2), "gyro_radps": _r(s.gyro_radps), "mag_au": _r(s.mag_au),
            "quaternion_wxyz": _r(s.quaternion_wxyz, 8), "coordinates": s.coordinates,
            "free_accel_mps2": _r(s.free_accel_mps2), "delta_v_mps": _r(s.delta_v_mps),
            "delta_q_wxyz": _r(s.delta_q_wxyz, 8), "temperature_c": s.temperature_c,
            "pressure_pa": s.pressure_pa, "status_word": s.status_word,
            "unknown_items": [f"0x{x:04X}" for x in s.unknown_items],
        })
        obj = {k: v for k, v in obj.items() if v is not None and v != []}
        text = (f"@{m.offset} MTData2 #{s.packet_counter} t={obj.get('device_time_s', '-')} s "
                f"acc={obj.get('accel_mps2')} gyr={obj.get('gyro_radps')} mag={obj.get('mag_au')}")
        _emit(obj, as_json, out, text, label)
    stats = framer.framer.stats()
    where = f" on {label}" if label else ""
    print(f"xsens{where}: {counts['valid']} valid, {counts['invalid']} invalid messages, {stats['bytes_skipped']} "
          f"bytes skipped", file=sys.stderr)


def decode_witmotion(path: str, as_json: bool = False, out: TextIO = sys.stdout, topic: str | None = None,
                     mag_uT_per_lsb: float = witmotion.DEFAULT_MAG_UT_PER_LSB) -> int:
    for label, chunks in _streams(path, topic):
        _decode_witmotion_stream(chunks, label, as_json, out, mag_uT_per_lsb)
    return 0


def _decode_witmotion_stream(chunks: list[tuple[int, RawChunk]], label: str | None, as_json: bool, out: TextIO,
                             mag_uT_per_lsb: float) -> None:
    framer = witmotion.WitmotionFramer()
    frames: list[witmotion.WitmotionFrame] = []
    for _, chunk in chunks:
        frames.extend(framer.feed(chunk.data))
    frames.extend(framer.flush())
    assembler = witmotion.WitmotionAssembler(mag_uT_per_lsb)
    counts = {"valid": 0, "invalid": 0}

    def emit_sample(sample: witmotion.WitmotionSample) -> None:
        complete = sample.accel_mps2 is not None and sample.gyro_radps is not None
        counts["valid" if complete else "invalid"] += 1
        end = sample.offset + witmotion.FRAME_LENGTH * len(sample.frame_types) - 1
        obj: dict[str, Any] = {"offset": sample.offset, "valid": complete,
                               "frame_types": [f"0x{t:02X}" for t in sample.frame_types]}
        arrival = _arrival_for(chunks, end)
        if arrival is not None:
            obj["arrival_ns"] = arrival
        if not complete:
            obj["error"] = "burst without acceleration and angular rate (partial or damaged)"
        obj.update({
            "device_time_s": None if sample.device_time_ms is None else sample.device_time_ms / 1e3,
            "accel_mps2": _r(sample.accel_mps2, 6), "gyro_radps": _r(sample.gyro_radps, 6),
            "mag_uT": _r(sample.mag_uT, 4), "euler_deg": _r(sample.euler_deg, 4),
            "quaternion_wxyz": _r(sample.quaternion_wxyz, 6), "temperature_c": sample.temperature_c,
        })
        obj = {k: v for k, v in obj.items() if v is not None}
        text = (f"@{sample.offset} {'sample' if complete else 'PARTIAL'} t={obj.get('device_time_s', '-')} s "
                f"acc={obj.get('accel_mps2')} gyr={obj.get('gyro_radps')} mag={obj.get('mag_uT')}")
        _emit(obj, as_json, out, text, label)

    for f in frames:
        if not f.valid:
            counts["invalid"] += 1
            _emit({"offset": f.offset, "valid": False, "error": f.error}, as_json, out,
                  f"@{f.offset} INVALID {f.error}", label)
            assembler.drop_partial()
            continue
        for sample in assembler.add(f.frame_type, f.data, f.offset):
            emit_sample(sample)
    tail = assembler.flush()
    if tail is not None:
        emit_sample(tail)
    stats = framer.framer.stats()
    where = f" on {label}" if label else ""
    print(f"witmotion{where}: {counts['valid']} samples, {counts['invalid']} invalid, {stats['bytes_skipped']} bytes "
          f"skipped", file=sys.stderr)


class _Unwrap:
    def __init__(self, modulus: int) -> None:
        from headrig.clock import CounterUnwrapper

        self._u = CounterUnwrapper(modulus)

    def unwrap(self, v: int) -> int:
        return self._u.unwrap(v)
