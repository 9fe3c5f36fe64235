"""The interface every modeler implements, and the pure data it returns.

A modeler is fed the fused message stream while its mode is active (live, or from a replay: it cannot tell
which) and, when the mode ends, returns :class:`ModelOutput` s. It finds its inputs **by message type and
frame** (``LaserScan`` with ``frame_id == "laser_vertical"``, ``StereoFramePair``, ``DepthImage`` …), never
by topic name, so a bag from another rig works. Poses come from ``context.transforms`` (a
:class:`~headrig.fusion.transforms.TransformBuffer` kept up to date with ``/tf_static``, ``/tf`` and
odometry by whoever runs the modeler).

Modelers are pure numerics: the I/O of exporting (JSON, OBJ/PLY, PNG, URDF files; MCAP) happens in
``headrig.modeling``, outside this package. A modeler that cannot produce a model returns a result with
``ok=False`` and a reason starting "cannot model: " — never a made-up model.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from headrig.fusion.transforms import TransformBuffer
from headrig.messages import Marker, ModelResult


@dataclass(frozen=True, slots=True, eq=False)
class Mesh:
    """A triangle mesh in the world frame: ``vertices_mm`` N×3, ``faces`` M×3 vertex indices."""

    name: str
    vertices_mm: np.ndarray
    faces: np.ndarray
    colors_rgb: np.ndarray | None = None


@dataclass(frozen=True, slots=True, eq=False)
class TopView:
    """What to draw in the model's PNG top view (world x/y, mm): measured points under the model outline."""

    title: str
    points_mm: np.ndarray
    outlines_mm: tuple[np.ndarray, ...] = ()
    labels: tuple[tuple[float, float, str], ...] = ()


@dataclass(frozen=True, slots=True)
class ModelOutput:
    """One model: its JSON result plus what the exporters write (markers, meshes, top view, extra files)."""

    result: ModelResult
    markers: tuple[Marker, ...] = ()
    meshes: tuple[Mesh, ...] = ()
    top_view: TopView | None = None
    #: file name -> text content written beside the JSON, e.g. {"part.urdf": "<robot ...>"}
    extra_files: Mapping[str, str] = field(default_factory=dict)


@dataclass
class ModelingContext:
    """What a modeler may read besides its input stream.

    ``transforms``: the frame graph (static rig extrinsics and world→head poses over time).
    ``models``: results already produced in this session, by mode (the door modeler reads the room's).
    ``options``: modeler-specific settings (from the rig config or the command line).
    """

    transforms: TransformBuffer = field(default_factory=TransformBuffer)
    models: dict[str, ModelResult] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)


class Modeler(ABC):
    """Base class: subclasses set ``mode`` and implement :meth:`feed` and :meth:`finish`."""

    mode: ClassVar[str] = ""

    def __init__(self, context: ModelingContext | None = None) -> None:
        self.context = context if context is not None else ModelingContext()

    @abstractmethod
    def feed(self, topic: str, message: Any, log_time_ns: int) -> None:
        """Take one message of the fused stream (ignore what you do not use)."""

    @abstractmethod
    def finish(self) -> list[ModelOutput]:
        """Compute the model(s) from everything fed since the mode started."""

    def cannot_model(self, reason: str, stamp_ns: int = 0, **measured: Any) -> ModelOutput:
        """A result that says why no model was made (and what was measured anyway)."""
        text = reason if reason.startswith("cannot model") else f"cannot model: {reason}"
        return ModelOutput(ModelResult(stamp_ns, self.mode, False, dict(measured), text))
