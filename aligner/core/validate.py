"""The one validation layer: the physical range of every input quantity, and the checks
that every reader (aligner.io.csv_files, column_map, ulog, rosbag, dataflash) and the
online API (aligner.online) pass their values through before anything is computed.

Every check raises aligner.core.errors.InputError naming the file or stream, the column
or field as the user named it (ImuData.names / MasterData.names, or the `name` given),
the line (a file) or the time (a stream), the value and the range:

- time: every stamp finite, strictly increasing.
- each quantity: finite and within LIMITS (|value| <= limit, SI units: rad, rad/s, m/s^2,
  m/s, m; and >= LOWER's bound: a height above -12 km); angles get ANGLE_SLACK_RAD for
  values rounded when written.
- latitude: off the poles by POLE_MARGIN_RAD (NED is singular there).
- quaternions (ULog, bags): finite, norm within QUATERNION_NORM_TOL of 1.

Entry points: check_imu(imu) and check_master(master) for containers (what a reader of a
log builds: call them on what it returns, as aligner.io.ulog and aligner.io.rosbag do);
check_column / check_times for one array of a table; check_imu_sample / check_nav_sample
for one sample of a live stream; check_quaternions for attitude quaternions; range_detail
for the message text of a value out of range (the CSV reader's, with its unit hints).
The C runtime (c/aligner_ins.h, ALIGNER_MAX_*) refuses at the same limits.
"""
from __future__ import annotations

import math

import numpy as np

from . import columns as C
from .earth import POLE_MARGIN_RAD
from .errors import InputError, user_name

#: Largest magnitude accepted per column, in SI units (rad, rad/s, m/s^2). Beyond these a
#: value cannot be in the column's unit; typically it is degrees (or deg/s, or mg):
#: roll in (-pi, pi], pitch in [-pi/2, pi/2], latitude in [-pi/2, pi/2] by definition;
#: yaw and longitude may use either the (-pi, pi] or the [0, 2 pi) convention, hence 2 pi.
#: Gyro: 50 rad/s = 2865 deg/s is above the full-scale range of every common IMU gyro
#: (MEMS parts top out at 2000 deg/s = 34.9 rad/s, navigation gyros far lower), while a
#: deg/s column on a manoeuvring vehicle soon exceeds it. Accelerometer: 600 m/s^2 =
#: 61 g is above tactical (+-50 g) and MEMS (+-16 g) ranges, and a column in mg reads
#: about 1000 at rest. A value within these limits may still be in the wrong unit (5 deg/s
#: read as rad/s passes); the limits catch what can be caught without a model.
#: Velocity: 12 km/s is above the Earth's escape velocity (11.2 km/s); height: 1000 km is
#: above every orbit a strapdown NED navigation serves. Both catch absurd values such as
#: 1e300 that would poison every estimate downstream.
LIMITS = {
    "roll_rad": (math.pi, "pi"),
    "pitch_rad": (math.pi / 2, "pi/2"),
    "yaw_rad": (2 * math.pi, "2 pi"),
    "lat_rad": (math.pi / 2, "pi/2"),
    "lon_rad": (2 * math.pi, "2 pi"),
    **{c: (50.0, "50 rad/s") for c in C.IMU_GYRO},
    **{c: (1.2e4, "12 km/s") for c in C.MASTER_VELOCITY},
    C.MASTER_POSITION[2]: (1e6, "1000 km"),
    **{c: (600.0, "600 m/s^2") for c in C.IMU_ACCEL},
}
#: lowest value accepted per column, where it is not -limit: a height below the deepest
#: ocean (11 km) is no height a vehicle navigates at (the C runtime's ALIGNER_MIN_HEIGHT_M)
LOWER = {C.MASTER_POSITION[2]: (-1.2e4, "-12 km")}
#: slack on the angle limits for values rounded when written (pi to 10 digits is
#: 3.1415926536 > pi by 1e-11); far below any real attitude.
ANGLE_SLACK_RAD = 1e-9
#: an attitude quaternion's norm may differ from 1 by float32 rounding and a writer's
#: loose normalisation (1e-3 seen in bags); 0.01 is far beyond both and refuses a zero or
#: garbage quaternion, whose normalised rotation would be arbitrary
QUATERNION_NORM_TOL = 0.01
#: the remedy for degrees in a radian column (aligner.io.column_map puts its own remedy in
#: its place: a map declares the unit)
DEGREE_HINT = "if it is in degrees, name the column "

_DEG_TO_RAD = {deg: rad for rad, deg in C.DEGREE_VARIANTS.items()}


def limit_of(column: str) -> float:
    """The largest |value| accepted in aligner column `column` (SI), slack included;
    inf for a column without a limit (time)."""
    if column not in LIMITS:
        return math.inf
    return LIMITS[column][0] + (ANGLE_SLACK_RAD if column.endswith("_rad") else 0.0)


