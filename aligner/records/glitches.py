"""Glitches inside the physical range: single samples (or short bursts) that disagree with
their neighbours and with the other sensor, found by a robust residual test, left out
(bridged as a drop-out is) and listed.

:func:`screen` (called by aligner.estimators.segments.estimate on every gap-free segment
aligner.records.gaps.condition gives, before any method runs: every method and backend
sees the same cleaned record) tests three streams, in this order:

1. the master's navigation solution against the other sensor: its own IMU, or, without
   one, the slave (whose misalignment and lever arm leave a smooth difference that the
   running median removes): per step j = [t_j, t_j+1], the attitude rate
   rotvec(C_j^T C_j+1) / dt_j (body axes) minus the other sensor's gyro mean over the
   step (step_means: a vibrating IMU averaged as the navigation's differences average
   it), and the velocity rate (v_j+1 - v_j) / dt_j (NED) minus C_mid f_b + g (that
   sensor's accelerometer mean over the step rotated to NED, plus normal gravity
   g = (0, 0, G0)). The steps holding a sample of the other sensor that is out of line
   with its own neighbours (lone_outliers: short and isolated) are tested against that
   sensor as measured and with those samples bridged (interpolated from the others), and
   the step's score is the smaller: a spike of the master IMU or of the slave moves only
   the first difference, and is that sensor's, found in 2. or 3.; it is not put on the
   attitude. A manoeuvre's kink (a turn reversed) also stands out of an IMU's neighbours,
   but the navigation saw it: it moves only the second. A navigation glitch there moves
   both. The navigation is not tested
   against its own neighbours alone: a solution logged faster than it is computed holds
   its values between updates, and its steps are not a smooth motion.
   An attitude or velocity glitch at epochs a+1..b gives two outlying steps,
   a and b (the jump in and the jump out); a cluster of outlying steps at most
   MAX_BURST_SAMPLES apart marks the epochs between its first and last step. A lone
   outlying step is a jump the solution keeps (a reset), not a glitch: left alone.
2. the master IMU (when present) against the master navigation, now cleaned: its
   samples minus the navigation's rates (1.) interpolated to its epochs.
3. the slave IMU against the master: its samples minus the master IMU interpolated to
   the slave's epochs, or, without a master IMU, minus the navigation's body rate and
   specific force C^T (dv/dt - g) interpolated to the slave's epochs.

The statistic. d: the difference (N, 3) above, per quantity (gyro, accelerometer;
attitude rate, velocity rate); the motion common to both sensors cancels in it, biases,
scale factors, misalignment and lever-arm effects leave a smooth part. The residual
e = d - median_9(d), the running median over MEDIAN_HALF_WINDOW = 4 samples each side
(mirrored at the ends), removes the smooth part (exactly where d is monotone over the
window) and is not moved by up to 4 outlying samples in the window: bursts up to
MAX_BURST_SAMPLES = 3 are found whole. Its scale per axis is the median absolute
deviation, sigma = 1.4826 MAD(e) (the standard deviation for Gaussian noise; a few
outliers do not move it), never below FLOORS[quantity] (a noise-free or quantised record
would give MAD = 0). A sample is an outlier when |e| > z sigma on any axis, z the two-
sided Gaussian quantile that makes the probability of one false alarm anywhere in the
segment `false_alarm` (Bonferroni over its n tests: P(|N(0,1)| > z) = false_alarm / n,
n = samples x 3 axes x 2 quantities summed over the streams): z = 5.5 for 10-s records at
100 Hz with false_alarm = 1e-3, 6.3 for an hour.

Left out. A glitched IMU sample (slave or master) is replaced as a bridged drop-out
sample is (aligner.records.gaps.bridge_means: linear interpolation between the two
measured samples around the burst, flagged in ImuData.bridged, so every method weighs it
with aligner.records.gaps.BRIDGED_VARIANCE_FACTOR, bridged_step_variance). A glitched
navigation epoch gets its attitude (slerp) or velocity (linear) interpolated from the
epochs around the burst; its position is kept.

Listed. Each burst is a :class:`Glitch` (stream, quantity, start_s, samples, peak_sigma:
the largest |e| / sigma in it). A segment with more than max_fraction of any stream's
samples glitched is refused (InputError with the count and the remedy): a record that
disagrees that often is not spiky but mis-modelled (a wrong axis map, a time offset, a
vibration the master does not see), and bridging would hide it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

from ..core import columns as C
from ..core.data import ImuData, MasterData
from ..core.errors import InputError
from ..core.reductions import median_step_s
from ..core.rotations import dcm_from_euler, dcm_from_rotvec, euler_from_dcm, rotvec_from_dcm
from ..diagnostics.quantiles import norm_isf
from . import running_ranks
from .glitch_rates import centres, gravity_ned_mps2, interp3, nav_rates, step_means, transposed_matvec3
from .glitch_stats import clusters, median_norm, quantum, row_max, runs
from .running_ranks import column_ranks, median_rank, percentile_rank

#: the longest burst (consecutive samples) the test is built to find whole
MAX_BURST_SAMPLES = 3
#: half width of the running median: 2 x 4 + 1 = 9 samples, unmoved by 4 outliers
MEDIAN_HALF_WINDOW = 4
#: sigma = MAD_TO_SIGMA x the median absolute deviation, for Gaussian noise
MAD_TO_SIGMA = 1.4826
#: half width of the running median of |residual| that gives the local scale: 201
#: samples (2 s at 100 Hz), enough that the median's own scatter (about 9 % at 201
#: samples, a MAD's asymptotic efficiency 37 %) does not make Gaussian noise cross the
#: threshold, short enough to follow a vehicle's vibration as the throttle changes
SCALE_HALF_WINDOW = 100
#: the upper percentile of |residual| the local scale also follows (local_sigma), and its
#: value for Gaussian noise in sigma: P(|N(0,1)| < 1.6449) = 0.90
UPPER_PERCENTILE = 90
UPPER_TO_SIGMA = 1.6449
#: least sigma per quantity (a noise-free or quantised record has MAD = 0): below the
#: per-sample noise of the paper grade (1e-7 rad/s, 1e-4 m/s^2, aligner.core.grades), so
#: they never blunt the test on a real sensor; a glitch below z x floor moves a bias by
#: less than its size / N over N samples
FLOORS = {"gyro": 1e-8, "acc": 1e-6, "attitude": 1e-8, "velocity": 1e-6}
#: the floor of the tests between the master's navigation and an IMU, relative to the
#: reference's size: rates from differenced attitude and velocity differ from an IMU's
#: instant samples by O(h^2) terms of the motion (a noise-free simulated master gives MAD
#: = 0 and |e| up to 2e-4 of the rate at a manoeuvre's start, S3 at 100 Hz)
RELATIVE_FLOOR = 1e-3
#: the floor of the tests between the slave and the master IMU, relative to the median
#: norm of the reference: two IMUs differ by their mounting misalignment and scale
#: factors times the motion (the transfer alignment's unknowns, up to ~1e-2: 0.6 deg, 1 %),
#: so a kink of the motion shows in their difference at that fraction of the kink; a
#: paper-grade S3 wing rock with a 3.7-mrad misalignment scored up to 41 sigma against the
#: noise floor alone. A spike below z x this floor (~0.02 rad/s at 0.3 rad/s of motion,
#: ~0.6 m/s^2 against gravity's 9.8: the norm holds it)
#: moves a bias by less than its size / N over N samples.
MOUNT_RELATIVE_FLOOR = 1e-2
#: the score every neighbour of a glitch stays below (isolated): P(|N(0,1)| > 4) = 6e-5,
#: so a spike in Gaussian noise is kept for a jolt with probability 8 x 6e-5 = 5e-4
Z_ISOLATED = 4.0
#: or below this fraction of the burst's peak score: a spike thousands of sigma above a
#: scale at its floor (a noise-free or finely quantised record) leaks a few sigma into its
#: neighbours through the other sensor's interpolation and the navigation's step means;
#: a jolt's neighbours are of the jolt's own order
ISOLATION_RATIO = 0.1
#: the tail of the scores fitted above this level, with at least this many scores above it
#: (tail_threshold)
TAIL_LEVEL = 3.5
TAIL_MIN_EXCEEDANCES = 25
#: the fixed cost of scoring a slice of a record (axis_scores_at) in samples of the record
#: scored whole: a 210-sample slice takes 0.14 ms, the 6,001 samples of a 60-s record 1.6 ms
SLICE_CALL_SAMPLES = 400
#: the same with a level (axis_scores(level=...), cheaper per sample): a 209-sample slice
#: takes about 0.08 ms, the 6,001 samples of a 60-s record 0.53 ms
SLICE_CALL_SAMPLES_LEVEL = 700
#: a segment is never refused for fewer glitched samples than this
MIN_REFUSED = 10
#: default probability of a false alarm anywhere in a clean segment
FALSE_ALARM = 1e-3
#: default largest fraction of a stream's samples that may be glitched
MAX_FRACTION = 1e-3
#: streams and the quantities of each
QUANTITIES = {"master_nav": ("attitude", "velocity"), "master_imu": ("gyro", "acc"), "slave": ("gyro", "acc")}


@dataclass
class Glitch:
    """One burst of glitched samples left out.

    stream: "slave", "master_imu" or "master_nav". quantity: "gyro" | "acc" (IMU) or
    "attitude" | "velocity" (navigation). start_s: time of its first sample (the record's
    time origin), s. samples: how many consecutive samples (epochs). peak_sigma: the largest
    |residual| / sigma in it (module docstring).
    """

    stream: str
    quantity: str
    start_s: float
    samples: int
    peak_sigma: float

    def to_dict(self) -> dict:
        return {"stream": self.stream, "quantity": self.quantity, "start_s": float(self.start_s),
                "samples": int(self.samples), "peak_sigma": float(self.peak_sigma)}


def threshold_sigma(n_tests: int, false_alarm: float) -> float:
    """z with P(|N(0,1)| > z) = false_alarm / n_tests: the threshold in sigma that gives a
    probability false_alarm of one false alarm among n_tests Gaussian residuals
    (Bonferroni: an upper bound whatever their correlation)."""
    return norm_isf(0.5 * false_alarm / max(int(n_tests), 1))


def residual(d: np.ndarray) -> np.ndarray:
    """(N, 3) d minus its running median over 2 MEDIAN_HALF_WINDOW + 1 samples (mirrored at
    the ends)."""
    d = np.asarray(d, dtype=float)
    if len(d) < 2 * MEDIAN_HALF_WINDOW + 1:
        return np.zeros_like(d)
    return _residual_columns(np.ascontiguousarray(d.T)).T


def _residual_columns(cols: np.ndarray) -> np.ndarray:
    """residual of cols (k, N) C-contiguous, one axis per row (the layout the compiled
    ranks read): (k, N)."""
    size = 2 * MEDIAN_HALF_WINDOW + 1
    if cols.shape[1] < size:
        return np.zeros_like(cols)
    return cols - column_ranks(cols, size, [median_rank(size)])[0]


def local_sigma(e: np.ndarray, floor, memo: ScreenMemo | None = None) -> np.ndarray:
    """(N, 3) the scale of the residual e (N, 3) around each sample, over the 2
    SCALE_HALF_WINDOW + 1 samples around it (mirrored at the ends; the whole record when
    shorter): the larger of MAD_TO_SIGMA x the running median of |e| and its running
    UPPER_PERCENTILE-th percentile / UPPER_TO_SIGMA (both the standard deviation for
    Gaussian noise), never below floor (a number or one per axis).

    Local, not one number per record: a real sensor's noise is not stationary (a vehicle
    at rest, then flying with its motors' vibration: the MAD of the whole record is the
    quiet part's). The upper percentile: a stream whose values are interpolated or held
    between updates (a navigation solution logged faster than it is computed) has e = 0
    on most samples, so its MAD is 0 while its updates scatter; and heavier tails than
    Gaussian (vibration) make the percentile larger than the MAD says, so the scale
    follows them. A burst of MAX_BURST_SAMPLES is 1.5 % of the window: it moves neither.
    memo: screen's ScreenMemo (the ranks of an |e| met before in the segment taken from it)."""
    a = np.abs(np.asarray(e, dtype=float))
    return _sigma_columns(np.ascontiguousarray(a.T), floor, memo).T


