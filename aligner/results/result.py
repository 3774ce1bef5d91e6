"""The estimate: what every estimator returns and what the CLI writes (docs/formulation.md sections 7, 8).

`EstimateResult` holds the slave's bias estimates with their one-sigma uncertainties,
which axes the maneuver made observable, the estimate series against time and,
when estimated, the optional unknowns. `to_json()` writes the result JSON of
docs/formulation.md section 7 (keys from aligner.core.columns.RESULT_*); `save_series()` writes
the series CSV.

NaN policy: JSON has no NaN. A value or sigma that is not finite is written as null, and
only on an axis flagged unobservable; a non-finite value on an observable axis is an
error (ValueError), never written silently; so is an infinite value anywhere in the
series (NaN there means "not yet available"). A result whose intermediates went
non-finite is refused before it is built (aligner.estimators.breakdown).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import columns as C
from ..io.output import write_text
from . import json_text

#: the observable-dict key and number of axes of each unknown, and its JSON value /
#: sigma keys, in the order the JSON lists them.
_VECTORS = (
    # attribute / JSON key,  sigma key,                    observable key,          axes
    (C.RESULT_BIAS_ACC, C.RESULT_SIGMA_ACC, C.OBSERVABLE_BIAS_ACC, 3),
    (C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_GYRO, C.OBSERVABLE_BIAS_GYRO, 3),
)
_OPTIONAL = (
    (C.RESULT_MISALIGNMENT, C.RESULT_SIGMA_MISALIGNMENT, C.OBSERVABLE_MISALIGNMENT, 3),
    (C.RESULT_LEVER_ARM, C.RESULT_SIGMA_LEVER_ARM, C.OBSERVABLE_LEVER_ARM, 3),
    (C.RESULT_TIME_OFFSET, C.RESULT_SIGMA_TIME_OFFSET, C.OBSERVABLE_TIME_OFFSET, 1),
    # 3x3 unknowns: value, sigma and flags are nested lists (rows) in the JSON
    (C.RESULT_AXIS_MATRIX_ACC, C.RESULT_SIGMA_AXIS_MATRIX_ACC, C.OBSERVABLE_AXIS_MATRIX_ACC, (3, 3)),
    (C.RESULT_AXIS_MATRIX_GYRO, C.RESULT_SIGMA_AXIS_MATRIX_GYRO, C.OBSERVABLE_AXIS_MATRIX_GYRO, (3, 3)),
)
_AXES = {obs: n for _, _, obs, n in _VECTORS + _OPTIONAL}


@dataclass(eq=False)
class EstimateResult:
    """Slave IMU bias estimates and their uncertainty.

    bias_acc_mps2: (3,) accelerometer bias b_a, slave body axes x, y, z, m/s^2.
    bias_gyro_radps: (3,) gyro bias b_g, slave body axes, rad/s.
    sigma_bias_acc_mps2, sigma_bias_gyro_radps: (3,) one-sigma uncertainty of each, same
        units; how it was computed goes in extra["sigma_note"] (or similar).
    method: the estimator ("differential", "windowed", "imu", ...).
    observable: per-axis booleans, {"bias_acc": [3 bools], "bias_gyro": [3 bools], ...};
        one entry per unknown reported (keys aligner.core.columns.OBSERVABLE_*). Required for
        every unknown present; an axis the maneuver does not determine is False and its
        value may be NaN.
    settings: the settings the estimator used (JSON-serialisable values).
    series: the estimate series against time, the series CSV's columns as (N,) arrays,
        keys aligner.core.columns.SERIES and optionally SERIES_SIGMA.
    misalignment_rad: optional (3,) mounting misalignment mu of the slave w.r.t. the
        master body axes (C_sb = I - [mu x], docs/formulation.md section 1), rad.
    lever_arm_m: optional (3,) position of the slave IMU relative to the master IMU,
        master body axes, m.
    time_offset_s: optional scalar, slave time stamp minus the master time of the same
        instant, s.
    sigma_misalignment_rad, sigma_lever_arm_m, sigma_time_offset_s: their one-sigma twins.
    axis_matrix_acc, axis_matrix_gyro: optional (3, 3) axis matrices M_a, M_g of the
        slave, f_s = (I + M_a) C_sb f + b_a (docs/sensor-model.md: scale-factor errors on
        the diagonal, axis misalignments off it, M symmetric), dimensionless; their
        observable flags are (3, 3) too; sigma_axis_matrix_acc, sigma_axis_matrix_gyro
        their one-sigma twins.
    consistency: whether the residuals agree with the noise the method assumed
        (aligner.diagnostics.consistency.check: statistic, band, consistent, dof, kind, note);
        written to the JSON under "consistency".
    extra: anything else worth keeping (e.g. the misalignment series, notes); written to
        the JSON under "extra" as JSON values (numpy arrays become lists and come back as
        lists from from_json).
    provenance: where the result came from (aligner.results.provenance.provenance: package
        version, input files with their sha256, every setting, time of the run); written
        under "provenance" when not empty.
    segments: the record's segments as aligner.estimators.segments.estimate cut them, a list of
        {"start_s", "end_s" (s, the record's time origin), "epochs" (slave samples),
        "used" (bool), and for an unused one "reason"}; samples_bridged (int): samples
        missing in drop-outs that were bridged; gaps: the drop-outs and gaps, a list of
        aligner.records.gaps.Gap dicts. Written under "segments", "samples_bridged", "gaps" when
        segments is not empty (every method's result; not a calibration's), with
        "gap_counts" (aligner.records.gaps.gap_counts of the gaps: per stream, drop-outs bridged,
        samples bridged, gaps split; recomputed from gaps when read).
    bias_mean: the bias's mean over the record with its sigma, keys
        columns.RESULT_BIAS_MEAN_KEYS ((3,) each, units of their names); the values in
        bias_acc_mps2 / bias_gyro_radps are the biases at the end of the record, their
        sigma covering a bias that wanders (aligner.estimators.wander); written as
        top-level keys when not empty.
    bias_instability: the random-walk density found in the record per axis, its units
        and how it was obtained (aligner.estimators.wander); written under
        "bias_instability" when not empty.
    glitches: the glitches left out (aligner.records.glitches.Glitch dicts: stream,
        quantity, start_s, samples, peak_sigma), in time order. Written under "glitches"
        with "glitch_count" (the samples left out; recomputed when read) when segments is
        not empty.
    details: the method's full output for the Python API (e.g. every epoch of the
        differential method's DifferentialOutput); never written to JSON.
    """

    bias_acc_mps2: np.ndarray
    bias_gyro_radps: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    method: str
    observable: dict
    settings: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)
    misalignment_rad: np.ndarray | None = None
    sigma_misalignment_rad: np.ndarray | None = None
    lever_arm_m: np.ndarray | None = None
    sigma_lever_arm_m: np.ndarray | None = None
    time_offset_s: float | None = None
    sigma_time_offset_s: float | None = None
    axis_matrix_acc: np.ndarray | None = None
    sigma_axis_matrix_acc: np.ndarray | None = None
    axis_matrix_gyro: np.ndarray | None = None
    sigma_axis_matrix_gyro: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    consistency: dict = field(default_factory=dict)
    segments: list = field(default_factory=list)
    samples_bridged: int = 0
    gaps: list = field(default_factory=list)
    bias_mean: dict = field(default_factory=dict)
    bias_instability: dict = field(default_factory=dict)
    glitches: list = field(default_factory=list)
    details: object = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for key, skey, obs, n in _VECTORS + _OPTIONAL:
            value, sigma = getattr(self, key), getattr(self, skey)
            if value is None:
                if sigma is not None:
                    raise ValueError(f"{skey} given without {key}")
                continue
            value = _vector(value, n, key)
            sigma = _vector(np.nan if sigma is None else sigma, n, skey)
            if n == 1:
                value, sigma = float(value[0]), float(sigma[0])
            setattr(self, key, value)
            setattr(self, skey, sigma)
        self.method = str(self.method)
        self.observable = _normalise_observable(self.observable, self._present())
        self.series = _normalise_series(self.series)
        self.settings = dict(self.settings)
        self.extra = dict(self.extra)
        self.provenance = dict(self.provenance or {})
        self.consistency = dict(self.consistency or {})
        self.segments = [dict(e) for e in (self.segments or [])]
        self.samples_bridged = int(self.samples_bridged or 0)
        self.gaps = [dict(g) for g in (self.gaps or [])]
        self.bias_mean = {k: _vector(v, 3, k) for k, v in (self.bias_mean or {}).items()}
        unknown = set(self.bias_mean) - set(C.RESULT_BIAS_MEAN_KEYS)
        if unknown:
            raise ValueError(f"bias_mean has unknown keys {sorted(unknown)}")
        self.bias_instability = dict(self.bias_instability or {})
        self.glitches = [dict(g) for g in (self.glitches or [])]
        self.check()

    def _present(self) -> list[tuple[str, str, str, int | tuple[int, int]]]:
        return [spec for spec in _VECTORS + _OPTIONAL if getattr(self, spec[0]) is not None]

    def check(self) -> None:
        """Raise ValueError if an observable axis has a non-finite value or sigma, or a
        negative sigma. Called on construction and before every write."""
        for key, skey, obs, n in self._present():
            value = np.atleast_1d(getattr(self, key)).reshape(-1)
            sigma = np.atleast_1d(getattr(self, skey)).reshape(-1)
            flags = np.asarray(self.observable[obs], dtype=bool).reshape(-1)
            for i in range(value.size):
                if not flags[i]:
                    continue
                if not np.isfinite(value[i]):
                    raise ValueError(f"{key}[{i}] is {value[i]} but the axis is flagged observable")
                if not np.isfinite(sigma[i]):
                    raise ValueError(f"{skey}[{i}] is {sigma[i]} but the axis is flagged observable")
            if np.any(sigma < 0):
                raise ValueError(f"{skey} has a negative sigma: {sigma}")
        for k, a in self.series.items():
            inf = np.isinf(a)
            if inf.any():
                bad = np.flatnonzero(inf)
                raise ValueError(f"series column {k!r} is {float(a[bad[0]])} at index {int(bad[0])}: an "
                                 "estimate is finite or NaN (not yet available), never infinite")

    # --- JSON -------------------------------------------------------------------------
    def to_dict(self, *, include_series: bool = False) -> dict:
        """The result as JSON-native values (docs/formulation.md section 7 keys).

        Non-finite values (only allowed on unobservable axes) become None. With
        include_series the series columns are added under "series" as lists.
        """
        self.check()
        out: dict = {}
        for key, skey, obs, n in self._present():
            out[key] = _json_number_or_list(getattr(self, key))
            out[skey] = _json_number_or_list(getattr(self, skey))
        out[C.RESULT_METHOD] = self.method
        out[C.RESULT_SETTINGS] = _jsonable(self.settings, C.RESULT_SETTINGS)
        out[C.RESULT_OBSERVABLE] = {k: list(v) for k, v in self.observable.items()}
        out[C.RESULT_EXTRA] = _jsonable(self.extra, C.RESULT_EXTRA)
        if self.consistency:
            out[C.RESULT_CONSISTENCY] = _jsonable(self.consistency, C.RESULT_CONSISTENCY)
        if self.segments:
            out[C.RESULT_SEGMENTS] = _jsonable(self.segments, C.RESULT_SEGMENTS)
            out[C.RESULT_SAMPLES_BRIDGED] = int(self.samples_bridged)
            out[C.RESULT_GAPS] = _jsonable(self.gaps, C.RESULT_GAPS)
            from ..records.gaps import gap_counts

            out[C.RESULT_GAP_COUNTS] = gap_counts(self.gaps)
            out[C.RESULT_GLITCHES] = _jsonable(self.glitches, C.RESULT_GLITCHES)
            out[C.RESULT_GLITCH_COUNT] = int(sum(int(g.get("samples", 0)) for g in self.glitches))
        for k, v in self.bias_mean.items():
            out[k] = _json_number_or_list(v)
        if self.bias_instability:
            out[C.RESULT_BIAS_INSTABILITY] = _jsonable(self.bias_instability, C.RESULT_BIAS_INSTABILITY)
        if self.provenance:
            out[C.RESULT_PROVENANCE] = _jsonable(self.provenance, C.RESULT_PROVENANCE)
        if include_series:
            out[C.RESULT_SERIES] = _jsonable(self.series, C.RESULT_SERIES)
        return out

    def to_json(self, *, include_series: bool = False, indent: int | None = 2) -> str:
        """The result JSON (docs/formulation.md section 7) as a string; floats exact (repr)."""
        # allow_nan=False: a NaN that slipped past the conversion fails loudly; with an indent
        # the same text by aligner.results.json_text (json's indenting encoder is pure Python)
        d = self.to_dict(include_series=include_series)
        return json.dumps(d, allow_nan=False) if indent is None else json_text.dumps(d, indent)

    def save_json(self, path, *, include_series: bool = False) -> None:
        """Write to_json() to path (UTF-8, trailing newline), atomically (aligner.io.output)."""
        write_text(path, self.to_json(include_series=include_series) + "\n")

    def save_series(self, path) -> None:
        """Write the series CSV (aligner.core.columns.SERIES, then any SERIES_SIGMA columns)."""
        from ..io.csv_writers import write_series_csv

        write_series_csv(path, self.series)

    @classmethod
    def from_dict(cls, d: dict) -> "EstimateResult":
        """Inverse of to_dict: None -> NaN in the value and sigma fields."""
        known = {C.RESULT_METHOD, C.RESULT_SETTINGS, C.RESULT_OBSERVABLE, C.RESULT_EXTRA,
                 C.RESULT_SERIES, C.RESULT_PROVENANCE, C.RESULT_CONSISTENCY, *C.RESULT_RECORD_KEYS,
                 *C.RESULT_BIAS_MEAN_KEYS, C.RESULT_BIAS_INSTABILITY}
        kwargs: dict = {}
        for key, skey, obs, n in _VECTORS + _OPTIONAL:
            known |= {key, skey}
            if key in d:
                kwargs[key] = _from_json_number_or_list(d[key])
                kwargs[skey] = _from_json_number_or_list(d.get(skey))
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown result keys: {sorted(unknown)}")
        for key in (C.RESULT_BIAS_ACC, C.RESULT_BIAS_GYRO, C.RESULT_METHOD, C.RESULT_OBSERVABLE):
            if key not in d:
                raise ValueError(f"result JSON lacks {key!r}")
        series = {k: np.asarray(v, dtype=float) for k, v in d.get(C.RESULT_SERIES, {}).items()}
        return cls(method=d[C.RESULT_METHOD], observable=d[C.RESULT_OBSERVABLE],
                   settings=d.get(C.RESULT_SETTINGS, {}), extra=d.get(C.RESULT_EXTRA, {}),
                   provenance=d.get(C.RESULT_PROVENANCE, {}),
                   consistency=d.get(C.RESULT_CONSISTENCY, {}), series=series,
                   segments=d.get(C.RESULT_SEGMENTS, []), samples_bridged=d.get(C.RESULT_SAMPLES_BRIDGED, 0),
                   gaps=d.get(C.RESULT_GAPS, []), glitches=d.get(C.RESULT_GLITCHES, []),
                   bias_mean={k: _from_json_number_or_list(d[k]) for k in C.RESULT_BIAS_MEAN_KEYS if k in d},
                   bias_instability=d.get(C.RESULT_BIAS_INSTABILITY, {}), **kwargs)

    @classmethod
    def from_json(cls, text: str) -> "EstimateResult":
        """Parse to_json() output back into an EstimateResult."""
        return cls.from_dict(json.loads(text))


# --- the one builder ----------------------------------------------------------------------
def bias_series(t_s, est, sigma=None) -> dict:
    """The series dict of a result: time t_s (N,), the six bias estimates est (N, 6:
    acc x y z m/s^2, gyro x y z rad/s; columns.SERIES_BIAS order) and, when given,
    their sigma (N, 6; columns.SERIES_SIGMA)."""
    est = np.asarray(est, dtype=float)
    series = {C.TIME: np.asarray(t_s, dtype=float)}
    for j, name in enumerate(C.SERIES_BIAS):
        series[name] = est[:, j]
    if sigma is not None:
        sigma = np.asarray(sigma, dtype=float)
        for j, name in enumerate(C.SERIES_SIGMA):
            series[name] = sigma[:, j]
    return series


def build_result(method: str, *, bias_acc_mps2, bias_gyro_radps, sigma_bias_acc_mps2, sigma_bias_gyro_radps,
                 observable: dict | None = None, settings: dict | None = None, series: dict | None = None,
                 extra: dict | None = None, details=None, hide_unobservable: bool = True,
                 consistency: dict | None = None, **optional) -> EstimateResult:
    """The EstimateResult of any method: every estimator and every calibration builds
    its result here.

    The biases (3,) with their sigma (3,) in the units of their names; optional
    unknowns as keywords (misalignment_rad, lever_arm_m, time_offset_s and their
    sigma_*). observable: per-unknown flags (keys columns.OBSERVABLE_*); an unknown
    without an entry is observable on the axes whose value and sigma are finite.
    hide_unobservable: the value of an axis flagged unobservable becomes NaN (written as
    null), so that no undetermined number is reported; its sigma is kept. consistency:
    aligner.diagnostics.consistency.check's entry (whether the residuals agree with the noise).
    """
    values = dict(bias_acc_mps2=bias_acc_mps2, bias_gyro_radps=bias_gyro_radps,
                  sigma_bias_acc_mps2=sigma_bias_acc_mps2, sigma_bias_gyro_radps=sigma_bias_gyro_radps)
    for key in optional:
        if key not in {k for spec in _OPTIONAL for k in spec[:2]}:
            raise TypeError(f"build_result got an unknown unknown {key!r}")
    values.update(optional)
    flags = dict(observable or {})
    for key, skey, obs, n in _VECTORS + _OPTIONAL:
        if values.get(key) is None:
            continue
        v = _vector(values[key], n, key)
        sg = _vector(np.nan if values.get(skey) is None else values[skey], n, skey)
        ok = np.asarray(flags[obs], dtype=bool).reshape(v.shape) if obs in flags else np.isfinite(v) & np.isfinite(sg)
        flags[obs] = ok.tolist()
        if hide_unobservable:
            v = np.where(ok, v, np.nan)
        values[key], values[skey] = (float(v[0]), float(sg[0])) if n == 1 else (v, sg)
    return EstimateResult(method=method, observable=flags, settings=dict(settings or {}),
                          series=dict(series or {}), extra=dict(extra or {}), details=details,
                          consistency=dict(consistency or {}), **values)


# --- helpers ------------------------------------------------------------------------------
def _vector(x, n, name: str) -> np.ndarray:
    if isinstance(n, tuple):  # a matrix unknown: shape n, a scalar fills it
        a = np.array(x, dtype=float)
        a = np.full(n, float(a)) if a.ndim == 0 else a
        if a.shape != n:
            raise ValueError(f"{name} must have shape {n}, got shape {np.shape(x)}")
        return a
    a = np.array(x, dtype=float).reshape(-1)
    if a.size == 1 and n > 1 and np.ndim(x) == 0:
        a = np.full(n, a[0])  # a scalar NaN/None stands for "not computed" on every axis
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} element(s), got shape {np.shape(x)}")
    return a


def _normalise_observable(obs: dict, present) -> dict:
    if not isinstance(obs, dict):
        raise ValueError(f"observable must be a dict of per-axis booleans, got {type(obs).__name__}")
    out = {}
    for k, v in obs.items():
        if isinstance(_AXES.get(k), tuple):  # a matrix unknown: (3, 3) flags, kept nested
            a = np.asarray(v, dtype=bool)
            if a.shape != _AXES[k]:
                raise ValueError(f"observable[{k!r}] must have {_AXES[k]} flags, got shape {a.shape}")
            out[str(k)] = a.tolist()
            continue
        flags = [bool(b) for b in np.atleast_1d(np.asarray(v, dtype=bool))]
        if k in _AXES and len(flags) != _AXES[k]:
            raise ValueError(f"observable[{k!r}] must have {_AXES[k]} flag(s), got {len(flags)}")
        out[str(k)] = flags
    for key, skey, obs_key, n in present:
        if obs_key not in out:
            raise ValueError(f"{key} is reported but observable has no {obs_key!r} entry")
    return out


def _normalise_series(series: dict) -> dict:
    allowed = C.SERIES + C.SERIES_SIGMA
    out = {}
    n = None
    for k, v in series.items():
        if k not in allowed:
            raise ValueError(f"series column {k!r} is not one of {allowed}")
        a = np.asarray(v, dtype=float)
        if a.ndim != 1 or (n is not None and a.shape[0] != n):
            raise ValueError(f"series column {k!r} must be 1-D with the length of the others")
        n = a.shape[0]
        out[k] = a
    return out


def _json_number_or_list(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if np.ndim(x) == 2:
        return [_json_number_or_list(row) for row in np.asarray(x, dtype=float)]
    return [float(v) if np.isfinite(v) else None for v in np.asarray(x, dtype=float)]


def _from_json_number_or_list(x):
    if x is None:
        return np.nan
    if isinstance(x, list):
        if x and isinstance(x[0], list):
            return np.array([[np.nan if v is None else v for v in row] for row in x], dtype=float)
        return np.array([np.nan if v is None else v for v in x], dtype=float)
    return float(x)


def _jsonable(x, where: str):
    """numpy -> JSON-native, recursively; non-finite floats -> None."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v, f"{where}.{k}") for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v, where) for v in x]
    if isinstance(x, np.ndarray):
        if x.dtype == np.float64 and x.size and np.isfinite(x).all():
            return x.tolist()       # Python floats already, none to make None: what the recursion gives
        return _jsonable(x.tolist(), where)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"{where}: {type(x).__name__} is not JSON-serialisable")
