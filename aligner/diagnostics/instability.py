"""Bias instability from the record, and the sigma of the bias at the end of the record and of its mean.

Every method reports a cumulative estimate series b^(t_k) with its sigma s_k (the series
CSV's columns): the estimate from the record's start to t_k. With no process noise in the
method's model (the defaults of every method), that estimate is an information-weighted
least-squares one, its information I_k = 1 / s_k^2 adds up over time, and the estimate of
the stretch (t_j, t_j+1] alone is

    y_j = (I_j+1 b^_j+1 - I_j b^_j) / (I_j+1 - I_j),   var y_j = 1 / (I_j+1 - I_j)

(:func:`block_estimates`). For a bias b(t) = b0 + q W(t) (W a unit Wiener process, q the
random-walk density, units/sqrt(s)) plus white measurement noise, the stretch estimates
follow a local-level model: a random walk seen through white noise. Its Allan variance
is N^2/tau + q^2 tau/3 (white noise falls as tau^-1/2 in Allan deviation, a random walk
rises as tau^+1/2); :func:`random_walk_density` fits the same model by maximum
likelihood (a Kalman filter over the stretches, the white part's scale c profiled out so
that a sigma off by a constant factor is not taken for a walk), which uses every pair of
stretches rather than the octave windows of an Allan plot. q is reported when the
likelihood-ratio test against q = 0 passes at about 1 % (LR_THRESHOLD), else 0 (a record
that shows no random walk), with the upper bound the record cannot exclude. On clean
records the fraction of axes reported non-zero is measured in tests/test_instability.py
(below FALSE_RATE_BOUND).

What a record can tell: the Fisher information of q^2 from a record of length T with
white noise of density N is T^4 / (48 pi^4 N^4) (Whittle's approximation, frequencies
above 1/T), so a walk of q is seen at about two standard errors when q^2 > 2 * 68 N^2 /
T^2, i.e. T > 12 N / q: 240 s for q = N / 20. Below that the walk does not show (q is 0), yet the
end value moves with it: q^2 T / 3 against the estimate's N^2 / T, three times as much
for q = N / 20 over 60 s.

What the end value's sigma covers (q_cover of :func:`triad_random_walk_density`): not the
point estimate, which is often 0 on such a record, but an upper limit of the density the
record cannot exclude: one q shared by the three axes of the sensor (as for the triad
test), the largest whose joint profile likelihood ratio stays within COVER_CHI2 = 1 (one
sigma: a one-sided 84 % upper limit), or the axis's own q where that is larger. A limit
of q^2 at a fixed level is of the order of its standard error 68 N^2 / T^2 / sqrt(3),
so the variance it adds to the end value, q^2 T / 3, is of the order of N^2 / T at every
record length: a constant bias's sigma grows by a factor that does not depend on T
(benchmarks/results/mc_wandering_biases.md, the sigma growth columns), and a walk just
below detection is covered. A higher level (3.84, the `bound` reported) would widen the
sigma several times over; the median level (0.455, a 75 % limit; commit 9155ca7) left
walks of N / 20 over 60 s at an RMS z of 1.56 to 1.61 and a largest |z| of 4.02 to 4.15
on the MEMS grade in scenario S4 (that page's command).

End value and mean (:func:`history_variances`). With a random walk of density q over a
record of length T, the bias at the end b(T) and its mean m = (1/T) int_0^T b dt differ by

    b(T) - m = (q / T) int_0^T (W(T) - W(t)) dt,   var = q^2 T / 3

(W(T) - W(t) is a Wiener process in the reversed time u = T - t, and the variance of
(1/T) int_0^T W(u) du is T/3). An estimate that weighs the record with weights w_j
(sum 1, from the information of each stretch) misses the end value by
q^2 (w - e)^T K (w - e) and the mean by q^2 (w - u)^T K (w - u), with
K_ij = min(t_i, t_j) the random walk's covariance at the stretches' mid-times, e the
last stretch and u the stretches' time fractions; with uniform weights these are T/3 and 0.
"""
from __future__ import annotations

