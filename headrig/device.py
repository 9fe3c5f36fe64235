"""Base class of every device driver: the acquisition loop, reconnection, counters and diagnostics.

Like python-can's ``BusABC``, the loop lives here and a driver fills in :meth:`Device.open`,
:meth:`Device.poll` and :meth:`Device.close`. ``poll`` reads what the transport has, feeds the pure protocol
decoder and calls :meth:`Device.emit` for each message. A :class:`~headrig.errors.ProtocolError` from
``poll`` is counted and the loop goes on; a :class:`~headrig.errors.DeviceError` (unplug, I/O error, no
answer) closes the device and reopens it with capped exponential backoff, without touching any other device.
"""

from __future__ import annotations

import logging
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from typing import Any, ClassVar

from headrig.bus import Bus
from headrig.clock import monotonic_ns, now_ns
from headrig.config import DeviceConfig
from headrig.errors import DeviceError, HeadrigError, ProtocolError
from headrig.messages import DIAG_ERROR, DIAG_OK, DIAG_STALE, DIAG_WARN, DiagnosticStatus, RawBytes

log = logging.getLogger(__name__)


class Device(ABC):
    """One device on its own thread. Subclasses set ``kind`` and ``Options`` (a dataclass, or None)."""

    kind: ClassVar[str] = ""
    Options: ClassVar[type | None] = None
    #: first reconnect delay and its cap, seconds
    backoff_initial_s: ClassVar[float] = 0.1
    backoff_max_s: ClassVar[float] = 1.0
    #: no message for this long while running = the device is stale (WARN on /diagnostics)
    stale_after_s: ClassVar[float] = 2.0

    def __init__(self, config: DeviceConfig, bus: Bus, options: Any = None) -> None:
        self.config = config
        self.name = config.name
        self.frame_id = config.frame_id or config.name
        self.bus = bus
        if options is None and self.Options is not None:
            from headrig.registry import validate_device_options

            options = validate_device_options(config, f"device {config.name!r}")
        self.options = options
        self.state = "stopped"
        self.messages: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self.reconnects = 0
        self.last_error = ""
        self._last_message_mono = 0
        self._rate_window: list[int] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._raw_seq = 0

    # ------------------------------------------------------------------ to implement

    @abstractmethod
    def open(self) -> None:
        """Open the transport and bring the device into streaming state (raise DeviceOpenError)."""

    @abstractmethod
    def poll(self) -> None:
        """Read what is available (block at most ~0.1 s), decode, :meth:`emit` messages."""

    @abstractmethod
    def close(self) -> None:
        """Stop streaming (best effort) and release the transport; must not raise."""

    def static_messages(self) -> list[tuple[str, Any]]:
        """Latched (topic, message) pairs a recording needs at the start of every file (camera_info…)."""
        return []

    # ------------------------------------------------------------------ helpers for drivers

    def emit(self, topic: str, message: Any, log_time_ns: int | None = None) -> None:
        """Publish a decoded message; ``log_time_ns`` = host arrival time of its bytes (default: now)."""
        self.bus.publish(topic, message, log_time_ns)
        self.messages[topic] += 1
        mono = monotonic_ns()
        self._last_message_mono = mono
        self._rate_window.append(mono)

    def emit_raw(self, data: bytes, log_time_ns: int, direction: str = "rx") -> None:
        """Record raw transport bytes on ``/raw/<device>`` so the log can be decoded again later."""
        if not data:
            return
        self._raw_seq += 1
        topic = f"/raw/{self.name}" if direction == "rx" else f"/raw/{self.name}/tx"
        self.bus.publish(topic, RawBytes(log_time_ns, self.name, bytes(data), self._raw_seq, direction),
                         log_time_ns)

    def count_error(self, kind: str, detail: str) -> None:
        self.errors[kind] += 1
        self.last_error = detail
        if self.errors[kind] <= 3 or self.errors[kind] % 100 == 0:
            log.warning("%s: %s (%s #%d)", self.name, detail, kind, self.errors[kind])

    def wait(self, seconds: float) -> bool:
        """Sleep unless stopped; True if the device is being stopped."""
        return self._stop.wait(seconds)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # ------------------------------------------------------------------ the loop

    def start(self) -> Device:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"device-{self.name}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.state = "stopped"

    def _run(self) -> None:
        delay = self.backoff_initial_s
        while not self._stop.is_set():
            self.state = "opening"
            try:
                self.open()
            except HeadrigError as exc:
                self.count_error("open", str(exc))
                self._safe_close()
                self.state = "reconnecting"
                if self._stop.wait(delay):
                    break
                delay = min(delay * 2, self.backoff_max_s)
                continue
            except Exception as exc:  # a driver bug: keep the rest of the rig alive
                self.count_error("open", f"{type(exc).__name__}: {exc}")
                log.exception("%s: unexpected error while opening", self.name)
                self._safe_close()
                if self._stop.wait(self.backoff_max_s):
                    break
                continue
            self.state = "running"
            delay = self.backoff_initial_s
            while not self._stop.is_set():
                try:
                    self.poll()
                except ProtocolError as exc:
                    self.count_error("protocol", str(exc))
                except DeviceError as exc:
                    self.count_error("disconnect", str(exc))
                    break
                except Exception as exc:
                    self.count_error("internal", f"{type(exc).__name__}: {exc}")
                    log.exception("%s: unexpected error while reading", self.name)
                    break
            self._safe_close()
            if not self._stop.is_set():
                self.reconnects += 1
                self.state = "reconnecting"
                if self._stop.wait(delay):
                    break
                delay = min(delay * 2, self.backoff_max_s)
        self._safe_close()
        self.state = "stopped"

    def _safe_close(self) -> None:
        try:
            self.close()
        except Exception:
            log.exception("%s: error while closing", self.name)

    # ------------------------------------------------------------------ health

    def rate_hz(self, window_s: float = 2.0) -> float:
        now = monotonic_ns()
        cutoff = now - int(window_s * 1e9)
        self._rate_window = [t for t in self._rate_window if t >= cutoff]
        return len(self._rate_window) / window_s

    def diagnostic_status(self) -> DiagnosticStatus:
        rate = self.rate_hz()
        age_s = (monotonic_ns() - self._last_message_mono) / 1e9 if self._last_message_mono else None
        if self.state == "running" and (age_s is None or age_s < self.stale_after_s):
            level, message = DIAG_OK, "streaming"
        elif self.state == "running":
            level, message = DIAG_STALE, f"no data for {age_s:.1f} s"
        elif self.state in ("reconnecting", "opening"):
            level, message = DIAG_ERROR, f"{self.state}: {self.last_error}" if self.last_error else self.state
        else:
            level, message = DIAG_WARN, self.state
        values: list[tuple[str, str]] = [
            ("kind", self.kind),
            ("url", self.config.url),
            ("state", self.state),
            ("rate_hz", f"{rate:.2f}"),
            ("messages", str(sum(self.messages.values()))),
            ("reconnects", str(self.reconnects)),
            ("errors", str(sum(self.errors.values()))),
        ]
        values += [(f"errors.{k}", str(v)) for k, v in sorted(self.errors.items())]
        values += self.extra_diagnostics()
        if self.last_error:
            values.append(("last_error", self.last_error))
        return DiagnosticStatus(f"headrig/device/{self.name}", level, message, self.name, tuple(values))

    def extra_diagnostics(self) -> list[tuple[str, str]]:
        """Driver-specific key/values for /diagnostics (clock model, serial number…)."""
        return []


def sleep_until_ns(deadline_mono_ns: int, stop: threading.Event | None = None) -> None:
    """Sleep until a monotonic deadline (returns early if ``stop`` is set)."""
    remaining = (deadline_mono_ns - monotonic_ns()) / 1e9
    if remaining > 0:
        if stop is not None:
            stop.wait(remaining)
        else:
            time.sleep(remaining)


__all__ = ["Device", "now_ns", "sleep_until_ns"]
