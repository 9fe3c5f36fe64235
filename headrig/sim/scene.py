"""Scene files: a TOML description of a room, its furniture and the objects the wearer models.

Lengths are millimetres, angles degrees. The scene frame is x east, y north, z up, floor at z = 0; the room
spans x ∈ [0, W], y ∈ [0, D]. A wall is named by its plane: ``x0`` (x = 0), ``x1`` (x = W), ``y0`` (y = 0),
``y1`` (y = D); positions along a wall (``offset_mm``) are measured from the wall's low-coordinate end.

The rig's ``world`` frame is ENU like the scene, with its origin on the floor at the operator's start point:
``p_world = p_scene - (start_x, start_y, 0)`` (no rotation). :meth:`Scene.scene_to_world` applies it.

Every table is loaded with :func:`headrig.config.dataclass_from_table` into the frozen dataclasses below, so an
unknown key is an error naming the key and the file; the dataclass defaults are the documented defaults
(docs/sim.md lists them all).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from headrig.config import dataclass_from_table, load_toml
from headrig.errors import ConfigError

Wall = Literal["x0", "x1", "y0", "y1"]
WALLS: tuple[str, ...] = ("x0", "x1", "y0", "y1")
RGB = tuple[int, int, int]


def _positive(name: str, *values: float) -> None:
    for v in values:
        if not v > 0:
            raise ValueError(f"{name} must be > 0, found {v}")


def _rgb(name: str, value: tuple[int, ...]) -> None:
    if any(not 0 <= c <= 255 for c in value):
        raise ValueError(f"{name} must be three integers 0..255, found {list(value)}")


# --------------------------------------------------------------------------- room and operator


@dataclass(frozen=True)
class RoomSpec:
    """``[room]``: the box the wearer stands in."""

    size_mm: tuple[float, float, float] = (5000.0, 4000.0, 2500.0)
    #: wall thickness (door jambs are this deep)
    wall_thickness_mm: float = 120.0
    floor: Literal["carpet", "wood", "tiles"] = "carpet"
    wall_rgb: RGB = (232, 229, 220)
    #: posters, a whiteboard, sockets and skirting placed on the walls from the scene seed (texture for the
    #: cameras; they are flat and do not change what the lasers see)
    decor: bool = True
    #: depth of the space behind each door (a corridor); beyond the URG's 5.6 m it gives no return
    corridor_depth_mm: float = 2000.0

    def __post_init__(self) -> None:
        _positive("size_mm", *self.size_mm)
        _positive("wall_thickness_mm", self.wall_thickness_mm)
        _positive("corridor_depth_mm", self.corridor_depth_mm)
        _rgb("wall_rgb", self.wall_rgb)


@dataclass(frozen=True)
class OperatorSpec:
    """``[operator]``: the wearer. ``start_mm`` defaults to the room centre."""

    start_mm: tuple[float, float] | None = None
    #: 0 = facing +y (north), counter-clockwise positive
    start_yaw_deg: float = 0.0
    #: the rig's ``head`` origin is at eye height above the floor
    eye_height_mm: float = 1600.0
    walk_speed_mps: float = 0.9
    hand: Literal["right", "left"] = "right"
    sleeves: Literal["short", "long"] = "short"
    skin_rgb: RGB = (224, 172, 140)
    shirt_rgb: RGB = (60, 80, 130)
    #: scale of the natural head motion (sway, bob, yaw jitter); 0 = a perfect rail
    head_motion: float = 1.0

    def __post_init__(self) -> None:
        _positive("eye_height_mm", self.eye_height_mm)
        _positive("walk_speed_mps", self.walk_speed_mps)
        if self.head_motion < 0:
            raise ValueError(f"head_motion must be >= 0, found {self.head_motion}")
        _rgb("skin_rgb", self.skin_rgb)
        _rgb("shirt_rgb", self.shirt_rgb)


# --------------------------------------------------------------------------- fixed objects


@dataclass(frozen=True)
class DoorSpec:
    """``[[door]]``: a hinged door in a wall."""

    wall: Wall
    offset_mm: float
    width_mm: float = 800.0
    height_mm: float = 2000.0
    knob_height_mm: float = 900.0
    #: hinge on the opening's low- or high-coordinate edge
    hinge: Literal["low", "high"] = "low"
    swing: Literal["in", "out"] = "in"
    thickness_mm: float = 40.0
    #: how far the wearer opens it
    open_deg: float = 85.0
    rgb: RGB = (196, 170, 128)

    def __post_init__(self) -> None:
        _positive("width_mm", self.width_mm)
        _positive("height_mm", self.height_mm)
        _positive("thickness_mm", self.thickness_mm)
        if not 0 < self.knob_height_mm < self.height_mm:
            raise ValueError(f"knob_height_mm must be inside the door (0..{self.height_mm}), "
                             f"found {self.knob_height_mm}")
        if not 20 <= self.open_deg <= 120:
            raise ValueError(f"open_deg must be 20..120, found {self.open_deg}")
        if self.offset_mm < 0:
            raise ValueError(f"offset_mm must be >= 0, found {self.offset_mm}")
        _rgb("rgb", self.rgb)


@dataclass(frozen=True)
class TableSpec:
    """``[[table]]``: a rectangular table on four legs."""

    center_mm: tuple[float, float]
    #: top, along its own x and y before yaw
    size_mm: tuple[float, float] = (1200.0, 800.0)
    height_mm: float = 700.0
    yaw_deg: float = 0.0
    top_thickness_mm: float = 30.0
    leg_mm: float = 50.0
    rgb: RGB = (150, 105, 65)

    def __post_init__(self) -> None:
        _positive("size_mm", *self.size_mm)
        _positive("top_thickness_mm", self.top_thickness_mm)
        _positive("leg_mm", self.leg_mm)
        if not self.height_mm > self.top_thickness_mm:
            raise ValueError(f"height_mm must exceed top_thickness_mm, found {self.height_mm}")
        _rgb("rgb", self.rgb)


@dataclass(frozen=True)
class ChairSpec:
    """``[[chair]]``: seat, backrest, legs and optionally two armrests."""

    center_mm: tuple[float, float]
    #: direction the seat faces (0 = +y, counter-clockwise positive)
    yaw_deg: float = 0.0
    #: width (across), depth (front to back)
    seat_size_mm: tuple[float, float] = (480.0, 460.0)
    seat_height_mm: float = 440.0
    #: top of the backrest above the floor
    back_height_mm: float = 820.0
    armrests: bool = True
    armrest_height_mm: float = 640.0
    rgb: RGB = (40, 60, 140)
    frame_rgb: RGB = (50, 50, 55)

    def __post_init__(self) -> None:
        _positive("seat_size_mm", *self.seat_size_mm)
        _positive("seat_height_mm", self.seat_height_mm)
        if not self.back_height_mm > self.seat_height_mm + 100:
            raise ValueError(f"back_height_mm must be at least 100 above seat_height_mm, found "
                             f"{self.back_height_mm}")
        if self.armrests and not self.seat_height_mm < self.armrest_height_mm < self.back_height_mm:
            raise ValueError("armrest_height_mm must lie between seat_height_mm and back_height_mm")
        _rgb("rgb", self.rgb)
        _rgb("frame_rgb", self.frame_rgb)


@dataclass(frozen=True)
class FurnitureSpec:
    """``[[furniture]]``: a cabinet or shelf standing against a wall."""

    wall: Wall
    offset_mm: float
    #: width along the wall, depth, height
    size_mm: tuple[float, float, float] = (800.0, 400.0, 1800.0)
    #: cabinet = closed front (two doors with handles); shelf = open boards with books and boxes
    kind: Literal["cabinet", "shelf"] = "cabinet"
    rgb: RGB = (205, 190, 160)

    def __post_init__(self) -> None:
        _positive("size_mm", *self.size_mm)
        if self.offset_mm < 0:
            raise ValueError(f"offset_mm must be >= 0, found {self.offset_mm}")
        _rgb("rgb", self.rgb)


@dataclass(frozen=True)
class BoxSpec:
    """``[[box]]``: a hand-held box (a cereal box by default)."""

    size_mm: tuple[float, float, float] = (195.0, 70.0, 280.0)
    #: printed = a colourful packaging print; plain = one colour with a little texture
    print: Literal["printed", "plain"] = "printed"
    rgb: RGB = (220, 180, 40)

    def __post_init__(self) -> None:
        _positive("size_mm", *self.size_mm)
        _rgb("rgb", self.rgb)


@dataclass(frozen=True)
class CylinderSpec:
    """``[[cylinder]]``: a hand-held cylinder (a drink can by default)."""

    diameter_mm: float = 65.0
    height_mm: float = 165.0
    print: Literal["printed", "plain"] = "printed"
    rgb: RGB = (200, 20, 30)

    def __post_init__(self) -> None:
        _positive("diameter_mm", self.diameter_mm)
        _positive("height_mm", self.height_mm)
        _rgb("rgb", self.rgb)


@dataclass(frozen=True)
class ArticulatedSpec:
    """``[[articulated]]``: a refrigerator or cabinet against a wall with a door (revolute) or drawer
    (prismatic). The part sits in front of the body: the body's front face is ``body depth`` from the wall,
    the part's front face ``body depth + part thickness``."""

    wall: Wall
    offset_mm: float
    kind: Literal["revolute", "prismatic"] = "revolute"
    #: width along the wall, depth, height
    body_size_mm: tuple[float, float, float] = (600.0, 650.0, 1700.0)
    #: the moving door or drawer front: width, thickness, height
    part_size_mm: tuple[float, float, float] = (600.0, 50.0, 1700.0)
    part_bottom_mm: float = 0.0
    #: centre of the part along the wall, from the body's low end; default: centred
    part_center_mm: float | None = None
    hinge: Literal["low", "high"] = "low"
    #: revolute: degrees opened; prismatic: mm pulled out
    travel: float = 90.0
    #: seconds the hand takes to open it
    open_duration_s: float = 10.0
    rgb: RGB = (238, 238, 236)

    def __post_init__(self) -> None:
        _positive("body_size_mm", *self.body_size_mm)
        _positive("part_size_mm", *self.part_size_mm)
        _positive("travel", self.travel)
        _positive("open_duration_s", self.open_duration_s)
        bw, bd, bh = self.body_size_mm
        pw, _pt, ph = self.part_size_mm
        if pw > bw + 1e-6 or self.part_bottom_mm + ph > bh + 1e-6 or self.part_bottom_mm < 0:
            raise ValueError(f"the part ({pw} x {ph} at {self.part_bottom_mm}) must fit the body's front "
                             f"({bw} x {bh})")
        if self.kind == "revolute" and not self.travel <= 135:
            raise ValueError(f"revolute travel must be <= 135 degrees, found {self.travel}")
        if self.kind == "prismatic" and not self.travel < bd:
            raise ValueError(f"prismatic travel must be less than the body depth {bd}, found {self.travel}")
        if self.offset_mm < 0:
            raise ValueError(f"offset_mm must be >= 0, found {self.offset_mm}")
        _rgb("rgb", self.rgb)

    @property
    def part_center_along_mm(self) -> float:
        return self.body_size_mm[0] / 2 if self.part_center_mm is None else self.part_center_mm


