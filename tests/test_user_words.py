"""Messages in the user's words: an error names the user's file, their column (as written in
their file or column map), key (as a key, with its section), log topic or field, or
command-line option (as typed), and offers the near names; never aligner's internal
column names. Also the configuration file's [settings] / [settings.METHOD] sections."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aligner import estimate
from aligner.cli.config import ConfigSettings, load_config
from aligner.cli.main import main
from aligner.core.errors import InputError, near_names
from aligner.core.units import G0_MPS2
from aligner.io.column_map import read_pair
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.io.rosbag import read_bag, write_bag
from aligner.io.ulog import imu_from_sensor_combined, imu_from_vehicle_imu
from aligner.records.plausibility import check_gravity, check_inputs
from aligner.sim.simulator import simulate

#: aligner's internal names, which a message about the user's own names must not show
INTERNAL = ("fx_mps2", "fy_mps2", "fz_mps2", "wx_radps", "wy_radps", "wz_radps", "column 't_s'")

MAP = """
[slave]
time  = { column = "time", unit = "s" }
accel = { columns = { x = "acc1", y = "acc2", z = "acc3" }, unit = "m/s^2" }
gyro  = { columns = { x = "rate1", y = "rate2", z = "rate3" }, unit = "rad/s" }

[master]
time     = { column = "time" }
attitude = { columns = { roll = "phi", pitch = "theta", yaw = "psi" }, unit = "rad" }
velocity = { columns = { north = "v_n", east = "v_e", down = "v_d" } }
position = { columns = { lat = "lat", lon = "lon", h = "alt" } }
"""


def _write(path, header, cols):
    path.write_text("\n".join([",".join(header)] + [",".join(f"{v:.17g}" for v in r) for r in zip(*cols)]) + "\n")


def _no_internal(text: str) -> None:
    for name in INTERNAL:
        assert name not in text, text


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """A short simulated record: aligner's CSVs, the same in the user's layout (slave
    accelerometer in g though the map declares m/s^2), and a ROS 1 bag."""
    d = tmp_path_factory.mktemp("words")
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=6, seed=5)
    m, s = sim.master, sim.slave
    write_master_csv(d / "master.csv", m)
    write_imu_csv(d / "slave.csv", s)
    nav = m.nav
    _write(d / "master_user.csv", ["time", "phi", "theta", "psi", "v_n", "v_e", "v_d", "lat", "lon", "alt"],
           [nav.t_s, *nav.rpy_rad.T, *nav.v_ned_mps.T, nav.lat_rad, nav.lon_rad, nav.h_m])
    f_g = s.f_b_mps2 / G0_MPS2                  # in g, where the map declares m/s^2
    _write(d / "slave_g.csv", ["time", "acc1", "acc2", "acc3", "rate1", "rate2", "rate3"],
           [s.t_s, *f_g.T, *s.w_ib_b_radps.T])
    (d / "map.toml").write_text(MAP)
    origin = (float(np.rad2deg(nav.lat_rad[0])), float(np.rad2deg(nav.lon_rad[0])), 1000.0)
    write_bag(d / "rec.bag", m, s, origin=origin, fmt="ros1")
    return d, sim, origin


def _cli_error(argv, capsys) -> str:
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


# --- the column map -------------------------------------------------------------------------
def test_column_map_plausibility_names_the_users_column(record, capsys):
    # before: "slave_g.csv: column 'fz_mps2': the median specific force is 0.123 g (... largest
    # on 'fz_mps2') ... are the accelerometer columns in g? (m/s^2 expected)"
    d, _, _ = record
    err = _cli_error(["estimate", "--master", str(d / "master_user.csv"), "--slave", str(d / "slave_g.csv"),
                      "--column-map", str(d / "map.toml"), "--method", "differential"], capsys)
    assert "slave_g.csv: column 'acc3': the median specific force is" in err
    assert "largest on 'acc3'" in err and "declared m/s^2" in err
    _no_internal(err)


def test_column_map_names_reach_every_check(record):
    """The mapped containers carry the user's names, so any later check names them."""
    d, _, _ = record
    master, slave = read_pair(d / "master_user.csv", d / "slave_g.csv", d / "map.toml")
    assert slave.names["fz_mps2"] == ("column", "acc3")
    assert master.names["yaw_rad"] == ("column", "psi")
    bad = dataclasses.replace(slave, w_ib_b_radps=slave.w_ib_b_radps.copy())
    bad.w_ib_b_radps[7, 1] = np.inf               # an infinite rate on the file's rate2
    with pytest.raises(InputError) as exc:
        check_inputs(master, bad)
    assert exc.value.column == "rate2" and exc.value.row == 8, str(exc.value)
    _no_internal(str(exc.value))


