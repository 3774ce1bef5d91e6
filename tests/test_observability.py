"""Observability (aligner.evaluation.observability) and `aligner observability`.

The Monte Carlo here (S3 with mu, 16 runs) uses chi-square limits at that size; the claim
"within 1.5x the bound" per axis is checked pooled over each unknown's axes (48 dof:
P(ratio > 1.5) = P(chi2_48 > 108) ~ 1e-6) and per axis at a Bonferroni-corrected
chi-square quantile (16 dof alone cannot show 1.5x: P(chi2_16 > 36) ~ 3e-3 per axis).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from aligner.cli import main as cli
from aligner.core.grades import noise_densities
from aligner.estimators.windowed.data import prepare
from aligner.estimators.windowed.solve import active_mask
from aligner.evaluation.montecarlo import growing_window_monte_carlo
from aligner.evaluation.observability import CONDITION_INDEX_LIMIT, analyse, bounds_at_times, report
from aligner.sim.simulator import simulate

MU_RAD = [2e-3, -1e-3, 3e-3]


def test_analyse_flags_collinear_and_empty_columns_and_keeps_the_rest():
    """Synthetic Fisher: column c = a + b exactly collinear (condition index infinite),
    d independent, e without any information."""
    rng = np.random.default_rng(0)
    j = np.linalg.qr(rng.standard_normal((500, 3)))[0] * [3.0, 5.0, 7.0]  # orthogonal columns
    j = np.column_stack([j[:, 0], j[:, 1], j[:, 0] + j[:, 1], j[:, 2], np.zeros(500)])
    obs = analyse(j.T @ j, ["b_a_x", "b_a_y", "mu_x", "b_g_x", "r_x"], prior=False)
    assert obs.observable.tolist() == [False, False, False, True, False]
    assert np.isnan(obs.sigma[:3]).all() and np.isnan(obs.sigma[4])
    # the independent (orthogonal) unknown's bound is its own 1/sqrt(info) = 1/7
    assert obs.sigma[3] == pytest.approx(1 / 7.0, rel=1e-9)
    assert any(c.startswith("mu_x with") and "b_a_x" in c and "b_a_y" in c for c in obs.combinations)
    assert any("r_x" in c and "no information" in c for c in obs.combinations)


def test_weak_collinearity_below_the_condition_index_limit_is_observable():
    """Two columns at correlation rho: the scaled Fisher has eigenvalues 1 +- rho, so the
    condition index is sqrt((1+rho)/(1-rho)); observable iff below the limit (30)."""
    for rho, expect in ((0.99, True), (0.9995, False)):
        h = np.array([[1.0, rho], [rho, 1.0]]) * 1e12
        obs = analyse(h, ["b_a_x", "mu_y"], prior=False)
        ci = math.sqrt((1 + rho) / (1 - rho))
        assert (ci < CONDITION_INDEX_LIMIT) == expect
        assert obs.observable.tolist() == [expect, expect]


@pytest.fixture(scope="module")
def s1_mu():
    sim = simulate("S1", grade="paper", seed=3, duration_s=60.0, misalignment_rad=MU_RAD)
    n_acc, n_gyro = noise_densities("paper", 100.0)
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=True)
    return sim, data, n_acc


def test_s1_with_mu_the_accelerometer_biases_across_f_are_unobservable(s1_mu):
    """S1 (constant f_b) with mu unknown: f x mu is indistinguishable from the b_a
    components perpendicular to f_b (docs/formulation.md section 4). The flags say so on all
    three accelerometer axes (each has a component across f), the unobservable
    directions' b_a part spans exactly the plane perpendicular to f_b, and the component
    along f_b stays determined, at the white-noise bound N/sqrt(T) (10 %: the weak gyro
    coupling of mu along f through the Earth and transport rates)."""
    sim, data, n_acc = s1_mu
    active = active_mask(estimate_misalignment=True)
    obs = bounds_at_times(data, active, [60.0])[0]
    assert not any(obs.observable[:3])
    assert any(c.startswith("b_a_y") and "mu_x" in c for c in obs.combinations)
    f_hat = sim.master.imu.f_b_mps2.mean(axis=0)
    f_hat /= np.linalg.norm(f_hat)
    # physical directions: scaled eigenvectors / sqrt(diag H); their b_a parts
    d = np.sqrt(np.diag(obs.fisher))
    phys = obs.directions / d[None, :]
    ba = phys[:, :3]
    ba = ba[np.linalg.norm(ba, axis=1) > 0]
    cos = np.abs(ba @ f_hat) / np.linalg.norm(ba, axis=1)
    assert np.all(cos < 0.02), cos
    # and they span the whole perpendicular plane (rank 2)
    sv = np.linalg.svd(ba / np.linalg.norm(ba, axis=1)[:, None], compute_uv=False)
    assert sv[1] > 0.1 * sv[0]
    # the along-f combination: u^T P u with P the (rounding-truncated) pseudo-inverse
    u = np.zeros(len(obs.names))
    u[:3] = f_hat
    sigma_along = math.sqrt(u @ obs.pinv @ u)
    bound = n_acc[0] / math.sqrt(60.0)
    assert sigma_along == pytest.approx(bound, rel=0.1)


@pytest.mark.slow
def test_s3_with_mu_everything_is_observable_and_within_1p5_bounds():
    """S3 (wing rock) rotates f_b and w_b, which separates mu from both biases. Monte
    Carlo of the windowed estimator, 16 runs, paper grade with mu estimated."""
    n = 16
    mc = growing_window_monte_carlo("S3", "paper", seeds=range(500, 500 + n), times_s=(60.0,), estimate_misalignment=True,
                       misalignment_rad=MU_RAD)
    assert mc["observable"].all()
    crb = mc["sigma"].mean(axis=0)[-1]
    err = mc["err"][:, -1, :]
    alpha = 0.01 / 12  # 9 axes + 3 pooled groups
    per_axis_limit = math.sqrt(stats.chi2.ppf(1 - alpha, n) / n)
    ratio = np.sqrt(np.mean(err ** 2, axis=0)) / crb
    assert np.all(ratio <= per_axis_limit), ratio
    for g in range(3):
        pooled = math.sqrt(np.mean((err[:, 3 * g:3 * g + 3] / crb[3 * g:3 * g + 3]) ** 2))
        assert pooled <= 1.5, (g, pooled)


def test_report_bounds_grow_like_one_over_sqrt_t_without_nuisance():
    """Biases only: the bound at T is N / sqrt(T) on every axis (docs/formulation.md section 5);
    1e-3 relative: rotation coupling through eps < 1e-3 rad."""
    rep = report(scenario="S2", grade="tactical", times_s=(1.0, 3.0, 10.0))
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    for j, T in enumerate(rep["times_s"]):
        np.testing.assert_allclose(rep["bounds"][j], np.r_[n_acc, n_gyro] / math.sqrt(T), rtol=1e-3)
        assert all(rep["observable"][j])


def test_cli_observability_prints_the_table(capsys, tmp_path):
    out = tmp_path / "obs.json"
    rc = cli.main(["observability", "--scenario", "S1", "--estimate-misalignment", "--times", "1,10",
                   "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "b_a_y" in text and "unobservable after 10 s" in text and "NO" in text
    rep = json.loads(out.read_text())
    assert rep["bounds"][0][0] is None and rep["observable"][1][:3] == [False, False, False]


def test_cli_observability_from_files(capsys, tmp_path):
    from aligner.io.csv_writers import write_imu_csv, write_master_csv

    sim = simulate("S3", grade="tactical", seed=1, duration_s=5.0)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    rc = cli.main(["observability", "--master", str(tmp_path / "m.csv"), "--slave", str(tmp_path / "s.csv"),
                   "--grade", "tactical", "--times", "1,5"])
    assert rc == 0
    assert "none" in capsys.readouterr().out


def test_analyse_many_is_analyse_of_each():
    """analyse_many (the growing windows' series) gives each matrix's analyse: the same
    flags, and pinv and sigma to rounding (1e-10 relative: the batched and the single
    products may add in another order; the matrices' condition reaches 1e6, so rounding
    of 1e-16 grows to ~1e-10 at most), including a collinear pair (unobservable), an
    unknown with no information (analyse's own path) and the prior left out."""
    from aligner.diagnostics.fisher import analyse_many

    rng = np.random.default_rng(7)
    names = ["b_a_x", "b_a_y", "b_a_z", "b_g_x", "b_g_y", "b_g_z", "mu_x", "mu_y", "mu_z"]
    a = rng.normal(size=(12, 40, 9))
    a[:4, :, 8] = a[:4, :, 0] * 1e-3 + a[:4, :, 1] * 1e-9    # mu_z collinear with b_a_x, b_a_y
    h = np.einsum("kni,knj->kij", a, a)
    h[5, :, 2] = h[5, 2, :] = 0.0                            # b_a_z: no information
    for prior in (True, False):
        many = analyse_many(h, names, prior=prior)
        for i in range(len(h)):
            one = analyse(h[i], names, prior=prior)
            assert np.array_equal(one.observable, many.observable[i]), (prior, i)
            np.testing.assert_allclose(many.pinv[i], one.pinv, rtol=1e-10, atol=1e-10 * np.abs(one.pinv).max())
            assert np.array_equal(np.isnan(one.sigma), np.isnan(many.sigma[i]))
            np.testing.assert_allclose(many.sigma[i], one.sigma, rtol=1e-10)
    assert not many.observable[:4].all() and many.observable[6:].all()
