"""The CasADi JIT: CasADi Functions compiled to C with step loops into a cached shared library.

compile_functions(fns, name) generates the C of the Functions (casadi.CodeGenerator),
appends a C loop per Function that evaluates it over steps k0..k1-1 reading numpy arrays
in place (LOOP_MACRO), and compiles it with aligner.runtime.c_backend's compiler() ($CC
or gcc) into its cache_dir()/casadi-VERSION, keyed by the hash of the source, the
compiler and its flags (once per machine; concurrent processes build it once, under
aligner.core.cbuild.build_lock, and never see half a library). It returns the compiled Functions (casadi.external) and their loops
(:class:`StepLoop`), or the Functions themselves and None when there is no compiler or
ALIGNER_NO_JIT is set (then CasADi's virtual machine runs them).

A step Function's inputs are (theta, node a, midpoint, node b, 6x6 whitening, dt): the
loop feeds step k node k, midpoint k, node k+1, the k-th whitening and dt (aligner's
windowed estimator: aligner.estimators.windowed.model). A row Function's (kind "rows",
:class:`RowLoop`) are (a, row, b): the loop feeds row k of a (N, n) array between two
inputs shared by every row (the imu regression's sample and residual functions: theta,
the sample's columns, the whitening; aligner.estimators.imu_to_imu), and writes each
output of shape (R, C) into an (R, n, C) array.
"""
from __future__ import annotations

import os
from typing import Protocol

import casadi as ca
import numpy as np

from ..core.cbuild import build_lock, cache_dir, compiler

#: C loops appended to the generated source: evaluate one of the generated functions over
#: the steps k0..k1-1 reading the numpy arrays in place (row k of nodes / mids is node k's
#: column; wsqrt_columns()[k] the whitening's column-major 6x6), writing each step's
#: outputs one after the other or, with reduce, summing them in step order (as CasADi's
#: map with reduced outputs does). No conversion to casadi.DM, which costs ~60 ns a number
#: (~10 us a step, 2-4x the compiled step itself). loop_source instantiates it per Function.
#: what both loops share: the generated function's work buffers (at least N_ARG inputs
#: and n_out outputs) and `total` numbers of output scratch, freed at `done`
BUFFER_MACROS = r"""
#include <stdlib.h>
#define ALIGNER_BUFFERS(N_ARG) \
  const casadi_real** arg = malloc(sizeof(casadi_real*) * (sz_arg > N_ARG ? sz_arg : N_ARG)); \
  casadi_real** res = malloc(sizeof(casadi_real*) * (sz_res > n_out ? sz_res : n_out)); \
  casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw > 0 ? sz_iw : 1)); \
  casadi_real* w = malloc(sizeof(casadi_real) * (sz_w > 0 ? sz_w : 1)); \
  casadi_real* tmp = malloc(sizeof(casadi_real) * (total > 0 ? total : 1)); \
  if (!arg || !res || !iw || !w || !tmp) { ret = 2; goto done; }
#define ALIGNER_FREE \
done: \
  free(arg); free(res); free(iw); free(w); free(tmp); \
  return ret;
"""

LOOP_MACRO = BUFFER_MACROS + r"""
#define ALIGNER_LOOP(NAME) \
CASADI_SYMBOL_EXPORT int NAME##_loop(const casadi_real* theta, const casadi_real* nodes, \
    const casadi_real* mids, const casadi_real* wt, const casadi_real* dt, long long n_node, \
    long long k0, long long k1, long long n_out, const long long* size_out, casadi_real** out, \
    int reduce) { \
  casadi_int sz_arg, sz_res, sz_iw, sz_w; \
  long long k, i, j, total = 0, off; \
  int ret = 0; \
  NAME##_work(&sz_arg, &sz_res, &sz_iw, &sz_w); \
  for (i = 0; i < n_out; ++i) total += size_out[i]; \
  ALIGNER_BUFFERS(6) \
  if (reduce) for (i = 0; i < n_out; ++i) for (j = 0; j < size_out[i]; ++j) out[i][j] = 0; \
  for (k = k0; k < k1; ++k) { \
    arg[0] = theta; arg[1] = nodes + k * n_node; arg[2] = mids + k * n_node; \
    arg[3] = nodes + (k + 1) * n_node; arg[4] = wt + 36 * k; arg[5] = dt + k; \
    for (i = 0, off = 0; i < n_out; off += size_out[i], ++i) \
      res[i] = reduce ? tmp + off : out[i] + size_out[i] * (k - k0); \
    if (NAME(arg, res, iw, w, 0)) { ret = 1; break; } \
    if (reduce) for (i = 0, off = 0; i < n_out; off += size_out[i], ++i) \
      for (j = 0; j < size_out[i]; ++j) out[i][j] += tmp[off + j]; \
  } \
  ALIGNER_FREE \
}
"""

