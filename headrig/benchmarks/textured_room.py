"""A small ray-cast renderer of textured boxes, a walking head trajectory and its IMU, for VO tests.

Exact ground truth for visual odometry without the full simulator: axis-aligned textured rectangles
(a room's walls, floor and ceiling, plus furniture-sized boxes inside) seen by an ideal rectified stereo
pair. Per pixel the nearest rectangle hit along the ray wins (a z-buffer over rectangles), and its
texture is sampled from one atlas with a single ``cv2.remap``. Textures are band-limited multi-octave
noise, so KLT sees corners at every pyramid level and nothing aliases badly.

The head walks a smooth closed loop inside the room, turning its head left-right and nodding as a
person looks around; the IMU (gyro + accelerometer, with noise and bias) is sampled from the same
trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from headrig.fusion.transforms import RigidTransform
from headrig.messages import ImuSample

GRAVITY_MPS2 = 9.80665

#: camera_left optical frame (z forward, x right, y down) expressed in head (x forward, y left, z up)
R_HEAD_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Rect:
    """An axis-aligned textured rectangle ``origin + a·u + b·v``, a ∈ [0, size_u], b ∈ [0, size_v] (m);
    ``u`` and ``v`` are unit coordinate axes."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    size_u: float
    size_v: float

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.u, self.v)
        return n / np.linalg.norm(n)


