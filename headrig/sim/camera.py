"""Rendered cameras: the colour stereo head and a Kinect-like depth camera.

Rendering is ray casting, vectorised: one ray per pixel through the lens model (rays come from
``cv2.undistortPoints``, so the images carry the lens distortion published in camera_info), the room shell
for every pixel, then each part only over the pixel block its projected bounding box covers. Shading is a
texture lookup (mip-mapped atlas) times a Lambertian term with ambient light and a small highlight.

The colour pipeline then does what a CMOS camera does: optical blur, motion blur over the exposure,
vignetting, exposure and (auto) gain, a Bayer mosaic with photon shot noise and read noise, a 12-bit
linear → 8-bit gamma curve and OpenCV demosaicing. The depth camera adds axial noise growing with depth,
disparity quantisation, projector shadows, dropouts at grazing angles and holes along depth edges.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from headrig.sim.geometry import Part, cast_parts, cast_shell
from headrig.sim.rig import Mount, right_camera_mount, rpy_matrix
from headrig.sim.scene import CameraModel, DepthModel
from headrig.sim.textures import MaterialLibrary
from headrig.sim.trajectory import Trajectory
from headrig.sim.world import World, WorldState

RESOLUTIONS = {"qvga": (320, 240), "vga": (640, 480)}
FPS = {"qvga": 30.0, "vga": 15.0}
NEAR_MM = 30.0

#: light from above (ceiling lights), slightly tilted, plus a fill from a window side; both unit vectors
_LIGHTS = (np.array([0.25, 0.35, -0.9]), np.array([-0.6, 0.2, -0.3]))
_LIGHT_WEIGHTS = (0.55, 0.18)
_AMBIENT = 0.42


@dataclass
class Intrinsics:
    width: int
    height: int
    k: np.ndarray
    dist: np.ndarray

    @property
    def fx(self) -> float:
        return float(self.k[0, 0])


def intrinsics_for(width: int, height: int, hfov_deg: float, dist: tuple[float, ...] = (0, 0, 0, 0, 0)
                   ) -> Intrinsics:
    """Square pixels, principal point at the centre, focal length from the horizontal field of view."""
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    k = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Intrinsics(width, height, k, np.asarray(dist, dtype=float))


class RayCamera:
    """Per-pixel ray directions (camera optical frame, unit length) and projection of bounding boxes."""

    def __init__(self, intr: Intrinsics) -> None:
        self.intr = intr
        w, h = intr.width, intr.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        norm = cv2.undistortPoints(pts, intr.k, intr.dist).reshape(h, w, 2)
        self.xn = norm[..., 0]
        self.yn = norm[..., 1]
        d = np.dstack([self.xn, self.yn, np.ones((h, w))])
        self.z_per_t = 1.0 / np.linalg.norm(d, axis=2)
        self.dirs = (d * self.z_per_t[..., None]).astype(np.float64)
        # normalised-plane extent of the image (for culling), with a margin
        self.xn_lo, self.xn_hi = float(self.xn.min()), float(self.xn.max())
        self.yn_lo, self.yn_hi = float(self.yn.min()), float(self.yn.max())
        # angle one pixel subtends, per pixel (for texture mip levels)
        self.pixel_angle = (self.z_per_t ** 2) / intr.fx

    def block(self, corners_cam: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (x0, x1, y0, y1) covering a convex point set given in the camera frame."""
        z = corners_cam[:, 2]
        if np.all(z <= NEAR_MM):
            return None
        if np.any(z <= NEAR_MM):
            # clip the hull against the near plane: the crossing points of every pair of corners
            front = corners_cam[z > NEAR_MM]
            back = corners_cam[z <= NEAR_MM]
            a = front[:, None, :]
            b = back[None, :, :]
            s = (a[..., 2] - NEAR_MM) / (a[..., 2] - b[..., 2])
            cross = a + s[..., None] * (b - a)
            pts = np.concatenate([front, cross.reshape(-1, 3)])
        else:
            pts = corners_cam
        xn = pts[:, 0] / pts[:, 2]
        yn = pts[:, 1] / pts[:, 2]
        x0, x1 = max(xn.min(), self.xn_lo - 0.05), min(xn.max(), self.xn_hi + 0.05)
        y0, y1 = max(yn.min(), self.yn_lo - 0.05), min(yn.max(), self.yn_hi + 0.05)
        if x0 >= x1 or y0 >= y1:
            return None
        # the rectangle's outline through the lens distortion
        ts = np.linspace(0.0, 1.0, 7)
        xs = np.concatenate([x0 + (x1 - x0) * ts, np.full(7, x1), x1 - (x1 - x0) * ts, np.full(7, x0)])
        ys = np.concatenate([np.full(7, y0), y0 + (y1 - y0) * ts, np.full(7, y1), y1 - (y1 - y0) * ts])
        if x0 < 0 < x1:
            xs = np.append(xs, [0.0, 0.0])
            ys = np.append(ys, [y0, y1])
        if y0 < 0 < y1:
            xs = np.append(xs, [x0, x1])
            ys = np.append(ys, [0.0, 0.0])
        obj = np.column_stack([xs, ys, np.ones_like(xs)])
        px, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.intr.k, self.intr.dist)
        px = px.reshape(-1, 2)
        w, h = self.intr.width, self.intr.height
        bx0 = max(int(math.floor(px[:, 0].min())) - 2, 0)
        bx1 = min(int(math.ceil(px[:, 0].max())) + 3, w)
        by0 = max(int(math.floor(px[:, 1].min())) - 2, 0)
        by1 = min(int(math.ceil(px[:, 1].max())) + 3, h)
        if bx0 >= bx1 or by0 >= by1:
            return None
        return bx0, bx1, by0, by1


