"""The Kalman filter's axis matrices and flexure states (aligner.estimators.kalman, derive/kalman.py)
on the simulator's own records (aligner.sim.simulator.simulate with axis_matrix_acc /
axis_matrix_gyro and flexure_sigma_rad: docs/sensor-model.md sections 1 and 6; the
grade's noise and its drawn biases)."""
from __future__ import annotations

import numpy as np
import pytest

import aligner
from aligner.core import columns as C
from aligner.core.grades import grade as sensor_grade
from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman.filter import run
from aligner.estimators.kalman.method import kalman_align
from aligner.estimators.kalman.model import flexure_discrete, flexure_model
from aligner.estimators.segments import SYM_ORDER
from aligner.sim.simulator import simulate

M_ACC = np.array([2e-3, -1e-3, 1.5e-3, 5e-4, -4e-4, 3e-4])
M_GYRO = np.array([1e-3, -2e-3, 5e-4, 6e-4, -3e-4, 2e-4])
#: the filter's default flexure model (aligner.core.grades FLEXURE_*), also the simulator's defaults
FLEX = dict(freq_hz=2.0, damping=0.1, sigma_rad=1e-3)


def make_record(scenario, grade="tactical", duration_s=60.0, seed=0, m_acc=None, m_gyro=None, flexure=False,
                heading_deg=30.0):
    """aligner.sim.simulator.simulate's record: the grade's noise and drawn biases, M_a, M_g (six
    SYM_ORDER entries, zero by default), the default flexure (1 mrad, 2 Hz, damping 0.1)
    when asked."""
    kw = {} if not flexure else dict(flexure_sigma_rad=FLEX["sigma_rad"], flexure_freq_hz=FLEX["freq_hz"],
                                     flexure_damping=FLEX["damping"])
    return simulate(scenario, heading_deg=heading_deg, grade=grade, duration_s=duration_s, seed=seed,
                    axis_matrix_acc=np.zeros(6) if m_acc is None else m_acc,
                    axis_matrix_gyro=np.zeros(6) if m_gyro is None else m_gyro, **kw)


def _biases(rec):
    return np.asarray(rec.truth.bias_acc_mps2, dtype=float), np.asarray(rec.truth.bias_gyro_radps, dtype=float)


def _entries(m):
    return np.array([np.asarray(m, dtype=float)[i, j] for i, j in SYM_ORDER])


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
@pytest.mark.parametrize("scenario,seed", [("S3", 1), ("S4", 2)])
def test_axis_matrices_within_three_sigma_on_s3_s4(scenario, seed):
    """S3 / S4, 60 s, tactical noise, M_a and M_g of 1e-3 size, full symmetric M: every
    entry flagged observable within 3 sigma of the truth (a 3-sigma test over ~18 entries
    fails by chance with probability ~5 %: the seeds are fixed), and the biases too.
    Entries whose signal is ~0 (S4 flies with f_x, f_y ~ 0: M_a xx, yy, xy) are flagged."""
    rec = make_record(scenario, "tactical", 60.0, seed=seed, m_acc=M_ACC, m_gyro=M_GYRO)
    b_a, b_g = _biases(rec)
    res = kalman_align(rec.master, rec.slave, dict(grade="tactical", estimate_scale_factor=True,
                                                   estimate_axis_misalignment=True))
    checked = 0
    for key, truth in ((C.RESULT_AXIS_MATRIX_ACC, M_ACC), (C.RESULT_AXIS_MATRIX_GYRO, M_GYRO)):
        est = np.asarray(res.extra["filter_" + key])
        sig = _entries(getattr(res, "sigma_" + key))
        ok = _entries(res.observable[key]).astype(bool)
        z = (est - truth) / sig
        assert np.all(np.abs(z[ok]) < 3.0), f"{key}: z {np.round(z, 2)}, observable {ok}"
        checked += int(ok.sum())
        # the reported matrix: the estimate where observable, NaN elsewhere
        rep = _entries(getattr(res, key))
        assert np.all(np.isnan(rep[~ok])) and np.allclose(rep[ok], est[ok])
    assert checked >= 8, f"only {checked} entries observable"
    for est, sig, truth, ok in ((res.extra["filter_bias_acc_mps2"], res.sigma_bias_acc_mps2, b_a,
                                 res.observable[C.OBSERVABLE_BIAS_ACC]),
                                (res.extra["filter_bias_gyro_radps"], res.sigma_bias_gyro_radps, b_g,
                                 res.observable[C.OBSERVABLE_BIAS_GYRO])):
        z = (np.asarray(est) - truth) / np.asarray(sig)
        assert np.all(np.abs(z) < 3.0), np.round(z, 2)
    if scenario == "S4":
        flags = np.asarray(res.observable[C.OBSERVABLE_AXIS_MATRIX_ACC], dtype=bool)
        assert not flags[0, 0] and not flags[1, 1] and not flags[0, 1], flags


