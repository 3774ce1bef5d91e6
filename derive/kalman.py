"""Error-state Kalman filter model for transfer alignment (Kain & Cloutier; PSINS-style),
one state with optional blocks (as PX4's EKF2 derivation declares one State and the
filter removes the blocks it does not estimate).

State, 39 entries, block by block (STATE_BLOCKS; biases accelerometer first, as
everywhere in aligner):

    core      eps rad NED, dv m/s NED, dp = (dL rad, dlon rad, dh m),
              b_a m/s^2 body, b_g rad/s body                                     15
    options   mu rad body (MISALIGNMENT), lever arm r m body (LEVER_ARM),
              the diagonals of M_a, M_g (SCALE_FACTOR), their off-diagonal
              entries xy, xz, yz (AXIS_MISALIGNMENT), the flexure angle theta rad
              body and its rate theta' rad/s (FLEXURE)                        + 24

M_a, M_g are symmetric (the gauge of docs/sensor-model.md section 2), six entries each in
aligner.estimators.segments.SYM_ORDER (xx, yy, zz, xy, xz, yz). The filter keeps the core and the
options its settings ask for (OPTIONS: each names the blocks it adds); the layout of
every configuration (offsets of each block in the reduced state, its size) is generated
from STATE_BLOCKS and OPTIONS into generated/python/kalman_state.py and
generated/c/aligner_kalman_state.h, which both filters import instead of raw indices.
Removing a block is exact: the removed states are constants held at zero (their F rows
are zero), or the flexure, whose two blocks are removed together and whose rows touch
only each other; tests/test_derive_kalman.py derives the model again with the blocks
deleted (state_rates(options)) and checks it against the rows and columns of the one F.

eps, dv, dp are the slave INS's errors against the master, exactly as in
derive/error_model.py (slave minus master; C_hat = exp([eps x]) C). The slave INS is
initialised from the master's attitude (docs/formulation.md section 1), so it carries the
master's body axes and the mounting misalignment mu enters through the sensors, not the
attitude. Sensor model (docs/sensor-model.md section 1, plus flexure):

    f_s = (I + M_a) C_sb f_b + b_a,     w_s = (I + M_g) w_sb + b_g,
    C_sb = exp(-[(mu + theta) x]),

w_sb the angular rate of the slave's frame in its own axes. With the slave frame at
C_s^n = C C_bs, C_bs = C_sb^T = exp([(mu + theta) x]), its rate follows from
[w_sb x] = C_s^n^T (C_s^n)' = C_bs^T [w_b x] C_bs + C_bs^T C_bs' -- derived here
symbolically along the ray t (theta(tau) a function of time, C_bs = I + t [(mu+theta) x]):

    w_sb = w_b - (mu + theta) x w_b + theta' + O(t^2)

so the slave gyro sees the flexure rate theta' besides the rotated body rate. The lever
arm r (slave IMU minus master reference point, body axes) enters through the
measurements instead: the slave senses the specific force of its own point, so the
errors eps, dv, dp are taken relative to the slave point's true state (v_s = v + C (w_eb
x r), p_s = p + C r in NED metres) and F is unchanged; the master measures its own point.
The time offset is not a state.

Dynamics (continuous, x' = F x + G w). F is NOT re-derived here: the 9 navigation rows
are derive/error_model.py's linearised_error_rates() (its symbolic t-derivative of the
perturbed mechanization), with its bias inputs replaced by the slave's effective sensor
errors, the t-derivatives at 0 of w_s - w_b and f_s - f_b along the ray:

    b_g -> b_g - mu x w_b - theta x w_b + theta' + M_g w_b,
    b_a -> b_a - mu x f_b - theta x f_b + M_a f_b,

then F = d x'/d x by sympy's jacobian. The signs follow from the biases' columns (C =
C_b^n for both, with C_hat = exp([eps x]) C): eps' gets +C (M_g w_b) and +C theta', dv'
gets +C (M_a f_b). b_g, b_a, mu, r, M_a, M_g are constants (rows zero) up to an optional
bias random walk on b_a, b_g. The flexure, per axis, is a second-order Gauss-Markov
process (a damped oscillator driven by white noise u of PSD q_flex):

    theta'' = -2 zeta omega theta' - omega^2 theta + u

omega = 2 pi f_flex (rad/s), zeta the damping ratio; the stationary variance of theta is
q_flex / (4 zeta omega^3), so q_flex = 4 zeta omega^3 sigma_theta^2. Noise input G
(39 x 15): w = (n_a m/s^2, n_g rad/s, bias random-walk drivers u_a, u_g, flexure driver
u_flex), w white with PSD diag(q); the sensor noise enters exactly where the biases do
(G[:9, :6] = d x'/d b), the drivers integrate into b_g, b_a and theta'.

Measurements (z = h(x) + v, slave minus master; H = dh/dx at x = 0, 3 x 39):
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
The axis matrices and the flexure have no columns in H: the slave INS is not told about
the flexure, it integrates w_s, so theta enters the attitude measurement only through
eps (over a short interval with the body steady, eps follows +C theta); M_a, M_g act
through the sensors.

Discretisation over one step dt with F, Qc = G diag(q) G^T held constant (the filters,
aligner.estimators.kalman.model.series_discretise and c/aligner_kf_cov.c, evaluate it on the states kept): the
truncated series (the Van Loan integrals expanded in dt)

    Phi = I + F dt + (F dt)^2 / 2                             local error O(dt^3)
    Qd  = Qc dt + (F Qc + Qc F^T) dt^2 / 2                    local error O(dt^3)

(the first omitted terms are F^3 dt^3/6 and (F^2 Qc + 2 F Qc F^T + Qc F^T2) dt^3/6; the
product of the steps over a record of length T then differs from exp(F T) by
O(T |F|^3 dt^2). tests/test_derive_kalman.py measures the local order against expm and
Van Loan's block exponential. The filter evaluates F at each step's midpoint, which
keeps the time-varying case second order too.) The flexure's block A = [[0, 1],
[-omega^2, -2 zeta omega]] is discretised exactly instead (Phi = expm(A dt), Qd by Van
Loan's block exponential: its omega dt is not small).
"""
from __future__ import annotations

