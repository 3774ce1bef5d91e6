"""The Kalman filter on records as they come from a vehicle: jittered steps, bridged
samples, segments estimated in sequence (aligner.estimators.kalman.method.estimate_segment).

Records with jitter: tests/jitter_helpers.py picks instants from a simulation at 10x
the rate, each step 10 ms +-1 ms (the brief's +-10 %).

Tolerances and where they come from:
- C vs Python on a jittered record: 1e-9 relative on every estimate, the figure
  tests/test_c_kalman.py holds them to on uniform records (same arithmetic, rounding
  only; measured 6e-15 on the biases, consumer grade S4, instant samples); mu and the
  lever arm relative to their scale, the larger of their largest estimate and their prior
  sigma (see the test).
- Every sample bridged is the same filter as densities sqrt(F) times larger (Qd is
  linear in the densities): 1e-12 relative (float rounding of the scaled densities).
- Two halves in sequence against the whole record: both are (nearly) efficient
  estimates from the same data; for an efficient estimator and a less informed one the
  difference has variance sigma_halves^2 - sigma_whole^2 (Hausman), so the bound is 4
  sqrt(sigma_halves^2 - sigma_whole^2) per axis (measured: 2 of those at worst, the
  restart at the half is not exactly a loss of information, the INS starts afresh from
  the master there).
"""
from __future__ import annotations

import numpy as np
import pytest
from aligner.generated import kalman_state as S
from jitter_helpers import jittered_record

from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman.filter import bridged_psd, bridged_steps, feedback_epochs, measurement_epochs
from aligner.estimators.kalman.method import estimate_kalman, estimate_segment, kalman_align
from aligner.estimators.segments import combine
from aligner.sim.simulator import simulate

AGREE = 1e-9


def _sub(sim_master, slave, sl):
    nav = sim_master.nav
    return (MasterData(NavSolution(*(a[sl] for a in (nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad,
                                                     nav.h_m)))), slave.subset(sl))


def test_measurement_schedule_follows_time():
    """Uniform grid: every stride-th epoch, as before. Jittered: the first epoch at or
    after each multiple of the interval, one update per interval; feedback every
    feedback_stride / stride updates."""
    t = np.arange(101) * 0.01
    meas, iv = measurement_epochs(t, 10, 0.01)
    assert iv == 0.0 and np.array_equal(np.flatnonzero(meas), np.arange(10, 101, 10))
    rng = np.random.default_rng(4)
    tj = t + rng.uniform(-1e-3, 1e-3, len(t))
    tj[0] = 0.0
    meas, iv = measurement_epochs(tj, 10, 0.01)
    assert iv == pytest.approx(0.1)
    k = np.flatnonzero(meas)
    edges = 0.1 * np.arange(1, len(k) + 1)
    # each update epoch is at or after its edge, the epoch before it is not
    assert np.all(tj[k] >= edges - 1e-9) and np.all(tj[k - 1] < edges)
    assert len(k) == int(np.floor(tj[-1] / 0.1 + 1e-6))
    fb = feedback_epochs(meas, 10, 30)
    assert np.array_equal(fb, k[2::3][k[2::3] < len(t) - 1])


@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_c_agrees_with_python_on_a_jittered_record(samples):
    """The C filter (time schedule, each step's own dt, the lever-arm columns' body rate
    from the two cells weighted by their real widths, deferred for mean-prev samples) and
    the Python filter with the same INS, consumer grade S4 with the 21 states
    (everything observable)."""
    sim, master, slave = jittered_record("S4", heading_deg=30.0, grade="consumer", duration_s=8.0, seed=5,
                                         lever_arm_m=[1.0, -0.5, 0.3], misalignment_rad=[1e-3, -2e-3, 1.5e-3],
                                         imu_samples=samples, samples=samples)
    kw = {"grade": "consumer", "estimate_misalignment": True, "estimate_lever_arm": True}
    py = kalman_align(master, slave, {"ins": "streaming", **kw}).details
    c = kalman_align(master, slave, {"backend": "c", **kw}).details
    assert np.array_equal(py.t_s, c.t_s)
    # updates by time: each within one step (at most 11 ms) after its edge i 0.1 s, so
    # consecutive ones 0.1 s +- 11 ms apart (float rounding of the epochs: 1e-9)
    assert np.all(np.abs(np.diff(py.t_s[1:]) - 0.1) <= 0.011 + 1e-9)
    steps = np.diff(slave.t_s)
    assert np.all(py.t_s[1:] - 0.1 * np.arange(1, len(py.t_s)) < steps.max() + 1e-9)
    np.testing.assert_array_equal(py.feedback_at_s, c.feedback_at_s)
    for name in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        a, b = getattr(py, name)[1:], getattr(c, name)[1:]
        assert float(np.max(np.abs(a - b) / np.abs(a))) < AGREE, name
    # mu and the lever arm relative to their scale: the larger of their largest estimate
    # and their prior sigma, the unit the filter carries them in (the state it updates is
    # x / prior sigma): in the first second, with mu still at its prior (1e-2 rad), its
    # estimate swings through values of 1e-3 and the two filters' rounding differs there
    # by 3.5e-12 rad (1.2e-9 of the largest estimate, 3.5e-10 of the prior sigma; the
    # 15- and 21-state records of tests/test_c_kalman.py hold 1e-9 of the largest)
    for name, block in (("misalignment_rad", S.MU), ("lever_arm_m", S.LEVER)):
        a, b = getattr(py, name)[1:], getattr(c, name)[1:]
        prior = py.prior_sigma[np.isin(py.state_index, np.arange(block.start, block.stop))]
        scale = np.maximum(np.abs(a).max(axis=0), prior)
        assert float(np.max(np.abs(a - b) / scale)) < AGREE, name