def out_of_range(column: str, values) -> np.ndarray:
    """Booleans: the values (SI) of aligner column `column` not finite or outside its range."""
    a = np.asarray(values, dtype=float)
    limit = limit_of(column)
    # |a| <= a finite limit is False for a NaN or an infinity too: one comparison, the
    # same booleans as not finite or beyond the limit
    bad = ~(np.abs(a) <= limit) if math.isfinite(limit) else ~np.isfinite(a)
    if column in LOWER:
        bad |= a < LOWER[column][0]
    return bad


def first_bad(column: str, values) -> int | None:
    """Index of the first value of `values` (SI) that is not finite or outside column's
    range, else None."""
    bad = out_of_range(column, values)
    if bad.size == 0:
        return None
    k = int(np.argmax(bad))          # the first True, or 0 when there is none
    return k if bad.flat[k] else None


def range_detail(column: str, value: float, name: str | None = None, *, stream: bool = False) -> str:
    """What is wrong with `value` of aligner column `column` (as written, in the unit the
    user's `name` says: a `_deg` / `_degps` name holds degrees): "value ... is not finite"
    or out of range with the range and a hint at the likely unit. stream: the value is an
    argument of a live stream's call (aligner.online), which takes SI units: the hint
    says so instead of naming a column."""
    raw = float(value)
    if not math.isfinite(raw):
        return f"value {raw} is not finite"
    limit, text = LIMITS[column]
    qty = column.split("_")[0]
    if name in _DEG_TO_RAD:
        unit = "deg/s" if name.endswith("_degps") else "deg"
        return (f"value {raw:.6g} {unit} is out of range "
                f"(|{qty}| <= {text} = {np.rad2deg(limit):.6g} {unit})")
    if column in LOWER:
        return f"value {raw:.6g} m is out of range ({LOWER[column][1]} <= {qty} <= {text})"
    if column in C.MASTER_VELOCITY:
        return f"value {raw:.6g} m/s is out of range (|{qty}| <= {text})"
    if column in C.IMU_ACCEL:
        return (f"value {raw:.3g} cannot be m/s^2 (|{qty}| > {text}, 61 g); "
                + ("is it in another unit (mg, ft/s^2)?" if stream else "is the column in another unit (mg, ft/s^2)?"))
    unit = "rad/s" if column in C.IMU_GYRO else "radians"
    if stream:
        return f"value {raw:.3g} cannot be {unit} (|{qty}| > {text}); is it in degrees? (the call takes {unit})"
    deg = C.DEGREE_VARIANTS.get(column)
    return f"value {raw:.3g} cannot be {unit} (|{qty}| > {text}); {DEGREE_HINT}{deg!r}"


def check_column(source: str, column: str, values, *, name: str | None = None, kind: str = "column",
                 row0: int = 0, raw=None, detail=range_detail, t_s=None) -> None:
    """InputError at the first value of aligner column `column` that is not finite or out
    of range. values: SI; raw: the values as written (default: values), quoted in the
    message; name/kind: the user's name for the column (default: aligner's); row0: data
    rows before values[0] (the message quotes row row0 + k + 1); detail: the message
    text of (column, raw value, name); t_s: the samples' times, for the message of a binary
    log's stream (which has no lines)."""
    k = first_bad(column, values)
    if k is None:
        return
    shown = np.asarray(values if raw is None else raw, dtype=float)[k]
    name = column if name is None else name
    text = detail(column, float(shown), name) if column in LIMITS else f"value {float(shown)} is not finite"
    at = None if t_s is None or not math.isfinite(float(t_s[k])) else float(t_s[k])
    raise InputError(source, name, row0 + k + 1, text, kind=kind, t_s=at)


def check_times(source: str, t_s, *, name: str = C.TIME, kind: str = "column", row0: int = 0,
                shown=None) -> None:
    """InputError at the first time stamp that is not finite or not after the previous one
    (time must increase strictly). shown(k) -> str: the text of stamp k (default: repr)."""
    t = np.asarray(t_s, dtype=float)
    k = first_bad(C.TIME, t)
    if k is not None:
        raise InputError(source, name, row0 + k + 1, f"value {float(t[k])} is not finite", kind=kind)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        text = shown or (lambda i: repr(float(t[i])))
        raise InputError(source, name, row0 + k + 1, f"time {text(k)} s is not after {text(k - 1)} s: "
                         "time must increase strictly", kind=kind)


