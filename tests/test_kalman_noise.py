"""The Kalman filter's measurement noise measured from the record
(aligner.estimators.kalman.noise.measurement_noise_from_record and the functions around it): the
difference gains, the recovery of a known white master error under a random walk and a
smooth drift, the floor on an error-free master, the NIS band of a record-estimated noise."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman import noise as K
from aligner.estimators.kalman.method import kalman_align, nis_consistency


def test_difference_gains_are_the_closed_forms():
    # random walk: the n-th difference is the (n-1)-th difference of white increments,
    # variance C(2n-2, n-1) T N^2; integrated random walk, 3rd difference: 1/3 + 1/3 + 1/3
    # (the three unit intervals of -x, 2x - 3, 3 - x, worked in the docstring's terms)
    for n in range(1, 7):
        assert K.difference_gains(n, 0) == pytest.approx(math.comb(2 * n - 2, n - 1), rel=1e-12)
    assert K.difference_gains(3, 1) == pytest.approx(1.0, rel=1e-12)


def test_strided_differences_are_the_per_segment_differences_bit_for_bit():
    """Runs of equal segments differenced as one array, segments of other lengths between
    them, some too short for the order (left out): the per-segment np.diff's, concatenated
    in order, exactly; none long enough gives no rows."""
    rng = np.random.default_rng(4)
    z = np.cumsum(rng.normal(size=(2000, 3)), axis=0) * 1e-3
    edges = [0, 100, 200, 300, 337, 437, 537, 540, 640, 1100, 1200, 2000]
    segs = list(zip(edges[:-1], edges[1:]))
    for stride, order in ((10, 5), (1, 5), (7, 3)):
        ref = np.concatenate([np.diff(z[a:b:stride], n=order, axis=0) for a, b in segs
                              if len(z[a:b:stride]) > order])
        assert np.array_equal(K.strided_differences(z, segs, stride, order), ref)
    assert K.strided_differences(z, [(0, 30), (30, 45)], 10, 5).shape == (0, 3)


def _pass(rng, n_seg, seg, h, vrw, r_vel, drift=0.0):
    """A differential pass's outputs, synthetic: per feedback segment (seg epochs) the
    velocity error is a random walk of density vrw plus a quadratic drift plus a white
    'master' error of std r_vel; attitude and position carry only a tiny random walk."""
    n = n_seg * seg
    t = np.arange(n) * h
    dv = np.zeros((n, 3))
    for i in range(n_seg):
        a = i * seg
        tt = t[a:a + seg] - t[a]
        rw = np.cumsum(rng.standard_normal((seg, 3)) * vrw * math.sqrt(h), axis=0)
        dv[a:a + seg] = rw + drift * tt[:, None] ** 2
    dv += rng.standard_normal((n, 3)) * r_vel
    nav = SimpleNamespace(lat_rad=np.array([0.6]), h_m=np.array([100.0]))
    return SimpleNamespace(t_s=t, dv_mps=dv, eps_rad=np.cumsum(rng.standard_normal((n, 3)) * 1e-12, axis=0),
                           dp=np.zeros((n, 3)), segment_starts=list(range(0, n, seg)),
                           noise_density_acc_mps2_rts=np.full(3, vrw), noise_density_gyro_radps_rts=np.full(3, 1e-9),
                           master=SimpleNamespace(nav=nav))


def test_a_white_master_error_is_measured_under_the_slaves_noise_and_a_drift():
    """600 segments of 1 s at 100 Hz, measurements every 10 epochs: 6 fifth differences
    per segment and axis, 10,794 in all (the first segment left out). The fifth
    difference of white noise has lag correlations C(10, 5+k) / C(10, 5), so the mean of
    the squares scatters by sqrt(2 (1 + 2 * 0.955) / 10794) = 2.3 %: 10 % is 4 sigma. The
    slave's random walk (N^2 T 70 = 7 % of the master's 252 r here) is taken out and the
    drift (0.02 m/s^3... a quadratic) cancels."""
    rng = np.random.default_rng(3)
    vrw, r_vel = 1e-3, 1e-4
    fp = _pass(rng, 600, 100, 0.01, vrw, r_vel, drift=0.05)
    var = K.measurement_noise_from_record(fp, 10)
    assert math.sqrt(var["sigma_velocity_mps"]) == pytest.approx(r_vel, rel=0.05)   # sqrt halves the 10 %
    rec = K.RecordNoise(np.full(3, vrw), np.full(3, 1e-9), np.ones(3), np.ones(3), var, 0.1)
    sig = K.measurement_sigmas_from_record(rec, np.full(3, vrw), np.full(3, 1e-9))
    assert sig["sigma_velocity_mps"] == pytest.approx(math.sqrt(var["sigma_velocity_mps"]))
    # attitude: nothing but the slave's (tiny) noise: the floor, 1e-3 of ARW^2 T, or the minimum
    floor = math.sqrt(K.MEASUREMENT_NOISE_FLOOR * 1e-18 * 0.1)
    assert sig["sigma_attitude_rad"] == max(floor, K.MEASUREMENT_NOISE_MIN["sigma_attitude_rad"])
    # without the master error: the velocity is at its floor too (the estimate is ~0 +- 2 % of 70 N^2 T / 252)
    clean = K.measurement_noise_from_record(_pass(rng, 600, 100, 0.01, vrw, 0.0), 10)
    rec0 = K.RecordNoise(np.full(3, vrw), np.full(3, 1e-9), np.ones(3), np.ones(3), clean, 0.1)
    s0 = K.measurement_sigmas_from_record(rec0, np.full(3, vrw), np.full(3, 1e-9))["sigma_velocity_mps"]
    assert s0 <= math.sqrt(0.02 * 70 * vrw ** 2 * 0.1 / 252) + 1e-15 and s0 >= math.sqrt(1e-3 * vrw ** 2 * 0.1)
    # nothing to measure: the fallback
    rec_nan = K.RecordNoise(np.ones(3), np.ones(3), np.ones(3), np.ones(3), {}, 0.1)
    assert K.measurement_sigmas_from_record(rec_nan, np.ones(3), np.ones(3)) == K.MEASUREMENT_NOISE_FALLBACK


@pytest.mark.slow
def test_defaults_measure_the_noise_and_settings_override():
    """A clean simulated record (error-free master): the filter's R comes from the record
    (between its floor and the estimate's 4-sigma scatter about zero: nothing but the
    slave's noise is there), the consistency check is the innovations' block test (the noise
    estimated from the record: aligner.diagnostics.consistency.innovation_blocks_statistic)
    and not above its band, the biases are within 4
    sigma (6e-5 two-sided per axis), and a given sigma wins."""
    from aligner.sim.simulator import simulate

    sim = simulate("S2", grade="tactical", duration_s=20.0, seed=4)
    res = kalman_align(sim.master, sim.slave)
    s = res.settings
    vrw = np.asarray(res.settings["vrw_mps_rts"], dtype=float)
    # the master is error-free: the measured variance is the estimate's scatter about 0,
    # sd = (70 N^2 T / 252) sqrt(2 * 2.91 / n), n = 19 segments x 6 differences x 3 axes
    # = 342 (0.036 N^2 T); 4 sd bounds it, the floor (1e-3 N^2 T) from below
    n2t = float(np.mean(vrw ** 2)) * 0.1
    bound = math.sqrt(4 * (70 / 252) * math.sqrt(2 * 2.91 / 342) * n2t)
    assert math.sqrt(1e-3 * n2t) * (1 - 1e-9) <= s["sigma_velocity_mps"] <= bound
    c = res.consistency
    assert c["kind"] == "innovation_block_chi2_per_dof" and c["consistent"] and c["statistic"] <= c["band"][1]
    assert "measured from the record" in res.extra["measurement_noise_source"]
    z = np.r_[(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
              (res.bias_gyro_radps - sim.truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]
    assert np.all(np.abs(z) < 4), z
    given = kalman_align(sim.master, sim.slave, {"sigma_velocity_mps": 2e-5})
    assert given.settings["sigma_velocity_mps"] == 2e-5
    assert given.settings["sigma_attitude_rad"] == s["sigma_attitude_rad"]
    assert KalmanSettings().measurement_sigmas() == KalmanSettings.MEASUREMENT_NOISE_FALLBACK


def test_nis_band_is_f_with_the_record_noise_degrees_of_freedom():
    """The NIS per dof divides by a variance measured from the record with dof_noise
    degrees of freedom: F(dof, dof_noise) 2.5 / 97.5 % quantiles, wider than chi-square's;
    without dof_noise, chi-square's (a given noise)."""
    from scipy.stats import chi2, f

    nis = np.full(600, 6.0)                       # 600 updates of 6 measurements, NIS/dof = 1
    c = nis_consistency(nis, 6, "estimated", dof_noise=1794.0)
    assert c["band"] == pytest.approx([f.ppf(0.025, 3600, 1794), f.ppf(0.975, 3600, 1794)], rel=1e-12)
    g = nis_consistency(nis, 6, "given")
    assert g["band"] == pytest.approx([chi2.ppf(0.025, 3600) / 3600, chi2.ppf(0.975, 3600) / 3600], rel=1e-9)
    assert c["band"][1] > g["band"][1] and c["consistent"] and g["consistent"]
