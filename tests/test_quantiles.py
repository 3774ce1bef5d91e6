"""aligner.diagnostics.quantiles against scipy.stats, which it stands in for: the same
float64 bits over grids of probabilities, values and degrees of freedom, the ends of
[0, 1] and of the support included."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from aligner.diagnostics import quantiles as Q

PROBS = [0.0, 1e-300, 1e-30, 1e-12, 1e-6, 0.001, 0.025, 0.1, 0.3, 0.5, 0.5 + 1e-12, 0.7, 0.9, 0.975, 0.999,
         1 - 1e-9, 1.0, -0.1, 1.1, math.nan]
DOFS = [1, 2, 3, 5, 12, 33, 255, 767, 1e4, 2.5, 17.3]
VALUES = [0.0, 1e-12, 1e-3, 0.2, 0.5, 0.99, 1.0, 1.01, 1.7, 3.0, 12.0, 1e3, 1e12, math.inf, -1.0, math.nan]


def _same(a: float, b: float) -> bool:
    a, b = float(a), float(b)
    return (math.isnan(a) and math.isnan(b)) or np.float64(a).view(np.int64) == np.float64(b).view(np.int64)


@pytest.mark.parametrize("dof", DOFS)
def test_chi_square_quantiles_are_scipy_stats_ones(dof):
    for p in PROBS:
        assert _same(Q.chi2_ppf(p, dof), stats.chi2.ppf(p, dof)), (p, dof)
        assert _same(Q.chi2_isf(p, dof), stats.chi2.isf(p, dof)), (p, dof)


@pytest.mark.parametrize("dfn", DOFS[::2])
@pytest.mark.parametrize("dfd", DOFS[1::2] + [24.7, 1e6])
def test_f_distribution_is_scipy_stats_one(dfn, dfd):
    for p in PROBS:
        assert _same(Q.f_ppf(p, dfn, dfd), stats.f.ppf(p, dfn, dfd)), (p, dfn, dfd)
    for x in VALUES:
        assert _same(Q.f_cdf(x, dfn, dfd), stats.f.cdf(x, dfn, dfd)), (x, dfn, dfd)
        assert _same(Q.f_sf(x, dfn, dfd), stats.f.sf(x, dfn, dfd)), (x, dfn, dfd)


def test_normal_upper_quantile_is_scipy_stats_one():
    for q in PROBS + [0.5 * 1e-3 / n for n in (60, 6_000, 600_000, 2e8)]:
        assert _same(Q.norm_isf(q), stats.norm.isf(q)), q


@pytest.mark.parametrize("dof", [0, -1, math.nan])
def test_no_degrees_of_freedom_give_nan_as_scipy_stats_does(dof):
    assert math.isnan(Q.chi2_ppf(0.5, dof)) and math.isnan(stats.chi2.ppf(0.5, dof))
    assert math.isnan(Q.f_cdf(1.0, dof, 3)) and math.isnan(stats.f.cdf(1.0, dof, 3))
