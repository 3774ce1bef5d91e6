"""Windowed least squares (aligner.estimators.windowed): model choice, Cramer-Rao efficiency, NEES,
windows, the result object, T10 against the differential method.

The full Monte Carlo (200 runs per configuration, per-axis efficiency at 95 % bands) is
benchmarks/mc_windowed.py; here a smaller one (24 runs per configuration) with
thresholds from the chi-square distribution at that size (Bonferroni-corrected over the
checks made, so the family of checks fails by chance with probability < 1 %).
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import scipy.linalg
from aligner.generated.error_model import error_model_jacobians
from scipy import stats

from aligner.core import columns as C
from aligner.core.grades import noise_densities
from aligner.estimators.estimate import estimate, t10
from aligner.estimators.wander import method_sigmas
from aligner.estimators.windowed import solve as WS
from aligner.estimators.windowed.data import prepare
from aligner.estimators.windowed.method import estimate_segment
from aligner.estimators.windowed.model import N_THETA, SLICES
from aligner.estimators.windowed.solve import (
    active_mask,
    evaluate_steps,
    full_vectors,
    full_vectors_many,
    gauss_newton,
    normal_equations,
    step_residuals,
)
from aligner.evaluation.montecarlo import growing_window_monte_carlo
from aligner.records.slave_ins import slave_errors
from aligner.results.result import EstimateResult
from aligner.runtime.casadi_jit import jit_flags
from aligner.sim.simulator import simulate

MU_RAD = [2e-3, -1e-3, 3e-3]


def _noise_free(scenario, grade, **kw):
    return simulate(scenario, grade=grade, seed=3, vrw_mps_rts=0.0, arw_rad_rts=0.0, **kw)


def _truth(sim, mu=(0, 0, 0)):
    t = np.zeros(N_THETA)
    t[SLICES["b_a"]] = sim.truth.bias_acc_mps2
    t[SLICES["b_g"]] = sim.truth.bias_gyro_radps
    t[SLICES["mu"]] = mu
    return t


@pytest.mark.slow
@pytest.mark.parametrize("scenario,grade,mu", [("S1", "paper", None), ("S3", "paper", None),
                                               ("S3", "tactical", MU_RAD), ("S3", "paper", MU_RAD)])
def test_nonlinear_increment_model_reproduces_the_slave_ins(scenario, grade, mu):
    """On a noise-free slave the estimate equals the truth to a small fraction of the
    bound: the prediction (third-order step of the untruncated error equations) matches
    the slave INS's actual errors far below the noise. Tolerance 0.01 sigma: measured
    < 1e-3 sigma (RK3 truncation at 100 Hz plus the INS's own); a model error that
    mattered (0.1 sigma, e.g. the trapezoid step's 20 sigma on mu_z, or the linear
    model's 0.14 sigma below) fails it."""
    kw = {} if mu is None else dict(misalignment_rad=mu)
    sim = _noise_free(scenario, grade, **kw)
    n_acc, n_gyro = noise_densities(grade, 100.0)
    active = active_mask(estimate_misalignment=mu is not None)
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=mu is not None)
    theta, obs, _ = gauss_newton(data, active)
    val, sig, ok = full_vectors(theta, obs, active)
    assert ok[active].all()
    z = ((val - _truth(sim, mu if mu is not None else (0, 0, 0))) / sig)[active]
    assert np.max(np.abs(z)) < 0.01, z


@pytest.mark.slow
def test_linearised_error_model_is_not_accurate_enough():
    """Why the untruncated model: the first-order model x' = F x + B b (the generated F,
    B, discretised exactly per step by the matrix exponential) on the same noise-free
    S1 paper-grade data misses the second-order terms (1/2 [eps x]^2 f_n ~ 1e-6 m/s^2
    after 60 s) and biases the accelerometer estimate by more than 0.05 sigma (measured
    0.14), where the nonlinear model is within 0.01 sigma (test above)."""
    sim = _noise_free("S1", "paper")
    n_acc, n_gyro = noise_densities("paper", 100.0)
    m, _, _, eps, dv, dp = slave_errors(sim.master, sim.slave)
    nav = m.nav
    f, b = error_model_jacobians(nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.h_m, sim.master.imu.f_b_mps2)
    x = np.concatenate([eps, dv, dp], axis=1)
    dt = float(np.diff(nav.t_s)[0])
    aug = np.zeros((len(x) - 1, 15, 15))
    aug[:, :9, :9] = 0.5 * (f[:-1] + f[1:]) * dt
    aug[:, :9, 9:] = 0.5 * (b[:-1] + b[1:]) * dt
    e = scipy.linalg.expm(aug)  # batched over the steps
    r = x[1:] - np.einsum("nij,nj->ni", e[:, :9, :9], x[:-1])
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro)
    rw = np.einsum("nij,nj->ni", data.wsqrt, r[:, :6])
    jw = np.einsum("nij,njk->nik", data.wsqrt, e[:, :6, 9:])
    h = np.einsum("nia,nib->ab", jw, jw)
    est = np.linalg.solve(h, np.einsum("nia,ni->a", jw, rw))
    sig = np.sqrt(np.diag(np.linalg.inv(h)))
    z = (est - np.r_[sim.truth.bias_gyro_radps, sim.truth.bias_acc_mps2]) / sig
    assert np.max(np.abs(z[3:])) > 0.05, z


