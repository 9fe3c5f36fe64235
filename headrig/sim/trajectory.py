"""The wearer's head trajectory: a C² curve in position and yaw/pitch/roll with exact derivatives.

A :class:`MotionScript` strings together what the wearer does (stand, turn, look, walk a path) as
minimum-jerk moves sampled at 100 Hz; natural head motion (postural sway, breathing, gait bob and sway,
yaw/pitch jitter, a little tremor) is added to the samples, and one cubic spline per channel through them is
*the* truth: poses for rendering, velocities and accelerations for the IMU all come from the same spline, so
the IMU is consistent with the images by construction.

Orientation is ``R_world_head = Rz(yaw) · Ry(pitch) · Rx(roll)`` (head: x forward, y left, z up); positive
pitch is nose down. Positions are millimetres in the scene frame; angles radians; time seconds from the
session start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

SAMPLE_DT = 0.01


def min_jerk(s: np.ndarray) -> np.ndarray:
    """0 → 1 with zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


def wrap_to(angle: float, ref: float) -> float:
    """``angle`` shifted by whole turns to be within π of ``ref`` (turn the short way)."""
    return ref + (angle - ref + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Poses:
    """Vectorised trajectory evaluation at times ``t`` (N,): positions mm, rotations, and derivatives."""

    t: np.ndarray
    pos_mm: np.ndarray
    rot: np.ndarray
    vel_mmps: np.ndarray
    acc_mmps2: np.ndarray
    #: angular rate and acceleration in the head frame (rad/s, rad/s²)
    omega_body: np.ndarray
    alpha_body: np.ndarray
    euler: np.ndarray


#: a person turning round at a hairpin of the path turns the head at most this fast (the planned path's
#: direction can flip by 180° within a few millimetres there)
MAX_WALK_TURN_DPS = 240.0


def _rate_limited(angle: np.ndarray, max_step: float) -> np.ndarray:
    """``angle`` (unwrapped, one value per sample) with steps clamped to ``max_step``: the mean of a
    forward and a backward clamped pass, so the turn is centred on the corner instead of lagging it."""
    def one_way(a: np.ndarray) -> np.ndarray:
        out = a.copy()
        for i in range(1, len(out)):
            out[i] = out[i - 1] + np.clip(a[i] - out[i - 1], -max_step, max_step)
        return out

    if len(angle) < 2:
        return angle
    forward = one_way(angle)
    backward = one_way(angle[::-1])[::-1]
    return 0.5 * (forward + backward)


def euler_to_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    r = np.empty((*np.shape(yaw), 3, 3))
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r


class Trajectory:
    """Splines through sampled (x, y, z, yaw, pitch, roll); outside the sampled span the pose is held."""

    def __init__(self, t: np.ndarray, channels: np.ndarray) -> None:
        if len(t) < 4:
            raise ValueError("a trajectory needs at least 4 samples")
        self.t0 = float(t[0])
        self.t1 = float(t[-1])
        self._spline = CubicSpline(t, channels, axis=0, bc_type="clamped")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)

    @property
    def duration_s(self) -> float:
        return self.t1 - self.t0

    def evaluate(self, t: np.ndarray | float) -> Poses:
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), self.t0, self.t1)
        inside = (np.atleast_1d(t) >= self.t0) & (np.atleast_1d(t) <= self.t1)
        c = self._spline(tt)
        d = self._d1(tt) * inside[:, None]
        dd = self._d2(tt) * inside[:, None]
        yaw, pitch, roll = c[:, 3], c[:, 4], c[:, 5]
        dyaw, dpitch, droll = d[:, 3], d[:, 4], d[:, 5]
        ddyaw, ddpitch, ddroll = dd[:, 3], dd[:, 4], dd[:, 5]
        sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
        # body rates of R = Rz(yaw) Ry(pitch) Rx(roll)
        wx = droll - dyaw * sp
        wy = dpitch * cr + dyaw * sr * cp
        wz = -dpitch * sr + dyaw * cr * cp
        # their time derivatives
        ax = ddroll - ddyaw * sp - dyaw * cp * dpitch
        ay = (ddpitch * cr - dpitch * sr * droll + ddyaw * sr * cp
              + dyaw * (cr * droll * cp - sr * sp * dpitch))
        az = (-ddpitch * sr - dpitch * cr * droll + ddyaw * cr * cp
              + dyaw * (-sr * droll * cp - cr * sp * dpitch))
        return Poses(
            t=tt, pos_mm=c[:, :3], rot=euler_to_matrix(yaw, pitch, roll), vel_mmps=d[:, :3],
            acc_mmps2=dd[:, :3], omega_body=np.column_stack([wx, wy, wz]),
            alpha_body=np.column_stack([ax, ay, az]), euler=c[:, 3:6],
        )

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(rotation, position mm) of the head at one time."""
        p = self.evaluate(t)
        return p.rot[0], p.pos_mm[0]


# --------------------------------------------------------------------------- scripting the wearer


class MotionScript:
    """Builds a trajectory from moves; each move starts where the previous one ended.

    Angles in the arguments are degrees: ``yaw`` in *scene* convention (0 = facing +y, counter-clockwise),
    ``pitch`` positive = looking down.
    """

    def __init__(self, start_xy: tuple[float, float], start_yaw_deg: float, eye_height_mm: float,
                 rng: np.random.Generator, head_motion: float = 1.0, walk_speed_mps: float = 0.9) -> None:
        self.rng = rng
        self.head_motion = head_motion
        self.walk_speed = walk_speed_mps * 1000.0
        self.eye_height = eye_height_mm
        self._t: list[np.ndarray] = [np.array([0.0])]
        yaw = math.radians(start_yaw_deg + 90.0)
        self._c: list[np.ndarray] = [np.array([[start_xy[0], start_xy[1], eye_height_mm, yaw, 0.0, 0.0]])]
        self._walking: list[np.ndarray] = [np.array([0.0])]
        self.marks: dict[str, float] = {}

    # ------------------------------------------------------------------ state

    @property
    def now(self) -> float:
        return float(self._t[-1][-1])

    @property
    def state(self) -> np.ndarray:
        return self._c[-1][-1].copy()

    @property
    def xy(self) -> tuple[float, float]:
        s = self.state
        return (float(s[0]), float(s[1]))

    @property
    def yaw_deg(self) -> float:
        """Current heading in scene convention."""
        return math.degrees(self.state[3]) - 90.0

    def mark(self, name: str) -> float:
        self.marks[name] = self.now
        return self.now

    def _append(self, t: np.ndarray, c: np.ndarray, walking: np.ndarray) -> None:
        self._t.append(t)
        self._c.append(c)
        self._walking.append(walking)

    # ------------------------------------------------------------------ moves

    def hold(self, duration: float) -> MotionScript:
        n = max(round(duration / SAMPLE_DT), 1)
        t = self.now + SAMPLE_DT * np.arange(1, n + 1)
        self._append(t, np.repeat(self.state[None, :], n, axis=0), np.zeros(n))
        return self

    def move(self, duration: float, xy: tuple[float, float] | None = None, yaw_deg: float | None = None,
             pitch_deg: float | None = None, roll_deg: float | None = None, z_mm: float | None = None
             ) -> MotionScript:
        """Minimum-jerk move of any channels to new values (yaw turns the short way)."""
        start = self.state
        goal = start.copy()
        if xy is not None:
            goal[0], goal[1] = xy
        if z_mm is not None:
            goal[2] = z_mm
        if yaw_deg is not None:
            goal[3] = wrap_to(math.radians(yaw_deg + 90.0), start[3])
        if pitch_deg is not None:
            goal[4] = math.radians(pitch_deg)
        if roll_deg is not None:
            goal[5] = math.radians(roll_deg)
        n = max(round(duration / SAMPLE_DT), 2)
        s = min_jerk(np.arange(1, n + 1) / n)
        c = start[None, :] + s[:, None] * (goal - start)[None, :]
        t = self.now + SAMPLE_DT * np.arange(1, n + 1)
        dist = math.hypot(goal[0] - start[0], goal[1] - start[1])
        speed = dist / max(duration, 1e-6)
        walking = np.full(n, min(speed / self.walk_speed, 1.0) if dist > 150 else 0.0)
        self._append(t, c, walking * np.sin(np.pi * np.arange(1, n + 1) / n) ** 0.5)
        return self

    def turn(self, yaw_deg: float, rate_dps: float = 60.0, pitch_deg: float | None = None) -> MotionScript:
        delta = abs(math.degrees(wrap_to(math.radians(yaw_deg + 90.0), self.state[3]) - self.state[3]))
        return self.move(max(delta / rate_dps * 1.6, 0.6), yaw_deg=yaw_deg, pitch_deg=pitch_deg)

    def look_at(self, target_mm: tuple[float, float, float], duration: float = 1.0,
                xy: tuple[float, float] | None = None) -> MotionScript:
        """Turn (and optionally step to ``xy``) so the line of sight passes through ``target_mm``."""
        x, y = xy if xy is not None else self.xy
        yaw, pitch = aim(x, y, self.state[2], target_mm)
        return self.move(duration, xy=xy, yaw_deg=yaw, pitch_deg=pitch)

    def walk(self, path: list[tuple[float, float]], yaw_deg: float | None = None,
             pitch_deg: float | None = None,
             look_at: tuple[float, float, float] | Callable[[float, float], tuple[float, float, float]] | None = None,
             speed_mps: float | None = None, gaze_wander_deg: float = 0.0) -> MotionScript:
        """Walk a polyline at walking speed (smooth start and stop, corners rounded).

        The head faces along the path unless ``yaw_deg`` (fixed heading) or ``look_at`` (a point kept in
        view) is given.
        """
        pts = np.array([self.xy, *path], dtype=float)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1.0])
        pts = pts[keep]
        if len(pts) < 2:
            return self
        # dense resampling by arc length, then round the corners
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s_knots = np.concatenate([[0.0], np.cumsum(seg)])
        total = float(s_knots[-1])
        s_dense = np.linspace(0.0, total, max(int(total / 10.0), 2))
        dense = np.column_stack([np.interp(s_dense, s_knots, pts[:, 0]), np.interp(s_dense, s_knots, pts[:, 1])])
        if len(dense) > 25:
            from scipy.ndimage import gaussian_filter1d

            rounded = gaussian_filter1d(dense, sigma=min(25.0, len(dense) / 8), axis=0, mode="nearest")
            # keep the end points exact
            w = np.clip(np.minimum(s_dense, total - s_dense) / 300.0, 0, 1)[:, None]
            dense = dense * (1 - w) + rounded * w
        seg_d = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        s_d = np.concatenate([[0.0], np.cumsum(seg_d)])
        length = float(s_d[-1])
        speed = (speed_mps * 1000.0) if speed_mps else self.walk_speed
        # trapezoid speed profile with smooth ramps of 0.8 s
        ramp = 0.8
        duration = length / speed + ramp
        n = max(round(duration / SAMPLE_DT), 2)
        tau = np.arange(1, n + 1) * SAMPLE_DT
        v = speed * np.minimum(1.0, np.minimum(min_jerk(tau / ramp), min_jerk((duration - tau) / ramp)))
        s_t = np.cumsum(v) * SAMPLE_DT
        s_t *= length / max(s_t[-1], 1e-9)
        x = np.interp(s_t, s_d, dense[:, 0])
        y = np.interp(s_t, s_d, dense[:, 1])
        start = self.state
        c = np.repeat(start[None, :], n, axis=0)
        c[:, 0], c[:, 1] = x, y
        if look_at is not None:
            yaws = []
            pitches = []
            for xi, yi in zip(x, y):
                looked_at = look_at(xi, yi) if callable(look_at) else look_at
                a, p = aim(xi, yi, start[2], looked_at)
                yaws.append(math.radians(a + 90.0))
                pitches.append(math.radians(p))
            yaw = np.unwrap(np.array(yaws))
            yaw += wrap_to(yaw[0], start[3]) - yaw[0]
            blend = min_jerk(tau / min(0.8, duration / 2))
            c[:, 3] = start[3] + blend * (yaw - start[3])
            c[:, 4] = start[4] + blend * (np.array(pitches) - start[4])
        else:
            if yaw_deg is not None:
                target = np.full(n, wrap_to(math.radians(yaw_deg + 90.0), start[3]))
            else:
                # the path's direction by arc length: per time sample it is undefined where the speed
                # ramps to zero at the leg's ends (arctan2(0, 0) = 0 snapped the head to face +x at
                # thousands of °/s)
                heading_d = np.unwrap(np.arctan2(np.gradient(dense[:, 1]), np.gradient(dense[:, 0])))
                heading = _rate_limited(np.interp(s_t, s_d, heading_d), math.radians(MAX_WALK_TURN_DPS) * SAMPLE_DT)
                heading += wrap_to(heading[0], start[3]) - heading[0]
                target = heading
            if pitch_deg is not None:
                c[:, 4] = start[4] + min_jerk(tau / min(1.5, duration)) * (math.radians(pitch_deg) - start[4])
            # turn into the heading over the first second rather than instantly
            blend = min_jerk(tau / min(1.0, duration / 2))
            c[:, 3] = start[3] + blend * (target - start[3])
        if gaze_wander_deg > 0:
            # looking around while walking: slow yaw and pitch excursions, none at the ends
            window = np.sin(np.pi * tau / duration) ** 2
            f = self.rng.uniform(0.05, 0.25, 3)
            ph = self.rng.uniform(0, 2 * np.pi, 3)
            wander = np.sum(np.sin(2 * np.pi * f[:, None] * tau[None, :] + ph[:, None]), axis=0) / 1.7
            c[:, 3] += np.radians(gaze_wander_deg) * window * wander
            c[:, 4] += np.radians(0.3 * gaze_wander_deg) * window * np.sin(2 * np.pi * 0.11 * tau + ph[0])
        self._append(self.now + tau, c, np.clip(v / self.walk_speed, 0, 1))
        return self

    def follow(self, xy: np.ndarray, yaw_deg: np.ndarray, pitch_deg: np.ndarray, blend_s: float = 0.4
               ) -> MotionScript:
        """Append poses given per sample (every ``SAMPLE_DT`` from now); the first ``blend_s`` seconds ease
        from the current pose into them."""
        n = len(xy)
        if n == 0:
            return self
        start = self.state
        c = np.repeat(start[None, :], n, axis=0)
        c[:, 0], c[:, 1] = xy[:, 0], xy[:, 1]
        yaw = np.unwrap(np.radians(np.asarray(yaw_deg, float) + 90.0))
        yaw += wrap_to(yaw[0], start[3]) - yaw[0]
        c[:, 3] = yaw
        c[:, 4] = np.radians(np.asarray(pitch_deg, float))
        tau = np.arange(1, n + 1) * SAMPLE_DT
        w = min_jerk(tau / max(blend_s, SAMPLE_DT))[:, None]
        c = start[None, :] * (1 - w) + c * w
        speed = np.linalg.norm(np.gradient(c[:, :2], axis=0), axis=1) / SAMPLE_DT
        self._append(self.now + tau, c, np.clip(speed / self.walk_speed, 0, 1))
        return self

    # ------------------------------------------------------------------ result

    def build(self) -> Trajectory:
        t = np.concatenate(self._t)
        c = np.concatenate(self._c)
        walking = np.concatenate(self._walking)
        c = c + natural_head_motion(t, c, walking, self.rng, self.head_motion)
        return Trajectory(t, c)


def aim(x: float, y: float, z: float, target_mm: tuple[float, float, float]) -> tuple[float, float]:
    """Scene yaw and downward pitch (degrees) from (x, y, z) to a target point."""
    dx, dy, dz = target_mm[0] - x, target_mm[1] - y, target_mm[2] - z
    yaw = math.degrees(math.atan2(dy, dx)) - 90.0
    pitch = math.degrees(math.atan2(-dz, math.hypot(dx, dy)))
    return yaw, pitch


def natural_head_motion(t: np.ndarray, c: np.ndarray, walking: np.ndarray, rng: np.random.Generator,
                        scale: float) -> np.ndarray:
    """Offsets (N, 6) that make the head move as a person's does, not like a camera on a rail.

    Standing: postural sway of a few millimetres (0.05-0.4 Hz), breathing (~0.25 Hz, 2 mm), slow gaze
    wander and fine jitter in yaw/pitch/roll. Walking (weighted by ``walking`` ∈ [0, 1]): vertical bob at
    the step frequency (~1.9 Hz, ±18 mm), lateral sway at the stride frequency (±15 mm), and matching yaw,
    pitch and roll oscillations.
    """
    out = np.zeros_like(c)
    if scale <= 0 or len(t) < 2:
        return out

    def wander(amplitude: float, f_lo: float, f_hi: float, k: int = 4) -> np.ndarray:
        f = rng.uniform(f_lo, f_hi, k)
        ph = rng.uniform(0, 2 * np.pi, k)
        a = rng.uniform(0.5, 1.0, k)
        a *= amplitude / np.sqrt(np.sum(a ** 2) / 2)
        sig = np.sum(a[:, None] * (np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]) - np.sin(ph[:, None])),
                     axis=0)
        return sig

    stand = 1.0 - np.clip(walking, 0, 1)
    out[:, 0] = wander(4.0, 0.05, 0.4)
    out[:, 1] = wander(4.0, 0.05, 0.4)
    out[:, 2] = wander(1.5, 0.2, 0.3, 1) + wander(1.0, 0.05, 0.2, 2)
    out[:, 3] = wander(np.radians(0.8), 0.05, 0.5) + wander(np.radians(0.08), 2.0, 5.0, 3)
    out[:, 4] = wander(np.radians(0.6), 0.05, 0.5) + wander(np.radians(0.06), 2.0, 5.0, 3)
    out[:, 5] = wander(np.radians(0.4), 0.05, 0.4) + wander(np.radians(0.04), 2.0, 5.0, 3)
    out *= (0.6 + 0.4 * stand)[:, None]
    # gait: phase advances with walking speed so the oscillation stops when the wearer does
    step_hz = 1.9
    phase = 2 * np.pi * step_hz * np.cumsum(np.clip(walking, 0, 1)) * np.gradient(t)
    w = np.clip(walking, 0, 1)
    heading = c[:, 3]
    lateral = 15.0 * w * np.sin(phase / 2)
    out[:, 0] += -np.sin(heading) * lateral
    out[:, 1] += np.cos(heading) * lateral
    out[:, 2] += 18.0 * w * (np.cos(phase) - 1.0)
    out[:, 3] += np.radians(1.2) * w * np.sin(phase / 2 + 0.4)
    out[:, 4] += np.radians(0.8) * w * np.sin(phase + 0.3)
    out[:, 5] += np.radians(1.0) * w * np.sin(phase / 2 + 1.2)
    out *= scale
    # the first pose is exact: the world origin is the floor point under it
    return out - out[:1]
