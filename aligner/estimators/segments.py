"""A record as the estimators see it: gap-free segments whose estimates are combined.

A real record is cut into segments: at every gap longer than `max_gap_s`
(aligner.records.gaps) and, for long records, every `segment_s` (bounded memory; the INS-based
methods restart the slave INS from the master at each segment's first epoch). Each
method estimates on one segment at a time (its `estimate_segment`), and the segments'
estimates are combined here: the biases (and the optional unknowns) are common to all
segments, so their information adds.

:func:`estimate` is the runner every method's estimate_<method> calls: condition
(aligner.records.gaps), cut (:func:`cut`: equal pieces of at most segment_s), estimate each piece
in time order with the combination of the earlier ones as its prior, skip pieces too
short for the method, combine, and build the result with its segments, gaps, bridged
samples and the series combined and thinned. Two CSV files (aligner.records.chunks.CsvRecord)
are read a window of segment_s at a time: memory bounded by a window, not the record.
Memory kept per segment: its x, information and small extras; the series thinned as it
grows; details (the per-epoch output) only while there is one segment.

Unknown vector (SI units; order of UNKNOWNS, the ones present):
    bias_acc (3) m/s^2, bias_gyro (3) rad/s, slave body axes; misalignment (3) rad;
    lever_arm (3) m, master body axes; time_offset (1) s; axis_matrix_acc (6),
    axis_matrix_gyro (6): the symmetric axis matrices M_a, M_g (docs/sensor-model.md),
    dimensionless, as their SYM_ORDER entries xx, yy, zz, xy, xz, yz.
"""
from __future__ import annotations

import contextlib
import contextvars
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData
from ..core.errors import InputError
from ..core.reductions import median_step_s
from ..diagnostics.consistency import check
from ..records.chunks import CsvSource, master_window, piece_edges
from ..records.gaps import DROPOUT_STEPS, Gap, condition
from ..records.glitches import screen
from ..results.result import EstimateResult, build_result

#: unknown name -> number of components, in the order of the unknown vector
UNKNOWNS = (("bias_acc", 3), ("bias_gyro", 3), ("misalignment", 3), ("lever_arm", 3), ("time_offset", 1),
            ("axis_matrix_acc", 6), ("axis_matrix_gyro", 6))
#: the six entries of a symmetric axis matrix M (docs/sensor-model.md: the gauge) in the
#: unknown vector, as (row, column) pairs: xx, yy, zz, xy, xz, yz
SYM_ORDER = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
#: the unknowns that are symmetric 3x3 matrices, stored as their six SYM_ORDER entries
MATRIX_UNKNOWNS = ("axis_matrix_acc", "axis_matrix_gyro")


def sym_to_matrix(v) -> np.ndarray:
    """(3, 3) symmetric matrix from its six SYM_ORDER entries (xx, yy, zz, xy, xz, yz); works
    for values, sigmas (the off-diagonal twin gets the same sigma) and boolean flags."""
    v = np.asarray(v).reshape(6)
    m = np.empty((3, 3), dtype=v.dtype)
    for k, (i, j) in enumerate(SYM_ORDER):
        m[i, j] = m[j, i] = v[k]
    return m


def matrix_to_sym(m) -> np.ndarray:
    """The six SYM_ORDER entries of a (3, 3) matrix (its upper triangle and diagonal)."""
    m = np.asarray(m).reshape(3, 3)
    return np.array([m[i, j] for i, j in SYM_ORDER])
_SIZE = dict(UNKNOWNS)


def layout(unknowns) -> dict[str, slice]:
    """name -> slice of the unknown vector for the unknowns present (UNKNOWNS order)."""
    names = [n for n, _ in UNKNOWNS if n in set(unknowns)]
    if set(unknowns) - set(names):
        raise ValueError(f"unknowns must be among {[n for n, _ in UNKNOWNS]}, got {sorted(unknowns)}")
    out, k = {}, 0
    for n in names:
        out[n] = slice(k, k + _SIZE[n])
        k += _SIZE[n]
    return out


