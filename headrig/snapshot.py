"""Snapshot mode, like rosbag2's: keep the last N seconds of the bus in memory, dump them on demand.

:class:`SnapshotBuffer` holds envelopes in arrival order and forgets those older than ``duration_s``
(by log time) or beyond ``max_bytes`` (images make 30 s of a stereo rig hundreds of MB; the cap keeps the
daemon's memory bounded and the snapshot then covers less time, which :meth:`SnapshotBuffer.stats`
reports). Latched messages (``/tf_static``, camera_info) are kept however old, since a snapshot without
them cannot be interpreted. :meth:`SnapshotBuffer.dump` writes the buffered envelopes to their own MCAP
file with the spine's writer (:func:`headrig.recorder.write_log`).
"""

from __future__ import annotations

import fnmatch
import threading
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headrig.bus import Envelope

DEFAULT_LATCHED = ("/tf_static", "*/camera_info")
_ARRAY_FIELDS = ("pixels", "left", "right", "depth", "ranges_mm", "intensities", "error_codes", "points_m",
                 "colors_rgb")
_OVERHEAD_BYTES = 256


def approximate_size(message: Any) -> int:
    """Bytes a message holds, roughly: its arrays and byte strings plus a fixed overhead."""
    size = _OVERHEAD_BYTES
    for name in _ARRAY_FIELDS:
        value = getattr(message, name, None)
        if isinstance(value, np.ndarray):
            size += value.nbytes
    data = getattr(message, "data", None)
    if isinstance(data, bytes | bytearray):
        size += len(data)
    return size


@dataclass(frozen=True)
class SnapshotStats:
    messages: int
    bytes: int
    covered_s: float
    latched: int
    evicted_for_memory: int


class SnapshotBuffer:
    """Ring buffer of the last ``duration_s`` of envelopes (see the module docstring). Thread-safe."""

    def __init__(self, duration_s: float, max_bytes: int = 512 * 1024 * 1024,
                 latched_topics: Iterable[str] = DEFAULT_LATCHED, exclude_topics: Iterable[str] = ()) -> None:
        if duration_s <= 0:
            raise ValueError(f"snapshot duration must be > 0 s, found {duration_s}")
        self.duration_ns = int(duration_s * 1e9)
        self.max_bytes = int(max_bytes)
        self.latched_patterns = tuple(latched_topics)
        self.exclude_patterns = tuple(exclude_topics)
        self._items: deque[tuple[Envelope, int]] = deque()
        self._bytes = 0
        self._latched: dict[str, Envelope] = {}
        self._lock = threading.Lock()
        self._topic_kind: dict[str, str] = {}
        self.evicted_for_memory = 0

    def _kind(self, topic: str) -> str:
        kind = self._topic_kind.get(topic)
        if kind is None:
            if any(fnmatch.fnmatchcase(topic, p) for p in self.exclude_patterns):
                kind = "exclude"
            elif any(fnmatch.fnmatchcase(topic, p) for p in self.latched_patterns):
                kind = "latched"
            else:
                kind = "window"
            self._topic_kind[topic] = kind
        return kind

    def add(self, envelope: Envelope) -> None:
        kind = self._kind(envelope.topic)
        if kind == "exclude":
            return
        if kind == "latched" or getattr(envelope.message, "static", False):
            with self._lock:
                self._latched[envelope.topic] = envelope
            return
        size = approximate_size(envelope.message)
        with self._lock:
            self._items.append((envelope, size))
            self._bytes += size
            newest = envelope.log_time_ns
            items = self._items
            while items and newest - items[0][0].log_time_ns > self.duration_ns:
                self._bytes -= items.popleft()[1]
            while self._bytes > self.max_bytes and len(items) > 1:
                self._bytes -= items.popleft()[1]
                self.evicted_for_memory += 1

    def envelopes(self) -> list[Envelope]:
        """Latched messages, then the window, in log-time order."""
        with self._lock:
            window = [e for e, _ in self._items]
            latched = list(self._latched.values())
        window.sort(key=lambda e: e.log_time_ns)
        return latched + window

    def stats(self) -> SnapshotStats:
        with self._lock:
            covered = ((self._items[-1][0].log_time_ns - self._items[0][0].log_time_ns) / 1e9
                       if len(self._items) > 1 else 0.0)
            return SnapshotStats(len(self._items), self._bytes, covered, len(self._latched),
                                 self.evicted_for_memory)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0

    def dump(self, path: str | Path, metadata: dict[str, dict[str, str]] | None = None) -> Path:
        """Write the buffer to ``path`` (an MCAP file, written as ``.active`` and renamed when done)."""
        from headrig.recorder import write_log

        envelopes = self.envelopes()
        stats = self.stats()
        meta = {"snapshot": {"messages": str(len(envelopes)), "covered_s": f"{stats.covered_s:.3f}",
                             "duration_s": f"{self.duration_ns / 1e9:g}",
                             "evicted_for_memory": str(stats.evicted_for_memory)}}
        meta.update(metadata or {})
        # latched messages may be older than the window: write them first with their own times
        return write_log(path, envelopes, metadata=meta, fsync=True)

    def dump_in_background(self, path: str | Path, metadata: dict[str, dict[str, str]] | None = None,
                           done: Any = None) -> threading.Thread:
        """Copy the buffer now and write it from a thread (a big snapshot must not stall the caller)."""
        envelopes = self.envelopes()
        frozen = SnapshotBuffer(max(self.duration_ns / 1e9, 1e-9), max_bytes=1 << 62)
        frozen._items = deque((e, 0) for e in envelopes if e.topic not in self._latched)
        frozen._latched = {e.topic: e for e in envelopes if e.topic in self._latched}

        def work() -> None:
            t0 = time.monotonic()
            try:
                out: Any = frozen.dump(path, metadata)
            except Exception as exc:  # reported to the callback (the mode manager logs it)
                out = exc
            if done is not None:
                done(out, time.monotonic() - t0)

        thread = threading.Thread(target=work, name="snapshot-writer", daemon=True)
        thread.start()
        return thread