@pytest.mark.slow
def test_sigma_is_the_white_noise_bound_without_nuisance_unknowns():
    """With only the six biases unknown the bound on each is N / sqrt(T) (docs/formulation.md
    section 5): the increments measure C b dt + C n dt directly. Tolerance 1e-3
    relative: the eps-dependence of the noise Jacobian (|eps| < 1e-3 rad) and the
    rotation of the coupling terms."""
    sim = simulate("S3", grade="tactical", seed=1)
    res = estimate(sim.master, sim.slave, method="windowed", grade="tactical", window="batch")
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    t = sim.slave.t_s[-1] - sim.slave.t_s[0]
    s_acc, s_gyro = method_sigmas(res)     # the method's own (the end value's adds the walk the record cannot exclude)
    np.testing.assert_allclose(s_acc, n_acc / math.sqrt(t), rtol=1e-3)
    np.testing.assert_allclose(s_gyro, n_gyro / math.sqrt(t), rtol=1e-3)


# --- Monte Carlo ----------------------------------------------------------------------
#: two of the benchmark's four configurations (benchmarks/mc_windowed.py runs every one
#: with 200 runs): the level flight at paper grade, the wing rock at tactical grade
CONFIGS = [("S1", "paper"), ("S3", "tactical")]
N_RUNS = 24
TIMES = (1.0, 3.0, 10.0, 60.0)
#: the family of checks below fails by chance with probability < 1 %: Bonferroni over
#: the configurations x times x (axes + pooled + NEES)
N_CHECKS = len(CONFIGS) * len(TIMES) * (6 + 1 + 1)
ALPHA = 0.01 / N_CHECKS


@pytest.fixture(scope="module")
def monte_carlo():
    return {cfg: growing_window_monte_carlo(cfg[0], cfg[1], seeds=range(1000, 1000 + N_RUNS), times_s=TIMES) for cfg in CONFIGS}


@pytest.mark.slow
@pytest.mark.parametrize("cfg", CONFIGS)
def test_efficiency_against_the_cramer_rao_bound(monte_carlo, cfg):
    """RMS error over the runs / the bound, per axis and time. Efficient and consistent,
    M (ratio)^2 is chi-square with M degrees of freedom per axis and 6 M pooled over the
    axes. Pooled (144 dof), the claim "within 1.2x" is testable at this size: P(ratio >
    1.2) = P(chi2_144 > 207) ~ 4e-4. Per axis (24 dof) 1.2x is not (P ~ 0.1), so the
    per-axis check is the Bonferroni-corrected chi-square quantile, and the per-axis
    1.2x claim is shown with 200 runs in benchmarks/mc_windowed.py."""
    mc = monte_carlo[cfg]
    crb = mc["sigma"].mean(axis=0)  # the bound varies with the run only through eps (< 1e-3)
    ratio = np.sqrt(np.mean(mc["err"] ** 2, axis=0)) / crb
    pooled = np.sqrt(np.mean((mc["err"] / crb) ** 2, axis=(0, 2)))
    per_axis_limit = math.sqrt(stats.chi2.ppf(1 - ALPHA, N_RUNS) / N_RUNS)
    pooled_limit = 1.2
    assert stats.chi2.sf(pooled_limit ** 2 * 6 * N_RUNS, 6 * N_RUNS) < 1e-3
    assert np.all(pooled <= pooled_limit), (cfg, pooled)
    assert np.all(ratio <= per_axis_limit), (cfg, ratio)
    # and not absurdly small (a bound that is too loose would pass the upper check)
    assert np.all(pooled >= math.sqrt(stats.chi2.ppf(ALPHA, 6 * N_RUNS) / (6 * N_RUNS))), (cfg, pooled)


@pytest.mark.slow
@pytest.mark.parametrize("cfg", CONFIGS)
def test_nees_in_its_band(monte_carlo, cfg):
    """Average NEES over the runs: M * NEES_bar ~ chi2(6 M) when the reported covariance
    is the actual one. Band: the chi-square quantiles at ALPHA/2 each side (95 % bands
    per check are in the benchmark)."""
    mc = monte_carlo[cfg]
    nees = np.mean(np.sum((mc["err"] / mc["sigma"]) ** 2, axis=2), axis=0)
    lo = stats.chi2.ppf(ALPHA / 2, 6 * N_RUNS) / N_RUNS
    hi = stats.chi2.ppf(1 - ALPHA / 2, 6 * N_RUNS) / N_RUNS
    assert np.all((nees >= lo) & (nees <= hi)), (cfg, nees, lo, hi)


# --- windows ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def s3_tactical():
    sim = simulate("S3", grade="tactical", seed=7)
    return sim


