"""Error-state Kalman filter model for transfer alignment (Kain & Cloutier; PSINS-style).

State, 21 entries, PSINS-style (the filter keeps the first 15 and, when estimated, the
mounting misalignment mu and the lever arm r):

    x = (eps rad NED, dv m/s NED, dp = (dL rad, dlon rad, dh m),
         b_a m/s^2 body, b_g rad/s body, mu rad body, r m body)

(biases accelerometer first, as everywhere in aligner). The layout (names, slices, the
15/18/21 sizes) is generated from STATE_BLOCKS below into generated/python/kalman_state.py
and generated/c/aligner_kalman_state.h, which the filters import instead of raw indices.

eps, dv, dp are the slave INS's errors against the master, exactly as in
derive/error_model.py (slave minus master; C_hat = exp([eps x]) C). The slave INS is
initialised from the master's attitude (docs/formulation.md section 1), so it carries the
master's body axes and the mounting misalignment mu enters through the sensors, not the
attitude: the slave measures w_s = C_sb w_b + b_g, f_s = C_sb f_b + b_a with
C_sb = exp(-[mu x]) = I - [mu x] + O(mu^2). The lever arm r (slave IMU minus master
reference point, body axes) enters through the measurements instead: the slave senses
the specific force of its own point, so the errors eps, dv, dp are taken relative to the
slave point's true state (v_s = v + C (w_eb x r), p_s = p + C r in NED metres) and F is
unchanged; the master measures its own point. The time offset is not a state.

Dynamics (continuous, x' = F x + G w). F is NOT re-derived here: the 9 navigation rows
are derive/error_model.py's linearised_error_rates() (its symbolic t-derivative of the
perturbed mechanization), with its bias inputs replaced by the slave's effective sensor
errors, linearised along the same ray t:

    b_g -> b_g + d/dt|0 [C_sb(t mu) w_b] = b_g - mu x w_b,
    b_a -> b_a + d/dt|0 [C_sb(t mu) f_b] = b_a - mu x f_b,

then F = d x'/d x by sympy's jacobian. b_g, b_a, mu, r are constants (rows zero) up to
an optional bias random walk on b_a, b_g. Noise input G (21 x 12): w = (n_a m/s^2, n_g rad/s, bias
random-walk drivers u_a, u_g), w white with PSD diag(q); the sensor noise enters exactly
where the biases do (G[:9, :6] = d x'/d b), the drivers integrate into b_g, b_a.

Measurements (z = h(x) + v, slave minus master; H = dh/dx at x = 0):
  velocity  z = v_hat - v = dv + C (w_eb x r) + v x dtheta,  w_eb = w_ib - C^T w_ie,
            dtheta = w_en(C r): the slave point's local-level frame is turned by the
            transport rate with the velocity replaced by the displacement C r (1.6e-7 rad
            per m: 8e-6 m/s at 50 m/s, not negligible against 1e-5 m/s measurements); W is the
            matrix of that map, dtheta = W C r
                                                      H = [0 I 0 ... C [w_eb x] + [v x] W C]
  attitude  z = vee(log(C_hat C^T)) (derive/misalignment.py's exact eps): with
            C_hat = exp([eps x]) (I - [dtheta x]) C this is eps - dtheta; mu does not
            enter (the slave INS carries the master's axes, see above)
                                                      H = [I 0 ... -W C]
  attitude, Euler form  z = rpy_hat - rpy (wrapped): the inverse of the first-order
            misalignment map eps = M(rpy) d of derive/misalignment.py, H = [M^-1 0 ...]
            (M^-1 by the adjugate; det M = cos(pitch))
  position  z = local-level displacement in metres, NED:
            ((R_N + h) dL, (R_E + h) cos L dlon, -dh) + C r       H = [0 0 D 0 ... C]

Discretisation over one step dt with F, Qc = G diag(q) G^T held constant: the truncated
series (the Van Loan integrals expanded in dt)

    Phi = I + F dt + (F dt)^2 / 2                             local error O(dt^3)
    Qd  = Qc dt + (F Qc + Qc F^T) dt^2 / 2                    local error O(dt^3)

(the first omitted terms are F^3 dt^3/6 and (F^2 Qc + 2 F Qc F^T + Qc F^T2) dt^3/6; the
product of the steps over a record of length T then differs from exp(F T) by
O(T |F|^3 dt^2). tests/test_derive_kalman.py measures the local order against expm and
Van Loan's block exponential. The filter evaluates F at each step's midpoint, which
keeps the time-varying case second order too.)
"""
from __future__ import annotations

