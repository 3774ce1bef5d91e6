"""Windowed estimator on MEMS-sized biases: the causal bootstrap (aligner.estimators.windowed.method)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import aligner
from aligner.core import columns as C
from aligner.core.errors import EstimationError
from aligner.estimators.wander import method_sigmas
from aligner.estimators.windowed.method import BOOTSTRAP_FIRST_S, estimate_open_loop
from aligner.sim.simulator import simulate


@pytest.fixture(scope="module")
def consumer():
    return simulate("S1", heading_deg=45, grade="consumer", duration_s=60, rate_hz=100, seed=3)


@pytest.mark.slow
def test_consumer_grade_runs_and_is_within_its_sigma(consumer):
    """Open loop, the slave INS turns through pi (gyro biases ~10 deg/s): the default
    bootstraps, and every bias lands within 4 of its Cramer-Rao sigmas (a single run:
    4 sigma on 6 axes fails by chance with probability 4e-4)."""
    with pytest.raises(EstimationError, match="leave bootstrap_s at auto"):
        aligner.estimate(consumer.master, consumer.slave, method="windowed", grade="consumer", bootstrap_s=None)
    r = aligner.estimate(consumer.master, consumer.slave, method="windowed", grade="consumer")
    assert r.extra["bootstrap"]["first_s"] == BOOTSTRAP_FIRST_S
    err = np.r_[r.bias_acc_mps2 - consumer.truth.bias_acc_mps2, r.bias_gyro_radps - consumer.truth.bias_gyro_radps]
    sig = np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps]
    assert np.all(np.abs(err) < 4 * sig), err / sig


@pytest.mark.slow
def test_series_is_causal(consumer):
    """The series rows up to the first span are those of an open-loop solve on that span
    alone: no later data reaches them (bit for bit: the same computation)."""
    r = aligner.estimate(consumer.master, consumer.slave, method="windowed", grade="consumer")
    t = consumer.slave.t_s
    n = int(np.searchsorted(t, t[0] + BOOTSTRAP_FIRST_S, side="right"))
    sub = dataclasses.replace(consumer.slave, t_s=t[:n], f_b_mps2=consumer.slave.f_b_mps2[:n],
                              w_ib_b_radps=consumer.slave.w_ib_b_radps[:n])
    first = estimate_open_loop(consumer.master, sub, grade="consumer")
    k = len(first.series[C.TIME])
    for name in C.SERIES_BIAS:
        assert np.array_equal(r.series[name][:k], first.series[name])
    assert np.all(np.diff(r.series[C.TIME]) > 0)


@pytest.mark.slow
def test_bootstrap_changes_nothing_where_open_loop_works():
    """Paper grade: the corrections subtract exactly from the samples and the model has no
    small-angle truncation, so bootstrapped and open-loop estimates agree to a small
    fraction of sigma (Gauss-Newton stops at 1e-3 sigma steps: 0.01 sigma)."""
    sim = simulate("S3", heading_deg=0, grade="paper", duration_s=20, rate_hz=100, seed=5)
    a = aligner.estimate(sim.master, sim.slave, method="windowed", grade="paper", bootstrap_s=None)
    b = aligner.estimate(sim.master, sim.slave, method="windowed", grade="paper", bootstrap_s=2.0)
    sig = np.r_[a.sigma_bias_acc_mps2, a.sigma_bias_gyro_radps]
    d = np.r_[a.bias_acc_mps2 - b.bias_acc_mps2, a.bias_gyro_radps - b.bias_gyro_radps]
    assert np.all(np.abs(d) < 0.01 * sig), d / sig
    assert np.allclose(a.sigma_bias_gyro_radps, b.sigma_bias_gyro_radps, rtol=1e-3)


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_bootstrap_keeps_the_bridged_flags(consumer):
    """The bootstrap's passes take the slave's first samples with their bridged flags
    (ImuData.subset): a record with flagged samples bootstraps, and its bound is the
    unflagged one's times sqrt(T / (T - (1 - 1/f) sum of the flagged steps)) (the
    flagged steps weigh 1/f; the biases' bound is N / sqrt(sum dt_k / v_k): to 1e-3, the
    eps-dependence of the bound -- consumer grade, the slave INS turns far)."""
    from aligner.records.gaps import BRIDGED_VARIANCE_FACTOR

    flags = np.zeros(len(consumer.slave.t_s), bool)
    flags[100:6000:20] = True
    flagged = dataclasses.replace(consumer.slave, bridged=flags)
    a = aligner.estimate(consumer.master, consumer.slave, method="windowed", grade="consumer")
    b = aligner.estimate(consumer.master, flagged, method="windowed", grade="consumer")
    assert b.extra["bootstrap"]["first_s"] == BOOTSTRAP_FIRST_S
    dt = np.diff(consumer.slave.t_s)
    f = BRIDGED_VARIANCE_FACTOR
    v = 0.5 * (np.where(flags[:-1], f, 1.0) + np.where(flags[1:], f, 1.0))   # instant samples: both ends
    ratio = np.sqrt(dt.sum() / np.sum(dt / v))
    assert ratio - 1 > 5e-3
    # the method's own sigmas (the information; the end value's adds the walk each record cannot exclude)
    np.testing.assert_allclose(method_sigmas(b)[1] / method_sigmas(a)[1], ratio, rtol=1e-3)


@pytest.fixture(scope="module")
def consumer_matrices():
    """S4 (heading weave) with the consumer grade's axis matrices (1.5 % scale factors, 10
    mrad axis misalignments, one sigma) drawn by the simulator: open loop its slave INS
    turns through pi, and on the bootstrap's first spans the matrices' terms are collinear
    with the biases (the rate barely varies in 2 s)."""
    return simulate("S4", heading_deg=60, grade="consumer", duration_s=60, rate_hz=100, seed=0,
                    draw_axis_matrices=True)


def test_bootstrap_correction_fills_the_biases_a_short_span_leaves_unobservable(consumer_matrices):
    """The first span's full-model fit leaves every bias unobservable; the correction then
    comes from the biases alone: finite, and off the true bias by no more than what the
    axis matrices add to the sensor error on that span (max |M w|, max |M f|) plus 4 sigma
    of a constant over the span (N / sqrt(T), N the grade's density)."""
    from aligner.core.grades import GRADES
    from aligner.core.settings import WindowedSettings
    from aligner.estimators.windowed.method import bootstrap_correction

    sim = consumer_matrices
    t = sim.slave.t_s
    n = int(np.searchsorted(t, t[0] + BOOTSTRAP_FIRST_S, side="right"))
    sub = sim.slave.subset(slice(0, n))
    kw = dict(estimate_scale_factor=True, estimate_axis_misalignment=True, grade="consumer")
    res = estimate_open_loop(sim.master, sub, **kw)
    assert np.isnan(res.bias_gyro_radps).all() and np.isnan(res.bias_acc_mps2).all()
    acc, gyro, axes = bootstrap_correction(sim.master, sub, WindowedSettings.from_kwargs(**kw), res)
    assert axes == [f"b_{s}_{a}" for s in "ag" for a in "xyz"]
    n_acc, n_gyro = GRADES["consumer"].densities(100)
    span = t[n - 1] - t[0]
    m_g = np.asarray(sim.truth.params["axis_matrix_gyro"])
    m_a = np.asarray(sim.truth.params["axis_matrix_acc"])
    tol_g = np.abs(sim.master.imu.w_ib_b_radps[:n] @ m_g.T).max(axis=0) + 4 * n_gyro / np.sqrt(span)
    tol_a = np.abs(sim.master.imu.f_b_mps2[:n] @ m_a.T).max(axis=0) + 4 * n_acc / np.sqrt(span)
    assert np.all(np.abs(gyro - sim.truth.bias_gyro_radps) < tol_g)
    assert np.all(np.abs(acc - sim.truth.bias_acc_mps2) < tol_a)


def test_bootstrap_correction_keeps_an_observable_estimate(consumer):
    """Where the pass's biases are observable, the correction is that estimate, untouched."""
    from aligner.core.settings import WindowedSettings
    from aligner.estimators.windowed.method import bootstrap_correction

    t = consumer.slave.t_s
    n = int(np.searchsorted(t, t[0] + BOOTSTRAP_FIRST_S, side="right"))
    sub = consumer.slave.subset(slice(0, n))
    res = estimate_open_loop(consumer.master, sub, grade="consumer")
    acc, gyro, axes = bootstrap_correction(consumer.master, sub,
                                           WindowedSettings.from_kwargs(grade="consumer"), res)
    assert axes == []
    assert np.array_equal(acc, res.bias_acc_mps2) and np.array_equal(gyro, res.bias_gyro_radps)


@pytest.mark.slow
def test_consumer_axis_matrices_bootstrap_and_land_within_their_sigma(consumer_matrices):
    """Biases and both axis matrices estimated on the consumer record: the bootstrap
    converges (before, its passes took no correction for the unobservable biases and the
    slave INS passed the log map's limit), and every bias and observable entry of M is
    within 4 of its sigmas (a single run: 4 sigma on 18 unknowns fails by chance with
    probability 1e-3). Flagged observable: the biases and all of M_g, and at least M_a's
    zz, xz, yz (what aligner.evaluation.observability.axis_matrix_bounds finds for S4)."""
    from aligner.estimators.segments import matrix_to_sym

    sim = consumer_matrices
    r = aligner.estimate(sim.master, sim.slave, method="windowed", estimate_scale_factor=True,
                         estimate_axis_misalignment=True)
    # the first span's full model leaves the gyro biases unobservable: their correction
    # for the next pass came from the biases alone
    first = r.extra["bootstrap"]["passes"][0]
    assert {"b_g_x", "b_g_y", "b_g_z"} <= set(first["next_correction_from_biases_only"])
    p = sim.truth.params
    truth = np.r_[sim.bias_acc_series_mps2.mean(axis=0), sim.bias_gyro_series_radps.mean(axis=0),
                  matrix_to_sym(np.asarray(p["axis_matrix_acc"])), matrix_to_sym(np.asarray(p["axis_matrix_gyro"]))]
    est = np.r_[r.bias_acc_mps2, r.bias_gyro_radps, matrix_to_sym(r.axis_matrix_acc),
                matrix_to_sym(r.axis_matrix_gyro)]
    sig = np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps, matrix_to_sym(r.sigma_axis_matrix_acc),
                matrix_to_sym(r.sigma_axis_matrix_gyro)]
    ok = np.isfinite(est)
    assert ok[:6].all() and ok[18:].all() and ok.sum() >= 15, ok
    z = (est - truth)[ok] / sig[ok]
    assert np.all(np.abs(z) < 4), z
