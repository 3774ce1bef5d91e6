"""The differential method on records as they come from a vehicle: jittered steps,
bridged samples, segments combined by information (aligner.estimators.differential.estimate_segment,
aligner.estimators.backends.estimate_segment).

Tolerances and where they come from:
- C vs Python (ins="streaming") on a jittered record: 1e-9 relative, the figure of
  tests/test_c_runtime.py (same arithmetic, numpy.gradient and the filter recursion
  round differently: 4e-14 measured on uniform records).
- The noise density of white noise on a jittered grid: the Allan variance of nb
  clusters has a relative standard error sqrt(2 / (nb - 1)) on the variance, half that
  on the density: 1000 clusters, 2.2 %; bound 4 of those, 9 %.
- Two halves against the whole record: both are the time-weighted mean of the same
  per-epoch estimates except the MEAN_START_EPOCHS left out after the restart at the
  half and the epochs whose rates change there (a few of 3000): their share of the
  window, times the per-epoch scatter, is ~ sqrt(10 / 3000) sigma_whole; bound 0.25 sigma.
"""
from __future__ import annotations

import numpy as np
import pytest
from jitter_helpers import jittered_record

import aligner
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.settings import DifferentialMethodSettings
from aligner.estimators.backends import estimate_segment
from aligner.estimators.differential import (
    BRIDGED_EXCLUDE_EPOCHS,
    DifferentialSettings,
    bridged_weights,
    noise_density,
    run,
)
from aligner.estimators.segments import combine
from aligner.estimators.wander import method_sigmas
from aligner.sim.simulator import simulate

AGREE = 1e-9


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b) / np.abs(b)))


@pytest.mark.slow
def test_c_agrees_with_python_on_a_jittered_record():
    """backend="c" and the Python method with the same (streaming) INS on a record
    jittered by +-10 % of its step: series and sigma (C uses each sample's own dt in
    its differences and in the mean)."""
    sim, master, slave = jittered_record("S4", heading_deg=30.0, grade="paper", duration_s=10.0, seed=3)
    rc = aligner.estimate(master, slave, method="differential", backend="c")
    rp = aligner.estimate(master, slave, method="differential", ins="streaming")
    for key in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        assert _rel(getattr(rc, key), getattr(rp, key)) <= AGREE, key
    from aligner.core.columns import SERIES_BIAS
    for col in SERIES_BIAS:
        assert _rel(rc.series[col][20:], rp.series[col][20:]) <= AGREE, col
    # and against the truth: the paper's 1 % at 10 s holds on the jittered record
    truth = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
    est = np.r_[rp.bias_acc_mps2, rp.bias_gyro_radps]
    sig = np.r_[rp.sigma_bias_acc_mps2, rp.sigma_bias_gyro_radps]
    assert np.all(np.abs(est - truth) < 4 * sig), (est - truth) / sig


def test_noise_density_on_a_jittered_grid():
    """White per-epoch estimates of density N on steps 10 ms +-10 %: each epoch's
    variance N^2 / dt_k; the time-clustered Allan variance recovers N (module docstring)."""
    rng = np.random.default_rng(9)
    n = 20001
    dt = 0.01 * (1 + rng.uniform(-0.1, 0.1, n))
    t = np.concatenate([[0.0], np.cumsum(dt[1:])])
    dens = np.array([1e-3, 2e-6])
    x = rng.normal(size=(n, 2)) * dens / np.sqrt(dt)[:, None]
    got = noise_density(t, x)
    assert np.all(np.abs(got / dens - 1) < 0.09), got / dens


def test_savgol_refuses_a_jittered_record_naming_the_setting():
    sim, master, slave = jittered_record("S1", grade="paper", duration_s=2.0, seed=3)
    with pytest.raises(ValueError, match="differentiator='savgol'.*differentiator='central'"):
        run(master, slave, DifferentialSettings(differentiator="savgol"))