@pytest.mark.slow
def test_growing_window_ends_at_the_batch_solution(s3_tactical):
    sim = s3_tactical
    g = estimate(sim.master, sim.slave, method="windowed", grade="tactical", window="growing",
                 update_interval_s=0.5)
    b = estimate(sim.master, sim.slave, method="windowed", grade="tactical", window="batch")
    # both are converged Gauss-Newton solutions of the same cost (stopping rule 1e-3 sigma)
    np.testing.assert_allclose(g.bias_acc_mps2, b.bias_acc_mps2, atol=3e-3 * b.sigma_bias_acc_mps2.max())
    np.testing.assert_allclose(g.bias_gyro_radps, b.bias_gyro_radps, atol=3e-3 * b.sigma_bias_gyro_radps.max())
    t = g.series[C.TIME]
    assert len(t) == 120 and t[-1] == pytest.approx(60.0)
    # the series' sigma shrinks like 1/sqrt(T) (nuisance-free bound)
    s = g.series["sigma_bias_acc_x_mps2"]
    np.testing.assert_allclose(s * np.sqrt(t - sim.slave.t_s[0]), s[-1] * math.sqrt(60.0), rtol=2e-3)


@pytest.mark.parametrize("misalignment", [False, True])
def test_growing_window_sums_over_the_active_unknowns_only(misalignment, monkeypatch):
    """GrowingWindow.update_many keeps its per-step products and running sums over the
    active unknowns (p x p) and lays them into N_THETA only at its solves: the same
    numbers, bit for bit, as sums over the zero-padded N_THETA x N_THETA products
    (each entry's products and sums are the same operations in the same order), for
    every estimate and sigma of the series, relinearisations included."""
    from aligner.estimators.windowed import windows as W

    sim = simulate("S3", grade="tactical", seed=9, duration_s=12.0, misalignment_rad=MU_RAD)
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    active = active_mask(estimate_misalignment=misalignment)
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=misalignment)
    ends = W.update_ends(data.t_s, 0.1, 10)

    def series():
        est = W.GrowingWindow(data, active)
        fits = est.update_many(ends, 100)
        return full_vectors_many(fits, active), est.relinearisations

    (val, sig, ok), relin = series()
    assert relin >= 1                                    # the relinearisation path is exercised too
    # the padded reference: the Jacobian with its zero columns, the products N_THETA wide
    monkeypatch.setattr(W, "evaluate_active_steps", evaluate_steps)
    monkeypatch.setattr(W, "padded_matrices", lambda x, active: x)
    monkeypatch.setattr(W, "padded_vectors", lambda x, active: x)
    (val_ref, sig_ref, ok_ref), relin_ref = series()
    assert relin_ref == relin
    np.testing.assert_array_equal(val, val_ref)
    np.testing.assert_array_equal(sig, sig_ref)
    np.testing.assert_array_equal(ok, ok_ref)


def test_growing_window_deferred_solves_do_not_depend_on_their_batching(monkeypatch):
    """update_many gathers the solves at a block's epochs but its last and makes them
    SOLVE_BATCH at a time (aligner.diagnostics.fisher.analyse_many on the stack): the
    series is the same bit for bit whether they are made one block's at a time (as
    before they were gathered), several blocks' at a time, or all at once."""
    from aligner.estimators.windowed import windows as W

    sim = simulate("S3", grade="tactical", seed=9, duration_s=12.0)
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    active = active_mask()
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro)
    ends = W.update_ends(data.t_s, 0.1, 10)

    def series(batch):
        monkeypatch.setattr(W, "SOLVE_BATCH", batch)
        return full_vectors_many(W.GrowingWindow(data, active).update_many(ends, 100), active)

    ref = series(10**9)                                   # all at once
    for batch in (1, 50):                                 # after every block, after several
        for got, want in zip(series(batch), ref):
            np.testing.assert_array_equal(got, want)


