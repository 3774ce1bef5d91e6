"""The axis matrices M_a, M_g in the IMU-to-IMU regression (aligner.estimators.imu_to_imu, method
"imu"; docs/sensor-model.md): estimates within their bounds on S3 and S4, sigma equal to
the Cramer-Rao bound of aligner.estimators.imu_to_imu.fisher_information, and the flags on S1 and S2
(section 3's reasoning), in the result, the CLI table and `aligner observability`."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from aligner.core.grades import GRADES
from aligner.core.settings import ImuSettings
from aligner.diagnostics.fisher import analyse
from aligner.estimators.estimate import estimate
from aligner.estimators.imu_to_imu import estimate_segment, fisher_information, weak_matrix_entries
from aligner.estimators.segments import SYM_ORDER, matrix_to_sym, sym_to_matrix
from aligner.evaluation.observability import axis_matrix_bounds, report
from aligner.results.report import format_result
from aligner.sim.simulator import simulate

RATE_HZ = 100.0
#: consumer (uncalibrated, MPU-6000 class) sizes of docs/sensor-model.md section 4: the
#: largest the model is built for (scale factor 1.5 %, axis misalignment 10 mrad)
SF, AM = 0.015, 0.010
BOTH = dict(estimate_scale_factor=True, estimate_axis_misalignment=True)


def record(scenario, grade="consumer", seed=0, sf=SF, am=AM, duration_s=None, samples="instant", mu=0.0):
    """(sim, slave, M_a, M_g, b_a, b_g): a noise-free, error-free simulated slave (the
    master's IMU rotated by the mounting mu, rad; no lever arm) to which the full symmetric M_a, M_g (entries drawn
    N(0, sf^2) on the diagonal, N(0, am^2) off it), biases and the grade's white noise are
    applied here. samples: the sample meaning of both IMUs; (I + M) is linear, so it
    commutes with an interval mean, and the white noise of a mean over 1 / rate has the
    per-sample std density * sqrt(rate) as an instant sample's."""
    sim = simulate(scenario, grade=grade, seed=seed, duration_s=duration_s, rate_hz=RATE_HZ, imu_samples=samples,
                   misalignment_rad=mu,
                   vrw_mps_rts=0.0, arw_rad_rts=0.0, bias_acc_mps2=0.0, bias_gyro_radps=0.0)
    rng = np.random.default_rng(1000 + seed)
    m_a = sym_to_matrix(np.r_[rng.normal(0, sf, 3), rng.normal(0, am, 3)])
    m_g = sym_to_matrix(np.r_[rng.normal(0, sf, 3), rng.normal(0, am, 3)])
    b_a, b_g = rng.normal(0, 0.05, 3), rng.normal(0, 1e-3, 3)
    n_acc, n_gyro = GRADES[grade].densities(RATE_HZ)
    s = sim.slave
    n = len(s.t_s)
    # per-sample white noise std = density sqrt(rate)
    f = s.f_b_mps2 @ (np.eye(3) + m_a).T + b_a + rng.normal(size=(n, 3)) * n_acc * math.sqrt(RATE_HZ)
    w = s.w_ib_b_radps @ (np.eye(3) + m_g).T + b_g + rng.normal(size=(n, 3)) * n_gyro * math.sqrt(RATE_HZ)
    return sim, dataclasses.replace(s, f_b_mps2=f, w_ib_b_radps=w), m_a, m_g, b_a, b_g


def _z(res, m_a, m_g, b_a, b_g):
    """(z of every observable entry (value - truth) / sigma, number of them)."""
    z = []
    for est, sig, truth, key in ((res.axis_matrix_acc, res.sigma_axis_matrix_acc, m_a, "axis_matrix_acc"),
                                 (res.axis_matrix_gyro, res.sigma_axis_matrix_gyro, m_g, "axis_matrix_gyro")):
        ok = matrix_to_sym(np.asarray(res.observable[key], dtype=bool))
        z.append(((matrix_to_sym(est) - matrix_to_sym(truth)) / matrix_to_sym(sig))[ok])
    for est, sig, truth, key in ((res.bias_acc_mps2, res.sigma_bias_acc_mps2, b_a, "bias_acc"),
                                 (res.bias_gyro_radps, res.sigma_bias_gyro_radps, b_g, "bias_gyro")):
        ok = np.asarray(res.observable[key], dtype=bool)
        z.append(((est - truth) / sig)[ok])
    return np.concatenate(z)