import sympy as sp

from .codegen import Arg, Family, GenFunction, StateLayout
from .earth import earth_rate, radii, transport_rate
from .error_model import B_A, B_G, DP, DV, EPS, F_B, LAT, RPY, W_B, H, V, linearised_error_rates, master_args
from .misalignment import D_RPY, RPY_M, misalignment_first_order_expr
from .symbolic import dcm_from_euler, skew, trig_reduce, vec, vee

MU = vec("mu_rad")
LEVER = vec("r_lever_m")
#: the symmetric entries' order (aligner.estimators.segments.SYM_ORDER): the diagonal first
SYM_ORDER = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
M_ACC = vec("m_acc", 6)
M_GYRO = vec("m_gyro", 6)
THETA = vec("theta_flex_rad")
THETA_DOT = vec("theta_flex_dot_radps")
#: the state, block by block: (name, symbols, unit and frame, what it is)
STATE_BLOCKS = (
    ("EPS", EPS, "rad, NED", "misalignment of the slave INS (C_hat = exp([eps x]) C)"),
    ("DV", DV, "m/s, NED", "velocity error, slave minus master"),
    ("DP", DP, "rad, rad, m", "position error (dlat, dlon, dh), slave minus master"),
    ("B_A", B_A, "m/s^2, body", "accelerometer bias"),
    ("B_G", B_G, "rad/s, body", "gyro bias"),
    ("MU", MU, "rad, body", "mounting misalignment (C_sb = exp(-[mu x]))"),
    ("LEVER", LEVER, "m, body", "lever arm, slave IMU minus the master's reference point"),
    ("M_A_SCALE", M_ACC[:3, :], "1, xx yy zz", "accelerometer scale factors, M_a's diagonal (f_s = (I + M_a) C_sb f + b_a)"),
    ("M_A_CROSS", M_ACC[3:, :], "1, xy xz yz", "accelerometer axis misalignment, M_a's symmetric off-diagonal entries"),
    ("M_G_SCALE", M_GYRO[:3, :], "1, xx yy zz", "gyro scale factors, M_g's diagonal (w_s = (I + M_g) w_sb + b_g)"),
    ("M_G_CROSS", M_GYRO[3:, :], "1, xy xz yz", "gyro axis misalignment, M_g's symmetric off-diagonal entries"),
    ("THETA", THETA, "rad, body", "flexure angle (C_sb = exp(-[(mu + theta) x]))"),
    ("THETA_DOT", THETA_DOT, "rad/s, body", "flexure rate (the slave gyro sees it)"),
)
#: blocks that span several of STATE_BLOCKS (consecutive): name -> (first, last)
STATE_GROUPS = (("M_A", ("M_A_SCALE", "M_A_CROSS")), ("M_G", ("M_G_SCALE", "M_G_CROSS")))
#: the blocks every configuration keeps
CORE = ("EPS", "DV", "DP", "B_A", "B_G")
#: the optional blocks, by the option (a settings flag) that adds them; a configuration
#: is a set of options, numbered by the bit mask sum(2^i) over OPTIONS' order
OPTIONS = (
    ("MISALIGNMENT", ("MU",), "estimate_misalignment"),
    ("LEVER_ARM", ("LEVER",), "estimate_lever_arm"),
    ("SCALE_FACTOR", ("M_A_SCALE", "M_G_SCALE"), "estimate_scale_factor"),
    ("AXIS_MISALIGNMENT", ("M_A_CROSS", "M_G_CROSS"), "estimate_axis_misalignment"),
    ("FLEXURE", ("THETA", "THETA_DOT"), "flexure = 'gauss-markov'"),
)
#: configurations named for the code that uses them (options each keeps)
NAMED_CONFIGS = (("BASE", ()), ("WITH_MISALIGNMENT", ("MISALIGNMENT",)),
                 ("WITH_LEVER_ARM", ("MISALIGNMENT", "LEVER_ARM")))
