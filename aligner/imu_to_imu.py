"""IMU-to-IMU regression (formulation.md section 4.3): the fastest path when the master
has its own IMU.

Sample by sample, in slave axes, the slave model of formulation.md section 1:

    w_s = C_sb (w - w' tau + w'' tau^2 / 2) + b_g + n_g
    f_s = C_sb (f - f' tau + f'' tau^2 / 2 + L - L' tau [+ mean correction]) + b_a + n_a
    L = w' x r + w x (w x r),  L' = w'' x r + w' x (w x r) + w x (w' x r)

with w, f the master IMU (body axes, resampled to the slave epochs if needed), C_sb =
expm(-[mu x]), theta = (b_a, b_g, mu, r, tau) as in aligner.windowed (b_a, b_g always,
the others by option). The master's derivatives are 4th-order central differences of
its samples; for interval-mean samples (both IMUs share the meaning) the derivative of
the means is the mean of the derivative to O(dt^2), and the mean of w x (w x r) over an
interval exceeds the product of the means by dt^2/12 w' x (w' x r) (the variance of a
linear rate over the interval), which is added.

The samples' noise is white and independent, so the exact likelihood weights each
residual by its per-sample standard deviation sigma = N sqrt(rate) (N the density from a
grade, given, or estimated from the residuals); Gauss-Newton with CasADi Jacobians (one
SX Function per sample, mapped with the normal equations summed), covariance (J^T J)^-1
of the whitened residuals, observability from aligner.observability (unobservable axes
NaN, flag False). The series is the growing-window estimate at every update_interval_s,
from cumulative sums of the per-sample normal equations linearised at the final
estimate (exact for the biases, which enter linearly).

Public: :func:`estimate_imu` (method "imu" of aligner.estimate).
"""
from __future__ import annotations

import dataclasses
import functools
import math

import casadi as ca
import numpy as np

from . import columns as C
from .data import ImuData, MasterData
from .errors import InputError
from .grades import noise_densities
from .metrics import robust_std
from .result import EstimateResult, build_result
from .rotations import expm_neg_skew_sx
from .samples import derivative
from .windowed import (
    N_THETA,
    PARAM_NAMES,
    SLICES,
    active_mask,
    full_vectors,
    result_unknowns,
)

#: fit / noise rounds when the noise is estimated: stop when no density moves by more
#: than NOISE_TOLERANCE (relative), after NOISE_ROUNDS at the most
NOISE_TOLERANCE = 1e-3
NOISE_ROUNDS = 12

#: per-sample data columns: slave w, f; master w, w', w'', f, f', f''; mean flag, dt
_COLS = 8 * 3 + 2


@functools.lru_cache(maxsize=None)
def _sample_function(active: tuple) -> ca.Function:
    """sample(theta[13], d[_COLS], inv_sigma[6]) -> (r (6) whitened: measured minus
    predicted (gyro, acc), J (6 x p) = d predicted / d theta[active], whitened)."""
    theta = ca.SX.sym("theta", N_THETA)
    d = ca.SX.sym("d", _COLS)
    inv_sigma = ca.SX.sym("inv_sigma", 6)
    ws, fs, wm, w1, w2, fm, f1, f2 = (d[3 * i:3 * i + 3] for i in range(8))
    mean, dt = d[24], d[25]
    b_a, b_g, mu, r, tau = (theta[SLICES[k]] for k in ("b_a", "b_g", "mu", "r", "tau"))
    c_sb = expm_neg_skew_sx(mu)
    lever = ca.cross(w1, r) + ca.cross(wm, ca.cross(wm, r)) + mean * dt ** 2 / 12.0 * ca.cross(w1, ca.cross(w1, r))
    # the lever-arm term is seen late too: minus its rate times tau
    lever = lever - tau * (ca.cross(w2, r) + ca.cross(w1, ca.cross(wm, r)) + ca.cross(wm, ca.cross(w1, r)))
    w_pred = ca.mtimes(c_sb, wm - w1 * tau + 0.5 * w2 * tau ** 2) + b_g
    f_pred = ca.mtimes(c_sb, fm - f1 * tau + 0.5 * f2 * tau ** 2 + lever) + b_a
    res = inv_sigma * ca.vertcat(ws - w_pred, fs - f_pred)
    idx = [i for i, on in enumerate(active) if on]
    jac = -ca.jacobian(res, ca.vertcat(*[theta[i] for i in idx]))
    return ca.Function("imu_sample", [theta, d, inv_sigma], [res, jac])


@functools.lru_cache(maxsize=256)
def _mapped(n: int, active: tuple) -> ca.Function:
    return _sample_function(active).map(n, "serial")


