"""The simulated stereo camera: rendered frames behind the same :class:`~.sources.Camera` interface.

A *renderer* is any callable ``frame_source(t_ns) -> (left_rgb, right_rgb)`` (H×W×3 uint8 each, ``t_ns`` =
exposure time on the host UNIX clock). :class:`TwinCamera` turns it into a camera with a frame clock, device
timestamps, jitter and occasional dropped frames, presented either as a side-by-side double-width frame
(so the real :class:`~.sources.SideBySideSource` split runs) or as one of two free-running cameras (so the
real :class:`~.frames.FramePairer` runs).

``url = "twin://pattern"`` uses the built-in :class:`PatternRenderer` (textured planes at known depths);
``url = "twin://NAME"`` a renderer registered with :func:`register_twin` (the scene simulator's). A renderer
may carry a ``calibration`` attribute (a :class:`~headrig.fusion.calibration.StereoCalibration`): the driver
then publishes it as camera_info when the rig config names no calibration file.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from headrig.calibration_io import StereoCalibration
from headrig.clock import monotonic_ns, now_ns
from headrig.errors import ConfigError

from .frames import CameraFrame
from .sources import Camera

Renderer = Callable[[int], tuple[np.ndarray, np.ndarray]]

_TWINS: dict[str, Renderer] = {}


def register_twin(name: str, twin: Renderer) -> None:
    """Make ``twin://NAME`` serve frames from ``twin`` (a ``frame_source(t_ns) -> (left, right)``)."""
    if not name or "/" in name:
        raise ValueError(f"twin name must be a non-empty word, found {name!r}")
    _TWINS[name] = twin


def unregister_twin(name: str) -> None:
    _TWINS.pop(name, None)


def twin_renderer(name: str, width: int, height: int, hfov_deg: float, baseline_m: float, seed: int = 0
                  ) -> Renderer:
    """The renderer behind ``twin://NAME`` (``pattern`` is built in)."""
    if name in _TWINS:
        return _TWINS[name]
    if name == "pattern":
        return PatternRenderer(width, height, hfov_deg, baseline_m, seed)
    known = ", ".join(sorted({"pattern", *_TWINS}))
    raise ConfigError(f"no stereo twin named {name!r} (known: {known}; the simulator registers its own "
                      "with headrig.drivers.stereo.twin.register_twin)")


