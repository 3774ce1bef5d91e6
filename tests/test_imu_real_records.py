"""The IMU-to-IMU regression (aligner.estimators.imu_to_imu) on records as they come from a vehicle:
jittered epochs, master and slave at different, non-integer-ratio rates, bridged samples,
and its per-segment estimate (aligner.estimators.segments.SegmentEstimate).

The records are built here from the simulator's continuous trajectory: the master IMU
at ~50 Hz and the slave at ~100 Hz, each epoch moved by up to +-5 % of the step (steps
within +-10 %), interval means integrated over each sample's own cell by 8-point
Gauss-Legendre, white noise of density N giving per-sample stds N / sqrt(h_k) (interval
means) or N sqrt(rate) (instant).
"""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core.data import ImuData, MasterData
from aligner.core.grades import GRADES
from aligner.core.rotations import mounting_dcm
from aligner.core.samples import cell_edges
from aligner.core.settings import ImuSettings
from aligner.diagnostics.fisher import ABSOLUTE_SCALES
from aligner.estimators.imu_to_imu import estimate_imu, estimate_segment
from aligner.estimators.segments import SegmentEstimate
from aligner.sim.simulator import simulate

MU_RAD = np.array([1e-3, -2e-3, 3e-3])
LEVER_M = np.array([0.5, -0.3, 0.2])
TAU_S = 0.003
GRADE = GRADES["tactical"]
NOISE = dict(vrw_mps_rts=GRADE.vrw_mps_rts, arw_rad_rts=GRADE.arw_rad_rts)
#: the factor the regression applies to a bridged sample's noise variance (aligner.records.gaps)
try:
    from aligner.records.gaps import BRIDGED_VARIANCE_FACTOR
except ImportError:          # until the gaps module is merged: its value, 1.5
    BRIDGED_VARIANCE_FACTOR = 1.5

_GX, _GW = np.polynomial.legendre.leggauss(8)


def _means(fn, edges):
    a, b = edges[:-1], edges[1:]
    nodes = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * _GX[None, :]
    v = fn(nodes.ravel()).reshape(len(a), len(_GX), -1)
    return np.einsum("nqd,q->nd", v, _GW) / 2


def _epochs(rng, rate_hz, t0, t1, jitter):
    h = 1.0 / rate_hz
    n = int(np.floor((t1 - t0) * rate_hz)) + 1
    return t0 + np.arange(n) * h + rng.uniform(-jitter / 2, jitter / 2, n) * h


def record(samples, seed, *, duration_s=30.0, master_hz=50.0, slave_hz=100.0, jitter=0.1, noise=True,
           mu=None, lever=None, tau=0.0):
    """(master, slave, truth) on jittered epochs (module docstring). master_hz None: the
    master IMU on the slave's epochs. jitter: the epochs' spread, a fraction of the step
    (0.1: each epoch within +-5 % of its nominal instant, steps within +-10 %)."""
    sim = simulate("S3", duration_s=duration_s + 1.0, rate_hz=10.0, seed=seed, grade="tactical")
    traj = sim.trajectory
    rng = np.random.default_rng(seed)
    ts = _epochs(rng, slave_hz, 0.2, duration_s, jitter)
    tm = ts if master_hz is None else _epochs(rng, master_hz, 0.0, duration_s + 0.5, jitter)

    def master_fn(tt):
        f, w = traj.imu(tt)
        return np.concatenate([f, w], axis=1)

    def slave_fn(tt):
        tt = np.asarray(tt) - tau
        f, w = traj.imu(tt)
        if lever is not None:
            f = f + np.cross(traj.angular_acceleration(tt), lever) + np.cross(w, np.cross(w, lever))
        return np.concatenate([f, w], axis=1)

    if samples == "instant":
        mi, si, std = master_fn(tm), slave_fn(ts), np.full(len(ts), np.sqrt(slave_hz))
    else:
        mi = _means(master_fn, cell_edges(tm, samples))
        e = cell_edges(ts, samples)
        si, std = _means(slave_fn, e), 1.0 / np.sqrt(np.diff(e))
    c_sb = mounting_dcm(np.zeros(3) if mu is None else mu, "exp")
    k = 1.0 if noise else 0.0
    f = si[:, :3] @ c_sb.T + sim.truth.bias_acc_mps2 \
        + k * rng.standard_normal((len(ts), 3)) * GRADE.vrw_mps_rts * std[:, None]
    w = si[:, 3:] @ c_sb.T + sim.truth.bias_gyro_radps \
        + k * rng.standard_normal((len(ts), 3)) * GRADE.arw_rad_rts * std[:, None]
    master = MasterData(nav=traj.nav(tm), imu=ImuData(tm, mi[:, :3], mi[:, 3:], samples), source="master")
    return master, ImuData(ts, f, w, samples, source="slave"), sim.truth


