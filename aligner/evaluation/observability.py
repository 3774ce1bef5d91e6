"""Observability of a maneuver, before any estimate: the Cramer-Rao bound of the
windowed estimator (aligner.estimators.windowed) growing with the window, and the
`aligner observability` table.

The criterion (which directions are unobservable, and why) is aligner.diagnostics.fisher's;
:func:`analyse`, :class:`Observability` and the limits are re-exported here.

The axis matrices M_a, M_g (docs/sensor-model.md; estimate_scale_factor: their
diagonals, estimate_axis_misalignment: their off-diagonal entries) are reported from the
Fisher information of the IMU-to-IMU regression (aligner.estimators.imu_to_imu.fisher_information)
on the record's master IMU: the same slave model with the master's own IMU as the
reference, the same criterion (aligner.diagnostics.fisher) on its unknowns (biases, the options'
unknowns, and the entries of M).

Public: :func:`bounds_at_times` (the bound growing with the window),
:func:`axis_matrix_bounds` (the axis matrices' bounds and flags from the imu regression),
:func:`report` (the `aligner observability` table, from a simulated scenario or from
files).
"""
from __future__ import annotations

import numpy as np

from ..core.columns import INSTANT
from ..core.grades import noise_densities
from ..diagnostics.fisher import (  # noqa: F401  (re-exported: the criterion's public names)
    ABSOLUTE_SCALES,
    CONDITION_INDEX_LIMIT,
    Observability,
    analyse,
    unknown_group,
)
from ..estimators.imu_to_imu import fisher_information, weak_matrix_entries
from ..estimators.windowed.data import prepare
from ..estimators.windowed.model import N_THETA, PARAM_NAMES
from ..estimators.windowed.solve import active_mask, normal_equations
from ..sim.simulator import simulate


def bounds_at_times(data, active, times_s, theta=None, chunk_steps=2000):
    """Observability of the growing window [t_0, t_0 + T] for each T in times_s (s).

    data: an aligner.estimators.windowed.WindowedData; active: bool (aligner.estimators.windowed.model.N_THETA,)
    mask of the unknowns (aligner.estimators.windowed.solve.active_mask).
    The Fisher information is the sum of the step blocks J_k^T J_k at theta (default 0:
    the bound depends on theta only at second order). Returns a list of Observability,
    one per T (T beyond the record is clipped to it)."""
    active = np.asarray(active, dtype=bool)
    theta = np.zeros(N_THETA) if theta is None else np.asarray(theta, dtype=float)
    t = data.t_s
    ends = [int(min(np.searchsorted(t, t[0] + T - 1e-9), len(t) - 1)) for T in times_s]
    names = [n for n, on in zip(PARAM_NAMES, active) if on]
    out, h, k = [], np.zeros((N_THETA, N_THETA)), 0
    for e in ends:
        while k < e:
            k1 = min(k + chunk_steps, e)
            h += normal_equations(data, theta, k, k1, active)[0]
            k = k1
        out.append(analyse(h[np.ix_(active, active)], names))
    return out


def axis_matrix_bounds(master, n_acc_mps_rts, n_gyro_rad_rts, times_s, *, estimate_misalignment=False,
                       estimate_lever_arm=False, estimate_time_offset=False, estimate_scale_factor=True,
                       estimate_axis_misalignment=True) -> dict:
    """The axis matrices' observability from the imu regression's Fisher information on
    the master IMU record (aligner.estimators.imu_to_imu.fisher_information) for each window length
    in times_s (s): {"method": "imu", "names": the entries of M ("M_a_xx" ... "M_g_yz",
    the ones estimated), "bounds": [[Cramer-Rao bound or None (unobservable) per entry]
    per window] (dimensionless), "observable": [[bool]...], "combinations": [[the
    unobservable combinations of all the regression's unknowns]...], "all_names": the
    regression's unknowns}; an entry whose own information cannot halve its a-priori
    range (aligner.estimators.imu_to_imu.weak_matrix_entries) is not estimated, as in the estimate,
    and reported unobservable. n_acc_mps_rts, n_gyro_rad_rts: the slave's noise densities
    (m/s/sqrt(s), rad/sqrt(s), scalar or per axis)."""
    if not (estimate_scale_factor or estimate_axis_misalignment):
        raise ValueError("axis_matrix_bounds needs estimate_scale_factor or estimate_axis_misalignment")
    names, hs = fisher_information(master, n_acc_mps_rts, n_gyro_rad_rts, times_s=times_s,
                                   estimate_misalignment=estimate_misalignment,
                                   estimate_lever_arm=estimate_lever_arm, estimate_time_offset=estimate_time_offset,
                                   estimate_scale_factor=estimate_scale_factor,
                                   estimate_axis_misalignment=estimate_axis_misalignment)
    idx = [i for i, n in enumerate(names) if unknown_group(n) in ("M_a", "M_g")]
    bounds, flags, combos = [], [], []
    for h in hs:
        # as the estimate: the entries the record says (almost) nothing about on their
        # own are not estimated, the rest analysed without them
        keep = ~weak_matrix_entries(np.diag(h), names)
        o = analyse(h[np.ix_(keep, keep)], [n for n, k in zip(names, keep) if k])
        sigma, ok = np.full(len(names), np.nan), np.zeros(len(names), dtype=bool)
        sigma[keep], ok[keep] = o.sigma, o.observable
        bounds.append([None if not np.isfinite(sigma[i]) else float(sigma[i]) for i in idx])
        flags.append([bool(ok[i]) for i in idx])
        combos.append(list(o.combinations) + [f"{names[i]} alone (not estimated: too little information of its "
                                              "own)" for i in idx if not keep[i]])
    return dict(method="imu", names=[names[i] for i in idx], all_names=list(names), bounds=bounds,
                observable=flags, combinations=combos)


