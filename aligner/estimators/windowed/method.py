"""The windowed least-squares estimator (method "windowed", CasADi): model, fit, windows.

The design (docs/formulation.md section 4.2) in full is docs/methods/windowed.md: the
slave INS's errors eps, dv against the master, their step increments whitened by the
sensor noise integrated over each step (the exact likelihood, so (J^T W J)^-1 is the
Cramer-Rao bound), the unknowns b_a, b_g and optionally mu, lever arm, time offset and
the axis matrices (docs/sensor-model.md), the flexure nuisance in the covariance,
Gauss-Newton over a batch, growing or sliding window, the causal bootstrap for large
biases, and the compiled step.

Public: :func:`estimate_windowed`, :func:`estimate_segment`, :func:`prepare`
(:class:`WindowedData`), :func:`gauss_newton`, :class:`GrowingWindow`,
:class:`SlidingWindow`; the noise of a grade comes from aligner.core.grades.noise_densities.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from collections import deque
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...core import columns as C
from ...core import earth
from ...core.data import ImuData, MasterData, NavState
from ...core.errors import InsRunawayError, MisalignmentLimitError
from ...core.grades import noise_densities
from ...core.ins import integrate
from ...core.misalignment import misalignment
from ...core.rotations import dcm_from_euler, expm_neg_skew_sx, wrap_pi
from ...core.samples import at_epochs, at_midpoints, derivative, derivative_t, is_uniform
from ...core.settings import WindowedSettings
from ...diagnostics.consistency import MAD_EFFICIENCY, check, fitted_residual_blocks_statistic, residual_blocks_statistic
from ...diagnostics.fisher import analyse
from ...diagnostics.metrics import robust_std
from ...generated import bias_solve_casadi as gen
from ...io.csv_files import resample_master, source_of
from ...records.gaps import bridged_step_variance
from ...records.segments import SegmentEstimate, matrix_to_sym, sym_to_matrix
from ...results.result import EstimateResult, build_result
from ...runtime.c_backend import cache_dir, compiler

#: unknowns, in order: name, axes, unit
#: (the axis matrices M_a, M_g: their six symmetric entries in aligner.records.segments.SYM_ORDER,
#: xx, yy, zz, xy, xz, yz, dimensionless; docs/sensor-model.md)
PARAMS = (("b_a", 3, "m/s^2"), ("b_g", 3, "rad/s"), ("mu", 3, "rad"), ("r", 3, "m"), ("tau", 1, "s"),
          ("M_a", 6, "1"), ("M_g", 6, "1"))
#: the axis-matrix entries' name suffixes, in SYM_ORDER
SYM_NAMES = ("xx", "yy", "zz", "xy", "xz", "yz")
PARAM_NAMES = tuple(f"{p}_{a}" for p, n, _ in PARAMS
                    for a in ("xyz" if n == 3 else SYM_NAMES if n == 6 else [""]))
PARAM_NAMES = tuple(n.rstrip("_") for n in PARAM_NAMES)
N_THETA = 25
SLICES = {"b_a": slice(0, 3), "b_g": slice(3, 6), "mu": slice(6, 9), "r": slice(9, 12), "tau": slice(12, 13),
          "M_a": slice(13, 19), "M_g": slice(19, 25)}

#: per-epoch data columns fed to the CasADi step (order matters; see _node_columns)
_NODE = (("rpy", 3), ("v", 3), ("lat", 1), ("h", 1), ("fs", 3), ("eps", 3), ("dv", 3), ("dp", 3),
         ("wm", 3), ("wm1", 3), ("wm2", 3), ("fm", 3), ("fm1", 3), ("fm2", 3))
_NODE_SIZE = sum(n for _, n in _NODE)
#: relinearise a chunk when the estimate has moved this many sigma from its point. The
#: model is affine in theta up to O(|mu|) (the expm of C_sb) and O(dt |F|) (the stage
#: coupling), both < 1e-2 here, so a linearisation point off by Delta costs < 1e-2 Delta:
#: at 3 sigma, < 0.03 sigma. (The final pass of the growing window is a full Gauss-Newton.)
RELINEARISE_SIGMA = 3.0


# ------------------------------------------------------------------------ CasADi model
def _split(col):
    out, i = {}, 0
    for name, n in _NODE:
        out[name] = col[i:i + n]
        i += n
    return out


def _sym(v):
    """The symmetric 3x3 (CasADi) of six SYM_ORDER entries xx, yy, zz, xy, xz, yz."""
    return ca.vertcat(ca.horzcat(v[0], v[3], v[4]), ca.horzcat(v[3], v[1], v[5]), ca.horzcat(v[4], v[5], v[2]))


def _sensor_errors(theta, d, axis_matrices: bool = False):
    """(dw, df): the slave's sensor error in slave axes predicted by theta at a node: the
    slave's measurement minus what an ideal slave (aligned with the master, at the
    master's position, on time) would read,

        df = (I + M_a) C_sb f_seen + b_a - f,   dw = (I + M_g) C_sb w_seen + b_g - w

    (docs/sensor-model.md section 1). axis_matrices False: M_a = M_g = 0 and they are not
    in the expression at all (the graph, and so the numbers, of the model without them)."""
    b_a, b_g, mu, r, tau = (theta[SLICES[k]] for k in ("b_a", "b_g", "mu", "r", "tau"))
    c_sb = expm_neg_skew_sx(mu)
    wm, fm = d["wm"], d["fm"]
    lever = ca.cross(d["wm1"], r) + ca.cross(wm, ca.cross(wm, r)) \
        - tau * (ca.cross(d["wm2"], r) + ca.cross(d["wm1"], ca.cross(wm, r)) + ca.cross(wm, ca.cross(d["wm1"], r)))
    f_seen = fm - d["fm1"] * tau + 0.5 * d["fm2"] * tau ** 2 + lever
    w_seen = wm - d["wm1"] * tau + 0.5 * d["wm2"] * tau ** 2
    f_sb, w_sb = ca.mtimes(c_sb, f_seen), ca.mtimes(c_sb, w_seen)
    if axis_matrices:
        f_sb = f_sb + ca.mtimes(_sym(theta[SLICES["M_a"]]), f_sb)
        w_sb = w_sb + ca.mtimes(_sym(theta[SLICES["M_g"]]), w_sb)
    df = f_sb + b_a - fm
    dw = w_sb + b_g - wm
    return dw, df


@functools.lru_cache(maxsize=None)
def _rate_function() -> ca.Function:
    """rates(node[_NODE_SIZE], dw[3], df[3]) -> x' (6): eps' rad/s, dv' m/s^2.

    The generated residual r(eps', dv') is affine in the rates: r = A x' + r(0), with A =
    blockdiag(J(eps), I), so x' = -A^-1 r(0)."""
    node = ca.SX.sym("node", _NODE_SIZE)
    dw, df = ca.SX.sym("dw", 3), ca.SX.sym("df", 3)
    xdot = ca.SX.sym("xdot", 6)
    d = _split(node)
    res = gen.bias_residual_nonlinear(d["rpy"], d["v"], d["lat"], d["h"], d["fs"], d["eps"], d["dv"],
                                      d["dp"], xdot[:3], xdot[3:], dw, df)
    res = ca.vertcat(*[res[i] for i in range(6)]) if not isinstance(res, (ca.SX,)) else res
    zero = ca.substitute(res, xdot, ca.DM.zeros(6))
    a_g = ca.jacobian(res[:3], xdot[:3])
    eps_dot = -ca.solve(a_g, zero[:3])
    dv_dot = -zero[3:]
    return ca.Function("error_rates", [node, dw, df], [ca.vertcat(eps_dot, dv_dot)])


@functools.lru_cache(maxsize=None)
def _step_function(active: tuple) -> ca.Function:
    """step(theta[N_THETA], a[_NODE_SIZE], m[_NODE_SIZE], b[_NODE_SIZE], wsqrt[6x6], dt) ->
    (r (6) whitened residual, J (6 x p) = d pred / d theta[active] whitened).

    Kutta's third-order step of the error ODE from the measured x_a (eps, dv of node a,
    epoch k) over [t_k, t_k+1], with the master data, slave f and dp of node a, the
    midpoint node m and node b (epoch k+1); each stage's state replaces the node's
    eps, dv. Its weights (1, 4, 1)/6 are Simpson's rule, exact for cubic forcing."""
    rates = _rate_function()
    theta = ca.SX.sym("theta", N_THETA)
    a, m, b = ca.SX.sym("a", _NODE_SIZE), ca.SX.sym("m", _NODE_SIZE), ca.SX.sym("b", _NODE_SIZE)
    wsqrt = ca.SX.sym("wsqrt", 6, 6)
    dt = ca.SX.sym("dt")
    da, dm, db = _split(a), _split(m), _split(b)
    x_a = ca.vertcat(da["eps"], da["dv"])
    x_b = ca.vertcat(db["eps"], db["dv"])
    off = {name: sum(s for _, s in _NODE[:j]) for j, (name, _) in enumerate(_NODE)}

    def with_state(node, x):
        return ca.vertcat(node[:off["eps"]], x, node[off["dp"]:])

    am = any(active[SLICES["M_a"].start:])     # the axis matrices in the graph only when estimated
    k1 = rates(a, *_sensor_errors(theta, da, am))
    k2 = rates(with_state(m, x_a + 0.5 * dt * k1), *_sensor_errors(theta, dm, am))
    k3 = rates(with_state(b, x_a + dt * (2 * k2 - k1)), *_sensor_errors(theta, db, am))
    x_pred = x_a + dt / 6.0 * (k1 + 4 * k2 + k3)
    r = ca.mtimes(wsqrt, x_b - x_pred)
    idx = [i for i, on in enumerate(active) if on]
    jac = -ca.jacobian(r, ca.vertcat(*[theta[i] for i in idx]))
    return ca.Function("windowed_step", [theta, a, m, b, wsqrt, dt], [r, jac])


@functools.lru_cache(maxsize=None)
def _residual_function(active: tuple) -> ca.Function:
    """residual(theta, a, m, b, wsqrt, dt) -> r (6): the step's whitened residual alone
    (the noise estimate and the consistency check need no Jacobian: a fraction of the
    step function's cost)."""
    step = _step_function(active)
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    r, _ = step(*ins)
    return ca.Function("windowed_residual", ins, [r])


@functools.lru_cache(maxsize=None)
def _normal_function(active: tuple) -> ca.Function:
    """normal(theta, a, m, b, wsqrt, dt) -> (J^T J (p x p), J^T r (p), r^T r) of one step."""
    step = _step_function(active)
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    r, j = step(*ins)
    return ca.Function("windowed_normal", ins, [ca.mtimes(j.T, j), ca.mtimes(j.T, r), ca.dot(r, r)])


