"""The differential estimator (aligner/estimators/differential.py, aligner/estimators/estimate.py).

Tolerances and where they come from:
- The paper's targets (5 % at 3 s, 1 % at 60 s) are the brief's; what decides them here
  is the averaging: the default expanding-window mean has no lag and its noise at t is
  the Cramer-Rao bound N / sqrt(t): 0.58 % of the smallest paper bias at 3 s (N = 1e-8
  rad/sqrt(s) on 1e-6 rad/s, 1e-5 m/s/sqrt(s) on 1e-3 m/s^2), so 5 % is 8.7 sigma, and
  0.13 % at 60 s, so 1 % is 7.7 sigma. (The paper's low-pass filter, filter="lowpass":
  lag exp(-3 / 0.75) = 1.8 % at 3 s, noise N / sqrt(2 * 0.2 * 60) = 0.2 % at 60 s.)
- Noise-free runs: what is left is the slave INS's integration error (4th order,
  ~1e-12 m/s over 60 s, tests/test_ins.py) and, for the linear solve, its truncation,
  second order in eps and dv.
- Rootfinder vs closed form: both solve the same affine residual; the closed form is
  exact, Newton takes one step; they differ by rounding of terms that cancel to 4 digits
  (|f| ~ 10 m/s^2 against a 1e-3 m/s^2 bias), ~1e-12 relative; the brief's 1e-9 holds.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

import aligner
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.errors import EstimationError, InputError, InsRunawayError
from aligner.estimators import differential as D
from aligner.estimators.estimate import estimate, settling_time_s
from aligner.sim.simulator import simulate

HEADINGS = tuple(range(0, 360, 45))


def _truth(sim):
    return np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]


def _filtered(out):
    return np.hstack([out.acc_mps2, out.gyro_radps])


def _at(out, t):
    return int(np.searchsorted(out.t_s, t - 1e-9))


@pytest.fixture(scope="module")
def paper_runs():
    """The paper's experiment: S1, paper grade, eight headings, 60 s at 100 Hz."""
    runs = []
    for i, hd in enumerate(HEADINGS):
        sim = simulate("S1", heading_deg=hd, grade="paper", duration_s=60, seed=1 + i)
        runs.append((hd, sim, D.run(sim.master, sim.slave)))
    return runs


def test_paper_experiment_5pct_at_3s_1pct_at_60s(paper_runs):
    rows = []
    for hd, sim, out in paper_runs:
        b = _truth(sim)
        y = _filtered(out)
        rel3 = (y[_at(out, 3.0)] - b) / np.abs(b)
        rel60 = (y[-1] - b) / np.abs(b)
        rows.append((hd, rel3, rel60))
        assert np.all(np.abs(rel3) < 0.05), (hd, rel3)
        assert np.all(np.abs(rel60) < 0.01), (hd, rel60)
    print("\nheading  worst |rel err| at 3 s, at 60 s")
    for hd, r3, r60 in rows:
        print(f"{hd:7d}  {np.abs(r3).max():.4f}  {np.abs(r60).max():.5f}")


def test_paper_experiment_sigma_is_consistent(paper_runs):
    """The reported sigma matches the actual error at 60 s (docs/formulation.md section 5, NEES)."""
    z = []
    for hd, sim, out in paper_runs:
        err = _filtered(out)[-1] - _truth(sim)
        sig = np.hstack([out.sigma_acc_mps2, out.sigma_gyro_radps])[-1]
        z.append(err / sig)
    z = np.concatenate(z)
    n = len(z)                                     # 8 headings x 6 axes = 48
    # each |z| below the normal quantile that all 48 pass with probability 1 - 1e-3
    # (Bonferroni); sum z^2 ~ chi-square with 48 dof, inside its 0.1 % .. 99.9 % quantiles
    assert np.all(np.abs(z) < stats.norm.isf(1e-3 / (2 * n))), z
    lo, hi = stats.chi2.ppf([1e-3, 1 - 1e-3], n) / n
    assert lo < np.mean(z ** 2) < hi, (np.mean(z ** 2), lo, hi)


