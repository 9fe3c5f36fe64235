"""3-D edge points from a stereo pair: Canny edges of the rectified left image, placed in 3-D by stereo.

This is what the paper's chair, cube and hand-held modelers take as input. Per pair:

1. rectify both images (``fusion.calibration`` / ``fusion.stereo``) with the ROS ``CameraInfo`` of each
   camera (``R`` and ``P`` give the rectified geometry; when ``P`` is empty, the left→right transform from
   ``/tf_static`` is used with ``cv2.stereoRectify``);
2. dense disparity by semi-global matching (``fusion.stereo.DenseStereo``) — or a ``DepthImage`` of the
   same stamp, if the rig publishes one;
3. Canny edges on the rectified left colour image (a colour step with no grey step is an edge too);
4. each edge pixel takes the disparity of the *nearest* surface in a small window (the median of the
   window's disparities within 1 px of its largest): an edge on a silhouette belongs to the nearer
   surface, and SGBM leaves the edge pixel itself unreliable there;
5. back-projection with the rectified intrinsics, then rotation back into the left camera's optical frame
   (``camera_left``: z forward, x right, y down), so poses from the transform tree apply directly.

Each edge point keeps the colour of the foreground pixels around it (for chair part colours). Lengths are
millimetres. Rectification and dense matching are ``fusion.stereo`` 's; what is added here is the edge
matching (:func:`match_edges`) and the per-edge depth and sub-pixel position.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np

from headrig.errors import CalibrationError, ModelError
from headrig.fusion.calibration import CameraModel, StereoCalibration
from headrig.fusion.stereo import DenseStereo, StereoRectifier
from headrig.fusion.transforms import RigidTransform
from headrig.messages import CameraInfo, DepthImage, StereoFramePair

#: (width, height) of :attr:`EdgeFrame.thumbnail`
THUMBNAIL_SIZE = (80, 60)


def thumbnail_of(gray: np.ndarray) -> np.ndarray:
    """A small blurred copy of a grey image: cheap to compare between frames."""
    small = cv2.resize(gray, THUMBNAIL_SIZE, interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small, (3, 3), 0)


@dataclass(frozen=True, slots=True, eq=False)
class EdgeFrame:
    """The 3-D edge points of one stereo pair, in the left camera's optical frame ``frame_id``.

    ``points_mm`` N×3 float32, ``colors_rgb`` N×3 uint8, ``pixels`` N×2 (column, row) in the rectified
    left image of size ``image_size`` (width, height).
    """

    stamp_ns: int
    frame_id: str
    points_mm: np.ndarray
    colors_rgb: np.ndarray
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))
    image_size: tuple[int, int] = (0, 0)
    #: the rectified left image, grey, blurred and shrunk to ``THUMBNAIL_SIZE`` (for stillness checks)
    thumbnail: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points_mm)


class Rectification:
    """Rectification of the stereo pair (``fusion.stereo.StereoRectifier``) and the geometry edges need.

    ``rotation_left`` maps left-camera coordinates into the rectified left frame; ``k_rect`` (3×3) is the
    rectified intrinsics; ``baseline_mm`` the distance between the optical centres; ``doffs_px`` the
    disparity offset (principal points apart; 0 for OpenCV's zero-disparity rectification).
    """

    def __init__(self, rectifier: StereoRectifier) -> None:
        self.rectifier = rectifier
        geometry = rectifier.geometry
        self.size: tuple[int, int] = rectifier.size
        self.rotation_left = np.asarray(rectifier.rectification.r1, dtype=np.float64)
        self.k_rect = np.array([[geometry.focal_px, 0.0, geometry.cx_px], [0.0, geometry.fy_px, geometry.cy_px],
                                [0.0, 0.0, 1.0]])
        self.baseline_mm = float(geometry.baseline_m * 1000.0)
        self.doffs_px = float(geometry.doffs_px)

    @property
    def focal_px(self) -> float:
        return float(self.k_rect[0, 0])

    def left(self, image: np.ndarray) -> np.ndarray:
        return self.rectifier.rectify_left(image)

    def right(self, image: np.ndarray) -> np.ndarray:
        return self.rectifier.rectify_right(image)


@dataclass(frozen=True, slots=True)
class EdgeOptions:
    """Knobs of the edge extractor (defaults suit the rig's 640×480 / 320×240 cameras).

    ``min_depth_mm``/``max_depth_mm`` bound the points kept (and the disparity search range);
    ``canny_low``/``canny_high`` are Canny's hysteresis thresholds on the 0…255 grey image;
    ``window`` is the side of the window an edge pixel takes its foreground disparity from;
    ``max_points`` caps the points per frame (a uniform subsample beyond that).
    """

    min_depth_mm: float = 250.0
    max_depth_mm: float = 5000.0
    canny_low: float = 40.0
    canny_high: float = 120.0
    window: int = 5
    block_size: int = 5
    max_points: int = 40000
    match_edges: bool = True


def rectification_for(left: CameraInfo, right: CameraInfo,
                      right_from_left: RigidTransform | None = None) -> Rectification:
    """Rectification of a stereo pair from the two ``CameraInfo`` s (``fusion.calibration``).

    Uses the published ROS rectification (``R``, ``P``) when ``P`` is filled in; otherwise computes it
    (``cv2.stereoRectify``) from ``right_from_left``, the transform mapping left-camera points into the
    right camera (translation in metres, from ``/tf_static``).
    """
    if (left.width, left.height) != (right.width, right.height):
        raise ModelError(f"stereo cameras must have one image size, found {left.width}x{left.height} "
                         f"and {right.width}x{right.height}")
    try:
        if any(right.p) and abs(right.p[3]) + abs(right.p[7]) > 0:
            calibration = StereoCalibration.from_camera_infos(left, right)
        else:
            if right_from_left is None:
                raise ModelError(f"camera_info of {left.frame_id!r}/{right.frame_id!r} has no rectified "
                                 "projection P and no left→right transform is known (need /tf_static)")
            cams = [CameraModel(info.width, info.height, np.asarray(info.k).reshape(3, 3),
                                np.asarray(info.d if info.d else (0.0,) * 5), info.distortion_model or "plumb_bob",
                                name) for info, name in ((left, "left"), (right, "right"))]
            calibration = StereoCalibration(cams[0], cams[1], right_from_left.rotation,
                                            right_from_left.translation)
        return Rectification(StereoRectifier(calibration))
    except (ValueError, CalibrationError) as exc:
        raise ModelError(f"stereo calibration from camera_info {left.frame_id!r}/{right.frame_id!r}: "
                         f"{exc}") from None


def to_gray(image: np.ndarray, encoding: str) -> np.ndarray:
    if image.ndim == 2:
        return image if image.dtype == np.uint8 else cv2.convertScaleAbs(image, alpha=255.0 / max(
            float(image.max()), 1.0))
    code = cv2.COLOR_BGR2GRAY if encoding == "bgr8" else cv2.COLOR_RGB2GRAY
    return cv2.cvtColor(image, code)


def to_rgb(image: np.ndarray, encoding: str) -> np.ndarray:
    if image.ndim == 2:
        return cv2.cvtColor(to_gray(image, encoding), cv2.COLOR_GRAY2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB) if encoding == "bgr8" else image


def disparity_sgbm(left_gray: np.ndarray, right_gray: np.ndarray, max_disparity: float,
                   block_size: int = 5) -> np.ndarray:
    """Dense disparity (pixels, float32, NaN where unknown) of a rectified pair: ``fusion.stereo``'s
    semi-global matcher with enough disparities for ``max_disparity``."""
    num = int(np.ceil(max(16.0, max_disparity) / 16.0) * 16)
    num = min(num, max(16, (left_gray.shape[1] // 2) // 16 * 16))
    return DenseStereo(num_disparities=num, block_size=int(block_size) | 1, pre_filter_cap=31).compute(
        left_gray, right_gray)


def colour_gradient(image_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel (gx, gy, magnitude) of the colour channel with the strongest gradient (Sobel 3×3)."""
    img = image_rgb.astype(np.float32)
    gx = np.stack([cv2.Sobel(img[:, :, c], cv2.CV_32F, 1, 0, ksize=3) for c in range(3)])
    gy = np.stack([cv2.Sobel(img[:, :, c], cv2.CV_32F, 0, 1, ksize=3) for c in range(3)])
    mag = gx * gx + gy * gy
    best = mag.argmax(axis=0)
    rows, cols = np.indices(best.shape)
    return gx[best, rows, cols], gy[best, rows, cols], np.sqrt(mag[best, rows, cols])


def _half_windows(image: np.ndarray, rows: np.ndarray, cols: np.ndarray, half: int) -> tuple[np.ndarray, ...]:
    """Colour patches (3 rows × ``half`` columns) just left and just right of each pixel, flattened."""
    dr = np.repeat(np.arange(-1, 2), half)
    dc = np.tile(np.arange(1, half + 1), 3)
    rr = rows[:, None] + dr[None, :]
    left = image[rr, cols[:, None] - dc[None, :]].reshape(len(rows), -1)
    right = image[rr, cols[:, None] + dc[None, :]].reshape(len(rows), -1)
    return left.astype(np.float32), right.astype(np.float32)


def _subpixel_x(mag: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Sub-pixel column of the gradient maximum across each edge pixel (parabola through 3 columns)."""
    g0 = mag[rows, cols - 1]
    g1 = mag[rows, cols]
    g2 = mag[rows, cols + 1]
    den = g0 - 2 * g1 + g2
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < -1e-6, 0.5 * (g0 - g2) / den, 0.0)
    return cols + np.clip(delta, -0.5, 0.5)


def _bilinear(image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    h, w = image.shape
    r = np.clip(rows, 0, h - 1.001)
    c = np.clip(cols, 0, w - 1.001)
    r0, c0 = np.floor(r).astype(int), np.floor(c).astype(int)
    fr, fc = r - r0, c - c0
    return (image[r0, c0] * (1 - fr) * (1 - fc) + image[r0, c0 + 1] * (1 - fr) * fc
            + image[r0 + 1, c0] * fr * (1 - fc) + image[r0 + 1, c0 + 1] * fr * fc)


def subpixel_edges(gx: np.ndarray, gy: np.ndarray, mag: np.ndarray, rows: np.ndarray, cols: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel (row, column) of edge pixels: the gradient magnitude's maximum across the edge, from a
    parabola through its values one pixel either side along the gradient direction (Devernay's method).
    Canny's whole pixels are up to half a pixel off the true edge, i.e. ~1 mm at 0.5 m."""
    m0 = mag[rows, cols]
    ux = gx[rows, cols] / np.maximum(m0, 1e-6)
    uy = gy[rows, cols] / np.maximum(m0, 1e-6)
    before = _bilinear(mag, rows - uy, cols - ux)
    after = _bilinear(mag, rows + uy, cols + ux)
    den = before - 2 * m0 + after
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < -1e-6, 0.5 * (before - after) / den, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    return rows + delta * uy, cols + delta * ux


def match_edges(left_rgb: np.ndarray, right_rgb: np.ndarray, left_edges: np.ndarray, right_edges: np.ndarray,
                rows: np.ndarray, cols: np.ndarray, min_disparity: float, max_disparity: float,
                half: int = 4, max_cost: float = 14.0, uniqueness: float = 1.15) -> np.ndarray:
    """Sub-pixel disparity of left edge pixels (``rows``, ``cols``) by matching them to right-image edges.

    Block matching puts a silhouette edge of a plain object at the depth of the textured background behind
    it; matching *edges* does not: for each left edge the candidates are the right edges on the same row
    within the disparity range with the same orientation, and the cost is the colour difference of the
    better of the two half-windows beside the edge (the foreground side matches even though the background
    seen beside it differs between the eyes). A match must beat the best match at another disparity by
    ``uniqueness``. The worse half-window still counts a little (0.6×): a one-sided match is the usual
    way an edge whose partner is hidden in the other image gets matched to a wrong one.
    Near-horizontal edges (no position along the row) are left NaN, as are unmatched ones.
    """
    h, w = left_edges.shape
    out = np.full(len(rows), np.nan, dtype=np.float32)
    blur_l = cv2.GaussianBlur(left_rgb, (3, 3), 0)
    blur_r = cv2.GaussianBlur(right_rgb, (3, 3), 0)
    gxl, gyl, magl = colour_gradient(blur_l)
    gxr, gyr, magr = colour_gradient(blur_r)
    margin = half + 1
    ok = (cols >= margin) & (cols < w - margin) & (rows >= 1) & (rows < h - 1)
    steep_l = np.abs(gxl[rows, cols]) >= 0.4 * np.maximum(magl[rows, cols], 1e-6)
    use = np.flatnonzero(ok & steep_l)
    if len(use) == 0:
        return out
    r_rows, r_cols = np.nonzero(right_edges)
    keep_r = (r_cols >= margin) & (r_cols < w - margin) & (r_rows >= 1) & (r_rows < h - 1)
    keep_r &= np.abs(gxr[r_rows, r_cols]) >= 0.4 * np.maximum(magr[r_rows, r_cols], 1e-6)
    r_rows, r_cols = r_rows[keep_r], r_cols[keep_r]
    if len(r_rows) == 0:
        return out
    r_key = r_rows.astype(np.int64) * w + r_cols
    order = np.argsort(r_key)
    r_rows, r_cols, r_key = r_rows[order], r_cols[order], r_key[order]
    lr, lc = rows[use], cols[use]
    l_key = lr.astype(np.int64) * w + lc
    lo = np.searchsorted(r_key, l_key - int(np.floor(max_disparity)), side="left")
    hi = np.searchsorted(r_key, l_key - int(np.ceil(min_disparity)), side="right")
    counts = np.maximum(hi - lo, 0)
    if counts.sum() == 0:
        return out
    owner = np.repeat(np.arange(len(use)), counts)
    cand = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi) if b > a]) if len(owner) else owner
    # Same orientation (either polarity: the background beside a silhouette may differ between the eyes).
    ul = np.column_stack([gxl[lr, lc], gyl[lr, lc]]) / np.maximum(magl[lr, lc], 1e-6)[:, None]
    ur = np.column_stack([gxr[r_rows, r_cols], gyr[r_rows, r_cols]]) / np.maximum(
        magr[r_rows, r_cols], 1e-6)[:, None]
    cos = np.abs(np.einsum("ij,ij->i", ul[owner], ur[cand]))
    left_l, left_r = _half_windows(blur_l, lr, lc, half)
    right_l, right_r = _half_windows(blur_r, r_rows, r_cols, half)
    cost_a = np.abs(left_l[owner] - right_l[cand]).mean(axis=1)
    cost_b = np.abs(left_r[owner] - right_r[cand]).mean(axis=1)
    cost = np.minimum(cost_a, cost_b) + 0.6 * np.maximum(cost_a, cost_b) + 20.0 * (1.0 - cos)
    disp = (lc[owner] - r_cols[cand]).astype(np.float32)
    # Best and runner-up (at a disparity more than 2 px away) per left edge.
    by = np.lexsort((cost, owner))
    first = np.ones(len(by), bool)
    first[1:] = owner[by][1:] != owner[by][:-1]
    best_idx = by[first]
    best_owner = owner[best_idx]
    best_cost = np.full(len(use), np.inf)
    best_cost[best_owner] = cost[best_idx]
    best_disp = np.full(len(use), np.nan)
    best_disp[best_owner] = disp[best_idx]
    best_cand = np.full(len(use), -1)
    best_cand[best_owner] = cand[best_idx]
    far = np.abs(disp - best_disp[owner]) > 2.0
    runner = np.full(len(use), np.inf)
    np.minimum.at(runner, owner[far], cost[far])
    # Mutual best: the right edge's own best left edge must be this one (left-right consistency).
    by_right = np.lexsort((cost, cand))
    first_r = np.ones(len(by_right), bool)
    first_r[1:] = cand[by_right][1:] != cand[by_right][:-1]
    best_left_of = np.full(len(r_rows), -1)
    best_left_of[cand[by_right[first_r]]] = owner[by_right[first_r]]
    mutual = np.zeros(len(use), bool)
    has = best_cand >= 0
    mutual[has] = best_left_of[best_cand[has]] == np.flatnonzero(has)
    good = np.isfinite(best_cost) & (best_cost <= max_cost) & (runner >= uniqueness * best_cost) & mutual
    g = np.flatnonzero(good)
    if len(g) == 0:
        return out
    xl = _subpixel_x(magl, lr[g], lc[g])
    j = best_cand[g]
    xr = _subpixel_x(magr, r_rows[j], r_cols[j])
    out[use[g]] = (xl - xr).astype(np.float32)
    return out


