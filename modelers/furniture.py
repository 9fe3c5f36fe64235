"""Furniture cube modeler (paper V-D): the front plane of a large piece of furniture, its rectangle and depth.

Large furniture does not fit one view, so the 3-D edge points of all frames of the mode are merged in the
world frame by the odometry. Then:

1. the plane segment finder, restricted to vertical planes, finds the candidate planes (after the floor's
   points are set aside); each plane's *segment* is its largest connected patch;
2. the front is the segment the wearer was looking at: the one the cameras' optical axes hit first (the
   wall behind is hit later, a side face not at all);
3. the rectangle finder fits the front's outline (its contour points, so door gaps and handles inside do
   not pull it), with the rectangle upright;
4. depth: where the wearer also saw a side, the side's edge points run back from the front's vertical
   edge, perpendicular to it; the depth is how far they run without a gap. Otherwise the paper's
   assumption applies, depth = width, and the model says ``depth_assumed: true``.

Output keys: ``{"mode": "furniture", "size_mm": [width, depth, height], "depth_assumed"}``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from headrig.messages import ModelResult
from headrig.modelers.base import ModelOutput, TopView
from headrig.modelers.cloud_common import box_mesh, contiguous_extent
from headrig.modelers.edges import EdgeOptions
from headrig.modelers.planes import (
    Plane,
    Rectangle,
    extremal_contour_points,
    find_plane,
    find_planes,
    find_rectangle,
    intersect_rays,
    largest_segment,
    merge_slices,
    plane_axes,
    plane_from_points_svd,
    segment_containing,
    to_plane_2d,
)
from headrig.modelers.views import (
    EdgeFrameModeler,
    PosedFrame,
    WorldCloud,
    floor_or_reason,
    lift_to_floor,
    merge_world,
    posed_frames,
    refine_plane_over_frames,
)

UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class FurnitureOptions:
    """Furniture modeler settings (``[modelers.furniture]`` options)."""

    frame_interval_s: float = 0.2
    voxel_mm: float = 5.0
    max_planes: int = 8
    min_points: int = 150
    min_front_mm: float = 250.0
    floor_mm: float = 40.0
    side_band_mm: float = 30.0
    side_min_points: int = 25
    side_min_run_mm: float = 120.0
    #: smallest half-width of the band of points taken as on a plane (it widens with the measured noise)
    plane_band_mm: float = 30.0
    #: frames looking at the front within this angle of its normal give its outline
    max_front_angle_deg: float = 25.0
    #: a front hiding less than this of what lies within its outline is no front (see ``seen_through``)
    max_seen_through: float = 0.4
    seed: int = 0


@dataclass(frozen=True)
class FurnitureFit:
    width_mm: float
    height_mm: float
    depth_mm: float
    depth_assumed: bool
    front: Plane
    rect: Rectangle
    u_axis: np.ndarray
    v_axis: np.ndarray
    origin: np.ndarray
    side_points: int


def _front_candidates(points: np.ndarray, rng: np.random.Generator, opt: FurnitureOptions
                      ) -> list[tuple[Plane, np.ndarray, np.ndarray, np.ndarray]]:
    """Vertical plane segments: (plane, member indices, in-plane 2-D coords, (u, v) axes).

    A plain front's edge points are a sparse outline, so a segment bridges gaps up to 250 mm.
    """
    upright = np.flatnonzero(points[:, 2] > opt.floor_mm)
    planes = merge_slices(find_planes(points[upright], rng, max_planes=opt.max_planes,
                                      min_inliers=opt.min_points, containing=UP, max_tilt_deg=5.0,
                                      inlier_mm=opt.plane_band_mm, adaptive_band=True,
                                      max_band_mm=2 * opt.plane_band_mm))
    out = []
    for plane in planes:
        members = upright[plane.inliers]
        u, v = plane_axes(plane.normal, UP)
        flat = to_plane_2d(points[members], np.zeros(3), u, v)
        seg = largest_segment(flat, cell_mm=50.0, gap_cells=5)
        if len(seg) < opt.min_points:
            continue
        span = np.ptp(flat[seg], axis=0)
        if span.min() < opt.min_front_mm:
            continue
        out.append((plane, members[seg], flat[seg], np.stack([u, v])))
    return out


def _gaze_votes(cands: list[tuple[Plane, np.ndarray, np.ndarray, np.ndarray]], cloud: WorldCloud,
                min_support: int) -> np.ndarray:
    """For each candidate, how many frames' optical axes hit it first, inside its segment's convex hull and
    within 60° of its normal (candidates with fewer than ``min_support`` points are not fronts: noise can
    form thin slabs)."""
    from scipy.spatial import ConvexHull, QhullError

    hulls = []
    for _, members, flat, _ in cands:
        eq = None
        if len(members) >= min_support:
            try:
                eq = ConvexHull(flat).equations
            except QhullError:
                eq = None
        hulls.append(eq)
    votes = np.zeros(len(cands))
    for eye, ray in zip(cloud.camera_positions, cloud.view_directions):
        hits = []
        for i, (plane, _, _, axes) in enumerate(cands):
            eq = hulls[i]
            denom = ray @ plane.normal
            # A front faces the camera; depth noise smears each edge into a sheet along the rays, which is
            # a "plane" too, but one the gaze meets at a grazing angle.
            if eq is None or abs(denom) < 0.5:
                continue
            t = (plane.offset_mm - eye @ plane.normal) / denom
            if t <= 0:
                continue
            p = eye + t * ray
            q = np.array([p @ axes[0], p @ axes[1]])
            if np.all(eq[:, :2] @ q + eq[:, 2] <= 50.0):
                hits.append((t, i))
        if hits:
            votes[min(hits)[1]] += 1
    return votes


def _gaze_points(plane: Plane, cloud: WorldCloud, u_axis: np.ndarray, v_axis: np.ndarray) -> np.ndarray:
    """Where the frames' optical axes meet the plane, in its 2-D coordinates."""
    hits = intersect_rays(cloud.camera_positions, cloud.camera_positions + cloud.view_directions,
                          plane.normal, plane.offset_mm)
    ahead = np.einsum("ij,ij->i", hits - cloud.camera_positions, cloud.view_directions) > 0
    hits = hits[ahead & np.all(np.isfinite(hits), axis=1)]
    return to_plane_2d(hits, np.zeros(3), u_axis, v_axis)


