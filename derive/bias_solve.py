"""Per-epoch six-equation bias solve (paper eq. 10-11), linear and nonlinear.

Linear (docs/formulation.md section 3): the error equations x' = F x + B b of
derive/error_model.py, rows eps and dv, solved for b. Their B block is blockdiag(C, C),
orthogonal, so b = B6^T (x6' - F6 x) exactly:

    b_g = C^T (eps' + w_in x eps + dw_in)
    b_a = C^T (dv' + f_n x eps + (2 w_ie + w_en) x dv + (2 dw_ie + dw_en) x v - dg)

Nonlinear (no small-angle truncation): with R = exp([eps x]) (Rodrigues), C_hat = R C,
v_hat = v + dv, p_hat = p + dp, the slave integrating its raw samples (w_s, f_s) and the
master the true ones (w_s - b_g, f_s - b_a), the mechanization of derive/earth.py gives

    R' = C_hat' C^T + C_hat C'^T,   dv' = v_hat' - v'

and the residual r(b) = [vee((R'_meas - R'(b)) R^T); dv'_meas - dv'(b)], where
R'_meas = sum_i dR/deps_i eps'_i. The body rate cancels exactly; r is affine in b with
an orthogonal Jacobian A (blockdiag(-C_hat, -C) up to rounding), so the closed form is
b = -A^T r(0) and CasADi's rootfinder on r (generated/python/bias_solve_casadi.py)
converges to the same b.
"""
from __future__ import annotations

import sympy as sp

from . import earth as E
from .codegen import Arg, Family, GenFunction
from .error_model import DP, DV, EPS, F_B, LAT, RPY, W_B, H, V, X, error_jacobians, master_args
from .symbolic import dcm_from_euler, rodrigues, skew, trig_reduce, vec, vee

EPS_DOT, DV_DOT = vec("eps_dot_radps"), vec("dv_dot_mps2")
B_G, B_A = vec("b_gyro_radps"), vec("b_acc_mps2")


def error_args() -> list[Arg]:
    return master_args() + [
        Arg("eps_rad", EPS, "misalignment eps (slave vs master), rad, NED"),
        Arg("dv_mps", DV, "velocity error v_slave - v_master, NED, m/s"),
        Arg("dp", DP, "position error (dL rad, dlon rad, dh m), slave - master"),
        Arg("eps_dot_radps", EPS_DOT, "d eps / dt, rad/s"),
        Arg("dv_dot_mps2", DV_DOT, "d dv / dt, m/s^2"),
    ]


def bias_solve_linear_expr() -> tuple[sp.Matrix, sp.Matrix]:
    """(b_acc, b_gyro) from the linearised equations."""
    f, b = error_jacobians()
    f6, b6 = f[:6, :], b[:6, :]
    assert trig_reduce(b6.T * b6, list(RPY)) == sp.eye(6), "B6 must be orthogonal"
    xdot6 = sp.Matrix([*EPS_DOT, *DV_DOT])
    sol = b6.T * (xdot6 - f6 * X)  # (b_g, b_a)
    return sol[3:, :], sol[:3, :]


def bias_residual_nonlinear_expr() -> sp.Matrix:
    """r(b) = measured minus predicted (R' R^T as a vector, dv'), 6 entries, affine in b."""
    c = dcm_from_euler(RPY)
    r_rot, _ = rodrigues(EPS)
    lat_hat, h_hat, v_hat = LAT + DP[0], H + DP[2], V + DV
    # R and the rates in n as placeholders while the rotation products are reduced
    r_sym = sp.Matrix(3, 3, list(vec("r", 9)))
    w_in_sym, w_in_hat_sym = vec("w_in"), vec("w_in_hat")
    c_hat = r_sym * c
    c_hat_dot = c_hat * skew(W_B) - skew(w_in_hat_sym) * c_hat           # slave, raw w_s
    c_dot = c * skew(W_B - B_G) - skew(w_in_sym) * c                    # master, true rate
    r_dot_pred = trig_reduce(c_hat_dot * c.T + c_hat * c_dot.T, list(RPY))
    assert not r_dot_pred.has(*W_B), "body rate must cancel"
    r_dot_meas = sp.zeros(3, 3)
    for i in range(3):
        r_dot_meas += r_rot.diff(EPS[i]) * EPS_DOT[i]
    subs = dict(zip(r_sym, r_rot))
    subs.update(zip(w_in_sym, E.earth_rate(LAT) + E.transport_rate(LAT, H, V)))
    subs.update(zip(w_in_hat_sym, E.earth_rate(lat_hat) + E.transport_rate(lat_hat, h_hat, v_hat)))
    r_g = vee((r_dot_meas - r_dot_pred.xreplace(subs)) * r_rot.T)
    dv_pred = (E.velocity_rate(r_rot * c, F_B, lat_hat, h_hat, v_hat)
               - E.velocity_rate(c, F_B - B_A, LAT, H, V))
    r_a = DV_DOT - dv_pred
    return sp.Matrix([*r_g, *r_a])


