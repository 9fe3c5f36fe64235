"""Synthetic rooms, doors and tables seen by the rig's two URG-04LX lasers and its stereo camera.

A small, fast ray-caster that the laser-modeler tests and ``headrig bench modelers`` share. It is independent
of the full scene simulator (``headrig simulate``) on purpose: it can rotate the room against the world frame
(the simulator's rooms are aligned with east/north), draw random sizes, poses and occluders, and is cheap
enough to run dozens of scenes in a test.

What it models (lengths mm, room frame x ∈ [0, W], y ∈ [0, D], z up, floor z = 0):

* rooms with walls of real thickness, tall furniture against the walls (it hides wall parts at head
  height), low furniture, a table (top plate + legs);
* doors: an opening (tunnel through the wall: jambs and soffit), a leaf of real thickness hinged at one edge,
  opened in or out by a given angle, a knob, and a hand + bare forearm + sleeved upper arm that grasps the
  knob and follows it while the door opens;
* the URG-04LX: steps 44..725 of 1024 per turn, 97.66 µs per step (each beam at its own time and pose),
  10 Hz, 20..5600 mm, Gaussian noise sigma = max(10 mm, 1 % of range) (the datasheet's ±10 mm / ±1 %),
  integer mm, no return beyond range (+inf), dropouts at grazing incidence, mixed pixels at depth jumps;
* head motion: the neck pivots, the rig sits in front of it; slow sway and tremor in roll/pitch/yaw;
* the pose the modelers get is the *estimate* (``/tf`` world→head and IMU orientation), with a constant
  tilt error, a slowly wandering heading error and a drifting position (``PoseErrors``), not the truth;
* QVGA colour stereo (81.2° HFOV, 90 mm baseline, Lambertian shading, sensor noise).

The world frame follows the rig's convention: origin on the floor below the first head pose, x east,
y north; the room is rotated ``room_yaw_deg`` against it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from headrig.fusion.transforms import TransformBuffer, quat_from_rpy_deg
from headrig.messages import (
    CameraInfo,
    FrameTransform,
    ImuSample,
    LaserScan,
    PoseStamped,
    StereoFramePair,
    TransformBatch,
)

T0_NS = 1_700_000_000_000_000_000
URG_STEPS = (44, 725)
URG_FRONT = 384
URG_STEPS_PER_REV = 1024
URG_STEP_S = 0.1 / 1024
URG_RANGE_MM = (20.0, 5600.0)

# Rig extrinsics used by the synthetic rig (head frame: x forward, y left, z up; mm and degrees).
RIG_EXTRINSICS = {
    "laser_horizontal": ((40.0, 0.0, 60.0), (0.0, 0.0, 0.0)),
    "laser_vertical": ((60.0, 0.0, -40.0), (90.0, 0.0, 0.0)),      # scan plane = head x-z (vertical)
    "camera_left": ((70.0, 45.0, 0.0), (-90.0, 0.0, -90.0)),      # optical: z forward, x right, y down
    "camera_right": ((70.0, -45.0, 0.0), (-90.0, 0.0, -90.0)),
    "imu": ((0.0, 0.0, 30.0), (0.0, 0.0, 0.0)),
}
#: a tilted variant of the second laser (pitched 35° down, scan plane across the view)
TILTED_LASER = ((60.0, 0.0, -40.0), (0.0, 35.0, 0.0))

QVGA = (320, 240)
HFOV_DEG = 81.2
BASELINE_MM = 90.0

SKIN_RGB = (208, 152, 128)
SLEEVE_RGB = (48, 62, 112)


# --------------------------------------------------------------------------- geometry


@dataclass
class Box:
    """A box in the room frame, rotated about z by ``yaw`` (rad): centre, half extents, colour."""

    center: np.ndarray
    half: np.ndarray
    yaw: float = 0.0
    color: tuple[int, int, int] = (150, 150, 150)
    name: str = "box"

    def axes(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # columns = box axes


def ray_box(o: np.ndarray, d: np.ndarray, box: Box, inside: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Entry distance (or exit distance if ``inside``) of rays into a box, and the hit face normals."""
    axes = box.axes()
    lo = (o - box.center) @ axes
    ld = d @ axes
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(np.abs(ld) < 1e-12, 1e-12, ld)
        t1 = (-box.half - lo) * inv
        t2 = (box.half - lo) * inv
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    if inside:
        t = tmax.min(axis=1)
        face = tmax.argmin(axis=1)
        hit = t > 0
        sign = -np.sign(ld[np.arange(len(o)), face])  # normal points back into the box
    else:
        near = tmin.max(axis=1)
        far = tmax.min(axis=1)
        face = tmin.argmax(axis=1)
        hit = (near <= far) & (near > 1e-6)
        t = near
        sign = -np.sign(ld[np.arange(len(o)), face])
    normals = axes.T[face] * sign[:, None]
    return np.where(hit, t, np.inf), normals


