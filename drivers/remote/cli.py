"""``headrig decode evdev|evdev32 FILE``: one line (or JSON object) per Linux input event.

FILE holds ``struct input_event`` records: a ``cat /dev/input/eventN > FILE.bin`` dump, a
``headrig capture``, or an MCAP recording's ``/raw/<remote>`` topic. ``evdev`` reads the 24-byte records of
64-bit kernels, ``evdev32`` the 16-byte records of 32-bit ones.
"""

from __future__ import annotations

import json
import sys
from typing import Any, TextIO

from headrig.capture import RawChunk, raw_streams
from headrig.drivers.remote import protocol


def decode_evdev(path: str, as_json: bool = False, out: TextIO = sys.stdout, topic: str | None = None,
                 layout: protocol.Layout = "64") -> int:
    from headrig.replay import is_mcap

    labelled = is_mcap(path)
    for source, chunks in raw_streams(path, topic).items():
        _decode_stream(chunks, source if labelled else None, as_json, out, layout)
    return 0


def _decode_stream(chunks: list[RawChunk], label: str | None, as_json: bool, out: TextIO,
                   layout: protocol.Layout) -> None:
    decoder = protocol.InputEventDecoder(layout)
    decoded: list[tuple[protocol.DecodedEvent, int | None]] = []
    for chunk in chunks:
        decoded.extend((d, chunk.arrival_ns) for d in decoder.feed(chunk.data))
    decoded.extend((d, None) for d in decoder.flush())
    valid = invalid = 0
    for d, arrival in decoded:
        obj: dict[str, Any] = {"topic": label} if label else {}
        obj.update({"offset": d.offset, "valid": d.valid})
        prefix = f"{label} " if label else ""
        if arrival is not None:
            obj["arrival_ns"] = arrival
        if not d.valid or d.event is None:
            invalid += 1
            obj["error"] = d.error
            out.write((json.dumps(obj) if as_json else f"{prefix}@{d.offset} INVALID {d.error}") + "\n")
            continue
        valid += 1
        e = d.event
        obj.update({"time_s": e.time_ns / 1e9, "sec": e.sec, "usec": e.usec, "type": e.type_name,
                    "type_code": e.type, "code": e.code, "name": e.code_name, "value": e.value})
        text = f"{prefix}{e.sec}.{e.usec:06d} {e.type_name:<6} {e.code_name:<18} {e.value}"
        out.write((json.dumps(obj) if as_json else text) + "\n")
    stats = decoder.framer.framer.stats()
    where = f" on {label}" if label else ""
    print(f"evdev{where}: {valid} events, {invalid} invalid records, {stats['bytes_skipped']} bytes skipped",
          file=sys.stderr)


def decode_evdev32(path: str, as_json: bool = False, out: TextIO = sys.stdout, topic: str | None = None) -> int:
    return decode_evdev(path, as_json, out, topic, "32")
