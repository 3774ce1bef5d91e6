"""The windowed estimator's growing and sliding windows over the normal equations, and their update epochs.

series_at_point gives the growing window's series from one linearisation point (a
batch fit's last pass: aligner.estimators.windowed.fit); GrowingWindow takes in the
steps as they arrive (running normal equations, re-linearised only when the estimate
moves: aligner.estimators.windowed.solve, RELINEARISE_SIGMA), SlidingWindow keeps the last window_steps steps; update_ends gives
the epochs at which they estimate.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from ...core.samples import is_uniform
from ...diagnostics.fisher import Observability
from .model import N_THETA, WindowedData
from .solve import (
    Chunk,
    SolutionStack,
    chunk,
    evaluate_active_steps,
    evaluate_steps,
    gauss_newton,
    moved,
    padded_matrices,
    padded_vectors,
    solve,
    solve_many,
    solve_stack,
    span,
)

#: at most this many of update_many's deferred solves are held before they are made
#: (their active normal matrices: p x p each, a few MB however long the segment)
SOLVE_BATCH = 4096
#: series_at_point's limit on a solution's distance from the one linearisation point, in
#: its sigma. The distance is statistical here (the window's estimate at t against the
#: whole segment's: about sigma(t) per unknown, so the 3 of RELINEARISE_SIGMA is passed
#: somewhere in most 300-s segments: 3.2 and 3.5 on the two of the 10-min S4 record);
#: with the model affine to < 1e-2 of the distance (RELINEARISE_SIGMA's comment), 5 sigma
#: costs < 0.05 sigma, and a segment that passes it is grown the old way.
SERIES_POINT_SIGMA = 5.0


def _rechunk(data, theta, chunks, active):
    """The chunks re-linearised at theta with one CasADi call over their whole span
    (per-step Jacobians summed per chunk in numpy), not one call per chunk."""
    k0, k1 = chunks[0].k0, chunks[-1].k1
    r, j = evaluate_steps(data, theta, k0, k1, active)
    starts = np.array([c.k0 - k0 for c in chunks])
    h = np.add.reduceat(np.einsum("nia,nib->nab", j, j), starts, axis=0)
    g = np.add.reduceat(np.einsum("nia,ni->na", j, r), starts, axis=0)
    rtr = np.add.reduceat(np.sum(r * r, axis=1), starts)
    th = np.asarray(theta, dtype=float).copy()
    return [Chunk(c.k0, c.k1, th, h[i], g[i], float(rtr[i])) for i, c in enumerate(chunks)]


class GrowingWindow:
    """The estimate as data arrives: feed epochs with update(k_end); warm-started.

    Each update linearises only the new steps at the current estimate and adds them to
    running sums of the normal equations (cost O(new steps) + O(p^3), independent of the
    window's length); the window is re-linearised as a whole (one pass, O(window)) only
    when the estimate has moved by more than RELINEARISE_SIGMA of its sigma from a
    linearisation point, which happens O(log T) times."""

    def __init__(self, data: WindowedData, active, theta0=None):
        self.data = data
        self.active = np.asarray(active, dtype=bool)
        self.h = np.zeros((N_THETA, N_THETA))
        self.rhs = np.zeros(N_THETA)
        self.lin_lo = np.full(N_THETA, np.inf)
        self.lin_hi = np.full(N_THETA, -np.inf)
        # theta0: the first linearisation point (default 0)
        self.theta = np.zeros(N_THETA) if theta0 is None else np.asarray(theta0, dtype=float).copy()
        self.k = 0
        self.obs: Observability | None = None
        self.relinearisations = 0

    def _add(self, k0, k1):
        c = chunk(self.data, self.theta, k0, k1, self.active)
        self.h += c.h
        self.rhs += c.g + c.h @ c.theta_lin
        self.lin_lo = np.minimum(self.lin_lo, c.theta_lin)
        self.lin_hi = np.maximum(self.lin_hi, c.theta_lin)

    def update(self, k_end: int):
        """Take in the steps up to epoch k_end; returns theta (N_THETA,)."""
        k_end = min(int(k_end), len(self.data.dt_s))
        if k_end > self.k:
            self._add(self.k, k_end)
            self.k = k_end
        self.theta, self.obs = solve(self.h, self.rhs, self.active)
        self._relinearise_if_moved()
        return self.theta

    def _relinearise_if_moved(self) -> None:
        """When theta has left the span the normal equations were linearised over, rebuild
        them at the current theta from all epochs taken in so far, and re-solve."""
        if not moved(self.lin_lo, self.lin_hi, self.theta, self.obs, self.active):
            return
        self.relinearisations += 1
        self.h[:], self.rhs[:] = 0.0, 0.0
        self.lin_lo, self.lin_hi = np.full(N_THETA, np.inf), np.full(N_THETA, -np.inf)
        for s in range(0, self.k, 2000):
            self._add(s, min(s + 2000, self.k))
        self.theta, self.obs = solve(self.h, self.rhs, self.active)

    def update_many(self, k_ends, linearise_steps: int = 100):
        """update() at every epoch of k_ends (increasing), linearising in blocks of at
        least linearise_steps steps: one CasADi call per block, then a solve at each
        k_end from cumulative sums of the block's per-step normal equations (all of a
        block's steps linearised at the estimate at its start). Returns a list of
        (theta (N_THETA,), Observability), one per k_end.

        The solves at a block's epochs but its last feed nothing back (the next block
        is linearised at its last solve): they are gathered, their active rows and
        columns only, and made by one solve_many per SOLVE_BATCH of them (batching the
        same operations on each matrix: the same numbers as a solve_many per block)."""
        out: list = []
        ks = [min(int(k), len(self.data.dt_s)) for k in k_ends]
        idx = np.flatnonzero(self.active)
        # the deferred solves: their places in out and their normal equations
        slots: list[int] = []
        h_parts: list[np.ndarray] = []
        rhs_parts: list[np.ndarray] = []

        def flush():
            if slots:
                sols = solve_many(np.concatenate(h_parts), np.concatenate(rhs_parts), self.active)
                for at, sol in zip(slots, sols):
                    out[at] = sol
                slots.clear()
                h_parts.clear()
                rhs_parts.clear()

        i = 0
        while i < len(ks):
            start = self.k
            j = i
            while j < len(ks) and ks[j] - start < linearise_steps:
                j += 1
            j = min(j, len(ks) - 1)
            end = ks[j]
            if end <= start:
                self.theta, self.obs = solve(self.h, self.rhs, self.active)
                out.extend([(self.theta.copy(), self.obs)] * (j - i + 1))
                i = j + 1
                continue
            theta_lin = self.theta.copy()
            # the per-step products and their running sums over the active unknowns only
            # (p x p, not N_THETA x N_THETA: the same numbers, each entry's sums in the
            # same order), laid into N_THETA at the solves' epochs alone
            r, jac = evaluate_active_steps(self.data, theta_lin, start, end, self.active)
            jac = np.ascontiguousarray(jac)     # einsum's summation order follows the layout
            hk = np.cumsum(np.einsum("nia,nib->nab", jac, jac), axis=0)
            gk = np.cumsum(np.einsum("nia,ni->na", jac, r), axis=0)
            # every solve of the block but its last deferred (solve_many, below); the
            # last by solve, whose Observability the window keeps
            ms = np.array([k - start - 1 for k in ks[i:j + 1]])
            h_sel = padded_matrices(hk[np.maximum(ms, 0)], self.active)
            g_sel = padded_vectors(gk[np.maximum(ms, 0)], self.active)
            h_all = np.where((ms >= 0)[:, None, None], self.h + h_sel, self.h)
            rhs_all = np.where((ms >= 0)[:, None], self.rhs + (g_sel + h_sel @ theta_lin), self.rhs)
            if len(ms) > 1:
                slots.extend(range(len(out), len(out) + len(ms) - 1))
                out.extend([None] * (len(ms) - 1))
                h_parts.append(h_all[:-1][:, idx[:, None], idx[None, :]])
                rhs_parts.append(rhs_all[:-1])
                if len(slots) >= SOLVE_BATCH:
                    flush()
            out.append(solve(h_all[-1], rhs_all[-1], self.active))
            h_end = padded_matrices(hk[-1], self.active)
            self.h = self.h + h_end
            self.rhs = self.rhs + padded_vectors(gk[-1], self.active) + h_end @ theta_lin
            self.lin_lo = np.minimum(self.lin_lo, theta_lin)
            self.lin_hi = np.maximum(self.lin_hi, theta_lin)
            self.k = end
            self.theta, self.obs = out[-1]
            self._relinearise_if_moved()
            i = j + 1
        flush()
        return out

    def finish(self, max_iter=8):
        """A full Gauss-Newton pass over everything taken in; returns theta."""
        self.theta, self.obs, chunks = gauss_newton(self.data, self.active, 0, self.k, self.theta, max_iter)
        self.h = sum(c.h for c in chunks)
        self.rhs = sum(c.g + c.h @ c.theta_lin for c in chunks)
        self.lin_lo, self.lin_hi = span(c.theta_lin for c in chunks)
        return self.theta


def series_at_point(r_lin: np.ndarray, j_lin: np.ndarray, theta_lin, active, k_ends, block_steps: int = 8192):
    """The growing window's solves at every epoch of k_ends (increasing step counts) with
    every step linearised at one point theta_lin (N_THETA,): the solves of the running
    sums of the per-step normal equations of r_lin (n, 6), j_lin (n, 6, p) (the whitened
    residuals and Jacobians of the active unknowns at theta_lin: a batch fit's last pass,
    aligner.estimators.windowed.fit). Returns a SolutionStack (aligner.estimators.windowed.solve),
    one solution per k_end; or None when a solution is more than SERIES_POINT_SIGMA of its sigma
    from theta_lin (the window must then be re-linearised as it grows:
    GrowingWindow.update_many).

    With theta_lin the whole segment's fit, the window at the last epoch is that fit's
    last Gauss-Newton iteration, and an earlier one is off its own fit's point by its
    distance to theta_lin, which is its own error less the segment's: about its own
    sigma, statistically (see SERIES_POINT_SIGMA).
    The sums run over block_steps steps at a time (memory: block_steps p^2 floats)."""
    a = np.asarray(active, dtype=bool)
    idx = np.flatnonzero(a)
    th = np.asarray(theta_lin, dtype=float)
    ks = np.asarray([int(k) for k in k_ends], dtype=np.int64)
    n, p = len(r_lin), len(idx)
    h_sel, g_sel = np.empty((len(ks), p, p)), np.empty((len(ks), p))
    h_run, g_run = np.zeros((p, p)), np.zeros(p)
    for s in range(0, n, block_steps):
        e = min(s + block_steps, n)
        jac = np.ascontiguousarray(j_lin[s:e])
        # per step J^T J and J^T r (matmul: a third of einsum's time), summed between
        # the selected ends (reduceat), those sums accumulated: the running sums at the
        # ends alone, not at every step (rounding order aside, the same sums)
        hs = np.matmul(np.swapaxes(jac, 1, 2), jac)
        gs = np.matmul(np.swapaxes(jac, 1, 2), r_lin[s:e, :, None])[:, :, 0]
        at = np.flatnonzero((ks > s) & (ks <= e))
        if len(at):
            cut = ks[at] - s
            starts = np.concatenate([[0], cut[:-1]])
            h_sel[at] = np.cumsum(np.add.reduceat(hs[:cut[-1]], starts, axis=0), axis=0) + h_run
            g_sel[at] = np.cumsum(np.add.reduceat(gs[:cut[-1]], starts, axis=0), axis=0) + g_run
            h_run, g_run = h_sel[at[-1]] + hs[cut[-1]:].sum(axis=0), g_sel[at[-1]] + gs[cut[-1]:].sum(axis=0)
        else:
            h_run, g_run = h_run + hs.sum(axis=0), g_run + gs.sum(axis=0)
    out = []
    for b0 in range(0, len(ks), SOLVE_BATCH):
        hb = h_sel[b0:b0 + SOLVE_BATCH]
        rhs = padded_vectors(g_sel[b0:b0 + SOLVE_BATCH] + hb @ th[idx], a)
        sols = solve_stack(hb, rhs, a)
        sig = np.sqrt(np.maximum(np.diagonal(sols.pinv, axis1=1, axis2=2), 0.0))
        sig = np.where(sig > 0, sig, np.inf)
        if np.any(np.abs(sols.theta[:, idx] - th[idx]) / sig > SERIES_POINT_SIGMA):
            return None
        out.append(sols)
    if len(out) == 1:
        return out[0]
    return SolutionStack(*(np.concatenate([getattr(o, f) for o in out])
                           for f in ("theta", "observable", "sigma", "pinv")))


class SlidingWindow:
    """The estimate over the last window_steps steps only (bounded cost and memory).

    Chunks older than the window are dropped (the window is chunk-aligned: it spans
    between window_steps and window_steps + the last update's steps). Running sums,
    recomputed from the kept chunks every 256 updates against rounding drift."""

    def __init__(self, data: WindowedData, active, window_steps: int):
        self.data = data
        self.active = np.asarray(active, dtype=bool)
        self.window_steps = int(window_steps)
        self.chunks: deque[Chunk] = deque()
        self.h = np.zeros((N_THETA, N_THETA))
        self.rhs = np.zeros(N_THETA)
        self.theta = np.zeros(N_THETA)
        self.k = 0
        self.obs: Observability | None = None
        self.n_updates = 0

    def _resum(self):
        self.h = sum((c.h for c in self.chunks), np.zeros((N_THETA, N_THETA)))
        self.rhs = sum((c.g + c.h @ c.theta_lin for c in self.chunks), np.zeros(N_THETA))

    def update(self, k_end: int):
        k_end = min(int(k_end), len(self.data.dt_s))
        if k_end > self.k:
            c = chunk(self.data, self.theta, self.k, k_end, self.active)
            self.chunks.append(c)
            self.h += c.h
            self.rhs += c.g + c.h @ c.theta_lin
            self.k = k_end
        while len(self.chunks) > 1 and self.chunks[1].k0 <= self.k - self.window_steps:
            c = self.chunks.popleft()
            self.h -= c.h
            self.rhs -= c.g + c.h @ c.theta_lin
        self.n_updates += 1
        if self.n_updates % 256 == 0:
            self._resum()
        self.theta, self.obs = solve(self.h, self.rhs, self.active)
        if moved(*span(c.theta_lin for c in self.chunks), self.theta, self.obs, self.active):
            self.chunks = deque(_rechunk(self.data, self.theta, list(self.chunks), self.active))
            self._resum()
            self.theta, self.obs = solve(self.h, self.rhs, self.active)
        return self.theta


def update_ends(t_s, interval_s: float, per: int) -> list:
    """The step counts k (epoch indices, increasing, the last = N-1) at which a growing or
    sliding window gives an estimate: every `per` steps on a uniform grid, and on a grid
    that is not (jitter, bridged drop-outs) the first epoch at or after each multiple of
    interval_s from the start."""
    t = np.asarray(t_s, dtype=float)
    n_steps = len(t) - 1
    if is_uniform(t):
        return list(range(per, n_steps, per)) + [n_steps]
    marks = t[0] + interval_s * np.arange(1, int((t[-1] - t[0]) / interval_s) + 1)
    ks = np.unique(np.clip(np.searchsorted(t, marks - 1e-9 * interval_s, side="left"), 1, n_steps))
    return [int(k) for k in ks if k < n_steps] + [n_steps]
