"""The VO node on the simulator's own ``walk`` (rendered rooms, the real drivers' stamping, a biased MEMS
IMU) against the simulator's ground truth: one short walk per resolution.

The issue's target is 1 % translational drift. docs/vo.md ("Why the simulator's walks drift more than
1 %") has the measured breakdown: the 20 s walks are above it (2.1–2.3 % office QVGA, 1.0–1.7 % office
VGA, 1.5–4.7 % hall), and these short ones, whose first seconds are the standing start with the gyro's
turn-on bias still being learned, are worse: 6.2 % (QVGA, 12 s) and 8.1 % (VGA, 8 s) over 1–3 m
segments, measured. The tests hold what is achieved with a margin, and
``test_sim_walk_meets_the_one_percent_target`` is a strict xfail: it starts to pass — and must then be
turned into a plain test — when the estimator gets there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from headrig.fusion import metrics
from headrig.odometry import OdometryStage
from headrig.sim.simulation import Simulation

REPO = Path(__file__).resolve().parents[2]
#: (resolution, seconds): the walk starts after ~2.5 s of standing; QVGA renders ~4× faster than VGA
WALKS = {"qvga": 12.0, "vga": 8.0}


def _run(resolution: str, use_imu: bool = True) -> dict[str, Any]:
    sim = Simulation.from_files(REPO / "recordings" / "office.toml", mode="walk", seed=4,
                                resolution=resolution, duration_s=WALKS[resolution])
    stage = OdometryStage()
    gt = []
    sink: list[Any] = []
    for env in sim.envelopes():
        if env.topic == "/ground_truth/pose":
            gt.append(env.message)
        elif env.topic.startswith("/stereo") or env.topic == "/tf_static" or (
                use_imu and env.topic.startswith("/imu")):
            stage.handle(env, sink.append)
    stage.close(sink.append)
    ref = metrics.Trajectory(np.array([p.stamp_ns for p in gt]), np.array([p.position_m for p in gt]),
                             np.array([p.orientation_xyzw for p in gt]))
    est = stage.trajectory()
    rep = metrics.evaluate(ref, est)
    # fixed 1–3 m segments (the default scales them to the path: 0.2 m segments of a 4 m walk measure
    # the per-keyframe noise, not drift)
    r, e = metrics.associate_interpolated(ref, est)
    rep["drift"] = metrics.kitti_drift(r, e, segment_lengths_m=(1.0, 2.0, 3.0)).as_dict()
    rep["fallbacks"] = sum(v for k, v in stage.statuses.items() if k not in ("ok", "init"))
    return rep


@pytest.fixture(scope="module", params=sorted(WALKS))
def walk_report(request: pytest.FixtureRequest) -> tuple[str, dict[str, Any]]:
    return request.param, _run(request.param)


#: what the estimator achieves on these walks, with a margin (measured: see the module docstring)
ACHIEVED_PCT = {"qvga": 9.0, "vga": 11.0}


def test_sim_walk_drift(walk_report: tuple[str, dict[str, Any]]) -> None:
    resolution, rep = walk_report
    assert rep["path_length_m"] > 3.0, rep["path_length_m"]
    drift = rep["drift"]
    assert drift["rotation_deg_per_m"] < 0.5, drift
    assert drift["translation_pct"] < ACHIEVED_PCT[resolution], drift
    assert rep["fallbacks"] <= 10, rep["fallbacks"]


@pytest.mark.xfail(strict=True, reason="not met: these walks drift 6.2 % (QVGA) / 8.1 % (VGA), the 20 s ones "
                   "1.0-4.7 %: docs/vo.md, 'Why the simulator's walks drift more than 1 %'")
def test_sim_walk_meets_the_one_percent_target(walk_report: tuple[str, dict[str, Any]]) -> None:
    _resolution, rep = walk_report
    assert rep["drift"]["translation_pct"] <= 1.0, rep["drift"]
