"""ArduPilot DataFlash reader: the three logs of ../shared/data/ardupilot (skipped with a
message when the shared folder is absent): every message kind, units against the raw
data, the command line end to end, and what is refused."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from aligner import estimate
from aligner.cli.main import main
from aligner.core.errors import InputError
from aligner.io.dataflash import (
    Log,
    ekf_bias,
    ekf_bias_of,
    imu_from_log,
    imus_of,
    list_imus,
    nav_from_log,
    read_dataflash,
    read_messages,
    record_from_log,
    stamp_us,
)
from aligner.io.logs import read_log

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ardupilot"
LOITER = DATA / "copter_loiter_2imu_ekf2.bin"
PLANE = DATA / "plane_1s_2imu.BIN"
XKF = DATA / "copter_4.6_xkf_0.4s.bin"

pytestmark = pytest.mark.skipif(not LOITER.exists(), reason=f"the ArduPilot logs are not in {DATA}")


@pytest.fixture(scope="module")
def logs() -> dict:
    """Each log read once for the module (reading the 51-s log costs about a second)."""
    return {p: read_messages(p) for p in (LOITER, PLANE, XKF)}


@pytest.fixture(scope="module")
def loiter(logs) -> Log:
    return logs[LOITER]


# --- every message kind --------------------------------------------------------------------------
@pytest.mark.parametrize("path, messages, filt, nav", [
    (LOITER, ("IMU", "IMU2"), "EKF2", "NKF1"),
    (PLANE, ("IMU", "IMU2"), "EKF2", "NKF1"),
    (XKF, ("IMU[0]", "IMU[1]"), "EKF3", "XKF1[0]"),
])
def test_each_log_is_read_in_its_format(logs, path, messages, filt, nav):
    log = logs[path]
    imus = imus_of(log)
    assert [(i["instance"], i["message"]) for i in imus] == [(0, messages[0]), (1, messages[1])]
    assert all(18 < i["rate_hz"] < 51 for i in imus)          # the logging rates the README gives
    rec = record_from_log(log, slave_imu=1, master_imu=0)
    assert rec.slave.samples == "instant"
    assert rec.slave.names["wx_radps"] == ("field", f"{messages[1]}.GyrX")
    assert rec.master.imu.names["fz_mps2"] == ("field", f"{messages[0]}.AccZ")
    n = rec.notes["nav"]
    assert (n["filter"], n["core"], n["velocity"]) == (filt, 0, f"{nav}.VN/VE/VD")
    assert n["origin"].startswith("ORGN")
    assert rec.master.names["vn_mps"] == ("field", f"{nav}.VN")
    # each IMU's clip count (VIBE) and error counts (IMU EG / EA) as arrays of times and counts
    for inst, msg in enumerate(messages):
        h = rec.notes["imu_health"][inst]
        assert h["errors"]["field"] == f"{msg}.EG/EA"
        assert h["errors"]["t_s"].shape == h["errors"]["gyro"].shape == h["errors"]["accel"].shape
        assert h["clip"]["field"] in (f"VIBE.Clip{inst}", f"VIBE[{inst}].Clip")
        assert h["clip"]["t_s"].shape == h["clip"]["count"].shape and h["clip"]["count"].size > 0
        assert h["healthy"]["field"] == f"{msg}.GH/AH" and h["healthy"]["gyro"].dtype == bool
    assert rec.notes["imu_health"][0]["vibration"]["level_mps2"].shape[1] == 3
    cores = ekf_bias_of(log)
    assert sorted(cores) == [0, 1] and {c["filter"] for c in cores.values()} == {filt}
    for c in cores.values():
        assert c["bias_gyro_radps"].shape == (c["t_gyro_s"].size, 3)
        assert np.all(np.isfinite(c["bias_acc_mps2"][:, 2]))
        # EKF2 logs the vertical accelerometer bias only; EKF3 all three
        assert np.all(np.isfinite(c["bias_acc_mps2"][:, :2])) == (filt == "EKF3")


def test_time_stamps_are_seconds_since_boot_on_each_message_s_own_base(loiter):
    imu = imu_from_log(loiter, 0)
    np.testing.assert_array_equal(imu.t_s, loiter.messages["IMU"]["TimeUS"] * 1e-6)
    nav, _ = nav_from_log(loiter)
    # the master's epochs are ATT's, inside the span NKF1 covers
    att_t = loiter.messages["ATT"]["TimeUS"] * 1e-6
    assert np.all(np.isin(nav.t_s, att_t))
    nkf_t = loiter.messages["NKF1"]["TimeUS"] * 1e-6
    assert nav.t_s[0] >= nkf_t[0] and nav.t_s[-1] <= nkf_t[-1]


# --- units against the raw data ------------------------------------------------------------------
def test_ekf_cores_bias_difference_is_the_mean_imu_difference(loiter):
    """The README's raw check: the two EKF2 cores run on IMU and IMU2, so the difference of
    their gyro bias estimates is the mean difference of the two gyros. Measured: -0.112,
    +0.382, -1.237 deg/s raw against -0.13, +0.30, -1.12 (median over the second half);
    0.15 deg/s holds that 0.12 with room, where a unit slip (deg/s read as rad/s, or
    centidegrees not scaled) is a factor 57 or 100."""
    a, b = imu_from_log(loiter, 0), imu_from_log(loiter, 1)
    raw = np.rad2deg((a.w_ib_b_radps - b.w_ib_b_radps).mean(axis=0))
    cores = ekf_bias_of(loiter)
    assert (cores[0]["imu"], cores[1]["imu"]) == (0, 1)
    d = cores[0]["bias_gyro_radps"] - cores[1]["bias_gyro_radps"]
    med = np.rad2deg(np.median(d[d.shape[0] // 2:], axis=0))
    np.testing.assert_allclose(med, raw, atol=0.15)
    # AZbias is int8 cm/s^2: the cores' difference 0.05 m/s^2 against the IMUs' mean z
    # difference 0.035; 0.03 m/s^2 is three of AZbias's 0.01 steps (m/s^2 or mm/s^2 would
    # be 100 times or a tenth of it)
    dz = cores[0]["bias_acc_mps2"][:, 2] - cores[1]["bias_acc_mps2"][:, 2]
    assert abs(np.median(dz[dz.size // 2:]) - (a.f_b_mps2 - b.f_b_mps2)[:, 2].mean()) < 0.03


def test_ekf3_cores_bias_difference_is_the_mean_imu_difference(logs):
    """The same check on EKF3's XKF1[C] (0.4 s, 10 samples per IMU): raw 0.249, -0.124,
    -0.030 deg/s, cores 0.23, -0.10, -0.03. The mean of 10 samples with a spread of 0.12
    deg/s is good to 0.04 (one standard error): 0.1 deg/s is 2.5 of them."""
    log = logs[XKF]
    a, b = imu_from_log(log, 0), imu_from_log(log, 1)
    np.testing.assert_array_equal(a.t_s, b.t_s)
    raw = np.rad2deg((a.w_ib_b_radps - b.w_ib_b_radps).mean(axis=0))
    cores = ekf_bias_of(log)
    d = np.rad2deg(np.median(cores[0]["bias_gyro_radps"] - cores[1]["bias_gyro_radps"], axis=0))
    np.testing.assert_allclose(d, raw, atol=0.1)


@pytest.mark.parametrize("path", [LOITER, PLANE])
def test_imu_units_rad_s_and_m_s2_against_the_attitude(logs, path):
    """Gyro x (rad/s) against the rate of ATT's roll (deg in the log): slope 0.75 in the
    loiter log (its 25-Hz single readings alias the frame's vibration), 0.95 in the plane
    log; 0.5 to 1.5 tells rad/s from deg/s (57). |f| is gravity (9.86 and 9.93 m/s^2
    mean, with the vehicles' own accelerations): m/s^2, not g nor cm/s^2."""
    log = logs[path]
    imu = imu_from_log(log, 0)
    nav, _ = nav_from_log(log)
    t, roll = nav.t_s, np.unwrap(nav.rpy_rad[:, 0])
    rate = np.diff(roll) / np.diff(t)
    wx = np.array([imu.w_ib_b_radps[(imu.t_s > a) & (imu.t_s <= b), 0].mean()
                   if np.any((imu.t_s > a) & (imu.t_s <= b)) else np.nan for a, b in zip(t[:-1], t[1:])])
    ok = np.isfinite(wx)
    slope = np.sum(rate[ok] * wx[ok]) / np.sum(wx[ok] ** 2)
    assert 0.5 < slope < 1.5
    assert abs(np.linalg.norm(imu.f_b_mps2, axis=1).mean() - 9.8) < 0.3


def test_master_position_and_velocity_agree_with_gps(loiter):
    """ORGN + NKF1's PN, PE, PD against the GPS fixes: within 1.1 m horizontally and 1.2 m
    in height (GPS noise and the EKF's smoothing; a degree/radian or origin slip is
    kilometres), and NKF1's velocity within 0.9 m/s of the GPS's (at up to 5 m/s)."""
    nav, _ = nav_from_log(loiter)
    g = loiter.messages["GPS"]
    tg = stamp_us(g) * 1e-6
    m = (tg > nav.t_s[0]) & (tg < nav.t_s[-1])
    lat = np.interp(tg[m], nav.t_s, nav.lat_rad)
    lon = np.interp(tg[m], nav.t_s, nav.lon_rad)
    r = 6.371e6
    assert np.max(np.abs(lat - np.deg2rad(g["Lat"][m]))) * r < 1.5
    assert np.max(np.abs(lon - np.deg2rad(g["Lng"][m])) * np.cos(lat)) * r < 1.5
    assert np.max(np.abs(np.interp(tg[m], nav.t_s, nav.h_m) - g["Alt"][m])) < 2.0
    crs = np.deg2rad(g["GCrs"][m])
    v = np.column_stack([g["Spd"][m] * np.cos(crs), g["Spd"][m] * np.sin(crs), g["VZ"][m]])
    vm = np.column_stack([np.interp(tg[m], nav.t_s, nav.v_ned_mps[:, i]) for i in range(3)])
    assert np.max(np.abs(vm - v)) < 0.9


def test_without_the_ekf_the_master_comes_from_gps(loiter):
    log = copy.deepcopy(loiter)
    for k in [k for k in log.messages if k.startswith("NKF")]:
        del log.messages[k]
    rec = record_from_log(log)
    assert rec.notes["nav"]["velocity"] == "GPS.Spd/GCrs/VZ" and rec.notes["nav"]["filter"] is None
    assert rec.master.names["lat_rad"] == ("field", "GPS.Lat")


def test_old_format_time_ms_legacy_ekf_and_imu3():
    """A Copter-3.3-style log (TimeMS, IMU / IMU2 / IMU3, the legacy EKF1 / EKF2 messages),
    built from its fields: instance 2 is IMU3, milliseconds become seconds, the legacy
    filter's gyro bias (deg/s) and AZ1bias (cm/s^2) are read."""
    n = 40
    t_ms = np.arange(n) * 20.0 + 1000.0
    imu = {"TimeMS": t_ms, **{f"Gyr{a}": np.full(n, 0.01) for a in "XYZ"},
           **{f"Acc{a}": np.full(n, v) for a, v in zip("XYZ", (0.0, 0.0, -9.8))}}
    att = {"TimeMS": t_ms[::2] + 1, "Roll": np.zeros(n // 2), "Pitch": np.zeros(n // 2), "Yaw": np.full(n // 2, 350.0)}
    ekf1 = {"TimeMS": t_ms[::2], **{c: np.zeros(n // 2) for c in ("VN", "VE", "VD", "PN", "PE", "PD")},
            "GX": np.full(n // 2, 0.5), "GY": np.zeros(n // 2), "GZ": np.zeros(n // 2)}
    ekf2 = {"TimeMS": t_ms[::2], "AZ1bias": np.full(n // 2, -4.0), "AZ2bias": np.zeros(n // 2)}
    gps = {"TimeMS": t_ms[::10], "Status": np.full(n // 10, 3.0), "Lat": np.full(n // 10, 45.0),
           "Lng": np.full(n // 10, 7.0), "Alt": np.full(n // 10, 300.0)}
    log = Log("old.bin", {"IMU": imu, "IMU2": dict(imu), "IMU3": dict(imu), "ATT": att, "EKF1": ekf1,
                          "EKF2": ekf2, "GPS": gps}, {})
    rec = record_from_log(log, slave_imu=2)
    assert rec.slave.names["wz_radps"] == ("field", "IMU3.GyrZ") and rec.slave.names["t_s"] == ("field", "IMU3.TimeMS")
    np.testing.assert_allclose(rec.slave.t_s, t_ms * 1e-3)
    assert rec.notes["nav"]["filter"] == "EKF (legacy)"
    np.testing.assert_allclose(np.rad2deg(rec.master.nav.rpy_rad[0, 2]), -10.0)       # 350 deg wrapped
    np.testing.assert_allclose(np.rad2deg(rec.master.nav.lat_rad), 45.0, atol=1e-9)   # origin from GPS
    core = ekf_bias_of(log)[0]
    np.testing.assert_allclose(np.rad2deg(core["bias_gyro_radps"][0]), [0.5, 0, 0])
    np.testing.assert_allclose(core["bias_acc_mps2"][0, 2], -0.04)


def test_the_path_functions_read_what_the_log_functions_do(logs):
    log = logs[PLANE]
    assert list_imus(PLANE) == imus_of(log)
    for a, b in zip(ekf_bias(PLANE).values(), ekf_bias_of(log).values()):
        np.testing.assert_array_equal(a["bias_gyro_radps"], b["bias_gyro_radps"])
    rec, ref = read_dataflash(PLANE, 1, 0), record_from_log(log, 1, 0)
    np.testing.assert_array_equal(rec.slave.w_ib_b_radps, ref.slave.w_ib_b_radps)
    np.testing.assert_array_equal(rec.master.nav.v_ned_mps, ref.master.nav.v_ned_mps)


# --- the command line, read_log and the API give the same numbers ---------------------------------------
def test_cli_imu_to_imu_on_the_1_s_log_equals_read_log_and_the_api(tmp_path):
    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(PLANE), "--slave-imu", "1", "--master-imu", "0", "--method", "imu",
                 "--out", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["extra"]["dataflash"]["slave"]["message"] == "IMU2"
    assert d["extra"]["dataflash"]["master_imu"]["message"] == "IMU"
    rec = read_log(PLANE, slave_imu=1, master_imu=0)
    ref = estimate(rec.master, rec.slave, method="imu")
    np.testing.assert_array_equal(d["bias_gyro_radps"], ref.bias_gyro_radps)
    np.testing.assert_array_equal(d["bias_acc_mps2"], ref.bias_acc_mps2)


@pytest.mark.slow
def test_cli_on_a_bin_equals_the_api(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(LOITER), "--method", "differential", "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "the span the attitude and the navigation solution both cover" in err
    d = json.loads(out.read_text())
    x = d["extra"]["dataflash"]
    assert x["slave"]["message"] == "IMU" and x["nav"]["velocity"] == "NKF1.VN/VE/VD"
    assert x["imu_health"]["1"]["clip_field"] == "VIBE.Clip1" and x["imu_health"]["1"]["clips"] == 0
    rec = read_log(LOITER)
    ref = estimate(rec.master, rec.slave, method="differential")
    np.testing.assert_array_equal(d["bias_gyro_radps"], ref.bias_gyro_radps)
    np.testing.assert_array_equal(d["bias_acc_mps2"], ref.bias_acc_mps2)


@pytest.mark.slow
def test_cli_imu_against_imu_gives_the_relative_biases(tmp_path):
    """IMU2 against IMU with the imu method: the regression on constant biases is the mean
    of the slave-minus-master difference (measured 0.05 sigma from it), so 1 sigma is a
    bound with room; and the EKF cores' difference (core 1 minus core 0) within 0.15
    deg/s (test_ekf_cores_bias_difference_is_the_mean_imu_difference)."""
    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(LOITER), "--slave-imu", "1", "--master-imu", "0", "--method", "imu",
                 "--out", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    rec = read_log(LOITER, slave_imu=1, master_imu=0)
    raw = (rec.slave.w_ib_b_radps - rec.master.imu.w_ib_b_radps).mean(axis=0)
    assert np.all(np.abs(np.array(d["bias_gyro_radps"]) - raw) < np.array(d["sigma_bias_gyro_radps"]))
    cores = ekf_bias_of(read_messages(LOITER))
    dc = cores[1]["bias_gyro_radps"] - cores[0]["bias_gyro_radps"]
    np.testing.assert_allclose(np.rad2deg(d["bias_gyro_radps"]), np.rad2deg(np.median(dc[dc.shape[0] // 2:], axis=0)),
                               atol=0.15)
    ref = estimate(rec.master, rec.slave, method="imu")
    np.testing.assert_array_equal(d["bias_gyro_radps"], ref.bias_gyro_radps)


# --- refusals ------------------------------------------------------------------------------------
def test_a_missing_imu_instance_is_refused_naming_what_the_log_has(capsys):
    assert main(["estimate", "--log", str(PLANE), "--slave-imu", "2"]) == 2
    err = capsys.readouterr().err
    assert "no IMU instance 2 (message IMU3)" in err and "0 (IMU), 1 (IMU2)" in err
    assert "option '--slave-imu'" in err          # the option as typed, not a topic the log lacks
    with pytest.raises(InputError, match=r"option 'master_imu': the log has no IMU instance 3 \(message IMU\[3\]\)"):
        read_dataflash(XKF, master_imu=3)
    with pytest.raises(ValueError, match="both instance 0"):
        read_dataflash(PLANE, slave_imu=0, master_imu=0)


def test_no_navigation_solution_or_attitude_is_refused(loiter):
    log = copy.deepcopy(loiter)
    for k in [k for k in log.messages if k.startswith("NKF") or k == "GPS"]:
        del log.messages[k]
    with pytest.raises(InputError, match="no navigation solution: the log has no EKF navigation message"):
        record_from_log(log)
    log = copy.deepcopy(loiter)
    del log.messages["ATT"]
    with pytest.raises(InputError, match=r"no ATT messages, so no attitude for the master; it has AHR2 \(attitude='AHR2'\)"):
        record_from_log(log)
    assert record_from_log(log, attitude="AHR2").master.names["roll_rad"] == ("field", "AHR2.Roll")


def test_options_of_other_logs_are_refused(tmp_path, capsys):
    assert main(["estimate", "--log", str(PLANE), "--stretch", "last"]) == 2
    assert "--stretch applies to ULog files only" in capsys.readouterr().err
    assert main(["estimate", "--log", str(PLANE), "--slave-topic", "/imu"]) == 2
    assert "--slave-topic applies to ROS bags only" in capsys.readouterr().err
    assert main(["estimate", "--log", str(PLANE), "--imu-samples", "mean-prev"]) == 2
    assert "IMU samples are 'instant'" in capsys.readouterr().err
    ulg = tmp_path / "x.ulg"
    ulg.write_bytes(b"")
    assert main(["estimate", "--log", str(ulg), "--attitude", "AHR2"]) == 2
    assert "--attitude applies to DataFlash logs only" in capsys.readouterr().err


def test_a_file_that_is_no_dataflash_log_is_refused(tmp_path):
    bad = tmp_path / "x.bin"
    bad.write_bytes(b"not a log at all\n" * 10)
    with pytest.raises(InputError, match="x.bin: not a DataFlash log"):
        read_dataflash(bad)


def test_a_bad_value_is_named_by_its_message_and_field(loiter):
    log = copy.deepcopy(loiter)
    log.messages["IMU2"]["GyrX"][5] = np.nan
    rec = record_from_log(log, slave_imu=1)
    with pytest.raises(InputError, match=r"field 'IMU2.GyrX'"):
        estimate(rec.master, rec.slave, method="differential")


def test_the_mutation_helper_copies_an_unchanged_log_byte_for_byte(tmp_path):
    from log_mutations import dataflash_mutate

    for p in (LOITER, PLANE, XKF):
        assert dataflash_mutate(p, tmp_path / "copy.bin", "IMU").read_bytes() == p.read_bytes()


@pytest.mark.slow
def test_a_bad_value_in_a_log_file_names_the_sample_as_pymavlink_indexes_it_and_its_time(tmp_path, capsys):
    from log_mutations import dataflash_mutate, dataflash_values

    bad = dataflash_mutate(LOITER, tmp_path / "gnan.bin", "IMU2", set={("GyrZ", 700): np.nan})
    assert main(["estimate", "--log", str(bad), "--slave-imu", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    t_s = dataflash_values(LOITER, "IMU2", "TimeUS")[700] * 1e-6          # seconds since boot, as the reader
    assert f"gnan.bin:IMU2: field 'IMU2.GyrZ', sample 700 (t = {t_s:.6g} s): value nan is not finite" in err, err


@pytest.mark.slow
def test_a_log_file_without_att_is_refused_naming_the_file(tmp_path, capsys):
    from log_mutations import dataflash_mutate

    bad = dataflash_mutate(LOITER, tmp_path / "noatt.bin", "ATT", drop=lambda k, v: True)
    assert main(["estimate", "--log", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "noatt.bin: topic 'ATT': the log has no ATT messages" in err and "AHR2" in err, err


# --- the level trim ------------------------------------------------------------------------------
def test_board_attitude_undoes_the_level_trim():
    """A level vehicle (ATT all zero) on a board trimmed by (0.01, 0.03) rad: the board is
    pitched by 0.03 and rolled by 0.01 (to float precision)."""
    from aligner.io.dataflash import board_attitude

    np.testing.assert_allclose(board_attitude(np.zeros((1, 3)), 0.01, 0.03), [[0.01, 0.03, 0.0]], atol=1e-15)


@pytest.mark.slow
def test_the_trim_left_in_reads_as_accelerometer_bias(loiter):
    """The loiter log's AHRS_TRIM_Y = 0.0374 rad: the master attitude without it moves the
    accelerometer x bias by g sin(0.0374) = 0.367 m/s^2 (measured 0.368). 0.02 m/s^2 is
    the vehicle's tilt (up to 15 deg: cos 0.97) and its horizontal accelerations."""
    log = copy.deepcopy(loiter)
    with_trim = record_from_log(log)
    log.params["AHRS_TRIM_X"] = log.params["AHRS_TRIM_Y"] = 0.0
    without = record_from_log(log)
    assert "trim_rad" in with_trim.notes["nav"] and "trim_rad" not in without.notes["nav"]
    a = estimate(with_trim.master, with_trim.slave, method="differential").bias_acc_mps2[0]
    b = estimate(without.master, without.slave, method="differential").bias_acc_mps2[0]
    assert abs((b - a) - 9.81 * np.sin(loiter.params["AHRS_TRIM_Y"])) < 0.02


def test_a_time_stamp_that_goes_back_is_refused_naming_the_sample(loiter):
    log = copy.deepcopy(loiter)
    log.messages["IMU2"]["TimeUS"][10] = log.messages["IMU2"]["TimeUS"][8]
    with pytest.raises(InputError, match=r"field 'IMU2.TimeUS': sample 10: time stamp \d+ us goes back"):
        record_from_log(log, slave_imu=1)
    with pytest.raises(InputError, match=r"IMU2.TimeUS.*drop-out"):
        log = copy.deepcopy(loiter)
        t = log.messages["IMU2"]["TimeUS"]
        t[100:] += 500_000                  # half a second missing after sample 99
        record_from_log(log, slave_imu=1, gaps="error")


@pytest.mark.slow
def test_all_imus_on_a_dataflash_log(tmp_path, capsys):
    """--all-imus reads every IMU message of the log at its rate: each against the
    navigation solution and IMU2 against the primary (the IMU the EKF's primary core
    runs on), in one JSON."""
    from aligner.cli.main import main
    from aligner.io.logs import list_imus

    imus = list_imus(LOITER)
    assert [i["label"] for i in imus] == ["IMU", "IMU2"]
    assert sum(i["primary"] for i in imus) == 1 and all(i["full_rate"] for i in imus)
    out = tmp_path / "all.json"
    assert main(["estimate", "--log", str(LOITER), "--all-imus", "--quiet", "--out", str(out)]) == 0
    capsys.readouterr()
    res = json.loads(out.read_text())
    assert [r["label"] for r in res["imus"]] == ["IMU", "IMU2"]
    other = next(r for r in res["imus"] if not r["primary"])
    assert other["against_primary"]["source"].startswith("aligner imu")


@pytest.mark.slow
def test_the_slave_clip_counter_reaches_the_saturation_screen():
    """The record carries VIBE's clip counter of the slave IMU, on the IMU's time base
    (s since boot), as aligner.records.saturation.detect takes it."""
    rec = read_dataflash(LOITER, slave_imu=1)
    (name, (t_s, count)), = rec.clips["slave"].items()
    assert name == "VIBE.Clip1" and t_s.shape == count.shape
    assert rec.slave.t_s[0] - 1.0 < t_s[0] < rec.slave.t_s[-1]


def test_all_imus_goes_on_past_an_estimate_a_method_refuses(tmp_path, capsys):
    """The 1-s plane log is too short for the differential method against the navigation
    solution, but long enough for the IMU-to-IMU method: the two refused estimates are rows
    "not estimated" with the reason, the relative row has numbers, and the run succeeds."""
    out = tmp_path / "all.json"
    assert main(["estimate", "--log", str(PLANE), "--all-imus", "--quiet", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    res = json.loads(out.read_text())
    nav = [r["against_nav"] for r in res["imus"]]
    assert all(e["note"].startswith("not estimated: ") and "error" in e for e in nav)
    rel = next(r["against_primary"] for r in res["imus"] if not r["primary"])
    assert "error" not in rel and all(np.isfinite(rel["bias_gyro_radps"]))
    assert table.count("not estimated") == 2
    assert res["stand_out"] == []     # refused rows are compared with nothing


def test_all_imus_refuses_a_log_of_which_nothing_can_be_estimated(tmp_path, capsys):
    """copter_4.6's 0.4 s: no estimate at all, so the log is refused with the first reason,
    placed by sample (a binary log has no lines), and no output is written."""
    out = tmp_path / "all.json"
    assert main(["estimate", "--log", str(DATA / "copter_4.6_xkf_0.4s.bin"), "--all-imus", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "copter_4.6_xkf_0.4s.bin" in err and "line " not in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.slow
def test_estimate_log_is_the_command_lines_answer(tmp_path, capsys):
    """aligner.estimate_log(path) reads, screens and estimates as `aligner estimate --log`
    does: the same biases and sigmas to the last bit, the same notes and left-out spans."""
    import aligner

    out = tmp_path / "r.json"
    assert main(["estimate", "--log", str(LOITER), "--slave-imu", "1", "--quiet", "--out", str(out)]) == 0
    capsys.readouterr()
    cli = json.loads(out.read_text())
    res = aligner.estimate_log(LOITER, slave_imu=1)
    res.save_json(tmp_path / "api.json")
    api = json.loads((tmp_path / "api.json").read_text())
    for d in (api, cli):
        d.pop("provenance", None)     # which interface ran it, and when
    assert api == cli
    # a setting goes to the method, a reader option to the reader
    with pytest.raises(ValueError, match="no_such_setting"):
        aligner.estimate_log(LOITER, no_such_setting=1)
