"""A record as it comes from a vehicle: one time origin, drop-outs bridged, split at gaps.

:func:`condition` (called by aligner.estimators.segments.estimate before any method runs) turns a
master and a slave record into gap-free segments:

1. Time origin. The two records may carry different ``time_origin_s`` (whole seconds,
   e.g. Unix or GPS seconds; t_s relative to it). Both are expressed relative to the
   slave's origin: the master's t_s gets the difference of the whole seconds added in
   float64. That difference is exact (an integer below 2^53 s); the sum is rounded once,
   to the float64 spacing of the result (2e-16 s per second of record), so nothing of
   the stamps' microseconds is lost. The slave's t_s is kept bit for bit.

2. Steps. Per stream -- the slave IMU, the master navigation solution and the master
   IMU when present (one stream with the navigation when its epochs are the same) --
   the median step h is the nominal step. Jitter within +-10 % of h is normal sampling.
   A step dt with 1.5 h < dt <= threshold, threshold = max(max_gap_s, 2.5 h), is a
   drop-out, bridged; dt > threshold is a gap, where the record is split. The number of
   samples missing in a step is round(dt / h) - 1 (at least 1).

3. Bridging a drop-out.
   - "instant" samples and the master's navigation solution: nothing is invented; the
     longer step is used as it is (the slave INS integrates over each real step, the
     master is resampled by splines on its real epochs). Their missing samples are
     counted in ``samples_bridged``.
   - interval means ("mean-prev" / "mean-next"): a sample is the mean over its own
     interval, and a longer step would stretch the interval of the sample next to the
     drop-out over time it did not measure. So the m missing samples are put back at
     evenly spaced epochs t_a + j dt / (m + 1), j = 1..m, between the recorded epochs
     t_a and t_b, their values interpolated linearly from the two neighbours,
     x_j = (1 - w_j) x_a + w_j x_b with w_j = j / (m + 1) (the cell centres are evenly
     spaced too, so this is linear interpolation in time of the cell means). They are
     flagged in ImuData.bridged. The recorded sample next to the drop-out (the one
     after it for mean-prev, the one before it for mean-next) keeps its own interval,
     now one (shorter, true) step long.

   Noise of a bridged sample (BRIDGED_VARIANCE_FACTOR). Take white noise of variance
   s^2 per sample on top of a slowly varying signal. The sensor would have delivered
   x_j = mu_j + n_j; the bridge gives (1 - w) x_a + w x_b, so its error against the
   sample the sensor would have delivered is (1 - w) n_a + w n_b - n_j (the signal's
   interpolation error is O(h^2 x''), negligible against the noise), of variance

       s^2 (1 + (1 - w)^2 + w^2)         (:func:`bridged_variance_factor`)

   = 1.5 s^2 for a single missing sample (w = 1/2): BRIDGED_VARIANCE_FACTOR = 1.5, the
   factor an estimator applies to a bridged sample's noise variance. Longer drop-outs
   give 1.5 .. 2 per sample, the run's mean 1 + (2m + 1) / (3 (m + 1)) <= 5/3 (m
   missing samples). An estimator multiplies a bridged sample's noise variance by
   BRIDGED_VARIANCE_FACTOR. The bridged error is correlated with the neighbours' noise
   (it is built from it): an estimator that takes samples as independent sees the
   right variance per sample, not the covariance between neighbours. What that means
   for a sum (an INS integrating the samples): against the motion, the sum of the
   noise over the drop-out and its two measured neighbours is (1 + m/2)(n_a + n_b), of
   variance (m + 2)^2 / 2 s^2, where independent samples with the factor above would
   give (2 + 1.5 m) s^2 (:func:`integrated_variance_factor` gives the factor per bridged
   sample that makes the sum right, (m + 4) / 2: 2.5 for one missing sample).
   tests/test_gaps.py checks both by Monte Carlo.

4. Gaps. A step longer than the threshold in either stream splits the record. Each
   segment is the slave's samples between two gaps (a master gap removes the slave
   samples inside it) and inside the master's span, with the master kept over the
   slave's span plus up to SUPPORT_STEPS master samples beyond each end where the
   master has them without a gap (support for the resampling, which trims
   aligner.records.epochs.RESAMPLE_EDGE_STEPS master steps at each end) -- unless the segment's
   slave epochs are a run of the master's own (one clock, no drop-out bridged): the
   master is then those very rows, and needs no resampling. A stretch of fewer
   than MIN_SEGMENT_SAMPLES slave samples is no usable segment: it is dropped and
   listed among the gaps (action "dropped"). A record without gap, drop-out or origin
   difference is returned as it is (the very same objects).

   Slave samples outside the master's span (before its first or after its last epoch)
   are in no segment: a segment is the span the methods actually use.

Report: ``gaps`` (list of :class:`Gap`, JSON through Gap.to_dict), ``samples_bridged``
(samples inserted plus samples missing in drop-outs of streams that need no invented
sample: the sum of ``missing`` over the bridged gaps), per stream and kind
:func:`gap_counts` (the result's ``gap_counts``), and ``bridging`` (one sentence).
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InputError
from ..core.reductions import median_step_s
from ..core.validate import check_times
from ..io.csv_files import source_of
from .epochs import RESAMPLE_EDGE_STEPS, master_subset, run_of
from .resample import common_interval

#: variance of a bridged interval-mean sample's error over a measured sample's noise
#: variance, white noise, one missing sample (module docstring, item 3)
BRIDGED_VARIANCE_FACTOR = 1.5

#: a step up to this many median steps is sampling (jitter up to +-10 % stays far below)
DROPOUT_STEPS = 1.5
#: a step longer than max(max_gap_s, GAP_STEPS median steps) is a gap
GAP_STEPS = 2.5
#: fewest slave samples a segment needs to be used
MIN_SEGMENT_SAMPLES = 8
#: master samples kept beyond each end of a segment's slave span, where they exist
SUPPORT_STEPS = RESAMPLE_EDGE_STEPS + 2

ACTIONS = ("bridged", "split", "dropped")
STREAMS = ("master", "slave")


def bridged_variance_factor(w) -> np.ndarray:
    """Variance factor of a sample bridged at weight w = j / (m + 1) between its two
    neighbours (module docstring): 1 + (1 - w)^2 + w^2."""
    w = np.asarray(w, dtype=float)
    return 1.0 + (1.0 - w) ** 2 + w ** 2


def integrated_variance_factor(m) -> np.ndarray:
    """Per-sample variance factor of m bridged samples (one drop-out) that makes the
    variance of the sum over the drop-out and its two neighbours right, for white noise
    (module docstring): (m + 4) / 2."""
    return (np.asarray(m, dtype=float) + 4.0) / 2.0


def bridged_step_variance(bridged, samples: str) -> np.ndarray | None:
    """(N-1,) the noise variance of each step [t_k, t_k+1] over a measured step's, from
    the bridged flags (N,) of ImuData.bridged (None, or no sample flagged: None). A step
    integrates the sample covering it: mean-prev sample k+1, mean-next sample k, and for
    instant samples the two at its ends, half each (the INS and the models interpolate
    between samples); a bridged sample's error variance is BRIDGED_VARIANCE_FACTOR times
    a measured one's, so the step's is that factor (instant: the mean of its two ends'
    factors). A step whose factor exceeds 1 is one a bridged sample enters."""
    if bridged is None:
        return None
    b = np.asarray(bridged, dtype=bool)
    if not b.any():
        return None
    v = np.where(b, BRIDGED_VARIANCE_FACTOR, 1.0)
    if samples == C.MEAN_PREV:
        return v[1:].copy()
    if samples == C.MEAN_NEXT:
        return v[:-1].copy()
    return 0.5 * (v[:-1] + v[1:])


@dataclass
class Gap:
    """A drop-out or gap in one stream.

    stream: "master" | "slave". start_s: relative time (the common origin) of the last
    sample before it, s. length_s: the step across it, s. missing: samples missing in it
    (round(length / median step) - 1), or for action "dropped" the slave samples of a
    stretch too short to use. action: "bridged" (drop-out), "split" (the record is
    split there) or "dropped" (a stretch between gaps too short for a segment: start_s
    its first sample, length_s its span).
    """

    stream: str
    start_s: float
    length_s: float
    missing: int
    action: str

    def to_dict(self) -> dict:
        return {"stream": self.stream, "start_s": float(self.start_s), "length_s": float(self.length_s),
                "missing": int(self.missing), "action": self.action}


@dataclass
class Conditioned:
    """condition()'s result: segments [(MasterData, ImuData)] in time order (gap-free,
    one time origin), gaps (list of Gap, in time order), samples_bridged (int) and
    bridging (one sentence saying how drop-outs were bridged)."""

    segments: list[tuple[MasterData, ImuData]]
    gaps: list[Gap]
    samples_bridged: int
    bridging: str


# --- steps -------------------------------------------------------------------------------
def _check_increasing(t: np.ndarray, path: str) -> None:
    if t.size < 2:
        raise InputError(path, C.TIME, max(t.size, 1), f"record too short: {t.size} record(s); at least 2 "
                         "are needed for a time step")
    check_times(path, t)


def classify(t_s, max_gap_s: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Steps of one stream: (median step h, s; drop-out step indices; gap step indices;
    missing samples per step (N-1,)). Step k is t[k+1] - t[k]."""
    t = np.asarray(t_s, dtype=float)
    dt = np.diff(t)
    h = median_step_s(t)
    threshold = max(float(max_gap_s), GAP_STEPS * h)
    missing = np.maximum(np.rint(dt / h).astype(np.int64) - 1, 1)
    drop = np.flatnonzero((dt > DROPOUT_STEPS * h) & (dt <= threshold))
    gap = np.flatnonzero(dt > threshold)
    return h, drop, gap, missing


