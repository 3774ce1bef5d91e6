"""Sums and means along the first axes of arrays of a few columns, the same numbers as numpy's at a fraction of the cost; the median step of a time series, kept for the series asked again.

numpy reduces a C-ordered (N, k) array along axis 0 (and an (n, c, k) one along axis 1)
by adding its rows one after the other, with an inner loop over the k columns: for the
2 to 7 columns of the package's triads and bias vectors that loop is most of the cost
(about 5 to 15 times the arithmetic). numpy.einsum's loop over the same arrays makes the
same additions in the same order: the results below are numpy's bit for bit on numpy 2.4
(tests/test_reductions.py checks them against numpy to the bound of a sum in another
order, and to the bit on 2.4). Other shapes and layouts go to numpy itself.
"""
from __future__ import annotations

import numpy as np

#: the column counts taken through numpy.einsum (more columns: numpy's own loop is fine)
FEW_COLUMNS = range(2, 8)


def column_sums(a) -> np.ndarray:
    """(k,) numpy.sum(a, axis=0) of a (N, k)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 2 and a.shape[1] in FEW_COLUMNS and a.flags.c_contiguous:
        return np.einsum("ij->j", a)
    return np.sum(a, axis=0)


def column_means(a) -> np.ndarray:
    """(k,) numpy.mean(a, axis=0) of a (N, k): column_sums(a) over N, as numpy divides."""
    a = np.asarray(a, dtype=float)
    return column_sums(a) / a.shape[0]


def column_stds(a) -> np.ndarray:
    """(k,) numpy.std(a, axis=0) of a (N, k): the root mean square of a less its column_means,
    by numpy.std's operations in its order."""
    a = np.asarray(a, dtype=float)
    d = a - column_means(a)
    return np.sqrt(column_sums(d * d) / a.shape[0])


def cluster_means(x, n_clusters: int, size: int) -> np.ndarray:
    """(n_clusters, k) numpy.mean(x[:n_clusters * size].reshape(n_clusters, size, -1), axis=1):
    the means of consecutive clusters of `size` rows of x (N, k)."""
    x = np.asarray(x, dtype=float)
    r = x[: n_clusters * size].reshape(n_clusters, size, -1)
    if x.ndim == 2 and r.shape[2] in FEW_COLUMNS and r.flags.c_contiguous:
        return np.einsum("bij->bj", r) / size
    return r.mean(axis=1)


#: the last few time series median_step_s was given (a copy of each) and their medians:
#: the record's checks, gaps, glitch screen and estimators all ask for the median step of
#: the same slave or master stamps (14 times in one differential run of a 60-s record)
_STEPS: list = []
_STEPS_KEPT = 4
#: the longest series kept (a copy each: at most _STEPS_KEPT x 1.6 MB held); a longer one's
#: median is worked out each time, its own cost dwarfing a lookup's saving anyway
STEPS_MAX_SAMPLES = 200_000


def median_step_s(t_s) -> float:
    """float(numpy.median(numpy.diff(t_s))) of a time series t_s (N,) with N >= 2, s: that
    number, kept for the last few series given (up to STEPS_MAX_SAMPLES samples) and taken
    again for one of the same bits."""
    t = np.asarray(t_s, dtype=float)
    for seen, step in _STEPS:
        if seen.shape == t.shape and np.array_equal(seen.view(np.int64), t.view(np.int64)):
            return step
    step = float(np.median(np.diff(t)))
    if t.size <= STEPS_MAX_SAMPLES:
        _STEPS.insert(0, (t.copy(), step))
        del _STEPS[_STEPS_KEPT:]
    return step
