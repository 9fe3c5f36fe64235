"""World-frame point clouds: stereo and laser points placed by the pose at their own time, voxelised.

Every point is transformed into ``world`` by the rig's pose *at the point's own stamp*, interpolated
(slerp + linear) between the odometry poses around it: a laser sweep takes 100 ms, during which a walking
head moves 10-15 cm and may turn 10-20°, so one pose per scan would smear walls. Laser beams are timed
``stamp_ns + i · time_increment_s``; a stereo cloud is one instant.

Points wait (up to ``max_wait_ns`` of stream time) until the odometry covers their time: poses are
interpolated, never extrapolated. Points outside the known poses after that are dropped and counted.

The map keeps one voxel grid per *source* (``"stereo"``, ``"laser_horizontal"``, ...): each voxel holds
the centroid of its points, their count and the first/last time it was seen, so a modeler can ask for
"the laser points seen since the mode switch, inside this box".

Modeler API (arrays, metres, world frame)::

    world = WorldMap(voxel_m=0.02)
    world.handle(message)            # feed TransformBatch (/tf, /tf_static), Odometry, LaserScan, PointCloud
    world.points(sources=("laser_horizontal", "laser_vertical"), since_ns=t_mode, bounds=(lo, hi))  # N×3
    world.cloud(stamp_ns)            # the same as a PointCloud message (frame "world")

or the stateless pieces: :func:`voxel_downsample`, :func:`transform_points_at`, :func:`scan_points_world`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from headrig.fusion.transforms import TransformBuffer
from headrig.messages import LaserScan, Odometry, PointCloud, PoseStamped, TransformBatch

__all__ = [
    "MapStats",
    "WorldMap",
    "scan_points_world",
    "transform_points_at",
    "voxel_downsample",
]

#: the largest gap between interpolation knots when a batch spans a time interval (laser sweeps)
KNOT_SPACING_NS = 10_000_000


# --------------------------------------------------------------------------- stateless helpers


def _voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One int64 per voxel (21 bits per axis, offset so negative coordinates work: ±20 km at 2 cm)."""
    idx = np.floor(points / voxel_m).astype(np.int64) + (1 << 20)
    if np.any(idx < 0) or np.any(idx >= (1 << 21)):
        raise ValueError(f"points beyond ±{(1 << 20) * voxel_m:.0f} m cannot be voxelised at {voxel_m} m")
    return (idx[:, 0] << 42) | (idx[:, 1] << 21) | idx[:, 2]


def voxel_downsample(points_m: np.ndarray, voxel_m: float,
                     colors_rgb: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Centroid of the points (and mean colour) in each occupied ``voxel_m`` cube."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if voxel_m <= 0:
        raise ValueError(f"voxel size must be > 0, found {voxel_m}")
    finite = np.all(np.isfinite(pts), axis=1)
    pts = pts[finite]
    if len(pts) == 0:
        return np.zeros((0, 3)), (np.zeros((0, 3), np.uint8) if colors_rgb is not None else None)
    keys = _voxel_keys(pts, voxel_m)
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inverse, pts)
    out = sums / counts[:, None]
    if colors_rgb is None:
        return out, None
    cols = np.asarray(colors_rgb, dtype=np.float64).reshape(-1, 3)[finite]
    csum = np.zeros((len(uniq), 3))
    np.add.at(csum, inverse, cols)
    return out, np.clip(np.round(csum / counts[:, None]), 0, 255).astype(np.uint8)


