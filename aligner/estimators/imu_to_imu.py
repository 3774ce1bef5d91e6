"""The IMU-to-IMU estimator (method "imu"): a direct regression of the slave IMU on the master's.

The design (docs/formulation.md section 4.3) in full is docs/methods/imu.md: the slave
model sample by sample (biases, and optionally mu, lever arm, time offset and the axis
matrices), weighted by the per-sample noise, Gauss-Newton with CasADi Jacobians, the
growing-window series, and the weak axis-matrix entries left out. The fastest path when
the master has its own IMU.

Public: :func:`estimate_imu` (method "imu" of aligner.estimate), :func:`fisher_information`
(the regression's Fisher information on a master IMU record, before any estimate: what
`aligner observability` reports for the axis matrices), :func:`imu_active_mask`,
:func:`weak_matrix_entries`, THETA_NAMES (the unknowns' names, aligner.diagnostics.fisher's
convention).
"""
from __future__ import annotations

import dataclasses
import functools
import math

import casadi as ca
import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData
from ..core.errors import InputError, user_name
from ..core.grades import noise_densities
from ..core.rotations import expm_neg_skew_sx
from ..core.samples import cell_edges, derivative, derivative_t, is_uniform
from ..core.settings import ImuSettings
from ..diagnostics.consistency import MAD_EFFICIENCY, check, fitted_residual_blocks_statistic
from ..diagnostics.fisher import absolute_scales, analyse, analyse_many, unknown_group
from ..diagnostics.metrics import robust_std
from ..records.gaps import BRIDGED_VARIANCE_FACTOR as factor
from ..records.resample import resample_master
from ..records.timing import cross_correlation
from ..results.result import EstimateResult, build_result
from ..runtime.casadi_jit import compile_functions
from .segments import SegmentEstimate, sym_to_matrix
from .windowed.model import PARAM_NAMES, SLICES
from .windowed.noise import RESIDUAL_REMEDY
from .windowed.solve import active_mask, full_vectors, result_unknowns

#: the regression's unknown vector theta: aligner.estimators.windowed's (b_a, b_g, mu, r, tau; 13
#: entries, its SLICES) followed by the symmetric axis matrices M_a, M_g
#: (docs/sensor-model.md), six entries each in aligner.estimators.segments.SYM_ORDER (xx, yy, zz,
#: xy, xz, yz), dimensionless
BASE_KEYS = ("b_a", "b_g", "mu", "r", "tau")
N_BASE = 13
SYM_SUFFIXES = ("xx", "yy", "zz", "xy", "xz", "yz")
THETA_SLICES = {**{k: SLICES[k] for k in BASE_KEYS}, "M_a": slice(N_BASE, N_BASE + 6),
                "M_g": slice(N_BASE + 6, N_BASE + 12)}
N_THETA = N_BASE + 12
THETA_NAMES = tuple(PARAM_NAMES[i] for k in BASE_KEYS for i in range(SLICES[k].start, SLICES[k].stop)) + tuple(
    f"{m}_{s}" for m in ("M_a", "M_g") for s in SYM_SUFFIXES)

#: fit / noise rounds when the noise is estimated: stop when no density moves by more
#: than NOISE_TOLERANCE (relative), after NOISE_ROUNDS at the most
NOISE_TOLERANCE = 1e-3
NOISE_ROUNDS = 12

#: per-sample data columns: slave w, f; master w, w', w'', f, f', f''; mean flag, dt
_COLS = 8 * 3 + 2


def imu_active_mask(estimate_misalignment=False, estimate_lever_arm=False, estimate_time_offset=False,
                    estimate_scale_factor=False, estimate_axis_misalignment=False) -> np.ndarray:
    """(N_THETA,) bool: the unknowns of theta the regression estimates. b_a, b_g always;
    estimate_scale_factor: the diagonals (xx, yy, zz) of M_a and M_g;
    estimate_axis_misalignment: their off-diagonal entries (xy, xz, yz)."""
    a = np.zeros(N_THETA, dtype=bool)
    base = active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset)
    for k in BASE_KEYS:
        a[THETA_SLICES[k]] = base[SLICES[k]]
    for k in ("M_a", "M_g"):
        sl = THETA_SLICES[k]
        a[sl.start:sl.start + 3] = bool(estimate_scale_factor)
        a[sl.start + 3:sl.stop] = bool(estimate_axis_misalignment)
    return a


def _sym_sx(m) -> ca.SX:
    """The symmetric 3x3 SX matrix of six SYM_ORDER entries (xx, yy, zz, xy, xz, yz)."""
    return ca.vertcat(ca.horzcat(m[0], m[3], m[4]), ca.horzcat(m[3], m[1], m[5]),
                      ca.horzcat(m[4], m[5], m[2]))


