"""Stereo geometry (pure numerics): rectification, sparse and dense disparity, triangulation with uncertainty.

Conventions:

* Rectified images follow OpenCV's ``stereoRectify`` with zero disparity at infinity: a left pixel ``(x, y)``
  matches the right pixel ``(x - d, y)`` with disparity ``d > 0``.
* 3-D points come out in the *rectified left* optical frame (``camera_left_rect``: z forward, x right,
  y down, metres); :meth:`StereoRectifier.rect_to_left` rotates them into ``camera_left``.
* Depth is ``Z = f·B / (d + doffs)`` where ``doffs = cx_right - cx_left`` of the rectified projections (0 after
  ``stereoRectify``; non-zero for datasets such as Middlebury).
* Per-point uncertainty is first-order: ``σ_Z = Z² σ_d / (f B)``; the full 3×3 covariance propagates
  independent pixel noise ``σ_xy`` and disparity noise ``σ_d`` through the triangulation Jacobian.

Typical use by visual odometry (one call per frame, ~300 tracked features)::

    stereo = SparseStereo(calibration)              # rectification maps computed once
    left_r, right_r = stereo.rectify(left, right)   # grey, rectified
    res = stereo.match(left_r, right_r, features)   # features: N×2 rectified-left pixels
    res.points_m[res.valid], res.sigma_z_m[res.valid], res.covariance_m2[res.valid]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from headrig.fusion.calibration import StereoCalibration, StereoRectification
from headrig.messages import DepthImage, PointCloud

# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class RectifiedGeometry:
    """What triangulation needs from a rectified pair (pixels and metres)."""

    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    doffs_px: float = 0.0
    focal_y_px: float | None = None

    def __post_init__(self) -> None:
        if self.focal_px <= 0 or self.baseline_m <= 0:
            raise ValueError(f"focal length and baseline must be > 0, found f={self.focal_px} B={self.baseline_m}")

    @property
    def fy_px(self) -> float:
        return self.focal_y_px if self.focal_y_px is not None else self.focal_px

    @classmethod
    def from_rectification(cls, rect: StereoRectification) -> RectifiedGeometry:
        if not rect.is_horizontal:
            raise ValueError("vertical stereo rectification is not supported (the right camera is above/below)")
        return cls(rect.focal_px, float(rect.p1[0, 2]), float(rect.p1[1, 2]), rect.baseline_m,
                   float(rect.p2[0, 2] - rect.p1[0, 2]), float(rect.p1[1, 1]))

    def depth_from_disparity(self, disparity_px: np.ndarray) -> np.ndarray:
        """Depth (m) for disparities; NaN where the disparity is invalid or at/behind infinity."""
        d = np.asarray(disparity_px, dtype=np.float64) + self.doffs_px
        with np.errstate(divide="ignore", invalid="ignore"):
            z = self.focal_px * self.baseline_m / d
        z[~(d > 0)] = np.nan
        return z

    def disparity_from_depth(self, depth_m: np.ndarray | float) -> np.ndarray:
        return self.focal_px * self.baseline_m / np.asarray(depth_m, dtype=np.float64) - self.doffs_px


@dataclass(frozen=True, eq=False)
class Triangulation:
    """3-D points of N image features (NaN rows where the disparity was invalid)."""

    points_m: np.ndarray
    sigma_z_m: np.ndarray
    covariance_m2: np.ndarray


def triangulate(points_xy: np.ndarray, disparity_px: np.ndarray, geometry: RectifiedGeometry,
                sigma_disparity_px: float | np.ndarray = 0.25, sigma_pixel_px: float = 0.3) -> Triangulation:
    """Metric 3-D points (rectified left frame) from rectified left pixels and their disparities.

    ``sigma_disparity_px`` may be one value or one per point.
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    z = geometry.depth_from_disparity(np.asarray(disparity_px).reshape(-1))
    f, fy = geometry.focal_px, geometry.fy_px
    x = (pts[:, 0] - geometry.cx_px) * z / f
    y = (pts[:, 1] - geometry.cy_px) * z / fy
    points = np.column_stack([x, y, z])
    dd = np.asarray(disparity_px, dtype=np.float64).reshape(-1) + geometry.doffs_px
    sd = np.broadcast_to(np.asarray(sigma_disparity_px, dtype=np.float64), z.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        dz_dd = -z / dd
        sigma_z = np.abs(dz_dd) * sd
        # Jacobian of (X, Y, Z) w.r.t. (x, y, d)
        jac = np.zeros((len(z), 3, 3))
        jac[:, 0, 0] = z / f
        jac[:, 0, 2] = -x / dd
        jac[:, 1, 1] = z / fy
        jac[:, 1, 2] = -y / dd
        jac[:, 2, 2] = dz_dd
    var = np.stack([np.full_like(z, sigma_pixel_px ** 2), np.full_like(z, sigma_pixel_px ** 2), sd ** 2], axis=1)
    cov = np.einsum("nij,nj,nkj->nik", jac, var, jac)
    return Triangulation(points, sigma_z, cov)


# --------------------------------------------------------------------------- rectification


def to_grey(image: np.ndarray) -> np.ndarray:
    """8-bit grey from mono8 / rgb8 (treats 3-channel input as RGB)."""
    if image.ndim == 2:
        return image
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


class StereoRectifier:
    """Undistort-and-rectify both cameras with maps computed once (fixed-point maps for speed)."""

    def __init__(self, calibration: StereoCalibration, interpolation: int = cv2.INTER_LINEAR) -> None:
        self.calibration = calibration
        self.rectification = calibration.rectify()
        self.geometry = RectifiedGeometry.from_rectification(self.rectification)
        self.interpolation = interpolation
        rect = self.rectification
        size = calibration.size
        self._maps = []
        for cam, r, p in ((calibration.left, rect.r1, rect.p1), (calibration.right, rect.r2, rect.p2)):
            if cam.is_fisheye:
                m1, m2 = cv2.fisheye.initUndistortRectifyMap(cam.k, cam.opencv_distortion(), r, p, size,
                                                             cv2.CV_16SC2)
            else:
                m1, m2 = cv2.initUndistortRectifyMap(cam.k, cam.opencv_distortion(), r, p, size, cv2.CV_16SC2)
            self._maps.append((m1, m2))

    @property
    def size(self) -> tuple[int, int]:
        return self.calibration.size

    def _check(self, image: np.ndarray, side: str) -> None:
        if (image.shape[1], image.shape[0]) != self.size:
            raise ValueError(f"{side} image is {image.shape[1]}x{image.shape[0]}, the calibration is for "
                             f"{self.size[0]}x{self.size[1]}")

    def rectify_left(self, image: np.ndarray) -> np.ndarray:
        self._check(image, "left")
        m1, m2 = self._maps[0]
        return cv2.remap(image, m1, m2, self.interpolation)

    def rectify_right(self, image: np.ndarray) -> np.ndarray:
        self._check(image, "right")
        m1, m2 = self._maps[1]
        return cv2.remap(image, m1, m2, self.interpolation)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.rectify_left(left), self.rectify_right(right)

    def rectify_points(self, points_xy: np.ndarray, side: str = "left") -> np.ndarray:
        """Raw (distorted) pixel coordinates → rectified pixel coordinates, N×2."""
        cam = self.calibration.left if side == "left" else self.calibration.right
        r, p = ((self.rectification.r1, self.rectification.p1) if side == "left"
                else (self.rectification.r2, self.rectification.p2))
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 1, 2)
        if cam.is_fisheye:
            out = cv2.fisheye.undistortPoints(pts, cam.k, cam.opencv_distortion(), R=r, P=p)
        else:
            out = cv2.undistortPoints(pts, cam.k, cam.opencv_distortion(), R=r, P=p)
        return out.reshape(-1, 2)

    def rect_to_left(self, points_m: np.ndarray) -> np.ndarray:
        """Points (N×3) in the rectified left frame → the (unrectified) ``camera_left`` frame."""
        return np.asarray(points_m) @ self.rectification.r1  # (R1ᵀ p)ᵀ = pᵀ R1

    def covariance_rect_to_left(self, covariance_m2: np.ndarray) -> np.ndarray:
        r1 = self.rectification.r1
        return np.einsum("ji,njk,kl->nil", r1, covariance_m2, r1)


