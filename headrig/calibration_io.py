"""Read and write stereo calibration files; the model itself is :mod:`headrig.fusion.calibration`.

Formats (all round-trip to the same numbers; see ``tests/stereo/test_calibration_io.py``):

``opencv``
    One OpenCV FileStorage YAML file (``%YAML:1.0``, ``!!opencv-matrix``) with OpenCV's stereo sample keys
    ``M1 D1 M2 D2 R T`` (+ ``R1 R2 P1 P2 Q``), plus ``image_width``, ``image_height``,
    ``distortion_model`` and, when known, ``T_cam_imu`` / ``timeshift_cam_imu``. ``K1``/``K2`` are accepted
    for ``M1``/``M2``.
``ros``
    Two ROS ``camera_info`` YAML files (camera_calibration_parsers layout), one per camera; the right one's
    ``projection_matrix`` carries ``-fx·B`` in ``P[0,3]``. Stored as ``left.yaml`` + ``right.yaml`` in a
    folder, or two explicit paths.
``kalibr``
    Kalibr ``camchain.yaml`` (``cam0``, ``cam1`` with ``camera_model: pinhole``, ``intrinsics [fu fv pu pv]``,
    ``distortion_model radtan|equidistant``, ``distortion_coeffs``, ``resolution``, ``T_cn_cnm1``; optional
    ``T_cam_imu``, ``timeshift_cam_imu``).
``euroc`` (read only)
    EuRoC/ASL ``cam0/sensor.yaml`` + ``cam1/sensor.yaml``: intrinsics, radial-tangential distortion and
    ``T_BS`` (camera pose in the body/IMU frame), so ``T_c1_c0 = T_BS1⁻¹·T_BS0`` and ``T_cam_imu = T_BS0⁻¹``.

:func:`read_calibration` also returns the original files' bytes, which the stereo driver hands to the
recorder as MCAP attachments. The model classes are re-exported here for code that must not import
``headrig.fusion`` directly (drivers).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headrig.errors import CalibrationError
from headrig.fusion.calibration import (
    CalibrationModelError,
    CameraModel,
    StereoCalibration,
    StereoRectification,
)
from headrig.messages import CameraInfo

FORMATS = ("opencv", "ros", "kalibr", "euroc")
YAML_MEDIA_TYPE = "application/yaml"


@dataclass(frozen=True, eq=False)
class CalibrationBundle:
    """A loaded calibration with where it came from: ``files`` = (name, original bytes) of each file read."""

    calibration: StereoCalibration
    format: str
    files: tuple[tuple[str, bytes], ...]


# --------------------------------------------------------------------------- YAML helpers


def _yaml_load(text: str, where: str) -> Any:
    import yaml

    # OpenCV/EuRoC files start with the non-standard directive "%YAML:1.0", which PyYAML rejects
    text = re.sub(r"^%YAML:\d\.\d[^\n]*\n", "", text)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{where}: not valid YAML: {exc}") from exc


def _num(value: float) -> str:
    """A float that reads back bit-identical (repr), as YAML."""
    v = float(value)
    if math.isnan(v) or math.isinf(v):
        raise CalibrationError(f"cannot write non-finite value {v} to a calibration file")
    return repr(v)


def _list(values: Any) -> str:
    return "[" + ", ".join(_num(v) for v in np.asarray(values, dtype=np.float64).ravel()) + "]"


def _get(table: Any, key: str, where: str) -> Any:
    if not isinstance(table, dict) or key not in table:
        raise CalibrationError(f"{where}: missing key {key!r}")
    return table[key]


def _matrix_from_rows_cols(node: Any, shape: tuple[int, int], where: str) -> np.ndarray:
    """A ``{rows, cols, data}`` YAML matrix (ROS, EuRoC ``T_BS``)."""
    data = _get(node, "data", where)
    arr = np.asarray(data, dtype=np.float64)
    if arr.size != shape[0] * shape[1]:
        raise CalibrationError(f"{where}: expected {shape[0]}x{shape[1]} = {shape[0] * shape[1]} values, "
                               f"found {arr.size}")
    return arr.reshape(shape)


def _wrap(exc: CalibrationModelError, where: str) -> CalibrationError:
    return CalibrationError(f"{where}: {exc}")


# --------------------------------------------------------------------------- OpenCV FileStorage


def to_opencv_yaml(calib: StereoCalibration) -> str:
    """The calibration as OpenCV FileStorage YAML text (readable by ``cv2.FileStorage``)."""
    import cv2

    try:
        rect: StereoRectification | None = calib.rectify()
    except CalibrationModelError:
        rect = None  # a degenerate geometry has no rectification; the calibration itself is still written
    fs = cv2.FileStorage("calibration.yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
                         | cv2.FILE_STORAGE_FORMAT_YAML)
    fs.write("image_width", calib.left.width)
    fs.write("image_height", calib.left.height)
    fs.write("distortion_model", calib.left.distortion_model)
    fs.write("camera_name_left", calib.left.name or "left")
    fs.write("camera_name_right", calib.right.name or "right")
    fs.write("M1", calib.left.k)
    fs.write("D1", calib.left.d.reshape(1, -1))
    fs.write("M2", calib.right.k)
    fs.write("D2", calib.right.d.reshape(1, -1))
    fs.write("R", calib.rotation)
    fs.write("T", calib.translation_m.reshape(3, 1))
    if rect is not None:
        for name in ("r1", "r2", "p1", "p2", "q"):
            fs.write(name.upper(), getattr(rect, name))
    if calib.t_cam_imu is not None:
        fs.write("T_cam_imu", calib.t_cam_imu)
    if calib.timeshift_cam_imu_s is not None:
        fs.write("timeshift_cam_imu", float(calib.timeshift_cam_imu_s))
    return str(fs.releaseAndGetString())


def from_opencv_yaml(text: str, where: str = "OpenCV calibration") -> StereoCalibration:
    """Parse OpenCV FileStorage YAML/XML text written by OpenCV's stereo sample or :func:`to_opencv_yaml`."""
    import cv2

    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error as exc:
        raise CalibrationError(f"{where}: OpenCV cannot parse it: {exc.err if hasattr(exc, 'err') else exc}") from exc

    def mat(*names: str, required: bool = True) -> np.ndarray | None:
        for name in names:
            node = fs.getNode(name)
            if not node.empty():
                m = node.mat()
                if m is None:
                    raise CalibrationError(f"{where}: {name} is not a matrix")
                return np.asarray(m, dtype=np.float64)
        if required:
            raise CalibrationError(f"{where}: missing matrix {' or '.join(names)}")
        return None

    def scalar(name: str) -> float | None:
        node = fs.getNode(name)
        return None if node.empty() else float(node.real())

    try:
        k1, d1, k2, d2 = mat("M1", "K1"), mat("D1"), mat("M2", "K2"), mat("D2")
        rotation, translation = mat("R"), mat("T")
        width, height = scalar("image_width"), scalar("image_height")
        if width is None or height is None:
            size = mat("image_size", "imageSize", required=False)
            if size is None or size.size != 2:
                raise CalibrationError(f"{where}: missing image_width/image_height (or image_size)")
            width, height = float(size.ravel()[0]), float(size.ravel()[1])
        model_node = fs.getNode("distortion_model")
        model = "plumb_bob" if model_node.empty() else model_node.string()
        names = fs.getNode("camera_name_left"), fs.getNode("camera_name_right")
        name_l = "left" if names[0].empty() else names[0].string()
        name_r = "right" if names[1].empty() else names[1].string()
        rect_parts = [mat(n, required=False) for n in ("R1", "R2", "P1", "P2", "Q")]
        t_cam_imu = mat("T_cam_imu", required=False)
        shift = scalar("timeshift_cam_imu")
    finally:
        fs.release()
    assert k1 is not None and d1 is not None and k2 is not None and d2 is not None
    assert rotation is not None and translation is not None
    try:
        left = CameraModel(int(width), int(height), k1, d1.ravel(), model, name_l)
        right = CameraModel(int(width), int(height), k2, d2.ravel(), model, name_r)
        rect = None
        if all(p is not None for p in rect_parts):
            rect = StereoRectification(*rect_parts)
        return StereoCalibration(left, right, rotation, translation.ravel(), rect, t_cam_imu, shift, source=where)
    except CalibrationModelError as exc:
        raise _wrap(exc, where) from exc