#: times of the `aligner observability` table, s
REPORT_TIMES_S = (1.0, 3.0, 10.0, 60.0)


def report(*, scenario: str | None = None, grade: str = "paper", heading_deg: float = 0.0,
           master=None, slave=None, estimate_misalignment=False, estimate_lever_arm=False,
           estimate_time_offset=False, estimate_scale_factor=False, estimate_axis_misalignment=False,
           times_s=REPORT_TIMES_S, seed: int = 0, imu_samples=INSTANT, vrw_mps_rts=None,
           arw_rad_rts=None) -> dict:
    """The observability table before any estimate.

    Either scenario (S1..S4, simulated at `grade`, long enough for max(times_s)) or
    master/slave (MasterData/ImuData; the noise from vrw/arw, else `grade` if given,
    else estimated from the record). Returns {"times_s", "names", "units", "bounds":
    [[sigma or None per unknown] per time], "observable": [[bool]...], "combinations":
    [[str]...], "noise": {...}}; with estimate_scale_factor or estimate_axis_misalignment
    also "axis_matrices": :func:`axis_matrix_bounds` on the master IMU with the same noise
    and options (a master without its IMU is an error then)."""
    if scenario is not None:
        sim = simulate(scenario, heading_deg=heading_deg, grade=grade, duration_s=max(times_s), seed=seed,
                       imu_samples=imu_samples)
        master, slave = sim.master, sim.slave
    elif master is None or slave is None:
        raise ValueError("give a scenario, or both master and slave")
    rate = 1.0 / float(np.median(np.diff(slave.t_s)))
    n_acc, n_gyro = noise_densities(grade, rate, vrw_mps_rts=vrw_mps_rts, arw_rad_rts=arw_rad_rts)
    active = active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset)
    data = prepare(master, slave, n_acc=n_acc, n_gyro=n_gyro,
                   need_kinematics=bool(estimate_misalignment or estimate_lever_arm or estimate_time_offset))
    obs = bounds_at_times(data, active, times_s)
    names = obs[0].names
    units = {"b_a": "m/s^2", "b_g": "rad/s", "mu": "rad", "r": "m", "tau": "s"}
    t_len = float(data.t_s[-1] - data.t_s[0])
    extra = {}
    if estimate_scale_factor or estimate_axis_misalignment:
        if master.imu is None:
            raise ValueError("the axis matrices' observability is computed on the master's IMU (the imu "
                             "regression): the master file has no fx_mps2 ... wz_radps columns")
        extra["axis_matrices"] = axis_matrix_bounds(
            master, data.n_acc, data.n_gyro, times_s, estimate_misalignment=estimate_misalignment,
            estimate_lever_arm=estimate_lever_arm, estimate_time_offset=estimate_time_offset,
            estimate_scale_factor=estimate_scale_factor, estimate_axis_misalignment=estimate_axis_misalignment)
    return dict(times_s=[min(float(T), t_len) for T in times_s], names=names,
                units=[units[unknown_group(n)] for n in names],
                bounds=[[None if not np.isfinite(s) else float(s) for s in o.sigma] for o in obs],
                observable=[[bool(b) for b in o.observable] for o in obs],
                combinations=[list(o.combinations) for o in obs],
                noise=dict(vrw_mps_rts=data.n_acc.tolist(), arw_rad_rts=data.n_gyro.tolist(),
                           source=data.noise_source), **extra)
