"""ROS 1 and ROS 2 bags (read and written with rosbags) to and from MasterData / ImuData.

ROS conventions (REP 103, REP 145) and how they map to aligner's:
- body frame FLU (x forward, y left, z up) -> FRD (x forward, y right, z down):
  v_FRD = D v_FLU with D = diag(1, -1, -1).
- world frame ENU (x east, y north, z up) -> NED: v_NED = P v_ENU with
  P = [[0, 1, 0], [1, 0, 0], [0, 0, -1]].
- orientation: a quaternion (x, y, z, w) rotating FLU body vectors into ENU, C_FLU^ENU;
  aligner's attitude is C_FRD^NED = P C_FLU^ENU D, written as ZYX roll, pitch, yaw.
  D and P are signed permutations: applied to a matrix they only move entries and flip
  signs, so they add no rounding.
- sensor_msgs/Imu: angular_velocity (rad/s) and linear_acceleration (m/s^2, the specific
  force: +9.8 on z at rest in FLU) in the IMU's body frame; aligner negates y and z (exact).
  Sample meaning: ROS says nothing; "instant" unless the caller says otherwise.
- nav_msgs/Odometry: pose in header.frame_id (the world, ENU, metres from an origin),
  twist in child_frame_id (the body, FLU): v_NED = C_FRD^NED D v_FLU.
- geometry_msgs/PoseStamped + TwistStamped: the same pose; the twist in the body frame
  (twist_frame="body", FLU) or the world frame ("world", ENU).
- the world origin: ROS local frames carry no geodetic reference, so the caller gives
  origin = (lat_deg, lon_deg, h_m). Position (e, n, u) m becomes lat = lat0 + n / (R_N +
  h0), lon = lon0 + e / ((R_E + h0) cos lat0), h = h0 + u (R_N, R_E the WGS-84 radii at
  lat0): a tangent-plane map, 1e-7 relative at a few kilometres, which is what an ENU
  odometry frame itself assumes. write_bag uses the exact inverse.
- time: header.stamp (when the sample was taken, int ns), not the bag's receive time.
  t_s = (stamp_ns - zero_ns) * 1e-9 with zero_ns the earliest stamp read, rounded down
  to a whole second, computed in integers (no precision lost on epoch stamps).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ..core import columns as C
from ..core import validate
from ..core.columns import INSTANT
from ..core.data import ImuData, MasterData, NavSolution
from ..core.earth import radii_m
from ..core.errors import InputError, did_you_mean
from .csv_files import LIMITS
from .ulog import bridgeable

#: FLU <-> FRD (its own inverse).
D_FLU_FRD = np.diag([1.0, -1.0, -1.0])
#: ENU -> NED (its own inverse).
P_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
TWIST_FRAMES = ("body", "world")
IMU_TYPE = "sensor_msgs/msg/Imu"
ODOM_TYPE = "nav_msgs/msg/Odometry"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TWIST_TYPE = "geometry_msgs/msg/TwistStamped"
NS_PER_S = 1_000_000_000
#: largest |height| of a bag's origin, m: what aligner.io.csv_files.LIMITS accepts for h_m
MAX_ORIGIN_HEIGHT_M = LIMITS[C.MASTER_POSITION[2]][0]


@dataclass
class BagRecord:
    """What read_bag returns: the master, the slave, and notes for the result's extra."""

    master: MasterData
    slave: ImuData
    notes: dict = field(default_factory=dict)


# --- frames ----------------------------------------------------------------------------------
def ros_to_ned_attitude(q_xyzw) -> np.ndarray:
    """(N, 4) ROS quaternions (x, y, z, w), C_FLU^ENU -> (N, 3) roll, pitch, yaw of C_FRD^NED, rad."""
    c = Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()
    c_ned = P_ENU_NED @ c @ D_FLU_FRD
    return Rotation.from_matrix(c_ned).as_euler("ZYX")[:, ::-1].copy()


def ned_to_ros_quaternion(rpy_rad) -> np.ndarray:
    """Inverse of ros_to_ned_attitude: (N, 3) roll, pitch, yaw -> (N, 4) ROS (x, y, z, w)."""
    c_ned = Rotation.from_euler("ZYX", np.asarray(rpy_rad, dtype=float)[:, ::-1]).as_matrix()
    return Rotation.from_matrix(P_ENU_NED @ c_ned @ D_FLU_FRD).as_quat()