#: the entries docs/sensor-model.md section 3 makes observable (without mu): S3 (roll
#: about x: w_x varies; f_y = g sin(phi) varies, f_z = -g cos(phi) only by g (1 - cos 20
#: deg) about its -9.5 m/s^2 mean, too little to separate M_a_zz g from b_a_z, and the
#: same for M_a_xz, whose f_z acts on axis x; f_x is constant), S4 (coordinated turns:
#: f_z = -g / cos(bank) varies, f_x, f_y do not; rates on all three axes). In S3 the
#: accelerometer biases of x and z go with M_a_xz and M_a_zz (b_a_x + M_a_xz f_z and
#: b_a_z + M_a_zz f_z with f_z nearly constant); the gyro biases stay observable.
OBSERVABLE = {
    "S3": dict(acc={"yy", "xy", "yz"}, gyro={"xx", "xy", "xz"}, bias_acc=[False, True, False]),
    "S4": dict(acc={"zz", "xz", "yz"}, gyro={"xx", "yy", "zz", "xy", "xz", "yz"}, bias_acc=[True] * 3),
}
NAMES = ("xx", "yy", "zz", "xy", "xz", "yz")


def _flagged(res, key):
    ok = matrix_to_sym(np.asarray(res.observable[key], dtype=bool))
    return {n for n, o in zip(NAMES, ok) if o}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S3", "S4"])
def test_full_matrices_within_3_sigma_and_sigma_is_the_bound(scenario):
    """Full symmetric M_a, M_g (consumer sizes, consumer noise): the observable entries
    are section 3's; every observable estimate (M and biases) within 3 sigma (one fixed
    seed: with ~12-18 z-values, P(any > 3) ~ 4 %); sigma equals the Cramer-Rao bound of
    fisher_information on the master IMU. Without mu the model is linear in (b, M) (the
    predictions are (I + M) w_m + b), so the Jacobian does not depend on theta and the
    two Fisher matrices are the same sums: equal to rounding (relative 1e-9, far above
    the ~1e-12 of summing 6000 terms in another order, far below any modelling
    difference)."""
    sim, slave, m_a, m_g, b_a, b_g = record(scenario, seed=3)
    res = estimate(sim.master, slave, method="imu", grade="consumer", **BOTH)
    assert _flagged(res, "axis_matrix_acc") == OBSERVABLE[scenario]["acc"]
    assert _flagged(res, "axis_matrix_gyro") == OBSERVABLE[scenario]["gyro"]
    assert res.observable["bias_acc"] == OBSERVABLE[scenario]["bias_acc"] and all(res.observable["bias_gyro"])
    z = _z(res, m_a, m_g, b_a, b_g)
    assert z.size >= 10 and np.all(np.abs(z) < 3.0), z
    # the bound before any estimate, on the master IMU with the grade's noise: the
    # Fisher information of the whole record with the same entries left out (those with
    # too little information of their own) and aligner.diagnostics.fisher's criterion
    n_acc, n_gyro = GRADES["consumer"].densities(RATE_HZ)
    names, (h,) = fisher_information(sim.master, n_acc, n_gyro, **BOTH)
    keep = ~weak_matrix_entries(np.diag(h), names)
    obs = analyse(h[np.ix_(keep, keep)], [n for n, k in zip(names, keep) if k])
    for key, grp in (("axis_matrix_acc", "M_a"), ("axis_matrix_gyro", "M_g")):
        sig = matrix_to_sym(getattr(res, "sigma_" + key))
        flags = matrix_to_sym(np.asarray(res.observable[key], dtype=bool))
        bound = np.array([obs.sigma[obs.names.index(f"{grp}_{n}")] if f"{grp}_{n}" in obs.names else np.nan
                          for n in NAMES])
        np.testing.assert_array_equal(flags, np.isfinite(bound))
        np.testing.assert_allclose(sig[flags], bound[flags], rtol=1e-9)
        assert np.all(np.isnan(matrix_to_sym(getattr(res, key))[~flags]))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S1", "S2"])
