"""Python reference of the C runtime (c/aligner_runtime.c): a causal (streaming) slave INS
and the per-epoch differential pipeline, statement for statement the same arithmetic.

Two entry points:

- :func:`integrate` -- the streaming strapdown, a drop-in for aligner.core.ins.integrate
  (differential.py uses it with the setting ``ins="streaming"``). Causal: epoch k uses
  only samples up to k.
- :func:`run` -- the whole C pipeline (INS, errors, central-difference rates, generated
  bias solve, scheduled low-pass) on one record, epoch for epoch what
  aligner_runtime_step produces; tests/test_c_runtime.py checks the C backend against it.

The algorithm (c/README.md has the notes). For the step [t_{k-1}, t_k], dt, s = (tau -
t_{k-1}) / dt in [0, 1]:

1. Body part, from the samples up to k only (causal). A cubic model through the last
   m <= 4 nodes (fewer in the first steps): ``instant`` -- the rates at epochs k-3..k,
   integrated to the angle and velocity increments alpha(s), nu(s) (quartics);
   ``mean-prev`` / ``mean-next`` -- the running integrals at the interval ends
   t_{k-3}..t_k (so the increment over the step stays the sample times dt exactly).
   Equal steps (to 1e-9) use the interpolation weights of nodes -2, -1, 0, 1 computed
   once. Rotation vector phi(s) = alpha + 1/2 int_0^s alpha x alpha' (Bortz to the
   coning term) for the polynomial, through s^5 (the s^6 and s^7 terms are O(dt^6),
   below the third Bortz term, O(dt^5), left out too); body velocity increment int_0^1
   exp([phi(s) x]) nu'(s) ds by 2-point Gauss-Legendre (exact for nu'(s), a cubic; the
   rest of degree >= 4 in s is O(dt^5) per step) with exp to third order; nu'(s) at the
   two nodes straight from the nodes' values by weights computed with the table.
2. Earth terms (radii, Somigliana gravity, w_ie, w_en; generated/ code, the latitude's
   sine and cosine from :func:`sincos`, the C runtime's aligner_sincos) at the
   interval's midpoint, the velocity, latitude and height linearly extrapolated from
   epochs k-2 and k-1 (at the first step: the values at k-1).
3. Velocity: v_k = v_{k-1} + (u - 1/2 zeta x u) - (2 w_ie + w_en) x v_mid dt + g dt,
   u = C_{k-1} dv_b, zeta = (w_ie + w_en) dt (the n-frame's turn over the step).
4. Position: trapezoid of the velocity, radii at the midpoint.
5. Attitude quaternion: q_k = q(-zeta) q_{k-1} q(phi), normalised.

The body part is fourth order in steady state; the first steps (2-3 nodes) are lower
order and the Earth-term extrapolation is second order with a tiny constant, so
halving the step divides the error by 4 to 16 (tests/test_c_runtime.py).

Errors and rates: eps by aligner.misalignment (generated; the master's C_b^n from the
sines and cosines of :func:`sincos`, which the nonlinear bias solve takes too), dv, dp slave minus master;
eps' and dv' at epoch k by numpy.gradient's second-order formula on epochs k-1, k, k+1
(one-sided second order at the first and last epochs), so the C runtime produces epoch
k's estimate at step k+1. The per-epoch pieces after the INS are pure functions of each
epoch's numbers, evaluated here over all epochs at once: the same arithmetic as the C
loop. The low-pass is the recursion y_k = a_k y_{k-1} + (1 - a_k) x_k with math.exp
(numpy's exp can differ from libm's by an ulp).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.columns import IMU_SAMPLES, INSTANT, MEAN_PREV
from ..core.data import ImuData, NavSolution, NavState
from ..core.earth import GRAVITY_MODELS, POLE_MARGIN_RAD, gravity_ned_mps2
from ..core.errors import InsRunawayError
from ..core.misalignment import misalignment, misalignment_dcm
from ..core.rotations import wrap_pi
from ..core.samples import at_epochs
from ..core.settings import LOWPASS_GROWTH, LOWPASS_TAU_S
from ..generated import bias_solve as _bias
from ..generated import earth as _earth

#: what a sample means (aligner.core.columns.IMU_SAMPLES)
SAMPLES = IMU_SAMPLES

#: epochs at the start of each slave INS run left out of the differential method's mean
#: (c/aligner_runtime.h ALIGNER_MEAN_START_EPOCHS): the one-sided difference at the start
#: and this causal INS's shortest rate models, whose errors an average would keep.
MEAN_START_EPOCHS = 2
#: |v|^2 below which the rotation-vector quaternion uses its series 1 - n2 / 8, 1/2 - n2 / 48
#: (c/aligner_ins.c: the next terms would not change either value by a bit there)
QUAT_SERIES_N2 = 1e-8
#: |v|^2 below which it uses the Taylor series through |v|^8 instead of math.cos and math.sin
#: (c/aligner_ins.c QUAT_TAYLOR_N2: the first omitted terms are below 3e-20 of the values)
QUAT_TAYLOR_N2 = 1e-2
#: Gauss-Legendre nodes and weights on [0, 1], 2 points (c/aligner_ins.c)
GL_N = 2
GL_X = (0.21132486540518713, 0.7886751345948129)
GL_W = (0.5, 0.5)
INV6 = 1.0 / 6.0
INV24 = 1.0 / 24.0


# ----------------------------------------------------------------- small algebra

#: aligner_sincos (c/aligner_ins.c): its limit, pi/2 in two parts, the rounding constant
#: and fdlibm's polynomial coefficients of sin and cos on [-pi/4, pi/4]
SC_LIMIT = 1e3
SC_INVPIO2 = 0.6366197723675814
SC_PIO2_1 = 1.5707963267341256
SC_PIO2_1T = 6.077100506506192e-11
SC_ROUND = 6755399441055744.0


def sincos(x):
    """(sin x, cos x) of the C runtime's aligner_sincos (c/aligner_ins.c has the method and
    its error, at most 3e-16 absolute for |x| <= 1e3), the same IEEE-754 operations in the
    same order, element-wise over an array: bit for bit what the C code returns."""
    x = np.asarray(x, dtype=float)
    fn = (x * SC_INVPIO2 + SC_ROUND) - SC_ROUND
    inside = np.abs(x) <= SC_LIMIT
    quad = (np.where(inside, fn, 0.0).astype(np.int64) + 1024) & 3
    r = (x - fn * SC_PIO2_1) - fn * SC_PIO2_1T
    z = r * r
    sr = r + z * r * (-0.16666666666666632 + z * (0.00833333333332249 + z * (-0.0001984126982985795
                      + z * (2.7557313707070068e-06 + z * (-2.5050760253406863e-08 + z * 1.58969099521155e-10)))))
    w = z * z
    hz = 0.5 * z
    ww = 1.0 - hz
    cr = ww + (((1.0 - ww) - hz) + z * (z * (0.0416666666666666 + z * (-0.001388888888887411
                                        + z * 2.480158728947673e-05)) + w * w * (-2.7557314351390663e-07
                                        + z * (2.087572321298175e-09 + z * -1.1359647557788195e-11))))
    s = np.choose(quad, (sr, cr, -sr, -cr))
    c = np.choose(quad, (cr, -sr, -cr, sr))
    with np.errstate(invalid="ignore"):
        return np.where(inside, s, np.sin(x)), np.where(inside, c, np.cos(x))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _quat_from_rotvec(v):
    n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if n2 < QUAT_SERIES_N2:
        c = 1.0 - n2 / 8.0
        s = 0.5 - n2 / 48.0
    elif n2 < QUAT_TAYLOR_N2:
        c = 1.0 - n2 * (0.125 - n2 * (1.0 / 384.0 - n2 * (1.0 / 46080.0 - n2 * (1.0 / 10321920.0))))
        s = 0.5 - n2 * (1.0 / 48.0 - n2 * (1.0 / 3840.0 - n2 * (1.0 / 645120.0 - n2 * (1.0 / 185794560.0))))
    else:
        n = math.sqrt(n2)
        c = math.cos(0.5 * n)
        s = math.sin(0.5 * n) / n
    return (c, s * v[0], s * v[1], s * v[2])


def _quat_mul(a, b):
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


def dcm_from_trig(s, c):
    """C_b^n (..., 3, 3) from the sines s and cosines c (..., 3) of roll, pitch, yaw: the C
    runtime's dcm_from_trig (the products grouped as generated dcm_from_euler groups them)."""
    s, c = np.asarray(s, dtype=float), np.asarray(c, dtype=float)
    s0, s1, s2 = s[..., 0], s[..., 1], s[..., 2]
    c0, c1, c2 = c[..., 0], c[..., 1], c[..., 2]
    d = np.stack([c2 * c1, -s2 * c0 + s1 * (c2 * s0), s1 * (c2 * c0) + s2 * s0,
                  c1 * s2, s1 * (s2 * s0) + c2 * c0, s2 * c0 * s1 - c2 * s0,
                  -s1, c1 * s0, c1 * c0], axis=-1)
    return d.reshape(s.shape[:-1] + (3, 3))