@dataclass(frozen=True)
class PosterSpec:
    """``[[poster]]``: a flat picture on a wall (texture for the cameras)."""

    wall: Wall
    offset_mm: float
    bottom_mm: float = 1000.0
    size_mm: tuple[float, float] = (600.0, 800.0)
    kind: Literal["picture", "whiteboard", "calendar"] = "picture"

    def __post_init__(self) -> None:
        _positive("size_mm", *self.size_mm)


# --------------------------------------------------------------------------- sensor models


@dataclass(frozen=True)
class LaserModel:
    """``[sensors.laser]``: the URG-04LX model (both lasers).

    ``accuracy_near_mm`` up to 1 m and ``accuracy_far_fraction`` of the range beyond are the datasheet's
    accuracy (URG-04LX: ±10 mm, ±1 %; the URG-04LX-UG01 datasheet says ±30 mm, ±3 %). The random error is
    Gaussian with σ = ``sigma_fraction`` × accuracy (default: the accuracy is the 3σ bound), plus a constant
    per-unit range offset drawn once with σ = ``unit_bias_sigma_mm``.
    """

    accuracy_near_mm: float = 10.0
    accuracy_far_fraction: float = 0.01
    sigma_fraction: float = 1.0 / 3.0
    unit_bias_sigma_mm: float = 1.0
    range_min_mm: float = 20.0
    range_max_mm: float = 5600.0
    #: beams hitting a surface more obliquely than this give a weak-reflection error code
    max_incidence_deg: float = 82.0
    #: a beam whose footprint straddles a depth step gives a mixed reading between the two surfaces
    #: (URG "veiling"/mixed pixels) with this probability, else error code 7
    mixed_pixel_probability: float = 0.5
    #: beam divergence (full angle) used for the mixed-pixel footprint
    beam_divergence_deg: float = 0.35
    #: scan start jitter of the motor (σ, µs)
    motor_jitter_us: float = 20.0
    #: clock drift of each unit's 24-bit ms counter: drawn per unit with this σ (ppm)
    clock_drift_sigma_ppm: float = 30.0

    def __post_init__(self) -> None:
        _positive("accuracy_near_mm", self.accuracy_near_mm)
        if not self.range_max_mm > self.range_min_mm > 0:
            raise ValueError("need 0 < range_min_mm < range_max_mm")
        if not 0 <= self.mixed_pixel_probability <= 1:
            raise ValueError("mixed_pixel_probability must be 0..1")


