"""Pieces the laser modelers share: collecting inputs, horizontal segments of tilted scans, room frames,
markers and meshes."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from headrig.messages import ImuSample, LaserScan, MagneticField, Marker
from headrig.modelers.lines import range_sigma_mm, rotation_2d, split_and_merge_scans
from headrig.modelers.scans import ScanRays, scan_plane_points

WALL_NAMES = ("x0", "x1", "y0", "y1")


class ScanCollector:
    """Keeps what a laser modeler needs from the stream: scans, IMU samples and field, last stamp."""

    def __init__(self) -> None:
        self.scans: list[LaserScan] = []
        self.imu: list[ImuSample] = []
        self.mag: list[MagneticField] = []
        self.last_stamp_ns = 0

    def feed(self, message: Any) -> bool:
        stamp = getattr(message, "stamp_ns", 0)
        if isinstance(stamp, int) and stamp > self.last_stamp_ns:
            self.last_stamp_ns = stamp
        if isinstance(message, LaserScan):
            self.scans.append(message)
            return True
        if isinstance(message, ImuSample):
            self.imu.append(message)
            return True
        if isinstance(message, MagneticField):
            self.mag.append(message)
            return True
        return False


@dataclass(frozen=True, slots=True)
class Segment3D:
    """A segment of a (vertical or tilted) scan in the world: end points and the indices of its beams."""

    scan: int
    p0: np.ndarray
    p1: np.ndarray
    beams: np.ndarray        # flat indices into the ScanRays arrays (inliers of the fit, in scan order)
    rms_mm: float

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    @property
    def direction(self) -> np.ndarray:
        d = self.p1 - self.p0
        return d / max(float(np.linalg.norm(d)), 1e-9)

    @property
    def mid(self) -> np.ndarray:
        return 0.5 * (self.p0 + self.p1)


def scan_segments(rays: ScanRays, scans: Sequence[int] | None = None, min_length_mm: float = 100.0,
                  min_points: int = 5) -> list[Segment3D]:
    """Split-and-merge segments of each scan (found in its own plane), fitted again in the world.

    The 3-D line through a segment's inliers (those within 3 sigma of its plane fit) is their principal
    axis; the end points are the first and last inlier projected onto it.
    """
    out: list[Segment3D] = []
    slices = rays.scan_slices()
    wanted = range(len(slices)) if scans is None else scans
    inputs, kept = [], []
    for s in wanted:
        sl = slices[s]
        valid = np.flatnonzero(np.isfinite(rays.range_mm[sl])) + sl.start
        if len(valid) < min_points:
            continue
        pts2 = scan_plane_points(rays, sl)
        rng = rays.range_mm[valid]
        sig = range_sigma_mm(rng)
        inputs.append((pts2, rng, rays.angle_rad[valid], sig))
        kept.append((s, valid))
    found = split_and_merge_scans(inputs, min_points=min_points, min_length_mm=min_length_mm)
    # the inliers of every segment (within 3 sigma of its in-plane line), then all 3-D fits at once
    beams: list[np.ndarray] = []
    seg_of: list[np.ndarray] = []
    meta: list[int] = []
    for (pts2, _rng, _ang, sig), (s, valid), segs in zip(inputs, kept, found):
        for seg in segs:
            part = slice(seg.start, seg.stop)
            inl = np.flatnonzero(np.abs(seg.fit.distances(pts2[part])) < 3.0 * sig[part])
            if len(inl) < min_points:
                continue
            beams.append(valid[seg.start + inl])
            seg_of.append(np.full(len(inl), len(meta)))
            meta.append(s)
    if not meta:
        return out
    flat = np.concatenate(beams)
    which = np.concatenate(seg_of)
    n_segs = len(meta)
    pw = rays.origin_mm[flat] + rays.range_mm[flat, None] * rays.direction[flat]
    counts = np.bincount(which, minlength=n_segs).astype(float)
    centre = np.stack([np.bincount(which, pw[:, k], n_segs) for k in range(3)], axis=1) / counts[:, None]
    d = pw - centre[which]
    # the principal axis of each segment's points: the top eigenvector of its scatter matrix
    scatter = np.zeros((n_segs, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            scatter[:, i, j] = scatter[:, j, i] = np.bincount(which, d[:, i] * d[:, j], n_segs)
    axis = np.linalg.eigh(scatter)[1][:, :, 2]
    along = np.einsum("ij,ij->i", d, axis[which])
    resid2 = np.einsum("ij,ij->i", d, d) - along**2
    rms = np.sqrt(np.maximum(np.bincount(which, resid2, n_segs) / counts, 0.0))
    starts = np.concatenate([[0], np.cumsum(counts.astype(int))[:-1]])
    ends = starts + counts.astype(int) - 1
    p0 = centre + along[starts, None] * axis
    p1 = centre + along[ends, None] * axis
    for i, s in enumerate(meta):
        out.append(Segment3D(s, p0[i], p1[i], beams[i], float(rms[i])))
    return out


def horizontal_segments(segments: Sequence[Segment3D], max_slope_deg: float = 4.0) -> list[Segment3D]:
    """Segments parallel to the floor (|dz| / length ≤ tan(max_slope))."""
    lim = math.tan(math.radians(max_slope_deg))
    return [s for s in segments if abs(s.p1[2] - s.p0[2]) <= lim * max(s.length_mm, 1e-9)]


def surface_height_mm(rays: ScanRays | None, near_mm: float, search_mm: float, steep: float = 0.5,
                      upward: bool = False) -> tuple[float, int]:
    """Height (world z) of a horizontal surface hit by steep beams, near ``near_mm`` (± ``search_mm``).

    Steep beams (|direction z| ≥ ``steep``, pointing down, or up with ``upward``) of the vertical/tilted laser
    mostly end on the floor (or ceiling); the surface is the strongest 10 mm histogram peak in the window,
    refined by the median of the returns within ±40 mm of it. Returns (z, support); (nan, 0) if none.
    """
    if rays is None:
        return math.nan, 0
    dz = rays.direction[:, 2]
    m = rays.valid & ((dz >= steep) if upward else (dz <= -steep))
    z = rays.origin_mm[m, 2] + rays.range_mm[m] * dz[m]
    z = z[np.abs(z - near_mm) <= search_mm]
    if len(z) < 10:
        return math.nan, 0
    hist, edges = np.histogram(z, bins=max(int(2 * search_mm / 10), 1), range=(near_mm - search_mm,
                                                                             near_mm + search_mm))
    smooth = np.convolve(hist, np.ones(3), mode="same")
    peak = 0.5 * (edges[int(np.argmax(smooth))] + edges[int(np.argmax(smooth)) + 1])
    near = z[np.abs(z - peak) < 40.0]
    return float(np.median(near)), len(near)


# --------------------------------------------------------------------------- the room frame


@dataclass(frozen=True, slots=True)
class RoomFrame:
    """A room rectangle in the world: yaw of its x axis (deg, in (-45, 45]), size, centre (mm).

    Room coordinates ``u`` (x ∈ [0, W], y ∈ [0, D], as in the scene files) relate to world ``p`` by
    ``p = centre + R(yaw) (u - size/2)``. Wall names: ``x0`` the wall at room x = 0 (the room's min-x side
    once its yaw is removed), ``x1`` at x = W, ``y0`` at y = 0, ``y1`` at y = D.
    """

    yaw_deg: float
    size_mm: tuple[float, float]
    center_mm: tuple[float, float]

    @staticmethod
    def from_model(model: Mapping[str, Any]) -> RoomFrame:
        size = model["size_mm"]
        return RoomFrame(float(model["yaw_deg"]), (float(size[0]), float(size[1])),
                         (float(model["center_mm"][0]), float(model["center_mm"][1])))

    @property
    def rotation(self) -> np.ndarray:
        return rotation_2d(math.radians(self.yaw_deg))

    def to_room(self, world_xy: np.ndarray) -> np.ndarray:
        p = np.asarray(world_xy, float)[..., :2] - np.asarray(self.center_mm)
        return p @ self.rotation + np.asarray(self.size_mm) / 2

    def to_world(self, room_xy: np.ndarray) -> np.ndarray:
        u = np.asarray(room_xy, float) - np.asarray(self.size_mm) / 2
        return u @ self.rotation.T + np.asarray(self.center_mm)

    def corners_world(self) -> np.ndarray:
        w, d = self.size_mm
        return self.to_world(np.array([[0, 0], [w, 0], [w, d], [0, d]], float))

    def wall_line(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(start point, unit along (increasing room coordinate), unit inward normal, length) in the world."""
        w, d = self.size_mm
        starts = {"x0": (0.0, 0.0), "x1": (w, 0.0), "y0": (0.0, 0.0), "y1": (0.0, d)}
        along = {"x0": (0.0, 1.0), "x1": (0.0, 1.0), "y0": (1.0, 0.0), "y1": (1.0, 0.0)}
        inward = {"x0": (1.0, 0.0), "x1": (-1.0, 0.0), "y0": (0.0, 1.0), "y1": (0.0, -1.0)}
        r = self.rotation
        start = self.to_world(np.array(starts[name]))
        length = d if name[0] == "x" else w
        return start, r @ np.array(along[name]), r @ np.array(inward[name]), length


