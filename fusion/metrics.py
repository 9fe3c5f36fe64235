"""Trajectory evaluation: ATE, RPE and KITTI-style drift, plus TUM / KITTI / EuRoC trajectory files.

Pure numpy (the closed-form alignment is Umeyama's SVD solution). The definitions follow the usual
tools so numbers can be compared with published ones:

* **ATE** (absolute trajectory error): estimate aligned onto the reference by a rigid (SE(3)) or
  similarity (Sim(3)) Umeyama fit of the associated positions, then per-pose position error
  ``|p_ref - p_est|``; the rotation error is the angle of ``R_est⁻¹ R_ref``.
* **RPE** (relative pose error) over pairs ``(i, j)``: ``E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`` with ``Q`` the
  reference and ``P`` the estimate (TUM RGB-D benchmark definition); pairs are ``delta`` frames, metres
  of path or seconds apart. Invariant to a rigid alignment of the estimate.
* **KITTI drift** (odometry devkit definition): for every ``step``-th frame and every segment length
  ``L``, the first frame whose reference path length exceeds ``L`` ends the segment; translational
  error ``|t(E)|/L`` and rotational error ``angle(E)/L`` are averaged over all segments.

Times are integer nanoseconds (``stamps_ns``); files in seconds are parsed digit-exactly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "AlignmentResult",
    "ErrorStats",
    "Trajectory",
    "associate",
    "associate_interpolated",
    "ate",
    "default_segment_lengths",
    "error_stats",
    "evaluate",
    "interpolate_at",
    "kitti_drift",
    "read_euroc_csv",
    "read_kitti",
    "read_trajectory",
    "read_tum",
    "rpe",
    "umeyama",
    "write_tum",
]


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Poses ``T_world_body`` at ``stamps_ns``: positions N×3 (m), quaternions N×4 ``(x, y, z, w)``."""

    stamps_ns: np.ndarray
    positions_m: np.ndarray
    quats_xyzw: np.ndarray

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        pos = np.asarray(self.positions_m, dtype=float).reshape(-1, 3)
        quats = np.asarray(self.quats_xyzw, dtype=float).reshape(-1, 4)
        if not (len(stamps) == len(pos) == len(quats)):
            raise ValueError(
                f"trajectory arrays must have one row per pose: {len(stamps)} stamps, {len(pos)} positions, "
                f"{len(quats)} quaternions")
        norms = np.linalg.norm(quats, axis=1)
        if len(quats) and (not np.all(np.isfinite(norms)) or np.any(norms < 1e-9)):
            raise ValueError("trajectory has a zero or non-finite quaternion")
        object.__setattr__(self, "stamps_ns", stamps)
        object.__setattr__(self, "positions_m", pos)
        object.__setattr__(self, "quats_xyzw", quats / norms[:, None] if len(quats) else quats)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @property
    def stamps_s(self) -> np.ndarray:
        return self.stamps_ns.astype(np.float64) * 1e-9

    @property
    def rotations(self) -> Rotation:
        return Rotation.from_quat(self.quats_xyzw)

    def matrices(self) -> np.ndarray:
        """N×4×4 homogeneous poses."""
        out = np.tile(np.eye(4), (len(self), 1, 1))
        if len(self):
            out[:, :3, :3] = self.rotations.as_matrix()
            out[:, :3, 3] = self.positions_m
        return out

    @staticmethod
    def from_matrices(stamps_ns: Iterable[int], matrices: np.ndarray) -> Trajectory:
        m = np.asarray(matrices, dtype=float).reshape(-1, 4, 4)
        quats = Rotation.from_matrix(_orthonormalize(m[:, :3, :3])).as_quat() if len(m) else np.zeros((0, 4))
        return Trajectory(np.asarray(list(stamps_ns), dtype=np.int64), m[:, :3, 3], quats)

    def subset(self, indices: np.ndarray | Sequence[int]) -> Trajectory:
        idx = np.asarray(indices, dtype=np.int64)
        return Trajectory(self.stamps_ns[idx], self.positions_m[idx], self.quats_xyzw[idx])

    def path_lengths_m(self) -> np.ndarray:
        """Cumulative path length at each pose (0 at the first)."""
        if len(self) == 0:
            return np.zeros(0)
        steps = np.linalg.norm(np.diff(self.positions_m, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    def transformed(self, rotation: np.ndarray, translation: np.ndarray, scale: float = 1.0) -> Trajectory:
        """``x ↦ s R x + t`` applied to the poses (rotation on the left of each orientation)."""
        pos = scale * self.positions_m @ np.asarray(rotation).T + np.asarray(translation)
        rot = Rotation.from_matrix(rotation) * self.rotations
        return Trajectory(self.stamps_ns, pos, rot.as_quat())


def _orthonormalize(rotations: np.ndarray) -> np.ndarray:
    """Nearest proper rotation of each 3×3 (files store rotations rounded to a few digits)."""
    u, _, vt = np.linalg.svd(rotations)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return u @ vt


# --------------------------------------------------------------------------- file formats


def _seconds_to_ns(token: str) -> int:
    """Decimal seconds (``1305031102.160407``, ``1.403715529112143517e+09``) → integer ns, digit-exact."""
    token = token.strip()
    if "e" in token.lower() or "E" in token:
        return round(float(token) * 1e9)
    negative = token.startswith("-")
    whole, _, frac = token.lstrip("+-").partition(".")
    frac = (frac + "000000000")[:9]
    value = int(whole or "0") * 1_000_000_000 + int(frac or "0")
    return -value if negative else value


def _ns_to_seconds_text(ns: int) -> str:
    sign = "-" if ns < 0 else ""
    whole, frac = divmod(abs(int(ns)), 1_000_000_000)
    return f"{sign}{whole}.{frac:09d}"


def _data_lines(path: Path) -> list[tuple[int, list[str]]]:
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#") or text.startswith("%"):
            continue
        rows.append((number, text.replace(",", " ").split()))
    return rows


def read_tum(path: str | Path) -> Trajectory:
    """TUM format: ``timestamp_s tx ty tz qx qy qz qw`` per line (``#`` comments allowed)."""
    p = Path(path)
    stamps, values = [], []
    for number, tokens in _data_lines(p):
        if len(tokens) != 8:
            raise ValueError(f"{p}:{number}: TUM line needs 8 numbers (t x y z qx qy qz qw), found {len(tokens)}")
        try:
            stamps.append(_seconds_to_ns(tokens[0]))
            values.append([float(v) for v in tokens[1:]])
        except ValueError as exc:
            raise ValueError(f"{p}:{number}: not a number in TUM line: {exc}") from None
    arr = np.asarray(values, dtype=float).reshape(-1, 7)
    return Trajectory(np.asarray(stamps, dtype=np.int64), arr[:, :3], arr[:, 3:])


def write_tum(path: str | Path, trajectory: Trajectory, header: str | None = None) -> None:
    """Write TUM format (seconds with 9 decimals, positions in m, quaternion x y z w)."""
    lines: list[str] = []
    if header:
        lines.extend(f"# {h}" for h in header.splitlines())
    for ns, pos, q in zip(trajectory.stamps_ns, trajectory.positions_m, trajectory.quats_xyzw):
        numbers = " ".join(f"{v:.9f}" for v in (*pos, *q))
        lines.append(f"{_ns_to_seconds_text(int(ns))} {numbers}")
    Path(path).write_text("\n".join(lines) + "\n")


def read_kitti(path: str | Path, times_path: str | Path | None = None) -> Trajectory:
    """KITTI odometry poses: 12 numbers per line (3×4 row-major). Stamps from ``times_path`` (s per line),
    else the frame index in seconds (so association by stamp pairs frame *i* with frame *i*)."""
    p = Path(path)
    rows = []
    for number, tokens in _data_lines(p):
        if len(tokens) != 12:
            raise ValueError(f"{p}:{number}: KITTI line needs 12 numbers (3×4 pose), found {len(tokens)}")
        rows.append([float(v) for v in tokens])
    m = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        m[:, :3, :] = np.asarray(rows, dtype=float).reshape(-1, 3, 4)
    if times_path is not None:
        stamps = [_seconds_to_ns(t[0]) for _, t in _data_lines(Path(times_path))]
        if len(stamps) != len(m):
            raise ValueError(f"{times_path}: {len(stamps)} times for {len(m)} poses in {p}")
    else:
        stamps = [i * 1_000_000_000 for i in range(len(m))]
    return Trajectory.from_matrices(stamps, m)


def read_euroc_csv(path: str | Path) -> Trajectory:
    """EuRoC ground truth csv: ``t_ns, px, py, pz, qw, qx, qy, qz, ...`` (extra columns ignored)."""
    p = Path(path)
    stamps, values = [], []
    for number, tokens in _data_lines(p):
        if len(tokens) < 8:
            raise ValueError(f"{p}:{number}: EuRoC line needs at least 8 columns, found {len(tokens)}")
        stamps.append(int(tokens[0]))
        values.append([float(v) for v in tokens[1:8]])
    arr = np.asarray(values, dtype=float).reshape(-1, 7)
    quats_xyzw = arr[:, [4, 5, 6, 3]]
    return Trajectory(np.asarray(stamps, dtype=np.int64), arr[:, :3], quats_xyzw)


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a TUM, KITTI or EuRoC-csv trajectory, recognised by its first data line."""
    p = Path(path)
    rows = _data_lines(p)
    if not rows:
        raise ValueError(f"{p}: no poses in the file")
    _, first = rows[0]
    if len(first) == 8:
        return read_tum(p)
    if len(first) == 12:
        return read_kitti(p)
    if len(first) >= 8 and first[0].isdigit() and len(first[0]) >= 16:
        return read_euroc_csv(p)
    raise ValueError(
        f"{p}: cannot tell the format: first line has {len(first)} columns (TUM has 8, KITTI 12, EuRoC csv ≥ 8 "
        "with integer ns stamps)")


# --------------------------------------------------------------------------- association and alignment


def associate(reference: Trajectory, estimate: Trajectory, max_diff_ns: int = 10_000_000,
              offset_ns: int = 0) -> tuple[Trajectory, Trajectory]:
    """Pair poses by nearest stamp within ``max_diff_ns``: every pose of the shorter trajectory takes the
    nearest pose of the longer one (``offset_ns`` is added to the estimate's stamps). Returns the two
    associated sub-trajectories, row *k* of one matching row *k* of the other."""
    est_stamps = estimate.stamps_ns + int(offset_ns)
    ref_stamps = reference.stamps_ns
    est_is_longer = len(estimate) > len(reference)
    short, long_ = (ref_stamps, est_stamps) if est_is_longer else (est_stamps, ref_stamps)
    if len(short) == 0 or len(long_) == 0:
        return reference.subset([]), estimate.subset([])
    order = np.argsort(long_, kind="stable")
    sorted_long = long_[order]
    pos = np.searchsorted(sorted_long, short)
    lo = np.clip(pos - 1, 0, len(sorted_long) - 1)
    hi = np.clip(pos, 0, len(sorted_long) - 1)
    d_lo = np.abs(short - sorted_long[lo])
    d_hi = np.abs(sorted_long[hi] - short)
    nearest = np.where(d_hi < d_lo, hi, lo)
    diff = np.minimum(d_lo, d_hi)
    keep = diff <= max_diff_ns
    short_idx = np.nonzero(keep)[0]
    long_idx = order[nearest[keep]]
    if est_is_longer:
        return reference.subset(short_idx), estimate.subset(long_idx)
    return reference.subset(long_idx), estimate.subset(short_idx)


def interpolate_at(reference: Trajectory, stamps_ns: np.ndarray, max_gap_ns: int = 100_000_000
                   ) -> tuple[Trajectory, np.ndarray]:
    """The reference pose at each of ``stamps_ns`` by interpolation (slerp + linear) between the two
    reference poses around it, if they are at most ``max_gap_ns`` apart (an exact stamp match needs no
    gap). Returns the interpolated trajectory and the mask of the stamps it covers."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    ref_t = reference.stamps_ns
    if len(ref_t) == 0 or len(stamps) == 0:
        return reference.subset([]), np.zeros(len(stamps), bool)
    order = np.argsort(ref_t, kind="stable")
    ref_t = ref_t[order]
    hi = np.clip(np.searchsorted(ref_t, stamps, side="left"), 0, len(ref_t) - 1)
    exact = ref_t[hi] == stamps
    lo = np.clip(hi - 1, 0, len(ref_t) - 1)
    inside = (stamps >= ref_t[0]) & (stamps <= ref_t[-1])
    bracket = inside & ~exact & (hi > 0) & ((ref_t[hi] - ref_t[lo]) <= max_gap_ns)
    ok = exact | bracket
    idx_lo = np.where(exact, hi, lo)[ok]
    idx_hi = hi[ok]
    t = stamps[ok]
    span = (ref_t[idx_hi] - ref_t[idx_lo]).astype(np.float64)
    a = np.where(span > 0, (t - ref_t[idx_lo]) / np.where(span > 0, span, 1.0), 0.0)
    pos = reference.positions_m[order]
    quats = reference.quats_xyzw[order]
    p = (1 - a)[:, None] * pos[idx_lo] + a[:, None] * pos[idx_hi]
    r0 = Rotation.from_quat(quats[idx_lo])
    r1 = Rotation.from_quat(quats[idx_hi])
    rot = r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * a[:, None])
    return Trajectory(t, p, rot.as_quat()), ok


def associate_interpolated(reference: Trajectory, estimate: Trajectory, max_gap_ns: int = 100_000_000,
                           offset_ns: int = 0) -> tuple[Trajectory, Trajectory]:
    """Pair every estimated pose with the reference *interpolated* at its stamp (plus ``offset_ns``).

    Right when the reference is denser than the estimate (a 100 Hz ground truth against 30 Hz odometry):
    nearest-stamp association would compare poses up to half a reference period apart, which at a head
    turn of 200 °/s is a whole degree.
    """
    ref, ok = interpolate_at(reference, estimate.stamps_ns + int(offset_ns), max_gap_ns)
    est = estimate.subset(np.flatnonzero(ok))
    return Trajectory(est.stamps_ns, ref.positions_m, ref.quats_xyzw), est


@dataclass(frozen=True)
class AlignmentResult:
    """``y ≈ scale · rotation · x + translation``."""

    rotation: np.ndarray
    translation: np.ndarray
    scale: float = 1.0


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = False,
            weights: np.ndarray | None = None) -> AlignmentResult:
    """Least-squares similarity/rigid transform mapping ``source`` (N×3) onto ``target`` (Umeyama 1991).

    The SVD of the cross-covariance with the determinant correction, so the rotation is always proper.
    """
    x = np.asarray(source, dtype=float)
    y = np.asarray(target, dtype=float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"umeyama needs two N×3 arrays of the same shape, found {x.shape} and {y.shape}")
    if len(x) < 3:
        raise ValueError(f"umeyama needs at least 3 point pairs, found {len(x)}")
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    mx = w @ x
    my = w @ y
    xc, yc = x - mx, y - my
    cov = (yc * w[:, None]).T @ xc
    u, d, vt = np.linalg.svd(cov)
    s = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2] = -1.0
    rotation = u @ np.diag(s) @ vt
    scale = 1.0
    if with_scale:
        var_x = float(w @ np.sum(xc * xc, axis=1))
        if var_x <= 0:
            raise ValueError("umeyama: source points are all identical; scale is undefined")
        scale = float(np.sum(d * s) / var_x)
    translation = my - scale * rotation @ mx
    return AlignmentResult(rotation, translation, scale)


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class ErrorStats:
    """Summary of a vector of errors (the same fields evo reports)."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    count: int

    def as_dict(self) -> dict[str, float | int]:
        return {"rmse": self.rmse, "mean": self.mean, "median": self.median, "std": self.std,
                "min": self.min, "max": self.max, "count": self.count}


def error_stats(errors: np.ndarray) -> ErrorStats:
    e = np.asarray(errors, dtype=float).reshape(-1)
    if len(e) == 0:
        nan = float("nan")
        return ErrorStats(nan, nan, nan, nan, nan, nan, 0)
    return ErrorStats(float(np.sqrt(np.mean(e * e))), float(np.mean(e)), float(np.median(e)),
                      float(np.std(e)), float(np.min(e)), float(np.max(e)), len(e))


def _rotation_angles(rot: np.ndarray) -> np.ndarray:
    """Angle (rad) of each 3×3 rotation, from the trace (as the KITTI devkit does), clipped to [-1, 1]."""
    trace = np.trace(rot, axis1=-2, axis2=-1)
    return np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))


def _relative(poses: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``inv(T_i) T_j`` for index arrays (N×4×4 poses)."""
    return np.linalg.inv(poses[i]) @ poses[j]


