"""The live python-evdev path, with a stand-in evdev module over pipes (no /dev/input on test machines).

It checks what the real module is used for: listing devices, reading capabilities, choosing by keys,
grabbing, reading the raw struct input_event bytes from the device's file descriptor, releasing on close.
"""

from __future__ import annotations

import os
import sys
import time
import types

import pytest

from headrig.bus import Bus
from headrig.config import DeviceConfig
from headrig.drivers.remote import protocol
from headrig.drivers.remote.device import RemoteDevice

EV_KEY = 1


class FakeInputDevice:
    registry: dict[str, dict] = {}
    opened: list[FakeInputDevice] = []

    def __init__(self, path: str) -> None:
        spec = self.registry[path]
        self.path, self.name, self.uniq, self.phys = path, spec["name"], spec.get("uniq", ""), ""
        self.fd = spec["read_fd"]
        self.grabbed = False
        self.closed = False
        FakeInputDevice.opened.append(self)

    def capabilities(self) -> dict[int, list[int]]:
        return {EV_KEY: list(self.registry[self.path]["keys"])}

    def grab(self) -> None:
        self.grabbed = True

    def ungrab(self) -> None:
        self.grabbed = False

    def active_keys(self) -> list[int]:
        return []

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def fake_evdev(monkeypatch: pytest.MonkeyPatch):
    pipes = {}
    letters = [protocol.key_code(f"KEY_{c}") for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ"]
    specs = {
        "/dev/input/event0": {"name": "AT Translated Set 2 keyboard", "keys": [*letters, 28, 115]},
        "/dev/input/event4": {"name": "AB Shutter3 Consumer Control", "keys": [115, 114], "uniq": "2a:07"},
        "/dev/input/event5": {"name": "AB Shutter3 Keyboard", "keys": [28], "uniq": "2a:07"},
    }
    for path, spec in specs.items():
        r, w = os.pipe()
        os.set_blocking(r, False)
        spec["read_fd"] = r
        pipes[path] = w
    FakeInputDevice.registry = specs
    FakeInputDevice.opened = []
    module = types.ModuleType("evdev")
    module.InputDevice = FakeInputDevice  # type: ignore[attr-defined]
    module.list_devices = lambda: list(specs)  # type: ignore[attr-defined]
    module.ecodes = types.SimpleNamespace(EV_KEY=EV_KEY)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "evdev", module)
    yield pipes
    for path, spec in specs.items():
        os.close(spec["read_fd"])
        os.close(pipes[path])


def test_live_path_selects_by_capability_grabs_and_decodes_the_fd_bytes(fake_evdev) -> None:
    bus = Bus()
    sub = bus.subscribe("t", "/remote/joy")
    dev = RemoteDevice(DeviceConfig(name="remote", kind="remote", url="evdev://",
                                    options={"keys": ["KEY_VOLUMEUP", "KEY_ENTER"]}), bus)
    dev.start()
    deadline = time.monotonic() + 5
    while dev.state != "running" and time.monotonic() < deadline:
        time.sleep(0.01)
    opened = {d.path: d for d in FakeInputDevice.opened if not d.closed}
    # the shutter's two nodes, grabbed; the laptop keyboard (it has KEY_ENTER too) left alone
    assert sorted(opened) == ["/dev/input/event4", "/dev/input/event5"]
    assert all(d.grabbed for d in opened.values())
    wall = time.time_ns()
    os.write(fake_evdev["/dev/input/event4"], protocol.encode_events(protocol.key_packet(wall, 115, 1)))
    os.write(fake_evdev["/dev/input/event5"], protocol.encode_events(protocol.key_packet(wall + 5_000_000, 28, 1)))
    events = []
    while len(events) < 2 and time.monotonic() < deadline:
        e = sub.get(timeout=0.2)
        if e is not None:
            events.append(e.message)
    dev.stop()
    assert sorted((e.key_name, e.value) for e in events) == [("KEY_ENTER", 1), ("KEY_VOLUMEUP", 1)]
    # a pipe refuses EVIOCSCLOCKID, so the kernel's default realtime stamps are taken as they are
    assert {e.stamp_ns for e in events} == {wall // 1000 * 1000, (wall + 5_000_000) // 1000 * 1000}
    assert events[0].button_names == ("KEY_VOLUMEUP", "KEY_ENTER")
    assert all(d.closed and not d.grabbed for d in FakeInputDevice.opened)


def test_no_matching_device_is_a_clear_open_error(fake_evdev) -> None:
    dev = RemoteDevice(DeviceConfig(name="remote", kind="remote", url="evdev://",
                                    options={"keys": ["BTN_A"]}), Bus())
    with pytest.raises(Exception, match=r"no input device has any of BTN_A .*AB Shutter3"):
        dev.open()
