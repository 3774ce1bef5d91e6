"""The Kalman filter's per-segment shortcuts: the slave INS integrated unchecked on a record
checked once (aligner.core.ins.integrate(checked=True)), the master's part of the model
inputs formed for many segments at once (aligner.estimators.kalman.model.master_inputs),
and the array addresses the compiled calls take (aligner.core.cbuild.address): each the
same bits as what it replaces (exact comparisons: the arithmetic is the same)."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core import cbuild, ins, ins_kernel
from aligner.core.data import NavSolution
from aligner.estimators.kalman.blocks import MasterInputs
from aligner.estimators.kalman.model import imu_inputs, master_inputs, model_inputs
from aligner.sim.simulator import simulate

#: c/aligner_batch_ins.h's Gauss-Legendre nodes and weights on [0, 1] (5 outer, 4 inner)
GAUSS = np.concatenate([(np.polynomial.legendre.leggauss(5)[0] + 1) / 2, np.polynomial.legendre.leggauss(5)[1] / 2,
                        (np.polynomial.legendre.leggauss(4)[0] + 1) / 2, np.polynomial.legendre.leggauss(4)[1] / 2])


@pytest.fixture(scope="module")
def sim():
    return simulate("S4", heading_deg=45, rate_hz=100, duration_s=20, seed=1)


def test_the_address_is_the_arrays_data_pointer():
    a = np.arange(12.0).reshape(4, 3)
    ro = np.arange(5.0)
    ro.flags.writeable = False
    for x in (a, a[1:], ro, np.zeros(0), np.zeros(3, dtype=np.uint8)):
        assert cbuild.address(x) == x.ctypes.data


@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_integrating_checked_inputs_unchecked_gives_the_same_bits(sim, samples):
    m = sim.master
    t, f, w = ins.check_inputs(m.imu.t_s[:301], m.imu.f_b_mps2[:301], m.imu.w_ib_b_radps[:301], samples)
    a, qa = ins.integrate(t, f, w, m.nav.at(0), imu_samples=samples, return_quaternions=True)
    b, qb = ins.integrate(t, f, w, m.nav.at(0), imu_samples=samples, return_quaternions=True, checked=True)
    assert np.array_equal(qa, qb)
    for name in ("t_s", "rpy_rad", "v_ned_mps", "lat_rad", "lon_rad", "h_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name))


def test_the_checks_refuse_what_integrate_refuses(sim):
    m = sim.master
    f = m.imu.f_b_mps2[:10].copy()
    f[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ins.check_inputs(m.imu.t_s[:10], f, m.imu.w_ib_b_radps[:10], "instant")
    with pytest.raises(ValueError, match="increasing"):
        ins.check_inputs(m.imu.t_s[:10][::-1], m.imu.f_b_mps2[:10], m.imu.w_ib_b_radps[:10], "instant")


def test_the_master_inputs_of_many_segments_are_each_segments_to_the_bit(sim):
    nav, imu = sim.master.nav, sim.slave
    whole = MasterInputs(nav)
    for k0, k1 in ((0, 100), (100, 200), (1234, 1334), (1990, 1999)):
        sub = NavSolution(*(x[k0:k1 + 1] for x in (nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad,
                                                   nav.h_m)))
        f, w = imu.f_b_mps2[k0:k1 + 1], imu.w_ib_b_radps[k0:k1 + 1]
        ref = model_inputs(sub, f, w, "instant")
        for got in (whole.rows(k0, k1) + imu_inputs(f, w, "instant"), master_inputs(nav, k0, k1) + imu_inputs(f, w, "instant")):
            assert len(got) == len(ref)
            for x, y in zip(got, ref):
                assert np.array_equal(x, y)


@pytest.mark.parametrize("n_epochs", [2, 3, 101, 1500])
def test_the_strapdown_in_one_call_is_its_two_calls_to_the_bit(sim, n_epochs):
    lib = ins_kernel.library()
    if lib is None:
        pytest.skip("no C compiler: the batch strapdown's kernels cannot be built")
    m = sim.master
    t, f, w = (np.ascontiguousarray(x[:n_epochs]) for x in (m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps))
    p0 = np.array([m.nav.lat_rad[0], m.nav.lon_rad[0], m.nav.h_m[0]])
    out = []
    for one_call in (False, True):
        q, v, dp = np.zeros((n_epochs, 4)), np.zeros((n_epochs, 3)), np.zeros((n_epochs, 3))
        q[0], v[0] = (0.1, 0.2, 0.3, np.sqrt(1 - 0.14)), m.nav.v_ned_mps[0]
        args = (0, GAUSS, 10.0, 1e-9, 1e-8, 40, q, v, dp)
        if one_call:
            rc, diag = ins_kernel.integrate_instant(lib, t, f, w, p0, *args)
        else:
            phi, u_b = ins_kernel.body_instant(lib, t, f, w, GAUSS)
            rc, diag = ins_kernel.navigate(lib, t, phi, u_b, p0, *args)
        assert rc == ins_kernel.OK
        out.append((q, v, dp, diag))
    for x, y in zip(*out):
        assert np.array_equal(x, y)
