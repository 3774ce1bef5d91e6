"""aligner.online's push_slave_many / push_master_many: arrays of samples in one call give
exactly what the same samples pushed one at a time give, refusals included."""
from __future__ import annotations

import numpy as np
import pytest

from aligner import online
from aligner.core.errors import InputError
from aligner.core.settings import KalmanSettings
from aligner.estimators.differential import DifferentialSettings
from aligner.online import sigma as online_sigma
from aligner.sim.simulator import simulate

ONLINE_R = dict(KalmanSettings.MEASUREMENT_NOISE_FALLBACK)


@pytest.fixture(scope="module")
def record():
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=8.0, seed=7, lever_arm_m=[0.8, -0.3, 0.2])
    return sim.master.nav, sim.slave


def _make(method, backend):
    if method == "kalman":
        return online.Kalman({"grade": "consumer", "passes": 1, "estimate_lever_arm": True, **ONLINE_R},
                             rate_hz=100.0, backend=backend)
    return online.Differential({"feedback_interval_s": 1.0}, rate_hz=100.0, backend=backend)


def _one_by_one(est, nav, slave, rows):
    refused = 0
    for k in rows:
        for push in ("master", "slave"):
            try:
                if push == "master":
                    est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k],
                                    nav.h_m[k])
                else:
                    est.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])
            except InputError:
                refused += 1
    return refused


def _many(est, nav, slave, rows, chunk):
    refused = 0
    for i in range(0, len(rows), chunk):
        r = rows[i:i + chunk]
        refused += len(est.push_master_many(nav.t_s[r], nav.rpy_rad[r], nav.v_ned_mps[r], nav.lat_rad[r],
                                            nav.lon_rad[r], nav.h_m[r]))
        refused += len(est.push_slave_many(slave.t_s[r], slave.f_b_mps2[r], slave.w_ib_b_radps[r]))
    return refused


def _same(a, b):
    assert a.epoch == b.epoch and a.t_s == b.t_s
    for name in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps",
                 "lever_arm_m", "sigma_lever_arm_m"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None:
            assert y is None
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["differential", "kalman"])
@pytest.mark.parametrize("backend", ["c", "python"])
def test_pushing_many_is_pushing_one_at_a_time(record, method, backend):
    """Whole records, in chunks of 1000 and 37 (chunks that end anywhere), and with a gap
    (samples 300-449 left out: the alignment restarts): the same estimate, bit for bit
    (estimate() once at the end in both: the sums behind the differential sigma are then
    made over the same rows in one go)."""
    nav, slave = record
    n = len(slave.t_s)
    for rows in (np.arange(n), np.r_[0:300, 450:n]):
        ref = _make(method, backend)
        assert _one_by_one(ref, nav, slave, rows) == 0
        for chunk in (1000, 37):
            est = _make(method, backend)
            assert _many(est, nav, slave, rows, chunk) == 0
            _same(est.estimate(), ref.estimate())
            assert est.gaps == ref.gaps
        _same(est.finish(), ref.finish())


@pytest.mark.parametrize("method", ["differential", "kalman"])
def test_a_refused_sample_in_many_changes_nothing_and_the_later_ones_are_taken(record, method):
    """A NaN in the slave's samples, a master stamp out of order and a latitude at the
    pole in one batch each: push_x_many returns their InputErrors (what push_x raises) and
    takes the rest, as the same samples pushed one at a time."""
    nav, slave = record
    n = 600
    rows = np.arange(n)
    f = np.array(slave.f_b_mps2[:n])
    f[150, 0] = np.nan
    lat = np.array(nav.lat_rad[:n])
    lat[260] = np.pi / 2
    t_m = np.array(nav.t_s[:n])
    t_m[400] = t_m[398]                      # out of order

    ref = _make(method, "c")
    errors_ref = []
    for k in rows:
        for push in ("master", "slave"):
            try:
                if push == "master":
                    ref.push_master(t_m[k], nav.rpy_rad[k], nav.v_ned_mps[k], lat[k], nav.lon_rad[k], nav.h_m[k])
                else:
                    ref.push_slave(slave.t_s[k], f[k], slave.w_ib_b_radps[k])
            except InputError as exc:
                errors_ref.append(str(exc))
    est = _make(method, "c")
    errors = [str(e) for e in est.push_master_many(t_m, nav.rpy_rad[:n], nav.v_ned_mps[:n], lat, nav.lon_rad[:n],
                                                   nav.h_m[:n])]
    errors += [str(e) for e in est.push_slave_many(slave.t_s[:n], f, slave.w_ib_b_radps[:n])]
    # the same refusals (in the order of the pushes: all masters first here)
    assert sorted(errors) == sorted(errors_ref) and len(errors) >= 3
    assert est.refused == ref.refused
    _same(est.estimate(), ref.estimate())


def test_many_refuses_arrays_that_do_not_fit(record):
    nav, slave = record
    est = _make("differential", "c")
    with pytest.raises(ValueError, match="f_b_mps2 must have shape"):
        est.push_slave_many(slave.t_s[:5], slave.f_b_mps2[:4], slave.w_ib_b_radps[:5])


@pytest.mark.parametrize("filter_", ["mean", "lowpass"])
def test_sigma_sums_many_at_once_are_the_sums_one_at_a_time(filter_):
    """SigmaTracker.add_many against add() row by row on the same rows, in chunks that
    split the Allan clusters anywhere. Tolerance 1e-12 relative: the same sums added in
    another order (rounding of ~1e4 terms of similar size, ~1e-14 each)."""
    rng = np.random.default_rng(3)
    h = 0.01
    t = np.arange(2500) * h
    raw = rng.normal(0.0, 1e-3, (len(t), 6)) + 0.02
    s = DifferentialSettings(filter=filter_, lowpass_init="first")
    one = online_sigma.SigmaTracker(s, h)
    many = online_sigma.SigmaTracker(s, h)
    for k in range(len(t)):
        one.add(t[k], None, raw[k])
    cuts = [0, 1, 2, 7, 300, 301, 1234, len(t)]
    for a, b in zip(cuts, cuts[1:]):
        many.add_many(t[a:b], raw[a:b])
    y = raw[-1]
    np.testing.assert_allclose(many.sigma(y, 5.0), one.sigma(y, 5.0), rtol=1e-12)
    assert many.n == one.n and many.n_diff == one.n_diff
