"""``headrig demo``'s choices and table, and ``headrig bench sim``'s report."""

from __future__ import annotations

import argparse

from headrig import registry
from headrig.sim.bench import run as bench
from headrig.sim.demo import DEMO_MODES, QUICK_MODES, choose_modes, compare_rows


def _args(**kw: object) -> argparse.Namespace:
    base = {"modes": None, "quick": False}
    base.update(kw)
    return argparse.Namespace(**base)


def test_demo_runs_the_modes_that_have_a_modeler(monkeypatch):
    monkeypatch.setattr(registry, "MODELERS", {"door": "x:Y", "box": "x:Y", "walk": "x:Y"})
    modes, notes = choose_modes(_args())
    assert modes == ["door", "box"]  # in demo order; walk is not a modeling mode
    assert "room" in notes[0] and "not simulated" in notes[0]
    modes, _ = choose_modes(_args(quick=True))
    assert modes == [m for m in QUICK_MODES if m in ("door", "box")]
    assert choose_modes(_args(modes=["chair"]))[0] == ["chair"]
    monkeypatch.setattr(registry, "MODELERS", {})
    modes, notes = choose_modes(_args())
    assert modes == ["room"] and any("no modeler is registered" in n for n in notes)
    assert set(QUICK_MODES) <= set(DEMO_MODES)


def test_demo_table_compares_each_value_with_the_truth():
    truth = {"mode": "door", "width_mm": 800.0, "height_mm": 2320.0, "knob_height_mm": 920.0, "offset_mm": 2400.0,
             "wall": "y0", "hinge": "low"}
    est = {"width_mm": 812.0, "height_mm": 2300.0, "wall": "y0", "hinge": "high"}
    rows = {r[1]: r for r in compare_rows("door", est, truth)}
    assert rows["width_mm"][2:] == ["800.0", "812.0", "+12.0 (+1.5 %)"]
    assert rows["height_mm"][4] == "-20.0 (-0.9 %)"
    assert rows["wall"][4] == "ok" and rows["hinge"][4] == "WRONG"
    assert rows["knob_height_mm"][3:] == ["-", "-"]  # not measured
    table = {r[1]: r for r in compare_rows("table", {"size_mm": [1163.0, 764.0]},
                                           {"size_mm": [1250.0, 800.0], "height_mm": 700.0})}
    assert table["size_mm"][4] == "[-87.0 (-7.0 %), -36.0 (-4.5 %)]"  # the paper's own table result
    assert compare_rows("room", None, {"size_mm": [1.0, 2.0]})[0][3] == "-"


def test_bench_reports_realtime_factors_per_resolution_and_mode():
    out = bench(["--seconds", "0.4", "--repeats", "1", "--resolutions", "qvga", "--modes", "walk", "--no-write"])
    q = out["qvga"]
    assert q["realtime_factor"] > 0 and q["realtime_factor_cpu"] > 0 and q["messages"] > 50
    assert set(q["per_mode_realtime_factor_cpu"]) == {"walk"} and out["opencv_threads"] == 1


def test_ground_truth_poses_stage_gives_the_modelers_world_to_head_odometry():
    from headrig.bus import Envelope
    from headrig.messages import Odometry, PoseStamped
    from headrig.modeling import ModelingSession
    from headrig.pipeline import Pipeline
    from headrig.sim.gt_poses import TOPIC, create

    stage = create(argparse.Namespace(poses_from_ground_truth=True))
    assert stage is not None and create(argparse.Namespace(poses_from_ground_truth=False)) is None
    session = ModelingSession()
    out: list = []
    pipe = Pipeline([stage, session], out.append)
    for k in range(3):
        pipe.push(Envelope("/ground_truth/pose", PoseStamped(k * 10**8, "world", (1.0 + k, 2.0, 1.6)), k * 10**8))
    pipe.close()
    odo = [e.message for e in out if e.topic == TOPIC]
    assert len(odo) == 3 and isinstance(odo[0], Odometry) and odo[0].child_frame_id == "head"
    pose = session.context.transforms.lookup("world", "head", 5 * 10**7)
    assert abs(pose.translation[0] - 1.5) < 1e-9  # interpolated between the first two poses