def test_column_map_keys_are_keys_with_near_names(record, tmp_path):
    d, _, _ = record
    bad = tmp_path / "bad.toml"
    bad.write_text(MAP.replace("gyro  =", "gryo  ="))
    with pytest.raises(InputError, match=r"bad.toml: key 'slave.gryo': unknown key \(did you mean 'gyro'\?\)"):
        read_pair(d / "master_user.csv", d / "slave_g.csv", bad)
    bad.write_text(MAP.replace("[slave]", "[slaves]"))
    with pytest.raises(InputError, match=r"key 'slaves': unknown section \(did you mean 'slave'\?\)"):
        read_pair(d / "master_user.csv", d / "slave_g.csv", bad)
    bad.write_text(MAP.replace('z = "acc3"', 'z = "acc_3"'))
    with pytest.raises(InputError, match=r"slave_g.csv: column 'acc_3'.*not in the header \(did you mean 'acc3'"):
        read_pair(d / "master_user.csv", d / "slave_g.csv", bad)


# --- the configuration file -----------------------------------------------------------------
def test_config_misspelt_key_is_a_key_with_the_near_name(record, tmp_path, capsys):
    # before: "run.toml: column 'methd': unknown option; known: against_nav, column_map, ..."
    d, _, _ = record
    run = tmp_path / "run.toml"
    run.write_text(f'master = "{d / "master.csv"}"\nslave = "{d / "slave.csv"}"\nmethd = "kalman"\n')
    err = _cli_error(["estimate", "--config", str(run)], capsys)
    assert "run.toml: key 'methd': no option of `aligner estimate` (did you mean 'method'?)" in err
    assert "column" not in err.split("the options:")[0]
    # every option is listed, none cut
    for name in ("against_nav", "method", "twist_frame", "slave_topic"):
        assert name in err


