"""The ``depth`` device kind: a depth camera publishing ``/depth/image`` (DepthImage, 16UC1 mm) and
``/depth/camera_info``.

Rig config::

    [[device]]
    name = "depth"
    kind = "depth"
    url = "openni2://"        # a Kinect/Xtion/Astra through OpenCV's OpenNI2 backend; twin://NAME in simulation
    frame_id = "camera_depth"
    extrinsics = { parent = "head", translation_mm = [85.0, 0.0, 60.0], rpy_deg = [-90.0, 0.0, -90.0] }
    options = { width = 640, height = 480, fps = 30.0 }

Frame times come on the sensor's clock (the twin's: monotonic, like a USB camera's buffer times) and are
mapped onto host UNIX time with the same offset + drift estimator the stereo driver uses, capped at the
arrival time. camera_info is latched (:meth:`DepthDevice.static_messages`) and repeated every
``camera_info_period_s``. An OpenCV without the OpenNI2 backend gets a clear open error, retried with
backoff like any other open failure (the rest of the rig keeps going).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol
from urllib.parse import urlsplit

import numpy as np

from headrig.clock import OffsetDriftEstimator, now_ns
from headrig.config import DeviceConfig
from headrig.device import Device
from headrig.errors import ConfigError, ProtocolError
from headrig.messages import CameraInfo, DepthImage

from .twin import TwinDepthCamera, twin_source


class DepthCamera(Protocol):
    """What the driver reads frames from: :class:`~.twin.TwinDepthCamera` or
    :class:`~.openni.OpenNI2Camera`."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def read(self, timeout_s: float) -> tuple[np.ndarray, int, int, int] | None: ...

    def camera_info(self) -> dict[str, Any]: ...


@dataclass(frozen=True)
class DepthOptions:
    """Options of ``kind = "depth"``: image size and rate asked of the sensor, the topic prefix
    (``/depth`` → ``/depth/image``, ``/depth/camera_info``), how often camera_info repeats (0 = latched
    only), and for twins whether frames are paced in real time."""

    width: int = 640
    height: int = 480
    fps: float = 30.0
    topic: str = "/depth"
    camera_info_period_s: float = 1.0
    realtime: bool = True
    hfov_deg: float = 58.5

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"width and height must be > 0, found {self.width}x{self.height}")
        if not 0 < self.fps <= 200:
            raise ValueError(f"fps must be in (0, 200], found {self.fps}")
        if self.camera_info_period_s < 0:
            raise ValueError(f"camera_info_period_s must be >= 0, found {self.camera_info_period_s}")


def check_depth_config(dev: DeviceConfig, options: DepthOptions, where: str) -> None:
    url = dev.url
    if not (url.startswith("twin://") or url.startswith("openni2://") or url == "openni2"):
        raise ConfigError(f"{where}: a depth device's url is openni2://[INDEX] (OpenNI2 sensor) or twin://NAME "
                          f"(simulated), found {url!r}")


def _openni_index(url: str, where: str) -> int:
    netloc = urlsplit(url).netloc if "://" in url else ""
    if not netloc:
        return 0
    if not netloc.isdigit():
        raise ConfigError(f"{where}: openni2://INDEX takes a device number, found {url!r}")
    return int(netloc)


class DepthDevice(Device):
    """Depth camera driver (see the module docstring)."""

    kind: ClassVar[str] = "depth"
    Options: ClassVar[type | None] = DepthOptions
    check_config = staticmethod(check_depth_config)

    def __init__(self, config: DeviceConfig, bus: Any, options: Any = None) -> None:
        super().__init__(config, bus, options)
        opts: DepthOptions = self.options
        self.image_topic = f"{opts.topic}/image"
        self.info_topic = f"{opts.topic}/camera_info"
        self.clock = OffsetDriftEstimator(window=300, refit_every=15)
        self.camera: Any = None
        self.frames = 0
        self._seq = 0
        self._last_index: int | None = None
        self.lost_frames = 0
        self._last_info_ns = 0
        self._info_fields: dict[str, Any] | None = None
        self._make: Callable[[], DepthCamera]
        if config.url.startswith("twin://"):
            source = twin_source(config.url.removeprefix("twin://"), opts.width, opts.height, opts.hfov_deg)
            self._info_fields = dict(source.camera_info())
            self._make = lambda: TwinDepthCamera(source, opts.fps, opts.realtime)
        else:
            from .openni import OpenNI2Camera

            index = _openni_index(config.url, f"device {config.name!r}")
            self._make = lambda: OpenNI2Camera(index, opts.width, opts.height, opts.fps)

    def camera_info(self, stamp_ns: int) -> CameraInfo | None:
        if self._info_fields is None:
            return None
        return CameraInfo(stamp_ns, self.frame_id, **self._info_fields)

    def static_messages(self) -> list[tuple[str, Any]]:
        info = self.camera_info(now_ns())
        return [] if info is None else [(self.info_topic, info)]

    def open(self) -> None:
        camera = self._make()
        camera.open()
        self.camera = camera
        if self._info_fields is None:
            self._info_fields = dict(camera.camera_info())
        self._last_index = None

    def close(self) -> None:
        camera, self.camera = self.camera, None
        if camera is not None:
            camera.close()

    def poll(self) -> None:
        camera = self.camera
        if camera is None:
            self.wait(0.1)
            return
        frame = camera.read(0.1)
        if frame is None:
            return
        depth, device_ns, host_ns, index = frame
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise ProtocolError(f"{self.name}: depth frames must be H×W uint16 mm, found {depth.dtype} "
                                f"{depth.shape}")
        if self._last_index is not None and index > self._last_index + 1:
            lost = index - self._last_index - 1
            self.lost_frames += lost
            self.count_error("dropped_frames", f"{lost} depth frame(s) lost before frame {index}")
        self._last_index = index
        self.clock.add(device_ns, host_ns)
        stamp = min(self.clock.to_host_ns(device_ns), host_ns)
        self._seq += 1
        self.emit(self.image_topic, DepthImage(stamp, self.frame_id, depth, "16UC1", seq=self._seq), host_ns)
        self.frames += 1
        opts: DepthOptions = self.options
        due = self._last_info_ns == 0 or (opts.camera_info_period_s > 0 and
                                          stamp - self._last_info_ns >= opts.camera_info_period_s * 1e9)
        info = self.camera_info(stamp)
        if due and info is not None:
            self._last_info_ns = stamp
            self.emit(self.info_topic, info, host_ns)

    def extra_diagnostics(self) -> list[tuple[str, str]]:
        out = [("frames", str(self.frames)), ("lost_frames", str(self.lost_frames))]
        model = self.clock.model
        if model is not None:
            out.append(("clock.drift_ppm", f"{model.drift_ppm:.2f}"))
        return out


__all__ = ["DepthDevice", "DepthOptions", "check_depth_config"]
