"""MEMS IMU model: specific force, angular rate and magnetic field in the IMU frame from the true trajectory.

Truth: the head trajectory's spline gives position, velocity, acceleration, body rate and body angular
acceleration; the IMU sits at its mount (lever arm ``r``), so its acceleration is
``a_head + R(α × r + ω × (ω × r))``; specific force is ``Rᵀ_world_imu (a − g)`` with g = (0, 0, −9.80665).
The magnetic field is the site's Earth field (intensity, inclination, declination) plus a smooth indoor
disturbance that depends on position.

Errors, per sensor and axis (defaults in :class:`headrig.sim.scene.ImuModel`): a fixed scale-factor and
misalignment matrix, a turn-on bias drawn once, a bias that wanders as a first-order Gauss-Markov process
(its σ is the datasheet's bias instability), white noise from the noise density and sample rate,
quantisation to the sensor's LSB; the magnetometer adds a residual hard-iron offset.
"""

from __future__ import annotations

import math

import numpy as np

from headrig.sim.rig import Mount
from headrig.sim.scene import ImuModel, MagneticSpec
from headrig.sim.trajectory import Poses, Trajectory

GRAVITY_MPS2 = 9.80665
G_WORLD = np.array([0.0, 0.0, -GRAVITY_MPS2])


def earth_field_uT(spec: MagneticSpec) -> np.ndarray:
    """The Earth's field in the scene frame (x east, y north, z up), µT."""
    inc = math.radians(spec.inclination_deg)
    dec = math.radians(spec.declination_deg)
    horizontal = spec.field_uT * math.cos(inc)
    return np.array([horizontal * math.sin(dec), horizontal * math.cos(dec), -spec.field_uT * math.sin(inc)])


class MagneticField:
    """Earth field plus a smooth position-dependent disturbance (sum of a few random plane waves)."""

    def __init__(self, spec: MagneticSpec, rng: np.random.Generator, n_waves: int = 6) -> None:
        self.earth = earth_field_uT(spec)
        wavelength = rng.uniform(1500.0, 3500.0, n_waves)
        direction = rng.normal(size=(n_waves, 3))
        direction[:, 2] *= 0.3
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        self.k = direction * (2 * np.pi / wavelength)[:, None]
        self.phase = rng.uniform(0, 2 * np.pi, n_waves)
        amp = rng.normal(size=(n_waves, 3))
        # rms of a sum of unit-amplitude sines is sqrt(n/2) per component
        amp *= spec.anomaly_uT / math.sqrt(max(np.mean(np.sum(amp ** 2, axis=1)) * n_waves / 2, 1e-12))
        self.amp = amp

    def at(self, pos_mm: np.ndarray) -> np.ndarray:
        pos = np.atleast_2d(pos_mm)
        s = np.sin(pos @ self.k.T + self.phase)  # (N, waves)
        return self.earth + s @ self.amp


def _small_rotation(rng: np.random.Generator, sigma_deg: float) -> np.ndarray:
    a = np.radians(rng.normal(0.0, sigma_deg, 3))
    kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + kx


