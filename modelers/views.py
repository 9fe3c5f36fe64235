"""The input stage shared by the stereo-edge modelers (chair, furniture, box, cylinder).

:class:`StereoEdgeSource` picks its inputs out of the fused stream by message type and frame — the two
``CameraInfo`` s named by the pairs' ``left_frame_id``/``right_frame_id``, ``StereoFramePair`` s, and a
``DepthImage`` of the same stamp when the rig has one — and turns at most one pair per
``frame_interval_s`` into an :class:`~headrig.modelers.edges.EdgeFrame` (camera frame).

Poses are looked up later (:func:`world_from_camera_mm`), when the odometry for that instant has
arrived; :func:`merge_world` then merges the frames' points in the world frame, voxel-downsampled.
``fusion.mapping`` (the odometry engineer's world-frame clouds) replaces :func:`voxel_downsample` when it
lands.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from headrig.errors import ModelError
from headrig.fusion.transforms import RigidTransform, TransformBuffer
from headrig.messages import CameraInfo, DepthImage, StereoFramePair
from headrig.modelers.base import Modeler, ModelingContext, ModelOutput
from headrig.modelers.edges import EdgeExtractor, EdgeFrame, EdgeOptions

T = TypeVar("T")


def options_from(cls: type[T], values: Mapping[str, Any] | None, what: str) -> T:
    """A modeler's options dataclass from ``context.options``; unknown keys are an error naming them."""
    values = dict(values or {})
    names = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ModelError(f"{what} options: unknown key(s) {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(names))})")
    converted: dict[str, Any] = {}
    for key, value in values.items():
        default = getattr(cls, key, None)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ModelError(f"{what} option {key} must be true or false, found {value!r}")
            converted[key] = value
        elif isinstance(default, int | float) and not isinstance(value, bool):
            try:
                converted[key] = type(default)(value)
            except (TypeError, ValueError):
                raise ModelError(f"{what} option {key} must be a number, found {value!r}") from None
        else:
            converted[key] = value
    return cls(**converted)


@dataclass
class SourceStats:
    """What the input stage saw: shown in "cannot model" reasons so the user knows what was missing."""

    pairs_seen: int = 0
    pairs_used: int = 0
    pairs_without_camera_info: int = 0
    depth_images: int = 0
    failures: list[str] = field(default_factory=list)

    def describe(self) -> str:
        text = f"{self.pairs_seen} stereo pair(s) seen, {self.pairs_used} used"
        if self.pairs_without_camera_info:
            text += f", {self.pairs_without_camera_info} without camera_info"
        if self.failures:
            text += f"; last problem: {self.failures[-1]}"
        return text


class StereoEdgeSource:
    """Feeds on the stream and returns the 3-D edge frames it computed (see module docstring)."""

    def __init__(self, transforms: TransformBuffer, options: EdgeOptions | None = None,
                 frame_interval_s: float = 0.1, seed: int = 0) -> None:
        self.transforms = transforms
        self.extractor = EdgeExtractor(options)
        self.frame_interval_ns = int(frame_interval_s * 1e9)
        self.infos: dict[str, CameraInfo] = {}
        self.stats = SourceStats()
        self._rng = np.random.default_rng(seed)
        self._pending: StereoFramePair | None = None
        self._depths: dict[int, DepthImage] = {}
        self._last_used_ns: int | None = None
        self._saw_depth = False

    def feed(self, topic: str, message: Any, log_time_ns: int) -> list[EdgeFrame]:
        """Take one message; returns the edge frames that became ready (usually none or one)."""
        if isinstance(message, CameraInfo):
            self.infos[message.frame_id] = message
            return []
        if isinstance(message, DepthImage):
            self.stats.depth_images += 1
            self._saw_depth = True
            self._depths[message.stamp_ns] = message
            if len(self._depths) > 8:
                del self._depths[min(self._depths)]
            if self._pending is not None and self._pending.stamp_ns == message.stamp_ns:
                return self._process_pending()
            return []
        if isinstance(message, StereoFramePair):
            self.stats.pairs_seen += 1
            if self._last_used_ns is not None and \
                    message.stamp_ns - self._last_used_ns < self.frame_interval_ns:
                return []
            out = self._process_pending()
            self._pending = message
            self._last_used_ns = message.stamp_ns
            # Without depth images in the stream there is nothing to wait for.
            if not self._saw_depth or message.stamp_ns in self._depths:
                out += self._process_pending()
            return out
        return []

    def flush(self) -> list[EdgeFrame]:
        """Process a pair still waiting for its depth image (call at the end of the mode)."""
        return self._process_pending()

    def _process_pending(self) -> list[EdgeFrame]:
        pair, self._pending = self._pending, None
        if pair is None:
            return []
        left = self.infos.get(pair.left_frame_id)
        right = self.infos.get(pair.right_frame_id)
        if left is None or right is None:
            self.stats.pairs_without_camera_info += 1
            return []
        depth = self._depths.pop(pair.stamp_ns, None)
        try:
            right_from_left = None
            if not any(right.p):
                right_from_left = self.transforms.lookup(pair.right_frame_id, pair.left_frame_id,
                                                         pair.stamp_ns)
            rect = self.extractor.rectification(left, right, right_from_left)
            frame = self.extractor.extract(pair, rect, depth, self._rng)
        except (ModelError, LookupError) as exc:
            self.stats.failures.append(str(exc))
            return []
        self.stats.pairs_used += 1
        return [frame]


