"""Simulate the paper's office, record it, run every registered modeler and compare with the ground truth."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=None, help="scene file (default: the shipped office)")


def main(args: argparse.Namespace) -> int:
    from headrig.sim.demo import run_demo

    return run_demo(args)
