"""What the hand-held object modelers (box, cylinder) share: finding the *holds*.

The wearer shows an object near the camera and turns it by hand, pausing on each view (the paper waits
until the near region has been still for 2 s). A hold is a run of frames in which the view stays still
(the left image barely changes from frame to frame). Each hold's frames are merged using the world poses
when known (so head jitter does not blur it), else as seen. Each hold's frames are merged in the hold's first camera frame; the
object did not move relative to the world (or the camera) during it.

Units: millimetres; the camera frame is optical (x right, y down, z forward).
"""

from __future__ import annotations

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


def image_change(a: np.ndarray, b: np.ndarray) -> float:
    """How much a view changed between two thumbnails: mean absolute difference over the image's own
    contrast (0 = identical; a turned object gives ~0.2 and more)."""
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    return float(np.mean(np.abs(fa - fb)) / max(float(np.std(fa)), 1.0))


def find_holds(frames: Sequence[EdgeFrame], transforms: TransformBuffer, *, near_mm: float = 900.0,
               min_mm: float = 150.0, min_points: int = 150, still_change: float = 0.13,
               still_mm: float = 3.0, still_fraction: float = 0.6, min_frames: int = 2) -> list[Hold]:
    """Split the frames into holds (see module docstring); frames with too few near points are skipped.

    Consecutive frames belong to one hold when their thumbnails changed by less than ``still_change``
    (:func:`image_change`, the paper's "near region still" test); frames without thumbnails fall back to
    geometry: ``still_fraction`` of the near points within ``still_mm`` of the previous frame's.
    """
    runs: list[list[tuple[EdgeFrame, np.ndarray, RigidTransform | None]]] = []
    prev: tuple[EdgeFrame, np.ndarray] | None = None
    for frame in frames:
        near = _near(frame, near_mm, min_mm)
        if near.sum() < min_points:
            prev = None
            continue
        pose = world_from_camera_mm(transforms, frame.frame_id, frame.stamp_ns)
        near_points = frame.points_mm[near].astype(np.float64)
        common = pose.apply(near_points) if pose is not None else near_points
        still = False
        if prev is not None and runs:
            before, before_points = prev
            if frame.thumbnail is not None and before.thumbnail is not None:
                still = image_change(before.thumbnail, frame.thumbnail) < still_change
            else:
                d, _ = cKDTree(before_points).query(common, k=1, distance_upper_bound=still_mm)
                still = float(np.mean(np.isfinite(d))) >= still_fraction
        if still:
            runs[-1].append((frame, near, pose))
        else:
            runs.append([(frame, near, pose)])
        prev = (frame, common)
    holds = []
    for run in runs:
        if len(run) < min_frames:
            continue
        holds.append(_merge(len(holds), run))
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
