"""The windowed estimator's axis matrices M_a, M_g (estimate_scale_factor,
estimate_axis_misalignment) and its flexure nuisance (flexure=gauss-markov), on records of
aligner.sim.simulator.simulate's own slave model (axis_matrix_acc / axis_matrix_gyro, flexure_sigma_rad:
docs/sensor-model.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from aligner.core import columns as C
from aligner.core.grades import noise_densities
from aligner.core.settings import FLEXURE_DAMPING, FLEXURE_FREQ_HZ, FLEXURE_SIGMA_RAD, WindowedSettings
from aligner.estimators.segments import SYM_ORDER, matrix_to_sym
from aligner.estimators.windowed.data import prepare
from aligner.estimators.windowed.flexure import flexure_correlation, flexure_covariance, flexure_loads
from aligner.estimators.windowed.method import estimate_segment, estimate_windowed
from aligner.estimators.windowed.model import N_THETA, SYM_NAMES
from aligner.estimators.windowed.solve import active_mask, gauss_newton
from aligner.evaluation.observability import bounds_at_times
from aligner.sim.simulator import simulate

#: the slave's grade: its biases (0.75 mg, 250 deg/h, signs drawn), its white noise
#: (N_a 1e-3 m/s/sqrt(s), N_g 4.4e-5 rad/sqrt(s)) and the sizes of its axis matrices
#: (500 ppm, 500 urad: aligner.core.grades); its bias instability is switched off (the
#: windowed model's biases are constants)
GRADE = "industrial"
N_A, N_G = noise_densities(GRADE)
# entries of the grade's size (docs/sensor-model.md section 4), SYM_ORDER xx, yy, zz, xy, xz, yz
M_A6 = np.array([5e-4, -4e-4, 6e-4, 3e-4, -5e-4, 2e-4])
M_G6 = np.array([-5e-4, 4e-4, 5e-4, -3e-4, 4e-4, 3e-4])
DIAG = np.array([1, 1, 1, 0, 0, 0])
BOTH = dict(estimate_scale_factor=True, estimate_axis_misalignment=True)


def _sim(scenario, seed, m_a6=M_A6, m_g6=M_G6, duration_s=60.0, imu_samples="instant", **kw):
    """A 60-s, 100-Hz record of the grade with the given axis matrices (six entries each)."""
    return simulate(scenario, grade=GRADE, seed=seed, duration_s=duration_s, rate_hz=100.0, imu_samples=imu_samples,
                    axis_matrix_acc=list(m_a6), axis_matrix_gyro=list(m_g6), gm_sigma_acc_mps2=0.0,
                    gm_sigma_gyro_radps=0.0, **kw)


def _flexing(scenario, seed, duration_s=60.0, **kw):
    """A record whose slave flexes at the settings' defaults (2 Hz, damping 0.1, 1 mrad),
    interval-mean samples (an IMU's delta angles: the INS integrates the flexure's rate
    back to its angle), no axis matrices."""
    return _sim(scenario, seed, np.zeros(6), np.zeros(6), duration_s=duration_s, imu_samples="mean-prev",
                flexure_sigma_rad=FLEXURE_SIGMA_RAD, flexure_freq_hz=FLEXURE_FREQ_HZ,
                flexure_damping=FLEXURE_DAMPING, **kw)


def _fit(sim, slave=None, **kw):
    return estimate_windowed(sim.master, sim.slave if slave is None else slave, window="batch", vrw_mps_rts=N_A,
                             arw_rad_rts=N_G, **kw)


def _bias_truth(sim):
    return np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]


def _z(res, sim):
    """error / sigma of every entry (biases, then M_a, M_g as their SYM_ORDER entries); NaN
    where unobservable."""
    p = sim.truth.params
    err = np.r_[res.bias_acc_mps2, res.bias_gyro_radps, matrix_to_sym(res.axis_matrix_acc),
                matrix_to_sym(res.axis_matrix_gyro)] - np.r_[_bias_truth(sim), matrix_to_sym(p["axis_matrix_acc"]),
                                                            matrix_to_sym(p["axis_matrix_gyro"])]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps, matrix_to_sym(res.sigma_axis_matrix_acc),
                matrix_to_sym(res.sigma_axis_matrix_gyro)]
    return err / sig


def test_the_records_carry_the_matrices_asked_for():
    """The simulator's truth holds the matrices given (the records below are what they say)."""
    sim = _sim("S3", 1, duration_s=2.0)
    np.testing.assert_array_equal(matrix_to_sym(sim.truth.params["axis_matrix_acc"]), M_A6)
    np.testing.assert_array_equal(matrix_to_sym(sim.truth.params["axis_matrix_gyro"]), M_G6)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S3", "S4"])
