"""The time interval master and slave share, and the master resampled to new epochs (attitude on SO(3), the rest by splines).

Maths on records already read and checked (aligner.io.csv_files): :func:`common_interval`
refuses two records that do not overlap, naming both files; :func:`resample_master`
interpolates the master to the slave's epochs (aligner.records.epochs) or any others,
its errors in its docstring (tests/test_io.py measures them).
"""
from __future__ import annotations

import math

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InputError, where
from ..core.samples import cell_edges
from ..io.csv_files import source_of, times


def common_interval(master, slave, min_overlap_s: float = 0.0) -> tuple[float, float]:
    """The time interval (t0, t1), s, covered by both the master and the slave.

    master: MasterData (or NavSolution); slave: ImuData. Raises InputError naming both
    files when they do not overlap by more than min_overlap_s seconds.
    """
    tm, ts = times(master), times(slave)
    t0, t1 = max(tm[0], ts[0]), min(tm[-1], ts[-1])
    if t1 - t0 > min_overlap_s:
        return float(t0), float(t1)
    pm, ps = source_of(master), source_of(slave)
    if tm[-1] < ts[-1]:
        rm, rs = tm.size, 1  # the master ends before (or soon after) the slave starts
    else:
        rm, rs = 1, ts.size  # the slave ends before (or soon after) the master starts
    raise InputError(
        pm, C.TIME, rm,
        f"master and slave times do not overlap (by more than {min_overlap_s:.6g} s): "
        f"master covers {float(tm[0])!r} .. {float(tm[-1])!r} s, slave {float(ts[0])!r} .. {float(ts[-1])!r} s",
        other_path=ps, other_row=rs)


# --- resampling ------------------------------------------------------------------------------
def resample_master(master: MasterData, t_s, *, attitude: str = "slerp") -> MasterData:
    """The master interpolated to the epochs t_s (s), e.g. the slave's.

    Attitude is interpolated on the rotation group, never angle by angle: C_b^n =
    Rotation.from_euler('ZYX', [yaw, pitch, roll]); attitude="slerp" (default) is scipy's
    Slerp, geodesic between neighbouring epochs, error h^2/8 max|dw/dt| for master step h
    (tests/test_io.py measures it); attitude="spline" is scipy's RotationSpline, C2 and
    cubic: error O(h^4) inside, but O(h^2) within a few steps of the ends (its natural
    end conditions), so use it for long records at a low master rate.
    Either way the yaw wrap at +-pi is no discontinuity; yaw comes back in the master's
    convention ([0, 2 pi) if any master yaw exceeds pi, else (-pi, pi]).
    Velocity, latitude, longitude (unwrapped, then wrapped back) and height: not-a-knot
    cubic splines, error O(h^4) on smooth data versus O(h^2) for linear interpolation.
    The master IMU, if any, is resampled too: "instant" samples by cubic spline; "mean-prev"
    / "mean-next" samples through a cubic spline of their running integral (the delta-v /
    delta-theta sums), differenced over the new sample intervals, so a new sample is again
    the mean over its own interval (error O(h^3)). At epochs equal to a master epoch the
    master's values are returned bit for bit ("instant" samples included).

    Raises InputError if t_s is not finite and strictly increasing (at least 2 epochs),
    or reaches outside the master's time span.
    """
    if attitude not in ("slerp", "spline"):
        raise ValueError(f"attitude must be 'slerp' or 'spline', got {attitude!r}")
    t = np.asarray(t_s, dtype=float).reshape(-1)
    req = "<requested epochs>"
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InputError(req, C.TIME, int(bad[0]) + 1, f"epoch {t[bad[0]]} is not finite")
    if t.size < 2:
        raise InputError(req, C.TIME, None, f"need at least 2 epochs, got {t.size}")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(req, C.TIME, k + 1, f"epoch {float(t[k])!r} s is not after {float(t[k - 1])!r} s")
    nav = master.nav
    tm = np.asarray(nav.t_s, dtype=float)
    path = source_of(master)
    _check_span(path, tm, t, req)
    if master.imu is not None:
        _check_span(path, np.asarray(master.imu.t_s, dtype=float), t, req)

    knot = np.searchsorted(tm, t)
    knot = np.minimum(knot, tm.size - 1)
    exact = tm[knot] == t  # requested epochs that are master epochs

    # scipy.interpolate (and the scipy.optimize it loads) is among scipy's slowest imports:
    # here, where a master is resampled, not in every command that imports this module
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline, Slerp

    # attitude on SO(3)
    rpy = np.asarray(nav.rpy_rad, dtype=float)
    rot = Rotation.from_euler("ZYX", rpy[:, ::-1])
    interp = Slerp(tm, rot) if attitude == "slerp" else RotationSpline(tm, rot)
    ypr = interp(t).as_euler("ZYX")
    if np.any(rpy[:, 2] > math.pi):
        ypr[:, 0] = np.mod(ypr[:, 0], 2 * math.pi)
    rpy_new = ypr[:, ::-1].copy()
    rpy_new[exact] = rpy[knot[exact]]

    def spline(y):
        out = CubicSpline(tm, y, axis=0)(t)
        out[exact] = np.asarray(y)[knot[exact]]
        return out

    lon = np.asarray(nav.lon_rad, dtype=float)
    lon_new = spline(np.unwrap(lon))
    if np.any(lon > math.pi):
        lon_new = np.mod(lon_new, 2 * math.pi)
    else:
        lon_new = np.mod(lon_new + math.pi, 2 * math.pi) - math.pi
    lon_new[exact] = lon[knot[exact]]

    new_nav = NavSolution(
        t_s=t.copy(), rpy_rad=rpy_new, v_ned_mps=spline(np.asarray(nav.v_ned_mps, dtype=float)),
        lat_rad=spline(np.asarray(nav.lat_rad, dtype=float)), lon_rad=lon_new,
        h_m=spline(np.asarray(nav.h_m, dtype=float)),
    )
    imu = None
    if master.imu is not None:
        imu = ImuData(
            t_s=t.copy(),
            f_b_mps2=_resample_imu_signal(master.imu.t_s, master.imu.f_b_mps2, t, master.imu.samples),
            w_ib_b_radps=_resample_imu_signal(master.imu.t_s, master.imu.w_ib_b_radps, t,
                                              master.imu.samples),
            samples=master.imu.samples, source=path, time_origin_s=master.imu.time_origin_s,
            names=master.imu.names,
        )
    return MasterData(nav=new_nav, imu=imu, source=master.source, time_origin_s=master.time_origin_s,
                      names=master.names)


