"""The remote device kind against a simulated remote that produces real input-event bytes."""

from __future__ import annotations

import sys
import time

import pytest

from headrig.bus import Bus
from headrig.clock import monotonic_ns, now_ns
from headrig.config import DeviceConfig, parse_rig
from headrig.drivers.remote import evdev_backend, protocol
from headrig.drivers.remote import twin as evtwin
from headrig.drivers.remote.device import RemoteDevice
from headrig.errors import ConfigError, DeviceOpenError
from headrig.messages import RawBytes, RemoteEvent


def run(twin: evtwin.RemoteTwin, seconds: float, options: dict | None = None, during=None):
    url = evtwin.register_twin("r1", twin)
    bus = Bus()
    sub = bus.subscribe("t", maxsize=10000)
    dev = RemoteDevice(DeviceConfig(name="remote", kind="remote", url=url, options=options or {}), bus)
    dev.start()
    if during:
        during(twin)
    time.sleep(seconds)
    dev.stop()
    evtwin.unregister_twin("r1")
    envs = []
    while (e := sub.get(timeout=0)) is not None:
        envs.append(e)
    return dev, envs


def test_scripted_presses_arrive_debounced_with_monotonic_kernel_times_mapped_to_unix() -> None:
    ms = 1_000_000
    script = [(100 * ms, "KEY_VOLUMEUP", 1), (180 * ms, "KEY_VOLUMEUP", 0),
              (190 * ms, "KEY_VOLUMEUP", 1), (195 * ms, "KEY_VOLUMEUP", 0),  # a bounce 90 ms... kept
              (300 * ms, "KEY_ENTER", 1), (310 * ms, "KEY_ENTER", 0), (320 * ms, "KEY_ENTER", 1),  # bounce
              (330 * ms, "KEY_ENTER", 0)]
    t_open = now_ns()
    dev, envs = run(evtwin.RemoteTwin(script), 0.6)
    events = [e.message for e in envs if e.topic == "/remote/joy"]
    assert all(isinstance(m, RemoteEvent) for m in events)
    got = [(m.key_name, m.value) for m in events]
    assert got == [("KEY_VOLUMEUP", 1), ("KEY_VOLUMEUP", 0), ("KEY_VOLUMEUP", 1), ("KEY_VOLUMEUP", 0),
                   ("KEY_ENTER", 1), ("KEY_ENTER", 0)]
    assert dev._debouncer.suppressed == 1
    # kernel times, not arrival times: presses 100 ms and 300 ms after the port opened
    first, enter = events[0], events[4]
    assert (enter.stamp_ns - first.stamp_ns) / 1e6 == pytest.approx(200, abs=1)
    assert 80 * ms < first.stamp_ns - t_open < 250 * ms
    assert events[0].button_names[:2] == ("KEY_VOLUMEUP", "KEY_VOLUMEDOWN")
    assert events[0].buttons[0] == 1 and events[1].buttons[0] == 0
    # the raw channel holds the kernel records: decoding it again gives the same key changes
    raw = b"".join(e.message.data for e in envs if isinstance(e.message, RawBytes))
    keys = [(d.event.code, d.event.value) for d in protocol.InputEventDecoder().feed(raw)
            if d.valid and d.event is not None and d.event.type == protocol.EV_KEY]
    assert len(keys) == len(script)


def test_a_simulator_can_push_presses_while_running() -> None:
    def during(twin: evtwin.RemoteTwin) -> None:
        time.sleep(0.1)
        twin.press("KEY_PAGEDOWN", monotonic_ns(), hold_ns=50_000_000)

    _, envs = run(evtwin.RemoteTwin(), 0.4, during=during)
    assert [(e.message.key_name, e.message.value) for e in envs if e.topic == "/remote/joy"] == \
        [("KEY_PAGEDOWN", 1), ("KEY_PAGEDOWN", 0)]


