"""Time offset between two records by cross-correlation (a coarse start for the fits).

Convention: dt > 0 means the slave's record shows a motion later than the reference's,
x_s(t) ~ x_r(t - dt) (a slave sample stamped t measured the motion at t - dt).
"""
from __future__ import annotations

import numpy as np


def cross_correlation(t_s, x_s, t_r, x_r, max_offset_s: float = 0.3) -> tuple[float, float]:
    """(dt s, peak correlation) maximising the correlation of x_s(t) with x_r(t - dt) over
    |dt| <= max_offset_s. x_s, x_r: (N, 3) on their own uniform stamps t_s, t_r (s); the
    reference is interpolated onto the slave's stamps. Means removed per axis,
    correlations summed over axes, the peak refined by a parabola through the best step
    and its neighbours. The peak correlation (<= 1) says whether dt means anything."""
    t_s, t_r = np.asarray(t_s, float), np.asarray(t_r, float)
    x_s, x_r = np.asarray(x_s, float), np.asarray(x_r, float)
    step = float(np.median(np.diff(t_s)))
    lags = np.arange(-round(max_offset_s / step), round(max_offset_s / step) + 1) * step
    keep = (t_s > t_s[0] + max_offset_s + 0.1) & (t_s < t_s[-1] - max_offset_s - 0.1)
    keep &= (t_s > t_r[0] + max_offset_s + 0.1) & (t_s < t_r[-1] - max_offset_s - 0.1)
    if keep.sum() < 8:
        return 0.0, 0.0
    ts = t_s[keep]
    xs = x_s[keep] - x_s[keep].mean(0)
    c = np.empty(lags.size)
    for i, lag in enumerate(lags):
        xr = np.column_stack([np.interp(ts - lag, t_r, x_r[:, j]) for j in range(3)])
        xr -= xr.mean(0)
        den = np.sqrt(np.sum(xs ** 2) * np.sum(xr ** 2))
        c[i] = np.sum(xs * xr) / den if den > 0 else 0.0
    i = int(np.argmax(c))
    if 0 < i < c.size - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        frac = 0.5 * (c[i - 1] - c[i + 1]) / den if den < 0 else 0.0
        return float(lags[i] + frac * step), float(c[i])
    return float(lags[i]), float(c[i])


def cross_correlation_offset(t_s, x_s, t_r, x_r, max_offset_s: float = 0.3) -> float:
    """dt of :func:`cross_correlation` alone."""
    return cross_correlation(t_s, x_s, t_r, x_r, max_offset_s)[0]