@dataclass
class SegmentEstimate:
    """One method's estimate on one gap-free segment.

    unknowns: the unknowns estimated (names of UNKNOWNS, in that order; bias_acc and
        bias_gyro always). x: (n,) their values, SI units (module docstring); NaN where
        the segment does not determine them. information: (n, n) the Fisher information
        of x from this segment (the inverse of its covariance where that exists;
        singular along unobservable directions). observable: (n,) booleans, the method's
        own flags for this segment. result: the method's EstimateResult on this segment
        alone (its series, consistency and extras). sequential: True when x and
        information already include the `prior` the method was given (a filter that
        carried the earlier segments' estimate forward): combine() then takes them as
        the combined estimate instead of adding them.
    """

    unknowns: tuple
    x: np.ndarray
    information: np.ndarray
    observable: np.ndarray
    result: EstimateResult
    sequential: bool = False

    def __post_init__(self) -> None:
        lay = layout(self.unknowns)
        n = sum(s.stop - s.start for s in lay.values())
        self.unknowns = tuple(lay)
        self.x = np.asarray(self.x, dtype=float).reshape(n)
        self.information = np.asarray(self.information, dtype=float).reshape(n, n)
        self.observable = np.asarray(self.observable, dtype=bool).reshape(n)
        if not np.all(np.isfinite(self.information)):
            raise ValueError("a segment's information matrix must be finite (zero where it knows nothing)")


@dataclass
class Combined:
    """The estimate of all segments so far: x (n,), covariance (n, n) (NaN rows and
    columns where unobservable), observable (n,), information (n, n), unknowns.

    carried_x (n,), carried_covariance (n, n): when the estimate is a sequential part's
    (a filter that carried the earlier segments as its prior), that filter's own state of
    every unknown it carried, flagged observable or not (NaN where it carried nothing);
    None otherwise. The flags decide what is reported; a filter continuing into the next
    segment starts from the carried state, so that what the earlier segments said about
    an unknown not yet flagged observable is not lost (its information still adds)."""

    unknowns: tuple
    x: np.ndarray
    covariance: np.ndarray
    observable: np.ndarray
    information: np.ndarray
    carried_x: np.ndarray | None = None
    carried_covariance: np.ndarray | None = None

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


def combine(parts: list[SegmentEstimate]) -> Combined:
    """The combined estimate of segments with common unknowns.

    Information adds: x = (sum I_i)^-1 sum I_i x_i over the observable subspace (an
    unknown is observable when any segment observes it). A sequential part (a filter
    that carried the earlier ones as its prior) replaces everything before it.
    """
    if not parts:
        raise ValueError("no segment to combine")
    unknowns = parts[0].unknowns
    if any(p.unknowns != unknowns for p in parts):
        raise ValueError("segments estimated different unknowns")
    start = max((i for i, p in enumerate(parts) if p.sequential), default=0)
    used = parts[start:]
    n = len(used[0].x)
    info = np.zeros((n, n))
    rhs = np.zeros(n)
    obs = np.zeros(n, dtype=bool)
    for p in used:
        x = np.where(np.isfinite(p.x), p.x, 0.0)
        info += p.information
        rhs += p.information @ x
        obs |= p.observable
    cov = np.full((n, n), math.nan)
    x = np.full(n, math.nan)
    k = np.flatnonzero(obs)
    if k.size:
        sub = info[np.ix_(k, k)]
        # scaled solve: the unknowns' units differ by orders of magnitude
        d = np.sqrt(np.where(np.diag(sub) > 0, np.diag(sub), 1.0))
        inv = np.linalg.pinv(sub / np.outer(d, d), rcond=1e-12) / np.outer(d, d)
        cov[np.ix_(k, k)] = inv
        x[k] = inv @ rhs[k]
    carried_x = carried_cov = None
    if len(used) == 1:
        # one segment: its own values (a method may report more than its information
        # matrix carries, e.g. an estimate refined after the last linearisation)
        x = np.where(obs, used[0].x, math.nan)
        if used[0].sequential:
            carried_x, carried_cov = _carried(used[0])
    return Combined(unknowns=unknowns, x=x, covariance=cov, observable=obs, information=info,
                    carried_x=carried_x, carried_covariance=carried_cov)