@pytest.mark.slow
def test_sliding_window_uses_only_its_window(s3_tactical):
    sim = s3_tactical
    res = estimate(sim.master, sim.slave, method="windowed", grade="tactical", window="sliding", window_s=10.0,
                   update_interval_s=1.0)
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    # window of 10 s (chunk-aligned): the bound is that of 10 s of data
    np.testing.assert_allclose(res.sigma_bias_acc_mps2, n_acc / math.sqrt(10.0), rtol=2e-3)
    z = np.r_[(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
              (res.bias_gyro_radps - sim.truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]
    # six standard normals: |z| < 4.5 fails by chance with p ~ 4e-5
    assert np.all(np.abs(z) < 4.5), z


@pytest.mark.slow
def test_sliding_window_tracks_a_bias_that_changes():
    """A random-walk bias: the sliding window's estimate at the end is of the recent
    bias, the growing window's of the record's mean."""
    sim = simulate("S3", grade="tactical", seed=11, rw_acc_mps2_rts=2e-4)
    sl = estimate(sim.master, sim.slave, method="windowed", grade="tactical", window="sliding", window_s=5.0)
    gr = estimate(sim.master, sim.slave, method="windowed", grade="tactical", window="growing")
    last = sim.bias_acc_series_mps2[-500:].mean(axis=0)
    assert np.linalg.norm(sl.bias_acc_mps2 - last) < np.linalg.norm(gr.bias_acc_mps2 - last)


# --- the result --------------------------------------------------------------------------
@pytest.mark.slow
def test_result_json_with_unobservable_axes_is_null():
    """S1 with mu estimated: the accelerometer biases perpendicular to f are confused with
    mu; the result says so (flags False, NaN -> null), and keeps the JSON contract."""
    sim = simulate("S1", grade="paper", seed=5, duration_s=10.0)
    res = estimate(sim.master, sim.slave, method="windowed", grade="paper", estimate_misalignment=True)
    d = json.loads(res.to_json())
    assert d["observable"]["bias_acc"] == [False, False, False]
    assert d["bias_acc_mps2"] == [None, None, None]
    assert "misalignment" in d["observable"] and "misalignment_rad" in d
    assert any("b_a_y" in c and "mu_x" in c for c in d["extra"]["unobservable_combinations"])
    back = EstimateResult.from_json(res.to_json())
    assert back.observable == res.observable


@pytest.mark.slow
def test_noise_is_estimated_from_the_record_when_not_given():
    """Without a grade or densities the noise comes from the record's step residuals.
    300 blocks: the relative std of a density estimate is ~ 1/sqrt(2 * 300) = 4 %;
    tolerance 15 % (3.7 sigma)."""
    sim = simulate("S3", grade="tactical", seed=2)
    res = estimate(sim.master, sim.slave, method="windowed", window="batch")
    p = sim.truth.params
    np.testing.assert_allclose(res.settings["vrw_mps_rts"], p["vrw_mps_rts"], rtol=0.15)
    np.testing.assert_allclose(res.settings["arw_rad_rts"], p["arw_rad_rts"], rtol=0.15)


@pytest.mark.slow
def test_t10_on_the_paper_experiment_is_at_most_0_2_s():
    """S1, paper grade, 8 headings (the paper's experiment): T10 of the windowed method
    (its series every 0.05 s: T10 is resolved to that) and of the differential method's
    expanding mean is at most 0.2 s on all six axes. The 10 % band is 4.5 sigma at 0.2 s
    on the tightest axis (tests/test_differential.py derives the chance of a later
    crossing: 8e-4 over 48 axes)."""
    worst = {}
    for i, hd in enumerate(range(0, 360, 45)):
        sim = simulate("S1", heading_deg=hd, grade="paper", seed=100 + i)
        truth = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
        for method, kw in (("windowed", dict(grade="paper", update_interval_s=0.05)), ("differential", {})):
            res = estimate(sim.master, sim.slave, method=method, **kw)
            est = np.column_stack([res.series[c] for c in C.SERIES_BIAS])
            worst[method] = max(worst.get(method, 0.0), float(np.max(t10(res.series[C.TIME], est, truth, 0.1))))
    assert max(worst.values()) <= 0.2, worst


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_cli_estimate_windowed_writes_json_series_and_figures(tmp_path, capsys):
    """`aligner estimate --method windowed` with the optional-unknown flag: the result
    JSON (with mu), the series CSV and the figures, band plot and mu series included."""
    from aligner.cli import main as cli
    from aligner.io.csv_files import load_series
    from aligner.io.csv_writers import write_imu_csv, write_master_csv

    sim = simulate("S3", grade="tactical", seed=6, duration_s=8.0, misalignment_rad=MU_RAD)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    (tmp_path / "truth.json").write_text(json.dumps({"bias_acc_mps2": sim.truth.bias_acc_mps2.tolist(),
                                                     "bias_gyro_radps": sim.truth.bias_gyro_radps.tolist()}))
    rc = cli.main(["estimate", "--master", str(tmp_path / "m.csv"), "--slave", str(tmp_path / "s.csv"),
                   "--method", "windowed", "--set", "grade=tactical", "--estimate-misalignment",
                   "--truth", str(tmp_path / "truth.json"), "--out", str(tmp_path / "r.json"),
                   "--series", str(tmp_path / "series.csv"), "--plot", str(tmp_path / "figs")])
    assert rc == 0
    d = json.loads((tmp_path / "r.json").read_text())
    assert d["method"] == "windowed" and len(d["misalignment_rad"]) == 3 and all(d["observable"]["misalignment"])
    series = load_series(tmp_path / "series.csv")
    assert set(C.SERIES + C.SERIES_SIGMA) <= set(series)
    names = {p.name for p in (tmp_path / "figs").iterdir()}
    assert {"bias_acc.png", "bias_gyro.png", "imu.png", "misalignment.png", "velocity_error.png",
            "bias_error_band.png", "optional_unknowns.png"} <= names


# --- real records: jitter, bridged drop-outs, one segment ---------------------------------
FINE_HZ, SUB = 1000.0, 10     # records picked from a 1 kHz simulation: 100 Hz, +-1 ms (10 %) jitter


def _picked(fine, jitter: bool, seed: int = 0):
    """A 100-Hz mean-prev slave picked from a 1-kHz mean-prev simulation: epoch k at fine
    index 10 k + j_k, j_k in {-1, 0, 1} (+-10 % of the step) when jittered, each sample
    the mean of the fine samples over its own interval -- exactly what an IMU whose
    clock jitters delivers (the noise of a mean over T is N / sqrt(T), the biases stay)."""
    from aligner.core.data import ImuData

    n_fine = len(fine.slave.t_s)
    idx = np.arange(SUB, n_fine, SUB)
    if jitter:
        idx = idx + np.random.default_rng(seed).integers(-1, 2, size=len(idx)) * (SUB // 10)
        idx[0], idx[-1] = SUB, (n_fine - 1) // SUB * SUB
    lo = np.concatenate([[idx[0] - SUB], idx[:-1]])

    def means(x):
        c = np.concatenate([np.zeros((1, 3)), np.cumsum(x, axis=0)])
        return (c[idx + 1] - c[lo + 1]) / (idx - lo)[:, None]

    return ImuData(t_s=fine.slave.t_s[idx], f_b_mps2=means(fine.slave.f_b_mps2),
                   w_ib_b_radps=means(fine.slave.w_ib_b_radps), samples="mean-prev")


@pytest.fixture(scope="module")
def fine_noisy():
    return simulate("S3", grade="tactical", seed=21, duration_s=20.0, rate_hz=FINE_HZ, imu_samples="mean-prev")


@pytest.mark.slow
def test_jittered_noise_free_record_is_fitted_to_the_truth():
    """+-10 % jitter, noise-free slave, mu estimated: every step uses its own dt (the
    increments, the whitening, the conversions and the master's derivatives on the real
    grid), so the estimate is the truth to a small fraction of the bound, as on a
    uniform record (test above). Tolerance 0.01 sigma: measured < 1e-4 sigma; a step
    taken as the median one instead of its own is off by hundreds of sigma."""
    mu = [2e-3, -1e-3, 3e-3]
    fine = simulate("S3", grade="tactical", seed=4, duration_s=20.0, rate_hz=FINE_HZ, imu_samples="mean-prev",
                    vrw_mps_rts=0.0, arw_rad_rts=0.0, misalignment_rad=mu)
    slave = _picked(fine, jitter=True)
    dt = np.diff(slave.t_s)
    assert dt.min() < 0.0095 and dt.max() > 0.0105            # the jitter is there
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    active = active_mask(estimate_misalignment=True)
    data = prepare(fine.master, slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=True)
    np.testing.assert_array_equal(data.dt_s, dt)
    theta, obs, _ = gauss_newton(data, active)
    val, sig, ok = full_vectors(theta, obs, active)
    assert ok[active].all()
    z = ((val - _truth(fine, mu)) / sig)[active]
    assert np.max(np.abs(z)) < 0.01, z


@pytest.mark.slow
def test_jittered_record_estimate_and_sigma(fine_noisy):
    """The same noisy 1-kHz record picked with and without +-10 % jitter over the same
    span: the bound of the biases alone is N / sqrt(T) either way (each step's
    information is dt_k / N^2, whatever the steps), so the sigmas agree to 2e-3 (the
    eps-dependence of the bound, < 1e-3 each: test_sigma_is_the_white_noise_bound...);
    the jittered estimate is within 3 sigma of the truth on all six axes (one draw, fixed
    seed; a wrong dt would put it off by far more). The noise estimated from the jittered
    record (block sums over their real durations) is the simulated one: 100 blocks of 20
    steps, a MAD (efficiency 0.37) has a relative std of 1 / sqrt(2 0.37 100) = 12 % per
    axis, 6.7 % for the mean of three axes; tolerance 20 % on that mean (3 sigma)."""
    clean, jit = _picked(fine_noisy, False), _picked(fine_noisy, True)
    assert clean.t_s[0] == jit.t_s[0] and clean.t_s[-1] == jit.t_s[-1]
    kw = dict(method="windowed", grade="tactical", window="batch")
    rc, rj = estimate(fine_noisy.master, clean, **kw), estimate(fine_noisy.master, jit, **kw)
    np.testing.assert_allclose(rj.sigma_bias_acc_mps2, rc.sigma_bias_acc_mps2, rtol=2e-3)
    np.testing.assert_allclose(rj.sigma_bias_gyro_radps, rc.sigma_bias_gyro_radps, rtol=2e-3)
    z = np.r_[(rj.bias_acc_mps2 - fine_noisy.truth.bias_acc_mps2) / rj.sigma_bias_acc_mps2,
              (rj.bias_gyro_radps - fine_noisy.truth.bias_gyro_radps) / rj.sigma_bias_gyro_radps]
    assert np.all(np.abs(z) < 3.0), z
    # the growing window on the jittered epochs: a row at the first epoch at or after each
    # 0.5 s, and it ends at the batch solution (both converged: 3e-3 sigma, as above)
    g = estimate(fine_noisy.master, jit, method="windowed", grade="tactical", update_interval_s=0.5)
    t = g.series[C.TIME]
    assert len(t) == 40 and t[-1] == jit.t_s[-1]
    k = np.searchsorted(jit.t_s, t[:-1])
    assert np.all(jit.t_s[k - 1] < jit.t_s[0] + 0.5 * np.arange(1, 40) - 1e-9)
    assert np.all(t[:-1] >= jit.t_s[0] + 0.5 * np.arange(1, 40) - 1e-9)
    np.testing.assert_allclose(g.bias_acc_mps2, rj.bias_acc_mps2, atol=3e-3 * rj.sigma_bias_acc_mps2.max())
    np.testing.assert_allclose(g.bias_gyro_radps, rj.bias_gyro_radps, atol=3e-3 * rj.sigma_bias_gyro_radps.max())
    est = estimate(fine_noisy.master, jit, method="windowed", window="batch")
    p = fine_noisy.truth.params
    assert np.mean(est.settings["vrw_mps_rts"]) / p["vrw_mps_rts"] == pytest.approx(1.0, abs=0.2)
    assert np.mean(est.settings["arw_rad_rts"]) / p["arw_rad_rts"] == pytest.approx(1.0, abs=0.2)


@pytest.mark.slow
def test_bridged_dropouts_weigh_less(fine_noisy):
    """Twenty single drop-outs bridged as aligner.records.gaps does for mean-prev samples (the
    missing interval mean interpolated from its neighbours, flagged in ImuData.bridged):
    the step that integrates a bridged sample has its noise variance times the bridged
    factor, its whitening divided by its root (exactly), and the biases' bound grows to
    N / sqrt(sum dt_k / v_k) (ratio to the clean one to 1e-4 of its value: the clean and
    bridged records share the eps-dependence); the estimate stays within 3 sigma."""
    clean = _picked(fine_noisy, False)
    j = np.arange(50, len(clean.t_s) - 50, 100)[:20]
    f, w = clean.f_b_mps2.copy(), clean.w_ib_b_radps.copy()
    f[j] = 0.5 * (f[j - 1] + f[j + 1])
    w[j] = 0.5 * (w[j - 1] + w[j + 1])
    flags = np.zeros(len(clean.t_s), bool)
    flags[j] = True
    bridged = dataclasses.replace(clean, f_b_mps2=f, w_ib_b_radps=w, bridged=flags)
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    dc = prepare(fine_noisy.master, clean, n_acc=n_acc, n_gyro=n_gyro)
    db = prepare(fine_noisy.master, bridged, n_acc=n_acc, n_gyro=n_gyro)
    from aligner.records.gaps import BRIDGED_VARIANCE_FACTOR as factor
    assert factor > 1
    steps = j - 1                                    # mean-prev sample j covers step j-1 -> j
    expect = np.ones(len(dc.dt_s))
    expect[steps] = factor
    np.testing.assert_array_equal(db.step_variance, expect)
    np.testing.assert_allclose(db.wsqrt[steps], dc.wsqrt[steps] / math.sqrt(factor), rtol=1e-12)
    others = np.setdiff1d(np.arange(len(dc.dt_s)), steps)
    np.testing.assert_array_equal(db.wsqrt[others], dc.wsqrt[others])
    kw = dict(method="windowed", grade="tactical", window="batch")
    rc, rb = estimate(fine_noisy.master, clean, **kw), estimate(fine_noisy.master, bridged, **kw)
    ratio = math.sqrt(dc.dt_s.sum() / np.sum(dc.dt_s / expect))
    assert ratio - 1 > 5e-4                           # the effect is well above the tolerance
    np.testing.assert_allclose(rb.sigma_bias_acc_mps2 / rc.sigma_bias_acc_mps2, ratio, rtol=1e-4)
    np.testing.assert_allclose(rb.sigma_bias_gyro_radps / rc.sigma_bias_gyro_radps, ratio, rtol=1e-4)
    z = np.r_[(rb.bias_acc_mps2 - fine_noisy.truth.bias_acc_mps2) / rb.sigma_bias_acc_mps2,
              (rb.bias_gyro_radps - fine_noisy.truth.bias_gyro_radps) / rb.sigma_bias_gyro_radps]
    assert np.all(np.abs(z) < 3.0), z


def _segment(master, slave, **kw):
    from aligner.core.settings import WindowedSettings

    return estimate_segment(master, slave, WindowedSettings.from_kwargs(**kw), None)


@pytest.mark.slow
@pytest.mark.parametrize("scenario,observable", [("S3", True), ("S1", False)])
def test_segment_information_is_the_inverse_of_the_reported_covariance(scenario, observable):
    """estimate_segment on one segment: x, observable and the result are the method's own
    (bit for bit: estimate() on a one-segment record is this result), and the information
    inverts to the result's sigma. All observable (S3, mu estimated): the Gauss-Newton
    normal matrix, whose inverse differs from the reported covariance only by the weak
    a-priori range aligner.diagnostics.fisher adds (1e-10 relative) -- rtol 1e-6. S1 with mu:
    b_a_y, b_a_z, mu_x.. unobservable, zero rows and columns there, the rest inverting to
    the reported sigma to rounding (rtol 1e-9). Combining the one segment
    (aligner.estimators.segments.combine) gives the same sigma."""
    from aligner.estimators.segments import combine

    sim = simulate(scenario, grade="paper", seed=5, duration_s=10.0, misalignment_rad=MU_RAD)
    part = _segment(sim.master, sim.slave, grade="paper", estimate_misalignment=True, window="batch")
    res = estimate(sim.master, sim.slave, method="windowed", grade="paper", estimate_misalignment=True,
                   window="batch")
    assert part.unknowns == ("bias_acc", "bias_gyro", "misalignment")
    # the whole record's result is the segment's plus the record's keys (segments, gaps)
    from aligner.core import columns as C

    record_keys = C.RESULT_RECORD_KEYS
    whole = {k: v for k, v in res.to_dict().items() if k not in record_keys}
    seg = {k: v for k, v in part.result.to_dict().items() if k not in record_keys}
    assert json.dumps(whole, sort_keys=True) == json.dumps(seg, sort_keys=True)
    sigma = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps, res.sigma_misalignment_rad]
    value = np.r_[res.bias_acc_mps2, res.bias_gyro_radps, res.misalignment_rad]
    np.testing.assert_array_equal(part.observable, np.isfinite(sigma))
    assert part.observable.all() == observable
    np.testing.assert_array_equal(part.x, value)
    k = np.flatnonzero(part.observable)
    info = part.information
    assert np.all(info[~part.observable] == 0) and np.all(info[:, ~part.observable] == 0)
    np.testing.assert_allclose(np.sqrt(np.diag(np.linalg.inv(info[np.ix_(k, k)]))), sigma[k],
                               rtol=1e-6 if observable else 1e-9)
    np.testing.assert_allclose(combine([part]).sigma[k], sigma[k], rtol=1e-6)


def test_segment_prior_and_series_step():
    """A prior (the segments before) moves the slave INS's linearisation point only: the
    estimate with the truth's biases as prior equals the one without to Gauss-Newton's
    stopping rule (1e-3 sigma steps: 0.01 sigma), the sigma to the eps-dependence of the
    bound (1e-3). series_step_s (the record's) thins the growing window's series to one
    row per series step, the final estimate unchanged (the same final full pass; 0.01 sigma)."""
    from aligner.estimators.segments import Combined

    sim = simulate("S3", grade="tactical", seed=8, duration_s=10.0)
    base = _segment(sim.master, sim.slave, grade="tactical", update_interval_s=0.1)
    x = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
    prior = Combined(unknowns=("bias_acc", "bias_gyro"), x=x, covariance=np.diag(np.full(6, 1e-12)),
                     observable=np.ones(6, bool), information=np.eye(6))
    from aligner.core.settings import WindowedSettings

    with_prior = estimate_segment(sim.master, sim.slave, WindowedSettings.from_kwargs(grade="tactical"), prior)
    sig = np.sqrt(np.diag(np.linalg.inv(base.information)))
    assert np.all(np.abs(with_prior.x - base.x) < 0.01 * sig), (with_prior.x - base.x) / sig
    np.testing.assert_allclose(np.diag(with_prior.information), np.diag(base.information), rtol=1e-3)
    assert with_prior.result.extra["prior_correction"]["acc_mps2"] == pytest.approx(list(x[:3]))
    thin = _segment(sim.master, sim.slave, grade="tactical", update_interval_s=0.1, series_step_s=1.0)
    assert len(base.result.series[C.TIME]) == 100 and len(thin.result.series[C.TIME]) == 10
    np.testing.assert_allclose(thin.result.series[C.TIME], base.result.series[C.TIME][9::10])
    assert np.all(np.abs(thin.x - base.x) < 0.01 * sig)


def test_jit_without_the_compiler_of_cc_falls_back_and_writes_nothing(tmp_path, monkeypatch):
    """The windowed JIT takes its compiler from $CC (aligner.core.cbuild.compiler) and its
    folder from $ALIGNER_CACHE_DIR (cbuild.cache_dir): a $CC that does not exist means
    CasADi's virtual machine, and nothing written to the cache."""
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    act = tuple(bool(a) for a in active_mask())
    fns, loops = WS._compiled.__wrapped__(act)   # past the lru cache: this environment
    assert loops is None and [f.name() for f in fns] == ["windowed_step", "windowed_normal", "windowed_residual"]
    assert not (tmp_path / "cache").exists()


@pytest.mark.slow
def test_jit_builds_with_cc_into_the_cache_dir(tmp_path, monkeypatch):
    """A long test: it compiles the windowed step (CasADi's generated C, several seconds).
    The library is built by $CC (a wrapper that logs its call, then runs gcc) into
    $ALIGNER_CACHE_DIR/casadi-VERSION, and loaded from there the second time."""
    import shutil

    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    log = tmp_path / "cc.log"
    cc = tmp_path / "cc"
    cc.write_text(f'#!/bin/sh\necho "$@" >> {log}\nexec {gcc} "$@"\n')
    cc.chmod(0o755)
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    act = tuple(bool(a) for a in active_mask())
    _, loops = WS._compiled.__wrapped__(act)
    assert loops is not None and len(log.read_text().splitlines()) == 1
    libs = list((tmp_path / "cache").glob("casadi-*/windowed_step_*.so"))
    assert len(libs) == 1
    WS._compiled.__wrapped__(act)
    assert len(log.read_text().splitlines()) == 1   # the cached library, not a second build


def test_compiled_loops_equal_the_casadi_map():
    """The C loops over the steps (reading the numpy arrays in place) give the CasADi
    map's numbers: the same compiled step on the same inputs, bit for bit, the normal
    equations summed in the same order; the residual-only function is compiled on its own
    (its operations ordered differently): to rounding, 1e-12 relative."""
    sim = simulate("S3", grade="tactical", seed=9, duration_s=3.0)
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=True)
    act = tuple(bool(a) for a in active_mask(estimate_misalignment=True))   # compiled for the tests above
    if WS._compiled_loops(act) is None:
        pytest.skip("no C compiler: the CasADi map is the only path")
    theta = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps, 1e-3, -2e-3, 3e-3, 0.1, 0.2, -0.3, 1e-3,
                  np.zeros(N_THETA - 13)]   # the axis matrices: not active here
    k0, k1 = 7, 250
    n, p = k1 - k0, sum(act)
    r_map, j_map = WS._mapped(n, act)(theta, *data.casadi_inputs(k0, k1))
    r, j = evaluate_steps(data, theta, k0, k1, np.array(act))
    np.testing.assert_array_equal(r, np.asarray(r_map).T)
    idx = np.flatnonzero(act)
    np.testing.assert_array_equal(j[:, :, idx], np.asarray(j_map).reshape(6, n, p).transpose(1, 0, 2))
    hh, gg, rr = WS._mapped_normal(n, act)(theta, *data.casadi_inputs(k0, k1))
    h, g, rtr = normal_equations(data, theta, k0, k1, np.array(act))
    np.testing.assert_array_equal(h[np.ix_(idx, idx)], np.asarray(hh))
    np.testing.assert_array_equal(g[idx], np.asarray(gg).ravel())
    assert rtr == float(rr)
    np.testing.assert_allclose(step_residuals(data, theta, k0, k1, np.array(act)), r, rtol=1e-12, atol=1e-12)


