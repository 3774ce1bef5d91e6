"""The Kalman filter's noise from the record under a modelled flexure (aligner.estimators.kalman:
noise_from_record(flexure=), flexure_white_density, flexure_density_share,
combination_variance; measurement_noise_from_record(flexure=)): the flexure model's share
is taken out of what the record measures, so that the filter with flexure="gauss-markov"
and no grade neither counts the flexure as white noise twice nor reports sigma tens of
times its error."""
from __future__ import annotations

import math

import numpy as np
import pytest
from aligner.generated.kalman_state import B_A, B_G
from scipy.linalg import expm

from aligner.core.grades import grade as sensor_grade
from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman import noise as K
from aligner.estimators.kalman.method import kalman_align
from aligner.estimators.kalman.model import flexure_model
from aligner.sim.simulator import simulate

#: the simulator's and the filter's default flexure (2 Hz, damping 0.1, 1 mrad per axis)
FLEX = flexure_model(KalmanSettings(flexure="gauss-markov"))


def _autocovariance_by_expm(lag_s: float, axis: int = 0) -> float:
    """R_theta(lag) of the model from its state-space form, independently of the closed
    form: the (theta, theta) entry of expm(A lag) P_inf, P_inf = diag(sigma^2,
    omega^2 sigma^2) the stationary covariance of (theta, theta')."""
    om, ze, sig = FLEX["omega_radps"][axis], FLEX["zeta"][axis], FLEX["sigma_rad"][axis]
    a = np.array([[0.0, 1.0], [-om ** 2, -2.0 * ze * om]])
    p_inf = np.diag([sig ** 2, (om * sig) ** 2])
    return float((expm(a * abs(lag_s)) @ p_inf)[0, 0])


def test_combination_variance_is_the_models_double_sum():
    """sum_ij c_i c_j R((i - j) T) of the 5th difference at T = 0.1 s and of the gyro's
    4-point stencil at h = 0.01 s, against the same sum of the state-space autocovariance
    (expm): the two agree to rounding (1e-9 relative: expm's accuracy, far below any
    statistical use)."""
    for offsets, coeffs in ((np.arange(6) * 0.1, [(-1.0) ** (5 - j) * math.comb(5, j) for j in range(6)]),
                            (np.array([2.0, 1.0, 0.0, -1.0]) * 0.01, [1.0, -1.0, -1.0, 1.0])):
        got = K.combination_variance(offsets, coeffs, FLEX)
        want = sum(ci * cj * _autocovariance_by_expm(oi - oj) for oi, ci in zip(offsets, coeffs)
                   for oj, cj in zip(offsets, coeffs))
        np.testing.assert_allclose(got, want, rtol=1e-9)


@pytest.mark.slow  # ~1.2 s: 200,000 steps of the flexure drawn
def test_flexure_share_matches_a_simulated_flexure():
    """The model's one-epoch share (flexure_density_share) against a long flexure series
    drawn by the simulator's exact transition (aligner.sim.sensors.flexure_transition), with a
    constant f = (0, 2, -9.8) m/s^2: the gyro's stencil (theta_k+2 - theta_k+1 - theta_k
    + theta_k-1) / 2h and the acc's -theta x f, first-differenced, h/2 times their mean
    square. 20 chains of 100 s of a process correlated over 1 / (zeta omega) = 0.8 s:
    ~2,500 independent stretches, ~3 % relative standard error of a variance; 10 % is
    over 3 of it."""
    from aligner.sim.sensors import flexure_transition

    h, n, b = 0.01, 10_000, 20                 # b independent chains of n steps, vectorised
    rng = np.random.default_rng(7)
    fr = np.full(3, FLEX["omega_radps"][0] / (2 * math.pi))
    phi, qd = flexure_transition(np.full(3, h), fr, FLEX["zeta"], FLEX["sigma_rad"])
    chol = np.linalg.cholesky(qd)
    x = np.zeros((b, 3, 2))                    # started stationary
    x[..., 0] = FLEX["sigma_rad"] * rng.standard_normal((b, 3))
    x[..., 1] = FLEX["omega_radps"] * FLEX["sigma_rad"] * rng.standard_normal((b, 3))
    th = np.empty((n, b, 3))
    for k in range(n):
        th[k] = x[..., 0]
        x = np.einsum("aij,baj->bai", phi, x) + np.einsum("aij,baj->bai", chol, rng.standard_normal((b, 3, 2)))
    f = np.array([0.0, 2.0, -9.8])
    share = K.flexure_density_share(FLEX, h, np.tile(f, (n, 1)))
    g = (th[3:] - th[2:-1] - th[1:-2] + th[:-3]) / (2 * h)
    acc = -np.cross(th, f)
    measured = np.r_[0.5 * h * np.mean(np.diff(acc, axis=0) ** 2, axis=(0, 1)),
                     0.5 * h * np.mean(g ** 2, axis=(0, 1))]
    np.testing.assert_allclose(measured[[0, 1, 3, 4, 5]], share[[0, 1, 3, 4, 5]], rtol=0.10)
    # acc z: f_x = 0, so only f_y theta_x, at 2 / 9.8 of the x axis's size squared
    np.testing.assert_allclose(measured[2], share[2], rtol=0.10)


