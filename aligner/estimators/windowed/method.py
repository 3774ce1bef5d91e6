"""The windowed method: estimate_windowed, estimate_segment, the open-loop pass and the causal bootstrap.

estimate_windowed (method "windowed", aligner.estimators.registry) conditions the
record and cuts it into segments (aligner.estimators.segments), estimate_segment fits one:
an open-loop pass (prepare, the noise, a batch, growing or sliding window, the flexure
nuisance, the result), or the causal bootstrap for biases so large that the open-loop
slave INS runs away. Design: docs/methods/windowed.md.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ...core import columns as C
from ...core.data import ImuData, MasterData
from ...core.errors import InsRunawayError
from ...core.grades import noise_densities
from ...core.samples import is_uniform
from ...core.settings import WindowedSettings
from ...results.result import EstimateResult, build_result
from ..segments import SegmentEstimate, matrix_to_sym
from .data import prepare
from .fit import fit
from .flexure import flexure_covariance
from .model import N_THETA, PARAM_NAMES, SLICES
from .noise import NOISE_TOLERANCE, block_consistency, residuals_and_jacobian
from .solve import active_mask, full_vectors, full_vectors_many, need_kinematics, result_unknowns
from .windows import GrowingWindow, SlidingWindow, series_at_point, update_ends

#: first span of the bootstrap (s): short enough that an open-loop MEMS slave (20 deg/s
#: gyro bias) turns less than 1 rad in it, long enough to resolve its biases well.
BOOTSTRAP_FIRST_S = 2.0

#: the optional unknowns: aligner.estimators.segments name, windowed SLICES key, settings flag
_OPTIONAL = (("misalignment", "mu", "estimate_misalignment"), ("lever_arm", "r", "estimate_lever_arm"),
             ("time_offset", "tau", "estimate_time_offset"))
#: (the axis matrices, axis_matrix_acc / axis_matrix_gyro, are added by estimate_segment
#: whenever estimate_scale_factor or estimate_axis_misalignment is set)


@dataclass
class _Fit:
    """What a pass leaves besides its EstimateResult: h (N_THETA, N_THETA) the Gauss-Newton normal
    matrix J^T J at the solution (whitened; zero for inactive unknowns), obs the
    Observability of the active unknowns, active (N_THETA,) bool."""

    h: np.ndarray
    obs: object
    active: np.ndarray
    #: (p, p) covariance of the active unknowns: obs.pinv, or the flexure-robust one
    cov: np.ndarray | None = None
    #: the covariance is not the inverse of h (the flexure nuisance): information = cov^-1
    robust: bool = False

    def __post_init__(self):
        if self.cov is None:
            self.cov = self.obs.pinv


def estimate_windowed(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """Windowed least-squares estimate of the slave biases (method "windowed").

    settings: the fields of aligner.core.settings.WindowedSettings (validated there). The
    record is conditioned and cut into gap-free segments by aligner.estimators.segments.estimate,
    which runs :func:`estimate_segment` on each and combines them; a record of one
    segment gives that segment's result.
    """
    from ..segments import estimate

    return estimate(master, slave, WindowedSettings.from_kwargs(**settings), estimate_segment, method="windowed")


def estimate_segment(master: MasterData, slave: ImuData, settings, prior=None):
    """The windowed estimate on ONE gap-free segment -> aligner.estimators.segments.SegmentEstimate.

    master, slave: one segment (steps may differ: jitter, bridged drop-outs; the slave may
    carry bridged flags). settings: an aligner.core.settings.WindowedSettings. prior: the
    aligner.estimators.segments.Combined estimate of the segments before, or None. Its biases,
    where observable, are subtracted from the slave samples before the fit and added
    back after (constant biases subtract exactly: the segment's estimate and information
    are its own data's, the prior only moves the slave INS's linearisation point near
    the truth, so a MEMS segment after the first needs no bootstrap).

    bootstrap_s: None/0 -- one open-loop pass (the slave INS integrates the raw slave IMU
    over the whole segment); a number T0 (s) -- a causal bootstrap for biases so large
    that the open-loop slave INS runs away (MEMS): pass j solves on [t0, t0 + T0 2^j] (the
    last pass on the whole segment) with the slave IMU corrected by the bias estimate of
    pass j - 1, which used only data before the pass's own new span (where that pass left
    a bias unobservable, as the axis matrices or mu do on a short span, by a biases-only
    fit of the same span: :func:`bootstrap_correction`); the estimate series takes
    each pass's rows on its new span only, so every series value uses data up to its own
    time alone (in its normal equations; their linearisation point and the estimated
    noise densities are the pass's, from its span: windows.series_at_point). The corrections are exact (constant biases subtract from the samples), so
    the final sigma is the last pass's. "auto" (default): open loop, and the bootstrap
    with T0 = BOOTSTRAP_FIRST_S when the open-loop misalignment reaches the limit of the
    log map.

    Returns x (n,) the unknowns of aligner.estimators.segments.UNKNOWNS estimated (biases, then
    misalignment, lever arm, time offset when their flags are set; NaN where
    unobservable), information (n, n): the Gauss-Newton normal matrix J^T J of the
    whitened step increments at the solution (the Fisher information, SI units) when
    every unknown is observable; otherwise the inverse of the reported covariance of the
    observable ones (the information left for them once the unobservable directions are
    marginalised out) with zero rows and columns for the unobservable ones. observable
    (n,), result: the segment's EstimateResult.
    """
    s = settings
    # series_step_s, when set and coarser, coarsens the series' update interval
    step = s.series_step_s
    series_interval_s = float(step) if step is not None and step > s.update_interval_s else None
    corr_a, corr_g = np.zeros(3), np.zeros(3)
    if prior is not None:
        px, pobs = np.asarray(prior.x, dtype=float), np.asarray(prior.observable, dtype=bool)
        corr_a = np.where(pobs[0:3] & np.isfinite(px[0:3]), px[0:3], 0.0)
        corr_g = np.where(pobs[3:6] & np.isfinite(px[3:6]), px[3:6], 0.0)
    res, info = _windowed_pass(master, slave, s, series_interval_s, corr_a, corr_g)
    unknowns = ["bias_acc", "bias_gyro"] + [name for name, _, flag in _OPTIONAL if getattr(s, flag)]
    x = [res.bias_acc_mps2, res.bias_gyro_radps]
    if s.estimate_misalignment:
        x.append(res.misalignment_rad)
    if s.estimate_lever_arm:
        x.append(res.lever_arm_m)
    if s.estimate_time_offset:
        x.append([res.time_offset_s])
    # the axis matrices: all six entries of each whenever either flag is set (the entries
    # not estimated, inactive, carry zero information and are flagged unobservable)
    a = info.active.copy()
    if s.estimate_scale_factor or s.estimate_axis_misalignment:
        unknowns += ["axis_matrix_acc", "axis_matrix_gyro"]
        x += [matrix_to_sym(res.axis_matrix_acc), matrix_to_sym(res.axis_matrix_gyro)]
        a[SLICES["M_a"].start:] = True
    x_all = np.concatenate([np.asarray(v, dtype=float).reshape(-1) for v in x])
    ok_active = np.asarray(info.obs.observable, dtype=bool)
    ok_full = np.zeros(N_THETA, dtype=bool)
    ok_full[info.active] = ok_active
    h = info.h[np.ix_(a, a)]
    ok = ok_full[a]
    if ok.all() and not info.robust:
        information = 0.5 * (h + h.T)
    else:
        information = np.zeros_like(h)
        k = np.flatnonzero(ok)
        # the observable ones' place among the active unknowns (pinv's index)
        k_act = np.flatnonzero(ok_active)
        if k.size:
            cov = info.cov[np.ix_(k_act, k_act)]
            d = np.sqrt(np.diag(cov))
            inv = np.linalg.inv(cov / np.outer(d, d)) / np.outer(d, d)   # scaled: mixed units
            information[np.ix_(k, k)] = 0.5 * (inv + inv.T)
    return SegmentEstimate(unknowns=tuple(unknowns), x=np.where(ok, x_all, np.nan), information=information,
                           observable=ok, result=res)


def _windowed_pass(master, slave, s, series_interval_s, corr_a, corr_g):
    """(EstimateResult, _Fit) of one segment with the WindowedSettings s: open loop, or
    the bootstrap (see :func:`estimate_segment`), on the slave corrected by (corr_a,
    corr_g) (added back)."""
    bootstrap_s = s.bootstrap_s
    if bootstrap_s == "auto":
        try:
            return _corrected(master, slave, s, series_interval_s, corr_a, corr_g)
        except InsRunawayError as exc:
            if exc.check != "misalignment":
                raise
            runaway = exc
        try:
            return _bootstrapped(master, slave, BOOTSTRAP_FIRST_S, s, series_interval_s, corr_a, corr_g)
        except (ValueError, RuntimeError) as exc:
            # the bootstrap could not recover the runaway (a first span too short for a
            # low rate, a vertical channel that no bias correction holds): the runaway is
            # what the user hears, with its remedy (aligner.estimators.breakdown)
            raise InsRunawayError(f"{runaway.detail} (the bootstrap from {BOOTSTRAP_FIRST_S:g}-s spans could "
                                  f"not recover it: {exc})", runaway.check, runaway.t0_s, runaway.t1_s) from exc
    if not bootstrap_s:
        return _corrected(master, slave, s, series_interval_s, corr_a, corr_g)
    return _bootstrapped(master, slave, float(bootstrap_s), s, series_interval_s, corr_a, corr_g)


def _corrected(master, slave, s, series_interval_s, corr_a, corr_g):
    """One open-loop pass on the slave IMU minus (corr_a, corr_g), the biases added back."""
    if not (np.any(corr_a) or np.any(corr_g)):
        return _open_loop(master, slave, s, series_interval_s)
    sub = dataclasses.replace(slave, f_b_mps2=np.asarray(slave.f_b_mps2) - corr_a,
                              w_ib_b_radps=np.asarray(slave.w_ib_b_radps) - corr_g)
    res, info = _open_loop(master, sub, s, series_interval_s)
    return _add_correction(res, corr_a, corr_g), info


def _add_correction(res: EstimateResult, corr_a, corr_g) -> EstimateResult:
    series = dict(res.series)
    for j, name in enumerate(C.SERIES_BIAS):
        series[name] = series[name] + (corr_a if j < 3 else corr_g)[j % 3]
    extra = dict(res.extra, prior_correction=dict(acc_mps2=np.asarray(corr_a).tolist(),
                                                  gyro_radps=np.asarray(corr_g).tolist()))
    return dataclasses.replace(res, bias_acc_mps2=res.bias_acc_mps2 + corr_a,
                               bias_gyro_radps=res.bias_gyro_radps + corr_g, series=series, extra=extra)


def estimate_open_loop(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """One open-loop pass (bootstrap_s=0): the fields of aligner.core.settings.WindowedSettings."""
    return estimate_windowed(master, slave, **{**settings, "bootstrap_s": 0})


def bootstrap_correction(master: MasterData, slave: ImuData, settings, res: EstimateResult,
                         series_interval_s: float | None = None):
    """(acc m/s^2 (3,), gyro rad/s (3,), axes): what a bootstrap pass adds to the slave
    IMU's correction for the next, longer pass, from its estimate res on `slave` (the span,
    already corrected): its biases where res flags them observable; where it does not,
    the biases of a fit with the biases alone (batch window, no optional unknowns, no
    flexure nuisance, res's noise densities) on the same span, and `axes` names them
    ("b_g_x" ...; [] if none). settings: the pass's WindowedSettings; series_interval_s:
    its series' step when coarser (aligner.estimators.windowed.estimate_segment).

    Why: on a span of a few seconds the signals the optional unknowns multiply (the
    specific force and rate for M_a, M_g and mu) barely vary, so their terms are
    collinear with the biases and res leaves the biases unobservable (NaN). Taking
    nothing for them left a consumer slave (a 20 deg/s gyro bias) uncorrected on the
    doubled span, and its INS turned past the log map's limit. The biases-only fit
    determines what the span does fix, the mean sensor error over it (the bias plus, for
    instance, M_g times the span's mean rate); that keeps the next pass's INS near the
    master, which is all the correction is for: the corrections subtract exactly, and
    the last pass, on the whole segment, estimates every unknown from its own data."""
    step_a = np.asarray(res.bias_acc_mps2, dtype=float)
    step_g = np.asarray(res.bias_gyro_radps, dtype=float)
    bad_a, bad_g = ~np.isfinite(step_a), ~np.isfinite(step_g)
    if not (bad_a.any() or bad_g.any()):
        return step_a, step_g, []
    # the pass's own noise densities (given, or estimated at its full-model fit): no
    # noise rounds of its own, and the same weights
    only = dataclasses.replace(settings, window="batch", estimate_misalignment=False, estimate_lever_arm=False,
                               estimate_time_offset=False, estimate_scale_factor=False,
                               estimate_axis_misalignment=False, flexure="none",
                               vrw_mps_rts=res.settings["vrw_mps_rts"], arw_rad_rts=res.settings["arw_rad_rts"])
    rough, _ = _open_loop(master, slave, only, series_interval_s)
    step_a = np.where(bad_a, np.nan_to_num(rough.bias_acc_mps2), step_a)
    step_g = np.where(bad_g, np.nan_to_num(rough.bias_gyro_radps), step_g)
    axes = [f"b_a_{a}" for a, b in zip("xyz", bad_a) if b] + [f"b_g_{a}" for a, b in zip("xyz", bad_g) if b]
    return step_a, step_g, axes


def _bootstrapped(master: MasterData, slave: ImuData, first_s: float, settings, series_interval_s=None,
                  corr_a=None, corr_g=None):
    if not first_s > 0:
        raise ValueError(f"bootstrap_s must be > 0 s, got {first_s}")
    t = np.asarray(slave.t_s, dtype=float)
    total = t[-1] - t[0]
    spans = []
    span = first_s
    while span < total:
        spans.append(span)
        span *= 2
    spans.append(total)
    corr_a = np.zeros(3) if corr_a is None else np.asarray(corr_a, dtype=float).copy()
    corr_g = np.zeros(3) if corr_g is None else np.asarray(corr_g, dtype=float).copy()
    pieces, passes = [], []
    done = -np.inf
    res = info = None
    for span in spans:
        n = int(np.searchsorted(t, t[0] + span, side="right"))
        sub = slave.subset(slice(0, n))
        sub = dataclasses.replace(sub, f_b_mps2=sub.f_b_mps2 - corr_a, w_ib_b_radps=sub.w_ib_b_radps - corr_g)
        res, info = _open_loop(master, sub, settings, series_interval_s)
        ser = res.series
        keep = ser[C.TIME] > done
        piece = {C.TIME: ser[C.TIME][keep]}
        for j, name in enumerate(C.SERIES_BIAS):
            piece[name] = ser[name][keep] + (corr_a if j < 3 else corr_g)[j % 3]
            piece["sigma_" + name] = ser["sigma_" + name][keep]
        pieces.append(piece)
        passes.append(dict(span_s=float(span), correction_acc_mps2=corr_a.tolist(),
                           correction_gyro_radps=corr_g.tolist()))
        done = ser[C.TIME][-1]
        if span == spans[-1]:
            break
        # next correction: this pass's bias estimate, and where the pass leaves a bias
        # unobservable, the span's mean sensor error (bootstrap_correction)
        step_a, step_g, rough = bootstrap_correction(master, sub, settings, res, series_interval_s)
        if rough:
            passes[-1]["next_correction_from_biases_only"] = rough
        corr_a = corr_a + step_a
        corr_g = corr_g + step_g
    last = passes[-1]
    assert res is not None, "spans ends with the whole segment: at least one pass"
    series = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    extra = dict(res.extra)
    extra["bootstrap"] = dict(first_s=first_s, passes=passes,
                              note="causal bootstrap: each pass corrects the slave IMU by the previous "
                                   "pass's bias estimate (next_correction_from_biases_only: the biases that "
                                   "pass left unobservable, taken from a biases-only fit of its span); the "
                                   "series keeps each pass's rows on its new span")
    return dataclasses.replace(
        res, bias_acc_mps2=res.bias_acc_mps2 + np.asarray(last["correction_acc_mps2"]),
        bias_gyro_radps=res.bias_gyro_radps + np.asarray(last["correction_gyro_radps"]),
        series=series, settings=dict(res.settings, bootstrap_s=first_s), extra=extra), info


def _open_loop(master: MasterData, slave: ImuData, s, series_interval_s: float | None = None):
    """Windowed least-squares estimate of the slave biases on one segment: (EstimateResult, _Fit).

    s: the aligner.core.settings.WindowedSettings (its record settings, gaps and segments, are
    aligner.estimators.segments'; bootstrap_s is estimate_segment's). Its fields used here:

    master, slave: MasterData, ImuData (slave epochs at any steps; the master is resampled
    to them). window: "batch" (the fit over everything: aligner.estimators.windowed.fit),
    "growing" (an estimate every update_interval_s s from the data up to it, linearised
    at that fit's last point: aligner.estimators.windowed.windows.series_at_point; the
    final estimate is the fit's) or "sliding" (the last window_s s; the final estimate
    is the last window's).
    Noise: vrw_mps_rts (m/s/sqrt(s)), arw_rad_rts (rad/sqrt(s)) or per-sample stds
    noise_std_acc_mps2, noise_std_gyro_radps, or a grade of aligner.core.grades.GRADES; with none,
    the densities are estimated from the record. estimate_misalignment (mu, rad),
    estimate_lever_arm (r, m, master to slave, body axes), estimate_time_offset (tau, s,
    slave stamp minus true time), estimate_scale_factor (the diagonals of M_a, M_g),
    estimate_axis_misalignment (their off-diagonals): optional unknowns. flexure, flexure_*:
    the flexure nuisance (docs/methods/windowed.md, "Flexure"). series_interval_s: the series' step
    when coarser than update_interval_s (the record's series_step_s): the growing and
    sliding windows then solve only at the series' epochs.

    Every setting is given (aligner.core.settings.WindowedSettings holds the defaults and
    checks them). Returns an EstimateResult with sigma = sqrt(diag (J^T W J)^-1) (the Cramer-Rao bound
    of the window), observable flags from aligner.evaluation.observability (unobservable axes NaN),
    the series of estimates and sigmas at every update, and in extra the unobservable
    combinations, the noise used, the final chi-square per degree of freedom and
    (series_optional) the series of the optional unknowns with their sigmas.
    """
    window, window_s, update_interval_s, grade = s.window, s.window_s, s.update_interval_s, s.grade
    vrw_mps_rts, arw_rad_rts = s.vrw_mps_rts, s.arw_rad_rts
    noise_std_acc_mps2, noise_std_gyro_radps = s.noise_std_acc_mps2, s.noise_std_gyro_radps
    estimate_misalignment, estimate_lever_arm = s.estimate_misalignment, s.estimate_lever_arm
    estimate_time_offset, max_iter, gravity = s.estimate_time_offset, s.max_iter, s.gravity
    estimate_scale_factor, estimate_axis_misalignment = s.estimate_scale_factor, s.estimate_axis_misalignment
    flexure, flexure_freq_hz = s.flexure, s.flexure_freq_hz
    flexure_damping, flexure_sigma_rad = s.flexure_damping, s.flexure_sigma_rad
    t = np.asarray(slave.t_s, dtype=float)
    rate = 1.0 / float(np.median(np.diff(t)))
    n_acc, n_gyro = noise_densities(grade, rate, vrw_mps_rts=vrw_mps_rts, arw_rad_rts=arw_rad_rts,
                                    noise_std_acc_mps2=noise_std_acc_mps2,
                                    noise_std_gyro_radps=noise_std_gyro_radps)
    active = active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset,
                         estimate_scale_factor, estimate_axis_misalignment)
    # densities estimated: by fit, from its own first pass (prepare's unit ones unused)
    estimated = n_acc is None and n_gyro is None
    data = prepare(master, slave, n_acc=np.ones(3) if estimated else n_acc, n_gyro=np.ones(3) if estimated else n_gyro,
                   need_kinematics=need_kinematics(active) or flexure != "none",
                   noise_source="grade " + grade if grade and vrw_mps_rts is None else "given", gravity=gravity)
    n_steps = len(data.dt_s)
    interval = max(update_interval_s, series_interval_s or 0.0)
    per = max(1, int(round(interval * rate)))
    ends = update_ends(data.t_s, interval, per)
    rows = []
    # the batch fit every window starts from (with the noise estimated: fit and noise
    # iterated together); the growing window's series is made from its last pass
    fitted = fit(data, active, max_iter, estimate_noise=estimated, keep_steps=window != "sliding")
    noise_rounds = fitted.rounds
    if estimated:
        # the noise from the residuals at the converged fit, not at theta = 0
        data.noise_source = (f"estimated from the record: robust block sums of the step residuals at the "
                             f"fit, fit and noise iterated to {NOISE_TOLERANCE:.0%} ({noise_rounds} rounds)")
    theta, obs, h_fit = fitted.theta, fitted.obs, fitted.h
    # the final fit's whitened residuals and (noise estimated) Jacobian: the consistency's
    r_all, j_all = fitted.residuals, fitted.j_lin
    if window == "growing":
        assert fitted.r_lin is not None and fitted.j_lin is not None, "fit keeps the steps for the growing window"
        fits = series_at_point(fitted.r_lin, fitted.j_lin, fitted.theta_lin, active, ends)
        if fits is not None:
            fits = fits.with_last(theta, obs)     # the same normal equations, the fit's own sums
        else:
            # a solution far (RELINEARISE_SIGMA) from the fit's point: the window grown
            # from the fit, re-linearised as it moves, then a Gauss-Newton run to the end
            est = GrowingWindow(data, active, theta0=fitted.theta)
            fits = est.update_many(ends, max(per, int(round(rate))))
            theta = est.finish(max_iter)
            assert est.obs is not None, "finish solves"
            obs, h_fit = est.obs, est.h.copy()
            r_all, j_all = residuals_and_jacobian(data, theta, active)
            fits[-1] = (theta, obs)
        vals_k, sigs_k, oks_k = full_vectors_many(fits, active)
        rows = list(zip(data.t_s[ends], vals_k, sigs_k, oks_k))
    elif window == "sliding":
        est = SlidingWindow(data, active, max(1, int(round(window_s * rate))))  # type: ignore[assignment]  # both windows give theta, obs, h
        for k in ends:
            th = est.update(k)
            rows.append((data.t_s[k],) + full_vectors(th, est.obs, active))
        assert est.obs is not None, "update_ends gives at least one epoch"
        theta, obs, h_fit = est.theta, est.obs, est.h.copy()
        r_all, j_all = residuals_and_jacobian(data, theta, active)
    val, sig, ok = full_vectors(theta, obs, active)
    cov_fit = obs.pinv
    flex = {}
    if flexure != "none":
        cov_fit, lags = flexure_covariance(data, theta, active, h_fit[np.ix_(active, active)], obs.pinv,
                                           flexure_freq_hz, flexure_damping, flexure_sigma_rad)
        robust = np.sqrt(np.maximum(np.diag(cov_fit), 0.0))
        ratio = np.ones(N_THETA)
        idx = np.flatnonzero(active)
        white = np.where(obs.observable, obs.sigma, np.nan)
        ratio[idx] = np.where(obs.observable, robust / white, 1.0)
        sig = np.where(ok, ratio * sig, np.nan)
        # the series' sigmas scaled by the final ratio (robust over white) per unknown
        rows = [(t_, v_, np.where(o_, s_ * ratio, np.nan), o_) for t_, v_, s_, o_ in rows]
        flex = dict(flexure=dict(model=flexure, freq_hz=flexure_freq_hz, damping=flexure_damping, lags=lags,
                                 sigma_ratio=dict(zip([n for n, on in zip(PARAM_NAMES, active) if on],
                                                      [float(x) for x in ratio[idx]])),
                                 sigma_rad=flexure_sigma_rad,
                                 note="sigma from the sandwich P (H + S_flexure) P: the white model's fit with "
                                      "the flexure's coloured residuals in its covariance (aligner.estimators.windowed, "
                                      "Flexure); the series' sigmas scaled by the final ratio"))
    if not rows:
        rows = [(data.t_s[n_steps], val, sig, ok)]
    series = {C.TIME: np.array([r[0] for r in rows])}
    vals = np.array([r[1] for r in rows])
    sigs = np.array([r[2] for r in rows])
    for j, name in enumerate(C.SERIES_BIAS):
        series[name] = vals[:, j]
        series["sigma_" + name] = sigs[:, j]
    # chi-square of the final fit; with the noise estimated, the consistency statistic
    # takes the fit's share out with its Jacobian, evaluated in the same pass
    dof = r_all.size - int(obs.observable.sum())
    names = [n for n, on in zip(PARAM_NAMES, active) if on]
    consistency = block_consistency(r_all, int(obs.observable.sum()), data.noise_source,
                                    estimated=estimated,
                                    weights=None if is_uniform(data.t_s) and data.step_variance is None
                                    else data.step_weight(),
                                    fit=(j_all, obs.pinv) if estimated else None)
    settings = dict(window=window, window_s=window_s, update_interval_s=update_interval_s, grade=grade,
                    vrw_mps_rts=data.n_acc, arw_rad_rts=data.n_gyro,
                    estimate_misalignment=bool(estimate_misalignment), estimate_lever_arm=bool(estimate_lever_arm),
                    estimate_time_offset=bool(estimate_time_offset), imu_samples=slave.samples)
    if estimate_scale_factor or estimate_axis_misalignment:
        settings.update(estimate_scale_factor=bool(estimate_scale_factor),
                        estimate_axis_misalignment=bool(estimate_axis_misalignment))
    observable, kw = result_unknowns(val, sig, ok, estimate_misalignment, estimate_lever_arm,
                                     estimate_time_offset, estimate_scale_factor=estimate_scale_factor,
                                     estimate_axis_misalignment=estimate_axis_misalignment)
    opt = {}
    for key, sl, flag in (("misalignment_rad", SLICES["mu"], estimate_misalignment),
                          ("lever_arm_m", SLICES["r"], estimate_lever_arm),
                          ("time_offset_s", SLICES["tau"], estimate_time_offset),
                          ("axis_matrix_acc", SLICES["M_a"], estimate_scale_factor or estimate_axis_misalignment),
                          ("axis_matrix_gyro", SLICES["M_g"], estimate_scale_factor or estimate_axis_misalignment)):
        if flag:
            opt[key] = vals[:, sl]
            opt["sigma_" + key] = sigs[:, sl]
    if opt:
        opt[C.TIME] = series[C.TIME]
    extra = dict(
        unknowns=names, unobservable_combinations=obs.combinations,
        series_optional=opt,
        noise_source=data.noise_source, chi2_per_dof=float(np.sum(r_all * r_all) / max(dof, 1)),
        sigma_note="sqrt(diag((J^T W J)^-1)) of the whitened step increments: the Cramer-Rao bound of the window",
        t_start_s=float(data.t_s[0]), t_end_s=float(data.t_s[-1]),
        condition_index_threshold=obs.threshold, **flex,
    )
    res = build_result(
        "windowed", bias_acc_mps2=val[SLICES["b_a"]], bias_gyro_radps=val[SLICES["b_g"]],
        sigma_bias_acc_mps2=sig[SLICES["b_a"]], sigma_bias_gyro_radps=sig[SLICES["b_g"]],
        observable=observable, settings=settings, series=series, extra=extra, consistency=consistency, **kw)
    return res, _Fit(h=h_fit, obs=obs, active=active, cov=cov_fit, robust=flexure != "none")
