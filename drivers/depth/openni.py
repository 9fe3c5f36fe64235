"""A real depth sensor (Kinect, Xtion, Orbbec Astra) through OpenCV's OpenNI2 backend (``CAP_OPENNI2``).

OpenCV only has this backend when it was built with ``-DWITH_OPENNI2=ON`` against the OpenNI2 SDK; the
``opencv-contrib-python-headless`` wheels are not. :func:`openni2_available` says which case applies and
:class:`OpenNI2Camera` raises a :class:`~headrig.errors.DeviceOpenError` naming what is missing rather
than pretending. Depth frames are ``CAP_OPENNI_DEPTH_MAP`` (uint16 mm, 0 = no measurement); the device
timestamp is the sensor's frame time (``CAP_PROP_POS_MSEC``, which the OpenNI2 backend fills with the
frame's microsecond timestamp), mapped to host time by the driver's clock model.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from headrig.clock import now_ns
from headrig.errors import DeviceDisconnectedError, DeviceOpenError


def openni2_available() -> tuple[bool, str]:
    """(True, "") when this OpenCV can open OpenNI2 devices, else (False, why not)."""
    import cv2

    if not hasattr(cv2, "CAP_OPENNI2"):
        return False, f"OpenCV {cv2.__version__} has no CAP_OPENNI2 constant"
    try:
        from cv2 import videoio_registry

        if videoio_registry.hasBackend(cv2.CAP_OPENNI2):
            return True, ""
        names = ", ".join(sorted({videoio_registry.getBackendName(b) for b in videoio_registry.getBackends()}))
    except Exception as exc:  # very old OpenCV without the registry
        return False, f"cannot query OpenCV's video backends: {exc}"
    return False, (f"this OpenCV build ({cv2.__version__}) has no OpenNI2 video backend (it has: {names}); "
                   "install the OpenNI2 SDK and an OpenCV built with -DWITH_OPENNI2=ON (the opencv-python "
                   "wheels are built without it), or record the sensor with its own tools")


class OpenNI2Camera:
    """Depth frames from OpenNI2 device ``index`` (0 = the first sensor found)."""

    def __init__(self, index: int = 0, width: int = 640, height: int = 480, fps: float = 30.0) -> None:
        self.index = index
        self.width, self.height, self.fps = width, height, fps
        self._cap: Any = None
        self.focal_px = 0.0

    def open(self) -> None:
        import cv2

        ok, why = openni2_available()
        if not ok:
            raise DeviceOpenError(f"depth camera openni2://{self.index}: {why}")
        cap = cv2.VideoCapture(cv2.CAP_OPENNI2 + self.index)
        if not cap.isOpened():
            raise DeviceOpenError(f"no OpenNI2 depth sensor at index {self.index} (is it plugged in, and is its "
                                  "driver in the OpenNI2 Drivers folder?)")
        cap.set(cv2.CAP_OPENNI_DEPTH_GENERATOR + cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_OPENNI_DEPTH_GENERATOR + cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_OPENNI_DEPTH_GENERATOR + cv2.CAP_PROP_FPS, self.fps)
        self.focal_px = float(cap.get(cv2.CAP_OPENNI_DEPTH_GENERATOR + cv2.CAP_PROP_OPENNI_FOCAL_LENGTH))
        self._cap = cap

    def close(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def read(self, timeout_s: float) -> tuple[np.ndarray, int, int, int] | None:
        import cv2

        cap = self._cap
        if cap is None:
            raise DeviceDisconnectedError("OpenNI2 camera is not open")
        if not cap.grab():
            raise DeviceDisconnectedError(f"OpenNI2 sensor {self.index} stopped delivering frames")
        host = now_ns()
        ok, depth = cap.retrieve(None, cv2.CAP_OPENNI_DEPTH_MAP)
        if not ok or depth is None:
            return None
        stamp_us = cap.get(cv2.CAP_OPENNI_DEPTH_GENERATOR + cv2.CAP_PROP_POS_MSEC)
        index = int(cap.get(cv2.CAP_OPENNI_DEPTH_GENERATOR + cv2.CAP_PROP_POS_FRAMES))
        device_ns = round(stamp_us * 1000.0) if stamp_us > 0 else host
        return np.asarray(depth, np.uint16), device_ns, host, index

    def camera_info(self) -> dict[str, Any]:
        """Pinhole model from the sensor's reported focal length (no distortion; principal point centred)."""
        f = self.focal_px or (self.width / 2) / np.tan(np.radians(58.5) / 2)
        cx, cy = (self.width - 1) / 2, (self.height - 1) / 2
        return {"width": self.width, "height": self.height, "distortion_model": "plumb_bob", "d": (0.0,) * 5,
                "k": (f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0), "r": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                "p": (f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0)}


__all__ = ["OpenNI2Camera", "openni2_available"]
