"""Wandering biases: the simulator's random walk and ramp, truth.json's end value and mean,
the end-vs-mean variance q^2 T / 3, and the bias instability found (or not) in a record."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import chi2

import aligner
from aligner.diagnostics.instability import (
    FALSE_RATE_BOUND,
    block_estimates,
    history_variances,
    random_walk_density,
    triad_random_walk_density,
)
from aligner.io.truth import truth_dict
from aligner.sim.simulator import simulate, simulate_stream

NOISE_OFF = dict(vrw_mps_rts=0.0, arw_rad_rts=0.0)


def test_random_walk_variance_grows_as_q2_t():
    """Increments of the simulated walk over lags of 1, 10 and 100 s: their sum of squares
    over q^2 * lag is chi-square with as many dof as increments (3 axes, non-overlapping);
    each within its two-sided 99.9 % band (a false failure 1 in 1000 per lag, and the
    seed is fixed, so the test is deterministic)."""
    q_a, q_g = 2e-4, 3e-7
    sim = simulate("S2", grade="paper", rate_hz=10, duration_s=1000, seed=5, bias_rw_acc_mps2_rts=q_a,
                   bias_rw_gyro_radps_rts=q_g, **NOISE_OFF)
    for series, q in ((sim.bias_acc_series_mps2, q_a), (sim.bias_gyro_series_radps, q_g)):
        for lag_s in (1.0, 10.0, 100.0):
            step = int(round(lag_s * 10))
            d = np.diff(series[::step], axis=0)
            n = d.size
            stat = float(np.sum(d ** 2) / (q * q * lag_s))
            assert chi2.ppf(0.0005, n) < stat < chi2.ppf(0.9995, n), (lag_s, stat, n)


def test_truth_end_and_mean_and_aliases():
    sim = simulate("S3", grade="paper", duration_s=20, seed=3, bias_rw_acc_mps2_rts=1e-4, bias_ramp_gyro_radps=2e-6,
                   bias_ramp_tau_s=10.0)
    p = sim.truth.params
    np.testing.assert_array_equal(p["bias_acc_end_mps2"], sim.bias_acc_series_mps2[-1])
    np.testing.assert_allclose(p["bias_gyro_mean_radps"], sim.bias_gyro_series_radps.mean(axis=0), rtol=1e-12)
    # the ramp: A (1 - exp(-t / tau)) at the last sample, t = 20 s (no walk on the gyro)
    np.testing.assert_allclose(np.asarray(p["bias_gyro_end_radps"]) - sim.truth.bias_gyro_radps,
                               2e-6 * (1 - math.exp(-2.0)), rtol=1e-12)
    assert p["rw_acc_mps2_rts"] == [1e-4] * 3
    # the stream (what `aligner simulate` writes) gives the same truth once its chunks are read
    st = simulate_stream("S3", grade="paper", duration_s=20, seed=3, chunk_epochs=700, bias_rw_acc_mps2_rts=1e-4,
                         bias_ramp_gyro_radps=2e-6, bias_ramp_tau_s=10.0)
    for _ in st.chunks():
        pass
    np.testing.assert_allclose(st.truth.params["bias_acc_mean_mps2"], p["bias_acc_mean_mps2"], rtol=1e-12)
    with pytest.raises(ValueError, match="bias_rw_acc_mps2_rts or rw_acc_mps2_rts"):
        simulate("S1", duration_s=1, seed=1, bias_rw_acc_mps2_rts=1e-4, rw_acc_mps2_rts=1e-4)
    with pytest.raises(ValueError, match="bias_ramp_tau_s"):
        simulate("S1", duration_s=1, seed=1, bias_ramp_acc_mps2=1e-3, bias_ramp_tau_s=0.0)


def test_constant_biases_keep_their_truth_file():
    """No wander given: none of the new keys, so the truth file is what it always was."""
    d = truth_dict(simulate("S1", duration_s=1, seed=1).truth)
    new = {"bias_acc_end_mps2", "bias_acc_mean_mps2", "bias_gyro_end_radps", "bias_gyro_mean_radps",
           "bias_history_meaning", "bias_ramp_acc_mps2", "bias_ramp_gyro_radps", "bias_ramp_tau_s"}
    assert not new & set(d)
    json.dumps(d)


def test_end_minus_mean_variance_is_q2_t_over_3():
    """history_variances with uniform weights: T/3 for the end value, 0 for the mean (the
    derivation in aligner.diagnostics.instability); and a Monte Carlo of 4000 walks agrees
    (the sample variance of end - mean over q^2 T / 3 is chi-square(4000) / 4000: its
    99.9 % band is 1 +- 0.075)."""
    t_s = 60.0
    m = 600
    mid = (np.arange(m) + 0.5) * t_s / m
    v_end, v_mean = history_variances(mid, np.ones(m))
    assert v_end == pytest.approx(t_s / 3, rel=2e-3)        # the midpoint sum's error ~ 1 / m
    assert v_mean == pytest.approx(0.0, abs=1e-3 * t_s)
    rng = np.random.default_rng(7)
    q, dt = 3.0, t_s / m
    paths = np.cumsum(rng.standard_normal((4000, m)) * q * math.sqrt(dt), axis=1)
    d = paths[:, -1] - paths.mean(axis=1)
    ratio = float(np.mean(d ** 2) / (q * q * t_s / 3))
    assert chi2.ppf(0.0005, 4000) / 4000 < ratio < chi2.ppf(0.9995, 4000) / 4000


def _blocks(rng, q, n=256, t_s=600.0, white=1.0):
    """Stretch estimates of a white-noise + random-walk bias: (t_mid, dur, y, var)."""
    dur = np.full(n, t_s / n)
    mid = (np.arange(n) + 0.5) * dur
    walk = np.cumsum(rng.standard_normal(n) * q * np.sqrt(dur))
    var = np.full(n, white ** 2 / dur[0])
    return mid, dur, walk + rng.standard_normal(n) * np.sqrt(var), var


@pytest.mark.slow
def test_no_walk_is_found_in_white_noise_beyond_the_stated_rate():
    """400 clean axes (white noise only, its sigma off by 30 %: the white part's scale is
    fitted): the fraction reported with a walk stays below FALSE_RATE_BOUND (5 %; the test
    is at about 1 %, so 400 draws exceed 5 % with probability ~1e-9)."""
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(400):
        mid, dur, y, var = _blocks(rng, 0.0)
        found += random_walk_density(mid, dur, y * 1.3, var)["q"] > 0
    assert found / 400 < FALSE_RATE_BOUND


def test_a_walk_well_above_the_detection_limit_is_found_and_measured():
    """q = N / 5 over 600 s (detectable from T > 12 N / q = 60 s): found on each of 20 axes,
    the ML estimate within a factor 2 of the truth (its relative scatter ~ 0.2)."""
    rng = np.random.default_rng(12)
    for _ in range(20):
        mid, dur, y, var = _blocks(rng, 0.2)
        fit = random_walk_density(mid, dur, y, var)
        assert 0.1 < fit["q"] < 0.4 and fit["q_bound"] >= fit["q"]


def test_block_estimates_invert_a_cumulative_mean():
    """A cumulative mean with sigma 1/sqrt(t) gives back the stretches' own means."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal(1000)
    t = np.arange(1, 1001, dtype=float)
    cum = np.cumsum(x) / t
    mid, dur, y, var = block_estimates(t, cum, 1 / np.sqrt(t), n_blocks=10)
    k = np.searchsorted(t, np.linspace(1, 1000, 11)).clip(0, 999)
    np.testing.assert_allclose(y[0], x[k[0] + 1:k[1] + 1].mean(), rtol=1e-9)
    np.testing.assert_allclose(var, 1 / np.diff(t[k]), rtol=1e-12)


