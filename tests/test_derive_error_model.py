"""The linearised error equations (paper eq. 6-9): equal to docs/formulation.md section 3's
closed forms, and they predict a nonlinear slave-minus-master simulation to second order."""
from __future__ import annotations

import mpmath
import numpy as np
import pytest
import sympy as sp
from aligner.generated import earth as gen_earth
from aligner.generated import error_model as gen_em
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from derive import earth as E
from derive.error_model import B_A, B_G, DP, DV, EPS, F_B, LAT, RPY, H, V, X, error_jacobians
from derive.symbolic import CONSTANT_VALUES, dcm_from_euler


def closed_form_rates() -> sp.Matrix:
    """docs/formulation.md section 3 written out, with dw_ie, dw_en, dg and the position-rate
    perturbation from the partial derivatives of the Earth model (the page says they
    'follow from the position and velocity errors')."""
    c = dcm_from_euler(RPY)
    w_ie, w_en = E.earth_rate(LAT), E.transport_rate(LAT, H, V)
    w_in = w_ie + w_en
    d = lambda expr: expr.diff(LAT) * DP[0] + expr.diff(H) * DP[2] + sum(
        (expr.diff(V[i]) * DV[i] for i in range(3)), sp.zeros(*expr.shape))
    dw_ie, dw_en = d(w_ie), d(w_en)
    dg = d(E.gravity_vector(LAT, H))
    f_n = c * F_B
    eps_dot = c * B_G - (dw_ie + dw_en) - w_in.cross(EPS)
    dv_dot = c * B_A - f_n.cross(EPS) - (2 * w_ie + w_en).cross(DV) - (2 * dw_ie + dw_en).cross(V) + dg
    rn, re = E.radii(LAT)
    dl = DV[0] / (rn + H) - V[0] / (rn + H) ** 2 * (rn.diff(LAT) * DP[0] + DP[2])
    q = (re + H) * sp.cos(LAT)
    dlon = DV[1] / q - V[1] / q**2 * (q.diff(LAT) * DP[0] + sp.cos(LAT) * DP[2])
    dh = -DV[2]
    return sp.Matrix([*eps_dot, *dv_dot, dl, dlon, dh])


@pytest.mark.slow
def test_linearisation_equals_closed_forms():
    """F and B from derive/ (linearised, reduced) against the closed forms, in 30-digit
    arithmetic at 100 random states: agreement to 1e-25 relative means the two are the
    same expression (a wrong term would show at O(1))."""
    f, b = error_jacobians()
    closed = closed_form_rates()
    f_c, b_c = closed.jacobian(X), closed.jacobian(sp.Matrix([*B_G, *B_A]))
    args = [*RPY, *V, LAT, H, *F_B]
    num = sp.lambdify(args, [(f - f_c).xreplace(CONSTANT_VALUES), (b - b_c).xreplace(CONSTANT_VALUES),
                             f.xreplace(CONSTANT_VALUES)], modules="mpmath")
    mpmath.mp.dps = 40
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(100):
        vals = [*rng.uniform([-3, -1.4, -3], [3, 1.4, 3]), *rng.uniform(-250, 250, 3),
                rng.uniform(-1.3, 1.3), rng.uniform(-400, 12000), *rng.uniform(-30, 30, 3)]
        df, db, fm = num(*[mpmath.mpf(float(x)) for x in vals])
        scale = max(abs(x) for x in fm)
        worst = max(worst, max(abs(x) for x in df) / scale, max(abs(x) for x in db))
    assert worst < 1e-25, worst


def test_bias_input_is_blockdiag_dcm():
    """B's eps and dv rows are blockdiag(C, C) symbolically; position rows have no bias."""
    _, b = error_jacobians()
    c = dcm_from_euler(RPY)
    assert b[:3, :3] == c and b[3:6, 3:] == c
    assert b[:3, 3:] == sp.zeros(3) and b[3:6, :3] == sp.zeros(3) and b[6:, :] == sp.zeros(3, 6)


# ------------------------------------------------------------------- nonlinear simulation

T_END = 30.0
LAT0, H0 = np.deg2rad(35.7), 1000.0