@functools.lru_cache(maxsize=None)
def _sample_function(active: tuple) -> ca.Function:
    """sample(theta[N_THETA], d[_COLS], inv_sigma[6]) -> (r (6) whitened: measured minus
    predicted (gyro, acc), J (6 x p) = d predicted / d theta[active], whitened). With an
    entry of M_a or M_g active the predictions are (I + M) C_sb (...) + b (the axis
    matrices of docs/sensor-model.md, applied to the master signal with its lever-arm
    and time-offset terms); with none active the expressions are those of the model
    without M (the results with the options off are unchanged bit for bit)."""
    theta = ca.SX.sym("theta", N_THETA)
    d = ca.SX.sym("d", _COLS)
    inv_sigma = ca.SX.sym("inv_sigma", 6)
    ws, fs, wm, w1, w2, fm, f1, f2 = (d[3 * i:3 * i + 3] for i in range(8))
    mean, dt = d[24], d[25]
    b_a, b_g, mu, r, tau = (theta[THETA_SLICES[k]] for k in BASE_KEYS)
    c_sb = expm_neg_skew_sx(mu)
    lever = ca.cross(w1, r) + ca.cross(wm, ca.cross(wm, r)) + mean * dt ** 2 / 12.0 * ca.cross(w1, ca.cross(w1, r))
    # the lever-arm term is seen late too: minus its rate times tau
    lever = lever - tau * (ca.cross(w2, r) + ca.cross(w1, ca.cross(wm, r)) + ca.cross(wm, ca.cross(w1, r)))
    w_rot = ca.mtimes(c_sb, wm - w1 * tau + 0.5 * w2 * tau ** 2)
    f_rot = ca.mtimes(c_sb, fm - f1 * tau + 0.5 * f2 * tau ** 2 + lever)
    if any(active[N_BASE:]):
        w_rot = w_rot + ca.mtimes(_sym_sx(theta[THETA_SLICES["M_g"]]), w_rot)
        f_rot = f_rot + ca.mtimes(_sym_sx(theta[THETA_SLICES["M_a"]]), f_rot)
    w_pred = w_rot + b_g
    f_pred = f_rot + b_a
    res = inv_sigma * ca.vertcat(ws - w_pred, fs - f_pred)
    idx = [i for i, on in enumerate(active) if on]
    jac = -ca.jacobian(res, ca.vertcat(*[theta[i] for i in idx]))
    # dense: the buffers of _evaluate hold every entry, structural zeros included
    return ca.Function("imu_sample", [theta, d, inv_sigma], [ca.densify(res), ca.densify(jac)])


@functools.lru_cache(maxsize=None)
def _residual_function(active: tuple) -> ca.Function:
    """residual(theta, d, inv_sigma) -> r (6): the sample function's whitened residual
    alone (the same operations, so the same numbers; the noise estimates need no
    Jacobian, a large part of the sample function's cost)."""
    sample = _sample_function(active)
    ins = [ca.SX.sym(sample.name_in(i), sample.sparsity_in(i)) for i in range(sample.n_in())]
    res, _ = sample(*ins)
    return ca.Function("imu_residual", ins, [ca.densify(res)])


#: most samples per call of the mapped sample function: a segment is evaluated in chunks
#: of EVAL_CHUNK, the last (and a short segment) padded to a power of two, so that few
#: sizes are ever built (a mapped Function costs ~2 kB per sample to build)
EVAL_CHUNK = 4096


def _chunk_size(n: int) -> int:
    return EVAL_CHUNK if n >= EVAL_CHUNK else max(64, 1 << (int(n) - 1).bit_length())


@functools.lru_cache(maxsize=None)
def _compiled_rows(active: tuple):
    """The C loops over the samples (aligner.runtime.casadi_jit.RowLoop) of the sample
    function and of the residual function, (sample, residual), compiled into
    imu_sample_KEY.so once per machine, as the windowed step is; or None when there is
    no C compiler or ALIGNER_NO_JIT is set (then CasADi's virtual machine maps them: the
    same operations in the same order, the same numbers bit for bit,
    tests/test_imu_to_imu.py). Several times faster than the virtual machine."""
    return compile_functions((_sample_function(active), _residual_function(active)), "imu_sample",
                             kind="rows")[1]


@functools.lru_cache(maxsize=32)
def _mapped(n: int, active: tuple, residual_only: bool = False) -> ca.Function:
    """The sample function (or the residual function) over n samples (theta and
    inv_sigma shared by all)."""
    fn = _residual_function(active) if residual_only else _sample_function(active)
    return fn.map(fn.name() + "_map", "serial", n, [0, 2], [])


def _bridged_on(imu: ImuData, t: np.ndarray, samples: str) -> np.ndarray | None:
    """(N,) flags on the epochs t: the resampled master IMU sample draws on a bridged
    master sample (its interval overlaps a bridged cell; instant samples: a bridged
    sample among the neighbours of the cubic spline's interval). None when none is."""
    if imu.bridged is None or not np.any(imu.bridged):
        return None
    tm = np.asarray(imu.t_s, dtype=float)
    bad = np.asarray(imu.bridged, dtype=bool)
    if samples == C.INSTANT:
        lo_m, hi_m = tm, tm
        lo, hi = t, t
    else:
        em, e = cell_edges(tm, samples), cell_edges(t, samples)
        lo_m, hi_m, lo, hi = em[:-1], em[1:], e[:-1], e[1:]
    # first and last master cell each new sample's interval touches (one cell of margin:
    # the spline of the running integral spreads a cell's error to its neighbours)
    a = np.clip(np.searchsorted(hi_m, lo, side="left") - 1, 0, len(tm) - 1)
    b = np.clip(np.searchsorted(lo_m, hi, side="right"), 0, len(tm) - 1)
    count = np.concatenate([[0], np.cumsum(bad)])
    out = (count[b + 1] - count[a]) > 0
    return out if out.any() else None


