"""The windowed estimator's CasADi model: the unknowns, the node columns, the whitened step, WindowedData.

The unknowns theta (PARAMS, N_THETA, SLICES), the per-epoch columns each node carries
(NODE), the slave's sensor errors predicted by theta, Kutta's third-order step of the
error ODE whitened by the step's noise (step_function) with its residual-only and
normal-equation forms, and the arrays they read (:class:`WindowedData`, made by
aligner.estimators.windowed.data.prepare). Design: docs/methods/windowed.md.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...core.rotations import expm_neg_skew_sx
from ...generated import bias_solve_casadi as gen

#: unknowns, in order: name, axes, unit
#: (the axis matrices M_a, M_g: their six symmetric entries in aligner.estimators.segments.SYM_ORDER,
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

#: per-epoch data columns fed to the CasADi step (order matters: data.prepare lays them out)
NODE = (("rpy", 3), ("v", 3), ("lat", 1), ("h", 1), ("fs", 3), ("eps", 3), ("dv", 3), ("dp", 3),
        ("wm", 3), ("wm1", 3), ("wm2", 3), ("fm", 3), ("fm1", 3), ("fm2", 3))
NODE_SIZE = sum(n for _, n in NODE)


# ------------------------------------------------------------------------ CasADi model
def _split(col):
    out, i = {}, 0
    for name, n in NODE:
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
def rate_function() -> ca.Function:
    """rates(node[NODE_SIZE], dw[3], df[3]) -> x' (6): eps' rad/s, dv' m/s^2, the error rates
    whole: the graph rate_parts cuts, which the step itself no longer calls (the check that
    the cut graph is this one: tests/test_windowed_step.py).

    The generated residual r(eps', dv') is affine in the rates: r = A x' + r(0), with A =
    blockdiag(J(eps), I), so x' = -A^-1 r(0)."""
    node = ca.SX.sym("node", NODE_SIZE)
    dw, df = ca.SX.sym("dw", 3), ca.SX.sym("df", 3)
    rates, *_ = _rates_graph(node, dw, df)
    return ca.Function("error_rates", [node, dw, df], [rates])


def _rates_graph(node, dw, df) -> tuple:
    """(x' (6), the generated residual r(xdot, .) (6), its symbol xdot, A = d r/d eps' (3 x 3))
    at node: x' = -A^-1 r(0) (the residual is affine in the rates, A = blockdiag(J(eps), I))."""
    xdot = ca.SX.sym("xdot", 6)
    d = _split(node)
    res = gen.bias_residual_nonlinear(d["rpy"], d["v"], d["lat"], d["h"], d["fs"], d["eps"], d["dv"],
                                      d["dp"], xdot[:3], xdot[3:], dw, df)
    res = ca.vertcat(*[res[i] for i in range(6)]) if not isinstance(res, (ca.SX,)) else res
    zero = ca.substitute(res, xdot, ca.DM.zeros(6))
    a_g = ca.jacobian(res[:3], xdot[:3])
    return ca.vertcat(-ca.solve(a_g, zero[:3]), -zero[3:]), res, xdot, a_g


def _state_slice() -> slice:
    """The node columns the step replaces by its stage state (eps, dv)."""
    off = {name: sum(s for _, s in NODE[:j]) for j, (name, _) in enumerate(NODE)}
    return slice(off["eps"], off["dp"])


def _rates_and_derivative(node, dw, df):
    """(x' (6), d x'/d (eps, dv, dw, df) (6 x 12, sparse)) at node (its eps, dv the state):
    the rates (_rates_graph, as rate_function makes them), and their derivative by
    the implicit function theorem on the generated residual r(x', .) = A x' + r(0), zero
    at x': d x' = -A^-1 (d r at fixed x', evaluated at x'), A = blockdiag(J(eps), I)
    (the residual's derivative, a 3 x 3 solve with 12 columns, where CasADi's derivative
    of the solved rates was a sixth more operations)."""
    rates, res, xdot, a_g = _rates_graph(node, dw, df)
    state = _state_slice()
    d_res = ca.substitute(ca.jacobian(res, ca.vertcat(node[state], dw, df)), xdot, rates)
    return rates, ca.vertcat(-ca.solve(a_g, d_res[:3, :]), -d_res[3:, :])


