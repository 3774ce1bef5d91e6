"""aligner.online: the estimators fed one sample at a time.

Tolerances: the online estimators run the very runtime the batch method with the same
backend runs (the C runtimes, through the same settings and the same constants), so the
estimates are expected bit for bit; the bound is the C runtime's agreement figure, 1e-9
relative. The differential method's sigma is recomputed online by a running recursion
where the batch method uses a chunked closed form (differential.linear_recursion) and
cumulative sums: they round differently, measured 1e-15; the bound is 1e-9 too.
Python backend against C: the Python methods with the streaming INS agree with the C
runtimes to 1e-9 (tests/test_c_kalman.py, tests/test_c_runtime.py).
Online against batch with the same runtime (SAME): the only difference left is the IMU
step, 1 / rate_hz online against the record's median step (a few ulps apart), and the
differential sigma's running sums against numpy's sums: measured at most 1.4e-14
(benchmarks/accuracy_online_vs_batch.py, docs/online.md: online c against batch c, online python
against batch python); SAME = 1e-11 leaves room for other summation orders of numpy,
and is seven decades below the 1e-4 a different measurement noise made.
"""
from __future__ import annotations

import numpy as np
import pytest

import aligner
from aligner import online
from aligner.core.errors import InputError
from aligner.core.settings import KalmanSettings
from aligner.estimators.wander import method_sigmas
from aligner.io.csv_files import load_imu, load_master
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.online import sigma as online_sigma
from aligner.sim.simulator import simulate

AGREE = 1e-9
SAME = 1e-11
#: the batch filter measures its measurement noise from the whole record when it is not
#: given; the online one cannot (it is causal) and takes the fallback: the comparisons
#: give both the same
ONLINE_R = dict(KalmanSettings.MEASUREMENT_NOISE_FALLBACK)


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """A consumer-grade S4 record written to CSV and read back, as a live source would."""
    d = tmp_path_factory.mktemp("online")
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=12.0, seed=7, lever_arm_m=[0.8, -0.3, 0.2])
    write_master_csv(d / "master.csv", sim.master)
    write_imu_csv(d / "slave.csv", sim.slave)
    return load_master(d / "master.csv"), load_imu(d / "slave.csv")


def _feed(est, master, slave, master_lag=3):
    """Push every sample, the master's solutions `master_lag` samples late (they arrive after
    the slave's: buffered); returns the estimates seen after each push (deduplicated by epoch)."""
    nav, seen = master.nav, {}
    n = len(slave.t_s)
    for k in range(n + master_lag):
        if k < n:
            est.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])
        j = k - master_lag
        if 0 <= j < n:
            est.push_master(nav.t_s[j], nav.rpy_rad[j], nav.v_ned_mps[j], nav.lat_rad[j], nav.lon_rad[j], nav.h_m[j])
        e = est.estimate()
        if e is not None:
            seen[e.epoch] = e
    e = est.finish()
    seen[e.epoch] = e
    return seen


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b))))


def test_online_kalman_gives_the_batch_estimates(record):
    master, slave = record
    settings = {"grade": "consumer", "estimate_lever_arm": True, "passes": 1, **ONLINE_R}
    est = online.Kalman(settings, rate_hz=1.0 / float(np.median(np.diff(slave.t_s))), backend="c")
    seen = _feed(est, master, slave)
    batch = aligner.estimate(master, slave, method="kalman", backend="c", **settings)
    d = batch.details
    # every update the batch filter made, online, the same numbers
    epochs = sorted(seen)
    assert len(epochs) == len(d.t_s)
    got_t = np.array([seen[k].t_s for k in epochs])
    np.testing.assert_array_equal(got_t, d.t_s)
    got = np.array([np.r_[seen[k].bias_acc_mps2, seen[k].bias_gyro_radps] for k in epochs[1:]])
    want = np.hstack([d.bias_acc_mps2, d.bias_gyro_radps])[1:]
    assert _rel(got, want) < AGREE
    final = seen[epochs[-1]]
    assert _rel(final.sigma_bias_gyro_radps, method_sigmas(batch)[1]) < AGREE     # as below
    assert _rel(final.lever_arm_m, d.lever_arm_m[-1]) < AGREE
    assert final.backend == "c"


