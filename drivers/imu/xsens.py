"""Xsens MT binary protocol (MTi 1/10/100/600 series): framing, MTData2 decoding and encoding. Pure.

A message on the wire::

    FA | BID | MID | LEN | DATA (LEN bytes) | CS            LEN <= 254
    FA | BID | MID | FF | LENH | LENL | DATA | CS           extended length (up to 2048 here)

The checksum makes the 8-bit sum of every byte from BID through CS zero. MTData2 (MID 0x36) data is a
sequence of self-describing items ``XDI (u16 BE) | size (u8) | payload``; the XDI's upper bits say what
the item is, its low nibble the number format (float32 / fixed 12.20 / fixed 16.32 / float64) and the
coordinate system (ENU / NED / NWU). Items this decoder does not know are skipped by their size, so a
device configured with extra outputs still decodes.

Units as Xsens sends them: acceleration m/s², rate of turn rad/s, magnetic field in "a.u." (normalised to
the field at the MTi's calibration site), temperature °C, pressure Pa, SampleTimeFine in 10 kHz ticks.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from headrig.drivers.imu.framing import Frame, StreamFramer
from headrig.errors import ProtocolError

PREAMBLE = 0xFA
BID_MASTER = 0xFF
EXTENDED_LENGTH = 0xFF
#: longest data field we accept (the MT docs' maximum for extended messages); bounds the resync wait
MAX_DATA_LENGTH = 2048

# message identifiers
MID_WAKEUP = 0x3E
MID_WAKEUP_ACK = 0x3F
MID_GOTO_CONFIG = 0x30
MID_GOTO_CONFIG_ACK = 0x31
MID_GOTO_MEASUREMENT = 0x10
MID_GOTO_MEASUREMENT_ACK = 0x11
MID_REQ_DID = 0x00
MID_DEVICE_ID = 0x01
MID_INIT_MT = 0x02
MID_INIT_MT_RESULTS = 0x03
MID_REQ_PRODUCT_CODE = 0x1C
MID_PRODUCT_CODE = 0x1D
MID_REQ_FW_REV = 0x12
MID_FIRMWARE_REV = 0x13
MID_SET_OUTPUT_CONFIGURATION = 0xC0
MID_OUTPUT_CONFIGURATION = 0xC1
MID_MTDATA2 = 0x36
MID_ERROR = 0x42

# MTData2 data identifiers (format nibble cleared)
XDI_TEMPERATURE = 0x0810
XDI_UTC_TIME = 0x1010
XDI_PACKET_COUNTER = 0x1020
XDI_SAMPLE_TIME_FINE = 0x1060
XDI_SAMPLE_TIME_COARSE = 0x1070
XDI_QUATERNION = 0x2010
XDI_ROTATION_MATRIX = 0x2020
XDI_EULER_ANGLES = 0x2030
XDI_BARO_PRESSURE = 0x3010
XDI_DELTA_V = 0x4010
XDI_ACCELERATION = 0x4020
XDI_FREE_ACCELERATION = 0x4030
XDI_ACCELERATION_HR = 0x4040
XDI_RATE_OF_TURN = 0x8020
XDI_DELTA_Q = 0x8030
XDI_RATE_OF_TURN_HR = 0x8040
XDI_MAGNETIC_FIELD = 0xC020
XDI_STATUS_BYTE = 0xE010
XDI_STATUS_WORD = 0xE020

#: SampleTimeFine counts at 10 kHz and wraps at 2**32 (about 119 hours)
SAMPLE_TIME_FINE_HZ = 10_000
SAMPLE_TIME_FINE_NS = 100_000
SAMPLE_TIME_FINE_MODULUS = 1 << 32
PACKET_COUNTER_MODULUS = 1 << 16

# format nibble
PRECISION_FLOAT32, PRECISION_FP1220, PRECISION_FP1632, PRECISION_FLOAT64 = 0, 1, 2, 3
COORDINATES = {0x0: "ENU", 0x4: "NED", 0x8: "NWU"}
_PRECISION_SIZE = {PRECISION_FLOAT32: 4, PRECISION_FP1220: 4, PRECISION_FP1632: 6, PRECISION_FLOAT64: 8}

#: item kinds whose payload is a vector of real numbers in the format nibble's precision
_REAL_ITEMS = {
    XDI_TEMPERATURE: 1, XDI_QUATERNION: 4, XDI_ROTATION_MATRIX: 9, XDI_EULER_ANGLES: 3, XDI_DELTA_V: 3,
    XDI_ACCELERATION: 3, XDI_FREE_ACCELERATION: 3, XDI_ACCELERATION_HR: 3, XDI_RATE_OF_TURN: 3,
    XDI_DELTA_Q: 4, XDI_RATE_OF_TURN_HR: 3, XDI_MAGNETIC_FIELD: 3,
}

ITEM_NAMES = {
    XDI_TEMPERATURE: "Temperature", XDI_UTC_TIME: "UtcTime", XDI_PACKET_COUNTER: "PacketCounter",
    XDI_SAMPLE_TIME_FINE: "SampleTimeFine", XDI_SAMPLE_TIME_COARSE: "SampleTimeCoarse",
    XDI_QUATERNION: "Quaternion", XDI_ROTATION_MATRIX: "RotationMatrix", XDI_EULER_ANGLES: "EulerAngles",
    XDI_BARO_PRESSURE: "BaroPressure", XDI_DELTA_V: "DeltaV", XDI_ACCELERATION: "Acceleration",
    XDI_FREE_ACCELERATION: "FreeAcceleration", XDI_ACCELERATION_HR: "AccelerationHR",
    XDI_RATE_OF_TURN: "RateOfTurn", XDI_DELTA_Q: "DeltaQ", XDI_RATE_OF_TURN_HR: "RateOfTurnHR",
    XDI_MAGNETIC_FIELD: "MagneticField", XDI_STATUS_BYTE: "StatusByte", XDI_STATUS_WORD: "StatusWord",
}


# --------------------------------------------------------------------------- framing


def checksum(body: bytes | bytearray) -> int:
    """The CS byte for ``body`` = BID..last data byte: makes the 8-bit sum of BID..CS zero."""
    return (-sum(body)) & 0xFF


def encode_message(mid: int, data: bytes = b"", bid: int = BID_MASTER) -> bytes:
    """A complete Xsens message (preamble, bus id, MID, length or extended length, data, checksum)."""
    if not 0 <= mid <= 0xFF or not 0 <= bid <= 0xFF:
        raise ValueError(f"MID and BID must be bytes, found MID={mid}, BID={bid}")
    n = len(data)
    if n > MAX_DATA_LENGTH:
        raise ValueError(f"Xsens data field holds at most {MAX_DATA_LENGTH} bytes, found {n}")
    header = bytes((bid, mid, n)) if n < EXTENDED_LENGTH else bytes((bid, mid, EXTENDED_LENGTH, n >> 8, n & 0xFF))
    body = header + bytes(data)
    return bytes((PREAMBLE,)) + body + bytes((checksum(body),))


def next_frame(buf: bytes | bytearray, start: int, bus_ids: frozenset[int] = frozenset({BID_MASTER})
               ) -> tuple[int, str | None]:
    """The framer step (see :mod:`headrig.drivers.imu.framing`): one message, junk, or need more.

    A candidate starts at ``FA`` followed by an accepted bus id. A candidate whose checksum fails is an
    invalid frame (the framer then moves on by one byte, so a message inside its span is still found).
    """
    n = len(buf)
    # skip to the next preamble in one C-level search
    pos = buf.find(PREAMBLE, start)
    if pos < 0:
        return n - start, None
    if pos > start:
        return pos - start, None
    if n - start < 4:
        return 0, None
    if buf[start + 1] not in bus_ids:
        return 1, None
    length = buf[start + 3]
    header = 4
    if length == EXTENDED_LENGTH:
        if n - start < 6:
            return 0, None
        length = (buf[start + 4] << 8) | buf[start + 5]
        header = 6
        if length > MAX_DATA_LENGTH or length < EXTENDED_LENGTH:
            return 1, None  # not a plausible extended header: treat the FA as junk
    total = header + length + 1
    if n - start < total:
        return 0, None
    if sum(buf[start + 1:start + total]) & 0xFF:
        computed = checksum(buf[start + 1:start + total - 1])
        return total, (f"Xsens MID 0x{buf[start + 2]:02X} ({length} data bytes): checksum "
                       f"0x{buf[start + total - 1]:02X} != computed 0x{computed:02X}")
    return total, ""


@dataclass(frozen=True, slots=True)
class XsensMessage:
    """One framed message: bus id, message id, data field, and whether its checksum held."""

    mid: int
    data: bytes
    bid: int = BID_MASTER
    offset: int = 0
    valid: bool = True
    error: str = ""


def split_message(raw: bytes) -> tuple[int, int, bytes]:
    """(bid, mid, data) of a complete framed message (as cut by :func:`next_frame`)."""
    if len(raw) < 5 or raw[0] != PREAMBLE:
        raise ProtocolError(f"Xsens message must start with FA and hold >= 5 bytes, found {raw[:6].hex()}")
    if raw[3] == EXTENDED_LENGTH:
        length, header = (raw[4] << 8) | raw[5], 6
    else:
        length, header = raw[3], 4
    if len(raw) != header + length + 1:
        raise ProtocolError(f"Xsens message length field says {length} data bytes, frame holds "
                            f"{len(raw) - header - 1}")
    return raw[1], raw[2], bytes(raw[header:header + length])


class XsensFramer:
    """Incremental Xsens framer: ``feed(chunk) -> [XsensMessage]`` (invalid ones have ``valid=False``)."""

    def __init__(self, bus_ids: Iterable[int] = (BID_MASTER,)) -> None:
        ids = frozenset(bus_ids)
        self._framer = StreamFramer(lambda b, s: next_frame(b, s, ids), max_buffer=1 << 16)

    def feed(self, data: bytes | bytearray | memoryview) -> list[XsensMessage]:
        return self._wrap(self._framer.feed(data))

    @staticmethod
    def _wrap(frames: list[Frame]) -> list[XsensMessage]:
        out = []
        for frame in frames:
            if frame.valid:
                bid, mid, payload = split_message(frame.raw)
                out.append(XsensMessage(mid, payload, bid, frame.offset))
            else:
                out.append(XsensMessage(frame.raw[2], b"", frame.raw[1], frame.offset, False, frame.error))
        return out

    def flush(self) -> list[XsensMessage]:
        """End of stream: frame what a false start held back (see :meth:`StreamFramer.flush`)."""
        return self._wrap(self._framer.flush())

    @property
    def framer(self) -> StreamFramer:
        return self._framer


# --------------------------------------------------------------------------- MTData2 items


def _real_format(precision: int) -> tuple[int, str]:
    return _PRECISION_SIZE[precision], {PRECISION_FLOAT32: ">f", PRECISION_FLOAT64: ">d"}.get(precision, "")


def decode_reals(payload: bytes, precision: int) -> tuple[float, ...]:
    """Big-endian reals in one of the four MT number formats."""
    size = _PRECISION_SIZE[precision]
    if len(payload) % size:
        raise ProtocolError(f"Xsens item of {len(payload)} bytes is not a multiple of {size}-byte values")
    count = len(payload) // size
    if precision == PRECISION_FLOAT32:
        return struct.unpack(f">{count}f", payload)
    if precision == PRECISION_FLOAT64:
        return struct.unpack(f">{count}d", payload)
    if precision == PRECISION_FP1220:
        return tuple(v / 1048576.0 for v in struct.unpack(f">{count}i", payload))
    out = []
    for i in range(count):
        frac, integer = struct.unpack_from(">Ih", payload, 6 * i)
        out.append(integer + frac / 4294967296.0)
    return tuple(out)


def encode_reals(values: Sequence[float], precision: int) -> bytes:
    """Inverse of :func:`decode_reals` (fixed-point values are rounded to the format's resolution)."""
    if precision == PRECISION_FLOAT32:
        return struct.pack(f">{len(values)}f", *values)
    if precision == PRECISION_FLOAT64:
        return struct.pack(f">{len(values)}d", *values)
    if precision == PRECISION_FP1220:
        return struct.pack(f">{len(values)}i", *(round(v * 1048576.0) for v in values))
    out = bytearray()
    for v in values:
        total = round(v * 4294967296.0)
        out += struct.pack(">Ih", total & 0xFFFFFFFF, total >> 32)
    return bytes(out)


def iter_items(data: bytes) -> list[tuple[int, bytes]]:
    """Split an MTData2 data field into (XDI, payload) items; raises if an item overruns the field."""
    items = []
    pos = 0
    n = len(data)
    while pos < n:
        if n - pos < 3:
            raise ProtocolError(f"MTData2: {n - pos} trailing bytes at offset {pos}, an item header needs 3")
        xdi = (data[pos] << 8) | data[pos + 1]
        size = data[pos + 2]
        if pos + 3 + size > n:
            raise ProtocolError(f"MTData2 item 0x{xdi:04X} at offset {pos} says {size} bytes, "
                                f"only {n - pos - 3} left")
        items.append((xdi, data[pos + 3:pos + 3 + size]))
        pos += 3 + size
    return items


@dataclass(frozen=True, slots=True)
class XsensSample:
    """What one MTData2 message carried, in Xsens' units (``None`` = item not present).

    ``quaternion_wxyz`` is Xsens' order (q0 = w); ``coordinates`` the frame of orientation-type items.
    ``unknown_items`` lists the XDIs that were skipped.
    """

    packet_counter: int | None = None
    sample_time_fine: int | None = None
    accel_mps2: tuple[float, float, float] | None = None
    gyro_radps: tuple[float, float, float] | None = None
    mag_au: tuple[float, float, float] | None = None
    quaternion_wxyz: tuple[float, float, float, float] | None = None
    euler_deg: tuple[float, float, float] | None = None
    free_accel_mps2: tuple[float, float, float] | None = None
    delta_v_mps: tuple[float, float, float] | None = None
    delta_q_wxyz: tuple[float, float, float, float] | None = None
    temperature_c: float | None = None
    pressure_pa: int | None = None
    status_word: int | None = None
    status_byte: int | None = None
    sample_time_coarse_s: int | None = None
    coordinates: str = "ENU"
    precision: int = PRECISION_FLOAT32
    unknown_items: tuple[int, ...] = field(default=())

    @property
    def device_time_ns(self) -> int | None:
        """SampleTimeFine in ns (not unwrapped: it wraps every 2**32 ticks)."""
        return None if self.sample_time_fine is None else self.sample_time_fine * SAMPLE_TIME_FINE_NS


_VECTOR_FIELDS = {
    XDI_ACCELERATION: "accel_mps2", XDI_ACCELERATION_HR: "accel_mps2", XDI_RATE_OF_TURN: "gyro_radps",
    XDI_RATE_OF_TURN_HR: "gyro_radps", XDI_MAGNETIC_FIELD: "mag_au", XDI_QUATERNION: "quaternion_wxyz",
    XDI_EULER_ANGLES: "euler_deg", XDI_FREE_ACCELERATION: "free_accel_mps2", XDI_DELTA_V: "delta_v_mps",
    XDI_DELTA_Q: "delta_q_wxyz",
}
_INT_FIELDS = {
    XDI_PACKET_COUNTER: ("packet_counter", ">H"), XDI_SAMPLE_TIME_FINE: ("sample_time_fine", ">I"),
    XDI_SAMPLE_TIME_COARSE: ("sample_time_coarse_s", ">I"), XDI_BARO_PRESSURE: ("pressure_pa", ">I"),
    XDI_STATUS_WORD: ("status_word", ">I"), XDI_STATUS_BYTE: ("status_byte", ">B"),
}


def decode_mtdata2(data: bytes) -> XsensSample:
    """Decode an MTData2 data field. Unknown items are skipped; a malformed known item raises
    :class:`~headrig.errors.ProtocolError` (the caller reports the message invalid)."""
    values: dict[str, object] = {}
    unknown = []
    for xdi, payload in iter_items(data):
        kind = xdi & 0xFFF0
        fmt = xdi & 0x000F
        if kind in _REAL_ITEMS:
            precision = fmt & 0x3
            expected = _REAL_ITEMS[kind] * _PRECISION_SIZE[precision]
            if len(payload) != expected:
                raise ProtocolError(f"MTData2 item {ITEM_NAMES[kind]} (0x{xdi:04X}): expected {expected} "
                                    f"bytes, found {len(payload)}")
            reals = decode_reals(payload, precision)
            if kind == XDI_TEMPERATURE:
                values["temperature_c"] = reals[0]
            elif kind == XDI_ROTATION_MATRIX:
                unknown.append(xdi)  # kept out of the sample; the quaternion carries the same
            else:
                values[_VECTOR_FIELDS[kind]] = reals
            if kind in (XDI_QUATERNION, XDI_EULER_ANGLES, XDI_ROTATION_MATRIX, XDI_FREE_ACCELERATION):
                values["coordinates"] = COORDINATES.get(fmt & 0xC, "ENU")
            values["precision"] = precision
        elif kind in _INT_FIELDS:
            name, fmt_s = _INT_FIELDS[kind]
            if len(payload) != struct.calcsize(fmt_s):
                raise ProtocolError(f"MTData2 item {ITEM_NAMES[kind]} (0x{xdi:04X}): expected "
                                    f"{struct.calcsize(fmt_s)} bytes, found {len(payload)}")
            values[name] = struct.unpack(fmt_s, payload)[0]
        else:
            unknown.append(xdi)
    values["unknown_items"] = tuple(unknown)
    return XsensSample(**values)  # type: ignore[arg-type]


def encode_mtdata2(sample: XsensSample, precision: int | None = None, coordinates: str | None = None,
                   extra_items: Sequence[tuple[int, bytes]] = ()) -> bytes:
    """MTData2 data field for ``sample`` (items in the order an MTi sends them). ``extra_items`` are
    appended raw, e.g. to test that unknown items are skipped."""
    prec = sample.precision if precision is None else precision
    coord = sample.coordinates if coordinates is None else coordinates
    coord_bits = {v: k for k, v in COORDINATES.items()}[coord]
    items: list[tuple[int, bytes]] = []

    def real(kind: int, vals: Sequence[float] | None, with_coord: bool = False) -> None:
        if vals is not None:
            items.append((kind | prec | (coord_bits if with_coord else 0), encode_reals(vals, prec)))

    if sample.packet_counter is not None:
        items.append((XDI_PACKET_COUNTER, struct.pack(">H", sample.packet_counter)))
    if sample.sample_time_fine is not None:
        items.append((XDI_SAMPLE_TIME_FINE, struct.pack(">I", sample.sample_time_fine)))
    if sample.sample_time_coarse_s is not None:
        items.append((XDI_SAMPLE_TIME_COARSE, struct.pack(">I", sample.sample_time_coarse_s)))
    real(XDI_QUATERNION, sample.quaternion_wxyz, True)
    real(XDI_EULER_ANGLES, sample.euler_deg, True)
    real(XDI_ACCELERATION, sample.accel_mps2)
    real(XDI_DELTA_V, sample.delta_v_mps)
    real(XDI_FREE_ACCELERATION, sample.free_accel_mps2, True)
    real(XDI_RATE_OF_TURN, sample.gyro_radps)
    real(XDI_DELTA_Q, sample.delta_q_wxyz)
    real(XDI_MAGNETIC_FIELD, sample.mag_au)
    if sample.temperature_c is not None:
        real(XDI_TEMPERATURE, (sample.temperature_c,))
    if sample.pressure_pa is not None:
        items.append((XDI_BARO_PRESSURE, struct.pack(">I", sample.pressure_pa)))
    if sample.status_byte is not None:
        items.append((XDI_STATUS_BYTE, struct.pack(">B", sample.status_byte)))
    if sample.status_word is not None:
        items.append((XDI_STATUS_WORD, struct.pack(">I", sample.status_word)))
    items.extend(extra_items)
    out = bytearray()
    for xdi, payload in items:
        if len(payload) > 255:
            raise ValueError(f"MTData2 item 0x{xdi:04X} payload of {len(payload)} bytes exceeds 255")
        out += struct.pack(">HB", xdi, len(payload)) + payload
    return bytes(out)


def encode_sample_message(sample: XsensSample, **kwargs: object) -> bytes:
    """A complete MTData2 message (``FA FF 36 ...``) for ``sample``."""
    return encode_message(MID_MTDATA2, encode_mtdata2(sample, **kwargs))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- commands


def output_configuration(items: Sequence[tuple[int, int]]) -> bytes:
    """Data of SetOutputConfiguration: (XDI with format bits, rate Hz; 0xFFFF = every sample)."""
    return b"".join(struct.pack(">HH", xdi, rate) for xdi, rate in items)


def parse_output_configuration(data: bytes) -> list[tuple[int, int]]:
    if len(data) % 4:
        raise ProtocolError(f"OutputConfiguration data must be a multiple of 4 bytes, found {len(data)}")
    return [struct.unpack_from(">HH", data, i) for i in range(0, len(data), 4)]


def imu_output_configuration(rate_hz: int, with_mag: bool = True, with_quaternion: bool = False,
                             precision: int = PRECISION_FLOAT32) -> list[tuple[int, int]]:
    """The outputs headrig asks an MTi for: counter and fine time every sample, accel/gyro (and mag,
    optionally the on-board quaternion) at ``rate_hz``."""
    items = [(XDI_PACKET_COUNTER, 0xFFFF), (XDI_SAMPLE_TIME_FINE, 0xFFFF)]
    if with_quaternion:
        items.append((XDI_QUATERNION | precision, rate_hz))
    items += [(XDI_ACCELERATION | precision, rate_hz), (XDI_RATE_OF_TURN | precision, rate_hz)]
    if with_mag:
        items.append((XDI_MAGNETIC_FIELD | precision, rate_hz))
    items.append((XDI_STATUS_WORD, 0xFFFF))
    return items


GOTO_CONFIG = encode_message(MID_GOTO_CONFIG)
GOTO_MEASUREMENT = encode_message(MID_GOTO_MEASUREMENT)
REQ_DEVICE_ID = encode_message(MID_REQ_DID)
REQ_PRODUCT_CODE = encode_message(MID_REQ_PRODUCT_CODE)
REQ_FW_REV = encode_message(MID_REQ_FW_REV)


def set_output_configuration(items: Sequence[tuple[int, int]]) -> bytes:
    return encode_message(MID_SET_OUTPUT_CONFIGURATION, output_configuration(items))


ERROR_CODES = {
    0x03: "invalid period", 0x04: "invalid message", 0x1E: "timer overflow", 0x20: "invalid baud rate",
    0x21: "invalid parameter", 0x28: "device error",
}


def describe_error(data: bytes) -> str:
    code = data[0] if data else -1
    return f"Xsens error 0x{code:02X} ({ERROR_CODES.get(code, 'unknown')})"


def quaternion_xyzw(wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Xsens' (q0=w, q1, q2, q3) as ROS (x, y, z, w), normalised."""
    w, x, y, z = wxyz
    norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    return (x / norm, y / norm, z / norm, w / norm)
