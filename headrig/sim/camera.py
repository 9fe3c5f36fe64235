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
from typing import TYPE_CHECKING

import cv2
import numpy as np

from headrig.sim.geometry import (
    SHELL_NORMALS,
    Part,
    PrimitiveSet,
    box_pairs_from,
    cast_shell_rays,
    cylinder_pairs_from,
    rotate_rays,
)
from headrig.sim.rig import Mount, right_camera_mount, rpy_matrix
from headrig.sim.scene import CameraModel, DepthModel
from headrig.sim.textures import MaterialLibrary
from headrig.sim.trajectory import Trajectory
from headrig.sim.world import World, WorldState

if TYPE_CHECKING:
    from headrig.calibration_io import StereoCalibration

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
    """Casts one ray per pixel of the real (distorted) image. Each primitive is tested only on the pixels of
    its silhouette: the convex hull of its corners on an undistorted pinhole *canvas* (same focal length,
    large enough to cover the lens' field of view) bent through the lens model into the image."""

    def __init__(self, intr: Intrinsics) -> None:
        self.intr = intr
        w, h = intr.width, intr.height
        f = intr.fx
        self.has_distortion = bool(np.any(np.abs(intr.dist) > 0))
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        if self.has_distortion:
            pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            norm = cv2.undistortPoints(pts, intr.k, intr.dist).reshape(h, w, 2)
        else:
            norm = np.dstack([(u - intr.k[0, 2]) / f, (v - intr.k[1, 2]) / f])
        xn_lo, xn_hi = float(norm[..., 0].min()), float(norm[..., 0].max())
        yn_lo, yn_hi = float(norm[..., 1].min()), float(norm[..., 1].max())
        # canvas pixel (i, j) looks along normalised (xn_lo + (j - 1)/f, yn_lo + (i - 1)/f)
        self.cw = math.ceil((xn_hi - xn_lo) * f) + 3
        self.ch = math.ceil((yn_hi - yn_lo) * f) + 3
        self.cx0 = -xn_lo * f + 1.0
        self.cy0 = -yn_lo * f + 1.0
        di = np.dstack([norm[..., 0], norm[..., 1], np.ones((h, w))])
        dirs = di / np.linalg.norm(di, axis=2, keepdims=True)
        #: unit ray of every pixel of the real image (camera frame), H×W×3 and laid out (3, N)
        self.image_dirs = dirs.astype(np.float32)
        self.rays_t = np.ascontiguousarray(self.image_dirs.reshape(-1, 3).T)
        #: z-depth per unit of ray length
        self.z_per_t = self.image_dirs[..., 2].ravel().copy()
        # angle one pixel spans along its ray (the lens makes it vary over the image): the mip footprint
        gx = np.linalg.norm(np.diff(dirs, axis=1, append=dirs[:, -1:] * 2 - dirs[:, -2:-1]), axis=2)
        gy = np.linalg.norm(np.diff(dirs, axis=0, append=dirs[-1:] * 2 - dirs[-2:-1]), axis=2)
        self.pixel_angle = np.maximum(gx, gy).astype(np.float32).ravel()
        self._mask = np.zeros((h, w), np.uint8)
        self._canvas_rect = np.array([[-0.5, -0.5], [self.cw - 0.5, -0.5], [self.cw - 0.5, self.ch - 0.5],
                                      [-0.5, self.ch - 0.5]], np.float32)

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

    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image pixel of normalised pinhole coordinates through the plumb-bob lens model."""
        k = self.intr.k
        d = np.zeros(5)
        d[:min(5, len(self.intr.dist))] = self.intr.dist[:5]
        k1, k2, p1, p2, k3 = d
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
        return k[0, 0] * xd + k[0, 2], k[1, 1] * yd + k[1, 2]

    def silhouettes(self, corners_world: np.ndarray, rot_cw: np.ndarray, pos_wc: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Image pixels covered by each primitive's silhouette: (flat pixel index, primitive) pairs.

        Each outline is the convex hull of the projected corners on the pinhole canvas, clipped to the canvas
        (the lens model is only one-to-one over the field of view), its edges sampled densely and bent
        through the lens; the hull of those points, grown by a pixel, is filled in the image.
        """
        n = len(corners_world)
        if n == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        cam_pts = (corners_world - pos_wc) @ rot_cw.T  # (M, 8, 3)
        z = cam_pts[..., 2]
        f = self.intr.fx
        front = z > NEAR_MM
        all_front = front.all(axis=1)
        zz = np.where(front, z, 1.0)
        px = cam_pts[..., 0] / zz * f + self.cx0
        py = cam_pts[..., 1] / zz * f + self.cy0
        # canvas bounding boxes of the primitives wholly in front, all at once: most are off screen
        on_canvas = ((px.max(axis=1) >= -2) & (px.min(axis=1) < self.cw + 2) & (py.max(axis=1) >= -2)
                     & (py.min(axis=1) < self.ch + 2))
        candidates = np.nonzero((all_front & on_canvas) | (front.any(axis=1) & ~all_front))[0]
        polys: list[np.ndarray] = []
        prims: list[int] = []
        corners_px = np.stack([px, py], axis=-1).astype(np.float32)
        for k in candidates:
            if all_front[k]:
                pts = corners_px[k]
            else:
                hull_pts = self.project_hulls(cam_pts[k])
                if hull_pts is None:
                    continue
                pts = hull_pts
            hull = cv2.convexHull(pts.astype(np.float32))
            _area, clipped = cv2.intersectConvexConvex(hull, self._canvas_rect)
            if clipped is None or len(clipped) < 3:
                continue
            polys.append(clipped.reshape(-1, 2))
            prims.append(int(k))
        if not polys:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        # every polygon's edges sampled and bent through the lens in one pass
        counts = np.array([len(p) for p in polys])
        verts = np.concatenate(polys).astype(np.float64)
        starts = np.repeat(np.cumsum(counts) - counts, counts)
        nxt = np.arange(len(verts)) + 1
        nxt[np.cumsum(counts) - 1] = starts[np.cumsum(counts) - 1]
        s = np.linspace(0.0, 1.0, _EDGE_SAMPLES, endpoint=False)
        seg = verts[:, None, :] + s[None, :, None] * (verts[nxt] - verts)[:, None, :]
        u, v = self.distort((seg[..., 0] - self.cx0) / f, (seg[..., 1] - self.cy0) / f)
        img = np.stack([u, v], axis=-1).reshape(-1, _EDGE_SAMPLES, 2)
        w, h = self.intr.width, self.intr.height
        flat = img.reshape(-1, 2)
        starts_pts = (np.cumsum(counts) - counts) * _EDGE_SAMPLES
        lo = np.floor(np.minimum.reduceat(flat, starts_pts, axis=0)).astype(np.int64) - 2
        hi = np.ceil(np.maximum.reduceat(flat, starts_pts, axis=0)).astype(np.int64) + 3
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, (w, h))
        fixed = np.round(flat * 4).astype(np.int32)
        pix_out: list[np.ndarray] = []
        sizes: list[int] = []
        for i in range(len(prims)):
            u0, v0 = int(lo[i, 0]), int(lo[i, 1])
            u1, v1 = int(hi[i, 0]), int(hi[i, 1])
            if u0 >= u1 or v0 >= v1:
                sizes.append(0)
                continue
            region = self._mask[v0:v1, u0:u1]
            region[:] = 0
            # the bent outline, filled as it is (it may no longer be quite convex), plus a pixel of margin
            # all round so no ray on the silhouette's edge is missed
            poly = fixed[starts_pts[i]:starts_pts[i] + counts[i] * _EDGE_SAMPLES] - (4 * u0, 4 * v0)
            cv2.fillPoly(region, [poly], 1, lineType=cv2.LINE_8, shift=2)
            cv2.polylines(region, [poly], True, 1, 2, cv2.LINE_8, shift=2)
            ys, xs = np.nonzero(region)
            sizes.append(len(ys))
            if len(ys):
                pix_out.append((ys + v0) * w + (xs + u0))
        if not pix_out:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(pix_out), np.repeat(np.asarray(prims), sizes)