def quat_from_euler(rpy):
    """Quaternion (w, x, y, z) of C_b^n = Rz(yaw) Ry(pitch) Rx(roll), rpy in rad."""
    cr, sr = math.cos(0.5 * rpy[0]), math.sin(0.5 * rpy[0])
    cp, sp = math.cos(0.5 * rpy[1]), math.sin(0.5 * rpy[1])
    cy, sy = math.cos(0.5 * rpy[2]), math.sin(0.5 * rpy[2])
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _dcm_from_quat(q):
    w, x, y, z = q
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def dcm_from_quaternions(quats) -> np.ndarray:
    """C_b^n (N, 3, 3) of unit quaternions (N, 4) (w, x, y, z): _dcm_from_quat's
    operations (the C runtime's aligner_dcm_from_quat), vectorised."""
    w, x, y, z = np.asarray(quats, dtype=float).T
    c = np.stack([1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
                  2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
                  2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)], axis=-1)
    return c.reshape(-1, 3, 3)


def euler_from_quat(q):
    """(roll, pitch, yaw) rad, ZYX, of a unit quaternion (w, x, y, z) body -> NED."""
    c = _dcm_from_quat(q)
    return (math.atan2(c[7], c[8]), math.atan2(-c[6], math.sqrt(c[7] * c[7] + c[8] * c[8])),
            math.atan2(c[3], c[0]))


