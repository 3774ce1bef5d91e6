"""The consistency check (aligner.diagnostics.consistency): its band is chi-square's, and the block
statistic of the differential method is chi-square / dof under white noise and large
under a drift."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from aligner.diagnostics import consistency as K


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


def _ma1(rng, n, cols=1):
    """(w_k + w_{k+1}) / 2 of unit white w: lag-1 autocovariance 1/4, gamma_0 1/2,
    long-run variance L = 1 (the taps' sum squared), S = sum k g_k = 1/4."""
    w = rng.standard_normal((n + 1, cols))
    return 0.5 * (w[1:] + w[:-1])


def test_allan_correction_removes_the_bias_of_correlated_estimates():
    """Allan variance of 20-sample clusters of the MA(1) above: m AVAR = L - 3 S / m =
    1 - 0.0375 (aligner.diagnostics.consistency.allan_correction's docstring), a 3.75 % bias. With
    1.2e6 samples (60,000 clusters) the Allan variance's own scatter is chi-square with
    nb - 1 dof: its 99.9 % band is +-1.9 %, so the plain value sits outside it and the
    corrected one inside (the autocovariances add ~0.1 %)."""
    from scipy.stats import chi2 as c2

    rng = np.random.default_rng(11)
    n, h, m = 1_200_000, 0.01, 20
    x = _ma1(rng, n)
    t = np.arange(n) * h
    nb = n // m
    means = x[: nb * m].reshape(nb, m, -1).mean(axis=1)
    plain = m * 0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0)        # L = 1 expected, minus the bias
    lo, hi = c2.ppf(0.0005, nb - 1) / (nb - 1), c2.ppf(0.9995, nb - 1) / (nb - 1)
    f = K.allan_correction(t, x, m * h)
    assert f[0] == pytest.approx(1 / (1 - 3 * 0.25 / m), rel=0.01)      # 1.039; the autocovariance's scatter ~0.3 %
    assert not lo <= plain[0] <= hi                                       # the bias shows
    assert lo <= plain[0] * f[0] <= hi                                    # corrected: L = 1 within the scatter
    # white input: the factor is 1 within the autocovariances' scatter (lags 1..8, each
    # ~1/sqrt(n); S / m ~ 0.02 / 20 = 1e-3), and a slow ramp on top does not move it
    # (the zero line of lags 9..24 takes the ramp's uniform autocovariance out)
    white = rng.standard_normal((200_000, 1))
    tw = np.arange(len(white)) * h
    fw = K.allan_correction(tw, white, m * h)[0]
    assert 1.0 <= fw < 1.01
    ramp = 3.0 * np.linspace(-1, 1, len(x))[:, None]
    assert K.allan_correction(t, x + ramp, m * h)[0] == pytest.approx(f[0], rel=0.01)
    assert np.all(K.allan_correction(t[:10], x[:10], m * h) == 1.0)        # too short: no correction


def _ma1_estimates(rng, n, m=6):
    """Per-epoch estimates like the differential method's: white noise through a 2-tap
    stencil (lag-1 correlation 0.5), so the Allan correction matters."""
    e = rng.standard_normal((n + 1, m))
    return e[1:] + e[:-1]


@pytest.mark.parametrize("n", [K.CORRELATION_LAGS * 3 + 1, 100, K.LAG_CHUNK_ROWS, K.LAG_CHUNK_ROWS + 1,
                               2 * K.LAG_CHUNK_ROWS + 25, 6001])
