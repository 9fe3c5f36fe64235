"""Laser scans as rays in the world frame: pose lookup, per-beam motion correction, scan-plane classes.

A URG-04LX sweeps its 240° in ~67 ms; a wearer turning at 45°/s turns 3° meanwhile, which moves a point
5 m away by 26 cm. So every beam gets its own pose: the laser's world pose is looked up at the first and the
last beam of each scan (one vectorised :meth:`TransformBuffer.lookup_many` call for all scans) and
interpolated per beam (slerp + linear).

Poses come from ``context.transforms`` (``world`` → … → laser frame). A log with no world pose but an IMU
that reports its orientation still works for the levelled, oriented geometry: the rotation then comes from
the IMU (gravity + magnetic azimuth), the position is unknown and held at the world origin; results say so
(``pose_source``).

Which laser is which is decided by the scan plane's orientation in the world, so a bag from another rig
works: a scan whose plane normal is within 30° of vertical is *horizontal* (room walls), any other is
*vertical/tilted* (door lintel, table top). The frame names ``laser_horizontal``/``laser_vertical`` are used
only when no pose is known.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from headrig.fusion.transforms import TransformBuffer
from headrig.messages import ImuSample, LaserScan, MagneticField
from headrig.modelers.lines import range_sigma_mm

WORLD = "world"
HEAD = "head"
LASER_HORIZONTAL = "laser_horizontal"
LASER_VERTICAL = "laser_vertical"


class PoseUnavailable(LookupError):
    """No world pose for a laser frame at the scans' times (neither transforms nor IMU orientation)."""


@dataclass(eq=False)
class ScanRays:
    """Every beam of a set of scans from one laser, in the world frame (mm).

    Flat per-beam arrays (length N over all scans); ``scan`` indexes the per-scan arrays.
    """

    frame_id: str
    scan_stamps_ns: np.ndarray          # S
    scan: np.ndarray                    # N  scan index of each beam
    beam: np.ndarray                    # N  beam index within its scan
    angle_rad: np.ndarray               # N  beam angle in the laser frame
    range_mm: np.ndarray                # N  float, REP-117 specials kept
    origin_mm: np.ndarray               # N×3 laser position at the beam's time
    direction: np.ndarray               # N×3 unit beam direction
    start_rotation: np.ndarray          # S×3×3 laser→world rotation at each scan's first beam
    start_origin_mm: np.ndarray         # S×3
    pose_source: str
    range_max_mm: np.ndarray            # S

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.range_mm)

    @property
    def no_return(self) -> np.ndarray:
        """Beams that saw nothing within range (+inf): free space along the whole beam up to range_max."""
        return np.isposinf(self.range_mm)

    def points_mm(self, mask: np.ndarray | None = None) -> np.ndarray:
        m = self.valid if mask is None else mask
        return self.origin_mm[m] + self.range_mm[m, None] * self.direction[m]

    def sigma_mm(self) -> np.ndarray:
        return range_sigma_mm(np.where(np.isfinite(self.range_mm), self.range_mm, 0.0))

    @property
    def scan_count(self) -> int:
        return len(self.scan_stamps_ns)

    def plane_normals(self) -> np.ndarray:
        """S×3 world normal of each scan's plane (the laser's z axis)."""
        return self.start_rotation[:, :, 2]

    def select(self, scans: np.ndarray) -> ScanRays:
        """The subset of scans ``scans`` (indices, increasing), renumbered 0..k-1."""
        scans = np.asarray(scans, dtype=int)
        remap = -np.ones(self.scan_count, dtype=int)
        remap[scans] = np.arange(len(scans))
        m = remap[self.scan] >= 0
        return ScanRays(self.frame_id, self.scan_stamps_ns[scans], remap[self.scan[m]], self.beam[m],
                        self.angle_rad[m], self.range_mm[m], self.origin_mm[m], self.direction[m],
                        self.start_rotation[scans], self.start_origin_mm[scans], self.pose_source,
                        self.range_max_mm[scans])

    def scan_slices(self) -> list[slice]:
        """Contiguous slices of the flat arrays, one per scan (beams are stored scan by scan)."""
        bounds = np.flatnonzero(np.diff(self.scan)) + 1
        starts = np.concatenate([[0], bounds])
        stops = np.concatenate([bounds, [len(self.scan)]])
        return [slice(int(a), int(b)) for a, b in zip(starts, stops)]


