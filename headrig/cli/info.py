"""Show what a recording holds: channels, types, message counts, duration, rates, metadata, attachments."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", nargs="+", help="an .mcap file, the parts of a split recording, or their directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _fmt_ns(ns: int | None) -> str:
    if ns is None:
        return "-"
    import datetime

    return datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def main(args: argparse.Namespace) -> int:
    from headrig.info import summarize

    summary = summarize(args.log)
    if args.json:
        print(json.dumps(summary.to_json_dict(), sort_keys=True))
        return 0
    out = sys.stdout
    out.write(f"files:       {', '.join(summary.files)}\n")
    if summary.truncated:
        out.write("state:       CUT OFF (readable up to the cut; `headrig salvage` repairs it)\n")
    out.write(f"profile:     {summary.profile or '-'}   library: {summary.library or '-'}\n")
    out.write(f"start:       {_fmt_ns(summary.start_ns)}\n")
    out.write(f"duration:    {summary.duration_s:.3f} s\n")
    out.write(f"messages:    {summary.messages}\n")
    out.write("channels:\n")
    width = max((len(c.topic) for c in summary.channels), default=10)
    for c in summary.channels:
        out.write(f"  {c.topic:<{width}}  {c.messages:>8}  {c.rate_hz:9.2f} Hz  {c.ros_type} ({c.message_encoding})\n")
    if summary.metadata:
        out.write("metadata:\n")
        for name, values in sorted(summary.metadata.items()):
            shown = ", ".join(f"{k}={v if len(v) < 60 else v[:57] + '...'}" for k, v in sorted(values.items()))
            out.write(f"  {name}: {shown}\n")
    if summary.attachments:
        out.write("attachments:\n")
        for a in summary.attachments:
            out.write(f"  {a['name']} ({a['media_type']}, {a['bytes']} bytes)\n")
    for w in summary.warnings:
        out.write(f"warning: {w}\n")
    return 0
