"""The live recorder: splitting by duration and size, self-contained parts, pause/resume, encode errors."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from headrig import messages as m
from headrig.bus import Bus
from headrig.config import RecorderConfig
from headrig.recorder import Attachment, Recorder

T0 = 1_765_000_000_000_000_000


def _part_facts(path: Path) -> tuple[set[str], dict[str, dict[str, str]], list[str], int]:
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()
                  if summary.statistics.channel_message_counts.get(c.id, 0)}
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
        atts = [a.name for a in reader.iter_attachments()]
        return topics, meta, atts, summary.statistics.message_count


def _feed(bus: Bus, seconds: float, image: bool = False) -> None:
    for i in range(int(seconds * 100)):
        t = T0 + i * 10_000_000
        bus.publish("/imu/data", m.ImuSample(t, "imu", (0, 0, 9.8), (0, 0, 0), seq=i), t)
        if image and i % 5 == 0:
            px = np.zeros((240, 320, 3), np.uint8)
            bus.publish("/stereo", m.StereoFramePair(t, px, px, seq=i), t)


def _camera_info(t: int) -> m.CameraInfo:
    return m.CameraInfo(t, "camera_left", 320, 240, "plumb_bob", (0.0,) * 5, (300.0, 0, 160, 0, 300.0, 120, 0, 0, 1))


def test_split_by_duration_gives_self_contained_parts(tmp_path: Path) -> None:
    bus = Bus(backpressure=True)
    statics = [("/tf_static", m.TransformBatch((m.FrameTransform(0, "head", "imu"),), static=True))]
    cfg = RecorderConfig(output_dir=str(tmp_path), split_duration_s=2.0, fsync=False)
    rec = Recorder(bus, cfg, rig_name="rig-a", static_messages=lambda: statics,
                   attachments=[Attachment("rig.toml", "application/toml", b"x")]).start()
    bus.publish("/stereo/left/camera_info", _camera_info(T0), T0)  # latched: repeated in every part
    _feed(bus, 7.0)
    files = rec.stop()
    assert [f.name for f in files] == [f"headrig_{rec.session_name}_{i:03d}.mcap" for i in range(4)]
    total = 0
    for i, f in enumerate(files):
        topics, meta, atts, count = _part_facts(f)
        assert {"/tf_static", "/stereo/left/camera_info", "/imu/data"} <= topics, (f, topics)
        assert meta["foxglove"]["deviceName"] == "rig-a" and meta["recording"]["part"] == str(i)
        assert atts == ["rig.toml"]
        total += count
    assert not list(tmp_path.glob("*.active"))


def test_split_by_size(tmp_path: Path) -> None:
    bus = Bus(backpressure=True)
    cfg = RecorderConfig(output_dir=str(tmp_path), split_size_mb=2.0, fsync=False, compression="none")
    rec = Recorder(bus, cfg).start()
    _feed(bus, 4.0, image=True)  # 80 pairs of 230 kB
    files = rec.stop()
    sizes = [f.stat().st_size for f in files]
    assert len(files) >= 8 and all(s < 3.5e6 for s in sizes)


def test_pause_closes_the_part_and_resume_starts_a_new_one(tmp_path: Path) -> None:
    bus = Bus(backpressure=True)
    rec = Recorder(bus, RecorderConfig(output_dir=str(tmp_path), fsync=False)).start()
    _feed(bus, 0.5)
    rec.set_recording(False)  # takes effect in order: what was published before it is still written
    _feed(bus, 0.5)
    time.sleep(0.3)
    rec.set_recording(True)
    _feed(bus, 0.5)
    files = rec.stop()
    assert len(files) == 2
    counts = [_part_facts(f)[3] for f in files]
    assert counts == [50, 50]


def test_a_message_that_cannot_be_encoded_is_counted_not_fatal(tmp_path: Path) -> None:
    bus = Bus(backpressure=True)
    rec = Recorder(bus, RecorderConfig(output_dir=str(tmp_path), fsync=False)).start()
    bus.publish("/weird", object(), T0)
    bus.publish("/bad_image", m.Image(T0, "c", np.zeros((4, 4, 2), np.uint8), "rgb8"), T0)
    _feed(bus, 0.2)
    files = rec.stop()
    assert rec.stats.encode_errors == 2 and _part_facts(files[0])[3] == 20
    status = rec.diagnostic_status()
    assert status.value("encode_errors") == "2"
