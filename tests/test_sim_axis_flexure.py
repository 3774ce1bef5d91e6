"""The simulator's axis matrices (docs/sensor-model.md) and flexure (aligner.sim.sensors)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from aligner.core.grades import FLEXURE_DAMPING, FLEXURE_FREQ_HZ, GRADES
from aligner.core.rotations import mounting_dcm
from aligner.estimators.segments import SYM_ORDER, sym_to_matrix
from aligner.sim.sensors import flexure_transition, right_jacobian, sensor_params
from aligner.sim.simulator import simulate, simulate_stream

EPS = np.finfo(float).eps
#: an error-free slave: what is left of it is the model's linear map
CLEAN = dict(bias_acc_mps2=0.0, bias_gyro_radps=0.0, vrw_mps_rts=0.0, arw_rad_rts=0.0)
M_A = np.array([[2e-3, 4e-4, -3e-4], [4e-4, -1e-3, 5e-4], [-3e-4, 5e-4, 1.5e-3]])
M_G = np.array([[-1e-3, 2e-4, 6e-4], [2e-4, 3e-3, -1e-4], [6e-4, -1e-4, 5e-4]])
MU = np.array([2e-3, -1e-3, 3e-3])


# ------------------------------------------------------------------ axis matrices

@pytest.mark.parametrize("form", ["3x3", "six", "nine"])
def test_axis_matrix_applied_exactly(form):
    def enc(m):
        return {"3x3": m.tolist(), "six": [m[i, j] for i, j in SYM_ORDER], "nine": m.ravel().tolist()}[form]

    sim = simulate("S3", seed=2, rate_hz=20, duration_s=4, misalignment_rad=MU, axis_matrix_acc=enc(M_A),
                   axis_matrix_gyro=enc(M_G), **CLEAN)
    c = mounting_dcm(MU, "exp")
    f, w = sim.master.imu.f_b_mps2, sim.master.imu.w_ib_b_radps
    # one 3x3 product of float64 numbers: a few ulp of the largest term
    np.testing.assert_allclose(sim.slave.f_b_mps2, f @ ((np.eye(3) + M_A) @ c).T, rtol=0,
                               atol=8 * EPS * np.abs(f).max())
    np.testing.assert_allclose(sim.slave.w_ib_b_radps, w @ ((np.eye(3) + M_G) @ c).T, rtol=0,
                               atol=8 * EPS * np.abs(w).max())
    back = json.loads(json.dumps(sim.truth.params))
    assert np.array_equal(np.array(back["axis_matrix_acc"]), M_A)
    assert np.array_equal(np.array(back["axis_matrix_gyro"]), M_G)
    assert back["scale_factor_acc"] == np.diag(M_A).tolist()


def test_scale_factor_is_the_diagonal_shortcut():
    sf = [1e-3, -2e-3, 5e-4]
    a = simulate("S4", grade="tactical", seed=4, rate_hz=10, duration_s=5, scale_factor_gyro=sf)
    b = simulate("S4", grade="tactical", seed=4, rate_hz=10, duration_s=5, axis_matrix_gyro=np.diag(sf).tolist())
    np.testing.assert_array_equal(a.slave.w_ib_b_radps, b.slave.w_ib_b_radps)
    np.testing.assert_array_equal(a.slave.f_b_mps2, b.slave.f_b_mps2)
    assert a.truth.params["axis_matrix_gyro"] == np.diag(sf).tolist()


@pytest.mark.parametrize("kwargs, match", [
    (dict(axis_matrix_acc=[[0, 1e-3, 0], [0, 0, 0], [0, 0, 0]]), "symmetric .*gauge"),
    (dict(axis_matrix_gyro=[1e-3] * 5), "6 entries"),
    (dict(axis_matrix_acc="x"), "axis_matrix_acc"),
    (dict(axis_matrix_acc=[0, 0, 0, float("nan"), 0, 0]), "finite"),
    (dict(axis_matrix_acc=[1.5, 0, 0, 0, 0, 0]), "within"),
    (dict(axis_matrix_acc=[1e-3] * 6, scale_factor_acc=1e-3), "not both"),
    (dict(draw_axis_matrices="yes"), "draw_axis_matrices"),
    (dict(flexure_sigma_rad=-1e-3), "flexure_sigma_rad"),
    (dict(flexure_sigma_rad=1e-3, flexure_freq_hz=0), "flexure_freq_hz"),
    (dict(flexure_sigma_rad=1e-3, flexure_damping=-0.1), "flexure_damping"),
    (dict(flexure_sigma_rad=1e-3, misalignment_form="linear"), "exp"),
])
def test_bad_axis_and_flexure_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate("S2", seed=1, rate_hz=5, duration_s=2, **kwargs)


@pytest.mark.slow
@pytest.mark.parametrize("name", [g for g in GRADES if g != "paper"])
def test_draws_have_the_grade_sizes(name):
    """Each of the 12 entries over n draws: the sample variance in its chi-square band
    ((n-1) s^2 / sigma^2 ~ chi2(n-1), two-sided 1e-4 per entry) and the mean within 4.5
    sigma / sqrt(n) (|z| > 4.5: 7e-6 per entry)."""
    n = 1500
    g = GRADES[name]
    draws = {"acc": [], "gyro": []}
    for k in range(n):
        rng_b, rng_a = np.random.default_rng([k, 1]), np.random.default_rng([k, 2])
        sp = sensor_params(name, 100.0, {"draw_axis_matrices": True}, rng_b, rng_a)
        for kind in draws:
            m = sp[f"axis_matrix_{kind}"]
            assert np.array_equal(m, m.T)
            draws[kind].append([m[i, j] for i, j in SYM_ORDER])
    lo, hi = chi2.ppf(0.5e-4, n - 1) / (n - 1), chi2.ppf(1 - 0.5e-4, n - 1) / (n - 1)
    for kind, d in draws.items():
        d = np.array(d)
        sig = g.axis_matrix_sigmas(kind)
        assert np.all(sig > 0)
        ratio = d.var(axis=0, ddof=1) / sig**2
        assert np.all((ratio > lo) & (ratio < hi)), (kind, ratio, lo, hi)
        assert np.all(np.abs(d.mean(axis=0)) < 4.5 * sig / math.sqrt(n)), kind


def test_paper_grade_draws_nothing_and_a_draw_reaches_the_record():
    p = simulate("S2", seed=1, rate_hz=5, duration_s=2, draw_axis_matrices=True)
    assert p.truth.params["axis_matrix_acc"] == np.zeros((3, 3)).tolist()
    kw = dict(grade="consumer", seed=7, rate_hz=10, duration_s=3, draw_axis_matrices=True, **CLEAN)
    a, b = simulate("S4", **kw), simulate("S4", **kw)
    m_a, m_g = np.array(a.truth.params["axis_matrix_acc"]), np.array(a.truth.params["axis_matrix_gyro"])
    assert np.array_equal(m_a, b.truth.params["axis_matrix_acc"])       # the seed fixes the draw
    assert np.all(m_g != 0) and not np.array_equal(m_a, m_g)
    other = simulate("S4", **{**kw, "seed": 8})
    assert not np.array_equal(m_a, other.truth.params["axis_matrix_acc"])
    f, w = a.master.imu.f_b_mps2, a.master.imu.w_ib_b_radps
    np.testing.assert_allclose(a.slave.f_b_mps2, f @ (np.eye(3) + m_a).T, rtol=0, atol=8 * EPS * np.abs(f).max())
    np.testing.assert_allclose(a.slave.w_ib_b_radps, w @ (np.eye(3) + m_g).T, rtol=0, atol=8 * EPS * np.abs(w).max())
    # an explicit matrix replaces its triad's draw; the other triad keeps the same draw
    c = simulate("S4", **{**kw, "axis_matrix_acc": [0.0] * 6})
    assert c.truth.params["axis_matrix_acc"] == np.zeros((3, 3)).tolist()
    assert c.truth.params["axis_matrix_gyro"] == a.truth.params["axis_matrix_gyro"]
    # the draw has its own stream: the biases and noise stay those of the run without it
    d = simulate("S4", grade="consumer", seed=7, rate_hz=10, duration_s=3)
    e = simulate("S4", grade="consumer", seed=7, rate_hz=10, duration_s=3, draw_axis_matrices=True)
    assert d.truth.params["bias_gyro_radps"] == e.truth.params["bias_gyro_radps"]


def test_defaults_unchanged_by_the_new_options_off():
    kw = dict(grade="industrial", seed=5, rate_hz=20, duration_s=3, imu_samples="mean-prev", lever_arm_m=[0.2, 0, 0])
    a = simulate("S3", **kw)
    b = simulate("S3", draw_axis_matrices=False, flexure_sigma_rad=0.0, **kw)
    np.testing.assert_array_equal(a.slave.f_b_mps2, b.slave.f_b_mps2)
    np.testing.assert_array_equal(a.slave.w_ib_b_radps, b.slave.w_ib_b_radps)
    assert a.flexure_rad is None
    assert a.truth.params["flexure_sigma_rad"] == [0.0] * 3
    assert a.truth.params["flexure_freq_hz"] == [FLEXURE_FREQ_HZ] * 3
    assert a.truth.params["flexure_damping"] == [FLEXURE_DAMPING] * 3


# ----------------------------------------------------------------------- flexure

def _van_loan(dt, f_hz, zeta, sigma):
    """An independent discretisation: Van Loan's block exponential (as aligner.estimators.kalman.model.flexure_discrete)."""
    w = 2 * np.pi * f_hz
    q = 4 * zeta * w**3 * sigma**2
    a = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    vl = np.zeros((4, 4))
    vl[:2, :2], vl[:2, 2:], vl[2:, 2:] = -a, np.diag([0.0, q]), a.T
    e = expm(vl * dt)
    phi = e[2:, 2:].T
    return phi, phi @ e[:2, 2:]