def bridge_means(imu: ImuData, steps: np.ndarray, missing: np.ndarray) -> ImuData:
    """Interval-mean samples with the drop-outs at step indices `steps` (m = missing[k]
    samples each) put back: evenly spaced epochs, values interpolated linearly from the
    neighbours, flagged bridged (module docstring, item 3). Instant samples: unchanged."""
    if imu.samples == C.INSTANT or steps.size == 0:
        return imu
    t = np.asarray(imu.t_s, dtype=float)
    f = np.asarray(imu.f_b_mps2, dtype=float)
    w = np.asarray(imu.w_ib_b_radps, dtype=float)
    m = missing[steps]
    k = np.repeat(steps, m)                                  # the sample before each insert
    j = np.concatenate([np.arange(1, mi + 1) for mi in m]) if m.size else np.zeros(0)
    frac = j / np.repeat(m + 1, m)                           # w_j = j / (m + 1)
    t_new = t[k] + frac * (t[k + 1] - t[k])
    f_new = (1 - frac)[:, None] * f[k] + frac[:, None] * f[k + 1]
    w_new = (1 - frac)[:, None] * w[k] + frac[:, None] * w[k + 1]
    old_flags = np.zeros(len(t), bool) if imu.bridged is None else imu.bridged
    pos = k + 1                                              # np.insert: before index k + 1
    return dataclasses.replace(
        imu, t_s=np.insert(t, pos, t_new), f_b_mps2=np.insert(f, pos, f_new, axis=0),
        w_ib_b_radps=np.insert(w, pos, w_new, axis=0),
        bridged=np.insert(old_flags, pos, np.ones(len(t_new), bool)))


