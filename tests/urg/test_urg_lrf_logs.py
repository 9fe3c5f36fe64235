"""Real URG-04LX scans (BreezySLAM logs, LGPL-3.0, read from ../shared) through the protocol and the driver."""

from __future__ import annotations

import time

import numpy as np

from headrig.bus import Bus
from headrig.config import DeviceConfig
from headrig.drivers.urg.driver import UrgDevice
from headrig.drivers.urg.protocol import (
    ScanRequest,
    decode_stream,
    encode_md_ack,
    encode_md_reply,
    laser_scan_from_reply,
    values_from_ranges,
)
from headrig.drivers.urg.twin import (
    RecordedSource,
    UrgTwin,
    load_breezyslam_log,
    register_twin,
    unregister_twin,
)


def test_real_scans_round_trip_through_the_protocol(lrf_dir):
    for log in ("exp1", "exp2"):
        host_us, scans = load_breezyslam_log(lrf_dir / f"breezyslam_{log}_urg04lx_mines_rover.dat")
        assert scans.shape[1] == 682 and len(scans) in (756, 641)
        stamps = (host_us // 1000) % (1 << 24)
        stream = encode_md_ack(ScanRequest("MD", 44, 725, 1)) + b"".join(
            encode_md_reply(v, int(t)) for v, t in zip(scans, stamps))
        for chunk in (None, 777):
            replies, counters = decode_stream(stream, chunk_size=chunk)
            data = [r for r in replies if r.values is not None]
            assert counters.invalid == 0 and len(data) == len(scans)
            assert all(np.array_equal(r.values, v) for r, v in zip(data, scans))
            assert [r.timestamp_ms for r in data] == stamps.tolist()
        scan = laser_scan_from_reply(data[0], 0, "laser")
        zero = scans[0] == 0
        assert np.isposinf(scan.ranges_mm[zero]).all()  # BreezySLAM's "no return" → +inf
        codes = (scans[0] > 0) & (scans[0] < 20)
        assert np.isnan(scan.ranges_mm[codes]).all() and (scan.error_codes[codes] == scans[0][codes]).all()
        assert np.array_equal(values_from_ranges(scan.ranges_mm, scan.error_codes), scans[0])


def test_real_scans_through_the_twin_and_the_driver(lrf_dir):
    _, scans = load_breezyslam_log(lrf_dir / "breezyslam_exp2_urg04lx_mines_rover.dat")
    rows = {v.tobytes() for v in scans.astype(np.int64)}
    twin = UrgTwin(RecordedSource(scans), serial="H0000555", fast=True)
    url = register_twin("breezy", twin)
    bus = Bus()
    sub = bus.subscribe("t", ["/laser/*"], maxsize=10000)
    dev = UrgDevice(DeviceConfig("laser_horizontal", "urg", url, "laser_horizontal",
                                 options={"time_sync_exchanges": 2}), bus)
    try:
        dev.start()
        deadline = time.monotonic() + 20
        while dev.counters["scans"] < len(scans) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        dev.stop()
        unregister_twin("breezy")
    published = []
    while (env := sub.get(0)) is not None:
        published.append(env.message)
    assert len(published) >= len(scans)
    assert all(values_from_ranges(s.ranges_mm, s.error_codes).tobytes() in rows for s in published)
    assert dev.errors.total() == 0
