"""The batch strapdown's compiled kernels (aligner.core.ins_kernel, c/aligner_batch_ins.c)
against ins.py's numpy path: the same navigation solution to float precision for every
sample meaning, gravity model and record length, the same estimates, the same refusal
when a block does not converge, and the numpy path when no compiler builds them.

Run with -s to see the measured differences.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aligner.core import earth, ins, ins_kernel
from aligner.core.errors import StrapdownDivergedError
from aligner.core.samples import cell_edges
from aligner.sim.simulator import simulate

#: the paths round in a different order (Lagrange bases for the Vandermonde solves,
#: sequential quaternion products for the prefix products, the coning integral's closed
#: polynomial for its Gauss rule, small-angle series): per step the difference is a few
#: ulps, ~1e-16 rad in attitude and ~ulp(150 m/s) = 3e-14 m/s in velocity, and it adds up
#: as rounding does over the 6000 steps of a 60-s record. The bounds are test_ins.py's
#: rounding floors (FLOOR there, 30x the per-step ulps): attitude 3e-14 rad, velocity
#: 3e-12 m/s. Position is stored as the start plus an offset, so a latitude or longitude
#: differs by whole ulps of the angle (1 ulp of latitude near 0.6 rad = 7e-10 m): 4 ulps.
#: Measured worst: 4e-15 rad, 6e-13 m/s, 7.1e-10 m (one ulp) on S4, the S-turns.
TOL_ATT_RAD, TOL_VEL_MPS, TOL_POS_M = 3e-14, 3e-12, 2.9e-9


@pytest.fixture(scope="module")
def lib():
    lib = ins_kernel.library()
    if lib is None:
        pytest.skip("no C compiler: the batch strapdown's kernels cannot be built")
    return lib


def _numpy_path(monkeypatch, *args, **kwargs):
    with monkeypatch.context() as mp:
        mp.setattr(ins_kernel, "library", lambda: None)
        return ins.integrate(*args, **kwargs)


def _differences(a, b, qa, qb):
    att = (Rotation.from_quat(qa[:, [1, 2, 3, 0]]) * Rotation.from_quat(qb[:, [1, 2, 3, 0]]).inv()).magnitude().max()
    vel = np.abs(a.v_ned_mps - b.v_ned_mps).max()
    rn, re = earth.radii_m(b.lat_rad)
    pos = max(np.abs((a.lat_rad - b.lat_rad) * rn).max(), np.abs((a.lon_rad - b.lon_rad) * re).max(),
              np.abs(a.h_m - b.h_m).max())
    return att, vel, pos


@pytest.mark.parametrize("scenario, samples, gravity, n_epochs", [
    ("S4", "instant", "wgs84", 6001),
    ("S4", "mean-prev", "j2", 6001),
    ("S1", "mean-next", "somigliana-linear", 6001),
    ("S3", "instant", "j2", 101),
    ("S1", "instant", "wgs84", 4),
    ("S1", "mean-prev", "wgs84", 3),
    ("S1", "instant", "somigliana-linear", 2),
    ("S1", "mean-next", "j2", 2),
])
def test_compiled_and_numpy_paths_agree(lib, monkeypatch, scenario, samples, gravity, n_epochs):
    sim = simulate(scenario, heading_deg=45, rate_hz=100, duration_s=max(3, n_epochs // 100), seed=1,
                   imu_samples=samples)
    m = sim.master
    args = (m.imu.t_s[:n_epochs], m.imu.f_b_mps2[:n_epochs], m.imu.w_ib_b_radps[:n_epochs], m.nav.at(0))
    kw = dict(imu_samples=samples, gravity=gravity, return_quaternions=True)
    a, qa = ins.integrate(*args, **kw)
    b, qb = _numpy_path(monkeypatch, *args, **kw)
    att, vel, pos = _differences(a, b, qa, qb)
    print(f"\n{scenario} {samples} {gravity} {n_epochs}: {att:.1e} rad, {vel:.1e} m/s, {pos:.1e} m")
    assert att < TOL_ATT_RAD and vel < TOL_VEL_MPS and pos < TOL_POS_M
    assert np.array_equal(a.t_s, b.t_s)
    # the same quaternion, not only the same rotation (the Kalman filter takes it as it is)
    assert np.abs(qa - qb).max() < TOL_ATT_RAD


@pytest.mark.parametrize("samples", ["instant", "mean-prev", "mean-next"])
def test_body_parts_agree_to_ulps(lib, samples):
    """The body increments alone (phi, u_b) of both paths, 2 to 1001 epochs: each is a sum
    of a few dozen products, rounded in another order, so they agree to a few ulps of the
    largest value (bound 8 ulps = 1.8e-15 relative; measured 5.7e-16)."""
    sim = simulate("S4", heading_deg=45, rate_hz=100, duration_s=10, seed=1, imu_samples=samples)
    m = sim.master.imu
    for n in (2, 3, 4, 5, 1001):
        t, f, w = m.t_s[:n], m.f_b_mps2[:n], m.w_ib_b_radps[:n]
        ref = ins.body_increments(t, f, w, samples)
        if samples == "instant":
            got = ins_kernel.body_instant(lib, t, f, w, ins._GAUSS)
        else:
            got = ins_kernel.body_means(lib, cell_edges(t, samples), f, w, 1 if samples == "mean-prev" else 0,
                                        ins._GAUSS)
        for a, b in zip(ref, got):
            assert a.shape == b.shape
            assert np.abs(a - b).max() <= 8 * np.finfo(float).eps * np.abs(a).max(), (samples, n)


def test_non_uniform_steps_and_a_gap_agree(lib, monkeypatch):
    """Jittered steps and a 0.3-s gap: the stencils and block limits are the same."""
    sim = simulate("S3", heading_deg=10, rate_hz=100, duration_s=30, seed=3)
    rng = np.random.default_rng(7)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.005, 0.015, 2500))])
    t = t[(t <= 29.9) & ((t < 12.0) | (t > 12.3))]
    f, w = sim.trajectory.imu(t)
    kw = dict(imu_samples="instant", return_quaternions=True)
    a, qa = ins.integrate(t, f, w, sim.master.nav.at(0), **kw)
    b, qb = _numpy_path(monkeypatch, t, f, w, sim.master.nav.at(0), **kw)
    att, vel, pos = _differences(a, b, qa, qb)
    assert att < TOL_ATT_RAD and vel < TOL_VEL_MPS and pos < TOL_POS_M


def test_a_block_that_does_not_converge_is_refused_alike(lib, monkeypatch):
    """One sweep allowed (the stopping rule needs two): both paths refuse the first block
    with the same message (its epochs and the last changes, to the 3 digits shown)."""
    sim = simulate("S1", heading_deg=45, rate_hz=100, duration_s=3, seed=1)
    m = sim.master
    args = (m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0))
    monkeypatch.setattr(ins, "_MAX_SWEEPS", 1)
    with pytest.raises(StrapdownDivergedError) as compiled:
        ins.integrate(*args)
    with pytest.raises(StrapdownDivergedError) as numpy_path:
        _numpy_path(monkeypatch, *args)
    assert str(compiled.value) == str(numpy_path.value)
    assert "t = 0.000..3.000 s" in str(compiled.value)


def test_bad_arguments_are_refused_by_the_c_routines(lib):
    one = np.zeros(3)
    rc = lib.aligner_batch_body_instant(1, one.ctypes.data, one.ctypes.data, one.ctypes.data,
                                        ins._GAUSS.ctypes.data, one.ctypes.data, one.ctypes.data)
    assert rc == -1
    with pytest.raises(ValueError, match="refused"):
        ins_kernel.body_means(lib, np.arange(4.0), np.zeros((3, 3)), np.zeros((3, 3)), 2, ins._GAUSS)
    with pytest.raises(ValueError, match="cell edges"):
        ins_kernel.body_means(lib, np.arange(3.0), np.zeros((3, 3)), np.zeros((3, 3)), 1, ins._GAUSS)
    t = np.array([0.0, 0.01])
    with pytest.raises(ValueError, match="refused"):
        ins_kernel.navigate(lib, t, np.zeros((1, 3)), np.zeros((1, 5, 3)), [0.6, 0.1, 0.0], 3, ins._GAUSS,
                            10.0, 1e-9, 1e-8, 40, np.zeros((2, 4)), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="C-contiguous"):
        ins_kernel.navigate(lib, t, np.zeros((1, 3)), np.zeros((1, 5, 3)), [0.6, 0.1, 0.0], 0, ins._GAUSS,
                            10.0, 1e-9, 1e-8, 40, np.zeros((4, 2)).T, np.zeros((2, 3)), np.zeros((2, 3)))


def test_without_a_compiler_the_numpy_path_runs(monkeypatch, tmp_path, lib):
    """$CC that does not exist (and an empty cache): library() is None and integrate gives
    the numpy path's solution exactly."""
    sim = simulate("S1", heading_deg=45, rate_hz=100, duration_s=3, seed=1)
    m = sim.master
    args = (m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0))
    reference = _numpy_path(monkeypatch, *args)
    monkeypatch.setenv("CC", "no-such-compiler-for-aligner")
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path))
    ins_kernel.forget_library()
    try:
        assert ins_kernel.library() is None
        sol = ins.integrate(*args)
        for name in ("rpy_rad", "v_ned_mps", "lat_rad", "lon_rad", "h_m"):
            assert np.array_equal(getattr(sol, name), getattr(reference, name)), name
    finally:
        ins_kernel.forget_library()