def quat_mul(a, b):
    """Hamilton product a b of quaternions (w, x, y, z): C(a b) = C(a) C(b)."""
    return _quat_mul(a, b)


def quat_from_rotvec(v):
    """Quaternion (w, x, y, z) of the rotation vector v (rad), as the C runtime forms it."""
    return _quat_from_rotvec(v)


def rotvec_between(q_master, q_slave):
    """eps (rad, NED) with C_slave = exp([eps x]) C_master, from the two attitude
    quaternions (w, x, y, z): the rotation vector of q_slave conj(q_master). Unlike the
    log map of Euler angles it has no singularity at pitch +-90 deg (c/aligner_ins.c
    computes it statement for statement)."""
    m = (q_master[0], -q_master[1], -q_master[2], -q_master[3])
    r = _quat_mul(q_slave, m)
    if r[0] < 0.0:
        r = (-r[0], -r[1], -r[2], -r[3])
    n = math.sqrt(r[1] * r[1] + r[2] * r[2] + r[3] * r[3])
    k = 2.0 * math.atan2(n, r[0]) / n if n > 0.0 else 2.0 / r[0]
    return (k * r[1], k * r[2], k * r[3])


def _f(x) -> float:
    return float(x)


def _earth_terms(lat, h, v, gravity="wgs84"):
    """(radii, g, w_ie, w_en, cos lat): g the down component of gravity for "wgs84" (the C
    runtime's generated Somigliana, all from one sine and cosine of lat as the C runtime
    takes them: sincos and generated strapdown_earth_trig), else the NED vector of
    aligner.core.earth."""
    if gravity == "wgs84":
        sin_lat, cos_lat = sincos(lat)
        radii, g, wie, wen = _earth.strapdown_earth_trig(sin_lat, cos_lat, h, np.array(v))
        g = _f(g)
    else:
        radii = _earth.earth_radii(lat)
        g = tuple(map(_f, gravity_ned_mps2(lat, h, gravity)))
        wie = _earth.earth_rate_ned(lat)
        wen = _earth.transport_rate_ned(lat, h, np.array(v))
        cos_lat = math.cos(lat)
    return (_f(radii[0]), _f(radii[1])), g, tuple(map(_f, wie)), tuple(map(_f, wen)), _f(cos_lat)


