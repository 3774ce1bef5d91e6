"""Running medians and percentiles along the columns of an array, scipy.ndimage's
median_filter / percentile_filter with mode="mirror" (origin 0), all of one window size
in one pass: the compiled aligner_running_ranks (c/aligner_rank.c, built and cached by
aligner.core.cbuild on first use), or scipy's filters column by column when it cannot be
built (no C compiler) or the values hold a NaN (not ordered).

Order statistics pick one of the values, so both paths give the same numbers bit for bit
(tests/test_running_ranks.py); 0.0 and -0.0 compare equal, so either may be the one
picked where both are in a window.
"""
from __future__ import annotations

import ctypes

import numpy as np

from ..core import cbuild

SOURCES = ("aligner_rank.c", "aligner_glitch_scores.c", "aligner_glitch_level.c")
NAME = "aligner_rank"


def percentile_rank(size: int, percentile: float) -> int:
    """The 0-based rank among `size` values that scipy.ndimage.percentile_filter returns
    for `percentile` (its rule: a negative percentile counts from 100, 100 is the
    largest, else int(size x percentile / 100))."""
    p = float(percentile)
    if p < 0.0:
        p += 100.0
    if not 0.0 <= p <= 100.0:
        raise ValueError(f"percentile must be in [-100, 100], got {percentile!r}")
    return size - 1 if p == 100.0 else int(float(size) * p / 100.0)


def median_rank(size: int) -> int:
    """The rank scipy.ndimage.median_filter returns among `size` values: size // 2 (the
    upper of the two middle values for an even size)."""
    return size // 2


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    dp, lp = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_long)
    lib.aligner_running_ranks.argtypes = [ctypes.c_long, ctypes.c_long, dp, ctypes.c_long, ctypes.c_long,
                                          lp, dp, dp, ctypes.POINTER(ctypes.c_int)]
    lib.aligner_running_ranks.restype = ctypes.c_int
    lib.aligner_running_ranks_scratch.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_long, lp, lp]
    lib.aligner_running_ranks_scratch.restype = None
    # the glitch screen's: the arrays' addresses passed as integers (numpy's .ctypes.data),
    # a few microseconds less per call than a typed pointer (data_as)
    vp, lg, db = ctypes.c_void_p, ctypes.c_long, ctypes.c_double
    lib.aligner_glitch_abs_residual.argtypes = [lg, lg, vp, lg, lg, vp, vp, vp]
    lib.aligner_glitch_abs_residual.restype = ctypes.c_int
    lib.aligner_glitch_scale_scores.argtypes = [lg, lg, vp, lg, lg, lg, db, db, vp, lg, vp, vp, vp, vp, vp]
    lib.aligner_glitch_scale_scores.restype = ctypes.c_int
    lib.aligner_glitch_level_axis_scores.argtypes = [lg, lg, vp, lg, lg, lg, lg, lg, db, db, vp, lg, db, vp, vp, vp]
    lib.aligner_glitch_level_axis_scores.restype = ctypes.c_int
    lib.aligner_glitch_level_axis_scores_scratch.argtypes = [lg, lg, lg, lg, vp, vp]
    lib.aligner_glitch_level_axis_scores_scratch.restype = None
    lib.aligner_glitch_interp.argtypes = [lg, vp, lg, vp, lg, vp, ctypes.c_int, vp]
    lib.aligner_glitch_interp.restype = ctypes.c_int
    lib.aligner_glitch_step_means.argtypes = [lg, vp, lg, vp, lg, vp, vp, vp]
    lib.aligner_glitch_step_means.restype = ctypes.c_int
    lib.aligner_glitch_quantum.argtypes = [lg, lg, vp, vp, vp]
    lib.aligner_glitch_quantum.restype = ctypes.c_int
    lib.aligner_glitch_matmul3.argtypes = [lg, vp, vp, vp]
    lib.aligner_glitch_matmul3.restype = None
    lib.aligner_glitch_matvec3t.argtypes = [lg, vp, vp, vp]
    lib.aligner_glitch_matvec3t.restype = None
    lib.aligner_glitch_median_norm.argtypes = [lg, vp, vp]
    lib.aligner_glitch_median_norm.restype = ctypes.c_double


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None when it
#: cannot be built (no C compiler, a failed build)
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


def scipy_ranks(x: np.ndarray, size: int, ranks) -> list[np.ndarray]:
    """running_ranks by scipy.ndimage.rank_filter, column by column (contiguous 1-D
    arrays: scipy's running 1-D filter, faster than one 2-D call)."""
    from scipy.ndimage import rank_filter

    x = np.asarray(x, dtype=float)
    return [np.column_stack([rank_filter(np.ascontiguousarray(x[:, i]), int(r), size=size, mode="mirror")
                             for i in range(x.shape[1])]) if x.shape[1] else x.copy() for r in ranks]