@pytest.mark.parametrize("f_hz, zeta", [(2.0, 0.1), (0.5, 1.0), (3.0, 2.5), (10.0, 0.02)])
@pytest.mark.parametrize("dt", [1e-4, 1e-2, 0.3])
def test_flexure_transition_is_van_loan(f_hz, zeta, dt):
    sigma = 1e-3
    phi, qd = flexure_transition(dt, f_hz, zeta, sigma)
    phi_r, qd_r = _van_loan(dt, f_hz, zeta, sigma)
    # phi: entries O(1) (O(omega^2 dt) below the diagonal); expm's and the closed form's
    # rounding, ~1e-13 relative
    np.testing.assert_allclose(phi, phi_r, rtol=1e-10, atol=1e-12 * (2 * np.pi * f_hz) ** 2)
    # qd = P - phi P phi^T against the integral of phi(s) Q phi(s)^T over the step (quad_vec
    # at rtol 1e-12, phi checked above): rounding ~eps P / qd, below 1e-7 for these steps
    w = 2 * np.pi * f_hz
    qc = np.diag([0.0, 4 * zeta * w**3 * sigma**2])
    want = quad_vec(lambda u: flexure_transition(u, f_hz, zeta, sigma)[0] @ qc
                    @ flexure_transition(u, f_hz, zeta, sigma)[0].T, 0.0, dt, epsrel=1e-12)[0]
    np.testing.assert_allclose(qd, want, rtol=1e-7, atol=100 * EPS * (w * sigma) ** 2)
    # the reference's Van Loan exponential agrees where it is well conditioned (its
    # 4x4 exponential mixes e^(+-lambda dt): cancellation ~eps e^(2 |lambda| dt))
    lam = w * (zeta + math.sqrt(abs(zeta * zeta - 1)))
    if math.exp(2 * lam * dt) < 1e6:
        np.testing.assert_allclose(qd, qd_r, rtol=1e-7, atol=100 * EPS * (w * sigma) ** 2)


