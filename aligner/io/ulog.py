"""PX4 ULog flight logs (read with pyulog) into MasterData / ImuData.

Frames: PX4's body axes are forward-right-down and its navigation frame is NED, as in
aligner; its quaternions are Hamilton, scalar first, rotating body to NED (C_b^n). So
no axis changes: a quaternion q = (w, x, y, z) becomes aligner's ZYX roll, pitch, yaw
through scipy's Rotation.from_quat([x, y, z, w]).as_euler("ZYX").

Time: every ULog time stamp is an integer number of microseconds since boot; aligner's
t_s is (stamp - the log's start stamp) * 1e-6 s, the subtraction done in integers so
that no precision is lost. Where a topic has `timestamp_sample` (when the sample was
taken) it is used; else `timestamp` (when it was published).

Slave (or master) IMU, by topic:
- `sensor_combined`: the autopilot's selected, calibrated IMU. gyro_rad (rad/s) and
  accelerometer_m_s2 (m/s^2) are means over gyro_integral_dt ending at the time stamp:
  samples "mean-prev". The accelerometer's own time (timestamp +
  accelerometer_timestamp_relative) must equal the gyro's; a log where it does not is
  refused rather than silently shifted.
- `vehicle_imu` instance N: delta_angle (rad) over delta_angle_dt and delta_velocity
  (m/s) over delta_velocity_dt (us); the rate is delta / dt, the mean over its own
  interval ("mean-prev"). Refused when the intervals do not cover the record (PX4
  often logs this topic at 2 Hz with 4-ms intervals: 99 % of the motion is missing).
- `sensor_gyro` + `sensor_accel` instance N: instantaneous samples ("instant"); the
  accelerometer is interpolated linearly to the gyro's times. Refused when their median
  step is longer than `max_step_s` (default 0.02 s): an INS cannot run on a 1-Hz IMU.

Errors name the file, the topic.field and the sample (0-based index in the topic).

Drop-outs: a step longer than 1.5 median steps is a drop-out. With gaps="fill" (default)
the reader leaves the samples as the log has them and the estimate bridges each
drop-out, or splits the record at a gap, by the rules every record follows
(aligner.records.gaps: interval means put back at evenly spaced epochs, interpolated linearly,
flagged and weighted as bridged): one account of them, in the result's `gaps`,
`gap_counts` and `samples_bridged`. gaps="error" refuses the log instead, naming the
first drop-out. Nothing is interpolated across a gap (bridgeable): an epoch inside a
step of the interpolated topic longer than the estimate bridges is left out.

Refused before anything is sized by it: a topic spanning more than MAX_SPAN_S. A file
cut off while written (truncation) or with a corrupt stretch is read as far as pyulog
reads it, warned (UlogFileWarning) and noted in notes["file_warnings"].

Master navigation: `vehicle_attitude` (q) with the velocity (vx, vy, vz, NED m/s) and
position of `vehicle_local_position`. The local position (x, y north/east, z down, m)
is turned into geodetic coordinates from its reference ref_lat/ref_lon (deg) and
ref_alt (m): lat = ref_lat + x / (R_N + h), lon = ref_lon + y / ((R_E + h) cos lat),
h = ref_alt - z (the tangent-plane approximation of PX4's azimuthal-equidistant map
projection: 1e-9 rad at a kilometre). With nav="global", latitude, longitude and height
come from `vehicle_global_position` (lat, lon deg; alt_ellipsoid m when logged, else
alt). PX4's ref_alt and alt are above mean sea level, not the ellipsoid: the geoid height
(tens of metres) changes gravity by ~1e-4 m/s^2, below any MEMS accelerometer bias.
The master's epochs are the attitude's; velocity and position are interpolated to them
by cubic splines. Only the longest stretch in which the estimator's references are valid
and none of its reset counters change is kept (PX4 resets heading and position when GPS
fusion starts: a jump the transfer alignment would read as a bias). When the log has no
valid horizontal reference (v_xy_valid false throughout), the attitude and vertical
channel are still used, the notes say `horizontal_reference_valid: False`, and the
accelerometer biases must be reported unobservable (aligner.io.ulog.apply_reference_flags).
"""
from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ..core import columns as C
from ..core import validate
from ..core.columns import INSTANT, MEAN_PREV, OBSERVABLE_BIAS_ACC
from ..core.data import ImuData, MasterData, NavSolution
from ..core.earth import radii_m
from ..core.errors import InputError
from ..core.settings import RecordSettings

#: IMU topics the reader knows.
IMU_TOPICS = ("sensor_combined", "vehicle_imu", "sensor_gyro")
#: a step longer than this many median steps is a drop-out.
GAP_FACTOR = 1.5
#: longest median step accepted for an instantaneous-sample IMU, s (50 Hz).
MAX_STEP_S = 0.02
#: least fraction of a vehicle_imu record its delta intervals must cover.
MIN_COVERAGE = 0.95
GAP_MODES = ("fill", "error")
STRETCHES = ("longest", "last")
#: interpolation between two samples of a topic (the accelerometer to the gyro's times, the
#: local position to the attitude's) only across a step of at most max(MAX_BRIDGE_S,
#: BRIDGE_STEPS median steps): the rule by which the estimate bridges a drop-out
#: (aligner.records.gaps.GAP_STEPS and the default max_gap_s); an epoch inside a longer
#: step is left out, so the gap stays a gap and the estimate splits the record there
MAX_BRIDGE_S = RecordSettings().max_gap_s
BRIDGE_STEPS = 2.5
#: |norm - 1| of an attitude quaternion accepted: PX4 logs float32 unit quaternions
#: (norm within ~1e-7 of 1); a zero or NaN quaternion, or a scaled one, is no attitude
QUAT_NORM_TOL = 1e-3
#: longest span of one topic, s: a ULog's stamps are microseconds since boot, and a stamp
#: days away from the rest is a corrupt one (a flight log covers hours); refused before
#: anything is sized by the span
MAX_SPAN_S = 86_400.0


