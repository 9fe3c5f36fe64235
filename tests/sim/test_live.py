"""``headrig run --sim``: the real drivers, bus, recorder and mode manager run end to end against the
simulator's twins behind the real transports."""

from __future__ import annotations

import dataclasses
import textwrap
import tomllib
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from headrig.config import parse_rig
from headrig.daemon import Daemon
from headrig.replay import read_log
from headrig.sim.live import start_sim
from headrig.sim.rig import DEFAULT_SIM_RIG_TOML

REPO = Path(__file__).resolve().parents[2]

SCENE = """
seed = 2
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


def _topics(path: Path) -> dict[str, int]:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        return {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}


def test_daemon_records_every_twin_and_the_presses_switch_modes(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(textwrap.dedent(SCENE))
    table = tomllib.loads(DEFAULT_SIM_RIG_TOML)
    table["device"] = [d for d in table["device"] if d["kind"] != "depth"]
    rig = parse_rig(table, "sim rig without depth")
    rig = dataclasses.replace(rig, recorder=dataclasses.replace(rig.recorder, output_dir=str(tmp_path / "out")))
    rig, controller = start_sim(f"{scene}#room", rig, seed=3)
    urls = {d.name: d.url for d in rig.devices}
    assert urls == {"stereo": "twin://stereo", "horizontal": "urgtwin://horizontal", "vertical": "urgtwin://vertical",
                    "imu": "imutwin://imu", "remote": "evtwin://remote"}
    daemon = Daemon(rig, record=True)
    try:
        result = daemon.run(3.5, install_signals=False)
    finally:
        controller.stop()
    assert result.error is None and len(result.files) == 1
    counts = _topics(result.files[0])
    for topic in ("/laser/horizontal/scan", "/laser/vertical/scan", "/imu/data", "/imu/mag", "/remote/joy",
                  "/headrig/mode", "/stereo/left/image_raw", "/stereo/right/image_raw", "/stereo/left/camera_info",
                  "/raw/horizontal", "/raw/horizontal/tx", "/raw/vertical", "/raw/imu", "/raw/imu/tx",
                  "/raw/remote", "/tf_static", "/diagnostics", "/time_sync/horizontal"):
        assert counts.get(topic, 0) > 0, (topic, counts)
    assert counts["/imu/data"] > 250  # 125 Hz from ~1 s after start
    assert counts["/laser/horizontal/scan"] > 15
    modes = [env.message.mode for env in read_log(result.files[0], ["/headrig/mode"])]
    assert modes[0] == "room"
    scans = [env.message for env in read_log(result.files[0], ["/laser/horizontal/scan"])]
    # the tiny room seen by the real URG driver: walls 1.5-2.5 m away, REP-117 ranges in mm
    ranges = np.concatenate([s.ranges_mm for s in scans[-5:]])
    finite = ranges[np.isfinite(ranges)]
    assert len(finite) > 0.8 * len(ranges) and 900 < np.median(finite) < 2600
    from headrig.drivers.urg.twin import registered_twins

    assert "horizontal" not in registered_twins()  # stop() unregistered the twins


def test_headrig_run_with_the_papers_rig_and_office(tmp_path, capsys):
    """The documented command: ``headrig run --config recordings/rig.toml --sim recordings/office.toml``."""
    from headrig.cli.main import main

    out = tmp_path / "rec"
    code = main(["run", "--config", str(REPO / "recordings" / "rig.toml"), "--sim",
                 str(REPO / "recordings" / "office.toml"), "--duration", "4", "--out", str(out)])
    assert code == 0
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1
    counts = _topics(files[0])
    for topic in ("/laser/horizontal/scan", "/laser/vertical/scan", "/imu/data", "/remote/joy", "/headrig/mode",
                  "/stereo/left/image_raw", "/raw/laser_horizontal", "/raw/laser_vertical", "/raw/imu",
                  "/raw/remote"):
        assert counts.get(topic, 0) > 0, (topic, counts)
    modes = [env.message.mode for env in read_log(files[0], ["/headrig/mode"])]
    assert modes == ["room"]  # the office session starts in the room mode (KEY_1 at 1.5 s)
    from headrig.messages import StereoFramePair

    images = [env.message for env in read_log(files[0]) if isinstance(env.message, StereoFramePair)]
    assert images and images[0].left.shape == (480, 640, 3)  # the rig's 640x480 stereo head, rendered
