"""Large master-slave time offsets: the cross-correlation start (aligner.records.timing) lets the
IMU-to-IMU regression, whose offset model is a Taylor series, reach offsets of many
samples (the QDR DOTs are 8 to 12 samples apart)."""
from __future__ import annotations

import numpy as np
import pytest

import aligner
from aligner.records.timing import cross_correlation
from aligner.sim.simulator import simulate


def test_cross_correlation_recovers_a_known_shift():
    """A band-limited signal shifted by 47.3 ms (5.7 samples at 120 Hz): the parabola-
    refined peak is within 0.2 ms (the refinement error of a peak this smooth at this
    sampling, far below one 8.3 ms step)."""
    rng = np.random.default_rng(0)
    t = np.arange(0, 30, 1 / 120)
    freqs = rng.uniform(0.2, 2.0, (3, 6))
    phases = rng.uniform(0, 2 * np.pi, (3, 6))
    sig = lambda tt: np.stack([np.sin(2 * np.pi * freqs[i] * tt[:, None] + phases[i]).sum(1) for i in range(3)], 1)
    dt, peak = cross_correlation(t, sig(t - 0.0473), t, sig(t))
    assert abs(dt - 0.0473) < 2e-4 and peak > 0.99


@pytest.mark.slow
def test_imu_regression_recovers_a_large_time_offset():
    """Wing rock (S3), paper grade, slave 80 ms late (8 samples at 100 Hz): the offset
    comes back within 4 sigma of the regression's own Cramer-Rao sigma (a linearised start
    from zero stops near a few ms instead), and the biases stay within 4 sigma."""
    sim = simulate("S3", heading_deg=30, grade="paper", duration_s=30, rate_hz=100, seed=4, time_offset_s=0.08)
    res = aligner.estimate(sim.master, sim.slave, method="imu", grade="paper", estimate_time_offset=True)
    assert abs(res.extra["time_offset_start_s"] - 0.08) < 5e-3  # the start is within half a sample
    assert abs(res.time_offset_s - 0.08) < 4 * res.sigma_time_offset_s, (res.time_offset_s, res.sigma_time_offset_s)
    err = np.r_[res.bias_acc_mps2 - sim.truth.bias_acc_mps2, res.bias_gyro_radps - sim.truth.bias_gyro_radps]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    assert np.all(np.abs(err) < 4 * sig), err / sig