@functools.lru_cache(maxsize=None)
def rate_parts() -> tuple:
    """(pre, core, sparsity): the error rates and their derivative (_rates_and_derivative)
    cut at their node-only part (casadi.extract_parametric with the node's columns but
    its state eps, dv as the parameters).

    pre(node[NODE_SIZE]) -> the largest subexpressions that read the node's data alone
    (its attitude's, latitude's and the slave's latitude's sines, cosines, tangents, the
    radii and gravity: ~200 operations and 14 libm calls); core(pre, node, dw, df) -> (x'
    (6), then the derivative's nonzeros, d x'/d (eps, dv, dw, df) of that sparsity), the
    rest of the graph on pre's values. The same operations on the same numbers (the
    graph cut, not rewritten): x' the same bits as rate_function's. A node's pre is
    made once per record (prepare; :func:`node_width`'s columns), where the step
    evaluated it at each of its stages at every pass, twice per node (as a step's start
    and the step before's end)."""
    node = ca.SX.sym("node", NODE_SIZE)
    dw, df = ca.SX.sym("dw", 3), ca.SX.sym("df", 3)
    state = _state_slice()
    rates, deriv = _rates_and_derivative(node, dw, df)
    par = ca.vertcat(*[node[i] for i in range(NODE_SIZE) if not state.start <= i < state.stop])
    expr, sym_list, pexpr_list = ca.extract_parametric(ca.vertcat(rates, deriv.nz[:]), par)
    syms, pexprs = ca.vertcat(*sym_list), ca.vertcat(*pexpr_list)     # (each a list of scalars)
    # the row loop's signature (a, row, b): no shared inputs
    none_a, none_b = ca.SX.sym("none_a", 0), ca.SX.sym("none_b", 0)
    # (a row vector: the row loop then lays the rows' values out as an (n, P) array)
    pre = ca.Function("windowed_node_pre", [none_a, node, none_b], [pexprs.T])
    core = ca.Function("error_rates_core", [syms, node, dw, df], [expr])
    return pre, core, deriv.sparsity()


@functools.lru_cache(maxsize=None)
def stage_function() -> ca.Function:
    """stage(pre, node[NODE_SIZE], x (6), dw (3), df (3)) -> (x' (6), d x'/d x (6 x 6),
    d x'/d (dw, df) (6 x 6)): the error rates at a node with state x (its eps, dv replaced),
    from the node-only part pre, and their derivatives (rate_parts: the step's chain
    rule over its stages is step_function's)."""
    pre, core, sparsity = rate_parts()
    p = ca.SX.sym("pre", pre.nnz_out(0))
    node = ca.SX.sym("node", NODE_SIZE)
    x, dw, df = ca.SX.sym("x", 6), ca.SX.sym("dw", 3), ca.SX.sym("df", 3)
    state = _state_slice()
    out = core(p, ca.vertcat(node[:state.start], x, node[state.stop:]), dw, df)
    deriv = ca.SX(sparsity, out[6:])
    return ca.Function("error_rates_stage", [p, node, x, dw, df], [out[:6], deriv[:, :6], deriv[:, 6:]])


def node_pre_function() -> ca.Function:
    """pre(none[0], node[NODE_SIZE], none[0]) -> (1, P): the rates' node-only part (see
    rate_parts), the columns prepare appends to every node and midpoint row."""
    return rate_parts()[0]


