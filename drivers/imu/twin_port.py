"""A pyserial port whose far end is a simulated device (a *twin*), so real drivers run against it.

A twin implements :class:`StreamTwin`: it is told when the port opens, produces the bytes the device
would have sent by a given monotonic time, and receives what the host writes. :class:`TwinSerial` turns
that into pyserial's ``read``/``write``/``in_waiting`` with real-time pacing and read timeouts; URL
handlers (``protocol_imutwin``, ``protocol_evtwin``) subclass it to find their twin from the URL.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from headrig.clock import monotonic_ns


class StreamTwin(Protocol):
    def open(self, mono_ns: int) -> None:
        """The host opened the port at monotonic time ``mono_ns``."""

    def bytes_until(self, mono_ns: int) -> bytes:
        """Everything the device has sent since the last call, up to ``mono_ns``."""

    def receive(self, data: bytes, mono_ns: int) -> None:
        """The host wrote ``data``."""

    def close(self) -> None:
        """The host closed the port."""


class TwinSerial(SerialBase):
    """pyserial port backed by a :class:`StreamTwin`; subclasses implement :meth:`make_twin`."""

    #: pacing granularity of blocking reads
    poll_interval_s = 0.002

    def __init__(self, *args: object, **kwargs: object) -> None:
        self._twin: StreamTwin | None = None
        self._rx = bytearray()
        self._lock = threading.Lock()
        super().__init__(*args, **kwargs)

    def make_twin(self, url: str) -> StreamTwin:
        raise NotImplementedError

    is_open: bool

    def open(self) -> None:
        if self.is_open:
            raise SerialException("port is already open")
        if self._port is None:
            raise SerialException("port must be configured before it can be used")
        self._twin = self.make_twin(str(self._port))
        self._rx.clear()
        self._twin.open(monotonic_ns())
        self.is_open = True

    def close(self) -> None:
        if self.is_open and self._twin is not None:
            self._twin.close()
        self.is_open = False
        self._twin = None

    def _reconfigure_port(self) -> None:
        pass

    def _pull(self) -> None:
        assert self._twin is not None
        data = self._twin.bytes_until(monotonic_ns())
        if data:
            self._rx += data

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        with self._lock:
            self._pull()
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while True:
            with self._lock:
                if not self.is_open or self._twin is None:
                    raise PortNotOpenError()
                self._pull()
                if len(self._rx) >= size or (self._rx and self._timeout == 0):
                    break
            if deadline is not None and time.monotonic() >= deadline:
                break
            time.sleep(self.poll_interval_s)
        with self._lock:
            out = bytes(self._rx[:size])
            del self._rx[:size]
        return out

    def write(self, data: bytes) -> int:
        if not self.is_open or self._twin is None:
            raise PortNotOpenError()
        payload = bytes(data)
        with self._lock:
            self._twin.receive(payload, monotonic_ns())
        return len(payload)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        with self._lock:
            self._pull()
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        pass

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