class EdgeFrameModeler(Modeler):
    """A modeler over the 3-D edge frames of the stereo stream (chair, furniture, box, cylinder).

    A subclass names its options dataclass (``Options``, read from the context under its mode, with
    ``frame_interval_s`` and ``seed``) and the edge extraction it wants (``edge_options``); feeding and the
    "no stereo frames" answer are shared.
    """

    Options: type

    def __init__(self, context: ModelingContext | None = None) -> None:
        super().__init__(context)
        self.options: Any = options_from(self.Options, self.context.options, self.mode)
        self.source = StereoEdgeSource(self.context.transforms, self.edge_options(),
                                       self.options.frame_interval_s, self.options.seed)
        self.frames: list[EdgeFrame] = []
        self.last_stamp_ns = 0

    def edge_options(self) -> EdgeOptions:
        return EdgeOptions()

    def feed(self, topic: str, message: Any, log_time_ns: int) -> None:
        self.frames += self.source.feed(topic, message, log_time_ns)
        self.last_stamp_ns = max(self.last_stamp_ns, int(getattr(message, "stamp_ns", 0) or 0))

    def add_frame(self, frame: EdgeFrame) -> None:
        """Take an edge frame computed elsewhere (e.g. from another stereo front end)."""
        self.frames.append(frame)

    def collect_frames(self, subject: str) -> tuple[int, ModelOutput | None]:
        """Flush the source; the result's stamp, and a "cannot model" output when no frame came (``subject``
        is what the reason calls the object: "a chair", "furniture")."""
        self.frames += self.source.flush()
        stamp = self.last_stamp_ns or max((f.stamp_ns for f in self.frames), default=0)
        if not self.frames:
            return stamp, self.cannot_model(f"no stereo frames to model {subject} from "
                                            f"({self.source.stats.describe()})", stamp)
        return stamp, None


def world_from_camera_mm(transforms: TransformBuffer, frame_id: str, stamp_ns: int,
                         world_frame: str = "world") -> RigidTransform | None:
    """``T_world_camera`` at ``stamp_ns`` with the translation in millimetres, or None if unknown."""
    try:
        tf = transforms.lookup(world_frame, frame_id, stamp_ns)
    except LookupError:
        return None
    return RigidTransform(tf.rotation, tf.translation * 1000.0)


