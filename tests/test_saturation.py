"""aligner.records.saturation: clipped and crash spans found, left out and listed; clean records untouched."""
import numpy as np
import pytest

import aligner
from aligner.records.saturation import CRASH, SATURATION, detect, leave_out
from aligner.sim.mishaps import clip_record, crash_record


@pytest.fixture(scope="module")
def sim():
    return aligner.simulate("S1", grade="tactical", seed=1, duration_s=60)


@pytest.mark.parametrize("grade", ["paper", "tactical", "consumer"])
def test_clean_records_have_nothing_left_out(grade):
    s = aligner.simulate("S1", grade=grade, seed=2, duration_s=60)
    assert detect(s.master, s.slave) == []


@pytest.mark.slow
def test_clipping_at_16g_left_out_and_estimate_within_sigma(sim):
    m, s = clip_record(sim.master, sim.slave, [20.0, 40.0])
    spans = detect(m, s)
    assert [sp.kind for sp in spans] == [SATURATION, SATURATION]
    for sp, t0 in zip(spans, (20.0, 40.0)):
        assert sp.start_s < t0 < sp.end_s and "accelerometer z" in sp.reason and "+16 g" in sp.reason
    # used as they are, the clipped shocks spoil the z bias by far more than its sigma
    bad = aligner.estimate(m, s, method="differential")
    truth = sim.truth.bias_acc_mps2
    assert abs(bad.bias_acc_mps2[2] - truth[2]) > 0.05
    m2, s2 = leave_out(m, s, spans)
    assert len(s2.t_s) == len(s.t_s) - sum(sp.samples for sp in spans)
    res = aligner.estimate(m2, s2, method="differential")
    # 4 sigma: a 1-in-16000 chance per axis for a Gaussian estimate
    assert np.all(np.abs(res.bias_acc_mps2 - truth) < 4 * res.sigma_bias_acc_mps2)
    assert np.all(np.abs(res.bias_gyro_radps - sim.truth.bias_gyro_radps) < 4 * res.sigma_bias_gyro_radps)


def test_known_range_and_clip_counters(sim):
    m, s = clip_record(sim.master, sim.slave, [20.0])
    spans = detect(m, s, accel_range_mps2=16 * 9.80665)
    assert len(spans) == 1 and "at its range 16 g" in spans[0].reason
    # a counter that rises between 30 and 31 s marks that whole interval
    t = np.arange(0.0, 61.0)
    count = np.where(t >= 31.0, 5.0, 0.0)
    spans = detect(sim.master, sim.slave, clips={"vehicle_imu_status[0].accel_clipping": (t, count)})
    assert len(spans) == 1 and spans[0].start_s <= 30.0 and spans[0].end_s >= 31.0
    assert "vehicle_imu_status[0].accel_clipping rose by 5" in spans[0].reason


@pytest.mark.slow
def test_crash_left_out_to_the_end(sim):
    m, s = crash_record(sim.master, sim.slave, 50.0)
    spans = detect(m, s)
    assert len(spans) == 1 and spans[0].kind == CRASH
    assert spans[0].start_s < 50.0 and spans[0].end_s == pytest.approx(float(s.t_s[-1]))
    assert "impact" in spans[0].reason and "flips beyond 90 deg" in spans[0].reason
    m2, s2 = leave_out(m, s, spans)
    assert s2.t_s[-1] < 50.0 and m2.nav.t_s[-1] < 50.0
    res = aligner.estimate(m2, s2, method="differential")
    assert np.all(np.abs(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) < 4 * res.sigma_bias_acc_mps2)
    # a window that is not the record's end: no crash rules
    assert all(sp.kind != CRASH for sp in detect(m, s, final=False))


def test_sudden_end_after_an_impact(sim):
    s = sim.slave
    f = s.f_b_mps2.copy()
    f[-30, 0] = 12 * 9.80665            # 0.3 s before the end
    spans = detect(None, type(s)(s.t_s, f, s.w_ib_b_radps, s.samples))
    assert len(spans) == 1 and spans[0].kind == CRASH and "record ends" in spans[0].reason


