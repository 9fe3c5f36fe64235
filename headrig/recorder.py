"""MCAP recording: a ROS 2-profile writer for bus envelopes, and the live recorder around it.

* :class:`McapLogWriter` writes one file: profile ``ros2``, encoding ``cdr``, ``ros2msg`` schemas, channels
  registered on first use with ``offered_qos_profiles``; ``log_time`` = host arrival time, ``publish_time`` =
  ``stamp_ns``, ``sequence`` = the device counter. The file is written as ``NAME.mcap.active`` and renamed to
  ``NAME.mcap`` when finished, so watchers (Foxglove Agent, uploaders) never pick up a partial file.
* :class:`Recorder` subscribes to the bus and owns one writer thread: 1 MiB zstd chunks, a flush + fsync about
  every second (a crash loses at most ~1 s), files split by duration and by size, each part self-contained
  (schemas, latched ``/tf_static`` and camera_info, attachments, metadata records ``recording`` and
  ``foxglove``). A write error (full disk) stops recording with a clear message; closed parts stay valid.
* :func:`write_log` writes a finite stream of envelopes to a file (simulator, snapshots, tests).
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import logging
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer

import headrig
from headrig.bus import Bus, Envelope, Subscription
from headrig.clock import monotonic_ns, now_ns
from headrig.config import RecorderConfig
from headrig.errors import DiskFullError, RecordingError
from headrig.messages import DIAG_ERROR, DIAG_OK, DIAG_WARN, DiagnosticStatus
from headrig.ros2.codec import Encoded, EncodeOptions, encode, qos_profile_yaml, schema_text

# Topic of the in-queue record/pause marker; no bus topic can start with NUL.
_RECORDING_SWITCH = "\x00recorder:recording"

log = logging.getLogger(__name__)

ACTIVE_SUFFIX = ".active"
LIBRARY = f"headrig {headrig.__version__}"


@dataclass(frozen=True, slots=True)
class Attachment:
    """A file stored in the recording (calibration, rig config): MCAP attachment record."""

    name: str
    media_type: str
    data: bytes
    create_time_ns: int = 0


class _LeveledZstd:
    """Stands in for the ``zstandard`` module inside ``mcap.writer`` so chunks compress at a chosen level.

    mcap's Python writer always calls ``zstandard.compress(data)`` (level 3) and has no level option. On this
    data level 3 runs at ~200 MB/s and level 1 at ~1000 MB/s for nearly the same ratio (1.14 vs 1.17 on noisy
    VGA frames), which is the difference between a fifth of a core and a few percent for a VGA stereo rig.
    Everything else is delegated to the real module; compressors are per thread (they are not thread-safe).
    """

    def __init__(self, module: Any, level: int) -> None:
        self._module = module
        self.level = level
        self._local = threading.local()

    def compress(self, data: bytes) -> bytes:
        comp = getattr(self._local, "compressor", None)
        if comp is None or getattr(self._local, "level", None) != self.level:
            comp = self._module.ZstdCompressor(level=self.level)
            self._local.compressor, self._local.level = comp, self.level
        return comp.compress(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._module, name)


def set_zstd_level(level: int) -> None:
    """Chunk compression level for every MCAP file this process writes (default 1)."""
    import mcap.writer as mcap_writer

    current = mcap_writer.zstandard
    if isinstance(current, _LeveledZstd):
        current.level = level
    elif current is not None:
        mcap_writer.zstandard = _LeveledZstd(current, level)  # type: ignore[assignment]


set_zstd_level(1)


def _is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


class McapLogWriter:
    """One MCAP file of bus envelopes. Not thread-safe: one thread writes (the recorder's)."""

    def __init__(
        self,
        path: str | Path,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        encode_options: EncodeOptions | None = None,
        use_active_suffix: bool = True,
        fsync: bool = True,
    ) -> None:
        self.final_path = Path(path)
        self.path = (self.final_path.with_name(self.final_path.name + ACTIVE_SUFFIX)
                     if use_active_suffix else self.final_path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fsync = fsync
        self._file: io.BufferedWriter = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        compression_type = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}.get(compression)
        if compression_type is None:
            raise RecordingError(f"compression must be 'zstd' or 'none', found {compression!r}")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression_type)
        self._writer.start(profile=Profile.ROS2, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._encode_options = encode_options or EncodeOptions()
        self.message_counts: Counter[str] = Counter()
        self.first_log_time_ns: int | None = None
        self.last_log_time_ns: int | None = None
        self.closed = False
        self.encode_errors: Counter[str] = Counter()

    # ------------------------------------------------------------------ writing

    def _channel_id(self, enc: Encoded) -> int:
        key = (enc.topic, enc.ros_type)
        cid = self._channels.get(key)
        if cid is None:
            sid = self._schemas.get(enc.ros_type)
            if sid is None:
                sid = self._writer.register_schema(enc.ros_type, SchemaEncoding.ROS2,
                                                   schema_text(enc.ros_type).encode())
                self._schemas[enc.ros_type] = sid
            metadata = {"offered_qos_profiles": qos_profile_yaml(enc.latched)}
            metadata.update(dict(enc.channel_metadata))
            cid = self._writer.register_channel(enc.topic, MessageEncoding.CDR, sid, metadata)
            self._channels[key] = cid
        return cid

    def write_encoded(self, enc: Encoded, log_time_ns: int) -> int:
        """Write one already-encoded message; returns its payload size."""
        cid = self._channel_id(enc)
        self._writer.add_message(cid, log_time=int(log_time_ns), data=enc.data,
                                 publish_time=int(enc.publish_time_ns), sequence=enc.sequence)
        self.message_counts[enc.topic] += 1
        if self.first_log_time_ns is None or log_time_ns < self.first_log_time_ns:
            self.first_log_time_ns = log_time_ns
        if self.last_log_time_ns is None or log_time_ns > self.last_log_time_ns:
            self.last_log_time_ns = log_time_ns
        return len(enc.data)

    def encode(self, envelope: Envelope) -> list[Encoded]:
        return encode(envelope.topic, envelope.message, self._encode_options)

    def write(self, envelope: Envelope) -> list[Encoded]:
        """Encode and write a bus envelope; returns what was written (for latching)."""
        encoded = self.encode(envelope)
        for enc in encoded:
            self.write_encoded(enc, envelope.log_time_ns)
        return encoded

    def add_attachment(self, attachment: Attachment, log_time_ns: int | None = None) -> None:
        self._writer.add_attachment(create_time=attachment.create_time_ns,
                                    log_time=now_ns() if log_time_ns is None else log_time_ns,
                                    name=attachment.name, media_type=attachment.media_type,
                                    data=attachment.data)

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def flush(self) -> None:
        """Close the open chunk and push the bytes to disk, so a crash loses nothing before this point."""
        self._writer.flush()
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    @property
    def bytes_written(self) -> int:
        return self._file.tell()

    def close(self) -> Path:
        """Write the summary and footer, fsync, rename ``.active`` → ``.mcap``; returns the final path."""
        if self.closed:
            return self.final_path
        self.closed = True
        try:
            self._writer.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()
        if self.path != self.final_path:
            os.replace(self.path, self.final_path)
            if self._fsync:
                _fsync_dir(self.final_path.parent)
        return self.final_path

    def abandon(self) -> None:
        """Close the file handle without finishing (after a write error); the ``.active`` file stays."""
        self.closed = True
        with contextlib.suppress(OSError):
            self._file.close()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_log(
    path: str | Path,
    envelopes: Iterable[Envelope],
    metadata: Mapping[str, Mapping[str, Any]] | None = None,
    attachments: Iterable[Attachment] = (),
    compression: str = "zstd",
    image_format: str = "raw",
    fsync: bool = False,
) -> Path:
    """Write a finite stream of envelopes (in log-time order) to one MCAP file; returns its path."""
    writer = McapLogWriter(path, compression=compression, encode_options=EncodeOptions(image_format),
                           fsync=fsync)
    try:
        for name, values in (metadata or {}).items():
            writer.add_metadata(name, values)
        for att in attachments:
            writer.add_attachment(att)
        for env in envelopes:
            writer.write(env)
        return writer.close()
    except BaseException:
        writer.abandon()
        raise


# --------------------------------------------------------------------------- the live recorder


@dataclass
class RecorderStats:
    files: list[Path] = field(default_factory=list)
    messages: int = 0
    payload_bytes: int = 0
    encode_errors: int = 0
    #: CPU time of the writer thread (encoding, compression, writing, fsync)
    cpu_s: float = 0.0


class Recorder:
    """Records the bus to split MCAP files from its own writer thread.

    ``static_messages`` is called at the start of every part for latched (topic, message) pairs such as
    ``/tf_static``; messages whose ROS mapping is latched (camera_info, static TF) seen on the bus are also
    repeated at the start of each part. ``attachments`` and ``metadata`` go into every part.
    """

    def __init__(
        self,
        bus: Bus,
        config: RecorderConfig,
        rig_name: str = "headrig",
        static_messages: Callable[[], list[tuple[str, Any]]] | None = None,
        attachments: Iterable[Attachment] = (),
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        session_name: str | None = None,
        writer_factory: Callable[..., McapLogWriter] = McapLogWriter,
    ) -> None:
        self.bus = bus
        self.config = config
        self.rig_name = rig_name
        self._static_messages = static_messages or (lambda: [])
        self.attachments = list(attachments)
        self.metadata = {k: dict(v) for k, v in (metadata or {}).items()}
        self.session_name = session_name or time.strftime("%Y%m%d-%H%M%S", time.localtime())
        self._writer_factory = writer_factory
        self.output_dir = Path(config.output_dir)
        self.stats = RecorderStats()
        self.error: RecordingError | None = None
        self._writer: McapLogWriter | None = None
        self._part = 0
        self._part_started_log_ns: int | None = None
        self._latched: dict[str, Envelope] = {}
        self._sub: Subscription | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._recording = threading.Event()
        # What the writer thread applies: the record/pause switch travels through the queue, so messages
        # published before a pause are still written and those published after it are not.
        self._writing = False
        self._lock = threading.Lock()
        self._last_flush_mono = 0
        self.on_error: Callable[[RecordingError], None] | None = None

    # ------------------------------------------------------------------ control

    def start(self, recording: bool = True) -> Recorder:
        """Subscribe to the bus and start the writer thread (``recording=False``: armed, not writing)."""
        self._sub = self.bus.subscribe("recorder", self.config.topics, maxsize=self.config.queue_size)
        if recording:
            self._recording.set()
        self._writing = recording
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 30.0) -> list[Path]:
        """Drain the queue, close the current part; returns every file written."""
        self._stop.set()
        if self._sub is not None:
            self._sub.close()
        if self._thread is not None:
            self._thread.join(timeout)
        return list(self.stats.files)

    @property
    def recording(self) -> bool:
        return self._recording.is_set()

    def set_recording(self, on: bool) -> None:
        """Start or pause writing (the remote's record button); pausing closes the current part."""
        if on:
            self._recording.set()
        else:
            self._recording.clear()
        if self._sub is None:
            self._writing = on
        else:
            self._sub.inject(Envelope(_RECORDING_SWITCH, on, now_ns()))

    def toggle_recording(self) -> bool:
        self.set_recording(not self.recording)
        return self.recording

    @property
    def current_path(self) -> Path | None:
        w = self._writer
        return w.path if w is not None and not w.closed else None

    # ------------------------------------------------------------------ thread

    def _excluded(self, topic: str) -> bool:
        import fnmatch

        return any(fnmatch.fnmatchcase(topic, p) for p in self.config.exclude_topics)

    def _run(self) -> None:
        assert self._sub is not None
        excluded_cache: dict[str, bool] = {}
        cpu0 = time.thread_time()
        try:
            while True:
                batch = self._sub.get_many(256, timeout=0.2)
                if not batch:
                    if self._sub.closed and self._sub.pending() == 0:
                        break
                    self._housekeeping(None)
                    continue
                for envelope in batch:
                    if envelope.topic == _RECORDING_SWITCH:
                        self._writing = bool(envelope.message)
                        if not self._writing:
                            self._close_part()
                        continue
                    ex = excluded_cache.get(envelope.topic)
                    if ex is None:
                        ex = excluded_cache[envelope.topic] = self._excluded(envelope.topic)
                    if not ex:
                        self._handle(envelope)
                        self._housekeeping(envelope.log_time_ns)
        except RecordingError as exc:
            self._fail(exc)
        finally:
            self._close_part()
            self.stats.cpu_s = time.thread_time() - cpu0

    def _handle(self, envelope: Envelope) -> None:
        if not self._writing:
            self._remember_latched(envelope, None)
            return
        writer = self._ensure_writer(envelope.log_time_ns)
        try:
            encoded = writer.encode(envelope)
        except (TypeError, ValueError) as exc:
            self.stats.encode_errors += 1
            writer.encode_errors[envelope.topic] += 1
            if self.stats.encode_errors <= 5:
                log.error("recorder: cannot encode %s on %s: %s", type(envelope.message).__name__,
                          envelope.topic, exc)
            return
        try:
            for enc in encoded:
                self.stats.payload_bytes += writer.write_encoded(enc, envelope.log_time_ns)
        except OSError as exc:
            raise self._write_error(exc) from exc
        self.stats.messages += 1
        self._remember_latched(envelope, encoded)

    def _remember_latched(self, envelope: Envelope, encoded: list[Encoded] | None) -> None:
        if encoded is None:
            try:
                encoded = encode(envelope.topic, envelope.message)
            except (TypeError, ValueError):
                return
        if any(e.latched for e in encoded):
            self._latched[envelope.topic] = envelope

    def _write_error(self, exc: OSError) -> RecordingError:
        path = self._writer.path if self._writer is not None else self.output_dir
        if _is_disk_full(exc):
            return DiskFullError(f"recording stopped: disk full while writing {path} ({exc.strerror}); "
                                 f"closed parts are valid, the partial part can be salvaged")
        return RecordingError(f"recording stopped: cannot write {path}: {exc}")

    def _fail(self, exc: RecordingError) -> None:
        self.error = exc
        log.error("%s", exc)
        self._recording.clear()
        self._writing = False
        if self._writer is not None:
            self._writer.abandon()
            self._writer = None
        if self._sub is not None:
            self._sub.close()
        if self.on_error is not None:
            self.on_error(exc)

    def _housekeeping(self, log_time_ns: int | None) -> None:
        writer = self._writer
        if writer is None:
            return
        mono = monotonic_ns()
        try:
            if mono - self._last_flush_mono >= self.config.flush_interval_s * 1e9:
                self._last_flush_mono = mono
                writer.flush() if self.config.fsync else writer._writer.flush()
            too_long = (log_time_ns is not None and self._part_started_log_ns is not None
                        and log_time_ns - self._part_started_log_ns >= self.config.split_duration_s * 1e9)
            too_big = writer.bytes_written >= self.config.split_size_mb * 1e6
            if too_long or too_big:
                self._close_part()
        except OSError as exc:
            raise self._write_error(exc) from exc

    def _part_path(self) -> Path:
        return self.output_dir / f"{self.config.prefix}_{self.session_name}_{self._part:03d}.mcap"

    def _ensure_writer(self, log_time_ns: int) -> McapLogWriter:
        if self._writer is not None:
            return self._writer
        path = self._part_path()
        try:
            writer = self._writer_factory(
                path, compression=self.config.compression, chunk_size=self.config.chunk_size_kib * 1024,
                encode_options=EncodeOptions(self.config.image_format), fsync=self.config.fsync)
            self._writer = writer
            writer.add_metadata("recording", self._recording_metadata())
            writer.add_metadata("foxglove", {"deviceName": self.rig_name, "deviceId": self.rig_name})
            for name, values in self.metadata.items():
                writer.add_metadata(name, values)
            for att in self.attachments:
                writer.add_attachment(att, log_time_ns)
            for topic, message in self._static_messages():
                writer.write(Envelope(topic, message, log_time_ns))
            for env in self._latched.values():
                writer.write(Envelope(env.topic, env.message, log_time_ns))
        except OSError as exc:
            raise self._write_error(exc) from exc
        self._part_started_log_ns = log_time_ns
        self._last_flush_mono = monotonic_ns()
        log.info("recording to %s", writer.path)
        return writer

    def _recording_metadata(self) -> dict[str, str]:
        return {
            "headrig_version": headrig.__version__,
            "rig": self.rig_name,
            "session": self.session_name,
            "part": str(self._part),
            "host": socket.gethostname(),
            "started_ns": str(now_ns()),
            "split_duration_s": str(self.config.split_duration_s),
            "split_size_mb": str(self.config.split_size_mb),
            "image_format": self.config.image_format,
            "compression": self.config.compression,
            "ros_distro": "humble",
        }

    def _close_part(self) -> None:
        writer = self._writer
        if writer is None:
            return
        self._writer = None
        self._part += 1
        try:
            path = writer.close()
        except OSError as exc:
            writer.abandon()
            err = self._write_error(exc)
            self.error = err
            log.error("%s", err)
            if self.on_error is not None:
                self.on_error(err)
            return
        self.stats.files.append(path)
        log.info("closed %s (%d messages)", path, sum(writer.message_counts.values()))

    # ------------------------------------------------------------------ health

    def diagnostic_status(self) -> DiagnosticStatus:
        drops = self._sub.total_drops() if self._sub is not None else 0
        pending = self._sub.pending() if self._sub is not None else 0
        if self.error is not None:
            level, message = DIAG_ERROR, str(self.error)
        elif drops:
            level, message = DIAG_WARN, f"{drops} messages dropped (writer too slow)"
        else:
            level, message = DIAG_OK, "recording" if self.recording else "paused"
        values = [
            ("recording", str(self.recording).lower()),
            ("file", str(self.current_path or "")),
            ("files_closed", str(len(self.stats.files))),
            ("messages", str(self.stats.messages)),
            ("payload_bytes", str(self.stats.payload_bytes)),
            ("queue", str(pending)),
            ("drops", str(drops)),
            ("encode_errors", str(self.stats.encode_errors)),
        ]
        if self._sub is not None:
            values += [(f"drops.{t}", str(n)) for t, n in sorted(self._sub.drops.items())]
        return DiagnosticStatus("headrig/recorder", level, message, "recorder", tuple(values))

    def summary_json(self) -> str:
        return json.dumps({"files": [str(p) for p in self.stats.files], "messages": self.stats.messages,
                           "drops": self._sub.total_drops() if self._sub else 0})
