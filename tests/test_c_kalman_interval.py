"""The C Kalman filter's covariance propagated once per measurement interval (aligner_kf_config_t.propagate_per_update, c/aligner_kf_interval.c) against its per-step propagation.

The per-interval model is another discretisation (one step of the interval with F, G at
the interval's mean point, Qd with its third-order term), so the two agree only to the
model's difference, which benchmarks/c_kalman_interval.py measures on 150 records per
grade; here: an interval of one step is the per-step filter bit for bit, the flexure is
refused, the steps after the last update reach the final P, and on the S4 consumer
record with 21 states the two are close in units of the filter's own sigma.
"""
from __future__ import annotations

import numpy as np
import pytest
from aligner.generated import kalman_state as S

import aligner
from aligner.runtime import c_kalman as CK
from aligner.sim.simulator import simulate


@pytest.fixture(scope="module")
def s4_run():
    """(cfg, t, imu, nav, kwargs) that aligner.estimate(..., backend="c") hands to
    run_record on S4 consumer grade, 20 s, 21 states (its last pass's)."""
    sim = simulate("S4", heading_deg=0.0, grade="consumer", duration_s=20.0, seed=3)
    seen = []
    original = CK.run_record

    def spy(cfg, t, imu, nav, *args, **kwargs):
        seen.append((cfg, t, imu, nav, args, kwargs))
        return original(cfg, t, imu, nav, *args, **kwargs)

    mp = pytest.MonkeyPatch()
    mp.setattr(CK, "run_record", spy)
    try:
        aligner.estimate(sim.master, sim.slave, method="kalman", backend="c", grade="consumer",
                         estimate_misalignment=True, estimate_lever_arm=True)
    finally:
        mp.undo()
    return seen[-1]


def _run(case, per_update: int, n=None, **fields):
    cfg, t, imu, nav, args, kwargs = case
    c = CK.KfConfig.from_buffer_copy(cfg)
    c.propagate_per_update = per_update
    for k, v in fields.items():
        setattr(c, k, v)
    n = len(t) if n is None else n
    return CK.run_record(c, t[:n], imu[:n], nav[:n], *args, **kwargs)


@pytest.mark.parametrize("samples", [0, 1, 2])      # instant, mean-prev (its deferred updates), mean-next
def test_an_interval_of_one_step_is_the_per_step_filter_bit_for_bit(s4_run, samples):
    a = _run(s4_run, 0, measurement_stride=1, imu_samples=samples)
    b = _run(s4_run, 1, measurement_stride=1, imu_samples=samples)
    for key in ("x", "sigma", "nis", "white", "p_final"):
        assert np.array_equal(a[key], b[key], equal_nan=True), key
    # with updates every 10 steps the two differ (the per-interval model is another one)
    c, d = _run(s4_run, 0, imu_samples=samples), _run(s4_run, 1, imu_samples=samples)
    assert not np.array_equal(c["x"], d["x"])


def test_per_interval_propagation_refuses_the_flexure(s4_run):
    omega = CK.D3(*[12.0] * 3)
    with pytest.raises(ValueError, match="C runtime"):
        _run(s4_run, 1, flexure=1, flexure_omega_radps=omega, flexure_zeta=CK.D3(0.1, 0.1, 0.1),
             sigma_flexure_rad=CK.D3(*[1e-3] * 3), sigma_flexure_rate_radps=CK.D3(*[1e-2] * 3))
    _run(s4_run, 0, flexure=1, flexure_omega_radps=omega, flexure_zeta=CK.D3(0.1, 0.1, 0.1),
         sigma_flexure_rad=CK.D3(*[1e-3] * 3), sigma_flexure_rate_radps=CK.D3(*[1e-2] * 3))   # per step it runs


def test_per_interval_estimates_stay_within_a_small_part_of_sigma(s4_run):
    a, b = _run(s4_run, 0), _run(s4_run, 1)
    assert len(a["t_s"]) == len(b["t_s"]) and np.array_equal(a["t_s"], b["t_s"])
    cols = np.r_[S.B_A, S.B_G, S.MU, S.LEVER]
    shift = np.abs(b["x"][-1, cols] - a["x"][-1, cols]) / a["sigma"][-1, cols]
    ratio = b["sigma"][-1, cols] / a["sigma"][-1, cols]
    # the models differ by the interval's truncation (F's change over 0.1 s, the terms of
    # third order in F dt): on this record 3.1e-4 sigma and the sigmas within 3e-5 of each
    # other (pytest -s prints them); benchmarks/c_kalman_interval.py, 50 records of this grade
    # with 21 states: median 1.3e-4 sigma, the sigmas within 1.8e-4; at most 3.5e-3 sigma
    # on the records where the per-step filter's error is within 3.5 sigma (the largest,
    # 0.30 sigma, on S2 seed 2, which the per-step filter misses by 414 sigma on one axis).
    # Bounds: 30 times this record's shift, the benchmark's sigma spread times ~5
    print("shift / sigma", shift.max(), "sigma ratio", ratio.min(), ratio.max())
    assert shift.max() < 1e-2
    assert np.all(np.abs(ratio - 1.0) < 1e-3)


def test_the_steps_after_the_last_update_reach_the_final_covariance(s4_run):
    # the record ends 5 steps after an update: finish() propagates them (per step the
    # final P is at the last epoch too)
    n = len(s4_run[1]) - 6
    a, b = _run(s4_run, 0, n), _run(s4_run, 1, n)
    keep = np.flatnonzero(np.isfinite(a["sigma"][-1]))
    pa, pb = np.diag(a["p_final"])[keep], np.diag(b["p_final"])[keep]
    at_update = a["sigma"][-1, keep] ** 2
    grown = np.abs(pa / at_update - 1.0)
    # the steps since the update grow some variance (the navigation errors') by far more
    # than the two models differ by (1e-3 relative, as above): without the steps the
    # per-interval P would be the one at the update
    assert grown.max() > 1e-1
    assert np.all(np.abs(pb / pa - 1.0) < 1e-3)
