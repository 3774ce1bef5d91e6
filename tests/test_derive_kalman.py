"""The Kalman filter model of derive/kalman.py against the nonlinear equations it linearises.

F: central finite differences of the slave-minus-master error rates computed from the
full nonlinear mechanization (aligner.earth.mechanization_rates, the generated WGS-84
model) for a slave whose state is the master's perturbed by x and whose sensors follow
docs/formulation.md section 1 with the exact C_sb = expm(-[mu x]).
H: central differences of each measurement function (log map, Euler angles, ECEF
displacement) at x = 0. Phi, Qd: against scipy's expm / Van Loan's block exponential.
"""
from __future__ import annotations

import aligner.generated.kalman as gen
import aligner.generated.kalman_state as S
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from aligner import earth
from aligner.misalignment import misalignment
from aligner.rotations import dcm_from_euler, wrap_pi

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
    body rate to 1 rad/s."""
    out = []
    for _ in range(n):
        rpy = rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi])
        out.append(dict(rpy=rpy, v=rng.uniform(-250, 250, 3), lat=rng.uniform(-1.3, 1.3),
                        h=rng.uniform(-400, 12000), f=rng.uniform(-30, 30, 3), w=rng.uniform(-1, 1, 3)))
    return out


def nonlinear_error_rates(m, x):
    """Slave-minus-master (eps', dv', dp') (9,) for the 21-state perturbation x: slave INS
    at C_hat = exp([eps x]) C, v + dv, p + dp, sensing w_s = C_sb w_b + b_g,
    f_s = C_sb f_b + b_a with C_sb = expm(-[mu x]); both through the full mechanization.
    eps' = J_l(eps)^-1 vee(R' R^T), R = C_hat C^T. Also returns, per row, the size of the
    slave's raw rate that was differenced (|C_hat'| for eps, |v_hat'_i|, |p_hat'_i|)."""
    eps, dv, dp, bg, ba, mu = x[S.EPS], x[S.DV], x[S.DP], x[S.B_G], x[S.B_A], x[S.MU]
    c = dcm_from_euler(m["rpy"])
    c_sb = Rotation.from_rotvec(-mu).as_matrix()
    r = Rotation.from_rotvec(eps).as_matrix()
    c_hat = r @ c
    cd, vd, pd = earth.mechanization_rates(c, m["v"], m["lat"], m["h"], m["f"], m["w"])
    cdh, vdh, pdh = earth.mechanization_rates(c_hat, m["v"] + dv, m["lat"] + dp[0], m["h"] + dp[2],
                                              c_sb @ m["f"] + ba, c_sb @ m["w"] + bg)
    r_dot = cdh @ c.T + c_hat @ cd.T
    eps_dot = _jl_inv(eps) @ _vee(r_dot @ r.T)
    size = np.concatenate([np.full(3, np.abs(cdh).max()), np.abs(vdh), np.abs(pdh)])
    return np.concatenate([eps_dot, vdh - vd, pdh - pd]), size


def _generated_f(m):
    f, g = gen.kalman_jacobians(m["rpy"], m["v"], m["lat"], m["h"], m["f"], m["w"])
    return f, g


@pytest.mark.parametrize("k", range(N_POINTS))
def test_F_equals_central_differences_of_the_nonlinear_mechanization(k):
    """Every entry of the generated F (navigation rows) within 1e-6 relative of the
    central difference, plus the rounding floor of the difference (module STEPS)."""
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
    """b_a, b_g, mu are constants: their F rows are zero. G: the sensor noise enters where
    the bias does (G[:, n_a] = F[:, b_a], G[:, n_g] = F[:, b_g]); the random-walk drivers
    integrate into the biases (G[b_a, u_a] = G[b_g, u_g] = I); nothing drives mu."""
    nav = slice(0, S.DP.stop)
    for m in _master_points(np.random.default_rng(7), 5):
        f, g = _generated_f(m)
        assert np.all(f[nav.stop:] == 0)
        np.testing.assert_array_equal(g[:, S.N_ACC], f[:, S.B_A])
        np.testing.assert_array_equal(g[:, S.N_GYRO], f[:, S.B_G])
        np.testing.assert_array_equal(g[S.B_A, S.U_ACC], np.eye(3))
        np.testing.assert_array_equal(g[S.B_G, S.U_GYRO], np.eye(3))
        np.testing.assert_array_equal(g[S.B_A, S.U_GYRO], 0)
        np.testing.assert_array_equal(g[S.B_G, S.U_ACC], 0)
        assert np.all(g[nav, S.U_ACC] == 0) and np.all(g[nav, S.U_GYRO] == 0) and np.all(g[S.MU.start:] == 0)
        assert np.all(g[S.B_A.start:S.B_G.stop, :S.N_GYRO.stop] == 0)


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
    """Phi and Qd of kalman_discrete against expm and Van Loan: the local error must be
    third order in dt, so halving dt divides it by 8; we accept 6..10 (the next term's
    coefficient changes slightly with dt). Also Phi equals I + F dt + F^2 dt^2/2 built
    from the generated F to 1e-14 (rounding of 21-term sums)."""
    m = _master_points(np.random.default_rng(3), 1)[0]
    q = np.empty(S.N_NOISE)
    q[S.N_GYRO], q[S.N_ACC], q[S.U_GYRO], q[S.U_ACC] = 1e-10, 1e-6, 1e-16, 1e-12
    f, g = _generated_f(m)
    qc = g @ np.diag(q) @ g.T
    errs = []
    # dt large enough that the O(dt^3) error is far above rounding (F dt up to 30 * 40 s)
    for dt in (0.02, 0.01):
        phi, qd = gen.kalman_discrete(m["rpy"], m["v"], m["lat"], m["h"], m["f"], m["w"], dt, q)
        phi_x, qd_x = _van_loan(f, qc, dt)
        np.testing.assert_allclose(phi, np.eye(S.N_STATE) + f * dt + f @ f * dt**2 / 2, rtol=0, atol=1e-14 * np.abs(phi).max())
        errs.append((np.abs(phi - phi_x).max(), np.abs(qd - qd_x).max()))
    for a, b in zip(errs[0], errs[1]):
        assert 6.0 < a / b < 10.0, errs


def test_generated_state_layout_is_the_derivation_s():
    """generated/python/kalman_state.py and generated/c/aligner_kalman_state.h hold the
    layout of derive/kalman.py's STATE and NOISE: every block at its offset with its size,
    the entry names in order, the filter sizes 15/18/21, and the C header's #defines the
    same numbers as the Python module (the filters import these, no raw index)."""
    import re
    from pathlib import Path

    from derive import kalman as dk

    at = 0
    for name, sym, _, _ in dk.STATE_BLOCKS:
        assert getattr(S, name) == slice(at, at + len(sym))
        at += len(sym)
    assert at == S.N_STATE == len(dk.STATE) == 21
    assert S.NAMES == tuple(str(s) for s in dk.STATE)
    assert (S.N_BASE, S.N_WITH_MISALIGNMENT, S.N_FULL) == (15, 18, 21)
    assert S.B_A.start < S.B_G.start, "biases accelerometer first, as everywhere in aligner"
    header = (Path(__file__).resolve().parent.parent / "generated" / "c" / "aligner_kalman_state.h").read_text()
    defines = dict(re.findall(r"#define ALIGNER_KALMAN_STATE_(\w+) (\d+)", header))
    for name in S.BLOCKS:
        assert int(defines[name]) == S.BLOCKS[name].start
        assert int(defines[name + "_SIZE"]) == S.BLOCKS[name].stop - S.BLOCKS[name].start
    assert int(defines["N"]) == S.N_STATE and int(defines["N_NOISE"]) == S.N_NOISE
    for name in ("N_ACC", "N_GYRO", "U_ACC", "U_GYRO"):
        assert int(defines[name]) == getattr(S, name).start