def test_axis_matrices_within_3_sigma_and_sigma_is_the_bound(scenario):
    """S3 (wing rock) and S4 (S-turn) with M_a, M_g of a consumer IMU: every entry the
    record determines within 3 sigma of the truth (one seeded run each: 3 sigma is the
    brief's per-entry claim), and the reported sigma equals the Cramer-Rao bound of
    the window that `aligner observability` computes (aligner.evaluation.observability.bounds_at_times,
    the same Fisher information: to rounding, 1e-9 relative)."""
    sim = _sim(scenario, seed=3)
    res = _fit(sim, **BOTH)
    z = _z(res, sim)
    ok = np.isfinite(z)
    # S3 determines 10 of the 18 (the roll axis's gyro column, f_y, f_z's entries), S4 more
    assert ok.sum() >= 10, f"too few entries determined: {ok.sum()}"
    assert np.all(np.abs(z[ok]) < 3.0), np.round(z, 2)
    # the bound of `aligner observability` on the same record (theta at the estimate)
    active = active_mask(**BOTH)
    data = prepare(sim.master, sim.slave, n_acc=N_A, n_gyro=N_G, need_kinematics=True)
    theta = np.zeros(N_THETA)
    theta[:6] = np.r_[res.bias_acc_mps2, res.bias_gyro_radps]
    obs = bounds_at_times(data, active, [1e9], theta=np.nan_to_num(theta))[-1]
    sig_b = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    both = np.isfinite(sig_b) & np.isfinite(obs.sigma[:6])
    np.testing.assert_allclose(sig_b[both], obs.sigma[:6][both], rtol=1e-6)
    names = obs.names
    for key, mat in (("M_a", res.sigma_axis_matrix_acc), ("M_g", res.sigma_axis_matrix_gyro)):
        for (i, j), suffix in zip(SYM_ORDER, SYM_NAMES):
            s = obs.sigma[names.index(f"{key}_{suffix}")]
            if np.isfinite(s) and np.isfinite(mat[i, j]):
                # sigma of the estimate (linearised at the estimate) against the bound
                # linearised at the biases alone: they differ by O(|M|) ~ 6e-4 relative
                assert mat[i, j] == pytest.approx(s, rel=1e-2)


@pytest.mark.slow
def test_wing_rock_flags_follow_the_rotation_axis():
    """docs/sensor-model.md section 3: under wing rock (roll about x only) the gyro's M_g_xx,
    M_g_xy, M_g_xz (rates about x) are determined, M_g_yy, M_g_zz, M_g_yz (no rate about y,
    z) are not; the accelerometer's x axis sees only f_z ~ -g (nearly constant), so
    M_a_xz goes with b_a_x; the result's (3, 3) flags are symmetric."""
    sim = _sim("S3", seed=4)
    res = _fit(sim, **BOTH)
    og = np.array(res.observable[C.OBSERVABLE_AXIS_MATRIX_GYRO])
    oa = np.array(res.observable[C.OBSERVABLE_AXIS_MATRIX_ACC])
    assert og[0, 0] and og[0, 1] and og[0, 2]
    assert not (og[1, 1] or og[2, 2] or og[1, 2])
    assert not oa[0, 2] and not res.observable[C.OBSERVABLE_BIAS_ACC][0]
    assert np.array_equal(og, og.T) and np.array_equal(oa, oa.T)
    assert np.isnan(res.axis_matrix_gyro[2, 2]) and np.isfinite(res.axis_matrix_gyro[0, 0])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S1", "S2"])
