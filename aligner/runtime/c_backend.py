"""ctypes binding of the C runtime (c/aligner_runtime.{h,c}): aligner.estimate(...,
backend="c") runs the differential method's streaming pipeline in C.

The shared library is found, in this order: the path in $ALIGNER_C_LIBRARY; the one
`make c` builds (c/build/libaligner_runtime.so, in a checkout) if it is newer than every
source; else it is compiled on first use with gcc (or $CC) into a cache directory
($ALIGNER_CACHE_DIR, else $XDG_CACHE_HOME/aligner, else ~/.cache/aligner), named by a
hash of the sources and flags so an edited source is rebuilt. The sources are the
package's own (c/ and generated/c, installed as aligner.csrc and aligner.generated_c and
found through importlib.resources), so an installed wheel builds exactly as a checkout
does. A missing compiler is a RuntimeError that says what to install or set. Another C
library built from these folders uses the same machinery: build(sources, name) and
library_path(sources, name, env).

What the C backend computes is aligner/runtime/streaming.py's pipeline (causal INS, central
differences, generated bias solve, recursive low-pass), not the batch INS of
aligner/core/ins.py: the estimates agree with streaming.run to ~1e-15 relative and with
the default Python method to the accuracy of the two INS algorithms (c/README.md).
"""
from __future__ import annotations

import ctypes
import math
import threading
from pathlib import Path

import numpy as np

from ..core import cbuild
from ..core.columns import INSTANT, MEAN_NEXT, MEAN_PREV
from ..core.errors import InsRunawayError, refuse
from ..core.settings import LOWPASS_GROWTH, LOWPASS_TAU_S

#: every translation unit of the shared library (file names in SOURCE_PACKAGES): the
#: differential runtime, the Kalman filter (its driver, covariance propagation, measurement
#: update, IMU corrections, propagation per measurement interval and whole-record entry
#: points), the streaming INS they share and the generated code they call
RUNTIME_SOURCES = ("aligner_runtime.c", "aligner_ins.c", "aligner_kf.c", "aligner_kf_cov.c", "aligner_kf_structure.c", "aligner_kf_update.c",
                   "aligner_kf_corr.c", "aligner_kf_interval.c", "aligner_kf_run.c", "aligner_misalignment.c",
                   "aligner_earth.c", "aligner_bias_solve.c", "aligner_kalman.c")
RUNTIME_NAME = "aligner_runtime"

SAMPLES = {INSTANT: 0, MEAN_PREV: 1, MEAN_NEXT: 2}
ORDERS = {"exact": 0, 1: 1, 2: 2}
SOLVES = {"nonlinear": 0, "linear": 1}
INITS = {"zero": 0, "first": 1}
FILTERS = {"mean": 0, "lowpass": 1}


class Config(ctypes.Structure):
    """aligner_config_t."""
    _fields_ = [("lowpass_tau_s", ctypes.c_double), ("lowpass_growth", ctypes.c_double),
                ("lowpass_init", ctypes.c_int), ("misalignment_order", ctypes.c_int),
                ("solve", ctypes.c_int), ("imu_samples", ctypes.c_int), ("feedback_interval_s", ctypes.c_double),
                ("filter", ctypes.c_int), ("reserved", ctypes.c_int)]


_lock = threading.Lock()
_lib = None


#: aligner_ins.h ALIGNER_ERR_DIVERGED: the slave INS left the small-error regime or the physical range
ERR_DIVERGED = -4


def build(sources=RUNTIME_SOURCES, name: str = RUNTIME_NAME, cc: str | None = None,
          out_dir: Path | None = None) -> Path:
    """aligner.core.cbuild.build, by default of the C runtime's sources into lib<RUNTIME_NAME>."""
    return cbuild.build(sources, name, cc, out_dir)


