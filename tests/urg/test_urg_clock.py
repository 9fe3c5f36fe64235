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


@pytest.mark.parametrize("log", ["exp1", "exp2"])
def test_real_receive_jitter_from_the_breezyslam_logs(lrf_dir, log):
    """Arrival jitter replayed from real URG-04LX logs (an application polling on a loaded rover: tens of
    ms, late for long stretches). The drift prior keeps the estimate within a few ms where a driver that
    trusts arrivals is off by the jitter itself."""
    from headrig.drivers.urg.clocksim import envelope_jitter_ns
    from headrig.drivers.urg.twin import load_breezyslam_log

    host_us, _ = load_breezyslam_log(lrf_dir / f"breezyslam_{log}_urg04lx_mines_rover.dat")
    jitter = envelope_jitter_ns(host_us * 1000)
    result = simulate(drift_ppm=50.0, seed=1, arrival_jitter_ns=jitter, warmup_s=10.0)
    print(log, "jitter median ms", np.median(jitter) / 1e6, result["estimator"], result["naive"])
    assert np.median(jitter) > 30e6  # really heavy
    assert result["estimator_all"]["max_abs_us"] < 5000
    assert result["naive"]["median_abs_us"] > 8 * result["estimator"]["median_abs_us"]


def test_offset_drift_estimator_options():
    """headrig.clock additions used here: drift clamped to a physical bound, and shrunk by a prior when
    the envelope does not hold the floor of the window."""
    from headrig.clock import OffsetDriftEstimator

    rng = np.random.default_rng(0)
    d = np.arange(600) * 100 * MS_NS
    true_drift = 40e-6
    host = 5 * 10**18 + (d * (1 + true_drift)).astype(np.int64)
    late = np.where(np.arange(600) > 300, 30 * MS_NS, 0)  # the second half arrives 30 ms late
    arrivals = host + rng.uniform(0, MS_NS, 600).astype(np.int64) + late
    plain = OffsetDriftEstimator(window=600)
    clamped = OffsetDriftEstimator(window=600, max_abs_drift=200e-6, clamp_drift=True)
    prior = OffsetDriftEstimator(window=600, max_abs_drift=200e-6, clamp_drift=True, drift_prior=50e-6)
    for est in (plain, clamped, prior):
        for a, b in zip(d, arrivals):
            est.add(int(a), int(b))
    assert abs(prior.model.drift) <= 200e-6 and abs(clamped.model.drift) <= 200e-6
    # the prior keeps the line close to the truth at the newest pair despite the late half
    err_prior = abs(prior.to_host_ns(int(d[-1])) - host[-1])
    err_plain = abs(plain.to_host_ns(int(d[-1])) - host[-1])
    assert err_prior <= err_plain + MS_NS
    # stationary jitter: the prior changes nothing
    calm = OffsetDriftEstimator(window=600, drift_prior=50e-6)
    for a, b in zip(d, host + rng.uniform(0, MS_NS, 600).astype(np.int64)):
        calm.add(int(a), int(b))
    assert abs(calm.model.drift - true_drift / (1 + true_drift)) < 2e-6