class EdgeExtractor:
    """Turns ``StereoFramePair`` s (plus the two ``CameraInfo`` s) into :class:`EdgeFrame` s."""

    def __init__(self, options: EdgeOptions | None = None) -> None:
        self.options = options or EdgeOptions()
        self._rect: Rectification | None = None
        self._rect_key: tuple | None = None

    def rectification(self, left: CameraInfo, right: CameraInfo,
                      right_from_left: RigidTransform | None = None) -> Rectification:
        key = (left.width, left.height, left.k, left.d, left.r, left.p, right.k, right.d, right.r, right.p,
               None if right_from_left is None else tuple(right_from_left.matrix().ravel().round(9)))
        if self._rect is None or key != self._rect_key:
            self._rect = rectification_for(left, right, right_from_left)
            self._rect_key = key
        return self._rect

    def extract(self, pair: StereoFramePair, rect: Rectification, depth: DepthImage | None = None,
                rng: np.random.Generator | None = None) -> EdgeFrame:
        """The 3-D edge points of ``pair`` (``depth``, when given, replaces stereo matching)."""
        opt = self.options
        if (pair.width, pair.height) != rect.size:
            raise ModelError(f"stereo images are {pair.width}x{pair.height} but camera_info says "
                             f"{rect.size[0]}x{rect.size[1]}")
        left_rgb = rect.left(to_rgb(pair.left, pair.encoding))
        left_gray = cv2.cvtColor(left_rgb, cv2.COLOR_RGB2GRAY)
        f, b = rect.focal_px, rect.baseline_mm
        if depth is not None:
            depth_mm = depth.depth_mm()
            if depth_mm.shape != left_gray.shape:
                raise ModelError(f"depth image is {depth_mm.shape[1]}x{depth_mm.shape[0]}, stereo images "
                                 f"{rect.size[0]}x{rect.size[1]}")
            with np.errstate(divide="ignore", invalid="ignore"):
                disp = (f * b / depth_mm - rect.doffs_px).astype(np.float32)
        else:
            right_gray = rect.right(to_gray(pair.right, pair.encoding))
            disp = disparity_sgbm(left_gray, right_gray, f * b / opt.min_depth_mm - rect.doffs_px, opt.block_size)
        # Canny on the colour image (strongest channel gradient): a purple seat on a blue-grey floor has
        # almost no step in grey.
        edges = cv2.Canny(cv2.GaussianBlur(left_rgb, (3, 3), 0), opt.canny_low, opt.canny_high,
                          L2gradient=True)
        rows, cols = np.nonzero(edges)
        matched = None
        if depth is None and opt.match_edges:
            right_rgb = rect.right(to_rgb(pair.right, pair.encoding))
            right_edges = cv2.Canny(cv2.GaussianBlur(right_rgb, (3, 3), 0), opt.canny_low, opt.canny_high,
                                    L2gradient=True)
            # Search from zero disparity: limiting the search to the depths wanted would let an edge whose
            # true match lies outside (the background) take the best wrong match inside. Depths outside
            # the range are dropped afterwards.
            matched = match_edges(left_rgb, right_rgb, edges, right_edges, rows, cols, 0.0,
                                  f * b / opt.min_depth_mm - rect.doffs_px)
        frame = self._edge_points(pair, rect, left_rgb, disp, rows, cols, rng, matched)
        return dataclasses.replace(frame, thumbnail=thumbnail_of(left_gray))

    def _edge_points(self, pair: StereoFramePair, rect: Rectification, left_rgb: np.ndarray,
                     disp: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                     rng: np.random.Generator | None, matched: np.ndarray | None = None) -> EdgeFrame:
        opt = self.options
        h, w = disp.shape
        r = opt.window // 2
        inside = (rows >= r) & (rows < h - r) & (cols >= r) & (cols < w - r)
        rows, cols = rows[inside], cols[inside]
        matched = None if matched is None else matched[inside]
        if len(rows) > opt.max_points:
            pick = (rng or np.random.default_rng(0)).choice(len(rows), opt.max_points, replace=False)
            rows, cols = rows[pick], cols[pick]
            matched = None if matched is None else matched[pick]
        gx, gy, mag = colour_gradient(cv2.GaussianBlur(left_rgb, (3, 3), 0))
        subpixel: tuple[np.ndarray, np.ndarray] | None = subpixel_edges(gx, gy, mag, rows, cols)
        offs = np.arange(-r, r + 1)
        dr, dc = np.meshgrid(offs, offs, indexing="ij")
        rr = rows[:, None] + dr.ravel()[None, :]
        cc = cols[:, None] + dc.ravel()[None, :]
        window = disp[rr, cc]
        filled = np.where(np.isfinite(window), window, -np.inf)
        nearest = filled.max(axis=1)
        # The window's nearest surface: the median of its disparities within 1 px of the largest (the
        # largest alone would be biased towards the camera by the matching noise).
        # The window's nearest surface: the median of its disparities within 1 px of the largest (the
        # largest alone would be biased towards the camera by the matching noise).
        fg = filled >= (nearest[:, None] - 1.0)
        valid = np.isfinite(window)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows give NaN, as intended
            lo = np.where(valid, window, np.inf).min(axis=1)
            consistent = (valid.sum(axis=1) > valid.shape[1] // 2) & (nearest - lo <= 2.0)
            d = np.where(np.isfinite(nearest), np.nanmedian(np.where(fg, filled, np.nan), axis=1), np.nan)
        if matched is not None:
            # Where SGBM's window is consistent SGBM is trusted and an edge match that disagrees is a
            # mismatch (e.g. its true partner was missed by Canny in the other image). Elsewhere —
            # silhouettes, plain surfaces SGBM leaves empty — the edge match decides.
            agrees = np.abs(matched - d) <= 2.0
            use = np.isfinite(matched) & (~consistent | agrees)
            d = np.where(use, matched, d)
            fg = np.abs(filled - d[:, None]) <= 1.0
        f, b = rect.focal_px, rect.baseline_mm
        lo_d, hi_d = f * b / opt.max_depth_mm - rect.doffs_px, f * b / opt.min_depth_mm - rect.doffs_px
        keep = np.isfinite(d) & (d >= lo_d) & (d <= hi_d)
        rows, cols, d, rr, cc, fg = rows[keep], cols[keep], d[keep], rr[keep], cc[keep], fg[keep]
        # Colour of the foreground side: the mean over the window pixels at the chosen depth (the edge
        # pixel itself when there are none).
        centre = fg.shape[1] // 2
        fg[~fg.any(axis=1), centre] = True
        colours = left_rgb[rr, cc].astype(np.float32)
        colour = (colours * fg[:, :, None]).sum(axis=1) / fg.sum(axis=1)[:, None]
        z = f * b / (d + rect.doffs_px)
        k = rect.k_rect
        if subpixel is not None:
            sub_r, sub_c = subpixel
            sr, sc = sub_r[keep], sub_c[keep]
        else:
            sr, sc = rows.astype(np.float64), cols.astype(np.float64)
        x = (sc - k[0, 2]) * z / k[0, 0]
        y = (sr - k[1, 2]) * z / k[1, 1]
        rectified = np.column_stack([x, y, z])
        points = rectified @ rect.rotation_left  # Rᵀ·p for each row: back into the left camera frame
        return EdgeFrame(pair.stamp_ns, pair.left_frame_id, points.astype(np.float32),
                         np.clip(colour, 0, 255).astype(np.uint8),
                         np.column_stack([cols, rows]).astype(np.int32), rect.size)
