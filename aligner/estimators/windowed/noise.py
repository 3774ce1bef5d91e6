"""The windowed estimator's noise: whitening, densities from the record, the residuals' consistency.

set_noise whitens the steps by the slave's noise densities; estimate_noise reads them
from the step residuals (robust block sums; aligner.estimators.windowed.fit iterates fit
and noise); block_consistency is the fit's consistency entry (its residuals against the noise).
"""
from __future__ import annotations

import math

import numpy as np

from ...core.samples import is_uniform
from ...diagnostics.consistency import (
    MAD_EFFICIENCY,
    check,
    fitted_residual_blocks_within_statistic,
    residual_blocks_statistic,
)
from ...diagnostics.metrics import robust_std
from .model import N_THETA, WindowedData
from .solve import evaluate_active_steps, step_residuals


def set_noise(data: WindowedData, n_acc, n_gyro) -> None:
    """Whitening Q_k^(-1/2) = (dt_k v_k)^(-1/2) blockdiag(diag(1/N_g) C_k^T, diag(1/N_a) C_k^T),
    dt_k the step's own length and v_k its variance factor (WindowedData.step_variance:
    a step that integrates a bridged sample weighs less)."""
    n_acc = np.broadcast_to(np.asarray(n_acc, dtype=float), (3,)).copy()
    n_gyro = np.broadcast_to(np.asarray(n_gyro, dtype=float), (3,)).copy()
    # laid out column-major (wt[k] = W_k^T, C-contiguous), the order the compiled loops
    # read (WindowedData.wsqrt_columns then needs no copy); wsqrt is its transposed view.
    # W_k[i, j] = C_k[j, i] / N[i] * s_k = wt[k, j, i]: the same divisions and products.
    c = data.c_bn_start
    wt = np.zeros((len(data.dt_s), 6, 6))
    s = 1.0 / np.sqrt(data.step_weight())[:, None, None]
    wt[:, :3, :3] = c / n_gyro[None, None, :] * s
    wt[:, 3:, 3:] = c / n_acc[None, None, :] * s
    data.wsqrt = np.swapaxes(wt, 1, 2)
    data.n_acc, data.n_gyro = n_acc, n_gyro


#: steps summed per block of the noise estimate and of the consistency check
NOISE_BLOCK = 20
#: relative change of every noise density below which fit and noise have converged
NOISE_TOLERANCE = 0.01
#: at most this many noise estimates at each Gauss-Newton pass of a fit
#: (aligner.estimators.windowed.fit.fit_with_noise: solution and densities iterated at its point)
NOISE_ROUNDS = 6


def unweighted_residuals(data: WindowedData, theta=None, active=None) -> np.ndarray:
    """(n, 6) the unweighted step residuals resolved in body axes with the master
    attitude (C_k^T e_k: the whitening without the noise densities and the steps'
    lengths) at theta (N_THETA,) with the unknowns in `active`; theta None: at theta = 0
    with the biases alone. :func:`estimate_noise` reads the densities from them."""
    saved = data.wsqrt
    wt = np.zeros((len(data.dt_s), 6, 6))       # column-major, as set_noise lays it
    wt[:, :3, :3] = data.c_bn_start
    wt[:, 3:, 3:] = data.c_bn_start
    data.wsqrt = np.swapaxes(wt, 1, 2)
    if theta is None:
        act = np.zeros(N_THETA, bool)
        act[:6] = True
        th = np.zeros(N_THETA)
    else:
        act, th = np.asarray(active, dtype=bool), np.asarray(theta, dtype=float)
    try:
        return step_residuals(data, th, active=act)
    finally:
        data.wsqrt = saved


def estimate_noise(data: WindowedData, block: int = NOISE_BLOCK, theta=None, active=None):
    """Noise densities (N_a, N_g) (3,) each from the record: :func:`noise_from_residuals`
    of the unweighted step residuals at theta (:func:`unweighted_residuals`; theta
    None: at theta = 0, the biases removed by a straight-line fit per axis)."""
    return noise_from_residuals(data, unweighted_residuals(data, theta, active), block, detrend=theta is None)


