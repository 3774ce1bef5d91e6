"""`aligner estimate` on logs, column maps and configuration files; `aligner --version`;
the result's provenance."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import aligner
from aligner import estimate
from aligner.cli import main
from aligner.rosbag import read_bag, write_bag
from aligner.sim import simulate

SAMPLE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ulog" / "sample.ulg"


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"aligner {aligner.__version__}"


@pytest.mark.skipif(not SAMPLE.exists(), reason="PX4 sample logs not found (../shared absent)")
def test_ulog_result_has_flags_notes_and_provenance(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(SAMPLE), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "no valid horizontal velocity" in err and "8 IMU drop-out(s) filled" in err
    d = json.loads(out.read_text())
    assert d["observable"]["bias_acc"] == [False, False, False]
    assert len(d["extra"]["ulog"]["slave"]["gaps"]) == 8
    prov = d["provenance"]
    assert prov["aligner_version"] == aligner.__version__
    assert prov["inputs"][0]["sha256"] == hashlib.sha256(SAMPLE.read_bytes()).hexdigest()
    assert prov["settings"]["options"]["log"] == str(SAMPLE)
    assert prov["settings"]["method_settings"]["lowpass_tau_s"] == d["settings"]["lowpass_tau_s"]
    assert prov["time_utc"].endswith("Z")


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("clibag")
    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=8, seed=3)
    p = d / "rec"
    write_bag(p, sim.master, sim.slave, origin=(35.7, 51.4, 1000.0), fmt="ros2-sqlite3")
    return p


def test_bag_cli_equals_api(bag, tmp_path):
    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(bag), "--slave-topic", "/slave/imu", "--master-topic", "/master/imu",
                 "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    rec = read_bag(bag, "/slave/imu", master_topic="/master/imu")
    ref = estimate(rec.master, rec.slave, method="imu")
    assert d["method"] == "imu"
    np.testing.assert_array_equal(d["bias_gyro_radps"], ref.bias_gyro_radps)  # same code, same data: exact
    assert d["extra"]["rosbag"]["master_topic"] == "/master/imu"
    # a ROS 2 bag is a directory: every file in it is listed with its sha256
    assert {Path(i["path"]).name for i in d["provenance"]["inputs"]} >= {"metadata.yaml"}


def test_config_file_takes_options_and_settings(bag, tmp_path):
    run = tmp_path / "run.toml"
    run.write_text(f'log = "{bag}"\nslave-topic = "/slave/imu"\nmaster_odom = "/master/odom"\n'
                   'origin = "35.7,51.4,1000"\nmethod = "differential"\nout = "res.json"\n'
                   '[settings]\nlowpass_tau_s = 1.5\n')
    assert main(["estimate", "--config", str(run)]) == 0
    d = json.loads((tmp_path / "res.json").read_text())  # relative to the file's folder
    assert d["settings"]["lowpass_tau_s"] == 1.5
    # the command line wins over the file
    assert main(["estimate", "--config", str(run), "--set", "lowpass_tau_s=2.0"]) == 0
    assert json.loads((tmp_path / "res.json").read_text())["settings"]["lowpass_tau_s"] == 2.0


def test_config_and_option_errors(bag, tmp_path, capsys):
    run = tmp_path / "run.toml"
    run.write_text('lgo = "x.ulg"\n')
    assert main(["estimate", "--config", str(run)]) == 2
    assert "run.toml: column 'lgo': unknown option" in capsys.readouterr().err
    assert main(["estimate", "--log", str(bag), "--slave-imu", "1"]) == 2
    assert "slave_imu apply to ULog files only" in capsys.readouterr().err
    assert main(["estimate", "--log", "x.ulg", "--master-imu", "1", "--against-nav"]) == 2
    assert "--against-nav does not apply with --master-imu" in capsys.readouterr().err
    assert main(["estimate"]) == 2
    assert "give --master and --slave" in capsys.readouterr().err
