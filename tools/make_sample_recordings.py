#!/usr/bin/env python3
"""Make the small sample recordings in recordings/ (each < 5 MB), reproducibly from their seeds.

    python tools/make_sample_recordings.py            # (re)write recordings/sample_*.mcap
    python tools/make_sample_recordings.py --check    # verify the committed files are byte-identical
    python tools/make_sample_recordings.py --out /tmp/samples

Each sample is ``headrig simulate SCENE --mode MODE --seed SEED`` with the built-in simulated rig (or that
rig without its cameras, to keep a whole session small), optionally a window of the session
(``--start``/``--duration``), images as lossless PNG. The same arguments give the same bytes, so --check
fails when the simulator's output changed (then rerun this tool and commit the new files).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIMIT_BYTES = 5_000_000


@dataclass(frozen=True)
class Sample:
    name: str
    scene: str
    mode: str
    seed: int
    #: device kinds left out of the built-in rig
    without: tuple[str, ...] = ()
    start_s: float = 0.0
    #: seconds of session after start (None = to the end of the script)
    seconds: float | None = None
    note: str = ""


SAMPLES = (
    Sample("sample_office_room_lasers", "office.toml", "room", 1, ("stereo", "depth"),
           note="the whole room session: both URGs, IMU, remote, mode switches, ground truth"),
    Sample("sample_office_door_lasers", "office.toml", "door", 2, ("stereo", "depth"),
           note="walk up, open the door by its knob, look at the opening"),
    Sample("sample_hall_walk_lasers", "hall.toml", "walk", 4, ("stereo", "depth"), seconds=20.0,
           note="20 s of the walking loop (odometry)"),
    Sample("sample_office_box_stereo", "office.toml", "box", 3, ("depth",), start_s=14.0, seconds=0.5,
           note="0.5 s of every sensor, colour stereo included, while the cereal box is turned in the hand"),
)


def sample_rig(without: tuple[str, ...]):  # -> SimRig
    from headrig.sim.rig import DEFAULT_SIM_RIG_TOML, parse_sim_rig

    table = tomllib.loads(DEFAULT_SIM_RIG_TOML)
    table["device"] = [d for d in table["device"] if d["kind"] not in without]
    name = "default simulated rig" + (f" without {', '.join(without)}" if without else "")
    return parse_sim_rig(table, name)


def make(sample: Sample, out_dir: Path) -> Path:
    from headrig.sim.scene import load_scene
    from headrig.sim.simulation import Simulation

    scene = load_scene(REPO / "recordings" / sample.scene)
    duration = None if sample.seconds is None else sample.start_s + sample.seconds
    sim = Simulation(scene, sample.mode, sample_rig(sample.without), seed=sample.seed, start_s=sample.start_s,
                     duration_s=duration, target=None if sample.mode in ("room", "walk") else 0)
    return sim.write(out_dir / f"{sample.name}_s{sample.seed}.mcap", image_format="png")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(REPO / "recordings"))
    p.add_argument("--check", action="store_true", help="compare fresh samples with the files in --out")
    p.add_argument("--only", nargs="+", default=None, help="sample names to make (default: all)")
    args = p.parse_args()
    import cv2

    cv2.setNumThreads(1)
    out = Path(args.out)
    chosen = [s for s in SAMPLES if args.only is None or s.name in args.only]
    failures = 0
    for sample in chosen:
        if args.check:
            committed = out / f"{sample.name}_s{sample.seed}.mcap"
            with tempfile.TemporaryDirectory() as tmp:
                fresh = make(sample, Path(tmp))
                same = committed.is_file() and _digest(fresh) == _digest(committed)
            print(f"{committed}: {'identical' if same else 'DIFFERS from a fresh run'}")
            failures += not same
            continue
        out.mkdir(parents=True, exist_ok=True)
        path = make(sample, out)
        size = path.stat().st_size
        print(f"{path} ({size / 1e6:.2f} MB): {sample.note}")
        if size > LIMIT_BYTES:
            print(f"  too big: {size / 1e6:.1f} MB > {LIMIT_BYTES / 1e6:.0f} MB", file=sys.stderr)
            failures += 1
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