import math

import numpy as np

from . import compiled as compiled_loops

#: blocks the record is cut into for the analysis (at most; fewer on a short series)
MAX_BLOCKS = 256
#: the likelihood-ratio statistic above which a random walk is reported (about 1 % of
#: records without one: P(chi-square(1) > 5.41) / 2)
LR_THRESHOLD = 5.41
#: the largest fraction of clean axes reported non-zero that the tests accept
FALSE_RATE_BOUND = 0.05
#: the profile-likelihood-ratio drop that sets the density the end value's sigma covers
#: (:func:`triad_random_walk_density` q_cover): chi-square(1) at one sigma, i.e. the
#: one-sided 84 % upper limit of the triad's shared q. The level trades coverage of a walk
#: too small to be detected against sigma growth on constant biases (module docstring)
COVER_CHI2 = 1.0


def block_estimates(t_s, est, sigma, n_blocks: int = MAX_BLOCKS):
    """Estimates of consecutive stretches of the record from a cumulative estimate series.

    t_s (N,) s; est, sigma (N,) one axis's cumulative estimate and its sigma. Returns
    (t_mid (M,), dur (M,) s, y (M,), var (M,)): each stretch's mid-time, length, own
    estimate and its variance; stretches whose information does not grow are merged
    with the next. Empty arrays when fewer than two usable stretches.

    Where the information falls from one row to the next, no stretch spans the fall: the
    stretches are those of each run of rows between falls
    (:func:`runs_of_growing_information`), and the stretch across a fall is left out. A
    fall is one of two things (:func:`restated_scales`):

    - a restated sigma: the windowed method's noise rounds re-estimate the noise as its
      window grows, and a sigma that steps up is the same information on a new noise
      scale. The variances of the stretches before it are put on the scale after it,
      times the ratio of the information just before the step to just after (one row's
      gain in information, a fraction of about 1/N of it, is taken for rescaling);
    - a restart: a new segment's filter starting from its prior (the Kalman filter's
      segments of a long record), whose information is that of a start, not of the
      record so far. Its stretches are on the same scale as those before it, as they are.

    Without a fall that is the whole series, as it is.
    """
    t = np.asarray(t_s, dtype=float)
    b = np.asarray(est, dtype=float)
    s = np.asarray(sigma, dtype=float)
    ok = np.isfinite(t) & np.isfinite(b) & np.isfinite(s) & (s > 0)
    if not ok.all():
        t, b, s = t[ok], b[ok], s[ok]
    empty = (np.zeros(0),) * 4
    if len(t) < 3:
        return empty
    info = 1.0 / (s * s)
    edges = np.linspace(t[0], t[-1], n_blocks + 1)
    idx = np.unique(np.clip(np.searchsorted(t, edges), 0, len(t) - 1))
    runs = runs_of_growing_information(info)
    if len(runs) == 1:
        k = _kept_edges(info, idx)
        if len(k) < 3:
            return empty
        parts, scales = [k], [1.0]
    else:
        parts, scales = [], []
        # each run's variances on the last run's scale: the product of the steps after it
        steps = restated_scales(t, info, runs)
        after = np.concatenate([np.cumprod(steps[::-1])[::-1], [1.0]])
        for (first, last), scale in zip(runs, after):
            inside = idx[(idx > first) & (idx < last)]
            k = _kept_edges(info, np.concatenate([[first], inside, [last]]))
            if len(k) >= 2:
                parts.append(k)
                scales.append(scale)
        if sum(len(k) - 1 for k in parts) < 2:
            return empty
    cols = []
    for k, scale in zip(parts, scales):
        di = np.diff(info[k])
        y = np.diff(info[k] * b[k]) / di
        t0, t1 = t[k[:-1]], t[k[1:]]
        cols.append((0.5 * (t0 + t1), t1 - t0, y, (1.0 / di) * scale if scale != 1.0 else 1.0 / di))
    if len(cols) == 1:
        return cols[0]
    return tuple(np.concatenate([c[j] for c in cols]) for j in range(4))