#: the noise vector w, block by block (same form)
NOISE_BLOCKS = (
    ("N_ACC", vec("n_acc"), "m/s^2", "accelerometer white noise (PSD VRW^2)"),
    ("N_GYRO", vec("n_gyro"), "rad/s", "gyro white noise (PSD ARW^2)"),
    ("U_ACC", vec("u_acc"), "m/s^3", "accelerometer bias random-walk driver"),
    ("U_GYRO", vec("u_gyro"), "rad/s^2", "gyro bias random-walk driver"),
    ("U_FLEX", vec("u_flex"), "rad/s^2", "flexure driver (PSD q_flex = 4 zeta omega^3 sigma^2)"),
)
STATE = sp.Matrix([s for _, sym, _, _ in STATE_BLOCKS for s in sym])   # 39
N_STATE = len(STATE)
NOISE = sp.Matrix([s for _, sym, _, _ in NOISE_BLOCKS for s in sym])   # 15
OMEGA = vec("flex_omega_radps")
ZETA = vec("flex_zeta")

STATE_DOC = ("x = (eps rad NED, dv m/s NED, dL rad, dlon rad, dh m, b_acc m/s^2 body, b_gyro rad/s body, "
             "mu rad body, lever arm r m body, m_acc (6), m_gyro (6), theta rad body, theta' rad/s body)")


def blocks_of(options=None) -> tuple[str, ...]:
    """The names of the blocks a configuration keeps, in state order (None: all)."""
    if options is None:
        return tuple(name for name, _, _, _ in STATE_BLOCKS)
    unknown = set(options) - {o for o, _, _ in OPTIONS}
    assert not unknown, f"no such option {sorted(unknown)}"
    kept = set(CORE).union(*[blocks for o, blocks, _ in OPTIONS if o in options])
    return tuple(name for name, _, _, _ in STATE_BLOCKS if name in kept)