def _data(master: MasterData, slave: ImuData):
    """(t (N,), d (N, _COLS), row_weight (N,) or None) on the slave epochs the master IMU
    covers.

    Steps may vary (jitter, bridged drop-outs): the master derivatives are then taken on
    the real grid (aligner.core.samples.derivative_t, at the cell centres for interval means,
    whose means are the cells' mean values there to O(h^2)), each row carries its own
    interval length h_k, and row_weight scales each row's whitened residual by
    1 / sqrt(its variance over that of a measured sample of the mean step): h_mean / h_k
    for interval means (white noise averaged over h_k), times
    aligner.records.gaps.BRIDGED_VARIANCE_FACTOR F for a bridged slave sample, plus F - 1 for a
    master sample drawing on a bridged one (the master's error taken at the slave's
    level, the only noise the regression knows). None: every weight is 1 (a uniform
    record with no bridged sample: the results of the uniform formulas exactly)."""
    if master.imu is None:
        raise ValueError("method 'imu' needs the master's IMU (fx_mps2 ... wz_radps columns in the master file)")
    t = np.asarray(slave.t_s, dtype=float)
    tm = np.asarray(master.imu.t_s, dtype=float)
    keep = (t >= tm[0]) & (t <= tm[-1])
    if keep.sum() < 8:
        kind, name = user_name(master.imu, C.TIME)
        raise InputError(master.source, name, None,
                         f"the master IMU ({float(tm[0])!r} .. {float(tm[-1])!r} s) and the slave "
                         f"({float(t[0])!r} .. {float(t[-1])!r} s) share {int(keep.sum())} epochs; the imu "
                         "method needs at least 8", other_path=slave.source, kind=kind)
    t = t[keep]
    if master.imu.samples != slave.samples:
        raise ValueError(f"master IMU samples are {master.imu.samples!r} but slave samples are {slave.samples!r}")
    if len(tm) == len(t) and np.array_equal(tm, t):
        imu = master.imu
        master_bridged = None if imu.bridged is None or not np.any(imu.bridged) else np.asarray(imu.bridged)
    else:
        imu = resample_master(master, t).imu  # type: ignore[assignment]  # the master's IMU, resampled
        master_bridged = _bridged_on(master.imu, t, slave.samples)
    dt = np.diff(t)
    h = float(dt.mean())
    w, f = np.asarray(imu.w_ib_b_radps, dtype=float), np.asarray(imu.f_b_mps2, dtype=float)
    n = len(t)
    mean = slave.samples != C.INSTANT
    uniform = is_uniform(t)
    if uniform:
        w1, f1 = derivative(w, h), derivative(f, h)
        w2, f2 = derivative(w1, h), derivative(f1, h)
        width = np.full(n, h)
    else:
        if mean:
            edges = cell_edges(t, slave.samples)
            width = np.diff(edges)
            nodes = edges[:-1] + 0.5 * width
        else:
            nodes, width = t, np.full(n, h)
        w1, f1 = derivative_t(nodes, w), derivative_t(nodes, f)
        w2, f2 = derivative_t(nodes, w1), derivative_t(nodes, f1)
    variance = np.ones(n) if uniform or not mean else h / width
    slave_bridged = None if slave.bridged is None else np.asarray(slave.bridged, dtype=bool)[keep]
    extra = np.ones(n)
    if slave_bridged is not None and slave_bridged.any():
        extra = np.where(slave_bridged, factor, 1.0)
    if master_bridged is not None:
        extra = extra + np.where(master_bridged, factor - 1.0, 0.0)
    variance = variance * extra
    weight = None if np.all(variance == 1.0) else 1.0 / np.sqrt(variance)
    d = np.concatenate([slave.w_ib_b_radps[keep], slave.f_b_mps2[keep], w, w1, w2, f, f1, f2,
                        np.full((n, 1), 1.0 if mean else 0.0), width[:, None]], axis=1)
    return t, np.ascontiguousarray(d), weight


def first_noise_guess(raw: np.ndarray, sig: np.ndarray, *, gyro: bool, acc: bool) -> np.ndarray:
    """The per-sample noise std (6,: gyro rad/s, acc m/s^2) that weights the first fit when
    the noise is estimated: the robust scatter of the residuals at theta = 0 from sample to
    sample (raw (N, 6), unwhitened), over sqrt(2); sig (6,) the unit guess it replaces,
    kept on an axis whose scatter is zero or not finite, or whose noise is given.

    Differences take out what the unknowns put in the residuals (a constant bias, a
    misalignment times the slowly varying signals), so this is near the white noise the
    fit ends with. With the unit guess instead, a gyro residual (rad/s) weighs as much as
    an accelerometer one (m/s^2): the first fit then barely sees the gyros that fix the
    misalignment, and on a hover, where an accelerometer bias x, y and a tilt are nearly
    one direction, it could slide along that valley to a flipped mounting."""
    out = sig.copy()
    if len(raw) < 3:
        return out
    est = robust_std(np.diff(raw, axis=0)) / math.sqrt(2.0)
    use = np.isfinite(est) & (est > 0) & np.r_[np.full(3, gyro), np.full(3, acc)]
    out[use] = est[use]
    return out


def _noise_rate_hz(t_s: np.ndarray, samples: str) -> float:
    """The rate (Hz) whose per-sample noise standard deviation N sqrt(rate) the rows of
    :func:`_data` are whitened by, N the density.

    Interval means: 1 / the mean step, the reference of _data's row variances h / h_k (a
    mean over h_k has variance N^2 / h_k whatever the reference). Instant samples: the
    sensor's own rate, 1 / the median step: an instant sample's noise is N sqrt(its
    sampling rate) whatever happens to its neighbours, and a dropped sample lengthens a
    step without changing it (the mean step would take 5 % of samples dropped for a
    noise 2.5 % smaller on every sample: a chi-square per dof of 1.05 on a clean record
    and a sigma 2.5 % small). A uniform record: the mean step either way."""
    dt = np.diff(np.asarray(t_s, dtype=float))
    if samples == C.INSTANT and not is_uniform(t_s):
        return 1.0 / float(np.median(dt))
    return 1.0 / float(np.mean(dt))