class PoseSource:
    """World poses of laser frames: from the transform buffer, else from IMU orientation samples."""

    def __init__(self, transforms: TransformBuffer, imu_samples: Sequence[ImuSample] = (),
                 mag_samples: Sequence[MagneticField] = (), declination_deg: float = 0.0) -> None:
        self.transforms = transforms
        self._imu = [s for s in imu_samples if s.orientation_xyzw is not None]
        self._raw_imu = [s for s in imu_samples if s.orientation_xyzw is None]
        self._mag = list(mag_samples)
        self._declination_deg = declination_deg
        self._estimated = False

    def _estimate_orientation(self) -> None:
        """IMU orientation from its raw samples (``fusion.attitude``: gravity levels, the magnetic azimuth
        orients), when the device reports none; done once."""
        if self._estimated or self._imu or len(self._raw_imu) < 50:
            return
        self._estimated = True
        from headrig.fusion.attitude import AttitudeSettings, estimate_attitude

        raw = sorted(self._raw_imu, key=lambda s: s.stamp_ns)
        stamps = np.array([s.stamp_ns for s in raw], dtype=np.int64)
        acc = np.array([s.accel_mps2 for s in raw], float)
        gyr = np.array([s.gyro_radps for s in raw], float)
        mag = None
        if len(self._mag) >= 10:
            mag_sorted = sorted(self._mag, key=lambda m: m.stamp_ns)
            m_stamps = np.array([m.stamp_ns for m in mag_sorted], dtype=np.int64)
            m_vals = np.array([m.mag_uT for m in mag_sorted], float)
            nearest = np.clip(np.searchsorted(m_stamps, stamps), 0, len(m_stamps) - 1)
            mag = m_vals[nearest]
        track = estimate_attitude(stamps, acc, gyr, mag, AttitudeSettings(declination_deg=self._declination_deg))
        frame = raw[0].frame_id
        self._imu = [ImuSample(int(t), frame, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                               orientation_xyzw=tuple(float(v) for v in q))  # type: ignore[arg-type]
                     for t, q in zip(track.stamps_ns, track.orientations_xyzw)]
        self.estimated_from_raw = True

    def _static(self, target: str, source: str) -> tuple[np.ndarray, np.ndarray] | None:
        try:
            rigid = self.transforms.lookup(target, source, 0)
        except LookupError:
            return None
        return rigid.rotation, rigid.translation

    def laser_poses(self, frame_id: str, stamps_ns: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        """``world ← frame_id`` at the stamps: (rotations K×3×3, translations K×3 mm, known K, source name).

        The transform buffer is used when it knows the pose at any of the stamps; otherwise the IMU's
        orientation (position unknown: the world origin).
        """
        try:
            rot, trans, ok = self.transforms.lookup_many(WORLD, frame_id, stamps_ns)
            if ok.any():
                return rot, trans * 1000.0, ok, "transforms"
            reason = f"the transforms do not cover the scans' times for {frame_id!r}"
        except LookupError as err:
            reason = str(err)
        self._estimate_orientation()
        if not self._imu:
            raise PoseUnavailable(
                f"no world pose for {frame_id!r} ({reason}) and no IMU orientation to level the scans")
        imu_frame = self._imu[0].frame_id or "imu"
        # laser in the IMU's frame: through the rig's static extrinsics when known, else assume co-located
        extr = self._static(imu_frame, frame_id)
        if extr is None:
            head_laser = self._static(HEAD, frame_id)
            extr = head_laser if head_laser is not None else (np.eye(3), np.zeros(3))
        r_imu_laser, t_imu_laser = extr
        stamps = np.array([s.stamp_ns for s in self._imu], dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        stamps = stamps[order]
        keep = np.concatenate([[True], np.diff(stamps) > 0])
        quats = np.array([self._imu[i].orientation_xyzw for i in order])[keep]
        stamps = stamps[keep]
        if len(stamps) == 1:
            r_world_imu = np.broadcast_to(Rotation.from_quat(quats[0]).as_matrix(), (len(stamps_ns), 3, 3))
        else:
            rel = (stamps - stamps[0]) * 1e-9
            query = np.clip((np.asarray(stamps_ns, np.int64) - stamps[0]) * 1e-9, 0.0, rel[-1])
            r_world_imu = Slerp(rel, Rotation.from_quat(quats))(query).as_matrix()
        asked = (np.asarray(stamps_ns, np.int64) - stamps[0]) * 1e-9
        ok = (asked >= -0.2) & (asked <= (stamps[-1] - stamps[0]) * 1e-9 + 0.2)
        if not ok.any():
            raise PoseUnavailable(f"no world pose for {frame_id!r} ({reason}); the IMU orientation does not "
                                  "cover the scans' times either")
        rot = r_world_imu @ r_imu_laser
        trans = np.einsum("nij,j->ni", r_world_imu, t_imu_laser) * 1000.0
        return rot, trans, ok, "imu_orientation"


def _rodrigues_planar(vx: np.ndarray, vy: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """The in-plane vectors (vx, vy, 0) (N each) rotated by rotation vectors (N×3), component-wise
    (Rodrigues' formula; np.cross is slow on short rows)."""
    theta = np.sqrt(np.einsum("ij,ij->i", rotvec, rotvec))
    safe = np.where(theta > 1e-12, theta, 1.0)
    kx, ky, kz = (rotvec / safe[:, None]).T
    cos, sin = np.cos(theta), np.sin(theta)
    kdv = (kx * vx + ky * vy) * (1.0 - cos)
    out = np.empty((len(vx), 3))
    out[:, 0] = vx * cos - kz * vy * sin + kx * kdv
    out[:, 1] = vy * cos + kz * vx * sin + ky * kdv
    out[:, 2] = (kx * vy - ky * vx) * sin + kz * kdv
    return out


def scans_to_rays(scans: Sequence[LaserScan], poses: PoseSource) -> ScanRays:
    """World rays of every beam of ``scans`` (all from one laser frame), motion-corrected per beam.

    Scans whose pose is not known at both their first and last beam are left out.
    """
    if not scans:
        raise ValueError("no scans")
    frame = scans[0].frame_id
    starts = np.array([s.stamp_ns for s in scans], dtype=np.int64)
    durations = np.array([round(s.time_increment_s * 1e9 * max(len(s.ranges_mm) - 1, 0))
                          for s in scans], dtype=np.int64)
    rot, trans, ok, source = poses.laser_poses(frame, np.concatenate([starts, starts + durations]))
    keep = ok[:len(scans)] & ok[len(scans):]
    if not keep.all():
        scans = [s for s, k in zip(scans, keep) if k]
        rot = np.concatenate([rot[:len(keep)][keep], rot[len(keep):][keep]])
        trans = np.concatenate([trans[:len(keep)][keep], trans[len(keep):][keep]])
    if not scans:
        raise PoseUnavailable(f"no world pose for {frame!r} at any scan's time")
    n_beams = np.array([len(s.ranges_mm) for s in scans])
    starts = np.array([s.stamp_ns for s in scans], dtype=np.int64)
    s_count = len(scans)
    r0, r1 = rot[:s_count], rot[s_count:]
    t0, t1 = trans[:s_count], trans[s_count:]
    rel_rotvec = Rotation.from_matrix(np.transpose(r0, (0, 2, 1)) @ r1).as_rotvec()

    scan_idx = np.repeat(np.arange(s_count), n_beams)
    beam_idx = np.concatenate([np.arange(n) for n in n_beams])
    # beam angles: one array per distinct scan geometry (LaserScan.angles_rad's formula), not per scan
    geometry: dict[tuple[float, float, int], np.ndarray] = {}
    for scan in scans:
        key = (scan.angle_min_rad, scan.angle_increment_rad, len(scan.ranges_mm))
        if key not in geometry:
            geometry[key] = scan.angles_rad()
    angles = np.concatenate([geometry[(s.angle_min_rad, s.angle_increment_rad, len(s.ranges_mm))] for s in scans])
    ranges = np.concatenate([np.asarray(s.ranges_mm, dtype=np.float64) for s in scans])
    # readings below the sensor's minimum are not measurements
    range_min = np.repeat([s.range_min_mm for s in scans], n_beams)
    ranges = np.where(np.isfinite(ranges) & (ranges < range_min), np.nan, ranges)
    ranges = np.where(mixed_pixels(ranges, scan_idx), np.nan, ranges)
    frac = beam_idx / np.maximum(n_beams[scan_idx] - 1, 1)
    rotated = _rodrigues_planar(np.cos(angles), np.sin(angles), frac[:, None] * rel_rotvec[scan_idx])
    if len(set(n_beams.tolist())) == 1:
        # scans of one length: one batched product per scan instead of a 3×3 matrix gathered per beam
        n = int(n_beams[0])
        direction = np.matmul(rotated.reshape(s_count, n, 3), np.transpose(r0, (0, 2, 1))).reshape(-1, 3)
        origin = (t0[:, None, :] + frac.reshape(s_count, n, 1) * (t1 - t0)[:, None, :]).reshape(-1, 3)
    else:
        direction = np.einsum("nij,nj->ni", r0[scan_idx], rotated)
        origin = t0[scan_idx] + frac[:, None] * (t1 - t0)[scan_idx]
    return ScanRays(frame, starts, scan_idx, beam_idx, angles, ranges, origin, direction, r0, t0, source,
                    np.array([s.range_max_mm for s in scans], dtype=float))


def mixed_pixels(ranges_mm: np.ndarray, scan: np.ndarray, min_jump_mm: float = 50.0) -> np.ndarray:
    """Returns that are mixed pixels: a beam straddling a depth jump reports a range between the two surfaces.

    Flagged: a lone intermediate step, i.e. a return that differs from both neighbours (same scan) by more
    than the noise and ``min_jump_mm``, in the same direction, while the steps beyond its neighbours are
    less than half as big (a plateau on each side, not a ramp such as a floor at grazing incidence).
    """
    r = np.where(np.isfinite(ranges_mm), ranges_mm, np.nan)
    n = len(r)
    out = np.zeros(n, bool)
    if n < 4:
        return out
    d = np.diff(r)                                          # d[i] = r[i+1] - r[i]
    same = np.diff(scan) == 0
    d = np.where(same, d, np.nan)
    thr = np.maximum(min_jump_mm, 3.0 * np.maximum(10.0, 0.01 * np.nan_to_num(r, nan=0.0)))
    left = np.concatenate([[np.nan], d])                    # r[i] - r[i-1]
    right = np.concatenate([d, [np.nan]])                   # r[i+1] - r[i]
    outer_left = np.concatenate([[np.nan, np.nan], d[:-1]])  # r[i-1] - r[i-2]
    outer_right = np.concatenate([d[1:], [np.nan, np.nan]])  # r[i+2] - r[i+1]
    with np.errstate(invalid="ignore"):
        step = np.minimum(np.abs(left), np.abs(right))
        cond = (np.abs(left) > thr) & (np.abs(right) > thr) & (np.sign(left) == np.sign(right))
        cond &= ~(np.abs(outer_left) >= 0.5 * step) & ~(np.abs(outer_right) >= 0.5 * step)
    return cond


def group_by_frame(scans: Sequence[LaserScan]) -> dict[str, list[LaserScan]]:
    out: dict[str, list[LaserScan]] = {}
    for s in sorted(scans, key=lambda s: s.stamp_ns):
        out.setdefault(s.frame_id, []).append(s)
    return out


def classify_scans(scans: Sequence[LaserScan], poses: PoseSource, horizontal_within_deg: float = 30.0
                   ) -> tuple[list[LaserScan], list[LaserScan], str]:
    """Split scans into (horizontal, vertical-or-tilted, pose source) by their planes' world orientation.

    Each scan is classed on its own from the pose at its first beam (a head nodding far down turns a
    horizontal laser into a tilted one). Scans with no pose are dropped; if no scan of any laser has a
    pose, :class:`PoseUnavailable` says why.
    """
    horizontal: list[LaserScan] = []
    tilted: list[LaserScan] = []
    cos_limit = np.cos(np.deg2rad(horizontal_within_deg))
    sources: list[str] = []
    errors: list[str] = []
    for _frame, frame_scans in group_by_frame(scans).items():
        stamps = np.array([s.stamp_ns for s in frame_scans], dtype=np.int64)
        try:
            rot, _, ok, source = poses.laser_poses(frame_scans[0].frame_id, stamps)
        except PoseUnavailable as exc:
            errors.append(str(exc))
            continue
        sources.append(source)
        is_h = np.abs(rot[:, 2, 2]) >= cos_limit
        horizontal += [s for s, h, k in zip(frame_scans, is_h, ok) if k and h]
        tilted += [s for s, h, k in zip(frame_scans, is_h, ok) if k and not h]
    if not sources:
        raise PoseUnavailable("; ".join(errors) or "no scans")
    return horizontal, tilted, sources[0]


def rays_for(scans: Sequence[LaserScan], poses: PoseSource) -> ScanRays | None:
    """World rays of scans from any number of lasers (concatenated in time order per laser)."""
    sets = []
    for frame_scans in group_by_frame(scans).values():
        try:
            sets.append(scans_to_rays(frame_scans, poses))
        except PoseUnavailable:
            continue
    if not sets:
        return None
    if len(sets) == 1:
        return sets[0]
    offs = np.cumsum([0] + [r.scan_count for r in sets[:-1]])
    return ScanRays(
        "+".join(r.frame_id for r in sets),
        np.concatenate([r.scan_stamps_ns for r in sets]),
        np.concatenate([r.scan + o for r, o in zip(sets, offs)]),
        np.concatenate([r.beam for r in sets]),
        np.concatenate([r.angle_rad for r in sets]),
        np.concatenate([r.range_mm for r in sets]),
        np.concatenate([r.origin_mm for r in sets]),
        np.concatenate([r.direction for r in sets]),
        np.concatenate([r.start_rotation for r in sets]),
        np.concatenate([r.start_origin_mm for r in sets]),
        sets[0].pose_source,
        np.concatenate([r.range_max_mm for r in sets]),
    )


def evenly(items: Sequence[Any], limit: int) -> list[Any]:
    """At most ``limit`` items spread evenly over the sequence (first and last included)."""
    if len(items) <= limit:
        return list(items)
    idx = np.unique(np.linspace(0, len(items) - 1, limit).round().astype(int))
    return [items[i] for i in idx]


def scan_plane_points(rays: ScanRays, sl: slice) -> np.ndarray:
    """The valid returns of one scan (slice of the flat arrays) in that scan's own plane at its first beam
    (motion-corrected; x/y of the laser frame, mm), in beam order."""
    m = np.isfinite(rays.range_mm[sl])
    s = int(rays.scan[sl.start])
    world = rays.origin_mm[sl][m] + rays.range_mm[sl][m, None] * rays.direction[sl][m]
    local = (world - rays.start_origin_mm[s]) @ rays.start_rotation[s]
    return local[:, :2]


def ray_plane_crossing(origin: np.ndarray, direction: np.ndarray, normal: np.ndarray,
                       offset: float) -> np.ndarray:
    """Distance along each ray to the plane ``normal·p = offset`` (inf if parallel or behind)."""
    denom = direction @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offset - origin @ normal) / denom
    return np.where((np.abs(denom) > 1e-9) & (t > 0), t, np.inf)
