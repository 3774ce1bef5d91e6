"""Simulated records that are partly no calibration data: an IMU that clips, a flight that ends in a crash.

    sim = aligner.simulate("S1", grade="consumer", seed=1)
    clipped = clip_record(sim.master, sim.slave, at_s=[20.0, 40.0])      # shocks clipped at +-16 g
    crashed = crash_record(sim.master, sim.slave, at_s=50.0)             # impact, tumble, rest upside down

Both return (MasterData, ImuData) copies; the input is not changed.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.data import ImuData, MasterData

G_MPS2 = 9.80665


def clip_record(master: MasterData, slave: ImuData, at_s, *, range_mps2: float = 16.0 * G_MPS2,
                peak_mps2: float = 30.0 * G_MPS2, samples: int = 3, axis: int = 2) -> tuple[MasterData, ImuData]:
    """A shock at each time of at_s (s) on the slave's accelerometer axis `axis`, clipped at +-range_mps2.

    The shock is zero-mean, so the true motion (the master's) is unchanged: +peak_mps2
    over `samples` samples, then -peak_mps2 / 3 over 3 * samples samples. Clipped at
    range_mps2, its sum is no longer zero: the slave integrates a velocity error of
    (peak - range) * samples * step (about 4.1 m/s at 100 Hz with the defaults), which a
    calibration that used these samples would read as a bias.
    """
    f = np.asarray(slave.f_b_mps2, dtype=float).copy()
    t = np.asarray(slave.t_s, dtype=float)
    for t0 in np.atleast_1d(at_s):
        k = int(np.searchsorted(t, float(t0)))
        f[k:k + samples, axis] += peak_mps2
        f[k + samples:k + 4 * samples, axis] -= peak_mps2 / 3.0
    f = np.clip(f, -range_mps2, range_mps2)
    return master, dataclasses.replace(slave, f_b_mps2=f)


def crash_record(master: MasterData, slave: ImuData, at_s: float, *, impact_mps2: float = 20.0 * G_MPS2,
                 tumble_s: float = 0.5, impact_samples: int = 2) -> tuple[MasterData, ImuData]:
    """The record from at_s (s) on replaced by a crash: an impact of impact_mps2 along the
    slave's x axis for impact_samples samples, a tumble about x through 180 deg over
    tumble_s (slave gyro x at pi / tumble_s, master roll going to 180 deg), then rest
    upside down to the end (slave f = (0, 0, +g), w = 0, plus the record's own noise
    taken from the samples' differences; master velocity zero, position frozen).
    """
    t = np.asarray(slave.t_s, dtype=float)
    f = np.asarray(slave.f_b_mps2, dtype=float).copy()
    w = np.asarray(slave.w_ib_b_radps, dtype=float).copy()
    k0 = int(np.searchsorted(t, float(at_s)))
    rng = np.random.default_rng(0)
    # the record's own per-sample noise: the rms of second differences / sqrt(6) for white noise
    sf = np.std(np.diff(f[:k0], 2, axis=0), axis=0) / np.sqrt(6.0)
    sw = np.std(np.diff(w[:k0], 2, axis=0), axis=0) / np.sqrt(6.0)
    n = t.size - k0
    f[k0:] = np.array([0.0, 0.0, G_MPS2]) + rng.standard_normal((n, 3)) * sf
    w[k0:] = rng.standard_normal((n, 3)) * sw
    f[k0:k0 + impact_samples, 0] = impact_mps2
    tumbling = (t >= t[k0]) & (t < t[k0] + tumble_s)
    w[tumbling, 0] += np.pi / tumble_s
    f[tumbling] = np.array([0.0, 0.0, -G_MPS2]) + rng.standard_normal((int(tumbling.sum()), 3)) * sf
    f[k0:k0 + impact_samples, 0] = impact_mps2
    nav = master.nav
    tm = np.asarray(nav.t_s, dtype=float)
    j0 = int(np.searchsorted(tm, float(at_s)))
    rpy = np.asarray(nav.rpy_rad, dtype=float).copy()
    v = np.asarray(nav.v_ned_mps, dtype=float).copy()
    lat, lon, h = (np.asarray(x, dtype=float).copy() for x in (nav.lat_rad, nav.lon_rad, nav.h_m))
    roll0 = rpy[j0, 0] if j0 < tm.size else 0.0
    rpy[j0:, 0] = roll0 + np.pi * np.clip((tm[j0:] - tm[j0]) / tumble_s, 0.0, 1.0)
    rpy[j0:, 0] = (rpy[j0:, 0] + np.pi) % (2 * np.pi) - np.pi
    v[j0:] = 0.0
    for x in (lat, lon, h):
        x[j0:] = x[max(j0 - 1, 0)]
    nav = dataclasses.replace(nav, rpy_rad=rpy, v_ned_mps=v, lat_rad=lat, lon_rad=lon, h_m=h)
    imu = master.imu
    if imu is not None:
        mf = np.asarray(imu.f_b_mps2, dtype=float).copy()
        mw = np.asarray(imu.w_ib_b_radps, dtype=float).copy()
        ti = np.asarray(imu.t_s, dtype=float)
        i0 = int(np.searchsorted(ti, float(at_s)))
        mf[i0:] = [0.0, 0.0, G_MPS2]
        mw[i0:] = 0.0
        tum = (ti >= ti[min(i0, ti.size - 1)]) & (ti < float(at_s) + tumble_s)
        mw[tum, 0] = np.pi / tumble_s
        mf[tum] = [0.0, 0.0, -G_MPS2]
        imu = dataclasses.replace(imu, f_b_mps2=mf, w_ib_b_radps=mw)
    return dataclasses.replace(master, nav=nav, imu=imu), dataclasses.replace(slave, f_b_mps2=f, w_ib_b_radps=w)
