"""Ray-cast test scenes for the point-cloud modelers (chair, furniture cube, hand-held box and cylinder).

A small numpy ray caster renders colour stereo pairs (and the true depth) of scenes made of boxes,
capped cylinders and rectangles (floor, walls) with shading and a random cell texture, so edges come out
of Canny exactly as they would from a camera. Scene builders place an object of given size and pose in a
room, plus a skin-coloured hand that hides part of a hand-held object, and return the ground truth.

Tests and ``headrig bench modelers`` use this to check the modelers across sizes, poses and seeds. It is a
fixture generator, not the rig simulator (``headrig.sim``), which renders complete scenes behind the real
drivers.

Units: millimetres; world frame ENU (z up, floor at z = 0); cameras in optical convention.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from headrig.fusion.transforms import RigidTransform
from headrig.messages import (
    CameraInfo,
    DepthImage,
    FrameTransform,
    StereoFramePair,
    TransformBatch,
)

RGB = tuple[int, ...]

#: head → left camera optical frame (x right, y down, z forward) rotation, REP-103 head (x fwd, y left).
R_HEAD_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
SKIN_RGB = (214, 160, 128)


# --------------------------------------------------------------------------- primitives


@dataclass
class Box:
    """An oriented box: ``rotation`` columns are its axes in the world, ``size_mm`` its full extents."""

    center_mm: np.ndarray
    rotation: np.ndarray
    size_mm: np.ndarray
    color_rgb: RGB
    texture_mm: float = 0.0
    name: str = "box"

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.center_mm, float), float(np.linalg.norm(self.size_mm) / 2)

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = np.asarray(self.rotation, float)
        o = (origin - self.center_mm) @ r
        d = dirs @ r
        half = np.asarray(self.size_mm, float) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-half - o) * inv
            t2 = (half - o) * inv
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        tmin = np.where(np.isnan(tmin), -np.inf, tmin)
        tmax = np.where(np.isnan(tmax), np.inf, tmax)
        near = tmin.max(axis=1)
        far = tmax.min(axis=1)
        axis = tmin.argmax(axis=1)
        hit = (far >= near) & (near > 1e-6)
        t = np.where(hit, near, np.inf)
        rows = np.arange(len(d))
        normal_local = np.zeros_like(d)
        normal_local[rows, axis] = -np.sign(d[rows, axis])
        normal = normal_local @ r.T
        p = o + d * np.where(np.isfinite(t), t, 0.0)[:, None]
        uv = np.where(axis[:, None] == 0, p[:, [1, 2]], np.where(axis[:, None] == 1, p[:, [0, 2]], p[:, [0, 1]]))
        uv = uv + axis[:, None] * 1000.0  # different faces, different texture cells
        return t, normal, uv


@dataclass
class Cylinder:
    """A capped cylinder standing on ``base_mm`` along the unit ``axis``."""

    base_mm: np.ndarray
    axis: np.ndarray
    radius_mm: float
    height_mm: float
    color_rgb: RGB
    texture_mm: float = 0.0
    name: str = "cylinder"

    def _frame(self) -> np.ndarray:
        a = np.asarray(self.axis, float) / np.linalg.norm(self.axis)
        ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(ref, a)
        x /= np.linalg.norm(x)
        y = np.cross(a, x)
        return np.column_stack([x, y, a])

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        a = np.asarray(self.axis, float) / np.linalg.norm(self.axis)
        centre = np.asarray(self.base_mm, float) + a * self.height_mm / 2
        return centre, float(np.hypot(self.radius_mm, self.height_mm / 2))

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = self._frame()
        o = (origin - self.base_mm) @ f
        d = dirs @ f
        r, h = self.radius_mm, self.height_mm
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
        c = o[0] ** 2 + o[1] ** 2 - r * r
        disc = b * b - 4 * a * c
        with np.errstate(divide="ignore", invalid="ignore"):
            sq = np.sqrt(np.maximum(disc, 0))
            t_side = (-b - sq) / (2 * a)
            z_side = o[2] + t_side * d[:, 2]
            side_ok = (disc >= 0) & (a > 1e-12) & (t_side > 1e-6) & (z_side >= 0) & (z_side <= h)
            t_side = np.where(side_ok, t_side, np.inf)
            best_t, best_kind = t_side, np.zeros(len(d), int)
            for kind, zc in ((1, 0.0), (2, h)):
                tc = (zc - o[2]) / d[:, 2]
                px, py = o[0] + tc * d[:, 0], o[1] + tc * d[:, 1]
                ok = np.isfinite(tc) & (tc > 1e-6) & (px * px + py * py <= r * r)
                tc = np.where(ok, tc, np.inf)
                better = tc < best_t
                best_t = np.where(better, tc, best_t)
                best_kind = np.where(better, kind, best_kind)
        p = o + d * np.where(np.isfinite(best_t), best_t, 0.0)[:, None]
        normal_local = np.where(best_kind[:, None] == 0, np.column_stack([p[:, 0] / r, p[:, 1] / r, 0 * p[:, 0]]),
                                np.where(best_kind[:, None] == 1, [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]))
        normal = normal_local @ f.T
        ang = np.arctan2(p[:, 1], p[:, 0]) * r
        uv = np.where(best_kind[:, None] == 0, np.column_stack([ang, p[:, 2]]), p[:, :2] + 5000.0)
        return best_t, normal, uv


@dataclass
class Quad:
    """A rectangle (wall, floor): centre, two unit in-plane axes and half extents along them."""

    center_mm: np.ndarray
    u: np.ndarray
    v: np.ndarray
    half_mm: tuple[float, float]
    color_rgb: RGB
    texture_mm: float = 150.0
    name: str = "quad"

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.center_mm, float), float(np.hypot(*self.half_mm))

    def intersect(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = np.cross(self.u, self.v)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((self.center_mm - origin) @ n) / (dirs @ n)
        p = origin + dirs * np.where(np.isfinite(t), t, 0.0)[:, None] - self.center_mm
        a, b = p @ self.u, p @ self.v
        ok = np.isfinite(t) & (t > 1e-6) & (np.abs(a) <= self.half_mm[0]) & (np.abs(b) <= self.half_mm[1])
        t = np.where(ok, t, np.inf)
        normal = np.broadcast_to(n, dirs.shape)
        return t, normal, np.column_stack([a, b])


Primitive = Box | Cylinder | Quad


def _cell_noise(uv: np.ndarray, period: float, seed: int) -> np.ndarray:
    cells = np.floor(uv / period)
    h = np.sin(cells[:, 0] * 12.9898 + cells[:, 1] * 78.233 + seed * 37.719) * 43758.5453
    return h - np.floor(h)


@dataclass
class Scene:
    """Primitives in the world; :meth:`render` ray-casts one camera."""

    primitives: list[Primitive] = field(default_factory=list)
    light: np.ndarray = field(default_factory=lambda: np.array([0.35, -0.55, 0.76]))

    def render(self, world_from_camera: RigidTransform, k: np.ndarray, size: tuple[int, int]
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb H×W×3 uint8, depth along the optical axis in mm (inf = nothing), primitive index or −1).

        ``world_from_camera`` has its translation in millimetres.
        """
        w, h = size
        cols, rows = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        local = np.column_stack([(cols.ravel() - k[0, 2]) / k[0, 0], (rows.ravel() - k[1, 2]) / k[1, 1],
                                 np.ones(w * h)])
        dirs = local @ world_from_camera.rotation.T  # z-component 1 in the camera: t is the depth
        origin = world_from_camera.translation
        best_t = np.full(w * h, np.inf)
        best_i = np.full(w * h, -1)
        normals = np.zeros((w * h, 3))
        uvs = np.zeros((w * h, 2))
        unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        for i, prim in enumerate(self.primitives):
            centre, radius = prim.bounding_sphere()
            oc = centre - origin
            along = unit @ oc
            miss2 = oc @ oc - along * along
            cand = np.flatnonzero((miss2 <= radius * radius) & (along > -radius))
            if len(cand) == 0:
                continue
            t, n, uv = prim.intersect(origin, dirs[cand])
            better = t < best_t[cand]
            idx = cand[better]
            best_t[idx] = t[better]
            best_i[idx] = i
            normals[idx] = n[better]
            uvs[idx] = uv[better]
        rgb = np.full((w * h, 3), 40.0)
        light = self.light / np.linalg.norm(self.light)
        for i, prim in enumerate(self.primitives):
            sel = best_i == i
            if not sel.any():
                continue
            shade = 0.45 + 0.55 * np.abs(normals[sel] @ light)
            tex = np.ones(int(sel.sum()))
            if prim.texture_mm > 0:
                tex = 0.65 + 0.35 * _cell_noise(uvs[sel], prim.texture_mm, i)
            rgb[sel] = np.asarray(prim.color_rgb, float)[None, :] * (shade * tex)[:, None]
        image = np.clip(rgb, 0, 255).astype(np.uint8).reshape(h, w, 3)
        return image, best_t.reshape(h, w), best_i.reshape(h, w)


