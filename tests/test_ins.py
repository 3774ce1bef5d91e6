"""aligner.core.ins.integrate: round trips through the simulator, an independent solve_ivp
reference, long-term drift at rest, sample meanings, non-uniform steps, bad input.

Run with -s to see the measured tables.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from aligner.core import earth
from aligner.core.data import NavState
from aligner.core.ins import integrate
from aligner.sim.simulator import simulate

#: a user-defined segment list exercising every channel (speed, heading, height, roll).
MIX = [
    {"kind": "accelerate", "duration_s": 10, "dv_mps": 20},
    {"kind": "turn", "duration_s": 15, "dheading_deg": 90},
    {"kind": "climb", "duration_s": 15, "dh_m": 200},
    {"kind": "roll_sweep", "duration_s": 12, "amplitude_deg": 15, "freq_hz": 0.5},
    {"kind": "cruise", "duration_s": 8},
]

# Requirement-level limits at 100 Hz over 60 s: 1 % of what the paper's smallest biases
# do in the same time (gyro 1e-6 rad/s -> 6e-5 rad; accel 1e-3 m/s^2 -> 0.06 m/s and
# 1/2 a t^2 = 1.8 m), so integration error can never be mistaken for a bias.
LIMIT_ATT_RAD, LIMIT_VEL_MPS, LIMIT_POS_M = 6e-7, 6e-4, 1.8e-2
# Rounding floors (float64): attitude ~1e-16 per step over 6000-24000 steps; velocity
# ~ulp(170 m/s) = 3e-14 per step; position 1 ulp of latitude = 7e-10 m. An error within
# 30x its floor is rounding, and a slope fitted to it would mean nothing.
FLOOR = {"att": 3e-14, "vel": 3e-12, "pos": 1e-9}


def nav_errors(sol, ref):
    """Worst attitude (rad, angle of C_hat C^T), velocity (m/s, norm) and position (m, norm
    of north/east/down) differences of two NavSolutions at the same epochs."""
    ra = Rotation.from_euler("ZYX", ref.rpy_rad[:, ::-1])
    rb = Rotation.from_euler("ZYX", sol.rpy_rad[:, ::-1])
    att = (rb * ra.inv()).magnitude().max()
    vel = np.linalg.norm(sol.v_ned_mps - ref.v_ned_mps, axis=1).max()
    rn, re = earth.radii_m(ref.lat_rad)
    dn = (sol.lat_rad - ref.lat_rad) * (rn + ref.h_m)
    de = (sol.lon_rad - ref.lon_rad) * (re + ref.h_m) * np.cos(ref.lat_rad)
    dd = -(sol.h_m - ref.h_m)
    pos = np.sqrt(dn**2 + de**2 + dd**2).max()
    return {"att": att, "vel": vel, "pos": pos}


def round_trip(scenario, rate_hz, samples):
    sim = simulate(scenario, heading_deg=45, rate_hz=rate_hz, duration_s=60, seed=1, imu_samples=samples)
    m = sim.master
    sol = integrate(m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0), imu_samples=samples)
    return nav_errors(sol, m.nav)


@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev", "mean-next"])
def test_round_trip_reproduces_every_scenario_at_fourth_order(samples):
    """Ideal master IMU -> integrate -> the simulator's trajectory, 60 s, heading 45 deg.

    Measured (instant samples; mean-prev and mean-next are alike, except that their
    attitude is exact to rounding in S3, a one-axis motion whose increments they carry
    exactly):

        scenario  rate   att rad   vel m/s   pos m
        S1        100    9e-15     1.4e-12   7e-10   (rounding: constant rates)
        S2        100    6e-16     2.5e-14   7e-10   (rounding)
        S3        100    3.4e-10   3.7e-08   1.1e-06
        S4        100    1.8e-11   3.4e-09   7.7e-08
        MIX       100    5.3e-08   8.2e-08   1.1e-06
        fitted slopes 100 -> 200 -> 400 Hz: 3.9 .. 4.1 (fourth order)
    """
    table = []
    for name, scen in (("S1", "S1"), ("S2", "S2"), ("S3", "S3"), ("S4", "S4"), ("MIX", MIX)):
        rates = (100,) if name in ("S1", "S2") else (100, 200, 400)
        errs = [round_trip(scen, r, samples) for r in rates]
        e100 = errs[0]
        table.append(f"{samples:9s} {name:4s} 100 Hz: att {e100['att']:.2e} rad  "
                     f"vel {e100['vel']:.2e} m/s  pos {e100['pos']:.2e} m")
        assert e100["att"] < LIMIT_ATT_RAD and e100["vel"] < LIMIT_VEL_MPS and e100["pos"] < LIMIT_POS_M, table[-1]
        if name in ("S1", "S2"):
            # constant (S2) or linear (S1) rates: the cubic sample model is exact, so only
            # rounding remains.
            for q in ("att", "vel", "pos"):
                assert e100[q] < 30 * FLOOR[q], (name, q, e100[q])
            continue
        h = 1.0 / np.array(rates)
        for q in ("att", "vel", "pos"):
            e = np.array([x[q] for x in errs])
            keep = e > 30 * FLOOR[q]
            if keep.sum() < 2:
                # already at rounding at 200 Hz (mean samples' attitude in S3): nothing to fit
                assert e[-1] < 30 * FLOOR[q] or q != "att", (name, q, e)
                table.append(f"      {q}: {e[0]:.2e} -> rounding")
                continue
            slope = np.polyfit(np.log(h[keep]), np.log(e[keep]), 1)[0]
            table.append(f"      {q}: " + " -> ".join(f"{x:.2e}" for x in e) + f"  slope {slope:.2f}")
            # fourth order: slope 4; the band allows the pre-asymptotic wobble measured
            # between the 100->200 and 200->400 Hz pairs (3.9 .. 4.1).
            assert 3.6 < slope < 4.6, "\n".join(table)
    print("\n" + "\n".join(table))


def reference_solution(traj, t_end, x0: NavState):
    """The continuous mechanization (generated mechanization_rates) driven by the
    simulator's continuous ideal IMU, integrated by DOP853 at rtol 1e-12."""
    c0 = Rotation.from_euler("ZYX", x0.rpy_rad[::-1]).as_matrix()

    def rhs(t, y):
        f, w = traj.imu(np.array([t]))
        c_dot, v_dot, p_dot = earth.mechanization_rates(
            y[:9].reshape(3, 3), y[9:12], x0.lat_rad + y[12], x0.h_m + y[14], f[0], w[0])
        return np.concatenate([c_dot.ravel(), v_dot, p_dot])

    y0 = np.concatenate([c0.ravel(), x0.v_ned_mps, np.zeros(3)])
    atol = np.r_[np.full(9, 1e-14), np.full(3, 1e-12), 1e-17, 1e-17, 1e-10]
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-12, atol=atol, dense_output=True)
    assert sol.success
    return sol.sol


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [pytest.param("S3", marks=pytest.mark.slow), "S4"])
def test_agrees_with_solve_ivp_reference_at_fourth_order(scenario):
    """integrate (instant samples of the continuous IMU) against an independent reference.

    The reference never sees the simulator's navigation solution, only its IMU as a
    function of time; its own error (DOP853 at rtol 1e-12, checked against the
    simulator's trajectory) is ~1e-10 m/s, ~4e-10 m. Measured differences, 30 s:
        S3: 25 Hz 9.7e-08 rad 4.6e-06 m/s, 50 Hz 5.6e-09 rad 2.9e-07 m/s,
            100 Hz 3.4e-10 rad 1.8e-08 m/s (x16 per halving)
        S4: 25 Hz 2.9e-09 rad 2.5e-07 m/s, 50 Hz 1.8e-10 rad 1.6e-08 m/s,
            100 Hz 1.1e-11 rad 9.6e-10 m/s
    """
    t_end = 30.0
    sim = simulate(scenario, heading_deg=20, duration_s=t_end, rate_hz=100, seed=2)
    x0 = sim.master.nav.at(0)
    ref = reference_solution(sim.trajectory, t_end, x0)
    rows = []
    diffs = []
    for rate in (25, 50, 100):
        t = np.arange(int(round(t_end * rate)) + 1) / rate
        f, w = sim.trajectory.imu(t)
        sol = integrate(t, f, w, x0, imu_samples="instant")
        y = ref(t).T
        c_ref = Rotation.from_matrix(y[:, :9].reshape(-1, 3, 3))
        att = (Rotation.from_euler("ZYX", sol.rpy_rad[:, ::-1]) * c_ref.inv()).magnitude().max()
        vel = np.abs(sol.v_ned_mps - y[:, 9:12]).max()
        hgt = np.abs(sol.h_m - x0.h_m - y[:, 14]).max()
        diffs.append((att, vel, hgt))
        rows.append(f"{scenario} {rate:4d} Hz: att {att:.2e} rad  vel {vel:.2e} m/s  h {hgt:.2e} m")
    print("\n" + "\n".join(rows))
    d = np.array(diffs)
    # the reference's own error (~1e-10 m/s, 4e-10 m) sits below the 100 Hz differences,
    # so each halving of the step must divide the difference by ~16 (2^3.5 = 11 allows
    # the pre-asymptotic wobble); attitude is compared only where above 1e-12 rad.
    for j, name in enumerate(("att", "vel", "h")):
        for k in range(2):
            if d[k + 1, j] > 1e-12 * (1 if j == 0 else 1e3):
                assert d[k, j] / d[k + 1, j] > 2**3.5, "\n".join(rows)
    # and at 100 Hz the difference is within the requirement limits (set for 60 s).
    assert d[2, 0] < LIMIT_ATT_RAD and d[2, 1] < LIMIT_VEL_MPS and d[2, 2] < LIMIT_POS_M, "\n".join(rows)