def runs_of_growing_information(info) -> list[tuple[int, int]]:
    """[(first, last) row of each run] of an information series (N,) cut where it falls
    by more than 1e-9 of itself from one row to the next (a restated sigma or a restart:
    :func:`restated_scales`) and stays below the row before the fall on the row after
    (a single row below both its neighbours is passed over, as the merge rule of
    :func:`block_estimates` passes over any row that does not add information); one
    run, (0, N - 1), when it never falls."""
    info = np.asarray(info, dtype=float)
    falls = np.flatnonzero(info[1:] < info[:-1] * (1 - 1e-9))
    # a row alone below the rows on both sides (the next back at or above the one before:
    # one row reported from a wider prior, as a segment's first row can be) is not a fall:
    # the edges' merge rule passes over it
    dip = falls + 2 < len(info)
    dip[dip] = info[falls[dip] + 2] >= info[falls[dip]] * (1 - 1e-9)
    falls = falls[~dip]
    starts = np.concatenate([[0], falls + 1])
    ends = np.concatenate([falls, [len(info) - 1]])
    return list(zip(starts.tolist(), ends.tolist()))


#: a run whose information at its start, per second of the record so far, is at least this
#: fraction of the next run's at its end (per second to there) continues the record's
#: information on a new scale (a restated sigma); below, it starts over (a restart). The
#: information of a cumulative estimate grows about in proportion to the time (within the
#: motion's few-fold changes of observability); a restart's starts from its prior, orders
#: of magnitude below (3.6e-9 of the record's on the Kalman filter's 300-s segments)
RESTATED_RATE_FRACTION = 0.1


def restated_scales(t, info, runs) -> list[float]:
    """Per fall between consecutive runs (:func:`runs_of_growing_information`) of an
    information series info (N,) at times t (N,) s: the factor that puts the variances
    before the fall on the scale after it, info just before over just after where the run
    after it is a restated sigma (its information at its start per second since t[0] is at
    least RESTATED_RATE_FRACTION of that at its end), 1.0 where it is a restart."""
    out = []
    for (_, last), (first, end) in zip(runs[:-1], runs[1:]):
        rate_start = info[first] / max(t[first] - t[0], 1e-300)
        rate_end = info[end] / max(t[end] - t[0], 1e-300)
        out.append(float(info[last] / info[first]) if rate_start >= RESTATED_RATE_FRACTION * rate_end else 1.0)
    return out


def _kept_edges(info, idx) -> np.ndarray:
    """The edges idx (increasing rows) whose information exceeds the last kept one's by
    more than 1e-9 of it (the first always kept): a stretch the sigma does not shrink
    over is merged with the next."""
    grows = info[idx[1:]] > info[idx[:-1]] * (1 + 1e-9)
    if np.all(grows):
        # every edge's information above the one before it: the loop below would keep each
        return idx
    keep = [idx[0]]
    for i in idx[1:]:
        if info[i] > info[keep[-1]] * (1 + 1e-9):
            keep.append(i)
    return np.asarray(keep)


