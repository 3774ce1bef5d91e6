"""The master's rates and the resampling the glitch screen (aligner.records.glitches)
tests the streams with: the navigation's step rates, linear interpolation with
extrapolation, step means of an IMU over the navigation's steps, the time each IMU sample
stands for. matmul3, transposed_matvec3, interp3 and step_means run compiled (c/aligner_glitch_scores.c, the library of
aligner.records.running_ranks) when it is built, numpy's operations otherwise: the same
numbers bit for bit (tests/test_glitch_rates.py)."""
from __future__ import annotations

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData
from ..core.rotations import dcm_from_rotvec, step_rotations
from ..core.units import G0_MPS2
from . import running_ranks


def matmul3(a: np.ndarray, b: np.ndarray, compiled: bool = True) -> np.ndarray:
    """(K, 3, 3) a_k b_k of a, b (K, 3, 3), C-contiguous: numpy.einsum("kij,kjl->kil", a, b)
    bit for bit (its sum of products for this contraction: from 0.0, j = 0, 1, 2 in order,
    no fused multiply-add; 16 million random values with signed zeros agree to the bit on
    numpy 2.4): compiled (aligner_glitch_matmul3), or by 3 x 3 elementwise products of
    contiguous columns (compiled=False or no compiler), about 4 times faster than einsum's
    strided loop at K = 6,000."""
    lib = running_ranks.library() if compiled and a.ndim == 3 and a.shape[1:] == (3, 3) == b.shape[1:] else None
    if lib is not None and len(a) == len(b):
        a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
        out = np.empty(a.shape)
        lib.aligner_glitch_matmul3(len(a), a.ctypes.data, b.ctypes.data, out.ctypes.data)
        return out
    at, bt = np.ascontiguousarray(a.transpose(1, 2, 0)), np.ascontiguousarray(b.transpose(1, 2, 0))
    out = np.empty(a.shape)
    for i in range(3):
        for k in range(3):
            s = 0.0 + at[i, 0] * bt[0, k]
            s += at[i, 1] * bt[1, k]
            s += at[i, 2] * bt[2, k]
            out[:, i, k] = s
    return out


def transposed_matvec3(a: np.ndarray, b: np.ndarray, compiled: bool = True) -> np.ndarray:
    """(K, 3) a_k^T b_k of a (K, 3, 3) and b (K, 3), each sum of products from 0.0 in the
    order j = 0, 1, 2 with no fused multiply-add (the order numpy.einsum("kji,kj->ki") uses
    on numpy 2.4, which does not promise it): compiled (aligner_glitch_matvec3t, about ten
    times faster than einsum's strided loop at K = 6,000) or the same sums in numpy
    (compiled=False or no compiler), the same bits either way."""
    lib = (running_ranks.library() if compiled and a.ndim == 3 and a.shape[1:] == (3, 3) and b.ndim == 2
           and b.shape[1] == 3 and len(a) == len(b) else None)
    if lib is None:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        out = np.empty(np.broadcast_shapes(a.shape[:-2], b.shape[:-1]) + (3,))
        for i in range(3):
            s = 0.0 + a[:, 0, i] * b[:, 0]
            s += a[:, 1, i] * b[:, 1]
            s += a[:, 2, i] * b[:, 2]
            out[:, i] = s
        return out
    a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
    out = np.empty(b.shape)
    lib.aligner_glitch_matvec3t(len(a), a.ctypes.data, b.ctypes.data, out.ctypes.data)
    return out