def _data(master: MasterData, slave: ImuData):
    """(t (N,), d (N, _COLS)) on the slave epochs the master IMU covers."""
    from .io import resample_master

    if master.imu is None:
        raise ValueError("method 'imu' needs the master's IMU (fx_mps2 ... wz_radps columns in the master file)")
    t = np.asarray(slave.t_s, dtype=float)
    tm = np.asarray(master.imu.t_s, dtype=float)
    keep = (t >= tm[0]) & (t <= tm[-1])
    if keep.sum() < 8:
        raise InputError(master.source, C.TIME, None,
                         f"the master IMU ({float(tm[0])!r} .. {float(tm[-1])!r} s) and the slave "
                         f"({float(t[0])!r} .. {float(t[-1])!r} s) share {int(keep.sum())} epochs; the imu "
                         "method needs at least 8", other_path=slave.source)
    t = t[keep]
    if len(tm) == len(t) and np.array_equal(tm, t):
        imu = master.imu
    else:
        imu = resample_master(master, t).imu
    if imu.samples != slave.samples:
        raise ValueError(f"master IMU samples are {imu.samples!r} but slave samples are {slave.samples!r}")
    dt = np.diff(t)
    if np.any(np.abs(dt - dt.mean()) > 1e-6 * dt.mean()):
        raise ValueError("the IMU-to-IMU regression needs uniformly sampled epochs")
    h = float(dt.mean())
    w, f = np.asarray(imu.w_ib_b_radps, dtype=float), np.asarray(imu.f_b_mps2, dtype=float)
    w1, f1 = derivative(w, h), derivative(f, h)
    n = len(t)
    mean = np.full((n, 1), 0.0 if slave.samples == "instant" else 1.0)
    d = np.concatenate([slave.w_ib_b_radps[keep], slave.f_b_mps2[keep], w, w1, derivative(w1, h), f, f1,
                        derivative(f1, h), mean, np.full((n, 1), h)], axis=1)
    return t, np.ascontiguousarray(d)


def _evaluate(d, theta, inv_sigma, active):
    """Per-sample whitened residuals (N, 6) and Jacobians (N, 6, p)."""
    act = tuple(bool(x) for x in active)
    n = len(d)
    r, j = _mapped(n, act)(theta, d.T, inv_sigma[:, None])
    p = sum(act)
    return np.asarray(r).T, np.asarray(j).reshape(6, n, p).transpose(1, 0, 2)


#: the regression's time-offset model is a second-order Taylor series in tau, good for a
#: fraction of the motion's time scale only; a cross-correlation of the two gyro records
#: gives the start (searched over +-COARSE_MAX_OFFSET_S) when it is trustworthy: its peak
#: correlation above COARSE_MIN_CORRELATION (a record with no rate variation, such as a
#: straight line in simulation, correlates its noise only and starts from zero instead).
COARSE_MAX_OFFSET_S = 0.3
COARSE_MIN_CORRELATION = 0.9


def _coarse_time_offset(master: MasterData, slave: ImuData) -> tuple[float, float]:
    """(tau0 s, peak correlation): the cross-correlation start of the time offset, 0 when
    the gyro records do not correlate well enough for it to mean anything."""
    from .timing import cross_correlation

    if master.imu is None:
        return 0.0, 0.0
    tau0, peak = cross_correlation(slave.t_s, slave.w_ib_b_radps, master.imu.t_s, master.imu.w_ib_b_radps,
                                   COARSE_MAX_OFFSET_S)
    return (tau0 if peak >= COARSE_MIN_CORRELATION else 0.0), peak


def _shifted(master: MasterData, tau_s: float) -> MasterData:
    """The master relabelled so that its sample of time t appears at t + tau_s: then
    w_m(t - tau_s) is read at the slave's stamp t."""
    nav = dataclasses.replace(master.nav, t_s=np.asarray(master.nav.t_s, float) + tau_s)
    imu = dataclasses.replace(master.imu, t_s=np.asarray(master.imu.t_s, float) + tau_s)
    return dataclasses.replace(master, nav=nav, imu=imu)


