"""The one Kalman family of derive/kalman.py (39 states, optional blocks) against the
nonlinear equations it linearises, and its generated layout.

F: central finite differences of the slave-minus-master error rates computed from the
full nonlinear mechanization (aligner.core.earth.mechanization_rates, the generated WGS-84
model) for a slave whose state is the master's perturbed by x and whose sensors follow
docs/formulation.md section 1 and docs/sensor-model.md (f_s = (I + M_a) C_sb f + b_a, w_s =
(I + M_g) w_sb + b_g) with the exact C_sb = expm(-[(mu + theta) x]).
The axis matrices and the flexure also against a side-by-side nonlinear simulation (a
master and a flexing slave INS integrated through the full mechanization): halving M and
theta divides the linear model's miss by four.
Deleting a block (derive.kalman.state_rates(options), as PX4's derivation removes one)
leaves the rows and columns of the one generated F: the 15- and 21-state models are that
F's upper-left blocks.
H: central differences of each measurement function (log map, Euler angles, ECEF
displacement) at x = 0. Phi, Qd (aligner.estimators.kalman.model.series_discretise, the runtime's): against
scipy's expm / Van Loan's block exponential.
"""
from __future__ import annotations

import functools

import aligner.generated.kalman as gen
import aligner.generated.kalman_state as S
import numpy as np
import pytest
import sympy as sp
from aligner.generated import earth as gen_earth
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from aligner.core import earth
from aligner.core.misalignment import misalignment
from aligner.core.rotations import dcm_from_euler, wrap_pi
from aligner.estimators.kalman.model import series_discretise
from derive import kalman as dk

N_POINTS = 12
EPS_MACH = np.finfo(float).eps

#: central-difference step per state entry. Central differences cancel the even terms, so
#: the truncation error is h^2 |g'''| / 6 relative to h |g'|. With the nonlinearity scale of
#: each entry (1 rad for angles and latitude, through sin/cos and the exponential map;
#: v itself for velocity, where the rates are at most quadratic in v so the third
#: derivative vanishes; the ellipsoid radius for height; biases enter affinely) the
#: steps below put truncation at <= 1e-8 relative. Rounding: the rates are differences of
#: slave and master rates of size M (up to ~30 m/s^2, ~3 rad/s); their rounding
#: (a few ulp of M) divided by 2h is the `floor` of the test, kept below 1e-6 of the
#: entries by choosing h as large as truncation allows.
STEPS = np.empty(S.N_STATE)
STEPS[S.EPS], STEPS[S.DV], STEPS[S.DP] = 1e-4, 1.0, (1e-4, 1e-4, 100.0)
STEPS[S.B_A], STEPS[S.B_G], STEPS[S.MU], STEPS[S.LEVER] = 1e-2, 1e-4, 1e-4, 1.0
# the axis matrices enter affinely (f_s, w_s linear in M: no truncation), steps as the
# biases' relative to the signal; theta like mu (through the exponential map), theta'
# affinely like b_g
STEPS[S.M_A], STEPS[S.M_G], STEPS[S.THETA], STEPS[S.THETA_DOT] = 1e-3, 1e-3, 1e-4, 1e-4
SYM = dk.SYM_ORDER


def _skew(v):
    x, y, z = v
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


def _vee(m):
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def _jl_inv(phi):
    """Inverse left Jacobian of SO(3): R' R^T = [(J_l(phi) phi') x] for R = exp([phi x])."""
    t = np.linalg.norm(phi)
    e = _skew(phi)
    if t < 1e-8:
        return np.eye(3) - e / 2 + e @ e / 12
    return np.eye(3) - e / 2 + (1 / t**2 - (1 + np.cos(t)) / (2 * t * np.sin(t))) * e @ e


def _master_points(rng, n):
    """Master states in a physical range: any attitude (pitch within +-80 deg), speed
    up to 250 m/s, latitude within +-75 deg, height to 12 km, specific force to 30 m/s^2,
    body rate to 1 rad/s; flexure frequencies 0.5..30 rad/s, damping 0.05..1."""
    out = []
    for _ in range(n):
        rpy = rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi])
        out.append(dict(rpy=rpy, v=rng.uniform(-250, 250, 3), lat=rng.uniform(-1.3, 1.3),
                        h=rng.uniform(-400, 12000), f=rng.uniform(-30, 30, 3), w=rng.uniform(-1, 1, 3),
                        omega=rng.uniform(0.5, 30.0, 3), zeta=rng.uniform(0.05, 1.0, 3)))
    return out


