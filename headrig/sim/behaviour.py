"""What the wearer does in each mode, as in the papers: a head trajectory, remote presses and a timeline of
everything that moves (doors, articulated parts, the hand, a held object, a helper).

Every mode segment is: walk to where the action starts (if needed), press the mode's remote button, act,
press the ``idle`` button (when the rig maps one). The acts:

* ``room``: stand still and turn to face each wall in turn (3 s each), back to the first wall.
* ``door``: walk up to the door, reach for the knob with a visible hand, open it (pull an inward door while
  stepping back around it; push an outward one), let go while it swings to ``open_deg``, walk to a spot
  facing the opening and look at it.
* ``table``: from a base position at one end of a long side, look at the table, press (base frame), walk
  along to the other end looking at it, press again (end frame).
* ``chair``: stand in front of the chair, look at it, sway a step left and right.
* ``furniture``: stand in front of it, walk along its front looking at it.
* ``box`` / ``cylinder``: hold the object in front of the camera on the palm (thumb over the near face's
  lower part) and turn it through four sides, then tilt it to show the top.
* ``articulated``: stand still in front while the part is opened by hand over ``open_duration_s`` (a helper
  beside it does the opening, as in the paper's experiments where the camera watches an operator).
* ``walk``: a 20-40 m loop through the room with natural head motion, looking around (for odometry).
* ``all``: every mode the scene has something for, one object after another.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from headrig.errors import ConfigError
from headrig.sim import MODES
from headrig.sim.geometry import rot_z
from headrig.sim.planning import FloorPlan
from headrig.sim.rig import SimRig
from headrig.sim.scene import Scene, wall_frame, wall_point
from headrig.sim.trajectory import MotionScript, Trajectory, aim, min_jerk
from headrig.sim.world import HandPose, World, WorldState, hand_rotation


@dataclass(frozen=True)
class Segment:
    """One mode's stretch of the session (times in seconds from the session start)."""

    mode: str
    target: int
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Press:
    t_s: float
    key: str
    value: int


Track = tuple[float, float, Callable[[float], object]]


@dataclass
class Timeline:
    """Keyframed openings (min-jerk between keys) and time-ranged functions for hand, held object, helper."""

    door_keys: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    articulated_keys: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    hand: list[Track] = field(default_factory=list)
    held: list[Track] = field(default_factory=list)
    helper: list[Track] = field(default_factory=list)

    @staticmethod
    def _keyed(keys: list[tuple[float, float]], t: float) -> float:
        if not keys:
            return 0.0
        if t <= keys[0][0]:
            return keys[0][1] if keys[0][0] <= 0 else 0.0 if t < keys[0][0] else keys[0][1]
        for (t0, v0), (t1, v1) in itertools.pairwise(keys):
            if t0 <= t <= t1:
                if t1 <= t0:
                    return v1
                return v0 + (v1 - v0) * float(min_jerk(np.array((t - t0) / (t1 - t0))))
        return keys[-1][1]

    @staticmethod
    def _track(tracks: list[Track], t: float) -> object:
        for t0, t1, fn in tracks:
            if t0 <= t <= t1:
                return fn(t)
        return None

    def state(self, t: float) -> WorldState:
        return WorldState(
            door_deg={i: self._keyed(k, t) for i, k in self.door_keys.items()},
            articulated_open={i: self._keyed(k, t) for i, k in self.articulated_keys.items()},
            hand=self._track(self.hand, t),  # type: ignore[arg-type]
            held=self._track(self.held, t),  # type: ignore[arg-type]
            helper=self._track(self.helper, t),  # type: ignore[arg-type]
        )


@dataclass
class Session:
    """A scripted session: trajectory, presses, segments and the timeline of moving things."""

    scene: Scene
    world: World
    mode: str
    trajectory: Trajectory
    segments: list[Segment]
    presses: list[Press]
    timeline: Timeline
    duration_s: float

    def state_at(self, t_s: float) -> WorldState:
        return self.timeline.state(t_s)

    def segment_at(self, t_s: float) -> Segment | None:
        for seg in self.segments:
            if seg.start_s <= t_s <= seg.end_s:
                return seg
        return None


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