# --------------------------------------------------------------------------- ATE


@dataclass(frozen=True)
class AteResult:
    translation_m: ErrorStats
    rotation_deg: ErrorStats
    alignment: AlignmentResult | None
    errors_m: np.ndarray = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"translation_m": self.translation_m.as_dict(),
                               "rotation_deg": self.rotation_deg.as_dict()}
        if self.alignment is not None:
            out["alignment_scale"] = self.alignment.scale
        return out


def ate(reference: Trajectory, estimate: Trajectory, align: str = "se3",
        n_to_align: int | None = None) -> AteResult:
    """Absolute trajectory error of associated trajectories (same length, row *k* ↔ row *k*).

    ``align``: ``"se3"`` (rigid Umeyama, the right choice for metric stereo), ``"sim3"`` (also scale: it
    hides scale errors, use only as a diagnostic), ``"origin"`` (first poses made equal) or ``"none"``.
    """
    if len(reference) != len(estimate):
        raise ValueError(f"ATE needs associated trajectories of equal length, found {len(reference)} and "
                         f"{len(estimate)} (call associate() first)")
    if len(reference) == 0:
        raise ValueError("ATE: no associated poses")
    alignment: AlignmentResult | None = None
    est = estimate
    if align in ("se3", "sim3"):
        n = len(estimate) if n_to_align is None else min(n_to_align, len(estimate))
        alignment = umeyama(estimate.positions_m[:n], reference.positions_m[:n], with_scale=(align == "sim3"))
        est = estimate.transformed(alignment.rotation, alignment.translation, alignment.scale)
    elif align == "origin":
        t_ref0 = reference.matrices()[0]
        t_est0 = estimate.matrices()[0]
        delta = t_ref0 @ np.linalg.inv(t_est0)
        alignment = AlignmentResult(delta[:3, :3], delta[:3, 3], 1.0)
        est = estimate.transformed(alignment.rotation, alignment.translation)
    elif align != "none":
        raise ValueError(f"align must be 'se3', 'sim3', 'origin' or 'none', found {align!r}")
    errors = np.linalg.norm(reference.positions_m - est.positions_m, axis=1)
    rel = (est.rotations.inv() * reference.rotations).magnitude()
    return AteResult(error_stats(errors), error_stats(np.degrees(rel)), alignment, errors)


