"""The Python Kalman filter's step loop (aligner.estimators.kalman.steps): the compiled loop
(c/aligner_filter_steps.c) against the numpy one, block by block and through the whole
filter, and the numpy path taken (and said) where the library cannot be built.

The compiled sums are not BLAS's and L^-1 is a triangular solve where numpy inverts by LU,
so the two agree to rounding, not to the bit; each tolerance below says why it is what it is."""
from __future__ import annotations

import math
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest
from compiled_helpers import built_library

import aligner
from aligner.core import cbuild
from aligner.estimators.kalman import steps as K
from aligner.estimators.kalman.method import kalman_align
from aligner.estimators.kalman.model import series_discretise
from aligner.sim.simulator import simulate


@pytest.fixture
def lib():
    return built_library(K)


def _block(rng, n, m, k, every):
    """A block of k steps of a well-conditioned filter: Phi near the identity, Qd and P
    symmetric positive definite, an update every `every` steps."""
    phi = np.eye(n) + 0.05 * rng.normal(size=(k, n, n))
    g = 0.01 * rng.normal(size=(k, n, n))
    qd = g @ np.swapaxes(g, 1, 2)
    a = rng.normal(size=(n, n))
    p = a @ a.T / n + np.eye(n)
    update = np.zeros(k, dtype=bool)
    update[every - 1::every] = True
    u = int(update.sum())
    h = rng.normal(size=(u, m, n))
    z = rng.normal(size=(u, m))
    r = rng.uniform(0.1, 1.0, size=m)
    return rng.normal(size=n), p, phi, qd, update, h, z, r


@pytest.mark.parametrize("n, m", [(15, 3), (15, 6), (21, 9), (39, 6), (1, 1)])
def test_compiled_steps_agree_with_numpy_to_rounding(lib, n, m):
    """Every output of a block of 100 steps, 10 updates: the state, P, the rows after
    each update, the NIS and the whitened innovations. These blocks are well conditioned
    (P's eigenvalues within ~1e2 of each other, S's too), so the rounding of the two
    orders of summation, ~n eps per product, grows over the 100 steps to at most ~1e-13
    relative; 1e-11 leaves a hundredfold margin and still fails on any wrong term."""
    rng = np.random.default_rng(1000 * n + m)
    args = _block(rng, n, m, 100, 10)
    got = K.compiled_steps(lib, *args)
    want = K.numpy_steps(*args)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=1e-11, atol=1e-11 * float(np.max(np.abs(w))))
    # the inputs are not changed
    x0, p0 = _block(np.random.default_rng(1000 * n + m), n, m, 100, 10)[:2]
    np.testing.assert_array_equal(args[0], x0)
    np.testing.assert_array_equal(args[1], p0)


@pytest.mark.parametrize("n, w", [(15, 15), (21, 15), (39, 15), (1, 1)])
def test_compiled_series_agrees_with_numpy_to_rounding(lib, n, w):
    """Phi, Qd of 50 steps of a sparse F (half its entries zero, as the model's) and G:
    each entry a sum of at most n products of numbers of one magnitude, so the two
    orders of summation differ by a few eps of the largest term; 1e-13 of each array's
    largest entry (the zeros of F must stay zeros in Phi's sums: absolute, not relative)."""
    rng = np.random.default_rng(n + 100 * w)
    f = rng.normal(size=(50, n, n)) * (rng.random((50, n, n)) < 0.5)
    g = rng.normal(size=(50, n, w)) * (rng.random((50, n, w)) < 0.3)
    q = rng.uniform(0.0, 2.0, size=w)
    dt = rng.uniform(0.005, 0.02, size=50)
    got, want = K.compiled_series(lib, f, g, q, dt), series_discretise(f, g, q, dt)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * float(np.max(np.abs(b))))
    assert K.compiled_arithmetic(compiled=False) is None
    assert lib.aligner_filter_series(40, 3, 0, *([None] * 7)) == -1       # sizes outside the compiled one's


