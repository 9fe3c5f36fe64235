"""Record the bytes a serial device sends, with the time each chunk arrived (``headrig capture``).

For devices whose protocol is unknown (the NEC Tokin MDP-A3U9S) or to keep a reference recording of a
known one. A capture is two files:

* ``FILE.bin``: the received bytes exactly as they came, nothing added, so any tool (``xxd``, a decoder
  someone else writes) reads it;
* ``FILE.bin.times``: a text sidecar, one line per read: ``OFFSET LENGTH UNIX_NS`` (the chunk's byte offset
  in ``FILE.bin``, its length, its host arrival time). Lines starting with ``#`` are comments; the first is
  ``# headrig capture v1`` followed by ``key=value`` lines (``url``, ``baudrate``, ``started_unix_ns``), and
  bytes written to the device (``--send``) are logged as ``# tx UNIX_NS HEX``.

Both files are appended and flushed per chunk, so a capture cut off by a crash or an unplug keeps all
it had. ``headrig decode FORMAT FILE.bin`` uses the sidecar's times when it is there; a plain ``.bin``
without one decodes too (no times). :func:`read_raw_chunks` also reads ``/raw/<device>`` from an MCAP
recording.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from headrig.clock import now_ns
from headrig.errors import ConfigError, HeadrigError, ReplayError

SIDECAR_SUFFIX = ".times"
MAGIC = "# headrig capture v1"


@dataclass(frozen=True, slots=True)
class RawChunk:
    """Bytes as they arrived; ``arrival_ns`` None when the file carries no times (a plain .bin)."""

    data: bytes
    arrival_ns: int | None
    source: str = ""


def sidecar_path(path: str | Path) -> Path:
    p = Path(path)
    return p.with_name(p.name + SIDECAR_SUFFIX)


class CaptureWriter:
    """Appends chunks to ``FILE.bin`` and their offsets and arrival times to ``FILE.bin.times``."""

    def __init__(self, path: str | Path, url: str = "", baudrate: int = 0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._bin = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._times: TextIO = open(sidecar_path(self.path), "w", encoding="ascii")  # noqa: SIM115
        self.offset = 0
        self.chunks = 0
        self._times.write(f"{MAGIC}\n# url={url}\n# baudrate={baudrate}\n# started_unix_ns={now_ns()}\n")
        self._times.flush()

    def write(self, data: bytes, arrival_ns: int) -> None:
        if not data:
            return
        self._bin.write(data)
        self._bin.flush()
        self._times.write(f"{self.offset} {len(data)} {arrival_ns}\n")
        self._times.flush()
        self.offset += len(data)
        self.chunks += 1

    def note_tx(self, data: bytes, t_ns: int) -> None:
        self._times.write(f"# tx {t_ns} {data.hex()}\n")
        self._times.flush()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._bin.close()
        with contextlib.suppress(OSError):
            self._times.close()


def read_capture(path: str | Path) -> Iterator[RawChunk]:
    """Chunks of a ``.bin`` (with its ``.times`` sidecar if present; else one chunk without a time)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ReplayError(f"cannot read {p}: {exc}") from exc
    side = sidecar_path(p)
    if not side.exists():
        if data:
            yield RawChunk(data, None, p.name)
        return
    covered = 0
    for number, line in enumerate(side.read_text(encoding="ascii", errors="replace").splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        try:
            offset, length, t_ns = (int(v) for v in line.split())
        except ValueError:
            raise ReplayError(f"{side}:{number}: expected 'OFFSET LENGTH UNIX_NS', found {line!r}") from None
        if offset != covered:
            raise ReplayError(f"{side}:{number}: chunk at offset {offset}, expected {covered} "
                              "(the sidecar does not belong to this .bin)")
        if offset + length > len(data):
            break  # the .bin was cut off after the sidecar line was written
        yield RawChunk(data[offset:offset + length], t_ns, p.name)
        covered = offset + length
    if covered < len(data):
        yield RawChunk(data[covered:], None, p.name)  # bytes whose time line was lost


def read_raw_chunks(path: str | Path, topic: str | None = None) -> Iterator[RawChunk]:
    """Received bytes from a capture / plain ``.bin``, or from the ``/raw/...`` topics of an MCAP file
    (``topic`` picks one; default every ``/raw/<device>`` receive channel)."""
    p = Path(path)
    if not p.exists():
        raise ReplayError(f"{p} does not exist")
    from headrig.replay import is_mcap

    if not is_mcap(p):
        if topic is not None:
            raise ConfigError(f"--topic applies to MCAP recordings; {p} is a byte file")
        yield from read_capture(p)
        return
    from headrig.messages import RawBytes
    from headrig.replay import LogReader

    reader = LogReader(p)
    topics = [t for t in reader.topics() if t.startswith("/raw/") and not t.endswith("/tx")]
    if topic is not None:
        if topic not in reader.topics():
            raise ReplayError(f"{p} has no topic {topic!r} (raw topics: {', '.join(topics) or 'none'})")
        topics = [topic]
    if not topics:
        raise ReplayError(f"{p} has no /raw/<device> topics to decode")
    for env in reader.messages(topics):
        if isinstance(env.message, RawBytes) and env.message.direction == "rx":
            yield RawChunk(env.message.data, env.log_time_ns, env.topic)


def raw_streams(path: str | Path, topic: str | None = None) -> dict[str, list[RawChunk]]:
    """:func:`read_raw_chunks` grouped by stream (one per ``/raw/<device>`` topic of a recording; a
    byte file is one stream), each in arrival order: devices' bytes must not be decoded interleaved."""
    out: dict[str, list[RawChunk]] = {}
    for chunk in read_raw_chunks(path, topic):
        out.setdefault(chunk.source, []).append(chunk)
    return out


# --------------------------------------------------------------------------- the command


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("url", help="serial port or pyserial URL (/dev/ttyUSB0, socket://host:port, imutwin://...)")
    p.add_argument("-o", "--output", required=True, help="FILE.bin to write (plus FILE.bin.times)")
    p.add_argument("--baudrate", type=int, default=115200)
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--bytes", type=int, default=0, help="stop after this many bytes")
    p.add_argument("--send", action="append", default=[], metavar="HEX",
                   help="bytes to write after opening (hex, repeatable), e.g. a start-streaming command")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")


def main(args: argparse.Namespace) -> int:
    """Record any serial device's bytes with their arrival times: ``headrig capture URL -o FILE.bin``."""
    from headrig.drivers.imu.transport import SerialTransport

    if args.seconds < 0 or args.bytes < 0:
        raise ConfigError("--seconds and --bytes must be >= 0")
    try:
        sends = [bytes.fromhex(h) for h in args.send]
    except ValueError as exc:
        raise ConfigError(f"--send takes hex bytes such as 'FAFF1000F1': {exc}") from exc
    transport = SerialTransport(args.url, args.baudrate, 0.1)
    transport.open()
    writer = CaptureWriter(args.output, args.url, args.baudrate)
    start = time.monotonic()
    last_print = 0.0
    try:
        for payload in sends:
            transport.write(payload)
            writer.note_tx(payload, now_ns())
        while True:
            if args.seconds and time.monotonic() - start >= args.seconds:
                break
            if args.bytes and writer.offset >= args.bytes:
                break
            try:
                data, arrival = transport.read_chunk()
            except HeadrigError as exc:
                print(f"capture stopped: {exc}", file=sys.stderr)
                break
            writer.write(data, arrival)
            if not args.no_progress and time.monotonic() - last_print > 0.5:
                last_print = time.monotonic()
                print(f"\r{writer.offset} bytes in {writer.chunks} chunks, {last_print - start:.1f} s",
                      end="", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        writer.close()
        transport.close()
    if not args.no_progress:
        print(f"\rwrote {writer.offset} bytes in {writer.chunks} chunks to {writer.path} "
              f"(times in {sidecar_path(writer.path).name})", file=sys.stderr)
    return 0
