"""The batch strapdown's compiled kernels (c/aligner_batch_ins.c and aligner_batch_body.c, built and cached by
aligner.core.cbuild on first use) for aligner.core.ins: the body part (instant samples and
interval means) and the navigation part's block fixed point, the same algorithm as ins.py's numpy path
with its per-epoch loops written out. library() is None when they cannot be built (no C
compiler, a failed build); ins.py then takes its numpy path.

The two paths round in a different order (Lagrange bases for the 4x4 Vandermonde solves,
sequential quaternion products for the prefix products, series for small angles), so
they agree to float precision, not bit for bit (tests/test_ins_kernel.py states how far).
"""
from __future__ import annotations

import ctypes

import numpy as np

from . import cbuild

SOURCES = ("aligner_batch_ins.c", "aligner_batch_body.c", "aligner_earth.c", "aligner_midpoints.c")
NAME = "aligner_batch_ins"
#: return codes of c/aligner_batch_ins.h
OK = 0
ERR_DIVERGED = -4

#: arrays are passed by address (void *): ctypes' data_as costs more than a short segment's kernels
_VP = ctypes.c_void_p


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    lib.aligner_batch_body_instant.argtypes = [ctypes.c_long, _VP, _VP, _VP, _VP, _VP, _VP]
    lib.aligner_batch_body_instant.restype = ctypes.c_int
    lib.aligner_batch_body_means.argtypes = [ctypes.c_long, _VP, _VP, _VP, ctypes.c_int, _VP, _VP, _VP]
    lib.aligner_batch_body_means.restype = ctypes.c_int
    lib.aligner_batch_work_doubles.argtypes = [ctypes.c_long]
    lib.aligner_batch_work_doubles.restype = ctypes.c_long
    lib.aligner_batch_navigate.argtypes = [ctypes.c_long, _VP, _VP, _VP, _VP, ctypes.c_int, _VP,
                                           ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                           ctypes.c_int, _VP, _VP, _VP, _VP, _VP]
    lib.aligner_batch_navigate.restype = ctypes.c_int
    lib.aligner_batch_integrate_work_doubles.argtypes = [ctypes.c_long]
    lib.aligner_batch_integrate_work_doubles.restype = ctypes.c_long
    lib.aligner_batch_integrate_instant.argtypes = [ctypes.c_long, _VP, _VP, _VP, _VP, ctypes.c_int, _VP,
                                                    ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                                    ctypes.c_int, _VP, _VP, _VP, _VP, _VP]
    lib.aligner_batch_integrate_instant.restype = ctypes.c_int
    lib.aligner_attitude_midpoints.argtypes = [ctypes.c_long, _VP, _VP, ctypes.c_int, _VP, _VP]
    lib.aligner_attitude_midpoints.restype = ctypes.c_int


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None when it
#: cannot be built (no C compiler, a failed build)
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


#: the address of a C-contiguous float64 array's data
_ptr = cbuild.address


