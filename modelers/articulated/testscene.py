"""A small analytic depth renderer of a cabinet/refrigerator whose door or drawer is opened by an arm.

It exists so the articulated modeler can be tested and benchmarked across sizes, hinge sides and seeds
with exact ground truth, independently of the rig simulator. Scene in ``world`` (ENU, z up, mm): the
body's front face is the plane y = 0, the body extends to +y; the camera stands at y < 0 looking at it.
Objects are boxes (body walls with an open cavity behind the part, the part with its inner shelves or
drawer box, a handle), a cylinder + sphere arm from the operator's shoulder (below the head-mounted
camera) to the handle, the floor and a back wall. Each frame is ray-cast into a Kinect-like 640×480
depth image (fx = fy = 525) with Gaussian depth noise, random dropouts, hole blobs and no returns at
grazing incidence.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from headrig.modelers.articulated.geometry import project_on, transform_points
from headrig.modelers.articulated.surfaces import Intrinsics

OBJ_NONE, OBJ_STATIC, OBJ_PART, OBJ_ARM = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class SceneSpec:
    """Ground-truth scene of one opening sequence (mm, degrees)."""

    kind: str = "revolute"                               # "revolute" door or "prismatic" drawer
    body_size_mm: tuple[float, float, float] = (700.0, 650.0, 1700.0)   # w (x), d (y), h (z)
    part_size_mm: tuple[float, float, float] = (640.0, 50.0, 1000.0)    # w, t, h of the door/drawer front
    part_bottom_mm: float = 650.0
    offset_mm: float = 0.0                               # x of the part centre from the body centre
    hinge: str = "left"                                  # left / right (as seen from the front)
    travel: float = 90.0                                 # opening: degrees (door) or mm (drawer)
    frames: int = 60
    camera_mm: tuple[float, float, float] = (150.0, -2100.0, 1500.0)
    look_at_mm: tuple[float, float, float] | None = None
    roll_deg: float = 0.0                                # camera roll about its optical axis (head tilt)
    noise_mm: float = 5.0
    dropout: float = 0.01
    holes: int = 4
    seed: int = 0
    head_sway_mm: float = 0.0                            # camera moving (poses known) if > 0
    arm: bool = True
    width: int = 640
    height: int = 480


@dataclass(slots=True)
class Sequence:
    """Rendered frames and the ground truth."""

    spec: SceneSpec
    intrinsics: Intrinsics
    depth_mm: list[np.ndarray]                 # uint16 H×W per frame
    object_ids: list[np.ndarray]               # uint8 H×W per frame (OBJ_*)
    camera_poses: list[tuple[np.ndarray, np.ndarray]]   # (R_world_cam, t_world_cam mm) per frame
    stamps_ns: list[int]
    states: np.ndarray                         # joint state per frame (deg or mm)
    axis_point_mm: np.ndarray
    axis_dir: np.ndarray                       # positive = opening
    part_size_mm: tuple[float, float, float]
    extra: dict = field(default_factory=dict)


@dataclass(slots=True)
class _Box:
    lo: np.ndarray
    hi: np.ndarray
    obj: int
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))   # world_from_local
    trans: np.ndarray = field(default_factory=lambda: np.zeros(3))


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """R_world_cam of an optical camera (x right, y down, z forward) at ``position`` facing ``target``."""
    fwd = target - position
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd], axis=1)


def _project_bbox(corners_w: np.ndarray, r_wc: np.ndarray, t_wc: np.ndarray, intr: Intrinsics
                  ) -> tuple[int, int, int, int] | None:
    """Pixel rectangle covering the projection of world points (None: nothing visible; full image
    if some point is behind the camera)."""
    pc = (corners_w - t_wc) @ r_wc
    if np.all(pc[:, 2] <= 1.0):
        return None
    if np.any(pc[:, 2] <= 1.0):
        return 0, 0, intr.width, intr.height
    u = intr.fx * pc[:, 0] / pc[:, 2] + intr.cx
    v = intr.fy * pc[:, 1] / pc[:, 2] + intr.cy
    x0, x1 = int(max(0, np.floor(u.min()) - 1)), int(min(intr.width, np.ceil(u.max()) + 2))
    y0, y1 = int(max(0, np.floor(v.min()) - 1)), int(min(intr.height, np.ceil(v.max()) + 2))
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, y0, x1, y1


def _hit_box(o: np.ndarray, d: np.ndarray, b: _Box) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast one box (axis-aligned in its own frame): hit distance (inf = miss) and |cos incidence|."""
    ol = b.rot.T @ (o - b.trans)
    dl = transform_points(d, b.rot.T)      # rows: R^T d
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dl
        t1 = (b.lo - ol) * inv
        t2 = (b.hi - ol) * inv
    tn = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf)
    tf = np.nan_to_num(np.maximum(t1, t2), nan=np.inf)
    face = np.argmax(tn, axis=1)
    rows = np.arange(len(tn))
    tmin = tn[rows, face]
    tmax = np.min(tf, axis=1)
    t = np.where((tmax >= tmin) & (tmin > 1.0), tmin, np.inf)
    cos_inc = np.abs(dl[rows, face]) / np.linalg.norm(dl, axis=1)
    return t, cos_inc


