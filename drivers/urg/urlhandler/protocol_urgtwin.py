"""pyserial handler for ``urgtwin://NAME`` and ``urgtwin://?serial=...``: a serial port wired to a
:class:`~headrig.drivers.urg.twin.UrgTwin`, so the real driver talks to the simulated sensor unchanged.

Reads block like a real port (up to ``timeout``) while the twin's bytes are not yet due; an unplugged twin
raises :class:`serial.SerialException` on open, read and write, as a vanished ``/dev/ttyACM0`` does.
"""

from __future__ import annotations

import time
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from headrig.drivers.urg.twin import TwinDisconnected, TwinUnavailable, UrgTwin, twin_for_url


class Serial(SerialBase):
    """A serial port whose other end is a URG twin."""

    BAUDRATES = (19200, 38400, 57600, 115200, 250000, 500000, 750000)

    is_open: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._twin: UrgTwin | None = None
        self._conn: int | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        try:
            twin = twin_for_url(self.portstr)
            self._conn = twin.connect()
        except (TwinUnavailable, ValueError) as exc:
            raise SerialException(f"could not open port {self.portstr}: {exc}") from exc
        self._twin = twin
        self.is_open = True

    def close(self) -> None:
        if self.is_open and self._twin is not None and self._conn is not None:
            self._twin.close(self._conn)
        self._twin = None
        self._conn = None
        self.is_open = False

    def _reconfigure_port(self, force_update: bool = False) -> None:
        pass

    def _live(self) -> tuple[UrgTwin, int]:
        if not self.is_open or self._twin is None or self._conn is None:
            raise PortNotOpenError()
        return self._twin, self._conn

    @property
    def in_waiting(self) -> int:
        twin, conn = self._live()
        try:
            return twin.available(conn)
        except TwinDisconnected as exc:
            raise SerialException(f"{self.portstr}: {exc}") from exc

    def read(self, size: int = 1) -> bytes:
        twin, conn = self._live()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        out = bytearray()
        while len(out) < size:
            try:
                out += twin.read(conn, size - len(out))
            except TwinDisconnected as exc:
                if out:
                    break
                raise SerialException(f"device reports readiness to read but returned no data "
                                      f"(device disconnected?): {exc}") from exc
            if len(out) >= size or self._timeout == 0:
                break
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            nxt = twin.next_event_ns(conn)
            wait = 0.05 if nxt is None else max(0.0, (nxt - time.time_ns()) / 1e9)
            if deadline is not None:
                wait = min(wait, deadline - now)
            time.sleep(min(max(wait, 0.0002), 0.05))
        return bytes(out)

    def write(self, data: bytes) -> int:
        twin, conn = self._live()
        try:
            return twin.write(conn, bytes(data))
        except TwinDisconnected as exc:
            raise SerialException(f"write failed: {exc}") from exc

    def reset_input_buffer(self) -> None:
        twin, conn = self._live()
        try:
            twin.discard_output(conn)
        except TwinDisconnected as exc:
            raise SerialException(f"{self.portstr}: {exc}") from exc

    def reset_output_buffer(self) -> None:
        self._live()

    @property
    def out_waiting(self) -> int:
        self._live()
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