def test_paper_experiment_t10_is_a_fraction_of_a_second(paper_runs):
    """The default expanding-window mean has no lag: T10 (docs/formulation.md section 5) <= 0.2 s."""
    for hd, sim, out in paper_runs:
        t10 = settling_time_s(out.t_s, _filtered(out), _truth(sim), 0.1)
        # The mean's error after t is N W(t)/t with W a Wiener process; by time inversion
        # sup_{t >= 0.2 s} |W(t)/t| is sup_{s <= 5} |W(s)|. The tightest axis is gyro x
        # (N = 1e-8 rad/sqrt(s), 10 % band 1e-7 rad/s): leaving the band after 0.2 s needs
        # sup_{s<=5} |W| > 10, P <= 4 P(Z > 10/sqrt(5) = 4.47) = 1.6e-5 per axis, 8e-4 for 48.
        assert np.all(t10 <= 0.2), (hd, t10)


def test_papers_lowpass_filter_t10_is_its_lag():
    """filter="lowpass" (the paper's first-order filter): T10 is its lag, ln(10) tau."""
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=20, seed=2)
    out = D.run(sim.master, sim.slave, D.DifferentialSettings(filter="lowpass"))
    t10 = settling_time_s(out.t_s, _filtered(out), _truth(sim), 0.1)
    # ln(10) tau = 1.73 s at tau = 0.75 s; the noise of the early filtered estimates
    # (N/sqrt(2 tau) ~ 8e-9 rad/s against the 1e-7 rad/s 10 % band, 12 sigma) moves the
    # crossing by at most the time the lag takes to change by a sigma: 0.75 s * 8e-9 /
    # 1e-7 = 0.06 s per sigma; 4 sigma either side is [1.49, 1.97] s
    assert np.all((t10 > 1.49) & (t10 < 1.97)), t10


@pytest.mark.slow
def test_noise_free_nonlinear_solve_is_exact_linear_truncates():
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=60, seed=3,
                   noise_std_acc_mps2=0.0, noise_std_gyro_radps=0.0)
    b = _truth(sim)
    raw = {}
    for solve in ("nonlinear", "linear"):
        out = D.run(sim.master, sim.slave, D.DifferentialSettings(solve=solve))
        raw[solve] = np.hstack([out.raw_acc_mps2, out.raw_gyro_radps])
    err_nl = np.abs(raw["nonlinear"] - b) / np.abs(b)
    err_l = np.abs(raw["linear"] - b) / np.abs(b)
    # nonlinear: INS integration error only, measured ~1e-9 relative; 1e-6 leaves room
    assert err_nl.max() < 1e-6, err_nl.max(axis=0)
    # linear: truncation O(eps * f, dv * w): eps ~ b_g t = 5e-4 rad at 60 s times f ~ 10
    # m/s^2 enters squared, ~2.5e-6 m/s^2 = 0.1 % of 1e-3 (measured 0.046 %); it must be
    # visible and grow with time
    assert 1e-5 < err_l[:, :3].max() < 2e-3
    assert err_l[-100:, :3].max() > 10 * err_l[:500, :3].max()


@pytest.mark.slow
def test_rootfinder_agrees_with_closed_form_all_epochs(paper_runs):
    hd, sim, ref = paper_runs[1]  # heading 45 deg, all 6001 epochs
    out = D.run(sim.master, sim.slave, D.DifferentialSettings(solve="rootfinder"))
    a = np.hstack([ref.raw_acc_mps2, ref.raw_gyro_radps])
    b = np.hstack([out.raw_acc_mps2, out.raw_gyro_radps])
    rel = np.abs(b - a) / np.abs(a)
    assert rel.max() < 1e-9, rel.max()


