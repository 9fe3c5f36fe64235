"""``headrig decode urg FILE [--json]``: every SCIP reply in a raw byte stream, checked and decoded.

FILE is a raw capture (``.bin``: the bytes as the sensor sent them, e.g. from ``spy://`` or a
``/raw/<device>`` dump) or an MCAP whose ``/raw/...`` topics hold URG bytes (each such topic is decoded on
its own; host→sensor ``/raw/<device>/tx`` topics are skipped). With ``--json`` one JSON object per reply, one
per line (keys: ``echo``, ``status``, ``valid``, ``error``, ``timestamp_ms``, ``first_step``, ``last_step``,
``cluster``, ``ranges_mm`` (raw integers, error codes included; null unless valid), ``checksum_errors``,
``fields`` for VV/PP/II, and ``offset`` / ``junk_before`` in bytes); otherwise one line per reply and a
summary. Exit status 0 when the file could be read, whatever it held.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from headrig.errors import HeadrigError, ReplayError

from .protocol import Framer, Reply, status_meaning

MCAP_MAGIC = b"\x89MCAP0\r\n"


def iter_replies(data: bytes) -> Iterator[tuple[int, int, Reply]]:
    """(offset, junk bytes skipped just before, reply) for every reply in a complete byte stream."""
    framer = Framer()
    window = 4 * framer.max_reply_bytes  # a reply (and its terminator) always fits in one window
    pos = junk = 0
    n = len(data)
    while pos < n:
        consumed, reply = framer.next_reply(data[pos:pos + window], final=pos + window >= n)
        if consumed == 0:
            break
        if reply is None:
            junk += consumed
        else:
            yield pos, junk, reply
            junk = 0
        pos += consumed


def _summary_line(reply: Reply) -> str:
    head = f"{reply.echo.text[:24]:<24} {reply.status or '--':>2} "
    if not reply.valid:
        return head + f"INVALID  {reply.error}"
    parts = ["ok     "]
    if reply.timestamp_ms is not None:
        parts.append(f"t={reply.timestamp_ms} ms")
    if reply.values is not None and reply.scan is not None:
        s = reply.scan
        codes = int((reply.values < 20).sum())
        parts.append(f"steps {s.first_step}..{s.last_step} cluster {s.effective_cluster}: "
                     f"{len(reply.values)} values ({codes} error codes), "
                     f"{int(reply.values.min()) if len(reply.values) else 0}..{int(reply.values.max()) if len(reply.values) else 0}")
    if reply.fields:
        parts.append(" ".join(f"{k}={v}" for k, v in reply.fields.items()))
    if reply.error:
        parts.append(f"({reply.error})")
    elif reply.status and reply.status not in ("00", "99"):
        parts.append(f"({status_meaning(reply.command, reply.status)})")
    if not reply.terminated:
        parts.append("[unterminated]")
    return head + "  ".join(parts)


def decode_bytes(data: bytes, as_json: bool, out: IO[str], source: str = "") -> dict[str, int]:
    """Print every reply in ``data``; return counts (replies, valid, invalid, junk_bytes, unterminated)."""
    counts = {"replies": 0, "valid": 0, "invalid": 0, "junk_bytes": 0, "unterminated": 0, "bytes": len(data)}
    end = 0
    for offset, junk, reply in iter_replies(data):
        counts["replies"] += 1
        counts["valid" if reply.valid else "invalid"] += 1
        counts["junk_bytes"] += junk
        counts["unterminated"] += 0 if reply.terminated else 1
        end = offset + len(reply.raw)
        if as_json:
            record: dict[str, Any] = reply.to_json_dict()
            record["offset"] = offset
            record["junk_before"] = junk
            if source:
                record["source"] = source
            out.write(json.dumps(record) + "\n")
        else:
            out.write(f"@{offset:<8} {_summary_line(reply)}\n")
    counts["junk_bytes"] += len(data) - end  # after the last reply
    return counts


def raw_streams_from_mcap(path: Path, topic: str | None = None) -> list[tuple[str, bytes]]:
    """(topic, concatenated received bytes) of every ``/raw/...`` topic of a recording (or just ``topic``)."""
    from headrig.messages import RawBytes
    from headrig.replay import LogReader

    reader = LogReader(path)
    names = [t for t in reader.topics() if t.startswith("/raw/") and not t.endswith("/tx")]
    if topic is not None:
        if topic not in reader.topics():
            raise ReplayError(f"{path}: no topic {topic!r} (raw topics: {', '.join(names) or 'none'})")
        names = [topic]
    if not names:
        raise ReplayError(f"{path}: no /raw/... topic in this recording (was it recorded with raw bytes on?)")
    chunks: dict[str, list[bytes]] = {n: [] for n in names}
    for env in reader.messages(names, pair_stereo=False):
        msg = env.message
        if isinstance(msg, RawBytes) and msg.direction == "rx":
            chunks[env.topic].append(msg.data)
    return [(n, b"".join(c)) for n, c in chunks.items()]


def decode_file(path: str | Path, as_json: bool = False, out: IO[str] | None = None,
                topic: str | None = None) -> int:
    """The ``headrig decode urg`` entry point (registry DECODERS); ``topic`` picks one ``/raw/...`` topic of
    an MCAP."""
    out = out or sys.stdout
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise ReplayError(f"cannot read {p}: {exc.strerror or exc}") from exc
    if head == MCAP_MAGIC:
        streams = raw_streams_from_mcap(p, topic)
    else:
        if topic is not None:
            raise ReplayError(f"{p} is a raw byte stream, not an MCAP: --topic does not apply")
        streams = [("", p.read_bytes())]
    for name, raw in streams:
        counts = decode_bytes(raw, as_json, out, name)
        if not as_json:
            where = f"{name}: " if name else ""
            out.write(f"{where}{counts['replies']} replies ({counts['valid']} valid, {counts['invalid']} invalid), "
                      f"{counts['junk_bytes']} junk bytes, {counts['unterminated']} unterminated, "
                      f"{counts['bytes']} bytes\n")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="raw URG bytes (.bin) or an MCAP with /raw/<device> topics")
    parser.add_argument("--json", action="store_true", help="one JSON object per reply, one per line")
    parser.add_argument("--topic", help="the /raw/... topic of an MCAP to decode (default: all of them)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="headrig decode urg", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return decode_file(args.file, args.json, topic=args.topic)
    except HeadrigError as exc:
        print(f"headrig decode urg: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
