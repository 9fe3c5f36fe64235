"""The canonical stereo calibration model (pure numerics: numpy + OpenCV, no files).

One in-memory description of a stereo head, whatever file it came from (OpenCV FileStorage, ROS
``camera_info`` YAML, Kalibr ``camchain.yaml``, EuRoC ``sensor.yaml``; see :mod:`headrig.calibration_io`):

* per camera: image size, intrinsic matrix ``K``, distortion coefficients ``D`` and their model (ROS names:
  ``plumb_bob`` = OpenCV radial-tangential with 4, 5 or 8 coefficients, ``rational_polynomial`` = 8 or more,
  ``equidistant`` = OpenCV fisheye / Kalibr ``equidistant``, 4 coefficients);
* the stereo extrinsics ``R``, ``T`` with OpenCV's meaning: a point ``p_left`` in the left camera's optical
  frame is ``p_right = R @ p_left + T`` in the right one (Kalibr's ``T_cn_cnm1`` of cam1);
* optionally the rectification products the file carried (``R1, R2, P1, P2, Q``), so a file written by
  another tool rectifies exactly as that tool did; otherwise they are computed with ``cv2.stereoRectify``;
* optionally the camera–IMU extrinsic ``T_cam_imu`` (``p_cam = T @ p_imu``) and time shift (Kalibr).

Also here: the calibration *run* (corner detection on checkerboard / ChArUco image pairs, per-camera and
stereo calibration with OpenCV) as pure functions of image arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from headrig.messages import CameraInfo, FrameTransform

# OpenCV's stubs reject plain lists of numpy arrays in several calibration calls; call those untyped
_cv: Any = cv2

DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant")


class CalibrationModelError(ValueError):
    """A calibration does not make sense (wrong matrix shape, unknown model, inconsistent sizes)."""


def _matrix(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != int(np.prod(shape)):
        raise CalibrationModelError(f"{what}: expected {shape} values, found shape {arr.shape}")
    arr = arr.reshape(shape).copy()
    if not np.all(np.isfinite(arr)):
        raise CalibrationModelError(f"{what}: contains non-finite values")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics of one camera: ``k`` 3×3, ``d`` distortion coefficients, image ``width`` × ``height``."""

    width: int
    height: int
    k: np.ndarray
    d: np.ndarray
    distortion_model: str = "plumb_bob"
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "k", _matrix(self.k, (3, 3), "camera matrix K"))
        d = np.asarray(self.d, dtype=np.float64).ravel().copy()
        if not np.all(np.isfinite(d)):
            raise CalibrationModelError("distortion coefficients contain non-finite values")
        d.setflags(write=False)
        object.__setattr__(self, "d", d)
        if self.distortion_model not in DISTORTION_MODELS:
            raise CalibrationModelError(
                f"distortion model must be one of {', '.join(DISTORTION_MODELS)}, found {self.distortion_model!r}")
        if self.distortion_model == "equidistant" and d.size != 4:
            raise CalibrationModelError(f"equidistant distortion needs 4 coefficients, found {d.size}")
        if self.distortion_model != "equidistant" and d.size not in (0, 4, 5, 8, 12, 14):
            raise CalibrationModelError(
                f"{self.distortion_model} distortion needs 4, 5, 8, 12 or 14 coefficients, found {d.size}")
        if self.width <= 0 or self.height <= 0:
            raise CalibrationModelError(f"image size must be positive, found {self.width}x{self.height}")
        if self.k[0, 0] <= 0 or self.k[1, 1] <= 0:
            raise CalibrationModelError(f"focal lengths must be positive, found fx={self.k[0, 0]} fy={self.k[1, 1]}")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), the order OpenCV wants."""
        return (self.width, self.height)

    @property
    def fx(self) -> float:
        return float(self.k[0, 0])

    @property
    def fy(self) -> float:
        return float(self.k[1, 1])

    @property
    def cx(self) -> float:
        return float(self.k[0, 2])

    @property
    def cy(self) -> float:
        return float(self.k[1, 2])

    @property
    def is_fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    def hfov_deg(self) -> float:
        """Horizontal field of view of the pinhole part (distortion ignored)."""
        return math.degrees(math.atan2(self.cx, self.fx) + math.atan2(self.width - self.cx, self.fx))

    def opencv_distortion(self) -> np.ndarray:
        """Coefficients shaped for OpenCV (at least 4 values; a column for fisheye)."""
        if self.is_fisheye:
            return self.d.reshape(4, 1).copy()
        return self.d.copy() if self.d.size else np.zeros(5)

    def scaled(self, factor: float) -> CameraModel:
        """The same camera at ``factor`` × the resolution (pixel-centre convention of OpenCV)."""
        k = self.k.copy()
        k[0, 0] *= factor
        k[1, 1] *= factor
        k[0, 2] = (k[0, 2] + 0.5) * factor - 0.5
        k[1, 2] = (k[1, 2] + 0.5) * factor - 0.5
        return replace(self, k=k, width=round(self.width * factor), height=round(self.height * factor))

    def allclose(self, other: CameraModel, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
        d_self, d_other = _pad(self.d, other.d)
        return (self.size == other.size and self.distortion_model == other.distortion_model
                and np.allclose(self.k, other.k, rtol=rtol, atol=atol)
                and np.allclose(d_self, d_other, rtol=rtol, atol=atol))

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, name: str = "") -> CameraModel:
        """An ideal pinhole camera (square pixels, centred, no distortion) with a given horizontal FOV."""
        if not 0 < hfov_deg < 180:
            raise CalibrationModelError(f"horizontal FOV must be in (0, 180) degrees, found {hfov_deg}")
        f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        k = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        return cls(width, height, k, np.zeros(5), "plumb_bob", name)


def _pad(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distortion vectors compared with missing trailing coefficients as zeros (4 vs 5 plumb_bob)."""
    n = max(a.size, b.size)
    return np.pad(a, (0, n - a.size)), np.pad(b, (0, n - b.size))