def _evaluate(d, theta, inv_sigma, active, weight=None):
    """Per-sample whitened residuals (N, 6) and Jacobians (N, 6, p); weight (N,) or None:
    each row's 1 / sqrt(relative variance) (see :func:`_data`)."""
    r_all, j_all = _rows(d, theta, inv_sigma, active, residual_only=False)
    return _weighted(r_all.T, j_all.transpose(1, 0, 2), weight)


def residuals(d, theta, inv_sigma, active, weight=None):
    """:func:`_evaluate`'s residuals (N, 6) alone, by the residual function: the same
    numbers in the same memory layout, without the Jacobian's cost (the noise estimates)."""
    r_all, _ = _rows(d, theta, inv_sigma, active, residual_only=True)
    return r_all.T if weight is None else r_all.T * weight[:, None]


def _rows(d, theta, inv_sigma, active, residual_only):
    """(r (6, N), J (6, N, p) or None with residual_only): the sample function's (or the
    residual function's) outputs over the rows of d, unweighted, rows of the whitened
    residual outermost (the layout the sums over samples add in)."""
    act = tuple(bool(x) for x in active)
    n = len(d)
    p = sum(act)
    th, isg = np.ascontiguousarray(theta, dtype=float), np.ascontiguousarray(inv_sigma, dtype=float)
    loops = _compiled_rows(act)
    if loops is not None:
        # written by the loop in that layout: (6, n, 1) and (6, n, p)
        if residual_only:
            return loops[1](th, d, isg)[0][:, :, 0], None
        r3, j_all = loops[0](th, d, isg)
        return r3[:, :, 0], j_all
    # evaluated into numpy buffers (CasADi's column-major layout is numpy's C order of the
    # transposed shape): no conversion through DM, which costs as much as the evaluation
    # (samples are independent: a chunk's values are those of one call over the segment)
    m = _chunk_size(n)
    buf, run = _mapped(m, act, residual_only).buffer()
    chunk = np.empty((m, d.shape[1]))
    r_buf, j_buf = np.empty((m, 6)), np.empty((m * p, 6))          # (6, m) and (6, m p)
    buf.set_arg(0, memoryview(th))
    buf.set_arg(1, memoryview(chunk))
    buf.set_arg(2, memoryview(isg))
    buf.set_res(0, memoryview(r_buf))
    if not residual_only:
        buf.set_res(1, memoryview(j_buf))
    # the layout the DM conversion gave (rows of the whitened residual outermost): the
    # sums over samples then add in the same order
    r_all = np.empty((6, n))
    j_all = None if residual_only else np.empty((6, n, p))
    for c0 in range(0, n, m):
        k = min(m, n - c0)
        chunk[:k] = d[c0:c0 + k]
        chunk[k:] = d[c0 + k - 1]                 # padding: a copy of the last sample
        run()
        r_all[:, c0:c0 + k] = r_buf[:k].T
        if j_all is not None:
            j_all[:, c0:c0 + k] = j_buf.reshape(m, p, 6)[:k].transpose(2, 0, 1)
    return r_all, j_all


def _weighted(r, j, weight):
    """(r, j) with each row scaled by weight (N,) (None: as they are)."""
    if weight is not None:
        r = r * weight[:, None]
        j = j * weight[:, None, None]
    return r, j


#: the regression's time-offset model is a second-order Taylor series in tau, good for a
#: fraction of the motion's time scale only; a cross-correlation of the two gyro records
#: gives the start (searched over +-COARSE_MAX_OFFSET_S) when it is trustworthy: its peak
#: correlation above COARSE_MIN_CORRELATION. A record with no rate variation, such as a
#: straight line in simulation, correlates its noise only: over N samples of two
#: independent series the sample correlation has a standard deviation of 1 / sqrt(N), so its
#: largest value over the 2 * 0.3 s / step lags searched stays below 0.1 for N >= 1000
#: (4.5 standard deviations at N = 2000); 0.5 is far above that. A peak of 0.5 or more
#: is shared motion, whose lag the regression then refines. (0.9, the level before, sent
#: the QDR straight line 1 back to a zero start at its 0.897, and its fit stopped at 3.7 ms
#: where the DOTs are 98 ms apart.)
COARSE_MAX_OFFSET_S = 0.3
COARSE_MIN_CORRELATION = 0.5


def _centres(t: np.ndarray, samples: str) -> np.ndarray:
    """The centres of the cells interval-mean samples at epochs t cover (t for instant)."""
    if samples == C.INSTANT:
        return t
    e = cell_edges(t, samples)
    return 0.5 * (e[:-1] + e[1:])


def _coarse_time_offset(master: MasterData, slave: ImuData) -> tuple[float, float]:
    """(tau0 s, peak correlation): the cross-correlation start of the time offset, 0 when
    the gyro records do not correlate well enough for it to mean anything."""
    if master.imu is None:
        return 0.0, 0.0
    t_s, t_m = np.asarray(slave.t_s, dtype=float), np.asarray(master.imu.t_s, dtype=float)
    if slave.samples != C.INSTANT and not (is_uniform(t_s) and is_uniform(t_m) and math.isclose(
            float(np.mean(np.diff(t_s))), float(np.mean(np.diff(t_m))), rel_tol=1e-9)):
        # interval means stand for their cells' centres: cells of other lengths (another
        # rate, jitter) would otherwise read as a time offset of half their difference
        t_s, t_m = _centres(t_s, slave.samples), _centres(t_m, master.imu.samples)
    tau0, peak = cross_correlation(t_s, slave.w_ib_b_radps, t_m, master.imu.w_ib_b_radps,
                                   COARSE_MAX_OFFSET_S)
    return (tau0 if peak >= COARSE_MIN_CORRELATION else 0.0), peak