def _box_faces(lo: np.ndarray, hi: np.ndarray, inward: bool) -> list[Rect]:
    """Six faces of an axis-aligned box (normals pointing in or out; floor of furniture omitted)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    ex, ey, ez = np.eye(3)
    faces = [
        Rect(lo, ex, ey, size[0], size[1]),                        # bottom (z = lo)
        Rect(np.array([lo[0], lo[1], hi[2]]), ex, ey, size[0], size[1]),  # top
        Rect(lo, ex, ez, size[0], size[2]),                        # y = lo
        Rect(np.array([lo[0], hi[1], lo[2]]), ex, ez, size[0], size[2]),  # y = hi
        Rect(lo, ey, ez, size[1], size[2]),                        # x = lo
        Rect(np.array([hi[0], lo[1], lo[2]]), ey, ez, size[1], size[2]),  # x = hi
    ]
    return faces if inward else faces[1:]


def _texture(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Band-limited multi-octave noise with a few sharp-edged blobs, uint8."""
    out = np.zeros((height, width), np.float32)
    for octave, weight in ((1, 1.0), (2, 0.8), (4, 0.6), (8, 0.5), (16, 0.4)):
        h, w = max(2, height // octave), max(2, width // octave)
        noise = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 1.2)
        out += weight * cv2.resize(noise, (width, height), interpolation=cv2.INTER_CUBIC)
    blobs = np.zeros_like(out)
    for _ in range(max(1, width * height // 4000)):
        c = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        r = int(rng.integers(3, 12))
        cv2.circle(blobs, c, r, float(rng.choice([-1.5, 1.5])), -1)
    out += cv2.GaussianBlur(blobs, (0, 0), 1.0)
    out = (out - out.mean()) / (out.std() + 1e-6)
    return np.clip(128 + 40 * out, 0, 255).astype(np.uint8)


class TexturedScene:
    """Rectangles with textures in one atlas; renders ideal pinhole images from any camera pose."""

    def __init__(self, rects: list[Rect], seed: int, texel_m: float = 0.01) -> None:
        self.rects = rects
        self.texel_m = texel_m
        rng = np.random.default_rng(seed)
        textures = [_texture(rng, max(8, math.ceil(r.size_u / texel_m) + 2),
                             max(8, math.ceil(r.size_v / texel_m) + 2)) for r in rects]
        # pack into an atlas: one row per texture (simple, and a remap can address it)
        width = max(t.shape[1] for t in textures)
        self._offsets_y = np.cumsum([0] + [t.shape[0] for t in textures[:-1]]).astype(np.float32)
        atlas = np.zeros((sum(t.shape[0] for t in textures), width), np.uint8)
        for t, y0 in zip(textures, self._offsets_y):
            atlas[int(y0):int(y0) + t.shape[0], :t.shape[1]] = t
        self.atlas = atlas

    def render(self, k: np.ndarray, width: int, height: int, t_world_camera: RigidTransform,
               depth_out: np.ndarray | None = None) -> np.ndarray:
        """mono8 image of the camera with intrinsics ``k`` (optical frame) at ``t_world_camera``;
        ``depth_out`` (H×W float32), if given, receives each pixel's depth (optical z, m)."""
        key = (width, height, float(k[0, 0]), float(k[0, 2]), float(k[1, 2]))
        if getattr(self, "_ray_key", None) != key:
            u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
            self._rays_cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)])
            self._ray_key = key
        rot = t_world_camera.rotation.astype(np.float32)
        # world ray components, each H×W (contiguous planes are much faster than an H×W×3 array)
        rays = [rot[i, 0] * self._rays_cam[0] + rot[i, 1] * self._rays_cam[1] + rot[i, 2] for i in range(3)]
        c = t_world_camera.translation.astype(np.float32)
        best_t = np.full((height, width), np.inf, np.float32)
        map_x = np.zeros((height, width), np.float32)
        map_y = np.zeros((height, width), np.float32)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for i, r in enumerate(self.rects):
                axis = int(np.argmax(np.abs(r.normal)))
                au = int(np.argmax(np.abs(r.u)))
                av = int(np.argmax(np.abs(r.v)))
                t = (np.float32(r.origin[axis]) - c[axis]) / rays[axis]
                a = c[au] - np.float32(r.origin[au]) + t * rays[au]
                b = c[av] - np.float32(r.origin[av]) + t * rays[av]
                ok = (t > 0.05) & (t < best_t) & (a >= 0) & (a <= r.size_u) & (b >= 0) & (b <= r.size_v)
                np.copyto(best_t, t, where=ok)
                np.copyto(map_x, a * np.float32(1.0 / self.texel_m) + 1.0, where=ok)
                np.copyto(map_y, b * np.float32(1.0 / self.texel_m) + (1.0 + self._offsets_y[i]), where=ok)
        if depth_out is not None:
            depth_out[...] = best_t  # rays have unit optical z, so the ray parameter is the depth
        return cv2.remap(self.atlas, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def room_scene(name: str, seed: int) -> tuple[TexturedScene, np.ndarray, np.ndarray]:
    """``(scene, room_lo, room_hi)`` for a named layout: ``"room"`` (6×5×2.6 m, two boxes) or
    ``"hall"`` (10×5×3 m, two pillars the walk passes about 1 m from, a low cabinet)."""
    if name == "room":
        lo, hi = np.array([0.0, 0.0, 0.0]), np.array([6.0, 5.0, 2.6])
        furniture = [(np.array([0.3, 0.3, 0.0]), np.array([1.1, 1.5, 0.8])),
                     (np.array([4.6, 3.8, 0.0]), np.array([5.7, 4.7, 1.9]))]
    elif name == "hall":
        lo, hi = np.array([0.0, 0.0, 0.0]), np.array([10.0, 5.0, 3.0])
        furniture = [(np.array([3.2, 2.3, 0.0]), np.array([3.6, 2.7, 3.0])),
                     (np.array([6.4, 2.3, 0.0]), np.array([6.8, 2.7, 3.0])),
                     (np.array([0.2, 4.2, 0.0]), np.array([1.4, 4.8, 0.9]))]
    else:
        raise ValueError(f"unknown scene {name!r} (known: room, hall)")
    rects = _box_faces(lo, hi, inward=True)
    for f_lo, f_hi in furniture:
        rects += _box_faces(f_lo, f_hi, inward=False)
    return TexturedScene(rects, seed), lo, hi


# --------------------------------------------------------------------------- trajectory


@dataclass(frozen=True)
class WalkTrajectory:
    """A smooth head trajectory (world ENU, head x forward) sampled densely; evaluate at any time."""

    duration_s: float
    _pos: CubicSpline
    _rotations: Rotation
    _times: np.ndarray

    def pose(self, t_s: float) -> RigidTransform:
        """The head pose; before t = 0 the person stands still at the starting pose."""
        t_s = max(t_s, 0.0)
        i = int(np.clip(np.searchsorted(self._times, t_s) - 1, 0, len(self._times) - 2))
        a = (t_s - self._times[i]) / (self._times[i + 1] - self._times[i])
        r0, r1 = self._rotations[i], self._rotations[i + 1]
        rot = r0 * Rotation.from_rotvec(a * (r0.inv() * r1).as_rotvec())
        return RigidTransform(rot.as_matrix(), np.asarray(self._pos(t_s)))

    def velocity(self, t_s: float) -> np.ndarray:
        return np.asarray(self._pos(t_s, 1)) if t_s >= 0 else np.zeros(3)

    def acceleration(self, t_s: float) -> np.ndarray:
        return np.asarray(self._pos(t_s, 2)) if t_s >= 0 else np.zeros(3)

    def angular_velocity_body(self, t_s: float) -> np.ndarray:
        """Head-frame angular rate (rad/s)."""
        if t_s < 0:
            return np.zeros(3)
        dt = 1e-3
        r0 = Rotation.from_matrix(self.pose(t_s - dt).rotation)
        r1 = Rotation.from_matrix(self.pose(t_s + dt).rotation)
        return (r0.inv() * r1).as_rotvec() / (2 * dt)

    def path_length_m(self) -> float:
        t = np.linspace(0, self.duration_s, 2000)
        p = self._pos(t)
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def walk_trajectory(lo: np.ndarray, hi: np.ndarray, seed: int, duration_s: float = 20.0,
                    speed_mps: float = 1.1, head_turn_deg: float = 30.0, glance_deg: float = 50.0,
                    glance_every_s: float = 4.0, glance_duration_s: float = 0.8) -> WalkTrajectory:
    """A person walking a loop about 1.2 m inside the room, looking around as they go.

    Heading follows the path; the head adds a slow left-right look (±``head_turn_deg`` at ~0.2 Hz),
    quick glances (``glance_deg`` out and back within ``glance_duration_s`` every ``glance_every_s``:
    peaks near 200 °/s, as when someone turns to look at a sound), a nod (±8°), a little roll, a 2 cm
    step bob at 1.8 Hz and a 1.6 m eye height.
    """
    rng = np.random.default_rng(seed)
    centre = (lo[:2] + hi[:2]) / 2
    radii = (hi[:2] - lo[:2]) / 2 - 1.2
    phase0 = rng.uniform(0, 2 * np.pi)
    direction = rng.choice([-1.0, 1.0])
    # an ellipse with a gentle third-harmonic wobble, walked at (nearly) constant speed: tabulate the
    # arc length over the curve parameter and invert it
    wobble = rng.uniform(0.05, 0.12)
    theta = np.linspace(0.0, 2 * np.pi * 4, 20001)
    radius_scale = 1.0 + wobble * np.cos(3 * theta + rng.uniform(0, 2 * np.pi))
    curve = centre + np.column_stack([radii[0] * np.cos(theta), radii[1] * np.sin(theta)]) * radius_scale[:, None]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    times = np.linspace(0.0, duration_s, int(duration_s * 200) + 1)
    speed = speed_mps * (1.0 + 0.1 * np.sin(2 * np.pi * 0.13 * times + rng.uniform(0, 2 * np.pi)))
    walked = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(times))])
    start = arc[np.searchsorted(theta, phase0)]
    s_along = start + direction * walked
    s_along = np.mod(s_along, arc[-1] / 4) + arc[-1] / 4  # stay inside the tabulated turns
    xy = np.column_stack([np.interp(s_along, arc, curve[:, 0]), np.interp(s_along, arc, curve[:, 1])])
    f_look = rng.uniform(0.15, 0.25)
    f_nod = rng.uniform(0.1, 0.2)
    ph = rng.uniform(0, 2 * np.pi, 4)
    z = 1.6 + 0.02 * np.sin(2 * np.pi * 1.8 * times + ph[0])
    pos = np.column_stack([xy, z])
    spline = CubicSpline(times, pos)
    vel = spline(times, 1)
    heading = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
    heading = np.convolve(np.pad(heading, 50, mode="edge"), np.ones(101) / 101, mode="valid")
    yaw = heading + np.radians(head_turn_deg) * np.sin(2 * np.pi * f_look * times + ph[1])
    if glance_deg > 0 and glance_every_s > 0:
        for start_s in np.arange(rng.uniform(1.0, glance_every_s), duration_s, glance_every_s):
            # a raised-cosine bump: out and back, smooth at both ends
            x = (times - start_s) / glance_duration_s
            bump = np.where((x >= 0) & (x <= 1), 0.5 * (1 - np.cos(2 * np.pi * np.clip(x, 0, 1))), 0.0)
            yaw = yaw + rng.choice([-1.0, 1.0]) * np.radians(glance_deg) * bump
    pitch = np.radians(8.0) * np.sin(2 * np.pi * f_nod * times + ph[2]) + np.radians(5.0)  # looks a bit down
    roll = np.radians(3.0) * np.sin(2 * np.pi * 0.9 * times + ph[3])
    rotations = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    return WalkTrajectory(duration_s, spline, rotations, times)


