"""ROS bags: ENU/FLU -> NED/FRD written down and tested; a simulated record written with
rosbags' own writer (ROS 2 sqlite3 and MCAP, ROS 1) reads back to the CSV's estimates."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aligner import estimate
from aligner.core.errors import InputError
from aligner.io.csv_files import load_imu, load_master
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.io.rosbag import (
    D_FLU_FRD,
    enu_to_geodetic,
    geodetic_to_enu,
    ned_to_ros_quaternion,
    read_bag,
    ros_to_ned_attitude,
    write_bag,
)
from aligner.sim.simulator import simulate

EPS = np.finfo(float).eps
FORMATS = ("ros2-sqlite3", "ros2-mcap", "ros1")


def _q(rot: Rotation) -> np.ndarray:
    return rot.as_quat()[None, :]


def test_orientation_enu_flu_to_ned_frd():
    # identity in ROS: body x (forward) along east, level -> NED yaw +90 deg
    np.testing.assert_allclose(ros_to_ned_attitude([[0, 0, 0, 1]]), [[0, 0, np.pi / 2]], atol=1e-15)
    # ROS yaw +90 deg about up: forward along north -> NED yaw 0
    np.testing.assert_allclose(ros_to_ned_attitude(_q(Rotation.from_euler("z", 90, degrees=True))),
                               [[0, 0, 0]], atol=1e-15)
    # nose up by 10 deg in FLU is a rotation of -10 deg about y (left): NED pitch +10 deg
    rpy = ros_to_ned_attitude(_q(Rotation.from_euler("y", -10, degrees=True)))
    np.testing.assert_allclose(rpy, [[0, np.deg2rad(10), np.pi / 2]], atol=1e-15)
    # right wing down in FRD is +roll; in FLU the left (y) wing goes up: +rotation about x
    rpy = ros_to_ned_attitude(_q(Rotation.from_euler("x", 20, degrees=True)))
    np.testing.assert_allclose(rpy, [[np.deg2rad(20), 0, np.pi / 2]], atol=1e-15)
    # round trip (two conversions, a few ulp)
    r = np.array([[0.3, -0.2, 2.5], [-1.0, 0.7, -3.0]])
    np.testing.assert_allclose(ros_to_ned_attitude(ned_to_ros_quaternion(r)), r, atol=8 * EPS * np.pi)


def test_imu_and_velocity_flu_to_frd():
    # at rest, level: REP 145 specific force +g up in FLU; in FRD it points along -z
    np.testing.assert_array_equal(np.array([0.0, 0.0, 9.81]) @ D_FLU_FRD, [0.0, 0.0, -9.81])
    # turning left (counter-clockwise seen from above) is +z in FLU, -z (negative yaw rate) in FRD
    np.testing.assert_array_equal(np.array([0.0, 0.0, 0.1]) @ D_FLU_FRD, [0.0, 0.0, -0.1])


def test_enu_position_round_trip_and_direction():
    origin = (35.7, 51.4, 1000.0)
    lat, lon, h = enu_to_geodetic(np.array([[100.0, 200.0, 5.0]]), origin)
    assert lat[0] > np.deg2rad(35.7) and lon[0] > np.deg2rad(51.4) and h[0] == 1005.0  # north, east, up
    # back through lat - lat0: the latitude (~1 rad) carries 1 ulp, 2.2e-16 rad = 1.4e-9 m
    np.testing.assert_allclose(geodetic_to_enu(lat, lon, h, origin), [[100.0, 200.0, 5.0]], rtol=0,
                               atol=4 * EPS * 6.4e6)


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=12, seed=5)
    write_master_csv(d / "master.csv", sim.master)
    write_imu_csv(d / "slave.csv", sim.slave)
    origin = (float(np.rad2deg(sim.master.nav.lat_rad[0])), float(np.rad2deg(sim.master.nav.lon_rad[0])), 1000.0)
    bags = {}
    for fmt in FORMATS:
        p = d / (f"rec_{fmt}" + (".bag" if fmt == "ros1" else ""))
        # stamps since the Unix epoch, as a robot writes them
        write_bag(p, sim.master, sim.slave, origin=origin, fmt=fmt, zero_ns=1_797_292_800 * 10**9)
        bags[fmt] = p
    return d, sim, origin, bags


@pytest.mark.slow
@pytest.mark.parametrize("fmt", FORMATS)
def test_imu_to_imu_round_trip_equals_csv(record, fmt):
    d, sim, origin, bags = record
    rec = read_bag(bags[fmt], "/slave/imu", master_topic="/master/imu")
    master, slave = load_master(d / "master.csv"), load_imu(d / "slave.csv")
    # the IMU samples cross FLU <-> FRD by sign flips only: exact
    np.testing.assert_array_equal(rec.slave.f_b_mps2, slave.f_b_mps2)
    np.testing.assert_array_equal(rec.master.imu.w_ib_b_radps, master.imu.w_ib_b_radps)
    # time: (stamp - zero) * 1e-9 against k / 100: one rounding of a 12-s value
    np.testing.assert_allclose(rec.slave.t_s, slave.t_s, rtol=0, atol=2 * EPS * 12)
    ref = estimate(master, slave, method="imu")
    got = estimate(rec.master, rec.slave, method="imu")
    np.testing.assert_allclose(got.bias_gyro_radps, ref.bias_gyro_radps, rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.bias_acc_mps2, ref.bias_acc_mps2, rtol=1e-12, atol=0)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", FORMATS)
def test_odometry_round_trip_equals_csv(record, fmt):
    d, sim, origin, bags = record
    rec = read_bag(bags[fmt], "/slave/imu", master_odom="/master/odom", origin=origin)
    master, slave = load_master(d / "master.csv"), load_imu(d / "slave.csv")
    ref = estimate(master, slave, method="differential")
    got = estimate(rec.master, rec.slave, method="differential")
    # The attitude crosses a quaternion and two frame changes: a few ulp of pi, and the
    # body-frame twist a few ulp of |v| <= 60 m/s. The differential method differentiates
    # them over one step h = 0.01 s (module docstring of aligner.estimators.differential), so the
    # biases may differ by 4 eps pi / h rad/s and 4 eps 60 / h m/s^2, a weighted mean of
    # per-epoch errors bounded so.
    h = 0.01
    np.testing.assert_allclose(got.bias_gyro_radps, ref.bias_gyro_radps, rtol=0, atol=4 * EPS * np.pi / h)
    np.testing.assert_allclose(got.bias_acc_mps2, ref.bias_acc_mps2, rtol=0, atol=4 * EPS * 60 / h)
    # the estimates are the biases (far above those tolerances)
    np.testing.assert_allclose(ref.bias_gyro_radps, sim.truth.bias_gyro_radps, rtol=0.05)


@pytest.mark.slow
def test_ros2_storage_file_stands_for_its_bag(record):
    d, sim, origin, bags = record
    (mcap,) = bags["ros2-mcap"].glob("*.mcap")
    a = read_bag(mcap, "/slave/imu", master_topic="/master/imu")
    b = read_bag(bags["ros2-mcap"], "/slave/imu", master_topic="/master/imu")
    np.testing.assert_array_equal(a.slave.w_ib_b_radps, b.slave.w_ib_b_radps)


def test_pose_twist_master_equals_odometry(record):
    d, sim, origin, bags = record
    odom = read_bag(bags["ros2-mcap"], "/slave/imu", master_odom="/master/odom", origin=origin).master.nav
    pt = read_bag(bags["ros2-mcap"], "/slave/imu", master_pose="/master/pose", master_twist="/master/twist",
                  origin=origin).master.nav
    # the same numbers through the same mapping: identical
    for a, b in ((odom.t_s, pt.t_s), (odom.rpy_rad, pt.rpy_rad), (odom.v_ned_mps, pt.v_ned_mps),
                 (odom.lat_rad, pt.lat_rad), (odom.h_m, pt.h_m)):
        np.testing.assert_array_equal(a, b)


def test_world_twist_is_enu():
    # a world-frame (ENU) twist east 3, north 4, up 1 m/s is NED (4, 3, -1), whatever the attitude
    from types import SimpleNamespace as NS

    from aligner.io.rosbag import nav_from_pose_twist

    def stamp(k):
        return NS(sec=k, nanosec=0)

    poses = [(k * 10**9, NS(header=NS(stamp=stamp(k)), pose=NS(position=NS(x=0.0, y=0.0, z=0.0),
                                                             orientation=NS(x=0.0, y=0.0, z=0.6, w=0.8))))
             for k in range(3)]
    twists = [(k * 10**9, NS(header=NS(stamp=stamp(k)), twist=NS(linear=NS(x=3.0, y=4.0, z=1.0))))
              for k in range(3)]
    nav = nav_from_pose_twist(poses, twists, 0, (10.0, 20.0, 0.0), twist_frame="world")
    np.testing.assert_array_equal(nav.v_ned_mps, [[4.0, 3.0, -1.0]] * 3)


def test_bag_errors_name_bag_and_topic(record):
    d, sim, origin, bags = record
    with pytest.raises(InputError, match=r"rec_ros1.bag: topic '/nope'.*no such topic"):
        read_bag(bags["ros1"], "/nope", master_topic="/master/imu")
    with pytest.raises(InputError, match=r"'/master/odom'.*is nav_msgs/msg/Odometry, expected sensor_msgs/msg/Imu"):
        read_bag(bags["ros1"], "/slave/imu", master_topic="/master/odom")
    with pytest.raises(ValueError, match="origin"):
        read_bag(bags["ros1"], "/slave/imu", master_odom="/master/odom")
    junk = d / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(InputError, match=r"junk.bag: not a readable ROS bag"):
        read_bag(junk, "/slave/imu", master_topic="/master/imu")
