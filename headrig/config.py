"""Rig configuration: TOML (stdlib ``tomllib``) into frozen dataclasses.

Every key has a documented default (the dataclass field defaults below); an unknown key is an error that
names the key and the file. :func:`dataclass_from_table` is the one generic loader; device kinds declare
their own options dataclass (see :mod:`headrig.registry`) and scene files use the same loader.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from headrig.errors import ConfigError

T = TypeVar("T")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against annotation ``tp``; convert lists to tuples and tables to dataclasses."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(tp)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(value, option, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else
                          f"{where}: expected {_type_name(tp)}, found {value!r}")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: expected one of {', '.join(map(repr, allowed))}, found {value!r}")
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, found {value!r}")
        return dataclass_from_table(tp, value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected an array, found {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected an array of {len(args)} values, found {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, Mapping, typing.Mapping) or tp in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, found {value!r}")
        args = typing.get_args(tp)
        if args:
            return {str(k): _coerce(v, args[1], f"{where}.{k}") for k, v in value.items()}
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, found {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{where}: expected a finite number, found {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, found {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, found {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, found {value!r}")
        return value
    return value


def dataclass_from_table(cls: type[T], table: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from a TOML table; unknown keys and wrong types raise :class:`ConfigError`.

    ``where`` names the place in messages, e.g. ``"rig.toml: [recorder]"``.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known keys: {known})")
    kwargs = {}
    for name, value in table.items():
        kwargs[name] = _coerce(value, hints[name], f"{where}.{name}" if where else name)
    missing = [
        n for n, f in fields.items()
        if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{where}: missing required key {missing[0]!r}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning syntax errors into a :class:`ConfigError` that names the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file {p} does not exist") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc


# --------------------------------------------------------------------------- the rig file


@dataclass(frozen=True)
class Extrinsics:
    """Pose of a device frame in its parent (default ``head``): translation in mm, roll-pitch-yaw in degrees
    (rotation applied as Rz(yaw)·Ry(pitch)·Rx(roll), fixed axes, as ROS ``rpy``)."""

    parent: str = "head"
    translation_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DeviceConfig:
    """One ``[[device]]`` entry.

    ``kind`` picks the driver (``urg``, ``imu``, ``stereo``, ``remote``, ``pattern``); ``url`` is a pyserial
    URL, a ``/dev/input`` path, a camera index/path, depending on the kind. ``options`` are kind-specific and
    checked against the kind's options dataclass.
    """

    name: str
    kind: str
    url: str = ""
    frame_id: str = ""
    enabled: bool = True
    extrinsics: Extrinsics = field(default_factory=Extrinsics)
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RecorderConfig:
    """``[recorder]``: where and how MCAP files are written."""

    enabled: bool = True
    output_dir: str = "recordings/out"
    prefix: str = "headrig"
    compression: typing.Literal["zstd", "none"] = "zstd"
    chunk_size_kib: int = 1024
    flush_interval_s: float = 1.0
    fsync: bool = True
    split_duration_s: float = 300.0
    split_size_mb: float = 2048.0
    image_format: typing.Literal["raw", "png"] = "raw"
    topics: tuple[str, ...] = ("*",)
    exclude_topics: tuple[str, ...] = ()
    queue_size: int = 4096
    snapshot_duration_s: float = 30.0
    device_name: str = ""

    def __post_init__(self) -> None:
        if self.chunk_size_kib < 1:
            raise ValueError(f"chunk_size_kib must be >= 1, found {self.chunk_size_kib}")
        if self.split_duration_s <= 0 or self.split_size_mb <= 0:
            raise ValueError("split_duration_s and split_size_mb must be > 0")
        if self.queue_size < 16:
            raise ValueError(f"queue_size must be >= 16, found {self.queue_size}")


@dataclass(frozen=True)
class LiveConfig:
    """``[live]``: the Foxglove WebSocket view of the bus (``headrig run --live``); loopback by default."""

    host: str = "127.0.0.1"
    port: int = 8765
    topics: tuple[str, ...] = ("*",)


@dataclass(frozen=True)
class ModesConfig:
    """``[modes]``: what each remote button does.

    ``buttons`` maps a Linux key name (``KEY_VOLUMEUP``, ``BTN_LEFT``…) to a mode (``room``, ``door``,
    ``table``, ``chair``, ``furniture``, ``box``, ``cylinder``, ``articulated``, ``idle``) or an action
    (``record_toggle``, ``snapshot``). ``debounce_ms``: presses of one key closer than this are one press.
    """

    buttons: Mapping[str, str] = field(default_factory=dict)
    debounce_ms: float = 50.0
    initial_mode: str = "idle"


@dataclass(frozen=True)
class RigConfig:
    """The whole rig file."""

    name: str = "headrig"
    devices: tuple[DeviceConfig, ...] = ()
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    live: LiveConfig = field(default_factory=LiveConfig)
    modes: ModesConfig = field(default_factory=ModesConfig)
    diagnostics_period_s: float = 1.0
    source: str = ""

    def device(self, name: str) -> DeviceConfig:
        for dev in self.devices:
            if dev.name == name:
                return dev
        raise ConfigError(f"{self.source or 'rig config'}: no device named {name!r}")


MODE_NAMES = ("idle", "room", "door", "table", "chair", "furniture", "box", "cylinder", "articulated")
BUTTON_ACTIONS = ("record_toggle", "snapshot")


def parse_rig(table: Mapping[str, Any], source: str = "rig config") -> RigConfig:
    """Validate a parsed rig table (``[rig]``, ``[[device]]``, ``[recorder]``, ``[live]``, ``[modes]``)."""
    known = {"rig", "device", "recorder", "live", "modes"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    rig = dict(table.get("rig", {}))
    unknown = sorted(set(rig) - {"name", "diagnostics_period_s"})
    if unknown:
        raise ConfigError(f"{source}: [rig]: unknown key {unknown[0]!r} (known keys: diagnostics_period_s, name)")
    devices = []
    raw_devices = table.get("device", [])
    if not isinstance(raw_devices, list):
        raise ConfigError(f"{source}: 'device' must be an array of tables ([[device]])")
    names: set[str] = set()
    for i, raw in enumerate(raw_devices):
        dev = dataclass_from_table(DeviceConfig, raw, f"{source}: [[device]] #{i + 1}")
        if dev.name in names:
            raise ConfigError(f"{source}: two devices are named {dev.name!r}")
        names.add(dev.name)
        from headrig import registry  # late: the registry imports driver option classes lazily

        registry.validate_device_options(dev, f"{source}: [[device]] {dev.name!r}")
        if not dev.frame_id:
            dev = dataclasses.replace(dev, frame_id=dev.name)
        devices.append(dev)
    recorder = dataclass_from_table(RecorderConfig, table.get("recorder", {}), f"{source}: [recorder]")
    live = dataclass_from_table(LiveConfig, table.get("live", {}), f"{source}: [live]")
    modes = dataclass_from_table(ModesConfig, table.get("modes", {}), f"{source}: [modes]")
    for key, action in modes.buttons.items():
        if action not in MODE_NAMES and action not in BUTTON_ACTIONS:
            raise ConfigError(
                f"{source}: [modes.buttons] {key} = {action!r}: expected a mode "
                f"({', '.join(MODE_NAMES)}) or an action ({', '.join(BUTTON_ACTIONS)})"
            )
    if modes.initial_mode not in MODE_NAMES:
        raise ConfigError(f"{source}: [modes] initial_mode {modes.initial_mode!r} is not a mode")
    period = rig.get("diagnostics_period_s", 1.0)
    return RigConfig(
        name=_coerce(rig.get("name", "headrig"), str, f"{source}: [rig].name"),
        devices=tuple(devices),
        recorder=recorder,
        live=live,
        modes=modes,
        diagnostics_period_s=_coerce(period, float, f"{source}: [rig].diagnostics_period_s"),
        source=source,
    )


def load_rig(path: str | Path) -> RigConfig:
    """Load and validate a rig TOML file."""
    return parse_rig(load_toml(path), str(path))
