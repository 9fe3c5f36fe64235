"""Simulate the rig in a scene and record it: every sensor topic plus ground truth, like a real recording.

MODE is what the wearer does: room, door, table, chair, furniture, box, cylinder, articulated, walk, or all
(every mode the scene has something for). The recording carries the metadata record headrig.ground_truth
(the scene in scene and world coordinates and the true value of every model) and /ground_truth/pose.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from headrig.sim import MODES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene file (TOML), e.g. recordings/office.toml")
    p.add_argument("--mode", required=True, choices=MODES, help="what the wearer does")
    p.add_argument("--target", type=int, default=None,
                   help="which object of the mode's kind (0-based); default: every one in turn")
    p.add_argument("--resolution", choices=("qvga", "vga"), default=None,
                   help="stereo resolution: qvga = 320x240 at 30 fps, vga = 640x480 at 15 fps (default: the "
                        "size the rig's stereo options give, else qvga)")
    p.add_argument("--seed", type=int, default=None, help="noise and behaviour seed (default: the scene's)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="cut the session (or hold still at its end) to S seconds")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="start recording S seconds into the session (the devices come up then)")
    p.add_argument("--depth-resolution", choices=("qvga", "vga"), default=None,
                   help="depth camera mode (default: the scene's [sensors.depth] size, 640x480)")
    p.add_argument("--rig", default=None, help="rig file with the devices' frames and extrinsics "
                                               "(default: the built-in simulated rig)")
    p.add_argument("--image-format", choices=("raw", "png"), default="raw",
                   help="images as sensor_msgs/Image (raw) or lossless PNG CompressedImage")
    p.add_argument("-o", "--output", required=True, metavar="OUT.mcap", help="recording to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary line")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from headrig.progress import ProgressBar
    from headrig.sim.live import rig_resolution
    from headrig.sim.rig import load_sim_rig
    from headrig.sim.scene import load_scene
    from headrig.sim.simulation import Simulation

    t_start = time.monotonic()
    rig = load_sim_rig(args.rig)
    resolution = args.resolution or rig_resolution(rig.config, default="qvga")
    sim = Simulation(load_scene(args.scene), args.mode, rig, target=args.target, resolution=resolution,
                     seed=args.seed, duration_s=args.duration, start_s=args.start,
                     depth_resolution=args.depth_resolution)
    bar = ProgressBar("simulate", enabled=False if (args.no_progress or args.json) else None, unit="s")
    try:
        path = sim.write(Path(args.output), image_format=args.image_format, progress=bar.update)
    finally:
        bar.close()
    wall = time.monotonic() - t_start
    recorded_s = sim.duration_s - sim.start_s
    summary = {"output": str(path), "scene": sim.scene.name, "mode": args.mode, "seed": sim.seed,
               "resolution": resolution, "duration_s": round(sim.duration_s, 3),
               "start_s": round(sim.start_s, 3), "wall_s": round(wall, 3),
               "realtime_factor": round(recorded_s / wall, 3),
               "segments": [[s.mode, s.target, round(s.start_s, 3), round(s.end_s, 3)]
                            for s in sim.session.segments],
               "bytes": path.stat().st_size}
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        print(f"wrote {path} ({summary['bytes'] / 1e6:.1f} MB): {recorded_s:.1f} s of '{args.mode}' in "
              f"{sim.scene.name} in {wall:.1f} s ({summary['realtime_factor']:.2f}x real time)")
    return 0
