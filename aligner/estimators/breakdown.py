"""An estimator run with its breakdowns turned into clear errors.

`run_checked(method, fn, master, slave, settings)` checks the inputs' plausibility
(aligner.records.plausibility), runs the method and turns a numerical breakdown deep inside it
into an EstimationError naming the method, both files and the likely cause, instead of a
traceback or a silent all-null result:

- a slave INS that ran away from the master (aligner.core.errors.InsRunawayError: its
  misalignment beyond the small-angle limit, a pole; the strapdown integrator not
  converging; a non-finite intermediate on a record longer than 10 minutes): one message
  and one remedy (runaway_hint), whichever of these checks sees the runaway first, as
  that depends on the numerical path;
- an SVD that does not converge, zero-norm quaternions, a non-finite estimate on an
  axis flagged observable (all follow from non-finite or absurd intermediates);
- a result whose consistency check (aligner.diagnostics.consistency) fails: a warning with its note,
  which names the setting to change (deg/s under '_radps' in straight flight shows here:
  the rates carry no variation to refuse it on);
- a result with no finite bias estimate on any axis and no finite fit (every axis
  flagged unobservable because its intermediates went non-finite, e.g. one master
  value of 1e300 given as MasterData, which bypasses the loaders' ranges). An all-null
  result from a finite fit (chi-square per degree of freedom finite) is a legitimate
  "nothing is observable" and passes.

Errors that already name a file, column or setting (InputError, the settings'
ValueErrors) pass through unchanged.
"""
from __future__ import annotations

import warnings

import numpy as np

from ..core.data import ImuData, MasterData
from ..core.errors import EstimationError, InputError, InsRunawayError, StrapdownDivergedError
from ..records.plausibility import PlausibilityWarning, check_inputs
from ..results.result import EstimateResult

#: phrases of numerical breakdowns raised as ValueError by numpy / scipy / aligner.core.ins
_NUMERICAL = ("svd did not converge", "zero norm quaternions", "did not converge", "singular matrix",
              "array must not contain infs or nans", "but the axis is flagged observable")

#: what restarts the slave INS from the master, per method
_RESTART = {
    "differential": "set feedback_interval_s (CLI: --set feedback_interval_s=10, or 1 for a gyro bias of "
                    "degrees per second), which corrects the slave IMU and restarts its INS from the master "
                    "at that interval",
    "windowed": "the windowed method has no restarts: leave bootstrap_s at auto (a runaway within a "
                "short record is bootstrapped from short spans), cut the record into pieces of at most about "
                "30 minutes, or use --method differential --set feedback_interval_s=10, or --method kalman",
}

#: records longer than this (s) whose numbers went non-finite are taken for a runaway
_RUNAWAY_SPAN_S = 600


def runaway_hint(method: str, span_s: float | None) -> str:
    """The one likely cause and remedy of a slave INS that ran away from the master
    (span_s: how long it ran open loop, s; None if not known), whichever check saw it:
    the misalignment limit, a pole, the strapdown fixed point, a non-finite intermediate."""
    fix = _RESTART.get(method, "restart the slave INS from the master more often (feedback) or "
                       "cut the record into shorter pieces")
    ran = f"ran open loop for {span_s:.4g} s" if span_s else "ran open loop"
    return (f"the slave INS {ran} and drifted away from the master until its integration broke down "
            f"(the vertical channel of a free INS diverges within the hour, a gyro bias of degrees per "
            f"second turns it over within seconds); {fix}")


def _span_s(slave) -> float | None:
    # a CSV record read a window at a time (aligner.records.chunks) has no samples here
    t = np.asarray(slave.t_s, dtype=float) if isinstance(slave, ImuData) else np.zeros(0)
    return float(t[-1] - t[0]) if t.size else None


def _hint(method: str, master: MasterData, slave: ImuData, exc: BaseException | None) -> str:
    if isinstance(exc, (InsRunawayError, StrapdownDivergedError)) and np.isfinite(exc.t1_s - exc.t0_s):
        return runaway_hint(method, exc.t1_s - exc.t0_s)
    span = _span_s(slave)
    if isinstance(exc, StrapdownDivergedError) or (span or 0.0) > _RUNAWAY_SPAN_S:
        return runaway_hint(method, span)
    return ("an intermediate went non-finite: look for an absurd value in the files, a time step "
            "far from the rest, or settings far from their defaults")


def run_checked(method: str, fn, master: MasterData, slave: ImuData, settings: dict) -> EstimateResult:
    """fn(master, slave, **settings) with the checks of the module docstring (for a CSV
    record read a window at a time, aligner.records.chunks, the plausibility checks run on each
    window in aligner.estimators.segments.estimate)."""
    if isinstance(master, MasterData) and isinstance(slave, ImuData):
        check_inputs(master, slave)
    paths = (master.source, slave.source)
    try:
        res = fn(master, slave, **settings)
    except InputError:
        raise
    except (RuntimeError, InsRunawayError) as exc:
        raise EstimationError(method, paths, str(exc), _hint(method, master, slave, exc)) from exc
    except ValueError as exc:
        text = str(exc)
        if isinstance(exc, np.linalg.LinAlgError) or any(p in text.lower() for p in _NUMERICAL):
            raise EstimationError(method, paths, text, _hint(method, master, slave, exc)) from exc
        raise
    if isinstance(res, EstimateResult):
        chi2 = res.extra.get("chi2_per_dof")
        cons = res.consistency or {}
        if cons and not cons.get("consistent", True):
            warnings.warn(f"{slave.source}: the {method} result is flagged inconsistent: {cons.get('note', '')} "
                          + ("(a unit mistake such as deg/s declared rad/s shows here too)" if getattr(slave, "names", None) else
                             "(a unit mistake such as deg/s under '_radps' or mg under '_mps2' shows here too)"),
                          PlausibilityWarning, stacklevel=2)
        if res.extra.get("passes_converged") is False:
            warnings.warn(f"{slave.source}: the {method} result may depend on where it was linearised: "
                          f"{res.extra.get('passes_note', '')}", PlausibilityWarning, stacklevel=2)
        values = np.r_[np.atleast_1d(res.bias_acc_mps2), np.atleast_1d(res.bias_gyro_radps)]
        # every axis unobservable is a legitimate answer (S1 with the misalignment
        # estimated) when the fit itself is finite; a non-finite fit is a breakdown
        fit_ok = isinstance(chi2, float) and np.isfinite(chi2)
        if not np.any(np.isfinite(values)) and not fit_ok:
            raise EstimationError(method, paths, "no bias axis has a finite estimate (every "
                                  "intermediate went non-finite)", _hint(method, master, slave, None))
    return res
