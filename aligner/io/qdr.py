"""The QDR reader: real quadrotor flights with four Xsens DOT IMUs and the drone's own
navigation solution, in aligner's frames and units.

Data set: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial
Sensors", arXiv:2310.13452, 2023 (CC BY 4.0); GitHub
ansfl/Quadrotor-Dead-Reckoning-with-Multiple-Inertial-Sensors, commit 4b129e47. A DJI
Phantom 4 RTK carries four Xsens DOT IMUs; see the data's README.md for what was flown.

    flight = aligner.io.qdr.load_flight(qdr_dir() / "Horizontal" / "path_3")
    flight.imus[1]       # ImuData, DOT 1 in the project's body frame (x fwd, y right, z down)
    flight.master        # MasterData: the drone's navigation solution (GT.csv, 10 Hz)

Frames and units after reading (docs/formulation.md section 2):

- IMU: t_s in s (the files' shared `time` column), f_b_mps2 in m/s^2 (specific force),
  w_ib_b_radps in rad/s, resolved in the project's body axes x forward, y right, z down.
- master: roll, pitch, yaw in rad, ZYX (C_b^n = Rz(yaw) Ry(pitch) Rx(roll)); v_ned_mps in
  m/s (NED); lat/lon in rad, h in m; plus `ned_m`, NED position from the take-off point.

The DOT axis mapping, DOT_TO_BODY
---------------------------------
An Xsens DOT reports in its own sensor frame, x forward along the case, y left, z up
(Xsens' right-handed x-y-z "FLU" case axes; the README's "at rest Acc_Z is about +9.8"
says z is up: an accelerometer measures specific force, which at rest points up). The
project's body frame is x forward, y right, z down (FRD). FLU -> FRD is a rotation of
180 deg about x, written down as

    DOT_TO_BODY = diag(1, -1, -1),      v_body = DOT_TO_BODY @ v_dot

for both the gyro (deg/s -> rad/s first) and the accelerometer (m/s^2 already). It is a
proper rotation (det = +1), so it maps a right-handed sensor to a right-handed body and
the gyro's rotation sense is kept. What was checked against the data (tests/test_qdr.py
and the report docs/real-data.md, which re-measure it on every run):

- gravity: in level flight the mapped specific force is about (0, 0, -9.8) m/s^2, the
  value a z-down body must see; in straight cruise, where the drone flies nose down,
  f_x = g sin(pitch) has the sign and size of the drone's pitch;
- rates: the mapped gyro correlates positively, axis by axis, with the body rate implied
  by the drone's own attitude (body_rate_from_attitude): roll rate with roll rate, pitch
  rate with pitch rate, yaw rate with heading rate;
- the remaining rotation between each DOT and the drone body, estimated by
  estimate_dot_mounting (gyro against attitude-implied rate), is at most about 3 deg
  (see Timing below for the numbers), i.e. the DOTs' x axes point forward. It is reported, not applied: the reader
  returns each DOT in DOT_TO_BODY-mapped axes and leaves the small residual mounting to
  the calibration that estimates it (aligner.evaluation.qdr_calibration).

The drone's attitude (GT.csv)
-----------------------------
`compass_heading(degrees)` is the heading from north, clockwise seen from above: that is
ZYX yaw (rotation about the down axis) directly, wrapped to (-pi, pi]. `roll(degrees)` is
right wing down positive and `pitch(degrees)` is nose up positive, i.e. already the
project's convention; the README's "the drone's pitch has the opposite sign to the DOT's
Euler_Y" is the DOT's side of it: Euler_Y is a rotation about the DOT's y axis, which
points left, so a positive Euler_Y is nose *down*. Evidence: in the straight cruises the
drone flies forward (its track direction agrees with its heading) with GT pitch about
-20 deg, nose down as a multirotor must be to hold speed against drag, while the DOTs'
Euler_Y reads about +21 deg and the mapped f_x = g sin(pitch) is negative; the pitch rate
implied by GT pitch correlates positively with the mapped DOT y gyro. So no pitch sign is
flipped here, and the reader checks nothing of this at run time: the tests do.

Velocity and position
---------------------
NED position `ned_m` is GT's North/East/Down (m, from take-off; Down equals minus
height_above_takeoff, which is barometric and quantised to 0.1 m). Velocity:

- north, east: where GTExtended.csv exists (the straight lines), its xSpeed / ySpeed,
  which are north and east velocity (measured: slope 0.997 / 0.983 against the derivative
  of North / East on StraightLine path 1); elsewhere the derivative of the North / East
  track by a Savitzky-Golay filter (quadratic, 1.1 s window: SAVGOL_WINDOW points at
  10 Hz), which differentiates without amplifying the 10 Hz jitter of the track;
- down: always the Savitzky-Golay derivative of Down. GTExtended's zSpeed is quantised to
  0.1 m/s and does not follow the Down track (its correlation with d(Down)/dt on
  StraightLine path 1, where Down swings by 1.9 m, is -0.18 at zero lag and changes sign
  with lag), so neither its sign nor its meaning can be confirmed from the data.

Latitude, longitude, height: from GTExtended.csv where it exists (deg -> rad; altitude
above sea level used as h: the geoid undulation, about 20 m here, is an offset of no
consequence for the Earth terms). Otherwise NOMINAL_ORIGIN (the first GTExtended fix of
StraightLine path 1, on the same field) plus the NED track by a flat-Earth conversion
with the WGS-84 radii. The Earth terms are negligible at these speeds and durations: the
Earth rate is 7.29e-5 rad/s = 0.0042 deg/s (below the DOTs' per-flight gyro bias
repeatability of 0.03 deg/s); the transport rate v/R is 5.4 / 6.37e6 = 8.5e-7 rad/s;
Coriolis 2 W v = 7.9e-4 m/s^2; a 1 km error of the nominal origin changes the Earth-rate
components by at most W * 1e3 / 6.37e6 = 1.1e-8 rad/s. All are stated here and used by
nothing in this module.

Timing: the DOT files of one flight nearly share one time column starting at 0 (not
exactly: see _dropped_packets), and GT's time starts at 0 too, but the clocks are not
synchronised. Measured with estimate_dot_mounting over the 31 flights: the DOT sample at
t_GT + lag matches GT at t_GT with lag from -0.64 to +0.69 s, the same for every flight of
one recording session (the README's "0.04 to 0.4 s" is the size, the sign varies); DOT to
DOT the offsets reach 98 ms (aligner.evaluation.qdr_calibration). The reader corrects none of them.

What estimate_dot_mounting finds (docs/real-data.md section 1, all 31 flights): per-axis
correlation of the mapped DOT gyro with the attitude-implied rate >= 0.94, and the
remaining DOT-in-body rotation (ZYX roll, pitch, yaw, deg, mean +- std over flights) about
(-0.8 +- 1.5, -2.8 +- 0.6, -1.0 +- 0.2) for DOT1, similar for the others: x forward,
about 3 deg nose down against the drone's attitude reference, yaw within 1 deg.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import butter, savgol_filter, sosfiltfilt

from ..core.columns import INSTANT
from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InputError
from ..core.rotations import euler_from_dcm, wrap_pi
from .csv_files import LIMITS, read_columns

CREDIT = ('D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial '
          'Sensors", arXiv:2310.13452, 2023 (CC BY 4.0)')

#: DOT sensor axes (x fwd, y left, z up) -> project body axes (x fwd, y right, z down):
#: v_body = DOT_TO_BODY @ v_dot. A 180 deg rotation about x; see the module docstring.
DOT_TO_BODY = np.diag([1.0, -1.0, -1.0])

#: the DOT indices in a flight (IMU_1.csv .. IMU_4.csv)
DOTS = (1, 2, 3, 4)

#: development flights (tune only on these) and held-out flights (report only).
DEVELOPMENT = tuple([f"Horizontal/path_{i}" for i in range(1, 21)]
                    + [f"StraightLine/path_{i}" for i in (1, 2)])
HELD_OUT = tuple([f"Horizontal/path_{i}" for i in range(21, 28)]
                 + [f"StraightLine/path_{i}" for i in (3, 4)])

#: nominal geodetic origin for flights without GTExtended.csv: the first fix of
#: StraightLine/path_1/GTExtended.csv (lat deg, lon deg, altitude above sea level m).
NOMINAL_ORIGIN = (32.8256829718786, 34.9559595644856, 10.1942341)

#: Savitzky-Golay window for differentiating the 10 Hz position track (points; 1.1 s).
SAVGOL_WINDOW = 11
SAVGOL_ORDER = 2

#: the DOT time step (s): 120 Hz. Files whose median step differs by more than 1% are refused.
DOT_STEP_S = 1.0 / 120.0

_GT_COLS = ("time", "compass_heading(degrees)", "pitch(degrees)", "roll(degrees)",
            "North", "East", "Down")
_GTX_COLS = ("time(millisecond)", "latitude", "longitude", "altitude_above_seaLevel(meters)",
             "North", "East", "Down", "xSpeed(m/s)", "ySpeed(m/s)")
_IMU_COLS = ("time", "Euler_X", "Euler_Y", "Euler_Z", "Acc_X", "Acc_Y", "Acc_Z",
             "Gyr_X", "Gyr_Y", "Gyr_Z")

# WGS-84, for the flat-Earth conversion of the NED track (the same constants as earth.py)
_A_M = 6378137.0
_E2 = 6.69437999014e-3


def qdr_dir(repo: str | os.PathLike | None = None) -> Path:
    """Where the QDR data is: $ALIGNER_QDR_DIR if set, else <repo>/../shared/data/qdr.

    repo defaults to the repository holding this package (the parent of aligner/).
    The directory need not exist; callers (tests) check and skip.
    """
    env = os.environ.get("ALIGNER_QDR_DIR")
    if env:
        return Path(env)
    root = Path(repo) if repo is not None else Path(__file__).resolve().parents[2]
    return (root / ".." / "shared" / "data" / "qdr").resolve()


def flight_dir(name: str | os.PathLike) -> Path:
    """A flight folder: `name` itself if it is a folder, else qdr_dir() / name (e.g.
    "StraightLine/path_1"); FileNotFoundError naming both if neither is."""
    p = Path(name)
    if p.is_dir():
        return p
    q = qdr_dir() / name
    if q.is_dir():
        return q
    raise FileNotFoundError(f"no flight folder {str(name)!r} (nor {q}); set ALIGNER_QDR_DIR to the QDR data directory")


def flight_names(root: str | os.PathLike | None = None) -> list[str]:
    """The flights present under root ("Horizontal/path_1", ...), development then held out."""
    base = Path(root) if root is not None else qdr_dir()
    return [n for n in DEVELOPMENT + HELD_OUT if (base / n / "GT.csv").is_file()]


@dataclass
class QdrFlight:
    """One QDR flight in the project's frames and units.

    name: "Horizontal/path_k" or "StraightLine/path_k". imus: {1..4: ImuData}, DOT k's
    specific force (m/s^2) and rate (rad/s) in DOT_TO_BODY-mapped body axes (x fwd,
    y right, z down), samples "instant", t_s the DOT's own time stamps (s; the four nearly