# --------------------------------------------------------------------------- RPE


def _pairs_by_frames(n: int, delta: int, all_pairs: bool) -> tuple[np.ndarray, np.ndarray]:
    if delta < 1:
        raise ValueError(f"RPE delta in frames must be ≥ 1, found {delta}")
    if all_pairs:
        i = np.arange(0, max(n - delta, 0))
        return i, i + delta
    ids = np.arange(0, n, delta)
    return ids[:-1], ids[1:]


def _pairs_by_distance(positions: np.ndarray, delta_m: float, all_pairs: bool,
                       tol_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``delta_m`` of path apart. Consecutive mode starts a new pair each time the path travelled
    since the last pair start reaches ``delta_m``; all-pairs mode takes, for every start, the later pose
    whose path distance is closest to ``delta_m`` (within ``tol_m``)."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    if all_pairs:
        dist = np.concatenate([[0.0], np.cumsum(steps)])
        starts, ends = [], []
        for i in range(len(dist) - 1):
            ahead = dist[i + 1:] - dist[i]
            k = int(np.argmin(np.abs(ahead - delta_m)))
            if abs(ahead[k] - delta_m) <= tol_m:
                starts.append(i)
                ends.append(i + 1 + k)
        return np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64)
    ids = [0]
    travelled = 0.0
    for k, step in enumerate(steps, start=1):
        travelled += float(step)
        if travelled >= delta_m:
            ids.append(k)
            travelled = 0.0
    arr = np.asarray(ids, dtype=np.int64)
    return arr[:-1], arr[1:]