def test_steady_signals_leave_the_matrices_unobservable(scenario):
    """S1 (constant forward acceleration) and S2 (level cruise): f and w are constant, so M f
    and M w are constants that add to the biases (docs/sensor-model.md section 3): every
    entry of both matrices is flagged unobservable (reported null), the biases they
    trade with (b_a_z with M_a_zz under f_z = -g) too, while the gyro biases of the model
    without matrices stay observable."""
    sim = _sim(scenario, seed=5)
    res = _fit(sim, **BOTH)
    # an entry may pass the criterion on a tiny variation (S1: the Coriolis force of the
    # growing speed moves f_y by ~0.02 m/s^2), but then with a sigma far above any
    # grade's size (docs/sensor-model.md section 4: 3e-3 for a consumer IMU)
    for key in (C.RESULT_AXIS_MATRIX_ACC, C.RESULT_AXIS_MATRIX_GYRO):
        flags = np.array(res.observable[key])
        sig = getattr(res, "sigma_" + key)
        assert np.all(~flags | (sig > 5e-3)), (key, flags, sig)
    assert not res.observable[C.OBSERVABLE_AXIS_MATRIX_ACC][2][2]
    assert not np.any(res.observable[C.OBSERVABLE_AXIS_MATRIX_GYRO])
    assert not res.observable[C.OBSERVABLE_BIAS_ACC][2]
    plain = _fit(sim)
    assert np.all(plain.observable[C.OBSERVABLE_BIAS_GYRO])
    assert np.isnan(res.axis_matrix_acc[2, 2])


@pytest.mark.slow
def test_scale_factor_only_segment_has_zero_information_off_the_diagonal():
    """estimate_scale_factor alone: the segment estimate carries all six entries of each
    matrix, the off-diagonal ones with zero information (rows and columns) and flagged
    unobservable; the diagonal ones estimated (S4: rates about z and x, f varying)."""
    sim = _sim("S4", seed=6, m_a6=M_A6 * DIAG, m_g6=M_G6 * DIAG)
    st = WindowedSettings.from_kwargs(window="batch", vrw_mps_rts=N_A, arw_rad_rts=N_G, estimate_scale_factor=True)
    seg = estimate_segment(sim.master, sim.slave, st)
    assert seg.unknowns == ("bias_acc", "bias_gyro", "axis_matrix_acc", "axis_matrix_gyro")
    off = np.r_[9:12, 15:18]                       # xy, xz, yz of M_a, then of M_g
    assert np.all(seg.information[off] == 0) and np.all(seg.information[:, off] == 0)
    assert not seg.observable[off].any()
    assert seg.observable[[8, 14]].all()           # M_a_zz, M_g_zz: the S-turn's yaw rate and bank


@pytest.mark.slow
def test_axis_matrices_off_change_nothing():
    """With both flags off the settings are the old model's and the step is compiled
    without the matrices: the estimate is that of the model without them, bit for bit
    (the same record fitted twice, once through settings that name the flags false)."""
    sim = _sim("S3", seed=7, m_a6=np.zeros(6), m_g6=np.zeros(6), duration_s=10.0)
    a = _fit(sim)
    b = _fit(sim, estimate_scale_factor=False, estimate_axis_misalignment=False, flexure="none")
    np.testing.assert_array_equal(a.bias_acc_mps2, b.bias_acc_mps2)
    assert a.axis_matrix_acc is None and "flexure" not in a.extra