def local_level_loglik(y, var, dt, dur, ratios, compiled: bool = True):
    """The profile log-likelihood of the local-level model over a grid of ratios r = q^2/c.

    y (M,) the stretches' estimates, var (M,) their variances by the sigma, dt (M-1,)
    the times between their mid-times, dur (M,) their lengths, s; model: x_j+1 = x_j +
    w_j (var q^2 dt_j), y_j = x_j + e_j (var c var_j + q^2 dur_j / 12, the last term the
    mean of a random walk over a stretch against its mid-time value). ratios (K,) >= 0.
    c is profiled out (its maximum-likelihood value for each r). Returns (loglik (K,),
    c_hat (K,)); the first observation starts the filter (a diffuse prior).

    Several series of one length at once: y, var, dur (M, A), dt (M-1, A) and ratios
    (K, A) (a grid per series) give loglik and c_hat (K, A), each column the same
    operations as its series alone (one recursion instead of A).

    The recursion runs compiled (aligner.diagnostics.compiled: the same operations in the
    same order, the same numbers) unless compiled=False or it cannot be built; else in
    numpy (:func:`numpy_recursion_sums`)."""
    y, var, dt, dur = (np.asarray(a, dtype=float) for a in (y, var, dt, dur))
    one = y.ndim == 1
    r = np.asarray(ratios, dtype=float)
    if one:
        y, var, dt, dur, r = y[:, None], var[:, None], dt[:, None], dur[:, None], r[:, None]
    lib = compiled_loops.library() if compiled else None
    if lib is not None:
        ssq, logdet = compiled_loops.recursion_sums(lib, y.T, var.T, dt.T, dur.T, r.T)
    else:
        ssq, logdet = numpy_recursion_sums(y, var, dt, dur, r)
    n = y.shape[0] - 1
    c = ssq / n
    ll = (-0.5 * (n * np.log(c) + logdet + n)).T
    c = c.T
    return (ll[:, 0], c[:, 0]) if one else (ll, c)


#: stretches between renormalisations of the product of fractions in the recursion's sum of
#: log s (c/aligner_diagnostics.h ALIGNER_LOCAL_LEVEL_RENORM: each fraction >= 1/2, so the
#: product stays above 2^-512)
RENORM_STRETCHES = 512
#: ln 2 in two parts (fdlibm's, as c/aligner_diagnostics.c): the high one with 32 significant
#: bits, exact times an exponent sum below 2^21
LN2_HI = float.fromhex("0x1.62e42feep-1")
LN2_LO = float.fromhex("0x1.a39ef35793c76p-33")


def numpy_recursion_sums(y, var, dt, dur, r) -> tuple[np.ndarray, np.ndarray]:
    """(ssq (A, K), logdet (A, K)): :func:`local_level_loglik`'s recursion in numpy, the
    sums of nu^2 / s and of log s over the stretches 1 .. M-1, from y, var, dur (M, A), dt
    (M-1, A) and ratios r (K, A).

    The sum of log s as one logarithm of a product: s = f 2^e (np.frexp, f in [1/2, 1)),
    the fractions multiplied and the exponents added, log s summed = e ln 2 + log(prod f)
    (the C routine's operations, c/aligner_diagnostics.h, so the same numbers). It differs
    from adding M logarithms by their roundings: a few ulps of the sum."""
    # the recursion's state as (A, K), a series' grid contiguous and its stretch values
    # broadcast along it as scalars (numpy's inner loops run over the grid, not over the
    # few series); the same operations on each element, so the same numbers
    r = np.ascontiguousarray(r.T)
    y, var, dt, dur = (np.ascontiguousarray(a.T)[:, :, None] for a in (y, var, dt, dur))
    m = y.shape[1]
    x = np.broadcast_to(y[:, 0], r.shape).copy()
    p = var[:, 0] + r * dur[:, 0] / 12.0
    ssq = np.zeros(r.shape)
    expo = np.zeros(r.shape)
    prod = np.ones(r.shape)
    for j in range(1, m):
        p = p + r * dt[:, j - 1]
        s = p + var[:, j] + r * dur[:, j] / 12.0
        nu = y[:, j] - x
        ssq += nu * nu / s
        frac, e = np.frexp(s)
        prod *= frac
        expo += e
        gain = p / s
        x = x + gain * nu
        p = (1.0 - gain) * p
        if j % RENORM_STRETCHES == 0:
            prod, e = np.frexp(prod)
            expo += e
    return ssq, expo * LN2_HI + (np.log(prod) + expo * LN2_LO)


#: the grid's factors of the scale (_grid), made once
_GRID_FACTORS = np.logspace(-6, 6, 241)
_GRID_FACTORS.flags.writeable = False


def _grid(scale: float) -> np.ndarray:
    """The ratios q^2 / c searched: 0, then from far below to far above `scale`."""
    return np.concatenate([[0.0], scale * _GRID_FACTORS])


