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
3. **Stereo**: the distal end and the region's centroid are triangulated from the left and right images
   (``cv2.undistortPoints`` + ``cv2.triangulatePoints`` with the rig's camera extrinsics); the 3-D arm
   direction is centroid → distal end. The grasp centre (the knob) lies half a fist length behind the
   knuckles along that direction: ``FIST_HALF_LENGTH_MM`` = 45 mm, half the breadth of an adult hand
   (anthropometric tables: 80-95 mm), a physical size rather than a fitted offset.
4. **Grasp frames**: while the hand holds the knob, the knob is on a circle about the hinge of radius
   about the door's width, at a constant height. Frames whose hand position is where this door's knob can
   be (0.72..1.05 door widths from the hinge axis) are the grasp; the knob height is their median height
   above the floor. If the hinge side is unknown, the side with more such frames is taken (and reported).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from headrig.fusion.transforms import TransformBuffer
from headrig.messages import CameraInfo, StereoFramePair

FIST_HALF_LENGTH_MM = 45.0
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


def hand_points(mask: np.ndarray, min_area_frac: float = 0.002, max_area_frac: float = 0.35
                ) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """(distal end px, centroid px, arm seen) of the largest plausible skin region, or None."""
    n, labels, stats, _centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    area = stats[1:, cv2.CC_STAT_AREA]
    total = mask.shape[0] * mask.shape[1]
    ok = (area >= min_area_frac * total) & (area <= max_area_frac * total)
    if not ok.any():
        return None
    best = 1 + int(np.argmax(np.where(ok, area, -1)))
    ys, xs = np.nonzero(labels == best)
    pts = np.column_stack([xs, ys]).astype(float)
    centroid = pts.mean(axis=0)
    h, w = mask.shape
    border = (xs <= 1) | (ys <= 1) | (xs >= w - 2) | (ys >= h - 2)
    cov = np.cov((pts - centroid).T)
    evals, evecs = np.linalg.eigh(cov)
    axis = evecs[:, 1]
    elongated = evals[1] > ELONGATED * max(evals[0], 1e-9)
    if not border.any() and not elongated:
        return centroid, centroid, False               # a hand alone: no arm to bias the centroid
    if border.any():
        entry = pts[border].mean(axis=0)               # the arm enters the view there
    else:
        entry = centroid + np.array([0.0, 1.0])        # from the wearer's body, below the camera
    if (entry - centroid) @ axis > 0:
        axis = -axis                                    # point away from where the arm comes from
    proj = (pts - centroid) @ axis
    tip = pts[proj >= proj.max() - 2.0].mean(axis=0)
    return tip, centroid, True


def _camera(info: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    return np.array(info.k, float).reshape(3, 3), np.array(info.d, float)


def _normalise(px: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    return cv2.undistortPoints(px.reshape(-1, 1, 2).astype(np.float64), k, d).reshape(-1, 2)


@dataclass(frozen=True, slots=True)
class HandSighting:
    """The hand in one stereo pair: (distal end, centroid) pixels in each image and whether an arm was seen."""

    stamp_ns: int
    left_px: tuple[np.ndarray, np.ndarray]
    right_px: tuple[np.ndarray, np.ndarray]
    arm_seen: bool
    left_frame_id: str
    right_frame_id: str
    encoding: str


def sight_hand(pair: StereoFramePair) -> HandSighting | str:
    """Find the hand in both images of a pair (done as frames arrive: ~2 ms at 320x240), or say why not."""
    if pair.encoding not in ("rgb8", "bgr8"):
        return f"stereo images are {pair.encoding!r}: finding the hand needs colour"
    hl = hand_points(skin_mask(pair.left, pair.encoding))
    hr = hand_points(skin_mask(pair.right, pair.encoding))
    if hl is None or hr is None or hl[2] != hr[2]:
        return "no hand"
    return HandSighting(pair.stamp_ns, (hl[0], hl[1]), (hr[0], hr[1]), hl[2], pair.left_frame_id,
                        pair.right_frame_id, pair.encoding)


def knob_from_hand(sightings: Sequence[HandSighting], infos: Mapping[str, CameraInfo],
                   transforms: TransformBuffer, edge_lo_xy: np.ndarray, edge_hi_xy: np.ndarray,
                   inward_xy: np.ndarray, hinge: str | None, floor_z_mm: float) -> dict[str, Any] | str:
    """The knob (grasp) from the hand's sightings, or a sentence saying why not."""
    if not sightings:
        return "no hand found in the stereo images (skin-coloured region seen by both cameras)"
    left_id, right_id = sightings[0].left_frame_id, sightings[0].right_frame_id
    if left_id not in infos or right_id not in infos:
        return f"no camera_info for {left_id!r}/{right_id!r}: the hand cannot be triangulated"
    k_l, d_l = _camera(infos[left_id])
    k_r, d_r = _camera(infos[right_id])
    try:
        t_rl = transforms.lookup(right_id, left_id, sightings[0].stamp_ns)   # left camera -> right camera
        r_rl, t_rl_m = t_rl.rotation, t_rl.translation * 1000.0
    except LookupError:
        p = infos[right_id].p
        if not p or p[0] == 0:
            return "no stereo extrinsics (tf camera_left -> camera_right, or a rectified P)"
        r_rl, t_rl_m = np.eye(3), np.array([p[3] / p[0] * 1000.0, 0.0, 0.0])
    proj_l = np.hstack([np.eye(3), np.zeros((3, 1))])
    proj_r = np.hstack([r_rl, t_rl_m.reshape(3, 1)])
    found: list[tuple[int, np.ndarray, bool]] = []
    for seen in sightings:
        pts_l = _normalise(np.array(seen.left_px), k_l, d_l)
        pts_r = _normalise(np.array(seen.right_px), k_r, d_r)
        x = cv2.triangulatePoints(proj_l, proj_r, pts_l.T, pts_r.T)
        xyz = (x[:3] / x[3]).T                              # mm in the left camera frame
        if not np.all(np.isfinite(xyz)) or not (150.0 < xyz[0, 2] < 1600.0):
            continue
        if seen.arm_seen:
            arm = xyz[0] - xyz[1]
            norm = float(np.linalg.norm(arm))
            grasp = xyz[0] - FIST_HALF_LENGTH_MM * arm / norm if norm > 20.0 else xyz[1]
        else:
            grasp = xyz[1]
        found.append((seen.stamp_ns, grasp, seen.arm_seen))
    if not found:
        return "the hand seen in the stereo images could not be triangulated"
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