# ----------------------------------------------------------------- the INS

def _lagrange_basis(m, s):
    """L[j][d]: coefficient of s^d of the Lagrange basis polynomial j through nodes s[:m]."""
    L = [[0.0] * 4 for _ in range(4)]
    for j in range(m):
        b = [1.0, 0.0, 0.0, 0.0]
        den = 1.0
        deg = 0
        for i in range(m):
            if i == j:
                continue
            for d in range(deg + 1, 0, -1):
                b[d] = b[d - 1] - s[i] * b[d]
            b[0] = -s[i] * b[0]
            deg += 1
            den = den * (s[j] - s[i])
        for d in range(deg + 1):
            L[j][d] = b[d] / den
    return L


def increment_table(instant: bool, m: int, s):
    """T[j][d], d = 0..4: weight of node j's value in the coefficient of s^d of the
    increment polynomial (instant: rate values, integrated, T = L[j][d-1] / d; interval
    means: running-integral values, T = L[j][d])."""
    L = _lagrange_basis(m, s)
    T = [[0.0] * 5 for _ in range(4)]
    for j in range(4):
        for d in range(1, 5):
            T[j][d] = L[j][d - 1] / float(d) if instant else (L[j][d] if d < 4 else 0.0)
    return T


def node_weights(T):
    """V[g][j]: weight of node j's value in nu'(s) at the Gauss-Legendre node s = GL_X[g]
    (before the scale), sum_d d T[j][d] GL_X[g]^(d-1) by Horner (c/aligner_ins.c node_weights):
    the velocity integrand needs no coefficients of nu(s)."""
    return [[T[j][1] + sq * (2.0 * T[j][2] + sq * (3.0 * T[j][3] + sq * (4.0 * T[j][4]))) for j in range(4)]
            for sq in GL_X]


#: the increment tables of the uniform nodes -2, -1, 0, 1
UNIFORM_TABLES = {True: increment_table(True, 4, [-2.0, -1.0, 0.0, 1.0]),
                  False: increment_table(False, 4, [-2.0, -1.0, 0.0, 1.0])}
#: their node weights of nu', by (instant, GL_X) (a test swaps in other nodes)
_UNIFORM_NODE_WEIGHTS: dict = {}


def _uniform_node_weights(instant: bool):
    key = (instant, tuple(GL_X))
    if key not in _UNIFORM_NODE_WEIGHTS:
        _UNIFORM_NODE_WEIGHTS[key] = node_weights(UNIFORM_TABLES[instant])
    return _UNIFORM_NODE_WEIGHTS[key]