def _clear_jit_caches():
    """Forget the compiled functions this process loaded (aligner.estimators.windowed.solve's
    lru caches), so that the next fit loads the build of the current $ALIGNER_JIT_OPT."""
    for obj in vars(WS).values():
        if hasattr(obj, "cache_clear"):
            obj.cache_clear()


@pytest.mark.slow
def test_every_jit_optimisation_level_gives_the_same_numbers(monkeypatch):
    """A long test: it builds the windowed step at -O1 (30-50 s on a loaded machine). The
    test session builds the JIT at -O0 (tests/conftest.py: a fifth of the build time),
    users get -O1 (aligner.runtime.casadi_jit.JIT_OPT_DEFAULT): the same Gauss-Newton fit
    (S3 wing rock, mu estimated) through either build is the same bit for bit, since gcc
    reorders no floating-point operation at any of these levels. An unknown level is
    refused naming the variable."""
    sim = simulate("S3", grade="tactical", seed=2, duration_s=5.0, misalignment_rad=[2e-3, -1e-3, 3e-3])
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    active = active_mask(estimate_misalignment=True)
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=True)
    fits = {}
    try:
        for opt in ("-O0", "-O1"):
            monkeypatch.setenv("ALIGNER_JIT_OPT", opt)
            _clear_jit_caches()
            assert WS._compiled_loops(tuple(bool(a) for a in active)) is not None   # compiled, not the VM
            fits[opt] = gauss_newton(data, active)
        (t0, o0, _), (t1, o1, _) = fits["-O0"], fits["-O1"]
        np.testing.assert_array_equal(t0, t1)
        np.testing.assert_array_equal(o0.fisher, o1.fisher)
        np.testing.assert_array_equal(o0.sigma, o1.sigma)
        monkeypatch.setenv("ALIGNER_JIT_OPT", "-Ofast")
        with pytest.raises(ValueError, match="ALIGNER_JIT_OPT"):
            jit_flags()
    finally:
        monkeypatch.undo()
        _clear_jit_caches()


def test_a_record_too_short_for_the_within_block_check_still_gets_one():
    """1.2 s at 100 Hz: six 20-step blocks, each too short for the within-block variance
    the fit's statistic compares with; the check falls back to the block sums against the
    estimated densities with F's band (dof_noise given), not a statistic of nan."""
    import warnings

    import aligner

    s = aligner.simulate("S3", grade="industrial", seed=3, duration_s=1.2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = aligner.estimate(s.master, s.slave, method="windowed").consistency
    assert np.isfinite(c["statistic"]) and c["dof"] > 0 and c.get("dof_noise", 0) > 0
