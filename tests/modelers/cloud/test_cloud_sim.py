"""The chair modeler end to end as a user runs it: ``headrig simulate`` records the office scene's armchair
at VGA (the simulator's own camera model: lens distortion, a slightly rotated right camera, blur, Bayer
noise; the wearer stepping left and right in front of it), then ``headrig replay LOG --modeler chair
--json --out DIR`` models it from the recording.

The head's world pose comes from the recording's ground truth (``--poses-from-ground-truth``), standing in
for visual odometry, so the test judges the modeler, not the odometry. The furniture, box and cylinder run
through the simulator in ``headrig bench modelers_cloud --sim`` (minutes of rendering).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("headrig.sim.simulation", reason="the rig simulator (headrig.sim) is not installed")

SCENE = Path(__file__).resolve().parents[3] / "recordings" / "office.toml"


@pytest.mark.slow
def test_simulate_then_replay_the_office_chair(tmp_path: Path, cli) -> None:  # type: ignore[no-untyped-def]
    if not SCENE.is_file():
        pytest.skip(f"scene file {SCENE} not found")
    from headrig.replay import LogReader
    from headrig.sim.groundtruth import models_for

    log = tmp_path / "chair.mcap"
    # 5 s of the chair session (it starts at ~9.4 s, after the walk to the chair): keeps the test short
    made = cli("simulate", SCENE, "--mode", "chair", "--resolution", "vga", "--start", "12", "--duration", "17",
               "-o", log, "--no-progress")
    assert made.code == 0, made
    truth = models_for(json.loads(LogReader(log).metadata()["headrig.ground_truth"]["json"]), "chair")[0]

    out_dir = tmp_path / "models"
    replayed = cli("replay", log, "--modeler", "chair", "--json", "--out", out_dir, "--no-progress",
                   "--poses-from-ground-truth")
    assert replayed.code == 0, replayed
    lines = [json.loads(line) for line in replayed.out.splitlines() if line.startswith("{")]
    (r,) = [line for line in lines if line.get("mode") == "chair"]
    assert r["ok"], r.get("reason")
    assert r["armrests"] is truth["armrests"]
    assert abs(r["seat_height_mm"] - truth["seat_height_mm"]) <= 20
    assert abs(r["back_height_mm"] - truth["back_height_mm"]) <= 40
    assert abs((r["yaw_deg"] - truth["yaw_deg"] + 180) % 360 - 180) <= 5
    assert np.hypot(*np.subtract(r["center_mm"], truth["center_mm"])) <= 60
    assert np.allclose(r["seat_size_mm"], truth["seat_size_mm"], atol=40)
    # --out: the model as JSON, each part as a mesh, a top view
    saved = json.loads((out_dir / "chair_00.json").read_text())
    assert saved["seat_height_mm"] == r["seat_height_mm"]
    names = {p.name for p in out_dir.iterdir()}
    assert {"chair_00_chair_seat.ply", "chair_00_chair_back.obj", "chair_00_top.png"} <= names
    assert {"chair_00_chair_armrest_left.ply", "chair_00_chair_armrest_right.ply"} <= names


def test_replay_of_a_log_without_the_object_says_cannot_model(tmp_path: Path, cli) -> None:  # type: ignore[no-untyped-def]
    """A recording that never shows what the modeler wants gives a clear "cannot model: ..." result."""
    sample = SCENE.parent / "sample_office_room_lasers_s1.mcap"
    if not sample.is_file():
        pytest.skip(f"sample recording {sample} not found")
    for mode in ("chair", "cylinder"):  # (all four in-process: test_cloud_modelers.py)
        replayed = cli("replay", sample, "--modeler", mode, "--json", "--no-progress")
        assert replayed.code == 0, replayed
        # the log's own modes (its room segment: the laser modelers) are modelled too; ours is one line
        lines = [json.loads(line) for line in replayed.out.splitlines() if line.startswith("{")]
        (r,) = [x for x in lines if x.get("mode") == mode]
        assert r["ok"] is False
        assert r["reason"].startswith("cannot model: no stereo frames"), r["reason"]
