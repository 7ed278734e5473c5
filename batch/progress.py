"""A one-line progress bar on stderr, redrawn at most ten times a second."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30
REDRAW_S = 0.1


class ProgressBar:
    def __init__(self, total: int, stream: TextIO | None = None):
        self.total = total
        self.stream = sys.stderr if stream is None else stream
        self.start = time.perf_counter()
        self._last_draw = 0.0
        self._open = True

    def update(self, done: int, failed: int) -> None:
        now = time.perf_counter()
        if not self._open or (now - self._last_draw <= REDRAW_S and done != self.total):
            return
        self._last_draw = now
        filled = int(BAR_WIDTH * done / max(self.total, 1))
        rate = done / max(now - self.start, 1e-9)
        self.stream.write(
            f"\r[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {done}/{self.total}  {rate:5.1f} frames/s"
            f"  {failed} failed "
        )
        self.stream.flush()

    def finish(self) -> None:
        """End the bar's line, so that what follows starts on its own line."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False
