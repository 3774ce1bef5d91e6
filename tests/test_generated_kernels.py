"""The differential method's generated per-epoch functions compiled over arrays
(aligner.core.generated_kernels) against the generated numpy functions they replace."""
from __future__ import annotations

import math

import numpy as np
import pytest
from aligner.generated import bias_solve as gen_bias
from aligner.generated import misalignment as gen_mis

from aligner.core import generated_kernels as GK
from tests.compiled_helpers import built_library

N = 4000


def _inputs(seed=1, n=N):
    """Random epochs over the whole domain: any roll and yaw, pitch within 82 deg, any
    latitude below 80 deg, the errors and rates of a slave INS at a few times its noise."""
    rng = np.random.default_rng(seed)
    rpy = rng.uniform(-3.1, 3.1, (n, 3))
    rpy[:, 1] = rng.uniform(-1.43, 1.43, n)
    return dict(rpy_master_rad=rpy, v_ned_mps=rng.normal(0, 30, (n, 3)), lat_rad=rng.uniform(-1.4, 1.4, n),
                h_m=rng.uniform(-100, 5000, n), f_b_mps2=rng.normal(0, 5, (n, 3)) + [0, 0, -9.8],
                eps_rad=rng.normal(0, 0.01, (n, 3)), dv_mps=rng.normal(0, 0.1, (n, 3)),
                dp=rng.normal(0, 1e-6, (n, 3)), eps_dot_radps=rng.normal(0, 1e-3, (n, 3)),
                dv_dot_mps2=rng.normal(0, 0.1, (n, 3)))


def _numpy_trig_is_libm(x: np.ndarray) -> bool:
    """Whether numpy's sin, cos and tan give the C library's bits (math's, which calls it)
    at the values x: then the compiled and the numpy paths must agree to the bit."""
    return all(np.array_equal(fn_np(x), np.array([fn_m(v) for v in x]))
               for fn_np, fn_m in ((np.sin, math.sin), (np.cos, math.cos), (np.tan, math.tan)))


def test_bias_solve_matches_the_generated_numpy_function():
    lib = built_library(GK)
    a = _inputs()
    b_acc, b_gyro = GK.bias_solve_nonlinear(**a, lib=lib)
    ref_acc, ref_gyro = gen_bias.bias_solve_nonlinear(*a.values())
    angles = np.concatenate([a["rpy_master_rad"].ravel(), a["lat_rad"], a["eps_rad"].ravel()])
    if _numpy_trig_is_libm(angles):
        # the same expressions in the same order over the same trigonometric values
        assert np.array_equal(b_acc, ref_acc) and np.array_equal(b_gyro, ref_gyro)
    else:
        # numpy's own trigonometry rounds differently: a few ulps of each sine and cosine,
        # times the terms they multiply (specific force and velocity rates ~10 m/s^2, rates
        # ~1e-3 rad/s): 1e-13 m/s^2 and 1e-16 rad/s hold 100 ulps of those
        np.testing.assert_allclose(b_acc, ref_acc, rtol=0, atol=1e-13)
        np.testing.assert_allclose(b_gyro, ref_gyro, rtol=0, atol=1e-16)


def test_exact_misalignment_matches_the_generated_numpy_function():
    lib = built_library(GK)
    a = _inputs(seed=2)
    rng = np.random.default_rng(3)
    slave = a["rpy_master_rad"] + rng.normal(0, 0.05, (N, 3))
    eps = GK.misalignment_exact(a["rpy_master_rad"], slave, lib=lib)
    ref = gen_mis.misalignment_exact(a["rpy_master_rad"], slave)
    if _numpy_trig_is_libm(np.concatenate([a["rpy_master_rad"].ravel(), slave.ravel()])):
        assert np.array_equal(eps, ref)
    else:
        # a few ulps of the trigonometric values in a rotation's entries (of size 1) and in
        # the log map: 1e-14 rad holds 100 ulps of them
        np.testing.assert_allclose(eps, ref, rtol=0, atol=1e-14)


def test_shapes_the_compiled_loop_does_not_take_go_to_numpy():
    """A broadcast argument (one height for every epoch, one epoch as a vector) is the
    numpy function's, bit for bit: the compiled loop takes only one row per epoch."""
    lib = built_library(GK)
    a = _inputs(n=5)
    a["h_m"] = 120.0
    got = GK.bias_solve_nonlinear(**a, lib=lib)
    want = gen_bias.bias_solve_nonlinear(*a.values())
    assert all(np.array_equal(g, w) for g, w in zip(got, want))
    one = {k: (v[0] if np.ndim(v) else v) for k, v in a.items()}
    got1 = GK.bias_solve_nonlinear(**one, lib=lib)
    assert all(np.array_equal(g, w) for g, w in zip(got1, gen_bias.bias_solve_nonlinear(*one.values())))
    m = a["rpy_master_rad"]
    assert np.array_equal(GK.misalignment_exact(m, m[0] + 0.01, lib=lib), gen_mis.misalignment_exact(m, m[0] + 0.01))


def test_without_the_library_the_numpy_functions_run(monkeypatch):
    monkeypatch.setattr(GK, "library", lambda: None)
    a = _inputs(n=50)
    got = GK.bias_solve_nonlinear(**a)
    assert all(np.array_equal(g, w) for g, w in zip(got, gen_bias.bias_solve_nonlinear(*a.values())))
    s = a["rpy_master_rad"] + 0.02
    assert np.array_equal(GK.misalignment_exact(a["rpy_master_rad"], s),
                          gen_mis.misalignment_exact(a["rpy_master_rad"], s))


@pytest.mark.parametrize("n", [0, 1])
def test_short_records(n):
    lib = built_library(GK)
    a = _inputs(n=n)
    got = GK.bias_solve_nonlinear(**a, lib=lib)
    assert all(g.shape == (n, 3) for g in got)
    assert all(np.array_equal(g, w) for g, w in zip(got, gen_bias.bias_solve_nonlinear(*a.values())))