# --------------------------------------------------------------------------- the rig


@dataclass(frozen=True)
class StereoRig:
    """A pinhole stereo pair on the head: ideal (already rectified) cameras, horizontal FOV 81.2°."""

    width: int = 640
    height: int = 480
    baseline_mm: float = 90.0
    hfov_deg: float = 81.2
    left_in_head_mm: tuple[float, float, float] = (60.0, 45.0, 0.0)

    @property
    def focal_px(self) -> float:
        return (self.width / 2) / np.tan(np.radians(self.hfov_deg / 2))

    def k(self) -> np.ndarray:
        f = self.focal_px
        return np.array([[f, 0, (self.width - 1) / 2], [0, f, (self.height - 1) / 2], [0, 0, 1.0]])

    def camera_infos(self, stamp_ns: int = 0) -> tuple[CameraInfo, CameraInfo]:
        k = self.k()
        f = float(k[0, 0])
        p_left = (f, 0.0, k[0, 2], 0.0, 0.0, f, k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0)
        p_right = (f, 0.0, k[0, 2], -f * self.baseline_mm / 1000.0, 0.0, f, k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0)
        common: dict[str, Any] = dict(width=self.width, height=self.height, distortion_model="plumb_bob",
                                      d=(0.0,) * 5, k=tuple(float(x) for x in k.ravel()))
        return (CameraInfo(stamp_ns, "camera_left", p=p_left, **common),
                CameraInfo(stamp_ns, "camera_right", p=p_right, **common))

    def head_from_left(self) -> RigidTransform:
        return RigidTransform(R_HEAD_OPTICAL, np.asarray(self.left_in_head_mm, float))

    def head_from_right(self) -> RigidTransform:
        t = np.asarray(self.left_in_head_mm, float) + R_HEAD_OPTICAL @ np.array([self.baseline_mm, 0, 0])
        return RigidTransform(R_HEAD_OPTICAL, t)

    def static_transforms(self, stamp_ns: int = 0) -> TransformBatch:
        out = []
        for name, tf in (("camera_left", self.head_from_left()), ("camera_right", self.head_from_right())):
            out.append(FrameTransform(stamp_ns, "head", name, tuple(tf.translation / 1000.0), tf.quat_xyzw()))
        return TransformBatch(tuple(out), static=True)