@pytest.mark.slow
def test_jittered_record_estimate_is_consistent():
    """Paper grade S4 on jittered epochs: the biases within 4 sigma of the truth (the
    instants picked from the fine grid carry the grade's per-sample noise, which is what
    the filter assumes)."""
    sim, master, slave = jittered_record("S4", heading_deg=30.0, grade="paper", duration_s=20.0, seed=8)
    res = estimate_kalman(master, slave, grade="paper")
    err = np.r_[res.bias_acc_mps2 - sim.truth.bias_acc_mps2, res.bias_gyro_radps - sim.truth.bias_gyro_radps]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    assert np.all(np.abs(err) < 4 * sig), err / sig


def test_bridged_samples_inflate_the_process_noise():
    """bridged_steps: the steps a bridged sample enters, by sample meaning. Every sample
    flagged is the filter with white-noise densities sqrt(F) larger (F the bridged
    variance factor), exactly; a few flagged samples leave sigma between the two."""
    b = np.array([False, False, True, False, False])
    assert bridged_steps(b, "instant").tolist() == [False, True, True, False]
    assert bridged_steps(b, "mean-prev").tolist() == [False, True, False, False]
    assert bridged_steps(b, "mean-next").tolist() == [False, False, True, False]
    from aligner.records.gaps import BRIDGED_VARIANCE_FACTOR as f
    assert f > 1.0
    q = np.arange(1.0, 13.0)
    assert np.allclose(bridged_psd(q)[:6], f * q[:6]) and np.array_equal(bridged_psd(q)[6:], q[6:])

    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=4.0, seed=2)
    arw, vrw = 2e-3, 2e-2
    # the measurement noise given (not measured from the record, where it would follow the
    # densities' floor and differ between the two runs compared)
    kw = {"grade": "consumer", "arw_rad_rts": arw, "vrw_mps_rts": vrw, "passes": 1,
          "sigma_velocity_mps": 1e-5, "sigma_attitude_rad": 1e-9, "sigma_position_m": 1e-3}
    plain = kalman_align(sim.master, sim.slave, kw)
    flagged = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, bridged=np.ones(len(sim.slave), bool))
    all_b = kalman_align(sim.master, flagged, kw)
    scaled = kalman_align(sim.master, sim.slave, {**kw, "arw_rad_rts": arw * np.sqrt(f),
                                                  "vrw_mps_rts": vrw * np.sqrt(f)})
    np.testing.assert_allclose(all_b.sigma_bias_gyro_radps, scaled.sigma_bias_gyro_radps, rtol=1e-12)
    np.testing.assert_allclose(all_b.bias_acc_mps2, scaled.bias_acc_mps2, rtol=1e-12)
    some = np.zeros(len(sim.slave), bool)
    some[50::40] = True
    few = kalman_align(sim.master, sim.slave.__class__(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps,
                                                       bridged=some), kw)
    s0, s1, s2 = (r.sigma_bias_acc_mps2 for r in (plain, few, all_b))
    assert np.all(s0 < s1) and np.all(s1 < s2)


