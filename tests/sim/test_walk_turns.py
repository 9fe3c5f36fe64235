"""The simulated walk turns the head at human rates (a path hairpin used to flip it at >10 000 °/s)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from headrig.sim.trajectory import MAX_WALK_TURN_DPS, _rate_limited


def test_rate_limiter_bounds_steps_and_keeps_the_ends() -> None:
    dt = 0.01
    angle = np.concatenate([np.zeros(100), np.full(100, np.pi)])  # a 180° flip between two samples
    out = _rate_limited(angle, np.radians(MAX_WALK_TURN_DPS) * dt)
    assert np.max(np.abs(np.diff(out))) <= np.radians(MAX_WALK_TURN_DPS) * dt + 1e-12
    assert abs(out[0]) < 1e-12 and abs(out[-1] - np.pi) < 1e-12
    # centred on the flip: halfway through at the flip itself
    assert abs(out[99] + out[100] - np.pi) < 0.1


def test_simulated_walk_has_no_impossible_head_turns(office_path: Path) -> None:
    from headrig.sim.simulation import Simulation

    sim = Simulation.from_files(office_path, mode="walk", seed=1)
    traj = sim.session.trajectory
    t = np.arange(0.0, min(sim.duration_s, 20.0), 0.005)
    rates = np.degrees(np.linalg.norm(traj.evaluate(t).omega_body, axis=1))
    assert rates.max() < 1.2 * MAX_WALK_TURN_DPS