def increment_polys(samples, t, f, w, k):
    """(a, fv): the coefficients a[d] (d = 0..4, 3-vectors) of the angle increment since
    t_{k-1} as a polynomial in s = (tau - t_{k-1}) / dt, and the velocity increment's
    derivative nu'(s) at the Gauss-Legendre nodes, fv[g] (c/aligner_ins.c: increment_polys)."""
    t_prev = t[k - 1]
    dt = t[k] - t_prev
    instant = samples == INSTANT
    mean_prev = samples == MEAN_PREV
    avail = k + 1 if instant else (k + 2 if mean_prev else k + 1)
    m = min(avail, 4)
    uniform = m == 4
    t_end = [0.0] * 4
    sn = [0.0] * 4
    for j in range(m):
        e = k - m + 1 + j
        t_end[j] = t[e] if e >= 0 else t[0] - (t[1] - t[0])
        sn[j] = (t_end[j] - t_prev) / dt
        if abs(sn[j] - float(j - 2)) > 1e-9:
            uniform = False
    T = UNIFORM_TABLES[instant] if uniform else increment_table(instant, m, sn)
    V = _uniform_node_weights(instant) if uniform else node_weights(T)
    yw = [[0.0] * 3 for _ in range(4)]
    yf = [[0.0] * 3 for _ in range(4)]
    if instant:
        for j in range(m):
            e = k - m + 1 + j
            yw[j] = list(w[e])
            yf[j] = list(f[e])
    else:
        ws, fs = (w[k], f[k]) if mean_prev else (w[k - 1], f[k - 1])
        for q in range(3):
            yw[m - 1][q] = ws[q] * dt
            yf[m - 1][q] = fs[q] * dt
        for j in range(m - 3, -1, -1):
            cover = k - m + 2 + j if mean_prev else k - m + 1 + j
            di = t_end[j + 1] - t_end[j]
            for q in range(3):
                yw[j][q] = yw[j + 1][q] - w[cover][q] * di
                yf[j][q] = yf[j + 1][q] - f[cover][q] * di
    scale = dt if instant else 1.0
    a = [(0.0, 0.0, 0.0)]
    for d in range(1, 5):
        a.append(tuple(scale * (T[0][d] * yw[0][q] + T[1][d] * yw[1][q] + T[2][d] * yw[2][q]
                                + T[3][d] * yw[3][q]) for q in range(3)))
    fv = [tuple(scale * (Vg[0] * yf[0][q] + Vg[1] * yf[1][q] + Vg[2] * yf[2][q] + Vg[3] * yf[3][q])
                for q in range(3)) for Vg in V]
    return a, fv


def body_increments(samples, t, f, w, k):
    """(phi rad, dv_b m/s): rotation vector of the body from t_{k-1} to t_k and the
    velocity increment in the body axes of t_{k-1} (c/aligner_runtime.c: strapdown, 1)."""
    a, fvn = increment_polys(samples, t, f, w, k)
    # ph[d] (d = 1..5): the coefficient of s^d of phi(s), alpha's plus the coning terms
    # (j - i) / (2 (i + j)) a_i x a_j through s^5 (the pairs of s^6 and s^7 are O(dt^6),
    # below the third Bortz term: c/aligner_ins.c), by Horner; fvn[g]: nu' at the
    # Gauss-Legendre node g (the C code's operations in its order)
    c12, c13, c14 = _cross(a[1], a[2]), _cross(a[1], a[3]), _cross(a[1], a[4])
    c23 = _cross(a[2], a[3])
    ph = [None, a[1], a[2], tuple(a[3][i] + (1.0 / 6.0) * c12[i] for i in range(3)),
          tuple(a[4][i] + 0.25 * c13[i] for i in range(3)),
          tuple(0.3 * c14[i] + 0.1 * c23[i] for i in range(3))]
    dvb = [0.0, 0.0, 0.0]
    for g in range(GL_N):
        sq = GL_X[g]
        pv = tuple(sq * (ph[1][i] + sq * (ph[2][i] + sq * (ph[3][i] + sq * (ph[4][i] + sq * ph[5][i]))))
                   for i in range(3))
        fv = fvn[g]
        n2 = pv[0] * pv[0] + pv[1] * pv[1] + pv[2] * pv[2]
        s1 = 1.0 - n2 * INV6
        s2 = 0.5 - n2 * INV24
        pf = _cross(pv, fv)
        ppf = _cross(pv, pf)
        for i in range(3):
            dvb[i] = dvb[i] + GL_W[g] * (fv[i] + s1 * pf[i] + s2 * ppf[i])
    phi = tuple(ph[1][i] + ph[2][i] + ph[3][i] + ph[4][i] + ph[5][i] for i in range(3))
    return phi, tuple(dvb)


