"""How well :class:`~headrig.drivers.urg.timing.UrgClock` recovers scan times: a simulated URG clock.

Pure and in virtual time (seconds of simulated streaming take milliseconds). The simulated sensor has a
clock that runs ``drift_ppm`` fast, a 24-bit millisecond counter that starts close to its wrap, a motor
period near 100 ms of device time (off by ``motor_offset_ppm``, with jitter), and a firmware processing delay the host does not know. The USB
link adds full-speed frame polling (a uniform wait of up to 1 ms), an exponential tail and, now and then, a
long host-scheduling spike. A TM burst runs before streaming, as the driver does.

The error of each estimated step-0 time against the true one is reported, with two baselines:
``naive`` (arrival minus the nominal delay: what a driver without a clock model does) and ``ema``
(urg_node's ``synchronize_time``: an exponential moving average, α = 0.01, of arrival − counter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from headrig.drivers.urg.protocol import URG_04LX
from headrig.drivers.urg.timing import MS_NS, TmExchange, UrgClock, nominal_delivery_latency_ns


@dataclass(frozen=True)
class LinkModel:
    """Latency of the USB-CDC link and the sensor (ns)."""

    frame_ns: int = 1_000_000            # full-speed USB polls once per 1 ms frame
    tail_mean_ns: int = 200_000          # exponential extra delay (host stack, scheduling)
    spike_probability: float = 0.02      # chance of a long delay (another process had the CPU)
    spike_max_ns: int = 40_000_000
    processing_ns: int = 2_500_000       # firmware time from the last step to the first byte (unknown to host)
    reply_bytes: int = 2134
    link_bytes_per_s: float = 1.0e6

    def delay(self, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
        frame = rng.uniform(0, self.frame_ns, size)
        tail = rng.exponential(self.tail_mean_ns, size)
        spikes = np.where(rng.random(size) < self.spike_probability, rng.uniform(2e6, self.spike_max_ns, size), 0)
        return np.asarray(frame + tail + spikes)


def _stats(err_ns: np.ndarray) -> dict[str, float]:
    a = np.abs(err_ns)
    return {
        "median_abs_us": float(np.median(a) / 1e3),
        "p95_abs_us": float(np.percentile(a, 95) / 1e3),
        "p99_abs_us": float(np.percentile(a, 99) / 1e3),
        "max_abs_us": float(a.max() / 1e3),
        "mean_us": float(np.mean(err_ns) / 1e3),
    }


def simulate(duration_s: float = 600.0, drift_ppm: float = 50.0, seed: int = 0, tm_exchanges: int = 20,
             link: LinkModel | None = None, counter_start_ms: int = (1 << 24) - 60_000,
             warmup_s: float = 30.0, motor_offset_ppm: float = 300.0,
             motor_jitter_ns: float = 20_000.0,
             arrival_jitter_ns: np.ndarray | None = None) -> dict[str, object]:
    """Stream ``duration_s`` of 10 Hz scans through the estimator; return error statistics (µs).

    ``arrival_jitter_ns`` replaces the link model's per-scan delay with a recorded one (one value per scan,
    >= 0; e.g. host receive times of a real log minus their lower envelope); ``duration_s`` then follows
    from its length.
    """
    link = link or LinkModel()
    rng = np.random.default_rng(seed)
    geo = URG_04LX
    rate = 1.0 + drift_ppm * 1e-6
    host_boot = 1_700_000_000_000_000_000 + int(rng.integers(0, 10**9))

    def device_ns(host_ns: float) -> float:  # continuous device time
        return counter_start_ms * MS_NS + (host_ns - host_boot) * rate

    def host_of_device(dev_ns: float) -> float:
        return host_boot + (dev_ns - counter_start_ms * MS_NS) / rate

    def counter(host_ns: float) -> int:
        return math.floor(device_ns(host_ns) / MS_NS) % (1 << 24)

    nominal = nominal_delivery_latency_ns(725, geo.step_period_ns, link.reply_bytes, link.link_bytes_per_s)
    clock = UrgClock(nominal)
    # TM burst, two seconds after boot
    t = float(host_boot + 2e9)
    exchanges = []
    for _ in range(tm_exchanges):
        send = t
        read_at = send + float(link.delay(rng)) * 0.5 + 50_000
        recv = read_at + 200_000 + float(link.delay(rng)) * 0.5
        exchanges.append(TmExchange(int(send), counter(read_at), int(recv)))
        t = recv + rng.uniform(0, 2e6)
    tm = clock.add_tm(exchanges) if exchanges else None
    true_tm_offset = host_of_device(tm.device_ns) - tm.device_ns if tm else 0.0
    # streaming starts 50 ms after the burst, on a device-time grid of 100 ms
    n = int(duration_s * 10) if arrival_jitter_ns is None else len(arrival_jitter_ns)
    duration_s = n / 10
    first_dev = device_ns(t + 50e6)
    # the motor is regulated but not locked to the millisecond counter: its period is off by a few hundred
    # ppm, so the counter's truncation error sweeps over the whole millisecond; each step-0 instant jitters
    # around the regulated phase
    period = geo.scan_period_ns * (1 + motor_offset_ppm * 1e-6)
    step0_dev = first_dev + np.arange(n) * period + rng.normal(0, motor_jitter_ns, n)
    step0_host = np.array([host_of_device(d) for d in step0_dev])
    counters = (np.floor(step0_dev / MS_NS).astype(np.int64)) % (1 << 24)
    fixed = (725 + 1) * geo.step_period_ns + link.processing_ns + link.reply_bytes / link.link_bytes_per_s * 1e9
    delays = link.delay(rng, n) if arrival_jitter_ns is None else np.asarray(arrival_jitter_ns, np.float64)
    arrivals = step0_host + fixed + delays
    arrivals = np.maximum.accumulate(arrivals)  # bytes of one port arrive in order
    est = np.empty(n)
    for k in range(n):
        est[k] = clock.observe_scan(int(counters[k]), int(arrivals[k]))
    err = est - step0_host
    naive = arrivals - nominal - step0_host
    # urg_node-style EMA of (arrival - counter), over unwrapped counters
    unwrapped = np.cumsum(np.concatenate([[0], np.diff(counters) % (1 << 24)])).astype(np.float64) * MS_NS
    ema = np.empty(n)
    avg = None
    for k in range(n):
        sample = arrivals[k] - unwrapped[k]
        avg = sample if avg is None else avg + 0.01 * (sample - avg)
        ema[k] = (unwrapped[k] + avg - nominal) if k >= 100 else (arrivals[k] - nominal)
    ema_err = ema - step0_host
    keep = np.arange(n) >= int(warmup_s * 10)
    return {
        "duration_s": duration_s,
        "scans": n,
        "drift_ppm_true": drift_ppm,
        "drift_ppm_estimated": clock.drift_ppm,
        "tm_uncertainty_us": tm.uncertainty_ns / 1e3 if tm else None,
        "tm_offset_error_us": (tm.offset_ns - true_tm_offset) / 1e3 if tm else None,
        "latency_true_ms": (fixed + link.frame_ns / 2) / 1e6,
        "latency_estimated_ms": clock.latency_ns / 1e6,
        "counter_wraps": clock.wraps,
        "estimator": _stats(err[keep]),
        "estimator_all": _stats(err),
        "naive": _stats(naive[keep]),
        "ema": _stats(ema_err[keep]),
    }


def envelope_jitter_ns(host_times_ns: np.ndarray, period_ns: float = 1e8) -> np.ndarray:
    """Receive jitter of a real log: host times minus their lower envelope against the scan index (>= 0)."""
    from headrig.clock import _lower_envelope_line

    t = np.asarray(host_times_ns, dtype=np.float64)
    k = np.arange(len(t), dtype=np.float64)
    y = (t - t[0]) - k * period_ns
    slope, intercept = _lower_envelope_line(k, y)
    return np.maximum(y - (slope * k + intercept), 0.0)


__all__ = ["LinkModel", "envelope_jitter_ns", "simulate"]
