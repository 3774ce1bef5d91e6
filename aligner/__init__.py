"""aligner: in-motion transfer alignment of a slave IMU against a master INS.

The stable API (docs/formulation.md section 8) is re-exported here lazily, so that importing
one part never pays for, or breaks on, another.

Package map, bottom layer first; each imports only the layers below it (tests/test_layers.py):

    core         data contracts, units, rotations, earth, the INS, misalignment, settings
    diagnostics  statistics on estimates: Fisher information, consistency, metrics
    io           every file format, read and written (CSV, time stamps, ULog, DataFlash, ROS bags, QDR)
    records      a raw record made ready for the methods: resampling, gaps, windows of long
                 files, plausibility, the slave INS errors
    results      the result, its report, plots and provenance
    runtime      the C library (build, bindings) and its Python twin, the streaming pipeline
    estimators   the methods, their registry and dispatch, the C-backend drivers, the
                 segment runner and the combination of segments
    sim          simulated records
    evaluation   Monte Carlo runs and experiments
    online       the sample-by-sample estimator (aligner.online)
    cli          the command line
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

# The two functions are bound here at import (both modules are light: numpy only), so
# that `aligner.estimate(...)` and `aligner.misalignment(...)` are the functions.
from .core.misalignment import misalignment  # noqa: E402, F401
from .estimators.estimate import estimate  # noqa: E402, F401

# public name -> module that defines it (imported on first use)
_API = {
    "integrate": "aligner.core.ins",
    "load_master": "aligner.io.csv_files",
    "load_imu": "aligner.io.csv_files",
    "estimate": "aligner.estimators.estimate",
    "estimate_log": "aligner.estimators.from_log",
    "simulate": "aligner.sim.simulator",
}

__all__ = sorted([*_API, "misalignment"])


def __getattr__(name: str):
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module 'aligner' has no attribute {name!r}") from None
    return getattr(importlib.import_module(module), name)


def __dir__():
    return sorted(list(globals()) + list(_API))