def test_s1_s2_flags(scenario):
    """S1 (constant forward acceleration) and S2 (cruise): f and w are constant, so M f
    and M w add to the biases (section 3): every entry of M_a and M_g is unobservable,
    and so are the accelerometer biases (each axis's bias is confounded with the entries
    acting on its constant f_x and f_z); the gyro biases stay observable (M_g w is the
    Earth and transport rate times M_g, < 1.5 % of 1e-4 rad/s, and the entries of M_g are
    flagged by the absolute test, not collinear with b_g at the prior's level)."""
    sim, slave, *_ = record(scenario, seed=5)
    res = estimate(sim.master, slave, method="imu", grade="consumer", **BOTH)
    for key in ("axis_matrix_acc", "axis_matrix_gyro"):
        assert not np.any(res.observable[key]), (key, res.observable[key])
        assert np.all(np.isnan(getattr(res, key)))
    assert not any(res.observable["bias_acc"])
    assert all(res.observable["bias_gyro"])
    d = res.to_dict()
    assert d["axis_matrix_acc"] == [[None] * 3] * 3 and d["sigma_axis_matrix_gyro"] == [[None] * 3] * 3


@pytest.mark.slow
def test_diagonal_only_and_off_diagonal_only():
    """estimate_scale_factor alone: the off-diagonal entries carry zero information and
    are flagged unobservable in the SegmentEstimate and null in the result; the diagonal
    ones as with both options where the record determines them (S4: M_g's diagonal).
    estimate_axis_misalignment alone: the reverse."""
    sim, slave, m_a, m_g, b_a, b_g = record("S4", seed=7, sf=SF, am=0.0)
    for opts, est_idx in ((dict(estimate_scale_factor=True), [0, 1, 2]),
                          (dict(estimate_axis_misalignment=True), [3, 4, 5])):
        cfg = ImuSettings.from_kwargs(grade="consumer", **opts)
        seg = estimate_segment(sim.master, slave, cfg)
        assert seg.unknowns == ("bias_acc", "bias_gyro", "axis_matrix_acc", "axis_matrix_gyro")
        other = [k for k in range(6) if k not in est_idx]
        for base in (6, 12):             # M_a's six entries, then M_g's
            rows = [base + k for k in other]
            assert np.all(seg.information[rows] == 0) and np.all(seg.information[:, rows] == 0)
            assert not seg.observable[rows].any() and np.all(np.isnan(seg.x[rows]))
        res = seg.result
        assert not np.asarray(res.observable["axis_matrix_gyro"])[tuple(zip(*[SYM_ORDER[k] for k in other]))].any()
        if est_idx == [0, 1, 2]:
            assert np.all(np.diag(np.asarray(res.observable["axis_matrix_gyro"])))
            z = (np.diag(res.axis_matrix_gyro) - np.diag(m_g)) / np.diag(res.sigma_axis_matrix_gyro)
            assert np.all(np.abs(z) < 3.0), z
        else:        # the truth has no off-diagonal entry: the estimates are noise
            ok = matrix_to_sym(np.asarray(res.observable["axis_matrix_gyro"]))
            zz = (matrix_to_sym(res.axis_matrix_gyro) / matrix_to_sym(res.sigma_axis_matrix_gyro))[ok]
            assert ok[3:].all() and np.all(np.abs(zz) < 3.0), zz


@pytest.mark.slow
def test_options_off_carry_no_matrix():
    sim, slave, *_ = record("S3", seed=2, sf=0.0, am=0.0)
    res = estimate(sim.master, slave, method="imu", grade="consumer")
    assert res.axis_matrix_acc is None and "axis_matrix_acc" not in res.observable
    assert "estimate_scale_factor" not in res.settings
    assert "M_a" not in format_result(res)