@dataclass
class UlogRecord:
    """What read_ulog returns: the master, the slave, and notes for the result's extra."""

    master: MasterData
    slave: ImuData
    notes: dict = field(default_factory=dict)
    #: the log's clip counters, {"slave": {name: (t_s, cumulative count)}, "master": {...}}
    #: (:func:`clip_counters`; what aligner.records.saturation.detect takes)
    clips: dict = field(default_factory=dict)


# --- small helpers -------------------------------------------------------------------------
def truncation(path) -> str | None:
    """None for a ULog file whose last message is whole; else a sentence saying how it is
    cut off. A ULog file is a 16-byte header then messages of a 3-byte header (uint16
    size, uint8 type) and `size` bytes: walking the sizes from the start, a message that
    runs past the end of the file is the mark of a log cut off while it was written."""
    data = Path(path).read_bytes()
    k, n = 16, len(data)
    while k + 3 <= n:
        size = int.from_bytes(data[k:k + 2], "little")
        if k + 3 + size > n:
            return (f"the file ends inside a message: its last message (type {chr(data[k + 2])!r} at byte {k}) "
                    f"needs {k + 3 + size - n} more byte(s); the log was cut off, and is read up to its last "
                    "whole message")
        k += 3 + size
    if k != n:
        return f"the file ends inside a message header ({n - k} byte(s) left): the log was cut off"
    return None


def _open(path, notes: dict | None = None):
    """The pyulog ULog of `path`; what is wrong with the file (cut off, corrupt) goes to
    notes["file_warnings"] and is warned (UlogFileWarning), never printed on stdout."""
    from pyulog import ULog

    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):   # pyulog prints its corruption notices
            u = ULog(str(path))
    except FileNotFoundError:
        raise
    except Exception as exc:  # pyulog raises bare Exceptions on a corrupt file
        raise InputError(str(path), None, None, f"not a readable ULog file: {exc}") from None
    problems = []
    cut = truncation(path)
    if cut:
        problems.append(cut)
    if u.file_corruption:
        printed = " ".join(said.getvalue().split())
        problems.append("pyulog found a corrupt stretch and skipped it" + (f" ({printed})" if printed else ""))
    if problems:
        if notes is not None:
            notes.setdefault("file_warnings", []).extend(p for p in problems if p not in notes.get("file_warnings", []))
        for text in problems:
            warnings.warn(f"{path}: {text}", UlogFileWarning, stacklevel=3)
    return u


class UlogFileWarning(UserWarning):
    """A ULog file that reads, but not whole: cut off or with a corrupt stretch."""


def _dataset(ulog, path, name: str, instance: int = 0) -> dict:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == instance:
            return d.data
    have = sorted({f"{d.name}[{d.multi_id}]" for d in ulog.data_list if d.name.startswith(name.split("_")[0])})
    raise InputError(str(path), f"{name}[{instance}]", None,
                     f"the log has no topic {name} instance {instance}; related topics: {have}", kind="topic")


def _instances(ulog, name: str) -> list[int]:
    return sorted(d.multi_id for d in ulog.data_list if d.name == name)


def _stamp_us(data: dict, path="<ulog>", topic: str = "") -> np.ndarray:
    raw = data["timestamp_sample"] if "timestamp_sample" in data else data["timestamp"]
    _check_span(path, topic, raw)
    return np.asarray(raw, dtype=np.int64)


def seconds(stamp_us, start_us: int) -> np.ndarray:
    """ULog microseconds since boot -> s since start_us (integer subtraction first)."""
    return (np.asarray(stamp_us, dtype=np.int64) - np.int64(start_us)) * 1e-6


def _vec(data: dict, prefix: str) -> np.ndarray:
    return np.column_stack([np.asarray(data[f"{prefix}[{i}]"], dtype=float) for i in range(3)])


def _increasing(path, topic, t_us: np.ndarray) -> np.ndarray:
    """Indices that keep the time stamps strictly increasing (duplicates dropped)."""
    keep = np.concatenate([[True], np.diff(t_us) > 0])
    if np.any(np.diff(t_us) < 0):
        k = int(np.flatnonzero(np.diff(t_us) < 0)[0]) + 1
        raise InputError(str(path), f"{topic}.timestamp", None,
                         f"sample {k}: time stamp {int(t_us[k])} us goes back from {int(t_us[k - 1])} us", kind="field")
    return keep


def bridgeable(t_s, t_src_s) -> np.ndarray:
    """Which times t_s lie within the span of t_src_s and inside no step of it longer than
    max(MAX_BRIDGE_S, BRIDGE_STEPS median steps): where interpolating the source is bridging
    a drop-out, not inventing a gap's samples (bool mask over t_s)."""
    t, ts = np.asarray(t_s, dtype=float), np.asarray(t_src_s, dtype=float)
    ok = (t >= ts[0]) & (t <= ts[-1])
    if ts.size < 2:
        return ok
    dt = np.diff(ts)
    long_step = dt > max(MAX_BRIDGE_S, BRIDGE_STEPS * float(np.median(dt)))
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
    return ok & ~(long_step[k] & (t > ts[k]) & (t < ts[k + 1]))