@dataclass(frozen=True)
class CameraModel:
    """``[sensors.camera]``: the colour stereo head (Videre STH-DCSG-C: global shutter, Bayer colour)."""

    hfov_deg: float = 81.2
    baseline_mm: float = 90.0
    #: plumb_bob k1, k2, p1, p2, k3 (the same for both cameras)
    distortion: tuple[float, float, float, float, float] = (-0.12, 0.02, 0.0, 0.0, 0.0)
    #: small rotation of the right camera against the ideal parallel rig (degrees, rpy); the calibration
    #: published in camera_info includes it
    right_rotation_deg: tuple[float, float, float] = (0.15, -0.1, 0.05)
    exposure_ms: float = 8.0
    auto_exposure: bool = True
    #: brightness the auto exposure aims at (mean of the linear image)
    target_brightness: float = 0.42
    gain_mismatch: float = 0.03
    #: electrons at full scale (shot noise) and read noise in DN (8-bit)
    full_well_e: float = 6000.0
    read_noise_dn: float = 1.2
    #: optical blur σ in pixels at VGA (halved at QVGA)
    blur_px: float = 0.7
    vignetting: float = 0.25
    bayer: bool = True
    motion_blur: bool = True
    #: frames dropped by the bus on average per 1000 (the driver must notice the sequence gap)
    drop_per_1000: float = 2.0

    def __post_init__(self) -> None:
        if not 20 < self.hfov_deg < 150:
            raise ValueError(f"hfov_deg must be 20..150, found {self.hfov_deg}")
        _positive("baseline_mm", self.baseline_mm)
        _positive("exposure_ms", self.exposure_ms)