@pytest.mark.slow
def test_cli_table_rows():
    """The CLI table: ppm rows for the diagonals, urad rows for the off-diagonals,
    'unobservable' where the entry is null, the sigma beside it."""
    sim, slave, m_a, m_g, *_ = record("S3", seed=3)
    res = estimate(sim.master, slave, method="imu", grade="consumer", **BOTH)
    text = format_result(res, truth={"axis_matrix_gyro": m_g.tolist()})
    lines = text.splitlines()
    row = next(k for k, line in enumerate(lines) if line.strip().startswith("M_g diagonal"))
    assert "ppm" in lines[row] and lines[row + 1].split()[0] == "sigma" and lines[row + 2].split()[0] == "truth"
    # S3: M_g_xx observable, yy and zz not
    cells = lines[row].split()
    assert cells[3] != "unobservable" and cells[4] == cells[5] == "unobservable"
    assert float(cells[3]) == pytest.approx(res.axis_matrix_gyro[0, 0] * 1e6, rel=1e-6)
    sig = lines[row + 1].split()
    assert float(sig[1]) == pytest.approx(res.sigma_axis_matrix_gyro[0, 0] * 1e6, rel=1e-6) and sig[2] == "-"
    assert any(line.strip().startswith("M_a off-diag") and "urad" in line for line in lines)


@pytest.mark.slow
def test_observability_report_matches_the_estimate():
    """`aligner observability` with the axis matrices: the bounds and flags of M on S3
    are those of the estimate on a record of the same maneuver and length (the Fisher
    information depends on the master's motion and the noise only)."""
    # the consumer noise given (grade "consumer" itself would simulate the windowed
    # table's slave with its up to 20 deg/s gyro biases)
    n_acc, n_gyro = GRADES["consumer"].densities(RATE_HZ)
    rep = report(scenario="S3", grade="paper", times_s=(10.0, 60.0), vrw_mps_rts=float(n_acc[0]),
                 arw_rad_rts=float(n_gyro[0]), **BOTH)
    am = rep["axis_matrices"]
    assert am["method"] == "imu" and len(am["names"]) == 12
    sim, slave, *_ = record("S3", seed=3)
    res = estimate(sim.master, slave, method="imu", grade="consumer", **BOTH)
    sig = np.r_[matrix_to_sym(res.sigma_axis_matrix_acc), matrix_to_sym(res.sigma_axis_matrix_gyro)]
    ok = np.r_[matrix_to_sym(np.asarray(res.observable["axis_matrix_acc"])),
               matrix_to_sym(np.asarray(res.observable["axis_matrix_gyro"]))]
    assert am["observable"][-1] == ok.tolist()
    bounds = np.array([np.nan if b is None else b for b in am["bounds"][-1]])
    np.testing.assert_allclose(bounds[ok], sig[ok], rtol=1e-9)      # the same sums (see above)
    # the bound falls as 1 / sqrt(T) for white noise: 10 s -> 60 s by sqrt(6), to the
    # edge effects of one roll period (4 s) in 10 s
    b10 = np.array([np.nan if b is None else b for b in am["bounds"][0]])
    both = ok & np.isfinite(b10)
    assert both.any()
    np.testing.assert_allclose(b10[both] / bounds[both], math.sqrt(6.0), rtol=0.15)
    json.dumps(rep)


@pytest.mark.slow
def test_observability_cli(capsys):
    from aligner.cli.main import main

    assert main(["observability", "--scenario", "S4", "--grade", "industrial", "--times", "60",
                 "--estimate-scale-factor"]) == 0
    out = capsys.readouterr().out
    assert "axis matrices M_a, M_g" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.strip().startswith("M_")}
    assert set(rows) == {f"M_{t}_{n}" for t in "ag" for n in ("xx", "yy", "zz")}
    assert rows["M_g_zz"][-1] == "yes" and rows["M_a_xx"][-1] == "NO" and rows["M_a_xx"][2] == "-"


