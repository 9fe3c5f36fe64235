"""Surface correspondence between consecutive frames (paper section III-B) and the surface tracking matrix
(section IV-A).

Descriptor: the shape context of a surface's contour points projected onto its fitted plane — a polar
histogram around the surface centre (``n_r`` radial cells out to r_max, the surface's own size, and
``n_theta`` angular cells) — whose votes are spread over the neighbouring cells in r–θ space
("marginalisation": each point votes into its cell and, with weights falling off with the distance from
the cell centre, into the adjacent ones). Similarity: cosine of two histograms, maximised over the
cyclic θ shift (the descriptor is not rotation invariant). Candidates are gated by centre distance,
r_max ratio and normal angle before comparison; frame-to-frame assignment is
``scipy.optimize.linear_sum_assignment`` on the similarity matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from headrig.modelers.articulated.surfaces import Surface


@dataclass(frozen=True, slots=True)
class MatchParams:
    """Descriptor size and the gates of the frame-to-frame matching."""

    n_r: int = 5
    n_theta: int = 12
    max_centre_jump_mm: float = 150.0     # (i) centres of one surface in consecutive frames
    max_centre_jump_rel: float = 0.5      #     … or this fraction of r_max, whichever is larger
    max_rmax_ratio: float = 1.6           # (ii) r_max of the two surfaces
    max_normal_change_deg: float = 35.0
    min_similarity: float = 0.6
    max_gap_frames: int = 2               # a track may miss this many frames and still continue


def shape_context(surface: Surface, params: MatchParams) -> tuple[np.ndarray, float]:
    """Unit-norm, r–θ-smoothed polar histogram of the contour on the surface's plane, and its r_max."""
    pts = surface.contour_mm - surface.centre_mm
    a = pts @ surface.axes[:, 0]
    b = pts @ surface.axes[:, 1]
    r = np.hypot(a, b)
    r_max = float(np.max(r)) if r.size else 0.0
    hist = np.zeros((params.n_r, params.n_theta))
    if r.size == 0 or r_max <= 0:
        return hist.ravel(), r_max
    fr = np.minimum(r / r_max, 0.999999) * params.n_r - 0.5          # continuous cell coordinates
    ft = (np.arctan2(b, a) % (2 * np.pi)) / (2 * np.pi) * params.n_theta - 0.5
    r0 = np.floor(fr).astype(int)
    t0 = np.floor(ft).astype(int)
    wr1 = fr - r0
    wt1 = ft - t0
    # bilinear votes: each point into the 4 cells around it, weighted by closeness (soft binning)
    for dr, wr in ((0, 1 - wr1), (1, wr1)):
        rr = np.clip(r0 + dr, 0, params.n_r - 1)
        for dt, wt in ((0, 1 - wt1), (1, wt1)):
            tt = (t0 + dt) % params.n_theta
            np.add.at(hist, (rr, tt), wr * wt)
    # marginalise over the neighbouring cells (discretisation error, Kinect noise, pose changes)
    hist = 0.5 * hist + 0.25 * (np.roll(hist, 1, axis=1) + np.roll(hist, -1, axis=1))
    padded = np.vstack([hist[:1], hist, hist[-1:]])
    hist = 0.5 * hist + 0.25 * (padded[:-2] + padded[2:])
    norm = np.linalg.norm(hist)
    return (hist / norm).ravel() if norm > 0 else hist.ravel(), r_max


def describe(surfaces: list[Surface], params: MatchParams) -> None:
    """Fill ``histogram`` and ``r_max_mm`` of every surface (in place)."""
    for s in surfaces:
        s.histogram, s.r_max_mm = shape_context(s, params)


def _shifted_stack(hists: np.ndarray, params: MatchParams) -> np.ndarray:
    """(n, n_theta shifts, n_r*n_theta): every cyclic θ shift of each histogram."""
    h = hists.reshape(len(hists), params.n_r, params.n_theta)
    return np.stack([np.roll(h, k, axis=2).reshape(len(hists), -1) for k in range(params.n_theta)], axis=1)


