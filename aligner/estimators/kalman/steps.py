"""The Python Kalman filter's per-step arithmetic over a block of IMU steps: Phi, Qd from F, G (the series), the propagation by them and the Joseph-form updates by the block's H, z, compiled (c/aligner_filter_steps.c, built and cached by aligner.core.cbuild on first use) or in numpy (numpy_steps, aligner.estimators.kalman.model.series_discretise) where it cannot be built.

The filter (aligner.estimators.kalman.filter.run) forms H and z in numpy either way, and
F, G too where the model IMU's columns or the IMU correction enter them (discrete_model);
else F, G come from the generated C model (generated/c/aligner_kalman.c, derive/kalman.py's
expressions, as the generated Python). The series (three small matrix products a step)
and the loop over the steps (three more a step, a Joseph update a measurement: each a
numpy call whose overhead outweighs its arithmetic at 15 states) are compiled. The
compiled code makes the statements of the numpy one in the same order, but its sums are
not BLAS's (whose blocking and fused multiply-adds are its own), its sin, cos and tan are
libm's, and L^-1 is a triangular solve where numpy inverts by LU: the two agree to
rounding, not to the bit, within what moving every slave sample by one ulp does to the
numpy filter (tests/test_kalman_steps.py).
"""
from __future__ import annotations

import ctypes

import numpy as np

from ...core import cbuild
from ...core.cbuild import address
from . import model
from .model import joseph_update

#: the loop and the generated model's F, G (generated/c/aligner_kalman.c, derive/kalman.py)
SOURCES = ("aligner_filter_steps.c", "aligner_kalman.c")
NAME = "aligner_filter_steps"
#: ALIGNER_FILTER_STEPS_MAX_STATE, _MAX_Z (c/aligner_filter_steps.h)
MAX_STATE, MAX_Z = 39, 9
#: what KalmanOutput.arithmetic says of each path
COMPILED, NUMPY = "compiled", "numpy"


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    vp = ctypes.c_void_p
    lib.aligner_filter_steps.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_long] + [vp] * 12
    lib.aligner_filter_steps.restype = ctypes.c_long
    lib.aligner_filter_series.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_long] + [vp] * 7
    lib.aligner_filter_series.restype = ctypes.c_long
    lib.aligner_filter_model.argtypes = [ctypes.c_long, vp, ctypes.c_long] + [vp] * 13  # type: ignore[assignment]  # c_long and c_void_p, as above
    lib.aligner_filter_model.restype = ctypes.c_long
    lib.aligner_filter_model_steps.argtypes = [ctypes.c_long, vp, ctypes.c_long] + [vp] * 12 + [  # type: ignore[assignment]  # as above
        ctypes.c_long] + [vp] * 10
    lib.aligner_filter_model_steps.restype = ctypes.c_long


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None when it
#: cannot be built (no C compiler, a failed build)
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


def numpy_steps(x, p, phi, qd, update, h, z, r_diag):
    """The loop in numpy: for each step j, x <- Phi_j x, P <- Phi_j P Phi_j^T + Qd_j, then,
    where update[j], the next update's Joseph form (aligner.estimators.kalman.model.joseph_update)
    with H = h[u], innovation z[u] - H x. x (n,), p (n, n) (not changed); phi, qd (K, n, n);
    update (K,) booleans; h (U, m, n), z (U, m), U = update.sum(); r_diag (m,).
    Returns (x, p, x_rows (U, n), p_diag_rows (U, n), nis (U,), white (U, m))."""
    n, m = len(x), len(r_diag)
    rows_x, rows_p, rows_nis, rows_white = [], [], [], []
    u = 0
    # one IMU step at a time, as the C filter steps (ndarray.dot and an in-place add: the
    # products and sums of phi @ p @ phi.T + qd, in fewer calls)
    for j, (ph, q) in enumerate(zip(phi, qd)):
        x = ph.dot(x)
        p = ph.dot(p).dot(ph.T)
        p += q
        if not update[j]:
            continue
        hs = h[u]
        x, p, nis, white = joseph_update(x, p, hs, r_diag, z[u] - hs @ x)
        u += 1
        rows_x.append(x)
        rows_p.append(np.diag(p))
        rows_nis.append(nis)
        rows_white.append(white)
    if not u:
        return x, p, np.zeros((0, n)), np.zeros((0, n)), np.zeros(0), np.zeros((0, m))
    return x, p, np.array(rows_x), np.array(rows_p), np.array(rows_nis), np.array(rows_white)


