"""Running modelers over the fused stream, and exporting what they produce.

:class:`ModelingSession` follows ``/headrig/mode`` (ModeChange messages, from the mode manager live or from a
replayed log): when a mode starts it creates that mode's modeler (:data:`headrig.registry.MODELERS`), feeds it
every message until the mode ends, then publishes the results on ``/models/json`` and ``/models/markers``.
Modelers named explicitly (``headrig replay LOG --modeler room``) see the whole log instead. The session keeps
the frame graph (``/tf_static``, ``/tf``, odometry) that modelers read their poses from.

:func:`export_output` writes a model as JSON, a mesh (PLY and OBJ), a PNG top view drawn over the measured
points, and any extra files (a URDF).
"""

from __future__ import annotations

import json
import logging
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from headrig import registry
from headrig.bus import Bus, Envelope
from headrig.clock import now_ns
from headrig.errors import ConfigError
from headrig.fusion.transforms import TransformBuffer
from headrig.messages import Marker, MarkerArray, ModeChange, ModelResult, Odometry, TransformBatch
from headrig.modelers.base import Mesh, ModelingContext, ModelOutput, TopView

log = logging.getLogger(__name__)


@dataclass
class TimedOutput:
    output: ModelOutput
    seconds: float
    started_ns: int | None
    ended_ns: int | None
    files: list[str] = field(default_factory=list)


@dataclass
class _Active:
    modeler: Any
    started_ns: int | None
    forced: bool
    fed: int = 0


@dataclass
class ModelingSession:
    """Feeds the stream to the active modeler(s) and collects their outputs (see module docstring)."""

    bus: Bus | None = None
    forced_modes: tuple[str, ...] = ()
    follow_mode_changes: bool = True
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    on_output: Callable[[TimedOutput], None] | None = None

    name: str = "modeling"

    def __post_init__(self) -> None:
        self._emit: Callable[[Envelope], None] | None = None
        self.context = ModelingContext(transforms=TransformBuffer())
        self.outputs: list[TimedOutput] = []
        self.current_mode = "idle"
        self._active: dict[str, _Active] = {}
        self.unavailable: dict[str, str] = {}
        self.modes_seen: list[str] = []
        for mode in self.forced_modes:
            self._start(mode, None, forced=True)

    # ------------------------------------------------------------------ stream

    def handle(self, envelope: Envelope, emit: Callable[[Envelope], None] | None = None) -> None:
        """Take one envelope; results go to ``emit`` (a pipeline) or else to ``bus``."""
        if emit is not None:
            self._emit = emit
        msg = envelope.message
        if isinstance(msg, TransformBatch | Odometry):
            try:
                self.context.transforms.add_message(msg)
            except ValueError as exc:
                log.warning("ignoring a transform: %s", exc)
        if isinstance(msg, ModeChange) and self.follow_mode_changes:
            self._switch(msg.mode, msg.stamp_ns)
        if isinstance(msg, ModelResult):
            return  # results of an earlier run in a replayed log are not inputs
        for active in list(self._active.values()):
            try:
                active.modeler.feed(envelope.topic, msg, envelope.log_time_ns)
                active.fed += 1
            except Exception:
                log.exception("modeler %s failed on %s", active.modeler.mode, envelope.topic)

    def _switch(self, mode: str, stamp_ns: int) -> None:
        if mode == self.current_mode:
            return
        previous = self.current_mode
        self.current_mode = mode
        if previous in self._active and not self._active[previous].forced:
            self._finish(previous, stamp_ns)
        if mode != "idle" and mode not in self._active:
            self._start(mode, stamp_ns, forced=False)

    def _start(self, mode: str, stamp_ns: int | None, forced: bool) -> None:
        self.modes_seen.append(mode)
        try:
            cls = registry.lookup(registry.MODELERS, mode, "modeler")
        except ConfigError as exc:
            if forced:
                raise
            self.unavailable[mode] = str(exc)
            log.warning("mode %r has no modeler: %s", mode, exc)
            return
        self.context.options = dict(self.options.get(mode, {}))
        self._active[mode] = _Active(cls(self.context), stamp_ns, forced)

    def _finish(self, mode: str, stamp_ns: int | None) -> list[TimedOutput]:
        active = self._active.pop(mode)
        t0 = time.perf_counter()
        try:
            outputs = active.modeler.finish()
        except Exception as exc:
            log.exception("modeler %s failed while modeling", mode)
            outputs = [active.modeler.cannot_model(f"the {mode} modeler failed: {type(exc).__name__}: {exc}",
                                                   stamp_ns or 0)]
        seconds = time.perf_counter() - t0
        done = []
        for out in outputs:
            timed = TimedOutput(out, seconds / max(len(outputs), 1), active.started_ns, stamp_ns)
            self.outputs.append(timed)
            done.append(timed)
            if out.result.ok:
                self.context.models[out.result.mode] = out.result
            self._publish(out)
            if self.on_output is not None:
                self.on_output(timed)
        return done

    def _publish(self, out: ModelOutput) -> None:
        stamp = out.result.stamp_ns or now_ns()
        envelopes = [Envelope("/models/json", out.result, stamp)]
        markers = out.markers or markers_from_meshes(out.meshes)
        if markers:
            envelopes.append(Envelope("/models/markers", MarkerArray(stamp, tuple(markers)), stamp))
        for env in envelopes:
            if self._emit is not None:
                self._emit(env)
            elif self.bus is not None:
                self.bus.publish_envelope(env)

    def close(self, emit: Callable[[Envelope], None] | None = None,
              stamp_ns: int | None = None) -> list[TimedOutput]:
        """End of the stream: finish every active modeler (the mode in progress and the forced ones)."""
        if emit is not None:
            self._emit = emit
        done = []
        for mode in list(self._active):
            done += self._finish(mode, stamp_ns)
        return done


