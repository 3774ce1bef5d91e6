"""An estimator run with its breakdowns turned into clear errors.

`run_checked(method, fn, master, slave, settings)` checks the inputs' plausibility
(aligner.plausibility), runs the method and turns a numerical breakdown deep inside it
into an EstimationError naming the method, both files and the likely cause, instead of a
traceback or a silent all-null result:

- the strapdown integrator not converging, an SVD that does not converge, zero-norm
  quaternions, a non-finite estimate on an axis flagged observable (all follow from
  non-finite or absurd intermediates);
- a result whose consistency check (aligner.consistency) fails: a warning with its note,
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

from .data import ImuData, MasterData
from .errors import EstimationError, InputError
from .plausibility import PlausibilityWarning, check_inputs
from .result import EstimateResult

#: phrases of numerical breakdowns raised as ValueError by numpy / scipy / aligner.ins
_NUMERICAL = ("svd did not converge", "zero norm quaternions", "did not converge", "singular matrix",
              "array must not contain infs or nans", "but the axis is flagged observable")

#: what restarts the slave INS from the master, per method
_RESTART = {
    "differential": "set feedback_interval_s (CLI: --set feedback_interval_s=10), which corrects the "
                    "slave IMU and restarts its INS from the master at that interval",
    "windowed": "the windowed method has no restarts: cut the record into pieces of at most about "
                "30 minutes, or use --method differential --set feedback_interval_s=10, or --method kalman",
}


def _hint(method: str, master: MasterData, slave: ImuData, detail: str) -> str:
    # a CSV record read a window at a time (aligner.chunks) has no samples here
    t = np.asarray(slave.t_s, dtype=float) if isinstance(slave, ImuData) else np.zeros(0)
    span = float(t[-1] - t[0]) if t.size else 0.0
    if "strapdown" in detail or "drifted" in detail or span > 600:
        fix = _RESTART.get(method, "restart the slave INS from the master more often (feedback) or "
                           "cut the record into shorter pieces")
        ran = f"ran open loop for {span:.4g} s" if t.size else "ran open loop"
        return (f"the slave INS {ran} and its errors grew until the integration "
                f"broke down (the vertical channel of a free INS diverges within the hour); {fix}")
    return ("an intermediate went non-finite: look for an absurd value in the files, a time step "
            "far from the rest, or settings far from their defaults")


def run_checked(method: str, fn, master: MasterData, slave: ImuData, settings: dict) -> EstimateResult:
    """fn(master, slave, **settings) with the checks of the module docstring (for a CSV
    record read a window at a time, aligner.chunks, the plausibility checks run on each
    window in aligner.segments.estimate)."""
    if isinstance(master, MasterData) and isinstance(slave, ImuData):
        check_inputs(master, slave)
    paths = (master.source, slave.source)
    try:
        res = fn(master, slave, **settings)
    except InputError:
        raise
    except RuntimeError as exc:
        raise EstimationError(method, paths, str(exc), _hint(method, master, slave, str(exc))) from exc
    except ValueError as exc:
        text = str(exc)
        if isinstance(exc, np.linalg.LinAlgError) or any(p in text.lower() for p in _NUMERICAL):
            raise EstimationError(method, paths, text, _hint(method, master, slave, text)) from exc
        raise
    if isinstance(res, EstimateResult):
        chi2 = res.extra.get("chi2_per_dof")
        cons = res.consistency or {}
        if cons and not cons.get("consistent", True):
            warnings.warn(f"{slave.source}: the {method} result is flagged inconsistent: {cons.get('note', '')} "
                          + ("(a unit mistake such as deg/s declared rad/s shows here too)" if getattr(slave, "names", None) else
                             "(a unit mistake such as deg/s under '_radps' or mg under '_mps2' shows here too)"),
                          PlausibilityWarning, stacklevel=2)
        values = np.r_[np.atleast_1d(res.bias_acc_mps2), np.atleast_1d(res.bias_gyro_radps)]
        # every axis unobservable is a legitimate answer (S1 with the misalignment
        # estimated) when the fit itself is finite; a non-finite fit is a breakdown
        fit_ok = isinstance(chi2, float) and np.isfinite(chi2)
        if not np.any(np.isfinite(values)) and not fit_ok:
            raise EstimationError(method, paths, "no bias axis has a finite estimate (every "
                                  "intermediate went non-finite)", _hint(method, master, slave, ""))
    return res