def _sym(v):
    m = np.zeros((3, 3))
    for k, (i, j) in enumerate(SYM):
        m[i, j] = m[j, i] = v[k]
    return m


def nonlinear_error_rates(m, x):
    """Slave-minus-master (eps', dv', dp') (9,) for the perturbation x (the whole state):
    slave INS at C_hat = exp([eps x]) C, v + dv, p + dp, sensing w_s = (I + M_g) (C_sb w_b
    + J_r theta') + b_g, f_s = (I + M_a) C_sb f_b + b_a with C_sb = expm(-[(mu + theta) x])
    and J_r the right Jacobian of SO(3) at mu + theta (the flexing slave frame's rate);
    both through the full mechanization. eps' = J_l(eps)^-1 vee(R' R^T), R = C_hat C^T.
    Also returns, per row, the size of the slave's raw rate that was differenced
    (|C_hat'| for eps, |v_hat'_i|, |p_hat'_i|)."""
    eps, dv, dp, bg, ba, mu = x[S.EPS], x[S.DV], x[S.DP], x[S.B_G], x[S.B_A], x[S.MU]
    rot = mu + x[S.THETA]
    c = dcm_from_euler(m["rpy"])
    c_sb = Rotation.from_rotvec(-rot).as_matrix()
    ia, ig = np.eye(3) + _sym(x[S.M_A]), np.eye(3) + _sym(x[S.M_G])
    r = Rotation.from_rotvec(eps).as_matrix()
    c_hat = r @ c
    cd, vd, pd = earth.mechanization_rates(c, m["v"], m["lat"], m["h"], m["f"], m["w"])
    cdh, vdh, pdh = earth.mechanization_rates(c_hat, m["v"] + dv, m["lat"] + dp[0], m["h"] + dp[2],
                                              ia @ c_sb @ m["f"] + ba,
                                              ig @ (c_sb @ m["w"] + _jr(rot) @ x[S.THETA_DOT]) + bg)
    r_dot = cdh @ c.T + c_hat @ cd.T
    eps_dot = _jl_inv(eps) @ _vee(r_dot @ r.T)
    size = np.concatenate([np.full(3, np.abs(cdh).max()), np.abs(vdh), np.abs(pdh)])
    return np.concatenate([eps_dot, vdh - vd, pdh - pd]), size


def _jr(phi):
    """Right Jacobian of SO(3): the body rate of exp([phi x]) is J_r(phi) phi'."""
    t = np.linalg.norm(phi)
    k = _skew(phi)
    if t < 1e-8:
        return np.eye(3) - k / 2
    return np.eye(3) - (1 - np.cos(t)) / t**2 * k + (t - np.sin(t)) / t**3 * k @ k


def _generated_f(m):
    f, g = gen.kalman_jacobians(m["rpy"], m["v"], m["lat"], m["h"], m["f"], m["w"], m["omega"], m["zeta"])
    return f, g


@pytest.mark.parametrize("k", range(N_POINTS))
def test_F_equals_central_differences_of_the_nonlinear_mechanization(k):
    """Every entry of the generated F (navigation rows, every column: the axis matrices
    and the flexure too) within 1e-6 relative of the central difference, plus the
    rounding floor of the difference (module STEPS)."""
    m = _master_points(np.random.default_rng(800 + k), N_POINTS)[k]
    f_gen, _ = _generated_f(m)
    fd = np.zeros((9, S.N_STATE))
    floor = np.zeros((9, S.N_STATE))
    for j in range(S.N_STATE):
        e = np.zeros(S.N_STATE)
        e[j] = STEPS[j]
        gp, sp_ = nonlinear_error_rates(m, e)
        gm, _ = nonlinear_error_rates(m, -e)
        fd[:, j] = (gp - gm) / (2 * STEPS[j])
        floor[:, j] = 16 * EPS_MACH * sp_ / STEPS[j]   # sp_: size of the raw rates per row
    err = np.abs(fd - f_gen[:9])
    tol = 1e-6 * np.abs(f_gen[:9]) + floor
    worst = np.unravel_index(np.argmax(err / tol), err.shape)
    assert np.all(err <= tol), (f"entry {worst}: generated {f_gen[:9][worst]:.10e}, "
                                f"finite difference {fd[worst]:.10e}, tol {tol[worst]:.2e}")
    # the relative criterion is the binding one for the entries that matter: every entry
    # above 1e-3 of its row's largest is checked to 1e-6 relative with the floor < 1e-7
    big = np.abs(f_gen[:9]) > 1e-3 * np.abs(f_gen[:9]).max(axis=1, keepdims=True)
    assert np.all(floor[big] < 1e-6 * np.abs(f_gen[:9][big])), "rounding floor must not hide a 1e-6 error"
    rel = err[big] / np.abs(f_gen[:9][big])
    assert rel.max() < 1e-6, f"worst relative error {rel.max():.2e}"