agree, see _dropped_packets).
    master: MasterData, nav = the drone's solution at GT's 10 Hz epochs (ZYX attitude in
    rad, NED velocity m/s, lat/lon rad, h m), imu None (the drone's IMU is not in the
    data). ned_m: (N, 3) NED position from take-off, m. dot_euler_rad: {k: (M, 3)} the
    DOT's own Euler_X/Y/Z in rad, as filed (its FLU/ENU convention, not mapped).
    velocity_source, origin_source: how v_ned and lat/lon/h were obtained. dropped:
    {k: 0-based data-row indices} of DOT k's rows dropped as lost packets (see
    _dropped_packets); t_s then has a gap of 2 to 3 steps there.
    """

    name: str
    path: Path
    imus: dict[int, ImuData]
    master: MasterData
    ned_m: np.ndarray
    dot_euler_rad: dict[int, np.ndarray]
    velocity_source: str
    origin_source: str
    dropped: dict[int, np.ndarray] = field(default_factory=dict)
    credit: str = field(default=CREDIT)

    @property
    def nav(self) -> NavSolution:
        return self.master.nav

    @property
    def duration_s(self) -> float:
        return float(self.nav.t_s[-1] - self.nav.t_s[0])


def _columns(path: Path, needed: tuple[str, ...]) -> dict[str, np.ndarray]:
    # InputError for non-UTF-8, blank lines, bad numbers, field counts, non-finite values
    return read_columns(path, needed)


def _check_imu_range(path: Path, c: dict) -> None:
    """A DOT value beyond what any IMU measures (aligner.io.csv_files.LIMITS: 50 rad/s = 2865 deg/s,
    600 m/s^2) is refused: one absurd sample (1e300) would wreck the calibration."""
    for cols, scale, limit, unit in ((("Gyr_X", "Gyr_Y", "Gyr_Z"), math.pi / 180, LIMITS["wx_radps"][0], "deg/s"),
                                     (("Acc_X", "Acc_Y", "Acc_Z"), 1.0, LIMITS["fx_mps2"][0], "m/s^2")):
        for col in cols:
            bad = np.flatnonzero(np.abs(c[col] * scale) > limit)
            if bad.size:
                raise InputError(str(path), col, int(bad[0]) + 1,
                                 f"value {float(c[col][bad[0]]):.6g} {unit} is beyond what any IMU "
                                 f"measures (|value| <= {limit / scale:.4g} {unit})")


def _check_time(path: Path, col: str, t: np.ndarray, step_s: float | None = None,
                max_gap_steps: float = 2.0) -> None:
    if t.size < 2:
        raise InputError(str(path), col, None, f"{t.size} record(s); need at least two")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        raise InputError(str(path), col, int(bad[0]) + 2,
                         f"time does not increase ({float(t[bad[0]])!r} then {float(t[bad[0] + 1])!r})")
    med = float(np.median(dt))
    if step_s is not None and abs(med - step_s) > 0.01 * step_s:
        raise InputError(str(path), col, None, f"median step {med:.6g} s, expected {step_s:.6g} s")
    gap = np.flatnonzero(dt > max_gap_steps * med)
    if gap.size:
        raise InputError(str(path), col, int(gap[0]) + 2,
                         f"gap of {dt[gap[0]]:.4g} s (median step {med:.4g} s)")


def differentiate_track(t_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """d x / d t of a uniformly sampled track (N,) or (N, k) by Savitzky-Golay.

    Quadratic local fit over SAVGOL_WINDOW samples (1.1 s at 10 Hz), interpolating fits at
    the ends (scipy mode "interp"). Units: those of x per second.
    """
    dt = float(np.median(np.diff(t_s)))
    return savgol_filter(np.asarray(x, float), SAVGOL_WINDOW, SAVGOL_ORDER, deriv=1, delta=dt,
                         axis=0, mode="interp")


def _geodetic_from_ned(lat0_rad: float, lon0_rad: float, h0_m: float, ned_m: np.ndarray):
    """Flat-Earth lat, lon (rad), h (m) of NED offsets from (lat0, lon0, h0), WGS-84 radii.
    Exact enough here: over 200 m the curvature term is (200 m)^2 / (2 R) = 3 mm."""
    s = math.sin(lat0_rad)
    rn = _A_M * (1 - _E2) / (1 - _E2 * s * s) ** 1.5
    re = _A_M / math.sqrt(1 - _E2 * s * s)
    lat = lat0_rad + ned_m[:, 0] / (rn + h0_m)
    lon = lon0_rad + ned_m[:, 1] / ((re + h0_m) * math.cos(lat0_rad))
    return lat, lon, h0_m - ned_m[:, 2]


def load_flight(directory: str | os.PathLike, name: str | None = None) -> QdrFlight:
    """Read one QDR flight directory (GT.csv, IMU_1..4.csv, optionally GTExtended.csv).

    Returns a QdrFlight in the project's frames (see the module docstring for the axis
    mapping, attitude convention and velocity source). Raises InputError(path, column,
    row, detail) for a missing file or column, a bad number, time going back, a gap, DOT
    files of one flight ending at different times, or a DOT rate other than 120 Hz.
    """
    d = Path(directory)
    name = name or f"{d.parent.name}/{d.name}"
    gt_path = d / "GT.csv"
    if not gt_path.is_file():
        raise InputError(str(gt_path), None, None, "no GT.csv: not a QDR flight directory")
    gt = _columns(gt_path, _GT_COLS)
    t = gt["time"]
    if t.size < SAVGOL_WINDOW:
        raise InputError(str(gt_path), "time", max(t.size, 1),
                         f"{t.size} record(s); the velocity's Savitzky-Golay derivative needs at least "
                         f"{SAVGOL_WINDOW}")
    _check_time(gt_path, "time", t)
    ned = np.column_stack([gt["North"], gt["East"], gt["Down"]])
    rpy = np.deg2rad(np.column_stack([gt["roll(degrees)"], gt["pitch(degrees)"],
                                      gt["compass_heading(degrees)"]]))
    rpy[:, 2] = wrap_pi(rpy[:, 2])
    for j, col in ((0, "roll(degrees)"), (1, "pitch(degrees)")):
        bad = np.flatnonzero(np.abs(rpy[:, j]) > math.pi / 2)
        if bad.size:
            raise InputError(str(gt_path), col, int(bad[0]) + 1,
                             f"{np.rad2deg(rpy[bad[0], j]):.4g} deg: a multirotor in flight "
                             "stays within +-90 deg")
    v = differentiate_track(t, ned)
    gtx_path = d / "GTExtended.csv"
    if gtx_path.is_file():
        gx = _columns(gtx_path, _GTX_COLS)
        if gx["North"].shape != t.shape or np.max(np.abs(gx["North"] - gt["North"])) > 1e-6:
            raise InputError(str(gtx_path), "North", None,
                             "does not match GT.csv's North epoch for epoch")
        v[:, 0] = gx["xSpeed(m/s)"]
        v[:, 1] = gx["ySpeed(m/s)"]
        lat = np.deg2rad(gx["latitude"])
        lon = np.deg2rad(gx["longitude"])
        h = gx["altitude_above_seaLevel(meters)"].copy()
        vsrc = ("north/east: GTExtended xSpeed/ySpeed; down: Savitzky-Golay derivative of "
                f"Down ({SAVGOL_ORDER}nd order, {SAVGOL_WINDOW} points)")
        osrc = "GTExtended latitude/longitude/altitude above sea level"
    else:
        lat0, lon0, h0 = NOMINAL_ORIGIN
        lat, lon, h = _geodetic_from_ned(math.radians(lat0), math.radians(lon0), h0, ned)
        vsrc = (f"Savitzky-Golay derivative of the North/East/Down track ({SAVGOL_ORDER}nd "
                f"order, {SAVGOL_WINDOW} points)")
        osrc = (f"nominal origin {lat0:.6f} N {lon0:.6f} E {h0:.1f} m (StraightLine path 1's "
                "first fix) + the NED track, flat Earth")
    nav = NavSolution(t_s=t.copy(), rpy_rad=rpy, v_ned_mps=v, lat_rad=lat, lon_rad=lon, h_m=h)

    imus: dict[int, ImuData] = {}
    euler: dict[int, np.ndarray] = {}
    dropped: dict[int, np.ndarray] = {}
    for k in DOTS:
        p = d / f"IMU_{k}.csv"
        if not p.is_file():
            raise InputError(str(p), None, None, "missing: a QDR flight has IMU_1..4.csv")
        c = _columns(p, _IMU_COLS)
        _check_imu_range(p, c)
        keep, dropped[k] = _dropped_packets(p, c["time"])
        ti = c["time"][keep]
        _check_time(p, "time", ti, DOT_STEP_S, max_gap_steps=3.5)
        acc = np.column_stack([c["Acc_X"], c["Acc_Y"], c["Acc_Z"]])[keep]
        gyr = np.deg2rad(np.column_stack([c["Gyr_X"], c["Gyr_Y"], c["Gyr_Z"]]))[keep]
        imu = ImuData(t_s=ti.copy(), f_b_mps2=acc @ DOT_TO_BODY.T,
                      w_ib_b_radps=gyr @ DOT_TO_BODY.T, samples=INSTANT, source=str(p))
        imus[k] = imu
        euler[k] = np.deg2rad(np.column_stack([c["Euler_X"], c["Euler_Y"], c["Euler_Z"]]))[keep]
    t_end = {k: imu.t_s[-1] for k, imu in imus.items()}
    if max(t_end.values()) - min(t_end.values()) > 2.5 * DOT_STEP_S:
        raise InputError(str(d / "IMU_1.csv"), "time", None,
                         f"the DOT files of one flight end at different times: {t_end}")
    return QdrFlight(name=name, path=d, imus=imus, master=MasterData(nav=nav, source=str(gt_path)),
                     ned_m=ned, dot_euler_rad=euler, velocity_source=vsrc, origin_source=osrc,
                     dropped=dropped)


def _dropped_packets(path: Path, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows to keep (bool mask) and rows dropped (0-based) of one DOT file's time column.

    Where a DOT lost a packet its file has the sample after the lost slot stamped one slot
    late and then a filler row, its values rounded to a digit or two, repeating that stamp
    (measured: Horizontal paths 3, 4, 9, 11, 13, one DOT each, 1 to 3 times a flight; e.g.
    path 3's IMU_4.csv lines 2211-2212, where Gyr_X reads 24.57 then 35 between 47.4 and
    44.0). Both rows sharing a stamp are dropped: the filler is made up and the late one
    is out of line with its neighbours. The remaining stamps are the DOT's own and are
    kept as they are: after a lost slot without a filler (path 3's IMU_4.csv from line
    1975 on) a DOT runs one slot later than the others, so the four files of a flight do
    not always share their time column exactly; the calibration estimates the offsets.
    """
    dt = np.diff(t)
    i = np.flatnonzero(dt == 0)
    back = np.flatnonzero(dt < 0)
    if back.size:
        raise InputError(str(path), "time", int(back[0]) + 2,
                         f"time goes back ({float(t[back[0]])!r} then {float(t[back[0] + 1])!r})")
    drop = np.unique(np.concatenate([i, i + 1])) if i.size else np.zeros(0, int)
    keep = np.ones(t.size, bool)
    keep[drop] = False
    return keep, drop


