"""The master and the slave on common epochs: the slave's, inside both records."""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InputError
from .resample import common_interval, resample_master

#: master steps dropped at each end when the master is resampled (common_epochs).
RESAMPLE_EDGE_STEPS = 8


def common_epochs(master: MasterData, slave: ImuData) -> tuple[MasterData, ImuData]:
    """The master and slave on the slave's epochs inside their common interval.

    The master is resampled unless its epochs already are the slave's:
    aligner.records.resample.resample_master with attitude="spline" (RotationSpline, O(h^4)); slerp's
    O(h^2) error, h^2/8 max|dw/dt| = 4e-6 rad for a 50 Hz master in the S-turn S4,
    differentiated at 100 Hz, would swamp a 1e-6 rad/s gyro bias. The spline is only
    O(h^2) next to the master's ends, an error that decays by about 3.7 per master step
    (measured: 1.5e-6 rad at the end, 4e-11 rad 8 steps in, S4 at 50 Hz), so the
    interval is trimmed by RESAMPLE_EDGE_STEPS master steps at each end. Raises
    InputError when the records do not overlap.

    Any grids: the master may run at another rate than the slave (50 Hz, 37.3 Hz against
    100 Hz, no integer ratio) and both may be jittered (steps +-10 %) or carry bridged
    drop-outs: the splines are fitted on the real master epochs and evaluated at the
    real slave epochs (tests/test_gaps.py measures the accuracy). master and slave must
    share one time origin (aligner.records.gaps.condition gives them one).
    """
    t0, t1 = common_interval(master, slave)
    tm = np.asarray(master.nav.t_s, dtype=float)
    ts = np.asarray(slave.t_s, dtype=float)
    same = tm.shape == ts.shape and np.array_equal(tm, ts)
    if not same:
        k = RESAMPLE_EDGE_STEPS
        if len(tm) > 2 * k + 2:
            t0, t1 = max(t0, tm[k]), min(t1, tm[-1 - k])
    keep = (ts >= t0) & (ts <= t1)
    if keep.sum() < 2:
        raise InputError.about(slave, "t_s", 1, "fewer than 2 slave epochs inside the master's span")
    if not keep.all():
        slave = slave.subset(keep)   # the bridged flags and time origin go along
    if not same:
        master = resample_master(master, slave.t_s, attitude="spline")
    return master, slave


def run_of(tm: np.ndarray, ts: np.ndarray) -> slice | None:
    """slice(i, i + len(ts)) when ts equals tm[i:i + len(ts)], else None."""
    i = int(np.searchsorted(tm, ts[0]))
    if i + len(ts) <= len(tm) and np.array_equal(tm[i:i + len(ts)], ts):
        return slice(i, i + len(ts))
    return None


def master_subset(master: MasterData, index) -> MasterData:
    """The master at `index` (a slice, mask or indices of its navigation epochs): nav
    and, when it has one, its IMU (which must share the navigation epochs unless index
    is a slice the caller built for the IMU's own epochs) taken alike."""
    nav = master.nav
    sub = NavSolution(t_s=nav.t_s[index], rpy_rad=nav.rpy_rad[index], v_ned_mps=nav.v_ned_mps[index],
                      lat_rad=nav.lat_rad[index], lon_rad=nav.lon_rad[index], h_m=nav.h_m[index])
    imu = None if master.imu is None else master.imu.subset(index)
    return dataclasses.replace(master, nav=sub, imu=imu)