def transform_points_at(buffer: TransformBuffer, target_frame: str, source_frame: str, points_m: np.ndarray,
                        stamps_ns: np.ndarray | int) -> np.ndarray:
    """Points (N×3, ``source_frame``) → ``target_frame``, each by the transform at its own stamp.

    A batch spanning an interval is served by looking the transform up at knots at most
    :data:`KNOT_SPACING_NS` apart and interpolating between them, which reproduces the buffer's own
    interpolation to within the knot spacing. Raises ``LookupError`` when a stamp is outside the buffer.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    stamps = np.broadcast_to(np.asarray(stamps_ns, dtype=np.int64), (len(pts),))
    if len(pts) == 0:
        return pts.copy()
    t0, t1 = int(stamps.min()), int(stamps.max())
    if t1 - t0 == 0:
        return buffer.lookup(target_frame, source_frame, t0).apply(pts)
    n_knots = max(2, math.ceil((t1 - t0) / KNOT_SPACING_NS) + 1)
    knots = np.linspace(t0, t1, n_knots).round().astype(np.int64)
    poses = [buffer.lookup(target_frame, source_frame, int(k)) for k in knots]
    rot = Rotation.from_matrix(np.stack([p.rotation for p in poses]))
    trans = np.stack([p.translation for p in poses])
    times = (knots - t0).astype(np.float64)
    rel = (stamps - t0).astype(np.float64)
    r = Slerp(times, rot)(rel)
    t = np.column_stack([np.interp(rel, times, trans[:, k]) for k in range(3)])
    return r.apply(pts) + t


def scan_points_world(buffer: TransformBuffer, scan: LaserScan, world_frame: str = "world"
                      ) -> tuple[np.ndarray, np.ndarray]:
    """A laser scan's valid returns in ``world_frame`` (N×3 m), each beam at its own time; also the
    beams' stamps (ns)."""
    mask = scan.valid_mask()
    index = np.flatnonzero(mask)
    pts2 = scan.points_mm() * 1e-3
    pts = np.column_stack([pts2, np.zeros(len(pts2))])
    stamps = scan.stamp_ns + np.round(index * scan.time_increment_s * 1e9).astype(np.int64)
    return transform_points_at(buffer, world_frame, scan.frame_id, pts, stamps), stamps


# --------------------------------------------------------------------------- the accumulating map


@dataclass
class _VoxelGrid:
    voxel_m: float
    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sums: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    counts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    first_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    last_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    _pending: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    _pending_n: int = 0

    def add(self, points: np.ndarray, stamps: np.ndarray) -> None:
        self._pending.append((points, stamps))
        self._pending_n += len(points)
        if self._pending_n > 200_000:
            self.consolidate()

    def consolidate(self) -> None:
        if not self._pending:
            return
        pts = np.concatenate([p for p, _ in self._pending])
        st = np.concatenate([s for _, s in self._pending])
        self._pending.clear()
        self._pending_n = 0
        keys = np.concatenate([self.keys, _voxel_keys(pts, self.voxel_m)])
        sums = np.concatenate([self.sums, pts])
        counts = np.concatenate([self.counts, np.ones(len(pts), np.int64)])
        first = np.concatenate([self.first_ns, st])
        last = np.concatenate([self.last_ns, st])
        uniq, inverse = np.unique(keys, return_inverse=True)
        n = len(uniq)
        self.sums = np.zeros((n, 3))
        np.add.at(self.sums, inverse, sums)
        self.counts = np.bincount(inverse, weights=counts, minlength=n).astype(np.int64)
        self.first_ns = np.full(n, np.iinfo(np.int64).max)
        np.minimum.at(self.first_ns, inverse, first)
        self.last_ns = np.full(n, np.iinfo(np.int64).min)
        np.maximum.at(self.last_ns, inverse, last)
        self.keys = uniq

    def __len__(self) -> int:
        self.consolidate()
        return len(self.keys)


@dataclass
class MapStats:
    points_added: dict[str, int] = field(default_factory=dict)
    dropped_no_pose: dict[str, int] = field(default_factory=dict)
    scans: int = 0
    clouds: int = 0


