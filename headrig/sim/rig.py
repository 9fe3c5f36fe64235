"""The rig as the simulator needs it: which devices, their frames, extrinsics, topics and the button map.

The simulator reads an ordinary rig file (``[[device]]`` entries with ``kind``, ``frame_id``, ``extrinsics``;
``[modes.buttons]``). Without one it uses :data:`DEFAULT_SIM_RIG_TOML`, the paper's rig: a colour stereo
head, two URG-04LX (one scanning the horizontal plane, one the vertical plane through the line of sight), an
IMU, a Bluetooth remote and, for the articulated mode, a Kinect-like depth camera.

Extrinsics follow :class:`headrig.config.Extrinsics`: ``p_parent = R · p_child + t`` with
``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (ROS fixed-axis rpy), translation in mm.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from headrig.config import DeviceConfig, ModesConfig, RigConfig, load_toml, parse_rig
from headrig.errors import ConfigError
from headrig.messages import FrameTransform

DEFAULT_SIM_RIG_TOML = """
[rig]
name = "headrig-sim"

[[device]]
name = "stereo"
kind = "stereo"
url = "twin://stereo"
frame_id = "camera_left"
# left camera optical frame (z forward, x right, y down) in head; the right camera is baseline_mm to its +x
extrinsics = { parent = "head", translation_mm = [90.0, 45.0, 30.0], rpy_deg = [-90.0, 0.0, -90.0] }

[[device]]
name = "horizontal"
kind = "urg"
url = "urgtwin://horizontal"
frame_id = "laser_horizontal"
extrinsics = { parent = "head", translation_mm = [70.0, 0.0, 75.0], rpy_deg = [0.0, 0.0, 0.0] }

[[device]]
name = "vertical"
kind = "urg"
url = "urgtwin://vertical"
frame_id = "laser_vertical"
# scans the vertical plane through the line of sight: laser +y points up
extrinsics = { parent = "head", translation_mm = [75.0, 0.0, -45.0], rpy_deg = [90.0, 0.0, 0.0] }

[[device]]
name = "imu"
kind = "imu"
url = "imutwin://imu"
frame_id = "imu"
extrinsics = { parent = "head", translation_mm = [-20.0, 0.0, 95.0], rpy_deg = [0.0, 0.0, 0.0] }

[[device]]
name = "remote"
kind = "remote"
url = "evtwin://remote"
frame_id = "remote"

[[device]]
name = "depth"
kind = "depth"
url = "twin://depth"
frame_id = "camera_depth"
extrinsics = { parent = "head", translation_mm = [85.0, 0.0, 60.0], rpy_deg = [-90.0, 0.0, -90.0] }

[modes.buttons]
KEY_1 = "room"
KEY_2 = "door"
KEY_3 = "table"
KEY_4 = "chair"
KEY_5 = "furniture"
KEY_6 = "box"
KEY_7 = "cylinder"
KEY_8 = "articulated"
KEY_0 = "idle"
KEY_R = "record_toggle"
KEY_S = "snapshot"
"""

def rpy_matrix(rpy_deg: tuple[float, float, float] | list[float]) -> np.ndarray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll) from (roll, pitch, yaw) in degrees."""
    r, p, y = np.radians(np.asarray(rpy_deg, dtype=float))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_quat_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rot).as_quat()  # x, y, z, w
    if q[3] < 0:
        q = -q
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


@dataclass(frozen=True)
class Mount:
    """Where a sensor frame sits in ``head``: ``p_head = rot @ p_sensor + trans_mm``."""

    frame_id: str
    rot: np.ndarray
    trans_mm: np.ndarray

    def transform(self, stamp_ns: int, parent: str = "head") -> FrameTransform:
        t = self.trans_mm
        return FrameTransform(stamp_ns, parent, self.frame_id, (float(t[0]) / 1000.0, float(t[1]) / 1000.0,
                                                                 float(t[2]) / 1000.0), matrix_to_quat_xyzw(self.rot))


@dataclass(frozen=True)
class SimDevice:
    config: DeviceConfig
    mount: Mount


