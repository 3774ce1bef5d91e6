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
an orthogonal Jacobian A (blockdiag(-C_hat, -C) up to rounding), so b = -A^T r(0), and
CasADi's rootfinder on r (generated/python/bias_solve_casadi.py) converges to the same b.
The generated solve is that root written with its terms kept apart
(bias_solve_nonlinear_closed_expr: R, the right Jacobian of SO(3), the two Earth-rate
sets), a few hundred operations where the expanded -A^T r(0) was several times more.
"""
from __future__ import annotations

import sympy as sp
from sympy.core.parameters import distribute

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


#: t^2 = |eps|^2 below which the rotation's coefficients take their Taylor series through
#: t^8: the first omitted term is below 3e-18 of its coefficient there (t^10 / 11! of
#: sin t / t, t^10 / 13! of (1 - sin t / t) / t^2), under double rounding
SERIES_T2 = sp.Float("1e-2")
#: |dL| below which sin and cos of the slave's latitude offset take their series through
#: dL^5 (first omitted term dL^7 / 7!: below 2e-25 relative); a latitude error of 1e-3 rad
#: is 6 km, far beyond any alignment the runtime accepts
SERIES_DLAT = sp.Float("1e-3")


def _series_coefficients(t2) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """(sin t / t, (1 - cos t) / t^2, (1 - sin t / t) / t^2) of t^2 = |eps|^2, each with its
    Taylor series below SERIES_T2 (no cancellation, no libm call for the usual small eps)."""
    t = sp.sqrt(t2)
    small = sp.StrictLessThan(t2, SERIES_T2)

    def series(first: int) -> sp.Expr:
        """sum_j (-t2)^j / (first + 2 j)!, j = 0..4, nested (Horner: no powers of t2). Built
        without sympy's distribution of a number over a sum, so that t2 stays one term (the
        generated code's one |eps|^2, not each rational times each square)."""
        with distribute(False):
            out = sp.Integer(1)
            for j in range(4, 1, -1):
                k = first + 2 * j
                out = 1 - t2 * out / (k * (k - 1))
            c0 = sp.Rational(1, sp.factorial(first))
            return c0 - c0 / ((first + 1) * (first + 2)) * t2 * out

    a = sp.Piecewise((series(1), small), (sp.sin(t) / t, True))
    b = sp.Piecewise((series(2), small), (2 * sp.sin(t / 2) ** 2 / t2, True))
    # (1 - a) / t2 through a itself: the exact branch's sine is then evaluated only in a's
    # branch (a common sin(t) would be computed by every call, small eps or not)
    c = sp.Piecewise((series(3), small), ((1 - a) / t2, True))
    return a, b, c


def _offset_trig(lat, d) -> tuple[sp.Expr, sp.Expr]:
    """(sin, cos) of lat + d by the angle sum, d's own with their series below SERIES_DLAT."""
    small = sp.StrictLessThan(sp.Abs(d), SERIES_DLAT)
    d2 = d**2
    sd = sp.Piecewise((d - d * d2 * (1 - d2 / 20) / 6, small), (sp.sin(d), True))
    cd = sp.Piecewise((1 - d2 * (1 - d2 / 12) / 2, small), (sp.cos(d), True))
    return sp.sin(lat) * cd + sp.cos(lat) * sd, sp.cos(lat) * cd - sp.sin(lat) * sd


