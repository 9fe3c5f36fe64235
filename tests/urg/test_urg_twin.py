"""The simulated URG-04LX answers byte-exactly: its replies equal documented and captured sensor bytes."""

from __future__ import annotations

import numpy as np
import pytest
import serial

from headrig.drivers.urg import protocol as p
from headrig.drivers.urg.twin import (
    RecordedSource,
    TwinFaults,
    TwinUnavailable,
    UrgTwin,
    device_counter_ms,
    register_twin,
    twin_for_url,
    unregister_twin,
)


class Session:
    """Drive a twin by hand in virtual time (no threads): what the scene simulator can do."""

    def __init__(self, twin: UrgTwin, t: int | None = None) -> None:
        self.twin, self.t = twin, twin.boot_ns + 1_000_000_000 if t is None else t
        self.conn = twin.connect(t)
        self.decoder = p.StreamDecoder()

    def ask(self, command: bytes, wait_ms: int = 20) -> list[p.Reply]:
        self.twin.write(self.conn, command, self.t)
        return self.run(wait_ms)

    def run(self, ms: int) -> list[p.Reply]:
        out: list[p.Reply] = []
        for _ in range(ms):
            self.t += 1_000_000
            out += self.decoder.feed(self.twin.read(self.conn, 1 << 16, self.t))
        return out

    def raw(self, command: bytes, wait_ms: int = 20) -> bytes:
        self.twin.write(self.conn, command, self.t)
        data = b""
        for _ in range(wait_ms):
            self.t += 1_000_000
            data += self.twin.read(self.conn, 1 << 16, self.t)
        return data


def wiki_twin() -> UrgTwin:
    # the unit on the URG Network wiki page
    return UrgTwin(serial="H0614967", firmware="3.1.00(18/Jan./2007)", boot_protocol="2.0", seed=1)


def test_identity_replies_equal_the_documented_ones(fixtures):
    s = Session(wiki_twin())
    assert s.raw(b"VV\n") == (fixtures / "wiki_urg04lx_fw3.1.00_VV_reply.bin").read_bytes()
    assert s.raw(b"PP\n") == (fixtures / "wiki_urg04lx_PP_reply.bin").read_bytes()
    ii = p.decode_reply(s.raw(b"II\n"))
    doc = p.decode_reply((fixtures / "wiki_urg04lx_II_reply.bin").read_bytes())
    assert ii.valid and set(ii.fields) == set(doc.fields)
    assert {k: ii.fields[k] for k in ("MODL", "LASR", "MESM", "STAT")} == {
        k: doc.fields[k] for k in ("MODL", "LASR", "MESM", "STAT")}
    # TIME is the millisecond counter in 6 hex digits (URG-04LX style)
    assert s.twin.counter_ms(s.t - 20_000_000) <= int(ii.fields["TIME"], 16) <= s.twin.counter_ms(s.t)


def test_status_replies_equal_captures(scip_dir):
    s = Session(wiki_twin())
    s.raw(b"BM\n")
    (bm,) = scip_dir.rglob("frmg5_urg04lx_ug01_BM_reply_status02_already_on.bin")
    assert s.raw(b"BM\n") == bm.read_bytes()
    (again,) = scip_dir.rglob("A_urg04lx_ug01_SCIP2.0_reply_when_already_in_2.0.bin")
    assert s.raw(b"SCIP2.0\n") == again.read_bytes()


def test_boots_in_scip1_and_switches():
    s = Session(UrgTwin(serial="H1"))
    assert s.raw(b"QT\n") == b"QT\nE\n\n"
    assert s.raw(b"SCIP2.0\n") == b"SCIP2.0\n0\n\n"
    assert s.raw(b"QT\n") == b"QT\n00P\n\n"
    assert s.raw(b"SCIP2.0\n") == b"SCIP2.0\n0Ee\n\n"


@pytest.mark.parametrize(("command", "status"), [
    (b"TM1\n", "04"), (b"TM2\n", "03"), (b"TM7\n", "01"), (b"GD0044072501\n", "10"),
    (b"MD0044077901000\n", "04"), (b"MD0725004401000\n", "05"), (b"MD00x4072501000\n", "01"),
    (b"MD004407250100\n", "0C"), (b"MD00440725010x0\n", "07"), (b"VV;" + b"x" * 17 + b"\n", "0G"),
    (b"VV;a-b\n", "0H"), (b"ZZ\n", "0E"), (b"SS123456\n", "02"), (b"SS019200\n", "03"), (b"HS0\n", "02"),
])
def test_refusals_follow_the_spec(command, status):
    s = Session(UrgTwin(boot_protocol="2.0"))
    (reply,) = s.ask(command)
    assert reply.valid and reply.status == status and reply.echo.text == command.decode().strip()


def test_time_adjust_mode():
    s = Session(UrgTwin(boot_protocol="2.0", drift_ppm=100.0, counter_start_ms=(1 << 24) - 1200))
    assert s.ask(b"TM0\n")[0].status == "00"
    assert s.ask(b"TM0\n")[0].status == "02"
    assert s.ask(b"QT\n")[0].status == "0E"  # everything else is refused in TM mode
    first = s.ask(b"TM1\n", 3)[0]
    s.run(200)
    later = s.ask(b"TM1\n", 3)[0]
    assert first.valid and later.valid
    assert abs(first.timestamp_ms - s.twin.counter_ms(s.t - 206_000_000)) <= 2
    assert later.timestamp_ms < first.timestamp_ms  # the 24-bit counter wrapped in between
    assert (later.timestamp_ms - first.timestamp_ms) % (1 << 24) in range(202, 207)
    assert s.ask(b"TM2\n")[0].status == "00"