def _carried(part: SegmentEstimate) -> tuple[np.ndarray, np.ndarray]:
    """(x, covariance) of every unknown a sequential part carried (finite value, positive
    information), whatever its flag; NaN for the others."""
    n = len(part.x)
    k = np.flatnonzero(np.isfinite(part.x) & (np.diag(part.information) > 0))
    x = np.full(n, math.nan)
    cov = np.full((n, n), math.nan)
    if k.size:
        sub = part.information[np.ix_(k, k)]
        d = np.sqrt(np.diag(sub))
        inv = np.linalg.pinv(sub / np.outer(d, d), rcond=1e-12, hermitian=True) / np.outer(d, d)
        x[k] = part.x[k]
        cov[np.ix_(k, k)] = 0.5 * (inv + inv.T)
    return x, cov


def combine_consistency(entries: list[dict], remedy: str = "") -> dict:
    """The consistency entry of several segments (aligner.diagnostics.consistency.check entries of
    one kind): the statistics are chi-square / dof, so their dof-weighted mean over the
    total dof is the combined chi-square / dof, with the band of the total dof (and of the
    total noise dof when the noise was estimated)."""
    entries = [e for e in entries if e]
    if not entries:
        return {}
    if len(entries) == 1:
        return dict(entries[0])
    kinds = {e["kind"] for e in entries}
    if len(kinds) != 1:
        raise ValueError(f"segments report different consistency kinds: {sorted(kinds)}")
    dof = sum(int(e.get("dof", 0)) for e in entries)
    stat = sum(float(e["statistic"]) * int(e.get("dof", 0)) for e in entries) / dof if dof else math.nan
    dof_noise: list[Any] = [e.get("dof_noise") for e in entries]
    noise = sum(dof_noise) if all(v is not None for v in dof_noise) else None
    what = "the noise the method assumed in each segment"
    return check(stat, dof, kinds.pop(), what, remedy, dof_noise=noise)


# --- the runner ---------------------------------------------------------------------------
#: the result attribute holding each unknown (aligner.results.result)
RESULT_ATTRIBUTES = {"bias_acc": C.RESULT_BIAS_ACC, "bias_gyro": C.RESULT_BIAS_GYRO,
                     "misalignment": C.RESULT_MISALIGNMENT, "lever_arm": C.RESULT_LEVER_ARM,
                     "time_offset": C.RESULT_TIME_OFFSET, "axis_matrix_acc": C.RESULT_AXIS_MATRIX_ACC,
                     "axis_matrix_gyro": C.RESULT_AXIS_MATRIX_GYRO}
#: series_step_s = None: every row of the series for records of up to this many (slave)
#: epochs; longer records keep at most AUTO_SERIES_ROWS rows
AUTO_SERIES_MAX_EPOCHS = 60_000
AUTO_SERIES_ROWS = 20_000
#: what the InputError of a segment too short for the method says (aligner.io.csv_files.require_duration's
#: "record too short"): such a segment is skipped, listed with used = false
TOO_SHORT = "too short"
#: a value of a segment's extra is kept when it holds at most this many numbers or strings
#: (per-epoch arrays are not kept for a record of several segments)
EXTRA_MAX_ITEMS = 16


def too_short(exc: InputError) -> bool:
    """True for the InputError of a segment too short for the method (TOO_SHORT)."""
    return TOO_SHORT in str(exc.detail).lower()