def test_bridged_samples_are_left_out_of_the_mean():
    """The per-epoch estimates within BRIDGED_EXCLUDE_EPOCHS of a bridged sample get
    weight 0: the final mean is the step-weighted mean of the other per-epoch estimates
    (after the MEAN_START_EPOCHS start), to float rounding; sigma counts only their
    window."""
    from aligner.runtime.streaming import MEAN_START_EPOCHS

    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=6.0, seed=4)
    n = len(sim.slave.t_s)
    flags = np.zeros(n, bool)
    flags[[100, 101, 350, n - 2]] = True
    w = bridged_weights(flags, n)
    k = BRIDGED_EXCLUDE_EPOCHS
    assert np.all(w[100 - k:101 + k + 1] == 0) and w[100 - k - 1] == 1 and w[101 + k + 1] == 1
    assert np.count_nonzero(w == 0) == (2 + 2 * k) + (1 + 2 * k) + (k + 2)
    slave = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, bridged=flags)
    out = run(sim.master, slave)
    plain = run(sim.master, sim.slave)
    raw = np.hstack([out.raw_acc_mps2, out.raw_gyro_radps])
    np.testing.assert_array_equal(raw, np.hstack([plain.raw_acc_mps2, plain.raw_gyro_radps]))
    dt = np.diff(out.t_s, prepend=out.t_s[0] - (out.t_s[1] - out.t_s[0])) * w
    dt[:MEAN_START_EPOCHS] = 0.0
    want = (dt[:, None] * raw).sum(axis=0) / dt.sum()
    np.testing.assert_allclose(np.r_[out.acc_mps2[-1], out.gyro_radps[-1]], want, rtol=1e-12, atol=0)
    assert out.tau_s[-1] == pytest.approx(dt.sum(), rel=1e-12)
    assert np.all(out.sigma_acc_mps2[-1] > plain.sigma_acc_mps2[-1])


def _sub(master, slave, sl):
    nav = master.nav
    return (MasterData(NavSolution(*(a[sl] for a in (nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad,
                                                     nav.h_m)))), slave.subset(sl))


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["python", "c"])
def test_segments_combine_by_information(backend):
    """One segment: x the final estimate, information diag(1 / sigma^2), not
    sequential, and aligner.estimate's result unchanged. Two halves combined: the whole
    record's estimate within a fraction of its sigma (module docstring)."""
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=30.0, seed=6)
    s = DifferentialMethodSettings(backend=backend)
    whole = estimate_segment(sim.master, sim.slave, s, None)
    res = aligner.estimate(sim.master, sim.slave, method="differential", backend=backend)
    x = np.r_[res.bias_acc_mps2, res.bias_gyro_radps]
    sig = np.concatenate(method_sigmas(res))     # the method's own (the result's end value adds the walk)
    np.testing.assert_array_equal(whole.x, x)
    np.testing.assert_array_equal(whole.information, np.diag(1 / sig ** 2))
    assert not whole.sequential and whole.observable.all()
    n = len(sim.slave.t_s)
    h = n // 2
    p1 = estimate_segment(*_sub(sim.master, sim.slave, slice(0, h + 1)), s, None)
    p2 = estimate_segment(*_sub(sim.master, sim.slave, slice(h, n)), s, combine([p1]))
    both = combine([p1, p2])
    assert np.all(np.abs(both.x - whole.x) < 0.25 * sig), (both.x - whole.x) / sig
    # the information adds: the halves' sigma is the whole's to the few epochs left out at
    # the restart and the spread of each half's correlation correction of the density
    # (aligner.diagnostics.consistency.allan_correction from 15 s: ~1.4 % in sigma per axis, measured
    # spread of one axis's factor from 30 s ~1 %): 5 % is over 3 of those spreads
    np.testing.assert_allclose(both.sigma, sig, rtol=0.05)


@pytest.mark.slow
def test_segments_density_leaves_out_the_feedback_segments_ends():
    """The Kalman filter's noise pass (feedback every second) measures the density inside
    the segments: the one-sided rates at a segment's two ends are left out. Made visible
    by spoiling exactly those epochs: the whole-run density grows, the segments' does not
    change at all (the same epochs enter it)."""
    from dataclasses import replace

    from aligner.estimators.differential import SEGMENT_END_EPOCHS, estimates_density, raw_estimates, segments_density

    sim = simulate("S2", grade="tactical", duration_s=10.0, seed=4)
    out = run(sim.master, sim.slave, DifferentialSettings(feedback_interval_s=1.0))
    assert len(set(out.segment_starts)) >= 10               # a restart every second
    clean = segments_density(out)
    assert np.all(np.isfinite(clean))
    ends = np.zeros(len(out.t_s), dtype=bool)
    for s in sorted(set(out.segment_starts)):
        ends[s:s + SEGMENT_END_EPOCHS] = True
        ends[max(s - SEGMENT_END_EPOCHS, 0):s] = True
    ends[-SEGMENT_END_EPOCHS:] = True
    spoil = np.repeat(np.where(ends, 1e3, 0.0)[:, None], 6, axis=1)
    bad = replace(out, raw_acc_mps2=out.raw_acc_mps2 + spoil[:, :3], raw_gyro_radps=out.raw_gyro_radps + spoil[:, 3:])
    np.testing.assert_array_equal(segments_density(bad), clean)
    assert np.all(estimates_density(bad.t_s, raw_estimates(bad)) > 10 * clean)