@functools.lru_cache(maxsize=None)
def node_start_function() -> ca.Function:
    """start(none[0], row[node_width()], none[0]) -> (1, 6 + S): a step's first stage,
    which reads its start node alone (the node's own eps, dv as the state): the error
    rates there with no sensor error, x'_0 (6), and their derivative in the sensor error,
    d x'/d (dw, df) (6 x 6, its S structural nonzeros: stage_function's sparsity). The
    rates are affine in the sensor error (aligner.generated.bias_solve_casadi's residual
    is), so the stage is x'_0 + D (dw, df): made once per node (prepare's last columns)
    instead of at every pass; the same rates to rounding (the sensor error's terms added
    after the rest, not among them)."""
    stage = stage_function()
    p = int(rate_parts()[0].nnz_out(0))
    # the whole row (its own start columns unread): prepare passes its rows in place
    row = ca.SX.sym("row", NODE_SIZE + p + _start_size())
    state = _state_slice()
    k, _, ju = stage(row[NODE_SIZE:NODE_SIZE + p], row[:NODE_SIZE], row[state], ca.DM.zeros(3), ca.DM.zeros(3))
    none_a, none_b = ca.SX.sym("none_a", 0), ca.SX.sym("none_b", 0)
    nz = ju.nz[:]                        # its structural nonzeros, in column order (CCS)
    return ca.Function("windowed_node_start", [none_a, row, none_b], [ca.vertcat(k, nz).T])


def _start_size() -> int:
    """node_start_function's columns: x'_0 (6) and the structural nonzeros of D."""
    return 6 + int(stage_function().sparsity_out(2).nnz())


def node_width() -> int:
    """The width of prepare's node and midpoint rows: NODE's columns, the node-only part
    of the error rates (node_pre_function), then a node's first stage (node_start_function;
    zeros in the midpoints' rows, which start no step)."""
    return NODE_SIZE + int(rate_parts()[0].nnz_out(0)) + _start_size()


