"""Typed messages that travel on the bus, are recorded to MCAP and come back out of a replay.

Conventions (see ARCHITECTURE.md):

* every time is integer nanoseconds; ``stamp_ns`` is the acquisition instant on the host's UNIX clock;
* ``device_time_*`` is the raw device clock where the device has one, ``seq`` the device (or driver) counter;
* units are in the field names (``ranges_mm``, ``accel_mps2``, ``gyro_radps``, ``mag_uT``, ``position_m``);
* quaternions are ``(x, y, z, w)`` as in ROS, named ``*_xyzw``;
* array fields hold numpy arrays; treat them as read-only once published (several consumers share them).

Messages are frozen, slotted dataclasses. Those holding arrays use identity equality (``eq=False``):
compare them with :func:`messages_equal`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Vector3 = tuple[float, float, float]
QuaternionXYZW = tuple[float, float, float, float]

IDENTITY_XYZW: QuaternionXYZW = (0.0, 0.0, 0.0, 1.0)
ZERO3: Vector3 = (0.0, 0.0, 0.0)
#: ROS convention: a covariance whose first element is -1 means "this quantity is not provided".
UNKNOWN_COVARIANCE9: tuple[float, ...] = (-1.0,) + (0.0,) * 8
ZERO_COVARIANCE9: tuple[float, ...] = (0.0,) * 9
ZERO_COVARIANCE36: tuple[float, ...] = (0.0,) * 36

#: Image encodings understood everywhere in headrig (ROS sensor_msgs/image_encodings names).
IMAGE_ENCODINGS = {
    "mono8": (np.uint8, 1),
    "rgb8": (np.uint8, 3),
    "bgr8": (np.uint8, 3),
    "mono16": (np.uint16, 1),
    "16UC1": (np.uint16, 1),
    "32FC1": (np.float32, 1),
}


# --------------------------------------------------------------------------- images


@dataclass(frozen=True, slots=True, eq=False)
class Image:
    """One camera image. ``pixels`` is H×W (mono) or H×W×3 (``rgb8``/``bgr8``)."""

    stamp_ns: int
    frame_id: str
    pixels: np.ndarray
    encoding: str = "mono8"
    seq: int = 0
    device_time_ns: int | None = None

    @property
    def height(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def width(self) -> int:
        return int(self.pixels.shape[1])


@dataclass(frozen=True, slots=True, eq=False)
class StereoFramePair:
    """A synchronised left/right pair: both images share one ``stamp_ns`` (the exposure time).

    ``dropped_before`` counts frames the driver knows were lost between the previous pair and this one.
    """

    stamp_ns: int
    left: np.ndarray
    right: np.ndarray
    encoding: str = "rgb8"
    seq: int = 0
    device_time_ns: int | None = None
    left_frame_id: str = "camera_left"
    right_frame_id: str = "camera_right"
    dropped_before: int = 0

    @property
    def height(self) -> int:
        return int(self.left.shape[0])

    @property
    def width(self) -> int:
        return int(self.left.shape[1])


@dataclass(frozen=True, slots=True)
class CameraInfo:
    """Intrinsics of one camera as ROS ``sensor_msgs/CameraInfo`` defines them (K, D, R, P row-major)."""

    stamp_ns: int
    frame_id: str
    width: int
    height: int
    distortion_model: str
    d: tuple[float, ...]
    k: tuple[float, ...]
    r: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    p: tuple[float, ...] = (0.0,) * 12


@dataclass(frozen=True, slots=True, eq=False)
class DepthImage:
    """An organised depth image: ``16UC1`` in millimetres or ``32FC1`` in metres (0 / NaN = no depth)."""

    stamp_ns: int
    frame_id: str
    depth: np.ndarray
    encoding: str = "16UC1"
    seq: int = 0

    def depth_mm(self) -> np.ndarray:
        """Depth in millimetres as float32, NaN where there is no measurement."""
        if self.encoding == "16UC1":
            out = self.depth.astype(np.float32)
            out[self.depth == 0] = np.nan
            return out
        if self.encoding == "32FC1":
            out = self.depth.astype(np.float32) * 1000.0
            out[~np.isfinite(out) | (out <= 0)] = np.nan
            return out
        raise ValueError(f"depth encoding must be 16UC1 or 32FC1, found {self.encoding!r}")


# --------------------------------------------------------------------------- lasers


@dataclass(frozen=True, slots=True, eq=False)
class LaserScan:
    """One sweep of a 2-D laser range finder.

    ``ranges_mm`` is float32 with REP-117 specials where the sensor gave no measurement: ``+inf`` = no
    return within range, ``-inf`` = object too close, ``nan`` = erroneous / invalid reading. Where the
    device reports an error code instead of a range (URG values < 20), ``error_codes`` keeps it (0 where the
    range is valid); it is ``None`` for sources that give none (e.g. a foreign ROS bag).
    ``stamp_ns`` is the time of the first step; ``time_increment_s`` the time between steps.
    """

    stamp_ns: int
    frame_id: str
    angle_min_rad: float
    angle_increment_rad: float
    ranges_mm: np.ndarray
    range_min_mm: float
    range_max_mm: float
    time_increment_s: float = 0.0
    scan_time_s: float = 0.0
    seq: int = 0
    device_time_ms: int | None = None
    intensities: np.ndarray | None = None
    error_codes: np.ndarray | None = None

    @property
    def angle_max_rad(self) -> float:
        return self.angle_min_rad + self.angle_increment_rad * max(len(self.ranges_mm) - 1, 0)

    def angles_rad(self) -> np.ndarray:
        """Beam angles (rad) in the scan's frame, counter-clockwise from +x."""
        return self.angle_min_rad + self.angle_increment_rad * np.arange(len(self.ranges_mm))

    def valid_mask(self) -> np.ndarray:
        """Beams that carry a real range measurement."""
        return np.isfinite(self.ranges_mm)

    def points_mm(self) -> np.ndarray:
        """Valid returns as N×2 (x, y) millimetres in the scan frame."""
        mask = self.valid_mask()
        angles = self.angles_rad()[mask]
        r = self.ranges_mm[mask].astype(np.float64)
        return np.column_stack([r * np.cos(angles), r * np.sin(angles)])


