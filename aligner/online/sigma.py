"""The online differential method's sigma (aligner.online.Differential): the batch
method's noise propagation as running sums over the per-epoch estimates so far."""
from __future__ import annotations

import math

import numpy as np

from ..diagnostics.consistency import CORRELATION_LAGS, correction_factor


class SigmaTracker:
    """The differential method's sigma (aligner.estimators.differential: noise_density and
    filtered_sigma), as running sums over the estimates so far: the Allan variance of the
    per-epoch estimates at the method's cluster length, corrected for their correlation
    (estimates_density: aligner.diagnostics.consistency.allan_correction, its autocovariances from
    running lagged products, shifted by the first estimate so that large biases do not
    cancel digits); for filter "mean", density /
    sqrt(window) with the window the estimator reports (its memory); for "lowpass", the
    filter's gain recursion g_k = a_k^2 g_{k-1} + (1 - a_k)^2 / dt_k (the variance is
    density^2 g_k) and the zero start's lag |y| P / (1 - P), P = prod a_k."""

    def __init__(self, settings, step_s: float):
        from ..estimators.differential import NOISE_CLUSTER_S

        self.s = settings
        self.h = step_s
        self.m = max(int(round(NOISE_CLUSTER_S / step_s)), 1)
        self.pending: tuple | None = None  # the first row waits for the second (dt_0 = t_1 - t_0)
        self.t0: float | None = None
        self.t_prev: float | None = None
        self.g = 0.0
        self.log_p = 0.0
        self.block = np.zeros(6)
        self.in_block = 0
        self.prev_mean: np.ndarray | None = None
        self.sumsq = np.zeros(6)
        self.n_diff = 0
        self.n = 0
        # allan_correction's autocovariances, lags 1..3 q: sums of z_i z_{i+k}, z = raw - raw_0,
        # the sum of z, the first and the latest 3 q values of z
        self.lags = 3 * CORRELATION_LAGS
        self.ref: np.ndarray | None = None
        self.prod = np.zeros((self.lags, 6))
        self.total = np.zeros(6)
        self.head: list = []
        self.tail = np.zeros((self.lags, 6))    # tail[-1] the latest

    def add(self, t, y, raw, memory_s: float = 0.0) -> None:
        if self.n == 0 and self.pending is None:
            self.pending = (t, raw)
            return
        if self.pending is not None:
            t0, raw0 = self.pending
            self.pending = None
            self.t0, self.t_prev = t0, t0 - (t - t0)
            if self.s.lowpass_init != "zero":
                self.g = 1.0 / (t - t0)
            self._row(t0, raw0)
        self._row(t, raw)

    def add_many(self, t, raw) -> None:
        """add() of many rows at once, t (k,) s and raw (k, 6) per-epoch estimates, in order
        (y and the memory are not needed by the sums): the same sums, vectorised over the
        rows, so the same to rounding (the sums are added in another order)."""
        t = np.asarray(t, dtype=float)
        raw = np.asarray(raw, dtype=float).reshape(-1, 6)
        i = 0
        while i < len(t) and (self.pending is not None or self.n == 0):   # the first rows: add()'s start
            self.add(float(t[i]), None, raw[i])
            i += 1
        t, raw = t[i:], raw[i:]
        k = len(t)
        if k == 0:
            return
        if self.s.filter == "lowpass":
            dt = np.diff(np.r_[self.t_prev, t])
            a = np.exp(-dt / np.maximum(self.s.lowpass_tau_s, self.s.lowpass_growth * (t - self.t0)))
            g = self.g
            for ak, bk in zip((a * a).tolist(), ((1 - a) ** 2 / dt).tolist()):
                g = ak * g + bk
            self.g = g
            self.log_p += float(np.sum(np.log(a)))
        self.t_prev = float(t[-1])
        z = raw - self.ref
        # lagged products: the new values times the values 1..lags before them
        o = min(self.n, self.lags)
        hist = np.concatenate([self.tail[self.lags - o:], z])
        for lag in range(1, self.lags + 1):
            lo = max(o, lag)
            if lo < len(hist):
                self.prod[lag - 1] += np.sum(hist[lo:] * hist[lo - lag:len(hist) - lag], axis=0)
        keep = hist[-self.lags:]
        self.tail = np.concatenate([np.zeros((self.lags - len(keep), 6)), keep])
        if len(self.head) < self.lags:
            self.head.extend(list(z[:self.lags - len(self.head)]))
        self.total += z.sum(axis=0)
        self.n += k
        # the Allan clusters: complete the open one, then whole ones, the rest opens the next
        fill = self.m - self.in_block
        if k < fill:
            self.block += raw.sum(axis=0)
            self.in_block += k
            return
        means = [(self.block + raw[:fill].sum(axis=0)) / self.m]
        rest = raw[fill:]
        whole = len(rest) // self.m
        if whole:
            means.extend(rest[:whole * self.m].reshape(whole, self.m, 6).sum(axis=1) / self.m)
        left = rest[whole * self.m:]
        self.block = left.sum(axis=0) if len(left) else np.zeros(6)
        self.in_block = len(left)
        mean_arr = np.array(means)
        if self.prev_mean is not None:
            mean_arr = np.concatenate([self.prev_mean[None, :], mean_arr])
        d = np.diff(mean_arr, axis=0)
        self.sumsq += np.sum(d * d, axis=0)
        self.n_diff += len(d)
        self.prev_mean = mean_arr[-1].copy()

    def _row(self, t, raw) -> None:
        dt = t - self.t_prev
        if self.s.filter == "lowpass":       # the mean's sigma needs only its window (sigma())
            tau = max(self.s.lowpass_tau_s, self.s.lowpass_growth * (t - self.t0))
            a = math.exp(-dt / tau)
            self.g = a * a * self.g + (1 - a) ** 2 / dt
            self.log_p += math.log(a)
        self.t_prev = t
        if self.ref is None:
            self.ref = np.array(raw, dtype=float)
        z = np.asarray(raw, dtype=float) - self.ref
        k = min(self.n, self.lags)
        if k:                               # z_new times the previous 1..k values
            self.prod[:k] += z[None, :] * self.tail[::-1][:k]
        self.tail = np.roll(self.tail, -1, axis=0)
        self.tail[-1] = z
        if len(self.head) < self.lags:
            self.head.append(z)
        self.total += z
        self.n += 1
        self.block += raw
        self.in_block += 1
        if self.in_block == self.m:
            mean = self.block / self.m
            if self.prev_mean is not None:
                self.sumsq += (mean - self.prev_mean) ** 2
                self.n_diff += 1
            self.prev_mean = mean
            self.block = np.zeros(6)
            self.in_block = 0

    def sigma(self, y, memory_s: float = 0.0) -> np.ndarray:
        if self.n_diff < 2:                 # fewer than 3 clusters: no density yet
            return np.full(6, np.nan)
        dens2 = 0.5 * self.sumsq / self.n_diff * self.m * self.h * self._correction()
        if self.s.filter == "mean":
            return np.sqrt(dens2 / (memory_s if memory_s > 0 else self.h))
        var = dens2 * self.g
        if self.s.lowpass_init == "zero":
            p = math.exp(self.log_p)
            var = var + (np.abs(y) * p / max(1 - p, 1e-300)) ** 2
        return np.sqrt(var)


    def _correction(self) -> np.ndarray:
        """allan_correction (aligner.diagnostics.consistency) of the estimates so far, from the sums."""
        q, n, m = CORRELATION_LAGS, self.n, self.m
        nb = self.n_diff + 1
        if n < 4 or nb < 3 or m <= q or n <= 4 * q:
            return np.ones(6)
        mu = self.total / n
        head = np.cumsum(np.array(self.head), axis=0)             # sums of the first k values
        tail = np.cumsum(self.tail[::-1], axis=0)                 # sums of the last k values
        k = np.arange(1, self.lags + 1)[:, None]
        # sum_{i < n-k} (z_i - mu)(z_{i+k} - mu) = prod_k - mu (A_k + B_k) + (n - k) mu^2
        a_k = self.total - tail
        b_k = self.total - head
        g = (self.prod - mu * (a_k + b_k) + (n - k) * mu ** 2) / (n - k)
        base = g[q:].mean(axis=0)
        s = np.sum(k[:q] * (g[:q] - base), axis=0)
        return correction_factor(0.5 * self.sumsq / self.n_diff * m, s, m)
