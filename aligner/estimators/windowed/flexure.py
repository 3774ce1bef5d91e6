"""The windowed estimator's flexure nuisance: its correlation, its loads on the score, the robust covariance.

docs/methods/windowed.md, "Flexure": the slave's flexure against the master, a 2nd-order
Gauss-Markov angle per body axis, enters the covariance of the white model's fit as
P (H + S) P (flexure_covariance).
"""
from __future__ import annotations

import math

import numpy as np

from ...core.rotations import dcm_from_euler
from .model import NODE, WindowedData
from .solve import evaluate_steps

#: the flexure's autocovariance is summed out to this many envelope time constants
#: 1 / (zeta w_n) (exp(-8) = 3e-4 of it left)
FLEXURE_TIME_CONSTANTS = 8.0


def flexure_correlation(lag_s, freq_hz: float, damping: float) -> np.ndarray:
    """rho(tau): the autocorrelation of a stationary 2nd-order Gauss-Markov angle (theta'' +
    2 zeta w theta' + w^2 theta = white, w = 2 pi freq_hz, zeta = damping > 0) at lags tau
    (s). Under-damped: exp(-zeta w |tau|) (cos(w_d tau) + zeta w / w_d sin(w_d |tau|)),
    w_d = w sqrt(1 - zeta^2); critical: exp(-w |tau|) (1 + w |tau|); over-damped, poles
    r1 > r2 = w (zeta -+ sqrt(zeta^2 - 1)): (r1 exp(-r2 |tau|) - r2 exp(-r1 |tau|)) / (r1 - r2)."""
    tau = np.abs(np.asarray(lag_s, dtype=float))
    w = 2.0 * math.pi * float(freq_hz)
    z = float(damping)
    if z < 1.0:
        wd = w * math.sqrt(1.0 - z * z)
        return np.exp(-z * w * tau) * (np.cos(wd * tau) + z * w / wd * np.sin(wd * tau))
    if z == 1.0:
        return np.exp(-w * tau) * (1.0 + w * tau)
    q = math.sqrt(z * z - 1.0)
    r1, r2 = w * (z + q), w * (z - q)
    return (r1 * np.exp(-r2 * tau) - r2 * np.exp(-r1 * tau)) / (r1 - r2)


def flexure_decay_rate(freq_hz: float, damping: float) -> float:
    """The slowest decay rate of flexure_correlation's envelope, 1/s: zeta w for zeta <= 1,
    the slow pole w (zeta - sqrt(zeta^2 - 1)) above."""
    w = 2.0 * math.pi * float(freq_hz)
    z = float(damping)
    return z * w if z <= 1.0 else w * (z - math.sqrt(z * z - 1.0))


