"""Salvage: turn a cut-off recording (power loss, SIGKILL, full disk) into a valid indexed MCAP.

The input is read record by record from the start; every complete record — schemas, channels, messages of
every complete chunk whose CRC checks, attachments, metadata — is re-written through a fresh writer, which
rebuilds chunks, message indexes, the summary and CRCs. Reading stops at the first incomplete or corrupt
record, so the output's messages are exactly a prefix of the original's, in file order: none corrupt, none
invented. (Like ``mcap recover``, which is not installable from PyPI.)
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from headrig.errors import ReplayError
from headrig.recorder import ACTIVE_SUFFIX, LIBRARY
from headrig.replay import MCAP_MAGIC


@dataclass(frozen=True, slots=True)
class SalvageReport:
    source: Path
    output: Path
    messages: int
    channels: int
    attachments: int
    metadata: int
    bytes_read: int
    source_bytes: int
    complete: bool
    stop_reason: str

    @property
    def lost_bytes(self) -> int:
        return self.source_bytes - self.bytes_read

    def describe(self) -> str:
        state = "complete file re-indexed" if self.complete else f"stopped at byte {self.bytes_read} of " \
            f"{self.source_bytes}: {self.stop_reason}"
        return (f"salvaged {self.messages} messages on {self.channels} channels, {self.attachments} "
                f"attachments, {self.metadata} metadata records from {self.source} into {self.output} "
                f"({state})")


def default_output(source: Path) -> Path:
    name = source.name
    if name.endswith(".mcap" + ACTIVE_SUFFIX):
        return source.with_name(name[: -len(ACTIVE_SUFFIX)])
    if name.endswith(".mcap"):
        return source.with_name(name[: -len(".mcap")] + ".salvaged.mcap")
    return source.with_name(name + ".salvaged.mcap")


def salvage(source: str | Path, output: str | Path | None = None, compression: str = "zstd") -> SalvageReport:
    """Re-write every complete record of ``source`` into ``output`` (default: ``X.mcap.active`` → ``X.mcap``,
    ``X.mcap`` → ``X.salvaged.mcap``). The output is written beside as ``.tmp`` and renamed when done."""
    src = Path(source)
    if not src.exists():
        raise ReplayError(f"{src}: no such file")
    with open(src, "rb") as fh:
        if fh.read(8) != MCAP_MAGIC:
            raise ReplayError(f"{src}: not an MCAP file (expected magic {MCAP_MAGIC!r}); nothing to salvage")
    dst = Path(output) if output is not None else default_output(src)
    if dst.resolve() == src.resolve():
        raise ReplayError(f"salvage output {dst} would overwrite its input")
    tmp = dst.with_name(dst.name + ".tmp")
    size = src.stat().st_size
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    counts = {"messages": 0, "attachments": 0, "metadata": 0}
    complete = False
    reason = ""
    good_offset = 8
    with open(src, "rb") as fin, open(tmp, "wb") as fout:
        writer = Writer(fout, compression={"zstd": CompressionType.ZSTD,
                                           "none": CompressionType.NONE}[compression])
        started = False
        reader = StreamReader(fin, emit_chunks=True, validate_crcs=False)
        records = reader.records
        try:
            for record in records:
                if not started:
                    profile = "ros2"
                    from mcap.records import Header

                    if isinstance(record, Header):
                        profile = record.profile
                    writer.start(profile=profile, library=LIBRARY)
                    started = True
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except CRCValidationError as exc:
                        reason = f"chunk at byte {good_offset} fails its CRC ({exc})"
                        break
                    for rec in inner:
                        _copy(rec, writer, schema_map, channel_map, counts)
                else:
                    if isinstance(record, Footer):
                        complete = True
                        good_offset = fin.tell()
                        break
                    if not isinstance(record, DataEnd):
                        _copy(record, writer, schema_map, channel_map, counts)
                good_offset = fin.tell()
        except (McapError, struct.error, ValueError, EOFError, MemoryError) as exc:
            reason = f"record after byte {good_offset} is incomplete or corrupt ({type(exc).__name__}: {exc})"
        if not started:
            writer.start(profile="ros2", library=LIBRARY)
        if not complete and not reason:
            reason = "file ends without a footer"
        writer.finish()
        fout.flush()
        os.fsync(fout.fileno())
    os.replace(tmp, dst)
    return SalvageReport(src, dst, counts["messages"], len(channel_map), counts["attachments"],
                         counts["metadata"], good_offset, size, complete, reason)


def _copy(record: object, writer: Writer, schema_map: dict[int, int], channel_map: dict[int, int],
          counts: dict[str, int]) -> None:
    if isinstance(record, Schema):
        if record.id not in schema_map:
            schema_map[record.id] = writer.register_schema(record.name, record.encoding, record.data)
    elif isinstance(record, Channel):
        if record.id not in channel_map:
            sid = schema_map.get(record.schema_id, 0) if record.schema_id else 0
            channel_map[record.id] = writer.register_channel(record.topic, record.message_encoding, sid,
                                                             dict(record.metadata))
    elif isinstance(record, Message):
        cid = channel_map.get(record.channel_id)
        if cid is None:
            return  # a message whose channel was never seen cannot be interpreted
        writer.add_message(cid, record.log_time, record.data, record.publish_time, record.sequence)
        counts["messages"] += 1
    elif isinstance(record, Attachment):
        writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
        counts["attachments"] += 1
    elif isinstance(record, Metadata):
        writer.add_metadata(record.name, dict(record.metadata))
        counts["metadata"] += 1


def salvage_active_files(directory: str | Path) -> list[SalvageReport]:
    """Salvage every leftover ``*.mcap.active`` in ``directory`` (what a crashed run left behind).

    A salvaged file replaces its ``.active``; a file with nothing salvageable is renamed ``.corrupt`` so it
    is neither lost nor retried forever.
    """
    out: list[SalvageReport] = []
    d = Path(directory)
    if not d.is_dir():
        return out
    for active in sorted(d.glob("*.mcap" + ACTIVE_SUFFIX)):
        try:
            report = salvage(active)
        except ReplayError:
            active.rename(active.with_name(active.name + ".corrupt"))
            continue
        active.unlink()
        out.append(report)
    return out
