"""From tracked surfaces to the articulated model (paper section IV, V-D, V-E).

1. reference surface: the track that is observed long enough, large enough, moves, and is planar
   (equation 2: C_time, C_area, C_motion; the largest total observed area wins);
2. joint type by model fit on the reference's centres and normals (rigid / prismatic / revolute, BIC);
3. every other track overlapping it is classed movable / background / other (the operator's arm) by
   moving it with the rigid transform of the reference's ellipsoid axes between sampled frame pairs
   and checking where it lands (equations 4–7);
4. the joint itself: revolute axis (wide-baseline robust fit, or the paper's bisector mode) refined
   over all movable tracks, or the prismatic direction and travel;
5. key frames spread over the observed joint range; their movable points brought back to the canonical
   (first, closed) pose; the NPCA box (equation 8), snapped to the hinge axis for a door; every depth
   pixel of the key frames inside the box joins the part (and surfaces inside it become movable);
6. drawers: multi-view ICP of the key-frame clouds (``cKDTree``, ``Rotation.align_vectors``) refines
   the travel and direction;
7. a mesh of both sides from 2-D Delaunay triangulations of the key frames' part pixels.

All geometry is in millimetres in the output frame (``world`` when the camera pose is known).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.spatial import Delaunay, cKDTree
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from headrig.modelers.articulated.correspondence import MatchParams, TrackingResult, describe, track_surfaces
from headrig.modelers.articulated.geometry import project_on, transform_points
from headrig.modelers.articulated.joints import (
    estimate_revolute,
    rotation_about,
    signed_angle_about,
    unit,
)
from headrig.modelers.articulated.surface_joint import (
    SurfaceJointFit,
    fit_revolute_surfaces,
    renumber,
    select_surface_joint,
    visibility_segments,
)
from headrig.modelers.articulated.surfaces import FrameSurfaces, Intrinsics, SegmentationParams, Surface

MOVABLE, BACKGROUND, OTHER = "movable", "background", "other"


@dataclass(frozen=True, slots=True)
class ModelingParams:
    """Thresholds of the part modelling (mm, mm², degrees, frames)."""

    c_time_frames: int = 6            # reference observed over more than this many frames …
    c_time_fraction: float = 0.2      # … and this fraction of the sequence
    c_area_mm2: float = 30_000.0      # mean ellipse area of the reference
    c_motion_mm: float = 60.0         # largest displacement of its plane (or of its centre …
    c_motion_rel: float = 0.25        # … by this fraction of its size, for a part sliding in its plane)
    c_turn_deg: float = 20.0          # … unless its normal turns more than this
    max_size_change: float = 0.08     # relative σ of the ellipse axes of a surface sliding in its plane
    max_planarity: float = 0.2        # σ3/σ2 of the reference (an arm is ~0.4)
    max_joint_rms_mm: float = 10.0    # its centres fit the joint model this well (75th percentile) …
    max_joint_rms_rel: float = 0.03   # … or within this fraction of its size
    max_joint_plane_mm: float = 6.0   # its planes fit the joint this well (75th percentile) …
    max_joint_normal_deg: float = 2.5  # … and its normals
    max_reference_candidates: int = 4
    samples: int = 12                 # frame pairs sampled per surface for the classification
    min_reference_motion_mm: float = 40.0   # a sampled pair must move the reference at least this …
    min_reference_turn_deg: float = 8.0     # … or turn it this much
    dist_threshold_mm: float = 30.0   # h_dist: predicted vs observed centre
    dist_threshold_rel: float = 0.05  #   … plus this fraction of the distance from the reference centre
    ang_threshold_deg: float = 10.0   # h_ang: predicted vs observed normal
    w_dist: float = 0.5               # equation 6: a surface must match in position and in normal
    w_ang: float = 0.5
    key_frames: int = 10
    revolute_method: str = "wide"     # "wide" (default) or "bisector" (the paper's)
    bisector_key_step: int = 5
    box_margin_mm: float = 20.0
    box_inside_fraction: float = 0.8  # a surface with this share of its points inside the box is part
    mesh_key_frames: int = 3
    fine_key_frames: int = 6          # key frames whose every pixel measures the final box
    mesh_stride_px: int = 5
    full_res_edge_band_mm: float = 80.0   # full resolution this far inside the part's edges, sparser deeper
    consistency_voxel_mm: float = 15.0   # part points must recur in this voxel in another key frame
    icp_iterations: int = 8
    icp_views: int = 6
    icp_points: int = 1500


@dataclass(slots=True, eq=False)
class FrameData:
    """One processed depth frame with its pose in the output frame (mm)."""

    surfaces: FrameSurfaces
    depth_mm: np.ndarray            # full-resolution depth (mm, 0 = none), float32 or uint16
    rotation: np.ndarray            # R_out_cam
    translation: np.ndarray         # t_out_cam (mm)

    _grid_cache: tuple[np.ndarray, np.ndarray] | None = None
    _world: tuple[np.ndarray, np.ndarray] | None = None

    def to_out(self, pts: np.ndarray) -> np.ndarray:
        return transform_points(pts, self.rotation, self.translation)

    def world_surfaces(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (n×3) and ellipsoid axes (n×3×3) of this frame's surfaces in the output frame (cached)."""
        if self._world is None:
            s = self.surfaces.surfaces
            if s:
                centres = self.to_out(np.array([x.centre_mm for x in s]))
                axes = np.einsum("ij,njk->nik", self.rotation, np.array([x.axes for x in s]))
            else:
                centres, axes = np.zeros((0, 3)), np.zeros((0, 3, 3))
            self._world = (centres, axes)
        return self._world


@dataclass(slots=True)
class Track:
    index: int
    frames: np.ndarray
    surfaces: list[Surface]
    centres: np.ndarray             # world, per observation
    normals: np.ndarray
    axes: np.ndarray                # n×3×3, sign-consistent along the track
    areas: np.ndarray
    f_area: float = 0.0
    f_motion: float = 0.0
    planarity: float = 0.0
    label: str = ""
    scores: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def at(self, frame: int) -> int:
        """Observation index at ``frame`` (-1 when not observed)."""
        i = int(np.searchsorted(self.frames, frame))
        return i if i < len(self.frames) and self.frames[i] == frame else -1


@dataclass(slots=True)
class Box:
    centre: np.ndarray
    axes: np.ndarray                # columns
    size: np.ndarray                # along the columns

    def local(self, pts: np.ndarray) -> np.ndarray:
        return transform_points(pts, self.axes.T, -self.axes.T @ self.centre)

    def contains(self, pts: np.ndarray, margin: float | np.ndarray = 0.0) -> np.ndarray:
        q = np.abs(self.local(pts))
        return np.all(q <= self.size / 2 + margin, axis=1)

    def corners(self) -> np.ndarray:
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        return self.centre + (signs * self.size / 2) @ self.axes.T


@dataclass(slots=True)
class ArticulatedModel:
    """Everything the modelling found (the modeler turns it into JSON, mesh, markers and URDF)."""

    ok: bool
    reason: str = ""
    joint: str = ""
    axis_point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_dir: np.ndarray = field(default_factory=lambda: np.zeros(3))
    range_value: float = 0.0                  # degrees (revolute) or mm (prismatic)
    state_min: float = 0.0
    state_max: float = 0.0
    box: Box | None = None
    part_size: np.ndarray = field(default_factory=lambda: np.zeros(3))   # w, t, h
    movable_tracks: list[int] = field(default_factory=list)
    tracks: list[Track] = field(default_factory=list)
    reference: int = -1
    choice: SurfaceJointFit | None = None
    tracking: TrackingResult | None = None
    states: np.ndarray = field(default_factory=lambda: np.zeros(0))   # per frame (nan = unknown)
    key_frames: list[int] = field(default_factory=list)
    canonical_frame: int = 0
    part_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    mesh_vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    mesh_faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), int))
    fit_rms_mm: float = 0.0
    timings_ms: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- tracks


def _consistent_axes(axes: np.ndarray) -> np.ndarray:
    """Flip / swap the in-plane ellipsoid axes along a track so consecutive frames agree."""
    out = axes.copy()
    e1s = out[:, :, 0].copy()
    ns = out[:, :, 2]
    for i in range(1, len(out)):
        prev = e1s[i - 1]
        n = ns[i]
        e1 = e1s[i]
        # when the in-plane axes are nearly equal, or swapped, carry the previous major axis over
        p1 = prev - float(prev @ n) * n
        norm = float(np.sqrt(p1 @ p1))
        if norm > 0.3 and abs(float(p1 @ e1)) < 0.7 * norm:
            e1 = p1 / norm
        if float(e1 @ prev) < 0:
            e1 = -e1
        e1s[i] = e1
    out[:, :, 0] = e1s
    out[:, :, 1] = np.cross(ns, e1s)
    return out