def _step(samples, t, f, w, k, q, v, lat, lon, h, vp, latp, hp, gravity="wgs84"):
    """One strapdown step k-1 -> k (c/aligner_runtime.c: strapdown). t, f, w: the
    records (lists of floats / 3-tuples); q, v, lat, lon, h: the state at k-1; vp, latp,
    hp: the state at k-2 (None at k = 1). Returns (q, v, lat, lon, h) at k."""
    dt = t[k] - t[k - 1]
    have_pp = k >= 2
    phi, dvb = body_increments(samples, t, f, w, k)

    if have_pp:
        r = dt / (2.0 * (t[k - 1] - t[k - 2]))
        vm = tuple(v[i] + r * (v[i] - vp[i]) for i in range(3))
        latm = lat + r * (lat - latp)
        hm = h + r * (h - hp)
    else:
        vm, latm, hm = tuple(v), lat, h
    radii, g, wie, wen, cos_latm = _earth_terms(latm, hm, vm, gravity)
    zeta = tuple((wie[i] + wen[i]) * dt for i in range(3))
    w2 = tuple(2.0 * wie[i] + wen[i] for i in range(3))

    c = _dcm_from_quat(q)
    u = tuple(c[3 * i] * dvb[0] + c[3 * i + 1] * dvb[1] + c[3 * i + 2] * dvb[2] for i in range(3))
    zu = _cross(zeta, u)
    cor = _cross(w2, vm)
    vn = [v[i] + (u[i] - 0.5 * zu[i]) + (-cor[i]) * dt for i in range(3)]
    if gravity == "wgs84":
        vn[2] = vn[2] + g * dt
    else:
        vn = [vn[i] + g[i] * dt for i in range(3)]

    h_new = h - dt * 0.5 * (v[2] + vn[2])
    lat_new = lat + dt * 0.5 * (v[0] + vn[0]) / (radii[0] + hm)
    lon_new = lon + dt * 0.5 * (v[1] + vn[1]) / ((radii[1] + hm) * cos_latm)

    qn = _quat_from_rotvec(tuple(-z for z in zeta))
    qb = _quat_from_rotvec(phi)
    qq = _quat_mul(qn, _quat_mul(q, qb))
    nrm = math.sqrt(qq[0] * qq[0] + qq[1] * qq[1] + qq[2] * qq[2] + qq[3] * qq[3])
    return tuple(x / nrm for x in qq), tuple(vn), lat_new, lon_new, h_new


def integrate(t_s, f_b_mps2, w_ib_b_radps, initial: NavState, imu_samples: str = INSTANT, *,
              q0_wxyz=None, return_quaternions: bool = False, gravity: str = "wgs84"):
    """Streaming (causal) strapdown of the C runtime (module docstring).

    t_s (N,) strictly increasing, s; f_b_mps2 (N, 3) specific force, body, m/s^2;
    w_ib_b_radps (N, 3) body rate, rad/s; initial: the state at t_s[0] (ZYX attitude rad,
    NED velocity m/s, lat/lon rad, h m); imu_samples: "instant" | "mean-prev" |
    "mean-next". Returns the NavSolution at the N epochs (attitude as ZYX Euler angles
    of the propagated quaternion). Same interface as aligner.core.ins.integrate.
    q0_wxyz: the initial attitude as a quaternion (w, x, y, z), instead of initial's
    Euler angles (exact at pitch +-90 deg, where Euler angles lose digits);
    return_quaternions: also return the attitude quaternions (N, 4), (w, x, y, z).
    gravity: the gravity model (aligner.core.earth.GRAVITY_MODELS); the C runtime has "wgs84" only.
    """
    if gravity not in GRAVITY_MODELS:
        raise ValueError(f"gravity must be one of {GRAVITY_MODELS}, got {gravity!r}")
    if imu_samples not in SAMPLES:
        raise ValueError(f"imu_samples must be one of {SAMPLES}, got {imu_samples!r}")
    t = [float(x) for x in np.asarray(t_s, dtype=float).reshape(-1)]
    n = len(t)
    fa = np.asarray(f_b_mps2, dtype=float).reshape(n, 3)
    wa = np.asarray(w_ib_b_radps, dtype=float).reshape(n, 3)
    if not (np.all(np.isfinite(fa)) and np.all(np.isfinite(wa)) and np.all(np.isfinite(t))):
        raise ValueError("IMU samples and times must be finite")
    if n > 1 and not all(b > a for a, b in zip(t, t[1:])):
        raise ValueError("t_s must be strictly increasing")
    f = [tuple(map(float, r)) for r in fa]
    w = [tuple(map(float, r)) for r in wa]
    if q0_wxyz is None:
        q = quat_from_euler([float(x) for x in np.asarray(initial.rpy_rad).reshape(3)])
    else:
        q = tuple(float(x) for x in q0_wxyz)
    quats = np.empty((n, 4))
    quats[0] = q
    v = tuple(float(x) for x in np.asarray(initial.v_ned_mps).reshape(3))
    lat, lon, h = float(initial.lat_rad), float(initial.lon_rad), float(initial.h_m)
    if abs(lat) >= math.pi / 2 - POLE_MARGIN_RAD:
        raise ValueError("initial latitude must be off the poles (NED is singular there)")
    rpy = np.empty((n, 3))
    vel = np.empty((n, 3))
    pos = np.empty((n, 3))
    rpy[0], vel[0], pos[0] = euler_from_quat(q), v, (lat, lon, h)
    vp = latp = hp = None
    for k in range(1, n):
        state = _step(imu_samples, t, f, w, k, q, v, lat, lon, h, vp, latp, hp, gravity)
        vp, latp, hp = v, lat, h
        q, v, lat, lon, h = state
        if abs(lat) >= math.pi / 2 - POLE_MARGIN_RAD:
            raise InsRunawayError(f"the slave INS reached a pole at t = {t[k]:g} s", "pole", t[0], t[k])
        rpy[k], vel[k], pos[k] = euler_from_quat(q), v, (lat, lon, h)
        quats[k] = q
    sol = NavSolution(t_s=np.asarray(t), rpy_rad=rpy, v_ned_mps=vel,
                      lat_rad=pos[:, 0].copy(), lon_rad=pos[:, 1].copy(), h_m=pos[:, 2].copy())
    return (sol, quats) if return_quaternions else sol