# --------------------------------------------------------------------------- markers and exports


def markers_from_meshes(meshes: Iterable[Mesh]) -> list[Marker]:
    """One TRIANGLE_LIST marker per mesh (Foxglove's 3D panel draws them)."""
    out = []
    for i, mesh in enumerate(meshes):
        v = np.asarray(mesh.vertices_mm, dtype=float) / 1000.0
        tri = np.asarray(mesh.faces, dtype=int).reshape(-1)
        pts = tuple((float(a), float(b), float(c)) for a, b, c in v[tri])
        out.append(Marker(namespace=mesh.name, marker_id=i, marker_type="triangle_list", points_m=pts,
                          color_rgba=(0.3, 0.7, 1.0, 0.6)))
    return out


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "model"


def write_ply(path: Path, mesh: Mesh) -> None:
    v = np.asarray(mesh.vertices_mm, dtype=float)
    f = np.asarray(mesh.faces, dtype=int)
    colors = mesh.colors_rgb
    lines = ["ply", "format ascii 1.0", f"comment headrig mesh {mesh.name} (millimetres, world frame)",
             f"element vertex {len(v)}", "property float x", "property float y", "property float z"]
    if colors is not None:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
    lines += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    for i, p in enumerate(v):
        row = f"{p[0]:.3f} {p[1]:.3f} {p[2]:.3f}"
        if colors is not None:
            c = np.asarray(colors[i]).astype(int)
            row += f" {c[0]} {c[1]} {c[2]}"
        lines.append(row)
    lines += [f"{len(face)} " + " ".join(str(int(x)) for x in face) for face in f]
    path.write_text("\n".join(lines) + "\n")


def write_obj(path: Path, mesh: Mesh) -> None:
    v = np.asarray(mesh.vertices_mm, dtype=float)
    f = np.asarray(mesh.faces, dtype=int)
    lines = [f"# headrig mesh {mesh.name} (millimetres, world frame)", f"o {_safe(mesh.name)}"]
    lines += [f"v {p[0]:.3f} {p[1]:.3f} {p[2]:.3f}" for p in v]
    lines += ["f " + " ".join(str(int(x) + 1) for x in face) for face in f]
    path.write_text("\n".join(lines) + "\n")