def _hit_cylinder(o: np.ndarray, d: np.ndarray, p0: np.ndarray, p1: np.ndarray, radius: float, obj: int,
                  depth: np.ndarray, ids: np.ndarray, cos_inc: np.ndarray) -> None:
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    a = axis / length
    oc = o - p0
    da = project_on(d, a)
    dp = d - np.outer(da, a)
    op = oc - (oc @ a) * a
    qa = np.einsum("ij,ij->i", dp, dp)
    qb = 2.0 * project_on(dp, op)
    qc = float(op @ op) - radius * radius
    disc = qb * qb - 4 * qa * qc
    ok = disc > 0
    t = np.full(len(d), np.inf)
    t[ok] = (-qb[ok] - np.sqrt(disc[ok])) / (2 * qa[ok])
    s = (oc @ a) + t * da
    hit = ok & (t > 1.0) & (s >= 0) & (s <= length) & (t < depth)
    if hit.any():
        pts = o + t[hit, None] * d[hit]
        radial = pts - p0 - np.outer((pts - p0) @ a, a)
        n = radial / np.linalg.norm(radial, axis=1, keepdims=True)
        depth[hit] = t[hit]
        ids[hit] = obj
        cos_inc[hit] = np.abs(np.einsum("ij,ij->i", n, d[hit])) / np.linalg.norm(d[hit], axis=1)


def _hit_sphere(o: np.ndarray, d: np.ndarray, c: np.ndarray, radius: float, obj: int, depth: np.ndarray,
                ids: np.ndarray, cos_inc: np.ndarray) -> None:
    oc = o - c
    qa = np.einsum("ij,ij->i", d, d)
    qb = 2.0 * project_on(d, oc)
    qc = float(oc @ oc) - radius * radius
    disc = qb * qb - 4 * qa * qc
    ok = disc > 0
    t = np.full(len(d), np.inf)
    t[ok] = (-qb[ok] - np.sqrt(disc[ok])) / (2 * qa[ok])
    hit = ok & (t > 1.0) & (t < depth)
    if hit.any():
        pts = o + t[hit, None] * d[hit]
        n = (pts - c) / radius
        depth[hit] = t[hit]
        ids[hit] = obj
        cos_inc[hit] = np.abs(np.einsum("ij,ij->i", n, d[hit])) / np.linalg.norm(d[hit], axis=1)