def check_latitude(source: str, lat_rad, *, name: str = C.MASTER_POSITION[0], kind: str = "column",
                   row0: int = 0, t_s: float | None = None) -> None:
    """InputError at the first latitude within POLE_MARGIN_RAD of a pole."""
    lat = np.atleast_1d(np.asarray(lat_rad, dtype=float))
    bad = np.flatnonzero(np.abs(lat) >= math.pi / 2 - POLE_MARGIN_RAD)
    if bad.size:
        k = int(bad[0])
        raise InputError(source, name, None if t_s is not None else row0 + k + 1,
                         f"latitude {math.degrees(float(lat[k])):.9g} deg is within {POLE_MARGIN_RAD:g} rad of "
                         "a pole, where the NED frame is singular; aligner cannot navigate there", kind=kind, t_s=t_s)


def _check_data(data, columns, arrays) -> None:
    source = str(getattr(data, "source", "<memory>"))
    kind, name = user_name(data, C.TIME)
    check_times(source, arrays[0], name=name, kind=kind)
    for c, a in zip(columns[1:], arrays[1:]):
        kind, name = user_name(data, c)
        check_column(source, c, a, name=name, kind=kind, t_s=arrays[0])


def check_imu(imu) -> None:
    """An ImuData's times (finite, increasing) and values (finite, LIMITS), messages in the
    names the user knows (imu.names)."""
    f = np.asarray(imu.f_b_mps2, dtype=float).reshape(-1, 3)
    w = np.asarray(imu.w_ib_b_radps, dtype=float).reshape(-1, 3)
    _check_data(imu, C.IMU, [imu.t_s, *f.T, *w.T])


def check_master(master) -> None:
    """A MasterData's navigation (times, values, latitude off the poles) and its IMU, if any."""
    nav = master.nav
    _check_data(master, C.MASTER_NAV, [nav.t_s, *np.asarray(nav.rpy_rad, dtype=float).reshape(-1, 3).T,
                                       *np.asarray(nav.v_ned_mps, dtype=float).reshape(-1, 3).T,
                                       nav.lat_rad, nav.lon_rad, nav.h_m])
    kind, name = user_name(master, C.MASTER_POSITION[0])
    check_latitude(str(master.source), nav.lat_rad, name=name, kind=kind)
    if master.imu is not None:
        check_imu(master.imu)


def check_quaternions(source: str, name: str, q, *, kind: str = "field", row0: int = 0) -> None:
    """InputError at the first (N, 4) quaternion that is not finite or whose norm is not 1
    within QUATERNION_NORM_TOL."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1) | ~(np.abs(norm - 1.0) <= QUATERNION_NORM_TOL))
    if bad.size:
        k = int(bad[0])
        raise InputError(source, name, row0 + k + 1, f"quaternion {q[k].tolist()} has norm {norm[k]:.6g}; an "
                         f"attitude quaternion has norm 1 (within {QUATERNION_NORM_TOL:g})", kind=kind)


def _check_sample(stream: str, t_s: float, fields) -> None:
    if not math.isfinite(t_s):
        raise InputError(stream, "t_s", None, f"time stamp {t_s!r} is not finite", kind="field")
    for field_name, column, value in fields:
        v = float(value)
        if out_of_range(column, [v])[0]:
            raise InputError(stream, field_name, None, range_detail(column, v, stream=True) if column in LIMITS
                             else f"value {v} is not finite", kind="field", t_s=t_s)


def check_imu_sample(stream: str, t_s: float, f_b_mps2, w_ib_b_radps, *, names=("f_b_mps2", "w_ib_b_radps")) -> None:
    """One IMU sample of a live stream (aligner.online): InputError naming the stream, the
    argument's component ("f_b_mps2[2]") and the time."""
    f, w = (np.asarray(a, dtype=float).reshape(3) for a in (f_b_mps2, w_ib_b_radps))
    _check_sample(stream, float(t_s),
                  [(f"{names[0]}[{i}]", C.IMU_ACCEL[i], f[i]) for i in range(3)]
                  + [(f"{names[1]}[{i}]", C.IMU_GYRO[i], w[i]) for i in range(3)])


def check_nav_sample(stream: str, t_s: float, rpy_rad, v_ned_mps, lat_rad: float, lon_rad: float, h_m: float) -> None:
    """One navigation solution of a live stream (aligner.online), as check_imu_sample; the
    latitude off the poles too."""
    rpy, v = (np.asarray(a, dtype=float).reshape(3) for a in (rpy_rad, v_ned_mps))
    _check_sample(stream, float(t_s),
                  [(f"rpy_rad[{i}]", C.MASTER_ATTITUDE[i], rpy[i]) for i in range(3)]
                  + [(f"v_ned_mps[{i}]", C.MASTER_VELOCITY[i], v[i]) for i in range(3)]
                  + [("lat_rad", C.MASTER_POSITION[0], lat_rad), ("lon_rad", C.MASTER_POSITION[1], lon_rad),
                     ("h_m", C.MASTER_POSITION[2], h_m)])
    check_latitude(stream, lat_rad, name="lat_rad", kind="field", t_s=float(t_s))