# --------------------------------------------------------------------------- ROS camera_info


def to_ros_yaml(info: CameraInfo, camera_name: str) -> str:
    """One camera's ROS ``camera_info`` YAML (the layout camera_calibration_parsers writes)."""
    return (
        f"image_width: {info.width}\n"
        f"image_height: {info.height}\n"
        f"camera_name: {camera_name}\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n"
        f"  data: {_list(info.k)}\n"
        f"distortion_model: {info.distortion_model}\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: {len(info.d)}\n"
        f"  data: {_list(info.d)}\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n"
        f"  data: {_list(info.r)}\n"
        "projection_matrix:\n  rows: 3\n  cols: 4\n"
        f"  data: {_list(info.p)}\n"
    )


def ros_yaml_pair(calib: StereoCalibration) -> tuple[str, str]:
    """(left.yaml, right.yaml) texts for a stereo calibration."""
    try:
        info_l, info_r = calib.camera_infos(0)
    except CalibrationModelError as exc:
        raise CalibrationError(f"cannot rectify this calibration, so it has no ROS camera_info form: {exc}") from exc
    return to_ros_yaml(info_l, calib.left.name or "left"), to_ros_yaml(info_r, calib.right.name or "right")


def camera_info_from_ros_yaml(text: str, where: str = "camera_info YAML") -> tuple[CameraInfo, str]:
    """Parse one ROS ``camera_info`` YAML: (CameraInfo, camera_name)."""
    doc = _yaml_load(text, where)
    if not isinstance(doc, dict):
        raise CalibrationError(f"{where}: expected a YAML mapping, found {type(doc).__name__}")
    k = _matrix_from_rows_cols(_get(doc, "camera_matrix", where), (3, 3), f"{where}: camera_matrix")
    d_node = _get(doc, "distortion_coefficients", where)
    d = np.asarray(_get(d_node, "data", f"{where}: distortion_coefficients"), dtype=np.float64).ravel()
    r = (_matrix_from_rows_cols(doc["rectification_matrix"], (3, 3), f"{where}: rectification_matrix")
         if "rectification_matrix" in doc else np.eye(3))
    p = (_matrix_from_rows_cols(doc["projection_matrix"], (3, 4), f"{where}: projection_matrix")
         if "projection_matrix" in doc else np.hstack([k, np.zeros((3, 1))]))
    info = CameraInfo(0, "", int(_get(doc, "image_width", where)), int(_get(doc, "image_height", where)),
                      str(doc.get("distortion_model", "plumb_bob")), tuple(d.tolist()), tuple(k.ravel().tolist()),
                      tuple(r.ravel().tolist()), tuple(p.ravel().tolist()))
    return info, str(doc.get("camera_name", ""))


