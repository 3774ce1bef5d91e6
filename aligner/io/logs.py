"""One entry for the logs users have: a PX4 ULog file, an ArduPilot DataFlash log or a
ROS 1 / ROS 2 bag.

    rec = read_log(path, slave_imu=None, master_imu=None, slave_topic=None, ...)
    rec.master, rec.slave, rec.notes

A path ending in .ulg is read by aligner.io.ulog.read_ulog; one ending in .bin (any case)
by aligner.io.dataflash.read_dataflash; anything else (a ROS 1 .bag file, a ROS 2 bag
directory or its .db3 / .mcap file) by aligner.io.rosbag.read_bag. Options that belong
to another kind of log are refused, not ignored.
"""
from __future__ import annotations

from pathlib import Path

from ..core.columns import INSTANT
from ..core.errors import InputError

ULOG_OPTIONS = ("slave_imu", "master_imu", "nav", "gaps", "stretch")
DATAFLASH_OPTIONS = ("slave_imu", "master_imu", "gaps", "attitude")
BAG_OPTIONS = ("slave_topic", "master_topic", "master_odom", "master_pose", "master_twist", "twist_frame",
               "origin")


def is_ulog(path) -> bool:
    return Path(path).suffix.lower() == ".ulg"


def is_dataflash(path) -> bool:
    return Path(path).suffix.lower() == ".bin"


def _kinds(option: str) -> str:
    """The kinds of log an option applies to, in words."""
    kinds = [k for k, opts in (("ULog files", ULOG_OPTIONS), ("DataFlash logs", DATAFLASH_OPTIONS),
                               ("ROS bags", BAG_OPTIONS)) if option in opts]
    return " and ".join(kinds)


def _refuse(p, what: str, wrong: list, say) -> None:
    if wrong:
        raise ValueError(f"{p} is {what}: " + "; ".join(f"{say(k)} applies to {_kinds(k)} only" for k in wrong))


def list_imus(path) -> list[dict]:
    """Every IMU a log holds, for `aligner estimate --all-imus`: [{"instance" (what
    read_log's slave_imu takes), "label", "device_id", "rate_hz", "full_rate" (read_log
    can read its samples), "primary" (the autopilot's selected IMU: exactly one)}]. Per
    reader kind: ULog (aligner.io.ulog.list_imus), DataFlash (aligner.io.dataflash:
    every IMU message is logged at the log's rate; the primary is the IMU the EKF's
    primary core runs on); a ROS bag names its IMUs by topic, so it is refused."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such log file")
    if is_ulog(p):
        from .ulog import list_imus as ulog_imus

        return ulog_imus(p)
    if is_dataflash(p):
        from .dataflash import dataflash_imus

        return dataflash_imus(p)
    raise ValueError(f"{p}: --all-imus reads a ULog file (.ulg) or a DataFlash log (.bin); a ROS bag's IMUs are topics: give each with "
                     "--slave-topic and --master-topic")


def ekf_bias(path, device_id: int | None) -> dict:
    """The autopilot's own bias estimate for the IMU with this device id (ULog: EKF2's
    estimator_sensor_bias, aligner.io.ulog.ekf2_sensor_bias). A DataFlash log's IMUs are
    all at full rate, so --all-imus never asks it for one."""
    from .ulog import ekf2_sensor_bias

    return ekf2_sensor_bias(path, device_id)


def read_log(path, *, imu_samples: str | None = None, option_names: dict | None = None, **options):
    """A UlogRecord or BagRecord (master, slave, notes) from a log file.

    ULog options: slave_imu, master_imu, nav, gaps, stretch (aligner.io.ulog.read_ulog).
    DataFlash options: slave_imu, master_imu, gaps, attitude (aligner.io.dataflash.read_dataflash).
    Bag options: slave_topic (required), master_topic | master_odom | master_pose +
    master_twist, twist_frame, origin (aligner.io.rosbag.read_bag). imu_samples: for a bag,
    the IMU sample meaning (ROS does not say; default "instant"); a ULog's topics and a
    DataFlash log's IMU messages say their own, so any other value is refused. option_names: {keyword: how the caller's
    user writes it} for messages (the command line's "--slave-topic"); else the keywords.
    """
    def say(key: str) -> str:
        return (option_names or {}).get(key, key)

    try:
        return _read_log(Path(path), imu_samples, option_names, say,
                         {k: v for k, v in options.items() if v is not None})
    except InputError as err:
        if err.kind != "option":
            raise
        raise err.renamed(say) from None      # the reader's keyword as the caller's user typed it


def _read_log(p: Path, imu_samples, option_names, say, given: dict):
    """read_log's work: the reader of the file's format, with the options given."""
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such log file")
    if is_dataflash(p):
        _refuse(p, "a DataFlash log (.bin)", sorted(set(given) - set(DATAFLASH_OPTIONS)), say)
        from .dataflash import read_dataflash

        drec = read_dataflash(p, **given)
        if imu_samples is not None and imu_samples != drec.slave.samples:
            raise ValueError(f"{p}: a DataFlash log's IMU samples are {drec.slave.samples!r} (single readings); "
                             f"{say('imu_samples')} {imu_samples} would misread them")
        return drec
    if is_ulog(p):
        _refuse(p, "a ULog file", sorted(set(given) - set(ULOG_OPTIONS)), say)
        from .ulog import read_ulog

        rec = read_ulog(p, **given)
        if imu_samples is not None and imu_samples != rec.slave.samples:
            raise ValueError(f"{p}: the ULog topic's samples are {rec.slave.samples!r}; "
                             f"{say('imu_samples')} {imu_samples} would misread them")
        return rec
    _refuse(p, "neither a ULog file (.ulg) nor a DataFlash log (.bin), so it is read as a ROS bag",
            sorted(set(given) - set(BAG_OPTIONS)), say)
    if "slave_topic" not in given:
        raise ValueError(f"{p}: a ROS bag needs the slave's sensor_msgs/Imu topic: give {say('slave_topic')}")
    from .rosbag import read_bag

    topic = given.pop("slave_topic")
    return read_bag(p, topic, samples=imu_samples or INSTANT, option_names=option_names, **given)