def _nav_subset(nav: NavSolution, index) -> NavSolution:
    return NavSolution(t_s=nav.t_s[index], rpy_rad=nav.rpy_rad[index], v_ned_mps=nav.v_ned_mps[index],
                       lat_rad=nav.lat_rad[index], lon_rad=nav.lon_rad[index], h_m=nav.h_m[index])


def _shifted_nav(nav: NavSolution, shift: float) -> NavSolution:
    return dataclasses.replace(nav, t_s=np.asarray(nav.t_s, dtype=float) + shift)


# --- the record -------------------------------------------------------------------------
def condition(master: MasterData, slave: ImuData, max_gap_s: float) -> Conditioned:
    """The record as gap-free segments on one time origin, drop-outs bridged.

    master: MasterData (its nav and optional IMU, t_s relative to master.time_origin_s);
    slave: ImuData (t_s relative to slave.time_origin_s); max_gap_s: s, a step longer
    than max(max_gap_s, 2.5 median steps) splits the record. Returns a
    :class:`Conditioned`; the rules are the module docstring's. Raises InputError (file,
    column t_s, line) for time that is not finite and strictly increasing, when the
    records do not overlap, or when no stretch of MIN_SEGMENT_SAMPLES slave samples is
    left between the gaps.
    """
    ok = (isinstance(max_gap_s, numbers.Real) and not isinstance(max_gap_s, (bool, np.bool_))
          and math.isfinite(float(max_gap_s)) and float(max_gap_s) > 0)
    if not ok:
        raise ValueError(f"max_gap_s must be a positive number of seconds, got {max_gap_s!r}")
    max_gap_s = float(max_gap_s)
    ts = np.asarray(slave.t_s, dtype=float)
    tm_nav = np.asarray(master.nav.t_s, dtype=float)
    _check_increasing(ts, source_of(slave))
    _check_increasing(tm_nav, source_of(master))
    if master.imu is not None:
        _check_increasing(np.asarray(master.imu.t_s, dtype=float), source_of(master))

    # 1. one time origin: the slave's
    origin = float(slave.time_origin_s)
    master_origin = float(master.time_origin_s)
    shift = master_origin - origin                           # whole seconds: exact
    changed = shift != 0.0
    m_imu = master.imu
    same_epochs = m_imu is not None and np.array_equal(np.asarray(m_imu.t_s), tm_nav)
    if changed:
        nav = _shifted_nav(master.nav, shift)
        if m_imu is not None:
            m_imu = dataclasses.replace(m_imu, t_s=np.asarray(m_imu.t_s, dtype=float) + shift,
                                        time_origin_s=origin)
        master = dataclasses.replace(master, nav=nav, imu=m_imu, time_origin_s=origin)
    try:
        common_interval(master, slave)                       # InputError when they do not overlap
    except InputError as exc:
        if shift:
            exc = InputError(exc.path, exc.column, exc.row, exc.detail + (
                f" (both on the slave's time origin {origin:.0f} s; the master's own is "
                f"{float(master_origin):.0f} s: are both files on the same time scale, e.g. Unix or GPS "
                "seconds?)"), other_path=exc.other_path, other_row=exc.other_row, kind=exc.kind)
        raise exc from None

    # 2. steps of each stream
    gaps: list[Gap] = []
    splits: list[tuple[float, float]] = []                   # (t before, t after) of every gap
    master_splits: list[tuple[float, float]] = []

    def scan(stream: str, t: np.ndarray):
        h, drop, gap, missing = classify(t, max_gap_s)
        for k in drop:
            gaps.append(Gap(stream, float(t[k]), float(t[k + 1] - t[k]), int(missing[k]), "bridged"))
        for k in gap:
            gaps.append(Gap(stream, float(t[k]), float(t[k + 1] - t[k]), int(missing[k]), "split"))
            splits.append((float(t[k]), float(t[k + 1])))
            if stream == "master":
                master_splits.append(splits[-1])
        return h, drop, missing

    _, s_drop, s_missing = scan("slave", ts)
    scan("master", np.asarray(master.nav.t_s, dtype=float))
    mi_drop = np.zeros(0, np.int64)
    if m_imu is not None and not same_epochs:
        _, mi_drop, mi_missing = scan("master", np.asarray(m_imu.t_s, dtype=float))
    elif m_imu is not None:
        _, mi_drop, _, mi_missing = classify(np.asarray(m_imu.t_s, dtype=float), max_gap_s)

    # 3. bridging
    if s_drop.size and slave.samples != C.INSTANT:
        slave = bridge_means(slave, s_drop, s_missing)
        changed = True
    if m_imu is not None and mi_drop.size and m_imu.samples != C.INSTANT:
        m_imu = bridge_means(m_imu, mi_drop, mi_missing)
        master = dataclasses.replace(master, imu=m_imu)
        changed = True
    samples_bridged = sum(g.missing for g in gaps if g.action == "bridged")
    bridging = _bridging_sentence(slave.samples, None if m_imu is None else m_imu.samples, gaps)

    # the slave samples outside the master's span are no part of any segment: the
    # segments are the span actually used
    lo_all, hi_all = float(master.nav.t_s[0]), float(master.nav.t_s[-1])
    if m_imu is not None:
        lo_all, hi_all = max(lo_all, float(m_imu.t_s[0])), min(hi_all, float(m_imu.t_s[-1]))
    inside = float(slave.t_s[0]) >= lo_all and float(slave.t_s[-1]) <= hi_all
    if not changed and not splits and inside:
        return Conditioned([(master, slave)], gaps, samples_bridged, bridging)

    # 4. segments between the gaps, inside the master's span
    ts = np.asarray(slave.t_s, dtype=float)
    tm = np.asarray(master.nav.t_s, dtype=float)
    edges = _between(splits)
    segments: list[tuple[MasterData, ImuData]] = []
    for lo, hi in edges:
        # slave samples in [lo, hi] (the samples at a gap's ends belong to the segment)
        lo_m = max(lo, tm[0])
        hi_m = min(hi, tm[-1])
        if m_imu is not None:
            lo_m = max(lo_m, float(m_imu.t_s[0]))
            hi_m = min(hi_m, float(m_imu.t_s[-1]))
        keep = (ts >= lo_m) & (ts <= hi_m)
        n = int(keep.sum())
        if n == 0:
            continue
        idx = np.flatnonzero(keep)
        if n < MIN_SEGMENT_SAMPLES:
            gaps.append(Gap("slave", float(ts[idx[0]]), float(ts[idx[-1]] - ts[idx[0]]), n, "dropped"))
            continue
        whole = idx[0] == 0 and idx[-1] == len(ts) - 1
        s_seg = slave if whole else slave.subset(slice(idx[0], idx[-1] + 1))
        if len(edges) == 1:
            segments.append((master, s_seg))
            continue
        t0, t1 = float(s_seg.t_s[0]), float(s_seg.t_s[-1])
        m_lo, m_hi = next((a, b) for a, b in _between(master_splits) if a <= t0 and t1 <= b)
        run = run_of(tm, np.asarray(s_seg.t_s, dtype=float))
        if run is not None and m_imu is not None and not np.array_equal(np.asarray(m_imu.t_s), tm):
            run = None
        segments.append((_master_window(master, t0, t1, m_lo, m_hi, run), s_seg))
    if not segments:
        n_in = int(((ts >= lo_all) & (ts <= hi_all)).sum())
        longest = max((g.missing for g in gaps if g.action == "dropped"), default=0)
        raise InputError.about(slave, C.TIME, None,
                         f"no stretch of at least {MIN_SEGMENT_SAMPLES} slave samples between the gaps "
                         f"(longer than max_gap_s = {max_gap_s:g} s or 2.5 median steps) inside the "
                         f"master's span: the slave's {ts.size} samples cover t = {ts[0]:.6g} .. {ts[-1]:.6g} s, "
                         f"the master's t = {lo_all:.6g} .. {hi_all:.6g} s; {n_in} slave samples lie inside it"
                         + (f", the longest stretch between gaps holds {longest}" if longest else ""),
                         other_path=source_of(master))
    gaps.sort(key=lambda g: (g.start_s, g.stream))
    return Conditioned(segments, gaps, samples_bridged, bridging)


