"""Repair a cut-off recording (power loss, SIGKILL, full disk) into a valid indexed MCAP.

Every complete message up to the cut is kept, in order; nothing after the first incomplete or corrupt
record is guessed at. Exit 0 when the file was whole, 3 when data at the cut was lost, 1 on failure.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="the cut-off .mcap or .mcap.active file")
    p.add_argument("-o", "--output", help="output file (default: X.mcap.active -> X.mcap, X.mcap -> X.salvaged.mcap)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")


def main(args: argparse.Namespace) -> int:
    from headrig.salvage import salvage

    report = salvage(args.file, args.output)
    if args.json:
        print(json.dumps({
            "source": str(report.source), "output": str(report.output), "messages": report.messages,
            "channels": report.channels, "attachments": report.attachments, "metadata": report.metadata,
            "bytes_read": report.bytes_read, "source_bytes": report.source_bytes,
            "complete": report.complete, "stop_reason": report.stop_reason,
        }, sort_keys=True))
    else:
        print(report.describe())
    return 0 if report.complete else 3