class SessionBuilder:
    def __init__(self, scene: Scene, world: World, rig: SimRig, rng: np.random.Generator) -> None:
        self.scene = scene
        self.world = world
        self.rig = rig
        self.rng = rng
        op = scene.operator
        self.ms = MotionScript(scene.start_mm, op.start_yaw_deg, op.eye_height_mm, rng, op.head_motion,
                               op.walk_speed_mps)
        self.plan = FloorPlan(scene)
        self.timeline = Timeline()
        self.presses: list[Press] = []
        self.segments: list[Segment] = []
        self.trajectory: Trajectory | None = None
        self.eye = op.eye_height_mm

    # ------------------------------------------------------------------ basics

    def press(self, action: str, required: bool = True) -> None:
        if not required and action not in self.rig.buttons:
            return
        key = self.rig.key_for(action)
        t = self.ms.now
        self.presses.append(Press(t, key, 1))
        self.presses.append(Press(t + 0.12 + 0.04 * float(self.rng.random()), key, 0))
        self.ms.hold(0.35)

    def begin(self, mode: str) -> float:
        self.press(mode)
        return self.presses[-2].t_s

    def end(self, mode: str, target: int, start: float) -> None:
        self.ms.hold(0.5)
        self.press("idle", required=False)
        self.segments.append(Segment(mode, target, start, self.ms.now))

    def goto(self, xy: tuple[float, float], yaw_deg: float | None = None, pitch_deg: float = 0.0) -> None:
        here = self.ms.xy
        if math.hypot(xy[0] - here[0], xy[1] - here[1]) > 120:
            path = self.plan.path(here, xy)
            self.ms.walk(path, pitch_deg=pitch_deg)
        if yaw_deg is not None:
            self.ms.turn(yaw_deg, pitch_deg=pitch_deg)

    def traj(self) -> Trajectory:
        if self.trajectory is None:
            raise RuntimeError("trajectory not built yet")
        return self.trajectory

    def head(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.traj().pose(t)

    def shoulder(self, t: float) -> np.ndarray:
        rot, pos = self.head(t)
        return self.world.shoulder_scene(pos, math.atan2(rot[1, 0], rot[0, 0]))

    def rest_hand(self, t: float) -> np.ndarray:
        rot, _pos = self.head(t)
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        return self.shoulder(t) + rot_z(math.degrees(yaw)) @ np.array([120.0, 40.0, -480.0])

    def free_spot(self, xy: tuple[float, float]) -> tuple[float, float]:
        return self.plan.nearest_free(xy)

    # ------------------------------------------------------------------ modes

    def room(self) -> None:
        start = self.begin("room")
        self.ms.hold(1.0)
        facing = {"y1": 0.0, "x0": 90.0, "y0": 180.0, "x1": -90.0}
        here = self.ms.yaw_deg
        order = sorted(facing.items(), key=lambda kv: abs((kv[1] - here + 180) % 360 - 180))
        first = order[0][0]
        seq = [first]
        yaw = facing[first]
        for _ in range(3):
            yaw += 90.0
            seq.append(next(k for k, v in facing.items() if abs((v - yaw + 180) % 360 - 180) < 1))
        for wall in seq:
            self.ms.turn(facing[wall], rate_dps=55.0, pitch_deg=3.0)
            self.ms.hold(3.0)
        self.ms.turn(facing[first], rate_dps=55.0, pitch_deg=3.0)
        self.ms.hold(1.5)
        self.end("room", 0, start)

    def door(self, i: int) -> None:
        s, w = self.scene, self.world
        door = s.door[i]
        _spec, _part, frame_rot, _hinge, _turn = w.door_leaves[i]
        inward = frame_rot @ np.array([0.0, 1.0, 0.0])
        centre_along = door.offset_mm + door.width_mm / 2
        opening_centre = np.array([*wall_point(s, door.wall, centre_along, 0.0), 0.0])
        knob0 = w.door_knob_scene(i, 0.0)
        shoulder_local = w.shoulder_local

        def stance(theta: float, reach: float) -> tuple[np.ndarray, float, float]:
            """Head floor position, scene yaw and pitch to hold the knob at ``theta`` with the shoulder
            ``reach`` mm in front of it."""
            r, _ = w.door_pose(i, theta)
            n = r @ np.array([0.0, 1.0, 0.0])
            knob = w.door_knob_scene(i, theta)
            shoulder = knob[:2] + _unit(n[:2]) * reach
            yaw_x = math.atan2(knob[1] - shoulder[1], knob[0] - shoulder[0])
            for _ in range(3):
                head_xy = shoulder - (rot_z(math.degrees(yaw_x)) @ shoulder_local)[:2]
                yaw_x = math.atan2(knob[1] - head_xy[1], knob[0] - head_xy[0])
            head_xy = shoulder - (rot_z(math.degrees(yaw_x)) @ shoulder_local)[:2]
            yaw_s, pitch = aim(head_xy[0], head_xy[1], self.eye, tuple(knob))
            return head_xy, yaw_s, min(pitch, 55.0)

        # walk up: from ~2 m in front of the opening to the knob
        approach = self.free_spot(tuple(opening_centre[:2] + inward[:2] * 2000.0))
        face = aim(approach[0], approach[1], self.eye, tuple(opening_centre + np.array([0, 0, 1200.0])))[0]
        self.goto(approach, face)
        start = self.begin("door")
        grab_xy, grab_yaw, grab_pitch = stance(0.0, 430.0)
        path = self.plan.path(self.ms.xy, tuple(grab_xy)) if not self.plan.line_free(self.ms.xy, tuple(grab_xy)) \
            else [tuple(grab_xy)]
        path[-1] = (float(grab_xy[0]), float(grab_xy[1]))
        self.ms.walk(path, look_at=tuple(knob0), speed_mps=0.7)
        self.ms.move(0.6, yaw_deg=grab_yaw, pitch_deg=grab_pitch)
        # reach for the knob
        t_reach = self.ms.now
        self.ms.hold(1.0)
        t_grab = self.ms.now
        self.ms.hold(0.4)  # turn the knob
        t_open = self.ms.now
        if door.swing == "in":
            hold_angle = min(60.0, door.open_deg)
            reach_end = 430.0
        else:
            # push until the shoulder would have to go through the doorway
            hold_angle = 10.0
            for a in np.arange(10.0, min(60.0, door.open_deg), 2.0):
                xy, _, _ = stance(float(a), 560.0)
                if (xy - opening_centre[:2]) @ inward[:2] < 380.0:
                    break
                hold_angle = float(a)
            reach_end = 560.0
        t_pull = 2.8
        n = round(t_pull / 0.01)
        taus = np.arange(1, n + 1) / n
        angles = hold_angle * min_jerk(taus)
        xs, yaws, pitches = [], [], []
        for a, tau in zip(angles, taus):
            xy, yw, pt = stance(float(a), 430.0 + (reach_end - 430.0) * float(tau))
            xs.append(xy)
            yaws.append(yw)
            pitches.append(pt)
        self.ms.follow(np.array(xs), np.unwrap(np.radians(yaws)) * 180 / np.pi, np.array(pitches), blend_s=0.2)
        t_release = self.ms.now
        self.timeline.door_keys.setdefault(i, []).extend(
            [(t_open, 0.0), (t_release, hold_angle), (t_release + 1.6, door.open_deg)])

        def hand_at(t: float) -> HandPose:
            _rot, _pos = self.head(t)
            theta = self.timeline._keyed(self.timeline.door_keys[i], t)
            knob = w.door_knob_scene(i, min(theta, hold_angle))
            shoulder = self.shoulder(t)
            fingers = _unit(np.array([knob[0] - shoulder[0], knob[1] - shoulder[1], 0.0]))
            palm = rot_z(90.0 if s.operator.hand == "right" else -90.0) @ fingers
            if t < t_grab:
                k = float(min_jerk(np.array((t - t_reach) / (t_grab - t_reach))))
                grip = self.rest_hand(t) * (1 - k) + knob * k
            elif t <= t_release:
                grip = knob
            else:
                k = float(min_jerk(np.array((t - t_release) / 0.6)))
                grip = knob * (1 - k) + self.rest_hand(t) * k
            return HandPose(grip, hand_rotation(fingers, palm), "grip" if t_grab <= t <= t_release else "flat")

        self.timeline.hand.append((t_reach, t_release + 0.6, hand_at))
        self.ms.hold(0.8)
        # the open leaf is now in the way of walking
        leaf_r, leaf_t = w.door_pose(i, door.open_deg)
        _door, leaf, *_ = w.door_leaves[i]
        lc = leaf.boxes[0]
        corners = [leaf_r @ (lc.center + np.array([sx * lc.half[0], sy * lc.half[1], 0.0])) + leaf_t
                   for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        self.plan.block([(float(c[0]), float(c[1])) for c in corners])
        # face the opening from a couple of metres
        for dist in (1800.0, 1500.0, 2200.0, 1200.0, 2600.0):
            spot = opening_centre[:2] + inward[:2] * dist
            if self.plan.free(tuple(spot)):
                break
        else:
            spot = np.array(self.free_spot(tuple(opening_centre[:2] + inward[:2] * 1800.0)))
        target = tuple(opening_centre + np.array([0.0, 0.0, 1300.0]))
        yaw_v, pitch_v = aim(spot[0], spot[1], self.eye, target)
        self.goto((float(spot[0]), float(spot[1])), yaw_v, pitch_v)
        self.ms.hold(2.5)
        self.ms.move(2.0, yaw_deg=yaw_v + 12.0)
        self.ms.move(3.0, yaw_deg=yaw_v - 12.0)
        self.ms.move(1.5, yaw_deg=yaw_v)
        self.ms.hold(1.5)
        self.end("door", i, start)

    def table(self, i: int) -> None:
        t = self.scene.table[i]
        sx, sy = t.size_mm
        yaw = math.radians(t.yaw_deg)
        # long axis (unit) and the side normal
        if sx >= sy:
            axis = np.array([math.cos(yaw), math.sin(yaw)])
            side = np.array([-math.sin(yaw), math.cos(yaw)])
            length, width = sx, sy
        else:
            axis = np.array([-math.sin(yaw), math.cos(yaw)])
            side = np.array([-math.cos(yaw), -math.sin(yaw)])
            length, width = sy, sx
        centre = np.array(t.center_mm)
        best = None
        for sign in (1.0, -1.0):
            for off in (650.0, 800.0, 550.0, 1000.0):
                a = centre + sign * side * (width / 2 + off) - axis * (length / 2 + 200)
                b = centre + sign * side * (width / 2 + off) + axis * (length / 2 + 200)
                if self.plan.free(tuple(a)) and self.plan.free(tuple(b)) and self.plan.line_free(tuple(a), tuple(b)):
                    best = (a, b, sign)
                    break
            if best:
                break
        if best is None:
            a = centre + side * (width / 2 + 650) - axis * (length / 2 + 200)
            b = centre + side * (width / 2 + 650) + axis * (length / 2 + 200)
            best = (np.array(self.free_spot(tuple(a))), np.array(self.free_spot(tuple(b))), 1.0)
        base, end, sign = best
        # start at whichever end is nearer
        if np.linalg.norm(end - np.array(self.ms.xy)) < np.linalg.norm(base - np.array(self.ms.xy)):
            base, end = end, base
        top = t.height_mm

        def look(x: float, y: float) -> tuple[float, float, float]:
            p = np.array([x, y])
            along = float((p - centre) @ axis)
            along = max(-length / 2, min(length / 2, along))
            q = centre + axis * along
            return (float(q[0]), float(q[1]), top)

        lx, ly, lz = look(*base)
        yaw0, pitch0 = aim(base[0], base[1], self.eye, (lx, ly, lz))
        self.goto((float(base[0]), float(base[1])), yaw0, pitch0)
        start = self.begin("table")
        self.ms.hold(1.5)
        self.ms.walk([(float(end[0]), float(end[1]))], look_at=look, speed_mps=0.45)
        self.ms.hold(1.5)
        self.press("table")
        self.end("table", i, start)

    def chair(self, i: int) -> None:
        c = self.scene.chair[i]
        facing = rot_z(c.yaw_deg) @ np.array([0.0, 1.0, 0.0])
        centre = np.array([c.center_mm[0], c.center_mm[1], c.seat_height_mm])
        right = np.array([facing[1], -facing[0], 0.0])
        for dist in (1300.0, 1100.0, 1600.0, 900.0):
            spot = centre[:2] + facing[:2] * dist
            if self.plan.free(tuple(spot)):
                break
        else:
            spot = np.array(self.free_spot(tuple(centre[:2] + facing[:2] * 1300.0)))
        target = (float(centre[0]), float(centre[1]), float(c.seat_height_mm + 120.0))
        yaw0, pitch0 = aim(spot[0], spot[1], self.eye, target)
        self.goto((float(spot[0]), float(spot[1])), yaw0, pitch0)
        start = self.begin("chair")
        self.ms.hold(2.0)
        for k in (1.0, -1.0, 0.0):
            xy = spot + right[:2] * 280.0 * k
            if not self.plan.free(tuple(xy)):
                continue
            yw, pt = aim(xy[0], xy[1], self.eye, target)
            self.ms.move(2.0, xy=(float(xy[0]), float(xy[1])), yaw_deg=yw, pitch_deg=pt)
            self.ms.hold(0.8)
        self.ms.hold(1.0)
        self.end("chair", i, start)

    def furniture(self, i: int) -> None:
        f = self.scene.furniture[i]
        fw, fd, fh = f.size_mm
        (_ox, _oy), (ax, ay), (nx, ny) = wall_frame(self.scene, f.wall)
        along = np.array([ax, ay])
        inward = np.array([nx, ny])
        front_centre = np.array(wall_point(self.scene, f.wall, f.offset_mm + fw / 2, fd))
        vfov = 2 * math.degrees(math.atan(math.tan(math.radians(81.2) / 2) * 0.75))
        dist = 1200.0
        while dist < 3500 and (math.degrees(math.atan(max(fh - self.eye, 0) / dist)) +
                               math.degrees(math.atan(self.eye / dist))) > vfov - 10:
            dist += 100.0
        spots = None
        for d in (dist, dist - 200, dist + 300, dist - 400):
            a = front_centre + inward * d - along * (fw / 2 + 300)
            b = front_centre + inward * d + along * (fw / 2 + 300)
            if self.plan.free(tuple(a)) and self.plan.free(tuple(b)) and self.plan.line_free(tuple(a), tuple(b)):
                spots = (a, b)
                break
        if spots is None:
            c = np.array(self.free_spot(tuple(front_centre + inward * dist)))
            spots = (c - along * 200, c + along * 200)
            spots = (np.array(self.free_spot(tuple(spots[0]))), np.array(self.free_spot(tuple(spots[1]))))
        a, b = spots
        if np.linalg.norm(b - np.array(self.ms.xy)) < np.linalg.norm(a - np.array(self.ms.xy)):
            a, b = b, a
        target = (float(front_centre[0]), float(front_centre[1]), fh * 0.5)
        yaw0, pitch0 = aim(a[0], a[1], self.eye, target)
        self.goto((float(a[0]), float(a[1])), yaw0, pitch0)
        start = self.begin("furniture")
        self.ms.hold(1.5)
        self.ms.walk([(float(b[0]), float(b[1]))], look_at=target, speed_mps=0.35)
        self.ms.hold(1.5)
        self.end("furniture", i, start)

    def _open_space_yaw(self) -> float:
        """A heading from here towards the most open part of the room (a plausible background)."""
        best, best_d = 0.0, -1.0
        x, y = self.ms.xy
        for yaw in np.arange(0.0, 360.0, 30.0):
            d = 0.0
            dx, dy = -math.sin(math.radians(yaw)), math.cos(math.radians(yaw))
            while d < 6000 and self.plan.free((x + dx * d, y + dy * d)):
                d += 100.0
            if d > best_d:
                best, best_d = float(yaw), d
        return best

    def handheld(self, kind: str, i: int) -> None:
        spec = self.scene.box[i] if kind == "box" else self.scene.cylinder[i]
        if kind == "box":
            hx, hy, hz = (v / 2 for v in spec.size_mm)  # type: ignore[union-attr]
        else:
            hx = hy = spec.diameter_mm / 2  # type: ignore[union-attr]
            hz = spec.height_mm / 2  # type: ignore[union-attr]
        yaw = self._open_space_yaw()
        self.ms.turn(yaw)
        start = self.begin(kind)
        t_show = self.ms.now
        # where it is held: in front of the camera, below the eyes (fixed in the room while held)
        x, y = self.ms.xy
        fwd = np.array([-math.sin(math.radians(yaw)), math.cos(math.radians(yaw)), 0.0])
        right = np.array([fwd[1], -fwd[0], 0.0])
        side = 1.0 if self.scene.operator.hand == "right" else -1.0
        dist = 380.0 + max(hx, hy)
        centre = np.array([x, y, self.eye]) + fwd * dist + right * side * 40.0 + np.array([0, 0, -300.0 + hz * 0.3])
        yaw_look, pitch_look = aim(x, y, self.eye, tuple(centre))
        self.ms.move(1.2, yaw_deg=yaw_look, pitch_deg=pitch_look)
        t0 = self.ms.now
        # turning schedule: (start, end, yaw_obj, tilt)
        stops: list[tuple[float, float, float, float]] = []
        t = t0
        obj_yaw, tilt = 0.0, 0.0
        stops.append((t, t, obj_yaw, tilt))
        for k in range(4):
            t += 3.0
            stops.append((t, t, obj_yaw, tilt))
            if k < 3:
                t += 1.2
                obj_yaw += 90.0
                stops.append((t, t, obj_yaw, tilt))
        t += 1.4
        tilt = 40.0
        stops.append((t, t, obj_yaw, tilt))
        t += 3.0
        stops.append((t, t, obj_yaw, tilt))
        t += 1.2
        stops.append((t, t, obj_yaw, 0.0))
        t_end = t + 0.3
        keys_yaw = [(s0, yv) for s0, _s1, yv, _tl in stops]
        keys_tilt = [(s0, tl) for s0, _s1, _yv, tl in stops]
        base_yaw = math.degrees(math.atan2(fwd[1], fwd[0]))
        tremor = self.rng.uniform(0, 2 * np.pi, 6)

        def pose(tt: float) -> tuple[np.ndarray, np.ndarray]:
            oy = Timeline._keyed(keys_yaw, tt)
            tl = Timeline._keyed(keys_tilt, tt)
            # tilt the top towards the camera about the horizontal axis across the view
            r = rot_z(base_yaw - 90.0) @ _rot_x_deg(tl) @ rot_z(oy)
            jitter = 1.2 * np.sin(2 * np.pi * np.array([1.3, 1.7, 1.1]) * tt + tremor[:3])
            return r, centre + jitter

        def held_at(tt: float) -> tuple[str, int, np.ndarray, np.ndarray]:
            r, c = pose(tt)
            return (kind, i, r, c)

        def hand_at(tt: float) -> HandPose:
            r, c = pose(tt)
            up = r[:, 2]
            bottom = c - up * hz
            fingers = fwd - (fwd @ up) * up
            fingers = _unit(fingers)
            # how far the object reaches along the fingers from its centre
            loc = r.T @ fingers
            reach = abs(loc[0]) * hx + abs(loc[1]) * hy if kind == "box" else hx
            return HandPose(bottom, hand_rotation(fingers, up), "hold", reach_mm=float(reach))

        self.timeline.held.append((t_show, t_end, held_at))
        self.timeline.hand.append((t_show, t_end, hand_at))
        self.ms.hold(t_end - self.ms.now)
        self.end(kind, i, start)

    def articulated(self, i: int) -> None:
        s, w = self.scene, self.world
        a = s.articulated[i]
        _bw, bd, _bh = a.body_size_mm
        pw, pt, ph = a.part_size_mm
        _spec, _part, frame_rot, joint, _handle_local, _turn = w.articulated_parts[i]
        outward = frame_rot @ np.array([0.0, 1.0, 0.0])
        part_centre_along = a.offset_mm + a.part_center_along_mm
        front = np.array([*wall_point(s, a.wall, part_centre_along, bd + pt), a.part_bottom_mm + ph / 2])
        dm = s.sensors.depth
        vfov = 2 * math.degrees(math.atan(math.tan(math.radians(dm.hfov_deg) / 2) * dm.height / dm.width))
        eye_d = self.eye + 60.0
        sweep = pw if a.kind == "revolute" else a.travel
        dist = 1300.0
        while dist < 3200 and (math.degrees(math.atan(max(a.part_bottom_mm + ph - eye_d, 0) / dist)) +
                               math.degrees(math.atan((eye_d - a.part_bottom_mm) / dist)) > vfov - 6
                               or dist - sweep < dm.range_min_mm + 500):
            dist += 100.0
        for d in (dist, dist + 200, dist - 200, dist + 500):
            spot = front[:2] + outward[:2] * d
            if self.plan.free(tuple(spot)):
                break
        else:
            spot = np.array(self.free_spot(tuple(front[:2] + outward[:2] * dist)))
        target = tuple(front + outward * (sweep * 0.3))
        yaw0, _ = aim(spot[0], spot[1], self.eye, target)
        # pitch to the middle of the part's vertical angular span (not its mid-height: the span above and
        # below the eye differ, and aiming at the mid-height cut a tall door's top off the image)
        d_front = max(float(np.hypot(*(front[:2] - spot[:2]))), 1.0)
        above = math.atan((a.part_bottom_mm + ph - eye_d) / d_front)
        below = math.atan((a.part_bottom_mm - eye_d) / d_front)
        pitch0 = -math.degrees((above + below) / 2)
        self.goto((float(spot[0]), float(spot[1])), yaw0, pitch0)
        start = self.begin("articulated")
        self.ms.hold(1.5)
        t_open = self.ms.now + 1.0
        t_done = t_open + a.open_duration_s
        self.timeline.articulated_keys.setdefault(i, []).extend([(t_open, 0.0), (t_done, a.travel)])
        # the helper: beside the part on its free side, walking the door open (radially outside the handle)
        hinge_xy = joint[:2]
        shoulder_local = w.shoulder_local
        handle0 = w.articulated_handle_scene(i, 0.0)
        lateral = _unit(handle0[:2] - w.articulated_axis_scene(i)[0][:2]) if a.kind == "revolute" else None

        def helper_at(tt: float) -> tuple[np.ndarray, float, HandPose]:
            opening = Timeline._keyed(self.timeline.articulated_keys[i], tt)
            handle = w.articulated_handle_scene(i, opening)
            if a.kind == "revolute":
                radial = _unit(handle[:2] - hinge_xy)
                shoulder = handle[:2] + radial * 420.0
            else:
                side = _unit(np.cross(np.array([0, 0, 1.0]), outward)[:2])
                shoulder = handle0[:2] + side * 380.0 + outward[:2] * (250.0 + 0.6 * opening)
            heading = math.atan2(handle[1] - shoulder[1], handle[0] - shoulder[0])
            floor = shoulder - (rot_z(math.degrees(heading)) @ shoulder_local)[:2]
            heading = math.atan2(handle[1] - floor[1], handle[0] - floor[0])
            floor = shoulder - (rot_z(math.degrees(heading)) @ shoulder_local)[:2]
            fingers = _unit(np.array([handle[0] - shoulder[0], handle[1] - shoulder[1], 0.0]))
            palm = rot_z(90.0) @ fingers
            return floor, heading, HandPose(handle, hand_rotation(fingers, palm), "grip")

        del lateral
        self.timeline.helper.append((t_open - 1.0, t_done + 1.5, helper_at))
        self.ms.hold(t_done - self.ms.now + 2.5)
        self.end("articulated", i, start)

    def walk(self) -> None:
        s = self.scene
        w, d, _ = s.room.size_mm
        start_xy = self.ms.xy
        chosen: list[tuple[float, float]] | None = None
        length = 0.0
        for inset in (1300.0, 1100.0, 900.0, 1600.0, 2000.0, 700.0, 2500.0):
            if 2 * inset > min(w, d) - 600:
                continue
            corners = [(inset, inset), (w - inset, inset), (w - inset, d - inset), (inset, d - inset)]
            corners = [self.plan.nearest_free(c) for c in corners]
            k0 = int(np.argmin([math.hypot(c[0] - start_xy[0], c[1] - start_xy[1]) for c in corners]))
            order = corners[k0:] + corners[:k0] + [corners[k0]]
            try:
                pts: list[tuple[float, float]] = []
                here = start_xy
                for c in order:
                    pts += self.plan.path(here, c)
                    here = c
            except ValueError:
                continue
            loop = np.array(pts[1:] if len(pts) > 1 else pts)
            lap = float(np.sum(np.linalg.norm(np.diff(np.vstack([loop, loop[:1]]), axis=0), axis=1)))
            if lap < 4000:
                continue
            laps = max(1, math.ceil(22000.0 / lap))
            total = lap * laps
            if total > 40000 and laps == 1:
                continue
            chosen = list(pts)
            for _ in range(laps - 1):
                chosen += pts[1:]
            chosen = _truncate_polyline([start_xy, *chosen], 28000.0)[1:]
            chosen += self.plan.path(chosen[-1], start_xy)
            length = total
            break
        if chosen is None:
            # a small room: out and back along the longest free line
            length = 0.0
            pts = []
            here = start_xy
            while length < 22000:
                far = self.plan.nearest_free((w - here[0], d - here[1]))
                seg = self.plan.path(here, far)
                pts += seg
                length += math.hypot(far[0] - here[0], far[1] - here[1])
                here = far
            chosen = pts
        del length
        self.press("idle", required=False)
        start = self.ms.now
        self.ms.walk(chosen, gaze_wander_deg=15.0)
        self.ms.hold(1.0)
        self.segments.append(Segment("walk", 0, start, self.ms.now))

    # ------------------------------------------------------------------ the whole session

    def build(self, mode: str, target: int | None, duration_s: float | None) -> Session:
        s = self.scene
        self.ms.hold(1.5)  # stand still first: the IMU filters want a static start
        if mode not in MODES:
            raise ConfigError(f"unknown mode {mode!r} (known: {', '.join(MODES)})")
        if mode == "all":
            plan = [(m, k) for m in s.modes_present() for k in range(len(s.objects(m)))]
        elif mode in ("room", "walk"):
            plan = [(mode, 0)]
        else:
            n = len(s.objects(mode))
            if n == 0:
                raise ConfigError(f"{s.source or 'scene'}: mode {mode!r} needs a [[{mode}]] in the scene, found none")
            if target is not None and not 0 <= target < n:
                raise ConfigError(f"--target {target} is out of range: the scene has {n} [[{mode}]] (0..{n - 1})")
            plan = [(mode, target)] if target is not None else [(mode, k) for k in range(n)]
        for m, k in plan:
            if m == "room":
                self.room()
            elif m == "door":
                self.door(k)
            elif m == "table":
                self.table(k)
            elif m == "chair":
                self.chair(k)
            elif m == "furniture":
                self.furniture(k)
            elif m in ("box", "cylinder"):
                self.handheld(m, k)
            elif m == "articulated":
                self.articulated(k)
            elif m == "walk":
                self.walk()
        self.ms.hold(1.0)
        if duration_s is not None and duration_s > self.ms.now:
            self.ms.hold(duration_s - self.ms.now)
        self.trajectory = self.ms.build()
        total = self.trajectory.t1 if duration_s is None else min(duration_s, self.trajectory.t1)
        segments = [Segment(sg.mode, sg.target, sg.start_s, min(sg.end_s, total)) for sg in self.segments
                    if sg.start_s < total]
        presses = [p for p in self.presses if p.t_s < total]
        return Session(s, self.world, mode, self.trajectory, segments, presses, self.timeline, total)


def _truncate_polyline(pts: list[tuple[float, float]], max_len: float) -> list[tuple[float, float]]:
    """The polyline cut where its length reaches ``max_len``."""
    out = [pts[0]]
    total = 0.0
    for a, b in itertools.pairwise(pts):
        seg = math.hypot(b[0] - a[0], b[1] - a[1])
        if total + seg >= max_len:
            f = (max_len - total) / max(seg, 1e-9)
            out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
            return out
        out.append(b)
        total += seg
    return out


def _rot_x_deg(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, sn = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -sn], [0.0, sn, c]])


def build_session(scene: Scene, world: World, rig: SimRig, mode: str, target: int | None = None,
                  duration_s: float | None = None, seed: int | None = None) -> Session:
    """Script the wearer for ``mode`` (one object with ``target``, else every object of that kind)."""
    rng = np.random.default_rng([scene.seed if seed is None else seed, 0x5E55])
    return SessionBuilder(scene, world, rig, rng).build(mode, target, duration_s)
