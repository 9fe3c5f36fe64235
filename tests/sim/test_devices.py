"""Every simulated device stream goes through its twin's real bytes and the driver's real decoder: the
recorded messages are exactly what decoding the recorded /raw bytes gives, stamped by the drivers' clock
models close to the true acquisition times."""

from __future__ import annotations

import numpy as np
import pytest

from headrig.bus import Envelope
from headrig.drivers.imu.device import ImuDecoder
from headrig.drivers.remote import protocol as evdev
from headrig.drivers.urg.protocol import URG_04LX, StreamDecoder, ranges_from_values
from headrig.messages import (
    CameraInfo,
    ImuSample,
    LaserScan,
    ModeChange,
    RawBytes,
    RemoteEvent,
    StereoFramePair,
)
from headrig.sim.simulation import Simulation

from .conftest import scene_from

SCENE = """
seed = 11
name = "tiny"
[room]
size_mm = [4200, 3200, 2400]
decor = false
[operator]
start_mm = [2100, 1500]
[[table]]
center_mm = [2100, 2400]
size_mm = [1000, 600]
[[door]]
wall = "y0"
offset_mm = 600
"""


@pytest.fixture(scope="module")
def recorded() -> tuple[Simulation, list[Envelope], dict]:
    sim = Simulation(scene_from(SCENE), "room", duration_s=3.0, seed=4)
    devices = sim.device_streams()
    for dev in devices:
        twin = getattr(dev, "twin", None)
        if twin is not None and hasattr(twin, "sent_scans"):
            twin.record = True  # keep the true step-0 time of every scan the URG twin sent
    envs = []
    for topic, message in sim.static_messages(devices):
        envs.append(Envelope(topic, message, sim.t0_ns))
    import heapq

    for log_time, _o, topic, msg in heapq.merge(*(d.stream() for d in devices), key=lambda e: (e[0], e[1])):
        envs.append(Envelope(topic, msg, log_time))
    return sim, envs, {d.name: d for d in devices}


def _topic(envs: list[Envelope], topic: str) -> list[Envelope]:
    return [e for e in envs if e.topic == topic]


@pytest.mark.parametrize("name", ["horizontal", "vertical"])
def test_urg_scans_are_the_decoded_raw_bytes(recorded, name):
    _sim, envs, _devices = recorded
    scans = [e.message for e in _topic(envs, f"/laser/{name}/scan")]
    raw = [e.message for e in _topic(envs, f"/raw/{name}")]
    tx = b"".join(e.message.data for e in _topic(envs, f"/raw/{name}/tx"))
    assert len(scans) >= 25 and all(isinstance(m, RawBytes) for m in raw)
    # the host brought the sensor up as the driver does: SCIP 1.1 boot, switch, identity, TM burst, stream
    for command in (b"QT\n", b"SCIP2.0\n", b"VV\n", b"PP\n", b"II\n", b"TM0\n", b"TM1\n", b"TM2\n", b"BM\n",
                    b"MD0044072501000\n"):
        assert command in tx, command
    decoder = StreamDecoder()
    replies = [r for m in raw for r in decoder.feed(m.data) if r.command == "MD" and r.status == "99"]
    assert len(replies) == len(scans)
    for reply, scan in zip(replies, scans):
        assert isinstance(scan, LaserScan)
        ranges, codes = ranges_from_values(reply.values)
        np.testing.assert_array_equal(scan.ranges_mm, ranges)  # NaN-aware: same REP-117 mapping
        np.testing.assert_array_equal(scan.error_codes, codes)
        assert scan.device_time_ms == reply.timestamp_ms
        assert len(scan.ranges_mm) == 682 and scan.frame_id == f"laser_{name}"
    # REP-117: no return within 5.6 m = +inf, any other error code = NaN (never a number); error_codes
    # keeps the code of every value that was one
    all_codes = np.concatenate([s.error_codes for s in scans])
    all_ranges = np.concatenate([s.ranges_mm for s in scans])
    assert np.all(np.isnan(all_ranges[(all_codes > 0)]))
    assert np.all(np.isfinite(all_ranges[all_codes == 0]) | np.isposinf(all_ranges[all_codes == 0]))


@pytest.mark.parametrize("name", ["horizontal", "vertical"])
def test_urg_stamps_are_the_first_value_time_within_a_millisecond(recorded, name):
    """stamp = host time of ranges_mm[0] = step-0 time + 44 steps, from the driver's clock model over a
    drifting 24-bit device clock and a jittery USB link."""
    _sim, envs, devices = recorded
    scans = [e.message for e in _topic(envs, f"/laser/{name}/scan")]
    sent = devices[name].twin.sent_scans
    step_ns = URG_04LX.step_period_ns
    truth = np.array([s.step0_ns for s in sent[:len(scans)]], float) + 44 * step_ns
    stamps = np.array([s.stamp_ns for s in scans], float)
    err_ms = (stamps - truth) / 1e6
    assert np.all(np.abs(err_ms) < 2.0), err_ms
    assert np.median(np.abs(err_ms)) < 1.0
    # the log time is the bytes' arrival: after the scan's last step
    arrivals = np.array([e.log_time_ns for e in _topic(envs, f"/laser/{name}/scan")], float)
    assert np.all(arrivals > truth + (725 - 44) * step_ns)