def gap_counts(gaps) -> dict:
    """One count per stream and kind, from a result's gaps (Gap or its dict): {"slave":
    {...}, "master": {...}}, each {"drop_outs_bridged", "samples_bridged", "gaps_split",
    "stretches_dropped"} (samples_bridged: the samples missing in its bridged drop-outs;
    the streams' samples_bridged add up to the result's samples_bridged)."""
    out = {s: {"drop_outs_bridged": 0, "samples_bridged": 0, "gaps_split": 0, "stretches_dropped": 0}
           for s in STREAMS[::-1]}
    key = {"bridged": "drop_outs_bridged", "split": "gaps_split", "dropped": "stretches_dropped"}
    for g in gaps:
        g = g.to_dict() if isinstance(g, Gap) else g
        c = out[g["stream"]]
        c[key[g["action"]]] += 1
        if g["action"] == "bridged":
            c["samples_bridged"] += int(g["missing"])
    return out


def describe_counts(counts: dict) -> str:
    """gap_counts as one phrase: 'slave: 8 drop-out(s) bridged (51 samples), 0 gap(s) split;
    master: ...' (a stream with nothing to say is left out; 'no drop-out or gap' when no
    stream has anything)."""
    parts = []
    for stream, c in counts.items():
        if not any(c.values()):
            continue
        text = (f"{stream}: {c['drop_outs_bridged']} drop-out(s) bridged ({c['samples_bridged']} sample(s)), "
                f"{c['gaps_split']} gap(s) split")
        if c["stretches_dropped"]:
            text += f", {c['stretches_dropped']} stretch(es) too short dropped"
        parts.append(text)
    return "; ".join(parts) or "no drop-out or gap"


