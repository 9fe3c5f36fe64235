#!/usr/bin/env python3
"""Record any serial device's bytes with their arrival times (same as ``headrig capture``).

    python tools/capture.py /dev/ttyUSB0 --baudrate 115200 -o tokin.bin --seconds 60

writes ``tokin.bin`` (the bytes as received) and ``tokin.bin.times`` (``OFFSET LENGTH UNIX_NS`` per read);
see headrig/capture.py for the format. Use it to collect the bytes of a device whose protocol headrig does
not know yet (the NEC Tokin MDP-A3U9S): capture while holding it still, then while turning it about each
axis in turn, and note what you did when.
"""

import sys

from headrig.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["capture", *sys.argv[1:]]))
