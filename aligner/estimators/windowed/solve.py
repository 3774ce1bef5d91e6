"""The windowed estimator's solver: compiled steps, normal equations, Gauss-Newton, result vectors.

The model's step functions compiled to C (aligner.runtime.casadi_jit) or mapped by
CasADi, evaluated over steps k0..k1-1 (evaluate_steps, step_residuals,
normal_equations), the chunked normal equations (Chunk) and their observability-truncated
solve, Gauss-Newton over a batch, and the unknowns' mask and full vectors of a result
(active_mask, full_vectors, result_unknowns).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...core import columns as C
from ...diagnostics.fisher import analyse, analyse_many
from ...runtime.casadi_jit import compile_functions
from ..segments import sym_to_matrix
from .model import (
    N_THETA,
    PARAM_NAMES,
    SLICES,
    WindowedData,
    node_pre_function,
    node_start_function,
    node_width,
    normal_function,
    residual_function,
    step_function,
)

#: relinearise a chunk when the estimate has moved this many sigma from its point. The
#: model is affine in theta up to O(|mu|) (the expm of C_sb) and O(dt |F|) (the stage
#: coupling), both < 1e-2 here, so a linearisation point off by Delta costs < 1e-2 Delta:
#: at 3 sigma, < 0.03 sigma. (The final pass of the growing window is a full Gauss-Newton.)
RELINEARISE_SIGMA = 3.0


@functools.lru_cache(maxsize=None)
def _compiled_step(active: tuple) -> tuple:
    """The step, normal-equation and residual functions compiled to C ($CC or gcc, -O1,
    once per machine, cached in aligner.core.cbuild.cache_dir()/casadi-VERSION keyed by the
    hash of the generated source, the compiler and its flags):
    4-5x faster than CasADi's virtual machine, as casadi.external Functions. Falls back
    to the virtual machine if there is no C compiler or ALIGNER_NO_JIT is set."""
    return _compiled(active)[0]


@functools.lru_cache(maxsize=None)
def _compiled_loops(active: tuple):
    """The compiled functions' C loops (aligner.runtime.casadi_jit.StepLoop, in
    _compiled_step's order), or None when they are not compiled (then the CasADi map of
    _compiled_step's functions is used)."""
    return _compiled(active)[1]


@functools.lru_cache(maxsize=None)
def _compiled(active: tuple):
    """(compiled, loops) of the step, normal-equation and residual functions
    (aligner.runtime.casadi_jit.compile_functions, into windowed_step_KEY.so)."""
    fns = (step_function(active), normal_function(active), residual_function(active))
    return compile_functions(fns, "windowed_step")


@functools.lru_cache(maxsize=None)
def compiled_pre():
    """The row functions of prepare's columns (aligner.estimators.windowed.model:
    node_pre_function, node_start_function) compiled with their row loops
    (aligner.runtime.casadi_jit.RowLoop, into windowed_pre_KEY.so), or None (no compiler:
    CasADi's map)."""
    return compile_functions((node_pre_function(), node_start_function()), "windowed_pre", kind="rows")[1]


def _rows_of(index: int, fn: ca.Function, rows: np.ndarray) -> np.ndarray:
    """(n, m): the row function fn (outputs (1, m)) over rows, compiled (compiled_pre's
    index-th loop) or by CasADi's map (the same generated operations)."""
    loops = compiled_pre()
    none = np.zeros(0)
    if loops is not None:
        return loops[index](none, rows, none)[0][0]     # (1, n, m): row-major
    # the map stacks the (1, m) outputs side by side: (1, n m)
    return np.asarray(fn.map(len(rows), "serial")(none, rows.T, none)).reshape(len(rows), -1)


def with_node_pre(rows: np.ndarray, starts: bool = True) -> np.ndarray:
    """rows (n, NODE_SIZE) of node columns with the error rates' node-only part
    (node_pre_function) and a step's first stage from the row (node_start_function)
    appended: (n, node_width()), C-contiguous (the step functions' rows; prepare makes
    them once). starts False (the midpoints: no step starts there): zeros in the last."""
    rows = np.ascontiguousarray(rows, dtype=float)
    n, m = rows.shape
    out = np.zeros((n, node_width()))
    out[:, :m] = rows
    pre = _rows_of(0, node_pre_function(), rows)
    out[:, m:m + pre.shape[1]] = pre
    if starts:
        out[:, m + pre.shape[1]:] = _rows_of(1, node_start_function(), out)
    return out