def _between(splits: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The closed intervals [lo, hi] between the (merged) gaps (a, b), in time order."""
    merged: list[list[float]] = []
    for a, b in sorted(splits):
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    lows = [-math.inf] + [b for _, b in merged]
    highs = [a for a, _ in merged] + [math.inf]
    return list(zip(lows, highs))


def _master_window(master: MasterData, t0: float, t1: float, lo: float, hi: float,
                   run: slice | None = None) -> MasterData:
    """The master over [t0, t1] plus up to SUPPORT_STEPS samples beyond each end, inside
    the gap-free interval [lo, hi]; or, when the slave's epochs are the master's run
    `run` (one clock), the master's rows there: no resampling is then needed."""
    def window(t: np.ndarray) -> slice:
        a = int(np.searchsorted(t, t0, side="right")) - 1    # last epoch <= t0
        b = int(np.searchsorted(t, t1, side="left"))         # first epoch >= t1
        a_min = int(np.searchsorted(t, lo, side="left"))
        b_max = int(np.searchsorted(t, hi, side="right")) - 1
        return slice(max(a - SUPPORT_STEPS, a_min, 0), min(b + SUPPORT_STEPS, b_max, len(t) - 1) + 1)

    tm = np.asarray(master.nav.t_s, dtype=float)
    if run is not None:
        return master_subset(master, run)
    nav = _nav_subset(master.nav, window(tm))
    imu = None if master.imu is None else master.imu.subset(window(np.asarray(master.imu.t_s, dtype=float)))
    return dataclasses.replace(master, nav=nav, imu=imu)


def _bridging_sentence(slave_samples: str, master_imu_samples: str | None, gaps: list[Gap]) -> str:
    bridged = [g for g in gaps if g.action == "bridged"]
    if not bridged:
        return "no drop-outs: nothing was bridged."
    parts = []
    for stream in STREAMS:
        mine = [g for g in bridged if g.stream == stream]
        if not mine:
            continue
        n = sum(g.missing for g in mine)
        samples = slave_samples if stream == "slave" else master_imu_samples
        if samples in (C.MEAN_PREV, C.MEAN_NEXT):
            how = ("interval means put back at evenly spaced epochs, interpolated linearly from the "
                   f"neighbours (noise variance x{BRIDGED_VARIANCE_FACTOR:g})")
        else:
            how = "the longer steps used as they are"
        parts.append(f"{stream}: {len(mine)} drop-out(s), {n} sample(s) missing, {how}")
    return "; ".join(parts) + "."