def flexure_loads(data: WindowedData, theta, active, chunk_steps: int = 20000) -> np.ndarray:
    """E (N, p, 3): how a flexure angle theta_j (body axes, rad) at each epoch j moves the
    score sum_k J_k^T r_k of the active unknowns (whitened J, r at theta): the flexure adds
    to step k's residual C_k (theta_k+1 - theta_k) + dt_k C_k [w_k x] theta_k in the
    attitude rows (the slave INS follows the flexed slave, the model expects the master's
    attitude; w_k the master's body rate, the nodes' "wm": need_kinematics) and dt_k C_k
    [f_k x] theta_k in the velocity rows (the slave's f is rotated by the flexure, the
    slave INS's attitude rotates it back, the model does not), to first order in theta;
    so sum_k J_k^T r_k moves by sum_j E_j theta_j, E_j = G_j-1 - G_j + K_j + F_j with G_k
    = J_k^T W_k[:3] C_k, K_k = dt_k J_k^T W_k[:3] C_k [w_k x], F_k = dt_k J_k^T W_k[3:]
    C_k [f_k x] (f_k the slave's f at the epoch)."""
    act = np.asarray(active, dtype=bool)
    n = len(data.dt_s)
    p = int(act.sum())
    offsets = dict(zip([k for k, _ in NODE], np.cumsum([0] + [m for _, m in NODE])))
    fs = data.nodes[:, offsets["fs"]:offsets["fs"] + 3]
    wm = data.nodes[:, offsets["wm"]:offsets["wm"] + 3]         # the master's body rate (need_kinematics)
    e = np.zeros((n + 1, p, 3))
    c_all = dcm_from_euler(data.nodes[:, :3])
    for s0 in range(0, n, chunk_steps):
        s1 = min(s0 + chunk_steps, n)
        _, j = evaluate_steps(data, theta, s0, s1, act)
        j = j[:, :, act]                                           # (m, 6, p) whitened
        c = c_all[s0:s1]
        w = data.wsqrt[s0:s1]
        g = np.einsum("nip,nij,njb->npb", j[:, :3], w[:, :3, :3], c)
        f_x = np.zeros((s1 - s0, 3, 3))
        f = fs[s0:s1]
        f_x[:, 0, 1], f_x[:, 0, 2], f_x[:, 1, 2] = -f[:, 2], f[:, 1], -f[:, 0]
        f_x[:, 1, 0], f_x[:, 2, 0], f_x[:, 2, 1] = f[:, 2], -f[:, 1], f[:, 0]
        fl = np.einsum("nip,nij,njk,nkb->npb", j[:, 3:], w[:, 3:, 3:], c, f_x) * data.dt_s[s0:s1, None, None]
        om = wm[s0:s1]
        w_x = np.zeros((s1 - s0, 3, 3))
        w_x[:, 0, 1], w_x[:, 0, 2], w_x[:, 1, 2] = -om[:, 2], om[:, 1], -om[:, 0]
        w_x[:, 1, 0], w_x[:, 2, 0], w_x[:, 2, 1] = om[:, 2], -om[:, 1], om[:, 0]
        hl = np.einsum("nip,nij,njk,nkb->npb", j[:, :3], w[:, :3, :3], c, w_x) * data.dt_s[s0:s1, None, None]
        e[s0 + 1:s1 + 1] += g
        e[s0:s1] += fl - g + hl
    return e


def flexure_covariance(data: WindowedData, theta, active, fisher, pinv, freq_hz, damping, sigma_rad,
                       chunk_steps: int = 20000):
    """(cov (p, p), lags): the covariance of the active unknowns' estimate when the slave
    flexes by a 2nd-order Gauss-Markov angle theta(t) per body axis (docs/methods/windowed.md,
    Flexure): P (H + S) P, P = pinv (the white model's (J^T J)^+ of the active unknowns),
    H = fisher (their J^T J: the white noise's share), S the flexure's: the score sum_k
    J_k^T r_k moves by sum_j E_j theta_j (:func:`flexure_loads`) and S = sum_a sigma_a^2
    E_a^T R_a E_a, R_a,jl = rho_a(t_j - t_l) (:func:`flexure_correlation`, summed out to
    FLEXURE_TIME_CONSTANTS time constants of the slowest decay, as a convolution; the
    epochs taken as uniform at the mean step). freq_hz (Hz), damping, sigma_rad (rad): a
    number or 3 (per body axis x, y, z). lags: the largest lag used, steps."""
    from scipy.signal import fftconvolve

    freq, zeta, sig = (np.broadcast_to(np.asarray(v, dtype=float), (3,)) for v in (freq_hz, damping, sigma_rad))
    e = flexure_loads(data, theta, active, chunk_steps)
    n, p = e.shape[0] - 1, e.shape[1]
    dt = float(np.mean(data.dt_s))
    s = np.zeros((p, p))
    most = 0
    for a in range(3):
        lags = int(min(n, math.ceil(FLEXURE_TIME_CONSTANTS / flexure_decay_rate(freq[a], zeta[a]) / dt)))
        most = max(most, lags)
        kernel = flexure_correlation(np.arange(-lags, lags + 1) * dt, freq[a], zeta[a])
        ea = e[:, :, a]
        s += sig[a] ** 2 * (ea.T @ fftconvolve(ea, kernel[:, None], mode="same", axes=0))
    s = 0.5 * (s + s.T)
    cov = pinv @ (fisher + s) @ pinv
    return 0.5 * (cov + cov.T), most