def test_32_bit_records() -> None:
    twin = evtwin.RemoteTwin([(50_000_000, "KEY_B", 1), (90_000_000, "KEY_B", 0)], layout="32")
    _, envs = run(twin, 0.3, {"layout": "32"})
    assert [(e.message.key_name, e.message.value) for e in envs if e.topic == "/remote/joy"] == \
        [("KEY_B", 1), ("KEY_B", 0)]


def test_twin_urls_and_scripts() -> None:
    twin = evtwin.twin_from_url("evtwin://?script=KEY_ENTER@0.5,KEY_B@1.0:1&keys=KEY_ENTER+KEY_B")
    assert twin.keys == ("KEY_ENTER", "KEY_B")
    with pytest.raises(ConfigError, match="KEY_NAME@seconds"):
        evtwin.parse_script("KEY_NOPE@1")
    with pytest.raises(ConfigError, match="not one of its keys"):
        evtwin.RemoteTwin([(0, "KEY_A", 1)], keys=("KEY_B",))


def test_offline_encoder_round_trips() -> None:
    packets = evtwin.encode_key_script([(0, "KEY_ENTER", 1), (80_000_000, "KEY_ENTER", 0)], t0_ns=10**18)
    dec = protocol.InputEventDecoder()
    events = [d.event for t, raw in packets for d in dec.feed(raw)]
    assert [(e.code, e.value, e.time_ns) for e in events if e.type == protocol.EV_KEY] == \
        [(28, 1, 10**18), (28, 0, 10**18 + 80_000_000)]


def info(path: str, name: str, keys: list[str], uniq: str = "") -> evdev_backend.InputDeviceInfo:
    return evdev_backend.InputDeviceInfo(path, name, uniq, "", tuple(protocol.parse_key_list(keys)))


def test_devices_are_chosen_by_capability_not_name() -> None:
    letters = [f"KEY_{c}" for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ"]
    devices = [
        info("/dev/input/event0", "AT Translated Set 2 keyboard", [*letters, "KEY_ENTER", "KEY_VOLUMEUP"]),
        info("/dev/input/event5", "AB Shutter3 Keyboard", ["KEY_ENTER"], "aa:bb"),
        info("/dev/input/event6", "AB Shutter3 Consumer Control", ["KEY_VOLUMEUP", "KEY_VOLUMEDOWN"], "aa:bb"),
        info("/dev/input/event7", "Power Button", ["KEY_POWER"]),
    ]
    codes = protocol.parse_key_list(["KEY_VOLUMEUP", "KEY_ENTER"])
    assert [d.path for d in evdev_backend.select_devices(devices, codes)] == \
        ["/dev/input/event5", "/dev/input/event6"]  # both nodes of the shutter, never the keyboard
    assert [d.path for d in evdev_backend.select_devices(devices, codes, name="consumer")] == \
        ["/dev/input/event6"]
    assert evdev_backend.select_devices(devices, codes, uniq="cc:dd") == []
    # naming a keyboard explicitly is allowed
    assert [d.path for d in evdev_backend.select_devices(devices, codes, name="AT Translated")] == \
        ["/dev/input/event0"]


def test_missing_python_evdev_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "evdev", None)
    with pytest.raises(DeviceOpenError, match=r"pip install 'headrig\[input\]'"):
        evdev_backend.import_evdev()


def test_remote_config_is_validated() -> None:
    rig = parse_rig({"device": [{"name": "remote", "kind": "remote", "url": "evdev://",
                                 "options": {"keys": ["KEY_VOLUMEUP", "BTN_A"], "debounce_ms": 30.0}}]})
    assert rig.devices[0].kind == "remote"
    with pytest.raises(ConfigError, match="unknown key name"):
        parse_rig({"device": [{"name": "r", "kind": "remote", "options": {"keys": ["KEY_NOPE"]}}]})
    with pytest.raises(ConfigError, match="remote url must be"):
        parse_rig({"device": [{"name": "r", "kind": "remote", "url": "/dev/ttyUSB0"}]})