def _check_span(path, topic, t_us) -> None:
    """InputError when a topic's stamps span more than MAX_SPAN_S, or do not fit int64
    microseconds (a corrupt stamp): before any array is sized by the span."""
    t = np.asarray(t_us, dtype=float)
    if t.size > 1:
        span_s = (float(np.max(t)) - float(np.min(t))) * 1e-6
        if span_s > MAX_SPAN_S or float(np.max(np.abs(t))) >= 2.0 ** 62:
            k = int(np.argmax(np.abs(np.diff(t)))) + 1
            raise InputError(str(path), f"{topic}.timestamp", None,
                             f"the stamps span {span_s:.6g} s (the largest step ends at sample {k}, "
                             f"{int(t[k])} us): more than {MAX_SPAN_S:g} s, which no flight log covers; "
                             "a corrupt time stamp?", kind="field")


def find_gaps(t_s: np.ndarray, factor: float = GAP_FACTOR) -> tuple[float, list[tuple[float, float]]]:
    """(median step s, [(t_before_s, t_after_s) of every step longer than factor * median])."""
    dt = np.diff(t_s)
    med = float(np.median(dt))
    idx = np.flatnonzero(dt > factor * med)
    return med, [(float(t_s[k]), float(t_s[k + 1])) for k in idx]


def imu_names(topic: str, time: str, accel, gyro) -> dict:
    """aligner.core.data.ImuData.names of an IMU read from `topic`: its time field and the
    fields of aligner's accelerometer and gyro x, y, z (FRD, as PX4's)."""
    names = {C.TIME: ("field", f"{topic}.{time}")}
    names.update({c: ("field", f"{topic}.{a}") for c, a in zip(C.IMU_ACCEL, accel)})
    names.update({c: ("field", f"{topic}.{g}") for c, g in zip(C.IMU_GYRO, gyro)})
    return names


def _finish_imu(path, topic, t, f, w, samples, gaps_mode, notes, names=None) -> ImuData:
    med, spans = find_gaps(t)
    if spans and gaps_mode == "error":
        a, b = spans[0]
        raise InputError(str(path), f"{topic}.timestamp", None,
                         f"{len(spans)} drop-out(s): the first is {b - a:.6g} s long after t = {a:.6g} s "
                         f"(median step {med:.6g} s); gaps='fill' puts the samples back by interpolation", kind="field")
    notes.update({"topic": topic, "median_step_s": med})
    imu = ImuData(t_s=t, f_b_mps2=f, w_ib_b_radps=w, samples=samples, names=names or {})
    imu.source = f"{path}:{topic}"
    return imu


# --- IMU -------------------------------------------------------------------------------------
def imu_from_sensor_combined(data: dict, start_us: int, *, path="<ulog>", gaps: str = "fill",
                             notes: dict | None = None) -> ImuData:
    """ImuData ("mean-prev") from a sensor_combined dataset (pyulog field arrays)."""
    notes = {} if notes is None else notes
    topic = "sensor_combined"
    _check_span(path, topic, data["timestamp"])
    t_us = np.asarray(data["timestamp"], dtype=np.int64)
    rel = np.asarray(data.get("accelerometer_timestamp_relative", np.zeros(len(t_us))), dtype=np.int64)
    bad = np.flatnonzero(rel != 0)
    if bad.size:
        raise InputError(str(path), f"{topic}.accelerometer_timestamp_relative", None,
                         f"sample {int(bad[0])}: accelerometer sampled {int(rel[bad[0]])} us away from the gyro; "
                         "this reader needs them together", kind="field")
    keep = _increasing(path, topic, t_us)
    t = seconds(t_us[keep], start_us)
    w = _vec(data, "gyro_rad")[keep]
    f = _vec(data, "accelerometer_m_s2")[keep]
    return _finish_imu(path, topic, t, f, w, MEAN_PREV, gaps, notes,
                       imu_names(topic, "timestamp", [f"accelerometer_m_s2[{i}]" for i in range(3)],
                                 [f"gyro_rad[{i}]" for i in range(3)]))