#: C loops appended to the generated source: evaluate one of the generated functions over
#: the steps k0..k1-1 reading the numpy arrays in place (row k of nodes / mids is node k's
#: column; wsqrt_columns()[k] the whitening's column-major 6x6), writing each step's
#: outputs one after the other or, with reduce, summing them in step order (as CasADi's
#: map with reduced outputs does). No conversion to casadi.DM, which costs ~60 ns a number
#: (~10 us a step, 2-4x the compiled step itself).
_LOOP_C = r"""
#include <stdlib.h>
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
  const casadi_real** arg = malloc(sizeof(casadi_real*) * (sz_arg > 6 ? sz_arg : 6)); \
  casadi_real** res = malloc(sizeof(casadi_real*) * (sz_res > n_out ? sz_res : n_out)); \
  casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw > 0 ? sz_iw : 1)); \
  casadi_real* w = malloc(sizeof(casadi_real) * (sz_w > 0 ? sz_w : 1)); \
  casadi_real* tmp = malloc(sizeof(casadi_real) * (total > 0 ? total : 1)); \
  if (!arg || !res || !iw || !w || !tmp) { ret = 2; goto done; } \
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
done: \
  free(arg); free(res); free(iw); free(w); free(tmp); \
  return ret; \
}
ALIGNER_LOOP(windowed_step)
ALIGNER_LOOP(windowed_normal)
ALIGNER_LOOP(windowed_residual)
"""

#: the JIT's compiler flags (the same as before it took $CC: -O1 keeps gcc's arithmetic)
_JIT_FLAGS = ("-O1", "-fPIC", "-shared")

#: the generated functions, in the order of _compiled_step's tuple
_FUNCTION_NAMES = ("windowed_step", "windowed_normal", "windowed_residual")


