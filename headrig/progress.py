"""A small progress bar on stderr for long work (replay, simulate, bench); silent when not a terminal."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``update(done, total)`` redraws at most every 0.1 s; ``close()`` ends the line."""

    def __init__(self, label: str, enabled: bool | None = None, stream: TextIO | None = None,
                 unit: str = "") -> None:
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label = label
        self.unit = unit
        self._last = 0.0
        self._t0 = time.monotonic()
        self._drawn = False

    def update(self, done: float, total: float | None) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and (total is None or done < total):
            return
        self._last = now
        elapsed = now - self._t0
        if total:
            frac = max(0.0, min(1.0, done / total))
            filled = int(frac * 30)
            bar = "#" * filled + "-" * (30 - filled)
            text = f"\r{self.label} [{bar}] {frac * 100:5.1f}% {elapsed:6.1f}s"
        else:
            text = f"\r{self.label} {done:.0f}{self.unit} {elapsed:6.1f}s"
        self.stream.write(text)
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
