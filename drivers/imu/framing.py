"""A protocol-agnostic incremental framer (the pymodbus pattern) shared by the IMU and remote decoders.

A protocol supplies one pure function ``next_frame(buffer, start) -> (consumed, verdict)``:

* ``consumed == 0``: the bytes from ``start`` on are not enough to decide anything yet (need more);
* ``consumed > 0`` and ``verdict is None``: that many bytes are junk (not the start of a frame), skipped;
* ``consumed > 0`` and ``verdict == ""``: that many bytes are one valid frame;
* ``consumed > 0`` and ``verdict`` a message: that many bytes are one invalid frame (e.g. bad checksum).

An invalid frame is reported, but the framer then moves on by one byte only, not by the frame's claimed
length: the "frame" may be a false start in junk, or a real message that lost bytes, and the next real
message can begin inside its span. Further invalid candidates inside that span are counted as junk rather
than reported again, so one corrupted message is one invalid report.

Because ``next_frame`` decides only on bytes it has seen and says "need more" whenever unseen bytes could
change the answer, the framer's output is identical however the stream is cut into chunks: whole, split
at any offset, one byte at a time. A frame whose checksum fails is reported with ``valid=False`` and its
bytes are never decoded.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Frame:
    """One frame cut from a byte stream: its bytes, where it started in the stream, and whether it checks."""

    raw: bytes
    offset: int
    valid: bool = True
    error: str = ""


#: ``next_frame(buffer, start) -> (consumed, verdict)``; see the module docstring
NextFrame = Callable[[bytearray, int], tuple[int, str | None]]


class StreamFramer:
    """Keeps the bytes between chunks and cuts frames with a protocol's ``next_frame`` function.

    Counters: ``frames_ok``, ``frames_invalid``, ``bytes_skipped`` (junk), ``bytes_in``.
    ``max_buffer`` bounds memory if a stream never yields a decision (it cannot, with a sane ``next_frame``).
    """

    def __init__(self, next_frame: NextFrame, max_buffer: int = 1 << 20) -> None:
        self._next_frame = next_frame
        self._buf = bytearray()
        self._buf_offset = 0  # stream offset of _buf[0]
        self._shadow_end = 0  # stream offset where the span of the last invalid frame ends
        self.max_buffer = max_buffer
        self.frames_ok = 0
        self.frames_invalid = 0
        self.bytes_skipped = 0
        self.bytes_in = 0
        self.bytes_truncated = 0

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add a chunk; return every frame (valid or not) that is now complete, in stream order."""
        self._buf += data
        self.bytes_in += len(data)
        return self._cut(final=False)

    def flush(self) -> list[Frame]:
        """End of stream: no more bytes will come, so a candidate still waiting for its tail is given up
        (its first byte counted as junk, ``bytes_truncated``) and the bytes after it are framed."""
        return self._cut(final=True)

    def _cut(self, final: bool) -> list[Frame]:
        out: list[Frame] = []
        pos = 0
        buf = self._buf
        n = len(buf)
        while pos < n:
            consumed, verdict = self._next_frame(buf, pos)
            if consumed <= 0:
                if not final:
                    break
                consumed, verdict = 1, None
                self.bytes_truncated += 1
            if verdict is None:
                self.bytes_skipped += consumed
            elif verdict == "":
                self.frames_ok += 1
                out.append(Frame(bytes(buf[pos:pos + consumed]), self._buf_offset + pos))
            else:
                stream_pos = self._buf_offset + pos
                if stream_pos >= self._shadow_end:
                    self.frames_invalid += 1
                    out.append(Frame(bytes(buf[pos:pos + consumed]), stream_pos, False, verdict))
                    self._shadow_end = stream_pos + consumed
                else:
                    self.bytes_skipped += 1
                consumed = 1
            pos += consumed
        if pos:
            del buf[:pos]
            self._buf_offset += pos
        if len(buf) > self.max_buffer:  # a decoder bug guard: never grow without bound
            drop = len(buf) - self.max_buffer
            del buf[:drop]
            self._buf_offset += drop
            self.bytes_skipped += drop
        return out

    def feed_all(self, chunks: Iterable[bytes]) -> list[Frame]:
        out: list[Frame] = []
        for chunk in chunks:
            out.extend(self.feed(chunk))
        return out

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame (at end of stream: a cut-off frame)."""
        return len(self._buf)

    @property
    def stream_offset(self) -> int:
        """Stream offset of the first byte not yet consumed."""
        return self._buf_offset

    def stats(self) -> dict[str, int]:
        return {"frames_ok": self.frames_ok, "frames_invalid": self.frames_invalid,
                "bytes_skipped": self.bytes_skipped, "bytes_in": self.bytes_in, "bytes_truncated": self.bytes_truncated,
                "pending": self.pending}

    def reset(self) -> None:
        self._buf.clear()
        self._buf_offset = 0
        self._shadow_end = 0