@pytest.mark.slow
def test_stationary_hour_at_35_7_deg_drifts_less_than_a_metre():
    """At rest for one hour at 35.7 N, 1000 m: the ideal IMU (f = -C^T g, w = C^T w_ie)
    integrated from the true state. The vertical channel is unstable (time constant
    sqrt(R/2g) ~ 570 s), the horizontal one Schuler-oscillates, so any inconsistency in
    gravity or Earth rate would grow visibly. 20 Hz: the inputs are constant, which the
    cubic sample model represents exactly at any rate. Measured: 2e-8 m north, 1e-8 m
    east, 1.3e-7 m height, 2e-10 m/s."""
    sim = simulate("S2", speed_mps=0.0, heading_deg=30, duration_s=3600, rate_hz=20, seed=0)
    m = sim.master
    sol = integrate(m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0))
    e = nav_errors(sol, m.nav)
    print(f"\nstationary 1 h: pos {e['pos']:.2e} m, vel {e['vel']:.2e} m/s, att {e['att']:.2e} rad")
    assert e["pos"] < 1.0
    assert e["vel"] < 1e-3      # 1 m of drift in an hour cannot come with more than ~mm/s
    assert np.ptp(sol.v_ned_mps) < 1e-3


@pytest.mark.slow
def test_sample_meaning_matters_in_the_s_turn():
    """S4 with mean-next samples. Read as mean-next: exact to 1e-11 rad. Read as instant
    (half a step late) or mean-prev (a whole step late): errors as large as the paper's
    biases produce in 60 s (smallest gyro bias 1e-6 rad/s -> 6e-5 rad; smallest accel
    bias 1e-3 m/s^2 -> 0.06 m/s). Measured: instant 1.6e-3 rad, 0.082 m/s;
    mean-prev 3.3e-3 rad, 0.16 m/s; mean-next 1.2e-11 rad, 3.5e-9 m/s."""
    sim = simulate("S4", heading_deg=45, rate_hz=100, duration_s=60, seed=1, imu_samples="mean-next")
    m = sim.master
    res = {}
    for s in ("instant", "mean-prev", "mean-next"):
        sol = integrate(m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0), imu_samples=s)
        res[s] = nav_errors(sol, m.nav)
    print("\n" + "\n".join(f"read as {k:9s}: att {v['att']:.2e} rad vel {v['vel']:.2e} m/s" for k, v in res.items()))
    assert res["mean-next"]["att"] < 1e-9 and res["mean-next"]["vel"] < 1e-7
    for wrong in ("instant", "mean-prev"):
        assert res[wrong]["att"] > 6e-5 and res[wrong]["vel"] > 0.03, res
        assert res[wrong]["vel"] > 1e5 * res["mean-next"]["vel"]