@pytest.mark.slow
def test_scale_factor_only_estimates_the_diagonal_and_s2_flags():
    """estimate_scale_factor alone: the off-diagonal entries are not estimated (NaN, sigma
    NaN, unobservable). S2 (straight cruise: f = -g along z, w ~ the Earth rate): M_a xx,
    yy have no signal and M_g none at all -- all flagged unobservable; M_a zz is flagged
    too or within 3 sigma (it trades with the vertical accelerometer bias)."""
    rec = make_record("S2", "tactical", 30.0, seed=3, m_acc=M_ACC, m_gyro=M_GYRO)
    res = kalman_align(rec.master, rec.slave, dict(grade="tactical", estimate_scale_factor=True))
    for key in (C.RESULT_AXIS_MATRIX_ACC, C.RESULT_AXIS_MATRIX_GYRO):
        sig = np.asarray(getattr(res, "sigma_" + key))
        flags = np.asarray(res.observable[key], dtype=bool)
        off = ~np.eye(3, dtype=bool)
        assert np.all(np.isnan(sig[off])) and not flags[off].any()
    fa = np.asarray(res.observable[C.OBSERVABLE_AXIS_MATRIX_ACC], dtype=bool)
    fg = np.asarray(res.observable[C.OBSERVABLE_AXIS_MATRIX_GYRO], dtype=bool)
    assert not fa[0, 0] and not fa[1, 1] and not fg.any(), (fa, fg)
    if fa[2, 2]:
        z = (res.extra["filter_axis_matrix_acc"][2] - M_ACC[2]) / res.sigma_axis_matrix_acc[2][2]
        assert abs(z) < 3.0


@pytest.mark.slow
def test_flexure_states_keep_the_biases_consistent():
    """S4, 40 s, tactical noise, the slave flexing (2 Hz, damping 0.1, 1 mrad): with the
    flexure states every bias within 3 sigma, the estimated flexure angle's RMS within
    20 % of the truth's (a 2 Hz process sampled at 10 Hz attitude updates), and the
    innovations consistent with the model as the 15-state filter's are on a still slave
    (mean NIS per dof under 10; the unflexed 15-state filter shows ~6 on these records);
    without them the NIS is orders of magnitude above that (the flexure is not in the model)."""
    rec = make_record("S4", "tactical", 40.0, seed=4, flexure=True)
    b_a, b_g = _biases(rec)
    on = run(rec.master, rec.slave, KalmanSettings(grade="tactical", flexure="gauss-markov"))
    off = run(rec.master, rec.slave, KalmanSettings(grade="tactical"))
    for est, sig, truth in ((on.bias_acc_mps2[-1], on.sigma_bias_acc_mps2[-1], b_a),
                            (on.bias_gyro_radps[-1], on.sigma_bias_gyro_radps[-1], b_g)):
        z = (est - truth) / sig
        assert np.all(np.abs(z) < 3.0), np.round(z, 2)
    rms_est = np.sqrt(np.mean(on.flexure_rad[1:] ** 2, axis=0))
    rms_true = np.sqrt(np.mean(rec.flexure_rad**2, axis=0))
    assert np.all(np.abs(rms_est / rms_true - 1) < 0.2), (rms_est, rms_true)
    assert np.nanmean(on.nis) < 10.0
    assert np.nanmean(off.nis) > 100 * np.nanmean(on.nis)


def test_flexure_discretisation_is_exact():
    """flexure_discrete against the closed form of the damped oscillator's transition
    (underdamped: e^(-zeta w t) [cos + zeta w / wd sin, sin / wd; -w^2 / wd sin, cos -
    zeta w / wd sin]) to 1e-12, and its Qd keeps the stationary covariance
    diag(sigma^2, w^2 sigma^2) stationary: Phi P Phi^T + Qd = P to 1e-12 relative."""
    s = KalmanSettings(flexure_freq_hz=[2.0, 0.5, 8.0], flexure_damping=[0.1, 0.05, 0.7],
                       flexure_sigma_rad=[1e-3, 2e-3, 5e-4])
    fl = flexure_model(s)
    dt = 0.01
    phi, qd = flexure_discrete(fl["omega_radps"], fl["zeta"], fl["q_psd"], dt)
    for i in range(3):
        w, z, sg = fl["omega_radps"][i], fl["zeta"][i], fl["sigma_rad"][i]
        wd = w * np.sqrt(1 - z * z)
        e, c, sn = np.exp(-z * w * dt), np.cos(wd * dt), np.sin(wd * dt)
        want = e * np.array([[c + z * w / wd * sn, sn / wd], [-w * w / wd * sn, c - z * w / wd * sn]])
        assert np.allclose(phi[i], want, rtol=1e-12, atol=1e-14)
        p = np.diag([sg**2, (w * sg) ** 2])
        assert np.allclose(phi[i] @ p @ phi[i].T + qd[i], p, rtol=1e-12, atol=1e-12 * p.max())