def test_measurement_noise_takes_the_flexures_attitude_share_out():
    """A synthetic differential pass at T = 0.1 s (the measurement interval, stride 1):
    the attitude errors are the model's flexure angle (drawn by the simulator's exact
    transition, each 10-s segment restarted from zero: a constant cancels in the fifth
    differences) plus a white master error of 1 mrad. Without the model the flexure reads
    as master error (its fifth differences' variance, ~C(10, 5) sigma^2 at omega T = 1.26,
    is counted in); with it the master's 1 mrad comes back: ~17,000 pooled fifth
    differences, lag-correlated (1 + 2 * 0.955 for the white part) and the flexure's share
    scattering too: ~3 % in variance, 10 % asserted on the variance, 5 % on the sigma."""
    from types import SimpleNamespace

    from aligner.sim.sensors import flexure_transition

    big_t, seg, n_seg, r_att = 0.1, 100, 240, 2.5e-4
    n = seg * n_seg
    rng = np.random.default_rng(11)
    fr = np.full(3, FLEX["omega_radps"][0] / (2 * math.pi))
    phi, qd = flexure_transition(np.full(3, big_t), fr, FLEX["zeta"], FLEX["sigma_rad"])
    chol = np.linalg.cholesky(qd)
    x = np.stack([FLEX["sigma_rad"], FLEX["omega_radps"] * FLEX["sigma_rad"]], axis=1) * rng.standard_normal((3, 2))
    th = np.empty((n, 3))
    for k in range(n):
        th[k] = x[:, 0]
        x = np.einsum("aij,aj->ai", phi, x) + np.einsum("aij,aj->ai", chol, rng.standard_normal((3, 2)))
    eps = th - np.repeat(th[::seg], seg, axis=0) + r_att * rng.standard_normal((n, 3))
    nav = SimpleNamespace(lat_rad=np.array([0.6]), h_m=np.array([100.0]))
    fp = SimpleNamespace(t_s=np.arange(n) * big_t, dv_mps=np.zeros((n, 3)), eps_rad=eps, dp=np.zeros((n, 3)),
                         segment_starts=list(range(0, n, seg)), noise_density_acc_mps2_rts=np.full(3, 1e-9),
                         noise_density_gyro_radps_rts=np.full(3, 1e-9), master=SimpleNamespace(nav=nav))
    plain = K.measurement_noise_from_record(fp, 1)["sigma_attitude_rad"]
    got = K.measurement_noise_from_record(fp, 1, densities=np.full(6, 1e-9), flexure=FLEX)["sigma_attitude_rad"]
    coef = [(-1.0) ** (5 - j) * math.comb(5, j) for j in range(6)]
    share = float(np.mean(K.combination_variance(np.arange(6) * big_t, coef, FLEX))) / math.comb(10, 5)
    assert share > 0.5 * r_att ** 2                         # the flexure matters at this size
    assert plain == pytest.approx(r_att ** 2 + share, rel=0.10)
    assert got == pytest.approx(r_att ** 2, rel=0.15)


