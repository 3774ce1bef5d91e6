"""The axis matrices M_a, M_g across the segments of a record split at a gap
(aligner.records.gaps, aligner.estimators.segments.combine): information adds, flags combine, the result's
axis_matrix_* fields come from the combination; for windowed and imu (each segment its
own information) and kalman (sequential: the filter carries the earlier segments)."""
from __future__ import annotations

import numpy as np
import pytest

from aligner import estimate
from aligner.core import columns as C
from aligner.estimators import imu_to_imu, windowed
from aligner.estimators.kalman import method as kalman
from aligner.estimators.registry import settings_class
from aligner.estimators.segments import SegmentEstimate, combine, matrix_to_sym
from aligner.estimators.wander import method_sigmas
from aligner.records import gaps
from aligner.sim.simulator import simulate

GRADE = "tactical"
BOTH = dict(estimate_scale_factor=True, estimate_axis_misalignment=True, grade=GRADE)
UNKNOWNS = ("bias_acc", "bias_gyro", "axis_matrix_acc", "axis_matrix_gyro")
SEGMENT = {"windowed": windowed.estimate_segment, "imu": imu_to_imu.estimate_segment,
           "kalman": kalman.estimate_segment}


def _record(stream="slave"):
    """120 s of S-turns (S4) with the grade's axis matrices drawn, the slave (or the
    master) losing 1 s at 60 s (longer than max_gap_s: two segments of 60 s and 59 s)."""
    return simulate("S4", grade=GRADE, seed=1, duration_s=120.0, draw_axis_matrices=True,
                    **{f"{stream}_gaps": [(60.0, 1.0)]})


def _segments(sim, method):
    st = settings_class(method).from_kwargs(**BOTH)
    return st, gaps.condition(sim.master, sim.slave, st.max_gap_s).segments


def _vectors(res):
    """(value, sigma, flag) (18,) of a result: biases, then M_a, M_g as SYM_ORDER entries;
    the biases' sigma the method's own (the information the segments combine; the end
    value's sigma adds the walk the record cannot exclude, aligner.estimators.wander)."""
    val = np.r_[res.bias_acc_mps2, res.bias_gyro_radps, matrix_to_sym(res.axis_matrix_acc),
                matrix_to_sym(res.axis_matrix_gyro)]
    s_acc, s_gyro = method_sigmas(res)
    s_acc = np.where(np.isfinite(res.sigma_bias_acc_mps2), s_acc, np.nan)      # NaN where not observable
    s_gyro = np.where(np.isfinite(res.sigma_bias_gyro_radps), s_gyro, np.nan)
    sig = np.r_[s_acc, s_gyro, matrix_to_sym(res.sigma_axis_matrix_acc), matrix_to_sym(res.sigma_axis_matrix_gyro)]
    ok = np.r_[res.observable[C.OBSERVABLE_BIAS_ACC], res.observable[C.OBSERVABLE_BIAS_GYRO],
               matrix_to_sym(res.observable[C.OBSERVABLE_AXIS_MATRIX_ACC]),
               matrix_to_sym(res.observable[C.OBSERVABLE_AXIS_MATRIX_GYRO])].astype(bool)
    return val, sig, ok


def _truth(sim):
    p = sim.truth.params
    return np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps, matrix_to_sym(p["axis_matrix_acc"]),
                 matrix_to_sym(p["axis_matrix_gyro"])]


@pytest.mark.slow
@pytest.mark.parametrize("stream", ["slave", "master"])
@pytest.mark.parametrize("method", ["windowed", "imu"])
def test_axis_matrices_of_two_segments_combine_by_information(method, stream):
    """windowed, imu: the record's result is the combination of its two segments'
    estimates; the combined sigma of every determined
    entry is the one-segment sigma over sqrt(1 + I_2 / I_1), 0.709 for these halves
    (60 s and 59 s of the same 20-s S-turn period: the second half's sigma is 1.00 to
    1.015 times the first's), taken here with 0.02 for the halves' different phase of
    the maneuver; the flags are the segments' (both see the same maneuver); every
    determined entry within 3 sigma of the truth (the brief's per-entry claim, one
    seeded record). The gap in either stream splits the record alike."""
    sim = _record(stream)
    st, segs = _segments(sim, method)
    assert len(segs) == 2
    parts = [SEGMENT[method](m, s, st, None) for m, s in segs]
    assert all(p.unknowns == UNKNOWNS and not p.sequential for p in parts)
    comb = combine(parts)
    res = estimate(sim.master, sim.slave, method=method, **BOTH)
    assert [s["used"] for s in res.segments] == [True, True]
    val, sig, ok = _vectors(res)
    np.testing.assert_array_equal(ok, comb.observable)
    np.testing.assert_array_equal(ok, parts[0].observable | parts[1].observable)
    assert ok[12:].all() and ok[:6].all()          # S-turns: every gyro entry, the biases
    # the runner gives the second segment the first's estimate as its prior (the slave's
    # biases taken out before its fit: another linearisation point), so the same numbers
    # to the fit's own stopping tolerance, 1e-3 sigma, and the sigma to O(that) relative
    assert np.all(np.abs(val[ok] - comb.x[ok]) < 1e-3 * sig[ok])
    np.testing.assert_allclose(sig[ok], comb.sigma[ok], rtol=1e-3)
    assert np.all(np.isnan(val[~ok])) and np.all(np.isnan(sig[~ok]))
    # what one segment alone says (its own combination: its information's inverse)
    one = combine(parts[:1]).sigma
    np.testing.assert_allclose(sig[ok] / one[ok], 0.709, atol=0.02)
    assert np.all(np.abs(val - _truth(sim))[ok] < 3 * sig[ok])
    for key in (C.RESULT_AXIS_MATRIX_ACC, C.RESULT_AXIS_MATRIX_GYRO):
        m = getattr(res, key)
        assert m.shape == (3, 3) and np.array_equal(m, m.T, equal_nan=True)