# ----------------------------------------------------------------- the pipeline

@dataclass
class StreamingOutput:
    """Per-epoch results of :func:`run` at the N epochs (what the C runtime emits).

    t_s (N,) s; acc_mps2, gyro_radps (N, 3) filtered biases (body); raw_acc_mps2,
    raw_gyro_radps (N, 3) per-epoch biases; eps_rad (N, 3) misalignment (NED, rad);
    dv_mps (N, 3) velocity error (NED, m/s); tau_s (N,) the averaging's memory, s; nav:
    the slave INS solution.
    """

    t_s: np.ndarray
    acc_mps2: np.ndarray
    gyro_radps: np.ndarray
    raw_acc_mps2: np.ndarray
    raw_gyro_radps: np.ndarray
    eps_rad: np.ndarray
    dv_mps: np.ndarray
    tau_s: np.ndarray
    nav: NavSolution


def gradient_coefficients(t: np.ndarray):
    """(a, b, c) (N,) each: x'_k = a_k x_{j0} + b_k x_{j0+1} + c_k x_{j0+2} with j0 = k-1
    inside, 0 at the first epoch, N-3 at the last (numpy.gradient, edge_order=2)."""
    n = len(t)
    a, b, c = np.empty(n), np.empty(n), np.empty(n)
    dx1, dx2 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    a[1:-1] = -(dx2) / (dx1 * (dx1 + dx2))
    b[1:-1] = (dx2 - dx1) / (dx1 * dx2)
    c[1:-1] = dx1 / (dx2 * (dx1 + dx2))
    d1, d2 = t[1] - t[0], t[2] - t[1]
    a[0] = -(2.0 * d1 + d2) / (d1 * (d1 + d2))
    b[0] = (d1 + d2) / (d1 * d2)
    c[0] = -d1 / (d2 * (d1 + d2))
    d1, d2 = t[-2] - t[-3], t[-1] - t[-2]
    a[-1] = (d2) / (d1 * (d1 + d2))
    b[-1] = -(d2 + d1) / (d1 * d2)
    c[-1] = (2.0 * d2 + d1) / (d2 * (d1 + d2))
    return a, b, c


def _rates(t, x):
    a, b, c = gradient_coefficients(t)
    n = len(t)
    j0 = np.clip(np.arange(n) - 1, 0, n - 3)
    return a[:, None] * x[j0] + b[:, None] * x[j0 + 1] + c[:, None] * x[j0 + 2]