def imu_from_vehicle_imu(data: dict, start_us: int, *, path="<ulog>", instance: int = 0,
                         gaps: str = "fill", notes: dict | None = None) -> ImuData:
    """ImuData ("mean-prev") from a vehicle_imu dataset: rate = delta / its own dt."""
    notes = {} if notes is None else notes
    topic = f"vehicle_imu[{instance}]"
    t_us = _stamp_us(data, path, topic)
    keep = _increasing(path, topic, t_us)
    dta_s = np.asarray(data["delta_angle_dt"], dtype=float)[keep] * 1e-6
    dtv_s = np.asarray(data["delta_velocity_dt"], dtype=float)[keep] * 1e-6
    t = seconds(t_us[keep], start_us)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    covered = float(np.sum(dta_s[1:]))
    if t.size < 2 or covered < MIN_COVERAGE * span:
        raise InputError(str(path), f"{topic}.delta_angle_dt", None,
                         f"its delta intervals cover {covered:.4g} s of the {span:.4g} s record "
                         f"({100 * covered / max(span, 1e-300):.3g} %): the topic was logged below the IMU's "
                         f"rate ({t.size} samples); use sensor_combined or a log with the topic at full rate", kind="field")
    if np.any(dta_s <= 0) or np.any(dtv_s <= 0):
        k = int(np.flatnonzero((dta_s <= 0) | (dtv_s <= 0))[0])
        raise InputError(str(path), f"{topic}.delta_angle_dt", None, f"sample {k}: interval is not positive", kind="field")
    w = _vec(data, "delta_angle")[keep] / dta_s[:, None]
    f = _vec(data, "delta_velocity")[keep] / dtv_s[:, None]
    notes["device_id"] = {"gyro": int(data["gyro_device_id"][-1]), "accel": int(data["accel_device_id"][-1])}
    return _finish_imu(path, topic, t, f, w, MEAN_PREV, gaps, notes,
                       imu_names(topic, "timestamp_sample" if "timestamp_sample" in data else "timestamp",
                                 [f"delta_velocity[{i}]" for i in range(3)], [f"delta_angle[{i}]" for i in range(3)]))


def imu_from_sensor_gyro_accel(gyro: dict, accel: dict, start_us: int, *, path="<ulog>", instance: int = 0,
                               gaps: str = "fill", max_step_s: float = MAX_STEP_S,
                               notes: dict | None = None) -> ImuData:
    """ImuData ("instant") from sensor_gyro and sensor_accel datasets of one instance."""
    notes = {} if notes is None else notes
    topic = f"sensor_gyro[{instance}]"
    tg_us = _stamp_us(gyro, path, topic)
    keep = _increasing(path, topic, tg_us)
    t = seconds(tg_us[keep], start_us)
    w = np.column_stack([np.asarray(gyro[c], dtype=float)[keep] for c in "xyz"])
    ta_us = _stamp_us(accel, path, f"sensor_accel[{instance}]")
    ka = _increasing(path, f"sensor_accel[{instance}]", ta_us)
    ta = seconds(ta_us[ka], start_us)
    fa = np.column_stack([np.asarray(accel[c], dtype=float)[ka] for c in "xyz"])
    med = float(np.median(np.diff(t))) if t.size > 1 else np.inf
    if med > max_step_s:
        raise InputError(str(path), f"{topic}.timestamp", None,
                         f"median step {med:.4g} s is longer than {max_step_s:.4g} s: the topic was logged "
                         "too slowly to integrate; use sensor_combined or a log with the topic at full rate", kind="field")
    inside = bridgeable(t, ta)        # no accelerometer invented over its own gaps
    t, w = t[inside], w[inside]
    f = np.column_stack([np.interp(t, ta, fa[:, i]) for i in range(3)])
    notes["device_id"] = {"gyro": int(gyro["device_id"][-1]), "accel": int(accel["device_id"][-1])}
    names = imu_names(topic, "timestamp_sample" if "timestamp_sample" in gyro else "timestamp", (), "xyz")
    names.update({c: ("field", f"sensor_accel[{instance}].{a}") for c, a in zip(C.IMU_ACCEL, "xyz")})
    return _finish_imu(path, topic, t, f, w, INSTANT, gaps, notes, names)


def read_imu(path, instance: int | None = None, *, gaps: str = "fill", notes: dict | None = None,
             option: str = "instance") -> ImuData:
    """An IMU from a ULog file: instance None -> sensor_combined; N -> vehicle_imu[N] (or,
    if the log has no vehicle_imu, sensor_gyro[N] + sensor_accel[N]). option: the keyword
    that asked for the instance, named (kind "option") if the log has no such IMU."""
    if gaps not in GAP_MODES:
        raise ValueError(f"gaps must be one of {GAP_MODES}, got {gaps!r}")
    notes = {} if notes is None else notes
    u = _open(path, notes)
    start = int(u.start_timestamp)
    if instance is None:
        imu = imu_from_sensor_combined(_dataset(u, path, "sensor_combined"), start, path=path, gaps=gaps,
                                       notes=notes)
        sel = [d.data for d in u.data_list if d.name == "sensor_selection"]
        if sel:
            notes["device_id"] = {"gyro": int(sel[0]["gyro_device_id"][-1]),
                                  "accel": int(sel[0]["accel_device_id"][-1])}
        return imu
    topic = "vehicle_imu" if _instances(u, "vehicle_imu") else "sensor_gyro"
    have = _instances(u, topic)
    if instance not in have:
        raise InputError(str(path), option, None,
                         f"the log has no IMU instance {instance} (topic {topic}[{instance}]); its IMU instances: "
                         + (", ".join(f"{i} ({topic}[{i}])" for i in have) or "none"), kind="option")
    if topic == "vehicle_imu":
        return imu_from_vehicle_imu(_dataset(u, path, "vehicle_imu", instance), start, path=path,
                                    instance=instance, gaps=gaps, notes=notes)
    return imu_from_sensor_gyro_accel(_dataset(u, path, "sensor_gyro", instance),
                                      _dataset(u, path, "sensor_accel", instance), start, path=path,
                                      instance=instance, gaps=gaps, notes=notes)