def _gm2_autocov(tau, sigma, f_hz, zeta):
    """Closed-form autocovariance of the stationary 2nd-order Gauss-Markov theta."""
    w = 2 * np.pi * f_hz
    wd = w * math.sqrt(1 - zeta**2)
    tau = np.abs(tau)
    return sigma**2 * np.exp(-zeta * w * tau) * (np.cos(wd * tau) + zeta * w / wd * np.sin(wd * tau))


@pytest.mark.slow
def test_flexure_stationary_std_and_frequency():
    """theta's sample autocovariance at lags 0 .. half a period against the closed form,
    within 4.5 standard errors (Bartlett: var R^(tau) ~ (1/T) sum_u [R(u)^2 + R(u+tau)
    R(u-tau)] du), pooled over the three axes; stationary from the first sample."""
    sigma, f_hz, zeta, rate, dur = 1e-3, FLEXURE_FREQ_HZ, FLEXURE_DAMPING, 10.0, 1500.0
    sim = simulate("S2", seed=11, rate_hz=rate, duration_s=dur, flexure_sigma_rad=sigma, **CLEAN)
    th = sim.flexure_rad
    n = len(th)
    u = np.arange(-int(20 * rate), int(20 * rate) + 1) / rate       # R decays as exp(-1.26 u)
    for lag_s in (0.0, 0.1, 0.2, 0.3, 0.5):
        k = int(round(lag_s * rate))
        est = np.mean(th[k:] * th[:n - k])               # zero mean known: no mean removed
        r = _gm2_autocov(lag_s, sigma, f_hz, zeta)
        var = np.sum(_gm2_autocov(u, sigma, f_hz, zeta) ** 2
                     + _gm2_autocov(u + lag_s, sigma, f_hz, zeta) * _gm2_autocov(u - lag_s, sigma, f_hz, zeta)) \
            / rate / dur / 3
        assert abs(est - r) < 4.5 * math.sqrt(var), (lag_s, est, r, math.sqrt(var))
    # the first samples are stationary already (a start at 0 would show as a small std)
    first = np.concatenate([sim.flexure_rad[:1]] + [
        simulate("S2", seed=s, rate_hz=rate, duration_s=1, flexure_sigma_rad=sigma, **CLEAN).flexure_rad[:1]
        for s in range(40)])
    ratio = first.var() / sigma**2                        # 123 values: chi2 band at 1e-4
    m = first.size
    assert chi2.ppf(0.5e-4, m) / m < ratio < chi2.ppf(1 - 0.5e-4, m) / m
    # theta' has std omega sigma
    rate_std = sim.flexure_rate_radps.std()
    assert abs(rate_std / (2 * np.pi * f_hz * sigma) - 1) < 0.1     # ~600 correlation times: ~3 % error