@dataclass(frozen=True)
class DepthModel:
    """``[sensors.depth]``: a Kinect-like structured-light depth camera (for the articulated mode).

    Axial noise σ(z) = ``sigma_a_mm`` + ``sigma_b_mm_per_m2`` · (z − 0.4 m)² (Nguyen, Izadi & Lovell 2012),
    depth quantised to 1/``subpixel`` disparity steps of a ``baseline_mm`` projector, holes where the projector
    is shadowed, at grazing angles and near depth edges. ``sigma_override_mm`` > 0 replaces the curve by a
    constant.
    """

    enabled_modes: tuple[str, ...] = ("articulated",)
    width: int = 640
    height: int = 480
    hfov_deg: float = 58.5
    rate_hz: float = 30.0
    range_min_mm: float = 500.0
    range_max_mm: float = 4500.0
    sigma_a_mm: float = 1.2
    sigma_b_mm_per_m2: float = 1.9
    sigma_override_mm: float = 0.0
    baseline_mm: float = 75.0
    subpixel: float = 8.0
    max_incidence_deg: float = 78.0
    edge_hole_px: int = 1

    def __post_init__(self) -> None:
        _positive("width", self.width)
        _positive("height", self.height)
        _positive("rate_hz", self.rate_hz)


@dataclass(frozen=True)
class ImuModel:
    """``[sensors.imu]``: a MEMS IMU (accelerometer, gyroscope, magnetometer), consumer/industrial grade.

    Noise densities are per √Hz; bias instability is modelled as a first-order Gauss-Markov process with
    correlation time ``bias_tau_s`` (its σ is the instability figure); turn-on biases are drawn once.
    """

    rate_hz: float = 125.0
    gyro_noise_dps_rthz: float = 0.01
    gyro_bias_sigma_dps: float = 0.3
    gyro_bias_instability_dph: float = 8.0
    gyro_scale_error: float = 0.003
    accel_noise_ug_rthz: float = 180.0
    accel_bias_sigma_mg: float = 15.0
    accel_bias_instability_ug: float = 60.0
    accel_scale_error: float = 0.003
    bias_tau_s: float = 100.0
    #: axis misalignment (σ, degrees)
    misalignment_deg: float = 0.1
    mag_noise_uT: float = 0.4
    #: residual hard-iron offset after calibration (σ per axis, µT)
    mag_hard_iron_uT: float = 1.0
    #: accelerometer / gyro / magnetometer quantisation steps (the protocol encoders quantise further)
    accel_lsb_mps2: float = 0.0024
    gyro_lsb_dps: float = 0.0076
    mag_lsb_uT: float = 0.15
    #: sample clock drift σ (ppm) of the IMU's counter
    clock_drift_sigma_ppm: float = 20.0

    def __post_init__(self) -> None:
        _positive("rate_hz", self.rate_hz)
        _positive("bias_tau_s", self.bias_tau_s)


