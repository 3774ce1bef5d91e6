"""The differential method's backends: aligner.estimate(method="differential") runs
the Python estimator (aligner.differential) or, with backend="c", the C runtime
(aligner.c_backend). Both depend on aligner.differential; neither imports this module,
so the two never import each other in a circle.
"""
from __future__ import annotations

from typing import get_args

from .data import ImuData, MasterData
from .result import EstimateResult
from .settings import Backend


def estimate_differential(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """aligner.estimate(method="differential") entry: settings are the fields of
    aligner.settings.DifferentialMethodSettings (the estimator's, and backend "python" |
    "c"; aligner.settings.describe("differential") lists them). The backend's own refusals (e.g. feedback on the C runtime) stay its own."""
    from .differential import refuse_unknowns
    from .settings import DifferentialMethodSettings, unknown_settings_message

    refuse_unknowns(settings)        # the unknowns it assumes zero: refused with their own reason
    known = DifferentialMethodSettings.names()
    unknown = sorted(set(settings) - set(known))
    if unknown:                      # named against every setting of the method, backend too
        raise ValueError(unknown_settings_message("differential", unknown, known))
    backend = settings.pop("backend", "python")
    if backend == "c":       # the C runtime (aligner/c_backend.py, c/README.md)
        from .c_backend import estimate_differential_c

        return estimate_differential_c(master, slave, **settings)
    if backend != "python":
        raise ValueError(f"backend must be one of {get_args(Backend)}, got {backend!r}")
    from .differential import estimate_differential as python_estimate

    return python_estimate(master, slave, **settings)


def estimate_segment(master: MasterData, slave: ImuData, settings, prior=None):
    """The differential method on one gap-free segment (aligner.segments.SegmentEstimate)
    with the backend settings.backend names (aligner.settings.DifferentialMethodSettings;
    plain DifferentialSettings: the Python backend): aligner.differential.estimate_segment
    or aligner.c_backend.estimate_segment_c (ins "streaming", as that backend always
    runs). prior: unused by both (module docstrings there)."""
    import dataclasses

    from .settings import DifferentialSettings

    backend = getattr(settings, "backend", "python")
    fields = {f.name: getattr(settings, f.name) for f in dataclasses.fields(DifferentialSettings)}
    if backend == "c":
        from .c_backend import estimate_segment_c

        return estimate_segment_c(master, slave, DifferentialSettings(**{**fields, "ins": "streaming"}), prior)
    if backend != "python":
        raise ValueError(f"backend must be one of {get_args(Backend)}, got {backend!r}")
    from .differential import estimate_segment as python_segment

    return python_segment(master, slave, DifferentialSettings(**fields), prior)
