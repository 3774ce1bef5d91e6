"""The paper's differential estimator (method "differential"): per-epoch bias solve and averaging.

The design (docs/formulation.md section 4.1) in full is docs/methods/differential.md: the
slave INS's errors eps, dv against the master, their rates by numerical differentiation,
the six-equation bias solve every epoch (nonlinear, linear or CasADi rootfinder), the
average of the per-epoch estimates (the expanding-window mean, or the paper's low-pass
filter), optional feedback, and the sigma from the per-epoch estimates' Allan density.

Everything is vectorised over epochs; the only loops are over feedback segments and
over filter chunks.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Protocol, get_args

import numpy as np

from ..core import columns as C
from ..core import generated_kernels
from ..core import settings as S
from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InsRunawayError, MisalignmentLimitError, StrapdownDivergedError, refuse
from ..core.ins import integrate
from ..core.misalignment import misalignment, misalignment_dcm
from ..core.reductions import cluster_means, column_means, median_step_s
from ..core.rotations import wrap_pi
from ..core.samples import at_epochs, is_uniform
from ..diagnostics.consistency import allan_correction, block_means_statistic, block_means_within_statistic, check
from ..diagnostics.fisher import smallest_singular_values_3x3
from ..generated import bias_solve as _gen
from ..io.csv_files import require_duration, source_of
from ..records.epochs import RESAMPLE_EDGE_STEPS, common_epochs  # noqa: F401  (re-exported: their old home)
from ..results.result import bias_series, build_result
from ..runtime.streaming import MEAN_START_EPOCHS, dcm_from_quaternions, dcm_from_trig, sincos
from ..runtime.streaming import integrate as integrate_streaming
from .segments import SegmentEstimate

#: the allowed values of the settings (aligner.core.settings, written once there)
DIFFERENTIATORS = get_args(S.Differentiator)
SOLVES = get_args(S.Solve)
ROOTFINDER_PLUGINS = get_args(S.RootfinderPlugin)
LOWPASS_INITS = get_args(S.LowpassInit)
#: how the per-epoch estimates are averaged (docs/methods/differential.md, step 5)
FILTERS = get_args(S.Filter)
#: slave INS: aligner.core.ins.integrate (4th-order batch) or aligner.runtime.streaming.integrate (the C runtime's causal one)
INS_CHOICES = get_args(S.Ins)

#: Allan-variance cluster for the noise density of the per-epoch estimates, s: long
#: against the differentiator's span (2 samples; a Savitzky-Golay window) so that the
#: short-range correlation it introduces averages out (2.5 % low at 20 samples for the
#: central difference), short against the record.
NOISE_CLUSTER_S = 0.2


#: smallest singular value of the per-epoch solve's Jacobian below which an epoch's
#: solve counts as singular. The Jacobian (blockdiag(-C_hat, -C)) is orthogonal, so its
#: singular values are 1 up to rounding; 1e-6 flags only a broken (non-finite or
#: degenerate) epoch.
SINGULAR_SV = 1e-6
#: the smallest singular value is evaluated at every JACOBIAN_STRIDE-th epoch of each
#: feedback segment (its first included): being 1 up to rounding at every finite epoch, it
#: tells the rounding, and a non-finite input at any epoch makes the estimates from it on
#: non-finite, which the observable flag sees; per epoch it cost a fifth of a long run
JACOBIAN_STRIDE = 10


#: the estimator's settings: aligner.core.settings.DifferentialSettings (re-exported here)
DifferentialSettings = S.DifferentialSettings


@dataclass
class DifferentialOutput:
    """Everything the differential estimator computed, at the N common epochs.

    t_s (N,) s. eps_rad (N, 3) misalignment, NED, rad; eps_dot_radps (N, 3) its rate;
    dv_mps, dv_dot_mps2 (N, 3) NED velocity error and its rate; dp (N, 3) position
    error (dlat rad, dlon rad, dh m). All errors are slave minus master, of the INS run
    of each feedback segment (they restart at zero after each re-initialisation).
    raw_acc_mps2, raw_gyro_radps (N, 3): the per-epoch bias estimates (body axes),
    including the feedback correction; acc_mps2, gyro_radps (N, 3): after the low-pass
    filter; sigma_acc_mps2, sigma_gyro_radps (N, 3): their one-sigma uncertainty.
    noise_density_acc_mps2_rts, noise_density_gyro_radps_rts (3,): measured density of
    the per-epoch estimates (m/s^2/sqrt(Hz) = m/s/sqrt(s); rad/s/sqrt(Hz) = rad/sqrt(s)).
    tau_s (N,): the filter's time constant at each epoch. min_singular_value (N,): of the
    per-epoch solve's Jacobian, at every JACOBIAN_STRIDE-th epoch of each feedback segment
    (+inf at the others). segment_starts: epoch indices where the slave INS was
    (re-)initialised. master: the master on these epochs; slave_f_b_mps2 and
    slave_w_ib_b_radps: the slave IMU samples used (uncorrected).
    """

    t_s: np.ndarray
    eps_rad: np.ndarray
    eps_dot_radps: np.ndarray
    dv_mps: np.ndarray
    dv_dot_mps2: np.ndarray
    dp: np.ndarray
    raw_acc_mps2: np.ndarray
    raw_gyro_radps: np.ndarray
    acc_mps2: np.ndarray
    gyro_radps: np.ndarray
    sigma_acc_mps2: np.ndarray
    sigma_gyro_radps: np.ndarray
    noise_density_acc_mps2_rts: np.ndarray
    noise_density_gyro_radps_rts: np.ndarray
    tau_s: np.ndarray
    min_singular_value: np.ndarray
    segment_starts: list
    settings: DifferentialSettings
    master: MasterData
    slave_f_b_mps2: np.ndarray
    slave_w_ib_b_radps: np.ndarray


# ------------------------------------------------------------------------------ inputs

# ---------------------------------------------------------------------------- pieces

def differentiate(t_s: np.ndarray, x: np.ndarray, settings: DifferentialSettings) -> np.ndarray:
    """d x / dt along axis 0 for x (N, ...) at times t_s (N,), s, by settings.differentiator."""
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    if settings.differentiator == "central" or n < 3:
        if n == 1:
            return np.zeros_like(x)       # one epoch: no rate (a feedback segment cut by the record's end)
        if n < 3:
            return np.gradient(x, t, axis=0, edge_order=1)
        return np.gradient(x, t, axis=0, edge_order=2)
    from scipy.signal import savgol_filter

    dt = np.diff(t)
    h = float(np.mean(dt))
    if np.max(np.abs(dt - h)) > 1e-6 * h:
        refuse("differentiator='savgol'", f"to this record: it needs uniform time steps (this record's steps "
               f"range from {dt.min():.6g} to {dt.max():.6g} s); use differentiator='central', which "
               "differentiates on the real steps")
    window = int(round(settings.savgol_window_s / h))
    window = max(window, settings.savgol_polyorder + 2)
    window += 1 - window % 2  # odd
    if window > n:
        # a segment shorter than the window: a central difference is the honest fallback
        return np.gradient(x, t, axis=0, edge_order=2)
    return savgol_filter(x, window, settings.savgol_polyorder, deriv=1, delta=h, axis=0, mode="interp")


def errors(master_nav: NavSolution, slave_nav: NavSolution, order="exact", slave_dcm=None):
    """(eps rad, dv m/s, dp) slave minus master at common epochs: eps (N, 3) NED
    misalignment (aligner.misalignment of the given order; "exact" from slave_dcm (N, 3,
    3), the slave's C_b^n, when given), dv (N, 3) NED velocity error, dp (N, 3) = (dlat
    rad, dlon rad wrapped to [-pi, pi), dh m). With slave_dcm (the streaming INS) the
    master's C_b^n is made as the C runtime makes it, from aligner.runtime.streaming.sincos."""
    if order == "exact" and slave_dcm is not None:
        eps = misalignment_dcm(master_nav.rpy_rad, slave_dcm, master_dcm=dcm_from_trig(*sincos(master_nav.rpy_rad)))
    else:
        eps = misalignment(master_nav.rpy_rad, slave_nav.rpy_rad, order=order)
    dv = slave_nav.v_ned_mps - master_nav.v_ned_mps
    dp = np.column_stack([
        slave_nav.lat_rad - master_nav.lat_rad,
        wrap_pi(slave_nav.lon_rad - master_nav.lon_rad),
        slave_nav.h_m - master_nav.h_m,
    ])
    return eps, dv, dp


