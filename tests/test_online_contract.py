"""The online API's contract (docs/online.md), both backends: a refused sample raises
InputError naming the stream, the field and the time, and changes nothing (later good
samples are taken, the estimates are those of a feed that never had that epoch); a gap in
both streams restarts the alignment as the batch method splits the record there, and a
record missing half its samples is filtered as the batch filters it; a breakdown is
EstimationError, never a bare ValueError."""
from __future__ import annotations

import math

import numpy as np
import pytest

import aligner
from aligner import online
from aligner.core.data import MasterData, NavSolution
from aligner.core.errors import EstimationError, InputError
from aligner.core.settings import KalmanSettings
from aligner.sim.simulator import simulate

R = dict(KalmanSettings.MEASUREMENT_NOISE_FALLBACK)
KF = {"grade": "consumer", "passes": 1, **R}
BAD_AT = 150


@pytest.fixture(scope="module")
def sim():
    return simulate("S4", heading_deg=30.0, grade="consumer", duration_s=12.0, seed=7)


def _push_pair(est, master, slave, k, bad=None):
    """Push epoch k's master then slave; bad = (stream, mutate) corrupts one of them and
    expects InputError from that push."""
    nav = master.nav
    m = [nav.t_s[k], np.array(nav.rpy_rad[k]), np.array(nav.v_ned_mps[k]), nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k]]
    s = [slave.t_s[k], np.array(slave.f_b_mps2[k]), np.array(slave.w_ib_b_radps[k])]
    for stream, args, push in (("master", m, est.push_master), ("slave", s, est.push_slave)):
        if bad is not None and bad[0] == stream:
            bad[1](args)
            with pytest.raises(InputError, match=f"{stream} stream: field '") as err:
                push(*args)
            assert err.value.path.endswith(f"{stream} stream")
            continue
        push(*args)


def _set(i, j=None, value=None):
    def mutate(args):
        if j is None:
            args[i] = value
        else:
            args[i][j] = value
    return mutate


# one corrupt value of each class, on either stream
CASES = {
    "slave stamp +inf": ("slave", _set(0, value=math.inf)),
    "slave stamp 1e9": ("slave", _set(0, value=1e9)),
    "slave stamp NaN": ("slave", _set(0, value=math.nan)),
    "master stamp +inf": ("master", _set(0, value=math.inf)),
    "master stamp 1e9": ("master", _set(0, value=1e9)),
    "master stamp NaN": ("master", _set(0, value=math.nan)),
    "roll 100 rad": ("master", _set(1, 0, 100.0)),
    "|f| 1e6 m/s^2": ("slave", _set(1, 2, 1e6)),
    "w 1e300 rad/s": ("slave", _set(2, 1, 1e300)),
    "a pole": ("master", _set(3, value=math.pi / 2)),
}


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["c", "python"])
@pytest.mark.parametrize("case", list(CASES))
def test_a_refused_sample_changes_nothing(sim, backend, case):
    master, slave = sim.master, sim.slave
    n = 311
    skipped = online.Kalman(KF, rate_hz=100.0, backend=backend)
    hit = online.Kalman(KF, rate_hz=100.0, backend=backend)
    for k in range(n):
        if k != BAD_AT:
            _push_pair(skipped, master, slave, k)
        _push_pair(hit, master, slave, k, CASES[case] if k == BAD_AT else None)
    a, b = skipped.finish(), hit.finish()
    assert b.epoch == a.epoch and b.t_s == a.t_s == slave.t_s[n - 1]    # every later good sample taken
    for name in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    assert sum(hit.refused.values()) == 1 and hit.gaps == skipped.gaps == []


@pytest.mark.parametrize("backend", ["c", "python"])
def test_the_differential_method_keeps_the_contract(sim, backend):
    master, slave = sim.master, sim.slave
    skipped = online.Differential(None, rate_hz=100.0, backend=backend)
    hit = online.Differential(None, rate_hz=100.0, backend=backend)
    for k in range(400):
        if k != BAD_AT:
            _push_pair(skipped, master, slave, k)
        _push_pair(hit, master, slave, k, CASES["slave stamp 1e9"] if k == BAD_AT else None)
    a, b = skipped.finish(), hit.finish()
    assert b.epoch == a.epoch
    np.testing.assert_array_equal(b.bias_gyro_radps, a.bias_gyro_radps)


def test_a_refusal_names_the_stream_field_time_and_value(sim):
    est = online.Kalman(KF, rate_hz=100.0, backend="python")
    nav, s = sim.master.nav, sim.slave
    est.push_master(nav.t_s[0], nav.rpy_rad[0], nav.v_ned_mps[0], nav.lat_rad[0], nav.lon_rad[0], nav.h_m[0])
    with pytest.raises(InputError) as err:
        est.push_slave(s.t_s[0], [0.0, 0.0, 1e6], s.w_ib_b_radps[0])
    assert str(err.value) == ("online kalman: slave stream: field 'f_b_mps2[2]', t = 0.0 s: value 1e+06 cannot be "
                              "m/s^2 (|fz| > 600 m/s^2, 61 g); is it in another unit (mg, ft/s^2)?")
    with pytest.raises(InputError, match=r"field 't_s', t = 1000000000.0 s: time 1000000000.0 s is \+1e\+09 s from "
                       "the other stream's latest"):
        est.push_slave(1e9, s.f_b_mps2[0], s.w_ib_b_radps[0])


