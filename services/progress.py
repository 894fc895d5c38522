"""One progress display for every long-running command: a single self-rewriting line on stderr."""

from __future__ import annotations

import sys
import time
from typing import TextIO

#: Redraw at most this often (s), so a tight loop is not slowed down by terminal output.
REDRAW_PERIOD = 0.1
BAR_WIDTH = 30


class ProgressBar:
    """``bar.update(done, total=None, note="")`` redraws; ``bar.close()`` ends the line.

    With an unknown total it shows a counter instead of a bar. On a non-terminal stream (CI logs) it
    prints a line at most every ``log_period`` seconds instead of rewriting one.
    """

    def __init__(self, label: str, total: float | None = None, stream: TextIO | None = None,
                 log_period: float = 5.0) -> None:
        self.label = label
        self.total = total
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()
        self._last = 0.0
        self._interactive = self.stream.isatty()
        self._log_period = log_period
        self._text = ""

    def update(self, done: float, total: float | None = None, note: str = "") -> None:
        if total is not None:
            self.total = total
        now = time.perf_counter()
        period = REDRAW_PERIOD if self._interactive else self._log_period
        if now - self._last < period:
            return
        self._last = now
        self._draw(done, note, now)

    def _draw(self, done: float, note: str, now: float) -> None:
        elapsed = now - self.started
        if self.total:
            fraction = min(max(done / self.total, 0.0), 1.0)
            filled = int(round(fraction * BAR_WIDTH))
            body = f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {fraction:6.1%}"
        else:
            body = f"{done:g}"
        self._text = f"{self.label} {body} {note} ({elapsed:.1f} s)".rstrip()
        if self._interactive:
            self.stream.write("\r\x1b[2K" + self._text)
        else:
            self.stream.write(self._text + "\n")
        self.stream.flush()

    def close(self, done: float | None = None, note: str = "") -> None:
        if done is not None:
            self._draw(done, note, time.perf_counter())
        if self._interactive:
            self.stream.write("\n")
            self.stream.flush()
