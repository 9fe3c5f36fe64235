"""Simulate the paper's office, record it, run every registered modeler and compare with the ground truth.

Each mode is simulated as its own recording (OUT/office_MODE.mcap), in parallel worker processes, and
replayed through its modeler; the table shows every model value beside the true one, then the paths of
the recordings and exported models. By default the modes with a registered modeler run; --quick runs the
four shortest of them.
"""

from __future__ import annotations

import argparse

from headrig.sim import MODES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=None, help="scene file (default: the shipped office, recordings/office.toml)")
    p.add_argument("--modes", nargs="+", default=None, choices=[m for m in MODES if m != "all"],
                   help="modes to simulate and model (default: every mode with a registered modeler)")
    p.add_argument("--quick", action="store_true", help="only room, door, table and box (about half the time)")
    p.add_argument("--out", default="demo_out", help="directory for the recordings and models (default demo_out)")
    p.add_argument("--resolution", choices=("qvga", "vga"), default="qvga", help="stereo resolution (default qvga)")
    p.add_argument("--depth-resolution", choices=("qvga", "vga"), default=None,
                   help="depth camera mode for the articulated part (a Kinect streams 640x480 or 320x240; "
                        "default: the scene's, 640x480)")
    p.add_argument("--seed", type=int, default=None, help="noise and behaviour seed (default: the scene's)")
    p.add_argument("--jobs", "-j", type=int, default=0, help="worker processes (default: one per core)")
    p.add_argument("--own-poses", action="store_true",
                   help="do not give the modelers the ground-truth head poses (standing in for visual odometry)")
    p.add_argument("--json", action="store_true", help="also print the table as one JSON line")


def main(args: argparse.Namespace) -> int:
    from headrig.sim.demo import run_demo

    return run_demo(args)