def test_F_rows_of_the_constant_states_and_G():
    """b_a, b_g, mu, the lever arm and the axis matrices are constants: their F rows are
    zero; the flexure rows are the oscillator's (theta' = theta_dot, theta_dot' = -omega^2
    theta - 2 zeta omega theta_dot), touching only the flexure's columns. G: the sensor
    noise enters where the bias does (G[:, n_a] = F[:, b_a], G[:, n_g] = F[:, b_g]); the
    random-walk drivers integrate into the biases (G[b_a, u_a] = G[b_g, u_g] = I), the
    flexure driver into theta' (G[theta', u_flex] = I); nothing drives mu, r or M."""
    nav = slice(0, S.DP.stop)
    flex = slice(S.THETA.start, S.THETA_DOT.stop)
    for m in _master_points(np.random.default_rng(7), 5):
        f, g = _generated_f(m)
        assert np.all(f[nav.stop:flex.start] == 0)
        np.testing.assert_array_equal(f[S.THETA, S.THETA_DOT], np.eye(3))
        np.testing.assert_array_equal(f[S.THETA_DOT, S.THETA], -np.diag(m["omega"] ** 2))
        np.testing.assert_array_equal(f[S.THETA_DOT, S.THETA_DOT], -np.diag(2 * m["zeta"] * m["omega"]))
        assert np.all(f[S.THETA, S.THETA] == 0) and np.all(f[flex, :flex.start] == 0)
        np.testing.assert_array_equal(g[:, S.N_ACC], f[:, S.B_A])
        np.testing.assert_array_equal(g[:, S.N_GYRO], f[:, S.B_G])
        np.testing.assert_array_equal(g[S.B_A, S.U_ACC], np.eye(3))
        np.testing.assert_array_equal(g[S.B_G, S.U_GYRO], np.eye(3))
        np.testing.assert_array_equal(g[S.THETA_DOT, S.U_FLEX], np.eye(3))
        np.testing.assert_array_equal(g[S.B_A, S.U_GYRO], 0)
        np.testing.assert_array_equal(g[S.B_G, S.U_ACC], 0)
        assert np.all(g[nav, S.U_ACC] == 0) and np.all(g[nav, S.U_GYRO] == 0) and np.all(g[nav, S.U_FLEX] == 0)
        assert np.all(g[S.MU.start:S.THETA_DOT.start] == 0)
        assert np.all(g[S.THETA_DOT, :S.U_FLEX.start] == 0)
        assert np.all(g[S.B_A.start:S.B_G.stop, :S.N_GYRO.stop] == 0)


# ------------------------------------------------------------------ one model, blocks deleted

@functools.lru_cache(maxsize=None)
def _reduced_model(options):
    """derive.kalman's F of a configuration (its blocks deleted from the derivation) as a
    numpy function of the generated F's inputs."""
    from derive.error_model import W_B, master_args
    from derive.symbolic import CONSTANT_VALUES

    f, _ = dk.jacobians(options)
    inputs = [s for a in master_args() for s in a.flat()] + [*W_B, *dk.OMEGA, *dk.ZETA]   # kalman_jacobians' order
    return sp.lambdify(inputs, f.xreplace(CONSTANT_VALUES), modules="numpy"), dk.blocks_of(options)


def _check_deleted_blocks(options):
    fun, blocks = _reduced_model(options)
    idx = np.concatenate([np.arange(S.BLOCKS[b].start, S.BLOCKS[b].stop) for b in blocks])
    mask = sum(S.OPTIONS[o][0] for o in options)
    assert len(idx) == S.CONFIG_N[mask]
    for m in _master_points(np.random.default_rng(11), 4):
        f_full, _ = _generated_f(m)
        args = [*m["rpy"], *m["v"], m["lat"], m["h"], *m["f"], *m["w"], *m["omega"], *m["zeta"]]
        f_red = np.array(fun(*args), dtype=float)
        # the same expressions in double, evaluated by lambdify and by the generated CSE
        # sequence: rounding of a few dozen operations, far under 1e-12 of the entries
        scale = np.abs(f_full).max()
        np.testing.assert_allclose(f_red, f_full[np.ix_(idx, idx)], rtol=0, atol=1e-12 * scale)


