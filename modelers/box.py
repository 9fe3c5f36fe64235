"""Hand-held box modeler (paper V-E): faces reconstructed one by one while the wearer turns the box, then
composed into a box.

Per hold (a still view, :mod:`headrig.modelers.handheld`):

1. the plane segment finder finds the faces seen (up to three; the camera usually sees a side and the
   top at once), each refitted in the frames' inverse depth where stereo noise is isotropic;
2. each frame's edge points near a face are moved along their viewing rays onto it (their image position
   is precise, their depth is not), giving the face's 2-D edge points;
3. contour detection keeps the outline (print on the box is dropped); the face's *symmetry line*
   (planar-symmetry likelihood, paper IV-C) fixes the rectangle's orientation and centre line, and the
   rectangle finder (IV-D) fits the face;
4. a side whose edge is mostly hidden (the hand holds the box from below) makes that length a lower
   bound only.

Composition: the box has three edge lengths; every face shows two of them. The faces are assigned to
length pairs so that parallel faces agree within 10 % (the paper's constancy) — a face may be shorter
than its box length where the hand hid part of it, never longer — adjacent faces seen together share
the edge along their common line, and every length is measured by some face. Each length is then
the consensus of the faces showing it (:func:`consensus_length`): the longest group of measurements
agreeing within 3 % and corroborated by two faces, so that neither a hand-shortened face (the median
would follow it) nor a single over-measuring one (the maximum would) sets it; the paper's "maximum of
all faces" only when no two agree. A length seen only as a lower bound (the bottom hidden in every
view) is the same consensus of its bounds, and the hidden bottom face is the top face's twin.

Output keys: ``{"mode": "box", "size_mm": [width, depth, height]}`` as the box was first shown (height
along its vertical edge); longest first if no face was seen upright.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from headrig.messages import ModelResult
from headrig.modelers.base import ModelOutput, TopView
from headrig.modelers.cloud_common import box_mesh
from headrig.modelers.edges import EdgeOptions
from headrig.modelers.handheld import Hold, find_holds
from headrig.modelers.planes import (
    Plane,
    Rectangle,
    extremal_contour_points,
    find_planes,
    find_rectangle,
    intersect_rays,
    largest_segment,
    merge_slices,
    plane_axes,
    to_plane_2d,
)
from headrig.modelers.symmetry import find_symmetry
from headrig.modelers.views import (
    EdgeFrameModeler,
    PosedFrame,
    refine_plane_over_frames,
)

#: parallel faces must agree within this fraction (the paper's "about 10 % of width")
AGREEMENT = 0.10


@dataclass(frozen=True)
class BoxOptions:
    """Box modeler settings (``[modelers.box]`` options)."""

    frame_interval_s: float = 0.1
    near_mm: float = 900.0
    min_face_points: int = 80
    min_face_mm: float = 30.0
    plane_band_mm: float = 4.0
    min_side_support: float = 0.3
    max_faces_per_hold: int = 3
    seed: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class Face:
    """One reconstructed face: its two edge lengths (along its rectangle's x and y axes, with those axes
    in the hold's camera frame), whether each length is fully seen or only a lower bound."""

    hold: int
    lengths: tuple[float, float]
    reliable: tuple[bool, bool]
    axes: tuple[np.ndarray, np.ndarray]
    normal: np.ndarray
    center: np.ndarray
    rect: Rectangle
    symmetry: float
    points: int
    #: cosine of the angle between the face's normal and the line of sight to it
    facing: float = 1.0
    #: which lengths run (roughly) vertically, i.e. can be hidden in part by a hand holding the box
    vertical: tuple[bool, bool] = (False, False)


def _as_posed(hold: Hold) -> list[PosedFrame]:
    dummy = np.zeros((0, 3), np.uint8)
    return [PosedFrame(hold.stamp_ns, v.origin_mm, v.points_mm, dummy, v.ref_from_camera.rotation[:, 2],
                       v.ref_from_camera) for v in hold.views]


def reconstruct_face(hold: Hold, plane: Plane, rng: np.random.Generator, opt: BoxOptions) -> Face | None:
    """Face reconstruction from one plane of a hold (steps 1-4 of the module docstring)."""
    posed = _as_posed(hold)
    centroid = hold.points_mm[plane.inliers].mean(axis=0)
    refit = refine_plane_over_frames(posed, plane.normal, plane.offset_mm, plane.band_mm,
                                     min_points=opt.min_face_points // 2)
    normal, offset = refit if refit is not None else (plane.normal, plane.offset_mm)
    if normal @ (-centroid) < 0:  # face the camera
        normal, offset = -normal, -offset
    facing = float(-(normal @ centroid) / np.linalg.norm(centroid))
    if facing < 0.17:
        return None  # seen at a grazing angle (> 80°): not measurable
    u, v = plane_axes(normal, hold.up)
    seg = largest_segment(to_plane_2d(hold.points_mm[plane.inliers], np.zeros(3), u, v), 10.0, 4)
    members = hold.points_mm[plane.inliers][seg]
    lo = to_plane_2d(members, np.zeros(3), u, v).min(axis=0) - 15.0
    hi = to_plane_2d(members, np.zeros(3), u, v).max(axis=0) + 15.0
    flat_parts = []
    for view in hold.views:
        near = np.abs(view.points_mm @ normal - offset) < plane.band_mm
        if not near.any():
            continue
        q = to_plane_2d(view.points_mm[near], np.zeros(3), u, v)
        inside = np.all((q >= lo) & (q <= hi), axis=1)
        on = intersect_rays(view.origin_mm, view.points_mm[near][inside], normal, offset)
        on = on[np.all(np.isfinite(on), axis=1)]
        flat_parts.append(to_plane_2d(on, np.zeros(3), u, v))
    if not flat_parts:
        return None
    flat = np.vstack(flat_parts)
    flat = flat[largest_segment(flat, 10.0, 4)]
    if len(flat) < opt.min_face_points:
        return None
    outline = flat[extremal_contour_points(flat, strip_mm=3.0, isolation_mm=6.0, depth_mm=3.0)]
    sym = find_symmetry(outline, rng, tolerance_mm=2.5, directions=36, offsets=7, refine_top=2, iterations=8,
                        particles=12, max_eval_points=400)
    if sym is not None and sym.score >= 0.25:
        line_dir = np.array([-sym.normal[1], sym.normal[0]])
        angle = float(np.arctan2(-line_dir[0], line_dir[1]))
        point = (float(sym.normal[0] * sym.offset_mm), float(sym.normal[1] * sym.offset_mm))
        rect = find_rectangle(outline, rng, angle_rad=angle, axis_point=point, iterations=30, containment=0.5)
        sym_score = sym.score
    else:
        rect = find_rectangle(outline, rng, iterations=30, containment=0.5)
        sym_score = 0.0 if sym is None else sym.score
    if rect is None or min(rect.width, rect.height) < opt.min_face_mm:
        return None
    a2, b2 = rect.axes()
    ax_x, ax_y = a2[0] * u + a2[1] * v, b2[0] * u + b2[1] * v
    centre = rect.center[0] * u + rect.center[1] * v + normal * offset
    s = rect.side_support
    reliable = (min(s[0], s[2]) >= opt.min_side_support, min(s[1], s[3]) >= opt.min_side_support)
    up = hold.up / np.linalg.norm(hold.up)
    vertical = (abs(float(ax_x @ up)) > 0.7, abs(float(ax_y @ up)) > 0.7)
    return Face(hold.index, (rect.width, rect.height), reliable, (ax_x, ax_y), normal, centre, rect, sym_score,
                len(flat), facing, vertical)


def hold_faces(hold: Hold, rng: np.random.Generator, opt: BoxOptions) -> list[Face]:
    """The faces seen in one hold, largest first."""
    pts = hold.points_mm
    planes = find_planes(pts, rng, max_planes=opt.max_faces_per_hold + 1,
                         min_inliers=max(opt.min_face_points, int(0.05 * len(pts))),
                         inlier_mm=opt.plane_band_mm, adaptive_band=True)
    faces = []
    for plane in merge_slices(planes):
        face = reconstruct_face(hold, plane, rng, opt)
        if face is not None:
            faces.append(face)
    # A convex box shows at most one face per direction in a view: of parallel faces only the best
    # supported is the box's (a smaller one in front of it is the hand holding it).
    faces.sort(key=lambda f: -f.points)
    kept: list[Face] = []
    for face in faces:
        if all(abs(face.normal @ k.normal) < np.cos(np.radians(20.0)) for k in kept):
            kept.append(face)
    kept.sort(key=lambda f: -f.lengths[0] * f.lengths[1])
    return kept[:opt.max_faces_per_hold]


# --------------------------------------------------------------------------- composition


@dataclass(frozen=True)
class BoxComposition:
    dims: tuple[float, float, float]
    assignment: dict[int, tuple[int, int]]
    rejected: tuple[int, ...]
    lower_bound_only: tuple[bool, bool, bool]


def _clusters(values: list[float], tolerance: float) -> list[float]:
    out: list[list[float]] = []
    for v in sorted(values):
        if out and v <= np.median(out[-1]) * (1 + tolerance):
            out[-1].append(v)
        else:
            out.append([v])
    return [float(np.median(c)) for c in out]


def _shared_axis(face: Face, other: Face) -> int | None:
    """Which of ``face`` 's lengths runs along its common edge with ``other`` (perpendicular faces)."""
    if abs(face.normal @ other.normal) > 0.26:
        return None
    line = np.cross(face.normal, other.normal)
    line /= np.linalg.norm(line)
    return int(np.argmax([abs(face.axes[0] @ line), abs(face.axes[1] @ line)]))


def face_weight(face: Face) -> float:
    """How much a face counts (0…1): well-populated faces with all four sides seen count fully; a few
    stray points that happened to look like a plane count little."""
    support = float(np.mean(np.minimum(np.asarray(face.rect.side_support) / 0.6, 1.0)))
    # Seen obliquely, a face's far edges are less certain.
    view = float(np.clip((face.facing - 0.25) / 0.5, 0.1, 1.0))
    return float(min(1.0, face.points / 600.0) * support * view)


def compose_box(faces: list[Face]) -> BoxComposition | str:
    """Assign faces to the box's three edge lengths (see the module docstring)."""
    if not faces:
        return "no box face was reconstructed"
    weights = [face_weight(f) for f in faces]
    good = [f for f, w in zip(faces, weights) if w >= 0.5] or faces
    # Candidate box lengths: the lengths good faces measured; lower bounds too only when those cannot
    # account for every edge (an edge hidden in part in every view is only ever seen as one). A side
    # barely seen can also be over-long (the rectangle spread beyond it): as a candidate it would pull
    # a measured length into the wrong edge.
    measured = _clusters([face.lengths[k] for face in good for k in (0, 1) if face.reliable[k]], AGREEMENT / 2)
    candidates = _clusters([face.lengths[k] for face in good for k in (0, 1)], AGREEMENT / 2)
    best = _search(faces, weights, measured) if measured else None
    return _finish(faces, best if best is not None else _search(faces, weights, candidates))


def _search(faces: list[Face], weights: list[float], candidates: list[float]) -> tuple[Any, ...] | None:
    by_hold: dict[int, list[int]] = {}
    for i, face in enumerate(faces):
        by_hold.setdefault(face.hold, []).append(i)
    pairs = [(p, q) for p in range(3) for q in range(3) if p != q]
    best: tuple[Any, ...] | None = None
    for dims in itertools.combinations_with_replacement(sorted(candidates, reverse=True), 3):
        d = np.asarray(dims)
        assignment: dict[int, tuple[int, int]] = {}
        rejected: list[int] = []
        total = 0.0
        for members in by_hold.values():
            shared = {(i, j): (_shared_axis(faces[i], faces[j]), _shared_axis(faces[j], faces[i]))
                      for i in members for j in members if i < j}
            hold_best: tuple[float, float, tuple[tuple[int, int] | None, ...]] | None = None
            options: list[tuple[int, int] | None] = [*pairs, None]
            for combo in itertools.product(options, repeat=len(members)):
                ok = True
                cost, rej = 0.0, 0.0
                for face_i, pair in zip(members, combo):
                    if pair is None:
                        rej += weights[face_i]
                        continue
                    err = _face_error(faces[face_i], d, pair)
                    if err is None:
                        ok = False
                        break
                    cost += weights[face_i] * err
                if not ok:
                    continue
                for (i, j), (ki, kj) in shared.items():
                    pi, pj = combo[members.index(i)], combo[members.index(j)]
                    if pi is None or pj is None or ki is None or kj is None:
                        continue
                    if pi[ki] != pj[kj] or pi[1 - ki] == pj[1 - kj]:
                        ok = False
                        break
                if not ok:
                    continue
                key = (rej + cost, cost, combo)
                if hold_best is None or key[:2] < hold_best[:2]:
                    hold_best = key
            assert hold_best is not None  # rejecting every face is always possible
            hold_total, cost, combo = hold_best
            total += hold_total
            for face_i, pair in zip(members, combo):
                if pair is None:
                    rejected.append(face_i)
                else:
                    assignment[face_i] = pair
        covered = [False, False, False]
        for pair in assignment.values():
            for k in (0, 1):
                covered[pair[k]] = True
        if not all(covered):
            continue
        overall = (total, len(rejected), dims, assignment, rejected)
        if best is None or overall[:2] < best[:2]:
            best = overall
    return best


def _finish(faces: list[Face], best: tuple[Any, ...] | None) -> BoxComposition | str:
    if best is None:
        return ("the faces seen do not show all three edge lengths of the box; turn it to show a face "
                "next to the one shown")
    _, _, _, assignment, rejected = best
    values: list[list[float]] = [[], [], []]
    bounds: list[list[float]] = [[], [], []]
    for i, pair in assignment.items():
        for k in (0, 1):
            (values if faces[i].reliable[k] else bounds)[pair[k]].append(faces[i].lengths[k])
    out, lower_only = [], []
    for k in range(3):
        if values[k]:
            out.append(consensus_length(values[k], bounds[k]))
            lower_only.append(False)
        else:
            # only bounds: they too can over-measure, so the same consensus (the longest corroborated)
            out.append(consensus_length(bounds[k]))
            lower_only.append(True)
    return BoxComposition((out[0], out[1], out[2]), assignment, tuple(rejected),
                          (lower_only[0], lower_only[1], lower_only[2]))


#: a hand can hide up to this fraction of a face's length
MAX_HIDDEN = 0.25

#: two measurements of one edge agree within this fraction (stereo noise on a face is ~1 %)
CONSENSUS = 0.03


def consensus_length(values: Sequence[float], bounds: Sequence[float] = ()) -> float:
    """One box edge from the faces that measured it (``values``) and those that saw it only in part
    (``bounds``: lower bounds).

    A face can under-measure an edge by a lot (the hand hid its bottom) and, rarely, over-measure it
    (a hand or the background continuing the face's plane), so neither the maximum nor the median
    is right when the faces disagree. The measurements are grouped into clusters agreeing within
    ``CONSENSUS``; a bound near a cluster (within the same tolerance) corroborates it. The estimate is
    the longest cluster corroborated by two or more faces (a hand shortens independently in each view,
    so two faces agreeing are the edge, not two equal accidents) — its median; without any such
    agreement, the longest measurement (the paper's "maximum of all faces").
    """
    ordered = sorted(values)
    clusters: list[list[float]] = []
    for v in ordered:
        if clusters and v <= float(np.median(clusters[-1])) * (1 + CONSENSUS):
            clusters[-1].append(v)
        else:
            clusters.append([v])
    for cluster in reversed(clusters):
        centre = float(np.median(cluster))
        support = len(cluster) + sum(abs(b - centre) <= CONSENSUS * centre for b in bounds)
        if support >= 2:
            return centre
    return float(ordered[-1])


def _face_error(face: Face, dims: np.ndarray, pair: tuple[int, int]) -> float | None:
    """Misfit of a face to two box lengths (relative units), or None if it cannot be that face.

    A length may not exceed its box length by more than the paper's 10 %. It may fall short: within 10 %
    that is measurement error; a vertical length may fall further short (up to ``MAX_HIDDEN``) where the
    hand holding the box from below hid part of the face — allowed, at a price, since a hand shortens a
    face and never lengthens it. A length already known to be a lower
    bound (its side barely seen) costs nothing while it stays below its box length.
    """
    err = 0.0
    for k in (0, 1):
        length, target = face.lengths[k], float(dims[pair[k]])
        rel = (length - target) / target
        if rel > AGREEMENT:
            return None
        if not face.reliable[k]:
            err += 0.02 + 0.3 * max(0.0, -rel)  # a bound far below its length is less likely
        elif rel >= -AGREEMENT:
            err += abs(rel)
        elif face.vertical[k] and rel >= -MAX_HIDDEN:
            err += AGREEMENT + 0.5 * (-rel - AGREEMENT)
        else:
            return None
    return err


# --------------------------------------------------------------------------- the modeler


def box_size_order(comp: BoxComposition, faces: list[Face]) -> list[float]:
    """[width, depth, height] as the box was first shown: height along the vertical edge of the first
    well-seen upright face, width its horizontal edge, depth the third. Longest first when no face stood
    upright."""
    for i in sorted(comp.assignment, key=lambda k: (faces[k].hold, -face_weight(faces[k]))):
        face, pair = faces[i], comp.assignment[i]
        if face_weight(face) < 0.5 or face.vertical[0] == face.vertical[1]:
            continue
        up, across = (pair[0], pair[1]) if face.vertical[0] else (pair[1], pair[0])
        third = ({0, 1, 2} - {up, across}).pop()
        return [comp.dims[across], comp.dims[third], comp.dims[up]]
    return sorted(comp.dims, reverse=True)


class BoxModeler(EdgeFrameModeler):
    """Models a hand-held box from the faces the wearer shows it by."""

    mode = "box"

    Options = BoxOptions
    options: BoxOptions

    def edge_options(self) -> EdgeOptions:
        return EdgeOptions(min_depth_mm=150.0, max_depth_mm=self.options.near_mm + 100)

    def finish(self) -> list[ModelOutput]:
        stamp, nothing = self.collect_frames("a box")
        if nothing is not None:
            return [nothing]
        holds = find_holds(self.frames, self.context.transforms, near_mm=self.options.near_mm)
        if not holds:
            return [self.cannot_model(f"no object held still within {self.options.near_mm:.0f} mm of the "
                                      f"camera in {len(self.frames)} frame(s)", stamp)]
        rng = np.random.default_rng(self.options.seed)
        faces = [face for hold in holds for face in hold_faces(hold, rng, self.options)]
        composed = compose_box(faces)
        if isinstance(composed, str):
            return [self.cannot_model(composed, stamp, faces=len(faces), holds=len(holds))]
        return [self._output(composed, faces, holds, stamp)]

    def _output(self, comp: BoxComposition, faces: list[Face], holds: list[Hold], stamp: int) -> ModelOutput:
        size = box_size_order(comp, faces)
        model = {"mode": "box", "size_mm": [round(x, 1) for x in size]}
        # Place the mesh where the box was in the view with the biggest assigned face.
        i = max(comp.assignment, key=lambda k: faces[k].lengths[0] * faces[k].lengths[1])
        face, pair = faces[i], comp.assignment[i]
        third = ({0, 1, 2} - set(pair)).pop()
        axes = np.column_stack([face.axes[0], face.axes[1], -face.normal])
        centre = face.center - face.normal * comp.dims[third] / 2
        dims = (comp.dims[pair[0]], comp.dims[pair[1]], comp.dims[third])
        hold = next(h for h in holds if h.index == face.hold)
        if hold.world_from_ref is not None:
            centre = hold.world_from_ref.apply(centre[None])[0]
            axes = hold.world_from_ref.rotation @ axes
        mesh = box_mesh("box", centre, axes, dims)
        outline = mesh.vertices_mm[[0, 2, 6, 4, 0], :2]
        label = " x ".join(f"{x:.0f}" for x in size) + f" mm, {len(comp.assignment)} faces"
        view = TopView("box", mesh.vertices_mm[:, :2], (outline,), ((float(centre[0]), float(centre[1]), label),))
        return ModelOutput(ModelResult(stamp, "box", True, model), meshes=(mesh,), top_view=view)
