"""The URG clock on the host's: 24-bit unwrapping, TM offsets, and the estimator against a simulated clock
50 ppm fast behind a jittery USB link (10 minutes of 10 Hz scans in virtual time)."""

from __future__ import annotations

import numpy as np
import pytest

from headrig.drivers.urg.clocksim import simulate
from headrig.drivers.urg.timing import MS_NS, ScanPhase, TmExchange, UrgClock, offset_from_tm

WRAP = 1 << 24


def test_unwrap_follows_the_host_across_wraps_and_long_gaps():
    clock = UrgClock(75_000_000)
    host = 1_000_000_000_000
    assert clock.unwrap(WRAP - 50, host) == WRAP - 50
    assert clock.unwrap(50, host + 100 * MS_NS) == WRAP + 50
    assert clock.wraps == 1
    # five hours of silence (more than one wrap period): masked deltas would be off by 2**24 ms
    gap_ms = 5 * 3600 * 1000
    raw = (WRAP + 50 + gap_ms) % WRAP
    assert clock.unwrap(raw, host + (100 + gap_ms) * MS_NS) == WRAP + 50 + gap_ms
    assert clock.jumps == 0


def test_a_rebooted_sensor_is_a_clock_jump():
    clock = UrgClock(75_000_000)
    for k in range(30):
        clock.observe_scan(5_000_000 + 100 * k, 10**12 + k * 100 * MS_NS + 76 * MS_NS)
    clock.observe_scan(400, 10**12 + 30 * 100 * MS_NS + 76 * MS_NS)  # counter restarted after a power loss
    assert clock.jumps == 1 and clock.last_counter_ms == 400


def test_tm_offset_is_the_robust_intersection():
    true_offset = 123_456_789_000
    rng = np.random.default_rng(3)
    exchanges = []
    for i in range(20):
        send = 10**12 + i * 3 * MS_NS + int(rng.uniform(0, MS_NS))
        read = send + int(rng.uniform(50_000, 900_000))
        counter = (read - true_offset) // MS_NS
        exchanges.append(TmExchange(send, int(counter), read + int(rng.uniform(200_000, 1_200_000))))
    exchanges[7] = TmExchange(exchanges[7].host_send_ns, exchanges[7].device_ms + 40, exchanges[7].host_recv_ns)
    tm = offset_from_tm(exchanges, [e.device_ms for e in exchanges])
    assert tm.agreeing == 19
    assert abs(tm.offset_ns - true_offset) <= tm.uncertainty_ns + 1
    assert tm.uncertainty_ns < 800_000
    with pytest.raises(ValueError):
        offset_from_tm([], [])


def test_scan_phase_beats_the_truncation():
    rng = np.random.default_rng(1)
    phase = ScanPhase()
    true_ms = 1000.3 + np.arange(600) * 100.03 + rng.normal(0, 0.02, 600)
    est = np.array([phase.add(int(np.floor(t))) for t in true_ms])
    err = np.abs(est - true_ms)[50:]
    assert np.median(err) < 0.12 and np.median(np.abs(np.floor(true_ms) + 0.5 - true_ms)) > 0.2
    # a lost scan (200 ms step) is absorbed; a speed change restarts the fit instead of bending it
    assert phase.restarts == 0
    phase.add(int(true_ms[-1] + 200.06))
    phase.add(int(true_ms[-1] + 200.06 + 137.0))
    assert phase.restarts == 1


def test_estimator_error_50ppm_jittery_usb():
    """The must-show figure: 10 min of streaming, sensor clock +50 ppm, 1 ms USB frames, an exponential tail
    and 2 % host-scheduling spikes of up to 40 ms, a firmware delay the host does not know."""
    result = simulate(600.0, drift_ppm=50.0, seed=0)
    est, naive, ema = result["estimator"], result["naive"], result["ema"]
    print("estimator", est, "\nnaive", naive, "\nurg_node EMA", ema, "\ndrift", result["drift_ppm_estimated"])
    assert result["scans"] == 6000 and result["counter_wraps"] == 1
    assert abs(result["drift_ppm_estimated"] - 50.0) < 2.0
    assert est["median_abs_us"] < 300 and est["p99_abs_us"] < 1000 and est["max_abs_us"] < 1500
    assert result["estimator_all"]["max_abs_us"] < 2000  # including the first 30 s
    assert naive["p99_abs_us"] > 10 * est["p99_abs_us"]
    assert ema["median_abs_us"] > 5 * est["median_abs_us"]


def test_without_tm_the_unknown_firmware_delay_shows():
    result = simulate(120.0, drift_ppm=-30.0, seed=4, tm_exchanges=0)
    # the nominal delay misses the 2.5 ms of processing, a bias TM calibration removes
    assert 2000 < result["estimator"]["mean_us"] < 3500
    assert abs(result["drift_ppm_estimated"] + 30.0) < 5.0