def compiled_steps(lib: ctypes.CDLL, x, p, phi, qd, update, h, z, r_diag):
    """numpy_steps by the compiled aligner_filter_steps of `lib` (library()); where an S
    is not positive definite the block is made again by numpy_steps from its start, so
    the error (numpy.linalg.LinAlgError) is numpy's own."""
    n, m, k = len(x), len(r_diag), len(phi)
    flags = np.ascontiguousarray(update, dtype=np.uint8)
    n_upd = int(np.count_nonzero(flags))
    phi_c, qd_c = np.ascontiguousarray(phi, dtype=float), np.ascontiguousarray(qd, dtype=float)
    h_c, z_c = np.ascontiguousarray(h, dtype=float), np.ascontiguousarray(z, dtype=float)
    r_c = np.ascontiguousarray(r_diag, dtype=float)
    if phi_c.shape != (k, n, n) or qd_c.shape != (k, n, n) or flags.shape != (k,) or h_c.shape[0] < n_upd:
        raise ValueError(f"filter steps: phi {phi_c.shape}, qd {qd_c.shape}, update {flags.shape}, h {h_c.shape} "
                         f"for {n} states and {k} steps")
    x_out = np.array(x, dtype=float)
    p_out = np.array(p, dtype=float, order="C")
    x_rows, p_rows = np.empty((n_upd, n)), np.empty((n_upd, n))
    nis, white = np.empty(n_upd), np.empty((n_upd, m))
    rc = lib.aligner_filter_steps(n, m, k, address(phi_c), address(qd_c), address(flags),
                                  address(h_c), address(z_c), address(r_c), address(x_out),
                                  address(p_out), address(x_rows), address(p_rows), address(nis),
                                  address(white))
    if rc == -2:
        return numpy_steps(x, p, phi, qd, update, h, z, r_diag)
    if rc != n_upd:
        raise ValueError(f"aligner_filter_steps refused {n} states, {m} measurement rows (returned {rc})")
    return x_out, p_out, x_rows, p_rows, nis, white


def filter_steps(x, p, phi, qd, update, h, z, r_diag, compiled: bool = True):
    """(the arithmetic that ran, COMPILED or NUMPY, then numpy_steps' tuple): compiled_steps
    when compiled and the library builds and the sizes fit it (at most MAX_STATE states,
    MAX_Z measurement rows), else numpy_steps."""
    lib = library() if compiled and len(x) <= MAX_STATE and 0 < len(r_diag) <= MAX_Z else None
    if lib is None:
        return NUMPY, numpy_steps(x, p, phi, qd, update, h, z, r_diag)
    return COMPILED, compiled_steps(lib, x, p, phi, qd, update, h, z, r_diag)


def _third_flags(third, k: int):
    """(the C argument: NULL or the address of the flags, the array kept alive) of the
    steps whose Qd takes the third-order term (series_discretise's third: None or (k,))."""
    if third is None:
        return None, None
    flags = np.ascontiguousarray(third, dtype=np.uint8)
    if flags.shape != (k,):
        raise ValueError(f"third-order flags {flags.shape} for {k} steps")
    return address(flags), flags


