"""A simulated Hokuyo URG-04LX that answers SCIP byte-exactly, behind a pyserial URL (``urgtwin://``).

The twin is a state machine driven by explicit time: every method takes ``t_ns``, the twin's true time (the
host clock in real time). It boots in SCIP 1.1 (as a classic URG-04LX does), switches to SCIP 2.0 on
``SCIP2.0``, answers ``VV``/``PP``/``II``/``BM``/``QT``/``RS``/``TM0-2``/``GD``/``GS``/``MD``/``MS``/``SS``/``CR``/
``HS`` with the statuses of the SCIP 2.0 spec, and streams MD/MS at 10 Hz from a *range source*. Its clock
runs ``drift_ppm`` fast with a 24-bit millisecond counter; its motor period is 100 ms of device time off by
``motor_offset_ppm``; its firmware needs ``processing_ns`` after the last step before sending; the USB link
adds the latency of :class:`~headrig.drivers.urg.clocksim.LinkModel`.

Use it three ways:

* **Live, through the real driver.** ``register_twin("front", UrgTwin(source, serial="H0000001"))`` and give
  the driver the URL ``urgtwin://front``. A standalone URL needs no registration:
  ``urgtwin://?serial=H0000002&fast=1`` makes (once per URL) a twin with the built-in :func:`room_source`.
  URL options: ``serial``, ``model``, ``protocol`` (``1.1``/``2.0``: what it boots in), ``drift_ppm``,
  ``counter_start_ms``, ``fast``, ``seed``.
* **Fast mode** (``fast=True``): the twin sends the next scan as soon as the previous one has been read, on a
  virtual clock that advances 100 ms per scan, so minutes of streaming pass in seconds. Stalls and
  disconnects still last real seconds (they exercise the driver's real-time recovery).
* **Offline, in virtual time, no threads** (the scene simulator): the pure encoders —
  :func:`encode_md_reply` (one streamed scan with a given ``timestamp_ms``), :func:`encode_md_ack`,
  :func:`device_counter_ms` — produce the exact bytes a URG-04LX would send; write them to ``/raw/<device>``
  and decode them with :class:`~headrig.drivers.urg.protocol.StreamDecoder` +
  :func:`~headrig.drivers.urg.protocol.laser_scan_from_reply` to get the very LaserScan the live driver
  publishes. Or drive a :class:`UrgTwin` by hand with explicit times (``connect``/``write``/``read``).

``range_source(t_ns) -> int array`` gives the raw value (mm, or an error code < 20) of every step 0..768 of
the scan whose step 0 is at true time ``t_ns``.

Fault injection (:class:`TwinFaults`): per scan, with seeded probabilities, a wrong check character, junk
bytes before the reply, or one dropped byte; at given scan indices, a stall (nothing sent for some seconds),
a disconnect (the port vanishes, then the sensor comes back rebooted: SCIP 1.1, laser off, counter from
0), or an abnormal stream status (``55`` hardware trouble, ``98`` resumed…). Every injected fault is logged
in :attr:`UrgTwin.fault_log`; every scan produced is in :attr:`UrgTwin.sent_scans` (with its fault and
whether the host read it all), so a test can check what a driver published against the truth.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from headrig.drivers.urg.clocksim import LinkModel
from headrig.drivers.urg.protocol import (
    LINE_PAYLOAD,
    TIMESTAMP_MODULUS,
    URG_04LX,
    Geometry,
    ScanRequest,
    cluster_values,
    encode_fields_reply,
    encode_md_ack,
    encode_md_reply,
    encode_reply,
    encode_scan_reply,
    encode_tm1_reply,
)

RangeSource = Callable[[int], np.ndarray]

#: steps 0..768 exist on a URG-04LX (the spec's "step D")
STEP_COUNT = 769
MS_NS = 1_000_000

_VALID_BIT_RATES = (19200, 38400, 57600, 115200, 250000, 500000, 750000)


class TwinUnavailable(Exception):
    """The twin's port is absent (disconnected) or already open."""


class TwinDisconnected(Exception):
    """The connection died (the twin was unplugged)."""