def look_at(eye_mm: Sequence[float] | np.ndarray, target_mm: Sequence[float] | np.ndarray, roll_deg: float = 0.0) -> RigidTransform:
    """World pose (mm) of an optical camera at ``eye`` looking at ``target`` with world z up."""
    eye, target = np.asarray(eye_mm, float), np.asarray(target_mm, float)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.column_stack([x, y, z])
    if roll_deg:
        r = r @ Rotation.from_euler("z", roll_deg, degrees=True).as_matrix()
    return RigidTransform(r, eye)


@dataclass
class Shot:
    """One stereo frame to render: the left camera's world pose and the scene at that instant."""

    world_from_left: RigidTransform
    scene: Scene


def head_pose(rig: StereoRig, world_from_left: RigidTransform) -> RigidTransform:
    return world_from_left @ rig.head_from_left().inverse()


def render_pair(rig: StereoRig, shot: Shot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left rgb, right rgb, left depth mm) of one shot."""
    k, size = rig.k(), (rig.width, rig.height)
    left, depth, _ = shot.scene.render(shot.world_from_left, k, size)
    right_pose = shot.world_from_left @ RigidTransform(np.eye(3), np.array([rig.baseline_mm, 0.0, 0.0]))
    right, _, _ = shot.scene.render(right_pose, k, size)
    return left, right, depth


def noisy_depth(depth_mm: np.ndarray, rig: StereoRig, rng: np.random.Generator, sigma_px: float = 0.25,
                outlier_fraction: float = 0.01) -> np.ndarray:
    """Depth as stereo would measure it: Gaussian disparity noise plus a few gross outliers."""
    fb = rig.focal_px * rig.baseline_mm
    with np.errstate(divide="ignore"):
        disp = fb / depth_mm
    # Matching errors are correlated over the matching window: smooth white noise, rescale to sigma.
    raw = cv2.GaussianBlur(rng.normal(0.0, 1.0, disp.shape).astype(np.float32), (0, 0), 1.5)
    noise = raw * (sigma_px / max(float(raw.std()), 1e-9))
    disp = disp + noise
    bad = rng.random(disp.shape) < outlier_fraction
    disp[bad] = rng.uniform(1.0, fb / 250.0, int(bad.sum()))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = fb / disp
    out[~np.isfinite(depth_mm) | (disp <= 0.5)] = np.nan
    return out


def messages(rig: StereoRig, shots: Sequence[Shot], rng: np.random.Generator, *, start_ns: int = 1_000_000_000,
             period_ns: int = 200_000_000, with_depth: bool = False, stereo: bool = True
             ) -> Iterator[tuple[str, Any, int]]:
    """The message stream of a recording of ``shots``: (topic, message, log_time_ns).

    Static transforms and camera infos first, then per frame the world→head pose on ``/tf`` and the
    stereo pair (with ``with_depth``, a noisy ``DepthImage`` too; with ``stereo=False`` the right image is a
    copy of the left, for depth-only runs that skip rendering the right camera).
    """
    left_info, right_info = rig.camera_infos(start_ns)
    yield "/tf_static", rig.static_transforms(start_ns), start_ns
    yield "/stereo/left/camera_info", left_info, start_ns
    yield "/stereo/right/camera_info", right_info, start_ns
    for i, shot in enumerate(shots):
        stamp = start_ns + i * period_ns
        pose = head_pose(rig, shot.world_from_left)
        yield "/tf", TransformBatch((FrameTransform(stamp, "world", "head", tuple(pose.translation / 1000.0),
                                                    pose.quat_xyzw()),)), stamp
        if stereo:
            left, right, depth = render_pair(rig, shot)
        else:
            left, depth, _ = shot.scene.render(shot.world_from_left, rig.k(), (rig.width, rig.height))
            right = left
        if with_depth:
            d = noisy_depth(depth, rig, rng)
            yield "/depth/image", DepthImage(stamp, "camera_left", np.nan_to_num(d, nan=0.0).round().clip(
                0, 65535).astype(np.uint16)), stamp
        yield "/stereo", StereoFramePair(stamp, left, right, "rgb8", seq=i), stamp


# --------------------------------------------------------------------------- rooms and objects


def room(rng: np.random.Generator, size_mm: tuple[float, float] = (6000.0, 5000.0), height_mm: float = 2600.0,
         center_mm: tuple[float, float] = (0.0, 0.0)) -> list[Primitive]:
    """Floor and four walls of a room with textured surfaces (grey-ish random tints)."""
    sx, sy = size_mm[0] / 2, size_mm[1] / 2
    cx, cy = center_mm
    tint = lambda base: tuple(int(np.clip(base + rng.integers(-20, 20), 0, 255)) for _ in range(3))  # noqa: E731
    ex, ey, ez = np.eye(3)
    return [
        Quad(np.array([cx, cy, 0.0]), ex, ey, (sx, sy), tint(150), 120.0, "floor"),
        Quad(np.array([cx + sx, cy, height_mm / 2]), ey, ez, (sy, height_mm / 2), tint(200), 180.0, "wall_east"),
        Quad(np.array([cx - sx, cy, height_mm / 2]), ey, ez, (sy, height_mm / 2), tint(190), 180.0, "wall_west"),
        Quad(np.array([cx, cy + sy, height_mm / 2]), ex, ez, (sx, height_mm / 2), tint(205), 180.0, "wall_north"),
        Quad(np.array([cx, cy - sy, height_mm / 2]), ex, ez, (sx, height_mm / 2), tint(185), 180.0, "wall_south"),
    ]


def _yaw(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def chair(center_xy_mm: tuple[float, float], yaw_deg: float, *, seat_height_mm: float, seat_size_mm:
          tuple[float, float], back_height_mm: float, armrests: bool, color_seat: RGB,
          color_back: RGB, color_arms: RGB = (90, 60, 40),
          seat_thickness_mm: float = 50.0, leg_mm: float = 40.0, armrest_height_mm: float = 220.0,
          texture_mm: float = 0.0) -> tuple[list[Primitive], dict[str, Any]]:
    """An abstract chair of boxes: seat slab, four legs, backrest slab at the rear, optional armrests.

    ``yaw_deg`` is the direction the chair faces (from the backrest towards the front edge), counter-
    clockwise from world x; the ground truth reports it the rig's way (0 = facing +y). ``back_height_mm``
    is the top of the backrest above the floor.
    """
    w, d = seat_size_mm
    r = _yaw(yaw_deg)
    fwd, left = r[:, 0], r[:, 1]
    c = np.array([center_xy_mm[0], center_xy_mm[1], 0.0])
    t = seat_thickness_mm
    h = seat_height_mm
    parts: list[Primitive] = [Box(c + np.array([0, 0, h - t / 2]), r, np.array([d, w, t]), color_seat, texture_mm, "seat")]
    leg_h = h - t
    for sf in (-1, 1):
        for sl in (-1, 1):
            p = c + fwd * sf * (d / 2 - leg_mm / 2) + left * sl * (w / 2 - leg_mm / 2) + np.array([0.0, 0.0, leg_h / 2])
            parts.append(Box(p, r, np.array([leg_mm, leg_mm, leg_h]), color_seat, 0.0, "leg"))
    back_t = 40.0
    back_h = back_height_mm - h
    parts.append(Box(c - fwd * (d / 2 - back_t / 2) + np.array([0.0, 0.0, h + back_h / 2]), r, np.array([back_t, w, back_h]),
                     color_back, texture_mm, "back"))
    if armrests:
        arm_w, arm_t = 60.0, 30.0
        for sl in (-1, 1):
            y = sl * (w / 2 + arm_w / 2)
            z = h + armrest_height_mm
            parts.append(Box(c + left * y + np.array([0.0, 0.0, z - arm_t / 2]), r, np.array([d, arm_w, arm_t]), color_arms, 0.0,
                             "armrest"))
            post = c + fwd * (d / 2 - 30.0) + left * y + np.array([0.0, 0.0, (h - t + z - arm_t) / 2])
            parts.append(Box(post, r, np.array([40.0, 40.0, z - arm_t - (h - t)]), color_arms, 0.0, "armpost"))
            rear = c - fwd * (d / 2 - 30.0) + left * y + np.array([0.0, 0.0, (h - t + z - arm_t) / 2])
            parts.append(Box(rear, r, np.array([40.0, 40.0, z - arm_t - (h - t)]), color_arms, 0.0, "armpost"))
    truth = {"mode": "chair", "armrests": armrests, "seat_height_mm": h, "seat_size_mm": [w, d],
             "back_height_mm": back_height_mm, "center_mm": [center_xy_mm[0], center_xy_mm[1]],
             "yaw_deg": float(-((-(yaw_deg - 90.0) + 180.0) % 360.0 - 180.0))}
    return parts, truth


def random_chair_scene(rng: np.random.Generator, armrests: bool, frames: int = 4
                       ) -> tuple[list[Shot], dict[str, Any]]:
    """A chair of random size, colour and pose in a room, seen from the front from a few head poses."""
    yaw = float(rng.uniform(-180, 180))
    center = (float(rng.uniform(-400, 400)), float(rng.uniform(-400, 400)))
    colours = [tuple(int(x) for x in rng.integers(30, 230, 3)) for _ in range(3)]
    parts, truth = chair(center, yaw, seat_height_mm=float(rng.uniform(400, 500)),
                         seat_size_mm=(float(rng.uniform(400, 560)), float(rng.uniform(400, 520))),
                         back_height_mm=float(rng.uniform(800, 1050)), armrests=armrests,
                         color_seat=colours[0], color_back=colours[1], color_arms=colours[2],
                         armrest_height_mm=float(rng.uniform(180, 260)))
    scene = Scene(room(rng) + parts)
    fwd = _yaw(yaw)[:, 0]
    target = np.array([center[0], center[1], 450.0])
    shots = []
    for _ in range(frames):
        dist = rng.uniform(1500, 2000)
        side = np.radians(rng.uniform(-25, 25))
        view = _yaw(np.degrees(side)) @ fwd
        eye = target + view * dist
        eye[2] = rng.uniform(1500, 1700)
        shots.append(Shot(look_at(eye, target + rng.normal(0, 50, 3)), scene))
    return shots, truth


def furniture(rng: np.random.Generator, width_mm: float, depth_mm: float, height_mm: float, yaw_deg: float,
              center_xy_mm: tuple[float, float], color: RGB) -> tuple[list[Primitive], dict]:
    """A cabinet: a box whose front (+x of its yaw) carries door gaps and two handles."""
    r = _yaw(yaw_deg)
    fwd, left = r[:, 0], r[:, 1]
    c = np.array([center_xy_mm[0], center_xy_mm[1], height_mm / 2])
    parts: list[Primitive] = [Box(c, r, np.array([depth_mm, width_mm, height_mm]), color, 0.0, "cabinet")]
    front = c + fwd * depth_mm / 2
    dark = tuple(int(x * 0.55) for x in color)
    # A vertical door gap in the middle and a horizontal one at 30 % height: texture-like edges inside.
    parts.append(Box(front + fwd * 1.0, r, np.array([4.0, 6.0, height_mm * 0.9]), dark, 0.0, "gap"))
    parts.append(Box(front + fwd * 1.0 + np.array([0.0, 0.0, -0.2 * height_mm]), r, np.array([4.0, width_mm * 0.9, 6.0]), dark,
                     0.0, "gap"))
    for sl in (-1, 1):
        parts.append(Box(front + fwd * 12 + left * sl * 60 + np.array([0.0, 0.0, 0.05 * height_mm]), r,
                         np.array([24.0, 20.0, 120.0]), (60, 60, 60), 0.0, "handle"))
    truth = {"mode": "furniture", "size_mm": [width_mm, depth_mm, height_mm]}
    return parts, truth


def random_furniture_scene(rng: np.random.Generator, see_side: bool, frames: int = 5, against_wall: bool = True
                           ) -> tuple[list[Shot], dict[str, Any]]:
    """A large cabinet against the north wall, seen from the front (``see_side``: also from an angle)."""
    width, depth = float(rng.uniform(500, 1400)), float(rng.uniform(350, 650))
    height = float(rng.uniform(800, 1800))
    wall_y = 2500.0
    cx = float(rng.uniform(-800, 800))
    cy = wall_y - depth / 2 - (1.0 if against_wall else rng.uniform(200, 600))
    colour = tuple(int(x) for x in rng.integers(90, 200, 3))
    parts, truth = furniture(rng, width, depth, height, -90.0, (cx, cy), colour)
    scene = Scene(room(rng) + parts)
    front_y = cy - depth / 2
    shots = []
    for i in range(frames):
        dist = rng.uniform(1800, 2400)
        if see_side and i >= frames // 2:
            side = np.radians(rng.uniform(30, 45)) * (1 if rng.random() < 0.5 else -1)
        else:
            side = np.radians(rng.uniform(-8, 8))
        eye = np.array([cx + np.sin(side) * dist, front_y - np.cos(side) * dist, rng.uniform(1500, 1700)])
        target = np.array([cx, front_y, rng.uniform(0.35, 0.65) * height])
        shots.append(Shot(look_at(eye, target), scene))
    return shots, truth


def hand_for(box: Box, toward_cam: np.ndarray, rng: np.random.Generator) -> list[Primitive]:
    """A hand holding a box from below: a palm under it and fingers over the lower part of the face that
    looks at the camera (hiding a stretch of that face's bottom edge)."""
    rot, size = np.asarray(box.rotation, float), np.asarray(box.size_mm, float)
    down = -rot[:, 2]
    toward = toward_cam - (toward_cam @ down) * down
    toward /= np.linalg.norm(toward)
    side = np.cross(down, toward)
    r = np.column_stack([side, toward, -down])
    half_down = 0.5 * float(np.abs(rot.T @ down) @ size)
    half_toward = 0.5 * float(np.abs(rot.T @ toward) @ size)
    half_side = 0.5 * float(np.abs(rot.T @ side) @ size)
    offset = float(rng.uniform(-0.5, 0.5)) * max(half_side - 40.0, 0.0)
    centre = np.asarray(box.center_mm, float)
    palm = Box(centre + down * (half_down + 14) + side * offset, r, np.array([80.0, 2 * half_toward + 30, 26.0]),
               SKIN_RGB, 0.0, "hand")
    finger_len = float(rng.uniform(25, 45))
    fingers = Box(centre + down * (half_down - finger_len / 2 + 10) + toward * (half_toward + 9) + side * offset,
                  r, np.array([70.0, 16.0, finger_len + 20]), SKIN_RGB, 0.0, "hand")
    return [palm, fingers]


def random_box_scene(rng: np.random.Generator, frames_per_face: int = 3, faces: int = 4,
                     top_tip_deg: float = 50.0) -> tuple[list[Shot], dict[str, Any]]:
    """A hand-held box turned by the wearer: each hold shows one side face square-on (turning about the
    box's vertical axis), then the top; a hand holds it from below, hiding part of the bottom edge."""
    a, b, c = float(rng.uniform(120, 320)), float(rng.uniform(60, 250)), float(rng.uniform(150, 330))
    colour = tuple(int(x) for x in rng.integers(60, 220, 3))
    eye = np.array([0.0, 0.0, 1500.0])
    cam = look_at(eye, eye + np.array([0.0, 1000.0, -500.0]))
    distance = float(rng.uniform(420, 560))
    centre = eye + cam.rotation[:, 2] * distance
    shots: list[Shot] = []
    toward = -cam.rotation[:, 2]
    heading = Rotation.from_euler("z", np.degrees(np.arctan2(toward[1], toward[0])), degrees=True).as_matrix()
    upright = heading
    for k in range(faces + 1):
        if k < faces:
            # Turn so side face k looks at the camera (about the box's vertical axis), not quite square-on.
            turn = Rotation.from_euler("z", 90.0 * k + float(rng.uniform(-12, 12)), degrees=True).as_matrix()
            tilt = Rotation.from_rotvec(cam.rotation[:, 0] * np.radians(float(rng.uniform(-8, 8)))).as_matrix()
            rot = tilt @ heading @ turn
            if k == 0:
                upright = rot
        else:
            # Finally tip the top towards the camera.
            rot = Rotation.from_rotvec(cam.rotation[:, 0] * np.radians(top_tip_deg)).as_matrix() @ upright
        box = Box(centre.copy(), rot, np.array([a, b, c]), colour, 25.0, "object")
        hand = hand_for(box, toward, rng)
        scene = Scene([box, *hand, *room(np.random.default_rng(7))])
        for _ in range(frames_per_face):
            jitter = RigidTransform(Rotation.from_rotvec(rng.normal(0, 0.002, 3)).as_matrix(), rng.normal(0, 1.0, 3))
            shots.append(Shot(cam @ jitter, scene))
    truth = {"mode": "box", "size_mm": [a, b, c], "size_sorted_mm": sorted([a, b, c])}
    return shots, truth


def random_cylinder_scene(rng: np.random.Generator, frames: int = 3, holds: int = 2
                          ) -> tuple[list[Shot], dict[str, Any]]:
    """A hand-held can shown in ``holds`` still views: first gripped from the front around its lower part
    (the hand hides the bottom), then turned a little and gripped from behind (fingertips at the sides)."""
    radius, height = float(rng.uniform(30, 60)), float(rng.uniform(100, 240))
    colour = tuple(int(x) for x in rng.integers(60, 220, 3))
    eye = np.array([0.0, 0.0, 1500.0])
    cam = look_at(eye, eye + np.array([0.0, 1000.0, -600.0]))
    distance = float(rng.uniform(380, 500))
    centre = eye + cam.rotation[:, 2] * distance
    toward = -cam.rotation[:, 2]
    shots: list[Shot] = []
    room_parts = room(np.random.default_rng(11))
    for k in range(holds):
        tilt = Rotation.from_rotvec(rng.normal(0, 0.12, 3)).as_matrix()
        axis = tilt @ np.array([0.0, 0.0, 1.0])
        base = centre - axis * height / 2
        can = Cylinder(base, axis, radius, height, colour, 18.0, "object")
        side = np.cross(axis, toward)
        side /= np.linalg.norm(side)
        front = np.cross(side, axis)
        r = np.column_stack([side, front, axis])
        grip_z = float(rng.uniform(0.25, 0.4)) * height
        if k == 0:  # fingers across the front
            hand: list[Primitive] = [Box(base + axis * grip_z + front * (radius + 12), r,
                                         np.array([2.2 * radius, 24.0, 70.0]), SKIN_RGB, 0.0, "hand")]
        else:  # palm behind, fingertips showing at both sides
            hand = [Box(base + axis * grip_z - front * (radius + 12), r, np.array([2.0 * radius, 24.0, 80.0]),
                        SKIN_RGB, 0.0, "hand")]
            for sgn in (-1.0, 1.0):
                hand.append(Box(base + axis * grip_z + side * sgn * (radius + 6), r, np.array([12.0, 30.0, 60.0]),
                                SKIN_RGB, 0.0, "hand"))
        scene = Scene([can, *hand, *room_parts])
        for _ in range(frames):
            jitter = RigidTransform(Rotation.from_rotvec(rng.normal(0, 0.002, 3)).as_matrix(), rng.normal(0, 1.0, 3))
            shots.append(Shot(cam @ jitter, scene))
    truth = {"mode": "cylinder", "diameter_mm": 2 * radius, "height_mm": height}
    return shots, truth


def run_modeler(modeler: Any, stream: Iterator[tuple[str, Any, int]]) -> list[Any]:
    """Feed a message stream to a modeler the way the modeling session does (transforms first) and
    return its outputs."""
    for topic, message, log_time in stream:
        if isinstance(message, TransformBatch):
            modeler.context.transforms.add_message(message)
        modeler.feed(topic, message, log_time)
    return modeler.finish()
