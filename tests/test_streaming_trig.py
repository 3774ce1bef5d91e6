"""The C runtimes' sine and cosine (aligner_sincos, c/aligner_ins.c) and its Python twin
(aligner.runtime.streaming.sincos), and the rotation-vector quaternion (aligner_rotvec_quat,
streaming.quat_from_rotvec): bit for bit the same, and accurate.

Tolerances and where they come from:
- C vs Python: exact (the same IEEE-754 double operations in the same order, no FMA
  contraction under -std=c99).
- Against mpmath (120-bit): 2e-16 absolute. fdlibm's polynomials are within 2^-58 of sin and
  cos on [-pi/4, pi/4]; the reduced argument is off by at most half an ulp of itself (<= 5.6e-17)
  plus |n| 2e-21 for the part of pi/2 left out; the final additions round by half an ulp
  of a value <= 1 (5.6e-17). Measured 1.13e-16 on 10,000 points of [-7, 7] and the multiples of pi/4.
- The rotation-vector quaternion against mpmath: 1.2e-16 per component. Its Taylor series
  (|v|^2 < QUAT_TAYLOR_N2) leaves out terms below 3e-20; the inner Horner steps' roundings
  reach the result scaled by n2 / 8 <= 1.25e-3, the last subtraction and the product s v
  round by half an ulp of values <= 1 (5.6e-17 each, the product's relative to s v, which
  is <= |v| / 2); libm's cos and sin beyond it are within an ulp. Measured 5.6e-17 on 3,000
  vectors with |v| from 1e-6 to 0.3 rad (the libm branch the series replaced: the same).
"""
from __future__ import annotations

import ctypes

import mpmath
import numpy as np

from aligner.runtime import c_backend as CB
from aligner.runtime.streaming import QUAT_SERIES_N2, QUAT_TAYLOR_N2, SC_LIMIT, quat_from_rotvec, sincos


def _points():
    rng = np.random.default_rng(7)
    quarter = np.arange(-8, 9) * (np.pi / 4)
    return np.r_[rng.uniform(-7.0, 7.0, 10_000), quarter, np.nextafter(quarter, 10.0), 0.0, -0.0, 1e-300,
                 SC_LIMIT, -SC_LIMIT, 1.5 * SC_LIMIT, 1e6]


def test_c_sincos_is_the_python_twin_bit_for_bit():
    lib = CB.library()
    fn = lib.aligner_sincos
    fn.restype = None
    fn.argtypes = [ctypes.c_double, ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double)]
    x = _points()
    s, c = ctypes.c_double(), ctypes.c_double()
    cs = np.empty((len(x), 2))
    for i, v in enumerate(x):
        fn(float(v), ctypes.byref(s), ctypes.byref(c))
        cs[i] = s.value, c.value
    ps, pc = sincos(x)
    assert np.array_equal(cs[:, 0], ps) and np.array_equal(cs[:, 1], pc)


def test_sincos_is_within_2e_16_of_the_exact_values():
    x = _points()
    s, c = sincos(x)
    mpmath.mp.prec = 120
    es = max(float(abs(mpmath.sin(mpmath.mpf(float(v))) - float(a))) for v, a in zip(x, s))
    ec = max(float(abs(mpmath.cos(mpmath.mpf(float(v))) - float(a))) for v, a in zip(x, c))
    assert es <= 2e-16 and ec <= 2e-16, (es, ec)
    # beyond the limit (and for NaN) it is libm's
    big = np.array([1.5 * SC_LIMIT, 1e6, np.nan])
    bs, bc = sincos(big)
    assert np.array_equal(bs[:2], np.sin(big[:2])) and np.array_equal(bc[:2], np.cos(big[:2]))
    assert np.isnan(bs[2]) and np.isnan(bc[2])


def _rotvecs():
    """Rotation vectors of |v| from 1e-6 to 0.3 rad (a step's rotation, slow to a fast
    manoeuvre's), both series' thresholds and their neighbours."""
    rng = np.random.default_rng(11)
    u = rng.normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    n = 10.0 ** rng.uniform(-6.0, np.log10(0.3), 3000)
    edges = np.sqrt([QUAT_SERIES_N2, QUAT_TAYLOR_N2])
    n = np.r_[n, edges, np.nextafter(edges, 0.0), np.nextafter(edges, 1.0)]
    return n[:, None] * np.vstack([u, u[:len(n) - len(u)]])


def test_rotvec_quat_is_the_python_twin_bit_for_bit_and_accurate():
    lib = CB.library()
    fn = lib.aligner_rotvec_quat
    fn.restype = None
    fn.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double)]
    mpmath.mp.prec = 120
    worst = 0.0
    for v in _rotvecs():
        vc, qc = (ctypes.c_double * 3)(*v), (ctypes.c_double * 4)()
        fn(vc, qc)
        qp = quat_from_rotvec(tuple(float(x) for x in v))
        assert tuple(qc) == qp, v
        vm = [mpmath.mpf(float(x)) for x in v]
        n = mpmath.sqrt(sum(x * x for x in vm))
        exact = [mpmath.cos(n / 2)] + [mpmath.sin(n / 2) / n * x for x in vm]
        worst = max(worst, max(float(abs(e - a)) for e, a in zip(exact, qp)))
    print(f"\nrotation-vector quaternion, worst |error| against mpmath: {worst:.2e}")
    assert worst <= 1.2e-16, worst
