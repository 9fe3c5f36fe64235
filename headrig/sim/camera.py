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

from headrig.sim.geometry import Part, PrimitiveSet, box_pairs, cast_shell_soa, cylinder_pairs
from headrig.sim.rig import Mount, right_camera_mount, rpy_matrix
from headrig.sim.scene import CameraModel, DepthModel
from headrig.sim.textures import MaterialLibrary
from headrig.sim.trajectory import Trajectory
from headrig.sim.world import World, WorldState

RESOLUTIONS = {"qvga": (320, 240), "vga": (640, 480)}
FPS = {"qvga": 30.0, "vga": 15.0}
NEAR_MM = 30.0

#: light from above (ceiling lights), slightly tilted, plus a fill from a window side (columns: direction
#: towards each light) and their weights
_LIGHT_MATRIX = np.column_stack([-v / np.linalg.norm(v) for v in (np.array([0.25, 0.35, -0.9]),
                                                                   np.array([-0.6, 0.2, -0.3]))]).astype(np.float32)
_LIGHT_W = np.array([0.55, 0.18], np.float32)
_AMBIENT = np.float32(0.42)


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
    """Renders on an undistorted pinhole canvas (same focal length, large enough to cover the real lens'
    field of view), where every primitive's silhouette is the convex hull of its projected corners; the
    image is then warped through the lens distortion with ``cv2.remap``."""

    def __init__(self, intr: Intrinsics) -> None:
        self.intr = intr
        w, h = intr.width, intr.height
        f = intr.fx
        self.has_distortion = bool(np.any(np.abs(intr.dist) > 0))
        if self.has_distortion:
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            norm = cv2.undistortPoints(pts, intr.k, intr.dist).reshape(h, w, 2)
            xn_lo, xn_hi = float(norm[..., 0].min()), float(norm[..., 0].max())
            yn_lo, yn_hi = float(norm[..., 1].min()), float(norm[..., 1].max())
        else:
            norm = None
            xn_lo, xn_hi = -intr.k[0, 2] / f, (w - 1 - intr.k[0, 2]) / f
            yn_lo, yn_hi = -intr.k[1, 2] / f, (h - 1 - intr.k[1, 2]) / f
        # canvas pixel (i, j) looks along normalised (xn_lo + j/f, yn_lo + i/f)
        self.cw = math.ceil((xn_hi - xn_lo) * f) + 3
        self.ch = math.ceil((yn_hi - yn_lo) * f) + 3
        self.cx0 = -xn_lo * f + 1.0
        self.cy0 = -yn_lo * f + 1.0
        xs = (np.arange(self.cw) - self.cx0) / f
        ys = (np.arange(self.ch) - self.cy0) / f
        xg, yg = np.meshgrid(xs, ys)
        d = np.dstack([xg, yg, np.ones_like(xg)])
        self.z_per_t = (1.0 / np.linalg.norm(d, axis=2)).astype(np.float32)
        self.dirs = (d * self.z_per_t[..., None]).astype(np.float32)
        #: the same rays laid out (3, N) for the fast shell caster
        self.pixel_angle = (self.z_per_t ** 2 / f).astype(np.float32)
        if norm is not None:
            self.map_x = (norm[..., 0] * f + self.cx0).astype(np.float32)
            self.map_y = (norm[..., 1] * f + self.cy0).astype(np.float32)
        else:
            self.map_x = (np.arange(w)[None, :] - intr.k[0, 2] + self.cx0 + np.zeros((h, 1))).astype(np.float32)
            self.map_y = (np.arange(h)[:, None] - intr.k[1, 2] + self.cy0 + np.zeros((1, w))).astype(np.float32)
        self._mask = np.zeros((self.ch, self.cw), np.uint8)
        # canvas pixels the warp actually reads (bilinear: the 2x2 around each sample)
        need = np.zeros((self.ch, self.cw), bool)
        mx = np.clip(self.map_x, 0, self.cw - 1)
        my = np.clip(self.map_y, 0, self.ch - 1)
        for dx in (0, 1):
            for dy in (0, 1):
                need[np.clip(np.floor(my).astype(int) + dy, 0, self.ch - 1),
                     np.clip(np.floor(mx).astype(int) + dx, 0, self.cw - 1)] = True
        need = cv2.dilate(need.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        self.needed = np.nonzero(need.ravel())[0]
        self.dirs_t = np.ascontiguousarray(self.dirs.reshape(-1, 3)[self.needed].T)
        self.pixel_angle_needed = self.pixel_angle.ravel()[self.needed]
        self.canvas_to_needed = np.full(self.ch * self.cw, -1, np.int64)
        self.canvas_to_needed[self.needed] = np.arange(len(self.needed))
        if norm is None:
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            norm = np.dstack([(u - intr.k[0, 2]) / f, (v - intr.k[1, 2]) / f])
        di = np.dstack([norm[..., 0], norm[..., 1], np.ones((h, w))])
        #: unit ray of every pixel of the real image (camera frame)
        self.image_dirs = (di / np.linalg.norm(di, axis=2, keepdims=True)).astype(np.float32)

    def to_image(self, canvas: np.ndarray, nearest: bool = False) -> np.ndarray:
        """Warp a canvas-sized array onto the real (distorted) image grid."""
        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(canvas, self.map_x, self.map_y, interp, borderMode=cv2.BORDER_REPLICATE)

    def project_hulls(self, corners_cam: np.ndarray) -> np.ndarray | None:
        """Canvas pixel coordinates of a convex point set (clipped at the near plane), or None if behind."""
        z = corners_cam[:, 2]
        front = z > NEAR_MM
        if not front.any():
            return None
        if not front.all():
            a = corners_cam[front][:, None, :]
            b = corners_cam[~front][None, :, :]
            s = (a[..., 2] - NEAR_MM) / (a[..., 2] - b[..., 2])
            pts = np.concatenate([corners_cam[front], (a + s[..., None] * (b - a)).reshape(-1, 3)])
        else:
            pts = corners_cam
        f = self.intr.fx
        return np.column_stack([pts[:, 0] / pts[:, 2] * f + self.cx0, pts[:, 1] / pts[:, 2] * f + self.cy0])


@dataclass
class Render:
    """One rendered view on the real image grid: linear RGB radiance (H×W×3 float32), z-depth (mm, inf =
    nothing), part ids (-1 room, <= -3 corridors, >= 0 index into the parts list) and world normals."""

    radiance: np.ndarray | None
    depth_mm: np.ndarray
    part: np.ndarray
    normal: np.ndarray


def _silhouettes(cam: RayCamera, corners_world: np.ndarray, rot_cw: np.ndarray, pos_wc: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Canvas pixel indices covered by each primitive's silhouette: (flat pixel index, primitive) pairs."""
    n = len(corners_world)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cam_pts = (corners_world - pos_wc) @ rot_cw.T  # (M, 8, 3)
    z = cam_pts[..., 2]
    f = cam.intr.fx
    all_front = (z > NEAR_MM).all(axis=1)
    zz = np.where(z > NEAR_MM, z, 1.0)
    px = cam_pts[..., 0] / zz * f + cam.cx0
    py = cam_pts[..., 1] / zz * f + cam.cy0
    pix_out, prim_out = [], []
    for k in np.nonzero((z > NEAR_MM).any(axis=1))[0]:
        if all_front[k]:
            pts = np.column_stack([px[k], py[k]])
        else:
            pts = cam.project_hulls(cam_pts[k])
            if pts is None:
                continue
        lo = pts.min(axis=0)
        hi = pts.max(axis=0)
        x0, y0 = max(int(lo[0]) - 1, 0), max(int(lo[1]) - 1, 0)
        x1, y1 = min(int(hi[0]) + 2, cam.cw), min(int(hi[1]) + 2, cam.ch)
        if x0 >= x1 or y0 >= y1:
            continue
        region = cam._mask[y0:y1, x0:x1]
        region[:] = 0
        rel = np.clip(pts - (x0, y0), -8 * cam.cw, 8 * cam.cw)
        hull = cv2.convexHull(np.round(rel * 4).astype(np.int32))
        cv2.fillConvexPoly(region, hull, 1, lineType=cv2.LINE_8, shift=2)
        # one pixel of margin so no ray on the silhouette's edge is missed
        cv2.polylines(region, [hull], True, 1, 1, cv2.LINE_8, shift=2)
        ys, xs = np.nonzero(region)
        if len(ys):
            pix_out.append((ys + y0) * cam.cw + (xs + x0))
            prim_out.append(np.full(len(ys), k))
    if not pix_out:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(pix_out), np.concatenate(prim_out)


def render_view(cam: RayCamera, rot_wc: np.ndarray, pos_wc: np.ndarray, world: World, parts: list[Part],
                shade: bool = True, geometry: bool = False) -> Render:
    """Ray-cast one camera (pose: ``p_scene = rot_wc @ p_cam + pos_wc``).

    ``shade``: compute the radiance image; ``geometry``: also warp part ids and normals onto the image grid
    (the depth is always returned).
    """
    # only the canvas pixels the lens warp reads are cast (index space: position in cam.needed)
    dirs_t = rot_wc.astype(np.float32) @ cam.dirs_t  # (3, Nn)
    hits = cast_shell_soa(pos_wc, dirs_t, world.shell)
    t, normal, material, u, v, part_id = hits.t, hits.normal, hits.material, hits.u, hits.v, hits.part
    lookup = cam.canvas_to_needed
    rot_cw = rot_wc.T
    prims = PrimitiveSet(parts)
    o = np.asarray(pos_wc, dtype=np.float64)
    bpix, bk = _silhouettes(cam, prims.b_corners, rot_cw, pos_wc)
    cpix, ck = _silhouettes(cam, prims.c_corners, rot_cw, pos_wc)
    bpix, cpix = lookup[bpix], lookup[cpix]
    bk, ck = bk[bpix >= 0], ck[cpix >= 0]
    bpix, cpix = bpix[bpix >= 0], cpix[cpix >= 0]
    tb = tc = None
    if len(bpix):
        d = dirs_t[:, bpix].T.astype(np.float64)
        tb, axis, sign, p_loc = box_pairs(o, d, prims.b_center[bk], prims.b_rot[bk], prims.b_half[bk])
        tb = tb.astype(t.dtype)  # the winner test below compares against t exactly
        np.minimum.at(t, bpix, tb)
    if len(cpix):
        dc = dirs_t[:, cpix].T.astype(np.float64)
        tc, side, pc = cylinder_pairs(o, dc, prims.c_center[ck], prims.c_rot[ck], prims.c_radius[ck],
                                      prims.c_hh[ck])
        tc = tc.astype(t.dtype)
        np.minimum.at(t, cpix, tc)
    if tb is not None:
        win = np.nonzero(np.isfinite(tb) & (tb == t[bpix]))[0]
        if len(win):
            sel, k, ax, sg, pl = bpix[win], bk[win], axis[win], sign[win], p_loc[win]
            rows = np.arange(len(win))
            rot = prims.b_rot[k]
            normal[sel] = rot[rows, :, ax] * sg[:, None]
            material[sel] = prims.b_mat[k, ax * 2 + (sg > 0)]
            half = prims.b_half[k]
            ua = np.where(ax == 0, 1, 0)
            va = np.where(ax == 2, 1, 2)
            u[sel] = pl[rows, ua] + half[rows, ua]
            v[sel] = pl[rows, va] + half[rows, va]
            part_id[sel] = prims.b_part[k]
    if tc is not None:
        win = np.nonzero(np.isfinite(tc) & (tc == t[cpix]))[0]
        if len(win):
            sel, k, sd, p = cpix[win], ck[win], side[win], pc[win]
            rad = prims.c_radius[k]
            n_loc = np.where(sd[:, None], np.column_stack([p[:, 0] / rad, p[:, 1] / rad, np.zeros(len(win))]),
                             np.column_stack([np.zeros(len(win)), np.zeros(len(win)), np.sign(p[:, 2])]))
            normal[sel] = np.einsum("pij,pj->pi", prims.c_rot[k], n_loc)
            which = np.where(sd, 0, np.where(p[:, 2] < 0, 1, 2))
            material[sel] = prims.c_mat[k, which]
            ang = np.arctan2(p[:, 1], p[:, 0])
            u[sel] = np.where(sd, (ang + np.pi) * rad, p[:, 0] + rad)
            v[sel] = np.where(sd, p[:, 2] + prims.c_hh[k], p[:, 1] + rad)
            part_id[sel] = prims.c_part[k]
    ch, cw = cam.ch, cam.cw
    n_canvas = ch * cw
    radiance = None
    if shade:
        rad = shade_pixels(world.lib, t, normal, material, u, v, dirs_t.T, cam.pixel_angle_needed)
        rad_c = np.zeros((n_canvas, 3), np.float32)
        rad_c[cam.needed] = rad
        radiance = cam.to_image(rad_c.reshape(ch, cw, 3))
    t_c = np.full(n_canvas, 1e9, np.float32)
    t_c[cam.needed] = np.minimum(t, 1e9)
    depth_c = t_c.reshape(ch, cw) * cam.z_per_t
    depth = cam.to_image(depth_c, nearest=True)
    depth[depth >= 1e8] = np.inf
    if geometry:
        pc = np.full(n_canvas, -2.0, np.float32)
        pc[cam.needed] = part_id
        nc = np.zeros((n_canvas, 3), np.float32)
        nc[cam.needed] = normal
        part_img = cam.to_image(pc.reshape(ch, cw), nearest=True).astype(np.int32)
        normal_img = cam.to_image(nc.reshape(ch, cw, 3), nearest=True)
    else:
        part_img = np.zeros((0, 0), np.int32)
        normal_img = np.zeros((0, 0, 3), np.float32)
    return Render(radiance, depth, part_img, normal_img)


def shade_pixels(lib: MaterialLibrary, t: np.ndarray, normal: np.ndarray, material: np.ndarray, u: np.ndarray,
                 v: np.ndarray, dirs: np.ndarray, pixel_angle: np.ndarray) -> np.ndarray:
    """Linear radiance (N×3) of hit points: albedo × (ambient + Lambert) + highlight."""
    finite = np.isfinite(t)
    tt = np.where(finite, t, 1e5).astype(np.float32)
    normal = normal.astype(np.float32)
    cos_view = np.abs(np.einsum("nc,nc->n", normal, dirs))
    footprint = tt * pixel_angle / np.maximum(cos_view, 0.15)
    albedo = lib.sample(material, u.astype(np.float32), v.astype(np.float32), footprint)
    light = normal @ _LIGHT_MATRIX
    np.maximum(light, 0.0, out=light)
    shading = _AMBIENT + light @ _LIGHT_W
    out = albedo * shading[:, None]
    spec = lib.specular[material]
    shiny = np.nonzero(spec > 0)[0]
    if len(shiny):
        lv = _LIGHT_MATRIX[:, 0]
        half = lv[None, :] - dirs[shiny]
        half /= np.linalg.norm(half, axis=1, keepdims=True) + 1e-9
        nh = np.clip(np.einsum("nc,nc->n", normal[shiny], half), 0.0, 1.0)
        out[shiny] += (spec[shiny] * nh ** 40 * 0.8)[:, None]
    out[~finite] = 0.0
    return out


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
            n = math.ceil(length) | 1
            kernel = np.zeros((n, n), np.float32)
            c = n // 2
            for s in np.linspace(-0.5, 0.5, 2 * n):
                kernel[round(c + s * blur_px[1]), round(c + s * blur_px[0])] += 1.0
            kernel /= kernel.sum()
            img = cv2.filter2D(img, -1, kernel)
        img = img * (self.vignette * (gain * self.gain_scale))[..., None]
        if m.bayer:
            mono = img[self._rows, self._cols, self.mosaic_channel]
        else:
            mono = img
        electrons = np.clip(mono, 0.0, 1.2) * m.full_well_e
        noise_e = np.sqrt(electrons + (m.read_noise_dn / 255.0 * m.full_well_e) ** 2)
        electrons = electrons + noise_e * self.rng.standard_normal(electrons.shape, dtype=np.float32)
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
        rot, pos = self.pose(t_s)
        p = self.trajectory.evaluate(t_s)
        parts = self.world.parts(self.state_at(t_s), p.rot[0], p.pos_mm[0])
        view = render_view(self.camera, rot, pos, self.world, parts, shade=False, geometry=True)
        z = view.depth_mm
        self.last_true_mm = z
        self.last_part = view.part
        return self.sense(z, view.normal, self.camera.image_dirs @ rot.T.astype(np.float32))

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
