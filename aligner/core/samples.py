"""What an IMU sample means, and converting samples by their meaning (docs/formulation.md section 7).

A sample x_k of an IMU series at epochs t_k is one of aligner.core.columns.IMU_SAMPLES:
"instant" (the value at t_k), "mean-prev" (the mean over [t_{k-1}, t_k]) or "mean-next"
(the mean over [t_k, t_{k+1}]). Every estimator that needs point values at the epochs,
or values at the step midpoints, converts here:

    at_epochs(x, samples, order=2 | 4)      values at t_k
    at_midpoints(x, samples, order=2 | 4)   values at (t_k + t_{k+1}) / 2, k = 0..N-2
    cell_edges(t, samples)                  the N+1 edges of the intervals the samples cover
    derivative(x, dt)                       d x / dt on a uniform grid
    derivative_t(t, x)                      d x / dt on any increasing grid (jitter, drop-outs)

at_epochs and at_midpoints take the epochs too (t_s=...): on a grid that is not uniform
(jitter, a bridged drop-out) they use the same reconstruction on the real steps -- the
derivative of the running integral of the cell means, or Lagrange interpolation of
instant values, on the nearest nodes -- and on a uniform grid exactly the formulas below.

(The strapdown integration, aligner.core.ins, and the master resampling, aligner.records.resample, work on
the running integral of interval means over cell_edges instead.)

End of record, one rule for all: where a conversion would need the cell beyond the
record (the value at t_{N-1} from mean-prev samples, at t_0 from mean-next ones), the
missing cell is extrapolated linearly from the last two, x_N = 2 x_{N-1} - x_{N-2}. The
end value is then the interior formula's second-order (O(h^2)) twin,
1.5 x_{N-1} - 0.5 x_{N-2}, instead of a copy of the last sample (first order, O(h)).
"""
from __future__ import annotations

import numpy as np

from .columns import IMU_SAMPLES, INSTANT, MEAN_NEXT, MEAN_PREV


def _check(samples: str) -> None:
    if samples not in IMU_SAMPLES:
        raise ValueError(f"imu samples must be one of {IMU_SAMPLES}, got {samples!r}")


def _cells(x: np.ndarray, samples: str) -> np.ndarray:
    """The N+1 cell means m_j over [t_{j-1}, t_j], j = 0..N, of interval-mean samples:
    the record's N and the one missing at its open end, extrapolated linearly."""
    if samples == MEAN_PREV:       # x_k = m_k; m_N beyond the end
        return np.concatenate([x, 2 * x[-1:] - x[-2:-1]], axis=0)
    return np.concatenate([2 * x[:1] - x[1:2], x], axis=0)   # mean-next: x_k = m_{k+1}; m_0 before t_0


#: relative spread of the steps below which a grid counts as uniform (the uniform formulas
#: then apply: their difference from the general ones is of this order times h^4 terms)
UNIFORM_TOLERANCE = 1e-9


def is_uniform(t_s) -> bool:
    """True when the steps of t_s are equal to UNIFORM_TOLERANCE of their mean."""
    t = np.asarray(t_s, dtype=float)
    if len(t) < 3:
        return True
    dt = np.diff(t)
    mean = dt.mean()
    return bool(np.all(np.abs(dt - mean) <= UNIFORM_TOLERANCE * abs(mean)))


