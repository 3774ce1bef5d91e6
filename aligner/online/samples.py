"""The pieces of aligner.online that are not the estimators: the estimate it returns,
samples as rows (aligner_imu_t, aligner_nav_t) and their range checks without numpy, and
the information-weighted combination of the segments' estimates after a gap."""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, replace

import numpy as np

from ..core import validate
from ..core.columns import IMU_ACCEL, IMU_GYRO, MASTER_ATTITUDE, MASTER_POSITION, MASTER_VELOCITY
from ..generated import kalman_state as S


@dataclass(frozen=True)
class OnlineEstimate:
    """The latest estimate. epoch: index of the slave epoch it is for (0 = the first);
    t_s: its time, s. bias_acc_mps2, bias_gyro_radps (3,): body axes; sigma_* their
    one-sigma (NaN while the differential method has measured no noise yet: fewer than 3
    clusters of 0.2 s). misalignment_rad, lever_arm_m and their sigmas (3,): the Kalman
    filter's when estimated, else None. backend: "c" | "python"."""

    epoch: int
    t_s: float
    bias_acc_mps2: np.ndarray
    bias_gyro_radps: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    misalignment_rad: np.ndarray | None
    sigma_misalignment_rad: np.ndarray | None
    lever_arm_m: np.ndarray | None
    sigma_lever_arm_m: np.ndarray | None
    backend: str


def vec3(name, v) -> tuple:
    if isinstance(v, (tuple, list)) and len(v) == 3 or isinstance(v, np.ndarray) and v.shape == (3,):
        with contextlib.suppress(TypeError, ValueError):
            return tuple(map(float, v))      # the common case, without numpy's overhead
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 components, got {v!r}")
    return tuple(float(x) for x in a)


def bounds_of(columns) -> tuple:
    """(lowest, largest |value|) accepted per column (aligner.core.validate's ranges)."""
    return tuple((validate.LOWER[c][0] if c in validate.LOWER else -math.inf, validate.limit_of(c)) for c in columns)


#: the ranges of a slave sample (f, w) and of a master solution (rpy, v, lat, lon, h)
IMU_BOUNDS = bounds_of(IMU_ACCEL + IMU_GYRO)
NAV_BOUNDS = bounds_of(MASTER_ATTITUDE + MASTER_VELOCITY + MASTER_POSITION)


def within(bounds, values) -> bool:
    """Whether every value is finite and in its range (validate.check_*_sample's test,
    without numpy: a value it would refuse fails here, and then validate names it)."""
    return all(math.isfinite(v) and lo <= v and abs(v) <= hi for (lo, hi), v in zip(bounds, values))


VECTORS = ("bias_acc_mps2", "bias_gyro_radps", "misalignment_rad", "lever_arm_m")
PRIOR_SLICES = {"bias_acc_mps2": S.B_A, "bias_gyro_radps": S.B_G, "misalignment_rad": S.MU, "lever_arm_m": S.LEVER}


def combine(parts) -> OnlineEstimate:
    """The segments' estimates combined per axis, information adding as in
    aligner.estimators.segments.combine: information 1/sigma^2, less the prior's 1/prior^2
    for a filter (what the segment's data added, as the batch C filter's segments give it);
    x = sum I_i x_i / sum I_i, sigma = (sum I_i)^-1/2. The per-axis (diagonal) form: the
    online estimators report sigmas, not covariances. An axis no segment informs keeps the
    latest segment's value and sigma. parts: [(OnlineEstimate, prior sigma (N_STATE,) or None)]."""
    latest = parts[-1][0]
    out = {}
    for name in VECTORS:
        if getattr(latest, name) is None:
            continue
        xs = np.array([getattr(e, name) for e, _ in parts], dtype=float)
        sig = np.array([getattr(e, "sigma_" + name) for e, _ in parts], dtype=float)
        prior = np.array([np.zeros(3) if p is None else 1.0 / p[PRIOR_SLICES[name]] ** 2 for _, p in parts])
        ok = np.isfinite(xs) & np.isfinite(sig) & (sig > 0)
        info = np.where(ok, 1.0 / np.where(ok, sig, 1.0) ** 2 - prior, 0.0)
        info = np.where(info > 0, info, 0.0)
        total = info.sum(axis=0)
        has = total > 0
        x = np.where(has, np.sum(info * np.where(ok, xs, 0.0), axis=0) / np.where(has, total, 1.0), xs[-1])
        s = np.where(has, 1.0 / np.sqrt(np.where(has, total, 1.0)), sig[-1])
        out[name], out["sigma_" + name] = x, s
    return replace(latest, **out)


def sample_rows(width: int, t_s, *columns) -> np.ndarray:
    """The samples as C-contiguous float64 rows (t, columns...), `width` doubles each
    (IMU_ROW, NAV_ROW); ValueError for a shape that does not fit."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    out = np.empty((len(t), width))
    out[:, 0] = t
    col = 1
    for values, size, name in columns:
        a = np.asarray(values, dtype=float)
        if a.shape != ((len(t),) if size == 1 else (len(t), size)):
            raise ValueError(f"{name} must have shape ({len(t)}{', ' + str(size) if size > 1 else ''}) for "
                             f"{len(t)} time stamps, got {a.shape}")
        out[:, col:col + size] = a.reshape(len(t), size)
        col += size
    return out
