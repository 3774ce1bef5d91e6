"""Statistics of the glitch screen's streams and scores (aligner.records.glitches): the
largest of each row, a stream's quantum (its resolution), the median norm of a reference,
and the runs and clusters of flagged samples. quantum and median_norm run compiled
(c/aligner_glitch_scores.c, the library of aligner.records.running_ranks) when it is built,
by numpy otherwise: the same numbers bit for bit (tests/test_glitch_rates.py)."""
from __future__ import annotations

import numpy as np

from . import running_ranks


def row_max(s: np.ndarray) -> np.ndarray:
    """(N,) the largest of each row of s (N, k): numpy.max(s, axis=1) (exact, NaN kept), by
    k - 1 elementwise maxima of the columns instead of a reduction along the short rows
    (about 20 times faster for k = 3)."""
    s = np.asarray(s, dtype=float)
    if s.ndim != 2 or s.shape[1] == 0:
        return np.max(s, axis=1)
    out = s[:, 0].copy()
    for j in range(1, s.shape[1]):
        np.maximum(out, s[:, j], out=out)
    return out


def quantum(x: np.ndarray, compiled: bool = True) -> np.ndarray:
    """(3,) the resolution of each column of x (N, 3): the smallest nonzero step between
    consecutive values (values closer than 1e-9 of the column's median nonzero step are
    rounding, not steps); 0 for a column without steps. A quantised stream (an IMU's
    least significant bit, an attitude logged in hundredths of a degree) changes by one
    quantum with no glitch; its scale is never taken below it. compiled=False: numpy's
    path (the reference; the compiled one, its median's case included, hands it NaN steps)."""
    x = np.asarray(x, dtype=float)
    out = np.zeros(x.shape[1] if x.ndim == 2 else 3)
    if x.ndim != 2 or len(x) < 2:
        return out
    lib = running_ranks.library() if compiled else None
    if lib is not None:
        xc = np.ascontiguousarray(x)
        work = np.empty(len(xc))
        if lib.aligner_glitch_quantum(len(xc), xc.shape[1], xc.ctypes.data, out.ctypes.data, work.ctypes.data) == 0:
            return out
        out[:] = 0.0                                # the columns it filled before it handed over
    cols = np.ascontiguousarray(x.T)                # one row per column: contiguous passes
    steps = np.abs(cols[:, 1:] - cols[:, :-1])
    # the usual case without the median: when 1e-9 x the largest step is below the
    # smallest nonzero one, 1e-9 x the median is too (the median of the nonzero steps is
    # at most their largest, and rounding a product is monotone), so the smallest nonzero
    # step is kept and is the answer, as below; a column without steps is 0, as below
    least = np.min(np.where(steps > 0, steps, np.inf), axis=1)
    steady = np.isinf(least)
    if np.all(steady | (1e-9 * np.max(steps, axis=1) < least)):
        return np.where(steady, 0.0, least)
    for i in range(x.shape[1]):
        nz = steps[i][steps[i] > 0]
        if nz.size:
            nz = nz[nz > 1e-9 * np.median(nz)]
            out[i] = float(nz.min()) if nz.size else 0.0
    return out


def median_norm(ref, compiled: bool = True) -> float:
    """The median of the row norms of ref (N, 3); 0 for none. The norms as numpy.linalg.norm
    gives them, bit for bit (the same squares summed in the same order, one correctly
    rounded square root; tests/test_glitches.py), without its temporaries.
    compiled=False: numpy's path (the reference)."""
    ref = np.asarray(ref, dtype=float)
    if ref.ndim != 2 or not len(ref):
        return 0.0
    if ref.shape[1] != 3:
        return float(np.median(np.linalg.norm(ref, axis=1)))
    lib = running_ranks.library() if compiled else None
    if lib is not None:
        ref, work = np.ascontiguousarray(ref), np.empty(len(ref))     # work held through the call
        return float(lib.aligner_glitch_median_norm(len(ref), ref.ctypes.data, work.ctypes.data))
    x, y, z = ref[:, 0], ref[:, 1], ref[:, 2]
    return float(np.median(np.sqrt(x * x + y * y + z * z)))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[(first, last)] of the runs of True in mask, inclusive."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def clusters(steps: np.ndarray, span: int) -> list[tuple[int, int]]:
    """[(a, b)] of flagged step indices (sorted) grouped while at most `span` apart, a < b
    only (a lone step is left out)."""
    out: list[tuple[int, int]] = []
    if steps.size == 0:
        return out
    a = b = int(steps[0])
    for s in steps[1:]:
        if s - b <= span:
            b = int(s)
            continue
        if b > a:
            out.append((a, b))
        a = b = int(s)
    if b > a:
        out.append((a, b))
    return out
