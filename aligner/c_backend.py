"""ctypes binding of the C runtime (c/aligner_runtime.{h,c}): aligner.estimate(...,
backend="c") runs the differential method's streaming pipeline in C.

The shared library is found, in this order: the path in $ALIGNER_C_LIBRARY; the one
`make c` builds (c/build/libaligner_runtime.so) if it is newer than every source; else
it is compiled on first use with gcc (or $CC) into a cache directory
($ALIGNER_CACHE_DIR, else $XDG_CACHE_HOME/aligner, else ~/.cache/aligner), named by a
hash of the sources and flags so an edited source is rebuilt. A missing compiler is a
RuntimeError that says what to install or set.

What the C backend computes is aligner/streaming.py's pipeline (causal INS, central
differences, generated bias solve, recursive low-pass), not the batch INS of
aligner/ins.py: the estimates agree with streaming.run to ~1e-15 relative and with
the default Python method to the accuracy of the two INS algorithms (c/README.md).
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from .settings import LOWPASS_GROWTH, LOWPASS_TAU_S

ROOT = Path(__file__).resolve().parent.parent
C_DIR = ROOT / "c"
GEN_DIR = ROOT / "generated" / "c"
SOURCES = (C_DIR / "aligner_runtime.c", GEN_DIR / "aligner_misalignment.c", GEN_DIR / "aligner_earth.c",
           GEN_DIR / "aligner_bias_solve.c")
HEADERS = (C_DIR / "aligner_runtime.h", GEN_DIR / "aligner_misalignment.h", GEN_DIR / "aligner_earth.h",
           GEN_DIR / "aligner_bias_solve.h")
PREBUILT = C_DIR / "build" / "libaligner_runtime.so"
#: the flags of c/Makefile's library build (strict C99, -O2) plus -fPIC -shared.
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-fPIC", "-shared")

SAMPLES = {"instant": 0, "mean-prev": 1, "mean-next": 2}
ORDERS = {"exact": 0, 1: 1, 2: 2}
SOLVES = {"nonlinear": 0, "linear": 1}
INITS = {"zero": 0, "first": 1}
ERRORS = {-1: "bad argument", -2: "non-finite input", -3: "time not increasing / master and slave epochs differ",
          -4: "the slave INS drifted beyond a small misalignment", -5: "fewer than 3 epochs",
          -6: "latitude at a pole", -7: "already finished"}


class Config(ctypes.Structure):
    """aligner_config_t."""
    _fields_ = [("lowpass_tau_s", ctypes.c_double), ("lowpass_growth", ctypes.c_double),
                ("lowpass_init", ctypes.c_int), ("misalignment_order", ctypes.c_int),
                ("solve", ctypes.c_int), ("imu_samples", ctypes.c_int)]


_lock = threading.Lock()
_lib = None


def cache_dir() -> Path:
    """Where the compiled library is cached."""
    if os.environ.get("ALIGNER_CACHE_DIR"):
        return Path(os.environ["ALIGNER_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "aligner"


def _digest(cc: str) -> str:
    h = hashlib.sha256()
    for p in SOURCES + HEADERS:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(" ".join((cc,) + CFLAGS).encode())
    return h.hexdigest()[:16]


def build(cc: str | None = None, out_dir: Path | None = None) -> Path:
    """Compile the runtime into a shared library (cached by source hash); its path.

    Raises RuntimeError when no C compiler is found or the compilation fails.
    """
    cc = cc or os.environ.get("CC") or "gcc"
    exe = shutil.which(cc)
    if exe is None:
        raise RuntimeError(
            f"the C backend needs a C compiler to build c/aligner_runtime.c on first use, and {cc!r} "
            "was not found: install gcc (e.g. apt-get install gcc), set CC to a C99 compiler, or "
            "point ALIGNER_C_LIBRARY at a prebuilt libaligner_runtime.so (`make c`)")
    out_dir = Path(out_dir) if out_dir is not None else cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"libaligner_runtime-{_digest(cc)}.so"
    if target.exists():
        return target
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    cmd = [exe, *CFLAGS, f"-I{C_DIR}", f"-I{GEN_DIR}", *map(str, SOURCES), "-o", tmp, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"building the C runtime failed ({' '.join(cmd)}):\n{proc.stderr}")
    os.replace(tmp, target)   # atomic: a concurrent build never sees a half-written file
    return target


def library_path() -> Path:
    """The shared library to load (module docstring for the order)."""
    env = os.environ.get("ALIGNER_C_LIBRARY")
    if env:
        return Path(env)
    if PREBUILT.exists():
        newest = max(p.stat().st_mtime for p in SOURCES + HEADERS)
        if PREBUILT.stat().st_mtime >= newest:
            return PREBUILT
    return build()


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
            lib.aligner_runtime_strerror.argtypes = [ctypes.c_int]
            lib.aligner_runtime_strerror.restype = ctypes.c_char_p
            _lib = lib
        return _lib


def make_config(lowpass_tau_s=LOWPASS_TAU_S, lowpass_growth=LOWPASS_GROWTH, lowpass_init="zero", misalignment_order="exact",
                solve="nonlinear", imu_samples="instant") -> Config:
    """An aligner_config_t from the Python setting names; ValueError for a value the C
    runtime does not offer."""
    order = int(misalignment_order) if misalignment_order in ("1", "2") else misalignment_order
    for name, val, table in (("lowpass_init", lowpass_init, INITS), ("misalignment_order", order, ORDERS),
                             ("solve", solve, SOLVES), ("imu_samples", imu_samples, SAMPLES)):
        if val not in table:
            raise ValueError(f"backend 'c': {name} must be one of {tuple(table)}, got {val!r}")
    if not (math.isfinite(lowpass_tau_s) and lowpass_tau_s > 0):
        raise ValueError(f"lowpass_tau_s must be a positive number, got {lowpass_tau_s!r}")
    if not (math.isfinite(lowpass_growth) and lowpass_growth >= 0):
        raise ValueError(f"lowpass_growth must be >= 0, got {lowpass_growth!r}")
    return Config(float(lowpass_tau_s), float(lowpass_growth), INITS[lowpass_init], ORDERS[order],
                  SOLVES[solve], SAMPLES[imu_samples])


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def run(master_nav, slave, **settings) -> dict:
    """The C runtime over one record, every epoch.

    master_nav: aligner.data.NavSolution on the slave's epochs (same t_s); slave: ImuData
    (its .samples unless settings has imu_samples). settings: make_config's. Returns
    arrays: t_s (N,); acc_mps2, gyro_radps (N, 3) filtered biases (body); raw_acc_mps2,
    raw_gyro_radps (N, 3) per-epoch; eps_rad (N, 3) NED rad; dv_mps (N, 3) NED m/s;
    tau_s (N,). Raises ValueError on bad data with the C runtime's message and epoch.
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
    rc = library().aligner_runtime_run(ctypes.byref(cfg), n, _ptr(t), _ptr(imu), _ptr(nav), _ptr(est), _ptr(raw),
                                       _ptr(err), _ptr(tau), ctypes.byref(bad))
    if rc != 0:
        msg = library().aligner_runtime_strerror(rc).decode()
        where = f" at epoch {bad.value} (t = {t[bad.value]:g} s)" if 0 <= bad.value < n else ""
        raise ValueError(f"C runtime: {msg}{where}")
    return {"t_s": t, "acc_mps2": est[:, :3], "gyro_radps": est[:, 3:], "raw_acc_mps2": raw[:, :3],
            "raw_gyro_radps": raw[:, 3:], "eps_rad": err[:, :3], "dv_mps": err[:, 3:], "tau_s": tau}


