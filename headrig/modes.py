"""The mode manager: remote presses → ``/headrig/mode`` switches, recording on/off, snapshots.

Rig config::

    [modes]
    buttons = { KEY_VOLUMEUP = "room", KEY_ENTER = "table", KEY_PAGEDOWN = "record_toggle", KEY_B = "snapshot" }
    debounce_ms = 50
    initial_mode = "idle"

A press (value 1; releases and autorepeats do nothing) of a button mapped to a mode switches to that
mode; pressing the button of the mode already active ends it (back to ``idle``); a button mapped to
``idle`` always ends the mode. Each switch is a :class:`~headrig.messages.ModeChange` on ``/headrig/mode``
stamped with the press's own time, so the recorder keeps it and the modeling session
(:mod:`headrig.modeling`) starts and stops the mode's modeler. ``record_toggle`` and ``snapshot`` call
hooks (:class:`ModeHooks`): live, the daemon binds them to its recorder and to a
:class:`~headrig.snapshot.SnapshotBuffer` of the last ``[recorder] snapshot_duration_s``.

The manager only consumes bus messages, so it behaves the same live and on a replayed log: as a pipeline
stage (``handle(envelope, emit)``) or as a live bus stage. Keys are matched by Linux key code (names in
the config may be aliases such as ``BTN_A``), or by name for a foreign log whose Joy channel carries no
codes.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from headrig.bus import Envelope
from headrig.config import BUTTON_ACTIONS, MODE_NAMES, ModesConfig, RigConfig
from headrig.errors import ConfigError
from headrig.messages import LOG_INFO, LOG_WARN, LogRecord, ModeChange, RemoteEvent
from headrig.snapshot import SnapshotBuffer

log = logging.getLogger(__name__)

MODE_TOPIC = "/headrig/mode"
LOG_TOPIC = "/rosout"

Emit = Callable[[Envelope], None]


@dataclass
class ModeHooks:
    """What the manager calls besides publishing; any may be None.

    ``on_mode_change(change)``: e.g. start/stop a modeler directly (the daemon's modeling session follows
    ``/headrig/mode`` itself); ``on_record_toggle(stamp_ns) -> bool | None``: toggle recording, return the
    new state; ``on_snapshot(stamp_ns) -> str | None``: dump a snapshot, return where it goes.
    """

    on_mode_change: Callable[[ModeChange], None] | None = None
    on_record_toggle: Callable[[int], bool | None] | None = None
    on_snapshot: Callable[[int], str | None] | None = None


@dataclass(frozen=True, slots=True)
class ActionRecord:
    stamp_ns: int
    action: str
    key: str
    result: str


def _resolve_buttons(buttons: dict[str, str], where: str) -> tuple[dict[int, str], dict[str, str]]:
    from headrig.drivers.remote.protocol import key_code, key_name

    by_code: dict[int, str] = {}
    by_name: dict[str, str] = {}
    for key, action in buttons.items():
        if action not in MODE_NAMES and action not in BUTTON_ACTIONS:
            raise ConfigError(f"{where}: button {key} = {action!r}: expected a mode ({', '.join(MODE_NAMES)}) "
                              f"or an action ({', '.join(BUTTON_ACTIONS)})")
        try:
            code = key_code(key)
        except KeyError:
            by_name[key] = action  # e.g. BUTTON_3 of a foreign Joy stream
            continue
        by_code[code] = action
        by_name[key] = action
        by_name[key_name(code)] = action
    return by_code, by_name


class ModeManager:
    """Turns :class:`RemoteEvent` s into mode switches and actions (see the module docstring)."""

    name = "modes"

    def __init__(self, modes: ModesConfig, hooks: ModeHooks | None = None, snapshot: SnapshotBuffer | None = None,
                 remote_topics: tuple[str, ...] | None = None, where: str = "[modes]") -> None:
        self.config = modes
        self.hooks = hooks or ModeHooks()
        self.snapshot = snapshot
        self.remote_topics = remote_topics
        self._by_code, self._by_name = _resolve_buttons(dict(modes.buttons), where)
        self.debounce_ns = int(modes.debounce_ms * 1e6)
        self.current_mode = modes.initial_mode
        self.history: list[ModeChange] = []
        self.actions: list[ActionRecord] = []
        self._last_press: dict[str, int] = {}
        self.debounced = 0
        self.unmapped = 0

    # ------------------------------------------------------------------ stage interface

    def handle(self, envelope: Envelope, emit: Emit | None = None) -> None:
        if self.snapshot is not None:
            self.snapshot.add(envelope)
        msg = envelope.message
        if not isinstance(msg, RemoteEvent):
            return
        if self.remote_topics is not None and envelope.topic not in self.remote_topics:
            return
        if msg.value != 1:
            return  # releases and autorepeats do not act
        action = self.action_for(msg)
        if action is None:
            self.unmapped += 1
            return
        key = msg.key_name
        last = self._last_press.get(key)
        if last is not None and msg.stamp_ns - last < self.debounce_ns:
            self.debounced += 1
            return
        self._last_press[key] = msg.stamp_ns
        if action in MODE_NAMES:
            self._switch(action, msg, envelope, emit)
        elif action == "record_toggle":
            self._record_toggle(msg, envelope, emit)
        elif action == "snapshot":
            self._snapshot(msg, envelope, emit)

    def close(self, emit: Emit | None = None) -> None:
        pass

    # ------------------------------------------------------------------ internals

    def action_for(self, event: RemoteEvent) -> str | None:
        if event.key_code >= 0 and event.key_code in self._by_code:
            return self._by_code[event.key_code]
        return self._by_name.get(event.key_name)

    def _out(self, emit: Emit | None, topic: str, message: Any, log_time_ns: int) -> None:
        if emit is not None:
            emit(Envelope(topic, message, log_time_ns))

    def _note(self, emit: Emit | None, envelope: Envelope, level: int, text: str) -> None:
        log.log(logging.WARNING if level >= LOG_WARN else logging.INFO, "%s", text)
        self._out(emit, LOG_TOPIC, LogRecord(envelope.message.stamp_ns, level, "headrig.modes", text),
                  envelope.log_time_ns)

    def _switch(self, target: str, event: RemoteEvent, envelope: Envelope, emit: Emit | None) -> None:
        new = "idle" if target == self.current_mode else target
        if new == self.current_mode:
            return  # "idle" pressed while idle
        change = ModeChange(stamp_ns=event.stamp_ns, mode=new, previous_mode=self.current_mode,
                            reason=f"remote {event.key_name}" + (" (pressed again: mode ended)"
                                                                 if target == self.current_mode else ""))
        self.current_mode = new
        self.history.append(change)
        # log time = the press's arrival: the switch sits next to its cause in the recording
        self._out(emit, MODE_TOPIC, change, envelope.log_time_ns)
        if self.hooks.on_mode_change is not None:
            try:
                self.hooks.on_mode_change(change)
            except Exception:
                log.exception("mode-change hook failed for %s", change)

    def _record_toggle(self, event: RemoteEvent, envelope: Envelope, emit: Emit | None) -> None:
        hook = self.hooks.on_record_toggle
        if hook is None:
            result = "no recorder attached"
            self._note(emit, envelope, LOG_WARN, f"record_toggle ({event.key_name}) pressed: {result}")
        else:
            try:
                state = hook(event.stamp_ns)
                result = "on" if state else "off" if state is not None else "toggled"
                self._note(emit, envelope, LOG_INFO, f"recording {result} ({event.key_name})")
            except Exception as exc:
                result = f"failed: {exc}"
                self._note(emit, envelope, LOG_WARN, f"record_toggle failed: {exc}")
        self.actions.append(ActionRecord(event.stamp_ns, "record_toggle", event.key_name, result))

    def _snapshot(self, event: RemoteEvent, envelope: Envelope, emit: Emit | None) -> None:
        hook = self.hooks.on_snapshot
        if hook is None:
            result = "no snapshot writer attached"
            self._note(emit, envelope, LOG_WARN, f"snapshot ({event.key_name}) pressed: {result}")
        else:
            try:
                where = hook(event.stamp_ns)
                result = f"writing {where}" if where else "written"
                self._note(emit, envelope, LOG_INFO, f"snapshot {result} ({event.key_name})")
            except Exception as exc:
                result = f"failed: {exc}"
                self._note(emit, envelope, LOG_WARN, f"snapshot failed: {exc}")
        self.actions.append(ActionRecord(event.stamp_ns, "snapshot", event.key_name, result))

    # ------------------------------------------------------------------ live wiring

    def bind_daemon(self, daemon: Any) -> None:
        """Live: toggle the daemon's recorder, and dump snapshots next to its recordings."""
        recorder = getattr(daemon, "recorder", None)
        if recorder is not None and self.hooks.on_record_toggle is None:
            self.hooks.on_record_toggle = lambda stamp_ns: bool(recorder.toggle_recording())
        rig: RigConfig | None = getattr(daemon, "rig", None)
        if self.snapshot is not None and self.hooks.on_snapshot is None and rig is not None:
            self.hooks.on_snapshot = snapshot_writer(self.snapshot, Path(rig.recorder.output_dir),
                                                     rig.recorder.prefix, rig.name)


