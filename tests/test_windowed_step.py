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


def test_node_pre_compiled_equals_the_casadi_map_and_the_uncut_rates():
    """with_node_pre's columns: the compiled row loop gives the CasADi map's numbers bit
    for bit (the same generated operations), and the rates through core on them are the
    uncut rate function's, bit for bit (the graph cut, not rewritten)."""
    data = _data(False)
    rows = np.ascontiguousarray(data.nodes[:, :M.NODE_SIZE])
    assert data.nodes.shape[1] == M.node_width() > M.NODE_SIZE
    none = np.zeros(0)
    mapped = np.asarray(M.node_pre_function().map(len(rows), "serial")(none, rows.T, none)).reshape(len(rows), -1)
    np.testing.assert_array_equal(data.nodes[:, M.NODE_SIZE:], mapped)
    if WS._compiled_pre() is None:
        pytest.skip("no C compiler: the CasADi map is the only path")
    np.testing.assert_array_equal(WS.with_node_pre(rows), data.nodes)
    _, core = M._rate_parts()
    rates = M._rate_function()
    rng = np.random.default_rng(1)
    for k in (0, 57, len(rows) - 1):
        dw, df = rng.normal(size=3) * 1e-4, rng.normal(size=3) * 1e-2
        want = np.asarray(rates(rows[k], dw, df))
        got = np.asarray(core(data.nodes[k, M.NODE_SIZE:], rows[k], dw, df))
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("misalignment", [False, True])
def test_chain_rule_jacobian_equals_the_derivative_of_the_whole_step(misalignment):
    """The step's Jacobian by the chain rule over its three stages (step_function) against
    CasADi's derivative of its residual graph (the same residual, bit for bit): the same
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