def estimate_imu(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """Slave biases by direct regression on the master IMU (method "imu").

    master: MasterData with .imu (body axes, same sample meaning as the slave). slave:
    ImuData (uniform epochs). Noise: densities vrw_mps_rts (m/s/sqrt(s)), arw_rad_rts
    (rad/sqrt(s)), per-sample stds, or a grade; none given: estimated from the residuals
    (per axis, a second pass). Optional unknowns: estimate_misalignment (mu rad),
    estimate_lever_arm (r m, master to slave, body axes), estimate_time_offset (tau s,
    slave stamp minus true time). Returns an EstimateResult with the Cramer-Rao sigma,
    observable flags and the growing-window series every update_interval_s s. settings:
    the fields of aligner.settings.ImuSettings, validated there.
    """
    from .fisher import analyse
    from .settings import ImuSettings

    cfg = ImuSettings.from_kwargs(**settings)
    grade, vrw_mps_rts, arw_rad_rts = cfg.grade, cfg.vrw_mps_rts, cfg.arw_rad_rts
    noise_std_acc_mps2, noise_std_gyro_radps = cfg.noise_std_acc_mps2, cfg.noise_std_gyro_radps
    estimate_misalignment, estimate_lever_arm = cfg.estimate_misalignment, cfg.estimate_lever_arm
    estimate_time_offset, update_interval_s, max_iter = cfg.estimate_time_offset, cfg.update_interval_s, cfg.max_iter
    tau0, tau0_corr = (_coarse_time_offset(master, slave) if estimate_time_offset else (0.0, None))
    if tau0 != 0.0:
        master = _shifted(master, tau0)
    t, d = _data(master, slave)
    rate = 1.0 / float(np.mean(np.diff(t)))
    n_acc, n_gyro = noise_densities(grade, rate, vrw_mps_rts=vrw_mps_rts, arw_rad_rts=arw_rad_rts,
                                    noise_std_acc_mps2=noise_std_acc_mps2,
                                    noise_std_gyro_radps=noise_std_gyro_radps)
    noise_source = "given" if grade is None or vrw_mps_rts is not None else f"grade {grade}"
    active = active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset)
    names = [n for n, on in zip(PARAM_NAMES, active) if on]
    estimated = n_acc is None or n_gyro is None
    sig = np.r_[n_gyro if n_gyro is not None else np.ones(3), n_acc if n_acc is not None else np.ones(3)]
    sig = sig * math.sqrt(rate)
    theta = np.zeros(N_THETA)
    noise_rounds = 0
    for noise_rounds in range(1, (NOISE_ROUNDS if estimated else 1) + 1):
        for _ in range(max_iter):
            r, j = _evaluate(d, theta, 1.0 / sig, active)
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
        r, _ = _evaluate(d, theta, 1.0 / sig, active)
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
    if estimated:
        noise_source = (f"estimated from the regression residuals at the fit: robust (median absolute "
                        f"deviation) per axis, fit and noise iterated to {NOISE_TOLERANCE:.1%} "
                        f"({noise_rounds} rounds)")
    r, j = _evaluate(d, theta, 1.0 / sig, active)
    h = np.einsum("nia,nib->ab", j, j)
    obs = analyse(h, names)
    val, sg, ok = full_vectors(theta, obs, active)
    # growing-window series: cumulative normal equations linearised at the final theta
    per = max(1, int(round(update_interval_s * rate)))
    ends = list(range(per, len(t) + 1, per))
    if ends[-1] != len(t):
        ends.append(len(t))
    hk = np.cumsum(np.einsum("nia,nib->nab", j, j), axis=0)
    gk = np.cumsum(np.einsum("nia,ni->na", j, r) + np.einsum("nab,b->na", np.einsum("nia,nib->nab", j, j),
                                                                  theta[active]), axis=0)
    rows_v, rows_s = [], []
    for e in ends:
        o = analyse(hk[e - 1], names)
        th = np.zeros(N_THETA)
        th[active] = o.pinv @ gk[e - 1]
        v, s, _ = full_vectors(th, o, active)
        rows_v.append(v)
        rows_s.append(s)
    rows_v[-1], rows_s[-1] = val, sg
    rows_v, rows_s = np.array(rows_v), np.array(rows_s)
    series = {C.TIME: t[np.array(ends) - 1]}
    for i, name in enumerate(C.SERIES_BIAS):
        series[name] = rows_v[:, i]
        series["sigma_" + name] = rows_s[:, i]
    observable, kw = result_unknowns(val, sg, ok, estimate_misalignment, estimate_lever_arm,
                                     estimate_time_offset, time_offset_start_s=tau0)
    dof = r.size - int(obs.observable.sum())
    settings = dict(grade=grade, vrw_mps_rts=sig[3:] / math.sqrt(rate), arw_rad_rts=sig[:3] / math.sqrt(rate),
                    estimate_misalignment=bool(estimate_misalignment), estimate_lever_arm=bool(estimate_lever_arm),
                    estimate_time_offset=bool(estimate_time_offset), update_interval_s=update_interval_s,
                    imu_samples=slave.samples)
    extra = dict(unknowns=names, unobservable_combinations=obs.combinations, noise_source=noise_source,
                 chi2_per_dof=float(np.sum(r * r) / max(dof, 1)),
                 sigma_note="sqrt(diag((J^T J)^-1)) of the per-sample whitened residuals: the Cramer-Rao bound",
                 condition_index_threshold=obs.threshold, t_start_s=float(t[0]), t_end_s=float(t[-1]),
                 time_offset_start_s=tau0, time_offset_start_correlation=tau0_corr)
    from .consistency import MAD_EFFICIENCY, check, residual_blocks_statistic
    from .windowed import RESIDUAL_REMEDY

    what = f"the noise densities ({noise_source})"
    if estimated:      # the level is the residuals' own (MADs): test their whiteness over the record
        consistency = check(*residual_blocks_statistic(r, int(obs.observable.sum())),
                            "residual_block_chi2_per_dof", what, RESIDUAL_REMEDY,
                            dof_noise=MAD_EFFICIENCY * r.size)
    else:
            consistency = check(float(np.sum(r * r) / max(dof, 1)), dof, "residual_chi2_per_dof", what, RESIDUAL_REMEDY)
    return build_result(
        "imu", bias_acc_mps2=val[SLICES["b_a"]], bias_gyro_radps=val[SLICES["b_g"]],
        sigma_bias_acc_mps2=sg[SLICES["b_a"]], sigma_bias_gyro_radps=sg[SLICES["b_g"]],
        observable=observable, settings=settings, series=series, extra=extra, consistency=consistency, **kw)
