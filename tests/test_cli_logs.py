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
from aligner.cli.main import main
from aligner.io.rosbag import read_bag, write_bag
from aligner.sim.simulator import simulate

SAMPLE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ulog" / "sample.ulg"


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"aligner {aligner.__version__}"


@pytest.mark.slow
@pytest.mark.skipif(not SAMPLE.exists(), reason="PX4 sample logs not found (../shared absent)")
def test_ulog_result_has_flags_notes_and_provenance(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(SAMPLE), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    err = cap.err
    assert "no valid horizontal velocity" in err
    d = json.loads(out.read_text())
    assert d["observable"]["bias_acc"] == [False, False, False]
    # one account of the drop-outs, per stream: the JSON's counts, the table's and stderr's agree
    c = d["gap_counts"]
    assert c["slave"]["drop_outs_bridged"] == 8 == sum(g["stream"] == "slave" for g in d["gaps"])
    assert c["slave"]["samples_bridged"] + c["master"]["samples_bridged"] == d["samples_bridged"]
    said = (f"slave: {c['slave']['drop_outs_bridged']} drop-out(s) bridged ({c['slave']['samples_bridged']} "
            f"sample(s)), {c['slave']['gaps_split']} gap(s) split; master: {c['master']['drop_outs_bridged']} "
            f"drop-out(s) bridged ({c['master']['samples_bridged']} sample(s))")
    assert said in err and said in cap.out
    # the segment is the span used; the stretch's notes say what was left out after it
    st = d["extra"]["ulog"]["stretch"]
    assert [d["segments"][0]["start_s"], d["segments"][-1]["end_s"]] == st["used_s"]
    assert f"used {st['used_s'][0]:.3f}-{st['used_s'][1]:.3f} s" in err
    assert f"left out {st['after_s'][0]:.3f}-{st['after_s'][1]:.3f} s after it" in err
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_config_file_takes_options_and_settings(bag, tmp_path):
    run = tmp_path / "run.toml"
    run.write_text(f'log = "{bag}"\nslave-topic = "/slave/imu"\nmaster_odom = "/master/odom"\n'
                   'origin = "35.7,51.4,1000"\nmethod = "differential"\nout = "res.json"\n'
                   '[settings]\nlowpass_tau_s = 1.5\n')
    assert main(["estimate", "--config", str(run)]) == 0
    d = json.loads((tmp_path / "res.json").read_text())  # relative to the file's folder
    assert d["settings"]["lowpass_tau_s"] == 1.5
    # the command line wins over the file
    assert main(["estimate", "--config", str(run), "--set", "lowpass_tau_s=2.0", "--force"]) == 0
    assert json.loads((tmp_path / "res.json").read_text())["settings"]["lowpass_tau_s"] == 2.0


def test_config_and_option_errors(bag, tmp_path, capsys):
    run = tmp_path / "run.toml"
    run.write_text('lgo = "x.ulg"\n')
    assert main(["estimate", "--config", str(run)]) == 2
    assert "run.toml: key 'lgo': no option of `aligner estimate` (did you mean 'log'?)" in capsys.readouterr().err
    assert main(["estimate", "--log", str(bag), "--slave-imu", "1"]) == 2
    assert "--slave-imu applies to ULog files and DataFlash logs only" in capsys.readouterr().err
    assert main(["estimate", "--log", "x.ulg", "--master-imu", "1", "--against-nav"]) == 2
    assert "--against-nav does not apply with --master-imu" in capsys.readouterr().err
    assert main(["estimate", "--log", str(bag), "--slave-topic", "/slave/imu", "--master-topic", "/master/imu",
                 "--against-nav"]) == 2
    assert "--against-nav does not apply without a ULog file or DataFlash log" in capsys.readouterr().err
    assert main(["estimate"]) == 2
    assert "give --master and --slave" in capsys.readouterr().err


@pytest.mark.slow
def test_column_map_cli_equals_api(tmp_path):
    from aligner.io.column_map import read_pair
    from aligner.io.csv_writers import write_imu_csv, write_master_csv

    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=6, seed=4)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    text = (tmp_path / "s.csv").read_text().replace("wx_radps", "gx").replace("wy_radps", "gy").replace("wz_radps", "gz")
    (tmp_path / "s.csv").write_text(text)
    (tmp_path / "map.toml").write_text(
        '[slave]\ntime = { column = "t_s" }\n'
        'accel = { columns = { x = "fx_mps2", y = "fy_mps2", z = "fz_mps2" } }\n'
        'gyro = { columns = { x = "gx", y = "gy", z = "gz" }, unit = "rad/s" }\n'
        '[master]\ntime = { column = "t_s" }\n'
        'attitude = { columns = { roll = "roll_rad", pitch = "pitch_rad", yaw = "yaw_rad" } }\n'
        'velocity = { columns = { north = "vn_mps", east = "ve_mps", down = "vd_mps" } }\n'
        'position = { columns = { lat = "lat_rad", lon = "lon_rad", h = "h_m" } }\n')
    out = tmp_path / "r.json"
    assert main(["estimate", "--master", str(tmp_path / "m.csv"), "--slave", str(tmp_path / "s.csv"),
                 "--column-map", str(tmp_path / "map.toml"), "--method", "differential", "--out", str(out)]) == 0
    m, s = read_pair(tmp_path / "m.csv", tmp_path / "s.csv", tmp_path / "map.toml")
    ref = estimate(m, s, method="differential")
    np.testing.assert_array_equal(json.loads(out.read_text())["bias_acc_mps2"], ref.bias_acc_mps2)
    roles = {i["role"] for i in json.loads(out.read_text())["provenance"]["inputs"]}
    assert roles == {"master", "slave", "column_map"}


@pytest.mark.slow
def test_the_csv_readers_do_not_import_the_log_libraries():
    """The CSV readers and the column map load without pyulog or rosbags, and the log
    readers live in their own modules only (no lazy re-export through the CSV reader)."""
    import subprocess
    import sys

    code = ("import sys; import aligner.io.csv_files; import aligner.io.column_map; "
            "assert 'pyulog' not in sys.modules and 'rosbags' not in sys.modules; "
            "import aligner.io.ulog; import aligner.io.rosbag; import aligner.io.dataflash; "
            "assert 'pymavlink' not in sys.modules; "
            "assert not hasattr(sys.modules['aligner.io.csv_files'], 'read_ulog'); print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "ok", r.stderr
