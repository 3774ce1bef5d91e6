"""Python reference of the C runtime (c/aligner_runtime.c): a causal (streaming) slave INS
and the per-epoch differential pipeline, statement for statement the same arithmetic.

Two entry points:

- :func:`integrate` -- the streaming strapdown, a drop-in for aligner.ins.integrate
  (differential.py uses it with the setting ``ins="streaming"``). Causal: epoch k uses
  only samples up to k (instant, mean-prev) or k-1 (mean-next).
- :func:`run` -- the whole C pipeline (INS, errors, central-difference rates, generated
  bias solve, scheduled low-pass) on one record, epoch for epoch what
  aligner_runtime_step produces; tests/test_c_runtime.py checks the C backend against it.

The algorithm (c/README.md has the derivation notes). For the step [t_{k-1}, t_k], dt:

1. Body increments. ``instant`` (rates linear between samples): dtheta = (w_{k-1} + w_k)
   dt / 2, dnu likewise; coning (dt^2/12) w_{k-1} x w_k; sculling (dt^2/12) (w_{k-1} x
   f_k + f_{k-1} x w_k) -- the exact integrals of the linear rate model.
   ``mean-prev`` (sample k = mean over [t_{k-1}, t_k]): dtheta = w_k dt exactly, and the
   two-sample forms with the previous interval's increments: coning dtheta_p x dtheta /
   12, sculling (dtheta_p x dnu + dnu_p x dtheta) / 12 (sample 0's interval is taken as
   long as the first step). ``mean-next``: the same with sample k-1 for the interval
   (no coning/sculling on the first step, which has no previous interval).
   Rotation vector phi = dtheta + coning; body velocity increment dv_b = dnu + 1/2
   dtheta x dnu + sculling.
2. Earth terms (radii, Somigliana gravity, w_ie, w_en; generated/ code) at the
   interval's midpoint, the velocity, latitude and height linearly extrapolated from
   epochs k-2 and k-1 (at the first step: the values at k-1).
3. Velocity: v_k = v_{k-1} + (u - 1/2 zeta x u) - (2 w_ie + w_en) x v_mid dt + g dt,
   u = C_{k-1} dv_b, zeta = (w_ie + w_en) dt (the n-frame's turn over the step).
4. Position: trapezoid of the velocity, radii at the midpoint.
5. Attitude quaternion: q_k = q(-zeta) q_{k-1} q(phi), normalised.

Local error O(dt^3) (second order globally) for smooth motion; exact for constant
rates up to the Earth-term extrapolation, which is O(dt^3) per step.

Errors and rates: eps by aligner.misalignment (generated), dv, dp slave minus master;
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

from .data import ImuData, NavSolution, NavState
from .generated import bias_solve as _bias
from .generated import earth as _earth
from .misalignment import misalignment, wrap_pi

SAMPLES = ("instant", "mean-prev", "mean-next")
#: |v|^2 below which the rotation-vector quaternion uses its series (c/aligner_runtime.c)
QUAT_SERIES_N2 = 1e-8
#: latitude margin of the NED mechanization, rad
POLE_MARGIN_RAD = 1e-6


# ----------------------------------------------------------------- small algebra

def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _quat_from_rotvec(v):
    n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if n2 < QUAT_SERIES_N2:
        c = 1.0 - n2 / 8.0 + n2 * n2 / 384.0
        s = 0.5 - n2 / 48.0 + n2 * n2 / 3840.0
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


def euler_from_quat(q):
    """(roll, pitch, yaw) rad, ZYX, of a unit quaternion (w, x, y, z) body -> NED."""
    c = _dcm_from_quat(q)
    return (math.atan2(c[7], c[8]), math.atan2(-c[6], math.sqrt(c[7] * c[7] + c[8] * c[8])),
            math.atan2(c[3], c[0]))


def _f(x) -> float:
    return float(x)


def _earth_terms(lat, h, v):
    radii = _earth.earth_radii(lat)
    g = _f(_earth.normal_gravity(lat, h))
    wie = _earth.earth_rate_ned(lat)
    wen = _earth.transport_rate_ned(lat, h, np.array(v))
    return (_f(radii[0]), _f(radii[1])), g, tuple(map(_f, wie)), tuple(map(_f, wen))


# ----------------------------------------------------------------- the INS

def _step(samples, t, f, w, k, q, v, lat, lon, h, vp, latp, hp):
    """One strapdown step k-1 -> k (c/aligner_runtime.c: strapdown). t, f, w: the
    records (lists of floats / 3-tuples); q, v, lat, lon, h: the state at k-1; vp, latp,
    hp: the state at k-2 (None at k = 1). Returns (q, v, lat, lon, h) at k."""
    dt = t[k] - t[k - 1]
    have_pp = k >= 2
    wp, fp, wc, fc = w[k - 1], f[k - 1], w[k], f[k]
    if samples == "instant":
        s12 = dt * dt / 12.0
        dth = tuple((wp[i] + wc[i]) * 0.5 * dt for i in range(3))
        dnu = tuple((fp[i] + fc[i]) * 0.5 * dt for i in range(3))
        cone = _cross(wp, wc)
        a = _cross(wp, fc)
        b = _cross(fp, wc)
        cone = tuple(s12 * cone[i] for i in range(3))
        scul = tuple(s12 * (a[i] + b[i]) for i in range(3))
    else:
        have_prev = True
        if samples == "mean-prev":
            dtp = t[k - 1] - t[k - 2] if have_pp else dt
            dth = tuple(wc[i] * dt for i in range(3))
            dnu = tuple(fc[i] * dt for i in range(3))
            pth = tuple(wp[i] * dtp for i in range(3))
            pnu = tuple(fp[i] * dtp for i in range(3))
        else:
            dth = tuple(wp[i] * dt for i in range(3))
            dnu = tuple(fp[i] * dt for i in range(3))
            if have_pp:
                dtp = t[k - 1] - t[k - 2]
                pth = tuple(w[k - 2][i] * dtp for i in range(3))
                pnu = tuple(f[k - 2][i] * dtp for i in range(3))
            else:
                have_prev = False
        if have_prev:
            cone = _cross(pth, dth)
            a = _cross(pth, dnu)
            b = _cross(pnu, dth)
            cone = tuple(cone[i] / 12.0 for i in range(3))
            scul = tuple((a[i] + b[i]) / 12.0 for i in range(3))
        else:
            cone = scul = (0.0, 0.0, 0.0)
    a = _cross(dth, dnu)
    phi = tuple(dth[i] + cone[i] for i in range(3))
    dvb = tuple(dnu[i] + 0.5 * a[i] + scul[i] for i in range(3))

    if have_pp:
        r = dt / (2.0 * (t[k - 1] - t[k - 2]))
        vm = tuple(v[i] + r * (v[i] - vp[i]) for i in range(3))
        latm = lat + r * (lat - latp)
        hm = h + r * (h - hp)
    else:
        vm, latm, hm = tuple(v), lat, h
    radii, g, wie, wen = _earth_terms(latm, hm, vm)
    zeta = tuple((wie[i] + wen[i]) * dt for i in range(3))
    w2 = tuple(2.0 * wie[i] + wen[i] for i in range(3))

    c = _dcm_from_quat(q)
    u = tuple(c[3 * i] * dvb[0] + c[3 * i + 1] * dvb[1] + c[3 * i + 2] * dvb[2] for i in range(3))
    zu = _cross(zeta, u)
    cor = _cross(w2, vm)
    vn = [v[i] + (u[i] - 0.5 * zu[i]) + (-cor[i]) * dt for i in range(3)]
    vn[2] = vn[2] + g * dt

    h_new = h - dt * 0.5 * (v[2] + vn[2])
    lat_new = lat + dt * 0.5 * (v[0] + vn[0]) / (radii[0] + hm)
    lon_new = lon + dt * 0.5 * (v[1] + vn[1]) / ((radii[1] + hm) * math.cos(latm))

    qn = _quat_from_rotvec(tuple(-z for z in zeta))
    qb = _quat_from_rotvec(phi)
    qq = _quat_mul(qn, _quat_mul(q, qb))
    nrm = math.sqrt(qq[0] * qq[0] + qq[1] * qq[1] + qq[2] * qq[2] + qq[3] * qq[3])
    return tuple(x / nrm for x in qq), tuple(vn), lat_new, lon_new, h_new


def integrate(t_s, f_b_mps2, w_ib_b_radps, initial: NavState, imu_samples: str = "instant") -> NavSolution:
    """Streaming (causal) strapdown of the C runtime, second order (module docstring).

    t_s (N,) strictly increasing, s; f_b_mps2 (N, 3) specific force, body, m/s^2;
    w_ib_b_radps (N, 3) body rate, rad/s; initial: the state at t_s[0] (ZYX attitude rad,
    NED velocity m/s, lat/lon rad, h m); imu_samples: "instant" | "mean-prev" |
    "mean-next". Returns the NavSolution at the N epochs (attitude as ZYX Euler angles
    of the propagated quaternion). Same interface as aligner.ins.integrate.
    """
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
    q = quat_from_euler([float(x) for x in np.asarray(initial.rpy_rad).reshape(3)])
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
        state = _step(imu_samples, t, f, w, k, q, v, lat, lon, h, vp, latp, hp)
        vp, latp, hp = v, lat, h
        q, v, lat, lon, h = state
        if abs(lat) >= math.pi / 2 - POLE_MARGIN_RAD:
            raise ValueError(f"the slave INS reached a pole at t = {t[k]:g} s")
        rpy[k], vel[k], pos[k] = euler_from_quat(q), v, (lat, lon, h)
    return NavSolution(t_s=np.asarray(t), rpy_rad=rpy, v_ned_mps=vel,
                       lat_rad=pos[:, 0].copy(), lon_rad=pos[:, 1].copy(), h_m=pos[:, 2].copy())


# ----------------------------------------------------------------- the pipeline

@dataclass
class StreamingOutput:
    """Per-epoch results of :func:`run` at the N epochs (what the C runtime emits).

    t_s (N,) s; acc_mps2, gyro_radps (N, 3) filtered biases (body); raw_acc_mps2,
    raw_gyro_radps (N, 3) per-epoch biases; eps_rad (N, 3) misalignment (NED, rad);
    dv_mps (N, 3) velocity error (NED, m/s); tau_s (N,) filter time constant, s; nav:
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


