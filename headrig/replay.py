"""Reading recordings back: decoded headrig messages in log-time order, and replay onto the bus.

:class:`LogReader` opens one recording (one file, or the ordered parts of a split recording) — ours or a
ROS 2 bag from another rig with ros2/cdr channels — and yields :class:`~headrig.bus.Envelope` s of headrig
messages in ``log_time`` order. Left/right images with the same stamp come back as one
:class:`~headrig.messages.StereoFramePair` on the common topic prefix (``/stereo/left/image_raw`` +
``/stereo/right/image_raw`` → ``/stereo``). A cut-off file (power loss, SIGKILL) is read up to the cut, with
a warning, by streaming its records instead of using the missing index.

:class:`Replay` publishes a log onto a bus paced in real time, ×N, or as fast as possible, with topic remapping.
"""

from __future__ import annotations

import heapq
import logging
import struct
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from headrig.bus import Bus, Envelope
from headrig.errors import ReplayError
from headrig.messages import DepthImage, Image, StereoFramePair
from headrig.ros2.codec import Decoder, decodable

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: how far (log time) a cut-off file's records may be out of order; our writer's are within milliseconds
REORDER_WINDOW_NS = 2_000_000_000
#: how long (log time) an image waits for its stereo partner before it is published alone
PAIR_WAIT_NS = 1_000_000_000


