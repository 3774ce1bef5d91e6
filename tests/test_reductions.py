"""aligner.core.reductions against numpy's sums, means and standard deviations along the
first axis and its cluster means: every shape and layout (the few columns einsum takes, the
others numpy itself), to the bound of a sum in another order of additions, so that a numpy
whose einsum orders its additions otherwise does not fail the suite, and to the bit on
numpy 2.4, where both add the rows in order."""
from __future__ import annotations

import numpy as np

from aligner.core.reductions import cluster_means, column_means, column_stds, column_sums

EPS = np.finfo(float).eps
SAME_ORDER = np.__version__.startswith("2.4.")


def _arrays(rng, count: int):
    """count arrays (n, k): 1 to 8 columns, C and Fortran order and a strided view,
    magnitudes 1e-10 to 1e7 with an offset, from one row up."""
    for t in range(count):
        k, n = 1 + t % 8, int(rng.integers(1, 5000))
        a = rng.normal(size=(n, k)) * 10.0 ** rng.integers(-10, 8) + rng.normal(size=k) * 10.0 ** rng.integers(-3, 4)
        yield (a, np.asfortranarray(a), np.repeat(a, 2, axis=0)[::2])[t % 3]


def test_column_sums_means_and_stds_are_numpys():
    """Within 2 n eps of the sum of |terms| (of the mean of squares for the variance),
    the same bits where einsum adds as numpy does."""
    rng = np.random.default_rng(12)
    for a in _arrays(rng, 90):
        n = len(a)
        bound = 2 * n * EPS * np.sum(np.abs(a), axis=0)
        assert np.all(np.abs(column_sums(a) - np.sum(a, axis=0)) <= bound)
        assert np.all(np.abs(column_means(a) - np.mean(a, axis=0)) <= bound / n)
        assert np.all(np.abs(column_stds(a) ** 2 - np.std(a, axis=0) ** 2) <= 4 * n * EPS * np.mean(a * a, axis=0))
        if SAME_ORDER:
            assert np.array_equal(column_sums(a), np.sum(a, axis=0))
            assert np.array_equal(column_means(a), np.mean(a, axis=0))
            assert np.array_equal(column_stds(a), np.std(a, axis=0))


def test_cluster_means_are_numpys():
    """cluster_means against the reshape's mean along axis 1, clusters of 1 row up, the
    rows past the last whole cluster left out."""
    rng = np.random.default_rng(13)
    for a in _arrays(rng, 60):
        size = int(rng.integers(1, 40))
        nb = len(a) // size
        if nb == 0:
            continue
        ref = a[: nb * size].reshape(nb, size, -1).mean(axis=1)
        got = cluster_means(a, nb, size)
        r = np.abs(a[: nb * size]).reshape(nb, size, -1)
        assert got.shape == ref.shape
        assert np.all(np.abs(got - ref) <= 2 * size * EPS * r.mean(axis=1))
        if SAME_ORDER:
            assert np.array_equal(got, ref)


def test_median_step_is_numpys_median_of_the_steps_and_kept_only_for_the_same_bits():
    """median_step_s: numpy.median(numpy.diff(t)) for the series given, again for a copy of
    it (taken from the kept ones), and each other series' own."""
    from aligner.core.reductions import median_step_s
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.009, 0.011, 5001))
    assert median_step_s(t) == float(np.median(np.diff(t)))
    assert median_step_s(t.copy()) == float(np.median(np.diff(t)))
    u = t + 1e-7 * np.arange(t.size)     # every step 1e-7 s longer: the median too
    assert median_step_s(u) == float(np.median(np.diff(u))) != float(np.median(np.diff(t)))
    assert median_step_s(t[::2]) == float(np.median(np.diff(t[::2])))
    assert median_step_s(t) == float(np.median(np.diff(t)))
    from aligner.core import reductions
    long = np.cumsum(rng.uniform(0.009, 0.011, reductions.STEPS_MAX_SAMPLES + 1))     # longer than those kept
    assert median_step_s(long) == float(np.median(np.diff(long)))