@pytest.mark.parametrize("options", [{}, {"estimate_misalignment": True, "estimate_lever_arm": True},
                                     {"estimate_scale_factor": True, "estimate_axis_misalignment": True,
                                      "flexure": "gauss-markov"}])
def test_compiled_model_agrees_with_numpy_to_rounding(lib, options):
    """discrete_model's Phi, Qd over 200 steps of an S-turn record, numpy's generated F, G
    and series against the compiled ones (the generated C F, G: the same expressions,
    with libm's sin, cos, tan and pow where numpy has its own), for 15, 21 and 39 kept
    states (the flexure's exact blocks set after either). The entries are sums of a few
    products of F's entries (|F dt| <~ 1e-2), so the two differ by a few eps of each
    array's largest entry: 1e-13 of it."""
    from aligner.core.settings import KalmanSettings
    from aligner.estimators.kalman.filter import filter_constants
    from aligner.estimators.kalman.model import discrete_model, flexure_model, state_index

    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=2.0, seed=23)
    s = KalmanSettings.of({"grade": "paper", **options})
    nav, sl = sim.master.nav, sim.slave
    fc = filter_constants(s, 0.01, float(nav.lat_rad[0]), float(nav.h_m[0]))
    keep, flex = state_index(s), flexure_model(s)
    arith = K.compiled_arithmetic()
    assert arith is not None
    args = (nav, sl.f_b_mps2, sl.w_ib_b_radps, sl.samples, fc.q_psd, keep, flex)
    for got, want in zip(discrete_model(*args, compiled=arith), discrete_model(*args)):
        assert got.shape == want.shape == (len(nav.t_s) - 1, len(keep), len(keep))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * float(np.max(np.abs(want))))


@pytest.mark.parametrize("options", [{}, {"estimate_misalignment": True, "estimate_lever_arm": True}])
def test_the_model_and_the_steps_in_one_call_are_the_two_calls_to_the_bit(lib, options):
    """compiled_model_steps (the model's Phi, Qd scaled and stepped by without arrays of
    them) against compiled_model, the filter's scaling in numpy and compiled_steps: 200
    steps of an S-turn record, 20 updates, 15 and 21 states. The same operations in the
    same order: equal to the bit. An S not positive definite: None (the caller's two-call
    path then raises numpy's error)."""
    from aligner.core.settings import KalmanSettings
    from aligner.estimators.kalman.filter import filter_constants
    from aligner.estimators.kalman.model import flexure_model, model_inputs, state_index

    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=2.0, seed=23)
    s = KalmanSettings.of({"grade": "paper", **options})
    nav, sl = sim.master.nav, sim.slave
    fc = filter_constants(s, 0.01, float(nav.lat_rad[0]), float(nav.h_m[0]))
    keep, flex = state_index(s), flexure_model(s)
    d = fc.prior_full[keep]
    inputs = model_inputs(nav, sl.f_b_mps2, sl.w_ib_b_radps, sl.samples)
    k, n, m = len(inputs[0]), len(keep), 6
    rng = np.random.default_rng(5)
    update = np.zeros(k, dtype=bool)
    update[9::10] = True
    h, z, r = rng.normal(size=(20, m, n)), rng.normal(size=(20, m)), rng.uniform(0.1, 1.0, size=m)
    a = rng.normal(size=(n, n))
    x, p = rng.normal(size=n), a @ a.T / n + np.eye(n)
    omega, zeta = flex["omega_radps"], flex["zeta"]
    phi, qd = K.compiled_model(lib, keep, *inputs[1:], omega, zeta, fc.q_psd, inputs[0])
    phi *= (1.0 / d)[:, None]                     # as aligner.estimators.kalman.filter.run scales them
    phi *= d[None, :]
    qd /= np.outer(d, d)
    want = K.compiled_steps(lib, x, p, phi, qd, update, h, z, r)
    got = K.compiled_model_steps(lib, keep, inputs, omega, zeta, fc.q_psd, d, x, p, update, h, z, r)
    assert got is not None
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_array_equal(g, w)
    assert K.compiled_model_steps(lib, keep, inputs, omega, zeta, fc.q_psd, d, x, p, update, 0 * h, z, -r) is None