def _side_depth(posed: list[PosedFrame], front: Plane, toward_viewer: np.ndarray, u_axis: np.ndarray,
                v_axis: np.ndarray, rect: Rectangle, opt: FurnitureOptions) -> tuple[float | None, int]:
    """Depth measured on a side face, if one was seen: edge points in the side's plane (perpendicular to
    the front through one of its vertical edges), placed there along their viewing rays, running back from
    the front without a gap. Only frames whose camera is outside that side's plane can see the side.
    Returns (depth or None, number of side points of the best side)."""
    back = -toward_viewer
    offset_back = -front.offset_mm * float(np.sign(toward_viewer @ front.normal))  # back·p at the front
    v_lo, v_hi = rect.center[1] - rect.height / 2, rect.center[1] + rect.height / 2
    best: tuple[float | None, int] = (None, 0)
    for sign in (-1.0, 1.0):
        edge_u = rect.center[0] + sign * rect.width / 2
        depths = []
        for frame in posed:
            if sign * (frame.origin_mm @ u_axis - edge_u) < 100.0:
                continue  # this camera cannot see that side face
            pu = frame.points_mm @ u_axis
            near = np.abs(pu - edge_u) < opt.side_band_mm
            if not near.any():
                continue
            on_side = intersect_rays(frame.origin_mm, frame.points_mm[near], sign * u_axis, sign * edge_u)
            t = on_side @ back - offset_back
            pv = on_side @ v_axis
            ok = np.isfinite(t) & (t > 10.0) & (t < 3000.0) & (pv > max(v_lo, opt.floor_mm) + 30) & \
                (pv < v_hi + 30)
            depths.append(t[ok])
        t_all = np.concatenate(depths) if depths else np.zeros(0)
        if len(t_all) < opt.side_min_points:
            continue
        run = contiguous_extent(np.concatenate([[0.0], t_all]), 0.0, gap=60.0, bin_width=20.0, min_count=1)
        if run is None or run[1] < opt.side_min_run_mm:
            continue
        if best[0] is None or len(t_all) > best[1]:
            best = (run[1], len(t_all))
    return best


