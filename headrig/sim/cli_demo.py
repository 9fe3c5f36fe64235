"""Simulate the paper's office, record it, run every registered modeler and compare with the ground truth.

Each mode is simulated as its own recording (OUT/office_MODE.mcap) and replayed through its modeler; the
table shows every model value beside the true one. Modes without a registered modeler are recorded and
listed as such.
"""

from __future__ import annotations

import argparse

from headrig.sim import MODES

DEMO_MODES = ("room", "door", "table", "chair", "furniture", "box", "cylinder", "articulated")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=None, help="scene file (default: the shipped office, recordings/office.toml)")
    p.add_argument("--modes", nargs="+", default=list(DEMO_MODES), choices=[m for m in MODES if m != "all"],
                   help="modes to simulate and model (default: every modeling mode)")
    p.add_argument("--out", default="demo_out", help="directory for the recordings and models (default demo_out)")
    p.add_argument("--resolution", choices=("qvga", "vga"), default="qvga")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--json", action="store_true", help="also print the table as one JSON line")


def main(args: argparse.Namespace) -> int:
    from headrig.sim.demo import run_demo

    return run_demo(args)
