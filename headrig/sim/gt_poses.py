"""Replay stage ``--poses-from-ground-truth``: a simulated recording's ``/ground_truth/pose`` as world → head
odometry, standing in for visual odometry, so a modeler can be judged apart from the pose estimate.

``headrig replay office_door.mcap --poses-from-ground-truth --out models/``. Each ground-truth pose becomes an
:class:`~headrig.messages.Odometry` (``world`` → ``head``) on ``/ground_truth/odometry``; the modeling session
puts it in its transform buffer like any odometry. A log without ``/ground_truth/pose`` (a real one) gives a
warning at the end and no poses.
"""

from __future__ import annotations

import logging
from typing import Any

from headrig.bus import Envelope
from headrig.messages import Odometry, PoseStamped

log = logging.getLogger(__name__)

TOPIC = "/ground_truth/odometry"


class GroundTruthPoses:
    """Pipeline stage: ``/ground_truth/pose`` → world→head :class:`Odometry` on :data:`TOPIC`."""

    name = "ground_truth_poses"

    def __init__(self) -> None:
        self.poses = 0

    def handle(self, envelope: Envelope, emit: Any) -> None:
        msg = envelope.message
        if envelope.topic != "/ground_truth/pose" or not isinstance(msg, PoseStamped):
            return
        self.poses += 1
        emit(Envelope(TOPIC, Odometry(msg.stamp_ns, msg.position_m, msg.orientation_xyzw, frame_id=msg.frame_id,
                                      child_frame_id="head", seq=self.poses, status="ground truth"),
                      envelope.log_time_ns))

    def close(self, emit: Any) -> None:
        if self.poses == 0:
            log.warning("--poses-from-ground-truth: the log has no /ground_truth/pose (not a simulated "
                        "recording?): no head poses were given to the modelers")


def add_arguments(group: Any) -> None:
    group.add_argument("--poses-from-ground-truth", action="store_true",
                       help="a simulated log's /ground_truth/pose as the head's world pose (instead of "
                            "visual odometry), to judge a modeler apart from the pose estimate")


def create(args: Any) -> GroundTruthPoses | None:
    return GroundTruthPoses() if getattr(args, "poses_from_ground_truth", False) else None


__all__ = ["TOPIC", "GroundTruthPoses", "add_arguments", "create"]