def _halves(sim, settings):
    n = len(sim.slave.t_s)
    h = n // 2
    whole = estimate_segment(sim.master, sim.slave, settings, None)
    m1, s1 = _sub(sim.master, sim.slave, slice(0, h + 1))
    m2, s2 = _sub(sim.master, sim.slave, slice(h, n))
    p1 = estimate_segment(m1, s1, settings, None)
    p2 = estimate_segment(m2, s2, settings, combine([p1]))
    return whole, p1, p2


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
@pytest.mark.parametrize("backend", ["python", "c"])
def test_two_halves_in_sequence_give_the_whole_record(backend):
    """S4 paper grade, 40 s: the first half, then the second with the first's Combined as
    its prior (Python: sequential, the prior carried; C: each half on its own, the
    information added) against the whole record (module docstring for the bound)."""
    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=40.0, seed=11)
    s = KalmanSettings.from_kwargs(grade="paper", backend=backend)
    whole, p1, p2 = _halves(sim, s)
    assert p2.sequential is (backend == "python")
    cw, ch = combine([whole]), combine([p1, p2])
    assert np.all(cw.observable) and np.all(ch.observable)
    # half the data: sigma sqrt(2) larger after the first half (to the prior's and the start's few %)
    np.testing.assert_allclose(combine([p1]).sigma / cw.sigma, np.sqrt(2), rtol=0.03)
    bound = 4 * np.sqrt(np.abs(ch.sigma ** 2 - cw.sigma ** 2))
    assert np.all(np.abs(ch.x - cw.x) <= bound), (ch.x - cw.x) / bound
    # the halves lose at most a few % of the information
    assert np.all(ch.sigma >= cw.sigma * (1 - 1e-6)) and np.all(ch.sigma <= 1.03 * cw.sigma)
    # information is the inverse of the posterior covariance (scaled pinv: finite, symmetric)
    assert np.all(np.isfinite(p2.information)) and np.allclose(p2.information, p2.information.T)


def test_a_carried_segment_series_starts_from_its_prior():
    """The second half of a 10-s record with the first's Combined as its prior (the Python
    filter carries it): its series' first row is that prior, the estimate and sigma the
    first half ended with (the carried covariance's diagonal: the same numbers to float
    rounding, the covariance scaled into the filter's units and back, 1e-12), not the
    settings' prior sigma, which drew a spike in the sigma series at every join of a
    long record's segments."""
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=10.0, seed=12)
    s = KalmanSettings.from_kwargs(grade="paper", backend="python")
    _, p1, p2 = _halves(sim, s)
    first, second = p1.result.series, p2.result.series
    for name in ("bias_acc_x_mps2", "bias_gyro_z_radps"):
        np.testing.assert_array_equal(second[name][0], first[name][-1])
        np.testing.assert_allclose(second["sigma_" + name][0], first["sigma_" + name][-1], rtol=1e-12)


@pytest.mark.slow
def test_one_segment_is_todays_result():
    """estimate_kalman goes through aligner.estimators.segments.estimate: one segment gives
    kalman_align's result, the same numbers."""
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=6.0, seed=3)
    a = estimate_kalman(sim.master, sim.slave, grade="paper")
    b = kalman_align(sim.master, sim.slave, KalmanSettings.from_kwargs(grade="paper"))
    np.testing.assert_array_equal(a.bias_gyro_radps, b.bias_gyro_radps)
    np.testing.assert_array_equal(a.sigma_bias_acc_mps2, b.sigma_bias_acc_mps2)
    part = estimate_segment(sim.master, sim.slave, KalmanSettings.from_kwargs(grade="paper"), None)
    np.testing.assert_array_equal(part.x, np.r_[b.bias_acc_mps2, b.bias_gyro_radps])
    # the information's inverse is the posterior covariance of the biases
    cov = np.linalg.inv(part.information)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), np.r_[b.sigma_bias_acc_mps2, b.sigma_bias_gyro_radps],
                               rtol=1e-9)


@pytest.mark.slow
def test_a_prior_with_undetermined_entries_falls_back_to_the_settings_prior():
    """A Combined with NaN where earlier segments knew nothing: those states start from
    the settings' prior, the others from the given one; the result is finite."""
    from aligner.estimators.segments import Combined

    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=6.0, seed=3)
    s = KalmanSettings.from_kwargs(grade="paper")
    x = np.r_[sim.truth.bias_acc_mps2, np.full(3, np.nan)]
    cov = np.full((6, 6), np.nan)
    cov[:3, :3] = np.diag(np.full(3, 1e-5 ** 2))
    prior = Combined(("bias_acc", "bias_gyro"), x, cov, np.r_[[True] * 3, [False] * 3], np.zeros((6, 6)))
    part = estimate_segment(sim.master, sim.slave, s, prior)
    alone = estimate_segment(sim.master, sim.slave, s, None)
    assert np.all(np.isfinite(part.x)) and np.all(np.isfinite(part.information))
    # the accelerometer prior (10 um/s^2 around the truth) tightens its sigma
    sig_p = np.sqrt(np.diag(np.linalg.inv(part.information)))
    sig_a = np.sqrt(np.diag(np.linalg.inv(alone.information)))
    assert np.all(sig_p[:3] < sig_a[:3])
    np.testing.assert_allclose(sig_p[3:], sig_a[3:], rtol=0.05)