def _z_bias(res, truth):
    return np.r_[(res.bias_acc_mps2 - truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
                 (res.bias_gyro_radps - truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]


def _sigma_bias(res):
    return np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]


@pytest.mark.slow
@pytest.mark.parametrize("samples, master_hz", [("instant", 37.3), ("mean-prev", 50.0), ("mean-next", 73.1)])
def test_jittered_different_rates_noise_free_all_unknowns(samples, master_hz):
    """Noise-free slave at ~100 Hz, master IMU at ~37, 50 or 73 Hz, both jittered, with mu,
    lever arm and time offset: every observable unknown within 0.01 sigma (measured <= 9e-4:
    the master's resampling, O(h^4) on its running integral, the derivatives on the real
    grid, the dropped tau^2 terms; the uniform record's own test allows 0.1). Before the
    cell centres entered the coarse time offset, 50 Hz interval means against 100 Hz ones
    started it 5 ms off and the lever arm ended 0.11 sigma off."""
    master, slave, truth = record(samples, 4, noise=False, mu=MU_RAD, lever=LEVER_M, tau=TAU_S,
                                  master_hz=master_hz)
    assert not np.allclose(np.diff(slave.t_s), np.diff(slave.t_s).mean(), rtol=0.01)
    res = estimate_imu(master, slave, **NOISE, estimate_misalignment=True, estimate_lever_arm=True,
                       estimate_time_offset=True)
    z = np.r_[_z_bias(res, truth), (res.misalignment_rad - MU_RAD) / res.sigma_misalignment_rad,
              (res.lever_arm_m - LEVER_M) / res.sigma_lever_arm_m,
              (res.time_offset_s - TAU_S) / res.sigma_time_offset_s]
    ok = np.isfinite(z)
    assert ok.sum() >= 9          # roll only (S3): some axes are unobservable, the rest must be there
    assert np.all(np.abs(z[ok]) < 0.01), z


@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_jittered_within_3_sigma_and_sigma_as_clean(samples):
    """Noisy biases on the jittered 50 / 100 Hz record: within 3 sigma of the truth, and
    sigma within 0.1 % of the clean record's (uniform, one rate, same span): the bias
    information is the sum over the samples of 1 / their variance (interval means:
    sum h_k / N^2, the span covered, the same to a step's jitter, 5e-4 / 30 s; instant:
    the number of samples over N^2 rate, the same). Measured: equal to 1e-5. The series
    comes every update_interval_s of time, not every so many samples."""
    master, slave, truth = record(samples, 11)
    res = estimate_imu(master, slave, **NOISE)
    clean_m, clean_s, clean_truth = record(samples, 11, master_hz=None, jitter=0.0)
    clean = estimate_imu(clean_m, clean_s, **NOISE)
    assert np.all(np.abs(_z_bias(res, truth)) < 3.0), _z_bias(res, truth)
    ratio = _sigma_bias(res) / _sigma_bias(clean)
    assert np.all(np.abs(ratio - 1.0) < 1e-3), ratio
    # the series every update_interval_s (0.1 s) of time: each row the last sample at or
    # before its mark, so rows are 0.1 s apart to one step (0.011 s at most here)
    steps = np.diff(res.series["t_s"])[:-1]
    assert np.all(np.abs(steps - 0.1) <= 0.0111), (steps.min(), steps.max())


def _bias_sigma(total_s):
    """The bias sigma (6,) of a biases-only regression whose samples' information sums
    to total_s / N^2 (N the density): plus aligner.diagnostics.fisher's weak prior (1/scale^2)."""
    n = np.repeat([GRADE.vrw_mps_rts, GRADE.arw_rad_rts], 3)
    scale = np.repeat([ABSOLUTE_SCALES["b_a"], ABSOLUTE_SCALES["b_g"]], 3)
    return 1.0 / np.sqrt(total_s / n ** 2 + 1.0 / scale ** 2)


def _bridge(slave: ImuData, every: int) -> tuple[ImuData, np.ndarray]:
    """Drop every `every`-th sample (single drop-outs) and put it back as aligner.records.gaps
    does for interval means: at the midpoint of its neighbours' epochs, their mean,
    flagged bridged."""
    t, f, w = slave.t_s.copy(), slave.f_b_mps2.copy(), slave.w_ib_b_radps.copy()
    idx = np.arange(every, len(t) - 1, every)
    t[idx] = 0.5 * (t[idx - 1] + t[idx + 1])
    f[idx] = 0.5 * (f[idx - 1] + f[idx + 1])
    w[idx] = 0.5 * (w[idx - 1] + w[idx + 1])
    flags = np.zeros(len(t), dtype=bool)
    flags[idx] = True
    return ImuData(t, f, w, slave.samples, source=slave.source, bridged=flags), idx


@pytest.mark.slow
def test_bridged_slave_samples_weigh_less():
    """Interval means with 2 % of the slave samples bridged: the bias information is
    sum_k h_k / (N^2 F_k), F_k = BRIDGED_VARIANCE_FACTOR on a bridged sample, 1 on the
    others (biases only, no misalignment: the Jacobian is the identity per sample), so
    sigma = N / sqrt(sum h_k / F_k) (with aligner.diagnostics.fisher's weak prior) to float
    precision (1e-9 relative: sums of 3000 terms); and the estimates stay within 3 sigma."""
    master, slave, truth = record("mean-prev", 5)
    bridged, idx = _bridge(slave, 50)
    res = estimate_imu(master, bridged, **NOISE)
    h = np.diff(cell_edges(bridged.t_s, "mean-prev"))
    f_k = np.where(bridged.bridged, BRIDGED_VARIANCE_FACTOR, 1.0)
    expect = _bias_sigma(np.sum(h / f_k))
    np.testing.assert_allclose(_sigma_bias(res), expect, rtol=1e-9)
    plain = estimate_imu(master, slave, **NOISE)
    assert np.all(_sigma_bias(res) > _sigma_bias(plain))
    assert np.all(np.abs(_z_bias(res, truth)) < 3.0), _z_bias(res, truth)


@pytest.mark.slow
def test_bridged_master_samples_weigh_less():
    """Master IMU samples flagged bridged (50 Hz, every 25th): each slave row whose cell
    overlaps a flagged master cell or its neighbours (the resampling spline spreads a
    cell's error one cell on) gets the extra variance (F - 1) of a slave sample:
    sigma = N / sqrt(sum h_k / (1 + (F - 1) m_k)) to float precision."""
    master, slave, truth = record("mean-prev", 6)
    flags = np.zeros(len(master.imu.t_s), dtype=bool)
    flags[25:-25:25] = True
    imu = ImuData(master.imu.t_s, master.imu.f_b_mps2, master.imu.w_ib_b_radps, "mean-prev", bridged=flags)
    res = estimate_imu(MasterData(nav=master.nav, imu=imu, source="master"), slave, **NOISE)
    em, e = cell_edges(master.imu.t_s, "mean-prev"), cell_edges(slave.t_s, "mean-prev")
    lo, hi = em[np.flatnonzero(flags) - 1], em[np.flatnonzero(flags) + 2]      # flagged cell +- one
    m_k = np.array([np.any((lo < b) & (hi > a)) for a, b in zip(e[:-1], e[1:])])
    assert 3 * flags.sum() <= m_k.sum() <= 8 * flags.sum()
    h = np.diff(e)
    expect = _bias_sigma(np.sum(h / (1 + (BRIDGED_VARIANCE_FACTOR - 1) * m_k)))
    np.testing.assert_allclose(_sigma_bias(res), expect, rtol=1e-9)
    assert np.all(np.abs(_z_bias(res, truth)) < 3.0), _z_bias(res, truth)


@pytest.mark.slow
def test_estimate_segment_is_the_segment_estimate():
    """estimate_segment: x in aligner.estimators.segments' order (biases, misalignment, lever arm,
    time offset) equal to the result's values; information the inverse of the result's
    covariance on the observable axes (sigma to 1e-6: the observability analysis' weak
    prior, ~1e-10 of the data's information, and a plain inverse of it); zero rows and
    columns on the unobservable ones; and estimate_imu on a
    one-segment record is that segment's result."""
    master, slave, _ = record("instant", 7, duration_s=20.0, mu=MU_RAD, lever=LEVER_M, tau=TAU_S)
    kw = dict(**NOISE, estimate_misalignment=True, estimate_lever_arm=True, estimate_time_offset=True)
    part = estimate_segment(master, slave, ImuSettings.from_kwargs(**kw), None)
    assert isinstance(part, SegmentEstimate)
    assert part.unknowns == ("bias_acc", "bias_gyro", "misalignment", "lever_arm", "time_offset")
    r = part.result
    vals = np.r_[r.bias_acc_mps2, r.bias_gyro_radps, r.misalignment_rad, r.lever_arm_m, r.time_offset_s]
    sig = np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps, r.sigma_misalignment_rad, r.sigma_lever_arm_m,
                r.sigma_time_offset_s]
    np.testing.assert_array_equal(part.x, vals)
    ok = part.observable
    assert np.array_equal(ok, np.isfinite(vals))
    cov = np.linalg.inv(part.information[np.ix_(ok, ok)])
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), sig[ok], rtol=1e-6)
    assert not ok.all() and np.all(part.information[~ok] == 0) and np.all(part.information[:, ~ok] == 0)
    whole = estimate_imu(master, slave, **kw)
    np.testing.assert_array_equal(np.r_[whole.bias_acc_mps2, whole.bias_gyro_radps], vals[:6])