def from_ros_yaml_pair(left_text: str, right_text: str, where: str = "ROS camera_info pair") -> StereoCalibration:
    info_l, name_l = camera_info_from_ros_yaml(left_text, f"{where} (left)")
    info_r, name_r = camera_info_from_ros_yaml(right_text, f"{where} (right)")
    try:
        calib = StereoCalibration.from_camera_infos(info_l, info_r)
    except CalibrationModelError as exc:
        raise _wrap(exc, where) from exc
    from dataclasses import replace

    return replace(calib, left=replace(calib.left, name=name_l or "left"),
                   right=replace(calib.right, name=name_r or "right"), source=where)


# --------------------------------------------------------------------------- Kalibr camchain


_KALIBR_TO_MODEL = {"radtan": "plumb_bob", "equidistant": "equidistant"}


def to_kalibr_yaml(calib: StereoCalibration, rostopics: tuple[str, str] = (
        "/stereo/left/image_raw", "/stereo/right/image_raw")) -> str:
    """Kalibr ``camchain.yaml`` text (pinhole cameras, radtan or equidistant distortion)."""
    lines = []
    for i, cam in enumerate((calib.left, calib.right)):
        if cam.distortion_model == "equidistant":
            model, coeffs = "equidistant", cam.d
        elif cam.distortion_model == "plumb_bob" and (cam.d.size <= 4 or not np.any(cam.d[4:])):
            model, coeffs = "radtan", np.pad(cam.d, (0, max(0, 4 - cam.d.size)))[:4]
        else:
            raise CalibrationError(
                f"Kalibr's radtan model has 4 coefficients (k1 k2 p1 p2); this {cam.distortion_model} "
                f"calibration has {cam.d.size} with non-zero higher terms {cam.d[4:].tolist()}: save it as "
                "opencv or ros instead")
        lines.append(f"cam{i}:")
        if i == 1:
            t = np.eye(4)
            t[:3, :3] = calib.rotation
            t[:3, 3] = calib.translation_m
            lines.append("  T_cn_cnm1:")
            lines += [f"  - {_list(row)}" for row in t]
        if i == 0 and calib.t_cam_imu is not None:
            lines.append("  T_cam_imu:")
            lines += [f"  - {_list(row)}" for row in calib.t_cam_imu]
        lines.append("  camera_model: pinhole")
        lines.append(f"  distortion_coeffs: {_list(coeffs)}")
        lines.append(f"  distortion_model: {model}")
        lines.append(f"  intrinsics: {_list([cam.fx, cam.fy, cam.cx, cam.cy])}")
        lines.append(f"  resolution: [{cam.width}, {cam.height}]")
        lines.append(f"  rostopic: {rostopics[i]}")
        if i == 0 and calib.timeshift_cam_imu_s is not None:
            lines.append(f"  timeshift_cam_imu: {_num(calib.timeshift_cam_imu_s)}")
    return "\n".join(lines) + "\n"


