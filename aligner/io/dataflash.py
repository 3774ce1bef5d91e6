"""ArduPilot DataFlash logs (.bin, read with pymavlink's DFReader) into MasterData / ImuData.

Frames: ArduPilot's body axes are forward-right-down and its navigation frame NED, as in
aligner; its Euler angles (ATT, AHR2: Roll, Pitch, Yaw, deg) are ZYX, as aligner's. So no
axis changes; yaw (0 to 360 deg in the log) is wrapped to (-pi, pi].

Time: every message carries its own time stamp, TimeUS (integer microseconds since boot;
current logs) or TimeMS (milliseconds; very old logs). aligner's t_s is that time in
seconds since boot (stamp * 1e-6, or * 1e-3): every message on its own time base, one
clock. Units are as DFReader decodes them: it applies each format's own multiplier
(int16 "c" fields to 1/100, "L" latitudes to 1e-7 deg).

IMU (the slave, and with master_imu the master's IMU), by instance number as the log
numbers them:
- old logs: one message per instance, `IMU` (0), `IMU2` (1), `IMU3` (2);
- current logs: one message `IMU` with an instance field `I`.
GyrX..GyrZ (rad/s) and AccX..AccZ (m/s^2), FRD. They are single readings of the sensor,
decimated to the logging rate (18-50 Hz), not means over the step nor increments:
samples "instant" (docs/formats.md says what that costs each method). A step longer
than 1.5 median steps is a drop-out (gaps="fill" leaves it to the estimate's bridging,
as for every record; gaps="error" refuses the log).

Master navigation: attitude from `ATT` (the active estimator's; attitude="AHR2" the
backup DCM's), turned from the vehicle's axes into the board's, in which the IMUs
measure, by the level trim AHRS_TRIM_X, AHRS_TRIM_Y (parameters; board_attitude), velocity VN, VE, VD (m/s, NED) and position PN, PE, PD (m, NED from the
EKF origin) from the navigation message of the active EKF's primary core: EKF3 `XKF1`
(core field `C`, or XKF1 for core 0 and XKF6 for core 1 in older logs), EKF2 `NKF1`
(likewise NKF6 for core 1), or the legacy single filter's `EKF1`. The origin is `ORGN`
(Type 0, the EKF origin: Lat, Lng deg, Alt m above mean sea level); without it, the GPS
positions (Status >= 3) moved back by PN, PE, PD (the median over the log); lat = lat0
+ PN / (R_N + h), lon = lon0 + PE / ((R_E + h) cos lat), h = Alt0 - PD. A log without an
EKF navigation message takes velocity and position from `GPS` (Spd, GCrs, VZ; Lat, Lng,
Alt) over its longest run of 3-D fixes. The master's epochs are the attitude's; velocity
and position are interpolated to them by cubic splines, inside the span both cover.

The EKF's own bias estimates (ekf_bias): gyro GX, GY, GZ (deg/s) of XKF1 / NKF1 / EKF1
(core 1: NKF6 / XKF6 in old logs); accelerometer AX, AY, AZ (m/s^2) of XKF2, or only the
vertical AZbias of NKF2 / NKF7 (int8 in cm/s^2: the cores' AZbias difference in the
two-IMU loiter log is 0.05 m/s^2 where the IMUs' mean z difference is 0.035 m/s^2,
so cm/s^2, not m/s^2 nor mm/s^2), AZ1bias of the legacy EKF2 message (the same
convention). ArduPilot's EKFs subtract the bias from the measurement: the sign of
aligner's bias.

Clipping and sensor errors (imu_health, in the notes under "imu_health"): `VIBE`
Clip0..Clip2 (old logs: IMU 0..2 in one message) or `VIBE` with instance field `IMU`
and its `Clip`; the IMU message's EG / EA (gyro / accelerometer error counts). All are
counts since boot, as logged.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from ..core import columns as C
from ..core.columns import INSTANT
from ..core.data import ImuData, MasterData, NavSolution
from ..core.earth import radii_m
from ..core.errors import InputError
from .ulog import GAP_MODES, find_gaps, stretch_notes

#: a step longer than this many median steps is a drop-out (as in the ULog reader).
GAP_FACTOR = 1.5
ATTITUDES = ("ATT", "AHR2")
#: the EKF families, newest first: (name, navigation message prefix)
FILTERS = (("EKF3", "XKF"), ("EKF2", "NKF"))
#: least GPS fix status with a 3-D position and velocity
GPS_3D_FIX = 3
MIN_NAV_SAMPLES = 4
#: IMU instances looked for (ArduPilot has at most three; current logs number them in a field)
MAX_IMUS = 8
#: the messages the reader uses (the rest of the log is not decoded)
MESSAGES = ("IMU", "IMU2", "IMU3", "ATT", "AHR2", "GPS", "ORGN", "VIBE", "PARM",
            *(f"{p}{i}" for p in ("NKF", "XKF") for i in (1, 2, 4, 6, 7, 9)), "EKF1", "EKF2")


@dataclass
class DataflashRecord:
    """What read_dataflash returns: the master, the slave, and notes for the result's extra."""

    master: MasterData
    slave: ImuData
    notes: dict = field(default_factory=dict)
    #: the clip counters of the slave and the master IMU, {"slave": {field: (t_s, count)},
    #: "master": {...}} on the record's time base (s since boot; aligner.records.saturation
    #: takes them): VIBE's accelerometer clip count, where the log has it for the IMU
    clips: dict = field(default_factory=dict)