@functools.lru_cache(maxsize=256)
def _mapped(n: int, active: tuple) -> ca.Function:
    return _compiled_step(active)[0].map(n, "serial")


@functools.lru_cache(maxsize=256)
def _mapped_residual(n: int, active: tuple) -> ca.Function:
    return _compiled_step(active)[2].map(n, "serial")


@functools.lru_cache(maxsize=256)
def _mapped_normal(n: int, active: tuple) -> ca.Function:
    """The normal equations summed over n steps (theta broadcast, outputs reduced)."""
    return _compiled_step(active)[1].map("windowed_normal_map", "serial", n, [0], [0, 1, 2])


def evaluate_steps(data: WindowedData, theta: np.ndarray, k0: int, k1: int, active=None):
    """Whitened residuals r (k1-k0, 6) and Jacobians J = d pred / d theta (k1-k0, 6, N_THETA)
    of steps k0..k1-1 (step k from epoch k to k+1), at theta (N_THETA,); columns of unknowns
    not in `active` (bool (N_THETA,), default all) are zero."""
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    r, jj = evaluate_active_steps(data, theta, k0, k1, act)
    if sum(act) == N_THETA:
        return r, jj
    j = np.zeros((len(r), 6, N_THETA))
    j[:, :, list(np.flatnonzero(act))] = jj
    return r, j


def evaluate_active_steps(data: WindowedData, theta: np.ndarray, k0: int, k1: int, active=None):
    """:func:`evaluate_steps` with the Jacobian's columns of the active unknowns alone:
    r (k1-k0, 6), J (k1-k0, 6, p), p = active.sum() (the same numbers: products and sums
    of them over J's columns need not carry the zero columns of the other unknowns)."""
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    p = sum(act)
    n = k1 - k0
    if n <= 0:
        return np.zeros((0, 6)), np.zeros((0, 6, p))
    loops = _compiled_loops(act)
    if loops is not None:
        r, j = loops[0](data, theta, k0, k1, reduce=False)      # (n, 1, 6), (n, p, 6)
        return r[:, 0, :], j.transpose(0, 2, 1)
    # CasADi stacks mapped matrix inputs horizontally: [W_0 W_1 ...], each 6x6
    r, j = _mapped(n, act)(theta, *data.casadi_inputs(k0, k1))
    return np.asarray(r).T, np.asarray(j).reshape(6, n, p).transpose(1, 0, 2)


def padded_matrices(x: np.ndarray, active) -> np.ndarray:
    """x (..., p, p) over the active unknowns (bool (N_THETA,), p of them) laid into
    (..., N_THETA, N_THETA), zero in the rows and columns of the others."""
    idx = np.flatnonzero(np.asarray(active, dtype=bool))
    out = np.zeros(x.shape[:-2] + (N_THETA, N_THETA))
    out[..., idx[:, None], idx[None, :]] = x
    return out


def padded_vectors(x: np.ndarray, active) -> np.ndarray:
    """x (..., p) over the active unknowns laid into (..., N_THETA), zero for the others."""
    out = np.zeros(x.shape[:-1] + (N_THETA,))
    out[..., np.flatnonzero(np.asarray(active, dtype=bool))] = x
    return out


def step_residuals(data: WindowedData, theta: np.ndarray, k0: int = 0, k1: int | None = None, active=None,
                   chunk_steps: int = 2000) -> np.ndarray:
    """Whitened residuals r (k1-k0, 6) of steps k0..k1-1 at theta (N_THETA,), without the
    Jacobian (the same numbers as evaluate_steps's r), chunk_steps steps per CasADi call."""
    k1 = len(data.dt_s) if k1 is None else k1
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    loops = _compiled_loops(act)
    if loops is not None:
        return loops[2](data, theta, k0, k1, reduce=False)[0][:, 0, :] if k1 > k0 else np.zeros((0, 6))
    out = np.empty((max(k1 - k0, 0), 6))
    for s in range(k0, k1, chunk_steps):
        e = min(s + chunk_steps, k1)
        n = e - s
        r = _mapped_residual(n, act)(theta, *data.casadi_inputs(s, e))
        out[s - k0:e - k0] = np.asarray(r).T
    return out


