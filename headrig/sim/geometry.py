"""Vectorised ray casting against the simulator's primitives (numpy, no per-ray Python).

The world is made of

* a :class:`Shell`: axis-aligned rooms seen from the inside (the room, and a corridor behind each door),
  with rectangular holes in the room's walls where the doors are;
* :class:`Part` s: rigid groups of oriented boxes and finite cylinders (a table, a chair, the door leaf,
  the hand) each with a pose, so moving a part is one matrix.

Every caster takes ray origins and unit directions of any broadcastable shape ``(..., 3)`` and returns the
distance ``t`` (``inf`` where nothing is hit), a primitive id, the surface normal and the surface coordinates
the texturer needs (material id, u, v in mm). Lengths are millimetres in the scene frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

EPS = 1e-6
#: face order of a box: -x, +x, -y, +y, -z, +z
BOX_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


def rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_axis(axis: np.ndarray, deg: float) -> np.ndarray:
    """Rotation by ``deg`` about unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    a = np.radians(deg)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * (kx @ kx)


def frame_from_z(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is ``axis`` (for cylinders)."""
    z = np.asarray(axis, dtype=float)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


# --------------------------------------------------------------------------- primitives


@dataclass
class Box:
    """An oriented box in its part's frame: ``center``, rotation ``rot`` (columns = box axes), half sizes.

    ``materials`` is one material id per face (``BOX_FACES`` order) or a single id for all faces.
    """

    center: np.ndarray
    half: np.ndarray
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    materials: tuple[int, ...] = (0,)
    tag: str = ""
    #: laser/IR reflectivity 0..1 (dark or shiny surfaces return weakly)
    reflectivity: float = 0.8

    def face_materials(self) -> tuple[int, ...]:
        return self.materials * 6 if len(self.materials) == 1 else self.materials


@dataclass
class Cylinder:
    """A finite cylinder with caps: axis = third column of ``rot``, through ``center``."""

    center: np.ndarray
    radius: float
    half_height: float
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    #: side, bottom cap, top cap
    materials: tuple[int, ...] = (0,)
    tag: str = ""
    reflectivity: float = 0.8

    def cap_materials(self) -> tuple[int, int, int]:
        m = self.materials
        return (m[0], m[0], m[0]) if len(m) == 1 else (m[0], m[1], m[2])


class Part:
    """A rigid group of primitives with a pose (part frame → scene frame), stacked for vector casting."""

    def __init__(self, name: str, boxes: list[Box], cylinders: list[Cylinder] | None = None) -> None:
        self.name = name
        self.boxes = list(boxes)
        self.cylinders = list(cylinders or [])
        self._stack()
        self.set_pose(np.eye(3), np.zeros(3))

    def _stack(self) -> None:
        b, c = self.boxes, self.cylinders
        self.box_center = np.array([x.center for x in b], dtype=float).reshape(-1, 3)
        self.box_half = np.array([x.half for x in b], dtype=float).reshape(-1, 3)
        self.box_rot = np.array([x.rot for x in b], dtype=float).reshape(-1, 3, 3)
        self.box_mat = np.array([x.face_materials() for x in b], dtype=np.int32).reshape(-1, 6)
        self.box_refl = np.array([x.reflectivity for x in b], dtype=float)
        self.cyl_center = np.array([x.center for x in c], dtype=float).reshape(-1, 3)
        self.cyl_rot = np.array([x.rot for x in c], dtype=float).reshape(-1, 3, 3)
        self.cyl_radius = np.array([x.radius for x in c], dtype=float)
        self.cyl_hh = np.array([x.half_height for x in c], dtype=float)
        self.cyl_mat = np.array([x.cap_materials() for x in c], dtype=np.int32).reshape(-1, 3)
        self.cyl_refl = np.array([x.reflectivity for x in c], dtype=float)
        corners = []
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        for box in b:
            corners.append(box.center + (signs * box.half) @ box.rot.T)
        for cyl in c:
            half = np.array([cyl.radius, cyl.radius, cyl.half_height])
            corners.append(cyl.center + (signs * half) @ cyl.rot.T)
        self.local_corners = np.concatenate(corners) if corners else np.zeros((0, 3))

    @property
    def n_primitives(self) -> int:
        return len(self.boxes) + len(self.cylinders)

    def set_pose(self, rot: np.ndarray, trans: np.ndarray) -> Part:
        """Place the part: ``p_scene = rot @ p_part + trans``."""
        self.rot = np.asarray(rot, dtype=float)
        self.trans = np.asarray(trans, dtype=float)
        self.w_box_center = self.box_center @ self.rot.T + self.trans
        self.w_box_rot = np.einsum("ij,mjk->mik", self.rot, self.box_rot)
        self.w_cyl_center = self.cyl_center @ self.rot.T + self.trans
        self.w_cyl_rot = np.einsum("ij,mjk->mik", self.rot, self.cyl_rot)
        self.corners = self.local_corners @ self.rot.T + self.trans
        return self

    def copy_posed(self, rot: np.ndarray, trans: np.ndarray) -> Part:
        """A shallow copy with another pose (primitives shared)."""
        other = object.__new__(Part)
        other.__dict__.update(self.__dict__)
        return other.set_pose(rot, trans)


# --------------------------------------------------------------------------- hits


@dataclass
class Hits:
    """Per-ray result of a cast; arrays have the rays' shape (``normal`` gets a trailing 3)."""

    t: np.ndarray
    normal: np.ndarray
    material: np.ndarray
    u: np.ndarray
    v: np.ndarray
    reflectivity: np.ndarray
    #: which part (index into the parts list, -1 = shell) each ray hit
    part: np.ndarray

    @classmethod
    def empty(cls, shape: tuple[int, ...]) -> Hits:
        return cls(
            t=np.full(shape, np.inf), normal=np.zeros((*shape, 3)), material=np.zeros(shape, np.int32),
            u=np.zeros(shape), v=np.zeros(shape), reflectivity=np.zeros(shape),
            part=np.full(shape, -2, np.int32),
        )

    def take(self, mask: np.ndarray, other: Hits, part_id: int | None = None) -> None:
        """Overwrite rays in ``mask`` with ``other`` (same shape as the masked selection or full)."""
        self.t[mask] = other.t[mask]
        self.normal[mask] = other.normal[mask]
        self.material[mask] = other.material[mask]
        self.u[mask] = other.u[mask]
        self.v[mask] = other.v[mask]
        self.reflectivity[mask] = other.reflectivity[mask]
        self.part[mask] = other.part[mask] if part_id is None else part_id


def _safe_inv(d: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 1.0 / np.where(np.abs(d) < 1e-12, 1e-12, d)


def cast_boxes(
    origins: np.ndarray, dirs: np.ndarray, center: np.ndarray, half: np.ndarray, rot: np.ndarray,
    mat: np.ndarray, refl: np.ndarray, want_surface: bool = True,
) -> tuple[np.ndarray, ...]:
    """Closest hit of rays ``(N,3)`` with ``M`` boxes. Returns t, normal, material, u, v, reflectivity, idx.

    Rays starting inside a box do not hit it (the camera is never inside an object).
    """
    n = dirs.shape[0]
    if len(center) == 0 or n == 0:
        inf = np.full(n, np.inf)
        z = np.zeros(n)
        return inf, np.zeros((n, 3)), np.zeros(n, np.int32), z, z, z, np.full(n, -1)
    # ray in each box's frame: (M, N, 3)
    d_loc = np.einsum("nj,mjk->mnk", dirs, rot)
    if origins.ndim == 1:
        o_loc = ((origins - center)[:, None, :] @ rot)[:, 0, :][:, None, :]
    else:
        o_loc = np.einsum("mnj,mjk->mnk", origins[None, :, :] - center[:, None, :], rot)
    inv = _safe_inv(d_loc)
    h = half[:, None, :]
    t0 = (-h - o_loc) * inv
    t1 = (h - o_loc) * inv
    tmin = np.minimum(t0, t1)
    tmax = np.maximum(t0, t1)
    tnear = tmin.max(axis=2)
    tfar = tmax.min(axis=2)
    hit = (tnear <= tfar) & (tnear > EPS)
    t_all = np.where(hit, tnear, np.inf)
    idx = np.argmin(t_all, axis=0)
    cols = np.arange(n)
    t = t_all[idx, cols]
    if not want_surface:
        return (t, None, None, None, None, refl[idx], np.where(np.isfinite(t), idx, -1))  # type: ignore[return-value]
    axis = np.argmax(tmin[idx, cols], axis=1)
    dsel = d_loc[idx, cols, axis]
    sign = np.where(dsel > 0, -1.0, 1.0)
    n_loc = np.zeros((n, 3))
    n_loc[cols, axis] = sign
    normal = np.einsum("nij,nj->ni", rot[idx], n_loc)
    face = axis * 2 + (sign > 0)
    material = mat[idx, face]
    t_fin = np.where(np.isfinite(t), t, 0.0)
    p_loc = o_loc[idx, 0 if o_loc.shape[1] == 1 else cols] + t_fin[:, None] * d_loc[idx, cols]
    hsel = half[idx]
    # surface coordinates in mm from the face's low corner: x faces (y,z), y faces (x,z), z faces (x,y)
    ua = np.where(axis == 0, 1, 0)
    va = np.where(axis == 2, 1, 2)
    u = p_loc[cols, ua] + hsel[cols, ua]
    v = p_loc[cols, va] + hsel[cols, va]
    return t, normal, material, u, v, refl[idx], np.where(np.isfinite(t), idx, -1)


def cast_cylinders(
    origins: np.ndarray, dirs: np.ndarray, center: np.ndarray, rot: np.ndarray, radius: np.ndarray,
    hh: np.ndarray, mat: np.ndarray, refl: np.ndarray, want_surface: bool = True,
) -> tuple[np.ndarray, ...]:
    """Closest hit of rays ``(N,3)`` with ``M`` capped cylinders (same returns as :func:`cast_boxes`)."""
    n = dirs.shape[0]
    if len(center) == 0 or n == 0:
        inf = np.full(n, np.inf)
        z = np.zeros(n)
        return inf, np.zeros((n, 3)), np.zeros(n, np.int32), z, z, z, np.full(n, -1)
    d = np.einsum("nj,mjk->mnk", dirs, rot)
    if origins.ndim == 1:
        o = ((origins - center)[:, None, :] @ rot)[:, 0, :][:, None, :]
    else:
        o = np.einsum("mnj,mjk->mnk", origins[None, :, :] - center[:, None, :], rot)
    r = radius[:, None]
    h = hh[:, None]
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2 * (o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1])
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - r ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.maximum(disc, 0.0))
        t_side = (-b - sq) / (2 * np.maximum(a, 1e-12))
    z_side = o[..., 2] + t_side * d[..., 2]
    side_ok = (disc > 0) & (a > 1e-12) & (t_side > EPS) & (np.abs(z_side) <= h)
    t_side = np.where(side_ok, t_side, np.inf)
    inv_dz = _safe_inv(d[..., 2])
    t_lo = (-h - o[..., 2]) * inv_dz
    t_hi = (h - o[..., 2]) * inv_dz
    # the cap the ray meets first from outside
    t_cap = np.where(d[..., 2] > 0, t_lo, t_hi)
    xc = o[..., 0] + t_cap * d[..., 0]
    yc = o[..., 1] + t_cap * d[..., 1]
    cap_ok = (t_cap > EPS) & (xc * xc + yc * yc <= r * r)
    t_cap = np.where(cap_ok, t_cap, np.inf)
    t_all = np.minimum(t_side, t_cap)
    idx = np.argmin(t_all, axis=0)
    cols = np.arange(n)
    t = t_all[idx, cols]
    if not want_surface:
        return (t, None, None, None, None, refl[idx], np.where(np.isfinite(t), idx, -1))  # type: ignore[return-value]
    is_side = t_side[idx, cols] <= t_cap[idx, cols]
    osel = o[idx, 0 if o.shape[1] == 1 else cols]
    p = osel + np.where(np.isfinite(t), t, 0.0)[:, None] * d[idx, cols]
    rsel = radius[idx]
    n_loc = np.where(
        is_side[:, None],
        np.column_stack([p[:, 0] / rsel, p[:, 1] / rsel, np.zeros(n)]),
        np.column_stack([np.zeros(n), np.zeros(n), np.where(d[idx, cols, 2] > 0, -1.0, 1.0)]),
    )
    normal = np.einsum("nij,nj->ni", rot[idx], n_loc)
    angle = np.arctan2(p[:, 1], p[:, 0])
    u = np.where(is_side, (angle + np.pi) * rsel, p[:, 0] + rsel)
    v = np.where(is_side, p[:, 2] + hh[idx], p[:, 1] + rsel)
    which = np.where(is_side, 0, np.where(n_loc[:, 2] < 0, 1, 2))
    material = mat[idx, which]
    return t, normal, material, u, v, refl[idx], np.where(np.isfinite(t), idx, -1)


