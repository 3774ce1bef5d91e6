"""The slave IMU's error model (biases, noise, axis matrices, misalignment, flexure) and the sampling of rates.

Slave (docs/formulation.md section 1, docs/sensor-model.md), per axis of the slave frame s:

    f_s(t) = (I + M_a) C_sb [f_b + w' x r + w x (w x r)](t - dt_s) + b_a + d_a(t) + n_a
    w_s(t) = (I + M_g) C_sb  w_ib_b(t - dt_s)                      + b_g + d_g(t) + n_g

M_a, M_g: the axis matrices, 3x3 symmetric (the gauge of docs/sensor-model.md section 2),
dimensionless: "axis_matrix_acc"/"axis_matrix_gyro" (3x3, or the six entries xx, yy, zz,
xy, xz, yz of aligner.estimators.segments.SYM_ORDER; a non-symmetric matrix is refused), or
"scale_factor_acc"/"scale_factor_gyro" (their diagonal alone; giving both for one triad
is refused), or drawn per run ("draw_axis_matrices": each of the six entries of each
matrix zero-mean normal with the grade's one-sigma sizes, aligner.core.grades
SensorGrade.axis_sigma_acc / axis_sigma_gyro; an explicit matrix or scale factor replaces
its triad's draw). C_sb = expm(-[mu x]) (the exact rotation; "misalignment_form"="linear"
gives I - [mu x]); r the lever arm from the master to the slave in body axes, m; w' by a 4th
order central difference (step 1 ms); dt_s = "time_offset_s": a slave sample stamped t
measured the motion at t - dt_s (positive: the slave lags). b: the constant biases (the
truth); d(t): bias instability, a first-order Gauss-Markov process (steady-state sigma,
correlation time) and/or a random walk, both starting at 0 so that b stays the turn-on
bias; n: white noise with density N (VRW m/s/sqrt(s), ARW rad/sqrt(s)), per-sample std
N sqrt(rate) for instant and interval-mean samples alike. Every random draw comes from
its own stream of numpy.random.SeedSequence(seed).

Flexure ("flexure_sigma_rad" > 0): the slave's mounting moves with a flexure angle
theta(t) per body axis, a second-order Gauss-Markov process

    theta'' = -2 zeta omega theta' - omega^2 theta + w,   omega = 2 pi flexure_freq_hz,
    zeta = flexure_damping, w white with density 4 zeta omega^3 sigma^2,

stationary from t = 0 (theta(0), theta'(0) drawn from N(0, sigma^2), N(0, (omega
sigma)^2)); the defaults are aligner.core.grades.FLEXURE_FREQ_HZ, FLEXURE_DAMPING (the Kalman
filter's flexure settings use the same). The mounting is then C_sb(t) = expm(-[phi x]),
phi(t) = mu + theta(t), and the slave frame turns against the body: with
C_bs = expm([phi x]), C_bs^T C_bs' = [(J_r(phi) phi') x] (J_r the right Jacobian of
SO(3), :func:`right_jacobian`), so the slave's rate relative to the body, in its axes, is
J_r(mu + theta) theta' and

    f_s = (I + M_a) C_sb(t) f + ...,   w_s = (I + M_g) (C_sb(t) w + J_r(mu + theta) theta') + ...

(to first order, and as in the Kalman filter's model, J_r ~ I: w_s = (I + M_g)(C_sb(t) w +
theta'); the difference is below |mu + theta| |theta'| / 2). The accelerometer sees the
rotated specific force only: the linear acceleration of the slave that the flexure itself
causes (theta'' times the distance from the flex axis, ~omega^2 sigma l) is neglected.
theta is indexed by the slave's clock (its stamps). It is generated exactly in discrete
time (:func:`flexure_transition`: the closed-form transition and step covariance) at
every node the sample is made of: the stamp for instant samples, the 8 Gauss-Legendre
nodes of the interval (split at breakpoints) for interval means, so that the means of
C_sb(t) f and of the gyro term are the same quadrature as the motion's; a record
generated in chunks (simulate_stream) carries the state across them and is the same.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..core.columns import INSTANT, MEAN_PREV
from ..core.grades import FLEXURE_DAMPING, FLEXURE_FREQ_HZ, draw_signed
from ..core.grades import grade as sensor_grade
from ..estimators.segments import SYM_ORDER
from .trajectory import finite, vec3

#: the slave's overrides simulate() accepts, with their defaults (None: from the grade / unused).
SENSOR_DEFAULTS = dict(
    bias_acc_mps2=None, bias_gyro_radps=None,
    vrw_mps_rts=None, arw_rad_rts=None, noise_std_acc_mps2=None, noise_std_gyro_radps=None,
    gm_sigma_acc_mps2=0.0, gm_sigma_gyro_radps=0.0, gm_tau_s=100.0,
    rw_acc_mps2_rts=0.0, rw_gyro_radps_rts=0.0,
    scale_factor_acc=0.0, scale_factor_gyro=0.0,
    axis_matrix_acc=None, axis_matrix_gyro=None, draw_axis_matrices=False,
    flexure_sigma_rad=0.0, flexure_freq_hz=FLEXURE_FREQ_HZ, flexure_damping=FLEXURE_DAMPING,
    misalignment_rad=0.0, misalignment_form="exp", lever_arm_m=0.0, time_offset_s=0.0,
)
#: further slave overrides, absent from truth.json unless given (so that a record without
#: them, and its truth file, stay what they were): the random-walk densities under the
#: names of the estimators' settings (bias_rw_*: the same as rw_*; give one of the two),
#: and a temperature-like warm-up ramp d(t) = A (1 - exp(-t / bias_ramp_tau_s)) of total
#: change A = bias_ramp_acc_mps2 / bias_ramp_gyro_radps (per axis) reached with time
#: constant bias_ramp_tau_s (s, default 300).
SENSOR_EXTRAS = dict(bias_rw_acc_mps2_rts=None, bias_rw_gyro_radps_rts=None,
                     bias_ramp_acc_mps2=None, bias_ramp_gyro_radps=None, bias_ramp_tau_s=None)
#: the alias -> the parameter it sets
_RW_ALIASES = {"bias_rw_acc_mps2_rts": "rw_acc_mps2_rts", "bias_rw_gyro_radps_rts": "rw_gyro_radps_rts"}
#: the ramp's default time constant, s (a sensor warming up over minutes)
RAMP_TAU_DEFAULT_S = 300.0
_VECTOR_KEYS = ("bias_acc_mps2", "bias_gyro_radps", "vrw_mps_rts", "arw_rad_rts",
                "noise_std_acc_mps2", "noise_std_gyro_radps", "gm_sigma_acc_mps2",
                "gm_sigma_gyro_radps", "rw_acc_mps2_rts", "rw_gyro_radps_rts",
                "scale_factor_acc", "scale_factor_gyro", "misalignment_rad", "lever_arm_m")


# ------------------------------------------------------------------ sample meaning

_GX, _GW = np.polynomial.legendre.leggauss(8)
_GS, _GW = (_GX + 1) / 2, _GW / 2


def sample_rates(fn: Callable, t_s, samples: str, step_s: float | np.ndarray, breakpoints_s=(), chunk=20000,
                 progress: Callable | None = None):
    """Sample a continuous vector function of time at epochs t_s in a sample meaning.

    fn(t) -> (M, d). instant: fn(t_k); mean-prev: the mean over [t_k - step_s, t_k];
    mean-next: over [t_k, t_k + step_s]; means by 8-point Gauss-Legendre (exact for
    polynomials of degree 15), intervals containing a breakpoint split there.
    step_s: one step, s, or (N,) steps, one per sample (a jittered record: the length
    of each sample's own interval). Returns (N, d).
    """
    t = np.asarray(t_s, dtype=float)
    per_sample = np.ndim(step_s) > 0
    if per_sample:
        step_s = np.asarray(step_s, dtype=float)
        if step_s.shape != t.shape:
            raise ValueError(f"step_s has shape {step_s.shape} for {t.shape} epochs")
    out = []
    for c0 in range(0, len(t), chunk):
        tc = t[c0:c0 + chunk]
        if samples == INSTANT:
            out.append(fn(tc))
        else:
            h = step_s[c0:c0 + chunk] if per_sample else step_s  # type: ignore[index]  # per_sample: an (N,) array
            a = tc - h if samples == MEAN_PREV else tc
            nodes = a[:, None] + (h[:, None] if per_sample else h) * _GS[None, :]  # type: ignore[index]  # per_sample: an (N,) array
            vals = fn(nodes.ravel()).reshape(len(tc), len(_GS), -1)
            mean = np.einsum("nqd,q->nd", vals, _GW)
            bps = np.asarray(breakpoints_s, dtype=float)
            if len(bps):
                pos = np.searchsorted(bps, a, side="right")
                inside = (pos < len(bps)) & (bps[np.minimum(pos, len(bps) - 1)] < a + h)
                for j in np.flatnonzero(inside):
                    hj = h[j] if per_sample else h  # type: ignore[index]  # per_sample: an (N,) array
                    cuts = np.concatenate([[a[j]], bps[(bps > a[j]) & (bps < a[j] + hj)], [a[j] + hj]])
                    acc = 0.0
                    for lo, hi in zip(cuts[:-1], cuts[1:]):
                        acc = acc + np.einsum("qd,q->d", fn(lo + (hi - lo) * _GS), _GW) * (hi - lo)
                    mean[j] = acc / hj
            out.append(mean)
        if progress is not None:
            progress(min(1.0, (c0 + len(tc)) / len(t)))
    return np.concatenate(out, axis=0)


# -------------------------------------------------------------------- slave errors

def sensor_params(grade, rate_hz, overrides, rng_bias, rng_axis=None):
    preset = sensor_grade(grade).simulator_defaults()
    p = dict(SENSOR_DEFAULTS)
    p.update(preset)
    overrides = dict(overrides)
    for alias, key in _RW_ALIASES.items():
        if overrides.get(alias) is not None:
            if overrides.get(key) is not None:
                raise ValueError(f"give {alias} or {key}, not both (the same random-walk density)")
            overrides[key] = overrides[alias]
        overrides.pop(alias, None)
    ramp = {k: overrides.pop(k) for k in ("bias_ramp_acc_mps2", "bias_ramp_gyro_radps", "bias_ramp_tau_s")
            if overrides.get(k) is not None}
    for key, val in overrides.items():
        p[key] = val
    out = {}
    for key in ("bias_acc_mps2", "bias_gyro_radps"):
        val = p[key]
        if isinstance(val, tuple) and val and val[0] == "draw":
            out[key] = draw_signed(val[1], val[2], rng_bias)
        else:
            out[key] = vec3(key, val)
    # white noise: a density, or a per-sample std (N = std / sqrt(rate)); an override
    # beats the grade, and a density and a std may not both be given.
    for dens, std in (("vrw_mps_rts", "noise_std_acc_mps2"), ("arw_rad_rts", "noise_std_gyro_radps")):
        if overrides.get(dens) is not None and overrides.get(std) is not None:
            raise ValueError(f"give {dens} or {std}, not both")
        if overrides.get(dens) is not None:
            spec = ("density", overrides[dens])
        elif overrides.get(std) is not None:
            spec = ("std", overrides[std])
        elif preset.get(dens) is not None:
            spec = ("density", preset[dens])
        elif preset.get(std) is not None:
            spec = ("std", preset[std])
        else:
            spec = ("density", 0.0)
        val = vec3(dens if spec[0] == "density" else std, spec[1])
        if np.any(val < 0):
            raise ValueError(f"{dens if spec[0] == 'density' else std} must be >= 0, got {val.tolist()}")
        out[dens] = val if spec[0] == "density" else val / math.sqrt(rate_hz)
        out[std] = out[dens] * math.sqrt(rate_hz)
    for key in ("gm_sigma_acc_mps2", "gm_sigma_gyro_radps", "rw_acc_mps2_rts", "rw_gyro_radps_rts"):
        out[key] = vec3(key, p[key])
        if np.any(out[key] < 0):
            raise ValueError(f"{key} must be >= 0, got {out[key].tolist()}")
    out["gm_tau_s"] = finite("gm_tau_s", p["gm_tau_s"])
    if out["gm_tau_s"] <= 0:
        raise ValueError(f"gm_tau_s must be > 0, got {out['gm_tau_s']}")
    for key in ("scale_factor_acc", "scale_factor_gyro", "misalignment_rad", "lever_arm_m"):
        out[key] = vec3(key, p[key])
    if np.any(np.abs(out["scale_factor_acc"]) >= 1) or np.any(np.abs(out["scale_factor_gyro"]) >= 1):
        raise ValueError("scale factors are fractions (ppm * 1e-6) and must be within (-1, 1)")
    _ramp_params(ramp, out)
    _axis_matrices(grade, p, overrides, out, rng_axis)
    _flexure_params(p, out)
    if np.linalg.norm(out["misalignment_rad"]) > 0.5:
        raise ValueError("misalignment_rad must be a small rotation (|mu| <= 0.5 rad)")
    if p["misalignment_form"] not in ("exp", "linear"):
        raise ValueError(f"misalignment_form must be 'exp' or 'linear', got {p['misalignment_form']!r}")
    out["misalignment_form"] = p["misalignment_form"]
    out["time_offset_s"] = finite("time_offset_s", p["time_offset_s"])
    if abs(out["time_offset_s"]) > 10.0:
        raise ValueError(f"time_offset_s must be within +-10 s, got {out['time_offset_s']}")
    return out


def _ramp_params(ramp, out):
    """The warm-up ramp's parameters into out, only those given (with the time constant
    when an amplitude is): a record without a ramp keeps its truth.json as it was."""
    if not ramp:
        return
    if "bias_ramp_acc_mps2" not in ramp and "bias_ramp_gyro_radps" not in ramp:
        raise ValueError("bias_ramp_tau_s needs bias_ramp_acc_mps2 or bias_ramp_gyro_radps (the ramp's total change)")
    for key in ("bias_ramp_acc_mps2", "bias_ramp_gyro_radps"):
        out[key] = vec3(key, ramp.get(key, 0.0))
    out["bias_ramp_tau_s"] = finite("bias_ramp_tau_s", ramp.get("bias_ramp_tau_s", RAMP_TAU_DEFAULT_S))
    if out["bias_ramp_tau_s"] <= 0:
        raise ValueError(f"bias_ramp_tau_s must be > 0, got {out['bias_ramp_tau_s']}")
    out["bias_ramp_model"] = "d(t) = bias_ramp_* (1 - exp(-t / bias_ramp_tau_s)), t from the first sample"


def _axis_matrix(name, val):
    """(3, 3) symmetric axis matrix from a 3x3 (nested, or 9 numbers by rows) or its six
    SYM_ORDER entries (xx, yy, zz, xy, xz, yz); ValueError naming `name` otherwise."""
    try:
        a = np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3x3 symmetric matrix or its 6 entries xx, yy, zz, xy, xz, yz, "
                         f"got {val!r}") from None
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape == (6,):
        m = np.zeros((3, 3))
        for k, (i, j) in enumerate(SYM_ORDER):
            m[i, j] = m[j, i] = a[k]
        a = m
    if a.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 symmetric matrix or its 6 entries xx, yy, zz, xy, xz, yz, "
                         f"got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    # exact symmetry up to the rounding of a value written in decimal (a few ulp)
    if np.max(np.abs(a - a.T)) > 1e-12 * max(1.0, float(np.max(np.abs(a)))):
        raise ValueError(
            f"{name} must be symmetric (the gauge of docs/sensor-model.md section 2: the antisymmetric "
            f"part of an axis matrix is a rotation, indistinguishable from the mounting misalignment, "
            f"so it belongs in misalignment_rad), got {a.tolist()}")
    a = 0.5 * (a + a.T)
    if np.any(np.abs(a) >= 1):
        raise ValueError(f"{name} entries are fractions and must be within (-1, 1), got {a.tolist()}")
    return a


def _axis_matrices(grade, p, overrides, out, rng_axis):
    """out["axis_matrix_acc"], out["axis_matrix_gyro"] (3, 3) and the scale factors as
    their diagonals. An explicit axis_matrix_* wins; scale_factor_* is its diagonal
    shortcut (giving both for one triad, with a nonzero scale factor, is refused);
    draw_axis_matrices draws both triads from the grade's sizes (acc's six entries, then
    the gyro's, from their own stream), and an explicit matrix or scale factor replaces
    the draw of its triad."""
    draw = p["draw_axis_matrices"]
    if not isinstance(draw, (bool, np.bool_)):
        raise ValueError(f"draw_axis_matrices must be true or false, got {draw!r}")
    drawn = {}
    if draw:
        g = sensor_grade(grade)
        for kind in ("acc", "gyro"):
            drawn[kind] = _axis_matrix(f"drawn axis_matrix_{kind}",
                                       rng_axis.standard_normal(6) * g.axis_matrix_sigmas(kind))
    for kind in ("acc", "gyro"):
        key, sf = f"axis_matrix_{kind}", f"scale_factor_{kind}"
        sf_given = sf in overrides and np.any(out[sf] != 0)
        if p[key] is not None:
            if sf_given:
                raise ValueError(f"give {key} or {sf}, not both ({sf} is the diagonal of {key})")
            m = _axis_matrix(key, p[key])
        elif kind in drawn and not sf_given:
            m = drawn[kind]
        else:
            m = np.diag(out[sf])
        out[key] = m
        out[sf] = np.diag(m).copy()
    out["draw_axis_matrices"] = bool(draw)


def _flexure_params(p, out):
    for key in ("flexure_sigma_rad", "flexure_freq_hz", "flexure_damping"):
        out[key] = vec3(key, p[key])
    if np.any(out["flexure_sigma_rad"] < 0):
        raise ValueError(f"flexure_sigma_rad must be >= 0 (0: no flexure), got {out['flexure_sigma_rad'].tolist()}")
    if np.any(out["flexure_freq_hz"] <= 0):
        raise ValueError(f"flexure_freq_hz must be > 0, got {out['flexure_freq_hz'].tolist()}")
    if np.any(out["flexure_damping"] <= 0):
        raise ValueError(f"flexure_damping must be > 0, got {out['flexure_damping'].tolist()}")
    if np.any(out["flexure_sigma_rad"] > 0.1):
        raise ValueError(f"flexure_sigma_rad must be a small angle (<= 0.1 rad), got "
                         f"{out['flexure_sigma_rad'].tolist()}")
    if np.any(out["flexure_sigma_rad"] > 0) and p["misalignment_form"] != "exp":
        raise ValueError("flexure needs misalignment_form='exp' (C_sb(t) = expm(-[(mu + theta) x]))")


def flexure_transition(dt_s, freq_hz, damping, sigma_rad):
    """Exact discrete transition of the flexure process theta'' = -2 zeta omega theta'
    - omega^2 theta + w (omega = 2 pi freq_hz, w white, density 4 zeta omega^3 sigma^2,
    so that the stationary std of theta is sigma and of theta' omega sigma).

    dt_s (...,) time steps, s; freq_hz, damping, sigma_rad broadcast with them. Returns
    phi (..., 2, 2) = expm(A dt) in closed form (A = [[0, 1], [-omega^2, -2 zeta omega]]:
    (A - m I)^2 = omega^2 (zeta^2 - 1) I with m = -zeta omega, so expm(A dt) = e^(m dt)
    (c I + s (A - m I)), c, s the cos/sin (cosh/sinh) of the damped frequency) and the
    covariance of the step's noise qd (..., 2, 2) = P - phi P phi^T, P = diag(sigma^2,
    (omega sigma)^2) the stationary covariance (exactly Van Loan's integral of phi Q phi^T
    over the step, by the Lyapunov equation; rounding ~1e-16 sigma^2, relative to the
    smallest entry q dt^3 / 3 ~ 1e-8 at 2 Hz and 1e-4 s steps).
    """
    dt = np.asarray(dt_s, dtype=float)
    w = 2 * math.pi * np.asarray(freq_hz, dtype=float)
    z = np.asarray(damping, dtype=float)
    s = np.asarray(sigma_rad, dtype=float)
    dt, w, z, s = np.broadcast_arrays(dt, w, z, s)
    m = -z * w
    disc = z * z - 1.0
    r = w * np.sqrt(np.abs(disc))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(disc < 0, np.cos(r * dt), np.cosh(r * dt))
        sn = np.where(disc < 0, np.sin(r * dt), np.sinh(r * dt)) / np.where(r > 0, r, 1.0)
    c = np.where(r > 0, c, 1.0)
    sn = np.where(r > 0, sn, dt)
    e = np.exp(m * dt)
    phi = np.empty(dt.shape + (2, 2))
    phi[..., 0, 0] = e * (c - m * sn)
    phi[..., 0, 1] = e * sn
    phi[..., 1, 0] = -e * sn * w * w
    phi[..., 1, 1] = e * (c + m * sn)
    p_inf = np.zeros(dt.shape + (2, 2))
    p_inf[..., 0, 0] = s * s
    p_inf[..., 1, 1] = (w * s) ** 2
    qd = p_inf - phi @ p_inf @ np.swapaxes(phi, -1, -2)
    return phi, 0.5 * (qd + np.swapaxes(qd, -1, -2))


def chol2(q):
    """Lower Cholesky factors of (..., 2, 2) covariances (rounding negatives clipped)."""
    l11 = np.sqrt(np.maximum(q[..., 0, 0], 0.0))
    l21 = np.where(l11 > 0, q[..., 1, 0] / np.where(l11 > 0, l11, 1.0), 0.0)
    l22 = np.sqrt(np.maximum(q[..., 1, 1] - l21 * l21, 0.0))
    out = np.zeros(q.shape)
    out[..., 0, 0], out[..., 1, 0], out[..., 1, 1] = l11, l21, l22
    return out


def right_jacobian(phi):
    """(..., 3, 3) right Jacobian of SO(3) at the rotation vectors phi (..., 3): for
    R = exp([phi x]), R^T R' = [(J_r(phi) phi') x]. J_r = I - (1 - cos a)/a^2 [phi x]
    + (a - sin a)/a^3 [phi x]^2, a = |phi| (series below a = 1e-4)."""
    phi = np.asarray(phi, dtype=float)
    a = np.linalg.norm(phi, axis=-1)
    small = a < 1e-4
    a_ = np.where(small, 1.0, a)
    c1 = np.where(small, 0.5 - a * a / 24.0, (1 - np.cos(a_)) / a_**2)
    c2 = np.where(small, 1.0 / 6.0 - a * a / 120.0, (a_ - np.sin(a_)) / a_**3)
    k = np.zeros(phi.shape + (3,))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -phi[..., 2], phi[..., 1], -phi[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = phi[..., 2], -phi[..., 1], phi[..., 0]
    return np.eye(3) - c1[..., None, None] * k + c2[..., None, None] * (k @ k)


def sample_nodes(t, samples, h, breakpoints_s):
    """The nodes and weights sample_rates averages over, flattened in time order: (nodes
    (M,), weights (M,), sample index (M,)); the mean of sample k is the sum of its
    weights times the function at its nodes."""
    n = len(t)
    if samples == INSTANT:
        return t.copy(), np.ones(n), np.arange(n)
    hh = np.broadcast_to(np.asarray(h, dtype=float), (n,))
    a = t - hh if samples == MEAN_PREV else t
    nodes = a[:, None] + hh[:, None] * _GS[None, :]
    wts = np.broadcast_to(_GW, nodes.shape)
    which = np.repeat(np.arange(n), len(_GS)).reshape(n, -1)
    bps = np.asarray(breakpoints_s, dtype=float)
    split = []
    if len(bps):
        pos = np.searchsorted(bps, a, side="right")
        split = np.flatnonzero((pos < len(bps)) & (bps[np.minimum(pos, len(bps) - 1)] < a + hh))
    if not len(split):
        return nodes.ravel(), np.array(wts).ravel(), which.ravel()
    out_n, out_w, out_i = [], [], []
    last = 0
    for j in split:
        out_n.append(nodes[last:j].ravel())
        out_w.append(np.array(wts[last:j]).ravel())
        out_i.append(which[last:j].ravel())
        cuts = np.concatenate([[a[j]], bps[(bps > a[j]) & (bps < a[j] + hh[j])], [a[j] + hh[j]]])
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            out_n.append(lo + (hi - lo) * _GS)
            out_w.append(_GW * (hi - lo) / hh[j])
            out_i.append(np.full(len(_GS), j))
        last = j + 1
    out_n.append(nodes[last:].ravel())
    out_w.append(np.array(wts[last:]).ravel())
    out_i.append(which[last:].ravel())
    return np.concatenate(out_n), np.concatenate(out_w), np.concatenate(out_i)