def clip_counters(path, instance: int | None = None) -> dict:
    """The clip counters of an IMU in a ULog file, {field: (t_s, cumulative count)}, as
    aligner.records.saturation.detect takes them: instance None (sensor_combined) -> its
    per-sample accelerometer_clipping / gyro_clipping bits (a bit per axis), counted
    cumulatively; N -> vehicle_imu[N]'s delta_velocity_clipping / delta_angle_clipping
    bits the same way, and vehicle_imu_status[N]'s cumulative accel_clipping[0..2] /
    gyro_clipping[0..2] (summed over the axes). Fields the log lacks are left out."""
    u = _open(path)
    start = int(u.start_timestamp)
    out: dict = {}

    def add(name, t_us, count):
        t = seconds(t_us, start)
        keep = np.concatenate([[True], np.diff(t) > 0])
        out[name] = (t[keep], np.asarray(count, dtype=float)[keep])

    def bits(topic, inst, fields):
        for d in u.data_list:
            if d.name == topic and d.multi_id == inst:
                for f in fields:
                    if f in d.data:
                        add(f"{topic}[{inst}].{f}" if topic != "sensor_combined" else f"{topic}.{f}", _stamp_us(d.data),
                            np.cumsum(np.asarray(d.data[f]) != 0))

    if instance is None:
        bits("sensor_combined", 0, ("accelerometer_clipping", "gyro_clipping"))
        return out
    bits("vehicle_imu", instance, ("delta_velocity_clipping", "delta_angle_clipping"))
    for d in u.data_list:
        if d.name == "vehicle_imu_status" and d.multi_id == instance:
            for f in ("accel_clipping", "gyro_clipping"):
                if f"{f}[0]" in d.data:
                    add(f"vehicle_imu_status[{instance}].{f}", _stamp_us(d.data),
                        sum(np.asarray(d.data[f"{f}[{i}]"], dtype=float) for i in range(3)))
    return out


def list_imus(path) -> list[dict]:
    """Every IMU of a ULog file: [{"instance" (None: sensor_combined, the primary; N:
    vehicle_imu / sensor_gyro instance N), "label", "device_id" (gyro's, or None),
    "rate_hz", "full_rate" (whether read_imu can read it: the samples cover the record),
    "primary"}]; an instance whose device is the primary's is not listed again."""
    u = _open(path)
    sel = [d.data for d in u.data_list if d.name == "sensor_selection"]
    primary_dev = int(sel[0]["gyro_device_id"][-1]) if sel else None
    out = []
    for d in u.data_list:
        if d.name == "sensor_combined" and d.multi_id == 0:
            t = np.asarray(d.data["timestamp"], dtype=np.int64) * 1e-6
            out.append({"instance": None, "label": "sensor_combined", "device_id": primary_dev,
                        "rate_hz": float(1.0 / np.median(np.diff(t))), "full_rate": True, "primary": True})
    topic = "vehicle_imu" if _instances(u, "vehicle_imu") else "sensor_gyro"
    for inst in _instances(u, topic):
        d = _dataset(u, path, topic, inst)
        dev = int(d["gyro_device_id" if topic == "vehicle_imu" else "device_id"][-1])
        if dev == primary_dev and out:
            continue
        t = _stamp_us(d) * 1e-6
        step = float(np.median(np.diff(t))) if t.size > 1 else float("inf")
        if topic == "vehicle_imu":
            span = float(t[-1] - t[0]) if t.size > 1 else 0.0
            full = t.size > 1 and float(np.sum(np.asarray(d["delta_angle_dt"], dtype=float)[1:]) * 1e-6) >= MIN_COVERAGE * span
        else:
            full = step <= MAX_STEP_S
        out.append({"instance": inst, "label": f"{topic}[{inst}]", "device_id": dev, "rate_hz": 1.0 / step,
                    "full_rate": bool(full), "primary": not out})
    return out


# --- master navigation ---------------------------------------------------------------------------
def rpy_from_quaternion(q_wxyz) -> np.ndarray:
    """(N, 4) Hamilton quaternions (w, x, y, z), body to NED -> (N, 3) roll, pitch, yaw, rad."""
    q = np.asarray(q_wxyz, dtype=float)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")[:, ::-1].copy()


def _run(ok: np.ndarray, counters: list, stretch: str = "longest") -> tuple[int, int]:
    """[i0, i1) of the longest (or the last) run where ok holds and no counter changes."""
    change = np.zeros(ok.size, dtype=bool)
    for c in counters:
        change[1:] |= np.diff(np.asarray(c, dtype=np.int64)) != 0
    runs, i0 = [], None
    for i in range(ok.size + 1):
        end = i == ok.size or not ok[i] or change[i]
        if end and i0 is not None:
            runs.append((i0, i))
            i0 = None
        if i < ok.size and ok[i] and i0 is None:
            i0 = i
    if not runs:
        return 0, 0
    if stretch == "last":
        long_enough = [r for r in runs if r[1] - r[0] >= 4]
        return (long_enough or runs)[-1]
    return max(runs, key=lambda r: r[1] - r[0])