def test_non_uniform_steps_keep_fourth_order():
    """Instant samples on a jittered grid (steps 5..15 ms, mean 10 ms), S3 wing rock: the
    error is that of a uniform 100 Hz grid (3.7e-8 m/s), and halving every step
    (inserting midpoints) divides it by ~16. Measured: 3.8e-8 -> 2.4e-9 m/s,
    7.2e-10 -> 5.0e-11 rad."""
    sim = simulate("S3", heading_deg=10, rate_hz=100, duration_s=30, seed=3)
    traj = sim.trajectory
    rng = np.random.default_rng(7)
    steps = rng.uniform(0.005, 0.015, 3000)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    t = t[t <= 29.9]
    errs = []
    for grid in (t, np.sort(np.concatenate([t, 0.5 * (t[1:] + t[:-1])]))):
        f, w = traj.imu(grid)
        sol = integrate(grid, f, w, sim.master.nav.at(0), imu_samples="instant")
        errs.append(nav_errors(sol, traj.nav(grid)))
    print(f"\nnon-uniform: vel {errs[0]['vel']:.2e} -> {errs[1]['vel']:.2e} m/s, "
          f"att {errs[0]['att']:.2e} -> {errs[1]['att']:.2e} rad")
    assert errs[0]["vel"] < 1e-6
    assert errs[0]["vel"] / errs[1]["vel"] > 2**3.5
    assert errs[0]["att"] / errs[1]["att"] > 2**3.5


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [1, 10, 37, 1000])
def test_other_rates_work(rate_hz):
    # S1 over 20 s at 1 .. 1000 Hz: the requirement limits hold at every rate (measured
    # worst, at 1 Hz: 7e-12 rad, 4e-10 m/s, 2.5e-9 m: the Earth terms are not quite
    # cubic over 1 s steps; at the higher rates only rounding remains).
    sim = simulate("S1", heading_deg=100, rate_hz=rate_hz, duration_s=20, seed=1, imu_samples="mean-prev")
    m = sim.master
    sol = integrate(m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0), imu_samples="mean-prev")
    e = nav_errors(sol, m.nav)
    assert len(sol) == 20 * rate_hz + 1
    assert e["att"] < LIMIT_ATT_RAD and e["vel"] < LIMIT_VEL_MPS and e["pos"] < LIMIT_POS_M, e


