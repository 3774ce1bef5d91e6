"""The windowed estimator's batch fit: Gauss-Newton passes over a segment, the noise re-estimated at each.

fit() is the fit every window starts from: each pass is one Gauss-Newton iteration
(the normal equations of every step at the current theta, one solve); when the noise
is estimated from the record (fit_with_noise), the densities and the solution are
iterated at each pass's point, from one evaluation of the steps whitened by unit
densities (aligner.estimators.windowed.noise). It stops when the step is below the
Gauss-Newton rule (1e-3 sigma on every unknown) and the densities moved by at most
NOISE_TOLERANCE, both at the same pass. The last pass's per-step residuals and
Jacobians are kept (:class:`Fit`): the growing window's series is made from them
(aligner.estimators.windowed.windows.series_at_point), and the consistency statistic
takes the fit's share out with them.

Why one sequence, not noise rounds each with a Gauss-Newton run to its own end, then a
growing window from theta = 0 and a final Gauss-Newton run: each of those ends in an
iteration whose only result is that the step was below the rule, and the window's
relinearisations repeat the fit's first iterations. The fixed point is the same (a
theta where the step is below the rule at the densities its residuals give); the
compiled passes to it are 2 per 300-s segment of the 10-min S4 record instead of ~7.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...diagnostics.fisher import Observability
from .model import N_THETA, WindowedData
from .noise import (
    NOISE_ROUNDS,
    NOISE_TOLERANCE,
    block_sums,
    noise_from_block_sums,
    noise_from_residuals,
    residuals_and_jacobian,
    set_noise,
)
from .solve import normal_equations, solve, step_residuals

#: steps per call of the compiled normal-equation loop (gauss_newton's chunks)
CHUNK_STEPS = 2000
#: the Gauss-Newton stopping rule: every unknown's step at most this many sigma
STEP_SIGMA = 1e-3


@dataclass
class Fit:
    """The last pass of :func:`fit`. theta (N_THETA,): the solution; obs: its
    Observability (aligner.diagnostics.fisher.analyse); theta_lin (N_THETA,): the point
    the pass linearised at; h (N_THETA, N_THETA): J^T J there (whitened, zero for
    inactive unknowns), rhs (N_THETA,): J^T r + J^T J theta_lin; r_lin (n, 6), j_lin
    (n, 6, p): the pass's whitened residuals and Jacobians of the active unknowns at
    theta_lin (None when the pass summed them in the compiled loop: a first pass that
    met the rule, keep_steps False); residuals (n, 6): the whitened residuals at theta;
    rounds: the noise estimates made (0: the noise was given); passes; converged: the
    step and the noise met their rules at the last pass."""

    theta: np.ndarray
    obs: Observability
    theta_lin: np.ndarray
    h: np.ndarray
    rhs: np.ndarray
    r_lin: np.ndarray | None
    j_lin: np.ndarray | None
    residuals: np.ndarray
    rounds: int
    passes: int
    converged: bool


def normal_sums(data: WindowedData, theta, active, k0: int = 0, k1: int | None = None):
    """(H (N_THETA, N_THETA), rhs (N_THETA,)) of steps k0..k1-1 linearised at theta: the
    compiled loop's sums per CHUNK_STEPS steps, added up (gauss_newton's numbers)."""
    k1 = len(data.dt_s) if k1 is None else k1
    h, rhs = np.zeros((N_THETA, N_THETA)), np.zeros(N_THETA)
    for s in range(k0, k1, CHUNK_STEPS):
        hc, gc, _ = normal_equations(data, theta, s, min(s + CHUNK_STEPS, k1), active)
        h = h + hc
        rhs = rhs + (gc + hc @ theta)
    return h, rhs


def step_sums(r: np.ndarray, jac: np.ndarray, theta, active):
    """(H, rhs) as :func:`normal_sums` from per-step r (n, 6), J (n, 6, p) at theta
    (the same sums, added in another order: rounding)."""
    idx = np.flatnonzero(np.asarray(active, dtype=bool))
    h, g = np.zeros((N_THETA, N_THETA)), np.zeros(N_THETA)
    h[np.ix_(idx, idx)] = np.einsum("nia,nib->ab", jac, jac)
    g[idx] = np.einsum("nia,ni->a", jac, r)
    return h, g + h @ np.asarray(theta, dtype=float)


def fit(data: WindowedData, active, max_iter: int = 8, estimate_noise: bool = False,
        keep_steps: bool = True) -> Fit:
    """Gauss-Newton from theta = 0 over the whole segment, one iteration per pass (the
    normal equations at the current theta, one solve), with data's densities, or with
    estimate_noise densities read from the record (:func:`fit_with_noise`; data's
    densities on entry are not used, and on return are the last pass's). Stops at the
    first pass whose step is at most STEP_SIGMA sigma on every active unknown, at most
    max_iter passes. keep_steps (densities given): every pass but the first evaluates
    the per-step residuals and Jacobians (kept in the Fit for the growing window; the
    first, from theta = 0, sums them in the compiled loop, and is evaluated again per
    step only if it is also the last)."""
    if estimate_noise:
        return fit_with_noise(data, active, max_iter)
    active = np.asarray(active, dtype=bool)
    theta = np.zeros(N_THETA)
    for p in range(1, int(max_iter) + 1):
        r_lin = j_lin = None
        if keep_steps and p > 1:
            r_lin, j_lin = residuals_and_jacobian(data, theta, active)
            h, rhs = step_sums(r_lin, j_lin, theta, active)
        else:
            h, rhs = normal_sums(data, theta, active)
        new, obs = solve(h, rhs, active)
        step_ok = _step_ok(new, theta, obs, active)
        theta_lin, theta = theta, new
        if step_ok:
            break
    if keep_steps and r_lin is None:
        r_lin, j_lin = residuals_and_jacobian(data, theta_lin, active)
    return Fit(theta=theta, obs=obs, theta_lin=theta_lin, h=h, rhs=rhs, r_lin=r_lin, j_lin=j_lin,
               residuals=step_residuals(data, theta, active=active), rounds=0, passes=p, converged=step_ok)


def _step_ok(new, theta, obs, active) -> bool:
    """The Gauss-Newton stopping rule: every active unknown's step within STEP_SIGMA sigma."""
    sig = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
    return bool(np.all(np.abs((new - theta)[active]) <= STEP_SIGMA * np.where(sig > 0, sig, np.inf)))


def fit_with_noise(data: WindowedData, active, max_iter: int = 8, keep_first_jacobian: bool | None = None) -> Fit:
    """:func:`fit` with the densities read from the record, fit and noise iterated together.

    Each pass evaluates the per-step residuals and Jacobians at theta once, whitened by
    unit densities (the step's Q_k^(-1/2) with N = 1: C_k^T / sqrt(dt_k v_k)): any
    densities' whitened rows are those rows over the axis's density (set_noise's
    whitening is diag(1/N) times it), so the normal equations of any densities are
    sums of per-axis ones, J_i^T J_i / N_i^2, made once per pass. At the pass's point,
    densities and solution are iterated: the solution with the current densities, the
    residuals there predicted linearly (r - J (theta' - theta), the model affine to
    < 1e-2 of the step: RELINEARISE_SIGMA's comment), the densities from them
    (aligner.estimators.windowed.noise.noise_from_residuals), until no density moves by
    more than NOISE_TOLERANCE (at most NOISE_ROUNDS times). The first pass's densities
    start from its residuals at theta = 0, biases removed by a straight line per axis
    (what prepare reads). The solution kept at a pass is the one with the newest
    densities, those estimated at the solution before it (what a round of fit and noise
    made). Stops at the first pass whose step meets the rule and whose last estimate
    moved the densities by at most NOISE_TOLERANCE; at most max_iter passes. Every noise
    estimate is a round (Fit.rounds).

    What this saves against a compiled pass per noise round and per Gauss-Newton
    iteration: the passes are the Gauss-Newton iterations alone (2 on a segment whose
    biases the first iteration from 0 finds to the rule), and no residual pass of
    their own. The residuals at the solution (for the noise and the consistency
    statistic) are the linear prediction from the last point: off the exact ones by
    the model's curvature times a step within the rule.

    With the biases alone estimated (the defaults) the passes after the first evaluate
    the residuals only and keep the first pass's Jacobian (from theta = 0; a chord
    Gauss-Newton step, a quarter of a pass's compiled time): the Jacobian of the
    biases hardly moves with theta, the misalignment's does (a rotation). Measured on
    42 simulated 60-s records (S1-S4, paper/tactical/consumer): the estimates moved by
    at most 4e-11 sigma, the sigmas by at most 1.3e-3 relative, the growing series by
    5.6e-4 sigma, against 4e-2 sigma and 6 % with the misalignment and lever arm
    estimated too, which therefore keep the Jacobian of each pass. keep_first_jacobian:
    None that rule, True / False the chord step or a Jacobian per pass always."""
    active = np.asarray(active, dtype=bool)
    idx = np.flatnonzero(active)
    if not (np.all(data.n_acc == 1.0) and np.all(data.n_gyro == 1.0)):    # prepare's unit densities kept
        set_noise(data, np.ones(3), np.ones(3))
    root_w = np.sqrt(data.step_weight())[:, None]
    theta = np.zeros(N_THETA)
    dens = None
    rounds = 0
    chord = (bool(np.all(active[:6])) and not np.any(active[6:])) if keep_first_jacobian is None \
        else bool(keep_first_jacobian)
    j1 = h_axes = j_sums = None
    for p in range(1, int(max_iter) + 1):
        if chord and j1 is not None:
            r1 = step_residuals(data, theta, active=active)     # the first pass's J kept
        else:
            r1, j1 = residuals_and_jacobian(data, theta, active)
            # the per-axis normal equations: J_i^T J_i (6, p, p), J_i^T r_i (6, p)
            h_axes = np.stack([j1[:, i, :].T @ j1[:, i, :] for i in range(6)])
            # the noise rounds read the predicted residuals' block sums alone: those of
            # r1 less those of J1 times the step (linear; rounding order aside the same
            # numbers as the sums of r1 - J1 d, without a pass over every step per round)
            j_sums = block_sums(j1 * root_w[:, :, None])
        assert j1 is not None and h_axes is not None and j_sums is not None
        if dens is None:
            na, ng = noise_from_residuals(data, r1 * root_w, detrend=True)
            dens = np.concatenate([ng, na])
        g_axes = np.stack([j1[:, i, :].T @ r1[:, i] for i in range(6)])
        r_sums = block_sums(r1 * root_w)

        def solve_at(dens):
            w2 = 1.0 / dens ** 2
            h = np.zeros((N_THETA, N_THETA))
            h[np.ix_(idx, idx)] = np.tensordot(w2, h_axes, axes=1)
            g = np.zeros(N_THETA)
            g[idx] = w2 @ g_axes
            rhs = g + h @ theta
            new, obs = solve(h, rhs, active)
            return new, obs, h, rhs

        new, obs, h, rhs = solve_at(dens)
        for _ in range(NOISE_ROUNDS):
            rounds += 1
            na, ng = noise_from_block_sums(data, r_sums - j_sums @ (new - theta)[idx])
            moved = np.concatenate([ng, na])
            noise_ok = float(np.max(np.abs(moved / dens - 1))) <= NOISE_TOLERANCE
            # the newest densities, and the solution with them (as a round's fit would)
            dens = moved
            new, obs, h, rhs = solve_at(dens)
            if noise_ok:
                break
        step_ok = _step_ok(new, theta, obs, active)
        theta_lin, theta = theta, new
        if step_ok and noise_ok:
            break
    assert dens is not None and j1 is not None, "max_iter >= 1: at least one pass"
    r_new = r1 - j1 @ (theta - theta_lin)[idx]      # the residuals predicted at the solution kept
    set_noise(data, dens[3:], dens[:3])
    scale = (1.0 / dens)[None, :]
    return Fit(theta=theta, obs=obs, theta_lin=theta_lin, h=h, rhs=rhs, r_lin=r1 * scale,
               j_lin=j1 * scale[:, :, None], residuals=r_new * scale, rounds=rounds, passes=p,
               converged=step_ok and noise_ok)