def _axis_scale(t, var) -> float:
    """A random walk of q^2 T equal to one stretch's variance: its ratio q^2 / c, 1 / T."""
    return float(np.median(var)) / max(float(t[-1] - t[0]), 1e-12)


def _fit(ll, c, ratios) -> dict:
    """random_walk_density's result from one axis's profile log-likelihood over `ratios`."""
    out = dict(q=0.0, q_ml=0.0, q_bound=math.nan, lr=0.0, white_scale=math.nan)
    k = int(np.argmax(ll))
    lr = float(2.0 * (ll[k] - ll[0]))
    ok = ll >= ll[k] - 0.5 * 3.84
    kb = int(np.flatnonzero(ok)[-1])
    out.update(q_ml=math.sqrt(c[k] * ratios[k]), lr=lr, white_scale=float(c[k]),
               q_bound=math.sqrt(c[kb] * ratios[kb]))
    if lr > LR_THRESHOLD:
        out["q"] = out["q_ml"]
    return out


def random_walk_density(t_mid, dur, y, var):
    """The random-walk density q (units/sqrt(s)) of one axis from its stretch estimates.

    Maximum likelihood of the local-level model (white noise of c times the variances
    the sigma gives, plus a random walk; :func:`local_level_loglik`) over a grid of
    q^2 / c, c profiled out. The walk is reported when the likelihood ratio against
    q = 0 exceeds LR_THRESHOLD (a test at about 1 %: under q = 0 the statistic is half
    chi-square(0), half chi-square(1)); the bound is the largest q whose profile
    likelihood ratio stays below 3.84 (a one-sided ~97.5 % upper bound).

    Returns a dict: q (units/sqrt(s), 0 when not significant), q_ml (the maximum-
    likelihood value), q_bound, lr (the statistic), white_scale (c at the maximum).
    """
    y, var, dur, t = (np.asarray(a, dtype=float) for a in (y, var, dur, t_mid))
    if len(y) < 8:
        return dict(q=0.0, q_ml=0.0, q_bound=math.nan, lr=0.0, white_scale=math.nan)
    # the grid: q^2 / c from far below to far above what the stretches' white noise
    # lets one see (a random walk of q^2 T equal to one stretch's variance is 1 / T)
    ratios = _grid(_axis_scale(t, var))
    ll, c = local_level_loglik(y, var, np.diff(t), dur, ratios)
    return _fit(ll, c, ratios)


def triad_random_walk_density(axes) -> dict:
    """One random-walk density shared by the three axes of a sensor triad, from their stretch
    estimates: axes, a list of (t_mid, dur, y, var) per axis (as block_estimates gives; an
    axis with fewer than 8 stretches is left out).

    The same local-level model as :func:`random_walk_density`, each axis with its own white
    scale c_i profiled out, the ratio r = q^2 / c common: the log-likelihoods of the axes
    summed over one grid of r. With c_i near 1 (a sigma that describes the white noise) that
    is one q for the triad, as for three axes of one sensor type; a walk that no single
    axis shows at the test's level can show in the three together (three times the
    information on q^2). Returns dict(q=[3 floats or 0 where left out], lr (the joint
    statistic, 1 degree of freedom), significant (lr > LR_THRESHOLD), q_cover=[3 floats]);
    q_i = sqrt(c_i r^) at the joint maximum; q_cover_i = sqrt(c_i r_u) at the upper limit
    r_u: the largest r whose joint profile likelihood ratio stays within COVER_CHI2 (0 where
    left out)."""
    return triad_fits(axes)[1]


