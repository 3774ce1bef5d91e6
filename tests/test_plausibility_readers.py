"""What each reader used to take wrongly, now refused in the user's words (the file, the
key, topic or field, the cause): column maps, the run configuration, ULog, ROS bags."""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from aligner.cli.config import load_config
from aligner.cli.main import main
from aligner.core.errors import InputError
from aligner.io.column_map import load_map, read_csv_columns, read_pair
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.io.rosbag import nav_from_imu_orientation, read_bag, write_bag
from aligner.io.ulog import (
    MAX_SPAN_S,
    UlogFileWarning,
    imu_from_sensor_combined,
    imu_from_sensor_gyro_accel,
    nav_from_ulog_topics,
    read_ulog,
    truncation,
)
from aligner.sim.simulator import simulate

MAP = """
[slave]
time  = { column = "t", unit = "s" }
accel = { columns = { x = "ax", y = "ay", z = "az" }, unit = "m/s^2", axes = { x = "-y", y = "x", z = "z" } }
gyro  = { columns = { x = "gx", y = "gy", z = "gz" }, unit = "rad/s", axes = { x = "-y", y = "x", z = "z" } }

[master]
time     = { column = "t", unit = "s" }
attitude = { columns = { roll = "r", pitch = "p", yaw = "y" }, unit = "rad" }
velocity = { columns = { north = "vn", east = "ve", down = "vd" }, unit = "m/s" }
position = { columns = { lat = "lat", lon = "lon", h = "h" }, angle_unit = "rad", height_unit = "m" }
"""

ULOG = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ulog" / "sample.ulg"
EVENTS = ULOG.parent / "sample_px4_events.ulg"        # SITL, 31 s, a valid local position
needs_logs = pytest.mark.skipif(not ULOG.exists(), reason=f"PX4 sample log not found at {ULOG}")


def _map_error(tmp_path, text) -> InputError:
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        load_map(p)
    assert str(exc.value).startswith(str(p)), exc.value
    return exc.value