def imu_truth(poses: Poses, mount: Mount) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(specific force m/s², angular rate rad/s in the IMU frame, IMU position mm, R_world_imu) per pose."""
    r = mount.trans_mm
    w = poses.omega_body
    a = poses.alpha_body
    lever = np.cross(a, r) + np.cross(w, np.cross(w, r))  # head frame, mm/s²
    acc_world = poses.acc_mmps2 + np.einsum("nij,nj->ni", poses.rot, lever)
    r_wi = poses.rot @ mount.rot
    f_world = acc_world / 1000.0 - G_WORLD
    f_imu = np.einsum("nji,nj->ni", r_wi, f_world)
    gyro = w @ mount.rot  # R_head_imuᵀ ω_head
    pos = poses.pos_mm + np.einsum("nij,j->ni", poses.rot, r)
    return f_imu, gyro, pos, r_wi


class ImuSource:
    """``sample_source(t_ns) -> (accel_mps2, gyro_radps, mag_uT)`` in the IMU frame at time ``t_ns``.

    Calls must come in time order (the bias processes advance with them); the same calls with the same
    seed give the same samples. ``noiseless=True`` returns the truth (for tests).
    """

    def __init__(self, trajectory: Trajectory, mount: Mount, model: ImuModel, magnetic: MagneticSpec,
                 rng: np.random.Generator, t0_ns: int = 0, noiseless: bool = False) -> None:
        self.trajectory = trajectory
        self.mount = mount
        self.model = model
        self.rng = rng
        self.t0_ns = t0_ns
        self.noiseless = noiseless
        self.field = MagneticField(magnetic, np.random.default_rng(rng.integers(1 << 62)))
        m = model
        d2r = math.pi / 180.0
        self.gyro_bias0 = rng.normal(0.0, m.gyro_bias_sigma_dps * d2r, 3)
        self.accel_bias0 = rng.normal(0.0, m.accel_bias_sigma_mg * 1e-3 * GRAVITY_MPS2, 3)
        self.gyro_matrix = (np.eye(3) + np.diag(rng.normal(0, m.gyro_scale_error, 3))) @ _small_rotation(
            rng, m.misalignment_deg)
        self.accel_matrix = (np.eye(3) + np.diag(rng.normal(0, m.accel_scale_error, 3))) @ _small_rotation(
            rng, m.misalignment_deg)
        self.hard_iron = rng.normal(0.0, m.mag_hard_iron_uT, 3)
        self.gyro_gm = np.zeros(3)
        self.accel_gm = np.zeros(3)
        self._gm_sigma_gyro = m.gyro_bias_instability_dph * d2r / 3600.0
        self._gm_sigma_accel = m.accel_bias_instability_ug * 1e-6 * GRAVITY_MPS2
        self._last_t: float | None = None
        self._prefetched: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def __call__(self, t_ns: int) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                           tuple[float, float, float]]:
        a, g, mg = self.sample((t_ns - self.t0_ns) / 1e9)
        return (tuple(map(float, a)), tuple(map(float, g)), tuple(map(float, mg)))  # type: ignore[return-value]

    def truth(self, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        poses = self.trajectory.evaluate(t_s)
        f, w, pos, r_wi = imu_truth(poses, self.mount)
        b_world = self.field.at(pos)
        mag = np.einsum("nji,nj->ni", r_wi, b_world)
        return f, w, mag

    def prefetch(self, times_s: np.ndarray) -> None:
        """Compute the truth at upcoming sample times in one vectorised pass (the noise stays per sample,
        in call order); :meth:`sample` at exactly one of these times uses it."""
        times = np.asarray(times_s, dtype=float)
        f, w, mag = self.truth(times)
        self._prefetched = {float(t): (f[i], w[i], mag[i]) for i, t in enumerate(times)}

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cached = self._prefetched.pop(t_s, None)
        f, w, mag = cached if cached is not None else (x[0] for x in self.truth(t_s))
        if self.noiseless:
            return f, w, mag
        m = self.model
        rng = self.rng
        dt = 1.0 / m.rate_hz if self._last_t is None else max(t_s - self._last_t, 1e-6)
        self._last_t = t_s
        phi = math.exp(-dt / m.bias_tau_s)
        q = math.sqrt(1.0 - phi * phi)
        self.gyro_gm = phi * self.gyro_gm + self._gm_sigma_gyro * q * rng.standard_normal(3)
        self.accel_gm = phi * self.accel_gm + self._gm_sigma_accel * q * rng.standard_normal(3)
        rate = m.rate_hz
        gyro_white = m.gyro_noise_dps_rthz * math.pi / 180.0 * math.sqrt(rate)
        accel_white = m.accel_noise_ug_rthz * 1e-6 * GRAVITY_MPS2 * math.sqrt(rate)
        gyro = self.gyro_matrix @ w + self.gyro_bias0 + self.gyro_gm + gyro_white * rng.standard_normal(3)
        accel = self.accel_matrix @ f + self.accel_bias0 + self.accel_gm + accel_white * rng.standard_normal(3)
        magn = mag + self.hard_iron + m.mag_noise_uT * rng.standard_normal(3)
        gyro = _quantise(gyro, m.gyro_lsb_dps * math.pi / 180.0)
        accel = _quantise(accel, m.accel_lsb_mps2)
        magn = _quantise(magn, m.mag_lsb_uT)
        return accel, gyro, magn

    def noise_summary(self) -> dict[str, float]:
        """The model's noise figures in SI units (for ground truth and tests)."""
        m = self.model
        return {
            "gyro_white_radps": m.gyro_noise_dps_rthz * math.pi / 180.0 * math.sqrt(m.rate_hz),
            "accel_white_mps2": m.accel_noise_ug_rthz * 1e-6 * GRAVITY_MPS2 * math.sqrt(m.rate_hz),
            "gyro_arw_rad_rts": m.gyro_noise_dps_rthz * math.pi / 180.0,
            "accel_vrw_mps_rts": m.accel_noise_ug_rthz * 1e-6 * GRAVITY_MPS2,
            "gyro_bias_instability_radps": self._gm_sigma_gyro,
            "accel_bias_instability_mps2": self._gm_sigma_accel,
            "mag_noise_uT": m.mag_noise_uT,
        }


def _quantise(x: np.ndarray, lsb: float) -> np.ndarray:
    return np.round(x / lsb) * lsb if lsb > 0 else x
