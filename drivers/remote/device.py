"""The ``remote`` device kind: key presses of a hand-held remote as :class:`RemoteEvent` on ``/remote/joy``.

Rig config::

    [[device]]
    name = "remote"
    kind = "remote"
    url = "evdev://"          # pick by capability; or /dev/input/event7; or evtwin://... in simulation
    options = { keys = ["KEY_VOLUMEUP", "KEY_ENTER"], grab = true, debounce_ms = 50 }

The device is chosen by what it can do (it has at least one of ``keys``), optionally narrowed by
``name`` (substring) or ``uniq`` (Bluetooth MAC), never by its ``/dev/input`` number, which changes
with every reconnect. Every node that matches is read (a selfie shutter shows up as a "Keyboard" and a
"Consumer Control" node). Nodes are grabbed so presses do not also change the desktop's volume. Raw
records go to ``/raw/<name>``; events are stamped from the kernel's monotonic event time mapped onto the
host UNIX clock, debounced, and published.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from headrig.bus import Bus
from headrig.clock import monotonic_to_unix_offset_ns
from headrig.config import DeviceConfig
from headrig.device import Device
from headrig.drivers.remote import protocol
from headrig.drivers.remote.twin import twin_from_url
from headrig.errors import ConfigError, DeviceOpenError
from headrig.messages import RemoteEvent

#: keys remotes commonly have: shutters, presenters, media remotes, Wii remotes, game pads
DEFAULT_SELECT_KEYS = (
    "KEY_VOLUMEUP", "KEY_VOLUMEDOWN", "KEY_ENTER", "KEY_PAGEUP", "KEY_PAGEDOWN", "KEY_NEXTSONG",
    "KEY_PREVIOUSSONG", "KEY_PLAYPAUSE", "KEY_CAMERA", "BTN_A", "BTN_B", "BTN_1", "BTN_2", "BTN_MODE",
    "KEY_NEXT", "KEY_PREVIOUS", "BTN_SOUTH", "BTN_EAST",
)


@dataclass(frozen=True)
class RemoteOptions:
    """Options of ``kind = "remote"``.

    ``keys``: the device must have at least one of these (also the buttons listed in each event).
    ``name`` / ``uniq``: optional further filters. ``grab``: exclusive access. ``debounce_ms``: presses of
    one key closer than this are one press. ``layout``: ``"64"`` (24-byte records) or ``"32"`` (16-byte,
    32-bit kernels). ``clock``: ask the kernel for ``monotonic`` event times (``realtime`` = the kernel's
    default wall clock).
    """

    keys: tuple[str, ...] = DEFAULT_SELECT_KEYS
    name: str = ""
    uniq: str = ""
    grab: bool = True
    debounce_ms: float = 50.0
    layout: Literal["64", "32"] = "64"
    clock: Literal["monotonic", "realtime"] = "monotonic"
    topic: str = "/remote/joy"
    read_timeout_s: float = 0.1

    def __post_init__(self) -> None:
        protocol.parse_key_list(self.keys)
        if self.debounce_ms < 0:
            raise ValueError(f"debounce_ms must be >= 0, found {self.debounce_ms}")


def check_remote_config(dev: DeviceConfig, options: RemoteOptions, where: str) -> None:
    url = dev.url
    if url and not (url.startswith(("evdev://", "evtwin://", "/dev/input/")) or url == "evdev"):
        raise ConfigError(f"{where}: remote url must be evdev:// (select by capability), a /dev/input/event* "
                          f"path or evtwin://..., found {url!r}")


class _Stream:
    """One byte stream (an input node or a twin port) with its own decoder and key tracker."""

    def __init__(self, layout: protocol.Layout) -> None:
        self.decoder = protocol.InputEventDecoder(layout)
        self.tracker = protocol.KeyTracker()


class RemoteDevice(Device):
    """Hand-held remote driver (see the module docstring)."""

    kind: ClassVar[str] = "remote"
    Options: ClassVar[type | None] = RemoteOptions
    check_config = staticmethod(check_remote_config)

    def __init__(self, config: DeviceConfig, bus: Bus, options: Any = None) -> None:
        super().__init__(config, bus, options)
        opts: RemoteOptions = self.options
        self._select_codes = protocol.parse_key_list(opts.keys)
        self._debouncer = protocol.KeyDebouncer(int(opts.debounce_ms * 1e6))
        self._transport: Any = None
        self._evdev: Any = None
        self._streams: dict[Any, _Stream] = {}
        self._button_codes: tuple[int, ...] = ()
        self._seq = 0
        self._monotonic_stamps = True
        self.device_names: list[str] = []

    @property
    def is_twin(self) -> bool:
        return self.config.url.startswith("evtwin://")

    def open(self) -> None:
        opts: RemoteOptions = self.options
        self._streams = {}
        if self.is_twin:
            from headrig.drivers.imu.transport import SerialTransport

            twin = twin_from_url(self.config.url)
            self._transport = SerialTransport(self.config.url, 115200, opts.read_timeout_s)
            self._transport.open()
            self._streams[None] = _Stream(opts.layout)
            self._button_codes = tuple(c for c in twin.key_codes)
            self._monotonic_stamps = True
            self.device_names = [twin.name]
            return
        from headrig.drivers.remote import evdev_backend

        devices = evdev_backend.list_input_devices()
        if self.config.url.startswith("/dev/input/"):
            chosen = [d for d in devices if d.path == self.config.url]
            if not chosen:
                raise DeviceOpenError(f"{self.name}: {self.config.url} is not an input device we can open")
        else:
            chosen = evdev_backend.select_devices(devices, self._select_codes, opts.name, opts.uniq)
        if not chosen:
            seen = "; ".join(f"{d.path} {d.name!r}" for d in devices) or "none readable"
            raise DeviceOpenError(
                f"{self.name}: no input device has any of {', '.join(opts.keys)}"
                + (f" with name containing {opts.name!r}" if opts.name else "")
                + (f" and uniq {opts.uniq!r}" if opts.uniq else "")
                + f" (devices: {seen}); is the remote paired and awake?")
        self._evdev = evdev_backend.EvdevSource(chosen, opts.grab, opts.clock == "monotonic",
                                                protocol.record_size(opts.layout))
        self._evdev.open()
        self._monotonic_stamps = self._evdev.clock_is_monotonic
        for info in chosen:
            self._streams[info.path] = _Stream(opts.layout)
        keys = set().union(*(set(d.keys) for d in chosen))
        # the buttons reported (and recorded as Joy) = the wanted keys this remote has, in option order
        self._button_codes = tuple(dict.fromkeys(c for c in self._select_codes if c in keys))
        self.device_names = [f"{d.path} {d.name!r}" for d in chosen]

    def poll(self) -> None:
        opts: RemoteOptions = self.options
        if self._transport is not None:
            data, arrival = self._transport.read_chunk()
            chunks = [(None, data, arrival)] if data else []
        else:
            chunks = self._evdev.read(opts.read_timeout_s)
        for key, data, arrival in chunks:
            self.emit_raw(data, arrival)
            self._handle(self._streams[key], data, arrival)

    def _handle(self, stream: _Stream, data: bytes, arrival_ns: int) -> None:
        offset = monotonic_to_unix_offset_ns() if self._monotonic_stamps else 0
        for decoded in stream.decoder.feed(data):
            if not decoded.valid or decoded.event is None:
                self.count_error("protocol", f"{self.name}: {decoded.error}")
                continue
            changes = stream.tracker.add(decoded.event)
            if stream.tracker.needs_resync:
                self.count_error("dropped", f"{self.name}: kernel dropped input events (SYN_DROPPED)")
                down = self._evdev.keys_down() if self._evdev is not None else sorted(stream.tracker.state)
                changes = stream.tracker.resync(down, decoded.event.time_ns)
            for change in changes:
                if change.code not in self._button_codes:
                    continue  # a key outside the remote's button list (e.g. of a combo node): not ours
                if not self._debouncer.accept(change):
                    continue
                self._publish(change, change.time_ns + offset, arrival_ns, stream.tracker.state)

    def _publish(self, change: protocol.KeyChange, stamp_ns: int, arrival_ns: int, down: set[int]) -> None:
        opts: RemoteOptions = self.options
        self._seq += 1
        names = tuple(protocol.key_name(c) for c in self._button_codes)
        buttons = tuple(1 if c in down else 0 for c in self._button_codes)
        self.emit(opts.topic, RemoteEvent(
            stamp_ns=stamp_ns, key_code=change.code, key_name=change.name, value=change.value, seq=self._seq,
            device=self.name, button_names=names, buttons=buttons, button_codes=self._button_codes),
            arrival_ns)

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._evdev is not None:
            self._evdev.close()
            self._evdev = None

    def extra_diagnostics(self) -> list[tuple[str, str]]:
        return [("input_devices", "; ".join(self.device_names)), ("debounced", str(self._debouncer.suppressed)),
                ("monotonic_stamps", str(self._monotonic_stamps).lower())]