def test_a_block_without_updates_and_an_empty_block(lib):
    rng = np.random.default_rng(3)
    x, p, phi, qd, _, _, _, r = _block(rng, 15, 6, 7, 1)
    none = np.zeros(7, dtype=bool)
    h, z = np.zeros((0, 6, 15)), np.zeros((0, 6))
    got, want = K.compiled_steps(lib, x, p, phi, qd, none, h, z, r), K.numpy_steps(x, p, phi, qd, none, h, z, r)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)   # 7 steps, no update: a few eps
    got = K.compiled_steps(lib, x, p, phi[:0], qd[:0], none[:0], h, z, r)
    np.testing.assert_array_equal(got[0], x)
    np.testing.assert_array_equal(got[1], p)


def test_a_covariance_not_positive_definite_is_numpys_error(lib):
    """An S that is not positive definite (here R negative and H zero): the compiled loop
    stops, and the block is made again by numpy, which raises its own LinAlgError."""
    rng = np.random.default_rng(4)
    x, p, phi, qd, update, h, z, r = _block(rng, 15, 3, 20, 10)
    with pytest.raises(np.linalg.LinAlgError):
        K.compiled_steps(lib, x, p, phi, qd, update, np.zeros_like(h), z, -r)
    assert lib.aligner_filter_steps(40, 3, 0, *([None] * 12)) == -1       # sizes outside the compiled one's


def test_filter_steps_falls_back_to_numpy_without_the_library(monkeypatch):
    rng = np.random.default_rng(5)
    args = _block(rng, 15, 6, 30, 10)
    monkeypatch.setattr(K, "library", lambda: None)
    kind, out = K.filter_steps(*args)
    assert kind == K.NUMPY
    for g, w in zip(out, K.numpy_steps(*args)):
        np.testing.assert_array_equal(g, w)
    assert K.filter_steps(*args, compiled=False)[0] == K.NUMPY


def _differences(res, ref) -> np.ndarray:
    """(largest |estimate difference| / sigma, largest relative sigma difference, largest
    NIS difference) of two filter results on one record."""
    out = [0.0, 0.0, float(np.max(np.abs(res.details.nis[1:] - ref.details.nis[1:])))]
    for est, sig in (("bias_acc_mps2", "sigma_bias_acc_mps2"), ("bias_gyro_radps", "sigma_bias_gyro_radps")):
        s = np.asarray(getattr(ref, sig))
        out[0] = max(out[0], float(np.max(np.abs(np.asarray(getattr(res, est)) - getattr(ref, est)) / s)))
        out[1] = max(out[1], float(np.max(np.abs(np.asarray(getattr(res, sig)) / s - 1.0))))
    return np.array(out)


