"""Shared by the generated-code tests: the symbolic families, random inputs in each
argument's physical range, and the generated C compiled and loaded through ctypes."""
from __future__ import annotations

import ctypes
import functools
import importlib
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GEN_C = ROOT / "generated" / "c"

#: argument name -> (low, high) of its uniform random draw; angles in rad.
RANGES = {
    "lat_rad": (-1.3, 1.3), "h_m": (-400.0, 12000.0),
    "v_ned_mps": (-250.0, 250.0), "f_b_mps2": (-30.0, 30.0), "w_ib_b_radps": (-3.0, 3.0),
    "eps_rad": (-0.05, 0.05), "dv_mps": (-2.0, 2.0), "eps_dot_radps": (-1e-3, 1e-3),
    "dv_dot_mps2": (-0.1, 0.1), "d_rpy_rad": (-0.05, 0.05),
    "b_gyro_guess_radps": (-1e-3, 1e-3), "b_acc_guess_mps2": (-0.5, 0.5),
    "dt_s": (1e-3, 0.1), "q_psd": (0.0, 1e-4),
    "flex_omega_radps": (0.5, 100.0), "flex_zeta": (0.01, 1.0),
}
RPY_RANGE = np.array([[-np.pi, np.pi], [-1.4, 1.4], [-np.pi, np.pi]])


def draw(arg, n: int, rng) -> np.ndarray:
    """n random values of an input Arg, shaped (n, *arg.shape)."""
    name = arg.name
    if name.startswith("rpy"):
        return rng.uniform(RPY_RANGE[:, 0], RPY_RANGE[:, 1], size=(n, 3))
    if name == "dp":
        return np.column_stack([rng.uniform(-1e-4, 1e-4, n), rng.uniform(-1e-4, 1e-4, n),
                                rng.uniform(-50, 50, n)])
    if name == "dcm_bn":
        from scipy.spatial.transform import Rotation
        return Rotation.random(n, random_state=rng.integers(2**31)).as_matrix()
    lo, hi = RANGES[name]
    return rng.uniform(lo, hi, size=(n, *arg.shape))


def draw_inputs(fn, n: int, rng) -> list[np.ndarray]:
    """Random values for all inputs of a GenFunction. The slave attitude is the master's
    plus up to 1 rad per angle: misalignments, not arbitrary rotation pairs (the log map
    is defined for rotations below pi and ill-conditioned at pi)."""
    derived = ("dcm_master", "dcm_slave", "sin_rpy", "cos_rpy", "sin_lat", "cos_lat")
    values = [None if a.name in derived else draw(a, n, rng) for a in fn.inputs]
    names = [a.name for a in fn.inputs]
    if "rpy_slave_rad" in names:
        m = values[names.index("rpy_master_rad")]
        values[names.index("rpy_slave_rad")] = m + rng.uniform(-1.0, 1.0, size=m.shape)
    if "dcm_master" in names:            # the two DCMs of such a pair of attitudes
        from scipy.spatial.transform import Rotation
        m = rng.uniform(RPY_RANGE[:, 0], RPY_RANGE[:, 1], size=(n, 3))
        for name, rpy in (("dcm_master", m), ("dcm_slave", m + rng.uniform(-1.0, 1.0, size=m.shape))):
            values[names.index(name)] = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    if "sin_rpy" in names:               # the sines and cosines of an attitude and of lat_rad
        rpy = rng.uniform(RPY_RANGE[:, 0], RPY_RANGE[:, 1], size=(n, 3))
        lo, hi = RANGES["lat_rad"]    # the latitude itself need not be an input
        lat = values[names.index("lat_rad")] if "lat_rad" in names else rng.uniform(lo, hi, n)
        for name, v in (("sin_rpy", np.sin(rpy)), ("cos_rpy", np.cos(rpy)), ("sin_lat", np.sin(lat)),
                        ("cos_lat", np.cos(lat))):
            values[names.index(name)] = v
    elif "sin_lat" in names:             # a latitude's sine and cosine alone (strapdown_earth_trig)
        lo, hi = RANGES["lat_rad"]
        lat = rng.uniform(lo, hi, n)
        values[names.index("sin_lat")], values[names.index("cos_lat")] = np.sin(lat), np.cos(lat)
    return values


@functools.lru_cache(maxsize=None)
def family(name: str):
    import derive.__main__  # noqa: F401  (registers FAMILIES)
    return getattr(importlib.import_module(f"derive.{name}"), name)()


def family_names() -> tuple[str, ...]:
    from derive.__main__ import FAMILIES
    return FAMILIES


def generated_python(name: str):
    return importlib.import_module(f"aligner.generated.{name}")


CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-fPIC", "-shared"]


def compile_c(out_dir: Path) -> ctypes.CDLL:
    """gcc all of generated/c into one shared library; failure shows the compiler output."""
    so = out_dir / "libaligner_generated.so"
    sources = sorted(str(p) for p in GEN_C.glob("*.c"))
    proc = subprocess.run(["gcc", *CFLAGS, "-I", str(GEN_C), *sources, "-o", str(so), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return ctypes.CDLL(str(so))


def c_function(lib: ctypes.CDLL, fn):
    """A Python callable for one GenFunction's C symbol, with its signature declared:
    scalars by value, arrays as double*; returns the outputs as numpy arrays."""
    cfn = getattr(lib, "aligner_" + fn.name)
    dp = ctypes.POINTER(ctypes.c_double)
    cfn.argtypes = [ctypes.c_double if a.shape == () else dp for a in fn.inputs] + [dp] * len(fn.outputs)
    cfn.restype = None

    def call(*values):
        args, keep = [], []
        for a, v in zip(fn.inputs, values):
            if a.shape == ():
                args.append(float(v))
            else:
                arr = np.ascontiguousarray(v, dtype=np.float64).reshape(-1)
                assert arr.size == a.size
                keep.append(arr)
                args.append(arr.ctypes.data_as(dp))
        outs = [np.zeros(a.size) for a in fn.outputs]
        cfn(*args, *[o.ctypes.data_as(dp) for o in outs])
        return [o.reshape(a.shape) for o, a in zip(outs, fn.outputs)]

    return call