@pytest.mark.slow  # ~2 s: a 30-s record and three differential passes
def test_record_noise_under_a_modelled_flexure_is_the_slaves():
    """S3 wing rock, 30 s, tactical grade, the slave flexing by the filter's model. Before:
    the Allan densities at 0.2 s count the flexure as white noise (VRW 3.5 to 16 times the
    truth, ARW ~150 times). Now the VRW is the truth's to 15 % (one-epoch differences:
    ~2,900 per axis, ~4 % standard error in variance, and the probe's ~3 %: 15 % in
    density is over 3 sigma), the ARW, hidden under the flexure rate at every cluster, at
    most its upper bound's size (the statistic's standard error: 1.5 to 4 times the truth
    on such records; at most 6 and at least 0.7 asserted), and the prior still holds the
    biases (the whole Allan density: ten times one second's scatter)."""
    rec = simulate("S3", grade="tactical", duration_s=30.0, seed=0, flexure_sigma_rad=1e-3)
    vrw, arw = sensor_grade("tactical").densities(100.0)
    rn = K.noise_from_record(rec.master, rec.slave, flexure=FLEX)
    np.testing.assert_allclose(rn.vrw_mps_rts, vrw, rtol=0.15)
    assert np.all(rn.arw_rad_rts <= 6 * arw) and np.all(rn.arw_rad_rts >= 0.7 * arw), rn.arw_rad_rts / arw
    assert np.all(rn.sigma_bias_acc_mps2 > 3 * np.abs(rec.truth.bias_acc_mps2))
    assert np.all(rn.sigma_bias_gyro_radps > 3 * np.abs(rec.truth.bias_gyro_radps))
    plain = K.noise_from_record(rec.master, rec.slave)
    assert np.all(plain.arw_rad_rts > 50 * arw)           # what the record says without the model
    np.testing.assert_array_equal(plain.sigma_bias_gyro_radps, rn.sigma_bias_gyro_radps)


@pytest.mark.slow  # ~2 s: a 30-s record and three differential passes
@pytest.mark.parametrize("flexure_rad", [0.0, 0.5e-3])
def test_a_record_that_flexes_less_than_the_model_keeps_its_noise(flexure_rad):
    """The model says 1 mrad; the record flexes 0.5 mrad or not at all. The gyro holds
    less than the model's flexure rate, so nothing is taken out on those axes: without
    flexure the densities are the truth's (VRW and ARW to 15 %, as above), with 0.5 mrad
    the VRW too and the ARW above the truth (the real flexure's rate left in it:
    conservative, ~6 times), never below it (taking the model's share out regardless made
    the ARW 0.16 of the truth on the rigid record: an overconfident filter)."""
    rec = simulate("S3", grade="tactical", duration_s=30.0, seed=1, flexure_sigma_rad=flexure_rad)
    vrw, arw = sensor_grade("tactical").densities(100.0)
    rn = K.noise_from_record(rec.master, rec.slave, flexure=FLEX)
    np.testing.assert_allclose(rn.vrw_mps_rts, vrw, rtol=0.15)
    if flexure_rad == 0.0:
        np.testing.assert_allclose(rn.arw_rad_rts, arw, rtol=0.15)
    else:
        assert np.all(rn.arw_rad_rts > 0.85 * arw), rn.arw_rad_rts / arw


@pytest.mark.slow  # ~8 s: the 21-state filter, two passes, on a 30-s record
def test_defaults_with_the_flexure_model_are_consistent():
    """The measured case: S3, tactical, 30 s, flexure 1 mrad; `aligner estimate --method
    kalman --set flexure=gauss-markov` with no grade. Before: gyro sigma 1e-3 rad/s
    against an error of ~3e-5, NIS per dof 0.14 (outside its band). Now the NIS is inside
    its 95 % band (the consistency entry says so), the gyro sigma below 1e-4 rad/s (the
    flexure limits it to ~2e-5 at 30 s: within 5 times), the acc sigma below 1e-3 m/s^2,
    and the NEES of the six biases below chi-square(6)'s 99.9 % point, 22.5."""
    rec = simulate("S3", grade="tactical", duration_s=30.0, seed=0, flexure_sigma_rad=1e-3)
    res = kalman_align(rec.master, rec.slave, dict(flexure="gauss-markov"))
    d = res.details
    err = np.r_[d.bias_acc_mps2[-1] - rec.truth.bias_acc_mps2, d.bias_gyro_radps[-1] - rec.truth.bias_gyro_radps]
    idx = np.r_[B_A.start:B_G.stop]           # the base states come first in the reduced state
    p = d.P_final[np.ix_(idx, idx)]
    assert res.consistency["consistent"], res.consistency
    lo, hi = res.consistency["band"]
    assert lo <= res.consistency["statistic"] <= hi
    assert np.all(d.sigma_bias_gyro_radps[-1] < 1e-4), d.sigma_bias_gyro_radps[-1]
    assert np.all(d.sigma_bias_acc_mps2[-1] < 1e-3), d.sigma_bias_acc_mps2[-1]
    assert float(err @ np.linalg.solve(p, err)) < 22.5
    assert "flexure model's share taken out" in res.extra["noise_source"]


def test_without_the_flexure_model_the_record_noise_is_unchanged():
    """flexure="none" (the default) asks noise_from_record for no flexure share."""
    assert K.record_flexure(KalmanSettings()) is None
    assert K.record_flexure(KalmanSettings(flexure="gauss-markov"))["sigma_rad"][0] == FLEX["sigma_rad"][0]