#: DifferentialSettings fields the C runtime implements (others must keep their defaults)
_C_SETTINGS = ("lowpass_tau_s", "lowpass_growth", "lowpass_init", "misalignment_order", "solve")


def estimate_differential_c(master, slave, **settings):
    """aligner.estimate(..., method="differential", backend="c"): the differential method
    with the C runtime (streaming INS, module docstring) as an EstimateResult.

    Same inputs and result layout as aligner.differential.estimate_differential: the
    master is resampled to the slave's epochs there too (common_epochs); sigma is the
    same noise-density propagation, computed in Python from the C per-epoch estimates.
    Settings it cannot honour (differentiator other than "central", solve "rootfinder",
    feedback_interval_s) are a ValueError; `ins` must be "streaming" if given.
    """
    from . import columns as C
    from . import differential as D
    from .io import require_duration
    from .result import bias_series, build_result

    D.refuse_unknowns(settings)
    ins = settings.pop("ins", "streaming")
    if ins != "streaming":
        raise ValueError(f"backend 'c' always runs the streaming INS; ins={ins!r} is the Python backend's")
    s = D.DifferentialSettings.from_kwargs(**settings)
    if s.differentiator != "central":
        raise ValueError("backend 'c' differentiates by central differences only (differentiator='central')")
    if s.solve == "rootfinder":
        raise ValueError("backend 'c' solves in closed form: solve='nonlinear' (what the rootfinder converges "
                         "to) or 'linear'")
    if s.feedback_interval_s is not None:
        raise ValueError("backend 'c' has no feedback; use the Python backend for feedback_interval_s")
    master, slave = D.common_epochs(master, slave)
    require_duration(slave, 4 * s.lowpass_tau_s,
                     f"differential estimator's low-pass filter (tau = {s.lowpass_tau_s:g} s, settled to 2 % "
                     "after 4 tau)")
    out = run(master.nav, slave, **{k: getattr(s, k) for k in _C_SETTINGS})
    t = out["t_s"]
    est = np.hstack([out["acc_mps2"], out["gyro_radps"]])
    raw = np.hstack([out["raw_acc_mps2"], out["raw_gyro_radps"]])
    a_lp, _ = D.lowpass_coefficients(t, s)
    dens = D.noise_density(t, raw)
    sig = D.filtered_sigma(t, a_lp, dens, est, s)
    final, final_sig = est[-1], sig[-1]
    obs = np.isfinite(final) & np.isfinite(final_sig)
    final_sig = np.where(obs, final_sig, np.nan)
    spread = D.spread_last_1s(t, est)
    extra = {
        "backend": "c",
        "backend_note": "C runtime c/aligner_runtime.c: streaming (causal) slave INS, epoch k's estimate "
                        "produced at sample k+1 (central difference); aligner/streaming.py is its Python twin",
        "sigma_note": D.SIGMA_NOTE,
        "noise_density_acc_mps2_rts": dens[:3],
        "noise_density_gyro_radps_rts": dens[3:],
        "lowpass_tau_final_s": float(out["tau_s"][-1]),
        "spread_last_1s_acc_mps2": spread[:3],
        "spread_last_1s_gyro_radps": spread[3:],
        "observable_note": "observable: the per-epoch solve's Jacobian is blockdiag(-C_hat, -C), orthogonal, so "
                           "the six biases are determined at every epoch; an axis is flagged False only if its "
                           "final estimate or sigma is not finite",
        **D.misalignment_series(t, out["eps_rad"], "result.details['eps_rad']"),
    }
    return build_result(
        "differential", bias_acc_mps2=final[:3], bias_gyro_radps=final[3:],
        sigma_bias_acc_mps2=final_sig[:3], sigma_bias_gyro_radps=final_sig[3:],
        observable={C.OBSERVABLE_BIAS_ACC: obs[:3], C.OBSERVABLE_BIAS_GYRO: obs[3:]},
        settings={**s.to_dict(), "imu_samples": slave.samples, "backend": "c", "ins": "streaming"},
        series=bias_series(t, est, sig), extra=extra, details=out)
