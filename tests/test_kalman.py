"""The Kalman-filter transfer alignment (aligner/estimators/kalman/) on simulated records.

The paper's experiment (S1, paper grade, eight headings), consistency (NEES over seeds
with biases drawn from the filter's prior), observability through the covariance (S2
cruise, velocity-only vs velocity+attitude matching), covariance health over hours, the
modes and forms against each other, and the estimate() / JSON surface.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from aligner.generated import kalman_state as S
from scipy.stats import chi2

import aligner
from aligner.core import columns as C
from aligner.core.settings import KalmanSettings
from aligner.estimators.estimate import t10
from aligner.estimators.kalman.method import kalman_align
from aligner.estimators.kalman.noise import MEASUREMENT_NOISE_NAMES, fill_measurement_noise, grade_noise
from aligner.results.result import EstimateResult
from aligner.sim.simulator import simulate


def _series(res):
    est = np.column_stack([res.series[c] for c in C.SERIES_BIAS])
    sig = np.column_stack([res.series[c] for c in C.SERIES_SIGMA])
    return res.series[C.TIME], est, sig


# heading 0 in the fast tier, the other seven (the paper's full experiment) in the slow one
@pytest.mark.slow
@pytest.mark.parametrize("heading_deg", [0] + [pytest.param(h, marks=pytest.mark.slow)
                                              for h in (45, 90, 135, 180, 225, 270, 315)])
def test_paper_experiment_every_bias_within_ten_percent_by_one_second(heading_deg):
    """S1 (2 m/s^2 forward), paper grade, 60 s, velocity+attitude matching at 10 Hz: every
    bias axis is within 10 % of the truth from t = 1 s to the end (T10 <= 1 s). The
    margin comes from the noise: at 1 s the filter's sigma is ~1.5e-5 m/s^2 (1.5 % of the
    smallest acc bias) and ~1e-8 rad/s (1 % of the smallest gyro bias), so 10 % is more
    than 6 sigma on every axis; the sigma is checked too, to keep that margin honest."""
    sim = simulate("S1", heading_deg=heading_deg, grade="paper", duration_s=60.0, seed=100 + heading_deg)
    res = kalman_align(sim.master, sim.slave)
    t, est, sig = _series(res)
    truth = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
    settle = t10(t, est, truth)
    assert np.all(settle <= 1.0 + 1e-9), f"T10 per axis (acc xyz, gyro xyz): {settle}"
    k1 = np.searchsorted(t, 1.0 - 1e-9)
    assert np.all(sig[k1] < 0.1 * np.abs(truth) / 6), sig[k1] / np.abs(truth)
    assert all(all(v) for v in res.observable.values())


@pytest.mark.slow
def test_nees_inside_its_chi_square_band():
    """Consistency: 40 runs (S1, 20 s, random heading, paper-grade noise, biases drawn
    from the filter's own prior N(0, grade magnitude^2) so the prior is true too). The
    sum of the 40 six-dimensional NEES of the final bias estimates is chi-square with 240
    degrees of freedom if the filter is consistent; it must lie in that distribution's
    central 99 % band (the benchmark's 100 seeds use the 95 % band; with 40 seeds the
    wider band keeps the false-alarm rate at 1 %: chance, not the filter, put one 20-seed
    sample of ours at the 97th percentile, and the filter's error there equalled the
    sample mean of the noise, the best any estimator can do)."""
    g = grade_noise("paper", 100.0)
    n_runs = 40
    nees = []
    for seed in range(n_runs):
        rng = np.random.default_rng(5000 + seed)
        ba = rng.normal(0.0, g["bias_acc_mps2"])
        bg = rng.normal(0.0, g["bias_gyro_radps"])
        sim = simulate("S1", heading_deg=rng.uniform(0, 360), grade="paper", duration_s=20.0, seed=seed,
                       bias_acc_mps2=ba, bias_gyro_radps=bg)
        out = kalman_align(sim.master, sim.slave).details
        bias = slice(S.B_A.start, S.B_G.stop)          # acc then gyro, the state's order
        p = out.P_final[bias, bias]
        e = np.r_[out.bias_acc_mps2[-1] - ba, out.bias_gyro_radps[-1] - bg]
        nees.append(float(e @ np.linalg.solve(p, e)))
    total = sum(nees)
    lo, hi = chi2.ppf([0.005, 0.995], 6 * n_runs)
    assert lo <= total <= hi, f"sum of NEES {total:.1f} outside [{lo:.1f}, {hi:.1f}] (mean {total / n_runs:.2f})"


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_velocity_only_leaves_the_vertical_gyro_bias_unobservable_attitude_matching_fixes_it():
    """S2 straight level cruise, 60 s. With velocity matching alone a heading error does
    not show in the velocity (f = -g down is parallel to it); only the Earth-rate coupling
    (gyrocompassing, information growing like T^5) tells anything, and over 60 s the
    vertical gyro bias's sigma stays near its prior: measured 0.89 of it; we ask > 0.8.
    It is flagged unobservable (value NaN) and the reported unobservable direction is
    b_gyro_z. With attitude matching it is measured directly: sigma < 1e-3 of the prior
    (measured 2e-4), flagged observable, within 4 sigma (a 1e-4 two-sided chance) of the
    truth. The other axes are observable either way."""
    sim = simulate("S2", heading_deg=30.0, grade="paper", duration_s=60.0, seed=2)
    truth_g = sim.truth.bias_gyro_radps
    # the paper grade's noise and prior, as a user who knows the sensor gives them
    vel = kalman_align(sim.master, sim.slave, {"measurements": "velocity", "grade": "paper"})
    att = kalman_align(sim.master, sim.slave, {"measurements": "velocity+attitude", "grade": "paper"})
    prior_g = vel.extra["prior_sigma_bias_gyro_radps"]
    ratio_vel = vel.sigma_bias_gyro_radps / prior_g
    ratio_att = att.sigma_bias_gyro_radps / prior_g
    assert ratio_vel[2] > 0.8, ratio_vel
    assert vel.observable["bias_gyro"] == [True, True, False]
    assert np.isnan(vel.bias_gyro_radps[2]) and np.isfinite(vel.bias_gyro_radps[:2]).all()
    (direction,) = vel.extra["unobservable_directions"]
    assert abs(direction["direction"]["b_gyro_z"]) > 0.99
    assert ratio_att[2] < 1e-3, ratio_att
    assert att.observable["bias_gyro"] == [True, True, True]
    assert abs(att.bias_gyro_radps[2] - truth_g[2]) < 4 * att.sigma_bias_gyro_radps[2]
    assert vel.observable["bias_acc"] == [True, True, True]


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_over_two_hours():
    """Two hours of S2 cruise at 20 Hz, measurements at 2 Hz, navigation grade: P stays
    exactly symmetric (the update symmetrises), its smallest eigenvalue in the
    prior-scaled coordinates stays positive, and with constant biases (no bias random
    walk, no process noise on them) the bias sigmas never grow: non-increasing to within
    1e-9 relative (the rounding of the Joseph form on a state whose prior-scaled
    covariance spans ~1e-10 .. 1). The measurement noise is measured as kalman_align
    measures it, on the first 10 min of the same scenario (stationary noise: measuring
    it on the whole two hours took three quarters of the test's time, and the
    filter's covariance over two hours is what is checked here)."""
    settings = {"grade": "navigation", "measurement_rate_hz": 2.0, "feedback_interval_s": 60.0}
    head = simulate("S2", heading_deg=10.0, grade="navigation", duration_s=600.0, rate_hz=20.0, seed=4)
    measured = fill_measurement_noise(KalmanSettings.of(settings), head.master, head.slave)
    settings.update({k: getattr(measured, k) for k in MEASUREMENT_NOISE_NAMES})
    sim = simulate("S2", heading_deg=10.0, grade="navigation", duration_s=7200.0, rate_hz=20.0, seed=4)
    res = kalman_align(sim.master, sim.slave, settings)
    assert res.extra["measurement_noise_source"] == "given"     # not measured again on the two hours
    out = res.details
    p = out.P_final
    np.testing.assert_array_equal(p, p.T)
    scaled = p / np.outer(out.prior_sigma, out.prior_sigma)
    assert np.linalg.eigvalsh(scaled).min() > 0
    _, _, sig = _series(res)
    growth = np.diff(sig, axis=0) / sig[1:]
    assert growth.max() < 1e-9, growth.max()


@pytest.mark.slow
def test_feedforward_and_feedback_agree_for_small_biases():
    """Paper biases over 30 s keep eps below 3e-4 rad, where the linear model's neglected
    second-order terms are ~eps * b_g ~ 2e-9 rad/s; the two modes then give the same
    estimate to within one sigma of the final estimate on every axis."""
    sim = simulate("S1", heading_deg=60.0, grade="paper", duration_s=30.0, seed=11)
    ff = kalman_align(sim.master, sim.slave, {"mode": "feedforward"})
    fb = kalman_align(sim.master, sim.slave, {"mode": "feedback"})
    for a, b, s in ((ff.bias_acc_mps2, fb.bias_acc_mps2, fb.sigma_bias_acc_mps2),
                    (ff.bias_gyro_radps, fb.bias_gyro_radps, fb.sigma_bias_gyro_radps)):
        assert np.all(np.abs(a - b) < s), (a, b, s)
    assert len(fb.details.feedback_at_s) == 29 and len(ff.details.feedback_at_s) == 0


@pytest.mark.slow
def test_euler_attitude_form_agrees_with_the_rotation_vector_form():
    """The Euler-difference measurement (H = M^-1) carries the same information as eps:
    the estimates agree within one sigma, the sigmas within 1 %."""
    sim = simulate("S4", heading_deg=20.0, grade="paper", duration_s=20.0, seed=12)
    a = kalman_align(sim.master, sim.slave, {"attitude_form": "rotvec"})
    b = kalman_align(sim.master, sim.slave, {"attitude_form": "euler"})
    assert np.all(np.abs(a.bias_gyro_radps - b.bias_gyro_radps) < a.sigma_bias_gyro_radps)
    assert np.all(np.abs(a.bias_acc_mps2 - b.bias_acc_mps2) < a.sigma_bias_acc_mps2)
    np.testing.assert_allclose(b.sigma_bias_gyro_radps, a.sigma_bias_gyro_radps, rtol=1e-2)


@pytest.mark.slow
def test_misalignment_state_and_the_acc_bias_it_hides_under_constant_specific_force():
    """S1 with a 0.2 mrad mounting misalignment and mu estimated: docs/formulation.md section 4
    says the acc bias perpendicular to f_b (f = (2, 0, -9.8) m/s^2 here) cannot be told
    from mu. The filter reports this through its covariance: its most uncertain bias
    direction (measured: 0.94 of the prior) is b_acc perpendicular to f (in the x-z
    plane, with mu_y, which g turns into the same acceleration). In S4 (S-turn: f_b
    turns) everything is observable and the estimates of mu and the biases are within
    4 sigma of the truth."""
    mu = np.array([1e-4, -1e-4, 2e-4])
    s1 = simulate("S1", heading_deg=30.0, grade="paper", duration_s=30.0, seed=13, misalignment_rad=mu)
    r1 = kalman_align(s1.master, s1.slave, {"estimate_misalignment": True, "grade": "paper"})
    dirs = r1.extra["unobservable_directions"]
    assert dirs, "an acc-bias / mu direction must be unobservable under constant f_b"
    d = dirs[0]["direction"]
    f = np.array([2.0, 0.0, -9.80])
    v_acc = np.array([d.get(k, 0.0) for k in ("b_acc_x", "b_acc_y", "b_acc_z")])
    assert np.linalg.norm(v_acc) > 0.9 and abs(v_acc @ f) / np.linalg.norm(f) < 0.1
    s4 = simulate("S4", heading_deg=30.0, grade="paper", duration_s=60.0, seed=14, misalignment_rad=mu)
    r4 = kalman_align(s4.master, s4.slave, {"estimate_misalignment": True, "grade": "paper"})
    assert all(all(v) for v in r4.observable.values())
    assert np.all(np.abs(r4.misalignment_rad - mu) < 4 * r4.sigma_misalignment_rad)
    assert np.all(np.abs(r4.bias_acc_mps2 - s4.truth.bias_acc_mps2) < 4 * r4.sigma_bias_acc_mps2)
    assert np.all(np.abs(r4.bias_gyro_radps - s4.truth.bias_gyro_radps) < 4 * r4.sigma_bias_gyro_radps)


def test_estimate_api_json_and_series():
    """aligner.estimate(method="kalman") returns an EstimateResult whose JSON round-trips
    and whose series has every bias and sigma column, at t0 and each 10 Hz epoch."""
    sim = simulate("S1", heading_deg=0.0, grade="paper", duration_s=5.0, seed=1)
    res = aligner.estimate(sim.master, sim.slave, method="kalman", measurement_rate_hz=10.0)
    assert isinstance(res, EstimateResult) and res.method == "kalman"
    assert set(res.series) == set(C.SERIES + C.SERIES_SIGMA)
    np.testing.assert_allclose(res.series[C.TIME], np.arange(51) * 0.1, atol=1e-12)
    back = EstimateResult.from_json(res.to_json())
    np.testing.assert_array_equal(back.bias_acc_mps2, res.bias_acc_mps2)
    assert json.loads(res.to_json())["settings"]["measurements"] == "velocity+attitude"


@pytest.mark.parametrize("bad", [
    {"measurements": "velocity+heading"}, {"measurements": ""}, {"mode": "closed"},
    {"measurement_rate_hz": 0}, {"sigma_velocity_mps": -1.0}, {"grade": "military"},
    {"sigma_bias_acc_mps2": [1, 2]}, {"no_such_setting": 1},
])
def test_bad_settings_are_value_errors(bad):
    with pytest.raises(ValueError):
        KalmanSettings.from_kwargs(**bad)


def test_time_offset_is_refused_and_too_fast_measurements_are_an_error():
    sim = simulate("S1", heading_deg=0.0, grade="paper", duration_s=2.0, seed=1)
    with pytest.raises(ValueError, match="time offset"):
        aligner.estimate(sim.master, sim.slave, method="kalman", estimate_time_offset=True)
    with pytest.raises(ValueError, match="exceeds the slave rate"):
        kalman_align(sim.master, sim.slave, {"measurement_rate_hz": 200.0})


@pytest.mark.slow
@pytest.mark.parametrize("case", ["mrad_misalignment_wing_rock", pytest.param("consumer_mems", marks=pytest.mark.slow)])
def test_relinearisation_keeps_large_errors_consistent(case):
    """Where the linear model's neglected terms before the first feedback are tens of
    sigma (a 3 mrad mounting misalignment under 0.55 rad/s wing rock; consumer MEMS with
    up to 20 deg/s gyro bias), the default passes (two or more, until they settle:
    aligner.estimators.kalman.filter.LINEAR_LIMIT_RAD, AUTOMATIC_PASS_CHANGE_SIGMA) relinearise
    about the previous pass's estimate. Every estimate is then within 4 sigma
    (a 6e-5 two-sided chance per axis) of the truth; with one pass the same runs are
    5-20 sigma off (measured), which the second assertion keeps visible."""
    if case == "mrad_misalignment_wing_rock":
        mu = np.array([2e-3, -1e-3, 3e-3])
        sim = simulate("S3", heading_deg=30.0, grade="paper", duration_s=60.0, seed=2, misalignment_rad=mu)
        settings = {"estimate_misalignment": True, "grade": "paper"}
    else:
        mu = None
        sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=60.0, seed=1)
        settings = {"grade": "consumer"}
    res = kalman_align(sim.master, sim.slave, settings)
    assert res.details.passes >= 2 and res.details.passes_converged is True
    z = np.r_[(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
              (res.bias_gyro_radps - sim.truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]
    if mu is not None:
        z = np.r_[z, (res.misalignment_rad - mu) / res.sigma_misalignment_rad]
    assert np.all(np.abs(z) < 4), z
    one = kalman_align(sim.master, sim.slave, {**settings, "passes": 1})
    z1 = np.r_[(one.details.bias_acc_mps2[-1] - sim.truth.bias_acc_mps2) / one.sigma_bias_acc_mps2,
               (one.details.bias_gyro_radps[-1] - sim.truth.bias_gyro_radps) / one.sigma_bias_gyro_radps]
    assert np.abs(z1).max() > 4, z1


@pytest.mark.slow
def test_cli_estimate_method_kalman(tmp_path, capsys):
    """`aligner simulate` then `aligner estimate --method kalman --estimate-misalignment
    --estimate-lever-arm`: exit 0, the result JSON names the method and carries mu and the
    lever arm with their sigma, and the series CSV has the sigma columns."""
    from aligner.cli.main import main
    from aligner.io.csv_files import load_series

    assert main(["simulate", "--scenario", "S4", "--duration-s", "10", "--seed", "3", "--out", str(tmp_path),
                 "--quiet"]) == 0
    out, series = tmp_path / "res.json", tmp_path / "series.csv"
    rc = main(["estimate", "--master", str(tmp_path / "master.csv"), "--slave", str(tmp_path / "slave.csv"),
               "--method", "kalman", "--estimate-misalignment", "--estimate-lever-arm",
               "--set", "measurement_rate_hz=20",
               "--out", str(out), "--series", str(series)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["method"] == "kalman" and d["settings"]["measurement_rate_hz"] == 20
    assert len(d["misalignment_rad"]) == 3 and len(d["sigma_misalignment_rad"]) == 3
    assert len(d["lever_arm_m"]) == 3 and len(d["sigma_lever_arm_m"]) == 3
    cols = load_series(series)
    assert set(C.SERIES_SIGMA) <= set(cols) and len(cols[C.TIME]) == 10 * 20 + 1


@pytest.mark.slow
def test_ten_hertz_master_with_a_hundred_hertz_slave():
    """A master at 10 Hz (every tenth epoch of the simulated one, no IMU) is resampled to
    the slave's 100 Hz epochs (aligner.estimators.differential.common_epochs: spline, trimmed by 8
    master steps at each end); the 10 Hz measurements then fall on master epochs, where
    the resampled values are the master's own. S4 S-turn, 30 s: every bias within 4 sigma
    of the truth (6e-5 two-sided per axis), the series starting at the trimmed t0 = 0.8 s."""
    from aligner.core.data import MasterData, NavSolution

    sim = simulate("S4", heading_deg=20.0, grade="paper", duration_s=30.0, seed=21)
    nav = sim.master.nav
    k = slice(0, None, 10)
    m10 = MasterData(nav=NavSolution(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k],
                                     nav.lon_rad[k], nav.h_m[k]))
    res = kalman_align(m10, sim.slave)
    np.testing.assert_allclose(res.series[C.TIME][:3], [0.8, 0.9, 1.0], atol=1e-9)
    assert np.all(np.abs(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) < 4 * res.sigma_bias_acc_mps2)
    assert np.all(np.abs(res.bias_gyro_radps - sim.truth.bias_gyro_radps) < 4 * res.sigma_bias_gyro_radps)


@pytest.mark.slow
def test_lever_arm_states():
    """A 1.2 m lever arm (slave minus master point, body axes). Not estimated, it wrecks
    the estimates in an S-turn (velocity matching sees w x r ~ 0.2 m/s): > 100 sigma off.
    Estimated (18 states: 15 + r), S4 S-turn, 60 s: all three components
    observable, every bias and r within 4 sigma (6e-5 two-sided per axis) of the truth. In
    S3 (roll about x only) r_x does not move the slave point: r_x flagged unobservable,
    r_y, r_z observable. The simulator leaves out the gravitation gradient over the lever
    arm (g/R ~ 1.5e-6 m/s^2 per m), which at these sigmas shows as ~1 sigma of acc bias
    per metre (measured noise-free: 1.07 sigma on acc x at this r); within the 4-sigma bound."""
    r = np.array([1.0, -0.5, 0.3])
    s4 = simulate("S4", heading_deg=30.0, grade="paper", duration_s=60.0, seed=2, lever_arm_m=r)
    off = kalman_align(s4.master, s4.slave)
    z_off = (off.details.bias_acc_mps2[-1] - s4.truth.bias_acc_mps2) / off.sigma_bias_acc_mps2
    assert np.abs(z_off).max() > 100
    on = kalman_align(s4.master, s4.slave, {"estimate_lever_arm": True})
    assert on.observable["lever_arm"] == [True, True, True]
    assert np.all(np.abs(on.lever_arm_m - r) < 4 * on.sigma_lever_arm_m)
    assert np.all(np.abs(on.bias_acc_mps2 - s4.truth.bias_acc_mps2) < 4 * on.sigma_bias_acc_mps2)
    assert np.all(np.abs(on.bias_gyro_radps - s4.truth.bias_gyro_radps) < 4 * on.sigma_bias_gyro_radps)
    assert list(on.details.state_index) == list(range(S.N_BASE)) + list(range(S.LEVER.start, S.LEVER.stop))
    s3 = simulate("S3", heading_deg=30.0, grade="paper", duration_s=30.0, seed=2, lever_arm_m=r)
    r3 = kalman_align(s3.master, s3.slave, {"estimate_lever_arm": True})
    assert r3.observable["lever_arm"] == [False, True, True]
    assert np.isnan(r3.lever_arm_m[0])


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_full_21_state_filter():
    """All 21 states (15 + mu + lever arm), S4 S-turn, 60 s, mu of 1-2 mrad and a 1.2 m
    lever arm: everything observable, every estimate within 4 sigma (6e-5 two-sided per
    axis) of the truth; relinearising passes by default (mu is estimated)."""
    r = np.array([1.0, -0.5, 0.3])
    mu = np.array([1e-3, -2e-3, 1.5e-3])
    sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=60.0, seed=5, lever_arm_m=r, misalignment_rad=mu)
    res = kalman_align(sim.master, sim.slave, {"estimate_lever_arm": True, "estimate_misalignment": True})
    assert len(res.details.state_index) == S.N_WITH_LEVER_ARM and res.details.passes >= 2
    assert all(all(v) for v in res.observable.values())
    for est, sig, truth in ((res.bias_acc_mps2, res.sigma_bias_acc_mps2, sim.truth.bias_acc_mps2),
                            (res.bias_gyro_radps, res.sigma_bias_gyro_radps, sim.truth.bias_gyro_radps),
                            (res.misalignment_rad, res.sigma_misalignment_rad, mu),
                            (res.lever_arm_m, res.sigma_lever_arm_m, r)):
        assert np.all(np.abs(est - truth) < 4 * sig), (est, truth, sig)


def _at_rest(pitch_deg, duration_s=20.0, rate_hz=100.0):
    """A vehicle at rest with pitch `pitch_deg`, the slave reading the exact rest values
    (f = C^T (0, 0, -g), w = C^T w_ie) plus the paper's biases, no noise."""
    from aligner.core import earth
    from aligner.core.data import ImuData, MasterData, NavSolution
    from aligner.core.rotations import dcm_from_euler

    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    rpy = np.array([0.0, np.radians(pitch_deg), 0.3])
    lat, h = 0.6, 100.0
    c = dcm_from_euler(rpy)
    wie = earth.OMEGA_IE_RADPS * np.array([np.cos(lat), 0.0, -np.sin(lat)])
    f = c.T @ np.array([0.0, 0.0, -float(earth.normal_gravity_mps2(lat, h))]) + PAPER_BA
    w = c.T @ wie + PAPER_BG
    nav = NavSolution(t, np.tile(rpy, (n, 1)), np.zeros((n, 3)), np.full(n, lat), np.full(n, 0.2), np.full(n, h))
    return MasterData(nav), ImuData(t, np.tile(f, (n, 1)), np.tile(w, (n, 1)), "instant")


PAPER_BA = np.array([1e-3, 2e-3, 3e-3])
PAPER_BG = np.array([1e-6, 5e-6, 8e-6])


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Gimbal lock detected")   # scipy, for the INS's Euler output at 90 deg
@pytest.mark.parametrize("kw", [{}, {"ins": "streaming"}, {"backend": "c"}])
def test_pitch_exactly_ninety_degrees(kw):
    """At pitch exactly 90 deg the slave's Euler angles are singular: roll and yaw are each
    the angle of two numbers ~ |eps| ~ 1e-7 whose rounding (1e-16) then puts ~1e-9 rad on
    the attitude measurement, the size of its sigma. The rotation-vector measurement and
    the feedback are formed from the INS's quaternions, so pitch 90 deg is like any other:
    noiseless, 20 s, every gyro bias within 1e-6 relative of the truth (measured 8e-8 at
    0, 45, 89.99 and 90 deg: the filter's residual; before the quaternion form, 2.5e-5
    with the batch INS and 0.5 with the streaming one)."""
    for pitch in (89.99, 90.0):
        master, slave = _at_rest(pitch)
        res = kalman_align(master, slave, {"passes": 1, **kw})
        rel = np.abs(res.bias_gyro_radps - PAPER_BG) / PAPER_BG
        assert rel.max() < 1e-6, (pitch, kw, rel)
        assert np.all(np.abs(res.bias_acc_mps2 - PAPER_BA) / PAPER_BA < 1e-5)
