"""The differential method's generated per-epoch functions compiled over a record's arrays
(c/aligner_batch_solve.c with generated/c's bias solve and misalignment, built and cached
by aligner.core.cbuild on first use): the nonlinear six-equation bias solve and the exact
misalignment. Each function falls back to the generated numpy function (aligner.generated)
when the library cannot be built (no C compiler, a failed build) or the arrays do not have
the (N, 3) / (N,) shapes of one record.

The generated C and the generated Python print the same expressions in the same order
(derive/), so the two paths give the same bits wherever numpy's sin, cos, tan and sqrt
round as the C library's do (tests/test_generated_kernels.py checks both and states how far
they may differ where they do not).
"""
from __future__ import annotations

import ctypes

import numpy as np

from ..generated import bias_solve as _bias
from ..generated import misalignment as _mis
from . import cbuild

SOURCES = ("aligner_batch_solve.c", "aligner_bias_solve.c", "aligner_misalignment.c")
NAME = "aligner_batch_solve"

#: arrays are passed by address (void *), as in aligner.core.ins_kernel
_VP = ctypes.c_void_p


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    lib.aligner_batch_bias_solve_nonlinear.argtypes = [ctypes.c_long] + [_VP] * 12
    lib.aligner_batch_bias_solve_nonlinear.restype = ctypes.c_int
    lib.aligner_batch_misalignment_exact.argtypes = [ctypes.c_long, _VP, _VP, _VP]
    lib.aligner_batch_misalignment_exact.restype = ctypes.c_int


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None when it
#: cannot be built (no C compiler, a failed build)
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


def _rows(a, n: int, width: int) -> np.ndarray | None:
    """a as a C-contiguous float64 array of n rows of `width` values ((n,) for width 1),
    or None if it has another shape (the numpy path broadcasts what this path does not)."""
    a = np.ascontiguousarray(a, dtype=float)
    return a if a.shape == ((n,) if width == 1 else (n, width)) else None


#: the widths of bias_solve_nonlinear's ten arguments (aligner.generated.bias_solve)
_SOLVE_WIDTHS = (3, 3, 1, 1, 3, 3, 3, 3, 3, 3)


def bias_solve_nonlinear(rpy_master_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, eps_rad, dv_mps, dp, eps_dot_radps,
                         dv_dot_mps2, lib: ctypes.CDLL | None = None) -> tuple[np.ndarray, np.ndarray]:
    """aligner.generated.bias_solve.bias_solve_nonlinear (the same arguments, units and
    frames; returns (b_acc_mps2 (N, 3) body m/s^2, b_gyro_radps (N, 3) body rad/s)) over N
    epochs, compiled. lib: library() by default; the numpy function runs when it is None
    or an argument is not one row per epoch."""
    args = (rpy_master_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, eps_rad, dv_mps, dp, eps_dot_radps, dv_dot_mps2)
    lib = library() if lib is None else lib
    n = np.shape(rpy_master_rad)[0] if np.ndim(rpy_master_rad) == 2 else -1
    rows = [_rows(a, n, w) for a, w in zip(args, _SOLVE_WIDTHS)] if lib is not None and n >= 0 else [None]
    addresses = [r.ctypes.data for r in rows if r is not None]
    if lib is None or len(addresses) != len(args):
        return _bias.bias_solve_nonlinear(*args)
    b_acc, b_gyro = np.empty((n, 3)), np.empty((n, 3))
    rc = lib.aligner_batch_bias_solve_nonlinear(n, *addresses, b_acc.ctypes.data, b_gyro.ctypes.data)
    if rc != 0:
        raise ValueError(f"aligner_batch_bias_solve_nonlinear refused n={n}")
    return b_acc, b_gyro


def misalignment_exact(master_rpy_rad, slave_rpy_rad, lib: ctypes.CDLL | None = None) -> np.ndarray:
    """aligner.generated.misalignment.misalignment_exact (eps (N, 3), rad, NED, from the
    master's and the slave's roll, pitch, yaw (N, 3), rad) over N epochs, compiled. lib:
    library() by default; the numpy function runs when it is None or the attitudes are
    not (N, 3) arrays of the same N."""
    lib = library() if lib is None else lib
    n = np.shape(master_rpy_rad)[0] if np.ndim(master_rpy_rad) == 2 else -1
    m = _rows(master_rpy_rad, n, 3) if lib is not None and n >= 0 else None
    s = _rows(slave_rpy_rad, n, 3) if m is not None else None
    if lib is None or m is None or s is None:
        return _mis.misalignment_exact(master_rpy_rad, slave_rpy_rad)
    eps = np.empty((n, 3))
    rc = lib.aligner_batch_misalignment_exact(n, m.ctypes.data, s.ctypes.data, eps.ctypes.data)
    if rc != 0:
        raise ValueError(f"aligner_batch_misalignment_exact refused n={n}")
    return eps