class PatternRenderer:
    """A scripted scene for an ideal parallel stereo pair: a textured wall and a textured board in front of
    it moving sideways and in depth. :meth:`depth_m` gives the exact left-camera depth map."""

    def __init__(self, width: int = 640, height: int = 480, hfov_deg: float = 81.2, baseline_m: float = 0.09,
                 seed: int = 0, wall_depth_m: float = 3.0) -> None:
        self.width, self.height = width, height
        self.calibration = StereoCalibration.nominal(width, height, hfov_deg, baseline_m)
        self.focal_px = self.calibration.left.fx
        self.cx, self.cy = self.calibration.left.cx, self.calibration.left.cy
        self.baseline_m = baseline_m
        self.wall_depth_m = wall_depth_m
        rng = np.random.default_rng(seed)
        # about one texel per image pixel where each plane usually is (wall 3 m, board from 1 m), blurred so
        # the texture is band-limited: an aliased texture would look different to the two cameras
        self.texels_per_m = self.focal_px / wall_depth_m
        size = 1024
        noise = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
        self._wall = cv2.GaussianBlur(noise, (0, 0), 1.2)
        board_w = max(64, round(0.7 * self.focal_px / 1.0))
        noise2 = rng.integers(0, 256, (round(board_w * 5 / 7), board_w, 3), dtype=np.uint8)
        self._board = cv2.GaussianBlur(noise2, (0, 0), 1.2)
        edge = max(2, board_w // 60)
        self._board[:edge], self._board[-edge:] = 255, 255  # a light frame so the board reads as one object
        self._board[:, :edge], self._board[:, -edge:] = 255, 255

    def scene(self, t_ns: int) -> dict[str, float]:
        """Scripted poses at time ``t_ns``: wall texture shift, board centre and depth (m)."""
        t = (t_ns % (3600 * 10**9)) / 1e9
        return {
            "wall_shift_m": 0.15 * math.sin(0.4 * t),
            "board_x_m": 0.35 * math.sin(0.7 * t),
            "board_y_m": 0.1 * math.cos(0.5 * t),
            "board_depth_m": 1.3 + 0.3 * math.sin(0.3 * t),
            "board_w_m": 0.7,
            "board_h_m": 0.5,
        }

    def _plane(self, texture: np.ndarray, depth: float, cam_x: float, shift_x: float, shift_y: float,
               texels_per_m: float) -> np.ndarray:
        # image pixel (x, y) sees plane point X = (x - cx)·Z/f + cam_x; texture u = (X - shift)·tpm + centre
        a = depth * texels_per_m / self.focal_px
        tc = texture.shape[1] / 2.0
        bu = (-self.cx * depth / self.focal_px + cam_x - shift_x) * texels_per_m + tc
        bv = (-self.cy * depth / self.focal_px - shift_y) * texels_per_m + texture.shape[0] / 2.0
        m = np.array([[a, 0.0, bu], [0.0, a, bv]])
        return cv2.warpAffine(texture, m, (self.width, self.height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT_101)

    def _board_box(self, s: dict[str, float], cam_x: float) -> tuple[int, int, int, int]:
        z = s["board_depth_m"]
        x0 = self.focal_px * (s["board_x_m"] - s["board_w_m"] / 2 - cam_x) / z + self.cx
        x1 = self.focal_px * (s["board_x_m"] + s["board_w_m"] / 2 - cam_x) / z + self.cx
        y0 = self.focal_px * (s["board_y_m"] - s["board_h_m"] / 2) / z + self.cy
        y1 = self.focal_px * (s["board_y_m"] + s["board_h_m"] / 2) / z + self.cy
        return (max(0, math.ceil(x0)), min(self.width, math.ceil(x1)),
                max(0, math.ceil(y0)), min(self.height, math.ceil(y1)))

    def render(self, t_ns: int, cam_x: float) -> np.ndarray:
        """The view of a camera at ``cam_x`` metres along the baseline (0 = left, B = right)."""
        s = self.scene(t_ns)
        image = self._plane(self._wall, self.wall_depth_m, cam_x, s["wall_shift_m"], 0.0, self.texels_per_m)
        board_tpm = self._board.shape[1] / s["board_w_m"]
        board = self._plane(self._board, s["board_depth_m"], cam_x, s["board_x_m"], s["board_y_m"], board_tpm)
        x0, x1, y0, y1 = self._board_box(s, cam_x)
        if x1 > x0 and y1 > y0:
            image[y0:y1, x0:x1] = board[y0:y1, x0:x1]
        return image

    def __call__(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        return self.render(t_ns, 0.0), self.render(t_ns, self.baseline_m)

    def depth_m(self, t_ns: int) -> np.ndarray:
        """Exact depth (m) of every left-camera pixel."""
        s = self.scene(t_ns)
        depth = np.full((self.height, self.width), self.wall_depth_m, np.float32)
        x0, x1, y0, y1 = self._board_box(s, 0.0)
        if x1 > x0 and y1 > y0:
            depth[y0:y1, x0:x1] = s["board_depth_m"]
        return depth


class TwinCamera(Camera):
    """A simulated camera serving ``renderer`` frames at ``fps``.

    ``view``: ``side_by_side`` (one double-width frame with both images), ``left`` or ``right`` (one camera
    of a free-running pair). Frames whose index is in ``drop_frames``, or that lose a draw against
    ``drop_probability``, are never delivered (their slot stays empty, as when a USB camera drops a frame).
    ``jitter_ns`` (uniform ±) and ``phase_ns`` move the capture times, as for unsynchronised cameras.

    ``realtime``: frames come at their times on the host clock, stamped on a monotonic device clock (like a
    V4L2 buffer); a frame not collected within a period of its slot is lost, as with a real camera whose
    host falls behind. Otherwise they come as fast as asked, stamped on the UNIX clock from ``start_ns``.
    """

    def __init__(self, renderer: Renderer, fps: float, view: str = "side_by_side", realtime: bool = True,
                 drop_probability: float = 0.0, drop_frames: tuple[int, ...] = (), jitter_ns: int = 0,
                 phase_ns: int = 0, seed: int = 0, start_ns: int | None = None,
                 cache: dict[int, tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        if view not in ("side_by_side", "left", "right"):
            raise ValueError(f"twin view must be side_by_side, left or right, found {view!r}")
        if not 0.0 <= drop_probability < 1.0:
            raise ValueError(f"drop probability must be in [0, 1), found {drop_probability}")
        self.renderer = renderer
        self.period_ns = round(1e9 / fps)
        self.view = view
        self.realtime = realtime
        self.device_clock_is_unix = not realtime
        self.paced = realtime
        self.drop_probability = drop_probability
        self.drop_frames = frozenset(drop_frames)
        self.jitter_ns = jitter_ns
        self.phase_ns = phase_ns
        self.seed = seed
        self.start_ns = start_ns
        self.finished = False
        self.dropped = 0
        self.delivered = 0
        self._cache = cache if cache is not None else {}
        self._rng = np.random.default_rng(seed)
        self._index = 0
        self._t0_device = 0
        self._t0_unix = 0
        self._open = False

    def open(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._index = 0
        self._t0_unix = self.start_ns if self.start_ns is not None else now_ns()
        self._t0_device = monotonic_ns() if self.realtime else self._t0_unix
        self._open = True

    def _frame_time(self, index: int) -> int:
        jitter = int(self._rng.integers(-self.jitter_ns, self.jitter_ns + 1)) if self.jitter_ns else 0
        return self._t0_device + self.phase_ns + index * self.period_ns + jitter

    def _render(self, t_unix: int) -> tuple[np.ndarray, np.ndarray]:
        pair = self._cache.get(t_unix)
        if pair is None:
            pair = self.renderer(t_unix)
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[t_unix] = pair
        return pair

    def read(self, timeout_s: float) -> CameraFrame | None:
        from headrig.errors import DeviceDisconnectedError

        if not self._open:
            raise DeviceDisconnectedError("twin camera is not open")
        while True:
            if self.realtime:
                # a camera does not wait for a slow host: frames whose slot passed more than a period ago
                # were overwritten in the driver's buffers, so the next one delivered is the newest
                newest = (monotonic_ns() - self._t0_device - self.phase_ns) // self.period_ns - 1
                if newest > self._index:
                    self.dropped += int(newest - self._index)
                    self._index = int(newest)
            index = self._index
            t_dev = self._frame_time(index)
            if self.realtime:
                wait_s = (t_dev - monotonic_ns()) / 1e9
                if wait_s > timeout_s:
                    time.sleep(timeout_s)
                    return None
                if wait_s > 0:
                    time.sleep(wait_s)
            self._index += 1
            if index in self.drop_frames or (self.drop_probability and self._rng.random() < self.drop_probability):
                self.dropped += 1
                continue
            break
        # the scene is sampled at the frame's nominal slot, shared by both cameras of a pair
        t_scene = self._t0_unix + self.phase_ns + index * self.period_ns
        left, right = self._render(t_scene)
        if self.view == "side_by_side":
            image = np.hstack([left, right])
        else:
            image = left if self.view == "left" else right
        host = now_ns()
        self.delivered += 1
        return CameraFrame(image, t_dev, host, index + 1, "rgb")

    def close(self) -> None:
        self._open = False

    def describe(self) -> list[tuple[str, str]]:
        return [("twin.view", self.view), ("twin.dropped", str(self.dropped)),
                ("twin.delivered", str(self.delivered))]


def twin_calibration(renderer: Any) -> StereoCalibration | None:
    """The exact calibration a renderer declares (``renderer.calibration``), if any."""
    calib = getattr(renderer, "calibration", None)
    return calib if isinstance(calib, StereoCalibration) else None


__all__ = [
    "PatternRenderer",
    "Renderer",
    "TwinCamera",
    "register_twin",
    "twin_calibration",
    "twin_renderer",
    "unregister_twin",
]
