"""The result's diagnostics' compiled loops (aligner.diagnostics.compiled,
c/aligner_diagnostics.c) against their numpy paths: the bias-instability pass's local-level
recursion (aligner.diagnostics.instability) and the Allan correction's lagged products
(aligner.diagnostics.consistency). The same operations in the same order, so the same
numbers bit for bit (the recursion's logarithms where numpy's float64 log is the C
library's: x86-64 below AVX-512, checked on the values themselves), and without a compiler
the numpy paths with the same answer."""
from __future__ import annotations

import math

import numpy as np
import pytest
from compiled_helpers import built_library

from aligner.diagnostics import compiled as L
from aligner.diagnostics import consistency as K
from aligner.diagnostics import instability as I


@pytest.fixture
def lib():
    return built_library(L)


def _series(rng, m: int, a: int, walk: float):
    """a series of m stretch estimates: white noise of per-stretch variances plus a walk of
    `walk` per sqrt(s), on uneven stretches; their grids as triad_fits makes them."""
    dur = rng.uniform(0.1, 0.5, size=(m, a))
    t = np.cumsum(dur, axis=0) - 0.5 * dur
    var = rng.uniform(0.5, 2.0, size=(m, a)) * 1e-6
    y = rng.normal(size=(m, a)) * np.sqrt(var) + walk * np.cumsum(rng.normal(size=(m, a)) * np.sqrt(dur), axis=0)
    # triad_fits's grids: 0, then 1e-6 .. 1e6 times the ratio of a walk of q^2 T = var
    scale = np.median(var, axis=0) / (t[-1] - t[0])
    grids = np.vstack([np.zeros(a), np.logspace(-6, 6, 241)[:, None] * scale])
    return y, var, np.diff(t, axis=0), dur, grids


def _log_is_libm(values) -> bool:
    v = np.asarray(values, dtype=float).ravel()
    return bool(np.array_equal(np.log(v), np.array([math.log(x) for x in v])))


@pytest.mark.parametrize("m, a, walk", [(256, 6, 0.0), (256, 6, 3e-3), (9, 1, 1e-2), (40, 3, 0.0)])
def test_compiled_recursion_is_numpys(lib, m, a, walk):
    """The sums of nu^2 / s bit for bit always (no log in them); the sums of log s and so the
    log-likelihood bit for bit where numpy's log is libm's, else within M ulps (one rounding
    of a log per stretch)."""
    rng = np.random.default_rng(m + a)
    y, var, dt, dur, grids = _series(rng, m, a, walk)
    ssq_c, logdet_c = L.recursion_sums(lib, y.T, var.T, dt.T, dur.T, grids.T)
    ssq_n, logdet_n = I.numpy_recursion_sums(y, var, dt, dur, grids)
    assert np.array_equal(ssq_c, ssq_n)
    ll_c, c_c = I.local_level_loglik(y, var, dt, dur, grids)
    ll_n, c_n = I.local_level_loglik(y, var, dt, dur, grids, compiled=False)
    assert np.array_equal(c_c, c_n)
    probe = var[1:, :1] + grids[None, :, 0] * dt[:, :1]                  # values like the recursion's s
    if _log_is_libm(probe):
        assert np.array_equal(logdet_c, logdet_n) and np.array_equal(ll_c, ll_n)
    else:
        assert np.allclose(logdet_c, logdet_n, rtol=m * np.finfo(float).eps, atol=0.0)