#: the C loop of a row Function (a, row, b) (kind "rows"): row k of `rows` (n_col numbers
#: each) between the shared a and b, each output of shape (R, C) scattered into an
#: (R, n, C) array, entry (i, c) of row k at i n C + k C + c: the layout of the rows'
#: outputs stacked along a middle axis, with no strided copy in numpy afterwards (the
#: column-major entries walked by column and row: no integer division per number; a row
#: vector output, (1, C), is written in its place directly: no copy)
ROW_LOOP_MACRO = BUFFER_MACROS + r"""
#define ALIGNER_ROWS(NAME) \
CASADI_SYMBOL_EXPORT int NAME##_rows(const casadi_real* a, const casadi_real* rows, const casadi_real* b, \
    long long n_col, long long n, long long n_out, const long long* n_row_out, const long long* n_col_out, \
    casadi_real** out) { \
  casadi_int sz_arg, sz_res, sz_iw, sz_w; \
  long long k, i, e, total = 0, off; \
  int ret = 0; \
  NAME##_work(&sz_arg, &sz_res, &sz_iw, &sz_w); \
  for (i = 0; i < n_out; ++i) total += n_row_out[i] * n_col_out[i]; \
  ALIGNER_BUFFERS(3) \
  for (k = 0; k < n; ++k) { \
    arg[0] = a; arg[1] = rows + k * n_col; arg[2] = b; \
    for (i = 0, off = 0; i < n_out; off += n_row_out[i] * n_col_out[i], ++i) \
      res[i] = n_row_out[i] == 1 ? out[i] + k * n_col_out[i] : tmp + off; \
    if (NAME(arg, res, iw, w, 0)) { ret = 1; break; } \
    for (i = 0, off = 0; i < n_out; off += n_row_out[i] * n_col_out[i], ++i) { \
      long long nr = n_row_out[i], nc = n_col_out[i], r, c; \
      if (nr == 1) continue; \
      for (c = 0, e = off; c < nc; ++c) for (r = 0; r < nr; ++r, ++e) out[i][r * n * nc + k * nc + c] = tmp[e]; \
    } \
  } \
  ALIGNER_FREE \
}
"""

#: the JIT's compiler flags besides the optimisation level (jit_flags()). -ffp-contract=off:
#: no multiply-add fused into one rounding, which GCC does by default outside ISO C mode
#: on targets that have the instruction (AArch64, x86 with -mfma) and clang within an
#: expression, and which would make the levels' numbers differ
JIT_FLAGS = ("-ffp-contract=off", "-fPIC", "-shared")
#: the optimisation levels $ALIGNER_JIT_OPT may name, and the default. Every level gives
#: the same numbers bit for bit (no multiply-add fused: JIT_FLAGS; no floating-point
#: operation reordered without -ffast-math; tests/test_windowed.py compares -O0 with
#: -O1): the level trades the build's time (gcc -O1 takes 30-50 s per
#: set of unknowns of the generated 1 MB source, -O0 about a fifth of that) against the
#: fit's speed (-O1 runs the step several times faster).
JIT_OPT_LEVELS = ("-O0", "-O1", "-O2")
JIT_OPT_DEFAULT = "-O1"