class _Loop:
    """One generated function evaluated over steps by its C loop (see _LOOP_C)."""

    def __init__(self, lib, fn: ca.Function):
        import ctypes

        self.fn = getattr(lib, fn.name() + "_loop")
        p = ctypes.c_void_p
        self.fn.argtypes = [p, p, p, p, p, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_longlong,
                            ctypes.c_longlong, p, p, ctypes.c_int]
        self.fn.restype = ctypes.c_int
        self.sizes = [int(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.shapes = [fn.size_out(i) for i in range(fn.n_out())]
        self._sizes = (ctypes.c_longlong * len(self.sizes))(*self.sizes)
        self._ptrs = ctypes.c_void_p * len(self.sizes)

    def __call__(self, data: "WindowedData", theta, k0: int, k1: int, reduce: bool):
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
            raise RuntimeError(f"the compiled windowed step failed (code {rc})")
        if reduce:
            return [o.reshape(c, r).T if r * c == o.size else o for o, (r, c) in zip(outs, self.shapes)]
        return [o.reshape(n, c, r) for o, (r, c) in zip(outs, self.shapes)]


@functools.lru_cache(maxsize=None)
def _compiled_step(active: tuple) -> tuple:
    """The step, normal-equation and residual functions compiled to C ($CC or gcc, -O1,
    once per machine, cached in aligner.runtime.c_backend.cache_dir()/casadi-VERSION keyed by the
    hash of the generated source, the compiler and its flags):
    4-5x faster than CasADi's virtual machine, as casadi.external Functions. Falls back
    to the virtual machine if there is no C compiler or ALIGNER_NO_JIT is set."""
    return _compiled(active)[0]


@functools.lru_cache(maxsize=None)
def _compiled_loops(active: tuple):
    """The compiled functions' C loops (_Loop, in _FUNCTION_NAMES order), or None when
    they are not compiled (then the CasADi map of _compiled_step's functions is used)."""
    return _compiled(active)[1]


@functools.lru_cache(maxsize=None)
def _compiled(active: tuple):
    import ctypes
    import hashlib
    import os
    import shutil
    import subprocess
    import tempfile

    fns = (_step_function(active), _normal_function(active), _residual_function(active))
    cc = compiler()
    exe = shutil.which(cc)
    if os.environ.get("ALIGNER_NO_JIT") or exe is None:
        return fns, None
    try:
        tmp = tempfile.mkdtemp(prefix="aligner-cg-")
        cg = ca.CodeGenerator("windowed_step.c", {"with_header": False})
        for fn in fns:
            cg.add(fn)
        cg.generate(tmp + os.sep)
        src = os.path.join(tmp, "windowed_step.c")
        with open(src, "a") as fh:
            fh.write(_LOOP_C)
        with open(src, "rb") as fh:
            key = hashlib.sha256(fh.read() + " ".join((cc,) + _JIT_FLAGS).encode()).hexdigest()[:16]
        cache = os.path.join(cache_dir(), f"casadi-{ca.__version__}")  # type: ignore[attr-defined]  # casadi's stubs omit it
        os.makedirs(cache, exist_ok=True)
        lib = os.path.join(cache, f"windowed_step_{key}.so")
        if not os.path.exists(lib):
            part = lib + f".{os.getpid()}.tmp"
            subprocess.run([exe, *_JIT_FLAGS, src, "-o", part], check=True, capture_output=True)
            os.replace(part, lib)  # atomic: concurrent processes never see half a library
        shutil.rmtree(tmp, ignore_errors=True)
        compiled = tuple(ca.external(name, lib) for name in _FUNCTION_NAMES)
    except (OSError, subprocess.CalledProcessError, RuntimeError):
        return fns, None
    loops = None
    if all(fn.sparsity_out(i).is_dense() for fn in fns for i in range(fn.n_out())):
        try:
            handle = ctypes.CDLL(lib)
            loops = tuple(_Loop(handle, fn) for fn in fns)
        except (OSError, AttributeError):
            loops = None
    return compiled, loops


@functools.lru_cache(maxsize=256)
def _mapped(n: int, active: tuple) -> ca.Function:
    return _compiled_step(active)[0].map(n, "serial")


@functools.lru_cache(maxsize=256)
def _mapped_residual(n: int, active: tuple) -> ca.Function:
    return _compiled_step(active)[2].map(n, "serial")


@functools.lru_cache(maxsize=256)
def _mapped_normal(n: int, active: tuple) -> ca.Function:
    """The normal equations summed over n steps (theta broadcast, outputs reduced)."""
    return _compiled_step(active)[1].map("windowed_normal_map", "serial", n, [0], [0, 1, 2])


# ------------------------------------------------------------------------ data helpers
def master_kinematics(master: MasterData, t_s: np.ndarray, samples: str, gravity: str = "wgs84"):
    """The master's body specific force f (m/s^2) and rate w_ib_b (rad/s) at the epochs
    t_s, instant values, with their first and second time derivatives: a dict of (N, 3)
    arrays f, f1, f2, w, w1, w2 (body axes). From the master IMU when it has one (sample
    meaning `samples`), otherwise from its navigation solution (the inverse of the
    mechanization with velocity and attitude rates by 4th-order central differences)."""
    t_s = np.asarray(t_s, dtype=float)
    if is_uniform(t_s):
        dt = float(np.median(np.diff(t_s)))
        derivative_of = lambda x: derivative(x, dt)  # noqa: E731
    else:                                            # jitter, bridged drop-outs: the real steps
        derivative_of = lambda x: derivative_t(t_s, x)  # noqa: E731
    if master.imu is not None:
        t_imu = np.asarray(master.imu.t_s, dtype=float)
        f = at_epochs(master.imu.f_b_mps2, samples, order=4, t_s=t_imu)
        w = at_epochs(master.imu.w_ib_b_radps, samples, order=4, t_s=t_imu)
    else:
        nav = master.nav
        c = dcm_from_euler(nav.rpy_rad)
        v = nav.v_ned_mps
        w_ie = earth.earth_rate_ned_radps(nav.lat_rad)
        w_en = earth.transport_rate_ned_radps(nav.lat_rad, nav.h_m, v)
        f_n = derivative_of(v) + np.cross(2 * w_ie + w_en, v) - earth.gravity_ned_mps2(nav.lat_rad, nav.h_m, gravity)
        f = np.einsum("nji,nj->ni", c, f_n)
        # body rate w.r.t. n from dC/dt: [w_nb x] = C^T C'
        c_dot = derivative_of(c.reshape(len(c), 9)).reshape(-1, 3, 3)
        om = np.einsum("nji,njk->nik", c, c_dot)
        w_nb = 0.5 * np.stack([om[:, 2, 1] - om[:, 1, 2], om[:, 0, 2] - om[:, 2, 0],
                               om[:, 1, 0] - om[:, 0, 1]], axis=-1)
        w = w_nb + np.einsum("nji,nj->ni", c, w_ie + w_en)
    f1, w1 = derivative_of(f), derivative_of(w)
    return dict(f=f, f1=f1, f2=derivative_of(f1), w=w, w1=w1, w2=derivative_of(w1))


@dataclass
class WindowedData:
    """Everything the estimator reads, on common epochs t_s (N,), s.

    nodes: (N, _NODE_SIZE) the per-epoch columns of _NODE (master attitude rad, NED
    velocity m/s, lat rad, h m, slave f instant m/s^2, eps rad, dv m/s, dp, master body
    w, w', w'' rad/s.., f, f', f'' m/s^2..); mids: (N-1, _NODE_SIZE) the same at the step
    midpoints; wsqrt: (N-1, 6, 6) the whitening of each
    step; dt_s: (N-1,) steps, s (each its own: jitter, bridged drop-outs). noise: (N_a, N_g)
    densities used. c_bn_start: (N-1, 3, 3) C_b^n at the start of each step (set_noise
    resolves the noise in body axes with it). step_variance: (N-1,) the variance of each
    step's noise over that of a step of measured samples (1, or more for a step that
    integrates a bridged sample: :func:`aligner.records.gaps.bridged_step_variance`); None = all 1.
    """

    t_s: np.ndarray
    nodes: np.ndarray
    mids: np.ndarray
    wsqrt: np.ndarray
    dt_s: np.ndarray
    n_acc: np.ndarray
    n_gyro: np.ndarray
    noise_source: str
    c_bn_start: np.ndarray
    step_variance: np.ndarray | None = None

    def casadi_inputs(self, k0: int, k1: int) -> tuple:
        """(a, m, b, w, dt): the CasADi map inputs of steps k0..k1-1 (nodes k0.., midpoints,
        nodes k0+1.., the whitening stacked [W_k0 W_k0+1 ...], the steps) as numpy arrays."""
        n = k1 - k0
        return (self.nodes[k0:k1].T, self.mids[k0:k1].T, self.nodes[k0 + 1:k1 + 1].T,
                self.wsqrt[k0:k1].transpose(1, 0, 2).reshape(6, 6 * n), self.dt_s[k0:k1][None, :])

    def wsqrt_columns(self) -> np.ndarray:
        """(N-1, 6, 6) each step's whitening transposed, C-contiguous: the column-major
        6x6 the compiled loops read in place. Follows wsqrt by identity (set_noise
        replaces wsqrt; it is never changed in place once evaluated)."""
        cache = self.__dict__.get("_wsqrt_t")
        if cache is None or cache[0] is not self.wsqrt:
            cache = (self.wsqrt, np.ascontiguousarray(np.swapaxes(self.wsqrt, 1, 2)))
            self.__dict__["_wsqrt_t"] = cache
        return cache[1]

    def step_weight(self) -> np.ndarray:
        """(N-1,) dt_k times the step's variance factor: Q_k = N^2 dt_k v_k, s."""
        return self.dt_s if self.step_variance is None else self.dt_s * self.step_variance


#: master steps left out at each end of a resampled master (slave_errors): the rotation
#: spline's end error, O(h^2) at the end knot, is below 1e-3 of it after 5 knots
MASTER_END_STEPS = 5


def slave_errors(master: MasterData, slave: ImuData, gravity: str = "wgs84"):
    """Run the slave INS from the master's state at the first common epoch and return
    (master on the slave epochs, slave NavSolution, eps (N,3) rad, dv (N,3) m/s, dp (N,3))."""
    t = np.asarray(slave.t_s, dtype=float)
    tm = np.asarray(master.nav.t_s, dtype=float)
    keep = (t >= tm[0]) & (t <= tm[-1])
    if (not (len(tm) == len(t) and np.array_equal(tm, t)) and len(tm) > 4 * MASTER_END_STEPS and len(t) > 1
            and np.median(np.diff(tm)) > 0.5 * np.median(np.diff(t))):
        # master resampled: the rotation spline is O(h^4) inside but O(h^2) near its ends
        # (natural end conditions; the error decays by ~2 - sqrt(3) per knot inward). The
        # windowed fit weighs every attitude increment, so the epochs within
        # MASTER_END_STEPS master steps of the master's ends are left out (a 50-Hz
        # master's end-step attitude error, ~1e-7 rad, put a paper-grade gyro bias 17
        # sigma off). Inside a long record the master carries margin beyond each
        # segment (aligner.records.segments), and nothing is lost; a master much faster than the
        # slave (step under half the slave's) has an end error h^2 too small to matter.
        keep &= (t >= tm[MASTER_END_STEPS]) & (t <= tm[-1 - MASTER_END_STEPS])
    if keep.sum() < 3:
        raise ValueError("master and slave share fewer than 3 epochs")
    if not keep.all():
        slave = slave.subset(keep)
        t = slave.t_s
    if len(tm) == len(t) and np.array_equal(tm, t):
        m = master
    else:
        m = resample_master(master, t, attitude="spline")
    nav = m.nav
    init = NavState(rpy_rad=nav.rpy_rad[0].copy(), v_ned_mps=nav.v_ned_mps[0].copy(),
                    lat_rad=float(nav.lat_rad[0]), lon_rad=float(nav.lon_rad[0]), h_m=float(nav.h_m[0]))
    sl = integrate(t, slave.f_b_mps2, slave.w_ib_b_radps, init, imu_samples=slave.samples, gravity=gravity)
    try:
        eps = misalignment(nav.rpy_rad, sl.rpy_rad, order="exact")
    except MisalignmentLimitError as exc:
        # a runaway: aligner.estimators.breakdown names the remedy, whichever check saw it first
        raise InsRunawayError.misalignment(source_of(slave), exc, t[0], t[-1]) from None
    dv = sl.v_ned_mps - nav.v_ned_mps
    dp = np.stack([sl.lat_rad - nav.lat_rad, wrap_pi(sl.lon_rad - nav.lon_rad), sl.h_m - nav.h_m], axis=-1)
    return m, slave, sl, eps, dv, dp


def prepare(master: MasterData, slave: ImuData, *, n_acc=None, n_gyro=None, need_kinematics=False,
            noise_source="given", gravity: str = "wgs84") -> WindowedData:
    """Slave INS, errors and the per-epoch CasADi inputs (see WindowedData).

    The slave's epochs may be at any steps (jitter, bridged drop-outs: every step uses its
    own; bridged flags weigh the steps, :func:`aligner.records.gaps.bridged_step_variance`); the master is resampled
    to them. n_acc (m/s/sqrt(s)), n_gyro (rad/sqrt(s)): (3,) noise densities; None:
    estimated from the record (see :func:`estimate_noise`)."""
    m, slave, _, eps, dv, dp = slave_errors(master, slave, gravity)
    # The generated residual's Rodrigues terms are if_else(|eps|^2 < 1e-6, series, exact)
    # and CasADi evaluates both branches: at eps = 0 exactly (the transfer epoch) the
    # exact branch's 1/|eps|^2 makes the Jacobian NaN. 1e-15 rad instead of 0 changes the
    # prediction by ~1e-15 of a step's noise.
    zero = np.linalg.norm(eps, axis=1) == 0.0
    eps = eps.copy()
    eps[zero, 0] = 1e-15
    t = np.asarray(slave.t_s, dtype=float)
    dt = np.diff(t)
    nav = m.nav
    n = len(t)
    # every conversion on the real steps (identical to the uniform formulas on a uniform grid)
    fs = at_epochs(slave.f_b_mps2, slave.samples, order=4, t_s=t)
    if need_kinematics:
        kin = master_kinematics(m, t, m.imu.samples if m.imu is not None else C.INSTANT, gravity)
    else:
        z = np.zeros((n, 3))
        kin = dict(f=z, f1=z, f2=z, w=z, w1=z, w2=z)
    nodes = np.concatenate([nav.rpy_rad, nav.v_ned_mps, nav.lat_rad[:, None], nav.h_m[:, None], fs, eps, dv, dp,
                            kin["w"], kin["w1"], kin["w2"], kin["f"], kin["f1"], kin["f2"]], axis=1)
    assert nodes.shape[1] == _NODE_SIZE
    # midpoints: attitude by RotationSpline (O(h^4) inside), the rest by the 4-point
    # midpoint formula; eps, dv there are placeholders (the step uses its stage state)

    t_mid = 0.5 * (t[:-1] + t[1:])
    rpy_mid = resample_master(MasterData(nav=nav, imu=None, source=m.source), t_mid, attitude="spline").nav.rpy_rad
    inst = lambda x: at_midpoints(x, C.INSTANT, order=4, t_s=t)  # noqa: E731
    mids = np.concatenate([rpy_mid, inst(nav.v_ned_mps), inst(nav.lat_rad[:, None]), inst(nav.h_m[:, None]),
                           at_midpoints(slave.f_b_mps2, slave.samples, order=4, t_s=t), inst(eps), inst(dv),
                           0.5 * (dp[:-1] + dp[1:])] + [inst(kin[k]) for k in ("w", "w1", "w2", "f", "f1", "f2")],
                          axis=1)
    c = dcm_from_euler(nav.rpy_rad[:-1])
    data = WindowedData(t_s=t, nodes=np.ascontiguousarray(nodes), mids=np.ascontiguousarray(mids),
                        wsqrt=np.zeros((n - 1, 6, 6)), dt_s=dt, n_acc=None, n_gyro=None, noise_source=noise_source,  # type: ignore[arg-type]  # set_noise sets them below
                        c_bn_start=c, step_variance=bridged_step_variance(slave.bridged, slave.samples))
    if n_acc is None or n_gyro is None:
        na, ng = estimate_noise(data)
        n_acc = na if n_acc is None else n_acc
        n_gyro = ng if n_gyro is None else n_gyro
        data.noise_source = "estimated from the record (robust block sums of the step residuals)"
    set_noise(data, n_acc, n_gyro)
    return data


def set_noise(data: WindowedData, n_acc, n_gyro) -> None:
    """Whitening Q_k^(-1/2) = (dt_k v_k)^(-1/2) blockdiag(diag(1/N_g) C_k^T, diag(1/N_a) C_k^T),
    dt_k the step's own length and v_k its variance factor (WindowedData.step_variance:
    a step that integrates a bridged sample weighs less)."""
    n_acc = np.broadcast_to(np.asarray(n_acc, dtype=float), (3,)).copy()
    n_gyro = np.broadcast_to(np.asarray(n_gyro, dtype=float), (3,)).copy()
    ct = np.swapaxes(data.c_bn_start, 1, 2)
    w = np.zeros((len(data.dt_s), 6, 6))
    s = 1.0 / np.sqrt(data.step_weight())[:, None, None]
    w[:, :3, :3] = ct / n_gyro[None, :, None] * s
    w[:, 3:, 3:] = ct / n_acc[None, :, None] * s
    data.wsqrt = w
    data.n_acc, data.n_gyro = n_acc, n_gyro


#: steps summed per block of the noise estimate and of the consistency check
NOISE_BLOCK = 20
#: relative change of every noise density below which fit and noise have converged
NOISE_TOLERANCE = 0.01
#: at most this many fit / noise rounds (each a batch Gauss-Newton solve)
NOISE_ROUNDS = 6


def estimate_noise(data: WindowedData, block: int = NOISE_BLOCK, theta=None, active=None):
    """Noise densities (N_a, N_g) (3,) each from the record: the unweighted step residuals
    (resolved in body axes with the master attitude) at theta (N_THETA,) with the unknowns in
    `active`, summed over blocks of `block` steps (the long-run variance, which is what
    the bias estimate feels: with "instant" samples the INS's cubic sample model
    correlates neighbouring steps, and single steps would read N low by ~sqrt(0.59)),
    N^2 = var(block sum / sqrt(block duration)), per axis. The variance is robust: the median
    absolute deviation of the block sums about their median, over 0.6745 (outliers and a
    few bad blocks do not inflate it). Each block's duration is the sum of its own steps
    (times their variance factors, WindowedData.step_variance). theta None: at theta = 0 with the biases removed
    by a straight-line fit per axis (the start, before any fit)."""
    saved = data.wsqrt
    ct = np.swapaxes(data.c_bn_start, 1, 2)
    data.wsqrt = np.zeros((len(data.dt_s), 6, 6))
    data.wsqrt[:, :3, :3] = ct
    data.wsqrt[:, 3:, 3:] = ct
    if theta is None:
        act = np.zeros(N_THETA, bool)
        act[:6] = True
        th = np.zeros(N_THETA)
    else:
        act, th = np.asarray(active, dtype=bool), np.asarray(theta, dtype=float)
    try:
        r = step_residuals(data, th, active=act)
    finally:
        data.wsqrt = saved
    nb = len(r) // block
    if nb < 4:
        raise ValueError("record too short to estimate the noise; give the noise densities or a grade")
    # each block sum over the root of its own duration (times the steps' variance
    # factors: bridged samples), so that every block has variance N^2
    # factors: bridged samples), so that every block has variance N^2 (on a uniform grid
    # the same as the common block duration, block x mean step, which is kept there)
    uniform = data.step_variance is None and is_uniform(data.t_s)
    sums = r[:nb * block].reshape(nb, block, 6).sum(axis=1)
    if not uniform:
        duration = data.step_weight()[:nb * block].reshape(nb, block).sum(axis=1)
        sums = sums / np.sqrt(duration)[:, None]
    if theta is None:
        tb = np.arange(nb, dtype=float)
        sums = sums - np.stack([np.polyval(np.polyfit(tb, sums[:, j], 1), tb) for j in range(6)], axis=1)
    out = robust_std(sums)
    if uniform:
        out = out / math.sqrt(block * float(np.mean(data.dt_s)))
    return out[3:], out[:3]


def converged_noise(data: WindowedData, active, max_iter: int = 8):
    """Fit and noise iterated until both are stable: a batch Gauss-Newton fit with the
    current noise, the noise re-estimated from the residuals at that fit
    (:func:`estimate_noise`), until no density moves by more than NOISE_TOLERANCE
    (at most NOISE_ROUNDS rounds). The unmodelled part of the residuals at theta = 0
    (a mounting misalignment times the specific force, a lever arm) is then fitted, not
    taken for noise. Sets data's noise; returns (theta (N_THETA,), rounds)."""
    theta = None
    for rounds in range(1, NOISE_ROUNDS + 1):
        theta, _, _ = gauss_newton(data, active, theta0=theta, max_iter=max_iter)
        na, ng = estimate_noise(data, theta=theta, active=active)
        change = max(float(np.max(np.abs(na / data.n_acc - 1))), float(np.max(np.abs(ng / data.n_gyro - 1))))
        set_noise(data, na, ng)
        if change <= NOISE_TOLERANCE:
            break
    return theta, rounds


def evaluate_steps(data: WindowedData, theta: np.ndarray, k0: int, k1: int, active=None):
    """Whitened residuals r (k1-k0, 6) and Jacobians J = d pred / d theta (k1-k0, 6, N_THETA)
    of steps k0..k1-1 (step k from epoch k to k+1), at theta (N_THETA,); columns of unknowns
    not in `active` (bool (N_THETA,), default all) are zero."""
    n = k1 - k0
    if n <= 0:
        return np.zeros((0, 6)), np.zeros((0, 6, N_THETA))
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    p = sum(act)
    loops = _compiled_loops(act)
    if loops is not None:
        r, j = loops[0](data, theta, k0, k1, reduce=False)      # (n, 1, 6), (n, p, 6)
        r, jj = r[:, 0, :], j.transpose(0, 2, 1)
    else:
        # CasADi stacks mapped matrix inputs horizontally: [W_0 W_1 ...], each 6x6
        r, j = _mapped(n, act)(theta, *data.casadi_inputs(k0, k1))
        r = np.asarray(r).T
        jj = np.asarray(j).reshape(6, n, p).transpose(1, 0, 2)
    if p == N_THETA:
        return r, jj
    j = np.zeros((n, 6, N_THETA))
    j[:, :, list(np.flatnonzero(act))] = jj
    return r, j


def step_residuals(data: WindowedData, theta: np.ndarray, k0: int = 0, k1: int | None = None, active=None,
                   chunk_steps: int = 2000) -> np.ndarray:
    """Whitened residuals r (k1-k0, 6) of steps k0..k1-1 at theta (N_THETA,), without the
    Jacobian (the same numbers as evaluate_steps's r), chunk_steps steps per CasADi call."""
    k1 = len(data.dt_s) if k1 is None else k1
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    loops = _compiled_loops(act)
    if loops is not None:
        return loops[2](data, theta, k0, k1, reduce=False)[0][:, 0, :] if k1 > k0 else np.zeros((0, 6))
    out = np.empty((max(k1 - k0, 0), 6))
    for s in range(k0, k1, chunk_steps):
        e = min(s + chunk_steps, k1)
        n = e - s
        r = _mapped_residual(n, act)(theta, *data.casadi_inputs(s, e))
        out[s - k0:e - k0] = np.asarray(r).T
    return out


# ------------------------------------------------------------------------ the solver
@dataclass
class Chunk:
    """Normal equations of the steps k0..k1-1 linearised at theta_lin: H = sum J^T J,
    g = sum J^T r (r, J whitened, J = d pred / d theta), rtr = sum r^T r."""

    k0: int
    k1: int
    theta_lin: np.ndarray
    h: np.ndarray
    g: np.ndarray
    rtr: float


def normal_equations(data: WindowedData, theta, k0: int, k1: int, active=None):
    """(H (N_THETA, N_THETA), g (N_THETA,), rtr) = (sum J^T J, sum J^T r, sum r^T r) of steps k0..k1-1 at
    theta, summed inside CasADi; rows/columns of inactive unknowns are zero."""
    act = tuple(bool(x) for x in (np.ones(N_THETA, bool) if active is None else active))
    idx = np.flatnonzero(act)
    h, g = np.zeros((N_THETA, N_THETA)), np.zeros(N_THETA)
    n = k1 - k0
    if n <= 0:
        return h, g, 0.0
    loops = _compiled_loops(act)
    if loops is not None:
        hh, gg, rr = loops[1](data, theta, k0, k1, reduce=True)
    else:
        hh, gg, rr = _mapped_normal(n, act)(theta, *data.casadi_inputs(k0, k1))
    h[np.ix_(idx, idx)] = np.asarray(hh)
    g[idx] = np.asarray(gg).ravel()
    return h, g, float(np.asarray(rr).item())


def _chunk(data, theta, k0, k1, active=None) -> Chunk:
    # r(theta + d) ~ r - J d  (J = d pred / d theta)
    h, g, rtr = normal_equations(data, theta, k0, k1, active)
    return Chunk(k0, k1, np.asarray(theta, dtype=float).copy(), h, g, rtr)


def _solve(h_full, rhs_full, active):
    """theta minimising the linearised cost, given H = sum H_c and rhs = sum (g_c + H_c
    theta_c) (each chunk's cost ||r_c - J_c (theta - theta_c)||^2), by the
    observability-truncated pseudo-inverse; returns (theta (N_THETA,), Observability)."""
    a = np.asarray(active, dtype=bool)
    obs = analyse(h_full[np.ix_(a, a)], [n for n, on in zip(PARAM_NAMES, a) if on])
    theta = np.zeros(N_THETA)
    theta[a] = obs.pinv @ rhs_full[a]
    return theta, obs


def _solve_chunks(chunks, active):
    return _solve(sum(c.h for c in chunks), sum(c.g + c.h @ c.theta_lin for c in chunks), active)


def _moved(lin_lo, lin_hi, theta, obs, active) -> bool:
    """Has theta moved more than RELINEARISE_SIGMA sigma from any linearisation point?
    lin_lo, lin_hi: (N_THETA,) per-unknown minimum and maximum of the points."""
    sig = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
    sig = np.where(sig > 0, sig, np.inf)
    d = np.maximum(lin_hi - theta, theta - lin_lo)[active] / sig
    return bool(np.max(d) > RELINEARISE_SIGMA)


def _span(points) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(list(points), dtype=float).reshape(-1, N_THETA)
    return pts.min(axis=0), pts.max(axis=0)


def gauss_newton(data: WindowedData, active, k0=0, k1=None, theta0=None, max_iter=8, chunk_steps=2000):
    """Full Gauss-Newton over steps k0..k1-1, stopping when the step is below 1e-3 sigma
    on every unknown: returns (theta (N_THETA,), Observability, chunks at the last point)."""
    k1 = len(data.dt_s) if k1 is None else k1
    active = np.asarray(active, dtype=bool)
    theta = np.zeros(N_THETA) if theta0 is None else np.asarray(theta0, dtype=float).copy()
    for it in range(max_iter):
        chunks = [_chunk(data, theta, s, min(s + chunk_steps, k1), active) for s in range(k0, k1, chunk_steps)]
        new, obs = _solve_chunks(chunks, active)
        sig = np.sqrt(np.maximum(np.diag(obs.pinv), 0))
        step = np.abs((new - theta)[active])
        theta = new
        if np.all(step <= 1e-3 * np.where(sig > 0, sig, np.inf)):
            break
    return theta, obs, chunks


# ------------------------------------------------------------------------ results
def active_mask(estimate_misalignment=False, estimate_lever_arm=False, estimate_time_offset=False,
                estimate_scale_factor=False, estimate_axis_misalignment=False):
    """(N_THETA,) bool: the unknowns estimated. The biases always; estimate_scale_factor:
    the diagonals (xx, yy, zz) of both axis matrices M_a, M_g; estimate_axis_misalignment:
    their off-diagonal entries (xy, xz, yz)."""
    a = np.zeros(N_THETA, dtype=bool)
    a[SLICES["b_a"]] = a[SLICES["b_g"]] = True
    a[SLICES["mu"]] = bool(estimate_misalignment)
    a[SLICES["r"]] = bool(estimate_lever_arm)
    a[SLICES["tau"]] = bool(estimate_time_offset)
    for key in ("M_a", "M_g"):
        start = SLICES[key].start
        a[start:start + 3] = bool(estimate_scale_factor)
        a[start + 3:start + 6] = bool(estimate_axis_misalignment)
    return a


def need_kinematics(active) -> bool:
    """Does the step need the master's f, w (and derivatives)? For mu, r, tau and the
    axis matrices (every unknown but the biases)."""
    return bool(np.asarray(active, dtype=bool)[6:].any())


def full_vectors(theta, obs, active):
    """(value (n,), sigma (n,), observable (n,) bool) with NaN for unobservable or inactive
    unknowns; n = len(active), the layout's length (N_THETA here, the imu regression's
    own in aligner.estimators.imu_to_imu)."""
    n = len(active)
    val = np.full(n, np.nan)
    sig = np.full(n, np.nan)
    ok = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(active)
    ok[idx] = obs.observable
    val[idx] = np.where(obs.observable, theta[idx], np.nan)
    sig[idx] = np.where(obs.observable, obs.sigma, np.nan)
    return val, sig, ok


def result_unknowns(val, sig, ok, estimate_misalignment=False, estimate_lever_arm=False,
                    estimate_time_offset=False, time_offset_start_s=0.0, estimate_scale_factor=False,
                    estimate_axis_misalignment=False):
    """(observable, kwargs) for EstimateResult from full parameter vectors (val, sig, ok of
    full_vectors): the bias flags always, the optional unknowns that were estimated with
    their sigmas. time_offset_start_s: an offset already removed from the data (added back).
    The axis matrices (either flag) come as (3, 3) matrices (aligner.records.segments.sym_to_matrix),
    the entries not estimated NaN and flagged False."""
    observable = {C.OBSERVABLE_BIAS_ACC: ok[SLICES["b_a"]], C.OBSERVABLE_BIAS_GYRO: ok[SLICES["b_g"]]}
    kw = {}
    if estimate_misalignment:
        observable[C.OBSERVABLE_MISALIGNMENT] = ok[SLICES["mu"]]
        kw.update(misalignment_rad=val[SLICES["mu"]], sigma_misalignment_rad=sig[SLICES["mu"]])
    if estimate_lever_arm:
        observable[C.OBSERVABLE_LEVER_ARM] = ok[SLICES["r"]]
        kw.update(lever_arm_m=val[SLICES["r"]], sigma_lever_arm_m=sig[SLICES["r"]])
    if estimate_time_offset:
        observable[C.OBSERVABLE_TIME_OFFSET] = ok[SLICES["tau"]]
        kw.update(time_offset_s=float(time_offset_start_s + val[SLICES["tau"]][0]),
                  sigma_time_offset_s=float(sig[SLICES["tau"]][0]))
    if estimate_scale_factor or estimate_axis_misalignment:
        for key, res_key, obs_key in (("M_a", C.RESULT_AXIS_MATRIX_ACC, C.OBSERVABLE_AXIS_MATRIX_ACC),
                                      ("M_g", C.RESULT_AXIS_MATRIX_GYRO, C.OBSERVABLE_AXIS_MATRIX_GYRO)):
            sl = SLICES[key]
            observable[obs_key] = sym_to_matrix(ok[sl]).astype(bool)
            kw[res_key] = sym_to_matrix(val[sl])
            kw["sigma_" + res_key] = sym_to_matrix(sig[sl])
    return observable, kw


def _rechunk(data, theta, chunks, active):
    """The chunks re-linearised at theta with one CasADi call over their whole span
    (per-step Jacobians summed per chunk in numpy), not one call per chunk."""
    k0, k1 = chunks[0].k0, chunks[-1].k1
    r, j = evaluate_steps(data, theta, k0, k1, active)
    starts = np.array([c.k0 - k0 for c in chunks])
    h = np.add.reduceat(np.einsum("nia,nib->nab", j, j), starts, axis=0)
    g = np.add.reduceat(np.einsum("nia,ni->na", j, r), starts, axis=0)
    rtr = np.add.reduceat(np.sum(r * r, axis=1), starts)
    th = np.asarray(theta, dtype=float).copy()
    return [Chunk(c.k0, c.k1, th, h[i], g[i], float(rtr[i])) for i, c in enumerate(chunks)]


class GrowingWindow:
    """The estimate as data arrives: feed epochs with update(k_end); warm-started.

    Each update linearises only the new steps at the current estimate and adds them to
    running sums of the normal equations (cost O(new steps) + O(p^3), independent of the
    window's length); the window is re-linearised as a whole (one pass, O(window)) only
    when the estimate has moved by more than RELINEARISE_SIGMA of its sigma from a
    linearisation point, which happens O(log T) times."""

    def __init__(self, data: WindowedData, active):
        self.data = data
        self.active = np.asarray(active, dtype=bool)
        self.h = np.zeros((N_THETA, N_THETA))
        self.rhs = np.zeros(N_THETA)
        self.lin_lo = np.full(N_THETA, np.inf)
        self.lin_hi = np.full(N_THETA, -np.inf)
        self.theta = np.zeros(N_THETA)
        self.k = 0
        self.obs = None
        self.relinearisations = 0

    def _add(self, k0, k1):
        c = _chunk(self.data, self.theta, k0, k1, self.active)
        self.h += c.h
        self.rhs += c.g + c.h @ c.theta_lin
        self.lin_lo = np.minimum(self.lin_lo, c.theta_lin)
        self.lin_hi = np.maximum(self.lin_hi, c.theta_lin)

    def update(self, k_end: int):
        """Take in the steps up to epoch k_end; returns theta (N_THETA,)."""
        k_end = min(int(k_end), len(self.data.dt_s))
        if k_end > self.k:
            self._add(self.k, k_end)
            self.k = k_end
        self.theta, self.obs = _solve(self.h, self.rhs, self.active)
        self._relinearise_if_moved()
        return self.theta

    def _relinearise_if_moved(self) -> None:
        """When theta has left the span the normal equations were linearised over, rebuild
        them at the current theta from all epochs taken in so far, and re-solve."""
        if not _moved(self.lin_lo, self.lin_hi, self.theta, self.obs, self.active):
            return
        self.relinearisations += 1
        self.h[:], self.rhs[:] = 0.0, 0.0
        self.lin_lo, self.lin_hi = np.full(N_THETA, np.inf), np.full(N_THETA, -np.inf)
        for s in range(0, self.k, 2000):
            self._add(s, min(s + 2000, self.k))
        self.theta, self.obs = _solve(self.h, self.rhs, self.active)

    def update_many(self, k_ends, linearise_steps: int = 100):
        """update() at every epoch of k_ends (increasing), linearising in blocks of at
        least linearise_steps steps: one CasADi call per block, then a solve at each
        k_end from cumulative sums of the block's per-step normal equations (all of a
        block's steps linearised at the estimate at its start). Returns a list of
        (theta (N_THETA,), Observability), one per k_end."""
        out = []
        ks = [min(int(k), len(self.data.dt_s)) for k in k_ends]
        i = 0
        while i < len(ks):
            start = self.k
            j = i
            while j < len(ks) and ks[j] - start < linearise_steps:
                j += 1
            j = min(j, len(ks) - 1)
            end = ks[j]
            if end <= start:
                self.theta, self.obs = _solve(self.h, self.rhs, self.active)
                out.extend([(self.theta.copy(), self.obs)] * (j - i + 1))
                i = j + 1
                continue
            theta_lin = self.theta.copy()
            r, jac = evaluate_steps(self.data, theta_lin, start, end, self.active)
            hk = np.cumsum(np.einsum("nia,nib->nab", jac, jac), axis=0)
            gk = np.cumsum(np.einsum("nia,ni->na", jac, r), axis=0)
            for k in ks[i:j + 1]:
                m = k - start - 1
                h = self.h + hk[m] if m >= 0 else self.h
                rhs = self.rhs + (gk[m] + hk[m] @ theta_lin if m >= 0 else 0.0)
                th, obs = _solve(h, rhs, self.active)
                out.append((th, obs))
            self.h = self.h + hk[-1]
            self.rhs = self.rhs + gk[-1] + hk[-1] @ theta_lin
            self.lin_lo = np.minimum(self.lin_lo, theta_lin)
            self.lin_hi = np.maximum(self.lin_hi, theta_lin)
            self.k = end
            self.theta, self.obs = out[-1]
            self._relinearise_if_moved()
            i = j + 1
        return out

    def finish(self, max_iter=8):
        """A full Gauss-Newton pass over everything taken in; returns theta."""
        self.theta, self.obs, chunks = gauss_newton(self.data, self.active, 0, self.k, self.theta, max_iter)
        self.h = sum(c.h for c in chunks)
        self.rhs = sum(c.g + c.h @ c.theta_lin for c in chunks)
        self.lin_lo, self.lin_hi = _span(c.theta_lin for c in chunks)
        return self.theta


class SlidingWindow:
    """The estimate over the last window_steps steps only (bounded cost and memory).

    Chunks older than the window are dropped (the window is chunk-aligned: it spans
    between window_steps and window_steps + the last update's steps). Running sums,
    recomputed from the kept chunks every 256 updates against rounding drift."""

    def __init__(self, data: WindowedData, active, window_steps: int):
        self.data = data
        self.active = np.asarray(active, dtype=bool)
        self.window_steps = int(window_steps)
        self.chunks: deque[Chunk] = deque()
        self.h = np.zeros((N_THETA, N_THETA))
        self.rhs = np.zeros(N_THETA)
        self.theta = np.zeros(N_THETA)
        self.k = 0
        self.obs = None
        self.n_updates = 0

    def _resum(self):
        self.h = sum((c.h for c in self.chunks), np.zeros((N_THETA, N_THETA)))
        self.rhs = sum((c.g + c.h @ c.theta_lin for c in self.chunks), np.zeros(N_THETA))

    def update(self, k_end: int):
        k_end = min(int(k_end), len(self.data.dt_s))
        if k_end > self.k:
            c = _chunk(self.data, self.theta, self.k, k_end, self.active)
            self.chunks.append(c)
            self.h += c.h
            self.rhs += c.g + c.h @ c.theta_lin
            self.k = k_end
        while len(self.chunks) > 1 and self.chunks[1].k0 <= self.k - self.window_steps:
            c = self.chunks.popleft()
            self.h -= c.h
            self.rhs -= c.g + c.h @ c.theta_lin
        self.n_updates += 1
        if self.n_updates % 256 == 0:
            self._resum()
        self.theta, self.obs = _solve(self.h, self.rhs, self.active)
        if _moved(*_span(c.theta_lin for c in self.chunks), self.theta, self.obs, self.active):
            self.chunks = deque(_rechunk(self.data, self.theta, list(self.chunks), self.active))
            self._resum()
            self.theta, self.obs = _solve(self.h, self.rhs, self.active)
        return self.theta


#: first span of the bootstrap (s): short enough that an open-loop MEMS slave (20 deg/s
#: gyro bias) turns less than 1 rad in it, long enough to resolve its biases well.
BOOTSTRAP_FIRST_S = 2.0

#: the optional unknowns: aligner.records.segments name, windowed SLICES key, settings flag
_OPTIONAL = (("misalignment", "mu", "estimate_misalignment"), ("lever_arm", "r", "estimate_lever_arm"),
             ("time_offset", "tau", "estimate_time_offset"))
#: (the axis matrices, axis_matrix_acc / axis_matrix_gyro, are added by estimate_segment
#: whenever estimate_scale_factor or estimate_axis_misalignment is set)


@dataclass
class _Fit:
    """What a pass leaves besides its EstimateResult: h (N_THETA, N_THETA) the Gauss-Newton normal
    matrix J^T J at the solution (whitened; zero for inactive unknowns), obs the
    Observability of the active unknowns, active (N_THETA,) bool."""

    h: np.ndarray
    obs: object
    active: np.ndarray
    #: (p, p) covariance of the active unknowns: obs.pinv, or the flexure-robust one
    cov: np.ndarray | None = None
    #: the covariance is not the inverse of h (the flexure nuisance): information = cov^-1
    robust: bool = False

    def __post_init__(self):
        if self.cov is None:
            self.cov = self.obs.pinv


def estimate_windowed(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """Windowed least-squares estimate of the slave biases (method "windowed").

    settings: the fields of aligner.core.settings.WindowedSettings (validated there). The
    record is conditioned and cut into gap-free segments by aligner.records.segments.estimate,
    which runs :func:`estimate_segment` on each and combines them; a record of one
    segment gives that segment's result.
    """
    from ...records.segments import estimate

    return estimate(master, slave, WindowedSettings.from_kwargs(**settings), estimate_segment, method="windowed")


def estimate_segment(master: MasterData, slave: ImuData, settings, prior=None):
    """The windowed estimate on ONE gap-free segment -> aligner.records.segments.SegmentEstimate.

    master, slave: one segment (steps may differ: jitter, bridged drop-outs; the slave may
    carry bridged flags). settings: an aligner.core.settings.WindowedSettings. prior: the
    aligner.records.segments.Combined estimate of the segments before, or None. Its biases,
    where observable, are subtracted from the slave samples before the fit and added
    back after (constant biases subtract exactly: the segment's estimate and information
    are its own data's, the prior only moves the slave INS's linearisation point near
    the truth, so a MEMS segment after the first needs no bootstrap).

    bootstrap_s: None/0 -- one open-loop pass (the slave INS integrates the raw slave IMU
    over the whole segment); a number T0 (s) -- a causal bootstrap for biases so large
    that the open-loop slave INS runs away (MEMS): pass j solves on [t0, t0 + T0 2^j] (the
    last pass on the whole segment) with the slave IMU corrected by the bias estimate of
    pass j - 1, which used only data before the pass's own new span (where that pass left
    a bias unobservable, as the axis matrices or mu do on a short span, by a biases-only
    fit of the same span: :func:`bootstrap_correction`); the estimate series takes
    each pass's rows on its new span only, so every series value uses data up to its own
    time alone. The corrections are exact (constant biases subtract from the samples), so
    the final sigma is the last pass's. "auto" (default): open loop, and the bootstrap
    with T0 = BOOTSTRAP_FIRST_S when the open-loop misalignment reaches the limit of the
    log map.

    Returns x (n,) the unknowns of aligner.records.segments.UNKNOWNS estimated (biases, then
    misalignment, lever arm, time offset when their flags are set; NaN where
    unobservable), information (n, n): the Gauss-Newton normal matrix J^T J of the
    whitened step increments at the solution (the Fisher information, SI units) when
    every unknown is observable; otherwise the inverse of the reported covariance of the
    observable ones (the information left for them once the unobservable directions are
    marginalised out) with zero rows and columns for the unobservable ones. observable
    (n,), result: the segment's EstimateResult.
    """
    s = settings
    # series_step_s, when set and coarser, coarsens the series' update interval
    step = s.series_step_s
    series_interval_s = float(step) if step is not None and step > s.update_interval_s else None
    corr_a, corr_g = np.zeros(3), np.zeros(3)
    if prior is not None:
        px, pobs = np.asarray(prior.x, dtype=float), np.asarray(prior.observable, dtype=bool)
        corr_a = np.where(pobs[0:3] & np.isfinite(px[0:3]), px[0:3], 0.0)
        corr_g = np.where(pobs[3:6] & np.isfinite(px[3:6]), px[3:6], 0.0)
    res, info = _windowed_pass(master, slave, s, series_interval_s, corr_a, corr_g)
    unknowns = ["bias_acc", "bias_gyro"] + [name for name, _, flag in _OPTIONAL if getattr(s, flag)]
    x = [res.bias_acc_mps2, res.bias_gyro_radps]
    if s.estimate_misalignment:
        x.append(res.misalignment_rad)
    if s.estimate_lever_arm:
        x.append(res.lever_arm_m)
    if s.estimate_time_offset:
        x.append([res.time_offset_s])
    # the axis matrices: all six entries of each whenever either flag is set (the entries
    # not estimated, inactive, carry zero information and are flagged unobservable)
    a = info.active.copy()
    if s.estimate_scale_factor or s.estimate_axis_misalignment:
        unknowns += ["axis_matrix_acc", "axis_matrix_gyro"]
        x += [matrix_to_sym(res.axis_matrix_acc), matrix_to_sym(res.axis_matrix_gyro)]
        a[SLICES["M_a"].start:] = True
    x_all = np.concatenate([np.asarray(v, dtype=float).reshape(-1) for v in x])
    ok_active = np.asarray(info.obs.observable, dtype=bool)
    ok_full = np.zeros(N_THETA, dtype=bool)
    ok_full[info.active] = ok_active
    h = info.h[np.ix_(a, a)]
    ok = ok_full[a]
    if ok.all() and not info.robust:
        information = 0.5 * (h + h.T)
    else:
        information = np.zeros_like(h)
        k = np.flatnonzero(ok)
        # the observable ones' place among the active unknowns (pinv's index)
        k_act = np.flatnonzero(ok_active)
        if k.size:
            cov = info.cov[np.ix_(k_act, k_act)]
            d = np.sqrt(np.diag(cov))
            inv = np.linalg.inv(cov / np.outer(d, d)) / np.outer(d, d)   # scaled: mixed units
            information[np.ix_(k, k)] = 0.5 * (inv + inv.T)
    return SegmentEstimate(unknowns=tuple(unknowns), x=np.where(ok, x_all, np.nan), information=information,
                           observable=ok, result=res)


def _windowed_pass(master, slave, s, series_interval_s, corr_a, corr_g):
    """(EstimateResult, _Fit) of one segment with the WindowedSettings s: open loop, or
    the bootstrap (see :func:`estimate_segment`), on the slave corrected by (corr_a,
    corr_g) (added back)."""
    bootstrap_s = s.bootstrap_s
    if bootstrap_s == "auto":
        try:
            return _corrected(master, slave, s, series_interval_s, corr_a, corr_g)
        except InsRunawayError as exc:
            if exc.check != "misalignment":
                raise
            runaway = exc
        try:
            return _bootstrapped(master, slave, BOOTSTRAP_FIRST_S, s, series_interval_s, corr_a, corr_g)
        except (ValueError, RuntimeError) as exc:
            # the bootstrap could not recover the runaway (a first span too short for a
            # low rate, a vertical channel that no bias correction holds): the runaway is
            # what the user hears, with its remedy (aligner.estimators.breakdown)
            raise InsRunawayError(f"{runaway.detail} (the bootstrap from {BOOTSTRAP_FIRST_S:g}-s spans could "
                                  f"not recover it: {exc})", runaway.check, runaway.t0_s, runaway.t1_s) from exc
    if not bootstrap_s:
        return _corrected(master, slave, s, series_interval_s, corr_a, corr_g)
    return _bootstrapped(master, slave, float(bootstrap_s), s, series_interval_s, corr_a, corr_g)


def _corrected(master, slave, s, series_interval_s, corr_a, corr_g):
    """One open-loop pass on the slave IMU minus (corr_a, corr_g), the biases added back."""
    if not (np.any(corr_a) or np.any(corr_g)):
        return _open_loop(master, slave, s, series_interval_s)
    sub = dataclasses.replace(slave, f_b_mps2=np.asarray(slave.f_b_mps2) - corr_a,
                              w_ib_b_radps=np.asarray(slave.w_ib_b_radps) - corr_g)
    res, info = _open_loop(master, sub, s, series_interval_s)
    return _add_correction(res, corr_a, corr_g), info


def _add_correction(res: EstimateResult, corr_a, corr_g) -> EstimateResult:
    series = dict(res.series)
    for j, name in enumerate(C.SERIES_BIAS):
        series[name] = series[name] + (corr_a if j < 3 else corr_g)[j % 3]
    extra = dict(res.extra, prior_correction=dict(acc_mps2=np.asarray(corr_a).tolist(),
                                                  gyro_radps=np.asarray(corr_g).tolist()))
    return dataclasses.replace(res, bias_acc_mps2=res.bias_acc_mps2 + corr_a,
                               bias_gyro_radps=res.bias_gyro_radps + corr_g, series=series, extra=extra)


def estimate_open_loop(master: MasterData, slave: ImuData, **settings) -> EstimateResult:
    """One open-loop pass (bootstrap_s=0): the fields of aligner.core.settings.WindowedSettings."""
    return estimate_windowed(master, slave, **{**settings, "bootstrap_s": 0})


def bootstrap_correction(master: MasterData, slave: ImuData, settings, res: EstimateResult,
                         series_interval_s: float | None = None):
    """(acc m/s^2 (3,), gyro rad/s (3,), axes): what a bootstrap pass adds to the slave
    IMU's correction for the next, longer pass, from its estimate res on `slave` (the span,
    already corrected): its biases where res flags them observable; where it does not,
    the biases of a fit with the biases alone (batch window, no optional unknowns, no
    flexure nuisance, res's noise densities) on the same span, and `axes` names them
    ("b_g_x" ...; [] if none). settings: the pass's WindowedSettings; series_interval_s:
    its series' step when coarser (aligner.estimators.windowed.estimate_segment).

    Why: on a span of a few seconds the signals the optional unknowns multiply (the
    specific force and rate for M_a, M_g and mu) barely vary, so their terms are
    collinear with the biases and res leaves the biases unobservable (NaN). Taking
    nothing for them left a consumer slave (a 20 deg/s gyro bias) uncorrected on the
    doubled span, and its INS turned past the log map's limit. The biases-only fit
    determines what the span does fix, the mean sensor error over it (the bias plus, for
    instance, M_g times the span's mean rate); that keeps the next pass's INS near the
    master, which is all the correction is for: the corrections subtract exactly, and
    the last pass, on the whole segment, estimates every unknown from its own data."""
    step_a = np.asarray(res.bias_acc_mps2, dtype=float)
    step_g = np.asarray(res.bias_gyro_radps, dtype=float)
    bad_a, bad_g = ~np.isfinite(step_a), ~np.isfinite(step_g)
    if not (bad_a.any() or bad_g.any()):
        return step_a, step_g, []
    # the pass's own noise densities (given, or estimated at its full-model fit): no
    # noise rounds of its own, and the same weights
    only = dataclasses.replace(settings, window="batch", estimate_misalignment=False, estimate_lever_arm=False,
                               estimate_time_offset=False, estimate_scale_factor=False,
                               estimate_axis_misalignment=False, flexure="none",
                               vrw_mps_rts=res.settings["vrw_mps_rts"], arw_rad_rts=res.settings["arw_rad_rts"])
    rough, _ = _open_loop(master, slave, only, series_interval_s)
    step_a = np.where(bad_a, np.nan_to_num(rough.bias_acc_mps2), step_a)
    step_g = np.where(bad_g, np.nan_to_num(rough.bias_gyro_radps), step_g)
    axes = [f"b_a_{a}" for a, b in zip("xyz", bad_a) if b] + [f"b_g_{a}" for a, b in zip("xyz", bad_g) if b]
    return step_a, step_g, axes


def _bootstrapped(master: MasterData, slave: ImuData, first_s: float, settings, series_interval_s=None,
                  corr_a=None, corr_g=None):
    if not first_s > 0:
        raise ValueError(f"bootstrap_s must be > 0 s, got {first_s}")
    t = np.asarray(slave.t_s, dtype=float)
    total = t[-1] - t[0]
    spans = []
    span = first_s
    while span < total:
        spans.append(span)
        span *= 2
    spans.append(total)
    corr_a = np.zeros(3) if corr_a is None else np.asarray(corr_a, dtype=float).copy()
    corr_g = np.zeros(3) if corr_g is None else np.asarray(corr_g, dtype=float).copy()
    pieces, passes = [], []
    done = -np.inf
    res = info = None
    for span in spans:
        n = int(np.searchsorted(t, t[0] + span, side="right"))
        sub = slave.subset(slice(0, n))
        sub = dataclasses.replace(sub, f_b_mps2=sub.f_b_mps2 - corr_a, w_ib_b_radps=sub.w_ib_b_radps - corr_g)
        res, info = _open_loop(master, sub, settings, series_interval_s)
        ser = res.series
        keep = ser[C.TIME] > done
        piece = {C.TIME: ser[C.TIME][keep]}
        for j, name in enumerate(C.SERIES_BIAS):
            piece[name] = ser[name][keep] + (corr_a if j < 3 else corr_g)[j % 3]
            piece["sigma_" + name] = ser["sigma_" + name][keep]
        pieces.append(piece)
        passes.append(dict(span_s=float(span), correction_acc_mps2=corr_a.tolist(),
                           correction_gyro_radps=corr_g.tolist()))
        done = ser[C.TIME][-1]
        if span == spans[-1]:
            break
        # next correction: this pass's bias estimate, and where the pass leaves a bias
        # unobservable, the span's mean sensor error (bootstrap_correction)
        step_a, step_g, rough = bootstrap_correction(master, sub, settings, res, series_interval_s)
        if rough:
            passes[-1]["next_correction_from_biases_only"] = rough
        corr_a = corr_a + step_a
        corr_g = corr_g + step_g
    last = passes[-1]
    assert res is not None, "spans ends with the whole segment: at least one pass"
    series = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    extra = dict(res.extra)
    extra["bootstrap"] = dict(first_s=first_s, passes=passes,
                              note="causal bootstrap: each pass corrects the slave IMU by the previous "
                                   "pass's bias estimate (next_correction_from_biases_only: the biases that "
                                   "pass left unobservable, taken from a biases-only fit of its span); the "
                                   "series keeps each pass's rows on its new span")
    return dataclasses.replace(
        res, bias_acc_mps2=res.bias_acc_mps2 + np.asarray(last["correction_acc_mps2"]),
        bias_gyro_radps=res.bias_gyro_radps + np.asarray(last["correction_gyro_radps"]),
        series=series, settings=dict(res.settings, bootstrap_s=first_s), extra=extra), info


def _open_loop(master: MasterData, slave: ImuData, s, series_interval_s: float | None = None):
    """Windowed least-squares estimate of the slave biases on one segment: (EstimateResult, _Fit).

    s: the aligner.core.settings.WindowedSettings (its record settings, gaps and segments, are
    aligner.records.segments'; bootstrap_s is estimate_segment's). Its fields used here:

    master, slave: MasterData, ImuData (slave epochs at any steps; the master is resampled
    to them). window: "batch" (one solve over everything), "growing" (estimate every
    update_interval_s s as data arrives, warm-started, then a final full solve) or
    "sliding" (the last window_s s; the final estimate is the last window's).
    Noise: vrw_mps_rts (m/s/sqrt(s)), arw_rad_rts (rad/sqrt(s)) or per-sample stds
    noise_std_acc_mps2, noise_std_gyro_radps, or a grade of aligner.core.grades.GRADES; with none,
    the densities are estimated from the record. estimate_misalignment (mu, rad),
    estimate_lever_arm (r, m, master to slave, body axes), estimate_time_offset (tau, s,
    slave stamp minus true time), estimate_scale_factor (the diagonals of M_a, M_g),
    estimate_axis_misalignment (their off-diagonals): optional unknowns. flexure, flexure_*:
    the flexure nuisance (docs/methods/windowed.md, "Flexure"). series_interval_s: the series' step
    when coarser than update_interval_s (the record's series_step_s): the growing and
    sliding windows then solve only at the series' epochs.

    Every setting is given (aligner.core.settings.WindowedSettings holds the defaults and
    checks them). Returns an EstimateResult with sigma = sqrt(diag (J^T W J)^-1) (the Cramer-Rao bound
    of the window), observable flags from aligner.evaluation.observability (unobservable axes NaN),
    the series of estimates and sigmas at every update, and in extra the unobservable
    combinations, the noise used, the final chi-square per degree of freedom and
    (series_optional) the series of the optional unknowns with their sigmas.
    """
    window, window_s, update_interval_s, grade = s.window, s.window_s, s.update_interval_s, s.grade
    vrw_mps_rts, arw_rad_rts = s.vrw_mps_rts, s.arw_rad_rts
    noise_std_acc_mps2, noise_std_gyro_radps = s.noise_std_acc_mps2, s.noise_std_gyro_radps
    estimate_misalignment, estimate_lever_arm = s.estimate_misalignment, s.estimate_lever_arm
    estimate_time_offset, max_iter, gravity = s.estimate_time_offset, s.max_iter, s.gravity
    estimate_scale_factor, estimate_axis_misalignment = s.estimate_scale_factor, s.estimate_axis_misalignment
    flexure, flexure_freq_hz = s.flexure, s.flexure_freq_hz
    flexure_damping, flexure_sigma_rad = s.flexure_damping, s.flexure_sigma_rad
    t = np.asarray(slave.t_s, dtype=float)
    rate = 1.0 / float(np.median(np.diff(t)))
    n_acc, n_gyro = noise_densities(grade, rate, vrw_mps_rts=vrw_mps_rts, arw_rad_rts=arw_rad_rts,
                                    noise_std_acc_mps2=noise_std_acc_mps2,
                                    noise_std_gyro_radps=noise_std_gyro_radps)
    active = active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset,
                         estimate_scale_factor, estimate_axis_misalignment)
    data = prepare(master, slave, n_acc=n_acc, n_gyro=n_gyro,
                   need_kinematics=need_kinematics(active) or flexure != "none",
                   noise_source="grade " + grade if grade and vrw_mps_rts is None else "given", gravity=gravity)
    noise_rounds = 0
    if n_acc is None and n_gyro is None:
        # the noise from the residuals at the converged fit, not at theta = 0
        _, noise_rounds = converged_noise(data, active, max_iter)
        data.noise_source = (f"estimated from the record: robust block sums of the step residuals at the "
                             f"fit, fit and noise iterated to {NOISE_TOLERANCE:.0%} ({noise_rounds} rounds)")
    n_steps = len(data.dt_s)
    interval = max(update_interval_s, series_interval_s or 0.0)
    per = max(1, int(round(interval * rate)))
    ends = update_ends(data.t_s, interval, per)
    rows = []
    if window == "batch":
        theta, obs, chunks = gauss_newton(data, active, max_iter=max_iter)
        h_fit: np.ndarray = sum(c.h for c in chunks)  # type: ignore[assignment]  # at least one chunk: an array
    else:
        if window == "growing":
            est = GrowingWindow(data, active)
            for k, (th, ob) in zip(ends, est.update_many(ends, max(per, int(round(rate))))):
                rows.append((data.t_s[k],) + full_vectors(th, ob, active))
        else:
            est = SlidingWindow(data, active, max(1, int(round(window_s * rate))))  # type: ignore[assignment]  # both windows give theta, obs, h
            for k in ends:
                th = est.update(k)
                rows.append((data.t_s[k],) + full_vectors(th, est.obs, active))
        if window == "growing":
            theta = est.finish(max_iter)
            rows[-1] = (data.t_s[n_steps],) + full_vectors(theta, est.obs, active)
        else:
            theta = est.theta
        obs = est.obs
        h_fit = est.h.copy()
    val, sig, ok = full_vectors(theta, obs, active)
    cov_fit = obs.pinv
    flex = {}
    if flexure != "none":
        cov_fit, lags = flexure_covariance(data, theta, active, h_fit[np.ix_(active, active)], obs.pinv,
                                           flexure_freq_hz, flexure_damping, flexure_sigma_rad)
        robust = np.sqrt(np.maximum(np.diag(cov_fit), 0.0))
        ratio = np.ones(N_THETA)
        idx = np.flatnonzero(active)
        white = np.where(obs.observable, obs.sigma, np.nan)
        ratio[idx] = np.where(obs.observable, robust / white, 1.0)
        sig = np.where(ok, ratio * sig, np.nan)
        # the series' sigmas scaled by the final ratio (robust over white) per unknown
        rows = [(t_, v_, np.where(o_, s_ * ratio, np.nan), o_) for t_, v_, s_, o_ in rows]
        flex = dict(flexure=dict(model=flexure, freq_hz=flexure_freq_hz, damping=flexure_damping, lags=lags,
                                 sigma_ratio=dict(zip([n for n, on in zip(PARAM_NAMES, active) if on],
                                                      [float(x) for x in ratio[idx]])),
                                 sigma_rad=flexure_sigma_rad,
                                 note="sigma from the sandwich P (H + S_flexure) P: the white model's fit with "
                                      "the flexure's coloured residuals in its covariance (aligner.estimators.windowed, "
                                      "Flexure); the series' sigmas scaled by the final ratio"))
    if not rows:
        rows = [(data.t_s[n_steps], val, sig, ok)]
    series = {C.TIME: np.array([r[0] for r in rows])}
    vals = np.array([r[1] for r in rows])
    sigs = np.array([r[2] for r in rows])
    for j, name in enumerate(C.SERIES_BIAS):
        series[name] = vals[:, j]
        series["sigma_" + name] = sigs[:, j]
    # chi-square of the final fit
    r_all = step_residuals(data, theta, active=active)
    dof = r_all.size - int(obs.observable.sum())
    names = [n for n, on in zip(PARAM_NAMES, active) if on]
    estimated = noise_rounds > 0
    consistency = block_consistency(r_all, int(obs.observable.sum()), data.noise_source,
                                    estimated=estimated,
                                    weights=None if is_uniform(data.t_s) and data.step_variance is None
                                    else data.step_weight(),
                                    fit=(data, theta, active, obs.pinv) if estimated else None)
    settings = dict(window=window, window_s=window_s, update_interval_s=update_interval_s, grade=grade,
                    vrw_mps_rts=data.n_acc, arw_rad_rts=data.n_gyro,
                    estimate_misalignment=bool(estimate_misalignment), estimate_lever_arm=bool(estimate_lever_arm),
                    estimate_time_offset=bool(estimate_time_offset), imu_samples=slave.samples)
    if estimate_scale_factor or estimate_axis_misalignment:
        settings.update(estimate_scale_factor=bool(estimate_scale_factor),
                        estimate_axis_misalignment=bool(estimate_axis_misalignment))
    observable, kw = result_unknowns(val, sig, ok, estimate_misalignment, estimate_lever_arm,
                                     estimate_time_offset, estimate_scale_factor=estimate_scale_factor,
                                     estimate_axis_misalignment=estimate_axis_misalignment)
    opt = {}
    for key, sl, flag in (("misalignment_rad", SLICES["mu"], estimate_misalignment),
                          ("lever_arm_m", SLICES["r"], estimate_lever_arm),
                          ("time_offset_s", SLICES["tau"], estimate_time_offset),
                          ("axis_matrix_acc", SLICES["M_a"], estimate_scale_factor or estimate_axis_misalignment),
                          ("axis_matrix_gyro", SLICES["M_g"], estimate_scale_factor or estimate_axis_misalignment)):
        if flag:
            opt[key] = vals[:, sl]
            opt["sigma_" + key] = sigs[:, sl]
    if opt:
        opt[C.TIME] = series[C.TIME]
    extra = dict(
        unknowns=names, unobservable_combinations=obs.combinations,
        series_optional=opt,
        noise_source=data.noise_source, chi2_per_dof=float(np.sum(r_all * r_all) / max(dof, 1)),
        sigma_note="sqrt(diag((J^T W J)^-1)) of the whitened step increments: the Cramer-Rao bound of the window",
        t_start_s=float(data.t_s[0]), t_end_s=float(data.t_s[-1]),
        condition_index_threshold=obs.threshold, **flex,
    )
    res = build_result(
        "windowed", bias_acc_mps2=val[SLICES["b_a"]], bias_gyro_radps=val[SLICES["b_g"]],
        sigma_bias_acc_mps2=sig[SLICES["b_a"]], sigma_bias_gyro_radps=sig[SLICES["b_g"]],
        observable=observable, settings=settings, series=series, extra=extra, consistency=consistency, **kw)
    return res, _Fit(h=h_fit, obs=obs, active=active, cov=cov_fit, robust=flexure != "none")


#: the flexure's autocovariance is summed out to this many envelope time constants
#: 1 / (zeta w_n) (exp(-8) = 3e-4 of it left)
FLEXURE_TIME_CONSTANTS = 8.0


def flexure_correlation(lag_s, freq_hz: float, damping: float) -> np.ndarray:
    """rho(tau): the autocorrelation of a stationary 2nd-order Gauss-Markov angle (theta'' +
    2 zeta w theta' + w^2 theta = white, w = 2 pi freq_hz, zeta = damping > 0) at lags tau
    (s). Under-damped: exp(-zeta w |tau|) (cos(w_d tau) + zeta w / w_d sin(w_d |tau|)),
    w_d = w sqrt(1 - zeta^2); critical: exp(-w |tau|) (1 + w |tau|); over-damped, poles
    r1 > r2 = w (zeta -+ sqrt(zeta^2 - 1)): (r1 exp(-r2 |tau|) - r2 exp(-r1 |tau|)) / (r1 - r2)."""
    tau = np.abs(np.asarray(lag_s, dtype=float))
    w = 2.0 * math.pi * float(freq_hz)
    z = float(damping)
    if z < 1.0:
        wd = w * math.sqrt(1.0 - z * z)
        return np.exp(-z * w * tau) * (np.cos(wd * tau) + z * w / wd * np.sin(wd * tau))
    if z == 1.0:
        return np.exp(-w * tau) * (1.0 + w * tau)
    q = math.sqrt(z * z - 1.0)
    r1, r2 = w * (z + q), w * (z - q)
    return (r1 * np.exp(-r2 * tau) - r2 * np.exp(-r1 * tau)) / (r1 - r2)


def flexure_decay_rate(freq_hz: float, damping: float) -> float:
    """The slowest decay rate of flexure_correlation's envelope, 1/s: zeta w for zeta <= 1,
    the slow pole w (zeta - sqrt(zeta^2 - 1)) above."""
    w = 2.0 * math.pi * float(freq_hz)
    z = float(damping)
    return z * w if z <= 1.0 else w * (z - math.sqrt(z * z - 1.0))


def flexure_loads(data: WindowedData, theta, active, chunk_steps: int = 20000) -> np.ndarray:
    """E (N, p, 3): how a flexure angle theta_j (body axes, rad) at each epoch j moves the
    score sum_k J_k^T r_k of the active unknowns (whitened J, r at theta): the flexure adds
    to step k's residual C_k (theta_k+1 - theta_k) + dt_k C_k [w_k x] theta_k in the
    attitude rows (the slave INS follows the flexed slave, the model expects the master's
    attitude; w_k the master's body rate, the nodes' "wm": need_kinematics) and dt_k C_k
    [f_k x] theta_k in the velocity rows (the slave's f is rotated by the flexure, the
    slave INS's attitude rotates it back, the model does not), to first order in theta;
    so sum_k J_k^T r_k moves by sum_j E_j theta_j, E_j = G_j-1 - G_j + K_j + F_j with G_k
    = J_k^T W_k[:3] C_k, K_k = dt_k J_k^T W_k[:3] C_k [w_k x], F_k = dt_k J_k^T W_k[3:]
    C_k [f_k x] (f_k the slave's f at the epoch)."""
    act = np.asarray(active, dtype=bool)
    n = len(data.dt_s)
    p = int(act.sum())
    offsets = dict(zip([k for k, _ in _NODE], np.cumsum([0] + [m for _, m in _NODE])))
    fs = data.nodes[:, offsets["fs"]:offsets["fs"] + 3]
    wm = data.nodes[:, offsets["wm"]:offsets["wm"] + 3]         # the master's body rate (need_kinematics)
    e = np.zeros((n + 1, p, 3))
    c_all = dcm_from_euler(data.nodes[:, :3])
    for s0 in range(0, n, chunk_steps):
        s1 = min(s0 + chunk_steps, n)
        _, j = evaluate_steps(data, theta, s0, s1, act)
        j = j[:, :, act]                                           # (m, 6, p) whitened
        c = c_all[s0:s1]
        w = data.wsqrt[s0:s1]
        g = np.einsum("nip,nij,njb->npb", j[:, :3], w[:, :3, :3], c)
        f_x = np.zeros((s1 - s0, 3, 3))
        f = fs[s0:s1]
        f_x[:, 0, 1], f_x[:, 0, 2], f_x[:, 1, 2] = -f[:, 2], f[:, 1], -f[:, 0]
        f_x[:, 1, 0], f_x[:, 2, 0], f_x[:, 2, 1] = f[:, 2], -f[:, 1], f[:, 0]
        fl = np.einsum("nip,nij,njk,nkb->npb", j[:, 3:], w[:, 3:, 3:], c, f_x) * data.dt_s[s0:s1, None, None]
        om = wm[s0:s1]
        w_x = np.zeros((s1 - s0, 3, 3))
        w_x[:, 0, 1], w_x[:, 0, 2], w_x[:, 1, 2] = -om[:, 2], om[:, 1], -om[:, 0]
        w_x[:, 1, 0], w_x[:, 2, 0], w_x[:, 2, 1] = om[:, 2], -om[:, 1], om[:, 0]
        hl = np.einsum("nip,nij,njk,nkb->npb", j[:, :3], w[:, :3, :3], c, w_x) * data.dt_s[s0:s1, None, None]
        e[s0 + 1:s1 + 1] += g
        e[s0:s1] += fl - g + hl
    return e


def flexure_covariance(data: WindowedData, theta, active, fisher, pinv, freq_hz, damping, sigma_rad,
                       chunk_steps: int = 20000):
    """(cov (p, p), lags): the covariance of the active unknowns' estimate when the slave
    flexes by a 2nd-order Gauss-Markov angle theta(t) per body axis (docs/methods/windowed.md,
    Flexure): P (H + S) P, P = pinv (the white model's (J^T J)^+ of the active unknowns),
    H = fisher (their J^T J: the white noise's share), S the flexure's: the score sum_k
    J_k^T r_k moves by sum_j E_j theta_j (:func:`flexure_loads`) and S = sum_a sigma_a^2
    E_a^T R_a E_a, R_a,jl = rho_a(t_j - t_l) (:func:`flexure_correlation`, summed out to
    FLEXURE_TIME_CONSTANTS time constants of the slowest decay, as a convolution; the
    epochs taken as uniform at the mean step). freq_hz (Hz), damping, sigma_rad (rad): a
    number or 3 (per body axis x, y, z). lags: the largest lag used, steps."""
    from scipy.signal import fftconvolve

    freq, zeta, sig = (np.broadcast_to(np.asarray(v, dtype=float), (3,)) for v in (freq_hz, damping, sigma_rad))
    e = flexure_loads(data, theta, active, chunk_steps)
    n, p = e.shape[0] - 1, e.shape[1]
    dt = float(np.mean(data.dt_s))
    s = np.zeros((p, p))
    most = 0
    for a in range(3):
        lags = int(min(n, math.ceil(FLEXURE_TIME_CONSTANTS / flexure_decay_rate(freq[a], zeta[a]) / dt)))
        most = max(most, lags)
        kernel = flexure_correlation(np.arange(-lags, lags + 1) * dt, freq[a], zeta[a])
        ea = e[:, :, a]
        s += sig[a] ** 2 * (ea.T @ fftconvolve(ea, kernel[:, None], mode="same", axes=0))
    s = 0.5 * (s + s.T)
    cov = pinv @ (fisher + s) @ pinv
    return 0.5 * (cov + cov.T), most


def update_ends(t_s, interval_s: float, per: int) -> list:
    """The step counts k (epoch indices, increasing, the last = N-1) at which a growing or
    sliding window gives an estimate: every `per` steps on a uniform grid, and on a grid
    that is not (jitter, bridged drop-outs) the first epoch at or after each multiple of
    interval_s from the start."""
    t = np.asarray(t_s, dtype=float)
    n_steps = len(t) - 1
    if is_uniform(t):
        return list(range(per, n_steps, per)) + [n_steps]
    marks = t[0] + interval_s * np.arange(1, int((t[-1] - t[0]) / interval_s) + 1)
    ks = np.unique(np.clip(np.searchsorted(t, marks - 1e-9 * interval_s, side="left"), 1, n_steps))
    return [int(k) for k in ks if k < n_steps] + [n_steps]




def block_jacobian(data: WindowedData, theta, active, chunk_steps: int = 2000) -> np.ndarray:
    """J (n, 6, p): the whitened step Jacobian of the active unknowns at theta over the
    whole window (evaluate_steps in chunks), for the consistency statistic."""
    act = np.asarray(active, dtype=bool)
    n = len(data.dt_s)
    out = np.empty((n, 6, int(act.sum())))
    for s0 in range(0, n, chunk_steps):
        s1 = min(s0 + chunk_steps, n)
        out[s0:s1] = evaluate_steps(data, theta, s0, s1, act)[1][:, :, act]
    return out


def block_consistency(r_all: np.ndarray, n_unknowns: int, noise_source: str, estimated: bool,
                      weights=None, fit=None) -> dict:
    """The consistency entry (aligner.diagnostics.consistency) of a windowed fit from the whitened
    step residuals r_all (n, 6) at the solution. Noise given: their level, summed over
    blocks of NOISE_BLOCK steps (the INS's sample model correlates neighbouring
    steps: a single step's whitened residual has variance ~0.6, a block sum's the long-run
    variance the densities describe), sum of squares / block over (blocks x 6 - unknowns).
    weights: (n,) the steps' Q scale dt_k v_k (WindowedData.step_weight) when they differ:
    the block sum is then of the unwhitened increments, sum sqrt(w_k) r_k, over the root
    of the block's total sum w_k (its real duration), a unit-variance number again; None
    = equal steps (the same number as equal weights, up to rounding).
    Noise estimated from the record: whiteness over the record; fit = (data, theta,
    active, pinv) of the solution: the fit's own share of the block sums taken out
    exactly (aligner.diagnostics.consistency.fitted_residual_blocks_statistic: an axis matrix or a
    misalignment seen through a maneuver faster than a block takes out less than one
    degree of freedom each; counted as one, 5 of 40 clean S-turn records were flagged),
    else one degree of freedom per unknown (residual_blocks_statistic)."""
    what = f"the noise densities ({noise_source})"
    if estimated:
        if fit is not None:
            data, theta, active, pinv = fit
            stat, dof = fitted_residual_blocks_statistic(r_all, block_jacobian(data, theta, active), pinv)
        else:
            stat, dof = residual_blocks_statistic(r_all, n_unknowns)
        # the densities are MADs of the record's own 20-step block sums (estimate_noise)
        dof_noise = MAD_EFFICIENCY * 6 * (len(r_all) // NOISE_BLOCK)
        return check(stat, dof, "residual_block_chi2_per_dof", what, RESIDUAL_REMEDY, dof_noise=dof_noise)
    nb = len(r_all) // NOISE_BLOCK
    if weights is None:
        sums = r_all[:nb * NOISE_BLOCK].reshape(nb, NOISE_BLOCK, -1).sum(axis=1)
        norm = NOISE_BLOCK
    else:
        w = np.asarray(weights, dtype=float)[:nb * NOISE_BLOCK].reshape(nb, NOISE_BLOCK)
        sums = (r_all[:nb * NOISE_BLOCK].reshape(nb, NOISE_BLOCK, -1) * np.sqrt(w)[:, :, None]).sum(axis=1)
        sums = sums / np.sqrt(w.sum(axis=1))[:, None]
        norm = 1
    dof = sums.size - n_unknowns
    stat = float(np.sum(sums * sums) / norm / max(dof, 1))
    return check(stat, dof, "residual_chi2_per_dof", what, RESIDUAL_REMEDY)


#: what to change when a regression's residuals disagree with its noise (windowed, imu)
RESIDUAL_REMEDY = (
    "give the slave's noise densities (vrw_mps_rts, arw_rad_rts) or its grade as settings, or leave them out to "
    "have them estimated; a model error (an unestimated misalignment, lever arm or time offset: "
    "--estimate-misalignment and the like), or biases that are not constant, also show here")
