"""The Kalman filter's covariance propagated once per measurement interval (KalmanSettings.propagation "update"): the compiled interval model against numpy's, the refusal with the flexure, and intervals of one step as the per-step filter (the Python filter against the C one with the option: tests/test_c_kalman.py).

Tolerances:
- Compiled against numpy: series entries to 1e-13 of each array's largest entry, as
  tests/test_kalman_steps.py (sums of a few products of one magnitude in another order);
  the whole filter within ten times the numpy filter's own movement under a one-ulp
  change of every slave sample, plus 1e-12 (that file's yardstick, same reasons).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from compiled_helpers import built_library

from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman import steps as K
from aligner.estimators.kalman.filter import filter_constants
from aligner.estimators.kalman.method import kalman_align
from aligner.estimators.kalman.model import (
    discrete_model,
    flexure_model,
    interval_ends,
    interval_inputs,
    model_inputs,
    series_discretise,
    state_index,
)
from aligner.sim.simulator import simulate

UPDATE = {"propagation": "update"}


def test_the_flexure_is_refused():
    with pytest.raises(ValueError, match="propagation='update' does not apply with the flexure"):
        KalmanSettings.of({"propagation": "update", "flexure": "gauss-markov"})
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=2.0, seed=1)
    with pytest.raises(ValueError, match="propagation"):
        kalman_align(sim.master, sim.slave, {"grade": "paper", "propagation": "update", "flexure": "gauss-markov"})
    with pytest.raises(ValueError, match="one of step, update|propagation"):
        KalmanSettings.of({"propagation": "interval"})


def test_intervals_of_one_step_are_the_per_step_filter_bit_for_bit():
    """With an update at every epoch each interval is one step: its inputs are the step's
    own (no sums, no third-order term) and the filter is the per-step one to the bit."""
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=3.0, seed=2)
    nav, sl = sim.master.nav, sim.slave
    k = len(nav.t_s) - 1
    ends = interval_ends(np.ones(k, dtype=bool))
    for a, b in zip(interval_inputs(nav, sl.f_b_mps2, sl.w_ib_b_radps, sl.samples, ends),
                    model_inputs(nav, sl.f_b_mps2, sl.w_ib_b_radps, sl.samples)):
        np.testing.assert_array_equal(a, b)
    kw = {"grade": "paper", "measurement_rate_hz": 100.0}
    step = kalman_align(sim.master, sim.slave, kw).details
    upd = kalman_align(sim.master, sim.slave, {**kw, **UPDATE}).details
    for name in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps", "P_final"):
        np.testing.assert_array_equal(getattr(step, name), getattr(upd, name))


def test_interval_ends_and_the_last_interval():
    assert interval_ends(np.array([0, 0, 1, 0, 1, 0, 0], bool)).tolist() == [3, 5, 7]
    assert interval_ends(np.array([0, 1], bool)).tolist() == [2]
    assert interval_ends(np.zeros(3, bool)).tolist() == [3]
    assert interval_ends(np.zeros(0, bool)).tolist() == []


@pytest.mark.parametrize("n, w", [(15, 15), (21, 15)])
def test_the_compiled_third_order_term_agrees_with_numpy(n, w):
    """series_discretise's third-order Qd term (on every other step) compiled and in numpy,
    to 1e-13 of each array's largest entry (tests/test_kalman_steps.py's series bound: the
    term is one more sum of n products of one magnitude); without the flags the series'
    Qd unchanged, and the term is there (Qd moves by more than the bound)."""
    lib = built_library(K)
    rng = np.random.default_rng(n + 100 * w)
    f = rng.normal(size=(50, n, n)) * (rng.random((50, n, n)) < 0.5)
    g = rng.normal(size=(50, n, w)) * (rng.random((50, n, w)) < 0.3)
    q = rng.uniform(0.0, 2.0, size=w)
    dt = rng.uniform(0.05, 0.2, size=50)
    third = np.arange(50) % 2 == 0
    got, want = K.compiled_series(lib, f, g, q, dt, third), series_discretise(f, g, q, dt, third)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * float(np.max(np.abs(b))))
    plain = series_discretise(f, g, q, dt)
    np.testing.assert_array_equal(plain[1][~third], want[1][~third])
    assert np.max(np.abs(plain[1][third] - want[1][third])) > 1e-6 * np.max(np.abs(want[1]))


@pytest.mark.parametrize("options", [{}, {"estimate_misalignment": True, "estimate_lever_arm": True}])
def test_the_compiled_interval_model_agrees_with_numpy(options):
    """discrete_model per interval (10 steps each) compiled (the generated C F, G) and in
    numpy, 1e-13 of each array's largest entry (as tests/test_kalman_steps.py's per-step
    model); and the one-call model_steps against the two-call path to the bit."""
    lib = built_library(K)
    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=2.0, seed=23)
    s = KalmanSettings.of({"grade": "paper", **options})
    nav, sl = sim.master.nav, sim.slave
    fc = filter_constants(s, 0.01, float(nav.lat_rad[0]), float(nav.h_m[0]))
    keep, flex = state_index(s), flexure_model(s)
    k = len(nav.t_s) - 1
    update = np.zeros(k, dtype=bool)
    update[9::10] = True
    ends = interval_ends(update)
    args = (nav, sl.f_b_mps2, sl.w_ib_b_radps, sl.samples, fc.q_psd, keep, flex)
    arith = K.compiled_arithmetic()
    assert arith is not None
    for got, want in zip(discrete_model(*args, compiled=arith, intervals=ends), discrete_model(*args, intervals=ends)):
        assert got.shape == want.shape == (len(ends), len(keep), len(keep))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * float(np.max(np.abs(want))))
    d = fc.prior_full[keep]
    n, m = len(keep), 6
    rng = np.random.default_rng(5)
    h, z, r = rng.normal(size=(20, m, n)), rng.normal(size=(20, m)), rng.uniform(0.1, 1.0, size=m)
    a = rng.normal(size=(n, n))
    x, p = rng.normal(size=n), a @ a.T / n + np.eye(n)
    phi, qd = discrete_model(*args, compiled=arith, intervals=ends)
    phi *= (1.0 / d)[:, None]
    phi *= d[None, :]
    qd /= np.outer(d, d)
    upd_int = update[ends - 1]
    want_steps = K.compiled_steps(lib, x, p, phi, qd, upd_int, h, z, r)
    inputs = interval_inputs(nav, sl.f_b_mps2, sl.w_ib_b_radps, sl.samples, ends)
    got_steps = K.compiled_model_steps(lib, keep, inputs, flex["omega_radps"], flex["zeta"], fc.q_psd, d, x, p,
                                       upd_int, h, z, r, third=np.diff(np.r_[0, ends]) > 1)
    assert got_steps is not None
    for g_, w_ in zip(got_steps, want_steps):
        np.testing.assert_array_equal(g_, w_)


def test_the_filter_compiled_and_in_numpy_agree_with_one_propagation_per_interval(monkeypatch):
    """The whole filter (30 s, noise measured from the record, feedback every second) with
    the option, compiled against numpy: within ten times the numpy filter's own move
    under a one-ulp change of every slave sample, plus 1e-12."""
    built_library(K)
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=30.0, seed=21)
    compiled = kalman_align(sim.master, sim.slave, dict(UPDATE))
    monkeypatch.setattr(K, "library", lambda: None)
    numpy_run = kalman_align(sim.master, sim.slave, dict(UPDATE))
    sl = sim.slave
    moved = dataclasses.replace(sl, f_b_mps2=np.nextafter(sl.f_b_mps2, np.inf),
                                w_ib_b_radps=np.nextafter(sl.w_ib_b_radps, np.inf))
    ulp = kalman_align(sim.master, moved, dict(UPDATE))
    assert compiled.extra["filter_arithmetic"] == K.COMPILED
    assert numpy_run.extra["filter_arithmetic"] == K.NUMPY

    def differences(res):
        """(the estimates' largest move over their sigma, the sigmas' largest relative move) from numpy_run"""
        out = [0.0, 0.0]
        for est, sig in (("bias_acc_mps2", "sigma_bias_acc_mps2"), ("bias_gyro_radps", "sigma_bias_gyro_radps")):
            s = np.asarray(getattr(numpy_run, sig))
            out[0] = max(out[0], float(np.max(np.abs(np.asarray(getattr(res, est)) - getattr(numpy_run, est)) / s)))
            out[1] = max(out[1], float(np.max(np.abs(np.asarray(getattr(res, sig)) / s - 1.0))))
        return np.array(out)

    got, yardstick = differences(compiled), differences(ulp)
    print(f"\ncompiled vs numpy, propagation update: {got}, one ulp: {yardstick}")
    assert np.all(got <= 10.0 * yardstick + 1e-12), (got, yardstick)