def triad_fits(axes) -> tuple[list, dict]:
    """([random_walk_density of each axis, None where axes[i] is None], the
    triad_random_walk_density of the three) from axes, a list of (t_mid, dur, y, var) or
    None per axis: the same numbers as those functions, the local-level recursions of the
    axes and of the triad run as one (:func:`local_level_loglik` over columns) when the
    axes have as many stretches (else one per axis and grid)."""
    used = [i for i, a in enumerate(axes) if a is not None and len(a[2]) >= 8]
    triad: dict = dict(q=[0.0] * len(axes), lr=0.0, significant=False, q_cover=[0.0] * len(axes))
    fits: list = [None if a is None else random_walk_density(*a) if i not in used else None
                  for i, a in enumerate(axes)]
    if not used:
        return fits, triad
    data = {i: tuple(np.asarray(a, dtype=float) for a in axes[i]) for i in used}
    scales = [_axis_scale(data[i][0], data[i][3]) for i in used]
    own = {i: _grid(scale) for i, scale in zip(used, scales)}
    shared = _grid(float(np.exp(np.mean(np.log(scales)))))
    if len({len(data[i][2]) for i in used}) == 1:
        # columns: each axis on its own grid, then each on the shared one
        cols = used + used
        stack = [np.column_stack([data[i][j] for i in cols]) for j in range(4)]
        grids = np.column_stack([own[i] for i in used] + [shared] * len(used))
        ll, c = local_level_loglik(stack[2], stack[3], np.diff(stack[0], axis=0), stack[1], grids)
        per = {i: (ll[:, n], c[:, n]) for n, i in enumerate(used)}
        joint = {i: (ll[:, len(used) + n], c[:, len(used) + n]) for n, i in enumerate(used)}
    else:
        per, joint = {}, {}
        for i in used:
            t, dur, y, var = data[i]
            per[i] = local_level_loglik(y, var, np.diff(t), dur, own[i])
            joint[i] = local_level_loglik(y, var, np.diff(t), dur, shared)
    for i in used:
        fits[i] = _fit(*per[i], own[i])
    total = np.zeros(len(shared))
    for i in used:
        total += joint[i][0]
    k = int(np.argmax(total))
    lr = float(2.0 * (total[k] - total[0]))
    triad["lr"] = lr
    triad["significant"] = lr > LR_THRESHOLD
    ku = int(np.flatnonzero(total >= total[k] - 0.5 * COVER_CHI2)[-1])
    for i in used:
        triad["q"][i] = math.sqrt(joint[i][1][k] * shared[k])
        triad["q_cover"][i] = math.sqrt(joint[i][1][ku] * shared[ku])
    return fits, triad


#: the last times _min_matrix was given and its matrix (the axes of a triad share their
#: stretches' times: with_bias_history asks for the same one three times)
_LAST_MIN: list = []


def _min_matrix(tt: np.ndarray) -> np.ndarray:
    """numpy.minimum(tt[:, None], tt[None, :]) of times tt (M,), kept for the next call
    with the same bits (read-only)."""
    if _LAST_MIN and _LAST_MIN[0].shape == tt.shape and np.array_equal(_LAST_MIN[0].view(np.int64),
                                                                       tt.view(np.int64)):
        return _LAST_MIN[1]
    k = np.minimum(tt[:, None], tt[None, :])
    k.flags.writeable = False
    _LAST_MIN[:] = [tt.copy(), k]
    return k


def history_variances(t_mid, var):
    """(extra_end, extra_mean): the variances, per unit q^2 (s), that a random walk adds to
    the error of a record estimate weighted by the stretches' information 1/var, as the
    bias at the end of the record and as its mean (module docstring). t_mid (M,) s from
    the record's start, var (M,) the stretches' variances."""
    t = np.asarray(t_mid, dtype=float)
    if len(t) == 0:
        return 0.0, 0.0
    w = 1.0 / np.asarray(var, dtype=float)
    w = w / w.sum()
    edges = np.concatenate([[t[0] - (t[1] - t[0]) / 2 if len(t) > 1 else 0.0],
                            0.5 * (t[1:] + t[:-1]), [t[-1] + (t[-1] - t[-2]) / 2 if len(t) > 1 else 0.0]])
    u = np.diff(edges)
    u = u / u.sum()
    tt = np.concatenate([t - edges[0], [edges[-1] - edges[0]]])   # times from the start, and the end
    k = _min_matrix(tt)
    we = np.concatenate([w, [-1.0]])
    wm = np.concatenate([w - u, [0.0]])
    return float(we @ k @ we), float(wm @ k @ wm)