def library_path(sources=RUNTIME_SOURCES, name: str = RUNTIME_NAME, env: str = "ALIGNER_C_LIBRARY") -> Path:
    """aligner.core.cbuild.library_path, by default of the C runtime ($ALIGNER_C_LIBRARY,
    c/build/libaligner_runtime.so, or build())."""
    return cbuild.library_path(sources, name, env)


def library() -> ctypes.CDLL:
    """The loaded runtime with argtypes and restype declared (loaded once)."""
    global _lib
    with _lock:
        if _lib is None:
            lib = ctypes.CDLL(str(library_path()))
            dp = ctypes.POINTER(ctypes.c_double)
            lib.aligner_config_default.argtypes = [ctypes.POINTER(Config)]
            lib.aligner_config_default.restype = None
            lib.aligner_runtime_run.argtypes = [ctypes.POINTER(Config), ctypes.c_long, dp, dp, dp, dp, dp, dp,
                                                dp, ctypes.POINTER(ctypes.c_long)]
            lib.aligner_runtime_run.restype = ctypes.c_int
            lib.aligner_runtime_run_weighted.argtypes = [ctypes.POINTER(Config), ctypes.c_long, dp, dp, dp, dp, dp,
                                                         dp, dp, dp, ctypes.POINTER(ctypes.c_long)]
            lib.aligner_runtime_run_weighted.restype = ctypes.c_int
            lib.aligner_runtime_run_errors.argtypes = [ctypes.POINTER(Config), ctypes.c_long, dp, dp, dp, dp, dp,
                                                       dp, dp, dp, dp, ctypes.POINTER(ctypes.c_long)]
            lib.aligner_runtime_run_errors.restype = ctypes.c_int
            lib.aligner_runtime_strerror.argtypes = [ctypes.c_int]
            lib.aligner_runtime_strerror.restype = ctypes.c_char_p
            _lib = lib
        return _lib


