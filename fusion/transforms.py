"""Rigid transforms, quaternions and a time-aware transform buffer (a small, pure tf2).

Conventions: quaternions are ``(x, y, z, w)``; a pose ``T_parent_child`` maps points from ``child`` into
``parent`` (``p_parent = R @ p_child + t``); roll-pitch-yaw is ROS ``rpy`` (fixed axes X, Y, Z).
Rotation arithmetic goes through :class:`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from headrig.messages import FrameTransform, Odometry, PoseStamped, TransformBatch


def quat_from_rpy_deg(rpy_deg: Iterable[float]) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of ROS roll-pitch-yaw angles in degrees."""
    q = Rotation.from_euler("xyz", list(rpy_deg), degrees=True).as_quat()
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def rpy_deg_from_quat(q_xyzw: Iterable[float]) -> tuple[float, float, float]:
    r = Rotation.from_quat(list(q_xyzw)).as_euler("xyz", degrees=True)
    return (float(r[0]), float(r[1]), float(r[2]))


@dataclass(frozen=True, slots=True, eq=False)
class RigidTransform:
    """``p_parent = rotation @ p_child + translation`` (rotation 3×3, translation in metres)."""

    rotation: np.ndarray
    translation: np.ndarray

    @staticmethod
    def identity() -> RigidTransform:
        return RigidTransform(np.eye(3), np.zeros(3))

    @staticmethod
    def from_xyzw(translation: Iterable[float], q_xyzw: Iterable[float]) -> RigidTransform:
        return RigidTransform(Rotation.from_quat(list(q_xyzw)).as_matrix(), np.asarray(list(translation), float))

    @staticmethod
    def from_matrix(matrix: np.ndarray) -> RigidTransform:
        m = np.asarray(matrix, dtype=float)
        return RigidTransform(m[:3, :3].copy(), m[:3, 3].copy())

    def matrix(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation
        return out

    def quat_xyzw(self) -> tuple[float, float, float, float]:
        q = Rotation.from_matrix(self.rotation).as_quat()
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def inverse(self) -> RigidTransform:
        rt = self.rotation.T
        return RigidTransform(rt, -rt @ self.translation)

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        return RigidTransform(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform N×3 points (any float dtype) from child into parent."""
        pts = np.asarray(points, dtype=float)
        return pts @ self.rotation.T + self.translation


def transform_from_message(tf: FrameTransform) -> RigidTransform:
    return RigidTransform.from_xyzw(tf.translation_m, tf.rotation_xyzw)


class TransformBuffer:
    """Static and time-stamped transforms between named frames, looked up at any stamp.

    Dynamic transforms are interpolated (slerp + linear) between the two nearest stamps and held at the
    ends for up to ``extrapolation_ns``; asking outside that raises ``LookupError`` rather than guessing.
    Frames form a tree (each child has one parent), as in tf2.
    """

    def __init__(self, history_ns: int = 120_000_000_000, extrapolation_ns: int = 200_000_000) -> None:
        self._static: dict[str, tuple[str, RigidTransform]] = {}
        self._dynamic: dict[str, tuple[str, list[int], list[RigidTransform]]] = {}
        #: per dynamic frame, its knots as arrays (stamps, rotations, translations) for lookup_many
        self._arrays: dict[str, tuple[np.ndarray, Rotation, np.ndarray]] = {}
        self.history_ns = history_ns
        self.extrapolation_ns = extrapolation_ns

    def add(self, tf: FrameTransform, static: bool = False) -> None:
        rigid = transform_from_message(tf)
        if static:
            self._static[tf.child_frame] = (tf.parent_frame, rigid)
            return
        self._arrays.pop(tf.child_frame, None)
        parent, stamps, values = self._dynamic.setdefault(tf.child_frame, (tf.parent_frame, [], []))
        if parent != tf.parent_frame:
            raise ValueError(
                f"frame {tf.child_frame!r} has parent {parent!r}; a transform from {tf.parent_frame!r} "
                "would make the frame graph a non-tree")
        if stamps and tf.stamp_ns <= stamps[-1]:
            i = bisect.bisect_left(stamps, tf.stamp_ns)
            if i < len(stamps) and stamps[i] == tf.stamp_ns:
                values[i] = rigid
                return
            stamps.insert(i, tf.stamp_ns)
            values.insert(i, rigid)
        else:
            stamps.append(tf.stamp_ns)
            values.append(rigid)
        cutoff = stamps[-1] - self.history_ns
        if stamps[0] < cutoff:
            k = bisect.bisect_left(stamps, cutoff)
            del stamps[:k]
            del values[:k]

    def add_message(self, message: object) -> bool:
        """Take a TransformBatch, Odometry or PoseStamped (world→head); False if it carries no transform."""
        if isinstance(message, TransformBatch):
            for tf in message.transforms:
                self.add(tf, static=message.static)
            return True
        if isinstance(message, Odometry):
            self.add(FrameTransform(message.stamp_ns, message.frame_id, message.child_frame_id,
                                    message.position_m, message.orientation_xyzw))
            return True
        return False

    def add_pose(self, pose: PoseStamped, child_frame: str) -> None:
        self.add(FrameTransform(pose.stamp_ns, pose.frame_id, child_frame, pose.position_m,
                                pose.orientation_xyzw))

    def frames(self) -> set[str]:
        out = set(self._static) | set(self._dynamic)
        out |= {p for p, _ in self._static.values()} | {p for p, _, _ in self._dynamic.values()}
        return out

    def _parent_link(self, child: str, stamp_ns: int) -> tuple[str, RigidTransform] | None:
        if child in self._static:
            return self._static[child]
        entry = self._dynamic.get(child)
        if entry is None:
            return None
        parent, stamps, values = entry
        return parent, self._interpolate(child, stamps, values, stamp_ns)

    def _interpolate(self, child: str, stamps: list[int], values: list[RigidTransform],
                     stamp_ns: int) -> RigidTransform:
        if not stamps:
            raise LookupError(f"no transform for frame {child!r}")
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            return values[i]
        if i == 0 or i == len(stamps):
            edge = 0 if i == 0 else len(stamps) - 1
            if abs(stamps[edge] - stamp_ns) > self.extrapolation_ns:
                raise LookupError(
                    f"frame {child!r} known from {stamps[0]} to {stamps[-1]} ns; asked at {stamp_ns} ns")
            return values[edge]
        t0, t1 = stamps[i - 1], stamps[i]
        a = (stamp_ns - t0) / (t1 - t0)
        v0, v1 = values[i - 1], values[i]
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([v0.rotation, v1.rotation])))
        rotation = slerp([a]).as_matrix()[0]
        return RigidTransform(rotation, (1 - a) * v0.translation + a * v1.translation)

    def _chain_to_root(self, frame: str, stamp_ns: int) -> list[tuple[str, RigidTransform]]:
        chain: list[tuple[str, RigidTransform]] = [(frame, RigidTransform.identity())]
        current, acc = frame, RigidTransform.identity()
        seen = {frame}
        while True:
            link = self._parent_link(current, stamp_ns)
            if link is None:
                return chain
            parent, rigid = link
            if parent in seen:
                raise LookupError(f"transform cycle through {parent!r}")
            seen.add(parent)
            acc = rigid @ acc
            chain.append((parent, acc))
            current = parent

    def lookup(self, target: str, source: str, stamp_ns: int) -> RigidTransform:
        """``T_target_source`` at ``stamp_ns``: maps points in ``source`` into ``target``."""
        if target == source:
            return RigidTransform.identity()
        up_source = self._chain_to_root(source, stamp_ns)
        up_target = self._chain_to_root(target, stamp_ns)
        target_index = {name: rigid for name, rigid in up_target}
        for name, t_name_source in up_source:
            if name in target_index:
                return target_index[name].inverse() @ t_name_source
        raise LookupError(f"no transform chain between {target!r} and {source!r}")

    def can_lookup(self, target: str, source: str, stamp_ns: int) -> bool:
        try:
            self.lookup(target, source, stamp_ns)
            return True
        except LookupError:
            return False

    # ------------------------------------------------------------------ vectorised lookups

    def _links_to_root(self, frame: str) -> list[tuple[str, str]]:
        """The chain ``frame → … → root`` as (child, parent) pairs (tree structure does not depend on time)."""
        links: list[tuple[str, str]] = []
        current, seen = frame, {frame}
        while True:
            if current in self._static:
                parent = self._static[current][0]
            elif current in self._dynamic:
                parent = self._dynamic[current][0]
            else:
                return links
            if parent in seen:
                raise LookupError(f"transform cycle through {parent!r}")
            seen.add(parent)
            links.append((current, parent))
            current = parent

    def _link_many(self, child: str, stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``T_parent_child`` at every stamp: rotations N×3×3, translations N×3, and which stamps it covers."""
        n = len(stamps)
        if child in self._static:
            rigid = self._static[child][1]
            return (np.broadcast_to(rigid.rotation, (n, 3, 3)), np.broadcast_to(rigid.translation, (n, 3)),
                    np.ones(n, dtype=bool))
        _, knots, values = self._dynamic[child]
        if not knots:
            return np.full((n, 3, 3), np.nan), np.full((n, 3), np.nan), np.zeros(n, dtype=bool)
        if child not in self._arrays:
            self._arrays[child] = (np.asarray(knots, dtype=np.int64),
                                   Rotation.from_matrix(np.stack([v.rotation for v in values])),
                                   np.stack([v.translation for v in values]))
        all_ns, all_rot, all_trans = self._arrays[child]
        ok = (stamps >= all_ns[0] - self.extrapolation_ns) & (stamps <= all_ns[-1] + self.extrapolation_ns)
        if len(knots) == 1:
            return (np.broadcast_to(values[0].rotation, (n, 3, 3)),
                    np.broadcast_to(all_trans[0], (n, 3)), ok)
        # only the knots around the asked stamps take part (a long history need not be slerped whole)
        lo = max(int(np.searchsorted(all_ns, stamps.min(), side="right")) - 1, 0) if n else 0
        hi = min(int(np.searchsorted(all_ns, stamps.max(), side="left")) + 1, len(all_ns)) if n else 2
        if hi - lo < 2:
            lo, hi = (hi - 2, hi) if hi >= 2 else (0, 2)
        knot_ns, translations = all_ns[lo:hi], all_trans[lo:hi]
        # Interpolate in seconds relative to the first knot (int64 ns would lose precision as float).
        knot_s = (knot_ns - knot_ns[0]) * 1e-9
        query_s = np.clip((stamps - knot_ns[0]) * 1e-9, 0.0, knot_s[-1])
        slerp = Slerp(knot_s, all_rot[lo:hi])
        rotations = slerp(query_s).as_matrix()
        position = np.column_stack([np.interp(query_s, knot_s, translations[:, k]) for k in range(3)])
        return rotations, position, ok

    def lookup_many(self, target: str, source: str, stamps_ns: Iterable[int] | np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``T_target_source`` at many stamps at once: (rotations N×3×3, translations N×3 in metres, ok N).

        Same interpolation and extrapolation rules as :meth:`lookup`, vectorised (one slerp per link for
        all stamps), for consumers that need a pose per laser beam or per image. ``ok`` is False where a
        link is not known at that stamp (those rows hold the nearest value; do not use them). Raises
        ``LookupError`` only when the two frames are not connected at all.
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        n = len(stamps)
        if target == source:
            return np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3)), np.ones(n, dtype=bool)
        up_source = [source] + [p for _, p in self._links_to_root(source)]
        up_target = [target] + [p for _, p in self._links_to_root(target)]
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise LookupError(f"no transform chain between {target!r} and {source!r}")
        ok = np.ones(n, dtype=bool)

        def compose_up(frame: str) -> tuple[np.ndarray, np.ndarray]:
            nonlocal ok
            rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
            trans = np.zeros((n, 3))
            current = frame
            while current != common:
                link_rot, link_trans, link_ok = self._link_many(current, stamps)
                ok = ok & link_ok
                trans = np.einsum("nij,nj->ni", link_rot, trans) + link_trans
                rot = link_rot @ rot
                current = (self._static[current][0] if current in self._static
                           else self._dynamic[current][0])
            return rot, trans

        rot_cs, trans_cs = compose_up(source)   # T_common_source
        rot_ct, trans_ct = compose_up(target)   # T_common_target
        rot_tc = np.transpose(rot_ct, (0, 2, 1))
        rotation = rot_tc @ rot_cs
        translation = np.einsum("nij,nj->ni", rot_tc, trans_cs - trans_ct)
        return rotation, translation, ok
