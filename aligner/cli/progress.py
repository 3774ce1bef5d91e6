"""A tiny progress bar and a batch's progress line on stderr, for the commands that run long (`aligner
simulate`, `aligner estimate`, `aligner batch`).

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


class CountProgress:
    """The progress line of a batch on stderr: "LABEL: D done, F failed, R remaining
    (S skipped, already done), T logs/min". On a terminal redrawn in place at every
    call; otherwise a line at most every `every_s` seconds and the last one."""

    def __init__(self, label: str, stream=None, every_s: float = 10.0):
        self.label, self.every_s = label, float(every_s)
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_t = -1e9
        self._open = False

    def __call__(self, done: int, failed: int, remaining: int, skipped: int, elapsed_s: float) -> None:
        rate = (done + failed) / elapsed_s * 60 if elapsed_s > 0 else 0.0
        text = (f"{self.label}: {done} done, {failed} failed, {remaining} remaining"
                + (f" ({skipped} skipped, already done)" if skipped else "")
                + (f", {rate:.3g} logs/min" if done + failed else ""))
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self._open = True
            if remaining == 0:
                self.stream.write("\n")
                self._open = False
        elif remaining == 0 or now - self._last_t >= self.every_s:
            self.stream.write(text + "\n")
            self._last_t = now
        self.stream.flush()

    def close(self) -> None:
        """End a line left open on a terminal (the batch stopped)."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False
