"""aligner.sim.simulator: the trajectory's consistency, the scenarios, sample meanings, the slave's
error model (noise statistics, biases, misalignment, scale factor, lever arm, time
offset, bias instability), grades, seeds and every bad parameter."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from aligner.core import earth
from aligner.core.data import ImuData, MasterData, NavSolution, Truth
from aligner.core.grades import GRADES
from aligner.core.rotations import mounting_dcm
from aligner.sim.record import OVERRIDES
from aligner.sim.simulator import Simulation, simulate

DEG = np.pi / 180
NOISE_OFF = dict(vrw_mps_rts=0.0, arw_rad_rts=0.0)
MIX = [
    {"kind": "accelerate", "duration_s": 8, "dv_mps": 15},
    {"kind": "turn", "duration_s": 10, "dheading_deg": -60},
    {"kind": "climb", "duration_s": 10, "dh_m": 120},
    {"kind": "roll_sweep", "duration_s": 8, "amplitude_deg": 10, "freq_hz": 0.5},
    {"kind": "cruise", "duration_s": 4},
]


def skew(x):
    return np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])


def central_diff(fn, t, step):
    """4th-order central difference; truncation step^4 f^(5)/30, rounding ~ eps |f| / step."""
    return (fn(t - 2 * step) - 8 * fn(t - step) + 8 * fn(t + step) - fn(t + 2 * step)) / (12 * step)


# ------------------------------------------------------------------- trajectory


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S1", "S3", "S4", "MIX"])
def test_inverse_mechanization_is_consistent_with_the_forward_one(scenario):
    """The ideal IMU put through the generated forward mechanization gives back the
    trajectory's own derivatives, taken here by finite differences of C_b^n, v and
    position (independent of the sim's analytic rates). FD step 1e-3 s: truncation
    ~1e-12 x fifth derivative, rounding ~1e-16/1e-3 -> 1e-13 relative; tolerances 1e-9
    (relative to each quantity's scale)."""
    sim = simulate(MIX if scenario == "MIX" else scenario, heading_deg=30, rate_hz=10, seed=0, **NOISE_OFF)
    traj = sim.trajectory
    t = np.linspace(0.5, sim.truth.params["duration_s"] - 0.5, 97)
    nav = traj.nav(t)
    c = Rotation.from_euler("ZYX", nav.rpy_rad[:, ::-1]).as_matrix()
    f_b, w_b = traj.imu(t)
    c_dot, v_dot, p_dot = earth.mechanization_rates(c, nav.v_ned_mps, nav.lat_rad, nav.h_m, f_b, w_b)

    def dcm(tt):
        return Rotation.from_euler("ZYX", traj.nav(tt).rpy_rad[:, ::-1]).as_matrix()

    def pos(tt):
        p = traj.position(tt)
        return p - np.array([traj.lat0_rad, traj.lon0_rad, traj.h0_m])

    step = 1e-3
    np.testing.assert_allclose(c_dot, central_diff(dcm, t, step), rtol=0, atol=1e-9)
    np.testing.assert_allclose(v_dot, central_diff(traj.velocity, t, step), rtol=0, atol=1e-9)
    fd_pos = central_diff(pos, t, step)
    # lat, lon are rounded at ulp(0.9 rad) = 1.1e-16: the difference quotient carries
    # ~18 * 1.1e-16 / (12 * 1e-3) = 2e-13 rad/s of rounding (lat' ~ 1e-5 rad/s).
    np.testing.assert_allclose(p_dot[:, :2], fd_pos[:, :2], rtol=0, atol=3e-13)
    np.testing.assert_allclose(p_dot[:, 2], fd_pos[:, 2], rtol=0, atol=1e-9 * 10)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S4", "MIX"])
def test_position_satisfies_the_position_ode(scenario):
    """Position increments over every 0.5 s equal the 16-point Gauss-Legendre integral of
    position_rate(lat(t), h(t), v(t)) along the trajectory: the quadrature is exact to
    ~1e-16 relative for these smooth rates, so what remains is the ODE solver's error
    (DOP853, rtol 1e-13). Tolerance 1e-13 rad (0.6 um) and 1e-8 m in height."""
    sim = simulate(MIX if scenario == "MIX" else scenario, rate_hz=10, seed=0, **NOISE_OFF)
    traj = sim.trajectory
    edges = np.arange(0.0, sim.truth.params["duration_s"] + 1e-9, 0.5)
    if len(traj.breakpoints_s):     # each integral over a smooth piece
        edges = np.unique(np.concatenate([edges, traj.breakpoints_s[(traj.breakpoints_s > 0)
                                                                    & (traj.breakpoints_s < edges[-1])]]))
    x, w = np.polynomial.legendre.leggauss(16)
    a, b = edges[:-1], edges[1:]
    tq = (a[:, None] + (b - a)[:, None] * (x + 1) / 2).ravel()
    p = traj.position(tq)
    rate = earth.position_rate(p[:, 0], p[:, 2], traj.velocity(tq)).reshape(len(a), 16, 3)
    integral = np.einsum("nqc,q->nc", rate, w / 2) * (b - a)[:, None]
    inc = np.diff(traj.position(edges), axis=0)
    np.testing.assert_allclose(integral[:, :2], inc[:, :2], rtol=0, atol=1e-13)
    np.testing.assert_allclose(integral[:, 2], inc[:, 2], rtol=0, atol=1e-8)


@pytest.mark.slow
def test_scenarios_are_what_formulation_section_6_says():
    # Defaults: 35.7 N, 51.4 E, 1000 m, 50 m/s, level; 100 Hz, 60 s.
    t = np.linspace(0, 60, 601)
    for sc in ("S1", "S2", "S3", "S4"):
        sim = simulate(sc, heading_deg=135, seed=0, **NOISE_OFF)
        nav0 = sim.master.nav
        assert len(nav0) == 6001 and nav0.t_s[-1] == 60.0 and sim.truth.params["rate_hz"] == 100.0
        assert nav0.lat_rad[0] == 35.7 * DEG and nav0.lon_rad[0] == 51.4 * DEG and nav0.h_m[0] == 1000.0
        nav = sim.trajectory.nav(t)
        speed = np.linalg.norm(nav.v_ned_mps, axis=1)
        track = np.arctan2(nav.v_ned_mps[:, 1], nav.v_ned_mps[:, 0])
        f_b, _ = sim.trajectory.imu(t)
        # level flight: height constant to the ODE tolerance, no vertical velocity
        assert np.abs(nav.h_m - 1000.0).max() < 1e-9 and np.abs(nav.v_ned_mps[:, 2]).max() == 0
        np.testing.assert_allclose(nav.rpy_rad[:, 1], 0.0, atol=0)
        if sc == "S1":
            np.testing.assert_allclose(speed, 50 + 2 * t, rtol=1e-14)
            np.testing.assert_allclose(nav.rpy_rad[:, 2], 135 * DEG, rtol=1e-15)
            # forward specific force 2 m/s^2 up to the Coriolis/transport terms (2 W v < 0.03)
            assert np.abs(f_b[:, 0] - 2.0).max() < 0.03
        if sc == "S2":
            np.testing.assert_allclose(speed, 50.0, rtol=1e-15)
            np.testing.assert_allclose(nav.rpy_rad, np.broadcast_to(nav.rpy_rad[:1], nav.rpy_rad.shape), atol=1e-15)
        if sc == "S3":
            np.testing.assert_allclose(nav.rpy_rad[:, 0], 20 * DEG * np.sin(2 * np.pi * 0.25 * t), atol=1e-15)
            np.testing.assert_allclose(speed, 50.0, rtol=1e-15)
        if sc == "S4":
            psi = 135 * DEG + 30 * DEG * np.sin(2 * np.pi * 0.05 * t)
            np.testing.assert_allclose(nav.rpy_rad[:, 2], psi, atol=1e-14)
            np.testing.assert_allclose(track, psi, atol=1e-14)
            psi_dot = 30 * DEG * 2 * np.pi * 0.05 * np.cos(2 * np.pi * 0.05 * t)
            g0 = float(earth.normal_gravity_mps2(35.7 * DEG, 1000.0))
            np.testing.assert_allclose(nav.rpy_rad[:, 0], np.arctan(50 * psi_dot / g0), atol=1e-14)
            # coordinated: no lateral specific force beyond Coriolis + transport (~2 W v)
            assert np.abs(f_b[:, 1]).max() < 0.01
            assert np.abs(nav.rpy_rad[:, 0]).max() > 2 * DEG   # it does bank


@pytest.mark.slow
def test_segments_do_what_they_say():
    sim = simulate(MIX, heading_deg=10, rate_hz=20, seed=0, **NOISE_OFF)
    traj = sim.trajectory
    assert sim.truth.params["duration_s"] == 40.0
    nav = traj.nav(np.array([0.0, 8.0, 18.0, 28.0, 36.0, 40.0]))
    speed = np.hypot(nav.v_ned_mps[:, 0], nav.v_ned_mps[:, 1])
    np.testing.assert_allclose(speed, [50, 65, 65, 65, 65, 65], rtol=1e-14)
    np.testing.assert_allclose(nav.rpy_rad[:, 2] / DEG, [10, 10, -50, -50, -50, -50], atol=1e-12)
    np.testing.assert_allclose(nav.h_m - 1000.0, [0, 0, 0, 120, 120, 120], atol=1e-8)
    np.testing.assert_allclose(nav.rpy_rad[:, :2], 0.0, atol=1e-14)  # level between maneuvers
    # the climb has pitched up, the sweep has rolled, both smoothly back to zero
    mid = traj.nav(np.array([23.0, 30.5]))      # mid-climb; sweep phase 2.5 pi (a crest)
    assert mid.rpy_rad[0, 1] > 5 * DEG and abs(mid.rpy_rad[1, 0]) > 1 * DEG
    # extending the record after the last segment holds the final state
    sim2 = simulate(MIX, heading_deg=10, rate_hz=20, duration_s=50, seed=0, **NOISE_OFF)
    n2 = sim2.trajectory.nav(np.array([50.0]))
    np.testing.assert_allclose(n2.v_ned_mps, sim.trajectory.nav(np.array([40.0])).v_ned_mps, atol=1e-12)


def test_location_speed_and_rate_overrides():
    sim = simulate("S2", heading_deg=-90, lat_deg=-45.0, lon_deg=-120.0, h_m=5000.0, speed_mps=200.0,
                   rate_hz=250, duration_s=2, seed=0, **NOISE_OFF)
    n = sim.master.nav
    assert len(n) == 501 and np.allclose(np.diff(n.t_s), 0.004, rtol=0, atol=1e-15)
    assert n.lat_rad[0] == -45 * DEG and n.lon_rad[0] == -120 * DEG and n.h_m[0] == 5000.0
    np.testing.assert_allclose(n.v_ned_mps[0], [0.0, -200.0, 0.0], atol=1e-12)
    assert n.lon_rad[-1] < n.lon_rad[0]      # flying west


# --------------------------------------------------------------- sample meanings


def test_interval_means_are_accurate_means_of_the_instant_rates():
    """mean-prev sample k = mean of the continuous IMU over [t_k - dt, t_k]; mean-next
    sample k = over [t_k, t_k + dt]. Checked against composite Simpson with 64
    sub-intervals (error (dt/64)^4/180 f'''' ~ 1e-17 relative here) to 1e-12 of each
    channel's scale."""
    kw = dict(heading_deg=20, rate_hz=50, duration_s=20, seed=0, **NOISE_OFF)
    inst = simulate("S3", imu_samples="instant", **kw)
    prev = simulate("S3", imu_samples="mean-prev", **kw)
    nxt = simulate("S3", imu_samples="mean-next", **kw)
    assert prev.master.imu.samples == "mean-prev" and prev.slave.samples == "mean-prev"
    traj, dt, t = inst.trajectory, 0.02, inst.master.imu.t_s
    sub = np.linspace(0.0, dt, 65)
    wts = np.ones(65)
    wts[1:-1:2], wts[2:-1:2] = 4, 2
    wts /= wts.sum()

    def simpson_mean(starts):
        tt = (starts[:, None] + sub[None, :]).ravel()
        f, w = traj.imu(tt)
        y = np.concatenate([f, w], axis=1).reshape(len(starts), 65, 6)
        return np.einsum("nqc,q->nc", y, wts)

    for sim, starts in ((prev, t - dt), (nxt, t)):
        ref = simpson_mean(starts)
        got = np.concatenate([sim.master.imu.f_b_mps2, sim.master.imu.w_ib_b_radps], axis=1)
        # scale per sensor (3 accel, 3 gyro channels together: S3 has f_x ~ 0)
        scale = np.repeat([np.abs(ref[:, :3]).max(), np.abs(ref[:, 3:]).max()], 3)
        assert np.all(np.abs(got - ref).max(axis=0) <= 1e-12 * scale)
    # same interval, same quadrature: mean-next k == mean-prev k+1 to rounding (the node
    # times t_(k+1) - dt and t_k differ in the last bit, and the 8-node sum rounds at a
    # few ulp of 0.55 rad/s: measured 3e-15)
    np.testing.assert_allclose(nxt.master.imu.w_ib_b_radps[:-1], prev.master.imu.w_ib_b_radps[1:], rtol=0, atol=1e-14)
    # instant really is the value at t_k
    f, w = traj.imu(t)
    np.testing.assert_array_equal(inst.master.imu.w_ib_b_radps, w)


def test_breakpoint_inside_an_interval_is_split():
    # a 0.013 s segment boundary inside a 100 Hz interval: the mean over that interval
    # must still match a fine Simpson mean (the integrand's kink is at the cut).
    segs = [{"kind": "accelerate", "duration_s": 1.013, "dv_mps": 3, "shape": "linear"}, {"kind": "cruise", "duration_s": 1}]
    sim = simulate(segs, rate_hz=100, seed=0, imu_samples="mean-prev", **NOISE_OFF)
    k = 102                                     # interval [1.01, 1.02] holds t = 1.013
    fx = sim.master.imu.f_b_mps2[k, 0]
    # reference: trapezoid on fine grids either side of the jump (the left one stops 1e-12
    # s short of it); f_x is smooth on each side, trapezoid error (h^2/12) f'' ~ 1e-12.
    ref = 0.0
    for lo, hi in ((1.01, 1.013 - 1e-12), (1.013, 1.02)):
        tt = np.linspace(lo, hi, 2001)
        ref += np.trapezoid(sim.trajectory.imu(tt)[0][:, 0], tt) / 0.01
    assert abs(fx - ref) < 1e-9
    f_after = sim.trajectory.imu(np.array([1.02]))[0][0, 0]
    assert abs(fx - (0.3 * 3 / 1.013 + 0.7 * f_after)) < 1e-3   # 30 % of the step still accelerating


# -------------------------------------------------------------------- slave noise


def allan_deviation(x, m):
    """Non-overlapping Allan deviation of the columns of x at cluster size m samples."""
    k = len(x) // m
    y = x[: k * m].reshape(k, m, -1).mean(axis=1)
    return np.sqrt(0.5 * np.mean(np.diff(y, axis=0) ** 2, axis=0))


@pytest.mark.slow
@pytest.mark.parametrize("grade", ["paper", "tactical"])
def test_slave_noise_matches_requested_densities(grade):
    """White noise: per-sample std = N sqrt(rate) and Allan deviation at tau = 1 s = N.

    Record: 6000 s at 50 Hz (300 001 samples, 6000 clusters of 1 s). Scatter of the
    estimators for white noise: sample std 1/sqrt(2n) = 0.13 % (5 % is 39 sigma);
    non-overlapping Allan deviation sqrt(3/(4 (K-1))) = 1.1 % (5 % is 4.5 sigma). So a 5 %
    miss is a wrong density, not bad luck; the std is also held to 4 sigma (0.52 %).
    Measured (tactical): std/expected 0.9986 .. 1.0013, adev/N 0.977 .. 1.012.
    """
    rate = 50.0
    sim = simulate("S2", grade=grade, duration_s=6000, rate_hz=rate, seed={"paper": 5, "tactical": 6}[grade])
    p = sim.truth.params
    n_acc = sim.slave.f_b_mps2 - sim.master.imu.f_b_mps2 - sim.truth.bias_acc_mps2
    n_gyr = sim.slave.w_ib_b_radps - sim.master.imu.w_ib_b_radps - sim.truth.bias_gyro_radps
    dens_acc, dens_gyr = np.array(p["vrw_mps_rts"]), np.array(p["arw_rad_rts"])
    if grade == "paper":
        # per-sample std one tenth of the smallest bias; N = sigma / sqrt(fs)
        np.testing.assert_allclose(p["noise_std_acc_mps2"], 1e-4, rtol=1e-15)
        np.testing.assert_allclose(p["noise_std_gyro_radps"], 1e-7, rtol=1e-15)
        np.testing.assert_allclose(dens_acc, 1e-4 / math.sqrt(rate), rtol=1e-15)
    else:
        np.testing.assert_allclose(dens_acc, 0.065 * 0.3048 / 60, rtol=1e-15)   # 0.065 ft/s/sqrt(h)
        np.testing.assert_allclose(dens_gyr, 0.125 * DEG / 60, rtol=1e-15)      # 0.125 deg/sqrt(h)
    n = len(n_acc)
    rows = []
    for name, x, dens in (("acc", n_acc, dens_acc), ("gyro", n_gyr, dens_gyr)):
        std_ratio = x.std(axis=0) / (dens * math.sqrt(rate))
        adev_ratio = allan_deviation(x, int(rate)) / dens
        rows.append(f"{grade} {name}: std/expected {np.round(std_ratio, 4)}, adev(1 s)/N {np.round(adev_ratio, 4)}")
        assert np.all(np.abs(std_ratio - 1) < 0.05) and np.all(np.abs(adev_ratio - 1) < 0.05), rows
        assert np.all(np.abs(std_ratio - 1) < 4 / math.sqrt(2 * n)), rows
        assert np.abs(x.mean(axis=0)).max() < 4 * (dens * math.sqrt(rate)).max() / math.sqrt(n)
    print("\n" + "\n".join(rows))


def test_slave_bias_equals_truth():
    # noise off: slave - ideal master IMU is exactly the bias, to the rounding of f + b
    # (|f| ~ 10 m/s^2: 2e-15) and w + b (below).
    sim = simulate("S4", grade="paper", seed=3, rate_hz=50, duration_s=20, **NOISE_OFF)
    np.testing.assert_allclose(sim.slave.f_b_mps2 - sim.master.imu.f_b_mps2,
                               np.broadcast_to(sim.truth.bias_acc_mps2, (1001, 3)), rtol=0, atol=4e-15)
    # (w + b) - w rounds at ulp(|w| <= 0.2 rad/s) = 3e-17
    np.testing.assert_allclose(sim.slave.w_ib_b_radps - sim.master.imu.w_ib_b_radps,
                               np.broadcast_to(sim.truth.bias_gyro_radps, (1001, 3)), rtol=0, atol=1e-16)
    np.testing.assert_array_equal(sim.truth.bias_acc_mps2, [0.001, 0.002, 0.003])
    np.testing.assert_array_equal(sim.truth.bias_gyro_radps, [1e-6, 5e-6, 8e-6])
    assert sim.truth.params["bias_acc_mps2"] == [0.001, 0.002, 0.003]
    np.testing.assert_array_equal(sim.bias_acc_series_mps2, np.broadcast_to(sim.truth.bias_acc_mps2, (1001, 3)))
    # overriding the bias wins over the grade; a scalar applies to all three axes
    sim = simulate("S2", grade="tactical", seed=3, rate_hz=10, duration_s=2, bias_acc_mps2=0.01,
                   bias_gyro_radps=[1e-5, -2e-5, 3e-5], **NOISE_OFF)
    np.testing.assert_array_equal(sim.truth.bias_acc_mps2, [0.01, 0.01, 0.01])
    np.testing.assert_array_equal(sim.truth.bias_gyro_radps, [1e-5, -2e-5, 3e-5])


def test_grade_presets_in_si():
    ug, mg, dph = 9.80665e-6, 9.80665e-3, DEG / 3600
    expect = {
        # grade: (|b_a| range, |b_g| range, VRW m/s/sqrt(s), ARW rad/sqrt(s))
        "navigation": ((25 * ug, 25 * ug), (0.0035 * dph, 0.0035 * dph), 20 * ug, 0.002 * DEG / 60),
        "tactical": ((mg, mg), (dph, dph), 0.065 * 0.3048 / 60, 0.125 * DEG / 60),
        "industrial": ((0.75 * mg, 0.75 * mg), (250 * dph, 250 * dph), 0.06 / 60, 0.15 * DEG / 60),
        "consumer": ((50 * mg, 80 * mg), (0.0, 20 * DEG), 400 * ug, 0.3 * DEG / 60),
    }
    for grade, (ba, bg, vrw, arw) in expect.items():
        sim = simulate("S2", grade=grade, seed=11, rate_hz=10, duration_s=1)
        p = sim.truth.params
        for got, (lo, hi) in ((np.abs(sim.truth.bias_acc_mps2), ba), (np.abs(sim.truth.bias_gyro_radps), bg)):
            assert np.all(got >= lo * (1 - 1e-15)) and np.all(got <= hi * (1 + 1e-15)), (grade, got)
        np.testing.assert_allclose(p["vrw_mps_rts"], vrw, rtol=1e-15)
        np.testing.assert_allclose(p["arw_rad_rts"], arw, rtol=1e-15)
    p = simulate("S2", grade="industrial", seed=1, rate_hz=10, duration_s=1).truth.params
    np.testing.assert_allclose(p["gm_sigma_gyro_radps"], 0.5 * dph, rtol=1e-15)   # in-run 0.5 deg/h
    assert set(GRADES) == {"paper", "navigation", "tactical", "industrial", "consumer"}


# ----------------------------------------------------------- other error sources


def test_misalignment_scale_factor_forms():
    mu = np.array([2e-3, -1e-3, 3e-3])
    kw = dict(heading_deg=20, rate_hz=20, duration_s=10, seed=0, bias_acc_mps2=0.0, bias_gyro_radps=0.0, **NOISE_OFF)
    base = simulate("S3", **kw)
    f, w = base.master.imu.f_b_mps2, base.master.imu.w_ib_b_radps
    c_exp = expm(-skew(mu))                    # the exact rotation, independent of scipy Rotation
    np.testing.assert_allclose(mounting_dcm(mu), c_exp, atol=1e-16)
    np.testing.assert_allclose(mounting_dcm(mu, "linear"), np.eye(3) - skew(mu), atol=0)
    sim = simulate("S3", misalignment_rad=mu, **kw)
    # rounding: a few ulp of |w| <= 0.55 rad/s (1e-16 each) and of |f| ~ 10 m/s^2
    np.testing.assert_allclose(sim.slave.w_ib_b_radps, w @ c_exp.T, rtol=0, atol=5e-16)
    np.testing.assert_allclose(sim.slave.f_b_mps2, f @ c_exp.T, rtol=0, atol=4e-15)
    assert sim.truth.params["misalignment_model"] == "C_sb = expm(-[mu x])"
    sim = simulate("S3", misalignment_rad=mu, misalignment_form="linear", **kw)
    np.testing.assert_allclose(sim.slave.f_b_mps2, f @ (np.eye(3) - skew(mu)).T, rtol=0, atol=4e-15)
    sf = np.array([1e-3, -2e-3, 5e-4])
    sim = simulate("S3", scale_factor_acc=sf, scale_factor_gyro=-sf, **kw)
    np.testing.assert_allclose(sim.slave.f_b_mps2, f * (1 + sf), rtol=0, atol=4e-15)
    np.testing.assert_allclose(sim.slave.w_ib_b_radps, w * (1 - sf), rtol=0, atol=5e-16)


def test_lever_arm_adds_rigid_body_acceleration():
    """f_slave - f_master = w' x r + w x (w x r). Reference: w' by numpy.gradient of the
    ideal gyro at 1 kHz (2nd order: error dt^2/6 |w'''| ~ 3e-7 rad/s^2 in the wing rock,
    times |r| ~ 1.2 m); tolerance 2e-6 m/s^2, against a lever signal of ~0.4 m/s^2."""
    r = np.array([1.0, 0.5, -0.2])
    kw = dict(heading_deg=0, rate_hz=1000, duration_s=4, seed=0, bias_acc_mps2=0.0, bias_gyro_radps=0.0, **NOISE_OFF)
    base = simulate("S3", **kw)
    sim = simulate("S3", lever_arm_m=r, **kw)
    w = base.master.imu.w_ib_b_radps
    w_dot = np.gradient(w, base.master.imu.t_s, axis=0, edge_order=2)
    ref = np.cross(w_dot, r) + np.cross(w, np.cross(w, r))
    got = sim.slave.f_b_mps2 - base.master.imu.f_b_mps2
    assert np.abs(got - ref)[5:-5].max() < 2e-6
    assert np.abs(ref).max() > 0.3
    np.testing.assert_array_equal(sim.slave.w_ib_b_radps, w)   # a lever arm does not change the rate


@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_time_offset_delays_the_slave(samples):
    # a slave sample stamped t_k measured the motion at t_k - dt_s: it equals the master's
    # ideal IMU of a grid shifted by dt_s (same quadrature nodes -> rounding only).
    dts = 0.013
    kw = dict(heading_deg=5, rate_hz=50, duration_s=10, seed=0, bias_acc_mps2=0.0, bias_gyro_radps=0.0,
              imu_samples=samples, **NOISE_OFF)
    sim = simulate("S4", time_offset_s=dts, **kw)
    from aligner.sim.sensors import sample_rates

    def fn(tt):
        f, w = sim.trajectory.imu(tt)
        return np.concatenate([f, w], axis=1)

    ref = sample_rates(fn, sim.slave.t_s - dts, samples, 0.02, sim.trajectory.breakpoints_s)
    np.testing.assert_allclose(sim.slave.f_b_mps2, ref[:, :3], rtol=0, atol=4e-15)
    np.testing.assert_allclose(sim.slave.w_ib_b_radps, ref[:, 3:], rtol=0, atol=1e-16)  # ulp(0.2 rad/s) = 3e-17
    lag = simulate("S4", **kw)
    assert np.abs(sim.slave.w_ib_b_radps - lag.slave.w_ib_b_radps).max() > 1e-4   # visibly shifted


def test_bias_instability_statistics():
    """Gauss-Markov (sigma, tau): steady-state std sigma and autocorrelation exp(-1) at
    lag tau; random walk K: increments over 1 s have std K. Record 4000 s at 10 Hz, tau
    = 2 s: ~1000 independent correlation times, so the std is good to ~2.2 % (held to
    10 %, 4.5 sigma) and the lag-tau autocorrelation to ~0.03 (held to 0.1); 4000 1-s
    increments give the RW std to 1.1 % (held to 5 %, 4.5 sigma)."""
    sim = simulate("S2", grade="paper", rate_hz=10, duration_s=4000, seed=9, gm_sigma_acc_mps2=1e-3,
                   gm_tau_s=2.0, rw_gyro_radps_rts=1e-6, **NOISE_OFF)
    d_a = sim.bias_acc_series_mps2 - sim.truth.bias_acc_mps2
    d_g = sim.bias_gyro_series_radps - sim.truth.bias_gyro_radps
    assert np.all(d_a[0] == 0) and np.all(d_g[0] == 0)      # both start at the turn-on bias
    x = d_a[100:]                                            # past the 0-start transient (50 tau)
    np.testing.assert_allclose(x.std(axis=0), 1e-3, rtol=0.10)
    lag = 20                                                 # tau = 2 s at 10 Hz
    rho = np.array([np.corrcoef(x[:-lag, i], x[lag:, i])[0, 1] for i in range(3)])
    np.testing.assert_allclose(rho, np.exp(-1), atol=0.1)
    inc = d_g[10::10] - d_g[:-10:10]
    np.testing.assert_allclose(inc.std(axis=0), 1e-6, rtol=0.05)
    # and it is in the slave's data
    np.testing.assert_allclose(sim.slave.f_b_mps2 - sim.master.imu.f_b_mps2, sim.bias_acc_series_mps2, atol=4e-15)


# ------------------------------------------------------------------ seeds, truth


def test_seeds_make_runs_reproducible_and_streams_independent():
    a = simulate("S1", grade="consumer", seed=42, rate_hz=10, duration_s=5)
    b = simulate("S1", grade="consumer", seed=42, rate_hz=10, duration_s=5)
    c = simulate("S1", grade="consumer", seed=43, rate_hz=10, duration_s=5)
    np.testing.assert_array_equal(a.slave.f_b_mps2, b.slave.f_b_mps2)
    assert not np.array_equal(a.slave.f_b_mps2, c.slave.f_b_mps2)
    assert not np.array_equal(a.truth.bias_acc_mps2, c.truth.bias_acc_mps2)
    # changing the noise does not change the drawn bias (separate streams)
    d = simulate("S1", grade="consumer", seed=42, rate_hz=10, duration_s=5, arw_rad_rts=1e-3)
    np.testing.assert_array_equal(a.truth.bias_gyro_radps, d.truth.bias_gyro_radps)
    np.testing.assert_array_equal(a.slave.f_b_mps2, d.slave.f_b_mps2)
    # no seed: fresh entropy, recorded so the run can be repeated
    e = simulate("S1", grade="consumer", rate_hz=10, duration_s=5)
    f = simulate("S1", grade="consumer", rate_hz=10, duration_s=5, seed=e.truth.params["seed"])
    np.testing.assert_array_equal(e.slave.w_ib_b_radps, f.slave.w_ib_b_radps)


def test_result_types_and_truth_is_json():
    sim = simulate("S3", seed=1, rate_hz=10, duration_s=3, lever_arm_m=[0.1, 0, 0])
    assert isinstance(sim, Simulation)
    assert isinstance(sim.master, MasterData) and isinstance(sim.master.nav, NavSolution)
    assert isinstance(sim.master.imu, ImuData) and isinstance(sim.slave, ImuData) and isinstance(sim.truth, Truth)
    text = json.dumps(sim.truth.params, allow_nan=False)
    back = json.loads(text)
    for key in OVERRIDES + ("scenario", "grade", "seed", "rate_hz", "duration_s", "imu_samples", "heading_deg"):
        assert key in back, key
    assert back["lever_arm_m"] == [0.1, 0.0, 0.0]


# ---------------------------------------------------------------- bad parameters


@pytest.mark.parametrize("kwargs, match", [
    (dict(duration_s=-1), "duration_s"),
    (dict(duration_s=0), "duration_s"),
    (dict(duration_s=float("nan")), "duration_s"),
    (dict(rate_hz=0.5), "rate_hz"),
    (dict(rate_hz=float("nan")), "rate_hz"),
    (dict(rate_hz="fast"), "rate_hz"),
    (dict(grade="military"), "grade"),
    (dict(scenario="S5"), "scenario"),
    (dict(scenario=42), "scenario"),
    (dict(scenario=[]), "empty"),
    (dict(scenario=[{"kind": "loop", "duration_s": 1}]), "kind"),
    (dict(scenario=[{"kind": "turn", "duration_s": -1, "dheading_deg": 5}]), "duration_s"),
    (dict(scenario=[{"kind": "turn", "duration_s": 5, "dheading": 5}]), "unknown keys"),
    (dict(scenario=[{"kind": "turn", "dheading_deg": 5}]), "duration_s is required"),
    (dict(scenario=[{"kind": "climb", "duration_s": 2, "dh_m": 5000}]), "steep"),
    (dict(scenario=[{"kind": "turn", "duration_s": 2, "dheading_deg": 180}]), "roll"),
    (dict(scenario=[{"kind": "accelerate", "duration_s": 2, "dv_mps": -80}]), "negative"),
    (dict(heading_deg=float("nan")), "heading_deg"),
    (dict(imu_samples="avg"), "imu_samples"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
    (dict(lat_deg=90.0), "lat_deg"),
    (dict(lat_deg=float("nan")), "lat_deg"),
    (dict(speed_mps=-1.0), "speed_mps"),
    (dict(h_m=float("inf")), "h_m"),
    (dict(bias_acc_mps2=[1, 2]), "bias_acc_mps2"),
    (dict(bias_gyro_radps=[0, float("nan"), 0]), "bias_gyro_radps"),
    (dict(vrw_mps_rts=-1.0), "vrw_mps_rts"),
    (dict(vrw_mps_rts=1e-3, noise_std_acc_mps2=1e-3), "not both"),
    (dict(gm_tau_s=0.0), "gm_tau_s"),
    (dict(gm_sigma_acc_mps2=-1.0), "gm_sigma_acc_mps2"),
    (dict(misalignment_form="quadratic"), "misalignment_form"),
    (dict(misalignment_rad=[1.0, 0, 0]), "misalignment_rad"),
    (dict(scale_factor_acc=2.0), "scale factor"),
    (dict(time_offset_s=float("nan")), "time_offset_s"),
    (dict(roll_freq_hz=0.0, scenario="S3"), "roll_freq_hz"),
    (dict(wobble=1.0), "unknown parameter"),
    (dict(duration_s=0.5, rate_hz=1.0), "at least 2 epochs"),
])
def test_bad_parameters_raise_clear_value_errors(kwargs, match):
    args = dict(scenario="S1", rate_hz=10, duration_s=2, seed=0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        simulate(**args)


@pytest.mark.slow
def test_master_yaw_stays_within_pi_and_round_trips_through_csv(tmp_path):
    """A heading weave about 348 deg (S4: +-30 deg) passed 2 pi, and the reader refuses
    |yaw| > 2 pi as degrees in disguise: the simulator writes yaw in (-pi, pi], the same
    attitude (the rotation matrices agree to rounding, 1e-15)."""
    from scipy.spatial.transform import Rotation

    from aligner.io.csv_files import load_master
    from aligner.io.csv_writers import write_master_csv

    sim = simulate("S4", grade="tactical", heading_deg=348.4, duration_s=20.0, seed=1)
    yaw = sim.master.nav.rpy_rad[:, 2]
    assert np.all(np.abs(yaw) <= np.pi) and yaw.max() - yaw.min() > 0.5     # the weave crosses north
    path = tmp_path / "master.csv"
    write_master_csv(path, sim.master)
    back = load_master(path)
    a = Rotation.from_euler("ZYX", back.nav.rpy_rad[:, ::-1]).as_matrix()
    b = Rotation.from_euler("ZYX", sim.master.nav.rpy_rad[:, ::-1]).as_matrix()
    assert np.max(np.abs(a - b)) < 1e-15 * 10