@pytest.mark.parametrize("method", ["differential", "kalman"])
def test_the_methods_estimates_agree(lib, monkeypatch, method):
    """The two paths under a whole method (S4, paper grade, 60 s): the INS solutions differ
    by the rounding bounds above (velocity 3e-12 m/s), while one sigma of an accelerometer
    bias moves the velocity error by about sigma x T = 2e-6 m/s^2 x 60 s = 1e-4 m/s (a gyro
    sigma likewise through the attitude): the estimates may move by ~3e-8 sigma, and the
    estimator's own solve rounds at ~1e-12 of the estimate. Bound: 1e-6 sigma on the
    estimates and 1e-6 relative on the sigmas. Measured (gyro, the larger): differential
    1.1e-8 sigma, sigmas 4.0e-9 relative; Kalman 9.3e-9 sigma, sigmas 1.2e-9."""
    import aligner

    sim = simulate("S4", heading_deg=45, grade="paper", rate_hz=100, duration_s=60, seed=1)
    a = aligner.estimate(sim.master, sim.slave, method=method)
    with monkeypatch.context() as mp:
        mp.setattr(ins_kernel, "library", lambda: None)
        b = aligner.estimate(sim.master, sim.slave, method=method)
    for est, sig in (("bias_acc_mps2", "sigma_bias_acc_mps2"), ("bias_gyro_radps", "sigma_bias_gyro_radps")):
        ea, eb = np.asarray(getattr(a, est)), np.asarray(getattr(b, est))
        sa, sb = np.asarray(getattr(a, sig)), np.asarray(getattr(b, sig))
        print(f"\n{method} {est}: {np.max(np.abs(ea - eb) / sb):.1e} sigma, sigma {np.max(np.abs(sa / sb - 1)):.1e}")
        assert np.all(np.abs(ea - eb) < 1e-6 * sb)
        assert np.all(np.abs(sa / sb - 1.0) < 1e-6)