def _shifted(master: MasterData, tau_s: float) -> MasterData:
    """The master relabelled so that its sample of time t appears at t + tau_s: then
    w_m(t - tau_s) is read at the slave's stamp t."""
    nav = dataclasses.replace(master.nav, t_s=np.asarray(master.nav.t_s, float) + tau_s)
    imu = dataclasses.replace(master.imu, t_s=np.asarray(master.imu.t_s, float) + tau_s)  # type: ignore[type-var, union-attr]  # callers check the master's IMU
    return dataclasses.replace(master, nav=nav, imu=imu)


#: samples per block of the growing-window sums: their per-sample (p, p) products exist
#: for one block at a time (bounded memory on long segments)
SERIES_BLOCK = 4096


def _series_rows(hk: np.ndarray, gk: np.ndarray, names, active) -> tuple[np.ndarray, np.ndarray]:
    """(values (K, N_THETA), sigmas (K, N_THETA)) of the growing window's solves, one per
    normal matrix hk (K, p, p) and right-hand side gk (K, p): each
    aligner.estimators.windowed.solve.full_vectors of theta = pinv g (NaN where unobservable or
    inactive), the K solves at once (aligner.diagnostics.fisher.analyse_many)."""
    sol = analyse_many(hk, names)
    idx = np.flatnonzero(active)
    v_rows = np.full((len(hk), len(active)), np.nan)
    s_rows = np.full((len(hk), len(active)), np.nan)
    th = np.einsum("kab,kb->ka", sol.pinv, gk)
    v_rows[:, idx] = np.where(sol.observable, th, np.nan)
    s_rows[:, idx] = np.where(sol.observable, sol.sigma, np.nan)
    return v_rows, s_rows


def _growing_sums(j: np.ndarray, r: np.ndarray, theta_a: np.ndarray, ends) -> tuple[np.ndarray, np.ndarray]:
    """(H_k (K, p, p), g_k (K, p)): the normal matrix sum_{n < e_k} J_n^T J_n and the
    right-hand side sum J_n^T (r_n + J_n theta) of the samples before each end e_k (the
    growing window linearised at theta), accumulated block by block: sequential
    cumulative sums, the same additions in the same order as one cumulative sum over the
    whole segment."""
    n, _, p = j.shape
    ends = np.asarray(ends, dtype=int)
    hk, gk = np.empty((len(ends), p, p)), np.empty((len(ends), p))
    run_h = run_g = None
    for c0 in range(0, n, SERIES_BLOCK):
        c1 = min(n, c0 + SERIES_BLOCK)
        jb, rb = j[c0:c1], r[c0:c1]
        jj = np.einsum("nia,nib->nab", jb, jb)
        gg = np.einsum("nia,ni->na", jb, rb) + np.einsum("nab,b->na", jj, theta_a)
        if run_h is not None:
            jj[0] += run_h
            gg[0] += run_g
        np.cumsum(jj, axis=0, out=jj)
        np.cumsum(gg, axis=0, out=gg)
        pick = (ends > c0) & (ends <= c1)
        hk[pick] = jj[ends[pick] - 1 - c0]
        gk[pick] = gg[ends[pick] - 1 - c0]
        run_h, run_g = jj[-1].copy(), gg[-1].copy()
    return hk, gk


def weak_matrix_entries(own_information, names) -> np.ndarray:
    """(p,) bool: the entries of M_a, M_g among `names` (aligner.diagnostics.fisher names, "M_a_xx"
    ...) whose own information H_ii (the Fisher information were the entry the only
    unknown; dimensionless^-2) leaves a bound 1 / sqrt(H_ii) above half their a-priori
    scale (aligner.diagnostics.fisher.ABSOLUTE_SCALES): the record says (almost) nothing about them
    whatever the other unknowns, so they are not estimated. False for every other
    unknown."""
    own = np.asarray(own_information, dtype=float)
    scales = absolute_scales(names)
    is_m = np.array([unknown_group(n) in ("M_a", "M_g") for n in names], dtype=bool)
    with np.errstate(divide="ignore"):
        bound = np.where(own > 0, 1.0 / np.sqrt(np.where(own > 0, own, 1.0)), np.inf)
    return is_m & (bound > 0.5 * scales)


def _information(h: np.ndarray, obs) -> np.ndarray:
    """The segment's Fisher information of its unknowns: the normal matrix h = J^T J at
    the solution when every unknown is observable; otherwise the information of the
    observable ones alone, the inverse of their covariance block (aligner.diagnostics.fisher's
    pseudo-inverse, the unobservable ones held by its weak prior), zero in the rows and
    columns of the unobservable ones: combining segments then reproduces each one's own
    sigma, and a segment adds nothing along what it does not observe."""
    ok = np.asarray(obs.observable, dtype=bool)
    if ok.all():
        return h
    out = np.zeros_like(h)
    k = np.flatnonzero(ok)
    if k.size:
        cov = obs.pinv[np.ix_(k, k)]
        dd = np.sqrt(np.diag(cov))       # scaled: the unknowns' units differ by orders of magnitude
        out[np.ix_(k, k)] = np.linalg.inv(cov / np.outer(dd, dd)) / np.outer(dd, dd)
    return out