@pytest.mark.slow
@pytest.mark.parametrize("options", [(), ("MISALIGNMENT", "LEVER_ARM")], ids=["15", "21"])
def test_the_15_and_21_state_models_are_the_one_models_upper_left_blocks(options):
    """Derived on their own, with the optional blocks deleted, the 15- and 21-state models
    equal the one generated F's rows and columns of their states (what F_ext[:21, :21] == F
    said when they were two derivations)."""
    _check_deleted_blocks(options)


@pytest.mark.slow  # about a second of sympy per configuration
@pytest.mark.parametrize("mask", range(1, S.N_CONFIGS))
def test_every_configuration_is_the_one_model_with_its_blocks_deleted(mask):
    """Every configuration (mask of the layout's OPTIONS) derived with its blocks deleted:
    the rows and columns of the one F (so removing a block at run time is exact)."""
    _check_deleted_blocks(tuple(o for o, (bit, _, _) in S.OPTIONS.items() if mask & bit))


# ------------------------------------------------------------------ measurements
LON = 0.9   # the master's longitude, rad (H does not depend on it)


def _ecef(lat, lon, h):
    rn, re = earth.radii_m(lat)
    return np.array([(re + h) * np.cos(lat) * np.cos(lon), (re + h) * np.cos(lat) * np.sin(lon),
                     (re * (1 - earth.E2) + h) * np.sin(lat)])


def _geodetic(p):
    """ECEF (m) -> (lat rad, lon rad, h m), by fixed-point iteration on the latitude
    (converged to rounding: 8 sweeps contract by e2 ~ 7e-3 each)."""
    lon = np.arctan2(p[1], p[0])
    rho = np.hypot(p[0], p[1])
    lat = np.arctan2(p[2], rho * (1 - earth.E2))
    for _ in range(8):
        n = earth.A_M / np.sqrt(1 - earth.E2 * np.sin(lat) ** 2)
        h = rho / np.cos(lat) - n
        lat = np.arctan2(p[2], rho * (1 - earth.E2 * n / (n + h)))
    n = earth.A_M / np.sqrt(1 - earth.E2 * np.sin(lat) ** 2)
    return lat, lon, rho / np.cos(lat) - n


def _c_ne(lat, lon):
    """C_e^n: ECEF to the local NED frame at (lat, lon)."""
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])


def _slave_computed(m, x):
    """The slave INS's computed state for the error state x (21): the slave point's truth,
    built in ECEF from the master's (position + C_b^e r, velocity + C_b^e (w_eb x r),
    w_eb = w_ib - C_e^b w_ie), resolved in the slave point's own NED frame, plus the
    errors: (lat, lon, h) + dp, v + dv, exp([eps x]) C_b^n_s."""
    c_m = dcm_from_euler(m["rpy"])
    c_ne_m = _c_ne(m["lat"], LON)
    c_be = c_ne_m.T @ c_m
    r = x[S.LEVER]
    p_s = _ecef(m["lat"], LON, m["h"]) + c_be @ r
    lat_s, lon_s, h_s = _geodetic(p_s)
    w_eb = m["w"] - c_be.T @ np.array([0.0, 0.0, earth.OMEGA_IE_RADPS])
    v_e = c_ne_m.T @ m["v"] + c_be @ np.cross(w_eb, r)
    c_ne_s = _c_ne(lat_s, lon_s)
    c_hat = Rotation.from_rotvec(x[S.EPS]).as_matrix() @ (c_ne_s @ c_be)
    rpy_hat = Rotation.from_matrix(c_hat).as_euler("ZYX")[::-1]
    dlat, dlon, dh = x[S.DP]
    return rpy_hat, c_ne_s @ v_e + x[S.DV], (lat_s + dlat, lon_s + dlon, h_s + dh)


def _h_velocity(m, x):
    return _slave_computed(m, x)[1] - m["v"]


def _h_attitude(m, x):
    """Measured eps: the log map between the slave's Euler angles and the master's, as the
    filter forms it (aligner.misalignment, exact)."""
    return misalignment(m["rpy"], _slave_computed(m, x)[0], order="exact")


def _h_attitude_euler(m, x):
    return wrap_pi(_slave_computed(m, x)[0] - m["rpy"])


def _h_position(m, x):
    """Slave (computed) minus master position as a NED vector at the master, m, via ECEF."""
    d = _ecef(*_slave_computed(m, x)[2]) - _ecef(m["lat"], LON, m["h"])
    return _c_ne(m["lat"], LON) @ d


