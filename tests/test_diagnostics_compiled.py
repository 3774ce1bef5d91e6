"""The result's diagnostics' compiled loops (aligner.diagnostics.compiled,
c/aligner_diagnostics.c) against their numpy paths: the bias-instability pass's local-level
recursion (aligner.diagnostics.instability) and the Allan correction's lagged products
(aligner.diagnostics.consistency). The same operations in the same order, so the same
numbers bit for bit (the recursion's one logarithm per ratio where numpy's float64 log is
the C library's: x86-64 below AVX-512, checked on values like them), its sum of logarithms
against the logarithms added exactly, and without a compiler the numpy paths with the same
answer."""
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


@pytest.mark.parametrize("m, a, walk, odd", [(256, 6, 0.0, False), (256, 6, 3e-3, True), (9, 1, 1e-2, False),
                                             (40, 3, 0.0, True), (1100, 2, 1e-3, True)])
def test_compiled_recursion_is_numpys(lib, m, a, walk, odd):
    """The sums of nu^2 / s and of log s (one logarithm of a product of fractions per ratio)
    bit for bit where numpy's log is libm's, else the one log's rounding apart; an odd
    number of ratios (the C loops' two at a time and their last) and more stretches than a
    renormalisation of the product (1100 > 2 x 512) too."""
    rng = np.random.default_rng(m + a)
    y, var, dt, dur, grids = _series(rng, m, a, walk)
    if odd:
        grids = grids[:-1]
    ssq_c, logdet_c = L.recursion_sums(lib, y.T, var.T, dt.T, dur.T, grids.T)
    ssq_n, logdet_n = I.numpy_recursion_sums(y, var, dt, dur, grids)
    assert np.array_equal(ssq_c, ssq_n)
    ll_c, c_c = I.local_level_loglik(y, var, dt, dur, grids)
    ll_n, c_n = I.local_level_loglik(y, var, dt, dur, grids, compiled=False)
    assert np.array_equal(c_c, c_n)
    fractions = np.cumprod(np.frexp(var[1:, :1] + grids[None, :, 0] * dt[:, :1])[0], axis=0)  # like the products
    if _log_is_libm(fractions):
        assert np.array_equal(logdet_c, logdet_n) and np.array_equal(ll_c, ll_n)
    else:
        # one log of a product >= 2^-512 (|log| <= 355) one ulp apart
        assert np.allclose(logdet_c, logdet_n, rtol=0.0, atol=2 * np.spacing(355.0))


def _sum_of_logs(y, var, dt, dur, r):
    """The recursion's sum of log s for one series and ratio, in Python floats: the s values
    by the recursion's operations, their logarithms added exactly (math.fsum)."""
    x, p, logs = y[0], var[0] + r * dur[0] / 12.0, []
    for j in range(1, len(y)):
        p = p + r * dt[j - 1]
        s = p + var[j] + r * dur[j] / 12.0
        logs.append(math.log(s))
        g = p / s
        x, p = x + g * (y[j] - x), (1.0 - g) * p
    return math.fsum(logs), max(abs(v) for v in logs)


@pytest.mark.parametrize("m, scale", [(256, 1e-10), (1100, 1e-300), (1100, 1e280), (3, 1.0)])
def test_the_product_of_fractions_is_the_sum_of_logarithms(lib, m, scale):
    """The sum of log s as e ln 2 + log(product of fractions) matches the logarithms added
    exactly, on variances whose product would underflow or overflow (1e-300 or 1e280
    over 1100 stretches: the fractions and exponents kept apart, the product renormalised).
    Bound: the product's m - 1 roundings (relative eps/2 each, so (m - 1) eps/2 in its log),
    the libm logarithms of the reference (half an ulp of each, at most eps |log s| each)
    and the few roundings of e ln 2 + log(...) (4 ulps of the result)."""
    rng = np.random.default_rng(m)
    y, var, dt, dur, grids = _series(rng, m, 1, 1e-3)
    var = var * (scale / 1e-6)
    y = y * math.sqrt(scale / 1e-6)
    grids = grids * (scale / 1e-6)
    _, logdet_c = L.recursion_sums(lib, y.T, var.T, dt.T, dur.T, grids.T)
    _, logdet_n = I.numpy_recursion_sums(y, var, dt, dur, grids)
    eps = np.finfo(float).eps
    for i in (0, 60, 120, 241):
        ref, big = _sum_of_logs(y[:, 0], var[:, 0], dt[:, 0], dur[:, 0], grids[i, 0])
        bound = (m - 1) * eps * (0.5 + big) + 4 * np.spacing(abs(ref))
        assert abs(logdet_c[0, i] - ref) <= bound
        assert abs(logdet_n[0, i] - ref) <= bound


def test_zero_negative_and_nan_s_give_the_logarithms_of_the_sum(lib):
    """Series with a zero s (zero variances and times on the ratio 0), a negative one, a NaN
    y: the C routine's exact path (frexp) for such series gives numpy's numbers, and those
    are what adding the logarithms gives (NaN, infinite or finite as the recursion carries
    them: a zero s gives a 0/0 gain, a negative one a NaN log); the other series of the
    call stay on the fast path with finite sums."""
    rng = np.random.default_rng(2)
    y, var, dt, dur, grids = _series(rng, 30, 4, 0.0)
    var[:, 1] = 0.0
    dt[:, 1] = 0.0
    var[7, 2] = -1.0
    y[9, 3] = np.nan
    ssq_c, logdet_c = L.recursion_sums(lib, y.T, var.T, dt.T, dur.T, grids.T)
    with np.errstate(all="ignore"):
        ssq_n, logdet_n = I.numpy_recursion_sums(y, var, dt, dur, grids)
    assert np.array_equal(ssq_c, ssq_n, equal_nan=True)
    assert np.array_equal(logdet_c, logdet_n, equal_nan=True)
    for col in (1, 2, 3):
        for i in (0, 1, 241):
            with np.errstate(all="ignore"):
                x, p, total = y[0, col], var[0, col] + grids[i, col] * dur[0, col] / 12.0, 0.0
                for j in range(1, len(y)):
                    p = p + grids[i, col] * dt[j - 1, col]
                    sj = p + var[j, col] + grids[i, col] * dur[j, col] / 12.0
                    total += np.log(sj)
                    g = p / sj
                    x, p = x + g * (y[j, col] - x), (1.0 - g) * p
            got = logdet_c[col, i]
            assert (np.isnan(got), np.isinf(got)) == (np.isnan(total), np.isinf(total))
            if np.isfinite(total):
                assert got == pytest.approx(total, rel=1e-13, abs=0.0)   # roundings of 30 logs
    assert np.isnan(logdet_c[1, 0]) and np.isnan(logdet_c[2, 0])
    assert np.isfinite(logdet_c[0]).all()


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
    u = np.zeros(4, dtype=np.uint64)
    up = ctypes.POINTER(ctypes.c_uint64)
    assert lib.aligner_local_level(0, 1, 1, *([z.ctypes.data_as(dp)] * 11), *([u.ctypes.data_as(up)] * 2)) == -1
    assert lib.aligner_local_level(2, -1, 1, *([z.ctypes.data_as(dp)] * 11), *([u.ctypes.data_as(up)] * 2)) == -1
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