import sympy as sp

from .codegen import Arg, Family, GenFunction, StateLayout
from .earth import earth_rate, radii, transport_rate
from .error_model import B_A, B_G, DP, DV, EPS, F_B, LAT, RPY, W_B, H, V, linearised_error_rates, master_args
from .misalignment import D_RPY, RPY_M, misalignment_first_order_expr
from .symbolic import dcm_from_euler, skew, trig_reduce, vec

#: the state, block by block: (name, symbols, unit and frame, what it is); the base
#: filter keeps the first five blocks (15 states), + mu (18), + lever arm (21)
STATE_BLOCKS = (
    ("EPS", EPS, "rad, NED", "misalignment of the slave INS (C_hat = exp([eps x]) C)"),
    ("DV", DV, "m/s, NED", "velocity error, slave minus master"),
    ("DP", DP, "rad, rad, m", "position error (dlat, dlon, dh), slave minus master"),
    ("B_A", B_A, "m/s^2, body", "accelerometer bias"),
    ("B_G", B_G, "rad/s, body", "gyro bias"),
    ("MU", vec("mu_rad"), "rad, body", "mounting misalignment (C_sb = exp(-[mu x]))"),
    ("LEVER", vec("r_lever_m"), "m, body", "lever arm, slave IMU minus the master's reference point"),
)
#: the state sizes the filter runs with: the blocks each keeps
STATE_SIZES = (("BASE", ("EPS", "DV", "DP", "B_A", "B_G")),
               ("WITH_MISALIGNMENT", ("EPS", "DV", "DP", "B_A", "B_G", "MU")),
               ("FULL", ("EPS", "DV", "DP", "B_A", "B_G", "MU", "LEVER")))
#: the noise vector w, block by block (same form)
NOISE_BLOCKS = (
    ("N_ACC", vec("n_acc"), "m/s^2", "accelerometer white noise (PSD VRW^2)"),
    ("N_GYRO", vec("n_gyro"), "rad/s", "gyro white noise (PSD ARW^2)"),
    ("U_ACC", vec("u_acc"), "m/s^3", "accelerometer bias random-walk driver"),
    ("U_GYRO", vec("u_gyro"), "rad/s^2", "gyro bias random-walk driver"),
)
MU = STATE_BLOCKS[5][1]
LEVER = STATE_BLOCKS[6][1]
STATE = sp.Matrix([s for _, sym, _, _ in STATE_BLOCKS for s in sym])   # 21
N_STATE = len(STATE)
NOISE = sp.Matrix([s for _, sym, _, _ in NOISE_BLOCKS for s in sym])   # 12
Q_PSD = vec("q_psd", 12)
DT = sp.Symbol("dt_s", positive=True)

STATE_DOC = ("x = (eps rad NED, dv m/s NED, dL rad, dlon rad, dh m, b_acc m/s^2 body, "
             "b_gyro rad/s body, mu rad body, lever arm r m body)")