#: points per polygon edge when bending silhouettes through the lens
_EDGE_SAMPLES = 8


@dataclass
class Render:
    """One rendered view on the image grid: linear RGB radiance (H×W×3 float32), z-depth (mm, inf =
    nothing), part ids (-1 room, <= -3 corridors, >= 0 index into the parts list) and world normals
    (the last two only when asked for)."""

    radiance: np.ndarray | None
    depth_mm: np.ndarray
    part: np.ndarray
    normal: np.ndarray


def render_view(cam: RayCamera, rot_wc: np.ndarray, pos_wc: np.ndarray, world: World, parts: list[Part],
                shade: bool = True, geometry: bool = False, prims: PrimitiveSet | None = None) -> Render:
    """Ray-cast one camera (pose: ``p_scene = rot_wc @ p_cam + pos_wc``).

    ``shade``: compute the radiance image; ``geometry``: also return part ids and normals (the depth is
    always returned). ``prims``: the parts stacked already (both cameras of a pair share them).
    """
    w, h = cam.intr.width, cam.intr.height
    d = rotate_rays(rot_wc, cam.rays_t)  # (3, N)
    sh = cast_shell_rays(pos_wc, d, world.shell)
    t, material, u, v, part_id = sh.t, sh.material, sh.u, sh.v, sh.part
    rot_cw = rot_wc.T
    if prims is None:
        prims = PrimitiveSet(parts)
    o = np.asarray(pos_wc, dtype=np.float64)
    bpix, bk = cam.silhouettes(prims.b_corners, rot_cw, pos_wc)
    cpix, ck = cam.silhouettes(prims.c_corners, rot_cw, pos_wc)
    tb = tc = None
    if len(bpix):
        tb, axis, sign, p_loc = box_pairs_from(o, d[:, bpix], prims.b_center, prims.b_rot, prims.b_half, bk)
        np.minimum.at(t, bpix, tb)
    if len(cpix):
        tc, side, pc = cylinder_pairs_from(o, d[:, cpix], prims.c_center, prims.c_rot, prims.c_radius, prims.c_hh, ck)
        np.minimum.at(t, cpix, tc)
    # part pixels: their normals (world) in a side table
    sel_list: list[np.ndarray] = []
    nrm_list: list[np.ndarray] = []
    if tb is not None:
        win = np.nonzero(np.isfinite(tb) & (tb == t[bpix]))[0]
        if len(win):
            sel, k, ax, sg = bpix[win], bk[win], axis[win].astype(np.int64), sign[win]
            px_, py_, pz_ = (c[win] for c in p_loc)
            sel_list.append(sel)
            # the entry face's normal is the box axis' column of its rotation, signed
            rot_flat = prims.b_rot.reshape(-1)
            base = k * 9 + ax
            nrm_list.append(np.column_stack([np.take(rot_flat, base) * sg, np.take(rot_flat, base + 3) * sg,
                                             np.take(rot_flat, base + 6) * sg]))
            material[sel] = np.take(prims.b_mat.reshape(-1), k * 6 + ax * 2 + (sg > 0))
            half = prims.b_half.astype(np.float32)
            hx, hy, hz = (np.take(half[:, j], k) for j in range(3))
            # surface coordinates from the face's low corner: x faces (y, z), y faces (x, z), z faces (x, y)
            u[sel] = np.where(ax == 0, py_ + hy, px_ + hx)
            v[sel] = np.where(ax == 2, py_ + hy, pz_ + hz)
            part_id[sel] = np.take(prims.b_part, k)
    if tc is not None:
        win = np.nonzero(np.isfinite(tc) & (tc == t[cpix]))[0]
        if len(win):
            sel, k, sd = cpix[win], ck[win], side[win]
            qx, qy, qz = (c[win] for c in pc)
            rad = np.take(prims.c_radius.astype(np.float32), k)
            zero = np.zeros(len(win), np.float32)
            # side: radial normal; caps: ±axis
            n_loc = np.where(sd[:, None], np.column_stack([qx / rad, qy / rad, zero]),
                             np.column_stack([zero, zero, np.sign(qz)]))
            sel_list.append(sel)
            nrm_list.append(np.einsum("pij,pj->pi", prims.c_rot[k], n_loc))
            which = np.where(sd, 0, np.where(qz < 0, 1, 2))
            material[sel] = prims.c_mat[k, which]
            ang = np.arctan2(qy, qx)
            u[sel] = np.where(sd, (ang + np.float32(np.pi)) * rad, qx + rad)
            v[sel] = np.where(sd, qz + np.take(prims.c_hh.astype(np.float32), k), qy + rad)
            part_id[sel] = np.take(prims.c_part, k)
    # where both a box and a cylinder won (equal t), the later write wins everywhere: keep one entry per pixel
    if sel_list:
        part_sel = np.concatenate(sel_list)
        part_nrm = np.concatenate(nrm_list).astype(np.float32)
    else:
        part_sel = np.zeros(0, np.int64)
        part_nrm = np.zeros((0, 3), np.float32)
    radiance = None
    if shade:
        rad_flat = shade_pixels(world.lib, t, sh.face, sh.cos_view, material, u, v, d, cam.pixel_angle, part_sel,
                                part_nrm)
        radiance = rad_flat.reshape(h, w, 3)
    depth = (np.minimum(t, 1e9) * cam.z_per_t).reshape(h, w)
    depth[depth >= 1e8] = np.inf
    if geometry:
        part_img = part_id.reshape(h, w).astype(np.int32)
        normal = SHELL_NORMALS[sh.face]
        normal[part_sel] = part_nrm
        normal_img = normal.reshape(h, w, 3)
    else:
        part_img = np.zeros((0, 0), np.int32)
        normal_img = np.zeros((0, 0, 3), np.float32)
    return Render(radiance, depth, part_img, normal_img)