def run(master: NavSolution, slave: ImuData, lowpass_tau_s: float = LOWPASS_TAU_S, lowpass_growth: float = LOWPASS_GROWTH,
        lowpass_init: str = "zero", misalignment_order="exact", solve: str = "nonlinear",
        imu_samples: str | None = None, filter: str = "mean") -> StreamingOutput:
    """The C runtime's pipeline in Python on one record (module docstring).

    master: the master's NavSolution on the slave's epochs (same t_s); slave: ImuData
    (body axes; its .samples unless imu_samples is given). Settings as
    aligner.estimators.differential.DifferentialSettings (solve "nonlinear" | "linear").
    Returns a :class:`StreamingOutput` with every epoch.
    """
    samples = imu_samples or slave.samples
    t = np.asarray(slave.t_s, dtype=float)
    if len(t) < 3:
        raise ValueError("need at least 3 epochs")
    if not np.array_equal(np.asarray(master.t_s, dtype=float), t):
        raise ValueError("master and slave must be on the same epochs")
    if solve not in ("nonlinear", "linear"):
        raise ValueError(f"solve must be 'nonlinear' or 'linear', got {solve!r}")
    f = np.asarray(slave.f_b_mps2, dtype=float)
    nav, quats = integrate(t, f, slave.w_ib_b_radps, master.at(0), samples, return_quaternions=True)
    # the master's sines and cosines as the C runtime takes them (sincos, once per epoch)
    sin_rpy, cos_rpy = sincos(master.rpy_rad)
    sin_lat, cos_lat = sincos(master.lat_rad)
    if misalignment_order == "exact":       # from the DCMs, as the C runtime takes it
        eps = misalignment_dcm(master.rpy_rad, dcm_from_quaternions(quats), master_dcm=dcm_from_trig(sin_rpy, cos_rpy))
    else:
        eps = misalignment(master.rpy_rad, nav.rpy_rad, order=misalignment_order)
    dv = nav.v_ned_mps - master.v_ned_mps
    dp = np.column_stack([nav.lat_rad - master.lat_rad, wrap_pi(nav.lon_rad - master.lon_rad),
                          nav.h_m - master.h_m])
    rates = (_rates(t, eps), _rates(t, dv))
    if solve == "linear":
        b_a, b_g = _bias.bias_solve_linear(master.rpy_rad, master.v_ned_mps, master.lat_rad, master.h_m,
                                           at_epochs(f, samples), eps, dv, dp, *rates)
    else:
        b_a, b_g = _bias.bias_solve_nonlinear_trig(sin_rpy, cos_rpy, sin_lat, cos_lat, master.v_ned_mps, master.h_m,
                                                   at_epochs(f, samples), eps, dv, dp, *rates)
    x = np.hstack([b_a, b_g])
    y = np.empty_like(x)
    tau = np.empty(len(t))
    if filter not in ("mean", "lowpass"):
        raise ValueError(f"filter must be 'mean' or 'lowpass', got {filter!r}")
    yk = x[0].tolist() if (filter == "mean" or lowpass_init == "first") else [0.0] * 6
    window = 0.0
    for k in range(len(t)):
        dt = t[1] - t[0] if k == 0 else t[k] - t[k - 1]
        if filter == "mean":
            # y_k = y_{k-1} + (dt_k / W_k)(x_k - y_{k-1}), W_k the window; the first
            # MEAN_START_EPOCHS epochs are left out (y = x while the window is empty)
            if k >= MEAN_START_EPOCHS:
                window += dt
                a = 1.0 - dt / window
            else:
                a = 0.0
            tk = window
        else:
            tk = lowpass_growth * (t[k] - t[0])
            if tk < lowpass_tau_s:
                tk = lowpass_tau_s
            a = math.exp(-dt / tk)
        xk = x[k]
        yk = [a * yk[i] + (1.0 - a) * float(xk[i]) for i in range(6)]
        y[k] = yk
        tau[k] = tk
    return StreamingOutput(t_s=t, acc_mps2=y[:, :3], gyro_radps=y[:, 3:], raw_acc_mps2=b_a, raw_gyro_radps=b_g,
                           eps_rad=eps, dv_mps=dv, tau_s=tau, nav=nav)
