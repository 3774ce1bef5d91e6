"""The Kalman method (method "kalman", the reference): the filter's run as an EstimateResult with its observability and consistency (kalman_align), segments estimated in sequence, and aligner.estimate's entry (estimate_kalman).

    res = aligner.estimate(master, slave, method="kalman", measurements="velocity+attitude")
    res = kalman_align(master, slave, KalmanSettings(...))        # the same, plain function

The filter is aligner.estimators.kalman.filter.run, the noise measured from the record
aligner.estimators.kalman.noise; the design docs/methods/kalman.md.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ...core import columns as C
from ...core.data import ImuData, MasterData
from ...core.settings import KalmanSettings
from ...diagnostics.consistency import check, innovation_blocks_statistic
from ...generated import kalman_state as S
from ...generated.kalman_state import B_A, B_G, DP, DV, EPS, LEVER, M_A, M_G, MU, THETA
from ...records.gaps import BRIDGED_VARIANCE_FACTOR
from ...results.result import build_result
from ..segments import SYM_ORDER, SegmentEstimate, sym_to_matrix
from .filter import KalmanStart, run
from .model import extended, flexure_model
from .noise import (
    FLEXURE_NOISE_NOTE,
    MEASUREMENT_DIFFERENCE_ORDER,
    MEASUREMENT_NOISE_FLOOR,
    MEASUREMENT_NOISE_NAMES,
    NO_GRADE_NEEDS,
    NOISE_PASS_FEEDBACK_S,
    PRIOR_FACTOR,
    PRIOR_SPAN_S,
    fill_measurement_noise,
    noise_from_record,
    record_flexure,
)

#: axis names of the full state's entries, for the result's unobservable directions
STATE_AXIS_NAMES = tuple(f"{block}_{axis}" for block, sl in (("eps", EPS), ("dv", DV), ("dp", DP), ("b_acc", B_A),
                                                            ("b_gyro", B_G), ("mu", MU), ("r", LEVER))
                         for axis in "xyz"[:sl.stop - sl.start]) + tuple(
    f"{block}_{e}" for block in ("m_acc", "m_gyro") for e in ("xx", "yy", "zz", "xy", "xz", "yz")) + tuple(
    f"{block}_{axis}" for block in ("theta", "theta_dot") for axis in "xyz")
SIGMA_NOTE = ("sigma: square root of the diagonal of the filter's covariance P (Joseph-form "
              "updates); it is as good as the noise model: the grade's (or the given) ARW/VRW, "
              "bias random walk and measurement sigmas. Lever arm, time offset, scale factors "
              "are not modelled.")


SIGMA_NOTE_EXT = ("sigma: square root of the diagonal of the filter's covariance P (Joseph-form "
                  "updates); it is as good as the noise model: the grade's (or the given) ARW/VRW, "
                  "bias random walk, measurement sigmas and, when estimated, the axis-matrix prior and "
                  "the flexure model (docs/sensor-model.md sections 5, 6). The time offset is not modelled.")


def axis_matrix_data_sigma(p_final, keep, prior, bias_prior: bool = True) -> np.ndarray:
    """The sigma (N_STATE,; inf elsewhere) each kept axis-matrix entry would have from the
    data alone: the unknowns' block of the final covariance (biases, mu, lever arm, M:
    constants, so its inverse is the prior information plus the data's, the navigation
    and flexure states marginalised) with the axis matrices' prior information taken
    out, the priors of the biases, mu and lever arm kept (they are the sensor's and the
    mounting's, not a regulariser). Entries of M whose signal is a constant (M f with f
    steady is a bias) are then undetermined whatever their prior does when two of them
    share a row (S1, f = (2, 0, -g) m/s^2: M_a xx and xz in row x), and their sigma is
    inf; alone in a row they are known as far as the bias prior goes (S2: M_a xz = b_x /
    g), unless bias_prior=False. prior: the settings' prior sigma of the
    kept states; a prior carried from earlier segments counts as data. bias_prior=False:
    the biases' prior information is taken out too, and the biases' data-only sigma is
    returned as well: an entry of M (or a bias) seen only as a bias (M f with f steady) is
    then undetermined, as the Cramer-Rao bound of the data (aligner.evaluation.observability) has it."""
    out = np.full(S.N_STATE, np.inf)
    keep = np.asarray(keep)
    u = np.flatnonzero((keep >= B_A.start) & (keep < THETA.start))
    is_m = keep[u] >= M_A.start
    if not is_m.any():
        return out
    d = np.asarray(prior, dtype=float)[u]
    ps = p_final[np.ix_(u, u)] / np.outer(d, d)
    info = np.linalg.inv(0.5 * (ps + ps.T))
    is_b = keep[u] < MU.start
    info[is_m, is_m] -= 1.0                 # the prior's information, in prior-scaled units
    if not bias_prior:
        info[is_b, is_b] -= 1.0
    w, v = np.linalg.eigh(0.5 * (info + info.T))
    # a direction the data leave undetermined has w ~ 0 (the rounding of the inverse,
    # ~1e-16 of the largest w times the conditioning, well below 1e-9 of it); an entry
    # with a share of its unit vector in those directions above 1e-6 (a component of
    # 1e-3: rounding leaves ~1e-8) is not determined, its variance infinite
    good = w > 1e-9 * max(float(w.max()), 1.0)
    var = (v[:, good] ** 2 / w[good]).sum(axis=1)
    var[(v[:, ~good] ** 2).sum(axis=1) > 1e-6] = np.inf
    sd = d * np.sqrt(var)
    out[keep[u[is_m]]] = sd[is_m]
    if not bias_prior:
        out[keep[u[is_b]]] = sd[is_b]
    return out


def _unobservable_directions(p_bias_scaled: np.ndarray, ratio: float, names) -> list:
    """Unit directions (in prior-normalised bias coordinates) whose posterior variance is
    still above ratio^2 of the prior: eigenvectors of the normalised bias covariance."""
    w, v = np.linalg.eigh(0.5 * (p_bias_scaled + p_bias_scaled.T))
    out = []
    for lam, vec in zip(w[::-1], v[:, ::-1].T):
        if lam <= ratio**2:
            break
        vec = vec * np.sign(vec[np.argmax(np.abs(vec))])
        out.append({"sigma_over_prior": float(math.sqrt(lam)),
                    "direction": {nm: float(c) for nm, c in zip(names, vec) if abs(c) > 1e-3}})
    return out


def kalman_align(master: MasterData, slave: ImuData, settings: KalmanSettings | dict | None = None,
                 noise_source: str | None = None, start_prior: KalmanStart | None = None,
                 noise_dof: float | None = None):
    """The Kalman filter as an aligner.results.result.EstimateResult (method "kalman").

    settings: KalmanSettings, a dict of its fields, or None (defaults). With no grade, the
    noise densities and the bias prior not given are measured from the record first
    (:func:`noise_from_record`); noise_source overrides the note of where the noise came
    from. start_prior: the unknown states' prior from earlier segments (:func:`run`).
    Returns the final
    biases (body axes; m/s^2, rad/s), their one-sigma, observable flags from the
    covariance, the series with sigma columns; with estimate_misalignment also mu
    (misalignment_rad, rad, body axes), with estimate_lever_arm the lever arm
    (lever_arm_m, m, body axes), each with its sigma. The KalmanOutput is attached as
    `.details` (not written to JSON).
    """
    s = KalmanSettings.of(settings)
    if noise_source is None:
        noise_source = "given" if s.grade is None else f"grade {s.grade}"
    # noise_dof: the degrees of freedom of process noise the settings carry from another
    # part of the same record (the first segment's, estimate_kalman): it was measured from
    # the record, so the check is the one of a measured noise (nis_consistency)
    rec, dof_noise = None, noise_dof
    need_q = s.grade is None and any(getattr(s, k) is None for k in NO_GRADE_NEEDS)
    if need_q:
        rec = noise_from_record(master, slave, s.measurement_rate_hz, flexure=record_flexure(s), ins=s.ins,
                                backend=s.backend)
    if need_q:
        assert rec is not None      # need_q: read from the record above
        unset = [k for k in NO_GRADE_NEEDS if getattr(s, k) is None]
        s = replace(s, **{k: getattr(rec, k) for k in unset})
        if "arw_rad_rts" in unset or "vrw_mps_rts" in unset:
            noise_source = ("estimated from the record: Allan variance of a differential first pass (feedback "
                            f"every {NOISE_PASS_FEEDBACK_S:g} s); bias prior {PRIOR_FACTOR:g} x what "
                            f"{PRIOR_SPAN_S:g} s of it says")
            if rec.flexure_removed:
                noise_source += FLEXURE_NOISE_NOTE
            dof_noise = rec.dof_noise
    r_given = [k for k in MEASUREMENT_NOISE_NAMES if getattr(s, k) is not None]
    s = fill_measurement_noise(s, master, slave, rec)
    measurement_source = ("given" if len(r_given) == len(MEASUREMENT_NOISE_NAMES) else
                          f"measured from the record (order-{MEASUREMENT_DIFFERENCE_ORDER} differences of a "
                          "differential pass's slave-minus-master errors at the measurement interval, the slave's own "
                          "noise taken out; floored at "
                          f"{MEASUREMENT_NOISE_FLOOR:g} of it)" + (f"; given: {', '.join(r_given)}" if r_given else ""))
    out = run(master, slave, s, start_prior)
    prior = out.prior_sigma
    keep = out.state_index
    # the biases (the base states are the first N_BASE of the reduced state too), their
    # prior and the flags
    bias = slice(B_A.start, B_G.stop)
    final_a, final_g = out.bias_acc_mps2[-1], out.bias_gyro_radps[-1]
    fsig_a, fsig_g = out.sigma_bias_acc_mps2[-1], out.sigma_bias_gyro_radps[-1]
    obs_a = fsig_a <= s.observable_ratio * prior[B_A]
    obs_g = fsig_g <= s.observable_ratio * prior[B_G]
    series = {C.TIME: out.t_s}
    # the series columns: acc x, y, z then gyro x, y, z (aligner.core.columns)
    series.update(zip(C.SERIES_BIAS, np.hstack([out.bias_acc_mps2, out.bias_gyro_radps]).T))
    series.update(zip(C.SERIES_SIGMA, np.hstack([out.sigma_bias_acc_mps2, out.sigma_bias_gyro_radps]).T))
    names = [STATE_AXIS_NAMES[i] for i in keep[bias.start:]]
    sl = slice(bias.start, len(keep))
    p_norm = out.P_final[sl, sl] / np.outer(prior[sl], prior[sl])
    nis_ok = out.nis[np.isfinite(out.nis)]
    extra = {
        "sigma_note": SIGMA_NOTE if not extended(s) else SIGMA_NOTE_EXT,
        "observable_note": (f"an axis is observable when its final sigma is at most {s.observable_ratio:g} of "
                            "its prior sigma; unobservable axes are NaN (the filter's values are in "
                            "filter_*)" + ("; with the axis matrices, an entry of M is observable when the data "
                                           "alone (the priors of M and of the biases taken out) determine it to that "
                                           "ratio, and a bias the data give no information of its own (b + M f with "
                                           "f steady) is unobservable" if extended(s) and (s.estimate_scale_factor or
                                                                                         s.estimate_axis_misalignment)
                                           else "")),
        "filter_bias_gyro_radps": final_g, "filter_bias_acc_mps2": final_a,
        "prior_sigma_bias_gyro_radps": prior[B_G], "prior_sigma_bias_acc_mps2": prior[B_A],
        "unobservable_directions": _unobservable_directions(p_norm, s.observable_ratio, names),
        "mean_nis": float(nis_ok.mean()) if nis_ok.size else None, "nis_dof": out.nis_dof,
        "feedback_at_s": out.feedback_at_s,
        "passes": out.passes,
        # each later pass's largest move of a constant state, in its sigma; the pass the result
        # is of; with passes=None and relinearising, whether the passes settled (filter.pass_stop)
        "pass_changes_sigma": list(out.pass_changes_sigma), "pass_used": out.pass_used,
        "passes_converged": out.passes_converged,
        # what made the filter's steps: "compiled" or "numpy" (the Python filter's loop,
        # aligner.estimators.kalman.steps), "c" (the C filter, backend "c")
        "filter_arithmetic": out.arithmetic,
        "noise_source": noise_source,
        # the degrees of freedom of the process noise when measured from the record (None: given)
        "noise_dof": dof_noise,
        "measurement_noise_source": measurement_source,
        "state": "eps rad NED, dv m/s NED, dL rad, dlon rad, dh m, b_acc m/s^2, b_gyro rad/s"
                 + (", mu rad" if out.misalignment_rad is not None else "")
                 + (", lever arm m" if out.lever_arm_m is not None else "")
                 + (", M_acc (xx yy zz xy xz yz)" if out.axis_matrix_acc is not None else "")
                 + (", M_gyro" if out.axis_matrix_gyro is not None else "")
                 + (", flexure theta rad, theta' rad/s (nuisance)" if (s.flexure == "gauss-markov") else ""),
    }
    if out.passes_converged is False:
        moves = ", ".join(f"{v:.3g}" for v in out.pass_changes_sigma)
        extra["passes_note"] = ("the relinearisation passes did not settle (their largest moves, in sigma: "
                                f"{moves}): " + (f"the passes diverge, and the result is pass {out.pass_used}'s"
                                                  if out.pass_used < out.passes else
                                                  f"the estimate depends on the linearisation point by about "
                                                  f"{out.pass_changes_sigma[-1]:.3g} sigma")
                                + " (a grade, tighter priors, or the feedback mode narrow it)")
    n_bridged = 0 if slave.bridged is None else int(np.count_nonzero(slave.bridged))
    if n_bridged:
        extra["bridged_note"] = (f"{n_bridged} bridged sample(s): the white process noise of the steps they enter "
                                 f"is {BRIDGED_VARIANCE_FACTOR:g} times the measured samples'")
    kw: dict = {}
    observable = {C.OBSERVABLE_BIAS_ACC: obs_a.tolist(), C.OBSERVABLE_BIAS_GYRO: obs_g.tolist()}
    for key, val, sig, lo, obs_key, skey in (
            ("misalignment_rad", out.misalignment_rad, out.sigma_misalignment_rad, MU.start,
             C.OBSERVABLE_MISALIGNMENT, "sigma_misalignment_rad"),
            ("lever_arm_m", out.lever_arm_m, out.sigma_lever_arm_m, LEVER.start, C.OBSERVABLE_LEVER_ARM,
             "sigma_lever_arm_m")):
        if val is None:
            continue
        v, sv = val[-1], sig[-1]  # type: ignore[index]  # an estimated unknown has its sigma
        at = int(np.searchsorted(keep, lo))
        pri = prior[at:at + len(v)]
        ok = sv <= s.observable_ratio * pri
        kw[key], kw[skey] = np.where(ok, v, np.nan), sv
        observable[obs_key] = ok.tolist()
        extra["filter_" + key] = v
        extra["prior_sigma_" + key] = pri
    # with the axis matrices, an entry is observable when the data alone determine it, as
    # in the Cramer-Rao bound: neither the matrices' prior (a regulariser) nor the biases'
    # (ten times what one second says) may make a combination such as b_a z - g M_a zz
    # under a steady f look determined; a bias in such a combination (no information of
    # the data's own: its data-only sigma infinite) is not observable either
    sigma_data_m = axis_matrix_data_sigma(out.P_final, keep, prior, bias_prior=False)
    if out.axis_matrix_acc is not None or out.axis_matrix_gyro is not None:
        obs_a = obs_a & np.isfinite(sigma_data_m[B_A])
        obs_g = obs_g & np.isfinite(sigma_data_m[B_G])
        observable[C.OBSERVABLE_BIAS_ACC], observable[C.OBSERVABLE_BIAS_GYRO] = obs_a.tolist(), obs_g.tolist()
    for key, val, sig, block, obs_key in (
            (C.RESULT_AXIS_MATRIX_ACC, out.axis_matrix_acc, out.sigma_axis_matrix_acc, M_A,
             C.OBSERVABLE_AXIS_MATRIX_ACC),
            (C.RESULT_AXIS_MATRIX_GYRO, out.axis_matrix_gyro, out.sigma_axis_matrix_gyro, M_G,
             C.OBSERVABLE_AXIS_MATRIX_GYRO)):
        if val is None:
            continue
        # the six SYM_ORDER entries; those not estimated have no sigma (NaN) and are unobservable
        v, sv = val[-1], sig[-1]  # type: ignore[index]  # an estimated unknown has its sigma
        pri = np.full(6, np.nan)
        kept = (keep >= block.start) & (keep < block.stop)
        pri[keep[kept] - block.start] = prior[kept]
        # observable when the data themselves determine the entry (its own and the other
        # entries' prior taken out: axis_matrix_data_sigma), to observable_ratio of its prior
        sd = np.full(6, np.inf)
        sd[keep[kept] - block.start] = sigma_data_m[keep[kept]]
        ok = np.isfinite(sv) & (sd <= s.observable_ratio * pri)
        kw[key], kw["sigma_" + key] = sym_to_matrix(np.where(ok, v, np.nan)), sym_to_matrix(sv)
        observable[obs_key] = sym_to_matrix(ok).tolist()
        extra["filter_" + key] = v
        extra["prior_sigma_" + key] = pri
    if (s.flexure == "gauss-markov"):
        fl = flexure_model(s)
        th = out.flexure_rad[1:]  # type: ignore[index]  # flexure states run: set
        extra["flexure"] = {
            "model": "second-order Gauss-Markov per body axis, theta'' = -2 zeta omega theta' - omega^2 theta + u "
                     "(docs/sensor-model.md section 6); nuisance states",
            "freq_hz": fl["omega_radps"] / (2 * math.pi), "damping": fl["zeta"], "sigma_rad": fl["sigma_rad"],
            "estimated_rms_rad": np.sqrt(np.mean(th**2, axis=0)) if len(th) else np.full(3, np.nan),
            # the angle at the record's end (body axes, rad) and its one-sigma
            "angle_rad": out.flexure_rad[-1], "sigma_angle_rad": out.sigma_flexure_rad[-1]}  # type: ignore[index]  # flexure states run: set
    return build_result(
        "kalman", bias_acc_mps2=final_a, bias_gyro_radps=final_g,
        sigma_bias_acc_mps2=fsig_a, sigma_bias_gyro_radps=fsig_g, observable=observable,
        settings={**s.to_dict(), "imu_samples": slave.samples}, series=series, extra=extra, details=out,
        consistency=nis_consistency(nis_ok, out.nis_dof, noise_source, dof_noise, out.innovations_white), **kw)


def nis_consistency(nis, nis_dof: int, noise_source: str, dof_noise: float | None = None,
                    white=None) -> dict:
    """The consistency entry (aligner.diagnostics.consistency) of a filter run; noise_source
    says where the process noise came from, for the note.

    With the noise given (a grade, the densities; dof_noise None): kind "nis_per_dof", the
    normalised innovations squared of its updates, summed, over nis_dof times their number
    (chi-square / dof when the filter's noise and model are right): it tests the noise level
    given. With the process noise measured from the same record (dof_noise, the Allan
    variance's degrees of freedom, RecordNoise.dof_noise) and the whitened innovations white
    (M, nis_dof): kind "innovation_block_chi2_per_dof",
    aligner.diagnostics.consistency.innovation_blocks_statistic, whether the innovations are
    white over the record against their own level (chi-square / dof exactly, the plain
    chi-square band). The NIS per dof against F(dof, dof_noise) is not that: the Allan
    densities and the innovations see the same noise increments, so the NIS per dof was
    narrower than F's band (sd 0.126 against 0.145 on clean 5-s records) and flagged 0.5 %
    of them above it, 3.5 % below. Without white (dof_noise given), that F band is kept."""
    nis = np.asarray(nis, dtype=float)
    noise = noise_source
    if dof_noise is not None and white is not None:
        stat, dof = innovation_blocks_statistic(white)
        return check(stat, dof, "innovation_block_chi2_per_dof",
                     f"white innovations over the record at the filter's own level (noise {noise})",
                     "the innovations are not white over the record: a bias that wanders (give "
                     "rw_bias_acc_mps2_rts, rw_bias_gyro_radps_rts), an unmodelled misalignment or lever arm "
                     "(--estimate-misalignment, --estimate-lever-arm) or a sensor's units (deg/s under _radps) "
                     "show here")
    dof = int(nis_dof) * int(nis.size)
    return check(float(nis.sum() / dof) if dof else float("nan"), dof, "nis_per_dof",
                 f"the filter's noise ({noise}) and measurement noise",
                 "give the slave's noise (arw_rad_rts, vrw_mps_rts) or grade, or leave them out to have them "
                 "estimated; the measurement noise (sigma_velocity_mps, sigma_attitude_rad) is the master's error "
                 "(left out, it is measured from the record); an unmodelled misalignment or lever arm "
                 "(--estimate-misalignment, --estimate-lever-arm) also shows here", dof_noise=dof_noise)


#: the unknowns (aligner.estimators.segments.UNKNOWNS names) and their states in the filter's layout
UNKNOWN_STATES = (("bias_acc", B_A), ("bias_gyro", B_G), ("misalignment", MU), ("lever_arm", LEVER),
                  ("axis_matrix_acc", M_A), ("axis_matrix_gyro", M_G))


def segment_unknowns(s: KalmanSettings) -> tuple:
    """The unknowns the filter estimates with settings s (aligner.estimators.segments names; both axis
    matrices, all six entries each, when either estimate_scale_factor or
    estimate_axis_misalignment is on: the entries not estimated get zero information).
    The flexure is a nuisance, not an unknown."""
    m = s.estimate_scale_factor or s.estimate_axis_misalignment
    return ("bias_acc", "bias_gyro") + (("misalignment",) if s.estimate_misalignment else ()) + (
        ("lever_arm",) if s.estimate_lever_arm else ()) + (("axis_matrix_acc", "axis_matrix_gyro") if m else ())


def unknown_state_index(unknowns) -> np.ndarray:
    """Indices in the full state of the unknown vector's entries (aligner.estimators.segments order)."""
    sl = dict(UNKNOWN_STATES)
    return np.concatenate([np.arange(sl[u].start, sl[u].stop) for u in unknowns])


def scaled_inverse(m: np.ndarray) -> np.ndarray:
    """The pseudo-inverse of a symmetric positive semi-definite m (n, n) in the units of
    its own diagonal (m / sqrt(d d^T), d its diagonal), whose entries differ by orders of
    magnitude (m/s^2 against rad/s); symmetric and finite."""
    m = 0.5 * (m + m.T)
    dg = np.diag(m)
    d = np.sqrt(np.where(dg > 0, dg, 1.0))
    inv = np.linalg.pinv(m / np.outer(d, d), rcond=1e-15, hermitian=True) / np.outer(d, d)
    return 0.5 * (inv + inv.T)


def estimate_segment(master: MasterData, slave: ImuData, settings: KalmanSettings, prior=None,
                     noise_source: str | None = None, noise_dof: float | None = None, carry: bool | None = None):
    """The filter on one gap-free segment as an aligner.estimators.segments.SegmentEstimate.

    The slave INS starts from the master at the segment's first epoch (the navigation
    error states from their initial prior, as aligner.estimators.kalman.filter.run sets it). prior: the
    aligner.estimators.segments.Combined estimate of the segments before (x, covariance over the
    same unknown vector) or None. The Python filter starts its bias (and misalignment,
    lever-arm, axis-matrix) states from it -- from its carried state (carried_x,
    carried_covariance: every unknown the previous segment's filter carried, flagged
    observable or not) when it has one, else from x and covariance; the IMU corrected by
    its mean from the start, the covariance block its covariance, entries it leaves
    undetermined (NaN) at the settings' prior -- and returns sequential=True: x the final estimate, information
    the inverse of the unknowns' posterior covariance (:func:`scaled_inverse`), both
    carrying the prior. The C filter (backend "c") starts every segment from the
    settings' prior and returns the segment's own information, posterior minus prior
    information (sequential=False; combined by aligner.estimators.segments.combine), x the
    segment's estimate (its pull towards the wide prior's zero mean is the prior's
    information, negligible by construction: the prior sigma is PRIOR_FACTOR times what
    one second of data says, or the grade's bias magnitude). carry: None (the backend's way,
    above), or False: the Python filter joins the segments as the C filter does (every
    segment from the settings' prior, its own information; the two backends then agree on
    records of several segments as on one: tests/test_c_kalman_segments.py).

    With no grade the noise comes from the segment's own record (:func:`noise_from_record`)
    unless the settings carry it (:func:`estimate_kalman` fills them in from the first
    segment's; noise_source then says so, and noise_dof gives that noise's degrees of
    freedom, so the segment's check is the one of a measured noise, as the first's). observable: the result's flags (final sigma at
    most observable_ratio of the settings' prior sigma; with a prior carried that is the
    whole record's so far). result: the segment's EstimateResult (with a prior: the
    estimate of the record so far).
    """
    s = KalmanSettings.of(settings)
    unknowns = segment_unknowns(s)
    idx = unknown_state_index(unknowns)
    if carry is None:
        carry = s.backend != "c"
    elif carry and s.backend == "c":
        raise ValueError("the C Kalman filter does not carry a prior between segments (carry=False or None)")
    start = None
    if prior is not None and carry:
        if tuple(prior.unknowns) != unknowns:
            raise ValueError(f"the prior's unknowns {tuple(prior.unknowns)} are not the filter's {unknowns}")
        # the filter's own carried state when the prior is one (every unknown it carried,
        # flagged or not: an unknown not yet flagged keeps what the earlier segments said)
        carried = getattr(prior, "carried_x", None) is not None
        x0 = prior.carried_x if carried else prior.x
        p0 = prior.carried_covariance if carried else prior.covariance
        start = KalmanStart(idx, np.asarray(x0, dtype=float), np.asarray(p0, dtype=float))
    res = kalman_align(master, slave, s, noise_source=noise_source, start_prior=start, noise_dof=noise_dof)
    out = res.details
    # the unknowns the filter kept (all but the axis-matrix entries not estimated): their
    # information from the covariance, zero for the others
    kept = np.isin(idx, out.state_index)
    red = np.searchsorted(out.state_index, idx[kept])      # the kept unknowns in the reduced state
    cov = out.P_final[np.ix_(red, red)]
    info_k = scaled_inverse(cov)
    sequential = carry
    if not sequential:
        # the segment's own information: what the data added to the settings' prior
        # (the unknowns' prior block is diagonal: the lever arm's rows of the transfer's
        # correction are the identity, _initial_covariance)
        info_k = info_k - np.diag(1.0 / out.prior_sigma[red] ** 2)
        info_k = 0.5 * (info_k + info_k.T)
    info = np.zeros((len(idx), len(idx)))
    info[np.ix_(kept, kept)] = info_k
    ex = res.extra
    x = np.concatenate([ex["filter_bias_acc_mps2"], ex["filter_bias_gyro_radps"]]
                       + [ex["filter_" + k] for k in ("misalignment_rad", "lever_arm_m")
                          if "filter_" + k in ex])
    obs = np.concatenate([res.observable[C.OBSERVABLE_BIAS_ACC], res.observable[C.OBSERVABLE_BIAS_GYRO]]
                         + [res.observable[k] for k, u in ((C.OBSERVABLE_MISALIGNMENT, "misalignment"),
                                                          (C.OBSERVABLE_LEVER_ARM, "lever_arm"))
                            if u in unknowns])
    if "axis_matrix_acc" in unknowns:
        xm, om = [], []
        for key, okey in ((C.RESULT_AXIS_MATRIX_ACC, C.OBSERVABLE_AXIS_MATRIX_ACC),
                          (C.RESULT_AXIS_MATRIX_GYRO, C.OBSERVABLE_AXIS_MATRIX_GYRO)):
            flags = np.asarray(res.observable[okey], dtype=bool)
            vals = np.asarray(ex["filter_" + key], dtype=float)
            est = np.isfinite(ex["prior_sigma_" + key])
            xm.append(np.where(est, vals, np.nan))
            om.append(np.array([flags[i, j] for i, j in SYM_ORDER]))
        x = np.concatenate([x, *xm])
        obs = np.concatenate([obs, *om])
    return SegmentEstimate(unknowns, x, info, obs, res, sequential=sequential)


def estimate_kalman(master: MasterData, slave: ImuData, **settings):
    """aligner.estimate(method="kalman") entry: settings are KalmanSettings fields. With no
    grade, the noise densities and the bias prior are measured from the record
    (:func:`noise_from_record`); a grade, the densities or the prior override that.
    estimate_time_offset is refused (not modelled). The record goes through
    aligner.estimators.segments.estimate (gaps, segments, :func:`estimate_segment` on each).

    Noise measured from the record: on the first segment, and reused for the others (the
    slave's noise and the bias prior are the sensor's, not the segment's): the
    differential pass that measures them costs about as much as the filter itself
    (feedback every NOISE_PASS_FEEDBACK_S: one slave INS run a second), so measuring it
    once halves the cost of a long record; the later segments' noise_source says so."""
    for flag in ("estimate_time_offset",):
        if settings.pop(flag, False):
            raise ValueError(f"the kalman method cannot {flag.replace('_', ' ')} (not in its state); "
                             "use --method windowed")
    return estimate_record(master, slave, KalmanSettings.from_kwargs(**settings))


def estimate_record(master: MasterData, slave: ImuData, s: KalmanSettings, carry: bool | None = None):
    """:func:`estimate_kalman`'s run of a whole record with settings s, the segments joined
    as carry says (:func:`estimate_segment`: None the backend's way, False every segment
    from the settings' prior, combined by information, as the C filter does)."""
    from ..segments import estimate

    first: dict = {}

    def segment(m, sl, st, prior):
        if first:
            return estimate_segment(m, sl, first["settings"], prior, noise_source=first["source"],
                                    noise_dof=first["noise_dof"], carry=carry)
        part = estimate_segment(m, sl, st, prior, carry=carry)
        # what the first segment measured from the record: the process noise and bias
        # prior (no grade) and the measurement noise (not given)
        needs = [k for k in MEASUREMENT_NOISE_NAMES if getattr(st, k) is None]
        if st.grade is None:
            needs += [k for k in NO_GRADE_NEEDS if getattr(st, k) is None]
        if needs:
            measured = {k: part.result.settings[k] for k in needs}
            first["settings"] = replace(st, **measured)
            first["source"] = part.result.extra["noise_source"] + " (of the record's first segment)"
            first["noise_dof"] = part.result.extra["noise_dof"]
        return part

    return estimate(master, slave, s, segment, method="kalman")
