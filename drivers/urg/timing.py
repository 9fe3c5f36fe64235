"""The URG's clock mapped onto the host's: 24-bit unwrapping, TM offset, offset + drift from the scan stream.

The sensor stamps every scan with a free-running 24-bit millisecond counter (the value at step 0; it wraps
every 16,777.216 s). Following seqsense/urg_stamped, two sources are combined:

1. **TM exchanges** (``TM0``, n × ``TM1``, ``TM2``; only while not scanning): each exchange bounds the
   offset: the counter value ``t`` was read somewhere between the host's send ``s`` and receive ``r``, and the
   true device time then was in ``[t, t + 1 ms)``, so ``offset ∈ (s - t - 1 ms, r - t]``. The offset covered
   by the most intervals (a robust intersection) is kept, with its half-width as the uncertainty. This pins
   the absolute offset to about the USB round trip, with no assumption that the link is symmetric.
2. **The arrival stream**: ``arrival = host(step 0) + L + jitter`` with ``jitter >= 0`` and ``L`` the constant
   delivery delay (the rest of the revolution, the firmware's processing, the transfer). The lower envelope
   of (counter, arrival) pairs (:class:`headrig.clock.OffsetDriftEstimator`) tracks offset *and drift*
   without being pulled by jittery arrivals. ``L`` is calibrated once per connection against the TM offset
   (``L = envelope(t_TM) - host_TM``). While calibrating, the estimate is therefore the TM offset carried
   forward with the envelope's slope (its floor cancels out); after ``calibration_span_s`` (shorter than the
   envelope's window, so it still holds the TM time) ``L`` is frozen and the envelope tracks the offset on its
   own. Without TM a nominal ``L`` from the scan geometry is used.

The counter truncates to whole milliseconds, but the motor's period is not a whole number of them, so the
truncation error sweeps over the millisecond from scan to scan: a least-squares line through the last
``phase_window`` (scan index, counter + 0.5 ms) pairs recovers each step-0 instant to well under a
millisecond (:class:`ScanPhase`; it falls back to counter + 0.5 ms whenever a scan does not fit the line,
e.g. after a motor-speed change or lost scans). The step-0 host time of a scan is then
``envelope(device time) - L``. A counter that disagrees with the host by more than
``jump_tolerance_ns`` (the sensor rebooted, the host clock stepped) restarts the estimate (urg_stamped #44).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from headrig.clock import OffsetDriftEstimator

MS_NS = 1_000_000
COUNTER_MODULUS_MS = 1 << 24


@dataclass(frozen=True, slots=True)
class TmExchange:
    """One ``TM1``: host time just before sending, the counter it returned (raw 24-bit), host time when the
    reply was complete."""

    host_send_ns: int
    device_ms: int
    host_recv_ns: int


@dataclass(frozen=True, slots=True)
class TmOffset:
    """Offset host − device (device = unwrapped counter in ns, continuous) from a TM burst."""

    offset_ns: float
    uncertainty_ns: float
    exchanges: int
    agreeing: int
    device_ns: int


def offset_from_tm(exchanges: Sequence[TmExchange], device_ms_unwrapped: Sequence[int]) -> TmOffset:
    """Robust intersection of the exchanges' offset intervals (the value inside the most of them).

    ``device_ms_unwrapped`` are the exchanges' counters after unwrapping (same order).
    """
    if not exchanges:
        raise ValueError("a TM offset needs at least one exchange")
    events: list[tuple[float, int]] = []
    for ex, d in zip(exchanges, device_ms_unwrapped):
        if ex.host_recv_ns < ex.host_send_ns:
            raise ValueError(f"TM exchange received ({ex.host_recv_ns}) before it was sent ({ex.host_send_ns})")
        lo = ex.host_send_ns - (d + 1) * MS_NS
        hi = ex.host_recv_ns - d * MS_NS
        events.append((float(lo), 1))
        events.append((float(hi), -1))
    # sweep: starts before ends at the same coordinate so touching intervals overlap
    events.sort(key=lambda e: (e[0], -e[1]))
    depth = best = 0
    best_lo = best_hi = events[0][0]
    for i, (x, kind) in enumerate(events):
        depth += kind
        if kind == 1 and depth > best:
            best = depth
            best_lo = x
            best_hi = events[i + 1][0]
    offset = (best_lo + best_hi) / 2.0
    return TmOffset(offset, (best_hi - best_lo) / 2.0, len(exchanges), best,
                    int(device_ms_unwrapped[len(device_ms_unwrapped) // 2]) * MS_NS)


class ScanPhase:
    """Sub-millisecond step-0 device times from truncated counters of (nearly) periodic scans."""

    def __init__(self, nominal_period_ms: float = 100.0, window: int = 100, min_points: int = 20,
                 tolerance_ms: float = 0.9) -> None:
        self.nominal_period_ms = nominal_period_ms
        self.window = window
        self.min_points = min_points
        self.tolerance_ms = tolerance_ms
        self._k: deque[int] = deque(maxlen=window)
        self._c: deque[int] = deque(maxlen=window)
        self._period_ms = nominal_period_ms
        self._fit: tuple[float, float] | None = None  # (slope ms/scan, intercept at k=0)
        self.restarts = 0

    def reset(self) -> None:
        self._k.clear()
        self._c.clear()
        self._fit = None
        self._period_ms = self.nominal_period_ms

    def add(self, counter_ms: int) -> float:
        """The best estimate (ms, continuous) of the step-0 device time of a scan stamped ``counter_ms``."""
        if self._c:
            dk = round((counter_ms - self._c[-1]) / self._period_ms)
            if dk < 1:
                self.restarts += 1
                self.reset()
                k = 0
            else:
                k = self._k[-1] + dk
            if self._fit is not None:
                predicted = self._fit[0] * k + self._fit[1]
                if not counter_ms - self.tolerance_ms <= predicted <= counter_ms + 1 + self.tolerance_ms:
                    self.restarts += 1
                    self.reset()
                    k = 0
        else:
            k = 0
        self._k.append(k)
        self._c.append(counter_ms)
        if len(self._c) < self.min_points:
            self._fit = None
            return counter_ms + 0.5
        ks = np.asarray(self._k, dtype=np.float64)
        ys = np.asarray(self._c, dtype=np.float64) - self._c[0] + 0.5
        k_mean = ks.mean()
        dk_arr = ks - k_mean
        slope = float(np.dot(dk_arr, ys - ys.mean()) / np.dot(dk_arr, dk_arr))
        intercept = float(ys.mean() - slope * k_mean) + self._c[0]
        self._fit = (slope, intercept)
        self._period_ms = slope
        estimate = slope * k + intercept
        # the truth lies in [counter, counter + 1)
        return min(max(estimate, float(counter_ms)), counter_ms + 1.0)


class UrgClock:
    """Step-0 host times for a URG's scans (see the module docstring).

    ``nominal_latency_ns``: the delivery delay assumed until (or unless) TM calibrates it.
    """

    def __init__(
        self,
        nominal_latency_ns: int,
        window: int = 3000,
        calibration_span_s: float = 240.0,
        jump_tolerance_ns: int = 1_000_000_000,
        refit_every: int = 25,
        scan_period_ms: float = 100.0,
        phase_window: int = 100,
        max_drift_ppm: float = 200.0,
        drift_prior_ppm: float = 50.0,
    ) -> None:
        self.nominal_latency_ns = nominal_latency_ns
        self.calibration_span_ns = int(calibration_span_s * 1e9)
        self.jump_tolerance_ns = jump_tolerance_ns
        # crystal oscillators stay within ~±100 ppm: a steeper envelope means late arrivals, not drift
        self._estimator = OffsetDriftEstimator(window=window, refit_every=refit_every, latency_ns=0,
                                               min_pairs_for_drift=50, max_abs_drift=max_drift_ppm * 1e-6,
                                               clamp_drift=True, drift_prior=drift_prior_ppm * 1e-6)
        self._last: tuple[int, int] | None = None  # (unwrapped ms, host ns)
        self.tm: TmOffset | None = None
        self._latency_ns: float | None = None  # frozen, calibrated against TM
        self._latency_previous: float | None = None  # calibrated on an earlier connection
        self._first_stream_device_ns: int | None = None
        self.phase = ScanPhase(scan_period_ms, phase_window)
        self.jumps = 0
        self.wraps = 0
        self.implausible_calibrations = 0

    # ------------------------------------------------------------------ unwrapping

    def unwrap(self, raw_ms: int, host_ns: int) -> int:
        """The counter as an increasing integer (ms), choosing the wrap that agrees with the host's elapsed
        time; a disagreement beyond ``jump_tolerance_ns`` is a clock jump and starts a new epoch."""
        if not 0 <= raw_ms < COUNTER_MODULUS_MS:
            raise ValueError(f"URG timestamps are 24-bit (0..{COUNTER_MODULUS_MS - 1}), found {raw_ms}")
        if self._last is None:
            value = raw_ms
        else:
            last_ms, last_host = self._last
            expected = last_ms + (host_ns - last_host) / MS_NS
            k = round((expected - raw_ms) / COUNTER_MODULUS_MS)
            value = raw_ms + k * COUNTER_MODULUS_MS
            if abs(value - expected) * MS_NS > self.jump_tolerance_ns:
                self.jumps += 1
                self._restart_epoch()
                value = raw_ms
            elif value // COUNTER_MODULUS_MS > last_ms // COUNTER_MODULUS_MS:
                self.wraps += 1
        self._last = (value, host_ns)
        return value

    def _restart_epoch(self) -> None:
        self._estimator.reset()
        self.phase.reset()
        self.tm = None
        self._first_stream_device_ns = None

    def reset(self) -> None:
        """New connection: forget the epoch, the TM offset and the pairs. A calibrated delivery latency is a
        property of the sensor, so it stays in use until this connection's calibration replaces it."""
        if self._latency_ns is not None:
            self._latency_previous = self._latency_ns
            self._latency_ns = None
        self._restart_epoch()
        self._last = None

    # ------------------------------------------------------------------ inputs

    def add_tm(self, exchanges: Sequence[TmExchange]) -> TmOffset:
        """Fold a TM burst in (call before streaming starts, in the same epoch as the scans that follow)."""
        unwrapped = [self.unwrap(ex.device_ms, (ex.host_send_ns + ex.host_recv_ns) // 2) for ex in exchanges]
        self.tm = offset_from_tm(exchanges, unwrapped)
        self._first_stream_device_ns = None
        return self.tm

    def observe_scan(self, raw_ms: int, arrival_ns: int) -> int:
        """Add a scan's (counter, arrival) pair and return the host time of its step 0 (ns)."""
        counter = self.unwrap(raw_ms, arrival_ns)
        # The envelope is fitted on the truncated counters: arrival - counter = offset + L + truncation +
        # jitter has only non-negative noise terms, which is what a lower envelope needs (phase-corrected
        # times would add two-sided errors the envelope would latch onto).
        self._estimator.add(counter * MS_NS, arrival_ns)
        if self._first_stream_device_ns is None:
            self._first_stream_device_ns = counter * MS_NS
        return self.step0_host_ns(self.phase.add(counter) * MS_NS)

    # ------------------------------------------------------------------ outputs

    @property
    def latency_ns(self) -> float:
        """Delivery delay in use: calibrated (frozen after ``calibration_span_s`` of streaming against this
        connection's TM offset), the previous connection's calibration while calibrating, else provisional,
        else nominal."""
        if self._latency_ns is not None:
            return self._latency_ns
        model = self._estimator.model
        if self.tm is not None and model is not None and self._first_stream_device_ns is not None:
            provisional = model.to_host_ns(self.tm.device_ns) - (self.tm.offset_ns + self.tm.device_ns)
            if not 0 <= provisional <= max(4 * self.nominal_latency_ns, 1_000_000_000):
                # TM and stream disagree wildly (a clock jump between them, a twin in fast mode): distrust TM
                self.implausible_calibrations += 1
                self.tm = None
                return self._latency_previous if self._latency_previous is not None else float(
                    self.nominal_latency_ns)
            span = (self._last[0] * MS_NS if self._last else 0) - self._first_stream_device_ns
            if span >= self.calibration_span_ns:
                self._latency_ns = float(provisional)
                return self._latency_ns
            return self._latency_previous if self._latency_previous is not None else float(provisional)
        if self._latency_previous is not None:
            return self._latency_previous
        return float(self.nominal_latency_ns)

    @property
    def latency_source(self) -> str:
        if self._latency_ns is not None:
            return "tm"
        if self._latency_previous is not None:
            return "tm (previous connection)"
        if self.tm is not None and self._estimator.model is not None:
            return "tm (calibrating)"
        return "nominal"

    def step0_host_ns(self, device_ns: float) -> int:
        """Host time of the continuous device time ``device_ns`` (unwrapped, ns) on the current model."""
        model = self._estimator.model
        if model is None:
            if self.tm is None:
                raise RuntimeError("URG clock has neither a TM offset nor scans yet")
            return round(self.tm.offset_ns + device_ns)
        return model.to_host_ns(device_ns) - round(self.latency_ns)

    @property
    def last_counter_ms(self) -> int:
        """The last counter seen, unwrapped (ms)."""
        return self._last[0] if self._last is not None else 0

    @property
    def drift_ppm(self) -> float:
        """How fast the sensor's clock runs against the host's (ppm; positive = fast)."""
        model = self._estimator.model
        if model is None:
            return 0.0
        return (1.0 / (1.0 + model.drift) - 1.0) * 1e6

    @property
    def pairs(self) -> int:
        model = self._estimator.model
        return model.samples if model is not None else 0

    def diagnostics(self) -> list[tuple[str, str]]:
        """Key/values for /diagnostics."""
        out = [
            ("clock.latency_ms", f"{self.latency_ns / 1e6:.3f}"),
            ("clock.latency_source", self.latency_source),
            ("clock.drift_ppm", f"{self.drift_ppm:.2f}"),
            ("clock.pairs", str(self.pairs)),
            ("clock.jumps", str(self.jumps)),
            ("clock.phase_restarts", str(self.phase.restarts)),
            ("clock.wraps", str(self.wraps)),
        ]
        if self.tm is not None:
            out.append(("clock.tm_uncertainty_us", f"{self.tm.uncertainty_ns / 1e3:.0f}"))
            out.append(("clock.tm_exchanges", f"{self.tm.agreeing}/{self.tm.exchanges}"))
        return out


def nominal_delivery_latency_ns(last_step: int, step_period_ns: float, reply_bytes: int,
                                link_bytes_per_s: float = 1.0e6, processing_ns: int = 0) -> int:
    """Delivery delay expected from geometry alone: the rest of the scan after step 0 up to the last step,
    the transfer of the reply, plus a guess at the firmware's processing."""
    return int((last_step + 1) * step_period_ns + reply_bytes / link_bytes_per_s * 1e9 + processing_ns)


__all__ = ["COUNTER_MODULUS_MS", "ScanPhase", "TmExchange", "TmOffset", "UrgClock", "nominal_delivery_latency_ns",
           "offset_from_tm"]