def noise_from_residuals(data: WindowedData, r: np.ndarray, block: int = NOISE_BLOCK, detrend: bool = False):
    """Noise densities (N_a, N_g) (3,) each from the unweighted step residuals r (n, 6)
    (:func:`unweighted_residuals`),
    summed over blocks of `block` steps (the long-run variance, which is what
    the bias estimate feels: with "instant" samples the INS's cubic sample model
    correlates neighbouring steps, and single steps would read N low by ~sqrt(0.59)),
    N^2 = var(block sum / sqrt(block duration)), per axis. The variance is robust: the median
    absolute deviation of the block sums about their median, over 0.6745 (outliers and a
    few bad blocks do not inflate it). Each block's duration is the sum of its own steps
    (times their variance factors, WindowedData.step_variance). detrend: the block sums
    less a straight-line fit per axis (the residuals at theta = 0, before any fit: the
    biases removed)."""
    return noise_from_block_sums(data, block_sums(r, block), block, detrend)


def block_sums(r: np.ndarray, block: int = NOISE_BLOCK) -> np.ndarray:
    """(nb, ...) the sums of r (n, ...) over its whole blocks of `block` steps (what
    noise_from_block_sums reads; linear in r: the sums of r - J d are those of r less
    those of J times d). ValueError for fewer than 4 blocks."""
    nb = len(r) // block
    if nb < 4:
        raise ValueError("record too short to estimate the noise; give the noise densities or a grade")
    return r[:nb * block].reshape(nb, block, *r.shape[1:]).sum(axis=1)


def noise_from_block_sums(data: WindowedData, sums: np.ndarray, block: int = NOISE_BLOCK, detrend: bool = False):
    """:func:`noise_from_residuals` from the residuals' block sums (nb, 6) (:func:`block_sums`)."""
    nb = len(sums)
    # each block sum over the root of its own duration (times the steps' variance
    # factors: bridged samples), so that every block has variance N^2 (on a uniform grid
    # the same as the common block duration, block x mean step, which is kept there)
    uniform = data.step_variance is None and is_uniform(data.t_s)
    if not uniform:
        duration = data.step_weight()[:nb * block].reshape(nb, block).sum(axis=1)
        sums = sums / np.sqrt(duration)[:, None]
    if detrend:
        tb = np.arange(nb, dtype=float)
        sums = sums - np.stack([np.polyval(np.polyfit(tb, sums[:, j], 1), tb) for j in range(6)], axis=1)
    out = robust_std(sums)
    if uniform:
        out = out / math.sqrt(block * float(np.mean(data.dt_s)))
    return out[3:], out[:3]


def residuals_and_jacobian(data: WindowedData, theta, active, chunk_steps: int = 2000):
    """(r (n, 6), J (n, 6, p)): the whitened step residuals and Jacobian of the active
    unknowns at theta over the whole window (evaluate_active_steps in chunks; r the same
    numbers as step_residuals'), for the chi-square and the consistency statistic of a fit."""
    act = np.asarray(active, dtype=bool)
    n = len(data.dt_s)
    r_out, j_out = np.empty((n, 6)), np.empty((n, 6, int(act.sum())))
    for s0 in range(0, n, chunk_steps):
        s1 = min(s0 + chunk_steps, n)
        r_out[s0:s1], j_out[s0:s1] = evaluate_active_steps(data, theta, s0, s1, act)
    return r_out, j_out