def compiled_series(lib: ctypes.CDLL, f, g, q_psd, dt_s, third=None) -> tuple[np.ndarray, np.ndarray]:
    """aligner.estimators.kalman.model.series_discretise by the compiled aligner_filter_series of
    `lib` (library()): Phi, Qd (M, n, n) of F (M, n, n), G (M, n, w), q_psd (w,), dt_s (M,),
    third None or (M,) booleans (series_discretise's)."""
    f_c, g_c = np.ascontiguousarray(f, dtype=float), np.ascontiguousarray(g, dtype=float)
    q_c, dt_c = np.ascontiguousarray(q_psd, dtype=float), np.ascontiguousarray(dt_s, dtype=float)
    k, n = f_c.shape[:2]
    w = g_c.shape[-1]
    if f_c.shape != (k, n, n) or g_c.shape != (k, n, w) or q_c.shape != (w,) or dt_c.shape != (k,):
        raise ValueError(f"filter series: F {f_c.shape}, G {g_c.shape}, q {q_c.shape}, dt {dt_c.shape}")
    phi, qd = np.empty((k, n, n)), np.empty((k, n, n))
    third_p, _flags = _third_flags(third, k)
    rc = lib.aligner_filter_series(n, w, k, address(f_c), address(g_c), address(q_c), address(dt_c),
                                   third_p, address(phi), address(qd))
    if rc != 0:
        raise ValueError(f"aligner_filter_series refused {n} states, {w} noise inputs")
    return phi, qd


def compiled_model(lib: ctypes.CDLL, keep, rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps, omega_radps,
                   zeta, q_psd, dt_s, third=None) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Qd (M, n, n) over the kept states keep (n,) of the generated model at the M
    steps' midpoints (rpy_rad, v_ned_mps, f_b_mps2, w_ib_b_radps (M, 3), lat_rad, h_m (M,))
    by the compiled aligner_filter_model of `lib`: aligner.estimators.kalman.model.discrete_model's
    F, G (without the model IMU's columns and the IMU correction) and series, the flexure
    (omega_radps, zeta (3,)) in F but its exact blocks left to the caller; third: None or
    (M,) booleans, the steps whose Qd takes the third-order term (series_discretise's)."""
    kp = _keep_array(keep)
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps,
                                                               omega_radps, zeta, q_psd, dt_s)]
    k, n = len(arrays[-1]), len(kp)
    if any(len(a) != k for a in arrays[:6]):
        raise ValueError(f"filter model: {k} steps but inputs of lengths {[len(a) for a in arrays[:6]]}")
    phi, qd = np.empty((k, n, n)), np.empty((k, n, n))
    third_p, _flags = _third_flags(third, k)
    rc = lib.aligner_filter_model(n, address(kp), k, *(address(a) for a in arrays), third_p, address(phi),
                                  address(qd))
    if rc != 0:
        raise ValueError(f"aligner_filter_model refused {n} states {kp.tolist()}")
    return phi, qd


def _keep_array(keep) -> np.ndarray:
    """keep as the C long array the library takes."""
    kp = np.ascontiguousarray(keep, dtype=np.int64)
    return kp.astype(np.int32) if ctypes.sizeof(ctypes.c_long) != 8 else kp


def compiled_model_steps(lib: ctypes.CDLL, keep, inputs, omega_radps, zeta, q_psd, d, x, p, update, h, z, r_diag,
                         third=None):
    """compiled_model's Phi, Qd of the steps, scaled to the filter's state x = d x_s
    (D^-1 Phi D, D^-1 Qd D^-1, as aligner.estimators.kalman.filter.run scales them), then
    compiled_steps by them, in one call of aligner_filter_model_steps (no Phi, Qd arrays;
    the two calls' results to the bit). inputs: aligner.estimators.kalman.model.model_inputs
    (dt_s first), or aligner.estimators.kalman.model.interval_inputs' (one step an interval: third
    its flags). Returns compiled_steps' tuple, or None where an S is not positive
    definite (the caller then takes the two-call path, whose numpy fallback raises numpy's
    error). ModelSteps makes the same call with the run's constant arguments prepared once."""
    return ModelSteps(lib, keep, omega_radps, zeta, q_psd, d, r_diag)(inputs, x, p, update, h, z, third)