def build_tracks(frames: list[FrameData], tracking: TrackingResult) -> list[Track]:
    tracks: list[Track] = []
    for k in range(tracking.n_tracks):
        fs = tracking.frames_of(k)
        surfs = [frames[f].surfaces.surfaces[tracking.matrix[k, f]] for f in fs]
        centres = np.array([frames[f].world_surfaces()[0][tracking.matrix[k, f]] for f in fs])
        axes = _consistent_axes(np.array([frames[f].world_surfaces()[1][tracking.matrix[k, f]] for f in fs]))
        # the ellipsoid's minor axis: the plane normal, unbiased at oblique views (the mean of the pixel
        # normals tilts towards the camera by a few degrees there)
        normals = axes[:, :, 2].copy()
        areas = np.array([s.area_mm2 for s in surfs])
        span = int(fs[-1] - fs[0] + 1)
        sub = centres if len(centres) <= 300 else centres[np.linspace(0, len(centres) - 1, 300).astype(int)]
        motion = float(pdist(sub).max()) if len(sub) > 1 else 0.0
        tracks.append(Track(k, fs, surfs, centres, normals, axes, areas, float(areas.sum() / span), motion,
                            float(np.median([s.planarity for s in surfs]))))
    return tracks


def _mostly_cut_by_the_image_border(t: Track, image_wh: tuple[int, int] | None, margin_px: int = 3) -> bool:
    """Whether the surface reaches the image border in most of its observations (its visible extent,
    hence its centre, is set by the field of view: a floor or a wall the camera pans over)."""
    if image_wh is None:
        return False
    w, h = image_wh
    cut = [s.bbox_px[0] <= margin_px or s.bbox_px[1] <= margin_px or s.bbox_px[2] >= w - 1 - margin_px
           or s.bbox_px[3] >= h - 1 - margin_px for s in t.surfaces]
    return float(np.mean(cut)) > 0.5