def canonical_yaw(angle_rad: float) -> float:
    """A rectangle's orientation folded into (-45°, 45°] (degrees)."""
    deg = math.degrees(angle_rad)
    deg = (deg + 45.0) % 90.0 - 45.0
    if deg <= -45.0:
        deg += 90.0
    return deg


# --------------------------------------------------------------------------- markers and meshes


def line_strip(namespace: str, marker_id: int, points_mm: np.ndarray, color: tuple[float, float, float, float],
               width_m: float = 0.03) -> Marker:
    pts = tuple((float(p[0]) / 1000, float(p[1]) / 1000, float(p[2]) / 1000) for p in points_mm)
    return Marker(namespace, marker_id, "line_strip", scale_m=(width_m, 0.0, 0.0), color_rgba=color, points_m=pts)


def text_marker(namespace: str, marker_id: int, position_mm: np.ndarray, text: str) -> Marker:
    p = tuple(float(v) / 1000 for v in position_mm)
    return Marker(namespace, marker_id, "text", position_m=(p[0], p[1], p[2]), scale_m=(0.0, 0.0, 0.15),
                  color_rgba=(1.0, 1.0, 1.0, 1.0), text=text)


def box_mesh(corners_xy: np.ndarray, z0: float, z1: float, inward: bool = False
             ) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a prism over a convex 4-corner outline (counter-clockwise), z0..z1."""
    c = np.asarray(corners_xy, float)
    verts = np.vstack([np.column_stack([c, np.full(4, z0)]), np.column_stack([c, np.full(4, z1)])])
    faces = []
    for i in range(4):
        j = (i + 1) % 4
        faces += [(i, j, 4 + j), (i, 4 + j, 4 + i)]
    faces += [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7)]
    f = np.array(faces, dtype=np.int64)
    if inward:
        f = f[:, ::-1]
    return verts, f


def rect_outline(center: np.ndarray, size: tuple[float, float], yaw_deg: float) -> np.ndarray:
    a, b = size
    r = rotation_2d(math.radians(yaw_deg))
    local = np.array([[-a / 2, -b / 2], [a / 2, -b / 2], [a / 2, b / 2], [-a / 2, b / 2]])
    return local @ r.T + np.asarray(center, float)


def subsample(points: np.ndarray, limit: int = 20000, seed: int = 0) -> np.ndarray:
    if len(points) <= limit:
        return points
    idx = np.random.default_rng(seed).choice(len(points), limit, replace=False)
    return points[np.sort(idx)]