@dataclass(frozen=True)
class MagneticSpec:
    """``[magnetic]``: the Earth's field at the site and indoor disturbance.

    Defaults: Tokyo (IGRF 2020: 46 µT, inclination 49.5°); declination 0 means the room's +y is magnetic north.
    ``anomaly_uT`` is the amplitude of a smooth indoor disturbance field (steel in walls and furniture) that
    varies over ~2 m.
    """

    field_uT: float = 46.0
    inclination_deg: float = 49.5
    declination_deg: float = 0.0
    anomaly_uT: float = 1.5

    def __post_init__(self) -> None:
        _positive("field_uT", self.field_uT)


@dataclass(frozen=True)
class TimingSpec:
    """``[sensors.timing]``: transport latency (arrival − acquisition) of each device, mean and jitter (ms)."""

    laser_latency_ms: float = 4.0
    laser_jitter_ms: float = 2.0
    imu_latency_ms: float = 2.0
    imu_jitter_ms: float = 1.0
    camera_latency_ms: float = 18.0
    camera_jitter_ms: float = 3.0
    remote_latency_ms: float = 12.0
    remote_jitter_ms: float = 6.0


@dataclass(frozen=True)
class SensorsSpec:
    """``[sensors]``: the sensor models (``laser``, ``camera``, ``depth``, ``imu``, ``timing``)."""

    laser: LaserModel = field(default_factory=LaserModel)
    camera: CameraModel = field(default_factory=CameraModel)
    depth: DepthModel = field(default_factory=DepthModel)
    imu: ImuModel = field(default_factory=ImuModel)
    timing: TimingSpec = field(default_factory=TimingSpec)


