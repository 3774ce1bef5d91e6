"""What an IMU sample means, and converting samples by their meaning (formulation.md 7).

A sample x_k of an IMU series at epochs t_k is one of aligner.columns.IMU_SAMPLES:
"instant" (the value at t_k), "mean-prev" (the mean over [t_{k-1}, t_k]) or "mean-next"
(the mean over [t_k, t_{k+1}]). Every estimator that needs point values at the epochs,
or values at the step midpoints, converts here:

    at_epochs(x, samples, order=2 | 4)      values at t_k
    at_midpoints(x, samples, order=2 | 4)   values at (t_k + t_{k+1}) / 2, k = 0..N-2
    cell_edges(t, samples)                  the N+1 edges of the intervals the samples cover
    derivative(x, dt)                       d x / dt on a uniform grid

(The strapdown integration, aligner.ins, and the master resampling, aligner.io, work on
the running integral of interval means over cell_edges instead.)

End of record, one rule for all: where a conversion would need the cell beyond the
record (the value at t_{N-1} from mean-prev samples, at t_0 from mean-next ones), the
missing cell is extrapolated linearly from the last two, x_N = 2 x_{N-1} - x_{N-2}. The
end value is then the interior formula's second-order (O(h^2)) twin,
1.5 x_{N-1} - 0.5 x_{N-2}, instead of a copy of the last sample (first order, O(h)).
Interval means are assumed on a uniform grid (the estimators check their steps).
"""
from __future__ import annotations

import numpy as np

from .columns import IMU_SAMPLES


def _check(samples: str) -> None:
    if samples not in IMU_SAMPLES:
        raise ValueError(f"imu samples must be one of {IMU_SAMPLES}, got {samples!r}")


def _cells(x: np.ndarray, samples: str) -> np.ndarray:
    """The N+1 cell means m_j over [t_{j-1}, t_j], j = 0..N, of interval-mean samples:
    the record's N and the one missing at its open end, extrapolated linearly."""
    if samples == "mean-prev":       # x_k = m_k; m_N beyond the end
        return np.concatenate([x, 2 * x[-1:] - x[-2:-1]], axis=0)
    return np.concatenate([2 * x[:1] - x[1:2], x], axis=0)   # mean-next: x_k = m_{k+1}; m_0 before t_0


def at_epochs(x, samples: str, order: int = 2, end: str = "extrapolate") -> np.ndarray:
    """Point values at the epochs t_k from samples of meaning `samples`, (N, ...).

    order 2: the mean of the two cells either side of t_k (O(h^2)). order 4: the
    cell-average reconstruction (-m_{k-1} + 7 m_k + 7 m_{k+1} - m_{k+2}) / 12 (O(h^4))
    inside, the order-2 value at the two nodes nearest each end. "instant" samples are
    returned as they are (a copy for order 4). The record's open end follows the module's
    rule (a linearly extrapolated cell), or with end="hold" takes the end sample itself
    (the Kalman filter's rule, as its C runtime applies it at every segment end)."""
    if end not in ("extrapolate", "hold"):
        raise ValueError(f"end must be 'extrapolate' or 'hold', got {end!r}")
    _check(samples)
    x = np.asarray(x, dtype=float)
    if samples == "instant" or len(x) < 2:
        return x.copy() if order == 4 else x
    m = _cells(x, samples)               # node k sits between cells m_k and m_{k+1}
    out = 0.5 * (m[:-1] + m[1:])
    if order == 4 and len(x) >= 4:
        k = np.arange(1, len(x) - 2)
        out[1:len(x) - 2] = (-m[k - 1] + 7 * m[k] + 7 * m[k + 1] - m[k + 2]) / 12.0
    # the open end, 0.5 (x_end + (2 x_end - x_next)), written as the O(h^2) extrapolation
    k_end = -1 if samples == "mean-prev" else 0
    nxt = -2 if samples == "mean-prev" else 1
    out[k_end] = x[k_end] if end == "hold" else 1.5 * x[k_end] - 0.5 * x[nxt]
    return out


def at_midpoints(x, samples: str, order: int = 2) -> np.ndarray:
    """Values at the N-1 step midpoints (t_k + t_{k+1}) / 2 from samples of meaning
    `samples`, (N-1, ...).

    order 2: instant -- the mean of the two samples either side (O(h^2)); interval means
    -- the cell mean itself (the mean over [t_k, t_{k+1}], O(h^2) from the midpoint
    value). order 4 (needs N >= 4, else order 2): instant -- (-x_{k-1} + 9 x_k + 9 x_{k+1}
    - x_{k+2}) / 16, quadratic at the two end steps; interval means -- c - (c_left - 2 c +
    c_right) / 24, the cell mean at the end steps."""
    _check(samples)
    x = np.asarray(x, dtype=float)
    n = len(x)
    if samples == "instant":
        if order == 2 or n < 4:
            return 0.5 * (x[:-1] + x[1:])
        out = np.empty((n - 1,) + x.shape[1:])
        out[1:-1] = (-x[:-3] + 9 * x[1:-2] + 9 * x[2:-1] - x[3:]) / 16.0
        out[0] = (3 * x[0] + 6 * x[1] - x[2]) / 8.0
        out[-1] = (-x[-3] + 6 * x[-2] + 3 * x[-1]) / 8.0
        return out
    cells = x[1:] if samples == "mean-prev" else x[:-1]  # the mean over [t_k, t_k+1]
    if order == 2 or n < 4:
        return cells
    out = cells.copy()
    out[1:-1] = cells[1:-1] - (cells[:-2] - 2 * cells[1:-1] + cells[2:]) / 24.0
    return out


def cell_edges(t_s, samples: str) -> np.ndarray:
    """The N+1 edges of the intervals N interval-mean samples at epochs t_s cover: sample
    k covers [edge_k, edge_k+1]. mean-prev: (t_0 - (t_1 - t_0), t_0, ..., t_{N-1});
    mean-next: (t_0, ..., t_{N-1}, t_{N-1} + (t_{N-1} - t_{N-2})): the interval at the
    open end is taken as long as its neighbour. Needs N >= 2."""
    t = np.asarray(t_s, dtype=float)
    if samples == "mean-prev":
        return np.concatenate([[t[0] - (t[1] - t[0])], t])
    if samples == "mean-next":
        return np.concatenate([t, [t[-1] + (t[-1] - t[-2])]])
    raise ValueError(f"cell edges are for interval means (mean-prev, mean-next), got {samples!r}")


def derivative(x, dt: float) -> np.ndarray:
    """d x / dt along axis 0 on a uniform grid of step dt: 4th-order central differences
    inside, 2nd order at the two samples nearest each end (numpy.gradient)."""
    x = np.asarray(x, dtype=float)
    out = np.gradient(x, dt, axis=0, edge_order=2)
    if len(x) >= 5:
        out[2:-2] = (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / (12 * dt)
    return out
