"""The real URG driver against the twin, through the real pyserial transport (``urgtwin://``)."""

from __future__ import annotations

import time
from collections import Counter

import numpy as np
import pytest

from headrig.bus import Bus
from headrig.config import DeviceConfig, parse_rig
from headrig.drivers.urg.driver import UrgDevice, candidate_urls, default_topic
from headrig.drivers.urg.protocol import StreamDecoder, laser_scan_from_reply, values_from_ranges
from headrig.drivers.urg.twin import TwinFaults, UrgTwin, register_twin, room_source, unregister_twin
from headrig.errors import ConfigError, DeviceOpenError
from headrig.messages import DIAG_ERROR, LaserScan, RawBytes, TimeSync, messages_equal
from headrig.registry import device_class


@pytest.fixture
def twins():
    names: list[str] = []

    def add(name: str, twin: UrgTwin) -> str:
        names.append(name)
        return register_twin(name, twin)

    yield add
    for n in names:
        unregister_twin(n)


def urg(name: str, url: str, bus: Bus, **options) -> UrgDevice:
    return UrgDevice(DeviceConfig(name, "urg", url, name, options=options), bus)


def drain(sub) -> list:
    out = []
    while (env := sub.get(0)) is not None:
        out.append(env)
    return out


def wait_until(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def truth_of(twin: UrgTwin) -> dict[int, list]:
    table: dict[int, list] = {}
    for sent in twin.sent_scans:
        table.setdefault(sent.timestamp_ms, []).append(sent)
    return table


def matching_sent(scan: LaserScan, truth: dict[int, list]):
    values = values_from_ranges(scan.ranges_mm, scan.error_codes)
    for sent in truth.get(scan.device_time_ms, []):
        if np.array_equal(values, sent.values):
            return sent
    return None


def test_registered_and_configurable():
    assert device_class("urg") is UrgDevice
    rig = parse_rig({"device": [{"name": "laser_horizontal", "kind": "urg", "url": "/dev/ttyACM*",
                                 "options": {"serial": "H1620274", "cluster": 2}}]})
    assert rig.devices[0].options["serial"] == "H1620274"
    with pytest.raises(ConfigError, match="unknown key 'clustr'"):
        parse_rig({"device": [{"name": "l", "kind": "urg", "url": "x", "options": {"clustr": 2}}]})
    with pytest.raises(ConfigError, match=r"cluster must be 0\.\.99"):
        parse_rig({"device": [{"name": "l", "kind": "urg", "url": "x", "options": {"cluster": 100}}]})
    with pytest.raises(ConfigError, match="needs a url"):
        parse_rig({"device": [{"name": "l", "kind": "urg"}]})
    assert default_topic("laser_vertical") == "/laser/vertical/scan"
    assert default_topic("front") == "/laser/front/scan"
    assert urg("x", "urgtwin://a", Bus(), topic="/scan").topic == "/scan"


def test_streams_with_accurate_stamps_and_a_decodable_raw_log(twins):
    """Real time: a SCIP 1.1 sensor whose clock runs 50 ppm fast; ~2 s of 10 Hz scans."""
    twin = UrgTwin(serial="H0000007", drift_ppm=50.0, counter_start_ms=(1 << 24) - 600, seed=4)
    url = twins("rt", twin)
    bus = Bus()
    sub = bus.subscribe("test", ["/laser/*", "/time_sync/*", "/raw/*"], maxsize=100000)
    dev = urg("laser_horizontal", url, bus).start()
    try:
        assert wait_until(lambda: dev.counters["scans"] >= 18, 6.0), dev.last_error
    finally:
        dev.stop()
    envelopes = drain(sub)
    scans = [e.message for e in envelopes if e.topic == "/laser/horizontal/scan"]
    syncs = [e.message for e in envelopes if isinstance(e.message, TimeSync)]
    rx = b"".join(e.message.data for e in envelopes if e.topic == "/raw/laser_horizontal")
    tx = b"".join(e.message.data for e in envelopes if e.topic == "/raw/laser_horizontal/tx")
    assert len(scans) >= 18 and all(s.frame_id == "laser_horizontal" for s in scans)
    assert [s.seq for s in scans] == list(range(1, len(scans) + 1))
    truth = truth_of(twin)
    step_ns = twin.geometry.step_period_ns
    errors_ms = []
    for scan in scans:
        sent = matching_sent(scan, truth)
        assert sent is not None, f"scan {scan.seq} is not what the twin sent"
        errors_ms.append((scan.stamp_ns - (sent.step0_ns + 44 * step_ns)) / 1e6)
    print("stamp errors (ms):", np.round(errors_ms, 3))
    assert max(abs(e) for e in errors_ms) < 2.0  # the first scans, before the phase fit has settled
    assert {s.source for s in syncs} == {"laser_horizontal:tm", "laser_horizontal:scan"}
    assert dev._clock.wraps == 1  # the counter wrapped during the run
    # the bytes on /raw decode, offline, into the very scans that were published
    replies = [r for r in StreamDecoder().feed(rx) if r.values is not None]
    assert len(replies) >= len(scans)
    assert all(np.array_equal(values_from_ranges(s.ranges_mm, s.error_codes), r.values)
               for s, r in zip(scans, replies[-len(scans):]))
    assert tx.startswith(b"QT\nSCIP2.0\nQT\nVV\nPP\nII\nTM0\nTM1\n") and tx.endswith(b"BM\nMD0044072501000\nQT\n")
    # stop sent QT: the laser is off and nothing streams
    assert twin.commands[-1][1] == "QT" and not twin.laser_on and not twin.streaming
    diag = dev.diagnostic_status()
    assert diag.value("serial") == "H0000007" and diag.value("scip1_switches") == "1"
    assert diag.value("rejected_scans") == "0" and diag.value("tm_syncs") == "1"
    assert diag.hardware_id == "laser_horizontal (H0000007)"


def test_survives_ten_minutes_of_faulty_stream(twins):
    """6000+ scans = 10 minutes of 10 Hz streaming from a twin in fast mode (scans are sent as fast as the
    driver reads them, on a virtual clock): bad check characters, junk, dropped bytes, two stalls, two
    unplugs and a hardware-fault status. Stalls and unplugs last real seconds."""
    faults = TwinFaults(bad_checksum_rate=0.01, junk_rate=0.01, drop_rate=0.01,
                        stalls=((1500, 0.3), (3000, 2.0)), disconnects=((2000, 0.4), (4500, 0.4)),
                        status_faults=((1000, "55"), (1010, "98")), seed=11)
    twin = UrgTwin(serial="H0000042", faults=faults, fast=True, seed=5)
    url = twins("faulty", twin)
    bus = Bus()
    sub = bus.subscribe("test", ["/laser/*"], maxsize=100000)
    dev = urg("laser_vertical", url, bus, time_sync_exchanges=3)
    dev.start()
    t0 = time.monotonic()
    try:
        while dev.counters["scans"] < 6000 and time.monotonic() - t0 < 60:
            time.sleep(0.01)
    finally:
        dev.stop()
    assert dev.counters["scans"] >= 6000, "10 minutes of scans did not get through in 60 s"
    envelopes = drain(sub)
    published = [e.message for e in envelopes]
    print(f"{len(published)} scans published in {time.monotonic() - t0:.1f} s; errors {dict(dev.errors)}; "
          f"faults {Counter(f.kind for f in twin.fault_log)}")
    # no crash, and the thread ended cleanly
    assert dev.errors["internal"] == 0 and dev.state == "stopped"
    # no invalid scan published: each one is byte-for-byte a scan the twin sent, never a corrupted one
    truth = truth_of(twin)
    delivered = [s for s in twin.sent_scans if s.delivered]
    matched = []
    for scan in published:
        sent = matching_sent(scan, truth)
        assert sent is not None and sent.fault != "bad_checksum", f"published a scan the twin never sent: {scan}"
        matched.append(sent)
    # every intact scan that reached the host was published
    intact = [s for s in delivered if s.fault in (None, "junk")]
    assert len(published) >= len(intact) and len(published) >= 6000
    published_ids = {id(s) for s in matched}
    assert all(id(s) in published_ids for s in intact)
    # every fault counted
    kinds = Counter(f.kind for f in twin.fault_log)
    damaged = [s for s in delivered if s.fault in ("bad_checksum", "drop") and id(s) not in published_ids]
    assert dev.errors["checksum"] >= sum(1 for s in delivered if s.fault == "bad_checksum")
    assert dev.errors["junk"] >= sum(1 for s in delivered if s.fault == "junk")
    rejected = dev.errors["checksum"] + dev.errors["framing"] + dev.errors["unexpected"]
    assert rejected + dev.errors["junk"] >= len(damaged) + sum(1 for s in delivered if s.fault == "junk")
    assert dev.counters["unterminated_replies"] >= sum(
        1 for s in delivered if s.fault == "drop" and id(s) in published_ids)
    assert dev.errors["stall"] == 1 and dev.counters["gaps"] >= 1  # the long stall; the short one is a gap
    assert dev.errors["disconnect"] >= kinds["disconnect"] + 1 and dev.reconnects >= 3
    assert dev.errors["status"] == 2 and dev.counters["hardware_faults"] == 1
    assert dev.hardware_fault == ""  # status 98 cleared it
    assert dev.switched_from_scip1 == 1 + kinds["disconnect"]  # every reboot comes back in SCIP 1.1
    # back within 2 s of the sensor reappearing, after each unplug and after the long stall
    arrivals = [e.log_time_ns for e in envelopes]
    ends = [wall for _, wall in twin.back_online]
    stall = next(f for f in twin.fault_log if f.kind == "stall" and "2.00" in f.detail)
    ends.append(time.time_ns() - int((time.monotonic() - (stall.mono_s + 2.0)) * 1e9))
    for end in ends:
        first_after = min(a for a in arrivals if a > end)
        assert (first_after - end) / 1e9 < 2.0, f"no scan for {(first_after - end) / 1e9:.2f} s after recovery"


def test_two_identical_units_on_swapped_ports(twins):
    """Entries name their unit by serial number; the ports enumerate the other way round."""
    front = UrgTwin(room_source(seed=1), serial="H0000001", fast=True, seed=1)
    down = UrgTwin(room_source(seed=2, position_mm=(800.0, 2000.0)), serial="H0000002", fast=True, seed=2)
    url_a = twins("portA", down)   # the vertical unit enumerated first
    url_b = twins("portB", front)
    bus = Bus()
    sub = bus.subscribe("test", ["/laser/*"], maxsize=100000)
    horizontal = urg("laser_horizontal", url_a, bus, serial="H0000001", alternate_urls=(url_b,),
                     time_sync_exchanges=2)
    vertical = urg("laser_vertical", "urgtwin://port*", bus, serial="H0000002", time_sync_exchanges=2)
    horizontal.start()
    vertical.start()
    try:
        assert wait_until(lambda: horizontal.counters["scans"] >= 40 and vertical.counters["scans"] >= 40, 20)
    finally:
        horizontal.stop()
        vertical.stop()
    envelopes = drain(sub)
    by_topic: dict[str, list[LaserScan]] = {}
    for e in envelopes:
        by_topic.setdefault(e.topic, []).append(e.message)
    assert set(by_topic) == {"/laser/horizontal/scan", "/laser/vertical/scan"}
    for topic, twin, frame in (("/laser/horizontal/scan", front, "laser_horizontal"),
                               ("/laser/vertical/scan", down, "laser_vertical")):
        truth = truth_of(twin)
        assert all(s.frame_id == frame for s in by_topic[topic])
        assert all(matching_sent(s, truth) is not None for s in by_topic[topic]), topic
    assert horizontal.url_in_use == url_b and vertical.url_in_use == url_a
    assert horizontal.diagnostic_status().value("serial") == "H0000001"


def test_missing_unit_is_a_clear_error(twins):
    twins("slot1", UrgTwin(serial="H0000001", fast=True))
    twins("slot2", UrgTwin(serial="H0000002", fast=True))
    dev = urg("laser_horizontal", "urgtwin://slot*", Bus(), serial="H0009999", time_sync_exchanges=0)
    with pytest.raises(DeviceOpenError) as info:
        dev.open()
    message = str(info.value)
    assert "no URG with serial H0009999" in message
    assert "urgtwin://slot1: unit H0000001" in message and "urgtwin://slot2: unit H0000002" in message
    dev.close()
    assert candidate_urls("urgtwin://slot*") == ["urgtwin://slot1", "urgtwin://slot2"]
    with pytest.raises(DeviceOpenError, match="no port matches"):
        urg("l", "/dev/does-not-exist-*", Bus()).open()
    with pytest.raises(DeviceOpenError, match="cannot open"):
        urg("l", "urgtwin://nobody", Bus()).open()


def test_recovers_a_sensor_left_in_time_adjust_mode_or_streaming(twins):
    stuck = UrgTwin(serial="H1", boot_protocol="2.0", fast=True)
    stuck.tm_mode = True  # a previous session died between TM0 and TM2
    streaming = UrgTwin(serial="H2", boot_protocol="2.0", fast=True)
    conn = streaming.connect()
    streaming.write(conn, b"MD0000076801000\n")  # someone else's stream, other parameters
    streaming.read(conn, 100000)
    streaming.close(conn)
    for name, twin in (("stuck", stuck), ("busy", streaming)):
        bus = Bus()
        sub = bus.subscribe("t", ["/laser/*"], maxsize=1000)
        dev = urg("laser_x", twins(name, twin), bus, time_sync_exchanges=2)
        dev.open()
        try:
            for _ in range(20):
                dev.poll()
        finally:
            dev.close()
        scans = [e.message for e in drain(sub)]
        assert scans and all(len(s.ranges_mm) == 682 for s in scans), name
        assert not twin.tm_mode


def test_hardware_fault_status_raises_the_diagnostic_level():
    from headrig.drivers.urg.protocol import ScanRequest, decode_reply, encode_reply

    dev = urg("laser_horizontal", "urgtwin://x", Bus())
    dev.state = "running"
    dev._last_message_mono = time.monotonic_ns()
    dev._handle(decode_reply(encode_reply(ScanRequest().echo(), "55")), 0)
    status = dev.diagnostic_status()
    assert status.level == DIAG_ERROR and "hardware fault: status 55" in status.message
    assert status.value("hardware_fault").startswith("status 55: hardware trouble")
    dev._handle(decode_reply(encode_reply(ScanRequest().echo(), "98")), 0)
    assert dev.diagnostic_status().level != DIAG_ERROR and dev.errors["status"] == 2


def test_raw_log_redecodes_to_identical_scans():
    """What the simulator does offline: encoder bytes → the decoder → the same LaserScan as live."""
    source = room_source(seed=9)
    from headrig.drivers.urg.protocol import encode_md_reply

    values = source(123_000_000)[44:726]
    raw = encode_md_reply(values, 4242)
    (reply,) = [r for r in StreamDecoder().feed(raw) if r.values is not None]
    a = laser_scan_from_reply(reply, 5_000_000_000, "laser_horizontal", 1)
    (again,) = [r for r in StreamDecoder().feed(raw) if r.values is not None]
    b = laser_scan_from_reply(again, 5_000_000_000, "laser_horizontal", 1)
    assert messages_equal(a, b)
    assert isinstance(RawBytes(0, "x", raw), RawBytes)
