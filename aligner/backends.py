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
    backend = settings.pop("backend", "python")
    if backend == "c":       # the C runtime (aligner/c_backend.py, c/README.md)
        from .c_backend import estimate_differential_c

        return estimate_differential_c(master, slave, **settings)
    if backend != "python":
        raise ValueError(f"backend must be one of {get_args(Backend)}, got {backend!r}")
    from .differential import estimate_differential as python_estimate

    return python_estimate(master, slave, **settings)