def test_bad_flexure_settings_refused():
    """The flexure settings are checked, naming the setting (the C backend runs these
    states too: tests/test_c_kalman.py)."""
    for key, bad in (("flexure_damping", 0.0), ("flexure_freq_hz", -1.0), ("flexure_sigma_rad", 1.0)):
        with pytest.raises(ValueError, match=key):
            KalmanSettings(**{key: bad})


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_estimate_runs_the_axis_matrices_through_segments():
    """aligner.estimate(method="kalman") with both options: the result carries 3x3
    axis_matrix_acc / axis_matrix_gyro (no refusal any more), NaN where unobservable, and
    the same values as kalman_align on the one segment."""
    rec = make_record("S4", "tactical", 20.0, seed=5, m_acc=M_ACC, m_gyro=M_GYRO)
    opts = dict(grade="tactical", estimate_scale_factor=True, estimate_axis_misalignment=True)
    res = aligner.estimate(rec.master, rec.slave, method="kalman", **opts)
    one = kalman_align(rec.master, rec.slave, opts)
    for key in (C.RESULT_AXIS_MATRIX_ACC, C.RESULT_AXIS_MATRIX_GYRO):
        a, b = np.asarray(getattr(res, key), dtype=float), np.asarray(getattr(one, key), dtype=float)
        assert a.shape == (3, 3)
        assert np.array_equal(np.isnan(a), np.isnan(b))
        assert np.allclose(a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-9, atol=0)


@pytest.mark.slow
def test_result_json_carries_the_matrices_and_the_flexure_parameters():
    """estimate_scale_factor + flexure on 10 s of S4: the JSON has axis_matrix_acc
    and axis_matrix_gyro as 3x3 nested lists with null off the diagonal (not estimated),
    their sigma (null where not estimated), 3x3 flags, and extra.flexure with the
    parameters used (the settings' defaults) and the estimated RMS angle."""
    import json

    rec = make_record("S4", "tactical", 10.0, seed=6, m_acc=M_ACC, flexure=True)
    res = kalman_align(rec.master, rec.slave, dict(grade="tactical", estimate_scale_factor=True,
                                                   flexure="gauss-markov"))
    d = json.loads(res.to_json())
    for key in (C.RESULT_AXIS_MATRIX_ACC, C.RESULT_AXIS_MATRIX_GYRO):
        m, sg = d[key], d["sigma_" + key]
        assert len(m) == 3 and all(len(r) == 3 for r in m)
        assert all(m[i][j] is None and sg[i][j] is None for i in range(3) for j in range(3) if i != j)
        assert all(sg[i][i] is not None for i in range(3))
        assert len(d["observable"][key]) == 3
    fl = d["extra"]["flexure"]
    assert fl["freq_hz"] == [2.0] * 3 and fl["damping"] == [0.1] * 3 and fl["sigma_rad"] == [1e-3] * 3
    assert all(0.5e-3 < v < 2e-3 for v in fl["estimated_rms_rad"])


def _check_within_three_sigma(res, m_acc, m_gyro, b_a, b_g):
    """|estimate - truth| < 3 sigma for every entry and bias the result flags observable;
    returns how many entries it flags observable, per matrix."""
    counts = []
    for key, truth in ((C.RESULT_AXIS_MATRIX_ACC, m_acc), (C.RESULT_AXIS_MATRIX_GYRO, m_gyro)):
        est = np.asarray(res.extra["filter_" + key])
        ok = _entries(res.observable[key]).astype(bool)
        z = (est - truth) / _entries(getattr(res, "sigma_" + key))
        assert np.all(np.abs(z[ok]) < 3.0), f"{key}: z {np.round(z, 2)}, observable {ok}"
        counts.append(int(ok.sum()))
    for est, sig, truth, key in ((res.extra["filter_bias_acc_mps2"], res.sigma_bias_acc_mps2, b_a,
                                  C.OBSERVABLE_BIAS_ACC),
                                 (res.extra["filter_bias_gyro_radps"], res.sigma_bias_gyro_radps, b_g,
                                  C.OBSERVABLE_BIAS_GYRO)):
        ok = np.asarray(res.observable[key], dtype=bool)
        z = (np.asarray(est) - truth) / np.asarray(sig)
        assert np.all(np.abs(z[ok]) < 3.0), (key, np.round(z, 2))
    return counts


