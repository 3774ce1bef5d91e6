"""aligner.core.rotations: the one home of DCMs, Euler angles, rotation vectors and skews.
Tolerances: float64 rounding of O(1) rotation entries (1e-14), except the CasADi
Rodrigues series, truncated after 6 terms (< 1e-16 for |mu| < 0.3, its docstring)."""
from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.linalg import expm

from aligner.core import rotations as R


def test_euler_and_rotvec_round_trips():
    rpy = np.array([[0.3, -0.4, 2.9], [-1.0, 0.2, -0.5]])
    np.testing.assert_allclose(R.euler_from_dcm(R.dcm_from_euler(rpy)), rpy, atol=1e-14)
    phi = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(R.rotvec_from_dcm(R.dcm_from_rotvec(phi)), phi, atol=1e-14)
    np.testing.assert_allclose(R.dcm_from_rotvec(phi), expm(R.skew(phi)), atol=1e-14)


def test_skew_is_the_cross_product_and_wrap_pi_keeps_small_angles():
    v, w = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1, -4.0])
    np.testing.assert_allclose(R.skew(v) @ w, np.cross(v, w), atol=1e-14)
    assert R.wrap_pi(1e-17) == 1e-17 and abs(abs(R.wrap_pi(3 * np.pi)) - np.pi) < 1e-14


def test_mounting_dcm_forms_and_the_casadi_twin():
    mu = np.array([2e-3, -0.25, 0.1])
    np.testing.assert_allclose(R.mounting_dcm(mu), expm(-R.skew(mu)), atol=1e-14)
    np.testing.assert_allclose(R.mounting_dcm(mu, "linear"), np.eye(3) - R.skew(mu), atol=0)
    x = ca.SX.sym("mu", 3)
    f = ca.Function("c", [x], [R.expm_neg_skew_sx(x)])
    np.testing.assert_allclose(np.array(f(mu)), R.mounting_dcm(mu), atol=1e-15)


def test_step_rotations_are_the_direct_ones_and_follow_a_changed_series():
    rng = np.random.default_rng(3)
    rpy = np.cumsum(rng.normal(0, 0.01, (200, 3)), axis=0)
    for series in (rpy, rpy.copy(), rpy + 1e-3):        # the same, an equal copy (kept), another
        c, phi = R.step_rotations(series)
        c0 = R.dcm_from_euler(series)
        phi0 = R.rotvec_from_step_dcm(R.transposed_products(c0[:-1], c0[1:]))
        assert np.array_equal(c, c0) and np.array_equal(phi, phi0)     # the same operations: bit for bit
    series = rpy.copy()
    R.step_rotations(series)
    series[5, 2] += 0.1                                   # changed in place after the call: not stale
    c, _ = R.step_rotations(series)
    assert np.array_equal(c, R.dcm_from_euler(series)) and not c.flags.writeable


def test_transposed_products_sum_in_their_stated_order():
    """a_k^T b_k: each entry ((0.0 + t0) + t1) + t2 with t_j = a[j, i] b[j, l], to the bit
    (rotations, products over six decades, signed zeros: 0.0 + (-0.0) is +0.0); against
    numpy.einsum, whose order numpy does not promise, within the 2 ulp of the sum of
    |terms| that any order of a 3-term sum may round to."""
    rng = np.random.default_rng(5)
    n = 20000
    rot = R.dcm_from_rotvec(rng.normal(size=(n, 3)))
    a = rng.normal(size=(n, 3, 3)) * 10 ** rng.uniform(-3, 3, (n, 3, 3))
    b = rng.normal(size=(n, 3, 3)) * 10 ** rng.uniform(-3, 3, (n, 3, 3))
    a[rng.random(a.shape) < 0.2] = 0.0
    b[rng.random(b.shape) < 0.2] = -0.0
    for x, y in ((rot[:-1], rot[1:]), (a, b), (np.zeros((4, 3, 3)), -np.ones((4, 3, 3)))):
        got = R.transposed_products(x, y)
        want = np.empty_like(got)
        for i in range(3):
            for m in range(3):
                t = [x[:, j, i] * y[:, j, m] for j in range(3)]
                want[:, i, m] = ((0.0 + t[0]) + t[1]) + t[2]
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        scale = np.einsum("kji,kjl->kil", np.abs(x), np.abs(y))
        assert np.all(np.abs(got - np.einsum("kji,kjl->kil", x, y)) <= 2 * np.spacing(scale))


