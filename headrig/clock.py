"""Host clock, device-counter unwrapping and the device→host clock model.

Device clocks (the URG's 24-bit millisecond counter, IMU sample counters) are unwrapped and mapped onto the
host UNIX clock by an *offset + drift* model fitted to (device time, host arrival time) pairs, not by one
exchange. Arrival time = true time + transport latency, and latency is never negative, so the model is the
lower envelope of the pairs: the line under every point that is closest to them overall (a small linear
programme whose optimum is an edge of the points' lower convex hull). Jitter in USB latency therefore does
not pull the estimate; only the fastest arrivals matter.
"""

from __future__ import annotations

import itertools
import time
from collections import deque
from dataclasses import dataclass

import numpy as np


def now_ns() -> int:
    """Host UNIX time in integer nanoseconds (the clock every ``stamp_ns`` is on)."""
    return time.time_ns()


def monotonic_ns() -> int:
    """Host monotonic time in nanoseconds (for pacing and rates, never stored as a stamp)."""
    return time.monotonic_ns()


def monotonic_to_unix_offset_ns(tries: int = 5) -> int:
    """``now_ns() - monotonic_ns()``, read so that a preemption between the two clock reads cannot skew it.

    Each try brackets one UNIX read between two monotonic reads; the tightest bracket wins. Used to put
    kernel CLOCK_MONOTONIC event times (evdev) on the UNIX clock of every ``stamp_ns``.
    """
    best_width, best = None, 0
    for _ in range(max(1, tries)):
        m0 = time.monotonic_ns()
        unix = time.time_ns()
        m1 = time.monotonic_ns()
        if best_width is None or m1 - m0 < best_width:
            best_width, best = m1 - m0, unix - (m0 + m1) // 2
    return best


class CounterUnwrapper:
    """Turns a wrapping device counter (``modulus`` = 2**bits) into a monotonically increasing integer.

    A step backwards larger than half the range is a wrap; a small step backwards (a device reset or a
    reordered sample) is passed through as is, so the caller can notice it.
    """

    __slots__ = ("_last_raw", "_offset", "modulus")

    def __init__(self, modulus: int) -> None:
        if modulus <= 1:
            raise ValueError(f"counter modulus must be > 1, found {modulus}")
        self.modulus = modulus
        self._offset = 0
        self._last_raw: int | None = None

    def unwrap(self, raw: int) -> int:
        if not 0 <= raw < self.modulus:
            raise ValueError(f"counter value must be in [0, {self.modulus}), found {raw}")
        if self._last_raw is not None:
            step = raw - self._last_raw
            if step < -self.modulus // 2:
                self._offset += self.modulus
            elif step > self.modulus // 2 and self._offset >= self.modulus:
                # a late sample from before the last wrap
                return self._offset - self.modulus + raw
        self._last_raw = raw
        return self._offset + raw

    def reset(self) -> None:
        self._offset = 0
        self._last_raw = None


@dataclass(frozen=True, slots=True)
class ClockModel:
    """host_ns = offset_ns + (1 + drift) * (device_ns - reference_device_ns).

    ``offset_ns`` is a float for convenience, but a float64 only resolves ~256 ns at today's UNIX times, so the
    model also keeps the exact integer ``host_reference_ns`` and the small ``offset_residual_ns`` above it;
    :meth:`to_host_ns` uses those.
    """

    offset_ns: float
    drift: float
    reference_device_ns: int
    samples: int
    host_reference_ns: int = 0
    offset_residual_ns: float = 0.0

    def to_host_ns(self, device_ns: float) -> int:
        step = (device_ns - self.reference_device_ns) * (1.0 + self.drift)
        if self.host_reference_ns:
            return self.host_reference_ns + round(self.offset_residual_ns + step)
        return round(self.offset_ns + step)

    @property
    def drift_ppm(self) -> float:
        return self.drift * 1e6


