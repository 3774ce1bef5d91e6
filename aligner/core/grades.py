"""Sensor grades (docs/formulation.md section 6): one home for what a grade means.

A :class:`SensorGrade` holds a slave IMU class's constant biases (fixed per axis, or a
magnitude range drawn per axis with a random sign), its white noise (a density, or a
per-sample standard deviation whose density is std / sqrt(rate)) and its bias
instability. The simulator draws from it (aligner.sim.sensors); the estimators read its noise
densities and bias magnitudes (their noise model and prior) from it, never from the
simulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .units import FOOT_M, G0_MPS2, UNITS  # noqa: F401  (G0_MPS2 re-exported)

# the unit factors of sensor specs, from aligner.core.units (written once there)
DEG = math.pi / 180.0
UG_MPS2 = UNITS["accel"]["ug"]
MG_MPS2 = UNITS["accel"]["mg"]
DEG_PER_H_RADPS = UNITS["rate"]["deg/h"]
DEG_PER_RTH_RAD_RTS = DEG / 60.0       # deg/sqrt(h) -> rad/sqrt(s)
FT_M = FOOT_M


@dataclass(frozen=True)
class SensorGrade:
    """One sensor grade, SI units.

    bias_acc_mps2 / bias_gyro_radps: fixed constant biases per axis (x, y, z), or None
        when drawn. bias_acc_range_mps2 / bias_gyro_range_radps: (lo, hi) magnitude range
        a drawn bias takes per axis (uniform, random sign), or None when fixed.
    vrw_mps_rts / arw_rad_rts: white-noise densities (m/s/sqrt(s), rad/sqrt(s)), or None
        when the grade is specified per sample: noise_std_acc_mps2 / noise_std_gyro_radps
        (per-sample standard deviations; density = std / sqrt(rate)).
    gm_sigma_gyro_radps, gm_tau_s: first-order Gauss-Markov gyro bias instability
        (steady-state sigma rad/s, correlation time s); 0 / None when none.
    axis_sigma_acc, axis_sigma_gyro: (scale factor, axis misalignment) one-sigma sizes of
        the axis matrices M_a, M_g (dimensionless): the sigma of each diagonal entry M_ii
        and of each off-diagonal entry M_ij = M_ji of the symmetric M
        (docs/sensor-model.md sections 2 and 4, the table there); (0, 0) when the grade
        has none (the paper grade). The simulator draws the six entries of each matrix
        independently, zero mean, when asked to (aligner.sim.sensors, draw_axis_matrices).
    """

    name: str
    bias_acc_mps2: tuple[float, float, float] | None = None
    bias_gyro_radps: tuple[float, float, float] | None = None
    bias_acc_range_mps2: tuple[float, float] | None = None
    bias_gyro_range_radps: tuple[float, float] | None = None
    vrw_mps_rts: float | None = None
    arw_rad_rts: float | None = None
    noise_std_acc_mps2: float | None = None
    noise_std_gyro_radps: float | None = None
    gm_sigma_gyro_radps: float = 0.0
    gm_tau_s: float | None = None
    axis_sigma_acc: tuple[float, float] = (0.0, 0.0)
    axis_sigma_gyro: tuple[float, float] = (0.0, 0.0)

    def axis_matrix_sigmas(self, sensor: str) -> np.ndarray:
        """(6,) one-sigma sizes of the SYM_ORDER entries (xx, yy, zz, xy, xz, yz) of the
        axis matrix of `sensor` ("acc" or "gyro"), dimensionless."""
        sf, mis = self.axis_sigma_acc if sensor == "acc" else self.axis_sigma_gyro
        return np.array([sf, sf, sf, mis, mis, mis], dtype=float)

    def densities(self, rate_hz: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """White-noise densities (N_a m/s/sqrt(s) (3,), N_g rad/sqrt(s) (3,)); a per-sample
        std needs rate_hz (N = std / sqrt(rate_hz))."""
        out = []
        for dens, std in ((self.vrw_mps_rts, self.noise_std_acc_mps2), (self.arw_rad_rts, self.noise_std_gyro_radps)):
            if dens is not None:
                out.append(np.full(3, float(dens)))
            else:
                if rate_hz is None:
                    raise ValueError(f"grade {self.name!r} gives a per-sample noise std; its density needs the sample rate")
                assert std is not None, f"grade {self.name!r} gives neither a density nor a per-sample std"
                out.append(np.full(3, float(std)) / math.sqrt(rate_hz))
        return out[0], out[1]

    def bias_magnitude(self) -> tuple[float, float]:
        """The largest bias magnitude (acc m/s^2, gyro rad/s) the grade lists or draws: a
        prior sigma that covers every axis."""
        def mag(fixed, rng):
            return float(rng[1]) if fixed is None else float(np.max(np.abs(fixed)))
        return mag(self.bias_acc_mps2, self.bias_acc_range_mps2), mag(self.bias_gyro_radps, self.bias_gyro_range_radps)

    def smallest_bias(self) -> tuple[float, float]:
        """The grade's smallest listed axis bias (acc, gyro), or the top of its drawn range:
        the bias a bound table measures against."""
        def mag(fixed, rng):
            return float(rng[1]) if fixed is None else float(np.min(np.abs(fixed)))
        return mag(self.bias_acc_mps2, self.bias_acc_range_mps2), mag(self.bias_gyro_radps, self.bias_gyro_range_radps)

    def draw_bias(self, sensor: str, rng: np.random.Generator) -> np.ndarray:
        """The constant bias of `sensor` ("acc" or "gyro"), (3,): the fixed values, or a
        draw (magnitudes uniform in the range, then random signs, from rng)."""
        fixed, rng_mag = ((self.bias_acc_mps2, self.bias_acc_range_mps2) if sensor == "acc"
                          else (self.bias_gyro_radps, self.bias_gyro_range_radps))
        if fixed is not None:
            return np.asarray(fixed, dtype=float).copy()
        assert rng_mag is not None, f"grade {self.name!r} gives neither fixed {sensor} biases nor their range"
        return draw_signed(rng_mag[0], rng_mag[1], rng)

    def simulator_defaults(self) -> dict:
        """The grade as aligner.sim.simulator.simulate overrides (bias specs and noise): the keys
        the grade sets, a drawn bias as the marker ("draw", lo, hi)."""
        out: dict = {}
        for key, fixed, rng in (("bias_acc_mps2", self.bias_acc_mps2, self.bias_acc_range_mps2),
                                ("bias_gyro_radps", self.bias_gyro_radps, self.bias_gyro_range_radps)):
            out[key] = list(fixed) if fixed is not None else ("draw", rng[0], rng[1])  # type: ignore[index]  # a grade without fixed biases has their range
        for key in ("vrw_mps_rts", "arw_rad_rts", "noise_std_acc_mps2", "noise_std_gyro_radps"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.gm_sigma_gyro_radps:
            out["gm_sigma_gyro_radps"] = self.gm_sigma_gyro_radps
        if self.gm_tau_s is not None:
            out["gm_tau_s"] = self.gm_tau_s
        return out


PPM = 1e-6
URAD = 1e-6
MRAD = 1e-3
#: the flexure model's defaults (docs/sensor-model.md section 6): natural frequency Hz,
#: damping ratio, stationary one-sigma angle rad per body axis. One source for the
#: simulator's defaults (aligner.sim.sensors) and the estimators' settings. Where they stand
#: against the literature (the doc says it in full): the angle and the rate it gives
#: (omega sigma, 12.6 mrad/s) are of the order of PSINS' transfer-alignment demo (1.7-2.9
#: mrad, critically damped, 0.68-0.85 Hz on x and y); the lightly damped 2-Hz mode is the
#: project's picture of a wing's first bending mode, not a value read in a source.
FLEXURE_FREQ_HZ = 2.0
FLEXURE_DAMPING = 0.1
FLEXURE_SIGMA_RAD = 1e-3


#: The grades of docs/formulation.md section 6, by name.
GRADES: dict[str, SensorGrade] = {g.name: g for g in (
    # "per-sample std one tenth of the smallest bias": a per-sample spec, N = std/sqrt(rate)
    SensorGrade("paper", bias_acc_mps2=(0.001, 0.002, 0.003), bias_gyro_radps=(1e-6, 5e-6, 8e-6),
                noise_std_acc_mps2=1e-4, noise_std_gyro_radps=1e-7),
    SensorGrade("navigation",    # HG9900 class
                bias_acc_range_mps2=(25 * UG_MPS2, 25 * UG_MPS2),
                bias_gyro_range_radps=(0.0035 * DEG_PER_H_RADPS, 0.0035 * DEG_PER_H_RADPS),
                vrw_mps_rts=20 * UG_MPS2, arw_rad_rts=0.002 * DEG_PER_RTH_RAD_RTS,
                axis_sigma_acc=(50 * PPM, 20 * URAD), axis_sigma_gyro=(5 * PPM, 10 * URAD)),
    SensorGrade("tactical",      # HG1700 class
                bias_acc_range_mps2=(1 * MG_MPS2, 1 * MG_MPS2),
                bias_gyro_range_radps=(1 * DEG_PER_H_RADPS, 1 * DEG_PER_H_RADPS),
                vrw_mps_rts=0.065 * FT_M / 60.0, arw_rad_rts=0.125 * DEG_PER_RTH_RAD_RTS,
                axis_sigma_acc=(300 * PPM, 100 * URAD), axis_sigma_gyro=(150 * PPM, 100 * URAD)),
    # STIM300 class: 250 deg/h turn-on, 0.5 deg/h in-run (Gauss-Markov, 100 s)
    SensorGrade("industrial",
                bias_acc_range_mps2=(0.75 * MG_MPS2, 0.75 * MG_MPS2),
                bias_gyro_range_radps=(250 * DEG_PER_H_RADPS, 250 * DEG_PER_H_RADPS),
                vrw_mps_rts=0.06 / 60.0, arw_rad_rts=0.15 * DEG_PER_RTH_RAD_RTS,
                gm_sigma_gyro_radps=0.5 * DEG_PER_H_RADPS, gm_tau_s=100.0,
                axis_sigma_acc=(500 * PPM, 500 * URAD), axis_sigma_gyro=(500 * PPM, 500 * URAD)),
    SensorGrade("consumer",      # MPU-6000 class: 50-80 mg, up to 20 deg/s
                bias_acc_range_mps2=(50 * MG_MPS2, 80 * MG_MPS2), bias_gyro_range_radps=(0.0, 20 * DEG),
                vrw_mps_rts=400 * UG_MPS2, arw_rad_rts=0.3 * DEG_PER_RTH_RAD_RTS,
                axis_sigma_acc=(0.015, 10 * MRAD), axis_sigma_gyro=(0.015, 10 * MRAD)),
)}


def draw_signed(lo: float, hi: float, rng: np.random.Generator) -> np.ndarray:
    """(3,) values with magnitudes uniform in [lo, hi] and random signs (in that order
    from rng: the simulator's bias draw)."""
    mag = rng.uniform(lo, hi, 3)
    sign = rng.choice([-1.0, 1.0], 3)
    return mag * sign


def grade(name: str) -> SensorGrade:
    """The grade called `name`; ValueError listing the grades if none."""
    try:
        return GRADES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown grade {name!r}; grades are {tuple(GRADES)}") from None


def noise_densities(grade_name: str | None = None, rate_hz: float | None = None, *, vrw_mps_rts=None,
                    arw_rad_rts=None, noise_std_acc_mps2=None, noise_std_gyro_radps=None):
    """White-noise densities (N_a m/s/sqrt(s) (3,), N_g rad/sqrt(s) (3,)) of the slave.

    From explicit densities, or per-sample standard deviations at rate_hz (N = std /
    sqrt(rate)), or a sensor grade; explicit values win, per channel. Returns None for a
    channel nothing specifies; ValueError for a density that is not > 0.
    """
    g = grade(grade_name) if grade_name is not None else None
    out = []
    for dens, std, gd, gs in ((vrw_mps_rts, noise_std_acc_mps2, "vrw_mps_rts", "noise_std_acc_mps2"),
                              (arw_rad_rts, noise_std_gyro_radps, "arw_rad_rts", "noise_std_gyro_radps")):
        if dens is None and std is None and g is not None:
            dens, std = getattr(g, gd), getattr(g, gs)
        if dens is not None:
            val = np.broadcast_to(np.asarray(dens, dtype=float), (3,)).copy()
        elif std is not None:
            if rate_hz is None:
                raise ValueError("a per-sample noise std needs the sample rate")
            val = np.broadcast_to(np.asarray(std, dtype=float), (3,)) / math.sqrt(rate_hz)
        else:
            val = None
        if val is not None and not np.all(val > 0):
            raise ValueError(f"noise densities must be > 0, got {val.tolist()}")
        out.append(val)
    return out[0], out[1]