def bias_solve_nonlinear_expr() -> tuple[sp.Matrix, sp.Matrix]:
    r = bias_residual_nonlinear_expr()
    unknowns = sp.Matrix([*B_G, *B_A])
    a = r.jacobian(unknowns)
    assert not a.has(*unknowns), "residual must be affine in the biases"
    r0 = r.xreplace({u: 0 for u in unknowns})
    sol = -a.T * r0  # A is orthogonal (tests/test_derive_bias_solve.py checks A^T A = I)
    return sol[3:, :], sol[:3, :]


SIN_RPY, COS_RPY = vec("sin_rpy"), vec("cos_rpy")
SIN_LAT, COS_LAT = sp.symbols("sin_lat cos_lat", real=True)


def with_master_trig(expr: sp.Matrix) -> sp.Matrix:
    """expr with the sines and cosines of the master's Euler angles and latitude as
    inputs (tan L = sin L / cos L): a caller that has them (the C runtime computes them
    once per epoch for the misalignment) computes no trigonometry of them again. The
    slave's latitude L + dL keeps its own sine and cosine (and its tangent is their ratio)."""
    lat_hat = LAT + DP[0]
    subs = {sp.tan(LAT): SIN_LAT / COS_LAT, sp.sin(LAT): SIN_LAT, sp.cos(LAT): COS_LAT,
            sp.tan(lat_hat): sp.sin(lat_hat) / sp.cos(lat_hat)}
    for i in range(3):
        subs[sp.sin(RPY[i])] = SIN_RPY[i]
        subs[sp.cos(RPY[i])] = COS_RPY[i]
    out = expr.xreplace(subs)
    assert not out.has(*RPY), "the master's angles must enter through their sines and cosines only"
    return out


def trig_args() -> list[Arg]:
    """error_args with the master's angles given by their sines and cosines (with_master_trig)."""
    return [Arg("sin_rpy", SIN_RPY, "sin of the master's roll, pitch, yaw"),
            Arg("cos_rpy", COS_RPY, "cos of the master's roll, pitch, yaw"),
            Arg("sin_lat", SIN_LAT, "sin of the master's latitude"),
            Arg("cos_lat", COS_LAT, "cos of the master's latitude")] + error_args()[1:]


def bias_solve() -> Family:
    acc_l, gyro_l = bias_solve_linear_expr()
    acc_n, gyro_n = bias_solve_nonlinear_expr()
    out = lambda a, g: [Arg("b_acc_mps2", a, "accelerometer bias, body, m/s^2"),
                        Arg("b_gyro_radps", g, "gyro bias, body, rad/s")]
    return Family(
        name="bias_solve",
        doc="Per-epoch bias solve (paper eq. 10-11): linear closed form, nonlinear closed form and residual.",
        notes=["", "f_b_mps2 is the slave's measured specific force; errors are slave minus master."],
        casadi=True,
        functions=[
            GenFunction("bias_solve_linear", "Biases from the first-order error equations.",
                        error_args(), out(acc_l, gyro_l)),
            GenFunction("bias_solve_nonlinear", "Biases from the error equations without small-angle truncation.",
                        error_args(), out(acc_n, gyro_n)),
            GenFunction("bias_solve_nonlinear_trig",
                        "bias_solve_nonlinear with the master's angles and latitude given by their sines and cosines.",
                        trig_args(), out(with_master_trig(acc_n), with_master_trig(gyro_n))),
            GenFunction("bias_residual_nonlinear",
                        "Residual (rotation rate 3, velocity rate 3) of the nonlinear equations at a bias guess.",
                        error_args() + [Arg("b_gyro_guess_radps", B_G, "gyro bias guess, rad/s"),
                                        Arg("b_acc_guess_mps2", B_A, "accelerometer bias guess, m/s^2")],
                        [Arg("residual", bias_residual_nonlinear_expr(), "r(b): 3 rad/s, 3 m/s^2")]),
        ],
    )
