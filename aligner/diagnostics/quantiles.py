"""Quantiles and tail probabilities of the chi-square, F and normal distributions, from scipy.special.

The functions scipy.stats's distributions call for these (chi2: 2 gammaincinv(k/2, p),
chdtri; f: fdtr, fdtrc, fdtri; norm: ndtri), with the same handling of the ends of
[0, 1] and of the support, so the numbers are scipy.stats's bit for bit
(tests/test_quantiles.py) without importing scipy.stats, which was most of every
command's start (`python -X importtime -c "import scipy.stats"`), nor its Python-level
wrapper per call. Scalars in, floats out; the degrees of freedom must be positive (NaN
otherwise, as scipy.stats gives).
"""
from __future__ import annotations

import math


def _special():
    import scipy.special as sc

    return sc


def _bad(*dof: float) -> bool:
    return not all(d > 0 for d in dof)          # NaN compares false: bad too


def _ppf(q: float, inner, upper: float = math.inf, lower: float = 0.0) -> float:
    if math.isnan(q) or not 0.0 <= q <= 1.0:
        return math.nan
    if q == 0.0:
        return lower
    if q == 1.0:
        return upper
    return float(inner(q)) + 0.0        # scipy.stats's `* scale + loc`: -0.0 becomes 0.0


def chi2_ppf(p: float, dof: float) -> float:
    """x with P(chi-square(dof) <= x) = p (scipy.stats.chi2.ppf)."""
    if _bad(dof):
        return math.nan
    sc = _special()
    return _ppf(p, lambda q: 2 * sc.gammaincinv(dof / 2, q))


def chi2_isf(p: float, dof: float) -> float:
    """x with P(chi-square(dof) > x) = p (scipy.stats.chi2.isf)."""
    if _bad(dof):
        return math.nan
    sc = _special()
    return _ppf(p, lambda q: sc.chdtri(dof, q), upper=0.0, lower=math.inf)


def f_ppf(q: float, dfn: float, dfd: float) -> float:
    """x with P(F(dfn, dfd) <= x) = q (scipy.stats.f.ppf)."""
    if _bad(dfn, dfd):
        return math.nan
    sc = _special()
    return _ppf(q, lambda p: sc.fdtri(dfn, dfd, p))


def _cdf(x: float, inner, below: float) -> float:
    if math.isnan(x):
        return math.nan
    if x <= 0.0:
        return below
    if x == math.inf:
        return 1.0 - below
    return float(inner(x))


def f_cdf(x: float, dfn: float, dfd: float) -> float:
    """P(F(dfn, dfd) <= x) (scipy.stats.f.cdf)."""
    if _bad(dfn, dfd):
        return math.nan
    sc = _special()
    return _cdf(x, lambda v: sc.fdtr(dfn, dfd, v), 0.0)


def f_sf(x: float, dfn: float, dfd: float) -> float:
    """P(F(dfn, dfd) > x) (scipy.stats.f.sf)."""
    if _bad(dfn, dfd):
        return math.nan
    sc = _special()
    return _cdf(x, lambda v: sc.fdtrc(dfn, dfd, v), 1.0)


def norm_isf(q: float) -> float:
    """z with P(N(0, 1) > z) = q (scipy.stats.norm.isf)."""
    sc = _special()
    return _ppf(q, lambda p: -sc.ndtri(p), upper=-math.inf, lower=math.inf)
