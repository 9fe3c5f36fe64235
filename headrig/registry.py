"""Name → implementation tables for everything pluggable: device kinds, CLI subcommands, decoders,
benchmarks and modelers.

Entries are ``"module:attribute"`` strings imported on first use, so ``headrig --help`` does not pay for
OpenCV. Third-party packages add entries through entry points in the groups ``headrig.devices``,
``headrig.commands``, ``headrig.decoders``, ``headrig.benches``, ``headrig.modelers`` and
``headrig.replay_stages``.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

from headrig.errors import ConfigError

if TYPE_CHECKING:
    from headrig.config import DeviceConfig

#: device kind -> Device subclass (see headrig.device.Device)
DEVICE_KINDS: dict[str, str] = {
    "pattern": "headrig.testsource:PatternDevice",
    "urg": "headrig.drivers.urg.driver:UrgDevice",
    "imu": "headrig.drivers.imu.device:ImuDevice",
    "remote": "headrig.drivers.remote.device:RemoteDevice",
    "stereo": "headrig.drivers.stereo.device:StereoDevice",
    "depth": "headrig.drivers.depth.device:DepthDevice",
}

#: subcommand -> module with ``add_arguments(parser)`` and ``main(args) -> int`` (and a docstring = help)
COMMANDS: dict[str, str] = {
    "run": "headrig.cli.run",
    "replay": "headrig.cli.replay",
    "info": "headrig.cli.info",
    "salvage": "headrig.cli.salvage",
    "bench": "headrig.cli.bench",
    "decode": "headrig.cli.decode",
    "batch": "headrig.cli.batch",
    "capture": "headrig.capture",
    "calibrate": "headrig.cli.calibrate",
    "simulate": "headrig.sim.cli_simulate",
    "demo": "headrig.sim.cli_demo",
    "eval": "headrig.cli.eval",
}

#: ``headrig decode FORMAT`` -> callable(path, as_json: bool, out) -> int
DECODERS: dict[str, str] = {
    "urg": "headrig.drivers.urg.decode:decode_file",
    "xsens": "headrig.drivers.imu.cli:decode_xsens",
    "witmotion": "headrig.drivers.imu.cli:decode_witmotion",
    "evdev": "headrig.drivers.remote.cli:decode_evdev",
    "evdev32": "headrig.drivers.remote.cli:decode_evdev32",
}

#: ``headrig bench AREA`` -> callable(args: list[str]) -> dict (the JSON printed last)
BENCHES: dict[str, str] = {
    "recorder": "headrig.benchmarks.recorder:run",
    "modelers": "headrig.benchmarks.modelers:run",
    "batch": "headrig.benchmarks.batch:run",
    "urg": "headrig.drivers.urg.bench:run",
    "imu": "headrig.benchmarks.imu:run",
    "stereo": "headrig.benchmarks.stereo:run",
    "sim": "headrig.sim.bench:run",
    "articulated": "headrig.benchmarks.articulated:run",
    "articulated-accuracy": "headrig.benchmarks.articulated_accuracy:run",
    "vo": "headrig.benchmarks.vo:run",
    "modelers_cloud": "headrig.benchmarks.modelers_cloud:run",
}

#: mode name -> Modeler class (see headrig.modeling)
MODELERS: dict[str, str] = {
    "room": "headrig.modelers.room:RoomModeler",
    "door": "headrig.modelers.door:DoorModeler",
    "table": "headrig.modelers.table:TableModeler",
    "articulated": "headrig.modelers.articulated:ArticulatedModeler",
    "chair": "headrig.modelers.chair:ChairModeler",
    "furniture": "headrig.modelers.furniture:FurnitureModeler",
    "box": "headrig.modelers.box:BoxModeler",
    "cylinder": "headrig.modelers.cylinder:CylinderModeler",
}

#: offline processing stages `headrig replay` (and batch, simulate) can run before the modelers, in this
#: order: name -> module with ``add_arguments(parser)`` and ``create(args) -> Stage | None`` (None = not
#: asked for). A stage is what headrig.pipeline.Pipeline runs (``handle(envelope, emit)``, ``close(emit)``).
REPLAY_STAGES: dict[str, str] = {
    "modes": "headrig.modes",
    "ground_truth_poses": "headrig.sim.gt_poses",
    "vo": "headrig.odometry",
}

#: stages the daemon (`headrig run`) runs live on the bus: name -> callable(rig: RigConfig) returning
#: None (not configured) or (stage, input message types); each runs as a headrig.pipeline.BusStage.
LIVE_STAGES: dict[str, str] = {
    "modes": "headrig.modes:live_stage",
    "vo": "headrig.odometry:live_stage",
}

_GROUPS = {
    "headrig.devices": DEVICE_KINDS,
    "headrig.commands": COMMANDS,
    "headrig.decoders": DECODERS,
    "headrig.benches": BENCHES,
    "headrig.modelers": MODELERS,
    "headrig.replay_stages": REPLAY_STAGES,
    "headrig.live_stages": LIVE_STAGES,
}
_plugins_loaded = False


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for group, table in _GROUPS.items():
        for ep in entry_points(group=group):
            table.setdefault(ep.name, ep.value)


def resolve(spec: str) -> Any:
    """Import ``"package.module:attr"`` (or a bare module path) and return the object."""
    module_name, _, attr = spec.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr) if attr else module


def lookup(table: dict[str, str], name: str, what: str) -> Any:
    _load_plugins()
    spec = table.get(name)
    if spec is None:
        known = ", ".join(sorted(table)) or "none"
        raise ConfigError(f"unknown {what} {name!r} (known: {known})")
    return resolve(spec)


def names(table: dict[str, str]) -> list[str]:
    _load_plugins()
    return sorted(table)


def device_class(kind: str) -> Any:
    return lookup(DEVICE_KINDS, kind, "device kind")


def validate_device_options(dev: DeviceConfig, where: str) -> Any:
    """Check a device entry's ``options`` against its kind's ``Options`` dataclass; return the options."""
    from headrig.config import dataclass_from_table

    try:
        cls = device_class(dev.kind)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    options_cls = getattr(cls, "Options", None)
    if options_cls is None:
        if dev.options:
            raise ConfigError(f"{where}: device kind {dev.kind!r} takes no options")
        return None
    checker = getattr(cls, "check_config", None)
    options = dataclass_from_table(options_cls, dev.options, f"{where}: options")
    if checker is not None:
        checker(dev, options, where)
    return options