def test_config_settings_sections_per_method(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text('[settings]\nmax_gap_s = 0.2\n[settings.differential]\nlowpass_tau_s = 1.5\nmax_gap_s = 0.3\n'
                   '[settings.kalman]\nmeasurement_rate_hz = 20.0\n')
    _, cfg = load_config(run, {}, ())
    # [settings.CHOSEN] over [settings]; [settings.OTHER] left for its method
    assert cfg.for_method("differential") == {"max_gap_s": 0.3, "lowpass_tau_s": 1.5}
    assert cfg.for_method("kalman") == {"max_gap_s": 0.2, "measurement_rate_hz": 20.0}
    assert cfg.for_method("windowed") == {"max_gap_s": 0.2}


def test_config_common_setting_that_does_not_apply_is_refused_with_its_section(record, tmp_path, capsys):
    # before: "unknown differential setting(s) ['measurement_rate_hz']; known: [...]"
    d, _, _ = record
    run = tmp_path / "kal.toml"
    run.write_text(f'master = "{d / "master.csv"}"\nslave = "{d / "slave.csv"}"\n'
                   "[settings]\nmeasurement_rate_hz = 20.0\n")
    err = _cli_error(["estimate", "--config", str(run), "--method", "differential"], capsys)
    assert "kal.toml: key 'settings.measurement_rate_hz': not a setting of method differential" in err
    assert "move it to [settings.kalman]" in err


def test_config_misspelt_method_section_and_setting(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text("[settings.kalmann]\nmode = 'feedback'\n")
    with pytest.raises(InputError, match=r"run.toml: key 'settings.kalmann': .*no method \(did you mean 'kalman'\?\)"):
        load_config(run, {}, ())
    run.write_text("[settings.kalman]\nmeasurment_rate_hz = 20.0\n")
    _, cfg = load_config(run, {}, ())
    # checked whichever method runs: a misspelling there would otherwise wait for that method
    for method in ("kalman", "differential"):
        with pytest.raises(InputError, match=r"key 'settings.kalman.measurment_rate_hz': no setting of method "
                           r"kalman \(did you mean 'measurement_rate_hz'\?\)"):
            cfg.for_method(method)
    run.write_text("[settings]\nlowpas_tau_s = 1.0\n")
    _, cfg = load_config(run, {}, ())
    with pytest.raises(InputError, match=r"key 'settings.lowpas_tau_s': no setting of any method "
                       r"\(did you mean 'lowpass_tau_s'\?\)"):
        cfg.for_method("differential")


def test_set_overrides_both_sections(record, tmp_path):
    from aligner.cli.commands.estimate import method_settings

    cfg = ConfigSettings("run.toml", {"max_gap_s": 0.2}, {"differential": {"max_gap_s": 0.3}})
    assert method_settings("differential", cfg, {"max_gap_s": 0.4}) == {"max_gap_s": 0.4}


# --- settings and --set ---------------------------------------------------------------------
def test_unknown_setting_lists_every_setting_with_the_near_name(record):
    # before: "unknown differential setting(s) ['lowpas_tau_s']; known: [...]" without 'backend'
    d, _, _ = record
    with pytest.raises(ValueError) as exc:
        estimate(str(d / "master.csv"), str(d / "slave.csv"), method="differential", lowpas_tau_s=1.0)
    text = str(exc.value)
    assert "unknown differential setting 'lowpas_tau_s' (did you mean 'lowpass_tau_s'?)" in text
    assert "backend" in text.split("known:")[1]


def test_set_names_the_option_as_typed(record, capsys):
    d, _, _ = record
    err = _cli_error(["estimate", "--master", str(d / "master.csv"), "--slave", str(d / "slave.csv"),
                      "--method", "differential", "--set", "lowpas_tau_s=1"], capsys)
    assert "--set lowpas_tau_s: no setting of method differential (did you mean 'lowpass_tau_s'?)" in err
    # a misspelling of a setting the chosen method lacks: the near name and its methods
    err = _cli_error(["estimate", "--master", str(d / "master.csv"), "--slave", str(d / "slave.csv"),
                      "--method", "imu", "--set", "backnd=c"], capsys)
    assert "no setting of method imu (did you mean 'backend', a setting of differential, kalman" in err
    err = _cli_error(["estimate", "--master", str(d / "master.csv"), "--slave", str(d / "slave.csv"),
                      "--method", "differential", "--set", "measurement_rate_hz=20"], capsys)
    assert "--set measurement_rate_hz: no setting of method differential (a setting of kalman)" in err


# --- ROS bags ---------------------------------------------------------------------------------
def test_bag_topic_not_found_is_a_topic_with_the_near_name(record, capsys):
    # before: "rec.bag: column '/imux': no such topic; the bag has [...]"
    d, _, origin = record
    err = _cli_error(["estimate", "--log", str(d / "rec.bag"), "--slave-topic", "/slave/imux",
                      "--master-odom", "/master/odom", "--origin", "%r,%r,%r" % origin], capsys)
    assert "rec.bag: topic '/slave/imux': no such topic (did you mean '/slave/imu'?)" in err
    assert "column" not in err


def test_bag_options_named_as_typed(record, capsys):
    # before: "give origin=(lat_deg, lon_deg, h_m)" and "... sensor_msgs/Imu topic (slave_topic)"
    d, _, _ = record
    err = _cli_error(["estimate", "--log", str(d / "rec.bag"), "--slave-topic", "/slave/imu",
                      "--master-odom", "/master/odom"], capsys)
    assert "rec.bag: a bag's odometry or pose carries no geodetic origin: give --origin" in err
    assert "origin=" not in err
    err = _cli_error(["estimate", "--log", str(d / "rec.bag"), "--master-odom", "/master/odom"], capsys)
    assert "give --slave-topic" in err and "(slave_topic)" not in err
    err = _cli_error(["estimate", "--log", str(d / "rec.bag"), "--slave-topic", "/slave/imu",
                      "--master-pose", "/master/pose"], capsys)
    assert "--master-pose and --master-twist go together" in err
    # the Python API keeps its keywords
    with pytest.raises(ValueError, match=r"give origin=\(lat_deg, lon_deg, h_m\)"):
        read_bag(d / "rec.bag", "/slave/imu", master_odom="/master/odom")


def test_bag_plausibility_names_the_topic_field(record):
    d, _, origin = record
    rec = read_bag(d / "rec.bag", "/slave/imu", master_odom="/master/odom", origin=origin)
    slave = dataclasses.replace(rec.slave, f_b_mps2=rec.slave.f_b_mps2 / G0_MPS2)     # g read as m/s^2
    with pytest.raises(InputError) as exc:
        check_gravity(slave)
    text = str(exc.value)
    assert "field '/slave/imu linear_acceleration.z'" in text and "declared m/s^2" in text, text
    _no_internal(text)


# --- ULog ---------------------------------------------------------------------------------------
def _combined(n=50, step_us=4000, f=(0.1, -0.2, -9.8)):
    t = np.arange(n, dtype=np.int64) * step_us + 10_000
    d = {"timestamp": t.astype(np.uint64), "accelerometer_timestamp_relative": np.zeros(n, np.int32)}
    for i in range(3):
        d[f"gyro_rad[{i}]"] = np.full(n, 0.01, np.float32)
        d[f"accelerometer_m_s2[{i}]"] = np.full(n, f[i], np.float32)
    return d


def test_ulog_plausibility_names_the_field():
    imu = imu_from_sensor_combined(_combined(f=(0.01, -0.02, -0.98)), 10_000, path="x.ulg")
    with pytest.raises(InputError) as exc:
        check_gravity(imu)
    text = str(exc.value)
    assert text.startswith("x.ulg:sensor_combined: field 'sensor_combined.accelerometer_m_s2[2]'"), text
    _no_internal(text)


def test_ulog_reader_errors_name_fields_and_topics():
    d = _combined()
    d["timestamp"][5] = d["timestamp"][3]          # back in time
    with pytest.raises(InputError, match=r"x.ulg: field 'sensor_combined.timestamp': sample 5"):
        imu_from_sensor_combined(d, 10_000, path="x.ulg")
    n = 10
    vi = {"timestamp": (np.arange(n) * 500_000).astype(np.uint64), "delta_angle_dt": np.full(n, 4000),
          "delta_velocity_dt": np.full(n, 4000), "gyro_device_id": np.ones(n), "accel_device_id": np.ones(n)}
    for i in range(3):
        vi[f"delta_angle[{i}]"] = np.zeros(n)
        vi[f"delta_velocity[{i}]"] = np.zeros(n)
    with pytest.raises(InputError, match=r"x.ulg: field 'vehicle_imu\[1\].delta_angle_dt': its delta intervals"):
        imu_from_vehicle_imu(vi, 0, path="x.ulg", instance=1)


def test_near_names():
    assert near_names("methd", ["method", "master", "out"]) == ["method"]
    assert near_names("zzz", ["method"]) == []


def test_config_bad_value_names_its_key_and_section(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text("[settings]\nmax_gap_s = 0.2\n[settings.kalman]\nmeasurement_rate_hz = -3.0\n")
    _, cfg = load_config(run, {}, ())
    with pytest.raises(InputError, match=r"run.toml: key 'settings.kalman.measurement_rate_hz': measurement_rate_hz "
                       r"must be a number in \(0, 100000\] Hz, got -3.0"):
        cfg.for_method("kalman")
    assert cfg.for_method("differential") == {"max_gap_s": 0.2}     # the kalman section is not this run's


def test_column_map_degrees_remedy_is_the_maps_unit(record, tmp_path):
    d, _, _ = record
    text = (d / "slave_g.csv").read_text().splitlines()
    fields = text[4].split(",")
    fields[5] = "5000"                    # rate2 = 5000: degrees per second read as rad/s
    text[4] = ",".join(fields)
    (tmp_path / "slave.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(InputError) as exc:
        read_pair(d / "master_user.csv", tmp_path / "slave.csv", d / "map.toml")
    msg = str(exc.value)
    assert "slave.csv: column 'rate2', line 5" in msg and "declare it in the column map" in msg, msg
    assert "name the column" not in msg
    _no_internal(msg)


def test_positions_in_a_binary_log_are_samples_not_lines():
    """A ULog topic, a DataFlash message or a bag topic has no lines: its position is the
    sample, by its index from 0 as pyulog, pymavlink and rosbags (and the readers' own
    messages) count it, with its time when the error has it; a CSV file's is its line
    (header = line 1), a Windows drive is no topic."""
    from aligner.core.errors import InputError, is_log_stream, where

    assert where("flight.ulg:sensor_combined", 7) == "sample 6"       # data row 7 = index 6
    assert where("log.BIN:IMU2", 0) == "its fields"
    assert where("run:/imu", 3) == "sample 2"
    assert where("C:/data/slave.csv", 7) == "line 8"
    assert not is_log_stream("C:/data/slave.csv") and is_log_stream("a.bag:/imu")
    err = InputError("log.bin:IMU", "TimeUS", 5, "time stamp goes back", kind="field")
    assert err.line is None and "sample 4:" in str(err) and "line" not in str(err)
    err = InputError("log.bin:IMU", "GyrX", 5, "value nan is not finite", kind="field", t_s=12.5)
    assert "field 'GyrX', sample 4 (t = 12.5 s): value nan" in str(err), str(err)
    # a CSV file's line is its position; the time is not repeated there
    assert str(InputError("s.csv", "wx_radps", 5, "bad", t_s=0.04)) == "s.csv: column 'wx_radps', line 6: bad"


def test_value_and_sigma_to_the_sigmas_two_digits():
    from aligner.cli.commands.all_imus import value_sigma

    assert value_sigma(405.3, 412.0) == "405 +- 412"
    assert value_sigma(21.14, 8.8) == "21.1 +- 8.8"
    assert value_sigma(-0.312, 0.46) == "-0.31 +- 0.46"
    assert value_sigma(float("nan"), 1.0) == "n/a"
    assert value_sigma(-0.2, 135.0) == "0 +- 135"
