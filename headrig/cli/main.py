"""Entry point of the ``headrig`` command.

One place turns known errors into a one-line message: a :class:`~headrig.errors.HeadrigError` prints
``headrig: error: ...`` and exits 1; usage errors exit 2 (argparse); Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

import headrig
from headrig import registry
from headrig.errors import HeadrigError

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="headrig",
        description="Record, fuse and model with a head-mounted stereo + laser + IMU rig.",
    )
    parser.add_argument("--version", action="version", version=f"headrig {headrig.__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only errors on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in registry.names(registry.COMMANDS):
        module = registry.lookup(registry.COMMANDS, name, "command")
        doc = (module.__doc__ or "").strip()
        first = doc.splitlines()[0] if doc else name
        p = sub.add_parser(name, help=first, description=doc,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="headrig: %(levelname)s: %(message)s", stream=sys.stderr, force=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose, args.quiet)
    try:
        return int(args._module.main(args) or 0)
    except HeadrigError as exc:
        print(f"headrig: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("headrig: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
