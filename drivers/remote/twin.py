"""A simulated remote that produces the kernel's input-event bytes.

It plays a script of ``(t_ns, key, value)`` (``t_ns`` after the port opens; value 1 press, 0 release,
2 autorepeat; a bare press in a URL script is followed by its release 100 ms later) and anything pushed
with :meth:`RemoteTwin.press` / :meth:`RemoteTwin.push` by a simulator while it runs. Events are stamped
on the host's monotonic clock, as the kernel does after ``EVIOCSCLOCKID(CLOCK_MONOTONIC)``, and framed
the way a HID keyboard driver sends them (``MSC_SCAN``, ``EV_KEY``, ``SYN_REPORT``).

Behind a port: ``evtwin://NAME`` after :func:`register_twin`, or ``evtwin://?script=KEY_ENTER@0.5``.
Offline (virtual time): :func:`encode_key_script`.
"""

from __future__ import annotations

import heapq
import re
import threading
from collections.abc import Iterable, Sequence
from urllib.parse import parse_qs, urlsplit

from headrig.drivers.remote import protocol
from headrig.errors import ConfigError

ScriptEntry = tuple[int, str, int]

#: keys of an "AB Shutter3"-style remote plus a few presenter keys
DEFAULT_KEYS = ("KEY_VOLUMEUP", "KEY_VOLUMEDOWN", "KEY_ENTER", "KEY_PAGEUP", "KEY_PAGEDOWN", "KEY_B",
                "KEY_NEXTSONG", "KEY_PREVIOUSSONG", "KEY_PLAYPAUSE")
HID_KEYBOARD_USAGE_PAGE = 0x70000


def encode_key_script(entries: Iterable[ScriptEntry], t0_ns: int = 0, layout: protocol.Layout = "64"
                      ) -> list[tuple[int, bytes]]:
    """Offline: (time ns, bytes of that packet) for each scripted key change, stamped ``t0_ns + t``."""
    out = []
    for t, key, value in sorted(entries, key=lambda e: e[0]):
        code = protocol.key_code(key)
        events = protocol.key_packet(t0_ns + t, code, value, HID_KEYBOARD_USAGE_PAGE | (code & 0xFFFF))
        out.append((t0_ns + t, protocol.encode_events(events, layout)))
    return out


class RemoteTwin:
    """One simulated remote; ``keys`` are its capabilities (what device selection sees)."""

    def __init__(self, script: Sequence[ScriptEntry] = (), keys: Sequence[str] = DEFAULT_KEYS,
                 name: str = "headrig simulated remote", layout: protocol.Layout = "64") -> None:
        self.name = name
        self.keys = tuple(keys)
        try:
            self.key_codes = tuple(protocol.parse_key_list(self.keys))
        except ValueError as exc:
            raise ConfigError(f"remote twin: {exc}") from exc
        self.layout: protocol.Layout = layout
        self._script = list(script)
        for _, key, _value in self._script:
            if protocol.key_code(key) not in self.key_codes:
                raise ConfigError(f"remote twin: scripted key {key} is not one of its keys {self.keys}")
        self._lock = threading.Lock()
        self._queue: list[tuple[int, int, int, int]] = []  # (mono ns, order, code, value)
        self._order = 0
        self._open_mono: int | None = None
        self._last_mono = 0

    def open(self, mono_ns: int) -> None:
        with self._lock:
            if self._open_mono is None:
                self._open_mono = mono_ns
                for t, key, value in self._script:
                    self._enqueue(mono_ns + t, protocol.key_code(key), value)

    def close(self) -> None:
        pass

    def _enqueue(self, mono_ns: int, code: int, value: int) -> None:
        self._order += 1
        heapq.heappush(self._queue, (mono_ns, self._order, code, value))

    def push(self, mono_ns: int, key: str, value: int) -> None:
        """Queue a key change at monotonic time ``mono_ns`` (simulators and tests)."""
        code = protocol.key_code(key)
        if code not in self.key_codes:
            raise ConfigError(f"remote twin has no key {key} (keys: {', '.join(self.keys)})")
        with self._lock:
            self._enqueue(mono_ns, code, value)

    def press(self, key: str, mono_ns: int, hold_ns: int = 100_000_000) -> None:
        """A press now and its release ``hold_ns`` later."""
        self.push(mono_ns, key, protocol.KEY_PRESSED)
        self.push(mono_ns + hold_ns, key, protocol.KEY_RELEASED)

    def bytes_until(self, mono_ns: int) -> bytes:
        out = bytearray()
        with self._lock:
            while self._queue and self._queue[0][0] <= mono_ns:
                t, _, code, value = heapq.heappop(self._queue)
                t = max(t, self._last_mono)  # the kernel's clock never runs backwards
                self._last_mono = t
                events = protocol.key_packet(t, code, value, HID_KEYBOARD_USAGE_PAGE | (code & 0xFFFF))
                out += protocol.encode_events(events, self.layout)
        return bytes(out)

    def receive(self, data: bytes, mono_ns: int) -> None:
        pass  # LED writes etc. are ignored

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self._queue)


_TWINS: dict[str, RemoteTwin] = {}


def register_twin(name: str, twin: RemoteTwin) -> str:
    """Make ``evtwin://NAME`` open ``twin``; returns that URL."""
    _TWINS[name] = twin
    return f"evtwin://{name}"


def unregister_twin(name: str) -> None:
    _TWINS.pop(name, None)


def parse_script(text: str) -> list[ScriptEntry]:
    """``KEY_A@0.5,KEY_B@1.0:1,KEY_B@1.2:0``: key@seconds[:value]; a bare press gets a release 100 ms on."""
    out: list[ScriptEntry] = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        try:
            key, _, rest = item.partition("@")
            at, _, value = rest.partition(":")
            t = round(float(at) * 1e9)
            protocol.key_code(key)
        except (ValueError, KeyError) as exc:
            raise ConfigError(f"evtwin script item {item!r}: expected KEY_NAME@seconds[:value] ({exc})") from exc
        if value:
            out.append((t, key, int(value)))
        else:
            out += [(t, key, 1), (t + 100_000_000, key, 0)]
    return out


def twin_from_url(url: str) -> RemoteTwin:
    parts = urlsplit(url)
    if parts.scheme != "evtwin":
        raise ConfigError(f"expected an evtwin:// URL, found {url!r}")
    if parts.netloc:
        twin = _TWINS.get(parts.netloc)
        if twin is None:
            raise ConfigError(f"no remote twin registered as {parts.netloc!r} "
                              f"(registered: {', '.join(sorted(_TWINS)) or 'none'})")
        return twin
    q = {k: v[-1] for k, v in parse_qs(parts.query).items()}
    unknown = sorted(set(q) - {"script", "keys", "layout"})
    if unknown:
        raise ConfigError(f"{url}: unknown option {unknown[0]!r} (known: keys, layout, script)")
    script = parse_script(q.get("script", ""))
    # "+" separates keys (it arrives as a space after URL decoding)
    keys = tuple(re.split(r"[+\s]+", q["keys"].strip())) if "keys" in q else DEFAULT_KEYS
    layout = q.get("layout", "64")
    if layout not in ("64", "32"):
        raise ConfigError(f"{url}: layout must be 64 or 32, found {layout!r}")
    return RemoteTwin(script, keys, layout="32" if layout == "32" else "64")