def enu_to_geodetic(enu_m, origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) east, north, up m from origin (lat_deg, lon_deg, h_m) -> lat rad, lon rad, h m."""
    lat0, lon0, h0 = np.deg2rad(origin[0]), np.deg2rad(origin[1]), float(origin[2])
    r_n, r_e = radii_m(np.float64(lat0))
    enu = np.asarray(enu_m, dtype=float)
    return (lat0 + enu[:, 1] / (r_n + h0), lon0 + enu[:, 0] / ((r_e + h0) * np.cos(lat0)), h0 + enu[:, 2])


def geodetic_to_enu(lat_rad, lon_rad, h_m, origin) -> np.ndarray:
    """Inverse of enu_to_geodetic."""
    lat0, lon0, h0 = np.deg2rad(origin[0]), np.deg2rad(origin[1]), float(origin[2])
    r_n, r_e = radii_m(np.float64(lat0))
    return np.column_stack([(np.asarray(lon_rad) - lon0) * ((r_e + h0) * np.cos(lat0)),
                            (np.asarray(lat_rad) - lat0) * (r_n + h0), np.asarray(h_m) - h0])


#: how read_bag's messages name its keywords when the caller gives no option_names
_KEYWORD_SAYS = {"origin": "origin=(lat_deg, lon_deg, h_m)"}


# --- reading -----------------------------------------------------------------------------------
def _xyz(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def _messages(path, topics: dict[str, str]) -> dict[str, list]:
    """{topic: [(stamp_ns, msg), ...]} for the wanted topics, checking their types."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such bag")
    if p.is_file() and p.suffix.lower() in (".db3", ".mcap"):
        p = p.parent  # a ROS 2 bag is its directory (metadata.yaml beside the storage file)
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error classes for unreadable bags
        raise InputError(str(p), None, None, f"not a readable ROS bag: {exc}") from None
    try:
        have = {c.topic: c.msgtype for c in reader.connections}
        for topic, msgtype in topics.items():
            if topic not in have:
                raise InputError(str(p), topic, None, f"no such topic{did_you_mean(topic, have)}; the bag has "
                                 f"{sorted(have)}", kind="topic")
            if have[topic] != msgtype:
                raise InputError(str(p), topic, None, f"is {have[topic]}, expected {msgtype}", kind="topic")
        out: dict[str, list] = {t: [] for t in topics}
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            out[conn.topic].append((_stamp_ns(msg), msg))
    finally:
        reader.close()
    for topic, msgs in out.items():
        # in the bag's order (as recorded): header stamps that go back are refused, as a CSV
        # file's times are, not sorted (a sort would pair samples with the wrong stamps)
        if len(msgs) < 2:
            raise InputError(str(p), topic, None, f"{len(msgs)} message(s); at least 2 are needed", kind="topic")
        st = np.array([m[0] for m in msgs], dtype=np.int64)
        bad = np.flatnonzero(np.diff(st) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            how = "repeats" if st[k] == st[k - 1] else "goes back from"
            raise InputError(str(p), f"{topic} header.stamp", None,
                             f"message {k} (0-based, in the bag's order): header stamp {int(st[k])} ns {how} "
                             f"the one before ({int(st[k - 1])} ns): stamps must increase strictly", kind="field")
    return out


#: |norm - 1| of an orientation quaternion accepted (a float32 unit quaternion is within
#: 1e-7 of 1): a zero or NaN orientation, or a scaled one, is no attitude
QUAT_NORM_TOL = 1e-3


def _quaternions(msgs, get, source: str = "<bag>", field: str = "orientation") -> np.ndarray:
    """(N, 4) x, y, z, w of get(msg) for [(stamp_ns, msg)]; InputError naming the
    topic's field and the message for one that is not a unit quaternion."""
    q = np.array([(o.x, o.y, o.z, o.w) for o in (get(m[1]) for m in msgs)], dtype=float)
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~np.isfinite(norm) | (np.abs(norm - 1.0) > QUAT_NORM_TOL))
    if bad.size:
        path, _, topic = source.rpartition(":") if ":" in source else (source, "", "")
        k = int(bad[0])
        raise InputError(path or source, f"{topic} {field}".strip(), None,
                         f"message {k} (0-based): quaternion (x, y, z, w) = {q[k].tolist()} has norm "
                         f"{norm[k]:.6g}, not 1 (within {QUAT_NORM_TOL:g}): no attitude", kind="field")
    return q