def test_the_first_guess_leaves_three_sweeps_a_block(lib, monkeypatch):
    """The sweeps' first guess (ins.py _guess_block, the Earth terms held at the block's
    first epoch: ~1e-2 m/s from the fixed point on a 5-s block of S4's S-turns) leaves
    three sweeps a block to the stopping rule, where holding the first epoch's state took
    four: the compiled kernel reports the most sweeps a block took; the numpy path forms
    the position rates once for its guess and once a sweep."""
    m = simulate("S4", heading_deg=45, rate_hz=100, duration_s=20, seed=1).master
    t, f, w, nav0 = m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0)
    n = len(t)
    phi, u_b = ins_kernel.body_instant(lib, t, f, w, ins._GAUSS)
    q_att, v, dpos = np.zeros((n, 4)), np.zeros((n, 3)), np.zeros((n, 3))
    q_att[0] = Rotation.from_euler("ZYX", np.asarray(nav0.rpy_rad)[::-1]).as_quat()
    v[0] = nav0.v_ned_mps
    rc, diag = ins_kernel.navigate(lib, t, phi, u_b, [nav0.lat_rad, nav0.lon_rad, nav0.h_m], 0, ins._GAUSS,
                                   ins._BLOCK_SECONDS, ins._TOL_V_MPS, ins._TOL_POS_M, ins._MAX_SWEEPS, q_att, v, dpos)
    assert rc == ins_kernel.OK and diag[0] == 3
    calls = []
    position_rate = earth.position_rate
    monkeypatch.setattr(earth, "position_rate", lambda *a: calls.append(1) or position_rate(*a))
    _numpy_path(monkeypatch, t, f, w, nav0)
    blocks = -(-(n - 1) // ins._BLOCK_EPOCHS)
    assert len(calls) == 4 * blocks