def jit_flags() -> tuple[str, ...]:
    """The flags the JIT compiles with: $ALIGNER_JIT_OPT (one of JIT_OPT_LEVELS, default
    JIT_OPT_DEFAULT) and JIT_FLAGS. ValueError naming the variable for another value."""
    opt = os.environ.get("ALIGNER_JIT_OPT") or JIT_OPT_DEFAULT
    if opt not in JIT_OPT_LEVELS:
        raise ValueError(f"$ALIGNER_JIT_OPT={opt!r}: the windowed JIT's optimisation level must be one of "
                         f"{', '.join(JIT_OPT_LEVELS)} (default {JIT_OPT_DEFAULT})")
    return (opt, *JIT_FLAGS)


def loop_source(names, kind: str = "step") -> str:
    """The C appended to the generated source: LOOP_MACRO and one NAME_loop per Function
    name (kind "step"), or ROW_LOOP_MACRO and one NAME_rows (kind "rows")."""
    if kind == "rows":
        return ROW_LOOP_MACRO + "".join(f"ALIGNER_ROWS({name})\n" for name in names)
    return LOOP_MACRO + "".join(f"ALIGNER_LOOP({name})\n" for name in names)


class StepData(Protocol):
    """What a step loop reads: nodes (N, n) and mids (N-1, n) C-contiguous float64 rows,
    dt_s (N-1,) s, and wsqrt_columns() (N-1, 6, 6) each step's whitening, column-major."""

    nodes: np.ndarray
    mids: np.ndarray
    dt_s: np.ndarray

    def wsqrt_columns(self) -> np.ndarray: ...