def bias_solve_nonlinear_closed_expr() -> tuple[sp.Matrix, sp.Matrix]:
    """(b_acc, b_gyro): the root of bias_residual_nonlinear_expr in closed form, its terms
    kept apart (no derivative of Rodrigues' formula is expanded). With E = [eps x],
    R = I + a E + b E^2 (Rodrigues), the right Jacobian J_r = R^T J_l = I - b E + c E^2
    (R^T vee(R' R^T) = J_r eps'), w_in = w_ie + w_en and ^ at the slave's position,
    r_g(b) = 0 and r_a(b) = 0 are

        b_g = C^T (J_r eps' - w_in + R^T w_in^)
        b_a = C^T (dv' - (R - I) C f + (2 w_ie^ + w_en^) x v^ - (2 w_ie + w_en) x v - g^ + g)

    (the residual's R' R^T = [R C b_g x] + [R w_in x] - [w_in^ x]; its dv' is affine in b_a
    through C b_a). tests/test_derive_bias_solve.py checks it against the residual."""
    c = dcm_from_euler(RPY)
    a, b, cj = _series_coefficients((EPS.T * EPS)[0])
    e = skew(EPS)
    lat_hat, h_hat, v_hat = LAT + DP[0], H + DP[2], V + DV
    s_hat, c_hat = _offset_trig(LAT, DP[0])
    hat_trig = {sp.sin(lat_hat): s_hat, sp.cos(lat_hat): c_hat, sp.tan(lat_hat): s_hat / c_hat,
                sp.tan(LAT): sp.sin(LAT) / sp.cos(LAT)}
    w_ie, w_en = E.earth_rate(LAT), E.transport_rate(LAT, H, V).xreplace(hat_trig)
    w_ie_h = E.earth_rate(lat_hat).xreplace(hat_trig)
    w_en_h = E.transport_rate(lat_hat, h_hat, v_hat).xreplace(hat_trig)
    g, g_h = E.gravity(LAT, H), E.gravity(lat_hat, h_hat).xreplace(hat_trig)
    # E^2 x as E (E x) (a cross product of a cross product, its inner one shared with the
    # first-order term) and R^T w_in^'s and J_r eps''s terms in b together:
    # J_r eps' + R^T w_in^ = eps' + w_in^ - a E w_in^ + b E (E w_in^ - eps') + c E (E eps')
    w_in_h = w_ie_h + w_en_h
    e_w, e_eps_dot = e * w_in_h, e * EPS_DOT
    b_g = c.T * (EPS_DOT - (w_ie + w_en) + w_in_h - a * e_w + b * (e * e_w - e_eps_dot) + cj * (e * e_eps_dot))
    f_n = c * F_B
    e_f = e * f_n
    r_f = a * e_f + b * (e * e_f)
    cor_h = (2 * w_ie_h + w_en_h).cross(v_hat)
    cor = (2 * w_ie + w_en).cross(V)
    b_a = c.T * (DV_DOT - r_f + cor_h - cor - sp.Matrix([0, 0, g_h - g]))
    return b_a, b_g


SIN_RPY, COS_RPY = vec("sin_rpy"), vec("cos_rpy")
SIN_LAT, COS_LAT = sp.symbols("sin_lat cos_lat", real=True)


def with_master_trig(expr: sp.Matrix) -> sp.Matrix:
    """expr with the sines and cosines of the master's Euler angles and latitude as
    inputs (tan L = sin L / cos L): a caller that has them (the C runtime computes them
    once per epoch for the misalignment) computes no trigonometry of them again. The
    slave's latitude L + dL keeps its own sine and cosine (and its tangent is their ratio);
    in the closed form it is the angle sum of L and dL, so L itself is not an input."""
    lat_hat = LAT + DP[0]
    subs = {sp.tan(LAT): SIN_LAT / COS_LAT, sp.sin(LAT): SIN_LAT, sp.cos(LAT): COS_LAT,
            sp.tan(lat_hat): sp.sin(lat_hat) / sp.cos(lat_hat)}
    for i in range(3):
        subs[sp.sin(RPY[i])] = SIN_RPY[i]
        subs[sp.cos(RPY[i])] = COS_RPY[i]
    out = expr.xreplace(subs)
    assert not out.has(*RPY, LAT), "the master's angles must enter through their sines and cosines only"
    return out


def trig_args() -> list[Arg]:
    """error_args with the master's angles given by their sines and cosines (with_master_trig)."""
    return [Arg("sin_rpy", SIN_RPY, "sin of the master's roll, pitch, yaw"),
            Arg("cos_rpy", COS_RPY, "cos of the master's roll, pitch, yaw"),
            Arg("sin_lat", SIN_LAT, "sin of the master's latitude"),
            Arg("cos_lat", COS_LAT, "cos of the master's latitude")] + [
                a for a in error_args()[1:] if a.name != "lat_rad"]


def bias_solve() -> Family:
    acc_l, gyro_l = bias_solve_linear_expr()
    acc_n, gyro_n = bias_solve_nonlinear_closed_expr()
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