def state_of(options=None) -> sp.Matrix:
    """The state vector of a configuration (module docstring), its blocks in state order."""
    sym = {name: s for name, s, _, _ in STATE_BLOCKS}
    return sp.Matrix([s for name in blocks_of(options) for s in sym[name]])


def sym_matrix(v) -> sp.Matrix:
    """The symmetric 3x3 matrix of six SYM_ORDER entries."""
    m = sp.zeros(3, 3)
    for k, (i, j) in enumerate(SYM_ORDER):
        m[i, j] = m[j, i] = v[k]
    return m


def slave_rate_first_order() -> sp.Matrix:
    """w_sb - w_b to first order along the ray t (module docstring), with theta' as THETA_DOT."""
    t, tau = sp.symbols("t tau", real=True)
    th = sp.Matrix([sp.Function(f"theta_{i}", real=True)(tau) for i in range(3)])
    c_bs = sp.eye(3) + t * skew(MU + th)           # exp(t [(mu + theta) x]) to first order in t
    # [w_sb x] = C_bs^T [w_b x] C_bs + C_bs^T dC_bs/dtau (mu constant)
    m = c_bs.T * skew(W_B) * c_bs + c_bs.T * c_bs.diff(tau)
    w_sb = vee(m)
    dw = w_sb.diff(t).subs(t, 0)
    dw = dw.xreplace({th[i].diff(tau): THETA_DOT[i] for i in range(3)}).xreplace(
        {th[i]: THETA[i] for i in range(3)})
    assert sp.simplify(vee(m.subs(t, 0)) - W_B) == sp.zeros(3, 1)
    return sp.expand(dw)


def state_rates(options=None) -> sp.Matrix:
    """x' of a configuration (options: a tuple of OPTIONS names, None: every block) as a
    linear expression in its state and NOISE. A removed block is deleted from the model
    the way PX4's derivation deletes one: its symbols are zero and its rows are gone.

    The navigation rows come from error_model.linearised_error_rates() with the slave's
    effective sensor error substituted for its bias input (see the module docstring)."""
    kept = blocks_of(options)
    removed = {s: 0 for name, sym, _, _ in STATE_BLOCKS if name not in kept for s in sym}
    t = sp.Symbol("t", real=True)
    dw = slave_rate_first_order() + sym_matrix(M_GYRO) * W_B     # M_g (w_b + O(t)) at first order
    c_sb = sp.eye(3) - t * skew(MU + THETA)                       # exp(-t [(mu + theta) x]), first order in t
    f_s = (sp.eye(3) + t * sym_matrix(M_ACC)) * c_sb * F_B
    df = f_s.diff(t).subs(t, 0)                                   # -(mu + theta) x f_b + M_a f_b
    n_a, n_g, u_a, u_g, u_flex = (sym for _, sym, _, _ in NOISE_BLOCKS)
    nav = linearised_error_rates()
    sub = {B_G[i]: B_G[i] + dw[i] + n_g[i] for i in range(3)}
    sub.update({B_A[i]: B_A[i] + df[i] + n_a[i] for i in range(3)})
    nav = nav.xreplace(sub)
    theta_ddot = sp.Matrix([-2 * ZETA[i] * OMEGA[i] * THETA_DOT[i] - OMEGA[i] ** 2 * THETA[i] + u_flex[i]
                            for i in range(3)])
    zero = sp.zeros(3, 1)
    rates = {"EPS": nav[0:3, :], "DV": nav[3:6, :], "DP": nav[6:9, :], "B_A": u_a, "B_G": u_g,
             "MU": zero, "LEVER": zero, "M_A_SCALE": zero, "M_A_CROSS": zero, "M_G_SCALE": zero,
             "M_G_CROSS": zero, "THETA": THETA_DOT, "THETA_DOT": theta_ddot}
    return sp.Matrix([r for name in kept for r in rates[name]]).xreplace(removed)