def _fd(fun, m, steps):
    out = np.zeros((3, S.N_STATE))
    for j in range(S.N_STATE):
        e = np.zeros(S.N_STATE)
        e[j] = steps[j]
        out[:, j] = (fun(m, e) - fun(m, -e)) / (2 * steps[j])
    return out


@pytest.mark.parametrize("k", range(6))
def test_H_equals_central_differences_of_the_measurement_functions(k):
    """H of velocity, attitude (log map and Euler form) and position against central
    differences of the measurement functions at x = 0, the slave point built in ECEF
    (_slave_computed), so the lever-arm columns (the slave's velocity w_eb x r and the
    turn of its local-level frame, ~1.6e-7 rad per m) are checked against geometry, not
    against the derivation's own formulas. Steps: 1e-5 rad for eps (the Euler map has
    curvature ~ 1/cos(pitch)^2 <= 33 at 80 deg: truncation h^2 * 33 / 6 ~ 6e-10;
    rounding of angles ~ pi ulp / 1e-5 ~ 1e-10), 1e-6 rad / 10 m for position (ECEF
    rounding 1e-9 m / 6 m ~ 2e-10; curvature 1/R: truncation (6 m / 6e6 m)^2), 1 m for
    the lever arm (truncation (1 m / 6e6 m)^2; rounding of angles 1e-16 rad / 1 m against
    entries >= 1e-7 rad/m, of velocities 3e-14 m/s / 1 m against >= 4e-6 1/s).
    Tolerance 1e-7 relative to the largest entry of each block of columns (navigation
    states, lever arm), so the small lever-arm entries are held to their own scale."""
    m = _master_points(np.random.default_rng(90 + k), 6)[k]
    hs = gen.kalman_measurement_jacobians(m["rpy"], m["v"], m["lat"], m["h"], m["w"])
    h_vel, h_att, h_eul, h_pos = hs
    steps = np.full(S.N_STATE, 1e-5)
    steps[S.DP] = (1e-6, 1e-6, 10.0)
    steps[S.LEVER] = 1.0
    checks = [(h_vel, _h_velocity), (h_att, _h_attitude), (h_eul, _h_attitude_euler), (h_pos, _h_position)]
    for h, fun in checks:
        assert np.all(h[:, S.LEVER.stop:] == 0), "no column of the axis matrices or the flexure"
        fd = _fd(fun, m, steps)
        for cols in (slice(0, S.LEVER.start), S.LEVER):
            scale = np.abs(h[:, cols]).max()
            assert scale > 0
            err = np.abs(fd[:, cols] - h[:, cols]).max()
            assert err <= 1e-7 * scale, (cols, h[:, cols], fd[:, cols])


# ------------------------------------------------------------------ discretisation

def _van_loan(f, qc, dt):
    """Exact Phi and Qd = int_0^dt e^{F s} Qc e^{F^T s} ds for constant F, Qc (Van Loan 1978)."""
    n = f.shape[0]
    a = np.zeros((2 * n, 2 * n))
    a[:n, :n] = -f
    a[:n, n:] = qc
    a[n:, n:] = f.T
    b = expm(a * dt)
    phi = b[n:, n:].T
    return phi, phi @ b[:n, n:]


def test_discretisation_is_second_order_against_van_loan():
    """Phi and Qd of the runtime's series (aligner.estimators.kalman.model.series_discretise, which
    c/aligner_kf_cov.c evaluates the same way) against expm and Van Loan, over the whole
    39-state F: the local error must be third order in dt, so halving dt divides it by
    8; we accept 6..10 (the next term's coefficient changes slightly with dt). Also Phi
    equals I + F dt + F^2 dt^2/2 built from the generated F to 1e-14 (rounding of
    39-term sums)."""
    m = _master_points(np.random.default_rng(3), 1)[0]
    q = np.empty(S.N_NOISE)
    q[S.N_GYRO], q[S.N_ACC], q[S.U_GYRO], q[S.U_ACC], q[S.U_FLEX] = 1e-10, 1e-6, 1e-16, 1e-12, 1e-8
    f, g = _generated_f(m)
    qc = g @ np.diag(q) @ g.T
    errs = []
    # dt large enough that the O(dt^3) error is far above rounding (F dt up to 30 * 40 s)
    for dt in (0.02, 0.01):
        phi, qd = (a[0] for a in series_discretise(f[None], g[None], q, np.array([dt])))
        phi_x, qd_x = _van_loan(f, qc, dt)
        np.testing.assert_allclose(phi, np.eye(S.N_STATE) + f * dt + f @ f * dt**2 / 2, rtol=0, atol=1e-14 * np.abs(phi).max())
        errs.append((np.abs(phi - phi_x).max(), np.abs(qd - qd_x).max()))
    for a, b in zip(errs[0], errs[1]):
        assert 6.0 < a / b < 10.0, errs