# --- the drone's attitude as a rate, and the DOT-to-drone mounting ---------------------------
def body_rate_from_attitude(t_s: np.ndarray, rpy_rad: np.ndarray, window: int = 7) -> np.ndarray:
    """Body rate w_nb_b (rad/s, body axes) implied by a ZYX attitude track.

    Euler-angle rates by Savitzky-Golay (quadratic, `window` samples; 0.7 s at 10 Hz),
    yaw unwrapped first, then w = [phi' - psi' sin(theta),
    theta' cos(phi) + psi' sin(phi) cos(theta), -theta' sin(phi) + psi' cos(phi) cos(theta)].
    The Earth rate (<= 7.3e-5 rad/s) is not added: it is below what this can resolve.
    """
    a = np.array(rpy_rad, float)
    a[:, 2] = np.unwrap(a[:, 2])
    dt = float(np.median(np.diff(t_s)))
    r = savgol_filter(a, window, 2, deriv=1, delta=dt, axis=0, mode="interp")
    ph, th = a[:, 0], a[:, 1]
    return np.column_stack([
        r[:, 0] - r[:, 2] * np.sin(th),
        r[:, 1] * np.cos(ph) + r[:, 2] * np.sin(ph) * np.cos(th),
        -r[:, 1] * np.sin(ph) + r[:, 2] * np.cos(ph) * np.cos(th),
    ])