def cut(master: MasterData, slave: ImuData, segment_s: float) -> list[tuple[MasterData, ImuData]]:
    """A gap-free segment cut into pieces of at most segment_s seconds, at slave sample
    epochs (aligner.records.chunks.piece_edges: equal pieces), each piece's master kept over its
    slave span plus aligner.records.gaps.SUPPORT_STEPS master samples beyond each end, or at the
    piece's epochs when the master is on the slave's clock (aligner.records.chunks.master_window).
    A segment no longer than segment_s is returned as it is (the same objects)."""
    t = np.asarray(slave.t_s, dtype=float)
    edges = piece_edges(float(t[0]), float(t[-1]), segment_s)
    if not edges:
        return [(master, slave)]
    lo, hi = float(master.nav.t_s[0]), float(master.nav.t_s[-1])
    if master.imu is not None:
        lo, hi = max(lo, float(master.imu.t_s[0])), min(hi, float(master.imu.t_s[-1]))
    bounds = [0, *np.searchsorted(t, edges, side="left").tolist(), len(t)]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        a, b = max(a, int(np.searchsorted(t, lo, side="left"))), min(b, int(np.searchsorted(t, hi, side="right")))
        if b - a < 2:
            continue
        s = slave.subset(slice(a, b))
        out.append((master_window(master, float(s.t_s[0]), float(s.t_s[-1]), epochs=s.t_s), s))
    return out


#: the progress callback of the estimates run inside reporting() (the methods call
#: estimate() without one)
_PROGRESS: contextvars.ContextVar = contextvars.ContextVar("aligner_segments_progress", default=None)


@contextlib.contextmanager
def reporting(progress):
    """Within the block, estimate() reports progress(fraction 0..1) after each segment
    (the methods' estimate_<method> do not pass one on): aligner.estimate(progress=...)
    and the CLI's progress bar."""
    token = _PROGRESS.set(progress)
    try:
        yield
    finally:
        _PROGRESS.reset(token)


def estimate(master, slave, settings, estimate_segment, *, method: str, progress=None):
    """A method's EstimateResult on a whole record: condition the record (aligner.records.gaps:
    one time origin, drop-outs bridged, split at gaps), cut segments longer than
    settings.segment_s (:func:`cut`), run `estimate_segment(master, slave, settings,
    prior)` on each in time order (prior: the Combined estimate of the segments before,
    or None), combine (:func:`combine`) and build the result.

    master, slave: MasterData and ImuData, or the handles of an aligner.records.chunks.CsvRecord
    (its .master and .slave): the CSV files are then read a window of segment_s at a time
    (bounded memory), each window checked by aligner.records.plausibility. settings: the
    method's settings (an aligner.core.settings.RecordSettings subclass instance).
    estimate_segment returns a SegmentEstimate. progress: optional callable(fraction
    0..1), called after each segment (default: the one of reporting(), if any).

    A segment the method cannot use (an InputError saying it is too short, TOO_SHORT)
    is skipped and listed with used = false; InputError when no segment is usable.
    A record of one segment gives that segment's own result (details included). Several:
    biases and optional unknowns from the combined information, their sigma from its
    inverse, observable where any segment observes; consistency combined
    (:func:`combine_consistency`); extra: the values the segments agree on, small values
    that differ listed per used segment under "per_segment" (per-epoch arrays dropped); no
    details. Either way the result carries `segments` ({start_s, end_s, epochs, used}, s
    on the record's time origin), `gaps` (aligner.records.gaps.Gap dicts) and `samples_bridged`,
    and the series: each segment's series combined with the segments before (per axis,
    information-weighted with the earlier combined estimate through the series' sigma; a
    sequential segment's is combined already), concatenated and thinned to one row per
    settings.series_step_s (None: every row up to AUTO_SERIES_MAX_EPOCHS epochs, else at
    most AUTO_SERIES_ROWS rows), the last row always kept.
    """
    if progress is None:
        progress = _PROGRESS.get()
    run = _Run(settings, estimate_segment, method, progress)
    if isinstance(master, CsvSource) or isinstance(slave, CsvSource):
        if not (isinstance(master, CsvSource) and isinstance(slave, CsvSource) and master.record is slave.record):
            raise TypeError("a CSV record's master and slave handles go together (aligner.records.chunks.CsvRecord)")
        record = master.record
        warned: set = set()
        for chunk in record.windows(settings.segment_s):
            if not chunk.overlaps():
                run.skip(chunk.slave, "no master samples over this window")
                if progress is not None:
                    progress((chunk.index + 1) / chunk.count)
                continue
            chunk.check(warned)
            run.chunk(chunk.master, chunk.slave, chunk.index, chunk.count)
        return run.result(master.source, slave.source)
    run.chunk(master, slave, 0, 1)
    return run.result(master.source, slave.source)


