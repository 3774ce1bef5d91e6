"""Plausibility of a master/slave pair: evidence of a unit mistake in data the loaders
accept (every value finite and within its unit's range, aligner.core.validate.LIMITS).

`check_inputs(master, slave)` runs every check below before an estimator starts. A
gross mistake raises InputError naming the file, the column and the likely mistake; a
doubtful record gives a PlausibilityWarning (the command line prints it) and goes on.

- latitude: off the poles by POLE_MARGIN_RAD (NED is singular there).
- time step: the slave's median step must lie in [MIN_STEP_S, MAX_STEP_S] (an IMU
  samples between 1 Hz and 100 kHz), the master's in [MIN_STEP_S, MAX_MASTER_STEP_S]: times in ms read as s give steps of 10 s at 100 Hz,
  times in ns or scaled by 1e-9 steps of 1e-11 s.
- time unit of the master: its positions (lat, lon, h) must move as its velocities
  integrated over t_s say: a warning outside [1/TIME_RATIO, TIME_RATIO] once either
  moves more than MIN_TRAVEL_M, a refusal outside [1/TIME_RATIO_REFUSE, TIME_RATIO_REFUSE]
  once either moves MIN_REFUSE_TRAVEL_M; a ratio near 1e3 says ms, 1e6 us, 1e9 ns.
- gravity: the median magnitude of each IMU's specific force must lie within
  [G_REFUSE_LOW, G_REFUSE_HIGH] g0 (any vehicle that is not in free fall or a centrifuge
  feels about 1 g; warn outside [G_WARN_LOW, G_WARN_HIGH]); about 1 (m/s^2 units
  expected) says g, 3.0 to 3.7 g (refused too) ft/s^2, more than 10 g mg.
- gyro scale: the slave's gyro rates against the master's attitude rates (rotations
  between epochs plus the Earth's rate), fitted as one scale factor over the record
  when the master turns enough (RMS rate variation >= MIN_RATE_VARIATION_RADPS) to
  tell; 180/pi says deg/s under `_radps` names (or master angles in radians under
  `_deg` names), pi/180 the reverse.
- roll and pitch: the slave's specific force against the one the master's attitude and
  velocity predict (gravity's direction in body axes), RMS over the record; a warning
  beyond FORCE_WARN_DEG, a refusal when roll and/or pitch x 180/pi halve it
  (FORCE_FIT_RATIO): the `roll_deg` / `pitch_deg` column holds radians.
- heading: where the ground speed exceeds MIN_SPEED_MPS, the master's yaw against its
  track over ground atan2(ve, vn); when yaw x 180/pi fits the track and yaw does not,
  the `yaw_deg` column holds radians.

A straight, level record carries no rate variation, so the gyro scale check cannot see
a deg/s column there; the gravity, step and time-unit checks need no motion.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from ..core import columns as C
from ..core import earth, validate
from ..core.data import ImuData, MasterData
from ..core.errors import InputError, said, user_name
from ..core.rotations import dcm_from_euler, rotvec_from_dcm
from ..core.units import G0_MPS2

MIN_STEP_S = 1e-5
MAX_STEP_S = 1.0
MIN_TRAVEL_M = 10.0
TIME_RATIO = 1.5
#: refused (not only warned) beyond a factor 10 once the record travels 100 m: a time
#: unit mistake is a factor 1000 or more, GPS noise on a short record a few metres
MIN_REFUSE_TRAVEL_M = 100.0
TIME_RATIO_REFUSE = 10.0
#: the master's navigation may be slower than any IMU (a 0.1-Hz GNSS/INS solution)
MAX_MASTER_STEP_S = 10.0
G_REFUSE_LOW, G_REFUSE_HIGH = 0.25, 5.0
G_WARN_LOW, G_WARN_HIGH = 0.7, 1.5
MIN_RATE_VARIATION_RADPS = 0.02
#: the gyro scale check uses at most this many master epochs (a stride over longer
#: records: the rate between epochs a stride apart is the mean over the stride, which
#: attenuates a 0.25-Hz wing rock by 1.3 % at a stride of 0.36 s, a 10-h record at 100 Hz)
MAX_RATE_EPOCHS = 100_000
#: no warning inside this band: a slow master (a 10-Hz attitude on a PX4 log) fits the
#: slave's rates with k = 0.5 at 0.008 rad/s RMS variation; a unit mistake is k = 57
RATE_SCALE_OK = (0.5, 2.0)
MIN_SPEED_MPS = 5.0
HEADING_WARN_DEG = 30.0
#: the slave's specific force against the master's attitude: consumer accelerometer
#: biases (80 mg) tilt it by 4.6 deg (4.4 to 5.6 deg measured on S1..S4 at consumer
#: grade), so beyond 10 deg something else is wrong
FORCE_WARN_DEG = 10.0
#: refused when roll and/or pitch x 180/pi cut the RMS angle to below this fraction of
#: itself (a units error tracks the attitude; a bias tilt stays whichever scale), once it
#: exceeds FORCE_REFUSE_MIN_DEG
FORCE_FIT_RATIO = 0.5
FORCE_REFUSE_MIN_DEG = 2.0
HEADING_FIT_DEG = 5.0


class PlausibilityWarning(UserWarning):
    """A record that loads but looks doubtful (a unit or axis mistake, maybe)."""


def _warn(text: str) -> None:
    warnings.warn(text, PlausibilityWarning, stacklevel=3)


def _mapped(data, column: str) -> bool:
    """Whether the user named aligner's `column` of `data` otherwise than aligner's own
    layout does (a column map, a log's field): then a unit is declared, not named."""
    kind, name = user_name(data, column)
    return kind != "column" or name not in (column, C.DEGREE_VARIANTS.get(column))


def _head(data, column: str) -> str:
    """"file: column 'x'" (or "field 'x'") for a warning's text."""
    kind, name = user_name(data, column)
    return f"{getattr(data, 'source', '<memory>')}: {kind} {name!r}"


def check_inputs(master: MasterData, slave: ImuData) -> None:
    """Run every check of the module docstring; InputError for a gross mistake."""
    check_ranges(master, slave)
    check_latitude(master)
    check_time_step(slave)
    check_time_step(master, MAX_MASTER_STEP_S)
    check_master_time_unit(master)
    check_gravity(slave)
    if master.imu is not None:
        check_gravity(master.imu, master.source)
    check_attitude(master, slave)  # before the gyro scale: the more specific message
    check_gyro_scale(master, slave)
    check_heading(master)


def check_ranges(master: MasterData, slave: ImuData) -> None:
    """The loaders' checks (times finite and increasing, values finite and within
    aligner.core.validate.LIMITS, latitude off the poles), for containers built in Python
    (which bypass the loaders): the one validation layer's check_master / check_imu."""
    validate.check_master(master)
    validate.check_imu(slave)


def check_latitude(master: MasterData) -> None:
    """InputError at the first master latitude within POLE_MARGIN_RAD of a pole, where the
    NED frame (and every method's strapdown) is singular (aligner.core.validate.check_latitude)."""
    kind, name = user_name(master, C.MASTER_POSITION[0])
    validate.check_latitude(str(master.source), master.nav.lat_rad, name=name, kind=kind)


def _unit_guess(ratio: float) -> str:
    """The time unit whose mistake scales seconds by `ratio` (measured/true)."""
    for factor, unit in ((1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds")):
        if abs(math.log10(ratio / factor)) < 0.3:
            return f"are the times in {unit}? (t_s must be in seconds)"
        if abs(math.log10(ratio * factor)) < 0.3:
            return f"are the times {factor:.0e} times too small? (t_s must be in seconds)"
    return "is t_s in seconds?"


def check_time_step(data, max_step_s: float = MAX_STEP_S) -> float:
    """The median time step, s; InputError outside [MIN_STEP_S, max_step_s]."""
    t = np.asarray(data.nav.t_s if isinstance(data, MasterData) else data.t_s, dtype=float)
    if t.size < 2:
        return math.nan
    step = float(np.median(np.diff(t)))
    if not (MIN_STEP_S <= step <= max_step_s):
        ratio = step / 0.01  # against a 100-Hz record
        raise InputError.about(data, C.TIME, None,
                         f"median time step {step:.6g} s ({1 / step:.6g} Hz) is outside "
                         f"{MIN_STEP_S:g} .. {max_step_s:g} s, where every IMU (and navigation "
                         "solution) samples; " + _unit_guess(ratio))
    return step


def check_master_time_unit(master: MasterData) -> None:
    """The master's positions against its velocities integrated over t_s."""
    nav = master.nav
    t = np.asarray(nav.t_s, dtype=float)
    v = np.asarray(nav.v_ned_mps, dtype=float)
    lat = np.asarray(nav.lat_rad, dtype=float)
    lon = np.unwrap(np.asarray(nav.lon_rad, dtype=float))
    h = np.asarray(nav.h_m, dtype=float)
    rn, re = earth.radii_m(float(np.mean(lat)))
    hm = float(np.mean(h))
    d_pos = np.array([(lat[-1] - lat[0]) * (rn + hm),
                      (lon[-1] - lon[0]) * (re + hm) * math.cos(float(np.mean(lat))),
                      -(h[-1] - h[0])])
    d_vel = np.trapezoid(v, t, axis=0) if hasattr(np, "trapezoid") else getattr(np, "trapz")(v, t, axis=0)
    a, b = float(np.linalg.norm(d_pos)), float(np.linalg.norm(d_vel))
    if max(a, b) < MIN_TRAVEL_M:
        return
    ratio = b / a if a > 0 else math.inf  # velocity-integrated over position-measured
    if 1 / TIME_RATIO <= ratio <= TIME_RATIO:
        return
    if not math.isfinite(ratio) or ratio == 0:
        guess = "are lat/lon in radians and h in metres, t_s in seconds?"
    else:
        guess = _unit_guess(ratio)
    text = (f"the velocities integrated over t_s travel {b:.4g} m but the positions (lat, lon, h) "
            f"move {a:.4g} m (ratio {ratio:.3g}); " + guess)
    if max(a, b) >= MIN_REFUSE_TRAVEL_M and not (1 / TIME_RATIO_REFUSE <= ratio <= TIME_RATIO_REFUSE):
        raise InputError.about(master, C.TIME, None, text)
    _warn(f"{_head(master, C.TIME)}: {text}")


def check_gravity(imu: ImuData, path: str | None = None) -> None:
    """The median specific-force magnitude against 1 g. path: the file to name, if not
    imu.source."""
    path = str(path or getattr(imu, "source", "<memory>"))
    f = np.asarray(imu.f_b_mps2, dtype=float)
    mag = float(np.median(np.linalg.norm(f, axis=1))) / G0_MPS2
    if G_WARN_LOW <= mag <= G_WARN_HIGH:
        return
    axis = int(np.argmax(np.median(np.abs(f), axis=0)))
    col = C.IMU_ACCEL[axis]
    kind, name = user_name(imu, col)
    ft = abs(math.log10(mag / 3.28084)) < 0.05  # 3.0 .. 3.7 g: the ratio ft/m, sustained
    # a column map or a log declares its units: the remedy is the declaration
    expected = "declared m/s^2" if _mapped(imu, col) else "m/s^2 expected"
    if mag < G_REFUSE_LOW and abs(math.log10(mag * G0_MPS2)) < 0.15:
        hint = f"the specific force is about 1: are the accelerometer {kind}s in g? ({expected})"
    elif ft:
        hint = f"are the accelerometer {kind}s in ft/s^2? ({expected})"
    elif mag > 10:
        hint = f"is {said(imu, col)} (or another accelerometer {kind}) in mg? ({expected})"
    else:
        hint = f"is an accelerometer {kind} in another unit (g, mg, ft/s^2), or scaled?"
    text = (f"the median specific force is {mag:.3g} g ({mag * G0_MPS2:.4g} m/s^2, largest on "
            f"{said(imu, col)}); a vehicle feels about 1 g; " + hint)
    if G_REFUSE_LOW <= mag <= G_REFUSE_HIGH and not ft:
        _warn(f"{path}: {text}")
        return
    raise InputError(path, name, None, text, kind=kind)


def _master_rates(master: MasterData):
    """The master's angular rate w_ib^b (attitude rotations between its epochs plus the
    Earth's rate in body axes) at the midpoints of its epochs; times, rates."""
    nav = master.nav
    stride = max(1, len(nav.t_s) // MAX_RATE_EPOCHS)
    t = np.asarray(nav.t_s, dtype=float)[::stride]
    c_bn = dcm_from_euler(np.asarray(nav.rpy_rad, dtype=float)[::stride])
    # body axes, rad/s: the rotation C_b^n(k)^T C_b^n(k+1) between neighbouring epochs
    rel = rotvec_from_dcm(np.einsum("nji,njk->nik", c_bn[:-1], c_bn[1:])) / np.diff(t)[:, None]
    lat = np.asarray(nav.lat_rad, dtype=float)[::stride]
    w_ie_n = np.column_stack([earth.OMEGA_IE_RADPS * np.cos(lat), 0 * lat, -earth.OMEGA_IE_RADPS * np.sin(lat)])
    w_ie_b = np.einsum("nji,nj->ni", c_bn, w_ie_n)
    return 0.5 * (t[:-1] + t[1:]), rel + 0.5 * (w_ie_b[:-1] + w_ie_b[1:])


def check_gyro_scale(master: MasterData, slave: ImuData) -> None:
    """One scale factor between the slave's gyro and the master's attitude rates."""
    tm, wm = _master_rates(master)
    ts = np.asarray(slave.t_s, dtype=float)
    inside = (tm >= ts[0]) & (tm <= ts[-1])
    if inside.sum() < 10:
        return
    tm, wm = tm[inside], wm[inside]
    ws = np.column_stack([np.interp(tm, ts, slave.w_ib_b_radps[:, j]) for j in range(3)])
    dm, ds = wm - wm.mean(axis=0), ws - ws.mean(axis=0)
    rms = float(np.sqrt(np.mean(np.sum(dm * dm, axis=1))))
    if rms < MIN_RATE_VARIATION_RADPS:
        return
    k = float(np.sum(dm * ds) / np.sum(dm * dm))
    if RATE_SCALE_OK[0] <= k <= RATE_SCALE_OK[1]:
        return
    deg = 180 / math.pi
    head = (f"the slave's gyro rates vary {k:.4g} times as much as the master's attitude rates "
            f"(fitted over {tm.size} epochs, master RMS rate variation {rms:.3g} rad/s)")
    mapped = _mapped(slave, C.IMU_GYRO[0]) or _mapped(master, C.MASTER_ATTITUDE[0])
    if abs(k / deg - 1) < 0.1:
        raise InputError.about(slave, C.IMU_GYRO[0], None, head + (
            ": the gyro values seem to be deg/s where rad/s is declared, or the master's attitude radians "
            "where degrees are declared" if mapped else
            ": the gyro columns seem to hold deg/s under '_radps' names (name them '_degps'), or the "
            "master's attitude holds radians under '_deg' names"), other_path=master.source)
    if abs(k * deg - 1) < 0.1:
        raise InputError.about(slave, C.IMU_GYRO[0], None, head + (
            ": the gyro values seem to be rad/s where deg/s is declared, or the master's attitude degrees "
            "where radians are declared" if mapped else
            ": the gyro columns seem to hold rad/s under '_degps' names, or the master's attitude holds "
            "degrees under '_rad' names"), other_path=master.source)
    _warn(f"{slave.source}: {head}; a scale factor, a sign or an axis mistake?")


def _force_angles_deg(rpy, t, v, lat, h, f_slave) -> np.ndarray:
    """Angle, deg, between the slave's specific force and the one the master's attitude
    and velocity predict, C_b^n^T (dv/dt - g), at each master epoch (Coriolis and
    transport terms, ~0.01 m/s^2, neglected)."""
    f_n = np.gradient(v, t, axis=0) - earth.gravity_ned_mps2(lat, h)
    f_pred = np.einsum("nji,nj->ni", dcm_from_euler(rpy), f_n)      # C_b^n^T f_n
    num = np.sum(f_pred * f_slave, axis=1)
    den = np.linalg.norm(f_pred, axis=1) * np.linalg.norm(f_slave, axis=1)
    return np.degrees(np.arccos(np.clip(num / np.where(den > 0, den, np.inf), -1.0, 1.0)))


def check_attitude(master: MasterData, slave: ImuData) -> None:
    """The slave's specific force against the master's roll and pitch (gravity's
    direction in body axes); refused when roll or pitch x 180/pi fits and they do not."""
    nav = master.nav
    stride = max(1, len(nav.t_s) // MAX_RATE_EPOCHS)
    t = np.asarray(nav.t_s, dtype=float)[::stride]
    ts = np.asarray(slave.t_s, dtype=float)
    inside = (t >= ts[0]) & (t <= ts[-1])
    if inside.sum() < 10:
        return
    rpy = np.asarray(nav.rpy_rad, dtype=float)[::stride][inside]
    v = np.asarray(nav.v_ned_mps, dtype=float)[::stride][inside]
    if not np.any(v):
        return  # a placeholder velocity (an IMU-only master: attitude but no velocity)
    lat = np.asarray(nav.lat_rad, dtype=float)[::stride][inside]
    h = np.asarray(nav.h_m, dtype=float)[::stride][inside]
    t = t[inside]
    f = np.column_stack([np.interp(t, ts, slave.f_b_mps2[:, j]) for j in range(3)])

    def rms(a):
        return float(np.sqrt(np.mean(a * a)))

    off = rms(_force_angles_deg(rpy, t, v, lat, h, f))
    fits = []
    for cols in ((0,), (1,), (0, 1)):
        scaled = rpy.copy()
        scaled[:, cols] = np.degrees(rpy[:, cols])
        fits.append((rms(_force_angles_deg(scaled, t, v, lat, h, f)), len(cols), cols))
    best, _, cols = min(fits)        # on a tie (a zero roll scales to zero) the fewer columns
    text = (f"the slave's specific force points {off:.3g} deg (RMS) away from the direction the master's "
            "roll, pitch and velocity predict")
    if off > FORCE_REFUSE_MIN_DEG and best < FORCE_FIT_RATIO * off:
        ours = [C.MASTER_ATTITUDE[i] for i in cols]
        kind, first = user_name(master, ours[0])
        if any(_mapped(master, c) for c in ours):
            name = " and ".join(said(master, c) for c in ours)
            remedy = f"{name} seem to hold radians where degrees are declared"
        else:
            first = C.DEGREE_VARIANTS[ours[0]]
            name = " and ".join(C.DEGREE_VARIANTS[c] for c in ours)
            remedy = f"the {name} column(s) seem to hold radians (name them '_rad')"
        raise InputError(master.source, first, None, text + f", but with {name} x 180/pi only {best:.2g} deg: "
                         + remedy, other_path=slave.source, kind=kind)
    if off > FORCE_WARN_DEG:
        _warn(f"{master.source}: {text}; wrong axes, attitude units or a large mounting misalignment?")


def check_heading(master: MasterData) -> None:
    """The master's yaw against its track over ground, where it moves."""
    nav = master.nav
    v = np.asarray(nav.v_ned_mps, dtype=float)
    moving = np.hypot(v[:, 0], v[:, 1]) > MIN_SPEED_MPS
    if moving.sum() < 10:
        return
    track = np.arctan2(v[moving, 1], v[moving, 0])
    yaw = np.asarray(nav.rpy_rad, dtype=float)[moving, 2]

    def median_abs_deg(a):
        return float(np.degrees(np.median(np.abs(np.angle(np.exp(1j * a))))))

    off = median_abs_deg(yaw - track)
    if off <= HEADING_WARN_DEG:
        return
    off_scaled = median_abs_deg(np.degrees(yaw) - track)
    text = (f"the yaw differs from the track over ground atan2(ve, vn) by {off:.3g} deg (median over "
            f"{int(moving.sum())} epochs above {MIN_SPEED_MPS:g} m/s)")
    if off_scaled < HEADING_FIT_DEG:
        yaw = C.MASTER_ATTITUDE[2]
        kind, name = user_name(master, yaw)
        if _mapped(master, yaw):
            remedy = f"{said(master, yaw)} seems to hold radians where degrees are declared"
        else:
            name = C.DEGREE_VARIANTS[yaw]
            remedy = f"the {name!r} column seems to hold radians (name it {yaw!r})"
        raise InputError(master.source, name, None,
                         text + f", but yaw x 180/pi fits the track to {off_scaled:.2g} deg: " + remedy, kind=kind)
    _warn(f"{master.source}: {text}; wrong yaw convention or unit, or a vehicle moving sideways?")
