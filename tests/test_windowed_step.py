"""The windowed step's graph (aligner.estimators.windowed.model): the rates' node-only part made
once per row, and the Jacobian by the chain rule over the stages, against the graph they cut."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from aligner.core.grades import noise_densities
from aligner.estimators.windowed import model as M
from aligner.estimators.windowed import solve as WS
from aligner.estimators.windowed.data import prepare
from aligner.sim.simulator import simulate


def _data(misalignment: bool):
    sim = simulate("S3", grade="tactical", seed=4, duration_s=2.0, misalignment_rad=[2e-3, -1e-3, 3e-3])
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    return prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=misalignment)


def test_node_columns_compiled_equal_the_casadi_map_and_the_uncut_rates():
    """with_node_pre's columns: the compiled row loops give the CasADi map's numbers bit
    for bit (the same generated operations); the rates through core on the node-only
    part are the uncut rate function's, bit for bit (the graph cut, not rewritten); the
    first stage from a node's start columns, x'_0 + D (dw, df), is the rates at the
    node's own state to rounding (the sensor error's terms added after the rest instead
    of among them: a few ulps of the terms summed, the specific force's size, ~10 m/s^2,
    in the velocity rows, the Earth rate's and the gyro error's, ~1e-4 rad/s here, in
    the angle rows; held to 1e-14 of those, measured 4e-16 m/s^2), and the midpoints'
    start columns are zeros."""
    data = _data(False)
    rows = np.ascontiguousarray(data.nodes[:, :M.NODE_SIZE])
    n_pre = M.node_pre_function().nnz_out(0)
    assert data.nodes.shape[1] == M.node_width() == M.NODE_SIZE + n_pre + M.node_start_function().nnz_out(0)
    none = np.zeros(0)
    pre = data.nodes[:, M.NODE_SIZE:M.NODE_SIZE + n_pre]
    if WS.compiled_pre() is not None:
        # prepare's compiled row loops against CasADi's map (without a compiler prepare's
        # columns are the map's own, and only the checks below apply)
        mapped = np.asarray(M.node_pre_function().map(len(rows), "serial")(none, rows.T, none))
        np.testing.assert_array_equal(pre, mapped.reshape(len(rows), -1))
        starts = np.asarray(M.node_start_function().map(len(rows), "serial")(none, data.nodes.T, none))
        np.testing.assert_array_equal(data.nodes[:, M.NODE_SIZE + n_pre:], starts.reshape(len(rows), -1))
    assert not np.any(data.mids[:, M.NODE_SIZE + n_pre:])
    _, core, _ = M.rate_parts()
    rates = M.rate_function()
    ju_sparsity = M.stage_function().sparsity_out(2)
    rng = np.random.default_rng(1)
    for k in (0, 57, len(rows) - 1):
        dw, df = rng.normal(size=3) * 1e-4, rng.normal(size=3) * 1e-2
        want = np.asarray(rates(rows[k], dw, df)).ravel()
        np.testing.assert_array_equal(np.asarray(core(pre[k], rows[k], dw, df)).ravel()[:6], want)
        start = data.nodes[k, M.NODE_SIZE + n_pre:]
        first = start[:6] + np.asarray(ca.DM(ju_sparsity, start[6:])) @ np.r_[dw, df]
        size = np.r_[np.full(3, max(1e-4, np.max(np.abs(want[:3])))), np.full(3, np.linalg.norm(data.nodes[k, 8:11]))]
        np.testing.assert_array_less(np.abs(first - want), 1e-14 * size)


@pytest.mark.parametrize("misalignment", [False, True])
def test_chain_rule_jacobian_equals_the_derivative_of_the_whole_step(misalignment):
    """The step's Jacobian by the chain rule over its three stages (step_function) against
    CasADi's derivative of its residual graph (the same residual, bit for bit; with the
    first stage from its node's columns, node_start_function, a constant there): the same
    derivative, each entry's products summed in another order. Held to 1e-13 of each
    column's largest entry: an entry is a sum of a few hundred rounded products, each
    within 1.1e-16 relative, so the two orders differ by at most ~1e-14 of the terms'
    scale (measured 1.8e-16 on random rows); a wrong chain term (a stage's state
    derivative left out) moves the columns by dt |F| ~ 1e-3 of their size."""
    data = _data(misalignment)
    active = tuple(bool(a) for a in WS.active_mask(estimate_misalignment=misalignment))
    step = M.step_function(active)
    ins = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    r, _ = step(*ins)
    idx = [i for i, on in enumerate(active) if on]
    ad = ca.Function("ad", ins, [r, -ca.jacobian(r, ca.vertcat(*[ins[0][i] for i in idx]))])
    theta = np.zeros(M.N_THETA)
    theta[:6] = [1e-3, -2e-3, 3e-3, 1e-6, -2e-6, 3e-6]
    if misalignment:
        theta[6:9] = [2e-3, -1e-3, 3e-3]
    wt = data.wsqrt
    for k in (0, 31, len(data.dt_s) - 1):
        args = (theta, data.nodes[k], data.mids[k], data.nodes[k + 1], wt[k], data.dt_s[k])
        r1, j1 = (np.asarray(x) for x in step(*args))
        r2, j2 = (np.asarray(x) for x in ad(*args))
        np.testing.assert_array_equal(r1, r2)
        scale = np.max(np.abs(j2), axis=0)
        assert np.all(scale > 0)
        np.testing.assert_array_less(np.abs(j1 - j2), np.broadcast_to(1e-13 * scale, j1.shape))
