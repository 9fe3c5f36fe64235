"""Linux input events (``struct input_event``): decode, encode, frame, and turn into key changes. Pure.

The kernel hands ``/dev/input/event*`` readers whole records::

    64-bit ABIs: struct timeval (s64 sec, s64 usec) | u16 type | u16 code | s32 value   = 24 bytes
    32-bit ABIs: struct timeval (s32 sec, s32 usec) | u16 type | u16 code | s32 value   = 16 bytes

(little-endian on x86 and ARM). Events arrive in packets that end with ``EV_SYN/SYN_REPORT``; every
event of a packet carries the same timestamp. A reader that joins a byte stream at an arbitrary offset
(a capture file with junk in front, a resumed pipe) has no sync marker to look for, so the framer locks
on only where a whole packet checks out: plausible records (``usec < 10⁶``, a known type, a code and
value valid for it) with one timestamp, ending in ``SYN_REPORT``. Once locked, records are taken one by
one; an implausible record is reported invalid and the framer looks for the next packet.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from headrig.drivers.imu.framing import Frame, StreamFramer
from headrig.drivers.remote.keycodes import KEY_CODES, KEY_NAMES

EV_SYN, EV_KEY, EV_REL, EV_ABS, EV_MSC, EV_SW = 0x00, 0x01, 0x02, 0x03, 0x04, 0x05
EV_LED, EV_SND, EV_REP, EV_FF, EV_PWR, EV_FF_STATUS = 0x11, 0x12, 0x14, 0x15, 0x16, 0x17
SYN_REPORT, SYN_CONFIG, SYN_MT_REPORT, SYN_DROPPED = 0, 1, 2, 3
MSC_SCAN = 0x04
KEY_RELEASED, KEY_PRESSED, KEY_REPEAT = 0, 1, 2

EVENT_TYPE_NAMES = {EV_SYN: "EV_SYN", EV_KEY: "EV_KEY", EV_REL: "EV_REL", EV_ABS: "EV_ABS", EV_MSC: "EV_MSC",
                    EV_SW: "EV_SW", EV_LED: "EV_LED", EV_SND: "EV_SND", EV_REP: "EV_REP", EV_FF: "EV_FF",
                    EV_PWR: "EV_PWR", EV_FF_STATUS: "EV_FF_STATUS"}
#: highest valid code per type (input-event-codes.h *_MAX)
_CODE_MAX = {EV_SYN: 0x0F, EV_KEY: 0x2FF, EV_REL: 0x0F, EV_ABS: 0x3F, EV_MSC: 0x07, EV_SW: 0x11, EV_LED: 0x0F,
             EV_SND: 0x07, EV_REP: 0x01, EV_FF: 0x7F, EV_PWR: 0xFFFF, EV_FF_STATUS: 0x01}

Layout = Literal["64", "32"]
_STRUCTS = {"64": struct.Struct("<qqHHi"), "32": struct.Struct("<iiHHi")}
#: packets longer than this are not believed when locking on (a remote sends 2-4 events per packet)
MAX_PACKET_EVENTS = 64


def record_size(layout: Layout) -> int:
    return _STRUCTS[layout].size


def key_name(code: int) -> str:
    return KEY_NAMES.get(code, f"KEY_{code:#05x}")


def key_code(name: str) -> int:
    """Code of a key name (aliases such as ``BTN_A`` = ``BTN_SOUTH`` included); raises KeyError."""
    if name in KEY_CODES:
        return KEY_CODES[name]
    if name.startswith("KEY_0x") or name.startswith("BTN_0x"):
        return int(name[4:], 16)
    raise KeyError(name)


@dataclass(frozen=True, slots=True)
class InputEvent:
    """One ``struct input_event``. ``time_ns`` is the kernel's stamp (CLOCK_REALTIME by default,
    CLOCK_MONOTONIC after EVIOCSCLOCKID)."""

    sec: int
    usec: int
    type: int
    code: int
    value: int

    @property
    def time_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.usec * 1000

    @classmethod
    def at(cls, time_ns: int, type: int, code: int, value: int) -> InputEvent:
        """An event stamped ``time_ns`` (rounded down to the microsecond, as the kernel stores it)."""
        sec, rem = divmod(time_ns, 1_000_000_000)
        return cls(sec, rem // 1000, type, code, value)

    @property
    def type_name(self) -> str:
        return EVENT_TYPE_NAMES.get(self.type, f"EV_{self.type:#04x}")

    @property
    def code_name(self) -> str:
        if self.type == EV_KEY:
            return key_name(self.code)
        if self.type == EV_SYN:
            return {SYN_REPORT: "SYN_REPORT", SYN_CONFIG: "SYN_CONFIG", SYN_MT_REPORT: "SYN_MT_REPORT",
                    SYN_DROPPED: "SYN_DROPPED"}.get(self.code, str(self.code))
        if self.type == EV_MSC and self.code == MSC_SCAN:
            return "MSC_SCAN"
        return str(self.code)


def encode_event(event: InputEvent, layout: Layout = "64") -> bytes:
    return _STRUCTS[layout].pack(event.sec, event.usec, event.type, event.code, event.value)


def encode_events(events: Iterable[InputEvent], layout: Layout = "64") -> bytes:
    return b"".join(encode_event(e, layout) for e in events)


def decode_record(raw: bytes | bytearray | memoryview, layout: Layout = "64", offset: int = 0) -> InputEvent:
    sec, usec, etype, code, value = _STRUCTS[layout].unpack_from(raw, offset)
    return InputEvent(sec, usec, etype, code, value)


def key_packet(time_ns: int, code: int, value: int, scan_code: int | None = None) -> list[InputEvent]:
    """The events a keyboard-class device sends for one key change: [MSC_SCAN,] EV_KEY, SYN_REPORT."""
    events = []
    if scan_code is not None:
        events.append(InputEvent.at(time_ns, EV_MSC, MSC_SCAN, scan_code))
    events.append(InputEvent.at(time_ns, EV_KEY, code, value))
    events.append(InputEvent.at(time_ns, EV_SYN, SYN_REPORT, 0))
    return events


def plausibility_error(event: InputEvent) -> str:
    """Why ``event`` cannot be a kernel input event ("" if it can)."""
    if not 0 <= event.usec < 1_000_000:
        return f"usec {event.usec} outside 0..999999"
    if event.sec < 0:
        return f"negative time {event.sec} s"
    code_max = _CODE_MAX.get(event.type)
    if code_max is None:
        return f"unknown event type {event.type:#x}"
    if event.code > code_max:
        return f"{event.type_name} code {event.code:#x} above {code_max:#x}"
    if event.type == EV_KEY and event.value not in (0, 1, 2):
        return f"EV_KEY value {event.value} is not 0, 1 or 2"
    if event.type == EV_SYN and event.code in (SYN_REPORT, SYN_DROPPED) and event.value != 0:
        return f"{event.code_name} with value {event.value}"
    return ""


class InputEventFramer:
    """Incremental framer of input-event records (see the module docstring for how it locks on)."""

    def __init__(self, layout: Layout = "64") -> None:
        if layout not in _STRUCTS:
            raise ValueError(f"input_event layout must be '64' (24-byte records) or '32' (16-byte), found {layout!r}")
        self.layout: Layout = layout
        self.size = record_size(layout)
        self._locked = False
        self._framer = StreamFramer(self._next_frame, max_buffer=1 << 20)

    def _next_frame(self, buf: bytearray, start: int) -> tuple[int, str | None]:
        size = self.size
        if len(buf) - start < size:
            return 0, None
        event = decode_record(buf, self.layout, start)
        if self._locked:
            error = plausibility_error(event)
            if error:
                self._locked = False
                return size, f"input event at a record boundary is not plausible: {error}"
            return size, ""
        # unlocked: the whole packet from here must check out before the first record is believed
        stamp = (event.sec, event.usec)
        pos = start
        for _ in range(MAX_PACKET_EVENTS):
            if len(buf) - pos < size:
                return 0, None
            e = event if pos == start else decode_record(buf, self.layout, pos)
            if plausibility_error(e) or (e.sec, e.usec) != stamp:
                return 1, None
            if e.type == EV_SYN and e.code == SYN_REPORT:
                self._locked = True
                return size, ""
            pos += size
        return 1, None

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        return self._framer.feed(data)

    def flush(self) -> list[Frame]:
        return self._framer.flush()

    @property
    def framer(self) -> StreamFramer:
        return self._framer

    @property
    def locked(self) -> bool:
        return self._locked


@dataclass(frozen=True, slots=True)
class DecodedEvent:
    """An input event with its stream offset; ``valid`` False = an implausible record (not decoded)."""

    event: InputEvent | None
    offset: int
    valid: bool = True
    error: str = ""


class InputEventDecoder:
    """Bytes → :class:`DecodedEvent` s (records whole, split anywhere, or behind junk)."""

    def __init__(self, layout: Layout = "64") -> None:
        self.framer = InputEventFramer(layout)

    def feed(self, data: bytes | bytearray | memoryview) -> list[DecodedEvent]:
        return self._wrap(self.framer.feed(data))

    def flush(self) -> list[DecodedEvent]:
        return self._wrap(self.framer.flush())

    def _wrap(self, frames: list[Frame]) -> list[DecodedEvent]:
        out = []
        for f in frames:
            if f.valid:
                out.append(DecodedEvent(decode_record(f.raw, self.framer.layout), f.offset))
            else:
                out.append(DecodedEvent(None, f.offset, False, f.error))
        return out


# --------------------------------------------------------------------------- key semantics


@dataclass(frozen=True, slots=True)
class KeyChange:
    """A key's state changed in a completed packet (``value`` 1 down, 0 up, 2 autorepeat)."""

    time_ns: int
    code: int
    value: int

    @property
    def name(self) -> str:
        return key_name(self.code)


