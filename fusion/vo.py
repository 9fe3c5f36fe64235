"""IMU-seeded stereo visual odometry (the 2009 paper's method, section IV-A, with a careful front end).

Per stereo frame:

1. **Rectify** the pair (the stereo module's maps).
2. **Track** features on the rectified left image with pyramidal KLT (``cv2.calcOpticalFlowPyrLK``). The
   rotation since the last frame — the IMU's when it is available — predicts where every feature moves
   through the infinite homography ``K R K⁻¹``, so a fast head turn still starts KLT next to the answer.
   A forward-backward check drops tracks that do not come back to where they started.
3. **Depth** of each tracked feature from sparse stereo along the epipolar row (sub-pixel, left-right
   checked), with its 3×3 covariance.
4. **Motion** between the current frame and the last *keyframe* (not just the previous frame, so the
   error does not accumulate while the head is still): Least-Median-of-Squares over Walker's
   dual-quaternion closed form on minimal 3-point samples, plus 1-point translation samples under the
   IMU rotation; residuals are Mahalanobis distances under the stereo covariances, the robust scale uses
   the χ₃ constant; inlier refit; then refinement on the stereo reprojection error with the IMU
   rotation as a prior.
5. **Keyframes** when too few keyframe features survive, or the view has moved far from the keyframe;
   features are re-detected then, spread over a grid of buckets.

A frame whose motion cannot be solved (too few tracks or inliers, an implausible jump) takes the IMU
rotation with zero translation, is flagged ``imu_fallback`` with an inflated covariance and starts a new
keyframe — never a silently wrong pose.

Frames: poses are ``T_world_head``; the camera is placed on the head by ``t_head_camera`` (the left
camera's optical frame), the IMU by ``t_head_imu``. Internally motion is solved in the rectified left
camera frame.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from headrig.fusion import rigid
from headrig.fusion.transforms import RigidTransform
from headrig.messages import ImuSample

__all__ = [
    "GyroIntegrator",
    "StereoFrontEnd",
    "StereoOdometry",
    "VoConfig",
    "VoFrame",
    "gravity_attitude",
]

GRAVITY_MPS2 = 9.80665

STATUS_OK = "ok"
STATUS_INIT = "init"
STATUS_IMU_FALLBACK = "imu_fallback"
#: no IMU and vision failed: the pose is held (zero motion) and flagged
STATUS_HOLD = "hold_fallback"


class StereoGeometry(Protocol):
    focal_px: float
    cx_px: float
    cy_px: float
    baseline_m: float


class SparseMatch(Protocol):
    disparity_px: np.ndarray
    valid: np.ndarray
    points_m: np.ndarray
    covariance_m2: np.ndarray


class StereoFrontEnd(Protocol):
    """What VO needs from the stereo module (``headrig.fusion.stereo.SparseStereo`` provides it)."""

    geometry: Any

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def match(self, left_rect: np.ndarray, right_rect: np.ndarray, points_xy: np.ndarray) -> Any: ...


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class VoConfig:
    """Tuning of :class:`StereoOdometry`. Pixel sizes are for VGA and scale with the image width."""

    use_imu: bool = True
    max_features: int = 300
    grid_cols: int = 8
    grid_rows: int = 6
    min_feature_distance_px: float = 10.0
    #: a corner must reach this fraction of the strongest in its grid cell …
    detector_quality: float = 0.05
    #: … and this multiple of the image's median corner response (the noise floor of blank surfaces)
    detector_noise_factor: float = 2.0
    #: … and have λ_small / λ_large of the structure tensor at least this (not a point on an edge)
    detector_min_isotropy: float = 0.1
    klt_window_px: int = 21
    klt_levels: int = 3
    klt_iterations: int = 20
    fb_max_error_px: float = 0.7
    #: pixel noise of tracked / matched positions (reprojection residuals are divided by it)
    pixel_sigma_px: float = 0.5
    #: per-coordinate noise of stereo observations (u_left, v, u_right) for the depth fusion
    stereo_sigma_px: float = 0.3
    min_inliers: int = 12
    #: new keyframe when fewer than this fraction of the keyframe's 3-D features are still tracked
    keyframe_min_tracked_fraction: float = 0.5
    keyframe_min_features: int = 30
    #: … or the camera moved more than this fraction of the median scene depth, or turned this much
    keyframe_max_translation_fraction: float = 0.12
    keyframe_max_rotation_deg: float = 12.0
    refine: bool = True
    #: refine on the Mahalanobis reprojection error (the keyframe points' own uncertainty included)
    refine_with_point_covariance: bool = True
    #: fuse each keyframe point with its later stereo observations (and carry it across keyframes)
    fuse_depth: bool = True
    #: IMU rotation prior: σ = imu_rotation_sigma_deg + imu_gyro_bias_dps · Δt since the keyframe
    imu_rotation_sigma_deg: float = 0.02
    imu_gyro_bias_dps: float = 0.1
    #: measure the gyro's bias against vision over keyframe intervals and subtract it
    estimate_gyro_bias: bool = True
    gyro_bias_time_constant_s: float = 10.0
    max_gyro_bias_dps: float = 5.0
    #: a solved motion further than this from the IMU rotation is rejected (fallback)
    imu_max_disagreement_deg: float = 5.0
    max_speed_mps: float = 4.0
    #: a frame vision cannot solve keeps the IMU rotation and takes "zero" translation, or "inertial"
    #: dead reckoning (velocity from the last solved poses + accelerometer) for up to inertial_max_s
    fallback_translation: str = "inertial"
    inertial_max_s: float = 1.5
    inertial_velocity_window_s: float = 1.0
    #: a solution whose frame-to-frame step differs from the previous step by more than
    #: max_accel · dt² + step_tolerance is rejected
    max_accel_mps2: float = 20.0
    step_tolerance_m: float = 0.03
    #: inflation of the position covariance per fallback frame: (max_speed · dt)²
    lmeds_outlier_fraction: float = 0.5
    lmeds_confidence: float = 0.999
    seed: int = 0

    def scaled(self, width: int) -> VoConfig:
        """Pixel parameters for an image ``width`` px wide (they are given for 640 px). The KLT window
        shrinks less than the image: on noisy, weakly textured images a small window loses tracks."""
        s = width / 640.0
        window = max(15, round(self.klt_window_px * math.sqrt(s)) | 1)
        return _replace(self, klt_window_px=window,
                        min_feature_distance_px=max(4.0, self.min_feature_distance_px * s))


def _replace(cfg: VoConfig, **changes: Any) -> VoConfig:
    import dataclasses

    return dataclasses.replace(cfg, **changes)


# --------------------------------------------------------------------------- IMU helpers


def gravity_attitude(accel_mps2: np.ndarray, yaw_rad: float = 0.0) -> Rotation:
    """``R_world_imu`` with roll and pitch from a (mean) accelerometer reading at rest, yaw given.

    At rest the accelerometer measures the reaction to gravity, +g along the world's up axis.
    """
    a = np.asarray(accel_mps2, dtype=float).reshape(3)
    norm = np.linalg.norm(a)
    if norm < 1e-6:
        raise ValueError("accelerometer reading is zero: cannot tell which way is up")
    up_imu = a / norm
    # rotation taking the IMU's measured up to the world's +z (smallest rotation), then the yaw
    tilt, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [up_imu])
    return Rotation.from_euler("z", yaw_rad) * tilt


class GyroIntegrator:
    """Orientation change of the IMU between two instants from buffered gyro samples.

    The rate is interpolated linearly between samples (and held beyond the newest); a constant bias can
    be subtracted. Samples older than ``history_ns`` behind the newest are dropped.
    """

    def __init__(self, history_ns: int = 5_000_000_000, bias_radps: Iterable[float] = (0.0, 0.0, 0.0)) -> None:
        self.history_ns = history_ns
        self.bias_radps = np.asarray(list(bias_radps), dtype=float)
        self._stamps: list[int] = []
        self._rates: list[np.ndarray] = []
        self._accels: list[np.ndarray] = []

    def add(self, sample: ImuSample) -> None:
        if self._stamps and sample.stamp_ns <= self._stamps[-1]:
            return  # duplicate or out of order: the rate model needs increasing stamps
        self._stamps.append(sample.stamp_ns)
        self._rates.append(np.asarray(sample.gyro_radps, dtype=float))
        self._accels.append(np.asarray(sample.accel_mps2, dtype=float))
        cutoff = sample.stamp_ns - self.history_ns
        drop = 0
        while drop < len(self._stamps) - 2 and self._stamps[drop + 1] < cutoff:
            drop += 1
        if drop:
            del self._stamps[:drop], self._rates[:drop], self._accels[:drop]

    @property
    def latest_ns(self) -> int | None:
        return self._stamps[-1] if self._stamps else None

    def covers(self, t0_ns: int, t1_ns: int) -> bool:
        return bool(self._stamps) and self._stamps[0] <= t0_ns and self._stamps[-1] >= t1_ns - 20_000_000

    def mean_accel(self, until_ns: int, window_ns: int = 500_000_000) -> np.ndarray | None:
        sel = [a for s, a in zip(self._stamps, self._accels) if until_ns - window_ns <= s <= until_ns]
        return np.mean(sel, axis=0) if sel else None

    def preintegrate(self, t0_ns: int, t1_ns: int) -> tuple[Rotation, np.ndarray, np.ndarray] | None:
        """IMU preintegration over [t0, t1] in the IMU frame at t0: (ΔR, Δv, Δp) with
        ``v1 = v0 + g Δt + R0 Δv`` and ``p1 = p0 + v0 Δt + ½ g Δt² + R0 Δp`` in any world frame (R0 the
        IMU's orientation at t0, g gravity). Specific force held per sample, the bias-corrected rate
        interpolated as in :meth:`rotation`. None if the samples do not cover the interval."""
        if t1_ns < t0_ns or not self._stamps or self._stamps[0] > t0_ns or self._stamps[-1] < t1_ns - 20_000_000:
            return None
        stamps = np.asarray(self._stamps, dtype=np.int64)
        rates = np.asarray(self._rates) - self.bias_radps
        accels = np.asarray(self._accels)
        inside = stamps[(stamps > t0_ns) & (stamps < t1_ns)]
        knots = np.concatenate([[t0_ns], inside, [t1_ns]])
        rel = (stamps - stamps[0]).astype(np.float64)
        kt = (knots - stamps[0]).astype(np.float64)
        knot_rates = np.column_stack([np.interp(kt, rel, rates[:, k]) for k in range(3)])
        idx = np.clip(np.searchsorted(stamps, knots[:-1], side="right") - 1, 0, len(stamps) - 1)
        dt = np.diff(knots) * 1e-9
        rot = Rotation.identity()
        dv = np.zeros(3)
        dp = np.zeros(3)
        for k in range(len(dt)):
            f_k = rot.apply(accels[idx[k]])
            dp = dp + dv * dt[k] + 0.5 * f_k * dt[k] ** 2
            dv = dv + f_k * dt[k]
            rot = rot * Rotation.from_rotvec(0.5 * (knot_rates[k] + knot_rates[k + 1]) * dt[k])
        return rot, dv, dp

    def rotation(self, t0_ns: int, t1_ns: int) -> Rotation | None:
        """``R_imu(t0)_imu(t1)``: the orientation at t1 in the frame at t0; None if not covered."""
        if t1_ns == t0_ns:
            return Rotation.identity()
        if not self._stamps or t1_ns < t0_ns or self._stamps[0] > t0_ns:
            return None
        stamps = np.asarray(self._stamps, dtype=np.int64)
        rates = np.asarray(self._rates) - self.bias_radps
        if stamps[-1] < t1_ns - 20_000_000:  # allow the newest sample to be one period early
            return None
        # integration knots: t0, the sample stamps inside (t0, t1), t1; the rate is linear between
        # samples (held after the newest), each piece integrated with its mean rate (the midpoint rule)
        inside = stamps[(stamps > t0_ns) & (stamps < t1_ns)]
        knots = np.concatenate([[t0_ns], inside, [t1_ns]])
        rel = (stamps - stamps[0]).astype(np.float64)
        knot_rates = np.column_stack([np.interp((knots - stamps[0]).astype(np.float64), rel, rates[:, k])
                                      for k in range(3)])
        dt = np.diff(knots) * 1e-9
        mean_rates = 0.5 * (knot_rates[1:] + knot_rates[:-1])
        increments = Rotation.from_rotvec(mean_rates * dt[:, None])
        out = Rotation.identity()
        for inc in increments:
            out = out * inc
        return out


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class VoFrame:
    """What :meth:`StereoOdometry.process` reports for one stereo frame."""

    stamp_ns: int
    pose_world_head: RigidTransform
    status: str
    #: 6×6 covariance of the world pose, ROS order (x, y, z, rot x, rot y, rot z), m² / rad²
    covariance: np.ndarray
    tracked: int
    inliers: int
    keyframe: bool
    #: stereo points of this frame (rectified-left inliers), in the head frame, for mapping
    points_head_m: np.ndarray = field(repr=False)
    #: CPU time of each stage in this thread (ms): rectify, klt, stereo, motion, keyframe
    stage_ms: dict[str, float] = field(default_factory=dict)
    linear_velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular_velocity_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: why vision failed, for a fallback frame
    reason: str = ""


@dataclass
class _Keyframe:
    stamp_ns: int
    pose_world_rect: RigidTransform
    covariance: np.ndarray
    median_depth_m: float
    n_points: int


# --------------------------------------------------------------------------- the estimator


class StereoOdometry:
    """Frame-to-keyframe stereo VO on rectified pairs, seeded and backed up by the IMU.

    ``stereo`` rectifies and matches (``headrig.fusion.stereo.SparseStereo``); ``t_head_camera`` places
    the left camera's optical frame on the head, ``t_head_imu`` the IMU. ``rect_rotation`` is the
    rectification rotation R1 (rectified-left ← camera_left); identity when the pair is already rectified.
    """

    def __init__(self, stereo: StereoFrontEnd, *, t_head_camera: RigidTransform,
                 t_head_imu: RigidTransform | None = None, rect_rotation: np.ndarray | None = None,
                 config: VoConfig | None = None, initial_pose_world_head: RigidTransform | None = None) -> None:
        self.stereo = stereo
        self.base_config = config or VoConfig()
        self.config = self.base_config
        geo = stereo.geometry
        self.camera = rigid.StereoCamera(float(geo.focal_px), float(geo.cx_px), float(geo.cy_px),
                                         float(geo.baseline_m))
        self.k_rect = np.array([[self.camera.focal_px, 0, self.camera.cx_px],
                                [0, self.camera.focal_px, self.camera.cy_px], [0, 0, 1.0]])
        r1 = np.eye(3) if rect_rotation is None else np.asarray(rect_rotation, dtype=float)
        # rectified-left frame on the head: p_head = T_head_cam p_cam, p_cam = R1ᵀ p_rect
        self.t_head_rect = t_head_camera @ RigidTransform(r1.T, np.zeros(3))
        self.t_rect_head = self.t_head_rect.inverse()
        self.t_head_imu = t_head_imu or RigidTransform.identity()
        self.initial_pose = initial_pose_world_head
        self.rng = np.random.default_rng(self.base_config.seed)
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        self._prev_stamp: int | None = None
        # the previous rectified left image (the Python binding of calcOpticalFlowPyrLK cannot take
        # prebuilt pyramids, so each call builds its own)
        self._prev_image: np.ndarray | None = None
        self._pts = np.zeros((0, 2), np.float32)
        self._kf_points = np.zeros((0, 3))
        self._kf_cov = np.zeros((0, 3, 3))
        self._kf: _Keyframe | None = None
        self._pose_world_rect: RigidTransform | None = None
        self._cov = np.zeros((6, 6))
        self._rot_since_kf_rect = np.eye(3)  # prior: R_kf_cur in the rectified frame
        self._imu_since_kf = True  # every frame since the keyframe had an IMU rotation
        self._last_motion_rect = RigidTransform.identity()  # T_prev_cur (for the no-IMU prediction)
        self._imu_rot_since_kf = np.eye(3)  # the (bias-corrected) gyro's R_kf_cur
        self._last_ok = False
        self._history: deque[tuple[int, RigidTransform]] = deque()  # solved poses (world ← rect)
        self._outage_start_ns: int | None = None
        self._velocity_imu_world = np.zeros(3)
        self._gravity_world = np.array([0.0, 0.0, -GRAVITY_MPS2])
        self._bias_rect = np.zeros(3)  # gyro bias measured by vision, rad/s in the rectified frame
        self._bias_weight_s = 0.0
        self.frames = 0
        self.fallbacks = 0
        self.last_failure = ""

    @property
    def pose_world_head(self) -> RigidTransform | None:
        if self._pose_world_rect is None:
            return None
        return self._pose_world_rect @ self.t_rect_head

    def _imu_to_rect(self, r_imu: Rotation) -> np.ndarray:
        """An IMU-frame orientation change as the same change of the rectified camera frame."""
        r_rect_imu = self.t_rect_head.rotation @ self.t_head_imu.rotation
        return r_rect_imu @ r_imu.as_matrix() @ r_rect_imu.T

    # ------------------------------------------------------------------ main entry

    def process(self, stamp_ns: int, left: np.ndarray, right: np.ndarray, *,
                imu_rotation: Rotation | None = None,
                attitude_world_imu: Rotation | None = None,
                inertial: GyroIntegrator | None = None) -> VoFrame:
        """One stereo frame. ``imu_rotation`` = ``R_imu(prev)_imu(now)`` since the previous frame (from
        :class:`GyroIntegrator`), ``attitude_world_imu`` the IMU attitude (used at the first frame);
        ``inertial`` (the integrator itself) lets a frame vision cannot solve be bridged by inertial
        dead reckoning instead of zero translation (see ``VoConfig.fallback_translation``)."""
        cfg = self.config
        stages: dict[str, float] = {}
        t = time.thread_time()
        left_r, right_r = self.stereo.rectify(left, right)
        if left_r.ndim == 3:
            left_r = cv2.cvtColor(left_r, cv2.COLOR_RGB2GRAY)
            right_r = cv2.cvtColor(right_r, cv2.COLOR_RGB2GRAY)
        stages["rectify"] = _lap(t)
        if self._pose_world_rect is None:
            return self._first_frame(stamp_ns, left_r, right_r, attitude_world_imu, stages)
        if not cfg.use_imu:
            imu_rotation = None
        dt_s = max((stamp_ns - (self._prev_stamp or stamp_ns)) * 1e-9, 1e-3)
        if imu_rotation is not None:
            # the gyro's integrated rotation, less the bias the VO has measured (rectified frame)
            r_prev_cur = self._imu_to_rect(imu_rotation) @ Rotation.from_rotvec(-self._bias_rect * dt_s).as_matrix()
            self._imu_rot_since_kf = self._imu_rot_since_kf @ r_prev_cur
        else:
            r_prev_cur = self._last_motion_rect.rotation if cfg.use_imu else np.eye(3)
            self._imu_since_kf = False
        # ---- track
        t = time.thread_time()
        pts_cur, alive = self._track(left_r, r_prev_cur, self._predict(r_prev_cur))
        stages["klt"] = _lap(t)
        self._pts = pts_cur[alive]
        self._kf_points = self._kf_points[alive]
        self._kf_cov = self._kf_cov[alive]
        self._prev_image = left_r
        self._rot_since_kf_rect = self._rot_since_kf_rect @ r_prev_cur
        # ---- stereo at the tracked features
        t = time.thread_time()
        match = self.stereo.match(left_r, right_r, self._pts) if len(self._pts) else None
        stages["stereo"] = _lap(t)
        # ---- motion keyframe → now
        t = time.thread_time()
        solved = self._solve(match, dt_s, imu_rotation is not None, stamp_ns)
        stages["motion"] = _lap(t)
        assert self._kf is not None
        if solved is not None and self._last_ok:
            # the head cannot change its velocity faster than max_accel: a frame whose implied step
            # differs from the last one by more is a wrong solution, however many inliers it has
            step = (self._pose_world_rect.inverse() @ self._kf.pose_world_rect @ solved[0]).translation
            jerk = float(np.linalg.norm(step - self._last_motion_rect.translation))
            allowed = cfg.max_accel_mps2 * dt_s * dt_s + cfg.step_tolerance_m
            if jerk > allowed:
                solved = self._fail(f"step changed by {jerk:.3f} m in one frame (allowed {allowed:.3f} m)")
        status = STATUS_OK
        if solved is None:
            status = STATUS_IMU_FALLBACK if imu_rotation is not None else STATUS_HOLD
            self.fallbacks += 1
            # rotation from the IMU (or none) and zero translation *of the head* since the previous frame
            # (the camera, ahead of the head's origin, swings along the lever arm)
            r_head = self.t_head_rect.rotation @ r_prev_cur @ self.t_rect_head.rotation
            head_motion = RigidTransform(r_head if imu_rotation is not None else np.eye(3), np.zeros(3))
            pose = self._pose_world_rect @ self.t_rect_head @ head_motion @ self.t_head_rect
            bridged = None
            if imu_rotation is not None and inertial is not None and cfg.fallback_translation == "inertial":
                bridged = self._inertial_step(inertial, stamp_ns, pose)
            if bridged is not None:
                pose = bridged
                self.last_failure += "; translation from inertial dead reckoning"
            cov = self._cov.copy()
            cov[:3, :3] += np.eye(3) * (cfg.max_speed_mps * dt_s) ** 2
            cov[3:, 3:] += np.eye(3) * math.radians(cfg.imu_rotation_sigma_deg * 10) ** 2
            inliers = 0
            inlier_mask = np.zeros(len(self._pts), bool)
        else:
            t_kf_cur, rel_cov, inlier_mask = solved
            if cfg.fuse_depth:
                self._fuse_points(t_kf_cur, rel_cov, match, inlier_mask)
            pose = self._kf.pose_world_rect @ t_kf_cur
            cov = self._kf.covariance + _rotate_cov(rel_cov, self._kf.pose_world_rect.rotation)
            inliers = int(inlier_mask.sum())
            self._rot_since_kf_rect = t_kf_cur.rotation
        motion_prev_cur = self._pose_world_rect.inverse() @ pose
        self._last_motion_rect = motion_prev_cur
        self._last_ok = status == STATUS_OK
        if self._last_ok:
            self._outage_start_ns = None
            self._history.append((stamp_ns, pose))
            while self._history and stamp_ns - self._history[0][0] > 2_000_000_000:
                self._history.popleft()
        self._pose_world_rect = pose
        self._cov = cov
        # ---- keyframe decision
        t = time.thread_time()
        make_kf = status != STATUS_OK or self._needs_keyframe(pose, match)
        points_head = self._frame_points(match, inlier_mask)
        if make_kf and solved is not None and self._imu_since_kf and cfg.estimate_gyro_bias:
            self._update_gyro_bias(solved[0].rotation, (stamp_ns - self._kf.stamp_ns) * 1e-9, inliers)
        if make_kf:
            carried = (solved[0], solved[1]) if solved is not None and cfg.fuse_depth else None
            self._new_keyframe(stamp_ns, left_r, right_r, match, carried)
        stages["keyframe"] = _lap(t)
        self._prev_stamp = stamp_ns
        self.frames += 1
        t_world_head = pose @ self.t_rect_head
        lin_vel = self.t_head_rect.rotation @ motion_prev_cur.translation / dt_s
        ang_vel = self.t_head_rect.rotation @ Rotation.from_matrix(motion_prev_cur.rotation).as_rotvec() / dt_s
        return VoFrame(stamp_ns, t_world_head, status, self._head_cov(cov), len(self._pts), inliers, make_kf,
                       points_head, stages, lin_vel, ang_vel, self.last_failure if status != STATUS_OK else "")

    # ------------------------------------------------------------------ first frame

    def _first_frame(self, stamp_ns: int, left_r: np.ndarray, right_r: np.ndarray,
                     attitude_world_imu: Rotation | None, stages: dict[str, float]) -> VoFrame:
        self.config = self.base_config.scaled(left_r.shape[1])
        if self.initial_pose is not None:
            t_world_head = self.initial_pose
        else:
            rot = np.eye(3)
            if attitude_world_imu is not None and self.config.use_imu:
                rot = attitude_world_imu.as_matrix() @ self.t_head_imu.inverse().rotation
            t_world_head = RigidTransform(rot, np.zeros(3))
        self._pose_world_rect = t_world_head @ self.t_head_rect
        self._cov = np.zeros((6, 6))
        self._prev_image = left_r
        t = time.thread_time()
        self._new_keyframe(stamp_ns, left_r, right_r, None)
        stages["keyframe"] = _lap(t)
        self._prev_stamp = stamp_ns
        self.frames += 1
        return VoFrame(stamp_ns, t_world_head, STATUS_INIT, self._head_cov(self._cov), len(self._pts),
                       0, True, np.zeros((0, 3)), stages)

    # ------------------------------------------------------------------ tracking

    def _predict(self, r_prev_cur: np.ndarray) -> np.ndarray:
        """Where each feature should appear now: its keyframe 3-D point moved by the predicted motion (the
        IMU's rotation, the last frame's translation) and projected; features without a 3-D point (or
        behind the camera) use the infinite homography ``K R_cur_prev K⁻¹``, which is exact for distant
        points and needs no depth."""
        pts = self._pts.astype(np.float64)
        h = self.k_rect @ r_prev_cur.T @ np.linalg.inv(self.k_rect)
        guess = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), h).reshape(-1, 2) if len(pts) else pts
        kf = self._kf
        if kf is None or self._pose_world_rect is None or len(pts) == 0:
            return guess.astype(np.float32)
        t_prev_kf = self._pose_world_rect.inverse() @ kf.pose_world_rect
        predicted_motion = RigidTransform(r_prev_cur, self._last_motion_rect.translation)  # T_prev_cur
        t_cur_kf = predicted_motion.inverse() @ t_prev_kf
        p_cur = t_cur_kf.apply(self._kf_points)
        ok = np.isfinite(p_cur[:, 2]) & (p_cur[:, 2] > 0.1)
        if np.any(ok):
            proj = self.camera.project(p_cur[ok])
            guess[ok] = proj[:, :2]
        return guess.astype(np.float32)

    def _track(self, image: np.ndarray, r_prev_cur: np.ndarray,
               guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        pts = self._pts
        if len(pts) == 0 or self._prev_image is None:
            return pts, np.zeros(len(pts), bool)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, cfg.klt_iterations, 0.01)
        win = (cfg.klt_window_px, cfg.klt_window_px)
        p0 = pts.reshape(-1, 1, 2).astype(np.float32)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev_image, image, p0, guess.reshape(-1, 1, 2).copy(),
                                              winSize=win, maxLevel=cfg.klt_levels, criteria=crit,
                                              flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(image, self._prev_image, p1, p0.copy(), winSize=win,
                                               maxLevel=cfg.klt_levels, criteria=crit,
                                               flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        p1 = p1.reshape(-1, 2)
        fb = np.linalg.norm(p0b.reshape(-1, 2) - pts, axis=1)
        height, width = image.shape[:2]
        margin = 2.0
        inside = ((p1[:, 0] >= margin) & (p1[:, 0] < width - margin) & (p1[:, 1] >= margin)
                  & (p1[:, 1] < height - margin))
        alive = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < cfg.fb_max_error_px) & inside
        return p1, alive

    def _detect(self, image: np.ndarray, existing: np.ndarray) -> np.ndarray:
        """New corners spread over a grid: at most ``max_features / cells`` per cell, counting the
        features already tracked there, none closer than the minimum distance to an existing one."""
        cfg = self.config
        height, width = image.shape[:2]
        cells = cfg.grid_cols * cfg.grid_rows
        per_cell = max(1, math.ceil(cfg.max_features / cells))
        mask = np.full((height, width), 255, np.uint8)
        radius = max(1, round(cfg.min_feature_distance_px))
        for x, y in existing:
            cv2.circle(mask, (round(x), round(y)), radius, 0, -1)
        border = cfg.klt_window_px // 2 + 2
        mask[:border] = 0
        mask[-border:] = 0
        mask[:, :border] = 0
        mask[:, -border:] = 0
        # a low global threshold, then a per-cell one: a poster's strong corners must not suppress the
        # weaker but real texture elsewhere; the noise floor (a multiple of the median corner response,
        # i.e. of featureless image) keeps sensor noise from being "detected" on blank walls
        corners = cv2.goodFeaturesToTrack(image, maxCorners=cfg.max_features * 8, qualityLevel=1e-4,
                                          minDistance=cfg.min_feature_distance_px, mask=mask, blockSize=5)
        if corners is None:
            return np.zeros((0, 2), np.float32)
        corners = corners.reshape(-1, 2)
        eig = cv2.cornerEigenValsAndVecs(image, blockSize=5, ksize=3)
        lam = np.sort(np.abs(eig[..., :2]), axis=-1)  # (λ_small, λ_large) of the structure tensor
        response_map = lam[..., 0]
        rows, cols = corners[:, 1].round().astype(int), corners[:, 0].round().astype(int)
        response = response_map[rows, cols]
        # a point on a straight edge (λ_small ≪ λ_large) slides along it in KLT and, on a horizontal edge,
        # has no defined disparity: only corners with structure in both directions are kept
        isotropy = lam[rows, cols, 0] / np.maximum(lam[rows, cols, 1], 1e-12)
        floor = cfg.detector_noise_factor * float(np.median(response_map))
        cell_w, cell_h = width / cfg.grid_cols, height / cfg.grid_rows

        def cell_of(p: np.ndarray) -> np.ndarray:
            cx = np.clip((p[:, 0] / cell_w).astype(int), 0, cfg.grid_cols - 1)
            cy = np.clip((p[:, 1] / cell_h).astype(int), 0, cfg.grid_rows - 1)
            return cy * cfg.grid_cols + cx

        cell = cell_of(corners)
        cell_max = np.zeros(cells)
        np.maximum.at(cell_max, cell, response)
        strong = ((response >= floor) & (response >= cfg.detector_quality * cell_max[cell])
                  & (isotropy >= cfg.detector_min_isotropy) & self._has_stereo_texture(image, corners))
        corners, cell = corners[strong], cell[strong]
        quota = np.full(cells, per_cell)
        if len(existing):
            quota -= np.bincount(cell_of(existing), minlength=cells)
        # corners come strongest first: rank within each cell, keep the first `quota` of each
        order = np.argsort(cell, kind="stable")
        sorted_cells = cell[order]
        first = np.searchsorted(sorted_cells, sorted_cells, side="left")
        rank = np.empty(len(cell), int)
        rank[order] = np.arange(len(cell)) - first
        keep = rank < quota[cell]
        return corners[keep].astype(np.float32)

    def _has_stereo_texture(self, image: np.ndarray, corners: np.ndarray) -> np.ndarray:
        """Corners whose patch has the contrast the stereo matcher needs (no use tracking a feature that
        will never get a depth): the matcher's ``patch_px`` and ``min_texture`` when it has them."""
        matcher = getattr(self.stereo, "matcher", None)
        patch = int(getattr(matcher, "patch_px", 11))
        min_texture = float(getattr(matcher, "min_texture", 0.0))
        if min_texture <= 0 or len(corners) == 0:
            return np.ones(len(corners), bool)
        img = image.astype(np.float32)
        mean = cv2.boxFilter(img, -1, (patch, patch))
        mean_sq = cv2.boxFilter(img * img, -1, (patch, patch))
        std = np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))
        rows, cols = corners[:, 1].round().astype(int), corners[:, 0].round().astype(int)
        return std[rows, cols] >= 1.25 * min_texture

    # ------------------------------------------------------------------ keyframes

    def _needs_keyframe(self, pose_world_rect: RigidTransform, match: Any) -> bool:
        cfg = self.config
        kf = self._kf
        if kf is None:
            return True
        # correspondences the next frame can use: tracked from the keyframe and matched in stereo now
        usable = 0
        if match is not None and len(self._kf_points):
            usable = int(np.count_nonzero(np.asarray(match.valid, bool) & np.isfinite(self._kf_points[:, 2])))
        if usable < max(cfg.keyframe_min_features, cfg.keyframe_min_tracked_fraction * kf.n_points):
            return True
        rel = kf.pose_world_rect.inverse() @ pose_world_rect
        if np.linalg.norm(rel.translation) > cfg.keyframe_max_translation_fraction * kf.median_depth_m:
            return True
        return bool(Rotation.from_matrix(rel.rotation).magnitude() > math.radians(cfg.keyframe_max_rotation_deg))

    def _new_keyframe(self, stamp_ns: int, left_r: np.ndarray, right_r: np.ndarray, match: Any,
                      carried: tuple[RigidTransform, np.ndarray] | None = None) -> None:
        """Top the tracks up with new corners and make this frame the reference for the next ones.

        With ``carried`` = (T_kf_cur, its covariance) the surviving tracks keep their fused 3-D points,
        moved into the new keyframe's frame (their uncertainty grows by the motion's); otherwise they
        take this frame's stereo points."""
        new = self._detect(left_r, self._pts)
        old_n = len(self._pts)
        pts = np.vstack([self._pts, new]).astype(np.float32) if len(new) else self._pts
        points = np.full((len(pts), 3), np.nan)
        cov = np.full((len(pts), 3, 3), np.nan)
        if carried is not None and old_n:
            t_kf_cur, rel_cov = carried
            have = np.isfinite(self._kf_points[:, 2])
            moved, moved_cov = _move_points(t_kf_cur.inverse(), rel_cov, self._kf_points[have], self._kf_cov[have])
            points[:old_n][have] = moved
            cov[:old_n][have] = moved_cov
        elif match is not None and old_n:
            ok = np.asarray(match.valid, bool)
            points[:old_n][ok] = match.points_m[ok]
            cov[:old_n][ok] = match.covariance_m2[ok]
        if match is not None and old_n:
            # a track whose point did not survive (no depth before) takes this frame's stereo point
            fill = np.asarray(match.valid, bool) & ~np.isfinite(points[:old_n, 2])
            points[:old_n][fill] = match.points_m[fill]
            cov[:old_n][fill] = match.covariance_m2[fill]
        if len(new):
            m_new = self.stereo.match(left_r, right_r, new)
            ok = np.asarray(m_new.valid, bool)
            points[old_n:][ok] = m_new.points_m[ok]
            cov[old_n:][ok] = m_new.covariance_m2[ok]
        # features without depth are not worth tracking into the next keyframe interval
        good = np.isfinite(points[:, 2]) & (points[:, 2] > 0)
        self._pts = pts[good]
        self._kf_points = points[good]
        self._kf_cov = cov[good]
        depth = float(np.median(self._kf_points[:, 2])) if len(self._kf_points) else 3.0
        assert self._pose_world_rect is not None
        self._kf = _Keyframe(stamp_ns, self._pose_world_rect, self._cov.copy(), depth, len(self._pts))
        self._rot_since_kf_rect = np.eye(3)
        self._imu_rot_since_kf = np.eye(3)
        self._imu_since_kf = True

    def _imu_pose(self, pose_world_rect: RigidTransform) -> RigidTransform:
        return pose_world_rect @ self.t_rect_head @ self.t_head_imu

    def _inertial_step(self, inertial: GyroIntegrator, stamp_ns: int,
                       rotated: RigidTransform) -> RigidTransform | None:
        """Bridge a vision outage: the IMU's velocity at the outage's start from the last solved second
        (positions + preintegrated IMU, which the head bob cannot fool), then dead reckoning with the
        accelerometer, less the mean specific force of that second (gravity as this IMU measures it). After
        ``inertial_max_s`` the velocity is dropped (an unaided accelerometer diverges quadratically)."""
        cfg = self.config
        prev_ns = self._prev_stamp
        assert prev_ns is not None and self._pose_world_rect is not None
        gravity = self._gravity_world
        if self._outage_start_ns is None:
            self._outage_start_ns = prev_ns
            self._velocity_imu_world = np.zeros(3)
            old = [(t, p) for t, p in self._history if prev_ns - t >= cfg.inertial_velocity_window_s * 1e9]
            if not old:
                return None
            t_j, pose_j = old[-1]
            pre = inertial.preintegrate(t_j, prev_ns)
            if pre is None:
                return None
            _, dv, dp = pre
            span = (prev_ns - t_j) * 1e-9
            imu_j = self._imu_pose(pose_j)
            imu_prev = self._imu_pose(self._pose_world_rect)
            # "gravity" as the accelerometer sees it: the mean specific force over the window (a walking
            # head's mean acceleration is ~0), which absorbs the accelerometer's bias and scale error and
            # any tilt of the VO's world; the velocity then follows from the window's positions
            self._gravity_world = -(imu_j.rotation @ dv) / span
            gravity = self._gravity_world
            v_j = (imu_prev.translation - imu_j.translation - 0.5 * gravity * span**2 - imu_j.rotation @ dp) / span
            self._velocity_imu_world = v_j + gravity * span + imu_j.rotation @ dv
        if (stamp_ns - self._outage_start_ns) * 1e-9 > cfg.inertial_max_s:
            return None  # too long unaided: back to zero translation
        pre = inertial.preintegrate(prev_ns, stamp_ns)
        if pre is None:
            return None
        _, dv, dp = pre
        dt = (stamp_ns - prev_ns) * 1e-9
        imu_prev = self._imu_pose(self._pose_world_rect)
        v0 = self._velocity_imu_world
        p_imu = imu_prev.translation + v0 * dt + 0.5 * gravity * dt**2 + imu_prev.rotation @ dp
        self._velocity_imu_world = v0 + gravity * dt + imu_prev.rotation @ dv
        # keep the IMU-rotated orientation; place the rect frame so the IMU lands at p_imu
        imu_now = self._imu_pose(rotated)
        return RigidTransform(rotated.rotation, rotated.translation + (p_imu - imu_now.translation))

    @property
    def gyro_bias_radps(self) -> np.ndarray:
        """The residual gyro bias vision has measured, in the IMU frame (rad/s; subtracted already)."""
        r_rect_imu = self.t_rect_head.rotation @ self.t_head_imu.rotation
        return r_rect_imu.T @ self._bias_rect

    def _update_gyro_bias(self, r_kf_cur_vision: np.ndarray, interval_s: float, inliers: int) -> None:
        """One keyframe interval's comparison of the gyro with vision: a constant bias b makes the gyro's
        rotation R_gyro ≈ R_true · exp(b Δt), so b ≈ log(R_visionᵀ R_gyro) / Δt. Averaged over
        ``gyro_bias_time_constant_s`` of keyframe intervals (vision's rotation is noisy per interval but
        unbiased; the gyro's bias is the opposite)."""
        cfg = self.config
        if interval_s < 0.1 or inliers < 2 * cfg.min_inliers:
            return
        residual = Rotation.from_matrix(r_kf_cur_vision.T @ self._imu_rot_since_kf).as_rotvec() / interval_s
        if np.linalg.norm(residual) > math.radians(cfg.max_gyro_bias_dps):
            return  # a bad interval (or a real disagreement), not a bias
        self._bias_weight_s = min(self._bias_weight_s + interval_s, cfg.gyro_bias_time_constant_s)
        self._bias_rect = self._bias_rect + (interval_s / self._bias_weight_s) * residual

    # ------------------------------------------------------------------ depth fusion

    def _fuse_points(self, t_kf_cur: RigidTransform, rel_cov: np.ndarray, match: Any,
                     inlier_mask: np.ndarray) -> None:
        """Refine the keyframe's 3-D points with this frame's stereo observations of the inliers.

        Each observation is moved into the keyframe frame by the solved motion (its covariance grows by
        the motion's) and fused with the point by information weighting, if the two agree (χ²₃ at 99 %).
        Depth noise grows as Z², so a far point seen in ten frames is much better than in one.
        """
        idx = np.flatnonzero(inlier_mask & np.asarray(match.valid, bool) & np.isfinite(self._kf_points[:, 2]))
        if len(idx) == 0:
            return
        prior = self._kf_points[idx]
        # the observation's covariance evaluated where the point is believed to be, not at its own noisy
        # depth: σ_Z ∝ Z² at the measured depth would favour the observations that came out too close
        # and shrink the map (and the translation) by a few per cent at small disparities
        at_prior = t_kf_cur.inverse().apply(prior)
        at_prior = np.where(at_prior[:, 2:3] > 0.05, at_prior, np.asarray(match.points_m)[idx])
        obs_cov_cur = self.camera.point_covariances(at_prior, self.config.stereo_sigma_px)
        obs, obs_cov = _move_points(t_kf_cur, rel_cov, np.asarray(match.points_m)[idx], obs_cov_cur)
        prior_cov = self._kf_cov[idx]
        diff = obs - prior
        total = prior_cov + obs_cov
        try:
            d2 = np.einsum("ni,ni->n", diff, np.linalg.solve(total, diff[:, :, None])[:, :, 0])
            info_prior = np.linalg.inv(prior_cov)
            info_obs = np.linalg.inv(obs_cov)
            fused_cov = np.linalg.inv(info_prior + info_obs)
        except np.linalg.LinAlgError:
            return
        agree = d2 <= rigid.CHI_GATE_99[3] ** 2
        fused = np.einsum("nij,nj->ni", fused_cov,
                          np.einsum("nij,nj->ni", info_prior, prior) + np.einsum("nij,nj->ni", info_obs, obs))
        sel = idx[agree]
        self._kf_points[sel] = fused[agree]
        self._kf_cov[sel] = fused_cov[agree]

    # ------------------------------------------------------------------ motion

    def _solve(self, match: Any, dt_s: float, have_imu: bool,
               stamp_ns: int) -> tuple[RigidTransform, np.ndarray, np.ndarray] | None:
        """``T_kf_cur`` (rectified frames), its 6×6 covariance (rectified-kf frame) and the inlier mask."""
        cfg = self.config
        if match is None:
            return self._fail("no features tracked")
        ok = np.asarray(match.valid, bool) & np.isfinite(self._kf_points[:, 2])
        n = int(ok.sum())
        if n < max(cfg.min_inliers, 6):
            return self._fail(f"{n} features with depth in both the keyframe and this frame")
        x = self._kf_points[ok]
        y = np.asarray(match.points_m)[ok]
        # prior R_cur_kf: the accumulated rotation since the keyframe
        r_cur_kf_prior = self._rot_since_kf_rect.T
        cov = np.asarray(match.covariance_m2)[ok] + r_cur_kf_prior @ self._kf_cov[ok] @ r_cur_kf_prior.T
        use_prior = have_imu and self._imu_since_kf
        try:
            fit = rigid.lmeds_rigid(x, y, covariances=cov, rng=self.rng,
                                    outlier_fraction=cfg.lmeds_outlier_fraction, confidence=cfg.lmeds_confidence,
                                    extra_rotation=r_cur_kf_prior if use_prior else None)
        except ValueError as exc:
            return self._fail(str(exc))
        if fit.inlier_count < cfg.min_inliers:
            return self._fail(f"LMedS kept {fit.inlier_count} of {n} correspondences")
        rot, trans = fit.rotation, fit.translation
        obs_all = np.column_stack([self._pts[ok], self._pts[ok][:, 0] - np.asarray(match.disparity_px)[ok]])
        inl = fit.inliers
        rel_cov = None
        kf = self._kf
        assert kf is not None
        elapsed_s = (stamp_ns - kf.stamp_ns) * 1e-9
        prior_sigma = math.radians(cfg.imu_rotation_sigma_deg + cfg.imu_gyro_bias_dps * elapsed_s)
        if cfg.refine:
            rot, trans, rel_cov = rigid.refine_stereo_reprojection(
                rot, trans, x[inl], obs_all[inl], self.camera,
                rotation_prior=r_cur_kf_prior if use_prior else None, prior_sigma_rad=prior_sigma,
                sigma_px=cfg.pixel_sigma_px, return_covariance=True,
                point_covariances=self._kf_cov[ok][inl] if cfg.refine_with_point_covariance else None)
            # re-select inliers on the stereo reprojection residual (u_l, v, u_r: a 3-vector in pixels, so
            # the χ₃ constant and gate), robust scale over all correspondences
            err = np.linalg.norm(self.camera.project(x @ rot.T + trans) - obs_all, axis=1)
            sigma = rigid.LMEDS_SCALE[3] * float(np.sqrt(np.median(err**2)))
            inl = err < rigid.CHI_GATE_99[3] * max(sigma, cfg.pixel_sigma_px)
        # sanity: the motion must be physically plausible and agree with the IMU
        if np.linalg.norm(trans) > cfg.max_speed_mps * max(elapsed_s, dt_s) + 0.05:
            return self._fail(f"implausible jump of {np.linalg.norm(trans):.2f} m in {max(elapsed_s, dt_s):.2f} s")
        if use_prior:
            disagreement = Rotation.from_matrix(rot @ r_cur_kf_prior.T).magnitude()
            if disagreement > math.radians(cfg.imu_max_disagreement_deg):
                return self._fail(f"vision rotation {math.degrees(disagreement):.1f}° away from the IMU's")
        if int(inl.sum()) < cfg.min_inliers:
            return self._fail(f"{int(inl.sum())} of {n} correspondences fit after refinement")
        t_cur_kf = RigidTransform(rot, trans)
        t_kf_cur = t_cur_kf.inverse()
        if rel_cov is None:
            rel_cov = np.diag([1e-4] * 3 + [1e-5] * 3)
        # rel_cov is of the (rotvec, t) perturbation of T_cur_kf; express it for T_kf_cur, (t, rot) order
        cov6 = np.zeros((6, 6))
        r = t_kf_cur.rotation
        cov6[:3, :3] = r @ rel_cov[3:, 3:] @ r.T
        cov6[3:, 3:] = r @ rel_cov[:3, :3] @ r.T
        mask = np.zeros(len(self._pts), bool)
        mask[np.flatnonzero(ok)[inl]] = True
        return t_kf_cur, cov6, mask

    def _fail(self, reason: str) -> Any:
        """Record why vision failed; returns None (the caller's "not solved")."""
        self.last_failure = reason
        return None

    # ------------------------------------------------------------------ outputs

    def _frame_points(self, match: Any, inlier_mask: np.ndarray) -> np.ndarray:
        if match is None or not np.any(inlier_mask):
            return np.zeros((0, 3))
        return self.t_head_rect.apply(np.asarray(match.points_m)[inlier_mask])

    def _head_cov(self, cov_rect_world: np.ndarray) -> np.ndarray:
        """World-frame covariance of the rectified camera pose → of the head pose (rotation is shared;
        the lever arm between camera and head is small and ignored)."""
        return cov_rect_world.copy()


