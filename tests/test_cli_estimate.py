"""`aligner estimate` and `aligner demo` end to end (aligner/cli/commands/estimate.py, demo.py).

Records are 10-20 s: enough for the filter (tau 0.75 s, growing after 3.75 s) to reach
its noise floor, short enough to keep the files small.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.core import columns as C
from aligner.io.csv_files import load_series
from aligner.results.report import format_result
from aligner.results.result import EstimateResult

RESULT_KEYS = {C.RESULT_BIAS_ACC, C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_ACC, C.RESULT_SIGMA_GYRO,
               C.RESULT_METHOD, C.RESULT_SETTINGS, C.RESULT_OBSERVABLE, C.RESULT_EXTRA}


@pytest.fixture(scope="module")
def simdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    rc = main(["simulate", "--scenario", "S1", "--heading-deg", "135", "--grade", "paper",
               "--duration-s", "20", "--seed", "7", "--out", str(d), "--quiet"])
    assert rc == 0
    return d


def _truth(d):
    t = json.loads((d / "truth.json").read_text())
    return np.r_[t[C.RESULT_BIAS_ACC], t[C.RESULT_BIAS_GYRO]]


@pytest.mark.slow
def test_simulate_then_estimate_end_to_end_subprocess(simdir, tmp_path):
    out, series, figs = tmp_path / "result.json", tmp_path / "series.csv", tmp_path / "figs"
    proc = subprocess.run(
        [sys.executable, "-m", "aligner.cli.main", "estimate", "--master", str(simdir / "master.csv"),
         "--slave", str(simdir / "slave.csv"), "--method", "differential", "--out", str(out),
         "--series", str(series), "--plot", str(figs), "--truth", str(simdir / "truth.json")],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "truth" in proc.stdout and "error %" in proc.stdout
    d = json.loads(out.read_text())
    assert RESULT_KEYS <= set(d)
    assert d[C.RESULT_METHOD] == "differential"
    assert d[C.RESULT_OBSERVABLE] == {"bias_acc": [True] * 3, "bias_gyro": [True] * 3}
    assert d[C.RESULT_SETTINGS]["imu_samples"] == "instant"
    assert d[C.RESULT_SETTINGS]["lowpass_tau_s"] == 0.75
    assert "sigma_note" in d[C.RESULT_EXTRA]
    est = np.r_[d[C.RESULT_BIAS_ACC], d[C.RESULT_BIAS_GYRO]]
    sig = np.r_[d[C.RESULT_SIGMA_ACC], d[C.RESULT_SIGMA_GYRO]]
    truth = _truth(simdir)
    # at 20 s tau = 4 s: noise N/sqrt(8) = 0.35 % of the smallest bias; 2 % is ~6 sigma
    assert np.all(np.abs(est - truth) / np.abs(truth) < 0.02)
    assert np.all(np.abs(est - truth) < 5 * sig)
    s = load_series(series)
    assert set(C.SERIES + C.SERIES_SIGMA) <= set(s)
    assert len(s[C.TIME]) == 2001
    # the series' last row is the result (both written with 17 digits)
    assert s[C.SERIES_BIAS[3]][-1] == d[C.RESULT_BIAS_GYRO][0]
    for name in ("imu", "misalignment", "misalignment_rate", "bias_acc", "bias_gyro"):
        png = figs / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_estimate_prints_json_with_json_and_takes_settings(simdir, capsys):
    argv = ["estimate", "--master", str(simdir / "master.csv"), "--slave", str(simdir / "slave.csv"),
            "--method", "differential",
            "--imu-samples", "instant", "--set", "solve=rootfinder", "--set", "lowpass_tau_s=1.0"]
    assert main(argv + ["--json"]) == 0
    cap = capsys.readouterr()
    d = json.loads(cap.out)   # stdout holds the JSON alone, no table anywhere
    assert d[C.RESULT_SETTINGS]["solve"] == "rootfinder"
    assert d[C.RESULT_SETTINGS]["lowpass_tau_s"] == 1.0
    assert "estimates, body axes" not in cap.err


@pytest.mark.slow
def test_estimate_prints_the_table_without_out(simdir, tmp_path, capsys):
    """Without --out or --json: the summary table on stdout, and where the JSON would go;
    with --out: the same table, the JSON in the file."""
    argv = ["estimate", "--master", str(simdir / "master.csv"), "--slave", str(simdir / "slave.csv"),
            "--method", "differential"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    out = tmp_path / "r.json"
    assert main(argv + ["--out", str(out)]) == 0
    cap_out = capsys.readouterr()
    assert cap.out == cap_out.out == format_result(EstimateResult.from_json(out.read_text())) + "\n"
    assert "--out FILE" in cap.err and "--json" in cap.err and "--out FILE" not in cap_out.err


@pytest.mark.slow
def test_method_defaults_to_imu_when_master_has_imu_columns(simdir, tmp_path, capsys):
    """Issue 5: the CLI picks the IMU-to-IMU regression when the master file carries its
    IMU, and the differential method when it does not (columns dropped here)."""
    out = tmp_path / "r.json"
    assert main(["estimate", "--master", str(simdir / "master.csv"), "--slave", str(simdir / "slave.csv"),
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())[C.RESULT_METHOD] == "imu"
    assert "method imu" in capsys.readouterr().err
    nav_only = tmp_path / "nav.csv"
    lines = (simdir / "master.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h in C.MASTER_NAV]
    nav_only.write_text("\n".join(",".join(l.split(",")[i] for i in keep) for l in lines) + "\n")
    assert main(["estimate", "--master", str(nav_only), "--slave", str(simdir / "slave.csv"),
                 "--out", str(out), "--force"]) == 0  # r.json exists: overwritten only with --force
    assert json.loads(out.read_text())[C.RESULT_METHOD] == "differential"


def _bad(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


def test_bad_value_names_file_column_line(simdir, tmp_path, capsys):
    lines = (simdir / "slave.csv").read_text().splitlines()
    fields = lines[16].split(",")
    fields[4] = "abc"                       # column wx_radps, file line 17
    lines[16] = ",".join(fields)
    bad = tmp_path / "slave_bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    rc, err = _bad(capsys, ["estimate", "--master", str(simdir / "master.csv"), "--slave", str(bad)])
    assert rc == 2
    assert "slave_bad.csv" in err and "'wx_radps'" in err and "line 17" in err


def test_missing_column_names_it(simdir, tmp_path, capsys):
    lines = (simdir / "master.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h != "vd_mps"]
    bad = tmp_path / "master_bad.csv"
    bad.write_text("\n".join(",".join(l.split(",")[i] for i in keep) for l in lines[:50]) + "\n")
    rc, err = _bad(capsys, ["estimate", "--master", str(bad), "--slave", str(simdir / "slave.csv")])
    assert rc == 2 and "master_bad.csv" in err and "'vd_mps'" in err and "line 1" in err


def test_short_record_unknown_method_bad_truth(simdir, tmp_path, capsys):
    lines = (simdir / "slave.csv").read_text().splitlines()
    short = tmp_path / "short.csv"
    short.write_text("\n".join(lines[:101]) + "\n")       # 1 s of data
    rc, err = _bad(capsys, ["estimate", "--master", str(simdir / "master.csv"), "--slave", str(short),
                            "--method", "differential", "--set", "filter=lowpass"])  # 4 tau = 3 s needed
    assert rc == 2 and "short.csv" in err and "record too short" in err and "'t_s'" in err

    rc, err = _bad(capsys, ["estimate", "--master", str(simdir / "master.csv"),
                            "--slave", str(simdir / "slave.csv"), "--method", "no-such-method"])
    assert rc == 2 and "unknown method 'no-such-method'" in err and "differential" in err

    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"bias_acc_mps2": [1, 2]}))
    rc, err = _bad(capsys, ["estimate", "--master", str(simdir / "master.csv"),
                            "--slave", str(simdir / "slave.csv"), "--truth", str(truth)])
    assert rc == 2 and "truth.json" in err and "'bias_acc_mps2'" in err

    rc, err = _bad(capsys, ["estimate", "--master", str(simdir / "master.csv"),
                            "--slave", str(simdir / "slave.csv"), "--estimate-lever-arm",
                            "--method", "differential"])
    assert rc == 2 and "lever arm" in err


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_demo_runs_and_writes_its_files(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--headings", "0,180", "--duration-s", "10"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "est 3 s" in text and "est 10 s" in text and "T10 s" in text
    table = (out / "table.txt").read_text().splitlines()
    assert len([l for l in table if l.strip().startswith(("0 ", "180 "))]) == 12   # 2 headings x 6
    for name in ("imu", "misalignment", "misalignment_rate", "bias_acc", "bias_gyro", "relative_errors"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    assert (out / "table.md").read_text().startswith("| heading deg |")


def test_bounds_match_a_hand_conversion(capsys):
    from aligner.evaluation.experiment import cramer_rao_rows

    rows = {r["grade"]: r for r in cramer_rao_rows()}
    arw = 0.002 * (np.pi / 180) / 60          # 0.002 deg/sqrt(h) in rad/sqrt(s)
    # T = (N / (0.1 * 1e-6 rad/s))^2 = 33.85 s; float rounding only
    assert rows["navigation"]["t_gyro_ref"] == pytest.approx((arw / 1e-7) ** 2, rel=1e-12)
    assert rows["navigation"]["t_gyro_ref"] == pytest.approx(33.85, abs=0.01)
    assert rows["paper"]["arw"] == pytest.approx(1e-7 / 10, rel=1e-12)   # std 1e-7 at 100 Hz
    assert main(["demo", "--bounds"]) == 0
    assert "navigation" in capsys.readouterr().out


@pytest.mark.parametrize("argv, option", [
    (["demo", "--markdown"], "--markdown"),
    (["demo", "--bounds", "--headings", "0,90"], "--headings"),
    (["qdr", "--flight", "nowhere", "--against-nav", "--master-imu", "2"], "--master-imu"),
    (["observability", "--scenario", "S1", "--slave", "s.csv"], "--slave"),
    (["observability", "--master", "m.csv", "--slave", "s.csv", "--heading", "10"], "--heading"),
])
def test_options_that_do_not_apply_are_refused(capsys, argv, option):
    """An option the command would ignore is refused (exit 2, naming it) before any work."""
    rc, err = _bad(capsys, argv)
    assert rc == 2 and f"{option} does not apply" in err


def test_a_named_command_builds_its_own_parser_with_the_same_options(capsys):
    """main builds only the parser of the command a command line names first: its help and
    its defaults are those of the parser of every command."""
    from aligner.cli.main import COMMANDS, build_parser

    def help_text(parser, name):
        with pytest.raises(SystemExit):
            parser.parse_args([name, "--help"])
        return capsys.readouterr().out

    for name in COMMANDS:
        text = help_text(build_parser(name), name)
        assert text and text == help_text(build_parser(), name)
    assert vars(build_parser("estimate").parse_args(["estimate"])) == vars(build_parser().parse_args(["estimate"]))