def test_the_filter_compiled_and_in_numpy_agree_to_rounding_and_say_which_ran(lib, monkeypatch):
    """The whole filter on a 30-s record with its noise measured from it (300 updates,
    feedback every second): the compiled loop against numpy's. The problem's own
    sensitivity to rounding is large (S's condition number reaches ~1e7, and the gyro
    bias's scaled variance falls to ~1e-10 of its prior while the updates subtract terms
    of order one), so the yardstick is measured on the same record: the numpy filter on
    it and on it with every slave sample moved by one ulp. The compiled loop must stay
    within ten times that (when written: 4.9e-9 of a sigma on the estimates, 1.0e-11
    relative on the sigmas, 2.3e-7 on the NIS, against 5.3e-9, 3.8e-11, 2.3e-7 for the
    ulp), plus 1e-12 for a yardstick that happens to be ~0; and both far below what is
    reported (three digits)."""
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=30.0, seed=21)
    compiled = kalman_align(sim.master, sim.slave)
    monkeypatch.setattr(K, "library", lambda: None)           # as without a compiler
    numpy_run = kalman_align(sim.master, sim.slave)
    sl = sim.slave
    moved = replace(sl, f_b_mps2=np.nextafter(sl.f_b_mps2, np.inf),
                    w_ib_b_radps=np.nextafter(sl.w_ib_b_radps, np.inf))
    ulp = kalman_align(sim.master, moved)
    assert compiled.extra["filter_arithmetic"] == K.COMPILED
    assert numpy_run.extra["filter_arithmetic"] == ulp.extra["filter_arithmetic"] == K.NUMPY
    got, yardstick = _differences(compiled, numpy_run), _differences(ulp, numpy_run)
    assert np.all(got <= 10.0 * yardstick + 1e-12), (got, yardstick)
    assert got[0] < 1e-6 and got[1] < 1e-6


def test_the_c_backend_says_so():
    sim = simulate("S1", heading_deg=30.0, grade="paper", duration_s=10.0, seed=22)
    try:
        res = aligner.estimate(sim.master, sim.slave, method="kalman", backend="c")
    except RuntimeError as exc:            # no compiler: the C backend cannot be built
        pytest.skip(str(exc))
    assert res.extra["filter_arithmetic"] == "c"


@pytest.mark.parametrize("opt", ["-O0", "-O2", "-O3"])
def test_the_loop_needs_only_libm(tmp_path, opt):
    """Compiled with the strict flags, the loop calls nothing but sqrt and the generated
    model (generated/c/aligner_kalman.c, whose own calls are libm's: tests/test_c_runtime.py):
    no allocation, and no copy or zeroing loop turned into libc's memcpy / memset by the
    optimiser."""
    cc = shutil.which(cbuild.compiler())
    if cc is None or shutil.which("nm") is None:
        pytest.skip("no C compiler or no nm (binutils)")
    src, gen = (cbuild.source_dir(p) for p in cbuild.SOURCE_PACKAGES)
    obj = tmp_path / "steps.o"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", opt, f"-I{src}", f"-I{gen}", "-c",
                    str(src / K.SOURCES[0]), "-o", str(obj)], check=True, capture_output=True, text=True)
    out = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout
    assert {ln.split()[-1] for ln in out.splitlines() if ln.strip()} <= {"sqrt", "aligner_kalman_jacobians"}


