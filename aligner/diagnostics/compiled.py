"""Compiled loops of the result's diagnostics (c/aligner_diagnostics.c, built and cached by
aligner.core.cbuild on first use): the bias-instability pass's local-level recursion over a
grid of ratios (aligner.diagnostics.instability.local_level_loglik) and the Allan
correction's lagged products (aligner.diagnostics.consistency.lagged_means). Each caller
falls back to its numpy path when the routines cannot be built (no C compiler).

The routines do the numpy paths' operations in their order, element by element. The
recursion's sum of log s is one logarithm per ratio of the product of s's fractions plus
the sum of its exponents times ln 2 (c/aligner_diagnostics.h; no log in its loops), that
log the C library's, as numpy's float64 log is where it has no SIMD kernel of its own
(x86-64 below AVX-512): the paths give the same numbers bit for bit there
(tests/test_diagnostics_compiled.py)."""
from __future__ import annotations

import ctypes

import numpy as np

from ..core import cbuild

SOURCES = ("aligner_diagnostics.c",)
NAME = "aligner_diagnostics"


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    dp = ctypes.POINTER(ctypes.c_double)
    up = ctypes.POINTER(ctypes.c_uint64)
    lib.aligner_local_level.argtypes = [ctypes.c_long] * 3 + [dp] * 11 + [up] * 2
    lib.aligner_local_level.restype = ctypes.c_int
    lib.aligner_lagged_sums.argtypes = [ctypes.c_long] * 3 + [dp] * 2
    lib.aligner_lagged_sums.restype = ctypes.c_int


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None when it
#: cannot be built (no C compiler, a failed build)
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


def recursion_sums(lib: ctypes.CDLL, y, var, dt, dur, ratios) -> tuple[np.ndarray, np.ndarray]:
    """(ssq (A, K), logdet (A, K)): the local-level recursion's sums of nu^2 / s and of
    log s over the stretches 1 .. M-1 by aligner_local_level of `lib` (library()).

    y, var, dur (A, M), dt (A, M-1): each series' stretch estimates, their variances, their
    lengths and the times between them; ratios (A, K): each series' grid of q^2 / c."""
    dp = ctypes.POINTER(ctypes.c_double)
    y, var, dt, dur, r = (np.ascontiguousarray(v, dtype=float) for v in (y, var, dt, dur, ratios))
    a, m = y.shape
    k = r.shape[1]
    if var.shape != (a, m) or dur.shape != (a, m) or dt.shape != (a, max(m - 1, 0)) or r.shape != (a, k):
        raise ValueError(f"recursion_sums: shapes y {y.shape}, var {var.shape}, dt {dt.shape}, dur {dur.shape}, "
                         f"ratios {r.shape} do not match")
    ssq, logdet = np.empty((a, k)), np.empty((a, k))
    up = ctypes.POINTER(ctypes.c_uint64)
    scratch = [np.empty(k) for _ in range(4)]                    # x, p, prod, sb
    bits = [np.empty(k, dtype=np.uint64) for _ in range(2)]      # ebits, fbits
    rc = lib.aligner_local_level(m, a, k, *(v.ctypes.data_as(dp) for v in (y, var, dt, dur, r, ssq, logdet, *scratch)),
                                 *(b.ctypes.data_as(up) for b in bits))
    if rc != 0:
        raise ValueError(f"aligner_local_level refused m={m}, a={a}, k={k}")
    return ssq, logdet


def lagged_sums(lib: ctypes.CDLL, d, lags: int) -> np.ndarray:
    """(lags, m): row l-1 the sum over i of d[i] * d[i + l] (N - l products, added in order
    of i) for the columns of d (N, m), by aligner_lagged_sums of `lib` (library())."""
    dp = ctypes.POINTER(ctypes.c_double)
    d = np.ascontiguousarray(d, dtype=float)
    n, m = d.shape
    sums = np.empty((int(lags), m))
    if lib.aligner_lagged_sums(n, m, int(lags), d.ctypes.data_as(dp), sums.ctypes.data_as(dp)) != 0:
        raise ValueError(f"aligner_lagged_sums needs more than {lags} rows, got {n}")
    return sums
