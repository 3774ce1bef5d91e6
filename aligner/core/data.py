"""Small containers for the data every module passes around.

All arrays are numpy float64. Shapes: N epochs; vectors are (N, 3).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .columns import IMU_SAMPLES, INSTANT


@dataclass
class NavSolution:
    """A navigation solution at N epochs.

    t_s: (N,) time, s. rpy_rad: (N, 3) roll, pitch, yaw (ZYX, C_b^n = Rz Ry Rx), rad.
    v_ned_mps: (N, 3) velocity in NED, m/s. lat_rad, lon_rad, h_m: (N,) WGS-84 geodetic
    latitude, longitude (rad) and ellipsoidal height (m).
    """

    t_s: np.ndarray
    rpy_rad: np.ndarray
    v_ned_mps: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def at(self, k: int) -> "NavState":
        """The state at epoch k."""
        return NavState(
            rpy_rad=self.rpy_rad[k].copy(), v_ned_mps=self.v_ned_mps[k].copy(),
            lat_rad=float(self.lat_rad[k]), lon_rad=float(self.lon_rad[k]), h_m=float(self.h_m[k]),
        )


@dataclass
class NavState:
    """One navigation state (initial condition of the strapdown integration)."""

    rpy_rad: np.ndarray
    v_ned_mps: np.ndarray
    lat_rad: float
    lon_rad: float
    h_m: float


@dataclass
class ImuData:
    """IMU samples at N epochs, body frame.

    t_s: (N,) s. f_b_mps2: (N, 3) specific force, m/s^2. w_ib_b_radps: (N, 3) angular rate
    of body w.r.t. inertial space, rad/s. samples: what a sample means (docs/formulation.md
    section 7): "instant" (value at t_k), "mean-prev" (mean over [t_k-1, t_k]),
    "mean-next" (mean over [t_k, t_k+1]). source: the file (or "<...>") the samples came
    from, for messages. bridged: None, or (N,) booleans: True for a sample that was not
    in the record but put back by interpolation across a drop-out (aligner.records.gaps); its
    value carries extra noise (aligner.records.gaps.BRIDGED_VARIANCE_FACTOR). time_origin_s: the
    absolute time of t_s = 0 (e.g. Unix or GPS seconds, a whole number), so that t_s
    stays relative and keeps float64's precision. names: {aligner column (aligner.core.columns,
    e.g. "fz_mps2"): (kind, name)} the user knows it by, for messages: ("column", "acc3")
    through a column map, ("field", "sensor_combined.accelerometer_m_s2[2]") in a ULog,
    ("field", "/imu linear_acceleration.z") in a bag; empty: aligner's own names
    (aligner.core.errors.user_name).
    """

    t_s: np.ndarray
    f_b_mps2: np.ndarray
    w_ib_b_radps: np.ndarray
    samples: str = INSTANT
    source: str = "<memory>"
    bridged: np.ndarray | None = None
    time_origin_s: float = 0.0
    names: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.samples not in IMU_SAMPLES:
            raise ValueError(f"imu samples must be one of {IMU_SAMPLES}, got {self.samples!r}")
        if self.bridged is not None:
            self.bridged = np.asarray(self.bridged, dtype=bool).reshape(-1)
            if len(self.bridged) != len(self.t_s):
                raise ValueError(f"bridged has {len(self.bridged)} flags for {len(self.t_s)} samples")

    def __len__(self) -> int:
        return len(self.t_s)

    def subset(self, index) -> "ImuData":
        """The samples at `index` (a slice, a boolean mask or indices), every per-sample
        array taken alike (the bridged flags too)."""
        return dataclasses.replace(
            self, t_s=np.asarray(self.t_s)[index], f_b_mps2=np.asarray(self.f_b_mps2)[index],
            w_ib_b_radps=np.asarray(self.w_ib_b_radps)[index],
            bridged=None if self.bridged is None else self.bridged[index])


@dataclass
class MasterData:
    """The master: its navigation solution and, when recorded, its own IMU."""

    nav: NavSolution
    imu: ImuData | None = None
    source: str = "<memory>"
    #: absolute time of t_s = 0 (Unix or GPS seconds, a whole number); see ImuData
    time_origin_s: float = 0.0
    #: {aligner column of the navigation solution: (kind, name)} the user knows it by; see ImuData
    names: dict = field(default_factory=dict)


@dataclass
class Truth:
    """What a simulation drew or set for the slave (written as truth.json)."""

    bias_acc_mps2: np.ndarray
    bias_gyro_radps: np.ndarray
    params: dict = field(default_factory=dict)