def _kalibr_camera(node: Any, where: str, name: str) -> CameraModel:
    model = str(_get(node, "camera_model", where))
    if model != "pinhole":
        raise CalibrationError(f"{where}: camera_model {model!r} is not supported (only pinhole)")
    dist = str(_get(node, "distortion_model", where))
    if dist not in _KALIBR_TO_MODEL:
        raise CalibrationError(
            f"{where}: distortion_model {dist!r} is not supported (radtan or equidistant)")
    intr = np.asarray(_get(node, "intrinsics", where), dtype=np.float64).ravel()
    if intr.size != 4:
        raise CalibrationError(f"{where}: intrinsics must be [fu, fv, pu, pv], found {intr.tolist()}")
    res = _get(node, "resolution", where)
    k = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    try:
        return CameraModel(int(res[0]), int(res[1]), k, np.asarray(_get(node, "distortion_coeffs", where)),
                           _KALIBR_TO_MODEL[dist], name)
    except CalibrationModelError as exc:
        raise _wrap(exc, where) from exc


def from_kalibr_yaml(text: str, where: str = "Kalibr camchain") -> StereoCalibration:
    doc = _yaml_load(text, where)
    if not isinstance(doc, dict) or "cam0" not in doc or "cam1" not in doc:
        raise CalibrationError(f"{where}: a stereo camchain needs cam0 and cam1 blocks")
    cam0, cam1 = doc["cam0"], doc["cam1"]
    left = _kalibr_camera(cam0, f"{where}: cam0", "left")
    right = _kalibr_camera(cam1, f"{where}: cam1", "right")
    t = np.asarray(_get(cam1, "T_cn_cnm1", f"{where}: cam1"), dtype=np.float64)
    if t.shape != (4, 4):
        raise CalibrationError(f"{where}: cam1.T_cn_cnm1 must be 4x4, found shape {t.shape}")
    t_cam_imu = np.asarray(cam0["T_cam_imu"], dtype=np.float64) if "T_cam_imu" in cam0 else None
    shift = float(cam0["timeshift_cam_imu"]) if "timeshift_cam_imu" in cam0 else None
    try:
        return StereoCalibration(left, right, t[:3, :3], t[:3, 3], None, t_cam_imu, shift, source=where)
    except CalibrationModelError as exc:
        raise _wrap(exc, where) from exc


# --------------------------------------------------------------------------- EuRoC sensor.yaml