def similarity_matrix(prev: list[Surface], cur: list[Surface], params: MatchParams,
                      prev_centres: np.ndarray | None = None, cur_centres: np.ndarray | None = None,
                      prev_normals: np.ndarray | None = None, cur_normals: np.ndarray | None = None
                      ) -> np.ndarray:
    """Best-shift cosine similarity of every gated pair (0 where a gate rejects the pair).

    Centres / normals may be given in a common (world) frame; by default the surfaces' own are used.
    """
    n, m = len(prev), len(cur)
    sim = np.zeros((n, m))
    if n == 0 or m == 0:
        return sim
    pc = prev_centres if prev_centres is not None else np.array([s.centre_mm for s in prev])
    cc = cur_centres if cur_centres is not None else np.array([s.centre_mm for s in cur])
    pn = prev_normals if prev_normals is not None else np.array([s.normal for s in prev])
    cn = cur_normals if cur_normals is not None else np.array([s.normal for s in cur])
    pr = np.array([s.r_max_mm for s in prev])
    cr = np.array([s.r_max_mm for s in cur])
    dist = np.linalg.norm(pc[:, None, :] - cc[None, :, :], axis=2)
    gate_d = np.maximum(params.max_centre_jump_mm, params.max_centre_jump_rel * np.maximum.outer(pr, cr))
    ratio = np.maximum.outer(pr, cr) / np.maximum(np.minimum.outer(pr, cr), 1e-6)
    cos_n = pn @ cn.T
    ok = (dist <= gate_d) & (ratio <= params.max_rmax_ratio) & (
        cos_n >= np.cos(np.radians(params.max_normal_change_deg)))
    rows, cols = np.nonzero(ok)
    if rows.size == 0:
        return sim
    ph = np.array([s.histogram for s in prev])
    ch = np.array([s.histogram for s in cur])
    shifted = _shifted_stack(ch, params)                     # (m, shifts, bins)
    scores = np.einsum("pb,psb->ps", ph[rows], shifted[cols])
    sim[rows, cols] = scores.max(axis=1)
    return sim


def assign(sim: np.ndarray, min_similarity: float) -> list[tuple[int, int]]:
    """Optimal one-to-one matching maximising the total similarity; pairs below the floor dropped."""
    if sim.size == 0:
        return []
    r, c = linear_sum_assignment(sim, maximize=True)
    return [(int(i), int(j)) for i, j in zip(r, c) if sim[i, j] >= min_similarity]


@dataclass(slots=True)
class TrackingResult:
    """The surface tracking matrix: ``matrix[track, frame]`` = surface index in that frame, -1 = absent."""

    matrix: np.ndarray
    similarities: list[float]

    @property
    def n_tracks(self) -> int:
        return int(self.matrix.shape[0])

    def frames_of(self, track: int) -> np.ndarray:
        return np.flatnonzero(self.matrix[track] >= 0)


def track_surfaces(frames: list[list[Surface]], params: MatchParams,
                   centres: list[np.ndarray] | None = None, normals: list[np.ndarray] | None = None
                   ) -> TrackingResult:
    """Chain frame-to-frame assignments into tracks; a track bridges up to ``max_gap_frames`` misses.

    ``centres`` / ``normals``: per frame, the surfaces' centres and normals in a common frame (world).
    """
    n_frames = len(frames)
    track_of: list[np.ndarray] = []
    # active tracks: track id -> (frame, surface index)
    last: dict[int, tuple[int, int]] = {}
    rows: list[list[int]] = []
    sims: list[float] = []
    for f in range(n_frames):
        cur = frames[f]
        ids = np.full(len(cur), -1, int)
        active = [t for t, (lf, _) in last.items() if f - lf <= params.max_gap_frames + 1]
        if active and cur:
            prev_s = [frames[last[t][0]][last[t][1]] for t in active]
            pc = pn = None
            if centres is not None and normals is not None:
                pc = np.array([centres[last[t][0]][last[t][1]] for t in active])
                pn = np.array([normals[last[t][0]][last[t][1]] for t in active])
            sim = similarity_matrix(prev_s, cur, params, pc, centres[f] if centres is not None else None,
                                    pn, normals[f] if normals is not None else None)
            # prefer the most recent observation: a small penalty per missed frame
            age = np.array([f - last[t][0] - 1 for t in active], float)
            sim = sim - 0.02 * age[:, None] * (sim > 0)
            for i, j in assign(sim, params.min_similarity):
                ids[j] = active[i]
                sims.append(float(sim[i, j]))
        for j in range(len(cur)):
            if ids[j] < 0:
                ids[j] = len(rows)
                rows.append([])
            rows[ids[j]].append(f)
            last[int(ids[j])] = (f, j)
        track_of.append(ids)
    matrix = np.full((len(rows), n_frames), -1, int)
    for f, ids in enumerate(track_of):
        for j, t in enumerate(ids):
            matrix[t, f] = j
    return TrackingResult(matrix, sims)