def _sigma_columns(a: np.ndarray, floor, memo: ScreenMemo | None) -> np.ndarray:
    """local_sigma of |e| given as a (k, N) C-contiguous, one axis per row: (k, N) (the
    same numbers: elementwise operations on the same ranks)."""
    if a.shape[1] > 2 * SCALE_HALF_WINDOW + 1:
        # both in one pass (aligner.records.running_ranks: scipy's median_filter and
        # percentile_filter, mode="mirror", compiled)
        med, upper = _scale_ranks_columns(a) if memo is None else memo.scale_ranks(a)
        sigma = MAD_TO_SIGMA * med
        np.maximum(sigma, upper / UPPER_TO_SIGMA, out=sigma)
    else:
        med = np.median(a.T, axis=0)[:, None]
        upper = np.percentile(a.T, UPPER_PERCENTILE, axis=0)[:, None]
        sigma = np.broadcast_to(np.maximum(MAD_TO_SIGMA * med, upper / UPPER_TO_SIGMA), a.shape)
    floor = np.asarray(floor, dtype=float)
    return np.maximum(sigma, floor[:, None] if floor.ndim == 1 else floor)


def scale_ranks(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(running median, running UPPER_PERCENTILE-th percentile) of a (N, 3) over 2
    SCALE_HALF_WINDOW + 1 samples (local_sigma's)."""
    med, upper = _scale_ranks_columns(np.ascontiguousarray(np.asarray(a, dtype=float).T))
    return med.T, upper.T


def _scale_ranks_columns(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scale_ranks of a (k, N) C-contiguous, one axis per row: two (k, N)."""
    size = 2 * SCALE_HALF_WINDOW + 1
    med, upper = column_ranks(a, size, [median_rank(size), percentile_rank(size, UPPER_PERCENTILE)])
    return med, upper


class ScreenMemo:
    """What screen asks for more than once in a segment, computed once: the quantum of an
    array (by identity: the same stream's columns are tested in two steps), the median norm
    of a reference (master_floor), and the running ranks of an |e| (by content, bit for bit:
    with the master IMU and the slave on the same epochs, the master IMU minus the slave in
    step 2 and the slave minus the master IMU in step 3 have the same |e|; a stream whose
    reference is exactly zero, a master that does not turn, gives its own |e| again)."""

    def __init__(self) -> None:
        self._by_id: dict = {}
        self._ranks: list = []

    def _once(self, kind: str, x, make):
        hit = self._by_id.get((kind, id(x)))
        if hit is not None and hit[0] is x:
            return hit[1]
        value = make(x)
        self._by_id[(kind, id(x))] = (x, value)     # x held: its id stays its own
        return value

    def quantum(self, x) -> np.ndarray:
        return self._once("quantum", x, quantum)

    def median_norm(self, ref) -> float:
        return self._once("median_norm", ref, median_norm)

    def scale_ranks(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """_scale_ranks_columns of a (k, N), one axis per row."""
        a = np.ascontiguousarray(a)
        value = self.content("ranks", a)
        if value is None:
            value = _scale_ranks_columns(a)
            self.keep("ranks", a, value)
        return value

    @staticmethod
    def _mark(kind: str, a: np.ndarray):
        bits = np.ascontiguousarray(a).view(np.int64)
        n = a.shape[1]
        return (kind, a.shape, bits[:, n // 2].tobytes(), bits[:, n // 3].tobytes()), bits

    def content(self, kind: str, a: np.ndarray):
        """What keep(kind, ...) kept for an array of a's bits (k, N), or None."""
        mark, bits = self._mark(kind, a)
        for mark_seen, bits_seen, value in self._ranks:
            if mark_seen == mark and np.array_equal(bits_seen, bits):
                return value
        return None

    def keep(self, kind: str, a: np.ndarray, value) -> None:
        self._ranks.append((*self._mark(kind, a), value))


def axis_scores(x: np.ndarray, floor, memo: ScreenMemo | None = None, level: float | None = None) -> np.ndarray:
    """(N, 3) |e| / sigma per axis, e = residual(x), sigma = local_sigma(e, floor); 0 on the
    first and last MEDIAN_HALF_WINDOW samples (their median window is mirrored and the step
    rates extrapolated there: not tested).

    level: for a caller that reads a score only where it is above level (screen's, with
    TAIL_LEVEL: level_of): the scores above it bit for bit, and on every other sample a
    number at or below it (the compiled path bounds the scale from below and finds its
    running ranks only where that bound leaves the score above level:
    running_ranks.compiled_level_axis_scores; the numpy path gives every score). None: every
    score exact."""
    x = np.asarray(x, dtype=float)
    if len(x) == 0:
        return np.zeros((0, 3))
    # one axis per row throughout (the compiled ranks' layout): the same elementwise
    # operations on the same numbers, without transposed copies; returned as its (N, 3) view
    cols = np.ascontiguousarray(x.T)
    out = _compiled_scores(cols, floor, memo, level)
    if out is not None:
        return out.T
    a = np.abs(_residual_columns(cols))
    out = a / _sigma_columns(a, floor, memo)
    out[:, :MEDIAN_HALF_WINDOW] = 0.0
    out[:, out.shape[1] - MEDIAN_HALF_WINDOW:] = 0.0
    return out.T


def _compiled_scores(cols: np.ndarray, floor, memo: ScreenMemo | None, level: float | None = None) -> np.ndarray | None:
    """axis_scores of cols (k, N) C-contiguous by the compiled residual and scale
    (running_ranks.compiled_abs_residual, compiled_scale_scores: numpy's operations below
    in one pass each, the same numbers; with a level and floors > 0, compiled_level_axis_scores),
    or None where the numpy path is the one: no compiler, a NaN, a record no longer than
    the scale's window, a floor not one number or one per axis."""
    k, n = cols.shape
    floor = np.asarray(floor, dtype=float)
    lib = running_ranks.library() if n > 2 * SCALE_HALF_WINDOW + 1 and floor.shape in ((), (k,)) else None
    if lib is None or np.isnan(cols).any():
        return None
    size = 2 * MEDIAN_HALF_WINDOW + 1
    if level is not None and bool(np.all(floor > 0.0)) and level >= 0.0:
        # the residual and the scores in one compiled call (compiled_level_axis_scores of
        # compiled_abs_residual's a)
        big = 2 * SCALE_HALF_WINDOW + 1
        return running_ranks.compiled_level_axis_scores(
            lib, cols, size, median_rank(size), big, median_rank(big), percentile_rank(big, UPPER_PERCENTILE),
            MAD_TO_SIGMA, UPPER_TO_SIGMA, np.broadcast_to(floor, (k,)), MEDIAN_HALF_WINDOW, level)
    a = running_ranks.compiled_abs_residual(lib, cols, size, median_rank(size))
    if a is None:
        return None
    scale = memo.content("scale", a) if memo is not None else None
    if scale is None:
        size = 2 * SCALE_HALF_WINDOW + 1
        scale, out = running_ranks.compiled_scale_scores(
            lib, a, size, median_rank(size), percentile_rank(size, UPPER_PERCENTILE), MAD_TO_SIGMA, UPPER_TO_SIGMA,
            np.broadcast_to(floor, (k,)), MEDIAN_HALF_WINDOW)
        if memo is not None:
            memo.keep("scale", a, scale)
        return out
    out = a / np.maximum(scale, floor[:, None] if floor.ndim == 1 else floor)
    out[:, :MEDIAN_HALF_WINDOW] = 0.0
    out[:, n - MEDIAN_HALF_WINDOW:] = 0.0
    return out


def rescored(x: np.ndarray, x_old: np.ndarray, scores_old: np.ndarray, floor) -> np.ndarray:
    """axis_scores(x, floor), given scores_old = axis_scores(x_old, floor) of an x_old
    (N, 3) that differs from x in a few rows: the same numbers, recomputed only within
    MEDIAN_HALF_WINDOW + SCALE_HALF_WINDOW rows of the rows that differ (bit for bit: the
    residual at a row reads the values within MEDIAN_HALF_WINDOW of it, its scale the
    residuals within SCALE_HALF_WINDOW; the mirror at an end reflects within the same
    reach), each stretch from a slice of x that holds every value those rows read, or
    reaches the record's end and mirrors there as the whole record does."""
    x, x_old = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(x_old, dtype=float)
    n, size = len(x), 2 * SCALE_HALF_WINDOW + 1
    reach = MEDIAN_HALF_WINDOW + SCALE_HALF_WINDOW
    changed = np.flatnonzero((x.view(np.int64) != x_old.view(np.int64)).any(axis=1)) if x.shape == x_old.shape \
        else None
    if changed is not None and changed.size == 0:
        return scores_old
    if changed is None or n <= 4 * (size + 2 * reach) or changed.size * 4 * reach > n:
        return axis_scores(x, floor)
    out = np.array(scores_old, dtype=float)
    breaks = np.flatnonzero(np.diff(changed) > 2 * reach)
    for a, b in zip(changed[np.r_[0, breaks + 1]], changed[np.r_[breaks, changed.size - 1]]):
        lo, hi = max(int(a) - reach, 0), min(int(b) + reach, n - 1)         # the rows that may change
        s0, s1 = max(lo - reach, 0), min(hi + reach + 1, n)                # the values they read
        if s1 - s0 <= size:              # a slice as long as a window at least: its ranks run, not its median
            s1 = min(n, s0 + size + 1)
            s0 = max(0, s1 - size - 1)
        out[lo:hi + 1] = axis_scores(x[s0:s1], floor)[lo - s0:hi + 1 - s0]
    return out


def axis_scores_at(x: np.ndarray, floor, rows: np.ndarray, level: float | None = None) -> np.ndarray:
    """(len(rows), 3) axis_scores(x, floor, level=level)[rows] for rows (sorted, distinct)
    of x (N, 3), the same numbers bit for bit (every one exact for level None), computed
    from slices of x around them (as rescored: a row's score reads the values within
    MEDIAN_HALF_WINDOW + SCALE_HALF_WINDOW of it, or to the record's end, mirrored there as
    the whole record is), or from the whole record when the rows are many or the record
    short. With a level, a score at or below it may be another number at or below it."""
    x = np.ascontiguousarray(x, dtype=float)
    rows = np.asarray(rows, dtype=np.intp)
    n, size = len(x), 2 * SCALE_HALF_WINDOW + 1
    reach = MEDIAN_HALF_WINDOW + SCALE_HALF_WINDOW
    if rows.size == 0:
        return np.zeros((0, x.shape[1] if x.ndim == 2 else 3))
    if n <= 4 * (size + 2 * reach) or rows.size * reach > n:
        return axis_scores(x, floor, level=level)[rows]
    breaks = np.flatnonzero(np.diff(rows) > 2 * reach)
    pieces = []
    for i0, i1 in zip(np.r_[0, breaks + 1].tolist(), np.r_[breaks, rows.size - 1].tolist()):
        s0, s1 = max(int(rows[i0]) - reach, 0), min(int(rows[i1]) + reach + 1, n)   # the values they read
        if s1 - s0 <= size:              # a slice as long as a window at least: its ranks run, not its median
            s1 = min(n, s0 + size + 1)
            s0 = max(0, s1 - size - 1)
        pieces.append((i0, i1, s0, s1))
    # a slice's call costs about as much as SLICE_CALL_SAMPLES(_LEVEL) more samples of the record
    call = SLICE_CALL_SAMPLES if level is None else SLICE_CALL_SAMPLES_LEVEL
    if sum(s1 - s0 for _, _, s0, s1 in pieces) + call * len(pieces) >= n:
        return axis_scores(x, floor, level=level)[rows]
    out = np.empty((rows.size, x.shape[1]))
    for i0, i1, s0, s1 in pieces:
        out[i0:i1 + 1] = axis_scores(x[s0:s1], floor, level=level)[rows[i0:i1 + 1] - s0]
    return out


def combined_scores(mine: np.ndarray, x: np.ndarray, floor, also=None, level: float | None = None,
                    memo: ScreenMemo | None = None) -> np.ndarray:
    """(N,) s = row_max(min(mine, axis_scores(x, floor))) (scores(): mine the stream's own
    scores (N, 3), x its difference to the other sensor), then min(s, row_max(axis_scores(
    x_also, floor_also))) with also = (x_also, floor_also), or with the difference's scores
    again for also = "diff" (None: no third test).

    level None: every row. A level: s exact where it is above level and at or below level
    elsewhere (a row whose own scores are all at or below it is so whatever the others
    say), the other tests scored (axis_scores_at, exact above the level too) only on the
    rows that can be above it: for a caller that reads s only above level (the minima and
    maxima of scores exact above it and at or below it elsewhere are so too)."""
    if level is None:
        diff = axis_scores(x, floor, memo)
        s = row_max(np.minimum(mine, diff))
        if also is not None:
            s = np.minimum(s, row_max(diff if isinstance(also, str) else axis_scores(also[0], also[1], memo)))
        return s
    s = row_max(mine)
    rows = np.flatnonzero(s > level)
    diff = axis_scores_at(x, floor, rows, level)
    s[rows] = row_max(np.minimum(mine[rows], diff))
    if also is not None:
        keep = s[rows] > level
        more = diff[keep] if isinstance(also, str) else axis_scores_at(also[0], also[1], rows[keep], level)
        s[rows[keep]] = np.minimum(s[rows[keep]], row_max(more))
    return s


def scores(own: np.ndarray, own_floor, diff: np.ndarray | None = None, diff_floor=None,
           memo: ScreenMemo | None = None) -> np.ndarray:
    """(N,) the evidence of a glitch per sample: on each axis the smaller of the sample's
    score against its own neighbours (own, the stream's values) and against the other
    sensor (diff, the stream minus the other sensor), the largest over the axes. A sample
    is out of line only when it is both: a spike in the other sensor moves diff but not
    own, a manoeuvre the other sensor sees later or smoother (a time offset, a slower
    navigation) moves diff but not own. diff None: own alone (no other sensor)."""
    s = axis_scores(own, own_floor, memo)
    if diff is not None:
        s = np.minimum(s, axis_scores(diff, diff_floor, memo))
    return row_max(s)


def master_floor(quantity: str, ref, relative: float = RELATIVE_FLOOR, memo: ScreenMemo | None = None) -> float:
    """The floor of a test between two sensors: FLOORS[quantity] or `relative` x the median
    norm of the reference `ref` (N, 3), whichever is larger (RELATIVE_FLOOR between the
    master's navigation and an IMU, MOUNT_RELATIVE_FLOOR between the slave and the master IMU)."""
    return max(FLOORS[quantity], relative * (median_norm(ref) if memo is None else memo.median_norm(ref)))


def tail_threshold(s: np.ndarray, z: float, per_sample_p: float) -> float:
    """The threshold for the scores s (N,) of one test: z (the Gaussian one) or, when the
    scores have a heavier tail than Gaussian noise (vibration, a non-Gaussian sensor), the
    level an exponential tail fitted to them crosses with probability per_sample_p,
    whichever is higher.

    The tail: the N_u scores above TAIL_LEVEL (3.5 sigma: 3 x 4.7e-4 per sample for
    Gaussian noise on three axes) and their excesses x = s - TAIL_LEVEL, modelled as
    P(s > TAIL_LEVEL + x) = (N_u / N) exp(-x / beta) with beta = median(x) / ln 2 (robust:
    the glitches, a few, do not move the median of the excesses). Fitted only with at
    least TAIL_MIN_EXCEEDANCES of them (a Gaussian record has a handful, and a single
    spike among them must not set its own threshold)."""
    s = np.asarray(s, dtype=float)
    x = s[s > TAIL_LEVEL] - TAIL_LEVEL
    if x.size < TAIL_MIN_EXCEEDANCES or len(s) == 0:
        return z
    beta = float(np.median(x)) / np.log(2.0)
    return max(z, TAIL_LEVEL + beta * float(np.log(x.size / (len(s) * per_sample_p))))


def level_of(z: float) -> float | None:
    """The level at or below which screen never reads a score's value, for the threshold z:
    TAIL_LEVEL when z is above it (None: every score read). Every test of a score is
    against a threshold above it: tail_threshold takes the scores above TAIL_LEVEL and
    returns at least z, runs and clusters compare with that threshold, isolated and the
    navigation's steps with Z_ISOLATED > TAIL_LEVEL, lone_outliers with z and with
    ISOLATION_RATIO of a score above z; and the minima and maxima the screen takes of
    scores are exact where they are above the level and at or below it elsewhere when
    their operands are. So scores exact above it and at or below it elsewhere (axis_scores
    with a level) give every glitch, count and peak the same bit for bit."""
    return TAIL_LEVEL if z > TAIL_LEVEL else None


def isolated(s: np.ndarray, a: int, b: int) -> bool:
    """True when the samples (or steps) a..b stand out alone: each of the MEDIAN_HALF_WINDOW
    on either side scores below Z_ISOLATED, or below ISOLATION_RATIO of the burst's peak
    (a spike thousands of sigma above a scale at its floor, in a noise-free record, has
    neighbours at a few sigma). A spike departs from its neighbours and the record goes
    on as before; a real jolt (a knock, a touch-down, a motor start) is a stretch of large
    residuals of the same order, and is motion both sensors saw, not a glitch."""
    lo, hi = max(a - MEDIAN_HALF_WINDOW, 0), min(b + 1 + MEDIAN_HALF_WINDOW, len(s))
    around = np.r_[s[lo:a], s[b + 1:hi]]
    return bool(np.all(around < max(Z_ISOLATED, ISOLATION_RATIO * float(np.max(s[a:b + 1])))))


def lone_outliers(s: np.ndarray, z: float) -> np.ndarray:
    """(N,) bool: the samples in runs of at most MAX_BURST_SAMPLES scores above z (and
    above ISOLATION_RATIO of the largest score within MAX_BURST_SAMPLES +
    MEDIAN_HALF_WINDOW of them: a huge spike's neighbours at a few sigma are not part of
    it) that stand out alone (isolated): the ones that could be a glitch. A longer run, or
    one whose neighbours are out of line too, is a manoeuvre's kink or a jolt (motion)."""
    out = np.zeros(len(s), bool)
    if len(s) == 0:
        return out
    near = maximum_filter1d(s, size=2 * (MAX_BURST_SAMPLES + MEDIAN_HALF_WINDOW) + 1, mode="nearest")
    for a, b in runs(s > np.maximum(z, ISOLATION_RATIO * near)):
        if b - a + 1 <= MAX_BURST_SAMPLES and isolated(s, a, b):
            out[a:b + 1] = True
    return out


# --- the test ------------------------------------------------------------------------------
@dataclass
class Screened:
    """screen()'s result: master and slave with their glitches left out, glitches (list
    of Glitch, in time order)."""

    master: MasterData
    slave: ImuData
    glitches: list


def _imu_events(stream: str, imu: ImuData, ref_gyro, ref_acc, z: float, per_sample_p: float,
                floors: dict, also: tuple | None = None, steps: tuple | None = None,
                own_scores: dict | None = None, memo: ScreenMemo | None = None) -> tuple[np.ndarray, list]:
    """The glitches of an IMU stream against the other sensor's rates ref_gyro, ref_acc
    (N, 3) on its epochs: (bad (N,) bool, [Glitch]). floors: quantity -> the least sigma
    of the difference; the stream's own test's least sigma is FLOORS[quantity] or its
    quantum, whichever is larger (both tests: scores).

    also: (gyro, acc, floors) of a second sensor on the stream's epochs the sample must
    disagree with too (the master IMU is tested against the navigation and the slave: a
    jolt both IMUs saw and the navigation, slower, smoothed is motion). steps: (t_nav (M,),
    {quantity: (M-1,) scores}) the navigation's steps against this stream's step means
    (screen, 1.): a burst is kept only when a step holding it scores above Z_ISOLATED as
    well. A navigation slower than the IMU cannot tell a one-sample jolt from a spike
    sample by sample (its interpolated rates miss both); over its steps it can: the
    navigation integrated the jolt (its attitude and velocity moved), not the spike.

    own_scores: {quantity: (N, 3) axis_scores of the stream's own samples with the floor
    above}, when screen has them already (the same numbers, not computed twice). An `also`
    holding the very arrays ref_gyro, ref_acc and floors gives the difference test's scores
    again: they are taken from it. memo: screen's ScreenMemo."""
    memo = ScreenMemo() if memo is None else memo
    t = np.asarray(imu.t_s, dtype=float)
    tc = centres(imu)
    events = []
    bad = np.zeros(len(t), bool)
    for i, (quantity, own, ref) in enumerate((("gyro", imu.w_ib_b_radps, ref_gyro), ("acc", imu.f_b_mps2, ref_acc))):
        own = np.asarray(own, dtype=float)
        q = memo.quantum(own)
        # s is read only above TAIL_LEVEL when z is above it (tail_threshold's excesses, runs
        # above z, isolated's Z_ISOLATED > TAIL_LEVEL): the stream's own scores are exact only
        # above it (level_of), and combined_scores scores the other tests only where s can be
        mine = (own_scores[quantity] if own_scores is not None else
                axis_scores(own, np.maximum(FLOORS[quantity], q), memo, level_of(z)))
        same = also is not None and also[i] is ref and also[2] is floors
        third = None if also is None else "diff" if same else (own - also[i], np.maximum(also[2][quantity], q))
        s = combined_scores(mine, own - ref, np.maximum(floors[quantity], q), third, level_of(z), memo)
        for a, b in runs(s > tail_threshold(s, z, per_sample_p)):
            if b - a + 1 > MAX_BURST_SAMPLES or not isolated(s, a, b):
                continue                            # longer than a burst, or a jolt: motion
            if steps is not None:
                t_nav, step_s = steps
                k = np.clip(np.searchsorted(t_nav, tc[a:b + 1]) - 1, 0, len(t_nav) - 2)
                held = step_s["attitude" if quantity == "gyro" else "velocity"][np.r_[k, np.minimum(k + 1, len(t_nav) - 2)]]
                if np.max(held) < Z_ISOLATED:
                    continue                        # the navigation's steps agree: motion it integrated
            events.append(Glitch(stream, quantity, float(t[a]), b - a + 1, float(np.max(s[a:b + 1]))))
            bad[a:b + 1] = True
    return bad, events


def _bridge_imu(imu: ImuData, bad: np.ndarray, f_ref, w_ref) -> ImuData:
    """The samples flagged bad replaced by the reference (the other sensor on their epochs)
    plus the difference to it interpolated linearly from the measured samples around each
    run, and flagged bridged: the motion comes from the other sensor, the interpolation
    carries only the smooth difference (biases, misalignment), so a sample bridged in a
    turn has no O(h^2 w'') error of its own motion."""
    if not bad.any():
        return imu
    t = np.asarray(imu.t_s, dtype=float)
    good = ~bad
    f = np.array(imu.f_b_mps2, dtype=float)
    w = np.array(imu.w_ib_b_radps, dtype=float)
    df, dw = f - f_ref, w - w_ref
    f[bad] = f_ref[bad] + interp3(t[bad], t[good], df[good])
    w[bad] = w_ref[bad] + interp3(t[bad], t[good], dw[good])
    flags = np.zeros(len(t), bool) if imu.bridged is None else np.array(imu.bridged, dtype=bool)
    return dataclasses.replace(imu, f_b_mps2=f, w_ib_b_radps=w, bridged=flags | bad)


def _bridge_nav(master: MasterData, epochs: dict) -> MasterData:
    """The navigation epochs of each quantity ({quantity: [(first, last)]}) interpolated
    from the epochs just outside: attitude by slerp, velocity linearly."""
    if not any(epochs.values()):
        return master
    nav = master.nav
    t = np.asarray(nav.t_s, dtype=float)
    rpy = np.array(nav.rpy_rad, dtype=float)
    v = np.array(nav.v_ned_mps, dtype=float)
    for a, b in epochs.get("velocity", []):
        lo, hi = max(a - 1, 0), min(b + 1, len(t) - 1)
        w = (t[a:b + 1] - t[lo]) / (t[hi] - t[lo])
        v[a:b + 1] = (1 - w)[:, None] * v[lo] + w[:, None] * v[hi]
    for a, b in epochs.get("attitude", []):
        lo, hi = max(a - 1, 0), min(b + 1, len(t) - 1)
        w = (t[a:b + 1] - t[lo]) / (t[hi] - t[lo])
        c_lo, c_hi = dcm_from_euler(rpy[lo]), dcm_from_euler(rpy[hi])
        phi = rotvec_from_dcm(c_lo.T @ c_hi)
        rpy[a:b + 1] = euler_from_dcm(c_lo[None] @ dcm_from_rotvec(w[:, None] * phi[None]))
    return dataclasses.replace(master, nav=dataclasses.replace(nav, rpy_rad=rpy, v_ned_mps=v))


def screen(master: MasterData, slave: ImuData, *, false_alarm: float = FALSE_ALARM,
           max_fraction: float = MAX_FRACTION) -> Screened:
    """The segment (master and slave gap-free, on one time origin: aligner.records.gaps.
    condition) with its glitches found, left out and listed (module docstring).
    false_alarm: probability of one false alarm in a clean segment; max_fraction: the
    largest fraction of a stream's samples that may be glitched, InputError beyond it."""
    n_nav = len(master.nav.t_s)
    n_imu = 0 if master.imu is None else len(master.imu.t_s)
    n_tests = 6 * (n_nav + n_imu + len(slave.t_s))
    z = threshold_sigma(n_tests, false_alarm)
    per_sample_p = 3.0 * false_alarm / n_tests             # three axes per sample
    glitches: list[Glitch] = []
    counts: dict = {}
    memo = ScreenMemo()
    tn = np.asarray(master.nav.t_s, dtype=float)

    # the navigation's resolution as rates: one quantum of attitude or velocity over a step
    dt_nav = median_step_s(tn) if n_nav > 1 else 1.0
    q_att = float(np.max(memo.quantum(master.nav.rpy_rad))) / dt_nav
    q_vel = float(np.max(memo.quantum(master.nav.v_ned_mps))) / dt_nav

    step_scores: dict = {}          # quantity -> (n_nav - 1,) the navigation's steps against the other sensor
    # 1. the navigation against the other sensor (its own IMU, else the slave), on the
    #    steps where that sensor is in line with its own neighbours
    if n_nav > 2 * MEDIAN_HALF_WINDOW + 2:
        other = master.imu if master.imu is not None else slave
        ti = centres(other)
        wi, fi = np.asarray(other.w_ib_b_radps, float), np.asarray(other.f_b_mps2, float)
        w_ref, f_mean = step_means(tn, ti, wi), step_means(tn, ti, fi)
        # the other sensor with its samples out of line with their own neighbours bridged
        # (interpolated from the rest): a spike there moves the difference and is that
        # sensor's (tested in 2., 3.), a manoeuvre's kink is motion the navigation saw too;
        # a step is the navigation's only when it disagrees with the sensor both ways
        # (its own scores are the ones its own test, 2. or 3., takes: kept for it)
        other_own = {"gyro": axis_scores(wi, np.maximum(FLOORS["gyro"], memo.quantum(wi)), memo, level_of(z)),
                     "acc": axis_scores(fi, np.maximum(FLOORS["acc"], memo.quantum(fi)), memo, level_of(z))}
        spiky = lone_outliers(np.maximum(row_max(other_own["gyro"]), row_max(other_own["acc"])), z)
        if spiky.any():
            wi_b, fi_b = wi.copy(), fi.copy()
            wi_b[spiky], fi_b[spiky] = interp3(ti[spiky], ti[~spiky], wi[~spiky]), interp3(ti[spiky], ti[~spiky], fi[~spiky])
            bridged_refs = (step_means(tn, ti, wi_b), step_means(tn, ti, fi_b))
        else:
            bridged_refs = None
        nav_bad = np.zeros(n_nav, bool)
        rates, rates_of = nav_rates(master), master      # again only when a bridge changed the master
        for quantity in ("attitude", "velocity"):
            # the attitude first: a wrong attitude turns the velocity test's reference too
            if rates_of is not master:
                rates, rates_of = nav_rates(master), master
            t_mid, w_att, a_vel, c_mid = rates
            own, q = (w_att, q_att) if quantity == "attitude" else (a_vel, q_vel)
            floor = max(master_floor(quantity, own, memo=memo), q)
            refs = [(w_ref, f_mean)] + ([bridged_refs] if bridged_refs is not None else [])
            diffs = [own - (w if quantity == "attitude" else np.einsum("kij,kj->ki", c_mid, f) + gravity_ned_mps2())
                     for w, f in refs]
            axes = axis_scores(diffs[0], floor, memo, level_of(z))
            # the bridged reference differs from the measured one on the steps around the
            # bridged samples only: its scores are recomputed there (rescored), the same numbers
            per_ref = [row_max(axes)] + [row_max(rescored(d, diffs[0], axes, floor)) for d in diffs[1:]]
            step_scores[quantity] = per_ref[0]
            s = np.minimum.reduce(per_ref)
            epochs: dict = {}
            for a, b in clusters(np.flatnonzero(s > tail_threshold(s, z, per_sample_p)), MAX_BURST_SAMPLES):
                if b - a > MAX_BURST_SAMPLES or not isolated(s, a, b):
                    continue                        # longer than a burst, or a jolt: motion
                epochs.setdefault(quantity, []).append((a + 1, b))
                nav_bad[a + 1:b + 1] = True
                glitches.append(Glitch("master_nav", quantity, float(tn[a + 1]), b - a,
                                       float(np.max(s[a:b + 1]))))
            master = _bridge_nav(master, epochs)
        counts["master_nav"] = int(nav_bad.sum())
        t_mid, w_att, a_vel, c_mid = rates if rates_of is master else nav_rates(master)
        f_nav = transposed_matvec3(c_mid, a_vel - gravity_ned_mps2())      # C^T (dv/dt - g), body axes
    else:
        t_mid, other, other_own = None, None, None

    # 2. the master IMU against its own neighbours, the navigation and the slave
    measured_imu = master.imu
    if master.imu is not None and t_mid is not None and n_imu > 2 * MEDIAN_HALF_WINDOW + 1:
        imu = master.imu
        ti = centres(imu)
        floors = {"gyro": max(master_floor("gyro", w_att, memo=memo), q_att),
                  "acc": max(master_floor("acc", f_nav, memo=memo), q_vel)}
        w_ref, f_ref = interp3(ti, t_mid, w_att), interp3(ti, t_mid, f_nav)
        ts = centres(slave)
        q_slave = {k: np.maximum(master_floor(k, x, MOUNT_RELATIVE_FLOOR, memo), memo.quantum(x)) for k, x in
                   (("gyro", slave.w_ib_b_radps), ("acc", slave.f_b_mps2))}
        slave_on_master = (interp3(ti, ts, np.asarray(slave.w_ib_b_radps, float)),
                           interp3(ti, ts, np.asarray(slave.f_b_mps2, float)), q_slave)
        bad, events = _imu_events("master_imu", imu, w_ref, f_ref, z, per_sample_p, floors, slave_on_master,
                                  (tn, step_scores), other_own if other is imu else None, memo)
        glitches += events
        counts["master_imu"] = int(bad.sum())
        master = dataclasses.replace(master, imu=_bridge_imu(imu, bad, f_ref, w_ref))

    # 3. the slave against its own neighbours and the master
    #    (tested against the master IMU both as measured and as cleaned: a jolt both IMUs
    #    saw is in line with the first, a spike of the master IMU bridged in 2. with the
    #    second; bridged against the master IMU as cleaned)
    ts = centres(slave)
    if len(ts) > 2 * MEDIAN_HALF_WINDOW + 1 and (master.imu is not None or t_mid is not None):
        steps, also = None, None
        if master.imu is not None:
            ti = centres(master.imu)
            raw = measured_imu if measured_imu is not None else master.imu

            def on_slave(imu):
                return (interp3(ts, ti, np.asarray(imu.w_ib_b_radps, float)),
                        interp3(ts, ti, np.asarray(imu.f_b_mps2, float)))

            w_test, f_test = on_slave(raw)
            # nothing bridged in 2.: the cleaned master IMU is the measured one (the same arrays)
            w_ref, f_ref = (w_test, f_test) if raw is master.imu else on_slave(master.imu)
            floors = {k: np.maximum(master_floor(k, x, MOUNT_RELATIVE_FLOOR, memo), memo.quantum(x)) for k, x in
                      (("gyro", master.imu.w_ib_b_radps), ("acc", master.imu.f_b_mps2))}
            also = (w_ref, f_ref, floors)
        else:
            w_ref, f_ref = interp3(ts, t_mid, w_att), interp3(ts, t_mid, f_nav)
            w_test, f_test = w_ref, f_ref
            floors = {"gyro": max(master_floor("gyro", w_ref, memo=memo), q_att),
                      "acc": max(master_floor("acc", f_ref, memo=memo), q_vel)}
            steps = (tn, step_scores)
        bad, events = _imu_events("slave", slave, w_test, f_test, z, per_sample_p, floors, also, steps,
                                  other_own if other is slave else None, memo)
        glitches += events
        counts["slave"] = int(bad.sum())
        slave = _bridge_imu(slave, bad, f_ref, w_ref)

    glitches.sort(key=lambda g: (g.start_s, g.stream, g.quantity))
    _refuse_too_many(glitches, counts, master, slave, max_fraction)
    return Screened(master, slave, glitches)


def _refuse_too_many(glitches, counts: dict, master: MasterData, slave: ImuData, max_fraction: float) -> None:
    """InputError when a stream has more than max(max_fraction x its samples, MIN_REFUSED)
    samples glitched (counts: stream -> samples glitched in any quantity)."""
    sizes = {"slave": len(slave.t_s), "master_nav": len(master.nav.t_s),
             "master_imu": 0 if master.imu is None else len(master.imu.t_s)}
    for stream, n in sizes.items():
        mine = [g for g in glitches if g.stream == stream]
        count = counts.get(stream, 0)
        if n and count > max(max_fraction * n, MIN_REFUSED):
            data = slave if stream == "slave" else master
            t = np.asarray(slave.t_s if stream == "slave" else master.nav.t_s, dtype=float)
            raise InputError.about(
                data, C.TIME, None,
                f"{count} glitched sample(s) in {len(mine)} burst(s) in the {stream.replace('_', ' ')} stream "
                f"between {t[0]:.3f} and {t[-1]:.3f} s ({count / n:.2%} of its {n} samples; at most "
                f"glitch_max_fraction = {max_fraction:g} may be left out; first at {mine[0].start_s:.3f} s, "
                f"{mine[0].quantity}): the record disagrees with the other sensor too often for spikes. Check the "
                "axis map and the time stamps of both files (a wrong axis, a time offset), or a vibration the "
                "master does not see; to go on anyway, raise glitch_max_fraction or turn detection off "
                "(--set glitch_detection=false)")
