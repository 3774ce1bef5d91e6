"""Absolute time stamps as text: split exactly when read, written back bit for bit, and shown in messages.

A record whose time stamps are absolute (Unix or GPS seconds, ~1.7e9 s) cannot hold
them in one float64 without losing ~0.2 us (the spacing of doubles at 1.7e9 is 2.4e-7
s). The data keep t_s relative to a whole-second time_origin_s (aligner.core.data.ImuData).
Reading (:func:`split_seconds`, aligner.io.csv_files and aligner.io.column_map): the text
of a stamp is split into whole seconds (int64, exact) and fraction. Writing
(:func:`format_times`, aligner.io.row_writer.RowWriter): origin + t_s goes in the time
column (aligner.core.columns.TIME) as the whole seconds and the fraction formatted
separately, e.g. "1700000000.123456789": the fraction is t_s - floor(t_s) (exact in
float64 for t_s >= 0) in its shortest decimal that reads back to the same double, so
(whole - origin) + float("0." + digits) is t_s bit for bit. With time_origin_s = 0 the
time is written like every other column (FLOAT_FORMAT, '%.17g', which also round-trips
every float64). Messages (:func:`stamp_text`): the absolute time to 1 ns.
"""
from __future__ import annotations

import math

import numpy as np

#: CSV number format: 17 significant digits round-trip every float64 exactly (every
#: writer's, aligner.io.csv_writers's too).
FLOAT_FORMAT = "%.17g"

#: stamps at least this large (s) are absolute (Unix, GPS seconds): kept relative to a
#: whole-second origin (aligner.io.csv_files's module docstring); below it the float64 spacing is <= 1.2e-10 s
ABSOLUTE_TIME_S = 1e6


def split_seconds(texts) -> tuple[np.ndarray, np.ndarray]:
    """Decimal numbers as text (valid floats, finite) split exactly into (whole (n,)
    int64, fraction (n,) float64 in [0, 1)): value = whole + fraction, the fraction
    rounded once to float64. Plain unsigned decimals ("W.F", "W") go through numpy's C
    parser at once (1e6 stamps in about a second); anything else (a sign, an exponent,
    blanks) number by number, exactly (decimal.Decimal)."""
    texts = list(texts)
    n = len(texts)
    if not n:
        return np.zeros(0, np.int64), np.zeros(0)
    joined = ",".join(texts)
    plain = not any(c in joined for c in "eE+- \t\"")
    if plain and joined.count(".") != n:
        texts = [x if "." in x else x + ".0" for x in texts]   # whole numbers: "W" -> "W.0"
        joined = ",".join(texts)
    if plain and joined.count(".") == n and ",." not in "," + joined:
        # "W.F" -> "W,0.F": the whole part and the fraction as two floats (the whole part
        # is an integer below 2^53, exact)
        v = np.fromstring(joined.replace(".", ",0."), sep=",")
        if v.size == 2 * n:
            return v[0::2].astype(np.int64), v[1::2]
    import decimal

    whole = np.empty(n, np.int64)
    frac = np.empty(n)
    for k, text in enumerate(texts):
        d = decimal.Decimal(text.strip())
        w = int(d.to_integral_value(rounding=decimal.ROUND_FLOOR))
        whole[k], frac[k] = w, float(d - w)
    return whole, frac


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
