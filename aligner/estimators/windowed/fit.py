"""The windowed estimator's batch fit: Gauss-Newton passes over a segment, the noise re-estimated between them.

fit() is the fit every window starts from: each pass is one Gauss-Newton iteration
(the normal equations of every step at the current theta, one solve) followed, when
the noise is estimated from the record, by a new estimate of the densities from the
residuals at the new theta (aligner.estimators.windowed.noise). It stops when the step
is below the Gauss-Newton rule (1e-3 sigma on every unknown) and the densities moved by
at most NOISE_TOLERANCE, both at the same pass. The last pass's per-step residuals and
Jacobians are kept (:class:`Fit`): the growing window's series is made from them
(aligner.estimators.windowed.windows.series_at_point), and the consistency statistic
takes the fit's share out with them.

Why one sequence, not noise rounds each with a Gauss-Newton run to its own end, then a
growing window from theta = 0 and a final Gauss-Newton run: each of those ends in an
iteration whose only result is that the step was below the rule, and the window's
relinearisations repeat the fit's first iterations. The fixed point is the same (a
theta where the step is below the rule at the densities its residuals give); the
passes to it are about 2 (10-min S4 record: 2 per 300-s segment) instead of ~7.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...diagnostics.fisher import Observability
from .model import N_THETA, WindowedData
from .noise import (
    NOISE_ROUNDS,
    NOISE_TOLERANCE,
    noise_from_residuals,
    residuals_and_jacobian,
    set_noise,
    unweighted_residuals,
    whitened,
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
    """Gauss-Newton from theta = 0 over the whole segment, one iteration per pass; with
    estimate_noise, data's densities re-estimated after each pass from the residuals at
    its solution (set for the next pass: the last pass's densities, the ones its normal
    equations were whitened with, are what data keeps). Stops at the first pass whose
    step is at most STEP_SIGMA sigma on every active unknown and (estimate_noise) whose
    densities moved by at most NOISE_TOLERANCE; at most max_iter passes, and
    NOISE_ROUNDS more when the noise is estimated. keep_steps: every pass but the first
    evaluates the per-step residuals and Jacobians (kept in the Fit for the growing
    window and the consistency statistic; the first, from theta = 0, sums them in the
    compiled loop, and is evaluated again per step only if it is also the last)."""
    active = np.asarray(active, dtype=bool)
    theta = np.zeros(N_THETA)
    limit = int(max_iter) + (NOISE_ROUNDS if estimate_noise else 0)
    rounds = 0
    r_u = None
    for p in range(1, limit + 1):
        r_lin = j_lin = None
        if keep_steps and p > 1:
            r_lin, j_lin = residuals_and_jacobian(data, theta, active)
            h, rhs = step_sums(r_lin, j_lin, theta, active)
        else:
            h, rhs = normal_sums(data, theta, active)
        new, obs = solve(h, rhs, active)
        sig = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
        step_ok = bool(np.all(np.abs((new - theta)[active]) <= STEP_SIGMA * np.where(sig > 0, sig, np.inf)))
        theta_lin, theta = theta, new
        noise_ok = True
        if estimate_noise:
            r_u = unweighted_residuals(data, theta, active)
            rounds += 1
            na, ng = noise_from_residuals(data, r_u)
            change = max(float(np.max(np.abs(na / data.n_acc - 1))), float(np.max(np.abs(ng / data.n_gyro - 1))))
            noise_ok = change <= NOISE_TOLERANCE
            if not (step_ok and noise_ok) and p < limit:
                set_noise(data, na, ng)
        if step_ok and noise_ok:
            break
    if keep_steps and r_lin is None:
        r_lin, j_lin = residuals_and_jacobian(data, theta_lin, active)
    residuals = whitened(data, r_u) if r_u is not None else step_residuals(data, theta, active=active)
    return Fit(theta=theta, obs=obs, theta_lin=theta_lin, h=h, rhs=rhs, r_lin=r_lin, j_lin=j_lin,
               residuals=residuals, rounds=rounds, passes=p, converged=step_ok and noise_ok)
