"""A tiny progress bar on stderr, shared by the commands that run long (`aligner
simulate`, `aligner estimate`).

On a terminal it is redrawn in place; otherwise (a log file, a pipe) it writes one line
per 10 %, so logs stay short. With delay_s > 0 nothing is shown until that many seconds
have passed since the bar was made: a run that ends sooner shows no bar at all.
"""
from __future__ import annotations

import sys
import time


class ProgressBar:
    """progress(fraction) for fraction 0..1 (clipped); label: what runs; stream: default
    sys.stderr; width: characters of the bar; delay_s: seconds before anything is
    drawn."""

    def __init__(self, label: str, stream=None, width: int = 30, delay_s: float = 0.0):
        self.label, self.width, self.delay_s = label, width, float(delay_s)
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._start = time.monotonic()
        self._last = -1
        self._shown = False

    def __call__(self, fraction: float) -> None:
        pct = int(100 * min(max(float(fraction), 0.0), 1.0))
        if not self._shown and time.monotonic() - self._start < self.delay_s:
            return
        self._shown = True
        if self.tty:
            if pct != self._last:
                n = pct * self.width // 100
                self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (self.width - n)}] {pct:3d}%")
                if pct == 100:
                    self.stream.write("\n")
                self.stream.flush()
        elif pct // 10 != self._last // 10 or (pct == 100 and self._last != 100):
            self.stream.write(f"{self.label}: {pct}%\n")
            self.stream.flush()
        self._last = pct

    def done(self) -> None:
        """End the bar: at 100 % if it was shown (a run that ended before the delay shows none)."""
        if self._shown and self._last != 100:
            self(1.0)

    def close(self) -> None:
        """End a bar left short (the run failed): on a terminal, the line it was drawing,
        so that what comes next starts on its own line."""
        if self._shown and self.tty and self._last != 100:
            self.stream.write("\n")
            self.stream.flush()
        self._last = 100