def _kept_edges(t, sigma, n_blocks):
    """block_estimates's edges as its one-by-one rule picks them: an edge is kept when its
    information exceeds the last kept one's by more than 1e-9 of it."""
    info = 1.0 / np.asarray(sigma, dtype=float) ** 2
    idx = np.unique(np.clip(np.searchsorted(t, np.linspace(t[0], t[-1], n_blocks + 1)), 0, len(t) - 1))
    keep = [idx[0]]
    for i in idx[1:]:
        if info[i] > info[keep[-1]] * (1 + 1e-9):
            keep.append(i)
    return np.asarray(keep)


@pytest.mark.parametrize("stall", [False, True, "dip"])
def test_block_estimates_keep_the_edges_of_the_one_by_one_rule(stall):
    """The stretches are those of the rule applied edge by edge, whether every edge's
    information grows (taken at once) or some stall (a stretch the sigma does not shrink
    over, merged with the next; the rule then runs edge by edge), or one row, an edge, falls
    to a prior's information alone (one row reported from a wider prior, as a segment's
    first row can be: passed over by the rule, not a fall that cuts the series)."""
    rng = np.random.default_rng(8)
    t = np.arange(1, 3001, dtype=float)
    sigma = 1 / np.sqrt(t)
    if stall == "dip":
        row = int(np.searchsorted(t, np.linspace(t[0], t[-1], 65)[32]))
        sigma[row] = 1.0                              # information 1 against about 1500
    elif stall:
        sigma[1000:1400] = sigma[999]                 # no information over 400 samples
    est = rng.standard_normal(3000) * sigma
    mid, dur, y, var = block_estimates(t, est, sigma, n_blocks=64)
    k = _kept_edges(t, sigma, 64)
    assert len(k) < 65 if stall else len(k) == 65
    if stall == "dip":
        assert len(k) == 64 and row not in k
    info = 1.0 / sigma ** 2
    assert np.array_equal(mid, 0.5 * (t[k[:-1]] + t[k[1:]])) and np.array_equal(var, 1.0 / np.diff(info[k]))
    assert np.array_equal(y, np.diff(info[k] * est[k]) / np.diff(info[k]))