@pytest.mark.slow
@pytest.mark.parametrize("imu_samples", ["mean-prev", "mean-next"])
def test_online_kalman_sample_meanings(record, imu_samples):
    """Interval-mean samples with the lever arm: with mean-prev the update of epoch k
    waits for sample k+1 (its H takes the body rate at t_k); the same updates as the batch
    filter, and the Python backend's estimate in the middle of the record is the C one."""
    master, slave = record
    slave = type(slave)(slave.t_s, slave.f_b_mps2, slave.w_ib_b_radps, imu_samples)
    settings = {"grade": "consumer", "estimate_lever_arm": True, "passes": 1, **ONLINE_R}
    est = online.Kalman(settings, rate_hz=100.0, imu_samples=imu_samples, backend="c")
    seen = _feed(est, master, slave, master_lag=0)
    d = aligner.estimate(master, slave, method="kalman", backend="c", **settings).details
    epochs = sorted(seen)
    np.testing.assert_array_equal([seen[k].t_s for k in epochs], d.t_s)
    got = np.array([np.r_[seen[k].bias_acc_mps2, seen[k].bias_gyro_radps] for k in epochs[1:]])
    assert _rel(got, np.hstack([d.bias_acc_mps2, d.bias_gyro_radps])[1:]) < AGREE
    nav = master.nav
    results = []
    for backend in ("c", "python"):
        e = online.Kalman(settings, rate_hz=100.0, imu_samples=imu_samples, backend=backend)
        for k in range(311):                  # ends on an update epoch (310; no feedback): mean-prev defers it
            e.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k])
            e.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])
        results.append(e.estimate())
    c, p = results
    assert c.epoch == p.epoch == (300 if imu_samples == "mean-prev" else 310)
    assert _rel(p.bias_gyro_radps, c.bias_gyro_radps) < AGREE and _rel(p.lever_arm_m, c.lever_arm_m) < AGREE


@pytest.mark.slow
def test_online_differential_gives_the_batch_estimates(record):
    master, slave = record
    settings = {"feedback_interval_s": 1.0}
    est = online.Differential(settings, rate_hz=100.0, backend="c")
    seen = _feed(est, master, slave)
    batch = aligner.estimate(master, slave, method="differential", backend="c", **settings)
    o = batch.details
    # estimate() is the latest epoch: one per sample, but the third sample of each feedback
    # segment completes two epochs (the segment's first, one-sided, and the next)
    epochs = sorted(seen)
    assert len(epochs) > 0.98 * len(slave.t_s) and epochs[-1] == len(slave.t_s) - 1
    got = np.array([np.r_[seen[k].bias_acc_mps2, seen[k].bias_gyro_radps] for k in epochs])
    assert _rel(got, np.hstack([o["acc_mps2"], o["gyro_radps"]])[epochs]) < AGREE
    np.testing.assert_array_equal([seen[k].t_s for k in epochs], o["t_s"][epochs])
    final = seen[len(slave.t_s) - 1]
    assert _rel(final.bias_acc_mps2, batch.bias_acc_mps2) < AGREE
    # the batch widens the end value's sigma by the walk the whole record shows; the online
    # estimate's sigma is the method's own (docs/online.md)
    s_acc, s_gyro = method_sigmas(batch)
    assert _rel(final.sigma_bias_acc_mps2, s_acc) < AGREE
    assert _rel(final.sigma_bias_gyro_radps, s_gyro) < AGREE


@pytest.mark.slow
def test_python_backend_gives_the_c_backend_estimates(record):
    """The fallback without a compiler: the Python methods (streaming INS) over the record
    so far; at the end the same numbers as the C backend to 1e-9. (It recomputes at each
    estimate(): only the end is asked for here.)"""
    master, slave = record
    n = 600                                  # 6 s: the Python filter takes ~0.2 s per second of record
    nav = master.nav
    for cls, settings in ((online.Kalman, {"grade": "consumer", "passes": 1, **ONLINE_R}),
                          (online.Differential, {"feedback_interval_s": 1.0})):
        results = []
        for backend in ("c", "python"):
            est = cls(settings, rate_hz=100.0, backend=backend)
            for k in range(n):
                est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k],
                                nav.h_m[k])
                est.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])
            results.append((est.estimate(), est.finish()))
        (c_mid, c_end), (p_mid, p_end) = results
        for c, p in ((c_mid, p_mid), (c_end, p_end)):
            assert c.epoch == p.epoch and c.t_s == p.t_s, (cls, c.epoch, p.epoch)
            assert _rel(p.bias_acc_mps2, c.bias_acc_mps2) < AGREE and _rel(p.bias_gyro_radps, c.bias_gyro_radps) < AGREE
            assert _rel(p.sigma_bias_gyro_radps, c.sigma_bias_gyro_radps) < AGREE
        assert p_end.backend == "python"