# --------------------------------------------------------------------------- IMU


@dataclass(frozen=True)
class ImuModel:
    rate_hz: float = 125.0
    gyro_noise_radps: float = 0.003
    gyro_bias_radps: float = 0.005
    accel_noise_mps2: float = 0.03


def imu_samples(traj: WalkTrajectory, seed: int, model: ImuModel = ImuModel(),
                t_head_imu: RigidTransform | None = None, t0_ns: int = 0,
                lead_in_s: float = 1.0) -> list[ImuSample]:
    """IMU readings along the trajectory (IMU frame = head frame unless ``t_head_imu`` is given),
    starting ``lead_in_s`` before t = 0 while the person still stands (the IMU runs before the cameras)."""
    rng = np.random.default_rng(seed + 1000)
    r_head_imu = np.eye(3) if t_head_imu is None else t_head_imu.rotation
    bias = rng.normal(size=3)
    bias *= model.gyro_bias_radps / np.linalg.norm(bias)
    out = []
    first = -round(lead_in_s * model.rate_hz)
    n = int(traj.duration_s * model.rate_hz)
    for k in range(first, n + 1):
        t = k / model.rate_hz
        pose = traj.pose(t)
        omega_head = traj.angular_velocity_body(t)
        accel_world = traj.acceleration(t) + np.array([0.0, 0.0, GRAVITY_MPS2])
        accel_head = pose.rotation.T @ accel_world
        gyro = r_head_imu.T @ omega_head + bias + rng.normal(scale=model.gyro_noise_radps, size=3)
        accel = r_head_imu.T @ accel_head + rng.normal(scale=model.accel_noise_mps2, size=3)
        out.append(ImuSample(t0_ns + round(t * 1e9), "imu", tuple(accel.tolist()), tuple(gyro.tolist()),
                             seq=k - first))
    return out