@functools.lru_cache(maxsize=None)
def step_function(active: tuple) -> ca.Function:
    """step(theta[N_THETA], a[W], m[W], b[W], wsqrt[6x6], dt) -> (r (6) whitened
    residual, J (6 x p) = d pred / d theta[active] whitened); W = node_width(): each row
    NODE's columns and the rates' node-only part (rate_parts).

    Kutta's third-order step of the error ODE from the measured x_a (eps, dv of node a,
    epoch k) over [t_k, t_k+1], with the master data, slave f and dp of node a, the
    midpoint node m and node b (epoch k+1); each stage's state replaces the node's
    eps, dv. Its weights (1, 4, 1)/6 are Simpson's rule, exact for cubic forcing."""
    width = node_width()
    theta = ca.SX.sym("theta", N_THETA)
    a, m, b = ca.SX.sym("a", width), ca.SX.sym("m", width), ca.SX.sym("b", width)
    wsqrt = ca.SX.sym("wsqrt", 6, 6)
    dt = ca.SX.sym("dt")
    da, dm, db = _split(a), _split(m), _split(b)
    x_a = ca.vertcat(da["eps"], da["dv"])
    x_b = ca.vertcat(db["eps"], db["dv"])
    off = {name: sum(s for _, s in NODE[:j]) for j, (name, _) in enumerate(NODE)}

    def with_state(node, x):
        return ca.vertcat(node[:off["eps"]], x, node[off["dp"]:])

    idx = [i for i, on in enumerate(active) if on]
    unknowns = ca.vertcat(*[theta[i] for i in idx])
    stage = stage_function()

    n_pre = int(rate_parts()[0].nnz_out(0))
    ju_sparsity = stage.sparsity_out(2)

    def rates(row, x, d):
        """(x' (6), d x'/d x (6 x 6), d x'/d theta[active] at fixed x (6 x p)) of a stage at
        row (its node-only part precomputed: rate_parts) with state x"""
        dw, df = errors(d)
        k, jx, ju = stage(row[NODE_SIZE:NODE_SIZE + n_pre], row[:NODE_SIZE], x, dw, df)
        return k, jx, ca.mtimes(ju, ca.jacobian(ca.vertcat(dw, df), unknowns))

    def first(row, d):
        """(x' (6), d x'/d theta[active] (6 x p)) of the first stage, from its start node's
        columns (node_start_function: x'_0 + D (dw, df))"""
        dw, df = errors(d)
        start = row[NODE_SIZE + n_pre:]
        ju = ca.SX(ju_sparsity, start[6:])
        u = ca.vertcat(dw, df)
        return start[:6] + ca.mtimes(ju, u), ca.mtimes(ju, ca.jacobian(u, unknowns))

    am = any(active[SLICES["M_a"].start:])     # the axis matrices in the graph only when estimated
    if any(active[SLICES["mu"].start:]):
        errors = lambda d: _sensor_errors(theta, d, am)  # noqa: E731
    else:
        # the biases alone: the other unknowns are held at zero (C_sb = I, no lever arm,
        # no time offset) and the nodes carry no master kinematics (zeros: prepare's
        # need_kinematics), so the errors are the biases, exactly the numbers
        # _sensor_errors computes from those zeros (781 of the step's 16,243 operations before its node-only parts and chain rule;
        # with a flexure model's kinematics they are (f + b) - f there, b here: within
        # an ulp of f)
        errors = lambda d: (theta[SLICES["b_g"]], theta[SLICES["b_a"]])  # noqa: E731
    # the stages and, by the chain rule over them, their derivatives in theta (K_i =
    # d k_i / d theta: the stage's own at fixed state plus its state Jacobian times the
    # state's): the same numbers as CasADi's derivative of the whole step (to rounding,
    # 2e-16 relative). With the node-only parts made once per row (node_pre_function,
    # node_start_function: 207 and 1,106 operations a row) and each stage's derivative
    # by the implicit function theorem (_rates_and_derivative) the step is 8,810
    # operations with the biases alone (15,462 as CasADi's derivative of the whole step;
    # its residual alone 2,059, was 3,107) and 11,600 with mu (26,720; 2,840, was 3,888)
    k1, e1 = first(a, da)
    k2, jx2, e2 = rates(m, x_a + 0.5 * dt * k1, dm)
    k3, jx3, e3 = rates(b, x_a + dt * (2 * k2 - k1), db)
    d1 = e1
    d2 = ca.mtimes(jx2, 0.5 * dt * d1) + e2
    d3 = ca.mtimes(jx3, dt * (2 * d2 - d1)) + e3
    x_pred = x_a + dt / 6.0 * (k1 + 4 * k2 + k3)
    r = ca.mtimes(wsqrt, x_b - x_pred)
    jac = ca.mtimes(wsqrt, dt / 6.0 * (d1 + 4 * d2 + d3))      # -d r / d theta = W d x_pred / d theta
    return ca.Function("windowed_step", [theta, a, m, b, wsqrt, dt], [r, jac])


@functools.lru_cache(maxsize=None)
def residual_function(active: tuple) -> ca.Function:
    """residual(theta, a, m, b, wsqrt, dt) -> r (6): the step's whitened residual alone
    (the noise estimate and the consistency check need no Jacobian: a fraction of the
    step function's cost)."""
    step = step_function(active)
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    r, _ = step(*ins)
    return ca.Function("windowed_residual", ins, [r])


@functools.lru_cache(maxsize=None)
def normal_function(active: tuple) -> ca.Function:
    """normal(theta, a, m, b, wsqrt, dt) -> (J^T J (p x p), J^T r (p), r^T r) of one step."""
    step = step_function(active)
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    r, j = step(*ins)
    return ca.Function("windowed_normal", ins, [ca.mtimes(j.T, j), ca.mtimes(j.T, r), ca.dot(r, r)])


@dataclass
class WindowedData:
    """Everything the estimator reads, on common epochs t_s (N,), s.

    nodes: (N, node_width()) the per-epoch columns of NODE (master attitude rad, NED
    velocity m/s, lat rad, h m, slave f instant m/s^2, eps rad, dv m/s, dp, master body
    w, w', w'' rad/s.., f, f', f'' m/s^2..), then the error rates' node-only part
    (node_pre_function); mids: (N-1, node_width()) the same at the step midpoints; wsqrt: (N-1, 6, 6) the whitening of each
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