class _Run:
    """The state of one segments.estimate call."""

    def __init__(self, settings, estimate_segment, method: str, progress):
        self.settings, self.fn, self.method, self.progress = settings, estimate_segment, method, progress
        self.parts: list[SegmentEstimate] = []
        self.full: EstimateResult | None = None       # the first used segment's whole result
        self.kept: list[dict] = []                    # settings, consistency, small extra of each used one
        self.entries: list[dict] = []
        self.gaps: dict = {}
        self.bridging: list[str] = []
        self.glitches: list = []
        self.errors: list[InputError] = []
        self.series = _Series(settings.series_step_s)
        self.epochs = 0
        self.last_slave: tuple[float, float] | None = None  # (t, median step) of the previous chunk's end

    def chunk(self, master, slave, index: int, count: int) -> None:
        ts = np.asarray(slave.t_s, dtype=float)
        if self.last_slave is not None and ts.size:
            # a step across the cut between two windows of a CSV record: the windows are
            # separate segments anyway, so a drop-out or gap there is a split
            t_prev, h = self.last_slave
            dt = float(ts[0] - t_prev)
            if dt > DROPOUT_STEPS * h:
                gap = Gap("slave", t_prev, dt, max(int(round(dt / h)) - 1, 1), "split")
                self.gaps[(gap.stream, gap.start_s)] = gap
        if ts.size >= 2:
            self.last_slave = (float(ts[-1]), median_step_s(ts))
        try:
            cond = condition(master, slave, self.settings.max_gap_s)
        except InputError as exc:
            if count == 1:
                raise
            self.skip(slave, exc.detail)        # one window of a long record: nothing usable in it
            if self.progress is not None:
                self.progress((index + 1) / count)
            return
        for g in cond.gaps:
            self.gaps.setdefault((g.stream, g.start_s), g)   # a master gap in two windows' margins: once
        if cond.bridging not in self.bridging and any(g.action == "bridged" for g in cond.gaps):
            self.bridging.append(cond.bridging)
        segments = cond.segments
        if getattr(self.settings, "glitch_detection", False):
            # glitches left out once here, before any method: every method and backend
            # sees the same record (aligner.records.glitches)
            segments = []
            for m, s in cond.segments:
                found = screen(m, s, false_alarm=self.settings.glitch_false_alarm,
                               max_fraction=self.settings.glitch_max_fraction)
                self.glitches += found.glitches
                segments.append((found.master, found.slave))
        pieces = [p for m, s in segments for p in cut(m, s, self.settings.segment_s)]
        for k, (m, s) in enumerate(pieces):
            self.piece(m, s)
            if self.progress is not None:
                self.progress((index + (k + 1) / len(pieces)) / count)

    def skip(self, slave: ImuData, reason: str) -> None:
        """A window of a CSV record with no usable segment: listed, used false."""
        t = np.asarray(slave.t_s, dtype=float)
        self.entries.append({"start_s": float(t[0]), "end_s": float(t[-1]), "epochs": int(t.size), "used": False,
                             "reason": reason})
        self.epochs += int(t.size)

    def piece(self, master: MasterData, slave: ImuData) -> None:
        t = np.asarray(slave.t_s, dtype=float)
        entry: dict[str, Any] = {"start_s": float(t[0]), "end_s": float(t[-1]), "epochs": int(t.size), "used": False}
        self.entries.append(entry)
        self.epochs += int(t.size)
        prior = combine(self.parts) if self.parts else None
        try:
            part = self.fn(master, slave, self.settings, prior)
        except InputError as exc:
            if not too_short(exc):
                raise
            self.errors.append(exc)
            entry["reason"] = exc.detail
            return
        entry["used"] = True
        res = part.result
        self.series.add(_combined_series(res.series, prior, part.sequential))
        self.kept.append({"settings": res.settings, "consistency": res.consistency,
                          "extra": {k: v for k, v in res.extra.items() if _items(v) <= EXTRA_MAX_ITEMS}})
        self.full = res if not self.parts else None       # one segment's details only
        part.result = None                                # its series and details are not kept
        self.parts.append(part)

    def result(self, master_path: str, slave_path: str) -> EstimateResult:
        if not self.parts:
            if len(self.errors) == 1:
                raise self.errors[0]
            first = self.errors[0] if self.errors else None
            raise InputError(slave_path, C.TIME, None,
                              f"no segment of the record is long enough for the {self.method} method "
                              f"({len(self.entries)} segments of at most {self.settings.segment_s:g} s between "
                              f"the gaps)" + (f"; the first says: {first.detail}" if first else ""),
                              other_path=master_path)
        gaps = sorted(self.gaps.values(), key=lambda g: (g.start_s, g.stream))
        bridged = int(sum(g.missing for g in gaps if g.action == "bridged"))
        series = self.series.rows(self.epochs)
        if len(self.parts) == 1:
            res = self.full
            assert res is not None, "one used segment: its whole result is kept"
            res.series = series
        else:
            res = self._combined(series)
        if self.bridging:
            res.extra["bridging"] = " ".join(self.bridging)
        res.segments = [dict(e) for e in self.entries]
        res.gaps = [g.to_dict() for g in gaps]
        res.samples_bridged = bridged
        res.glitches = [g.to_dict() for g in sorted(self.glitches, key=lambda g: (g.start_s, g.stream))]
        res.check()
        return res

    def _combined(self, series: dict) -> EstimateResult:
        comb = combine(self.parts)
        lay = layout(comb.unknowns)
        sigma = comb.sigma
        values: dict[str, Any] = {}
        observable: dict = {}
        for name, sl in lay.items():
            attr = RESULT_ATTRIBUTES[name]
            if name in MATRIX_UNKNOWNS:
                values[attr], values["sigma_" + attr] = sym_to_matrix(comb.x[sl]), sym_to_matrix(sigma[sl])
                observable[name] = sym_to_matrix(comb.observable[sl])
                continue
            values[attr], values["sigma_" + attr] = comb.x[sl], sigma[sl]
            observable[name] = comb.observable[sl]
        extra = _merged_extra([k["extra"] for k in self.kept])
        used = len(self.parts)
        extra["combination_note"] = (
            f"{used} of {len(self.entries)} segments used; estimate and sigma from the sum of the segments' "
            "Fisher information (aligner.estimators.segments.combine); the series is each segment's combined with the "
            "segments before it, per axis; per-epoch arrays of the segments are not kept")
        entries = [k["consistency"] for k in self.kept]
        remedy = next((e["note"].split("the error; ", 1)[1] for e in entries
                       if e and not e.get("consistent", True) and "the error; " in e.get("note", "")),
                      "see the settings of the noise the method assumed (aligner estimate --list-settings)")
        settings = dict(self.kept[0]["settings"])
        for key in settings:
            # a setting a method filled in per segment (e.g. the noise densities it
            # estimated): no single value is true of the record, so the settings say
            # None and every segment's value is listed under extra["per_segment"]
            vals = [k["settings"].get(key) for k in self.kept]
            if not all(_same(v, vals[0]) for v in vals[1:]):
                settings[key] = None
                extra.setdefault("per_segment", {})[key] = vals
        return build_result(self.method, observable=observable, settings=settings,
                            series=series, extra=extra, consistency=combine_consistency(entries, remedy),
                            **values)


