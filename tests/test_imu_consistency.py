"""The imu method's consistency check with the noise estimated from the record: the
whiteness of the residuals over ten blocks (aligner.diagnostics.consistency's
fitted_residual_blocks_statistic), whose degrees of freedom are what the fit leaves in the
block sums, not blocks x axes minus the number of unknowns."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from aligner.diagnostics import consistency as K
from aligner.estimators.estimate import estimate
from aligner.estimators.wander import method_sigmas
from aligner.sim.simulator import simulate


def _regression(n, columns, draws, seed):
    """Whitened residuals (draws, n, m) of the least-squares fit of `columns` (n, m, p) to
    white unit noise, and the fit's covariance (J^T J)^-1."""
    n_, m, p = columns.shape
    j = columns.reshape(n * m, p)
    cov = np.linalg.inv(j.T @ j)
    e = np.random.default_rng(seed).standard_normal((draws, n * m))
    r = e - (e @ j) @ cov @ j.T
    return r.reshape(draws, n, m), cov


def _columns(n, m, cycles):
    """A bias per axis and a sine and a cosine of `cycles` periods over the record on each
    axis: with cycles a multiple of the ten blocks, the sinusoids sum to zero in every
    block (they take nothing out of the block sums)."""
    t = np.arange(n) / n
    cols = []
    for axis in range(m):
        for f in (np.ones(n), np.sin(2 * np.pi * cycles * t), np.cos(2 * np.pi * cycles * t)):
            c = np.zeros((n, m))
            c[:, axis] = f
            cols.append(c)
    return np.stack(cols, axis=2)


@pytest.mark.slow
def test_fitted_block_statistic_counts_what_the_fit_takes_from_the_blocks():
    """Synthetic regression, 2 axes, 600 rows, a bias and a sinusoid pair per axis (p = 6),
    30 cycles (3 per block: zero block sums): the fit takes 2 degrees of freedom out of the
    20 block sums, not 6. Over 2000 noise draws the statistic's mean is 1 and its variance
    2 / dof (dof = 18 here, exactly: the block part of the hat matrix is a projection), and
    2.5 % of the draws are above the band; dividing by 20 - 6 instead made the mean
    18 / 14 = 1.29 and flagged ~10 % of them. Tolerances: 4 standard errors of 2000
    draws (mean: 4 sqrt(2/18/2000) = 0.030; variance: 4 x 3.7 % relative; the rate:
    4 sqrt(0.025 x 0.975 / 2000) = 0.014)."""
    n, m, draws = 600, 2, 2000
    cols = _columns(n, m, cycles=30)
    r, cov = _regression(n, cols, draws, seed=7)
    out = [K.fitted_residual_blocks_statistic(ri, cols, cov) for ri in r]
    stat = np.array([s for s, _ in out])
    dof = {d for _, d in out}
    assert dof == {18}
    assert abs(stat.mean() - 1.0) < 0.030
    assert stat.var() == pytest.approx(2.0 / 18, rel=4 * 0.037)
    hi = K.chi2_per_dof_band(18)[1]
    assert abs(np.mean(stat > hi) - 0.025) < 0.014
    # the count of unknowns instead: biased high, and the rate far above 2.5 %
    old = np.array([K.residual_blocks_statistic(ri, 6)[0] for ri in r])
    assert old.mean() == pytest.approx(18 / 14, abs=0.04)
    assert np.mean(old > K.chi2_per_dof_band(14)[1]) > 0.06


def test_fitted_block_statistic_is_the_old_one_for_block_constant_columns():
    """Biases only (columns constant everywhere, so in every block): the exact count is the
    number of unknowns and the statistic is residual_blocks_statistic's, to rounding."""
    n, m = 600, 3
    cols = _columns(n, m, cycles=30)[:, :, ::3]             # the biases alone
    r, cov = _regression(n, cols, 3, seed=8)
    for ri in r:
        new = K.fitted_residual_blocks_statistic(ri, cols, cov)
        old = K.residual_blocks_statistic(ri, 3)
        assert new[1] == old[1] == 27
        assert new[0] == pytest.approx(old[0], rel=1e-12)


