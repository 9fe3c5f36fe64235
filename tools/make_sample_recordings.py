#!/usr/bin/env python3
"""Make the small sample recordings in recordings/ reproducibly from their seeds.

    python tools/make_sample_recordings.py            # the default set, a few seconds each
    python tools/make_sample_recordings.py --seconds 20 --out /tmp/samples

Each recording is ``headrig simulate SCENE --mode MODE --seed SEED --duration S``; the same arguments give
the same bytes. The files are small (QVGA, PNG images, a few seconds) and are git-tracked as
``recordings/sample_*.mcap`` only when ``--keep-in-repo`` is given (big logs stay git-ignored).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLES = [
    ("office.toml", "room", 1),
    ("office.toml", "box", 2),
    ("small_office.toml", "table", 3),
    ("hall.toml", "walk", 4),
]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--out", default=str(REPO / "recordings"))
    p.add_argument("--keep-in-repo", action="store_true", help="name them sample_*.mcap (tracked by git)")
    args = p.parse_args()
    from headrig.sim.simulation import Simulation

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for scene, mode, seed in SAMPLES:
        sim = Simulation.from_files(REPO / "recordings" / scene, mode, seed=seed, duration_s=args.seconds)
        prefix = "sample_" if args.keep_in_repo else ""
        path = sim.write(out / f"{prefix}{Path(scene).stem}_{mode}_s{seed}.mcap", image_format="png")
        print(f"{path} ({path.stat().st_size / 1e6:.1f} MB, {sim.duration_s:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