@dataclass
class Render:
    """One rendered view: linear RGB radiance (H×W×3 float32), z-depth (mm, inf = nothing), part ids,
    normals and the ray distance."""

    radiance: np.ndarray | None
    depth_mm: np.ndarray
    part: np.ndarray
    normal: np.ndarray
    t_mm: np.ndarray


def render_view(cam: RayCamera, rot_wc: np.ndarray, pos_wc: np.ndarray, world: World, parts: list[Part],
                shade: bool = True) -> Render:
    """Ray-cast one camera (pose: ``p_scene = rot_wc @ p_cam + pos_wc``)."""
    h, w = cam.intr.height, cam.intr.width
    dirs = cam.dirs.reshape(-1, 3) @ rot_wc.T
    hits = cast_shell(pos_wc, dirs, world.shell)
    t = hits.t.reshape(h, w)
    normal = hits.normal.reshape(h, w, 3)
    material = hits.material.reshape(h, w)
    u = hits.u.reshape(h, w)
    v = hits.v.reshape(h, w)
    part_id = hits.part.reshape(h, w)
    dirs_img = dirs.reshape(h, w, 3)
    rot_cw = rot_wc.T
    for pid, part in enumerate(parts):
        if part.n_primitives == 0:
            continue
        corners_cam = (part.corners - pos_wc) @ rot_cw.T
        blk = cam.block(corners_cam)
        if blk is None:
            continue
        x0, x1, y0, y1 = blk
        sub = dirs_img[y0:y1, x0:x1].reshape(-1, 3)
        ph = cast_parts(pos_wc, sub, [part], [pid])
        tb = t[y0:y1, x0:x1]
        closer = (ph.t.reshape(tb.shape) < tb)
        if not closer.any():
            continue
        cl = closer.ravel()
        tb[closer] = ph.t[cl]
        part_id[y0:y1, x0:x1][closer] = pid
        normal[y0:y1, x0:x1][closer] = ph.normal[cl]
        if shade:
            material[y0:y1, x0:x1][closer] = ph.material[cl]
            u[y0:y1, x0:x1][closer] = ph.u[cl]
            v[y0:y1, x0:x1][closer] = ph.v[cl]
    depth = t * cam.z_per_t
    radiance = shade_pixels(world.lib, t, normal, material, u, v, dirs_img, cam.pixel_angle) if shade else None
    return Render(radiance, depth, part_id, normal, t)