def render_top_view(view: TopView, size_px: int = 800, margin_px: int = 40) -> np.ndarray:
    """A BGR image: measured points (grey) under the model outlines (blue), 1 m grid, labels, scale."""
    import cv2

    pts = np.asarray(view.points_mm, dtype=float).reshape(-1, 2)
    outlines = [np.asarray(o, dtype=float).reshape(-1, 2) for o in view.outlines_mm]
    everything = np.vstack([pts, *outlines]) if (len(pts) or outlines) else np.zeros((1, 2))
    if not len(everything):
        everything = np.zeros((1, 2))
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 1.0))
    scale = (size_px - 2 * margin_px) / span
    img = np.full((size_px, size_px, 3), 255, np.uint8)

    def to_px(p: np.ndarray) -> np.ndarray:
        x = margin_px + (p[:, 0] - lo[0]) * scale
        y = size_px - margin_px - (p[:, 1] - lo[1]) * scale  # north up
        return np.column_stack([x, y]).round().astype(np.int32)

    grid_lo, grid_hi = np.floor(lo / 1000) * 1000, np.ceil(hi / 1000) * 1000
    for gx in np.arange(grid_lo[0], grid_hi[0] + 1, 1000):
        a, b = to_px(np.array([[gx, grid_lo[1]], [gx, grid_hi[1]]]))
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), (235, 235, 235), 1)
    for gy in np.arange(grid_lo[1], grid_hi[1] + 1, 1000):
        a, b = to_px(np.array([[grid_lo[0], gy], [grid_hi[0], gy]]))
        cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), (235, 235, 235), 1)
    if len(pts):
        px = to_px(pts)
        ok = (px[:, 0] >= 0) & (px[:, 0] < size_px) & (px[:, 1] >= 0) & (px[:, 1] < size_px)
        img[px[ok, 1], px[ok, 0]] = (90, 90, 90)
    for o in outlines:
        if len(o) >= 2:
            cv2.polylines(img, [to_px(o).reshape(-1, 1, 2)], True, (200, 80, 20), 2, cv2.LINE_AA)
    for x, y, text in view.labels:
        p = to_px(np.array([[x, y]]))[0]
        cv2.putText(img, text, (int(p[0]) + 4, int(p[1]) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 160), 1,
                    cv2.LINE_AA)
    cv2.putText(img, view.title, (margin_px, margin_px - 14), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1,
                cv2.LINE_AA)
    bar = 1000 * scale
    y0 = size_px - 15
    cv2.line(img, (margin_px, y0), (int(margin_px + bar), y0), (0, 0, 0), 2)
    cv2.putText(img, "1 m", (margin_px, y0 - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def export_output(out: ModelOutput, directory: str | Path, index: int = 0) -> list[Path]:
    """Write one model's files into ``directory``; returns their paths."""
    import cv2

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    base = f"{_safe(out.result.mode)}_{index:02d}"
    written = []
    json_path = d / f"{base}.json"
    json_path.write_text(json.dumps(out.result.to_json_dict(), indent=2, sort_keys=True) + "\n")
    written.append(json_path)
    for mesh in out.meshes:
        stem = f"{base}_{_safe(mesh.name)}" if len(out.meshes) > 1 else base
        for writer, ext in ((write_ply, "ply"), (write_obj, "obj")):
            p = d / f"{stem}.{ext}"
            writer(p, mesh)
            written.append(p)
    if out.top_view is not None:
        p = d / f"{base}_top.png"
        if not cv2.imwrite(str(p), render_top_view(out.top_view)):
            raise OSError(f"cannot write {p}")
        written.append(p)
    for name, text in out.extra_files.items():
        p = d / f"{base}_{_safe(name)}"
        p.write_text(text)
        written.append(p)
    return written


def export_all(outputs: Iterable[TimedOutput], directory: str | Path) -> dict[int, list[Path]]:
    """Export every output; index = position in the session (so two tables stay apart)."""
    return {i: export_output(t.output, directory, i) for i, t in enumerate(outputs)}