def make_config(lowpass_tau_s=LOWPASS_TAU_S, lowpass_growth=LOWPASS_GROWTH, lowpass_init="zero", misalignment_order="exact",
                solve="nonlinear", imu_samples=INSTANT, feedback_interval_s=None, filter="mean") -> Config:
    """An aligner_config_t from the Python setting names; ValueError for a value the C
    runtime does not offer."""
    order = int(misalignment_order) if misalignment_order in ("1", "2") else misalignment_order
    for name, val, table in (("lowpass_init", lowpass_init, INITS), ("misalignment_order", order, ORDERS),
                             ("solve", solve, SOLVES), ("imu_samples", imu_samples, SAMPLES),
                             ("filter", filter, FILTERS)):
        if val not in table:
            raise ValueError(f"backend 'c': {name} must be one of {tuple(table)}, got {val!r}")
    if not (math.isfinite(lowpass_tau_s) and lowpass_tau_s > 0):
        raise ValueError(f"lowpass_tau_s must be a positive number, got {lowpass_tau_s!r}")
    if not (math.isfinite(lowpass_growth) and lowpass_growth >= 0):
        raise ValueError(f"lowpass_growth must be >= 0, got {lowpass_growth!r}")
    fb = 0.0 if feedback_interval_s is None else float(feedback_interval_s)
    if not (math.isfinite(fb) and fb >= 0):
        raise ValueError(f"feedback_interval_s must be a positive number, got {feedback_interval_s!r}")
    return Config(float(lowpass_tau_s), float(lowpass_growth), INITS[lowpass_init], ORDERS[order],
                  SOLVES[solve], SAMPLES[imu_samples], fb, FILTERS[filter], 0)


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def run(master_nav, slave, weight=None, position: bool = False, **settings) -> dict:
    """The C runtime over one record, every epoch.

    master_nav: aligner.core.data.NavSolution on the slave's epochs (same t_s); slave: ImuData
    (its .samples unless settings has imu_samples). weight: None (every epoch 1) or (N,)
    the per-epoch estimates' weights in the mean, in [0, 1] (aligner_runtime_run_weighted;
    aligner.estimators.differential.bridged_weights of the slave's bridged flags gives the
    Python method's). settings: make_config's. Returns
    arrays: t_s (N,); acc_mps2, gyro_radps (N, 3) filtered biases (body); raw_acc_mps2,
    raw_gyro_radps (N, 3) per-epoch; eps_rad (N, 3) NED rad; dv_mps (N, 3) NED m/s;
    tau_s (N,); with position=True also dp (N, 3), the position error slave minus master
    (dlat rad, dlon rad, dh m; aligner_runtime_run_errors). Raises ValueError on bad data
    with the C runtime's message and epoch.
    """
    settings.setdefault("imu_samples", slave.samples)
    cfg = make_config(**settings)
    t = np.ascontiguousarray(slave.t_s, dtype=float)
    n = len(t)
    if not np.array_equal(np.asarray(master_nav.t_s, dtype=float), t):
        raise ValueError("backend 'c': master and slave must be on the same epochs (resample the master)")
    imu = np.ascontiguousarray(np.hstack([slave.f_b_mps2, slave.w_ib_b_radps]), dtype=float)
    nav = np.ascontiguousarray(np.column_stack([master_nav.rpy_rad, master_nav.v_ned_mps, master_nav.lat_rad,
                                                master_nav.lon_rad, master_nav.h_m]), dtype=float)
    est, raw, err = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    tau = np.empty(n)
    bad = ctypes.c_long(-1)
    dp = np.empty((n, 3)) if position else None
    if weight is None and dp is None:
        rc = library().aligner_runtime_run(ctypes.byref(cfg), n, _ptr(t), _ptr(imu), _ptr(nav), _ptr(est),
                                           _ptr(raw), _ptr(err), _ptr(tau), ctypes.byref(bad))
    else:
        w = np.ones(n) if weight is None else np.ascontiguousarray(weight, dtype=float)
        if w.shape != (n,):
            raise ValueError(f"backend 'c': weight must have one value per epoch ({n}), got shape {w.shape}")
        if dp is None:
            rc = library().aligner_runtime_run_weighted(ctypes.byref(cfg), n, _ptr(t), _ptr(imu), _ptr(nav),
                                                        _ptr(w), _ptr(est), _ptr(raw), _ptr(err), _ptr(tau),
                                                        ctypes.byref(bad))
        else:
            rc = library().aligner_runtime_run_errors(ctypes.byref(cfg), n, _ptr(t), _ptr(imu), _ptr(nav), _ptr(w),
                                                      _ptr(est), _ptr(raw), _ptr(err), _ptr(dp), _ptr(tau),
                                                      ctypes.byref(bad))
    if rc != 0:
        msg = library().aligner_runtime_strerror(rc).decode()
        where = f" at epoch {bad.value} (t = {t[bad.value]:g} s)" if 0 <= bad.value < n else ""
        if rc == ERR_DIVERGED:
            # the slave INS left the master (aligner.core.errors.InsRunawayError: the remedy, and the
            # differential method's automatic feedback, are the Python runaway's)
            t1 = float(t[bad.value]) if 0 <= bad.value < n else float(t[-1])
            raise InsRunawayError(f"C runtime: {msg}{where}", "diverged", float(t[0]), t1)
        raise ValueError(f"C runtime: {msg}{where}")
    out = {"t_s": t, "acc_mps2": est[:, :3], "gyro_radps": est[:, 3:], "raw_acc_mps2": raw[:, :3],
           "raw_gyro_radps": raw[:, 3:], "eps_rad": err[:, :3], "dv_mps": err[:, 3:], "tau_s": tau}
    if dp is not None:
        out["dp"] = dp
    return out


def require_wgs84(gravity: str) -> None:
    """The C runtime's gravity is the generated WGS-84 Somigliana model only: another
    `gravity` setting is a ValueError naming it."""
    if gravity != "wgs84":
        refuse(f"gravity={gravity!r}", "with backend='c' (its gravity is the generated WGS-84 Somigliana model, "
               "gravity='wgs84'); use backend='python'")