def compiled_ranks(lib: ctypes.CDLL, x: np.ndarray, size: int, ranks) -> list[np.ndarray]:
    """running_ranks by the compiled aligner_running_ranks of `lib` (library()), for any
    size, also one larger than the record (the window folded as scipy.ndimage's N-d
    filters fold it)."""
    x = np.asarray(x, dtype=float)
    out = compiled_column_ranks(lib, np.ascontiguousarray(x.T), size, ranks)
    return [out[r].T for r in range(len(out))]


def _scratch(lib: ctypes.CDLL, n: int, k: int, size: int, nranks: int) -> tuple[np.ndarray, np.ndarray]:
    """(work, iwork) of aligner_running_ranks_scratch's sizes."""
    doubles, ints = ctypes.c_long(), ctypes.c_long()
    lib.aligner_running_ranks_scratch(n, size, nranks, ctypes.byref(doubles), ctypes.byref(ints))
    return np.empty(max(doubles.value, 1)), np.empty(max(ints.value, 1), dtype=np.intc)


def compiled_abs_residual(lib: ctypes.CDLL, cols: np.ndarray, size: int, rank: int) -> np.ndarray | None:
    """|cols - its running rank `rank` among `size` values| of cols (k, N) C-contiguous
    without a NaN, by the compiled aligner_glitch_abs_residual of `lib` (library()): the
    numbers of cols - column_ranks(cols, size, [rank])[0] and numpy.abs, bit for bit; None
    when the result holds a NaN (an infinity in cols: the caller's ranks of it take scipy's
    path)."""
    k, n = cols.shape
    _checked(n, size, [rank])
    a = np.empty((k, n))
    work, iwork = _scratch(lib, n, k, size, 1)
    rc = lib.aligner_glitch_abs_residual(n, k, cols.ctypes.data, size, int(rank), a.ctypes.data, work.ctypes.data,
                                         iwork.ctypes.data)
    if rc < 0:
        raise ValueError(f"aligner_glitch_abs_residual refused n={n}, k={k}, size={size}, rank={rank}")
    return None if rc else a


def compiled_scale_scores(lib: ctypes.CDLL, a: np.ndarray, size: int, med_rank: int, upper_rank: int,
                          mad_to_sigma: float, upper_to_sigma: float, floor: np.ndarray,
                          edge: int) -> tuple[np.ndarray, np.ndarray]:
    """(scale, scores) of a (k, N) C-contiguous, values >= 0 without a NaN, by the compiled
    aligner_glitch_scale_scores (c/aligner_glitch_scores.h): scale = numpy.maximum(
    mad_to_sigma x med, upper / upper_to_sigma) of the running ranks med_rank and upper_rank
    among `size` values, scores = a / numpy.maximum(scale, floor[:, None]), 0 on the first
    and last `edge` samples; the numpy operations' numbers bit for bit. floor: (k,)."""
    k, n = a.shape
    _checked(n, size, [med_rank, upper_rank])
    ranks = np.empty((2, k, n))     # the ranks, then scale and scores in their place
    scale, scores = ranks[0], ranks[1]
    floor = np.ascontiguousarray(floor, dtype=float)
    if floor.shape != (k,):
        raise ValueError(f"floor must be one per column ({k},), got shape {floor.shape}")
    work, iwork = _scratch(lib, n, k, size, 2)
    rc = lib.aligner_glitch_scale_scores(n, k, a.ctypes.data, size, int(med_rank), int(upper_rank),
                                         float(mad_to_sigma), float(upper_to_sigma), floor.ctypes.data,
                                         int(edge), scale.ctypes.data, scores.ctypes.data,
                                         ranks.ctypes.data, work.ctypes.data, iwork.ctypes.data)
    if rc != 0:
        raise ValueError(f"aligner_glitch_scale_scores refused n={n}, k={k}, size={size}, edge={edge}")
    return scale, scores