def cast_parts(origins: np.ndarray, dirs: np.ndarray, parts: list[Part], part_ids: list[int] | None = None,
               want_surface: bool = True) -> Hits:
    """Closest hit over several parts for rays ``(N,3)`` (origins ``(3,)`` or ``(N,3)``)."""
    n = dirs.shape[0]
    best = Hits.empty((n,))
    if not parts:
        return best
    ids = part_ids if part_ids is not None else list(range(len(parts)))
    # stack every part's primitives so one call handles them all
    bc = np.concatenate([p.w_box_center for p in parts])
    bh = np.concatenate([p.box_half for p in parts])
    br = np.concatenate([p.w_box_rot for p in parts])
    bm = np.concatenate([p.box_mat for p in parts])
    bref = np.concatenate([p.box_refl for p in parts])
    bpart = np.concatenate([np.full(len(p.boxes), i) for p, i in zip(parts, ids)]).astype(np.int32)
    cc = np.concatenate([p.w_cyl_center for p in parts])
    cr = np.concatenate([p.w_cyl_rot for p in parts])
    crad = np.concatenate([p.cyl_radius for p in parts])
    chh = np.concatenate([p.cyl_hh for p in parts])
    cm = np.concatenate([p.cyl_mat for p in parts])
    cref = np.concatenate([p.cyl_refl for p in parts])
    cpart = np.concatenate([np.full(len(p.cylinders), i) for p, i in zip(parts, ids)]).astype(np.int32)
    tb, nb, mb, ub, vb, rb, ib = cast_boxes(origins, dirs, bc, bh, br, bm, bref, want_surface)
    tc, nc, mc, uc, vc, rc, ic = cast_cylinders(origins, dirs, cc, cr, crad, chh, cm, cref, want_surface)
    use_c = tc < tb
    best.t = np.where(use_c, tc, tb)
    best.reflectivity = np.where(use_c, rc, rb)
    part_b = np.where(ib >= 0, bpart[np.maximum(ib, 0)] if len(bpart) else -2, -2)
    part_c = np.where(ic >= 0, cpart[np.maximum(ic, 0)] if len(cpart) else -2, -2)
    best.part = np.where(use_c, part_c, part_b).astype(np.int32)
    if want_surface:
        best.normal = np.where(use_c[:, None], nc, nb)
        best.material = np.where(use_c, mc, mb).astype(np.int32)
        best.u = np.where(use_c, uc, ub)
        best.v = np.where(use_c, vc, vb)
    return best


