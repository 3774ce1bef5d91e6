"""`aligner.estimate`: one entry point for every estimator (docs/formulation.md section 8).

    res = aligner.estimate(master, slave, method=None, imu_samples=None, **settings)

master / slave: MasterData / ImuData, or a CSV path or a dict of arrays (read with
aligner.io.csv_files.load_master / load_imu, which check them and name file, column and line of
any problem). imu_samples ("instant" | "mean-prev" | "mean-next") sets what an IMU
sample means for both IMUs; None keeps the containers' own (or "instant" when reading).

Methods are looked up in METHODS (aligner.estimators.registry: name -> its function and settings
class). A method function takes (master: MasterData, slave: ImuData, **settings) and
returns an EstimateResult. Adding a method is one line in METHODS (or a call to
register_method); nothing else here changes.
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping

from ..core.columns import IMU_SAMPLES, INSTANT
from ..core.data import ImuData, MasterData
from ..diagnostics.metrics import settling_time_s, t10  # noqa: F401  (re-exported: the figures of merit's old home)
from ..results.result import EstimateResult
from .registry import METHODS, Method, entry, resolve


def register_method(name: str, fn: Callable | str, settings=None) -> None:
    """Make `fn` (or a "module:function" string) available as estimate(method=name);
    settings: its aligner.core.settings.Settings class, if it declares one (then
    `--list-settings` and the Monte Carlo know its settings)."""
    METHODS[str(name)] = Method(fn, settings)


def known_methods() -> tuple[str, ...]:
    return tuple(sorted(METHODS))


def method_function(name: str) -> Callable:
    """The function registered for `name`; ValueError listing the known methods if none."""
    found = entry(name)
    if found is None:
        raise ValueError(f"unknown method {name!r}; known methods: {', '.join(known_methods())}")
    return resolve(found.function)


def default_method(master: MasterData) -> tuple[str, str]:
    """The method estimate(method=None) uses for this master, and why: "imu" (the direct
    regression, fastest) when the master carries its own IMU, else "differential"."""
    has_imu = getattr(master, "has_imu", None)      # a CSV handle (aligner.records.chunks) knows from the header
    if has_imu is None:
        has_imu = master.imu is not None
    if has_imu:
        return "imu", "the master has its IMU"
    return "differential", "the master has no IMU"


def _with_samples(imu: ImuData | None, samples: str | None) -> ImuData | None:
    if imu is None or samples is None or imu.samples == samples:
        return imu
    return dataclasses.replace(imu, samples=samples)


def _in_memory(master, slave, imu_samples, load_master, load_imu):
    """(MasterData, ImuData) from data or sources (dicts, paths), with imu_samples applied."""
    if _is_source(master):
        master = load_master(master, imu_samples=imu_samples or INSTANT)
    elif not isinstance(master, MasterData):
        raise TypeError(f"master must be MasterData, a CSV path or a dict, got {type(master).__name__}")
    elif imu_samples is not None and master.imu is not None and master.imu.samples != imu_samples:
        master = dataclasses.replace(master, imu=_with_samples(master.imu, imu_samples))
    if _is_source(slave):
        slave = load_imu(slave, imu_samples or INSTANT)
    elif not isinstance(slave, ImuData):
        raise TypeError(f"slave must be ImuData, a CSV path or a dict, got {type(slave).__name__}")
    else:
        slave = _with_samples(slave, imu_samples)
    return master, slave


def reads_windows(fn: Callable) -> bool:
    """Whether a method function runs through aligner.estimators.segments.estimate, which reads a CSV
    record a window at a time: its module has `estimate_segment` (the methods of METHODS
    do); any other gets the record read whole."""
    import sys

    return callable(getattr(sys.modules.get(getattr(fn, "__module__", ""), None), "estimate_segment", None))


def _is_source(x) -> bool:
    return isinstance(x, (str, os.PathLike, Mapping))


def estimate(master, slave, method: str | None = None, imu_samples: str | None = None,
             progress: Callable | None = None, **settings) -> EstimateResult:
    """Slave IMU biases from a master INS record and a slave IMU record.

    master: MasterData or a master CSV path / dict of arrays (docs/formulation.md section 7:
    attitude rad ZYX, NED velocity m/s, lat/lon rad, h m; optionally its IMU). slave:
    ImuData or a slave CSV path / dict (body axes; f m/s^2, w rad/s). method: a key of
    METHODS, or None for :func:`default_method` (imu when the master carries its IMU,
    else differential; the CLI chooses the same way). imu_samples: sample meaning for
    both IMUs, or None. progress: optional callable(fraction 0..1), called after each
    segment of the record (aligner.estimators.segments.reporting). settings: passed to the method
    (the fields of its settings class, aligner.estimators.registry.settings_class(method)).

    Two CSV paths are read a window of segment_s at a time (aligner.records.chunks.CsvRecord),
    never whole: bounded memory however long the record; the plausibility checks run
    on each window. A dict, or a path next to in-memory data, is read whole.

    Returns an EstimateResult: bias_acc_mps2, bias_gyro_radps (3,) body axes, their
    sigma, the series against time, observable flags, settings and method extras.
    Raises ValueError for an unknown method or setting, InputError for bad data
    (aligner.io.csv_files's checks, then aligner.records.plausibility's), EstimationError when the method
    breaks down on the data (aligner.estimators.breakdown).
    """
    if method is not None:
        method_function(method)          # an unknown method fails before any file is read
    if imu_samples is not None and imu_samples not in IMU_SAMPLES:
        raise ValueError(f"imu_samples must be one of {IMU_SAMPLES}, got {imu_samples!r}")
    from ..io.csv_files import load_imu, load_master
    from ..records.chunks import CsvRecord, CsvSource

    if isinstance(master, (str, os.PathLike)) and isinstance(slave, (str, os.PathLike)):
        record = CsvRecord(master, slave, imu_samples or INSTANT)
        master, slave = record.master, record.slave
    elif isinstance(master, CsvSource) and imu_samples is not None and master.record.imu_samples != imu_samples:
        record = CsvRecord(master.record.master_path, master.record.slave_path, imu_samples)
        master, slave = record.master, record.slave
    if isinstance(master, CsvSource) != isinstance(slave, CsvSource):
        # a CSV handle next to in-memory data: read it whole
        master = master.load() if isinstance(master, CsvSource) else master
        slave = slave.load() if isinstance(slave, CsvSource) else slave
    if not isinstance(master, CsvSource):   # else read by aligner.estimators.segments, a window at a time
        master, slave = _in_memory(master, slave, imu_samples, load_master, load_imu)
    if method is None:
        method = default_method(master)[0]
    fn = method_function(method)
    if isinstance(master, CsvSource) and not reads_windows(fn):
        master, slave = master.record.load()
    from .breakdown import run_checked
    from .segments import reporting

    # plausibility checks first; numerical breakdowns become EstimationError
    from .wander import with_bias_history

    with reporting(progress):
        res = run_checked(method, fn, master, slave, settings)
    # the biases at the end of the record and their mean, each with a sigma that covers a
    # bias that wanders (aligner.estimators.wander)
    return with_bias_history(res)
