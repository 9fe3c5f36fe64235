"""Witmotion WT901 / JY901 / HWT905 serial protocol: 11-byte frames, 8-bit sum. Pure.

Each frame is ``55 | TYPE | 8 data bytes (four int16 LE) | SUM`` where SUM is the low byte of the sum of
the first ten bytes. One sample is a burst of frames of different types sent back to back (time 0x50,
acceleration 0x51, angular rate 0x52, angles 0x53, magnetic field 0x54, quaternion 0x59, ...), so the
:class:`WitmotionAssembler` groups frames into samples. A sensor sends a burst in ascending type order,
so a group ends when a type arrives that is not above the previous one, or at once when the type that
closed the previous complete group arrives (so, once the burst's layout is known, a sample is emitted
without waiting for the next burst). A stream joined mid-burst yields one partial first group.

Scaling (factory ranges): acceleration ±16 g over int16, angular rate ±2000 °/s, angles ±180°,
quaternion ±1, temperature 0.01 °C. The magnetic field is in raw counts; ``mag_uT_per_lsb`` converts it
(the chip and its scale differ across models: check it against a known field).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from headrig.drivers.imu.framing import StreamFramer

HEADER = 0x55
FRAME_LENGTH = 11
GRAVITY_MPS2 = 9.80665

TYPE_TIME = 0x50
TYPE_ACCEL = 0x51
TYPE_GYRO = 0x52
TYPE_ANGLE = 0x53
TYPE_MAG = 0x54
TYPE_PORT = 0x55
TYPE_PRESSURE = 0x56
TYPE_GPS = 0x57
TYPE_GPS_SPEED = 0x58
TYPE_QUATERNION = 0x59
TYPE_GPS_ACCURACY = 0x5A
#: frame types a sensor of this family sends; a header with another type byte is not a frame
KNOWN_TYPES = frozenset(range(0x50, 0x5B))

ACCEL_RANGE_G = 16.0
GYRO_RANGE_DPS = 2000.0
DEFAULT_MAG_UT_PER_LSB = 0.1


def frame_sum(first_ten: bytes | bytearray) -> int:
    return sum(first_ten) & 0xFF


def next_frame(buf: bytes | bytearray, start: int) -> tuple[int, str | None]:
    """The framer step: an 11-byte frame (valid or bad sum), junk, or need more."""
    n = len(buf)
    pos = buf.find(HEADER, start)
    if pos < 0:
        return n - start, None
    if pos > start:
        return pos - start, None
    if n - start < 2:
        return 0, None
    if buf[start + 1] not in KNOWN_TYPES:
        return 1, None
    if n - start < FRAME_LENGTH:
        return 0, None
    expected = sum(buf[start:start + 10]) & 0xFF
    if expected != buf[start + 10]:
        return FRAME_LENGTH, (f"Witmotion frame 0x{buf[start + 1]:02X}: sum 0x{buf[start + 10]:02X} != "
                              f"computed 0x{expected:02X}")
    return FRAME_LENGTH, ""


def encode_frame(frame_type: int, data: bytes) -> bytes:
    if len(data) != 8:
        raise ValueError(f"Witmotion frame data is 8 bytes, found {len(data)}")
    body = bytes((HEADER, frame_type)) + data
    return body + bytes((frame_sum(body),))


def _int16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


@dataclass(frozen=True, slots=True)
class WitmotionSample:
    """One burst of frames in SI units (``None`` = that frame type was not in the burst).

    ``device_time_ms`` is the sensor's clock from a time frame (0x50): milliseconds since
    2000-01-01 00:00 of the sensor's own calendar (unset RTCs start at power-up).
    """

    accel_mps2: tuple[float, float, float] | None = None
    gyro_radps: tuple[float, float, float] | None = None
    mag_uT: tuple[float, float, float] | None = None
    euler_deg: tuple[float, float, float] | None = None
    quaternion_wxyz: tuple[float, float, float, float] | None = None
    temperature_c: float | None = None
    device_time_ms: int | None = None
    frame_types: tuple[int, ...] = ()
    mag_raw: tuple[int, int, int] | None = None
    #: stream offset of the burst's first frame (not part of equality)
    offset: int = field(default=-1, compare=False)


_DAYS_BEFORE_MONTH = (0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334)


def _ms_since_2000(yy: int, month: int, day: int, hh: int, mm: int, ss: int, ms: int) -> int:
    # proleptic calendar arithmetic without datetime: the RTC may hold out-of-range values
    month = min(max(month, 1), 12)
    days = yy * 365 + (yy + 3) // 4  # 2000..2099: every fourth year is a leap year
    days += _DAYS_BEFORE_MONTH[month - 1] + (1 if yy % 4 == 0 and month > 2 else 0) + max(day, 1) - 1
    return (((days * 24 + hh) * 60 + mm) * 60 + ss) * 1000 + ms


def decode_frame_values(frame_type: int, data: bytes, mag_uT_per_lsb: float = DEFAULT_MAG_UT_PER_LSB
                        ) -> dict[str, object]:
    """Fields of one frame (8 data bytes) as keyword values of :class:`WitmotionSample`."""
    if frame_type == TYPE_TIME:
        yy, month, day, hh, mm, ss, ms = struct.unpack("<6BH", data)
        return {"device_time_ms": _ms_since_2000(yy, month, day, hh, mm, ss, ms)}
    a, b, c, d = struct.unpack("<4h", data)
    if frame_type == TYPE_ACCEL:
        k = ACCEL_RANGE_G * GRAVITY_MPS2 / 32768.0
        return {"accel_mps2": (a * k, b * k, c * k), "temperature_c": d / 100.0}
    if frame_type == TYPE_GYRO:
        k = math.radians(GYRO_RANGE_DPS) / 32768.0
        return {"gyro_radps": (a * k, b * k, c * k)}
    if frame_type == TYPE_ANGLE:
        k = 180.0 / 32768.0
        return {"euler_deg": (a * k, b * k, c * k)}
    if frame_type == TYPE_MAG:
        return {"mag_uT": (a * mag_uT_per_lsb, b * mag_uT_per_lsb, c * mag_uT_per_lsb), "mag_raw": (a, b, c),
                "temperature_c": d / 100.0}
    if frame_type == TYPE_QUATERNION:
        k = 1.0 / 32768.0
        return {"quaternion_wxyz": (a * k, b * k, c * k, d * k)}
    return {}


def encode_sample(sample: WitmotionSample, mag_uT_per_lsb: float = DEFAULT_MAG_UT_PER_LSB) -> bytes:
    """The frames of one burst, in the order a WT901 sends them (values rounded to int16 counts)."""
    out = bytearray()
    temp = _int16((sample.temperature_c or 0.0) * 100.0)
    if sample.device_time_ms is not None:
        out += encode_frame(TYPE_TIME, _encode_time(sample.device_time_ms))
    if sample.accel_mps2 is not None:
        k = 32768.0 / (ACCEL_RANGE_G * GRAVITY_MPS2)
        ax, ay, az = (_int16(v * k) for v in sample.accel_mps2)
        out += encode_frame(TYPE_ACCEL, struct.pack("<4h", ax, ay, az, temp))
    if sample.gyro_radps is not None:
        k = 32768.0 / math.radians(GYRO_RANGE_DPS)
        gx, gy, gz = (_int16(v * k) for v in sample.gyro_radps)
        out += encode_frame(TYPE_GYRO, struct.pack("<4h", gx, gy, gz, 0))
    if sample.euler_deg is not None:
        k = 32768.0 / 180.0
        r, p, y = (_int16(v * k) for v in sample.euler_deg)
        out += encode_frame(TYPE_ANGLE, struct.pack("<4h", r, p, y, 0))
    if sample.mag_uT is not None:
        mx, my, mz = (_int16(v / mag_uT_per_lsb) for v in sample.mag_uT)
        out += encode_frame(TYPE_MAG, struct.pack("<4h", mx, my, mz, temp))
    if sample.quaternion_wxyz is not None:
        out += encode_frame(TYPE_QUATERNION, struct.pack("<4h", *(_int16(v * 32768.0) for v in
                                                                  sample.quaternion_wxyz)))
    return bytes(out)


def _encode_time(ms_since_2000: int) -> bytes:
    ms = ms_since_2000 % 1000
    s_total = ms_since_2000 // 1000
    ss, m_total = s_total % 60, s_total // 60
    mm, h_total = m_total % 60, m_total // 60
    hh, days = h_total % 24, h_total // 24
    yy = 0
    while True:
        year_days = 366 if yy % 4 == 0 else 365
        if days < year_days:
            break
        days -= year_days
        yy += 1
    month = 12
    for i in range(12, 0, -1):
        start = _DAYS_BEFORE_MONTH[i - 1] + (1 if yy % 4 == 0 and i > 2 else 0)
        if days >= start:
            month = i
            days -= start
            break
    return struct.pack("<6BH", yy, month, days + 1, hh, mm, ss, ms)


class WitmotionAssembler:
    """Groups valid frames into :class:`WitmotionSample` s (see the module docstring for the rule)."""

    def __init__(self, mag_uT_per_lsb: float = DEFAULT_MAG_UT_PER_LSB) -> None:
        self.mag_uT_per_lsb = mag_uT_per_lsb
        self._values: dict[str, object] = {}
        self._types: list[int] = []
        self._closing_type: int | None = None
        self._started_at_boundary = False
        self._group_offset = -1

    def add(self, frame_type: int, data: bytes, offset: int = -1) -> list[WitmotionSample]:
        out: list[WitmotionSample] = []
        if self._types and frame_type <= self._types[-1]:
            if self._types[0] <= frame_type:
                self._started_at_boundary = True  # it began with the type that begins bursts
            out.append(self._flush())
        values = decode_frame_values(frame_type, data, self.mag_uT_per_lsb)
        if "temperature_c" in values and "temperature_c" in self._values:
            values.pop("temperature_c")  # keep the accelerometer's, the first in a burst
        self._values.update(values)
        if not self._types:
            self._group_offset = offset
        self._types.append(frame_type)
        if frame_type == self._closing_type:
            out.append(self._flush())
        return out

    def _learn(self) -> None:
        # only a group that started at a burst boundary tells where bursts end
        if self._started_at_boundary and self._types:
            self._closing_type = self._types[-1]

    def _flush(self) -> WitmotionSample:
        self._learn()
        sample = WitmotionSample(**self._values, frame_types=tuple(self._types),  # type: ignore[arg-type]
                                 offset=self._group_offset)
        self._values = {}
        self._types = []
        self._started_at_boundary = True
        return sample

    def flush(self) -> WitmotionSample | None:
        """The group held at end of stream, if any."""
        return self._flush() if self._types else None

    def drop_partial(self) -> None:
        """Forget a half-assembled burst (after an invalid frame its sample would be incomplete)."""
        self._values = {}
        self._types = []
        self._started_at_boundary = False


@dataclass(frozen=True, slots=True)
class WitmotionFrame:
    frame_type: int
    data: bytes
    offset: int
    valid: bool = True
    error: str = ""


class WitmotionFramer:
    """Incremental framer: ``feed(chunk) -> [WitmotionFrame]`` (bad sums have ``valid=False``)."""

    def __init__(self) -> None:
        self._framer = StreamFramer(next_frame, max_buffer=1 << 16)

    def feed(self, data: bytes | bytearray | memoryview) -> list[WitmotionFrame]:
        return [WitmotionFrame(f.raw[1], f.raw[2:10], f.offset, f.valid, f.error)
                for f in self._framer.feed(data)]

    def flush(self) -> list[WitmotionFrame]:
        return [WitmotionFrame(f.raw[1], f.raw[2:10], f.offset, f.valid, f.error)
                for f in self._framer.flush()]

    @property
    def framer(self) -> StreamFramer:
        return self._framer


class WitmotionDecoder:
    """Bytes in, samples out: framer + assembler. An invalid frame drops the burst it belonged to."""

    def __init__(self, mag_uT_per_lsb: float = DEFAULT_MAG_UT_PER_LSB) -> None:
        self.framer = WitmotionFramer()
        self.assembler = WitmotionAssembler(mag_uT_per_lsb)
        self.invalid_frames: list[WitmotionFrame] = []

    def feed(self, data: bytes | bytearray | memoryview) -> list[WitmotionSample]:
        return self._assemble(self.framer.feed(data))

    def flush(self) -> list[WitmotionSample]:
        """End of stream: the frames held back and the last burst."""
        out = self._assemble(self.framer.flush())
        last = self.assembler.flush()
        return [*out, last] if last is not None else out

    def _assemble(self, frames: list[WitmotionFrame]) -> list[WitmotionSample]:
        out: list[WitmotionSample] = []
        for frame in frames:
            if frame.valid:
                out.extend(self.assembler.add(frame.frame_type, frame.data, frame.offset))
            else:
                self.invalid_frames.append(frame)
                self.assembler.drop_partial()
        return out


# --------------------------------------------------------------------------- configuration commands

REG_SAVE = 0x00
REG_RSW = 0x02
REG_RATE = 0x03
REG_BAUD = 0x04
RATE_CODES: dict[float, int] = {0.2: 0x01, 0.5: 0x02, 1: 0x03, 2: 0x04, 5: 0x05, 10: 0x06, 20: 0x07, 50: 0x08, 100: 0x09,
              125: 0x0A, 200: 0x0B}
UNLOCK = bytes((0xFF, 0xAA, 0x69, 0x88, 0xB5))


def write_register(register: int, value: int) -> bytes:
    """``FF AA reg lo hi``: a register write (send :data:`UNLOCK` first on newer firmware)."""
    return struct.pack("<BBBH", 0xFF, 0xAA, register, value & 0xFFFF)


def configure_commands(rate_hz: float, with_mag: bool = True) -> list[bytes]:
    """Unlock, choose the frames (time, acceleration, angular rate, field), set the rate, save."""
    types = [TYPE_TIME, TYPE_ACCEL, TYPE_GYRO] + ([TYPE_MAG] if with_mag else [])
    rate = set_rate_commands(rate_hz)
    return [UNLOCK, write_register(REG_RSW, output_content_register(types)), *rate[1:]]


def set_rate_commands(rate_hz: float) -> list[bytes]:
    """Unlock, set the output rate, save. Raises ValueError for a rate the family does not offer."""
    code = next((c for r, c in RATE_CODES.items() if abs(r - rate_hz) < 1e-9), None)
    if code is None:
        raise ValueError(f"Witmotion output rate must be one of {sorted(RATE_CODES)} Hz, found {rate_hz}")
    return [UNLOCK, write_register(REG_RATE, code), write_register(REG_SAVE, 0)]


def output_content_register(types: Sequence[int]) -> int:
    """RSW register value that enables the given frame types (bit n = type 0x50 + n)."""
    value = 0
    for t in types:
        value |= 1 << (t - TYPE_TIME)
    return value

