"""The one registry of the estimators: each method's name, its function and its settings class.

aligner.estimate runs the function, aligner.core.settings declares and checks the settings
class; both look the method up here, and :func:`settings_class`, :func:`describe` and
:func:`format_settings` give a method's settings (`aligner estimate --list-settings`). An entry names its function and class as
"module:attribute" strings, imported on first use, or holds them; a bare function (or
string) as an entry is a method with no settings class (`METHODS[name] = fn`).
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..core.settings import Settings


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
    "kalman": Method("aligner.estimators.kalman.method:estimate_kalman", "aligner.core.settings:KalmanSettings"),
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


# ------------------------------------------------------------------------- settings classes
def settings_class(method: str) -> type[Settings] | None:
    """The settings class of `method` (aligner.estimators.registry), or None if it registered none."""
    found = entry(method)
    return None if found is None or found.settings is None else resolve(found.settings)


def methods_with_settings() -> list[str]:
    """The registered methods that declare a settings class, sorted."""
    return sorted(m for m in METHODS if settings_class(m) is not None)


def describe(method: str) -> list[dict]:
    """The settings of `method`: one row per setting (name, unit, default, choices,
    doc). ValueError if the method has no settings class."""
    cls = settings_class(method)
    if cls is None:
        raise ValueError(f"method {method!r} declares no settings; methods with settings: {methods_with_settings()}")
    return cls.describe()


def format_settings(method: str) -> str:
    """describe(method) as text: per setting, a line with its name, unit, default and
    allowed values, then one with its meaning."""
    lines = [f"settings of method {method} (--set NAME=VALUE):"]
    for r in describe(method):
        unit = f" [{r['unit']}]" if r["unit"] else ""
        allowed = f"; {r['allowed']}" if r["allowed"] else ""
        lines.append(f"  {r['name']}{unit} = {r['default']!r}{allowed}")
        lines.append(f"      {r['doc']}")
    return "\n".join(lines)