def _imu(t):
    """A smooth, manoeuvring master IMU (body axes): accelerating, climbing, weaving."""
    f = np.array([2.0 + 0.3 * np.sin(0.4 * t), 0.2 * np.cos(0.3 * t), -9.8 + 0.3 * np.sin(0.5 * t)])
    w = np.array([0.05 * np.sin(0.5 * t), 0.02 * np.cos(0.3 * t), 0.03 * np.sin(0.2 * t) + 0.01])
    return f, w


def _nav_rates(c, v, p, f, w):
    c_dot, v_dot, p_dot = gen_earth.mechanization_rates(c, v, p[0], p[2], f, w)
    return c_dot.ravel(), v_dot, p_dot


def _simulate(b_acc, b_gyro):
    """Master, slave (biased) and linear error model integrated side by side."""
    c0 = Rotation.from_euler("ZYX", [0.7, 0.05, 0.1]).as_matrix()
    v0 = np.array([50.0, 10.0, -1.0])
    p0 = np.array([LAT0, np.deg2rad(51.4), H0])
    bias = np.concatenate([b_gyro, b_acc])

    def rhs(t, y):
        f, w = _imu(t)
        c, v, p = y[:9].reshape(3, 3), y[9:12], y[12:15]
        cs, vs, ps = y[15:24].reshape(3, 3), y[24:27], y[27:30]
        x = y[30:39]
        m = _nav_rates(c, v, p, f, w)
        s = _nav_rates(cs, vs, ps, f + b_acc, w + b_gyro)
        rpy = Rotation.from_matrix(c).as_euler("ZYX")[::-1]
        fm, bm = gen_em.error_model_jacobians(rpy, v, p[0], p[2], f)
        return np.concatenate([*m, *s, fm @ x + bm @ bias])

    y0 = np.concatenate([c0.ravel(), v0, p0, c0.ravel(), v0, p0, np.zeros(9)])
    t_eval = np.linspace(0, T_END, 61)
    sol = solve_ivp(rhs, (0, T_END), y0, method="DOP853", t_eval=t_eval, rtol=1e-12, atol=1e-14)
    assert sol.success
    y = sol.y.T
    c, cs = y[:, :9].reshape(-1, 3, 3), y[:, 15:24].reshape(-1, 3, 3)
    eps = Rotation.from_matrix(cs @ np.swapaxes(c, 1, 2)).as_rotvec()
    actual = np.column_stack([eps, y[:, 24:27] - y[:, 9:12], y[:, 27:30] - y[:, 12:15]])
    linear = y[:, 30:39].copy()
    # dL, dlon in metres (north, east), so that the dp block weighs all three axes
    rn, re = gen_earth.earth_radii(LAT0)
    to_m = np.array([rn + H0, (re + H0) * np.cos(LAT0)])
    actual[:, 6:8] *= to_m
    linear[:, 6:8] *= to_m
    return actual, linear


@pytest.mark.slow
def test_linear_model_predicts_nonlinear_errors_to_second_order():
    """Slave with biases 1e-3 m/s^2 and 1e-5 rad/s against the master over 30 s: the
    linear model's prediction misses the nonlinear errors by a residual that is second
    order in the errors, so halving the biases divides it by four. The ratio is 4 up to
    third-order terms, relative size ~ the errors themselves (<1e-2 here): 3.6..4.4.
    Integration error (rtol 1e-12) is orders below the residuals."""
    b_acc = np.array([1e-3, -1e-3, 1e-3])
    b_gyro = np.array([1e-5, -1e-5, 1e-5])
    blocks = {"eps": slice(0, 3), "dv": slice(3, 6), "dp": slice(6, 9)}
    res = {}
    for k in (1.0, 0.5):
        actual, linear = _simulate(k * b_acc, k * b_gyro)
        for name, sl in blocks.items():  # (dp: north m, east m, height m)
            err = np.max(np.abs(actual[:, sl] - linear[:, sl]))
            size = np.max(np.abs(actual[:, sl]))
            res[(name, k)] = (err, size)
            print(f"biases x{k}: {name}: residual {err:.3e}, error size {size:.3e}, relative {err / size:.2e}")
    for name in blocks:
        (e1, s1), (e2, _) = res[(name, 1.0)], res[(name, 0.5)]
        assert e1 / s1 < 2e-2, f"{name}: linear model misses by {e1 / s1:.1e} of the error itself"
        assert 3.6 < e1 / e2 < 4.4, f"{name}: halving the biases divided the residual by {e1 / e2:.2f}"
