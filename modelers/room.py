"""Room modeler: the room as the rectangle of its four walls, from horizontal scans while the wearer turns.

Method (paper V-A, made robust):

1. Every horizontal-laser beam is placed in the world with its own pose (levelled by the IMU's gravity,
   oriented by the magnetic azimuth: the ``world ← laser`` pose at the beam's time; ``modelers.scans``).
2. Walls are line segments (split-and-merge + robust TLS, ``modelers.lines``) of a spread of scans. The
   room's orientation is the dominant segment direction modulo 90°; segments within 6° of either axis are
   wall candidates, grouped by offset on each of the four sides.
3. On each side the wall is the group with the most coverage, unless one farther out is also long and close
   enough to be the wall behind tall furniture (shelves hide wall parts at head height); a line seen
   through a door (a corridor wall) lies beyond the side walls' ends and is rejected.
4. Each wall's offset is refined from every beam of every scan near it (Tukey-weighted, noise-scaled),
   per scan. The room size on an axis is the mean over the scans that saw **both** opposite walls at once of
   the difference of their offsets in that scan ("walls seen simultaneously can be registered"): this is
   independent of the wearer's position, so an odometry error does not enter. When no scan saw both
   (a room larger than twice the laser's 5.6 m), the walls are registered through the world poses.
5. The ceiling height comes from the vertical laser when it saw the floor and the ceiling.

The result (world frame, mm): ``size_mm`` [extent along the room's x axis, along y], ``yaw_deg`` of the room's
x axis from world x in (-45°, 45°], ``center_mm``, ``corners_mm``, per-wall details, and how the size was
obtained. Room coordinates and wall names: see :class:`~headrig.modelers.common.RoomFrame`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from headrig.messages import Marker, ModelResult
from headrig.modelers.base import Mesh, Modeler, ModelingContext, ModelOutput, TopView
from headrig.modelers.common import (
    WALL_NAMES,
    RoomFrame,
    ScanCollector,
    box_mesh,
    canonical_yaw,
    line_strip,
    subsample,
    surface_height_mm,
    text_marker,
)
from headrig.modelers.lines import dominant_axis_angle, range_sigma_mm, rotation_2d, split_and_merge_scans
from headrig.modelers.scans import PoseSource, PoseUnavailable, ScanRays, classify_scans, evenly, rays_for

#: most scans used to find the walls, and to refine them (spread evenly over the session)
DETECTION_SCANS = 10
MAX_SCANS = 60
AXIS_TOLERANCE_DEG = 6.0
GROUP_GAP_MM = 250.0
MAX_FURNITURE_DEPTH_MM = 1000.0


def _interval_union_length(intervals: list[tuple[float, float]]) -> float:
    if not intervals:
        return 0.0
    iv = sorted(intervals)
    total, (a, b) = 0.0, iv[0]
    for lo, hi in iv[1:]:
        if lo > b:
            total += b - a
            a, b = lo, hi
        else:
            b = max(b, hi)
    return total + b - a


@dataclass(frozen=True, slots=True)
class WallSegment:
    """A horizontal-scan segment in world x/y with the laser position it was seen from."""

    normal: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    origin: np.ndarray
    scan: int

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    @property
    def mid(self) -> np.ndarray:
        return 0.5 * (self.p0 + self.p1)


@dataclass
class _Group:
    offset: float
    coverage: float
    lo: float
    hi: float


class RoomModeler(Modeler):
    """See the module docstring. Option ``detection_scans``: scans used to find the walls (16)."""

    mode: ClassVar[str] = "room"

    def __init__(self, context: ModelingContext | None = None) -> None:
        super().__init__(context)
        self.inputs = ScanCollector()

    def feed(self, topic: str, message: Any, log_time_ns: int) -> None:
        self.inputs.feed(message)

    def finish(self) -> list[ModelOutput]:
        stamp = self.inputs.last_stamp_ns
        if not self.inputs.scans:
            return [self.cannot_model("no laser scans in the room session (no LaserScan messages)", stamp)]
        poses = PoseSource(self.context.transforms, self.inputs.imu, self.inputs.mag,
                           float(self.context.options.get("declination_deg", 0.0)))
        try:
            horizontal, tilted, _ = classify_scans(self.inputs.scans, poses)
        except PoseUnavailable as exc:
            return [self.cannot_model(f"the scans cannot be levelled and oriented: {exc}", stamp)]
        limit = int(self.context.options.get("max_scans", MAX_SCANS))
        rays = rays_for(evenly(horizontal, limit), poses) if len(horizontal) >= 3 else None
        if rays is None:
            return [self.cannot_model(
                f"{len(horizontal)} horizontal laser scans; the room needs the horizontal laser while the "
                "wearer turns to face each wall", stamp)]
        return [self._model(rays, rays_for(evenly(tilted, 8), poses) if tilted else None, stamp)]

    def _model(self, rays: ScanRays, tilted: ScanRays | None, stamp: int) -> ModelOutput:
        n_detect = int(self.context.options.get("detection_scans", DETECTION_SCANS))
        pick = np.unique(np.linspace(0, rays.scan_count - 1, min(n_detect, rays.scan_count)).round().astype(int))
        segments = world_segments(rays, pick)
        if len(segments) < 2:
            return self.cannot_model("fewer than two wall segments in the horizontal scans", stamp,
                                     scans=rays.scan_count)
        angles = np.array([math.atan2(s.normal[1], s.normal[0]) for s in segments])
        yaw = dominant_axis_angle(angles, np.array([s.length for s in segments]))
        walls = choose_walls(segments, yaw)
        missing = [w for w in WALL_NAMES if w not in walls]
        if missing:
            return self.cannot_model(
                f"walls {', '.join(missing)} (in the room's own axes) were never seen: the wearer must face "
                f"every wall, and walls beyond the laser's {rays.range_max_mm.max():.0f} mm are out of range",
                stamp, walls_seen=sorted(walls), scans=rays.scan_count)
        refined = refine_rectangle(rays, yaw, walls)
        if refined is None:
            return self.cannot_model("the wall candidates found no support in the scans", stamp)
        return self._output(rays, tilted, refined, stamp)

    def _output(self, rays: ScanRays, tilted: ScanRays | None, r: dict[str, Any], stamp: int) -> ModelOutput:
        yaw = r["yaw"]
        x0, x1, y0, y1 = (r["offset"][w] for w in WALL_NAMES)
        centre = rotation_2d(yaw) @ np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        yaw_deg = canonical_yaw(yaw)
        turned = round((math.degrees(yaw) - yaw_deg) / 90.0) % 4
        size, std, method = r["size"], r["std"], r["method"]
        if turned % 2 == 1:   # the canonical frame is the aligned one turned by ±90°: swap axes
            size, std, method = size[::-1], std[::-1], method[::-1]
        frame = RoomFrame(yaw_deg, (float(size[0]), float(size[1])), (float(centre[0]), float(centre[1])))
        height = room_height(tilted)
        corners = frame.corners_world()
        model: dict[str, Any] = {
            "mode": "room",
            "size_mm": [round(frame.size_mm[0], 1), round(frame.size_mm[1], 1)],
            "yaw_deg": round(yaw_deg, 3),
            "center_mm": [round(frame.center_mm[0], 1), round(frame.center_mm[1], 1)],
            "corners_mm": [[round(float(c[0]), 1), round(float(c[1]), 1)] for c in corners],
            "size_method": list(method),
            "size_std_mm": [round(float(v), 2) for v in std],
            "scans": rays.scan_count,
            "pose_source": rays.pose_source,
            "walls": {_rename_wall(k, turned): v for k, v in sorted(r["walls"].items())},
        }
        z_floor, z_top = 0.0, 2500.0
        if height is not None and rays.pose_source != "transforms":
            height = None      # the laser's height is unknown without a world position
            model["notes"] = ["levelled and oriented by the IMU alone (no odometry): no room height; yaw "
                              "from the magnetic azimuth (option declination_deg for true north)"]
        if height is not None:
            z_floor, z_top = height
            model["height_mm"] = round(z_top - z_floor, 1)
            model["floor_z_mm"] = round(z_floor, 1)
        result = ModelResult(stamp, self.mode, True, model)
        verts, faces = box_mesh(corners, z_floor, z_top, inward=True)
        ring = np.vstack([corners, corners[:1]])
        markers: list[Marker] = [
            line_strip("room", 0, np.column_stack([ring, np.full(5, z_floor)]), (0.2, 0.6, 1.0, 1.0)),
            line_strip("room", 1, np.column_stack([ring, np.full(5, z_top)]), (0.2, 0.6, 1.0, 0.6)),
            text_marker("room", 2, np.array([centre[0], centre[1], z_top]),
                        f"room {frame.size_mm[0]:.0f} x {frame.size_mm[1]:.0f} mm"),
        ]
        labels = []
        for name in WALL_NAMES:
            start, along, inward, length = frame.wall_line(name)
            mid = start + along * length / 2 + inward * 300
            labels.append((float(mid[0]), float(mid[1]), name))
        view = TopView(f"room {frame.size_mm[0]:.0f} x {frame.size_mm[1]:.0f} mm, yaw {yaw_deg:.1f} deg",
                       subsample(rays.points_mm()[:, :2]), (corners,), tuple(labels))
        return ModelOutput(result, tuple(markers), (Mesh("room", verts, faces),), view)


def _rename_wall(name: str, turned: int) -> str:
    """The name of a wall of the aligned frame in the canonical frame, turned by ``turned`` × 90°."""
    outward = {"x0": (-1, 0), "x1": (1, 0), "y0": (0, -1), "y1": (0, 1)}
    n = outward[name]
    for _ in range(turned % 4):
        n = (n[1], -n[0])      # a frame turned +90° sees the vector (x, y) as (y, -x)
    return next(k for k, v in outward.items() if v == n)


def world_segments(rays: ScanRays, scans: np.ndarray) -> list[WallSegment]:
    """Split-and-merge segments of the given horizontal scans, in world x/y."""
    out: list[WallSegment] = []
    slices = rays.scan_slices()
    inputs, origins, used = [], [], []
    for s in scans:
        sl = slices[int(s)]
        valid = np.flatnonzero(np.isfinite(rays.range_mm[sl])) + sl.start
        if len(valid) < 10:
            continue
        rng = rays.range_mm[valid]
        pts = (rays.origin_mm[valid] + rng[:, None] * rays.direction[valid])[:, :2]
        origin = rays.start_origin_mm[int(s), :2]
        inputs.append((pts - origin, rng, rays.angle_rad[valid], range_sigma_mm(rng)))
        origins.append(origin)
        used.append(int(s))
    found = split_and_merge_scans(inputs, min_length_mm=300.0, min_points=8, robust=False)
    for segs, origin, s in zip(found, origins, used):
        for seg in segs:
            out.append(WallSegment(seg.fit.normal, seg.p0 + origin, seg.p1 + origin, origin, s))
    return out


def choose_walls(segments: list[WallSegment], yaw: float, min_coverage_mm: float = 300.0) -> dict[str, float]:
    """The offset (in the frame rotated by ``-yaw``) of each of the four walls that was seen.

    Per side, segments are grouped by offset. The wall is the group with the most coverage along the wall,
    or a group farther out (by at most a furniture depth, 1 m) that is long too (≥ 300 mm and a quarter of
    the best) and does not lie beyond the perpendicular walls' ends: the wall behind tall furniture, not a
    corridor wall seen through a door. A side whose best group covers less than ``min_coverage_mm`` has no
    wall.
    """
    rot = rotation_2d(-yaw)
    cos_tol = math.cos(math.radians(AXIS_TOLERANCE_DEG))
    per_side: dict[str, list[tuple[float, float, float, float]]] = {w: [] for w in WALL_NAMES}
    for seg in segments:
        n = rot @ seg.normal
        mid, org = rot @ seg.mid, rot @ seg.origin
        ends = np.stack([rot @ seg.p0, rot @ seg.p1])
        for axis in (0, 1):
            if abs(n[axis]) < cos_tol:
                continue
            name = ("x" if axis == 0 else "y") + ("1" if mid[axis] > org[axis] else "0")
            other = 1 - axis
            per_side[name].append((float(mid[axis]), float(ends[:, other].min()), float(ends[:, other].max()),
                                   seg.length))
    groups: dict[str, list[_Group]] = {}
    for name, cands in per_side.items():
        cands.sort()
        out: list[_Group] = []
        current: list[tuple[float, float, float, float]] = []
        for c in [*cands, (math.inf, 0.0, 0.0, 0.0)]:
            if current and c[0] - current[-1][0] > GROUP_GAP_MM:
                weights = np.array([x[3] for x in current])
                out.append(_Group(float(np.average([x[0] for x in current], weights=weights)),
                                  _interval_union_length([(x[1], x[2]) for x in current]),
                                  min(x[1] for x in current), max(x[2] for x in current)))
                current = []
            current.append(c)
        groups[name] = out
    best = {name: max(gs, key=lambda g: g.coverage) for name, gs in groups.items()
            if gs and max(g.coverage for g in gs) >= min_coverage_mm}
    chosen: dict[str, float] = {}
    for name, b in best.items():
        sign = 1.0 if name[1] == "1" else -1.0
        reach = [best[p] for p in (("y0", "y1") if name[0] == "x" else ("x0", "x1")) if p in best]
        pick = b
        for g in groups[name]:
            outward = sign * (g.offset - b.offset)
            if outward <= 0 or outward > MAX_FURNITURE_DEPTH_MM:
                continue
            if g.coverage < max(300.0, 0.25 * b.coverage):
                continue
            if reach and sign * g.offset > max(r.hi if sign > 0 else -r.lo for r in reach) + 400.0:
                continue
            if sign * (g.offset - pick.offset) > 0:
                pick = g
        chosen[name] = pick.offset
    return chosen


def _tukey(u: np.ndarray) -> np.ndarray:
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def refine_rectangle(rays: ScanRays, yaw: float, walls: dict[str, float], iterations: int = 2
                     ) -> dict[str, Any] | None:
    """Refine yaw and wall offsets from every beam; the size from walls seen in the same scan."""
    valid = np.flatnonzero(rays.valid)
    pts_w = (rays.origin_mm[valid] + rays.range_mm[valid, None] * rays.direction[valid])[:, :2]
    org_w = rays.origin_mm[valid, :2]
    sigma = range_sigma_mm(rays.range_mm[valid])
    scan = rays.scan[valid]
    n_scans = rays.scan_count
    offsets = dict(walls)
    result: dict[str, Any] = {}
    # Each wall's candidates are looked for among the beams near it under the yaw and offsets the subset
    # was taken with (a margin wider than any move since): the same beams as testing all, at a fraction
    # of the cost. The subset is taken again if the yaw or an offset moved too far.
    reach = float(max(np.abs(pts_w).max(initial=0.0), np.abs(org_w).max(initial=0.0))) * math.sqrt(2.0)
    margin = 200.0
    near: dict[str, np.ndarray] = {}
    near_pose: tuple[float, dict[str, float]] | None = None
    widest = np.maximum(4.0 * sigma, 150.0)
    for it in range(iterations + 1):
        rot = rotation_2d(-yaw)
        if near_pose is None or (reach * abs(yaw - near_pose[0])
                                 + max(abs(offsets[w] - near_pose[1][w]) for w in WALL_NAMES)) > margin / 2:
            q_all, o_all = pts_w @ rot.T, org_w @ rot.T
            for name in WALL_NAMES:
                axis = 0 if name[0] == "x" else 1
                other = 1 - axis
                sign = 1.0 if name[1] == "1" else -1.0
                perp = ("y0", "y1") if axis == 0 else ("x0", "x1")
                c = offsets[name]
                near[name] = np.flatnonzero(
                    (np.abs(q_all[:, axis] - c) < widest + margin) & (q_all[:, other] > offsets[perp[0]] - margin)
                    & (q_all[:, other] < offsets[perp[1]] + margin) & (sign * (c - o_all[:, axis]) > 300.0 - margin))
            near_pose = (yaw, dict(offsets))
        per_wall: dict[str, dict[str, np.ndarray]] = {}
        slopes: list[tuple[float, float]] = []
        # the two walls of an axis together (they depend on the other axis's offsets only): one group per
        # (wall, scan), so each bincount below sums exactly what the wall's own would
        for pair in (("x0", "x1"), ("y0", "y1")):
            axis = 0 if pair[0][0] == "x" else 1
            other = 1 - axis
            perp = ("y0", "y1") if axis == 0 else ("x0", "x1")
            lo, hi = offsets[perp[0]] + 150.0, offsets[perp[1]] - 150.0
            parts = []
            for name in pair:
                sign = 1.0 if name[1] == "1" else -1.0
                c = offsets[name]
                sub = near[name]
                q = pts_w[sub] @ rot.T
                o = org_w[sub] @ rot.T
                band = np.maximum(4.0 * sigma[sub], 150.0 if it == 0 else 80.0)
                cand = ((np.abs(q[:, axis] - c) < band) & (q[:, other] > lo) & (q[:, other] < hi)
                        & (sign * (c - o[:, axis]) > 300.0))
                idx = sub[cand]
                if len(idx) < 10:
                    return None
                parts.append((idx, q[cand]))
            k_of = np.concatenate([np.full(len(idx), k) for k, (idx, _q) in enumerate(parts)])
            idx = np.concatenate([p[0] for p in parts])
            g = k_of * n_scans + scan[idx]
            n_groups = 2 * n_scans
            x = np.concatenate([p[1][:, axis] for p in parts])
            y = np.concatenate([p[1][:, other] for p in parts])
            sig_i = sigma[idx]
            s2 = sig_i ** 2
            scale = 4.0 * sig_i
            # per-scan offset, Tukey-reweighted around that scan's own estimate (pose errors differ by scan)
            m = np.repeat([offsets[pair[0]], offsets[pair[1]]], n_scans)
            w = 1.0 / s2
            for _ in range(4):
                sw = np.bincount(g, w, n_groups)
                m_new = np.bincount(g, w * x, n_groups) / np.where(sw > 0, sw, 1)
                m = np.where(sw > 0, m_new, m)
                w = _tukey((x - m[g]) / scale) / s2
            sw = np.bincount(g, w, n_groups)
            count = np.bincount(g, (w > 0).astype(float), n_groups)
            ybar = np.bincount(g, w * y, n_groups) / np.where(sw > 0, sw, 1)
            dy = y - ybar[g]
            sxy = np.bincount(g, w * dy * (x - m[g]), n_groups)
            syy = np.bincount(g, w * dy * dy, n_groups)
            span = np.zeros(n_groups)
            inl = w > 0
            if inl.any():
                ymax = np.full(n_groups, -np.inf)
                ymin = np.full(n_groups, np.inf)
                np.maximum.at(ymax, g[inl], y[inl])
                np.minimum.at(ymin, g[inl], y[inl])
                span = np.where(np.isfinite(ymax), ymax - ymin, 0.0)
            for k, name in enumerate(pair):
                mine = slice(k * n_scans, (k + 1) * n_scans)
                good = (count[mine] >= 12) & (span[mine] >= 300.0)
                if not good.any():
                    return None
                # slope of the wall within each scan -> yaw correction (x = c + k y for an x wall)
                sxy_k, syy_k = sxy[mine], syy[mine]
                kk = sxy_k[good] / np.where(syy_k[good] > 0, syy_k[good], np.inf)
                kw = syy_k[good] / np.mean(s2[k_of == k])
                corr = -kk if axis == 0 else kk
                slopes += list(zip(corr, kw))
                sw_k = sw[mine]
                var = 1.0 / np.where(sw_k > 0, sw_k, np.inf)
                m_k = m[mine]
                per_wall[name] = {"m": m_k, "var": var, "good": good, "count": count[mine]}
                offsets[name] = float(np.average(m_k[good], weights=1.0 / var[good]))
        if it < iterations and slopes:
            corr_arr = np.array(slopes)
            med = np.median(corr_arr[:, 0])
            keep = np.abs(corr_arr[:, 0] - med) < 0.02
            if keep.any():
                yaw += float(np.average(np.arctan(corr_arr[keep, 0]), weights=corr_arr[keep, 1]))
        result = {"per_wall": per_wall}
    size, std, method = [], [], []
    for a0, a1 in (("x0", "x1"), ("y0", "y1")):
        w0, w1 = per_wall[a0], per_wall[a1]
        both = w0["good"] & w1["good"]
        if np.count_nonzero(both) >= 3:
            d = w1["m"][both] - w0["m"][both]
            v = w1["var"][both] + w0["var"][both]
            med = np.median(d)
            mad = 1.4826 * np.median(np.abs(d - med))
            keep = np.abs(d - med) <= max(3.0 * mad, 3.0 * math.sqrt(float(np.median(v))), 5.0)
            wts = 1.0 / (v[keep] + mad**2 / 4 + 1.0)
            val = float(np.average(d[keep], weights=wts))
            spread = float(np.std(d[keep])) / math.sqrt(max(int(np.count_nonzero(keep)) - 1, 1))
            size.append(val)
            std.append(spread)
            method.append(f"simultaneous ({int(np.count_nonzero(keep))} scans)")
        else:
            size.append(offsets[a1] - offsets[a0])
            sd = [float(np.std(w["m"][w["good"]])) / math.sqrt(max(int(np.count_nonzero(w["good"])), 1))
                  for w in (w0, w1)]
            std.append(float(math.hypot(*sd)))
            method.append("registered by pose")
    walls_info = {name: {"offset_mm": round(offsets[name], 1),
                         "scans": int(np.count_nonzero(per_wall[name]["good"])),
                         "points": int(per_wall[name]["count"][per_wall[name]["good"]].sum())}
                  for name in WALL_NAMES}
    result.update({"yaw": yaw, "offset": offsets, "size": size, "std": std, "method": method,
                   "walls": walls_info})
    return result


def room_height(tilted: ScanRays | None) -> tuple[float, float] | None:
    """(floor z, ceiling z) from the vertical/tilted laser's steep beams, if it saw both."""
    if tilted is None:
        return None
    floor, n_floor = surface_height_mm(tilted, 0.0, 400.0)
    laser_z = float(np.median(tilted.origin_mm[:, 2]))
    ceiling, n_ceiling = surface_height_mm(tilted, laser_z + 1800.0, 1600.0, upward=True)
    if n_floor < 20 or n_ceiling < 20:
        return None
    return floor, ceiling