def _f_at(f, samples):
    if samples == "instant":
        return f
    out = np.empty_like(f)
    if samples == "mean-prev":
        out[:-1] = 0.5 * (f[:-1] + f[1:])
        out[-1] = 1.5 * f[-1] - 0.5 * f[-2]
    else:
        out[1:] = 0.5 * (f[:-1] + f[1:])
        out[0] = 1.5 * f[0] - 0.5 * f[1]
    return out


def run(master: NavSolution, slave: ImuData, lowpass_tau_s: float = 0.75, lowpass_growth: float = 0.2,
        lowpass_init: str = "zero", misalignment_order="exact", solve: str = "nonlinear",
        imu_samples: str | None = None) -> StreamingOutput:
    """The C runtime's pipeline in Python on one record (module docstring).

    master: the master's NavSolution on the slave's epochs (same t_s); slave: ImuData
    (body axes; its .samples unless imu_samples is given). Settings as
    aligner.differential.DifferentialSettings (solve "nonlinear" | "linear").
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
    nav = integrate(t, f, slave.w_ib_b_radps, master.at(0), samples)
    eps = misalignment(master.rpy_rad, nav.rpy_rad, order=misalignment_order)
    dv = nav.v_ned_mps - master.v_ned_mps
    dp = np.column_stack([nav.lat_rad - master.lat_rad, wrap_pi(nav.lon_rad - master.lon_rad),
                          nav.h_m - master.h_m])
    fn = _bias.bias_solve_linear if solve == "linear" else _bias.bias_solve_nonlinear
    b_a, b_g = fn(master.rpy_rad, master.v_ned_mps, master.lat_rad, master.h_m, _f_at(f, samples), eps, dv,
                  dp, _rates(t, eps), _rates(t, dv))
    x = np.hstack([b_a, b_g])
    y = np.empty_like(x)
    tau = np.empty(len(t))
    yk = x[0].tolist() if lowpass_init == "first" else [0.0] * 6
    for k in range(len(t)):
        dt = t[1] - t[0] if k == 0 else t[k] - t[k - 1]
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
