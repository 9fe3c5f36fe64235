"""Door modeler: an opened door's size, position in its wall, hinge side and swing, and knob height.

Method (paper V-A, made precise):

1. **The wall and its opening.** Candidate walls are the room's walls seen in this session's horizontal scans
   (split-and-merge segments grouped as in :mod:`~headrig.modelers.room`, oriented like the room model when
   the session made one). Every beam of both lasers that crosses a wall's plane is classed by what it
   returned there: the wall itself, something beyond it (the ray went through an opening), or nothing in
   range. The door is the widest run along a wall of rays that went through (a closed door gives none:
   "cannot model").
2. **Its edges** (:func:`~headrig.modelers.lines.opening_edge`): a ray that enters the opening near an edge
   meets the jamb after a predictable extra range, one that crosses on the wall side stops at the wall; the
   edge is the position that explains every nearby ray of every scan, to a fraction of the beam spacing.
   The top edge is found the same way in height from the vertical/tilted laser's rays through the opening
   (they meet the lintel's soffit), and the height is measured from the floor that laser sees.
3. **Hinge and swing**: the open leaf is a segment standing off the wall at one edge of the opening, inside
   the room (swing in) or beyond the wall (swing out). A leaf that opened into the room hides the hinge-side
   wall from a wearer facing the opening; that edge is then where the leaf's visible face meets the wall,
   moved out by the leaf's thickness (``leaf_thickness_mm``, 40 mm unless measured) along the wall.
4. **Position**: with the session's room model, the wall's name (x0 | x1 | y0 | y1, see
   :class:`~headrig.modelers.common.RoomFrame`) and the offset from the wall's low-coordinate end (the room
   corner) to the opening's nearer edge. Without it, the same naming from the wall's orientation and side,
   and the offset only if this session saw the side wall at the low end; otherwise the result lists
   ``offset_mm`` under ``missing``.
5. **Knob height** from the hand that opened the door (:mod:`~headrig.modelers.hand`): found in the stereo
   images by skin colour, triangulated, and taken at the grasp (the fist's distal end moved back half a fist
   along the arm), while the hand is where a knob of this door can be.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from headrig.messages import CameraInfo, Marker, ModelResult, StereoFramePair
from headrig.modelers.base import Mesh, Modeler, ModelingContext, ModelOutput, TopView
from headrig.modelers.common import (
    RoomFrame,
    ScanCollector,
    box_mesh,
    canonical_yaw,
    line_strip,
    subsample,
    surface_height_mm,
    text_marker,
)
from headrig.modelers.hand import HandSighting, knob_from_hand, sight_hand
from headrig.modelers.lines import dominant_axis_angle, fit_line, opening_edge, range_sigma_mm, rotation_2d
from headrig.modelers.room import choose_walls, world_segments
from headrig.modelers.scans import PoseSource, PoseUnavailable, ScanRays, classify_scans, evenly, rays_for

LEAF_THICKNESS_MM = 40.0
MIN_WIDTH_MM = 450.0
MAX_WIDTH_MM = 2600.0
MAX_SCANS = 120


class _Wall:
    """A candidate wall in the room-aligned frame: axis, offset, side; world geometry."""

    def __init__(self, name: str, offset: float, yaw: float) -> None:
        self.name = name
        self.axis = 0 if name[0] == "x" else 1
        self.other = 1 - self.axis
        self.sign = 1.0 if name[1] == "1" else -1.0      # outward direction along the axis
        self.offset = offset
        self.yaw = yaw
        self.rot = rotation_2d(yaw)                      # aligned -> world

    def aligned(self, xy: np.ndarray) -> np.ndarray:
        return np.asarray(xy, float)[..., :2] @ self.rot

    def world_point(self, s: float, depth: float = 0.0) -> np.ndarray:
        """World x/y of the point ``s`` along the wall, ``depth`` into the room from its face."""
        q = np.zeros(2)
        q[self.axis] = self.offset - self.sign * depth
        q[self.other] = s
        return self.rot @ q


class DoorModeler(Modeler):
    """See the module docstring. Options: ``leaf_thickness_mm`` (40), ``max_scans`` (120), ``hand_every``
    (look for the hand in every 2nd stereo pair)."""

    mode: ClassVar[str] = "door"

    def __init__(self, context: ModelingContext | None = None) -> None:
        super().__init__(context)
        self.inputs = ScanCollector()
        self.hands: list[HandSighting] = []
        self.stereo_frames = 0
        self._no_hand_reason = ""
        self.camera_info: dict[str, CameraInfo] = {}
        self._rect: Any = None

    def feed(self, topic: str, message: Any, log_time_ns: int) -> None:
        if self.inputs.feed(message):
            return
        if isinstance(message, StereoFramePair):
            self.stereo_frames += 1
            if (self.stereo_frames - 1) % max(int(self.context.options.get("hand_every", 2)), 1):
                return     # the hand moves slowly: 15 sightings a second are plenty
            rectifier = self._rectifier(message)
            if rectifier is None:
                return
            left, right = rectifier.rectify(message.left, message.right)
            seen = sight_hand(left, right, message.encoding, rectifier, message.stamp_ns, message.left_frame_id)
            if isinstance(seen, str):
                self._no_hand_reason = seen
            else:
                self.hands.append(seen)
        elif isinstance(message, CameraInfo):
            self.camera_info[message.frame_id] = message

    def _rectifier(self, pair: StereoFramePair) -> Any:
        """The pair's rectification, made once from its cameras' CameraInfo (None until they are known)."""
        if self._rect is not None:
            return self._rect
        left = self.camera_info.get(pair.left_frame_id)
        right = self.camera_info.get(pair.right_frame_id)
        if left is None or right is None:
            self._no_hand_reason = (f"no camera_info for {pair.left_frame_id!r}/{pair.right_frame_id!r}: "
                                    "the hand cannot be triangulated")
            return None
        from headrig.errors import ModelError
        from headrig.modelers.edges import rectification_for

        try:
            right_from_left = self.context.transforms.lookup(pair.right_frame_id, pair.left_frame_id, pair.stamp_ns)
        except LookupError:
            right_from_left = None
        try:
            self._rect = rectification_for(left, right, right_from_left).rectifier
        except ModelError as exc:
            self._no_hand_reason = str(exc)
            return None
        return self._rect

    # ------------------------------------------------------------------ model

    def finish(self) -> list[ModelOutput]:
        stamp = self.inputs.last_stamp_ns
        if not self.inputs.scans:
            return [self.cannot_model("no laser scans in the door session (no LaserScan messages)", stamp)]
        poses = PoseSource(self.context.transforms, self.inputs.imu, self.inputs.mag,
                           float(self.context.options.get("declination_deg", 0.0)))
        try:
            horizontal, tilted, _ = classify_scans(self.inputs.scans, poses)
        except PoseUnavailable as exc:
            return [self.cannot_model(f"the scans cannot be placed in the world: {exc}", stamp)]
        limit = int(self.context.options.get("max_scans", MAX_SCANS))
        h_rays = rays_for(evenly(horizontal, limit), poses) if len(horizontal) >= 2 else None
        if h_rays is not None and h_rays.pose_source != "transforms":
            return [self.cannot_model("the head's world position is unknown (only the IMU's orientation): the "
                                      "door needs odometry (replay with visual odometry, --vo on, or a "
                                      "simulated log with --poses-from-ground-truth)", stamp)]
        if h_rays is None:
            return [self.cannot_model(
                f"{len(horizontal)} horizontal laser scans; the door needs the horizontal laser facing the "
                "opened door", stamp)]
        t_rays = rays_for(evenly(tilted, limit), poses) if tilted else None
        room = self.context.models.get("room")
        room_frame = RoomFrame.from_model(room.model) if room is not None and room.ok else None
        return [self._model(h_rays, t_rays, room_frame, stamp)]

    def _model(self, h: ScanRays, t: ScanRays | None, room: RoomFrame | None, stamp: int) -> ModelOutput:
        segs = world_segments(h, np.unique(np.linspace(0, h.scan_count - 1, min(14, h.scan_count))
                                           .round().astype(int)))
        if not segs:
            return self.cannot_model("no wall segments in the horizontal scans", stamp)
        if room is not None:
            yaw = math.radians(room.yaw_deg)
        else:
            yaw = dominant_axis_angle(np.array([math.atan2(s.normal[1], s.normal[0]) for s in segs]),
                                      np.array([s.length for s in segs]))
            yaw = math.radians(canonical_yaw(yaw))
        # a wall, not an open leaf (≤ 1 m) standing off it
        offsets = choose_walls(segs, yaw, min_coverage_mm=1100.0)
        if not offsets:
            return self.cannot_model("no wall found in front of the wearer", stamp)
        walls = {name: _Wall(name, off, yaw) for name, off in offsets.items()}
        rays = _RaySet(h, t)
        found = _open_door(rays, walls)
        if found is None:
            return self.cannot_model(
                "no opening in the walls seen: open the door and face the opening (a closed door is part of "
                "the wall to the lasers)", stamp, walls_seen=sorted(walls))
        wall, coarse_lo, coarse_hi, when = found
        return self._measure(rays.subset(when), wall, walls, coarse_lo, coarse_hi, room, h, t, stamp)

    def _measure(self, rays: _RaySet, wall: _Wall, walls: dict[str, _Wall], coarse_lo: float, coarse_hi: float,
                 room: RoomFrame | None, h: ScanRays, t: ScanRays | None, stamp: int) -> ModelOutput:
        notes: list[str] = []
        missing: list[str] = []
        floor_z, floor_support = surface_height_mm(t, 0.0, 400.0)
        if floor_support < 20:
            floor_z = 0.0
            notes.append("floor not seen by the vertical laser: heights are from the world origin's floor")
        rays.measure_floor(floor_z)
        # the lintel first (the side edges use the rays below it); the wall plane per scan, twice: the
        # second time with the wall above the opening known
        z_top = None
        for _ in range(2):
            cross = rays.crossings(wall, rays.wall_offsets(wall, (coarse_lo, coarse_hi), z_top))
            top = _lintel(cross, coarse_lo, coarse_hi)
            z_top = -top.position if top is not None and top.measured else None
        z_max = (z_top - 120.0) if z_top is not None else 1850.0
        band = (cross["z"] > 250.0) & (cross["z"] < z_max) & (cross["r"] > -3.0 * cross["sigma"])
        # the side edges, and each horizontal scan's shift along the wall (its pose error there), in turns
        s_raw = cross["s"]
        shift = np.zeros(rays.n_scans)
        for _ in range(3):
            cross["s"] = s_raw - shift[cross["scan"]]
            low = opening_edge(cross["s"][band], cross["r"][band], -cross["d_along"][band],
                               cross["sigma"][band], coarse_lo, depth_rate=cross["d_axis"][band])
            high = opening_edge(-cross["s"][band], cross["r"][band], cross["d_along"][band],
                                cross["sigma"][band], -coarse_hi, depth_rate=cross["d_axis"][band])
            if low is None or high is None:
                break
            coarse_lo, coarse_hi = low.position, -high.position
            shift = _scan_shifts(cross, band, s_raw, low if low.measured else None,
                                 high if high.measured else None, rays.n_scans)
        edge_lo = low.position if low is not None and low.measured else None
        edge_hi = -high.position if high is not None and high.measured else None
        leaf = _leaf(h, wall, coarse_lo, coarse_hi, np.unique(cross["scan"][cross["horizontal"]]), shift)
        hinge = swing = None
        thickness = float(self.context.options.get("leaf_thickness_mm", LEAF_THICKNESS_MM))
        edge_method = {"low": "jamb", "high": "jamb"}
        if leaf is not None:
            hinge, swing = leaf["hinge"], leaf["swing"]
            if swing == "in":
                # the leaf stands in the room at the hinge edge and hides the wall beyond it: that edge is
                # where the leaf's visible face meets the wall, moved out by the leaf's thickness
                leaf_shift = thickness / max(math.sin(math.radians(leaf["angle_deg"])), 0.3)
                # (the jamb behind it is hidden too: rays near it end on the leaf, so the leaf decides)
                if hinge == "low":
                    edge_lo = leaf["s_wall"] - leaf_shift
                    edge_method["low"] = "leaf"
                if hinge == "high":
                    edge_hi = leaf["s_wall"] + leaf_shift
                    edge_method["high"] = "leaf"
        if edge_lo is None or edge_hi is None:
            side = "low" if edge_lo is None else "high"
            return self.cannot_model(f"the opening's {side}-coordinate edge was not seen clearly enough",
                                     stamp, wall_side=wall.name, coarse_width_mm=round(coarse_hi - coarse_lo, 1))
        width = edge_hi - edge_lo
        if not MIN_WIDTH_MM <= width <= MAX_WIDTH_MM:
            return self.cannot_model(f"the opening found is {width:.0f} mm wide, not a door", stamp)
        width_method = f"scans aligned along the wall ({int(np.count_nonzero(shift))} scans)"
        model: dict[str, Any] = {"mode": "door", "width_mm": round(width, 1)}
        if z_top is not None:
            model["height_mm"] = round(z_top, 1)
        else:
            model["height_mm"] = None
            missing.append("height_mm")
            notes.append("the opening's top edge was not seen by the vertical/tilted laser: face the opening")
        knob = self._knob(wall, edge_lo, edge_hi, hinge, floor_z)
        model["knob_height_mm"] = None if knob is None else round(knob["height_mm"], 1)
        if knob is None:
            missing.append("knob_height_mm")
            notes.append(self._knob_reason)
        else:
            model["knob"] = knob
            if hinge is None and knob.get("hinge") is not None:
                hinge = knob["hinge"]
        # naming and position
        for other in walls.values():
            if other.axis != wall.axis:
                other.offset = _refine_side_wall(rays, other, shift)
        name, offset, offset_source = self._position(wall, walls, edge_lo, edge_hi, room)
        model["wall"] = name
        model["offset_mm"] = None if offset is None else round(offset, 1)
        if offset is None:
            missing.append("offset_mm")
            notes.append("the distance to the side wall needs the room modeled in this session (or the side "
                         "wall at the wall's low end in view)")
        model["hinge"] = hinge
        model["swing"] = swing
        if hinge is None:
            missing.append("hinge")
        if leaf is not None:
            model["open_deg"] = round(leaf["angle_deg"], 1)
        lo_w, hi_w = wall.world_point(edge_lo), wall.world_point(edge_hi)
        model["opening_mm"] = [[round(float(v), 1) for v in lo_w], [round(float(v), 1) for v in hi_w]]
        model["edges"] = edge_method
        model["width_method"] = width_method
        model["offset_source"] = offset_source
        model["floor_z_mm"] = round(floor_z, 1)
        model["pose_source"] = h.pose_source
        if missing:
            model["missing"] = missing
        if notes:
            model["notes"] = notes
        result = ModelResult(stamp, self.mode, True, model)
        return self._output(result, wall, edge_lo, edge_hi, floor_z, None if z_top is None else z_top + floor_z, h)

    _knob_reason = "no stereo images of the hand opening the door"

    def _knob(self, wall: _Wall, edge_lo: float, edge_hi: float, hinge: str | None,
              floor_z: float) -> dict[str, Any] | None:
        if not self.stereo_frames:
            self._knob_reason = "no stereo images in the door session: the knob height needs the hand"
            return None
        if not self.hands:
            self._knob_reason = ("no hand found in the stereo images (skin-coloured region seen by both "
                                 f"cameras): {self._no_hand_reason}")
            return None
        lo_w, hi_w = wall.world_point(edge_lo), wall.world_point(edge_hi)
        inward = -wall.sign * (wall.rot @ np.eye(2)[wall.axis])
        found = knob_from_hand(self.hands, self.context.transforms, lo_w, hi_w, inward,
                               hinge, floor_z)
        if isinstance(found, str):
            self._knob_reason = found
            return None
        return found

    def _position(self, wall: _Wall, walls: dict[str, _Wall], edge_lo: float, edge_hi: float,
                  room: RoomFrame | None) -> tuple[str, float | None, str]:
        if room is not None:
            # the room frame's axes are the aligned frame's; its wall nearest this one names it
            lo_room = room.to_room(wall.world_point(edge_lo))
            hi_room = room.to_room(wall.world_point(edge_hi))
            mid = 0.5 * (lo_room + hi_room)
            w, d = room.size_mm
            dist = {"x0": abs(mid[0]), "x1": abs(mid[0] - w), "y0": abs(mid[1]), "y1": abs(mid[1] - d)}
            name = min(dist, key=lambda k: dist[k])
            along = 1 if name[0] == "x" else 0
            offset = float(min(lo_room[along], hi_room[along]))
            perp = "y0" if name[0] == "x" else "x0"
            if perp in walls:
                # the side wall seen in this session too: measure from it directly (no odometry drift)
                return name, float(edge_lo - walls[perp].offset), "side wall seen"
            return name, offset, "room model"
        perp = "y0" if wall.name[0] == "x" else "x0"
        if perp in walls:
            return wall.name, float(edge_lo - walls[perp].offset), "side wall seen"
        return wall.name, None, "none"

    def _output(self, result: ModelResult, wall: _Wall, edge_lo: float, edge_hi: float, floor_z: float,
                z_top: float | None, h: ScanRays) -> ModelOutput:
        top = z_top if z_top is not None else floor_z + 2000.0
        lo_w, hi_w = wall.world_point(edge_lo), wall.world_point(edge_hi)
        lo_o, hi_o = wall.world_point(edge_lo, -120.0), wall.world_point(edge_hi, -120.0)
        outline = np.array([lo_w, hi_w, hi_o, lo_o])
        verts, faces = box_mesh(outline, floor_z, top)
        frame = np.array([[*lo_w, floor_z], [*lo_w, top], [*hi_w, top], [*hi_w, floor_z]])
        m = result.model
        label = f"door {m['width_mm']:.0f} x {m['height_mm'] or 0:.0f} mm"
        markers: list[Marker] = [line_strip("door", 0, frame, (1.0, 0.5, 0.1, 1.0)),
                                 text_marker("door", 1, np.array([*(0.5 * (lo_w + hi_w)), top + 100]), label)]
        if m.get("knob_height_mm") is not None:
            k = m["knob"]["position_mm"]
            markers.append(Marker("door", 2, "sphere", position_m=(k[0] / 1000, k[1] / 1000, k[2] / 1000),
                                  scale_m=(0.06, 0.06, 0.06), color_rgba=(1.0, 0.9, 0.1, 1.0)))
        view = TopView(label + (f", wall {m['wall']}" if m.get("wall") else ""), subsample(h.points_mm()[:, :2]),
                       (outline,), ((float(lo_w[0]), float(lo_w[1]), "door"),))
        return ModelOutput(result, tuple(markers), (Mesh("door", verts, faces),), view)


# --------------------------------------------------------------------------- rays against a wall plane


class _RaySet:
    """Both lasers' rays, for crossing tests against candidate walls."""

    def __init__(self, h: ScanRays, t: ScanRays | None) -> None:
        parts = [h] + ([t] if t is not None else [])
        self.origin = np.concatenate([p.origin_mm for p in parts])
        self.direction = np.concatenate([p.direction for p in parts])
        self.range = np.concatenate([p.range_mm for p in parts])
        self.range_max = np.concatenate([p.range_max_mm[p.scan] for p in parts])
        self.horizontal = np.concatenate([np.full(len(p.range_mm), i == 0) for i, p in enumerate(parts)])
        self.stamp = np.concatenate([p.scan_stamps_ns[p.scan] for p in parts])
        offs = np.cumsum([0] + [p.scan_count for p in parts[:-1]])
        self.scan = np.concatenate([p.scan + o for p, o in zip(parts, offs)])
        self.n_scans = int(sum(p.scan_count for p in parts))
        self.sigma = range_sigma_mm(np.where(np.isfinite(self.range), self.range, 0.0))
        self.floor_z = np.zeros(self.n_scans)           # per scan, set by measure_floor

    def subset(self, mask: np.ndarray) -> _RaySet:
        out = object.__new__(_RaySet)
        for name in ("origin", "direction", "range", "range_max", "horizontal", "stamp", "sigma", "scan"):
            setattr(out, name, getattr(self, name)[mask])
        out.n_scans, out.floor_z = self.n_scans, self.floor_z.copy()
        return out

    def measure_floor(self, fallback: float) -> None:
        """Each scan's own floor height (steep downward beams), so heights do not carry the pose's z error."""
        down = np.isfinite(self.range) & (self.direction[:, 2] < -0.5)
        z = self.origin[down, 2] + self.range[down] * self.direction[down, 2]
        near = np.abs(z - fallback) < 60.0
        g = self.scan[down][near]
        cnt = np.bincount(g, minlength=self.n_scans)
        med = np.full(self.n_scans, fallback)
        total = np.bincount(g, z[near], self.n_scans)
        ok = cnt >= 15
        med[ok] = total[ok] / cnt[ok]
        self.floor_z = med

    def wall_offsets(self, wall: _Wall, exclude: tuple[float, float], z_top: float | None) -> np.ndarray:
        """Each scan's own estimate of the wall plane's offset, from its returns on the wall beside and above
        the opening: removes the scan's pose error across the wall. Scans with too few such returns get the
        estimate from all scans together."""
        c = self.crossings(wall)
        beside = (c["s"] < exclude[0] - 100.0) | (c["s"] > exclude[1] + 100.0)
        above = c["z"] > (z_top + 60.0 if z_top is not None else 2600.0)
        hit = (np.abs(c["r"]) < np.maximum(3.0 * c["sigma"], 40.0)) & (beside | above)
        g = c["scan"][hit]
        # the hit point's coordinate across the wall = offset + (range - crossing range) * rate
        q = wall.offset + wall.sign * c["r"][hit] * c["d_axis"][hit]
        sig = c["sigma"][hit]
        w = 1.0 / sig**2
        common = wall.offset
        offsets = np.full(self.n_scans, common)
        for _ in range(3):
            if w.sum() > 0:
                common = float(np.sum(w * q) / np.sum(w))
            sw = np.bincount(g, w, self.n_scans)
            est = np.bincount(g, w * q, self.n_scans) / np.where(sw > 0, sw, 1.0)
            cnt = np.bincount(g, (w > 0).astype(float), self.n_scans)
            offsets = np.where(cnt >= 8, est, common)
            w = np.where(np.abs((q - offsets[g]) / sig) < 3.0, 1.0, 0.0) / sig**2
        return offsets

    def crossings(self, wall: _Wall, scan_offsets: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Every ray that reaches the wall's plane from inside: where (s along, z above the scan's floor) and
        what it returned. ``scan_offsets``: the plane's offset per scan (default: the wall's)."""
        # the axis across the wall first (per wall direction, kept), the rest only for rays reaching the plane
        key = (wall.axis, wall.sign, float(wall.yaw))
        cached = getattr(self, "_toward", {}).get(key)
        if cached is None:
            across = wall.rot[:, wall.axis]
            d_axis_all = (self.direction[:, :2] @ across) * wall.sign   # > 0: moving outward, toward the wall
            # a measurement (a return or +inf, nothing in range), not NaN
            toward = np.flatnonzero((d_axis_all > 0.05) & ~np.isnan(self.range) & ~np.isneginf(self.range))
            cached = (toward, self.origin[toward, :2] @ across, d_axis_all[toward])
            if not hasattr(self, "_toward"):
                self._toward: dict[tuple[int, float, float], tuple[np.ndarray, ...]] = {}
            self._toward[key] = cached
        toward, o_axis, d_axis = cached
        plane = wall.offset if scan_offsets is None else scan_offsets[self.scan[toward]]
        t = (plane - o_axis) / (d_axis * wall.sign)
        rng = self.range
        ok = (t > 0) & (t < self.range_max[toward])
        idx = toward[ok]
        t, d_axis = t[ok], d_axis[ok]
        along = wall.rot[:, wall.other]
        origin, direction, scan = self.origin[idx], self.direction[idx], self.scan[idx]
        d_along = direction[:, :2] @ along
        s = origin[:, :2] @ along + t * d_along
        z = origin[:, 2] + t * direction[:, 2] - self.floor_z[scan]
        r = rng[idx] - t            # +inf stays +inf
        return {"s": s, "z": z, "r": r, "sigma": np.maximum(self.sigma[idx], 10.0), "d_along": d_along,
                "d_z": direction[:, 2], "d_axis": d_axis, "horizontal": self.horizontal[idx], "t": t,
                "stamp": self.stamp[idx], "scan": scan, "index": idx}


def _gaps(c: dict[str, np.ndarray], bin_mm: float = 20.0) -> list[tuple[float, float, float]]:
    """Runs along the wall where rays went through it: (s_lo, s_hi, number of rays through)."""
    height = (c["z"] > 250.0) & (c["z"] < 1850.0)
    keep = height & (c["r"] > -3.0 * c["sigma"])
    s, r, sig = c["s"][keep], c["r"][keep], c["sigma"][keep]
    if len(s) < 10:
        return []
    blocked_s = c["s"][height & (c["r"] <= -3.0 * c["sigma"])]     # something in front of the wall there
    through = (r > 3.0 * sig) | ~np.isfinite(r)
    hit = ~through
    lo, hi = float(s.min()), float(s.max())
    nb = max(int((hi - lo) / bin_mm) + 1, 1)
    idx = np.clip(((s - lo) / bin_mm).astype(int), 0, nb - 1)
    n_through = np.bincount(idx, through.astype(float), nb)
    n_hit = np.bincount(idx, hit.astype(float), nb)
    open_bin = (n_through > 0) & (n_hit <= 0.25 * (n_hit + n_through))
    wall_bin = n_hit > 0.25 * (n_hit + n_through)
    gaps = []
    i = 0
    while i < nb:
        if not open_bin[i]:
            i += 1
            continue
        j, last_open = i, i
        while j + 1 < nb and not wall_bin[j + 1]:
            j += 1
            if open_bin[j]:
                last_open = j
            elif j - last_open > 3:
                break
        a, b = lo + i * bin_mm, lo + (last_open + 1) * bin_mm
        # an opening is closed on both sides: by wall, or by something standing in front of it (the leaf)
        left = wall_bin[max(0, i - 4):i].any() or bool(np.any((blocked_s > a - 100.0) & (blocked_s < a + 40.0)))
        right = wall_bin[last_open + 1:last_open + 5].any() or bool(
            np.any((blocked_s > b - 40.0) & (blocked_s < b + 100.0)))
        if MIN_WIDTH_MM - 100 <= b - a <= MAX_WIDTH_MM and left and right:
            gaps.append((a, b, float(n_through[i:last_open + 1].sum())))
        i = last_open + 1
    return gaps


def _open_door(rays: _RaySet, walls: dict[str, _Wall], window_ns: int = 1_000_000_000
               ) -> tuple[_Wall, float, float, np.ndarray] | None:
    """The wall with the opened door, the opening's coarse extent, and which rays saw it open.

    The door is not open all the time (the wearer opens it, and may close it again): openings are looked
    for in 1 s windows; the reference is the last window that shows one, and the windows before it that
    show the same opening with its edges within 30 mm (the leaf at rest, not swinging) contribute their
    rays.
    """
    t0, t1 = int(rays.stamp.min()), int(rays.stamp.max())
    starts = np.arange(t0, max(t1 - window_ns, t0) + 1, window_ns // 2)   # full, half-overlapping windows
    per_window: list[tuple[int, _Wall, float, float, float]] = []
    crossings = {name: rays.crossings(w) for name, w in walls.items()}
    # each wall's crossings in time order (what _gaps reads), so that a window is a slice
    by_time = {}
    for name, c in crossings.items():
        by_stamp = np.argsort(c["stamp"], kind="stable")
        by_time[name] = {k: c[k][by_stamp] for k in ("stamp", "s", "z", "r", "sigma")}
    for ws in starts:
        for name, c in by_time.items():
            a_i, b_i = np.searchsorted(c["stamp"], [ws, ws + window_ns], "left")
            if b_i - a_i < 20:
                continue
            sub = {k: v[a_i:b_i] for k, v in c.items()}
            for a, b, n in _gaps(sub):
                per_window.append((int(ws), walls[name], a, b, n))
    if not per_window:
        return None
    # the reference: the last window that shows an opening, on the wall where it shows the most
    last = max(g[0] for g in per_window)
    ref = max((g for g in per_window if g[0] == last), key=lambda g: g[4])
    # then back in time while the same opening is seen with its edges in place (the leaf at rest)
    same = [ref]
    by_start: dict[int, list[tuple[int, _Wall, float, float, float]]] = {}
    for g in per_window:
        if g[1] is ref[1]:
            by_start.setdefault(g[0], []).append(g)
    c_ref = crossings[ref[1].name]
    # the rays that can tell an edge (at door height, not stopped in front of the wall), by time
    usable = np.flatnonzero((c_ref["z"] > 250.0) & (c_ref["z"] < 1850.0) & (c_ref["r"] > -3.0 * c_ref["sigma"]))
    usable = usable[np.argsort(c_ref["stamp"][usable], kind="stable")]
    usable_stamp = c_ref["stamp"][usable]
    order = sorted(by_start, reverse=True)
    matched: dict[int, tuple[int, _Wall, float, float, float]] = {}
    for start in order:
        match = [g for g in by_start[start] if abs(g[2] - ref[2]) < 30.0 and abs(g[3] - ref[3]) < 30.0]
        if match:
            matched[start] = match[0]
    window_edges: dict[int, tuple[float | None, float | None]] = {}

    def edges_of(start: int) -> tuple[float | None, float | None]:
        """A matched window's edges, measured when first needed (the walk back below stops early)."""
        if start not in window_edges:
            a_i, b_i = np.searchsorted(usable_stamp, [start, start + window_ns], "left")
            window_edges[start] = _window_edges(c_ref, np.sort(usable[a_i:b_i]), ref[2], ref[3])
        return window_edges[start]

    # the reference state: the median of the latest three windows' edges (one odd window cannot set it)
    latest = [edges_of(start) for start in order if start in matched][:3]
    seed: list[tuple[float | None, float | None]] = [
        (_median_or_none([e[0] for e in latest]), _median_or_none([e[1] for e in latest]))]
    accepted: list[tuple[float | None, float | None]] = []
    same = []
    misses = 0
    for start in order:
        if start in matched:
            edges = edges_of(start)
            if _consistent(edges, accepted or seed):
                accepted.append(edges)
                same.append(matched[start])
                misses = 0
                continue
        misses += 1
        if misses >= 2 and same:
            break
    if not same:
        same = [ref]
    when = np.zeros(len(rays.stamp), bool)
    for g in same:
        when |= (rays.stamp >= g[0]) & (rays.stamp < g[0] + window_ns)
    lo = float(np.median([g[2] for g in same]))
    hi = float(np.median([g[3] for g in same]))
    return ref[1], lo, hi, when


