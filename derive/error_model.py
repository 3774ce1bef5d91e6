"""Navigation error equations by symbolic linearisation of the mechanization (paper eq. 6-9).

The slave's computed state is the master's perturbed along a ray t:

    C_hat = (I + t [eps x]) C,  v_hat = v + t dv,  (L, lon, h)_hat = (L, lon, h) + t dp,
    w_hat = w_ib + t b_g,  f_hat = f + t b_a,

both run through the same mechanization (derive/earth.py). The error rates are the
t-derivatives at t = 0:

    eps' = vee( d/dt|0 [ C_hat' C^T + C_hat C'^T ] )        (d/dt of C_hat C^T = I + t [eps x])
    dv'  = d/dt|0 v_hat',    dp' = d/dt|0 p_hat'

and F = d(eps', dv', dp')/d(eps, dv, dp), B = d(...)/d(b_g, b_a). Rotation products are
reduced exactly (trig_reduce: cos^2 + sin^2 = 1 for roll, pitch, yaw), so F and B come out
in closed form; tests/test_derive_error_model.py shows they equal docs/formulation.md section 3.
State order: eps (rad, NED), dv (m/s, NED), dp = (dL rad, dlon rad, dh m).
"""
from __future__ import annotations

from functools import lru_cache

import sympy as sp

from . import earth as E
from .codegen import Arg, Family, GenFunction
from .symbolic import dcm_from_euler, skew, trig_reduce, vec, vee

RPY = sp.Matrix(sp.symbols("phi theta psi", real=True))
V = vec("v_ned_mps")
LAT, H = E.LAT, E.H
F_B = vec("f_b_mps2")
W_B = vec("w_ib_b_radps")  # cancels: the error rates do not depend on the body rate
EPS, DV, DP = vec("eps_rad"), vec("dv_mps"), vec("dp")
B_G, B_A = vec("b_gyro_radps"), vec("b_acc_mps2")
X = sp.Matrix([*EPS, *DV, *DP])
BIAS = sp.Matrix([*B_G, *B_A])


@lru_cache(maxsize=None)
def linearised_error_rates() -> sp.Matrix:
    """(eps', dv', dp') to first order, as a linear expression in X and BIAS."""
    t = sp.Symbol("t", real=True)
    c = dcm_from_euler(RPY)
    c_hat = (sp.eye(3) + t * skew(EPS)) * c
    v_hat = V + t * DV
    lat_hat, h_hat = LAT + t * DP[0], H + t * DP[2]

    # The attitude part is reduced with w_in and its perturbation held as placeholder
    # symbols (a polynomial problem in sin/cos of roll, pitch, yaw only), then substituted.
    w_in = E.earth_rate(LAT) + E.transport_rate(LAT, H, V)
    w_in_hat = E.earth_rate(lat_hat) + E.transport_rate(lat_hat, h_hat, v_hat)
    dw_in = w_in_hat.diff(t).subs(t, 0)
    w_sym, dw_sym = vec("w_in"), vec("dw_in")
    c_dot = c * skew(W_B) - skew(w_sym) * c
    c_hat_dot = c_hat * skew(W_B + t * B_G) - skew(w_sym + t * dw_sym) * c_hat
    m = c_hat_dot * c.T + c_hat * c_dot.T
    eps_dot = trig_reduce(vee(m.diff(t).subs(t, 0)), list(RPY))
    assert not eps_dot.has(*W_B), "body rate must cancel from the attitude error"
    eps_dot = eps_dot.xreplace(dict(zip(w_sym, w_in))).xreplace(dict(zip(dw_sym, dw_in)))

    v_hat_dot = E.velocity_rate(c_hat, F_B + t * B_A, lat_hat, h_hat, v_hat)
    dv_dot = v_hat_dot.diff(t).subs(t, 0)

    p_hat_dot = E.position_rate(lat_hat, h_hat, v_hat)
    dp_dot = p_hat_dot.diff(t).subs(t, 0)
    return sp.Matrix([*eps_dot, *dv_dot, *dp_dot])


def error_jacobians() -> tuple[sp.Matrix, sp.Matrix]:
    """F (9x9) and B (9x6): x' = F x + B [b_g; b_a]."""
    rates = linearised_error_rates()
    f = rates.jacobian(X)
    b = rates.jacobian(BIAS)
    # linear: nothing of X or BIAS may remain in the coefficients
    assert not f.has(*X, *BIAS) and not b.has(*X, *BIAS)
    return f, trig_reduce(b, list(RPY))


def master_args() -> list[Arg]:
    return [
        Arg("rpy_master_rad", RPY, "master roll, pitch, yaw, rad (ZYX)"),
        Arg("v_ned_mps", V, "master velocity, NED, m/s"),
        Arg("lat_rad", LAT, "master latitude, rad"),
        Arg("h_m", H, "master height, m"),
        Arg("f_b_mps2", F_B, "specific force, body, m/s^2"),
    ]


def error_model() -> Family:
    f, b = error_jacobians()
    return Family(
        name="error_model",
        doc="Linearised NED navigation error equations x' = F x + B b (paper eq. 6-9).",
        notes=["", "x = (eps rad, dv m/s, dL rad, dlon rad, dh m), b = (b_gyro rad/s, b_acc m/s^2);",
               "errors are slave minus master, eps as in derive/misalignment.py."],
        functions=[
            GenFunction("error_model_jacobians", "F and B of the linearised error equations.",
                        master_args(),
                        [Arg("F", f, "d x'/d x, 9x9"), Arg("B", b, "d x'/d b, 9x6")]),
        ],
    )
