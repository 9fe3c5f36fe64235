"""A simulated recording: opens with the plain mcap reader, carries the ground truth, is reproducible."""

from __future__ import annotations

import hashlib
import json

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from headrig.sim.simulation import Simulation

from .conftest import scene_from

SCENE = """
seed = 5
name = "tiny"
[room]
size_mm = [4000, 3000, 2400]
decor = false
[operator]
start_mm = [2000, 1500]
[[table]]
center_mm = [2000, 2300]
size_mm = [1000, 600]
"""


def test_recording_opens_with_the_plain_mcap_reader(tmp_path):
    sim = Simulation(scene_from(SCENE), "room", duration_s=2.0)
    path = sim.write(tmp_path / "room.mcap")
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        topics = {ch.topic for ch in summary.channels.values()}
        for topic in ("/tf_static", "/imu/data", "/imu/mag", "/laser/horizontal/scan", "/laser/vertical/scan",
                      "/stereo/left/image_raw", "/stereo/right/image_raw", "/stereo/left/camera_info",
                      "/ground_truth/pose", "/remote/joy", "/headrig/mode"):
            assert topic in topics, topic
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        assert 240 <= counts["/imu/data"] <= 252
        assert 18 <= counts["/laser/horizontal/scan"] <= 20
        assert 56 <= counts["/stereo/left/image_raw"] <= 60
        assert counts["/ground_truth/pose"] == 201
        n = 0
        for _schema, channel, _message, ros in reader.iter_decoded_messages():
            n += 1
            if channel.topic == "/laser/horizontal/scan":
                assert len(ros.ranges) == 682
            if channel.topic == "/ground_truth/pose":
                assert ros.header.frame_id == "world"
        assert n == sum(counts.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    gt = json.loads(meta["headrig.ground_truth"]["json"])
    room = next(m for m in gt["models"] if m["mode"] == "room")
    assert room["size_mm"] == [4000.0, 3000.0]
    table = next(m for m in gt["models"] if m["mode"] == "table")
    assert table["center_mm"] == [0.0, 800.0]  # world = scene − start
    assert gt["world_from_scene"]["translation_mm"] == [-2000.0, -1500.0, 0.0]
    assert gt["session"]["segments"][0]["mode"] == "room"


def _digest(sim: Simulation) -> str:
    h = hashlib.sha256()
    for env in sim.envelopes():
        msg = env.message
        h.update(env.topic.encode())
        h.update(str(env.log_time_ns).encode())
        for name in ("ranges_mm", "left", "right", "accel_mps2", "gyro_radps", "mag_uT", "position_m"):
            value = getattr(msg, name, None)
            if value is not None:
                h.update(np.ascontiguousarray(value).tobytes())
    return h.hexdigest()


def test_same_seed_same_recording_other_seed_differs():
    scene = scene_from(SCENE)
    a = _digest(Simulation(scene, "room", duration_s=0.5, seed=1))
    b = _digest(Simulation(scene, "room", duration_s=0.5, seed=1))
    c = _digest(Simulation(scene, "room", duration_s=0.5, seed=2))
    assert a == b
    assert a != c


def test_every_mode_scripts_on_the_office(office_path):
    from headrig.sim.behaviour import build_session
    from headrig.sim.rig import load_sim_rig
    from headrig.sim.scene import load_scene
    from headrig.sim.world import World

    scene = load_scene(office_path)
    world = World(scene)
    rig = load_sim_rig()
    for mode in ("room", "door", "table", "chair", "furniture", "box", "cylinder", "articulated", "walk"):
        ses = build_session(scene, world, rig, mode)
        assert ses.segments and ses.segments[0].mode == mode
        keys = [p.key for p in ses.presses if p.value == 1]
        if mode != "walk":
            assert keys[0] == rig.key_for(mode), mode
        # the head never leaves the room and stays upright
        t = np.linspace(0, ses.duration_s, 400)
        p = ses.trajectory.evaluate(t)
        w, d, _ = scene.room.size_mm
        assert np.all((p.pos_mm[:, 0] > 100) & (p.pos_mm[:, 0] < w - 100)), mode
        assert np.all((p.pos_mm[:, 1] > 100) & (p.pos_mm[:, 1] < d - 100)), mode
        assert np.all(np.abs(np.degrees(p.euler[:, 2])) < 15), mode
    walk = build_session(scene, world, rig, "walk")
    tt = np.arange(0, walk.duration_s, 0.05)
    path = walk.trajectory.evaluate(tt).pos_mm[:, :2]
    length = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) / 1000.0
    assert 20.0 <= length <= 40.0