def estimate_imu(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """Slave biases by direct regression on the master IMU (method "imu").

    master: MasterData with .imu (body axes, same sample meaning as the slave). slave:
    ImuData; steps may vary (jitter, bridged drop-outs), master and slave epochs may
    differ (the master IMU is resampled to the slave's). Noise: densities vrw_mps_rts
    (m/s/sqrt(s)), arw_rad_rts (rad/sqrt(s)), per-sample stds, or a grade; none given:
    estimated from the residuals (per axis, a second pass). Optional unknowns:
    estimate_misalignment (mu rad), estimate_lever_arm (r m, master to slave, body
    axes), estimate_time_offset (tau s, slave stamp minus true time),
    estimate_scale_factor (the diagonals of the axis matrices M_a, M_g) and
    estimate_axis_misalignment (their off-diagonal entries; both: the full symmetric
    matrices of docs/sensor-model.md, dimensionless, result keys axis_matrix_acc and
    axis_matrix_gyro as 3x3, the entries not estimated null). Returns an
    EstimateResult with the Cramer-Rao sigma, observable flags and the growing-window
    series every update_interval_s s. settings: the fields of
    aligner.core.settings.ImuSettings, validated there. The record is cut into gap-free
    segments and their estimates combined by aligner.estimators.segments.estimate
    (:func:`estimate_segment` on each). The `gravity` setting does not enter: the
    regression compares the two IMUs in body axes, with no navigation solution.
    """
    from .segments import estimate

    cfg = ImuSettings.from_kwargs(**settings)
    return estimate(master, slave, cfg, estimate_segment, method="imu")


def estimate_segment(master: MasterData, slave: ImuData, settings, prior=None):
    """The regression on one gap-free segment: an aligner.estimators.segments.SegmentEstimate.

    settings: aligner.core.settings.ImuSettings. prior: the combined estimate of the segments
    before (unused: each segment's information is its own and aligner.estimators.segments adds
    them). x: bias_acc (3) m/s^2, bias_gyro (3) rad/s, then the optional unknowns
    estimated (misalignment rad, lever_arm m, time_offset s, then axis_matrix_acc and
    axis_matrix_gyro as six SYM_ORDER entries each when estimate_scale_factor or
    estimate_axis_misalignment is on; NaN where unobservable or not estimated);
    information: J^T J of the whitened residuals at the solution (the Fisher
    information, SI units; with unobservable unknowns, see :func:`_information`; zero
    rows and columns for the entries of M not estimated, e.g. the off-diagonal ones
    with only the scale factors on); observable: aligner.evaluation.observability's flags (False
    for an entry not estimated); result: the EstimateResult on the segment alone.
    """
    cfg = settings
    grade, vrw_mps_rts, arw_rad_rts = cfg.grade, cfg.vrw_mps_rts, cfg.arw_rad_rts
    noise_std_acc_mps2, noise_std_gyro_radps = cfg.noise_std_acc_mps2, cfg.noise_std_gyro_radps
    estimate_misalignment, estimate_lever_arm = cfg.estimate_misalignment, cfg.estimate_lever_arm
    estimate_time_offset, update_interval_s, max_iter = cfg.estimate_time_offset, cfg.update_interval_s, cfg.max_iter
    tau0, tau0_corr = (_coarse_time_offset(master, slave) if estimate_time_offset else (0.0, None))
    if tau0 != 0.0:
        master = _shifted(master, tau0)
    t, d, weight = _data(master, slave)
    rate = _noise_rate_hz(t, slave.samples)
    n_acc, n_gyro = noise_densities(grade, rate, vrw_mps_rts=vrw_mps_rts, arw_rad_rts=arw_rad_rts,
                                    noise_std_acc_mps2=noise_std_acc_mps2,
                                    noise_std_gyro_radps=noise_std_gyro_radps)
    noise_source = "given" if grade is None or vrw_mps_rts is not None else f"grade {grade}"
    estimate_sf, estimate_am = bool(cfg.estimate_scale_factor), bool(cfg.estimate_axis_misalignment)
    matrices = estimate_sf or estimate_am
    active = imu_active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset, estimate_sf,
                             estimate_am)
    names = [n for n, on in zip(THETA_NAMES, active) if on]
    estimated = n_acc is None or n_gyro is None
    sig = np.r_[n_gyro if n_gyro is not None else np.ones(3), n_acc if n_acc is not None else np.ones(3)]
    sig = sig * math.sqrt(rate)
    theta = np.zeros(N_THETA)
    if estimated:
        sig = first_noise_guess(residuals(d, theta, 1.0 / sig, active, weight) * sig, sig,
                                gyro=n_gyro is None, acc=n_acc is None)
    noise_rounds = 0
    # with the axis matrices: an entry of M whose own information could not halve its
    # a-priori range even were it the only unknown (weak_matrix_entries: e.g. a gyro
    # scale factor seen through the Earth rate only) is not estimated (fixed at zero,
    # reported null, zero information) and the fit is redone without it, as
    # aligner.evaluation.qdr_calibration does with the entries its flight does not separate
    while True:
        for noise_rounds in range(1, (NOISE_ROUNDS if estimated else 1) + 1):
            for _ in range(max_iter):
                r, j = _evaluate(d, theta, 1.0 / sig, active, weight)
                h = np.einsum("nia,nib->ab", j, j)
                obs = analyse(h, names)
                step = obs.pinv @ np.einsum("nia,ni->a", j, r)
                theta[active] += step
                s_ = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
                if np.all(np.abs(step) <= 1e-3 * np.where(s_ > 0, s_, np.inf)):
                    break
            if not estimated:
                break
            # the noise from the residuals at this fit, robust (median absolute deviation)
            # and per axis; fit and noise iterate until no density moves by NOISE_TOLERANCE
            # (the first fit, weighted by a unit guess, may stop short of convergence)
            r = residuals(d, theta, 1.0 / sig, active, weight)
            raw = r * sig
            est = robust_std(raw)
            new = sig.copy()
            if n_gyro is None:
                new[:3] = est[:3]
            if n_acc is None:
                new[3:] = est[3:]
            change = float(np.max(np.abs(new / sig - 1)))
            sig = new
            if change <= NOISE_TOLERANCE:
                break
        if not matrices:
            break
        # judged on the signals in the master's axes (theta = 0): at a mounting mu the
        # slave sees mu x f on an axis whose own f_i is constant, and an entry would gain
        # "information" of that 1e-3 size, exactly collinear with its neighbours (e.g.
        # M_a_xx through -mu_y f_z on axis x, where M_a_xz acts through f_z); leaving it
        # at zero costs the neighbour mu M (2nd order: 1.5e-5 for mu 1 mrad, M 1.5 %)
        _, j = _evaluate(d, np.zeros(N_THETA), 1.0 / sig, active, weight)
        weak = weak_matrix_entries(np.einsum("nia,nia->a", j, j), names)
        if not weak.any():
            break
        drop = np.flatnonzero(active)[weak]
        active[drop] = False
        theta[drop] = 0.0
        names = [n for n, on in zip(THETA_NAMES, active) if on]
    if estimated:
        noise_source = (f"estimated from the regression residuals at the fit: robust (median absolute "
                        f"deviation) per axis, fit and noise iterated to {NOISE_TOLERANCE:.1%} "
                        f"({noise_rounds} rounds)")
    r, j = _evaluate(d, theta, 1.0 / sig, active, weight)
    h = np.einsum("nia,nib->ab", j, j)
    obs = analyse(h, names)
    val, sg, ok = full_vectors(theta, obs, active)
    # growing-window series: cumulative normal equations linearised at the final theta
    if is_uniform(t):
        per = max(1, int(round(update_interval_s * rate)))
        ends = list(range(per, len(t) + 1, per))
    else:       # every update_interval_s of time: the last sample at or before t0 + k interval
        marks = t[0] + update_interval_s * np.arange(1, int((t[-1] - t[0]) / update_interval_s) + 1)
        ends = sorted(set(int(e) for e in np.searchsorted(t, marks + 1e-9 * update_interval_s, side="right")
                          if e > 0))
    if not ends or ends[-1] != len(t):
        ends.append(len(t))
    hk, gk = _growing_sums(j, r, theta[active], ends)
    v_rows, s_rows = _series_rows(hk, gk, names, active)
    v_rows[-1], s_rows[-1] = val, sg
    series = {C.TIME: t[np.array(ends) - 1]}
    for i, name in enumerate(C.SERIES_BIAS):
        series[name] = v_rows[:, i]
        series["sigma_" + name] = s_rows[:, i]
    observable, kw = result_unknowns(val, sg, ok, estimate_misalignment, estimate_lever_arm,
                                     estimate_time_offset, time_offset_start_s=tau0)
    dof = r.size - int(obs.observable.sum())
    settings = dict(grade=grade, vrw_mps_rts=sig[3:] / math.sqrt(rate), arw_rad_rts=sig[:3] / math.sqrt(rate),
                    estimate_misalignment=bool(estimate_misalignment), estimate_lever_arm=bool(estimate_lever_arm),
                    estimate_time_offset=bool(estimate_time_offset), update_interval_s=update_interval_s,
                    imu_samples=slave.samples)
    if matrices:
        settings.update(estimate_scale_factor=estimate_sf, estimate_axis_misalignment=estimate_am)
        kw.update(_matrix_unknowns(val, sg, ok, observable))
    extra = dict(unknowns=names, unobservable_combinations=obs.combinations, noise_source=noise_source,
                 chi2_per_dof=float(np.sum(r * r) / max(dof, 1)),
                 sigma_note="sqrt(diag((J^T J)^-1)) of the per-sample whitened residuals: the Cramer-Rao bound",
                 condition_index_threshold=obs.threshold, t_start_s=float(t[0]), t_end_s=float(t[-1]),
                 time_offset_start_s=tau0, time_offset_start_correlation=tau0_corr)

    what = f"the noise densities ({noise_source})"
    if estimated:
        # the level is the residuals' own (MADs): test their whiteness over the record.
        # The fit's share of the block sums is what its columns have there (an axis
        # matrix or misalignment seen through a maneuver faster than a block takes out
        # less than one degree of freedom each), not one per unknown
        consistency = check(*fitted_residual_blocks_statistic(r, j, obs.pinv),
                            "residual_block_chi2_per_dof", what, RESIDUAL_REMEDY,
                            dof_noise=MAD_EFFICIENCY * r.size)
    else:
        consistency = check(float(np.sum(r * r) / max(dof, 1)), dof, "residual_chi2_per_dof", what, RESIDUAL_REMEDY)
    result = build_result(
        "imu", bias_acc_mps2=val[SLICES["b_a"]], bias_gyro_radps=val[SLICES["b_g"]],
        sigma_bias_acc_mps2=sg[SLICES["b_a"]], sigma_bias_gyro_radps=sg[SLICES["b_g"]],
        observable=observable, settings=settings, series=series, extra=extra, consistency=consistency, **kw)
    # the unknown vector of aligner.estimators.segments: theta's order (b_a, b_g, mu, r, tau) is
    # UNKNOWNS' order; the time offset with the coarse start added back
    # (b_a, b_g, mu, r, tau, M_a, M_g) is UNKNOWNS' order; the time offset with the coarse
    # start added back; with the axis matrices, all six entries of each (the ones not
    # estimated with zero information)
    unknowns = tuple(u for u, on in zip(("bias_acc", "bias_gyro", "misalignment", "lever_arm", "time_offset",
                                         "axis_matrix_acc", "axis_matrix_gyro"),
                                        (True, True, estimate_misalignment, estimate_lever_arm,
                                         estimate_time_offset, matrices, matrices)) if on)
    present = active.copy()
    if matrices:
        present[N_BASE:] = True
    x = val.copy()
    if estimate_time_offset:
        x[THETA_SLICES["tau"]] = x[THETA_SLICES["tau"]] + tau0
    info = np.zeros((N_THETA, N_THETA))
    info[np.ix_(active, active)] = _information(h, obs)
    return SegmentEstimate(unknowns=unknowns, x=x[present], information=info[np.ix_(present, present)],
                           observable=ok[present], result=result)