def solve_biases(nav: NavSolution, f_b_mps2, eps_rad, dv_mps, dp, eps_dot_radps, dv_dot_mps2,
                 solve: str = "nonlinear", rootfinder_plugin: str = "newton", c_trig: bool = False):
    """Per-epoch six-equation bias solve, vectorised over N epochs.

    nav: the master at the N epochs. f_b_mps2 (N, 3): the slave's measured specific force
    (body, m/s^2) at the epochs. eps_rad, dv_mps, dp, eps_dot_radps, dv_dot_mps2 (N, 3):
    errors and their rates, slave minus master (see :func:`errors`). Returns
    (b_acc_mps2 (N, 3), b_gyro_radps (N, 3)), body axes. c_trig: the nonlinear solve from
    the master's sines and cosines by aligner.runtime.streaming.sincos, as the C runtime
    takes them (ins="streaming", which the C backend is checked against).
    """
    args = (nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.h_m, f_b_mps2, eps_rad, dv_mps, dp,
            eps_dot_radps, dv_dot_mps2)
    if solve == "linear":
        return _gen.bias_solve_linear(*args)
    if solve == "nonlinear" and c_trig:
        (sin_rpy, cos_rpy), (sin_lat, cos_lat) = sincos(nav.rpy_rad), sincos(nav.lat_rad)
        return _gen.bias_solve_nonlinear_trig(sin_rpy, cos_rpy, sin_lat, cos_lat, nav.v_ned_mps, nav.h_m, *args[4:])
    if solve == "nonlinear":
        return generated_kernels.bias_solve_nonlinear(*args)
    if solve == "rootfinder":
        return rootfinder_solve(*args, plugin=rootfinder_plugin)
    raise ValueError(f"solve must be one of {SOLVES}, got {solve!r}")


#: the rootfinder's parameter vector: the solve's arguments, flattened in this order.
_ARG_SIZES = (3, 3, 1, 1, 3, 3, 3, 3, 3, 3)


@functools.lru_cache(maxsize=4)
def _rootfinder(plugin: str):
    """CasADi rootfinder b(p) of the nonlinear residual r(b; p) = 0, built once."""
    import casadi as ca

    from ..generated import bias_solve_casadi as gc

    b = ca.SX.sym("b", 6)            # (b_gyro rad/s, b_acc m/s^2)
    p = ca.SX.sym("p", sum(_ARG_SIZES))
    parts, k = [], 0
    for n in _ARG_SIZES:
        parts.append(p[k] if n == 1 else p[k:k + n])
        k += n
    r = gc.bias_residual_nonlinear(*parts, b[:3], b[3:])
    g = ca.Function("bias_residual", [b, p], [r])
    # the residual is affine in b: Newton converges in one step; abstol 1e-20 (far
    # below the residual's rounding, ~1e-16 |r(0)|) makes it always take that step and
    # stop on the next check instead of trusting a tiny |r(0)|.
    opts = {"abstol": 1e-20, "max_iter": 20, "error_on_fail": False} if plugin == "newton" else {
        "abstol": 1e-20, "error_on_fail": False}
    return ca.rootfinder("bias_rootfinder", plugin, g, opts)


@functools.lru_cache(maxsize=16)
def _mapped_rootfinder(plugin: str, n: int):
    return _rootfinder(plugin).map(n, "serial")