def _refine_side_wall(rays: _RaySet, side: _Wall, shift: np.ndarray) -> float:
    """A wall perpendicular to the door's, located precisely from its returns (Tukey-weighted), each scan's
    return corrected by that scan's shift along the door's wall (the same pose error)."""
    ok = np.isfinite(rays.range) & rays.horizontal
    pts = rays.origin[ok, :2] + rays.range[ok, None] * rays.direction[ok, :2]
    q = side.aligned(pts)[:, side.axis] - shift[rays.scan[ok]]
    sig = rays.sigma[ok]
    near = np.abs(q - side.offset) < 150.0
    if np.count_nonzero(near) < 20:
        return side.offset
    q, sig = q[near], sig[near]
    est = float(np.median(q))
    for _ in range(4):
        u = (q - est) / (4.0 * sig)
        w = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0) / sig**2
        if w.sum() <= 0:
            break
        est = float(np.sum(w * q) / np.sum(w))
    return est


def _median_or_none(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def _consistent(edges: tuple[float | None, float | None], accepted: list[tuple[float | None, float | None]]
                ) -> bool:
    """Whether a window's edges match those accepted so far (the leaf at rest): the width within 6 mm of
    their median when both edges are jambs, else the one measured edge within 8 mm."""
    if not accepted:
        return edges[0] is not None or edges[1] is not None
    widths = [b - a for a, b in accepted if a is not None and b is not None]
    if widths and edges[0] is not None and edges[1] is not None:
        return abs((edges[1] - edges[0]) - float(np.median(widths))) <= 6.0
    for i in (0, 1):
        vals = [v for v in (e[i] for e in accepted) if v is not None]
        edge = edges[i]
        if vals and edge is not None:
            return abs(edge - float(np.median(vals))) <= 8.0
    return False


def _window_edges(c: dict[str, np.ndarray], band: np.ndarray, lo: float, hi: float
                  ) -> tuple[float | None, float | None]:
    """Both side edges from one window's usable rays (indices into ``c``: at door height, not stopped in
    front of the wall), None where not measured, near the coarse ones."""
    out: list[float | None] = []
    for sign, coarse in ((1.0, lo), (-1.0, hi)):
        e = opening_edge(sign * c["s"][band], c["r"][band], -sign * c["d_along"][band], c["sigma"][band],
                         sign * coarse, search=60.0, step=1.0, depth_rate=c["d_axis"][band])
        out.append(sign * e.position if e is not None and e.measured and e.high - e.low < 20.0 else None)
    return out[0], out[1]


def _lintel(cross: dict[str, np.ndarray], lo: float, hi: float):
    """The opening's top edge (world z) from rays crossing the wall plane inside the opening."""
    inside = (cross["s"] > lo + 60.0) & (cross["s"] < hi - 60.0) & (cross["r"] > -3.0 * cross["sigma"])
    inside &= cross["z"] > 1500.0
    if np.count_nonzero(inside) < 4:
        return None
    z, r, sig = cross["z"][inside], cross["r"][inside], cross["sigma"][inside]
    hits = z[np.abs(r) < 3.0 * sig]
    passes = z[(r > 3.0 * sig) | ~np.isfinite(r)]
    if len(hits) == 0 or len(passes) == 0:
        return None
    above = hits[hits > np.median(passes)]
    coarse = float(above.min()) if len(above) else float(np.max(passes))
    return opening_edge(-z, r, cross["d_z"][inside], sig, -coarse, search=250.0,
                        depth_rate=cross["d_axis"][inside])


def _leaf(h: ScanRays, wall: _Wall, lo: float, hi: float, scans: np.ndarray,
          shift: np.ndarray | None = None) -> dict[str, Any] | None:
    """The open leaf: a segment off the wall at one edge of the opening, in the given (stable) scans.

    Returns the hinge side, the swing, where the leaf's visible face meets the wall (all scans, and per
    scan) and the leaf's angle to the wall.
    """
    segs = world_segments(h, scans)
    cands = []
    along_w = wall.rot @ np.eye(2)[wall.other]
    for seg in segs:
        d = seg.p1 - seg.p0
        d /= max(float(np.linalg.norm(d)), 1e-9)
        angle = math.degrees(math.acos(min(1.0, abs(float(d @ along_w)))))
        if angle < 25.0 or seg.length < 250.0:
            continue
        q0, q1 = wall.aligned(seg.p0), wall.aligned(seg.p1)
        depth0 = -wall.sign * (q0[wall.axis] - wall.offset)
        depth1 = -wall.sign * (q1[wall.axis] - wall.offset)
        near_q, near_depth, far_depth = (q0, depth0, depth1) if abs(depth0) < abs(depth1) else (q1, depth1, depth0)
        if abs(near_depth) > 250.0:
            continue
        s_end = float(near_q[wall.other])
        if min(abs(s_end - lo), abs(s_end - hi)) > 200.0:
            continue
        side = "low" if abs(s_end - lo) < abs(s_end - hi) else "high"
        cands.append((side, "in" if far_depth > 0 else "out", seg))
    if not cands:
        return None
    votes: dict[tuple[str, str], float] = {}
    for side, sw, seg in cands:
        votes[(side, sw)] = votes.get((side, sw), 0.0) + seg.length
    hinge, swing = max(votes, key=lambda k: votes[k])
    chosen = [c[2] for c in cands if (c[0], c[1]) == (hinge, swing)]

    def meet(p0: np.ndarray, p1: np.ndarray) -> tuple[float, float] | None:
        q0, q1 = wall.aligned(p0), wall.aligned(p1)
        dq = q1 - q0
        if abs(dq[wall.axis]) < 1e-6:
            return None
        tt = (wall.offset - q0[wall.axis]) / dq[wall.axis]
        ang = math.degrees(math.atan2(abs(dq[wall.axis]), abs(dq[wall.other])))
        return float(q0[wall.other] + tt * dq[wall.other]), ang

    # each scan's leaf met with the wall, corrected by the scan's shift along the wall; their mean
    per_scan: dict[int, float] = {}
    angles = []
    for seg in chosen:
        m = meet(seg.p0, seg.p1)
        if m is not None and seg.length > 300.0:
            per_scan[seg.scan] = m[0] - (0.0 if shift is None else float(shift[seg.scan]))
            angles.append(m[1])
    if not per_scan:
        pts = np.vstack([np.linspace(c.p0, c.p1, 20) for c in chosen])
        fit = fit_line(pts)
        whole = meet(fit.centroid, fit.centroid + fit.direction)
        if whole is None:
            return None
        return {"hinge": hinge, "swing": swing, "s_wall": whole[0], "angle_deg": whole[1], "per_scan": {}}
    vals = np.array(list(per_scan.values()))
    med = float(np.median(vals))
    keep = np.abs(vals - med) < 30.0
    return {"hinge": hinge, "swing": swing, "s_wall": float(np.mean(vals[keep])),
            "angle_deg": float(np.median(angles)), "per_scan": per_scan}


def _scan_shifts(cross: dict[str, np.ndarray], band: np.ndarray, s_raw: np.ndarray, low: Any, high: Any,
                 n_scans: int, search: float = 30.0, step: float = 0.5) -> np.ndarray:
    """Each scan's shift along the wall that best fits its rays to the current edges (0 if it saw none).

    A scan's heading or position error moves all its crossings along the wall alike; aligning every scan to
    the common edges before pooling them removes that error from the width (the shifts are centred, so the
    opening's position keeps the scans' average).
    """
    from headrig.modelers.lines import _grouped_edge_costs

    taus = np.arange(-search, search + step / 2, step)
    shift = np.zeros(n_scans)
    sel = np.flatnonzero(band)
    scans = cross["scan"][sel]
    # every scan's cost curve over the shifts at once: one group per scan
    total = np.zeros((n_scans, len(taus)))
    used = np.zeros(n_scans)
    for edge, sign in ((low, 1.0), (high, -1.0)):
        if edge is None:
            continue
        near = np.abs(sign * s_raw[sel] - edge.position) < search + 40.0
        enough = np.bincount(scans[near], minlength=n_scans) >= 3
        mm = sel[near & enough[scans]]
        # the scan's rays shifted by tau against the fixed edge = the edge moved by sign*tau
        total += _grouped_edge_costs(sign * s_raw[mm], cross["r"][mm], -sign * cross["d_along"][mm],
                                     cross["sigma"][mm], np.maximum(cross["d_axis"][mm], 1e-3),
                                     edge.position + sign * taus, edge.thickness, cross["scan"][mm], n_scans)
        used += enough
    seen = np.flatnonzero(used > 0)
    if len(seen):
        t = total[seen]
        flat = t <= t.min(axis=1, keepdims=True) + 0.5
        shift[seen] = (flat * taus).sum(axis=1) / flat.sum(axis=1)
        shift[seen] -= np.average(shift[seen], weights=used[seen])
    return shift


def _widths_per_scan(cross: dict[str, np.ndarray], band: np.ndarray, lo: float, hi: float,
                     method: dict[str, str], leaf: dict[str, Any] | None, thickness: float) -> np.ndarray:
    """The opening's width measured within each horizontal scan that saw both edges."""
    sel = band & cross["horizontal"]
    out = []
    shift = 0.0
    if leaf is not None:
        shift = thickness / max(math.sin(math.radians(leaf["angle_deg"])), 0.3)
    scans = cross["scan"][sel]
    for k in np.unique(scans):
        m = np.flatnonzero(sel)[scans == k]
        s_, r_, sg = cross["s"][m], cross["r"][m], cross["sigma"][m]
        ends = []
        for side, sign, coarse in (("low", 1.0, lo), ("high", -1.0, hi)):
            if method[side] == "leaf":
                if leaf is None or k not in leaf["per_scan"]:
                    break
                ends.append(leaf["per_scan"][k] - sign * shift)
                continue
            e = opening_edge(sign * s_, r_, -sign * cross["d_along"][m], sg, sign * coarse, search=40.0,
                             step=0.5, depth_rate=cross["d_axis"][m])
            if e is None or e.wall_hits < 2 or e.opening_rays < 2 or e.high - e.low > 25.0:
                break
            ends.append(sign * e.position)
        if len(ends) == 2:
            out.append(ends[1] - ends[0])
    return np.array(out)