def nav_rates(master: MasterData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The navigation's step rates: (t_mid (M-1,) s, attitude rate (M-1, 3) rad/s body axes,
    velocity rate (M-1, 3) m/s^2 NED, C_mid (M-1, 3, 3) the body-to-NED DCM mid-step)."""
    nav = master.nav
    t = np.asarray(nav.t_s, dtype=float)
    dt = np.diff(t)
    c, phi = step_rotations(nav.rpy_rad)
    c_mid = matmul3(c[:-1], dcm_from_rotvec(0.5 * phi))
    v = np.asarray(nav.v_ned_mps, dtype=float)
    return 0.5 * (t[:-1] + t[1:]), phi / dt[:, None], np.diff(v, axis=0) / dt[:, None], c_mid


def same_times(t_to, t_from) -> bool:
    """t_to and t_from (1-D float arrays) hold the same bits, strictly increasing (no NaN,
    no repeated time): a linear interpolation from one to the other (numpy.interp,
    interp3) gives the values at the knots themselves, x[j] at t_from[j] bit for bit (their
    rule at a knot)."""
    return (t_to.shape == t_from.shape and t_to.ndim == 1 and t_to.dtype == t_from.dtype == np.float64
            and np.array_equal(t_to.view(np.int64), t_from.view(np.int64)) and bool(np.all(np.diff(t_to) > 0)))


def interp_columns(t_to, t_from, x) -> np.ndarray:
    """(N, k) numpy.interp(t_to, t_from, x[:, j]) per column j of x (M, k), side by side
    (numpy.column_stack); a copy of x when t_to is t_from (same_times), the same numbers."""
    t_to, t_from, x = np.asarray(t_to, float), np.asarray(t_from, float), np.asarray(x, float)
    if same_times(t_to, t_from) and x.ndim == 2:
        return np.array(x)
    return np.column_stack([np.interp(t_to, t_from, x[:, j]) for j in range(x.shape[1])])


def interp3(t_to, t_from, x, compiled: bool = True) -> np.ndarray:
    """(N, 3) x (M, 3) interpolated linearly from t_from to t_to, extrapolated linearly from
    the two end samples beyond them (the step rates sit mid-step: half a step short of
    the record's ends). compiled=False: numpy's path (the compiled one's reference)."""
    t_to, t_from, x = np.asarray(t_to, float), np.asarray(t_from, float), np.asarray(x, float)
    if same_times(t_to, t_from) and x.ndim == 2 and len(t_from) >= 2:
        return np.array(x)          # every t a knot: x[j] there, as both paths give it
    lib = running_ranks.library() if compiled and len(t_from) >= 2 and x.ndim == 2 else None
    if lib is not None:
        t_to, t_from, x = np.ascontiguousarray(t_to), np.ascontiguousarray(t_from), np.ascontiguousarray(x)
        out = np.empty((len(t_to), x.shape[1]))
        if lib.aligner_glitch_interp(len(t_to), t_to.ctypes.data, len(t_from), t_from.ctypes.data,
                                     x.shape[1], x.ctypes.data, 1, out.ctypes.data) == 0:
            return out
    out = np.column_stack([np.interp(t_to, t_from, x[:, i]) for i in range(3)])
    if len(t_from) >= 2:
        for sel, i, j in ((t_to < t_from[0], 0, 1), (t_to > t_from[-1], -2, -1)):
            if sel.any():
                slope = (x[j] - x[i]) / (t_from[j] - t_from[i])
                out[sel] = x[i] + (t_to[sel] - t_from[i])[:, None] * slope
    return out


def step_means(t_steps, t_from, x, compiled: bool = True) -> np.ndarray:
    """(M-1, 3) the mean of x (N, 3), sampled at t_from, over each step [t_j, t_j+1] of
    t_steps (M,): the difference of its running trapezoid integral (held at the ends), so
    a vibrating IMU is averaged over a navigation step as the navigation's rates are.
    compiled=False: numpy's path (the compiled one's reference)."""
    t_steps, t_from, x = np.asarray(t_steps, float), np.asarray(t_from, float), np.asarray(x, float)
    lib = (running_ranks.library() if compiled and len(t_from) >= 2 and len(t_steps) >= 2 and x.ndim == 2
           else None)
    out = None
    if lib is not None:
        t_steps, t_from, x = np.ascontiguousarray(t_steps), np.ascontiguousarray(t_from), np.ascontiguousarray(x)
        k = x.shape[1]
        out = np.empty((len(t_steps) - 1, k))
        work = np.empty((len(t_from) + len(t_steps)) * k)
        if lib.aligner_glitch_step_means(len(t_steps), t_steps.ctypes.data, len(t_from),
                                         t_from.ctypes.data, k, x.ctypes.data,
                                         out.ctypes.data, work.ctypes.data) != 0:
            out = None
    if out is None:
        integral = np.concatenate([np.zeros((1, 3)),
                                   np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t_from)[:, None], axis=0)])
        at = np.column_stack([np.interp(t_steps, t_from, integral[:, i]) for i in range(3)])
        dt = np.diff(t_steps)
        out = np.diff(at, axis=0) / dt[:, None]
    # steps outside the other sensor's span: its value at the nearest end
    outside = (t_steps[1:] <= t_from[0]) | (t_steps[:-1] >= t_from[-1])
    if outside.any():
        out[outside] = interp3(0.5 * (t_steps[:-1] + t_steps[1:])[outside], t_from, x, compiled)
    return out


def centres(imu: ImuData) -> np.ndarray:
    """(N,) the time each sample stands for, s: its epoch for instant samples, the centre of
    its interval for interval means (mean-prev: the step before, mean-next: the step after)."""
    t = np.asarray(imu.t_s, dtype=float)
    if imu.samples == C.INSTANT or len(t) < 2:
        return t
    dt = np.diff(t)
    if imu.samples == C.MEAN_PREV:
        return t - 0.5 * np.r_[dt[0], dt]
    return t + 0.5 * np.r_[dt, dt[-1]]


def gravity_ned_mps2() -> np.ndarray:
    """Normal gravity in NED, (0, 0, G0), m/s^2."""
    return np.array([0.0, 0.0, G0_MPS2])
