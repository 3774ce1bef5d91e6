"""Whether an estimate's own residuals agree with the noise it assumed.

Every result carries a `consistency` entry (result JSON key "consistency"):

    {"statistic": s, "band": [lo, hi], "consistent": lo <= s <= hi, "dof": n,
     "kind": ..., "note": ...}

where s is a chi-square variable with n degrees of freedom divided by n when the
noise model holds (the expected value is 1), and [lo, hi] is its two-sided 95 % band.
What s is depends on the method (`kind`):

- "residual_chi2_per_dof" (windowed, imu, with the noise given as a setting): the
  weighted residual sum of squares at the solution over its degrees of freedom
  (residuals minus unknowns): it tests the noise level the user gave. Only a value above
  the band is inconsistent: a noise given too large makes the sigma conservative.
- "residual_block_chi2_per_dof" (windowed, imu, with the noise estimated from the
  record): the whitened residuals summed over N_BLOCKS equal blocks of the record;
  sum_b S_b^2 / n_b over (blocks x axes - unknowns). A level estimated from the same
  residuals cannot be tested against them, but whether they are white at the scale of
  the record can: a drift, a bias that is not constant or an unmodelled misalignment,
  lever arm or time offset in a maneuver make the block sums too large. The imu method
  takes the fit's share out of the block sums exactly
  (:func:`fitted_residual_blocks_statistic`): an unknown seen through a signal that
  varies within a block removes less than one degree of freedom from them. The windowed
  method does too, and divides each axis's block sums by a long-run variance measured
  inside the blocks rather than by the density estimated from the same residuals
  (:func:`fitted_residual_blocks_within_statistic`: chi-square(dof) / dof exactly for
  white residuals; over the estimated densities its mean on clean 5-s records was 1.20).
- "nis_per_dof" (kalman, with the noise given): the normalised innovations squared,
  summed over the updates, over the measurements' dimension times the number of updates.
  Only a value above the band is inconsistent (below it, the measurement noise the filter
  assumed is larger than the innovations show, and its sigma is conservative).
- "innovation_block_chi2_per_dof" (kalman, with the noise measured from the record): the
  whitened innovations summed over INNOVATION_BLOCKS blocks of the updates against the
  contrasts of each block's halves, per axis (:func:`innovation_blocks_statistic`):
  chi-square / dof exactly for white innovations whatever their level. The NIS per dof
  against F(dof, Allan dof) was narrower than F's band (the Allan densities see the same
  noise increments as the innovations): on clean 5-s records 3.5 % below it, 0.5 % above.
- "block_means_chi2_per_dof" (differential): the per-epoch estimates averaged over
  equal blocks of the record; the spread of the block means about the overall mean
  against what white noise of the measured density gives (chi-square with blocks - 1
  degrees of freedom per axis). It tests the white-noise model behind sigma =
  N / sqrt(T): a drift, an unmodelled misalignment in a maneuver or a bias that is not
  constant makes the blocks disagree. The density is the Allan variance's corrected for
  the per-epoch estimates' correlation (:func:`allan_correction`; uncorrected it is ~6 %
  low in variance, and 4-5 % of clean records were flagged instead of 2.5 %).

Only a statistic above its band makes a result inconsistent (residuals larger than the
noise assumed: the sigma may understate the error); below it the note says the sigma is
conservative. An inconsistent result is still written, flagged, and the note says which
setting to change; aligner.estimate and the CLI repeat it as a warning.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.reductions import cluster_means, column_means, column_sums, median_step_s
from . import compiled as compiled_loops
from .metrics import nees_band
from .quantiles import chi2_isf, chi2_ppf, f_cdf, f_ppf, f_sf

#: the band's two-sided probability
LEVEL = 0.95
#: blocks of the differential method's check: 10 blocks give 9 degrees of freedom per
#: axis (54 for the six biases), a band of about [0.67, 1.40]
N_BLOCKS = 10
#: blocks of the Kalman filter's innovation check (:func:`innovation_blocks_statistic`):
#: 5 per axis, 30 degrees of freedom for six measured axes, a band of about [0.56, 1.57]
INNOVATION_BLOCKS = 5
#: asymptotic efficiency of the median absolute deviation against the standard deviation
#: for normal data: a MAD noise estimate over n values is worth ~0.37 n degrees of freedom
MAD_EFFICIENCY = 0.37

#: lags of the per-epoch estimates' autocovariance that allan_correction sums (the
#: derivative stencils correlate neighbours over a few epochs; 8 is ample), and the lags
#: after them whose mean is taken as the zero line (slow content, a settling transient)
CORRELATION_LAGS = 8

KINDS = ("residual_chi2_per_dof", "residual_block_chi2_per_dof", "nis_per_dof", "block_means_chi2_per_dof",
         "innovation_block_chi2_per_dof")


def chi2_per_dof_band(dof: int, level: float = LEVEL, dof_noise: float | None = None) -> tuple[float, float]:
    """Two-sided `level` band of chi-square(dof) / dof; (nan, nan) for dof <= 0. With
    dof_noise, the noise the statistic divides by was itself estimated from the record
    with that many degrees of freedom: the statistic is then F(dof, dof_noise)
    distributed, whose band is wider (a 10-s record's Allan variance knows the density to
    ~20 %)."""
    if dof <= 0:
        return (math.nan, math.nan)
    if dof_noise is not None and dof_noise > 0:
        a = (1.0 - level) / 2.0
        return f_ppf(a, dof, dof_noise), f_ppf(1.0 - a, dof, dof_noise)
    return nees_band(int(dof), int(dof), level)        # chi-square(dof) / dof


def check(statistic: float, dof: int, kind: str, what: str, remedy: str, dof_noise: float | None = None,
          upper_only: bool = True) -> dict:
    """The `consistency` entry of a result.

    statistic: chi-square / dof (expected 1); dof: its degrees of freedom; kind: one of
    KINDS; what: the noise the method assumed (e.g. "the noise densities estimated from
    the record"); remedy: the setting to change when inconsistent (e.g. "give the
    sensor's noise with --set arw_rad_rts=... or leave the noise to be estimated").
    dof_noise: the degrees of freedom of a noise estimated from the same record (the band
    is then F's, chi2_per_dof_band). upper_only (default): only a statistic above the band
    is inconsistent -- residuals larger than the model predicts, a sigma that may
    understate the error; below it the reported sigma is conservative (it still covers
    the error; the note says so). upper_only=False: both tails are inconsistent. A
    non-finite statistic or no degrees of freedom is reported as
    inconsistent, with a note saying the check could not be made.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    lo, hi = chi2_per_dof_band(int(dof), dof_noise=dof_noise)
    s = float(statistic)
    ok = bool(math.isfinite(s) and math.isfinite(lo) and (lo <= s or upper_only) and s <= hi)
    if not (math.isfinite(s) and dof > 0):
        note = f"the consistency check could not be made ({kind} = {s!r} with {int(dof)} degrees of freedom)"
    elif ok and s < lo:
        note = (f"{kind} = {s:.3g} is below its 95 % band [{lo:.3g}, {hi:.3g}]: the residuals are smaller than "
                f"{what} predicts, so the reported sigma is conservative (it covers the error, with room)")
    elif ok:
        note = (f"{kind} = {s:.3g} is inside its 95 % band [{lo:.3g}, {hi:.3g}]: the residuals agree with "
                f"{what}")
    else:
        side = "above" if s > hi else "below"
        scale = "larger" if s > hi else "smaller"
        note = (f"{kind} = {s:.3g} is {side} its 95 % band [{lo:.3g}, {hi:.3g}] ({int(dof)} degrees of "
                f"freedom): the residuals are {scale} than {what} predicts, so the reported sigma "
                f"may {'understate' if s > hi else 'overstate'} the error; {remedy}")
    out = {"statistic": s, "band": [lo, hi], "consistent": ok, "dof": int(dof), "kind": kind, "note": note}
    if dof_noise is not None:
        out["dof_noise"] = float(dof_noise)
    return out


def block_means_statistic(t_s, x, density, n_blocks: int = N_BLOCKS) -> tuple[float, int]:
    """(chi-square / dof, dof) of the block means of per-epoch estimates against white noise.

    t_s (N,) s; x (N, m) per-epoch estimates; density (m,) their white-noise density
    (units of x times sqrt(s)). The record is cut into n_blocks blocks of equal duration;
    the time-weighted mean m_b of each (duration T_b) is compared with the overall mean M:
    sum_b T_b (m_b - M)^2 / density^2 is chi-square with n_blocks - 1 degrees of freedom
    for white noise. Axes with a non-finite or zero density are left out; dof =
    (n_blocks - 1) per axis kept.
    """
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float).reshape(len(t), -1)
    d = np.asarray(density, dtype=float).reshape(-1)
    if len(t) < 2 * n_blocks:
        return math.nan, 0
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    edges = np.linspace(t[0], t[-1] + 1e-9 * max(abs(t[-1]), 1.0), n_blocks + 1)
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n_blocks - 1)
    w_b = np.bincount(idx, weights=dt, minlength=n_blocks)
    total = float(w_b.sum())
    keep = np.isfinite(d) & (d > 0) & np.all(np.isfinite(x), axis=0)
    if not keep.any() or np.any(w_b <= 0):
        return math.nan, 0
    stat = 0.0
    for j in np.flatnonzero(keep):
        sums = np.bincount(idx, weights=dt * x[:, j], minlength=n_blocks)
        means = sums / w_b
        overall = sums.sum() / total
        stat += float(np.sum(w_b * (means - overall) ** 2) / d[j] ** 2)
    dof = int(keep.sum()) * (n_blocks - 1)
    return stat / dof, dof


