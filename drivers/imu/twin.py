"""Simulated Xsens and Witmotion IMUs that speak the real protocols (byte for byte).

A twin is driven by a *sample source* ``source(t_ns) -> (accel_mps2, gyro_radps, mag_uT | None)`` in the
IMU frame, ``t_ns`` being the device's own time since power-up. Scripted sources are below
(:func:`static_source`, :func:`trajectory_source`, :func:`head_motion_source`); the scene simulator passes
its own.

Two ways to use one:

* **behind a serial port** (``imutwin://NAME`` after :func:`register_twin`, or
  ``imutwin://?protocol=xsens&rate=125&source=head&seed=1``): paced by the host's monotonic clock, it
  streams what the real device would and answers the real commands (Xsens GoToConfig /
  SetOutputConfiguration / GoToMeasurement / ReqDID; Witmotion register writes);
* **offline, in virtual time** (no threads): :meth:`ImuTwin.encode_range` / :func:`encode_imu_stream`
  return the exact bytes of each sample, for ``/raw/`` channels of synthetic logs and for tests that
  decode them back with the real decoders.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

import numpy as np
from scipy.spatial.transform import Rotation

from headrig.drivers.imu import witmotion, xsens
from headrig.errors import ConfigError

Vec3 = tuple[float, float, float]
SampleSource = Callable[[int], tuple[Sequence[float], Sequence[float], Sequence[float] | None]]

GRAVITY_MPS2 = 9.80665
#: a mid-latitude field in ENU (µT): 22 north, 42 down
DEFAULT_FIELD_ENU_UT: Vec3 = (0.0, 22.0, -42.0)


# --------------------------------------------------------------------------- sources


def static_source(orientation_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
                  field_enu_uT: Sequence[float] = DEFAULT_FIELD_ENU_UT,
                  gyro_bias_radps: Sequence[float] = (0.0, 0.0, 0.0)) -> SampleSource:
    """A motionless IMU at a fixed orientation (IMU → ENU)."""
    rot = Rotation.from_quat(orientation_xyzw)
    accel = tuple(rot.inv().apply([0.0, 0.0, GRAVITY_MPS2]))
    mag = tuple(rot.inv().apply(field_enu_uT))
    gyro = tuple(float(v) for v in gyro_bias_radps)
    return lambda t_ns: (accel, gyro, mag)


def trajectory_source(orientation_at: Callable[[float], Rotation],
                      linear_accel_at: Callable[[float], Sequence[float]] | None = None,
                      field_enu_uT: Sequence[float] | None = DEFAULT_FIELD_ENU_UT,
                      gyro_bias_radps: Sequence[float] = (0.0, 0.0, 0.0),
                      noise_accel_mps2: float = 0.0, noise_gyro_radps: float = 0.0,
                      noise_mag_uT: float = 0.0, seed: int = 0) -> SampleSource:
    """Physically consistent readings for an orientation trajectory ``orientation_at(t_s)`` (IMU → ENU):
    specific force = R⁻¹(a_lin + g·ẑ), body rate from the rotation between t and t+1 ms, field R⁻¹·B."""
    rng = np.random.default_rng(seed)
    bias = np.asarray(gyro_bias_radps, dtype=float)
    field = None if field_enu_uT is None else np.asarray(field_enu_uT, dtype=float)
    dt = 1e-3

    def source(t_ns: int) -> tuple[Vec3, Vec3, Vec3 | None]:
        t = t_ns / 1e9
        r0 = orientation_at(t)
        r1 = orientation_at(t + dt)
        omega = (r0.inv() * r1).as_rotvec() / dt + bias + rng.normal(0.0, noise_gyro_radps, 3)
        lin = np.zeros(3) if linear_accel_at is None else np.asarray(linear_accel_at(t), dtype=float)
        acc = r0.inv().apply(lin + np.array([0.0, 0.0, GRAVITY_MPS2])) + rng.normal(0.0, noise_accel_mps2, 3)
        mag = None if field is None else r0.inv().apply(field) + rng.normal(0.0, noise_mag_uT, 3)
        return (_vec(acc), _vec(omega), None if mag is None else _vec(mag))

    return source


def head_motion_source(seed: int = 0, still_s: float = 2.0, **kwargs: object) -> SampleSource:
    """A wearer: still for ``still_s``, then looking around (yaw ±60°, pitch ±20°, small roll)."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.1, 0.3, 3)
    phase = rng.uniform(0, 2 * math.pi, 3)
    heading = rng.uniform(0, 360)

    def orientation_at(t: float) -> Rotation:
        s = max(0.0, t - still_s)
        ramp = min(1.0, s / 2.0)
        yaw = heading + ramp * 60.0 * math.sin(2 * math.pi * f[0] * s + phase[0])
        pitch = ramp * 20.0 * math.sin(2 * math.pi * f[1] * s + phase[1])
        roll = ramp * 5.0 * math.sin(2 * math.pi * f[2] * s + phase[2])
        return Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True)

    return trajectory_source(orientation_at, seed=seed, **kwargs)  # type: ignore[arg-type]


