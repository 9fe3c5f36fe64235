"""Replay: log-time order across channels and parts, pacing, remapping, stereo pairing, cut-off files,
and bags written by another ROS 2 tool."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from headrig import messages as m
from headrig.bus import Bus, Envelope
from headrig.errors import ReplayError
from headrig.recorder import McapLogWriter, write_log
from headrig.replay import LogReader, Replay, read_log

T0 = 1_765_000_000_000_000_000


def imu(t: int, seq: int) -> m.ImuSample:
    return m.ImuSample(t, "imu", (0.0, 0.0, 9.8), (0.0, 0.0, 0.0), seq=seq)


def scan(t: int, seq: int) -> m.LaserScan:
    return m.LaserScan(t, "laser_horizontal", -1.0, 0.01, np.full(50, 1500.0, np.float32), 20, 5600, seq=seq)


def test_channels_merge_in_log_time_order_even_when_written_out_of_order(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    envs = []
    for i in range(500):
        t = T0 + i * 8_000_000
        envs.append(Envelope("/imu/data", imu(t, i), t))
        if i % 12 == 0:
            late = t + int(rng.integers(0, 60_000_000))  # a scan that arrives up to 60 ms late
            envs.append(Envelope("/laser/horizontal/scan", scan(t, i), late))
    path = write_log(tmp_path / "ooo.mcap", envs)  # file order != log-time order
    times = [e.log_time_ns for e in read_log(path)]
    assert times == sorted(times) and len(times) == len(envs)


def test_split_parts_replay_as_one_recording(tmp_path: Path) -> None:
    envs = [Envelope("/imu/data", imu(T0 + i * 10_000_000, i), T0 + i * 10_000_000) for i in range(300)]
    write_log(tmp_path / "rec_000.mcap", envs[:100])
    write_log(tmp_path / "rec_001.mcap", envs[100:200])
    write_log(tmp_path / "rec_002.mcap", envs[200:])
    back = list(read_log(tmp_path))  # a directory of parts
    assert [e.message.seq for e in back] == list(range(300))


@pytest.mark.parametrize("speed", [2.0, 5.0])
def test_pacing_holds_within_5_percent_over_10_s_of_data(tmp_path: Path, speed: float) -> None:
    envs = [Envelope("/imu/data", imu(T0 + i * 8_000_000, i), T0 + i * 8_000_000) for i in range(1251)]
    path = write_log(tmp_path / "pace.mcap", envs)  # 10 s at 125 Hz
    arrivals: list[float] = []
    replay = Replay(lambda env: arrivals.append(time.monotonic()), path, speed=speed)
    stats = replay.run()
    wall = arrivals[-1] - arrivals[0]
    expected = 10.0 / speed
    assert stats.published == 1251
    assert abs(wall - expected) / expected < 0.05, (wall, expected)
    # and not only at the end: the midpoint lands on time too
    mid = arrivals[625] - arrivals[0]
    assert abs(mid - expected / 2) / (expected / 2) < 0.05


def test_as_fast_as_possible_on_a_backpressure_bus_loses_nothing(tmp_path: Path) -> None:
    envs = [Envelope("/imu/data", imu(T0 + i * 8_000_000, i), T0 + i * 8_000_000) for i in range(2000)]
    path = write_log(tmp_path / "fast.mcap", envs)
    bus = Bus(backpressure=True)
    sub = bus.subscribe("slow", maxsize=8)
    got = []
    import threading

    def consume() -> None:
        for env in sub:
            got.append(env.message.seq)
            if len(got) % 100 == 0:
                time.sleep(0.001)

    th = threading.Thread(target=consume)
    th.start()
    Replay(bus, path, speed=None).run()
    sub.close()
    th.join(10)
    assert got == list(range(2000)) and sub.total_drops() == 0


def test_remap_and_topic_filter(tmp_path: Path) -> None:
    envs = [Envelope("/imu/data", imu(T0, 0), T0), Envelope("/laser/horizontal/scan", scan(T0 + 1, 1), T0 + 1)]
    path = write_log(tmp_path / "r.mcap", envs)
    got: list[Envelope] = []
    Replay(got.append, path, remap={"/imu/data": "/imu2"}, topics=["/imu/data"]).run()
    assert [(e.topic, type(e.message)) for e in got] == [("/imu2", m.ImuSample)]


def test_stereo_pairs_come_back_as_pairs_and_lone_images_alone(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    envs = []
    for i in range(5):
        t = T0 + i * 66_666_667
        pair = m.StereoFramePair(t, rng.integers(0, 255, (8, 8, 3), np.uint8), rng.integers(0, 255, (8, 8, 3), np.uint8),
                                 seq=i)
        envs.append(Envelope("/stereo", pair, t + 5_000_000))
    # a left image whose right partner never came (a dropped frame) must come back alone, not be lost
    lone_t = T0 + 10 * 66_666_667
    envs.append(Envelope("/stereo/left/image_raw", m.Image(lone_t, "camera_left", envs[0].message.left, "rgb8"),
                         lone_t))
    path = write_log(tmp_path / "s.mcap", envs)
    back = list(read_log(path))
    assert [type(e.message).__name__ for e in back] == ["StereoFramePair"] * 5 + ["Image"]
    assert [e.message.seq for e in back[:5]] == list(range(5))
    assert back[5].topic == "/stereo/left/image_raw"
    for env, orig in zip(back[:5], envs):
        np.testing.assert_array_equal(env.message.left, orig.message.left)


def test_cut_off_file_replays_up_to_the_cut_with_a_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    writer = McapLogWriter(tmp_path / "cut.mcap", use_active_suffix=False, fsync=False)
    for i in range(3000):
        t = T0 + i * 8_000_000
        writer.write(Envelope("/imu/data", imu(t, i), t))
        if i % 250 == 249:
            writer.flush()
    writer.abandon()  # like a SIGKILL: no summary, no footer
    reader = LogReader(tmp_path / "cut.mcap")
    assert reader.truncated and reader.warnings
    seqs = [e.message.seq for e in reader.messages()]
    assert seqs == list(range(len(seqs))) and len(seqs) >= 2750  # everything flushed before the kill


def test_not_an_mcap_is_a_clear_error(tmp_path: Path) -> None:
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("hello")
    with pytest.raises(ReplayError, match="not an MCAP"):
        LogReader(bogus)
    with pytest.raises(ReplayError, match="no such file"):
        LogReader(tmp_path / "missing.mcap")


def test_a_bag_written_by_rosbags_replays(tmp_path: Path) -> None:
    """A ROS 2 bag from another rig (written by rosbags' rosbag2 writer, MCAP storage)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Vec = ts.types["geometry_msgs/msg/Vector3"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    bag = tmp_path / "foreign_bag"
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/other_rig/imu", "sensor_msgs/msg/Imu", typestore=ts)
        for i in range(20):
            msg = Imu(header=Header(stamp=Time(sec=100, nanosec=i * 1000), frame_id="their_imu"),
                      orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.full(9, -1.0),
                      angular_velocity=Vec(x=0.0, y=0.0, z=float(i)), angular_velocity_covariance=np.zeros(9),
                      linear_acceleration=Vec(x=0.0, y=0.0, z=9.8), linear_acceleration_covariance=np.zeros(9))
            writer.write(conn, 1_000 + i, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    files = sorted(bag.glob("*.mcap"))
    back = list(read_log(files))
    assert len(back) == 20 and all(isinstance(e.message, m.ImuSample) for e in back)
    assert back[5].message.gyro_radps[2] == 5.0 and back[5].message.frame_id == "their_imu"
