"""The URG device (kind ``urg``): a Hokuyo URG-04LX on a pyserial URL, streaming MD scans onto the bus.

Bring-up, as urg_library's ``connect_urg_device`` does and then some:

1. open the URL (``/dev/ttyACM0``, ``/dev/serial/by-id/...``, a glob such as ``/dev/ttyACM*``, ``socket://``
   for Ethernet models, ``urgtwin://`` for the simulated twin), flush;
2. ``QT``: ``00P`` = SCIP 2.0; a one-character status = SCIP 1.1, so send ``SCIP2.0``; ``0Ee`` = stuck in
   time-adjust mode, so send ``TM2``; streamed data before the answer is drained;
3. ``VV``: identity. With option ``serial`` set, a unit with another serial number is released and the next
   candidate port is tried, so two identical units map to the right frames whatever order they enumerate in
   (USB serial numbers of URGs are often ``0``, so ``/dev/serial/by-id`` names do not tell them apart);
4. ``PP`` (geometry), ``II`` (status, for diagnostics);
5. a ``TM0`` / n × ``TM1`` / ``TM2`` burst for the clock offset (see :mod:`.timing`);
6. ``BM`` (laser on), then ``MD`` (``MS`` with ``encoding = 2``) streaming until ``QT``.

Every reply that fails a check is counted and dropped, never published; a stream that goes quiet for
``stall_timeout_s`` (default 16 scan periods) or a vanished port closes the device, and the base class
reopens it with capped backoff (other devices are not affected). ``QT`` is sent on stop.

Topics: ``/laser/<x>/scan`` for a device named ``laser_<x>`` (else ``/laser/<name>/scan``; option ``topic``),
``/time_sync/<name>`` (TimeSync pairs: ``<name>:scan`` = counter vs arrival, ``<name>:tm`` = TM exchanges),
``/raw/<name>`` and ``/raw/<name>/tx`` (the bytes both ways, so a log can be decoded again).
"""

from __future__ import annotations

import contextlib
import glob
import logging
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Any, ClassVar
from urllib.parse import urlsplit

import serial

from headrig.clock import monotonic_ns, now_ns
from headrig.config import DeviceConfig
from headrig.device import Device
from headrig.errors import ConfigError, DeviceDisconnectedError, DeviceError, DeviceOpenError, ProtocolError
from headrig.messages import DIAG_ERROR, DiagnosticStatus, TimeSync

from .protocol import (
    Geometry,
    Reply,
    ScanRequest,
    StreamDecoder,
    cmd_bm,
    cmd_ii,
    cmd_pp,
    cmd_qt,
    cmd_scip2,
    cmd_tm,
    cmd_vv,
    laser_scan_from_reply,
    status_is_hardware_fault,
    status_meaning,
)
from .timing import MS_NS, TmExchange, UrgClock, nominal_delivery_latency_ns
from .twin import install_url_handler, matching_twin_urls

log = logging.getLogger(__name__)

install_url_handler()

# which device holds which port, and where each serial number was last found (process-wide)
_CLAIMS: dict[str, str] = {}
_LAST_SEEN: dict[str, str] = {}
_CLAIMS_LOCK = threading.Lock()


@dataclass(frozen=True)
class UrgOptions:
    """``[[device]] options`` of a ``urg`` device.

    * ``serial``: the SERI of the unit this entry means (e.g. ``"H1620274"``); empty = whatever answers at
      ``url``. Set it on both entries of a two-laser rig.
    * ``alternate_urls``: more ports (or globs) to look for ``serial`` on, after ``url``.
    * ``topic``: scan topic (default ``/laser/<x>/scan`` for a device named ``laser_<x>``).
    * ``baudrate``: for RS-232 units (USB-CDC ignores it).
    * ``first_step`` / ``last_step``: -1 = the sensor's AMIN / AMAX (44 / 725 on a URG-04LX).
    * ``cluster`` (1-99), ``skip`` (0-9, scans dropped between transmitted ones), ``encoding`` (3 = MD,
      2 = MS: half the bytes, ranges saturate at 4095 mm).
    * ``time_sync_exchanges``: TM1 exchanges at each connect (0 = no TM; the clock then uses a nominal
      delivery delay).
    * ``reply_timeout_s``: how long to wait for an answer during bring-up.
    * ``stall_timeout_s``: no valid scan for this long = reconnect (0 = 16 scan periods, at least 1 s).
    * ``publish_time_sync``, ``record_raw``: publish ``/time_sync/<name>`` and ``/raw/<name>``.
    * ``clock_window``: scans kept for the offset + drift fit (3000 = 5 min at 10 Hz).
    """

    serial: str = ""
    alternate_urls: tuple[str, ...] = ()
    topic: str = ""
    baudrate: int = 115200
    first_step: int = -1
    last_step: int = -1
    cluster: int = 1
    skip: int = 0
    encoding: int = 3
    time_sync_exchanges: int = 20
    reply_timeout_s: float = 1.0
    stall_timeout_s: float = 0.0
    publish_time_sync: bool = True
    record_raw: bool = True
    clock_window: int = 3000


