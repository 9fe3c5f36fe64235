"""The sample recordings shipped in recordings/ (made by tools/make_sample_recordings.py) are small, open with
independent readers and replay through headrig with their ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from headrig.info import summarize
from headrig.pipeline import Pipeline
from headrig.replay import Replay

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
SAMPLES = sorted(RECORDINGS.glob("sample_*.mcap"))


def test_the_samples_are_there():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_samples", RECORDINGS.parent / "tools" /
                                                  "make_sample_recordings.py")
    assert spec is not None and spec.loader is not None
    import sys

    tool = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = tool  # dataclasses look their module up
    spec.loader.exec_module(tool)
    expected = {f"{s.name}_s{s.seed}.mcap" for s in tool.SAMPLES}
    assert expected == {p.name for p in SAMPLES}


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.stem)
def test_sample_opens_and_replays(path):
    assert path.stat().st_size < 5_000_000
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    gt = json.loads(meta["headrig.ground_truth"]["json"])
    mode = meta["headrig.simulation"]["mode"]
    assert any(m["mode"] == mode for m in gt["models"]) or mode == "walk"
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n_ros = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as ros:
        for connection, _t, raw in ros.messages():
            ros.deserialize(raw, connection.msgtype)
            n_ros += 1
    summary = summarize(path)
    topics = {c.topic for c in summary.channels}
    assert {"/laser/horizontal/scan", "/laser/vertical/scan", "/imu/data", "/raw/horizontal", "/raw/imu",
            "/ground_truth/pose", "/tf_static"} <= topics
    assert n_ros == summary.messages
    got: list = []
    stats = Replay(Pipeline([], got.append).push, path).run()
    assert stats.published == len(got) > 0 and not stats.decode_errors
    if mode != "walk" and gt["session"]["recording_start_ns"] == gt["session"]["start_ns"]:
        modes = [e.message.mode for e in got if e.topic == "/headrig/mode"]
        assert modes[0] == mode
