"""Honest by default: the noise is estimated from the record at the converged fit, the
sigma is then the Cramer-Rao bound of the method's own model, and every result says
whether its residuals agree with the noise it assumed."""
from __future__ import annotations

import numpy as np
import pytest

import aligner
from aligner.sim.simulator import simulate

MU_RAD = [1e-3, -2e-3, 3e-3]
LEVER_M = [1.0, 0.5, 0.2]


def _truth(sim):
    return np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]


def _est(r):
    return np.r_[r.bias_acc_mps2, r.bias_gyro_radps], np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps]


def _given_noise(sim):
    p = sim.truth.params
    return dict(vrw_mps_rts=p["vrw_mps_rts"], arw_rad_rts=p["arw_rad_rts"])


@pytest.mark.slow
def test_windowed_with_misalignment_and_lever_arm_estimates_the_noise_at_the_fit():
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=60, seed=3, misalignment_rad=MU_RAD,
                   lever_arm_m=LEVER_M)
    kw = dict(method="windowed", estimate_misalignment=True, estimate_lever_arm=True)
    r = aligner.estimate(sim.master, sim.slave, **kw)
    # the noise at theta = 0 read the unmodelled mu x f as noise: 850 to 1600 times the
    # truth; at the converged fit it is the sensor's. 300 blocks of 20 steps: the MAD's
    # sd is ~1.17/sqrt(2 * 300) = 5 % of a density; 25 % is 5 of those
    dens = np.r_[r.settings["vrw_mps_rts"], r.settings["arw_rad_rts"]]
    true = np.r_[np.broadcast_to(sim.truth.params["vrw_mps_rts"], 3), np.broadcast_to(sim.truth.params["arw_rad_rts"], 3)]
    assert np.all(np.abs(dens / true - 1) < 0.25), dens / true
    est, sig = _est(r)
    ref = aligner.estimate(sim.master, sim.slave, **kw, **_given_noise(sim))   # sigma = the bound
    _, crb = _est(ref)
    # sigma scales with the density: within the 25 % above, and 1.2 at most
    assert np.all(np.abs(sig / crb - 1) < 0.2), sig / crb
    assert np.all(np.abs(est - _truth(sim)) < 4 * sig)
    assert r.consistency["consistent"], r.consistency["note"]


@pytest.mark.slow
def test_imu_with_small_noise_and_misalignment_sigma_at_the_bound():
    sim = simulate("S3", heading_deg=30, grade="paper", duration_s=60, seed=3, misalignment_rad=MU_RAD,
                   noise_std_gyro_radps=1e-6, noise_std_acc_mps2=1e-4)
    kw = dict(method="imu", estimate_misalignment=True)
    r = aligner.estimate(sim.master, sim.slave, **kw)
    ref = aligner.estimate(sim.master, sim.slave, **kw, **_given_noise(sim))
    val = np.r_[_est(r)[0], r.misalignment_rad]
    sig = np.r_[_est(r)[1], r.sigma_misalignment_rad]
    crb = np.r_[_est(ref)[1], ref.sigma_misalignment_rad]
    # 6000 samples per axis: the MAD knows each density to 1.17/sqrt(2 * 6000) = 1.1 %;
    # 1.2 is the floor and 18 of those
    assert np.all(np.abs(sig / crb - 1) < 0.2), sig / crb
    assert np.all(np.abs(val - np.r_[_truth(sim), MU_RAD]) < 4 * sig)
    assert r.consistency["consistent"], r.consistency["note"]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["windowed", "imu"])
def test_a_wrong_noise_setting_is_flagged(method):
    sim = simulate("S1", heading_deg=30, grade="consumer", duration_s=20, seed=3)
    r = aligner.estimate(sim.master, sim.slave, method=method, grade="paper")
    c = r.consistency
    assert not c["consistent"] and c["statistic"] > c["band"][1]
    assert "grade" in c["note"] and "arw_rad_rts" in c["note"]
    d = r.to_dict()
    assert d["consistency"]["consistent"] is False
    # with the noise estimated from the record the same data is consistent
    assert aligner.estimate(sim.master, sim.slave, method=method).consistency["consistent"]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["differential", "windowed", "imu"])