# --- column maps ------------------------------------------------------------------------------
def test_the_example_map_is_accepted(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(MAP)
    assert load_map(p)["slave"]["accel"]["axes"]["x"] == "-y"


@pytest.mark.parametrize("spec", ["+-y", "--y", "-+y", "y-", "yy", "1"])
def test_an_axis_with_two_signs_or_no_axis_is_refused(tmp_path, spec):
    exc = _map_error(tmp_path, MAP.replace('axes = { x = "-y"', f'axes = {{ x = "{spec}"', 1))
    assert exc.column == "slave.accel.axes.x" and exc.kind == "key"


def test_a_mirror_mapping_is_refused(tmp_path):
    # x = y, y = x, z = z swaps two axes without a sign: determinant -1
    exc = _map_error(tmp_path, MAP.replace('x = "-y", y = "x", z = "z" } }\ngyro', 'x = "y", y = "x", z = "z" } }\ngyro'))
    assert exc.column == "slave.accel.axes" and "mirror" in exc.detail
    exc = _map_error(tmp_path, MAP.replace('axes = { x = "-y", y = "x", z = "z" } }\n\n[master]',
                                           'axes = { x = "-y", y = "x", z = "-z" } }\n\n[master]'))
    assert exc.column == "slave.gyro.axes" and "determinant -1" in exc.detail


def test_two_axes_from_one_column_are_refused(tmp_path):
    exc = _map_error(tmp_path, MAP.replace('y = "ay"', 'y = "ax"'))
    assert exc.column == "slave.accel.columns.y" and "'ax'" in exc.detail and "slave.accel.columns.x" in exc.detail
    exc = _map_error(tmp_path, MAP.replace('gx', 'ax'))         # across accelerometer and gyro
    assert exc.column.startswith("slave.") and "'ax'" in exc.detail


@pytest.mark.parametrize("wrong,right,table", [("height_unit", "heightunit", "master.position"),
                                               ("axes", "axis", "slave.accel"),
                                               ("origin", "orgin", "slave.time")])
def test_misspelt_keys_are_refused_with_the_near_name(tmp_path, wrong, right, table):
    text = MAP.replace(f'{wrong} =', f'{right} =', 1) if wrong != "origin" else MAP.replace(
        'unit = "s" }', 'unit = "s", orgin = "relative" }', 1)
    exc = _map_error(tmp_path, text)
    assert exc.column == f"{table}.{right}" and f"did you mean {wrong!r}" in exc.detail


def test_unknown_keys_inside_map_tables_are_refused(tmp_path):
    exc = _map_error(tmp_path, MAP.replace('z = "z" } }\ngyro', 'z = "z", w = "x" } }\ngyro'))
    assert exc.column == "slave.accel.axes.w"
    exc = _map_error(tmp_path, MAP.replace('unit = "rad" }', 'unit = "rad", scale = 2 }'))
    assert exc.column == "master.attitude.scale"


@pytest.mark.parametrize("samples", ['"mean"', "5", '["instant"]'])
def test_a_samples_value_that_is_none_of_the_three_is_refused_naming_the_key(tmp_path, samples):
    # found by the column-map fuzzer: it was refused only when the CSV was read, without the map or the key
    err = _map_error(tmp_path, MAP.replace("[slave]\n", f"[slave]\nsamples = {samples}\n", 1))
    assert err.column == "slave.samples" and "instant, mean-prev, mean-next" in str(err), err


@pytest.mark.parametrize("columns", ["5", '"vn"', "[1, 2]"])
def test_velocity_columns_that_are_no_table_are_refused_naming_the_key(tmp_path, columns):
    # found by the column-map fuzzer: `columns = 5` gave TypeError: 'int' object is not iterable
    text = MAP.replace('velocity = { columns = { north = "vn", east = "ve", down = "vd" }',
                       f"velocity = {{ columns = {columns}")
    err = _map_error(tmp_path, text)
    assert err.column == "master.velocity.columns" and "needs a table of north, east and down" in str(err), err


@pytest.mark.parametrize("zero", ["inf", "nan", '"12"', "true"])
def test_a_time_zero_that_is_no_finite_number_is_refused(tmp_path, zero):
    text = MAP.replace('time     = { column = "t", unit = "s" }',
                       f'time     = {{ column = "t", unit = "s", origin = "epoch", zero = {zero} }}')
    exc = _map_error(tmp_path, text)
    assert exc.column == "master.time.zero"


def test_epoch_origin_from_a_master_time_that_is_not_finite(tmp_path):
    (tmp_path / "m.toml").write_text(MAP.replace('time     = { column = "t", unit = "s" }',
                                                 'time     = { column = "t", unit = "s", origin = "epoch" }'))
    (tmp_path / "master.csv").write_text("t,r,p,y,vn,ve,vd,lat,lon,h\nnan,0,0,0,0,0,0,0.8,0.1,10\n"
                                         "1,0,0,0,0,0,0,0.8,0.1,10\n")
    (tmp_path / "slave.csv").write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,-9.8,0,0,0\n1,0,0,-9.8,0,0,0\n")
    with pytest.raises(InputError, match=r"master.csv: column 't', line 2: time nan is not finite"):
        read_pair(tmp_path / "master.csv", tmp_path / "slave.csv", tmp_path / "m.toml")


def test_a_csv_that_is_no_text_names_the_file_and_line(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"t,ax\n0,1\n\x80\x81,2\n")
    with pytest.raises(InputError, match=r"bin.csv: line 3: not a text file \(UTF-8\): byte 0x80"):
        read_csv_columns(p)
    m = tmp_path / "bin.toml"
    m.write_bytes(b"[slave]\n\x80 = 1\n")
    with pytest.raises(InputError, match=r"bin.toml: not a text file"):
        load_map(m)


# --- the run configuration --------------------------------------------------------------------
@pytest.mark.parametrize("line,key", [("out = 5", "out"), ("slave = [1, 2]", "slave"), ("quiet = 1", "quiet"),
                                      ("log = true", "log"), ('series_step_s = "x"', "series_step_s"),
                                      ('imu_samples = "average"', "imu_samples"), ("slave_imu = 1.5", "slave_imu")])
def test_config_values_of_the_wrong_kind_name_their_key(tmp_path, capsys, line, key):
    run = tmp_path / "run.toml"
    run.write_text(line + "\n")
    assert main(["estimate", "--config", str(run), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"run.toml: key '{key}'" in err and "Traceback" not in err, err


def test_config_value_kinds_that_are_right_pass(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text('out = "r.json"\nset = ["max_gap_s=0.2"]\nforce = true\nseries_step_s = 1\n')
    opts, _ = load_config(run, {"out": None, "set": [], "force": False, "series_step_s": None}, ("out",))
    assert opts["out"] == str(tmp_path / "r.json") and opts["set"] == ["max_gap_s=0.2"]


# --- ULog -------------------------------------------------------------------------------------
def _lpos(n, step_us=100_000, **over):
    d = {"timestamp_sample": (np.arange(n) * step_us).astype(np.uint64), "x": np.linspace(0, 10, n),
         "y": np.zeros(n), "z": np.full(n, -20.0), "vx": np.full(n, 10 / ((n - 1) * step_us * 1e-6)),
         "vy": np.zeros(n), "vz": np.zeros(n), "ref_lat": np.full(n, 47.0), "ref_lon": np.full(n, 8.0),
         "ref_alt": np.full(n, 400.0), "xy_valid": np.ones(n, np.int8), "v_xy_valid": np.ones(n, np.int8),
         "xy_global": np.ones(n, np.int8)}
    d.update(over)
    return d


def _att(m, step_us=50_000):
    return {"timestamp_sample": (np.arange(m) * step_us).astype(np.uint64),
            "q[0]": np.ones(m), "q[1]": np.zeros(m), "q[2]": np.zeros(m), "q[3]": np.zeros(m)}


def test_ulog_nan_velocity_inside_the_valid_stretch_is_refused():
    lp = _lpos(40)
    lp["vx"][17] = np.nan
    with pytest.raises(InputError, match=r"field 'vehicle_local_position.vx'.*sample 17.*not finite"):
        nav_from_ulog_topics(_att(80), lp, 0, path="x.ulg")


def test_ulog_nan_reference_latitude_with_a_valid_horizontal_reference_is_refused():
    with pytest.raises(InputError, match=r"x.ulg: field 'vehicle_local_position.ref_lat'.*--nav global"):
        nav_from_ulog_topics(_att(80), _lpos(40, ref_lat=np.full(40, np.nan)), 0, path="x.ulg")
    # without a valid horizontal reference the latitude is unknown anyway: said in the notes
    notes = {}
    flags = {k: np.zeros(40, np.int8) for k in ("xy_valid", "v_xy_valid", "xy_global")}
    nav_from_ulog_topics(_att(80), _lpos(40, ref_lat=np.full(40, np.nan), **flags), 0, notes=notes)
    assert "latitude taken as 0" in notes["position_note"]


def test_ulog_zero_quaternion_is_refused_with_its_sample():
    att = _att(80)
    for i in range(4):
        att[f"q[{i}]"][30] = 0.0
    with pytest.raises(InputError, match=r"x.ulg: field 'vehicle_attitude.q'.*sample 30.*norm 0"):
        nav_from_ulog_topics(att, _lpos(40), 0, path="x.ulg")


def test_ulog_local_position_gap_is_no_spline_the_master_keeps_the_gap():
    # 40 local positions at 10 Hz with 2 s missing in the middle; the attitude at 20 Hz
    # throughout: the attitude epochs inside the position's gap are left out (a gap the
    # estimate splits at), none invented from the spline
    lp = _lpos(60)
    keep = np.ones(60, bool)
    keep[20:40] = False
    lp = {k: v[keep] for k, v in lp.items()}
    notes = {}
    nav = nav_from_ulog_topics(_att(120), lp, 0, notes=notes)
    assert np.diff(nav.t_s).max() == pytest.approx(2.1, abs=1e-9)
    assert notes["master_epochs_in_reference_gaps"] == 41


def test_ulog_accelerometer_gap_is_not_interpolated_over():
    n = 2000
    tg = (np.arange(n) * 4000).astype(np.uint64)                 # 250 Hz, 8 s
    gyro = {"timestamp_sample": tg, "x": np.zeros(n), "y": np.zeros(n), "z": np.zeros(n), "device_id": np.ones(n)}
    ka = np.flatnonzero((np.arange(n) < 500) | (np.arange(n) >= 1750))  # 5 s without the accelerometer
    accel = {"timestamp_sample": tg[ka], "x": np.zeros(ka.size), "y": np.zeros(ka.size),
             "z": np.full(ka.size, -9.8), "device_id": np.ones(ka.size)}
    imu = imu_from_sensor_gyro_accel(gyro, accel, 0)
    # the gap stays (from the gyro sample before it to the one after), for the estimate to split
    assert np.diff(imu.t_s).max() == pytest.approx(5.004, abs=1e-9)
    assert imu.t_s.size == ka.size


@pytest.mark.parametrize("last_us", [2**63, 2**62, 10_000 + int(MAX_SPAN_S * 1e6) + 4000])
def test_ulog_absurd_last_stamp_is_refused_before_anything_is_sized(last_us):
    n = 50
    t = np.arange(n, dtype=np.uint64) * np.uint64(4000) + np.uint64(10_000)
    t[-1] = np.uint64(last_us)
    d = {"timestamp": t, "accelerometer_timestamp_relative": np.zeros(n, np.int32)}
    for i in range(3):
        d[f"gyro_rad[{i}]"] = np.zeros(n, np.float32)
        d[f"accelerometer_m_s2[{i}]"] = np.full(n, -9.8 if i == 2 else 0.0, np.float32)
    with pytest.raises(InputError, match=r"x.ulg: field 'sensor_combined.timestamp'.*span.*corrupt time stamp"):
        imu_from_sensor_combined(d, 10_000, path="x.ulg")


@needs_logs
def test_ulog_cut_off_is_said_in_the_notes_and_warned(tmp_path):
    assert truncation(ULOG) is None
    data = ULOG.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: 2 * len(data) // 3 + 7])
    assert "cut off" in truncation(cut)
    with pytest.warns(UlogFileWarning, match=r"cut.ulg: the file ends inside a message"):
        rec = read_ulog(cut)
    assert any("cut off" in w for w in rec.notes["file_warnings"])


def _estimate_err(capsys, *argv) -> tuple[int, str]:
    rc = main(["estimate", *map(str, argv), "--quiet"])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return rc, err


@needs_logs
def test_ulog_file_with_a_nan_gyro_names_the_sample_as_pyulog_indexes_it_and_its_time(tmp_path, capsys):
    from log_mutations import ulog_mutate
    from pyulog import ULog

    bad = ulog_mutate(EVENTS, tmp_path / "gnan.ulg", "sensor_combined", set={("gyro_rad[2]", 3000): math.nan})
    rc, err = _estimate_err(capsys, "--log", bad)
    u = ULog(str(EVENTS), message_name_filter_list=["sensor_combined"])
    t_s = (int(u.get_dataset("sensor_combined").data["timestamp"][3000]) - u.start_timestamp) * 1e-6
    assert rc == 2 and (f"gnan.ulg:sensor_combined: field 'sensor_combined.gyro_rad[2]', sample 3000 "
                        f"(t = {t_s:.6g} s): value nan is not finite") in err, err


@pytest.mark.slow
@needs_logs
def test_ulog_cut_off_is_warned_once_on_the_command_line(tmp_path, capsys):
    data = EVENTS.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(0.6 * len(data)) + 5])
    rc, err = _estimate_err(capsys, "--log", cut)
    assert rc == 0 and err.count("cut.ulg: the file ends inside a message") == 1, err


# --- ROS bags ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bag_record(tmp_path_factory):
    d = tmp_path_factory.mktemp("bagbad")
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=4, seed=5)
    origin = (float(np.rad2deg(sim.master.nav.lat_rad[0])), float(np.rad2deg(sim.master.nav.lon_rad[0])), 1000.0)
    write_bag(d / "rec.bag", sim.master, sim.slave, origin=origin, fmt="ros1")
    return d, sim, origin


def _imu_bag(path, stamps_ns):
    """A ROS 1 bag of two sensor_msgs/Imu topics, /a and /b, recorded at bag times 1 ms
    apart and carrying the header stamps `stamps_ns` (in the bag's order)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    v = T["geometry_msgs/msg/Vector3"]
    with Writer(path) as w:
        for topic in ("/a", "/b"):
            conn = w.add_connection(topic, "sensor_msgs/msg/Imu", typestore=ts)
            for k, ns in enumerate(stamps_ns):
                head = T["std_msgs/msg/Header"](seq=k, stamp=T["builtin_interfaces/msg/Time"](
                    sec=ns // 10**9, nanosec=ns % 10**9), frame_id="imu")
                msg = T["sensor_msgs/msg/Imu"](
                    header=head, orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.zeros(9), angular_velocity=v(x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=np.zeros(9), linear_acceleration=v(x=0.0, y=0.0, z=9.8),
                    linear_acceleration_covariance=np.zeros(9))
                w.write(conn, 10**9 + k * 10**6, ts.serialize_ros1(msg, "sensor_msgs/msg/Imu"))


def test_bag_header_stamps_going_back_are_refused(tmp_path):
    stamps = [10**9 + k * 10**7 for k in range(20)]
    _imu_bag(tmp_path / "ok.bag", stamps)
    read_bag(tmp_path / "ok.bag", "/a", master_topic="/b")
    stamps[7], stamps[8] = stamps[8], stamps[7]          # recorded in order, stamped out of order
    _imu_bag(tmp_path / "back.bag", stamps)
    with pytest.raises(InputError, match=r"back.bag: field '/a header.stamp'.*message 8.*goes back"):
        read_bag(tmp_path / "back.bag", "/a", master_topic="/b")


def test_bag_file_stamped_out_of_order_is_refused_on_the_command_line(bag_record, tmp_path, capsys):
    # recorded in order (the bag's record times), two header stamps swapped
    from log_mutations import bag_restamp

    d, sim, origin = bag_record
    t_ns = np.round(sim.slave.t_s * 1e9).astype(np.int64)
    back = bag_restamp(d / "rec.bag", tmp_path / "back.bag", "/slave/imu", {100: t_ns[101], 101: t_ns[100]})
    rc, err = _estimate_err(capsys, "--log", back, "--slave-topic", "/slave/imu", "--master-odom", "/master/odom",
                            "--origin", ",".join(map(repr, origin)))
    assert rc == 2 and "back.bag: field '/slave/imu header.stamp': message 101" in err and "goes back" in err, err


def test_bag_same_topic_for_slave_and_master_is_refused(bag_record, capsys):
    d, _, _ = bag_record
    rc = main(["estimate", "--log", str(d / "rec.bag"), "--slave-topic", "/slave/imu", "--master-topic",
               "/slave/imu", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "topic '/slave/imu'" in err and "--slave-topic" in err and "--master-topic" in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("origin", ["95,8,400", "47,8,1e7", "47,1000,0", "nan,8,0"])
def test_bag_origin_that_is_no_place_is_refused(bag_record, capsys, origin):
    d, _, _ = bag_record
    rc = main(["estimate", "--log", str(d / "rec.bag"), "--slave-topic", "/slave/imu", "--master-odom",
               "/master/odom", "--origin", origin, "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "--origin" in err and "Traceback" not in err, err


def test_bag_zero_orientation_names_the_topic_field():
    def msg(q):
        return SimpleNamespace(orientation=SimpleNamespace(x=q[0], y=q[1], z=q[2], w=q[3]))

    msgs = [(k * 10**7, msg((0.0, 0.0, 0.0, 1.0) if k != 3 else (0.0, 0.0, 0.0, 0.0))) for k in range(6)]
    with pytest.raises(InputError, match=r"b.bag: field '/m/imu orientation'.*message 3.*norm 0"):
        nav_from_imu_orientation(msgs, 0, (47.0, 8.0, 0.0), "b.bag:/m/imu")
    msgs[3] = (3 * 10**7, msg((math.nan, 0.0, 0.0, 1.0)))
    with pytest.raises(InputError, match=r"message 3"):
        nav_from_imu_orientation(msgs, 0, (47.0, 8.0, 0.0), "b.bag:/m/imu")


def test_csv_and_bag_agree_on_a_sound_record(bag_record, tmp_path):
    # the checks above leave a sound bag alone
    d, sim, origin = bag_record
    rec = read_bag(d / "rec.bag", "/slave/imu", master_odom="/master/odom", origin=origin)
    write_master_csv(tmp_path / "m.csv", sim.master)
    write_imu_csv(tmp_path / "s.csv", sim.slave)
    np.testing.assert_allclose(rec.slave.t_s, sim.slave.t_s, atol=1e-9)


def test_bag_twist_gap_is_no_spline_the_master_keeps_the_gap():
    from aligner.io.rosbag import nav_from_pose_twist

    def v3(x, y, z):
        return SimpleNamespace(x=x, y=y, z=z)

    poses = [(k * 10**8, SimpleNamespace(pose=SimpleNamespace(orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0),
                                                              position=v3(0.0, 0.0, 0.0)))) for k in range(41)]
    twists = [(k * 10**8 + 5 * 10**7, SimpleNamespace(twist=SimpleNamespace(linear=v3(1.0, 0.0, 0.0))))
              for k in range(40) if not 10 <= k < 30]      # 2 s without a twist
    nav = nav_from_pose_twist(poses, twists, 0, (47.0, 8.0, 0.0))
    # the twist has none from 0.95 to 3.05 s: the poses at 1.0 .. 3.0 s are left out, 0.9 to 3.1 s stays a gap
    assert np.diff(nav.t_s).max() == pytest.approx(2.2, abs=1e-9)