def _pairs_by_time(stamps_ns: np.ndarray, delta_ns: int, all_pairs: bool,
                   tol_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``delta_ns`` apart: for each start the nearest later stamp to ``t + delta`` (within
    ``tol_ns``); consecutive mode chains the pairs end to start."""
    if delta_ns <= 0:
        raise ValueError(f"RPE delta in seconds must be > 0, found {delta_ns * 1e-9}")
    target = stamps_ns + delta_ns
    pos = np.clip(np.searchsorted(stamps_ns, target), 1, len(stamps_ns) - 1) if len(stamps_ns) > 1 else None
    if pos is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    nearest = np.where(np.abs(stamps_ns[pos] - target) < np.abs(stamps_ns[pos - 1] - target), pos, pos - 1)
    ok = (np.abs(stamps_ns[nearest] - target) <= tol_ns) & (nearest > np.arange(len(stamps_ns)))
    if all_pairs:
        starts = np.nonzero(ok)[0]
        return starts, nearest[starts]
    starts_list, ends_list = [], []
    i = 0
    while i < len(stamps_ns) and ok[i]:
        starts_list.append(i)
        ends_list.append(int(nearest[i]))
        i = int(nearest[i])
    return np.asarray(starts_list, dtype=np.int64), np.asarray(ends_list, dtype=np.int64)


@dataclass(frozen=True)
class RpeResult:
    translation_m: ErrorStats
    rotation_deg: ErrorStats
    delta: float
    unit: str

    def as_dict(self) -> dict[str, Any]:
        return {"delta": self.delta, "unit": self.unit, "translation_m": self.translation_m.as_dict(),
                "rotation_deg": self.rotation_deg.as_dict()}


def rpe(reference: Trajectory, estimate: Trajectory, delta: float = 1, unit: str = "frames",
        all_pairs: bool = False, pairs_from_reference: bool = False, tol: float | None = None) -> RpeResult:
    """Relative pose error of associated trajectories over pairs ``delta`` apart.

    ``unit``: ``"frames"``, ``"m"`` (path length, measured on the estimate unless
    ``pairs_from_reference``) or ``"s"``. ``tol`` is the accepted mismatch for all-pairs metres mode
    (default 10 % of ``delta``) and seconds mode (default half a median frame period).
    """
    if len(reference) != len(estimate):
        raise ValueError(f"RPE needs associated trajectories of equal length, found {len(reference)} and "
                         f"{len(estimate)} (call associate() first)")
    basis = reference if pairs_from_reference else estimate
    if unit == "frames":
        i, j = _pairs_by_frames(len(basis), int(delta), all_pairs)
    elif unit == "m":
        i, j = _pairs_by_distance(basis.positions_m, float(delta), all_pairs,
                                  0.1 * float(delta) if tol is None else tol)
    elif unit == "s":
        period = int(np.median(np.diff(basis.stamps_ns))) if len(basis) > 1 else 0
        tol_ns = period // 2 if tol is None else round(tol * 1e9)
        i, j = _pairs_by_time(basis.stamps_ns, round(float(delta) * 1e9), all_pairs, tol_ns)
    else:
        raise ValueError(f"RPE unit must be 'frames', 'm' or 's', found {unit!r}")
    if len(i) == 0:
        empty = error_stats(np.zeros(0))
        return RpeResult(empty, empty, float(delta), unit)
    q = reference.matrices()
    p = estimate.matrices()
    err = np.linalg.inv(_relative(q, i, j)) @ _relative(p, i, j)
    t_err = np.linalg.norm(err[:, :3, 3], axis=1)
    r_err = np.degrees(_rotation_angles(err[:, :3, :3]))
    return RpeResult(error_stats(t_err), error_stats(r_err), float(delta), unit)


# --------------------------------------------------------------------------- KITTI drift


KITTI_SEGMENT_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)


def default_segment_lengths(path_length_m: float) -> tuple[float, ...]:
    """KITTI's eight segment lengths (100 … 800 m) scaled to a shorter path.

    The step is the largest of 1, 2, 5 × 10^k not above a tenth of the path (so the longest segment is at
    most 80 % of it), capped at KITTI's 100 m: a 20 m walk gets 2, 4, …, 16 m.
    """
    if path_length_m <= 0:
        return ()
    target = min(path_length_m / 10.0, 100.0)
    exponent = math.floor(math.log10(target))
    step = 10.0 ** exponent
    for mult in (5.0, 2.0, 1.0):
        if mult * 10.0 ** exponent <= target + 1e-12:
            step = mult * 10.0 ** exponent
            break
    return tuple(step * k for k in range(1, 9))


@dataclass(frozen=True)
class DriftResult:
    """KITTI-style drift: mean translational error in % of segment length, rotational in deg/m."""

    translation_pct: float
    rotation_deg_per_m: float
    segment_lengths_m: tuple[float, ...]
    segments: int
    per_length: dict[float, tuple[float, float, int]]

    def as_dict(self) -> dict[str, Any]:
        return {
            "translation_pct": self.translation_pct,
            "rotation_deg_per_m": self.rotation_deg_per_m,
            "segment_lengths_m": list(self.segment_lengths_m),
            "segments": self.segments,
            "per_length": {f"{k:g}": {"translation_pct": v[0], "rotation_deg_per_m": v[1], "segments": v[2]}
                           for k, v in self.per_length.items()},
        }


def kitti_drift(reference: Trajectory, estimate: Trajectory,
                segment_lengths_m: Sequence[float] | None = None, step_frames: int = 10) -> DriftResult:
    """KITTI odometry devkit drift of associated trajectories (segments measured on the reference path).

    Default lengths: :func:`default_segment_lengths` of the reference path (KITTI's 100 … 800 m for paths
    of 1 km and more).
    """
    if len(reference) != len(estimate):
        raise ValueError(f"drift needs associated trajectories of equal length, found {len(reference)} and "
                         f"{len(estimate)} (call associate() first)")
    dist = reference.path_lengths_m()
    lengths = tuple(float(v) for v in (
        segment_lengths_m if segment_lengths_m is not None else default_segment_lengths(
            float(dist[-1]) if len(dist) else 0.0)))
    q = reference.matrices()
    p = estimate.matrices()
    firsts = np.arange(0, len(dist), max(1, int(step_frames)))
    t_all: list[np.ndarray] = []
    r_all: list[np.ndarray] = []
    per_length: dict[float, tuple[float, float, int]] = {}
    for length in lengths:
        # first frame l with dist[l] > dist[f] + L (devkit: strictly greater)
        last = np.searchsorted(dist, dist[firsts] + length, side="right")
        ok = last < len(dist)
        f, lst = firsts[ok], last[ok]
        if len(f) == 0:
            per_length[length] = (float("nan"), float("nan"), 0)
            continue
        err = np.linalg.inv(_relative(p, f, lst)) @ _relative(q, f, lst)
        t_err = np.linalg.norm(err[:, :3, 3], axis=1) / length
        r_err = _rotation_angles(err[:, :3, :3]) / length
        t_all.append(t_err)
        r_all.append(r_err)
        per_length[length] = (float(100 * t_err.mean()), float(np.degrees(r_err.mean())), len(f))
    if not t_all:
        return DriftResult(float("nan"), float("nan"), lengths, 0, per_length)
    t_cat = np.concatenate(t_all)
    r_cat = np.concatenate(r_all)
    return DriftResult(float(100 * t_cat.mean()), float(np.degrees(r_cat.mean())), lengths, len(t_cat),
                       per_length)


# --------------------------------------------------------------------------- everything at once


def evaluate(reference: Trajectory, estimate: Trajectory, max_diff_ns: int = 10_000_000,
             align: str = "se3", segment_lengths_m: Sequence[float] | None = None,
             rpe_delta_m: float = 1.0, rpe_delta_s: float = 1.0, sync: str = "interpolate",
             max_gap_ns: int = 100_000_000) -> dict[str, Any]:
    """The project's standard report: association, ATE, RPE per metre and per second, KITTI drift.

    ``sync``: ``"interpolate"`` (the reference interpolated at each estimate stamp, between reference poses
    at most ``max_gap_ns`` apart) or ``"nearest"`` (nearest stamp within ``max_diff_ns``, as evo does).
    """
    if sync == "interpolate":
        ref, est = associate_interpolated(reference, estimate, max_gap_ns=max_gap_ns)
        why = f"a reference pose on each side within {max_gap_ns * 1e-6:g} ms"
    elif sync == "nearest":
        ref, est = associate(reference, estimate, max_diff_ns=max_diff_ns)
        why = f"a reference pose within {max_diff_ns * 1e-6:g} ms"
    else:
        raise ValueError(f"sync must be 'interpolate' or 'nearest', found {sync!r}")
    if len(ref) < 3:
        raise ValueError(
            f"only {len(ref)} of {len(estimate)} estimated poses have {why} "
            f"(estimate {_span(estimate)}, reference {_span(reference)})")
    ate_result = ate(ref, est, align=align)
    rpe_m = rpe(ref, est, rpe_delta_m, "m", all_pairs=True, pairs_from_reference=True)
    rpe_s = rpe(ref, est, rpe_delta_s, "s", all_pairs=True)
    drift = kitti_drift(ref, est, segment_lengths_m, step_frames=1)
    path = ref.path_lengths_m()
    return {
        "poses": {"estimate": len(estimate), "reference": len(reference), "associated": len(ref)},
        "sync": sync,
        "duration_s": float((ref.stamps_ns[-1] - ref.stamps_ns[0]) * 1e-9),
        "path_length_m": float(path[-1]),
        "ate": {"align": align, **ate_result.as_dict()},
        "rpe_per_m": rpe_m.as_dict(),
        "rpe_per_s": rpe_s.as_dict(),
        "drift": drift.as_dict(),
    }


def _span(traj: Trajectory) -> str:
    if len(traj) == 0:
        return "empty"
    return f"{traj.stamps_ns[0] * 1e-9:.3f}…{traj.stamps_ns[-1] * 1e-9:.3f} s"