def _header_tables(text):
    """The static const int arrays of a generated C header: name -> list of ints."""
    import re

    out = {}
    for name, body in re.findall(r"static const int (\w+)\[[^=]*= \{(.*?)\};", text, flags=re.S):
        body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
        out[name] = [int(v) for v in re.findall(r"-?\d+", body)]
    return out


def test_generated_state_layout_is_the_derivation_s():
    """generated/python/kalman_state.py and generated/c/aligner_kalman_state.h hold the
    layout of derive/kalman.py's STATE and NOISE: every block at its offset with its size,
    the entry names in order, the named sizes 15/18/21 and the full 39, every
    configuration's size and block offsets (the blocks derive.kalman.blocks_of keeps, in
    state order), and the C header's #defines and tables the same numbers as the Python
    module (the filters import these, no raw index)."""
    import re
    from pathlib import Path

    at = 0
    for name, sym, _, _ in dk.STATE_BLOCKS:
        assert getattr(S, name) == slice(at, at + len(sym))
        at += len(sym)
    assert at == S.N_STATE == len(dk.STATE) == 39
    assert S.NAMES == tuple(str(s) for s in dk.STATE)
    assert (S.N_BASE, S.N_WITH_MISALIGNMENT, S.N_WITH_LEVER_ARM) == (15, 18, 21)
    assert S.M_A == slice(S.M_A_SCALE.start, S.M_A_CROSS.stop) and S.M_G == slice(S.M_G_SCALE.start, S.M_G_CROSS.stop)
    assert S.B_A.start < S.B_G.start, "biases accelerometer first, as everywhere in aligner"
    assert S.N_CONFIGS == 2 ** len(dk.OPTIONS) == len(S.CONFIG_N) == len(S.CONFIG_OFFSETS)
    for mask in range(S.N_CONFIGS):
        options = tuple(o for i, (o, _, _) in enumerate(dk.OPTIONS) if mask >> i & 1)
        kept = dk.blocks_of(options)
        offsets = dict(zip(S.BLOCKS, S.CONFIG_OFFSETS[mask]))
        at = 0
        for name, sl in S.BLOCKS.items():
            if name in kept:
                assert offsets[name] == at, (mask, name)
                at += sl.stop - sl.start
            else:
                assert offsets[name] == -1, (mask, name)
        assert at == S.CONFIG_N[mask] == len(dk.state_of(options))
    assert S.CONFIG_N[0] == S.N_BASE and S.CONFIG_N[-1] == S.N_STATE
    header = (Path(__file__).resolve().parent.parent / "generated" / "c" / "aligner_kalman_state.h").read_text()
    assert "Layout built by derive.kalman:state_layout:" in header, "the header names the function that made it"
    defines = dict(re.findall(r"#define ALIGNER_KALMAN_STATE_(\w+) (\d+)", header))
    for name in S.BLOCKS:
        assert int(defines[name]) == S.BLOCKS[name].start
        assert int(defines[name + "_SIZE"]) == S.BLOCKS[name].stop - S.BLOCKS[name].start
    assert int(defines["N"]) == S.N_STATE and int(defines["N_NOISE"]) == S.N_NOISE
    for name in ("N_ACC", "N_GYRO", "U_ACC", "U_GYRO", "U_FLEX"):
        assert int(defines[name]) == getattr(S, name).start
    for name, (bit, _, _) in S.OPTIONS.items():
        assert int(defines["OPT_" + name]) == bit
    tables = _header_tables(header)
    assert tables["aligner_kalman_state_config_n"] == list(S.CONFIG_N)
    assert tables["aligner_kalman_state_config_offset"] == [v for row in S.CONFIG_OFFSETS for v in row]
    assert tables["aligner_kalman_state_block_start"] == [sl.start for sl in S.BLOCKS.values()]
    assert tables["aligner_kalman_state_block_size"] == [sl.stop - sl.start for sl in S.BLOCKS.values()]