def test_kinsol_rootfinder_agrees_on_a_short_record():
    sim = simulate("S4", heading_deg=10, grade="paper", duration_s=5, seed=2)
    ref = D.run(sim.master, sim.slave)
    out = D.run(sim.master, sim.slave, D.DifferentialSettings(solve="rootfinder", rootfinder_plugin="kinsol"))
    a = np.hstack([ref.raw_acc_mps2, ref.raw_gyro_radps])
    b = np.hstack([out.raw_acc_mps2, out.raw_gyro_radps])
    assert (np.abs(b - a) / np.abs(a)).max() < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S2", "S3", "S4"])
def test_other_scenarios_same_estimator(scenario):
    """No tuning per scenario: the per-epoch solve needs no excitation (its Jacobian is
    orthogonal), so S2-S4 meet the paper's targets too. Two headings for brevity; the
    README table comes from `aligner demo --scenario S2` etc."""
    print(f"\n{scenario}: heading, rel err at 3 s, at 60 s (acc x y z, gyro x y z)")
    for i, hd in enumerate((0, 135)):
        sim = simulate(scenario, heading_deg=hd, grade="paper", duration_s=60, seed=20 + i)
        out = D.run(sim.master, sim.slave)
        b = _truth(sim)
        y = _filtered(out)
        r3, r60 = (y[_at(out, 3.0)] - b) / b, (y[-1] - b) / b
        print(hd, np.round(100 * r3, 2), np.round(100 * r60, 3))
        assert np.all(np.abs(r3) < 0.05) and np.all(np.abs(r60) < 0.01)