def jacobians(options=None) -> tuple[sp.Matrix, sp.Matrix]:
    """F (n x n) = dx'/dx and G (n x 15) = dx'/dw of a configuration (39 x 39 and 39 x 15
    for every block)."""
    rates = state_rates(options)
    state = state_of(options)
    f = rates.jacobian(state)
    g = rates.jacobian(NOISE)
    assert not f.has(*STATE, *NOISE) and not g.has(*STATE, *NOISE), "model must be linear"
    # the bias/noise columns carry C = C_b^n: reduce the rotation products exactly
    f = sp.Matrix(f)
    f[:, 9:] = trig_reduce(f[:, 9:], list(RPY))
    return f, trig_reduce(g, list(RPY))


def measurement_jacobians() -> tuple[dict[str, sp.Matrix], sp.Expr]:
    """H (3 x 39) of each measurement, as d h / d x at x = 0 of its function h; and det M
    of the Euler form's map (module docstring)."""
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
    """The layout of STATE and NOISE (names, offsets, sizes) and of every configuration
    (OPTIONS) for generated/."""
    return StateLayout(
        name="kalman_state",
        doc="Layout of the Kalman filter's error state x and noise w (derive/kalman.py STATE_BLOCKS), "
            "and of every configuration of its optional blocks (OPTIONS).",
        blocks=[(n, len(sym), unit, what, [str(s) for s in sym]) for n, sym, unit, what in STATE_BLOCKS],
        sizes=[(name, blocks_of(opts)) for name, opts in NAMED_CONFIGS],
        noise=[(n, len(sym), unit, what, [str(s) for s in sym]) for n, sym, unit, what in NOISE_BLOCKS],
        groups=[(name, first, last) for name, (first, last) in STATE_GROUPS],
        core=list(CORE),
        options=[(name, list(blocks), flag) for name, blocks, flag in OPTIONS])


def kalman() -> Family:
    f, g = jacobians()
    hs, det = measurement_jacobians()
    nav_in = master_args() + [Arg("w_ib_b_radps", W_B, "angular rate w_ib^b, body, rad/s")]
    flex_in = [Arg("flex_omega_radps", OMEGA, "flexure natural frequency per body axis, rad/s"),
               Arg("flex_zeta", ZETA, "flexure damping ratio per body axis")]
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
        doc="Error-state Kalman filter model for transfer alignment: F, G and H over the one 39-state layout.",
        notes=["", STATE_DOC + ";",
               "w = (n_acc, n_gyro, bias random-walk drivers acc, gyro, flexure driver); errors are slave minus master.",
               "F's navigation rows are derive/error_model.py's linearisation (see derive/kalman.py);",
               "a configuration keeps the core and its options' blocks (generated kalman_state layout)."],
        layout=state_layout(),
        functions=[
            GenFunction("kalman_jacobians",
                        "Continuous error dynamics x' = F x + G w over every block "
                        "(derive/kalman.py:jacobians()).",
                        nav_in + flex_in, [Arg("F", f, "d x'/d x, 39x39"), Arg("G", g, "d x'/d w, 39x15")]),
            GenFunction("kalman_measurement_jacobians",
                        "Measurement Jacobians H (3x39 each) at x = 0 "
                        "(derive/kalman.py:measurement_jacobians()).",
                        [Arg("rpy_master_rad", RPY, "master roll, pitch, yaw, rad (ZYX)"),
                         Arg("v_ned_mps", V, "master velocity, NED, m/s"),
                         Arg("lat_rad", LAT, "master latitude, rad"),
                         Arg("h_m", H, "master height, m"),
                         Arg("w_ib_b_radps", W_B, "angular rate w_ib^b, body, rad/s")],
                        [Arg(k, v, h_doc[k]) for k, v in hs.items()]),
        ],
    )
