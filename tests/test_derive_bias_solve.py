"""Per-epoch bias solve (paper eq. 10-11): errors synthesised from known biases give them
back, closed form and CasADi rootfinder alike."""
from __future__ import annotations

import casadi as ca
import numpy as np
from aligner.generated import bias_solve as gen_bs
from aligner.generated import bias_solve_casadi as gen_bs_ca
from aligner.generated import earth as gen_earth
from aligner.generated import error_model as gen_em
from scipy.spatial.transform import Rotation

from aligner.core.rotations import dcm_from_euler

N = 50


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _jl_inv(phi):
    """Inverse left Jacobian of SO(3): d eps/dt = J_l(eps)^-1 w for R = exp([eps x]), R' R^T = [w x]."""
    t = np.linalg.norm(phi)
    k = _skew(phi)
    return np.eye(3) - 0.5 * k + (1 / t**2 - (1 + np.cos(t)) / (2 * t * np.sin(t))) * k @ k


def _states(rng):
    """Random master state, IMU, error state and biases (industrial/consumer-sized biases,
    so that the rate cancellations below stay well above rounding)."""
    for _ in range(N):
        yield dict(
            rpy=rng.uniform([-3, -1.3, -3], [3, 1.3, 3]), v=rng.uniform(-250, 250, 3),
            lat=rng.uniform(-1.3, 1.3), h=rng.uniform(-400, 12000),
            f=rng.uniform(-30, 30, 3), w=rng.uniform(-0.5, 0.5, 3),
            eps=rng.uniform(-0.05, 0.05, 3), dv=rng.uniform(-2, 2, 3),
            dp=np.array([*rng.uniform(-1e-4, 1e-4, 2), rng.uniform(-50, 50)]),
            b_g=rng.uniform(1e-4, 1e-3, 3) * rng.choice([-1, 1], 3),
            b_a=rng.uniform(1e-2, 0.5, 3) * rng.choice([-1, 1], 3),
        )


def _forward_nonlinear(s):
    """eps', dv' of a slave integrating raw samples (f + b_a, w + b_g) from C_hat =
    exp([eps x]) C, v + dv, p + dp, against the master: both from the generated
    mechanization, eps' through the inverse left Jacobian. Independent of derive/bias_solve."""
    c = dcm_from_euler(s["rpy"])
    c_hat = Rotation.from_rotvec(s["eps"]).as_matrix() @ c
    p_hat = np.array([s["lat"], 0, s["h"]]) + s["dp"]
    c_dot, v_dot, _ = gen_earth.mechanization_rates(c, s["v"], s["lat"], s["h"], s["f"], s["w"])
    ch_dot, vh_dot, _ = gen_earth.mechanization_rates(c_hat, s["v"] + s["dv"], p_hat[0], p_hat[2],
                                                      s["f"] + s["b_a"], s["w"] + s["b_g"])
    r_dot = ch_dot @ c.T + c_hat @ c_dot.T
    r = c_hat @ c.T
    om = r_dot @ r.T
    w_n = np.array([om[2, 1] - om[1, 2], om[0, 2] - om[2, 0], om[1, 0] - om[0, 1]]) / 2
    return _jl_inv(s["eps"]) @ w_n, vh_dot - v_dot


def _args(s, eps_dot, dv_dot):
    return (s["rpy"], s["v"], s["lat"], s["h"], s["f"] + s["b_a"], s["eps"], s["dv"], s["dp"], eps_dot, dv_dot)


def test_linear_round_trip():
    """x' = F x + B b from the generated error model, solved back: 1e-10 relative (the solve
    is B^T (x' - F x) with B orthogonal; rounding of F x ~ 1e-16 of 30 m/s^2 terms)."""
    rng = np.random.default_rng(5)
    for s in _states(rng):
        f_b = s["f"] + s["b_a"]
        fm, bm = gen_em.error_model_jacobians(s["rpy"], s["v"], s["lat"], s["h"], f_b)
        x = np.concatenate([s["eps"], s["dv"], s["dp"]])
        xdot = fm @ x + bm @ np.concatenate([s["b_g"], s["b_a"]])
        b_a, b_g = gen_bs.bias_solve_linear(s["rpy"], s["v"], s["lat"], s["h"], f_b, s["eps"], s["dv"],
                                            s["dp"], xdot[:3], xdot[3:6])
        assert np.allclose(b_a, s["b_a"], rtol=1e-10, atol=0)
        assert np.allclose(b_g, s["b_g"], rtol=1e-10, atol=0)


