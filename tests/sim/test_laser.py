"""The URG-04LX model against its specification."""

from __future__ import annotations

import math

import numpy as np
import pytest

from headrig.sim import laser as urg
from headrig.sim.behaviour import Timeline
from headrig.sim.rig import Mount
from headrig.sim.scene import LaserModel
from headrig.sim.trajectory import Trajectory
from headrig.sim.world import World, WorldState


def still(x: float, y: float, yaw_deg: float, z: float = 1600.0, seconds: float = 3.0) -> Trajectory:
    t = np.arange(0.0, seconds, 0.01)
    c = np.tile([x, y, z, math.radians(yaw_deg + 90.0), 0.0, 0.0], (len(t), 1))
    return Trajectory(t, c)


def source(scene, traj, model=None, seed=0):
    world = World(scene)
    mount = Mount("laser_horizontal", np.eye(3), np.zeros(3))
    return urg.UrgRangeSource(world, traj, lambda t: WorldState(), mount, model or scene.sensors.laser,
                              np.random.default_rng(seed))


def test_geometry_of_steps():
    a = urg.step_angles_rad()
    assert len(a) == 769
    assert a[384] == 0.0
    assert math.degrees(a[44]) == pytest.approx(-119.53, abs=0.01)
    assert math.degrees(a[725]) == pytest.approx(119.88, abs=0.01)


def test_wall_scan_has_the_specified_noise(bare_room):
    # 0.8 m from the +y wall, so the scan has ranges below and above 1 m
    src = source(bare_room, still(3000, 3200, 0.0))
    model = bare_room.sensors.laser
    errs, ranges = [], []
    for k in range(30):
        raw = src.scan(0.1 * k)
        true = src.last_true_mm
        ok = (raw >= 20)
        assert np.all(raw[:44] == urg.CODE_UNMEASURABLE) and np.all(raw[726:] == urg.CODE_UNMEASURABLE)
        errs.append((raw - true)[ok])
        ranges.append(true[ok])
    err = np.concatenate(errs)
    r = np.concatenate(ranges)
    err = err - src.unit_bias_mm
    acc = urg.accuracy_mm(r, model)
    sigma = model.sigma_fraction * acc
    z = err / sigma
    # integer-mm readings add 1/12 mm² of quantisation variance
    assert np.std(z) == pytest.approx(1.0, abs=0.08)
    assert np.mean(np.abs(err) <= acc + 0.5) > 0.99
    near = r <= 1000
    far = r > 1000
    assert near.any() and far.any()
    assert np.std(err[far] / r[far]) == pytest.approx(model.sigma_fraction * 0.01, rel=0.1)


def test_true_ranges_follow_the_room_geometry(bare_room):
    src = source(bare_room, still(3000, 2000, 0.0))
    src.scan(0.0)
    true = src.last_true_mm
    a = urg.step_angles_rad()
    # beams within ±50° hit the wall at y = 4000 (2 m ahead)
    sel = np.abs(a) < math.radians(50)
    assert np.allclose(true[sel], 2000.0 / np.cos(a[sel]), atol=1e-6)


def test_error_codes_no_return_and_too_close():
    model = LaserModel()
    rng = np.random.default_rng(1)
    src = object.__new__(urg.UrgRangeSource)
    src.model, src.rng, src.unit_bias_mm = model, rng, 0.0
    n = 769
    true = np.full(n, 2000.0)
    true[100] = np.inf          # nothing there
    true[101] = 7000.0          # beyond 5.6 m
    true[102] = 10.0            # inside the dead zone
    edges = np.stack([true, true])
    raw = src.readings(true, edges, np.ones(n), np.full(n, 0.8))
    assert raw[100] == urg.CODE_NO_RETURN and raw[101] == urg.CODE_NO_RETURN
    assert raw[102] == urg.CODE_TOO_CLOSE
    # a dark surface at an oblique angle far away reflects too weakly
    raw = src.readings(np.full(n, 4500.0), np.full((2, n), 4500.0), np.full(n, 0.4), np.full(n, 0.05))
    assert np.all(raw[44:726] == urg.CODE_WEAK)


def test_scan_timing_skews_a_turning_scan(bare_room):
    """Each step is cast from the pose at its own time: a head turning at 90°/s sees the wall tilted."""
    t = np.arange(0.0, 2.0, 0.01)
    yaw = np.radians(90.0 + 90.0 * t)
    c = np.column_stack([np.full_like(t, 3000), np.full_like(t, 2000), np.full_like(t, 1600), yaw,
                         np.zeros_like(t), np.zeros_like(t)])
    traj = Trajectory(t, c)
    src = source(bare_room, traj)
    src.scan(0.5)
    times = src.last_times_s
    assert times[768] - times[0] == pytest.approx(768 * 0.1 / 1024, abs=1e-4)
    poses = traj.evaluate(times)
    # the beam of step k points along yaw(t_k) + angle(k): compare with a scan from a frozen head
    frozen = source(bare_room, still(3000, 2000, math.degrees(float(poses.euler[0, 0])) - 90.0))
    frozen.scan(0.0)
    moving, static = src.last_true_mm, frozen.last_true_mm
    assert np.nanmax(np.abs(moving[44:726] - static[44:726])) > 100.0
    # and it matches the frozen scan of the head pose at the time of step 384
    mid = source(bare_room, still(3000, 2000, math.degrees(float(poses.euler[384, 0])) - 90.0))
    mid.scan(0.0)
    assert moving[384] == pytest.approx(mid.last_true_mm[384], rel=1e-6)


def test_same_seed_same_scan(bare_room):
    a = source(bare_room, still(3000, 2000, 30.0), seed=5).scan(0.0)
    b = source(bare_room, still(3000, 2000, 30.0), seed=5).scan(0.0)
    c = source(bare_room, still(3000, 2000, 30.0), seed=6).scan(0.0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_keyframes_interpolate():
    keys = [(1.0, 0.0), (3.0, 90.0)]
    assert Timeline._keyed(keys, 0.0) == 0.0
    assert Timeline._keyed(keys, 2.0) == pytest.approx(45.0)
    assert Timeline._keyed(keys, 5.0) == 90.0