def compiled_level_axis_scores(lib: ctypes.CDLL, cols: np.ndarray, res_size: int, res_rank: int, size: int,
                               med_rank: int, upper_rank: int, mad_to_sigma: float, upper_to_sigma: float,
                               floor: np.ndarray, edge: int, level: float) -> np.ndarray | None:
    """compiled_scale_scores's scores of a = compiled_abs_residual(lib, cols, res_size, res_rank)
    where they are above `level`, bit for bit, and a number at or below `level` (an upper
    bound of the score) on every other sample, in one compiled call
    (aligner_glitch_level_axis_scores, c/aligner_glitch_level.h: a kept in its scratch; the
    ranks bounded from below by counting the values above a few levels per window, and
    selected only where that bound leaves the score above `level`); floor: (k,), every
    value > 0. None when a holds a NaN (an infinity in cols: the caller's numpy path)."""
    k, n = cols.shape
    _checked(n, res_size, [res_rank])
    _checked(n, size, [med_rank, upper_rank])
    floor = np.ascontiguousarray(floor, dtype=float)
    if floor.shape != (k,):
        raise ValueError(f"floor must be one per column ({k},), got shape {floor.shape}")
    out = np.empty((k, n))
    doubles, ints = ctypes.c_long(), ctypes.c_long()
    lib.aligner_glitch_level_axis_scores_scratch(n, k, res_size, size, ctypes.addressof(doubles),
                                                 ctypes.addressof(ints))
    work, iwork = np.empty(max(doubles.value, 1)), np.empty(max(ints.value, 1), dtype=np.intc)
    rc = lib.aligner_glitch_level_axis_scores(n, k, cols.ctypes.data, res_size, res_rank, size, med_rank, upper_rank,
                                              mad_to_sigma, upper_to_sigma, floor.ctypes.data, edge, level,
                                              out.ctypes.data, work.ctypes.data, iwork.ctypes.data)
    if rc < 0:
        raise ValueError(f"aligner_glitch_level_axis_scores refused n={n}, k={k}, size={size}, edge={edge}, "
                         f"level={level}, floor={floor}")
    return None if rc else out


def compiled_column_ranks(lib: ctypes.CDLL, cols: np.ndarray, size: int, ranks) -> np.ndarray:
    """compiled_ranks of cols (k, N) C-contiguous, one series per row: (len(ranks), k, N)."""
    ranks = [int(r) for r in ranks]
    k, n = cols.shape
    out = np.empty((len(ranks), k, n))
    doubles, ints = ctypes.c_long(), ctypes.c_long()
    lib.aligner_running_ranks_scratch(n, size, len(ranks), ctypes.byref(doubles), ctypes.byref(ints))
    work, iwork = np.empty(max(doubles.value, 1)), np.empty(max(ints.value, 1), dtype=np.intc)
    rank_arr = (ctypes.c_long * max(len(ranks), 1))(*ranks)
    dp = ctypes.POINTER(ctypes.c_double)
    rc = lib.aligner_running_ranks(n, k, cols.ctypes.data_as(dp), size, len(ranks), rank_arr,
                                   out.ctypes.data_as(dp), work.ctypes.data_as(dp),
                                   iwork.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
    if rc != 0:
        raise ValueError(f"aligner_running_ranks refused n={n}, k={k}, size={size}, ranks={ranks}")
    return out


def _checked(n: int, size: int, ranks) -> list[int]:
    ranks = [int(r) for r in ranks]
    if not 1 <= size <= max(n, 1) or any(not 0 <= r < size for r in ranks):
        raise ValueError(f"window of {size} samples over {n} with ranks {ranks}: "
                         "need 1 <= size <= N and ranks in 0..size-1")
    return ranks


def running_ranks(x: np.ndarray, size: int, ranks) -> list[np.ndarray]:
    """One (N, k) array per rank in `ranks` (0-based, among `size` values): along each
    column of x (N, k), the ranks[r]-th smallest of the `size` values around each sample
    (x[i - size//2 .. i - size//2 + size - 1], mirrored at the ends as scipy's
    mode="mirror": median_rank(size) gives median_filter, percentile_rank(size, p)
    percentile_filter). Compiled (compiled_ranks), or scipy_ranks without a compiler or
    with a NaN in x.

    ValueError for a window longer than the record (size > N): scipy's 1-D filter, the
    fallback, reads outside the record there (scipy 1.17 returns unset memory), so the two
    paths would differ; the glitch screen never filters a record shorter than its window."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"x must be (N, k), got shape {x.shape}")
    ranks = _checked(len(x), size, ranks)
    lib = library() if x.size and ranks else None
    if lib is None or np.isnan(x).any():
        return scipy_ranks(x, size, ranks)
    return compiled_ranks(lib, x, size, ranks)


def column_ranks(cols: np.ndarray, size: int, ranks) -> np.ndarray:
    """running_ranks along the rows of cols (k, N) (one series per row, the transposed
    layout, without the copies to and from it): (len(ranks), k, N), the same numbers."""
    cols = np.ascontiguousarray(cols, dtype=float)
    if cols.ndim != 2:
        raise ValueError(f"cols must be (k, N), got shape {cols.shape}")
    ranks = _checked(cols.shape[1], size, ranks)
    lib = library() if cols.size and ranks else None
    if lib is None or np.isnan(cols).any():
        return np.stack([r.T for r in scipy_ranks(cols.T, size, ranks)]) if ranks else np.empty((0,) + cols.shape)
    return compiled_column_ranks(lib, cols, size, ranks)
