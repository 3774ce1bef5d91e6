"""The backends of the methods that have two, and the one dispatch between them.

BACKENDS names, per method, what runs each backend: the differential method runs the
Python estimator (aligner.estimators.differential) or, with backend="c", the C runtime
(aligner.estimators.differential_c, on aligner.runtime.c_backend); the Kalman filter runs its own Python filter
(aligner.estimators.kalman.filter.run)
or, with backend="c", the C filter (aligner.runtime.c_kalman.run_c) after the common set-up.
:func:`backend_function` is the dispatch. The implementations are named as
"module:function" strings, imported on first use: neither imports this module, so none
imports another in a circle.
"""
from __future__ import annotations

from typing import get_args

from ..core.data import ImuData, MasterData
from ..core.settings import Backend, DifferentialMethodSettings, DifferentialSettings, unknown_settings_message
from ..results.result import EstimateResult
from .registry import resolve

#: method -> backend -> "module:function" that runs it; None: the method's own Python
#: code (the Kalman filter's, in aligner.estimators.kalman.filter.run where it dispatches)
BACKENDS: dict[str, dict[str, str | None]] = {
    "differential": {"python": "aligner.estimators.differential:estimate_differential",
                     "c": "aligner.estimators.differential_c:estimate_differential_c"},
    "differential segment": {"python": "aligner.estimators.differential:estimate_segment",
                             "c": "aligner.estimators.differential_c:estimate_segment_c"},
    "kalman": {"python": None, "c": "aligner.runtime.c_kalman:run_c"},
}


def backend_function(method: str, backend: str):
    """The function that runs `method` on `backend` (BACKENDS), None for the method's own
    Python code; ValueError naming the backends for another backend."""
    table = BACKENDS[method]
    if backend not in table:
        raise ValueError(f"backend must be one of {get_args(Backend)}, got {backend!r}")
    return resolve(table[backend])


def estimate_differential(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """aligner.estimate(method="differential") entry: settings are the fields of
    aligner.core.settings.DifferentialMethodSettings (the estimator's, and backend "python" |
    "c"; aligner.estimators.registry.describe("differential") lists them). The backend's own refusals (e.g. feedback on the C runtime) stay its own."""
    from .differential import refuse_unknowns

    refuse_unknowns(settings)        # the unknowns it assumes zero: refused with their own reason
    known = DifferentialMethodSettings.names()
    unknown = sorted(set(settings) - set(known))
    if unknown:                      # named against every setting of the method, backend too
        raise ValueError(unknown_settings_message("differential", unknown, known))
    return backend_function("differential", settings.pop("backend", "python"))(master, slave, **settings)


def estimate_segment(master: MasterData, slave: ImuData, settings, prior=None):
    """The differential method on one gap-free segment (aligner.estimators.segments.SegmentEstimate)
    with the backend settings.backend names (aligner.core.settings.DifferentialMethodSettings;
    plain DifferentialSettings: the Python backend): aligner.estimators.differential.estimate_segment
    or aligner.estimators.differential_c.estimate_segment_c (ins "streaming", as that backend always
    runs). prior: unused by both (module docstrings there)."""
    import dataclasses

    backend = getattr(settings, "backend", "python")
    run = backend_function("differential segment", backend)
    # the estimator's own settings class (a DifferentialMethodSettings carries the backend too)
    fields = {f.name: getattr(settings, f.name) for f in dataclasses.fields(DifferentialSettings)}
    if backend == "c":
        fields["ins"] = "streaming"
    return run(master, slave, DifferentialSettings(**fields), prior)