def _move_points(transform: RigidTransform, transform_cov: np.ndarray, points: np.ndarray,
                 covariances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (N×3) and their covariances moved by ``transform`` (``p' = R p + t``), whose own 6×6
    covariance (t, rot order, perturbation of the pose in its parent frame) adds first-order
    uncertainty: Σ' = R Σ Rᵀ + Σ_t + [p']× Σ_θ [p']×ᵀ."""
    moved = transform.apply(points)
    r = transform.rotation
    cov = r @ covariances @ r.T
    sigma_t = transform_cov[:3, :3]
    sigma_r = transform_cov[3:, 3:]
    if np.all(np.isfinite(sigma_t)) and np.all(np.isfinite(sigma_r)):
        lever = moved - transform.translation
        sk = np.zeros((len(points), 3, 3))
        sk[:, 0, 1], sk[:, 0, 2] = -lever[:, 2], lever[:, 1]
        sk[:, 1, 0], sk[:, 1, 2] = lever[:, 2], -lever[:, 0]
        sk[:, 2, 0], sk[:, 2, 1] = -lever[:, 1], lever[:, 0]
        cov = cov + sigma_t + sk @ sigma_r @ np.swapaxes(sk, 1, 2)
    return moved, cov


def _rotate_cov(cov6: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    out = np.zeros((6, 6))
    out[:3, :3] = rotation @ cov6[:3, :3] @ rotation.T
    out[3:, 3:] = rotation @ cov6[3:, 3:] @ rotation.T
    return out


def _lap(t0: float) -> float:
    return (time.thread_time() - t0) * 1e3
