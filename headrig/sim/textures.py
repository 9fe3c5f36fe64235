"""Materials and procedural textures, packed into one mip-mapped atlas so shading is a single gather.

Textures are drawn once per scene from its seed (numpy + OpenCV drawing). Walls, ceilings and appliance
bodies get the little texture real ones have (paint mottling, a few millimetres of grain); printed objects,
posters, books and floors get the rich texture that feature trackers live on. Each :class:`Material` maps
surface millimetres to texels, either repeating (floors, walls) or clamped to one face (a box print).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


#: uint8 sRGB → float32 linear
SRGB_LUT = srgb_to_linear(np.arange(256))


@dataclass
class Material:
    """``mm_per_texel`` per axis; ``repeat`` tiles the texture, else it is clamped (one face)."""

    name: str
    texture: np.ndarray
    mm_per_texel: tuple[float, float]
    repeat: bool = True
    #: laser / IR reflectivity 0..1
    reflectivity: float = 0.8
    #: 0..1: how much of a highlight a surface shows (glossy appliance fronts, metal)
    specular: float = 0.0


class MaterialLibrary:
    """Collects materials and builds the atlas (call :meth:`build` once all are added)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.materials: list[Material] = []
        self._by_name: dict[str, int] = {}
        self.atlas: np.ndarray | None = None

    def add(self, material: Material) -> int:
        if material.name in self._by_name:
            return self._by_name[material.name]
        self.materials.append(material)
        self._by_name[material.name] = len(self.materials) - 1
        self.atlas = None
        return len(self.materials) - 1

    def get(self, name: str, make: Callable[[], Material]) -> int:
        """The id of material ``name``, making it on first use."""
        if name in self._by_name:
            return self._by_name[name]
        return self.add(make())

    def __getitem__(self, idx: int) -> Material:
        return self.materials[idx]

    def build(self) -> None:
        """Pack every texture and its mip chain into one uint8 atlas with lookup tables.

        Textures are resampled to power-of-two sizes (the mm-per-texel scale follows), so wrapping a texel
        index is a bit mask rather than a modulo.
        """
        levels: list[list[np.ndarray]] = []
        for i, m in enumerate(self.materials):
            h, w = m.texture.shape[:2]
            w2 = 1 << max(round(math.log2(max(w, 1))), 2)
            h2 = 1 << max(round(math.log2(max(h, 1))), 2)
            tex = m.texture
            if (w2, h2) != (w, h):
                tex = cv2.resize(tex, (w2, h2), interpolation=cv2.INTER_AREA if w2 < w else cv2.INTER_LINEAR)
                self.materials[i] = Material(m.name, tex, (m.mm_per_texel[0] * w / w2, m.mm_per_texel[1] * h / h2),
                                             m.repeat, m.reflectivity, m.specular)
            chain = [tex]
            while min(chain[-1].shape[:2]) > 4 and len(chain) < 9:
                h, w = chain[-1].shape[:2]
                chain.append(cv2.resize(chain[-1], (max(w // 2, 1), max(h // 2, 1)),
                                        interpolation=cv2.INTER_AREA))
            levels.append(chain)
        self.n_levels = max(len(c) for c in levels)
        # shelf packing, tallest first
        items = [(i, lvl, img) for i, chain in enumerate(levels) for lvl, img in enumerate(chain)]
        items.sort(key=lambda it: -it[2].shape[0])
        width = 2048
        x = y = shelf_h = 0
        placed = {}
        for i, lvl, img in items:
            h, w = img.shape[:2]
            if x + w > width:
                x, y, shelf_h = 0, y + shelf_h, 0
            placed[(i, lvl)] = (x, y, w, h)
            x += w
            shelf_h = max(shelf_h, h)
        height = y + shelf_h
        atlas = np.zeros((height, width, 3), np.uint8)
        for (i, lvl), (x0, y0, w, h) in placed.items():
            atlas[y0:y0 + h, x0:x0 + w] = levels[i][lvl]
        n, nl = len(self.materials), self.n_levels
        self.lut_x0 = np.zeros((n, nl), np.int32)
        self.lut_y0 = np.zeros((n, nl), np.int32)
        self.lut_w = np.ones((n, nl), np.int32)
        self.lut_h = np.ones((n, nl), np.int32)
        self.lut_scale = np.ones((n, nl), np.float32)
        for i, chain in enumerate(levels):
            _h0, w0 = chain[0].shape[:2]
            for lvl in range(nl):
                x0, y0, w, h = placed[(i, min(lvl, len(chain) - 1))]
                self.lut_x0[i, lvl], self.lut_y0[i, lvl] = x0, y0
                self.lut_w[i, lvl], self.lut_h[i, lvl] = w, h
                self.lut_scale[i, lvl] = w / w0
        self.mm_u = np.array([m.mm_per_texel[0] for m in self.materials], np.float32)
        self.mm_v = np.array([m.mm_per_texel[1] for m in self.materials], np.float32)
        self.repeat = np.array([m.repeat for m in self.materials], bool)
        self.specular = np.array([m.specular for m in self.materials], np.float32)
        self.reflectivity = np.array([m.reflectivity for m in self.materials], np.float32)
        self.atlas = atlas
        self.atlas_linear = SRGB_LUT[atlas]
        self.atlas_width = width
        self.atlas_flat = self.atlas_linear.reshape(-1, 3)
        # per (material, level): texels per mm and the region in the atlas, flattened for one gather
        self.inv_mm_min = (1.0 / np.minimum(self.mm_u, self.mm_v)).astype(np.float32)
        self.k_u = (self.lut_scale / self.mm_u[:, None]).ravel().astype(np.float32)
        self.k_v = (self.lut_scale / self.mm_v[:, None]).ravel().astype(np.float32)
        self.f_wmask = (self.lut_w.ravel() - 1).astype(np.int32)
        self.f_hmask = (self.lut_h.ravel() - 1).astype(np.int32)
        self.f_x0 = self.lut_x0.ravel()
        self.f_y0 = self.lut_y0.ravel()
        self.f_base = (self.f_y0 * width + self.f_x0).astype(np.int32)

    def sample(self, material: np.ndarray, u_mm: np.ndarray, v_mm: np.ndarray, footprint_mm: np.ndarray
               ) -> np.ndarray:
        """Linear RGB albedo (N×3 float32) at surface coordinates, mip level from the pixel footprint."""
        if self.atlas is None:
            self.build()
        lvl = np.log2(np.maximum(footprint_mm * np.take(self.inv_mm_min, material), np.float32(1.0)))
        lvl = np.minimum(lvl + np.float32(0.5), np.float32(self.n_levels - 1)).astype(np.int32)
        key = material * self.n_levels + lvl
        # texels per mm, wrap masks and the region's first texel of each pixel's (material, level)
        iu = (u_mm * np.take(self.k_u, key)).astype(np.int32) & np.take(self.f_wmask, key)
        hm = np.take(self.f_hmask, key)
        iv = hm - ((v_mm * np.take(self.k_v, key)).astype(np.int32) & hm)
        iv *= np.int32(self.atlas_width)
        iv += iu
        iv += np.take(self.f_base, key)
        return np.take(self.atlas_flat, iv, axis=0)


# --------------------------------------------------------------------------- texture painters


def _noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float) -> np.ndarray:
    """Smooth noise in [-1, 1] with features about ``scale_px`` texels large (tileable)."""
    h, w = shape
    small = rng.standard_normal((max(int(h / scale_px), 2), max(int(w / scale_px), 2))).astype(np.float32)
    big = cv2.resize(np.tile(small, (3, 3)), (w * 3, h * 3), interpolation=cv2.INTER_CUBIC)
    big = big[h:2 * h, w:2 * w]
    return np.clip(big / (np.abs(big).max() + 1e-6), -1, 1)


def _colour(base: tuple[int, int, int], var: np.ndarray, amount: float) -> np.ndarray:
    img = np.asarray(base, np.float32)[None, None, :] * (1.0 + amount * var[..., None])
    return np.clip(img, 0, 255).astype(np.uint8)


def paint(rng: np.random.Generator, rgb: tuple[int, int, int], size: int = 256, mottle: float = 0.025
          ) -> np.ndarray:
    """Painted plaster: faint low-frequency mottling and grain (poorly textured, as real walls are)."""
    var = 0.7 * _noise(rng, (size, size), 40) + 0.3 * _noise(rng, (size, size), 3)
    return _colour(rgb, var, mottle)


def carpet(rng: np.random.Generator, rgb: tuple[int, int, int], size: int = 256) -> np.ndarray:
    var = 0.5 * rng.standard_normal((size, size)).astype(np.float32) + 0.5 * _noise(rng, (size, size), 6)
    img = _colour(rgb, np.clip(var, -1.5, 1.5), 0.22)
    img[:2, :] = (img[:2, :] * 0.75).astype(np.uint8)
    img[:, :2] = (img[:, :2] * 0.75).astype(np.uint8)
    return img


def wood(rng: np.random.Generator, rgb: tuple[int, int, int], size: int = 256, planks: int = 0) -> np.ndarray:
    y, _x = np.mgrid[0:size, 0:size].astype(np.float32)
    warp = 6.0 * _noise(rng, (size, size), 30)
    grain = np.sin((y + warp) * 2 * np.pi / 9.0) * 0.5 + 0.3 * _noise(rng, (size, size), 4)
    img = _colour(rgb, grain, 0.10)
    if planks:
        step = size // planks
        for k in range(planks):
            tone = 1.0 + 0.08 * rng.standard_normal()
            img[k * step:(k + 1) * step] = np.clip(img[k * step:(k + 1) * step] * tone, 0, 255).astype(np.uint8)
            img[k * step:k * step + 1] = (img[k * step:k * step + 1] * 0.6).astype(np.uint8)
    return img


def tiles(rng: np.random.Generator, rgb: tuple[int, int, int], size: int = 256, n: int = 4) -> np.ndarray:
    img = _colour(rgb, _noise(rng, (size, size), 12), 0.06)
    step = size // n
    for k in range(n):
        img[k * step:k * step + 2, :] = 120
        img[:, k * step:k * step + 2] = 120
    return img


def ceiling(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    var = 0.6 * rng.standard_normal((size, size)).astype(np.float32) * 0.5 + 0.4 * _noise(rng, (size, size), 8)
    img = _colour((238, 238, 234), var, 0.03)
    img[:2, :] = 200
    img[:, :2] = 200
    return img


def metal(rng: np.random.Generator, rgb: tuple[int, int, int] = (150, 150, 155), size: int = 64) -> np.ndarray:
    var = _noise(rng, (size, size), 2) * 0.5
    return _colour(rgb, var, 0.06)


def fabric(rng: np.random.Generator, rgb: tuple[int, int, int], size: int = 128) -> np.ndarray:
    y, x = np.mgrid[0:size, 0:size]
    weave = ((x // 2 + y // 2) % 2).astype(np.float32) - 0.5
    var = 0.5 * weave + 0.5 * _noise(rng, (size, size), 10)
    return _colour(rgb, var, 0.12)


def skin(rng: np.random.Generator, rgb: tuple[int, int, int], size: int = 64) -> np.ndarray:
    return _colour(rgb, _noise(rng, (size, size), 8), 0.05)


def _text_block(img: np.ndarray, rng: np.random.Generator, x0: int, y0: int, x1: int, y1: int,
                colour: tuple[int, int, int], scale: float = 0.35) -> None:
    """Lines of pseudo-text (real Hershey glyphs) inside a rectangle."""
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ abcdefghijklmnopqrstuvwxyz 0123456789 %"
    line_h = max(int(22 * scale), 6)
    y = y0 + line_h
    while y < y1:
        n = int(rng.integers(8, 40))
        text = "".join(rng.choice(list(letters), n))
        cv2.putText(img, text, (x0, y), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
        y += line_h
    img[y1:, :] = img[y1:, :]


def print_face(rng: np.random.Generator, w: int, h: int, base: tuple[int, int, int], kind: str) -> np.ndarray:
    """A packaging face: ``front`` (logo, picture, title), ``back`` (text), ``side`` (table), ``end``."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = base
    accent = tuple(int(c) for c in rng.integers(0, 255, 3))
    dark = (30, 30, 40)
    if kind == "front":
        cv2.rectangle(img, (0, int(h * 0.62)), (w, int(h * 0.78)), accent, -1)
        for _ in range(9):
            c = tuple(int(v) for v in rng.integers(0, 255, 3))
            cx, cy = int(rng.integers(w // 5, 4 * w // 5)), int(rng.integers(h // 3, 2 * h // 3))
            cv2.circle(img, (cx, cy), int(rng.integers(w // 20, w // 6)), c, -1, cv2.LINE_AA)
        cv2.putText(img, "CRUNCH", (w // 12, h // 5), cv2.FONT_HERSHEY_DUPLEX, w / 260, dark, 2, cv2.LINE_AA)
        cv2.putText(img, "O's", (w // 8, h // 5 + int(h * 0.09)), cv2.FONT_HERSHEY_TRIPLEX, w / 300,
                    (250, 250, 250), 2, cv2.LINE_AA)
        _text_block(img, rng, w // 12, int(h * 0.8), w - w // 12, h - h // 30, dark, 0.3)
    elif kind == "back":
        cv2.rectangle(img, (w // 14, h // 14), (w - w // 14, h // 3), accent, -1)
        for _ in range(6):
            c = tuple(int(v) for v in rng.integers(0, 255, 3))
            x0, y0 = int(rng.integers(0, w - w // 4)), int(rng.integers(h // 14, h // 3 - h // 10))
            cv2.rectangle(img, (x0, y0), (x0 + w // 6, y0 + h // 12), c, -1)
        _text_block(img, rng, w // 14, h // 3 + 10, w - w // 14, h - h // 14, dark, 0.3)
    elif kind == "side":
        cv2.rectangle(img, (w // 10, h // 6), (w - w // 10, h - h // 6), (245, 245, 245), -1)
        for k in range(12):
            y = h // 6 + (k + 1) * (h - h // 3) // 13
            cv2.line(img, (w // 10, y), (w - w // 10, y), dark, 1)
        _text_block(img, rng, w // 8, h // 6, w - w // 8, h - h // 6, dark, 0.22)
    else:
        cv2.rectangle(img, (w // 8, h // 4), (w - w // 8, 3 * h // 4), accent, -1)
        _text_block(img, rng, w // 6, h // 4, w - w // 6, 3 * h // 4, dark, 0.25)
    return img


def picture(rng: np.random.Generator, w: int = 256, h: int = 320) -> np.ndarray:
    """A framed print: gradient sky, shapes, a frame."""
    img = np.zeros((h, w, 3), np.uint8)
    top, bottom = rng.integers(40, 255, 3), rng.integers(0, 200, 3)
    for y in range(h):
        a = y / max(h - 1, 1)
        img[y] = (top * (1 - a) + bottom * a).astype(np.uint8)
    for _ in range(int(rng.integers(8, 16))):
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        if rng.random() < 0.5:
            cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(8, w // 4)), c,
                       -1, cv2.LINE_AA)
        else:
            pts = rng.integers(0, [w, h], (3, 2)).astype(np.int32)
            cv2.fillConvexPoly(img, pts, c, cv2.LINE_AA)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (40, 30, 20), 8)
    return img


def whiteboard(rng: np.random.Generator, w: int = 384, h: int = 256) -> np.ndarray:
    img = np.full((h, w, 3), 246, np.uint8)
    for _ in range(6):
        c = [(20, 40, 160), (20, 20, 20), (170, 20, 20)][int(rng.integers(0, 3))]
        pts = np.cumsum(rng.normal(0, 6, (30, 2)), axis=0) + rng.integers(30, [w - 30, h - 30])
        cv2.polylines(img, [pts.astype(np.int32)], False, c, 2, cv2.LINE_AA)
    _text_block(img, rng, 20, 20, w - 20, h // 2, (30, 40, 150), 0.45)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (160, 160, 165), 6)
    return img


def calendar(rng: np.random.Generator, w: int = 256, h: int = 360) -> np.ndarray:
    img = np.full((h, w, 3), 250, np.uint8)
    img[: h // 2] = picture(rng, w, h // 2)
    for r in range(5):
        for c in range(7):
            x, y = 8 + c * (w - 16) // 7, h // 2 + 20 + r * (h // 2 - 30) // 5
            cv2.putText(img, str(1 + r * 7 + c), (x, y + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (30, 30, 30), 1,
                        cv2.LINE_AA)
    return img


def books(rng: np.random.Generator, w: int = 256, h: int = 128) -> np.ndarray:
    """Book spines standing on a board."""
    img = np.full((h, w, 3), 40, np.uint8)
    x = 0
    while x < w:
        bw = int(rng.integers(6, 22))
        bh = int(rng.integers(h // 2, h))
        c = tuple(int(v) for v in rng.integers(20, 230, 3))
        cv2.rectangle(img, (x, h - bh), (x + bw - 1, h - 1), c, -1)
        cv2.line(img, (x, h - bh + 8), (x + bw - 1, h - bh + 8), (230, 220, 160), 1)
        x += bw
    return img


def can_print(rng: np.random.Generator, rgb: tuple[int, int, int], w: int = 256, h: int = 256) -> np.ndarray:
    """A drink can's side (u around the can, v up)."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = rgb
    xs = np.arange(w)
    wave = (h * 0.5 + h * 0.12 * np.sin(xs * 2 * np.pi / w * 2)).astype(int)
    for x, y in zip(xs, wave):
        img[y:y + h // 14, x] = 245
    cv2.putText(img, "Cola", (w // 10, int(h * 0.4)), cv2.FONT_HERSHEY_SCRIPT_COMPLEX, 1.4, (250, 250, 250), 2,
                cv2.LINE_AA)
    cv2.putText(img, "Cola", (w // 10 + w // 2, int(h * 0.4)), cv2.FONT_HERSHEY_SCRIPT_COMPLEX, 1.4,
                (250, 250, 250), 2, cv2.LINE_AA)
    _text_block(img, rng, 6, int(h * 0.68), w - 6, int(h * 0.92), (250, 250, 250), 0.3)
    img[: h // 20] = 170
    img[-h // 20:] = 170
    return img
