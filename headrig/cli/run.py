"""Run the rig: start the configured devices, the recorder, fusion and the mode manager.

Stop with Ctrl-C or SIGTERM: every file is closed, renamed from .mcap.active and indexed. Leftover .active
files of a crashed run are salvaged first. With --sim SCENE every device is replaced by its simulated twin
behind the real transport, fed live by the scene simulator. With --live the bus is also served to Foxglove
(ws://127.0.0.1:8765 unless [live] says otherwise).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", default=None, help="rig TOML file (default: the bundled example rig)")
    p.add_argument("--sim", metavar="SCENE", help="simulate the devices from this scene TOML")
    p.add_argument("--live", action="store_true", help="serve the bus to Foxglove over WebSocket")
    p.add_argument("--out", metavar="DIR", help="recording directory (overrides [recorder] output_dir)")
    p.add_argument("--no-record", action="store_true", help="run without recording")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")


def default_rig_path() -> Path:
    return Path(__file__).resolve().parent.parent / "data" / "rig.toml"


def main(args: argparse.Namespace) -> int:
    from headrig.config import load_rig
    from headrig.daemon import Daemon

    path = Path(args.config) if args.config else default_rig_path()
    rig = load_rig(path)
    if args.out:
        rig = dataclasses.replace(rig, recorder=dataclasses.replace(rig.recorder, output_dir=args.out))
    sim = None
    if args.sim:
        try:
            from headrig.sim.live import start_sim
        except ImportError as exc:
            from headrig.errors import ConfigError

            raise ConfigError(f"--sim needs the scene simulator (headrig.sim.live), which is missing: {exc}") from exc
        # start_sim(scene, rig) registers the twins, returns the rig with every device URL pointing at its
        # twin, and a controller with stop()
        rig, sim = start_sim(args.sim, rig)
    daemon = Daemon(rig, record=not args.no_record, live=args.live, config_text=path.read_bytes())
    try:
        result = daemon.run(args.duration)
    finally:
        if sim is not None:
            sim.stop()
    for f in result.files:
        print(f"recorded {f}")
    if result.error is not None:
        raise result.error
    return 0