def test_fisher_information_bad_input():
    sim = simulate("S3", grade="paper", seed=0, duration_s=5.0)
    with pytest.raises(ValueError, match="noise densities must be positive"):
        fisher_information(sim.master, 0.0, 1e-4, estimate_scale_factor=True)
    with pytest.raises(ValueError, match="needs estimate_scale_factor or estimate_axis_misalignment"):
        axis_matrix_bounds(sim.master, 1e-3, 1e-4, (5.0,), estimate_scale_factor=False,
                           estimate_axis_misalignment=False)
    with pytest.raises(ValueError, match="master's IMU"):
        fisher_information(dataclasses.replace(sim.master, imu=None), 1e-3, 1e-4)


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_interval_means_and_segments():
    """Interval-mean samples (mean-prev) and a record cut into two segments (segment_s =
    30 s of 60): the segments' information adds (aligner.estimators.segments.combine) with the
    entries of M in their SYM_ORDER places; every observable estimate within 3 sigma,
    the observable entries S4's, and the combined sigma close to the one-segment
    sigma of the whole record (information adds; 30 s pieces of a 20 s heading period
    hold slightly different information than the whole: within 15 %)."""
    sim, slave, m_a, m_g, b_a, b_g = record("S4", seed=11, samples="mean-prev")
    whole = estimate(sim.master, slave, method="imu", grade="consumer", **BOTH)
    cut = estimate(sim.master, slave, method="imu", grade="consumer", segment_s=30.0, **BOTH)
    assert len(cut.segments) == 2
    for res in (whole, cut):
        assert _flagged(res, "axis_matrix_acc") == OBSERVABLE["S4"]["acc"]
        assert _flagged(res, "axis_matrix_gyro") == OBSERVABLE["S4"]["gyro"]
        z = _z(res, m_a, m_g, b_a, b_g)
        assert np.all(np.abs(z) < 3.0), z
    for key in ("sigma_axis_matrix_acc", "sigma_axis_matrix_gyro"):
        a, b = matrix_to_sym(getattr(whole, key)), matrix_to_sym(getattr(cut, key))
        ok = np.isfinite(a)
        np.testing.assert_allclose(b[ok], a[ok], rtol=0.15)


MU_RAD = [2e-3, -1e-3, 3e-3]


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_with_mounting_misalignment():
    """mu estimated too (section 3): in S3 (rotation about x only) M_g_xy and M_g_xz trade
    with mu_z and mu_y and are flagged, named in the combinations (at a nonzero mounting
    the slave's axis x sees M_g_xy (-mu_z w_x) + M_g_xz (mu_y w_x) too, so the undetermined
    M_g_xy, M_g_xz reach M_g_xx at the 1e-3 level and the criterion may flag it as well:
    not asserted either way); in S4 (rates on all
    three axes) all six entries of M_g stay observable, and every observable estimate,
    mu included, is within 3 sigma of the truth (the model is nonlinear in mu only
    through expm(-[mu x]) and the product (I + M) C_sb, both second order at 1e-2)."""
    sim, slave, *_ = record("S3", seed=13, mu=MU_RAD)
    res = estimate(sim.master, slave, method="imu", grade="consumer", estimate_misalignment=True, **BOTH)
    assert not _flagged(res, "axis_matrix_gyro") & {"xy", "xz", "yy", "zz", "yz"}
    combos = " ; ".join(res.extra["unobservable_combinations"])
    assert "mu_z with M_g_xy" in combos and "mu_y with M_g_xz" in combos
    sim, slave, m_a, m_g, b_a, b_g = record("S4", seed=13, mu=MU_RAD)
    res = estimate(sim.master, slave, method="imu", grade="consumer", estimate_misalignment=True, **BOTH)
    assert _flagged(res, "axis_matrix_gyro") == set(NAMES)
    assert all(res.observable["misalignment"])
    z = np.r_[_z(res, m_a, m_g, b_a, b_g), (res.misalignment_rad - MU_RAD) / res.sigma_misalignment_rad]
    assert z.size >= 18 and np.all(np.abs(z) < 3.0), z