def _items(v) -> int:
    """How many numbers / strings a JSON-like value holds."""
    if isinstance(v, dict):
        return sum(_items(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return sum(_items(x) for x in v)
    if isinstance(v, np.ndarray):
        return int(v.size)
    return 1


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object))) and \
            type(a) is type(b)
    except (ValueError, TypeError):
        return a == b


def _merged_extra(extras: list[dict]) -> dict:
    """The extras of the used segments: a value all agree on as it is, the others (small
    ones) as a list over the used segments under "per_segment"."""
    out: dict = {}
    per: dict = {}
    keys = list(dict.fromkeys(k for e in extras for k in e))
    for k in keys:
        vals = [e.get(k) for e in extras]
        if all(_same(v, vals[0]) for v in vals[1:]):
            out[k] = vals[0]
        else:
            per[k] = vals
    if per:
        out["per_segment"] = per
    return out


def _combined_series(series: dict, prior: Combined | None, sequential: bool) -> dict:
    """A segment's series with each bias column replaced by its combination with the
    earlier segments' estimate `prior` (per axis: information-weighted mean through the
    series' sigma and the prior's marginal variance). Unchanged for the first segment, a
    sequential one (a filter that carried the prior), or a series without sigma."""
    if prior is None or sequential or not series:
        return series
    lay = layout(prior.unknowns)
    index = list(range(lay["bias_acc"].start, lay["bias_acc"].stop)) + \
        list(range(lay["bias_gyro"].start, lay["bias_gyro"].stop))
    out = dict(series)
    for j, (name, sname) in enumerate(zip(C.SERIES_BIAS, C.SERIES_SIGMA)):
        if name not in series or sname not in series:
            continue
        xp, vp = float(prior.x[index[j]]), float(prior.covariance[index[j], index[j]])
        if not (math.isfinite(xp) and math.isfinite(vp) and vp > 0):
            continue
        e, s = np.asarray(series[name], dtype=float), np.asarray(series[sname], dtype=float)
        ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = 1.0 / vp + np.where(ok, 1.0 / s ** 2, 0.0)
            value = (xp / vp + np.where(ok, e / s ** 2, 0.0)) / w
        out[name] = value
        out[sname] = 1.0 / np.sqrt(w)
    return out


