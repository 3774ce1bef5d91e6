"""aligner: in-motion transfer alignment of a slave IMU against a master INS.

The stable API (docs/formulation.md section 8) is re-exported here lazily, so that importing
one part never pays for, or breaks on, another.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

# The function shares its name with its module; binding it here, after the submodule
# import has set the attribute, makes `aligner.misalignment(...)` the function.
# Same for estimate (aligner/estimate.py defines estimate()); the module is light (numpy only).
from .estimate import estimate  # noqa: E402, F401
from .misalignment import misalignment  # noqa: E402, F401

# public name -> module that defines it (imported on first use)
_API = {
    "integrate": "aligner.ins",
    "load_master": "aligner.io",
    "load_imu": "aligner.io",
    "estimate": "aligner.estimate",
    "simulate": "aligner.sim",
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