@dataclass(frozen=True)
class SimRig:
    """The devices the simulator feeds, by kind; ``buttons`` maps a mode or action to its key name."""

    name: str
    stereo: SimDevice | None
    lasers: tuple[SimDevice, ...]
    imu: SimDevice | None
    remote: SimDevice | None
    depth: SimDevice | None
    buttons: Mapping[str, str] = field(default_factory=dict)
    source: str = ""
    table: Mapping[str, Any] = field(default_factory=dict)
    #: the whole rig as the daemon loads it (device options checked by their drivers)
    config: RigConfig = field(default_factory=RigConfig)

    @property
    def modes(self) -> ModesConfig:
        return self.config.modes

    def key_for(self, mode: str) -> str:
        try:
            return self.buttons[mode]
        except KeyError:
            raise ConfigError(f"{self.source or 'rig'}: no remote button is mapped to mode {mode!r} "
                              f"([modes.buttons] maps {dict(self.buttons)})") from None

    def laser_topic(self, dev: SimDevice) -> str:
        """The scan topic the URG driver publishes for ``dev`` (its ``topic`` option, else from its name)."""
        from headrig.drivers.urg.driver import default_topic

        return str(dev.config.options.get("topic") or default_topic(dev.config.name))

    @property
    def devices(self) -> tuple[SimDevice, ...]:
        return tuple(d for d in (self.stereo, *self.lasers, self.imu, self.remote, self.depth) if d is not None)


def right_camera_mount(left: Mount, baseline_mm: float, right_rot: np.ndarray) -> Mount:
    """The right camera: ``baseline_mm`` along the left camera's +x, rotated by ``right_rot`` (left→right)."""
    trans = left.trans_mm + left.rot @ np.array([baseline_mm, 0.0, 0.0])
    return Mount("camera_right", left.rot @ right_rot, trans)


def _mount(dev: DeviceConfig) -> Mount:
    ext = dev.extrinsics
    if ext.parent != "head":
        raise ConfigError(f"device {dev.name!r}: the simulator needs extrinsics relative to 'head', found "
                          f"parent {ext.parent!r}")
    return Mount(dev.frame_id or dev.name, rpy_matrix(ext.rpy_deg), np.asarray(ext.translation_mm, float))


def parse_sim_rig(table: Mapping[str, Any], source: str = "rig") -> SimRig:
    """A rig table as the simulator uses it (loaded and checked as the daemon loads it)."""
    return sim_rig_from_config(parse_rig(table, source), table)


def sim_rig_from_config(config: RigConfig, table: Mapping[str, Any] | None = None) -> SimRig:
    """The devices of a loaded rig by kind, with their mounts and the button map."""
    from headrig.drivers.remote.protocol import key_code

    source = config.source or "rig"
    by_kind: dict[str, list[SimDevice]] = {}
    for dev in config.devices:
        if dev.enabled:
            by_kind.setdefault(dev.kind, []).append(SimDevice(dev, _mount(dev)))
    for kind in ("stereo", "imu", "remote", "depth"):
        if len(by_kind.get(kind, [])) > 1:
            raise ConfigError(f"{source}: the simulator drives one {kind} device, found "
                              f"{len(by_kind[kind])}")
    unsupported = sorted(set(by_kind) - {"stereo", "urg", "imu", "remote", "depth"})
    if unsupported:
        raise ConfigError(f"{source}: the simulator has no model for device kind {unsupported[0]!r} "
                          "(it simulates stereo, urg, imu, remote and depth devices)")
    buttons: dict[str, str] = {}
    for key, action in config.modes.buttons.items():
        try:
            key_code(key)
        except KeyError:
            raise ConfigError(f"{source}: [modes.buttons] key {key!r} is not a known Linux key name") from None
        buttons.setdefault(action, key)

    def one(kind: str) -> SimDevice | None:
        items = by_kind.get(kind, [])
        return items[0] if items else None

    return SimRig(name=config.name, stereo=one("stereo"), lasers=tuple(by_kind.get("urg", [])), imu=one("imu"),
                  remote=one("remote"), depth=one("depth"), buttons=buttons, source=source, table=table or {},
                  config=config)


def load_sim_rig(path: str | Path | None = None) -> SimRig:
    """The rig file at ``path``, or the default simulated rig."""
    if path is None:
        import tomllib

        return parse_sim_rig(tomllib.loads(DEFAULT_SIM_RIG_TOML), "default simulated rig")
    return parse_sim_rig(load_toml(path), str(path))