@pytest.mark.slow
def test_consumer_grade_acc_fast_gyro_at_the_cramer_rao_bound():
    """Consumer MEMS: 50-80 mg, up to 20 deg/s. Feedback (1 s) keeps the slave INS near
    the master (open loop, such a gyro bias turns it through pi in seconds)."""
    print("\nconsumer grade, S1: per axis truth, error at 3 s %, error at 60 s / CRB "
          "(CRB = N/sqrt(60 s)), reported sigma / CRB")
    for seed in (1, 2):
        sim = simulate("S1", heading_deg=0, grade="consumer", duration_s=60, seed=seed)
        out = D.run(sim.master, sim.slave, D.DifferentialSettings(feedback_interval_s=1.0))
        b = _truth(sim)
        y = _filtered(out)
        sig = np.hstack([out.sigma_acc_mps2, out.sigma_gyro_radps])[-1]
        dens = np.r_[sim.truth.params["vrw_mps_rts"], sim.truth.params["arw_rad_rts"]]
        crb = dens / math.sqrt(60.0)
        rel3 = (y[_at(out, 3.0)] - b) / np.abs(b)
        z = (y[-1] - b) / crb
        for j, name in enumerate(("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")):
            print(f"seed {seed} {name}: truth {b[j]:+.4e}  err@3s {100 * rel3[j]:+6.2f} %  "
                  f"err@60s {z[j]:+5.2f} CRB  sigma {sig[j] / crb[j]:.2f} CRB")
        assert np.all(np.abs(rel3[:3]) < 0.10), rel3
        # the mean is at the bound: |error| < 4 CRB (P = 6e-5 per axis)
        assert np.all(np.abs(z) < 4.0), z
        # sigma is the measured density over sqrt(60 s): the Allan variance over 300
        # clusters of 0.2 s knows the density to sqrt(1/(2 * 299)) = 4 %; 20 % is 5 of those
        assert np.all(np.abs(sig / crb - 1) < 0.2), sig / crb


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["python", "c"])
def test_consumer_grade_open_loop_feeds_back_by_itself(backend):
    """A gyro bias of 0.3 rad/s turns the open-loop slave INS over in seconds. The method
    itself says what broke down; estimate() with no feedback_interval_s runs the record again
    with feedback every AUTOMATIC_FEEDBACK_S and says so, its sigma covering the error (every
    bias within 4 sigma: a Gaussian error beyond that on one of six axes has P = 4e-4); with
    the user's own feedback too long to hold it, the API refuses with the remedy."""
    sim = simulate("S1", heading_deg=0, grade="consumer", duration_s=30, seed=1,
                   bias_gyro_radps=[0.3, -0.2, 0.25])
    with pytest.raises(InsRunawayError):   # the method itself says what broke down
        D.run(sim.master, sim.slave)
    res = estimate(sim.master, sim.slave, method="differential", backend=backend)
    assert res.settings["feedback_interval_s"] == D.AUTOMATIC_FEEDBACK_S
    assert "the open-loop slave INS ran away" in res.extra["feedback_note"]
    z = np.r_[(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
              (res.bias_gyro_radps - sim.truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]
    assert np.all(np.abs(z) < 4.0), z
    with pytest.raises(EstimationError, match="--set feedback_interval_s="):   # the API adds the remedy
        estimate(sim.master, sim.slave, method="differential", backend=backend, feedback_interval_s=25.0)


def test_feedback_changes_little_on_paper_grade():
    sim = simulate("S1", heading_deg=90, grade="paper", duration_s=20, seed=5)
    ref = D.run(sim.master, sim.slave)
    fb = D.run(sim.master, sim.slave, D.DifferentialSettings(feedback_interval_s=5.0))
    # feedback is decided sample by sample (as the C runtime must): the last sample, at the
    # edge t = 20 s, starts a segment of one epoch (no rate: it keeps the estimate)
    assert fb.segment_starts == [0, 500, 1000, 1500, 2000]
    # after a re-initialisation eps and dv restart at zero
    assert np.all(fb.eps_rad[[0, 500, 1000, 1500]] == 0) and np.all(fb.dv_mps[1500] == 0)
    sig = np.hstack([ref.sigma_acc_mps2, ref.sigma_gyro_radps])[-1]
    d = _filtered(fb)[-1] - _filtered(ref)[-1]
    # same noise, same filter: the runs differ only by the one-sided differences at the
    # three restarts (3 of 2000 epochs): far below the noise sigma
    assert np.all(np.abs(d) < 0.3 * sig), d / sig


def test_master_at_half_the_rate_is_resampled():
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=20, seed=4)
    n = sim.master.nav
    half = slice(None, None, 2)
    m50 = MasterData(NavSolution(n.t_s[half], n.rpy_rad[half], n.v_ned_mps[half], n.lat_rad[half],
                                 n.lon_rad[half], n.h_m[half]))
    out = D.run(m50, sim.slave)
    # trimmed by RESAMPLE_EDGE_STEPS master steps (0.02 s) at each end
    assert out.t_s[0] == pytest.approx(8 * 0.02) and out.t_s[-1] == pytest.approx(20 - 8 * 0.02)
    b = _truth(sim)
    rel = (_filtered(out)[-1] - b) / b
    # noise-limited as at full rate (0.35 % sigma for gyro x at 20 s, tau = 4 s); the
    # spline attitude error 8 steps in from the ends is 4e-11 rad (common_epochs)
    assert np.all(np.abs(rel) < 0.015), rel


@pytest.mark.parametrize("kw", [dict(differentiator="savgol"), dict(misalignment_order=1),
                                dict(misalignment_order=2), dict(imu_samples="mean-prev")])
def test_variants_reach_the_same_accuracy(kw):
    samples = kw.pop("imu_samples", "instant")
    sim = simulate("S1", heading_deg=225, grade="paper", duration_s=30, seed=8, imu_samples=samples)
    out = D.run(sim.master, sim.slave, D.DifferentialSettings(**kw))
    b = _truth(sim)
    rel = (_filtered(out)[-1] - b) / b
    # noise sigma at 30 s (tau = 6 s): 1e-8/sqrt(12) = 0.29 % of 1e-6; 1.5 % is 5 sigma
    assert np.all(np.abs(rel) < 0.015), rel


def test_fixed_filter_noise_is_n_over_sqrt_2tau():
    """lowpass_growth=0 is the paper's fixed filter: output noise N/sqrt(2 tau) forever."""
    sim = simulate("S2", heading_deg=0, grade="paper", duration_s=60, seed=11)
    tau = 0.75
    out = D.run(sim.master, sim.slave, D.DifferentialSettings(filter="lowpass", lowpass_growth=0.0,
                                                               lowpass_tau_s=tau))
    err = (_filtered(out) - _truth(sim))[out.t_s > 10]
    predicted = np.r_[sim.truth.params["vrw_mps_rts"], sim.truth.params["arw_rad_rts"]] / math.sqrt(2 * tau)
    ratio = err.std(axis=0) / predicted
    # 50 s hold ~33 independent 2-tau stretches: the std is known to ~1/sqrt(66) = 12 %;
    # a 35 % band is ~3 of those
    assert np.all(np.abs(ratio - 1) < 0.35), ratio
    # and the reported sigma says the same
    sig = np.hstack([out.sigma_acc_mps2, out.sigma_gyro_radps])[-1]
    assert np.all(np.abs(sig / predicted - 1) < 0.2), sig / predicted


def test_jacobian_singular_value_by_blocks_is_the_full_svd():
    """The per-epoch solve's Jacobian is block diagonal (gyro rows on gyro biases, velocity
    rows on accelerometer biases), so the four-evaluation, two-block form gives the six
    evaluations' columns to the bit and the 6x6 SVD's smallest value within 16 eps: J is
    orthogonal (||J|| = 1), LAPACK's SVD is backward stable to about n eps (n = 6) and the
    closed form (aligner.diagnostics.fisher) sums about ten terms of size 1 in J^T J. Random epochs with large misalignments and errors, so every term counts."""
    from aligner.generated import bias_solve as gen

    rng = np.random.default_rng(7)
    n = 500
    nav = NavSolution(t_s=np.arange(n) * 0.01, rpy_rad=rng.uniform(-3, 3, (n, 3)) * [0.5, 0.5, 1],
                      v_ned_mps=rng.normal(0, 50, (n, 3)), lat_rad=rng.uniform(-1.4, 1.4, n),
                      lon_rad=np.zeros(n), h_m=rng.uniform(-100, 5000, n))
    f_b = rng.normal(0, 10, (n, 3))
    eps, dv, dp = rng.normal(0, 0.3, (n, 3)), rng.normal(0, 5, (n, 3)), rng.normal(0, 1e-4, (n, 3))
    dp[:, 2] *= 1e5
    eps_dot, dv_dot = rng.normal(0, 0.1, (n, 3)), rng.normal(0, 1, (n, 3))
    args = (nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.h_m, f_b, eps, dv, dp, eps_dot, dv_dot)
    zero = np.zeros((n, 3))
    r0 = gen.bias_residual_nonlinear(*args, zero, zero)
    full = np.empty((n, 6, 6))
    for i in range(6):
        unit = np.zeros((n, 6))
        unit[:, i] = 1.0
        full[:, :, i] = gen.bias_residual_nonlinear(*args, unit[:, :3], unit[:, 3:]) - r0
    assert np.all(full[:, :3, 3:] == 0.0) and np.all(full[:, 3:, :3] == 0.0)
    for i in range(3):
        unit = np.zeros((n, 3))
        unit[:, i] = 1.0
        both = gen.bias_residual_nonlinear(*args, unit, unit) - r0
        assert np.array_equal(both[:, :3], full[:, :3, i]) and np.array_equal(both[:, 3:], full[:, 3:, 3 + i])
    got = D.jacobian_min_singular_value(nav, f_b, eps, dv, dp, eps_dot, dv_dot)
    want = np.linalg.svd(full, compute_uv=False)[:, -1]
    assert np.max(np.abs(got - want)) <= 16 * np.finfo(float).eps


def test_smallest_singular_values_3x3_match_the_svd_on_any_matrix():
    """The closed form near orthogonal matrices (scaled rotations with rounding-size
    perturbations) within 16 eps of LAPACK's relative to the scale (its bound, 9 eps q in
    sigma^2, plus LAPACK's own few eps), and LAPACK's own values on every other matrix:
    general, rank-deficient, zero, non-finite."""
    from scipy.spatial.transform import Rotation

    from aligner.diagnostics.fisher import smallest_singular_values_3x3

    rng = np.random.default_rng(3)
    scale = rng.uniform(1e-3, 1e3, (3000, 1, 1))
    rot = Rotation.random(3000, random_state=4).as_matrix() * scale
    rot += rng.normal(0, 4e-16, rot.shape) * scale
    got = smallest_singular_values_3x3(rot)
    sv = np.linalg.svd(rot, compute_uv=False)
    assert np.all(np.abs(got - sv[:, -1]) <= 16 * np.finfo(float).eps * scale[:, 0, 0])
    j = rng.normal(size=(3000, 3, 3)) * scale
    j[:1000, 2] = j[:1000, 0] * 2.0 - j[:1000, 1]          # rank 2
    j[1000:1100] = 0.0
    j[1100, 1, 1] = np.nan
    got = smallest_singular_values_3x3(j)
    want = np.array([np.linalg.svd(m, compute_uv=False)[-1] if np.all(np.isfinite(m)) else np.nan for m in j])
    ok = np.isfinite(want)
    assert np.array_equal(got[ok], want[ok]) and np.isnan(got[1100])


def test_linear_recursion_matches_the_loop_across_chunks():
    rng = np.random.default_rng(0)
    n = 5000
    a = np.exp(-rng.uniform(0.1, 2.0, n))       # fast decay: a chunk every ~40 steps
    u = rng.standard_normal((n, 2))
    y0 = np.array([3.0, -1.0])
    y = D.linear_recursion(a, u, y0)
    ref = np.empty_like(u)
    prev = y0
    for k in range(n):
        prev = a[k] * prev + u[k]
        ref[k] = prev
    # float rounding of a few operations per step on O(1) values
    assert np.allclose(y, ref, rtol=1e-12, atol=1e-12)


def test_noise_density_recovers_white_noise():
    rng = np.random.default_rng(1)
    t = np.arange(6000) * 0.01
    x = 5.0 + 2.0 * rng.standard_normal((6000, 2))     # std 2 at 100 Hz: N = 0.2
    dens = D.noise_density(t, x)
    # 299 Allan differences: variance known to sqrt(2/299) = 8 %, density to 4 %; 15 %
    assert np.allclose(dens, 0.2, rtol=0.15), dens


def test_settling_time():
    t = np.arange(10.0)
    est = np.array([0, 5, 9.5, 11.5, 10.5, 8.8, 10.2, 10, 10, 10])[:, None]
    assert settling_time_s(t, est, [10.0])[0] == 6.0          # last outside 10 %: t = 5
    assert settling_time_s(t, np.full((10, 1), 10.0), [10.0])[0] == 0.0
    assert math.isinf(settling_time_s(t, est * 0.5, [10.0])[0])


def test_estimate_api_result():
    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=10, seed=2)
    res = aligner.estimate(sim.master, sim.slave, method="differential")
    assert res.method == "differential"
    assert res.observable == {"bias_acc": [True] * 3, "bias_gyro": [True] * 3}
    assert set(res.series) == set(aligner.core.columns.SERIES + aligner.core.columns.SERIES_SIGMA)
    assert len(res.series["t_s"]) == 1001
    assert np.allclose(res.bias_acc_mps2, sim.truth.bias_acc_mps2, rtol=0.02)   # 10 s: tau 2 s
    assert "sigma_note" in res.extra and "observable_note" in res.extra
    assert np.asarray(res.extra["misalignment_rad"]).shape == (101, 3)          # 10 Hz
    assert res.settings["solve"] == "nonlinear" and res.settings["imu_samples"] == "instant"
    back = aligner.results.result.EstimateResult.from_json(res.to_json())
    assert np.array_equal(back.bias_gyro_radps, res.bias_gyro_radps)


