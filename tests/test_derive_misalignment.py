"""Misalignment forms (paper eq. 1-5): truncation orders measured, gimbal lock, conventions."""
from __future__ import annotations

import mpmath
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import aligner
from aligner.core.rotations import dcm_from_euler

mpmath.mp.dps = 40


def _mp_dcm(rpy):
    r, p, y = (mpmath.mpf(float(a)) for a in rpy)
    cr, sr, cp, sp_, cy, sy = mpmath.cos(r), mpmath.sin(r), mpmath.cos(p), mpmath.sin(p), mpmath.cos(y), mpmath.sin(y)
    return mpmath.matrix([[cy * cp, cy * sp_ * sr - sy * cr, cy * sp_ * cr + sy * sr],
                          [sy * cp, sy * sp_ * sr + cy * cr, sy * sp_ * cr - cy * sr],
                          [-sp_, cp * sr, cp * cr]])


def exact_mp(master, slave):
    """vee(log(C_hat C^T)) in 40-digit arithmetic: the reference the orders are measured
    against (the double-precision exact form would floor the errors at ~1e-17)."""
    r = _mp_dcm(slave) * _mp_dcm(master).T
    s = mpmath.matrix([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2
    c = (r[0, 0] + r[1, 1] + r[2, 2] - 1) / 2
    x = mpmath.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)
    k = mpmath.atan2(x, c) / x
    return np.array([float(k * s[i]) for i in range(3)])


def test_exact_matches_scipy_rotation_vector():
    """exp([eps x]) C = C_hat, with eps = scipy's rotation vector of C_hat C^T; 1e-12 rad is
    a few ulp of the O(1) matrix entries the log map is computed from."""
    rng = np.random.default_rng(1)
    m = rng.uniform([-3, -1.4, -3], [3, 1.4, 3], (500, 3))
    s = m + rng.uniform(-0.8, 0.8, (500, 3))
    eps = aligner.misalignment(m, s)
    ref = Rotation.from_matrix(dcm_from_euler(s) @ np.swapaxes(dcm_from_euler(m), -1, -2)).as_rotvec()
    assert np.max(np.abs(eps - ref)) < 1e-12


def test_sign_convention_is_slave_minus_master():
    """A slave yawed by +d about down gives eps = (0, 0, +d) at level attitude (NED)."""
    eps = aligner.misalignment([0.0, 0.0, 0.3], [0.0, 0.0, 0.3 + 1e-3], order="exact")
    assert np.allclose(eps, [0, 0, 1e-3], atol=1e-15)


@pytest.mark.parametrize("order,slope", [(1, 2.0), (2, 3.0)])
def test_truncation_order_is_measured(order, slope):
    """For Euler differences of size d = 1e-2 .. 1e-5, the error of order 1 falls as d^2 and
    of order 2 as d^3: fitted log-log slopes within 0.2. Attitudes and the
    direction of d are random (fixed seed), away from gimbal lock."""
    rng = np.random.default_rng(7 + order)
    sizes = np.logspace(-2, -5, 10)
    slopes = []
    for _ in range(5):
        m = rng.uniform([-3, -1.2, -3], [3, 1.2, 3])
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        errs = []
        for d in sizes:
            s = m + d * u
            errs.append(np.linalg.norm(aligner.misalignment(m, s, order=order) - exact_mp(m, s)))
        fit = np.polyfit(np.log(sizes), np.log(errs), 1)[0]
        slopes.append(fit)
        print(f"order {order}: attitude {np.round(m, 2)} fitted slope {fit:.3f}")
    assert np.all(np.abs(np.array(slopes) - slope) < 0.2), slopes


def test_yaw_difference_wraps_across_pi():
    """Master yaw 179.9 deg, slave -179.9 deg: 0.2 deg apart, not 359.8 deg."""
    m, s = np.deg2rad([1.0, 2.0, 179.9]), np.deg2rad([1.0, 2.0, -179.9])
    exact = aligner.misalignment(m, s)
    for order in (1, 2):
        # at d = 0.2 deg = 3.5e-3 rad the first order is good to ~d^2 = 1.2e-5 rad
        assert np.linalg.norm(aligner.misalignment(m, s, order=order) - exact) < 2e-5


def test_gimbal_lock_refused_by_series_kept_by_exact():
    """At pitch 89.99 deg the Euler-difference forms raise; the exact form stays correct
    (against scipy, 1e-9 rad: the DCM route has no singularity, only the rounding of
    Euler angles near 90 deg, amplified by 1/cos(pitch) = 5.7e3)."""
    m = np.deg2rad([10.0, 89.99, 40.0])
    s = m + np.array([1e-4, -2e-5, 3e-4])
    for order in (1, 2):
        with pytest.raises(ValueError, match="singular"):
            aligner.misalignment(m, s, order=order)
    eps = aligner.misalignment(m, s, order="exact")
    ref = Rotation.from_matrix(dcm_from_euler(s) @ dcm_from_euler(m).T).as_rotvec()
    assert np.max(np.abs(eps - ref)) < 1e-9
    assert np.linalg.norm(eps) > 1e-5  # a real, small rotation, not a degenerate zero


def test_bad_arguments():
    with pytest.raises(ValueError, match="order"):
        aligner.misalignment(np.zeros(3), np.zeros(3), order=3)
    with pytest.raises(ValueError, match="shape"):
        aligner.misalignment(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="NaN"):
        aligner.misalignment([0, np.nan, 0], np.zeros(3))
    with pytest.raises(ValueError, match="not a small misalignment"):
        aligner.misalignment([0, 0, 0], [0, 0, 3.1])


def test_vectorised_over_leading_axes():
    rng = np.random.default_rng(3)
    m = rng.uniform(-1, 1, (4, 5, 3))
    s = m + 1e-3
    eps = aligner.misalignment(m, s, order=2)
    assert eps.shape == (4, 5, 3)
    assert np.allclose(eps[2, 3], aligner.misalignment(m[2, 3], s[2, 3], order=2), rtol=0, atol=1e-18)