class _WrongUnit(Exception):
    def __init__(self, serial_number: str) -> None:
        super().__init__(serial_number)
        self.serial_number = serial_number


def default_topic(device_name: str) -> str:
    """``laser_horizontal`` → ``/laser/horizontal/scan``; anything else → ``/laser/<name>/scan``."""
    if device_name.startswith("laser_") and len(device_name) > len("laser_"):
        return f"/laser/{device_name[len('laser_'):]}/scan"
    return f"/laser/{device_name}/scan"


def candidate_urls(url: str, alternates: tuple[str, ...] = ()) -> list[str]:
    """The ports a device entry may mean: ``url`` then ``alternates``, globs expanded (``/dev/ttyACM*``,
    ``urgtwin://port*``), duplicates removed."""
    out: list[str] = []
    for u in (url, *alternates):
        if not u:
            continue
        if u.lower().startswith("urgtwin://"):
            # only the twin's name may be a pattern ('?' starts the standalone twin's options)
            name = urlsplit(u).netloc
            out += matching_twin_urls(u) if any(c in name for c in "*[") else [u]
        elif "://" not in u and any(c in u for c in "*?["):
            out += sorted(glob.glob(u))
        else:
            out.append(u)
    return list(dict.fromkeys(out))


class UrgDevice(Device):
    """A Hokuyo URG range finder over SCIP 2.0 (see the module docstring)."""

    kind: ClassVar[str] = "urg"
    Options: ClassVar[type | None] = UrgOptions

    @staticmethod
    def check_config(dev: DeviceConfig, options: UrgOptions, where: str) -> None:
        if not dev.url and not options.alternate_urls:
            raise ConfigError(f"{where}: a urg device needs a url (e.g. '/dev/ttyACM0' or 'urgtwin://front')")
        if not 0 <= options.cluster <= 99:
            raise ConfigError(f"{where}: options.cluster must be 0..99, found {options.cluster}")
        if not 0 <= options.skip <= 9:
            raise ConfigError(f"{where}: options.skip must be 0..9, found {options.skip}")
        if options.encoding not in (2, 3):
            raise ConfigError(f"{where}: options.encoding must be 3 (MD) or 2 (MS), found {options.encoding}")
        for key in ("first_step", "last_step"):
            value = getattr(options, key)
            if not -1 <= value <= 9999:
                raise ConfigError(f"{where}: options.{key} must be -1 (sensor default) or a step, found {value}")
        if options.first_step >= 0 and options.last_step >= 0 and options.last_step < options.first_step:
            raise ConfigError(f"{where}: options.last_step {options.last_step} < first_step {options.first_step}")
        if not 0 <= options.time_sync_exchanges <= 1000:
            raise ConfigError(f"{where}: options.time_sync_exchanges must be 0..1000")
        if options.reply_timeout_s <= 0 or options.stall_timeout_s < 0:
            raise ConfigError(f"{where}: options.reply_timeout_s must be > 0 and stall_timeout_s >= 0")
        if options.clock_window < 10:
            raise ConfigError(f"{where}: options.clock_window must be >= 10, found {options.clock_window}")
        if options.serial and not options.serial.isprintable():
            raise ConfigError(f"{where}: options.serial {options.serial!r} is not printable text")

    def __init__(self, config: DeviceConfig, bus: Any, options: Any = None) -> None:
        super().__init__(config, bus, options)
        opts: UrgOptions = self.options
        self.topic = opts.topic or default_topic(self.name)
        self.time_sync_topic = f"/time_sync/{self.name}"
        self.counters: Counter[str] = Counter()
        self.identity: dict[str, str] = {}
        self.status_fields: dict[str, str] = {}
        self.geometry: Geometry | None = None
        self.request: ScanRequest | None = None
        self.url_in_use = ""
        self.switched_from_scip1 = 0
        self.hardware_fault = ""
        self._port: Any = None
        self._claimed: str | None = None
        self._decoder = StreamDecoder()
        self._clock: UrgClock | None = None
        self._seq = 0
        self._last_scan_mono = 0
        self._stall_ns = 0
        self._junk_runs_seen = 0
        self._streamed_this_connection = False
        self._warned_unpinned = False
        self.last_scan_stamp_ns = 0

    # ------------------------------------------------------------------ transport

    def _open_port(self, url: str) -> Any:
        try:
            return serial.serial_for_url(url, baudrate=self.options.baudrate, timeout=0.05, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceOpenError(f"cannot open {url}: {exc}") from exc

    def _write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnectedError(f"write to {self.url_in_use} failed: {exc}") from exc
        if self.options.record_raw:
            self.emit_raw(data, now_ns(), "tx")

    def _read(self) -> tuple[bytes, int]:
        """What the port has (waits up to its 50 ms timeout for the first byte), with its arrival time."""
        try:
            waiting = self._port.in_waiting
            data = self._port.read(max(1, min(waiting, 1 << 16)))
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnectedError(f"read from {self.url_in_use} failed: {exc}") from exc
        arrival = now_ns()
        if data and self.options.record_raw:
            self.emit_raw(data, arrival)
        return data, arrival

    def _feed(self, data: bytes) -> list[Reply]:
        replies = self._decoder.feed(data)
        c = self._decoder.counters
        while self._junk_runs_seen < c.junk_runs:
            self._junk_runs_seen += 1
            self.count_error("junk", f"skipped junk bytes between replies ({c.junk_bytes} junk bytes so far)")
        return replies

    def _transact(self, command: bytes, what: str | None = None) -> tuple[Reply, int, int]:
        """Send a command and wait for the reply that echoes it; returns (reply, host send ns, arrival ns).
        Other replies met on the way (a stream still running, stale answers) are drained."""
        echo = command.rstrip(b"\r\n").decode("ascii")
        sent = now_ns()
        self._write(command)
        deadline = monotonic_ns() + int(self.options.reply_timeout_s * 1e9)
        while monotonic_ns() < deadline:
            if self.stopping:
                raise DeviceOpenError(f"stopped while waiting for {echo!r}")
            data, arrival = self._read()
            for reply in self._feed(data):
                if reply.echo.text == echo:
                    return reply, sent, arrival
                self.counters["drained_replies"] += 1
        raise DeviceOpenError(
            f"no answer to {what or echo!r} within {self.options.reply_timeout_s:.1f} s at "
            f"{self.url_in_use} (not a URG, wrong bit rate, or still booting: a URG-04LX can take up to 30 s "
            "after power-up)")

    # ------------------------------------------------------------------ open / close

    def open(self) -> None:
        opts: UrgOptions = self.options
        candidates = candidate_urls(self.config.url, opts.alternate_urls)
        if opts.serial and opts.serial in _LAST_SEEN and _LAST_SEEN[opts.serial] in candidates:
            last = _LAST_SEEN[opts.serial]
            candidates = [last] + [c for c in candidates if c != last]
        if not candidates:
            raise DeviceOpenError(f"no port matches {self.config.url!r}"
                                  + (f" or {list(opts.alternate_urls)}" if opts.alternate_urls else ""))
        notes: list[str] = []
        for url in candidates:
            with _CLAIMS_LOCK:
                holder = _CLAIMS.get(url)
                if holder is not None and holder != self.name:
                    notes.append(f"{url}: in use by {holder}")
                    continue
                _CLAIMS[url] = self.name
            self._claimed = url
            try:
                self._bring_up(url)
                return
            except _WrongUnit as wrong:
                notes.append(f"{url}: unit {wrong.serial_number or '(no SERI)'}")
            except DeviceError as exc:
                notes.append(str(exc))
            self._release()
        if opts.serial:
            raise DeviceOpenError(f"no URG with serial {opts.serial} found; tried "
                                  + "; ".join(notes))
        raise DeviceOpenError("; ".join(notes))

    def _bring_up(self, url: str) -> None:
        opts: UrgOptions = self.options
        self.url_in_use = url
        self._port = self._open_port(url)
        self._decoder.reset()
        try:
            self._port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise DeviceOpenError(f"cannot flush {url}: {exc}") from exc
        self._ensure_scip2()
        vv, _, _ = self._transact(cmd_vv())
        if vv.status != "00" or vv.fields is None:
            raise DeviceOpenError(f"VV at {url} failed: {vv.error}")
        if not vv.valid:
            # some URG-04LX firmware gets VV check characters wrong (urg_c PR #4): warn, carry on
            self.counters["identity_checksum_warnings"] += 1
            log.warning("%s: %s", self.name, vv.error)
        self.identity = dict(vv.fields)
        serial_number = self.identity.get("SERI", "")
        if opts.serial and serial_number != opts.serial:
            raise _WrongUnit(serial_number)
        pp, _, _ = self._transact(cmd_pp())
        if pp.fields is None or pp.status != "00":
            raise DeviceOpenError(f"PP at {url} failed: {pp.error}")
        if not pp.valid:
            self.counters["identity_checksum_warnings"] += 1
        try:
            geometry = Geometry.from_pp_fields(pp.fields)
        except ProtocolError as exc:
            raise DeviceOpenError(str(exc)) from exc
        ii, _, _ = self._transact(cmd_ii())
        if ii.fields is not None:
            self.status_fields = dict(ii.fields)
        first = opts.first_step if opts.first_step >= 0 else geometry.amin
        last = opts.last_step if opts.last_step >= 0 else geometry.amax
        request = ScanRequest("MD" if opts.encoding == 3 else "MS", first, last, opts.cluster, opts.skip, 0)
        if self.geometry != geometry or self.request != request or self._clock is None:
            reply_bytes = request.n_values * request.width
            reply_bytes += -(-reply_bytes // 64) * 2 + 30
            nominal = nominal_delivery_latency_ns(last, geometry.step_period_ns, reply_bytes)
            self._clock = UrgClock(nominal, window=opts.clock_window,
                                   scan_period_ms=geometry.scan_period_ns * (opts.skip + 1) / MS_NS)
        self.geometry, self.request = geometry, request
        self._clock.reset()
        if opts.time_sync_exchanges:
            self._time_sync(opts.time_sync_exchanges)
        bm, _, _ = self._transact(cmd_bm())
        if bm.status not in ("00", "02"):
            raise DeviceOpenError(f"BM (laser on) failed: status {bm.status}: "
                                  f"{status_meaning('BM', bm.status)}")
        ack, _, _ = self._transact(request.encode())
        if ack.status != "00":
            raise DeviceOpenError(f"{request.echo()} refused: status {ack.status}: "
                                  f"{status_meaning(request.command, ack.status)}")
        self._stall_ns = int(1e9 * (opts.stall_timeout_s or max(
            1.0, 16 * geometry.scan_period_ns * (opts.skip + 1) / 1e9)))
        self._last_scan_mono = monotonic_ns()
        self._streamed_this_connection = False
        with _CLAIMS_LOCK:
            _LAST_SEEN[serial_number] = url
        log.info("%s: streaming %s from %s (%s, SERI %s, FIRM %s)", self.name, request.echo(), url,
                 self.identity.get("PROD", "?"), serial_number, self.identity.get("FIRM", "?"))
        if not opts.serial and not self._warned_unpinned:
            self._warned_unpinned = True
            log.warning("%s: no options.serial set: this entry means whichever URG answers at %s (SERI %s); "
                        "set serial = %r to pin it", self.name, url, serial_number, serial_number)

    def _ensure_scip2(self) -> None:
        qt, _, _ = self._transact(cmd_qt(), "QT (protocol check)")
        if qt.scip1:
            switch, _, _ = self._transact(cmd_scip2())
            if switch.status not in ("0", "0E"):
                raise DeviceOpenError(f"SCIP2.0 refused by a SCIP 1.1 sensor (status "
                                      f"{switch.status!r}); its firmware may be SCIP 1.0 only and need updating")
            self.switched_from_scip1 += 1
            qt, _, _ = self._transact(cmd_qt())
        elif qt.status == "0E":
            # stuck in time-adjust mode (a previous session died between TM0 and TM2)
            self._transact(cmd_tm(2))
            qt, _, _ = self._transact(cmd_qt())
        if qt.status != "00":
            raise DeviceOpenError(f"QT answered {qt.status!r} "
                                  f"({status_meaning('QT', qt.status)}), expected 00")

    def _time_sync(self, exchanges: int) -> None:
        assert self._clock is not None
        tm0, _, _ = self._transact(cmd_tm(0))
        if tm0.status not in ("00", "02"):
            self.count_error("time_sync", f"TM0 answered {tm0.status}: "
                             f"{status_meaning('TM', tm0.status)}")
            return
        pairs: list[TmExchange] = []
        try:
            for _ in range(exchanges):
                reply, sent, arrival = self._transact(cmd_tm(1))
                if reply.valid and reply.timestamp_ms is not None and reply.status == "00":
                    pairs.append(TmExchange(sent, reply.timestamp_ms, arrival))
                else:
                    self.count_error("time_sync", f"bad TM1 reply: {reply.error}")
        finally:
            tm2, _, _ = self._transact(cmd_tm(2))
            if tm2.status not in ("00", "03"):
                self.count_error("time_sync", f"TM2 answered {tm2.status}")
        if pairs:
            tm = self._clock.add_tm(pairs)
            self.counters["tm_syncs"] += 1
            if self.options.publish_time_sync:
                for p in pairs:
                    mid = (p.host_send_ns + p.host_recv_ns) // 2
                    self.bus.publish(self.time_sync_topic, TimeSync(mid, p.device_ms * MS_NS,
                                                                    f"{self.name}:tm"), p.host_recv_ns)
            log.debug("%s: TM offset ±%.0f µs from %d/%d exchanges", self.name, tm.uncertainty_ns / 1e3,
                      tm.agreeing, tm.exchanges)

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                if port.is_open:
                    port.write(cmd_qt())  # laser off, stream stopped
                    if self.options.record_raw:
                        self.emit_raw(cmd_qt(), now_ns(), "tx")
                    port.flush()
            except Exception:  # the port may be gone already
                pass
        self._release()

    def _release(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()
        with _CLAIMS_LOCK:
            if self._claimed is not None and _CLAIMS.get(self._claimed) == self.name:
                del _CLAIMS[self._claimed]
        self._claimed = None

    # ------------------------------------------------------------------ streaming

    def poll(self) -> None:
        data, arrival = self._read()
        if data:
            for reply in self._feed(data):
                self._handle(reply, arrival)
        if monotonic_ns() - self._last_scan_mono > self._stall_ns:
            self.count_error("stall", f"no valid scan for {self._stall_ns / 1e9:.1f} s")
            raise DeviceError(f"stream stalled (no valid scan for {self._stall_ns / 1e9:.1f} s)")

    def _handle(self, reply: Reply, arrival_ns: int) -> None:
        cmd = reply.command
        if not reply.terminated:
            self.counters["unterminated_replies"] += 1
        if cmd in ("MD", "MS") and reply.status == "99":
            if not reply.valid:
                self.counters["rejected_scans"] += 1
                kind = "checksum" if reply.checksum_errors else "framing"
                self.count_error(kind, reply.error or "invalid scan")
                return
            assert self.request is not None and reply.scan is not None
            if not reply.scan.same_scan_as(self.request):
                self.counters["rejected_scans"] += 1
                self.count_error("unexpected", f"scan {reply.echo.text!r} does not match the "
                                 f"request {self.request.echo()!r}")
                return
            self._publish(reply, arrival_ns)
            return
        if cmd in ("MD", "MS") and reply.status == "00":
            return  # a repeated acknowledgement
        if cmd in ("MD", "MS") and reply.valid:
            meaning = status_meaning(cmd, reply.status)
            self.count_error("status", f"stream status {reply.status}: {meaning}")
            if status_is_hardware_fault(cmd, reply.status):
                self.hardware_fault = f"status {reply.status}: {meaning}"
                self.counters["hardware_faults"] += 1
            elif reply.status == "98":
                self.hardware_fault = ""
            return
        if cmd == "QT":
            return
        self.counters["unexpected_replies"] += 1
        self.count_error("unexpected", f"unexpected reply {reply.echo.text[:32]!r} status "
                         f"{reply.status!r}" + (f" ({reply.error})" if reply.error else ""))

    def _publish(self, reply: Reply, arrival_ns: int) -> None:
        assert self._clock is not None and self.geometry is not None and reply.timestamp_ms is not None
        jumps_before = self._clock.jumps
        previous_ms = self._clock.last_counter_ms if self._streamed_this_connection else None
        step0 = self._clock.observe_scan(reply.timestamp_ms, arrival_ns)
        if previous_ms is not None and self._clock.jumps == jumps_before and self.request is not None:
            period_ms = self.geometry.scan_period_ns * (self.request.skip + 1) / MS_NS
            missed = round((self._clock.last_counter_ms - previous_ms) / period_ms) - 1
            if missed > 0:
                # scans the sensor measured but we never got (rejected, lost in a stall, dropped)
                self.counters["missed_scans"] += missed
                self.counters["gaps"] += 1
        self._streamed_this_connection = True
        self._seq += 1
        scan = laser_scan_from_reply(reply, step0, self.frame_id, self._seq, self.geometry)
        self.emit(self.topic, scan, arrival_ns)
        self.counters["scans"] += 1
        self.last_scan_stamp_ns = scan.stamp_ns
        self._last_scan_mono = monotonic_ns()
        if self.options.publish_time_sync:
            # straight onto the bus: TimeSync must not count towards the scan rate on /diagnostics
            device_ms = self._clock.last_counter_ms
            self.bus.publish(self.time_sync_topic, TimeSync(arrival_ns, device_ms * MS_NS, f"{self.name}:scan"),
                             arrival_ns)

    # ------------------------------------------------------------------ health

    def extra_diagnostics(self) -> list[tuple[str, str]]:
        c = self._decoder.counters
        out = [
            ("serial", self.identity.get("SERI", "")),
            ("product", self.identity.get("PROD", "")),
            ("firmware", self.identity.get("FIRM", "")),
            ("port", self.url_in_use),
            ("topic", self.topic),
            ("request", self.request.echo() if self.request else ""),
            ("scans", str(self.counters["scans"])),
            ("rejected_scans", str(self.counters["rejected_scans"])),
            ("missed_scans", str(self.counters["missed_scans"])),
            ("gaps", str(self.counters["gaps"])),
            ("checksum_failed_lines", str(c.checksum_errors)),
            ("invalid_replies", str(c.invalid)),
            ("junk_bytes", str(c.junk_bytes)),
            ("junk_runs", str(c.junk_runs)),
            ("unterminated_replies", str(self.counters["unterminated_replies"])),
            ("unexpected_replies", str(self.counters["unexpected_replies"])),
            ("identity_checksum_warnings", str(self.counters["identity_checksum_warnings"])),
            ("scip1_switches", str(self.switched_from_scip1)),
            ("hardware_faults", str(self.counters["hardware_faults"])),
            ("tm_syncs", str(self.counters["tm_syncs"])),
        ]
        if self.status_fields.get("STAT"):
            out.append(("sensor_status", self.status_fields["STAT"]))
        if self.hardware_fault:
            out.append(("hardware_fault", self.hardware_fault))
        if self._clock is not None:
            out += self._clock.diagnostics()
        return out

    def diagnostic_status(self) -> DiagnosticStatus:
        status = super().diagnostic_status()
        if self.hardware_fault and status.level < DIAG_ERROR:
            return DiagnosticStatus(status.name, DIAG_ERROR, f"hardware fault: {self.hardware_fault}",
                                    status.hardware_id, status.values)
        if self.identity.get("SERI"):
            return DiagnosticStatus(status.name, status.level, status.message,
                                    f"{self.name} ({self.identity.get('SERI')})", status.values)
        return status


__all__ = ["UrgDevice", "UrgOptions", "candidate_urls", "default_topic"]
