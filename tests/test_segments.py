"""aligner.estimators.segments: combining the estimates of gap-free segments."""
from __future__ import annotations

import numpy as np

from aligner.estimators.segments import SegmentEstimate, combine, combine_consistency, layout
from aligner.results.result import build_result


def _result():
    z = np.zeros(3)
    return build_result("test", bias_acc_mps2=z, bias_gyro_radps=z, sigma_bias_acc_mps2=z + 1,
                        sigma_bias_gyro_radps=z + 1)


def test_layout_orders_the_unknowns():
    lay = layout(("misalignment", "bias_acc", "bias_gyro"))
    assert list(lay) == ["bias_acc", "bias_gyro", "misalignment"]
    assert lay["misalignment"] == slice(6, 9)


def test_combining_segments_is_the_joint_least_squares():
    """Two linear least-squares problems in the same six unknowns: combining their
    (estimate, information) pairs gives the solution of the stacked problem, to float
    rounding (the problems are well conditioned: 1e-12)."""
    rng = np.random.default_rng(3)
    truth = rng.normal(size=6)
    parts, rows, ys = [], [], []
    for n in (40, 70):
        a = rng.normal(size=(n, 6)) * np.array([1e3, 1e3, 1e3, 1e5, 1e5, 1e5])   # mixed units
        y = a @ truth + rng.normal(size=n)
        x = np.linalg.lstsq(a, y, rcond=None)[0]
        parts.append(SegmentEstimate(("bias_acc", "bias_gyro"), x, a.T @ a, np.ones(6, bool), _result()))
        rows.append(a)
        ys.append(y)
    a, y = np.vstack(rows), np.concatenate(ys)
    joint = np.linalg.lstsq(a, y, rcond=None)[0]
    got = combine(parts)
    np.testing.assert_allclose(got.x, joint, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(got.covariance, np.linalg.inv(a.T @ a), rtol=1e-8)


def test_an_unknown_one_segment_does_not_see_comes_from_the_other():
    """Segment 1 knows nothing of the gyro (zero information, NaN values): the combined
    gyro is segment 2's, the accelerometer the information-weighted mean."""
    r = _result()
    i1 = np.diag([4.0, 4, 4, 0, 0, 0])
    x1 = np.array([1.0, 1, 1, np.nan, np.nan, np.nan])
    i2 = np.diag([1.0, 1, 1, 9, 9, 9])
    x2 = np.array([2.0, 2, 2, 5, 5, 5])
    got = combine([SegmentEstimate(("bias_acc", "bias_gyro"), x1, i1, [1, 1, 1, 0, 0, 0], r),
                   SegmentEstimate(("bias_acc", "bias_gyro"), x2, i2, np.ones(6), r)])
    np.testing.assert_allclose(got.x, [1.2, 1.2, 1.2, 5, 5, 5], rtol=1e-12)
    np.testing.assert_allclose(got.sigma, [1 / np.sqrt(5)] * 3 + [1 / 3] * 3, rtol=1e-12)


def test_a_sequential_part_replaces_what_came_before():
    r = _result()
    a = SegmentEstimate(("bias_acc", "bias_gyro"), np.ones(6), np.eye(6), np.ones(6), r)
    b = SegmentEstimate(("bias_acc", "bias_gyro"), np.full(6, 3.0), 2 * np.eye(6), np.ones(6), r, sequential=True)
    got = combine([a, b])
    np.testing.assert_allclose(got.x, 3.0)
    np.testing.assert_allclose(got.covariance, 0.5 * np.eye(6))


def test_consistency_of_segments_adds_their_chi_square():
    from aligner.diagnostics.consistency import check

    e1 = check(1.0, 100, "residual_chi2_per_dof", "the noise", "fix it")
    e2 = check(2.0, 300, "residual_chi2_per_dof", "the noise", "fix it")
    got = combine_consistency([e1, e2], "fix it")
    assert got["dof"] == 400
    assert abs(got["statistic"] - 1.75) < 1e-12            # (100 * 1 + 300 * 2) / 400
    assert got["consistent"] is False
