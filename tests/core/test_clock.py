"""Device clock model: unwrapping and offset + drift under jittery USB latency."""

from __future__ import annotations

import time

import numpy as np
import pytest

from headrig.clock import CounterUnwrapper, OffsetDriftEstimator


def test_unwrap_24_bit_counter_across_wraps() -> None:
    u = CounterUnwrapper(1 << 24)
    raw = [(i * 100_000) % (1 << 24) for i in range(1000)]  # 100 s steps: wraps every ~4 h 40 min
    assert [u.unwrap(r) for r in raw] == [i * 100_000 for i in range(1000)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_estimator_tracks_50_ppm_drift_under_jitter(seed: int) -> None:
    rng = np.random.default_rng(seed)
    est = OffsetDriftEstimator(window=600, latency_ns=0)
    offset, drift = 1_765_000_000_000_000_000, 50e-6
    errors = []
    for i in range(3000):  # 5 minutes of 10 Hz scans
        device = i * 100_000_000
        true_host = offset + int(device * (1 + drift))
        latency = 300_000 + int(rng.exponential(2_000_000))  # USB: >= 0.3 ms, tail of several ms
        est.add(device, true_host + latency)
        if i > 200:
            errors.append(abs(est.to_host_ns(device) - true_host) / 1e6)
    # the minimum latency (0.3 ms) is not observable from arrivals alone; everything else is removed
    assert np.median(errors) < 0.5 and np.max(errors) < 1.5
    assert est.model is not None and abs(est.model.drift_ppm - 50) < 5


def test_model_keeps_nanosecond_precision_at_unix_times() -> None:
    est = OffsetDriftEstimator(min_pairs_for_drift=1000)
    host0 = 1_765_000_000_123_456_789
    for i in range(10):
        est.add(i * 1_000_000, host0 + i * 1_000_000 + 7)  # a constant 7 ns offset above host0
    # exact to the nanosecond (a float64 offset would round these to multiples of 256 ns)
    assert est.to_host_ns(5_000_000) == host0 + 5_000_007
    assert est.to_host_ns(5_000_001) == host0 + 5_000_008


def test_monotonic_to_unix_offset_is_read_without_preemption_skew() -> None:
    from headrig.clock import monotonic_to_unix_offset_ns

    offsets = [monotonic_to_unix_offset_ns() for _ in range(50)]
    assert max(offsets) - min(offsets) < 1_000_000  # 1 ms: the two clocks only drift by NTP slewing
    assert abs(offsets[0] - (time.time_ns() - time.monotonic_ns())) < 1_000_000_000
