"""The differential method on the C runtime (backend="c"): its settings checked, each gap-free segment run by aligner.runtime.c_backend.run, the result built as the Python method's.

aligner.estimators.backends dispatches here for backend="c"; the binding and the build of
the C library are aligner.runtime.c_backend's, the Python estimator's shared pieces
(common epochs, sigma, the result layout) aligner.estimators.differential's.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import refuse
from ..core.reductions import median_step_s
from ..io.csv_files import require_duration
from ..runtime.c_backend import require_wgs84, run
from . import differential as D
from .segments import estimate

#: DifferentialSettings fields the C runtime implements (others must keep their defaults)
_C_SETTINGS = ("filter", "lowpass_tau_s", "lowpass_growth", "lowpass_init", "misalignment_order", "solve",
               "feedback_interval_s")


def estimate_differential_c(master, slave, **settings):
    """aligner.estimate(..., method="differential", backend="c"): the differential method
    with the C runtime (streaming INS, aligner.runtime.c_backend's module docstring) as an EstimateResult.

    Same inputs and result layout as aligner.estimators.differential.estimate_differential: the
    master is resampled to the slave's epochs there too (common_epochs); sigma is the
    same noise-density propagation, computed in Python from the C per-epoch estimates.
    Settings it cannot honour (differentiator other than "central", solve "rootfinder")
    are a ValueError; `ins` must be "streaming" if given. With feedback_interval_s the
    C runtime starts each feedback segment at its first sample (causal), as the Python
    method does, except at the record's end: Python joins a last segment shorter than 3
    epochs to the one before, the C runtime closes it with a two-point (or no) rate.
    """
    D.refuse_unknowns(settings)
    ins = settings.pop("ins", "streaming")
    if ins != "streaming":
        refuse(f"ins={ins!r}", "with backend='c' (it always runs the streaming INS)")
    s = D.DifferentialSettings.from_kwargs(**settings, ins="streaming")
    require_wgs84(s.gravity)
    if s.differentiator != "central":
        refuse(f"differentiator={s.differentiator!r}", "with backend='c' (it differentiates by central differences "
               "only, differentiator='central')")
    if s.solve == "rootfinder":
        refuse("solve='rootfinder'", "with backend='c' (it solves in closed form: solve='nonlinear', what the "
               "rootfinder converges to, or 'linear')")
    return estimate(master, slave, s, estimate_segment_c, method="differential")


def estimate_segment_c(master, slave, s, prior=None):
    """The C runtime on one gap-free segment (aligner.estimators.segments): the slave INS starts
    from the master at its first epoch; prior is not used (as the Python method's,
    aligner.estimators.differential.estimate_segment). s: aligner.core.settings.DifferentialSettings.
    Returns aligner.estimators.differential.segment_estimate of the segment's result, with
    the Python method's automatic feedback (aligner.estimators.differential.with_automatic_feedback)."""
    return D.with_automatic_feedback(lambda s2: D.segment_estimate(segment_result_c(master, slave, s2)), slave, s)


def run_on_epochs_c(master, slave, s, position: bool = False):
    """(master, slave on their common epochs, the C runtime's arrays there: aligner.runtime.c_backend.run)
    with settings s (aligner.core.settings.DifferentialSettings), checked as the Python method checks them
    (feedback at least 3 IMU steps, the record long enough), bridged samples weighted 0 in the mean as
    aligner.estimators.differential.run weighs them. position: the position errors dp too."""
    bridged = 0 if slave.bridged is None else int(np.count_nonzero(slave.bridged))
    bridged_full, t_full = slave.bridged, np.asarray(slave.t_s, dtype=float)
    if s.feedback_interval_s is not None:
        step = median_step_s(slave.t_s)
        if s.feedback_interval_s < 3 * step:
            raise ValueError(f"feedback_interval_s = {s.feedback_interval_s:g} s is shorter than 3 IMU steps "
                             f"({3 * step:g} s): each segment must be long enough to differentiate")
    master, slave = D.common_epochs(master, slave)
    require_duration(slave, *D.minimum_duration_s(s, median_step_s(slave.t_s)))
    # the per-epoch estimates a bridged sample enters are left out of the mean, as the Python
    # method leaves them (aligner.estimators.differential.run)
    weight = (D.bridged_weights(D.flags_on(bridged_full, t_full, np.asarray(slave.t_s, dtype=float)), len(slave.t_s))
              if bridged else None)
    return master, slave, run(master.nav, slave, weight, position=position, **{k: getattr(s, k) for k in _C_SETTINGS})


def segment_result_c(master, slave, s):
    """The C runtime's EstimateResult on one segment (estimate_differential_c)."""
    bridged_full = slave.bridged
    bridged = 0 if bridged_full is None else int(np.count_nonzero(bridged_full))
    master, slave, out = run_on_epochs_c(master, slave, s)
    t = out["t_s"]
    est = np.hstack([out["acc_mps2"], out["gyro_radps"]])
    raw = np.hstack([out["raw_acc_mps2"], out["raw_gyro_radps"]])
    dens = D.estimates_density(t, raw)
    sig = D.filtered_sigma(t, out["tau_s"], dens, est, s)
    obs = np.isfinite(est[-1]) & np.isfinite(sig[-1])
    spread = D.spread_last_1s(t, est)
    extra = {
        "backend": "c",
        "backend_note": "C runtime c/aligner_runtime.c: streaming (causal) slave INS, epoch k's estimate "
                        "produced at sample k+1 (central difference); aligner/runtime/streaming.py is its Python twin",
        "sigma_note": D.SIGMA_NOTE,
        "noise_density_acc_mps2_rts": dens[:3],
        "noise_density_gyro_radps_rts": dens[3:],
        ("averaging_window_s" if s.filter == "mean" else "lowpass_tau_final_s"): float(out["tau_s"][-1]),
        "reinitialised_at_s": t[D.feedback_starts(t, s.feedback_interval_s)] if s.feedback_interval_s else t[:1],
        "spread_last_1s_acc_mps2": spread[:3],
        "spread_last_1s_gyro_radps": spread[3:],
        "observable_note": "observable: the per-epoch solve's Jacobian is blockdiag(-C_hat, -C), orthogonal, so "
                           "the six biases are determined at every epoch; an axis is flagged False only if its "
                           "final estimate or sigma is not finite",
        **D.misalignment_series(t, out["eps_rad"], "result.details['eps_rad']"),
    }
    if bridged:
        extra["bridged_note"] = D.bridged_note(bridged_full, s.filter)
    settings = {**s.to_dict(), "imu_samples": slave.samples, "backend": "c", "ins": "streaming"}
    return D.series_result(t, est, sig, obs, settings, extra, out, D.per_epoch_consistency(t, raw, dens,
                                                                                  restarts=bool(s.feedback_interval_s)))
