"""The hand that opens a door, seen by the stereo camera: where it grasps the knob.

The paper found the knob 140 mm too high (1060 vs 920 mm) "because a part of arm is included [in the] hand
region": the centroid of a skin-coloured region that holds a bare forearm lies up the arm from the grasp.
Here the grasp is located on the arm's axis instead:

1. **Skin** in each image: YCrCb chroma box (Cr 135..175, Cb 80..128, the usual Chai & Ngan range narrowed
   toward the centre) with a brightness floor, cleaned by opening/closing; the hand is the largest region
   of a plausible size.
2. **Arm axis**: the principal axis of the region. A region that runs into the image border, or is
   elongated (a bare forearm, its sleeve not skin), holds an arm: it comes from the border it touches, else
   from below (the wearer's body is below the camera); the **distal end** is the region's extreme point
   along the axis away from it (the knuckles). A compact region inside the image is a hand alone; its
   centroid is the grasp.
3. **Stereo**: both images are rectified (``fusion.stereo.StereoRectifier``, from the two ``CameraInfo``),
   so a point's match lies on the same row. The region's outline is matched row by row: on the rows of
   the distal band (the last ``band`` pixels along the axis) the silhouette's edges on the distal side (both
   edges when the arm runs up or down the image) give the disparity of the distal end (median over the
   rows; an extreme point alone matches badly: its column is ill-defined on a flat fingertip edge); a band
   two to three bands back gives a point on the forearm. Both are triangulated; the 3-D arm direction is
   forearm → distal end, and the grasp centre (the knob) lies half a fist behind the distal end along it:
   ``FIST_HALF_LENGTH_MM`` = 45 mm, half the breadth of an adult hand (anthropometric tables: 80-95 mm), a
   physical size rather than a fitted offset.
4. **Grasp frames**: while the hand holds the knob, the knob is on a circle about the hinge of radius
   about the door's width, at a constant height. Frames whose hand position is where this door's knob can
   be (0.72..1.05 door widths from the hinge axis) are the grasp; the knob height is their median height
   above the floor. If the hinge side is unknown, the side with more such frames is taken (and reported).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from headrig.fusion.transforms import TransformBuffer

FIST_HALF_LENGTH_MM = 45.0
#: where a hand can be, from the cameras (a forearm's length plus a hand)
MIN_REACH_MM = 200.0
MAX_REACH_MM = 1000.0
SKIN_CR = (146, 175)
SKIN_CB = (80, 128)
SKIN_Y_MIN = 50
#: a region whose principal axes differ this much (variance ratio) holds a forearm, not a hand alone
ELONGATED = 4.0


def skin_mask(rgb: np.ndarray, encoding: str = "rgb8") -> np.ndarray:
    """uint8 mask (255 = skin) of an rgb8/bgr8 image."""
    code = cv2.COLOR_RGB2YCrCb if encoding == "rgb8" else cv2.COLOR_BGR2YCrCb
    ycrcb = cv2.cvtColor(np.ascontiguousarray(rgb), code)
    mask = cv2.inRange(ycrcb, (SKIN_Y_MIN, SKIN_CR[0], SKIN_CB[0]), (255, SKIN_CR[1], SKIN_CB[1]))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))


def _regions(mask: np.ndarray, min_area_frac: float, max_area_frac: float, limit: int = 3
             ) -> list[np.ndarray]:
    """Boolean masks of the (up to ``limit``) largest connected regions of a plausible size."""
    n, labels, stats, _centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return []
    area = stats[1:, cv2.CC_STAT_AREA]
    total = mask.shape[0] * mask.shape[1]
    ok = np.flatnonzero((area >= min_area_frac * total) & (area <= max_area_frac * total))
    ok = ok[np.argsort(-area[ok])][:limit]
    return [labels == 1 + int(i) for i in ok]


def _largest_region(mask: np.ndarray, min_area_frac: float, max_area_frac: float) -> np.ndarray | None:
    """Boolean mask of the largest connected region of a plausible size, or None."""
    found = _regions(mask, min_area_frac, max_area_frac, 1)
    return found[0] if found else None


def hand_points(mask: np.ndarray, min_area_frac: float = 0.002, max_area_frac: float = 0.35
                ) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """(distal end px, centroid px, arm seen) of the largest plausible skin region, or None."""
    found = _hand_region(mask, min_area_frac, max_area_frac)
    if found is None:
        return None
    pts, centroid, axis, arm = found
    if not arm:
        return centroid, centroid, False
    proj = (pts - centroid) @ axis
    return pts[proj >= proj.max() - 2.0].mean(axis=0), centroid, True


def _hand_region(mask: np.ndarray, min_area_frac: float = 0.002, max_area_frac: float = 0.35
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool] | None:
    """(region pixels N×2 as x, y; centroid; unit axis pointing to the distal end; arm seen)."""
    region = _largest_region(mask, min_area_frac, max_area_frac)
    return None if region is None else _describe(region)


def _describe(region: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    ys, xs = np.nonzero(region)
    pts = np.column_stack([xs, ys]).astype(float)
    centroid = pts.mean(axis=0)
    h, w = region.shape
    border = (xs <= 1) | (ys <= 1) | (xs >= w - 2) | (ys >= h - 2)
    evals, evecs = np.linalg.eigh(np.cov((pts - centroid).T))
    axis = evecs[:, 1]
    elongated = evals[1] > ELONGATED * max(evals[0], 1e-9)
    if not border.any() and not elongated:
        return pts, centroid, axis, False              # a hand alone: no arm to bias the centroid
    # the arm enters the view at the border it touches, else from the wearer's body below the camera
    entry = pts[border].mean(axis=0) if border.any() else centroid + np.array([0.0, 1.0])
    if (entry - centroid) @ axis > 0:
        axis = -axis
    return pts, centroid, axis, True


def _partner(region: np.ndarray, candidates: list[np.ndarray], max_disparity: float) -> np.ndarray | None:
    """The right-image region that is the left one seen from the right: rows overlap, shifted left by
    0..max_disparity, area alike."""
    rows_l = np.flatnonzero(region.any(axis=1))
    cols_l = np.flatnonzero(region.any(axis=0))
    area_l = float(np.count_nonzero(region))
    best, best_score = None, 0.0
    for cand in candidates:
        rows_r = np.flatnonzero(cand.any(axis=1))
        cols_r = np.flatnonzero(cand.any(axis=0))
        overlap = min(rows_l[-1], rows_r[-1]) - max(rows_l[0], rows_r[0])
        shift = 0.5 * (cols_l[0] + cols_l[-1] - cols_r[0] - cols_r[-1])
        if overlap <= 0 or not -2.0 <= shift <= max_disparity:
            continue
        area_r = float(np.count_nonzero(cand))
        score = overlap / max(len(rows_l), len(rows_r)) * min(area_l, area_r) / max(area_l, area_r)
        if score > best_score:
            best, best_score = cand, score
    return best if best_score > 0.3 else None


def _row_spans(region: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leftmost and rightmost region column on each of ``rows`` (NaN where the row has none)."""
    sub = region[rows]
    has = sub.any(axis=1)
    first = np.where(has, np.argmax(sub, axis=1), -1).astype(float)
    last = np.where(has, sub.shape[1] - 1 - np.argmax(sub[:, ::-1], axis=1), -1).astype(float)
    first[~has] = np.nan
    last[~has] = np.nan
    return first, last


