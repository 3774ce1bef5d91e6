"""The glitch screen's compiled resampling (aligner.records.glitch_rates interp3, step_means
through c/aligner_glitch_scores.c) against its numpy path, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.records import glitch_rates, running_ranks
from tests.compiled_helpers import built_library


def _same(a, b):
    """Equal to the bit, signed zeros and NaNs included."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.array_equal(a.view(np.int64), b.view(np.int64))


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
    _same(glitch_rates.interp3(t_to, t_from, x), glitch_rates.interp3(t_to, t_from, x, compiled=False))
    two = slice(0, 2)
    _same(glitch_rates.interp3(t_to, t_from[two], x[two]),
          glitch_rates.interp3(t_to, t_from[two], x[two], compiled=False))


def test_interp3_nonfinite_values_are_numpy():
    built_library(running_ranks)
    t_from = np.arange(10.0)
    x = np.arange(30.0).reshape(10, 3)
    x[3, 0], x[5, 1], x[6, 1], x[8, 2] = np.inf, np.nan, np.nan, -np.inf
    t_to = np.linspace(-1.0, 10.0, 45)
    with np.errstate(invalid="ignore"):     # inf - inf in numpy's extrapolation
        _same(glitch_rates.interp3(t_to, t_from, x), glitch_rates.interp3(t_to, t_from, x, compiled=False))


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
