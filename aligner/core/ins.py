"""NED strapdown inertial navigation over arrays (the slave INS of docs/formulation.md section 1).

    C' = C [w_ib_b x] - [w_in x] C,   v' = C f_b - (2 w_ie + w_en) x v + g,
    (lat', lon', h') = (vn / (R_N + h), ve / ((R_E + h) cos lat), -vd)

with C = C_b^n, NED velocity v, WGS-84 Earth from aligner.core.earth. The public entry point is
:func:`integrate`. The algorithm, for the interval [t_{k-1}, t_k] of length dt:

1. Body part, vectorised over all intervals, from the IMU alone. The rates are modelled
   by a local cubic: through the four nearest samples for ``instant`` data, or, for
   interval means (``mean-prev`` / ``mean-next``), through the four nearest nodes of the
   running integral (so the increments dtheta = int w dt, dnu = int f dt stay exact).
   Attitude: rotation vector with the coning correction (Bortz),
       phi = alpha(dt) + 1/2 int_0^dt alpha x w dtau,   alpha(tau) = int_0^tau w,
   accurate to O(dt^5) per step for smooth motion (the third Bortz term cancels the
   alpha -> phi substitution at O(dt^4)); the body rotation is exp([phi x]).
   Velocity: the body-frame increment int exp([phi(tau) x]) f dtau, which contains the
   rotation compensation 1/2 dtheta x dnu and the sculling terms to all orders of the
   polynomial model; evaluated by 5-point Gauss-Legendre quadrature.
2. Navigation part: the small rotation of n (zeta = int w_in dt), gravity, Coriolis and
   the position rates are integrated by the same cubic quadrature of their values at the
   epochs. They depend on the unknown state, so the epochs are solved in blocks (at
   most 512 epochs or 10 s) by fixed-point iteration of the whole block at once (the
   coupling is weak: contraction about 2 W T_block ~ 1e-3 per sweep); each sweep is
   vectorised, no per-epoch Python loop, and takes the position rates from its own new
   velocities (Gauss-Seidel: four sweeps to the tolerance on a 512-epoch block where
   rates from the previous sweep's velocities took six), from a first guess that holds
   the Earth terms at the block's first epoch (three sweeps where holding its state took
   four). The attitude is C_k = exp(-[zeta_k x]) C_{k-1}
   exp([phi_k x]), formed by prefix products of quaternions.

Both parts run as compiled kernels (aligner.core.ins_kernel, c/aligner_batch_ins.c and aligner_batch_body.c: the
same steps written out per epoch, to float precision the same solution) when a C compiler
builds them, else as the vectorised numpy code below.

Both parts are fourth order in the step (global error O(dt^4), measured in
tests/test_ins.py), for uniform or non-uniform steps; at the first and last two
intervals, and next to any kink in the motion, the cubic is one-sided or sees the kink and
the local error there is larger, without changing the global order for smooth records.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from . import earth, ins_kernel
from .columns import IMU_SAMPLES, INSTANT, MEAN_PREV
from .data import NavSolution, NavState
from .errors import StrapdownDivergedError
from .samples import cell_edges

#: Gauss-Legendre nodes and weights on [0, 1]: 5 outer (velocity integrand, exact to
#: degree 9), 4 inner (coning integrand alpha x alpha', a polynomial of degree <= 7).
_X5, _W5 = np.polynomial.legendre.leggauss(5)
_S_OUT, _W_OUT = (_X5 + 1.0) / 2.0, _W5 / 2.0
_X4, _W4 = np.polynomial.legendre.leggauss(4)
_S_IN, _W_IN = (_X4 + 1.0) / 2.0, _W4 / 2.0
#: the same nodes and weights for the compiled kernels (c/aligner_batch_ins.h's order)
_GAUSS = np.concatenate([_S_OUT, _W_OUT, _S_IN, _W_IN])

#: block limits of the navigation-part fixed-point iteration.
_BLOCK_EPOCHS = 512
_BLOCK_SECONDS = 10.0
#: fixed-point stopping rule: the sweep changed velocity by less than this (m/s) and
#: position by less than _TOL_POS_M; with a contraction of ~1e-3 per sweep the remaining
#: error is ~1e-3 of these.
_TOL_V_MPS = 1e-9
_TOL_POS_M = 1e-8
_MAX_SWEEPS = 40


def instant_kernel_constants() -> tuple[np.ndarray, float, float, float, int]:
    """(gauss, block_seconds, tol_v_mps, tol_pos_m, max_sweeps): what :func:`integrate` gives
    the compiled strapdown for instant samples (c/aligner_batch_ins.h
    aligner_batch_integrate_instant), for a compiled caller that runs that kernel itself
    (aligner.estimators.kalman.segment_runs: the same call, the same bits)."""
    return _GAUSS.copy(), _BLOCK_SECONDS, _TOL_V_MPS, _TOL_POS_M, _MAX_SWEEPS


def integrate(t_s, f_b_mps2, w_ib_b_radps, initial: NavState, imu_samples: str = INSTANT, *,
              q0_wxyz=None, return_quaternions: bool = False, gravity: str = "wgs84", euler: bool = True,
              checked: bool = False):
    """Integrate IMU samples into a navigation solution at every epoch.

    t_s: (N,) strictly increasing sample times, s. Steps may vary; the cubic sample model
        spans four samples, so a gap many steps long (a data dropout) lowers the accuracy
        around it.
    f_b_mps2: (N, 3) specific force in body axes (x fwd, y right, z down), m/s^2.
    w_ib_b_radps: (N, 3) body rate w.r.t. inertial space, in body axes, rad/s.
    initial: the state at t_s[0] (attitude ZYX roll/pitch/yaw rad, NED velocity m/s,
        geodetic lat/lon rad, ellipsoidal height m).
    imu_samples: what sample k means (docs/formulation.md section 7): "instant" — the rate at
        t_k; "mean-prev" — the mean over [t_{k-1}, t_k] (sample 0 then covers the step
        before t_0, taken equal to the first step); "mean-next" — the mean over
        [t_k, t_{k+1}] (the last sample covers the step after t_{N-1}).

    Returns a :class:`~aligner.core.data.NavSolution` at the N epochs t_s, with initial at
    epoch 0. Fourth-order accurate in the step (see the module docstring).
    q0_wxyz: the initial attitude as a quaternion (w, x, y, z) body -> NED, instead of
    initial's Euler angles (exact at pitch +-90 deg, where Euler angles lose digits);
    return_quaternions: also return the attitude quaternions (N, 4), (w, x, y, z).
    gravity: the gravity model, one of aligner.core.earth.GRAVITY_MODELS (the master's;
    aligner.core.earth.gravity_ned_mps2).
    euler: False leaves the Euler angles unformed (the solution's rpy_rad NaN), for a caller
    that takes the attitude from the quaternions (return_quaternions) only.
    checked: the caller has passed t_s, f_b_mps2, w_ib_b_radps through :func:`check_inputs`
    (float64 arrays of the right shapes, finite, t_s strictly increasing) and imu_samples
    is valid: they are used as they are, unchecked (the Kalman filter integrates one
    second of a checked record at a time, where the checks cost as much as the kernels).
    """
    t, f, w = (t_s, f_b_mps2, w_ib_b_radps) if checked else check_inputs(t_s, f_b_mps2, w_ib_b_radps, imu_samples)
    if gravity not in earth.GRAVITY_MODELS:
        raise ValueError(f"gravity must be one of {earth.GRAVITY_MODELS}, got {gravity!r}")
    rpy0 = np.asarray(initial.rpy_rad, dtype=float).reshape(3)
    v0 = np.asarray(initial.v_ned_mps, dtype=float).reshape(3)
    p0 = np.array([initial.lat_rad, initial.lon_rad, initial.h_m], dtype=float)
    # (as Python floats: the same test, without numpy's per-call cost on three 3-vectors)
    if not all(map(math.isfinite, rpy0.tolist() + v0.tolist() + p0.tolist())):
        raise ValueError("initial state must be finite")
    if abs(p0[0]) >= np.pi / 2 - earth.POLE_MARGIN_RAD:
        raise ValueError("initial latitude must be off the poles (NED is singular there)")

    n_ep = len(t)
    q_att = np.empty((n_ep, 4))
    if q0_wxyz is None:
        q_att[0] = Rotation.from_euler("ZYX", rpy0[::-1]).as_quat()
    else:
        w0, x0, y0, z0 = (float(c) for c in q0_wxyz)
        q_att[0] = (x0, y0, z0, w0)               # scipy's order: (x, y, z, w)
    v = np.empty((n_ep, 3))
    v[0] = v0
    # position as offsets from the start keeps the increments' relative precision.
    dpos = np.zeros((n_ep, 3))
    if n_ep > 1:
        # the compiled kernels when they can be built (ins_kernel), else the numpy path
        lib = ins_kernel.library()
        if lib is not None and imu_samples == INSTANT:
            # both parts in one compiled call (the same bits as body_instant, then navigate)
            rc, diag = ins_kernel.integrate_instant(lib, t, f, w, p0, earth.GRAVITY_MODELS.index(gravity), _GAUSS,
                                                    _BLOCK_SECONDS, _TOL_V_MPS, _TOL_POS_M, _MAX_SWEEPS, q_att, v, dpos)
            _diverged(rc, diag, t)
        elif lib is not None:
            phi, u_b = ins_kernel.body_means(lib, cell_edges(t, imu_samples), f, w,
                                             1 if imu_samples == MEAN_PREV else 0, _GAUSS)
        else:
            phi, u_b = body_increments(t, f, w, imu_samples)
        if lib is not None and imu_samples != INSTANT:
            _navigate_compiled(lib, t, phi, u_b, q_att, v, dpos, p0, gravity)
        elif lib is None:
            _navigate(t, phi, u_b, q_att, v, dpos, p0, gravity)

    rpy = Rotation.from_quat(q_att).as_euler("ZYX")[:, ::-1] if euler else np.full((n_ep, 3), np.nan)
    sol = NavSolution(
        t_s=t.copy(), rpy_rad=rpy, v_ned_mps=v,
        lat_rad=p0[0] + dpos[:, 0], lon_rad=p0[1] + dpos[:, 1], h_m=p0[2] + dpos[:, 2],
    )
    return (sol, np.concatenate((q_att[:, 3:], q_att[:, :3]), axis=1)) if return_quaternions else sol


# ----------------------------------------------------------------------------- inputs

def check_inputs(t_s, f_b, w_b, samples):
    """(t, f, w) as float arrays after the checks :func:`integrate` makes of its inputs:
    ValueError for an unknown imu_samples, wrong shapes, NaN or inf, t_s not strictly increasing."""
    if samples not in IMU_SAMPLES:
        raise ValueError(f"imu_samples must be one of {IMU_SAMPLES}, got {samples!r}")
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(f_b, dtype=float)
    w = np.asarray(w_b, dtype=float)
    if t.ndim != 1 or len(t) < 1:
        raise ValueError(f"t_s must be a non-empty 1-D array, got shape {t.shape}")
    for name, a in (("f_b_mps2", f), ("w_ib_b_radps", w)):
        if a.shape != (len(t), 3):
            raise ValueError(f"{name} must have shape ({len(t)}, 3), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")
    if not np.all(np.isfinite(t)):
        raise ValueError("t_s contains NaN or inf")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("t_s must be strictly increasing")
    return t, f, w


# -------------------------------------------------------------------------- body part

def _stencil_start(i, n_nodes, m):
    """First node of the m-node stencil around node interval i (nodes i, i+1 inside)."""
    return np.clip(i - (m - 2) // 2, 0, n_nodes - m)


def _vandermonde(nodes_t, i, start, m):
    """Normalised node abscissae x = (t_node - t_i) / (t_{i+1} - t_i) and V[.., j, p] = x_j^p."""
    idx = start[:, None] + np.arange(m)
    h = nodes_t[i + 1] - nodes_t[i]
    x = (nodes_t[idx] - nodes_t[i][:, None]) / h[:, None]
    return idx, h, x[..., None] ** np.arange(m)


def _poly_eval(c, s):
    """Evaluate sum_p c[:, p] s^p at each s (1-D array): (n, P, d) -> (n, len(s), d)."""
    return np.matmul(np.asarray(s, dtype=float)[:, None] ** np.arange(c.shape[1]), c)


def _poly_der(c):
    """Coefficients of d/ds."""
    p = np.arange(1, c.shape[1])
    return c[:, 1:] * p[None, :, None]


def body_increments(t, f, w, samples):
    """Per interval [t_{k-1}, t_k], k = 1..N-1: the body rotation vector phi (N-1, 3),
    rad, and the body-frame velocity integrand at the outer Gauss nodes,
    u_b (N-1, 5, 3) = W_q exp([phi(s_q) x]) f(s_q) dt, m/s, resolved in the body axes of
    t_{k-1} (sum over q gives the body-frame velocity increment)."""
    y = np.concatenate([w, f], axis=1)           # (N, 6): rate channels then force channels
    n_ep = len(t)
    if samples == INSTANT:
        i = np.arange(n_ep - 1)
        m = min(4, n_ep)
        idx, h, vdm = _vandermonde(t, i, _stencil_start(i, n_ep, m), m)
        c_rate = np.linalg.solve(vdm, y[idx])    # rate polynomial in s, (n, m, 6)
        # alpha(s) = h int_0^s rate: shift coefficients up by one and scale.
        alpha = np.zeros((len(i), m + 1, 6))
        alpha[:, 1:] = c_rate * (h[:, None, None] / np.arange(1, m + 1)[None, :, None])
        increment = None
    else:
        # nodes of the running integral, one more than samples; node interval j is the
        # span sample j covers.
        if n_ep == 1:
            raise ValueError("interval-mean samples need at least two epochs")
        nodes = cell_edges(t, samples)
        # the node intervals between two epochs (the remaining one lies beyond the record)
        i = np.arange(1, n_ep) if samples == MEAN_PREV else np.arange(0, n_ep - 1)
        inc = y * np.diff(nodes)[:, None]        # exact increments of every node interval
        n_nodes = len(nodes)
        m = min(4, n_nodes)
        start = _stencil_start(i, n_nodes, m)
        idx, h, vdm = _vandermonde(nodes, i, start, m)
        # running integral at the stencil nodes relative to node start, from <= 3
        # increments (no long cumulative sums: no loss of precision on long records).
        local = np.zeros((len(i), m, 6))
        local[:, 1:] = np.cumsum(inc[idx[:, :-1]], axis=1)
        local -= local[np.arange(len(i)), i - start][:, None, :]
        alpha = np.linalg.solve(vdm, local)     # alpha(s) polynomial, alpha(0) = 0
        alpha[:, 0] = 0.0
        increment = inc[i]

    dalpha = _poly_der(alpha)                    # d alpha / ds = dt * rate(s)
    rot = slice(0, 3)

    def coning(s_end):
        """K(s) = int_0^s alpha x alpha' du at each s in s_end: (n, len(s_end), 3)."""
        u = (np.asarray(s_end)[:, None] * _S_IN[None, :]).ravel()
        a = _poly_eval(alpha[..., rot], u)
        da = _poly_eval(dalpha[..., rot], u)
        integrand = _cross(a, da).reshape(len(i), len(s_end), len(_S_IN), 3)
        return np.einsum("nsrc,r->nsc", integrand, _W_IN) * np.asarray(s_end)[None, :, None]

    k_end = coning(np.array([1.0]))[:, 0]
    theta = increment[:, rot] if increment is not None else _poly_eval(alpha[..., rot], [1.0])[:, 0]
    phi = theta + 0.5 * k_end

    phi_q = _poly_eval(alpha[..., rot], _S_OUT) + 0.5 * coning(_S_OUT)
    dnu_q = _poly_eval(dalpha[..., 3:], _S_OUT)  # dt * f(s_q)
    u_b = _rot_apply(phi_q, dnu_q) * _W_OUT[None, :, None]
    return phi, u_b


# ---------------------------------------------------------------------- rotation tools

def _cross(a, b):
    """a x b over the last axis (3): numpy.cross's products and differences in its order
    (the same bits), without its per-call reshaping, which cost more than the arithmetic
    on the INS's blocks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _rot_apply(phi, x):
    """exp([phi x]) x (Rodrigues), vectorised; accurate at any angle including 0."""
    th = np.sqrt(np.einsum("...i,...i->...", phi, phi))
    a = np.sinc(th / np.pi)                       # sin(th)/th
    b = 0.5 * np.sinc(th / (2.0 * np.pi)) ** 2    # (1 - cos th)/th^2, without cancellation
    c1 = _cross(phi, x)
    return x + a[..., None] * c1 + b[..., None] * _cross(phi, c1)


def _qmul(p, q):
    """Hamilton product p q of scalar-last quaternions (scipy's convention), (n, 4)."""
    x1, y1, z1, w1 = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    x2, y2, z2, w2 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty(p.shape if p.shape == q.shape else np.broadcast_shapes(p.shape, q.shape))
    out[:, 0] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    out[:, 1] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    out[:, 2] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    out[:, 3] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    return out


def _prefix_products(q, later_on_left):
    """Inclusive prefix products of quaternions q (n, 4) in log2(n) vectorised sweeps.

    later_on_left=False: P_k = q_0 q_1 ... q_k; True: P_k = q_k ... q_1 q_0.
    """
    p = q.copy()
    d = 1
    while d < len(p):
        # _qmul reads both views into a new array before p[d:] is written: no copies needed
        if later_on_left:
            p[d:] = _qmul(p[d:], p[:-d])
        else:
            p[d:] = _qmul(p[:-d], p[d:])
        d *= 2
    return p / np.linalg.norm(p, axis=1, keepdims=True)


# -------------------------------------------------------------------- navigation part

def _lagrange_integrals(t, k, lo_node, hi_node):
    """Cubic (or lower) Lagrange quadrature weights for intervals k = [t_{k-1}, t_k].

    Stencil nodes lie in [lo_node, hi_node]. Returns (idx (n, m), J (n, 6, m)) with
    int_{t_{k-1}}^{t_{k-1} + s dt} F dt ~ dt * sum_j J[:, q, j] F[idx[:, j]] at
    s = (outer Gauss nodes, 1).
    """
    m = min(4, hi_node - lo_node + 1)
    i = k - 1
    start = np.clip(i - (m - 2) // 2, lo_node, hi_node - m + 1)
    idx, _, vdm = _vandermonde(t, i, start, m)
    vinv = np.linalg.inv(vdm)                    # L_j(s) = sum_p vinv[p, j] s^p
    s = np.concatenate([_S_OUT, [1.0]])
    p = np.arange(m)
    spow = s[:, None] ** (p + 1) / (p + 1)       # int_0^s u^p du
    return idx, np.einsum("qp,npj->nqj", spow, vinv)


def _navigate(t, phi, u_b, q_att, v, dpos, p0, gravity="wgs84"):
    """Fill q_att, v, dpos at epochs 1..N-1 (epoch 0 is set), block by block."""
    n_ep = len(t)
    q_body = Rotation.from_rotvec(phi).as_quat()  # interval k -> row k-1
    dt = np.diff(t)
    a = 0
    while a < n_ep - 1:
        # at most _BLOCK_EPOCHS epochs and _BLOCK_SECONDS s, at least one interval
        b = int(np.searchsorted(t, t[a] + _BLOCK_SECONDS, side="right")) - 1
        b = min(max(b, a + 1), n_ep - 1, a + _BLOCK_EPOCHS)
        _solve_block(t, dt, a, b, q_body, u_b, q_att, v, dpos, p0, gravity)
        a = b


def _navigate_compiled(lib, t, phi, u_b, q_att, v, dpos, p0, gravity):
    """_navigate by the compiled aligner_batch_navigate (the same blocks, sweeps and
    stopping rule)."""
    rc, diag = ins_kernel.navigate(lib, t, phi, u_b, p0, earth.GRAVITY_MODELS.index(gravity), _GAUSS,
                                   _BLOCK_SECONDS, _TOL_V_MPS, _TOL_POS_M, _MAX_SWEEPS, q_att, v, dpos)
    _diverged(rc, diag, t)


def _diverged(rc: int, diag, t) -> None:
    """StrapdownDivergedError where a compiled navigation returned ERR_DIVERGED (diag: its block)."""
    if rc == ins_kernel.ERR_DIVERGED:
        a, b = int(diag[0]), int(diag[1])
        raise StrapdownDivergedError(
            f"strapdown fixed point did not converge in block t = {t[a]:.3f}..{t[b]:.3f} s "
            f"(last change {diag[2]:.3g} m/s, {diag[3]:.3g} m)", t[0], t[b])


def _guess_block(tau_s, h, u_blk, r_blk, q_a, v_a, p_a, p0, gravity):
    """The sweeps' first guess of velocity and position offset at a block's epochs: the
    Earth terms (w_in, gravity less Coriolis, position rates) held at epoch a's, the nav
    frame turned at the constant w_in (tau_s: the intervals' mid-times from epoch a) and the
    body increments to first order. About 1e-2 m/s from the fixed point over a 5-s block
    where holding epoch a's state is metres per second off, so one sweep fewer reaches the
    tolerance; the sweeps converge to the same fixed point (to their tolerance) from either
    guess."""
    lat, hgt = p0[0] + p_a[0], p0[2] + p_a[2]
    w_ie = earth.earth_rate_ned_radps(lat)
    w_en = earth.transport_rate_ned_radps(lat, hgt, v_a)
    acc = earth.gravity_ned_mps2(lat, hgt, gravity) - _cross(2.0 * w_ie + w_en, v_a)
    q_prev = _qmul(q_a[None, :], np.concatenate([[[0.0, 0.0, 0.0, 1.0]], r_blk[:-1]]))
    dv = np.einsum("nij,nj->ni", Rotation.from_quat(q_prev).as_matrix(), u_blk.sum(axis=1))
    dv -= _cross((w_ie + w_en)[None, :] * tau_s[:, None], dv)
    v_g = v_a + np.cumsum(dv + acc * h[:, None], axis=0)
    v_mid = 0.5 * (np.concatenate([v_a[None], v_g[:-1]]) + v_g)
    p_g = p_a + np.cumsum(h[:, None] * earth.position_rate(lat, hgt, v_mid), axis=0)
    return v_g, p_g


def _solve_block(t, dt, a, b, q_body, u_b, q_att, v, dpos, p0, gravity="wgs84"):
    """Epochs a+1..b by fixed-point sweeps; epochs <= a are final."""
    k = np.arange(a + 1, b + 1)                  # intervals of the block
    rows = k - 1                                 # their rows in phi / u_b / dt
    h = dt[rows]
    lo = max(0, a - 2)
    idx, jw = _lagrange_integrals(t, k, lo, b)
    idx_rel = idx - lo                           # into the window arrays below
    jw_end = jw[:, -1:]                          # plain integration weights over the interval
    # body attitude change since epoch a, then C_k = L_k C_a R_k.
    r_blk = _prefix_products(q_body[rows], later_on_left=False)
    q_a = q_att[a]
    u_blk = u_b[rows]

    # window state (epochs lo..b); the block's first guess by _guess_block.
    win = slice(lo, b + 1)
    v_w = v[win].copy()
    p_w = dpos[win].copy()
    v_w[a - lo + 1:], p_w[a - lo + 1:] = _guess_block(t[rows] + 0.5 * h - t[a], h, u_blk, r_blk, q_a, v[a], dpos[a],
                                                      p0, gravity)
    for sweep in range(_MAX_SWEEPS):
        lat = p0[0] + p_w[:, 0]
        hgt = p0[2] + p_w[:, 2]
        w_ie = earth.earth_rate_ned_radps(lat)
        w_en = earth.transport_rate_ned_radps(lat, hgt, v_w)
        w_in = w_ie + w_en
        acc = earth.gravity_ned_mps2(lat, hgt, gravity) - _cross(2.0 * w_ie + w_en, v_w)

        zeta = h[:, None, None] * np.matmul(jw, w_in[idx_rel])  # (n, 6, 3): at s_q and s = 1
        g_int = h[:, None] * np.matmul(jw_end, acc[idx_rel])[:, 0]

        q_nav = _prefix_products(Rotation.from_rotvec(-zeta[:, -1]).as_quat(), later_on_left=True)
        q_new = _qmul(_qmul(q_nav, q_a[None, :]), r_blk)
        q_prev = np.concatenate([q_a[None], q_new[:-1]])
        c_prev = Rotation.from_quat(q_prev).as_matrix()
        # velocity increment: int exp(-[zeta(tau) x]) C_{k-1} (body integrand) dtau
        x_n = np.matmul(u_blk, np.transpose(c_prev, (0, 2, 1)))
        dv = _rot_apply(-zeta[:, :-1], x_n).sum(axis=1) + g_int

        v_new = v[a] + np.cumsum(dv, axis=0)
        blk = slice(a - lo + 1, None)
        dv_change = np.abs(v_new - v_w[blk]).max()
        # the position rates from this sweep's velocities (Gauss-Seidel): a first guess
        # that holds the block at epoch a's velocity is metres off in position after one
        # sweep, which costs about two sweeps more when the position waits for the next
        v_w[blk] = v_new
        prate = earth.position_rate(lat, hgt, v_w)
        p_int = h[:, None] * np.matmul(jw_end, prate[idx_rel])[:, 0]
        p_new = dpos[a] + np.cumsum(p_int, axis=0)
        # the change in metres by the radii at the sweep's start (a relative difference ~1e-7
        # from the new latitude's; the compiled kernel has them from the sweep's Earth terms)
        rn, re = earth.radii_m(lat[blk])
        dp = p_new - p_w[blk]
        dp_change = max(np.abs(dp[:, 0] * rn).max(), np.abs(dp[:, 1] * re).max(), np.abs(dp[:, 2]).max())
        p_w[blk] = p_new
        if sweep > 0 and dv_change < _TOL_V_MPS + 1e-13 * np.abs(v_new).max() and dp_change < _TOL_POS_M:
            break
    else:
        raise StrapdownDivergedError(
            f"strapdown fixed point did not converge in block t = {t[a]:.3f}..{t[b]:.3f} s "
            f"(last change {dv_change:.3g} m/s, {dp_change:.3g} m)", t[0], t[b])
    q_att[a + 1:b + 1] = q_new
    v[a + 1:b + 1] = v_new
    dpos[a + 1:b + 1] = p_new
