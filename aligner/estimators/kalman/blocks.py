"""The Kalman filter's inputs formed for many feedback segments at once: the master's part of the model inputs (MasterInputs) and the updates' scaled H with the master's quaternions (UpdateMatrices), each the same bits as the per-segment call's.

aligner.estimators.kalman.filter.run takes them block by block (one set of numpy calls
for many one-second segments instead of one each).
"""
from __future__ import annotations

import numpy as np

from ...core.cbuild import address
from ...core.data import NavSolution
from .model import master_inputs, master_quaternions, measurement_jacobians

#: the H of at least this many updates are formed at once where they do not depend on the
#: slave's corrections (UpdateMatrices: 4 x 3 x 39 doubles each from the generated function;
#: 500 keep a block's ~2 MB of them near the cache, which 2000 did not: ~40 % less time per H)
BLOCK_UPDATES = 500


class MasterInputs:
    """aligner.estimators.kalman.model.master_inputs of a run's steps, formed BLOCK_UPDATES *
    10 steps at a time when asked for (:meth:`rows`): one set of numpy calls for many feedback
    segments instead of one each (the same bits: elementwise in each step's epochs)."""

    def __init__(self, nav: NavSolution):
        self.nav = nav
        self.lo = self.hi = 0
        self.parts: tuple[np.ndarray, ...] = ()
        self.base: tuple[int, ...] = ()
        self.row_bytes: tuple[int, ...] = ()

    def rows(self, k0: int, k1: int) -> tuple[np.ndarray, ...]:
        """master_inputs of steps k0..k1-1 (step k: epochs k, k + 1)."""
        self._cover(k0, k1)
        return tuple(x[k0 - self.lo:k1 - self.lo] for x in self.parts)

    def addresses(self, k0: int, k1: int) -> tuple[int, ...]:
        """The addresses of step k0's rows of :meth:`rows`' arrays (C-contiguous float64),
        which hold steps k0..k1-1: what the compiled model steps take (ModelSteps.into)."""
        self._cover(k0, k1)
        return tuple(b + (k0 - self.lo) * r for b, r in zip(self.base, self.row_bytes))

    def _cover(self, k0: int, k1: int) -> None:
        if not (self.lo <= k0 and k1 <= self.hi):
            self.lo, self.hi = k0, min(len(self.nav.t_s) - 1, max(k1, k0 + 10 * BLOCK_UPDATES))
            self.parts = tuple(np.ascontiguousarray(x, dtype=float) for x in master_inputs(self.nav, self.lo, self.hi))
            self.base = tuple(address(x) for x in self.parts)
            self.row_bytes = tuple(x.strides[0] for x in self.parts)


class UpdateMatrices:
    """The scaled H (m, n) of the updates at epochs upd (U,) (every update of a run, in
    order) and the master's attitude quaternions there, formed BLOCK_UPDATES at a time
    when asked for (:meth:`rows`): one call of the generated Jacobians for many feedback
    segments instead of one each. Only where the lever arm is not kept, as then the
    corrected slave rate (which enters its columns only) is not needed
    (aligner.estimators.kalman.model.measurement_jacobians); the entries are the same bits
    as the per-segment call's."""

    def __init__(self, parts, attitude_form: str, nav: NavSolution, upd, keep, d):
        self.parts, self.form, self.nav, self.upd = parts, attitude_form, nav, np.asarray(upd, dtype=int)
        self.keep, self.d = keep, d
        self.quaternions = "attitude" in parts and attitude_form == "rotvec"
        self.lo = self.hi = 0
        self.h: np.ndarray = np.zeros((0, 3 * len(parts), len(keep)))
        self.q: list | None = None

    def rows(self, u0: int, u1: int) -> tuple[np.ndarray, list | None]:
        """(H (u1 - u0, m, n) scaled by d, the master quaternions or None) of updates u0..u1-1."""
        self._cover(u0, u1)
        if not self.quaternions:
            return self.h[u0 - self.lo:u1 - self.lo], None
        if self.q is None:
            self.q = master_quaternions(self.nav, self.upd[self.lo:self.hi])
        return self.h[u0 - self.lo:u1 - self.lo], self.q[u0 - self.lo:u1 - self.lo]

    def block(self, u0: int) -> tuple[int, int, np.ndarray]:
        """(lo, hi, H (hi - lo, m, n) C-contiguous) of the block of updates lo..hi-1 that
        holds update u0 (formed from u0 when none does): what the compiled segments take
        (aligner.estimators.kalman.segment_runs), which form the master's quaternions themselves."""
        self._cover(u0, u0 + 1)
        return self.lo, self.hi, self.h

    def _cover(self, u0: int, u1: int) -> None:
        """H of a block of updates from u0 holding u1 - 1, unless the block formed holds u0..u1-1
        (its quaternions formed when first asked for)."""
        if not (self.lo <= u0 and u1 <= self.hi):
            self.lo, self.hi = u0, min(len(self.upd), max(u1, u0 + BLOCK_UPDATES))
            ks = self.upd[self.lo:self.hi]
            h = measurement_jacobians(self.parts, self.form, self.nav, ks, np.zeros((len(ks), 3)))
            self.h = np.ascontiguousarray(h[:, :, self.keep] * self.d[None, None, :])
            self.q = None
