"""IMU-to-IMU regression (aligner.estimators.imu_to_imu, method "imu")."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from aligner.core.data import MasterData
from aligner.core.grades import noise_densities
from aligner.estimators.estimate import estimate
from aligner.estimators.wander import method_sigmas
from aligner.sim.simulator import simulate

MU_RAD = [2e-3, -1e-3, 3e-3]
LEVER_M = [0.5, -0.3, 0.2]
TAU_S = 0.003


def _z(res, sim, mu=None, lever=None, tau=None):
    out = [(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
           (res.bias_gyro_radps - sim.truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]
    if mu is not None:
        out.append((res.misalignment_rad - mu) / res.sigma_misalignment_rad)
    if lever is not None:
        out.append((res.lever_arm_m - lever) / res.sigma_lever_arm_m)
    if tau is not None:
        out.append(np.atleast_1d((res.time_offset_s - tau) / res.sigma_time_offset_s))
    return np.concatenate(out)


@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_noise_free_all_unknowns(samples):
    """Noise-free slave with mu, lever arm and time offset on S3: the regression returns
    them to < 0.1 sigma on every observable axis (measured <= 0.04: the master
    derivatives' 4th-order differences and the dropped tau^2 L'' and mu tau cross terms).
    Pure roll leaves the lever arm along x without effect: it must be flagged."""
    sim = simulate("S3", grade="tactical", seed=4, imu_samples=samples, misalignment_rad=MU_RAD,
                   lever_arm_m=LEVER_M, time_offset_s=TAU_S, vrw_mps_rts=0.0, arw_rad_rts=0.0)
    res = estimate(sim.master, sim.slave, method="imu", grade="tactical", estimate_misalignment=True,
                   estimate_lever_arm=True, estimate_time_offset=True)
    z = _z(res, sim, MU_RAD, LEVER_M, TAU_S)
    ok = np.concatenate([res.observable[k] for k in ("bias_acc", "bias_gyro", "misalignment", "lever_arm",
                                                     "time_offset")])
    assert not res.observable["lever_arm"][0]
    assert np.all(np.abs(z[ok]) < 0.1), z
    assert np.all(np.isnan(z[~ok]))


@pytest.mark.slow
def test_biases_only_monte_carlo_efficient_and_consistent():
    """30 runs, S1 paper grade: NEES_bar * M ~ chi2(6 M) in its 99 % band, and the RMS
    error pooled over the axes within 1.2 bounds (P(chi2_180 > 259) ~ 1e-4)."""
    n = 30
    errs, sigs = [], []
    for seed in range(n):
        sim = simulate("S1", grade="paper", seed=200 + seed)
        res = estimate(sim.master, sim.slave, method="imu", grade="paper")
        errs.append(np.r_[res.bias_acc_mps2 - sim.truth.bias_acc_mps2, res.bias_gyro_radps - sim.truth.bias_gyro_radps])
        sigs.append(np.r_[method_sigmas(res)])      # the method's own, before the walk it cannot exclude
    e, s = np.array(errs), np.array(sigs)
    nees = np.mean(np.sum((e / s) ** 2, axis=1))
    assert stats.chi2.ppf(0.005, 6 * n) / n <= nees <= stats.chi2.ppf(0.995, 6 * n) / n
    pooled = math.sqrt(np.mean((e / s) ** 2))
    assert pooled <= 1.2
    # the bound itself: per-sample std / sqrt(samples) = N / sqrt(T)
    n_acc, n_gyro = noise_densities("paper", 100.0)
    t = sim.slave.t_s[-1] - sim.slave.t_s[0]
    np.testing.assert_allclose(s[0], np.r_[n_acc, n_gyro] / math.sqrt(t), rtol=0.01)  # N+1 samples vs T


@pytest.mark.slow
def test_noise_estimated_from_residuals():
    """6001 samples per axis: the std of a std estimate is 1/sqrt(2 * 6001) = 0.9 %;
    tolerance 5 %."""
    sim = simulate("S3", grade="tactical", seed=9)
    res = estimate(sim.master, sim.slave, method="imu")
    p = sim.truth.params
    np.testing.assert_allclose(res.settings["vrw_mps_rts"], p["vrw_mps_rts"], rtol=0.05)
    np.testing.assert_allclose(res.settings["arw_rad_rts"], p["arw_rad_rts"], rtol=0.05)
    assert res.extra["noise_source"].startswith("estimated")


def test_needs_the_master_imu_and_rejects_unknown_settings():
    sim = simulate("S2", grade="tactical", seed=1, duration_s=2.0)
    with pytest.raises(ValueError, match="master's IMU"):
        estimate(MasterData(nav=sim.master.nav), sim.slave, method="imu")
    with pytest.raises(ValueError, match="unknown imu setting"):
        estimate(sim.master, sim.slave, method="imu", lowpass_tau_s=1.0)


def test_series_and_json():
    sim = simulate("S3", grade="tactical", seed=2, duration_s=10.0)
    res = estimate(sim.master, sim.slave, method="imu", grade="tactical", update_interval_s=1.0)
    # 1001 samples: estimates after 100, 200, ..., 1000 samples and at the last one
    counts = np.r_[np.arange(1, 11) * 100, 1001]
    np.testing.assert_allclose(res.series["t_s"], sim.slave.t_s[counts - 1])
    s = res.series["sigma_bias_acc_x_mps2"]
    # growing window: sigma = sigma_sample / sqrt(samples) (prior information ~1e-10 of it)
    np.testing.assert_allclose(s * np.sqrt(counts), s[-1] * math.sqrt(1001), rtol=1e-6)
    d = json.loads(res.to_json())
    assert d["method"] == "imu" and d["observable"]["bias_acc"] == [True, True, True]


@pytest.mark.filterwarnings("ignore::aligner.records.plausibility.PlausibilityWarning")
@pytest.mark.parametrize("flags", [(), (True, True, True), (True, True, True, True, True), (False,) * 3 + (True,)])
def test_compiled_sample_loop_equals_the_virtual_machine(flags, monkeypatch):
    """The sample function compiled to C and run over the samples by its loop
    (aligner.runtime.casadi_jit.RowLoop) gives CasADi's virtual machine's numbers bit for
    bit (the same operations in the same order, gcc reordering none of them), residuals
    and Jacobians in the same memory layout (the sums over samples add in the same
    order), for the biases alone and with every option, at a theta away from zero; the
    whole fit (noise estimated, the series) is then the same too. The residual function
    (the noise estimates' residuals without the Jacobian) gives the sample function's
    residuals bit for bit, in the same layout, on either path."""
    from aligner.estimators import imu_to_imu as I

    act = I.imu_active_mask(*flags)
    if I._compiled_rows(tuple(bool(a) for a in act)) is None:
        pytest.skip("no C compiler: the virtual machine is the only path")
    sim = simulate("S3", grade="tactical", seed=2, duration_s=20.0, misalignment_rad=MU_RAD)
    _, d, _ = I._data(sim.master, sim.slave)
    rng = np.random.default_rng(1)
    theta = np.where(act, rng.normal(size=I.N_THETA) * 1e-3, 0.0)
    inv_sigma = 1.0 / (rng.uniform(0.5, 2.0, 6) * 1e-3)
    weight = rng.uniform(0.5, 1.0, len(d))
    r_c, j_c = I._evaluate(d, theta, inv_sigma, act, weight)
    res_c = I.residuals(d, theta, inv_sigma, act, weight)
    np.testing.assert_array_equal(res_c, r_c)
    assert res_c.strides == r_c.strides
    options = dict(zip(("estimate_misalignment", "estimate_lever_arm", "estimate_time_offset",
                        "estimate_scale_factor", "estimate_axis_misalignment"), flags))
    fit_c = estimate(sim.master, sim.slave, method="imu", **options)
    monkeypatch.setattr(I, "_compiled_rows", lambda active: None)
    r_v, j_v = I._evaluate(d, theta, inv_sigma, act, weight)
    np.testing.assert_array_equal(I.residuals(d, theta, inv_sigma, act, weight), r_v)
    np.testing.assert_array_equal(r_c, r_v)
    np.testing.assert_array_equal(j_c, j_v)
    assert j_c.strides == j_v.strides
    fit_v = estimate(sim.master, sim.slave, method="imu", **options)
    for key in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        np.testing.assert_array_equal(getattr(fit_c, key), getattr(fit_v, key))
    assert fit_c.consistency == fit_v.consistency
    for key, col in fit_c.series.items():
        np.testing.assert_array_equal(col, fit_v.series[key])


def test_first_noise_guess_is_the_white_noise_under_biases_and_slow_signals():
    """first_noise_guess on residuals a constant bias, a slowly varying misalignment term and
    white noise make: the noise std per axis (differences take the bias and the slow term
    out). 20000 samples: the MAD's relative standard error is 1.65 / sqrt(2 N) ~ 0.8 %;
    the slow term's share of a difference is 1e-2 * 2 pi / 2000 ~ 3e-5 of the noise: 4 %
    is 5 standard errors. An axis whose noise is given, or whose scatter is zero, keeps
    the guess it had."""
    from aligner.estimators.imu_to_imu import first_noise_guess

    rng = np.random.default_rng(3)
    n = 20000
    std = np.array([1e-3, 2e-3, 3e-3, 0.02, 0.03, 0.05])
    slow = np.sin(2 * np.pi * np.arange(n) / 2000.0)[:, None] * np.array([1e-2, 0, 0, 0.5, 0.2, 0])
    raw = np.array([0.01, -0.02, 0.0, 0.3, -0.4, 0.5]) + slow + rng.standard_normal((n, 6)) * std
    unit = np.full(6, 7.0)
    got = first_noise_guess(raw, unit, gyro=True, acc=True)
    assert np.allclose(got, std, rtol=0.04), got / std
    only_gyro = first_noise_guess(raw, unit, gyro=True, acc=False)
    assert np.allclose(only_gyro[:3], std[:3], rtol=0.04) and np.all(only_gyro[3:] == 7.0)
    raw[:, 5] = 0.25    # a constant column: no scatter to go by
    assert first_noise_guess(raw, unit, gyro=True, acc=True)[5] == 7.0