class _Scene:
    def __init__(self, spec: SceneSpec) -> None:
        self.spec = spec
        bw, bd, bh = spec.body_size_mm
        pw, pt, ph = spec.part_size_mm
        self.pc_x = spec.offset_mm
        zb = spec.part_bottom_mm
        wall = 40.0
        # cavity behind the part (slightly smaller than the part's front)
        cx0, cx1 = self.pc_x - pw / 2 + 25, self.pc_x + pw / 2 - 25
        cz0, cz1 = zb + 25, zb + ph - 25
        cy1 = bd - wall
        x0, x1 = -bw / 2, bw / 2
        static = [
            _Box(np.array([x0, cy1, 0]), np.array([x1, bd, bh]), OBJ_STATIC),           # back
            _Box(np.array([x0, 0, 0]), np.array([cx0, cy1, bh]), OBJ_STATIC),           # left of cavity
            _Box(np.array([cx1, 0, 0]), np.array([x1, cy1, bh]), OBJ_STATIC),           # right
            _Box(np.array([cx0, 0, 0]), np.array([cx1, cy1, cz0]), OBJ_STATIC),         # below
            _Box(np.array([cx0, 0, cz1]), np.array([cx1, cy1, bh]), OBJ_STATIC),        # above
            _Box(np.array([cx0, 0.0, (cz0 + cz1) / 2 - 10]), np.array([cx1, cy1, (cz0 + cz1) / 2 + 10]),
                 OBJ_STATIC),                                                             # inner shelf
        ]
        if spec.kind == "prismatic":
            # a drawer in the cavity, not the inner shelf
            static.pop(5)
        self.static = static
        self.part_local: list[_Box] = []
        self.part_size = (pw, pt, ph)
        if spec.kind == "revolute":
            sign = -1.0 if spec.hinge == "left" else 1.0
            hx = self.pc_x + sign * pw / 2            # hinge on the chosen edge (left = -x)
            self.hinge_point = np.array([hx, 0.0, zb + ph / 2])
            # opening swings the free edge towards the camera (-y): rotation about +z by +θ for a left
            # hinge is towards +y, so a left hinge opens about -z
            self.axis_dir = np.array([0.0, 0.0, 1.0 if spec.hinge == "right" else -1.0])
            # part local frame = world frame at closed state, origin at the hinge point
            lx0, lx1 = self.pc_x - pw / 2 - hx, self.pc_x + pw / 2 - hx
            self.part_local.append(_Box(np.array([lx0, -pt, -ph / 2]), np.array([lx1, 0.0, ph / 2]), OBJ_PART))
            # inner shelves (door racks): a rack floor and its front lip, twice
            for zr in (-0.25 * ph, 0.2 * ph):
                self.part_local.append(_Box(np.array([lx0 + 40, 0.0, zr - 10]),
                                            np.array([lx1 - 40, 90.0, zr + 10]), OBJ_PART))
                self.part_local.append(_Box(np.array([lx0 + 40, 80.0, zr + 10]),
                                            np.array([lx1 - 40, 90.0, zr + 90]), OBJ_PART))
            hxl = (lx1 - 45) if spec.hinge == "left" else (lx0 + 45)
            self.handle_local = np.array([hxl, -pt - 45.0, 0.1 * ph])
            self.part_local.append(_Box(np.array([hxl - 12, -pt - 40, 0.1 * ph - 110]),
                                        np.array([hxl + 12, -pt, 0.1 * ph + 110]), OBJ_PART))
        else:
            self.hinge_point = np.array([self.pc_x, 0.0, zb + ph / 2])
            self.axis_dir = np.array([0.0, -1.0, 0.0])
            dd = min(bd - wall - 40, 450.0)
            ix0, ix1 = cx0 + 8 - self.pc_x, cx1 - 8 - self.pc_x
            iz0 = cz0 + 8 - (zb + ph / 2)
            iz1 = cz1 - 60 - (zb + ph / 2)
            lw = 15.0
            self.part_local += [
                _Box(np.array([-pw / 2, -pt, -ph / 2]), np.array([pw / 2, 0.0, ph / 2]), OBJ_PART),    # front
                _Box(np.array([ix0, 0.0, iz0]), np.array([ix0 + lw, dd, iz1]), OBJ_PART),            # left
                _Box(np.array([ix1 - lw, 0.0, iz0]), np.array([ix1, dd, iz1]), OBJ_PART),            # right
                _Box(np.array([ix0, dd - lw, iz0]), np.array([ix1, dd, iz1]), OBJ_PART),             # back
                _Box(np.array([ix0, 0.0, iz0]), np.array([ix1, dd, iz0 + lw]), OBJ_PART),            # bottom
            ]
            self.handle_local = np.array([0.0, -pt - 45.0, 0.3 * ph])
            self.part_local.append(_Box(np.array([-0.2 * pw, -pt - 40, 0.3 * ph - 12]),
                                        np.array([0.2 * pw, -pt, 0.3 * ph + 12]), OBJ_PART))

    _rays_key: tuple | None = None
    _rays: np.ndarray
    _rays_norm: np.ndarray

    def part_pose(self, state: float) -> tuple[np.ndarray, np.ndarray]:
        if self.spec.kind == "revolute":
            rot = Rotation.from_rotvec(self.axis_dir * np.radians(state)).as_matrix()
            return rot, self.hinge_point.copy()
        return np.eye(3), self.hinge_point + self.axis_dir * state

    def render(self, state: float, r_wc: np.ndarray, t_wc: np.ndarray, intr: Intrinsics,
               rng: np.random.Generator, shoulder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spec = self.spec
        w, h = intr.width, intr.height
        key = (r_wc.tobytes(), w, h)
        if self._rays_key != key:
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
            self._rays = transform_points(d_cam.reshape(-1, 3), r_wc)
            self._rays_norm = np.linalg.norm(self._rays, axis=1)
            self._rays_key = key
        d = self._rays
        depth = np.full(w * h, np.inf)
        ids = np.zeros(w * h, np.uint8)
        cos_inc = np.ones(w * h)
        rot, trans = self.part_pose(state)
        # floor (z = 0) and back wall (y = 2500) analytically
        with np.errstate(divide="ignore", invalid="ignore"):
            for axis, level in ((2, 0.0), (1, 2500.0)):
                t = (level - t_wc[axis]) / d[:, axis]
                t = np.where(t > 1.0, t, np.inf)
                near = t < depth
                depth[near] = t[near]
                ids[near] = OBJ_STATIC
                cos_inc[near] = np.abs(d[near, axis]) / self._rays_norm[near]
        boxes = list(self.static)
        for b in self.part_local:
            boxes.append(_Box(b.lo, b.hi, b.obj, rot, trans))
        img_d = d.reshape(h, w, 3)
        img_depth = depth.reshape(h, w)
        img_ids = ids.reshape(h, w)
        img_cos = cos_inc.reshape(h, w)
        for b in boxes:
            corners = np.array([[x, y, zz] for x in (b.lo[0], b.hi[0]) for y in (b.lo[1], b.hi[1])
                                for zz in (b.lo[2], b.hi[2])]) @ b.rot.T + b.trans
            rect = _project_bbox(corners, r_wc, t_wc, intr)
            if rect is None:
                continue
            x0, y0, x1, y1 = rect
            dd = img_d[y0:y1, x0:x1].reshape(-1, 3)
            t, ci = _hit_box(t_wc, dd, b)
            sub_depth = img_depth[y0:y1, x0:x1].reshape(-1)
            near = t < sub_depth
            if not near.any():
                continue
            sub_depth[near] = t[near]
            sub_ids = img_ids[y0:y1, x0:x1].reshape(-1)
            sub_cos = img_cos[y0:y1, x0:x1].reshape(-1)
            sub_ids[near] = b.obj
            sub_cos[near] = ci[near]
            img_depth[y0:y1, x0:x1] = sub_depth.reshape(y1 - y0, x1 - x0)
            img_ids[y0:y1, x0:x1] = sub_ids.reshape(y1 - y0, x1 - x0)
            img_cos[y0:y1, x0:x1] = sub_cos.reshape(y1 - y0, x1 - x0)
        if spec.arm:
            hand = rot @ self.handle_local + trans
            lo = np.minimum(shoulder, hand) - 60.0
            hi = np.maximum(shoulder, hand) + 60.0
            corners = np.array([[x, y, zz] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for zz in (lo[2], hi[2])])
            rect = _project_bbox(corners, r_wc, t_wc, intr)
            if rect is not None:
                x0, y0, x1, y1 = rect
                dd = img_d[y0:y1, x0:x1].reshape(-1, 3)
                sub = [a[y0:y1, x0:x1].reshape(-1).copy() for a in (img_depth, img_ids, img_cos)]
                _hit_cylinder(t_wc, dd, shoulder, hand, 45.0, OBJ_ARM, sub[0], sub[1], sub[2])
                _hit_sphere(t_wc, dd, hand, 55.0, OBJ_ARM, sub[0], sub[1], sub[2])
                for dst, src in zip((img_depth, img_ids, img_cos), sub):
                    dst[y0:y1, x0:x1] = src.reshape(y1 - y0, x1 - x0)
        # t is the optical depth because the camera-frame ray has z = 1
        z = depth.reshape(h, w)
        ids = ids.reshape(h, w)
        cos_inc = cos_inc.reshape(h, w)
        ok = np.isfinite(z) & (z < 8000)
        z = z + spec.noise_mm * rng.standard_normal(z.shape, dtype=np.float32)
        # grazing incidence gives no return (beyond ~82°), more dropouts from 70°
        drop = rng.random(z.shape, dtype=np.float32)
        grazing = cos_inc < 0.342
        p_drop = np.clip((np.degrees(np.arccos(np.clip(cos_inc[grazing], 0, 1))) - 70.0) / 12.0, 0.0, 1.0)
        ok &= drop >= spec.dropout
        ok[grazing] &= drop[grazing] >= p_drop
        for _ in range(spec.holes):
            hx, hy = rng.integers(0, w), rng.integers(0, h)
            rx, ry = rng.integers(3, 10), rng.integers(3, 10)
            ok[max(0, hy - ry):hy + ry, max(0, hx - rx):hx + rx] = False
        out = np.where(ok, np.round(z), 0).astype(np.uint16)
        ids = np.where(ok, ids, OBJ_NONE).astype(np.uint8)
        return out, ids


def opening_profile(n: int, travel: float) -> np.ndarray:
    """Closed for a few frames, a smooth (cosine) opening, held open for the last frames."""
    hold0 = max(2, n // 12)
    hold1 = max(2, n // 12)
    move = n - hold0 - hold1
    s = np.concatenate([np.zeros(hold0), (1 - np.cos(np.linspace(0, np.pi, move))) / 2, np.ones(hold1)])
    return travel * s


def render_sequence(spec: SceneSpec) -> Sequence:
    """Render the whole opening sequence of ``spec`` (frames at 30 Hz)."""
    rng = np.random.default_rng(spec.seed)
    scene = _Scene(spec)
    intr = Intrinsics.default_for(spec.width, spec.height)
    pw, pt, ph = spec.part_size_mm
    target = np.array(spec.look_at_mm) if spec.look_at_mm is not None else np.array(
        [spec.offset_mm, 0.0, spec.part_bottom_mm + ph / 2])
    cam0 = np.array(spec.camera_mm, float)
    # the operator stands beside the part on the handle side, half a metre in front of it, and steps
    # along with half the handle's motion (so the arm is not rigid with the part)
    handle0 = scene.part_pose(0.0)[0] @ scene.handle_local + scene.part_pose(0.0)[1]
    side = 1.0 if (spec.kind == "prismatic" or spec.hinge == "left") else -1.0
    shoulder0 = handle0 + np.array([side * 330.0, -480.0, 330.0])
    states = opening_profile(spec.frames, spec.travel)
    depth, ids, poses, stamps = [], [], [], []
    for i, st in enumerate(states):
        cam = cam0.copy()
        if spec.head_sway_mm > 0:
            phase = 2 * np.pi * i / max(spec.frames, 1)
            cam += spec.head_sway_mm * np.array([np.sin(phase), 0.3 * np.sin(2 * phase), 0.5 * np.cos(phase)])
        r_wc = look_at(cam, target)
        if spec.roll_deg:
            r_wc = r_wc @ Rotation.from_euler("z", spec.roll_deg, degrees=True).as_matrix()
        rot, trans = scene.part_pose(float(st))
        shoulder = shoulder0 + 0.5 * (rot @ scene.handle_local + trans - handle0)
        z, obj = scene.render(float(st), r_wc, cam, intr, rng, shoulder)
        depth.append(z)
        ids.append(obj)
        poses.append((r_wc, cam))
        stamps.append(1_700_000_000_000_000_000 + i * 33_333_333)
    if spec.kind == "revolute":
        axis_point = scene.hinge_point.copy()
    else:
        axis_point = scene.hinge_point + np.array([0.0, -pt / 2, 0.0])
    return Sequence(spec, intr, depth, ids, poses, stamps, states, axis_point, scene.axis_dir.copy(),
                    (pw, pt, ph), {"shoulder0_mm": shoulder0})


def _part_corners(spec: SceneSpec, state: float) -> np.ndarray:
    """World corners of the part's front box at a joint state (visibility checks)."""
    scene = _Scene(spec)
    rot, trans = scene.part_pose(state)
    front = scene.part_local[0]
    corners = np.array([[x, y, z] for x in (front.lo[0], front.hi[0]) for y in (front.lo[1], front.hi[1])
                        for z in (front.lo[2], front.hi[2])])
    return corners @ rot.T + trans


def random_spec(seed: int, kind: str | None = None, frames: int | None = None) -> SceneSpec:
    """A random but plausible opening sequence, reproducible from ``seed``.

    Doors 350–800 mm wide and 400–1800 mm high (cabinets to refrigerators), 18–70 mm thick, hinged left
    or right, opened 55–110°; drawers 280–800 × 90–350 mm, pulled out 120–450 mm (within their box).
    The head-mounted camera stands 0–600 mm to either side at eye height 1250–1800 mm, rolled up to
    ±6°, possibly swaying (poses known), 640×480 or 320×240, far enough back (up to 3.2 m) for the whole
    part, closed and open, to be in view; 5 mm depth noise, 0.5–2 % dropouts, a few holes.
    """
    rng = np.random.default_rng(seed)
    kind = kind or ("revolute" if rng.random() < 0.55 else "prismatic")
    if kind == "revolute":
        pw = float(rng.uniform(350, 800))
        ph = float(rng.uniform(max(400.0, 0.6 * pw), 1800))
        pt = float(rng.uniform(18, 70))
        bottom = float(rng.uniform(60, max(80.0, min(900.0, 1950.0 - ph))))
        travel = float(rng.uniform(55, 110))
        body_d = float(rng.uniform(400, 750))
    else:
        pw = float(rng.uniform(280, 800))
        ph = float(rng.uniform(90, 350))
        pt = float(rng.uniform(15, 40))
        bottom = float(rng.uniform(150, 1000))
        body_d = float(rng.uniform(420, 700))
        box_depth = min(body_d - 80.0, 450.0)
        travel = float(rng.uniform(120, min(450.0, 0.9 * box_depth)))
    side = float(rng.uniform(25, 90))
    offset = float(rng.uniform(-1, 1) * min(side - 25, 40)) if kind == "prismatic" else 0.0
    body = (pw + 2 * side, body_d, bottom + ph + float(rng.uniform(30, 300)))
    hinge = "left" if rng.random() < 0.5 else "right"
    width, height = (640, 480) if rng.random() < 0.7 else (320, 240)
    spec = SceneSpec(kind=kind, body_size_mm=body, part_size_mm=(pw, pt, ph), part_bottom_mm=bottom,
                     offset_mm=offset, hinge=hinge, travel=travel,
                     frames=int(frames if frames is not None else rng.integers(40, 71)),
                     noise_mm=5.0, dropout=float(rng.uniform(0.005, 0.02)), holes=int(rng.integers(2, 7)),
                     seed=seed, head_sway_mm=float(rng.uniform(10, 40)) if rng.random() < 0.35 else 0.0,
                     roll_deg=float(rng.uniform(-6, 6)), width=width, height=height)
    centre = np.array([offset, 0.0, bottom + ph / 2])
    opened = _part_corners(spec, travel)
    closed = _part_corners(spec, 0.0)
    intr = Intrinsics.default_for(width, height)
    lateral = float(rng.uniform(-600, 600))
    eye = float(rng.uniform(1250, 1800))
    extra = float(rng.uniform(0, 700))
    mid = 0.5 * (opened.mean(axis=0) + closed.mean(axis=0))
    target = centre + 0.3 * (mid - centre) + rng.uniform(-60, 60, 3)
    for dist in np.arange(1100.0, 3201.0, 50.0):
        cam = np.array([offset + lateral, -(dist + extra), eye])
        r_wc = look_at(cam, target)
        if spec.roll_deg:
            r_wc = r_wc @ Rotation.from_euler("z", spec.roll_deg, degrees=True).as_matrix()
        pc = (np.vstack([closed, opened]) - cam) @ r_wc
        u = intr.fx * pc[:, 0] / pc[:, 2] + intr.cx
        v = intr.fy * pc[:, 1] / pc[:, 2] + intr.cy
        margin = 0.04 * intr.width
        if (np.all(pc[:, 2] > 500) and np.all((u > margin) & (u < intr.width - margin))
                and np.all((v > margin) & (v < intr.height - margin))):
            break
    return replace(spec, camera_mm=(float(cam[0]), float(cam[1]), float(cam[2])),
                   look_at_mm=(float(target[0]), float(target[1]), float(target[2])))
