"""The IMU model: the truth integrates back to the trajectory; the noise is what the model says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from headrig.sim.imu import GRAVITY_MPS2, ImuSource, imu_truth
from headrig.sim.rig import Mount, rpy_matrix
from headrig.sim.scene import ImuModel, MagneticSpec
from headrig.sim.trajectory import MotionScript

RATE = 125.0
G = np.array([0.0, 0.0, -GRAVITY_MPS2])


def walking_trajectory(seed: int = 1):
    ms = MotionScript((2000.0, 2000.0), 0.0, 1600.0, np.random.default_rng(seed), head_motion=1.0)
    ms.hold(1.0)
    ms.walk([(3500.0, 2500.0), (3000.0, 4000.0), (1500.0, 3000.0)], gaze_wander_deg=15.0)
    ms.turn(120.0)
    ms.hold(0.5)
    return ms.build()


MOUNT = Mount("imu", rpy_matrix((180.0, 0.0, 90.0)), np.array([-20.0, 15.0, 95.0]))


def integrate(accel, gyro, dt, r0, p0, v0):
    """Strapdown: rotation by the midpoint rate's exponential map, velocity and position by trapezoids."""
    r = r0.copy()
    p = p0.copy()
    v = v0.copy()
    rots, pos = [r.copy()], [p.copy()]
    for k in range(len(accel) - 1):
        a0 = r @ accel[k] + G
        r_next = r @ Rotation.from_rotvec(0.5 * (gyro[k] + gyro[k + 1]) * dt).as_matrix()
        a1 = r_next @ accel[k + 1] + G
        p = p + v * dt + (2 * a0 + a1) / 6 * dt * dt
        v = v + 0.5 * (a0 + a1) * dt
        r = r_next
        rots.append(r.copy())
        pos.append(p.copy())
    return np.array(rots), np.array(pos)


def test_body_rates_match_the_rotation_derivative():
    traj = walking_trajectory()
    t = np.linspace(1.0, traj.t1 - 1.0, 50)
    h = 1e-5
    a, b, c = traj.evaluate(t - h), traj.evaluate(t + h), traj.evaluate(t)
    dr = (b.rot - a.rot) / (2 * h)
    skew = np.einsum("nji,njk->nik", c.rot, dr)
    omega = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    assert np.allclose(omega, c.omega_body, atol=1e-5)
    assert np.allclose((b.omega_body - a.omega_body) / (2 * h), c.alpha_body, atol=1e-3)


def test_noiseless_imu_integrates_back_to_the_trajectory():
    """Strapdown integration of the true IMU output returns the trajectory; what is left is the
    integrator's own error, which shrinks with the sample period (so the model is consistent)."""
    traj = walking_trajectory()
    errors = {}
    for rate in (RATE, 1000.0):
        t = np.arange(0.0, traj.t1, 1.0 / rate)
        poses = traj.evaluate(t)
        f, w, pos_mm, r_wi = imu_truth(poses, MOUNT)
        rots, pos = integrate(f, w, 1.0 / rate, r_wi[0], pos_mm[0] / 1000.0, np.zeros(3))
        pos_err = np.linalg.norm(pos - pos_mm / 1000.0, axis=1)
        ang_err = Rotation.from_matrix(np.einsum("nji,njk->nik", rots, r_wi)).magnitude()
        errors[rate] = (pos_err.max(), np.degrees(ang_err.max()))
    walked = np.sum(np.linalg.norm(np.diff(pos_mm, axis=0), axis=1)) / 1000.0
    assert walked > 4.0 and traj.t1 > 8.0
    assert errors[RATE][0] < 0.025 and errors[RATE][1] < 0.05
    assert errors[1000.0][0] < errors[RATE][0] / 20 and errors[1000.0][1] < 0.005


def test_noisy_imu_stays_within_its_noise_model():
    traj = walking_trajectory(seed=2)
    model = ImuModel()
    src = ImuSource(traj, MOUNT, model, MagneticSpec(), np.random.default_rng(4))
    t = np.arange(0.0, traj.t1, 1.0 / RATE)
    samples = [src.sample(float(x)) for x in t]
    np.array([s[0] for s in samples])
    gyro = np.array([s[1] for s in samples])
    poses = traj.evaluate(t)
    f, _w, pos_mm, r_wi = imu_truth(poses, MOUNT)
    # take out what a calibration removes (turn-on bias, scale and misalignment) and check the rest
    gyro_c = np.linalg.solve(src.gyro_matrix, (gyro - src.gyro_bias0).T).T
    rots, _ = integrate(f, gyro_c, 1.0 / RATE, r_wi[0], pos_mm[0] / 1000.0, np.zeros(3))
    ang_err = np.degrees(Rotation.from_matrix(np.einsum("nji,njk->nik", rots, r_wi)).magnitude())
    noise = src.noise_summary()
    duration = t[-1]
    bound = np.degrees(4 * noise["gyro_arw_rad_rts"] * math.sqrt(duration)
                       + 4 * noise["gyro_bias_instability_radps"] * duration
                       + model.gyro_lsb_dps * math.radians(1) * duration)
    assert ang_err.max() < bound, f"{ang_err.max():.3f}° exceeds the model's {bound:.3f}°"
    # without any correction the error is dominated by the turn-on bias, as on a real MEMS gyro
    raw_rots, _ = integrate(f, gyro, 1.0 / RATE, r_wi[0], pos_mm[0] / 1000.0, np.zeros(3))
    raw_err = np.degrees(Rotation.from_matrix(np.einsum("nji,njk->nik", raw_rots, r_wi)).magnitude())
    assert raw_err[-1] > ang_err[-1]


def test_static_noise_levels_and_gravity():
    ms = MotionScript((2000.0, 2000.0), 0.0, 1600.0, np.random.default_rng(0), head_motion=0.0)
    ms.hold(20.0)
    traj = ms.build()
    model = ImuModel()
    src = ImuSource(traj, Mount("imu", np.eye(3), np.zeros(3)), model, MagneticSpec(declination_deg=-7.0),
                    np.random.default_rng(9))
    s = [src.sample(k / RATE) for k in range(int(15 * RATE))]
    accel = np.array([x[0] for x in s])
    gyro = np.array([x[1] for x in s])
    mag = np.array([x[2] for x in s])
    noise = src.noise_summary()
    assert np.std(gyro, axis=0) == pytest.approx([noise["gyro_white_radps"]] * 3, rel=0.15)
    assert np.std(accel, axis=0) == pytest.approx([noise["accel_white_mps2"]] * 3, rel=0.15)
    assert np.linalg.norm(accel.mean(axis=0)) == pytest.approx(GRAVITY_MPS2, abs=0.3)
    assert np.std(mag, axis=0) == pytest.approx([model.mag_noise_uT] * 3, rel=0.2)
    # facing north (head x = +y): the field's horizontal part points along head +x and −y·sin(decl)
    heading = math.degrees(math.atan2(-mag[:, 1].mean(), mag[:, 0].mean()))
    assert heading == pytest.approx(-7.0, abs=4.0)