# --------------------------------------------------------------------------- inertial


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Specific force and angular rate in the IMU frame; orientation if the device computes one."""

    stamp_ns: int
    frame_id: str
    accel_mps2: Vector3
    gyro_radps: Vector3
    seq: int = 0
    device_time_ns: int | None = None
    orientation_xyzw: QuaternionXYZW | None = None
    accel_covariance: tuple[float, ...] = ZERO_COVARIANCE9
    gyro_covariance: tuple[float, ...] = ZERO_COVARIANCE9
    orientation_covariance: tuple[float, ...] = UNKNOWN_COVARIANCE9


@dataclass(frozen=True, slots=True)
class MagneticField:
    """Magnetic flux density in the IMU frame, in microtesla (ROS uses tesla; converted at the boundary)."""

    stamp_ns: int
    frame_id: str
    mag_uT: Vector3
    seq: int = 0
    device_time_ns: int | None = None
    covariance: tuple[float, ...] = ZERO_COVARIANCE9


# --------------------------------------------------------------------------- remote and modes


@dataclass(frozen=True, slots=True)
class RemoteEvent:
    """A key of the hand-held remote changed state (Linux input event semantics).

    ``value`` is 1 = pressed, 0 = released, 2 = autorepeat. ``stamp_ns`` is the kernel's event time mapped
    onto the host UNIX clock. ``buttons`` is the state of every key the remote has (``button_names`` order),
    which is what ``sensor_msgs/Joy`` records; ``button_codes`` their Linux key codes. Fill both: the Joy
    channel's metadata lists them, so a replay can tell which key changed.
    """

    stamp_ns: int
    key_code: int
    key_name: str
    value: int
    seq: int = 0
    device: str = "remote"
    button_names: tuple[str, ...] = ()
    buttons: tuple[int, ...] = ()
    button_codes: tuple[int, ...] = ()

    @property
    def pressed(self) -> bool:
        return self.value == 1


@dataclass(frozen=True, slots=True)
class ModeChange:
    """The rig switched modeling mode (``idle`` when no modeler is active)."""

    stamp_ns: int
    mode: str
    previous_mode: str = "idle"
    reason: str = ""


# --------------------------------------------------------------------------- poses and transforms


@dataclass(frozen=True, slots=True)
class FrameTransform:
    """Pose of ``child_frame`` expressed in ``parent_frame`` (translation in metres)."""

    stamp_ns: int
    parent_frame: str
    child_frame: str
    translation_m: Vector3 = ZERO3
    rotation_xyzw: QuaternionXYZW = IDENTITY_XYZW


@dataclass(frozen=True, slots=True)
class TransformBatch:
    """A ``tf2_msgs/TFMessage``: several transforms; ``static`` ones go to ``/tf_static``."""

    transforms: tuple[FrameTransform, ...]
    static: bool = False

    @property
    def stamp_ns(self) -> int:
        return max((t.stamp_ns for t in self.transforms), default=0)


@dataclass(frozen=True, slots=True)
class PoseStamped:
    """A pose in ``frame_id`` (used for ground truth and simple pose streams)."""

    stamp_ns: int
    frame_id: str
    position_m: Vector3
    orientation_xyzw: QuaternionXYZW = IDENTITY_XYZW


@dataclass(frozen=True, slots=True)
class Odometry:
    """Pose of ``child_frame_id`` in ``frame_id`` with covariance, as ``nav_msgs/Odometry``.

    ``status`` says how the pose was obtained: ``"ok"``, or e.g. ``"imu_fallback"`` when vision could not
    solve the frame and the rotation came from the IMU with zero translation. ROS has no such field; the
    recorder keeps it in the child frame's covariance (inflated) and on ``/diagnostics``.
    """

    stamp_ns: int
    position_m: Vector3
    orientation_xyzw: QuaternionXYZW
    frame_id: str = "world"
    child_frame_id: str = "head"
    linear_velocity_mps: Vector3 = ZERO3
    angular_velocity_radps: Vector3 = ZERO3
    pose_covariance: tuple[float, ...] = ZERO_COVARIANCE36
    twist_covariance: tuple[float, ...] = ZERO_COVARIANCE36
    seq: int = 0
    status: str = "ok"


# --------------------------------------------------------------------------- clouds, models, markers


@dataclass(frozen=True, slots=True, eq=False)
class PointCloud:
    """Unorganised 3-D points (N×3 metres, float32) with optional N×3 uint8 RGB colours."""

    stamp_ns: int
    frame_id: str
    points_m: np.ndarray
    colors_rgb: np.ndarray | None = None
    seq: int = 0


MARKER_TYPES = ("arrow", "cube", "sphere", "cylinder", "line_strip", "line_list", "cube_list",
                "sphere_list", "points", "text", "mesh_resource", "triangle_list")


@dataclass(frozen=True, slots=True)
class Marker:
    """One visualisation primitive (``visualization_msgs/Marker``); lengths in metres."""

    namespace: str
    marker_id: int
    marker_type: str
    frame_id: str = "world"
    position_m: Vector3 = ZERO3
    orientation_xyzw: QuaternionXYZW = IDENTITY_XYZW
    scale_m: Vector3 = (1.0, 1.0, 1.0)
    color_rgba: tuple[float, float, float, float] = (0.2, 0.6, 1.0, 0.8)
    points_m: tuple[Vector3, ...] = ()
    text: str = ""

    def __post_init__(self) -> None:
        if self.marker_type not in MARKER_TYPES:
            raise ValueError(f"marker type must be one of {MARKER_TYPES}, found {self.marker_type!r}")


@dataclass(frozen=True, slots=True)
class MarkerArray:
    """Markers published together (``visualization_msgs/MarkerArray``)."""

    stamp_ns: int
    markers: tuple[Marker, ...]


@dataclass(frozen=True, slots=True)
class ModelResult:
    """What a modeler produced: a JSON-able ``model`` (mm, degrees, world frame), or why it could not.

    ``ok`` False means "cannot model": ``reason`` then says why and ``model`` holds only what was
    measured anyway. Published on ``/models/json`` as the JSON of :meth:`to_json_dict`.
    """

    stamp_ns: int
    mode: str
    ok: bool
    model: Mapping[str, Any] = field(default_factory=dict)
    reason: str = ""

    def to_json_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode}
        out.update(self.model)
        out["mode"] = self.mode
        out["ok"] = self.ok
        if not self.ok:
            out["reason"] = self.reason if self.reason.startswith("cannot model") else (
                f"cannot model: {self.reason}")
        out["stamp_ns"] = self.stamp_ns
        return out


# --------------------------------------------------------------------------- health and raw bytes


DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class DiagnosticStatus:
    """Health of one component (``diagnostic_msgs/DiagnosticStatus``); level 0 OK … 3 STALE."""

    name: str
    level: int
    message: str
    hardware_id: str = ""
    values: tuple[tuple[str, str], ...] = ()

    def value(self, key: str) -> str | None:
        for k, v in self.values:
            if k == key:
                return v
        return None


@dataclass(frozen=True, slots=True)
class Diagnostics:
    """A batch of statuses published together on ``/diagnostics``."""

    stamp_ns: int
    statuses: tuple[DiagnosticStatus, ...]


@dataclass(frozen=True, slots=True)
class RawBytes:
    """Bytes as they came off (``rx``) or went to (``tx``) a device, with the host receive time.

    Recorded on ``/raw/<device>`` so a log can be decoded again with a better decoder later.
    """

    stamp_ns: int
    device: str
    data: bytes
    seq: int = 0
    direction: str = "rx"


@dataclass(frozen=True, slots=True)
class TimeSync:
    """One (device clock, host clock) pair, as ``sensor_msgs/TimeReference``: host ``stamp_ns``."""

    stamp_ns: int
    device_time_ns: int
    source: str


LOG_DEBUG, LOG_INFO, LOG_WARN, LOG_ERROR, LOG_FATAL = 10, 20, 30, 40, 50


@dataclass(frozen=True, slots=True)
class LogRecord:
    """A human-readable log line (``rcl_interfaces/Log`` on ``/rosout``); levels as in rcl (10…50)."""

    stamp_ns: int
    level: int
    name: str
    message: str


#: Every message type the bus carries; codecs map each to a ROS 2 type.
MESSAGE_TYPES: tuple[type, ...] = (
    Image, StereoFramePair, CameraInfo, DepthImage, LaserScan, ImuSample, MagneticField, RemoteEvent,
    ModeChange, FrameTransform, TransformBatch, PoseStamped, Odometry, PointCloud, MarkerArray,
    ModelResult, Diagnostics, RawBytes, TimeSync, LogRecord,
)


def _value_equal(a: Any, b: Any, float_tol: float) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if a is None or b is None:
            return a is b
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        if a_arr.shape != b_arr.shape:
            return False
        if a_arr.dtype.kind == "f" or b_arr.dtype.kind == "f":
            return bool(np.allclose(a_arr, b_arr, rtol=float_tol, atol=float_tol, equal_nan=True))
        return bool(np.array_equal(a_arr, b_arr))
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        return messages_equal(a, b, float_tol)
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_value_equal(x, y, float_tol) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        fa, fb = float(a), float(b)
        if math.isnan(fa) or math.isnan(fb):
            return math.isnan(fa) and math.isnan(fb)
        return math.isclose(fa, fb, rel_tol=float_tol, abs_tol=float_tol) or fa == fb
    return bool(a == b)


def messages_equal(a: Any, b: Any, float_tol: float = 0.0) -> bool:
    """Field-by-field equality of two messages, arrays included (NaN equals NaN)."""
    if type(a) is not type(b):
        return False
    return all(
        _value_equal(getattr(a, f.name), getattr(b, f.name), float_tol) for f in dataclasses.fields(a)
    )