def _drop(sim, keep):
    nav, idx = sim.master.nav, np.flatnonzero(keep)
    master = MasterData(NavSolution(nav.t_s[idx], nav.rpy_rad[idx], nav.v_ned_mps[idx], nav.lat_rad[idx],
                                    nav.lon_rad[idx], nav.h_m[idx]))
    return master, sim.slave.subset(idx)


def _feed(est, master, slave):
    for k in range(len(slave.t_s)):
        _push_pair(est, master, slave, k)
    return est.finish()


def _in_sigma(e, r):
    """The online estimate's difference from the batch result r, in r's sigma (6,)."""
    x = np.r_[e.bias_acc_mps2, e.bias_gyro_radps] - np.r_[r.bias_acc_mps2, r.bias_gyro_radps]
    return x / np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps]


@pytest.mark.slow
@pytest.mark.parametrize("what", ["a 0.5-s gap", "half the rows"])
def test_drop_outs_and_gaps_as_the_batch_filter(sim, what):
    """A 0.5-s gap in both streams (the batch splits the record there, max_gap_s 0.1 s) and
    a record missing every other sample at random (drop-outs bridged, a few gaps): the
    online filter, either backend, ends where the batch C filter ends. The batch combines
    its segments with their full information matrices, the online filter per axis (it has
    sigmas, not covariances): 0.05 sigma allows for the cross terms of the biases'
    information, which the two 12-s segments of S4 barely couple (measured 0.00 to 0.01
    sigma). Python and C online: the same numbers (one formulation, float rounding only)."""
    n = len(sim.slave.t_s)
    keep = np.ones(n, dtype=bool)
    if what == "a 0.5-s gap":
        keep[600:650] = False
    else:
        keep = np.random.default_rng(1).random(n) > 0.5
        keep[:5] = True
    master, slave = _drop(sim, keep)
    batch = aligner.estimate(master, slave, method="kalman", backend="c", **KF)
    got = {b: _feed(online.Kalman(KF, rate_hz=100.0, backend=b), master, slave) for b in ("c", "python")}
    for e in got.values():
        assert np.max(np.abs(_in_sigma(e, batch))) < 0.05
    np.testing.assert_allclose(got["python"].bias_gyro_radps, got["c"].bias_gyro_radps, rtol=1e-6)


def test_a_gap_restarts_the_alignment(sim):
    master, slave = _drop(sim, np.r_[np.ones(300, bool), np.zeros(50, bool), np.ones(300, bool)])
    est = online.Kalman(KF, rate_hz=100.0, backend="c")
    e = _feed(est, master, slave)
    assert est.gaps == [(slave.t_s[299], slave.t_s[300])]
    # the latest estimate is the second segment's (combined with the first's), its epoch
    # counted over the whole stream
    assert e.t_s > slave.t_s[300] and slave.t_s[e.epoch] == e.t_s


@pytest.mark.parametrize("backend", ["c", "python"])
def test_a_breakdown_is_an_estimation_error_never_a_bare_value_error(sim, backend):
    """Samples inside every range that drive the slave INS away (a gyro reading 40 rad/s
    about x on a level vehicle): an estimate, or InputError / EstimationError wherever the
    breakdown is seen; never a bare ValueError, LinAlgError or domain error."""
    master, slave = sim.master, sim.slave
    est = online.Kalman(KF, rate_hz=100.0, backend=backend)
    nav = master.nav
    try:
        for k in range(400):
            est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k])
            est.push_slave(slave.t_s[k], slave.f_b_mps2[k], [40.0, 0.0, 0.0])
        e = est.finish()
    except (InputError, EstimationError) as exc:
        assert str(exc).startswith(("online kalman", "online kalman streams"))
    else:
        assert e is not None


@pytest.mark.slow
def test_a_gap_in_the_differential_method_as_the_batch():
    """The differential method across a 0.5-s gap in both streams: both backends end where
    the batch method (backend c: segments combined by information, per axis as here, since
    the differential method's information is diagonal) ends; 1e-6 sigma is float rounding."""
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=20.0, seed=1)
    keep = np.ones(len(sim.slave.t_s), dtype=bool)
    keep[900:950] = False
    master, slave = _drop(sim, keep)
    batch = aligner.estimate(master, slave, method="differential", backend="c")
    for backend in ("c", "python"):
        est = online.Differential(None, rate_hz=100.0, backend=backend)
        e = _feed(est, master, slave)
        assert est.gaps == [(slave.t_s[899], slave.t_s[900])]
        assert np.max(np.abs(_in_sigma(e, batch))) < 1e-6