def scripted_source(name: str, seed: int = 0) -> SampleSource:
    if name == "static":
        return static_source()
    if name == "head":
        return head_motion_source(seed, noise_accel_mps2=0.02, noise_gyro_radps=0.002, noise_mag_uT=0.1,
                                  gyro_bias_radps=(0.004, -0.003, 0.006))
    if name == "spin":
        return trajectory_source(lambda t: Rotation.from_euler("z", 45.0 * t, degrees=True))
    raise ConfigError(f"imutwin: unknown scripted source {name!r} (known: static, head, spin)")


# --------------------------------------------------------------------------- the twin


@dataclass(frozen=True)
class TwinFaults:
    """Injected trouble: corrupt one sample in ``corrupt_every`` (0 = never), insert ``junk_every`` bytes
    of noise between samples every that many samples, and device clock drift in ppm."""

    corrupt_every: int = 0
    junk_every: int = 0
    clock_drift_ppm: float = 0.0


class ImuTwin:
    """One simulated IMU. ``protocol``: ``xsens`` or ``witmotion``; ``rate_hz``: output rate."""

    def __init__(self, protocol: str = "xsens", rate_hz: float = 125.0, source: SampleSource | None = None,
                 faults: TwinFaults | None = None, xsens_uT_per_au: float = 50.0,
                 witmotion_uT_per_lsb: float = witmotion.DEFAULT_MAG_UT_PER_LSB,
                 packet_counter_start: int = 0, sample_time_fine_start: int = 0,
                 measuring: bool = True) -> None:
        if protocol not in ("xsens", "witmotion"):
            raise ConfigError(f"imutwin protocol must be 'xsens' or 'witmotion', found {protocol!r}")
        if rate_hz <= 0:
            raise ConfigError(f"imutwin rate must be > 0, found {rate_hz}")
        self.protocol = protocol
        self.rate_hz = float(rate_hz)
        self.source = source or static_source()
        self.faults = faults or TwinFaults()
        self.xsens_uT_per_au = xsens_uT_per_au
        self.witmotion_uT_per_lsb = witmotion_uT_per_lsb
        self.packet_counter_start = packet_counter_start
        self.sample_time_fine_start = sample_time_fine_start
        self.measuring = measuring
        self.with_mag = True
        self.writes: list[bytes] = []  # everything the host sent, for assertions
        self._lock = threading.Lock()
        self._open_mono: int | None = None
        self._next_index = 0
        self._epoch_index = 0
        self._epoch_mono = 0
        self._replies = bytearray()
        self._framer = xsens.XsensFramer()
        self._time_base_ns = 0
        self._index_base = 0

    # ------------------------------------------------------------------ virtual time (pure)

    def device_time_ns(self, index: int) -> int:
        """Device clock at sample ``index`` (sample 0 at device time 0)."""
        return self._time_base_ns + round((index - self._index_base) * 1e9 / self.rate_hz)

    def _set_rate(self, rate_hz: float) -> None:
        # the device clock stays continuous across a rate change
        self._time_base_ns = self.device_time_ns(self._next_index)
        self._index_base = self._next_index
        self.rate_hz = float(rate_hz)

    def sample_bytes(self, index: int) -> bytes:
        """The exact bytes the device sends for sample ``index``."""
        t_dev = self.device_time_ns(index)
        accel, gyro, mag = self.source(t_dev)
        if self.protocol == "xsens":
            sample = xsens.XsensSample(
                packet_counter=(self.packet_counter_start + index) % xsens.PACKET_COUNTER_MODULUS,
                sample_time_fine=(self.sample_time_fine_start + t_dev // xsens.SAMPLE_TIME_FINE_NS)
                % xsens.SAMPLE_TIME_FINE_MODULUS,
                accel_mps2=_vec(accel), gyro_radps=_vec(gyro),
                mag_au=None if mag is None or not self.with_mag else
                _vec([v / self.xsens_uT_per_au for v in mag]),
                status_word=0,
            )
            raw = xsens.encode_sample_message(sample)
        else:
            sample_w = witmotion.WitmotionSample(
                accel_mps2=_vec(accel), gyro_radps=_vec(gyro),
                mag_uT=None if mag is None or not self.with_mag else _vec(mag),
                temperature_c=25.0, device_time_ms=t_dev // 1_000_000,
            )
            raw = witmotion.encode_sample(sample_w, self.witmotion_uT_per_lsb)
        f = self.faults
        if f.corrupt_every and index % f.corrupt_every == f.corrupt_every - 1:
            corrupt = bytearray(raw)
            corrupt[len(corrupt) // 2] ^= 0x10
            raw = bytes(corrupt)
        if f.junk_every and index % f.junk_every == 0 and index:
            rng = np.random.default_rng(index)
            raw = bytes(rng.integers(0, 256, 7, dtype=np.uint8)) + raw
        return raw

    def encode_range(self, first: int, stop: int) -> list[tuple[int, bytes]]:
        """(device time ns, bytes) of samples ``first`` … ``stop - 1``."""
        return [(self.device_time_ns(i), self.sample_bytes(i)) for i in range(first, stop)]

    # ------------------------------------------------------------------ behind a serial port

    def open(self, mono_ns: int) -> None:
        with self._lock:
            if self._open_mono is None:
                self._open_mono = mono_ns
                self._epoch_mono = mono_ns
                self._epoch_index = self._next_index
            self._replies.clear()
            self._framer = xsens.XsensFramer()

    def close(self) -> None:
        pass

    def due_mono_ns(self, index: int) -> int:
        """Monotonic time at which sample ``index`` of the current measurement is due behind a port (its
        acquisition time; a simulator's source can use it to sample the truth at the right instant)."""
        scale = 1.0 + self.faults.clock_drift_ppm * 1e-6
        return self._epoch_mono + round((index - self._epoch_index) / (self.rate_hz * scale) * 1e9)

    def _due_index(self, mono_ns: int) -> int:
        scale = 1.0 + self.faults.clock_drift_ppm * 1e-6
        elapsed_s = (mono_ns - self._epoch_mono) / 1e9 * scale
        return self._epoch_index + math.floor(elapsed_s * self.rate_hz) + 1

    def bytes_until(self, mono_ns: int) -> bytes:
        with self._lock:
            out = bytearray(self._replies)
            self._replies.clear()
            if self.measuring and self._open_mono is not None:
                due = self._due_index(mono_ns)
                for i in range(self._next_index, due):
                    out += self.sample_bytes(i)
                self._next_index = max(self._next_index, due)
            return bytes(out)

    def receive(self, data: bytes, mono_ns: int) -> None:
        with self._lock:
            self.writes.append(bytes(data))
            if self.protocol == "xsens":
                for msg in self._framer.feed(data):
                    if msg.valid:
                        self._xsens_command(msg, mono_ns)
            else:
                self._witmotion_command(data, mono_ns)

    def _resume(self, mono_ns: int) -> None:
        self.measuring = True
        self._epoch_mono = mono_ns
        self._epoch_index = self._next_index

    def _xsens_command(self, msg: xsens.XsensMessage, mono_ns: int) -> None:
        mid = msg.mid
        if mid == xsens.MID_GOTO_CONFIG:
            if self.measuring:
                self._next_index = max(self._next_index, self._due_index(mono_ns))
            self.measuring = False
            self._replies += xsens.encode_message(xsens.MID_GOTO_CONFIG_ACK)
        elif mid == xsens.MID_GOTO_MEASUREMENT:
            self._resume(mono_ns)
            self._replies += xsens.encode_message(xsens.MID_GOTO_MEASUREMENT_ACK)
        elif mid == xsens.MID_SET_OUTPUT_CONFIGURATION:
            if self.measuring:
                self._replies += xsens.encode_message(xsens.MID_ERROR, bytes([0x04]))
                return
            items = xsens.parse_output_configuration(msg.data)
            rates = {rate for xdi, rate in items if rate not in (0xFFFF, 0)}
            if len(rates) == 1:
                self._set_rate(rates.pop())
            self.with_mag = any((xdi & 0xFFF0) == xsens.XDI_MAGNETIC_FIELD for xdi, _ in items)
            self._replies += xsens.encode_message(xsens.MID_OUTPUT_CONFIGURATION, msg.data)
        elif mid == xsens.MID_REQ_DID:
            self._replies += xsens.encode_message(xsens.MID_DEVICE_ID, bytes.fromhex("037003F8"))
        elif mid == xsens.MID_REQ_FW_REV:
            self._replies += xsens.encode_message(xsens.MID_FIRMWARE_REV, bytes.fromhex("0108020000002500011534"))
        else:
            self._replies += xsens.encode_message(xsens.MID_ERROR, bytes([0x04]))

    def _witmotion_command(self, data: bytes, mono_ns: int) -> None:
        # FF AA reg lo hi: the rate register and the field frame's bit of RSW change what the twin sends
        for i in range(len(data) - 4):
            if data[i] == 0xFF and data[i + 1] == 0xAA and data[i + 2] == witmotion.REG_RSW:
                self.with_mag = bool(data[i + 3] & (1 << (witmotion.TYPE_MAG - witmotion.TYPE_TIME)))
            if data[i] == 0xFF and data[i + 1] == 0xAA and data[i + 2] == witmotion.REG_RATE:
                code = data[i + 3]
                rate = next((r for r, c in witmotion.RATE_CODES.items() if c == code), None)
                if rate is not None:
                    self._next_index = max(self._next_index, self._due_index(mono_ns))
                    self._set_rate(rate)
                    self._resume(mono_ns)


def _vec(v: Sequence[float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


# --------------------------------------------------------------------------- registry + offline helpers

_TWINS: dict[str, ImuTwin] = {}


def register_twin(name: str, twin: ImuTwin) -> str:
    """Make ``imutwin://NAME`` open ``twin``; returns that URL."""
    _TWINS[name] = twin
    return f"imutwin://{name}"


def unregister_twin(name: str) -> None:
    _TWINS.pop(name, None)


def twin_from_url(url: str) -> ImuTwin:
    """``imutwin://NAME`` (registered) or ``imutwin://?protocol=xsens&rate=125&source=head&seed=0``
    (optional ``corrupt_every``, ``junk_every``, ``drift_ppm``)."""
    parts = urlsplit(url)
    if parts.scheme != "imutwin":
        raise ConfigError(f"expected an imutwin:// URL, found {url!r}")
    if parts.netloc:
        twin = _TWINS.get(parts.netloc)
        if twin is None:
            known = ", ".join(sorted(_TWINS)) or "none"
            raise ConfigError(f"no IMU twin registered as {parts.netloc!r} (registered: {known})")
        return twin
    q = {k: v[-1] for k, v in parse_qs(parts.query).items()}
    known_keys = {"protocol", "rate", "source", "seed", "corrupt_every", "junk_every", "drift_ppm"}
    unknown = sorted(set(q) - known_keys)
    if unknown:
        raise ConfigError(f"{url}: unknown option {unknown[0]!r} (known: {', '.join(sorted(known_keys))})")
    try:
        seed = int(q.get("seed", 0))
        faults = TwinFaults(int(q.get("corrupt_every", 0)), int(q.get("junk_every", 0)),
                            float(q.get("drift_ppm", 0.0)))
        rate = float(q.get("rate", 125.0))
    except ValueError as exc:
        raise ConfigError(f"{url}: {exc}") from exc
    return ImuTwin(q.get("protocol", "xsens"), rate, scripted_source(q.get("source", "static"), seed), faults)


def encode_imu_stream(protocol: str, source: SampleSource, duration_s: float, rate_hz: float = 125.0,
                      **twin_kwargs: object) -> list[tuple[int, bytes]]:
    """Offline: (device time ns, bytes) of every sample of ``duration_s`` seconds (virtual time)."""
    twin = ImuTwin(protocol, rate_hz, source, **twin_kwargs)  # type: ignore[arg-type]
    return twin.encode_range(0, math.floor(duration_s * rate_hz))