class _Series:
    """The record's series, thinned as it grows (bounded memory): the first row of each
    step of `step_s` seconds from the first row, and the last row."""

    def __init__(self, step_s: float | None):
        self.step = step_s
        self.auto = step_s is None
        self.cols: dict[str, np.ndarray] = {}
        self.last: dict | None = None
        self.t0: float | None = None

    def add(self, series: dict) -> None:
        if not series or C.TIME not in series or len(series[C.TIME]) == 0:
            return
        if not self.cols:
            self.cols = {k: np.asarray(v, dtype=float) for k, v in series.items()}
            self.t0 = float(self.cols[C.TIME][0])
        else:
            n = len(series[C.TIME])
            self.cols = {k: np.concatenate([v, np.asarray(series[k], dtype=float) if k in series
                                            else np.full(n, math.nan)]) for k, v in self.cols.items()}
        self.last = {k: v[-1:] for k, v in self.cols.items()}
        if self.auto and self.step is None and len(self.cols[C.TIME]) > AUTO_SERIES_MAX_EPOCHS:
            self._auto_step()
        if self.step is not None:
            self._thin()

    def _auto_step(self) -> None:
        t = self.cols[C.TIME]
        self.step = max(float(t[-1] - t[0]), 1e-300) / (AUTO_SERIES_ROWS - 1)

    def _thin(self) -> None:
        t = self.cols[C.TIME]
        assert self.step is not None, "thinned only once the step is known"
        while True:
            b = np.floor((t - self.t0) / self.step)
            keep = np.r_[True, b[1:] != b[:-1]]
            if not self.auto or keep.sum() < AUTO_SERIES_ROWS:
                break
            self.step *= 2.0        # the first row of a doubled step is the first of its halves
        if not keep.all():
            self.cols = {k: v[keep] for k, v in self.cols.items()}

    def rows(self, epochs: int) -> dict:
        if not self.cols:
            return {}
        if self.auto and self.step is None and epochs > AUTO_SERIES_MAX_EPOCHS \
                and len(self.cols[C.TIME]) > AUTO_SERIES_ROWS:
            self._auto_step()
            self._thin()
        out = self.cols
        if self.last is not None and out[C.TIME][-1] != self.last[C.TIME][0]:
            out = {k: np.concatenate([v, self.last[k]]) for k, v in out.items()}
        return out
