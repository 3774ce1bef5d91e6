"""Writing CSV rows a chunk at a time, with an absolute time column that loses nothing.

A record whose time stamps are absolute keeps t_s relative to a whole-second
time_origin_s (aligner.core.data.ImuData); this writer puts origin + t_s in the time
column (aligner.core.columns.TIME) with every digit, as aligner.io.timestamps.format_times
writes it, so the file reads back to t_s bit for bit; the values are in FLOAT_FORMAT
('%.17g', which round-trips every float64).

Use `RowWriter(path, columns, time_origin_s)` as a context manager and `write(t_s,
values)` for each chunk; the file is written atomically (aligner.io.output.atomic_file).
"""
from __future__ import annotations

import io
from typing import Any

import numpy as np

from .output import atomic_file
from .timestamps import FLOAT_FORMAT, format_times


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