def test_record_noise_is_measured_on_the_first_segment_only(monkeypatch):
    """With no grade, estimate_kalman measures the noise on the first segment and
    reuses it (a two-halves driver stands in for aligner.estimators.segments.estimate's cutting)."""
    import aligner.estimators.kalman.method as K
    import aligner.estimators.segments as SG

    calls = []
    real = K.noise_from_record

    def counting(master, slave, *args, **kwargs):
        calls.append(len(slave.t_s))
        return real(master, slave, *args, **kwargs)

    def two_halves(master, slave, settings, estimate_segment, *, method):
        n = len(slave.t_s)
        p1 = estimate_segment(*_sub(master, slave, slice(0, n // 2 + 1)), settings, None)
        p2 = estimate_segment(*_sub(master, slave, slice(n // 2, n)), settings, combine([p1]))
        return p2.result

    monkeypatch.setattr(K, "noise_from_record", counting)
    monkeypatch.setattr(SG, "estimate", two_halves)
    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=8.0, seed=12)
    res = estimate_kalman(sim.master, sim.slave)
    assert len(calls) == 1
    assert "first segment" in res.extra["noise_source"]
    err = np.r_[res.bias_acc_mps2 - sim.truth.bias_acc_mps2, res.bias_gyro_radps - sim.truth.bias_gyro_radps]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    assert np.all(np.abs(err) < 4 * sig), err / sig


@pytest.mark.parametrize("samples", ["mean-prev", "mean-next"])
def test_lever_arm_rate_at_the_epochs_uses_the_real_cells(samples):
    """The body rate at the epochs from interval means on steps 10 ms +-10 %: the
    two cells (widths a, b) weighted by their widths are second order, error w'' a b / 6
    (w = 3 sin 3t: 27 x 0.011^2 / 6 = 5.4e-4 rad/s at worst), the plain mean first order
    in the jitter, w' (b - a) / 4 (up to 9 x 2 ms / 4 = 4.5e-3)."""
    from aligner.estimators.kalman.filter import _at_epochs

    rng = np.random.default_rng(1)
    t = np.r_[0.0, np.cumsum(0.01 * (1 + rng.uniform(-0.1, 0.1, 199)))]
    big_w = lambda x: -np.cos(3 * x)        # noqa: E731  (the running integral of w = 3 sin 3t)
    h = np.diff(t)
    if samples == "mean-prev":
        edges = np.r_[t[0] - h[0], t]
    else:
        edges = np.r_[t, t[-1] + h[-1]]
    m = ((big_w(edges[1:]) - big_w(edges[:-1])) / np.diff(edges))[:, None]
    true = 3 * np.sin(3 * t)
    got = _at_epochs(m, samples, t)[1:-1, 0]
    plain = _at_epochs(m, samples)[1:-1, 0]
    assert np.max(np.abs(got - true[1:-1])) < 5.5e-4
    assert np.max(np.abs(plain - true[1:-1])) > 2e-3


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_a_consumer_segment_after_the_first_needs_one_pass():
    """Consumer grade: the first segment relinearises (two passes or more: its gyro prior times
    the first feedback interval is past LINEAR_LIMIT_RAD); the second starts with the
    IMU corrected by the first's estimate, runs one pass, and the two still give the
    whole record's estimate (bound as in the two-halves test above)."""
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=20.0, seed=11)
    s = KalmanSettings.from_kwargs(grade="consumer")
    whole, p1, p2 = _halves(sim, s)
    assert whole.result.extra["passes"] >= 2 and p1.result.extra["passes"] >= 2
    assert p2.result.extra["passes"] == 1
    cw, ch = combine([whole]), combine([p1, p2])
    bound = 4 * np.sqrt(np.abs(ch.sigma ** 2 - cw.sigma ** 2))
    assert np.all(np.abs(ch.x - cw.x) <= bound), (ch.x - cw.x) / bound
    assert p2.result.consistency["consistent"]
