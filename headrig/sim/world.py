"""The scene as geometry: the room shell, static parts, and the parts that move (door leaves, articulated
doors and drawers, the wearer's body and arm, hand-held objects) posed from a :class:`WorldState`.

Everything here is in the scene frame (mm). :class:`World` owns the materials; :meth:`World.parts` returns
the posed parts for one instant, which every sensor model casts rays against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from headrig.sim import textures as tx
from headrig.sim.geometry import Box, Cylinder, Hole, Part, Shell, frame_from_z, rot_axis, rot_z
from headrig.sim.scene import ArticulatedSpec, DoorSpec, Scene, wall_frame, wall_inward_yaw_deg

# --------------------------------------------------------------------------- state of the moving things


@dataclass
class HandPose:
    """A hand: ``grip`` point (scene mm) and orientation (columns: across the palm, palm normal towards
    what it holds, along the fingers).

    ``shape``: ``grip`` (fist around a knob or handle at ``grip``), ``flat`` (open hand), ``hold`` (palm
    under an object whose bottom centre is ``grip``; fingers curl up its side ``reach_mm`` ahead of the
    centre, thumb on the other side).
    """

    grip: np.ndarray
    rot: np.ndarray
    shape: str = "grip"
    reach_mm: float = 40.0


@dataclass
class WorldState:
    """What moves at one instant (all angles degrees, travels mm)."""

    door_deg: dict[int, float] = field(default_factory=dict)
    articulated_open: dict[int, float] = field(default_factory=dict)
    hand: HandPose | None = None
    #: (kind, index, rotation, translation of the object's centre) of a hand-held box/cylinder
    held: tuple[str, int, np.ndarray, np.ndarray] | None = None
    #: a second person (who opens an articulated part while the wearer watches): floor point under
    #: their head, heading (rad, x-forward convention) and their hand
    helper: tuple[np.ndarray, float, HandPose] | None = None


def yaw_matrix_scene(yaw_deg: float) -> np.ndarray:
    """Rotation whose +y is the scene-yaw direction (0 = +y, ccw)."""
    return rot_z(yaw_deg)


@dataclass
class WallObjectFrame:
    """Frame of an object standing against a wall: y out of the wall into the room (the way the object
    faces), x to the object's own right (the viewer's left), z up; origin on the wall at the object's
    centre along it."""

    rot: np.ndarray
    origin: np.ndarray
    #: +1 if local x runs with the wall's offset direction, -1 if against it
    along_sign: float

    def along_to_x(self, along_from_object_low_end: float, width: float) -> float:
        return self.along_sign * (along_from_object_low_end - width / 2)


def wall_object_frame(scene: Scene, wall: str, offset: float, width: float) -> WallObjectFrame:
    (ox, oy), (ax, ay), _ = wall_frame(scene, wall)
    rot = rot_z(wall_inward_yaw_deg(wall))
    along = np.array([ax, ay, 0.0])
    sign = float(np.sign(rot[:, 0] @ along))
    centre = np.array([ox + ax * (offset + width / 2), oy + ay * (offset + width / 2), 0.0])
    return WallObjectFrame(rot, centre, sign)


# --------------------------------------------------------------------------- the world


class World:
    """Geometry and materials of a scene."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.lib = tx.MaterialLibrary(scene.seed * 7919 + 17)
        self.rng = np.random.default_rng(scene.seed * 104729 + 3)
        self.static: list[Part] = []
        self.door_leaves: list[tuple[DoorSpec, Part, np.ndarray, np.ndarray, float]] = []
        self.articulated_parts: list[tuple[ArticulatedSpec, Part, np.ndarray, np.ndarray, np.ndarray, float]] = []
        self.held_parts: dict[tuple[str, int], Part] = {}
        self._build_materials()
        self.shell = self._build_shell()
        self._build_static()
        self._build_doors()
        self._build_articulated()
        self._build_held()
        self._build_body()
        self.lib.build()

    # ------------------------------------------------------------------ materials

    def mat(self, name: str, texture: np.ndarray, mm_per_texel: float | tuple[float, float], repeat: bool = True,
            reflectivity: float = 0.8, specular: float = 0.0) -> int:
        mm = (mm_per_texel, mm_per_texel) if isinstance(mm_per_texel, int | float) else mm_per_texel
        return self.lib.add(tx.Material(name, texture, mm, repeat, reflectivity, specular))

    def _build_materials(self) -> None:
        s, r = self.scene, self.lib.rng
        room = s.room
        self.m_wall = self.mat("wall", tx.paint(r, room.wall_rgb), 6.0, reflectivity=0.85)
        self.m_wall_corr = self.mat("corridor_wall", tx.paint(r, (214, 210, 200)), 6.0, reflectivity=0.8)
        if room.floor == "carpet":
            floor = tx.carpet(r, (110, 112, 118))
            self.m_floor = self.mat("floor", floor, 2.0, reflectivity=0.35)
        elif room.floor == "wood":
            self.m_floor = self.mat("floor", tx.wood(r, (170, 125, 80), planks=4), 4.0, reflectivity=0.5)
        else:
            self.m_floor = self.mat("floor", tx.tiles(r, (205, 200, 190)), 1200.0 / 256, reflectivity=0.6)
        self.m_ceiling = self.mat("ceiling", tx.ceiling(r), 600.0 / 256 * 1.0, reflectivity=0.85)
        self.m_metal = self.mat("metal", tx.metal(r), 2.0, reflectivity=0.5, specular=0.5)
        self.m_dark_metal = self.mat("dark_metal", tx.metal(r, (55, 55, 60)), 2.0, reflectivity=0.25,
                                     specular=0.3)
        self.m_skin = self.mat("skin", tx.skin(r, s.operator.skin_rgb), 1.5, reflectivity=0.55)
        self.m_shirt = self.mat("shirt", tx.fabric(r, s.operator.shirt_rgb), 1.0, reflectivity=0.4)
        self.m_trousers = self.mat("trousers", tx.fabric(r, (45, 45, 55)), 1.0, reflectivity=0.25)
        self.m_skirting = self.mat("skirting", tx.paint(r, (245, 245, 240), mottle=0.01), 3.0)

    # ------------------------------------------------------------------ room

    def _build_shell(self) -> Shell:
        s = self.scene
        w, d, h = s.room.size_mm
        shell = Shell(lo=np.zeros(3), hi=np.array([w, d, h]),
                      face_materials=(self.m_wall, self.m_wall, self.m_wall, self.m_wall, self.m_floor,
                                      self.m_ceiling))
        thick = s.room.wall_thickness_mm
        for i, door in enumerate(s.door):
            (ox, oy), (_ax, _ay), (nx, ny) = wall_frame(s, door.wall)
            axis = 0 if door.wall in ("x0", "x1") else 1
            plane = float(ox if axis == 0 else oy)
            lo_along = door.offset_mm
            hi_along = door.offset_mm + door.width_mm
            shell.holes.append(Hole(axis, plane, lo_along, hi_along, 0.0, door.height_mm, i))
            # the corridor: from the wall's inner plane outwards through the wall and beyond
            margin = 1200.0
            depth = thick + s.room.corridor_depth_mm
            lo = np.zeros(3)
            hi = np.zeros(3)
            out_sign = -1.0 if (nx + ny) > 0 else 1.0
            along_axis = 1 - axis
            lo[along_axis], hi[along_axis] = lo_along - margin, hi_along + margin
            a, b = plane, plane + out_sign * depth
            lo[axis], hi[axis] = min(a, b), max(a, b)
            lo[2], hi[2] = 0.0, h
            shell.corridor_lo.append(lo)
            shell.corridor_hi.append(hi)
            shell.corridor_materials.append((self.m_wall_corr,) * 4 + (self.m_floor, self.m_ceiling))
        return shell

    def _wall_box(self, wall: str, along0: float, along1: float, z0: float, z1: float, out0: float,
                  out1: float, mat: int, tag: str, refl: float = 0.8) -> Box:
        """A box given by wall coordinates: along the wall, height, and distance into the room (negative =
        into the wall)."""
        s = self.scene
        (ox, oy), (ax, ay), (nx, ny) = wall_frame(s, wall)
        pa = (along0 + along1) / 2
        po = (out0 + out1) / 2
        cx = ox + ax * pa + nx * po
        cy = oy + ay * pa + ny * po
        half_along = abs(along1 - along0) / 2
        half_out = abs(out1 - out0) / 2
        if wall in ("x0", "x1"):
            half = np.array([half_out, half_along, (z1 - z0) / 2])
        else:
            half = np.array([half_along, half_out, (z1 - z0) / 2])
        return Box(np.array([cx, cy, (z0 + z1) / 2]), half, materials=(mat,), tag=tag, reflectivity=refl)

    def _build_static(self) -> None:
        s = self.scene
        _w, _d, h = s.room.size_mm
        thick = s.room.wall_thickness_mm
        r = self.lib.rng
        # door jambs and lintels: the inside of the wall around each opening
        for i, door in enumerate(s.door):
            a0, a1 = door.offset_mm, door.offset_mm + door.width_mm
            boxes = [
                self._wall_box(door.wall, a0 - 150, a0, 0, h, -thick, 0, self.m_wall, f"door{i}:jamb"),
                self._wall_box(door.wall, a1, a1 + 150, 0, h, -thick, 0, self.m_wall, f"door{i}:jamb"),
                self._wall_box(door.wall, a0, a1, door.height_mm, h, -thick, 0, self.m_wall, f"door{i}:lintel"),
            ]
            self.static.append(Part(f"door{i}:frame", boxes))
        # skirting boards along each wall, interrupted by doors
        if s.room.decor:
            self._decor()
        for i, poster in enumerate(s.poster):
            self._poster(poster.wall, poster.offset_mm, poster.bottom_mm, poster.size_mm, poster.kind,
                         f"poster{i}")
        for i, t in enumerate(s.table):
            self.static.append(self._table(i, t, r))
        for i, c in enumerate(s.chair):
            self.static.append(self._chair(i, c, r))
        for i, f in enumerate(s.furniture):
            self.static.append(self._furniture(i, f, r))

    def _poster(self, wall: str, offset: float, bottom: float, size: tuple[float, float], kind: str, tag: str
                ) -> None:
        r = self.lib.rng
        if kind == "whiteboard":
            tex = tx.whiteboard(r)
        elif kind == "calendar":
            tex = tx.calendar(r)
        else:
            tex = tx.picture(r)
        if wall in ("y0", "x1"):  # seen from the room, u runs right to left on these walls
            tex = np.ascontiguousarray(tex[:, ::-1])
        th, tw = tex.shape[:2]
        m = self.mat(tag, tex, (size[0] / tw, size[1] / th), repeat=False, reflectivity=0.7)
        # a few mm proud of the wall; only its room-facing side shows
        box = self._wall_box(wall, offset, offset + size[0], bottom, bottom + size[1], 0.0, 4.0, m, tag)
        face = {"x0": 1, "x1": 0, "y0": 3, "y1": 2}[wall]
        mats = [self.m_wall] * 6
        mats[face] = m
        box.materials = tuple(mats)
        self.static.append(Part(tag, [box]))

    def _decor(self) -> None:
        """Skirting boards, sockets, a light switch and a couple of pictures per wall, from the seed."""
        s = self.scene
        w, d, _h = s.room.size_mm
        r = self.rng
        occupied: dict[str, list[tuple[float, float]]] = {k: [] for k in ("x0", "x1", "y0", "y1")}
        for door in s.door:
            occupied[door.wall].append((door.offset_mm - 200, door.offset_mm + door.width_mm + 200))
        for f in s.furniture:
            occupied[f.wall].append((f.offset_mm, f.offset_mm + f.size_mm[0]))
        for a in s.articulated:
            occupied[a.wall].append((a.offset_mm, a.offset_mm + a.body_size_mm[0]))
        for p in s.poster:
            occupied[p.wall].append((p.offset_mm - 100, p.offset_mm + p.size_mm[0] + 100))
        boards = []
        for wall in ("x0", "x1", "y0", "y1"):
            length = d if wall in ("x0", "x1") else w
            cuts = sorted(occupied[wall])
            pos = 0.0
            spans = []
            gaps = sorted((dr.offset_mm, dr.offset_mm + dr.width_mm) for dr in s.door if dr.wall == wall)
            for g0, g1 in gaps:
                spans.append((pos, g0))
                pos = g1
            spans.append((pos, length))
            for a0, a1 in spans:
                if a1 - a0 > 20:
                    boards.append(self._wall_box(wall, a0, a1, 0.0, 70.0, 0.0, 12.0, self.m_skirting,
                                                 "skirting", 0.8))
            # pictures where the wall is free
            for k in range(2):
                pw, ph = float(r.uniform(400, 900)), float(r.uniform(400, 700))
                for _attempt in range(20):
                    a0 = float(r.uniform(200, max(length - pw - 200, 201)))
                    if a0 + pw > length - 100:
                        continue
                    if all(a0 + pw < c0 or a0 > c1 for c0, c1 in cuts):
                        kind = "whiteboard" if (k == 0 and wall == "x0") else ("calendar" if r.random() < 0.25
                                                                              else "picture")
                        self._poster(wall, a0, float(r.uniform(1000, 1500)), (pw, ph), kind,
                                     f"decor:{wall}:{k}")
                        cuts.append((a0 - 100, a0 + pw + 100))
                        break
            # a socket near the floor
            a0 = float(r.uniform(300, max(length - 400, 301)))
            if all(a0 + 90 < c0 or a0 > c1 for c0, c1 in cuts):
                boards.append(self._wall_box(wall, a0, a0 + 85, 250, 335, 0.0, 8.0, self.m_skirting, "socket"))
        if boards:
            self.static.append(Part("skirting", boards))

    # ------------------------------------------------------------------ furniture

    def _table(self, i: int, t, r: np.random.Generator) -> Part:
        top_m = self.mat(f"table{i}:top", tx.wood(r, t.rgb), 1.5, reflectivity=0.45)
        sx, sy = t.size_mm
        th = t.top_thickness_mm
        leg = t.leg_mm
        boxes = [Box(np.array([0.0, 0.0, t.height_mm - th / 2]), np.array([sx / 2, sy / 2, th / 2]),
                     materials=(top_m,), tag=f"table{i}:top", reflectivity=0.45)]
        inset = 40.0 + leg / 2
        for ex in (-1, 1):
            for ey in (-1, 1):
                boxes.append(Box(np.array([ex * (sx / 2 - inset), ey * (sy / 2 - inset), (t.height_mm - th) / 2]),
                                 np.array([leg / 2, leg / 2, (t.height_mm - th) / 2]), materials=(self.m_metal,),
                                 tag=f"table{i}:leg", reflectivity=0.5))
        # apron under the top
        for ex in (-1, 1):
            boxes.append(Box(np.array([ex * (sx / 2 - inset), 0.0, t.height_mm - th - 40]),
                             np.array([10.0, sy / 2 - inset, 40.0]), materials=(self.m_metal,), tag="apron"))
        part = Part(f"table{i}", boxes)
        return part.set_pose(rot_z(t.yaw_deg), np.array([t.center_mm[0], t.center_mm[1], 0.0]))

    def _chair(self, i: int, c, r: np.random.Generator) -> Part:
        fab = self.mat(f"chair{i}:fabric", tx.fabric(r, c.rgb), 0.8, reflectivity=0.35)
        frame = self.mat(f"chair{i}:frame", tx.metal(r, c.frame_rgb), 2.0, reflectivity=0.3, specular=0.3)
        sw, sd = c.seat_size_mm
        seat_th = 60.0
        sh = c.seat_height_mm
        back_th = 55.0
        boxes = [Box(np.array([0.0, 0.0, sh - seat_th / 2]), np.array([sw / 2, sd / 2, seat_th / 2]),
                     materials=(fab,), tag=f"chair{i}:seat", reflectivity=0.35)]
        back_z0 = sh + 40.0
        boxes.append(Box(np.array([0.0, -sd / 2 + back_th / 2, (back_z0 + c.back_height_mm) / 2]),
                         np.array([sw / 2 - 10, back_th / 2, (c.back_height_mm - back_z0) / 2]),
                         rot=np.eye(3), materials=(fab,), tag=f"chair{i}:back", reflectivity=0.35))
        cyls = []
        leg_r = 14.0
        for ex in (-1, 1):
            for ey in (-1, 1):
                h_leg = sh - seat_th
                cyls.append(Cylinder(np.array([ex * (sw / 2 - 35), ey * (sd / 2 - 35), h_leg / 2]), leg_r, h_leg / 2,
                                     materials=(frame,), tag=f"chair{i}:leg", reflectivity=0.3))
            # backrest posts
            cyls.append(Cylinder(np.array([ex * (sw / 2 - 40), -sd / 2 + back_th / 2, (sh + back_z0) / 2]), 12.0,
                                 (back_z0 - sh) / 2 + 5, materials=(frame,), tag=f"chair{i}:post"))
        if c.armrests:
            ah = c.armrest_height_mm
            for ex in (-1, 1):
                x_arm = ex * (sw / 2 + 35)
                boxes.append(Box(np.array([x_arm, -0.05 * sd, ah - 15]), np.array([30.0, 0.4 * sd, 15.0]),
                                 materials=(fab,), tag=f"chair{i}:armrest", reflectivity=0.35))
                for along in (-0.3, 0.25):
                    cyls.append(Cylinder(np.array([x_arm, along * sd, (sh - seat_th + ah - 30) / 2]), 11.0,
                                         (ah - 30 - (sh - seat_th)) / 2, materials=(frame,), tag=f"chair{i}:armpost"))
        part = Part(f"chair{i}", boxes, cyls)
        return part.set_pose(rot_z(c.yaw_deg), np.array([c.center_mm[0], c.center_mm[1], 0.0]))

    def _furniture(self, i: int, f, r: np.random.Generator) -> Part:
        fw, fd, fh = f.size_mm
        frame = wall_object_frame(self.scene, f.wall, f.offset_mm, fw)
        body = self.mat(f"furniture{i}:body", tx.wood(r, f.rgb), 2.0, reflectivity=0.6)
        boxes = []
        if f.kind == "cabinet":
            front_tex = tx.wood(r, f.rgb, 256)
            # two doors: a vertical gap in the middle and shadow lines at the edges
            front_tex[:, 126:130] = (front_tex[:, 126:130] * 0.35).astype(np.uint8)
            front_tex[:, :3] = (front_tex[:, :3] * 0.5).astype(np.uint8)
            front_tex[:, -3:] = (front_tex[:, -3:] * 0.5).astype(np.uint8)
            front_tex[:3] = (front_tex[:3] * 0.5).astype(np.uint8)
            front_tex[-10:] = (front_tex[-10:] * 0.6).astype(np.uint8)
            front = self.mat(f"furniture{i}:front", front_tex, (fw / 256, fh / 256), repeat=False, reflectivity=0.6)
            mats = [body] * 6
            mats[3] = front  # +y: towards the room
            boxes.append(Box(np.array([0.0, fd / 2, fh / 2]), np.array([fw / 2, fd / 2, fh / 2]), materials=tuple(mats),
                             tag=f"furniture{i}:body", reflectivity=0.6))
            for ex in (-1, 1):
                boxes.append(Box(np.array([ex * 40.0, fd + 15, min(1000.0, fh * 0.55)]),
                                 np.array([8.0, 15.0, min(80.0, fh * 0.06)]), materials=(self.m_metal,),
                                 tag=f"furniture{i}:handle", reflectivity=0.5))
        else:
            panel = 18.0
            boxes.append(Box(np.array([-fw / 2 + panel / 2, fd / 2, fh / 2]), np.array([panel / 2, fd / 2, fh / 2]),
                             materials=(body,), tag=f"furniture{i}:side"))
            boxes.append(Box(np.array([fw / 2 - panel / 2, fd / 2, fh / 2]), np.array([panel / 2, fd / 2, fh / 2]),
                             materials=(body,), tag=f"furniture{i}:side"))
            boxes.append(Box(np.array([0.0, 6.0, fh / 2]), np.array([fw / 2, 6.0, fh / 2]), materials=(body,),
                             tag=f"furniture{i}:back"))
            n_boards = max(int(fh // 380), 2)
            book_tex = tx.books(r)
            books = self.mat(f"furniture{i}:books", book_tex, (1.2, 1.2), reflectivity=0.5)
            for k in range(n_boards + 1):
                z = k * (fh - panel) / n_boards + panel / 2
                boxes.append(Box(np.array([0.0, fd / 2, z]), np.array([fw / 2 - panel, fd / 2, panel / 2]),
                                 materials=(body,), tag=f"furniture{i}:board"))
                if k < n_boards:
                    gap = (fh - panel) / n_boards - panel
                    bh = min(gap * 0.8, 260.0)
                    bw = (fw - 2 * panel) * float(r.uniform(0.5, 0.9))
                    bd = fd * 0.7
                    x0 = -fw / 2 + panel + bw / 2 + float(r.uniform(0, (fw - 2 * panel) - bw))
                    mats = [books] * 6
                    boxes.append(Box(np.array([x0, 12 + bd / 2, z + panel / 2 + bh / 2]),
                                     np.array([bw / 2, bd / 2, bh / 2]), materials=tuple(mats),
                                     tag=f"furniture{i}:books", reflectivity=0.5))
        part = Part(f"furniture{i}", boxes)
        return part.set_pose(frame.rot, frame.origin)

    # ------------------------------------------------------------------ doors

    def _build_doors(self) -> None:
        s = self.scene
        thick = s.room.wall_thickness_mm
        r = self.lib.rng
        for i, door in enumerate(s.door):
            frame = wall_object_frame(s, door.wall, door.offset_mm, door.width_mm)
            leaf_m = self.mat(f"door{i}:leaf", tx.wood(r, door.rgb), 3.0, reflectivity=0.7)
            w = door.width_mm - 6.0
            h = door.height_mm - 8.0
            th = door.thickness_mm
            # hinge at the low or high end of the opening (in wall offsets), as local x
            hinge_along = 0.0 if door.hinge == "low" else door.width_mm
            hinge_x = frame.along_to_x(hinge_along, door.width_mm)
            free_dir = -np.sign(hinge_x)  # from the hinge towards the free edge along local x
            if door.swing == "in":
                hinge_y, leaf_y = -5.0, -th / 2  # leaf's room face flush, 5 mm into the opening
                open_normal = 1.0
            else:
                hinge_y, leaf_y = -thick + 5.0, th / 2
                open_normal = -1.0
            # leaf in the hinge frame: x towards the free edge
            leaf = Box(np.array([free_dir * (w / 2 + 3), leaf_y, 4.0 + h / 2]), np.array([w / 2, th / 2, h / 2]),
                       materials=(leaf_m,), tag=f"door{i}:leaf", reflectivity=0.7)
            knob_x = free_dir * (w + 3 - 65.0)
            knob = Cylinder(np.array([knob_x, leaf_y, door.knob_height_mm]), 26.0, th / 2 + 65.0,
                            rot=frame_from_z(np.array([0.0, 1.0, 0.0])), materials=(self.m_metal,),
                            tag=f"door{i}:knob", reflectivity=0.5)
            rose = Cylinder(np.array([knob_x, leaf_y, door.knob_height_mm]), 32.0, th / 2 + 8.0,
                            rot=frame_from_z(np.array([0.0, 1.0, 0.0])), materials=(self.m_metal,),
                            tag=f"door{i}:rose", reflectivity=0.5)
            part = Part(f"door{i}:leaf", [leaf], [knob, rose])
            hinge_local = np.array([hinge_x, hinge_y, 0.0])
            hinge_scene = frame.origin + frame.rot @ hinge_local
            # opening turns the free edge towards +y (in) or -y (out)
            turn_sign = float(np.sign(np.cross([free_dir, 0, 0], [0, open_normal, 0])[2]))
            self.door_leaves.append((door, part, frame.rot, hinge_scene, turn_sign))
            part.set_pose(frame.rot, hinge_scene)

    def door_knob_scene(self, i: int, angle_deg: float, side: str = "room") -> np.ndarray:
        """Centre of the door's knob grip (on the room or far side) at an opening angle, scene mm."""
        _door, part, rot, hinge, turn = self.door_leaves[i]
        knob = part.cylinders[0]
        offset = knob.half_height - 30.0
        # knob axis is local +y of the hinge frame (room side)
        p_local = knob.center + np.array([0.0, offset if side == "room" else -offset, 0.0])
        r_open = rot @ rot_z(turn * angle_deg)
        return r_open @ p_local + hinge

    def door_pose(self, i: int, angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
        _door, _part, rot, hinge, turn = self.door_leaves[i]
        return rot @ rot_z(turn * angle_deg), hinge

    # ------------------------------------------------------------------ articulated

    def _build_articulated(self) -> None:
        s = self.scene
        r = self.lib.rng
        for i, a in enumerate(s.articulated):
            bw, bd, bh = a.body_size_mm
            pw, pt, ph = a.part_size_mm
            frame = wall_object_frame(s, a.wall, a.offset_mm, bw)
            body_m = self.mat(f"articulated{i}:body", tx.paint(r, a.rgb, mottle=0.012), 3.0, reflectivity=0.85,
                              specular=0.4)
            inner_m = self.mat(f"articulated{i}:inner", tx.paint(r, (228, 232, 236), mottle=0.02), 3.0,
                               reflectivity=0.85)
            food = self.mat(f"articulated{i}:food", tx.print_face(r, 128, 128, (200, 120, 60), "front"),
                            1.2, reflectivity=0.6)
            p = 30.0
            boxes = [
                Box(np.array([-bw / 2 + p / 2, bd / 2, bh / 2]), np.array([p / 2, bd / 2, bh / 2]),
                    materials=(body_m,), tag=f"articulated{i}:side", reflectivity=0.85),
                Box(np.array([bw / 2 - p / 2, bd / 2, bh / 2]), np.array([p / 2, bd / 2, bh / 2]),
                    materials=(body_m,), tag=f"articulated{i}:side", reflectivity=0.85),
                Box(np.array([0.0, bd / 2, bh - p / 2]), np.array([bw / 2 - p, bd / 2, p / 2]),
                    materials=(body_m,), tag=f"articulated{i}:top", reflectivity=0.85),
                Box(np.array([0.0, bd / 2, p / 2]), np.array([bw / 2 - p, bd / 2, p / 2]),
                    materials=(body_m,), tag=f"articulated{i}:bottom", reflectivity=0.85),
                Box(np.array([0.0, p / 2, bh / 2]), np.array([bw / 2 - p, p / 2, bh / 2 - p]),
                    materials=(inner_m,), tag=f"articulated{i}:back", reflectivity=0.85),
            ]
            # front panels around the part's opening
            pc = frame.along_to_x(a.part_center_along_mm, bw)
            x0, x1 = pc - pw / 2, pc + pw / 2
            z0, z1 = a.part_bottom_mm, a.part_bottom_mm + ph
            front = []
            if x0 > -bw / 2 + 1:
                front.append((-bw / 2, x0, 0.0, bh))
            if x1 < bw / 2 - 1:
                front.append((x1, bw / 2, 0.0, bh))
            if z0 > 1:
                front.append((x0, x1, 0.0, z0))
            if z1 < bh - 1:
                front.append((x0, x1, z1, bh))
            for fx0, fx1, fz0, fz1 in front:
                boxes.append(Box(np.array([(fx0 + fx1) / 2, bd - p / 2, (fz0 + fz1) / 2]),
                                 np.array([(fx1 - fx0) / 2, p / 2, (fz1 - fz0) / 2]), materials=(body_m,),
                                 tag=f"articulated{i}:front", reflectivity=0.85))
            if a.kind == "revolute":
                # shelves and a few things on them
                inner_depth = bd - p - 120.0
                n_sh = max(int((z1 - z0) // 420), 1)
                for k in range(1, n_sh + 1):
                    z = z0 + k * (z1 - z0) / (n_sh + 1)
                    boxes.append(Box(np.array([pc, p + inner_depth / 2, z]), np.array([pw / 2 - p, inner_depth / 2, 4.0]),
                                     materials=(inner_m,), tag=f"articulated{i}:shelf", reflectivity=0.7))
                    for _ in range(2):
                        ow, od, oh = r.uniform(60, 140), r.uniform(60, 140), r.uniform(80, 200)
                        ox = pc + float(r.uniform(-pw / 2 + p + ow / 2, pw / 2 - p - ow / 2))
                        boxes.append(Box(np.array([ox, p + 20 + od / 2, z + 4 + oh / 2]),
                                         np.array([ow / 2, od / 2, oh / 2]), materials=(food,),
                                         tag=f"articulated{i}:item", reflectivity=0.6))
            self.static.append(Part(f"articulated{i}:body", boxes).set_pose(frame.rot, frame.origin))
            # the moving part, in the joint frame
            part_m = self.mat(f"articulated{i}:part", tx.paint(r, a.rgb, mottle=0.012), 3.0, reflectivity=0.85,
                              specular=0.4)
            inner_part = self.mat(f"articulated{i}:part_inner", tx.paint(r, (225, 228, 232), mottle=0.03), 2.0,
                                  reflectivity=0.8)
            mats = [part_m] * 6
            mats[2] = inner_part  # -y: towards the body
            if a.kind == "revolute":
                pc_a = a.part_center_along_mm
                hinge_along = pc_a - pw / 2 if a.hinge == "low" else pc_a + pw / 2
                hinge_x = frame.along_to_x(hinge_along, bw)
                free = 1.0 if hinge_x < pc else -1.0
                # joint at the front-outer corner of the hinge edge
                joint = np.array([hinge_x, bd + pt, z0])
                door = [Box(np.array([free * pw / 2, -pt / 2, ph / 2]), np.array([pw / 2, pt / 2, ph / 2]),
                            materials=tuple(mats), tag=f"articulated{i}:door", reflectivity=0.85)]
                # door bins on the inner side
                n_bins = max(int(ph // 450), 1)
                for k in range(n_bins):
                    zb = ph * (k + 0.7) / (n_bins + 0.5)
                    door.append(Box(np.array([free * pw / 2, -pt - 45.0, zb]), np.array([pw / 2 - 50, 45.0, 40.0]),
                                    materials=(inner_part,), tag=f"articulated{i}:bin", reflectivity=0.8))
                    door.append(Box(np.array([free * pw / 2, -pt - 40.0, zb + 30 + 55]),
                                    np.array([pw / 2 - 80, 30.0, 55.0]), materials=(food,),
                                    tag=f"articulated{i}:bin_item", reflectivity=0.6))
                handle_x = free * (pw - 45.0)
                handle_z = min(ph * 0.55, 1100.0 - z0) if ph > 600 else ph / 2
                door.append(Box(np.array([handle_x, 25.0, handle_z]), np.array([12.0, 25.0, min(150.0, ph * 0.3)]),
                                materials=(self.m_metal,), tag=f"articulated{i}:handle", reflectivity=0.5))
                part = Part(f"articulated{i}:part", door)
                turn = float(np.sign(np.cross([free, 0, 0], [0, 1, 0])[2]))
                handle_local = np.array([handle_x, 50.0, handle_z])
                self.articulated_parts.append((a, part, frame.rot, frame.origin + frame.rot @ joint,
                                               handle_local, turn))
                part.set_pose(frame.rot, frame.origin + frame.rot @ joint)
            else:
                joint = np.array([pc, bd + pt, z0])
                dd = bd - 2 * p - 20
                drawer = [
                    Box(np.array([0.0, -pt / 2, ph / 2]), np.array([pw / 2, pt / 2, ph / 2]), materials=tuple(mats),
                        tag=f"articulated{i}:front", reflectivity=0.85),
                    Box(np.array([-pw / 2 + 40, -pt - dd / 2, ph / 2 - 10]), np.array([8.0, dd / 2, ph / 2 - 30]),
                        materials=(inner_part,), tag=f"articulated{i}:dside", reflectivity=0.8),
                    Box(np.array([pw / 2 - 40, -pt - dd / 2, ph / 2 - 10]), np.array([8.0, dd / 2, ph / 2 - 30]),
                        materials=(inner_part,), tag=f"articulated{i}:dside", reflectivity=0.8),
                    Box(np.array([0.0, -pt - dd / 2, 25.0]), np.array([pw / 2 - 40, dd / 2, 6.0]),
                        materials=(inner_part,), tag=f"articulated{i}:dbottom", reflectivity=0.8),
                    Box(np.array([0.0, -pt - dd + 8, ph / 2 - 10]), np.array([pw / 2 - 40, 8.0, ph / 2 - 30]),
                        materials=(inner_part,), tag=f"articulated{i}:dback", reflectivity=0.8),
                ]
                handle_z = ph * 0.6
                drawer.append(Box(np.array([0.0, 20.0, handle_z]), np.array([min(120.0, pw * 0.3), 20.0, 10.0]),
                                  materials=(self.m_metal,), tag=f"articulated{i}:handle", reflectivity=0.5))
                part = Part(f"articulated{i}:part", drawer)
                self.articulated_parts.append((a, part, frame.rot, frame.origin + frame.rot @ joint,
                                               np.array([0.0, 40.0, handle_z]), 0.0))
                part.set_pose(frame.rot, frame.origin + frame.rot @ joint)

    def articulated_pose(self, i: int, opening: float) -> tuple[np.ndarray, np.ndarray]:
        a, _part, rot, joint, _handle, turn = self.articulated_parts[i]
        if a.kind == "revolute":
            return rot @ rot_z(turn * opening), joint
        return rot, joint + rot @ np.array([0.0, opening, 0.0])

    def articulated_handle_scene(self, i: int, opening: float) -> np.ndarray:
        _a, _part, _rot, _joint, handle, _turn = self.articulated_parts[i]
        r, t = self.articulated_pose(i, opening)
        return r @ handle + t

    def articulated_axis_scene(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(point, direction) of the joint axis in the scene: revolute = the hinge line (direction such that
        a positive rotation opens), prismatic = the pull direction through the closed front's centre."""
        a, _part, rot, joint, _handle, turn = self.articulated_parts[i]
        if a.kind == "revolute":
            return joint + np.array([0.0, 0.0, a.part_size_mm[2] / 2]), np.array([0.0, 0.0, turn])
        return (joint + rot @ np.array([0.0, -a.part_size_mm[1] / 2, a.part_size_mm[2] / 2]),
                rot @ np.array([0.0, 1.0, 0.0]))

    # ------------------------------------------------------------------ hand-held objects

    def _build_held(self) -> None:
        s = self.scene
        r = self.lib.rng
        for i, b in enumerate(s.box):
            sx, sy, sz = b.size_mm
            faces = []
            # -x, +x, -y, +y, -z, +z ; u/v of x faces are (y, z), y faces (x, z), z faces (x, y)
            dims = [(sy, sz, "side"), (sy, sz, "side"), (sx, sz, "front"), (sx, sz, "back"), (sx, sy, "end"),
                    (sx, sy, "end")]
            for k, (fu, fv, kind) in enumerate(dims):
                px = 2.0 if b.print == "printed" else 4.0
                tw, th = max(int(fu / px), 8), max(int(fv / px), 8)
                if b.print == "printed":
                    tex = tx.print_face(r, tw, th, b.rgb, kind)
                else:
                    tex = tx.paint(r, b.rgb, size=max(tw, th), mottle=0.05)[:th, :tw]
                if k in (0, 3):  # faces seen mirrored in (u, v): flip so prints read correctly
                    tex = np.ascontiguousarray(tex[:, ::-1])
                faces.append(self.mat(f"box{i}:face{k}", tex, (fu / tw, fv / th), repeat=False, reflectivity=0.7))
            part = Part(f"box{i}", [Box(np.zeros(3), np.array([sx / 2, sy / 2, sz / 2]), materials=tuple(faces),
                                        tag=f"box{i}", reflectivity=0.7)])
            self.held_parts[("box", i)] = part
        for i, c in enumerate(s.cylinder):
            rad, hh = c.diameter_mm / 2, c.height_mm / 2
            circ = 2 * np.pi * rad
            tw, th = 256, max(int(256 * c.height_mm / circ), 16)
            side_tex = tx.can_print(r, c.rgb, tw, th) if c.print == "printed" else tx.paint(r, c.rgb, 256)[:th]
            side = self.mat(f"cylinder{i}:side", side_tex, (circ / tw, c.height_mm / th), repeat=False,
                            reflectivity=0.6, specular=0.4)
            cap_tex = tx.metal(r, (185, 185, 190), 64)
            cap = self.mat(f"cylinder{i}:cap", cap_tex, (2 * rad / 64, 2 * rad / 64), repeat=False, reflectivity=0.5,
                           specular=0.5)
            part = Part(f"cylinder{i}", [], [Cylinder(np.zeros(3), rad, hh, materials=(side, cap, cap),
                                                      tag=f"cylinder{i}", reflectivity=0.6)])
            self.held_parts[("cylinder", i)] = part

    # ------------------------------------------------------------------ the wearer

    def _build_body(self) -> None:
        op = self.scene.operator
        eye = op.eye_height_mm
        # torso and legs in a frame at the floor under the head, x forward
        shoulder_z = eye - 230.0
        hip_z = eye * 0.53
        torso = Cylinder(np.array([-70.0, 0.0, (shoulder_z + hip_z) / 2]), 160.0, (shoulder_z - hip_z) / 2,
                         materials=(self.m_shirt,), tag="body:torso", reflectivity=0.4)
        shoulders = Box(np.array([-70.0, 0.0, shoulder_z - 30]), np.array([110.0, 200.0, 50.0]),
                        materials=(self.m_shirt,), tag="body:shoulders", reflectivity=0.4)
        legs = [Cylinder(np.array([-60.0, side * 95.0, hip_z / 2]), 75.0, hip_z / 2, materials=(self.m_trousers,),
                         tag="body:leg", reflectivity=0.25) for side in (-1, 1)]
        self.body = Part("body", [shoulders], [torso, *legs])
        head = Cylinder(np.array([-30.0, 0.0, eye - 40.0]), 85.0, 120.0, materials=(self.m_skin,), tag="helper:head",
                        reflectivity=0.5)
        hair = Cylinder(np.array([-40.0, 0.0, eye + 85.0]), 90.0, 20.0, materials=(self.m_trousers,),
                        tag="helper:hair", reflectivity=0.2)
        neck = Cylinder(np.array([-50.0, 0.0, eye - 190.0]), 55.0, 50.0, materials=(self.m_skin,), tag="helper:neck")
        self.helper_head = Part("helper:head", [], [head, hair, neck])
        self.shoulder_local = np.array([-60.0, (-1 if op.hand == "right" else 1) * 190.0, shoulder_z - 20])
        forearm_m = self.m_skin if op.sleeves == "short" else self.m_shirt
        self.forearm_material = forearm_m

    def body_pose(self, head_pos: np.ndarray, head_yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
        return rot_z(math.degrees(head_yaw_rad)), np.array([head_pos[0], head_pos[1], 0.0])

    def shoulder_scene(self, head_pos: np.ndarray, head_yaw_rad: float) -> np.ndarray:
        r, t = self.body_pose(head_pos, head_yaw_rad)
        return r @ self.shoulder_local + t

    def arm_part(self, shoulder: np.ndarray, hand: HandPose) -> Part:
        """Upper arm, forearm and hand from the shoulder to the grip (two-link arm, elbow down and out)."""
        upper_len, fore_len = 300.0, 255.0
        palm_half = np.array([42.0, 14.0, 48.0])
        if hand.shape == "hold":
            wrist = hand.grip + hand.rot @ np.array([0.0, -palm_half[1] - 5.0, -palm_half[2] * 2 - 5.0])
        else:
            wrist = hand.grip + hand.rot @ np.array([0.0, -32.0, -palm_half[2] * 2 + 10.0])
        d = wrist - shoulder
        dist = float(np.linalg.norm(d))
        dist_c = min(dist, upper_len + fore_len - 5.0)
        u = d / max(dist, 1e-6)
        a = (upper_len ** 2 - fore_len ** 2 + dist_c ** 2) / (2 * dist_c)
        hgt = math.sqrt(max(upper_len ** 2 - a * a, 0.0))
        pole = np.array([0.0, 0.0, -1.0]) + 0.5 * np.cross(u, np.array([0.0, 0.0, 1.0]))
        pole = pole - (pole @ u) * u
        pole /= max(np.linalg.norm(pole), 1e-6)
        elbow = shoulder + a * u + hgt * pole
        if dist > dist_c:
            wrist = shoulder + u * dist_c
        cyls = []
        for p0, p1, rad, m in ((shoulder, elbow, 45.0, self.m_shirt), (elbow, wrist, 34.0, self.forearm_material)):
            axis = p1 - p0
            length = float(np.linalg.norm(axis))
            if length < 1:
                continue
            cyls.append(Cylinder((p0 + p1) / 2, rad, length / 2, rot=frame_from_z(axis), materials=(m,),
                                 tag="arm", reflectivity=0.45))
        boxes = []
        if hand.shape == "hold":
            # palm under the object, fingers up its far side, thumb up its near-left side
            boxes.append(Box(hand.grip + hand.rot @ np.array([0.0, -palm_half[1], -10.0]), palm_half, rot=hand.rot,
                             materials=(self.m_skin,), tag="hand:palm", reflectivity=0.55))
            boxes.append(Box(hand.grip + hand.rot @ np.array([0.0, 22.0, hand.reach_mm + 11.0]),
                             np.array([38.0, 30.0, 10.0]), rot=hand.rot, materials=(self.m_skin,),
                             tag="hand:fingers", reflectivity=0.55))
            # the thumb comes up the near side, in front of the face the camera sees
            thumb_axis = hand.rot @ np.array([0.3, 1.0, 0.0])
            cyls.append(Cylinder(hand.grip + hand.rot @ np.array([-12.0, 28.0, -hand.reach_mm - 12.0]), 13.0, 32.0,
                                 rot=frame_from_z(thumb_axis), materials=(self.m_skin,), tag="hand:thumb",
                                 reflectivity=0.55))
        else:
            palm_center = hand.grip + hand.rot @ np.array([0.0, -32.0, -palm_half[2] + 10.0])
            boxes.append(Box(palm_center, palm_half, rot=hand.rot, materials=(self.m_skin,), tag="hand:palm",
                             reflectivity=0.55))
            if hand.shape == "grip":
                # curled fingers in front of the palm, around the grip
                boxes.append(Box(hand.grip + hand.rot @ np.array([0.0, 5.0, 25.0]), np.array([40.0, 22.0, 14.0]),
                                 rot=hand.rot, materials=(self.m_skin,), tag="hand:fingers", reflectivity=0.55))
            else:
                boxes.append(Box(hand.grip + hand.rot @ np.array([0.0, -28.0, 45.0]), np.array([40.0, 10.0, 40.0]),
                                 rot=hand.rot, materials=(self.m_skin,), tag="hand:fingers", reflectivity=0.55))
            thumb_axis = hand.rot @ np.array([0.8, 0.6, 0.2])
            cyls.append(Cylinder(hand.grip + hand.rot @ np.array([-38.0, -5.0, -20.0]), 11.0, 28.0,
                                 rot=frame_from_z(thumb_axis), materials=(self.m_skin,), tag="hand:thumb",
                                 reflectivity=0.55))
        return Part("arm", boxes, cyls)

    # ------------------------------------------------------------------ one instant

    def parts(self, state: WorldState, head_rot: np.ndarray | None = None, head_pos: np.ndarray | None = None,
              include_body: bool = True) -> list[Part]:
        """Every part posed for ``state`` (the body and arm need the head pose)."""
        parts = list(self.static)
        for i, (_door, part, _rot, _hinge, _turn) in enumerate(self.door_leaves):
            r, t = self.door_pose(i, state.door_deg.get(i, 0.0))
            parts.append(part.copy_posed(r, t))
        for i, entry in enumerate(self.articulated_parts):
            r, t = self.articulated_pose(i, state.articulated_open.get(i, 0.0))
            parts.append(entry[1].copy_posed(r, t))
        if state.held is not None:
            kind, idx, r, t = state.held
            parts.append(self.held_parts[(kind, idx)].copy_posed(r, t))
        if head_rot is not None and head_pos is not None:
            yaw = math.atan2(head_rot[1, 0], head_rot[0, 0])
            if include_body:
                br, bt = self.body_pose(head_pos, yaw)
                parts.append(self.body.copy_posed(br, bt))
            if state.hand is not None:
                parts.append(self.arm_part(self.shoulder_scene(head_pos, yaw), state.hand))
        if state.helper is not None:
            floor_xy, heading, hand = state.helper
            br, bt = rot_z(math.degrees(heading)), np.array([floor_xy[0], floor_xy[1], 0.0])
            parts.append(self.body.copy_posed(br, bt))
            parts.append(self.helper_head.copy_posed(br, bt))
            parts.append(self.arm_part(br @ self.shoulder_local + bt, hand))
        return parts

    def helper_shoulder(self, floor_xy: np.ndarray, heading: float) -> np.ndarray:
        return rot_z(math.degrees(heading)) @ self.shoulder_local + np.array([floor_xy[0], floor_xy[1], 0.0])


def hand_rotation(fingers: np.ndarray, palm_normal: np.ndarray) -> np.ndarray:
    """A hand frame from the finger direction and the palm normal (orthonormalised)."""
    z = fingers / np.linalg.norm(fingers)
    y = palm_normal - (palm_normal @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


__all__ = ["HandPose", "World", "WorldState", "hand_rotation", "rot_axis"]