class KeyTracker:
    """Collects EV_KEY events per packet and releases them at ``SYN_REPORT``.

    After ``SYN_DROPPED`` (the kernel's buffer overflowed) events up to the next ``SYN_REPORT`` are
    discarded and ``needs_resync`` is set: the driver then asks the device for its key state.
    ``state`` is the set of keys held down.
    """

    def __init__(self) -> None:
        self._pending: list[KeyChange] = []
        self._dropping = False
        self.needs_resync = False
        self.state: set[int] = set()
        self.dropped_packets = 0

    def add(self, event: InputEvent) -> list[KeyChange]:
        if event.type == EV_SYN:
            if event.code == SYN_DROPPED:
                self._dropping = True
                self._pending.clear()
                self.dropped_packets += 1
                return []
            if event.code == SYN_REPORT:
                if self._dropping:
                    self._dropping = False
                    self.needs_resync = True
                    return []
                out, self._pending = self._pending, []
                for change in out:
                    if change.value == KEY_PRESSED:
                        self.state.add(change.code)
                    elif change.value == KEY_RELEASED:
                        self.state.discard(change.code)
                return out
            return []
        if event.type == EV_KEY and not self._dropping:
            self._pending.append(KeyChange(event.time_ns, event.code, event.value))
        return []

    def resync(self, keys_down: Iterable[int], time_ns: int) -> list[KeyChange]:
        """Reconcile with the device's actual key state; returns synthetic changes for the differences."""
        down = set(keys_down)
        changes = [KeyChange(time_ns, c, KEY_RELEASED) for c in sorted(self.state - down)]
        changes += [KeyChange(time_ns, c, KEY_PRESSED) for c in sorted(down - self.state)]
        self.state = down
        self.needs_resync = False
        return changes