class ModelSteps:
    """compiled_model_steps with the arguments that stay the same over a filter run (the
    kept states keep, the flexure's omega_radps and zeta, q_psd, the scaling d, r_diag)
    converted and their addresses taken once: the same call, without the per-block argument
    building that costs as much as a one-second segment's arithmetic outside the C."""

    def __init__(self, lib: ctypes.CDLL, keep, omega_radps, zeta, q_psd, d, r_diag):
        self.lib = lib
        self.kp = _keep_array(keep)
        self.extra = [np.ascontiguousarray(a, dtype=float) for a in (omega_radps, zeta, q_psd, d)]
        self.r_c = np.ascontiguousarray(r_diag, dtype=float)
        self.n, self.m = len(self.kp), len(self.r_c)
        if len(self.extra[3]) != self.n:
            raise ValueError(f"filter model steps: {len(self.extra[3])} scales for {self.n} states")
        self.const = (address(self.kp), *(address(a) for a in self.extra), address(self.r_c))

    def __call__(self, inputs, x, p, update, h, z, third=None):
        """compiled_model_steps(lib, keep, inputs, omega_radps, zeta, q_psd, d, x, p, update, h, z, r_diag, third)."""
        a_kp, a_om, a_ze, a_q, a_d, a_r = self.const
        n, m = self.n, self.m
        dt, rpy, v, lat, hgt, f, w = (np.ascontiguousarray(a, dtype=float) for a in inputs)
        k = len(dt)
        flags = np.ascontiguousarray(update, dtype=np.uint8)
        n_upd = int(np.count_nonzero(flags))
        h_c, z_c = np.ascontiguousarray(h, dtype=float), np.ascontiguousarray(z, dtype=float)
        if not (len(rpy) == len(v) == len(lat) == len(hgt) == len(f) == len(w) == k) or flags.shape != (k,) \
                or h_c.shape[0] < n_upd or len(x) != n:
            raise ValueError(f"filter model steps: {k} steps, update {flags.shape}, h {h_c.shape}, {n} states")
        x_out = np.array(x, dtype=float)
        p_out = np.array(p, dtype=float, order="C")
        x_rows, p_rows = np.empty((n_upd, n)), np.empty((n_upd, n))
        nis, white = np.empty(n_upd), np.empty((n_upd, m))
        third_p, _flags = _third_flags(third, k)
        rc = self.lib.aligner_filter_model_steps(n, a_kp, k, address(rpy), address(v), address(lat), address(hgt),
                                                 address(f), address(w), a_om, a_ze, a_q, address(dt), third_p,
                                                 a_d, m, address(flags), address(h_c), address(z_c), a_r,
                                                 address(x_out), address(p_out), address(x_rows), address(p_rows),
                                                 address(nis), address(white))
        if rc == -2:
            return None
        if rc != n_upd:
            raise ValueError(f"aligner_filter_model_steps refused {n} states {self.kp.tolist()}, {m} rows "
                             f"(returned {rc})")
        return x_out, p_out, x_rows, p_rows, nis, white

    def into(self, k: int, master: tuple[int, ...], f_mid, w_mid, x, p, update_at: int, n_upd: int, h_at: int,
             z_at: int, rows: UpdateRows, u0: int):
        """__call__ (without the third-order flags) on arguments the caller has laid out:
        master the addresses of the k steps' dt_s, attitude, velocity, latitude, height
        (C-contiguous float64, model_inputs' order), f_mid, w_mid (k, 3) the IMU's, update_at
        the address of the k update flags (uint8), h_at, z_at of the n_upd updates' H
        (n_upd, m, n) and z (n_upd, m) (C-contiguous float64); the rows go to rows from row
        u0. Returns (x, p), or None where an S is not positive definite (rows may then be
        part written). The same call as __call__, without its per-call checks and arrays."""
        a_kp, a_om, a_ze, a_q, a_d, a_r = self.const
        a_dt, a_rpy, a_v, a_lat, a_h = master
        f_c, w_c = np.ascontiguousarray(f_mid, dtype=float), np.ascontiguousarray(w_mid, dtype=float)
        if f_c.shape != (k, 3) or w_c.shape != (k, 3) or len(x) != self.n or u0 + n_upd > len(rows.nis):
            raise ValueError(f"filter model steps: {k} steps, f {f_c.shape}, w {w_c.shape}, {len(x)} states, "
                             f"rows {u0}+{n_upd} of {len(rows.nis)}")
        x_out = np.array(x, dtype=float)
        p_out = np.array(p, dtype=float, order="C")
        a_xr, a_pr, a_nis, a_wh = rows.at(u0)
        rc = self.lib.aligner_filter_model_steps(self.n, a_kp, k, a_rpy, a_v, a_lat, a_h, address(f_c), address(w_c),
                                                 a_om, a_ze, a_q, a_dt, None, a_d, self.m, update_at, h_at, z_at,
                                                 a_r, address(x_out), address(p_out), a_xr, a_pr, a_nis, a_wh)
        if rc == -2:
            return None
        if rc != n_upd:
            raise ValueError(f"aligner_filter_model_steps refused {self.n} states {self.kp.tolist()}, {self.m} rows "
                             f"(returned {rc})")
        return x_out, p_out