# --------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class Scene:
    """A whole scene file (see the module docstring for frames and units)."""

    seed: int = 0
    name: str = ""
    room: RoomSpec = field(default_factory=RoomSpec)
    operator: OperatorSpec = field(default_factory=OperatorSpec)
    door: tuple[DoorSpec, ...] = ()
    table: tuple[TableSpec, ...] = ()
    chair: tuple[ChairSpec, ...] = ()
    furniture: tuple[FurnitureSpec, ...] = ()
    box: tuple[BoxSpec, ...] = ()
    cylinder: tuple[CylinderSpec, ...] = ()
    articulated: tuple[ArticulatedSpec, ...] = ()
    poster: tuple[PosterSpec, ...] = ()
    magnetic: MagneticSpec = field(default_factory=MagneticSpec)
    sensors: SensorsSpec = field(default_factory=SensorsSpec)
    source: str = ""

    # ------------------------------------------------------------------ frames

    @property
    def start_mm(self) -> tuple[float, float]:
        """The operator's start floor point in scene coordinates (the ``world`` origin)."""
        if self.operator.start_mm is not None:
            return self.operator.start_mm
        w, d, _ = self.room.size_mm
        return (w / 2, d / 2)

    def scene_to_world(self, point_mm: tuple[float, ...] | list[float]) -> list[float]:
        """A scene point (x, y[, z]) in ``world`` coordinates (translation only: world is ENU too)."""
        sx, sy = self.start_mm
        out = [float(point_mm[0]) - sx, float(point_mm[1]) - sy]
        out += [float(v) for v in point_mm[2:]]
        return out

    @property
    def world_from_scene_mm(self) -> tuple[float, float, float]:
        """Translation that takes scene coordinates to world coordinates."""
        sx, sy = self.start_mm
        return (-sx, -sy, 0.0)

    def objects(self, mode: str) -> tuple[Any, ...]:
        """The scene's objects a mode models (``room`` → one pseudo-object, the room)."""
        if mode == "room":
            return (self.room,)
        if mode == "walk":
            return (self.operator,)
        return tuple(getattr(self, mode, ()))

    def modes_present(self) -> list[str]:
        """Modes this scene has something for, in the order the ``all`` session visits them."""
        order = ["room", "door", "table", "chair", "furniture", "articulated", "box", "cylinder"]
        return [m for m in order if self.objects(m)]


_ARRAYS: dict[str, type] = {
    "door": DoorSpec, "table": TableSpec, "chair": ChairSpec, "furniture": FurnitureSpec, "box": BoxSpec,
    "cylinder": CylinderSpec, "articulated": ArticulatedSpec, "poster": PosterSpec,
}
_TABLES: dict[str, type] = {"room": RoomSpec, "operator": OperatorSpec, "magnetic": MagneticSpec,
                            "sensors": SensorsSpec}


def parse_scene(table: Mapping[str, Any], source: str = "scene") -> Scene:
    """Validate a parsed scene table; errors name the file, the table and the key."""
    known = {"seed", "name", *_ARRAYS, *_TABLES}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r} (known keys: {', '.join(sorted(known))})")
    kwargs: dict[str, Any] = {"source": source}
    if "seed" in table:
        seed = table["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{source}: seed: expected a non-negative integer, found {seed!r}")
        kwargs["seed"] = seed
    if "name" in table:
        if not isinstance(table["name"], str):
            raise ConfigError(f"{source}: name: expected a string, found {table['name']!r}")
        kwargs["name"] = table["name"]
    for key, cls in _TABLES.items():
        if key in table:
            if not isinstance(table[key], Mapping):
                raise ConfigError(f"{source}: {key} must be a table ([{key}])")
            kwargs[key] = dataclass_from_table(cls, table[key], f"{source}: [{key}]")
    for key, cls in _ARRAYS.items():
        if key in table:
            raw = table[key]
            if not isinstance(raw, list) or not all(isinstance(r, Mapping) for r in raw):
                raise ConfigError(f"{source}: {key} must be an array of tables ([[{key}]])")
            kwargs[key] = tuple(
                dataclass_from_table(cls, r, f"{source}: [[{key}]] #{i + 1}") for i, r in enumerate(raw)
            )
    scene = Scene(**kwargs)
    check_layout(scene)
    return scene


