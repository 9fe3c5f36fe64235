"""The imu device kind end to end: real driver, real transport, simulated IMU behind imutwin://."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from headrig.bus import Bus
from headrig.config import DeviceConfig, parse_rig
from headrig.drivers.imu import twin as imutwin
from headrig.drivers.imu import xsens
from headrig.drivers.imu.device import ImuDevice, ImuOptions
from headrig.errors import DeviceOpenError, UnsupportedDeviceError
from headrig.messages import ImuSample, MagneticField, RawBytes


def test_the_tokin_protocol_is_refused_with_advice() -> None:
    with pytest.raises(UnsupportedDeviceError, match=r"no public protocol.*headrig capture.*tools/capture.py"):
        parse_rig({"device": [{"name": "imu", "kind": "imu", "url": "/dev/ttyUSB0",
                               "options": {"protocol": "nec_tokin_a3u9s"}}]})


def test_config_accepts_xsens_and_witmotion_and_checks_rates() -> None:
    rig = parse_rig({"device": [
        {"name": "a", "kind": "imu", "url": "imutwin://?protocol=xsens", "options": {"protocol": "xsens"}},
        {"name": "b", "kind": "imu", "url": "imutwin://?protocol=witmotion",
         "options": {"protocol": "witmotion", "rate_hz": 125.0}}]})
    assert [d.kind for d in rig.devices] == ["imu", "imu"]
    with pytest.raises(Exception, match="offers rate_hz"):
        parse_rig({"device": [{"name": "b", "kind": "imu", "url": "x",
                               "options": {"protocol": "witmotion", "rate_hz": 123.0}}]})


def run_device(name: str, twin: imutwin.ImuTwin, options: dict, seconds: float = 1.2):
    url = imutwin.register_twin(name, twin)
    bus = Bus()
    sub = bus.subscribe("test", maxsize=100000)
    dev = ImuDevice(DeviceConfig(name=name, kind="imu", url=url, frame_id="imu", options=options), bus)
    dev.start()
    time.sleep(seconds)
    dev.stop()
    imutwin.unregister_twin(name)
    envs = []
    while (e := sub.get(timeout=0)) is not None:
        envs.append(e)
    return dev, envs


@pytest.mark.parametrize("protocol", ["xsens", "witmotion"])
def test_streams_at_the_device_rate_with_device_clock_stamps(protocol: str) -> None:
    source = imutwin.head_motion_source(seed=3)
    twin = imutwin.ImuTwin(protocol, 125.0, source, measuring=protocol == "witmotion")
    dev, envs = run_device(f"imu_{protocol}", twin, {"protocol": protocol, "rate_hz": 125.0})
    imu = [e.message for e in envs if e.topic == "/imu/data"]
    mag = [e.message for e in envs if e.topic == "/imu/mag"]
    raw = [e.message for e in envs if e.topic == f"/raw/imu_{protocol}"]
    assert all(isinstance(m, ImuSample) for m in imu) and all(isinstance(m, MagneticField) for m in mag)
    assert len(imu) >= 100, f"{len(imu)} samples in ~1.1 s of streaming"
    assert len(mag) == len(imu)
    assert raw and all(isinstance(r, RawBytes) for r in raw)
    stamps = np.array([m.stamp_ns for m in imu])
    assert np.all(np.diff(stamps) >= 0)
    # stamps follow the device clock: even 8 ms spacing even though reads come in bursts
    spacing = np.diff(stamps[20:]) / 1e6
    assert np.median(spacing) == pytest.approx(8.0, abs=0.3)
    assert np.percentile(np.abs(spacing - 8.0), 90) < 1.0
    # every published value is what the simulated IMU measured at that device time (no garbage)
    for m in imu[::10]:
        accel, gyro, _ = source(m.device_time_ns)
        tol = 16 * 9.81 / 32768 if protocol == "witmotion" else 1e-5
        assert m.accel_mps2 == pytest.approx(accel, abs=tol)
        gtol = np.radians(2000) / 32768 if protocol == "witmotion" else 1e-6
        assert m.gyro_radps == pytest.approx(gyro, abs=gtol)
    assert dev.errors.get("checksum", 0) == 0
    status = dict(dev.diagnostic_status().values)
    assert status["protocol"] == protocol
    if protocol == "xsens":
        # the driver configured the MTi: GoToConfig, SetOutputConfiguration, GoToMeasurement
        mids = [xsens.XsensFramer().feed(w)[0].mid for w in twin.writes]
        assert mids == [xsens.MID_GOTO_CONFIG, xsens.MID_SET_OUTPUT_CONFIGURATION, xsens.MID_GOTO_MEASUREMENT]
        tx = [e.message for e in envs if e.topic == "/raw/imu_xsens/tx"]
        assert b"".join(r.data for r in tx) == b"".join(twin.writes)
        assert [m.seq for m in imu] == list(range(imu[0].seq, imu[0].seq + len(imu)))


def test_corrupt_packets_are_counted_never_published() -> None:
    source = imutwin.head_motion_source(seed=1)
    twin = imutwin.ImuTwin("xsens", 125.0, source, imutwin.TwinFaults(corrupt_every=10, junk_every=7))
    dev, envs = run_device("imu_bad", twin, {"protocol": "xsens", "configure": False}, seconds=1.0)
    imu = [e.message for e in envs if e.topic == "/imu/data"]
    assert dev.errors["checksum"] >= 8
    counters = {m.seq % 65536 for m in imu}
    assert not any(c % 10 == 9 for c in counters), "a corrupted packet was published"
    for m in imu:
        accel, _, _ = source(m.device_time_ns)
        assert m.accel_mps2 == pytest.approx(accel, abs=1e-5)


def test_a_device_that_does_not_answer_fails_to_open_with_a_clear_error() -> None:
    url = imutwin.register_twin("mute", imutwin.ImuTwin("witmotion", 125.0))
    dev = ImuDevice(DeviceConfig(name="mute", kind="imu", url=url,
                                 options={"protocol": "xsens", "command_timeout_s": 0.2}), Bus())
    with pytest.raises(DeviceOpenError, match=r"no GoToConfig acknowledgement.*Xsens MTi at 115200"):
        dev.open()
    dev.close()
    imutwin.unregister_twin("mute")


def test_options_validate() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        ImuOptions(rate_hz=0)


def test_device_counters_unwrap_across_their_wrap() -> None:
    from headrig.drivers.imu.device import ImuDecoder

    twin = imutwin.ImuTwin("xsens", 125.0, imutwin.static_source(), packet_counter_start=65530,
                           sample_time_fine_start=(1 << 32) - 250)
    dec = ImuDecoder("xsens", 125.0)
    readings = [r for _, raw in twin.encode_range(0, 20) for r in dec.feed(raw)]
    times = [r.device_time_ns for r in readings]
    assert len(readings) == 20 and dec.dropped_samples == 0
    assert all(b - a == 8_000_000 for a, b in itertools.pairwise(times))
    assert [r.seq for r in readings] == list(range(65530, 65550))


def test_lost_packets_are_counted_from_the_packet_counter() -> None:
    from headrig.drivers.imu.device import ImuDecoder

    twin = imutwin.ImuTwin("xsens", 125.0)
    dec = ImuDecoder("xsens", 125.0)
    packets = twin.encode_range(0, 30)
    for k, (_, raw) in enumerate(packets):
        if k not in (10, 11, 20):
            dec.feed(raw)
    assert dec.dropped_samples == 3


def test_stamps_follow_a_drifting_device_clock_through_usb_jitter() -> None:
    """Device clock 200 ppm fast, arrivals 1-4 ms late, often two samples per read (USB-serial buffering):
    stamps land within a fraction of a millisecond of the true sample times."""
    from headrig.drivers.imu.device import ImuDecoder

    rng = np.random.default_rng(5)
    twin = imutwin.ImuTwin("xsens", 125.0, imutwin.static_source())
    bus = Bus()
    sub = bus.subscribe("t", "/imu/data", maxsize=100000)
    dev = ImuDevice(DeviceConfig(name="imu", kind="imu", url="imutwin://?protocol=xsens",
                                 options={"protocol": "xsens"}), bus)
    dev.decoder = ImuDecoder("xsens", 125.0)
    t0 = 1_760_000_000_000_000_000
    truth = {}
    n = 1250 * 2  # 20 s
    packets = twin.encode_range(0, n)
    k = 0
    while k < n:
        burst = 2 if rng.random() < 0.3 else 1  # two samples in one read (16 ms apart) now and then
        chunk = packets[k:k + burst]
        last_device_ns = chunk[-1][0]
        true_host = t0 + round(last_device_ns / (1 + 200e-6))
        arrival = true_host + int(rng.uniform(1e6, 4e6))
        for dev_ns, _ in chunk:
            truth[dev_ns] = t0 + round(dev_ns / (1 + 200e-6))
        dev._publish(dev.decoder.feed(b"".join(raw for _, raw in chunk)), arrival)
        k += burst
    samples = []
    while (e := sub.get(timeout=0)) is not None:
        samples.append(e.message)
    err_ms = np.array([(s.stamp_ns - truth[s.device_time_ns]) / 1e6 for s in samples[625:]])
    # the estimator cannot see the minimum latency (1 ms): stamps are late by about that, and steady
    assert np.median(err_ms) == pytest.approx(1.0, abs=0.3)
    assert np.percentile(np.abs(err_ms - np.median(err_ms)), 95) < 0.3
    drift = dev.clock.model.drift_ppm
    assert drift == pytest.approx(-200, abs=30)
