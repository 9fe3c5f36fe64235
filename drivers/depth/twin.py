"""The simulated depth camera: a depth renderer behind a frame clock, as :mod:`.device` reads it.

A *depth source* is any callable ``source(t_ns) -> uint16 H×W`` depth image in millimetres (0 = no
measurement) for an exposure at host UNIX time ``t_ns``, with a method ``camera_info() -> dict`` giving the
``sensor_msgs/CameraInfo`` fields (``width``, ``height``, ``distortion_model``, ``d``, ``k``, ``r``, ``p``) of
its exact model. ``twin://NAME`` serves the source registered as NAME; ``twin://pattern`` is a built-in
scene (a wall with a box moving in front of it) for the driver's own tests.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np

from headrig.clock import monotonic_ns, now_ns
from headrig.errors import ConfigError, DeviceDisconnectedError


class DepthSource(Protocol):
    def __call__(self, t_ns: int) -> np.ndarray: ...

    def camera_info(self) -> dict[str, Any]: ...


_TWINS: dict[str, DepthSource] = {}


def register_twin(name: str, source: DepthSource) -> str:
    """Make ``twin://NAME`` (on a ``depth`` device) serve ``source``; returns that URL."""
    if not name or "/" in name:
        raise ValueError(f"depth twin name must be a non-empty word, found {name!r}")
    _TWINS[name] = source
    return f"twin://{name}"


def unregister_twin(name: str) -> None:
    _TWINS.pop(name, None)


def twin_source(name: str, width: int = 640, height: int = 480, hfov_deg: float = 58.5) -> DepthSource:
    """The source behind ``twin://NAME`` (``pattern`` is built in)."""
    if name in _TWINS:
        return _TWINS[name]
    if name == "pattern":
        return PatternDepthSource(width, height, hfov_deg)
    known = ", ".join(sorted({"pattern", *_TWINS}))
    raise ConfigError(f"no depth twin named {name!r} (known: {known}; the simulator registers its own with "
                      "headrig.drivers.depth.twin.register_twin)")


class PatternDepthSource:
    """A wall at 2.5 m with a 0.5 m box sliding sideways 1.2 m in front of it (exact, noise-free)."""

    def __init__(self, width: int = 640, height: int = 480, hfov_deg: float = 58.5) -> None:
        self.width, self.height = width, height
        self.focal_px = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
        self.cx, self.cy = (width - 1) / 2, (height - 1) / 2

    def box_x_m(self, t_ns: int) -> float:
        return 0.4 * math.sin((t_ns % (3600 * 10**9)) / 1e9 * 0.5)

    def __call__(self, t_ns: int) -> np.ndarray:
        depth = np.full((self.height, self.width), 2500, np.uint16)
        z, half = 1.2, 0.25
        x = self.box_x_m(t_ns)
        u0 = max(0, math.ceil(self.focal_px * (x - half) / z + self.cx))
        u1 = min(self.width, math.ceil(self.focal_px * (x + half) / z + self.cx))
        v0 = max(0, math.ceil(self.focal_px * -half / z + self.cy))
        v1 = min(self.height, math.ceil(self.focal_px * half / z + self.cy))
        depth[v0:v1, u0:u1] = 1200
        return depth

    def camera_info(self) -> dict[str, Any]:
        k = (self.focal_px, 0.0, self.cx, 0.0, self.focal_px, self.cy, 0.0, 0.0, 1.0)
        p = (self.focal_px, 0.0, self.cx, 0.0, 0.0, self.focal_px, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0)
        return {"width": self.width, "height": self.height, "distortion_model": "plumb_bob", "d": (0.0,) * 5,
                "k": k, "r": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), "p": p}


class TwinDepthCamera:
    """Frames of a depth source at ``fps``, stamped on a monotonic device clock like a USB camera's.

    ``realtime``: each frame comes at its time; a frame the host did not collect within its period is lost
    (as a sensor overwrites it), so a slow consumer sees drops, not a growing delay. Otherwise frames come
    as fast as asked, stamped on the UNIX clock.
    """

    def __init__(self, source: DepthSource, fps: float, realtime: bool = True) -> None:
        if fps <= 0:
            raise ValueError(f"depth fps must be > 0, found {fps}")
        self.source = source
        self.period_ns = round(1e9 / fps)
        self.realtime = realtime
        self.dropped = 0
        self.delivered = 0
        self._index = 0
        self._t0_mono = 0
        self._t0_unix = 0
        self._open = False

    def open(self) -> None:
        self._t0_unix = now_ns()
        self._t0_mono = monotonic_ns()
        self._index = 0
        self._open = True

    def close(self) -> None:
        self._open = False

    def camera_info(self) -> dict[str, Any]:
        """The source's exact camera model (CameraInfo fields)."""
        return dict(self.source.camera_info())

    def read(self, timeout_s: float) -> tuple[np.ndarray, int, int, int] | None:
        """(depth mm, device time ns, host time ns, frame index), or None if no frame is due yet."""
        if not self._open:
            raise DeviceDisconnectedError("depth twin is not open")
        index = self._index
        if self.realtime:
            now = monotonic_ns()
            late = (now - self._t0_mono) // self.period_ns - index
            if late >= 1:
                # frames whose slot has passed are gone: deliver the newest one
                self.dropped += int(late)
                index += int(late)
            t_dev = self._t0_mono + index * self.period_ns
            wait_s = (t_dev - now) / 1e9
            if wait_s > timeout_s:
                time.sleep(timeout_s)
                return None
            if wait_s > 0:
                time.sleep(wait_s)
        else:
            t_dev = self._t0_unix + index * self.period_ns
        self._index = index + 1
        t_scene = self._t0_unix + index * self.period_ns
        depth = np.asarray(self.source(t_scene))
        self.delivered += 1
        return depth, t_dev, now_ns(), index


__all__ = ["DepthSource", "PatternDepthSource", "TwinDepthCamera", "register_twin", "twin_source",
           "unregister_twin"]