# ------------------------------------------------------------------------ the solver
@dataclass
class Chunk:
    """Normal equations of the steps k0..k1-1 linearised at theta_lin: H = sum J^T J,
    g = sum J^T r (r, J whitened, J = d pred / d theta), rtr = sum r^T r."""

    k0: int
    k1: int
    theta_lin: np.ndarray
    h: np.ndarray
    g: np.ndarray
    rtr: float


def normal_equations(data: WindowedData, theta, k0: int, k1: int, active=None):
    """(H (N_THETA, N_THETA), g (N_THETA,), rtr) = (sum J^T J, sum J^T r, sum r^T r) of steps k0..k1-1 at
    theta, summed inside CasADi; rows/columns of inactive unknowns are zero."""
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    idx = np.flatnonzero(act)
    h, g = np.zeros((N_THETA, N_THETA)), np.zeros(N_THETA)
    n = k1 - k0
    if n <= 0:
        return h, g, 0.0
    loops = _compiled_loops(act)
    if loops is not None:
        hh, gg, rr = loops[1](data, theta, k0, k1, reduce=True)
    else:
        hh, gg, rr = _mapped_normal(n, act)(theta, *data.casadi_inputs(k0, k1))
    h[np.ix_(idx, idx)] = np.asarray(hh)
    g[idx] = np.asarray(gg).ravel()
    return h, g, float(np.asarray(rr).item())


def chunk(data, theta, k0, k1, active=None) -> Chunk:
    # r(theta + d) ~ r - J d  (J = d pred / d theta)
    h, g, rtr = normal_equations(data, theta, k0, k1, active)
    return Chunk(k0, k1, np.asarray(theta, dtype=float).copy(), h, g, rtr)


def solve(h_full, rhs_full, active):
    """theta minimising the linearised cost, given H = sum H_c and rhs = sum (g_c + H_c
    theta_c) (each chunk's cost ||r_c - J_c (theta - theta_c)||^2), by the
    observability-truncated pseudo-inverse; returns (theta (N_THETA,), Observability)."""
    a = np.asarray(active, dtype=bool)
    obs = analyse(h_full[np.ix_(a, a)], [n for n, on in zip(PARAM_NAMES, a) if on])
    theta = np.zeros(N_THETA)
    theta[a] = obs.pinv @ rhs_full[a]
    return theta, obs


def solve_many(h_active, rhs_stack, active) -> list:
    """:func:`solve` of each of K normal equations at once (aligner.diagnostics.fisher.analyse_many),
    given the active unknowns' rows and columns of the normal matrices alone, h_active
    (K, p, p) (p = active.sum()), and rhs_stack (K, N_THETA): a list of (theta (N_THETA,),
    Solution), the Solution holding the observable flags, sigma and pinv of the active
    unknowns, as the Observability of solve does."""
    stack = solve_stack(h_active, rhs_stack, active)
    return [stack[i] for i in range(len(stack))]


@dataclass
class SolutionStack:
    """K solutions as arrays (:func:`solve_stack`): theta (K, N_THETA), and of the active
    unknowns observable (K, p) bool, sigma (K, p), pinv (K, p, p); full_vectors_many reads
    them as it reads a list of (theta, Solution) pairs (no K objects made and taken apart)."""

    theta: np.ndarray
    observable: np.ndarray
    sigma: np.ndarray
    pinv: np.ndarray

    def __len__(self) -> int:
        return len(self.theta)

    def __getitem__(self, i: int):
        """The i-th solution as solve_many gives it: (theta (N_THETA,), Solution)."""
        return self.theta[i], Solution(self.observable[i], self.sigma[i], self.pinv[i])

    def with_last(self, theta, obs) -> SolutionStack:
        """A copy with the last solution replaced by (theta (N_THETA,), Observability)."""
        out = SolutionStack(self.theta.copy(), self.observable.copy(), self.sigma.copy(), self.pinv.copy())
        out.theta[-1], out.observable[-1], out.sigma[-1], out.pinv[-1] = theta, obs.observable, obs.sigma, obs.pinv
        return out