# --------------------------------------------------------------------------- rooms seen from inside


@dataclass
class Hole:
    """A rectangular opening in one of the room's walls: ``axis`` (0 = x wall, 1 = y wall), the wall's
    coordinate ``plane``, the opening's extent along the wall ``lo..hi`` and height ``z0..z1``, and the
    index of the corridor seen through it."""

    axis: int
    plane: float
    lo: float
    hi: float
    z0: float
    z1: float
    corridor: int


@dataclass
class Shell:
    """The room (an inverted AABB ``lo..hi``) with holes, corridors behind them (inverted AABBs too) and
    one material per face: -x, +x, -y, +y, floor, ceiling (rooms) and per corridor one for walls/floor/
    ceiling."""

    lo: np.ndarray
    hi: np.ndarray
    face_materials: tuple[int, ...]
    holes: list[Hole] = field(default_factory=list)
    corridor_lo: list[np.ndarray] = field(default_factory=list)
    corridor_hi: list[np.ndarray] = field(default_factory=list)
    corridor_materials: list[tuple[int, ...]] = field(default_factory=list)
    reflectivity: float = 0.85


def _exit_box(origins: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance at which rays leave an AABB, the exit axis and whether it is the high face."""
    inv = _safe_inv(dirs)
    target = np.where(dirs > 0, hi, lo)
    tt = (target - origins) * inv
    tt = np.where(np.abs(dirs) < 1e-12, np.inf, tt)
    axis = np.argmin(tt, axis=-1)
    t = np.take_along_axis(tt, axis[..., None], axis=-1)[..., 0]
    high = np.take_along_axis(dirs, axis[..., None], axis=-1)[..., 0] > 0
    return t, axis, high


def _shell_surface(p: np.ndarray, axis: np.ndarray, high: np.ndarray, lo: np.ndarray, mats: tuple[int, ...]
                   ) -> tuple[np.ndarray, ...]:
    n = np.zeros(p.shape)
    flat_axis = axis
    sign = np.where(high, -1.0, 1.0)
    np.put_along_axis(n, flat_axis[..., None], sign[..., None], axis=-1)
    face = axis * 2 + high
    mats_arr = np.asarray(mats if len(mats) == 6 else (mats * 6)[:6], dtype=np.int32)
    material = mats_arr[face]
    # u along the wall, v up; on the floor and ceiling (x, y)
    u = np.where(axis == 0, p[..., 1] - lo[1], p[..., 0] - lo[0])
    v = np.where(axis == 2, p[..., 1] - lo[1], p[..., 2] - lo[2])
    return n, material, u, v


def cast_shell(origins: np.ndarray, dirs: np.ndarray, shell: Shell) -> Hits:
    """Where rays from inside the room leave it, through door openings into the corridors."""
    shape = dirs.shape[:-1]
    o = np.broadcast_to(origins, dirs.shape)
    t, axis, high = _exit_box(o, dirs, shell.lo, shell.hi)
    p = o + t[..., None] * dirs
    normal, material, u, v = _shell_surface(p, axis, high, shell.lo, shell.face_materials)
    hits = Hits(t=t, normal=normal, material=material, u=u, v=v,
                reflectivity=np.full(shape, shell.reflectivity), part=np.full(shape, -1, np.int32))
    for hole in shell.holes:
        along = p[..., 1] if hole.axis == 0 else p[..., 0]
        at_wall = (axis == hole.axis) & (np.abs(p[..., hole.axis] - hole.plane) < 1.0)
        inside = at_wall & (along >= hole.lo) & (along <= hole.hi) & (p[..., 2] >= hole.z0) & (
            p[..., 2] <= hole.z1)
        if not inside.any():
            continue
        lo, hi = shell.corridor_lo[hole.corridor], shell.corridor_hi[hole.corridor]
        o_in, d_in = o[inside], dirs[inside]
        tc, ac, hc = _exit_box(o_in, d_in, lo, hi)
        pc = o_in + tc[:, None] * d_in
        nc, mc, uc, vc = _shell_surface(pc, ac, hc, lo, shell.corridor_materials[hole.corridor])
        hits.t[inside] = tc
        hits.normal[inside] = nc
        hits.material[inside] = mc
        hits.u[inside] = uc
        hits.v[inside] = vc
        hits.part[inside] = -3 - hole.corridor
    return hits


def cast_world(origins: np.ndarray, dirs: np.ndarray, shell: Shell, parts: list[Part],
               want_surface: bool = True) -> Hits:
    """Closest hit of rays ``(N,3)`` with the shell and every part."""
    hits = cast_shell(origins, dirs, shell)
    if parts:
        ph = cast_parts(origins, dirs, parts, want_surface=want_surface)
        closer = ph.t < hits.t
        if closer.any():
            hits.t = np.where(closer, ph.t, hits.t)
            hits.reflectivity = np.where(closer, ph.reflectivity, hits.reflectivity)
            hits.part = np.where(closer, ph.part, hits.part)
            if want_surface:
                hits.normal = np.where(closer[:, None], ph.normal, hits.normal)
                hits.material = np.where(closer, ph.material, hits.material)
                hits.u = np.where(closer, ph.u, hits.u)
                hits.v = np.where(closer, ph.v, hits.v)
    return hits


# --------------------------------------------------------------------------- fast path for cameras

#: unit normal (pointing into the room) of each shell face, indexed by ``axis * 2 + high``
SHELL_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)


@dataclass
class ShellHits:
    """Where camera rays leave the shell: ``t`` (mm along the unit ray), ``face`` (index into
    :data:`SHELL_NORMALS`), ``cos_view`` (|cos| between ray and face normal), surface ``material``, ``u``,
    ``v`` (mm) and ``part`` (-1 room, -3 - k corridor k)."""

    t: np.ndarray
    face: np.ndarray
    cos_view: np.ndarray
    material: np.ndarray
    u: np.ndarray
    v: np.ndarray
    part: np.ndarray


def _exit_rays(ox: float, oy: float, oz: float, d: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               origin_inside: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exit distance, face (axis*2 + high) and |cos| to the face normal of rays ``d`` (3, N, float32) leaving
    an AABB (from a point inside it, or, with ``origin_inside=False``, rays known to pass through it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.float32(1.0) / d
        # from inside, one of the two planes of each axis is ahead (positive t), the other behind
        tx = np.maximum(np.float32(float(hi[0]) - ox) * inv[0], np.float32(float(lo[0]) - ox) * inv[0])
        ty = np.maximum(np.float32(float(hi[1]) - oy) * inv[1], np.float32(float(lo[1]) - oy) * inv[1])
        tz = np.maximum(np.float32(float(hi[2]) - oz) * inv[2], np.float32(float(lo[2]) - oz) * inv[2])
    if min(abs(float(hi[0]) - ox), abs(float(lo[0]) - ox), abs(float(hi[1]) - oy), abs(float(lo[1]) - oy),
           abs(float(hi[2]) - oz), abs(float(lo[2]) - oz)) == 0.0:
        # an origin exactly on a plane makes 0 * inf; nowhere else can a NaN come from
        for tk in (tx, ty, tz):
            np.nan_to_num(tk, copy=False, nan=np.inf)
    if not origin_inside:
        # planes behind the origin on an axis it is outside of are not exits
        for tk in (tx, ty, tz):
            tk[tk < 0] = np.inf
    t = np.minimum(np.minimum(tx, ty), tz)
    is_x = tx == t
    is_y = ~is_x & (ty == t)
    ax, ay, az = np.abs(d[0]), np.abs(d[1]), np.abs(d[2])
    face = np.where(is_x, (d[0] > 0).view(np.int8), np.where(is_y, (d[1] > 0).view(np.int8) + np.int8(2),
                                                              (d[2] > 0).view(np.int8) + np.int8(4)))
    cos_view = np.where(is_x, ax, np.where(is_y, ay, az))
    return t, face, cos_view


def cast_shell_rays(o: np.ndarray, d: np.ndarray, shell: Shell) -> ShellHits:
    """:func:`cast_shell` for one origin and float32 directions laid out (3, N) — the camera fast path."""
    ox, oy, oz = (float(v) for v in np.asarray(o, dtype=np.float64))
    t, face, cos_view = _exit_rays(ox, oy, oz, d, shell.lo, shell.hi)
    px = np.float32(ox) + t * d[0]
    py = np.float32(oy) + t * d[1]
    pz = np.float32(oz) + t * d[2]
    mats = np.asarray(shell.face_materials if len(shell.face_materials) == 6 else (shell.face_materials * 6)[:6],
                      np.int32)
    material = np.take(mats, face)
    part = np.full(t.shape, -1, np.int32)
    on_x_wall = face < 2
    on_floor_or_ceiling = face >= 4
    u = np.where(on_x_wall, py - np.float32(shell.lo[1]), px - np.float32(shell.lo[0]))
    v = np.where(on_floor_or_ceiling, py - np.float32(shell.lo[1]), pz - np.float32(shell.lo[2]))
    for hole in shell.holes:
        along = py if hole.axis == 0 else px
        wall = on_x_wall if hole.axis == 0 else (face // 2 == 1)
        inside = wall & (along >= hole.lo) & (along <= hole.hi) & (pz >= hole.z0) & (pz <= hole.z1)
        idx = np.nonzero(inside)[0]
        if len(idx) == 0:
            continue
        lo, hi = shell.corridor_lo[hole.corridor], shell.corridor_hi[hole.corridor]
        ds = d[:, idx]
        tc, fc, cc = _exit_rays(ox, oy, oz, ds, lo, hi, origin_inside=False)
        t[idx] = tc
        face[idx] = fc
        cos_view[idx] = cc
        cm = np.asarray(shell.corridor_materials[hole.corridor], np.int32)
        cm = cm if len(cm) == 6 else np.resize(cm, 6)
        material[idx] = cm[fc]
        qx, qy, qz = ox + tc * ds[0], oy + tc * ds[1], oz + tc * ds[2]
        ac = fc // 2
        u[idx] = np.where(ac == 0, qy - float(lo[1]), qx - float(lo[0]))
        v[idx] = np.where(ac == 2, qy - float(lo[1]), qz - float(lo[2]))
        part[idx] = -3 - hole.corridor
    return ShellHits(t=t, face=face, cos_view=cos_view, material=material, u=u, v=v, part=part)


def box_pairs(o: np.ndarray, d: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ray/box pairs: ray ``p`` (direction ``d[p]``, origin ``o``) against its own box ``p``.

    Returns t (inf = miss), the entry axis, the entry sign and the local hit point (P, 3).
    """
    d_loc = np.einsum("pi,pij->pj", d, rot)
    o_loc = np.einsum("pi,pij->pj", (o if o.ndim == 2 else o[None, :]) - center, rot)
    inv = _safe_inv(d_loc)
    t0 = (-half - o_loc) * inv
    t1 = (half - o_loc) * inv
    tmin = np.minimum(t0, t1)
    tnear = tmin.max(axis=1)
    tfar = np.maximum(t0, t1).min(axis=1)
    hit = (tnear <= tfar) & (tnear > EPS)
    t = np.where(hit, tnear, np.inf)
    axis = np.argmax(tmin, axis=1)
    rows = np.arange(len(t))
    sign = np.where(d_loc[rows, axis] > 0, -1.0, 1.0)
    p_loc = o_loc + np.where(hit, tnear, 0.0)[:, None] * d_loc
    return t, axis, sign, p_loc


def rotate_rays(rot: np.ndarray, rays: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``rot @ rays`` for (3, N) float32 rays: BLAS for small N, einsum for large N (a multithreaded BLAS
    product of a 3×3 by a long 3×N costs more in thread hand-offs than it saves, and this is one core's work)."""
    r = np.asarray(rot, np.float32)
    if rays.shape[1] <= 100_000:
        return np.matmul(r, rays, out=out)
    if out is None:
        return np.einsum("ij,jn->in", r, rays)
    np.einsum("ij,jn->in", r, rays, out=out)
    return out


def box_pairs_from(o: np.ndarray, d: np.ndarray, center: np.ndarray, rot: np.ndarray, half: np.ndarray,
                   k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`box_pairs` for rays from one origin ``o``, laid out for speed: ray ``p`` (float32 direction
    ``d[:, p]``, ``d`` is (3, P)) against box ``k[p]`` of ``M`` boxes (``center``, ``rot``, ``half`` per box);
    ``k`` is sorted (each box's rays contiguous). Float32 throughout (µm at room scale).

    Returns t (inf = miss), the entry axis, the entry sign and the local hit point as three arrays.
    """
    n = d.shape[1]
    rot32 = rot.astype(np.float32)
    # every box's rays into its frame with one small product per box
    d_loc = np.empty((3, n), np.float32)
    bounds = np.searchsorted(k, np.arange(len(center) + 1))
    for m in np.nonzero(np.diff(bounds))[0]:
        a, b = bounds[m], bounds[m + 1]
        rotate_rays(rot32[m].T, d[:, a:b], out=d_loc[:, a:b])
    o_loc_box = (((np.asarray(o, float) - center)[:, None, :] @ rot)[:, 0, :]).astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        tmins, tmaxs, o_loc = [], [], []
        for j in range(3):
            oj = np.take(o_loc_box[:, j], k)
            hj = np.take(half[:, j].astype(np.float32), k)
            inv = np.float32(1.0) / d_loc[j]
            t0 = (-hj - oj) * inv
            t1 = (hj - oj) * inv
            tmins.append(np.minimum(t0, t1))
            tmaxs.append(np.maximum(t0, t1))
            o_loc.append(oj)
        tnear = np.maximum(np.maximum(tmins[0], tmins[1]), tmins[2])
        tfar = np.minimum(np.minimum(tmaxs[0], tmaxs[1]), tmaxs[2])
        hit = (tnear <= tfar) & (tnear > EPS)
    t = np.where(hit, tnear, np.float32(np.inf))
    axis = np.where(tmins[0] == tnear, 0, np.where(tmins[1] == tnear, 1, 2)).astype(np.int8)
    d_axis = np.where(axis == 0, d_loc[0], np.where(axis == 1, d_loc[1], d_loc[2]))
    sign = np.where(d_axis > 0, np.float32(-1.0), np.float32(1.0))
    tt = np.where(hit, tnear, np.float32(0.0))
    p_loc = (o_loc[0] + tt * d_loc[0], o_loc[1] + tt * d_loc[1], o_loc[2] + tt * d_loc[2])
    return t, axis, sign, p_loc


def cylinder_pairs(o: np.ndarray, d: np.ndarray, center: np.ndarray, rot: np.ndarray, radius: np.ndarray,
                   hh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray/cylinder pairs (see :func:`box_pairs`): t, whether the side was hit, local hit point."""
    dl = np.einsum("pi,pij->pj", d, rot)
    ol = np.einsum("pi,pij->pj", (o if o.ndim == 2 else o[None, :]) - center, rot)
    a = dl[:, 0] ** 2 + dl[:, 1] ** 2
    b = 2 * (ol[:, 0] * dl[:, 0] + ol[:, 1] * dl[:, 1])
    c = ol[:, 0] ** 2 + ol[:, 1] ** 2 - radius ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * np.maximum(a, 1e-12))
    z_side = ol[:, 2] + t_side * dl[:, 2]
    t_side = np.where((disc > 0) & (a > 1e-12) & (t_side > EPS) & (np.abs(z_side) <= hh), t_side, np.inf)
    inv = _safe_inv(dl[:, 2])
    t_cap = np.where(dl[:, 2] > 0, (-hh - ol[:, 2]) * inv, (hh - ol[:, 2]) * inv)
    xc = ol[:, 0] + t_cap * dl[:, 0]
    yc = ol[:, 1] + t_cap * dl[:, 1]
    t_cap = np.where((t_cap > EPS) & (xc * xc + yc * yc <= radius * radius), t_cap, np.inf)
    side = t_side <= t_cap
    t = np.minimum(t_side, t_cap)
    p = ol + np.where(np.isfinite(t), t, 0.0)[:, None] * dl
    return t, side, p


def cylinder_pairs_from(o: np.ndarray, d: np.ndarray, center: np.ndarray, rot: np.ndarray, radius: np.ndarray,
                        hh: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """:func:`cylinder_pairs` for rays from one origin, laid out like :func:`box_pairs_from` (``d`` is (3, P)
    float32, ``k`` sorted): t (inf = miss), whether the side was hit, the local hit point (three arrays)."""
    n = d.shape[1]
    rot32 = rot.astype(np.float32)
    dl = np.empty((3, n), np.float32)
    bounds = np.searchsorted(k, np.arange(len(center) + 1))
    for m in np.nonzero(np.diff(bounds))[0]:
        a, b = bounds[m], bounds[m + 1]
        rotate_rays(rot32[m].T, d[:, a:b], out=dl[:, a:b])
    ol_c = (((np.asarray(o, float) - center)[:, None, :] @ rot)[:, 0, :]).astype(np.float32)
    ox, oy, oz = (np.take(ol_c[:, j], k) for j in range(3))
    r = np.take(radius.astype(np.float32), k)
    h = np.take(hh.astype(np.float32), k)
    dx, dy, dz = dl[0], dl[1], dl[2]
    a2 = dx * dx + dy * dy
    b2 = np.float32(2.0) * (ox * dx + oy * dy)
    c2 = ox * ox + oy * oy - r * r
    disc = b2 * b2 - np.float32(4.0) * a2 * c2
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b2 - np.sqrt(np.maximum(disc, np.float32(0.0)))) / (np.float32(2.0) * np.maximum(a2, np.float32(1e-12)))
        z_side = oz + t_side * dz
        t_side = np.where((disc > 0) & (a2 > 1e-12) & (t_side > EPS) & (np.abs(z_side) <= h), t_side,
                          np.float32(np.inf))
        inv = np.float32(1.0) / dz
        t_cap = np.where(dz > 0, (-h - oz) * inv, (h - oz) * inv)
        xc = ox + t_cap * dx
        yc = oy + t_cap * dy
        t_cap = np.where((t_cap > EPS) & (xc * xc + yc * yc <= r * r), t_cap, np.float32(np.inf))
    side = t_side <= t_cap
    t = np.minimum(t_side, t_cap)
    tt = np.where(np.isfinite(t), t, np.float32(0.0))
    return t, side, (ox + tt * dx, oy + tt * dy, oz + tt * dz)


class PrimitiveSet:
    """Every primitive of a list of parts, stacked in world pose, for per-primitive camera casting."""

    def __init__(self, parts: list[Part]) -> None:
        self.parts = parts
        boxes = [p for p in parts if len(p.boxes)]
        cyls = [p for p in parts if len(p.cylinders)]
        cat = np.concatenate
        self.b_center = cat([p.w_box_center for p in boxes]) if boxes else np.zeros((0, 3))
        self.b_rot = cat([p.w_box_rot for p in boxes]) if boxes else np.zeros((0, 3, 3))
        self.b_half = cat([p.box_half for p in boxes]) if boxes else np.zeros((0, 3))
        self.b_mat = cat([p.box_mat for p in boxes]) if boxes else np.zeros((0, 6), np.int32)
        self.b_refl = cat([p.box_refl for p in boxes]) if boxes else np.zeros(0)
        self.b_part = cat([np.full(len(p.boxes), parts.index(p)) for p in boxes]).astype(np.int32) if boxes \
            else np.zeros(0, np.int32)
        self.c_center = cat([p.w_cyl_center for p in cyls]) if cyls else np.zeros((0, 3))
        self.c_rot = cat([p.w_cyl_rot for p in cyls]) if cyls else np.zeros((0, 3, 3))
        self.c_radius = cat([p.cyl_radius for p in cyls]) if cyls else np.zeros(0)
        self.c_hh = cat([p.cyl_hh for p in cyls]) if cyls else np.zeros(0)
        self.c_mat = cat([p.cyl_mat for p in cyls]) if cyls else np.zeros((0, 3), np.int32)
        self.c_refl = cat([p.cyl_refl for p in cyls]) if cyls else np.zeros(0)
        self.c_part = cat([np.full(len(p.cylinders), parts.index(p)) for p in cyls]).astype(np.int32) if cyls \
            else np.zeros(0, np.int32)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        # world corners of every primitive's bounding box
        self.b_corners = self.b_center[:, None, :] + np.einsum("mkj,mij->mki", signs[None] * self.b_half[:, None, :],
                                                               self.b_rot)
        c_half = np.column_stack([self.c_radius, self.c_radius, self.c_hh]) if len(self.c_hh) else np.zeros((0, 3))
        self.c_corners = self.c_center[:, None, :] + np.einsum("mkj,mij->mki", signs[None] * c_half[:, None, :],
                                                               self.c_rot)


def cast_plane_rays(origins: np.ndarray, dirs: np.ndarray, shell: Shell, parts: list[Part],
                    plane_point: np.ndarray, plane_normal: np.ndarray, margin: float = 150.0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays that (nearly) lie in one plane, as a 2-D laser's do: only primitives within ``margin`` of the
    plane are tested. Returns t (inf = miss), world normals and reflectivity per ray."""
    hits = cast_shell(origins, dirs, shell)
    t, normal, refl = hits.t.copy(), hits.normal.copy(), hits.reflectivity.astype(float).copy()
    prims = PrimitiveSet(parts)
    n = len(dirs)
    # each primitive is tested only against the rays whose azimuth in the scan plane can reach it: its
    # bounding sphere seen from the scan's centre, widened by how far the ray origins move during the scan
    pn = np.asarray(plane_normal, float) / np.linalg.norm(plane_normal)
    e1 = np.cross(pn, [0.0, 0.0, 1.0] if abs(pn[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pn, e1)
    ray_phi = np.arctan2(dirs @ e2, dirs @ e1)
    spread = float(np.max(np.linalg.norm(origins - plane_point, axis=1))) if n else 0.0
    for kind in ("b", "c"):
        corners = prims.b_corners if kind == "b" else prims.c_corners
        if len(corners) == 0:
            continue
        dist = (corners - plane_point) @ plane_normal
        keep = np.nonzero((dist.min(axis=1) < margin) & (dist.max(axis=1) > -margin))[0]
        if len(keep) == 0:
            continue
        centre = corners[keep].mean(axis=1)
        radius = np.max(np.linalg.norm(corners[keep] - centre[:, None, :], axis=2), axis=1) + spread + 1.0
        rel = centre - plane_point
        cx, cy = rel @ e1, rel @ e2
        reach = np.hypot(cx, cy)
        near = reach <= radius
        half = np.where(near, np.pi, np.arcsin(np.minimum(radius / np.maximum(reach, 1e-9), 1.0))) + 0.01
        diff = np.angle(np.exp(1j * (ray_phi[None, :] - np.arctan2(cy, cx)[:, None])))
        kk_local, rr = np.nonzero(np.abs(diff) <= half[:, None])
        if len(rr) == 0:
            continue
        kk = keep[kk_local]
        o, d = origins[rr], dirs[rr]
        if kind == "b":
            tp, axis, sign, _p = box_pairs(o, d, prims.b_center[kk], prims.b_rot[kk], prims.b_half[kk])
        else:
            tp, side, p = cylinder_pairs(o, d, prims.c_center[kk], prims.c_rot[kk], prims.c_radius[kk], prims.c_hh[kk])
        np.minimum.at(t, rr, tp)
        win = np.nonzero(np.isfinite(tp) & (tp == t[rr]))[0]
        if len(win) == 0:
            continue
        sel, k = rr[win], kk[win]
        if kind == "b":
            normal[sel] = prims.b_rot[k, :, axis[win]] * sign[win][:, None]
            refl[sel] = prims.b_refl[k]
        else:
            pw = p[win]
            rad = prims.c_radius[k]
            n_loc = np.where(side[win][:, None], np.column_stack([pw[:, 0] / rad, pw[:, 1] / rad, np.zeros(len(win))]),
                             np.column_stack([np.zeros(len(win)), np.zeros(len(win)), np.sign(pw[:, 2])]))
            normal[sel] = np.einsum("pij,pj->pi", prims.c_rot[k], n_loc)
            refl[sel] = prims.c_refl[k]
    return t, normal, refl
