"""Ground truth of a simulated session, as written to the MCAP metadata record ``headrig.ground_truth``.

The JSON holds:

* ``world_from_scene``: the transform from scene to ``world`` coordinates (a translation: world is ENU like
  the scene, with its origin on the floor at the operator's start point);
* ``scene`` (as loaded, scene coordinates) and ``scene_world`` (every position in world coordinates);
* ``models``: for each object, the values a modeler should report, **with exactly the keys the modelers
  use** (``mode`` plus e.g. ``size_mm``, ``width_mm``; world frame, mm, degrees), plus ``index`` (the
  object's position in its ``[[kind]]`` array) and ``segments`` where the session modeled it;
* ``session``: mode, target, the time of every segment and remote press (ns on the recording's clock);
* ``sensors`` and ``magnetic``: the sensor-model parameters used.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from headrig.sim.scene import Scene, wall_point

if TYPE_CHECKING:
    from headrig.sim.simulation import Simulation

FORMAT = "headrig.ground_truth/1"


def _r(v: float, nd: int = 3) -> float:
    return round(float(v), nd)


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def object_models(scene: Scene, world: Any) -> list[dict[str, Any]]:
    """True model values of every object in the scene (world frame)."""
    w, d, h = scene.room.size_mm
    out: list[dict[str, Any]] = [{"mode": "room", "index": 0, "size_mm": [_r(w), _r(d)], "yaw_deg": 0.0,
                                  "height_mm": _r(h)}]
    for i, door in enumerate(scene.door):
        c = wall_point(scene, door.wall, door.offset_mm + door.width_mm / 2, 0.0)
        out.append({"mode": "door", "index": i, "width_mm": _r(door.width_mm), "height_mm": _r(door.height_mm),
                    "knob_height_mm": _r(door.knob_height_mm), "wall": door.wall, "offset_mm": _r(door.offset_mm),
                    "hinge": door.hinge, "swing": door.swing, "open_deg": _r(door.open_deg),
                    "center_mm": [_r(v) for v in scene.scene_to_world(c)]})
    for i, t in enumerate(scene.table):
        out.append({"mode": "table", "index": i, "size_mm": [_r(t.size_mm[0]), _r(t.size_mm[1])],
                    "height_mm": _r(t.height_mm), "center_mm": [_r(v) for v in scene.scene_to_world(t.center_mm)],
                    "yaw_deg": _r(_wrap_deg(t.yaw_deg))})
    for i, ch in enumerate(scene.chair):
        out.append({"mode": "chair", "index": i, "armrests": bool(ch.armrests), "seat_height_mm": _r(ch.seat_height_mm),
                    "seat_size_mm": [_r(ch.seat_size_mm[0]), _r(ch.seat_size_mm[1])],
                    "back_height_mm": _r(ch.back_height_mm),
                    "center_mm": [_r(v) for v in scene.scene_to_world(ch.center_mm)],
                    "yaw_deg": _r(_wrap_deg(ch.yaw_deg))})
    for i, f in enumerate(scene.furniture):
        fw, fd, fh = f.size_mm
        c = wall_point(scene, f.wall, f.offset_mm + fw / 2, fd / 2)
        out.append({"mode": "furniture", "index": i, "size_mm": [_r(fw), _r(fd), _r(fh)], "depth_assumed": False,
                    "wall": f.wall, "offset_mm": _r(f.offset_mm), "kind": f.kind,
                    "center_mm": [_r(v) for v in scene.scene_to_world(c)]})
    for i, b in enumerate(scene.box):
        out.append({"mode": "box", "index": i, "size_mm": [_r(v) for v in b.size_mm],
                    "size_sorted_mm": sorted(_r(v) for v in b.size_mm)})
    for i, cy in enumerate(scene.cylinder):
        out.append({"mode": "cylinder", "index": i, "diameter_mm": _r(cy.diameter_mm), "height_mm": _r(cy.height_mm)})
    for i, a in enumerate(scene.articulated):
        point, direction = world.articulated_axis_scene(i)
        m: dict[str, Any] = {"mode": "articulated", "index": i, "joint": a.kind,
                             "axis_point_mm": [_r(v) for v in scene.scene_to_world(point)],
                             "axis_dir": [_r(v, 6) for v in np.asarray(direction, float)],
                             "part_size_mm": [_r(v) for v in a.part_size_mm],
                             "body_size_mm": [_r(v) for v in a.body_size_mm],
                             "wall": a.wall, "offset_mm": _r(a.offset_mm), "hinge": a.hinge}
        if a.kind == "revolute":
            m["range_deg"] = _r(a.travel)
        else:
            m["range_mm"] = _r(a.travel)
        out.append(m)
    return out


def _to_jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_to_jsonable(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def scene_world(scene: Scene) -> dict[str, Any]:
    """The scene with every absolute position in world coordinates (wall offsets stay wall-relative)."""
    sc = _to_jsonable(scene)
    sc.pop("sensors", None)
    w, d, _h = scene.room.size_mm
    sx, sy = scene.start_mm
    sc["room"]["extent_x_mm"] = [-sx, w - sx]
    sc["room"]["extent_y_mm"] = [-sy, d - sy]
    sc["operator"]["start_mm"] = [0.0, 0.0]
    for key in ("table", "chair"):
        for item in sc[key]:
            item["center_mm"] = scene.scene_to_world(item["center_mm"])
    return sc


def ground_truth(sim: Simulation) -> dict[str, Any]:
    scene = sim.scene
    models = object_models(scene, sim.world)
    segs = sim.session.segments
    t0 = sim.t0_ns
    for m in models:
        m["segments"] = [[t0 + int(sg.start_s * 1e9), t0 + int(sg.end_s * 1e9)] for sg in segs
                         if sg.mode == m["mode"] and sg.target == m["index"]]
    sc = _to_jsonable(scene)
    sc.pop("sensors", None)
    return {
        "format": FORMAT,
        "scene_name": scene.name,
        "scene_file": scene.source,
        "world_from_scene": {"translation_mm": list(scene.world_from_scene_mm), "rotation_xyzw": [0, 0, 0, 1],
                             "note": "world = scene - (start_x, start_y, 0); both ENU (x east, y north, z up)"},
        "scene": sc,
        "scene_world": scene_world(scene),
        "models": models,
        "session": {
            "mode": sim.mode, "target": sim.target, "seed": sim.seed, "resolution": sim.resolution,
            "start_ns": t0, "duration_s": _r(sim.duration_s, 6),
            "recording_start_ns": t0 + round(getattr(sim, "start_s", 0.0) * 1e9),
            "segments": [{"mode": sg.mode, "target": sg.target, "start_ns": t0 + int(sg.start_s * 1e9),
                          "end_ns": t0 + int(sg.end_s * 1e9)} for sg in segs],
            "presses": [{"t_ns": t0 + int(p.t_s * 1e9), "key": p.key, "value": p.value}
                        for p in sim.session.presses],
        },
        "magnetic": _to_jsonable(scene.magnetic),
        "sensors": _to_jsonable(scene.sensors),
        "topics": {"ground_truth_pose": "/ground_truth/pose", "frame": "world"},
    }


def models_for(gt: dict[str, Any], mode: str) -> list[dict[str, Any]]:
    """The ground-truth models of one mode."""
    return [m for m in gt["models"] if m["mode"] == mode]