def nav_from_ulog_topics(att: dict, lpos: dict, start_us: int, *, gpos: dict | None = None,
                         path="<ulog>", stretch: str = "longest", notes: dict | None = None) -> NavSolution:
    """NavSolution from vehicle_attitude + vehicle_local_position (+ vehicle_global_position).

    stretch: which stretch of valid, reset-free reference to keep: "longest" or "last"
    (the one nearest the end of the log, e.g. to compare with EKF2's final estimates).
    """
    if stretch not in STRETCHES:
        raise ValueError(f"stretch must be one of {STRETCHES}, got {stretch!r}")
    notes = {} if notes is None else notes
    tp_us = _stamp_us(lpos, path, "vehicle_local_position")
    lkeep = _increasing(path, "vehicle_local_position", tp_us)   # duplicates dropped, none going back
    tp_us = tp_us[lkeep]
    n = tp_us.size

    def lp(name, default=None):
        return np.asarray(lpos[name] if name in lpos or default is None else default, dtype=float)[lkeep]

    def flag(name):
        return np.asarray(lpos[name], dtype=bool)[lkeep] if name in lpos else np.ones(n, dtype=bool)

    v = np.column_stack([lp(c) for c in ("vx", "vy", "vz")])
    # validity is what the estimator's flags say; a value that is not finite where the flags
    # say valid is refused below (not skipped: it would move the stretch without a word)
    hflag = flag("v_xy_valid") & flag("xy_valid") & flag("xy_global")
    horizontal = bool(np.any(hflag & np.all(np.isfinite(v[:, :2]), axis=1)))
    ok = flag("v_z_valid") & flag("z_valid")
    if horizontal:
        ok &= hflag
    counters = [lpos[c] for c in ("xy_reset_counter", "z_reset_counter", "vxy_reset_counter", "vz_reset_counter",
                                  "heading_reset_counter") if c in lpos]
    i0, i1 = _run(ok, [np.asarray(c)[lkeep] for c in counters], stretch)
    if i1 - i0 < 4:
        raise InputError(str(path), "vehicle_local_position", None,
                         "no stretch of at least 4 samples with a valid velocity reference and no reset", kind="topic")
    used = ("vx", "vy", "vz", "x", "y", "z") if horizontal else ("vz", "z")
    for name in used:
        vals = lp(name)[i0:i1]
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            k = int(np.flatnonzero(lkeep)[i0 + bad[0]])
            raise InputError(str(path), f"vehicle_local_position.{name}", None,
                             f"sample {k}: value {vals[bad[0]]} is not finite inside the stretch the estimator's "
                             "valid flags mark valid (and no reset counter changes)", kind="field")
    # the attitude's own resets (quat_reset_counter) bound the stretch too
    ta_us = _stamp_us(att, path, "vehicle_attitude")
    keep = _increasing(path, "vehicle_attitude", ta_us)
    ta_us = ta_us[keep]
    q = np.column_stack([np.asarray(att[f"q[{i}]"], dtype=float)[keep] for i in range(4)])
    # no spline across a gap of the local position: the master epochs in it are left out
    inside = bridgeable(ta_us * 1e-6, tp_us[i0:i1] * 1e-6)
    if gpos is not None:  # and within the global position's own span, none of its gaps bridged
        tg_us = _stamp_us(gpos, path, "vehicle_global_position")
        gkeep = _increasing(path, "vehicle_global_position", tg_us)
        tg_us = tg_us[gkeep]
        inside &= bridgeable(ta_us * 1e-6, tg_us * 1e-6)
    if "quat_reset_counter" in att:
        qc = np.asarray(att["quat_reset_counter"], dtype=np.int64)[keep]
        j0, j1 = _run(inside, [qc], "longest")
        inside = np.zeros_like(inside)
        inside[j0:j1] = True
    dropped = int(np.count_nonzero(~inside[int(np.argmax(inside)):len(inside) - int(np.argmax(inside[::-1]))]))
    ta_us, q = ta_us[inside], q[inside]
    if ta_us.size < 4:
        raise InputError(str(path), "vehicle_attitude", None, "fewer than 4 attitude samples in the valid stretch",
                         kind="topic")
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~np.isfinite(norm) | (np.abs(norm - 1.0) > QUAT_NORM_TOL))
    if bad.size:
        k = int(np.flatnonzero(keep)[np.flatnonzero(inside)[bad[0]]])
        raise InputError(str(path), "vehicle_attitude.q", None,
                         f"sample {k}: quaternion {q[bad[0]].tolist()} has norm {norm[bad[0]]:.6g}, not 1 "
                         f"(within {QUAT_NORM_TOL:g}): no attitude", kind="field")
    tp = seconds(tp_us[i0:i1], start_us)
    t = seconds(ta_us, start_us)
    vel = CubicSpline(tp, v[i0:i1], axis=0)(t)
    z = CubicSpline(tp, lp("z")[i0:i1])(t)
    notes["horizontal_reference_valid"] = horizontal
    notes["master_interval_s"] = [float(t[0]), float(t[-1])]
    notes["master_step_s"] = float(np.median(np.diff(t)))
    if dropped:
        notes["master_epochs_in_reference_gaps"] = dropped
    if gpos is not None:
        tg = seconds(tg_us, start_us)
        hkey = "alt_ellipsoid" if "alt_ellipsoid" in gpos else "alt"
        lat = np.deg2rad(np.interp(t, tg, np.asarray(gpos["lat"], dtype=float)[gkeep]))
        lon = np.deg2rad(np.interp(t, tg, np.asarray(gpos["lon"], dtype=float)[gkeep]))
        h = np.interp(t, tg, np.asarray(gpos[hkey], dtype=float)[gkeep])
        notes["position"] = f"vehicle_global_position (lat, lon, {hkey})"
    else:
        ref_lat = lp("ref_lat", np.zeros(lkeep.size))[i1 - 1]
        ref_lon = lp("ref_lon", np.zeros(lkeep.size))[i1 - 1]
        ref_alt = lp("ref_alt", np.zeros(lkeep.size))[i1 - 1]
        if horizontal and not (np.isfinite(ref_lat) and np.isfinite(ref_lon)):
            # a valid horizontal reference without its origin: taking latitude 0 would put
            # the gravity difference (up to 0.05 m/s^2) into the accelerometer z bias
            name = "ref_lat" if not np.isfinite(ref_lat) else "ref_lon"
            raise InputError(str(path), f"vehicle_local_position.{name}", None,
                             f"sample {int(np.flatnonzero(lkeep)[i1 - 1])}: {name} is {float(lp(name)[i1 - 1])} "
                             "while the horizontal reference is flagged valid: no latitude for gravity and the "
                             "Earth's rate; read the position from vehicle_global_position (--nav global)",
                             kind="field")
        if not horizontal:
            ref_lat = ref_lon = 0.0
            notes["position_note"] = ("no valid reference position: latitude taken as 0, so the Earth-rate "
                                      "projection is uncertain by up to 7.3e-5 rad/s")
        if not np.isfinite(ref_alt):
            ref_alt = 0.0
        x = CubicSpline(tp, lp("x")[i0:i1])(t) if horizontal else np.zeros_like(t)
        y = CubicSpline(tp, lp("y")[i0:i1])(t) if horizontal else np.zeros_like(t)
        h = ref_alt - z
        r_n, r_e = radii_m(np.deg2rad(ref_lat))
        lat = np.deg2rad(ref_lat) + x / (r_n + h)
        lon = np.deg2rad(ref_lon) + y / ((r_e + h) * np.cos(lat))
        notes["position"] = "vehicle_local_position (x, y, z from ref_lat, ref_lon, ref_alt)"
    if not horizontal:
        vel[:, :2] = 0.0
        notes["horizontal_reference_note"] = ("vehicle_local_position has no valid horizontal velocity or position "
                                              "(v_xy_valid / xy_valid false): horizontal velocity taken as 0; the "
                                              "accelerometer biases are not determined by this reference (nor is "
                                              "gravity, 9.78 to 9.83 m/s^2 with the latitude unknown)")
    return NavSolution(t_s=t, rpy_rad=rpy_from_quaternion(q), v_ned_mps=vel, lat_rad=lat, lon_rad=lon,
                       h_m=np.asarray(h, dtype=float))


