"""The rig as the simulator needs it: which devices, their frames, extrinsics, topics and the button map.

The simulator reads an ordinary rig file (``[[device]]`` entries with ``kind``, ``frame_id``, ``extrinsics``;
``[modes.buttons]``). Without one it uses :data:`DEFAULT_SIM_RIG_TOML`, the paper's rig: a colour stereo
head, two URG-04LX (one scanning the horizontal plane, one the vertical plane through the line of sight), an
IMU, a Bluetooth remote and, for the articulated mode, a Kinect-like depth camera.

Extrinsics follow :class:`headrig.config.Extrinsics`: ``p_parent = R · p_child + t`` with
``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (ROS fixed-axis rpy), translation in mm.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from headrig.config import DeviceConfig, ModesConfig, dataclass_from_table, load_toml
from headrig.errors import ConfigError
from headrig.messages import FrameTransform, TransformBatch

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

#: Linux input key codes (linux/input-event-codes.h) of the keys a remote may use
KEY_CODES: dict[str, int] = {
    "KEY_ESC": 1, "KEY_1": 2, "KEY_2": 3, "KEY_3": 4, "KEY_4": 5, "KEY_5": 6, "KEY_6": 7, "KEY_7": 8,
    "KEY_8": 9, "KEY_9": 10, "KEY_0": 11, "KEY_Q": 16, "KEY_W": 17, "KEY_E": 18, "KEY_R": 19, "KEY_T": 20,
    "KEY_A": 30, "KEY_S": 31, "KEY_D": 32, "KEY_ENTER": 28, "KEY_SPACE": 57, "KEY_B": 48, "KEY_N": 49,
    "KEY_M": 50, "KEY_F1": 59, "KEY_F2": 60, "KEY_F3": 61, "KEY_F4": 62, "KEY_F5": 63, "KEY_F6": 64,
    "KEY_F7": 65, "KEY_F8": 66, "KEY_F9": 67, "KEY_F10": 68, "KEY_UP": 103, "KEY_PAGEUP": 104,
    "KEY_LEFT": 105, "KEY_RIGHT": 106, "KEY_DOWN": 108, "KEY_PAGEDOWN": 109, "KEY_VOLUMEDOWN": 114,
    "KEY_VOLUMEUP": 115, "KEY_NEXT": 407, "KEY_PREVIOUS": 412, "KEY_PLAYPAUSE": 164, "KEY_NEXTSONG": 163,
    "KEY_PREVIOUSSONG": 165, "BTN_LEFT": 272, "BTN_RIGHT": 273, "BTN_SOUTH": 304, "BTN_A": 304,
    "BTN_EAST": 305, "BTN_B": 305, "BTN_NORTH": 307, "BTN_X": 307, "BTN_WEST": 308, "BTN_Y": 308,
    "BTN_MODE": 316, "BTN_1": 257, "BTN_2": 258,
}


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
        return FrameTransform(stamp_ns, parent, self.frame_id, tuple(float(v) / 1000.0 for v in self.trans_mm),
                              matrix_to_quat_xyzw(self.rot))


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

    def key_for(self, mode: str) -> str:
        try:
            return self.buttons[mode]
        except KeyError:
            raise ConfigError(f"{self.source or 'rig'}: no remote button is mapped to mode {mode!r} "
                              f"([modes.buttons] maps {dict(self.buttons)})") from None

    def laser_topic(self, dev: SimDevice) -> str:
        return f"/laser/{dev.config.name}/scan"

    def transforms(self, stamp_ns: int, baseline_mm: float, right_rot: np.ndarray) -> TransformBatch:
        """``/tf_static``: every sensor frame in ``head`` (the right camera from the stereo calibration)."""
        out = []
        for dev in (self.stereo, *self.lasers, self.imu, self.depth):
            if dev is None:
                continue
            out.append(dev.mount.transform(stamp_ns))
        if self.stereo is not None:
            right = right_camera_mount(self.stereo.mount, baseline_mm, right_rot)
            out.append(right.transform(stamp_ns))
        return TransformBatch(tuple(out), static=True)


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
    """Read the parts of a rig table the simulator uses (device options are the drivers' to check)."""
    raw_devices = table.get("device", [])
    if not isinstance(raw_devices, list):
        raise ConfigError(f"{source}: 'device' must be an array of tables ([[device]])")
    devices = []
    for i, raw in enumerate(raw_devices):
        dev = dataclass_from_table(DeviceConfig, raw, f"{source}: [[device]] #{i + 1}")
        if not dev.frame_id:
            dev = dataclasses.replace(dev, frame_id=dev.name)
        if dev.enabled:
            devices.append(dev)
    modes = dataclass_from_table(ModesConfig, table.get("modes", {}), f"{source}: [modes]")
    by_kind: dict[str, list[SimDevice]] = {}
    for dev in devices:
        by_kind.setdefault(dev.kind, []).append(SimDevice(dev, _mount(dev)))
    for kind in ("stereo", "imu", "remote", "depth"):
        if len(by_kind.get(kind, [])) > 1:
            raise ConfigError(f"{source}: the simulator drives one {kind} device, found "
                              f"{len(by_kind[kind])}")
    buttons: dict[str, str] = {}
    for key, action in modes.buttons.items():
        if key not in KEY_CODES:
            raise ConfigError(f"{source}: [modes.buttons] key {key!r} is not a known Linux key name")
        buttons.setdefault(action, key)
    name = table.get("rig", {}).get("name", "headrig")

    def one(kind: str) -> SimDevice | None:
        items = by_kind.get(kind, [])
        return items[0] if items else None

    return SimRig(name=str(name), stereo=one("stereo"), lasers=tuple(by_kind.get("urg", [])), imu=one("imu"),
                  remote=one("remote"), depth=one("depth"), buttons=buttons, source=source, table=table)


def load_sim_rig(path: str | Path | None = None) -> SimRig:
    """The rig file at ``path``, or the default simulated rig."""
    if path is None:
        import tomllib

        return parse_sim_rig(tomllib.loads(DEFAULT_SIM_RIG_TOML), "default simulated rig")
    return parse_sim_rig(load_toml(path), str(path))
