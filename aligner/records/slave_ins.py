"""The slave INS run from the master, against it: its errors eps, dv, dp on their common epochs.

What the windowed estimator fits (aligner.estimators.windowed.data.prepare) and the
plots show (aligner.results.plots.slave_error_figures).
"""
from __future__ import annotations

import numpy as np

from ..core.data import ImuData, MasterData, NavState
from ..core.errors import InsRunawayError, MisalignmentLimitError
from ..core.ins import integrate
from ..core.misalignment import misalignment
from ..core.rotations import wrap_pi
from ..io.csv_files import source_of
from .resample import resample_master

#: master steps left out at each end of a resampled master (slave_errors): the rotation
#: spline's end error, O(h^2) at the end knot, is below 1e-3 of it after 5 knots
MASTER_END_STEPS = 5


def slave_errors(master: MasterData, slave: ImuData, gravity: str = "wgs84"):
    """Run the slave INS from the master's state at the first common epoch and return
    (master on the slave epochs, slave NavSolution, eps (N,3) rad, dv (N,3) m/s, dp (N,3))."""
    t = np.asarray(slave.t_s, dtype=float)
    tm = np.asarray(master.nav.t_s, dtype=float)
    keep = (t >= tm[0]) & (t <= tm[-1])
    if (not (len(tm) == len(t) and np.array_equal(tm, t)) and len(tm) > 4 * MASTER_END_STEPS and len(t) > 1
            and np.median(np.diff(tm)) > 0.5 * np.median(np.diff(t))):
        # master resampled: the rotation spline is O(h^4) inside but O(h^2) near its ends
        # (natural end conditions; the error decays by ~2 - sqrt(3) per knot inward). The
        # windowed fit weighs every attitude increment, so the epochs within
        # MASTER_END_STEPS master steps of the master's ends are left out (a 50-Hz
        # master's end-step attitude error, ~1e-7 rad, put a paper-grade gyro bias 17
        # sigma off). Inside a long record the master carries margin beyond each
        # segment (aligner.estimators.segments), and nothing is lost; a master much faster than the
        # slave (step under half the slave's) has an end error h^2 too small to matter.
        keep &= (t >= tm[MASTER_END_STEPS]) & (t <= tm[-1 - MASTER_END_STEPS])
    if keep.sum() < 3:
        raise ValueError("master and slave share fewer than 3 epochs")
    if not keep.all():
        slave = slave.subset(keep)
        t = slave.t_s
    if len(tm) == len(t) and np.array_equal(tm, t):
        m = master
    else:
        m = resample_master(master, t, attitude="spline")
    nav = m.nav
    init = NavState(rpy_rad=nav.rpy_rad[0].copy(), v_ned_mps=nav.v_ned_mps[0].copy(),
                    lat_rad=float(nav.lat_rad[0]), lon_rad=float(nav.lon_rad[0]), h_m=float(nav.h_m[0]))
    sl = integrate(t, slave.f_b_mps2, slave.w_ib_b_radps, init, imu_samples=slave.samples, gravity=gravity)
    try:
        eps = misalignment(nav.rpy_rad, sl.rpy_rad, order="exact")
    except MisalignmentLimitError as exc:
        # a runaway: aligner.estimators.breakdown names the remedy, whichever check saw it first
        raise InsRunawayError.misalignment(source_of(slave), exc, t[0], t[-1]) from None
    dv = sl.v_ned_mps - nav.v_ned_mps
    dp = np.stack([sl.lat_rad - nav.lat_rad, wrap_pi(sl.lon_rad - nav.lon_rad), sl.h_m - nav.h_m], axis=-1)
    return m, slave, sl, eps, dv, dp