@pytest.mark.slow
def test_flexure_sigma_matches_the_analytic_long_run_variance():
    """flexure=gauss-markov on level cruise (S2, f ~ (0, 0, -g), no maneuver): the
    flexure's share of the bias variance has closed forms (module docstring, Flexure):
    gyro: the attitude increments telescope, sum = theta_N - theta_0, variance 2 sigma^2
    / T^2; accelerometer x, y: the mean of g theta over T, variance g^2 S(0) / T with
    S(0) = 4 zeta sigma^2 / w_n (the GM's spectral density at zero). Against the white
    sigma added in quadrature, to 5 % (the closed forms take f = g exactly and T >> the
    correlation time 1 / (zeta w_n) = 0.8 s, which is 1/75 of the record)."""
    sim = _flexing("S2", seed=8)
    white = _fit(sim)
    res = _fit(sim, flexure="gauss-markov")
    t = float(sim.slave.t_s[-1] - sim.slave.t_s[0])
    w = 2 * math.pi * FLEXURE_FREQ_HZ
    s0 = 4 * FLEXURE_DAMPING * FLEXURE_SIGMA_RAD ** 2 / w
    g = float(np.linalg.norm(sim.slave.f_b_mps2.mean(axis=0)))
    want_g = np.sqrt(white.sigma_bias_gyro_radps ** 2 + 2 * FLEXURE_SIGMA_RAD ** 2 / t ** 2)
    np.testing.assert_allclose(res.sigma_bias_gyro_radps, want_g, rtol=0.05)
    want_a = np.sqrt(white.sigma_bias_acc_mps2[:2] ** 2 + g * g * s0 / t)
    np.testing.assert_allclose(res.sigma_bias_acc_mps2[:2], want_a, rtol=0.05)
    # the estimate itself is the white model's (the nuisance enters the covariance only)
    np.testing.assert_array_equal(res.bias_acc_mps2, white.bias_acc_mps2)
    assert res.extra["flexure"]["model"] == "gauss-markov"


@pytest.mark.slow
def test_flexure_loads_predict_the_error_the_flexure_causes():
    """A flexing S3 slave with (almost) no sensor noise: the estimate's error is the
    flexure's alone, and flexure_loads' first-order map from the angle theta_j (the drawn
    one) to the score predicts it, P sum_j E_j theta_j, to 0.3 of the flexure's own sigma
    per bias (what is left is second order in theta: the simulated gyro adds theta', not
    the exact J_r(theta) theta', whose difference -theta x theta' / 2 integrates to a
    random walk of ~sigma^2 sqrt(w_n T / zeta) ~ 1e-4 rad in 60 s; and g theta^2 / 2 on
    the vertical accelerometer)."""
    sim = _flexing("S3", seed=0, vrw_mps_rts=N_A * 1e-3, arw_rad_rts=N_G * 1e-3)
    th = sim.flexure_rad              # the angle's interval mean per sample (the simulator's draw)
    data = prepare(sim.master, sim.slave, n_acc=N_A, n_gyro=N_G, need_kinematics=True)
    act = active_mask()
    theta, obs, _ = gauss_newton(data, act)
    pred = obs.pinv @ np.einsum("jpa,ja->p", flexure_loads(data, theta, act), th)
    cov, _ = flexure_covariance(data, theta, act, np.zeros((6, 6)), obs.pinv, FLEXURE_FREQ_HZ,
                                FLEXURE_DAMPING, FLEXURE_SIGMA_RAD)
    err = theta[:6] - _bias_truth(sim)
    sig_flex = np.sqrt(np.diag(cov))
    assert np.all(np.abs(err - pred) < 0.3 * sig_flex), np.round((err - pred) / sig_flex, 2)
    # and the flexure's error is not small: several white sigmas on some axis
    assert np.max(np.abs(err) / obs.sigma) > 2.0


def test_flexure_settings_are_checked():
    """The same names, defaults and checks as the Kalman filter's flexure states: a number
    or 3 per body axis, positive, frequency <= 1e3 Hz, damping <= 10, sigma <= 0.1 rad."""
    for bad in (dict(flexure="spring"), dict(flexure_freq_hz=0.0), dict(flexure_damping=11.0),
                dict(flexure_sigma_rad=-1e-3), dict(flexure_sigma_rad=[1e-3, 1e-3])):
        with pytest.raises(ValueError, match=next(iter(bad))):
            WindowedSettings.from_kwargs(**bad)
    st = WindowedSettings.from_kwargs(flexure="gauss-markov", flexure_freq_hz=[2.0, 3.0, 4.0])
    assert st.flexure_damping == FLEXURE_DAMPING and st.flexure_sigma_rad == FLEXURE_SIGMA_RAD