@pytest.mark.parametrize("compiled", [True, False])
def test_lagged_means_are_the_per_lag_means_bit_for_bit(n, compiled):
    """allan_correction's autocovariances without a mean per lag: the
    per-lag np.mean(d[:-k] * d[k:], axis=0) exactly (the same additions in the same order),
    at lengths around the chunk boundaries and for columns of very different scales, with a
    NaN too; by the compiled loop (aligner.diagnostics.compiled, where it can be built) and
    by numpy's chunks."""
    rng = np.random.default_rng(n)
    lags = 3 * K.CORRELATION_LAGS
    x = rng.normal(size=(n, 6)) * np.array([1e-9, 1e-3, 1.0, 1e3, 1e7, 1.0]) + rng.normal(size=6)
    x[:, 5] = np.cumsum(x[:, 5])                       # correlated, as the per-epoch estimates are
    d = x - np.mean(x, axis=0)
    ref = np.array([np.mean(d[:-k] * d[k:], axis=0) for k in range(1, lags + 1)])
    assert np.array_equal(K.lagged_means(d, lags, compiled=compiled), ref)
    d[n // 2, 2] = np.nan                              # in the lags that pair it with a row, and no other
    ref = np.array([np.mean(d[:-k] * d[k:], axis=0) for k in range(1, lags + 1)])
    assert np.array_equal(K.lagged_means(d, lags, compiled=compiled), ref, equal_nan=True)
    with pytest.raises(ValueError, match="more than"):
        K.lagged_means(d[:lags], lags)


def test_block_means_within_statistic_is_chi2_on_short_records():
    """On 3-s records (300 epochs at 100 Hz: 10 blocks of 30, 3 clusters each) the statistic
    is chi-square(54) / 54: of 60 records, above its 95 % band at most 8 (binomial, p =
    2.5 %: a false failure has probability 1.8e-5) and their mean within 4.5 standard
    errors of 1 (sd sqrt(2 / 54 / 60) = 0.025: false failure 7e-6). The whole record's
    Allan density (block_means_statistic) is ~1.25 here."""
    from scipy.stats import binom

    rng = np.random.default_rng(11)
    lo, hi = K.chi2_per_dof_band(54)
    stats = []
    for _ in range(60):
        s, dof = K.block_means_within_statistic(_ma1_estimates(rng, 300), 0.01, 0.2)
        assert dof == 54
        stats.append(s)
    stats = np.array(stats)
    assert binom.sf(8, 60, 0.025) < 2e-5
    assert np.sum(stats > hi) <= 8 and np.sum(stats < lo) <= 8
    assert abs(stats.mean() - 1.0) < 4.5 * np.sqrt(2 / 54 / 60)


def test_block_means_within_statistic_flags_a_drift_and_refuses_short_blocks():
    """A ramp of 3 long-run sigma of the 3-s mean over the record puts it far above the band;
    blocks too short for two clusters of more than CORRELATION_LAGS epochs give (nan, 0)."""
    rng = np.random.default_rng(12)
    x = _ma1_estimates(rng, 300)
    x[:, 0] += np.linspace(-1, 1, 300) * 3 * 2 / np.sqrt(300) * 3
    s, _ = K.block_means_within_statistic(x, 0.01, 0.2)
    assert s > K.chi2_per_dof_band(54)[1]
    s, dof = K.block_means_within_statistic(_ma1_estimates(rng, 200), 0.01, 0.2)
    assert dof == 0 and np.isnan(s)


@pytest.mark.slow
def test_differential_flag_rate_on_short_clean_records():
    """The differential method on 60 clean 3-s records (every scenario and grade in turn,
    benchmarks.consistency_flag_rates' records): below and above its band at most 8 each
    (false failure 1.8e-5 each at the nominal 2.5 %), mean statistic within 4.5 standard
    errors of 1 (before the density was measured inside the blocks: mean ~1.25)."""
    from benchmarks.consistency_flag_rates import one

    got = [one("differential", k, 3.0, first_seed=7000) for k in range(60)]
    s = np.array([g["statistic"] for g in got])
    assert np.sum(s > np.array([g["hi"] for g in got])) <= 8
    assert np.sum(s < np.array([g["lo"] for g in got])) <= 8
    assert abs(s.mean() - 1.0) < 4.5 * np.sqrt(2 / 54 / 60)


@pytest.mark.slow
def test_differential_check_on_short_clean_records_is_at_its_nominal_rate():
    """The differential method's check itself (aligner.estimators.differential.per_epoch_consistency,
    on a uniform grid without restarts: the path every default run takes) on 200 clean 3-s
    series of per-epoch estimates, the density passed in as the estimator passes it
    (estimates_density of the same record). Its statistic is chi-square(54) / 54, so:
    above the 97.5 % point of chi-square(54) / 54 at most 15 of 200 (binomial at 2.5 %:
    P(more) = 5.1e-5) and the mean within 4 standard errors of 1 (sd sqrt(2 / 54 / 200):
    P(beyond) = 3.2e-5); the test's false failure rate is below 1e-4. The statistic
    divided by the whole record's Allan density (what the check did before) has mean ~1.1
    and a spread ~1.4 times chi-square's here, ~12 % of records above that point: it fails."""
    from aligner.estimators import differential as D

    rng = np.random.default_rng(21)
    t = np.arange(300) * 0.01
    hi = K.chi2_per_dof_band(54)[1]
    stats = []
    for _ in range(200):
        x = _ma1_estimates(rng, 300)
        c = D.per_epoch_consistency(t, x, D.estimates_density(t, x))
        assert c["dof"] == 54
        stats.append(c["statistic"])
    stats = np.array(stats)
    assert np.sum(stats > hi) <= 15
    assert stats.mean() < 1.0 + 4.0 * np.sqrt(2 / 54 / 200)


def _fitted_whitened_residuals(rng, n: int = 500, block: int = 20):
    """Whitened residuals like the windowed method's on a 5-s record with the noise
    estimated from them: white steps through a 2-tap stencil (neighbouring steps
    correlated, as the INS's sample model makes them), a bias fitted per axis (the mean
    taken out), each axis divided by the MAD scale of its own 20-step block sums
    (estimate_noise's 25 values per axis). Returns (r, jacobian, covariance)."""
    e = rng.standard_normal((n + 1, 6))
    x = (e[1:] + e[:-1]) / 2.0
    x -= x.mean(axis=0)
    nb = n // block
    sums = x[:nb * block].reshape(nb, block, 6).sum(axis=1)
    x /= np.median(np.abs(sums - np.median(sums, axis=0)), axis=0) / 0.6745 / np.sqrt(block)
    jac = np.zeros((n, 6, 6))
    jac[:, np.arange(6), np.arange(6)] = 1.0
    return x, jac, np.eye(6) / n


@pytest.mark.slow
def test_fitted_residual_blocks_within_statistic_is_chi2_with_the_noise_read_from_the_residuals():
    """With each axis whitened by a density read from the same residuals (the windowed
    method's estimated noise), the block sums over those densities
    (fitted_residual_blocks_statistic) have a mean ~1.2 on 5-s records (E[1 / (chi2(nu) /
    nu)] for nu ~ 9 per axis, the MAD's small-sample bias, the fitted bias); against the
    variance measured inside the blocks the statistic is chi-square(54) / 54. Of 300 draws,
    the mean within 4 standard errors of 1 (sd sqrt(2 / 54 / 300) = 0.011: false failure
    6e-5), above and below the band at most 19 each (binomial at 2.5 %: P(more) = 8.5e-5); the old
    statistic's mean is more than 0.1 above 1 (9 of its standard errors)."""
    from scipy.stats import binom

    rng = np.random.default_rng(31)
    lo, hi = K.chi2_per_dof_band(54)
    new, old = [], []
    for _ in range(300):
        r, jac, cov = _fitted_whitened_residuals(rng)
        s, dof = K.fitted_residual_blocks_within_statistic(r, jac, cov, cluster=20)
        assert dof == 54
        new.append(s)
        old.append(K.fitted_residual_blocks_statistic(r, jac, cov)[0])
    new_a = np.array(new)
    assert binom.sf(19, 300, 0.025) < 1e-4
    assert abs(new_a.mean() - 1.0) < 4.0 * np.sqrt(2 / 54 / 300)
    assert np.sum(new_a > hi) <= 19 and np.sum(new_a < lo) <= 19
    assert np.mean(old) > 1.1


def test_fitted_residual_blocks_within_statistic_flags_a_drift_and_refuses_short_blocks():
    """A ramp of 3 long-run sigma of a block sum across the record on one axis puts the
    statistic far above its band (54 degrees of freedom); blocks too short for three
    clusters of more than CORRELATION_LAGS steps give (nan, 0)."""
    rng = np.random.default_rng(32)
    r, jac, cov = _fitted_whitened_residuals(rng)
    r[:, 2] += np.linspace(-1.0, 1.0, len(r)) * 3.0 / np.sqrt(50)
    s, _ = K.fitted_residual_blocks_within_statistic(r, jac, cov, cluster=20)
    assert s > K.chi2_per_dof_band(54)[1]
    s, dof = K.fitted_residual_blocks_within_statistic(r[:200], jac[:200], cov, cluster=20)
    assert dof == 0 and np.isnan(s)


@pytest.mark.slow
def test_windowed_statistic_on_short_clean_records_has_mean_one():
    """The windowed method (noise estimated from the record, its default) on 40 clean 5-s
    records (benchmarks.consistency_flag_rates' records, every scenario and grade in turn):
    the mean statistic within 4 standard errors of 1 (chi-square(54) / 54: sd
    sqrt(2 / 54 / 40) = 0.030; false failure 6e-5), at most 6 above the band (binomial at
    2.5 %: P(more) = 5.5e-5). Before the within-block variance it was ~1.2 (0.23 on these
    records: 7 standard errors)."""
    from benchmarks.consistency_flag_rates import one

    got = [one("windowed", k, 5.0, first_seed=9000) for k in range(40)]
    s = np.array([g["statistic"] for g in got])
    assert abs(s.mean() - 1.0) < 4.0 * np.sqrt(2 / 54 / 40)
    assert np.sum(s > np.array([g["hi"] for g in got])) <= 6


@pytest.mark.slow
def test_innovation_blocks_statistic_is_chi2_at_any_level():
    """White innovations (50 updates x 6 axes, a 5-s record at 10 Hz) of a different level
    on every axis (0.5 to 2 in variance: the filter's densities off as a measured noise may
    be): the statistic is chi-square(30) / 30 whatever the level. Of 400 draws the mean
    within 4 standard errors of 1 (sd sqrt(2 / 30 / 400) = 0.013: false failure 6e-5),
    above and below the band at most 23 each (binomial at 2.5 %: P(more) = 9e-5)."""
    from scipy.stats import binom

    rng = np.random.default_rng(41)
    level = np.sqrt(np.array([0.5, 0.8, 1.0, 1.3, 1.6, 2.0]))
    lo, hi = K.chi2_per_dof_band(30)
    got = []
    for _ in range(400):
        s, dof = K.innovation_blocks_statistic(rng.standard_normal((50, 6)) * level)
        assert dof == 30
        got.append(s)
    s_a = np.array(got)
    assert binom.sf(23, 400, 0.025) < 1e-4
    assert abs(s_a.mean() - 1.0) < 4.0 * np.sqrt(2 / 30 / 400)
    assert np.sum(s_a > hi) <= 23 and np.sum(s_a < lo) <= 23


def test_innovation_blocks_statistic_ignores_the_level_and_flags_a_walk():
    """The statistic is the same with every axis's level scaled (float rounding: the
    ratios are scale-free); a random walk of each update's own sigma on one axis (the
    innovations of a bias that wanders: its block sums grow with the block) puts it far
    above its band; fewer than two updates per block give (nan, 0)."""
    rng = np.random.default_rng(42)
    e = rng.standard_normal((50, 6))
    s, _ = K.innovation_blocks_statistic(e)
    assert abs(K.innovation_blocks_statistic(e * np.array([0.5, 1, 2, 3, 1.7, 0.1]))[0] - s) < 1e-9
    e[:, 1] += np.cumsum(rng.standard_normal(50))
    assert K.innovation_blocks_statistic(e)[0] > K.chi2_per_dof_band(30)[1]
    s, dof = K.innovation_blocks_statistic(e[:9])
    assert dof == 0 and np.isnan(s)


@pytest.mark.slow
def test_kalman_statistic_on_short_clean_records_has_mean_one_and_ignores_the_level():
    """The Kalman filter (noise measured from the record, its default) on 40 clean 5-s
    records (benchmarks.consistency_flag_rates' records): the mean statistic within 4
    standard errors of 1 (chi-square(30) / 30: sd sqrt(2 / 30 / 40) = 0.041; false failure
    6e-5; the innovations' small lag-1 correlation adds ~1 + 2 rho / 5, ~2 %), at most 6 above
    the band (binomial at 2.5 %: P(more) = 5.5e-5). And on one of them the entry does not
    move when the whitened innovations are scaled, as a filter's densities off by a factor
    scale them (the NIS per dof against F, before, moved by the factor squared)."""
    from aligner import estimate
    from aligner.estimators.kalman.method import nis_consistency
    from aligner.sim.simulator import simulate
    from benchmarks.consistency_flag_rates import one, record_case

    got = [one("kalman", k, 5.0, first_seed=9000) for k in range(40)]
    s = np.array([g["statistic"] for g in got])
    assert abs(s.mean() - 1.0) < 4.0 * np.sqrt(2 / 30 / 40)
    assert np.sum(s > np.array([g["hi"] for g in got])) <= 6
    sc, gr, hd = record_case(1)
    sim = simulate(sc, heading_deg=hd, grade=gr, seed=9001, duration_s=5.0, gm_sigma_acc_mps2=0.0,
                   gm_sigma_gyro_radps=0.0)
    res = estimate(sim.master, sim.slave, method="kalman")
    d = res.details
    nis = d.nis[np.isfinite(d.nis)]
    dof_noise = 138.0
    a = nis_consistency(nis, d.nis_dof, "estimated", dof_noise, d.innovations_white)
    b = nis_consistency(nis * 1.21, d.nis_dof, "estimated", dof_noise, d.innovations_white * 1.1)
    assert a["kind"] == "innovation_block_chi2_per_dof" and res.consistency["statistic"] == a["statistic"]
    assert abs(a["statistic"] - b["statistic"]) < 1e-9


def test_autocovariances_are_kept_for_the_same_series_only():
    """allan_correction's autocovariances: lagged_means of the series less its mean, given
    again (the same array) for a series equal to the last bit for bit, even as another
    object, and made afresh for one that differs in one element or in the lags asked."""
    rng = np.random.default_rng(4)
    x = rng.normal(size=(3000, 6))
    g = K.autocovariances(x, 24)
    assert np.array_equal(g, K.lagged_means(x - np.mean(x, axis=0), 24))
    assert K.autocovariances(x.copy(), 24) is g
    assert not g.flags.writeable
    y = x.copy()
    y[1500, 2] += 1e-9
    h = K.autocovariances(y, 24)
    assert h is not g and np.array_equal(h, K.lagged_means(y - np.mean(y, axis=0), 24))
    assert K.autocovariances(y, 12).shape == (12, 6)
    # the two callers of one series (the density at NOISE_CLUSTER_S, the block check at its
    # own cluster) get the numbers a fresh computation gives
    t = np.arange(3000) * 0.01
    fresh = K.allan_correction(t, x, 0.3)
    K.autocovariances(y, 24)                         # another series kept: x made afresh
    assert np.array_equal(K.allan_correction(t, x, 0.3), fresh)