def test_imu_samples_are_the_decoded_xsens_bytes(recorded):
    _sim, envs, _devices = recorded
    samples = [e.message for e in _topic(envs, "/imu/data")]
    mags = [e.message for e in _topic(envs, "/imu/mag")]
    raw = _topic(envs, "/raw/imu")
    tx = b"".join(e.message.data for e in _topic(envs, "/raw/imu/tx"))
    assert tx.startswith(bytes.fromhex("FAFF3000"))  # GoToConfig first, as the driver configures
    assert 3 * 125 - 10 <= len(samples) <= 3 * 125 and len(mags) == len(samples)
    decoder = ImuDecoder("xsens", 125.0)
    decoded = []
    for env in raw:
        decoded += decoder.feed(env.message.data)
    # the first sample comes with the last acknowledgement, which the driver reads while configuring
    decoded = decoded[len(decoded) - len(samples):]
    for reading, sample in zip(decoded, samples):
        assert isinstance(sample, ImuSample)
        assert sample.accel_mps2 == reading.accel_mps2 and sample.gyro_radps == reading.gyro_radps
        assert sample.device_time_ns == reading.device_time_ns
    # stamps: the device clock mapped through the offset + drift model, never after the arrival
    stamps = np.array([s.stamp_ns for s in samples])
    arrivals = np.array([e.log_time_ns for e in _topic(envs, "/imu/data")])
    assert np.all(np.diff(stamps) > 0) and np.all(stamps <= arrivals)
    period = np.diff(stamps[len(stamps) // 2:]) / 1e6
    assert abs(float(np.median(period)) - 8.0) < 0.05
    # gravity is there, in m/s² (the MTData2 float32 values, decoded)
    g = np.linalg.norm(np.array([s.accel_mps2 for s in samples[:50]]), axis=1)
    assert np.all(np.abs(g - 9.81) < 0.6)


def test_remote_events_and_mode_switches_come_from_the_real_decoder_and_mode_manager(recorded):
    sim, envs, _devices = recorded
    events = [e.message for e in _topic(envs, "/remote/joy")]
    raw = b"".join(e.message.data for e in _topic(envs, "/raw/remote"))
    decoded = [d.event for d in evdev.InputEventDecoder("64").feed(raw) if d.valid]
    keys = [(ev.code, ev.value) for ev in decoded if ev is not None and ev.type == evdev.EV_KEY]
    assert [(e.key_code, e.value) for e in events] == keys
    press = events[0]
    assert isinstance(press, RemoteEvent) and press.key_name == "KEY_1" and press.value == 1
    assert press.button_names[press.button_codes.index(press.key_code)] == "KEY_1"
    assert press.buttons[press.button_codes.index(press.key_code)] == 1
    true_press = next(p for p in sim.session.presses if p.value == 1)
    assert abs(press.stamp_ns - (sim.t0_ns + round(true_press.t_s * 1e9))) < 1000  # kernel stamps: µs
    modes = [e.message for e in _topic(envs, "/headrig/mode")]
    assert modes and isinstance(modes[0], ModeChange) and modes[0].mode == "room"
    assert modes[0].stamp_ns == press.stamp_ns


def test_stereo_pairs_and_camera_info_as_the_stereo_driver_publishes_them(recorded):
    sim, envs, _devices = recorded
    pairs = _topic(envs, "/stereo")
    infos = [e.message for e in _topic(envs, "/stereo/left/camera_info")]
    assert 85 <= len(pairs) <= 90
    calib = sim.sources.stereo.calibration
    left, _right = calib.camera_infos(infos[0].stamp_ns, "camera_left", "camera_right")
    assert isinstance(infos[0], CameraInfo) and infos[0] == left
    first = pairs[0].message
    assert isinstance(first, StereoFramePair) and first.left.shape == (240, 320, 3) and first.encoding == "rgb8"
    # stamps: exposure time mapped from the camera's monotonic clock, never after arrival
    for env in pairs:
        assert env.message.stamp_ns <= env.log_time_ns
    tf = [e.message for e in _topic(envs, "/tf_static")]
    children = {t.child_frame for batch in tf for t in batch.transforms}
    assert {"camera_left", "camera_right", "camera_left_rect", "laser_horizontal", "laser_vertical",
            "imu"} <= children
    parents = {t.child_frame: t.parent_frame for batch in tf for t in batch.transforms}
    assert parents["camera_right"] == "camera_left" and parents["camera_left"] == "head"


def test_recording_start_window_brings_the_devices_up_then(recorded):
    sim = Simulation(scene_from(SCENE), "room", duration_s=3.0, seed=4, start_s=2.0)
    topics: dict[str, int] = {}
    first_scan = None
    for env in sim.envelopes():
        topics[env.topic] = topics.get(env.topic, 0) + 1
        assert env.log_time_ns >= sim.t0_ns + 2_000_000_000
        if first_scan is None and env.topic == "/laser/horizontal/scan":
            first_scan = env
    assert topics["/ground_truth/pose"] == 101 and topics["/imu/data"] > 100
    assert first_scan is not None