def lowpass(t_s: np.ndarray, x: np.ndarray, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a uniformly sampled (N, k) signal along axis 0."""
    fs = 1.0 / float(np.median(np.diff(t_s)))
    sos = butter(order, cutoff_hz, fs=fs, output="sos")
    return sosfiltfilt(sos, np.asarray(x, float), axis=0)


@dataclass
class DotMounting:
    """The rotation between a DOT (DOT_TO_BODY-mapped) and the drone body, from the data.

    C_dot_body: (3, 3) with w_dot = C_dot_body @ w_body; angles_deg: its ZYX Euler angles
    (roll, pitch, yaw of the DOT w.r.t. the body, deg); lag_s: the DOT time minus the GT
    time of the same motion (s; the DOT sample at t_GT + lag_s matches GT at t_GT); corr: (3,) per-axis correlation of the
    mapped DOT rate with the attitude-implied rate after the lag; rms_radps: (3,) RMS of
    the remaining difference; bias_radps: (3,) the DOT's mean rate minus the rotated
    drone rate (its gyro bias, as seen at 10 Hz).
    """

    C_dot_body: np.ndarray
    angles_deg: np.ndarray
    lag_s: float
    corr: np.ndarray
    rms_radps: np.ndarray
    bias_radps: np.ndarray


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum |a_i - R b_i|^2 (a, b (N, 3), centred by the caller)."""
    u, _, vt = np.linalg.svd(a.T @ b)
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    return u @ s @ vt


def estimate_dot_mounting(flight: QdrFlight, k: int, cutoff_hz: float = 1.0,
                          lags_s: np.ndarray | None = None) -> DotMounting:
    """Rotation and lag between DOT k and the drone body, from gyro vs attitude rate.

    Both rates are low-passed at cutoff_hz (zero phase; the 10 Hz attitude, rounded to
    0.1 deg, cannot say more), the DOT's is sampled at GT epochs + lag, and for each lag
    on a grid (default: 20 ms steps over +-1.5 s, then 2 ms around the best) the best rotation in the least-squares
    sense (Kabsch, means removed so the DOT's bias does not pull it) is found; the lag with
    the smallest residual wins. Units: rad/s, s; frames: body (x fwd, y right, z down).
    """
    imu = flight.imus[k]
    nav = flight.nav
    wb = lowpass(nav.t_s, body_rate_from_attitude(nav.t_s, nav.rpy_rad), cutoff_hz)
    wd = lowpass(imu.t_s, imu.w_ib_b_radps, cutoff_hz)
    edge = 1.0  # s dropped at each end: filter and Savitzky-Golay end effects

    def fit(lag):
        tq = nav.t_s + lag  # the DOT time of the event GT shows at t
        m = (tq >= imu.t_s[0] + edge) & (tq <= imu.t_s[-1] - edge) & \
            (nav.t_s >= nav.t_s[0] + edge) & (nav.t_s <= nav.t_s[-1] - edge)
        a = np.column_stack([np.interp(tq[m], imu.t_s, wd[:, j]) for j in range(3)])
        b = wb[m]
        am, bm = a - a.mean(0), b - b.mean(0)
        r = _kabsch(am, bm)
        return float(np.mean((am - bm @ r.T) ** 2)), float(lag), r, a, b

    if lags_s is None:  # coarse 20 ms grid over +-1.5 s, then 2 ms around the best
        coarse = min((fit(x) for x in np.arange(-1.5, 1.5001, 0.02)), key=lambda z: z[0])
        lags = coarse[1] + np.arange(-0.02, 0.02001, 0.002)
    else:
        lags = np.asarray(lags_s, float)
    best = min((fit(x) for x in lags), key=lambda z: z[0])
    _, lag, r, a, b = best
    resid = a - b @ r.T
    corr = np.array([np.corrcoef(a[:, j], (b @ r.T)[:, j])[0, 1] for j in range(3)])
    ang = euler_from_dcm(r.T, degrees=True)  # C_body_dot -> rpy
    return DotMounting(C_dot_body=r, angles_deg=ang, lag_s=float(lag), corr=corr,
                       rms_radps=np.sqrt(np.mean((resid - resid.mean(0)) ** 2, axis=0)),
                       bias_radps=resid.mean(0))
