"""aligner.core.samples: converting IMU samples by their meaning, one rule at the record's ends.

Exactness checks use polynomials, for which the formulas' truncation error is zero
(order 2: exact for linear signals; order 4: exact for cubics inside): the tolerances are
float64 rounding of O(1) values (1e-12). The end-of-record rule (a linearly extrapolated
cell) is checked by its order: the end error of a quadratic signal falls 4x per halving
of the step (O(h^2)); copying the last sample would fall only 2x (O(h)).
"""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core.samples import at_epochs, at_midpoints, derivative


def _means(p, t, samples):
    """Exact interval means of the polynomial p over each sample's interval."""
    P = p.integ()
    h = t[1] - t[0]
    if samples == "mean-prev":
        return (P(t) - P(t - h)) / h
    return (P(t + h) - P(t)) / h


@pytest.mark.parametrize("samples", ["mean-prev", "mean-next"])
@pytest.mark.parametrize("order", [2, 4])
def test_linear_signals_are_exact_at_every_epoch_including_the_ends(samples, order):
    t = np.linspace(0.0, 1.0, 21)
    p = np.polynomial.Polynomial([0.3, -2.0])
    got = at_epochs(_means(p, t, samples), samples, order=order)
    np.testing.assert_allclose(got, p(t), atol=1e-12)


@pytest.mark.parametrize("samples", ["mean-prev", "mean-next"])
def test_order_4_is_exact_for_cubics_inside(samples):
    t = np.linspace(0.0, 1.0, 41)
    p = np.polynomial.Polynomial([0.1, 1.0, -3.0, 2.0])
    got = at_epochs(_means(p, t, samples), samples, order=4)
    np.testing.assert_allclose(got[2:-2], p(t)[2:-2], atol=1e-12)


@pytest.mark.parametrize("samples", ["mean-prev", "mean-next"])
def test_the_open_end_is_second_order(samples):
    p = np.polynomial.Polynomial([0.0, 0.0, 1.0])
    errs = []
    for n in (11, 21, 41):
        t = np.linspace(0.0, 1.0, n)
        got = at_epochs(_means(p, t, samples), samples)
        end = -1 if samples == "mean-prev" else 0
        errs.append(abs(got[end] - p(t[end])))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=1e-6)      # O(h^2): exactly h^2 for x^2


def test_instant_samples_pass_through_and_midpoints_average():
    x = np.arange(6.0)[:, None] * np.ones((1, 3))
    assert at_epochs(x, "instant") is x
    np.testing.assert_allclose(at_midpoints(x, "instant"), x[:-1] + 0.5)
    np.testing.assert_allclose(at_midpoints(x, "instant", order=4), x[:-1] + 0.5, atol=1e-12)
    np.testing.assert_array_equal(at_midpoints(x, "mean-prev"), x[1:])
    np.testing.assert_array_equal(at_midpoints(x, "mean-next"), x[:-1])
    with pytest.raises(ValueError, match="imu samples must be one of"):
        at_epochs(x, "mean")


def test_derivative_is_exact_for_quartics_inside_and_quadratics_at_the_ends():
    t = np.linspace(0.0, 2.0, 41)
    h = t[1] - t[0]
    q4 = np.polynomial.Polynomial([1.0, -1.0, 0.5, 0.25, -0.1])
    np.testing.assert_allclose(derivative(q4(t), h)[2:-2], q4.deriv()(t)[2:-2], atol=1e-10)
    q2 = np.polynomial.Polynomial([1.0, -1.0, 0.5])
    np.testing.assert_allclose(derivative(q2(t), h), q2.deriv()(t), atol=1e-10)


def _jittered(h, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 2.0, h)
    return t + rng.uniform(-0.1, 0.1, len(t)) * h      # +-10 % of the step


def _errors_on_jittered_grid(h):
    """Max errors of derivative_t, at_epochs and at_midpoints (mean-prev and instant) on
    sin(3 t) sampled with +-10 % jitter, away from the two end nodes."""
    from aligner.core.samples import at_epochs, at_midpoints, derivative_t

    t = _jittered(h)
    f = np.sin(3 * t)
    prev = np.concatenate([[t[0] - (t[1] - t[0])], t[:-1]])
    mean_prev = (np.cos(3 * prev) - np.cos(3 * t)) / (3 * (t - prev))
    mid = 0.5 * (t[1:] + t[:-1])
    inner = slice(2, -2)
    return np.array([
        np.max(np.abs(derivative_t(t, f) - 3 * np.cos(3 * t))[inner]),
        np.max(np.abs(at_epochs(mean_prev, "mean-prev", order=4, t_s=t) - f)[inner]),
        np.max(np.abs(at_midpoints(mean_prev, "mean-prev", order=4, t_s=t) - np.sin(3 * mid))[inner]),
        np.max(np.abs(at_midpoints(f, "instant", order=4, t_s=t) - np.sin(3 * mid))[inner]),
    ])


def test_conversions_on_a_jittered_grid_keep_their_order():
    """Halving the step divides the errors by 2^p: derivative, values at the epochs and
    instant midpoints are 4th order (16x), interval-mean midpoints 3rd order (8x; the
    cubic's derivative is 4th order only on a symmetric stencil). Bounds: the order
    minus 1 in log2, for the jitter's irregular error constants."""
    e1, e2 = _errors_on_jittered_grid(0.01), _errors_on_jittered_grid(0.005)
    slopes = np.log2(e1 / e2)
    assert slopes[0] > 3.0 and slopes[1] > 3.0 and slopes[3] > 3.0, slopes
    assert slopes[2] > 2.0, slopes


def test_nonuniform_paths_match_the_uniform_formulas_on_a_uniform_grid():
    """On a uniform grid the general (Lagrange) reconstruction and the uniform formulas
    are the same polynomials: equal to float rounding (1e-12 of values of order 1 over
    steps of 0.01)."""
    from aligner.core.samples import _at_epochs_t, _at_midpoints_t, derivative, derivative_t

    t = np.arange(0.0, 1.0, 0.01)
    x = np.sin(3 * t)[:, None] * np.ones((1, 3))
    np.testing.assert_allclose(derivative_t(t, x)[2:-2], derivative(x, 0.01)[2:-2], atol=1e-9)
    for s in ("mean-prev", "mean-next"):
        np.testing.assert_allclose(_at_epochs_t(t, x, s, "extrapolate")[2:-2], at_epochs(x, s, order=4)[2:-2],
                                   atol=1e-12)
        np.testing.assert_allclose(_at_midpoints_t(t, x, s)[1:-1], at_midpoints(x, s, order=4)[1:-1], atol=1e-12)
    np.testing.assert_allclose(_at_midpoints_t(t, x, "instant")[1:-1], at_midpoints(x, "instant", order=4)[1:-1],
                               atol=1e-12)