def test_nonlinear_closed_form_round_trip():
    """Nonlinear forward model -> bias_solve_nonlinear: 1e-10 relative. The eps' synthesis
    cancels rates of |w| <= 0.5 rad/s down to biases >= 1e-4 rad/s: rounding ~ 1e-12 relative."""
    rng = np.random.default_rng(6)
    for s in _states(rng):
        eps_dot, dv_dot = _forward_nonlinear(s)
        b_a, b_g = gen_bs.bias_solve_nonlinear(*_args(s, eps_dot, dv_dot))
        assert np.allclose(b_a, s["b_a"], rtol=1e-10, atol=0), (b_a, s["b_a"])
        assert np.allclose(b_g, s["b_g"], rtol=1e-10, atol=0), (b_g, s["b_g"])


def _rootfinder():
    b = ca.SX.sym("b", 6)
    p = ca.SX.sym("p", 3 + 3 + 1 + 1 + 3 + 3 + 3 + 3 + 3 + 3)
    parts = ca.vertsplit(p, [0, 3, 6, 7, 8, 11, 14, 17, 20, 23, 26])
    args = [parts[0], parts[1], parts[2], parts[3], parts[4], parts[5], parts[6], parts[7], parts[8], parts[9]]
    r = gen_bs_ca.bias_residual_nonlinear(*args, b[:3], b[3:])
    g = ca.Function("g", [b, p], [r])
    return ca.rootfinder("bias_root", "newton", g, {"abstol": 1e-15, "max_iter": 20})


def test_rootfinder_round_trip_and_agrees_with_closed_form():
    """CasADi's Newton rootfinder on the generated nonlinear residual, from b = 0, returns
    the biases to 1e-10 relative and the closed form's to 1e-12 (the residual is affine:
    one Newton step, then rounding)."""
    rf = _rootfinder()
    rng = np.random.default_rng(8)
    for s in _states(rng):
        eps_dot, dv_dot = _forward_nonlinear(s)
        args = _args(s, eps_dot, dv_dot)
        p = np.concatenate([np.ravel(a) for a in args])
        b = np.array(rf(np.zeros(6), p)).ravel()
        b_a, b_g = gen_bs.bias_solve_nonlinear(*args)
        assert np.allclose(b[:3], s["b_g"], rtol=1e-10, atol=0)
        assert np.allclose(b[3:], s["b_a"], rtol=1e-10, atol=0)
        assert np.allclose(b[:3], b_g, rtol=1e-12, atol=0) and np.allclose(b[3:], b_a, rtol=1e-12, atol=0)


def test_residual_is_affine_with_orthogonal_jacobian():
    """What the closed form b = -A^T r(0) relies on: A = dr/db orthogonal. Columns by unit
    steps (exact for an affine map up to rounding of ~30 m/s^2 terms: 1e-13)."""
    rng = np.random.default_rng(9)
    for s in list(_states(rng))[:10]:
        eps_dot, dv_dot = _forward_nonlinear(s)
        args = _args(s, eps_dot, dv_dot)
        r0 = gen_bs.bias_residual_nonlinear(*args, np.zeros(3), np.zeros(3))
        cols = []
        for i in range(6):
            e = np.zeros(6)
            e[i] = 1.0
            cols.append(gen_bs.bias_residual_nonlinear(*args, e[:3], e[3:]) - r0)
        a = np.column_stack(cols)
        assert np.max(np.abs(a.T @ a - np.eye(6))) < 1e-12
        r_half = gen_bs.bias_residual_nonlinear(*args, np.full(3, 0.5), np.full(3, 0.5))
        assert np.allclose(r_half, r0 + a @ np.full(6, 0.5), rtol=0, atol=1e-12)