def block_consistency(r_all: np.ndarray, n_unknowns: int, noise_source: str, estimated: bool,
                      weights=None, fit=None) -> dict:
    """The consistency entry (aligner.diagnostics.consistency) of a windowed fit from the whitened
    step residuals r_all (n, 6) at the solution. Noise given: their level, summed over
    blocks of NOISE_BLOCK steps (the INS's sample model correlates neighbouring
    steps: a single step's whitened residual has variance ~0.6, a block sum's the long-run
    variance the densities describe), sum of squares / block over (blocks x 6 - unknowns).
    weights: (n,) the steps' Q scale dt_k v_k (WindowedData.step_weight) when they differ:
    the block sum is then of the unwhitened increments, sum sqrt(w_k) r_k, over the root
    of the block's total sum w_k (its real duration), a unit-variance number again; None
    = equal steps (the same number as equal weights, up to rounding).
    Noise estimated from the record: whiteness over the record; fit = (J, pinv) of the
    solution (J (n, 6, p) the whitened step Jacobian of its active unknowns, pinv their
    (p, p) covariance): the block sums, with the fit's own share of them taken
    out exactly (an axis matrix or a misalignment seen through a maneuver faster than a
    block takes out less than one degree of freedom each; counted as one, 5 of 40 clean
    S-turn records were flagged), against a long-run variance measured inside the blocks,
    axis by axis (aligner.diagnostics.consistency.fitted_residual_blocks_within_statistic:
    chi-square's band, no dof_noise); without fit, one degree of freedom per unknown
    against the estimated densities (residual_blocks_statistic, F's band)."""
    what = f"the noise densities ({noise_source})"
    if estimated:
        if fit is not None:
            # the block sums against a variance measured inside the blocks, axis by axis
            # (fitted_residual_blocks_within_statistic): independent of the densities the
            # whitening used, which were read from these residuals (MADs of their 20-step
            # block sums, ~9 degrees of freedom per axis on 5 s); divided by those
            # densities, with an F band of the six axes' pooled degrees of freedom, the
            # statistic's mean on clean 5-s records was 1.20 and 6.5 % were flagged
            jac, pinv = fit
            stat, dof = fitted_residual_blocks_within_statistic(r_all, jac, pinv, cluster=NOISE_BLOCK)
            if math.isfinite(stat) and dof > 0:
                return check(stat, dof, "residual_block_chi2_per_dof", what, RESIDUAL_REMEDY)
            # a record too short for it (a block of fewer than two clusters): the block
            # sums against the estimated densities, with F's band, as without a fit
        stat, dof = residual_blocks_statistic(r_all, n_unknowns)
        # the densities are MADs of the record's own 20-step block sums (estimate_noise)
        dof_noise = MAD_EFFICIENCY * 6 * (len(r_all) // NOISE_BLOCK)
        return check(stat, dof, "residual_block_chi2_per_dof", what, RESIDUAL_REMEDY, dof_noise=dof_noise)
    nb = len(r_all) // NOISE_BLOCK
    if weights is None:
        sums = r_all[:nb * NOISE_BLOCK].reshape(nb, NOISE_BLOCK, -1).sum(axis=1)
        norm = NOISE_BLOCK
    else:
        w = np.asarray(weights, dtype=float)[:nb * NOISE_BLOCK].reshape(nb, NOISE_BLOCK)
        sums = (r_all[:nb * NOISE_BLOCK].reshape(nb, NOISE_BLOCK, -1) * np.sqrt(w)[:, :, None]).sum(axis=1)
        sums = sums / np.sqrt(w.sum(axis=1))[:, None]
        norm = 1
    dof = sums.size - n_unknowns
    stat = float(np.sum(sums * sums) / norm / max(dof, 1))
    return check(stat, dof, "residual_chi2_per_dof", what, RESIDUAL_REMEDY)


#: what to change when a regression's residuals disagree with its noise (windowed, imu)
RESIDUAL_REMEDY = (
    "give the slave's noise densities (vrw_mps_rts, arw_rad_rts) or its grade as settings, or leave them out to "
    "have them estimated; a model error (an unestimated misalignment, lever arm or time offset: "
    "--estimate-misalignment and the like), or biases that are not constant, also show here")