def block_means_within_statistic(x, step_s: float, cluster_s: float, n_blocks: int = N_BLOCKS) -> tuple[float, int]:
    """(statistic, dof) of the block means of per-epoch estimates x (N, m) on a uniform grid
    of step step_s, against a white-noise density measured inside the blocks: chi-square(dof)
    / dof when the model holds, whatever the record's length (dof = (n_blocks - 1) m).

    block_means_statistic divides by the whole record's Allan density, whose scatter (an
    Allan variance of c clusters has ~2 (c - 1) / 3 degrees of freedom, not c - 1) and
    whose correlation with the block means (on a short record blocks and clusters are
    about as long) it ignores: a 5-s record's mean was ~1.15, a 3-s record's ~1.25. Here
    the density of each axis is the Allan variance of clusters inside each block only
    (differences of cluster means of one block: contrasts orthogonal to the block means,
    so independent of them for white noise), clusters of cluster_s or of a third of a
    block if shorter (at least CORRELATION_LAGS + 1 epochs), times allan_correction at that
    cluster length (the estimates' epoch-to-epoch correlation). Each axis's ratio of the
    block means' chi-square / (n_blocks - 1) to it is then F(n_blocks - 1, nu), nu = 4 D^2
    / sum_b (6 c_b - 8) for D = sum_b (c_b - 1) squared differences of c_b clusters per
    block (neighbouring differences share a cluster); it is mapped through F's
    distribution function onto the chi-square(n_blocks - 1) quantile of the same
    probability, and the axes' quantiles summed. (nan, 0) when a block holds fewer than
    two clusters."""
    x = np.asarray(x, dtype=float)
    x = x.reshape(len(x), -1)
    n = len(x)
    edges = np.linspace(0, n, n_blocks + 1).astype(int)
    shortest = int(np.min(np.diff(edges)))
    c = min(max(int(round(cluster_s / step_s)), 1), shortest // 3)
    if c <= CORRELATION_LAGS or not np.all(np.isfinite(x)):
        return math.nan, 0
    corr = allan_correction(step_s * np.arange(n), x, c * step_s)
    k = n_blocks - 1
    means = np.array([column_means(x[a:b]) for a, b in zip(edges[:-1], edges[1:])])
    sizes = np.diff(edges).astype(float)
    overall = (sizes[:, None] * means).sum(axis=0) / sizes.sum()
    between = (sizes[:, None] * (means - overall) ** 2).sum(axis=0)      # (m,) epochs x variance
    sq, count, spread = np.zeros(x.shape[1]), 0, 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        nc = (b - a) // c
        cm = cluster_means(x[a:], nc, c)
        sq += column_sums(np.diff(cm, axis=0) ** 2)
        count += nc - 1
        spread += 6.0 * nc - 8.0
    nu = 4.0 * count ** 2 / spread
    long_run = c * sq / (2.0 * count) * corr                               # per-epoch long-run variance
    total = 0.0
    for j in range(x.shape[1]):
        if not long_run[j] > 0:
            return math.nan, 0
        ratio = between[j] / k / long_run[j]
        lower, upper = f_cdf(ratio, k, nu), f_sf(ratio, k, nu)
        # the tail the ratio is in, so that neither quantile rounds to 0 or 1
        total += chi2_ppf(lower, k) if lower < 0.5 else chi2_isf(max(upper, 1e-300), k)
    dof = k * x.shape[1]
    return total / dof, dof


def residual_blocks_statistic(r, n_unknowns: int, n_blocks: int = N_BLOCKS) -> tuple[float, int]:
    """(chi-square / dof, dof) of whitened residuals r (n, m) summed over n_blocks equal
    blocks: sum over blocks and axes of S_b^2 / n_b (each S_b^2 / n_b is chi-square(1)
    when the rows are white with unit long-run variance), over n_blocks m - n_unknowns
    degrees of freedom (the fit takes n_unknowns directions out of the block sums: exact
    when each unknown's Jacobian is constant within every block, as a bias's is; for
    unknowns seen through a signal that varies within a block, see
    :func:`fitted_residual_blocks_statistic`)."""
    r = np.asarray(r, dtype=float)
    r = r.reshape(len(r), -1)
    if len(r) < n_blocks:
        return math.nan, 0
    edges = np.linspace(0, len(r), n_blocks + 1).astype(int)
    stat = 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        stat += float(np.sum(r[a:b].sum(axis=0) ** 2) / (b - a))
    dof = n_blocks * r.shape[1] - int(n_unknowns)
    return (stat / dof, dof) if dof > 0 else (math.nan, 0)


def fitted_residual_blocks_statistic(r, jacobian, covariance, n_blocks: int = N_BLOCKS) -> tuple[float, int]:
    """(chi-square / dof, dof) of the block sums of :func:`residual_blocks_statistic`,
    with the fit's own share of them taken out exactly.

    r (n, m): the whitened residuals at the solution; jacobian (n, m, p): the whitened
    Jacobian d predicted / d theta at the solution, rows weighted as r; covariance (p, p):
    the fit's (J^T J)^-1 (the pseudo-inverse its steps used). Subtracting p from the
    degrees of freedom is right only for unknowns whose Jacobian is constant within each
    block (the biases): a fit takes out of the block sums only what its columns have
    there. An axis matrix, a misalignment or a lever arm seen through a signal that
    varies within a block (a maneuver faster than a tenth of the record) takes out less,
    so the sum of squares over (blocks x axes - p) has an expected value above 1 (1.17
    for the axis matrices on 120 s of S-turns) and a clean record is flagged too often.

    With A the (orthonormal) block-sum operator and H = J cov J^T the fit's hat matrix,
    the block sums of white residuals are A (I - H) e, whose sum of squares Q has
    expected value tr(M) = blocks x axes - tr(cov H_b) and variance 2 tr(M^2),
    M = I - A J cov J^T A^T, H_b = (A J)^T (A J). Returned: Q / tr(M) (expected value
    1) and nu = tr(M)^2 / tr(M^2) (Satterthwaite's degrees of freedom: the statistic's
    variance is 2 / nu, as chi-square(nu) / nu's), rounded. For block-constant columns
    H_b = J^T J and this is :func:`residual_blocks_statistic` exactly."""
    r = np.asarray(r, dtype=float)
    r = r.reshape(len(r), -1)
    j = np.asarray(jacobian, dtype=float).reshape(len(r), r.shape[1], -1)
    cov = np.asarray(covariance, dtype=float)
    if len(r) < n_blocks:
        return math.nan, 0
    edges = np.linspace(0, len(r), n_blocks + 1).astype(int)
    stat = 0.0
    h_b = np.zeros((j.shape[2], j.shape[2]))
    for a, b in zip(edges[:-1], edges[1:]):
        stat += float(np.sum(r[a:b].sum(axis=0) ** 2) / (b - a))
        s = j[a:b].sum(axis=0)                       # (m, p): the block's sums of the columns
        h_b += s.T @ s / (b - a)
    k = cov @ h_b
    total = n_blocks * r.shape[1]
    expected = total - float(np.trace(k))
    spread = total - 2.0 * float(np.trace(k)) + float(np.sum(k * k.T))      # tr(M^2)
    if not (expected > 0 and spread > 0):
        return math.nan, 0
    return stat / expected, max(int(round(expected ** 2 / spread)), 1)


def fitted_residual_blocks_within_statistic(r, jacobian, covariance, cluster: int,
                                            n_blocks: int = N_BLOCKS) -> tuple[float, int]:
    """(statistic, dof) of the whitened residuals' block sums against a long-run variance
    measured inside the blocks, per axis: chi-square(dof) / dof when the residuals are white
    with a constant level on every axis, whatever level the whitening assumed (a noise
    estimated from the same residuals included).

    r (n, m), jacobian (n, m, p), covariance (p, p) as in
    :func:`fitted_residual_blocks_statistic`; cluster: steps of the within-block clusters
    (fewer when a block holds less than three; at least CORRELATION_LAGS + 1).

    Why not Q / tr(M) against F(dof, dof_noise): with the noise estimated from the record
    (the windowed method: MADs of its own 20-step block sums, a density per axis), each
    axis's block sums are divided by a variance of its own known to ~0.37 x 25 = 9 degrees
    of freedom on a 5-s record, not by one pooled over 0.37 x 150, and E[1 / chi2(nu) / nu]
    = nu / (nu - 2) ~ 1.3 per axis; the MAD of a few values also reads the standard
    deviation low (by ~0.8 / n in its scale) and the fit takes a degree of freedom out of
    each axis's blocks that the MAD does not know of. On clean 5-s records the mean was 1.20,
    6.5 % of them above the band (2.5 % nominal).

    Here, per axis j: the numerator is the block sums' Q_j = sum_b S_bj^2 / n_b with the
    fit's share taken out as in :func:`fitted_residual_blocks_statistic` but axis by axis:
    for e white with unit variance, E[Q_j] = e_j = n_blocks - sum_b s_bj cov s_bj^T
    (s_bj = the axis-j row of block b's Jacobian sum over sqrt(n_b)) and var Q_j =
    2 tr(M_j^2), M_j = I - G_j, G_j[b, b'] = s_bj cov s_b'j^T; Q_j / e_j is then
    ~ chi-square(k_j) / k_j with Satterthwaite's k_j = e_j^2 / tr(M_j^2). The denominator is
    the axis's long-run variance from differences of neighbouring c-step cluster means
    inside each block (contrasts orthogonal to the block sums, so independent of them for
    white residuals, and blind to the level the whitening assumed: it cancels in the ratio),
    m AVAR times allan_correction (neighbouring steps are correlated by the sample model),
    times 1 - 2 S / (L n_b), the share of the long-run variance L a block sum of n_b steps
    of a process with sum_k k g_k = S loses at its edges (S / L = c (1 - 1 / f) / 3 from
    allan_correction's factor f = L / (L - 3 S / c)), so that numerator and denominator
    have the same expectation; the squared differences are divided by what the fit leaves of
    them, 2 D / c - tr(P H_w,j) (H_w,j = the normal matrix of the Jacobian's cluster-mean
    differences on axis j, P = covariance; exact for white residuals) rather than by 2 D / c.
    Its degrees of freedom nu = 4 D^2 / sum_b (6 c_b - 8) as in
    :func:`block_means_within_statistic`. The ratio (Q_j / e_j) / var_j is then
    F(k_j, nu); it is mapped through F's distribution function onto the chi-square(k_j)
    quantile of the same probability and the axes' quantiles summed, over sum_j k_j.
    (nan, 0) when a block holds fewer than two clusters or an axis has no variance."""
    r = np.asarray(r, dtype=float)
    r = r.reshape(len(r), -1)
    m = r.shape[1]
    j = np.asarray(jacobian, dtype=float).reshape(len(r), m, -1)
    cov = np.asarray(covariance, dtype=float)
    n = len(r)
    edges = np.linspace(0, n, n_blocks + 1).astype(int)
    sizes = np.diff(edges)
    c = min(int(cluster), int(np.min(sizes)) // 3)
    if c <= CORRELATION_LAGS or not np.all(np.isfinite(r)):
        return math.nan, 0
    q = np.zeros(m)
    s_b = np.zeros((n_blocks, m, j.shape[2]))
    sq, count, spread = np.zeros(m), 0, 0.0
    h_w = np.zeros((m, j.shape[2], j.shape[2]))
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        q += r[a:b].sum(axis=0) ** 2 / (b - a)
        s_b[i] = j[a:b].sum(axis=0) / math.sqrt(b - a)
        nc = (b - a) // c
        cm = r[a:a + nc * c].reshape(nc, c, m).mean(axis=1)
        sq += np.sum(np.diff(cm, axis=0) ** 2, axis=0)
        dj = np.diff(j[a:a + nc * c].reshape(nc, c, m, -1).mean(axis=1), axis=0)     # (nc - 1, m, p)
        h_w += np.einsum("kap,kaq->apq", dj, dj)
        count += nc - 1
        spread += 6.0 * nc - 8.0
    nu = 4.0 * count ** 2 / spread
    # the fit's share of the within-block differences (an unknown seen through a maneuver
    # faster than a cluster takes some out of them too): for white unit residuals the
    # squared differences sum to 2 D / c less tr(P H_w,j), H_w,j the differences' own
    # normal matrix on axis j
    unit = 2.0 * count / c
    kept = unit - np.einsum("pq,aqp->a", cov, h_w)
    if not np.all(kept > 0):
        return math.nan, 0
    corr = allan_correction(np.arange(n, dtype=float), r, float(c))
    s_over_l = c * (1.0 - 1.0 / corr) / 3.0
    var = sq / kept * corr * (1.0 - 2.0 * s_over_l / float(np.mean(sizes)))
    total, dof = 0.0, 0.0
    for ax in range(m):
        g = s_b[:, ax, :] @ cov @ s_b[:, ax, :].T                             # (blocks, blocks)
        mj = np.eye(n_blocks) - g
        e_j, t2 = float(np.trace(mj)), float(np.sum(mj * mj.T))
        if not (e_j > 0 and t2 > 0 and var[ax] > 0):
            return math.nan, 0
        k_j = e_j ** 2 / t2
        ratio = q[ax] / e_j / var[ax]
        lower, upper = f_cdf(ratio, k_j, nu), f_sf(ratio, k_j, nu)
        # the tail the ratio is in, so that neither quantile rounds to 0 or 1
        total += chi2_ppf(lower, k_j) if lower < 0.5 else chi2_isf(max(upper, 1e-300), k_j)
        dof += k_j
    return total / dof, max(int(round(dof)), 1)


def innovation_blocks_statistic(white, n_blocks: int = INNOVATION_BLOCKS) -> tuple[float, int]:
    """(statistic, dof) of a Kalman filter's whitened innovations
    (aligner.estimators.kalman.filter.KalmanOutput.innovations_white) over n_blocks equal
    blocks of its updates, per axis against the axis's own level read from the same blocks:
    chi-square(dof) / dof exactly when the innovations are white with a constant level on
    every axis, whatever that level is (a process noise measured from the same record
    included: it scales numerator and denominator alike).

    white (M, m): e_k = L_k^-1 (z_k - H_k x_k-), S_k = L_k L_k^T, one row per update (rows
    with a NaN left out). When the filter's model holds, the e_k are independent N(0, I)
    (the innovations of a Kalman filter are a white sequence); with its noise densities off
    by a constant factor per axis, as those measured from the record are, e_kj has a variance
    c_j of its own on axis j but stays white when the measurement noise is small against the
    process noise between updates (the gain is then ~1 whatever the densities: the
    innovations are the error's increments between updates). Per axis j and block b, split
    into halves of m1 and m2 = n_b - m1 updates with sums s1, s2: the block sum s1 + s2 and
    the contrast m2 s1 - m1 s2 are uncorrelated (cov = c_j (m2 m1 - m1 m2) = 0), so for
    Gaussian e independent, and B_j = sum_b (s1 + s2)^2 / n_b, D_j = sum_b (m2 s1 - m1
    s2)^2 / (m1 m2 n_b) are each c_j chi-square(n_blocks): F_j = B_j / D_j ~ F(n_blocks,
    n_blocks) exactly, c_j cancelling. Each F_j is mapped through F's distribution function
    onto the chi-square(n_blocks) quantile of the same probability; the axes' quantiles
    (independent: the whitening decorrelates them) are summed, over m n_blocks. A drift, a
    bias that wanders, an unmodelled misalignment or lever arm in a maneuver or a sensor
    whose units are wrong make the innovations correlated over the record, the block sums
    larger than the halves' contrasts.

    Why the halves' contrast rather than the spread of the updates about their block mean
    (W_j, chi-square(M - n_blocks), a sharper denominator): the filter's innovations on
    clean records are not quite white from one update to the next (a positive lag-1
    correlation rho, whatever noise the filter is given, the true one included), and a block
    sum carries it, 1 + 2 rho (n_b - 1) / n_b in variance, while the spread about the mean
    does not: that ratio's mean sat several standard errors above 1 on clean 5-s records.
    The halves' contrast carries
    it as the block sum does but for the one pair of updates across the halves' junction:
    the ratio is 1 + 2 rho / m high at halves of m updates, which N_BLOCKS = 5 keeps small
    on a 5-s record at 10 Hz (halves of 5 updates). Why not the NIS per dof against
    F(dof, dof_noise): the densities the filter uses are the Allan variance of the same
    record's noise increments that make the innovations, positively correlated with them,
    so the NIS per dof is narrower than F's band and not centred where a model of the
    correction says. (nan, 0) when a block holds fewer than two updates or an axis has no
    contrast."""
    e = np.asarray(white, dtype=float)
    e = e.reshape(len(e), -1)
    e = e[np.all(np.isfinite(e), axis=1)]
    n, m = e.shape
    if n < 2 * n_blocks or m == 0:
        return math.nan, 0
    edges = np.linspace(0, n, n_blocks + 1).astype(int)
    sums, contrasts = np.zeros(m), np.zeros(m)
    for a, b in zip(edges[:-1], edges[1:]):
        mid = (a + b) // 2
        m1, m2 = mid - a, b - mid
        s1, s2 = e[a:mid].sum(axis=0), e[mid:b].sum(axis=0)
        sums += (s1 + s2) ** 2 / (b - a)
        contrasts += (m2 * s1 - m1 * s2) ** 2 / (m1 * m2 * (b - a))
    if not np.all(contrasts > 0):
        return math.nan, 0
    d = float(n_blocks)
    total = 0.0
    for ratio in sums / contrasts:
        lower, upper = f_cdf(ratio, d, d), f_sf(ratio, d, d)
        # the tail the ratio is in, so that neither quantile rounds to 0 or 1
        total += chi2_ppf(lower, d) if lower < 0.5 else chi2_isf(max(upper, 1e-300), d)
    return total / (m * n_blocks), m * n_blocks


def allan_correction(t_s, x, cluster_s: float) -> np.ndarray:
    """(m,) factor by which the Allan-variance density of the columns of x (N, m) at
    cluster time cluster_s (aligner.estimators.differential.noise_density: N^2 = AVAR tau) is to be
    multiplied, in variance, to give the long-run (white-noise) density.

    Per-epoch estimates are not white from one epoch to the next (the derivative stencils
    share samples: lag-1 correlation ~0.6), and the Allan variance of m-sample clusters of
    a process with autocovariances g_k (zero beyond q < m) is (L - 3 S / m) / m, L =
    sum_k g_k the long-run variance, S = sum_{k>=1} k g_k: at 20-epoch clusters N^2 is ~6 %
    low and a statistic divided by it ~6 % high. The factor is L / (L - 3 S / m) with S
    from the sample autocovariances up to CORRELATION_LAGS, each less the mean
    autocovariance at the next 2 CORRELATION_LAGS lags (slow content -- a settling
    transient, feedback steps -- raises every small lag alike and is taken out), and
    L - 3 S / m = m AVAR. 1 where it cannot be computed; clipped to [1, 2]: the
    correlation of a derivative stencil is positive at lag 1, never a halving."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float).reshape(len(t), -1)
    ones = np.ones(x.shape[1])
    if len(t) < 4:
        return ones
    h = median_step_s(t)
    m = max(int(round(cluster_s / h)), 1)
    nb = len(t) // m
    q = CORRELATION_LAGS
    if nb < 3 or m <= q or len(t) <= 4 * q:
        return ones
    means = cluster_means(x, nb, m)
    m_avar = m * 0.5 * column_means(np.diff(means, axis=0) ** 2)
    g = autocovariances(x, 3 * q)
    base = g[q:].mean(axis=0)
    s = np.sum(np.arange(1, q + 1)[:, None] * (g[:q] - base), axis=0)
    return correction_factor(m_avar, s, m)


#: autocovariances' last series (a copy), its lags and its result (read-only, being shared)
_LAST_AUTOCOVARIANCES: list = []
#: the largest series (elements) autocovariances keeps a copy of: 8 MB
AUTOCOVARIANCES_KEPT_ELEMENTS = 1 << 20


def autocovariances(x, lags: int) -> np.ndarray:
    """(lags, m): lagged_means of the columns of x (N, m) less their means, row k-1 the
    mean product at lag k. The last series' result is kept (for a series of up to
    AUTOCOVARIANCES_KEPT_ELEMENTS) and given again for a series equal to it bit for bit:
    the differential method's density and its per-epoch consistency check both take
    allan_correction of one series of estimates, at different cluster lengths."""
    x = np.asarray(x, dtype=float)
    last = _LAST_AUTOCOVARIANCES
    if last and last[0] == lags and last[1].shape == x.shape and np.array_equal(last[1], x):
        return last[2]
    g = lagged_means(x - column_means(x), lags)
    g.flags.writeable = False
    if x.size <= AUTOCOVARIANCES_KEPT_ELEMENTS:
        last[:] = [lags, x.copy(), g]
    else:
        last.clear()
    return g


#: rows of the lagged products lagged_means forms at once (1024 rows x 24 lags x 6 axes: 1.2 MB)
LAG_CHUNK_ROWS = 1024


def lagged_means(d, lags: int, compiled: bool = True) -> np.ndarray:
    """(lags, m): row k-1 the mean over i of d[i] * d[i + k] (N - k products) for the
    columns of d (N, m), k = 1 .. lags: [np.mean(d[:-k] * d[k:], axis=0) for k ...] to the
    bit, without that sum's inner loops of m elements (one per row and lag). Compiled
    (aligner.diagnostics.compiled: every lag and column's running sum row by row) unless
    compiled=False or it cannot be built; else in numpy: the products of every lag of a
    chunk of rows formed as one (rows, lags x m) array and summed along its first axis at
    once.

    The same numbers: numpy sums a C-ordered array along its first axis row after row (not
    pairwise), so each lag's sum is the same sequence of additions, continued from chunk to
    chunk by putting the running sums in as the first row; the rows past N - k add a zero
    there, which leaves a sum as it is (a zero sum's sign aside). Each sum is divided by
    N - k as np.mean does."""
    d = np.ascontiguousarray(d, dtype=float)
    n, m = d.shape
    if n <= lags:
        raise ValueError(f"lagged_means needs more than {lags} rows, got {n}")
    lib = compiled_loops.library() if compiled else None
    if lib is not None:
        return compiled_loops.lagged_sums(lib, d, lags) / (n - np.arange(1, lags + 1))[:, None]
    padded = np.concatenate([d, np.zeros((lags, m))])
    step = padded.strides[0]
    sums = None
    for a in range(0, n, LAG_CHUNK_ROWS):
        b = min(a + LAG_CHUNK_ROWS, n)
        # later[i, (k - 1) m + j] = d[a + i + k, j], k = 1 .. lags (zero past the end)
        later = np.lib.stride_tricks.as_strided(padded[a + 1:], shape=(b - a, lags * m), strides=(step, padded.strides[1]),
                                                writeable=False)
        prod = np.tile(d[a:b], (1, lags)) * later
        for i in range(max(a, n - lags), b):
            prod[i - a, (n - 1 - i) * m:] = 0.0          # past the end: no product (a zero added)
        sums = np.add.reduce(prod if sums is None else np.concatenate([sums[None], prod]), axis=0)
    assert sums is not None
    return sums.reshape(lags, m) / (n - np.arange(1, lags + 1))[:, None]


def correction_factor(m_avar, s, m: int) -> np.ndarray:
    """allan_correction's factor from its sums: m_avar (m,) m times the Allan variance of
    m-epoch clusters, s (m,) sum_{k<=q} k (g_k - base) of the autocovariances; 1 where it
    is not finite, clipped to [1, 2]. (The online API's running sums call it too.)"""
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (np.asarray(m_avar, dtype=float) + 3.0 * np.asarray(s, dtype=float) / m) / np.asarray(m_avar, dtype=float)
    return np.where(np.isfinite(f), np.clip(f, 1.0, 2.0), 1.0)