@dataclass
class Log:
    """The messages of a log: {key: {field: array}} (key "IMU2", or "IMU[1]" for a message
    with an instance field), the parameters {name: value} (PARM, last value), the path."""

    path: str
    messages: dict
    params: dict

    def has(self, key: str) -> bool:
        return key in self.messages and len(next(iter(self.messages[key].values()), ())) > 0

    def get(self, key: str) -> dict:
        if not self.has(key):
            raise InputError(self.path, key, None, f"the log has no {key} messages; it has "
                             f"{', '.join(sorted(self.messages)) or 'none'}", kind="topic")
        return self.messages[key]


# --- reading ---------------------------------------------------------------------------------
def read_messages(path) -> Log:
    """The messages of a DataFlash log the reader uses (MESSAGES) as arrays, and its
    parameters, in one pass (pymavlink's DFReader)."""
    from pymavlink import DFReader

    path = str(path)
    try:
        reader = DFReader.DFReader_binary(path)
    except FileNotFoundError:
        raise
    except Exception as exc:  # DFReader raises what its parser meets on a file that is not a log
        raise InputError(path, None, None, f"not a readable DataFlash log: {exc}") from None
    rows: dict = {}
    params: dict = {}
    try:
        while True:
            try:
                m = reader.recv_match(type=list(MESSAGES))
            except Exception as exc:  # a corrupt record: refuse rather than keep half a log
                raise InputError(path, None, None, f"not a readable DataFlash log: {exc}") from None
            if m is None:
                break
            name = m.get_type()
            if name == "PARM":
                params[str(m.Name)] = float(m.Value)
                continue
            inst = getattr(m.fmt, "instance_field", None)
            key = name if inst is None else f"{name}[{getattr(m, inst)}]"
            table = rows.setdefault(key, {})
            for f in m.get_fieldnames():
                table.setdefault(f, []).append(getattr(m, f))
    finally:
        reader.close()
    messages = {}
    for key, table in rows.items():
        out = {}
        for f, v in table.items():
            try:
                out[f] = np.asarray(v, dtype=float)
            except (TypeError, ValueError):  # strings and arrays: not used here
                continue
        messages[key] = out
    if not messages:
        raise InputError(path, None, None, "not a DataFlash log: no messages in it")
    return Log(path=path, messages=messages, params=params)


def stamp_us(data: dict, key: str = "the message") -> np.ndarray:
    """A message's time stamps, integer microseconds since boot (TimeUS, or TimeMS * 1000)."""
    if "TimeUS" in data:
        return np.asarray(data["TimeUS"], dtype=np.int64)
    if "TimeMS" in data:
        return np.asarray(data["TimeMS"], dtype=np.int64) * 1000
    raise ValueError(f"{key} has no time stamp (neither TimeUS nor TimeMS)")


def time_field(data: dict) -> str:
    return "TimeUS" if "TimeUS" in data else "TimeMS"