def lagrange_weights(nodes: np.ndarray, z: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Weights w (N, m) with sum_j w_ij f(nodes_ij) = p(z_i) (deriv=0) or p'(z_i)
    (deriv=1), p the polynomial through the m nodes of row i. nodes (N, m), z (N,)."""
    nodes = np.asarray(nodes, dtype=float)
    z = np.asarray(z, dtype=float)[:, None]
    m = nodes.shape[1]
    d = z - nodes                                        # (N, m)
    w = np.empty_like(nodes)
    for j in range(m):
        others = [i for i in range(m) if i != j]
        den = np.prod([nodes[:, j] - nodes[:, i] for i in others], axis=0)
        if deriv == 0:
            num = np.prod([d[:, i] for i in others], axis=0)
        else:
            num = sum(np.prod([d[:, l] for l in others if l != i], axis=0) for i in others)
        w[:, j] = num / den
    return w


def _stencil(n_nodes: int, centre: np.ndarray, m: int) -> np.ndarray:
    """(len(centre), m) node indices: m consecutive nodes around each centre (the left
    one of the two middle nodes for even m), shifted inside [0, n_nodes)."""
    start = np.clip(np.asarray(centre) - (m - 1) // 2, 0, max(n_nodes - m, 0))
    return start[:, None] + np.arange(min(m, n_nodes))[None, :]


def _apply(w: np.ndarray, idx: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.einsum("nm,nm...->n...", w, x[idx])


def derivative_t(t_s, x) -> np.ndarray:
    """d x / dt along axis 0 at the epochs t_s (N,), any increasing grid: the derivative of
    the quartic through the 5 nearest samples (4th order; the stencil shifts inward at
    the ends). Equal to :func:`derivative`'s interior formula on a uniform grid."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float)
    n = len(t)
    if n < 2:
        return np.zeros_like(x)
    idx = _stencil(n, np.arange(n), 5)
    w = lagrange_weights(t[idx] - t[:, None], np.zeros(n), deriv=1)
    return _apply(w, idx, x)


def _running_integral(t: np.ndarray, x: np.ndarray, samples: str) -> tuple[np.ndarray, np.ndarray]:
    """(edges (N+2,), X (N+2, ...)): the running integral of the cell means at the cell
    edges, the open end's cell extrapolated linearly (the module's end rule) and as long
    as its neighbour."""
    m = _cells(x, samples)                                 # N+1 cells
    if samples == MEAN_PREV:
        edges = np.concatenate([[t[0] - (t[1] - t[0])], t, [t[-1] + (t[-1] - t[-2])]])
    else:
        edges = np.concatenate([[t[0] - (t[1] - t[0])], t, [t[-1] + (t[-1] - t[-2])]])
    h = np.diff(edges)                                     # N+1 widths
    shape = (1,) + m.shape[1:]
    X = np.concatenate([np.zeros(shape), np.cumsum(h.reshape((-1,) + (1,) * (m.ndim - 1)) * m, axis=0)])
    return edges, X


def _at_epochs_t(t: np.ndarray, x: np.ndarray, samples: str, end: str) -> np.ndarray:
    edges, X = _running_integral(t, x, samples)
    n = len(t)
    centre = np.arange(1, n + 1)                           # t_k is edge k+1
    idx = _stencil(len(edges), centre, 5)
    w = lagrange_weights(edges[idx], t, deriv=1)
    out = _apply(w, idx, X)
    if end == "hold":
        k_end = -1 if samples == MEAN_PREV else 0
        out[k_end] = x[k_end]
    return out


def _at_midpoints_t(t: np.ndarray, x: np.ndarray, samples: str) -> np.ndarray:
    mid = 0.5 * (t[:-1] + t[1:])
    n = len(t)
    if samples == INSTANT:
        idx = _stencil(n, np.arange(n - 1), 4)
        return _apply(lagrange_weights(t[idx], mid, deriv=0), idx, x)
    edges, X = _running_integral(t, x, samples)
    idx = _stencil(len(edges), np.arange(1, n), 4)         # midpoint k lies in [edge k+1, edge k+2]
    return _apply(lagrange_weights(edges[idx], mid, deriv=1), idx, X)


def at_epochs(x, samples: str, order: int = 2, end: str = "extrapolate", t_s=None) -> np.ndarray:
    """Point values at the epochs t_k from samples of meaning `samples`, (N, ...).

    order 2: the mean of the two cells either side of t_k (O(h^2)). order 4: the
    cell-average reconstruction (-m_{k-1} + 7 m_k + 7 m_{k+1} - m_{k+2}) / 12 (O(h^4))
    inside, the order-2 value at the two nodes nearest each end. "instant" samples are
    returned as they are (a copy for order 4). The record's open end follows the module's
    rule (a linearly extrapolated cell), or with end="hold" takes the end sample itself
    (the Kalman filter's rule, as its C runtime applies it at every segment end).
    t_s: the epochs (N,); when given and not uniform (:func:`is_uniform`), the values
    come from the real steps (module docstring; order 4 in the interior)."""
    if end not in ("extrapolate", "hold"):
        raise ValueError(f"end must be 'extrapolate' or 'hold', got {end!r}")
    _check(samples)
    x = np.asarray(x, dtype=float)
    if samples == INSTANT or len(x) < 2:
        return x.copy() if order == 4 else x
    if t_s is not None and len(x) >= 3 and not is_uniform(t_s):
        return _at_epochs_t(np.asarray(t_s, dtype=float), x, samples, end)
    m = _cells(x, samples)               # node k sits between cells m_k and m_{k+1}
    out = 0.5 * (m[:-1] + m[1:])
    if order == 4 and len(x) >= 4:
        k = np.arange(1, len(x) - 2)
        out[1:len(x) - 2] = (-m[k - 1] + 7 * m[k] + 7 * m[k + 1] - m[k + 2]) / 12.0
    # the open end, 0.5 (x_end + (2 x_end - x_next)), written as the O(h^2) extrapolation
    k_end = -1 if samples == MEAN_PREV else 0
    nxt = -2 if samples == MEAN_PREV else 1
    out[k_end] = x[k_end] if end == "hold" else 1.5 * x[k_end] - 0.5 * x[nxt]
    return out


def at_midpoints(x, samples: str, order: int = 2, t_s=None) -> np.ndarray:
    """Values at the N-1 step midpoints (t_k + t_{k+1}) / 2 from samples of meaning
    `samples`, (N-1, ...).

    order 2: instant -- the mean of the two samples either side (O(h^2)); interval means
    -- the cell mean itself (the mean over [t_k, t_{k+1}], O(h^2) from the midpoint
    value). order 4 (needs N >= 4, else order 2): instant -- (-x_{k-1} + 9 x_k + 9 x_{k+1}
    - x_{k+2}) / 16, quadratic at the two end steps; interval means -- c - (c_left - 2 c +
    c_right) / 24, the cell mean at the end steps. t_s: the epochs (N,); when given and
    not uniform, the values come from the real steps (module docstring)."""
    _check(samples)
    x = np.asarray(x, dtype=float)
    n = len(x)
    if t_s is not None and n >= 4 and not is_uniform(t_s):
        return _at_midpoints_t(np.asarray(t_s, dtype=float), x, samples)
    if samples == INSTANT:
        if order == 2 or n < 4:
            return 0.5 * (x[:-1] + x[1:])
        out = np.empty((n - 1,) + x.shape[1:])
        out[1:-1] = (-x[:-3] + 9 * x[1:-2] + 9 * x[2:-1] - x[3:]) / 16.0
        out[0] = (3 * x[0] + 6 * x[1] - x[2]) / 8.0
        out[-1] = (-x[-3] + 6 * x[-2] + 3 * x[-1]) / 8.0
        return out
    cells = x[1:] if samples == MEAN_PREV else x[:-1]  # the mean over [t_k, t_k+1]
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
    if samples == MEAN_PREV:
        return np.concatenate([[t[0] - (t[1] - t[0])], t])
    if samples == MEAN_NEXT:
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
