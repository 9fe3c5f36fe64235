"""Surface extraction from one organised depth image (paper section III-A, V-B).

Pipeline per frame, all vectorised (numpy + OpenCV):

1. depth → 3-D points with the pinhole intrinsics, on a grid of every ``step``-th pixel (default 2: a
   640×480 image is processed as 320×240, which keeps 76 800 measured points per frame and makes the
   whole extraction a few milliseconds; ``step=1`` processes every pixel);
2. normals of the triangle patches (i, j), (i+n, j), (i, j+m) with n = m = 4 image pixels, smoothed
   over the neighbours within ±4 pixels (the patch tangents are averaged before the cross product, so
   a noisy patch cannot dominate), oriented towards the camera;
3. region growing as an edge mask + connected components: two neighbours belong to one surface when
   their depth difference is below ``d_threshold(z)`` and the angle between the normals n = m = 4 pixels
   apart is below ``angle_threshold_deg`` (equation 1); regions then grow back over the edge band into
   depth-continuous unlabelled pixels;
4. per surface: the ellipsoid fit (centre, three axes, their lengths, area), the mean normal, contour
   points and a small sample of points + normals kept for the later modelling steps.

Everything is in millimetres in the camera's optical frame (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import distance

#: Kinect-like default intrinsics for 640×480 (fx = fy = 525, principal point at the image centre);
#: scaled with the image size when a depth image arrives without a CameraInfo.
DEFAULT_FOCAL_640 = 525.0


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics of the depth image (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @staticmethod
    def default_for(width: int, height: int) -> Intrinsics:
        """Kinect-like intrinsics (fx = fy = 525 at 640×480, 62.7° horizontal FOV) scaled to the size."""
        scale = width / 640.0
        return Intrinsics(DEFAULT_FOCAL_640 * scale, DEFAULT_FOCAL_640 * scale,
                          (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    @staticmethod
    def from_k(k: tuple[float, ...] | list[float], width: int, height: int) -> Intrinsics:
        return Intrinsics(float(k[0]), float(k[4]), float(k[2]), float(k[5]), width, height)

    def scaled_to(self, width: int, height: int) -> Intrinsics:
        """The same camera at another image size (e.g. a depth stream at half the colour resolution)."""
        if width == self.width and height == self.height:
            return self
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5,
                          width, height)


@dataclass(frozen=True, slots=True)
class SegmentationParams:
    """Thresholds of the region growing (equation 1) and of what counts as a surface."""

    step: int = 2                      # process every step-th pixel
    pixel_scale: float = 1.0           # 640 / image width: pixel sizes below are in 640-wide pixels
    patch_px: int = 4                  # n = m = 4: triangle patch size in image pixels
    smooth_px: int = 4                 # normals smoothed over neighbours within ±4 image pixels
    depth_noise_mm: float = 5.0        # σ of the depth noise (at least; 1.5 mm·z² beyond 1.8 m)
    angle_threshold_deg: float = 20.0  # normals n = m = 4 px apart differing more than this break
    min_region_px: int = 600           # smallest surface, in (640-wide) image pixels
    grow_iterations: int = 6           # grid steps the regions grow back over the edge band
    samples_per_surface: int = 256     # points (+ normals) kept per surface for modelling
    contour_points: int = 240          # contour points kept per surface
    merge_occluded: bool = True        # join coplanar pieces of one surface split by an occluder (an arm)
    merge_max_angle_deg: float = 8.0   # … whose planes agree within this angle …
    merge_max_gap_mm: float = 600.0    # … and whose facing edges are at most this far apart on the plane

    @property
    def ref_step(self) -> float:
        """The grid spacing in pixels of a 640-wide image of the same field of view."""
        return self.step * self.pixel_scale

    def depth_noise_at(self, z_mm: np.ndarray) -> np.ndarray:
        """σ of the depth at ``z_mm``: depth_noise_mm, growing as 1.5 mm·z² (Kinect-like) beyond."""
        z_m = z_mm * 1e-3
        return np.maximum(self.depth_noise_mm, 1.5 * z_m * z_m)

    def slope_mm(self, z_mm: np.ndarray) -> np.ndarray:
        """Depth step of a surface seen at 60° incidence over one grid spacing."""
        return self.ref_step * z_mm / DEFAULT_FOCAL_640 * 1.7320508

    def depth_threshold_mm(self, z_mm: np.ndarray) -> np.ndarray:
        """Largest depth step between neighbouring grid pixels of one surface at depth ``z_mm``:
        4√2 σ(z) of noise plus the 60°-incidence slope."""
        return 5.657 * self.depth_noise_at(z_mm) + self.slope_mm(z_mm)


@dataclass(slots=True, eq=False)
class Surface:
    """One extracted surface of one frame (camera frame, mm) and its descriptor."""

    label: int
    n_px: int                   # grid pixels
    centre_mm: np.ndarray       # ellipsoid centre (3,)
    axes: np.ndarray            # 3×3, columns = major, middle, minor (normal) axis; right-handed
    sigmas_mm: np.ndarray       # standard deviations along the axes (3,)
    area_mm2: float             # ellipse area π·(2σ1)(2σ2) (= w·h·π/3 for a w×h rectangle)
    normal: np.ndarray          # mean pixel normal, towards the camera (3,)
    contour_mm: np.ndarray      # K×3 contour points
    sample_mm: np.ndarray       # S×3 sample of the surface points
    sample_normals: np.ndarray  # S×3 their normals
    bbox_px: tuple[int, int, int, int] = (0, 0, 0, 0)   # x0, y0, x1, y1 in image pixels
    histogram: np.ndarray | None = None   # shape-context descriptor (filled by correspondence)
    r_max_mm: float = 0.0

    @property
    def planarity(self) -> float:
        """σ3 / σ2: ~0 for a plane, ~0.4 for a half cylinder seen from the side."""
        return float(self.sigmas_mm[2] / max(self.sigmas_mm[1], 1e-6))


@dataclass(slots=True, eq=False)
class FrameSurfaces:
    """What one depth frame leaves for the modelling: its surfaces and its grid label image."""

    stamp_ns: int
    frame_id: str
    surfaces: list[Surface]
    labels: np.ndarray             # grid label image (uint16, 0 = no surface)
    step: int
    intrinsics: Intrinsics
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def n_labels(self) -> int:
        """One more than the largest surface label (the size of a per-label lookup table)."""
        return max([s.label for s in self.surfaces], default=0) + 1


class RayGrid:
    """Per-pixel ray factors ((u - cx)/fx, (v - cy)/fy) for one grid, cached per intrinsics and step."""

    def __init__(self, intr: Intrinsics, step: int) -> None:
        u = np.arange(0, intr.width, step, dtype=np.float32)
        v = np.arange(0, intr.height, step, dtype=np.float32)
        self.intrinsics = intr
        self.step = step
        self.xr = np.ascontiguousarray(np.broadcast_to(((u - intr.cx) / intr.fx)[None, :], (len(v), len(u))))
        self.yr = np.ascontiguousarray(np.broadcast_to(((v - intr.cy) / intr.fy)[:, None], (len(v), len(u))))
        self.shape = (len(v), len(u))


def grid_depth(depth_mm: np.ndarray, step: int) -> np.ndarray:
    """Every step-th pixel of a depth image in mm, float32, 0 where there is no measurement."""
    z = depth_mm[::step, ::step]
    z = np.nan_to_num(z.astype(np.float32, copy=False), nan=0.0, posinf=0.0, neginf=0.0)
    z[z < 0] = 0.0
    return np.ascontiguousarray(z)


def points_from_depth(z: np.ndarray, rays: RayGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X, Y (mm) of grid depth ``z`` (0 → 0)."""
    return cv2.multiply(z, rays.xr), cv2.multiply(z, rays.yr), z