def test_block_estimates_put_a_restated_sigma_on_one_scale():
    """A series whose method restates its sigma mid-record (noise of sd 2 taken for 1 over
    the first 999 samples, then for 2, as the windowed method's noise rounds do): no
    stretch spans the step, the stretches on each side are their samples' own means, and
    those before it carry the variance of the scale after it, 4 / n (the factor is read from
    the information just before and after the step, 999 against 1000 / 4: it is short of 4 by
    one sample's gain, 1/1000 of it). Without the runs, every edge after the step is merged
    away (the information passes its level before the step only at sample 3996, after the
    record's end): 9 stretches are left, all before it."""
    rng = np.random.default_rng(5)
    x = 2.0 * rng.standard_normal(3000)
    t = np.arange(1, 3001, dtype=float)
    cum = np.cumsum(x) / t
    sigma = np.where(t < 1000, 1.0, 2.0) / np.sqrt(t)
    mid, dur, y, var = block_estimates(t, cum, sigma, n_blocks=30)
    assert not np.any((mid - dur / 2 < 999.5) & (mid + dur / 2 > 999.5))       # none spans the step
    assert len(y) >= 28
    for m, d, yy, v in zip(mid, dur, y, var):
        lo, hi = int(round(m - d / 2)), int(round(m + d / 2))   # samples lo+1 .. hi (t = sample number)
        np.testing.assert_allclose(yy, x[lo:hi].mean(), rtol=1e-9, atol=1e-12)   # float cancellation
        np.testing.assert_allclose(v, 4.0 / (hi - lo), rtol=1.5e-3)               # one sample's gain, above
    fit = random_walk_density(mid, dur, y, var)
    assert fit["q"] == 0.0


def test_block_estimates_keep_the_scale_across_a_restart():
    """A series of two segments, the second a filter started again from its prior (mean
    the first's estimate, information 1 against the first segment's 1500 / 4), as the
    Kalman filter's segments of a long record are: the fall is a restart, not a restated
    sigma, so the stretches before it keep their variances, 4 / n, as those after it do
    (rescaled by the information before over after the fall, they would be 375 times too
    large), and no walk shows."""
    rng = np.random.default_rng(6)
    x = 2.0 * rng.standard_normal(3000)
    t = np.arange(1, 3001, dtype=float)
    info = np.empty(3000)
    est = np.empty(3000)
    info[:1500] = 1.0 + t[:1500] / 4.0                    # prior information 1, mean 0
    est[:1500] = np.cumsum(x[:1500]) / 4.0 / info[:1500]
    n2 = t[1500:] - 1500.0
    info[1500:] = 1.0 + n2 / 4.0                          # restarted: prior 1, mean est[1499]
    est[1500:] = (est[1499] + np.cumsum(x[1500:]) / 4.0) / info[1500:]
    mid, dur, y, var = block_estimates(t, est, 1.0 / np.sqrt(info), n_blocks=30)
    assert not np.any((mid - dur / 2 < 1500.5) & (mid + dur / 2 > 1500.5))       # none spans the restart
    for m, d, yy, v in zip(mid, dur, y, var):
        lo, hi = int(round(m - d / 2)), int(round(m + d / 2))
        np.testing.assert_allclose(yy, x[lo:hi].mean(), rtol=1e-9, atol=1e-12)   # float cancellation
        np.testing.assert_allclose(v, 4.0 / (hi - lo), rtol=1e-12)               # exact: the prior cancels
    assert random_walk_density(mid, dur, y, var)["q"] == 0.0


