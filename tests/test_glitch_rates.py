"""The glitch screen's compiled resampling (aligner.records.glitch_rates interp3, step_means,
matmul3 and glitch_stats quantum, median_norm through c/aligner_glitch_scores.c)
against their numpy paths, bit for bit (the interpolation on numpy 2.4, whose numpy.interp
it copies: SAME_INTERP)."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.records import glitch_rates, glitch_stats, running_ranks
from tests.compiled_helpers import built_library


def _same(a, b):
    """Equal to the bit, signed zeros and NaNs included."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.array_equal(a.view(np.int64), b.view(np.int64))


#: numpy.interp's arithmetic, which the compiled interpolation copies (slope * (x - xp[j]) +
#: fp[j] with its special cases), checked to the bit on numpy 2.4; numpy does not promise
#: it, so on another numpy the two are held to 4 ulp of their size (the rounding of a
#: product and a sum, twice over), NaNs and infinities in the same places
SAME_INTERP = np.__version__.startswith("2.4.")


def _same_interp(a, b):
    """_same on numpy 2.4, else within 4 ulp (SAME_INTERP)."""
    if SAME_INTERP:
        _same(a, b)
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=4 * np.finfo(float).eps, atol=0.0, equal_nan=True)


def _times(rng, n, jitter=0.3):
    return np.cumsum(0.01 * (1.0 + jitter * rng.uniform(-1, 1, n))) + rng.uniform(-1, 1)


@pytest.mark.parametrize("seed", range(6))
def test_interp3_compiled_is_numpy(seed):
    built_library(running_ranks)
    rng = np.random.default_rng(seed)
    t_from = _times(rng, 500)
    x = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-8, 3, size=3)
    x[rng.integers(0, 500, 20)] = 0.0
    x[rng.integers(0, 500, 20)] = -0.0
    # sorted and unsorted targets, beyond both ends, on the samples themselves, repeated
    t_to = np.concatenate([np.sort(rng.uniform(t_from[0] - 0.2, t_from[-1] + 0.2, 700)), t_from[::7],
                           rng.uniform(t_from[0] - 0.2, t_from[-1] + 0.2, 300), [t_from[0], t_from[-1], t_from[-1]]])
    _same_interp(glitch_rates.interp3(t_to, t_from, x), glitch_rates.interp3(t_to, t_from, x, compiled=False))
    two = slice(0, 2)
    _same_interp(glitch_rates.interp3(t_to, t_from[two], x[two]),
          glitch_rates.interp3(t_to, t_from[two], x[two], compiled=False))


def test_interp3_nonfinite_values_are_numpy():
    built_library(running_ranks)
    t_from = np.arange(10.0)
    x = np.arange(30.0).reshape(10, 3)
    x[3, 0], x[5, 1], x[6, 1], x[8, 2] = np.inf, np.nan, np.nan, -np.inf
    t_to = np.linspace(-1.0, 10.0, 45)
    with np.errstate(invalid="ignore"):     # inf - inf in numpy's extrapolation
        _same_interp(glitch_rates.interp3(t_to, t_from, x), glitch_rates.interp3(t_to, t_from, x, compiled=False))


@pytest.mark.parametrize("seed", range(6))
def test_step_means_compiled_is_numpy(seed):
    built_library(running_ranks)
    rng = np.random.default_rng(seed)
    t_from = _times(rng, 800)
    x = rng.normal(size=(800, 3)) * 10.0 ** rng.integers(-8, 3, size=3)
    x[:5] = -0.0                          # the integral's first terms -0.0: numpy.cumsum keeps them
    # navigation steps slower than the IMU, starting before and ending after its span
    t_steps = np.sort(rng.uniform(t_from[0] - 0.1, t_from[-1] + 0.1, 150))
    _same(glitch_rates.step_means(t_steps, t_from, x), glitch_rates.step_means(t_steps, t_from, x, compiled=False))
    # the same epochs (the usual record: navigation and IMU at one rate)
    _same(glitch_rates.step_means(t_from, t_from, x), glitch_rates.step_means(t_from, t_from, x, compiled=False))


@pytest.mark.parametrize("seed", range(4))
def test_matmul3_compiled_is_numpy(seed):
    built_library(running_ranks)
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, 3000, 3, 3)) * 10.0 ** rng.integers(-5, 5, size=(2, 3000, 1, 1))
    a[::17, 1], b[::13, :, 2] = -0.0, 0.0
    got = glitch_rates.matmul3(a, b)
    _same(got, glitch_rates.matmul3(a, b, compiled=False))
    _same(got, np.einsum("kij,kjl->kil", a, b))


