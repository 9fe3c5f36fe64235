"""Where the wearer can walk: an occupancy grid of the floor and shortest paths around furniture.

Obstacles (walls, furniture footprints, open door leaves) are inflated by the wearer's clearance; paths come
from Dijkstra on the 8-connected grid (``scipy.sparse.csgraph``) and are shortened by line-of-sight.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from headrig.sim.scene import Scene, footprints

CELL_MM = 50.0


class FloorPlan:
    def __init__(self, scene: Scene, clearance_mm: float = 330.0) -> None:
        self.scene = scene
        self.clearance = clearance_mm
        w, d, _ = scene.room.size_mm
        self.nx = math.ceil(w / CELL_MM)
        self.ny = math.ceil(d / CELL_MM)
        self.blocked_raw = np.zeros((self.ny, self.nx), np.uint8)
        for _kind, _i, poly in footprints(scene):
            self.add_polygon(poly)
        self._inflate()

    def add_polygon(self, poly: list[tuple[float, float]] | np.ndarray) -> None:
        pts = np.array([[x / CELL_MM, y / CELL_MM] for x, y in poly], np.float32)
        cv2.fillPoly(self.blocked_raw, [np.round(pts * 16).astype(np.int32)], 1, shift=4)
        self._graph = None

    def _inflate(self) -> None:
        r = math.ceil(self.clearance / CELL_MM)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        grown = cv2.dilate(self.blocked_raw, kernel)
        grown[:r, :] = 1
        grown[-r:, :] = 1
        grown[:, :r] = 1
        grown[:, -r:] = 1
        self.blocked = grown.astype(bool)
        self._graph = None

    def block(self, poly: list[tuple[float, float]] | np.ndarray) -> None:
        """Add an obstacle (e.g. an open door leaf) and re-inflate."""
        self.add_polygon(poly)
        self._inflate()

    def cell(self, xy: tuple[float, float] | np.ndarray) -> tuple[int, int]:
        return (min(max(int(xy[1] // CELL_MM), 0), self.ny - 1), min(max(int(xy[0] // CELL_MM), 0), self.nx - 1))

    def centre(self, cell: tuple[int, int]) -> tuple[float, float]:
        return ((cell[1] + 0.5) * CELL_MM, (cell[0] + 0.5) * CELL_MM)

    def free(self, xy: tuple[float, float] | np.ndarray) -> bool:
        w, d, _ = self.scene.room.size_mm
        if not (0 <= xy[0] < w and 0 <= xy[1] < d):
            return False
        return not self.blocked[self.cell(xy)]

    def nearest_free(self, xy: tuple[float, float]) -> tuple[float, float]:
        if self.free(xy):
            return (float(xy[0]), float(xy[1]))
        free = np.argwhere(~self.blocked)
        if len(free) == 0:
            raise ValueError("the room has no free floor for the wearer")
        cy, cx = self.cell(xy)
        k = int(np.argmin((free[:, 0] - cy) ** 2 + (free[:, 1] - cx) ** 2))
        return self.centre((int(free[k, 0]), int(free[k, 1])))

    def _build_graph(self) -> None:
        ny, nx = self.ny, self.nx
        idx = np.arange(ny * nx).reshape(ny, nx)
        rows, cols, costs = [], [], []
        free = ~self.blocked
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            xa0, xa1 = max(0, -dx), nx - max(0, dx)
            a = idx[0:ny - dy, xa0:xa1]
            b = idx[dy:ny, xa0 + dx:xa1 + dx]
            ok = free[0:ny - dy, xa0:xa1] & free[dy:ny, xa0 + dx:xa1 + dx]
            rows.append(a[ok])
            cols.append(b[ok])
            costs.append(np.full(int(ok.sum()), math.hypot(dx, dy)))
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        w = np.concatenate(costs)
        self._graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([r, c]), np.concatenate([c, r]))),
                                 shape=(ny * nx, ny * nx)).tocsr()

    def line_free(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        n = max(int(math.hypot(b[0] - a[0], b[1] - a[1]) / (CELL_MM / 2)), 2)
        for s in np.linspace(0.0, 1.0, n):
            if not self.free((a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]))):
                return False
        return True

    def path(self, a: tuple[float, float], b: tuple[float, float]) -> list[tuple[float, float]]:
        """A short collision-free polyline from ``a`` to ``b`` (both snapped to free floor), ``b`` last."""
        a = self.nearest_free(a)
        b = self.nearest_free(b)
        if self.line_free(a, b):
            return [b]
        if getattr(self, "_graph", None) is None:
            self._build_graph()
        ca, cb = self.cell(a), self.cell(b)
        ia, ib = ca[0] * self.nx + ca[1], cb[0] * self.nx + cb[1]
        dist, pred = dijkstra(self._graph, indices=ia, return_predecessors=True)
        if not np.isfinite(dist[ib]):
            raise ValueError(f"no walkable path from {a} to {b}")
        cells = []
        k = ib
        while k != ia and k >= 0:
            cells.append(self.centre((k // self.nx, k % self.nx)))
            k = pred[k]
        pts = [a, *reversed(cells)]
        pts[-1] = b
        # string pulling
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.line_free(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return out[1:]