def _band_disparity(pts: np.ndarray, proj: np.ndarray, lo: float, hi: float, axis: np.ndarray,
                    right: np.ndarray) -> tuple[np.ndarray, float] | None:
    """(centroid px, disparity) of the left region's pixels with ``lo <= proj < hi``, matched row by row."""
    sel = pts[(proj >= lo) & (proj < hi)]
    if len(sel) < 6:
        return None
    rows = np.unique(sel[:, 1].astype(int))
    ys = sel[:, 1].astype(int)
    left_first = np.array([sel[ys == r, 0].min() for r in rows])
    left_last = np.array([sel[ys == r, 0].max() for r in rows])
    right_first, right_last = _row_spans(right, rows)
    cands = []
    if axis[0] > -0.35:          # the distal side is to the right (or the arm runs up/down the image)
        cands.append(left_last - right_last)
    if axis[0] < 0.35:
        cands.append(left_first - right_first)
    d = np.concatenate(cands)
    d = d[np.isfinite(d) & (d > 0)]
    if len(d) < 3:
        return None
    return sel.mean(axis=0), float(np.median(d))


@dataclass(frozen=True, slots=True)
class HandSighting:
    """The hand in one stereo pair: the grasp point (mm, in the left camera's frame ``frame_id``)."""

    stamp_ns: int
    frame_id: str
    grasp_mm: np.ndarray
    arm_seen: bool