def _matrix_unknowns(val, sg, ok, observable: dict) -> dict:
    """The axis matrices' build_result keywords (3x3 values and sigmas, NaN where
    unobservable or not estimated) from the full vectors of :func:`aligner.estimators.windowed.solve.full_vectors`; their
    3x3 observable flags are added to `observable`."""
    out = {}
    for key, obs_key, name, sigma_key in (
            ("M_a", C.OBSERVABLE_AXIS_MATRIX_ACC, C.RESULT_AXIS_MATRIX_ACC, C.RESULT_SIGMA_AXIS_MATRIX_ACC),
            ("M_g", C.OBSERVABLE_AXIS_MATRIX_GYRO, C.RESULT_AXIS_MATRIX_GYRO, C.RESULT_SIGMA_AXIS_MATRIX_GYRO)):
        sl = THETA_SLICES[key]
        observable[obs_key] = sym_to_matrix(ok[sl])
        out[name], out[sigma_key] = sym_to_matrix(val[sl]), sym_to_matrix(sg[sl])
    return out


def fisher_information(master: MasterData, n_acc_mps_rts, n_gyro_rad_rts, *, times_s=None,
                       estimate_misalignment=False, estimate_lever_arm=False, estimate_time_offset=False,
                       estimate_scale_factor=False, estimate_axis_misalignment=False) -> tuple[list, list]:
    """The Fisher information of the regression's unknowns on a master IMU record, before
    any estimate: (names, [H (p, p) per window]).

    master: MasterData with .imu (body axes; the slave is taken on the master's epochs
    with the same sample meaning). n_acc_mps_rts, n_gyro_rad_rts: the slave's white-noise
    densities, m/s/sqrt(s) and rad/sqrt(s), scalar or (3,) per axis. times_s: window
    lengths [t_0, t_0 + T] (s; None: the whole record; T beyond the record is clipped to
    it). The estimate_* flags choose the unknowns as in :func:`estimate_segment`; names
    are theirs in THETA_NAMES' order ("b_a_x", ..., "M_a_xx", ..., "M_g_yz"), H in SI
    (dimensionless for M). H = sum_n J_n^T J_n of the whitened per-sample residuals at
    theta = 0 (no mounting, lever arm, time offset or axis error): the Jacobian does not
    depend on the slave's values, and on theta only at second order (through mu, r, tau
    and M, all small); aligner.diagnostics.fisher.analyse of H gives the flags and the bounds."""
    if master.imu is None:
        raise ValueError("the imu regression's Fisher information needs the master's IMU (fx_mps2 ... wz_radps)")
    t, d, weight = _data(master, master.imu)
    rate = _noise_rate_hz(t, master.imu.samples)
    n_acc = np.broadcast_to(np.asarray(n_acc_mps_rts, dtype=float), (3,))
    n_gyro = np.broadcast_to(np.asarray(n_gyro_rad_rts, dtype=float), (3,))
    if not (np.all(n_acc > 0) and np.all(n_gyro > 0) and np.all(np.isfinite(n_acc)) and np.all(np.isfinite(n_gyro))):
        raise ValueError(f"the noise densities must be positive and finite, got acc {n_acc.tolist()} m/s/sqrt(s), "
                         f"gyro {n_gyro.tolist()} rad/sqrt(s)")
    active = imu_active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset,
                             estimate_scale_factor, estimate_axis_misalignment)
    names = [n for n, on in zip(THETA_NAMES, active) if on]
    sig = np.r_[n_gyro, n_acc] * math.sqrt(rate)
    theta = np.zeros(N_THETA)
    r, j = _evaluate(d, theta, 1.0 / sig, active, weight)
    if times_s is None:
        ends = [len(t)]
    else:
        ends = [max(1, int(np.searchsorted(t, t[0] + float(T) + 1e-9 * max(float(T), 1.0), side="right")))
                for T in times_s]
    hk, _ = _growing_sums(j, r, theta[active], ends)
    return names, [0.5 * (h + h.T) for h in hk]