# --------------------------------------------------------------------------- sequences


@dataclass(frozen=True)
class StereoRig:
    width: int
    height: int
    hfov_deg: float = 81.2
    baseline_m: float = 0.09
    #: left camera on the head: 8 cm forward, half the baseline to the left, 5 cm up
    camera_offset_m: tuple[float, float, float] = (0.08, 0.045, 0.05)

    @property
    def k(self) -> np.ndarray:
        f = (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        return np.array([[f, 0, (self.width - 1) / 2], [0, f, (self.height - 1) / 2], [0, 0, 1.0]])

    @property
    def t_head_camera(self) -> RigidTransform:
        return RigidTransform(R_HEAD_OPTICAL, np.asarray(self.camera_offset_m, float))

    @property
    def t_left_right(self) -> RigidTransform:
        return RigidTransform(np.eye(3), np.array([self.baseline_m, 0.0, 0.0]))


@dataclass(frozen=True)
class StereoFrame:
    stamp_ns: int
    left: np.ndarray
    right: np.ndarray
    pose_world_head: RigidTransform


def stereo_frames(scene: TexturedScene, traj: WalkTrajectory, rig: StereoRig, fps: float,
                  t0_ns: int = 0, duration_s: float | None = None) -> Iterator[StereoFrame]:
    """Render the stereo pair at ``fps`` along the trajectory."""
    n = int((duration_s or traj.duration_s) * fps)
    k = rig.k
    for i in range(n):
        t = i / fps
        head = traj.pose(t)
        cam_left = head @ rig.t_head_camera
        cam_right = cam_left @ rig.t_left_right
        yield StereoFrame(t0_ns + round(t * 1e9), scene.render(k, rig.width, rig.height, cam_left),
                          scene.render(k, rig.width, rig.height, cam_right), head)