def _seconds(stamps_ns, zero_ns: int) -> np.ndarray:
    return (np.asarray(stamps_ns, dtype=np.int64) - np.int64(zero_ns)) * 1e-9


def topic_names(topic: str, fields: dict) -> dict:
    """aligner.core.data.ImuData / MasterData.names: {aligner column: ("field", "TOPIC field")}."""
    return {c: ("field", f"{topic} {f}") for c, f in fields.items()}


def imu_names(topic: str) -> dict:
    """The names of an IMU read from a sensor_msgs/Imu topic (aligner's y, z are the
    message's negated: FLU to FRD)."""
    fields = {C.TIME: "header.stamp"}
    fields.update({c: f"linear_acceleration.{a}" for c, a in zip(C.IMU_ACCEL, "xyz")})
    fields.update({c: f"angular_velocity.{a}" for c, a in zip(C.IMU_GYRO, "xyz")})
    return topic_names(topic, fields)


def nav_names(pose_topic: str, pose: str, twist_topic: str, twist: str) -> dict:
    """The names of a navigation solution from a pose (orientation, position) and a twist."""
    fields = {C.TIME: (pose_topic, "header.stamp")}
    fields.update({c: (pose_topic, f"{pose}.orientation") for c in C.MASTER_ATTITUDE})
    fields.update({c: (twist_topic, f"{twist}.linear") for c in C.MASTER_VELOCITY})
    fields.update({c: (pose_topic, f"{pose}.position") for c in C.MASTER_POSITION})
    return {c: ("field", f"{t} {f}") for c, (t, f) in fields.items()}


def imu_from_messages(msgs, zero_ns: int, samples: str = INSTANT, source: str = "<bag>",
                      topic: str | None = None) -> ImuData:
    """ImuData (FRD) from [(stamp_ns, sensor_msgs/Imu)] (FLU): y and z negated. topic:
    the topic's name, for messages (ImuData.names)."""
    t = _seconds([m[0] for m in msgs], zero_ns)
    w = np.array([_xyz(m[1].angular_velocity) for m in msgs], dtype=float) @ D_FLU_FRD
    f = np.array([_xyz(m[1].linear_acceleration) for m in msgs], dtype=float) @ D_FLU_FRD
    imu = ImuData(t_s=t, f_b_mps2=f, w_ib_b_radps=w, samples=samples,
                  names={} if topic is None else imu_names(topic))
    imu.source = source
    return imu


def nav_from_odometry(msgs, zero_ns: int, origin, source: str = "<bag>") -> NavSolution:
    """NavSolution from [(stamp_ns, nav_msgs/Odometry)]: pose ENU world, twist FLU body.
    source: "BAG:TOPIC", for messages."""
    t = _seconds([m[0] for m in msgs], zero_ns)
    q = _quaternions(msgs, lambda m: m.pose.pose.orientation, source, "pose.pose.orientation")
    enu = np.array([_xyz(m[1].pose.pose.position) for m in msgs], dtype=float)
    v_flu = np.array([_xyz(m[1].twist.twist.linear) for m in msgs], dtype=float)
    rpy = ros_to_ned_attitude(q)
    c = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    v_ned = np.einsum("nij,nj->ni", c, v_flu @ D_FLU_FRD)
    lat, lon, h = enu_to_geodetic(enu, origin)
    return NavSolution(t_s=t, rpy_rad=rpy, v_ned_mps=v_ned, lat_rad=lat, lon_rad=lon, h_m=h)


def nav_from_pose_twist(poses, twists, zero_ns: int, origin, twist_frame: str = "body",
                        source: str = "<bag>") -> NavSolution:
    """NavSolution at the pose stamps; the twist (body FLU or world ENU) splined to them.
    source: "BAG:POSE_TOPIC", for messages."""
    t = _seconds([m[0] for m in poses], zero_ns)
    q = _quaternions(poses, lambda m: m.pose.orientation, source, "pose.orientation")
    enu = np.array([_xyz(m[1].pose.position) for m in poses], dtype=float)
    tt = _seconds([m[0] for m in twists], zero_ns)
    v = np.array([_xyz(m[1].twist.linear) for m in twists], dtype=float)
    same = tt.shape == t.shape and np.array_equal(tt, t)
    if not same:
        inside = bridgeable(t, tt)      # the twist splined across no gap of its own
        t, q, enu = t[inside], q[inside], enu[inside]
        v = CubicSpline(tt, v, axis=0)(t)
    rpy = ros_to_ned_attitude(q)
    if twist_frame == "body":
        c = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
        v_ned = np.einsum("nij,nj->ni", c, v @ D_FLU_FRD)
    else:
        v_ned = v @ P_ENU_NED.T
    lat, lon, h = enu_to_geodetic(enu, origin)
    return NavSolution(t_s=t, rpy_rad=rpy, v_ned_mps=v_ned, lat_rad=lat, lon_rad=lon, h_m=h)