def rootfinder_solve(*args, plugin: str = "newton"):
    """The per-epoch bias solve by CasADi's rootfinder on the nonlinear residual (same
    arguments and returns as the generated bias_solve_nonlinear; arrays (N, 3), (N,))."""
    n = len(np.asarray(args[0]))
    cols = []
    for a, size in zip(args, _ARG_SIZES):
        a = np.asarray(a, dtype=float)
        cols.append(a.reshape(n, size))
    p = np.hstack(cols).T                       # (26, N)
    sol = np.asarray(_mapped_rootfinder(plugin, n)(np.zeros((6, n)), p)).T  # (N, 6)
    return sol[:, 3:], sol[:, :3]


def jacobian_min_singular_value(nav: NavSolution, f_b_mps2, eps_rad, dv_mps, dp, eps_dot_radps,
                                dv_dot_mps2) -> np.ndarray:
    """Smallest singular value (N,) of the per-epoch solve's 6x6 Jacobian d r / d b.

    The nonlinear residual is affine in the biases, so its Jacobian is exactly the
    difference of the residual at unit guesses and at zero (up to rounding). It is block
    diagonal: the rotation-rate rows depend on the gyro biases only and the velocity-rate
    rows on the accelerometer biases only (derive/bias_solve.py; the generated residual's
    rows do not read the other block's guess, so a guess with a unit in both blocks gives
    both blocks' columns to the bit, tests/test_differential.py). So four evaluations (zero
    and three double units) give it, and its smallest singular value is the smaller of the
    two 3x3 blocks' (aligner.diagnostics.fisher.smallest_singular_values_3x3, a closed form:
    within a few ulps of the 6x6 SVD's for these orthogonal blocks).
    """
    args = (nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.h_m, f_b_mps2, eps_rad, dv_mps, dp,
            eps_dot_radps, dv_dot_mps2)
    n = len(nav.t_s)
    # the residual at zero and at three guesses with a unit on axis i of both blocks, in one
    # call (elementwise: the same numbers as four calls), along a leading axis
    e = np.zeros((4, n, 3))
    for i in range(3):
        e[i + 1, :, i] = 1.0
    r = _gen.bias_residual_nonlinear(*args, e, e)
    cols = np.moveaxis(r[1:] - r[0], 0, -1)               # (N, 6, 3): row j, axis i
    blocks = np.concatenate([cols[:, :3], cols[:, 3:]])    # (2N, 3, 3): gyro, then acc
    s_min = smallest_singular_values_3x3(blocks)
    return np.minimum(s_min[:n], s_min[n:])


