"""The one registry of the estimators: each method's name, its function and its settings class.

aligner.estimate runs the function, aligner.core.settings describes and checks the settings
class; both look the method up here. An entry names its function and class as
"module:attribute" strings, imported on first use, or holds them; a bare function (or
string) as an entry is a method with no settings class (`METHODS[name] = fn`).
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass
class Method:
    """A registered estimator. function: (master, slave, **settings) -> EstimateResult, or
    its "module:function". settings: its aligner.core.settings.Settings class, its
    "module:Class", or None when it declares none."""

    function: Callable | str
    settings: Any = None


#: method name -> Method.
METHODS: dict[str, Any] = {
    "differential": Method("aligner.estimators.backends:estimate_differential", "aligner.core.settings:DifferentialMethodSettings"),
    "windowed": Method("aligner.estimators.windowed.method:estimate_windowed", "aligner.core.settings:WindowedSettings"),
    "imu": Method("aligner.estimators.imu_to_imu:estimate_imu", "aligner.core.settings:ImuSettings"),
    "kalman": Method("aligner.estimators.kalman:estimate_kalman", "aligner.core.settings:KalmanSettings"),
}


def resolve(target):
    """A "module:attribute" string imported, anything else as it is."""
    if not isinstance(target, str):
        return target
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def entry(name) -> Method | None:
    """The Method registered as `name` (a bare function entry as a Method without
    settings), None if none is."""
    try:
        found = METHODS[name]
    except (KeyError, TypeError):
        return None
    return found if isinstance(found, Method) else Method(found)
