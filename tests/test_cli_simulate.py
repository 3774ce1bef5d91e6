"""`aligner simulate`: the three files, their columns, exact round trip, bad arguments."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.cli.progress import ProgressBar
from aligner.core.columns import IMU, IMU_ACCEL, IMU_GYRO, MASTER_NAV
from aligner.sim.simulator import simulate


def read_csv(path):
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_writes_three_files_that_parse_back_exactly(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--scenario", "S1", "--heading-deg", "45", "--grade", "paper", "--duration-s", "10",
               "--rate-hz", "100", "--seed", "1", "--imu-samples", "mean-prev", "--out", str(out)])
    assert rc == 0
    assert "wrote 1001 epochs" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["master.csv", "slave.csv", "truth.json"]

    ref = simulate("S1", heading_deg=45, grade="paper", duration_s=10, rate_hz=100, seed=1, imu_samples="mean-prev")
    cols, m = read_csv(out / "master.csv")
    assert tuple(cols) == MASTER_NAV + IMU_ACCEL + IMU_GYRO
    nav, imu = ref.master.nav, ref.master.imu
    expect = np.column_stack([nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad, nav.h_m,
                              imu.f_b_mps2, imu.w_ib_b_radps])
    np.testing.assert_array_equal(m, expect)          # '%.17g' round-trips every float64
    cols, s = read_csv(out / "slave.csv")
    assert tuple(cols) == IMU
    np.testing.assert_array_equal(s, np.column_stack([ref.slave.t_s, ref.slave.f_b_mps2, ref.slave.w_ib_b_radps]))

    truth = json.loads((out / "truth.json").read_text())
    assert truth["bias_acc_mps2"] == [0.001, 0.002, 0.003]
    assert truth["bias_gyro_radps"] == [1e-6, 5e-6, 8e-6]
    assert truth["seed"] == 1 and truth["imu_samples"] == "mean-prev" and truth["grade"] == "paper"
    assert truth["scenario"] == "S1" and truth["heading_deg"] == 45.0 and truth["rate_hz"] == 100.0
    # the slave's bias is what truth.json says: slave - ideal master IMU, averaged over
    # 1001 samples, is the bias to 4 sigma of the mean (sigma = 1e-4 and 1e-7 per sample).
    resid_a = (s[:, 1:4] - m[:, 10:13]).mean(axis=0)
    resid_g = (s[:, 4:7] - m[:, 13:16]).mean(axis=0)
    assert np.all(np.abs(resid_a - truth["bias_acc_mps2"]) < 4 * 1e-4 / np.sqrt(1001))
    assert np.all(np.abs(resid_g - truth["bias_gyro_radps"]) < 4 * 1e-7 / np.sqrt(1001))


def test_files_load_with_the_io_layer(tmp_path):
    aio = pytest.importorskip("aligner.io.csv_files")
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "S3", "--duration-s", "5", "--rate-hz", "50", "--seed", "3",
                 "--grade", "tactical", "--quiet", "--out", str(out)]) == 0
    master = aio.load_master(str(out / "master.csv"))
    slave = aio.load_imu(str(out / "slave.csv"))
    ref = simulate("S3", duration_s=5, rate_hz=50, seed=3, grade="tactical")
    np.testing.assert_array_equal(master.nav.rpy_rad, ref.master.nav.rpy_rad)
    np.testing.assert_array_equal(master.imu.w_ib_b_radps, ref.master.imu.w_ib_b_radps)
    np.testing.assert_array_equal(slave.f_b_mps2, ref.slave.f_b_mps2)


def test_segment_file_and_generic_overrides(tmp_path):
    segs = [{"kind": "accelerate", "duration_s": 2, "dv_mps": 5}, {"kind": "turn", "duration_s": 3, "dheading_deg": 20}]
    seg_file = tmp_path / "segs.json"
    seg_file.write_text(json.dumps(segs))
    out = tmp_path / "run"
    rc = main(["simulate", "--scenario", str(seg_file), "--rate-hz", "20", "--seed", "2", "--lat-deg", "10",
               "--speed-mps", "80", "--set", "lever_arm_m=0.5,0,0.1", "--set", "misalignment_form=linear",
               "--set", "bias_acc_mps2=[0.01, 0, 0]", "--quiet", "--out", str(out)])
    assert rc == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["duration_s"] == 5.0 and truth["lat_deg"] == 10.0 and truth["speed_mps"] == 80.0
    assert truth["lever_arm_m"] == [0.5, 0.0, 0.1] and truth["misalignment_form"] == "linear"
    assert truth["bias_acc_mps2"] == [0.01, 0.0, 0.0]
    assert truth["scenario"][1]["kind"] == "turn"
    _, m = read_csv(out / "master.csv")
    assert m.shape == (101, 16)


@pytest.mark.parametrize("argv, message", [
    (["--duration-s", "-5"], "duration_s must be > 0"),
    (["--rate-hz", "0.5"], "rate_hz must be >= 1 Hz"),
    (["--scenario", "S7"], "unknown scenario"),
    (["--set", "wobble=3"], "unknown parameter"),
    (["--set", "lever_arm_m"], "NAME=VALUE"),
    (["--duration-s", "nan"], "duration_s"),
])
def test_bad_arguments_exit_2_with_a_clear_message(tmp_path, capsys, argv, message):
    rc = main(["simulate", "--out", str(tmp_path / "x")] + argv)
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("aligner simulate: error:") and message in err
    assert not (tmp_path / "x" / "master.csv").exists()


def test_unknown_grade_is_rejected_by_the_parser(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--grade", "military", "--out", str(tmp_path)])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_progress_bar_writes_to_its_stream():
    buf = io.StringIO()                      # not a terminal: one line per 10 %
    bar = ProgressBar("simulate", stream=buf)
    for k in range(101):
        bar(k / 100)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "simulate: 0%" and lines[-1] == "simulate: 100%" and len(lines) == 11

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    bar = ProgressBar("write", stream=tty, width=10)
    bar(0.5)
    bar(1.0)
    assert "\rwrite [#####.....]  50%" in tty.getvalue() and tty.getvalue().endswith("100%\n")


def test_axis_matrices_and_flexure_reach_the_record(tmp_path, capsys):
    out = tmp_path / "ax"
    m_acc = [[1e-3, 2e-4, 0.0], [2e-4, 0.0, 0.0], [0.0, 0.0, -5e-4]]
    rc = main(["simulate", "--scenario", "S3", "--grade", "tactical", "--duration-s", "4", "--rate-hz", "20",
               "--seed", "3", "--out", str(out), "--set", "axis_matrix_acc=" + json.dumps(m_acc),
               "--set", "draw_axis_matrices=true", "--set", "flexure_sigma_rad=1e-3",
               "--set", "flexure_freq_hz=3"])
    assert rc == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["axis_matrix_acc"] == m_acc
    assert truth["draw_axis_matrices"] is True
    ref = simulate("S3", grade="tactical", duration_s=4, rate_hz=20, seed=3, axis_matrix_acc=m_acc,
                   draw_axis_matrices=True, flexure_sigma_rad=1e-3, flexure_freq_hz=3)
    assert truth["axis_matrix_gyro"] == ref.truth.params["axis_matrix_gyro"]
    assert np.any(np.array(truth["axis_matrix_gyro"]) != 0)
    assert truth["flexure_sigma_rad"] == [1e-3] * 3 and truth["flexure_freq_hz"] == [3.0] * 3
    _, s = read_csv(out / "slave.csv")
    # streamed (the position ODE in pieces): the ODE's tolerance, ~1e-15 in the IMU
    np.testing.assert_allclose(s[:, 1:4], ref.slave.f_b_mps2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s[:, 4:7], ref.slave.w_ib_b_radps, rtol=0, atol=1e-12)
    # a six-entry comma list works too, and a non-symmetric matrix is refused by name
    rc = main(["simulate", "--scenario", "S2", "--duration-s", "2", "--rate-hz", "5", "--seed", "1", "--force",
               "--out", str(out), "--set", "axis_matrix_gyro=1e-3,0,0,2e-4,0,0"])
    assert rc == 0
    assert json.loads((out / "truth.json").read_text())["axis_matrix_gyro"][0][1] == 2e-4
    rc = main(["simulate", "--scenario", "S2", "--duration-s", "2", "--rate-hz", "5", "--force", "--out", str(out),
               "--set", "axis_matrix_gyro=[[0,1e-3,0],[0,0,0],[0,0,0]]"])
    assert rc != 0
    assert "symmetric" in capsys.readouterr().err