class StepLoop:
    """One generated function evaluated over steps by its C loop (see LOOP_MACRO)."""

    def __init__(self, lib, fn: ca.Function):
        import ctypes

        self.fn = getattr(lib, fn.name() + "_loop")
        p = ctypes.c_void_p
        self.fn.argtypes = [p, p, p, p, p, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_longlong,
                            ctypes.c_longlong, p, p, ctypes.c_int]
        self.fn.restype = ctypes.c_int
        self.name = fn.name()
        self.sizes = [int(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._sizes = (ctypes.c_longlong * len(self.sizes))(*self.sizes)
        self._ptrs = ctypes.c_void_p * len(self.sizes)

    def __call__(self, data: StepData, theta, k0: int, k1: int, reduce: bool):
        """The outputs over steps k0..k1-1: per step, (k1-k0, *column-major shape) arrays
        (an output of shape (r, c) comes as (n, c, r)), or summed, (shape) arrays."""
        theta = np.ascontiguousarray(theta, dtype=float)
        # prepare's arrays are C-contiguous float64 already (no copy then)
        nodes, mids, dt = (np.ascontiguousarray(x, dtype=float) for x in (data.nodes, data.mids, data.dt_s))
        wt = data.wsqrt_columns()
        n = k1 - k0
        if reduce:
            outs = [np.zeros(s) for s in self.sizes]
        else:
            outs = [np.empty((n, s)) for s in self.sizes]
        ptrs = self._ptrs(*[o.ctypes.data for o in outs])
        rc = self.fn(theta.ctypes.data, nodes.ctypes.data, mids.ctypes.data, wt.ctypes.data, dt.ctypes.data,
                     nodes.shape[1], k0, k1, len(outs), self._sizes, ptrs, int(reduce))
        if rc:
            raise RuntimeError(f"the compiled CasADi function {self.name} failed (code {rc})")
        if reduce:
            return [o.reshape(c, r).T if r * c == o.size else o for o, (r, c) in zip(outs, self.shapes)]
        return [o.reshape(n, c, r) for o, (r, c) in zip(outs, self.shapes)]


class RowLoop:
    """One generated row Function (a, row, b) evaluated over the rows of an array by its
    C loop (see ROW_LOOP_MACRO)."""

    def __init__(self, lib, fn: ca.Function):
        import ctypes

        self.fn = getattr(lib, fn.name() + "_rows")
        p = ctypes.c_void_p
        self.fn.argtypes = [p, p, p, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_longlong, p, p, p]
        self.fn.restype = ctypes.c_int
        self.name = fn.name()
        self.shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._rows_out = (ctypes.c_longlong * len(self.shapes))(*[r for r, _ in self.shapes])
        self._cols_out = (ctypes.c_longlong * len(self.shapes))(*[c for _, c in self.shapes])
        self._ptrs = ctypes.c_void_p * len(self.shapes)

    def __call__(self, a, rows, b) -> list:
        """The outputs of every row of rows (n, n_col), each output of shape (R, C) as an
        (R, n, C) array: entry [i, k, c] is the (i, c) entry of row k's output."""
        a, b = (np.ascontiguousarray(x, dtype=float) for x in (a, b))
        rows = np.ascontiguousarray(rows, dtype=float)
        n = len(rows)
        outs = [np.empty((r, n, c)) for r, c in self.shapes]
        ptrs = self._ptrs(*[o.ctypes.data for o in outs])
        rc = self.fn(a.ctypes.data, rows.ctypes.data, b.ctypes.data, rows.shape[1], n, len(outs),
                     self._rows_out, self._cols_out, ptrs)
        if rc:
            raise RuntimeError(f"the compiled CasADi function {self.name} failed (code {rc})")
        return outs


def compile_functions(fns: tuple, name: str, kind: str = "step") -> tuple:
    """(compiled, loops): the CasADi Functions fns (SX, each a step function, or with kind
    "rows" a row function, see the module docstring) compiled to C in one library, cache_dir()/casadi-VERSION/NAME_KEY.so
    ($CC or gcc, jit_flags(); KEY the hash of the generated source, the compiler and its
    flags, so it is built once per machine), as casadi.external Functions in fns's order,
    and their C loops (StepLoop, or RowLoop for kind "rows", in the same order; None if an
    output is sparse or the library does not load). No C compiler, ALIGNER_NO_JIT set, or a failed build: (fns,
    None), CasADi's virtual machine."""
    import ctypes
    import hashlib
    import os
    import shutil
    import subprocess
    import tempfile

    cc = compiler()
    exe = shutil.which(cc)
    if os.environ.get("ALIGNER_NO_JIT") or exe is None:
        return fns, None
    flags = jit_flags()
    try:
        tmp = tempfile.mkdtemp(prefix="aligner-cg-")
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for fn in fns:
            cg.add(fn)
        cg.generate(tmp + os.sep)
        src = os.path.join(tmp, f"{name}.c")
        with open(src, "a") as fh:
            fh.write(loop_source((fn.name() for fn in fns), kind))
        with open(src, "rb") as fh:
            key = hashlib.sha256(fh.read() + " ".join((cc,) + flags).encode()).hexdigest()[:16]
        cache = os.path.join(cache_dir(), f"casadi-{ca.__version__}")  # type: ignore[attr-defined]  # casadi's stubs omit it
        os.makedirs(cache, exist_ok=True)
        lib = os.path.join(cache, f"{name}_{key}.so")
        if not os.path.exists(lib):
            # one build per library however many processes want it (build_lock); the
            # temporary name and os.replace: a reader never sees half a library
            with build_lock(lib):
                if not os.path.exists(lib):
                    fd, part = tempfile.mkstemp(suffix=".so.tmp", dir=cache)
                    os.close(fd)
                    try:
                        subprocess.run([exe, *flags, src, "-o", part], check=True, capture_output=True)
                        os.replace(part, lib)
                    finally:
                        if os.path.exists(part):
                            os.unlink(part)
        shutil.rmtree(tmp, ignore_errors=True)
        compiled = tuple(ca.external(fn.name(), lib) for fn in fns)
    except (OSError, subprocess.CalledProcessError, RuntimeError):
        return fns, None
    loops = None
    if all(fn.sparsity_out(i).is_dense() for fn in fns for i in range(fn.n_out())):
        try:
            handle = ctypes.CDLL(lib)
            loop = RowLoop if kind == "rows" else StepLoop
            loops = tuple(loop(handle, fn) for fn in fns)
        except (OSError, AttributeError):
            loops = None
    return compiled, loops