def _increasing(path, key, t_us: np.ndarray, field: str = "TimeUS") -> np.ndarray:
    """Indices that keep the time stamps strictly increasing (repeated stamps dropped)."""
    back = np.flatnonzero(np.diff(t_us) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(str(path), f"{key}.{field}", None,
                         f"sample {k}: time stamp {int(t_us[k])} us goes back from {int(t_us[k - 1])} us", kind="field")
    return np.concatenate([[True], np.diff(t_us) > 0])


# --- IMUs ------------------------------------------------------------------------------------
def imu_message(log: Log, instance: int, option: str = "instance") -> str:
    """The key of IMU instance `instance`: "IMU[i]" (current logs), "IMU" / "IMU2" / "IMU3".
    option: the reader's keyword that asked for it, named by the error if the log has none."""
    key = f"IMU[{instance}]"
    if log.has(key):
        return key
    old = "IMU" if instance == 0 else f"IMU{instance + 1}"
    if log.has(old):
        return old
    have = ", ".join(f"{i['instance']} ({i['message']})" for i in imus_of(log)) or "none"
    raise InputError(log.path, option, None,
                     f"the log has no IMU instance {instance} (message {key if log.has('IMU[0]') else old}); "
                     f"its IMU instances: {have}", kind="option")


def imus_of(log: Log) -> list[dict]:
    """list_imus of a log read already."""
    out = []
    for inst in range(MAX_IMUS):
        for key in (f"IMU[{inst}]", "IMU" if inst == 0 else f"IMU{inst + 1}"):
            if log.has(key) and "GyrX" in log.messages[key]:
                t = stamp_us(log.messages[key]) * 1e-6
                rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else float("nan")
                out.append({"instance": inst, "message": key, "rate_hz": rate, "samples": int(t.size)})
                break
    return out


def list_imus(path) -> list[dict]:
    """The IMUs a log holds: [{"instance", "message" ("IMU2" or "IMU[1]"), "rate_hz"
    (1 / median step), "samples"}], by instance number."""
    return imus_of(read_messages(path))


def dataflash_imus(path) -> list[dict]:
    """list_imus in the form aligner.io.logs.list_imus gives for every kind of log:
    [{"instance", "label" (the message), "device_id" (the gyro's, as for a ULog: the
    parameter INS_GYR_ID, INS_GYR2_ID, INS_GYR3_ID of instance 0, 1, 2; None where the log
    has no such parameter or it is 0), "rate_hz", "full_rate" (True: every IMU message is
    logged at the log's rate), "primary" (the IMU the EKF's primary core runs on;
    instance 0 when the log has no EKF)}]."""
    log = read_messages(path)
    imus = imus_of(log)
    primary = 0
    found = filters_of(log)
    if found:
        filt, cores = found[0]
        primary = _core_imu(log, filt, _primary_core(log, cores)[0])[0]
    if not any(i["instance"] == primary for i in imus):
        primary = imus[0]["instance"] if imus else 0
    return [{"instance": i["instance"], "label": i["message"], "device_id": gyro_device_id(log, i["instance"]),
             "rate_hz": i["rate_hz"], "full_rate": True, "primary": i["instance"] == primary} for i in imus]


def gyro_device_id(log: Log, instance: int) -> int | None:
    """The device id ArduPilot gives IMU `instance`'s gyro (INS_GYR_ID, INS_GYR2_ID, ...),
    or None where the log's parameters hold none (0: no such sensor)."""
    value = log.params.get("INS_GYR_ID" if instance == 0 else f"INS_GYR{instance + 1}_ID")
    return int(value) if value else None


#: GPS time minus UTC (leap seconds), from the UTC day each value took effect
GPS_MINUS_UTC_S = ((1136073600, 14), (1230768000, 15), (1341100800, 16), (1435708800, 17), (1483228800, 18))
#: GPS time's zero, 1980-01-06 00:00 UTC, in Unix seconds
GPS_EPOCH_UNIX_S = 315964800


def log_start_unix_s(log: Log) -> float | None:
    """When the log starts, UTC Unix seconds: the first GPS message with a 3D fix (Status
    >= 3) and a week number (GWk, GMS: GPS time), made UTC by the leap seconds
    (GPS_MINUS_UTC_S) and taken back to the log's first TimeUS; None without such a fix."""
    for key in ("GPS", "GPS[0]"):
        if not log.has(key):
            continue
        g = log.get(key)
        if not all(f in g for f in ("GWk", "GMS", "Status", "TimeUS")):
            continue
        ok = (np.asarray(g["Status"]) >= 3) & (np.asarray(g["GWk"]) > 0)
        if not ok.any():
            continue
        i = int(ok.argmax())
        gps_s = GPS_EPOCH_UNIX_S + float(g["GWk"][i]) * 7 * 86400 + float(g["GMS"][i]) * 1e-3
        leap = next((v for day, v in reversed(GPS_MINUS_UTC_S) if gps_s >= day), 0)
        first_us = min(float(np.min(d["TimeUS"])) for d in log.messages.values() if len(d.get("TimeUS", ())))
        return gps_s - leap - (float(g["TimeUS"][i]) - first_us) * 1e-6
    return None


def imu_from_log(log: Log, instance: int = 0, *, gaps: str = "fill", notes: dict | None = None,
                 option: str = "instance") -> ImuData:
    """ImuData ("instant") of IMU instance `instance`: GyrX..Z rad/s, AccX..Z m/s^2, FRD.
    option: the keyword that asked for the instance (named if the log has none)."""
    if gaps not in GAP_MODES:
        raise ValueError(f"gaps must be one of {GAP_MODES}, got {gaps!r}")
    notes = {} if notes is None else notes
    key = imu_message(log, instance, option)
    d = log.get(key)
    for name in ("GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"):
        if name not in d:
            raise InputError(log.path, f"{key}.{name}", None, f"the {key} message has no field {name}", kind="field")
    t_us = stamp_us(d, key)
    keep = _increasing(log.path, key, t_us, time_field(d))
    t = t_us[keep] * 1e-6
    if t.size < 2:
        raise InputError(log.path, key, None, f"{t.size} sample(s): too few to estimate from", kind="topic")
    w = np.column_stack([d[f"Gyr{a}"][keep] for a in "XYZ"])
    f = np.column_stack([d[f"Acc{a}"][keep] for a in "XYZ"])
    med, spans = find_gaps(t, GAP_FACTOR)
    if spans and gaps == "error":
        a, b = spans[0]
        raise InputError(log.path, f"{key}.{time_field(d)}", None,
                         f"{len(spans)} drop-out(s): the first is {b - a:.6g} s long after t = {a:.6g} s "
                         f"(median step {med:.6g} s); gaps='fill' puts the samples back by interpolation", kind="field")
    names = {C.TIME: ("field", f"{key}.{time_field(d)}")}
    names.update({c: ("field", f"{key}.Acc{a}") for c, a in zip(C.IMU_ACCEL, "XYZ")})
    names.update({c: ("field", f"{key}.Gyr{a}") for c, a in zip(C.IMU_GYRO, "XYZ")})
    notes.update({"message": key, "instance": int(instance), "median_step_s": med, "rate_hz": 1.0 / med,
                  "drop_outs": len(spans)})
    imu = ImuData(t_s=t, f_b_mps2=f, w_ib_b_radps=w, samples=INSTANT, names=names)
    imu.source = f"{log.path}:{key}"
    return imu


def imu_health(log: Log) -> dict:
    """What the log says about each IMU's clipping and errors, {instance: {...}}:

    "clip": {"t_s": (K,) s since boot, "count": (K,) the accelerometer's clip count since
    boot, "field": e.g. "VIBE.Clip1" or "VIBE[1].Clip"} (absent when the log has no VIBE
    for the IMU); "errors": {"t_s": (N,), "gyro": (N,) and "accel": (N,) error counts
    since boot (the IMU message's EG and EA), "field": e.g. "IMU2.EG/EA"}; "healthy":
    {"t_s", "gyro" and "accel": (N,) booleans (the IMU message's GH and AH; absent in
    logs without them), "field"}; "vibration": {"t_s", "level_mps2": (K, 3) VibeX..Z (the
    accelerometer's vibration level, m/s^2), "field"} (only VIBE[i] in current logs and
    the instance-0 VIBE of old ones say which IMU). A count that rises between two
    samples says the IMU clipped (or erred) between them.
    """
    out: dict = {}
    for imu in imus_of(log):
        inst, key = imu["instance"], imu["message"]
        entry: dict = {}
        d = log.messages[key]
        if "EG" in d and "EA" in d:
            t = stamp_us(d) * 1e-6
            entry["errors"] = {"t_s": t, "gyro": d["EG"].astype(np.int64), "accel": d["EA"].astype(np.int64),
                               "field": f"{key}.EG/EA"}
        if "GH" in d and "AH" in d:
            entry["healthy"] = {"t_s": stamp_us(d) * 1e-6, "gyro": d["GH"] != 0, "accel": d["AH"] != 0,
                                "field": f"{key}.GH/AH"}
        if log.has(f"VIBE[{inst}]") and "Clip" in log.messages[f"VIBE[{inst}]"]:
            v = log.messages[f"VIBE[{inst}]"]
            entry["clip"] = {"t_s": stamp_us(v) * 1e-6, "count": v["Clip"].astype(np.int64),
                             "field": f"VIBE[{inst}].Clip"}
            entry["vibration"] = {"t_s": stamp_us(v) * 1e-6, "level_mps2": np.column_stack(
                [v[f"Vibe{a}"] for a in "XYZ"]), "field": f"VIBE[{inst}].VibeX/Y/Z"}
        elif log.has("VIBE") and f"Clip{inst}" in log.messages["VIBE"]:
            v = log.messages["VIBE"]
            entry["clip"] = {"t_s": stamp_us(v) * 1e-6, "count": v[f"Clip{inst}"].astype(np.int64),
                             "field": f"VIBE.Clip{inst}"}
            if inst == 0:   # old logs: the vibration levels are the primary accelerometer's
                entry["vibration"] = {"t_s": stamp_us(v) * 1e-6, "level_mps2": np.column_stack(
                    [v[f"Vibe{a}"] for a in "XYZ"]), "field": "VIBE.VibeX/Y/Z"}
        out[inst] = entry
    return out


def health_summary(health: dict) -> dict:
    """imu_health in a few numbers per IMU (for the result JSON): the clip and error
    counts' rise over the log and the fields they come from."""
    out = {}
    for inst, e in health.items():
        s = {}
        if "clip" in e:
            c = e["clip"]["count"]
            s["clips"] = int(c[-1] - c[0]) if c.size else 0
            s["clip_field"] = e["clip"]["field"]
        if "errors" in e:
            s["gyro_errors"] = int(e["errors"]["gyro"][-1] - e["errors"]["gyro"][0])
            s["accel_errors"] = int(e["errors"]["accel"][-1] - e["errors"]["accel"][0])
            s["error_field"] = e["errors"]["field"]
        if "healthy" in e:
            s["unhealthy_samples"] = int(np.count_nonzero(~(e["healthy"]["gyro"] & e["healthy"]["accel"])))
        if "vibration" in e:
            s["max_vibration_mps2"] = e["vibration"]["level_mps2"].max(axis=0)
        out[str(inst)] = s
    return out


# --- the EKF ---------------------------------------------------------------------------------
def _core_keys(log: Log, prefix: str) -> dict:
    """{core: (nav key, accel-bias key or None, status key or None)} of one EKF family."""
    cores = {}
    for c in range(4):
        if log.has(f"{prefix}1[{c}]"):
            cores[c] = (f"{prefix}1[{c}]", f"{prefix}2[{c}]", f"{prefix}4[{c}]")
    if cores:
        return cores
    for c, base in ((0, 1), (1, 6)):
        if log.has(f"{prefix}{base}") and "VN" in log.messages[f"{prefix}{base}"]:
            cores[c] = (f"{prefix}{base}", f"{prefix}{base + 1}", f"{prefix}{base + 3}")
    return cores


def filters_of(log: Log) -> list[tuple[str, dict]]:
    """[(filter name, {core: (nav key, accel-bias key, status key)})] the log holds, the
    active one first (ATT.AEKF, else the parameter AHRS_EKF_TYPE, else the newest)."""
    found = [(name, _core_keys(log, prefix)) for name, prefix in FILTERS]
    found = [(n, k) for n, k in found if k]
    if log.has("EKF1") and "VN" in log.messages["EKF1"]:
        found.append(("EKF (legacy)", {0: ("EKF1", "EKF2" if log.has("EKF2") else None, None)}))
    active = None
    if log.has("ATT") and "AEKF" in log.messages["ATT"]:
        active = int(np.median(log.messages["ATT"]["AEKF"]))
    elif "AHRS_EKF_TYPE" in log.params:
        active = int(log.params["AHRS_EKF_TYPE"])
    if active in (2, 3):
        found.sort(key=lambda nk: nk[0] != f"EKF{active}")
    return found


def _core_imu(log: Log, filt: str, core: int) -> tuple[int, str]:
    """The IMU instance a core runs on: the core-th set bit of EK3_IMU_MASK / EK2_IMU_MASK
    when the log has the parameter; else the core number (ArduPilot's default)."""
    pname = {"EKF3": "EK3_IMU_MASK", "EKF2": "EK2_IMU_MASK"}.get(filt)
    if pname and pname in log.params:
        mask = int(log.params[pname])
        bits = [i for i in range(8) if mask >> i & 1]
        if core < len(bits):
            return bits[core], f"{pname} = {mask}: the cores take the IMUs of its set bits in order"
    return core, "assumed: core N runs on IMU N (no IMU mask parameter in the log)"


def ekf_bias(path) -> dict:
    """The EKF's own bias estimates, per core: {core: {"filter" ("EKF3", "EKF2",
    "EKF (legacy)"), "imu" (instance the core runs on), "imu_rule" (how that is known),
    "t_gyro_s" (N,), "bias_gyro_radps" (N, 3), "gyro_field", "t_acc_s" (M,),
    "bias_acc_mps2" (M, 3) (NaN on axes the log does not hold: EKF2 logs z only),
    "acc_field"}}, every sample as logged (body FRD; the EKF subtracts the bias from the
    measurement, aligner's sign), for the active filter (filters_of)."""
    return ekf_bias_of(read_messages(path))


def ekf_bias_of(log: Log) -> dict:
    """ekf_bias of a log read already (read_messages)."""
    found = filters_of(log)
    if not found:
        raise InputError(log.path, "XKF1 / NKF1 / EKF1", None,
                         "the log has no EKF navigation messages (XKF1, NKF1 or EKF1), so no EKF bias estimate",
                         kind="topic")
    filt, cores = found[0]
    out = {}
    for core, (nav, acc, _status) in cores.items():
        d = log.get(nav)
        imu, rule = _core_imu(log, filt, core)
        e = {"filter": filt, "imu": imu, "imu_rule": rule, "t_gyro_s": stamp_us(d) * 1e-6,
             "bias_gyro_radps": np.deg2rad(np.column_stack([d[f"G{a}"] for a in "XYZ"])),
             "gyro_field": f"{nav}.GX/GY/GZ (deg/s)"}
        if acc is not None and log.has(acc):
            a = log.messages[acc]
            t = stamp_us(a) * 1e-6
            if all(f"A{x}" in a for x in "XYZ"):
                b = np.column_stack([a[f"A{x}"] for x in "XYZ"])
                e["acc_field"] = f"{acc}.AX/AY/AZ (m/s^2)"
            else:
                zf = "AZbias" if "AZbias" in a else "AZ1bias"
                b = np.full((t.size, 3), np.nan)
                b[:, 2] = a[zf] * 0.01
                e["acc_field"] = f"{acc}.{zf} (cm/s^2; x and y not logged)"
            e["t_acc_s"], e["bias_acc_mps2"] = t, b
        else:
            e["t_acc_s"], e["bias_acc_mps2"], e["acc_field"] = np.zeros(0), np.zeros((0, 3)), None
        out[core] = e
    return out


# --- the master --------------------------------------------------------------------------------
def _primary_core(log: Log, cores: dict) -> tuple[int, str]:
    for core, (_nav, _acc, status) in sorted(cores.items()):
        if status and log.has(status) and "PI" in log.messages[status]:
            pi = log.messages[status]["PI"].astype(int)
            vals, counts = np.unique(pi, return_counts=True)
            best = int(vals[np.argmax(counts)])
            if best in cores:
                return best, f"{status}.PI (the primary core{'' if vals.size == 1 else ' most of the log'})"
    return min(cores), "the first core (the log names no primary)"


def _origin(log: Log, nav_key: str, notes: dict) -> tuple[float, float, float]:
    """The EKF origin: ORGN Type 0, else the GPS fixes moved back by PN, PE, PD (median)."""
    for key in ("ORGN[0]", "ORGN"):
        if log.has(key):
            o = log.messages[key]
            sel = np.flatnonzero(o["Type"] == 0) if "Type" in o else np.arange(o["Lat"].size)
            if sel.size:
                k = int(sel[-1])
                notes["origin"] = f"{key} (Type 0, the EKF origin)"
                return float(o["Lat"][k]), float(o["Lng"][k]), float(o["Alt"][k])
    g = _gps(log)
    if g is not None:
        d = log.messages[nav_key]
        t_nav = stamp_us(d) * 1e-6
        tg = stamp_us(g) * 1e-6
        fix = (g["Status"] >= GPS_3D_FIX) & (tg >= t_nav[0]) & (tg <= t_nav[-1])
        if np.count_nonzero(fix):
            pn, pe, pd = (np.interp(tg[fix], t_nav, d[c]) for c in ("PN", "PE", "PD"))
            h0 = float(np.median(g["Alt"][fix] + pd))
            r_n, r_e = radii_m(np.deg2rad(g["Lat"][fix]))
            lat0 = np.deg2rad(g["Lat"][fix]) - pn / (r_n + h0)
            lon0 = np.deg2rad(g["Lng"][fix]) - pe / ((r_e + h0) * np.cos(lat0))
            notes["origin"] = f"GPS fixes moved back by {nav_key}.PN/PE/PD (median of {int(fix.sum())}); no ORGN"
            return float(np.rad2deg(np.median(lat0))), float(np.rad2deg(np.median(lon0))), h0
    notes["origin"] = "none (no ORGN, no GPS fix)"
    notes["position_note"] = ("no origin in the log (no ORGN, no GPS fix): latitude taken as 0, so the Earth-rate "
                              "projection is uncertain by up to 7.3e-5 rad/s and gravity by 0.05 m/s^2")
    return 0.0, 0.0, 0.0


def _gps(log: Log) -> dict | None:
    for key in ("GPS[0]", "GPS"):
        if log.has(key) and "Lat" in log.messages[key]:
            return log.messages[key]
    return None


def board_attitude(rpy_rad, trim_x_rad: float, trim_y_rad: float) -> np.ndarray:
    """The IMUs' (board's) roll, pitch, yaw from the vehicle's (ATT, AHR2), rad.

    ArduPilot reports the vehicle's attitude: the board's rotated by the level trim
    AHRS_TRIM_X, AHRS_TRIM_Y (rad), C_vehicle^n = C_board^n R^T with R the ZYX rotation of
    (roll trim_x, pitch trim_y, yaw 0). The IMUs measure in the board's axes, so the master
    attitude is C_board^n = C_vehicle^n R. (In the two-IMU loiter log, AHRS_TRIM_Y = 0.037
    rad: left in, it reads as 0.37 m/s^2 of accelerometer x bias, g sin 0.037.)
    """
    from scipy.spatial.transform import Rotation

    rpy = np.asarray(rpy_rad, dtype=float)
    c = Rotation.from_euler("ZYX", rpy[:, ::-1]) * Rotation.from_euler("ZYX", [0.0, trim_y_rad, trim_x_rad])
    return c.as_euler("ZYX")[:, ::-1].copy()


def nav_from_log(log: Log, *, attitude: str = "ATT", notes: dict | None = None) -> tuple[NavSolution, dict]:
    """(NavSolution, MasterData.names) from the attitude message and the active EKF's
    primary core (or GPS): module docstring."""
    if attitude not in ATTITUDES:
        raise ValueError(f"attitude must be one of {ATTITUDES}, got {attitude!r}")
    notes = {} if notes is None else notes
    if not log.has(attitude):
        other = [a for a in ATTITUDES if a != attitude and log.has(a)]
        raise InputError(log.path, attitude, None, f"the log has no {attitude} messages, so no attitude for the "
                         "master" + (f"; it has {other[0]} (attitude={other[0]!r})" if other else ""), kind="topic")
    att = log.messages[attitude]
    ta_us = stamp_us(att, attitude)
    keep = _increasing(log.path, attitude, ta_us, time_field(att))
    ta = ta_us[keep] * 1e-6
    rpy = np.deg2rad(np.column_stack([att[c][keep] for c in ("Roll", "Pitch", "Yaw")]))
    trim = (log.params.get("AHRS_TRIM_X", 0.0), log.params.get("AHRS_TRIM_Y", 0.0))
    if any(trim):
        rpy = board_attitude(rpy, *trim)
        notes["trim_rad"] = [float(trim[0]), float(trim[1])]
    rpy[:, 2] = np.angle(np.exp(1j * rpy[:, 2]))
    names = {C.TIME: ("field", f"{attitude}.{time_field(att)}")}
    names.update({c: ("field", f"{attitude}.{a}") for c, a in zip(C.MASTER_ATTITUDE, ("Roll", "Pitch", "Yaw"))})
    found = filters_of(log)
    if found:
        filt, cores = found[0]
        core, why = _primary_core(log, cores)
        key = cores[core][0]
        d = log.messages[key]
        tp_us = stamp_us(d, key)
        kp = _increasing(log.path, key, tp_us, time_field(d))
        tp = tp_us[kp] * 1e-6
        v = np.column_stack([d[c][kp] for c in ("VN", "VE", "VD")])
        p = np.column_stack([d[c][kp] for c in ("PN", "PE", "PD")])
        lat0, lon0, h0 = _origin(log, key, notes)
        notes.update({"filter": filt, "core": core, "core_rule": why, "velocity": f"{key}.VN/VE/VD",
                      "position": f"{key}.PN/PE/PD from the origin"})
        names.update({c: ("field", f"{key}.{a}") for c, a in zip(C.MASTER_VELOCITY, ("VN", "VE", "VD"))})
        names.update({c: ("field", f"{key}.{a}") for c, a in zip(C.MASTER_POSITION, ("PN", "PE", "PD"))})
    else:
        g = _gps(log)
        if g is None or not np.any(g["Status"] >= GPS_3D_FIX):
            raise InputError(log.path, "XKF1 / NKF1 / EKF1 / GPS", None,
                             "no navigation solution: the log has no EKF navigation message (XKF1, NKF1 or EKF1) "
                             "and no GPS with a 3-D fix", kind="topic")
        gk = "GPS[0]" if log.has("GPS[0]") else "GPS"
        tg_us = stamp_us(g)
        fix = g["Status"] >= GPS_3D_FIX
        # the longest run of 3-D fixes
        edges = np.flatnonzero(np.diff(np.concatenate([[0], fix.astype(int), [0]])))
        runs = list(zip(edges[::2], edges[1::2]))
        i0, i1 = max(runs, key=lambda r: r[1] - r[0])
        kp = np.zeros(fix.size, dtype=bool)
        kp[i0:i1] = True
        kp &= _increasing(log.path, gk, tg_us, time_field(g))
        tp = tg_us[kp] * 1e-6
        crs = np.deg2rad(g["GCrs"][kp])
        v = np.column_stack([g["Spd"][kp] * np.cos(crs), g["Spd"][kp] * np.sin(crs), g["VZ"][kp]])
        lat0, lon0, h0 = 0.0, 0.0, 0.0
        p = None
        gps_pos = np.column_stack([g["Lat"][kp], g["Lng"][kp], g["Alt"][kp]])
        notes.update({"filter": None, "velocity": f"{gk}.Spd/GCrs/VZ", "position": f"{gk}.Lat/Lng/Alt",
                      "origin": None})
        names.update({c: ("field", f"{gk}.{a}") for c, a in zip(C.MASTER_VELOCITY, ("Spd", "GCrs", "VZ"))})
        names.update({c: ("field", f"{gk}.{a}") for c, a in zip(C.MASTER_POSITION, ("Lat", "Lng", "Alt"))})
    if tp.size < MIN_NAV_SAMPLES:
        raise InputError(log.path, notes["velocity"].split(".")[0], None,
                         f"{tp.size} navigation sample(s): fewer than {MIN_NAV_SAMPLES}", kind="topic")
    inside = (ta >= tp[0]) & (ta <= tp[-1])
    t, rpy = ta[inside], rpy[inside]
    if t.size < MIN_NAV_SAMPLES:
        raise InputError(log.path, attitude, None, f"{t.size} {attitude} sample(s) inside the navigation "
                         f"solution's span {tp[0]:.3f}-{tp[-1]:.3f} s: fewer than {MIN_NAV_SAMPLES}", kind="topic")
    vel = CubicSpline(tp, v, axis=0)(t)
    if p is not None:
        pn, pe, pd = CubicSpline(tp, p, axis=0)(t).T
        h = h0 - pd
        r_n, r_e = radii_m(np.deg2rad(lat0))
        lat = np.deg2rad(lat0) + pn / (r_n + h)
        lon = np.deg2rad(lon0) + pe / ((r_e + h) * np.cos(lat))
    else:
        lat_deg, lon_deg, h = CubicSpline(tp, gps_pos, axis=0)(t).T
        lat, lon = np.deg2rad(lat_deg), np.deg2rad(lon_deg)
    notes.update({"attitude": f"{attitude}.Roll/Pitch/Yaw", "master_interval_s": [float(t[0]), float(t[-1])],
                  "master_step_s": float(np.median(np.diff(t))), "horizontal_reference_valid": True})
    return NavSolution(t_s=t, rpy_rad=rpy, v_ned_mps=vel, lat_rad=lat, lon_rad=lon, h_m=np.asarray(h, float)), names


def read_dataflash(path, slave_imu: int | None = None, master_imu: int | None = None, *,
                   attitude: str | None = None, gaps: str | None = None) -> DataflashRecord:
    """Master and slave from one DataFlash log.

    slave_imu: the IMU instance (None -> 0: `IMU`; 1 -> `IMU2` or `IMU[1]`). master_imu:
    None -> the master is the log's navigation solution only; J -> it carries IMU J too
    (for the IMU-to-IMU method: biases of the slave minus the master's). attitude: "ATT"
    (default) or "AHR2"; gaps: "fill" (default) or "error". The notes (under "dataflash"
    in the result's extra): "slave" (message, rate, drop-outs), "nav" (which filter,
    core, origin and interval), "stretch" (what of the slave the master's span leaves
    out, aligner.io.ulog.stretch_notes), "imu_health" ({instance: clip and error counts
    as arrays}, imu_health) and "master_imu".
    """
    return record_from_log(read_messages(path), slave_imu, master_imu, attitude=attitude, gaps=gaps)


def record_from_log(log: Log, slave_imu: int | None = None, master_imu: int | None = None, *,
                    attitude: str | None = None, gaps: str | None = None) -> DataflashRecord:
    """read_dataflash on a log read already (read_messages)."""
    path = log.path
    attitude = attitude or "ATT"
    gaps = gaps or "fill"
    slave_notes: dict = {}
    nav_notes: dict = {}
    slave = imu_from_log(log, 0 if slave_imu is None else int(slave_imu), gaps=gaps, notes=slave_notes,
                         option="slave_imu")
    mimu = None
    master_notes: dict = {}
    if master_imu is not None:
        if int(master_imu) == slave_notes["instance"]:
            raise ValueError(f"{path}: the master IMU and the slave IMU are both instance {int(master_imu)}")
        mimu = imu_from_log(log, int(master_imu), gaps=gaps, notes=master_notes, option="master_imu")
    sol, names = nav_from_log(log, attitude=attitude, notes=nav_notes)
    master = MasterData(nav=sol, imu=mimu, source=f"{path}:{attitude}", names=names)
    stretch = stretch_notes(slave.t_s, sol.t_s, None if mimu is None else mimu.t_s)
    stretch["rule"] = "the span the attitude and the navigation solution both cover"
    health = imu_health(log)
    notes = {"file": str(path), "slave": slave_notes, "nav": nav_notes, "stretch": stretch,
             "imu_health": health}
    if master_notes:
        notes["master_imu"] = master_notes
    clips = {}
    for who, inst in (("slave", slave_notes.get("instance")), ("master", master_notes.get("instance"))):
        clip = health.get(inst, {}).get("clip") if inst is not None else None
        if clip is not None:
            clips[who] = {clip["field"]: (clip["t_s"], clip["count"])}
    return DataflashRecord(master=master, slave=slave, notes=notes, clips=clips)


def result_notes(notes: dict) -> dict:
    """The notes for the result's extra["dataflash"]: as read_dataflash's, the per-sample
    health arrays replaced by their counts (health_summary)."""
    out = {k: v for k, v in notes.items() if k != "imu_health"}
    out["imu_health"] = health_summary(notes.get("imu_health", {}))
    return out
