"""The ``articulated`` mode: model a door or drawer from a depth sequence of it being opened.

Inputs (found by type): ``DepthImage`` (16UC1 mm or 32FC1 m; the first depth frame id seen is used),
``CameraInfo`` with the same ``frame_id`` (P if set, else K; scaled to the depth size), or — without one
— Kinect-like intrinsics (fx = fy = 525 at 640×480, scaled). The camera pose comes from
``context.transforms`` (``world`` ← depth frame, at each stamp); without it the model is reported in
the camera frame and the result says so.

Surfaces are extracted as the frames arrive (a few ms each); tracking and modelling run in
:meth:`ArticulatedModeler.finish`.

Options (``context.options``): ``revolute_method`` ("wide" | "bisector"), ``key_frames``,
``depth_noise_mm``, ``angle_threshold_deg``, ``step`` (grid step, 1 = every pixel), ``max_frames``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from headrig.messages import CameraInfo, DepthImage, Marker, ModelResult
from headrig.modelers.articulated.correspondence import MatchParams
from headrig.modelers.articulated.model import (
    ArticulatedModel,
    FrameData,
    ModelingParams,
    describe_model,
    model_part,
    track_frames,
)
from headrig.modelers.articulated.surfaces import (
    FrameSurfaces,
    Intrinsics,
    RayGrid,
    SegmentationParams,
    extract_surfaces,
)
from headrig.modelers.articulated.urdf import build_urdf
from headrig.modelers.base import Mesh, Modeler, ModelingContext, ModelOutput, TopView

WORLD = "world"
_OPTION_KEYS = {"revolute_method", "key_frames", "depth_noise_mm", "angle_threshold_deg", "step", "max_frames"}


def _footprint(corners: np.ndarray, plan: list[int]) -> np.ndarray:
    """Closed outline (convex hull) of box corners projected onto two coordinates."""
    import cv2

    q = corners[:, plan].astype(np.float32)
    hull = cv2.convexHull(q).reshape(-1, 2).astype(np.float64)
    return np.vstack([hull, hull[:1]])


class ArticulatedModeler(Modeler):
    """Movable part (door / drawer) of furniture from time-series surface correspondence."""

    mode = "articulated"

    def __init__(self, context: ModelingContext | None = None) -> None:
        super().__init__(context)
        opts = dict(self.context.options)
        unknown = set(opts) - _OPTION_KEYS
        if unknown:
            raise ValueError(f"articulated modeler: unknown option(s) {sorted(unknown)} "
                             f"(known: {sorted(_OPTION_KEYS)})")
        seg = SegmentationParams()
        for key in ("depth_noise_mm", "angle_threshold_deg", "step"):
            if key in opts:
                seg = replace(seg, **{key: type(getattr(seg, key))(opts[key])})
        self.segmentation = seg
        self._fixed_step = "step" in opts
        self.matching = MatchParams()
        mp = ModelingParams()
        if "revolute_method" in opts:
            if opts["revolute_method"] not in ("wide", "bisector"):
                raise ValueError(f"revolute_method must be 'wide' or 'bisector', found {opts['revolute_method']!r}")
            mp = replace(mp, revolute_method=str(opts["revolute_method"]))
        if "key_frames" in opts:
            mp = replace(mp, key_frames=int(opts["key_frames"]))
        self.modeling = mp
        self.max_frames = int(opts.get("max_frames", 900))
        self._infos: dict[str, CameraInfo] = {}
        self._depth_frame: str | None = None
        self._rays: RayGrid | None = None
        self._frames: list[tuple[FrameSurfaces, np.ndarray, int]] = []
        self._posed_inputs: list[int] = []
        self._keep_every = 1
        self._seen = 0
        self._bad_frames: list[str] = []
        self._other_frames = 0
        self.last_model: ArticulatedModel | None = None
        self.last_frames: list[FrameData] = []

    # ------------------------------------------------------------------ input

    def feed(self, topic: str, message: Any, log_time_ns: int) -> None:
        if isinstance(message, CameraInfo):
            self._infos[message.frame_id] = message
        elif isinstance(message, DepthImage):
            self._feed_depth(message)

    def intrinsics_for(self, depth: DepthImage) -> tuple[Intrinsics, bool]:
        """Intrinsics of a depth image and whether they came from a CameraInfo."""
        h, w = depth.depth.shape[:2]
        info = self._infos.get(depth.frame_id)
        if info is None or info.width <= 0 or info.height <= 0:
            return Intrinsics.default_for(w, h), False
        p = info.p
        if len(p) == 12 and p[0] > 0 and p[5] > 0:
            intr = Intrinsics(float(p[0]), float(p[5]), float(p[2]), float(p[6]), info.width, info.height)
        else:
            intr = Intrinsics.from_k(info.k, info.width, info.height)
        return intr.scaled_to(w, h), True

    def _feed_depth(self, msg: DepthImage) -> None:
        if self._depth_frame is None:
            self._depth_frame = msg.frame_id
        elif msg.frame_id != self._depth_frame:
            self._other_frames += 1
            return
        self._seen += 1
        if (self._seen - 1) % self._keep_every:
            return
        try:
            depth_mm = msg.depth_mm()
        except ValueError as exc:
            self._bad_frames.append(f"seq {msg.seq}: {exc}")
            return
        if depth_mm.ndim != 2 or min(depth_mm.shape) < 16:
            self._bad_frames.append(f"seq {msg.seq}: depth image of shape {depth_mm.shape} is not an image")
            return
        intr, _ = self.intrinsics_for(msg)
        seg = self._segmentation_for(depth_mm.shape[1])
        if self._rays is None or self._rays.intrinsics != intr or self._rays.step != seg.step:
            self._rays = RayGrid(intr, seg.step)
        fs = extract_surfaces(depth_mm, intr, seg, self._rays, msg.stamp_ns, msg.frame_id)
        keep = msg.depth if msg.encoding == "16UC1" else np.nan_to_num(depth_mm, nan=0.0)
        self._frames.append((fs, keep, self._seen - 1))
        if len(self._frames) > self.max_frames:
            # a long sequence: keep every other frame from now on (tracking tolerates the larger steps)
            self._frames = self._frames[::2]
            self._keep_every *= 2

    def _segmentation_for(self, width: int) -> SegmentationParams:
        """Segmentation parameters for an image ``width`` pixels wide: the grid keeps about 320 columns
        (step 2 at 640×480, every pixel at 320×240) unless the ``step`` option fixes it, and pixel sizes
        (patches, smallest surface) stay those of a 640-wide image of the same field of view."""
        seg = self.segmentation
        step = seg.step if self._fixed_step else max(1, round(width / 320))
        return replace(seg, step=step, pixel_scale=640.0 / max(width, 1))

    # ------------------------------------------------------------------ output

    def finish(self) -> list[ModelOutput]:
        notes: list[str] = []
        if self._bad_frames:
            notes.append(f"{len(self._bad_frames)} depth frame(s) rejected (first: {self._bad_frames[0]})")
        if self._other_frames:
            notes.append(f"{self._other_frames} depth frame(s) of another frame than {self._depth_frame!r} ignored")
        if len(self._frames) < 8:
            return [self.cannot_model(f"need at least 8 depth frames of the part being opened, found "
                                      f"{len(self._frames)}", frames=len(self._frames), notes=notes)]
        frames, out_frame = self._posed_frames(notes)
        self.last_frames = frames
        if len(frames) < 8:
            return [self.cannot_model("fewer than 8 depth frames have a camera pose", frames=len(frames),
                                      notes=notes)]
        up = np.array([0.0, 0.0, 1.0]) if out_frame == WORLD else np.array([0.0, -1.0, 0.0])
        tracking = track_frames(frames, self.matching)
        model = model_part(frames, tracking, self.modeling, up, gravity_up=out_frame == WORLD)
        self.last_model = model
        stamp = int(frames[-1].surfaces.stamp_ns)
        if not model.ok:
            return [self.cannot_model(model.reason, stamp, frames=len(frames), surface_tracks=tracking.n_tracks,
                                      frame=out_frame, notes=notes)]
        result = describe_model(model)
        result["frame"] = out_frame
        result["frames"] = len(frames)
        result["estimator"] = self.modeling.revolute_method if model.joint == "revolute" else "line+icp"
        result["fit_rms_mm"] = round(model.fit_rms_mm, 2)
        if model.choice is not None:
            result["joint_fit"] = model.choice.as_dict()
        if notes:
            result["notes"] = notes
        return [self._output(model, result, out_frame, stamp)]

    def _posed_frames(self, notes: list[str]) -> tuple[list[FrameData], str]:
        tf = self.context.transforms
        posed: list[FrameData] = []
        missing = 0
        inputs: list[int] = []
        for fs, depth, index in self._frames:
            try:
                rigid = tf.lookup(WORLD, fs.frame_id, fs.stamp_ns)
            except LookupError:
                missing += 1
                continue
            posed.append(FrameData(fs, depth, rigid.rotation, rigid.translation * 1000.0))
            inputs.append(index)
        if missing == 0 or len(posed) >= max(8, len(self._frames) // 2):
            if missing:
                notes.append(f"{missing} frame(s) without a world pose of {self._depth_frame!r} dropped")
            self._posed_inputs = inputs
            return posed, WORLD
        frame = self._depth_frame or "camera"
        notes.append(f"no world pose of {frame!r} known: model reported in the camera frame {frame!r} "
                     "(assumes a still camera)")
        self._posed_inputs = [index for _, _, index in self._frames]
        return [FrameData(fs, depth, np.eye(3), np.zeros(3)) for fs, depth, _ in self._frames], frame

    def frame_index(self, frame: int) -> int:
        """Which depth image (0-based, in arrival order) the modelled frame ``frame`` was (after
        :meth:`finish`)."""
        return self._posed_inputs[frame]

    def frame_surfaces(self, frame: int) -> FrameSurfaces:
        """The surfaces extracted from the modelled frame ``frame`` (after :meth:`finish`)."""
        return self.last_frames[frame].surfaces

    def _output(self, model: ArticulatedModel, result: dict[str, Any], frame: str, stamp: int) -> ModelOutput:
        box = model.box
        assert box is not None
        axes = box.axes.copy()
        if np.linalg.det(axes) < 0:
            axes[:, 2] = -axes[:, 2]
        q = Rotation.from_matrix(axes).as_quat()
        a, u = model.axis_point, model.axis_dir
        half = max(float(box.size.max()) / 2.0, 300.0) + 100.0
        p0, p1 = (a - u * half) / 1000.0, (a + u * half) / 1000.0
        markers = (
            Marker("articulated", 0, "cube", frame, tuple(box.centre / 1000.0), tuple(q), tuple(box.size / 1000.0),
                   (0.2, 0.6, 1.0, 0.5)),
            Marker("articulated", 1, "line_list", frame, scale_m=(0.01, 0.01, 0.01), color_rgba=(1.0, 0.1, 0.1, 1.0),
                   points_m=(tuple(p0), tuple(p1))),
            Marker("articulated", 2, "text", frame, tuple((box.centre + np.array([0, 0, box.size[2] / 2 + 80])) / 1000),
                   scale_m=(0.08, 0.08, 0.08), color_rgba=(1, 1, 1, 1),
                   text=f"{model.joint} {model.range_value:.0f}{'°' if model.joint == 'revolute' else ' mm'}"),
        )
        meshes: tuple[Mesh, ...] = ()
        if len(model.mesh_faces):
            meshes = (Mesh("part", model.mesh_vertices.astype(np.float32), model.mesh_faces.astype(np.int32)),)
        pts = model.part_points
        if len(pts) > 4000:
            pts = pts[np.linspace(0, len(pts) - 1, 4000).astype(int)]
        # top view: the part closed and at its most open observed pose, and the axis
        plan = [0, 1] if frame == WORLD else [0, 2]
        corners = box.corners()
        if model.joint == "revolute":
            rot = Rotation.from_rotvec(u * np.radians(model.state_max)).as_matrix()
            opened = (corners - a) @ rot.T + a
        else:
            opened = corners + u * model.state_max
        outlines = tuple(_footprint(c, plan) for c in (corners, opened))
        top = TopView(f"articulated part ({model.joint}, {model.range_value:.0f}"
                      f"{' deg' if model.joint == 'revolute' else ' mm'})", pts[:, plan], outlines,
                      ((float(a[plan[0]]), float(a[plan[1]]), "axis"),))
        urdf = build_urdf("articulated_part", model.joint, a, u, model.state_min, model.state_max, box.centre,
                          box.axes, box.size, frame)
        return ModelOutput(ModelResult(stamp, self.mode, True, result), markers, meshes, top, {"part.urdf": urdf})