def reference_candidates(tracks: list[Track], n_frames: int, p: ModelingParams,
                         image_wh: tuple[int, int] | None = None) -> list[int]:
    """Tracks that qualify as the paper's reference surface (equation 2), best first.

    Besides C_time, C_area and C_motion: planar, and its *plane* must shift or turn — a static surface that
    something occludes or uncovers moves its centre, never its plane. A part sliding within its own plane
    (a sliding door) is accepted only when it keeps its size exactly while its centre moves.
    """
    need = max(p.c_time_frames, int(p.c_time_fraction * n_frames))
    scored: list[tuple[bool, float, int]] = []
    for t in tracks:
        if len(t.frames) <= need or t.f_area <= p.c_area_mm2 or t.f_motion <= p.c_motion_mm:
            continue
        if t.planarity > p.max_planarity:
            continue
        sig = np.array([s.sigmas_mm[:2] for s in t.surfaces])
        med = np.median(sig, axis=0)
        # the plane must shift or turn — or, for a part sliding within its own plane, the centre must move
        # while the surface keeps its size exactly
        mean_n = unit(t.normals.mean(0))
        offsets = t.centres @ mean_n
        # the normals' spread, a stray observation (an edge the track picked up) aside
        dev = t.normals @ mean_n
        kept = t.normals[dev >= np.percentile(dev, 5)]
        kept = kept[:: max(1, len(kept) // 40)]
        turn = float(np.degrees(np.arccos(np.clip(np.min(kept @ kept.T), -1, 1))))
        if np.ptp(offsets) <= p.c_motion_mm and turn < p.c_turn_deg:
            size = 4.0 * float(med[0])
            steady = bool(np.all(np.std(sig, axis=0) <= p.max_size_change * np.mean(sig, axis=0)))
            if not (steady and t.f_motion > max(p.c_motion_mm, p.c_motion_rel * size)):
                continue
            if _mostly_cut_by_the_image_border(t, image_wh):
                continue
        # a surface the image border cuts in most frames (the floor, a wall the camera pans over) comes
        # after those seen whole: its centre and, with a slightly tilted fitted normal, its plane offset
        # wander with the view
        whole = not _mostly_cut_by_the_image_border(t, image_wh)
        scored.append((whole, float(t.areas.sum()), t.index))
    return [i for *_, i in sorted(scored, reverse=True)]


def select_reference(tracks: list[Track], n_frames: int, p: ModelingParams) -> int:
    """The best reference candidate, -1 when none qualifies."""
    cands = reference_candidates(tracks, n_frames, p)
    return cands[0] if cands else -1


def _joint_verdict(fit: SurfaceJointFit, t: Track, p: ModelingParams) -> str:
    """Why a reference candidate's joint fit is not good enough ("" when it is)."""
    if fit.joint == "rigid":
        return (f"it moved as no joint (turned {fit.sweep_deg:.0f}°, travelled {fit.travel_mm:.0f} mm: the best "
                "model is rigid, i.e. its motion is what visibility changes explain)")
    n_trusted = int(np.count_nonzero(fit.inliers))
    if n_trusted < max(4, p.c_time_frames // 2):
        return f"only {n_trusted} of its {len(t.frames)} observations fit the {fit.joint} joint"
    size = 4.0 * float(np.median([s.sigmas_mm[0] for s in t.surfaces]))
    tol = max(p.max_joint_rms_mm, p.max_joint_rms_rel * size)
    res = fit.residual_p75
    if res["centre_mm"] > tol:
        return (f"its centres are {res['centre_mm']:.0f} mm (75th percentile) off the best {fit.joint} joint "
                f"(allowed {tol:.0f} mm)")
    if res["plane_mm"] > p.max_joint_plane_mm:
        return (f"its plane is {res['plane_mm']:.0f} mm (75th percentile) off the best {fit.joint} joint "
                f"(allowed {p.max_joint_plane_mm:.0f} mm)")
    if res["normal_deg"] > p.max_joint_normal_deg:
        return (f"its normal is {res['normal_deg']:.1f}° (75th percentile) off the best {fit.joint} joint "
                f"(allowed {p.max_joint_normal_deg:.1f}°)")
    return ""


def rect_centres(track: Track, frames: list[FrameData]) -> np.ndarray:
    """Centre of each observation's minimum-area rectangle on its plane (contour points, world).

    Insensitive to holes (an arm across the surface) that move the mean of the points.
    """
    out = np.empty((len(track.frames), 3))
    for i, (f, s) in enumerate(zip(track.frames, track.surfaces)):
        pts = frames[f].to_out(s.contour_mm)
        ax = track.axes[i]
        c = track.centres[i]
        q = (pts - c) @ ax[:, :2]
        if len(q) >= 5:
            (cx, cy), _, _ = cv2.minAreaRect(q.astype(np.float32))
            out[i] = c + cx * ax[:, 0] + cy * ax[:, 1]
        else:
            out[i] = c
    return out


# --------------------------------------------------------------------------- classification


def classify_tracks(tracks: list[Track], ref: Track, p: ModelingParams, rng: np.random.Generator, joint: str,
                    u: np.ndarray, a: np.ndarray, ref_states: np.ndarray) -> None:
    """Label each track movable / background / other against the reference (in place).

    For sampled frame pairs the reference's joint motion between them (the fitted joint at the
    reference's states; the paper uses the rigid transform of its ellipsoid axes, which a changing
    visible region tilts) predicts where a surface of the part would be; a movable surface lands there
    (position and normal), a background one stays, anything else (the arm, a helper) does neither.
    """
    ref.label = MOVABLE
    cos_thr = np.cos(np.radians(p.ang_threshold_deg))
    cos_still = np.cos(np.radians(2 * p.ang_threshold_deg))
    for t in tracks:
        if t.index == ref.index:
            continue
        common = np.intersect1d(t.frames, ref.frames)
        if len(common) < 3:
            continue
        sub = common if len(common) <= 40 else common[np.linspace(0, len(common) - 1, 40).astype(int)]
        ia_all, ib_all = np.triu_indices(len(sub), 1)
        ref_idx = np.array([ref.at(f) for f in sub])
        t_idx = np.array([t.at(f) for f in sub])
        ds = ref_states[ref_idx[ib_all]] - ref_states[ref_idx[ia_all]]
        # how far the joint motion would carry this surface: pairs that barely move it cannot tell
        # movable from static
        if joint == "revolute":
            rel = t.centres[t_idx] - a
            radius = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)
            move = np.abs(ds) * radius[ia_all]
            turn = np.degrees(np.abs(ds))
        else:
            move = np.abs(ds)
            turn = np.zeros(len(ds))
        reach = np.linalg.norm(t.centres[t_idx[ib_all]] - ref.centres[ref_idx[ib_all]], axis=1)
        thr = p.dist_threshold_mm + p.dist_threshold_rel * reach
        ok = np.flatnonzero((move >= 2 * thr) | (turn >= 2 * p.ang_threshold_deg))
        if len(ok) > p.samples:
            top = ok[np.argsort(-move[ok])[: 3 * p.samples]]
            ok = rng.choice(top, p.samples, replace=False)
        if len(ok) < 2:
            continue
        cm = cb = co = 0.0
        for k in ok:
            ja, jb = t_idx[ia_all[k]], t_idx[ib_all[k]]
            rot, tr = _part_transform(joint, u, a, float(ds[k]))
            pred_c = rot @ t.centres[ja] + tr
            pred_n = rot @ t.normals[ja]
            if (np.linalg.norm(pred_c - t.centres[ja]) < 2 * thr[k] and pred_n @ t.normals[ja] > cos_still):
                continue
            dm = float(np.linalg.norm(pred_c - t.centres[jb]) < thr[k])
            am = float(pred_n @ t.normals[jb] >= cos_thr)
            db = float(np.linalg.norm(t.centres[ja] - t.centres[jb]) < thr[k])
            ab = float(t.normals[ja] @ t.normals[jb] >= cos_thr)
            gm = p.w_dist * dm + p.w_ang * am
            gb = p.w_dist * db + p.w_ang * ab
            cm += gm
            cb += gb
            co += 1.0 - max(gm, gb)
        if cm + cb + co == 0:
            continue
        t.scores = (cm, cb, co)
        # ties go against "movable": only a clear majority moves a surface into the part
        t.label = MOVABLE if cm > max(cb, co) else (BACKGROUND if cb >= co else OTHER)


# --------------------------------------------------------------------------- joint


def _track_states(tracks: list[Track], ref: Track, n_frames: int, joint: str, u: np.ndarray,
                  a: np.ndarray, ref_states: np.ndarray, p: ModelingParams) -> np.ndarray:
    """Joint state per frame (rad or mm; nan = unknown), from the reference (its trusted observations'
    states, nan elsewhere) and the other movable tracks."""
    states = np.full(n_frames, np.nan)

    def trusted(t: Track) -> bool:
        return _trusted(t, p)

    def raw(t: Track) -> np.ndarray:
        if joint == "revolute":
            return signed_angle_about(u, t.normals[0], t.normals)
        cos = float(unit(t.normals.mean(0)) @ u)
        if abs(cos) > 0.5:
            # the plane's offset: independent of how much of the surface is visible
            offsets = t.centres @ unit(t.normals.mean(0))
            return (offsets - offsets[0]) / cos
        return (t.centres - t.centres[0]) @ u

    states[ref.frames] = ref_states
    for t in tracks:
        if t.label != MOVABLE or t.index == ref.index or not trusted(t):
            continue
        mean_n = np.mean(t.normals, 0)
        along = abs(float(mean_n @ u)) / max(float(np.linalg.norm(mean_n)), 1e-9)
        if joint == "revolute" and along > np.cos(np.radians(30.0)):
            continue    # a normal nearly along the axis does not show the rotation
        if joint == "prismatic" and along <= 0.5:
            continue    # a surface along the slide (a drawer's bottom or side) shows it only by its centre,
            #             which moves as much with how much of it is uncovered
        r = raw(t)
        common = np.intersect1d(t.frames, ref.frames)
        if len(common) < 2:
            continue
        diffs = np.array([states[f] - r[t.at(f)] for f in common])
        if not np.isfinite(diffs).any():
            continue
        off = float(np.nanmedian(diffs))
        missing = [i for i, f in enumerate(t.frames) if np.isnan(states[f])]
        for i in missing:
            states[t.frames[i]] = r[i] + off
    return states


# --------------------------------------------------------------------------- box, inliers, mesh


def _part_transform(joint: str, u: np.ndarray, a: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) moving canonical part points to a frame whose state differs by ``ds`` (rad or mm)."""
    if joint == "revolute":
        rot = rotation_about(u, ds)
        return rot, a - rot @ a
    return np.eye(3), u * ds


def _grid_points(fd: FrameData) -> tuple[np.ndarray, np.ndarray]:
    """World points of every measured grid pixel of a frame, and their flat grid indices (cached)."""
    if fd._grid_cache is None:
        fd._grid_cache = _compute_grid_points(fd)
    return fd._grid_cache


def _compute_grid_points(fd: FrameData) -> tuple[np.ndarray, np.ndarray]:
    fs = fd.surfaces
    intr = fs.intrinsics
    step = fs.step
    z = np.asarray(fd.depth_mm[::step, ::step], np.float32)
    _h, w = z.shape
    idx = np.flatnonzero((z > 0).ravel() & np.isfinite(z).ravel())
    zz = z.ravel()[idx].astype(np.float64)
    u = (idx % w) * step
    v = (idx // w) * step
    pts = np.stack([(u - intr.cx) / intr.fx * zz, (v - intr.cy) / intr.fy * zz, zz], axis=1)
    return fd.to_out(pts), idx


def _robust_extent(q: np.ndarray, pct: float = 0.5) -> tuple[float, float]:
    """Ends of a 1-D point distribution: outer percentiles, stretched back to the full extent."""
    lo, hi = np.percentile(q, [pct, 100 - pct])
    pad = (hi - lo) * (pct / 100) / (1 - 2 * pct / 100)
    return float(lo - pad), float(hi + pad)


def npca_box(points: np.ndarray, normals: np.ndarray, weights: np.ndarray, front: np.ndarray,
             hinge: np.ndarray | None, up: np.ndarray | None) -> Box:
    """Box aligned with the normal principal components (equation 8), columns (across, front normal, along).

    ``front``: the part's front normal (the reference surface's). The in-plane axes are the NPCA
    components within the front plane unless the geometry fixes them: a door's hinge axis, or — for a
    vertical front in a gravity-aligned frame — the vertical.
    """
    front = unit(front)
    if hinge is not None:
        along = unit(hinge - (hinge @ front) * front)
    elif up is not None and abs(float(up @ front)) < 0.5:
        along = unit(up - (up @ front) * front)
    else:
        c = (normals * weights[:, None]).T @ normals
        vecs = np.linalg.eigh(c)[1][:, ::-1]
        cand = [unit(v - (v @ front) * front) for v in vecs.T if np.linalg.norm(v - (v @ front) * front) > 0.3]
        along = cand[0] if cand else unit(np.cross(front, [1.0, 0.0, 0.0]))
    across = np.cross(front, along)
    axes = np.stack([across, front, along], axis=1)
    q = transform_points(_extent_sample(points), axes.T)
    lo_hi = np.array([_robust_extent(q[:, k]) for k in range(3)])
    return Box(axes @ lo_hi.mean(axis=1), axes, lo_hi[:, 1] - lo_hi[:, 0])


def _extent_sample(points: np.ndarray, cap: int = 40_000) -> np.ndarray:
    """Every k-th point, at most ``cap``: outer percentiles of 40 000 points are as good as of all."""
    return points if len(points) <= cap else points[:: int(np.ceil(len(points) / cap))]


EDGE_DENSITY = 0.5        # an end is where the density falls to this share of the level inside it


def _density_extent(q: np.ndarray, bin_mm: float = 4.0, reach_mm: float = 60.0) -> tuple[float, float]:
    """Ends of a 1-D point distribution where its density falls to half the level just inside them.

    The outer percentiles of :func:`_robust_extent` land inside the true ends when the density thins
    towards them (pixels lost in the edge band, holes at a depth jump, perspective); a stray point
    outside does not move a half-density crossing.
    """
    lo0, hi0 = _robust_extent(q)
    span = hi0 - lo0
    if span < 8 * bin_mm or len(q) < 200 or EDGE_DENSITY <= 0:
        return lo0, hi0
    inner = min(reach_mm, 0.25 * span)
    edges = np.arange(lo0 - reach_mm, hi0 + reach_mm + bin_mm, bin_mm)
    counts = np.histogram(q, bins=edges)[0].astype(np.float64)
    centres = 0.5 * (edges[:-1] + edges[1:])
    out = []
    for sign, end in ((-1.0, lo0), (1.0, hi0)):
        depth_in = sign * (end - centres)                    # > 0 inside the end
        # the part's usual density just inside the end: the median without bins over twice it (a dense
        # strip there, a drawer's bottom seen from above or a shelf, does not raise it)
        window = counts[(depth_in >= 2 * bin_mm) & (depth_in <= inner)]
        med = float(np.median(window)) if len(window) else 0.0
        level = float(np.median(window[window <= 2 * med])) if med > 0 else 0.0
        if level <= 0:
            out.append(end)
            continue
        order = [int(i) for i in np.argsort(-depth_in) if depth_in[i] <= inner]   # from inside outwards
        pos = end
        for i in order:
            if counts[i] >= EDGE_DENSITY * level:
                continue
            # interpolate the crossing between this bin and the previous (inner) one
            prev = i - int(sign)
            c_in = counts[prev] if 0 <= prev < len(counts) else level
            frac = (c_in - EDGE_DENSITY * level) / max(c_in - counts[i], 1e-9)
            pos = centres[prev] + sign * bin_mm * float(np.clip(frac, 0.0, 1.0))
            break
        out.append(float(pos))
    return out[0], out[1]


def _refit_box(box: Box, points: np.ndarray) -> Box:
    q = transform_points(_extent_sample(points), box.axes.T)
    # in the front's plane (width, height) the half-density ends; across it (thickness) the percentiles
    lo_hi = np.array([_density_extent(q[:, 0]), _robust_extent(q[:, 1]), _density_extent(q[:, 2])])
    return Box(box.axes @ lo_hi.mean(axis=1), box.axes, lo_hi[:, 1] - lo_hi[:, 0])


def _full_res_points(fd: FrameData, box_out: Box, margin: float | np.ndarray,
                     excluded: np.ndarray | None = None, edge_band_mm: float = 0.0,
                     keep_every_px: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution world points (and pixel (u, v)) of a frame inside a box.

    ``excluded``: grid label → True for the labels whose pixels are not part of the part.
    ``edge_band_mm`` > 0: deeper than this inside the box's in-plane edges (its first and third axes)
    only pixels on every second row and column, and on every ``keep_every_px``-th (the mesh's lattice),
    are kept — the extents are measured at the edges, the interior only has to be there.
    """
    intr = fd.surfaces.intrinsics
    corners = (box_out.corners() - fd.translation) @ fd.rotation     # camera frame
    if np.any(corners[:, 2] <= 1):
        x0, y0, x1, y1 = 0, 0, intr.width, intr.height
    else:
        u = intr.fx * corners[:, 0] / corners[:, 2] + intr.cx
        v = intr.fy * corners[:, 1] / corners[:, 2] + intr.cy
        pad = 6
        x0, x1 = int(max(0, u.min() - pad)), int(min(intr.width, u.max() + pad + 1))
        y0, y1 = int(max(0, v.min() - pad)), int(min(intr.height, v.max() + pad + 1))
        if x0 >= x1 or y0 >= y1:
            return np.zeros((0, 3)), np.zeros((0, 2), int)
    z = np.asarray(fd.depth_mm[y0:y1, x0:x1], np.float64)
    ok = (z > 0) & np.isfinite(z)
    if excluded is not None:
        # the grid label nearest to each pixel: drop the background's and the arm's pixels
        step = fd.surfaces.step
        lab = fd.surfaces.labels
        gy = np.minimum((np.arange(y0, y1) + step // 2) // step, lab.shape[0] - 1)
        gx = np.minimum((np.arange(x0, x1) + step // 2) // step, lab.shape[1] - 1)
        sub = lab[gy[0]: gy[-1] + 1, gx[0]: gx[-1] + 1]
        part = ~excluded[sub]
        # the unlabelled edge band right next to the part: its outermost pixels (the box keeps those that
        # lie on the far side of a depth jump out)
        near = cv2.dilate(part.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        allowed = part | (near & (sub == 0))
        ok &= allowed[gy - gy[0]][:, gx - gx[0]]
    vv, uu = np.nonzero(ok)
    zz = z[vv, uu]
    uu = uu + x0
    vv = vv + y0
    pts = np.stack([(uu - intr.cx) / intr.fx * zz, (vv - intr.cy) / intr.fy * zz, zz], axis=1)
    out = fd.to_out(pts)
    q = np.abs(box_out.local(out))
    inside = np.all(q <= box_out.size / 2 + margin, axis=1)
    if edge_band_mm > 0:
        deep = (q[:, 0] < box_out.size[0] / 2 - edge_band_mm) & (q[:, 2] < box_out.size[2] / 2 - edge_band_mm)
        lattice = ((uu % 2 == 0) & (vv % 2 == 0)) | ((uu % keep_every_px == 0) & (vv % keep_every_px == 0))
        inside &= ~deep | lattice
    return out[inside], np.stack([uu[inside], vv[inside]], axis=1)


def _icp(source: np.ndarray, target_tree: cKDTree, target: np.ndarray, iterations: int,
         max_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Trimmed point-to-point ICP (KD-tree correspondences, ``Rotation.align_vectors``): (R, t) source→target."""
    rot = np.eye(3)
    trans = np.zeros(3)
    cur = source
    for it in range(iterations):
        dist, j = target_tree.query(cur, distance_upper_bound=max_dist)
        ok = np.isfinite(dist)
        if ok.sum() < 20:
            break
        keep = ok & (dist <= np.percentile(dist[ok], 80))
        src = cur[keep]
        dst = target[j[keep]]
        cs, cd = src.mean(0), dst.mean(0)
        r_step, _ = Rotation.align_vectors(dst - cd, src - cs)
        m = r_step.as_matrix()
        t_step = cd - m @ cs
        cur = transform_points(cur, m, t_step)
        rot = m @ rot
        trans = m @ trans + t_step
        if np.linalg.norm(t_step) < 0.05 and r_step.magnitude() < 1e-4:
            break
        max_dist = max(10.0, max_dist * 0.8) if it > 2 else max_dist
    return rot, trans


def _mesh_key_frame(fd: FrameData, pts_canon: np.ndarray, uv: np.ndarray, stride: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """2-D Delaunay of the part's pixels (every ``stride``-th), long triangles across jumps dropped."""
    if len(uv) < 10:
        return np.zeros((0, 3)), np.zeros((0, 3), int)
    sel = ((uv[:, 0] % stride) == 0) & ((uv[:, 1] % stride) == 0)
    uv_s = uv[sel]
    p_s = pts_canon[sel]
    if len(uv_s) < 4:
        return np.zeros((0, 3)), np.zeros((0, 3), int)
    tri = Delaunay(uv_s.astype(np.float64)).simplices
    z = np.linalg.norm(p_s - fd.translation, axis=1)
    spacing = stride * z / fd.surfaces.intrinsics.fx
    a, b, c = p_s[tri[:, 0]], p_s[tri[:, 1]], p_s[tri[:, 2]]
    longest = np.max(np.stack([np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1),
                               np.linalg.norm(c - a, axis=1)]), axis=0)
    pix = np.max(np.stack([np.abs(uv_s[tri[:, 0]] - uv_s[tri[:, 1]]).max(1),
                           np.abs(uv_s[tri[:, 1]] - uv_s[tri[:, 2]]).max(1),
                           np.abs(uv_s[tri[:, 2]] - uv_s[tri[:, 0]]).max(1)]), axis=0)
    limit = 3.5 * spacing[tri].max(axis=1) + 10.0
    keep = (longest < limit) & (pix <= 2 * stride)
    return p_s, tri[keep]


# --------------------------------------------------------------------------- the whole modelling


def track_frames(frames: list[FrameData], match: MatchParams) -> TrackingResult:
    """Descriptors + frame-to-frame assignment in the output frame."""
    centres, normals = [], []
    for fd in frames:
        describe(fd.surfaces.surfaces, match)
        c, ax = fd.world_surfaces()
        centres.append(c)
        normals.append(ax[:, :, 2])
    return track_surfaces([fd.surfaces.surfaces for fd in frames], match, centres, normals)


def model_part(frames: list[FrameData], tracking: TrackingResult, p: ModelingParams, up: np.ndarray,
               seed: int = 0, gravity_up: bool = True) -> ArticulatedModel:
    """Reference → joint → classes → box → inliers → mesh, from tracked frames.

    ``up``: the vertical of the output frame; ``gravity_up``: whether it is known (a world frame) or only a
    guess (a camera frame), in which case it names width and height but does not orient the box.
    """
    t0 = time.perf_counter()
    ticks: dict[str, float] = {}
    last = [t0]

    def _tick(name: str) -> None:
        now = time.perf_counter()
        ticks[name] = (now - last[0]) * 1e3
        last[0] = now

    rng = np.random.default_rng(seed)
    n_frames = len(frames)
    tracks = build_tracks(frames, tracking)
    intr0 = frames[0].surfaces.intrinsics
    cands = reference_candidates(tracks, n_frames, p, (intr0.width, intr0.height))
    if not cands:
        return ArticulatedModel(False, f"no surface was seen moving for long enough: {len(tracks)} surface "
                                f"tracks over {n_frames} frames, none larger than {p.c_area_mm2:.0f} mm², "
                                f"moving more than {p.c_motion_mm:.0f} mm over more than "
                                f"{max(p.c_time_frames, int(p.c_time_fraction * n_frames))} frames",
                                tracks=tracks, tracking=tracking)
    # the reference must move as a joint: the first candidate whose planes and centres fit a revolute or
    # prismatic model closely (a helper's torso walking along, or a surface merging with its neighbours, does not)
    chosen: tuple[int, np.ndarray, np.ndarray, SurfaceJointFit] | None = None
    rejected: list[str] = []
    for ci in cands[: p.max_reference_candidates]:
        t = tracks[ci]
        c = rect_centres(t, frames)
        sig = np.array([s.sigmas_mm for s in t.surfaces])
        fit = select_surface_joint(c, t.normals, sig, p.c_turn_deg, p.c_motion_mm)
        verdict = _joint_verdict(fit, t, p)
        if verdict:
            rejected.append(f"track {ci} ({len(t.frames)} frames, {t.f_area / 1e3:.0f}k mm²): {verdict}")
            continue
        chosen = (ci, c, visibility_segments(sig[:, :2]), fit)
        break
    if chosen is None:
        model = ArticulatedModel(False, tracks=tracks, reference=cands[0], tracking=tracking)
        model.reason = ("no moving surface moved as a revolute or prismatic joint: " + "; ".join(rejected))
        return model
    ref_i, centres, ref_segments, choice = chosen
    ref = tracks[ref_i]
    model = ArticulatedModel(True, tracks=tracks, reference=ref_i, choice=choice, tracking=tracking)
    joint = choice.joint
    model.joint = joint
    model.fit_rms_mm = choice.rms_mm
    u, a = choice.axis_dir, choice.axis_point
    if joint == "revolute" and p.revolute_method == "bisector":
        fit_b = estimate_revolute(centres, ref.normals, "bisector", p.bisector_key_step)
        u, a = fit_b.axis_dir, fit_b.axis_point
        model.fit_rms_mm = fit_b.rms_mm
    inl = choice.inliers
    first = int(np.argmax(inl))
    ref_states = choice.states if joint == "prismatic" else signed_angle_about(u, ref.normals[first], ref.normals)
    ref_states = np.where(inl, ref_states, np.nan)
    classify_tracks(tracks, ref, p, rng, joint, u, a, ref_states)
    t1 = time.perf_counter()

    # --- joint: other large, planar movable surfaces that turned enough share the axis (their normals are
    # trustworthy; a thin edge's minor axis is not)
    if joint == "revolute" and p.revolute_method == "wide":
        helpers = [t for t in tracks if t.label == MOVABLE and t.index != ref.index and _trusted(t, p)
                   and np.degrees(np.ptp(signed_angle_about(u, t.normals[0], t.normals))) >= 10]
        if helpers:
            obs = [(centres[inl], ref.normals[inl], renumber(ref_segments[inl]))]
            obs += [(rect_centres(t, frames), t.normals,
                     visibility_segments(np.array([s.sigmas_mm[:2] for s in t.surfaces]))) for t in helpers]
            u2, a2, _groups, _cost = fit_revolute_surfaces(obs, u, a)
            if u2 @ u < 0:
                u2 = -u2
            u, a = u2, a2
    states = _track_states(tracks, ref, n_frames, joint, u, a, ref_states, p)
    if joint == "prismatic":
        _extend_prismatic_states(frames, ref, states, u, unit(ref.normals[inl].mean(0)), inl)
    known = np.flatnonzero(np.isfinite(states))
    # canonical pose: the most closed observed state
    tb = int(known[np.argmin(states[known])])
    rel_states = states - states[tb]
    t2 = time.perf_counter()

    # --- key frames over the observed range
    # (frames where the reference was seen merged with its surroundings are no key frames)
    untrusted = set(ref.frames[~inl].tolist())
    keyable = np.array([f for f in known if f not in untrusted]) if len(untrusted) < len(known) else known
    targets = np.linspace(0.0, np.nanmax(rel_states), p.key_frames)
    # near each target state, the frame that shows most of the front (a helper or an arm covers part of
    # it in some frames; what one key frame misses another should show)
    seen_px = np.zeros(n_frames)
    seen_px[ref.frames[inl]] = [s.n_px for s, ok in zip(ref.surfaces, inl) if ok]
    half_gap = 0.5 * float(np.nanmax(rel_states)) / max(p.key_frames - 1, 1)
    key_set = set()
    for s in targets:
        gap = np.abs(rel_states[keyable] - s)
        near = keyable[gap <= max(half_gap, float(gap.min()))]
        key_set.add(int(near[np.argmax(seen_px[near])]))
    if tb in set(keyable.tolist()):
        key_set.add(tb)               # the front as seen closed (the canonical pose) is always a key frame
    key = sorted(key_set)
    # and the two frames that show most of it, so that their pixels recur in another key frame
    best_views = [int(f) for f in keyable[np.argsort(-seen_px[keyable])[:2]] if seen_px[f] > 0]
    key = sorted(set(key) | set(best_views))
    movable_ids = {t.index for t in tracks if t.label == MOVABLE}

    def labels_in(frame: int, ids: set[int]) -> np.ndarray:
        col = tracking.matrix[:, frame]
        out = np.zeros(frames[frame].surfaces.n_labels, bool)
        for tid in ids:
            if col[tid] >= 0:
                out[frames[frame].surfaces.surfaces[col[tid]].label] = True
        return out

    _tick("gather")
    pts_all, nrm_all, w_all = [], [], []
    for f in key:
        fd = frames[f]
        rot, tr = _part_transform(joint, u, a, rel_states[f])
        inv_rot = rot.T
        pts, idx = _grid_points(fd)
        lab = fd.surfaces.labels.ravel()[idx]
        table = _label_table(fd, labels_in(f, movable_ids))
        sel = table[lab]
        pts_all.append(transform_points(pts[sel], rot.T, -rot.T @ tr))        # back to the canonical pose
        for tid in movable_ids:
            j = tracking.matrix[tid, f]
            if j >= 0:
                s = fd.surfaces.surfaces[j]
                nrm_all.append(s.sample_normals @ fd.rotation.T @ inv_rot.T)
                w_all.append(np.full(len(s.sample_normals), s.n_px / max(len(s.sample_normals), 1)))
    part_pts = np.concatenate(pts_all) if pts_all else np.zeros((0, 3))
    if len(part_pts) < 50 or not nrm_all:
        model.ok = False
        model.reason = "the movable surfaces left too few points in the key frames to build the part box"
        return model
    good = ref.frames[inl & np.isfinite(rel_states[ref.frames])]
    sample = good[:: max(1, len(good) // 20)]
    if joint == "revolute":
        back = Rotation.from_rotvec(-np.outer(rel_states[sample], u)).apply(ref.normals[[ref.at(f) for f in sample]])
    else:
        back = ref.normals[[ref.at(f) for f in sample]]
    ref_front = unit(np.mean(back, axis=0))
    box = npca_box(part_pts, np.concatenate(nrm_all), np.concatenate(w_all), ref_front,
                   u if joint == "revolute" else None, up if gravity_up else None)

    _tick("npca")
    # --- surfaces mostly inside the box are part of it too (IV-C); tracked ones become movable, untracked
    # ones (seen too briefly to be tracked) join the part in their key frame
    margin = p.box_margin_mm + 0.03 * box.size
    shares: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for f in key:
        fd = frames[f]
        rot, tr = _part_transform(joint, u, a, rel_states[f])
        pts, idx = _grid_points(fd)
        lab = fd.surfaces.labels.ravel()[idx]
        n_lab = fd.surfaces.n_labels
        col = tracking.matrix[:, f]
        # only surfaces not yet settled (untracked, or tracked but unclassified) can join: the rest of
        # the frame (floor, walls, the part itself) need not be tested
        open_lab = np.ones(max(n_lab, int(lab.max()) + 1 if len(lab) else 1), bool)
        open_lab[0] = False
        for tid_ in np.flatnonzero(col >= 0):
            if int(tid_) in movable_ids or tracks[int(tid_)].label in (OTHER, BACKGROUND):
                open_lab[fd.surfaces.surfaces[col[tid_]].label] = False
        sel = open_lab[lab]
        lab_open = lab[sel]
        inside = box.contains(transform_points(pts[sel], rot.T, -rot.T @ tr), margin)
        cnt_in = np.bincount(lab_open[inside], minlength=n_lab)[:n_lab]
        cnt = np.bincount(lab_open, minlength=n_lab)[:n_lab]
        mostly = (cnt_in >= 10) & (cnt_in >= p.box_inside_fraction * np.maximum(cnt, 1))
        shares[f] = (mostly, lab)
        for tid_ in np.flatnonzero(col >= 0):
            tid = int(tid_)
            if tid in movable_ids or tracks[tid].label in (OTHER, BACKGROUND):
                continue
            if mostly[fd.surfaces.surfaces[col[tid]].label]:
                tracks[tid].label = MOVABLE
                movable_ids.add(int(tid))
    part_labels: dict[int, np.ndarray] = {}
    all_tracks = set(range(len(tracks)))
    for f in key:
        mostly, _ = shares[f]
        wanted = labels_in(f, movable_ids)
        tracked = labels_in(f, all_tracks)
        n = min(len(wanted), len(mostly))
        wanted[:n] |= (~tracked[:n]) & mostly[:n]
        wanted[0] = False
        part_labels[f] = wanted
    _tick("promote")
    # --- drawers: multi-view ICP of the key-frame clouds refines the travel
    if joint == "prismatic" and len(key) >= 3:
        # the registered poses bring the key-frame clouds together; the travel itself stays the planes'
        # (the front's offset is measured by thousands of points in every frame)
        u, pose_states = _refine_prismatic(frames, key, box, u, rel_states, tb, p, margin, part_labels)
    else:
        pose_states = rel_states

    _tick("icp")
    # --- full-resolution extents from six of the key frames, spread over the range (the mesh's among them)
    mesh_frames = [key[int(i)] for i in np.unique(np.linspace(0, len(key) - 1, p.mesh_key_frames).round())]
    fine_keys = sorted({key[int(i)] for i in np.unique(np.linspace(0, len(key) - 1, p.fine_key_frames).round())}
                       | set(mesh_frames) | set(best_views))
    fine = []
    full_pix: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for f in fine_keys:
        fd = frames[f]
        rot, tr = _part_transform(joint, u, a, pose_states[f])
        box_f = Box(rot @ box.centre + tr, rot @ box.axes, box.size)
        pts, uv = _full_res_points(fd, box_f, margin, ~_label_table(fd, part_labels[f]),
                                   p.full_res_edge_band_mm, p.mesh_stride_px)
        if len(pts):
            canon = transform_points(pts, rot.T, -rot.T @ tr)
            full_pix[f] = (canon, uv)
            fine.append(canon)
    if fine:
        _tick("fullres")
        # the part is rigid: its points coincide in the canonical pose from every key frame, while
        # background pixels that slipped into a surface label land somewhere else in each
        if len(fine) >= 3:
            near = None
            if joint == "revolute":
                near = []
                for c in fine:
                    rel = c - a
                    radial = rel - np.outer(project_on(rel, u), u)
                    near.append(np.einsum("ij,ij->i", radial, radial) < (4 * p.consistency_voxel_mm) ** 2)
            keep = _consistent_voxels(fine, [float(pose_states[f]) for f in fine_keys if f in full_pix],
                                      p.consistency_voxel_mm, near)
            for f, k in zip([f for f in fine_keys if f in full_pix], keep):
                canon, uv = full_pix[f]
                full_pix[f] = (canon[k], uv[k])
            fine = [c[k] for c, k in zip(fine, keep)]
        _tick("voxels")
        part_pts = np.concatenate(fine)
        box = _refit_box(box, part_pts)
        if joint == "revolute":
            # a door does not reach past its own hinge line: what lies beyond it is the body's face beside
            # the hinge, which barely moves when turned back about the axis and so passes every motion test
            tol = max(10.0, 0.015 * float(box.size[0]))
            for f in list(full_pix):
                canon, uv = full_pix[f]
                k = ~_beyond_hinge(canon, a, u, box, tol)
                full_pix[f] = (canon[k], uv[k])
            inside_hinge = ~_beyond_hinge(part_pts, a, u, box, tol)
            if inside_hinge.sum() >= 50:
                part_pts = part_pts[inside_hinge]
                box = _refit_box(box, part_pts)
        _tick("hinge")
        # the front (the reference surface) outlines the part: whatever moved along beyond it in its
        # plane — a helper's hand and arm, an operator walking round with the door — is not part
        # (its pixels that recur in other key frames: a closed front merged with the body's face
        # around it leaves the body behind here)
        ref_pts = []
        for f in full_pix:
            j = tracking.matrix[ref.index, f]
            if j < 0 or f in untrusted:
                continue
            canon, uv = full_pix[f]
            sel = _grid_labels_at(frames[f], uv) == frames[f].surfaces.surfaces[j].label
            ref_pts.append(canon[sel])
        if ref_pts:
            window = _refit_box(box, np.concatenate(ref_pts))
            q = box.local(part_pts) + (box.axes.T @ (box.centre - window.centre))   # window-centred
            slack = 10.0 + 0.015 * window.size
            inside = (np.abs(q[:, 0]) <= window.size[0] / 2 + slack[0]) & (
                np.abs(q[:, 2]) <= window.size[2] / 2 + slack[2])
            if inside.sum() >= 50:
                for f in list(full_pix):
                    canon, uv = full_pix[f]
                    qq = window.local(canon)
                    k = (np.abs(qq[:, 0]) <= window.size[0] / 2 + slack[0]) & (
                        np.abs(qq[:, 2]) <= window.size[2] / 2 + slack[2])
                    full_pix[f] = (canon[k], uv[k])
                part_pts = part_pts[inside]
                box = _refit_box(box, part_pts)
        _tick("window")
        if len(full_pix) >= 2:
            box = _union_of_views(box, full_pix, frames, joint, u, a, pose_states)
    _tick("outline")
    t3 = time.perf_counter()

    # --- mesh of both sides (front at the canonical pose, inner side at the most open)
    verts, faces = [], []
    base = 0
    for f in mesh_frames:
        if f not in full_pix:
            continue
        canon, uv = full_pix[f]
        inside = box.contains(canon, 5.0)
        v_k, f_k = _mesh_key_frame(frames[f], canon[inside], uv[inside], p.mesh_stride_px)
        if len(f_k):
            verts.append(v_k)
            faces.append(f_k + base)
            base += len(v_k)
    t4 = time.perf_counter()

    # --- results: size (across, thickness, along), the in-plane one closer to the vertical is the height
    axes = box.axes
    if abs(axes[:, 2] @ up) >= abs(axes[:, 0] @ up):
        w_axis, h_axis = 0, 2
    else:
        w_axis, h_axis = 2, 0
    normal_axis = 1
    model.part_size = np.array([box.size[w_axis], box.size[normal_axis], box.size[h_axis]])
    if joint == "revolute":
        a = a + ((box.centre - a) @ u) * u
        model.range_value = float(np.degrees(np.nanmax(rel_states) - np.nanmin(rel_states)))
        model.state_min = float(np.degrees(np.nanmin(rel_states)))
        model.state_max = float(np.degrees(np.nanmax(rel_states)))
    else:
        a = box.centre.copy()
        model.range_value = float(np.nanmax(rel_states) - np.nanmin(rel_states))
        model.state_min = float(np.nanmin(rel_states))
        model.state_max = float(np.nanmax(rel_states))
    model.axis_point = a
    model.axis_dir = unit(u)
    model.box = box
    # a surface that moved with the part but lies outside it — the hand and arm pulling a drawer move with
    # it as one rigid body — is not part of it
    for tid in sorted(movable_ids - {ref.index}):
        t = tracks[tid]
        n_inside, known_obs = 0, 0
        for f, c in zip(t.frames, t.centres):
            st = rel_states[int(f)]
            if not np.isfinite(st):
                continue
            rot, trn = _part_transform(joint, u, a, float(st))
            known_obs += 1
            n_inside += bool(box.contains((rot.T @ (c - trn))[None], margin)[0])
        if known_obs and n_inside < 0.5 * known_obs:
            t.label = OTHER
            movable_ids.discard(tid)
    model.movable_tracks = sorted(movable_ids)
    model.states = rel_states
    model.key_frames = key
    model.canonical_frame = tb
    model.part_points = part_pts
    if verts:
        model.mesh_vertices = np.concatenate(verts)
        model.mesh_faces = np.concatenate(faces)
    model.timings_ms = {"classify": (t1 - t0) * 1e3, "joint": (t2 - t1) * 1e3, "box": (t3 - t2) * 1e3,
                        "mesh": (t4 - t3) * 1e3, **{f"step_{k}": v for k, v in ticks.items()}}
    return model


def _end_occluded(fd: FrameData, pts_world: np.ndarray, outward: np.ndarray, step_px: float = 8.0,
                  farther_mm: float = 10.0) -> bool:
    """Whether the part could go on beyond the end points ``pts_world`` in this frame without being seen:
    just beyond them (``step_px`` pixels' worth, at least 25 mm, along ``outward``) the depth is not
    clearly behind the part's plane (something nearer covers it, the part itself goes on, an occluder's
    shadow or edge holes leave no depth) for most of them, or the image ends there."""
    intr = fd.surfaces.intrinsics
    rng_mm = float(np.median(np.linalg.norm(pts_world - fd.translation, axis=1)))
    beyond = pts_world + max(25.0, step_px * rng_mm / intr.fx) * outward
    cam = transform_points(beyond, fd.rotation.T, -fd.rotation.T @ fd.translation)
    ok = cam[:, 2] > 1.0
    if not ok.any():
        return True
    u = np.round(intr.fx * cam[:, 0] / np.maximum(cam[:, 2], 1.0) + intr.cx).astype(int)
    v = np.round(intr.fy * cam[:, 1] / np.maximum(cam[:, 2], 1.0) + intr.cy).astype(int)
    inside = ok & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    if inside.mean() < 0.7:
        return True
    z = np.asarray(fd.depth_mm[v[inside], u[inside]], np.float64)
    # a seen end has what lies behind the part beyond it; the part's own depth there means it goes on
    # (a piece split off by an arm), a nearer one that something covers it, none that nobody knows
    behind = (z > 0) & np.isfinite(z) & (z > cam[inside, 2] + farther_mm)
    return bool(behind.mean() < 0.5)


def _union_of_views(box: Box, full_pix: dict[int, tuple[np.ndarray, np.ndarray]], frames: list[FrameData],
                    joint: str, u: np.ndarray, a: np.ndarray, pose_states: np.ndarray) -> Box:
    """The box's in-plane ends from the key frames one by one: each frame's half-density ends, and per
    end the median over the frames that saw it end (not those where a helper, an arm or the image border
    cut it off). A part seen partly in every view — one side hidden in some frames, the other in others —
    is the union of what the views saw; an end one view blurs does not stretch the box."""
    lo_hi = np.array([_robust_extent(box.local(np.concatenate([c for c, _ in full_pix.values()]))[:, 1])])
    ends: dict[tuple[int, int], list[float]] = {(k, s): [] for k in (0, 2) for s in (0, 1)}
    fallback: dict[tuple[int, int], list[float]] = {(k, s): [] for k in (0, 2) for s in (0, 1)}
    for f, (canon, _uv) in full_pix.items():
        if len(canon) < 200:
            continue
        q = box.local(canon)
        rot, tr = _part_transform(joint, u, a, pose_states[f])
        for k in (0, 2):
            lo, hi = _density_extent(q[:, k])
            for side, end in ((0, lo), (1, hi)):
                at_end = np.flatnonzero(np.abs(q[:, k] - end) <= 15.0)
                fallback[(k, side)].append(end)
                if len(at_end) < 10:
                    continue
                at_end = at_end[np.linspace(0, len(at_end) - 1, min(60, len(at_end))).astype(int)]
                outward = (1.0 if side else -1.0) * box.axes[:, k]
                world = transform_points(canon[at_end], rot, tr)
                if not _end_occluded(frames[f], world, rot @ outward):
                    ends[(k, side)].append(end)
    lo_hi_inplane = {}
    for key, vals in ends.items():
        pool = vals or fallback[key]
        if not pool:
            return box
        lo_hi_inplane[key] = float(np.median(pool)) if vals else (min(pool) if key[1] == 0 else max(pool))
    ext = np.array([[lo_hi_inplane[(0, 0)], lo_hi_inplane[(0, 1)]], lo_hi[0],
                    [lo_hi_inplane[(2, 0)], lo_hi_inplane[(2, 1)]]])
    if np.any(ext[:, 1] <= ext[:, 0]):
        return box
    return Box(box.centre + box.axes @ ext.mean(axis=1), box.axes, ext[:, 1] - ext[:, 0])


def _extend_prismatic_states(frames: list[FrameData], ref: Track, states: np.ndarray, u: np.ndarray,
                             normal: np.ndarray, trusted: np.ndarray, max_step_mm: float = 60.0,
                             max_spread_mm: float = 15.0) -> None:
    """Follow the front into the frames before and after its trusted observations (in place).

    A drawer front nearly flush with the cabinet merges with the cabinet's face while closed, so its
    track starts only once it stood out; a small front pulled far out may end up behind the hand and arm
    pulling it. Its interior points, moved along the slide, are projected into each earlier (later)
    frame; the measured depths there give the front plane's offset, hence the state, frame by frame
    until the points stop agreeing (occlusion, or the front left them). Points something covers (the
    arm, in front of the plane) are trimmed; most must agree.
    """
    cos = float(normal @ u)
    if abs(cos) < 0.5 or not trusted.any():
        return
    for obs, direction in ((int(np.argmax(trusted)), -1), (len(trusted) - 1 - int(np.argmax(trusted[::-1])), 1)):
        f0 = int(ref.frames[obs])
        s0 = states[f0]
        if not np.isfinite(s0):
            continue
        pts = frames[f0].to_out(ref.surfaces[obs].sample_mm)
        q = (pts - ref.centres[obs]) @ ref.axes[obs][:, :2]
        lim = 0.7 * np.max(np.abs(q), axis=0)
        pts = pts[np.all(np.abs(q) <= lim, axis=1)]
        if len(pts) < 20:
            continue
        s_cur = float(s0)
        for f in range(f0 + direction, -1 if direction < 0 else len(frames), direction):
            fd = frames[f]
            intr = fd.surfaces.intrinsics
            moved = pts + (s_cur - s0) * u
            cam = transform_points(moved, fd.rotation.T, -fd.rotation.T @ fd.translation)
            front = cam[:, 2] > 1.0
            uu = np.round(intr.fx * cam[:, 0] / np.maximum(cam[:, 2], 1.0) + intr.cx).astype(int)
            vv = np.round(intr.fy * cam[:, 1] / np.maximum(cam[:, 2], 1.0) + intr.cy).astype(int)
            ok = front & (uu >= 0) & (uu < intr.width) & (vv >= 0) & (vv < intr.height)
            if ok.sum() < 0.3 * len(pts):
                break
            zm = np.asarray(fd.depth_mm[vv[ok], uu[ok]], np.float64)
            good = (zm > 0) & np.isfinite(zm)
            if good.sum() < 0.3 * len(pts):
                break
            ray = np.stack([(uu[ok][good] - intr.cx) / intr.fx, (vv[ok][good] - intr.cy) / intr.fy,
                            np.ones(int(good.sum()))], axis=1) * zm[good][:, None]
            seen = fd.to_out(ray)
            d = project_on(seen - moved[ok][good], normal)
            med = float(np.median(d))
            near = np.abs(d - med) <= 2 * max_spread_mm
            if near.sum() < 0.3 * len(pts):
                break
            med = float(np.median(d[near]))
            spread = float(1.4826 * np.median(np.abs(d[near] - med)))
            step = med / cos
            if spread > max_spread_mm or abs(step) > max_step_mm:
                break
            s_cur += step
            states[f] = s_cur


def _beyond_hinge(pts: np.ndarray, a: np.ndarray, u: np.ndarray, box: Box, tol: float) -> np.ndarray:
    """Points more than ``tol`` past the hinge line (a, u), on the side away from the part's centre."""
    across = box.axes[:, 0] - (box.axes[:, 0] @ u) * u
    across = unit(across)
    side = 1.0 if float((box.centre - a) @ across) >= 0 else -1.0
    return side * project_on(pts - a, across) < -tol


def _grid_labels_at(fd: FrameData, uv: np.ndarray) -> np.ndarray:
    """The surface label of the grid pixel nearest to each full-resolution pixel (u, v)."""
    step = fd.surfaces.step
    lab = fd.surfaces.labels
    gy = np.minimum((uv[:, 1] + step // 2) // step, lab.shape[0] - 1)
    gx = np.minimum((uv[:, 0] + step // 2) // step, lab.shape[1] - 1)
    return lab[gy, gx]


def _trusted(t: Track, p: ModelingParams) -> bool:
    """A movable track whose normals and centres can carry the joint (long, large and planar)."""
    return len(t.frames) >= 8 and t.planarity <= p.max_planarity and t.f_area >= 0.5 * p.c_area_mm2


def _consistent_voxels(clouds: list[np.ndarray], states: list[float], voxel_mm: float,
                       near_axis: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """Per cloud, the points whose voxel is also occupied in another cloud. Points near a hinge axis
    (``near_axis`` masks) must recur in a cloud of a clearly different joint state (half the observed
    range away): there, background barely moves between close states and would pass."""
    vox = [np.floor(c / voxel_mm).astype(np.int64) for c in clouds]
    st = np.asarray(states, float)
    span = float(np.ptp(st)) if len(st) else 0.0
    lo = np.min([v.min(axis=0) for v in vox if len(v)], axis=0) if any(len(v) for v in vox) else np.zeros(3, int)
    hi = np.max([v.max(axis=0) for v in vox if len(v)], axis=0) if any(len(v) for v in vox) else np.zeros(3, int)
    dims = hi - lo + 1
    if int(np.prod(dims)) * len(vox) > 32_000_000:      # a cloud spread far: hash the voxels instead
        return _consistent_voxels_sparse(vox, st, span, near_axis)
    # the clouds lie in one box: a dense occupancy grid per cloud, one linear index per point
    keys = [((v[:, 0] - lo[0]) * dims[1] + (v[:, 1] - lo[1])) * dims[2] + (v[:, 2] - lo[2]) for v in vox]
    occupied = np.zeros((len(keys), int(np.prod(dims))), bool)
    for i, k in enumerate(keys):
        occupied[i, k] = True
    # in how many clouds each voxel is occupied: a point recurs when its voxel is in two or more
    n_clouds = occupied.sum(axis=0, dtype=np.int32)
    out = []
    for i, k in enumerate(keys):
        others = [j for j in range(len(keys)) if j != i]
        keep = n_clouds[k] >= 2
        if near_axis is not None and near_axis[i].any():
            far = [j for j in others if abs(st[j] - st[i]) >= 0.5 * span] or others
            near = near_axis[i]
            keep[near] = occupied[far][:, k[near]].any(axis=0)
        out.append(keep)
    return out


def _consistent_voxels_sparse(vox: list[np.ndarray], st: np.ndarray, span: float,
                              near_axis: list[np.ndarray] | None) -> list[np.ndarray]:
    """:func:`_consistent_voxels` with hashed voxel keys (clouds too spread out for a dense grid)."""
    keys = [(v[:, 0] * 1_000_003 + v[:, 1]) * 1_000_033 + v[:, 2] for v in vox]
    uniq = [np.unique(k) for k in keys]
    all_keys, n_clouds = np.unique(np.concatenate(uniq), return_counts=True)
    out = []
    for i, k in enumerate(keys):
        others = [j for j in range(len(keys)) if j != i]
        pos = np.minimum(np.searchsorted(all_keys, k), len(all_keys) - 1)
        keep = n_clouds[pos] >= 2
        if near_axis is not None and near_axis[i].any():
            far = [j for j in others if abs(st[j] - st[i]) >= 0.5 * span] or others
            near = near_axis[i]
            keep[near] = np.isin(k[near], np.unique(np.concatenate([uniq[j] for j in far])))
        out.append(keep)
    return out


def _label_table(fd: FrameData, wanted: np.ndarray) -> np.ndarray:
    """Lookup table grid label → bool from a per-label flag array (label 0 = unlabelled → False)."""
    n = int(fd.surfaces.labels.max()) + 1 if fd.surfaces.labels.size else 1
    table = np.zeros(max(n, len(wanted)), bool)
    table[: len(wanted)] = wanted
    return table


def _refine_prismatic(frames: list[FrameData], key: list[int], box: Box, u: np.ndarray, rel_states: np.ndarray,
                      tb: int, p: ModelingParams, margin: np.ndarray, part_labels: dict[int, np.ndarray]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Multi-view ICP (paper V-E): register each key frame's part cloud to the growing model; the
    registered translations refine the drawer's travel."""
    rng = np.random.default_rng(1)
    clouds: dict[int, np.ndarray] = {}
    # views spread over the travel: more of them add time, not information
    key = [key[int(i)] for i in np.unique(np.linspace(0, len(key) - 1, min(len(key), p.icp_views)).round())]
    for f in key:
        pts, idx = _grid_points(frames[f])
        canon = pts - u * rel_states[f]
        lab = frames[f].surfaces.labels.ravel()[idx]
        inside = box.contains(canon, margin) & _label_table(frames[f], part_labels[f])[lab]
        c = pts[inside]
        if len(c) > p.icp_points:
            c = c[rng.choice(len(c), p.icp_points, replace=False)]
        clouds[f] = c
    order = sorted(key, key=lambda f: abs(rel_states[f]))
    base = order[0]
    model_pts = clouds[base] - u * rel_states[base]
    shifts = {base: u * rel_states[base]}
    for f in order[1:]:
        init = u * rel_states[f]
        src = clouds[f] - init
        if len(src) < 50 or len(model_pts) < 50:
            shifts[f] = init
            continue
        tree = cKDTree(model_pts)
        rot, tr = _icp(src, tree, model_pts, p.icp_iterations, 40.0)
        if np.degrees(Rotation.from_matrix(rot).magnitude()) > 3 or np.linalg.norm(tr) > 60:
            shifts[f] = init          # ICP diverged: keep the surface-based estimate
            continue
        # canonical = rot @ (x - init) + tr  ⇒  x ≈ canonical + init - tr (small rotation)
        shifts[f] = init - tr
        model_pts = np.concatenate([model_pts, transform_points(src, rot, tr)])
        if len(model_pts) > 4 * p.icp_points:
            model_pts = model_pts[rng.choice(len(model_pts), 4 * p.icp_points, replace=False)]
    # the slide direction stays the surface fit's (point-to-point ICP on mostly planar clouds slides
    # sideways); the registration refines how far each key frame had moved along it
    out = rel_states.copy()
    for f in key:
        out[f] = float(shifts[f] @ u)
    if np.isfinite(out[tb]):
        out[np.isfinite(out)] -= out[tb]
    return u, out


def describe_model(model: ArticulatedModel) -> dict[str, Any]:
    """The JSON result keys of a successful model (mm, degrees, output frame)."""
    out: dict[str, Any] = {
        "mode": "articulated",
        "joint": model.joint,
        "axis_point_mm": [round(float(v), 1) for v in model.axis_point],
        "axis_dir": [round(float(v), 5) for v in model.axis_dir],
    }
    if model.joint == "revolute":
        out["range_deg"] = round(model.range_value, 2)
    else:
        out["range_mm"] = round(model.range_value, 1)
    out["part_size_mm"] = [round(float(v), 1) for v in model.part_size]
    out["movable_surfaces"] = len(model.movable_tracks)
    return out


__all__ = ["ArticulatedModel", "Box", "FrameData", "Intrinsics", "ModelingParams", "SegmentationParams",
           "describe_model", "model_part", "track_frames"]
