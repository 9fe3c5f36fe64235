"""Decode raw device bytes (a .bin capture, or the /raw/... topic of a recording) and print what they hold.

FORMAT is a device protocol (see the list below); with --json, one JSON object per decoded reply, packet or
event, one per line.
"""

from __future__ import annotations

import argparse
import sys

from headrig import registry


def add_arguments(p: argparse.ArgumentParser) -> None:
    formats = registry.names(registry.DECODERS)
    p.add_argument("format", choices=formats or None, metavar="FORMAT",
                   help="protocol: " + (", ".join(formats) if formats else "(none installed)"))
    p.add_argument("file", help="raw byte stream (.bin), a capture, or an .mcap with /raw/<device> topics")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--topic", help="the /raw/... topic to read from an MCAP (default: every /raw topic)")


def main(args: argparse.Namespace) -> int:
    import inspect

    decoder = registry.lookup(registry.DECODERS, args.format, "decoder")
    kwargs = {"as_json": args.json, "out": sys.stdout}
    if args.topic is not None:
        if "topic" not in inspect.signature(decoder).parameters:
            from headrig.errors import ConfigError

            raise ConfigError(f"the {args.format} decoder does not take --topic")
        kwargs["topic"] = args.topic
    return int(decoder(args.file, **kwargs) or 0)