def test_stand_out_rule_names_the_odd_imu():
    from aligner.cli.commands.all_imus import stand_out

    def e(bz, consistent=True):
        return {"bias_acc_mps2": [0.0, 0.0, bz], "sigma_bias_acc_mps2": [1e-3] * 3,
                "bias_gyro_radps": [0.0] * 3, "sigma_bias_gyro_radps": [1e-5] * 3, "consistent": consistent}

    odd = stand_out({"a": e(0.0), "b": e(1e-3), "c": e(0.05)})
    assert [o["imu"] for o in odd] == ["c"] and "acc_z" in odd[0]["reason"]
    assert stand_out({"a": e(0.0), "b": e(1e-3), "c": e(2e-3)}) == []
    assert [o["imu"] for o in stand_out({"a": e(0.0), "b": e(0.0, False), "c": e(0.0)})] == ["b"]


@pytest.mark.slow
def test_all_imus_on_a_px4_log_end_to_end(tmp_path, capsys):
    import json
    from pathlib import Path

    from aligner.cli.main import main

    log = Path("/work/shared/data/ulog/sample_logging_tagged_and_default_params.ulg")
    if not log.exists():
        pytest.skip("the shared PX4 logs are not on this machine")
    out = tmp_path / "all.json"
    assert main(["estimate", "--log", str(log), "--all-imus", "--quiet", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    d = json.loads(out.read_text())
    assert [r["label"] for r in d["imus"]] == ["sensor_combined", "vehicle_imu[1]", "vehicle_imu[2]"]
    assert d["imus"][0]["against_nav"]["source"].startswith("aligner differential")
    assert d["imus"][1]["against_nav"]["source"].startswith("EKF2") and "2 Hz only" in d["imus"][1]["against_nav"]["note"]
    assert d["imus"][1]["against_primary"]["source"].startswith("EKF2 difference")
    assert "combined sigmas" in d["rule"] and d["compared_through"].startswith("EKF2")
    assert table.count("| vehicle_imu[") == 4 and "no IMU stands out" in table
    assert all(not r["against_nav"]["left_out"] for r in d["imus"])   # a clean log: nothing left out


def test_the_python_apis_screen_is_the_command_lines(sim):
    """aligner.estimate_log screens a log as `aligner estimate --log` does (one function,
    aligner.estimators.from_log.screen): a crash is left out and listed; keep_clipped keeps it."""
    from aligner.estimators.from_log import screen

    m, s = crash_record(sim.master, sim.slave, 50.0)
    m2, s2, spans = screen(m, s)
    assert [sp.kind for sp in spans] == [CRASH] and s2.t_s[-1] < 50.0 and m2.nav.t_s[-1] < 50.0
    m3, s3, none = screen(m, s, keep_clipped=True)
    assert none == [] and s3 is s and m3 is m
    # a clip counter handed over as a log record's clips reaches the rule
    t = np.arange(0.0, 61.0)
    _, _, spans = screen(sim.master, sim.slave, {"slave": {"accel_clipping": (t, np.where(t >= 31.0, 5.0, 0.0))}})
    assert len(spans) == 1 and spans[0].start_s <= 30.0 and spans[0].end_s >= 31.0


def test_a_refused_run_prints_its_refusal_alone(sim, tmp_path, capsys):
    """The crash span found in the record is said once the estimate is made: a run refused
    after the screen (here --method imu on a master without its IMU) prints one message."""
    import dataclasses

    from aligner.cli.main import main
    from aligner.io.csv_writers import write_imu_csv, write_master_csv

    m, s = crash_record(sim.master, sim.slave, 50.0)
    write_master_csv(tmp_path / "master.csv", dataclasses.replace(m, imu=None))
    write_imu_csv(tmp_path / "slave.csv", s)
    args = ["estimate", "--master", str(tmp_path / "master.csv"), "--slave", str(tmp_path / "slave.csv"), "--quiet"]
    assert main(args + ["--method", "imu"]) == 2
    err = capsys.readouterr().err
    assert "needs the master's IMU" in err and "left out" not in err and len(err.strip().splitlines()) == 1
    assert main(args + ["--out", str(tmp_path / "r.json")]) == 0       # the same record, run: the span is said
    assert "left out 1 span(s)" in capsys.readouterr().err