def read_nav(path, nav: str = "local", *, stretch: str = "longest", notes: dict | None = None) -> NavSolution:
    """The autopilot's navigation solution from a ULog file (nav "local" or "global")."""
    if nav not in ("local", "global"):
        raise ValueError(f"nav must be 'local' or 'global', got {nav!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UlogFileWarning)   # read_imu warns of the same file
        u = _open(path, notes)
    gpos = _dataset(u, path, "vehicle_global_position") if nav == "global" else None
    sol = nav_from_ulog_topics(_dataset(u, path, "vehicle_attitude"), _dataset(u, path, "vehicle_local_position"),
                               int(u.start_timestamp), gpos=gpos, path=path, stretch=stretch, notes=notes)
    sol.source = f"{path}:vehicle_attitude"  # type: ignore[attr-defined]  # not a field: the label messages read
    return sol


def nav_names(nav: str = "local") -> dict:
    """aligner.core.data.MasterData.names of the navigation solution read_nav reads."""
    names = {C.TIME: ("field", "vehicle_attitude.timestamp")}
    names.update({c: ("field", "vehicle_attitude.q") for c in C.MASTER_ATTITUDE})
    names.update({c: ("field", f"vehicle_local_position.{v}") for c, v in zip(C.MASTER_VELOCITY, ("vx", "vy", "vz"))})
    pos = (("lat", "lon", "alt") if nav == "global" else ("x", "y", "z"))
    topic = "vehicle_global_position" if nav == "global" else "vehicle_local_position"
    names.update({c: ("field", f"{topic}.{v}") for c, v in zip(C.MASTER_POSITION, pos)})
    return names


def read_ulog(path, slave_imu: int | None = None, master_imu: int | None = None, *, nav: str = "local",
              gaps: str = "fill", stretch: str = "longest") -> UlogRecord:
    """Master and slave from one ULog file.

    slave_imu: None -> sensor_combined, N -> IMU instance N (read_imu). master_imu: None ->
    the master is the autopilot's navigation solution only; N -> it carries IMU instance N
    too (for the IMU-to-IMU method). nav: "local" or "global", stretch: "longest" or
    "last" (read_nav); gaps: "fill" or "error" (module docstring). The notes
    (under "ulog" in the result's extra) say which topics, intervals and validity, and
    (under "stretch", :func:`stretch_notes`) what of the log the stretch leaves out.
    """
    slave_notes: dict = {}
    nav_notes: dict = {}
    slave = read_imu(path, slave_imu, gaps=gaps, notes=slave_notes, option="slave_imu")
    sol = read_nav(path, nav, stretch=stretch, notes=nav_notes)
    mimu = None
    master_notes: dict = {}
    if master_imu is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UlogFileWarning)   # the slave's read warned of the same file
            mimu = read_imu(path, master_imu, gaps=gaps, notes=master_notes, option="master_imu")
    for sub in (nav_notes, master_notes):
        sub.pop("file_warnings", None)
    master = MasterData(nav=sol, imu=mimu, source=f"{path}:vehicle_attitude", names=nav_names(nav))
    validate.check_master(master)      # the one validation layer's ranges, in the log's field names
    validate.check_imu(slave)
    notes = {"file": str(path), "slave": slave_notes, "nav": nav_notes,
             **({"file_warnings": slave_notes.pop("file_warnings")} if "file_warnings" in slave_notes else {}),
             "stretch": stretch_notes(slave.t_s, sol.t_s, None if mimu is None else mimu.t_s, stretch)}
    if master_notes:
        notes["master_imu"] = master_notes
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UlogFileWarning)       # the slave's read warned of the same file
        clips = {"slave": clip_counters(path, slave_imu)}
        if master_imu is not None:
            clips["master"] = clip_counters(path, master_imu)
    return UlogRecord(master=master, slave=slave, notes=notes, clips=clips)