def shade_pixels(lib: MaterialLibrary, t: np.ndarray, normal: np.ndarray, material: np.ndarray, u: np.ndarray,
                 v: np.ndarray, dirs: np.ndarray, pixel_angle: np.ndarray) -> np.ndarray:
    h, w = t.shape
    finite = np.isfinite(t)
    tt = np.where(finite, t, 1e5)
    cos_view = np.abs(np.einsum("hwc,hwc->hw", normal, dirs))
    footprint = tt * pixel_angle / np.maximum(cos_view, 0.15)
    albedo = lib.sample(material.ravel(), u.ravel(), v.ravel(), footprint.ravel()).reshape(h, w, 3)
    light = np.full((h, w), _AMBIENT, np.float32)
    for lvec, weight in zip(_LIGHTS, _LIGHT_WEIGHTS):
        lv = lvec / np.linalg.norm(lvec)
        light += weight * np.clip(-(normal @ lv), 0.0, None).astype(np.float32)
    spec = lib.specular[material]
    if spec.any():
        # Blinn-Phong highlight of the main light
        lv = _LIGHTS[0] / np.linalg.norm(_LIGHTS[0])
        half = -lv[None, None, :] - dirs
        half /= np.linalg.norm(half, axis=2, keepdims=True) + 1e-9
        nh = np.clip(np.einsum("hwc,hwc->hw", normal, half), 0.0, 1.0)
        light_spec = (spec * nh ** 40 * 0.8).astype(np.float32)
    else:
        light_spec = np.zeros((h, w), np.float32)
    out = albedo * light[..., None] + light_spec[..., None]
    out[~finite] = 0.0
    return out.astype(np.float32)


# --------------------------------------------------------------------------- colour sensor


def _gamma_lut() -> np.ndarray:
    x = np.arange(4096) / 4095.0
    return np.clip(np.round(255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)),
                   0, 255).astype(np.uint8)


_GAMMA = _gamma_lut()


class ColourSensor:
    """The analogue and digital part of one camera: blur, vignetting, gain, Bayer, noise, gamma, demosaic."""

    def __init__(self, intr: Intrinsics, model: CameraModel, rng: np.random.Generator, gain_scale: float = 1.0,
                 blur_scale: float = 1.0) -> None:
        self.model = model
        self.rng = rng
        self.gain_scale = gain_scale
        h, w = intr.height, intr.width
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        self.vignette = (1.0 - model.vignetting * r2).astype(np.float32)
        self.blur_sigma = model.blur_px * blur_scale
        # RGGB mosaic: which channel each photosite samples
        self.mosaic_channel = np.zeros((h, w), np.int64)
        self.mosaic_channel[0::2, 1::2] = 1
        self.mosaic_channel[1::2, 0::2] = 1
        self.mosaic_channel[1::2, 1::2] = 2
        self._rows = np.arange(h)[:, None]
        self._cols = np.arange(w)[None, :]

    def expose(self, radiance: np.ndarray, gain: float, blur_px: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """8-bit RGB image of a linear radiance image."""
        m = self.model
        img = radiance
        if self.blur_sigma > 0.05:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma)
        length = math.hypot(*blur_px)
        if m.motion_blur and length > 0.6:
            n = int(math.ceil(length)) | 1
            kernel = np.zeros((n, n), np.float32)
            c = n // 2
            for s in np.linspace(-0.5, 0.5, 2 * n):
                kernel[int(round(c + s * blur_px[1])), int(round(c + s * blur_px[0]))] += 1.0
            kernel /= kernel.sum()
            img = cv2.filter2D(img, -1, kernel)
        img = img * (self.vignette * (gain * self.gain_scale))[..., None]
        if m.bayer:
            mono = img[self._rows, self._cols, self.mosaic_channel]
        else:
            mono = img
        electrons = np.clip(mono, 0.0, 1.2) * m.full_well_e
        noise_e = np.sqrt(electrons + (m.read_noise_dn / 255.0 * m.full_well_e) ** 2)
        electrons = electrons + noise_e * self.rng.standard_normal(electrons.shape).astype(np.float32)
        dn12 = np.clip(electrons / m.full_well_e * 4095.0, 0, 4095).astype(np.int32)
        out8 = _GAMMA[dn12]
        if m.bayer:
            return cv2.cvtColor(out8, cv2.COLOR_BayerBG2RGB)
        return out8


