"""The windowed estimator's batch fit (aligner.estimators.windowed.fit) and the growing window's
series from its last pass (aligner.estimators.windowed.windows.series_at_point)."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core.grades import noise_densities
from aligner.estimators.estimate import estimate
from aligner.estimators.windowed import windows as W
from aligner.estimators.windowed.data import prepare
from aligner.estimators.windowed.fit import STEP_SIGMA, fit
from aligner.estimators.windowed.noise import NOISE_TOLERANCE, estimate_noise
from aligner.estimators.windowed.solve import active_mask, full_vectors_many, gauss_newton, step_residuals
from aligner.sim.simulator import simulate

MU_RAD = [2e-3, -1e-3, 3e-3]


def _data(misalignment: bool, noise_given: bool, seed: int = 9, duration_s: float = 12.0):
    sim = simulate("S3", grade="tactical", seed=seed, duration_s=duration_s, misalignment_rad=MU_RAD)
    n_acc, n_gyro = noise_densities("tactical", 100.0) if noise_given else (None, None)
    return prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=misalignment)


@pytest.mark.parametrize("misalignment,noise_given", [(False, False), (True, False), (False, True)])
def test_fit_ends_at_a_gauss_newton_fixed_point(misalignment, noise_given):
    """fit's solution is one Gauss-Newton iteration from its last point at the densities
    data keeps (the same normal equations summed in another order: agreement to
    rounding, 1e-6 sigma, the sums' relative rounding ~1e-13 times the condition of
    the normal matrix), that iteration's step is within the stopping rule, and
    (noise estimated) the densities at the solution are within NOISE_TOLERANCE of the
    ones used."""
    data = _data(misalignment, noise_given)
    active = active_mask(estimate_misalignment=misalignment)
    got = fit(data, active, estimate_noise=not noise_given)
    assert got.converged and got.passes >= 2
    theta, obs, _ = gauss_newton(data, active, theta0=got.theta_lin, max_iter=1)
    sig = obs.sigma
    np.testing.assert_array_less(np.abs((theta - got.theta)[active]) / sig, 1e-6)
    np.testing.assert_array_less(np.abs((got.theta - got.theta_lin)[active]) / sig, STEP_SIGMA)
    if not noise_given:
        assert got.rounds >= got.passes                  # at least one noise estimate per pass
        na, ng = estimate_noise(data, theta=got.theta, active=active)
        assert np.max(np.abs(na / data.n_acc - 1)) <= NOISE_TOLERANCE
        assert np.max(np.abs(ng / data.n_gyro - 1)) <= NOISE_TOLERANCE
    # the kept whitened residuals at the solution against the compiled residual's there:
    # noise given, the same; estimated, the linear prediction from the last point, off by
    # the curvature (< 1e-2 of the change) of a change the step (< 1e-3 sigma, a share
    # ~1/sqrt(steps) of one step's unit residual) makes: < 1e-5 / 30 here, 3e-7 (measured 2e-12)
    exact = step_residuals(data, got.theta, active=active)
    np.testing.assert_allclose(got.residuals, exact, rtol=0, atol=1e-12 if noise_given else 3e-7)


@pytest.mark.parametrize("misalignment", [False, True])
def test_series_at_point_matches_the_window_grown_from_the_fit(misalignment):
    """The series from the fit's last pass (every step linearised at one point) against
    GrowingWindow grown from the same point (each block linearised at the then-current
    estimate, re-linearised when it moves): within 0.05 sigma at every epoch (the
    bound SERIES_POINT_SIGMA's comment gives: the model affine to < 1e-2 of a
    distance < 5 sigma), the sigmas within 1 % (the Jacobian at points < 5 sigma
    apart), the same observable flags, and the last epoch's solution the fit's own to
    rounding (1e-6 sigma)."""
    data = _data(misalignment, noise_given=False)
    active = active_mask(estimate_misalignment=misalignment)
    got = fit(data, active, estimate_noise=True)
    ends = W.update_ends(data.t_s, 0.1, 10)
    fits = W.series_at_point(got.r_lin, got.j_lin, got.theta_lin, active, ends)
    assert fits is not None
    val, sig, ok = full_vectors_many(fits, active)
    ref_val, ref_sig, ref_ok = full_vectors_many(W.GrowingWindow(data, active, theta0=got.theta_lin)
                                                 .update_many(ends, 100), active)
    np.testing.assert_array_equal(ok, ref_ok)
    m = ok & np.isfinite(ref_sig)
    np.testing.assert_array_less(np.abs(val - ref_val)[m] / ref_sig[m], 0.05)
    np.testing.assert_allclose(sig[m], ref_sig[m], rtol=1e-2)
    last = np.flatnonzero(active)
    np.testing.assert_array_less(np.abs(fits[-1][0] - got.theta)[last] / got.obs.sigma, 1e-6)


def test_series_at_point_gives_way_beyond_its_limit(monkeypatch):
    """A solution farther than SERIES_POINT_SIGMA from the point: None (the caller grows
    the window the old way); the estimate through that path agrees with the default
    one to the Gauss-Newton rule (the final estimates: both meet it, 2e-3 sigma) and the
    series within 0.05 sigma (the linearisation bound)."""
    sim = simulate("S3", grade="tactical", seed=9, duration_s=12.0)
    data = prepare(sim.master, sim.slave)
    active = active_mask()
    got = fit(data, active, estimate_noise=True)
    ends = W.update_ends(data.t_s, 0.1, 10)
    monkeypatch.setattr(W, "SERIES_POINT_SIGMA", 0.0)
    assert W.series_at_point(got.r_lin, got.j_lin, got.theta_lin, active, ends) is None
    grown = estimate(sim.master, sim.slave, method="windowed", bootstrap_s=0)
    monkeypatch.undo()
    point = estimate(sim.master, sim.slave, method="windowed", bootstrap_s=0)
    for key in ("bias_acc_mps2", "bias_gyro_radps"):
        sig = getattr(point, "sigma_" + key)
        np.testing.assert_array_less(np.abs(getattr(grown, key) - getattr(point, key)) / sig, 2e-3)
        np.testing.assert_allclose(getattr(grown, "sigma_" + key), sig, rtol=1e-6)
    for name in point.series:
        if name.startswith("bias_"):
            s = point.series["sigma_" + name]
            np.testing.assert_array_less(np.abs(grown.series[name] - point.series[name]) / s, 0.05)


def test_biases_alone_keep_the_first_jacobian_within_its_measured_effect():
    """With the biases alone (the defaults) the passes after the first keep the first
    pass's Jacobian (fit_with_noise's chord step): against a Jacobian per pass the
    estimate moves by < 1e-6 sigma (measured 8e-11 here, at most 4e-11 over 42 records:
    the same fixed point up to the chord's linearisation error) and the sigmas by < 5e-3
    relative (measured 3e-12 here, at most 1.3e-3 over the 42, a consumer-grade record
    with 0.6 m/s^2 biases: the Jacobian at theta = 0 against the one at the solution). With the misalignment estimated, the rule keeps a Jacobian per pass:
    the same numbers bit for bit."""
    from aligner.estimators.windowed.fit import fit_with_noise

    sim = simulate("S3", grade="tactical", seed=1001, duration_s=60.0)
    data = prepare(sim.master, sim.slave, n_acc=np.ones(3), n_gyro=np.ones(3))
    active = active_mask()
    got = fit_with_noise(data, active)
    ref = fit_with_noise(data, active, keep_first_jacobian=False)
    assert got.passes >= 2
    np.testing.assert_array_less(np.abs((got.theta - ref.theta)[active]) / ref.obs.sigma, 1e-6)
    np.testing.assert_array_less(np.abs(got.obs.sigma / ref.obs.sigma - 1), 5e-3)
    data = _data(True, False)
    active = active_mask(estimate_misalignment=True)
    a, b = fit_with_noise(data, active), fit_with_noise(data, active, keep_first_jacobian=False)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.obs.sigma, b.obs.sigma)
