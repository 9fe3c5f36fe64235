"""Table modeler: the rectangle of a table's top and its height, from the tilted/vertical laser while the
wearer walks along the table (paper V-B).

Method:

1. Every beam of the vertical/tilted laser (and of the horizontal one when the head looks down far enough)
   is placed in the world with its own pose: the odometry registers the scans between the base and the end
   frame. Heights are measured from the floor **each scan sees** (its steep downward beams), so the
   odometry's height error cancels.
2. **The top's height**: split-and-merge segments of the scans (``modelers.lines``) that are parallel to the
   floor and between 350 and 1200 mm above it; the height with the most segment length is the top
   (not a chair seat, not a shelf: the one the wearer looked at most). It is refined as the noise-weighted
   mean height of every return on those runs.
3. **The outline**: each beam that comes down through the top's plane either returns there (it hit the
   top) or goes on (nothing at that point at that height). The top is the region of the first; its
   orientation is that of the minimum-area rectangle around it, and each of the four edges is then placed
   with :func:`~headrig.modelers.lines.opening_edge` from the rays crossing near it (a ray that passes just
   outside the edge while moving back under the top meets the plate's side face: the same reasoning as a
   door's jamb), to a fraction of the beam spacing.

Result (world frame, mm): ``size_mm`` [long side, short side], ``height_mm`` above the floor,
``center_mm`` [x, y], ``yaw_deg`` of the long side from world x in (-90°, 90°].
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import cv2
import numpy as np

from headrig.messages import Marker, ModelResult
from headrig.modelers.base import Mesh, Modeler, ModelingContext, ModelOutput, TopView
from headrig.modelers.common import (
    ScanCollector,
    box_mesh,
    horizontal_segments,
    line_strip,
    rect_outline,
    scan_segments,
    subsample,
    surface_height_mm,
    text_marker,
)
from headrig.modelers.lines import opening_edge, range_sigma_mm, rotation_2d
from headrig.modelers.scans import PoseSource, PoseUnavailable, ScanRays, classify_scans, evenly, rays_for

MIN_HEIGHT_MM = 350.0
MAX_HEIGHT_MM = 1200.0
MAX_SCANS = 200
PLATE_MIN_THICKNESS_MM = 15.0


class TableModeler(Modeler):
    """See the module docstring. Option ``max_scans`` (200)."""

    mode: ClassVar[str] = "table"

    def __init__(self, context: ModelingContext | None = None) -> None:
        super().__init__(context)
        self.inputs = ScanCollector()

    def feed(self, topic: str, message: Any, log_time_ns: int) -> None:
        self.inputs.feed(message)

    def finish(self) -> list[ModelOutput]:
        stamp = self.inputs.last_stamp_ns
        if not self.inputs.scans:
            return [self.cannot_model("no laser scans in the table session (no LaserScan messages)", stamp)]
        poses = PoseSource(self.context.transforms, self.inputs.imu, self.inputs.mag,
                           float(self.context.options.get("declination_deg", 0.0)))
        try:
            _horizontal, tilted, _ = classify_scans(self.inputs.scans, poses, horizontal_within_deg=12.0)
        except PoseUnavailable as exc:
            return [self.cannot_model(f"the scans cannot be placed in the world: {exc}", stamp)]
        if len(tilted) < 3:
            return [self.cannot_model(
                f"{len(tilted)} scans of a tilted or vertical laser; the table top is measured by a laser "
                "looking down at it while the wearer walks along the table", stamp)]
        limit = int(self.context.options.get("max_scans", MAX_SCANS))
        rays = rays_for(evenly(tilted, limit), poses)
        if rays is None:
            return [self.cannot_model("no pose for the tilted laser's scans", stamp)]
        if rays.pose_source != "transforms":
            return [self.cannot_model("the head's world position is unknown (only the IMU's orientation): the "
                                      "table is registered between base and end frames by odometry (replay with "
                                      "visual odometry, --vo on, or a simulated log with "
                                      "--poses-from-ground-truth)", stamp)]
        return [self._model(rays, stamp)]

    def _model(self, rays: ScanRays, stamp: int) -> ModelOutput:
        floor_all, support = surface_height_mm(rays, 0.0, 400.0)
        if support < 20:
            floor_all = 0.0
        floor = _floor_per_scan(rays, floor_all)
        height = _top_height(rays, floor)
        if height is None:
            return self.cannot_model(
                f"no surface parallel to the floor between {MIN_HEIGHT_MM:.0f} and {MAX_HEIGHT_MM:.0f} mm "
                "in the scans (is the laser looking at the table top?)", stamp)
        z_rel = rays.origin_mm[:, 2] - floor[rays.scan]
        dz = rays.direction[:, 2]
        # rays coming down through the top's plane, where they cross it and what they returned there
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (height - z_rel) / dz
        ok = (dz < -0.05) & (t > 0) & (t < rays.range_max_mm[rays.scan]) & ~np.isnan(rays.range_mm)
        ok &= ~np.isneginf(rays.range_mm)
        xy = rays.origin_mm[ok, :2] + t[ok, None] * rays.direction[ok, :2]
        r = np.where(np.isfinite(rays.range_mm[ok]), rays.range_mm[ok] - t[ok], np.inf)
        sig = np.maximum(range_sigma_mm(np.where(np.isfinite(rays.range_mm[ok]), rays.range_mm[ok], 0.0)), 10.0)
        dirs = rays.direction[ok]
        hit = np.abs(r) < 3.0 * sig
        # a return at the top's height on a wall or a leg is not the top: the top is flat along the scan
        hit &= _flat_along_scan(rays)[ok]
        # nor is one under a surface that goes on upwards (a wall next to the table's end)
        hit_idx = np.flatnonzero(hit)
        ok_idx = np.flatnonzero(ok)[hit_idx]
        ret_xy = rays.origin_mm[ok_idx, :2] + np.nan_to_num(rays.range_mm[ok_idx], posinf=0.0)[:, None] * \
            rays.direction[ok_idx, :2]
        hit[hit_idx[_below_something(rays, floor, height, ret_xy)]] = False
        if np.count_nonzero(hit) < 30:
            return self.cannot_model("the table top was hit by too few beams to outline it", stamp,
                                     height_mm=round(height, 1))
        top_pts = _largest_cluster(xy[hit])
        (cx, cy), _size, ang = cv2.minAreaRect(top_pts.astype(np.float32))
        yaw = math.radians(ang)
        rot = rotation_2d(yaw)
        # the extent without the odd stray return (one beam grazing a wall at the top's height): 0.1 % of
        # the points may lie outside on each side
        local = (top_pts - np.array([cx, cy])) @ rot
        lo_q, hi_q = np.percentile(local, [0.1, 99.9], axis=0)
        centre = np.array([cx, cy]) + rot @ ((lo_q + hi_q) / 2)
        half = (hi_q - lo_q) / 2
        # each edge from the rays crossing the plane near it (not occluded above the plane)
        u = (xy - centre) @ rot
        d_local = dirs[:, :2] @ rot
        usable = r > -3.0 * sig
        bounds = []
        measured = []
        for axis in (0, 1):
            other = 1 - axis
            along = np.abs(u[:, other]) < half[other] - 40.0
            for sign in (-1.0, 1.0):
                m = usable & along & (np.abs(sign * u[:, axis] - half[axis]) < 120.0)
                # q grows out of the table; the plate's side face is met by rays moving back toward the table
                e = opening_edge(-sign * u[m, axis] * -1.0 if False else sign * u[m, axis], r[m],
                                 -sign * d_local[m, axis], sig[m], half[axis], search=100.0,
                                 depth_rate=-dirs[m, 2], min_wall_mm=PLATE_MIN_THICKNESS_MM)
                if e is not None and e.measured:
                    bounds.append(sign * e.position)
                    measured.append(True)
                else:
                    bounds.append(sign * half[axis])
                    measured.append(False)
        lo_u, hi_u, lo_v, hi_v = bounds
        size = np.array([hi_u - lo_u, hi_v - lo_v])
        centre = centre + rot @ np.array([(lo_u + hi_u) / 2, (lo_v + hi_v) / 2])
        if size[1] > size[0]:              # long side first
            size = size[::-1]
            yaw += math.pi / 2
        yaw_deg = (math.degrees(yaw) + 90.0) % 180.0 - 90.0
        if yaw_deg <= -90.0:
            yaw_deg += 180.0
        model: dict[str, Any] = {
            "mode": "table",
            "size_mm": [round(float(size[0]), 1), round(float(size[1]), 1)],
            "height_mm": round(float(height), 1),
            "center_mm": [round(float(centre[0]), 1), round(float(centre[1]), 1)],
            "yaw_deg": round(yaw_deg, 2),
            "edges_measured": int(sum(measured)),
            "scans": rays.scan_count,
            "pose_source": rays.pose_source,
        }
        if not all(measured):
            model["notes"] = ["an edge of the top was not seen clearly; its side is the outermost return"]
        result = ModelResult(stamp, self.mode, True, model)
        outline = rect_outline(centre, (float(size[0]), float(size[1])), yaw_deg)
        z_top = float(height + floor_all)
        verts, faces = box_mesh(outline, z_top - 30.0, z_top)
        ring = np.vstack([outline, outline[:1]])
        markers: list[Marker] = [
            line_strip("table", 0, np.column_stack([ring, np.full(5, z_top)]), (0.9, 0.6, 0.2, 1.0)),
            text_marker("table", 1, np.array([centre[0], centre[1], z_top + 100]),
                        f"table {size[0]:.0f} x {size[1]:.0f} mm, h {height:.0f}"),
        ]
        view = TopView(f"table {size[0]:.0f} x {size[1]:.0f} mm, height {height:.0f} mm",
                       subsample(xy[hit]), (outline,))
        return ModelOutput(result, tuple(markers), (Mesh("table", verts, faces),), view)


def _below_something(rays: ScanRays, floor: np.ndarray, height: float, xy: np.ndarray,
                     cell_mm: float = 50.0) -> np.ndarray:
    """For returns at ``xy``: whether some return lies above the top's height (60-1500 mm over it) in
    the same 50 mm cell: a vertical surface, not a table top."""
    valid = np.flatnonzero(rays.valid)
    z = rays.origin_mm[valid, 2] + rays.range_mm[valid] * rays.direction[valid, 2] - floor[rays.scan[valid]]
    up = valid[(z > height + 60.0) & (z < height + 1500.0)]
    above = rays.origin_mm[up, :2] + rays.range_mm[up, None] * rays.direction[up, :2]
    if not len(above) or not len(xy):
        return np.zeros(len(xy), bool)
    return np.isin(_cell_keys(xy, cell_mm), _cell_keys(above, cell_mm))


def _cell_keys(xy: np.ndarray, cell_mm: float) -> np.ndarray:
    """One int64 per 2-D grid cell of each point (cells within ±2^31 of the origin: ±10^8 km at 50 mm)."""
    cells = np.floor(xy / cell_mm).astype(np.int64)
    return (cells[:, 0] << 32) + cells[:, 1]


def _flat_along_scan(rays: ScanRays, max_slope: float = 0.35) -> np.ndarray:
    """Per beam: its return and a neighbouring one (same scan) lie on a near-horizontal surface."""
    rng = np.where(np.isfinite(rays.range_mm), rays.range_mm, np.nan)
    pts = rays.origin_mm + rng[:, None] * rays.direction
    d = np.diff(pts, axis=0)
    same = np.diff(rays.scan) == 0
    with np.errstate(invalid="ignore"):
        flat = same & (np.abs(d[:, 2]) <= max_slope * np.hypot(d[:, 0], d[:, 1]))
    out = np.zeros(len(rng), bool)
    out[:-1] |= flat
    out[1:] |= flat
    return out


def _floor_per_scan(rays: ScanRays, fallback: float) -> np.ndarray:
    down = np.isfinite(rays.range_mm) & (rays.direction[:, 2] < -0.5)
    z = rays.origin_mm[down, 2] + rays.range_mm[down] * rays.direction[down, 2]
    near = np.abs(z - fallback) < 60.0
    g = rays.scan[down][near]
    cnt = np.bincount(g, minlength=rays.scan_count)
    tot = np.bincount(g, z[near], rays.scan_count)
    out = np.full(rays.scan_count, fallback)
    ok = cnt >= 15
    out[ok] = tot[ok] / cnt[ok]
    return out


def _top_height(rays: ScanRays, floor: np.ndarray, max_scans: int = 24) -> float | None:
    """Height above the floor of the most-seen horizontal surface in the table range, refined."""
    pick = np.unique(np.linspace(0, rays.scan_count - 1, min(max_scans, rays.scan_count)).round().astype(int))
    segs = horizontal_segments(scan_segments(rays, pick, min_length_mm=120.0))
    cands = []
    for s in segs:
        z = rays.origin_mm[s.beams, 2] + rays.range_mm[s.beams] * rays.direction[s.beams, 2] - floor[s.scan]
        zm = float(np.median(z))
        if MIN_HEIGHT_MM <= zm <= MAX_HEIGHT_MM:
            cands.append((zm, s.length_mm))
    if not cands:
        return None
    zs = np.array(cands)
    hist, edges = np.histogram(zs[:, 0], bins=np.arange(MIN_HEIGHT_MM, MAX_HEIGHT_MM + 20, 20.0),
                               weights=zs[:, 1])
    smooth = np.convolve(hist, np.ones(3), mode="same")
    peak = 0.5 * (edges[int(np.argmax(smooth))] + edges[int(np.argmax(smooth)) + 1])
    # every return near that height whose neighbours are there too (a run on the top, not a wall crossing)
    valid = np.isfinite(rays.range_mm)
    z = np.where(valid, rays.origin_mm[:, 2] + np.where(valid, rays.range_mm, 0) * rays.direction[:, 2], np.nan)
    z = z - floor[rays.scan]
    near = np.abs(z - peak) < 40.0
    same = np.concatenate([[False], rays.scan[1:] == rays.scan[:-1]])
    run = near.copy()
    for shift in (1, 2):
        prev = np.concatenate([np.zeros(shift, bool), near[:-shift] & same[shift:] if shift == 1 else
                               near[:-shift] & same[shift:] & same[shift - 1:-1]])
        nxt = np.concatenate([near[shift:] & same[shift:] if shift == 1 else near[shift:] & same[shift:]
                              & same[shift - 1:-1], np.zeros(shift, bool)])
        run &= prev & nxt
    if np.count_nonzero(run) < 20:
        return float(peak)
    # the height noise of a return: range noise along the beam, seen vertically
    sig_z = range_sigma_mm(rays.range_mm[run]) * np.abs(rays.direction[run, 2]) + 1.0
    zz = z[run]
    est = float(np.median(zz))
    for _ in range(3):
        w = np.where(np.abs(zz - est) < 3.0 * sig_z, 1.0 / sig_z**2, 0.0)
        if w.sum() == 0:
            break
        est = float(np.sum(w * zz) / np.sum(w))
    return est


def _largest_cluster(points: np.ndarray, cell_mm: float = 60.0) -> np.ndarray:
    """The points of the largest 8-connected group of occupied grid cells (the table, not a stray hit)."""
    lo = points.min(axis=0)
    idx = ((points - lo) / cell_mm).astype(int)
    shape = idx.max(axis=0) + 1
    grid = np.zeros((int(shape[1]), int(shape[0])), np.uint8)
    grid[idx[:, 1], idx[:, 0]] = 255
    closed = cv2.morphologyEx(grid, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    if n <= 2:
        return points
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return points[labels[idx[:, 1], idx[:, 0]] == best]