@pytest.mark.slow
def test_kalman_carries_the_axis_matrices_into_the_next_segment():
    """kalman (sequential): the second segment starts from the first's posterior over every
    unknown it carried, flagged observable or not, so each unknown's information (the
    diagonal of the inverse posterior, conditional on the others) after both is what the
    first said plus what the second says on its own: I_12 = I_1 + I_2 - I_prior (the
    settings' prior counted once), to 2 % (the filter's linearisation point differs with
    the start). The gyro biases are the case in point: 60 s of a tactical gyro do not
    halve the grade's 1 deg/h prior (flagged unobservable), and starting the second
    segment at the settings' prior for them lost the first segment's information. The
    record's result is the last segment's, with the matrices filled."""
    sim = _record()
    st, ((m1, s1), (m2, s2)) = _segments(sim, "kalman")
    p1 = kalman.estimate_segment(m1, s1, st, None)
    own = kalman.estimate_segment(m2, s2, st, None)
    prior = combine([p1])
    assert prior.carried_x is not None and np.all(np.isfinite(prior.carried_x[:6]))
    assert not p1.observable[3:6].any()            # the gyro biases not yet flagged
    p2 = kalman.estimate_segment(m2, s2, st, prior)
    ex = p1.result.extra
    pri = np.r_[ex["prior_sigma_bias_acc_mps2"], ex["prior_sigma_bias_gyro_radps"],
                ex["prior_sigma_axis_matrix_acc"], ex["prior_sigma_axis_matrix_gyro"]]
    want = np.diag(p1.information) + np.diag(own.information) - 1.0 / pri ** 2
    np.testing.assert_allclose(np.diag(p2.information), want, rtol=0.02)
    res = estimate(sim.master, sim.slave, method="kalman", **BOTH)
    val, sig, ok = _vectors(res)
    assert [s["used"] for s in res.segments] == [True, True]
    np.testing.assert_array_equal(ok, combine([p1, p2]).observable)
    assert ok[12:].all() and np.all(np.isfinite(sig[12:]))
    assert np.all(np.abs(val - _truth(sim))[ok] < 3 * sig[ok])


def _part(x, info, obs, sequential=False):
    return SegmentEstimate(unknowns=UNKNOWNS, x=x, information=info, observable=obs, result=None,
                           sequential=sequential)


def test_an_axis_matrix_entry_one_segment_determines_is_combined_from_it():
    """combine(): an entry of M the first segment leaves undetermined (NaN, zero
    information: windowed and imu report it so) and the second determines takes the
    second's value and sigma; an entry both determine, with equal information, has
    sigma / sqrt(2) (exact arithmetic); flags are the union. carried_x / carried_covariance
    are a sequential part's alone."""
    n = 18
    x1, x2 = np.full(n, 1e-3), np.full(n, 3e-3)
    info = np.diag(np.full(n, 1e8))
    ok2 = np.ones(n, bool)
    ok1 = ok2.copy()
    ok1[19 - 6] = False                            # M_a_yy (index 13) unknown in segment 1
    x1[13] = np.nan
    info1 = info.copy()
    info1[13, :] = info1[:, 13] = 0.0
    c = combine([_part(x1, info1, ok1), _part(x2, info, ok2)])
    assert c.observable.all() and c.carried_x is None
    assert c.x[13] == pytest.approx(3e-3, rel=1e-12) and c.sigma[13] == pytest.approx(1e-4, rel=1e-12)
    assert c.x[0] == pytest.approx(2e-3, rel=1e-12)
    assert c.sigma[0] == pytest.approx(1e-4 / np.sqrt(2), rel=1e-12)
    s = combine([_part(x1, info1, ok1, sequential=True)])
    assert np.isnan(s.x[13]) and np.isnan(s.carried_x[13]) and np.isnan(s.carried_covariance[13, 13])
    assert s.carried_covariance[0, 0] == pytest.approx(1e-8, rel=1e-12)
