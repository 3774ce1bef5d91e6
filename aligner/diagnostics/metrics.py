"""Figures of merit of an estimate (docs/formulation.md section 5): one home for each.

t10 / settling_time_s: when an estimate series settles inside a band around the truth.
nees / nees_band: the normalised estimation error squared and its chi-square band.
cramer_rao_bound: the bound N / sqrt(T) on a constant bias under white noise.
"""
from __future__ import annotations

import math

import numpy as np


def cramer_rao_bound(density, duration_s):
    """Cramer-Rao bound (1 sigma) on a constant bias observed through white noise of
    density N (units/sqrt(s): m/s/sqrt(s) for an accelerometer, rad/sqrt(s) for a gyro)
    over duration_s seconds, nothing else unknown: N / sqrt(T), in the bias's units."""
    return np.asarray(density, dtype=float) / math.sqrt(duration_s)


def time_to_bound_s(density, bias, fraction: float = 0.1):
    """The record length T at which the bound N / sqrt(T) reaches `fraction` of |bias|:
    T = (N / (fraction |bias|))^2, s."""
    return (np.asarray(density, dtype=float) / (fraction * np.abs(np.asarray(bias, dtype=float)))) ** 2


def t10(t_s, estimates, truth, fraction: float = 0.1) -> np.ndarray:
    """T10 per axis (docs/formulation.md section 5): the time after which |estimate - truth|
    <= fraction |truth| holds to the end of the series.

    t_s (N,): the series' times, s (measured from whatever origin they carry: an
    estimator whose first estimate comes at 1 s and is already inside the band has
    T10 = 1 s). estimates (N, m), truth (m,). Returns (m,): the time of the first sample
    of the final run inside the band; inf if the last sample is outside (never settled);
    NaN for an empty series. A NaN estimate counts as outside.
    """
    t = np.asarray(t_s, dtype=float)
    tr = np.asarray(truth, dtype=float).reshape(-1)
    out = np.full(tr.shape, np.nan)
    if len(t) == 0:
        return out
    est = np.asarray(estimates, dtype=float).reshape(len(t), tr.size)
    bad = ~(np.abs(est - tr) <= fraction * np.abs(tr))     # NaN counts as outside
    for j in range(tr.size):
        idx = np.flatnonzero(bad[:, j])
        if idx.size == 0:
            out[j] = t[0]
        elif idx[-1] == len(t) - 1:
            out[j] = np.inf
        else:
            out[j] = t[idx[-1] + 1]
    return out


def settling_time_s(t_s, estimates, truth, fraction: float = 0.1):
    """:func:`t10` measured from t_s[0], s: 0 if the band always holds, inf if it does
    not hold at the last epoch (never settled)."""
    t = np.asarray(t_s, dtype=float)
    return t10(t, estimates, truth, fraction) - t[0]


def nees(error, sigma) -> tuple[float, int]:
    """Normalised estimation error squared sum((e_i / sigma_i)^2) over the axes with a
    finite error and a finite positive sigma (diagonal covariance: the methods report
    per-axis sigmas only), and the number of those axes (its chi-square dof)."""
    e = np.asarray(error, dtype=float)
    s = np.asarray(sigma, dtype=float)
    ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
    return float(np.sum((e[ok] / s[ok]) ** 2)), int(ok.sum())


def nees_band(dof_total: int, n_runs: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided `level` band of the mean NEES over n_runs runs whose NEES are
    independent chi-square variables with dof_total degrees of freedom in all: n_runs
    times the mean is chi-square(dof_total) when the reported sigmas are right."""
    from .quantiles import chi2_ppf

    if n_runs <= 0 or dof_total <= 0:
        return (math.nan, math.nan)
    a = (1.0 - level) / 2.0
    return (chi2_ppf(a, dof_total) / n_runs, chi2_ppf(1.0 - a, dof_total) / n_runs)


#: the median absolute deviation of a normal sample over its standard deviation
MAD_NORMAL = 0.6744897501960817


def robust_std(x, axis: int = 0) -> np.ndarray:
    """Standard deviation from the median absolute deviation about the median, along
    `axis`: what the noise estimates use, so that outliers and a few bad blocks do not
    inflate the noise (for a normal sample it estimates the standard deviation)."""
    x = np.asarray(x, dtype=float)
    return np.median(np.abs(x - np.median(x, axis=axis, keepdims=True)), axis=axis) / MAD_NORMAL
