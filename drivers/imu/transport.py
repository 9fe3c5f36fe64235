"""The thin serial transport: a pyserial URL in, (bytes, host arrival time) chunks out.

Any ``serial_for_url`` URL works: ``/dev/ttyUSB0``, ``loop://``, ``spy://…``, ``socket://…`` and the
project's twins (``imutwin://``, ``evtwin://``), whose handler packages are registered on import.
USB-serial adapters add latency: FTDI's default latency timer is 16 ms
(``/sys/bus/usb-serial/devices/ttyUSB*/latency_timer``); set it to 1 for a real rig.
"""

from __future__ import annotations

import contextlib

import serial

from headrig.clock import now_ns
from headrig.errors import DeviceDisconnectedError, DeviceOpenError

URL_HANDLER_PACKAGES = ("headrig.drivers.imu.urlhandlers", "headrig.drivers.remote.urlhandlers")


def register_url_handlers() -> None:
    """Make ``serial_for_url`` find the twins' URL schemes (idempotent)."""
    for package in URL_HANDLER_PACKAGES:
        if package not in serial.protocol_handler_packages:
            serial.protocol_handler_packages.append(package)


register_url_handlers()


class SerialTransport:
    """Opens a pyserial URL; :meth:`read_chunk` returns what arrived and the host UNIX time it arrived."""

    def __init__(self, url: str, baudrate: int = 115200, timeout_s: float = 0.05) -> None:
        self.url = url
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self._port: serial.SerialBase | None = None

    def open(self) -> None:
        try:
            self._port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=self.timeout_s,
                                               write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceOpenError(f"cannot open serial port {self.url!r} at {self.baudrate} baud: {exc}") from exc

    @property
    def is_open(self) -> bool:
        return self._port is not None and bool(self._port.is_open)

    def read_chunk(self, max_bytes: int = 65536) -> tuple[bytes, int]:
        """Block up to the timeout for at least one byte; return everything waiting, with arrival time."""
        port = self._require()
        try:
            waiting = port.in_waiting
            data = port.read(min(max(1, waiting), max_bytes))
            if not waiting and data:
                # woke up on the first byte of a burst: take the rest of what has arrived with it
                more = port.in_waiting
                if more:
                    data += port.read(min(more, max_bytes - len(data)))
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnectedError(f"serial port {self.url!r}: {exc}") from exc
        return bytes(data), now_ns()

    def write(self, data: bytes) -> int:
        port = self._require()
        try:
            written = port.write(data)
            port.flush()
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnectedError(f"serial port {self.url!r}: write failed: {exc}") from exc
        return int(written or 0)

    def reset_input(self) -> None:
        port = self._require()
        try:
            port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnectedError(f"serial port {self.url!r}: {exc}") from exc

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):  # closing a vanished port must not raise
                port.close()

    def _require(self) -> serial.SerialBase:
        if self._port is None:
            raise DeviceDisconnectedError(f"serial port {self.url!r} is not open")
        return self._port