@pytest.mark.slow
def test_imu_clean_records_are_flagged_at_the_nominal_rate():
    """20 clean records (S4 S-turns at 0.3 Hz, 30 s, tactical grade, the grade's axis
    matrices drawn and estimated, noise estimated from the record: the model is exact).
    The block statistic's mean is 1 (here the fit's 15 unknowns take only ~6 degrees of
    freedom out of the 60 block sums: divided by 60 - 15 the mean was 1.2; measured on
    40 such records: 1.195 and 5 flagged before, 0.998 and 1 flagged now, 54 degrees of
    freedom; the 400-record rates are benchmarks/consistency_flag_rates.py's). Tolerance:
    3 standard errors of the mean of 20 statistics of ~54 degrees of freedom,
    3 sqrt(2 / 54 / 20) = 0.13 (the old mean, 1.2, is 4.6 of those standard errors from
    1). The flags: at most 3 of 20 (P(Binomial(20, 0.025) > 3) = 0.14 %)."""
    stat, flagged = _clean_s_turn_checks("imu", 20)
    assert abs(np.mean(stat) - 1.0) < 0.13, np.mean(stat)
    assert flagged <= 3


def _clean_s_turn_checks(method: str, n: int):
    """(statistics, flagged count) of `method`'s consistency check on n clean records:
    S4 S-turns at 0.3 Hz, 30 s, tactical grade, axis matrices drawn and estimated, the
    noise estimated from the record."""
    stat, flagged = [], 0
    for k in range(n):
        sim = simulate("S4", grade="tactical", seed=5000 + k, duration_s=30.0, heading_freq_hz=0.3,
                       draw_axis_matrices=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = estimate(sim.master, sim.slave, method=method, estimate_scale_factor=True,
                           estimate_axis_misalignment=True)
        c = res.consistency
        assert c["kind"] == "residual_block_chi2_per_dof"
        stat.append(c["statistic"])
        flagged += not c["consistent"]
    return stat, flagged


@pytest.mark.slow
def test_instant_drop_outs_keep_the_per_sample_noise():
    """Instant samples, 5 % of them dropped (150 single drop-outs, bridged: the longer
    steps used as they are), noise given (the tactical grade, the simulator's): each
    remaining sample's noise is N sqrt(100 Hz) still. The bias sigma is then the clean
    record's times sqrt(3001 / 2851) (biases only: the information is the count of
    samples over their variance; 1e-6 for aligner.diagnostics.fisher's weak prior, ~1e-10, and the
    sums' rounding), and the residual chi-square per dof moves only by what the dropped
    rows held: 4 standard deviations of that, 4 sqrt(2 x 900) / 17100 = 0.01 (the same
    noise draws: the simulator removes samples from the clean record's). Whitened by the
    mean step's rate the noise was 2.5 % small on every sample: sigma as the clean
    record's and the statistic 1.05, above its band [0.98, 1.02] on every seed."""
    out = []
    for drop in (0, 150):
        sim = simulate("S4", grade="tactical", seed=21, duration_s=30.0, drop_slave=drop)
        res = estimate(sim.master, sim.slave, method="imu", grade="tactical")
        out.append((len(sim.slave.t_s), res))
    (n0, clean), (n1, dropped) = out
    assert (n0, n1) == (3001, 2851)
    # the method's own sigmas (before the end value's widening by a walk the record may
    # seem to show: that is the instability analysis's, aligner.estimators.wander)
    for a, b in zip(method_sigmas(dropped), method_sigmas(clean)):
        np.testing.assert_allclose(a / b, np.sqrt(n0 / n1), rtol=1e-6)
    assert abs(dropped.consistency["statistic"] - clean.consistency["statistic"]) < 0.01
    assert dropped.consistency["consistent"]


@pytest.mark.slow
def test_windowed_block_statistic_takes_out_the_fits_own_share():
    """The same check in windowed (its whitened step residuals, noise estimated from the
    record): 12 of the records above. Counting one degree of freedom per unknown its
    mean was 1.26 (5 of 40 flagged, benchmarks/consistency_imu_false_alarms.py --method windowed
    --matrices on --heading-freq-hz 0.3); with the fit's share taken out 1.05 (1 of 40;
    1.04 without the matrices, where both counts agree; those over the densities estimated
    from the residuals: the statistic now divides by a variance measured inside the blocks,
    with the fit's share of it taken out too, fitted_residual_blocks_within_statistic,
    and holds the same tolerance). Tolerance: 3 standard errors of
    the mean of 12 statistics of ~54 degrees of freedom, 3 sqrt(2 / 54 / 12) = 0.17 (the
    old mean, 1.26, is 4.7 of those standard errors from 1)."""
    stat, _ = _clean_s_turn_checks("windowed", 12)
    assert abs(np.mean(stat) - 1.0) < 0.17, np.mean(stat)