@dataclass
class SnapshotWriter:
    """``on_snapshot`` hook: dumps the buffer to ``DIR/PREFIX-snapshot-TIME.mcap`` from a thread."""

    buffer: SnapshotBuffer
    directory: Path
    prefix: str = "headrig"
    rig_name: str = "headrig"
    written: list[Path] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    def __call__(self, stamp_ns: int) -> str:
        name = time.strftime("%Y%m%d-%H%M%S", time.localtime(stamp_ns / 1e9))
        path = self.directory / f"{self.prefix}-snapshot-{name}-{stamp_ns % 1_000_000_000 // 1_000_000:03d}.mcap"

        def done(result: Any, seconds: float) -> None:
            if isinstance(result, Exception):
                self.failures.append(f"{path}: {result}")
                log.error("snapshot %s failed: %s", path, result)
            else:
                self.written.append(result)
                log.info("snapshot written to %s in %.1f s", result, seconds)

        self.buffer.dump_in_background(path, {"recording": {"rig": self.rig_name, "kind": "snapshot",
                                                            "trigger_stamp_ns": str(stamp_ns)}}, done)
        return str(path)


def snapshot_writer(buffer: SnapshotBuffer, directory: Path, prefix: str = "headrig",
                    rig_name: str = "headrig") -> SnapshotWriter:
    return SnapshotWriter(buffer, directory, prefix, rig_name)