def solve_stack(h_active, rhs_stack, active) -> SolutionStack:
    """:func:`solve_many`'s solutions as one SolutionStack (the same numbers)."""
    a = np.asarray(active, dtype=bool)
    idx = np.flatnonzero(a)
    sol = analyse_many(np.asarray(h_active), [n for n, on in zip(PARAM_NAMES, a) if on])
    theta = np.zeros((len(sol.pinv), N_THETA))
    theta[:, idx] = (sol.pinv @ np.asarray(rhs_stack)[:, idx, None])[:, :, 0]
    return SolutionStack(theta, sol.observable, sol.sigma, sol.pinv)


@dataclass
class Solution:
    """One of solve_many's solutions: what full_vectors and moved read of an Observability."""

    observable: np.ndarray
    sigma: np.ndarray
    pinv: np.ndarray


def _solve_chunks(chunks, active):
    return solve(sum(c.h for c in chunks), sum(c.g + c.h @ c.theta_lin for c in chunks), active)


def moved(lin_lo, lin_hi, theta, obs, active) -> bool:
    """Has theta moved more than RELINEARISE_SIGMA sigma from any linearisation point?
    lin_lo, lin_hi: (N_THETA,) per-unknown minimum and maximum of the points."""
    sig = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
    sig = np.where(sig > 0, sig, np.inf)
    d = np.maximum(lin_hi - theta, theta - lin_lo)[active] / sig
    return bool(np.max(d) > RELINEARISE_SIGMA)


def span(points) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(list(points), dtype=float).reshape(-1, N_THETA)
    return pts.min(axis=0), pts.max(axis=0)


def gauss_newton(data: WindowedData, active, k0=0, k1=None, theta0=None, max_iter=8, chunk_steps=2000):
    """Full Gauss-Newton over steps k0..k1-1, stopping when the step is below 1e-3 sigma
    on every unknown: returns (theta (N_THETA,), Observability, chunks at the last point)."""
    k1 = len(data.dt_s) if k1 is None else k1
    active = np.asarray(active, dtype=bool)
    theta = np.zeros(N_THETA) if theta0 is None else np.asarray(theta0, dtype=float).copy()
    for it in range(max_iter):
        chunks = [chunk(data, theta, s, min(s + chunk_steps, k1), active) for s in range(k0, k1, chunk_steps)]
        new, obs = _solve_chunks(chunks, active)
        sig = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
        step = np.abs((new - theta)[active])
        theta = new
        if np.all(step <= 1e-3 * np.where(sig > 0, sig, np.inf)):
            break
    return theta, obs, chunks


# ------------------------------------------------------------------------ results
def active_mask(estimate_misalignment=False, estimate_lever_arm=False, estimate_time_offset=False,
                estimate_scale_factor=False, estimate_axis_misalignment=False):
    """(N_THETA,) bool: the unknowns estimated. The biases always; estimate_scale_factor:
    the diagonals (xx, yy, zz) of both axis matrices M_a, M_g; estimate_axis_misalignment:
    their off-diagonal entries (xy, xz, yz)."""
    a = np.zeros(N_THETA, dtype=bool)
    a[SLICES["b_a"]] = a[SLICES["b_g"]] = True
    a[SLICES["mu"]] = bool(estimate_misalignment)
    a[SLICES["r"]] = bool(estimate_lever_arm)
    a[SLICES["tau"]] = bool(estimate_time_offset)
    for key in ("M_a", "M_g"):
        start = SLICES[key].start
        a[start:start + 3] = bool(estimate_scale_factor)
        a[start + 3:start + 6] = bool(estimate_axis_misalignment)
    return a


def need_kinematics(active) -> bool:
    """Does the step need the master's f, w (and derivatives)? For mu, r, tau and the
    axis matrices (every unknown but the biases)."""
    return bool(np.asarray(active, dtype=bool)[6:].any())