# ------------------------------------------------------------------ the axis matrices and the flexure
# A master INS and a slave INS are integrated side by side through the full mechanization
# (the generated WGS-84 model); the slave senses f_s = (I + M_a) C_sb f, w_s = (I + M_g) w_sb
# with the exact C_sb = exp(-[theta x]) and the exact rate of the flexing slave frame,
# w_sb = C_sb w + J_r(theta) theta', theta(t) a free damped oscillation (an exact solution
# of the flexure's homogeneous equation, u = 0). The 39-state linear model x' = F x (F from
# the generated kalman_jacobians) is integrated alongside from x0 = (0, ..., m_a, m_g,
# theta0, theta'0). Its miss is second order in the perturbation: halving M and theta
# divides it by four.

T_END = 10.0
LAT0, H0 = np.deg2rad(35.7), 1000.0
OMEGA = np.array([2 * np.pi * 0.7, 2 * np.pi * 0.5, 2 * np.pi * 0.9])   # rad/s (slow enough for rtol 1e-12)
ZETA = np.array([0.1, 0.15, 0.05])


def _imu(t):
    """A smooth, manoeuvring master IMU (body axes), as tests/test_derive_error_model.py's."""
    f = np.array([2.0 + 0.3 * np.sin(0.4 * t), 0.2 * np.cos(0.3 * t), -9.8 + 0.3 * np.sin(0.5 * t)])
    w = np.array([0.05 * np.sin(0.5 * t), 0.02 * np.cos(0.3 * t), 0.03 * np.sin(0.2 * t) + 0.01])
    return f, w


def _theta(t, a, ph):
    """Free damped oscillation per axis: theta = a e^(-zeta w t) sin(wd t + ph), and theta'."""
    wd = OMEGA * np.sqrt(1 - ZETA**2)
    e = np.exp(-ZETA * OMEGA * t)
    th = a * e * np.sin(wd * t + ph)
    thd = a * e * (wd * np.cos(wd * t + ph) - ZETA * OMEGA * np.sin(wd * t + ph))
    return th, thd


def _nav_rates(c, v, p, f, w):
    c_dot, v_dot, p_dot = gen_earth.mechanization_rates(c, v, p[0], p[2], f, w)
    return c_dot.ravel(), v_dot, p_dot


def _simulate(m_a, m_g, a, ph):
    c0 = Rotation.from_euler("ZYX", [0.7, 0.05, 0.1]).as_matrix()
    v0 = np.array([50.0, 10.0, -1.0])
    p0 = np.array([LAT0, np.deg2rad(51.4), H0])
    ia, ig = np.eye(3) + _sym(m_a), np.eye(3) + _sym(m_g)

    def rhs(t, y):
        f, w = _imu(t)
        th, thd = _theta(t, a, ph)
        c_sb = Rotation.from_rotvec(-th).as_matrix()
        f_s = ia @ c_sb @ f
        w_s = ig @ (c_sb @ w + _jr(th) @ thd)
        c, v, p = y[:9].reshape(3, 3), y[9:12], y[12:15]
        cs, vs, ps = y[15:24].reshape(3, 3), y[24:27], y[27:30]
        x = y[30:]
        mr = _nav_rates(c, v, p, f, w)
        sr = _nav_rates(cs, vs, ps, f_s, w_s)
        rpy = Rotation.from_matrix(c).as_euler("ZYX")[::-1]
        fm, _ = gen.kalman_jacobians(rpy, v, p[0], p[2], f, w, OMEGA, ZETA)
        return np.concatenate([*mr, *sr, fm @ x])

    x0 = np.zeros(S.N_STATE)
    x0[S.M_A], x0[S.M_G] = m_a, m_g
    x0[S.THETA], x0[S.THETA_DOT] = _theta(0.0, a, ph)
    y0 = np.concatenate([c0.ravel(), v0, p0, c0.ravel(), v0, p0, x0])
    t_eval = np.linspace(0, T_END, 81)
    sol = solve_ivp(rhs, (0, T_END), y0, method="DOP853", t_eval=t_eval, rtol=1e-12, atol=1e-15)
    assert sol.success
    y = sol.y.T
    c, cs = y[:, :9].reshape(-1, 3, 3), y[:, 15:24].reshape(-1, 3, 3)
    eps = Rotation.from_matrix(cs @ np.swapaxes(c, 1, 2)).as_rotvec()
    actual = np.column_stack([eps, y[:, 24:27] - y[:, 9:12]])
    linear = y[:, 30:36].copy()
    # the linear model's own flexure rows against the exact oscillation
    th_lin = y[:, 30 + S.THETA.start:30 + S.THETA.stop]
    th_true = np.array([_theta(t, a, ph)[0] for t in t_eval])
    return actual, linear, np.max(np.abs(th_lin - th_true)) / np.max(np.abs(a))


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_linear_model_predicts_the_axis_matrices_and_flexure_to_second_order():
    """M_a entries 2e-3, M_g 1e-3, flexure amplitude 1 mrad, 10 s of manoeuvre: the linear
    model misses the nonlinear eps and dv by a residual second order in the perturbation,
    so halving it divides the residual by 4 (3.6..4.4: third-order terms are ~ the
    perturbation's relative size, 1e-3, times the growth of the errors, well under 10 %).
    The relative miss itself is small (< 2e-2). The flexure rows reproduce the exact
    oscillation to the integrator's tolerance (1e-8 of the amplitude: rtol 1e-12 over
    a state whose largest entries, the attitude matrices, are 1)."""
    m_a = np.array([2e-3, -1.5e-3, 1e-3, 8e-4, -6e-4, 5e-4])
    m_g = np.array([1e-3, -8e-4, 6e-4, 4e-4, -5e-4, 3e-4])
    amp = np.array([1e-3, -8e-4, 6e-4])
    ph = np.array([0.3, 1.1, -0.7])
    res = {}
    for k in (1.0, 0.5):
        actual, linear, th_err = _simulate(k * m_a, k * m_g, k * amp, ph)
        assert th_err < 1e-8, f"flexure rows miss the oscillation by {th_err:.1e} of its amplitude"
        for name, sl in (("eps", slice(0, 3)), ("dv", slice(3, 6))):
            err = np.max(np.abs(actual[:, sl] - linear[:, sl]))
            size = np.max(np.abs(actual[:, sl]))
            res[(name, k)] = (err, size)
            print(f"x{k}: {name}: residual {err:.3e}, error size {size:.3e}")
    for name in ("eps", "dv"):
        (e1, s1), (e2, _) = res[(name, 1.0)], res[(name, 0.5)]
        assert e1 / s1 < 2e-2, f"{name}: linear model misses by {e1 / s1:.1e} of the error itself"
        assert 3.6 < e1 / e2 < 4.4, f"{name}: halving the perturbation divided the residual by {e1 / e2:.2f}"


