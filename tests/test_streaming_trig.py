"""The C runtimes' sine and cosine (aligner_sincos, c/aligner_ins.c) and its Python twin
(aligner.runtime.streaming.sincos): bit for bit the same, and accurate.

Tolerances and where they come from:
- C vs Python: exact (the same IEEE-754 double operations in the same order, no FMA
  contraction under -std=c99).
- Against mpmath (120-bit): 2e-16 absolute. fdlibm's polynomials are within 2^-58 of sin and
  cos on [-pi/4, pi/4]; the reduced argument is off by at most half an ulp of itself (<= 5.6e-17)
  plus |n| 2e-21 for the part of pi/2 left out; the final additions round by half an ulp
  of a value <= 1 (5.6e-17). Measured 1.13e-16 on 10,000 points of [-7, 7] and the multiples of pi/4.
"""
from __future__ import annotations

import ctypes

import mpmath
import numpy as np

from aligner.runtime import c_backend as CB
from aligner.runtime.streaming import SC_LIMIT, sincos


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