def test_out_of_order_and_unmatched_samples_are_refused(record):
    master, slave = record
    nav = master.nav
    est = online.Kalman({"grade": "consumer", "passes": 1, **ONLINE_R}, rate_hz=100.0)

    def push(k):
        est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k])
        est.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])

    for k in range(30):
        push(k)
    with pytest.raises(ValueError, match="out of order"):
        est.push_slave(slave.t_s[10], slave.f_b_mps2[10], slave.w_ib_b_radps[10])
    with pytest.raises(ValueError, match="out of order"):
        est.push_master(nav.t_s[29], nav.rpy_rad[29], nav.v_ned_mps[29], nav.lat_rad[29], nav.lon_rad[29], nav.h_m[29])
    # a master solution between two slave epochs matches nothing
    t_half = 0.5 * (slave.t_s[30] + slave.t_s[31])
    est.push_master(t_half, nav.rpy_rad[30], nav.v_ned_mps[30], nav.lat_rad[30], nav.lon_rad[30], nav.h_m[30])
    with pytest.raises(ValueError, match="no slave sample at its time"):
        est.push_slave(slave.t_s[31], slave.f_b_mps2[31], slave.w_ib_b_radps[31])
    with pytest.raises(ValueError, match="3 components"):
        est.push_slave(slave.t_s[40], [0.0, 1.0], slave.w_ib_b_radps[40])


@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_bad_sample_is_refused_and_changes_nothing(record, backend):
    """A NaN slave sample: ValueError naming it; the pair of that epoch is dropped and the
    estimator goes on exactly as if that epoch had never been pushed."""
    master, slave = record
    nav = master.nav
    skipped = online.Kalman({"grade": "consumer", "passes": 1, **ONLINE_R}, rate_hz=100.0, backend=backend)
    hit = online.Kalman({"grade": "consumer", "passes": 1, **ONLINE_R}, rate_hz=100.0, backend=backend)
    for k in range(311):
        for est in (skipped, hit):
            if k == 150 and est is skipped:
                continue
            est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k])
            f = np.array(slave.f_b_mps2[k])
            if k == 150:
                f[0] = np.nan
                with pytest.raises(InputError, match=r"slave stream: field 'f_b_mps2\[0\]', t = .* s: value nan is "
                                   "not finite"):
                    est.push_slave(slave.t_s[k], f, slave.w_ib_b_radps[k])
                continue
            est.push_slave(slave.t_s[k], f, slave.w_ib_b_radps[k])
    a, b = skipped.estimate(), hit.estimate()
    assert a.epoch == b.epoch and a.t_s == b.t_s
    np.testing.assert_array_equal(a.bias_gyro_radps, b.bias_gyro_radps)
    np.testing.assert_array_equal(a.sigma_bias_acc_mps2, b.sigma_bias_acc_mps2)
    hit.reset()
    assert hit.estimate() is None            # reset forgets everything


def test_settings_the_online_filters_cannot_honour():
    with pytest.raises(ValueError, match="one pass"):
        online.Kalman({"passes": 2}, rate_hz=100.0)
    with pytest.raises(ValueError, match="streaming"):
        online.Kalman({"ins": "batch"}, rate_hz=100.0)
    with pytest.raises(ValueError, match="streaming"):
        online.Differential({"ins": "batch"}, rate_hz=100.0)
    with pytest.raises(ValueError, match="central differences"):
        online.Differential({"solve": "rootfinder"}, rate_hz=100.0)
    with pytest.raises(ValueError, match="rate_hz"):
        online.Differential(None, rate_hz=0.0)
    with pytest.raises(ValueError, match="3 IMU steps"):
        online.Differential({"feedback_interval_s": 0.02}, rate_hz=100.0)


def test_online_sigma_tracker_makes_the_batch_correlation_correction():
    """The running sums of the online sigma give the batch density (noise_density times
    allan_correction) on correlated estimates riding on a large bias: an MA(1) process
    (lag-1 correlation 0.5, the correction ~3.9 % in variance) on 0.3 m/s^2, at the record
    lengths the online user sees. The batch is a closed form over the array, the tracker
    sums row by row from the first estimate: they round differently, 1e-12 relative is
    a few hundred ulps of the products' cancellation (offset / noise ~ 1e2 squared)."""
    from aligner.diagnostics.consistency import allan_correction
    from aligner.estimators.differential import NOISE_CLUSTER_S, DifferentialSettings, noise_density

    h = 0.01
    rng = np.random.default_rng(5)
    e = rng.standard_normal((3001, 6)) * 1e-3
    raw = 0.3 + e[1:] + e[:-1]
    t = h * np.arange(len(raw))
    for n_rows in (200, 1500, 3000):
        batch_dens = noise_density(t[:n_rows], raw[:n_rows]) * np.sqrt(
            allan_correction(t[:n_rows], raw[:n_rows], NOISE_CLUSTER_S))
        tracker = online_sigma.SigmaTracker(DifferentialSettings(), h)
        for k in range(n_rows):
            tracker.add(t[k], raw[k], raw[k], 0.0)
        window = 10.0
        got = tracker.sigma(raw[n_rows - 1], window)
        np.testing.assert_allclose(got, batch_dens / np.sqrt(window), rtol=1e-12)
    # and the correction is there: ~2 % in sigma expected; one axis's factor from 30 s has
    # a spread of ~1 % (and is clipped at 1), the mean of six ~0.5 %
    corr = np.sqrt(allan_correction(t, raw, NOISE_CLUSTER_S))
    assert 1.005 < corr.mean() < 1.04