def nav_from_imu_orientation(msgs, zero_ns: int, origin, source: str = "<bag>") -> NavSolution:
    """A master 'navigation solution' from an IMU's orientation alone (velocity zero,
    position the origin): enough for the IMU-to-IMU method, which uses the IMUs.
    source: "BAG:TOPIC", for messages."""
    t = _seconds([m[0] for m in msgs], zero_ns)
    q = _quaternions(msgs, lambda m: m.orientation, source)
    n = t.size
    lat0, lon0, h0 = np.deg2rad(origin[0]), np.deg2rad(origin[1]), float(origin[2])
    return NavSolution(t_s=t, rpy_rad=ros_to_ned_attitude(q), v_ned_mps=np.zeros((n, 3)),
                       lat_rad=np.full(n, lat0), lon_rad=np.full(n, lon0), h_m=np.full(n, h0))


def read_bag(path, slave_topic: str, *, master_topic: str | None = None, master_odom: str | None = None,
             master_pose: str | None = None, master_twist: str | None = None, twist_frame: str = "body",
             origin=None, samples: str = INSTANT, option_names: dict | None = None) -> BagRecord:
    """Master and slave from a ROS 1 (.bag) or ROS 2 (directory, sqlite3 or MCAP) bag.

    slave_topic: a sensor_msgs/Imu topic. The master is one of: master_topic, another
    sensor_msgs/Imu (the IMU-to-IMU method; its orientation gives the attitude, velocity
    taken as zero); master_odom, a nav_msgs/Odometry; or master_pose + master_twist,
    geometry_msgs/PoseStamped + TwistStamped (twist_frame "body" or "world"). origin:
    (lat_deg, lon_deg, h_m) of the world frame's origin, needed with an odometry or pose
    master (and used for gravity and Earth rate). samples: the IMU sample meaning.
    option_names: {keyword: how the caller's user writes it} for messages (the command
    line: {"origin": "--origin LAT,LON,H", ...}); else the keywords.
    """
    def say(key: str) -> str:
        return (option_names or {}).get(key, _KEYWORD_SAYS.get(key, key))

    if sum(x is not None for x in (master_topic, master_odom, master_pose)) != 1:
        raise ValueError(f"{path}: give exactly one master: {say('master_topic')} (IMU), {say('master_odom')}, or "
                         f"{say('master_pose')} with {say('master_twist')}")
    if (master_pose is None) != (master_twist is None):
        raise ValueError(f"{path}: {say('master_pose')} and {say('master_twist')} go together")
    if twist_frame not in TWIST_FRAMES:
        raise ValueError(f"{say('twist_frame')}: must be one of {TWIST_FRAMES}, got {twist_frame!r}")
    if origin is None:
        if master_topic is None:
            raise ValueError(f"{path}: a bag's odometry or pose carries no geodetic origin: give {say('origin')}")
        origin = (0.0, 0.0, 0.0)
    try:
        origin = tuple(float(x) for x in origin)
    except (TypeError, ValueError):
        origin = ()
    if len(origin) != 3:
        raise ValueError(f"{say('origin')}: expects latitude, longitude deg and height m, got {origin!r}")
    given = [(k, t) for k, t in (("slave_topic", slave_topic), ("master_topic", master_topic),
                                 ("master_odom", master_odom), ("master_pose", master_pose),
                                 ("master_twist", master_twist)) if t is not None]
    for i, (k, t) in enumerate(given):
        for k2, t2 in given[:i]:
            if t == t2:
                raise InputError(str(path), t, None, f"given as {say(k2)} and as {say(k)}: the slave and the "
                                 "master (and a pose and its twist) are different topics", kind="topic")
    lat0, lon0, h0 = origin
    if not (-90.0 < lat0 < 90.0 and -360.0 <= lon0 <= 360.0 and abs(h0) <= MAX_ORIGIN_HEIGHT_M):
        raise ValueError(f"{say('origin')}: latitude {lat0:g} deg, longitude {lon0:g} deg, height {h0:g} m is "
                         f"no place a vehicle is (latitude strictly within +-90 deg, longitude within +-360 deg, "
                         f"|height| <= {MAX_ORIGIN_HEIGHT_M:g} m); is the order LAT,LON,H?")
    topics = {slave_topic: IMU_TYPE}
    if master_topic is not None:
        topics[master_topic] = IMU_TYPE
    elif master_odom is not None:
        topics[master_odom] = ODOM_TYPE
    else:
        topics[master_pose] = POSE_TYPE  # type: ignore[index]  # checked above: one master, a pose with its twist
        topics[master_twist] = TWIST_TYPE  # type: ignore[index]  # checked above: one master, a pose with its twist
    msgs = _messages(path, topics)
    first = min(m[0][0] for m in msgs.values())
    zero_ns = first - first % NS_PER_S
    p = str(path)
    slave = imu_from_messages(msgs[slave_topic], zero_ns, samples, f"{p}:{slave_topic}", slave_topic)
    notes = {"file": p, "slave_topic": slave_topic, "time_zero_ns": int(zero_ns), "origin": list(origin),
             "frames": "FLU body -> FRD, ENU world -> NED"}
    mimu = None
    if master_topic is not None:
        nav = nav_from_imu_orientation(msgs[master_topic], zero_ns, origin, f"{p}:{master_topic}")
        mimu = imu_from_messages(msgs[master_topic], zero_ns, samples, f"{p}:{master_topic}", master_topic)
        names = {c: n for c, n in imu_names(master_topic).items() if c == C.TIME}
        names.update({c: ("field", f"{master_topic} orientation") for c in C.MASTER_ATTITUDE})
        notes["master_topic"] = master_topic
    elif master_odom is not None:
        nav = nav_from_odometry(msgs[master_odom], zero_ns, origin, f"{p}:{master_odom}")
        names = nav_names(master_odom, "pose.pose", master_odom, "twist.twist")
        notes["master_odom"] = master_odom
    else:
        nav = nav_from_pose_twist(msgs[master_pose], msgs[master_twist], zero_ns, origin, twist_frame,  # type: ignore[index]  # checked above: one master, a pose with its twist
                                  f"{p}:{master_pose}")
        names = nav_names(master_pose, "pose", master_twist, "twist")  # type: ignore[arg-type]  # checked above: both given
        notes.update(master_pose=master_pose, master_twist=master_twist, twist_frame=twist_frame)
    src = f"{p}:{master_topic or master_odom or master_pose}"
    nav.source = src  # type: ignore[attr-defined]  # not a field: the label messages read
    master = MasterData(nav=nav, imu=mimu, source=src, names=names)
    validate.check_master(master)      # the one validation layer's ranges, in the topics' field names
    validate.check_imu(slave)
    return BagRecord(master=master, slave=slave, notes=notes)


