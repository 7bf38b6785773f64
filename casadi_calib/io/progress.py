"""A one-line progress bar on stderr for reads that take more than a second.

Written here rather than taken from tqdm: reading bags needs a count, a rate and an estimate of
the time left, nothing else, and the package keeps its dependencies to what calibration needs.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

_WIDTH = 30


class Progress:
    """Counts ``done`` out of ``total`` items; draws only after ``delay_s`` and on a terminal.

    ``enabled=None`` means "if the stream is a terminal"; ``True``/``False`` force it."""

    def __init__(
        self,
        total: int,
        label: str,
        *,
        enabled: bool | None = None,
        delay_s: float = 1.0,
        stream: TextIO | None = None,
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.total = max(int(total), 0)
        self.label = label
        self.delay_s = delay_s
        self.start = time.monotonic()
        self._last_draw = 0.0
        self._drawn = False

    def update(self, done: int) -> None:
        """Report progress; cheap enough to call every few thousand items."""
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.start < self.delay_s or now - self._last_draw < 0.1:
            return
        self._last_draw = now
        self._draw(done, now)

    def close(self, done: int) -> None:
        """Draw the final state and end the line, if the bar was ever shown."""
        if self.enabled and self._drawn:
            self._draw(done, time.monotonic())
            self.stream.write("\n")
            self.stream.flush()

    def _draw(self, done: int, now: float) -> None:
        elapsed = now - self.start
        rate = done / elapsed if elapsed > 0 else 0.0
        fraction = min(done / self.total, 1.0) if self.total else 0.0
        filled = round(_WIDTH * fraction)
        left = (self.total - done) / rate if rate > 0 and self.total > done else 0.0
        bar = "#" * filled + "-" * (_WIDTH - filled)
        self.stream.write(
            f"\r{self.label} [{bar}] {100 * fraction:5.1f}% {done}/{self.total} msgs "
            f"{rate / 1000:.0f}k msg/s {elapsed:.1f} s elapsed, {left:.1f} s left"
        )
        self.stream.flush()
        self._drawn = True
