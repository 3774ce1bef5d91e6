"""`aligner.estimate`: one entry point for every estimator (formulation.md section 8).

    res = aligner.estimate(master, slave, method="differential", imu_samples=None, **settings)

master / slave: MasterData / ImuData, or a CSV path or a dict of arrays (read with
aligner.io.load_master / load_imu, which check them and name file, column and line of
any problem). imu_samples ("instant" | "mean-prev" | "mean-next") sets what an IMU
sample means for both IMUs; None keeps the containers' own (or "instant" when reading).

Methods are looked up in METHODS: name -> "module:function". A method function takes
(master: MasterData, slave: ImuData, **settings) and returns an EstimateResult. Adding a
method is one line in METHODS (or a call to register_method); nothing else here changes.
"""
from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Mapping

import numpy as np

from .columns import IMU_SAMPLES
from .data import ImuData, MasterData
from .result import EstimateResult

#: estimator name -> "module:function" (imported on first use).
METHODS: dict[str, str | Callable] = {
    "differential": "aligner.differential:estimate_differential",
    "windowed": "aligner.windowed:estimate_windowed",
    "imu": "aligner.imu_to_imu:estimate_imu",
    "kalman": "aligner.kalman:estimate_kalman",
}


def register_method(name: str, fn: Callable | str) -> None:
    """Make `fn` (or a "module:function" string) available as estimate(method=name)."""
    METHODS[str(name)] = fn


def known_methods() -> tuple[str, ...]:
    return tuple(sorted(METHODS))


def method_function(name: str) -> Callable:
    """The function registered for `name`; ValueError listing the known methods if none."""
    try:
        target = METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; known methods: {', '.join(known_methods())}") from None
    if callable(target):
        return target
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def _with_samples(imu: ImuData | None, samples: str | None) -> ImuData | None:
    if imu is None or samples is None or imu.samples == samples:
        return imu
    out = ImuData(imu.t_s, imu.f_b_mps2, imu.w_ib_b_radps, samples)
    out.source = getattr(imu, "source", "<memory>")
    return out


def _is_source(x) -> bool:
    return isinstance(x, (str, os.PathLike, Mapping))


def estimate(master, slave, method: str = "differential", imu_samples: str | None = None,
             **settings) -> EstimateResult:
    """Slave IMU biases from a master INS record and a slave IMU record.

    master: MasterData or a master CSV path / dict of arrays (formulation.md section 7:
    attitude rad ZYX, NED velocity m/s, lat/lon rad, h m; optionally its IMU). slave:
    ImuData or a slave CSV path / dict (body axes; f m/s^2, w rad/s). method: a key of
    METHODS. imu_samples: sample meaning for both IMUs, or None. settings: passed to the
    method (for "differential": aligner.differential.DifferentialSettings fields).

    Returns an EstimateResult: bias_acc_mps2, bias_gyro_radps (3,) body axes, their
    sigma, the series against time, observable flags, settings and method extras.
    Raises ValueError for an unknown method or setting, InputError for bad data.
    """
    fn = method_function(method)
    if imu_samples is not None and imu_samples not in IMU_SAMPLES:
        raise ValueError(f"imu_samples must be one of {IMU_SAMPLES}, got {imu_samples!r}")
    from .io import load_imu, load_master

    if _is_source(master):
        master = load_master(master, imu_samples=imu_samples or "instant")
    elif not isinstance(master, MasterData):
        raise TypeError(f"master must be MasterData, a CSV path or a dict, got {type(master).__name__}")
    elif imu_samples is not None and master.imu is not None and master.imu.samples != imu_samples:
        master = MasterData(nav=master.nav, imu=_with_samples(master.imu, imu_samples), source=master.source)
    if _is_source(slave):
        slave = load_imu(slave, imu_samples or "instant")
    elif not isinstance(slave, ImuData):
        raise TypeError(f"slave must be ImuData, a CSV path or a dict, got {type(slave).__name__}")
    else:
        slave = _with_samples(slave, imu_samples)
    return fn(master, slave, **settings)


def t10(t_s, estimates, truth, fraction: float = 0.1) -> np.ndarray:
    """T10 per axis (formulation.md section 5): the time after which |estimate - truth|
    <= fraction |truth| holds to the end of the series.

    t_s (N,): the series' times, s (measured from whatever origin they carry: an
    estimator whose first estimate comes at 1 s and is already inside the band has
    T10 = 1 s). estimates (N, m), truth (m,). Returns (m,): the time of the first sample
    of the final run inside the band; inf if the last sample is outside (never settled);
    NaN for an empty series. A NaN estimate counts as outside.
    """
    t = np.asarray(t_s, dtype=float)
    tr = np.asarray(truth, dtype=float).reshape(-1)
    out = np.full(tr.shape, np.nan)
    if len(t) == 0:
        return out
    est = np.asarray(estimates, dtype=float).reshape(len(t), tr.size)
    bad = ~(np.abs(est - tr) <= fraction * np.abs(tr))     # NaN counts as outside
    for j in range(tr.size):
        idx = np.flatnonzero(bad[:, j])
        if idx.size == 0:
            out[j] = t[0]
        elif idx[-1] == len(t) - 1:
            out[j] = np.inf
        else:
            out[j] = t[idx[-1] + 1]
    return out


def settling_time_s(t_s, estimates, truth, fraction: float = 0.1):
    """:func:`t10` measured from t_s[0], s: 0 if the band always holds, inf if it does
    not hold at the last epoch (never settled)."""
    t = np.asarray(t_s, dtype=float)
    return t10(t, estimates, truth, fraction) - t[0]