def state_rates() -> sp.Matrix:
    """x' (21) as a linear expression in STATE and NOISE.

    The navigation rows come from error_model.linearised_error_rates() with the slave's
    effective sensor error substituted for its bias input (see the module docstring)."""
    t = sp.Symbol("t", real=True)
    c_sb = sp.eye(3) - t * skew(MU)  # exp(-t [mu x]) to first order in t: same t-derivative at 0
    dw = (c_sb * W_B).diff(t).subs(t, 0)   # -mu x w_b
    df = (c_sb * F_B).diff(t).subs(t, 0)   # -mu x f_b
    n_a, n_g, u_a, u_g = (sym for _, sym, _, _ in NOISE_BLOCKS)
    nav = linearised_error_rates()
    sub = {B_G[i]: B_G[i] + dw[i] + n_g[i] for i in range(3)}
    sub.update({B_A[i]: B_A[i] + df[i] + n_a[i] for i in range(3)})
    nav = nav.xreplace(sub)
    rates = {"EPS": nav[0:3, :], "DV": nav[3:6, :], "DP": nav[6:9, :], "B_A": u_a, "B_G": u_g,
             "MU": sp.zeros(3, 1), "LEVER": sp.zeros(3, 1)}
    return sp.Matrix([r for name, _, _, _ in STATE_BLOCKS for r in rates[name]])


def jacobians() -> tuple[sp.Matrix, sp.Matrix]:
    """F (21x21) = dx'/dx and G (21x12) = dx'/dw."""
    rates = state_rates()
    f = rates.jacobian(STATE)
    g = rates.jacobian(NOISE)
    assert not f.has(*STATE, *NOISE) and not g.has(*STATE, *NOISE), "model must be linear"
    # the bias/noise columns carry C = C_b^n: reduce the rotation products exactly
    f = sp.Matrix(f)
    f[:, 9:] = trig_reduce(f[:, 9:], list(RPY))
    return f, trig_reduce(g, list(RPY))


