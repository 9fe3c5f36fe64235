"""Chair modeler (paper V-C): an abstract chair primitive fitted to 3-D edge points by a particle filter.

The primitive is a seat, a backrest and two armrests, each a box, deliberately larger than any real chair
so one primitive fits chairs of many sizes. A particle filter over the chair's pose on the floor
(x, y, yaw) and seat height maximises the number of edge points inside the primitive, minus the points in
the space a sitter would occupy and above the armrests in front of the backrest (which must be empty: that
is what tells the front from the back, and a chair from one turned sideways). The
parts' real sizes then come from the points inside each part:

* seat height: the highest strong level of edge points over the seat's centre (its top edge), relative
  to the floor (the lowest wide level of edge points below the eyes, so a world frame from odometry that
  starts at the head, or drifts in height, does not matter);
* seat size, centre and yaw: the rectangle finder on the edge points at seat height;
* back height: the top level of the points in the backrest slab;
* armrests: present when the bands beside the seat, above it, are filled with points along most of the
  seat's depth on both sides (a stray point here and there does not fill them);
* part colours: the median colour of each part's points (from the images).

The wearer looks at the chair from the front (the paper's precondition); walls and the floor are removed
first (large vertical planes, points near z = 0), so the primitive is not pulled into a textured wall.

Output keys: ``{"mode": "chair", "armrests", "seat_height_mm", "seat_size_mm": [width, depth],
"back_height_mm", "center_mm": [x, y], "yaw_deg"}``; ``yaw_deg`` is the direction the chair faces (from
the backrest towards the seat's front edge): 0 = facing +y (north), counter-clockwise positive, as the
rest of the rig (and the simulator's scenes) count yaws; ``center_mm`` the seat's centre in the world
frame; heights from the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from headrig.messages import ModelResult
from headrig.modelers.base import ModelOutput, TopView
from headrig.modelers.cloud_common import box_mesh, rotation_about_z, upper_mode
from headrig.modelers.edges import EdgeFrame, EdgeOptions
from headrig.modelers.particle import ParticleFilter, maximise, wrap_angle
from headrig.modelers.planes import find_planes, find_rectangle, largest_segment, plane_axes, to_plane_2d
from headrig.modelers.views import (
    EdgeFrameModeler,
    WorldCloud,
    floor_or_reason,
    lift_to_floor,
    merge_world,
    posed_frames,
    world_from_camera_mm,
)

#: The abstract primitive, in the chair frame (u forward, v left, z up from the seat top), mm.
SEAT_HALF = 320.0
SEAT_BELOW, SEAT_ABOVE = 110.0, 25.0
BACK_U = (-340.0, -80.0)
BACK_Z = (60.0, 700.0)
ARM_V = (190.0, 400.0)
ARM_Z = (80.0, 350.0)
#: Where a sitter's body goes: points here count against a pose.
FREE_U = (-60.0, SEAT_HALF)
FREE_V = 140.0
FREE_Z = (70.0, 450.0)
#: ...and above the armrests, in front of the backrest (with a chair turned sideways, its backrest would
#: stand there)
FREE_ABOVE_ARMS_Z = (400.0, 700.0)
FREE_WEIGHT = 3.0


@dataclass(frozen=True)
class ChairOptions:
    """Chair modeler settings (``[modelers.chair]`` options)."""

    frame_interval_s: float = 0.2
    voxel_mm: float = 5.0
    particles: int = 20
    iterations: int = 60
    restarts: int = 3
    pf_points: int = 2000
    min_points: int = 150
    floor_mm: float = 60.0
    max_height_mm: float = 1500.0
    wall_extent_mm: float = 1300.0
    armrest_fill: float = 0.5
    near_mm: float = 2600.0
    seed: int = 0


def chair_score(points: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Points inside the abstract primitive minus ``FREE_WEIGHT`` × points in the sitter's space, for
    each particle (x, y, yaw, seat height) — P×4 params against N×3 points."""
    p = np.atleast_2d(params)
    dx = points[None, :, 0] - p[:, 0:1]
    dy = points[None, :, 1] - p[:, 1:2]
    c, s = np.cos(p[:, 2:3]), np.sin(p[:, 2:3])
    u = c * dx + s * dy
    v = np.abs(c * dy - s * dx)
    z = points[None, :, 2] - p[:, 3:4]
    in_u = np.abs(u) < SEAT_HALF
    seat = in_u & (v < SEAT_HALF) & (z > -SEAT_BELOW) & (z < SEAT_ABOVE)
    back = (u > BACK_U[0]) & (u < BACK_U[1]) & (v < SEAT_HALF) & (z > BACK_Z[0]) & (z < BACK_Z[1])
    arms = in_u & (v > ARM_V[0]) & (v < ARM_V[1]) & (z > ARM_Z[0]) & (z < ARM_Z[1])
    free = (u > FREE_U[0]) & (u < FREE_U[1]) & (v < FREE_V) & (z > FREE_Z[0]) & (z < FREE_Z[1])
    free |= (u > FREE_U[0]) & (u < FREE_U[1]) & (v > ARM_V[0]) & (v < ARM_V[1]) & \
        (z > FREE_ABOVE_ARMS_Z[0]) & (z < FREE_ABOVE_ARMS_Z[1])
    return (seat | back | arms).sum(axis=1) - FREE_WEIGHT * free.sum(axis=1)