def device_counter_ms(t_ns: int, boot_ns: int = 0, drift_ppm: float = 0.0, counter_start_ms: int = 0) -> int:
    """The URG's 24-bit millisecond counter at true time ``t_ns`` for a sensor booted at ``boot_ns``."""
    device_ns = (t_ns - boot_ns) * (1.0 + drift_ppm * 1e-6)
    return (counter_start_ms + math.floor(device_ns / MS_NS)) % TIMESTAMP_MODULUS


# --------------------------------------------------------------------------- range sources


def room_source(width_mm: float = 5200.0, depth_mm: float = 3800.0, position_mm: tuple[float, float] = (1500.0,
                1100.0), sway_deg: float = 15.0, sway_hz: float = 0.1, door: tuple[float, float] = (1800.0, 2700.0),
                dropout: float = 0.01, noise_mm: float = 8.0, geometry: Geometry = URG_04LX,
                seed: int = 0) -> RangeSource:
    """A scripted scene: a rectangular room seen from a swaying head, with an open door on the far wall
    (beyond it nothing within 5.6 m: code 0) and a few beams lost (codes 7 and 6). Deterministic in ``t``."""
    steps = np.arange(STEP_COUNT)
    base = (steps - geometry.afrt) * geometry.step_angle_rad
    cos_base, sin_base = np.cos(base), np.sin(base)
    px, py = position_mm
    # noise and dropouts from a fixed table, picked by the scan's 100 ms slot (cheap and deterministic)
    rng = np.random.default_rng(seed)
    rows = 257
    noise = rng.normal(0.0, noise_mm, (rows, STEP_COUNT))
    lost = rng.random((rows, STEP_COUNT)) < dropout
    lost_code = np.where(rng.random((rows, STEP_COUNT)) < 0.7, 7, 6)

    def source(t_ns: int) -> np.ndarray:
        t = t_ns / 1e9
        yaw = math.radians(sway_deg) * math.sin(2 * math.pi * sway_hz * t)
        cy, sy = math.cos(yaw), math.sin(yaw)
        dx = cos_base * cy - sin_base * sy
        dy = sin_base * cy + cos_base * sy
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (width_mm - px) / dx, np.where(dx < 0, -px / dx, np.inf))
            ty = np.where(dy > 0, (depth_mm - py) / dy, np.where(dy < 0, -py / dy, np.inf))
        r = np.minimum(tx, ty)
        hit_y = py + r * dy
        through_door = (tx <= ty) & (dx > 0) & (hit_y > door[0]) & (hit_y < door[1])
        row = (t_ns // 100_000_000) % rows
        values = np.clip(np.round(r + noise[row]), 20, 2**18 - 1).astype(np.int64)
        values[through_door | (values > geometry.dmax_mm)] = 0
        return np.where(lost[row], lost_code[row], values)

    return source


class RecordedSource:
    """Replays recorded scans (682 ranges for steps 44..725, e.g. the BreezySLAM logs) one per revolution;
    steps outside the recorded span read as code 19 ("cannot be measured")."""

    def __init__(self, scans: np.ndarray, first_step: int = 44, period_ns: int = 100_000_000) -> None:
        self.scans = np.asarray(scans, dtype=np.int64)
        if self.scans.ndim != 2 or self.scans.shape[0] == 0:
            raise ValueError(f"recorded scans must be a non-empty N x steps array, found shape {self.scans.shape}")
        self.first_step = first_step
        self.period_ns = period_ns

    def __call__(self, t_ns: int) -> np.ndarray:
        k = (t_ns // self.period_ns) % len(self.scans)
        out = np.full(STEP_COUNT, 19, dtype=np.int64)
        out[self.first_step:self.first_step + self.scans.shape[1]] = self.scans[k]
        return out


def load_breezyslam_log(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A BreezySLAM ``exp*.dat`` URG-04LX log: (host timestamps µs, N x 682 ranges mm)."""
    times, scans = [], []
    for line_no, line in enumerate(Path(path).read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) < 24 + 682:
            raise ValueError(f"{path}:{line_no}: expected at least 706 fields, found {len(parts)}")
        times.append(int(parts[0]))
        scans.append([int(v) for v in parts[24:24 + 682]])
    return np.asarray(times, dtype=np.int64), np.asarray(scans, dtype=np.int64)


# --------------------------------------------------------------------------- faults and records


@dataclass(frozen=True)
class TwinFaults:
    """What goes wrong. Rates are per streamed scan (at most one of the three per scan); ``stalls`` and
    ``disconnects`` are ``(scan index, seconds)`` pairs, the index counting every scan the twin produced."""

    bad_checksum_rate: float = 0.0
    junk_rate: float = 0.0
    drop_rate: float = 0.0
    stalls: tuple[tuple[int, float], ...] = ()
    disconnects: tuple[tuple[int, float], ...] = ()
    #: (scan index, status): send that status instead of the scan (e.g. "55" hardware trouble, "98" resumed)
    status_faults: tuple[tuple[int, str], ...] = ()
    seed: int = 0


@dataclass(frozen=True)
class FaultEvent:
    """One injected fault: at which scan, what, and when (``time.monotonic()``)."""

    scan_index: int
    kind: str
    detail: str
    mono_s: float


@dataclass
class SentScan:
    """A scan the twin produced (``values`` as encoded; ``delivered`` once the host read all its bytes)."""

    scan_index: int
    boot: int
    timestamp_ms: int
    step0_ns: int
    values: np.ndarray | None
    fault: str | None = None
    delivered: bool = False


@dataclass
class _Chunk:
    available_ns: int
    data: bytearray
    scan: SentScan | None = None


@dataclass
class _Stream:
    request: ScanRequest
    next_step0_dev_ns: float
    remaining: int | None  # None = until QT
    single: bool = False    # GD/GS


# --------------------------------------------------------------------------- the twin


class UrgTwin:
    """A simulated URG-04LX (see the module docstring)."""

    def __init__(
        self,
        range_source: RangeSource | None = None,
        serial: str = "H0000001",
        model: str = "URG-04LX",
        faults: TwinFaults | None = None,
        *,
        firmware: str = "3.4.03(17/Dec./2012)",
        boot_protocol: str = "1.1",
        drift_ppm: float = 0.0,
        counter_start_ms: int = 0,
        fast: bool = False,
        motor_offset_ppm: float = 300.0,
        processing_ns: int = 2_500_000,
        link: LinkModel | None = None,
        geometry: Geometry = URG_04LX,
        seed: int = 0,
        record: bool = True,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        if boot_protocol not in ("1.1", "2.0"):
            raise ValueError(f"boot_protocol must be '1.1' or '2.0', found {boot_protocol!r}")
        self.range_source = range_source or room_source(seed=seed)
        self.serial = serial
        self.model = model
        self.faults = faults or TwinFaults()
        self.firmware = firmware
        self.boot_protocol = boot_protocol
        self.drift_ppm = drift_ppm
        self.counter_start_ms = counter_start_ms
        self.fast = fast
        self.motor_offset_ppm = motor_offset_ppm
        self.processing_ns = processing_ns
        self.link = link or LinkModel()
        self.geometry = geometry
        self.record = record
        self.clock = clock
        self._rng = np.random.default_rng(seed)
        self._fault_rng = np.random.default_rng(self.faults.seed)
        self._stalls = dict(self.faults.stalls)
        self._disconnects = dict(self.faults.disconnects)
        self._status_faults = dict(self.faults.status_faults)
        self.lock = threading.RLock()
        self.fault_log: list[FaultEvent] = []
        self.sent_scans: list[SentScan] = []
        #: (time.monotonic(), time.time_ns()) at which the twin came back after each disconnect
        self.back_online: list[tuple[float, int]] = []
        self.commands: list[tuple[int, str]] = []
        self.boots = 0
        self.scan_index = 0
        self._conn_seq = 0
        self._conn: int | None = None
        self._offline_until_mono = 0.0
        self._stalled_until_mono = 0.0
        self._vt = clock()  # virtual time in fast mode
        self._boot(clock())

    # ------------------------------------------------------------------ state

    def _boot(self, t_ns: int) -> None:
        self.boots += 1
        self.boot_ns = t_ns
        self.protocol = self.boot_protocol
        self.laser_on = False
        self.tm_mode = False
        self.high_sensitivity = False
        self.bit_rate = 19200
        self._stream: _Stream | None = None
        self._out: deque[_Chunk] = deque()
        self._in = bytearray()
        self._last_available = 0
        self._last_command_ns = 0
        self._motor_phase_dev_ns = float(self._rng.uniform(0, self.geometry.scan_period_ns))

    @property
    def streaming(self) -> bool:
        return self._stream is not None and not self._stream.single

    def _now(self, t_ns: int) -> int:
        return self._vt if self.fast else t_ns

    def device_ns(self, t_ns: int) -> float:
        """Continuous device time (ns since the counter's zero) at true time ``t_ns``."""
        return self.counter_start_ms * MS_NS + (t_ns - self.boot_ns) * (1.0 + self.drift_ppm * 1e-6)

    def true_ns(self, device_ns: float) -> int:
        return round(self.boot_ns + (device_ns - self.counter_start_ms * MS_NS) / (1.0 + self.drift_ppm * 1e-6))

    def counter_ms(self, t_ns: int) -> int:
        return math.floor(self.device_ns(t_ns) / MS_NS) % TIMESTAMP_MODULUS

    @property
    def motor_period_dev_ns(self) -> float:
        return self.geometry.scan_period_ns * (1.0 + self.motor_offset_ppm * 1e-6)

    def _next_step0_dev(self, after_dev_ns: float) -> float:
        p = self.motor_period_dev_ns
        k = math.floor((after_dev_ns - self._motor_phase_dev_ns) / p) + 1
        return self._motor_phase_dev_ns + k * p

    # ------------------------------------------------------------------ connection (the serial port)

    @property
    def online(self) -> bool:
        return time.monotonic() >= self._offline_until_mono

    def connect(self, t_ns: int | None = None) -> int:
        """Open the port: a connection id. Raises TwinUnavailable if unplugged or already open."""
        with self.lock:
            t = self.clock() if t_ns is None else t_ns
            self._check_back_online(t)
            if not self.online:
                raise TwinUnavailable(f"URG twin {self.serial} is unplugged")
            if self._conn is not None:
                raise TwinUnavailable(f"URG twin {self.serial} is already open")
            self._conn_seq += 1
            self._conn = self._conn_seq
            self._in.clear()
            return self._conn

    def close(self, conn: int) -> None:
        """Close the port (what the host had not read is lost with it)."""
        with self.lock:
            if self._conn == conn:
                self._conn = None
                self._in.clear()
                self._out.clear()

    def _check(self, conn: int, t_ns: int) -> None:
        self._check_back_online(t_ns)
        if self._conn != conn:
            raise TwinDisconnected(f"URG twin {self.serial}: the device went away (connection {conn} is gone)")

    def _check_back_online(self, t_ns: int) -> None:
        if self._offline_until_mono and time.monotonic() >= self._offline_until_mono:
            self._offline_until_mono = 0.0
            self.back_online.append((time.monotonic(), time.time_ns()))
            if self.fast:
                self._vt = max(self._vt, t_ns)
            self._boot(self._now(t_ns) if not self.fast else self._vt)

    def _unplug(self, seconds: float) -> None:
        self._offline_until_mono = time.monotonic() + seconds
        self._conn = None
        self._out.clear()
        self._in.clear()
        self._stream = None

    # ------------------------------------------------------------------ host side I/O

    def write(self, conn: int, data: bytes, t_ns: int | None = None) -> int:
        """Bytes from the host; complete command lines are executed."""
        with self.lock:
            t = self.clock() if t_ns is None else t_ns
            self._check(conn, t)
            self._in += data
            if time.monotonic() < self._stalled_until_mono:
                return len(data)
            self._run_commands(t)
            return len(data)

    def read(self, conn: int, max_bytes: int, t_ns: int | None = None) -> bytes:
        """Bytes the host can read now (at most ``max_bytes``)."""
        with self.lock:
            t = self.clock() if t_ns is None else t_ns
            self._check(conn, t)
            self._advance(t)
            self._check(conn, t)
            out = bytearray()
            while self._out and len(out) < max_bytes and self._out[0].available_ns <= self._now(t):
                chunk = self._out[0]
                take = min(max_bytes - len(out), len(chunk.data))
                out += chunk.data[:take]
                del chunk.data[:take]
                if not chunk.data:
                    self._out.popleft()
                    if chunk.scan is not None:
                        chunk.scan.delivered = True
            return bytes(out)

    def available(self, conn: int, t_ns: int | None = None) -> int:
        """How many bytes :meth:`read` would return now."""
        with self.lock:
            t = self.clock() if t_ns is None else t_ns
            self._check(conn, t)
            self._advance(t)
            self._check(conn, t)
            n = 0
            for chunk in self._out:
                if chunk.available_ns > self._now(t):
                    break
                n += len(chunk.data)
            return n

    def discard_output(self, conn: int, t_ns: int | None = None) -> None:
        """The host flushed its input buffer: bytes already delivered to it are gone."""
        with self.lock:
            t = self.clock() if t_ns is None else t_ns
            self._check(conn, t)
            self._advance(t)
            while self._out and self._out[0].available_ns <= self._now(t):
                self._out.popleft()

    def next_event_ns(self, conn: int, t_ns: int | None = None) -> int | None:
        """Host time at which more bytes become available (None: nothing scheduled)."""
        with self.lock:
            t = self.clock() if t_ns is None else t_ns
            if self.fast:
                return t + 1_000_000 if (self._out or self._stream) else None
            candidates = []
            if self._out:
                candidates.append(self._out[0].available_ns)
            if self._stream is not None:
                candidates.append(self._scan_available_ns(self._stream))
            return min(candidates) if candidates else None

    # ------------------------------------------------------------------ time passing

    def _advance(self, t_ns: int) -> None:
        mono = time.monotonic()
        if mono < self._stalled_until_mono:
            return
        if self._in:
            self._run_commands(t_ns)
        if self.fast:
            # flow-controlled: the next scan as soon as the previous one is out
            while self._stream is not None and not self._out and self._conn is not None:
                self._vt = max(self._vt, self._scan_available_ns(self._stream))
                self._emit_scan(self._stream, self._vt)
                if mono < self._stalled_until_mono:
                    return
            return
        while self._stream is not None and self._scan_available_ns(self._stream) <= t_ns:
            self._emit_scan(self._stream, t_ns)
            if time.monotonic() < self._stalled_until_mono or self._conn is None:
                return

    def _scan_available_ns(self, stream: _Stream) -> int:
        step0 = self.true_ns(stream.next_step0_dev_ns)
        return step0 + self._delivery_ns(stream.request)

    def _delivery_ns(self, request: ScanRequest) -> int:
        nbytes = request.n_values * request.width
        nbytes += math.ceil(nbytes / LINE_PAYLOAD) * 2 + 30
        return int((request.last_step + 1) * self.geometry.step_period_ns + self.processing_ns
                   + nbytes / self.link.link_bytes_per_s * 1e9)

    def _schedule(self, data: bytes, t_ns: int, scan: SentScan | None = None) -> None:
        """Queue bytes that leave the sensor at ``t_ns``; they reach the host after the USB latency."""
        if self.fast:
            at = self._vt
        else:
            at = max(t_ns + int(self.link.delay(self._rng)), self._last_available)
        self._last_available = at
        self._out.append(_Chunk(at, bytearray(data), scan))

    def _emit_scan(self, stream: _Stream, t_ns: int) -> None:
        index = self.scan_index
        self.scan_index += 1
        mono = time.monotonic()
        step0_dev = stream.next_step0_dev_ns
        # skip-scan: the next transmitted revolution is (skip + 1) periods later
        stream.next_step0_dev_ns = step0_dev + self.motor_period_dev_ns * (stream.request.skip + 1)
        if index in self._disconnects:
            seconds = self._disconnects[index]
            self.fault_log.append(FaultEvent(index, "disconnect", f"unplugged for {seconds:.2f} s", mono))
            self._unplug(seconds)
            return
        if index in self._stalls:
            seconds = self._stalls[index]
            self.fault_log.append(FaultEvent(index, "stall", f"silent for {seconds:.2f} s", mono))
            self._stalled_until_mono = mono + seconds
            stream.next_step0_dev_ns = self._next_step0_dev(step0_dev + seconds * 1e9)
            if self.fast:
                self._vt += int(seconds * 1e9)
            return
        req = stream.request
        step0_true = self.true_ns(step0_dev)
        leaves_ns = step0_true + self._delivery_ns(req)
        if index in self._status_faults:
            status = self._status_faults[index]
            self.fault_log.append(FaultEvent(index, "status", f"status {status} instead of scan data", mono))
            remaining = 0 if stream.remaining is None else stream.remaining
            self._schedule(encode_reply(req.echo(remaining), status), leaves_ns)
            return
        raw = np.asarray(self.range_source(step0_true), dtype=np.int64)
        if raw.shape != (STEP_COUNT,):
            raise ValueError(f"range source must give {STEP_COUNT} values (steps 0..768), found {raw.shape}")
        values = cluster_values(raw, req.first_step, req.last_step, req.cluster)
        if req.width == 2:
            values = np.minimum(values, 4095)
        ts = math.floor(step0_dev / MS_NS) % TIMESTAMP_MODULUS
        if stream.single:
            data = encode_scan_reply(req, ts, values)
            self._stream = None
        else:
            remaining = 0 if stream.remaining is None else stream.remaining - 1
            data = encode_scan_reply(req, ts, values, "99", remaining)
            if stream.remaining is not None:
                stream.remaining -= 1
                if stream.remaining <= 0:
                    self._stream = None
                    self.laser_on = False
        data, fault = self._inject(index, data, mono)
        scan = SentScan(index, self.boots, ts, step0_true, values.astype(np.int32) if self.record else None,
                        fault)
        if self.record:
            self.sent_scans.append(scan)
        self._schedule(data, leaves_ns, scan)

    def _inject(self, index: int, data: bytes, mono: float) -> tuple[bytes, str | None]:
        f = self.faults
        u = float(self._fault_rng.random())
        rng = self._fault_rng
        if u < f.bad_checksum_rate:
            lines = data.split(b"\n")
            # data lines start after echo, status and timestamp
            candidates = [i for i in range(3, len(lines)) if len(lines[i]) >= 2]
            i = int(rng.choice(candidates))
            line = bytearray(lines[i])
            good = line[-1]
            line[-1] = 0x30 + (good - 0x30 + int(rng.integers(1, 64))) % 64
            lines[i] = bytes(line)
            self.fault_log.append(FaultEvent(index, "bad_checksum", f"data line {i - 3}: {chr(good)!r} -> "
                                             f"{chr(line[-1])!r}", mono))
            return b"\n".join(lines), "bad_checksum"
        u -= f.bad_checksum_rate
        if u < f.junk_rate:
            junk = rng.integers(0, 256, int(rng.integers(1, 40))).astype(np.uint8).tobytes()
            self.fault_log.append(FaultEvent(index, "junk", f"{len(junk)} junk bytes before the reply", mono))
            return junk + data, "junk"
        u -= f.junk_rate
        if u < f.drop_rate:
            pos = int(rng.integers(0, len(data)))
            self.fault_log.append(FaultEvent(index, "drop", f"byte {pos} of {len(data)} "
                                             f"({data[pos:pos + 1]!r}) dropped", mono))
            return data[:pos] + data[pos + 1:], "drop"
        return data, None

    # ------------------------------------------------------------------ commands

    def _run_commands(self, t_ns: int) -> None:
        while True:
            cut = -1
            for i, b in enumerate(self._in):
                if b in (0x0A, 0x0D):
                    cut = i
                    break
            if cut < 0:
                return
            line = bytes(self._in[:cut])
            end = cut + 1
            if self._in[cut] == 0x0D and end < len(self._in) and self._in[end] == 0x0A:
                end += 1
            del self._in[:end]
            if line:
                if self.fast:
                    self._vt += 1_000_000
                self.commands.append((t_ns, line.decode("latin-1")))
                if self.fast:
                    at = self._vt
                else:
                    # the command reaches the sensor in a later USB frame
                    at = max(t_ns + int(self._rng.uniform(0, self.link.frame_ns)) + 50_000, self._last_command_ns)
                    self._last_command_ns = at
                self._command(line.decode("latin-1"), at)

    def _reply(self, data: bytes, t_ns: int) -> None:
        self._schedule(data, t_ns + 200_000)

    def _command(self, line: str, t_ns: int) -> None:
        if self.protocol == "1.1":
            self._command_scip1(line, t_ns)
        else:
            self._command_scip2(line, t_ns)

    def _command_scip1(self, line: str, t_ns: int) -> None:
        def reply(status: str, body: bytes = b"") -> None:
            self._reply(line.encode("latin-1") + b"\n" + status.encode() + b"\n" + body + b"\n", t_ns)

        if line == "SCIP2.0":
            self.protocol = "2.0"
            reply("0")
        elif line == "V":
            body = "".join(f"{k}:{v}\n" for k, v in (
                ("VEND", "Hokuyo Automatic Co.,Ltd."), ("PROD", f"SOKUIKI Sensor {self.model}"),
                ("FIRM", self.firmware), ("PROT", "SCIP 1.1"), ("SERI", self.serial)))
            reply("0", body.encode())
        elif line in ("L0", "L1"):
            self.laser_on = line == "L1"
            reply("0")
        else:
            reply("E")

    def _command_scip2(self, line: str, t_ns: int) -> None:
        body, _, tag = line.partition(";")

        def reply(status: str, payload: bytes = b"") -> None:
            self._reply(encode_reply(line, status, payload), t_ns)

        if len(tag) > 16:
            return reply("0G")
        if any(not (c.isalnum() or c in " ._+@") for c in tag):
            return reply("0H")
        if self.tm_mode and not body.startswith("TM"):
            return reply("0E")
        if body == "SCIP2.0":
            return reply("0E")
        code, args = body[:2], body[2:]
        if code == "VV" and not args:
            return self._reply(encode_fields_reply(line, [
                ("VEND", "Hokuyo Automatic Co.,Ltd."), ("PROD", f"SOKUIKI Sensor {self.model}"),
                ("FIRM", self.firmware), ("PROT", "SCIP 2.0"), ("SERI", self.serial)]), t_ns)
        if code == "PP" and not args:
            return self._reply(encode_fields_reply(line, self.geometry.pp_fields()), t_ns)
        if code == "II" and not args:
            return self._reply(encode_fields_reply(line, [
                ("MODL", f"{self.model}(Hokuyo Automatic Co.,Ltd.)"), ("LASR", "ON" if self.laser_on else "OFF"),
                ("SCSP", "Initial(600[rpm])<-Default setting by user"),
                ("MESM", "Measuring by Normal Mode" if self.streaming else "IDLE"),
                ("SBPS", f"{self.bit_rate}[bps]<-Default setting by user"),
                ("TIME", f"{self.counter_ms(t_ns):06X}"), ("STAT", "Sensor works well.")]), t_ns)
        if code == "BM" and not args:
            if self.laser_on:
                return reply("02")
            self.laser_on = True
            return reply("00")
        if code in ("QT", "RS") and not args:
            self._stream = None
            self.laser_on = False
            if code == "RS":
                self.high_sensitivity = False
            return reply("00")
        if code == "TM":
            if args == "0":
                if self.tm_mode:
                    return reply("02")
                self.tm_mode = True
                self._stream = None
                self.laser_on = False
                return reply("00")
            if args == "1":
                if not self.tm_mode:
                    return reply("04")
                return self._reply(encode_tm1_reply(self.counter_ms(t_ns), tag), t_ns)
            if args == "2":
                if not self.tm_mode:
                    return reply("03")
                self.tm_mode = False
                return reply("00")
            return reply("01")
        if code in ("MD", "MS", "GD", "GS"):
            return self._scan_command(line, code, args, tag, t_ns)
        if code == "SS":
            if len(args) != 6 or not args.isdigit():
                return reply("01")
            rate = int(args)
            if rate not in _VALID_BIT_RATES:
                return reply("02")
            if rate == self.bit_rate:
                return reply("03")
            self.bit_rate = rate
            return reply("00")
        if code == "CR":
            if len(args) != 2 or not args.isdigit():
                return reply("01")
            if not (int(args) <= 10 or int(args) == 99):
                return reply("02")
            return reply("00")
        if code == "HS":
            if args not in ("0", "1"):
                return reply("01")
            if self.high_sensitivity == (args == "1"):
                return reply("02")
            self.high_sensitivity = args == "1"
            return reply("00")
        return reply("0E")

    def _scan_command(self, line: str, code: str, args: str, tag: str, t_ns: int) -> None:
        def reply(status: str) -> None:
            self._reply(encode_reply(line, status), t_ns)

        streaming = code[0] == "M"
        need = 13 if streaming else 10
        if len(args) < need:
            return reply("0C")
        fields = [(args[0:4], "01"), (args[4:8], "02"), (args[8:10], "03")]
        if streaming:
            fields += [(args[10:11], "06"), (args[11:13], "07")]
        for text, status in fields:
            if not text.isdigit():
                return reply(status)
        if len(args) > need:
            return reply("0C")
        first, last, cluster = int(args[0:4]), int(args[4:8]), int(args[8:10])
        if last >= STEP_COUNT:
            return reply("04")
        if last < first:
            return reply("05")
        if not streaming and not self.laser_on:
            return reply("10")
        skip = int(args[10:11]) if streaming else 0
        count = int(args[11:13]) if streaming else 0
        request = ScanRequest(code, first, last, cluster, skip, count, tag)
        if streaming:
            self.laser_on = True
            self._reply(encode_md_ack(request), t_ns)
        start_dev = self.device_ns(t_ns) + 2 * MS_NS
        self._stream = _Stream(request, self._next_step0_dev(start_dev), count or None, single=not streaming)
        if not streaming:
            # GD: the reply follows the next revolution (no ack)
            return


# --------------------------------------------------------------------------- URL registry

_TWINS: dict[str, UrgTwin] = {}
_STANDALONE: dict[str, UrgTwin] = {}
_REGISTRY_LOCK = threading.Lock()
URL_SCHEME = "urgtwin"


def register_twin(name: str, twin: UrgTwin) -> str:
    """Make ``twin`` reachable as ``urgtwin://<name>``; returns the URL."""
    if not name or "/" in name or "?" in name:
        raise ValueError(f"twin names are non-empty and hold no '/' or '?', found {name!r}")
    with _REGISTRY_LOCK:
        _TWINS[name] = twin
    return f"{URL_SCHEME}://{name}"


def unregister_twin(name: str) -> None:
    with _REGISTRY_LOCK:
        _TWINS.pop(name, None)


def registered_twins() -> dict[str, UrgTwin]:
    with _REGISTRY_LOCK:
        return dict(_TWINS)


def twin_for_url(url: str) -> UrgTwin:
    """The twin an ``urgtwin://`` URL means (standalone URLs create theirs on first use)."""
    from urllib.parse import parse_qs, urlsplit

    parts = urlsplit(url)
    if parts.scheme.lower() != URL_SCHEME:
        raise ValueError(f"expected an {URL_SCHEME}:// URL, found {url!r}")
    name = parts.netloc
    with _REGISTRY_LOCK:
        if name:
            twin = _TWINS.get(name)
            if twin is None:
                known = ", ".join(sorted(_TWINS)) or "none"
                raise TwinUnavailable(f"no URG twin registered as {name!r} (registered: {known})")
            return twin
        twin = _STANDALONE.get(url)
        if twin is not None:
            return twin
        opts = {k: v[-1] for k, v in parse_qs(parts.query).items()}
        known_opts = {"serial", "model", "protocol", "drift_ppm", "counter_start_ms", "fast", "seed"}
        unknown = sorted(set(opts) - known_opts)
        if unknown:
            raise ValueError(f"{url}: unknown option {unknown[0]!r} (known: {', '.join(sorted(known_opts))})")
        seed = int(opts.get("seed", "0"))
        twin = UrgTwin(room_source(seed=seed), serial=opts.get("serial", "H0000001"),
                       model=opts.get("model", "URG-04LX"), boot_protocol=opts.get("protocol", "1.1"),
                       drift_ppm=float(opts.get("drift_ppm", "0")),
                       counter_start_ms=int(opts.get("counter_start_ms", "0")),
                       fast=opts.get("fast", "0").lower() in ("1", "true", "yes"), seed=seed)
        _STANDALONE[url] = twin
        return twin


def matching_twin_urls(pattern: str) -> list[str]:
    """``urgtwin://`` URLs of registered twins whose name matches an fnmatch pattern (``urgtwin://port*``)."""
    import fnmatch
    from urllib.parse import urlsplit

    name_pattern = urlsplit(pattern).netloc
    with _REGISTRY_LOCK:
        return [f"{URL_SCHEME}://{n}" for n in sorted(_TWINS) if fnmatch.fnmatchcase(n, name_pattern)]


def install_url_handler() -> None:
    """Let ``serial.serial_for_url`` open ``urgtwin://`` URLs (idempotent)."""
    import serial

    package = "headrig.drivers.urg.urlhandler"
    if package not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(package)


install_url_handler()

__all__ = [
    "FaultEvent", "RecordedSource", "SentScan", "TwinDisconnected", "TwinFaults", "TwinUnavailable", "UrgTwin",
    "device_counter_ms", "encode_md_ack", "encode_md_reply", "install_url_handler", "load_breezyslam_log",
    "matching_twin_urls", "register_twin", "registered_twins", "room_source", "twin_for_url", "unregister_twin",
]