def test_rotvec_from_step_dcm_is_scipys_to_a_few_eps():
    """The closed form against scipy (rotvec_from_dcm) on steps from 0 to 179 deg, rounded
    DCMs as the attitude series gives them: within 8 eps rad (both a few eps: the DCM's
    entries round to eps, and v, s and the arctangent each add about one), scipy's own
    values beyond 90 deg, 0 for an identity step."""
    rng = np.random.default_rng(11)
    axis = rng.normal(size=(4000, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    angle = np.concatenate([10.0 ** rng.uniform(-12, 0, 2000), rng.uniform(0, np.radians(179), 2000)])
    phi = axis * angle[:, None]
    c = R.dcm_from_rotvec(phi)
    got = R.rotvec_from_step_dcm(c)
    want = R.rotvec_from_dcm(c)
    assert np.max(np.abs(got - want)) <= 8 * np.finfo(float).eps
    big = angle > np.pi / 2
    assert np.array_equal(got[big], want[big])
    assert np.array_equal(R.rotvec_from_step_dcm(np.eye(3)[None]), np.zeros((1, 3)))


def _smooth_rpy(t):
    """A known smooth attitude history: roll and pitch oscillating, yaw turning through
    the +-pi wrap (kept in [0, 2 pi), the other convention)."""
    yaw = np.mod(3.0 + t / 3.0 + 0.5 * np.sin(0.3 * t), 2 * np.pi)
    return np.stack([0.3 * np.sin(0.7 * t) + 0.1 * np.cos(1.9 * t), 0.2 * np.cos(0.5 * t), yaw], axis=1)


def _angle_rad(a, b):
    rel = np.swapaxes(R.dcm_from_euler(a), 1, 2) @ R.dcm_from_euler(b)
    return np.linalg.norm(R.rotvec_from_dcm(rel), axis=1)


def test_dcm_from_small_rotvec_is_scipys():
    phi = np.array([[0.0, 0.0, 0.0], [1e-9, -2e-9, 0.0], [0.01, -0.02, 0.03], [0.5, 1.0, -0.7]])
    np.testing.assert_allclose(R.dcm_from_small_rotvec(phi), R.dcm_from_rotvec(phi), rtol=0, atol=1e-15)


def test_attitude_at_midpoints_is_fourth_order_to_the_ends():
    """The local SO(3) formula's error falls 16x per halving of the step, the end steps
    (one-sided stencils) included: measured orders 4.01 uniform, 4.3-4.4 on steps jittered
    by +-30 % (each grid's largest error sits at its own longest steps); 3.7-5 allows that
    spread. Yaw keeps the series'
    [0, 2 pi) convention."""
    rng = np.random.default_rng(3)
    for jitter in (0.0, 0.3):
        err = []
        for h in (0.1, 0.05, 0.025):
            n = int(round(20.0 / h))
            t = np.cumsum(np.r_[0.0, h * (1 + jitter * rng.uniform(-1, 1, n))])
            rpy = _smooth_rpy(t)
            mid = R.attitude_at_midpoints(rpy, t)
            assert np.all((mid[:, 2] >= 0) & (mid[:, 2] < 2 * np.pi))
            err.append(_angle_rad(mid, _smooth_rpy(0.5 * (t[:-1] + t[1:]))).max())
        orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
        assert np.all(orders > 3.7) and np.all(orders < 5.0), (jitter, err)
    # 100 Hz: the end steps' error is of the interior's size (measured 1.6x, 5.7e-10 rad;
    # a rotation spline's natural end conditions are O(h^2) there)
    t = np.arange(2001) * 0.01
    e = _angle_rad(R.attitude_at_midpoints(_smooth_rpy(t), t), _smooth_rpy(0.5 * (t[:-1] + t[1:])))
    assert e.max() < 3 * e[5:-5].max() and e.max() < 1e-9


def test_compiled_attitude_at_midpoints_agrees_with_numpy():
    """c/aligner_midpoints.c does the numpy path's operations in its order, except the 3x3
    products, summed in index order where numpy's matmul may take BLAS's: each product's
    entry (|terms| summing to ~1 for DCMs) is then an ulp or so apart, and the log, the
    exponential and the angles (condition ~1) carry that through; measured at most 1 ulp
    of the angles (2.2e-16 rad) on a 300-s S4 record, 8 ulp of pi (1.8e-15 rad) allowed
    for the ends' stencils and jitter. Yaw in [0, 2 pi) and in (-pi, pi]; a step of 100
    deg in the stencil takes the numpy path's general log map: the same numbers."""
    from compiled_helpers import built_library

    from aligner.core import ins_kernel

    built_library(ins_kernel)
    rng = np.random.default_rng(11)
    t = np.cumsum(np.r_[0.0, 0.01 * (1 + 0.3 * rng.uniform(-1, 1, 3000))])
    for shift in (0.0, 2.0):            # yaw (-pi, pi] and [0, 2 pi)
        rpy = _smooth_rpy(t) + np.array([0.0, 0.0, shift])
        rpy[:, 2] = np.where(shift > 0, np.mod(rpy[:, 2], 2 * np.pi), R.wrap_pi(rpy[:, 2]))
        c, n = R.attitude_at_midpoints(rpy, t), R.attitude_at_midpoints(rpy, t, compiled=False)
        d = np.abs(c - n)
        d[:, 2] = np.minimum(d[:, 2], 2 * np.pi - d[:, 2])
        assert d.max() <= 8 * np.pi * np.finfo(float).eps, d.max()
        assert (shift > 0) == bool(np.all(c[:, 2] >= 0))
    rpy = _smooth_rpy(t[:10])
    rpy[5, 2] += np.radians(100.0)
    np.testing.assert_array_equal(R.attitude_at_midpoints(rpy, t[:10]), R.attitude_at_midpoints(rpy, t[:10], compiled=False))