def voxel_downsample(points: np.ndarray, voxel_mm: float, colors: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """One point per occupied ``voxel_mm`` cube: the mean of the points in it (and of their colours)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0 or voxel_mm <= 0:
        return p, colors
    keys = np.floor(p / voxel_mm).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, p)
    out = sums / counts[:, None]
    out_colors = None
    if colors is not None:
        csum = np.zeros((len(counts), 3))
        np.add.at(csum, inverse, np.asarray(colors, dtype=np.float64))
        out_colors = np.clip(csum / counts[:, None], 0, 255).astype(np.uint8)
    return out, out_colors


@dataclass(frozen=True, slots=True, eq=False)
class WorldCloud:
    """Edge points of several frames merged in the world frame (mm) with where they were seen from.

    ``camera_positions`` / ``view_directions`` (F×3) are the optical centres and optical axes of the
    frames that had a pose; ``frames_without_pose`` counts the others (left out).
    """

    points_mm: np.ndarray
    colors_rgb: np.ndarray
    camera_positions: np.ndarray
    view_directions: np.ndarray
    frames_used: int
    frames_without_pose: int


def merge_world(frames: Sequence[EdgeFrame], transforms: TransformBuffer, voxel_mm: float = 5.0,
                world_frame: str = "world") -> WorldCloud:
    """Merge edge frames in the world frame using their poses, voxel-downsampled."""
    chunks, colours, positions, views = [], [], [], []
    missing = 0
    for frame in frames:
        pose = world_from_camera_mm(transforms, frame.frame_id, frame.stamp_ns, world_frame)
        if pose is None:
            missing += 1
            continue
        chunks.append(pose.apply(frame.points_mm))
        colours.append(frame.colors_rgb)
        positions.append(pose.translation)
        views.append(pose.rotation[:, 2])
    if not chunks:
        empty = np.zeros((0, 3))
        return WorldCloud(empty, np.zeros((0, 3), np.uint8), empty, empty, 0, missing)
    points, cols = voxel_downsample(np.vstack(chunks), voxel_mm, np.vstack(colours))
    assert cols is not None
    return WorldCloud(points, cols, np.asarray(positions), np.asarray(views), len(chunks), missing)


@dataclass(frozen=True, slots=True, eq=False)
class PosedFrame:
    """One edge frame's points in the world frame, with the camera centre they were seen from."""

    stamp_ns: int
    origin_mm: np.ndarray
    points_mm: np.ndarray
    colors_rgb: np.ndarray
    optical_axis: np.ndarray
    world_from_camera: RigidTransform | None = None


def posed_frames(frames: Sequence[EdgeFrame], transforms: TransformBuffer,
                 world_frame: str = "world") -> list[PosedFrame]:
    """The frames that have a pose, transformed into the world frame (no merging)."""
    out = []
    for frame in frames:
        pose = world_from_camera_mm(transforms, frame.frame_id, frame.stamp_ns, world_frame)
        if pose is not None:
            out.append(PosedFrame(frame.stamp_ns, pose.translation.copy(), pose.apply(frame.points_mm),
                                  frame.colors_rgb, pose.rotation[:, 2].copy(), pose))
    return out


def refine_plane_over_frames(posed: Sequence[PosedFrame], normal: np.ndarray, offset_mm: float, band_mm: float,
                             region: Callable[[np.ndarray], np.ndarray] | None = None,
                             containing: np.ndarray | None = None, min_points: int = 30
                             ) -> tuple[np.ndarray, float] | None:
    """Refit a world plane from each frame's points near it, fitted in that frame's inverse depth (where
    stereo noise is isotropic, see :func:`~headrig.modelers.planes.plane_inverse_depth`), then combined
    (normals averaged by support; ``containing`` keeps the normal perpendicular to that direction).
    ``region`` (world N×3 → bool mask) limits the points to the segment of interest."""
    from headrig.modelers.planes import plane_inverse_depth

    n0 = np.asarray(normal, dtype=np.float64)
    normals, anchors, weights = [], [], []
    for frame in posed:
        if frame.world_from_camera is None:
            continue
        near = np.abs(frame.points_mm @ n0 - offset_mm) < band_mm
        if region is not None:
            near &= region(frame.points_mm)
        if near.sum() < min_points:
            continue
        cam = frame.world_from_camera.inverse().apply(frame.points_mm[near])
        fit = plane_inverse_depth(cam)
        if fit is None:
            continue
        n_cam, rho_cam = fit
        n_world = frame.world_from_camera.rotation @ n_cam
        if n_world @ n0 < 0:
            n_world, rho_cam = -n_world, -rho_cam
        centroid = frame.points_mm[near].mean(axis=0)
        rho_world = rho_cam + n_world @ frame.world_from_camera.translation
        anchors.append(centroid - (n_world @ centroid - rho_world) * n_world)
        normals.append(n_world)
        weights.append(float(near.sum()))
    if not normals:
        return None
    w = np.asarray(weights)
    n = (np.asarray(normals) * w[:, None]).sum(axis=0)
    if containing is not None:
        a = np.asarray(containing, dtype=np.float64) / np.linalg.norm(containing)
        n = n - (n @ a) * a
    n /= np.linalg.norm(n)
    rho = float((np.asarray(anchors) @ n * w).sum() / w.sum())
    return n, rho


def floor_level_mm(points: np.ndarray, camera_positions: np.ndarray, min_points: int = 150,
                   min_spread_mm: float = 800.0) -> float | None:
    """World height (mm) of the floor in a merged cloud, or None if no floor is seen.

    The floor is the strongest horizontal level of edge points 1.3-2.1 m below the eyes (a standing
    wearer's) that spreads ≥ ``min_spread_mm`` across: a chair seat is narrower, and the stereo
    mismatches that scatter below the floor make a broad, weaker band.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0 or len(camera_positions) == 0:
        return None
    eye_z = float(np.median(np.asarray(camera_positions)[:, 2]))
    low = p[(p[:, 2] < eye_z - 1300.0) & (p[:, 2] > eye_z - 2100.0)]
    if len(low) < min_points:
        return None
    from scipy.ndimage import gaussian_filter1d

    z = low[:, 2]
    lo, hi = float(z.min()) - 20.0, float(z.max()) + 20.0
    bins = max(int(np.ceil((hi - lo) / 2.0)), 3)
    hist, edges = np.histogram(z, bins=bins, range=(lo, hi))
    density = gaussian_filter1d(hist.astype(np.float64), 5.0)
    peaks = np.flatnonzero((density[1:-1] >= density[:-2]) & (density[1:-1] > density[2:])) + 1
    for k in peaks[np.argsort(-density[peaks])]:
        centre = 0.5 * (edges[k] + edges[k + 1])
        near = low[np.abs(z - centre) < 25.0]
        if len(near) < min_points:
            continue
        spread = np.percentile(near[:, :2], 95, axis=0) - np.percentile(near[:, :2], 5, axis=0)
        if float(spread.max()) >= min_spread_mm:
            return float(np.median(near[:, 2]))
    return None


def lift_to_floor(cloud: WorldCloud, posed: Sequence[PosedFrame], floor_z_mm: float
                  ) -> tuple[WorldCloud, list[PosedFrame]]:
    """The cloud and frames shifted in height so the floor at ``floor_z_mm`` comes to z = 0."""
    shift = np.array([0.0, 0.0, floor_z_mm])
    lifted = dataclasses.replace(cloud, points_mm=cloud.points_mm - shift,
                                 camera_positions=cloud.camera_positions - shift)
    frames = [dataclasses.replace(
        f, origin_mm=f.origin_mm - shift, points_mm=f.points_mm - shift,
        world_from_camera=None if f.world_from_camera is None else
        RigidTransform(f.world_from_camera.rotation, f.world_from_camera.translation - shift)) for f in posed]
    return lifted, frames


def floor_or_reason(cloud: WorldCloud, posed: Sequence[PosedFrame] = ()) -> float | str:
    """The floor's height in the world frame of ``cloud``.

    A world frame with the eyes at a standing height (> 0.9 m) has its origin on the floor (the
    convention; ground truth, or odometry anchored to the floor): 0. One whose origin is at the head
    (visual odometry starts there) gets the floor from the points (:func:`floor_level_mm`), refined in
    each frame's inverse depth when ``posed`` is given; if no floor is seen, a reason.
    """
    eye_z = float(np.median(cloud.camera_positions[:, 2])) if len(cloud.camera_positions) else 0.0
    if eye_z > 900.0:
        return 0.0
    level = floor_level_mm(cloud.points_mm, cloud.camera_positions)
    if level is None:
        return ("the floor was not seen and the world frame's origin is not on the floor "
                f"(eyes at z = {eye_z:.0f} mm); look down at the floor in front of the object for a moment")
    if posed:
        refit = refine_plane_over_frames(posed, np.array([0.0, 0.0, 1.0]), level, 50.0)
        if refit is not None and refit[0][2] > 0.99 and abs(refit[1] / refit[0][2] - level) < 50.0:
            level = refit[1] / refit[0][2]
    return float(level)
