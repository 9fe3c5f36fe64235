"""Evaluate an estimated trajectory against ground truth (ATE, RPE per metre and second, KITTI drift).

The ground truth is a trajectory file (TUM, KITTI or EuRoC csv) or a recording whose ``/ground_truth/pose``
topic the simulator wrote. Estimate and ground truth are associated by nearest stamp.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from headrig.errors import ConfigError, HeadrigError, ReplayError

GROUND_TRUTH_TOPIC = "/ground_truth/pose"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trajectory", type=Path, help="estimated trajectory (TUM, KITTI or EuRoC csv)")
    parser.add_argument("--gt", required=True, type=Path,
                        help="ground truth: a trajectory file, or an MCAP recording with /ground_truth/pose")
    parser.add_argument("--gt-topic", default=GROUND_TRUTH_TOPIC,
                        help=f"PoseStamped topic in an MCAP ground truth (default {GROUND_TRUTH_TOPIC})")
    parser.add_argument("--align", choices=("se3", "sim3", "origin", "none"), default="se3",
                        help="alignment before ATE (default se3; sim3 hides scale errors)")
    parser.add_argument("--sync", choices=("interpolate", "nearest"), default="interpolate",
                        help="interpolate the ground truth at each estimate stamp (default), or take the "
                             "nearest ground-truth pose as evo does")
    parser.add_argument("--max-diff-ms", type=float, default=10.0,
                        help="--sync nearest: largest stamp difference accepted (default 10 ms)")
    parser.add_argument("--max-gap-ms", type=float, default=100.0,
                        help="--sync interpolate: largest gap between the ground-truth poses interpolated "
                             "across (default 100 ms)")
    parser.add_argument("--segments", type=str, default=None,
                        help="KITTI drift segment lengths in metres, comma-separated (default: KITTI's "
                             "100…800 m scaled to the path, e.g. 2,4,…,16 m for a 20 m walk)")
    parser.add_argument("--rpe-delta-m", type=float, default=1.0, help="RPE pair spacing in metres (default 1)")
    parser.add_argument("--rpe-delta-s", type=float, default=1.0, help="RPE pair spacing in seconds (default 1)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")


def load_ground_truth(path: Path, topic: str = GROUND_TRUTH_TOPIC) -> Any:
    """A :class:`~headrig.fusion.metrics.Trajectory` from a trajectory file or an MCAP recording."""
    from headrig.fusion import metrics

    if not path.exists():
        raise ConfigError(f"ground truth {path} does not exist")
    with path.open("rb") as fh:
        magic = fh.read(8)
    if magic.startswith(b"\x89MCAP"):
        return _ground_truth_from_log(path, topic)
    try:
        return metrics.read_trajectory(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"ground truth {path}: {exc}") from None


def _ground_truth_from_log(path: Path, topic: str) -> Any:
    import numpy as np

    from headrig.fusion.metrics import Trajectory
    from headrig.messages import PoseStamped
    from headrig.replay import read_log

    stamps, positions, quats = [], [], []
    for env in read_log(path, topics=[topic]):
        msg = env.message
        if env.topic != topic or not isinstance(msg, PoseStamped):
            continue
        stamps.append(msg.stamp_ns)
        positions.append(msg.position_m)
        quats.append(msg.orientation_xyzw)
    if not stamps:
        raise ReplayError(f"{path}: no PoseStamped messages on {topic} (is it a simulated recording?)")
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")
    return Trajectory(np.asarray(stamps, dtype=np.int64)[order], np.asarray(positions)[order],
                      np.asarray(quats)[order])


def _segments(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--segments must be comma-separated metres, found {text!r}") from None
    if not values or any(v <= 0 for v in values):
        raise ConfigError(f"--segments must be positive lengths in metres, found {text!r}")
    return values


def format_report(report: dict[str, Any]) -> str:
    """The human-readable form of :func:`headrig.fusion.metrics.evaluate`'s report."""
    ate = report["ate"]
    t = ate["translation_m"]
    r = ate["rotation_deg"]
    drift = report["drift"]
    lengths = ",".join(f"{v:g}" for v in drift["segment_lengths_m"])
    rpe_m, rpe_s = report["rpe_per_m"], report["rpe_per_s"]
    lines = [
        f"poses      {report['poses']['associated']} associated ({report['sync']}) "
        f"(estimate {report['poses']['estimate']}, reference {report['poses']['reference']})",
        f"path       {report['path_length_m']:.3f} m over {report['duration_s']:.2f} s",
        f"ATE ({ate['align']})  rmse {t['rmse']:.4f} m  median {t['median']:.4f} m  max {t['max']:.4f} m  "
        f"rotation rmse {r['rmse']:.3f}°",
        f"RPE / {rpe_m['delta']:g} m   rmse {rpe_m['translation_m']['rmse']:.4f} m  "
        f"{rpe_m['rotation_deg']['rmse']:.3f}°  ({rpe_m['translation_m']['count']} pairs)",
        f"RPE / {rpe_s['delta']:g} s   rmse {rpe_s['translation_m']['rmse']:.4f} m  "
        f"{rpe_s['rotation_deg']['rmse']:.3f}°  ({rpe_s['translation_m']['count']} pairs)",
        f"drift      {drift['translation_pct']:.3f} % of path  {drift['rotation_deg_per_m']:.4f} °/m  "
        f"(segments {lengths} m, {drift['segments']} of them)",
    ]
    if "alignment_scale" in ate and ate["align"] == "sim3":
        lines.append(f"sim3 scale {ate['alignment_scale']:.5f}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from headrig.fusion import metrics

    try:
        estimate = metrics.read_trajectory(args.trajectory)
    except FileNotFoundError:
        raise ConfigError(f"trajectory {args.trajectory} does not exist") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"trajectory {args.trajectory}: {exc}") from None
    reference = load_ground_truth(args.gt, args.gt_topic)
    try:
        report = metrics.evaluate(reference, estimate, max_diff_ns=round(args.max_diff_ms * 1e6),
                                  sync=args.sync, max_gap_ns=round(args.max_gap_ms * 1e6),
                                  align=args.align, segment_lengths_m=_segments(args.segments),
                                  rpe_delta_m=args.rpe_delta_m, rpe_delta_s=args.rpe_delta_s)
    except ValueError as exc:
        raise HeadrigError(f"cannot evaluate {args.trajectory} against {args.gt}: {exc}") from None
    report["trajectory"] = str(args.trajectory)
    report["ground_truth"] = str(args.gt)
    if args.json:
        print(json.dumps(report, allow_nan=True))
    else:
        print(format_report(report))
    sys.stdout.flush()
    return 0