def _check_span(path: str, tm: np.ndarray, t: np.ndarray, req: str) -> None:
    if t[0] < tm[0]:
        raise InputError(path, C.TIME, 1,
                         f"requested epoch {float(t[0])!r} s ({where(req, 1)} of the requested epochs) "
                         f"is before the master's first epoch {float(tm[0])!r} s")
    if t[-1] > tm[-1]:
        raise InputError(path, C.TIME, tm.size,
                         f"requested epoch {float(t[-1])!r} s ({where(req, t.size)} of the requested "
                         f"epochs) is after the master's last epoch {float(tm[-1])!r} s")


def _resample_imu_signal(tm, x, t, samples: str) -> np.ndarray:
    """IMU samples x (N, 3) at tm, meaning `samples`, resampled to the epochs t."""
    from scipy.interpolate import CubicSpline

    tm = np.asarray(tm, dtype=float)
    x = np.asarray(x, dtype=float)
    if samples == C.INSTANT:
        out = CubicSpline(tm, x, axis=0)(t)
        knot = np.minimum(np.searchsorted(tm, t), tm.size - 1)
        exact = tm[knot] == t
        out[exact] = x[knot[exact]]
        return out
    # running integral S at interval boundaries tau: sample k is the mean over its
    # interval, the first (mean-prev) or last (mean-next) interval taken as long as its
    # neighbour's
    tau, t_new = cell_edges(tm, samples), cell_edges(t, samples)
    s = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x * np.diff(tau)[:, None], axis=0)])
    # the new boundary one step beyond t lies within one new (shorter) step of tau's end;
    # the spline's end polynomial covers it
    s_new = CubicSpline(tau, s, axis=0)(t_new)
    return np.diff(s_new, axis=0) / np.diff(t_new)[:, None]