@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_flexure_matches_the_reference_formulas(samples):
    """The reference formulas (the Kalman filter's model, derive/kalman.py) f_s = (I +
    M_a) R f, w_s = (I + M_g)(R w + theta'), R = exp(-[theta x]); with the simulator's own
    theta that is its record, the gyro to the J_r - I term (< |theta| |theta'| / 2, and
    at second order in the interval mean)."""
    kw = dict(seed=3, rate_hz=50, duration_s=6, imu_samples=samples, **CLEAN)
    flex = simulate("S3", flexure_sigma_rad=1e-3, axis_matrix_acc=M_A, axis_matrix_gyro=M_G, **kw)
    clean = simulate("S3", **kw)
    th, thd = flex.flexure_rad, flex.flexure_rate_radps
    f, w = clean.slave.f_b_mps2, clean.slave.w_ib_b_radps
    r = Rotation.from_rotvec(-th).as_matrix()
    f_ref = np.einsum("kij,kj->ki", r, f) @ (np.eye(3) + M_A).T
    w_ref = (np.einsum("kij,kj->ki", r, w) + thd) @ (np.eye(3) + M_G).T
    if samples == "instant":
        np.testing.assert_allclose(flex.slave.f_b_mps2, f_ref, rtol=0, atol=16 * EPS * np.abs(f).max())
        jr = np.abs(np.linalg.norm(th, axis=1) * np.linalg.norm(thd, axis=1))[:, None] / 2
        assert np.all(np.abs(flex.slave.w_ib_b_radps - w_ref) <= 1.01 * jr + 16 * EPS * np.abs(w).max())
    else:
        # the mean of R(theta) f against R(mean theta) mean f over a step h: the covariance
        # of theta and f over it, |cov| <= (theta' h)(f' h) / 12 for linear variations
        # (Cauchy-Schwarz), plus the second order (theta' h)^2 |f| / 12; 1.5 for the
        # curvature of both over one step (0.02 s against a 0.5 s flexure period)
        h = 1 / 50
        dth = np.abs(thd).max() * h
        for got, want, x, jr in ((flex.slave.f_b_mps2, f_ref, f, 0.0),
                                 (flex.slave.w_ib_b_radps, w_ref, w,
                                  (np.linalg.norm(th, axis=1) * np.linalg.norm(thd, axis=1)).max() / 2)):
            x_step = np.abs(np.diff(x, axis=0)).max()
            bound = 1.5 * (dth * x_step / 12 + dth**2 * np.abs(x).max() / 12) + 1.01 * jr
            assert np.abs((got - want) @ np.linalg.inv(np.eye(3) + (M_A if jr == 0 else M_G)).T).max() < bound
    # and the flexure really moved the record: by ~sigma g
    assert np.abs(flex.slave.f_b_mps2 - f @ (np.eye(3) + M_A).T).max() > 1e-3


@pytest.mark.slow
def test_flexure_nodes_are_the_motions_quadrature():
    """With a vanishing flexure the flexure path (its own nodes and weights) gives the
    plain path's record to rounding, breakpoints, jitter, lever arm and time offset too."""
    segs = [{"kind": "cruise", "duration_s": 1.013}, {"kind": "turn", "duration_s": 2.0, "dheading_deg": 30},
            {"kind": "roll_sweep", "duration_s": 2.0}]
    kw = dict(seed=1, rate_hz=20, imu_samples="mean-next", lever_arm_m=[0.5, -0.2, 0.1], time_offset_s=0.013,
              misalignment_rad=MU, axis_matrix_gyro=M_G, slave_jitter_s=5e-3, **CLEAN)
    a = simulate(segs, **kw)
    b = simulate(segs, flexure_sigma_rad=1e-300, **kw)
    np.testing.assert_allclose(b.slave.f_b_mps2, a.slave.f_b_mps2, rtol=0, atol=1e-13)
    np.testing.assert_allclose(b.slave.w_ib_b_radps, a.slave.w_ib_b_radps, rtol=0, atol=1e-15)


