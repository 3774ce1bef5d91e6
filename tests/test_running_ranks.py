"""The glitch screen's running medians and percentiles (aligner.records.running_ranks):
the compiled routine gives scipy.ndimage's median_filter / percentile_filter (mode
"mirror") bit for bit, and without a compiler the scipy path is taken with the same
answer. Order statistics pick one of the input values, so every comparison is exact
(array_equal), no tolerance."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from compiled_helpers import built_library
from scipy.ndimage import generic_filter, median_filter, percentile_filter, rank_filter

from aligner.records import glitches as G
from aligner.records import running_ranks as R

SAMPLE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ulog" / "sample.ulg"
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")


@pytest.fixture
def lib():
    return built_library(R)


def _scipy(x, size):
    """scipy's median and UPPER_PERCENTILE-th percentile, column by column."""
    med = np.column_stack([median_filter(x[:, i], size=size, mode="mirror") for i in range(x.shape[1])])
    up = np.column_stack([percentile_filter(x[:, i], G.UPPER_PERCENTILE, size=size, mode="mirror")
                          for i in range(x.shape[1])])
    return med, up


def _data(kind, n, rng):
    x = rng.normal(size=(n, 3))
    if kind == "ties":           # few distinct values: every window full of equal ones
        x = np.round(x * 2) / 2
    elif kind == "constant":     # a constant stretch longer than the window, and one column constant
        x[n // 5: n // 5 + 250] = 1.25
        x[:, 2] = -3.0
    elif kind == "abs":          # |e| as local_sigma filters it, with exact zeros
        x = np.abs(np.where(rng.random((n, 3)) < 0.3, 0.0, x))
    return x


@pytest.mark.parametrize("kind", ["random", "ties", "constant", "abs"])
@pytest.mark.parametrize("size", [2 * G.MEDIAN_HALF_WINDOW + 1, 2 * G.SCALE_HALF_WINDOW + 1, 8, 200])
def test_compiled_ranks_are_scipys_bit_for_bit(lib, kind, size):
    """Random values, ties, constant stretches, the screen's two window sizes (9, 201) and
    two even ones, at record lengths from the window's own (n == size) up; the two ranks in
    one pass, and the median alone."""
    rng = np.random.default_rng(size)
    ranks = [R.median_rank(size), R.percentile_rank(size, G.UPPER_PERCENTILE)]
    for n in (size, size + 1, size + 2, 2 * size + 3, 1000):
        x = _data(kind, n, rng)
        med, up = R.compiled_ranks(lib, x, size, ranks)
        ref_med, ref_up = _scipy(x, size)
        assert np.array_equal(med, ref_med), (kind, size, n)
        assert np.array_equal(up, ref_up), (kind, size, n)
        # the median alone: for size 9 the selection network's path (aligner_rank.c median9)
        assert np.array_equal(R.compiled_ranks(lib, x, size, [ranks[0]])[0], ref_med), (kind, size, n)


@pytest.mark.parametrize("size", [33, 34, 64, 97, 255])
def test_long_windows_give_scipys_ranks_at_every_rank(lib, size):
    """Windows longer than the sorted window's (aligner_rank.c SHORT_WINDOW = 32: the
    block algorithm), five ranks in one pass (the ends 0 and size - 1 among them), record
    lengths that end on, just after and inside a block, on noise, ties and |e|-like data."""
    rng = np.random.default_rng(1000 + size)
    ranks = [0, 1, size // 3, size - 2, size - 1]
    for n in (size, size + 1, 2 * size, 2 * size + 1, 3 * size - 1, 777):
        for kind in ("random", "ties", "abs"):
            x = _data(kind, n, rng)
            got = R.compiled_ranks(lib, x, size, ranks)
            for r, g in zip(ranks, got):
                ref = np.column_stack([rank_filter(x[:, i], r, size=size, mode="mirror") for i in range(3)])
                assert np.array_equal(g, ref), (size, n, kind, r)


@pytest.mark.parametrize("size", [33, 2 * G.SCALE_HALF_WINDOW + 1, 255])
def test_zero_stretches_give_scipys_ranks_to_the_bit(lib, size):
    """|e| of a stream held between updates: zero stretches shorter than, as long as and
    longer than a window, at the ends and inside, with zeros scattered between them
    (aligner_rank.c block_ranks writes +0.0 where a window holds more zeros than the
    highest rank and runs the block algorithm between); the bits compared, as no value is
    -0.0. A column with a -0.0 or a negative value takes the block algorithm whole: the
    values compared (0.0 == -0.0, either may be picked)."""
    rng = np.random.default_rng(2000 + size)
    ranks = [0, R.median_rank(size), R.percentile_rank(size, G.UPPER_PERCENTILE), size - 1]
    for n in (size, size + 1, 3 * size, 2000):
        for trial in range(6):
            x = np.abs(rng.normal(size=(n, 3)))
            x[rng.random((n, 3)) < 0.2 * trial] = 0.0
            for _ in range(4):
                a, length = int(rng.integers(0, n)), int(rng.choice([size - 1, size, size + 1, 3 * size]))
                x[a:a + length, int(rng.integers(0, 3))] = 0.0
            x[: size + 5, 0] = 0.0             # at the start, mirrored
            x[n - size - 5:, 1] = 0.0          # at the end
            for marked in (None, -0.0, -1.0):
                y = x.copy()
                if marked is not None:
                    y[int(rng.integers(0, n)), 2] = marked
                got = R.compiled_ranks(lib, y, size, ranks)
                for r, g in zip(ranks, got):
                    ref = np.column_stack([rank_filter(y[:, i], r, size=size, mode="mirror") for i in range(3)])
                    assert np.array_equal(g, ref), (size, n, trial, marked, r)
                    if marked is None:
                        assert np.array_equal(g.view(np.int64), ref.view(np.int64)), (size, n, trial, r)


def test_the_rank_rules_are_scipys():
    """percentile_rank and median_rank against scipy on a window of distinct values: the
    value at the window's centre is the rank-th smallest."""
    x = np.arange(401.0)[::-1].copy()
    for size in (9, 10, 200, 201):
        for p in (0, 10, 50, 90, 99.9, 100, -10):
            r = R.percentile_rank(size, p)
            assert x[200 - size // 2: 200 - size // 2 + size][::-1][r] == percentile_filter(x, p, size=size)[200]
        assert R.median_rank(size) == R.percentile_rank(size, 50) or size % 2 == 0
    assert R.percentile_rank(201, G.UPPER_PERCENTILE) == 180     # int(201 * 0.9) = int(180.9)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 8, 9, 10, 100, 150, 200])
def test_a_window_longer_than_the_record_folds_as_scipys_nd_filter(lib, n):
    """n < size: the mirrored index folded again (period 2(n-1)), as scipy's N-d filters
    (generic_filter) extend; scipy's 1-D rank filter is not the reference here (scipy 1.17
    reads outside the record: running_ranks refuses size > n for that reason)."""
    rng = np.random.default_rng(n)
    x = np.round(rng.normal(size=(n, 2)), 1)
    for size in (3, 4, 9, 10, 201):
        if size <= n:
            continue
        for r in sorted({0, 1, size // 2, R.percentile_rank(size, 90), size - 1}):
            got = R.compiled_ranks(lib, x, size, [r])[0]
            ref = np.column_stack([generic_filter(x[:, i], lambda w, r=r: np.sort(w)[r], size=size, mode="mirror")
                                   for i in range(2)])
            assert np.array_equal(got, ref), (n, size, r)
        with pytest.raises(ValueError, match="size <= N"):
            R.running_ranks(x, size, [0])


def test_bad_arguments_are_refused_by_the_c_routine(lib):
    import ctypes
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    x, out, w, iw = np.zeros(5), np.zeros(5), np.zeros(64), np.zeros(64, dtype=np.intc)
    ranks = (ctypes.c_long * 1)(3)       # rank 3 of a 3-sample window
    assert lib.aligner_running_ranks(5, 1, x.ctypes.data_as(dp), 3, 1, ranks, out.ctypes.data_as(dp),
                                     w.ctypes.data_as(dp), iw.ctypes.data_as(ip)) == -1
    assert lib.aligner_running_ranks(0, 1, x.ctypes.data_as(dp), 3, 0, ranks, out.ctypes.data_as(dp),
                                     w.ctypes.data_as(dp), iw.ctypes.data_as(ip)) == -1


def test_without_a_compiler_the_scipy_path_gives_the_same_answer(monkeypatch, tmp_path, lib):
    """$CC that does not exist (and an empty cache): library() is None, running_ranks takes
    scipy's filters, and the glitch screen's scores are the compiled ones exactly."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(3000, 3))
    x[1000] += 40.0                                   # a spike for the scores to find
    compiled = R.running_ranks(np.abs(x), 201, [100, 180])
    scores = G.scores(x, 1e-8)
    monkeypatch.setenv("CC", "no-such-compiler-for-aligner")
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path))
    R.forget_library()
    try:
        assert R.library() is None
        fallback = R.running_ranks(np.abs(x), 201, [100, 180])
        assert all(np.array_equal(a, b) for a, b in zip(compiled, fallback))
        assert np.array_equal(G.scores(x, 1e-8), scores) and scores[1000] > 20
    finally:
        R.forget_library()


def test_a_nan_takes_the_scipy_path(lib):
    """NaN is not ordered by <: the compiled window would lose its order, so such input
    goes to scipy (the screen's streams are NaN-free; this only keeps the two paths one)."""
    x = np.random.default_rng(3).normal(size=(50, 1))
    x[20] = np.nan
    got = R.running_ranks(x, 9, [4])[0]
    ref = median_filter(x[:, 0], size=9, mode="mirror")
    assert np.array_equal(got[:, 0], ref, equal_nan=True)


@pytest.mark.skipif(not SAMPLE.exists(), reason=f"PX4 sample log not found ({SAMPLE}; ../shared absent)")
def test_a_real_logs_columns_give_scipys_ranks(lib):
    """A PX4 log's IMU (sensor_combined): its gyro and accelerometer columns, their
    residuals and |residuals| as the screen filters them (quantised values: many ties)."""
    from aligner.io.ulog import read_imu

    imu = read_imu(SAMPLE)
    for d in (imu.w_ib_b_radps, imu.f_b_mps2):
        d = np.asarray(d, dtype=float)
        med9 = R.running_ranks(d, 9, [4])[0]
        assert np.array_equal(med9, np.column_stack([median_filter(d[:, i], size=9, mode="mirror")
                                                     for i in range(3)]))
        a = np.abs(d - med9)
        med, up = R.running_ranks(a, 201, [R.median_rank(201), R.percentile_rank(201, G.UPPER_PERCENTILE)])
        ref_med, ref_up = _scipy(a, 201)
        assert np.array_equal(med, ref_med) and np.array_equal(up, ref_up)


@pytest.mark.parametrize("nan", [False, True])
def test_column_ranks_are_running_ranks_of_the_transpose(lib, nan):
    """column_ranks reads one series per row (the screen's layout): the numbers
    running_ranks gives on the transpose, compiled and (with a NaN) by scipy's path."""
    x = _data("abs", 1000, np.random.default_rng(5))
    if nan:
        x[500, 1] = np.nan
    for size, ranks in ((9, [4]), (201, [100, 180])):
        got = R.column_ranks(np.ascontiguousarray(x.T), size, ranks)
        ref = R.running_ranks(x, size, ranks)
        assert got.shape == (len(ranks), 3, 1000)
        assert all(np.array_equal(g, r.T, equal_nan=True) for g, r in zip(got, ref))


@pytest.mark.parametrize("kind", ["random", "ties", "constant", "abs", "inf"])
def test_the_compiled_scores_are_numpys_bit_for_bit(lib, kind):
    """axis_scores by the compiled residual and scale (running_ranks.compiled_abs_residual,
    compiled_scale_scores) gives the numpy operations' numbers on the same ranks exactly,
    with a scalar and a per-axis floor, and from the screen's memo (the scale of an |e|
    met before, another floor); a burst of infinities (the running median infinite there:
    inf - inf, a NaN in |e|) takes the numpy path."""
    rng = np.random.default_rng(11)
    x = _data("random" if kind == "inf" else kind, 1500, rng) * 1e-3
    if kind == "inf":
        x[700:706, 1] = np.inf
    cols = np.ascontiguousarray(x.T)
    a = np.abs(cols - R.column_ranks(cols, 9, [4])[0])
    med, up = R.column_ranks(a, 201, [100, R.percentile_rank(201, G.UPPER_PERCENTILE)])
    assert (R.compiled_abs_residual(lib, cols, 9, 4) is None) == (kind == "inf")
    memo = G.ScreenMemo()
    for floor in (1e-6, np.array([1e-9, 2e-3, 1e-6])):
        fl = floor if np.ndim(floor) == 0 else floor[:, None]
        ref = a / np.maximum(np.maximum(1.4826 * med, up / 1.6449), fl)
        ref[:, :4] = ref[:, -4:] = 0.0
        for got in (G.axis_scores(x, floor), G.axis_scores(x.copy(), floor, memo)):
            assert np.array_equal(got, ref.T, equal_nan=True)