def test_md_stream_at_10_hz_with_remaining_count():
    values = np.tile(np.arange(20, 20 + 682), (3, 1))
    twin = UrgTwin(RecordedSource(values), boot_protocol="2.0", motor_offset_ppm=0.0, seed=2)
    s = Session(twin)
    replies = s.ask(b"MD0044072501003\n", 400)
    assert replies[0].status == "00" and replies[0].values is None
    data = replies[1:]
    assert [r.scan.count for r in data] == [2, 1, 0] and all(r.status == "99" for r in data)
    stamps = [r.timestamp_ms for r in data]
    assert np.diff(stamps).tolist() == [100, 100]
    assert all(np.array_equal(r.values, values[0]) for r in data)
    assert not twin.laser_on and not twin.streaming  # a finite MD switches the laser off when done
    assert [sc.timestamp_ms for sc in twin.sent_scans] == stamps and all(sc.delivered for sc in twin.sent_scans)


def test_ms_clusters_and_skip():
    twin = UrgTwin(boot_protocol="2.0", motor_offset_ppm=0.0)
    s = Session(twin)
    replies = s.ask(b"MS0044072503100\n", 700)
    data = [r for r in replies if r.values is not None]
    assert len(data) >= 3 and data[0].scan.width == 2 and len(data[0].values) == 228
    assert set(np.diff([r.timestamp_ms for r in data])) <= {199, 200, 201}  # every other revolution
    sent = twin.sent_scans[0]
    assert np.array_equal(data[0].values, np.minimum(sent.values, 4095))


def test_faults_are_injected_and_logged():
    faults = TwinFaults(bad_checksum_rate=0.3, junk_rate=0.3, drop_rate=0.3, seed=5)
    twin = UrgTwin(boot_protocol="2.0", faults=faults, fast=True)
    conn = twin.connect()
    twin.write(conn, b"MD0044072501000\n")
    dec = p.StreamDecoder()
    replies = []
    while twin.scan_index < 200:
        replies += dec.feed(twin.read(conn, 1 << 16))
    kinds = [f.kind for f in twin.fault_log]
    assert {"bad_checksum", "junk", "drop"} <= set(kinds)
    valid = [r for r in replies if r.valid and r.values is not None]
    by_ts = {sc.timestamp_ms: sc for sc in twin.sent_scans}
    for r in valid:
        sent = by_ts[r.timestamp_ms]
        assert sent.fault in (None, "junk", "drop") and np.array_equal(r.values, sent.values)
    assert not any(by_ts[r.timestamp_ms].fault == "bad_checksum" for r in valid)


def test_unplug_and_reboot():
    twin = UrgTwin(boot_protocol="1.1", faults=TwinFaults(disconnects=((3, 0.05),)), fast=True)
    register_twin("unplug-test", twin)
    try:
        port = serial.serial_for_url("urgtwin://unplug-test", timeout=0.05)
        port.write(b"SCIP2.0\n")
        port.read(100)
        port.write(b"MD0044072501000\n")
        with pytest.raises(serial.SerialException):
            for _ in range(100):
                port.read(5000)
        port.close()
        with pytest.raises(serial.SerialException, match="unplugged"):
            serial.serial_for_url("urgtwin://unplug-test")
        import time
        time.sleep(0.06)
        port = serial.serial_for_url("urgtwin://unplug-test", timeout=0.05)
        port.write(b"QT\n")
        assert port.read(100) == b"QT\nE\n\n"  # rebooted: SCIP 1.1 again
        assert twin.boots == 2 and len(twin.back_online) == 1
        with pytest.raises(serial.SerialException, match="already open"):
            serial.serial_for_url("urgtwin://unplug-test")
        port.close()
    finally:
        unregister_twin("unplug-test")


def test_url_registry():
    twin = twin_for_url("urgtwin://?serial=H7654321&protocol=2.0&fast=1")
    assert twin.serial == "H7654321" and twin.fast and twin.protocol == "2.0"
    assert twin_for_url("urgtwin://?serial=H7654321&protocol=2.0&fast=1") is twin
    with pytest.raises(TwinUnavailable, match="no URG twin registered"):
        twin_for_url("urgtwin://nobody")
    with pytest.raises(ValueError, match="unknown option"):
        twin_for_url("urgtwin://?colour=red")


def test_offline_encoders_match_the_live_twin():
    """The simulator's offline path (pure encoders, virtual time) gives the bytes the live twin sends."""
    twin = UrgTwin(RecordedSource(np.arange(20, 702)[None, :]), boot_protocol="2.0", seed=3)
    s = Session(twin)
    s.raw(b"MD0044072501000\n")
    data = s.raw(b"", 150)
    sent = twin.sent_scans[0]
    expected = p.encode_md_reply(sent.values, sent.timestamp_ms)
    assert expected in data
    assert sent.timestamp_ms == device_counter_ms(twin.true_ns(twin.device_ns(sent.step0_ns)), twin.boot_ns)