def _dense_steps(x, p, phi, qd, update, h, z, r):
    """aligner_filter_steps' statements as dense loops on Python floats (IEEE doubles, the
    C's operations without fused multiply-adds): every sum from 0.0 over all its terms in
    ascending order, zeros included, as c/aligner_filter_steps.c says its sparse and padded
    loops add them. Returns (x, P, the rows after each update, NIS, whitened innovations)."""
    n, m = len(x), len(r)
    x, p = [float(v) for v in x], [[float(v) for v in row] for row in p]
    rows_x, rows_p, rows_nis, rows_w = [], [], [], []

    def dot(a, b):
        acc = 0.0
        for u, v in zip(a, b):
            acc += u * v
        return acc

    u = 0
    for j in range(len(phi)):
        f, q = phi[j].tolist(), qd[j].tolist()
        x = [dot(f[i], x) for i in range(n)]
        t = [[dot(f[i], [p[k][c] for k in range(n)]) for c in range(n)] for i in range(n)]
        p = [[dot(t[i], f[c]) + q[i][c] for c in range(n)] for i in range(n)]
        if not update[j]:
            continue
        hs, zs = h[u].tolist(), z[u].tolist()
        innov = [zs[a] - dot(hs[a], x) for a in range(m)]
        ph = [[dot(p[i], hs[a]) for a in range(m)] for i in range(n)]
        s = [[dot(hs[a], [ph[i][b] for i in range(n)]) for b in range(m)] for a in range(m)]
        for a in range(m):
            s[a][a] += float(r[a])
        for a in range(m):
            for b in range(a):
                s[a][b] = s[b][a] = 0.5 * (s[a][b] + s[b][a])
        l_ = [[0.0] * m for _ in range(m)]
        for c in range(m):
            d = s[c][c]
            for k in range(c):
                d -= l_[c][k] * l_[c][k]
            l_[c][c] = math.sqrt(d)
            for i in range(c + 1, m):
                v = s[i][c]
                for k in range(c):
                    v -= l_[i][k] * l_[c][k]
                l_[i][c] = v / l_[c][c]
        li = [[0.0] * m for _ in range(m)]
        for c in range(m):
            li[c][c] = 1.0 / l_[c][c]
            for i in range(c + 1, m):
                acc = 0.0
                for k in range(c, i):
                    acc += l_[i][k] * li[k][c]
                li[i][c] = -acc / l_[i][i]
        white = [dot(li[a][:a + 1], innov[:a + 1]) for a in range(m)]
        nis = 0.0
        for w in white:
            nis += w * w
        lhp = [[dot(li[a][:a + 1], ph[i][:a + 1]) for i in range(n)] for a in range(m)]
        kt = [[dot([li[b][a] for b in range(a, m)], [lhp[b][i] for b in range(a, m)]) for i in range(n)]
              for a in range(m)]
        x = [x[i] + dot(white, [lhp[a][i] for a in range(m)]) for i in range(n)]
        ikh = [[(1.0 if i == c else 0.0) - dot([kt[a][i] for a in range(m)], [hs[a][c] for a in range(m)])
                for c in range(n)] for i in range(n)]
        t = [[dot(ikh[i], [p[k][c] for k in range(n)]) for c in range(n)] for i in range(n)]
        p = [[dot(t[i], ikh[c]) + dot([kt[a][i] * float(r[a]) for a in range(m)], [kt[a][c] for a in range(m)])
              for c in range(n)] for i in range(n)]
        for i in range(n):
            for c in range(i):
                p[i][c] = p[c][i] = 0.5 * (p[i][c] + p[c][i])
        u += 1
        rows_x.append(list(x))
        rows_p.append([p[i][i] for i in range(n)])
        rows_nis.append(nis)
        rows_w.append(white)
    return tuple(np.array(v) for v in (x, p, rows_x, rows_p, rows_nis, rows_w))


@pytest.mark.parametrize("n, m", [(15, 6), (21, 9), (1, 1)])
def test_the_sparse_and_padded_loops_are_the_dense_loops_bits(lib, n, m):
    """The compiled loop skips Phi's, H's and I - K H's zero entries and pads its rows to
    a multiple of 8 columns: with zeros where the filter has them (Phi's bias rows the
    identity's, half its other entries zero, H one entry a row) its results are those
    of the dense loops in the order the C documents, to the bit (a zero product adds a
    zero to a sum of finite terms: nothing)."""
    rng = np.random.default_rng(7 * n + m)
    x, p, phi, qd, update, h, z, r = _block(rng, n, m, 12, 4)
    phi = np.where(rng.uniform(size=phi.shape) < 0.5, 0.0, phi)
    phi[:, n // 2:, :] = np.eye(n)[n // 2:]
    qd = np.where(np.abs(qd) < np.median(np.abs(qd)), 0.0, qd)
    qd = 0.5 * (qd + np.swapaxes(qd, 1, 2)) + 1e-3 * np.eye(n)
    h = np.zeros_like(h)
    for a in range(m):
        h[:, a, (3 * a) % n] = rng.uniform(0.5, 2.0, size=len(h))
    got = K.compiled_steps(lib, x, p, phi, qd, update, h, z, r)
    want = _dense_steps(x, p, phi, qd, update, h, z, r)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        assert g.tobytes() == w.tobytes()