def _constrain(p: np.ndarray) -> np.ndarray:
    out = p.copy()
    out[:, 2] = wrap_angle(out[:, 2])
    out[:, 3] = np.clip(out[:, 3], 250.0, 750.0)
    return out


def chair_tracker(points: np.ndarray, initial: np.ndarray, rng: np.random.Generator) -> ParticleFilter:
    """A particle filter tracking the primitive's pose (x, y, yaw, seat height) frame by frame."""
    pts = np.asarray(points, dtype=np.float64)
    return ParticleFilter(lambda q: chair_score(pts, q), initial, np.array([20.0, 20.0, 0.05, 10.0]), rng,
                          _constrain)


@dataclass(frozen=True)
class ChairFit:
    armrests: bool
    seat_height_mm: float
    seat_size_mm: tuple[float, float]
    back_height_mm: float
    center_mm: tuple[float, float]
    yaw_rad: float
    back_u_mm: float
    armrest_fill: tuple[float, float]
    colors: dict[str, tuple[int, int, int]]
    primitive_points: int


def remove_room(points: np.ndarray, rng: np.random.Generator, opt: ChairOptions,
                walls: list[tuple[np.ndarray, float]] | None = None) -> np.ndarray:
    """Mask of the points that are not floor, not wall, and below ``max_height_mm``; the walls found
    (normal, offset) are appended to ``walls``."""
    z = points[:, 2]
    keep = (z > opt.floor_mm) & (z < opt.max_height_mm)
    upright = np.flatnonzero(z > opt.floor_mm)
    if len(upright) < 200:
        return keep
    planes = find_planes(points[upright], rng, max_planes=4, min_inliers=200, containing=np.array([0, 0, 1.0]),
                         max_tilt_deg=6.0, inlier_mm=20.0)
    for plane in planes:
        members = upright[plane.inliers]
        u, v = plane_axes(plane.normal)
        flat = to_plane_2d(points[members], np.zeros(3), u, v)
        seg = largest_segment(flat, cell_mm=50.0, gap_cells=2)
        if len(seg) == 0:
            continue
        span = np.percentile(flat[seg], 98, axis=0) - np.percentile(flat[seg], 2, axis=0)
        top = np.percentile(points[members[seg], 2], 98)
        if span[0] > opt.wall_extent_mm or span[1] > opt.wall_extent_mm or top > opt.max_height_mm:
            near = np.abs(points @ plane.normal - plane.offset_mm) < 25.0
            keep &= ~near
            if walls is not None:
                walls.append((np.asarray(plane.normal, float), float(plane.offset_mm)))
    return keep