# --------------------------------------------------------------------------- sparse stereo


@dataclass(frozen=True, eq=False)
class SparseStereoResult:
    """Per-feature results, all arrays of length N in the order of the input points.

    ``valid`` = matched, unique and left-right consistent; elsewhere ``disparity_px``/``points_m`` are NaN.
    ``status`` says why a feature failed (see :data:`SPARSE_STATUS`).
    """

    disparity_px: np.ndarray
    valid: np.ndarray
    score: np.ndarray
    status: np.ndarray
    points_m: np.ndarray
    sigma_z_m: np.ndarray
    covariance_m2: np.ndarray


#: status codes of :class:`SparseStereoResult`
SPARSE_STATUS = {0: "ok", 1: "outside image", 2: "no texture", 3: "low score", 4: "at search limit",
                 5: "not unique", 6: "left-right check"}


class SparseStereoMatcher:
    """Matches rectified-left features along the same row of the rectified right image.

    ZNCC (``cv2.matchTemplate``, ``TM_CCOEFF_NORMED``) of a ``patch_px`` square over the disparity range
    ``[min_disparity, min_disparity + num_disparities)``; the peak is refined to sub-pixel by a parabola and
    must be unique (``uniqueness``: the best cost 1-ZNCC must beat any other peak's by this factor) and pass a
    left-right check: the right patch searched back along the left row lands within ``lr_tolerance_px``.
    Patches are sampled at the features' sub-pixel rows (bilinear), so rows need not be integer.
    """

    def __init__(self, min_disparity: int = 0, num_disparities: int = 64, patch_px: int = 11,
                 min_score: float = 0.7, uniqueness: float = 0.15, lr_tolerance_px: float = 1.0,
                 min_texture: float = 2.0) -> None:
        if num_disparities < 3:
            raise ValueError(f"num_disparities must be >= 3, found {num_disparities}")
        if patch_px < 3 or patch_px % 2 == 0:
            raise ValueError(f"patch_px must be odd and >= 3, found {patch_px}")
        self.min_disparity = int(min_disparity)
        self.num_disparities = int(num_disparities)
        self.patch_px = int(patch_px)
        self.min_score = float(min_score)
        self.uniqueness = float(uniqueness)
        self.lr_tolerance_px = float(lr_tolerance_px)
        self.min_texture = float(min_texture)

    @property
    def max_disparity(self) -> int:
        return self.min_disparity + self.num_disparities - 1

    def match(self, left: np.ndarray, right: np.ndarray, points_xy: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(disparity_px float32 with NaN, score float32, status uint8) for N×2 rectified-left points."""
        left = to_grey(left)
        right = to_grey(right)
        if left.shape != right.shape:
            raise ValueError(f"left {left.shape} and right {right.shape} images differ in size")
        pts = np.asarray(points_xy, dtype=np.float32).reshape(-1, 2)
        n = len(pts)
        disp = np.full(n, np.nan, np.float32)
        score = np.zeros(n, np.float32)
        status = np.zeros(n, np.uint8)
        if n == 0:
            return disp, score, status
        height, width = left.shape
        half = self.patch_px // 2
        dmin, dmax = self.min_disparity, self.max_disparity
        x, y = pts[:, 0], pts[:, 1]
        inside = (x >= half) & (x <= width - 1 - half) & (y >= half) & (y <= height - 1 - half)
        status[~inside] = 1
        idx = np.flatnonzero(inside)
        if idx.size == 0:
            return disp, score, status
        x, y = x[idx], y[idx]
        # forward: left patch at x against right centres x - dmax ... x - dmin
        scores, texture = self._zncc(left, right, x, y, x - dmax)
        no_texture = texture < self.min_texture
        # candidates whose right patch would leave the image are border replicas, not data
        first_ok = np.maximum(0, np.ceil(half - (x - dmax))).astype(np.int64)
        last_ok = np.minimum(self.num_disparities - 1, np.floor(width - 1 - half - (x - dmax))).astype(np.int64)
        j, best, delta, unique, at_limit = self._peaks(scores, first_ok, last_ok)
        x_right = x - dmax + j + delta
        code = np.zeros(idx.size, np.uint8)
        code[at_limit] = 4
        code[~unique] = 5
        code[best < self.min_score] = 3
        code[no_texture] = 2
        code[last_ok - first_ok < 2] = 1
        cand = np.flatnonzero(code == 0)
        if cand.size:
            # left-right check: the right patch, searched back along the left row, must land on x
            xr, yc = x_right[cand].astype(np.float32), y[cand]
            back, _ = self._zncc(right, left, xr, yc, xr + dmin)
            first_l = np.maximum(0, np.ceil(half - (xr + dmin))).astype(np.int64)
            last_l = np.minimum(self.num_disparities - 1, np.floor(width - 1 - half - (xr + dmin))).astype(np.int64)
            k, _b, kdelta, _u, _lim = self._peaks(back, first_l, last_l)
            x_back = xr + dmin + k + kdelta
            bad = (np.abs(x_back - x[cand]) > self.lr_tolerance_px) | (last_l < first_l)
            code[cand[bad]] = 6
        ok = code == 0
        disp[idx[ok]] = (x - x_right)[ok]
        score[idx] = best
        status[idx] = code
        return disp, score, status

    def _zncc(self, src: np.ndarray, dst: np.ndarray, x: np.ndarray, y: np.ndarray, strip_x0: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """ZNCC of the ``src`` patches centred at (x, y) with ``dst`` patches centred at
        (strip_x0 + k, y), k = 0 … num_disparities-1: (M×D scores, M template standard deviations)."""
        p, nd = self.patch_px, self.num_disparities
        half = p // 2
        m = x.size
        strip_w = nd - 1 + p
        offs = np.arange(-half, half + 1, dtype=np.float32)
        # one bilinear remap for all templates and one for all strips (rows at sub-pixel y)
        row_y = np.repeat((y[:, None] + offs[None, :]).reshape(-1, 1), p, axis=1)
        tmpl_x = np.tile(x[:, None] + offs[None, :], (1, p)).reshape(m * p, p)
        tmpl = cv2.remap(src, tmpl_x, row_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        tmpl = tmpl.reshape(m, p, p).astype(np.float32)
        strip_offs = np.arange(strip_w, dtype=np.float32) - half
        strip_x = np.repeat(strip_x0[:, None] + strip_offs[None, :], p, axis=0)
        strip_y = np.repeat((y[:, None] + offs[None, :]).reshape(-1, 1), strip_w, axis=1)
        strip = cv2.remap(dst, strip_x.astype(np.float32), strip_y, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE).reshape(m, p, strip_w).astype(np.float32)
        tz = tmpl - tmpl.mean(axis=(1, 2), keepdims=True)
        tnorm = np.sqrt(np.einsum("nij,nij->n", tz, tz))
        num = np.zeros((m, nd), np.float32)
        for c in range(p):
            num += np.matmul(tz[:, None, :, c], strip[:, :, c:c + nd])[:, 0, :]
        # window sums of the strip: column sums, then p shifted adds (cheaper than cumsum at this size)
        col = strip.sum(axis=1, dtype=np.float64)
        col2 = np.einsum("nij,nij->nj", strip, strip, dtype=np.float64)
        wsum = col[:, :nd].copy()
        wsq = col2[:, :nd].copy()
        for c in range(1, p):
            wsum += col[:, c:c + nd]
            wsq += col2[:, c:c + nd]
        snorm = np.sqrt(np.maximum(wsq - wsum * wsum / (p * p), 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            zncc = num / (tnorm[:, None] * snorm)
        zncc[~np.isfinite(zncc)] = -1.0
        return zncc.astype(np.float32), tnorm / p

    def _peaks(self, scores: np.ndarray, first_ok: np.ndarray, last_ok: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Best index (flipped to disparity order by the caller), score, sub-pixel offset, uniqueness and
        at-limit flags, considering only indices first_ok … last_ok of each row."""
        m, nd = scores.shape
        cols = np.arange(nd)[None, :]
        usable = (cols >= first_ok[:, None]) & (cols <= last_ok[:, None])
        s = np.where(usable, scores, -2.0)
        rows = np.arange(m)
        j = np.argmax(s, axis=1)
        best = s[rows, j]
        at_limit = (j <= first_ok) | (j >= last_ok)
        jl = np.clip(j - 1, 0, nd - 1)
        jr = np.clip(j + 1, 0, nd - 1)
        s0, s2 = s[rows, jl], s[rows, jr]
        denom = s0 - 2.0 * best + s2
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = np.where((denom < 0) & ~at_limit, 0.5 * (s0 - s2) / denom, 0.0)
        delta = np.clip(delta, -0.5, 0.5)
        if self.uniqueness > 0:
            near = np.abs(cols - j[:, None]) <= 2
            second = np.where(near, -2.0, s).max(axis=1)
            unique = (second <= -1.0) | ((1.0 - second) > (1.0 + self.uniqueness) * (1.0 - best))
        else:
            unique = np.ones(m, bool)
        return j, best, delta.astype(np.float32), unique, at_limit

class SparseStereo:
    """Rectification + sparse matching + triangulation for tracked features: the VO front end's stereo.

    ``sigma_disparity_px`` is the assumed disparity noise used for ``sigma_z_m`` and the covariances;
    without an explicit ``matcher`` the disparity search reaches objects ``min_depth_m`` away.
    """

    def __init__(self, calibration: StereoCalibration, matcher: SparseStereoMatcher | None = None,
                 sigma_disparity_px: float = 0.25, sigma_pixel_px: float = 0.3,
                 max_depth_m: float | None = None, min_depth_m: float = 0.5) -> None:
        self.rectifier = StereoRectifier(calibration)
        self.geometry = self.rectifier.geometry
        if matcher is None:
            # search far enough for objects at min_depth_m (cost grows with the range)
            d_near = float(self.geometry.disparity_from_depth(min_depth_m))
            nd = int(min(max(16, math.ceil(d_near / 16.0) * 16), 256))
            matcher = SparseStereoMatcher(num_disparities=nd)
        self.matcher = matcher
        self.sigma_disparity_px = sigma_disparity_px
        self.sigma_pixel_px = sigma_pixel_px
        self.max_depth_m = max_depth_m

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grey rectified pair (input mono8 or rgb8)."""
        return self.rectifier.rectify(to_grey(left), to_grey(right))

    def match(self, left_rect: np.ndarray, right_rect: np.ndarray, points_xy: np.ndarray) -> SparseStereoResult:
        """Disparity, 3-D point (rectified left frame), σ_Z and covariance for each rectified-left point."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        disp, score, status = self.matcher.match(left_rect, right_rect, pts)
        tri = triangulate(pts, disp, self.geometry, self.sigma_disparity_px, self.sigma_pixel_px)
        valid = status == 0
        valid &= np.isfinite(tri.points_m[:, 2])
        if self.max_depth_m is not None:
            valid &= tri.points_m[:, 2] <= self.max_depth_m
        return SparseStereoResult(disp, valid, score, status, tri.points_m, tri.sigma_z_m, tri.covariance_m2)


# --------------------------------------------------------------------------- dense stereo


class DenseStereo:
    """Semi-global block matching (``cv2.StereoSGBM``) on a rectified pair, plus depth image and cloud.

    ``num_disparities`` 0 = chosen from the image width (width/8 rounded up to 16, at least 32).
    """

    def __init__(self, num_disparities: int = 0, min_disparity: int = 0, block_size: int = 5,
                 mode: str = "sgbm_3way", uniqueness_ratio: int = 10, speckle_window: int = 100,
                 speckle_range: int = 2, disp12_max_diff: int = 1, pre_filter_cap: int = 63) -> None:
        if num_disparities < 0 or num_disparities % 16:
            raise ValueError(f"num_disparities must be a multiple of 16 (or 0 = auto), found {num_disparities}")
        if block_size < 1 or block_size % 2 == 0:
            raise ValueError(f"block_size must be odd, found {block_size}")
        modes = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "hh": cv2.STEREO_SGBM_MODE_HH,
                 "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh4": cv2.STEREO_SGBM_MODE_HH4}
        if mode not in modes:
            raise ValueError(f"mode must be one of {', '.join(modes)}, found {mode!r}")
        self.num_disparities = num_disparities
        self.min_disparity = min_disparity
        self.block_size = block_size
        self._mode = modes[mode]
        self._params = dict(uniquenessRatio=uniqueness_ratio, speckleWindowSize=speckle_window,
                            speckleRange=speckle_range, disp12MaxDiff=disp12_max_diff, preFilterCap=pre_filter_cap)
        self._matchers: dict[tuple[int, int], cv2.StereoSGBM] = {}

    def _matcher(self, width: int, channels: int) -> cv2.StereoSGBM:
        nd = self.num_disparities or max(32, math.ceil(width / 8 / 16) * 16)
        key = (nd, channels)
        if key not in self._matchers:
            area = self.block_size * self.block_size
            self._matchers[key] = cv2.StereoSGBM.create(
                minDisparity=self.min_disparity, numDisparities=nd, blockSize=self.block_size,
                P1=8 * channels * area, P2=32 * channels * area, mode=self._mode, **self._params)
        return self._matchers[key]

    def compute(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        """Disparity (float32 pixels) for every left pixel; NaN where SGBM found none."""
        if left_rect.shape != right_rect.shape:
            raise ValueError(f"left {left_rect.shape} and right {right_rect.shape} images differ")
        channels = 1 if left_rect.ndim == 2 else left_rect.shape[2]
        raw = self._matcher(left_rect.shape[1], channels).compute(left_rect, right_rect)
        disp = raw.astype(np.float32) / 16.0
        disp[raw <= (self.min_disparity - 1) * 16] = np.nan
        return disp

    @staticmethod
    def depth_m(disparity_px: np.ndarray, geometry: RectifiedGeometry) -> np.ndarray:
        """Float32 depth (m) per pixel, NaN without disparity."""
        return geometry.depth_from_disparity(disparity_px).astype(np.float32)

    @staticmethod
    def depth_image(disparity_px: np.ndarray, geometry: RectifiedGeometry, stamp_ns: int,
                    frame_id: str = "camera_left_rect", encoding: str = "16UC1", seq: int = 0,
                    max_depth_m: float = 20.0) -> DepthImage:
        """``/depth/image``: ``16UC1`` millimetres (0 = none) or ``32FC1`` metres (NaN = none)."""
        z = geometry.depth_from_disparity(disparity_px)
        z[~(z <= max_depth_m)] = np.nan
        if encoding == "16UC1":
            mm = np.where(np.isfinite(z), np.rint(z * 1000.0), 0.0)
            depth = np.clip(mm, 0, 65535).astype(np.uint16)
        elif encoding == "32FC1":
            depth = z.astype(np.float32)
        else:
            raise ValueError(f"depth encoding must be 16UC1 or 32FC1, found {encoding!r}")
        return DepthImage(stamp_ns, frame_id, depth, encoding, seq)

    @staticmethod
    def point_cloud(disparity_px: np.ndarray, geometry: RectifiedGeometry, stamp_ns: int,
                    colors: np.ndarray | None = None, stride: int = 1, max_depth_m: float = 10.0,
                    frame_id: str = "camera_left_rect", seq: int = 0) -> PointCloud:
        """Valid pixels (every ``stride``-th row and column) as a cloud in the rectified left frame."""
        disp = disparity_px[::stride, ::stride]
        ys, xs = np.mgrid[0:disparity_px.shape[0]:stride, 0:disparity_px.shape[1]:stride]
        z = geometry.depth_from_disparity(disp)
        mask = np.isfinite(z) & (z <= max_depth_m)
        zf = z[mask]
        pts = np.column_stack([(xs[mask] - geometry.cx_px) * zf / geometry.focal_px,
                               (ys[mask] - geometry.cy_px) * zf / geometry.fy_px, zf]).astype(np.float32)
        rgb = None
        if colors is not None:
            c = colors[::stride, ::stride]
            rgb = (np.repeat(c[mask][:, None], 3, axis=1) if c.ndim == 2 else c[mask]).astype(np.uint8)
        return PointCloud(stamp_ns, frame_id, pts, rgb, seq)


__all__ = [
    "SPARSE_STATUS",
    "DenseStereo",
    "RectifiedGeometry",
    "SparseStereo",
    "SparseStereoMatcher",
    "SparseStereoResult",
    "StereoRectifier",
    "Triangulation",
    "to_grey",
    "triangulate",
]
