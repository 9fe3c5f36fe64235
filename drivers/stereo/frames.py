"""Pure frame logic of the stereo driver: side-by-side splitting, drop detection and two-camera pairing.

No I/O here: every class takes frames with their timestamps and returns what to publish, so the logic is
tested on synthetic streams with drops and jitter (``tests/stereo/test_frames.py``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from headrig.errors import ProtocolError


@dataclass(frozen=True, slots=True, eq=False)
class CameraFrame:
    """One image as a camera delivered it.

    ``device_time_ns``: exposure/capture time on the device's clock (V4L2 buffer time, a dataset stamp, a
    twin's clock); ``host_time_ns``: host UNIX time when the frame was dequeued; ``order``: channel order
    of ``image`` (``bgr`` from OpenCV, ``rgb`` from twins, ``mono``).
    """

    image: np.ndarray
    device_time_ns: int
    host_time_ns: int
    seq: int
    order: str = "bgr"


@dataclass(frozen=True, slots=True, eq=False)
class StereoCapture:
    """A left/right pair from a frame source, before time mapping (see :class:`FrameSource`)."""

    left: np.ndarray
    right: np.ndarray
    device_time_ns: int
    host_time_ns: int
    seq: int
    order: str = "bgr"
    #: right minus left capture time (0 for a side-by-side camera)
    offset_ns: int = 0


def split_side_by_side(frame: CameraFrame, swap: bool = False) -> StereoCapture:
    """Split a double-width frame: left half = left camera (``swap`` if the camera puts it on the right)."""
    image = frame.image
    width = image.shape[1]
    if width % 2:
        raise ProtocolError(f"side-by-side frame width must be even, found {width}x{image.shape[0]}")
    half = width // 2
    a, b = image[:, :half], image[:, half:]
    if swap:
        a, b = b, a
    return StereoCapture(a, b, frame.device_time_ns, frame.host_time_ns, frame.seq, frame.order, 0)


class DropCounter:
    """Counts frames missing from a stream from the gaps between their timestamps.

    The frame period is estimated from the last ``window`` gaps, each taken as a whole number of periods:
    starting from ``nominal_period_ns`` (or a multiple/fraction of it, for a camera that ignored the rate it
    was asked for), the largest period that makes the gaps near-integer multiples wins and is refined to the
    median of gap / multiple. So drops do not bias it, and a camera at 14.985 instead of 15 fps is followed.
    A gap of ``k`` periods (±½) means ``k - 1`` lost frames. The first few frames use the nominal period.
    """

    CANDIDATE_FACTORS = (4.0, 3.0, 2.0, 1.0, 1 / 2, 1 / 3, 1 / 4)

    def __init__(self, nominal_period_ns: int, window: int = 31, min_gaps: int = 4) -> None:
        if nominal_period_ns <= 0:
            raise ValueError(f"frame period must be > 0, found {nominal_period_ns} ns")
        self.nominal_period_ns = int(nominal_period_ns)
        self.min_gaps = min_gaps
        self._gaps: deque[int] = deque(maxlen=window)
        self._period = float(nominal_period_ns)
        self._last_time: int | None = None
        self.dropped = 0
        self.frames = 0
        self.out_of_order = 0

    @property
    def period_ns(self) -> int:
        """Current estimate of the frame period."""
        return round(self._period)

    def _estimate(self) -> float:
        if len(self._gaps) < self.min_gaps:
            return float(self.nominal_period_ns)
        gaps = np.asarray(self._gaps, dtype=np.float64)
        for factor in self.CANDIDATE_FACTORS:
            period = self.nominal_period_ns * factor
            for _ in range(2):
                multiples = np.maximum(1.0, np.round(gaps / period))
                period = float(np.median(gaps / multiples))
            ratio = gaps / period
            if np.median(np.abs(ratio - np.round(ratio))) < 0.15 and np.min(ratio) > 0.6:
                return period
        return float(self.nominal_period_ns)

    def update(self, time_ns: int) -> int:
        """Account for the next frame; returns the number of frames lost just before it.

        A timestamp that does not advance raises :class:`~headrig.errors.ProtocolError` (the caller
        counts it and drops the frame: it cannot be ordered).
        """
        if self._last_time is not None and time_ns <= self._last_time:
            self.out_of_order += 1
            raise ProtocolError(f"frame time {time_ns} ns does not advance past the previous {self._last_time} ns")
        lost = 0
        if self._last_time is not None:
            gap = time_ns - self._last_time
            self._gaps.append(gap)
            self._period = self._estimate()
            lost = max(0, round(gap / self._period) - 1)
        self._last_time = time_ns
        self.frames += 1
        self.dropped += lost
        return lost


@dataclass(frozen=True, slots=True)
class PairingStats:
    pairs: int
    unmatched_left: int
    unmatched_right: int
    mean_offset_ns: float
    max_abs_offset_ns: int


class FramePairer:
    """Pairs frames of two free-running cameras by nearest capture time.

    A left and a right frame pair when they are within ``max_offset_ns`` (default: half a frame period) and
    neither queue holds a closer partner; frames left without a partner are dropped and counted. Frames of
    each camera must arrive in time order; the two streams may interleave arbitrarily. ``max_queue``
    bounds how far one camera may run ahead when the other stalls (oldest dropped first).
    """

    def __init__(self, max_offset_ns: int, max_queue: int = 8) -> None:
        if max_offset_ns <= 0:
            raise ValueError(f"max pairing offset must be > 0, found {max_offset_ns} ns")
        self.max_offset_ns = int(max_offset_ns)
        self.max_queue = max_queue
        self._left: deque[CameraFrame] = deque()
        self._right: deque[CameraFrame] = deque()
        self.pairs = 0
        self.unmatched_left = 0
        self.unmatched_right = 0
        self._offset_sum = 0.0
        self._max_abs_offset = 0
        self.out_of_order = 0

    def push(self, side: str, frame: CameraFrame) -> list[tuple[CameraFrame, CameraFrame]]:
        """Add a frame from ``side`` (``"left"``/``"right"``); returns the pairs completed by it."""
        queue = self._left if side == "left" else self._right
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', found {side!r}")
        if queue and frame.device_time_ns <= queue[-1].device_time_ns:
            self.out_of_order += 1
            return []
        queue.append(frame)
        while len(queue) > self.max_queue:
            queue.popleft()
            if side == "left":
                self.unmatched_left += 1
            else:
                self.unmatched_right += 1
        return self._drain()

    def _drain(self) -> list[tuple[CameraFrame, CameraFrame]]:
        out = []
        tol = self.max_offset_ns
        left, right = self._left, self._right
        while left and right:
            lf, rf = left[0], right[0]
            dt = rf.device_time_ns - lf.device_time_ns
            if dt < -tol:
                right.popleft()
                self.unmatched_right += 1
                continue
            if dt > tol:
                left.popleft()
                self.unmatched_left += 1
                continue
            if len(right) > 1 and abs(right[1].device_time_ns - lf.device_time_ns) < abs(dt):
                right.popleft()
                self.unmatched_right += 1
                continue
            if len(left) > 1 and abs(left[1].device_time_ns - rf.device_time_ns) < abs(dt):
                left.popleft()
                self.unmatched_left += 1
                continue
            left.popleft()
            right.popleft()
            self.pairs += 1
            self._offset_sum += dt
            self._max_abs_offset = max(self._max_abs_offset, abs(dt))
            out.append((lf, rf))
        return out

    def stats(self) -> PairingStats:
        mean = self._offset_sum / self.pairs if self.pairs else 0.0
        return PairingStats(self.pairs, self.unmatched_left, self.unmatched_right, mean, self._max_abs_offset)


def pair_capture(left: CameraFrame, right: CameraFrame) -> StereoCapture:
    """The published pair of two paired frames: the left camera's time is the pair's time."""
    if left.order != right.order:
        raise ProtocolError(f"left and right cameras deliver different formats ({left.order} vs {right.order})")
    if left.image.shape != right.image.shape:
        raise ProtocolError(f"left and right images differ in size: {left.image.shape[1]}x{left.image.shape[0]} "
                            f"vs {right.image.shape[1]}x{right.image.shape[0]}")
    return StereoCapture(left.image, right.image, left.device_time_ns, max(left.host_time_ns, right.host_time_ns),
                         left.seq, left.order, right.device_time_ns - left.device_time_ns)


__all__ = [
    "CameraFrame",
    "DropCounter",
    "FramePairer",
    "PairingStats",
    "StereoCapture",
    "pair_capture",
    "split_side_by_side",
]
