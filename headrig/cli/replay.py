"""Replay a recording through the fusion stages and modelers, offline.

By default the log runs as fast as possible and nothing is lost; ``--speed 1`` paces it in real time (×N
for N). Modes follow the log's ``/headrig/mode`` switches (recorded from the remote); ``--modeler NAME``
runs a modeler over the whole log instead. Results: ``--json`` prints one JSON object per model per line;
``--out DIR`` writes each model as JSON, PLY/OBJ mesh and a PNG top view; ``--record OUT.mcap`` writes the
replayed stream plus everything computed (odometry, models) to a new recording.

Extra stages (e.g. the visual odometry) add their own options below; they come from
headrig.registry.REPLAY_STAGES.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from headrig import registry


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", nargs="+", help="an .mcap file, the parts of a split recording, or their directory")
    p.add_argument("--speed", type=float, default=None,
                   help="pace the replay: 1 = real time, N = N times faster (default: as fast as possible)")
    p.add_argument("--remap", action="append", default=[], metavar="FROM=TO", help="rename a topic")
    p.add_argument("--topics", nargs="+", default=None, help="replay only these topics")
    p.add_argument("--modeler", action="append", default=[], metavar="MODE",
                   help="run this modeler over the whole log (repeatable); default: follow /headrig/mode")
    p.add_argument("--out", metavar="DIR", help="export every model (JSON, PLY/OBJ, PNG top view, URDF)")
    p.add_argument("--json", action="store_true", help="print one JSON object per model per line")
    p.add_argument("--record", metavar="OUT.mcap", help="write the replayed and computed stream to a recording")
    p.add_argument("--live", action="store_true", help="also serve the stream to Foxglove (ws://127.0.0.1:8765)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    for name in registry.names(registry.REPLAY_STAGES):
        module = registry.lookup(registry.REPLAY_STAGES, name, "replay stage")
        group = p.add_argument_group(f"{name} stage")
        module.add_arguments(group)


def _parse_remap(items: list[str]) -> dict[str, str]:
    from headrig.errors import ConfigError

    out = {}
    for item in items:
        src, sep, dst = item.partition("=")
        if not sep or not src or not dst:
            raise ConfigError(f"--remap expects FROM=TO, found {item!r}")
        out[src] = dst
    return out


def build_stages(args: argparse.Namespace) -> list[Any]:
    """The optional stages the arguments ask for, in registry order."""
    stages = []
    for name in registry.names(registry.REPLAY_STAGES):
        module = registry.lookup(registry.REPLAY_STAGES, name, "replay stage")
        stage = module.create(args)
        if stage is not None:
            stages.append(stage)
    return stages


def run_replay(args: argparse.Namespace) -> tuple[Any, Any]:
    """Replay per ``args``; returns (ModelingSession, ReplayStats). Shared with ``headrig batch``."""
    from headrig.bus import Bus
    from headrig.modeling import ModelingSession, export_all
    from headrig.pipeline import Pipeline
    from headrig.progress import ProgressBar
    from headrig.recorder import McapLogWriter
    from headrig.replay import Replay

    bus = Bus(backpressure=True)
    # --modeler replaces mode following: the user asked for these modelers over the whole log
    session = ModelingSession(bus=None, forced_modes=tuple(args.modeler), follow_mode_changes=not args.modeler)
    writer = McapLogWriter(args.record, fsync=False) if args.record else None
    live = None
    if args.live:
        from headrig.live import LiveServer

        live = LiveServer(bus)
        live.start()

    def sink(env: Any) -> None:
        if writer is not None:
            writer.write(env)
        bus.publish_envelope(env)

    pipeline = Pipeline([*build_stages(args), session], sink)
    bar = ProgressBar("replay", enabled=False if args.no_progress else None)
    replay = Replay(pipeline.push, args.log, speed=args.speed, remap=_parse_remap(args.remap),
                    topics=args.topics, progress=bar.update)
    try:
        stats = replay.run()
        pipeline.close()
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        if live is not None:
            live.stop()
    if args.out:
        paths = export_all(session.outputs, args.out)
        for i, timed in enumerate(session.outputs):
            timed.files = [str(p) for p in paths[i]]
    return session, stats


def main(args: argparse.Namespace) -> int:
    session, stats = run_replay(args)
    if args.json:
        for timed in session.outputs:
            obj = timed.output.result.to_json_dict()
            obj["model_time_s"] = round(timed.seconds, 6)
            if timed.files:
                obj["files"] = timed.files
            print(json.dumps(obj, sort_keys=True))
        if not session.outputs and not session.modes_seen:
            print("headrig: note: no models: the log has no mode switches (/headrig/mode); "
                  "use --modeler MODE to run a modeler over the whole log", file=sys.stderr)
    else:
        print(f"replayed {stats.published} messages ({stats.log_duration_s:.1f} s of log) "
              f"in {stats.wall_s:.1f} s" + (" — the log is cut off; replayed up to the cut" if stats.truncated else ""))
        if not session.outputs and not session.modes_seen:
            print("no models: the log has no mode switches (/headrig/mode); "
                  "use --modeler MODE to run a modeler over the whole log")
        for timed in session.outputs:
            r = timed.output.result
            body = {k: v for k, v in r.to_json_dict().items() if k not in ("mode", "ok", "stamp_ns")}
            status = "ok" if r.ok else "CANNOT MODEL"
            print(f"{r.mode:12s} {status:12s} {json.dumps(body, sort_keys=True)}  ({timed.seconds * 1000:.1f} ms)")
            for f in timed.files:
                print(f"    wrote {f}")
    for warning in stats.warnings:
        print(f"headrig: warning: {warning}", file=sys.stderr)
    for mode, why in session.unavailable.items():
        print(f"headrig: warning: mode {mode!r} was switched on but has no modeler ({why})", file=sys.stderr)
    if stats.skipped:
        shown = ", ".join(f"{k}: {v}" for k, v in sorted(stats.skipped.items())[:5])
        print(f"headrig: note: skipped messages without a headrig mapping: {shown}", file=sys.stderr)
    if stats.decode_errors:
        shown = ", ".join(f"{k}: {v}" for k, v in sorted(stats.decode_errors.items()))
        print(f"headrig: warning: undecodable messages skipped: {shown}", file=sys.stderr)
    return 0
