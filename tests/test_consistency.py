"""The consistency check (aligner.consistency): its band is chi-square's, and the block
statistic of the differential method is chi-square / dof under white noise and large
under a drift."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from aligner import consistency as K


def test_band_is_the_chi2_quantiles_over_dof():
    lo, hi = K.chi2_per_dof_band(54)
    assert lo == pytest.approx(chi2.ppf(0.025, 54) / 54) and hi == pytest.approx(chi2.ppf(0.975, 54) / 54)
    assert lo < 1 < hi
    assert all(np.isnan(K.chi2_per_dof_band(0)))


def test_check_flags_outside_the_band_and_names_the_remedy():
    ok = K.check(1.0, 100, "residual_chi2_per_dof", "the assumed noise", "change X")
    assert ok["consistent"] and ok["band"][0] < 1 < ok["band"][1] and "change X" not in ok["note"]
    bad = K.check(9.0, 100, "residual_chi2_per_dof", "the assumed noise", "change X")
    assert not bad["consistent"] and "change X" in bad["note"] and "understate the error" in bad["note"]
    assert not K.check(float("nan"), 100, "nis_per_dof", "w", "r")["consistent"]
    with pytest.raises(ValueError, match="kind"):
        K.check(1.0, 10, "nope", "w", "r")


def test_block_statistic_is_chi2_under_white_noise_and_large_under_a_drift():
    rng = np.random.default_rng(5)
    h, n = 0.01, 6000
    t = np.arange(n) * h
    dens = np.array([1e-5, 2e-5, 1e-8])
    stats = []
    for _ in range(400):
        x = rng.standard_normal((n, 3)) * dens / np.sqrt(h)     # white, density dens
        s, dof = K.block_means_statistic(t, x, dens)
        stats.append(s * dof)
    assert dof == 3 * (K.N_BLOCKS - 1)
    stats = np.array(stats)
    # 400 draws of chi-square(27): the mean is known to sqrt(2 * 27 / 400) = 0.37 (1.4 %
    # of 27); 4 of those; and 95 % of draws inside the band (binomial sd 1.1 %, 4 sd)
    assert abs(stats.mean() - dof) < 4 * np.sqrt(2 * dof / 400)
    lo, hi = K.chi2_per_dof_band(dof)
    inside = np.mean((stats / dof >= lo) & (stats / dof <= hi))
    assert abs(inside - 0.95) < 4 * np.sqrt(0.95 * 0.05 / 400)
    # a drift of 100 sigma of the 60-s mean over the record (32 sigma of a 6-s block mean;
    # the block means span +-16 of their sigma, (16^2 / 3) * 10 / 9 = 95 per dof) is far outside
    x = rng.standard_normal((n, 3)) * dens / np.sqrt(h) + np.outer(t / t[-1], 100 * dens / np.sqrt(60.0))
    s, _ = K.block_means_statistic(t, x, dens)
    assert s > 10 * hi