def is_mcap(path: str | Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == MCAP_MAGIC
    except OSError:
        return False


@dataclass(frozen=True, slots=True)
class RawRecord:
    """One MCAP message as stored, before decoding."""

    topic: str
    ros_type: str
    schema_encoding: str
    message_encoding: str
    channel_id: int
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    channel_metadata: Mapping[str, str]


@dataclass
class FileContents:
    """What one file holds besides messages (read eagerly: they are small)."""

    path: Path
    truncated: bool = False
    truncation_reason: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    profile: str = ""
    library: str = ""


class _McapFile:
    """One MCAP file, indexed (seeking) or cut off (streamed)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if not path.exists():
            raise ReplayError(f"{path}: no such file")
        if not is_mcap(path):
            raise ReplayError(f"{path}: not an MCAP file (expected magic {MCAP_MAGIC!r})")
        self.contents = FileContents(path)
        self._summary = None
        with open(path, "rb") as fh:
            reader = SeekingReader(fh)
            try:
                self._summary = reader.get_summary()
                header = reader.get_header()
                self.contents.profile, self.contents.library = header.profile, header.library
            except (McapError, struct.error, ValueError, OSError, EOFError) as exc:
                self._summary = None
                self.contents.truncated = True
                self.contents.truncation_reason = "no footer or summary (the file was not closed)"
                log.debug("%s: summary unreadable: %s: %s", path, type(exc).__name__, exc)
            if self._summary is not None:
                try:
                    for rec in reader.iter_metadata():
                        self.contents.metadata[rec.name] = dict(rec.metadata)
                    for att in reader.iter_attachments():
                        self.contents.attachments.append(att)
                except (McapError, struct.error, ValueError, EOFError) as exc:
                    raise ReplayError(f"{path}: metadata/attachment index unreadable: {exc}") from exc
        if self._summary is None:
            # a cut-off file: one streaming pass for metadata/attachments, messages come later
            for rec in self._stream_records():
                if isinstance(rec, Metadata):
                    self.contents.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    self.contents.attachments.append(rec)
            log.info("%s is cut off (%s): reading every complete record up to the cut; "
                        "run `headrig salvage %s` to repair it", path, self.contents.truncation_reason, path)

    @property
    def summary(self) -> Any:
        return self._summary

    def _stream_records(self) -> Iterator[Any]:
        with open(self.path, "rb") as fh:
            reader = StreamReader(fh, validate_crcs=True)
            try:
                yield from reader.records
            except (McapError, struct.error, ValueError, EOFError) as exc:
                if "last complete record" not in self.contents.truncation_reason:
                    self.contents.truncation_reason += f"; last complete record ends before byte {fh.tell()}"
                log.debug("%s: stream ends: %s: %s", self.path, type(exc).__name__, exc)

    def records(self, topics: set[str] | None) -> Iterator[RawRecord]:
        """Messages in log-time order (within a bounded window for a cut-off file)."""
        if self._summary is not None:
            yield from self._indexed(topics)
        else:
            yield from self._reordered(self._streamed(topics))

    def _indexed(self, topics: set[str] | None) -> Iterator[RawRecord]:
        with open(self.path, "rb") as fh:
            reader = SeekingReader(fh, validate_crcs=False)
            try:
                for schema, channel, message in reader.iter_messages(
                        topics=sorted(topics) if topics is not None else None, log_time_order=True):
                    yield _raw(schema, channel, message)
            except (McapError, struct.error, ValueError, EOFError) as exc:
                raise ReplayError(f"{self.path}: corrupt data inside an indexed file: {exc}") from exc

    def _streamed(self, topics: set[str] | None) -> Iterator[RawRecord]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for rec in self._stream_records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                channel = channels.get(rec.channel_id)
                if channel is None or (topics is not None and channel.topic not in topics):
                    continue
                yield _raw(schemas.get(channel.schema_id), channel, rec)

    @staticmethod
    def _reordered(records: Iterable[RawRecord]) -> Iterator[RawRecord]:
        heap: list[tuple[int, int, RawRecord]] = []
        for counter, rec in enumerate(records):
            heapq.heappush(heap, (rec.log_time_ns, counter, rec))
            while heap and heap[0][0] < rec.log_time_ns - REORDER_WINDOW_NS:
                yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]

    def channels(self) -> list[tuple[Channel, Schema | None]]:
        if self._summary is not None:
            return [(c, self._summary.schemas.get(c.schema_id)) for c in self._summary.channels.values()]
        schemas: dict[int, Schema] = {}
        out: dict[int, tuple[Channel, Schema | None]] = {}
        for rec in self._stream_records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                out[rec.id] = (rec, schemas.get(rec.schema_id))
        return list(out.values())


def _raw(schema: Schema | None, channel: Channel, message: Message) -> RawRecord:
    return RawRecord(
        topic=channel.topic, ros_type=schema.name if schema is not None else "",
        schema_encoding=schema.encoding if schema is not None else "",
        message_encoding=channel.message_encoding, channel_id=channel.id,
        log_time_ns=message.log_time, publish_time_ns=message.publish_time, sequence=message.sequence,
        data=message.data, channel_metadata=channel.metadata)


def expand_paths(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """A file, a directory of parts, or a list of files → the MCAP files in recording order."""
    if isinstance(paths, str | Path):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            parts = sorted(p.glob("*.mcap"))
            if not parts:
                raise ReplayError(f"{p}: directory holds no .mcap files")
            out.extend(parts)
        else:
            out.append(p)
    if not out:
        raise ReplayError("no log files given")
    return out


class LogReader:
    """Decoded, time-ordered access to one recording (one file or several parts)."""

    def __init__(self, paths: str | Path | Iterable[str | Path]) -> None:
        self.paths = expand_paths(paths)
        self.files = [_McapFile(p) for p in self.paths]
        self.skipped: Counter[str] = Counter()
        self.decode_errors: Counter[str] = Counter()
        self.warnings: list[str] = []
        for f in self.files:
            if f.contents.truncated:
                self.warnings.append(f"{f.path} is cut off: replaying it up to the cut "
                                     f"({f.contents.truncation_reason.strip('; ')})")

    # ------------------------------------------------------------------ facts

    @property
    def truncated(self) -> bool:
        return any(f.contents.truncated for f in self.files)

    def metadata(self) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        for f in self.files:
            for name, values in f.contents.metadata.items():
                out.setdefault(name, values)
        return out

    def attachments(self) -> list[Attachment]:
        seen: set[tuple[str, bytes]] = set()
        out = []
        for f in self.files:
            for att in f.contents.attachments:
                key = (att.name, att.data)
                if key not in seen:
                    seen.add(key)
                    out.append(att)
        return out

    def topics(self) -> dict[str, str]:
        """MCAP topic → ROS type over every part."""
        out: dict[str, str] = {}
        for f in self.files:
            for channel, schema in f.channels():
                out.setdefault(channel.topic, schema.name if schema is not None else "")
        return out

    # ------------------------------------------------------------------ messages

    def raw_records(self, topics: Iterable[str] | None = None) -> Iterator[RawRecord]:
        """Undecoded messages of every part, merged in log-time order."""
        wanted = set(topics) if topics is not None else None
        streams = [f.records(wanted) for f in self.files]
        if len(streams) == 1:
            yield from streams[0]
        else:
            yield from heapq.merge(*streams, key=lambda r: r.log_time_ns)

    def messages(
        self,
        topics: Iterable[str] | None = None,
        pair_stereo: bool = True,
    ) -> Iterator[Envelope]:
        """Decoded headrig messages in log-time order. ``topics`` filters MCAP topics (a stereo pair's
        image topics are kept together when either is asked for)."""
        all_topics = self.topics()
        wanted: set[str] | None = None
        if topics is not None:
            wanted = set(topics)
            for t in list(wanted):  # asking for "/stereo" means its image topics
                wanted |= {x for x in all_topics if x.startswith(t.rstrip("/") + "/")}
        pairs = _stereo_topic_pairs(all_topics) if pair_stereo else {}
        if wanted is not None:
            for left, (right, _base) in list(pairs.items()):
                if left in wanted or right in wanted:
                    wanted |= {left, right}
        pairer = _StereoPairer(pairs)
        decoder = Decoder()
        registered: set[tuple[str, int]] = set()
        for rec in self.raw_records(wanted):
            if rec.message_encoding != "cdr" or rec.schema_encoding not in ("ros2msg", "ros2idl", ""):
                self.skipped[f"{rec.topic} ({rec.message_encoding}: not ros2/cdr)"] += 1
                continue
            if not decodable(rec.ros_type):
                self.skipped[f"{rec.topic} ({rec.ros_type}: no headrig mapping)"] += 1
                continue
            key = (rec.topic, rec.channel_id)
            if key not in registered:
                registered.add(key)
                decoder.channel(hash(key), rec.topic, rec.ros_type, dict(rec.channel_metadata))
            try:
                msgs = decoder.decode(hash(key), rec.data, rec.log_time_ns, rec.publish_time_ns,
                                      rec.sequence)
            except Exception as exc:  # corrupt payload or foreign schema mismatch: skip, count, go on
                self.decode_errors[rec.topic] += 1
                if self.decode_errors[rec.topic] <= 3:
                    log.warning("cannot decode a %s on %s at %d: %s", rec.ros_type, rec.topic,
                                rec.log_time_ns, exc)
                continue
            for msg in msgs:
                env = Envelope(rec.topic, msg, rec.log_time_ns)
                if isinstance(msg, Image | DepthImage) and rec.topic in pairer.sides:
                    yield from pairer.offer(env)
                else:
                    yield from pairer.flush_older(rec.log_time_ns)
                    yield env
        yield from pairer.flush_all()


def _stereo_topic_pairs(topics: Mapping[str, str]) -> dict[str, tuple[str, str]]:
    """left image topic → (right image topic, bus topic of the pair)."""
    image_types = {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"}
    out = {}
    for topic, ros_type in topics.items():
        if ros_type not in image_types or "/left/" not in topic + "/":
            continue
        i = topic.rfind("/left")
        right = topic[:i] + "/right" + topic[i + len("/left"):]
        if right in topics and topics[right] in image_types:
            out[topic] = (right, topic[:i] or "/stereo")
    return out


class _StereoPairer:
    """Joins left/right Images with equal stamps into StereoFramePairs (time-ordered output)."""

    def __init__(self, pairs: Mapping[str, tuple[str, str]]) -> None:
        self.sides: dict[str, tuple[str, str]] = {}
        for left, (right, base) in pairs.items():
            self.sides[left] = ("left", base)
            self.sides[right] = ("right", base)
        self._pending: dict[tuple[str, int], dict[str, Envelope]] = {}

    def offer(self, env: Envelope) -> Iterator[Envelope]:
        side, base = self.sides[env.topic]
        key = (base, env.message.stamp_ns)
        slot = self._pending.setdefault(key, {})
        slot[side] = env
        if "left" in slot and "right" in slot:
            del self._pending[key]
            yield from self.flush_older(env.log_time_ns)
            left, right = slot["left"], slot["right"]
            lm, rm = left.message, right.message
            if isinstance(lm, Image) and isinstance(rm, Image) and lm.encoding == rm.encoding:
                yield Envelope(base, StereoFramePair(
                    stamp_ns=lm.stamp_ns, left=lm.pixels, right=rm.pixels, encoding=lm.encoding,
                    seq=lm.seq, left_frame_id=lm.frame_id, right_frame_id=rm.frame_id),
                    max(left.log_time_ns, right.log_time_ns))
            else:
                yield left
                yield right
        else:
            yield from self.flush_older(env.log_time_ns)

    def flush_older(self, log_time_ns: int) -> Iterator[Envelope]:
        if not self._pending:
            return
        stale = [k for k, slot in self._pending.items()
                 if min(e.log_time_ns for e in slot.values()) < log_time_ns - PAIR_WAIT_NS]
        for k in sorted(stale, key=lambda k: k[1]):
            yield from sorted(self._pending.pop(k).values(), key=lambda e: e.log_time_ns)

    def flush_all(self) -> Iterator[Envelope]:
        for k in sorted(self._pending, key=lambda k: k[1]):
            yield from sorted(self._pending[k].values(), key=lambda e: e.log_time_ns)
        self._pending.clear()


def read_log(paths: str | Path | Iterable[str | Path], topics: Iterable[str] | None = None) -> Iterator[Envelope]:
    """Shorthand: decoded envelopes of a recording in log-time order."""
    yield from LogReader(paths).messages(topics)


# --------------------------------------------------------------------------- replay onto a bus


@dataclass
class ReplayStats:
    published: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    wall_s: float = 0.0
    skipped: dict[str, int] = field(default_factory=dict)
    decode_errors: dict[str, int] = field(default_factory=dict)
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def log_duration_s(self) -> float:
        if self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        return (self.last_log_time_ns - self.first_log_time_ns) / 1e9


class Replay:
    """Publish a recording onto a bus (or into any callable, e.g. a :class:`~headrig.pipeline.Pipeline`'s
    ``push``) in log-time order.

    ``speed``: 1.0 = real time, N = N× faster, ``None`` = as fast as possible (use a backpressure bus then,
    so no consumer drops). ``remap``: MCAP/bus topic → new topic. ``progress(done_log_ns, total_log_ns)`` is
    called now and then.
    """

    def __init__(
        self,
        bus: Bus | Callable[[Envelope], None],
        paths: str | Path | Iterable[str | Path],
        speed: float | None = None,
        remap: Mapping[str, str] | None = None,
        topics: Iterable[str] | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> None:
        if speed is not None and speed <= 0:
            raise ReplayError(f"replay speed must be > 0, found {speed}")
        self._publish = bus.publish_envelope if isinstance(bus, Bus) else bus
        self.reader = LogReader(paths)
        self.speed = speed
        self.remap = dict(remap or {})
        self.topics = list(topics) if topics is not None else None
        self.progress = progress
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def run(self) -> ReplayStats:
        stats = ReplayStats(truncated=self.reader.truncated, warnings=list(self.reader.warnings))
        span = _log_span(self.reader)
        t_wall0 = time.monotonic()
        log0: int | None = None
        last_progress = 0.0
        for env in self.reader.messages(self.topics):
            if self._stop:
                break
            if log0 is None:
                log0 = env.log_time_ns
                stats.first_log_time_ns = log0
            if self.speed is not None:
                due = t_wall0 + (env.log_time_ns - log0) / 1e9 / self.speed
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            topic = self.remap.get(env.topic, env.topic)
            self._publish(env if topic == env.topic else Envelope(topic, env.message, env.log_time_ns))
            stats.published += 1
            stats.last_log_time_ns = env.log_time_ns
            if self.progress is not None:
                now = time.monotonic()
                if now - last_progress > 0.2:
                    last_progress = now
                    self.progress(env.log_time_ns - (span[0] or log0), (span[1] or 0) - (span[0] or log0))
        stats.wall_s = time.monotonic() - t_wall0
        stats.skipped = dict(self.reader.skipped)
        stats.decode_errors = dict(self.reader.decode_errors)
        if self.progress is not None and span[0] is not None and span[1] is not None:
            self.progress(span[1] - span[0], span[1] - span[0])
        return stats


def _log_span(reader: LogReader) -> tuple[int | None, int | None]:
    starts, ends = [], []
    for f in reader.files:
        s = f.summary
        if s is not None and s.statistics is not None and s.statistics.message_count:
            starts.append(s.statistics.message_start_time)
            ends.append(s.statistics.message_end_time)
    return (min(starts) if starts else None, max(ends) if ends else None)