def _c_array(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def body_instant(lib: ctypes.CDLL, t_s, f_b_mps2, w_ib_b_radps, gauss) -> tuple[np.ndarray, np.ndarray]:
    """(phi (N-1, 3) rad, u_b (N-1, 5, 3) m/s) of instant samples: aligner.core.ins's body
    part, by aligner_batch_body_instant of `lib` (library()). gauss: the 18 Gauss nodes
    and weights of c/aligner_batch_ins.h."""
    t, f, w, g = (_c_array(x) for x in (t_s, f_b_mps2, w_ib_b_radps, gauss))
    n = len(t)
    phi = np.empty((n - 1, 3))
    u_b = np.empty((n - 1, 5, 3))
    rc = lib.aligner_batch_body_instant(n, _ptr(t), _ptr(f), _ptr(w), _ptr(g), _ptr(phi), _ptr(u_b))
    if rc != OK:
        raise ValueError(f"aligner_batch_body_instant refused n={n}")
    return phi, u_b


def body_means(lib: ctypes.CDLL, nodes_s, f_b_mps2, w_ib_b_radps, first_interval: int,
               gauss) -> tuple[np.ndarray, np.ndarray]:
    """body_instant for interval-mean samples, by aligner_batch_body_means: nodes_s (N+1,)
    the edges of the cells the N samples cover (aligner.core.samples.cell_edges),
    first_interval 1 for mean-prev (the first epoch interval is cell 1), 0 for mean-next."""
    nodes, f, w, g = (_c_array(x) for x in (nodes_s, f_b_mps2, w_ib_b_radps, gauss))
    n = len(f)
    if len(nodes) != n + 1:
        raise ValueError(f"{len(nodes)} cell edges for {n} samples: need N + 1")
    phi = np.empty((n - 1, 3))
    u_b = np.empty((n - 1, 5, 3))
    rc = lib.aligner_batch_body_means(n, _ptr(nodes), _ptr(f), _ptr(w), int(first_interval), _ptr(g), _ptr(phi),
                                      _ptr(u_b))
    if rc != OK:
        raise ValueError(f"aligner_batch_body_means refused n={n}, first_interval={first_interval}")
    return phi, u_b


def navigate(lib: ctypes.CDLL, t_s, phi_rad, u_b_mps, p0, gravity_index: int, gauss, block_seconds: float,
             tol_v_mps: float, tol_pos_m: float, max_sweeps: int, q_att: np.ndarray, v_ned_mps: np.ndarray,
             dpos: np.ndarray) -> tuple[int, np.ndarray]:
    """aligner.core.ins's navigation part by aligner_batch_navigate of `lib`: fills
    q_att (N, 4) scalar-last, v_ned_mps (N, 3), dpos (N, 3) (C-contiguous float arrays,
    row 0 set) at epochs 1..N-1. Returns (the return code, diag (4,)): OK with diag[0]
    the most sweeps a block took, or ERR_DIVERGED with diag = (first epoch, last epoch
    of the block, its last velocity change m/s, position change m)."""
    for a in (q_att, v_ned_mps, dpos):
        if not (a.flags.c_contiguous and a.dtype == np.float64):
            raise ValueError("q_att, v_ned_mps and dpos must be C-contiguous float64 arrays")
    t, phi, u, pos0, g = (_c_array(x) for x in (t_s, phi_rad, u_b_mps, p0, gauss))
    work = np.empty(lib.aligner_batch_work_doubles(len(t)))
    diag = np.zeros(4)
    rc = lib.aligner_batch_navigate(len(t), _ptr(t), _ptr(phi), _ptr(u), _ptr(pos0), int(gravity_index), _ptr(g),
                                    float(block_seconds), float(tol_v_mps), float(tol_pos_m), int(max_sweeps),
                                    _ptr(q_att), _ptr(v_ned_mps), _ptr(dpos), _ptr(work), _ptr(diag))
    if rc not in (OK, ERR_DIVERGED):
        raise ValueError(f"aligner_batch_navigate refused its arguments (code {rc})")
    return int(rc), diag


def attitude_midpoints(lib: ctypes.CDLL, t_s, rpy_rad, yaw_2pi: bool) -> np.ndarray | None:
    """aligner.core.rotations.attitude_at_midpoints by aligner_attitude_midpoints of `lib`
    (c/aligner_midpoints.c): (M-1, 3) rad, or None when a rotation of a step's stencil
    is at or beyond 90 deg (the numpy path's general log map then)."""
    t, rpy = (_c_array(x) for x in (t_s, rpy_rad))
    m = len(t)
    out = np.empty((m - 1, 3))
    work = np.empty(9 * m)
    rc = lib.aligner_attitude_midpoints(m, _ptr(t), _ptr(rpy), int(bool(yaw_2pi)), _ptr(work), _ptr(out))
    if rc == -2:
        return None
    if rc != 0:
        raise ValueError(f"aligner_attitude_midpoints refused its arguments (code {rc})")
    return out


def integrate_instant(lib: ctypes.CDLL, t_s, f_b_mps2, w_ib_b_radps, p0, gravity_index: int, gauss,
                      block_seconds: float, tol_v_mps: float, tol_pos_m: float, max_sweeps: int, q_att: np.ndarray,
                      v_ned_mps: np.ndarray, dpos: np.ndarray) -> tuple[int, np.ndarray]:
    """body_instant then navigate in one call of aligner_batch_integrate_instant (the two
    calls' results to the bit, without their arrays phi, u_b and their second call's
    argument building: what costs most on a short segment). N >= 2 epochs; q_att, v_ned_mps,
    dpos and the return value as navigate's."""
    for a in (q_att, v_ned_mps, dpos):
        if not (a.flags.c_contiguous and a.dtype == np.float64):
            raise ValueError("q_att, v_ned_mps and dpos must be C-contiguous float64 arrays")
    t, f, w, pos0, g = (_c_array(x) for x in (t_s, f_b_mps2, w_ib_b_radps, p0, gauss))
    n = len(t)
    if f.shape != (n, 3) or w.shape != (n, 3) or n < 2:
        raise ValueError(f"integrate_instant: t {t.shape}, f {f.shape}, w {w.shape}: need N >= 2 epochs and (N, 3)")
    work = np.empty(lib.aligner_batch_integrate_work_doubles(n))
    diag = np.zeros(4)
    rc = lib.aligner_batch_integrate_instant(n, _ptr(t), _ptr(f), _ptr(w), _ptr(pos0), int(gravity_index), _ptr(g),
                                             float(block_seconds), float(tol_v_mps), float(tol_pos_m),
                                             int(max_sweeps), _ptr(q_att), _ptr(v_ned_mps), _ptr(dpos), _ptr(work),
                                             _ptr(diag))
    if rc not in (OK, ERR_DIVERGED):
        raise ValueError(f"aligner_batch_integrate_instant refused its arguments (code {rc})")
    return int(rc), diag