def test_an_unmodelled_misalignment_is_flagged(method):
    """Noise estimated, but the model lacks the S-turn's mounting misalignment: the
    residuals are not white over the record, and the result says so."""
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=60, seed=3, misalignment_rad=MU_RAD)
    c = aligner.estimate(sim.master, sim.slave, method=method).consistency
    assert not c["consistent"] and c["statistic"] > c["band"][1], c
    assert "misalignment" in c["note"]


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_cli_warns_on_an_inconsistent_result_and_prints_unobservable_axes(tmp_path, capsys):
    import json

    from aligner.cli.main import main

    d = tmp_path / "c"
    assert main(["simulate", "--scenario", "S1", "--grade", "consumer", "--duration-s", "20", "--seed", "3",
                 "--out", str(d), "--quiet"]) == 0
    rc = main(["estimate", "--master", str(d / "master.csv"), "--slave", str(d / "slave.csv"), "--method", "windowed",
               "--set", "grade=paper", "--out", str(tmp_path / "r.json")])
    out, err = capsys.readouterr()
    assert rc == 0                       # the estimate is written, flagged
    assert json.loads((tmp_path / "r.json").read_text())["consistency"]["consistent"] is False
    assert "warning" in err and "inconsistent" in err and "vrw_mps_rts" in err
    assert "NOT consistent" in out

    # S1 with a mounting misalignment: the fit cannot separate mu from b_a; the table says
    # "unobservable" and names the combinations, never a NaN
    from aligner.io.csv_writers import write_imu_csv, write_master_csv

    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=20, seed=1, misalignment_rad=MU_RAD)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    rc = main(["estimate", "--master", str(tmp_path / "m.csv"), "--slave", str(tmp_path / "s.csv"),
               "--method", "windowed", "--estimate-misalignment", "--out", str(tmp_path / "w.json")])
    out, _ = capsys.readouterr()
    assert rc == 0
    assert "nan" not in out.lower() and "unobservable" in out and "misalignment" in out
    assert "not separated by this maneuver" in out and "mu_" in out


@pytest.mark.slow
def test_kalman_on_mems_data_with_default_settings_covers_its_error():
    """The case that used to break: S1, a MEMS slave (VRW 0.1 m/s/sqrt(h), ARW 0.3
    deg/sqrt(h), biases 50-80 mg and 5e-5 to 8e-5 rad/s), no setting given. The filter
    used to assume the paper grade (errors 250 to 16,700 times its sigma); now its noise
    and prior come from the record and every error is within 4 sigma (6e-5 two-sided per
    axis for a normal), the noise within 10 % of the truth (the Allan variance over 300
    clusters knows a density to 4 %)."""
    vrw, arw = 0.1 / 60.0, np.radians(0.3) / 60.0          # m/s/sqrt(s), rad/sqrt(s)
    sim = simulate("S1", heading_deg=30, grade="consumer", duration_s=60, seed=4,
                   bias_acc_mps2=[0.5, -0.65, 0.78], bias_gyro_radps=[5e-5, -6.5e-5, 8e-5],
                   noise_std_acc_mps2=vrw * 10.0, noise_std_gyro_radps=arw * 10.0)   # 100 Hz: std = N sqrt(100)
    r = aligner.estimate(sim.master, sim.slave, method="kalman")
    est, sig = _est(r)
    z = (est - _truth(sim)) / sig
    assert np.all(np.isfinite(z)) and np.all(np.abs(z) < 4), z
    assert "estimated from the record" in r.extra["noise_source"]
    np.testing.assert_allclose(r.settings["vrw_mps_rts"], vrw, rtol=0.1)
    np.testing.assert_allclose(r.settings["arw_rad_rts"], arw, rtol=0.1)
    # the noise measured from the record: the innovations' whiteness against their own
    # level (aligner.estimators.kalman.method.nis_consistency), not the NIS against it
    assert r.consistency["kind"] == "innovation_block_chi2_per_dof"
