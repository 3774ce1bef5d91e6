"""Who and when a log is: the vehicle's identity and the log's start in UTC, for the
fleet table (aligner.evaluation.fleet).

    log_meta(path) -> {"vehicle": str | None, "start_unix_s": float | None}

PX4 ULog: the vehicle is the hardware's UUID (the info field sys_uuid) when the log has
it, else "sysid N" from the parameter MAV_SYS_ID; the start is the GPS clock
(vehicle_gps_position or sensor_gps: time_utc_usec) taken back to the log's first
timestamp. ArduPilot DataFlash: "sysid N" from the parameter SYSID_THISMAV (the log
holds no board id); the start from its GPS messages (aligner.io.dataflash.log_start_unix_s).
A ROS bag: both None (a manifest's vehicle column names the vehicle).
"""
from __future__ import annotations

from pathlib import Path

from .logs import is_dataflash, is_ulog

GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")


def log_meta(path) -> dict:
    out: dict = {"vehicle": None, "start_unix_s": None}
    if is_dataflash(path):
        from .dataflash import log_start_unix_s, read_messages

        log = read_messages(path)
        sysid = log.params.get("SYSID_THISMAV")
        out["vehicle"] = f"sysid {int(sysid)}" if sysid is not None else None
        out["start_unix_s"] = log_start_unix_s(log)
        return out
    if not is_ulog(path):
        return out
    from pyulog import ULog

    u = ULog(str(Path(path)), list(GPS_TOPICS))
    uuid = (u.msg_info_dict or {}).get("sys_uuid")
    sysid = (u.initial_parameters or {}).get("MAV_SYS_ID")
    out["vehicle"] = str(uuid) if uuid else (f"sysid {int(sysid)}" if sysid is not None else None)
    for d in u.data_list:
        if d.name in GPS_TOPICS and "time_utc_usec" in d.data:
            utc, ts = d.data["time_utc_usec"], d.data["timestamp"]
            ok = utc > 0
            if ok.any():
                i = int(ok.argmax())
                out["start_unix_s"] = (float(utc[i]) - (float(ts[i]) - float(u.start_timestamp))) * 1e-6
                break
    return out
