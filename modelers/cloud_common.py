"""Small geometry shared by the stereo-edge modelers: box meshes, 1-D modes and runs, markers."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d

from headrig.messages import Marker
from headrig.modelers.base import Mesh

#: Triangles of a box whose 8 corners are ordered by (x, y, z) sign bits: index = 4·(x>0) + 2·(y>0) + (z>0).
BOX_FACES = np.array([
    [0, 1, 3], [0, 3, 2],  # −x
    [4, 6, 7], [4, 7, 5],  # +x
    [0, 4, 5], [0, 5, 1],  # −y
    [2, 3, 7], [2, 7, 6],  # +y
    [0, 2, 6], [0, 6, 4],  # −z
    [1, 5, 7], [1, 7, 3],  # +z
])


def box_corners(center: np.ndarray, axes: np.ndarray, size: Sequence[float]) -> np.ndarray:
    """8×3 corners of a box: ``axes`` columns are its unit axes, ``size`` its full extents along them."""
    signs = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], float) * 2 - 1
    half = np.asarray(size, float) / 2
    return np.asarray(center, float) + (signs * half) @ np.asarray(axes, float).T


def box_mesh(name: str, center: np.ndarray, axes: np.ndarray, size: Sequence[float],
             color_rgb: Sequence[int] | None = None) -> Mesh:
    vertices = box_corners(center, axes, size)
    colors = None if color_rgb is None else np.tile(np.asarray(color_rgb, np.uint8), (8, 1))
    return Mesh(name, vertices, BOX_FACES.copy(), colors)


def cylinder_mesh(name: str, base: np.ndarray, axis: np.ndarray, radius: float, height: float,
                  segments: int = 32, color_rgb: Sequence[int] | None = None) -> Mesh:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, a)
    x /= np.linalg.norm(x)
    y = np.cross(a, x)
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = radius * (np.outer(np.cos(ang), x) + np.outer(np.sin(ang), y))
    bottom = np.asarray(base, float) + ring
    top = bottom + a * height
    vertices = np.vstack([bottom, top, [base], [np.asarray(base, float) + a * height]])
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i],
                  [2 * segments, j, i], [2 * segments + 1, segments + i, segments + j]]
    colors = None if color_rgb is None else np.tile(np.asarray(color_rgb, np.uint8), (len(vertices), 1))
    return Mesh(name, vertices, np.asarray(faces), colors)


def box_marker(namespace: str, marker_id: int, center_mm: np.ndarray, axes: np.ndarray,
               size_mm: Sequence[float], color_rgba: tuple[float, float, float, float]) -> Marker:
    from scipy.spatial.transform import Rotation

    r = np.asarray(axes, float)
    if np.linalg.det(r) < 0:
        r = r * np.array([1.0, 1.0, -1.0])
    q = Rotation.from_matrix(r).as_quat()
    c = np.asarray(center_mm, float) / 1000.0
    s = np.asarray(size_mm, float) / 1000.0
    return Marker(namespace, marker_id, "cube", "world", (float(c[0]), float(c[1]), float(c[2])),
                  (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                  (float(s[0]), float(s[1]), float(s[2])), color_rgba)


def text_marker(namespace: str, marker_id: int, position_mm: np.ndarray, text: str) -> Marker:
    p = np.asarray(position_mm, float) / 1000.0
    return Marker(namespace, marker_id, "text", "world", (float(p[0]), float(p[1]), float(p[2])),
                  scale_m=(0.05, 0.05, 0.05), color_rgba=(1.0, 1.0, 1.0, 1.0), text=text)


def upper_mode(values: np.ndarray, bandwidth: float, min_fraction: float = 0.3,
               bin_width: float = 1.0) -> float | None:
    """The highest-valued mode of a 1-D sample whose density is at least ``min_fraction`` of the
    strongest mode's (Gaussian-smoothed histogram). E.g. the top edge of a slab among its edges."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return None
    lo, hi = v.min() - 4 * bandwidth, v.max() + 4 * bandwidth
    bins = max(int(np.ceil((hi - lo) / bin_width)), 3)
    hist, edges = np.histogram(v, bins=bins, range=(lo, hi))
    density = gaussian_filter1d(hist.astype(np.float64), bandwidth / bin_width)
    peaks = np.flatnonzero((density[1:-1] >= density[:-2]) & (density[1:-1] > density[2:])) + 1
    if len(peaks) == 0:
        return float(np.median(v))
    strong = peaks[density[peaks] >= min_fraction * density[peaks].max()]
    top = strong.max()
    centre = 0.5 * (edges[top] + edges[top + 1])
    near = v[np.abs(v - centre) < 1.5 * bandwidth]
    return float(np.mean(near)) if len(near) else float(centre)


def contiguous_extent(values: np.ndarray, start: float, gap: float, bin_width: float | None = None,
                      min_count: int = 1) -> tuple[float, float] | None:
    """The run of occupied ``bin_width`` bins containing ``start`` (gaps up to ``gap`` bridged):
    returns its (low, high) ends, or None if ``start``'s bin is empty."""
    v = np.sort(np.asarray(values, dtype=np.float64))
    if len(v) == 0:
        return None
    width = gap / 2 if bin_width is None else bin_width
    lo = min(v[0], start) - width
    idx = np.floor((v - lo) / width).astype(int)
    counts = np.bincount(idx)
    occupied = counts >= min_count
    s = int(np.floor((start - lo) / width))
    if s >= len(occupied):
        return None
    max_skip = max(int(np.ceil(gap / width)), 1)
    # Find the nearest occupied bin to start within one gap.
    if not occupied[s]:
        near = [k for k in range(max(0, s - max_skip), min(len(occupied), s + max_skip + 1)) if occupied[k]]
        if not near:
            return None
        s = min(near, key=lambda k: abs(k - s))
    left = right = s
    k = s
    while True:
        nxt = next((j for j in range(k - 1, max(-1, k - 1 - max_skip), -1) if occupied[j]), None)
        if nxt is None:
            break
        left = k = nxt
    k = s
    while True:
        nxt = next((j for j in range(k + 1, min(len(occupied), k + 1 + max_skip)) if occupied[j]), None)
        if nxt is None:
            break
        right = k = nxt
    inside = v[(idx >= left) & (idx <= right)]
    return float(inside.min()), float(inside.max())


def rotation_about_z(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