class OffsetDriftEstimator:
    """Online offset + drift of a device clock against the host, from (device, host arrival) pairs.

    ``window`` pairs are kept (e.g. 600 = one minute of 10 Hz scans); the lower-envelope fit is redone every
    ``refit_every`` pairs. ``latency_ns`` is the known minimum transport delay (e.g. the time the bytes of a
    scan take at the link's baud rate): it is subtracted, since arrival times alone cannot reveal it.
    With fewer than ``min_pairs_for_drift`` pairs only the offset is estimated. A fitted drift beyond
    ``max_abs_drift`` is dropped (offset only), or with ``clamp_drift`` held at that bound: right for a
    crystal-clocked device whose arrivals can be late for long stretches, where the envelope's slope is then
    not to be trusted beyond what the oscillator can physically do. ``drift_prior`` (the spread of drifts
    the device's oscillator can have, e.g. 50e-6) shrinks a fitted drift towards 0 when the envelope does
    not hold the floor of the pairs throughout the window (late arrivals for long stretches make its slope
    a guess): the window is cut in 8 segments, and the highest segment floor above the line, over the
    window's span, is the slope's uncertainty.
    """

    def __init__(
        self,
        window: int = 600,
        refit_every: int = 10,
        latency_ns: int = 0,
        min_pairs_for_drift: int = 20,
        max_abs_drift: float = 1e-3,
        clamp_drift: bool = False,
        drift_prior: float | None = None,
    ) -> None:
        if window < 2:
            raise ValueError(f"window must hold at least 2 pairs, found {window}")
        self._pairs: deque[tuple[int, int]] = deque(maxlen=window)
        self._refit_every = max(1, refit_every)
        self._since_fit = 0
        self.latency_ns = latency_ns
        self._min_pairs_for_drift = min_pairs_for_drift
        self._max_abs_drift = max_abs_drift
        self._clamp_drift = clamp_drift
        self._drift_prior = drift_prior
        self._model: ClockModel | None = None

    def add(self, device_ns: int, host_arrival_ns: int) -> None:
        """Record that the device reading ``device_ns`` arrived at host time ``host_arrival_ns``."""
        if self._pairs and device_ns < self._pairs[-1][0]:
            # the device clock went backwards: it was reset, so the old pairs describe another epoch
            self._pairs.clear()
            self._model = None
        self._pairs.append((device_ns, host_arrival_ns - self.latency_ns))
        self._since_fit += 1
        if self._model is None or self._since_fit >= self._refit_every:
            self._refit()

    def reset(self) -> None:
        self._pairs.clear()
        self._model = None
        self._since_fit = 0

    @property
    def model(self) -> ClockModel | None:
        return self._model

    def to_host_ns(self, device_ns: int) -> int:
        """Host time of a device reading; raises if no pair has been added yet."""
        if self._model is None:
            raise RuntimeError("clock model has no (device, host) pairs yet")
        return self._model.to_host_ns(device_ns)

    def _refit(self) -> None:
        self._since_fit = 0
        pairs = np.asarray(self._pairs, dtype=np.int64)
        ref = int(pairs[-1, 0])
        d = (pairs[:, 0] - ref).astype(np.float64)
        h0 = int(pairs[-1, 1])
        # residual of host against device time (both relative), so float64 keeps sub-ns precision
        y = (pairs[:, 1] - h0).astype(np.float64) - d
        n = len(d)
        if n < self._min_pairs_for_drift or d[-1] - d[0] <= 0:
            offset = float(np.min(y))
            self._model = ClockModel(h0 + offset, 0.0, ref, n, h0, offset)
            return
        slope, intercept = _lower_envelope_line(d, y)
        if self._drift_prior and slope:
            residual = y - (slope * d + intercept)
            floors = [float(seg.min()) for seg in np.array_split(residual, 8) if seg.size]
            sigma = max(floors) / max(float(d[-1] - d[0]), 1.0)
            weight = self._drift_prior**2 / (self._drift_prior**2 + sigma**2)
            if weight < 1.0:
                slope *= weight
                intercept = float(np.min(y - slope * d))
        if abs(slope) > self._max_abs_drift and self._clamp_drift:
            slope = float(np.sign(slope)) * self._max_abs_drift
            intercept = float(np.min(y - slope * d))
        elif abs(slope) > self._max_abs_drift:
            # a clock this far off is not drift but a step (device reset, host clock jump): offset only
            slope = 0.0
            intercept = float(np.min(y))
        self._model = ClockModel(h0 + intercept, slope, ref, n, h0, intercept)


def _lower_envelope_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Line under all (x, y) minimising the summed gap: the lower-hull edge spanning mean(x)."""
    order = np.argsort(x, kind="stable")
    x_mean = float(np.mean(x))
    # plain floats: the monotone chain indexes element by element, which numpy scalars make ~5x slower
    xs: list[float] = x[order].tolist()
    ys: list[float] = y[order].tolist()
    hull: list[int] = []
    for i in range(len(xs)):
        xi, yi = xs[i], ys[i]
        while len(hull) >= 2:
            i0, i1 = hull[-2], hull[-1]
            cross = (xs[i1] - xs[i0]) * (yi - ys[i0]) - (ys[i1] - ys[i0]) * (xi - xs[i0])
            if cross <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    for a, b in itertools.pairwise(hull):
        if xs[a] <= x_mean <= xs[b] and xs[b] > xs[a]:
            slope = (ys[b] - ys[a]) / (xs[b] - xs[a])
            return float(slope), float(ys[a] - slope * xs[a])
    return 0.0, float(np.min(ys))
