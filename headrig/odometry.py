"""The visual-odometry node: stereo pairs + IMU in, ``/vo/odometry`` and ``/tf`` (world → head) out.

:class:`OdometryStage` is a :mod:`headrig.pipeline` stage: ``headrig replay`` runs it offline (registered
in ``REPLAY_STAGES``; ``--vo``, ``--trajectory OUT.tum``), the daemon live (``LIVE_STAGES``). It learns what
it needs from the stream itself, by message type:

* ``CameraInfo`` of the left and right cameras → the stereo calibration (rectification from R and P);
* ``/tf_static`` (``TransformBatch``) → where the left camera and the IMU sit on the head;
* ``ImuSample`` (+ ``MagneticField``) → the gyro rotation between frames (prior and KLT prediction),
  corrected by the gyro bias of the AHRS (:mod:`headrig.fusion.attitude`), and at the first frame the
  AHRS attitude (gravity, so ``world`` z is up, and magnetic heading; the accelerometer alone before
  the AHRS has seeded);
* ``StereoFramePair`` → one VO step, published at the camera rate: ``/vo/odometry``, ``/tf`` and the
  frame's inlier stereo points on ``/vo/points`` (``PointCloud`` in ``head``, for
  :class:`headrig.fusion.mapping.WorldMap`).

A pair waits (a few tens of ms of log time at most) until the IMU has covered its stamp, so the gyro
rotation is integrated over the whole interval. Without an IMU the VO runs on vision alone. A frame the
VO cannot solve is published with ``status="imu_fallback"`` (or ``"hold_fallback"`` without an IMU) and
an inflated covariance; a diagnostics message says why.
"""

from __future__ import annotations

import argparse
import logging
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from headrig.bus import Envelope
from headrig.errors import CalibrationError
from headrig.fusion import metrics
from headrig.fusion.attitude import AttitudeEstimator, Orientation
from headrig.fusion.transforms import RigidTransform, TransformBuffer
from headrig.fusion.vo import GyroIntegrator, StereoOdometry, VoConfig, VoFrame, gravity_attitude
from headrig.messages import (
    DIAG_OK,
    DIAG_WARN,
    CameraInfo,
    Diagnostics,
    DiagnosticStatus,
    FrameTransform,
    ImuSample,
    MagneticField,
    Odometry,
    PointCloud,
    StereoFramePair,
    TransformBatch,
)

log = logging.getLogger(__name__)

ODOMETRY_TOPIC = "/vo/odometry"
#: the VO's inlier stereo points of each frame (head frame, the frame's stamp), for world-frame mapping
POINTS_TOPIC = "/vo/points"
TF_TOPIC = "/tf"
DIAGNOSTICS_TOPIC = "/diagnostics"
INPUT_TYPES = (StereoFramePair, ImuSample, MagneticField, CameraInfo, TransformBatch)
#: the optical frame of a camera mounted looking along the head's x axis (z forward, x right, y down)
R_HEAD_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: how long (stamp time) a stereo pair waits for the IMU to cover it
IMU_WAIT_NS = 60_000_000