def _euroc_camera(text: str, where: str, name: str) -> tuple[CameraModel, np.ndarray]:
    doc = _yaml_load(text, where)
    if not isinstance(doc, dict) or doc.get("sensor_type") != "camera":
        raise CalibrationError(f"{where}: not an EuRoC camera sensor.yaml (sensor_type: camera)")
    model = str(doc.get("camera_model", "pinhole"))
    if model != "pinhole":
        raise CalibrationError(f"{where}: camera_model {model!r} is not supported (only pinhole)")
    dist = str(doc.get("distortion_model", "radial-tangential"))
    models = {"radial-tangential": "plumb_bob", "radtan": "plumb_bob", "equidistant": "equidistant"}
    if dist not in models:
        raise CalibrationError(f"{where}: distortion_model {dist!r} is not supported")
    intr = np.asarray(_get(doc, "intrinsics", where), dtype=np.float64).ravel()
    if intr.size != 4:
        raise CalibrationError(f"{where}: intrinsics must be [fu, fv, cu, cv], found {intr.tolist()}")
    res = _get(doc, "resolution", where)
    k = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    t_bs = _matrix_from_rows_cols(_get(doc, "T_BS", where), (4, 4), f"{where}: T_BS")
    try:
        cam = CameraModel(int(res[0]), int(res[1]), k, np.asarray(_get(doc, "distortion_coefficients", where)),
                          models[dist], name)
    except CalibrationModelError as exc:
        raise _wrap(exc, where) from exc
    return cam, t_bs


def from_euroc_sensor_yaml(left_text: str, right_text: str, where: str = "EuRoC sensor.yaml") -> StereoCalibration:
    left, t_b_c0 = _euroc_camera(left_text, f"{where} (cam0)", "cam0")
    right, t_b_c1 = _euroc_camera(right_text, f"{where} (cam1)", "cam1")
    t_c1_c0 = np.linalg.inv(t_b_c1) @ t_b_c0
    # EuRoC's rotation blocks are orthonormal to ~1e-9 only; re-orthonormalise so R is a rotation
    u, _s, vt = np.linalg.svd(t_c1_c0[:3, :3])
    rotation = u @ vt
    try:
        return StereoCalibration(left, right, rotation, t_c1_c0[:3, 3], None, np.linalg.inv(t_b_c0), None,
                                 source=where)
    except CalibrationModelError as exc:
        raise _wrap(exc, where) from exc


# --------------------------------------------------------------------------- files and folders


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError as exc:
        raise CalibrationError(f"calibration file {path} does not exist") from exc
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration file {path}: {exc}") from exc


def _decode(data: bytes, path: Path) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: not a text (UTF-8) calibration file") from exc


def sniff_format(text: str) -> str:
    """Which format one file is: ``opencv``, ``kalibr``, ``ros`` (one camera) or ``euroc`` (one camera)."""
    if "!!opencv-matrix" in text or re.search(r"^\s*<opencv_storage>", text, re.M):
        return "opencv"
    if re.search(r"^cam0\s*:", text, re.M):
        return "kalibr"
    if re.search(r"^sensor_type\s*:\s*camera", text, re.M) and "T_BS" in text:
        return "euroc"
    if re.search(r"^camera_matrix\s*:", text, re.M):
        return "ros"
    raise CalibrationError("not a calibration file headrig knows (OpenCV FileStorage with M1/D1/M2/D2/R/T, "
                           "ROS camera_info YAML, Kalibr camchain.yaml or EuRoC sensor.yaml)")


def _folder_files(folder: Path) -> tuple[Path, Path | None]:
    """The calibration file(s) inside a folder."""
    for a, b in (("left.yaml", "right.yaml"), ("left.yml", "right.yml"),
                 ("cam0/sensor.yaml", "cam1/sensor.yaml"), ("mav0/cam0/sensor.yaml", "mav0/cam1/sensor.yaml")):
        if (folder / a).is_file() and (folder / b).is_file():
            return folder / a, folder / b
    chains = sorted(folder.glob("*camchain*.yaml"))
    if chains:
        return chains[0], None
    for name in ("stereo.yaml", "stereo.yml", "calibration.yaml", "calibration.yml", "extrinsics.yml"):
        if (folder / name).is_file():
            return folder / name, None
    raise CalibrationError(
        f"{folder}: no calibration found (expected left.yaml + right.yaml, cam0/sensor.yaml + cam1/sensor.yaml, "
        "*camchain*.yaml or stereo.yaml)")