def test_jacobian_singular_value_at_every_stride_th_epoch_of_each_segment():
    """The smallest singular value is evaluated at epochs 0, 10, 20, ... of each feedback
    segment (+inf between), and is 1 there to rounding (the Jacobian is orthogonal; 1e-13
    is some hundred eps, the residual's terms of size g cancelling in the difference)."""
    sim = simulate("S3", grade="consumer", duration_s=6, seed=4)
    out = D.run(sim.master, sim.slave, D.DifferentialSettings(feedback_interval_s=1.0))
    sv = out.min_singular_value
    picked = np.zeros(len(sv), dtype=bool)
    bounds = list(out.segment_starts) + [len(sv)]
    assert len(bounds) > 3
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        picked[k0:k1:D.JACOBIAN_STRIDE] = True
    assert np.all(np.isinf(sv[~picked])) and np.all(np.abs(sv[picked] - 1.0) < 1e-13)
    res = aligner.estimate(sim.master, sim.slave, method="differential", feedback_interval_s=1.0)
    assert res.extra["min_jacobian_singular_value"] == float(np.min(sv[picked]))


@pytest.mark.slow
def test_estimate_api_errors_and_registry():
    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=10, seed=2)
    with pytest.raises(ValueError, match="known methods: .*differential"):
        aligner.estimate(sim.master, sim.slave, method="nope")
    with pytest.raises(ValueError, match="unknown differential setting"):
        aligner.estimate(sim.master, sim.slave, method="differential", lowpass_tau=1.0)
    with pytest.raises(ValueError, match="cannot estimate misalignment"):
        aligner.estimate(sim.master, sim.slave, method="differential", estimate_misalignment=True)
    with pytest.raises(ValueError, match="shorter than 3 IMU steps"):
        aligner.estimate(sim.master, sim.slave, method="differential", feedback_interval_s=0.01)
    short = ImuData(sim.slave.t_s[20:28], sim.slave.f_b_mps2[20:28], sim.slave.w_ib_b_radps[20:28])
    with pytest.raises(InputError, match="record too short"):
        aligner.estimate(sim.master, short, method="differential")       # the mean needs 10 epochs
    short = ImuData(sim.slave.t_s[:200], sim.slave.f_b_mps2[:200], sim.slave.w_ib_b_radps[:200])
    with pytest.raises(InputError, match="record too short"):
        aligner.estimate(sim.master, short, method="differential", filter="lowpass")   # 2 s < 4 tau = 3 s

    from aligner.estimators.estimate import METHODS, method_function, register_method

    seen = {}

    def fake(master, slave, **settings):
        seen.update(settings, n=len(slave))
        return method_function("differential")(master, slave)

    register_method("fake-for-test", fake)
    try:
        res = aligner.estimate(sim.master, sim.slave, method="fake-for-test", imu_samples="mean-prev", x=1)
        assert seen == {"x": 1, "n": 1001} and res.settings["imu_samples"] == "mean-prev"
    finally:
        del METHODS["fake-for-test"]


@pytest.mark.slow
def test_estimate_without_a_method_chooses_as_the_cli_does():
    """method=None: imu when the master carries its IMU, else differential
    (aligner.estimators.estimate.default_method, which `aligner estimate` also reports)."""
    from aligner.core.data import MasterData
    from aligner.estimators.estimate import default_method

    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=10, seed=2)
    bare = MasterData(nav=sim.master.nav, imu=None, source="<memory>")
    assert default_method(sim.master)[0] == "imu" and default_method(bare)[0] == "differential"
    assert aligner.estimate(bare, sim.slave).method == "differential"
    assert aligner.estimate(sim.master, sim.slave).method == "imu"
