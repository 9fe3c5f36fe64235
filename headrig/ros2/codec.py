"""headrig messages ⇄ standard ROS 2 messages (CDR), with no ROS installation.

Encoding uses the ``rosbags`` type store (ROS 2 Humble definitions): its serializer is numpy-native and its
``.msg`` texts become the MCAP schemas (encoding ``ros2msg``), so Foxglove, ``ros2 bag`` and rerun read the
files natively. Decoding turns ROS messages — ours, or those of a bag from another rig — back into headrig
messages; types without a headrig counterpart are skipped and counted by the caller.

Mapping (bus message → ROS type on the MCAP topic):

========================  ==========================================================================
StereoFramePair on T      two ``sensor_msgs/msg/Image`` on ``T/left/image_raw`` and ``T/right/image_raw``
                          (or ``CompressedImage`` PNG on ``…/image_raw/compressed``), same stamp
Image, DepthImage         ``sensor_msgs/msg/Image`` (depth: ``16UC1`` mm or ``32FC1`` m)
CameraInfo                ``sensor_msgs/msg/CameraInfo``
LaserScan                 ``sensor_msgs/msg/LaserScan`` (metres; REP-117 ±inf / nan kept)
ImuSample, MagneticField  ``sensor_msgs/msg/Imu``, ``sensor_msgs/msg/MagneticField`` (tesla)
RemoteEvent               ``sensor_msgs/msg/Joy`` (button states; key names/codes in channel metadata)
ModeChange                ``std_msgs/msg/String`` (the mode name)
ModelResult               ``std_msgs/msg/String`` (the model's JSON)
FrameTransform(s)         ``tf2_msgs/msg/TFMessage``
PoseStamped, Odometry     ``geometry_msgs/msg/PoseStamped``, ``nav_msgs/msg/Odometry``
PointCloud                ``sensor_msgs/msg/PointCloud2`` (x, y, z float32 [+ rgb])
MarkerArray               ``visualization_msgs/msg/MarkerArray``
Diagnostics               ``diagnostic_msgs/msg/DiagnosticArray``
RawBytes                  ``std_msgs/msg/UInt8MultiArray`` (dimension label = device/direction)
TimeSync                  ``sensor_msgs/msg/TimeReference``
LogRecord                 ``rcl_interfaces/msg/Log``
========================  ==========================================================================
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from headrig import messages as m
from headrig.errors import ReplayError

ROS_DISTRO = "humble"


@cache
def typestore() -> Typestore:
    """The shared ROS 2 Humble type store (types are registered from foreign schemas on demand)."""
    return get_typestore(Stores.ROS2_HUMBLE)


def T(name: str) -> Any:
    return typestore().types[name]


@cache
def schema_text(ros_type: str) -> str:
    """The ``ros2msg`` schema text (definition + dependencies) written to MCAP for ``ros_type``."""
    text, _ = typestore().generate_msgdef(ros_type, ros_version=2)
    return text


def serialize(obj: Any) -> bytes:
    return bytes(typestore().serialize_cdr(obj, obj.__msgtype__))


# --------------------------------------------------------------------------- small builders


def ros_time(stamp_ns: int) -> Any:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return T("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)


def time_ns(t: Any) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def header(stamp_ns: int, frame_id: str) -> Any:
    return T("std_msgs/msg/Header")(stamp=ros_time(stamp_ns), frame_id=frame_id)


def _vec3(v: Any) -> Any:
    return T("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _point(v: Any) -> Any:
    return T("geometry_msgs/msg/Point")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q: Any) -> Any:
    return T("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _pose(p: Any, q: Any) -> Any:
    return T("geometry_msgs/msg/Pose")(position=_point(p), orientation=_quat(q))


def _f64(values: Any, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if n is not None and arr.size != n:
        raise ValueError(f"expected {n} values, found {arr.size}")
    return arr


def _xyz(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _xyzw(q: Any) -> tuple[float, float, float, float]:
    return (float(q.x), float(q.y), float(q.z), float(q.w))


def _scaled3(v: tuple[float, float, float], k: float) -> tuple[float, float, float]:
    return (v[0] * k, v[1] * k, v[2] * k)


def _tuple(arr: Any) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(arr).reshape(-1))


# --------------------------------------------------------------------------- images

_NP_OF_ENCODING = {
    "mono8": (np.uint8, 1), "8UC1": (np.uint8, 1), "rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3),
    "8UC3": (np.uint8, 3), "rgba8": (np.uint8, 4), "bgra8": (np.uint8, 4), "mono16": (np.uint16, 1),
    "16UC1": (np.uint16, 1), "32FC1": (np.float32, 1),
}


def image_to_ros(stamp_ns: int, frame_id: str, pixels: np.ndarray, encoding: str) -> Any:
    if encoding not in _NP_OF_ENCODING:
        raise ValueError(f"image encoding must be one of {sorted(_NP_OF_ENCODING)}, found {encoding!r}")
    dtype, channels = _NP_OF_ENCODING[encoding]
    arr = np.ascontiguousarray(pixels, dtype=dtype)
    h, w = arr.shape[:2]
    if arr.size != h * w * channels:
        raise ValueError(f"{encoding} image must have {channels} channel(s), found shape {arr.shape}")
    return T("sensor_msgs/msg/Image")(
        header=header(stamp_ns, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
        step=w * channels * arr.itemsize, data=arr.reshape(-1).view(np.uint8),
    )


def image_from_ros(img: Any) -> tuple[np.ndarray, str]:
    encoding = str(img.encoding)
    if encoding not in _NP_OF_ENCODING:
        raise ValueError(f"unsupported image encoding {encoding!r}")
    dtype, channels = _NP_OF_ENCODING[encoding]
    h, w, step = int(img.height), int(img.width), int(img.step)
    raw = np.asarray(img.data, dtype=np.uint8)
    row_bytes = w * channels * np.dtype(dtype).itemsize
    if step < row_bytes or raw.size < h * step:
        raise ValueError(f"image data of {raw.size} bytes is too short for {h}×{step}")
    rows = raw[: h * step].reshape(h, step)[:, :row_bytes]
    arr = np.ascontiguousarray(rows).view(dtype)
    if img.is_bigendian and arr.itemsize > 1:
        arr = arr.byteswap()
    arr = arr.reshape((h, w, channels) if channels > 1 else (h, w))
    return arr, encoding


def compressed_to_ros(stamp_ns: int, frame_id: str, pixels: np.ndarray, encoding: str) -> Any:
    """Lossless PNG ``CompressedImage`` (format string as image_transport writes it)."""
    bgr = cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR) if encoding == "rgb8" else pixels
    ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError(f"PNG encoding of a {pixels.shape} {encoding} image failed")
    fmt = f"{encoding}; png compressed {'bgr8' if encoding == 'rgb8' else encoding}"
    return T("sensor_msgs/msg/CompressedImage")(
        header=header(stamp_ns, frame_id), format=fmt, data=np.frombuffer(buf.tobytes(), np.uint8))


def compressed_from_ros(img: Any) -> tuple[np.ndarray, str]:
    data = np.asarray(img.data, dtype=np.uint8)
    decoded = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise ValueError(f"CompressedImage ({img.format!r}) does not decode")
    fmt = str(img.format)
    original = fmt.split(";")[0].strip() if ";" in fmt else ""
    if decoded.ndim == 3:
        if original == "bgr8":
            return decoded, "bgr8"
        return cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB), "rgb8"
    if decoded.dtype == np.uint16:
        return decoded, original if original in ("16UC1", "mono16") else "mono16"
    return decoded, "mono8"


# --------------------------------------------------------------------------- encoding


@dataclass(frozen=True, slots=True)
class Encoded:
    """One MCAP message to write: topic, ROS type, CDR payload and channel metadata hints."""

    topic: str
    ros_type: str
    data: bytes
    publish_time_ns: int
    sequence: int
    latched: bool = False
    channel_metadata: tuple[tuple[str, str], ...] = ()


_MARKER_CODE = {name: i for i, name in enumerate(m.MARKER_TYPES)}
_POINTFIELD_FLOAT32 = 7


@dataclass
class EncodeOptions:
    image_format: str = "raw"  # raw | png


def _enc(topic: str, obj: Any, stamp_ns: int, seq: int, latched: bool = False,
         meta: tuple[tuple[str, str], ...] = ()) -> Encoded:
    return Encoded(topic, obj.__msgtype__, serialize(obj), stamp_ns, seq & 0xFFFFFFFF, latched, meta)


def _encode_image_pair(topic: str, msg: m.StereoFramePair, opts: EncodeOptions) -> list[Encoded]:
    out = []
    for side, pixels, frame in (("left", msg.left, msg.left_frame_id), ("right", msg.right, msg.right_frame_id)):
        if opts.image_format == "png":
            obj = compressed_to_ros(msg.stamp_ns, frame, pixels, msg.encoding)
            out.append(_enc(f"{topic}/{side}/image_raw/compressed", obj, msg.stamp_ns, msg.seq))
        else:
            obj = image_to_ros(msg.stamp_ns, frame, pixels, msg.encoding)
            out.append(_enc(f"{topic}/{side}/image_raw", obj, msg.stamp_ns, msg.seq))
    return out


def _marker_to_ros(stamp_ns: int, mk: m.Marker) -> Any:
    color = T("std_msgs/msg/ColorRGBA")(r=mk.color_rgba[0], g=mk.color_rgba[1], b=mk.color_rgba[2],
                                        a=mk.color_rgba[3])
    return T("visualization_msgs/msg/Marker")(
        header=header(stamp_ns, mk.frame_id), ns=mk.namespace, id=int(mk.marker_id),
        type=_MARKER_CODE[mk.marker_type], action=0, pose=_pose(mk.position_m, mk.orientation_xyzw),
        scale=_vec3(mk.scale_m), color=color,
        lifetime=T("builtin_interfaces/msg/Duration")(sec=0, nanosec=0), frame_locked=False,
        points=[_point(p) for p in mk.points_m], colors=[], texture_resource="",
        texture=T("sensor_msgs/msg/CompressedImage")(header=header(0, ""), format="",
                                                     data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text=mk.text, mesh_resource="",
        mesh_file=T("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
    )


def _transform_to_ros(tf: m.FrameTransform) -> Any:
    return T("geometry_msgs/msg/TransformStamped")(
        header=header(tf.stamp_ns, tf.parent_frame), child_frame_id=tf.child_frame,
        transform=T("geometry_msgs/msg/Transform")(translation=_vec3(tf.translation_m),
                                                   rotation=_quat(tf.rotation_xyzw)))


def encode(topic: str, msg: Any, opts: EncodeOptions | None = None) -> list[Encoded]:
    """The MCAP messages (one, or two for a stereo pair) that represent bus message ``msg`` on ``topic``."""
    opts = opts or EncodeOptions()
    t = type(msg)
    if t is m.StereoFramePair:
        return _encode_image_pair(topic, msg, opts)
    if t is m.Image:
        return [_enc(topic, image_to_ros(msg.stamp_ns, msg.frame_id, msg.pixels, msg.encoding),
                     msg.stamp_ns, msg.seq)]
    if t is m.DepthImage:
        if msg.encoding not in ("16UC1", "32FC1"):
            raise ValueError(f"depth encoding must be 16UC1 or 32FC1, found {msg.encoding!r}")
        return [_enc(topic, image_to_ros(msg.stamp_ns, msg.frame_id, msg.depth, msg.encoding),
                     msg.stamp_ns, msg.seq, meta=(("headrig.message", "DepthImage"),))]
    if t is m.CameraInfo:
        roi = T("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        obj = T("sensor_msgs/msg/CameraInfo")(
            header=header(msg.stamp_ns, msg.frame_id), height=msg.height, width=msg.width,
            distortion_model=msg.distortion_model, d=_f64(msg.d), k=_f64(msg.k, 9), r=_f64(msg.r, 9),
            p=_f64(msg.p, 12), binning_x=0, binning_y=0, roi=roi)
        return [_enc(topic, obj, msg.stamp_ns, 0, latched=True)]
    if t is m.LaserScan:
        ranges = np.asarray(msg.ranges_mm, dtype=np.float32) / np.float32(1000.0)
        intens = (np.asarray(msg.intensities, dtype=np.float32) if msg.intensities is not None
                  else np.zeros(0, np.float32))
        obj = T("sensor_msgs/msg/LaserScan")(
            header=header(msg.stamp_ns, msg.frame_id), angle_min=msg.angle_min_rad,
            angle_max=msg.angle_max_rad, angle_increment=msg.angle_increment_rad,
            time_increment=msg.time_increment_s, scan_time=msg.scan_time_s,
            range_min=msg.range_min_mm / 1000.0, range_max=msg.range_max_mm / 1000.0,
            ranges=ranges, intensities=intens)
        return [_enc(topic, obj, msg.stamp_ns, msg.seq)]
    if t is m.ImuSample:
        q = msg.orientation_xyzw if msg.orientation_xyzw is not None else m.IDENTITY_XYZW
        ocov = msg.orientation_covariance if msg.orientation_xyzw is not None else m.UNKNOWN_COVARIANCE9
        obj = T("sensor_msgs/msg/Imu")(
            header=header(msg.stamp_ns, msg.frame_id), orientation=_quat(q),
            orientation_covariance=_f64(ocov, 9), angular_velocity=_vec3(msg.gyro_radps),
            angular_velocity_covariance=_f64(msg.gyro_covariance, 9),
            linear_acceleration=_vec3(msg.accel_mps2),
            linear_acceleration_covariance=_f64(msg.accel_covariance, 9))
        return [_enc(topic, obj, msg.stamp_ns, msg.seq)]
    if t is m.MagneticField:
        obj = T("sensor_msgs/msg/MagneticField")(
            header=header(msg.stamp_ns, msg.frame_id),
            magnetic_field=_vec3(tuple(v * 1e-6 for v in msg.mag_uT)),
            magnetic_field_covariance=_f64(msg.covariance, 9) * 1e-12)
        return [_enc(topic, obj, msg.stamp_ns, msg.seq)]
    if t is m.RemoteEvent:
        names = msg.button_names or (msg.key_name,)
        buttons = msg.buttons or (1 if msg.value else 0,)
        codes = msg.button_codes or ((msg.key_code,) if not msg.button_names else ())
        obj = T("sensor_msgs/msg/Joy")(header=header(msg.stamp_ns, msg.device),
                                       axes=np.zeros(0, np.float32),
                                       buttons=np.asarray(buttons, dtype=np.int32))
        meta = (("headrig.button_names", ",".join(names)),
                ("headrig.button_codes", ",".join(str(c) for c in codes)))
        return [_enc(topic, obj, msg.stamp_ns, msg.seq, meta=meta)]
    if t is m.ModeChange:
        obj = T("std_msgs/msg/String")(data=msg.mode)
        return [_enc(topic, obj, msg.stamp_ns, 0, meta=(("headrig.message", "ModeChange"),))]
    if t is m.ModelResult:
        obj = T("std_msgs/msg/String")(data=json.dumps(msg.to_json_dict(), sort_keys=True))
        return [_enc(topic, obj, msg.stamp_ns, 0, meta=(("headrig.message", "ModelResult"),))]
    if t is m.FrameTransform:
        obj = T("tf2_msgs/msg/TFMessage")(transforms=[_transform_to_ros(msg)])
        return [_enc(topic, obj, msg.stamp_ns, 0)]
    if t is m.TransformBatch:
        obj = T("tf2_msgs/msg/TFMessage")(transforms=[_transform_to_ros(tf) for tf in msg.transforms])
        return [_enc(topic, obj, msg.stamp_ns, 0, latched=msg.static)]
    if t is m.PoseStamped:
        obj = T("geometry_msgs/msg/PoseStamped")(header=header(msg.stamp_ns, msg.frame_id),
                                                 pose=_pose(msg.position_m, msg.orientation_xyzw))
        return [_enc(topic, obj, msg.stamp_ns, 0)]
    if t is m.Odometry:
        obj = T("nav_msgs/msg/Odometry")(
            header=header(msg.stamp_ns, msg.frame_id), child_frame_id=msg.child_frame_id,
            pose=T("geometry_msgs/msg/PoseWithCovariance")(
                pose=_pose(msg.position_m, msg.orientation_xyzw), covariance=_f64(msg.pose_covariance, 36)),
            twist=T("geometry_msgs/msg/TwistWithCovariance")(
                twist=T("geometry_msgs/msg/Twist")(linear=_vec3(msg.linear_velocity_mps),
                                                   angular=_vec3(msg.angular_velocity_radps)),
                covariance=_f64(msg.twist_covariance, 36)))
        return [_enc(topic, obj, msg.stamp_ns, msg.seq)]
    if t is m.PointCloud:
        return [_enc(topic, _pointcloud_to_ros(msg), msg.stamp_ns, msg.seq)]
    if t is m.MarkerArray:
        obj = T("visualization_msgs/msg/MarkerArray")(markers=[_marker_to_ros(msg.stamp_ns, mk)
                                                               for mk in msg.markers])
        return [_enc(topic, obj, msg.stamp_ns, 0)]
    if t is m.Diagnostics:
        kv = T("diagnostic_msgs/msg/KeyValue")
        status = [T("diagnostic_msgs/msg/DiagnosticStatus")(
            level=int(s.level), name=s.name, message=s.message, hardware_id=s.hardware_id,
            values=[kv(key=k, value=v) for k, v in s.values]) for s in msg.statuses]
        obj = T("diagnostic_msgs/msg/DiagnosticArray")(header=header(msg.stamp_ns, ""), status=status)
        return [_enc(topic, obj, msg.stamp_ns, 0)]
    if t is m.RawBytes:
        dim = T("std_msgs/msg/MultiArrayDimension")(label=f"{msg.device}/{msg.direction}",
                                                     size=len(msg.data), stride=len(msg.data))
        obj = T("std_msgs/msg/UInt8MultiArray")(
            layout=T("std_msgs/msg/MultiArrayLayout")(dim=[dim], data_offset=0),
            data=np.frombuffer(msg.data, dtype=np.uint8))
        return [_enc(topic, obj, msg.stamp_ns, msg.seq, meta=(("headrig.message", "RawBytes"),))]
    if t is m.TimeSync:
        obj = T("sensor_msgs/msg/TimeReference")(header=header(msg.stamp_ns, ""),
                                                 time_ref=ros_time(msg.device_time_ns), source=msg.source)
        return [_enc(topic, obj, msg.stamp_ns, 0)]
    if t is m.LogRecord:
        obj = T("rcl_interfaces/msg/Log")(stamp=ros_time(msg.stamp_ns), level=int(msg.level), name=msg.name,
                                          msg=msg.message, file="", function="", line=0)
        return [_enc(topic, obj, msg.stamp_ns, 0)]
    raise TypeError(f"no ROS 2 mapping for message type {t.__name__}")


def _pointcloud_to_ros(msg: m.PointCloud) -> Any:
    pts = np.ascontiguousarray(msg.points_m, dtype=np.float32).reshape(-1, 3)
    pf = T("sensor_msgs/msg/PointField")
    fields = [pf(name=n, offset=4 * i, datatype=_POINTFIELD_FLOAT32, count=1) for i, n in enumerate("xyz")]
    if msg.colors_rgb is not None:
        rgb = np.ascontiguousarray(msg.colors_rgb, dtype=np.uint8).reshape(-1, 3).astype(np.uint32)
        packed = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
        rec = np.empty((len(pts), 4), dtype=np.float32)
        rec[:, :3] = pts
        rec[:, 3] = packed.view(np.float32)
        fields.append(pf(name="rgb", offset=12, datatype=_POINTFIELD_FLOAT32, count=1))
        data, step = rec, 16
    else:
        data, step = pts, 12
    return T("sensor_msgs/msg/PointCloud2")(
        header=header(msg.stamp_ns, msg.frame_id), height=1, width=len(pts), fields=fields,
        is_bigendian=False, point_step=step, row_step=step * len(pts),
        data=data.reshape(-1).view(np.uint8), is_dense=True)


# --------------------------------------------------------------------------- decoding


@dataclass
class ChannelState:
    """What decoding one channel needs to remember: its metadata and the last remote/mode state."""

    topic: str
    ros_type: str
    metadata: dict[str, str] = field(default_factory=dict)
    last_buttons: tuple[int, ...] = ()
    last_mode: str = "idle"


def _decode_image(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    stamp = time_ns(obj.header.stamp)
    if obj.__msgtype__ == "sensor_msgs/msg/CompressedImage":
        pixels, encoding = compressed_from_ros(obj)
    else:
        pixels, encoding = image_from_ros(obj)
    if encoding in ("16UC1", "32FC1") or st.metadata.get("headrig.message") == "DepthImage":
        return [m.DepthImage(stamp, obj.header.frame_id, pixels, encoding)]
    return [m.Image(stamp, obj.header.frame_id, pixels, encoding)]


def _decode_joy(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    stamp = time_ns(obj.header.stamp)
    buttons = tuple(int(b) for b in obj.buttons)
    names = tuple(n for n in st.metadata.get("headrig.button_names", "").split(",") if n)
    codes_txt = [c for c in st.metadata.get("headrig.button_codes", "").split(",") if c]
    codes = tuple(int(c) for c in codes_txt) if len(codes_txt) == len(names) else ()
    if len(names) != len(buttons):
        names = tuple(f"BUTTON_{i}" for i in range(len(buttons)))
        codes = ()
    previous = st.last_buttons if len(st.last_buttons) == len(buttons) else (0,) * len(buttons)
    st.last_buttons = buttons
    out = []
    for i, (old, new) in enumerate(zip(previous, buttons)):
        if old != new:
            out.append(m.RemoteEvent(stamp, codes[i] if codes else -1, names[i], 1 if new else 0,
                                     device=obj.header.frame_id or "remote", button_names=names,
                                     buttons=buttons, button_codes=codes))
    return out


def _decode_string(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    kind = st.metadata.get("headrig.message", "")
    text = str(obj.data)
    if kind == "ModelResult" or (not kind and st.topic.endswith("/models/json")):
        try:
            payload = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"model JSON does not parse: {exc}") from exc
        stamp = int(payload.pop("stamp_ns", log_time_ns))
        mode = str(payload.pop("mode", "unknown"))
        ok = bool(payload.pop("ok", True))
        reason = str(payload.pop("reason", ""))
        return [m.ModelResult(stamp, mode, ok, payload, reason)]
    if kind == "ModeChange" or (not kind and st.topic.endswith("/mode")):
        previous, st.last_mode = st.last_mode, text
        return [m.ModeChange(log_time_ns, text, previous)]
    return []


def _decode_tf(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    tfs = tuple(
        m.FrameTransform(time_ns(t.header.stamp), t.header.frame_id, t.child_frame_id,
                         _xyz(t.transform.translation), _xyzw(t.transform.rotation))
        for t in obj.transforms)
    return [m.TransformBatch(tfs, static=st.topic.endswith("tf_static"))]


def _decode_pointcloud(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    n = int(obj.width) * int(obj.height)
    step = int(obj.point_step)
    raw = np.asarray(obj.data, dtype=np.uint8)[: n * step].reshape(n, step)
    offsets = {f.name: (int(f.offset), int(f.datatype)) for f in obj.fields}
    if not all(k in offsets for k in "xyz"):
        raise ValueError("PointCloud2 without x, y, z fields")
    dtypes = {7: np.float32, 8: np.float64}

    def column(name: str) -> np.ndarray:
        off, dt = offsets[name]
        typ = dtypes.get(dt)
        if typ is None:
            raise ValueError(f"PointCloud2 field {name!r} has datatype {dt}, expected float32/float64")
        size = np.dtype(typ).itemsize
        return np.ascontiguousarray(raw[:, off:off + size]).view(typ).reshape(-1)

    pts = np.column_stack([column(k) for k in "xyz"]).astype(np.float32)
    colors = None
    if "rgb" in offsets:
        off = offsets["rgb"][0]
        packed = np.ascontiguousarray(raw[:, off:off + 4]).view(np.uint32).reshape(-1)
        colors = np.column_stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255]).astype(np.uint8)
    return [m.PointCloud(time_ns(obj.header.stamp), obj.header.frame_id, pts, colors)]


def _decode_marker(mk: Any) -> m.Marker:
    kind = m.MARKER_TYPES[mk.type] if 0 <= mk.type < len(m.MARKER_TYPES) else "cube"
    return m.Marker(mk.ns, int(mk.id), kind, mk.header.frame_id, _xyz(mk.pose.position),
                    _xyzw(mk.pose.orientation), _xyz(mk.scale),
                    (float(mk.color.r), float(mk.color.g), float(mk.color.b), float(mk.color.a)),
                    tuple(_xyz(p) for p in mk.points), str(mk.text))


def _decode_laser(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    ranges = np.asarray(obj.ranges, dtype=np.float32) * np.float32(1000.0)
    intens = np.asarray(obj.intensities, dtype=np.float32)
    return [m.LaserScan(
        stamp_ns=time_ns(obj.header.stamp), frame_id=obj.header.frame_id,
        angle_min_rad=float(obj.angle_min), angle_increment_rad=float(obj.angle_increment),
        ranges_mm=ranges, range_min_mm=float(obj.range_min) * 1000.0,
        range_max_mm=float(obj.range_max) * 1000.0, time_increment_s=float(obj.time_increment),
        scan_time_s=float(obj.scan_time), intensities=intens if intens.size else None)]


def _decode_imu(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    ocov = _tuple(obj.orientation_covariance)
    orientation = None if ocov[0] == -1.0 else _xyzw(obj.orientation)
    return [m.ImuSample(
        stamp_ns=time_ns(obj.header.stamp), frame_id=obj.header.frame_id,
        accel_mps2=_xyz(obj.linear_acceleration), gyro_radps=_xyz(obj.angular_velocity),
        orientation_xyzw=orientation, accel_covariance=_tuple(obj.linear_acceleration_covariance),
        gyro_covariance=_tuple(obj.angular_velocity_covariance), orientation_covariance=ocov)]


def _decode_camera_info(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    return [m.CameraInfo(time_ns(obj.header.stamp), obj.header.frame_id, int(obj.width), int(obj.height),
                         str(obj.distortion_model), _tuple(obj.d), _tuple(obj.k), _tuple(obj.r),
                         _tuple(obj.p))]


def _decode_odometry(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    return [m.Odometry(
        stamp_ns=time_ns(obj.header.stamp), position_m=_xyz(obj.pose.pose.position),
        orientation_xyzw=_xyzw(obj.pose.pose.orientation), frame_id=obj.header.frame_id,
        child_frame_id=obj.child_frame_id, linear_velocity_mps=_xyz(obj.twist.twist.linear),
        angular_velocity_radps=_xyz(obj.twist.twist.angular),
        pose_covariance=_tuple(obj.pose.covariance), twist_covariance=_tuple(obj.twist.covariance))]


def _decode_raw(obj: Any, st: ChannelState, log_time_ns: int) -> list[Any]:
    label = obj.layout.dim[0].label if obj.layout.dim else ""
    device, _, direction = label.partition("/")
    if not device:
        device = st.topic.rsplit("/", 1)[-1]
    return [m.RawBytes(log_time_ns, device, bytes(np.asarray(obj.data, np.uint8)), 0, direction or "rx")]


_DECODERS: dict[str, Callable[[Any, ChannelState, int], list[Any]]] = {
    "sensor_msgs/msg/Image": _decode_image,
    "sensor_msgs/msg/CompressedImage": _decode_image,
    "sensor_msgs/msg/CameraInfo": _decode_camera_info,
    "sensor_msgs/msg/LaserScan": _decode_laser,
    "sensor_msgs/msg/Imu": _decode_imu,
    "sensor_msgs/msg/MagneticField": lambda o, s, t: [m.MagneticField(
        time_ns(o.header.stamp), o.header.frame_id, _scaled3(_xyz(o.magnetic_field), 1e6),
        covariance=tuple(c * 1e12 for c in _tuple(o.magnetic_field_covariance)))],
    "sensor_msgs/msg/Joy": _decode_joy,
    "std_msgs/msg/String": _decode_string,
    "tf2_msgs/msg/TFMessage": _decode_tf,
    "geometry_msgs/msg/PoseStamped": lambda o, s, t: [m.PoseStamped(
        time_ns(o.header.stamp), o.header.frame_id, _xyz(o.pose.position), _xyzw(o.pose.orientation))],
    "nav_msgs/msg/Odometry": _decode_odometry,
    "sensor_msgs/msg/PointCloud2": _decode_pointcloud,
    "visualization_msgs/msg/MarkerArray": lambda o, s, t: [m.MarkerArray(
        max((time_ns(mk.header.stamp) for mk in o.markers), default=t),
        tuple(_decode_marker(mk) for mk in o.markers))],
    "diagnostic_msgs/msg/DiagnosticArray": lambda o, s, t: [m.Diagnostics(
        time_ns(o.header.stamp), tuple(m.DiagnosticStatus(
            st.name, int(st.level), st.message, st.hardware_id,
            tuple((kv.key, kv.value) for kv in st.values)) for st in o.status))],
    "std_msgs/msg/UInt8MultiArray": _decode_raw,
    "sensor_msgs/msg/TimeReference": lambda o, s, t: [m.TimeSync(
        time_ns(o.header.stamp), time_ns(o.time_ref), str(o.source))],
    "rcl_interfaces/msg/Log": lambda o, s, t: [m.LogRecord(time_ns(o.stamp), int(o.level), o.name, o.msg)],
}


def decodable(ros_type: str) -> bool:
    return ros_type in _DECODERS


class Decoder:
    """Decodes CDR payloads of one file's channels into headrig messages.

    Schemas the Humble store does not know (custom messages of another rig) are registered from the
    file's own ``ros2msg`` text, so such channels deserialize; they are only turned into headrig messages
    when their type is one of the mapped types above.
    """

    def __init__(self) -> None:
        self._store = get_typestore(Stores.ROS2_HUMBLE)
        self._states: dict[int, ChannelState] = {}

    def register_schema(self, ros_type: str, schema_text_: str) -> None:
        if ros_type in self._store.types:
            return
        from rosbags.typesys import get_types_from_msg

        try:
            self._store.register(get_types_from_msg(schema_text_, ros_type))
        except Exception as exc:
            raise ReplayError(f"schema {ros_type!r} does not parse as ros2msg: {exc}") from exc

    def channel(self, channel_id: int, topic: str, ros_type: str, metadata: dict[str, str]) -> ChannelState:
        st = self._states.get(channel_id)
        if st is None:
            st = ChannelState(topic, ros_type, dict(metadata))
            self._states[channel_id] = st
        return st

    def deserialize(self, ros_type: str, data: bytes) -> Any:
        return self._store.deserialize_cdr(data, ros_type)

    def decode(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
               sequence: int = 0) -> list[Any]:
        """Headrig messages of one MCAP message. Messages without a header stamp take ``publish_time_ns``
        (our recorder writes the acquisition time there); ``sequence`` becomes their ``seq``."""
        st = self._states[channel_id]
        fn = _DECODERS.get(st.ros_type)
        if fn is None:
            return []
        obj = self._store.deserialize_cdr(data, st.ros_type)
        out = fn(obj, st, publish_time_ns if publish_time_ns else log_time_ns)
        if sequence:
            out = [dataclasses.replace(msg, seq=sequence) if hasattr(msg, "seq") and not msg.seq else msg
                   for msg in out]
        return out


def qos_profile_yaml(latched: bool) -> str:
    """``offered_qos_profiles`` channel metadata in rosbag2's YAML (reliable; transient_local if latched)."""
    durability = 1 if latched else 2
    return (
        "- history: 1\n"
        f"  depth: {1 if latched else 10}\n"
        "  reliability: 1\n"
        f"  durability: {durability}\n"
        "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  avoid_ros_namespace_conventions: false\n"
    )


__all__ = [
    "ROS_DISTRO", "Decoder", "EncodeOptions", "Encoded", "decodable", "encode", "qos_profile_yaml",
    "schema_text", "serialize", "typestore",
]