def ray_sphere(o: np.ndarray, d: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    oc = o - c
    b = np.sum(oc * d, axis=1)
    disc = b * b - (np.sum(oc * oc, axis=1) - r * r)
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = -b - sq
    return np.where((disc >= 0) & (t > 1e-6), t, np.inf)


def ray_capsule(o: np.ndarray, d: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Ray entry into the capsule (segment a-b, radius r)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    u = axis / length
    oa = o - a
    dd = d - np.outer(d @ u, u)
    od = oa - np.outer(oa @ u, u)
    qa = np.sum(dd * dd, axis=1)
    qb = 2 * np.sum(dd * od, axis=1)
    qc = np.sum(od * od, axis=1) - r * r
    disc = qb * qb - 4 * qa * qc
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-qb - np.sqrt(np.maximum(disc, 0))) / (2 * qa)
    s = (oa + t[:, None] * d) @ u
    t = np.where((disc >= 0) & (qa > 1e-12) & (t > 1e-6) & (s >= 0) & (s <= length), t, np.inf)
    return np.minimum(t, np.minimum(ray_sphere(o, d, a, r), ray_sphere(o, d, b, r)))


# --------------------------------------------------------------------------- scene


WALLS = ("x0", "x1", "y0", "y1")


@dataclass
class Door:
    wall: str = "y0"
    offset_mm: float = 2400.0
    width_mm: float = 800.0
    height_mm: float = 2320.0
    knob_height_mm: float = 920.0
    hinge: str = "low"
    swing: str = "in"
    open_deg: float = 0.0
    leaf_thickness_mm: float = 40.0
    knob_inset_mm: float = 65.0


@dataclass
class Table:
    center_mm: tuple[float, float] = (3000.0, 3500.0)
    size_mm: tuple[float, float] = (1250.0, 800.0)
    height_mm: float = 700.0
    yaw_deg: float = 0.0
    top_thickness_mm: float = 30.0


@dataclass
class Hand:
    """A fist (sphere) at ``fist``, bare forearm to ``elbow``, sleeved upper arm to ``shoulder`` (room mm)."""

    fist: np.ndarray
    elbow: np.ndarray
    shoulder: np.ndarray
    fist_radius_mm: float = 45.0
    forearm_radius_mm: float = 38.0
    upper_radius_mm: float = 50.0


@dataclass
class Scene:
    size_mm: tuple[float, float, float] = (9750.0, 5000.0, 2500.0)
    wall_thickness_mm: float = 120.0
    outside_margin_mm: float = 1800.0
    doors: list[Door] = field(default_factory=list)
    furniture: list[Box] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)

    # ---- door frames
    def door_frame(self, door: Door) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origin, along unit, inward unit) of a door's wall in the room frame (2-D vectors)."""
        w, d = self.size_mm[0], self.size_mm[1]
        return {
            "y0": (np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])),
            "y1": (np.array([0.0, d]), np.array([1.0, 0.0]), np.array([0.0, -1.0])),
            "x0": (np.array([0.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0])),
            "x1": (np.array([w, 0.0]), np.array([0.0, 1.0]), np.array([-1.0, 0.0])),
        }[door.wall]

    def door_point(self, door: Door, a: float, depth: float, z: float = 0.0) -> np.ndarray:
        o, al, inw = self.door_frame(door)
        p = o + a * al + depth * inw
        return np.array([p[0], p[1], z])

    def leaf(self, door: Door, open_deg: float | None = None) -> tuple[Box, np.ndarray]:
        """The door leaf as a box at opening angle ``open_deg`` and the knob centre (room frame)."""
        ang = math.radians(door.open_deg if open_deg is None else open_deg)
        o, al, inw = self.door_frame(door)
        s_in = 1.0 if door.swing == "in" else -1.0
        hinge_a = door.offset_mm if door.hinge == "low" else door.offset_mm + door.width_mm
        hinge_d = 0.0 if door.swing == "in" else -self.wall_thickness_mm
        hinge = o + hinge_a * al + hinge_d * inw
        f0 = al if door.hinge == "low" else -al
        th0 = -s_in * inw                      # thickness of the closed leaf goes into the wall
        # rotate f0 toward s_in*inw by ang (same rotation for the thickness direction)
        target = s_in * inw
        cross = f0[0] * target[1] - f0[1] * target[0]
        rot_sign = 1.0 if cross > 0 else -1.0
        c, s = math.cos(ang), math.sin(ang) * rot_sign
        rot = np.array([[c, -s], [s, c]])
        f, th = rot @ f0, rot @ th0
        leaf_w = door.width_mm - 4.0
        t = door.leaf_thickness_mm
        centre2 = hinge + f * (leaf_w / 2 + 2.0) + th * (t / 2)
        yaw = math.atan2(f[1], f[0])
        box = Box(np.array([centre2[0], centre2[1], door.height_mm / 2 - 1.0]),
                  np.array([leaf_w / 2, t / 2, door.height_mm / 2 - 6.0]), yaw, (235, 235, 228), "leaf")
        room_side = -th if door.swing == "in" else th
        extra = 0.0 if door.swing == "in" else t
        knob2 = hinge + f * (door.width_mm - door.knob_inset_mm) + room_side * (extra + 55.0)
        return box, np.array([knob2[0], knob2[1], door.knob_height_mm])

    def table_boxes(self, table: Table) -> list[Box]:
        cx, cy = table.center_mm
        a, b = table.size_mm
        yaw = math.radians(table.yaw_deg)
        top = Box(np.array([cx, cy, table.height_mm - table.top_thickness_mm / 2]),
                  np.array([a / 2, b / 2, table.top_thickness_mm / 2]), yaw, (120, 96, 70), "table_top")
        out = [top]
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        leg_h = table.height_mm - table.top_thickness_mm
        for sx in (-1, 1):
            for sy in (-1, 1):
                p = np.array([cx, cy]) + rot @ np.array([sx * (a / 2 - 60), sy * (b / 2 - 60)])
                out.append(Box(np.array([p[0], p[1], leg_h / 2]), np.array([25.0, 25.0, leg_h / 2]), yaw,
                               (90, 80, 70), "table_leg"))
        return out


OBJ_WALL, OBJ_FLOOR, OBJ_CEILING, OBJ_OUTSIDE, OBJ_JAMB, OBJ_FURNITURE, OBJ_LEAF, OBJ_KNOB, OBJ_SKIN, \
    OBJ_SLEEVE, OBJ_TABLE = range(11)
OBJ_COLORS = {
    OBJ_WALL: (182, 184, 188), OBJ_FLOOR: (120, 124, 132), OBJ_CEILING: (236, 236, 236),
    OBJ_OUTSIDE: (160, 168, 176), OBJ_JAMB: (200, 200, 204), OBJ_FURNITURE: (70, 110, 150),
    OBJ_LEAF: (235, 235, 228), OBJ_KNOB: (190, 190, 60), OBJ_SKIN: SKIN_RGB, OBJ_SLEEVE: SLEEVE_RGB,
    OBJ_TABLE: (95, 95, 140),
}


