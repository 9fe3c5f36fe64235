"""Every message type round-trips through a recording.

Written with headrig's recorder; read back (1) with the plain ``mcap`` reader + ``mcap_ros2``'s decoder and no
headrig code on the read side, compared field by field with what the ROS 2 message must hold; (2) with
``rosbags``' AnyReader, as a user's ROS tools would; (3) with headrig's own replay, equal to what was written.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from headrig import messages as m
from headrig.bus import Envelope
from headrig.recorder import Attachment, write_log
from headrig.replay import read_log

T0 = 1_765_000_000_123_456_789
RNG = np.random.default_rng(42)


def ns(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


LEFT = RNG.integers(0, 256, (24, 32, 3), dtype=np.uint8)
RIGHT = RNG.integers(0, 256, (24, 32, 3), dtype=np.uint8)
DEPTH = RNG.integers(0, 6000, (12, 16), dtype=np.uint16)
DEPTH_F = RNG.uniform(0.5, 4, (12, 16)).astype(np.float32)
RANGES = np.array([1000.0, np.inf, -np.inf, np.nan, 20.0, 5599.0], dtype=np.float32)
CLOUD = RNG.normal(size=(7, 3)).astype(np.float32)
COLORS = RNG.integers(0, 256, (7, 3), dtype=np.uint8)

SAMPLES: list[tuple[str, object]] = [
    ("/stereo", m.StereoFramePair(T0, LEFT, RIGHT, "rgb8", seq=11)),
    ("/mono/image_raw", m.Image(T0 + 1, "camera_mono", LEFT[:, :, 0].copy(), "mono8", seq=2)),
    ("/stereo/left/camera_info", m.CameraInfo(T0, "camera_left", 32, 24, "plumb_bob", (0.1, -0.2, 0.0, 0.001, 0.0),
                                              (300.0, 0, 16, 0, 301.0, 12, 0, 0, 1),
                                              p=(300.0, 0, 16, -30.0, 0, 301.0, 12, 0, 0, 0, 1, 0))),
    ("/laser/horizontal/scan", m.LaserScan(T0 + 2, "laser_horizontal", -2.0944, 0.00613592, RANGES, 20.0, 5600.0,
                                           time_increment_s=9.765625e-05, scan_time_s=0.1, seq=33)),
    ("/imu/data", m.ImuSample(T0 + 3, "imu", (0.1, -0.2, 9.81), (0.01, 0.02, -0.03), seq=44)),
    ("/imu/data_orient", m.ImuSample(T0 + 4, "imu", (0, 0, 9.8), (0, 0, 0), seq=45,
                                     orientation_xyzw=(0.0, 0.0, 0.38268343, 0.92387953),
                                     orientation_covariance=(0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.02))),
    ("/imu/mag", m.MagneticField(T0 + 3, "imu", (21.5, -3.0, -42.25), seq=46)),
    ("/remote/joy", m.RemoteEvent(T0 + 5, 115, "KEY_VOLUMEUP", 1, seq=1, button_names=("KEY_VOLUMEUP", "KEY_VOLUMEDOWN"),
                                  buttons=(1, 0), button_codes=(115, 114))),
    ("/headrig/mode", m.ModeChange(T0 + 6, "room")),
    ("/tf_static", m.TransformBatch((m.FrameTransform(T0, "head", "laser_horizontal", (0.05, 0.0, 0.1),
                                                      (0.0, 0.0, 0.0, 1.0)),), static=True)),
    ("/tf", m.TransformBatch((m.FrameTransform(T0 + 7, "world", "head", (1.0, 2.0, 1.6),
                                               (0.0, 0.0, 0.70710678, 0.70710678)),))),
    ("/ground_truth/pose", m.PoseStamped(T0 + 7, "world", (1.0, 2.0, 1.6), (0.0, 0.0, 0.70710678, 0.70710678))),
    ("/vo/odometry", m.Odometry(T0 + 8, (1.0, 2.0, 1.6), (0.0, 0.0, 0.0, 1.0), seq=9,
                                linear_velocity_mps=(0.5, 0, 0), pose_covariance=tuple(float(i) for i in range(36)))),
    ("/depth/image", m.DepthImage(T0 + 9, "depth_camera", DEPTH, "16UC1", seq=5)),
    ("/depth/image_m", m.DepthImage(T0 + 9, "depth_camera", DEPTH_F, "32FC1", seq=6)),
    ("/cloud", m.PointCloud(T0 + 10, "world", CLOUD, COLORS)),
    ("/cloud_plain", m.PointCloud(T0 + 10, "world", CLOUD)),
    ("/models/markers", m.MarkerArray(T0 + 11, (m.Marker("room", 0, "cube", scale_m=(9.75, 5.0, 2.5)),
                                               m.Marker("room", 1, "line_strip", points_m=((0, 0, 0), (1, 0, 0)))))),
    ("/models/json", m.ModelResult(T0 + 11, "room", True, {"size_mm": [9750.0, 5000.0], "yaw_deg": 0.5})),
    ("/models/json", m.ModelResult(T0 + 12, "door", False, {"width_mm": 801.0}, "cannot model: no room")),
    ("/diagnostics", m.Diagnostics(T0 + 13, (m.DiagnosticStatus("headrig/device/imu", 1, "stale", "imu",
                                                                (("rate_hz", "0.0"),)),))),
    ("/raw/laser_horizontal", m.RawBytes(T0 + 14, "laser_horizontal", b"MD0044072501000\n99b\n", seq=3)),
    ("/time_sync/laser_horizontal", m.TimeSync(T0 + 15, 123_456_000_000, "laser_horizontal")),
    ("/rosout", m.LogRecord(T0 + 16, 30, "headrig.urg", "checksum error")),
]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    envs = [Envelope(topic, msg, getattr(msg, "stamp_ns", T0) + 1000) for topic, msg in SAMPLES]
    envs.sort(key=lambda e: e.log_time_ns)
    path = tmp_path_factory.mktemp("rt") / "all.mcap"
    return write_log(path, envs, metadata={"recording": {"rig": "test"}},
                     attachments=[Attachment("rig.toml", "application/toml", b"[rig]\nname='t'\n")])


def _independent_read(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr"
            assert schema.encoding == "ros2msg"
            assert "offered_qos_profiles" in channel.metadata
            out.setdefault(channel.topic, []).append((schema.name, message, decoded))
    return out


def test_independent_reader_sees_standard_ros2_messages(recording: Path) -> None:
    got = _independent_read(recording)
    # stereo pair -> two Images with the same stamp
    (lt, lmsg, left), = got["/stereo/left/image_raw"]
    (_, _, right), = got["/stereo/right/image_raw"]
    assert lt == "sensor_msgs/msg/Image"
    assert ns(left.header.stamp) == ns(right.header.stamp) == T0
    assert lmsg.publish_time == T0 and lmsg.sequence == 11
    assert (left.width, left.height, left.encoding, left.step) == (32, 24, "rgb8", 96)
    assert bytes(left.data) == LEFT.tobytes() and bytes(right.data) == RIGHT.tobytes()
    assert left.header.frame_id == "camera_left"

    (_, _, ci), = got["/stereo/left/camera_info"]
    assert list(ci.k) == [300.0, 0, 16, 0, 301.0, 12, 0, 0, 1] and ci.distortion_model == "plumb_bob"
    assert list(ci.d) == pytest.approx([0.1, -0.2, 0.0, 0.001, 0.0])

    (_, smsg, scan), = got["/laser/horizontal/scan"]
    assert smsg.sequence == 33
    r = np.asarray(scan.ranges)
    assert r[0] == pytest.approx(1.0) and math.isinf(r[1]) and r[1] > 0 and math.isinf(r[2]) and r[2] < 0
    assert math.isnan(r[3])
    assert scan.range_min == pytest.approx(0.02) and scan.range_max == pytest.approx(5.6)
    assert scan.angle_max == pytest.approx(-2.0944 + 5 * 0.00613592, abs=1e-6)

    (_, _, imu), = got["/imu/data"]
    assert imu.orientation_covariance[0] == -1.0  # REP-145: no orientation
    assert (imu.linear_acceleration.z, imu.angular_velocity.z) == (pytest.approx(9.81), pytest.approx(-0.03))
    (_, _, imu2), = got["/imu/data_orient"]
    assert imu2.orientation.w == pytest.approx(0.92387953) and imu2.orientation_covariance[8] == pytest.approx(0.02)
    (_, _, mag), = got["/imu/mag"]
    assert mag.magnetic_field.x == pytest.approx(21.5e-6) and mag.magnetic_field.z == pytest.approx(-42.25e-6)

    (_, _, joy), = got["/remote/joy"]
    assert list(joy.buttons) == [1, 0]
    (_, mmsg, mode), = got["/headrig/mode"]
    assert mode.data == "room" and mmsg.publish_time == T0 + 6

    (_, _, tfs), = got["/tf_static"]
    assert tfs.transforms[0].child_frame_id == "laser_horizontal" and tfs.transforms[0].transform.translation.x == 0.05
    (_, _, pose), = got["/ground_truth/pose"]
    assert pose.pose.position.z == pytest.approx(1.6) and pose.header.frame_id == "world"
    (_, _, odom), = got["/vo/odometry"]
    assert odom.child_frame_id == "head" and list(odom.pose.covariance)[35] == 35.0
    assert odom.twist.twist.linear.x == 0.5

    (_, _, depth), = got["/depth/image"]
    assert depth.encoding == "16UC1" and bytes(depth.data) == DEPTH.tobytes()
    (_, _, depth_m), = got["/depth/image_m"]
    assert depth_m.encoding == "32FC1" and bytes(depth_m.data) == DEPTH_F.tobytes()

    (_, _, cloud), = got["/cloud"]
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"] and cloud.width == 7 and cloud.point_step == 16
    xyz = np.frombuffer(bytes(cloud.data), np.float32).reshape(7, 4)[:, :3]
    np.testing.assert_array_equal(xyz, CLOUD)

    (_, _, markers), = got["/models/markers"]
    assert [mk.type for mk in markers.markers] == [1, 4] and markers.markers[0].scale.x == pytest.approx(9.75)
    jsons = got["/models/json"]
    import json

    room = json.loads(jsons[0][2].data)
    assert room["mode"] == "room" and room["size_mm"] == [9750.0, 5000.0] and room["ok"] is True
    door = json.loads(jsons[1][2].data)
    assert door["ok"] is False and door["reason"].startswith("cannot model")

    (_, _, diag), = got["/diagnostics"]
    assert diag.status[0].level == 1 and diag.status[0].values[0].key == "rate_hz"
    (_, rmsg, raw), = got["/raw/laser_horizontal"]
    assert bytes(raw.data) == b"MD0044072501000\n99b\n" and rmsg.log_time == T0 + 14 + 1000
    (_, _, sync), = got["/time_sync/laser_horizontal"]
    assert ns(sync.time_ref) == 123_456_000_000 and sync.source == "laser_horizontal"
    (_, _, logm), = got["/rosout"]
    assert logm.level == 30 and logm.msg == "checksum error"


def test_rosbags_reads_every_message(recording: Path) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count = 0
    with AnyReader([recording], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, _t, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    assert count == len(SAMPLES) + 1  # the stereo pair is two messages


def test_headrig_replay_gives_back_what_was_written(recording: Path) -> None:
    back = list(read_log(recording))
    assert len(back) == len(SAMPLES)
    by_topic: dict[str, list] = {}
    for env in back:
        by_topic.setdefault(env.topic, []).append(env.message)
    for topic, original in SAMPLES:
        got = by_topic[topic].pop(0)
        if isinstance(original, m.LaserScan):
            assert got.error_codes is None  # device error codes live in /raw, not in ROS LaserScan
            import dataclasses

            original = dataclasses.replace(original, error_codes=None)
        if isinstance(original, m.ModeChange):
            assert got.mode == original.mode and got.stamp_ns == original.stamp_ns
            continue
        assert m.messages_equal(original, got, float_tol=1e-6), (topic, original, got)


def test_metadata_and_attachments_are_stored(recording: Path) -> None:
    with open(recording, "rb") as fh:
        reader = make_reader(fh)
        metadata = {r.name: r.metadata for r in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
    assert metadata["recording"] == {"rig": "test"}
    assert attachments["rig.toml"].data == b"[rig]\nname='t'\n"
    assert attachments["rig.toml"].media_type == "application/toml"


def test_png_image_format_is_lossless(tmp_path: Path) -> None:
    pair = m.StereoFramePair(T0, LEFT, RIGHT, "rgb8", seq=1)
    path = write_log(tmp_path / "png.mcap", [Envelope("/stereo", pair, T0)], image_format="png")
    got = _independent_read(path)
    assert got["/stereo/left/image_raw/compressed"][0][0] == "sensor_msgs/msg/CompressedImage"
    (env,) = list(read_log(path))
    assert isinstance(env.message, m.StereoFramePair) and env.topic == "/stereo"
    np.testing.assert_array_equal(env.message.left, LEFT)
    np.testing.assert_array_equal(env.message.right, RIGHT)