def test_one_series_and_the_triad_take_the_compiled_path_with_the_same_fits(lib):
    """random_walk_density and triad_fits (what aligner.estimate reports) give the same
    dicts with the routine and without it (compiled=False all the way down)."""
    rng = np.random.default_rng(11)
    y, var, dt, dur, _ = _series(rng, 200, 3, 2e-3)
    t = np.vstack([0.5 * dur[:1], 0.5 * dur[:1] + np.cumsum(dt, axis=0)])
    axes = [(t[:, i], dur[:, i], y[:, i], var[:, i]) for i in range(3)]
    got = I.triad_fits(axes)
    orig = I.local_level_loglik

    def numpy_only(*args, **kw):
        return orig(*args, **{**kw, "compiled": False})

    try:
        I.local_level_loglik = numpy_only
        ref = I.triad_fits(axes)
    finally:
        I.local_level_loglik = orig
    if _log_is_libm(var.ravel()):
        assert got == ref
    else:
        assert got[1]["q_cover"] == pytest.approx(ref[1]["q_cover"], rel=1e-12)


def test_bad_arguments_are_refused_by_the_c_routine(lib):
    import ctypes
    dp = ctypes.POINTER(ctypes.c_double)
    z = np.zeros(4)
    assert lib.aligner_local_level(0, 1, 1, *([z.ctypes.data_as(dp)] * 9)) == -1
    assert lib.aligner_local_level(2, -1, 1, *([z.ctypes.data_as(dp)] * 9)) == -1
    assert lib.aligner_lagged_sums(4, 1, 4, z.ctypes.data_as(dp), z.ctypes.data_as(dp)) == -1      # n <= lags
    assert lib.aligner_lagged_sums(4, 1, 0, z.ctypes.data_as(dp), z.ctypes.data_as(dp)) == -1
    with pytest.raises(ValueError, match="do not match"):
        L.recursion_sums(lib, np.zeros((2, 5)), np.ones((2, 5)), np.ones((2, 3)), np.ones((2, 5)), np.ones((2, 4)))


@pytest.mark.parametrize("n", [25, 26, 1000, 6001])
def test_compiled_lagged_sums_are_numpys(lib, n):
    """The Allan correction's 24 lagged means, compiled and in numpy's chunks, are the
    per-lag np.mean(d[:-k] * d[k:], axis=0) bit for bit (sums of products only, no
    function of the library's), from the shortest record allowed up."""
    rng = np.random.default_rng(n)
    lags = 3 * K.CORRELATION_LAGS
    d = rng.normal(size=(n, 6)) * np.array([1e-9, 1e-3, 1.0, 1e3, 1e7, 1.0])
    d[:, 5] = np.cumsum(d[:, 5])
    d -= d.mean(axis=0)
    ref = np.array([np.mean(d[:-k] * d[k:], axis=0) for k in range(1, lags + 1)])
    assert np.array_equal(K.lagged_means(d, lags), ref)
    assert np.array_equal(K.lagged_means(d, lags, compiled=False), ref)
    assert np.array_equal(L.lagged_sums(lib, d, lags) / (n - np.arange(1, lags + 1))[:, None], ref)


def test_without_a_compiler_the_numpy_path_gives_the_same_answer(monkeypatch, tmp_path, lib):
    """$CC that does not exist (and an empty cache): library() is None, local_level_loglik
    runs its numpy recursion and lagged_means its numpy chunks, with the compiled numbers."""
    rng = np.random.default_rng(5)
    y, var, dt, dur, grids = _series(rng, 64, 2, 1e-3)
    compiled = I.local_level_loglik(y, var, dt, dur, grids)
    d = rng.normal(size=(500, 3))
    lagged = K.lagged_means(d, 24)
    monkeypatch.setenv("CC", "no-such-compiler-for-aligner")
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path))
    L.forget_library()
    try:
        assert L.library() is None
        fallback = I.local_level_loglik(y, var, dt, dur, grids)
        assert np.array_equal(K.lagged_means(d, 24), lagged)
        assert np.array_equal(fallback[1], compiled[1])
        if _log_is_libm(var.ravel()):
            assert np.array_equal(fallback[0], compiled[0])
        else:   # one rounding of a log per stretch
            assert np.allclose(fallback[0], compiled[0], rtol=64 * np.finfo(float).eps, atol=0.0)
    finally:
        L.forget_library()