def stretch_notes(slave_t_s, nav_t_s, master_imu_t_s=None, stretch: str = "longest") -> dict:
    """What of the slave's samples the stretch keeps and what it leaves out (s, log time).

    The estimate uses the slave's samples inside the master's span (the navigation's
    stretch, and the master IMU's span when there is one): used_s [first, last] of those
    samples; before_s / after_s [first, last] of the slave samples left out before and
    after it (None when there are none) with their counts samples_before / samples_after.
    """
    t = np.asarray(slave_t_s, dtype=float)
    lo, hi = float(nav_t_s[0]), float(nav_t_s[-1])
    if master_imu_t_s is not None:
        lo, hi = max(lo, float(master_imu_t_s[0])), min(hi, float(master_imu_t_s[-1]))
    inside = (t >= lo) & (t <= hi)
    before, after = t[t < lo], t[t > hi]
    used = t[inside]
    span = (lambda x: [float(x[0]), float(x[-1])] if x.size else None)  # noqa: E731
    return {"rule": f"the {stretch} stretch with a valid reference and no estimator reset",
            "log_s": span(t), "used_s": span(used), "samples_used": int(used.size),
            "before_s": span(before), "samples_before": int(before.size),
            "after_s": span(after), "samples_after": int(after.size)}


# --- EKF2's own estimates ---------------------------------------------------------------------
def ekf2_sensor_bias(path, gyro_device_id: int | None = None) -> dict:
    """EKF2's estimator_sensor_bias at the end of the log for the IMU with this device id.

    Returns {"instance", "t_s", "gyro_device_id", "accel_device_id", "bias_gyro_radps",
    "sigma_bias_gyro_radps", "bias_acc_mps2", "sigma_bias_acc_mps2", "gyro_bias_valid",
    "accel_bias_valid"} (sigma = sqrt of EKF2's variance; body FRD axes; EKF2 subtracts
    the bias from the measurement, the same sign as aligner's). None for the device id:
    instance 0.
    """
    u = _open(path)
    start = int(u.start_timestamp)
    for inst in _instances(u, "estimator_sensor_bias"):
        d = _dataset(u, path, "estimator_sensor_bias", inst)
        if gyro_device_id is not None and int(d["gyro_device_id"][-1]) != int(gyro_device_id):
            continue
        return {
            "instance": inst, "t_s": float(seconds(_stamp_us(d)[-1:], start)[0]),
            "gyro_device_id": int(d["gyro_device_id"][-1]), "accel_device_id": int(d["accel_device_id"][-1]),
            "bias_gyro_radps": _vec(d, "gyro_bias")[-1], "sigma_bias_gyro_radps": np.sqrt(_vec(d, "gyro_bias_variance")[-1]),
            "bias_acc_mps2": _vec(d, "accel_bias")[-1], "sigma_bias_acc_mps2": np.sqrt(_vec(d, "accel_bias_variance")[-1]),
            "gyro_bias_valid": bool(d["gyro_bias_valid"][-1]), "accel_bias_valid": bool(d["accel_bias_valid"][-1]),
        }
    raise InputError(str(path), "estimator_sensor_bias", None,
                     f"no estimator_sensor_bias instance for gyro device id {gyro_device_id}", kind="topic")


def stretch_sentence(stretch: dict) -> str:
    """stretch_notes as one sentence: what of the log was used and what was left out."""
    used = stretch["used_s"]
    text = (f"used {used[0]:.3f}-{used[1]:.3f} s of the log's {stretch['log_s'][0]:.3f}-{stretch['log_s'][1]:.3f} s "
            f"({stretch['samples_used']} slave samples; {stretch['rule']})")
    left = [f"{stretch[k][0]:.3f}-{stretch[k][1]:.3f} s {k.split('_')[0]} it ({stretch['samples_' + k.split('_')[0]]} "
            "samples)" for k in ("before_s", "after_s") if stretch[k] is not None]
    return text + ("; left out " + " and ".join(left) if left else "; nothing left out")


def apply_reference_flags(result, notes: dict):
    """Mark the accelerometer biases unobservable (NaN, flags False) when the ULog master
    had no valid horizontal reference; adds the notes to result.extra["ulog"]. Returns result."""
    nav = notes.get("nav", {})
    if nav.get("horizontal_reference_valid") is False:
        result.observable[OBSERVABLE_BIAS_ACC] = [False, False, False]
        result.bias_acc_mps2 = np.full(3, np.nan)
        result.sigma_bias_acc_mps2 = np.full(3, np.nan)
    result.extra["ulog"] = notes
    return result
