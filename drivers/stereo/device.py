"""The stereo camera device (kind ``stereo``): frame source → time mapping → ``/stereo`` + camera_info.

Rig config::

    [[device]]
    name = "stereo"
    kind = "stereo"
    url = "/dev/video0"              # or "0", "twin://pattern", "twin://NAME", a folder, "video.avi"
    frame_id = "camera_left"
    options = { layout = "side_by_side", width = 640, height = 480, fps = 15.0,
                calibration = "calib/stereo.yaml" }

Publishes ``/stereo`` (:class:`~headrig.messages.StereoFramePair`, one ``stamp_ns`` per pair),
``/stereo/left/camera_info`` and ``/stereo/right/camera_info`` (latched in :meth:`StereoDevice.static_messages`
and every ``camera_info_period_s``), and the head's own ``/tf_static`` entries (right camera and the
rectified left frame in the left camera). :meth:`StereoDevice.attachments` gives the original calibration
file(s) for the recording.
"""

from __future__ import annotations

import dataclasses
import logging
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headrig.calibration_io import YAML_MEDIA_TYPE, StereoCalibration, read_calibration
from headrig.clock import OffsetDriftEstimator, now_ns
from headrig.config import DeviceConfig
from headrig.device import Device
from headrig.errors import CalibrationError, ConfigError, DeviceOpenError, ProtocolError
from headrig.messages import DIAG_WARN, CameraInfo, DiagnosticStatus, StereoFramePair, TransformBatch

from .frames import DropCounter
from .sources import (
    VIDEO_SUFFIXES,
    FrameSource,
    ImageSequenceSource,
    OpenCVCamera,
    SideBySideSource,
    TwoCameraSource,
)
from .twin import TwinCamera, twin_calibration, twin_renderer

log = logging.getLogger(__name__)

STEREO_TOPIC = "/stereo"
LEFT_INFO_TOPIC = "/stereo/left/camera_info"
RIGHT_INFO_TOPIC = "/stereo/right/camera_info"


@dataclass(frozen=True)
class StereoOptions:
    """Options of a ``stereo`` device (all optional).

    ``layout``: ``side_by_side`` (one device, double-width frames) or ``two_cameras`` (``url`` = left,
    ``right_url`` = right). ``width``/``height``: per-camera image size; ``fps``: frame rate (the paper's rig:
    640×480 at 15 or 320×240 at 30). ``pixel_format``: V4L2 FOURCC to ask for (``MJPG`` lets USB2 carry
    double-width VGA at 30 fps; ``""`` = the driver's default). ``exposure``: V4L2 ``exposure_absolute``
    (100 µs units) for manual exposure, -1 = auto. ``swap``: the camera puts the left image on the right.
    ``encoding``: ``auto`` (rgb8 for colour sources, mono8 for grey ones), ``rgb8`` or ``mono8``.
    ``calibration``: a calibration file or folder (OpenCV, ROS pair, Kalibr, EuRoC), ``calibration_right``
    the right camera's ROS/EuRoC file, or ``"nominal"`` for ideal parallel cameras from ``hfov_deg`` and
    ``baseline_mm``; empty = uncalibrated camera_info (all-zero K), except that a twin publishes its exact
    model. ``max_pair_offset_ms``: two cameras pair within this (0 = half a frame period).
    ``camera_info_period_s``: how often camera_info is repeated on the bus (0 = only latched).
    ``realtime``/``loop``: pace image sequences, video files and twins at their frame rate / start over.
    ``rebase_time``: image sequences keep their files' stamps unless this is set; then the first pair is
    stamped "now" and the rest keep their spacing (to run a dataset alongside live devices).
    ``drop_probability``, ``jitter_ms``, ``seed``: twin imperfections.
    """

    layout: typing.Literal["side_by_side", "two_cameras"] = "side_by_side"
    right_url: str = ""
    width: int = 640
    height: int = 480
    fps: float = 15.0
    pixel_format: str = "MJPG"
    exposure: float = -1.0
    swap: bool = False
    encoding: typing.Literal["auto", "rgb8", "mono8"] = "auto"
    calibration: str = ""
    calibration_right: str = ""
    hfov_deg: float = 81.2
    baseline_mm: float = 90.0
    max_pair_offset_ms: float = 0.0
    camera_info_period_s: float = 1.0
    realtime: bool = True
    loop: bool = False
    rebase_time: bool = False
    drop_probability: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"width and height must be > 0, found {self.width}x{self.height}")
        if not 0 < self.fps <= 1000:
            raise ValueError(f"fps must be in (0, 1000], found {self.fps}")
        if self.pixel_format and len(self.pixel_format) != 4:
            raise ValueError(f"pixel_format must be a 4-character FOURCC such as MJPG or YUYV, found "
                             f"{self.pixel_format!r}")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"hfov_deg must be in (0, 180), found {self.hfov_deg}")
        if self.baseline_mm <= 0:
            raise ValueError(f"baseline_mm must be > 0, found {self.baseline_mm}")
        if self.max_pair_offset_ms < 0 or self.camera_info_period_s < 0 or self.jitter_ms < 0:
            raise ValueError("max_pair_offset_ms, camera_info_period_s and jitter_ms must be >= 0")
        if not 0 <= self.drop_probability < 1:
            raise ValueError(f"drop_probability must be in [0, 1), found {self.drop_probability}")

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.fps)


