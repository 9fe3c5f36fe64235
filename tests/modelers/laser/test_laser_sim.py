"""The room, door and table modelers end to end through the rig simulator, against its ground truth.

Each test simulates one mode in a scene (the scene files and rooms of random size from
``headrig.benchmarks.modelers.generated_scene``), feeds the recording's message stream (the devices' twins
behind the real decoders) to a ModelingSession with the head's world pose from the simulator's ground
truth, and checks the issue's must-show tolerances. The cameras are left out (lasers, IMU, remote only):
the knob, which needs the stereo hand, runs in ``headrig bench modelers`` (rendering takes minutes).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("headrig.sim.simulation", reason="the rig simulator (headrig.sim) is not installed")

from headrig.benchmarks.modelers import compare, load_named_scene, run_case, run_session

ROOT = Path(__file__).resolve().parents[3]


def _one(mode: str, scene: str, seed: int, **kw: object) -> tuple[dict, dict]:
    outputs, truths = run_case(load_named_scene(scene), mode, seed, **kw)  # type: ignore[arg-type]
    assert len(outputs) == 1 and truths
    return outputs[0].output.result.to_json_dict(), truths[0]


@pytest.mark.slow
@pytest.mark.parametrize(("scene", "seed"), [("office", 1), ("generated1", 2)])
def test_room_size_within_0_3_percent(scene: str, seed: int) -> None:
    r, truth = _one("room", scene, seed)
    assert r["ok"], r.get("reason")
    assert set(r) >= {"mode", "size_mm", "yaw_deg"}
    err = compare("room", r, truth)
    assert max(abs(v) for v in err["size_err_pct"]) <= 0.3, err
    assert abs((r["yaw_deg"] - truth["yaw_deg"] + 45) % 90 - 45) <= 0.5


@pytest.mark.slow
@pytest.mark.parametrize(("scene", "seed"), [("office", 2), ("generated2", 1)])
def test_table_size_and_height(scene: str, seed: int) -> None:
    r, truth = _one("table", scene, seed)
    assert r["ok"], r.get("reason")
    assert set(r) >= {"mode", "size_mm", "height_mm", "center_mm", "yaw_deg"}
    err = compare("table", r, truth)
    assert max(abs(v) for v in err["size_err_pct"]) <= 2.0, err
    assert abs(err["height_err_mm"]) <= 10.0, err
    assert err["center_err_mm"] <= 30.0 and abs(err["yaw_err_deg"]) <= 1.5, err


@pytest.mark.slow
@pytest.mark.parametrize(("scene", "seed"), [("small_office", 1), ("generated1", 1)])
def test_door_size_position_hinge_swing(scene: str, seed: int) -> None:
    r, truth = _one("door", scene, seed)
    assert r["ok"], r.get("reason")
    assert set(r) >= {"mode", "width_mm", "height_mm", "knob_height_mm", "wall", "offset_mm", "hinge"}
    err = compare("door", r, truth)
    assert abs(err["width_err_pct"]) <= 0.5 and abs(err["height_err_pct"]) <= 0.5, err
    assert abs(err["offset_err_mm"]) <= 10.0, err
    assert err["wall_right"] and err["hinge_right"] and err["swing_right"], (r, truth)
    # no cameras in this run: the knob is reported missing, not made up
    assert r["knob_height_mm"] is None and "knob_height_mm" in r["missing"]


@pytest.mark.slow
def test_door_after_room_in_one_session_reports_wall_and_offset() -> None:
    # generated2's door is far from the side wall at its low end: alone it cannot say its offset
    outputs, truths = run_session(load_named_scene("generated2"), ["room", "door"], 1)
    room, door = (t.output.result.to_json_dict() for t in outputs)
    assert room["ok"] and door["ok"], (room, door)
    truth = truths["door"][0]
    assert door["wall"] == truth["wall"] and door["offset_source"] == "room model"
    assert abs(door["offset_mm"] - truth["offset_mm"]) <= 10.0
    # (this out-swinging door's free edge comes out 6-8 mm short: 0.6-1.1 %, see docs/modelers_laser.md)
    assert abs(door["width_mm"] - truth["width_mm"]) <= 0.012 * truth["width_mm"]


@pytest.mark.slow
def test_door_never_opened_cannot_model() -> None:
    from headrig.sim.simulation import Simulation

    scene = load_named_scene("office")
    sim = Simulation(scene, mode="door", seed=1, target=0)
    t_open = sim.session.timeline.door_keys[0][0][0]
    r, _ = _one("door", "office", 1, duration_s=t_open - 0.3)
    assert not r["ok"]
    assert r["reason"].startswith("cannot model: ") and "open" in r["reason"]


def test_no_laser_data_cannot_model() -> None:
    from headrig.messages import ImuSample
    from headrig.modelers.door import DoorModeler
    from headrig.modelers.room import RoomModeler
    from headrig.modelers.table import TableModeler

    for cls in (RoomModeler, DoorModeler, TableModeler):
        m = cls()
        m.feed("/imu/data", ImuSample(5, "imu", (0.0, 0.0, 9.8), (0.0, 0.0, 0.0)), 5)
        (out,) = m.finish()
        assert not out.result.ok
        assert out.result.reason.startswith("cannot model: ") and "laser" in out.result.reason


@pytest.mark.slow
def test_replay_exports_and_json_lines(tmp_path: Path) -> None:
    log = ROOT / "recordings" / "sample_office_room_lasers_s1.mcap"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    proc = subprocess.run([sys.executable, "-c", "import sys; from headrig.cli.main import main; sys.exit(main())",
                           "replay", str(log), "--poses-from-ground-truth", "--json", "--out", str(tmp_path),
                           "--no-progress"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(x) for x in proc.stdout.splitlines() if x.startswith("{")]
    rooms = [x for x in lines if x["mode"] == "room"]
    assert len(rooms) == 1 and rooms[0]["ok"]
    assert np.allclose(rooms[0]["size_mm"], [9750, 5000], rtol=0.003)
    names = {Path(f).suffix for f in rooms[0]["files"]}
    assert names == {".json", ".ply", ".obj", ".png"}
    for f in rooms[0]["files"]:
        assert Path(f).stat().st_size > 0
    saved = json.loads((tmp_path / "room_00.json").read_text())
    assert saved["size_mm"] == rooms[0]["size_mm"]


@pytest.mark.slow
def test_room_from_the_imu_alone_and_door_needs_odometry() -> None:
    """No world pose in the log (no odometry): the room is levelled and oriented by the IMU's own attitude
    (gravity + magnetic azimuth, fusion.attitude) and its size still comes out; the door says it needs
    odometry instead of guessing."""
    found = {}
    for name in ("sample_office_room_lasers_s1.mcap", "sample_office_door_lasers_s2.mcap"):
        log = ROOT / "recordings" / name
        if not log.is_file():
            pytest.skip(f"{log} not found")
        proc = subprocess.run([sys.executable, "-c", "import sys; from headrig.cli.main import main; sys.exit(main())",
                               "replay", str(log), "--json", "--vo", "off", "--no-progress"],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        for line in proc.stdout.splitlines():
            if line.startswith("{"):
                obj = json.loads(line)
                found[obj["mode"]] = obj
    room, door = found["room"], found["door"]
    assert room["ok"] and room["pose_source"] == "imu_orientation" and "height_mm" not in room
    assert np.allclose(room["size_mm"], [9750, 5000], rtol=0.003)
    assert not door["ok"] and door["reason"].startswith("cannot model: ") and "odometry" in door["reason"]