def full_vectors(theta, obs, active):
    """(value (n,), sigma (n,), observable (n,) bool) with NaN for unobservable or inactive
    unknowns; n = len(active), the layout's length (N_THETA here, the imu regression's
    own in aligner.estimators.imu_to_imu)."""
    n = len(active)
    val = np.full(n, np.nan)
    sig = np.full(n, np.nan)
    ok = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(active)
    ok[idx] = obs.observable
    val[idx] = np.where(obs.observable, theta[idx], np.nan)
    sig[idx] = np.where(obs.observable, obs.sigma, np.nan)
    return val, sig, ok


def full_vectors_many(fits, active):
    """:func:`full_vectors` of each (theta (n,), Observability or Solution) of fits (or
    of a SolutionStack) at once: (values (K, n), sigmas (K, n), observable (K, n) bool), the same numbers."""
    n = len(active)
    idx = np.flatnonzero(active)
    k_n = len(fits)
    if isinstance(fits, SolutionStack):
        theta, observable, sigma = fits.theta, fits.observable.astype(bool), fits.sigma
    else:
        theta = np.array([f[0] for f in fits]).reshape(k_n, n)
        observable = np.array([f[1].observable for f in fits], dtype=bool).reshape(k_n, len(idx))
        sigma = np.array([f[1].sigma for f in fits], dtype=float).reshape(k_n, len(idx))
    val = np.full((k_n, n), np.nan)
    sig = np.full((k_n, n), np.nan)
    ok = np.zeros((k_n, n), dtype=bool)
    ok[:, idx] = observable
    val[:, idx] = np.where(observable, theta[:, idx], np.nan)
    sig[:, idx] = np.where(observable, sigma, np.nan)
    return val, sig, ok


def result_unknowns(val, sig, ok, estimate_misalignment=False, estimate_lever_arm=False,
                    estimate_time_offset=False, time_offset_start_s=0.0, estimate_scale_factor=False,
                    estimate_axis_misalignment=False):
    """(observable, kwargs) for EstimateResult from full parameter vectors (val, sig, ok of
    full_vectors): the bias flags always, the optional unknowns that were estimated with
    their sigmas. time_offset_start_s: an offset already removed from the data (added back).
    The axis matrices (either flag) come as (3, 3) matrices (aligner.estimators.segments.sym_to_matrix),
    the entries not estimated NaN and flagged False."""
    observable = {C.OBSERVABLE_BIAS_ACC: ok[SLICES["b_a"]], C.OBSERVABLE_BIAS_GYRO: ok[SLICES["b_g"]]}
    kw = {}
    if estimate_misalignment:
        observable[C.OBSERVABLE_MISALIGNMENT] = ok[SLICES["mu"]]
        kw.update(misalignment_rad=val[SLICES["mu"]], sigma_misalignment_rad=sig[SLICES["mu"]])
    if estimate_lever_arm:
        observable[C.OBSERVABLE_LEVER_ARM] = ok[SLICES["r"]]
        kw.update(lever_arm_m=val[SLICES["r"]], sigma_lever_arm_m=sig[SLICES["r"]])
    if estimate_time_offset:
        observable[C.OBSERVABLE_TIME_OFFSET] = ok[SLICES["tau"]]
        kw.update(time_offset_s=float(time_offset_start_s + val[SLICES["tau"]][0]),
                  sigma_time_offset_s=float(sig[SLICES["tau"]][0]))
    if estimate_scale_factor or estimate_axis_misalignment:
        for key, res_key, obs_key in (("M_a", C.RESULT_AXIS_MATRIX_ACC, C.OBSERVABLE_AXIS_MATRIX_ACC),
                                      ("M_g", C.RESULT_AXIS_MATRIX_GYRO, C.OBSERVABLE_AXIS_MATRIX_GYRO)):
            sl = SLICES[key]
            observable[obs_key] = sym_to_matrix(ok[sl]).astype(bool)
            kw[res_key] = sym_to_matrix(val[sl])
            kw["sigma_" + res_key] = sym_to_matrix(sig[sl])
    return observable, kw