class WorldMap:
    """Points of every source, placed in ``world`` by the pose at their own stamps, in voxel grids.

    ``voxel_m``: grid size (the centroid of each voxel is kept); ``max_range_m``: returns further than this
    from their sensor are ignored (far laser returns are the noisiest and least useful for modelling);
    ``max_wait_ns``: how long points wait for the odometry to reach their time; ``buffer``: share a
    :class:`TransformBuffer` (e.g. the modeling session's), else one is built from the messages handled.
    """

    def __init__(self, voxel_m: float = 0.02, world_frame: str = "world", max_range_m: float = 6.0,
                 max_wait_ns: int = 1_000_000_000, buffer: TransformBuffer | None = None) -> None:
        if voxel_m <= 0:
            raise ValueError(f"voxel size must be > 0, found {voxel_m}")
        self.voxel_m = voxel_m
        self.world_frame = world_frame
        self.max_range_m = max_range_m
        self.max_wait_ns = max_wait_ns
        # interpolate only: a point newer than the last pose waits rather than take a held pose
        self.buffer = buffer if buffer is not None else TransformBuffer(extrapolation_ns=0)
        self._grids: dict[str, _VoxelGrid] = {}
        self._pending: deque[tuple[int, Any, str]] = deque()
        self.stats = MapStats()
        self._latest_pose_ns: int | None = None
        self._latest_input_ns = 0

    # ------------------------------------------------------------------ input

    def handle(self, message: Any, source: str | None = None) -> None:
        """Route a message: transforms and odometry update the poses; scans and clouds add points."""
        if isinstance(message, (TransformBatch, Odometry)):
            self.add_transform(message)
        elif isinstance(message, PoseStamped):
            self.buffer.add_pose(message, "head")
            self._pose_seen(message.stamp_ns)
        elif isinstance(message, LaserScan):
            self.add_scan(message, source)
        elif isinstance(message, PointCloud):
            self.add_cloud(message, source)

    def add_transform(self, message: TransformBatch | Odometry) -> None:
        self.buffer.add_message(message)
        if isinstance(message, Odometry) or (isinstance(message, TransformBatch) and not message.static):
            self._pose_seen(message.stamp_ns)

    def add_scan(self, scan: LaserScan, source: str | None = None) -> None:
        """Queue a laser scan (source default: its frame id, e.g. ``laser_horizontal``)."""
        end = scan.stamp_ns + round(max(len(scan.ranges_mm) - 1, 0) * scan.time_increment_s * 1e9)
        self.stats.scans += 1
        self._queue(end, scan, source or scan.frame_id)

    def add_cloud(self, cloud: PointCloud, source: str | None = None) -> None:
        """Queue a point cloud taken at one instant (source default ``"stereo"``)."""
        self.stats.clouds += 1
        self._queue(cloud.stamp_ns, cloud, source or "stereo")

    def add_points(self, points_m: np.ndarray, frame_id: str, stamp_ns: int, source: str = "stereo") -> None:
        """Queue raw N×3 points in ``frame_id`` taken at ``stamp_ns`` (e.g. a VO frame's stereo points)."""
        self.add_cloud(PointCloud(stamp_ns, frame_id, np.asarray(points_m, dtype=np.float32)), source)

    def _queue(self, end_ns: int, item: Any, source: str) -> None:
        self._latest_input_ns = max(self._latest_input_ns, end_ns)
        self._pending.append((end_ns, item, source))
        self.flush()

    def _pose_seen(self, stamp_ns: int) -> None:
        self._latest_pose_ns = stamp_ns if self._latest_pose_ns is None else max(self._latest_pose_ns, stamp_ns)
        self.flush()

    def flush(self, force: bool = False) -> None:
        """Place every queued item the poses now cover; with ``force`` (end of stream) give up on the rest."""
        keep: deque[tuple[int, Any, str]] = deque()
        while self._pending:
            end_ns, item, source = self._pending.popleft()
            covered = self._latest_pose_ns is not None and end_ns <= self._latest_pose_ns
            expired = force or self._latest_input_ns - end_ns > self.max_wait_ns
            if covered or expired:
                self._place(item, source)
            else:
                keep.append((end_ns, item, source))
        self._pending = keep

    def _place(self, item: Any, source: str) -> None:
        try:
            if isinstance(item, LaserScan):
                r = item.ranges_mm.astype(np.float64) * 1e-3
                scan = item
                if self.max_range_m:
                    far = np.isfinite(r) & (r > self.max_range_m)
                    if np.any(far):
                        ranges = item.ranges_mm.copy()
                        ranges[far] = np.inf
                        scan = _with_ranges(item, ranges)
                pts, stamps = scan_points_world(self.buffer, scan, self.world_frame)
            else:
                local = np.asarray(item.points_m, dtype=np.float64).reshape(-1, 3)
                local = local[np.all(np.isfinite(local), axis=1)]
                if self.max_range_m:
                    local = local[np.linalg.norm(local, axis=1) <= self.max_range_m]
                pts = transform_points_at(self.buffer, self.world_frame, item.frame_id, local, item.stamp_ns)
                stamps = np.full(len(pts), item.stamp_ns, np.int64)
        except LookupError:
            n = len(item.ranges_mm) if isinstance(item, LaserScan) else len(item.points_m)
            self.stats.dropped_no_pose[source] = self.stats.dropped_no_pose.get(source, 0) + n
            return
        if len(pts) == 0:
            return
        grid = self._grids.setdefault(source, _VoxelGrid(self.voxel_m))
        grid.add(pts, stamps)
        self.stats.points_added[source] = self.stats.points_added.get(source, 0) + len(pts)

    # ------------------------------------------------------------------ output

    @property
    def sources(self) -> list[str]:
        return sorted(self._grids)

    def points(self, sources: Sequence[str] | str | None = None, since_ns: int | None = None,
               until_ns: int | None = None, bounds: tuple[Iterable[float], Iterable[float]] | None = None,
               min_count: int = 1) -> np.ndarray:
        """Voxel centroids (N×3, m, world) of the chosen sources (default all), seen within
        [``since_ns``, ``until_ns``], inside the axis-aligned ``bounds`` (lo, hi), backed by at least
        ``min_count`` points. Voxels shared by several sources are merged."""
        names = [sources] if isinstance(sources, str) else (list(sources) if sources is not None else self.sources)
        keys, sums, counts = [], [], []
        for name in names:
            grid = self._grids.get(name)
            if grid is None:
                continue
            grid.consolidate()
            sel = np.ones(len(grid.keys), bool)
            if since_ns is not None:
                sel &= grid.last_ns >= since_ns
            if until_ns is not None:
                sel &= grid.first_ns <= until_ns
            keys.append(grid.keys[sel])
            sums.append(grid.sums[sel])
            counts.append(grid.counts[sel])
        if not keys:
            return np.zeros((0, 3))
        k = np.concatenate(keys)
        uniq, inverse = np.unique(k, return_inverse=True)
        s = np.zeros((len(uniq), 3))
        np.add.at(s, inverse, np.concatenate(sums))
        c = np.bincount(inverse, weights=np.concatenate(counts), minlength=len(uniq))
        out = s / c[:, None]
        keep = c >= min_count
        if bounds is not None:
            lo = np.asarray(list(bounds[0]), dtype=float)
            hi = np.asarray(list(bounds[1]), dtype=float)
            keep &= np.all((out >= lo) & (out <= hi), axis=1)
        return out[keep]

    def cloud(self, stamp_ns: int, sources: Sequence[str] | str | None = None, **query: Any) -> PointCloud:
        """:meth:`points` as a ``PointCloud`` message in the world frame."""
        return PointCloud(stamp_ns, self.world_frame, self.points(sources, **query).astype(np.float32))

    def __len__(self) -> int:
        return sum(len(g) for g in self._grids.values())

    def clear(self, sources: Sequence[str] | None = None) -> None:
        for name in list(sources) if sources is not None else list(self._grids):
            self._grids.pop(name, None)


def _with_ranges(scan: LaserScan, ranges_mm: np.ndarray) -> LaserScan:
    import dataclasses

    return dataclasses.replace(scan, ranges_mm=ranges_mm)