class KeyDebouncer:
    """Presses of one key closer than ``debounce_ns`` to its previous accepted press are one press.

    A suppressed press's release is suppressed with it; autorepeats pass only while the key is down.
    """

    def __init__(self, debounce_ns: int) -> None:
        self.debounce_ns = max(0, int(debounce_ns))
        self._last_press: dict[int, int] = {}
        self._down: set[int] = set()
        self.suppressed = 0

    def accept(self, change: KeyChange) -> bool:
        code, t = change.code, change.time_ns
        if change.value == KEY_PRESSED:
            if code in self._down:
                return False
            last = self._last_press.get(code)
            if last is not None and t - last < self.debounce_ns:
                self.suppressed += 1
                return False
            self._last_press[code] = t
            self._down.add(code)
            return True
        if change.value == KEY_RELEASED:
            if code not in self._down:
                return False
            self._down.discard(code)
            return True
        return code in self._down  # autorepeat


def parse_key_list(names: Sequence[str]) -> list[int]:
    """Codes of key names; raises ValueError naming the unknown one."""
    out = []
    for n in names:
        try:
            out.append(key_code(n))
        except KeyError:
            raise ValueError(f"unknown key name {n!r} (expected a Linux name such as KEY_VOLUMEUP, BTN_A)") from None
    return out