def test_flexure_stream_is_one_piece():
    kw = dict(grade="tactical", seed=9, rate_hz=20, duration_s=6, imu_samples="mean-prev", flexure_sigma_rad=2e-3,
              draw_axis_matrices=True, drop_slave=2)
    one = simulate("S4", **kw)
    st = simulate_stream("S4", chunk_epochs=7, piece_s=None, **kw)
    parts = list(st.chunks())
    f = np.concatenate([p.slave.f_b_mps2 for p in parts])
    w = np.concatenate([p.slave.w_ib_b_radps for p in parts])
    # the flexure state carried across chunks: what is left is the evaluation's rounding
    np.testing.assert_allclose(f, one.slave.f_b_mps2, rtol=0, atol=1e-13)
    np.testing.assert_allclose(w, one.slave.w_ib_b_radps, rtol=0, atol=1e-15)
    assert st.truth.params["axis_matrix_acc"] == one.truth.params["axis_matrix_acc"]


def test_right_jacobian_is_the_rate_of_the_mounting():
    rng = np.random.default_rng(0)
    for phi in (rng.normal(size=3) * 0.3, rng.normal(size=3) * 1e-6):
        dphi = rng.normal(size=3)
        h = 1e-6
        c = [Rotation.from_rotvec(phi + s * h * dphi).as_matrix() for s in (-1, 1)]
        rdot = (c[1] - c[0]) / (2 * h)
        omega = Rotation.from_rotvec(phi).as_matrix().T @ rdot
        want = right_jacobian(phi) @ dphi
        # central difference: truncation ~h^2, rounding ~eps / h ~ 2e-10
        np.testing.assert_allclose([omega[2, 1], omega[0, 2], omega[1, 0]], want, atol=1e-8)
        assert sym_to_matrix(np.zeros(6)).shape == (3, 3)


def test_grade_sizes_are_the_docs_table():
    """aligner/core/grades.py's axis-matrix sizes are docs/sensor-model.md section 4's table."""
    import pathlib
    import re

    text = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "sensor-model.md").read_text(encoding="utf-8")
    unit = {"ppm": 1e-6, "µrad": 1e-6, "mrad": 1e-3, "%": 1e-2}
    rows = {"navigation": "navigation (HG9900", "tactical": "tactical (HG1700", "industrial": "industrial (STIM300",
            "consumer": "consumer, uncalibrated (MPU-6000", "paper": "paper "}
    for name, start in rows.items():
        line = next(ln for ln in text.splitlines() if ln.startswith("| " + start))
        cells = [c.strip() for c in line.split("|")[2:6]]
        vals = []
        for c in cells:
            m = re.match(r"([0-9.]+)\s*(ppm|µrad|mrad|%)?", c)
            vals.append(float(m.group(1)) * (unit[m.group(2)] if m.group(2) else 1.0))
        g = GRADES[name]
        # the table's decimal numbers against the products written in grades.py: rounding
        np.testing.assert_allclose([*g.axis_sigma_acc, *g.axis_sigma_gyro], vals, rtol=1e-12, err_msg=name)


def test_flexure_defaults_are_the_kalman_filters():
    """One source for the flexure's typical values: the simulator's defaults and, when
    the Kalman filter has flexure settings, theirs are aligner.core.grades' constants."""
    from aligner.core.grades import FLEXURE_SIGMA_RAD
    from aligner.core.settings import KalmanSettings

    sim = simulate("S2", seed=1, rate_hz=5, duration_s=2, flexure_sigma_rad=FLEXURE_SIGMA_RAD)
    assert sim.truth.params["flexure_freq_hz"] == [FLEXURE_FREQ_HZ] * 3
    assert sim.truth.params["flexure_damping"] == [FLEXURE_DAMPING] * 3
    ks = KalmanSettings()
    if not hasattr(ks, "flexure_freq_hz"):
        pytest.skip("KalmanSettings has no flexure settings on this branch")
    assert (ks.flexure_freq_hz, ks.flexure_damping, ks.flexure_sigma_rad) == \
        (FLEXURE_FREQ_HZ, FLEXURE_DAMPING, FLEXURE_SIGMA_RAD)