def _front_points_2d(posed: list[PosedFrame], plane: Plane, u_axis: np.ndarray, v_axis: np.ndarray,
                     region: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The front's edge points of every frame moved along their viewing rays onto the front plane, in the
    plane's 2-D coordinates (only points near the plane and inside the segment's region)."""
    lo, hi = region
    out = []
    for frame in posed:
        d = frame.points_mm @ plane.normal - plane.offset_mm
        near = np.abs(d) < plane.band_mm
        if not near.any():
            continue
        flat = to_plane_2d(frame.points_mm[near], np.zeros(3), u_axis, v_axis)
        inside = np.all((flat >= lo) & (flat <= hi), axis=1)
        if not inside.any():
            continue
        on_plane = intersect_rays(frame.origin_mm, frame.points_mm[near][inside], plane.normal, plane.offset_mm)
        good = np.all(np.isfinite(on_plane), axis=1)
        out.append(to_plane_2d(on_plane[good], np.zeros(3), u_axis, v_axis))
    return np.vstack(out) if out else np.zeros((0, 2))


def seen_through(points: np.ndarray, front: Plane, toward_viewer: np.ndarray, u_axis: np.ndarray,
                 v_axis: np.ndarray, rect: Rectangle, margin_mm: float = 50.0) -> tuple[float, int]:
    """How much of what the cameras saw within the front's outline lies well behind it (fraction, and
    the number of points within the outline).

    A furniture front is opaque: inside its outline the cameras see the front (its edges, handles, door
    gaps) and nothing behind it. A "front" that is a slab of a far, bare wall's edge points — stereo noise
    spreads a wall 3 m away over ±300 mm of depth, and the plane search takes the slab the gaze meets
    first — has most of the wall's points behind it. Measured on ray-cast scenes: furniture 0-5 %, bare
    walls 64-88 %.
    """
    offset = front.offset_mm * float(np.sign(toward_viewer @ front.normal))  # toward_viewer·p on the front
    ahead = points @ toward_viewer - offset
    q = to_plane_2d(points, np.zeros(3), u_axis, v_axis)
    inside = (np.abs(q[:, 0] - rect.center[0]) < rect.width / 2 - margin_mm) & \
        (np.abs(q[:, 1] - rect.center[1]) < rect.height / 2 - margin_mm)
    if not inside.any():
        return 0.0, 0
    behind = ahead[inside] < -max(100.0, 2.0 * front.band_mm)
    return float(behind.mean()), int(inside.sum())


def floor_top(points: np.ndarray, rng: np.random.Generator, opt: FurnitureOptions) -> float:
    """Height below which points belong to the floor: the floor plane's top, as thick as the floor's
    edge points are noisy (at least ``floor_mm``)."""
    low = points[points[:, 2] < 400.0]
    if len(low) < opt.min_points:
        return opt.floor_mm
    plane = find_plane(low, rng, normal_hint=UP, max_tilt_deg=5.0, inlier_mm=opt.plane_band_mm,
                       adaptive_band=True, min_inliers=opt.min_points)
    if plane is None:
        return opt.floor_mm
    level = plane.offset_mm / plane.normal[2]
    if abs(level) > 150.0:  # not the floor (a low shelf?): keep the default
        return opt.floor_mm
    return max(opt.floor_mm, level + plane.band_mm)


def fit_furniture(cloud: WorldCloud, posed: list[PosedFrame], rng: np.random.Generator,
                  opt: FurnitureOptions) -> FurnitureFit | str:
    points = cloud.points_mm
    if len(points) < opt.min_points:
        return f"too few 3-D edge points ({len(points)}, need {opt.min_points})"
    floor = floor_top(points, rng, opt)
    points = points[points[:, 2] > floor]
    posed = [dataclasses.replace(f, points_mm=f.points_mm[f.points_mm[:, 2] > floor],
                                 colors_rgb=f.colors_rgb[f.points_mm[:, 2] > floor]) for f in posed]
    cands = _front_candidates(points, rng, opt)
    if not cands:
        return "no vertical plane segment large enough for a furniture front was found"
    votes = _gaze_votes(cands, cloud, max(opt.min_points, int(0.02 * len(points))))
    if votes.max() <= 0:
        return "no plane segment in the direction the wearer was looking; face the furniture's front"
    plane, members, _, _ = cands[int(np.argmax(votes))]
    eye = cloud.camera_positions.mean(axis=0)
    toward_viewer = plane.normal * float(np.sign((eye @ plane.normal) - plane.offset_mm))
    u_axis, v_axis = plane_axes(toward_viewer, UP)
    origin = np.zeros(3)
    # The segment the wearer looked at (not merely the biggest), and the plane refitted on it alone.
    on_plane = plane.distances(points)
    members = np.flatnonzero(np.abs(on_plane) < plane.band_mm)
    gaze = _gaze_points(plane, cloud, u_axis, v_axis)
    seg = segment_containing(to_plane_2d(points[members], origin, u_axis, v_axis), gaze, 50.0, 5)
    members = members[seg]
    seg_lo = np.percentile(to_plane_2d(points[members], origin, u_axis, v_axis), 1, axis=0) - 100.0
    seg_hi = np.percentile(to_plane_2d(points[members], origin, u_axis, v_axis), 99, axis=0) + 100.0

    def in_segment(p: np.ndarray) -> np.ndarray:
        q = to_plane_2d(p, origin, u_axis, v_axis)
        return np.all((q >= seg_lo) & (q <= seg_hi), axis=1)

    refit = refine_plane_over_frames(posed, plane.normal, plane.offset_mm, plane.band_mm, in_segment, UP)
    if refit is not None:
        normal, offset = refit
    else:
        normal, offset, _ = plane_from_points_svd(points[members], UP)
    plane = Plane(normal, offset, members, plane.score, plane.rms_mm, plane.band_mm)
    toward_viewer = plane.normal * float(np.sign((eye @ plane.normal) - plane.offset_mm))
    u_axis, v_axis = plane_axes(toward_viewer, UP)
    gaze = _gaze_points(plane, cloud, u_axis, v_axis)
    seg_flat = to_plane_2d(points[members], origin, u_axis, v_axis)
    region = (np.percentile(seg_flat, 1, axis=0) - 100.0, np.percentile(seg_flat, 99, axis=0) + 100.0)
    # The front's outline from the frames that face it (oblique views put side-face points beside it).
    facing = [f for f in posed if -(f.optical_axis @ toward_viewer) > np.cos(np.radians(opt.max_front_angle_deg))]
    flat = _front_points_2d(facing if len(facing) >= 2 else posed, plane, u_axis, v_axis, region)
    if len(flat) < opt.min_points:
        return f"too few edge points on the front plane ({len(flat)})"
    # Floor texture along the base lies in the front plane's band too: the front's outline is above it.
    flat = flat[flat[:, 1] > floor]
    flat = flat[segment_containing(flat, gaze, 50.0, 5)]
    if len(flat) < opt.min_points:
        return f"too few edge points on the front plane above the floor ({len(flat)})"
    outline = extremal_contour_points(flat, strip_mm=20.0)
    # Standing on the floor (its sides come down to it): the bottom is the floor, z = 0; its own bottom
    # edge is lost in the floor's texture, and a door gap must not be taken for it.
    on_floor = float(np.percentile(flat[:, 1], 1)) < floor + 150.0
    rect = find_rectangle(flat[outline], rng, angle_rad=0.0, fix_angle=True,
                          bottom=0.0 if on_floor else None)
    if rect is None:
        return "the front's outline could not be fitted with a rectangle"
    through, inside = seen_through(points, plane, toward_viewer, u_axis, v_axis, rect)
    if through > opt.max_seen_through:
        return (f"no furniture front: {100 * through:.0f} % of the {inside} points within the "
                f"{rect.width:.0f} x {rect.height:.0f} mm outline found lie behind it (a front hides what is "
                "behind it; this is a wall's noisy edge points, or nothing solid was looked at)")
    depth, side_n = _side_depth(posed, plane, toward_viewer, u_axis, v_axis, rect, opt)
    height = rect.height
    if depth is None:
        return FurnitureFit(rect.width, height, rect.width, True, plane, rect, u_axis, v_axis, origin, side_n)
    return FurnitureFit(rect.width, height, depth, False, plane, rect, u_axis, v_axis, origin, side_n)


class FurnitureModeler(EdgeFrameModeler):
    """Fits a cube to a large piece of furniture from its front (and a side, when seen)."""

    mode = "furniture"

    Options = FurnitureOptions
    options: FurnitureOptions

    def edge_options(self) -> EdgeOptions:
        return EdgeOptions(max_depth_mm=5000.0)

    def finish(self) -> list[ModelOutput]:
        stamp, nothing = self.collect_frames("furniture")
        if nothing is not None:
            return [nothing]
        cloud = merge_world(self.frames, self.context.transforms, self.options.voxel_mm)
        if cloud.frames_used == 0:
            return [self.cannot_model(f"no camera pose in the world frame for any of {len(self.frames)} "
                                      "frame(s) (need odometry or /tf)", stamp)]
        posed = posed_frames(self.frames, self.context.transforms)
        floor = floor_or_reason(cloud, posed)
        if isinstance(floor, str):
            return [self.cannot_model(floor, stamp, points=len(cloud.points_mm))]
        cloud, posed = lift_to_floor(cloud, posed, floor)
        fit = fit_furniture(cloud, posed, np.random.default_rng(self.options.seed), self.options)
        if isinstance(fit, str):
            return [self.cannot_model(fit, stamp, points=len(cloud.points_mm))]
        return [self._output(fit, cloud, stamp, floor)]

    def _output(self, fit: FurnitureFit, cloud: WorldCloud, stamp: int, floor_z_mm: float = 0.0) -> ModelOutput:
        model = {"mode": "furniture",
                 "size_mm": [round(fit.width_mm, 1), round(fit.depth_mm, 1), round(fit.height_mm, 1)],
                 "depth_assumed": fit.depth_assumed}
        n = np.cross(fit.u_axis, fit.v_axis)  # points towards the viewer
        top = fit.rect.center[1] + fit.rect.height / 2
        front_centre = (fit.u_axis * fit.rect.center[0] + fit.v_axis * (top - fit.height_mm / 2)
                        + n * (fit.front.offset_mm * float(np.sign(n @ fit.front.normal))))
        centre = front_centre - n * fit.depth_mm / 2 + np.array([0.0, 0.0, floor_z_mm])  # back in the world frame
        axes = np.column_stack([fit.u_axis, -n, fit.v_axis])
        mesh = box_mesh("furniture", centre, axes, (fit.width_mm, fit.depth_mm, fit.height_mm))
        outline = mesh.vertices_mm[[0, 2, 6, 4, 0], :2]
        label = f"{fit.width_mm:.0f} x {fit.depth_mm:.0f} x {fit.height_mm:.0f}" + (
            " (depth assumed)" if fit.depth_assumed else "")
        view = TopView("furniture", cloud.points_mm[:, :2], (outline,), ((float(centre[0]), float(centre[1]),
                                                                          label),))
        return ModelOutput(ModelResult(stamp, "furniture", True, model), meshes=(mesh,), top_view=view)