@pytest.mark.slow
def test_windowed_noise_rounds_show_no_walk_on_constant_biases():
    """The windowed method on a consumer-grade record of constant biases: its noise rounds
    restate the sigma as the window grows (the information falls at 2, 8 and 32 s), which
    read as one series had shown a walk on three axes and a sigma 110 to 180 times the
    method's. No axis shows one, and the end value's sigma stays within the growth the
    walk the record cannot exclude gives (measured at most 5.0 times the method's on S1 to
    S4 with seeds 0 to 2; 8 leaves room for the draw)."""
    sim = simulate("S1", grade="consumer", seed=1)
    res = aligner.estimate(sim.master, sim.slave, method="windowed")
    bi = res.bias_instability
    assert bi["acc"]["q"] == [0.0] * 3 and bi["gyro"]["q"] == [0.0] * 3
    for kind, skey in (("acc", "sigma_bias_acc_mps2"), ("gyro", "sigma_bias_gyro_radps")):
        assert np.all(getattr(res, skey) <= 8.0 * np.asarray(bi[kind]["sigma_method"]))


@pytest.mark.slow
def test_clean_record_shows_no_instability_and_its_sigma_covers_the_limit():
    """The imu method on a clean 60-s record: q = 0 on every axis, the estimate is the
    series' last value, and the end value's sigma is the method's own widened by the upper
    limit q_cover only: sqrt(sigma^2 + q_cover^2 V_end) (V_end = T / 3 for the near-uniform
    weights of a constant-information record, within 10 %: the weights follow the motion)."""
    sim = simulate("S3", grade="paper", seed=4)
    res = aligner.estimate(sim.master, sim.slave, method="imu")
    bi = res.bias_instability
    assert bi["route"] == "record" and bi["acc"]["q"] == [0.0] * 3 and bi["gyro"]["q"] == [0.0] * 3
    t_s = float(res.series["t_s"][-1] - res.series["t_s"][0])
    for kind, skey in (("acc", "sigma_bias_acc_mps2"), ("gyro", "sigma_bias_gyro_radps")):
        own, qc = np.asarray(bi[kind]["sigma_method"]), np.asarray(bi[kind]["q_cover"])
        assert np.all(qc > 0) and np.all(qc <= np.asarray(bi[kind]["bound"]))
        np.testing.assert_allclose(getattr(res, skey) ** 2, own ** 2 + qc ** 2 * t_s / 3, rtol=0.1)
    back = type(res).from_json(res.to_json())
    np.testing.assert_array_equal(back.bias_mean["bias_acc_mean_mps2"], res.bias_mean["bias_acc_mean_mps2"])
    assert back.bias_instability["acc"]["unit"] == "m/s^2/sqrt(s)"


@pytest.mark.slow
def test_a_triad_shows_a_walk_that_single_axes_miss_and_no_more_false_ones():
    """q = N / 33 over 600 s, below one axis's detection limit at two standard errors (T >
    12 N / q = 400 s): over 100 triads the shared-q test finds the walk more often than a
    single axis does (three times the information on q^2; measured 100 against 78 with
    this seed), and on 200 clean triads (white
    noise, sigma off by 30 %) it is significant below FALSE_RATE_BOUND (a test at ~1 %:
    200 draws exceed 5 % with probability ~1e-4)."""
    rng = np.random.default_rng(21)
    single = triad = 0
    for _ in range(100):
        axes = [_blocks(rng, 0.03) for _ in range(3)]
        single += random_walk_density(*axes[0])["q"] > 0
        triad += triad_random_walk_density(axes)["significant"]
    assert triad > single
    assert triad >= 90          # 100 measured; binomial scatter at p ~ 0.97 is ~2 of 100
    false = 0
    for _ in range(200):
        axes = [_blocks(rng, 0.0) for _ in range(3)]
        axes = [(m, d, y * 1.3, v) for m, d, y, v in axes]
        false += triad_random_walk_density(axes)["significant"]
    assert false / 200 < FALSE_RATE_BOUND