def read_calibration(path: str | Path, right_path: str | Path | None = None) -> CalibrationBundle:
    """Load a stereo calibration from a file, a pair of per-camera files, or a folder holding them.

    Raises :class:`~headrig.errors.CalibrationError` naming the file and what was wrong.
    """
    p = Path(path)
    right = Path(right_path) if right_path is not None else None
    if right is None and p.is_dir():
        p, right = _folder_files(p)
    data = _read(p)
    text = _decode(data, p)
    fmt = sniff_format(text)
    files: list[tuple[str, bytes]] = [(_attachment_name(p), data)]
    if fmt in ("ros", "euroc"):
        if right is None:
            raise CalibrationError(
                f"{p}: a {'ROS camera_info' if fmt == 'ros' else 'EuRoC sensor.yaml'} file describes one camera; "
                "give the right camera's file too (or the folder holding both)")
        right_data = _read(right)
        right_text = _decode(right_data, right)
        files.append((_attachment_name(right), right_data))
        if sniff_format(right_text) != fmt:
            raise CalibrationError(f"{right}: expected a {fmt} file like {p}, found {sniff_format(right_text)}")
        where = f"{p} + {right}"
        calib = (from_ros_yaml_pair(text, right_text, where) if fmt == "ros"
                 else from_euroc_sensor_yaml(text, right_text, where))
    elif fmt == "kalibr":
        calib = from_kalibr_yaml(text, str(p))
    else:
        calib = from_opencv_yaml(text, str(p))
    return CalibrationBundle(calib, fmt, tuple(files))


def _attachment_name(path: Path) -> str:
    """``cam0/sensor.yaml`` rather than a bare ``sensor.yaml`` twice."""
    if path.name == "sensor.yaml" and path.parent.name:
        return f"{path.parent.name}/{path.name}"
    return path.name


def load_calibration(path: str | Path, right_path: str | Path | None = None) -> StereoCalibration:
    """:func:`read_calibration` without the file bytes."""
    return read_calibration(path, right_path).calibration


def save_calibration(calib: StereoCalibration, path: str | Path, fmt: str = "opencv") -> list[Path]:
    """Write ``calib`` as ``fmt``; ``path`` is a file (opencv, kalibr) or a folder (ros: left.yaml +
    right.yaml). Returns the files written."""
    p = Path(path)
    if fmt == "ros":
        left_text, right_text = ros_yaml_pair(calib)
        p.mkdir(parents=True, exist_ok=True)
        out = [p / "left.yaml", p / "right.yaml"]
        out[0].write_text(left_text)
        out[1].write_text(right_text)
        return out
    if fmt == "kalibr":
        text = to_kalibr_yaml(calib)
    elif fmt == "opencv":
        text = to_opencv_yaml(calib)
    else:
        raise CalibrationError(f"cannot write calibration format {fmt!r} (opencv, ros, kalibr)")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return [p]


def camera_infos_from_files(paths: Sequence[str | Path]) -> tuple[CameraInfo, CameraInfo]:
    """CameraInfo for both cameras straight from calibration file(s) (stamp 0)."""
    return load_calibration(*paths).camera_infos(0)


__all__ = [
    "FORMATS",
    "YAML_MEDIA_TYPE",
    "CalibrationBundle",
    "CameraModel",
    "StereoCalibration",
    "camera_info_from_ros_yaml",
    "from_euroc_sensor_yaml",
    "from_kalibr_yaml",
    "from_opencv_yaml",
    "from_ros_yaml_pair",
    "load_calibration",
    "read_calibration",
    "ros_yaml_pair",
    "save_calibration",
    "sniff_format",
    "to_kalibr_yaml",
    "to_opencv_yaml",
    "to_ros_yaml",
]