@dataclass(frozen=True, eq=False)
class StereoRectification:
    """``cv2.stereoRectify`` products: rotations into the rectified frames, new projections, ``Q``."""

    r1: np.ndarray
    r2: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    q: np.ndarray

    def __post_init__(self) -> None:
        for name, shape in (("r1", (3, 3)), ("r2", (3, 3)), ("p1", (3, 4)), ("p2", (3, 4)), ("q", (4, 4))):
            object.__setattr__(self, name, _matrix(getattr(self, name), shape, name.upper()))

    @property
    def focal_px(self) -> float:
        return float(self.p1[0, 0])

    @property
    def baseline_m(self) -> float:
        """Distance between the rectified centres (positive), from ``P2[0,3] = -f·B`` (or ``P2[1,3]``)."""
        return float(math.hypot(self.p2[0, 3] / self.p2[0, 0], self.p2[1, 3] / self.p2[1, 1]))

    @property
    def is_horizontal(self) -> bool:
        return abs(self.p2[0, 3]) >= abs(self.p2[1, 3])

    def allclose(self, other: StereoRectification, rtol: float = 1e-9, atol: float = 1e-9) -> bool:
        return all(np.allclose(getattr(self, n), getattr(other, n), rtol=rtol, atol=atol)
                   for n in ("r1", "r2", "p1", "p2", "q"))


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """A calibrated stereo head; see the module docstring for conventions."""

    left: CameraModel
    right: CameraModel
    rotation: np.ndarray
    translation_m: np.ndarray
    rectification: StereoRectification | None = None
    t_cam_imu: np.ndarray | None = None
    timeshift_cam_imu_s: float | None = None
    #: the rectification's free-scaling parameter used when it has to be computed (0 = only valid pixels)
    alpha: float = 0.0
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        rotation = _matrix(self.rotation, (3, 3), "stereo rotation R")
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
            raise CalibrationModelError(f"stereo rotation R is not a rotation matrix: {rotation.tolist()}")
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation_m", _matrix(self.translation_m, (3,), "stereo translation T"))
        if self.t_cam_imu is not None:
            object.__setattr__(self, "t_cam_imu", _matrix(self.t_cam_imu, (4, 4), "T_cam_imu"))
        if self.left.size != self.right.size:
            raise CalibrationModelError(
                f"left and right images must have one size, found {self.left.size} and {self.right.size}")
        if self.left.is_fisheye != self.right.is_fisheye:
            raise CalibrationModelError("left and right cameras must both be fisheye (equidistant) or neither")
        if self.baseline_m <= 0:
            raise CalibrationModelError("stereo baseline is zero")

    # ------------------------------------------------------------------ geometry

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.translation_m))

    @property
    def size(self) -> tuple[int, int]:
        return self.left.size

    def transform_right_in_left(self) -> np.ndarray:
        """4×4 pose of the right camera in the left camera's frame (inverse of ``[R|T]``)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation.T
        out[:3, 3] = -self.rotation.T @ self.translation_m
        return out

    def rectify(self) -> StereoRectification:
        """The rectification: the file's own if it had one, else ``cv2.stereoRectify`` (zero disparity
        at infinity, ``alpha``)."""
        if self.rectification is not None:
            return self.rectification
        return compute_rectification(self.left, self.right, self.rotation, self.translation_m, self.alpha)

    def with_rectification(self, rectification: StereoRectification | None = None) -> StereoCalibration:
        """A copy that carries ``rectification`` (default: freshly computed from R, T)."""
        rect = rectification if rectification is not None else compute_rectification(
            self.left, self.right, self.rotation, self.translation_m, self.alpha)
        return replace(self, rectification=rect)

    def scaled(self, factor: float) -> StereoCalibration:
        """The same head at another resolution (e.g. VGA calibration used at QVGA); rectification recomputed."""
        return replace(self, left=self.left.scaled(factor), right=self.right.scaled(factor), rectification=None)

    # ------------------------------------------------------------------ ROS view

    def camera_infos(self, stamp_ns: int, left_frame_id: str = "camera_left",
                     right_frame_id: str = "camera_right") -> tuple[CameraInfo, CameraInfo]:
        """``sensor_msgs/CameraInfo`` for both cameras: K, D of each; R, P of the rectification
        (the right P carries ``-fx·B`` in ``P[0,3]``)."""
        rect = self.rectify()
        out = []
        for cam, r, p, frame in ((self.left, rect.r1, rect.p1, left_frame_id),
                                 (self.right, rect.r2, rect.p2, right_frame_id)):
            out.append(CameraInfo(
                stamp_ns=stamp_ns, frame_id=frame, width=cam.width, height=cam.height,
                distortion_model=cam.distortion_model, d=tuple(float(v) for v in cam.d),
                k=tuple(float(v) for v in cam.k.ravel()), r=tuple(float(v) for v in r.ravel()),
                p=tuple(float(v) for v in p.ravel()),
            ))
        return out[0], out[1]

    def static_transforms(self, stamp_ns: int, left_frame_id: str = "camera_left",
                          right_frame_id: str = "camera_right") -> tuple[FrameTransform, ...]:
        """``/tf_static`` entries the stereo head defines: right camera in the left, and the rectified
        left frame (``<left>_rect``, where dense depth images live) in the left."""
        from scipy.spatial.transform import Rotation

        pose = self.transform_right_in_left()
        rect = self.rectify()
        right = FrameTransform(stamp_ns, left_frame_id, right_frame_id,
                               tuple(float(v) for v in pose[:3, 3]),  # type: ignore[arg-type]
                               tuple(float(v) for v in Rotation.from_matrix(pose[:3, :3]).as_quat()))  # type: ignore[arg-type]
        # p_rect = R1 @ p_left, so the rect frame's axes in the left frame are the rows of R1
        rect_tf = FrameTransform(stamp_ns, left_frame_id, f"{left_frame_id}_rect", (0.0, 0.0, 0.0),
                                 tuple(float(v) for v in Rotation.from_matrix(rect.r1.T).as_quat()))  # type: ignore[arg-type]
        return (right, rect_tf)

    # ------------------------------------------------------------------ comparison / construction

    def allclose(self, other: StereoCalibration, rtol: float = 1e-9, atol: float = 1e-12,
                 compare_rectification: bool = False) -> bool:
        """Same intrinsics, distortion and extrinsics within tolerance (rectification optional)."""
        ok = (self.left.allclose(other.left, rtol, atol) and self.right.allclose(other.right, rtol, atol)
              and np.allclose(self.rotation, other.rotation, rtol=rtol, atol=max(atol, 1e-12))
              and np.allclose(self.translation_m, other.translation_m, rtol=rtol, atol=max(atol, 1e-12)))
        if ok and compare_rectification:
            ok = self.rectify().allclose(other.rectify(), rtol=rtol, atol=max(atol, 1e-9))
        return bool(ok)

    @classmethod
    def nominal(cls, width: int, height: int, hfov_deg: float, baseline_m: float) -> StereoCalibration:
        """Two ideal, parallel pinhole cameras (a twin's exact model, or a stand-in before calibration)."""
        left = CameraModel.from_fov(width, height, hfov_deg, "left")
        right = replace(left, name="right")
        return cls(left, right, np.eye(3), np.array([-baseline_m, 0.0, 0.0]), source="nominal")

    @classmethod
    def from_camera_infos(cls, left: CameraInfo, right: CameraInfo) -> StereoCalibration:
        """Recover R, T from a rectified ROS pair: ``R = R2ᵀ·R1``, ``T = R2ᵀ·(Tx, Ty, 0)`` with
        ``Tx = P2[0,3]/P2[0,0]``."""
        k1 = np.asarray(left.k).reshape(3, 3)
        k2 = np.asarray(right.k).reshape(3, 3)
        if k1[0, 0] == 0 or k2[0, 0] == 0:
            raise CalibrationModelError("camera_info is uncalibrated (K[0] == 0)")
        r1 = np.asarray(left.r).reshape(3, 3)
        r2 = np.asarray(right.r).reshape(3, 3)
        p1 = np.asarray(left.p).reshape(3, 4)
        p2 = np.asarray(right.p).reshape(3, 4)
        t_rect = np.array([p2[0, 3] / p2[0, 0] - p1[0, 3] / p1[0, 0],
                           p2[1, 3] / p2[1, 1] - p1[1, 3] / p1[1, 1], 0.0])
        if not np.any(t_rect):
            raise CalibrationModelError(
                "right camera_info P has no baseline (P[0,3] == P[1,3] == 0): not a stereo pair")
        rotation = r2.T @ r1
        translation = r2.T @ t_rect
        cam_l = CameraModel(left.width, left.height, k1, np.asarray(left.d), left.distortion_model, "left")
        cam_r = CameraModel(right.width, right.height, k2, np.asarray(right.d), right.distortion_model, "right")
        q = _q_from_projections(p1, p2)
        rect = StereoRectification(r1, r2, p1, p2, q)
        return cls(cam_l, cam_r, rotation, translation, rect)


def _q_from_projections(p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """The disparity-to-depth matrix OpenCV's ``stereoRectify`` returns, rebuilt from P1, P2."""
    f = p1[0, 0]
    cx1, cy1 = p1[0, 2], p1[1, 2]
    if abs(p2[0, 3]) >= abs(p2[1, 3]):
        tx = p2[0, 3] / p2[0, 0]
        cx2 = p2[0, 2]
        return np.array([[1, 0, 0, -cx1], [0, 1, 0, -cy1], [0, 0, 0, f],
                         [0, 0, -1.0 / tx, (cx1 - cx2) / tx]], dtype=np.float64)
    ty = p2[1, 3] / p2[1, 1]
    cy2 = p2[1, 2]
    return np.array([[1, 0, 0, -cx1], [0, 1, 0, -cy1], [0, 0, 0, f],
                     [0, 0, -1.0 / ty, (cy1 - cy2) / ty]], dtype=np.float64)


def compute_rectification(left: CameraModel, right: CameraModel, rotation: np.ndarray,
                          translation_m: np.ndarray, alpha: float = 0.0) -> StereoRectification:
    """``cv2.stereoRectify`` (or its fisheye twin) with zero disparity at infinity."""
    t = np.asarray(translation_m, dtype=np.float64).reshape(3, 1)  # OpenCV 5 rejects a (3,) vector
    r = np.asarray(rotation, dtype=np.float64)
    if left.is_fisheye:
        r1, r2, p1, p2, q = cv2.fisheye.stereoRectify(
            left.k, left.opencv_distortion(), right.k, right.opencv_distortion(), left.size, r, t,
            flags=cv2.CALIB_ZERO_DISPARITY, newImageSize=left.size, balance=float(alpha), fov_scale=1.0)
    else:
        r1, r2, p1, p2, q, _roi1, _roi2 = cv2.stereoRectify(
            left.k, left.opencv_distortion(), right.k, right.opencv_distortion(), left.size, r, t,
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=float(alpha))
    return StereoRectification(r1, r2, p1, p2, q)


# --------------------------------------------------------------------------- calibration runs


@dataclass(frozen=True)
class BoardSpec:
    """A calibration target. ``kind`` ``checkerboard``: ``cols`` × ``rows`` *inner* corners;
    ``charuco``: ``cols`` × ``rows`` *squares*, ``marker_m`` the ArUco marker side, ``dictionary`` an
    ``cv2.aruco`` name such as ``DICT_4X4_50``."""

    kind: str = "checkerboard"
    cols: int = 9
    rows: int = 6
    square_m: float = 0.025
    marker_m: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("checkerboard", "charuco"):
            raise CalibrationModelError(f"board kind must be checkerboard or charuco, found {self.kind!r}")
        if self.cols < 2 or self.rows < 2:
            raise CalibrationModelError(f"board needs at least 2×2 corners/squares, found {self.cols}×{self.rows}")
        if self.square_m <= 0:
            raise CalibrationModelError(f"square size must be > 0, found {self.square_m}")
        if self.kind == "charuco" and not 0 < self.marker_m < self.square_m:
            raise CalibrationModelError(
                f"ChArUco marker size must be in (0, square size {self.square_m}), found {self.marker_m}")

    def object_points(self) -> np.ndarray:
        """N×3 float32 board-frame corner coordinates (metres, z = 0) for a checkerboard."""
        grid = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2)
        pts = np.zeros((self.cols * self.rows, 3), np.float32)
        pts[:, :2] = grid * self.square_m
        return pts

    def charuco_board(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, dictionary)


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image


def detect_board(image: np.ndarray, board: BoardSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """Find the board: (object points N×3, image points N×2, float32), or None if it is not seen whole
    (checkerboard) or fewer than 6 ChArUco corners are found."""
    grey = _grey(image)
    if board.kind == "checkerboard":
        pattern = (board.cols, board.rows)
        found, corners = cv2.findChessboardCornersSB(grey, pattern, flags=cv2.CALIB_CB_ACCURACY)
        if not found:
            found, corners = cv2.findChessboardCorners(
                grey, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                return None
            corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                                       (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
        return board.object_points(), corners.reshape(-1, 2).astype(np.float32)
    detector = cv2.aruco.CharucoDetector(board.charuco_board())
    corners, ids, _marker_corners, _marker_ids = detector.detectBoard(grey)
    if ids is None or len(ids) < 6:
        return None
    board_any: Any = board.charuco_board()
    obj, img = board_any.matchImagePoints(corners, ids)
    return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


@dataclass(frozen=True, eq=False)
class StereoCalibrationResult:
    """What a calibration run produced, with its reprojection errors (pixels, RMS)."""

    calibration: StereoCalibration
    rms_left_px: float
    rms_right_px: float
    rms_stereo_px: float
    pairs_used: int
    pairs_total: int
    per_pair_rms_px: tuple[float, ...]


def _common_points(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Board points seen in both images of a pair (ChArUco may see different subsets)."""
    obj_a, img_a = a
    obj_b, img_b = b
    if len(obj_a) == len(obj_b) and np.array_equal(obj_a, obj_b):
        return obj_a, img_a, img_b
    key_b = {tuple(np.round(p, 7)): i for i, p in enumerate(obj_b)}
    ia, ib = [], []
    for i, p in enumerate(obj_a):
        j = key_b.get(tuple(np.round(p, 7)))
        if j is not None:
            ia.append(i)
            ib.append(j)
    return obj_a[ia], img_a[ia], img_b[ib]


def calibrate_stereo(
    pairs: Sequence[tuple[np.ndarray, np.ndarray]],
    board: BoardSpec,
    distortion_model: str = "plumb_bob",
    fix_k3: bool = True,
    min_pairs: int = 5,
) -> StereoCalibrationResult:
    """Calibrate a stereo head from image pairs of a board.

    Each camera is calibrated alone (``cv2.calibrateCamera``, or ``cv2.fisheye.calibrate`` for
    ``equidistant``) on every view where it sees the board, then the pair with ``cv2.stereoCalibrate``
    (intrinsics fixed) on views both see. Raises :class:`CalibrationModelError` with fewer than
    ``min_pairs`` usable pairs.
    """
    if not pairs:
        raise CalibrationModelError("no image pairs given")
    size = (pairs[0][0].shape[1], pairs[0][0].shape[0])
    views_l, views_r, stereo_obj, stereo_l, stereo_r = [], [], [], [], []
    for i, (img_l, img_r) in enumerate(pairs):
        if img_l.shape[:2] != (size[1], size[0]) or img_r.shape[:2] != (size[1], size[0]):
            raise CalibrationModelError(
                f"pair {i}: image sizes {img_l.shape[1]}x{img_l.shape[0]} / {img_r.shape[1]}x{img_r.shape[0]} "
                f"differ from the first pair's {size[0]}x{size[1]}")
        det_l = detect_board(img_l, board)
        det_r = detect_board(img_r, board)
        if det_l is not None and len(det_l[0]) >= 6:
            views_l.append(det_l)
        if det_r is not None and len(det_r[0]) >= 6:
            views_r.append(det_r)
        if det_l is not None and det_r is not None:
            obj, pl, pr = _common_points(det_l, det_r)
            if len(obj) >= 6:
                stereo_obj.append(obj)
                stereo_l.append(pl)
                stereo_r.append(pr)
    if len(stereo_obj) < min_pairs:
        raise CalibrationModelError(
            f"the board was found in both images of {len(stereo_obj)} of {len(pairs)} pairs; "
            f"need at least {min_pairs} (check the board size: {board.cols}x{board.rows} "
            f"{'inner corners' if board.kind == 'checkerboard' else 'squares'})")
    fisheye = distortion_model == "equidistant"
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)

    def mono(views: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
        obj = [v[0].reshape(-1, 1, 3).astype(np.float64) for v in views]
        img = [v[1].reshape(-1, 1, 2).astype(np.float64) for v in views]
        if fisheye:
            flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
            rms, k, d, _r, _t = _cv.fisheye.calibrate(obj, img, size, None, None, flags=flags, criteria=criteria)
            return float(rms), k, d.ravel()
        flags = 0
        if distortion_model == "rational_polynomial":
            flags |= cv2.CALIB_RATIONAL_MODEL
        elif fix_k3:
            flags |= cv2.CALIB_FIX_K3
        rms, k, d, _r, _t = cv2.calibrateCamera([o.astype(np.float32) for o in obj],
                                                [i.astype(np.float32) for i in img], size, None, None,
                                                flags=flags, criteria=criteria)
        return float(rms), k, d.ravel()

    rms_l, k_l, d_l = mono(views_l)
    rms_r, k_r, d_r = mono(views_r)
    if fisheye:
        obj_f = [o.reshape(-1, 1, 3).astype(np.float64) for o in stereo_obj]
        il = [p.reshape(-1, 1, 2).astype(np.float64) for p in stereo_l]
        ir = [p.reshape(-1, 1, 2).astype(np.float64) for p in stereo_r]
        result = _cv.fisheye.stereoCalibrate(obj_f, il, ir, k_l, d_l.reshape(4, 1), k_r, d_r.reshape(4, 1), size,
                                             flags=cv2.fisheye.CALIB_FIX_INTRINSIC, criteria=criteria)
        rms_s, rotation, translation = result[0], result[5], result[6]
    else:
        result = _cv.stereoCalibrate(stereo_obj, stereo_l, stereo_r, k_l, d_l, k_r, d_r, size,
                                     flags=cv2.CALIB_FIX_INTRINSIC, criteria=criteria)
        rms_s, rotation, translation = result[0], result[5], result[6]
    cam_l = CameraModel(size[0], size[1], k_l, d_l, distortion_model, "left")
    cam_r = CameraModel(size[0], size[1], k_r, d_r, distortion_model, "right")
    calib = StereoCalibration(cam_l, cam_r, rotation, np.asarray(translation).ravel(), source="headrig calibrate")
    per_pair = _per_pair_rms(calib, stereo_obj, stereo_l, stereo_r)
    return StereoCalibrationResult(calib, rms_l, rms_r, float(rms_s), len(stereo_obj), len(pairs), per_pair)


def _per_pair_rms(calib: StereoCalibration, obj: list[np.ndarray], pts_l: list[np.ndarray],
                  pts_r: list[np.ndarray]) -> tuple[float, ...]:
    """RMS reprojection error of each pair with the left board pose from PnP and the right through R, T."""
    out = []
    for o, pl, pr in zip(obj, pts_l, pts_r):
        if calib.left.is_fisheye:
            und = cv2.fisheye.undistortPoints(pl.reshape(-1, 1, 2).astype(np.float64), calib.left.k,
                                              calib.left.opencv_distortion())
            ok, rvec, tvec = cv2.solvePnP(o, und, np.eye(3), None)
        else:
            ok, rvec, tvec = cv2.solvePnP(o, pl, calib.left.k, calib.left.opencv_distortion())
        if not ok:
            out.append(float("nan"))
            continue
        r_board = cv2.Rodrigues(rvec)[0]
        r_right = calib.rotation @ r_board
        t_right = calib.rotation @ tvec.ravel() + calib.translation_m
        errs = []
        for cam, pts, r, t in ((calib.left, pl, r_board, tvec.ravel()), (calib.right, pr, r_right, t_right)):
            rv = cv2.Rodrigues(r)[0]
            if cam.is_fisheye:
                proj = cv2.fisheye.projectPoints(o.reshape(-1, 1, 3).astype(np.float64), rv, t.reshape(3, 1),
                                                 cam.k, cam.opencv_distortion())[0]
            else:
                proj = cv2.projectPoints(o.astype(np.float64), rv, t, cam.k, cam.opencv_distortion())[0]
            errs.append(np.sum((proj.reshape(-1, 2) - pts.reshape(-1, 2)) ** 2, axis=1))
        out.append(float(np.sqrt(np.mean(np.concatenate(errs)))))
    return tuple(out)


__all__ = [
    "DISTORTION_MODELS",
    "BoardSpec",
    "CalibrationModelError",
    "CameraModel",
    "StereoCalibration",
    "StereoCalibrationResult",
    "StereoRectification",
    "calibrate_stereo",
    "compute_rectification",
    "detect_board",
]