# --- writing ---------------------------------------------------------------------------------
def write_bag(path, master: MasterData, slave: ImuData, *, origin, fmt: str = "ros2-sqlite3",
              slave_topic: str = "/slave/imu", master_topic: str = "/master/imu",
              master_odom: str = "/master/odom", master_pose: str = "/master/pose",
              master_twist: str = "/master/twist", zero_ns: int = 0) -> None:
    """Write a record as a bag, the exact inverse of read_bag's mapping.

    fmt: "ros2-sqlite3", "ros2-mcap" or "ros1". The slave goes to slave_topic
    (sensor_msgs/Imu); the master's navigation solution to master_odom
    (nav_msgs/Odometry, pose ENU from origin, twist FLU body), the same pose and twist
    to master_pose / master_twist (geometry_msgs/PoseStamped, TwistStamped, body frame)
    and, if it has its IMU, that
    IMU to master_topic (sensor_msgs/Imu, orientation from the navigation solution at the
    same epochs). Stamps: zero_ns + round(t_s * 1e9).
    """
    from rosbags.typesys import Stores, get_typestore

    fmts = ("ros2-sqlite3", "ros2-mcap", "ros1")
    if fmt not in fmts:
        raise ValueError(f"fmt must be one of {fmts}, got {fmt!r}")
    ros1 = fmt == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Vector3, Quaternion, Point = (T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Vector3"],
                                        T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"])

    def header(ns: int, frame: str):
        stamp = Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(v):
        return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def imu_msgs(imu: ImuData, quats):
        w = np.asarray(imu.w_ib_b_radps) @ D_FLU_FRD
        f = np.asarray(imu.f_b_mps2) @ D_FLU_FRD
        cov = np.zeros(9)
        for k in range(len(imu.t_s)):
            ns = zero_ns + int(round(float(imu.t_s[k]) * 1e9))
            q = quats[k] if quats is not None else (0.0, 0.0, 0.0, 1.0)
            yield ns, T[IMU_TYPE](header=header(ns, "imu"), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                                  orientation_covariance=cov.copy(), angular_velocity=vec(w[k]),
                                  angular_velocity_covariance=cov.copy(), linear_acceleration=vec(f[k]),
                                  linear_acceleration_covariance=cov.copy())

    nav = master.nav
    quats = ned_to_ros_quaternion(nav.rpy_rad)
    enu = geodetic_to_enu(nav.lat_rad, nav.lon_rad, nav.h_m, origin)
    c = Rotation.from_euler("ZYX", np.asarray(nav.rpy_rad)[:, ::-1]).as_matrix()
    v_flu = np.einsum("nji,nj->ni", c, np.asarray(nav.v_ned_mps)) @ D_FLU_FRD
    cov36 = np.zeros(36)

    def odom_msgs():
        Odom, PWC, TWC = T[ODOM_TYPE], T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/TwistWithCovariance"]
        Pose, Twist = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Twist"]
        for k in range(len(nav.t_s)):
            ns = zero_ns + int(round(float(nav.t_s[k]) * 1e9))
            q = quats[k]
            pose = Pose(position=Point(x=float(enu[k, 0]), y=float(enu[k, 1]), z=float(enu[k, 2])),
                        orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
            twist = Twist(linear=vec(v_flu[k]), angular=vec((0.0, 0.0, 0.0)))
            yield ns, Odom(header=header(ns, "map"), child_frame_id="base_link",
                           pose=PWC(pose=pose, covariance=cov36.copy()), twist=TWC(twist=twist, covariance=cov36.copy()))

    def pose_msgs():
        Pose = T["geometry_msgs/msg/Pose"]
        for k in range(len(nav.t_s)):
            ns = zero_ns + int(round(float(nav.t_s[k]) * 1e9))
            q = quats[k]
            yield ns, T[POSE_TYPE](header=header(ns, "map"), pose=Pose(
                position=Point(x=float(enu[k, 0]), y=float(enu[k, 1]), z=float(enu[k, 2])),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))

    def twist_msgs():
        Twist = T["geometry_msgs/msg/Twist"]
        for k in range(len(nav.t_s)):
            ns = zero_ns + int(round(float(nav.t_s[k]) * 1e9))
            yield ns, T[TWIST_TYPE](header=header(ns, "base_link"),
                                    twist=Twist(linear=vec(v_flu[k]), angular=vec((0.0, 0.0, 0.0))))

    streams = [(slave_topic, IMU_TYPE, imu_msgs(slave, None)), (master_odom, ODOM_TYPE, odom_msgs()),
               (master_pose, POSE_TYPE, pose_msgs()), (master_twist, TWIST_TYPE, twist_msgs())]
    if master.imu is not None:
        if not np.array_equal(master.imu.t_s, nav.t_s):
            raise ValueError("write_bag: the master IMU must share the navigation solution's epochs")
        streams.append((master_topic, IMU_TYPE, imu_msgs(master.imu, quats)))
    p = Path(path)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(p) as w:
            for topic, msgtype, gen in streams:
                conn = w.add_connection(topic, msgtype, typestore=ts)
                for ns, msg in gen:
                    w.write(conn, ns, ts.serialize_ros1(msg, msgtype))
        return
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
    with Writer2(p, version=9, storage_plugin=plugin) as w:  # type: ignore[assignment]  # the ROS 2 writer: same add_connection/write use
        for topic, msgtype, gen in streams:
            conn = w.add_connection(topic, msgtype, typestore=ts)
            for ns, msg in gen:
                w.write(conn, ns, ts.serialize_cdr(msg, msgtype))
