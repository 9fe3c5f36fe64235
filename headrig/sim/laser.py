"""Hokuyo URG-04LX model: what the sensor would put in an MD scan, step by step.

Geometry (SCIP 2.0 / PP reply of a URG-04LX): 1024 steps per revolution, steps 0..768 span the scanned
sector, step 384 looks along the laser's +x, angle(step) = (step − 384)·2π/1024 counter-clockwise;
measurable steps are 44..725 (682 values). The motor turns at 600 rpm, so one scan takes 100 ms and step k
is measured k·100/1024 ms after step 0 — on a moving head every beam has its own pose, which is what skews
real scans, and this model casts every beam from the pose at its own time.

Each reading (integer mm, as the sensor reports it):

* true range from ray casting, plus a per-unit offset and Gaussian noise with σ = ``sigma_fraction`` × the
  datasheet accuracy (±10 mm up to 1 m, ±1 % beyond, by default);
* values < 20 are error codes, as on the real sensor: **0** no object within 5.6 m (the spec's "possibly at
  22 m"); **1** weak reflection (dark or far surface, grazing incidence); **7** the beam's footprint
  straddles a depth step and the two echoes disagree (else a *mixed* reading between them, the URG's
  well-known veiling effect); **18** object inside the 20 mm dead zone ("too close", a saturated echo);
  **19** steps outside 44..725, which the sensor cannot measure.

The model stops at those raw values: the simulator hands them to the URG twin, which encodes them as SCIP
2.0 MD replies, and the URG driver's decoder turns the bytes into LaserScans (:mod:`headrig.sim.devices`),
so simulated scans carry exactly the REP-117 ranges and error codes a live driver publishes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from headrig.drivers.urg.protocol import URG_04LX
from headrig.sim.geometry import cast_plane_rays
from headrig.sim.rig import Mount
from headrig.sim.scene import LaserModel
from headrig.sim.trajectory import Trajectory
from headrig.sim.world import World, WorldState

STEPS_PER_REV = URG_04LX.ares
FRONT_STEP = URG_04LX.afrt
LAST_STEP = 768
FIRST_MEASURABLE = URG_04LX.amin
LAST_MEASURABLE = URG_04LX.amax
SCAN_PERIOD_S = URG_04LX.scan_period_ns / 1e9
STEP_TIME_S = SCAN_PERIOD_S / STEPS_PER_REV

CODE_NO_RETURN = 0
CODE_WEAK = 1
CODE_EDGE = 7
CODE_TOO_CLOSE = 18
CODE_UNMEASURABLE = 19

#: reflectivity at which the sensor still reaches its full range
_REFERENCE_REFLECTIVITY = 0.8


def step_angles_rad() -> np.ndarray:
    """Beam angle of every step 0..768 in the laser frame."""
    return (np.arange(LAST_STEP + 1) - FRONT_STEP) * (2 * math.pi / STEPS_PER_REV)


def accuracy_mm(range_mm: np.ndarray, model: LaserModel) -> np.ndarray:
    """The datasheet accuracy at a range: ``accuracy_near_mm`` to 1 m, ``accuracy_far_fraction`` beyond."""
    r = np.asarray(range_mm, dtype=float)
    return np.where(r <= 1000.0, model.accuracy_near_mm, model.accuracy_far_fraction * r)


class UrgRangeSource:
    """``range_source(t_ns) -> int array`` of the raw value (mm or error code) for every step 0..768.

    ``t_ns`` is the time of step 0 on the simulation clock (``t0_ns`` = session start). ``state_at`` gives the
    moving parts of the scene; they are posed once per scan, at its middle.
    """

    def __init__(self, world: World, trajectory: Trajectory, state_at: Callable[[float], WorldState],
                 mount: Mount, model: LaserModel, rng: np.random.Generator, t0_ns: int = 0) -> None:
        self.world = world
        self.trajectory = trajectory
        self.state_at = state_at
        self.mount = mount
        self.model = model
        self.rng = rng
        self.t0_ns = t0_ns
        self.unit_bias_mm = float(rng.normal(0.0, model.unit_bias_sigma_mm))
        angles = step_angles_rad()
        half = math.radians(model.beam_divergence_deg) / 2
        # centre beam plus the two edges of its footprint, in the laser's scan plane
        self._dirs_laser = np.stack([
            np.column_stack([np.cos(angles + k * half), np.sin(angles + k * half), np.zeros_like(angles)])
            for k in (0, -1, 1)
        ])
        self.last_true_mm: np.ndarray | None = None
        self.last_times_s: np.ndarray | None = None

    def __call__(self, t_ns: int) -> np.ndarray:
        return self.scan((t_ns - self.t0_ns) / 1e9)

    def scan(self, t_s: float) -> np.ndarray:
        """Raw values for the scan whose step 0 is at ``t_s`` seconds into the session."""
        m = self.model
        jitter = self.rng.normal(0.0, m.motor_jitter_us * 1e-6) if m.motor_jitter_us > 0 else 0.0
        steps = np.arange(LAST_STEP + 1)
        times = t_s + jitter + steps * STEP_TIME_S
        poses = self.trajectory.evaluate(times)
        # laser pose per step: head pose ∘ mount
        r_wl = poses.rot @ self.mount.rot  # (769, 3, 3)
        origins = poses.pos_mm + np.einsum("nij,j->ni", poses.rot, self.mount.trans_mm)
        t_mid = t_s + SCAN_PERIOD_S / 2
        mid = self.trajectory.evaluate(t_mid)
        parts = self.world.parts(self.state_at(t_mid), mid.rot[0], mid.pos_mm[0])
        n = len(steps)
        dirs = np.einsum("nij,knj->kni", r_wl, self._dirs_laser).reshape(-1, 3)
        # the scan plane (laser x-y) at mid-scan; a head turning during the scan stays within the margin
        plane_n = r_wl[n // 2][:, 2]
        t_all, normal, refl_all = cast_plane_rays(np.tile(origins, (3, 1)), dirs, self.world.shell, parts,
                                                  origins[n // 2], plane_n, margin=200.0)
        t = t_all.reshape(3, n)
        cos_inc = np.abs(np.einsum("ni,ni->n", normal.reshape(3, n, 3)[0], dirs.reshape(3, n, 3)[0]))
        refl = refl_all.reshape(3, n)[0]
        true = t[0]
        self.last_true_mm = true.copy()
        self.last_times_s = times
        return self.readings(true, t[1:], cos_inc, refl)

    def readings(self, true_mm: np.ndarray, edge_mm: np.ndarray, cos_inc: np.ndarray, refl: np.ndarray
                 ) -> np.ndarray:
        """Turn true ranges into what the sensor reports (noise, quantisation, error codes)."""
        m = self.model
        rng = self.rng
        r = true_mm.copy()
        finite = np.isfinite(r)
        out = np.zeros(len(r), dtype=np.int64)
        # signal ~ reflectivity · cos(incidence) / r²: the reachable range shrinks for dark, oblique surfaces
        strength = np.clip(refl / _REFERENCE_REFLECTIVITY, 0.02, 1.5) * np.clip(cos_inc, 0.0, 1.0) ** 0.5
        reach = m.range_max_mm * np.sqrt(np.clip(strength, 0.0, 1.0)) + 300.0 * (strength > 0.7)
        grazing = cos_inc < math.cos(math.radians(m.max_incidence_deg))
        no_return = ~finite | (r > m.range_max_mm)
        weak = finite & ~no_return & ((r > reach) | grazing)
        # mixed echoes where the footprint spans a depth step
        near_edge = np.nanmin(np.where(np.isfinite(edge_mm), edge_mm, np.inf), axis=0)
        far_edge = np.nanmax(np.where(np.isfinite(edge_mm), edge_mm, m.range_max_mm * 2), axis=0)
        lo = np.minimum(near_edge, np.where(finite, r, near_edge))
        hi = np.maximum(far_edge, np.where(finite, r, far_edge))
        lo = np.where(np.isfinite(lo), lo, hi)
        straddle = finite & ((hi - lo) > np.maximum(60.0, 0.03 * lo)) & ~no_return & ~weak
        mixed = straddle & (rng.random(len(r)) < m.mixed_pixel_probability)
        edge_err = straddle & ~mixed
        frac = rng.random(len(r))
        r = np.where(mixed, lo + frac * np.minimum(hi - lo, 1500.0), r)
        sigma = m.sigma_fraction * accuracy_mm(np.where(np.isfinite(r), r, 0.0), m)
        noisy = r + self.unit_bias_mm + rng.standard_normal(len(r)) * sigma
        good = finite & ~no_return & ~weak & ~edge_err
        values = np.rint(np.where(good, noisy, 0.0)).astype(np.int64)
        out[good] = values[good]
        too_close = good & (values < m.range_min_mm)
        out[too_close] = CODE_TOO_CLOSE
        out[no_return] = CODE_NO_RETURN
        out[weak] = CODE_WEAK
        out[edge_err] = CODE_EDGE
        # readings can never exceed the sensor's maximum
        over = good & (values > m.range_max_mm)
        out[over] = CODE_NO_RETURN
        steps = np.arange(len(r))
        out[(steps < FIRST_MEASURABLE) | (steps > LAST_MEASURABLE)] = CODE_UNMEASURABLE
        return out