@pytest.mark.parametrize("seed", range(3))
def test_transposed_matvec3_compiled_is_its_numpy_sums(seed):
    """transposed_matvec3 compiled against its numpy sums (from 0.0, j in order) bit for bit
    on a million products of every scale, with signed zeros (0.0 + a product: a -0.0 sum
    comes out +0.0), and against einsum to rounding in whatever order einsum sums: three
    products and two additions are each within 3 u (u = eps / 2) of the exact sum, in units
    of the products' magnitudes summed, so two orders differ by at most 3 eps of that;
    held to 4 eps."""
    built_library(running_ranks)
    rng = np.random.default_rng(seed)
    n = 120_000
    a = rng.normal(size=(n, 3, 3)) * 10.0 ** rng.integers(-5, 5, size=(n, 1, 1))
    b = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-5, 5, size=(n, 1))
    a[::17, 1], b[::13, 2] = -0.0, 0.0
    a[::11] *= -1.0
    b[::29] = -0.0
    got = glitch_rates.transposed_matvec3(a, b)
    _same(got, glitch_rates.transposed_matvec3(a, b, compiled=False))
    size = np.einsum("kji,kj->ki", np.abs(a), np.abs(b))
    assert np.all(np.abs(got - np.einsum("kji,kj->ki", a, b)) <= 4 * np.finfo(float).eps * size)


def _quantised(rng, n):
    """Columns: noise in a quantum of 1e-3; a value held, with steps of 1 and rounding-level
    ones (below 1e-9 of the largest: quantum's median path); a ramp of rounding-level jitter."""
    q = np.round(rng.normal(size=n) * 20) * 1e-3
    held = 2.5 + np.cumsum(np.arange(n) % 50 == 0) + (np.arange(n) % 30 == 0) * 1e-13
    ramp = np.cumsum(np.full(n, 0.1)) + rng.normal(size=n) * 1e-14
    return np.column_stack([q, held, ramp])


@pytest.mark.parametrize("seed", range(4))
def test_quantum_and_median_norm_compiled_are_numpy(seed):
    built_library(running_ranks)
    rng = np.random.default_rng(seed)
    for x in (rng.normal(size=(1001, 3)), rng.normal(size=(1000, 3)) * 1e-6, _quantised(rng, 777),
              np.zeros((5, 3)), rng.normal(size=(2, 3)), rng.normal(size=(1, 3))):
        _same(glitch_stats.quantum(x), glitch_stats.quantum(x, compiled=False))
        _same(glitch_stats.median_norm(x), glitch_stats.median_norm(x, compiled=False))
    x = rng.normal(size=(50, 3))
    x[7, 1] = np.nan                        # NaN: numpy's answers (the compiled quantum hands it over)
    _same(glitch_stats.quantum(x), glitch_stats.quantum(x, compiled=False))
    assert np.isnan(glitch_stats.median_norm(x)) and np.isnan(glitch_stats.median_norm(x, compiled=False))
    # ties: many equal norms around the middle
    x = np.repeat(rng.normal(size=(5, 3)), 40, axis=0)
    rng.shuffle(x)
    _same(glitch_stats.median_norm(x), glitch_stats.median_norm(x, compiled=False))


def test_interpolation_onto_the_same_times_is_the_values_themselves():
    """interp3 and interp_columns onto the very times they interpolate from give x bit for
    bit (numpy.interp's and the compiled rule at a knot: infinities, NaNs and signed zeros
    in x kept), the fast path's answer being what both paths give; repeated times or a NaN
    time take the paths as before."""
    built_library(running_ranks)
    rng = np.random.default_rng(9)
    t = np.cumsum(rng.uniform(0.001, 0.02, 3000))
    x = rng.normal(size=(3000, 3)) * 10.0 ** rng.integers(-200, 200, size=(3000, 1))
    x[::7, 0], x[::11, 1], x[5, 2], x[9, 1] = -0.0, 0.0, np.inf, np.nan
    for got in (glitch_rates.interp3(t, t.copy(), x), glitch_rates.interp_columns(t, t.copy(), x)):
        _same(got, x)
    slow = np.column_stack([np.interp(t, t, x[:, j]) for j in range(3)])
    _same(slow, x)
    r = t.copy()
    r[100] = r[99]                      # a repeated time: not the fast path
    assert not glitch_rates.same_times(r, r.copy())
    _same(glitch_rates.interp_columns(r, r.copy(), x), np.column_stack([np.interp(r, r, x[:, j]) for j in range(3)]))


@pytest.mark.parametrize("seed", range(3))
def test_quantum_median_case_compiled_is_numpy(seed):
    """The compiled quantum's median case (rounding-level steps below 1e-9 of the largest)
    against numpy's path on held series of odd and even counts of nonzero steps."""
    built_library(running_ranks)
    rng = np.random.default_rng(seed)
    for n in (50, 51, 400, 1001):
        x = np.repeat(rng.normal(size=(n // 4 + 1, 3)) * 10.0, 4, axis=0)[:n]
        x += (rng.uniform(size=(n, 3)) < 0.1) * 1e-13 * rng.normal(size=(n, 3))
        x[rng.integers(0, n, 3), 1] += rng.normal(size=3) * 1e-16
        _same(glitch_stats.quantum(x), glitch_stats.quantum(x, compiled=False))