def test_single_epoch_and_two_epochs():
    x0 = NavState(np.array([0.1, 0.2, 0.3]), np.array([10.0, 0.0, 0.0]), 0.6, 0.9, 100.0)
    sol = integrate([5.0], np.zeros((1, 3)), np.zeros((1, 3)), x0)
    assert len(sol) == 1 and sol.t_s[0] == 5.0
    np.testing.assert_allclose(sol.rpy_rad[0], x0.rpy_rad, atol=1e-15)
    # two epochs, mean-prev: a free fall from rest in an inertially fixed attitude for
    # 0.01 s gains ~g dt down (to the Coriolis/transport terms, < 1e-6 m/s).
    x0 = NavState(np.zeros(3), np.zeros(3), 0.6, 0.9, 100.0)
    sol = integrate([0.0, 0.01], np.zeros((2, 3)), np.zeros((2, 3)), x0, imu_samples="mean-prev")
    g = float(earth.normal_gravity_mps2(0.6, 100.0))
    assert abs(sol.v_ned_mps[1, 2] - g * 0.01) < 1e-6


@pytest.mark.parametrize("bad", [
    dict(imu_samples="mean"),
    dict(t_s=np.array([0.0, 0.02, 0.01])),
    dict(t_s=np.array([0.0, 0.01, 0.01])),
    dict(f=np.full((3, 3), np.nan)),
    dict(w=np.zeros((3, 2))),
    dict(t_s=np.array([0.0, np.inf, 1.0])),
    dict(initial=NavState(np.zeros(3), np.array([np.nan, 0, 0]), 0.6, 0.9, 0.0)),
])
def test_bad_input_raises_value_error(bad):
    args = dict(t_s=np.array([0.0, 0.01, 0.02]), f=np.zeros((3, 3)), w=np.zeros((3, 3)),
                initial=NavState(np.zeros(3), np.zeros(3), 0.6, 0.9, 0.0), imu_samples="instant")
    args.update(bad)
    with pytest.raises(ValueError):
        integrate(args["t_s"], args["f"], args["w"], args["initial"], imu_samples=args["imu_samples"])


def test_without_euler_angles_the_rest_of_the_solution_is_the_same_bits():
    """euler=False (for callers that read the attitude from the quaternions) changes nothing
    but the Euler angles, which it leaves unformed (NaN)."""
    m = simulate("S1", heading_deg=30, duration_s=5.0, rate_hz=100, seed=2).master
    sol, q = integrate(m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0), return_quaternions=True)
    sol_q, q_q = integrate(m.imu.t_s, m.imu.f_b_mps2, m.imu.w_ib_b_radps, m.nav.at(0), return_quaternions=True,
                           euler=False)
    assert np.array_equal(q, q_q)
    for name in ("t_s", "v_ned_mps", "lat_rad", "lon_rad", "h_m"):
        assert np.array_equal(getattr(sol, name), getattr(sol_q, name)), name
    assert np.all(np.isfinite(sol.rpy_rad)) and np.all(np.isnan(sol_q.rpy_rad))