class StereoRenderer:
    """``frame_source(t_ns) -> (left_rgb, right_rgb)``: the stereo head's images at time ``t_ns``."""

    def __init__(self, world: World, trajectory: Trajectory, state_at: Callable[[float], WorldState],
                 left_mount: Mount, model: CameraModel, resolution: str, rng: np.random.Generator,
                 t0_ns: int = 0) -> None:
        if resolution not in RESOLUTIONS:
            raise ValueError(f"resolution must be one of {', '.join(RESOLUTIONS)}, found {resolution!r}")
        self.world = world
        self.trajectory = trajectory
        self.state_at = state_at
        self.model = model
        self.resolution = resolution
        self.t0_ns = t0_ns
        w, h = RESOLUTIONS[resolution]
        self.fps = FPS[resolution]
        self.intr = intrinsics_for(w, h, model.hfov_deg, model.distortion)
        self.camera = RayCamera(self.intr)
        self.left_mount = left_mount
        self.right_rot = rpy_matrix(model.right_rotation_deg)
        self.right_mount = right_camera_mount(left_mount, model.baseline_mm, self.right_rot)
        blur_scale = w / 640.0
        mismatch = 1.0 + model.gain_mismatch * float(rng.choice([-1.0, 1.0]))
        self.left_sensor = ColourSensor(self.intr, model, np.random.default_rng(rng.integers(1 << 62)), 1.0,
                                        blur_scale)
        self.right_sensor = ColourSensor(self.intr, model, np.random.default_rng(rng.integers(1 << 62)),
                                         mismatch, blur_scale)
        self.gain = 1.0
        self._last_t: float | None = None
        self.last_depth_left: np.ndarray | None = None
        self.last_render_left: Render | None = None

    def camera_poses(self, t_s: float) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray],
                                                np.ndarray]:
        p = self.trajectory.evaluate(t_s)
        rh, ph = p.rot[0], p.pos_mm[0]
        left = (rh @ self.left_mount.rot, ph + rh @ self.left_mount.trans_mm)
        right = (rh @ self.right_mount.rot, ph + rh @ self.right_mount.trans_mm)
        return left, right, p.omega_body[0]

    def __call__(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        return self.render((t_ns - self.t0_ns) / 1e9)

    def render(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        # images are exposed around the middle of the exposure window
        (rl, pl), (rr, pr), omega_head = self.camera_poses(t_s)
        p = self.trajectory.evaluate(t_s)
        parts = self.world.parts(self.state_at(t_s), p.rot[0], p.pos_mm[0])
        left = render_view(self.camera, rl, pl, self.world, parts)
        right = render_view(self.camera, rr, pr, self.world, parts)
        self.last_depth_left = left.depth_mm
        self.last_render_left = left
        self._update_gain(left.radiance, t_s)
        omega_cam = self.left_mount.rot.T @ omega_head
        exp_s = self.model.exposure_ms / 1000.0
        f = self.intr.fx
        blur = (-f * omega_cam[1] * exp_s, f * omega_cam[0] * exp_s)
        assert left.radiance is not None and right.radiance is not None
        return (self.left_sensor.expose(left.radiance, self.gain, blur),
                self.right_sensor.expose(right.radiance, self.gain, blur))

    def _update_gain(self, radiance: np.ndarray | None, t_s: float) -> None:
        m = self.model
        base = m.exposure_ms / 8.0
        if not m.auto_exposure or radiance is None:
            self.gain = base
            return
        mean = float(radiance[::4, ::4].mean()) * base + 1e-4
        want = m.target_brightness / mean * base
        dt = 1.0 / self.fps if self._last_t is None else max(t_s - self._last_t, 0.0)
        alpha = 1.0 if self._last_t is None else 1.0 - math.exp(-dt / 0.4)
        self._last_t = t_s
        self.gain = float(np.clip(self.gain + alpha * (want - self.gain), 0.25 * base, 8.0 * base))

    def camera_infos(self) -> tuple[dict, dict]:
        """Calibration of both cameras as ROS ``sensor_msgs/CameraInfo`` fields (K, D, R, P row-major)."""
        k, d = self.intr.k, self.intr.dist
        # right camera in the left camera frame: p_left = R_lr p_right + t_lr
        r_lr = self.right_rot
        t_lr = np.array([self.model.baseline_mm, 0.0, 0.0])
        # OpenCV wants the left→right transform: p_right = R p_left + T
        r = r_lr.T
        tvec = -(r_lr.T @ t_lr).reshape(3, 1) / 1000.0
        size = (self.intr.width, self.intr.height)
        r1, r2, p1, p2, _q, _a, _b = cv2.stereoRectify(k, d, k, d, size, r, tvec, flags=cv2.CALIB_ZERO_DISPARITY,
                                                       alpha=0)
        base = {"width": self.intr.width, "height": self.intr.height, "distortion_model": "plumb_bob",
                "d": tuple(float(x) for x in d), "k": tuple(float(x) for x in k.ravel())}
        left = dict(base, r=tuple(float(x) for x in r1.ravel()), p=tuple(float(x) for x in p1.ravel()))
        right = dict(base, r=tuple(float(x) for x in r2.ravel()), p=tuple(float(x) for x in p2.ravel()))
        return left, right


# --------------------------------------------------------------------------- depth camera


class DepthRenderer:
    """``depth_source(t_ns) -> uint16 depth image in mm`` (0 = no measurement), Kinect-like."""

    def __init__(self, world: World, trajectory: Trajectory, state_at: Callable[[float], WorldState],
                 mount: Mount, model: DepthModel, rng: np.random.Generator, t0_ns: int = 0) -> None:
        self.world = world
        self.trajectory = trajectory
        self.state_at = state_at
        self.mount = mount
        self.model = model
        self.rng = rng
        self.t0_ns = t0_ns
        self.intr = intrinsics_for(model.width, model.height, model.hfov_deg)
        self.camera = RayCamera(self.intr)
        self.last_true_mm: np.ndarray | None = None
        self.last_part: np.ndarray | None = None

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        p = self.trajectory.evaluate(t_s)
        rh, ph = p.rot[0], p.pos_mm[0]
        return rh @ self.mount.rot, ph + rh @ self.mount.trans_mm

    def __call__(self, t_ns: int) -> np.ndarray:
        return self.render((t_ns - self.t0_ns) / 1e9)

    def render(self, t_s: float) -> np.ndarray:
        m = self.model
        rot, pos = self.pose(t_s)
        p = self.trajectory.evaluate(t_s)
        parts = self.world.parts(self.state_at(t_s), p.rot[0], p.pos_mm[0])
        view = render_view(self.camera, rot, pos, self.world, parts, shade=False)
        z = view.depth_mm
        self.last_true_mm = z
        self.last_part = view.part
        return self.sense(z, view.normal, self.camera.dirs @ rot.T)

    def sense(self, z: np.ndarray, normal_world: np.ndarray, dirs_world: np.ndarray) -> np.ndarray:
        m = self.model
        rng = self.rng
        f = self.intr.fx
        b = m.baseline_mm
        finite = np.isfinite(z)
        zz = np.where(finite, z, 1e6)
        valid = finite & (zz >= m.range_min_mm) & (zz <= m.range_max_mm)
        # the projector sits b to the camera's right: surfaces it cannot light are holes (to the left of
        # foreground edges); along each row the projector column must decrease right to left
        u = np.arange(self.intr.width)[None, :]
        up = u - f * b / zz
        run_min = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
        right_min = np.full_like(up, np.inf)
        right_min[:, :-1] = run_min[:, 1:]
        shadow = up > right_min + 0.5
        cos_inc = np.abs(np.einsum("hwc,hwc->hw", normal_world, dirs_world))
        grazing = cos_inc < math.cos(math.radians(m.max_incidence_deg))
        # holes along depth discontinuities (the matcher's window straddles them)
        edges = np.zeros_like(valid)
        if m.edge_hole_px > 0:
            dz = np.abs(np.diff(zz, axis=1)) > 0.04 * zz[:, 1:]
            dzy = np.abs(np.diff(zz, axis=0)) > 0.04 * zz[1:, :]
            edges[:, 1:] |= dz
            edges[:, :-1] |= dz
            edges[1:, :] |= dzy
            edges[:-1, :] |= dzy
            k = 2 * m.edge_hole_px + 1
            grown = cv2.dilate(edges.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
            edges = grown & (rng.random(edges.shape) < 0.7) | edges
        zm = zz / 1000.0
        if m.sigma_override_mm > 0:
            sigma = np.full(z.shape, m.sigma_override_mm)
        else:
            sigma = m.sigma_a_mm + m.sigma_b_mm_per_m2 * (zm - 0.4) ** 2
        noisy = zz + sigma * rng.standard_normal(z.shape)
        if m.subpixel > 0:
            disp = f * b / np.maximum(noisy, 1.0)
            disp = np.round(disp * m.subpixel) / m.subpixel
            noisy = f * b / np.maximum(disp, 1e-6)
        ok = valid & ~shadow & ~grazing & ~edges
        out = np.zeros(z.shape, np.uint16)
        out[ok] = np.clip(np.rint(noisy[ok]), 1, 65535).astype(np.uint16)
        return out

    def camera_info(self) -> dict:
        k = self.intr.k
        p = np.hstack([k, np.zeros((3, 1))])
        return {"width": self.intr.width, "height": self.intr.height, "distortion_model": "plumb_bob",
                "d": (0.0,) * 5, "k": tuple(float(x) for x in k.ravel()),
                "r": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), "p": tuple(float(x) for x in p.ravel())}
