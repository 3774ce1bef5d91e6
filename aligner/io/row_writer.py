"""Writing CSV rows a chunk at a time, with an absolute time column that loses nothing; absolute times as text.

A record whose time stamps are absolute (Unix or GPS seconds, ~1.7e9 s) cannot hold
them in one float64 without losing ~0.2 us (the spacing of doubles at 1.7e9 is 2.4e-7
s). The data keep t_s relative to a whole-second time_origin_s (aligner.core.data.ImuData);
this writer puts origin + t_s in the time column (aligner.core.columns.TIME) as the whole
seconds and the fraction formatted separately, e.g. "1700000000.123456789": the
fraction is t_s - floor(t_s) (exact in float64 for t_s >= 0) in its shortest decimal
that reads back to the same double, so (whole - origin) + float("0." + digits) is t_s
bit for bit. With time_origin_s = 0 the time is written like every other column
(FLOAT_FORMAT, '%.17g', which also round-trips every float64).

Use `RowWriter(path, columns, time_origin_s)` as a context manager and `write(t_s,
values)` for each chunk; the file is written atomically (aligner.io.output.atomic_file).
"""
from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from .output import atomic_file

#: CSV number format: 17 significant digits round-trip every float64 exactly (every
#: writer's, aligner.io.csv_files's too).
FLOAT_FORMAT = "%.17g"


def format_times(t_s, time_origin_s: float = 0.0) -> list[str]:
    """The time column's text for relative times t_s (s, >= 0 when time_origin_s is not
    0) after the whole-second time_origin_s. ValueError for a non-whole origin, a
    negative or non-finite t_s with an origin."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    origin = float(time_origin_s)
    if origin == 0.0:
        return [FLOAT_FORMAT % x for x in t]
    if not (origin.is_integer() and origin > 0):
        raise ValueError(f"time_origin_s must be a positive whole number of seconds, got {time_origin_s!r}")
    if len(t) and not (np.all(np.isfinite(t)) and t.min() >= 0.0):
        raise ValueError("relative times after a time origin must be finite and >= 0")
    whole = np.floor(t)
    frac = t - whole                        # exact: t >= 0 and whole <= t < whole + 1
    secs = (whole + origin).astype(np.int64)  # origin <= 1e11: exact in int64 and float64
    out = []
    for w, f in zip(secs.tolist(), frac.tolist()):
        s = repr(f)
        if "e" in s:                        # below 1e-4: repr switches to an exponent
            s = np.format_float_positional(f, unique=True)
        out.append(f"{w}{s[1:]}")           # s is "0.ddd": keep ".ddd"
    return out


def stamp_text(origin_s: float, t_s: float) -> str:
    """One stamp for a message: repr of t_s (origin 0), else the absolute time origin_s +
    t_s to 1 ns. Unlike :func:`format_times` (what files hold: every digit, t_s >= 0) it
    rounds, for a reader, and takes any t_s (a stamp before the origin, e.g. a time that
    steps back before the first row's whole second)."""
    if not origin_s:
        return repr(float(t_s))
    w = math.floor(t_s)
    text = format(t_s - w, ".9f")
    if text.startswith("1"):
        w, text = w + 1, format(0.0, ".9f")
    return f"{int(origin_s) + w}{text[1:]}"


class RowWriter:
    """CSV rows of (time, values) written a chunk at a time: one header line, then
    format_times(t_s, time_origin_s) and the values in FLOAT_FORMAT. rows: the count
    written so far."""

    def __init__(self, path, columns, time_origin_s: float = 0.0):
        self.path, self.columns, self.time_origin_s = str(path), tuple(columns), float(time_origin_s)
        self.rows = 0
        self._ctx: Any = None     # the atomic_file context and its open file, inside `with`
        self._fh: Any = None

    def __enter__(self) -> "RowWriter":
        self._ctx = atomic_file(self.path, newline="")
        self._fh = self._ctx.__enter__()
        self._fh.write(",".join(self.columns) + "\n")
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)

    def write(self, t_s, values) -> None:
        """Rows for t_s (N,) and values (N, len(columns) - 1)."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        v = np.asarray(values, dtype=float)
        v = v.reshape(len(t), -1) if v.size else v.reshape(len(t), len(self.columns) - 1)
        if v.shape[1] != len(self.columns) - 1:
            raise ValueError(f"{v.shape[1]} value columns for header {self.columns}")
        if not len(t):
            return
        if self.time_origin_s == 0.0:
            np.savetxt(self._fh, np.column_stack([t, v]), fmt=FLOAT_FORMAT, delimiter=",")
        else:
            buf = io.StringIO()
            np.savetxt(buf, v, fmt=FLOAT_FORMAT, delimiter=",")
            rest = buf.getvalue().splitlines()
            self._fh.write("".join(f"{a},{b}\n" for a, b in zip(format_times(t, self.time_origin_s), rest)))
        self.rows += len(t)