def _cumulative_result(rng, q_frac, t_s=60.0, rate_hz=10.0, n_acc=1e-3, n_gyro=1e-5):
    """A result whose six biases are random walks of q_frac times their white-noise density
    N, seen through that white noise and estimated by the cumulative mean (sigma N /
    sqrt(t)): the series every method reports, in miniature. Returns (result, true end
    values (6,))."""
    from aligner.core import columns as C
    from aligner.results.result import build_result

    n = int(t_s * rate_hz)
    dt = 1.0 / rate_hz
    t = (np.arange(n) + 1) * dt
    dens = np.r_[[n_acc] * 3, [n_gyro] * 3]
    walk = np.cumsum(rng.standard_normal((n, 6)), axis=0) * math.sqrt(dt) * q_frac * dens
    meas = walk + rng.standard_normal((n, 6)) * dens / math.sqrt(dt)
    est = np.cumsum(meas, axis=0) / np.arange(1, n + 1)[:, None]
    sig = dens[None, :] / np.sqrt(t)[:, None]
    series = {C.TIME: t, **{c: est[:, j] for j, c in enumerate(C.SERIES_BIAS)},
              **{c: sig[:, j] for j, c in enumerate(C.SERIES_SIGMA)}}
    res = build_result("imu", bias_acc_mps2=est[-1, :3], bias_gyro_radps=est[-1, 3:], sigma_bias_acc_mps2=sig[-1, :3],
                       sigma_bias_gyro_radps=sig[-1, 3:], series=series)
    return res, walk[-1]


def _end_z(res, end):
    from aligner.estimators.wander import with_bias_history

    with_bias_history(res)
    est = np.r_[res.bias_acc_mps2, res.bias_gyro_radps]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    own = np.r_[res.bias_instability["acc"]["sigma_method"], res.bias_instability["gyro"]["sigma_method"]]
    return (est - end) / sig, sig / own


@pytest.mark.slow
def test_the_end_value_sigma_covers_a_walk_too_small_to_be_detected():
    """q = N / 20 over 60 s: the end value moves from the record's mean by q^2 T / 3, three
    times the estimate's N^2 / T, yet the walk is seldom detected (T < 12 N / q). Over 60
    results (360 axes) the end value's z has an RMS at most 1.5 and |z| at most 4 (the
    users' floor; measured RMS 0.67, largest |z| 2.1 with this seed). Without the upper limit of q in the
    sigma the RMS is ~2 (sqrt(1 + 3); 1.92 and a largest |z| of 6.0 with this seed): the mean of 360 z^2 has a relative spread of about
    sqrt(2 / 360) = 7.5 % for Gaussian z (more with the walk's heavier tails), far from
    both 1.5^2 and 2^2."""
    rng = np.random.default_rng(31)
    zs = np.concatenate([_end_z(*_cumulative_result(rng, 1.0 / 20))[0] for _ in range(60)])
    assert math.sqrt(float(np.mean(zs ** 2))) <= 1.5
    assert float(np.max(np.abs(zs))) <= 4.0


@pytest.mark.slow
def test_constant_biases_keep_their_estimate_and_their_sigma_grows_modestly():
    """Constant biases over 60 s, 60 results (360 axes): the estimate is the method's (the
    series' last value, unchanged), no walk is reported on more than FALSE_RATE_BOUND of
    the axes, the end value's sigma covers the error (RMS z below 1: the sigma includes a
    walk the record cannot exclude; measured 0.51) and grows over the method's own by a
    median factor between 1.5 and 2.4 (measured 1.88 with this seed; the growth is a property of the level
    COVER_CHI2: the limit of q^2 is of the order of its standard error, so the added
    variance is of the order of N^2 / T; a median of 360 draws moves by a few percent)."""
    from aligner.core import columns as C

    rng = np.random.default_rng(32)
    zs, growth, found = [], [], 0
    for _ in range(60):
        res, end = _cumulative_result(rng, 0.0)
        last = np.r_[[res.series[c][-1] for c in C.SERIES_BIAS]]
        z, g = _end_z(res, end)
        np.testing.assert_array_equal(np.r_[res.bias_acc_mps2, res.bias_gyro_radps], last)
        found += sum(x > 0 for x in res.bias_instability["acc"]["q"] + res.bias_instability["gyro"]["q"])
        zs.append(z)
        growth.append(g)
    zs, growth = np.concatenate(zs), np.concatenate(growth)
    assert found / 360 < FALSE_RATE_BOUND
    assert math.sqrt(float(np.mean(zs ** 2))) < 1.0
    assert 1.5 < float(np.median(growth)) < 2.4
    assert np.all(growth >= 1.0)
