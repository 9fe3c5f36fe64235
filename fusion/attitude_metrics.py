"""Scoring an orientation estimate against ground truth whose frames differ from the IMU's.

Ground-truth systems (Vicon bodies, vicon2gt) attach their own body frame to the vehicle, a few degrees
off the IMU axes, and their world z is not exactly along gravity. Comparing naively mixes those constant
offsets into the error. :func:`score_attitude` therefore fits, by least squares over the whole log,

* ``X``: one constant rotation from the IMU frame into the ground truth's body frame, and
* ``u``: the ground truth's up direction (a unit vector in its world frame),

and reports:

* **tilt error**: the angle between the estimate's up (world +z in the IMU frame) and the ground truth's
  up ``u`` carried into the IMU frame through ``X``;
* **relative rotation over windows** (frame-free): for every window of ``window_s``, the difference
  between the rotation angles of the estimate's and the ground truth's relative rotations (angles do not
  depend on either frame); plus the stricter full relative-rotation error ``|log(ΔR_est⁻¹ X⁻¹ΔR_gt X)|``;
* **yaw drift**: the heading of the estimate's world relative to the aligned ground truth's world, from
  the start to the end of the log (and its largest excursion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class AttitudeScore:
    tilt_deg_median: float
    tilt_deg_p95: float
    tilt_deg_max: float
    relative_angle_deg_median: float
    relative_angle_deg_p95: float
    relative_rotation_deg_median: float
    relative_rotation_deg_p95: float
    yaw_drift_deg: float
    yaw_excursion_deg: float
    naive_tilt_deg_median: float
    imu_to_body_deg: float
    gt_up_tilt_deg: float
    window_s: float
    samples: int

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def _unit(theta: float, phi: float) -> np.ndarray:
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))


def score_attitude(stamps_ns: np.ndarray, estimate: Rotation, truth: Rotation, window_s: float = 1.0
                   ) -> AttitudeScore:
    """Score ``estimate`` (IMU → world) against ``truth`` (GT body → GT world) sampled at the same
    ``stamps_ns`` (evenly or not)."""
    t = np.asarray(stamps_ns, dtype=np.int64)
    if len(t) != len(estimate) or len(t) != len(truth) or len(t) < 3:
        raise ValueError("stamps, estimate and truth must have the same length (>= 3)")
    # window pairs: each sample with the first sample at least window_s later
    later = np.searchsorted(t, t + int(window_s * 1e9), side="left")
    pairs = later < len(t)
    i0, i1 = np.flatnonzero(pairs), later[pairs]
    d_est = estimate[i0].inv() * estimate[i1]
    d_gt = truth[i0].inv() * truth[i1]

    # X from the rotation axes (hand-eye, AX = XB), then X and u refined on the tilt residuals
    x_inv, _ = Rotation.align_vectors(d_est.as_rotvec(), d_gt.as_rotvec())
    x0 = x_inv.inv()
    up_est = estimate.inv().apply([0.0, 0.0, 1.0])

    def residuals(p: np.ndarray) -> np.ndarray:
        x = Rotation.from_rotvec(p[:3])
        return np.cross(up_est, (truth * x).inv().apply(_unit(p[3], p[4]))).ravel()

    sol = least_squares(residuals, np.r_[x0.as_rotvec(), 0.0, 0.0])
    x = Rotation.from_rotvec(sol.x[:3])
    u = _unit(sol.x[3], sol.x[4])
    up_gt = (truth * x).inv().apply(u)
    tilt = _angle_between(up_est, up_gt)
    naive = _angle_between(up_est, truth.inv().apply([0.0, 0.0, 1.0]))

    rel_angle = np.abs(np.degrees(d_est.magnitude()) - np.degrees(d_gt.magnitude()))
    rel_full = np.degrees((d_est.inv() * (x.inv() * d_gt * x)).magnitude())

    # heading of the estimate's world seen from the GT world, about the fitted up direction
    world_offset = estimate * x.inv() * truth.inv()
    heading_axis = np.array([1.0, 0.0, 0.0]) - u[0] * u
    heading_axis /= np.linalg.norm(heading_axis)
    moved = world_offset.apply(np.tile(heading_axis, (len(t), 1)))
    side = np.cross(u, heading_axis)
    yaw = np.degrees(np.unwrap(np.arctan2(moved @ side, moved @ heading_axis)))
    yaw -= yaw[0]
    return AttitudeScore(
        tilt_deg_median=float(np.median(tilt)), tilt_deg_p95=float(np.percentile(tilt, 95)),
        tilt_deg_max=float(np.max(tilt)),
        relative_angle_deg_median=float(np.median(rel_angle)),
        relative_angle_deg_p95=float(np.percentile(rel_angle, 95)),
        relative_rotation_deg_median=float(np.median(rel_full)),
        relative_rotation_deg_p95=float(np.percentile(rel_full, 95)),
        yaw_drift_deg=float(yaw[-1]), yaw_excursion_deg=float(np.max(np.abs(yaw))),
        naive_tilt_deg_median=float(np.median(naive)),
        imu_to_body_deg=float(np.degrees(x.magnitude())),
        gt_up_tilt_deg=float(np.degrees(abs(sol.x[3]))),
        window_s=window_s, samples=len(t),
    )