#: Lambert + ambient shading of each shell face (indexed like SHELL_NORMALS)
_SHELL_LIGHT = (_AMBIENT + np.maximum(SHELL_NORMALS @ _LIGHT_MATRIX, 0.0) @ _LIGHT_W).astype(np.float32)


def shade_pixels(lib: MaterialLibrary, t: np.ndarray, face: np.ndarray, cos_view: np.ndarray, material: np.ndarray,
                 u: np.ndarray, v: np.ndarray, dirs: np.ndarray, pixel_angle: np.ndarray, part_sel: np.ndarray,
                 part_normal: np.ndarray) -> np.ndarray:
    """Linear radiance (N×3) of hit points: albedo × (ambient + Lambert) + highlight.

    Shell pixels take their shading from their face (``face``, ``cos_view`` from the shell cast); the
    pixels ``part_sel`` that hit parts have their own normals ``part_normal`` (world).
    """
    shading = np.take(_SHELL_LIGHT, face)
    cosv = cos_view.copy()
    if len(part_sel):
        light = part_normal @ _LIGHT_MATRIX
        np.maximum(light, 0.0, out=light)
        shading[part_sel] = _AMBIENT + light @ _LIGHT_W
        dsel = dirs[:, part_sel]
        cosv[part_sel] = np.abs(part_normal[:, 0] * dsel[0] + part_normal[:, 1] * dsel[1]
                                + part_normal[:, 2] * dsel[2])
    finite = np.isfinite(t)
    all_finite = bool(finite.all())  # the room is closed: every ray hits something
    tt = t if all_finite else np.where(finite, t, np.float32(1e5))
    footprint = tt * pixel_angle / np.maximum(cosv, np.float32(0.15))
    albedo = lib.sample(material, u, v, footprint)
    albedo *= shading[:, None]
    spec = np.take(lib.specular, material)
    shiny = np.nonzero(spec > 0)[0]
    if len(shiny):
        normal = SHELL_NORMALS[face[shiny]]
        if len(part_sel):
            slot = np.full(len(t), -1, np.int32)
            slot[part_sel] = np.arange(len(part_sel), dtype=np.int32)
            idx = slot[shiny]
            on_part = idx >= 0
            normal[on_part] = part_normal[idx[on_part]]
        lv = _LIGHT_MATRIX[:, 0]
        hx, hy, hz = (lv[j] - dirs[j, shiny] for j in range(3))
        norm = np.sqrt(hx * hx + hy * hy + hz * hz) + np.float32(1e-9)
        nh = np.clip((normal[:, 0] * hx + normal[:, 1] * hy + normal[:, 2] * hz) / norm, 0.0, 1.0)
        albedo[shiny] += (spec[shiny] * nh ** 40 * 0.8)[:, None]
    if not all_finite:
        albedo[~finite] = 0.0
    return albedo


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
        scale = self.vignette * np.float32(gain * self.gain_scale)
        if m.bayer:
            # RGGB: each photosite samples one channel (the vignette and gain apply per photosite)
            mono = np.empty(img.shape[:2], np.float32)
            mono[0::2, 0::2] = img[0::2, 0::2, 0]
            mono[0::2, 1::2] = img[0::2, 1::2, 1]
            mono[1::2, 0::2] = img[1::2, 0::2, 1]
            mono[1::2, 1::2] = img[1::2, 1::2, 2]
            mono *= scale
        else:
            mono = img * scale[..., None]
        electrons = np.clip(mono, 0.0, 1.2) * np.float32(m.full_well_e)
        noise_e = np.sqrt(electrons + (m.read_noise_dn / 255.0 * m.full_well_e) ** 2)
        electrons = electrons + noise_e * self.rng.standard_normal(electrons.shape, dtype=np.float32)
        dn12 = np.clip(electrons / m.full_well_e * 4095.0, 0, 4095).astype(np.int32)
        out8 = np.take(_GAMMA, dn12)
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
        self._calibration: StereoCalibration | None = None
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
        prims = PrimitiveSet(parts)
        left = render_view(self.camera, rl, pl, self.world, parts, prims=prims)
        right = render_view(self.camera, rr, pr, self.world, parts, prims=prims)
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

    @property
    def calibration(self) -> StereoCalibration:
        """The head's exact calibration (what the stereo driver publishes for a twin): both cameras' K and
        plumb-bob D, and ``[R|T]`` mapping left-camera points into the right camera."""
        from headrig.calibration_io import CameraModel as CalibCamera
        from headrig.calibration_io import StereoCalibration

        if self._calibration is None:
            k, d = self.intr.k, self.intr.dist
            # right camera in the left camera frame: p_left = R_lr p_right + t_lr; OpenCV's [R|T] is the inverse
            r_lr = self.right_rot
            t_lr = np.array([self.model.baseline_mm, 0.0, 0.0]) / 1000.0
            cam = CalibCamera(self.intr.width, self.intr.height, k.copy(), np.asarray(d, float).copy(), "plumb_bob",
                              "left")
            right = CalibCamera(self.intr.width, self.intr.height, k.copy(), np.asarray(d, float).copy(),
                                "plumb_bob", "right")
            self._calibration = StereoCalibration(cam, right, r_lr.T, -(r_lr.T @ t_lr),
                                                  source="simulated head (exact)").with_rectification()
        return self._calibration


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
        dirs = rotate_rays(rot, self.camera.rays_t)
        h, w = z.shape
        return self.sense(z, view.normal, np.moveaxis(dirs.reshape(3, h, w), 0, -1))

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
        cos_inc = np.abs(normal_world[..., 0] * dirs_world[..., 0] + normal_world[..., 1] * dirs_world[..., 1]
                         + normal_world[..., 2] * dirs_world[..., 2])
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
            edges = grown & (rng.random(edges.shape, dtype=np.float32) < 0.7) | edges
        zm = zz / 1000.0
        if m.sigma_override_mm > 0:
            sigma = np.full(z.shape, m.sigma_override_mm)
        else:
            sigma = m.sigma_a_mm + m.sigma_b_mm_per_m2 * (zm - 0.4) ** 2
        noisy: np.ndarray = zz + sigma * rng.standard_normal(z.shape, dtype=np.float32)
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