def load_scene(path: str | Path) -> Scene:
    """Load and validate a scene TOML file."""
    p = Path(path)
    scene = parse_scene(load_toml(p), str(p))
    if not scene.name:
        scene = dataclasses.replace(scene, name=p.stem)
    return scene


# --------------------------------------------------------------------------- layout checks


def wall_length(scene: Scene, wall: str) -> float:
    w, d, _ = scene.room.size_mm
    return d if wall in ("x0", "x1") else w


def wall_frame(scene: Scene, wall: str) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """(origin, along, inward) of a wall in the floor plane: ``origin`` is the wall's low-coordinate end,
    ``along`` the unit direction of increasing offset, ``inward`` the unit normal into the room."""
    w, d, _ = scene.room.size_mm
    return {
        "x0": ((0.0, 0.0), (0.0, 1.0), (1.0, 0.0)),
        "x1": ((w, 0.0), (0.0, 1.0), (-1.0, 0.0)),
        "y0": ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)),
        "y1": ((0.0, d), (1.0, 0.0), (0.0, -1.0)),
    }[wall]


def wall_point(scene: Scene, wall: str, along_mm: float, inward_mm: float) -> tuple[float, float]:
    """Scene floor point at ``along_mm`` along a wall and ``inward_mm`` into the room."""
    (ox, oy), (ax, ay), (nx, ny) = wall_frame(scene, wall)
    return (ox + ax * along_mm + nx * inward_mm, oy + ay * along_mm + ny * inward_mm)


def wall_inward_yaw_deg(wall: str) -> float:
    """Scene yaw (0 = +y, ccw) of the direction pointing into the room from a wall."""
    return {"x0": -90.0, "x1": 90.0, "y0": 0.0, "y1": 180.0}[wall]


def footprints(scene: Scene) -> list[tuple[str, int, list[tuple[float, float]]]]:
    """Floor-plan polygons (scene mm, counter-clockwise) of everything standing on the floor."""
    out: list[tuple[str, int, list[tuple[float, float]]]] = []

    def rect(cx: float, cy: float, sx: float, sy: float, yaw_deg: float) -> list[tuple[float, float]]:
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        pts = [(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2)]
        return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in pts]

    def against(wall: str, offset: float, width: float, depth: float) -> list[tuple[float, float]]:
        return [wall_point(scene, wall, offset, 0), wall_point(scene, wall, offset + width, 0),
                wall_point(scene, wall, offset + width, depth), wall_point(scene, wall, offset, depth)]

    for i, t in enumerate(scene.table):
        out.append(("table", i, rect(t.center_mm[0], t.center_mm[1], t.size_mm[0], t.size_mm[1], t.yaw_deg)))
    for i, c in enumerate(scene.chair):
        sw, sd = c.seat_size_mm
        out.append(("chair", i, rect(c.center_mm[0], c.center_mm[1], sw + (120 if c.armrests else 0),
                                     sd + 60, c.yaw_deg)))
    for i, f in enumerate(scene.furniture):
        out.append(("furniture", i, against(f.wall, f.offset_mm, f.size_mm[0], f.size_mm[1])))
    for i, a in enumerate(scene.articulated):
        depth = a.body_size_mm[1] + a.part_size_mm[1]
        out.append(("articulated", i, against(a.wall, a.offset_mm, a.body_size_mm[0], depth)))
    return out


def _inside_room(scene: Scene, pts: list[tuple[float, float]], tol: float = 0.5) -> bool:
    w, d, _ = scene.room.size_mm
    return all(-tol <= x <= w + tol and -tol <= y <= d + tol for x, y in pts)