def cast(scene: Scene, o: np.ndarray, d: np.ndarray, hand: Hand | None = None,
         door_angles: dict[int, float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance to the first surface along each ray (room frame), the object class and the surface normal."""
    n = len(o)
    w, dd, h = scene.size_mm
    room = Box(np.array([w / 2, dd / 2, h / 2]), np.array([w / 2, dd / 2, h / 2]))
    t_room, n_room = ray_box(o, d, room, inside=True)
    best_t = t_room.copy()
    best_n = n_room
    obj = np.full(n, OBJ_WALL)
    obj[n_room[:, 2] > 0.5] = OBJ_FLOOR
    obj[n_room[:, 2] < -0.5] = OBJ_CEILING
    exit_p = o + t_room[:, None] * d
    big_half = np.array([w / 2 + scene.wall_thickness_mm + scene.outside_margin_mm,
                         dd / 2 + scene.wall_thickness_mm + scene.outside_margin_mm, h / 2])
    outside = Box(np.array([w / 2, dd / 2, h / 2]), big_half)
    leaves: list[Box] = []
    knobs: list[np.ndarray] = []
    for k, door in enumerate(scene.doors):
        ang = door.open_deg if door_angles is None else door_angles.get(k, door.open_deg)
        org, al, inw = scene.door_frame(door)
        a = (exit_p[:, :2] - org) @ al
        dep = (exit_p[:, :2] - org) @ inw
        through = ((np.abs(dep) < 1.0) & (a > door.offset_mm) & (a < door.offset_mm + door.width_mm)
                   & (exit_p[:, 2] < door.height_mm) & (exit_p[:, 2] > 0) & np.isfinite(t_room))
        if through.any():
            tun_c2 = org + (door.offset_mm + door.width_mm / 2) * al - (scene.wall_thickness_mm / 2) * inw
            tunnel = Box(np.array([tun_c2[0], tun_c2[1], door.height_mm / 2]),
                         np.array([door.width_mm / 2, scene.wall_thickness_mm / 2, door.height_mm / 2]),
                         math.atan2(al[1], al[0]))
            idx = np.flatnonzero(through)
            start = exit_p[idx] + 1e-3 * d[idx]
            t_tun, n_tun = ray_box(start, d[idx], tunnel, inside=True)
            t_tun = np.where(np.isfinite(t_tun), t_tun, 0.0)
            tun_p = start + t_tun[:, None] * d[idx]
            far_face = ((tun_p[:, :2] - org) @ inw) < -scene.wall_thickness_mm + 1.0
            t_total = t_room[idx] + t_tun
            best_n = best_n.copy()
            obj_i = np.where(far_face, OBJ_OUTSIDE, OBJ_JAMB)
            obj_i = np.where(~far_face & (n_tun[:, 2] > 0.5), OBJ_FLOOR, obj_i)
            if far_face.any():
                j = np.flatnonzero(far_face)
                st2 = tun_p[j] + 1e-3 * d[idx[j]]
                t_out, n_out = ray_box(st2, d[idx[j]], outside, inside=True)
                t_total[j] = t_total[j] + t_out
                n_tun[j] = n_out
                obj_i[j] = np.where(n_out[:, 2] > 0.5, OBJ_FLOOR, OBJ_OUTSIDE)
            best_t[idx] = t_total
            best_n[idx] = n_tun
            obj[idx] = obj_i
        box, knob = scene.leaf(door, ang)
        leaves.append(box)
        knobs.append(knob)

    def take(t: np.ndarray, nrm: np.ndarray | None, cls: int) -> None:
        nonlocal best_t, best_n
        closer = t < best_t
        if closer.any():
            best_t = np.where(closer, t, best_t)
            if nrm is not None:
                best_n = np.where(closer[:, None], nrm, best_n)
            obj[closer] = cls

    for box in leaves:
        t, nrm = ray_box(o, d, box)
        take(t, nrm, OBJ_LEAF)
    for knob in knobs:
        t = ray_sphere(o, d, knob, 28.0)
        take(t, None, OBJ_KNOB)
    for box in scene.furniture:
        t, nrm = ray_box(o, d, box)
        take(t, nrm, OBJ_FURNITURE)
    for table in scene.tables:
        for box in scene.table_boxes(table):
            t, nrm = ray_box(o, d, box)
            take(t, nrm, OBJ_TABLE)
    if hand is not None:
        wrist = hand.fist + (hand.elbow - hand.fist) * (0.8 * hand.fist_radius_mm
                                                        / np.linalg.norm(hand.elbow - hand.fist))
        take(ray_sphere(o, d, hand.fist, hand.fist_radius_mm), None, OBJ_SKIN)
        take(ray_capsule(o, d, wrist, hand.elbow, hand.forearm_radius_mm), None, OBJ_SKIN)
        take(ray_capsule(o, d, hand.elbow, hand.shoulder, hand.upper_radius_mm), None, OBJ_SLEEVE)
    return best_t, obj, best_n


# --------------------------------------------------------------------------- head motion and pose errors


@dataclass
class Trajectory:
    """Head pose in the room frame as functions of time (s): neck pivot, yaw/pitch/roll (rad)."""

    neck: Callable[[np.ndarray], np.ndarray]         # T -> T×3 mm
    ypr: Callable[[np.ndarray], np.ndarray]          # T -> T×3 rad (yaw about z, then pitch, then roll)
    duration_s: float
    rig_offset_mm: tuple[float, float, float] = (90.0, 0.0, 110.0)   # head origin relative to neck pivot

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_room_head T×3×3, p_room_head T×3 mm)."""
        ypr = self.ypr(t)
        rot = Rotation.from_euler("ZYX", ypr).as_matrix()
        pos = self.neck(t) + rot @ np.asarray(self.rig_offset_mm)
        return rot, pos


def wander(rng: np.random.Generator, amplitudes: tuple[float, ...], f_low: float = 0.08,
           f_high: float = 0.6, tremor: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
    """A smooth random process per component (a few slow sinusoids, peak about ``amplitudes``, same units)
    plus an optional small tremor (3-6 Hz, ``tremor`` × amplitude)."""
    comps = []
    for amp in amplitudes:
        freqs = rng.uniform(f_low, f_high, 3)
        phases = rng.uniform(0, 2 * np.pi, 3)
        amps = amp * rng.uniform(0.3, 1.0, 3) / 2
        comps.append((freqs, phases, amps, rng.uniform(3.0, 6.0), rng.uniform(0, 6.28), tremor * amp))

    def f(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = []
        for freqs, phases, amps, tf, tp, ta in comps:
            v = np.zeros_like(t)
            for fr, ph, a in zip(freqs, phases, amps):
                v = v + a * np.sin(2 * np.pi * fr * t + ph)
            out.append(v + ta * np.sin(2 * np.pi * tf * t + tp))
        return np.stack(out, axis=-1)

    return f


def sway(rng: np.random.Generator, amplitude_deg: tuple[float, float, float]
         ) -> Callable[[np.ndarray], np.ndarray]:
    """Natural head sway in (yaw, pitch, roll), radians, peak about ``amplitude_deg``, with tremor."""
    w = wander(rng, tuple(np.deg2rad(a) for a in amplitude_deg), tremor=0.03)
    return w


@dataclass
class PoseErrors:
    """How far the pose the modelers get is from the truth."""

    tilt_deg: float = 0.3              # constant gravity error (random direction)
    heading_walk_deg: float = 0.4      # slowly wandering heading error (amplitude)
    position_walk_mm: float = 8.0      # slowly wandering position error (amplitude, x/y/z)
    position_drift: float = 0.004      # odometry drift: fraction of the distance travelled
    translation: bool = True           # False: an attitude-only pose (position unknown, held at 0)


def perfect_pose() -> PoseErrors:
    return PoseErrors(0.0, 0.0, 0.0, 0.0, True)


# --------------------------------------------------------------------------- the rig


@dataclass
class Recording:
    """Messages in time order as (topic, message, log_time_ns), and what the modelers should find."""

    messages: list[tuple[str, Any, int]]
    truth: dict[str, Any]
    scene: Scene
    room_to_world: np.ndarray        # 3×3 homogeneous 2-D transform room → world (mm)

    def transforms(self) -> TransformBuffer:
        """The frame graph the modeling session would build from the recording's /tf_static and /tf."""
        buf = TransformBuffer(history_ns=10**12)
        for _, msg, _ in self.messages:
            if isinstance(msg, TransformBatch):
                buf.add_message(msg)
        return buf


def _static_batch(tilted_second_laser: bool) -> TransformBatch:
    tfs = []
    for child, (t_mm, rpy) in RIG_EXTRINSICS.items():
        if child == "laser_vertical" and tilted_second_laser:
            t_mm, rpy = TILTED_LASER
        tfs.append(FrameTransform(T0_NS, "head", child, tuple(v / 1000 for v in t_mm),  # type: ignore[arg-type]
                                  quat_from_rpy_deg(rpy)))
    return TransformBatch(tuple(tfs), static=True)


def _extrinsic(child: str, tilted: bool) -> tuple[np.ndarray, np.ndarray]:
    t_mm, rpy = TILTED_LASER if (child == "laser_vertical" and tilted) else RIG_EXTRINSICS[child]
    return Rotation.from_euler("xyz", rpy, degrees=True).as_matrix(), np.asarray(t_mm, float)


def camera_matrix(size: tuple[int, int] = QVGA) -> np.ndarray:
    w, h = size
    f = (w / 2) / math.tan(math.radians(HFOV_DEG / 2))
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


class SyntheticRig:
    """Turns a scene + a head trajectory into the messages a recording would hold."""

    def __init__(self, scene: Scene, trajectory: Trajectory, rng: np.random.Generator,
                 room_yaw_deg: float = 0.0, errors: PoseErrors | None = None, noise_scale: float = 1.0,
                 tilted_second_laser: bool = False, mixed_pixels: float = 0.3,
                 hand: Callable[[float], Hand | None] | None = None,
                 door_angle: Callable[[float], dict[int, float]] | None = None) -> None:
        self.scene = scene
        self.traj = trajectory
        self.rng = rng
        self.errors = errors if errors is not None else PoseErrors()
        self.noise_scale = noise_scale
        self.tilted = tilted_second_laser
        self.mixed_pixels = mixed_pixels
        self.hand = hand
        self.door_angle = door_angle
        _r0, p0 = trajectory.pose(np.array([0.0]))
        self.start_floor = np.array([p0[0, 0], p0[0, 1]])
        yaw = math.radians(room_yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        self.r_world_room2 = np.array([[c, -s], [s, c]])
        self.r_world_room = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.room_yaw_deg = room_yaw_deg
        # pose error processes
        ax = rng.normal(size=3)
        ax[2] = 0
        ax /= np.linalg.norm(ax) + 1e-12
        self._tilt_err = Rotation.from_rotvec(ax * math.radians(self.errors.tilt_deg))
        self._yaw_err = wander(rng, (math.radians(self.errors.heading_walk_deg),), 0.02, 0.2)
        self._pos_err = wander(rng, (self.errors.position_walk_mm,) * 3, 0.02, 0.3)
        self._drift_dir = rng.normal(size=3) * np.array([1, 1, 0.3])
        self._drift_dir /= np.linalg.norm(self._drift_dir)

    # ---- frames
    def room_to_world_pts(self, p: np.ndarray) -> np.ndarray:
        q = np.asarray(p, float).copy()
        q[..., :2] = (q[..., :2] - self.start_floor) @ self.r_world_room2.T
        return q

    def room_to_world_matrix(self) -> np.ndarray:
        m = np.eye(3)
        m[:2, :2] = self.r_world_room2
        m[:2, 2] = -self.r_world_room2 @ self.start_floor
        return m

    def true_world_pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, p = self.traj.pose(t)
        return self.r_world_room @ r, self.room_to_world_pts(p)

    def estimated_world_pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, p = self.true_world_pose(t)
        yaw_err = Rotation.from_euler("z", self._yaw_err(t)[:, :1])
        r_est = (self._tilt_err * yaw_err).as_matrix() @ r
        if not self.errors.translation:
            return r_est, np.zeros_like(p)
        err = self._pos_err(t)
        step = np.linalg.norm(np.diff(p, axis=0, prepend=p[:1]), axis=1)
        travelled = np.cumsum(step)
        p_est = p + err + self.errors.position_drift * travelled[:, None] * self._drift_dir
        return r_est, p_est

    # ---- lasers
    def scan(self, frame: str, t_start: float, seq: int) -> LaserScan:
        steps = np.arange(URG_STEPS[0], URG_STEPS[1] + 1)
        angles = (steps - URG_FRONT) * 2 * math.pi / URG_STEPS_PER_REV
        tb = t_start + (steps - steps[0]) * URG_STEP_S
        r_h, p_h = self.traj.pose(tb)
        r_e, t_e = _extrinsic(frame, self.tilted)
        origin = p_h + np.einsum("nij,j->ni", r_h, t_e)
        local = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
        dirs = np.einsum("nij,nj->ni", r_h @ r_e, local)
        hand = self.hand(t_start + 0.035) if self.hand else None
        angles_now = self.door_angle(t_start + 0.035) if self.door_angle else None
        dist, _obj, nrm = cast(self.scene, origin, dirs, hand, angles_now)
        rng = self.rng
        true = dist.copy()
        sigma = self.noise_scale * np.maximum(10.0, 0.01 * true)
        meas = true + rng.normal(size=len(true)) * np.where(np.isfinite(sigma), sigma, 0)
        # mixed pixels: at a depth jump the beam footprint straddles both surfaces
        jump = np.abs(np.diff(true)) > 150.0
        mix = np.zeros(len(true), bool)
        cand = np.flatnonzero(jump & np.isfinite(true[:-1]) & np.isfinite(true[1:]))
        pick = cand[rng.random(len(cand)) < self.mixed_pixels]
        for i in pick:
            j = i if true[i] < true[i + 1] else i + 1        # the nearer beam sees some of the far surface
            a = rng.uniform(0.0, 1.0)
            meas[j] = (1 - a) * true[j] + a * max(true[i], true[i + 1])
            mix[j] = True
        cos_inc = np.abs(np.sum(nrm * dirs, axis=1))
        grazing = (cos_inc < math.cos(math.radians(84))) & (rng.random(len(true)) < 0.6)
        meas = np.round(meas)
        out = meas.astype(np.float32)
        out[~np.isfinite(true) | (meas > URG_RANGE_MM[1])] = np.inf
        out[(meas < URG_RANGE_MM[0]) & np.isfinite(meas)] = -np.inf
        out[grazing & ~mix] = np.nan
        codes = np.zeros(len(out), np.uint16)
        codes[np.isinf(out) & (out > 0)] = 0
        codes[np.isnan(out)] = 7
        stamp = T0_NS + round(t_start * 1e9)
        return LaserScan(stamp, frame, float(angles[0]), 2 * math.pi / URG_STEPS_PER_REV, out,
                         URG_RANGE_MM[0], URG_RANGE_MM[1], URG_STEP_S, 0.1, seq=seq,
                         device_time_ms=int(t_start * 1000) % (1 << 24))

    # ---- cameras
    def stereo(self, t: float, seq: int, size: tuple[int, int] = QVGA) -> StereoFramePair:
        k = camera_matrix(size)
        w, h = size
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        rays_cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u, float)], -1)
        rays_cam = rays_cam.reshape(-1, 3)
        rays_cam /= np.linalg.norm(rays_cam, axis=1, keepdims=True)
        r_h, p_h = self.traj.pose(np.array([t]))
        hand = self.hand(t) if self.hand else None
        angles_now = self.door_angle(t) if self.door_angle else None
        images = []
        for cam in ("camera_left", "camera_right"):
            r_e, t_e = _extrinsic(cam, False)
            origin = p_h[0] + r_h[0] @ t_e
            dirs = rays_cam @ (r_h[0] @ r_e).T
            dist, obj, nrm = cast(self.scene, np.broadcast_to(origin, dirs.shape).copy(), dirs, hand,
                                  angles_now)
            base = np.array([OBJ_COLORS[int(c)] for c in range(11)], float)[obj]
            hit = origin + np.where(np.isfinite(dist), dist, 0)[:, None] * dirs
            shade = np.where(np.linalg.norm(nrm, axis=1) > 0.5, np.abs(np.sum(nrm * dirs, axis=1)), 0.8)
            # spheres/capsules have no normal from the caster: shade them by a fake round profile
            round_obj = (obj == OBJ_SKIN) | (obj == OBJ_SLEEVE) | (obj == OBJ_KNOB)
            shade = np.where(round_obj, 0.85, shade)
            texture = 1.0 + 0.04 * np.sin(hit[:, 0] / 37.0) * np.cos(hit[:, 1] / 29.0 + hit[:, 2] / 41.0)
            img = base * (0.45 + 0.55 * shade)[:, None] * texture[:, None]
            img += self.rng.normal(0, 2.0, img.shape)
            images.append(np.clip(img, 0, 255).astype(np.uint8).reshape(h, w, 3))
        stamp = T0_NS + round(t * 1e9)
        return StereoFramePair(stamp, images[0], images[1], "rgb8", seq=seq)

    def camera_infos(self, size: tuple[int, int] = QVGA) -> list[CameraInfo]:
        k = camera_matrix(size)
        out = []
        for cam, tx in (("camera_left", 0.0), ("camera_right", -k[0, 0] * BASELINE_MM / 1000)):
            p = (k[0, 0], 0.0, k[0, 2], tx, 0.0, k[1, 1], k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0)
            out.append(CameraInfo(T0_NS, cam, size[0], size[1], "plumb_bob", (0.0,) * 5,
                                  tuple(float(x) for x in k.reshape(-1)), p=p))
        return out

    # ---- the whole recording
    def record(self, laser_frames: tuple[str, ...] = ("laser_horizontal", "laser_vertical"),
               stereo_times: tuple[float, float] | None = None, stereo_fps: float = 10.0,
               pose_rate_hz: float = 50.0, include_tf: bool = True, include_imu: bool = True
               ) -> list[tuple[str, Any, int]]:
        msgs: list[tuple[str, Any, int]] = []
        msgs.append(("/tf_static", _static_batch(self.tilted), T0_NS))
        dur = self.traj.duration_s
        pt = np.arange(0.0, dur + 1e-9, 1.0 / pose_rate_hz)
        r_est, p_est = self.estimated_world_pose(pt)
        r_true, p_true = self.true_world_pose(pt)
        r_imu_e, _ = _extrinsic("imu", False)
        for i, t in enumerate(pt):
            stamp = T0_NS + round(t * 1e9)
            q = Rotation.from_matrix(r_est[i]).as_quat()
            qt = tuple(float(x) for x in q)
            if include_tf:
                msgs.append(("/tf", TransformBatch((FrameTransform(
                    stamp, "world", "head", tuple(float(x) / 1000 for x in p_est[i]), qt),)),  # type: ignore[arg-type]
                    stamp))
            if include_imu:
                qi = Rotation.from_matrix(r_est[i] @ r_imu_e).as_quat()
                msgs.append(("/imu/data", ImuSample(stamp, "imu", (0.0, 0.0, 9.81), (0.0, 0.0, 0.0), seq=i,
                                                    orientation_xyzw=tuple(float(x) for x in qi)), stamp))  # type: ignore[arg-type]
            msgs.append(("/ground_truth/pose", PoseStamped(
                stamp, "world", tuple(float(x) / 1000 for x in p_true[i]),  # type: ignore[arg-type]
                tuple(float(x) for x in Rotation.from_matrix(r_true[i]).as_quat())), stamp))  # type: ignore[arg-type]
        for k, frame in enumerate(laser_frames):
            phase = 0.05 * k
            for j, t in enumerate(np.arange(phase, dur - 0.1, 0.1)):
                scan = self.scan(frame, float(t), j)
                topic = "/laser/horizontal/scan" if frame == "laser_horizontal" else "/laser/vertical/scan"
                msgs.append((topic, scan, scan.stamp_ns + 100_000_000))
        if stereo_times is not None:
            for info in self.camera_infos():
                topic = "/stereo/left/camera_info" if info.frame_id == "camera_left" else \
                    "/stereo/right/camera_info"
                msgs.append((topic, info, T0_NS))
            for j, t in enumerate(np.arange(stereo_times[0], stereo_times[1], 1.0 / stereo_fps)):
                pair = self.stereo(float(t), j)
                msgs.append(("/stereo", pair, pair.stamp_ns + 30_000_000))
        msgs.sort(key=lambda m: m[2])
        return msgs


# --------------------------------------------------------------------------- session scripts


def _smooth_steps(t: np.ndarray, times: list[float], values: list[float]) -> np.ndarray:
    """Piecewise: hold values[i] until times[2i], then move smoothly (cosine) to values[i+1] by times[2i+1]."""
    out = np.full_like(t, values[0], dtype=float)
    for i in range(len(values) - 1):
        a, b = times[2 * i], times[2 * i + 1]
        s = np.clip((t - a) / (b - a), 0.0, 1.0)
        s = 0.5 - 0.5 * np.cos(np.pi * s)
        out = np.where(t >= a, values[i] + (values[i + 1] - values[i]) * s, out)
    return out


def random_room_scene(rng: np.random.Generator, size_mm: tuple[float, float] | None = None,
                      furniture: int = 3) -> Scene:
    if size_mm is None:
        size_mm = (float(rng.uniform(3000, 9800)), float(rng.uniform(2600, 7000)))
    w, d = size_mm
    scene = Scene((w, d, float(rng.uniform(2400, 2900))))
    walls = list(WALLS)
    for _ in range(furniture):
        wall = walls[int(rng.integers(4))]
        length = w if wall[0] == "y" else d
        fw = float(rng.uniform(400, min(1800, 0.35 * length)))
        depth = float(rng.uniform(300, 600))
        pos = float(rng.uniform(0.1 * length, 0.9 * length - fw))
        height = float(rng.uniform(1700, 2200))
        if wall == "y0":
            c, half = (pos + fw / 2, depth / 2), (fw / 2, depth / 2)
        elif wall == "y1":
            c, half = (pos + fw / 2, d - depth / 2), (fw / 2, depth / 2)
        elif wall == "x0":
            c, half = (depth / 2, pos + fw / 2), (depth / 2, fw / 2)
        else:
            c, half = (w - depth / 2, pos + fw / 2), (depth / 2, fw / 2)
        scene.furniture.append(Box(np.array([c[0], c[1], height / 2]), np.array([half[0], half[1], height / 2]),
                                   0.0, (70, 110, 150), f"shelf_{wall}"))
    # a low cabinet and a tall free-standing plant/column somewhere inside
    cx, cy = rng.uniform(0.25 * w, 0.75 * w), rng.uniform(0.2 * d, 0.35 * d)
    scene.furniture.append(Box(np.array([cx, cy, 400.0]), np.array([300.0, 200.0, 400.0]),
                               float(rng.uniform(0, 3)), (90, 70, 60), "cabinet"))
    return scene


def room_session(rng: np.random.Generator, scene: Scene, room_yaw_deg: float | None = None,
                 errors: PoseErrors | None = None, turns: int = 4, hold_s: float = 1.2,
                 turn_s: float = 1.4, noise_scale: float = 1.0) -> Recording:
    """The wearer stands near the middle and turns to face each wall (paper V-A)."""
    w, d, _ = scene.size_mm
    stand = np.array([w / 2 + rng.uniform(-0.1, 0.1) * w, d / 2 + rng.uniform(-0.1, 0.1) * d, 1490.0])
    yaw0 = float(rng.uniform(-np.pi, np.pi))
    direction = 1.0 if rng.random() < 0.5 else -1.0
    times, values = [], [yaw0]
    t = hold_s
    for k in range(turns):
        times += [t, t + turn_s]
        values.append(yaw0 + direction * (k + 1) * np.pi / 2)
        t += turn_s + hold_s
    duration = t
    motion = sway(rng, (2.0, 3.0, 2.0))
    pitch0 = float(rng.uniform(-4, 4))

    def ypr(tt: np.ndarray) -> np.ndarray:
        yaw = _smooth_steps(tt, times, values)
        s = motion(tt)
        return np.column_stack([yaw + s[:, 0], np.deg2rad(pitch0) + s[:, 1], s[:, 2]])

    body = wander(rng, (20.0, 20.0, 5.0), 0.05, 0.4)

    def neck(tt: np.ndarray) -> np.ndarray:
        return stand + body(tt)

    traj = Trajectory(neck, ypr, duration)
    yaw = float(rng.uniform(-40, 40)) if room_yaw_deg is None else room_yaw_deg
    rig = SyntheticRig(scene, traj, rng, yaw, errors, noise_scale)
    msgs = rig.record(laser_frames=("laser_horizontal", "laser_vertical"))
    truth = {"mode": "room", "size_mm": [w, d], "yaw_deg": yaw, "height_mm": scene.size_mm[2]}
    return Recording(msgs, truth, scene, rig.room_to_world_matrix())


def door_scene(rng: np.random.Generator, size_mm: tuple[float, float] | None = None,
               wall: str | None = None, hinge: str | None = None, swing: str | None = None,
               width_mm: float | None = None) -> Scene:
    scene = random_room_scene(rng, size_mm, furniture=1)
    w, d, _ = scene.size_mm
    wall = wall or WALLS[int(rng.integers(4))]
    length = w if wall[0] == "y" else d
    width = float(width_mm if width_mm is not None else rng.uniform(700, 1000))
    offset = float(rng.uniform(350, length - width - 350))
    door = Door(wall, offset, width, float(rng.uniform(1950, min(2350, scene.size_mm[2] - 150))),
                float(rng.uniform(850, 1100)), hinge or ("low" if rng.random() < 0.5 else "high"),
                swing or ("in" if rng.random() < 0.6 else "out"))
    scene.doors.append(door)
    # keep furniture away from the door's wall
    scene.furniture = [f for f in scene.furniture if not f.name.endswith(wall)]
    return scene


def door_session(rng: np.random.Generator, scene: Scene, room_yaw_deg: float | None = None,
                 errors: PoseErrors | None = None, open_deg: float | None = None, opened: bool = True,
                 with_stereo: bool = True, noise_scale: float = 1.0) -> Recording:
    """Walk up to the door, open it by the knob (hand visible), step back and face the opening."""
    door = scene.doors[0]
    final = float(open_deg if open_deg is not None else rng.uniform(80, 100)) if opened else 0.0
    release = min(final, 75.0 if door.swing == "in" else 45.0)
    # where to stand while opening: in front of the knob side, outside the leaf's sweep
    free_a = door.offset_mm + (door.width_mm if door.hinge == "low" else 0.0)
    side = 1.0 if door.hinge == "low" else -1.0
    open_stand = scene.door_point(door, free_a + side * 250.0,
                                  (door.width_mm + 150.0) if door.swing == "in" else 520.0, 1490.0)
    centre_a = door.offset_mm + door.width_mm / 2
    face_stand = scene.door_point(door, centre_a + rng.uniform(-120, 120), rng.uniform(1300, 1900), 1490.0)
    approach = scene.door_point(door, centre_a + rng.uniform(-300, 300), 2600.0, 1490.0)
    t_walk, t_reach, t_open, t_release, t_back, t_end = 1.5, 2.3, 4.6, 5.0, 6.8, 9.8
    motion = sway(rng, (1.5, 2.0, 1.5))

    def door_angle_at(t: float) -> float:
        if not opened:
            return 0.0
        if t < t_reach:
            return 0.0
        if t < t_open:
            return release * 0.5 * (1 - math.cos(math.pi * (t - t_reach) / (t_open - t_reach)))
        if t < t_release:
            return release
        return release + (final - release) * min(1.0, (t - t_release) / 0.8)

    def knob_at(t: float) -> np.ndarray:
        return scene.leaf(door, door_angle_at(t))[1]

    def neck_at(tt: np.ndarray) -> np.ndarray:
        out = np.empty((len(tt), 3))
        for i, t in enumerate(tt):
            if t < t_walk:
                a = 0.5 - 0.5 * math.cos(math.pi * t / t_walk)
                out[i] = approach + (open_stand - approach) * a
            elif t < t_release:
                out[i] = open_stand
            elif t < t_back:
                a = 0.5 - 0.5 * math.cos(math.pi * (t - t_release) / (t_back - t_release))
                out[i] = open_stand + (face_stand - open_stand) * a
            else:
                out[i] = face_stand
        return out

    target_face = scene.door_point(door, centre_a, 0.0, 1490.0)

    def ypr(tt: np.ndarray) -> np.ndarray:
        neck = neck_at(tt)
        out = np.empty((len(tt), 3))
        s = motion(tt)
        for i, t in enumerate(tt):
            look = knob_at(t) if (t_walk * 0.6 <= t < t_release) else target_face
            v = look - neck[i] - np.array([0, 0, 110.0])
            yaw = math.atan2(v[1], v[0])
            pitch = -math.atan2(v[2], math.hypot(v[0], v[1])) if t < t_release else 0.0
            if t >= t_release:
                pitch = math.radians(2.0)
            out[i] = (yaw + s[i, 0], pitch + s[i, 1], s[i, 2])
        return out

    traj = Trajectory(neck_at, ypr, t_end)

    def hand_at(t: float) -> Hand | None:
        if not opened or t < t_walk or t > t_release + 0.3:
            return None
        r, p = traj.pose(np.array([t]))
        shoulder = p[0] + r[0] @ np.array([-120.0, -190.0, -270.0])
        knob = knob_at(min(t, t_release))
        if t < t_reach:   # reaching: from a rest position below the shoulder to the knob
            rest = shoulder + r[0] @ np.array([350.0, 0.0, -250.0])
            a = (t - t_walk) / (t_reach - t_walk)
            fist = rest + (knob - rest) * (0.5 - 0.5 * math.cos(math.pi * a))
        elif t <= t_release:
            fist = knob
        else:              # withdrawing
            fist = knob + (shoulder - knob) * min(1.0, (t - t_release) / 0.6) * 0.5
        mid = 0.5 * (fist + shoulder) + np.array([0.0, 0.0, -90.0])
        return Hand(fist, mid, shoulder)

    yaw = float(rng.uniform(-40, 40)) if room_yaw_deg is None else room_yaw_deg
    rig = SyntheticRig(scene, traj, rng, yaw, errors, noise_scale, hand=hand_at,
                       door_angle=lambda t: {0: door_angle_at(t)})
    msgs = rig.record(stereo_times=(t_walk, t_release + 0.4) if with_stereo else None)
    door.open_deg = final
    truth = {"mode": "door", "width_mm": door.width_mm, "height_mm": door.height_mm,
             "knob_height_mm": door.knob_height_mm, "wall": door.wall, "offset_mm": door.offset_mm,
             "hinge": door.hinge, "swing": door.swing, "open_deg": final,
             "room": {"size_mm": list(scene.size_mm[:2]), "yaw_deg": yaw}}
    return Recording(msgs, truth, scene, rig.room_to_world_matrix())


def table_scene(rng: np.random.Generator, size_mm: tuple[float, float] | None = None,
                height_mm: float | None = None) -> Scene:
    scene = random_room_scene(rng, (float(rng.uniform(5000, 8000)), float(rng.uniform(4500, 6500))),
                              furniture=2)
    scene.furniture = [f for f in scene.furniture if f.name != "cabinet"]
    w, d, _ = scene.size_mm
    a, b = size_mm if size_mm is not None else (float(rng.uniform(700, 1800)), float(rng.uniform(500, 1000)))
    table = Table((w / 2 + rng.uniform(-300, 300), d / 2 + rng.uniform(-200, 200)), (a, b),
                  float(height_mm if height_mm is not None else rng.uniform(650, 780)),
                  float(rng.uniform(-30, 30)))
    scene.tables.append(table)
    return scene


def table_session(rng: np.random.Generator, scene: Scene, room_yaw_deg: float | None = None,
                  errors: PoseErrors | None = None, tilted_laser: bool = False, noise_scale: float = 1.0,
                  speed_mps: float | None = None) -> Recording:
    """Walk along the table's long side from a base to an end position, looking at the top (paper V-B)."""
    table = scene.tables[0]
    a, b = table.size_mm
    yaw = math.radians(table.yaw_deg)
    along = np.array([math.cos(yaw), math.sin(yaw)])
    across = np.array([-math.sin(yaw), math.cos(yaw)])
    centre = np.asarray(table.center_mm)
    dist = b / 2 + float(rng.uniform(450, 700))
    side = -1.0 if rng.random() < 0.5 else 1.0
    start2 = centre + side * dist * across - (a / 2 + 250) * along
    end2 = centre + side * dist * across + (a / 2 + 250) * along
    speed = float(speed_mps if speed_mps is not None else rng.uniform(0.25, 0.45)) * 1000
    walk_s = float(np.linalg.norm(end2 - start2)) / speed
    t_hold = 1.0
    duration = walk_s + 2 * t_hold
    motion = sway(rng, (2.0, 2.0, 1.5))
    pitch = math.radians(float(rng.uniform(25, 38))) if not tilted_laser else math.radians(float(rng.uniform(5, 15)))
    face = math.atan2(-side * across[1], -side * across[0])

    def neck(tt: np.ndarray) -> np.ndarray:
        s = np.clip((tt - t_hold) / walk_s, 0, 1)
        p2 = start2[None] + s[:, None] * (end2 - start2)[None]
        bob = 15 * np.sin(2 * np.pi * 1.8 * tt) * ((tt > t_hold) & (tt < t_hold + walk_s))
        return np.column_stack([p2, 1490.0 + bob])

    def ypr(tt: np.ndarray) -> np.ndarray:
        s = motion(tt)
        return np.column_stack([face + s[:, 0], pitch + s[:, 1], s[:, 2]])

    traj = Trajectory(neck, ypr, duration)
    ryaw = float(rng.uniform(-40, 40)) if room_yaw_deg is None else room_yaw_deg
    rig = SyntheticRig(scene, traj, rng, ryaw, errors, noise_scale, tilted_second_laser=tilted_laser)
    msgs = rig.record()
    c_world = rig.room_to_world_pts(np.array([centre[0], centre[1], 0.0]))
    truth = {"mode": "table", "size_mm": [a, b], "height_mm": table.height_mm,
             "center_mm": [float(c_world[0]), float(c_world[1])],
             "yaw_deg": table.yaw_deg + ryaw}
    return Recording(msgs, truth, scene, rig.room_to_world_matrix())