def linear_recursion(a: np.ndarray, u: np.ndarray, y_init) -> np.ndarray:
    """y_k = a_k y_{k-1} + u_k for k = 0..N-1 from y_{-1} = y_init, vectorised.

    a (N,) in (0, 1]; u (N, m); y_init (m,). Closed form y_k = A_k (y_init + sum_{j<=k}
    u_j / A_j), A_k = prod_{j<=k} a_j, evaluated in chunks over which A falls by at most
    e^-40 (so 1/A_j cannot overflow and the sums lose no digits that matter).
    """
    a = np.asarray(a, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.empty_like(u)
    log_a = np.log(a)
    start, n = 0, len(a)
    prev = np.asarray(y_init, dtype=float)
    cum = np.cumsum(log_a)
    while start < n:
        base = cum[start - 1] if start > 0 else 0.0
        stop = int(np.searchsorted(-(cum - base), 40.0, side="right"))
        stop = min(max(stop, start + 1), n)
        log_big_a = cum[start:stop] - base          # log A_k relative to the chunk start
        big_a = np.exp(log_big_a)[:, None]
        s = np.cumsum(u[start:stop] * np.exp(-log_big_a)[:, None], axis=0)
        y[start:stop] = big_a * (prev + s)
        prev = y[stop - 1]
        start = stop
    return y


def step_lengths(t_s: np.ndarray) -> np.ndarray:
    """dt_k = t_k - t_{k-1} (N,), s, with dt_0 taken as the first step."""
    t = np.asarray(t_s, dtype=float)
    return np.diff(t, prepend=t[0] - (t[1] - t[0]) if len(t) > 1 else t[0] - 1.0)


#: per-epoch estimates within this many epochs of a bridged sample get weight 0 in the
#: mean: the batch INS's cubic sample model spans 4 samples (sample i enters steps i-2 ..
#: i+1), the central difference at epoch j takes the steps j-1 and j, and the specific
#: force at the epoch (aligner.core.samples.at_epochs on a non-uniform grid) 5 nodes: every
#: estimate from j = i-2 to i+2 sees the bridged sample
BRIDGED_EXCLUDE_EPOCHS = 2


def bridged_weights(bridged, n: int) -> np.ndarray:
    """(n,) weights of the per-epoch estimates in the mean: 0 within
    BRIDGED_EXCLUDE_EPOCHS of a bridged sample (bridged (n,) booleans or None), else 1."""
    w = np.ones(n)
    if bridged is None or not np.any(bridged):
        return w
    for i in np.flatnonzero(bridged):
        w[max(i - BRIDGED_EXCLUDE_EPOCHS, 0):i + BRIDGED_EXCLUDE_EPOCHS + 1] = 0.0
    return w


def bridged_note(bridged, filter_name: str) -> str:
    """The result's note on the bridged samples (bridged (n,) booleans, some set): which
    per-epoch estimates the mean leaves out (bridged_weights), or that the low-pass filter
    takes them as they are; the same for both backends."""
    n_bridged = int(np.count_nonzero(bridged))
    if filter_name != "mean":
        return (f"{n_bridged} bridged sample(s): the low-pass filter takes the per-epoch estimates around them as "
                "they are")
    left_out = int(np.count_nonzero(bridged_weights(bridged, len(bridged)) == 0))
    return (f"{n_bridged} bridged sample(s): the {left_out} per-epoch estimates within {BRIDGED_EXCLUDE_EPOCHS} "
            "epochs of them are left out of the mean")


def flags_on(flags, t_from, t_to):
    """Per-sample flags (e.g. ImuData.bridged) of epochs t_from carried to the epochs
    t_to, a subset of them (aligner.records.epochs.common_epochs trims the slave's ends and
    drops its flags); None stays None."""
    if flags is None:
        return None
    idx = np.clip(np.searchsorted(np.asarray(t_from, dtype=float), np.asarray(t_to, dtype=float)), 0,
                  len(t_from) - 1)
    return np.asarray(flags, dtype=bool)[idx]


def lowpass_coefficients(t_s: np.ndarray, settings: DifferentialSettings):
    """(a (N,), tau_s (N,)): per-epoch decay a_k = exp(-dt_k / tau_k) of the low-pass filter
    (filter "lowpass") and its scheduled time constant tau_k = max(tau, growth (t_k - t_0)),
    s. dt_0 is taken as the first step."""
    t = np.asarray(t_s, dtype=float)
    tau = np.maximum(settings.lowpass_tau_s, settings.lowpass_growth * (t - t[0]))
    return np.exp(-step_lengths(t) / tau), tau


def expanding_mean(x: np.ndarray, dt_s: np.ndarray, skip: int, sum_prev, window_prev: float):
    """The time-weighted expanding mean (filter "mean") over one slave INS run.

    x (n, m) per-epoch estimates; dt_s (n,) their steps, s; skip: leading epochs left out
    (weight 0); sum_prev (m,), window_prev s: sum_j dt_j x_j and sum_j dt_j of the runs
    before. Returns (y (n, m), window_s (n,), sum (m,), window s): the mean at each epoch
    (the per-epoch estimate itself while the window is still empty) and its window.
    """
    w = np.asarray(dt_s, dtype=float).copy()
    w[:skip] = 0.0
    cum = np.asarray(sum_prev, dtype=float) + np.cumsum(w[:, None] * x, axis=0)
    win = window_prev + np.cumsum(w)
    y = np.where(win[:, None] > 0, cum / np.where(win > 0, win, 1.0)[:, None], x)
    return y, win, cum[-1], float(win[-1])


def minimum_duration_s(settings: DifferentialSettings, step_s: float) -> tuple[float, str]:
    """(the shortest record the averaging needs, s; why): 4 time constants for the
    low-pass filter (settled to 2 %), 10 steps for the mean."""
    if settings.filter == "mean":
        return 10 * step_s, "differential estimator (10 epochs to differentiate and average)"
    return (4 * settings.lowpass_tau_s,
            f"differential estimator's low-pass filter (tau = {settings.lowpass_tau_s:g} s, settled to 2 % after 4 tau)")


def noise_density(t_s: np.ndarray, x: np.ndarray, cluster_s: float = NOISE_CLUSTER_S) -> np.ndarray:
    """White-noise density (m,) of the columns of x (N, m) sampled at t_s, units of x times
    sqrt(s): from the Allan variance at cluster time cluster_s (N^2 = AVAR tau), which a
    constant or a slow drift does not bias. NaN if the record holds fewer than 3 clusters."""
    t = np.asarray(t_s, dtype=float)
    h = median_step_s(t)
    m = max(int(round(cluster_s / h)), 1)
    if not is_uniform(t):
        return _noise_density_t(t, x, m * h)
    nb = len(t) // m
    if nb < 3:
        return np.full(x.shape[1], np.nan)
    means = cluster_means(x, nb, m)
    avar = 0.5 * column_means(np.diff(means, axis=0) ** 2)
    return np.sqrt(avar * m * h)


def estimates_density(t_s: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """The white-noise density (6,) of the per-epoch estimates raw (N, 6) behind sigma:
    noise_density at NOISE_CLUSTER_S, corrected for the estimates' epoch-to-epoch
    correlation (aligner.diagnostics.consistency.allan_correction: the derivative stencils share
    samples, lag-1 correlation ~0.6; uncorrected the density is ~6 % low in variance and
    a 60-s sigma ~3 % small). The online API makes the same correction from running sums
    (aligner.online)."""
    return noise_density(t_s, raw) * np.sqrt(allan_correction(t_s, raw, NOISE_CLUSTER_S))


def _noise_density_t(t: np.ndarray, x: np.ndarray, tau_s: float, weights=None) -> np.ndarray:
    """noise_density on a non-uniform grid: clusters of duration tau_s from t_0 by time,
    each epoch weighted by its step (step_lengths), the cluster mean over its real
    duration; N^2 = AVAR tau with tau the clusters' mean duration."""
    dt = step_lengths(t) if weights is None else np.asarray(weights, dtype=float)
    nb = int((t[-1] - t[0]) // tau_s)
    if nb < 3:
        return np.full(x.shape[1], np.nan)
    idx = np.floor((t - t[0]) / tau_s).astype(int)
    inside = idx < nb
    idx, w, xs = idx[inside], dt[inside], x[inside]
    dur = np.bincount(idx, weights=w, minlength=nb)
    if np.any(dur <= 0):
        return np.full(x.shape[1], np.nan)
    means: np.ndarray = np.stack([np.bincount(idx, weights=w * xs[:, j], minlength=nb) for j in range(x.shape[1])], axis=1)
    means /= dur[:, None]
    avar = 0.5 * np.mean(np.diff(means, axis=0) ** 2, axis=0)
    return np.sqrt(avar * float(dur.mean()))


# ---------------------------------------------------------------------------- estimator

def run(master: MasterData, slave: ImuData, settings: DifferentialSettings | None = None,
        imu_samples: str | None = None, singular_values: bool = True) -> DifferentialOutput:
    """The differential estimator on a master and a slave record (docs/methods/differential.md).

    master: MasterData (navigation solution; its epochs may differ from the slave's,
    it is then resampled to them). slave: ImuData (body axes; f m/s^2, w rad/s).
    imu_samples: overrides slave.samples ("instant" | "mean-prev" | "mean-next").
    singular_values: False leaves min_singular_value NaN (the per-epoch Jacobian's
    smallest singular value, a numerical Jacobian at every JACOBIAN_STRIDE-th epoch), for a
    caller that uses the estimates only (the Kalman filter's noise pass).
    Raises InputError (naming the file) when the records do not overlap or are shorter
    than 4 filter time constants.
    """
    s = settings or DifferentialSettings()
    if imu_samples is not None and imu_samples != slave.samples:
        slave = dataclasses.replace(slave, samples=imu_samples)
    bridged_full, t_full = slave.bridged, np.asarray(slave.t_s, dtype=float)
    master, slave = common_epochs(master, slave)
    require_duration(slave, *minimum_duration_s(s, median_step_s(slave.t_s)))
    t = np.asarray(slave.t_s, dtype=float)
    n = len(t)
    nav = master.nav
    dt_all = step_lengths(t)
    # the per-epoch estimates a bridged sample enters are left out of the mean (weight 0)
    weight = bridged_weights(flags_on(bridged_full, t_full, t), n)
    if s.filter == "lowpass":
        a_lp, tau = lowpass_coefficients(t, s)
    else:
        tau = np.empty(n)
        mean_sum, mean_window = np.zeros(6), 0.0

    # feedback segments: [starts[j], starts[j+1]) each; the INS restarts at each start
    if s.feedback_interval_s is None:
        starts = [0]
    else:
        step = float(np.median(np.diff(t)))
        if s.feedback_interval_s < 3 * step:
            raise ValueError(f"feedback_interval_s = {s.feedback_interval_s:g} s is shorter than 3 IMU steps "
                             f"({3 * step:g} s): each segment must be long enough to differentiate")
        starts = feedback_starts(t, s.feedback_interval_s)
    bounds = list(zip(starts, starts[1:] + [n]))

    out = {k: np.empty((n, 3)) for k in ("eps", "eps_dot", "dv", "dv_dot", "dp", "raw_a", "raw_g", "f_at")}
    y = np.empty((n, 6))
    min_sv = np.empty(n)
    y_prev = None
    correction = np.zeros(6)   # (acc, gyro) subtracted from the slave IMU
    for k0, k1 in bounds:
        seg = slice(k0, k1)
        f_c = slave.f_b_mps2[seg] - correction[:3]
        w_c = slave.w_ib_b_radps[seg] - correction[3:]
        ts = t[seg]
        slave_dcm = None
        if k1 - k0 >= 2:
            if s.ins == "streaming":
                sol, quats = integrate_streaming(ts, f_c, w_c, nav.at(k0), imu_samples=slave.samples,
                                                 gravity=s.gravity, return_quaternions=True)
                slave_dcm = dcm_from_quaternions(quats)   # eps from it, as the C runtime takes it
            else:
                sol = integrate(ts, f_c, w_c, nav.at(k0), imu_samples=slave.samples, gravity=s.gravity)
        else:
            sol = _sub_nav(nav, seg)
        mseg = _sub_nav(nav, seg)
        try:
            eps, dv, dp = errors(mseg, sol, s.misalignment_order, slave_dcm=slave_dcm)
        except MisalignmentLimitError as exc:
            # a runaway: aligner.estimators.breakdown names the remedy, whichever check saw it first
            raise InsRunawayError.misalignment(source_of(slave), exc, ts[0], ts[-1]) from None
        except ValueError as exc:
            raise ValueError(f"{source_of(slave)}: between t = {ts[0]:g} and {ts[-1]:g} s: {exc}") from None
        eps_dot = differentiate(ts, eps, s)
        dv_dot = differentiate(ts, dv, s)
        f_at = at_epochs(f_c, slave.samples, t_s=ts)
        b_a, b_g = solve_biases(mseg, f_at, eps, dv, dp, eps_dot, dv_dot, s.solve, s.rootfinder_plugin,
                                c_trig=s.ins == "streaming")
        raw = np.hstack([b_a, b_g]) + correction
        if s.filter == "mean":
            y[seg], tau[seg], mean_sum, mean_window = expanding_mean(raw, dt_all[seg] * weight[seg],
                                                                     MEAN_START_EPOCHS, mean_sum, mean_window)
        else:
            if y_prev is None:
                y_prev = raw[0] if s.lowpass_init == "first" else np.zeros(6)
            y[seg] = linear_recursion(a_lp[seg], (1 - a_lp[seg])[:, None] * raw, y_prev)
        y_prev = y[k1 - 1]
        if singular_values:
            pick = slice(None, None, JACOBIAN_STRIDE)
            min_sv[seg] = np.inf
            min_sv[k0:k1:JACOBIAN_STRIDE] = jacobian_min_singular_value(
                _sub_nav(mseg, pick), f_at[pick], eps[pick], dv[pick], dp[pick], eps_dot[pick], dv_dot[pick])
        else:
            min_sv[seg] = np.nan
        for key, val in (("eps", eps), ("eps_dot", eps_dot), ("dv", dv), ("dv_dot", dv_dot),
                         ("dp", dp), ("raw_a", raw[:, :3]), ("raw_g", raw[:, 3:]), ("f_at", f_at)):
            out[key][seg] = val
        if s.feedback_interval_s is not None:
            correction = y_prev.copy()

    raw = np.hstack([out["raw_a"], out["raw_g"]])
    dens = estimates_density(t, raw)
    sigma = filtered_sigma(t, tau, dens, y, s)
    return DifferentialOutput(
        t_s=t, eps_rad=out["eps"], eps_dot_radps=out["eps_dot"], dv_mps=out["dv"],
        dv_dot_mps2=out["dv_dot"], dp=out["dp"], raw_acc_mps2=out["raw_a"], raw_gyro_radps=out["raw_g"],
        acc_mps2=y[:, :3], gyro_radps=y[:, 3:], sigma_acc_mps2=sigma[:, :3],
        sigma_gyro_radps=sigma[:, 3:], noise_density_acc_mps2_rts=dens[:3],
        noise_density_gyro_radps_rts=dens[3:], tau_s=tau, min_singular_value=min_sv,
        segment_starts=list(starts), settings=s, master=master,
        slave_f_b_mps2=np.asarray(slave.f_b_mps2), slave_w_ib_b_radps=np.asarray(slave.w_ib_b_radps),
    )


def feedback_starts(t_s: np.ndarray, interval_s: float) -> list[int]:
    """The epochs where the slave INS restarts with feedback every interval_s: the first
    epoch at or after each edge t_0 + i * ((t_0 + interval_s) - t_0) up to the last epoch.
    Causal (the C runtime decides at each sample, c/aligner_runtime.c): a segment that
    the record's end leaves shorter than 3 epochs stays a segment of its own (its rates
    are the two-point difference, or zero for one epoch)."""
    t = np.asarray(t_s, dtype=float)
    step = (t[0] + interval_s) - t[0]
    count = int(math.floor((t[-1] - t[0]) / step)) + 2
    edges = t[0] + step * np.arange(count)
    edges = edges[edges <= t[-1]]
    return sorted(set(int(i) for i in np.searchsorted(t, edges)))


def _sub_nav(nav: NavSolution, seg: slice) -> NavSolution:
    return NavSolution(nav.t_s[seg], nav.rpy_rad[seg], nav.v_ned_mps[seg], nav.lat_rad[seg],
                       nav.lon_rad[seg], nav.h_m[seg])


def filtered_sigma(t, memory_s, dens, y, s: DifferentialSettings) -> np.ndarray:
    """One-sigma of the averaged estimates (N, 6) from the white-noise density `dens` (6,)
    of the per-epoch estimates (per-sample variance dens^2 / dt).

    memory_s (N,): the averaging's memory, s -- filter "mean": its window (0 while empty:
    sigma is then the per-sample dens / sqrt(dt)); sigma = dens / sqrt(window).
    filter "lowpass": the time constant tau_k; the input variance through the filter
    recursion, plus a zero-started filter's lag (the step response not yet reached,
    |y_k| P_k / (1 - P_k), P_k = prod_j exp(-dt_j / tau_j)) in quadrature.
    """
    dt = step_lengths(t)
    memory = np.asarray(memory_s, dtype=float)
    if s.filter == "mean":
        return dens[None, :] / np.sqrt(np.where(memory > 0, memory, dt))[:, None]
    a_lp = np.exp(-dt / memory)
    var_in = (dens ** 2)[None, :] / dt[:, None]
    v0 = var_in[0] if s.lowpass_init == "first" else np.zeros(6)
    var = linear_recursion(a_lp ** 2, ((1 - a_lp) ** 2)[:, None] * var_in, v0)
    if s.lowpass_init == "zero":
        # the step response reached so far is 1 - P_k: the part not reached is y P/(1-P)
        p = np.exp(np.cumsum(np.log(a_lp)))[:, None]
        lag = np.abs(y) * p / np.maximum(1 - p, 1e-300)
        var = var + lag ** 2
    return np.sqrt(var)


# ------------------------------------------------------------------------------- result

#: rate of the misalignment series written to the result JSON, Hz (the JSON stays small).
MISALIGNMENT_SERIES_HZ = 10.0

#: what the sigma means, written to the result JSON (extra["sigma_note"]).
SIGMA_NOTE = (
    "sigma: the noise of the per-epoch estimates (white-noise density measured per axis by "
    "the Allan variance at a 0.2 s cluster, corrected for the per-epoch estimates' correlation from one epoch to the next, extra.noise_density_*) propagated through the "
    "averaging (the expanding-window mean: density / sqrt(window); the low-pass filter: its "
    "recursion, plus its remaining step lag from a zero start, in quadrature). It ignores model errors (mounting misalignment, lever arm, time offset, "
    "bias instability), which this method does not estimate. extra.spread_last_1s_* is the "
    "standard deviation of the averaged estimates over the last second, for comparison "
    "(it understates the error: the averaged estimates are correlated over their memory).")
OBSERVABLE_NOTE = (
    "observable: the per-epoch solve's 6x6 Jacobian d(residual)/d(bias) is blockdiag(-C_hat, "
    "-C), orthogonal, so the six biases are determined at every epoch whatever the maneuver; "
    f"all axes are flagged False only if its smallest singular value (at every "
    f"{JACOBIAN_STRIDE}th epoch) falls below {SINGULAR_SV:g} or is not finite (a broken input), "
    "and an axis whose final estimate is "
    "not finite is flagged False. The method assumes no mounting misalignment, lever arm or "
    "time offset: with those present the estimates are biased, not flagged.")


def refuse_unknowns(settings: dict) -> None:
    """ValueError if settings ask for an unknown the differential method assumes zero
    (misalignment, lever arm, time offset); the flags are removed when false."""
    for flag in ("estimate_misalignment", "estimate_lever_arm", "estimate_time_offset"):
        if settings.pop(flag, False):
            raise ValueError(f"the differential method cannot {flag.replace('_', ' ')} (it assumes "
                             "none); use a method that estimates it (e.g. --method windowed)")


def misalignment_series(t_s, eps_rad, where: str) -> dict:
    """The misalignment series the result JSON keeps (extra): eps (rad, NED, slave minus
    master) of each feedback segment's INS run at most MISALIGNMENT_SERIES_HZ, with its
    note; `where` says where every epoch is (e.g. "the Python API's result.details")."""
    step = median_step_s(t_s)
    stride = max(1, int(math.ceil(1.0 / (MISALIGNMENT_SERIES_HZ * step) - 1e-9)))
    return {
        "misalignment_series_note": "eps, rad, NED, slave minus master (C_hat = exp([eps x]) C), "
                                    "of each feedback segment's INS run, at misalignment_t_s: every "
                                    f"{stride}th epoch (at most {MISALIGNMENT_SERIES_HZ:g} Hz; {where} "
                                    "has every epoch)",
        "misalignment_t_s": t_s[::stride],
        "misalignment_rad": eps_rad[::stride],
    }


def spread_last_1s(t_s, est) -> np.ndarray:
    """(6,) sample std of the estimates over the last second (NaN if fewer than 2)."""
    last = t_s >= t_s[-1] - 1.0
    return est[last].std(axis=0, ddof=1) if last.sum() > 1 else np.full(6, np.nan)


#: epochs left out at each end of a feedback segment by segments_density: their rates are
#: one-sided 3-point differences (differentiate), whose noise does not telescope in a
#: cluster mean as the central differences' does
SEGMENT_END_EPOCHS = 2


class PerEpochRun(Protocol):
    """What segments_density and raw_estimates read of a run: DifferentialOutput, or another
    differential pass's arrays with the same names (the Kalman filter's noise pass on the C
    runtime, aligner.estimators.kalman.noise.FirstPass)."""

    t_s: np.ndarray
    raw_acc_mps2: np.ndarray
    raw_gyro_radps: np.ndarray
    segment_starts: list


def segments_density(out: PerEpochRun) -> np.ndarray:
    """estimates_density (6,) of a run with feedback segments, from whole NOISE_CLUSTER_S
    clusters inside each segment less SEGMENT_END_EPOCHS at either end, the clusters of
    all segments put end to end (independent white noise: their differences are the
    Allan variance's). Over a whole run the segment ends add their one-sided differences'
    noise: with a restart every second the density is ~6 % high in variance (measured
    over 16 seeds: 1.057 +- 0.011 of the truth; this 0.996 +- 0.010). NaN as
    noise_density when fewer than 3 clusters remain."""
    raw = raw_estimates(out)
    t = np.asarray(out.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    m = max(int(round(NOISE_CLUSTER_S / h)), 1)
    edges = sorted(set(int(i) for i in out.segment_starts)) + [len(t)]
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        a, b = a + SEGMENT_END_EPOCHS, b - SEGMENT_END_EPOCHS
        nb = (b - a) // m if b > a else 0
        if nb:
            parts.append(raw[a:a + nb * m])
    if not parts:
        return np.full(6, np.nan)
    x = np.concatenate(parts)
    return estimates_density(h * np.arange(len(x)), x)


def raw_estimates(out: PerEpochRun) -> np.ndarray:
    """The per-epoch estimates (N, 6), acc then gyro."""
    return np.hstack([out.raw_acc_mps2, out.raw_gyro_radps])


def per_epoch_consistency(t_s, raw, density, restarts: bool = False) -> dict:
    """The consistency entry (aligner.diagnostics.consistency) of the differential method: the block
    means of the per-epoch estimates raw (N, 6) against white noise of the measured
    density (6,) -- the model behind sigma = density / sqrt(window). On a uniform grid
    without restarts (restarts: the slave INS was restarted within the record, by
    feedback or segments) the density is measured inside the blocks
    (aligner.diagnostics.consistency.block_means_within_statistic: independent of the block
    means, its scatter taken into the statistic, chi-square(54) / 54 on a clean record of
    any length; divided by the whole record's density, a 5-s record's mean was ~1.15).
    Otherwise it is `density`, estimates_density's: the Allan variance's, corrected for the
    estimates' epoch-to-epoch correlation, against an F band."""
    density = np.asarray(density, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if not restarts and len(t) > 1 and is_uniform(t):
        stat, dof = block_means_within_statistic(raw, median_step_s(t), NOISE_CLUSTER_S)
        if dof:
            return check(stat, dof, "block_means_chi2_per_dof", PER_EPOCH_WHAT, PER_EPOCH_REMEDY)
    stat, dof = block_means_statistic(t_s, raw, density)
    # the density is the record's own Allan variance: (clusters - 1) differences per axis
    clusters = int((t[-1] - t[0]) // NOISE_CLUSTER_S) if len(t) > 1 else 0
    dof_noise = 6 * max(clusters - 1, 1)
    return check(stat, dof, "block_means_chi2_per_dof", PER_EPOCH_WHAT, PER_EPOCH_REMEDY, dof_noise=dof_noise)


PER_EPOCH_WHAT = "white noise of the measured density around constant biases"
PER_EPOCH_REMEDY = ("the biases are not constant over the record, or a mounting misalignment, lever arm or time "
                    "offset the method does not estimate is present: use a method that estimates them "
                    "(--method windowed --estimate-misalignment) or a shorter record")


def estimate_differential(master: MasterData, slave: ImuData, **settings):
    """The differential estimator (Python backend) as an aligner.results.result.EstimateResult.

    master: MasterData; slave: ImuData (see :func:`run`). settings: the fields of
    :class:`DifferentialSettings`. Returns the final (last-epoch) filtered biases with
    their sigma, the series (aligner.core.columns.SERIES and SERIES_SIGMA), the misalignment
    series in extra; the full :class:`DifferentialOutput` is its `details` (not written
    to JSON). aligner.estimate(method="differential") also offers the C backend
    (aligner.estimators.backends).
    """
    from .segments import estimate

    refuse_unknowns(settings)
    backend = settings.pop("backend", "python")
    if backend != "python":
        raise ValueError(f"aligner.estimators.differential runs the Python backend; backend={backend!r} is chosen by "
                         "aligner.estimate(method='differential', backend=...)")
    s = DifferentialSettings.from_kwargs(**settings)
    return estimate(master, slave, s, estimate_segment, method="differential")


def segment_estimate(result):
    """The aligner.estimators.segments.SegmentEstimate of a differential result (either backend):
    x the final averaged estimate (6,: acc m/s^2, gyro rad/s), information diag(1 /
    sigma^2) of its final sigma (the averaged estimates of the six axes come from
    separate per-epoch solves whose noise is taken independent per axis: no cross
    terms), zero on the axes flagged unobservable; not sequential (each segment's
    average is its own; their information adds)."""
    x = np.r_[result.bias_acc_mps2, result.bias_gyro_radps]
    sig = np.r_[result.sigma_bias_acc_mps2, result.sigma_bias_gyro_radps]
    obs = np.r_[result.observable[C.OBSERVABLE_BIAS_ACC], result.observable[C.OBSERVABLE_BIAS_GYRO]].astype(bool)
    ok = obs & np.isfinite(x) & np.isfinite(sig) & (sig > 0)
    info = np.diag(np.where(ok, 1.0 / np.where(ok, sig, 1.0) ** 2, 0.0))
    return SegmentEstimate(("bias_acc", "bias_gyro"), np.where(ok, x, np.nan), info, ok, result)


def estimate_segment(master: MasterData, slave: ImuData, settings: DifferentialSettings, prior=None):
    """The Python differential estimator on one gap-free segment (aligner.estimators.segments): the
    slave INS starts from the master at the segment's first epoch; prior (the earlier
    segments' Combined estimate) is not used (every segment's average is its own and
    the combination weights them by information). Returns :func:`segment_estimate` of
    :func:`segment_result`, with :func:`with_automatic_feedback`'s retry."""
    return with_automatic_feedback(lambda s: segment_estimate(segment_result(master, slave, s)), slave, settings)


#: feedback_interval_s=None where the open-loop slave INS runs away: feedback every
#: max(AUTOMATIC_FEEDBACK_S, AUTOMATIC_FEEDBACK_STEPS median IMU steps) instead (a feedback
#: segment must hold at least three steps to be differentiated)
AUTOMATIC_FEEDBACK_S = 1.0
AUTOMATIC_FEEDBACK_STEPS = 4


def automatic_feedback_interval_s(t_s) -> float:
    """The feedback interval, s, the differential method takes where none is given and
    the open-loop slave INS runs away: AUTOMATIC_FEEDBACK_S, or AUTOMATIC_FEEDBACK_STEPS
    median steps of the slave's times t_s (s) where that is longer."""
    return max(AUTOMATIC_FEEDBACK_S, AUTOMATIC_FEEDBACK_STEPS * median_step_s(t_s))


def with_automatic_feedback(run_segment, slave: ImuData, s: DifferentialSettings):
    """run_segment(s) (a segment's SegmentEstimate under settings s), and where s has no
    feedback_interval_s and the open-loop slave INS runs away (a MEMS gyro bias turns it
    over in seconds, a free vertical channel diverges within the hour: InsRunawayError,
    StrapdownDivergedError), run_segment again with feedback every
    automatic_feedback_interval_s(slave.t_s), its result's extra["feedback_note"] saying
    so. A runaway with the user's own feedback is theirs: raised, with its remedy
    (aligner.estimators.breakdown)."""
    try:
        return run_segment(s)
    except (InsRunawayError, StrapdownDivergedError) as exc:
        if s.feedback_interval_s is not None:
            raise
        runaway = exc
    fed = dataclasses.replace(s, feedback_interval_s=automatic_feedback_interval_s(slave.t_s))
    part = run_segment(fed)
    part.result.extra["feedback_note"] = (
        f"feedback_interval_s was not given and the open-loop slave INS ran away ({runaway}); the segment from "
        f"t = {float(slave.t_s[0]):g} s was estimated with feedback every {fed.feedback_interval_s:g} s (the IMU "
        "corrected by the running estimate, the slave INS restarted from the master)")
    return part


def segment_result(master: MasterData, slave: ImuData, s: DifferentialSettings):
    """The Python estimator's EstimateResult on one segment (see :func:`estimate_differential`)."""
    out = run(master, slave, s)
    est = np.hstack([out.acc_mps2, out.gyro_radps])
    sig = np.hstack([out.sigma_acc_mps2, out.sigma_gyro_radps])
    singular = bool(np.isnan(out.min_singular_value).any()) or float(np.min(out.min_singular_value)) < SINGULAR_SV
    obs = np.isfinite(est[-1]) & np.isfinite(sig[-1]) & (not singular)
    spread = spread_last_1s(out.t_s, est)
    extra = {
        "sigma_note": SIGMA_NOTE,
        "observable_note": OBSERVABLE_NOTE,
        "noise_density_acc_mps2_rts": out.noise_density_acc_mps2_rts,
        "noise_density_gyro_radps_rts": out.noise_density_gyro_radps_rts,
        "spread_last_1s_acc_mps2": spread[:3],
        "spread_last_1s_gyro_radps": spread[3:],
        "min_jacobian_singular_value": float(np.min(out.min_singular_value)),
        ("averaging_window_s" if s.filter == "mean" else "lowpass_tau_final_s"): float(out.tau_s[-1]),
        "reinitialised_at_s": out.t_s[out.segment_starts],
        **misalignment_series(out.t_s, out.eps_rad, "the Python API's result.details"),
    }
    n_bridged = 0 if slave.bridged is None else int(np.count_nonzero(slave.bridged))
    if n_bridged:
        extra["bridged_note"] = bridged_note(slave.bridged, s.filter)
    consistency = per_epoch_consistency(out.t_s, raw_estimates(out), np.r_[out.noise_density_acc_mps2_rts,
                                                                           out.noise_density_gyro_radps_rts],
                                        restarts=len(set(int(i) for i in out.segment_starts)) > 1)
    return series_result(out.t_s, est, sig, obs, {**s.to_dict(), "imu_samples": slave.samples}, extra, out,
                         consistency)


def series_result(t_s, est, sig, observable, settings: dict, extra: dict, details, consistency: dict):
    """The differential method's EstimateResult (either backend) from its averaged series:
    t_s (N,), est and sig (N, 6: acc m/s^2 then gyro rad/s); the final epoch is the
    estimate, NaN (value and sigma) on the axes `observable` (6,) flags False;
    consistency: :func:`per_epoch_consistency` of its per-epoch estimates."""
    final, final_sig = est[-1], np.where(observable, sig[-1], np.nan)
    return build_result(
        "differential", bias_acc_mps2=final[:3], bias_gyro_radps=final[3:],
        sigma_bias_acc_mps2=final_sig[:3], sigma_bias_gyro_radps=final_sig[3:],
        observable={C.OBSERVABLE_BIAS_ACC: observable[:3], C.OBSERVABLE_BIAS_GYRO: observable[3:]},
        settings=settings, series=bias_series(t_s, est, sig), extra=extra, details=details,
        consistency=consistency)