class OdometryStage:
    """Runs :class:`~headrig.fusion.vo.StereoOdometry` on a message stream (see the module docstring)."""

    name = "vo"

    def __init__(self, config: VoConfig | None = None, trajectory_path: str | Path | None = None,
                 world_frame: str = "world", head_frame: str = "head") -> None:
        self.config = config or VoConfig()
        self.trajectory_path = Path(trajectory_path) if trajectory_path else None
        self.world_frame = world_frame
        self.head_frame = head_frame
        self.tf = TransformBuffer()
        self.gyro = GyroIntegrator()
        self.ahrs = AttitudeEstimator()
        self._attitude: Orientation | None = None
        self._last_mag: MagneticField | None = None
        self.camera_infos: dict[str, CameraInfo] = {}
        self.vo: StereoOdometry | None = None
        self._vo_key: tuple[Any, ...] | None = None
        self._imu_frame: str | None = None
        self._pending: deque[tuple[StereoFramePair, int]] = deque()
        self._prev_stamp: int | None = None
        self.poses: list[tuple[int, RigidTransform]] = []
        self.frames: list[VoFrame] = []
        self.statuses: dict[str, int] = {}
        self._warned: set[str] = set()

    # ------------------------------------------------------------------ stage interface

    def handle(self, envelope: Envelope, emit: Any) -> None:
        msg = envelope.message
        if isinstance(msg, ImuSample):
            self.gyro.add(msg)
            self._imu_frame = msg.frame_id or self._imu_frame
            self._update_attitude(msg)
            self._drain(emit, final=False)
        elif isinstance(msg, MagneticField):
            self._last_mag = msg
        elif isinstance(msg, CameraInfo):
            self.camera_infos[msg.frame_id] = msg
        elif isinstance(msg, TransformBatch):
            if msg.static:
                self.tf.add_message(msg)
        elif isinstance(msg, StereoFramePair):
            self._pending.append((msg, envelope.log_time_ns))
            self._drain(emit, final=False)

    def close(self, emit: Any) -> None:
        self._drain(emit, final=True)
        if self.trajectory_path is not None:
            self.write_trajectory(self.trajectory_path)

    # ------------------------------------------------------------------ results

    def trajectory(self) -> metrics.Trajectory:
        """Every published pose so far (world → head)."""
        stamps = np.asarray([s for s, _ in self.poses], dtype=np.int64)
        pos = np.asarray([p.translation for _, p in self.poses]).reshape(-1, 3)
        quats = np.asarray([p.quat_xyzw() for _, p in self.poses]).reshape(-1, 4)
        return metrics.Trajectory(stamps, pos, quats)

    def write_trajectory(self, path: str | Path) -> None:
        metrics.write_tum(path, self.trajectory(),
                          header=f"headrig visual odometry: T_{self.world_frame}_{self.head_frame}, TUM format "
                                 "(t[s] x y z qx qy qz qw)")

    # ------------------------------------------------------------------ internals

    def _drain(self, emit: Any, final: bool) -> None:
        """Process the pairs whose IMU interval is covered (or that waited long enough)."""
        while self._pending:
            pair, log_time = self._pending[0]
            newest_imu = self.gyro.latest_ns
            waiting_for_imu = (self.config.use_imu and newest_imu is not None and newest_imu < pair.stamp_ns
                               and not final and len(self._pending) < 3
                               and newest_imu > pair.stamp_ns - IMU_WAIT_NS)
            if waiting_for_imu:
                return
            self._pending.popleft()
            self._process(pair, log_time, emit)

    def _ensure_vo(self, pair: StereoFramePair) -> StereoOdometry | None:
        left = self.camera_infos.get(pair.left_frame_id)
        right = self.camera_infos.get(pair.right_frame_id)
        # camera_info comes with every frame: rebuild only when the calibration itself changes
        key = (pair.width, pair.height, _info_key(left), _info_key(right))
        if self.vo is not None and key == self._vo_key:
            return self.vo
        if left is None or right is None:
            self._warn_once("no-camera-info", f"no CameraInfo for {pair.left_frame_id!r} and "
                            f"{pair.right_frame_id!r} yet: cannot run visual odometry without the calibration")
            return None
        from headrig.fusion.calibration import StereoCalibration
        from headrig.fusion.stereo import SparseStereo

        try:
            calib = StereoCalibration.from_camera_infos(left, right)
        except ValueError as exc:
            raise CalibrationError(f"stereo camera_info of {pair.left_frame_id}/{pair.right_frame_id}: {exc}") from None
        if (calib.size[0], calib.size[1]) != (pair.width, pair.height):
            factor = pair.width / calib.size[0]
            calib = calib.scaled(factor)
        stereo = SparseStereo(calib)
        t_head_camera = self._extrinsic(pair.left_frame_id, RigidTransform(R_HEAD_OPTICAL, np.zeros(3)))
        t_head_imu = self._extrinsic(self._imu_frame or "imu", RigidTransform.identity())
        previous = self.vo
        self.vo = StereoOdometry(stereo, t_head_camera=t_head_camera, t_head_imu=t_head_imu,
                                 rect_rotation=stereo.rectifier.rectification.r1, config=self.config,
                                 initial_pose_world_head=previous.pose_world_head if previous else None)
        self._vo_key = key
        return self.vo

    def _extrinsic(self, frame: str, default: RigidTransform) -> RigidTransform:
        try:
            return self.tf.lookup(self.head_frame, frame, 0)
        except LookupError:
            self._warn_once(f"no-tf-{frame}", f"no /tf_static from {self.head_frame!r} to {frame!r}: assuming "
                            "the default mounting (camera looking along the head's x axis, IMU = head)")
            return default

    def _process(self, pair: StereoFramePair, log_time_ns: int, emit: Any) -> None:
        vo = self._ensure_vo(pair)
        if vo is None:
            return
        rotation = None
        attitude = None
        if self._prev_stamp is not None and vo.frames > 0:
            rotation = self.gyro.rotation(self._prev_stamp, pair.stamp_ns)
        elif vo.frames == 0:
            if self._attitude is not None:
                attitude = self._attitude.rotation()  # gravity + magnetic heading from the AHRS
            else:
                accel = self.gyro.mean_accel(pair.stamp_ns)
                if accel is not None and np.linalg.norm(accel) > 1.0:
                    attitude = gravity_attitude(accel)
        frame = vo.process(pair.stamp_ns, pair.left, pair.right, imu_rotation=rotation,
                           attitude_world_imu=attitude, inertial=self.gyro)
        self._prev_stamp = pair.stamp_ns
        self.frames.append(frame)
        self.statuses[frame.status] = self.statuses.get(frame.status, 0) + 1
        pose = frame.pose_world_head
        self.poses.append((pair.stamp_ns, pose))
        emit(Envelope(ODOMETRY_TOPIC, self.odometry_message(frame, pair.seq), log_time_ns))
        tf = FrameTransform(pair.stamp_ns, self.world_frame, self.head_frame,
                            tuple(float(v) for v in pose.translation),  # type: ignore[arg-type]
                            pose.quat_xyzw())
        emit(Envelope(TF_TOPIC, TransformBatch((tf,)), log_time_ns))
        if len(frame.points_head_m):
            emit(Envelope(POINTS_TOPIC, PointCloud(pair.stamp_ns, self.head_frame,
                                                   frame.points_head_m.astype(np.float32), seq=pair.seq),
                          log_time_ns))
        if frame.status not in ("ok", "init"):
            status = DiagnosticStatus("vo", DIAG_WARN, f"{frame.status}: {frame.reason}", "visual_odometry",
                                      (("tracked", str(frame.tracked)), ("stamp_ns", str(frame.stamp_ns))))
            emit(Envelope(DIAGNOSTICS_TOPIC, Diagnostics(pair.stamp_ns, (status,)), log_time_ns))
        elif frame.keyframe and len(self.frames) % 50 == 1:
            status = DiagnosticStatus("vo", DIAG_OK, "tracking", "visual_odometry",
                                      (("tracked", str(frame.tracked)), ("inliers", str(frame.inliers))))
            emit(Envelope(DIAGNOSTICS_TOPIC, Diagnostics(pair.stamp_ns, (status,)), log_time_ns))

    def _update_attitude(self, sample: ImuSample) -> None:
        """Run the AHRS: its static-window seed and stationary tracking give the gyro bias the VO's
        rotation prior needs, and its attitude (gravity, magnetic heading) places the first pose."""
        mag = self._last_mag
        if mag is not None and abs(mag.stamp_ns - sample.stamp_ns) > 20_000_000:
            mag = None
        try:
            orientation = self.ahrs.update(sample, mag)
        except ValueError:  # out-of-order sample: the gyro integrator skipped it too
            return
        if orientation is not None:
            self._attitude = orientation
            self.gyro.bias_radps = np.asarray(orientation.gyro_bias_radps, dtype=float)

    def odometry_message(self, frame: VoFrame, seq: int = 0) -> Odometry:
        pose = frame.pose_world_head
        # twist in the child (head) frame, as nav_msgs/Odometry defines it
        return Odometry(
            stamp_ns=frame.stamp_ns,
            position_m=tuple(float(v) for v in pose.translation),  # type: ignore[arg-type]
            orientation_xyzw=pose.quat_xyzw(),
            frame_id=self.world_frame,
            child_frame_id=self.head_frame,
            linear_velocity_mps=tuple(float(v) for v in frame.linear_velocity_mps),  # type: ignore[arg-type]
            angular_velocity_radps=tuple(float(v) for v in frame.angular_velocity_radps),  # type: ignore[arg-type]
            pose_covariance=tuple(float(v) for v in np.asarray(frame.covariance).reshape(36)),
            seq=seq,
            status=frame.status,
        )

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message)


