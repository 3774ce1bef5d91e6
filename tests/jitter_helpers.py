"""Records with jittered epochs and bridged samples for the tests, from a simulation at a
high rate (aligner/sim/simulator.py makes uniform records only): the slave's instants are picked
from the fine grid (instant samples) or its fine interval means averaged over each real
step (mean-prev samples), the master taken at the same epochs."""
from __future__ import annotations

import numpy as np

from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.sim.simulator import simulate


def jittered_indices(n_fine: int, every: int, jitter: int, seed: int) -> np.ndarray:
    """Fine-grid indices 0, ~every, ~2 every, ... each moved by up to +-jitter fine steps
    (uniformly drawn integers; jitter / every of the step), increasing, the first 0."""
    rng = np.random.default_rng(seed)
    nominal = np.arange(0, n_fine - jitter, every)
    idx = nominal + rng.integers(-jitter, jitter + 1, size=len(nominal))
    idx[0] = 0
    return np.clip(idx, 0, n_fine - 1)


def jittered_record(scenario="S1", *, rate_hz=100.0, fine=10, jitter=1, seed=1, samples="instant",
                    **sim_kw):
    """(sim at fine * rate_hz, master, slave) on jittered epochs: steps 1 / rate_hz +-
    jitter / fine of it (10 % with fine=10, jitter=1)."""
    sim = simulate(scenario, rate_hz=rate_hz * fine, seed=seed, **sim_kw)
    n = len(sim.slave.t_s)
    idx = jittered_indices(n, fine, jitter, seed + 1000)
    nav = sim.master.nav
    mnav = NavSolution(nav.t_s[idx], nav.rpy_rad[idx], nav.v_ned_mps[idx], nav.lat_rad[idx], nav.lon_rad[idx],
                       nav.h_m[idx])
    t = sim.slave.t_s[idx]
    if samples == "instant":
        f, w = sim.slave.f_b_mps2[idx], sim.slave.w_ib_b_radps[idx]
    else:
        # mean-prev over each real step from the fine mean-prev samples (sim with imu_samples="mean-prev")
        assert sim.slave.samples == "mean-prev"
        cf = np.vstack([np.zeros((1, 3)), np.cumsum(sim.slave.f_b_mps2, axis=0)])
        cw = np.vstack([np.zeros((1, 3)), np.cumsum(sim.slave.w_ib_b_radps, axis=0)])
        # fine sample j is the mean over [t_j-1, t_j]; the coarse k over [t_idx[k-1], t_idx[k]]
        lo = np.r_[idx[0] - (idx[1] - idx[0]), idx[:-1]]
        lo = np.maximum(lo, 0)
        cnt = np.maximum(idx - lo, 1)[:, None]
        f = (cf[idx + 1] - cf[lo + 1]) / cnt
        w = (cw[idx + 1] - cw[lo + 1]) / cnt
        f[0], w[0] = sim.slave.f_b_mps2[0], sim.slave.w_ib_b_radps[0]
    slave = ImuData(t, f, w, samples)
    return sim, MasterData(mnav), slave