def live_stage(rig: RigConfig) -> tuple[ModeManager, tuple[type, ...] | None] | None:
    """``LIVE_STAGES`` factory: a mode manager when the rig maps any button (None otherwise). With a
    snapshot button it sees every message (to fill the ring buffer), else only remote events."""
    if not rig.modes.buttons:
        return None
    wants_snapshot = "snapshot" in rig.modes.buttons.values()
    snapshot = SnapshotBuffer(rig.recorder.snapshot_duration_s) if wants_snapshot else None
    manager = ModeManager(rig.modes, snapshot=snapshot, where=f"{rig.source or 'rig config'}: [modes]")
    return manager, (None if wants_snapshot else (RemoteEvent,))


# --------------------------------------------------------------------------- replay stage


def add_arguments(group: Any) -> None:
    group.add_argument("--modes-from-remote", metavar="RIG.toml",
                       help="derive mode switches from the log's remote presses with this rig's [modes] "
                            "buttons (for logs without /headrig/mode, e.g. a foreign bag); replay only "
                            "/remote/joy and the sensors (--topics) if the log has its own switches")


def create(args: Any) -> ModeManager | None:
    """``REPLAY_STAGES`` factory: a mode manager when ``--modes-from-remote`` is given."""
    path = getattr(args, "modes_from_remote", None)
    if not path:
        return None
    from headrig.config import load_rig

    rig = load_rig(path)
    if not rig.modes.buttons:
        raise ConfigError(f"{path}: [modes] maps no buttons, so remote presses cannot switch modes")
    return ModeManager(rig.modes, ModeHooks(on_record_toggle=lambda stamp_ns: None,
                                            on_snapshot=lambda stamp_ns: None),
                       where=f"{path}: [modes]")