def _info_key(info: CameraInfo | None) -> tuple[Any, ...] | None:
    if info is None:
        return None
    return (info.width, info.height, info.distortion_model, info.d, info.k, info.r, info.p)


# --------------------------------------------------------------------------- registry hooks


def add_arguments(parser: Any) -> None:
    """Options of the VO stage for ``headrig replay`` / ``headrig batch``."""
    parser.add_argument("--vo", choices=("auto", "on", "off"), default="auto",
                        help="run the stereo visual odometry (auto: when the log has stereo images and no "
                             "/vo/odometry of its own)")
    parser.add_argument("--vo-no-imu", action="store_true",
                        help="visual odometry without the IMU (no rotation prior, prediction or attitude)")
    parser.add_argument("--vo-fallback", choices=("inertial", "zero"), default="inertial",
                        help="translation of a frame vision cannot solve: inertial dead reckoning (up to "
                             "1.5 s) or zero; either way flagged imu_fallback with an inflated covariance")
    parser.add_argument("--trajectory", metavar="OUT.tum", default=None,
                        help="write the visual odometry trajectory (world → head) in TUM format")


def _log_wants_vo(paths: Any) -> bool:
    from headrig.replay import LogReader

    try:
        topics = LogReader(paths).topics()
    except Exception:  # an unreadable log fails later with the replay's own, better message
        return False
    has_stereo = any(t.endswith("image_raw") and "stereo" in t for t in topics) or "/stereo" in topics
    return has_stereo and ODOMETRY_TOPIC not in topics


def create(args: argparse.Namespace) -> OdometryStage | None:
    mode = getattr(args, "vo", "auto")
    trajectory = getattr(args, "trajectory", None)
    if mode == "off":
        return None
    if mode == "auto" and getattr(args, "poses_from_ground_truth", False):
        return None  # the ground truth stands in for the odometry: two world → head sources would fight
    if mode == "auto" and not trajectory and not _log_wants_vo(getattr(args, "log", [])):
        return None
    config = VoConfig(use_imu=not getattr(args, "vo_no_imu", False),
                      fallback_translation=getattr(args, "vo_fallback", "inertial"))
    return OdometryStage(config, trajectory_path=trajectory)


def live_stage(rig: Any) -> tuple[OdometryStage, tuple[type, ...]] | None:
    """The daemon's VO: on when the rig has a stereo camera."""
    devices = getattr(rig, "devices", ())
    if not any(getattr(d, "kind", "").startswith("stereo") and getattr(d, "enabled", True) for d in devices):
        return None
    return OdometryStage(), INPUT_TYPES
