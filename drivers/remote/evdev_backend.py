"""Live remotes through python-evdev (optional: ``pip install 'headrig[input]'``).

python-evdev finds the devices, reads their capabilities and grabs them; the bytes themselves are read
straight from the device's file descriptor and go through the same pure decoder as recorded and
simulated streams. Event times are switched to CLOCK_MONOTONIC with ``EVIOCSCLOCKID`` (python-evdev has
no wrapper for it), so a wall-clock step cannot reorder presses; the driver maps them onto UNIX time.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import select
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from headrig.errors import DeviceDisconnectedError, DeviceOpenError

#: _IOW('E', 0xa0, int)
EVIOCSCLOCKID = 0x400445A0
CLOCK_MONOTONIC = 1
#: a device with this many letter keys is a keyboard, not a remote (unless picked by name)
KEYBOARD_LETTERS = 20
_LETTER_CODES = (30, 48, 46, 32, 18, 33, 34, 35, 23, 36, 37, 38, 50, 49, 24, 25, 16, 19, 31, 20, 22, 47, 17,
                 45, 21, 44)  # KEY_A .. KEY_Z


def import_evdev() -> Any:
    try:
        import evdev
    except ImportError as exc:
        raise DeviceOpenError(
            "reading a live remote needs python-evdev: pip install 'headrig[input]' (or pip install evdev); "
            "simulated remotes (evtwin://) and recorded logs need nothing") from exc
    return evdev


@dataclass(frozen=True)
class InputDeviceInfo:
    path: str
    name: str
    uniq: str
    phys: str
    keys: tuple[int, ...]

    @property
    def looks_like_keyboard(self) -> bool:
        return sum(c in self.keys for c in _LETTER_CODES) >= KEYBOARD_LETTERS


def list_input_devices() -> list[InputDeviceInfo]:
    evdev = import_evdev()
    out = []
    for path in evdev.list_devices():
        try:
            dev = evdev.InputDevice(path)
        except OSError:
            continue  # no permission or gone: skipped (named in the open error via count)
        try:
            caps = dev.capabilities()
            keys = tuple(sorted(caps.get(evdev.ecodes.EV_KEY, [])))
            out.append(InputDeviceInfo(path, dev.name or "", dev.uniq or "", dev.phys or "", keys))
        finally:
            dev.close()
    return out


def select_devices(devices: Sequence[InputDeviceInfo], keys: Sequence[int], name: str = "", uniq: str = ""
                   ) -> list[InputDeviceInfo]:
    """Devices that have at least one of ``keys`` (by capability, not name), and match ``name``
    (substring, case-insensitive) / ``uniq`` (e.g. the Bluetooth MAC) when given. Full keyboards are
    left out unless ``name`` picks them: grabbing one would take the user's keyboard away."""
    chosen = []
    for d in devices:
        if keys and not set(keys) & set(d.keys):
            continue
        if name and name.lower() not in d.name.lower():
            continue
        if uniq and uniq.lower() != d.uniq.lower():
            continue
        if d.looks_like_keyboard and not name:
            continue
        chosen.append(d)
    return chosen


class EvdevSource:
    """The open, grabbed input devices of one remote; :meth:`read` returns raw record bytes."""

    def __init__(self, infos: Sequence[InputDeviceInfo], grab: bool = True, monotonic: bool = True,
                 record_size: int = 24) -> None:
        self.infos = list(infos)
        self.grab = grab
        self.monotonic = monotonic
        self.record_size = record_size
        self.clock_is_monotonic = False
        self._devices: list[Any] = []

    def open(self) -> None:
        evdev = import_evdev()
        clocks = []
        for info in self.infos:
            try:
                dev = evdev.InputDevice(info.path)
            except OSError as exc:
                self.close()
                raise DeviceOpenError(f"cannot open {info.path} ({info.name}): {exc} (is the user in the "
                                      f"'input' group, or is there a udev rule?)") from exc
            self._devices.append(dev)
            if self.monotonic:
                try:
                    fcntl.ioctl(dev.fd, EVIOCSCLOCKID, struct.pack("i", CLOCK_MONOTONIC))
                    clocks.append(True)
                except OSError:
                    clocks.append(False)
            if self.grab:
                try:
                    dev.grab()
                except OSError as exc:
                    self.close()
                    raise DeviceOpenError(f"cannot grab {info.path} ({info.name}): {exc} (another program "
                                          f"holds it)") from exc
        self.clock_is_monotonic = bool(clocks) and all(clocks)

    def read(self, timeout_s: float) -> list[tuple[str, bytes, int]]:
        """(device path, bytes, host UNIX arrival ns) per device that had data within ``timeout_s``."""
        if not self._devices:
            raise DeviceDisconnectedError("remote is not open")
        fds = [d.fd for d in self._devices]
        paths = {d.fd: d.path for d in self._devices}
        try:
            ready, _, _ = select.select(fds, [], [], timeout_s)
        except OSError as exc:
            raise DeviceDisconnectedError(f"remote: select failed: {exc}") from exc
        out = []
        for fd in ready:
            try:
                data = os.read(fd, self.record_size * 64)
            except BlockingIOError:
                continue
            except OSError as exc:
                if exc.errno == errno.ENODEV:
                    raise DeviceDisconnectedError("remote was unplugged or its Bluetooth link dropped") from exc
                raise DeviceDisconnectedError(f"remote: read failed: {exc}") from exc
            if not data:
                raise DeviceDisconnectedError("remote closed its event stream")
            out.append((paths[fd], data, time.time_ns()))
        return out

    def keys_down(self) -> list[int]:
        down: set[int] = set()
        for d in self._devices:
            with contextlib.suppress(OSError):
                down.update(d.active_keys())
        return sorted(down)

    def close(self) -> None:
        for dev in self._devices:
            if self.grab:
                with contextlib.suppress(OSError):
                    dev.ungrab()
            with contextlib.suppress(OSError):
                dev.close()
        self._devices = []