def discretise(f: sp.Matrix, g: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
    """(Phi, Qd) by the truncated series of the module docstring (second order in dt)."""
    fdt = f * DT
    phi = sp.eye(N_STATE) + fdt + fdt * fdt / 2
    qc = g * sp.diag(*Q_PSD) * g.T
    fq = f * qc
    qd = qc * DT + (fq + fq.T) * DT**2 / 2
    return phi, qd


def measurement_jacobians() -> dict[str, sp.Matrix]:
    """H (3 x 21) of each measurement, as d h / d x at x = 0 of its function h."""
    zero = {s: 0 for s in STATE}
    out = {}
    c = dcm_from_euler(RPY)
    # the slave point is displaced by C r (NED, m); its local-level frame is turned against
    # the master's by dtheta = w_en(displacement) (the transport rate with the velocity
    # replaced by the displacement), so its components of any vector differ by -dtheta x
    w_eb = W_B - c.T * earth_rate(LAT)
    dtheta = transport_rate(LAT, H, c * LEVER)
    # velocity: h(x) = (v_s + dv) - v, v_s = (I - [dtheta x]) (v + C (w_eb x r)) in the
    # slave's frame; to first order in r
    h_v = sp.Matrix(DV) + c * w_eb.cross(LEVER) - dtheta.cross(V)
    out["H_velocity"] = trig_reduce(h_v.jacobian(STATE), list(RPY))
    # attitude: C_slave = exp([eps x]) (I - [dtheta x]) C, so h(x) = eps - dtheta to first order
    h_a = sp.Matrix(EPS) - dtheta
    out["H_attitude"] = trig_reduce(h_a.jacobian(STATE), list(RPY))
    # attitude, Euler difference: d = M^-1 eps + O(eps^2), M = d eps / d d (first order)
    m = misalignment_first_order_expr().jacobian(D_RPY).xreplace(dict(zip(RPY_M, RPY)))
    det = trig_reduce(m.det(), list(RPY))
    m_inv = trig_reduce(m.adjugate(), list(RPY)) / det
    h_e = m_inv * h_a
    out["H_attitude_euler"] = h_e.jacobian(STATE).xreplace(zero)
    # position in metres, NED, about the master's position
    rn, re = radii(LAT)
    h_p = sp.Matrix([(rn + H) * DP[0], (re + H) * sp.cos(LAT) * DP[1], -DP[2]]) + c * LEVER
    out["H_position"] = h_p.jacobian(STATE)
    return out, det


def state_layout() -> StateLayout:
    """The layout of STATE and NOISE (names, offsets, sizes) for generated/."""
    return StateLayout(
        name="kalman_state",
        doc="Layout of the Kalman filter's error state x and noise w (derive/kalman.py STATE_BLOCKS).",
        blocks=[(n, len(sym), unit, what, [str(s) for s in sym]) for n, sym, unit, what in STATE_BLOCKS],
        sizes=list(STATE_SIZES),
        noise=[(n, len(sym), unit, what, [str(s) for s in sym]) for n, sym, unit, what in NOISE_BLOCKS])


def kalman() -> Family:
    f, g = jacobians()
    phi, qd = discretise(f, g)
    hs, det = measurement_jacobians()
    nav_in = master_args() + [Arg("w_ib_b_radps", W_B, "angular rate w_ib^b, body, rad/s")]
    q_in = [Arg("dt_s", DT, "step, s"),
            Arg("q_psd", Q_PSD, "PSD of w: VRW^2 (m^2/s^3) x3, ARW^2 (rad^2/s) x3, "
                "acc bias RW^2 (m^2/s^5) x3, gyro bias RW^2 (rad^2/s^3) x3")]
    h_doc = {
        "H_velocity": "velocity matching, z = v_slave - v_master (m/s, NED)",
        "H_attitude": "attitude matching, z = eps = vee(log(C_slave C_master^T)) (rad, NED)",
        "H_attitude_euler": "attitude matching, z = rpy_slave - rpy_master wrapped (rad); "
                            "singular at pitch = +-90 deg (det = cos pitch)",
        "H_position": "position matching, z = ((R_N+h) dL, (R_E+h) cos L dlon, -dh) (m, NED)",
    }
    return Family(
        name="kalman",
        source="derive/kalman.py:kalman()",
        doc="Error-state Kalman filter model for transfer alignment: F, G, Phi, Qd and H.",
        notes=["", STATE_DOC + ";",
               "w = (n_acc, n_gyro, bias random-walk drivers acc, gyro); errors are slave minus master.",
               "F's navigation rows are derive/error_model.py's linearisation (see derive/kalman.py)."],
        layout=state_layout(),
        functions=[
            GenFunction("kalman_jacobians",
                        "Continuous error dynamics x' = F x + G w (derive/kalman.py:jacobians()).",
                        nav_in, [Arg("F", f, "d x'/d x, 21x21"), Arg("G", g, "d x'/d w, 21x12")]),
            GenFunction("kalman_discrete",
                        "Phi = I + F dt + (F dt)^2/2, Qd = Qc dt + (F Qc + Qc F^T) dt^2/2, "
                        "Qc = G diag(q) G^T (derive/kalman.py:discretise()).",
                        nav_in + q_in,
                        [Arg("Phi", phi, "transition matrix over dt, 21x21"),
                         Arg("Qd", qd, "discrete process noise covariance over dt, 21x21")]),
            GenFunction("kalman_measurement_jacobians",
                        "Measurement Jacobians H (3x21 each) at x = 0 "
                        "(derive/kalman.py:measurement_jacobians()).",
                        [Arg("rpy_master_rad", RPY, "master roll, pitch, yaw, rad (ZYX)"),
                         Arg("v_ned_mps", V, "master velocity, NED, m/s"),
                         Arg("lat_rad", LAT, "master latitude, rad"),
                         Arg("h_m", H, "master height, m"),
                         Arg("w_ib_b_radps", W_B, "angular rate w_ib^b, body, rad/s")],
                        [Arg(k, v, h_doc[k]) for k, v in hs.items()]),
        ],
    )