@pytest.mark.slow
def test_slave_rate_and_signs_of_the_new_columns():
    """The symbolic slave rate is w_b - theta x w_b + theta' (+ mu terms); the eps and dv
    columns of M_g, theta' and M_a are those of the biases (C = C_b^n) times w_b, 1, f_b:
    F[eps, theta'] == F[eps, b_g] and F[eps, m_g_xx] == F[eps, b_g_x] w_x, symbolically."""
    dw = dk.slave_rate_first_order()
    th, thd = dk.STATE[S.THETA.start:S.THETA.stop, 0], dk.STATE[S.THETA_DOT.start:S.THETA_DOT.stop, 0]
    mu = dk.STATE[S.MU.start:S.MU.stop, 0]
    w = sp.Matrix(sp.symbols("w_ib_b_radps_0:3", real=True))
    expect = -(mu + th).cross(w) + thd
    assert sp.expand(dw - expect) == sp.zeros(3, 1)
    f, _ = dk.jacobians()
    assert f[0:3, S.THETA_DOT.start:S.THETA_DOT.stop] == f[0:3, S.B_G.start:S.B_G.stop]
    f_b = sp.Matrix(sp.symbols("f_b_mps2_0:3", real=True))
    for k, (i, j) in enumerate(SYM):
        col_g = f[0:6, S.M_G.start + k]
        col_a = f[0:6, S.M_A.start + k]
        bg, ba = f[0:6, S.B_G.start:S.B_G.stop], f[0:6, S.B_A.start:S.B_A.stop]
        want_g = bg[:, i] * w[j] + (bg[:, j] * w[i] if i != j else sp.zeros(6, 1))
        want_a = ba[:, i] * f_b[j] + (ba[:, j] * f_b[i] if i != j else sp.zeros(6, 1))
        assert sp.expand(col_g - want_g) == sp.zeros(6, 1)
        assert sp.expand(col_a - want_a) == sp.zeros(6, 1)
    # the flexure rows: theta' and the oscillator
    om, ze = sp.symbols("flex_omega_radps_0 flex_zeta_0", real=True)
    assert f[S.THETA.start, S.THETA_DOT.start] == 1
    assert f[S.THETA_DOT.start, S.THETA.start] == -om**2
    assert f[S.THETA_DOT.start, S.THETA_DOT.start] == -2 * ze * om
