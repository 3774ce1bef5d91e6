"""Relative calibration of two IMUs on one rigid body (IMU-to-IMU), made for the QDR
flights' Xsens DOTs but valid for any pair of ImuData in a common body frame.

Data it was developed on: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with
Multiple Inertial Sensors", arXiv:2310.13452, 2023 (CC BY 4.0).

    cal = relative_calibration(slave, reference)       # ImuData, ImuData
    cal.bias_gyro_radps, cal.sigma_bias_gyro_radps      # slave minus rotated reference
    cal.time_offset_s, cal.sigma_time_offset_s, cal.observable

Model (units: rad/s, m/s^2, s, m; vectors in the body axes x fwd, y right, z down):

    w_s(t) = C (I + S) w_r(t - dt) + b_g + n_g
    f_s(t) = C (I + S_a) [f_r + w_r' x l + w_r x (w_r x l)](t - dt) + b_a + n_a

s = slave, r = reference (e.g. DOT 4 and DOT 1). C = exp(-[mu x]) is the mounting
misalignment (docs/formulation.md section 1's C_sb = I - [mu x] to first order, here exact); l the lever
arm from the reference to the slave in the reference's axes (m); S, S_a small symmetric
matrices, the two triads' relative scale-factor (diagonal) and non-orthogonality
(off-diagonal) errors — C (I + S) is the polar decomposition of the general linear map
between them. Reported in the project's gauge (docs/sensor-model.md), slave =
(I + M) C reference + bias with M symmetric: M = C S C^T exactly (the other polar
factor of the same map), `axis_matrix_gyro` / `axis_matrix_acc` with delta-method HAC
sigmas (axis_matrices). S is needed: without it the DOT2-vs-DOT1 gyro residual reaches
0.8 deg/s RMS on z in fast rolls (Horizontal path 14; S_xz = 1.0e-2, repeatable flight to
flight) and with it falls to 0.03 deg/s. S_a is fitted where the record separates it:
a quadrotor's specific force is mostly thrust along -z, so S_a_zz (z scale) is the z bias
times a constant and S_a_xz, S_a_yz are the mounting angles mu_y, mu_x seen through the
thrust axis. So the 19 unknowns without S_a are fitted first; at that fit, the entries of
S_a whose variance inflation factor (in the Jacobian of all 25) exceeds VIF_LIMIT are
dropped one at a time, the worst first, and the kept ones are fitted with the rest (the
dropped ones are not estimated: NaN, their part of the model goes into b_a and mu, as
before S_a existed; with all six dropped the result is the 19-unknown model's to the bit). dt the time offset (s;
positive: the slave's file shows a motion dt later than the reference's); b_g, b_a the
relative biases (what the slave reads beyond the rotated reference: the slave's bias minus
the rotated reference's bias). 25 unknowns (NAMES), one nonlinear least-squares problem.

How it is solved
----------------
1. Both IMUs are low-passed by the same zero-phase Butterworth filter (CUTOFF_HZ): the
   model is linear in the signals (apart from the small centripetal term), so filtering
   both sides keeps it, and it removes the rotor vibration and the aliased noise above
   the manoeuvres' band. EDGE_S is dropped at each end of the overlap.
   The fit uses the slave's own samples (every k-th, k = slave rate / FIT_RATE_HZ), so the
   slave is never interpolated. raw_mean_diff_* are the plain mean differences over every
   slave sample of the window (unfiltered; reference linearly interpolated, dt = 0).
2. dt is started from the cross-correlation of the two filtered gyros (sum over axes,
   means removed, lags up to MAX_OFFSET_S, parabolic peak refinement).
3. scipy.optimize.least_squares (Levenberg-Marquardt) over all 25 unknowns, the reference and its
   derivative evaluated at t - dt by a cubic spline; gyro and accelerometer residuals
   weighted by their own residual standard deviation (re-estimated once).

Noise model and uncertainty
---------------------------
The residuals are not white: the filter colours them, and what remains is largely
vibration and unmodelled behaviour (scale factors, g-sensitivity) that follows the
manoeuvre. The white-noise covariance (J^T W J)^-1 is reported (`cov_white`) but is
too optimistic. The reported sigmas come from a heteroscedasticity-and-autocorrelation-
consistent (HAC, Newey-West) sandwich: Cov = A^-1 S A^-1 with A = J^T W J and
S = sum_l k(l) sum_t g_t g_{t-l}^T, g_t = J_t^T W r_t the score of epoch t, Bartlett
weights k(l) = 1 - l/(L+1) and bandwidth L = HAC_BANDWIDTH_S * FIT_RATE_HZ epochs (several
times the residual correlation time measured on the development flights; see `n_eff`,
the effective sample size per channel N (1 - rho_1)/(1 + rho_1) of an AR(1) fit, which is
reported to show how coloured the residuals are).

Even so these sigmas are too small for the DOTs: fitting each half of a flight separately,
the halves disagree by k sigma_HAC with k = 1.9 for the gyro biases, 1.2 for the
accelerometer biases and the misalignment, 1.7 for dt (RMS over the development flights;
the gyro factor checks at 1.05 on the held-out flights). What the HAC misses is in-run
drift of the biases and motion-following model error. benchmarks/real_qdr.py measures k
and reports k sigma_HAC; this function returns sigma_HAC itself.

Observability: a parameter is flagged unobservable when its HAC sigma is not finite or
when it is entangled with the others beyond use: the variance inflation factor
sigma_marginal^2 / sigma_conditional^2 (conditional: all other unknowns known) above
VIF_LIMIT. With little rotation the lever arm is the first to go.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares

from ..core.columns import (
    OBSERVABLE_AXIS_MATRIX_ACC,
    OBSERVABLE_AXIS_MATRIX_GYRO,
    OBSERVABLE_BIAS_ACC,
    OBSERVABLE_BIAS_GYRO,
    OBSERVABLE_LEVER_ARM,
    OBSERVABLE_MISALIGNMENT,
    OBSERVABLE_TIME_OFFSET,
)
from ..core.data import ImuData
from ..core.earth import earth_rate_ned_radps, normal_gravity_mps2
from ..core.rotations import dcm_from_euler, mounting_dcm, rotvec_from_dcm
from ..io.qdr import body_rate_from_attitude, estimate_dot_mounting, lowpass
from ..records.timing import cross_correlation_offset  # noqa: F401  (also re-exported: used by the report)
from ..results.result import build_result

#: low-pass cutoff applied to both IMUs before fitting (Hz). Tuned on development flights:
#: the manoeuvres live below ~2 Hz; above ~5 Hz the DOT pair is dominated by vibration.
CUTOFF_HZ = 5.0
#: rate at which the slave is sampled for the fit (Hz): 4 x the cutoff.
FIT_RATE_HZ = 20.0
#: the largest time offset looked for by cross-correlation (s); the README reports up
#: to ~0.1 s between DOTs sharing a time column.
MAX_OFFSET_S = 0.3
#: HAC bandwidth (s): the Bartlett window covers residual correlation up to this lag.
HAC_BANDWIDTH_S = 2.0
#: variance inflation factor above which a parameter is flagged unobservable.
VIF_LIMIT = 100.0
#: time dropped at each end of the overlap (s): filter transients and room for dt.
EDGE_S = 1.0

#: the six entries of a symmetric 3x3 matrix, in sym()'s order
SYM_ENTRIES = ("xx", "yy", "zz", "xy", "xz", "yz")
NAMES = ("mu_x", "mu_y", "mu_z", "bg_x", "bg_y", "bg_z", "dt",
         "ba_x", "ba_y", "ba_z", "l_x", "l_y", "l_z") \
    + tuple("sg_" + e for e in SYM_ENTRIES) + tuple("sa_" + e for e in SYM_ENTRIES)
_MU, _BG, _DT, _BA, _L, _SG, _SA = (slice(0, 3), slice(3, 6), 6, slice(7, 10), slice(10, 13),
                                    slice(13, 19), slice(19, 25))
NP = len(NAMES)
#: (row, column) of each SYM_ENTRIES entry in the 3x3 matrix
SYM_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def sym(s6) -> np.ndarray:
    """The symmetric 3x3 matrix of (xx, yy, zz, xy, xz, yz)."""
    xx, yy, zz, xy, xz, yz = s6
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


@dataclass
class RelativeCalibration:
    """Slave-vs-reference calibration (units: rad, rad/s, m/s^2, s, m; body axes).

    misalignment_rad: mu, C = exp(-[mu x]) rotates reference axes into slave axes.
    bias_gyro_radps, bias_acc_mps2: relative biases (slave minus rotated reference).
    lever_arm_m: reference -> slave, reference axes. time_offset_s: dt (slave later > 0).
    gyro_scale: S as (xx, yy, zz, xy, xz, yz), dimensionless (sym() makes the matrix);
    acc_scale: S_a likewise, NaN where not estimated (estimated: (25,) bool, NAMES order).
    axis_matrix_gyro, axis_matrix_acc: M_g = C S C^T, M_a = C S_a C^T (3x3, dimensionless,
    slave axes; docs/sensor-model.md's symmetric gauge), NaN where not estimated, with
    sigma_axis_matrix_*; observable["axis_matrix_*"]: 3x3 flags (entry (i, j) takes the
    flag of S's entry (i, j)).
    sigma_*: 1-sigma from the HAC sandwich; cov (25x25, NAMES order; NaN rows/columns for
    the unknowns not estimated) the same, cov_white
    the white-noise one. observable: per-axis booleans per quantity. time_offset_xcorr_s:
    the cross-correlation start value. gyro_rms_radps / acc_rms_mps2: (3,) residual RMS
    of the fit; gyro_rms_no_offset_radps: the same with dt fixed at 0 (all else refitted).
    n_eff: effective sample size per gyro and accelerometer axis (AR(1)), n the epochs.
    raw_mean_diff_gyro_radps / _acc_mps2: mean(slave) - mean(reference) over the window.
    """

    misalignment_rad: np.ndarray
    bias_gyro_radps: np.ndarray
    bias_acc_mps2: np.ndarray
    lever_arm_m: np.ndarray
    time_offset_s: float
    sigma_misalignment_rad: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_lever_arm_m: np.ndarray
    sigma_time_offset_s: float
    gyro_scale: np.ndarray
    sigma_gyro_scale: np.ndarray
    acc_scale: np.ndarray
    sigma_acc_scale: np.ndarray
    axis_matrix_gyro: np.ndarray
    sigma_axis_matrix_gyro: np.ndarray
    axis_matrix_acc: np.ndarray
    sigma_axis_matrix_acc: np.ndarray
    cov: np.ndarray
    cov_white: np.ndarray
    estimated: np.ndarray
    observable: dict
    time_offset_xcorr_s: float
    gyro_rms_radps: np.ndarray
    acc_rms_mps2: np.ndarray
    gyro_rms_no_offset_radps: np.ndarray
    n: int
    n_eff: np.ndarray
    raw_mean_diff_gyro_radps: np.ndarray
    raw_mean_diff_acc_mps2: np.ndarray
    settings: dict = field(default_factory=dict)
    noise_model: str = ""

    @property
    def params(self) -> np.ndarray:
        """The NP unknowns in NAMES order (NaN: an sa_* entry not estimated)."""
        return np.concatenate([self.misalignment_rad, self.bias_gyro_radps, [self.time_offset_s],
                               self.bias_acc_mps2, self.lever_arm_m, self.gyro_scale, self.acc_scale])


class _Problem:
    """Residuals of the 25-unknown model (NAMES) on the slave's fit epochs."""

    def __init__(self, slave: ImuData, ref: ImuData, cutoff_hz: float, fit_rate_hz: float,
                 edge_s: float, window: tuple[float, float] | None):
        self.ws = lowpass(slave.t_s, slave.w_ib_b_radps, cutoff_hz)
        self.fs = lowpass(slave.t_s, slave.f_b_mps2, cutoff_hz)
        wr = lowpass(ref.t_s, ref.w_ib_b_radps, cutoff_hz)
        fr = lowpass(ref.t_s, ref.f_b_mps2, cutoff_hz)
        self.w_spl = CubicSpline(ref.t_s, wr, axis=0)
        self.wd_spl = self.w_spl.derivative()
        self.f_spl = CubicSpline(ref.t_s, fr, axis=0)
        lo = max(slave.t_s[0], ref.t_s[0]) + edge_s
        hi = min(slave.t_s[-1], ref.t_s[-1]) - edge_s
        if window is not None:
            lo, hi = max(lo, window[0]), min(hi, window[1])
        if hi - lo < 5.0:
            raise ValueError(f"overlap of {hi - lo:.3g} s after trimming; need at least 5 s")
        # the slave's own samples, every k-th (no interpolation of the slave): k = the
        # nearest integer to slave rate / fit rate
        k = max(1, int(round(1.0 / (fit_rate_hz * float(np.median(np.diff(slave.t_s)))))))
        idx = np.flatnonzero((slave.t_s >= lo) & (slave.t_s <= hi))[::k]
        self.t = slave.t_s[idx]
        self.ys_w = self.ws[idx]
        self.ys_f = self.fs[idx]

        all_ = (slave.t_s >= lo) & (slave.t_s <= hi)

        def raw_diff(xs, xr):
            tr = slave.t_s[all_]
            return xs[all_].mean(0) - np.array([np.interp(tr, ref.t_s, xr[:, j]).mean() for j in range(3)])

        self.raw_w = raw_diff(slave.w_ib_b_radps, ref.w_ib_b_radps)
        self.raw_f = raw_diff(slave.f_b_mps2, ref.f_b_mps2)
        self.sig = np.ones(6)

    def predict(self, p):
        tq = self.t - p[_DT]
        w = self.w_spl(tq)
        wd = self.wd_spl(tq)
        f = self.f_spl(tq)
        lv = p[_L]
        c = mounting_dcm(p[_MU])
        fw = f + np.cross(wd, lv) + np.cross(w, np.cross(w, lv))
        m = c @ (np.eye(3) + sym(p[_SG]))
        ma = c @ (np.eye(3) + sym(p[_SA]))
        return w @ m.T + p[_BG], fw @ ma.T + p[_BA]

    def residual_matrix(self, p):
        pw, pf = self.predict(p)
        return np.hstack([self.ys_w - pw, self.ys_f - pf])  # (N, 6), unweighted

    def residuals(self, p):
        return (self.residual_matrix(p) / self.sig).ravel()


def _jacobian(prob: _Problem, p: np.ndarray) -> np.ndarray:
    """d(weighted residuals)/dp, (N, 6, 13), central differences with per-parameter steps."""
    steps = np.array([1e-5] * 3 + [1e-6] * 3 + [1e-4] + [1e-5] * 3 + [1e-4] * 3 + [1e-5] * 12)
    n = prob.t.size
    jac = np.empty((n, 6, p.size))
    for i in range(p.size):
        dp = np.zeros_like(p)
        dp[i] = steps[i]
        jac[:, :, i] = (prob.residual_matrix(p + dp) - prob.residual_matrix(p - dp)) / (2 * steps[i]) / prob.sig
    return jac


def _hac_cov(jac: np.ndarray, r: np.ndarray, bandwidth: int) -> tuple[np.ndarray, np.ndarray]:
    """(HAC sandwich covariance, white covariance) for weighted residuals r (N, K) and
    their Jacobian jac (N, K, P) (residual = y - model, so d model = -jac)."""
    n = r.shape[0]
    jf = jac.reshape(n * r.shape[1], -1)
    a = jf.T @ jf
    a_inv = np.linalg.pinv(a)
    s2 = float(np.sum(r ** 2) / max(r.size - jac.shape[2], 1))
    g = np.einsum("nkp,nk->np", jac, r)  # score of each epoch
    s = g.T @ g
    for lag in range(1, bandwidth + 1):
        w = 1.0 - lag / (bandwidth + 1.0)
        gg = g[lag:].T @ g[:-lag]
        s += w * (gg + gg.T)
    return a_inv @ s @ a_inv, a_inv * s2


def _n_eff(r: np.ndarray) -> np.ndarray:
    """Effective sample size per column of r (N, k) from its lag-1 autocorrelation (AR(1))."""
    x = r - r.mean(0)
    rho = np.sum(x[1:] * x[:-1], axis=0) / np.sum(x * x, axis=0)
    rho = np.clip(rho, -0.99, 0.999)
    return r.shape[0] * (1 - rho) / (1 + rho)


def _fit(prob: _Problem, p0: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Least squares over the unknowns flagged in `free` (NP,) bool; the rest stay at p0."""
    def fun(q):
        p = p0.copy()
        p[free] = q
        return prob.residuals(p)

    # Levenberg-Marquardt (MINPACK): for 19 unknowns and a few thousand residuals it is
    # ~10x faster than "trf", whose SVD of the full Jacobian dominated the run time
    sol = least_squares(fun, p0[free], method="lm", x_scale="jac", xtol=1e-12, ftol=1e-12,
                        max_nfev=2000)
    p = p0.copy()
    p[free] = sol.x
    return p


def _vif(jac_free: np.ndarray) -> np.ndarray:
    """Variance inflation factor per column of a weighted Jacobian (M, P): the marginal
    over the conditional variance, diag(A^-1) diag(A) with A = J^T J."""
    a = jac_free.T @ jac_free
    return np.diag(np.linalg.pinv(a)) * np.diag(a)


def _vif_exact(jac_free: np.ndarray) -> np.ndarray:
    """The variance inflation factors of _vif, but infinite (not the pseudo-inverse's
    finite value) for a column that is zero or exactly a combination of the others: from
    the eigen-decomposition of the columns' correlation matrix R, VIF_i = (R^-1)_ii with
    eigenvalues below 1e-15 of the largest taken as 1e-15 of it (so an exact degeneracy
    gives about 1e15)."""
    a = jac_free.T @ jac_free
    d = np.sqrt(np.diag(a))
    out = np.full(d.size, np.inf)
    ok = d > 0
    r = a[np.ix_(ok, ok)] / np.outer(d[ok], d[ok])
    lam, v = np.linalg.eigh(r)
    lam = np.maximum(lam, 1e-15 * lam.max())
    out[ok] = (v ** 2) @ (1.0 / lam)
    return out


def _solve(prob: _Problem, p0: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The fit of relative_calibration: a first fit with unit weights, then twice the
    weights from the residuals' per-channel standard deviation and a refit."""
    prob.sig = np.ones(6)
    p = _fit(prob, p0, free)
    for _ in range(2):  # weights from the residuals, then refit
        r = prob.residual_matrix(p)
        prob.sig = np.sqrt(np.mean((r - r.mean(0)) ** 2, axis=0)) + 1e-12
        p = _fit(prob, p, free)
    return p


def _select_acc_matrix(jac: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Which accelerometer-matrix entries the record can separate from the rest.

    Backward elimination by the module's VIF criterion: while the worst free sa_* entry
    has a variance inflation factor above VIF_LIMIT, it is fixed at zero (not estimated)
    and the factors are recomputed without it. The z scale under a near-constant thrust
    (f_z about -g) goes first: it and the z bias then explain the same data. Returns the
    new `free` mask."""
    free = free.copy()
    jf = jac.reshape(-1, NP)
    sa = np.arange(NP)[_SA]
    while True:
        idx = np.flatnonzero(free)
        vif = _vif_exact(jf[:, idx])
        cand = [(vif[j], i) for j, i in enumerate(idx) if i in sa]
        if not cand:
            return free
        worst, i = max(cand)
        if worst <= VIF_LIMIT:
            return free
        free[i] = False


def axis_matrices(p: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(M_g, sigma M_g, M_a, sigma M_a), 3x3 each, dimensionless, in the gauge of
    docs/sensor-model.md: slave = (I + M) C reference + bias with M symmetric (the
    rotation-free part; all rotation is in C). From the fit's C (I + S): M = C S C^T
    exactly (left and right polar factors of the same map). Sigmas by the delta method
    from `cov` (NP, NP); a fixed unknown (NaN row in cov) counts as exactly known, and an
    entry of M whose S entry was not estimated (NaN in p) is NaN with a NaN sigma."""
    def mats(q):
        c = mounting_dcm(q[_MU])
        sa = np.nan_to_num(q[_SA])
        return np.concatenate([(c @ sym(q[_SG]) @ c.T).ravel(), (c @ sym(sa) @ c.T).ravel()])

    m0 = mats(p)
    g = np.empty((18, NP))
    for i in range(NP):
        dp = np.zeros(NP)
        dp[i] = 1e-6
        g[:, i] = (mats(p + dp) - mats(p - dp)) / 2e-6
    cv = np.nan_to_num(cov)
    sig = np.sqrt(np.clip(np.diag(g @ cv @ g.T), 0, None))
    known = np.isfinite(p[_SA])
    mask = np.ones((3, 3), bool)
    for k, (i, j) in enumerate(SYM_INDEX):
        mask[i, j] = mask[j, i] = known[k]
    def symm(a):  # symmetric by construction; remove the differences' rounding
        return 0.5 * (a + a.T)

    mg, sg_ = symm(m0[:9].reshape(3, 3)), symm(sig[:9].reshape(3, 3))
    ma = np.where(mask, symm(m0[9:].reshape(3, 3)), np.nan)
    sa_ = np.where(mask, symm(sig[9:].reshape(3, 3)), np.nan)
    return mg, sg_, ma, sa_


def matrix_flags(flags6) -> list[list[bool]]:
    """3x3 flags of a symmetric matrix from its six (SYM_ENTRIES order) entries' flags:
    entry (i, j) of M = C S C^T takes the flag of S's entry (i, j) (C is within a few
    degrees of I, so M_ij = S_ij + O(|mu| |S|))."""
    out = [[False] * 3 for _ in range(3)]
    for k, (i, j) in enumerate(SYM_INDEX):
        out[i][j] = out[j][i] = bool(flags6[k])
    return out


def relative_calibration(slave: ImuData, reference: ImuData, *, cutoff_hz: float = CUTOFF_HZ,
                         fit_rate_hz: float = FIT_RATE_HZ, max_offset_s: float = MAX_OFFSET_S,
                         hac_bandwidth_s: float = HAC_BANDWIDTH_S, edge_s: float = EDGE_S,
                         window_s: tuple[float, float] | None = None,
                         acc_matrix: bool = True) -> RelativeCalibration:
    """Calibrate `slave` against `reference` (two ImuData in body axes, rad/s and m/s^2,
    each on its own time stamps in s). See the module docstring for model, solution and
    uncertainty. window_s: optional (t0, t1) to restrict the fit (s, slave time).
    acc_matrix: also fit the accelerometer's relative scale/non-orthogonality matrix,
    keeping the entries the record separates (_select_acc_matrix); False is the
    19-unknown model without it. Raises ValueError if the usable overlap is shorter than 5 s.
    """
    prob = _Problem(slave, reference, cutoff_hz, fit_rate_hz, edge_s, window_s)
    dt0 = cross_correlation_offset(slave.t_s, prob.ws, reference.t_s,
                                   lowpass(reference.t_s, reference.w_ib_b_radps, cutoff_hz),
                                   max_offset_s)
    p0 = np.zeros(NP)
    p0[_DT] = dt0
    p0[_BG] = prob.raw_w
    p0[_BA] = prob.raw_f
    free = np.ones(NP, bool)
    free[_SA] = False
    p = _solve(prob, p0, free)  # the model without S_a first
    if acc_matrix:
        # which S_a entries the record separates, from the Jacobian of all 25 unknowns at
        # that fit (the model is linear in S_a); the kept ones are then fitted with the rest,
        # from the same start. With none kept the result is the 19-unknown model's, to the
        # bit, and a record that cannot separate S_a never has to be fitted with it.
        keep = _select_acc_matrix(_jacobian(prob, p), np.ones(NP, bool))
        if keep[_SA].any():
            free = keep
            p = _solve(prob, p0, free)
    idx = np.flatnonzero(free)
    r_w = prob.residuals(p).reshape(-1, 6)
    jac = _jacobian(prob, p)[:, :, idx]
    bw = int(round(hac_bandwidth_s * fit_rate_hz))
    cov = np.full((NP, NP), np.nan)
    cov_white = np.full((NP, NP), np.nan)
    c_f, w_f = _hac_cov(jac, r_w, bw)
    cov[np.ix_(idx, idx)] = c_f
    cov_white[np.ix_(idx, idx)] = w_f
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    # conditional sigma: every other unknown known -> 1 / sqrt(A_ii) scaled like cov
    vif = np.full(NP, np.inf)
    vif[idx] = _vif(jac.reshape(-1, idx.size))
    obs = np.isfinite(sig) & (vif < VIF_LIMIT)
    r = prob.residual_matrix(p)
    p_nodt = p.copy()
    p_nodt[_DT] = 0.0
    free_nodt = free.copy()
    free_nodt[_DT] = False
    p_nodt = _fit(prob, p_nodt, free_nodt)
    r0 = prob.residual_matrix(p_nodt)
    rms = np.sqrt(np.mean((r - r.mean(0)) ** 2, axis=0))
    p_rep = np.where(free | (np.arange(NP) < _SA.start), p, np.nan)  # sa_* not estimated: NaN
    mg, s_mg, ma, s_ma = axis_matrices(p_rep, cov)
    return RelativeCalibration(
        misalignment_rad=p[_MU], bias_gyro_radps=p[_BG], bias_acc_mps2=p[_BA], lever_arm_m=p[_L],
        gyro_scale=p[_SG], sigma_gyro_scale=sig[_SG],
        acc_scale=p_rep[_SA], sigma_acc_scale=sig[_SA],
        axis_matrix_gyro=mg, sigma_axis_matrix_gyro=s_mg, axis_matrix_acc=ma, sigma_axis_matrix_acc=s_ma,
        time_offset_s=float(p[_DT]),
        sigma_misalignment_rad=sig[_MU], sigma_bias_gyro_radps=sig[_BG],
        sigma_bias_acc_mps2=sig[_BA], sigma_lever_arm_m=sig[_L], sigma_time_offset_s=float(sig[_DT]),
        cov=cov, cov_white=cov_white, estimated=free,
        observable={"misalignment": obs[_MU].tolist(), "bias_gyro": obs[_BG].tolist(),
                    "time_offset": bool(obs[_DT]), "bias_acc": obs[_BA].tolist(),
                    "lever_arm": obs[_L].tolist(), "gyro_scale": obs[_SG].tolist(),
                    "acc_scale": obs[_SA].tolist(),
                    "axis_matrix_gyro": matrix_flags(obs[_SG]), "axis_matrix_acc": matrix_flags(obs[_SA])},
        time_offset_xcorr_s=dt0, gyro_rms_radps=rms[:3], acc_rms_mps2=rms[3:],
        gyro_rms_no_offset_radps=np.sqrt(np.mean((r0[:, :3] - r0[:, :3].mean(0)) ** 2, axis=0)),
        n=int(prob.t.size), n_eff=_n_eff(r), raw_mean_diff_gyro_radps=prob.raw_w,
        raw_mean_diff_acc_mps2=prob.raw_f,
        settings={"cutoff_hz": cutoff_hz, "fit_rate_hz": fit_rate_hz, "max_offset_s": max_offset_s,
                  "hac_bandwidth_s": hac_bandwidth_s, "edge_s": edge_s, "window_s": window_s,
                  "vif_limit": VIF_LIMIT, "acc_matrix": acc_matrix},
        noise_model=("white noise per channel after a common low-pass; sigmas from a "
                     f"Newey-West HAC sandwich (Bartlett, {hac_bandwidth_s:g} s bandwidth) "
                     "for the coloured residuals"),
    )


# --- a DOT against the drone's navigation solution ------------------------------------------
#: low-pass cutoff for the DOT-vs-drone fit (Hz): GT is 10 Hz with angles rounded to 0.1 deg,
#: whose rate noise (0.1 deg / 0.1 s = 1 deg/s per step) must be filtered well below 5 Hz.
DRONE_CUTOFF_HZ = 1.0
#: HAC bandwidth for the DOT-vs-drone fit (s).
DRONE_HAC_BANDWIDTH_S = 3.0


@dataclass
class DroneCalibration:
    """A DOT against the drone's navigation solution (units rad, rad/s, m/s^2, s).

    misalignment_rad: mu with w_dot = exp(-[mu x]) w_drone (DOT axes after DOT_TO_BODY);
    bias_gyro_radps: the DOT's absolute gyro bias (the drone rate includes the Earth rate);
    bias_acc_mps2: its accelerometer bias against the drone's specific force; lag_s: DOT
    time minus GT time of one motion; sigma_*: HAC 1-sigma; gyro_rms_radps, acc_rms_mps2:
    residual RMS; n: epochs used.
    """

    misalignment_rad: np.ndarray
    bias_gyro_radps: np.ndarray
    bias_acc_mps2: np.ndarray
    lag_s: float
    sigma_misalignment_rad: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_lag_s: float
    gyro_rms_radps: np.ndarray
    acc_rms_mps2: np.ndarray
    n: int


def drone_specific_force(nav, ned_m: np.ndarray) -> np.ndarray:
    """Specific force in body axes (m/s^2) implied by the drone's solution: C_n^b (a_n - g_n),
    a_n the second Savitzky-Golay derivative of the NED track (quadratic, 11 points = 1.1 s
    at 10 Hz), g_n = (0, 0, normal gravity) at the solution's latitude and height. Coriolis
    and transport terms (< 1e-3 m/s^2 here) are left out."""
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(nav.t_s)))
    a = savgol_filter(ned_m, 11, 2, deriv=2, delta=dt, axis=0, mode="interp")
    g = np.asarray(normal_gravity_mps2(nav.lat_rad, nav.h_m), float)
    a[:, 2] -= g
    c_bn = dcm_from_euler(nav.rpy_rad)
    return np.einsum("nji,nj->ni", c_bn, a)


def dot_vs_drone(flight, k: int, *, cutoff_hz: float = DRONE_CUTOFF_HZ,
                 hac_bandwidth_s: float = DRONE_HAC_BANDWIDTH_S) -> DroneCalibration:
    """Calibrate DOT k of a QdrFlight against the drone's navigation solution.

    Gyro: w_dot(t + lag) = C (w_nb_b + C_n^b w_ie_n)(t) + b_g at GT epochs t, w_nb_b from
    the attitude (aligner.io.qdr.body_rate_from_attitude), both sides low-passed at cutoff_hz;
    unknowns mu, b_g, lag (7), by least squares started from estimate_dot_mounting.
    Accelerometer, with C and lag from the gyro fit: f_dot(t + lag) = C f_drone(t) + b_a,
    f_drone from drone_specific_force (lever arm from the drone's reference point to the
    DOT neglected: at <= 1 rad/s and ~0.1 m it is <= 0.1 m/s^2 and mostly averages out).
    Sigmas: Newey-West HAC as in relative_calibration.
    """
    nav = flight.nav
    imu = flight.imus[k]
    c_bn = dcm_from_euler(nav.rpy_rad)
    w_ie_b = np.einsum("nji,nj->ni", c_bn, np.asarray(earth_rate_ned_radps(nav.lat_rad), float))
    wg = lowpass(nav.t_s, body_rate_from_attitude(nav.t_s, nav.rpy_rad) + w_ie_b, cutoff_hz)
    fg = lowpass(nav.t_s, drone_specific_force(nav, flight.ned_m), cutoff_hz)
    wd = CubicSpline(imu.t_s, lowpass(imu.t_s, imu.w_ib_b_radps, cutoff_hz), axis=0)
    fd = CubicSpline(imu.t_s, lowpass(imu.t_s, imu.f_b_mps2, cutoff_hz), axis=0)
    m0 = estimate_dot_mounting(flight, k, cutoff_hz=cutoff_hz)
    edge = 1.5
    sel = (nav.t_s >= nav.t_s[0] + edge) & (nav.t_s <= nav.t_s[-1] - edge)
    sel &= (nav.t_s + m0.lag_s >= imu.t_s[0] + edge) & (nav.t_s + m0.lag_s <= imu.t_s[-1] - edge)
    t, wg, fg = nav.t_s[sel], wg[sel], fg[sel]

    def res(p):
        c = mounting_dcm(p[:3])
        return (wd(t + p[6]) - wg @ c.T - p[3:6]).ravel()

    mu0 = -rotvec_from_dcm(m0.C_dot_body)
    p0 = np.concatenate([mu0, m0.bias_radps, [m0.lag_s]])
    p = least_squares(res, p0, method="lm", x_scale="jac").x
    r = res(p).reshape(-1, 3)
    sg = np.sqrt(np.mean((r - r.mean(0)) ** 2, axis=0)) + 1e-12
    steps = np.array([1e-5] * 3 + [1e-6] * 3 + [1e-4])
    jac = np.empty((t.size, 3, 7))
    for i in range(7):
        dp = np.zeros(7)
        dp[i] = steps[i]
        jac[:, :, i] = (res(p + dp) - res(p - dp)).reshape(-1, 3) / (2 * steps[i]) / sg
    bw = int(round(hac_bandwidth_s / float(np.median(np.diff(t)))))
    cov, _ = _hac_cov(jac, r / sg, bw)
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    # accelerometer: C and lag fixed; b_a is the mean difference, its sigma the HAC one of a mean
    c = mounting_dcm(p[:3])
    ra = fd(t + p[6]) - fg @ c.T
    ba = ra.mean(0)
    e = ra - ba
    sa = np.empty(3)
    for j in range(3):
        g = e[:, j]
        s = np.sum(g * g) + 2 * sum((1 - lag / (bw + 1)) * np.sum(g[lag:] * g[:-lag]) for lag in range(1, bw + 1))
        sa[j] = np.sqrt(max(s, 0.0)) / g.size
    return DroneCalibration(
        misalignment_rad=p[:3], bias_gyro_radps=p[3:6], bias_acc_mps2=ba, lag_s=float(p[6]),
        sigma_misalignment_rad=sig[:3], sigma_bias_gyro_radps=sig[3:6], sigma_bias_acc_mps2=sa,
        sigma_lag_s=float(sig[6]), gyro_rms_radps=np.sqrt(np.mean((r - r.mean(0)) ** 2, axis=0)),
        acc_rms_mps2=np.sqrt(np.mean(e ** 2, axis=0)), n=int(t.size))


def synthetic_pair(reference: ImuData, truth: dict, *, seed: int = 0, gyro_noise_radps: float = 0.05,
                   acc_noise_mps2: float = 0.5, smooth_hz: float = 15.0) -> ImuData:
    """A slave IMU made from a real reference's motion with known calibration (for tests).

    The reference is low-passed at smooth_hz (its motion, without its vibration), then
    w_s(t) = C (I + S) w(t - dt) + b_g and f_s(t) = C [f + w' x l + w x (w x l)](t - dt) + b_a
    at the reference's stamps (0.2 s trimmed at each end), plus white Gaussian noise of the
    given per-sample std (defaults: about a DOT's raw 120 Hz scatter in flight, 3 deg/s and
    0.5 m/s^2). truth: mu_rad, bg_radps, dt_s, ba_mps2, l_m, sg and optionally sa (S_a as
    (xx, yy, zz, xy, xz, yz); zero if absent): the keys of NAMES' groups.
    Units rad, rad/s, m/s^2, s, m; body axes.
    """
    rng = np.random.default_rng(seed)
    t = reference.t_s
    w_spl = CubicSpline(t, lowpass(t, reference.w_ib_b_radps, smooth_hz), axis=0)
    f_spl = CubicSpline(t, lowpass(t, reference.f_b_mps2, smooth_hz), axis=0)
    ts = t[(t > t[0] + 0.2) & (t < t[-1] - 0.2)]
    tq = ts - truth["dt_s"]
    w, wd, f = w_spl(tq), w_spl.derivative()(tq), f_spl(tq)
    lv = np.asarray(truth["l_m"], float)
    c = mounting_dcm(truth["mu_rad"])
    m = c @ (np.eye(3) + sym(truth["sg"]))
    ma = c @ (np.eye(3) + sym(truth.get("sa", np.zeros(6))))
    ws = w @ m.T + truth["bg_radps"] + rng.normal(0.0, gyro_noise_radps, w.shape)
    fs = (f + np.cross(wd, lv) + np.cross(w, np.cross(w, lv))) @ ma.T + truth["ba_mps2"] \
        + rng.normal(0.0, acc_noise_mps2, f.shape)
    return ImuData(t_s=ts, f_b_mps2=fs, w_ib_b_radps=ws)


def truth_vector(truth: dict) -> np.ndarray:
    """truth (as for synthetic_pair) in NAMES order."""
    return np.concatenate([truth["mu_rad"], truth["bg_radps"], [truth["dt_s"]], truth["ba_mps2"],
                           truth["l_m"], truth["sg"], truth.get("sa", np.zeros(6))])


def _biases_and_misalignment(cal) -> dict:
    names = ("bias_acc_mps2", "bias_gyro_radps", "misalignment_rad")
    return {k: getattr(cal, k) for n in names for k in (n, "sigma_" + n)}


def drone_result(cal: DroneCalibration, flight, slave_imu: int):
    """The EstimateResult (docs/formulation.md section 7) of :func:`dot_vs_drone` for DOT slave_imu of
    `flight`: every unknown reported is observable (the fit's sigma is HAC)."""
    return build_result(
        "qdr-against-nav", **_biases_and_misalignment(cal),
        time_offset_s=cal.lag_s, sigma_time_offset_s=cal.sigma_lag_s,
        observable={k: [True] * (1 if k == OBSERVABLE_TIME_OFFSET else 3)
                    for k in (OBSERVABLE_BIAS_ACC, OBSERVABLE_BIAS_GYRO, OBSERVABLE_MISALIGNMENT,
                              OBSERVABLE_TIME_OFFSET)},
        settings={"flight": flight.name, "slave_imu": slave_imu}, hide_unobservable=False,
        extra={"sigma_note": "HAC (Newey-West) 1-sigma of the fit against the drone's attitude rate "
                             "and specific force", "credit": flight.credit},
    )


def relative_result(cal: RelativeCalibration, flight, master_imu: int, slave_imu: int):
    """The EstimateResult (docs/formulation.md section 7) of :func:`relative_calibration` of DOT
    slave_imu against DOT master_imu of `flight`, with the calibration's observable flags
    (values are kept on every axis, as the calibration reports them, except the axis
    matrices: an entry not observable, or not estimated, is NaN, written null; its sigma
    is kept where it was computed)."""
    observable = {}
    for k in (OBSERVABLE_BIAS_ACC, OBSERVABLE_BIAS_GYRO, OBSERVABLE_MISALIGNMENT, OBSERVABLE_LEVER_ARM,
              OBSERVABLE_TIME_OFFSET):
        v = cal.observable.get(k)
        observable[k] = [bool(v)] if k == OBSERVABLE_TIME_OFFSET else [bool(x) for x in v]  # type: ignore[union-attr]  # the calibration flags each vector unknown
    matrices: dict = {}
    for k, obs_key in (("axis_matrix_acc", OBSERVABLE_AXIS_MATRIX_ACC), ("axis_matrix_gyro", OBSERVABLE_AXIS_MATRIX_GYRO)):
        ok = np.asarray(cal.observable[obs_key], dtype=bool)
        observable[obs_key] = ok.tolist()
        matrices[k] = np.where(ok, getattr(cal, k), np.nan)
        matrices["sigma_" + k] = getattr(cal, "sigma_" + k)
    return build_result(
        "qdr-imu-to-imu", **_biases_and_misalignment(cal), **matrices,
        lever_arm_m=cal.lever_arm_m, sigma_lever_arm_m=cal.sigma_lever_arm_m,
        time_offset_s=cal.time_offset_s, sigma_time_offset_s=cal.sigma_time_offset_s,
        observable=observable, hide_unobservable=False,
        settings={"flight": flight.name, "master_imu": master_imu, "slave_imu": slave_imu, **cal.settings},
        extra={"sigma_note": cal.noise_model, "credit": flight.credit,
               "gyro_scale": cal.gyro_scale, "sigma_gyro_scale": cal.sigma_gyro_scale},
    )