def compute_normals(x: np.ndarray, y: np.ndarray, z: np.ndarray, params: SegmentationParams,
                    jump_mm: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (H×W×3, towards the camera; 0 where undefined) of the smoothed triangle patches.

    The patch tangents P(i, j+s) - P(i, j-s) and P(i+s, j) - P(i-s, j) (s = patch_px / step grid
    pixels, i.e. the two triangle patches of n = m = 4 around the pixel) are dropped where they span
    a missing pixel or a depth jump, box-averaged over ±smooth_px, and crossed.
    """
    s = max(1, int(params.patch_px / params.ref_step))
    k = 2 * max(1, int(params.smooth_px / params.ref_step)) + 1
    valid = (z > 0).astype(np.float32)
    h, w = z.shape
    vx = np.zeros_like(valid)
    vy = np.zeros_like(valid)
    cv2.multiply(valid[:, 2 * s:], valid[:, :-2 * s], dst=vx[:, s:-s])
    cv2.multiply(valid[2 * s:], valid[:-2 * s], dst=vy[s:-s])
    if jump_mm is not None:
        # a tangent across a depth jump belongs to no surface: allow 2s grid steps of slope + noise
        lim = jump_mm + (2 * s - 1) * params.slope_mm(z)
        vx[:, s:-s] *= (np.abs(z[:, 2 * s:] - z[:, :-2 * s]) < lim[:, s:-s])
        vy[s:-s] *= (np.abs(z[2 * s:] - z[:-2 * s]) < lim[s:-s])

    def tangent(a: np.ndarray, axis: int, mask: np.ndarray) -> np.ndarray:
        out = np.zeros_like(a)
        if axis == 1:
            cv2.subtract(a[:, 2 * s:], a[:, :-2 * s], dst=out[:, s:-s])
        else:
            cv2.subtract(a[2 * s:], a[:-2 * s], dst=out[s:-s])
        return cv2.boxFilter(cv2.multiply(out, mask), -1, (k, k), normalize=False)

    ax, ay, az = (tangent(a, 1, vx) for a in (x, y, z))
    bx, by, bz = (tangent(a, 0, vy) for a in (x, y, z))
    # n = t_v × t_u points towards the camera for x right, y down, z forward
    nx = by * az - bz * ay
    ny = bz * ax - bx * az
    nz = bx * ay - by * ax
    length = cv2.magnitude(cv2.magnitude(nx, ny), nz)
    ok = (length > 1e-6) & (valid > 0)
    inv = np.zeros_like(length)
    np.divide(1.0, length, out=inv, where=ok)
    normals = cv2.merge([nx * inv, ny * inv, nz * inv])
    del h, w
    return normals


def edge_mask(z: np.ndarray, normals: np.ndarray, params: SegmentationParams,
              jump_mm: np.ndarray) -> np.ndarray:
    """True where a grid pixel is not inside a smooth surface (equation 1 broken, or no data)."""
    nx, ny, nz = cv2.split(normals)
    # pixels without a normal have all three components 0
    edges = (z <= 0) | ((nx == 0) & (ny == 0) & (nz == 0))
    # depth jumps between 4-neighbours: the farther pixel of the pair is the edge
    dz = z[:, 1:] - z[:, :-1]
    jump = np.abs(dz) > jump_mm[:, 1:]
    edges[:, 1:] |= jump & (dz > 0)
    edges[:, :-1] |= jump & (dz <= 0)
    dz = z[1:] - z[:-1]
    jump = np.abs(dz) > jump_mm[1:]
    edges[1:] |= jump & (dz > 0)
    edges[:-1] |= jump & (dz <= 0)
    # normals n = m = patch_px apart: the midpoint breaks when they differ by more than the threshold
    s = max(1, int(params.patch_px / params.ref_step))
    cos_thr = np.float32(np.cos(np.radians(params.angle_threshold_deg)))
    def dot(a: tuple[slice, slice], b: tuple[slice, slice]) -> np.ndarray:
        return cv2.add(cv2.add(cv2.multiply(nx[a], nx[b]), cv2.multiply(ny[a], ny[b])), cv2.multiply(nz[a], nz[b]))

    cols, rows = slice(None), slice(None)
    edges[:, s:-s] |= dot((cols, slice(2 * s, None)), (cols, slice(None, -2 * s))) < cos_thr
    edges[s:-s] |= dot((slice(2 * s, None), rows), (slice(None, -2 * s), rows)) < cos_thr
    return edges


def grow_labels(labels: np.ndarray, z: np.ndarray, jump_mm: np.ndarray, normals: np.ndarray,
                cos_threshold: float, iterations: int) -> None:
    """Grow labels (in place) into unlabelled, measured pixels that continue a neighbour's surface:
    depth step below ``jump_mm`` and normals within the angle threshold (pixels without a normal stay)."""
    h, w = labels.shape
    pad_lab = np.zeros((h + 2, w + 2), np.int32)
    pad_lab[1:-1, 1:-1] = labels
    pad_z = np.zeros((h + 2, w + 2), np.float32)
    pad_z[1:-1, 1:-1] = z
    pad_thr = np.zeros((h + 2, w + 2), np.float32)
    pad_thr[1:-1, 1:-1] = jump_mm
    pad_n = np.zeros((h + 2, w + 2, 3), np.float32)
    pad_n[1:-1, 1:-1] = normals
    flat_lab = pad_lab.ravel()
    flat_z = pad_z.ravel()
    flat_thr = pad_thr.ravel()
    flat_n = pad_n.reshape(-1, 3)
    todo_mask = (pad_lab == 0) & (pad_z > 0)
    offsets = (1, -1, w + 2, -(w + 2))
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    for _ in range(iterations):
        # only unlabelled pixels with a labelled 4-neighbour can be reached this round
        near = cv2.dilate((pad_lab > 0).view(np.uint8), cross)
        todo = np.flatnonzero(todo_mask & near.view(bool))
        if todo.size == 0:
            break
        new_lab = np.zeros(todo.size, np.int32)
        zt = flat_z[todo]
        thr = flat_thr[todo]
        nt = flat_n[todo]
        for off in offsets:
            nb = todo + off
            lab = flat_lab[nb]
            ok = (new_lab == 0) & (lab > 0) & (np.abs(flat_z[nb] - zt) < thr)
            if ok.any():
                cand = np.flatnonzero(ok)
                dots = np.einsum("ij,ij->i", nt[cand], flat_n[nb[cand]])
                ok[cand[dots < cos_threshold]] = False
            new_lab[ok] = lab[ok]
        got = new_lab > 0
        if not got.any():
            break
        flat_lab[todo[got]] = new_lab[got]
        todo_mask.ravel()[todo[got]] = False
    labels[...] = pad_lab[1:-1, 1:-1]


def _sym_eigh(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vals, vecs = np.linalg.eigh(cov)           # ascending
    return vals[:, ::-1], vecs[:, :, ::-1]      # descending: major, middle, minor


def extract_surfaces(depth_mm: np.ndarray, intr: Intrinsics, params: SegmentationParams | None = None,
                     rays: RayGrid | None = None, stamp_ns: int = 0, frame_id: str = "") -> FrameSurfaces:
    """Region growing + per-surface ellipsoid fit on one depth image (mm, 0/NaN = no data)."""
    import time

    params = params or SegmentationParams()
    t0 = time.perf_counter()
    if rays is None or rays.intrinsics != intr or rays.step != params.step:
        rays = RayGrid(intr, params.step)
    z = grid_depth(depth_mm, params.step)
    if z.shape != rays.shape:
        raise ValueError(f"depth image {depth_mm.shape[1]}x{depth_mm.shape[0]} does not match the "
                         f"intrinsics {intr.width}x{intr.height}")
    x, y, _ = points_from_depth(z, rays)
    jump = params.depth_threshold_mm(z).astype(np.float32)
    normals = compute_normals(x, y, z, params, jump)
    t1 = time.perf_counter()
    edges = edge_mask(z, normals, params, jump)
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats((~edges).view(np.uint8), connectivity=4,
                                                               ltype=cv2.CV_32S)
    min_px = max(8, int(params.min_region_px / (params.ref_step * params.ref_step)))
    keep = stats[:, cv2.CC_STAT_AREA] >= min_px
    keep[0] = False
    remap = np.zeros(n_lab, np.int32)
    remap[keep] = np.arange(1, int(keep.sum()) + 1)
    labels = remap[labels]
    grow_labels(labels, z, 0.6 * jump, normals, float(np.cos(np.radians(params.angle_threshold_deg))),
                params.grow_iterations)
    t2 = time.perf_counter()
    surfaces = describe_surfaces(labels, x, y, z, normals, params)
    if params.merge_occluded:
        surfaces = merge_occluded_coplanar(surfaces, labels, z, rays, params)
    t3 = time.perf_counter()
    out = FrameSurfaces(stamp_ns, frame_id, surfaces, labels.astype(np.uint16), params.step, intr)
    out.timings_ms = {"normals": (t1 - t0) * 1e3, "segmentation": (t2 - t1) * 1e3,
                      "surfaces": (t3 - t2) * 1e3}
    return out


def _group(labels_of: np.ndarray, n_lab: int) -> tuple[np.ndarray, np.ndarray]:
    """Order of ``labels_of`` grouping equal labels, and each label's start in that order."""
    order = np.argsort(labels_of.astype(np.uint16), kind="stable")
    return order, np.searchsorted(labels_of[order], np.arange(n_lab + 1))


def describe_surfaces(labels: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, normals: np.ndarray,
                      params: SegmentationParams) -> list[Surface]:
    """Ellipsoid fit, mean normal, contour and point sample of every label > 0 (vectorised over labels)."""
    n_lab = int(labels.max()) + 1 if labels.size else 1
    if n_lab <= 1:
        return []
    h, w = labels.shape
    flat = labels.ravel()
    px = x.ravel().astype(np.float64)
    py = y.ravel().astype(np.float64)
    pz = z.ravel().astype(np.float64)
    nflat = normals.reshape(-1, 3)
    # a fixed sparse lattice of pixels supplies the point samples (no sort of every pixel)
    lattice = _sample_lattice(h, w)
    lsel = lattice[flat[lattice] > 0]
    sorder, sstarts = _group(flat[lsel], n_lab)
    # second moments about a per-frame reference point near the data keep the float64 cancellation harmless
    lab = flat.astype(np.intp)
    count = np.bincount(lab, minlength=n_lab).astype(np.float64)
    cnt = np.maximum(count, 1.0)
    ref = np.array([px[lsel].mean(), py[lsel].mean(), pz[lsel].mean()]) if lsel.size else np.zeros(3)
    qx, qy, qz = px - ref[0], py - ref[1], pz - ref[2]
    mc = np.stack([np.bincount(lab, a, n_lab) / cnt for a in (qx, qy, qz)], axis=1)
    mean = mc + ref
    cov = np.empty((n_lab, 3, 3))
    for i, j, a, b in ((0, 0, qx, qx), (0, 1, qx, qy), (0, 2, qx, qz), (1, 1, qy, qy), (1, 2, qy, qz),
                       (2, 2, qz, qz)):
        c = np.bincount(lab, a * b, n_lab) / cnt - mc[:, i] * mc[:, j]
        cov[:, i, j] = c
        cov[:, j, i] = c
    mean_n = np.stack([np.bincount(lab, nflat[:, k], n_lab) for k in range(3)], axis=1)
    vals, vecs = _sym_eigh(cov[1:])
    vals = np.maximum(vals, 0.0)

    # contour: labelled pixels with a 4-neighbour of another label
    boundary = np.zeros(labels.shape, bool)
    ne = labels[:, 1:] != labels[:, :-1]
    boundary[:, 1:] |= ne
    boundary[:, :-1] |= ne
    ne = labels[1:] != labels[:-1]
    boundary[1:] |= ne
    boundary[:-1] |= ne
    bsel = np.flatnonzero(boundary.ravel() & (flat > 0))
    border, bstarts = _group(flat[bsel], n_lab)
    boxes = ndimage.find_objects(labels, max_label=n_lab - 1)

    surfaces: list[Surface] = []
    for k in range(1, n_lab):
        if count[k] < 3:
            continue
        axes = vecs[k - 1].copy()
        mn = mean_n[k]
        if np.dot(axes[:, 2], mn) < 0:
            axes[:, 2] = -axes[:, 2]
        axes[:, 1] = np.cross(axes[:, 2], axes[:, 0])
        sig = np.sqrt(vals[k - 1])
        sidx = lsel[sorder[sstarts[k]:sstarts[k + 1]]]
        if sidx.size > params.samples_per_surface:
            sidx = sidx[:: int(np.ceil(sidx.size / params.samples_per_surface))]
        bidx = bsel[border[bstarts[k]:bstarts[k + 1]]]
        if bidx.size > params.contour_points:
            bidx = bidx[:: int(np.ceil(bidx.size / params.contour_points))]
        norm_len = float(np.linalg.norm(mn))
        box = boxes[k - 1]
        assert box is not None
        rs, cs = box
        surfaces.append(Surface(
            label=k, n_px=int(count[k]), centre_mm=mean[k].copy(), axes=axes, sigmas_mm=sig,
            area_mm2=float(np.pi * 4.0 * sig[0] * sig[1]),
            normal=mn / norm_len if norm_len > 0 else axes[:, 2].copy(),
            contour_mm=np.stack([px[bidx], py[bidx], pz[bidx]], axis=1),
            sample_mm=np.stack([px[sidx], py[sidx], pz[sidx]], axis=1),
            sample_normals=nflat[sidx].astype(np.float64),
            bbox_px=(cs.start * params.step, rs.start * params.step, (cs.stop - 1) * params.step,
                     (rs.stop - 1) * params.step),
        ))
    return surfaces


_LATTICES: dict[tuple[int, int], np.ndarray] = {}


def _sample_lattice(h: int, w: int, every: int = 7) -> np.ndarray:
    """Flat indices of a fixed pseudo-random 1/every subset of an h×w grid (cached)."""
    key = (h, w)
    if key not in _LATTICES:
        rng = np.random.default_rng(12345)
        _LATTICES[key] = np.sort(rng.choice(h * w, size=(h * w) // every, replace=False))
    return _LATTICES[key]


def _combine(parts: list[Surface], params: SegmentationParams) -> Surface:
    """One surface from several pieces of it: exact combined moments, pooled contour and sample."""
    counts = np.array([float(p.n_px) for p in parts])
    total = counts.sum()
    centres = np.array([p.centre_mm for p in parts])
    mean = (centres * counts[:, None]).sum(0) / total
    cov = np.zeros((3, 3))
    for p, c in zip(parts, counts):
        d = p.centre_mm - mean
        cov += c * ((p.axes * p.sigmas_mm ** 2) @ p.axes.T + np.outer(d, d))
    cov /= total
    vals, vecs = np.linalg.eigh(cov)
    vals, axes = np.maximum(vals[::-1], 0.0), vecs[:, ::-1].copy()
    mean_n = (np.array([p.normal for p in parts]) * counts[:, None]).sum(0)
    if axes[:, 2] @ mean_n < 0:
        axes[:, 2] = -axes[:, 2]
    axes[:, 1] = np.cross(axes[:, 2], axes[:, 0])
    sig = np.sqrt(vals)
    contour = np.concatenate([p.contour_mm for p in parts])
    if len(contour) > params.contour_points:
        contour = contour[:: int(np.ceil(len(contour) / params.contour_points))]
    sample = np.concatenate([p.sample_mm for p in parts])
    sample_n = np.concatenate([p.sample_normals for p in parts])
    if len(sample) > params.samples_per_surface:
        k = int(np.ceil(len(sample) / params.samples_per_surface))
        sample, sample_n = sample[::k], sample_n[::k]
    boxes = np.array([p.bbox_px for p in parts])
    norm = float(np.linalg.norm(mean_n))
    return Surface(label=parts[0].label, n_px=int(total), centre_mm=mean, axes=axes, sigmas_mm=sig,
                   area_mm2=float(np.pi * 4.0 * sig[0] * sig[1]),
                   normal=mean_n / norm if norm > 0 else axes[:, 2].copy(), contour_mm=contour,
                   sample_mm=sample, sample_normals=sample_n,
                   bbox_px=(int(boxes[:, 0].min()), int(boxes[:, 1].min()), int(boxes[:, 2].max()),
                            int(boxes[:, 3].max())))


def merge_occluded_coplanar(surfaces: list[Surface], labels: np.ndarray, z: np.ndarray, rays: RayGrid,
                            params: SegmentationParams) -> list[Surface]:
    """Join the pieces of one plane that something in front of it (the arm opening a door, a person)
    splits (labels relabelled in place).

    Two planar surfaces are one when their planes agree (angle, offsets) and the image line between their
    nearest contour points crosses only pixels in front of the plane (the occluder), without data, or on
    the plane itself — never a pixel behind it (a gap between two fronts shows what is behind them).
    Coplanar pieces that touch (split by an edge band that grew back) are joined too.
    """
    n = len(surfaces)
    if n < 2:
        return surfaces
    planar = [i for i, s in enumerate(surfaces) if s.planarity <= 0.2 and s.sigmas_mm[1] > 0]
    if len(planar) < 2:
        return surfaces
    intr = rays.intrinsics
    step = rays.step
    h, w = z.shape
    cos_max = np.cos(np.radians(params.merge_max_angle_deg))
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    pix: dict[int, np.ndarray] = {}

    def contour_px(i: int) -> np.ndarray:
        if i not in pix:
            c = surfaces[i].contour_mm
            zc = np.maximum(c[:, 2], 1.0)
            pix[i] = np.stack([(intr.fx * c[:, 0] / zc + intr.cx) / step, (intr.fy * c[:, 1] / zc + intr.cy) / step],
                              axis=1)
        return pix[i]

    for ia, a in enumerate(planar):
        sa = surfaces[a]
        na = sa.axes[:, 2]
        for b in planar[ia + 1:]:
            sb = surfaces[b]
            nb = sb.axes[:, 2]
            if abs(float(na @ nb)) < cos_max or root(a) == root(b):
                continue
            d = sb.centre_mm - sa.centre_mm
            dist = float(np.linalg.norm(d))
            z_ref = 0.5 * (sa.centre_mm[2] + sb.centre_mm[2])
            tol = 4.0 * float(params.depth_noise_at(np.array(z_ref))) + 0.02 * dist
            if abs(float(na @ d)) > tol or abs(float(nb @ d)) > tol:
                continue
            pa, pb = contour_px(a), contour_px(b)
            if len(pa) == 0 or len(pb) == 0:
                continue
            # nearest contour points (image plane, grid pixels)
            d2 = distance.cdist(pa, pb, "sqeuclidean")
            k = int(np.argmin(d2))
            qa, qb = pa[k // len(pb)], pb[k % len(pb)]
            ca, cb = sa.contour_mm[k // len(pb)], sb.contour_mm[k % len(pb)]
            if float(np.linalg.norm(ca - cb)) > params.merge_max_gap_mm:
                continue
            steps = int(np.ceil(np.max(np.abs(qb - qa)))) + 1
            t = np.linspace(0.0, 1.0, max(steps, 2))
            jj = np.clip(np.round(qa[0] + t * (qb[0] - qa[0])).astype(int), 0, w - 1)
            ii = np.clip(np.round(qa[1] + t * (qb[1] - qa[1])).astype(int), 0, h - 1)
            lab = labels[ii, jj]
            zm = z[ii, jj]
            # the plane's depth along each pixel's ray
            n_avg = na if na @ nb >= 0 else -na
            ray = np.stack([rays.xr[ii, jj], rays.yr[ii, jj], np.ones(len(ii), np.float32)], axis=1)
            denom = ray @ n_avg
            z_plane = np.where(np.abs(denom) > 1e-6, float(n_avg @ sa.centre_mm) / np.where(
                np.abs(denom) > 1e-6, denom, 1.0), 0.0)
            band = 4.0 * params.depth_noise_at(z_plane) + params.slope_mm(z_plane)
            own = (lab == sa.label) | (lab == sb.label)
            behind = (zm > 0) & (zm > z_plane + band) & ~own
            if behind.sum() <= max(1, 0.05 * len(t)):
                parent[root(b)] = root(a)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    if all(len(g) == 1 for g in groups.values()):
        return surfaces
    lut = np.arange(int(labels.max()) + 1, dtype=labels.dtype)
    out = []
    for g in groups.values():
        if len(g) == 1:
            out.append(surfaces[g[0]])
            continue
        merged = _combine([surfaces[i] for i in g], params)
        for i in g[1:]:
            lut[surfaces[i].label] = merged.label
        out.append(merged)
    labels[...] = lut[labels]
    return out
