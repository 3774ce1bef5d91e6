"""The Kalman filter's run on a record: its constants and start, the measurement and feedback schedule, the passes over the record (numpy, or the C filter for backend="c"), and what it computed (KalmanOutput).

The 15 to 21-state error state (39 with the axis matrices and flexure: one model, optional
blocks; aligner.estimators.kalman.model), propagated per IMU step (or, with propagation
"update", once per measurement interval), updated by the velocity /
attitude / position measurements on a scaled state, in feedforward or feedback mode, with
relinearisation passes and the initial covariance from the transfer (docs/methods/kalman.md).
The loop over the one-second feedback segments hands them to one compiled call many at a
time where it makes them as the loop does (aligner.estimators.kalman.segment_runs: the
same bits), and makes every segment itself where that cannot be built.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import get_args

import numpy as np
from scipy.spatial.transform import Rotation

from ...core import settings as KS
from ...core.cbuild import address
from ...core.columns import INSTANT, MEAN_PREV
from ...core.data import ImuData, MasterData, NavSolution, NavState
from ...core.earth import radii_m
from ...core.ins import check_inputs, integrate
from ...core.samples import at_epochs, is_uniform
from ...core.settings import KalmanSettings
from ...generated import kalman as _gen
from ...generated import kalman_state as S
from ...generated.kalman_state import B_A, B_G, DP, DV, EPS, LEVER, M_A, M_G, MU, THETA, THETA_DOT
from ...io.csv_files import require_duration
from ...records.epochs import common_epochs
from ...records.gaps import BRIDGED_VARIANCE_FACTOR, bridged_step_variance
from ...runtime.streaming import euler_from_quat, quat_from_rotvec, quat_mul
from ...runtime.streaming import integrate as integrate_streaming
from ..backends import backend_function
from ..differential import flags_on
from ..segments import sym_to_matrix
from . import segment_runs
from .blocks import MasterInputs, UpdateMatrices
from .model import (
    discrete_model,
    extended,
    flexure_model,
    imu_inputs,
    interval_ends,
    interval_inputs,
    interval_means,
    measurement_jacobians,
    measurement_values,
    model_signal,
    state_index,
    third_order,
)
from .noise import NO_GRADE_NEEDS, fill_measurement_noise, grade_noise, measurement_sigmas
from .steps import COMPILED, NUMPY, UpdateRows, compiled_arithmetic, filter_steps


def _at_epochs(x, samples: str, t_s=None):
    """Point values at the epochs (aligner.core.samples.at_epochs, order 2) with the end sample
    held at each segment's open end, as the C filter (c/aligner_kf.c rate_at) takes it.

    On a non-uniform grid t_s (N,) the two cells either side of t_k are weighted by their
    real widths, (c_k+1 m_k + c_k m_k+1) / (c_k + c_k+1) (the value at t_k of the linear
    reconstruction; the plain mean is first order in the jitter there: with steps 10 ms
    +-1 ms, 0.5 ms times the rate's derivative), the order-2 rule on any grid, which the
    C filter applies to mean-prev samples alike. (aligner.core.samples.at_epochs(t_s=) is
    order 4; the filter keeps the C filter's order 2, identical on a uniform grid.)
    Mean-next samples use the real width of sample k's cell [t_k, t_k+1] here; the C
    filter, updating epoch k before that sample's end is known, keeps the plain mean."""
    x = np.asarray(x, dtype=float)
    if t_s is None or samples == INSTANT or len(x) < 3 or is_uniform(t_s):
        return at_epochs(x, samples, end="hold")
    t = np.asarray(t_s, dtype=float)
    h = np.diff(t)
    out = x.copy()
    if samples == MEAN_PREV:      # sample k covers [t_k-1, t_k]: width c_k, c_0 = the first step
        c = np.r_[h[0], h]
        out[:-1] = (c[1:, None] * x[:-1] + c[:-1, None] * x[1:]) / (c[:-1] + c[1:])[:, None]
    else:                           # mean-next: sample k covers [t_k, t_k+1], the last as long as the step before
        c = np.r_[h, h[-1]]
        out[1:] = (c[1:, None] * x[:-1] + c[:-1, None] * x[1:]) / (c[:-1] + c[1:])[:, None]
    return out


#: the allowed values of the settings (aligner.core.settings, written once there)
MODES = get_args(KS.KalmanMode)
#: where the filter runs: this module (numpy) or the C runtime (c/aligner_kf.c, aligner/runtime/c_kalman.py)
BACKENDS = get_args(KS.Backend)
#: the slave INS: aligner.core.ins.integrate (4th-order batch) or aligner.runtime.streaming.integrate
#: (the C runtime's causal one; the C backend always runs it)
INS_CHOICES = get_args(KS.Ins)
MEASUREMENTS = get_args(KS.KalmanMeasurement)
ATTITUDE_FORMS = get_args(KS.AttitudeForm)

#: passes=None relinearises (2 passes) when the prior gyro sigma times the interval
#: before the first feedback exceeds this, rad: the neglected second-order terms are then
#: ~ eps b ~ (1e-2 rad) b, which the consumer-grade runs show as NEES far above its band
LINEAR_LIMIT_RAD = 1e-2


#: passes=None, where automatic_passes asks for more than one: the passes go on until the
#: last one moves no constant state's estimate by more than this many of its final sigma
#: (an iterated EKF's stopping rule: what linearisation error is left then adds a few per
#: cent to the sigma in quadrature; settled), or until a pass moves the estimate by more
#: than PASS_GROWTH times the move before (the passes diverge: the result is then the pass
#: before that one, not settled), at most AUTOMATIC_MAX_PASSES (not settled). A 6-mrad
#: mounting misalignment on a paper-grade record under rotation (S3) needs more than two
#: (tests/test_kalman_relinearisation.py)
AUTOMATIC_PASS_CHANGE_SIGMA = 0.25
PASS_GROWTH = 2.0
AUTOMATIC_MAX_PASSES = 6
#: the constant states the stopping rule looks at (the biases, mu, the lever arm, the axis matrices)
PASS_CHANGE_STATES = np.r_[B_A.start:B_G.stop, MU.start:LEVER.stop, M_A.start:M_G.stop]


def pass_change_sigma(previous, final, sigma) -> float:
    """The largest move of a constant state's estimate from one pass to the next, in its
    final sigma: previous, final, sigma (N_STATE,) the two passes' final estimates (full
    layout, totals) and the later pass's sigma (NaN where not kept). NaN with no state kept."""
    idx = PASS_CHANGE_STATES[np.isfinite(np.asarray(sigma, dtype=float)[PASS_CHANGE_STATES])]
    if not idx.size:
        return math.nan
    prev, fin, sig = (np.asarray(a, dtype=float)[idx] for a in (previous, final, sigma))
    return float(np.max(np.abs(fin - prev) / np.maximum(sig, np.finfo(float).tiny)))


def automatic_passes(s, sigma_bias_gyro_radps, first_interval_s: float) -> int:
    """The passes passes=None picks (docs/methods/kalman.md, Relinearisation): 2 in feedforward
    mode, with the misalignment or an axis matrix estimated, or when the prior gyro sigma
    sigma_bias_gyro_radps (rad/s, (3,)) times first_interval_s (s: the record's start to
    its first feedback, or to its end) exceeds LINEAR_LIMIT_RAD; else 1. run() and the
    online filter (aligner.online, which refuses what would need 2) share it."""
    if s.mode == "feedforward" or s.estimate_misalignment or s.estimate_scale_factor or s.estimate_axis_misalignment:
        return 2
    return 2 if float(np.max(sigma_bias_gyro_radps)) * float(first_interval_s) > LINEAR_LIMIT_RAD else 1
#: at most this many IMU steps of F (39x39), G and Phi, Qd (n x n) are formed at once (~25 MB per 39x39 array)
BLOCK_STEPS = 2000
@dataclass
class KalmanOutput:
    """What the filter computed. t_s (M,) measurement epochs (t0 first, the prior);
    bias_acc_mps2, bias_gyro_radps (M, 3) estimates (total: fed-back part plus state);
    sigma_* (M, 3); misalignment_rad, sigma_misalignment_rad (M, 3) rad and lever_arm_m,
    sigma_lever_arm_m (M, 3) m, body axes, or None when not estimated;
    nis (M,) normalised innovation squared at each update (NaN at t0), its dimension
    nis_dof; innovations_white (M, nis_dof) the whitened innovations L^-1 (z - H x), S = L L^T
    (their squares sum to nis; NaN at t0); P_final (n, n) the final covariance (physical units) of the states kept,
    state_index (n,) their indices in the full state (aligner.generated.kalman_state: the
    N_BASE first always, then MU, LEVER when estimated); prior_sigma (n,); feedback_at_s: feedback epochs (last pass);
    passes: how many passes ran; pass_changes_sigma: each later pass's largest move of a
    constant state (pass_change_sigma), in order; pass_used: the pass the output is of (the
    last, or with diverging passes the one before it); passes_converged: with passes=None
    and relinearisation, whether they settled (pass_stop; None where the passes were given
    or one was enough); settings. All of pass pass_used."""

    t_s: np.ndarray
    bias_acc_mps2: np.ndarray
    bias_gyro_radps: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    misalignment_rad: np.ndarray | None
    sigma_misalignment_rad: np.ndarray | None
    lever_arm_m: np.ndarray | None
    sigma_lever_arm_m: np.ndarray | None
    nis: np.ndarray
    nis_dof: int
    P_final: np.ndarray
    prior_sigma: np.ndarray
    state_index: np.ndarray
    feedback_at_s: np.ndarray
    passes: int
    settings: KalmanSettings
    pass_changes_sigma: tuple = ()
    pass_used: int = 1
    passes_converged: bool | None = None
    #: (M, 6) SYM_ORDER entries of M_a, M_g (NaN sigma where not estimated), or None;
    #: flexure_rad (M, 3) the flexure angle's estimate, or None (derive/kalman.py)
    axis_matrix_acc: np.ndarray | None = None
    sigma_axis_matrix_acc: np.ndarray | None = None
    axis_matrix_gyro: np.ndarray | None = None
    sigma_axis_matrix_gyro: np.ndarray | None = None
    flexure_rad: np.ndarray | None = None
    sigma_flexure_rad: np.ndarray | None = None
    innovations_white: np.ndarray | None = None
    #: what made the filter's steps: the Python filter's loop "compiled" or "numpy"
    #: (aligner.estimators.kalman.steps: the two agree to rounding), or "c" (backend "c": the C filter)
    arithmetic: str | None = None


@dataclass(frozen=True)
class FilterConstants:
    """What the filter runs with besides the settings, from the IMU step and the start:
    stride (IMU epochs between updates), feedback_stride (epochs between feedbacks, a
    multiple of stride; 0 = feedforward), q_psd (aligner.generated.kalman_state noise
    layout: VRW^2, ARW^2, bias random walks^2), prior_full (N_STATE,) prior sigmas."""

    stride: int
    feedback_stride: int
    q_psd: np.ndarray
    prior_full: np.ndarray


def filter_constants(s: KalmanSettings, dt_s: float, lat0_rad: float, h0_m: float) -> FilterConstants:
    """The filter's constants for an IMU step dt_s (s; the record's median step) and a
    start at latitude lat0_rad, height h0_m (the prior of dp is the position sigma in
    radians there). Used by run() and by the online filter (aligner.online)."""
    rate = 1.0 / dt_s
    if s.measurement_rate_hz > rate * (1 + 1e-9):
        raise ValueError(f"measurement_rate_hz {s.measurement_rate_hz:g} exceeds the slave rate {rate:g} Hz")
    stride = max(1, int(round(rate / s.measurement_rate_hz)))
    fb = max(1, int(round(s.feedback_interval_s / (stride * dt_s)))) * stride if s.mode == "feedback" else 0
    if s.grade is None:
        missing = [k for k in NO_GRADE_NEEDS if getattr(s, k) is None]
        if missing:
            raise ValueError(f"the Kalman filter needs its noise and bias prior: give a grade, or {', '.join(missing)} "
                             "(aligner.estimate(method='kalman') measures them from the record when no grade is "
                             "given)")
        g = {}
    else:
        g = grade_noise(s.grade, rate)
    arw = g["arw_rad_rts"] if s.arw_rad_rts is None else KS.vec3(s.arw_rad_rts)
    vrw = g["vrw_mps_rts"] if s.vrw_mps_rts is None else KS.vec3(s.vrw_mps_rts)
    q_psd = np.zeros(S.N_NOISE)
    q_psd[S.N_ACC], q_psd[S.N_GYRO] = vrw**2, arw**2
    q_psd[S.U_ACC] = KS.vec3(s.rw_bias_acc_mps2_rts)**2
    q_psd[S.U_GYRO] = KS.vec3(s.rw_bias_gyro_radps_rts)**2
    fl = flexure_model(s)
    q_psd[S.U_FLEX] = fl["q_psd"]           # drives theta' only: no effect unless the flexure is kept
    sig_bg = g["bias_gyro_radps"] if s.sigma_bias_gyro_radps is None else KS.vec3(s.sigma_bias_gyro_radps)
    sig_ba = g["bias_acc_mps2"] if s.sigma_bias_acc_mps2 is None else KS.vec3(s.sigma_bias_acc_mps2)
    # initial errors of the transfer = the master's: its attitude, velocity, position sigma
    rn0, re0 = radii_m(lat0_rad)
    meas = measurement_sigmas(s)          # None (no record here): the fallback
    sp_m = meas["sigma_position_m"]
    prior_full = np.empty(S.N_STATE)
    prior_full[EPS], prior_full[DV] = meas["sigma_attitude_rad"], meas["sigma_velocity_mps"]
    prior_full[DP] = [sp_m / (rn0 + h0_m), sp_m / ((re0 + h0_m) * math.cos(lat0_rad)), sp_m]
    prior_full[B_A], prior_full[B_G] = sig_ba, sig_bg
    prior_full[MU], prior_full[LEVER] = KS.vec3(s.sigma_misalignment_rad), KS.vec3(s.sigma_lever_arm_m)
    sym = np.r_[np.full(3, s.sigma_scale_factor), np.full(3, s.sigma_axis_misalignment)]
    prior_full[M_A], prior_full[M_G] = sym, sym
    prior_full[THETA], prior_full[THETA_DOT] = fl["sigma_rad"], fl["sigma_rate_radps"]
    return FilterConstants(stride, fb, q_psd, prior_full)


@dataclass(frozen=True)
class KalmanStart:
    """A prior for the filter's unknown states from earlier segments: state_index (m,)
    indices in the full state (aligner.generated.kalman_state: B_A, B_G, then MU, LEVER
    when estimated), mean (m,) and covariance (m, m), physical units (m/s^2, rad/s,
    rad, m)."""

    state_index: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray

    @property
    def mean_full(self) -> np.ndarray:
        """The mean as a full state vector (N_STATE,), zero elsewhere."""
        out = np.zeros(S.N_STATE)
        out[self.state_index] = np.where(np.isfinite(self.mean), self.mean, 0.0)
        return out


#: epochs count as at or after a measurement edge within this fraction of the interval
#: (float rounding of t_0 + i interval against a recorded epoch)
SCHEDULE_TOLERANCE = 1e-6


def measurement_epochs(t_s, stride: int, dt_s: float) -> tuple[np.ndarray, float]:
    """(meas (N,) booleans: the update epochs, interval s: 0 for the uniform schedule).

    On a uniform grid (aligner.core.samples.is_uniform) every `stride`-th epoch, as before.
    Otherwise the schedule follows time: an update at the first epoch at or after each
    edge t_0 + i stride dt_s, i = 1, 2, ... (dt_s the median step), an epoch counting
    as at an edge within SCHEDULE_TOLERANCE of the interval; the C filter decides the
    same way, sample by sample (c/aligner_kf.c), from the same floor((t - t_0 + tol) /
    interval). stride 1: every epoch (the interval is still returned on a non-uniform
    grid: it tells the C filter the grid is not uniform, :func:`_at_epochs`)."""
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    meas = np.zeros(n, dtype=bool)
    if is_uniform(t):
        meas[stride::stride] = True
        return meas, 0.0
    interval = stride * dt_s
    if stride <= 1:
        meas[1:] = True
        return meas, float(interval)
    count = np.floor((t - t[0] + SCHEDULE_TOLERANCE * interval) / interval)
    meas[1:] = np.diff(count) > 0
    return meas, float(interval)


def feedback_epochs(meas: np.ndarray, stride: int, feedback_stride: int) -> np.ndarray:
    """The epochs of the feedbacks (before the record's last epoch): every
    feedback_stride / stride-th update epoch (every feedback_stride-th epoch on the
    uniform schedule); none in feedforward (feedback_stride 0)."""
    n = len(meas)
    if not feedback_stride:
        return np.array([], dtype=int)
    every = feedback_stride // stride
    upd = np.flatnonzero(meas)
    out = upd[every - 1::every]
    return out[out < n - 1]


def bridged_steps(bridged, samples: str) -> np.ndarray:
    """(N-1,) booleans: the steps [t_k, t_k+1] a bridged sample enters (the steps whose
    variance factor aligner.records.gaps.bridged_step_variance puts above 1: instant samples
    enter the two steps either side, mean-prev sample k the step k-1, mean-next sample k
    the step k). Empty without a flagged sample. The filter gives such a step the whole
    BRIDGED_VARIANCE_FACTOR (:func:`bridged_psd`), an instant step's too."""
    v = bridged_step_variance(bridged, samples)
    if v is None:
        return np.zeros(0, dtype=bool)
    return v > 1.0


def bridged_psd(q_psd) -> np.ndarray:
    """The process-noise densities of a step a bridged sample enters: the white noises
    (VRW, ARW) times aligner.records.gaps.BRIDGED_VARIANCE_FACTOR; the bias random walks unchanged."""
    q = np.array(q_psd, dtype=float)
    f = BRIDGED_VARIANCE_FACTOR
    q[S.N_ACC] *= f
    q[S.N_GYRO] *= f
    return q


def run(master: MasterData, slave: ImuData, settings: KalmanSettings | None = None,
        start_prior: KalmanStart | None = None, schedule: str = "time", step_s: float | None = None,
        compiled: bool = True) -> KalmanOutput:
    """The filter on a master record and a slave IMU record (docs/methods/kalman.md).

    master: MasterData (resampled to the slave's epochs if they differ, see
    aligner.records.epochs.common_epochs). slave: ImuData (body axes; f m/s^2, w rad/s); its
    steps may be non-uniform (every step is propagated with its own dt, the updates
    follow time: :func:`measurement_epochs`) and it may carry bridged flags (the steps a
    bridged sample enters get BRIDGED_VARIANCE_FACTOR times the white-noise process
    noise: :func:`bridged_steps`). start_prior: the bias (and misalignment, lever-arm) states'
    prior from earlier segments (:class:`KalmanStart`), else zero with the settings'
    prior sigmas. schedule: "time" (the default: by time on a non-uniform grid) or "index"
    (every stride-th epoch whatever the steps: the causal online filter's rule,
    aligner.online). step_s: the nominal IMU step, s, the filter's constants are made for
    (strides, the grade's noise densities), None = the record's median step (the online
    filter gives 1 / rate_hz, as its C twin does). compiled: the Python filter's steps
    (the series that makes Phi, Qd, the propagation and the updates) compiled where the
    library builds (aligner.estimators.kalman.steps; False: numpy's; KalmanOutput.arithmetic
    says which ran). Raises InputError when the
    records do not overlap or hold less than one measurement interval.
    """
    s = settings or KalmanSettings()
    bridged_full = slave.bridged
    t_full = np.asarray(slave.t_s, dtype=float)
    master, slave = common_epochs(master, slave)
    s = fill_measurement_noise(s, master, slave)       # R left None: measured from the record
    t = np.asarray(slave.t_s, dtype=float)
    n = len(t)
    nav = master.nav
    dt_med = float(np.median(np.diff(t))) if step_s is None else float(step_s)
    fc = filter_constants(s, dt_med, float(nav.lat_rad[0]), float(nav.h_m[0]))

    bridged = flags_on(bridged_full, t_full, t)
    stride, q_psd, prior_full, sig_bg = fc.stride, fc.q_psd, fc.prior_full, fc.prior_full[B_G]
    require_duration(slave, stride * dt_med * (1 - 1e-9), f"Kalman filter's measurement interval ({stride} samples)")
    keep = state_index(s)
    ns = len(keep)
    has_mu, has_r = bool(s.estimate_misalignment), bool(s.estimate_lever_arm)
    ext = extended(s)
    flex = flexure_model(s)
    signal = model_signal(master, slave) if ext else None
    has_ma = bool(np.any((keep >= M_A.start) & (keep < M_A.stop)))
    has_mg = bool(np.any((keep >= M_G.start) & (keep < M_G.stop)))
    prior = prior_full[keep]
    d = prior                      # scaling: x = d * x_s (reduced state)
    # entries no feedback removes: the misalignment (a pass keeps its linearisation point:
    # docs/methods/kalman.md, "The slave INS and the two modes"), the lever arm (nothing in
    # the slave removes it) and the flexure (the wing's state, not an error of the slave INS)
    stay_red = np.flatnonzero(((keep >= MU.start) & (keep < LEVER.stop)) | (keep >= THETA.start))
    lever_kept = bool(np.any((keep >= LEVER.start) & (keep < LEVER.stop)))
    flex_omega = np.broadcast_to(np.asarray(flex["omega_radps"], dtype=float), (3,))
    flex_zeta = np.broadcast_to(np.asarray(flex["zeta"], dtype=float), (3,))

    parts = s.measurement_list()
    # the slave INS's Euler angles enter the Euler-angle attitude measurement only (the
    # rotation-vector one and the feedback take its quaternions)
    euler_measured = "attitude" in parts and s.attitude_form != "rotvec"
    sigmas = measurement_sigmas(s)
    r_parts = {"velocity": sigmas["sigma_velocity_mps"], "attitude": sigmas["sigma_attitude_rad"],
               "position": sigmas["sigma_position_m"]}
    r_diag = np.concatenate([np.full(3, r_parts[k] ** 2) for k in parts])

    # epochs: measurements every `stride` samples (on a non-uniform grid: the first epoch
    # at or after each multiple of the interval); feedback every whole number of them
    if schedule not in ("time", "index"):
        raise ValueError(f"schedule must be 'time' or 'index', got {schedule!r}")
    if schedule == "time":
        meas, interval_s = measurement_epochs(t, stride, dt_med)
    else:
        meas, interval_s = np.zeros(n, dtype=bool), 0.0
        meas[stride::stride] = True
    fb = fc.feedback_stride
    fb_epochs = feedback_epochs(meas, stride, fb)
    bounds = sorted(set([0] + [int(k) for k in fb_epochs] + [n - 1]))
    q_scale = bridged_steps(bridged, slave.samples)

    first_interval_s = t[bounds[1]] - t[0]
    n_passes = s.passes
    if n_passes is None:
        if start_prior is not None:
            # the IMU starts corrected by the prior's mean: what is left before the first
            # feedback is the prior's spread, not the settings' (a segment after the first)
            g = np.asarray(start_prior.state_index)
            sd = np.sqrt(np.abs(np.diag(np.asarray(start_prior.covariance, dtype=float))))
            known = (g >= B_G.start) & (g < B_G.stop) & np.isfinite(sd)
            left = sig_bg.copy()
            left[g[known] - B_G.start] = np.minimum(left[g[known] - B_G.start], sd[known])
            sig_bg = left
        n_passes = automatic_passes(s, sig_bg, first_interval_s)
    # passes=None and relinearising: on until a pass moves the estimate by little (AUTOMATIC_PASS_CHANGE_SIGMA)
    until_converged = s.passes is None and n_passes > 1
    if until_converged:
        n_passes = AUTOMATIC_MAX_PASSES

    run_backend = backend_function("kalman", s.backend)     # None: the Python filter below
    if run_backend is not None:
        if start_prior is not None:
            raise ValueError("the C Kalman filter starts from its settings' prior only (backend='c' estimates each "
                             "segment on its own; aligner.estimators.kalman.method.estimate_segment combines them)")
        return KalmanOutput(**run_backend(master, slave, s, stride=stride, feedback_stride=fb, q_psd=q_psd,
                                          prior_full=prior_full, keep=keep, parts=parts, n_passes=n_passes,
                                          measurement_interval_s=interval_s, feedback_epochs=fb_epochs,
                                          flexure=flex, signal=signal, bridged=bridged,
                                          log=PassLog(until_converged)), arithmetic="c")
    streaming = s.ins == "streaming"
    per_update = s.propagation == "update"
    p0, m0 = _initial_covariance(prior_full, keep, nav, slave, has_r, start_prior)
    p0 = p0 / np.outer(d, d)
    # (gyro, acc, mu) the IMU is corrected by at the start: the prior's mean (zero by default)
    corr0 = (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(6), np.zeros(6)) if start_prior is None else (
        start_prior.mean_full[B_G].copy(), start_prior.mean_full[B_A].copy(),
        start_prior.mean_full[MU].copy(), start_prior.mean_full[M_A].copy(), start_prior.mean_full[M_G].copy())
    arith = compiled_arithmetic(compiled)       # None: numpy's model and series
    arithmetic = NUMPY
    # the generated model's Phi, Qd and the steps by them in one compiled call, its constant
    # arguments prepared once (None: numpy's model, the extended model's, or too many rows)
    model_steps = None if arith is None or ext else arith.prepared_model_steps(keep, flex_omega, flex_zeta, q_psd, d,
                                                                                r_diag)
    if not streaming:
        # the slave INS's checks once for the record: each segment's corrected samples are
        # then finite where the corrections are (_require_finite), and integrated unchecked
        check_inputs(t, slave.f_b_mps2, slave.w_ib_b_radps, slave.samples)
    # the updates (every epoch of meas but the first, which is none), each feedback segment's
    # first, their times (the rows' times, the same every pass) and the flags as the C takes them
    upd_all = np.flatnonzero(meas)
    seg_first = np.searchsorted(upd_all, bounds, side="right").tolist()
    rows_t = np.array([t[0]] + t[upd_all].tolist())
    meas_u8 = np.ascontiguousarray(meas, dtype=np.uint8)
    meas_at = address(meas_u8)
    bridged_any = bool(q_scale.any())
    # the feedback segments many at a time in one compiled call where it makes them as the
    # loop below does (None: the loop makes every one)
    runs = segment_runs.prepare(compiled=compiled, model_steps_ready=model_steps is not None, streaming=streaming,
                                samples=slave.samples, per_update=per_update, bridged_any=bridged_any, keep=keep,
                                parts=parts, attitude_form=s.attitude_form, gravity=s.gravity, t_s=t,
                                f_b_mps2=slave.f_b_mps2, w_ib_b_radps=slave.w_ib_b_radps, meas_u8=meas_u8,
                                upd=upd_all, nav=nav, bounds=bounds, seg_first=seg_first,
                                flex_omega_radps=flex_omega, flex_zeta=flex_zeta, q_psd=q_psd, d=d, r_diag=r_diag,
                                feedback=s.mode == "feedback")
    log = PassLog(until_converged)
    kept: tuple = ()                          # the last pass's outputs (the result of diverging passes)
    for pass_no in range(n_passes):
        corr_g, corr_a, corr_mu, corr_ma, corr_mg = (c.copy() for c in corr0)
        _require_finite(corr_g, corr_a, corr_mu, corr_ma, corr_mg)
        x = np.zeros(ns)
        relinearised = start_prior is None and pass_no > 0
        if start_prior is not None or relinearised:
            # the prior's mean stays the prior's (the carried estimate, else zero) whatever the
            # linearisation point (corr0, a relinearisation pass's the previous pass's estimate):
            # the states hold what is not yet in the correction (in a direction the record does
            # not determine, the previous pass's value must not count as prior information)
            mean = m0.copy() if start_prior is not None else np.zeros(S.N_STATE)
            mean[B_G] -= corr_g
            mean[B_A] -= corr_a
            mean[MU] -= corr_mu
            mean[M_A] -= corr_ma
            mean[M_G] -= corr_mg
            x = mean[keep] / d
        p = p0.copy()                  # the prior covariance, scaled
        start, q_start = nav.at(0), None      # q_start: the restart's attitude quaternion (w, x, y, z)
        est0 = np.zeros(S.N_STATE)
        if not relinearised:        # the first row is the prior's mean: the correction, or zero
            est0[B_G], est0[B_A], est0[MU] = corr_g, corr_a, corr_mu
            est0[M_A], est0[M_G] = corr_ma, corr_mg
        sig0 = np.full(S.N_STATE, np.nan)
        sig0[keep] = prior
        if start_prior is not None:
            # the first row is what the segment starts from: the earlier segments' estimate
            # and sigma of the unknowns they carried (the settings' prior where they did not
            # determine one), not the settings' prior
            carried = np.intersect1d(np.asarray(start_prior.state_index), keep)
            sig_start = np.full(S.N_STATE, np.nan)
            sig_start[keep] = np.sqrt(np.diag(p0)) * d
            sig0[carried] = sig_start[carried]
            est0[carried] = m0[carried]
        # the states, P's diagonals, NIS and whitened innovations after each update (the
        # pass's rows, written in place), and per block the corrections then (fed back, to be
        # added to the states: the totals) and its number of updates, made into rows after the pass
        rows = UpdateRows(len(upd_all), ns, len(r_diag))
        blk_corr, blk_counts = [], []
        feedback_at = []
        # the H of the updates: all at once where the lever arm is not kept, else per segment
        # (its columns need the corrected slave rate); u_run: the updates made so far
        pre = None if lever_kept else UpdateMatrices(parts, s.attitude_form, nav, np.flatnonzero(meas), keep, d)
        u_run = 0
        master_in = MasterInputs(nav)
        rot_mu: np.ndarray | None = None
        mu_of_rot = b""
        # the compiled segments (aligner.estimators.kalman.segment_runs) keep the corrections'
        # rotation at the identity, as there is no misalignment state: only where it starts so
        rot_identity = runs is not None and bool(np.array_equal(Rotation.from_rotvec(corr_mu).as_matrix(), np.eye(3)))
        i_seg = 0
        while i_seg < len(bounds) - 1:
            if rot_identity and q_start is not None:
                # the segments from here on by one compiled call as far as it makes them (the
                # loop's statements, the same bits); the next one, if any, is the loop's below
                assert runs is not None and pre is not None
                made, x, p, (corr_g, corr_a, corr_mu, corr_ma, corr_mg), q_start, start, seg_corr, fed = runs.run(
                    i_seg, x, p, (corr_g, corr_a, corr_mu, corr_ma, corr_mg), q_start, start, pre, master_in, rows)
                if made:
                    arithmetic = COMPILED
                    blk_corr.extend(seg_corr)
                    blk_counts.extend(seg_first[k + 1] - seg_first[k] for k in range(i_seg, i_seg + made))
                    feedback_at.extend(fed)
                    i_seg += made
                    u_run = seg_first[i_seg]
                    if i_seg == len(bounds) - 1:
                        break
            a, b = bounds[i_seg], bounds[i_seg + 1]
            seg = slice(a, b + 1)
            if rot_mu is None or corr_mu.tobytes() != mu_of_rot:
                # C_sb_hat^T, formed again only when the fed-back misalignment changed (to the bit)
                rot_mu, mu_of_rot = Rotation.from_rotvec(corr_mu).as_matrix(), corr_mu.tobytes()
            if ext:
                # f = C_sb_hat^T (I + M_a_hat)^-1 (f_s - b_a_hat), w likewise (docs/sensor-model.md)
                ia = np.linalg.inv(np.eye(3) + sym_to_matrix(corr_ma))
                ig = np.linalg.inv(np.eye(3) + sym_to_matrix(corr_mg))
                f_c = (slave.f_b_mps2[seg] - corr_a) @ (rot_mu @ ia).T
                w_c = (slave.w_ib_b_radps[seg] - corr_g) @ (rot_mu @ ig).T
            else:
                f_c = (slave.f_b_mps2[seg] - corr_a) @ rot_mu.T
                w_c = (slave.w_ib_b_radps[seg] - corr_g) @ rot_mu.T
            # the corrected rate at the epochs enters the lever-arm columns of H only (pre None)
            w_pt = _at_epochs(w_c, slave.samples, t[seg]) if pre is None else None
            if streaming:
                sol, q_sol = integrate_streaming(t[seg], f_c, w_c, start, imu_samples=slave.samples, gravity=s.gravity,
                                                 q0_wxyz=q_start, return_quaternions=True)
            else:
                sol, q_sol = integrate(t[seg], f_c, w_c, start, imu_samples=slave.samples, q0_wxyz=q_start, gravity=s.gravity,
                                       return_quaternions=True, euler=euler_measured, checked=True)
            # the measurements of the feedback segment (its updates: epochs a+1..b), all formed before its updates
            upd_k = upd_all[seg_first[i_seg]:seg_first[i_seg + 1]]
            if pre is None:
                assert w_pt is not None
                h_all = measurement_jacobians(parts, s.attitude_form, nav, upd_k, w_pt[upd_k - a])
                h_all, q_master = h_all[:, :, keep] * d[None, None, :], None
            else:
                h_all, q_master = pre.rows(u_run, u_run + len(upd_k))
            u_seg = u_run
            u_run += len(upd_k)
            z_all = np.ascontiguousarray(measurement_values(parts, s.attitude_form, nav, upd_k, sol, q_sol, upd_k - a,
                                                            q_master), dtype=float)
            h_all = np.ascontiguousarray(h_all, dtype=float)
            h_at, z_at = address(h_all), address(z_all)
            upd = 0
            blocks = ((0, b - a),) if not per_update and b - a <= BLOCK_STEPS else _blocks(meas[a + 1:b + 1], per_update)
            for c0, c1 in blocks:
                steps = q_scale[a + c0:a + c1]
                bridged_blk = bridged_any and bool(steps.any())
                upd_blk = meas[a + c0 + 1:a + c1 + 1]                          # an update after step j
                n_blk = len(upd_k) if len(blocks) == 1 else int(np.count_nonzero(upd_blk))
                # propagation "update": one step per measurement interval (model.interval_inputs),
                # an update after each interval that ends at one
                ends = interval_ends(upd_blk) if per_update else None
                if model_steps is not None and not bridged_blk and ends is None:
                    # the generated model's Phi, Qd, scaled, and the steps by them in one compiled
                    # call on the inputs where they lie, the rows written in place
                    # (aligner.estimators.kalman.steps.ModelSteps.into: the bits of the path below;
                    # None where an S is not positive definite: the path below then)
                    moved = model_steps.into(c1 - c0, master_in.addresses(a + c0, a + c1),
                                             *imu_inputs(f_c[c0:c1 + 1], w_c[c0:c1 + 1], slave.samples), x, p,
                                             meas_at + a + c0 + 1, n_blk, h_at + upd * h_all.strides[0],
                                             z_at + upd * z_all.strides[0], rows, u_seg + upd)
                    if moved is not None:
                        arithmetic, (x, p) = COMPILED, moved
                        upd += n_blk
                        blk_corr.append(np.concatenate([corr_g, corr_a, corr_mu, corr_ma, corr_mg]))
                        blk_counts.append(n_blk)
                        continue
                h_blk, z_blk = h_all[upd:upd + n_blk], z_all[upd:upd + n_blk]
                upd_prop = upd_blk if ends is None else upd_blk[ends - 1]
                done = None
                if model_steps is not None and not bridged_blk and ends is not None:
                    # the generated model's Phi, Qd of the intervals, scaled, and the steps by
                    # them in one compiled call (aligner.estimators.kalman.steps.compiled_model_steps:
                    # the bits of the path below; None where an S is not positive definite:
                    # the path below then)
                    inputs = interval_inputs(_sub_nav(nav, a + c0, a + c1), f_c[c0:c1 + 1], w_c[c0:c1 + 1],
                                             slave.samples, ends)
                    done = model_steps(inputs, x, p, upd_prop, h_blk, z_blk, third=third_order(ends))
                if done is not None:
                    arithmetic, (x, p, bx, bp, bnis, bwhite) = COMPILED, done
                else:
                    sub = _sub_nav(nav, a + c0, a + c1)
                    sig_blk = None if signal is None else tuple(x[seg][c0:c1 + 1] for x in signal)
                    corr = (rot_mu @ ia, rot_mu @ ig) if ext else None
                    phi, qd = discrete_model(sub, f_c[c0:c1 + 1], w_c[c0:c1 + 1], slave.samples, q_psd, keep, flex,
                                             sig_blk, corr, arith, ends)
                    if steps.any():
                        # a bridged sample's step: its white noise BRIDGED_VARIANCE_FACTOR times as large
                        # (Qd is linear in the densities; the block is formed again with them scaled)
                        qd_b = discrete_model(sub, f_c[c0:c1 + 1], w_c[c0:c1 + 1], slave.samples,
                                              bridged_psd(q_psd), keep, flex, sig_blk, corr, arith, ends)[1]
                        if ends is None:
                            j_b = np.flatnonzero(steps)
                            qd[j_b] = qd_b[j_b]
                        else:
                            # an interval's white-noise scale is its steps' dt-weighted mean (as the
                            # C filter's): Qd between the two, linear in the scale
                            share = interval_means(steps.astype(float), np.diff(sub.t_s), ends)
                            whole, part = share == 1.0, (share > 0.0) & (share < 1.0)
                            qd[whole] = qd_b[whole]
                            qd[part] += share[part, None, None] * (qd_b[part] - qd[part])
                    phi *= (1.0 / d)[:, None]                     # D^-1 Phi D (in place: the same bits)
                    phi *= d[None, :]
                    qd /= np.outer(d, d)                          # D^-1 Qd D^-1
                    # the steps of the block one at a time, compiled or in numpy (aligner.estimators.kalman.steps)
                    arithmetic, (x, p, bx, bp, bnis, bwhite) = filter_steps(x, p, phi, qd, upd_prop, h_blk, z_blk,
                                                                            r_diag, compiled=compiled)
                rows.put(u_seg + upd, bx, bp, bnis, bwhite)
                upd += n_blk
                blk_corr.append(np.concatenate([corr_g, corr_a, corr_mu, corr_ma, corr_mg]))
                blk_counts.append(n_blk)
            if s.mode == "feedback" and b < n - 1:
                est = np.zeros(S.N_STATE)
                est[keep] = d * x
                est_f = est.tolist()
                # C <- exp(-[eps x]) C, in quaternions (no Euler angles: exact at pitch +-90 deg)
                # (as Python floats: the same arithmetic, without numpy's per-scalar cost)
                q_start = quat_mul(quat_from_rotvec(tuple(-e for e in est_f[EPS])), tuple(q_sol[-1].tolist()))
                dlat, dlon, dh = est_f[DP]
                start = NavState(rpy_rad=np.array(euler_from_quat(q_start)), v_ned_mps=sol.v_ned_mps[-1] - est[DV],
                                 lat_rad=float(sol.lat_rad[-1] - dlat), lon_rad=float(sol.lon_rad[-1] - dlon),
                                 h_m=float(sol.h_m[-1] - dh))
                # residual bias of the corrected IMU is C_sb_hat^T (b - b_hat): map it back
                if ext:
                    # ... with the axis matrices the states are the raw sensor's additive
                    # errors b - b_hat, M - M_hat (docs/methods/kalman.md): added
                    corr_g, corr_a = corr_g + est[B_G], corr_a + est[B_A]
                    corr_ma, corr_mg = corr_ma + est[M_A], corr_mg + est[M_G]
                else:
                    corr_g = corr_g + rot_mu.T @ est[B_G]
                    corr_a = corr_a + rot_mu.T @ est[B_A]
                _require_finite(corr_g, corr_a, corr_mu, corr_ma, corr_mg)
                # everything is fed back but the misalignment, the lever arm and the flexure
                # (stay_red): they stay states
                if stay_red.size:
                    x_stay = x[stay_red].copy()
                    x = np.zeros(ns)
                    x[stay_red] = x_stay
                else:
                    x = np.zeros(ns)
                feedback_at.append(t[b])
            i_seg += 1

        est, sig = _update_rows(rows.x, rows.p_diag, blk_corr, blk_counts, keep, d, est0, sig0)
        # relinearise: the next pass starts from this pass's final estimate (see docs/methods/kalman.md)
        final = est[-1]
        corr0 = (final[B_G], final[B_A], final[MU], final[M_A], final[M_G])
        action = log.after(final, sig[-1])
        if action == "back":                  # diverging passes: the result is the pass before this one
            est, sig, rows, p, feedback_at, arithmetic = kept
        if action != "go":
            break
        kept = (est, sig, rows, p, feedback_at, arithmetic)
    p_phys = p * np.outer(d, d)
    return KalmanOutput(
        t_s=rows_t, bias_acc_mps2=est[:, B_A], bias_gyro_radps=est[:, B_G],
        sigma_bias_acc_mps2=sig[:, B_A], sigma_bias_gyro_radps=sig[:, B_G],
        misalignment_rad=est[:, MU] if has_mu else None,
        sigma_misalignment_rad=sig[:, MU] if has_mu else None,
        lever_arm_m=est[:, LEVER] if has_r else None,
        sigma_lever_arm_m=sig[:, LEVER] if has_r else None,
        axis_matrix_acc=est[:, M_A] if has_ma else None, sigma_axis_matrix_acc=sig[:, M_A] if has_ma else None,
        axis_matrix_gyro=est[:, M_G] if has_mg else None, sigma_axis_matrix_gyro=sig[:, M_G] if has_mg else None,
        flexure_rad=est[:, THETA] if (s.flexure == "gauss-markov") else None,
        sigma_flexure_rad=sig[:, THETA] if (s.flexure == "gauss-markov") else None,
        nis=np.concatenate([[np.nan], rows.nis]), nis_dof=len(r_diag), P_final=p_phys, prior_sigma=prior,
        innovations_white=np.vstack([np.full(len(r_diag), np.nan), rows.white]),
        state_index=keep, feedback_at_s=np.array(feedback_at), settings=s, arithmetic=arithmetic, **log.fields())


def pass_stop(changes) -> bool | None:
    """The automatic passes' stopping rule on the moves so far (pass_change_sigma of
    passes 2, 3, ...): True, stop, settled (the last move at most AUTOMATIC_PASS_CHANGE_SIGMA);
    False, stop, diverging (the last move more than PASS_GROWTH times the one before: the
    result is the pass before the last); None, go on (AUTOMATIC_MAX_PASSES ends it, not
    settled)."""
    if changes[-1] <= AUTOMATIC_PASS_CHANGE_SIGMA:
        return True
    if len(changes) > 1 and changes[-1] > PASS_GROWTH * changes[-2]:
        return False
    return None


@dataclass
class PassLog:
    """The record of a run's passes and its stopping rule, which both filters' pass loops
    keep (this one's and aligner.runtime.c_kalman.run_c's). until_converged: passes=None
    relinearising (pass_stop ends the passes), else the given number runs. After each pass
    :meth:`after` with its final estimate and sigma (N_STATE,) says what to do; ran, used,
    changes and converged are KalmanOutput's passes, pass_used, pass_changes_sigma and
    passes_converged (:meth:`fields`)."""

    until_converged: bool
    ran: int = 0
    used: int = 0
    changes: list = field(default_factory=list)
    converged: bool | None = None
    previous: np.ndarray | None = None

    def after(self, final, sigma) -> str:
        """"go" (another pass), "stop" (this pass is the result), or "back" (the passes
        diverge: the pass before this one is the result)."""
        self.ran += 1
        self.used = self.ran
        verdict = None
        if self.previous is not None:
            self.changes.append(pass_change_sigma(self.previous, final, sigma))
            if self.until_converged:
                verdict = pass_stop(self.changes)
                self.converged = bool(verdict)
        self.previous = final
        if verdict is False:
            self.used -= 1
            return "back"
        return "stop" if verdict else "go"

    def fields(self) -> dict:
        """KalmanOutput's fields of the passes."""
        return {"passes": self.ran, "pass_used": self.used, "pass_changes_sigma": tuple(self.changes),
                "passes_converged": self.converged}


def _sub_nav(nav: NavSolution, c0: int, c1: int) -> NavSolution:
    """nav's epochs c0..c1 (a block's steps c0..c1-1)."""
    return NavSolution(*(arr[c0:c1 + 1] for arr in (nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad,
                                                    nav.h_m)))


def _require_finite(*corrections) -> None:
    """ValueError where a correction of the slave's IMU is NaN or inf (the corrected
    samples would be: what the slave INS's own checks, skipped per segment, would say)."""
    # (as Python floats: the same test, without numpy's per-call cost on 21 numbers a segment)
    if not all(map(math.isfinite, np.concatenate(corrections).tolist())):
        raise ValueError("the slave IMU's corrections (f_b_mps2, w_ib_b_radps) contain NaN or inf")


def _blocks(update, per_update: bool) -> list[tuple[int, int]]:
    """The blocks (c0, c1) of a feedback segment's steps (update (K,): an update after step
    j) the filter forms Phi, Qd of at once: BLOCK_STEPS steps each; with the propagation
    per measurement interval each ends at an interval's end (the first update at or after
    c0 + BLOCK_STEPS, else the segment's end), so that no interval is split."""
    k = len(update)
    if not per_update:
        return [(c0, min(c0 + BLOCK_STEPS, k)) for c0 in range(0, k, BLOCK_STEPS)]
    ends = np.flatnonzero(update) + 1
    out, c0 = [], 0
    while c0 < k:
        later = ends[ends >= c0 + BLOCK_STEPS]
        c1 = int(later[0]) if len(later) else k
        out.append((c0, c1))
        c0 = c1
    return out


def _update_rows(xs, ps, blk_corr, counts, keep, d, est0, sig0) -> tuple[np.ndarray, np.ndarray]:
    """(estimates, sigmas) (1 + U, N_STATE) of a pass: est0, sig0 (the prior's) then one row
    per update, the totals (the fed-back corrections of each block, blk_corr (B, 21):
    gyro, acc, mu, M_a, M_g, held over its counts (B,) updates, plus the state) and the
    sigmas of the states xs and P diagonals ps after each update ((U, n), scaled: x = d
    x_s), NaN where a state is not kept. Formed once for the pass, elementwise: the same
    bits as a block's rows formed after it."""
    if not len(xs):
        return est0[None].copy(), sig0[None].copy()
    corr = np.repeat(np.array(blk_corr), counts, axis=0)
    tot = np.zeros((len(xs), S.N_STATE))
    tot[:, keep] = d * xs
    for j, block in enumerate((B_G, B_A, MU)):
        tot[:, block] += corr[:, 3 * j:3 * j + 3]
    tot[:, M_A] += corr[:, 9:15]
    tot[:, M_G] += corr[:, 15:21]
    sig = np.full((len(ps), S.N_STATE), np.nan)
    sig[:, keep] = d * np.sqrt(np.clip(ps, 0.0, None))
    return np.vstack([est0, tot]), np.vstack([sig0, sig])


def _initial_covariance(prior_full, keep, nav: NavSolution, slave: ImuData, has_r: bool,
                        start: KalmanStart | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(P0 (physical units, reduced state), the prior mean (N_STATE,)). The transfer
    copies the master's point, so the errors relative to the slave's point start at the
    master's error minus the lever-arm offsets, x0 = n - (what the measurements would
    show of r): eps0 = n_eps - H_att,r r, dv0 = n_v - H_vel,r r, dp0 = n_p - D^-1 C r (D
    the dp block of H_position). Without the lever arm, diagonal. start: the unknowns'
    prior (mean and covariance of the bias, mu and lever-arm states) replacing the
    settings' (zero mean, prior_full sigmas); the navigation errors keep theirs."""
    p = np.diag(prior_full**2)
    mean = np.zeros(S.N_STATE)
    if start is not None:
        # entries the earlier segments did not determine (NaN) keep the settings' prior
        idx = np.asarray(start.state_index)
        ok = np.isfinite(start.mean) & np.isfinite(np.diag(start.covariance))
        cov = np.where(np.outer(ok, ok), np.nan_to_num(start.covariance), 0.0)
        cov[~ok, ~ok] = prior_full[idx[~ok]] ** 2
        p[np.ix_(idx, idx)] = cov
        mean[idx] = np.where(ok, start.mean, 0.0)
    if has_r:
        w0 = _at_epochs(np.asarray(slave.w_ib_b_radps[:2], dtype=float), slave.samples)[0]
        hv, ha, _, hp = _gen.kalman_measurement_jacobians(nav.rpy_rad[0], nav.v_ned_mps[0], nav.lat_rad[0],
                                                          nav.h_m[0], w0)
        a = np.eye(S.N_STATE)
        a[EPS, LEVER] = -ha[:, LEVER]
        a[DV, LEVER] = -hv[:, LEVER]
        a[DP, LEVER] = -np.linalg.solve(hp[:, DP], hp[:, LEVER])
        p = a @ p @ a.T
        mean = a @ mean
    return p[np.ix_(keep, keep)], mean