def sight_hand(left_rect: np.ndarray, right_rect: np.ndarray, encoding: str, rectifier: Any,
               stamp_ns: int, frame_id: str) -> HandSighting | str:
    """The grasp point in one rectified pair (done as frames arrive: a few ms at 320x240), or why not.

    ``rectifier`` is a :class:`~headrig.fusion.stereo.StereoRectifier` (its ``geometry`` and
    ``rect_to_left``).
    """
    if encoding not in ("rgb8", "bgr8"):
        return f"stereo images are {encoding!r}: finding the hand needs colour"
    geometry = rectifier.geometry
    # the hand is within arm's reach: the largest skin regions are tried in turn (a wooden floor or a
    # face in view can be bigger)
    max_disparity = float(geometry.disparity_from_depth(MIN_REACH_MM / 1000.0))
    skin_l, skin_r = skin_mask(left_rect, encoding), skin_mask(right_rect, encoding)
    if not skin_l.any() or not skin_r.any():
        return "no hand"
    seen = _within_reach(skin_l, skin_r, max_disparity, left_rect.shape[1], rectifier, stamp_ns, frame_id)
    if not isinstance(seen, str):
        return seen
    # skin-coloured surfaces out of reach (a wooden floor or door the arm crosses in the image) merge with
    # the arm: cut away what dense stereo puts beyond reach (the skin's own smooth shading mostly has no
    # disparity and stays) and try again
    from headrig.modelers.edges import disparity_sgbm, to_gray

    # at half resolution: reach (<= 1 m) against the floor (>= 1.5 m away) is a coarse distinction
    small = disparity_sgbm(cv2.pyrDown(to_gray(left_rect, encoding)), cv2.pyrDown(to_gray(right_rect, encoding)),
                           max_disparity / 2.0)
    disp = 2.0 * cv2.resize(small, (left_rect.shape[1], left_rect.shape[0]), interpolation=cv2.INTER_NEAREST)
    far = np.isfinite(disp) & (disp < float(geometry.disparity_from_depth(MAX_REACH_MM / 1000.0)))
    # the matcher's window smears the background's disparity a few pixels onto the hand's outline
    far = cv2.erode(far.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    if not far.any():
        return seen
    skin_l[far] = 0
    ys, xs = np.nonzero(far)
    xr = np.round(xs - disp[ys, xs]).astype(int)
    inside = (xr >= 0) & (xr < skin_r.shape[1])
    skin_r[ys[inside], xr[inside]] = 0
    opened = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    skin_l = cv2.morphologyEx(skin_l, cv2.MORPH_OPEN, opened)
    skin_r = cv2.morphologyEx(skin_r, cv2.MORPH_OPEN, opened)
    return _within_reach(skin_l, skin_r, max_disparity, left_rect.shape[1], rectifier, stamp_ns, frame_id)


def _within_reach(skin_l: np.ndarray, skin_r: np.ndarray, max_disparity: float, width_px: int, rectifier: Any,
                  stamp_ns: int, frame_id: str) -> HandSighting | str:
    """The largest skin region (of the three largest) whose grasp point is within arm's reach."""
    rights = _regions(skin_r, 0.002, 0.35)
    lefts = _regions(skin_l, 0.002, 0.35)
    if not lefts or not rights:
        return "no hand"
    reason = "no skin-coloured region within arm's reach"
    for region in lefts:
        right = _partner(region, rights, max_disparity)
        if right is None:
            reason = "the hand does not match between the images"
            continue
        seen = _sight(region, right, width_px, rectifier, stamp_ns, frame_id)
        if isinstance(seen, str):
            reason = seen
        elif MIN_REACH_MM <= seen.grasp_mm[2] <= MAX_REACH_MM:
            return seen
    return reason


def _sight(region: np.ndarray, right: np.ndarray, width_px: int, rectifier: Any, stamp_ns: int,
           frame_id: str) -> HandSighting | str:
    from headrig.fusion.stereo import triangulate

    geometry = rectifier.geometry
    pts, centroid, axis, arm = _describe(region)
    proj = (pts - centroid) @ axis
    top = float(proj.max())
    band = max(6.0, 0.05 * width_px)
    if not arm:
        whole = _band_disparity(pts, proj, -np.inf, np.inf, np.array([0.0, 1.0]), right)
        if whole is None:
            return "the hand does not match between the images"
        p = triangulate(whole[0], np.array([whole[1]]), geometry).points_m
        grasp = rectifier.rect_to_left(p)[0] * 1000.0
        return HandSighting(stamp_ns, frame_id, grasp, False)
    tip = _band_disparity(pts, proj, top - band, np.inf, axis, right)
    fore = _band_disparity(pts, proj, top - 3 * band, top - 2 * band, axis, right)
    if tip is None or fore is None:
        return "the hand does not match between the images"
    tip_px = pts[proj >= top - 2.0].mean(axis=0)
    p = triangulate(np.vstack([tip_px, fore[0]]), np.array([tip[1], fore[1]]), geometry).points_m
    if not np.all(np.isfinite(p)):
        return "the hand does not match between the images"
    tip_mm, fore_mm = rectifier.rect_to_left(p) * 1000.0
    arm_dir = tip_mm - fore_mm
    norm = float(np.linalg.norm(arm_dir))
    if norm < 10.0:
        return "the arm's direction is undefined"
    return HandSighting(stamp_ns, frame_id, tip_mm - FIST_HALF_LENGTH_MM * arm_dir / norm, True)


def knob_from_hand(sightings: Sequence[HandSighting], transforms: TransformBuffer, edge_lo_xy: np.ndarray,
                   edge_hi_xy: np.ndarray, inward_xy: np.ndarray, hinge: str | None,
                   floor_z_mm: float) -> dict[str, Any] | str:
    """The knob (grasp) from the hand's sightings, or a sentence saying why not."""
    found = [(s.stamp_ns, s.grasp_mm, s.arm_seen) for s in sightings
             if np.all(np.isfinite(s.grasp_mm))]
    if not found:
        return "no hand found in the stereo images (skin-coloured region seen by both cameras)"
    left_id = sightings[0].frame_id
    stamps = np.array([f[0] for f in found], dtype=np.int64)
    rot, trans, ok = transforms.lookup_many("world", left_id, stamps)
    world = np.einsum("nij,nj->ni", rot, np.array([f[1] for f in found])) + trans * 1000.0
    world, arm_seen = world[ok], np.array([f[2] for f in found])[ok]
    if len(world) == 0:
        return "no camera pose at the times the hand was seen"
    width = float(np.linalg.norm(np.asarray(edge_hi_xy) - np.asarray(edge_lo_xy)))
    sides = {"low": np.asarray(edge_lo_xy), "high": np.asarray(edge_hi_xy)}
    best_side, best_sel = None, np.zeros(len(world), bool)
    for side, axis_xy in sides.items():
        if hinge is not None and side != hinge:
            continue
        dist = np.linalg.norm(world[:, :2] - axis_xy, axis=1)
        sel = (dist > 0.72 * width) & (dist < 1.05 * width)
        sel &= (world[:, 2] - floor_z_mm > 500.0) & (world[:, 2] - floor_z_mm < 1500.0)
        if np.count_nonzero(sel) > np.count_nonzero(best_sel):
            best_side, best_sel = side, sel
    if np.count_nonzero(best_sel) < 3:
        return (f"the hand was seen in {len(world)} frames but never where this door's knob can be "
                "(about a door width from the hinge)")
    heights = world[best_sel, 2] - floor_z_mm
    med = float(np.median(heights))
    keep = np.abs(heights - med) < 60.0
    height = float(np.median(heights[keep]))
    position = np.median(world[best_sel][keep], axis=0)
    out: dict[str, Any] = {
        "height_mm": height,
        "position_mm": [round(float(v), 1) for v in position],
        "frames": int(np.count_nonzero(keep)),
        "spread_mm": round(float(1.4826 * np.median(np.abs(heights[keep] - height))), 1),
        "method": "distal end of the hand region along the arm, back half a fist" if arm_seen[best_sel].any()
        else "centroid of the hand region (no arm in view)",
    }
    if hinge is None and best_side is not None:
        out["hinge"] = best_side
    return out