def test_flexure_correlation_regimes():
    """rho(0) = 1, rho'(0) = 0 (a differentiable angle) and continuity across critical
    damping: under-, critically and over-damped forms agree at zeta = 1 -+ 1e-6 to 1e-5
    (their difference is O(sqrt(|zeta - 1|)) in the parametrisation, O(zeta - 1) in rho)."""
    tau = np.linspace(0.0, 2.0, 201)
    for z in (0.05, 0.5, 1.0, 2.0, 8.0):
        rho = flexure_correlation(tau, 2.0, z)
        assert rho[0] == pytest.approx(1.0, abs=1e-15)
        assert abs(rho[1] - 1.0) < 0.02            # flat at 0: 1 - rho(dtau) = O(dtau^2)
    a, b, c = (flexure_correlation(tau, 2.0, z) for z in (1 - 1e-6, 1.0, 1 + 1e-6))
    np.testing.assert_allclose(a, b, atol=1e-5)
    np.testing.assert_allclose(c, b, atol=1e-5)


@pytest.mark.slow
def test_flexure_per_axis_settings_equal_the_scalar():
    """flexure_* given as 3 equal numbers per axis give the scalar's sigmas, to rounding."""
    sim = _flexing("S2", seed=9, duration_s=20.0)
    a = _fit(sim, flexure="gauss-markov")
    b = _fit(sim, flexure="gauss-markov", flexure_freq_hz=[FLEXURE_FREQ_HZ] * 3,
             flexure_damping=[FLEXURE_DAMPING] * 3, flexure_sigma_rad=[FLEXURE_SIGMA_RAD] * 3)
    np.testing.assert_allclose(b.sigma_bias_acc_mps2, a.sigma_bias_acc_mps2, rtol=1e-12)
    # no flexure about z: the z gyro's telescoped increments go (level: f x theta_z = 0)
    c = _fit(sim, flexure="gauss-markov", flexure_sigma_rad=[FLEXURE_SIGMA_RAD, FLEXURE_SIGMA_RAD, 1e-9])
    assert c.sigma_bias_gyro_radps[2] < 0.9 * a.sigma_bias_gyro_radps[2]


def _benchmark(name):
    import importlib

    return importlib.import_module(f"benchmarks.{name}")


@pytest.mark.slow
def test_flexure_nees_in_band_monte_carlo():
    """10 flexing S3 records (benchmarks/mc_windowed_flexure.py, the simulator's flexure; its
    page has 20): the flexure-aware sigma's NEES of the six biases is inside its 95 % band
    (chi2_{6M} / M: 4.05..8.33 for M = 10), the white model's above it (70.8 on the
    benchmark's 20 runs, benchmarks/results/windowed_axis_flexure.md: far beyond the band
    at any M)."""
    from scipy import stats

    run = _benchmark("mc_windowed_flexure").run
    m = 10
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * m) / m
    nees = {"none": [], "gauss-markov": []}
    for seed in range(m):
        for model, (err, sig) in run(seed, "S3").items():
            nees[model].append(float(np.sum((err / sig) ** 2)))
    assert lo <= np.mean(nees["gauss-markov"]) <= hi
    assert np.mean(nees["none"]) > hi


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S3", "S4"])
def test_axis_matrices_monte_carlo_efficiency(scenario):
    """20 runs with M drawn per run from the grade's sizes (benchmarks/mc_windowed_axis_matrices.py,
    the simulator's draw_axis_matrices): pooled over the entries each run determines, the
    RMS of error / sigma is at most 1.2 (the efficiency claim; measured 0.97 in S3, 1.02 in
    S4, benchmarks/results/windowed_axis_flexure.md), and no single error beyond 4 sigma (over ~300 draws a
    3-sigma exceedance is expected once; 4 sigma has probability 6e-5 a draw)."""
    run = _benchmark("mc_windowed_axis_matrices").run
    z = np.array([np.divide(*run(i, scenario)) for i in range(20)])
    ok = np.isfinite(z)
    assert ok.any(axis=0).sum() >= 10
    assert math.sqrt(float(np.mean(z[ok] ** 2))) <= 1.2
    assert np.max(np.abs(z[ok])) < 4.0