@pytest.mark.slow  # ~2-3 s each
@pytest.mark.parametrize("noise, seed", [("tactical", 2), ("consumer", 1)])
def test_consumer_size_axis_matrices_converge_on_s4(noise, seed):
    """S4, 60 s, M_a and M_g of the consumer grade's size (1.5 % diagonal, 10 mrad off it,
    aligner.core.grades; one fixed draw), the noise and biases of a tactical or of the consumer
    grade (50-80 mg, up to 20 deg/s): every entry flagged observable within 3 sigma of
    the truth, the biases too, and the innovations consistent (mean NIS per dof within 30
    % of 1: the run's ~600 updates of 6 dof put the sampling spread at ~2 %; the noise
    model's own misfit on S4 shows as ~0.95). These records made the filter diverge
    (tactical: NIS ~1e7, M_a z ~1e8; consumer: bias and M_a z ~50) when it carried the
    corrected IMU's residual bias and matrix and composed them multiplicatively at each
    feedback (docs/methods/kalman.md)."""
    rng = np.random.default_rng(30_000 + seed)
    g = sensor_grade("consumer")
    m_a, m_g = rng.standard_normal(6) * g.axis_matrix_sigmas("acc"), rng.standard_normal(6) * g.axis_matrix_sigmas("gyro")
    rec = make_record("S4", noise, 60.0, seed=seed, m_acc=m_a, m_gyro=m_g, heading_deg=float(rng.uniform(0, 360)))
    res = kalman_align(rec.master, rec.slave, dict(grade=noise, estimate_scale_factor=True,
                                                   estimate_axis_misalignment=True))
    n_acc, n_gyro = _check_within_three_sigma(res, m_a, m_g, *_biases(rec))
    # S4 determines M_a zz, xz, yz and all of M_g (xx, yy, xy have f_x, f_y ~ 0)
    assert n_acc >= 3 and n_gyro == 6, (n_acc, n_gyro)
    assert abs(res.extra["mean_nis"] / res.extra["nis_dof"] - 1.0) < 0.3, res.extra["mean_nis"]


@pytest.mark.slow  # ~2 s each
@pytest.mark.parametrize("scenario", ["S1", "S2"])
def test_s1_s2_flag_the_entries_the_data_do_not_determine(scenario):
    """S1 (straight acceleration, f = (2 m/s^2, ~0, -g)) and S2 (straight cruise, f = (0, 0,
    -g)), 60 s, tactical, full symmetric M_a, M_g of 1e-3 size. The rate is the Earth's on
    both (~7e-5 rad/s: M_g w ~1e-7 rad/s, below the 4.8e-6 rad/s gyro-bias prior): every
    M_g entry flagged unobservable and NaN in the result. f is steady, so M_a f is a
    constant, a bias: the data determine b_a + M_a f, not b_a or an entry of M_a, and the
    flags count the data's information only (aligner.estimators.kalman.method.axis_matrix_data_sigma with
    neither the matrices' prior nor the biases' taken as data), as the Cramer-Rao bound
    of aligner.evaluation.observability does: every M_a entry and every accelerometer bias flagged
    unobservable, on S1 and S2 alike (the gyro biases keep the filter's own rule). The priors still give the sigma: on S2 xz, yz, zz
    (rows x, y, z through f_z) are known as far as the accelerometer-bias prior goes,
    sigma = prior / g (1 mg / g = 1e-3, within 10 %: the data add a little); whatever is
    flagged is within 3 sigma. (Counting the priors, S2's xz, yz, zz were
    flagged observable, and the M prior alone (0.03) made S1's xz look determined, its
    posterior sigma 0.006 below half of it.)"""
    rec = make_record(scenario, "tactical", 60.0, seed=7, m_acc=M_ACC, m_gyro=M_GYRO)
    res = kalman_align(rec.master, rec.slave, dict(grade="tactical", estimate_scale_factor=True,
                                                   estimate_axis_misalignment=True))
    fa = _entries(res.observable[C.OBSERVABLE_AXIS_MATRIX_ACC]).astype(bool)
    fg = _entries(res.observable[C.OBSERVABLE_AXIS_MATRIX_GYRO]).astype(bool)
    assert not fg.any(), fg
    assert np.all(np.isnan(np.asarray(res.axis_matrix_gyro, dtype=float)))
    assert not fa.any(), fa
    assert np.all(np.isnan(_entries(res.axis_matrix_acc)))
    assert not any(res.observable[C.OBSERVABLE_BIAS_ACC])
    if scenario == "S2":
        sig = _entries(res.sigma_axis_matrix_acc)[np.array([False, False, True, False, True, True])]
        bound = sensor_grade("tactical").bias_magnitude()[0] / 9.8
        assert np.all(np.abs(sig / bound - 1) < 0.1), sig
    _check_within_three_sigma(res, M_ACC, M_GYRO, *_biases(rec))
