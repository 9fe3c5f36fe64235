"""What the hand-held object modelers (box, cylinder) share: finding the *holds*.

The wearer shows an object near the camera and turns it by hand, pausing on each view (the paper waits
until the near region has been still for 2 s). A hold is a run of frames in which the view stays still
(the left image barely changes from frame to frame). Each hold's frames are merged using the world poses
when known (so head jitter does not blur it), else as seen. Each hold's frames are merged in the hold's first camera frame; the
object did not move relative to the world (or the camera) during it.

Units: millimetres; the camera frame is optical (x right, y down, z forward).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from headrig.fusion.transforms import RigidTransform, TransformBuffer
from headrig.modelers.edges import EdgeFrame
from headrig.modelers.views import world_from_camera_mm


@dataclass(frozen=True, slots=True, eq=False)
class HoldView:
    """One frame of a hold: its near points in the hold's reference camera frame and its optical centre
    there (for moving points along their viewing rays)."""

    origin_mm: np.ndarray
    points_mm: np.ndarray
    ref_from_camera: RigidTransform
    colors_rgb: np.ndarray


@dataclass(frozen=True, slots=True, eq=False)
class Hold:
    """A still view of the object: merged near points (reference camera frame), the frames, world up."""

    index: int
    stamp_ns: int
    views: tuple[HoldView, ...]
    points_mm: np.ndarray
    up: np.ndarray
    world_from_ref: RigidTransform | None
    colors_rgb: np.ndarray

    def __len__(self) -> int:
        return len(self.views)


def _near(frame: EdgeFrame, near_mm: float, min_mm: float) -> np.ndarray:
    z = frame.points_mm[:, 2]
    return (z < near_mm) & (z > min_mm)


def image_change(a: np.ndarray, b: np.ndarray, region: tuple[int, int, int, int] | None = None) -> float:
    """How much a view changed between two thumbnails: mean absolute difference over the image's own
    contrast (0 = identical; a turned object gives ~0.2 and more), within ``region`` (x0, y0, x1, y1 in
    thumbnail pixels) when given."""
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    if region is not None:
        x0, y0, x1, y1 = region
        fa, fb = fa[y0:y1, x0:x1], fb[y0:y1, x0:x1]
        if fa.size == 0:
            return 0.0
    return float(np.mean(np.abs(fa - fb)) / max(float(np.std(fa)), 1.0))


def near_region(frame: EdgeFrame, near: np.ndarray, margin: int = 2) -> tuple[int, int, int, int] | None:
    """The thumbnail-pixel box around a frame's near edge points (where the held object is)."""
    if frame.thumbnail is None or not near.any() or frame.image_size[0] <= 0:
        return None
    th, tw = frame.thumbnail.shape[:2]
    px = frame.pixels[near]
    sx, sy = tw / frame.image_size[0], th / frame.image_size[1]
    x0, y0 = np.percentile(px[:, 0], 2) * sx, np.percentile(px[:, 1], 2) * sy
    x1, y1 = np.percentile(px[:, 0], 98) * sx, np.percentile(px[:, 1], 98) * sy
    return (max(int(x0) - margin, 0), max(int(y0) - margin, 0), min(int(np.ceil(x1)) + margin, tw),
            min(int(np.ceil(y1)) + margin, th))


def find_holds(frames: Sequence[EdgeFrame], transforms: TransformBuffer, *, near_mm: float = 900.0,
               min_mm: float = 150.0, min_points: int = 150, still_change: float = 0.18,
               still_mm: float = 3.0, still_fraction: float = 0.6, min_frames: int = 3,
               max_views: int = 4) -> list[Hold]:
    """Split the frames into holds (see module docstring); frames with too few near points are skipped.

    Consecutive frames are still when their thumbnails changed by less than ``still_change`` within the
    near object's image region (:func:`image_change`, the paper's "near region still" test); frames
    without thumbnails fall back to geometry: ``still_fraction`` of the near points within ``still_mm``
    of the previous frame's. A single, mildly unsteady frame inside a still run (a twitch of the hand)
    does not break it; runs shorter than ``min_frames`` (the turns between views) are dropped. Of each run the
    ``max_views`` steadiest consecutive frames are merged (a hand sways a little even when "still").
    """
    usable: list[tuple[EdgeFrame, np.ndarray, RigidTransform | None, np.ndarray]] = []
    for frame in frames:
        near = _near(frame, near_mm, min_mm)
        if near.sum() < min_points:
            continue
        pose = world_from_camera_mm(transforms, frame.frame_id, frame.stamp_ns)
        near_points = frame.points_mm[near].astype(np.float64)
        usable.append((frame, near, pose, pose.apply(near_points) if pose is not None else near_points))
    changes = [np.inf]
    for (before, b_near, _, b_common), (frame, near, _, common) in itertools.pairwise(usable):
        if frame.thumbnail is not None and before.thumbnail is not None:
            a, b = near_region(before, b_near), near_region(frame, near)
            box = None if a is None or b is None else (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]),
                                                       max(a[3], b[3]))
            changes.append(image_change(before.thumbnail, frame.thumbnail, box))
        else:
            d, _ = cKDTree(b_common).query(common, k=1, distance_upper_bound=still_mm)
            changes.append(0.0 if float(np.mean(np.isfinite(d))) >= still_fraction else np.inf)
    still = np.array([c < still_change for c in changes])
    # Bridge single, mildly unsteady frames between still ones (a twitch, not a turn).
    for i in range(1, len(still) - 1):
        if not still[i] and still[i - 1] and still[i + 1] and changes[i] < 1.5 * still_change:
            still[i] = True
            changes[i] = still_change
    runs: list[list[int]] = []
    for i in range(len(usable)):
        if still[i] and runs and runs[-1][-1] == i - 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    holds: list[Hold] = []
    for run in runs:
        if len(run) < min_frames:
            continue
        if len(run) > max_views:
            # the steadiest window: least change summed over its frames
            cost = [sum(changes[j] for j in run[k + 1:k + max_views]) for k in range(len(run) - max_views + 1)]
            k = int(np.argmin(cost))
            run = run[k:k + max_views]
        holds.append(_merge(len(holds), [usable[i][:3] for i in run]))
    return holds


def _merge(index: int, run: list[tuple[EdgeFrame, np.ndarray, RigidTransform | None]]) -> Hold:
    ref_frame, _, ref_pose = run[0]
    views = []
    for _frame, near, pose in run:
        if ref_pose is not None and pose is not None:
            ref_from_cam = ref_pose.inverse() @ pose
        else:
            ref_from_cam = RigidTransform.identity()
        views.append(HoldView(ref_from_cam.translation.copy(), ref_from_cam.apply(_frame.points_mm[near]),
                              ref_from_cam, _frame.colors_rgb[near]))
    if ref_pose is not None:
        up = ref_pose.rotation.T @ np.array([0.0, 0.0, 1.0])
    else:
        up = np.array([0.0, -1.0, 0.0])  # no pose: assume a level camera (optical y points down)
    points = np.vstack([v.points_mm for v in views])
    colors = np.vstack([v.colors_rgb for v in views])
    return Hold(index, ref_frame.stamp_ns, tuple(views), points, up, ref_pose, colors)