class UpdateRows:
    """A filter pass's per-update outputs, allocated once for its U updates: x (U, n),
    p_diag (U, n) (the states and P's diagonal after each update), nis (U,), white (U, m),
    which ModelSteps.into writes in place from a row on (no per-block arrays or addresses;
    :meth:`put` copies another path's rows in)."""

    def __init__(self, n_updates: int, n: int, m: int):
        self.x, self.p_diag = np.empty((n_updates, n)), np.empty((n_updates, n))
        self.nis, self.white = np.empty(n_updates), np.empty((n_updates, m))
        arrays = (self.x, self.p_diag, self.nis, self.white)
        self.base = tuple(address(a) for a in arrays)
        self.row_bytes = tuple(a.strides[0] for a in arrays)

    def at(self, u0: int) -> tuple[int, int, int, int]:
        """The addresses of row u0 of x, p_diag, nis, white."""
        return tuple(b + u0 * r for b, r in zip(self.base, self.row_bytes))  # type: ignore[return-value]  # four

    def put(self, u0: int, x_rows, p_rows, nis, white) -> None:
        """Rows u0.. from a block's (x_rows, p_rows, nis, white) (numpy_steps' rows)."""
        u1 = u0 + len(nis)
        self.x[u0:u1], self.p_diag[u0:u1], self.nis[u0:u1], self.white[u0:u1] = x_rows, p_rows, nis, white


class Compiled:
    """The compiled series and model of one library (library()), as
    aligner.estimators.kalman.model.discrete_model takes them (its compiled=)."""

    def __init__(self, lib: ctypes.CDLL):
        self.lib = lib

    def series(self, f, g, q_psd, dt_s, third=None):
        """compiled_series; model.series_discretise for sizes the compiled one cannot take."""
        if not (0 < f.shape[-1] <= MAX_STATE and 0 < g.shape[-1] <= MAX_STATE):
            return model.series_discretise(f, g, q_psd, dt_s, third)
        return compiled_series(self.lib, f, g, q_psd, dt_s, third)

    def model(self, keep, *args, third=None):
        """compiled_model (at most MAX_STATE kept states: the layout's 39)."""
        return compiled_model(self.lib, keep, *args, third=third)

    def model_steps(self, keep, *args, third=None):
        """compiled_model_steps, or None where it cannot take the sizes (more than MAX_Z
        measurement rows: args[-1] is r_diag) or an S is not positive definite."""
        if not 0 < len(args[-1]) <= MAX_Z:
            return None
        return compiled_model_steps(self.lib, keep, *args, third=third)

    def prepared_model_steps(self, keep, omega_radps, zeta, q_psd, d, r_diag) -> ModelSteps | None:
        """ModelSteps of a run's constant arguments, or None where it cannot take the sizes
        (more than MAX_Z measurement rows); a call returns None where an S is not
        positive definite, as model_steps."""
        if not 0 < len(r_diag) <= MAX_Z:
            return None
        return ModelSteps(self.lib, keep, omega_radps, zeta, q_psd, d, r_diag)


def compiled_arithmetic(compiled: bool = True) -> Compiled | None:
    """The compiled series and model (Compiled) when compiled and the library builds,
    else None (aligner.estimators.kalman.model's own numpy)."""
    lib = library() if compiled else None
    return None if lib is None else Compiled(lib)
