"""Orientation of the IMU in the ``world`` ENU frame from accelerometer + gyroscope (+ magnetometer).

The filter is x-io's Fusion AHRS (``imufusion``, a complementary filter with acceleration/magnetic
rejection and recovery). What this module adds around it:

* a **static-window seed**: the first window of ``static_window_s`` in which the gyro is quiet and the
  specific force is close to 1 g gives the gravity direction (mean accelerometer), the gyro bias (mean
  gyro) and, with a magnetometer, the magnetic azimuth (tilt-compensated compass). The filter starts from
  that orientation instead of ramping up from identity, and Fusion's stationary-bias tracker continues
  from that bias;
* frames: Fusion runs in its NWU convention; results are rotated into ENU (x east, y north, z up) here.
  Without a magnetometer the yaw is arbitrary: it starts at zero = the most horizontal IMU axis of the
  static window projected on the horizontal points east (``+x``);
* units: accelerations in m/s², rates in rad/s, field in µT (only its direction matters); the sample
  period comes from the sample stamps.

Two entry points: :class:`AttitudeEstimator` (streaming, one :class:`~headrig.messages.ImuSample` and an
optional :class:`~headrig.messages.MagneticField` at a time) and :func:`estimate_attitude` (batch over
arrays). Both yield quaternions ``(x, y, z, w)`` rotating IMU-frame vectors into ``world``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import imufusion
import numpy as np
from scipy.spatial.transform import Rotation

from headrig.messages import ImuSample, MagneticField

GRAVITY_MPS2 = 9.80665
_DEG = 180.0 / math.pi
# ENU = Rz(+90°) · NWU (east = -west, north = north)


def _yaw_quat_xyzw(yaw_deg: float) -> tuple[float, float, float, float]:
    half = math.radians(yaw_deg) / 2
    return (0.0, 0.0, math.sin(half), math.cos(half))


def _qmul(a: tuple[float, float, float, float], b: tuple[float, float, float, float]
          ) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b of (x, y, z, w) quaternions (plain floats: this runs per sample)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


@dataclass(frozen=True)
class AttitudeSettings:
    """Filter and seed settings (defaults: Fusion's recommended values, a 1 s static window).

    The acceleration rejection is 5° rather than Fusion's suggested 10°: on a rig that moves and vibrates
    (EuRoC's MAV), a specific force more than 5° off the estimated gravity is mostly linear acceleration,
    and trusting it costs relative accuracy (1 s relative-angle p95 0.30° at 5° vs 0.65° at 10°) with no
    loss of tilt accuracy (median 0.70° vs 0.71°).

    ``gain``: Fusion's complementary gain; ``acceleration_rejection_deg`` / ``magnetic_rejection_deg``:
    disagreement beyond which that sensor is ignored (0 = never); ``rejection_timeout_s``: how long before
    the filter recovers onto the sensor anyway. ``static_*``: what counts as a static window.
    ``max_seed_wait_s``: if no static window turns up within this time, start from the accelerometer alone
    (Fusion's 3 s start-up ramp then settles the tilt). ``bias_tracking``: let Fusion refine the gyro
    bias whenever the IMU is stationary. ``declination_deg``: magnetic → true north (east positive).
    """

    gain: float = 0.5
    gyro_range_dps: float = 2000.0
    acceleration_rejection_deg: float = 5.0
    magnetic_rejection_deg: float = 10.0
    rejection_timeout_s: float = 5.0
    use_magnetometer: bool = True
    nominal_rate_hz: float = 125.0
    static_window_s: float = 1.0
    static_gyro_max_radps: float = 0.15
    static_gyro_std_max_radps: float = 0.01
    static_accel_tolerance: float = 0.03
    static_tilt_max_deg: float = 0.5
    static_block_s: float = 0.1
    max_seed_wait_s: float = 5.0
    bias_tracking: bool = True
    bias_stationary_threshold_dps: float = 3.0
    bias_stationary_period_s: float = 3.0
    declination_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.gain < 0 or self.static_window_s <= 0 or self.nominal_rate_hz <= 0:
            raise ValueError("gain must be >= 0, static_window_s and nominal_rate_hz > 0")


@dataclass(frozen=True, slots=True)
class StaticSeed:
    """What a static window says: up direction and gyro bias in the IMU frame, magnetic azimuth."""

    start_ns: int
    end_ns: int
    samples: int
    gravity_up_imu: tuple[float, float, float]
    gyro_bias_radps: tuple[float, float, float]
    accel_norm_mps2: float
    #: heading of the IMU's reference axis, degrees clockwise from (magnetic + declination) north;
    #: None without a magnetometer
    azimuth_deg: float | None
    orientation_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Orientation:
    """The filter's output for one IMU sample."""

    stamp_ns: int
    orientation_xyzw: tuple[float, float, float, float]
    gyro_bias_radps: tuple[float, float, float]
    heading_from_magnetometer: bool
    accelerometer_ignored: bool = False
    magnetometer_ignored: bool = False
    recovering: bool = False

    def rotation(self) -> Rotation:
        return Rotation.from_quat(self.orientation_xyzw)

    def up_in_imu(self) -> np.ndarray:
        """World +z expressed in the IMU frame."""
        return np.asarray(self.rotation().inv().apply([0.0, 0.0, 1.0]))


def _boxcar(values: np.ndarray, width: int) -> np.ndarray:
    """Trailing moving average over ``width`` samples (shorter at the start)."""
    c = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - width, 0)
    return (c[idx] - c[lo]) / (idx - lo)[:, None]


def find_static_window(t_ns: np.ndarray, accel_mps2: np.ndarray, gyro_radps: np.ndarray,
                       settings: AttitudeSettings) -> tuple[int, int] | None:
    """The first window of ``static_window_s`` over which the IMU did not move: (first, last+1) indices.

    Vibration (a running drone, a walking wearer's footfalls) is not motion, so the tests look at the
    signals averaged over ``static_block_s``: the averaged specific force stays within
    ``static_accel_tolerance`` of 1 g and its direction within ``static_tilt_max_deg`` of the window's
    mean; the averaged gyro stays below ``static_gyro_max_radps`` (room for an uncalibrated MEMS bias of
    several °/s) and varies by less than ``static_gyro_std_max_radps`` (std per axis).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    n = len(t)
    if n < 2:
        return None
    rate = (n - 1) / max((t[-1] - t[0]) / 1e9, 1e-9)
    width = max(1, round(settings.static_block_s * rate))
    acc = _boxcar(np.asarray(accel_mps2, dtype=float), width)
    gyr = _boxcar(np.asarray(gyro_radps, dtype=float), width)
    per_sample = (np.abs(np.linalg.norm(acc, axis=1) / GRAVITY_MPS2 - 1.0) <= settings.static_accel_tolerance) \
        & (np.linalg.norm(gyr, axis=1) <= settings.static_gyro_max_radps)
    per_sample[: width - 1] = False  # averages not yet over a full block
    bad_before = np.concatenate([[0], np.cumsum(~per_sample)])

    def sums(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = v - v[-1]  # conditioning of the running sums
        return (np.vstack([np.zeros(v.shape[1]), np.cumsum(v, axis=0)]),
                np.vstack([np.zeros(v.shape[1]), np.cumsum(v * v, axis=0)]))

    need_ns = int(settings.static_window_s * 1e9)
    ends = np.arange(n)
    starts = np.searchsorted(t, t - need_ns, side="right") - 1  # latest start a full window before
    ok = starts >= 0
    starts = np.maximum(starts, 0)
    count = (ends - starts + 1)[:, None]

    def window_std(v: np.ndarray) -> np.ndarray:
        s1, s2 = sums(v)
        mean = (s1[ends + 1] - s1[starts]) / count
        return np.sqrt(np.maximum((s2[ends + 1] - s2[starts]) / count - mean * mean, 0.0))

    all_static = (bad_before[ends + 1] - bad_before[starts]) == 0
    quiet_gyro = np.all(window_std(gyr) < settings.static_gyro_std_max_radps, axis=1)
    tilt_limit = GRAVITY_MPS2 * math.sin(math.radians(settings.static_tilt_max_deg))
    steady_accel = np.all(window_std(acc) < tilt_limit, axis=1)
    hits = np.flatnonzero(ok & all_static & quiet_gyro & steady_accel)
    if not len(hits):
        return None
    end = int(hits[0])
    return int(starts[end]), end + 1


def _reference_east(up: np.ndarray) -> np.ndarray:
    # the IMU axis most perpendicular to up, projected on the horizontal plane
    axis = np.eye(3)[int(np.argmin(np.abs(up)))]
    east = axis - np.dot(axis, up) * up
    return east / np.linalg.norm(east)


def seed_from_window(t_ns: np.ndarray, accel_mps2: np.ndarray, gyro_radps: np.ndarray,
                     mag_uT: np.ndarray | None, settings: AttitudeSettings) -> StaticSeed:
    """Seed orientation from samples known to be static (all rows of the arrays given)."""
    mean_acc = np.mean(accel_mps2, axis=0)
    up = mean_acc / np.linalg.norm(mean_acc)
    bias = np.mean(gyro_radps, axis=0)
    azimuth = None
    if mag_uT is not None and len(mag_uT) and settings.use_magnetometer:
        m = np.mean(mag_uT, axis=0)
        north = m - np.dot(m, up) * up
        if np.linalg.norm(north) < 1e-9:
            raise ValueError("magnetic field is vertical: no azimuth")
        north /= np.linalg.norm(north)
        decl = math.radians(settings.declination_deg)
        # an east declination puts magnetic north east of true north: true north is turned west of it
        north = math.cos(decl) * north + math.sin(decl) * np.cross(up, north)
        east = np.cross(north, up)
        ref_axis = _reference_east(up)  # azimuth of the same reference axis as without a magnetometer
        azimuth = math.degrees(math.atan2(np.dot(ref_axis, east), np.dot(ref_axis, north))) % 360.0
    else:
        east = _reference_east(up)
        north = np.cross(up, east)
    world_from_imu = np.vstack([east, north, up])  # rows: world axes in IMU coordinates
    rotation = Rotation.from_matrix(world_from_imu)
    return StaticSeed(
        start_ns=int(t_ns[0]), end_ns=int(t_ns[-1]), samples=len(t_ns),
        gravity_up_imu=(float(up[0]), float(up[1]), float(up[2])),
        gyro_bias_radps=(float(bias[0]), float(bias[1]), float(bias[2])),
        accel_norm_mps2=float(np.linalg.norm(mean_acc)), azimuth_deg=azimuth,
        orientation_xyzw=tuple(float(v) for v in rotation.as_quat()),  # type: ignore[arg-type]
    )


class AttitudeEstimator:
    """Streaming attitude: feed samples in time order, get :class:`Orientation` s.

    Until a static window is seen (or ``max_seed_wait_s`` passes) samples are held and ``update``
    returns None; then the held samples are filtered from the seed and ``update`` returns the newest
    orientation. ``history`` (if enabled) keeps every orientation produced, including the catch-up.
    """

    def __init__(self, settings: AttitudeSettings | None = None, keep_history: bool = False) -> None:
        self.settings = settings or AttitudeSettings()
        self.seed: StaticSeed | None = None
        self.history: list[Orientation] | None = [] if keep_history else None
        self._pending: list[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]] = []
        self._ahrs = imufusion.Ahrs()
        self._bias = imufusion.Bias()
        self._last_ns: int | None = None
        self._to_enu_true = _yaw_quat_xyzw(90.0)
        self._configure(self.settings.nominal_rate_hz)

    def _configure(self, rate_hz: float) -> None:
        s = self.settings
        self._ahrs.set_settings(imufusion.AhrsSettings(
            sample_rate=rate_hz, convention=imufusion.CONVENTION_NWU, gain=s.gain,
            gyroscope_range=s.gyro_range_dps, acceleration_rejection=s.acceleration_rejection_deg,
            magnetic_rejection=s.magnetic_rejection_deg,
            rejection_timeout=max(1.0, s.rejection_timeout_s * rate_hz)))
        self._bias.set_settings(imufusion.BiasSettings(
            sample_rate=rate_hz, stationary_threshold=s.bias_stationary_threshold_dps,
            stationary_period=s.bias_stationary_period_s))

    @property
    def seeded(self) -> bool:
        return self.seed is not None

    def update(self, sample: ImuSample, mag: MagneticField | None = None) -> Orientation | None:
        """One IMU sample (and the magnetometer reading taken with it, if any)."""
        m = None if mag is None else np.asarray(mag.mag_uT, dtype=float)
        return self.update_values(sample.stamp_ns, np.asarray(sample.accel_mps2, dtype=float),
                                  np.asarray(sample.gyro_radps, dtype=float), m)

    def update_values(self, stamp_ns: int, accel_mps2: np.ndarray, gyro_radps: np.ndarray,
                      mag_uT: np.ndarray | None = None) -> Orientation | None:
        last = self._pending[-1][0] if self._pending else self._last_ns
        if last is not None and stamp_ns < last:
            raise ValueError(f"IMU samples must come in time order: {stamp_ns} after {last}")
        if self.seed is None:
            self._pending.append((stamp_ns, accel_mps2, gyro_radps, mag_uT))
            if not self._try_seed():
                return None
            out = None
            for t, a, g, mm in self._pending:
                out = self._step(t, a, g, mm)
            self._pending = []
            return out
        return self._step(stamp_ns, accel_mps2, gyro_radps, mag_uT)

    def _try_seed(self) -> bool:
        s = self.settings
        t = np.fromiter((p[0] for p in self._pending), dtype=np.int64, count=len(self._pending))
        if t[-1] - t[0] < s.static_window_s * 1e9:
            return False
        acc = np.array([p[1] for p in self._pending])
        gyr = np.array([p[2] for p in self._pending])
        window = find_static_window(t, acc, gyr, s)
        waited_out = t[-1] - t[0] >= s.max_seed_wait_s * 1e9
        if window is None and not waited_out:
            return False
        if window is None:
            window = (len(t) - 1, len(t))
            fallback = True
        else:
            fallback = False
        i0, i1 = window
        mags = [p[3] for p in self._pending[i0:i1] if p[3] is not None]
        mag_arr = np.array(mags) if mags else None
        seed = seed_from_window(t[i0:i1], acc[i0:i1], gyr[i0:i1], mag_arr, s)
        if fallback:
            seed = StaticSeed(seed.start_ns, seed.end_ns, seed.samples, seed.gravity_up_imu, (0.0, 0.0, 0.0),
                              seed.accel_norm_mps2, seed.azimuth_deg, seed.orientation_xyzw)
        self.seed = seed
        self._pending = self._pending[i0:]
        # Fusion works against magnetic north; the seed is against true north (declination applied)
        to_magnetic = -s.declination_deg if seed.azimuth_deg is not None else 0.0
        q_nwu = (Rotation.from_euler("z", -90.0 - to_magnetic, degrees=True)
                 * Rotation.from_quat(seed.orientation_xyzw)).as_quat()
        self._ahrs.set_quaternion(np.array([q_nwu[3], q_nwu[0], q_nwu[1], q_nwu[2]]))
        if not fallback:
            self._ahrs.skip_startup()
        self._bias.set_offset(np.asarray(seed.gyro_bias_radps) * _DEG)
        self._last_ns = None
        # NWU → ENU, and magnetic → true north when the heading comes from the magnetometer
        self._to_enu_true = _yaw_quat_xyzw(90.0 - (s.declination_deg if seed.azimuth_deg is not None else 0.0))
        return True

    def _step(self, stamp_ns: int, accel_mps2: np.ndarray, gyro_radps: np.ndarray,
              mag_uT: np.ndarray | None) -> Orientation:
        s = self.settings
        if self._last_ns is not None:
            dt = (stamp_ns - self._last_ns) / 1e9
            if 0 < dt < 1.0:
                self._ahrs.set_sample_period(dt)
        self._last_ns = stamp_ns
        gyro_dps = gyro_radps * _DEG
        if s.bias_tracking:
            gyro_dps = self._bias.update(gyro_dps)
        else:
            gyro_dps = gyro_dps - self._bias.get_offset()
        accel_g = accel_mps2 / GRAVITY_MPS2
        use_mag = mag_uT is not None and s.use_magnetometer
        if mag_uT is not None and s.use_magnetometer:
            self._ahrs.update(gyro_dps, accel_g, mag_uT)
        else:
            self._ahrs.update_no_magnetometer(gyro_dps, accel_g)
        w, x, y, z = self._ahrs.get_quaternion().tolist()
        norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
        q = _qmul(self._to_enu_true, (x / norm, y / norm, z / norm, w / norm))
        states = self._ahrs.get_internal_states()
        flags = self._ahrs.get_flags()
        bx, by, bz = self._bias.get_offset().tolist()
        out = Orientation(
            stamp_ns=stamp_ns,
            orientation_xyzw=q,
            gyro_bias_radps=(bx / _DEG, by / _DEG, bz / _DEG),
            heading_from_magnetometer=use_mag,
            accelerometer_ignored=bool(states.accelerometer_ignored),
            magnetometer_ignored=bool(states.magnetometer_ignored) if use_mag else False,
            recovering=bool(flags.acceleration_recovery or flags.magnetic_recovery),
        )
        if self.history is not None:
            self.history.append(out)
        return out


@dataclass(frozen=True)
class AttitudeTrack:
    """Batch result: one row per input sample from the seed window on (``first_index`` = its index)."""

    stamps_ns: np.ndarray
    orientations_xyzw: np.ndarray
    gyro_bias_radps: np.ndarray
    first_index: int
    seed: StaticSeed | None
    flags: dict[str, np.ndarray] = field(default_factory=dict)

    def rotations(self) -> Rotation:
        return Rotation.from_quat(self.orientations_xyzw)


def estimate_attitude(stamps_ns: Sequence[int] | np.ndarray, accel_mps2: np.ndarray, gyro_radps: np.ndarray,
                      mag_uT: np.ndarray | None = None, settings: AttitudeSettings | None = None
                      ) -> AttitudeTrack:
    """Orientation for every sample from the static seed window on (arrays N×3, stamps N)."""
    t = np.asarray(stamps_ns, dtype=np.int64)
    acc = np.asarray(accel_mps2, dtype=float)
    gyr = np.asarray(gyro_radps, dtype=float)
    mag = None if mag_uT is None else np.asarray(mag_uT, dtype=float)
    if not (len(t) == len(acc) == len(gyr)) or (mag is not None and len(mag) != len(t)):
        raise ValueError("stamps, accel, gyro (and mag) must have one row per sample")
    settings = settings or AttitudeSettings()
    if len(t) > 1:
        rate = (len(t) - 1) / ((t[-1] - t[0]) / 1e9)
        settings = dataclasses.replace(settings, nominal_rate_hz=float(rate))
    est = AttitudeEstimator(settings, keep_history=True)
    for i in range(len(t)):
        est.update_values(int(t[i]), acc[i], gyr[i], None if mag is None else mag[i])
    hist = est.history or []
    n = len(hist)
    first = len(t) - n
    return AttitudeTrack(
        stamps_ns=np.array([h.stamp_ns for h in hist], dtype=np.int64),
        orientations_xyzw=np.array([h.orientation_xyzw for h in hist]).reshape(n, 4),
        gyro_bias_radps=np.array([h.gyro_bias_radps for h in hist]).reshape(n, 3),
        first_index=first, seed=est.seed,
        flags={"accelerometer_ignored": np.array([h.accelerometer_ignored for h in hist], dtype=bool),
               "magnetometer_ignored": np.array([h.magnetometer_ignored for h in hist], dtype=bool)},
    )