def source_kind(url: str) -> str:
    """``twin``, ``sequence``, ``file`` or ``v4l2`` for a device URL."""
    if url.startswith("twin://"):
        return "twin"
    path = url.removeprefix("file://")
    if Path(path).is_dir():
        return "sequence"
    if Path(path).suffix.lower() in VIDEO_SUFFIXES:
        return "file"
    return "v4l2"


class StereoDevice(Device):
    """A stereo camera: any :class:`~.sources.FrameSource` behind the device loop."""

    kind = "stereo"
    Options = StereoOptions

    def __init__(self, config: DeviceConfig, bus: Any, options: Any = None,
                 source: FrameSource | None = None, calibration: StereoCalibration | None = None) -> None:
        """``source`` replaces the one the URL names (a custom camera, e.g. an IIDC binding);
        ``calibration`` replaces the configured one."""
        super().__init__(config, bus, options)
        opts: StereoOptions = self.options
        if config.frame_id in ("", config.name):
            self.frame_id = "camera_left"
        self.left_frame_id = self.frame_id
        self.right_frame_id = (self.frame_id.replace("left", "right") if "left" in self.frame_id
                               else f"{self.frame_id}_right")
        self.source_kind = "custom" if source is not None else source_kind(config.url)
        self._source_override = source
        self._renderer = None
        if self.source_kind == "twin":
            self._renderer = twin_renderer(config.url.removeprefix("twin://"), opts.width, opts.height,
                                           opts.hfov_deg, opts.baseline_mm / 1000.0, opts.seed)
        if calibration is not None:
            self.calibration: StereoCalibration | None = calibration
            self.calibration_files: tuple[tuple[str, bytes], ...] = ()
            self.calibration_status = f"given ({calibration.source or 'in code'})"
        else:
            self.calibration, self.calibration_files, self.calibration_status = self._load_calibration()
        self.source: FrameSource | None = None
        self._last_source: FrameSource | None = None
        self.clock = OffsetDriftEstimator(window=300, refit_every=15)
        self.drops = DropCounter(opts.period_ns)
        self.pairs = 0
        self._seq = 0
        self._last_info_ns = 0
        self._infos: tuple[CameraInfo, CameraInfo] | None = None
        self._size_checked = False
        self._rebase_ns: int | None = None

    @classmethod
    def check_config(cls, dev: DeviceConfig, options: StereoOptions, where: str) -> None:
        if not dev.url:
            raise ConfigError(f"{where}: a stereo device needs a url (/dev/videoN, twin://pattern, a folder...)")
        if options.layout == "two_cameras" and not options.right_url and not dev.url.startswith("twin://"):
            raise ConfigError(f"{where}: layout 'two_cameras' needs options.right_url (the right camera)")

    # ------------------------------------------------------------------ calibration

    def _load_calibration(self) -> tuple[StereoCalibration | None, tuple[tuple[str, bytes], ...], str]:
        opts: StereoOptions = self.options
        if opts.calibration == "nominal":
            calib = StereoCalibration.nominal(opts.width, opts.height, opts.hfov_deg, opts.baseline_mm / 1000.0)
            return calib, (), f"nominal (hfov {opts.hfov_deg}°, baseline {opts.baseline_mm} mm)"
        if opts.calibration:
            try:
                bundle = read_calibration(opts.calibration, opts.calibration_right or None)
            except CalibrationError as exc:
                raise ConfigError(f"device {self.name!r}: calibration: {exc}") from exc
            return bundle.calibration, bundle.files, f"{bundle.format}: {opts.calibration}"
        if self._renderer is not None:
            calib = twin_calibration(self._renderer)
            if calib is not None:
                return calib, (), "twin (exact)"
        return None, (), "uncalibrated"

    def _calibration_for(self, width: int, height: int) -> StereoCalibration | None:
        """The calibration at the size frames actually have (scaled if calibrated at another resolution)."""
        calib = self.calibration
        if calib is None or calib.size == (width, height):
            return calib
        factor = width / calib.size[0]
        if abs(height - calib.size[1] * factor) < 0.5 and factor > 0:
            log.info("%s: calibration is for %dx%d, frames are %dx%d: scaling it by %.3g", self.name,
                     *calib.size, width, height, factor)
            return calib.scaled(factor)
        raise ProtocolError(f"frames are {width}x{height}, the calibration is for {calib.size[0]}x{calib.size[1]} "
                            "(another aspect ratio: recalibrate at this resolution)")

    def camera_infos(self, stamp_ns: int) -> tuple[CameraInfo, CameraInfo]:
        """camera_info of both cameras (all-zero K when uncalibrated, as ROS defines it)."""
        if self.calibration is not None:
            return self.calibration.camera_infos(stamp_ns, self.left_frame_id, self.right_frame_id)
        opts: StereoOptions = self.options
        zero = (0.0,) * 9
        return tuple(CameraInfo(stamp_ns, frame, opts.width, opts.height, "plumb_bob", (), zero, zero, (0.0,) * 12)
                     for frame in (self.left_frame_id, self.right_frame_id))  # type: ignore[return-value]

    def static_messages(self) -> list[tuple[str, Any]]:
        stamp = now_ns()
        left, right = self.camera_infos(stamp)
        out: list[tuple[str, Any]] = [(LEFT_INFO_TOPIC, left), (RIGHT_INFO_TOPIC, right)]
        if self.calibration is not None:
            out.append(("/tf_static", TransformBatch(
                self.calibration.static_transforms(stamp, self.left_frame_id, self.right_frame_id), static=True)))
        return out

    def attachments(self) -> list[tuple[str, str, bytes]]:
        """The original calibration file(s) as (name, media type, bytes), for MCAP attachments."""
        return [(f"calibration/{self.name}/{name}", YAML_MEDIA_TYPE, data) for name, data in self.calibration_files]

    # ------------------------------------------------------------------ source

    def _make_source(self) -> FrameSource:
        if self._source_override is not None:
            return self._source_override
        opts: StereoOptions = self.options
        url = self.config.url
        kind = self.source_kind
        size = (opts.width, opts.height)
        if kind == "sequence":
            return ImageSequenceSource(url.removeprefix("file://"), opts.period_ns, opts.realtime, opts.loop)
        if kind == "twin":
            assert self._renderer is not None
            if opts.layout == "side_by_side":
                cam = TwinCamera(self._renderer, opts.fps, "side_by_side", opts.realtime, opts.drop_probability,
                                 seed=opts.seed)
                return SideBySideSource(cam, opts.period_ns, False, size)
            cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
            jitter = round(opts.jitter_ms * 1e6)
            left = TwinCamera(self._renderer, opts.fps, "left", opts.realtime, opts.drop_probability,
                              jitter_ns=jitter, seed=opts.seed, cache=cache)
            right = TwinCamera(self._renderer, opts.fps, "right", opts.realtime, opts.drop_probability,
                               jitter_ns=jitter, phase_ns=opts.period_ns // 5, seed=opts.seed + 1, cache=cache)
            if not opts.realtime:
                start = now_ns()
                left.start_ns = right.start_ns = start
            return TwoCameraSource(left, right, opts.period_ns, self._max_offset_ns())
        backend = "file" if kind == "file" else "v4l2"
        path = url.removeprefix("file://")
        if opts.layout == "side_by_side":
            sbs = OpenCVCamera(path, opts.width * 2, opts.height, opts.fps, opts.pixel_format, opts.exposure, backend,
                               opts.realtime, opts.loop)
            return SideBySideSource(sbs, opts.period_ns, opts.swap, size)
        left_cam = OpenCVCamera(path, opts.width, opts.height, opts.fps, opts.pixel_format, opts.exposure, backend,
                                opts.realtime, opts.loop)
        right_cam = OpenCVCamera(opts.right_url.removeprefix("file://"), opts.width, opts.height, opts.fps,
                                 opts.pixel_format, opts.exposure, backend, opts.realtime, opts.loop)
        return TwoCameraSource(left_cam, right_cam, opts.period_ns, self._max_offset_ns())

    def _max_offset_ns(self) -> int:
        opts: StereoOptions = self.options
        return round(opts.max_pair_offset_ms * 1e6) if opts.max_pair_offset_ms else opts.period_ns // 2

    # ------------------------------------------------------------------ Device

    def open(self) -> None:
        source = self._make_source()
        try:
            source.open()
        except (OSError, ValueError) as exc:
            raise DeviceOpenError(f"{self.name}: cannot open {self.config.url}: {exc}") from exc
        self.source = source
        self._last_source = source
        self._size_checked = False

    def close(self) -> None:
        if self.source is not None:
            source, self.source = self.source, None
            source.close()

    @property
    def finished(self) -> bool:
        """A finite source (folder, file) has delivered everything."""
        return self.source is not None and self.source.finished

    def poll(self) -> None:
        source = self.source
        if source is None:
            self.wait(0.1)
            return
        capture = source.read(0.1)
        if capture is None:
            return
        height, width = capture.left.shape[:2]
        if not self._size_checked:
            calib = self._calibration_for(width, height)
            if calib is not self.calibration:
                self.calibration = calib
            self._infos = None
            self._size_checked = True
        # pair time on the host UNIX clock
        if source.device_clock_is_unix:
            stamp = capture.device_time_ns
            if self.options.rebase_time:
                if self._rebase_ns is None:
                    self._rebase_ns = now_ns() - capture.device_time_ns
                stamp += self._rebase_ns
        else:
            self.clock.add(capture.device_time_ns, capture.host_time_ns)
            # between refits the model can place a fast arrival's capture after it: never allow that
            stamp = min(self.clock.to_host_ns(capture.device_time_ns), capture.host_time_ns)
        try:
            dropped = self.drops.update(capture.device_time_ns)
        except ProtocolError as exc:
            self.count_error("timestamp", str(exc))
            return
        if dropped:
            self.count_error("dropped_frames", f"{dropped} frame(s) lost before pair {self._seq + 1}")
        left, right, encoding = self._convert(capture.left, capture.right, capture.order)
        self._seq += 1
        pair = StereoFramePair(stamp_ns=stamp, left=left, right=right, encoding=encoding, seq=self._seq,
                               device_time_ns=capture.device_time_ns, left_frame_id=self.left_frame_id,
                               right_frame_id=self.right_frame_id, dropped_before=dropped)
        self.emit(STEREO_TOPIC, pair, capture.host_time_ns)
        self.pairs += 1
        opts: StereoOptions = self.options
        due = (self._last_info_ns == 0 or
               (opts.camera_info_period_s > 0 and stamp - self._last_info_ns >= opts.camera_info_period_s * 1e9))
        if due:
            self._last_info_ns = stamp
            info_l, info_r = self.camera_infos(stamp)
            self.emit(LEFT_INFO_TOPIC, info_l, capture.host_time_ns)
            self.emit(RIGHT_INFO_TOPIC, info_r, capture.host_time_ns)

    def _convert(self, left: np.ndarray, right: np.ndarray, order: str) -> tuple[np.ndarray, np.ndarray, str]:
        import cv2

        want = self.options.encoding
        if want == "auto":
            want = "mono8" if order == "mono" else "rgb8"
        if want == "mono8":
            if order == "mono":
                return np.ascontiguousarray(left), np.ascontiguousarray(right), "mono8"
            code = cv2.COLOR_BGR2GRAY if order == "bgr" else cv2.COLOR_RGB2GRAY
            return cv2.cvtColor(left, code), cv2.cvtColor(right, code), "mono8"
        if order == "mono":
            return cv2.cvtColor(left, cv2.COLOR_GRAY2RGB), cv2.cvtColor(right, cv2.COLOR_GRAY2RGB), "rgb8"
        if order == "bgr":
            return cv2.cvtColor(left, cv2.COLOR_BGR2RGB), cv2.cvtColor(right, cv2.COLOR_BGR2RGB), "rgb8"
        return np.ascontiguousarray(left), np.ascontiguousarray(right), "rgb8"

    # ------------------------------------------------------------------ health

    def extra_diagnostics(self) -> list[tuple[str, str]]:
        out = [("source", self.source_kind), ("calibration", self.calibration_status),
               ("pairs", str(self.pairs)), ("dropped_frames", str(self.drops.dropped)),
               ("frame_period_ms", f"{self.drops.period_ns / 1e6:.3f}")]
        model = self.clock.model
        if model is not None:
            out += [("clock.offset_ns", f"{model.offset_ns:.0f}"), ("clock.drift_ppm", f"{model.drift_ppm:.2f}")]
        if self._last_source is not None:
            out += self._last_source.describe()
        return out

    def diagnostic_status(self) -> DiagnosticStatus:
        status = super().diagnostic_status()
        if self.calibration is None and status.level < DIAG_WARN:
            status = dataclasses.replace(status, level=DIAG_WARN,
                                         message=f"{status.message}; uncalibrated (no depth from this camera)")
        return status


__all__ = ["LEFT_INFO_TOPIC", "RIGHT_INFO_TOPIC", "STEREO_TOPIC", "StereoDevice", "StereoOptions", "source_kind"]