def check_layout(scene: Scene) -> None:
    """Reject scenes whose objects stick out of the room, doors that do not fit their wall, and so on."""
    src = scene.source or "scene"
    w, d, h = scene.room.size_mm
    sx, sy = scene.start_mm
    if not (0 < sx < w and 0 < sy < d):
        raise ConfigError(f"{src}: [operator] start_mm {list(scene.start_mm)} is outside the room "
                          f"(0..{w} x 0..{d})")
    if scene.operator.eye_height_mm >= h - 100:
        raise ConfigError(f"{src}: [operator] eye_height_mm {scene.operator.eye_height_mm} does not fit under "
                          f"the ceiling at {h}")
    spans: dict[str, list[tuple[float, float, str]]] = {k: [] for k in WALLS}
    for i, door in enumerate(scene.door):
        where = f"{src}: [[door]] #{i + 1}"
        if door.offset_mm + door.width_mm > wall_length(scene, door.wall):
            raise ConfigError(f"{where}: offset_mm + width_mm = {door.offset_mm + door.width_mm} is longer "
                              f"than wall {door.wall} ({wall_length(scene, door.wall)})")
        if door.height_mm > h - 50:
            raise ConfigError(f"{where}: height_mm {door.height_mm} does not fit under the ceiling at {h}")
        spans[door.wall].append((door.offset_mm, door.offset_mm + door.width_mm, f"[[door]] #{i + 1}"))
    placed: tuple[tuple[str, tuple[Any, ...]], ...] = (("furniture", scene.furniture),
                                                       ("articulated", scene.articulated))
    for kind, objs in placed:
        for i, item in enumerate(objs):
            size = item.size_mm if kind == "furniture" else item.body_size_mm
            where = f"{src}: [[{kind}]] #{i + 1}"
            if item.offset_mm + size[0] > wall_length(scene, item.wall):
                raise ConfigError(f"{where}: offset_mm + width = {item.offset_mm + size[0]} is longer than "
                                  f"wall {item.wall} ({wall_length(scene, item.wall)})")
            if size[2] > h:
                raise ConfigError(f"{where}: height {size[2]} is taller than the room ({h})")
            spans[item.wall].append((item.offset_mm, item.offset_mm + size[0], f"[[{kind}]] #{i + 1}"))
    for wall, wall_spans in spans.items():
        wall_spans.sort()
        for (a0, a1, n0), (b0, _b1, n1) in itertools.pairwise(wall_spans):
            if b0 < a1 - 1e-6:
                raise ConfigError(f"{src}: {n0} and {n1} overlap on wall {wall} ({a0:.0f}..{a1:.0f} and "
                                  f"from {b0:.0f})")
    for kind, i, poly in footprints(scene):
        if not _inside_room(scene, poly):
            raise ConfigError(f"{src}: [[{kind}]] #{i + 1} sticks out of the room (0..{w} x 0..{d})")
    for i, t in enumerate(scene.table):
        if t.height_mm > h:
            raise ConfigError(f"{src}: [[table]] #{i + 1} is taller than the room")
    for i, c in enumerate(scene.chair):
        if c.back_height_mm > h:
            raise ConfigError(f"{src}: [[chair]] #{i + 1} is taller than the room")
    for i, p in enumerate(scene.poster):
        if p.offset_mm + p.size_mm[0] > wall_length(scene, p.wall) or p.bottom_mm + p.size_mm[1] > h:
            raise ConfigError(f"{src}: [[poster]] #{i + 1} does not fit on wall {p.wall}")
    for i, a in enumerate(scene.articulated):
        centre = a.part_center_along_mm
        if centre - a.part_size_mm[0] / 2 < -1e-6 or centre + a.part_size_mm[0] / 2 > a.body_size_mm[0] + 1e-6:
            raise ConfigError(f"{src}: [[articulated]] #{i + 1}: the part does not fit the body's width")