# ------------------------------------------------------------------ one answer: online = batch

@pytest.fixture(scope="module")
def paper_record(tmp_path_factory):
    """A short paper-grade S4 record through CSV (6 s: the batch's noise pass and the
    Python filter stay cheap)."""
    d = tmp_path_factory.mktemp("online_paper")
    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=6.0, seed=7)
    write_master_csv(d / "master.csv", sim.master)
    write_imu_csv(d / "slave.csv", sim.slave)
    return load_master(d / "master.csv"), load_imu(d / "slave.csv")


def _final(est, master, slave):
    nav = master.nav
    for k in range(len(slave.t_s)):
        est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k])
        est.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])
    return est.finish()


@pytest.mark.parametrize("backend", ["c", "python"])
def test_online_kalman_with_default_settings_is_the_batch_filter(paper_record, backend):
    """Default settings (a grade, passes and the rest left to their defaults): the online
    filter, given the master's errors the batch filter measured from the record when
    they are left None (result.settings), ends where that batch filter ends, biases and
    sigmas. The online filter needs them (it cannot measure them before its first sample)."""
    master, slave = paper_record
    batch = aligner.estimate(master, slave, method="kalman", backend="c", grade="paper")
    assert batch.details.passes == 1          # passes=None picks one pass here: the online filter's
    measured = {k: batch.settings[k] for k in ("sigma_velocity_mps", "sigma_attitude_rad", "sigma_position_m")}
    with pytest.raises(ValueError, match="sigma_velocity_mps, sigma_attitude_rad, sigma_position_m"):
        online.Kalman({"grade": "paper"}, rate_hz=100.0, backend=backend)
    e = _final(online.Kalman({"grade": "paper", **measured}, rate_hz=100.0, backend=backend), master, slave)
    d = batch.details
    tol = SAME if backend == "c" else AGREE
    assert e.t_s == d.t_s[-1]
    assert _rel(np.r_[e.bias_acc_mps2, e.bias_gyro_radps], np.r_[d.bias_acc_mps2[-1], d.bias_gyro_radps[-1]]) < tol
    assert _rel(np.r_[e.sigma_bias_acc_mps2, e.sigma_bias_gyro_radps],
                np.r_[d.sigma_bias_acc_mps2[-1], d.sigma_bias_gyro_radps[-1]]) < tol


@pytest.mark.parametrize("backend", ["c", "python"])
def test_online_differential_with_default_settings_is_the_batch_method(paper_record, backend):
    """No settings at all: the online differential method ends at the batch method's
    biases and sigmas (backend c: the streaming INS, what the online method runs)."""
    master, slave = paper_record
    batch = aligner.estimate(master, slave, method="differential", backend="c")
    e = _final(online.Differential(None, rate_hz=100.0, backend=backend), master, slave)
    tol = SAME if backend == "c" else AGREE
    assert _rel(np.r_[e.bias_acc_mps2, e.bias_gyro_radps], np.r_[batch.bias_acc_mps2, batch.bias_gyro_radps]) < tol
    assert _rel(np.r_[e.sigma_bias_acc_mps2, e.sigma_bias_gyro_radps], np.r_[method_sigmas(batch)]) < tol


def test_passes_none_is_refused_where_the_batch_makes_two():
    """passes=None: where the batch filter's automatic choice is two passes (a consumer
    gyro bias prior over the first feedback interval, feedforward, the misalignment), the
    one-pass online filter refuses, naming passes; where it is one, it runs."""
    for settings in ({"grade": "consumer"}, {"grade": "paper", "mode": "feedforward"},
                     {"grade": "paper", "estimate_misalignment": True}):
        with pytest.raises(ValueError, match="passes=1"):
            online.Kalman({**settings, **ONLINE_R}, rate_hz=100.0)
        online.Kalman({**settings, **ONLINE_R, "passes": 1}, rate_hz=100.0)
    online.Kalman({"grade": "paper", **ONLINE_R}, rate_hz=100.0)


def test_the_batch_makes_two_passes_where_the_online_filter_refuses(record):
    """The other half of the shared rule (aligner.estimators.kalman.filter.automatic_passes): the batch
    filter relinearises (two passes or more, until they settle) for the consumer settings the
    online filter refuses."""
    master, slave = record
    res = aligner.estimate(master, slave, method="kalman", backend="c", grade="consumer", **ONLINE_R)
    assert res.details.passes >= 2 and res.details.passes_converged is not None