def _initial_particles(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Particles around the densest spots of chair-height points, all yaws, plausible seat heights."""
    sel = points[(points[:, 2] > 150) & (points[:, 2] < 1200)]
    if len(sel) == 0:
        sel = points
    cell = 150.0
    keys = np.floor(sel[:, :2] / cell).astype(np.int64)
    uniq, counts = np.unique(keys, axis=0, return_counts=True)
    # Smooth the counts over neighbouring cells so a chair's centre (not one leg) wins.
    score = counts.astype(float).copy()
    lookup = {tuple(k): c for k, c in zip(uniq, counts)}
    for i, k in enumerate(uniq):
        score[i] = sum(lookup.get((k[0] + a, k[1] + b), 0) for a in (-1, 0, 1) for b in (-1, 0, 1))
    top = uniq[np.argsort(-score)[:3]]
    centres = (top + 0.5) * cell
    pick = centres[rng.integers(0, len(centres), count)] + rng.normal(0, 80.0, (count, 2))
    yaw = rng.uniform(-np.pi, np.pi, count)
    height = rng.uniform(380.0, 520.0, count)
    return np.column_stack([pick, yaw, height])


#: What a chair's measured parts may be (mm): outside these, what was fitted is not a chair.
SEAT_WIDTH_RANGE = (300.0, 900.0)
SEAT_DEPTH_RANGE = (280.0, 850.0)
MIN_BACK_ABOVE_SEAT = 150.0


def fit_chair(points: np.ndarray, colors: np.ndarray, rng: np.random.Generator,
              opt: ChairOptions, cameras: np.ndarray | None = None) -> ChairFit | str:
    """Fit the chair to world-frame edge points (mm); a string says why it could not. With ``cameras``
    (F×3, where the frames were seen from), a chair behind a wall the cameras saw is rejected."""
    pts = np.asarray(points, dtype=np.float64)
    walls: list[tuple[np.ndarray, float]] = []
    keep = remove_room(pts, rng, opt, walls)
    pts, cols = pts[keep], np.asarray(colors)[keep]
    if len(pts) < opt.min_points:
        return (f"too few 3-D edge points off the floor and walls ({len(pts)}, need {opt.min_points}); "
                "look at the chair from the front from about 1-2 m")
    sample = pts if len(pts) <= opt.pf_points else pts[rng.choice(len(pts), opt.pf_points, replace=False)]

    def score(q: np.ndarray) -> np.ndarray:
        return chair_score(sample, q)

    best = None
    for _ in range(max(1, opt.restarts)):
        init = _initial_particles(sample, opt.particles, rng)
        res = maximise(score, init, np.array([60.0, 60.0, 0.35, 30.0]), opt.iterations, rng, shrink=0.93,
                       min_sigma=np.array([5.0, 5.0, 0.01, 3.0]), constrain=_constrain, patience=15)
        if best is None or res.score > best.score:
            best = res
    assert best is not None
    x, y, yaw, h = best.params
    inside = int(chair_score(pts, best.params[None])[0])
    if inside < opt.min_points // 2:
        return f"no chair-shaped object found ({inside} edge points fit the chair primitive)"
    fit = _measure_parts(pts, cols, float(x), float(y), float(yaw), float(h), rng, opt, inside)
    if isinstance(fit, str):
        return fit
    return _implausible(fit, walls, cameras) or fit


def _implausible(fit: ChairFit, walls: list[tuple[np.ndarray, float]], cameras: np.ndarray | None) -> str | None:
    """Why the measured parts are not a chair (None if they may be): sizes no chair has, or a seat
    behind a wall (in a bare room the primitive still finds edge points to fill: wall seams, corners)."""
    w, d = fit.seat_size_mm
    if not (SEAT_WIDTH_RANGE[0] <= w <= SEAT_WIDTH_RANGE[1] and SEAT_DEPTH_RANGE[0] <= d <= SEAT_DEPTH_RANGE[1]):
        return (f"no chair found: the best fit has a seat of {w:.0f} x {d:.0f} mm (a chair's is "
                f"{SEAT_WIDTH_RANGE[0]:.0f}-{SEAT_WIDTH_RANGE[1]:.0f} wide, {SEAT_DEPTH_RANGE[0]:.0f}-"
                f"{SEAT_DEPTH_RANGE[1]:.0f} deep)")
    if fit.back_height_mm - fit.seat_height_mm < MIN_BACK_ABOVE_SEAT:
        return (f"no chair found: the best fit's backrest rises only {fit.back_height_mm - fit.seat_height_mm:.0f} mm "
                "above its seat")
    if cameras is not None and len(cameras):
        eye = np.median(np.asarray(cameras, float), axis=0)
        seat = np.array([fit.center_mm[0], fit.center_mm[1], fit.seat_height_mm])
        for normal, offset in walls:
            if (seat @ normal - offset) * (eye @ normal - offset) < 0 and abs(seat @ normal - offset) > 100.0:
                return "no chair found: the best fit lies behind a wall; look at the chair from the front"
    return None


def _chair_frame(points: np.ndarray, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = points[:, 0] - x, points[:, 1] - y
    return c * dx + s * dy, -s * dx + c * dy


def _median_color(colors: np.ndarray, mask: np.ndarray) -> tuple[int, int, int]:
    if not mask.any():
        return (128, 128, 128)
    m = np.median(colors[mask].astype(float), axis=0)
    return (int(m[0]), int(m[1]), int(m[2]))


def _levels(z: np.ndarray, bandwidth: float, min_fraction: float) -> list[float]:
    """Strong levels (modes of the smoothed height histogram) of a set of points, highest first."""
    if len(z) == 0:
        return []
    lo, hi = z.min() - 30, z.max() + 30
    hist, edges = np.histogram(z, bins=max(int(hi - lo), 3), range=(lo, hi))
    from scipy.ndimage import gaussian_filter1d

    density = gaussian_filter1d(hist.astype(float), bandwidth)
    peaks = np.flatnonzero((density[1:-1] >= density[:-2]) & (density[1:-1] > density[2:])) + 1
    if len(peaks) == 0:
        return []
    peaks = peaks[density[peaks] >= min_fraction * density[peaks].max()]
    return sorted((float(0.5 * (edges[k] + edges[k + 1])) for k in peaks), reverse=True)


def _seat_level(u: np.ndarray, v: np.ndarray, z: np.ndarray, back_u: float, h_guess: float) -> float | None:
    """The seat's top: the highest strong level of edge points in front of the backrest that reaches the
    seat's centre line (armrests do not) and has free space above it (where a sitter's body goes)."""
    region = (u > back_u - 20) & (u < back_u + 750) & (np.abs(v) < SEAT_HALF + 30) & (z > 220) & \
        (z < h_guess + 200)
    qualifying: list[tuple[float, int]] = []
    # 14 mm: the seat's top edge is horizontal, the worst case for stereo along rows; its points scatter
    # by ±20 mm in height, and a narrower kernel splits them into two levels (the higher one won)
    for level in _levels(z[region], bandwidth=14.0, min_fraction=0.1):
        at = region & (np.abs(z - level) < 15)
        if at.sum() < 10:
            continue
        central = np.mean(np.abs(v[at]) < 130)
        # The sitter's space over the seat (up to its front edge: the level's own extent forward).
        front = float(np.percentile(u[at], 95))
        above = (u > back_u + 60) & (u < front - 20) & (np.abs(v) < 150) & (z > level + 50) & \
            (z < level + 220)
        if central >= 0.08 and above.sum() <= 0.5 * at.sum():
            qualifying.append((level, int(at.sum())))
    if not qualifying:
        return None
    # The highest of the strong ones: a weak level above the seat (a few stray points from the backrest's
    # foot) must not win over the seat's outline.
    strongest = max(n for _, n in qualifying)
    level = max(lv for lv, n in qualifying if n >= 0.5 * strongest)
    near = region & (np.abs(z - level) < 12)
    return float(np.mean(z[near]))


def _measure_parts(pts: np.ndarray, cols: np.ndarray, x: float, y: float, yaw: float, h: float,
                   rng: np.random.Generator, opt: ChairOptions, inside: int) -> ChairFit | str:
    z = pts[:, 2]
    u, v = _chair_frame(pts, x, y, yaw)
    # Backrest: the densest slab of points behind the seat, above it.
    behind = (u > BACK_U[0] - 60) & (u < 100) & (np.abs(v) < SEAT_HALF) & (z > h + 100) & (z < h + BACK_Z[1])
    if behind.sum() < 20:
        return f"no backrest found behind the seat ({int(behind.sum())} points); is it a stool?"
    back_u = upper_mode(-u[behind], bandwidth=15.0, min_fraction=0.5)
    back_u = -back_u if back_u is not None else float(np.median(u[behind]))
    seat_top = _seat_level(u, v, z, back_u, h)
    if seat_top is None:
        return "no seat found in front of the backrest (no level of edge points with free space above it)"
    # Seat outline: the rectangle finder on the points at seat height.
    band = (np.abs(z - seat_top) < 25) & (u > back_u - 30) & (u < back_u + 750) & (np.abs(v) < 420)
    if band.sum() < 20:
        return f"too few edge points at seat height ({int(band.sum())})"
    rect = find_rectangle(pts[band, :2], rng, angle_rad=yaw)
    if rect is None:
        return "the seat outline could not be fitted"
    ax_a, ax_b = rect.axes()
    forward = np.array([np.cos(yaw), np.sin(yaw)])
    if abs(ax_a @ forward) >= abs(ax_b @ forward):
        depth, width, fwd = rect.width, rect.height, ax_a * np.sign(ax_a @ forward)
    else:
        depth, width, fwd = rect.height, rect.width, ax_b * np.sign(ax_b @ forward)
    yaw_fit = float(np.arctan2(fwd[1], fwd[0]))
    cx, cy = rect.center
    u, v = _chair_frame(pts, cx, cy, yaw_fit)
    # The backrest rises from the seat's rear edge: the densest depth of the points just behind it.
    rear = (u > -depth / 2 - 150) & (u < -depth / 2 + 80) & (np.abs(v) < width / 2 + 40) & (z > seat_top + 100)
    if rear.sum() < 15:
        return f"no backrest found behind the seat ({int(rear.sum())} points); is it a stool?"
    mode = upper_mode(-u[rear], bandwidth=10.0, min_fraction=0.5)
    back_u = -mode if mode is not None else float(np.median(u[rear]))
    back_slab = (np.abs(u - back_u) < 70) & (np.abs(v) < width / 2 + 40) & (z > seat_top + 60) & \
        (z < seat_top + BACK_Z[1])
    if back_slab.sum() < 15:
        return f"no backrest found behind the seat ({int(back_slab.sum())} points); is it a stool?"
    back_top = upper_mode(z[back_slab], bandwidth=10.0, min_fraction=0.25)
    assert back_top is not None
    # Armrests: fill of the bands beside the seat along its depth.
    fills = []
    for side in (1.0, -1.0):
        arm = (side * v > width / 2 - 25) & (side * v < width / 2 + 150) & (u > -depth / 2) & \
            (u < depth / 2) & (z > seat_top + ARM_Z[0]) & (z < seat_top + ARM_Z[1])
        bins = np.clip(((u[arm] + depth / 2) / depth * 8).astype(int), 0, 7)
        counts = np.bincount(bins, minlength=8)
        fills.append(float(np.mean(counts >= 2)))
    armrests = float(np.mean(fills)) >= opt.armrest_fill
    seat_mask = band & (np.abs(u) < depth / 2 - 15) & (np.abs(v) < width / 2 - 15)
    colors = {"seat": _median_color(cols, seat_mask | (band & (np.abs(v) < width / 2))),
              "back": _median_color(cols, back_slab)}
    if armrests:
        arm_mask = (np.abs(v) > width / 2 - 25) & (np.abs(v) < width / 2 + 150) & (np.abs(u) < depth / 2) & \
            (z > seat_top + ARM_Z[0]) & (z < seat_top + ARM_Z[1])
        colors["armrests"] = _median_color(cols, arm_mask)
    return ChairFit(armrests, float(seat_top), (float(width), float(depth)), float(back_top),
                    (float(cx), float(cy)), yaw_fit, back_u, (fills[0], fills[1]), colors, inside)


def yaw_deg_from_forward(forward_rad: float) -> float:
    """The rig's yaw convention (0 = facing +y / north, counter-clockwise positive, in (−180, 180]) of a
    facing direction given as an angle from +x."""
    deg = float(np.degrees(forward_rad)) - 90.0
    return float(-((-deg + 180.0) % 360.0 - 180.0))


class ChairModeler(EdgeFrameModeler):
    """Fits the abstract chair primitive to the 3-D edge points seen while the mode is on."""

    mode = "chair"

    Options = ChairOptions
    options: ChairOptions

    def edge_options(self) -> EdgeOptions:
        return EdgeOptions(max_depth_mm=4000.0)

    def finish(self) -> list[ModelOutput]:
        stamp, nothing = self.collect_frames("a chair")
        if nothing is not None:
            return [nothing]
        cloud = merge_world(self.frames, self.context.transforms, self.options.voxel_mm)
        if cloud.frames_used == 0:
            return [self.cannot_model(f"no camera pose in the world frame for any of {len(self.frames)} "
                                      "frame(s) (need odometry or /tf)", stamp)]
        looked_at = self._frames_looking_at_one_place()
        if 3 <= len(looked_at) < cloud.frames_used:
            result = self._fit(merge_world(looked_at, self.context.transforms, self.options.voxel_mm), stamp,
                               looked_at)
            if not result.result.ok:
                result = self._fit(cloud, stamp, self.frames)
        else:
            result = self._fit(cloud, stamp, self.frames)
        if result.result.ok:
            # Again from the frames that looked at the chair from near (a whole log's walk to it adds far,
            # noisy views and, with visual odometry, its drift).
            near = self._frames_near(result.result.model["center_mm"])
            if 0 < len(near) < cloud.frames_used:
                again = self._fit(merge_world(near, self.context.transforms, self.options.voxel_mm), stamp, near)
                if again.result.ok:
                    return [again]
        return [result]

    def _frames_looking_at_one_place(self) -> list[EdgeFrame]:
        """The frames whose gaze (the median of their near edge points) falls on the spot most frames look
        at: the wearer standing before the chair, not walking to it."""
        targets, frames = [], []
        for frame in self.frames:
            pose = world_from_camera_mm(self.context.transforms, frame.frame_id, frame.stamp_ns)
            near = frame.points_mm[frame.points_mm[:, 2] < 3000.0]
            if pose is None or len(near) < 30:
                continue
            targets.append(pose.apply(np.median(near, axis=0)[None])[0, :2])
            frames.append(frame)
        if not frames:
            return []
        t = np.asarray(targets)
        close = np.linalg.norm(t[:, None] - t[None], axis=2) < 600.0
        best = int(np.argmax(close.sum(axis=1)))
        return [f for f, ok in zip(frames, close[best]) if ok]

    def _frames_near(self, center_mm: list[float]) -> list[EdgeFrame]:
        """The frames whose camera was within ``near_mm`` of the chair and looked at it."""
        out = []
        target = np.array([center_mm[0], center_mm[1], 0.0])
        for frame in self.frames:
            pose = world_from_camera_mm(self.context.transforms, frame.frame_id, frame.stamp_ns)
            if pose is None:
                continue
            to_chair = target - pose.translation
            to_chair[2] = 0.0
            dist = float(np.linalg.norm(to_chair))
            axis = pose.rotation[:, 2].copy()
            axis[2] = 0.0
            norm = float(np.linalg.norm(axis))
            facing = norm > 0.1 and float(axis @ to_chair) / (norm * max(dist, 1.0)) > np.cos(np.radians(35.0))
            if dist < self.options.near_mm and facing:
                out.append(frame)
        return out

    def _fit(self, cloud: WorldCloud, stamp: int, frames: list[EdgeFrame]) -> ModelOutput:
        floor = floor_or_reason(cloud, posed_frames(frames, self.context.transforms))
        if isinstance(floor, str):
            return self.cannot_model(floor, stamp, points=len(cloud.points_mm))
        cloud, _ = lift_to_floor(cloud, [], floor)
        rng = np.random.default_rng(self.options.seed)
        fit = fit_chair(cloud.points_mm, cloud.colors_rgb, rng, self.options, cloud.camera_positions)
        if isinstance(fit, str):
            return self.cannot_model(fit, stamp, points=len(cloud.points_mm))
        return self._output(fit, cloud.points_mm, stamp, floor)

    def _output(self, fit: ChairFit, points: np.ndarray, stamp: int, floor_z_mm: float = 0.0) -> ModelOutput:
        model = {"mode": "chair", "armrests": fit.armrests, "seat_height_mm": round(fit.seat_height_mm, 1),
                 "seat_size_mm": [round(fit.seat_size_mm[0], 1), round(fit.seat_size_mm[1], 1)],
                 "back_height_mm": round(fit.back_height_mm, 1),
                 "center_mm": [round(fit.center_mm[0], 1), round(fit.center_mm[1], 1)],
                 "yaw_deg": round(yaw_deg_from_forward(fit.yaw_rad), 2)}
        r = rotation_about_z(fit.yaw_rad)
        fwd, left = r[:, 0], r[:, 1]
        # meshes in the world frame: the floor found in the cloud, where the world frame puts it
        centre = np.array([fit.center_mm[0], fit.center_mm[1], floor_z_mm])
        w, d = fit.seat_size_mm
        seat_t = 40.0
        meshes = [box_mesh("chair_seat", centre + np.array([0.0, 0.0, fit.seat_height_mm - seat_t / 2]), r, (d, w, seat_t),
                           fit.colors["seat"])]
        back_h = max(fit.back_height_mm - fit.seat_height_mm, 10.0)
        meshes.append(box_mesh("chair_back", centre + fwd * (-d / 2 - 20) + np.array([0.0, 0.0, fit.seat_height_mm + back_h / 2]),
                               r, (40.0, w, back_h), fit.colors["back"]))
        outlines = []
        if fit.armrests:
            for side in (1, -1):
                c = centre + left * side * (w / 2 + 30) + np.array([0.0, 0.0, fit.seat_height_mm + 200])
                meshes.append(box_mesh("chair_armrest_left" if side > 0 else "chair_armrest_right", c, r, (d, 60.0, 30.0), fit.colors.get("armrests")))
        for mesh in meshes:
            corners = mesh.vertices_mm[[0, 2, 6, 4, 0], :2]
            outlines.append(corners)
        top = TopView("chair", points[:, :2], tuple(outlines),
                      ((fit.center_mm[0], fit.center_mm[1],
                        f"seat {w:.0f}x{d:.0f} h{fit.seat_height_mm:.0f}"),))
        return ModelOutput(ModelResult(stamp, "chair", True, model), meshes=tuple(meshes), top_view=top)
