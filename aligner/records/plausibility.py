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
- velocity and height units: the master's horizontal positions against its horizontal
  velocity integrated, its height against its vertical velocity integrated, each one
  scale factor over the record; near a unit factor (knots, km/h, ft/s; feet) refused,
  else beyond UNIT_WARN_BAND warned (MIN_UNIT_TRAVEL_M, MIN_VERTICAL_TRAVEL_M).
- axes: per slave axis, its specific force against the master's predicted one and its
  rate against the master's attitude rate; a flipped axis (k below AXIS_FLIP_BELOW) or
  an accelerometer axis in g refused (check_axes, the false-alarm bound at its constants).
- attitude units: roll and pitch x 180/pi, x pi/180 or x 1e-3 (ATTITUDE_SCALES) against
  gravity's direction; the master's attitude rates 1000 times the gyros' (mrad).

A straight, level record carries no rate variation, so the gyro scale check cannot see
a deg/s column there; the gravity, step and time-unit checks need no motion.
"""
from __future__ import annotations

import math
import warnings
import weakref

import numpy as np

from ..core import columns as C
from ..core import earth, validate
from ..core.data import ImuData, MasterData
from ..core.errors import InputError, said, user_name
from ..core.reductions import column_means, column_stds, column_sums, median_step_s
from ..core.rotations import dcm_from_euler, step_rotations
from ..core.units import G0_MPS2
from .glitch_rates import interp_columns, transposed_matvec3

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

#: the master's velocity and height against its positions, fitted as one scale factor k
#: (position displacement over the velocity integrated, least squares over the record):
#: a unit mistake is a known factor (knots read as m/s: k = 1/1.944; km/h: 1/3.6; ft/s:
#: 0.3048; height in ft: k = 3.281 on the vertical). The fit's error is the position
#: noise over the travel: GNSS noise of a few metres over MIN_UNIT_TRAVEL_M (100 m)
#: moves k by a few per cent, a navigation solution's own position and velocity agree far
#: better; so a k within UNIT_FIT_TOL (10 %) of a unit factor and outside the warning band
#: cannot be noise (the nearest unit factor, 1.944, is 94 % away from 1), and is refused
MIN_UNIT_TRAVEL_M = 100.0
#: the vertical needs less: a height in ft on a 30-m climb gives k = 3.28, and noise of
#: 5 m RMS on h moves k by at most 5 / 30 = 0.17 at the end of the climb, 0.1 over it
MIN_VERTICAL_TRAVEL_M = 30.0
UNIT_FIT_TOL = 0.1
#: k outside this band (and near no unit factor) is only warned: a scale, not a unit
UNIT_WARN_BAND = (0.8, 1.25)
#: (k, what the velocity columns hold) for a velocity unit read as m/s
VELOCITY_UNIT_FACTORS = ((1 / 1.9438444924406046, "knots"), (1 / 3.6, "km/h"), (0.3048, "ft/s"),
                         (1 / 0.3048, "m/s where ft/s is declared"), (1.9438444924406046, "m/s where knots is declared"),
                         (3.6, "m/s where km/h is declared"))
#: (k, what the height column holds) for a height unit read as m
HEIGHT_UNIT_FACTORS = ((1 / 0.3048, "feet"), (0.3048, "metres where feet are declared"), (1e-3, "kilometres"),
                       (1e3, "metres where kilometres are declared"))

#: per-axis sign and scale of the slave against the master. Accelerometer: the slave's
#: specific force on each axis against the one the master's attitude and velocity
#: predict, fitted uncentred, k_j = sum(f_pred_j f_j) / sum(f_pred_j^2), on an axis whose
#: predicted force has an RMS of at least MIN_AXIS_FORCE_MPS2. A sound axis gives k_j =
#: 1 + e with |e| <= b / RMS + theta g / RMS: a consumer bias b <= 80 mg (0.78 m/s^2)
#: over 2 m/s^2 is 0.39, a 5-deg misalignment coupling gravity (0.86 m/s^2) 0.43, noise
#: averaged over the record far less: |e| < 0.83. A flipped axis gives -1 + e. Gyro: the
#: slave's rate on each axis against the master's attitude rates, fitted centred (a
#: consumer gyro bias of 20 deg/s would swamp an uncentred fit), on an axis whose rate
#: varies by at least MIN_AXIS_RATE_VARIATION_RADPS RMS and at least AXIS_SHARE of the
#: largest axis's variation (so the coupling of a 5-deg misalignment from the other axes
#: stays below 0.087 / AXIS_SHARE = 0.35 of it): |e| < 0.35 plus noise. A sound axis of
#: any grade has k_j > 0.17; a k_j below AXIS_FLIP_BELOW (-0.5) is a flip and refused.
#: Not at 0: a slave that does not follow the master at all (a wrong time base, the QDR
#: DOTs against their drone's 10-Hz attitude) fits k_j = 0 +- 0.2 on real records, and is
#: the consistency check's and the gyro scale warning's to flag, not a flip. An
#: accelerometer axis with AXIS_FLIP_BELOW <= k_j < AXIS_WARN_BELOW is warned; about 1/g0
#: (an axis in g) is refused.
AXIS_FLIP_BELOW = -0.5
MIN_AXIS_FORCE_MPS2 = 2.0
MIN_AXIS_RATE_VARIATION_RADPS = 0.05
AXIS_SHARE = 0.25
#: warned below this: under any sound axis (1 - 0.83 = 0.17 at worst, a consumer slave
#: mounted 5 deg off gives 0.27 on S1's forward axis), above a flip or a unit
AXIS_WARN_BELOW = 0.15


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
    # the time unit's warning (not its refusal) waits for the velocity and height units: a
    # velocity in knots also makes the velocities travel other than the positions, and
    # is refused by name; the time warning before it would point at t_s
    deferred: list[str] = []
    check_master_time_unit(master, deferred)
    check_velocity_unit(master)
    check_height_unit(master)
    for text in deferred:
        _warn(text)
    check_gravity(slave)
    if master.imu is not None:
        check_gravity(master.imu, master.source)
    check_attitude(master, slave)  # before the gyro scale: the more specific message
    check_gyro_scale(master, slave)
    check_axes(master, slave)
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
    step = median_step_s(t)
    if not (MIN_STEP_S <= step <= max_step_s):
        ratio = step / 0.01  # against a 100-Hz record
        raise InputError.about(data, C.TIME, None,
                         f"median time step {step:.6g} s ({1 / step:.6g} Hz) is outside "
                         f"{MIN_STEP_S:g} .. {max_step_s:g} s, where every IMU (and navigation "
                         "solution) samples; " + _unit_guess(ratio))
    return step


def check_master_time_unit(master: MasterData, deferred: list | None = None) -> None:
    """The master's positions against its velocities integrated over t_s: InputError for a
    time unit's factor, else a warning outside TIME_RATIO (appended to `deferred`
    instead, when given, for the caller to warn later)."""
    nav = master.nav
    t = np.asarray(nav.t_s, dtype=float)
    v = np.asarray(nav.v_ned_mps, dtype=float)
    lat = np.asarray(nav.lat_rad, dtype=float)
    lon = unwrapped(np.asarray(nav.lon_rad, dtype=float))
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
    if deferred is not None:
        deferred.append(f"{_head(master, C.TIME)}: {text}")
        return
    _warn(f"{_head(master, C.TIME)}: {text}")


def row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) the dot product of each row of a and b (N, k): numpy.sum(a * b, axis=1) bit for
    bit (the products summed from the first column on, as numpy sums a row this short;
    tests/test_plausibility_units.py), by k elementwise passes over the columns instead of
    a reduction along rows of k, which costs about 20 times as much."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.ndim != 2 or a.shape != b.shape or not 1 <= a.shape[1] <= 7:
        return np.sum(a * b, axis=1)
    out = a[:, 0] * b[:, 0]
    for j in range(1, a.shape[1]):
        out += a[:, j] * b[:, j]
    return out


def row_norms(x: np.ndarray) -> np.ndarray:
    """(N,) the Euclidean norm of each row of x (N, k): numpy.linalg.norm(x, axis=1) bit for
    bit (the square root of row_dots(x, x), as numpy.linalg.norm computes it)."""
    return np.sqrt(row_dots(x, x))


def check_gravity(imu: ImuData, path: str | None = None) -> None:
    """The median specific-force magnitude against 1 g. path: the file to name, if not
    imu.source."""
    path = str(path or getattr(imu, "source", "<memory>"))
    f = np.asarray(imu.f_b_mps2, dtype=float)
    mag = float(np.median(row_norms(f))) / G0_MPS2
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


#: the last (master, slave) the checks derived their shared series from, and those series:
#: check_inputs runs several checks on one pair, each wanting the same master rates and
#: force epochs (weak references: the cache keeps no record alive)
_LAST: dict = {}


def _shared(kind: str, make, *data):
    """make(*data), computed once per kind for the same objects `data` in a row (identity)."""
    hit = _LAST.get(kind)
    if hit is not None and len(hit[0]) == len(data) and all(r() is d for r, d in zip(hit[0], data)):
        return hit[1]
    value = make(*data)
    _LAST[kind] = (tuple(weakref.ref(d) for d in data), value)
    return value


def _master_rates(master: MasterData):
    """_shared_master_rates(master), once per master object in a row (callers do not change it)."""
    return _shared("rates", _shared_master_rates, master)


def _shared_master_rates(master: MasterData):
    """The master's angular rate w_ib^b (attitude rotations between its epochs plus the
    Earth's rate in body axes) at the midpoints of its epochs; times, rates."""
    nav = master.nav
    stride = max(1, len(nav.t_s) // MAX_RATE_EPOCHS)
    t = np.asarray(nav.t_s, dtype=float)[::stride]
    # body axes, rad/s: the rotation C_b^n(k)^T C_b^n(k+1) between neighbouring epochs
    c_bn, phi = step_rotations(np.asarray(nav.rpy_rad, dtype=float)[::stride])
    rel = phi / np.diff(t)[:, None]
    lat = np.asarray(nav.lat_rad, dtype=float)[::stride]
    w_ie_n = np.column_stack([earth.OMEGA_IE_RADPS * np.cos(lat), 0 * lat, -earth.OMEGA_IE_RADPS * np.sin(lat)])
    w_ie_b = transposed_matvec3(c_bn, w_ie_n)
    return 0.5 * (t[:-1] + t[1:]), rel + 0.5 * (w_ie_b[:-1] + w_ie_b[1:])


def _rates_pair(master: MasterData, slave: ImuData):
    """_shared_rates_pair(master, slave), once per pair in a row (callers do not change it)."""
    return _shared("rates pair", _shared_rates_pair, master, slave)


def _shared_rates_pair(master: MasterData, slave: ImuData):
    """(tm, wm, ws): the master's rate epochs inside the slave's span, its rates there
    (_master_rates) and the slave's gyro interpolated to them; None when fewer than 10."""
    tm, wm = _master_rates(master)
    ts = np.asarray(slave.t_s, dtype=float)
    inside = (tm >= ts[0]) & (tm <= ts[-1])
    if inside.sum() < 10:
        return None
    tm, wm = tm[inside], wm[inside]
    return tm, wm, interp_columns(tm, ts, slave.w_ib_b_radps)


def check_gyro_scale(master: MasterData, slave: ImuData) -> None:
    """One scale factor between the slave's gyro and the master's attitude rates."""
    pair = _rates_pair(master, slave)
    if pair is None:
        return
    tm, wm, ws = pair
    dm, ds = wm - column_means(wm), ws - column_means(ws)
    rms = float(np.sqrt(np.mean(row_dots(dm, dm))))
    if rms < MIN_RATE_VARIATION_RADPS:
        return
    k = float(np.sum(dm * ds) / np.sum(dm * dm))
    if RATE_SCALE_OK[0] <= k <= RATE_SCALE_OK[1]:
        return
    deg = 180 / math.pi
    head = (f"the slave's gyro rates vary {k:.4g} times as much as the master's attitude rates "
            f"(fitted over {tm.size} epochs, master RMS rate variation {rms:.3g} rad/s)")
    # a unit scales the size of the rates as well as the fit: a slope far from 1 with rates
    # of the same size (RMS ratio inside RATE_SCALE_OK) is no unit but two series that do
    # not line up (a time offset of a fraction of the motion's period, an axis mistake)
    size = float(np.sqrt(np.sum(ds * ds) / np.sum(dm * dm)))
    if RATE_SCALE_OK[0] <= size <= RATE_SCALE_OK[1]:
        _warn(f"{slave.source}: {head}, though their sizes agree (RMS ratio {size:.3g}): the two do not "
              "line up (a time offset, an axis or a sign mistake?)")
        return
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
    if abs(k * 1e3 - 1) < 0.1 or abs(k / 1e3 - 1) < 0.1:
        small = k < 1
        raise InputError.about(slave, C.IMU_GYRO[0], None, head + (
            ": the master's attitude seems to hold mrad where radians are declared (or the gyro rad/s where "
            "mrad/s)" if small else ": the gyro values seem to be mrad/s where rad/s is declared (or the master's "
            "attitude radians where mrad)"), other_path=master.source)
    _warn(f"{slave.source}: {head}; a scale factor, a sign or an axis mistake?")


def _force_angles_deg(rpy, t, v, lat, h, f_slave, f_n=None) -> np.ndarray:
    """Angle, deg, between the slave's specific force and the one the master's attitude
    and velocity predict, C_b^n^T (dv/dt - g), at each master epoch (Coriolis and
    transport terms, ~0.01 m/s^2, neglected). f_n: dv/dt - g when known (_force_epochs)."""
    return _angles_deg(_predicted_force(rpy, _ned_force(t, v, lat, h) if f_n is None else f_n), f_slave)


def _ned_force(t, v, lat, h) -> np.ndarray:
    """dv/dt - g (NED, m/s^2) at the master's epochs."""
    return np.gradient(v, t, axis=0) - earth.gravity_ned_mps2(lat, h)


def _predicted_force(rpy, f_n) -> np.ndarray:
    """C_b^n^T f_n: the specific force in body axes the attitude rpy predicts."""
    return np.einsum("nji,nj->ni", dcm_from_euler(rpy), f_n)


def _angles_deg(f_pred, f_slave) -> np.ndarray:
    """Angle, deg, between f_pred and f_slave (N, 3) per row."""
    num = row_dots(f_pred, f_slave)
    den = row_norms(f_pred) * row_norms(f_slave)
    return np.degrees(np.arccos(np.clip(num / np.where(den > 0, den, np.inf), -1.0, 1.0)))


def _force_epochs(master: MasterData, slave: ImuData):
    """_shared_force_epochs(master, slave), once per pair in a row (callers do not change it)."""
    return _shared("force", _shared_force_epochs, master, slave)


def _shared_force_epochs(master: MasterData, slave: ImuData):
    """The master's epochs inside the slave's span (at most MAX_RATE_EPOCHS, by a stride)
    with what the force checks use: dict t, rpy, v, lat, h, f (the slave's specific force
    interpolated to them), f_n (dv/dt - g) and f_pred (the specific force the attitude
    predicts, body axes; check_attitude and check_axes both start from it); None when
    fewer than 10 or the velocity is a placeholder."""
    nav = master.nav
    stride = max(1, len(nav.t_s) // MAX_RATE_EPOCHS)
    t = np.asarray(nav.t_s, dtype=float)[::stride]
    ts = np.asarray(slave.t_s, dtype=float)
    inside = (t >= ts[0]) & (t <= ts[-1])
    if inside.sum() < 10:
        return None
    v = np.asarray(nav.v_ned_mps, dtype=float)[::stride][inside]
    if not np.any(v):
        return None  # a placeholder velocity (an IMU-only master: attitude but no velocity)
    t = t[inside]
    out = {"t": t, "rpy": np.asarray(nav.rpy_rad, dtype=float)[::stride][inside], "v": v,
           "lat": np.asarray(nav.lat_rad, dtype=float)[::stride][inside],
           "h": np.asarray(nav.h_m, dtype=float)[::stride][inside],
           "f": interp_columns(t, ts, slave.f_b_mps2)}
    out["f_n"] = _ned_force(t, v, out["lat"], out["h"])
    # the attitude's DCMs: step_rotations' of the strided series (the master rates' too,
    # and the glitch screen's), the same numbers as dcm_from_euler of these epochs
    c_bn = step_rotations(np.asarray(nav.rpy_rad, dtype=float)[::stride])[0][inside]
    out["f_pred"] = transposed_matvec3(c_bn, out["f_n"])
    return out


#: (factor, unit the columns hold, unit expected, remedy for aligner's own layout): the
#: attitude scales check_attitude tries on roll and pitch
ATTITUDE_SCALES = ((180 / math.pi, "radians", "degrees", "name them '_rad'"),
                   (math.pi / 180, "degrees", "radians", "name them '_deg'"),
                   (1e-3, "mrad", "radians", "convert them to radians"))


def check_attitude(master: MasterData, slave: ImuData) -> None:
    """The slave's specific force against the master's roll and pitch (gravity's
    direction in body axes); refused when roll or pitch scaled by a unit factor
    (ATTITUDE_SCALES: x 180/pi, x pi/180, x 1e-3) fits and they do not."""
    e = _force_epochs(master, slave)
    if e is None:
        return
    rpy, t, v, lat, h, f = e["rpy"], e["t"], e["v"], e["lat"], e["h"], e["f"]

    def rms(a):
        return float(np.sqrt(np.mean(a * a)))

    f_n = e["f_n"]
    off = rms(_angles_deg(e["f_pred"], f))
    text = (f"the slave's specific force points {off:.3g} deg (RMS) away from the direction the master's "
            "roll, pitch and velocity predict")
    if not off > FORCE_REFUSE_MIN_DEG:      # in line (or NaN): no unit factor to look for
        if off > FORCE_WARN_DEG:
            _warn(f"{master.source}: {text}; wrong axes, attitude units or a large mounting misalignment?")
        return
    fits = []
    for si, (fac, *_unused) in enumerate(ATTITUDE_SCALES):
        for cols in ((0,), (1,), (0, 1)):
            scaled = rpy.copy()
            scaled[:, cols] = rpy[:, cols] * fac
            fits.append((rms(_force_angles_deg(scaled, t, v, lat, h, f, f_n)), len(cols), si, cols))
    best, _, si, cols = min(fits)    # on a tie (a zero roll scales to zero) the fewer columns
    _, held, expected, own = ATTITUDE_SCALES[si]
    # one slave axis flipped or in g may fit better still: then the attitude is not to blame
    # (check_axes names that axis)
    axis_fit = min(rms(_angles_deg(e["f_pred"], f * np.where(np.arange(3) == j, fac, 1.0)))
                   for j in range(3) for fac in (-1.0, G0_MPS2))
    if off > FORCE_REFUSE_MIN_DEG and best < FORCE_FIT_RATIO * off and best <= axis_fit:
        ours = [C.MASTER_ATTITUDE[i] for i in cols]
        kind, first = user_name(master, ours[0])
        fac_text = {0: "x 180/pi", 1: "x pi/180", 2: "x 1e-3"}[si]
        if any(_mapped(master, c) for c in ours):
            name = " and ".join(said(master, c) for c in ours)
            remedy = f"{name} seem to hold {held} where {expected} are declared"
        elif si == 0:
            first = C.DEGREE_VARIANTS[ours[0]]
            name = " and ".join(C.DEGREE_VARIANTS[c] for c in ours)
            remedy = f"the {name} column(s) seem to hold radians (name them '_rad')"
        else:
            name = " and ".join(ours)
            remedy = (f"the {' and '.join(c.split('_')[0] for c in ours)} column(s) seem to hold {held} where "
                      f"{expected} are expected ({own})")
        raise InputError(master.source, first, None, text + f", but with {name} {fac_text} only {best:.2g} deg: "
                         + remedy, other_path=slave.source, kind=kind)
    if off > FORCE_WARN_DEG:
        _warn(f"{master.source}: {text}; wrong axes, attitude units or a large mounting misalignment?")


def _cumulative(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Trapezoid integral of v (N, k) over t from t[0], (N, k)."""
    inc = 0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None]
    return np.vstack([np.zeros((1, v.shape[1])), np.cumsum(inc, axis=0)])


def _displacement_fit(d: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(k, travel m): the least-squares k of d = k q over the record (displacements (N, k)
    measured, and from the velocity integrated) and the larger of the two's largest norm."""
    travel = max(float(np.max(row_norms(d))), float(np.max(row_norms(q))))
    den = float(np.sum(q * q))
    return (float(np.sum(d * q)) / den if den > 0 else math.inf), travel


def _unit_factor(k: float, factors) -> str | None:
    """The unit of `factors` ((k, what)) that k is within UNIT_FIT_TOL of, else None."""
    for fac, what in factors:
        if math.isfinite(k) and k > 0 and abs(k / fac - 1) < UNIT_FIT_TOL:
            return what
    return None


def unwrapped(p: np.ndarray) -> np.ndarray:
    """numpy.unwrap(p) of a 1-D float series, bit for bit: where no step reaches pi (the
    usual longitude) its corrections are all 0, and unwrap gives p[0] and p[1:] + 0.0 (its
    cumulative sum of them added), made here without the modulo and the sum."""
    if p.ndim == 1 and p.size > 1 and bool(np.all(np.abs(np.diff(p)) < np.pi)):
        out = p.copy()
        out[1:] += 0.0
        return out
    return np.unwrap(p)


def _nav_arrays(master: MasterData):
    """_shared_nav_arrays(master), once per master object in a row (callers do not change it)."""
    return _shared("nav arrays", _shared_nav_arrays, master)


def _shared_nav_arrays(master: MasterData):
    """(t, v, lat, lon unwrapped, h) of the master at most MAX_RATE_EPOCHS epochs (by a stride)."""
    nav = master.nav
    stride = max(1, len(nav.t_s) // MAX_RATE_EPOCHS)
    return (np.asarray(nav.t_s, dtype=float)[::stride], np.asarray(nav.v_ned_mps, dtype=float)[::stride],
            np.asarray(nav.lat_rad, dtype=float)[::stride], unwrapped(np.asarray(nav.lon_rad, dtype=float)[::stride]),
            np.asarray(nav.h_m, dtype=float)[::stride])


def check_velocity_unit(master: MasterData) -> None:
    """The master's horizontal velocity integrated against its horizontal positions, one
    scale factor over the record: refused near a unit factor (VELOCITY_UNIT_FACTORS:
    knots, km/h, ft/s read as m/s), warned outside UNIT_WARN_BAND."""
    t, v, lat, lon, h = _nav_arrays(master)
    if t.size < 3:
        return
    rn, re = earth.radii_m(float(np.mean(lat)))
    hm = float(np.mean(h))
    d = np.column_stack([(lat - lat[0]) * (rn + hm), (lon - lon[0]) * (re + hm) * math.cos(float(np.mean(lat)))])
    k, travel = _displacement_fit(d, _cumulative(v[:, :2], t))
    if travel < MIN_UNIT_TRAVEL_M or not math.isfinite(k) or UNIT_WARN_BAND[0] <= k <= UNIT_WARN_BAND[1]:
        return
    col = C.MASTER_VELOCITY[0]
    kind, _ = user_name(master, col)
    text = (f"the positions (lat, lon) move {k:.4g} times as far as the horizontal velocities "
            f"{said(master, col)}, {said(master, C.MASTER_VELOCITY[1])} integrated over t_s say (over "
            f"{travel:.4g} m)")
    unit = _unit_factor(k, VELOCITY_UNIT_FACTORS)
    if unit is not None:
        expected = "declared m/s" if _mapped(master, col) else "m/s expected"
        raise InputError.about(master, col, None, text + f": the velocity {kind}s seem to hold {unit} ({expected})")
    _warn(f"{_head(master, col)}: {text}; a velocity or position unit, or a scale?")


def check_height_unit(master: MasterData) -> None:
    """The master's height against its vertical velocity integrated, -integral(vd dt):
    refused near a unit factor (HEIGHT_UNIT_FACTORS: feet read as metres, ...), warned
    outside UNIT_WARN_BAND; both once the vertical travel is MIN_VERTICAL_TRAVEL_M."""
    t, v, _, _, h = _nav_arrays(master)
    if t.size < 3:
        return
    k, travel = _displacement_fit((h - h[0])[:, None], -_cumulative(v[:, 2:3], t))
    if travel < MIN_VERTICAL_TRAVEL_M or not math.isfinite(k) or UNIT_WARN_BAND[0] <= k <= UNIT_WARN_BAND[1]:
        return
    col = C.MASTER_POSITION[2]
    kind, _ = user_name(master, col)
    text = (f"the height {said(master, col)} changes {k:.4g} times as much as the vertical velocity "
            f"{said(master, C.MASTER_VELOCITY[2])} integrated over t_s says (over {travel:.4g} m)")
    unit = _unit_factor(k, HEIGHT_UNIT_FACTORS)
    if unit is not None:
        expected = "declared m" if _mapped(master, col) else "m expected"
        raise InputError.about(master, col, None, text + f": the height {kind} seems to hold {unit} ({expected})")
    _warn(f"{_head(master, col)}: {text}; a height or velocity unit, or a scale?")


def _axis_fits(pred: np.ndarray, meas: np.ndarray, centred: bool) -> np.ndarray:
    """Per axis, k_j of meas_j = k_j pred_j (least squares; centred: of their variations)."""
    if centred:
        pred, meas = pred - column_means(pred), meas - column_means(meas)
    den = column_sums(pred * pred)
    return column_sums(pred * meas) / np.where(den > 0, den, np.inf)


def check_axes(master: MasterData, slave: ImuData) -> None:
    """Per axis, the sign (and the g unit) of the slave's accelerometer and gyro against
    the master (constants MIN_AXIS_FORCE_MPS2 .. AXIS_WARN_BELOW: why k_j < 0 cannot be a
    sound axis): a flipped axis is refused, naming the slave's column."""
    problems = []
    e = _force_epochs(master, slave)
    if e is not None:
        f_pred = e["f_pred"]
        signal = np.sqrt(column_means(f_pred * f_pred))
        k = _axis_fits(f_pred, e["f"], centred=False)
        for j in range(3):
            if signal[j] >= MIN_AXIS_FORCE_MPS2:
                problems.append((k[j], C.IMU_ACCEL[j], f"specific force (RMS {signal[j]:.3g} m/s^2 predicted)"))
    pair = _rates_pair(master, slave)
    if pair is not None:
        tm, wm, ws = pair
        var = column_stds(wm)
        k = _axis_fits(wm, ws, centred=True)
        for j in range(3):
            if var[j] >= MIN_AXIS_RATE_VARIATION_RADPS and var[j] >= AXIS_SHARE * float(np.max(var)):
                problems.append((k[j], C.IMU_GYRO[j], f"rate (RMS variation {var[j]:.3g} rad/s)"))
    for kj, col, what in problems:
        head = (f"the slave's {what.split(' (')[0]} on this axis is {kj:.3g} times the master's "
                f"({what.split(' (', 1)[1][:-1]}, fitted over the record)")
        if kj < AXIS_FLIP_BELOW:
            raise InputError.about(slave, col, None, head + ": the axis seems flipped (a sign, or an axis of the "
                                   "wrong handedness in the mounting or the column map)", other_path=master.source)
        if col in C.IMU_ACCEL and abs(kj * G0_MPS2 - 1) < UNIT_FIT_TOL:
            expected = "declared m/s^2" if _mapped(slave, col) else "m/s^2 expected"
            raise InputError.about(slave, col, None, head + f": the axis seems to hold g ({expected})",
                                   other_path=master.source)
        if kj < AXIS_WARN_BELOW and col in C.IMU_ACCEL:   # (a gyro's: check_gyro_scale warns)
            _warn(f"{_head(slave, col)}: {head}; a scale, an axis or a unit mistake?")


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
