"""The simulator's entry points: simulate (the whole record in memory) and simulate_stream (a chunk at a time).

A simulation puts a master INS (its navigation solution and ideal IMU) and a slave IMU
on one vehicle. The motion and the master: aligner.sim.trajectory; the slave's error
model and the sample meanings: aligner.sim.sensors; the record options and the plan
that generates a record: aligner.sim.record.

The public entry points are :func:`simulate` (the whole record in memory) and
:func:`simulate_stream` (the same record a chunk at a time, for long ones: the noise
streams drawn in order and the position ODE integrated in pieces; `aligner simulate`
writes through it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..core.columns import INSTANT
from ..core.data import ImuData, MasterData, Truth
from .record import Plan
from .trajectory import Trajectory


@dataclass
class Simulation:
    """What :func:`simulate` returns.

    master: the master's navigation solution at the epochs and its ideal (error-free)
        IMU in the requested sample meaning. slave: the slave IMU (slave axes).
    truth: the slave's turn-on biases and every parameter drawn or set (truth.json);
        with bias instability, the bias's end value and mean over the record too.
    trajectory: the continuous motion (evaluate nav, IMU at any time).
    bias_acc_series_mps2, bias_gyro_series_radps: (N, 3) the slave's total bias
        (constant + instability) at each sample, m/s^2 and rad/s.
    flexure_rad: (N, 3) the flexure angle theta at each slave sample (its value at the
        stamp for instant samples, its mean over the sample's interval for interval
        means), rad; flexure_rate_radps: theta' likewise, rad/s; None without flexure.
    """

    master: MasterData
    slave: ImuData
    truth: Truth
    trajectory: "Trajectory"
    bias_acc_series_mps2: np.ndarray | None = field(repr=False, default=None)
    bias_gyro_series_radps: np.ndarray | None = field(repr=False, default=None)
    flexure_rad: np.ndarray | None = field(repr=False, default=None)
    flexure_rate_radps: np.ndarray | None = field(repr=False, default=None)


#: slave epochs generated at once by SimulationStream.chunks (300 s at 100 Hz)
CHUNK_EPOCHS = 30_000
#: the position ODE's piece length when streaming, s
STREAM_PIECE_S = 300.0


_SIMULATE_DOC = """
    scenario: "S1" (constant forward acceleration, accel_mps2=2), "S2" (straight level
        cruise), "S3" (wing rock: roll roll_amplitude_deg=20 at roll_freq_hz=0.25), "S4"
        (coordinated S-turn: heading +-heading_amplitude_deg=30 at heading_freq_hz=0.05),
        or a list of segment dicts (see aligner.sim.trajectory.build_trajectory).
    heading_deg: initial heading (yaw), deg. grade: one of GRADES.
    duration_s: record length, s (default 60 for S1..S4, the segments' total for a list).
    rate_hz: slave IMU (and, by default, navigation) rate, Hz (>= 1). Nominal epochs
        t_k = k / rate_hz, k = 0..N-1, N = round(duration_s rate_hz) + 1.
    seed: int seed of numpy.random.SeedSequence for every random draw (None: fresh
        entropy; the one used is in truth.params["seed"]).
    imu_samples: "instant" | "mean-prev" | "mean-next", for both IMUs.
    gravity: the Earth's gravity model in the truth (aligner.core.earth.GRAVITY_MODELS).
    overrides (aligner.sim.record.OVERRIDES): trajectory — lat_deg (35.7), lon_deg (51.4),
        h_m (1000), speed_mps (50), accel_mps2, roll_amplitude_deg, roll_freq_hz,
        heading_amplitude_deg, heading_freq_hz; slave — bias_acc_mps2, bias_gyro_radps
        (3 or scalar), vrw_mps_rts (m/s/sqrt(s)) or noise_std_acc_mps2 (per sample),
        arw_rad_rts (rad/sqrt(s)) or noise_std_gyro_radps, gm_sigma_acc_mps2,
        gm_sigma_gyro_radps, gm_tau_s (Gauss-Markov bias instability), rw_acc_mps2_rts,
        rw_gyro_radps_rts (bias random walk densities; bias_rw_acc_mps2_rts,
        bias_rw_gyro_radps_rts are the same under the estimators' names), bias_ramp_acc_mps2,
        bias_ramp_gyro_radps, bias_ramp_tau_s (300) (a temperature-like warm-up: the bias
        moves by the amplitude times 1 - exp(-t / tau)); with any of these truth.json
        also gives the bias at the last sample and its mean over the record
        (bias_acc_end_mps2, bias_acc_mean_mps2, bias_gyro_end_radps,
        bias_gyro_mean_radps), scale_factor_acc,
        scale_factor_gyro (fractions: the diagonal of M), axis_matrix_acc,
        axis_matrix_gyro (M: 3x3 symmetric, 9 numbers by rows, or the 6 entries xx, yy,
        zz, xy, xz, yz; not with a scale factor of the same triad), draw_axis_matrices
        (false; true: both M drawn from the grade's sizes, aligner.core.grades, zero for the
        paper grade; an explicit M or scale factor replaces its triad's draw),
        flexure_sigma_rad (0 = none; stationary std of the flexure angle per body axis,
        rad), flexure_freq_hz (2), flexure_damping (0.1) (see aligner.sim.sensors),
        misalignment_rad (mu), misalignment_form
        ("exp": C_sb = expm(-[mu x]), or "linear": I - [mu x]), lever_arm_m (body axes,
        master to slave), time_offset_s (slave lags by it).
    record options (aligner.sim.record.RECORD_OPTIONS; the defaults give a clean record):
        time_origin_s (0): the absolute time of t = 0, whole seconds (e.g. 1.7e9, Unix
            seconds); the data keep t_s relative and carry it as time_origin_s, the CSV
            writers (aligner.io.row_writer) write time_origin_s + t_s with every digit.
        master_rate_hz (None = rate_hz): the master's navigation and IMU rate, Hz (>= 1;
            any ratio to rate_hz, e.g. 37.3); master epochs j / master_rate_hz up to the
            slave's last nominal epoch.
        slave_jitter_s, master_jitter_s (0): each sample is taken, and stamped, at its
            nominal epoch plus a uniform draw in (-jitter, +jitter), s (< half a step;
            the first sample's draw is made non-negative, so no stamp is before t = 0);
            instant samples are the motion there, interval means are over the real,
            jittered interval (white noise std N / sqrt(that interval)).
        drop_slave, drop_master (0): that many single samples removed at random (from
            the seed; none first or last, none next to another removed sample).
        slave_gaps, master_gaps (()): (start_s, length_s) pairs: the samples whose
            nominal time is strictly inside (start_s, start_s + length_s) are removed.
    Every bad value raises ValueError."""


def simulate(scenario="S1", heading_deg=0.0, grade="paper", duration_s=None, rate_hz=100.0,
             seed=None, imu_samples=INSTANT, progress: Callable | None = None, gravity: str = "wgs84",
             **overrides) -> Simulation:
    plan = Plan(scenario, heading_deg, grade, duration_s, rate_hz, seed, imu_samples, None, dict(overrides), gravity)
    nav, ideal, t, f_s, w_s, bias_acc, bias_gyro = plan.chunk(0, plan.n_ep, progress)
    origin = plan.rec["time_origin_s"]
    master = MasterData(nav=nav, imu=ImuData(nav.t_s.copy(), ideal[:, :3].copy(), ideal[:, 3:].copy(),
                                             imu_samples, time_origin_s=origin),
                        source=plan.source(), time_origin_s=origin)
    slave = ImuData(t, f_s, w_s, imu_samples, time_origin_s=origin)
    return Simulation(master=master, slave=slave, truth=plan.truth(), trajectory=plan.traj,
                      bias_acc_series_mps2=bias_acc, bias_gyro_series_radps=bias_gyro,
                      flexure_rad=None if plan.last_flexure is None else plan.last_flexure[0],
                      flexure_rate_radps=None if plan.last_flexure is None else plan.last_flexure[1])


simulate.__doc__ = """Simulate the master INS with its ideal IMU and the slave IMU on one vehicle.
""" + _SIMULATE_DOC + """
    progress: optional callable(fraction) called while the IMUs are generated.
    """


@dataclass
class SimulationChunk:
    """One piece of a SimulationStream: the master epochs and slave samples of one
    stretch of time (relative t_s; the stream's time_origin_s applies)."""

    master: MasterData
    slave: ImuData


class SimulationStream:
    """A simulation generated a chunk at a time (for records too long to hold): what
    :func:`simulate_stream` returns.

    truth: as Simulation.truth (known before any sample is generated). n_slave,
    n_master: the samples and epochs the chunks will hold in all. time_origin_s: the
    absolute time of t_s = 0. chunks(): yields SimulationChunk in time order (once).
    """

    def __init__(self, plan: Plan, chunk_epochs: int):
        self._plan, self.chunk_epochs = plan, int(chunk_epochs)
        self.truth = plan.truth()
        self.n_slave = self.truth.params.get("slave_samples", plan.n_ep)
        self.n_master = self.truth.params.get("master_epochs", plan.n_master)
        self.time_origin_s = plan.rec["time_origin_s"]
        self.samples = plan.samples
        self._used = False

    def chunks(self):
        if self._used:
            raise RuntimeError("a SimulationStream's chunks can be read once")
        self._used = True
        p = self._plan
        for k0 in range(0, p.n_ep, self.chunk_epochs):
            k1 = min(p.n_ep, k0 + self.chunk_epochs)
            nav, ideal, t, f_s, w_s, _, _ = p.chunk(k0, k1)
            o = self.time_origin_s
            yield SimulationChunk(
                master=MasterData(nav=nav, imu=ImuData(nav.t_s.copy(), ideal[:, :3], ideal[:, 3:], p.samples,
                                                       time_origin_s=o), source=p.source(), time_origin_s=o),
                slave=ImuData(t, f_s, w_s, p.samples, time_origin_s=o))
        # every chunk generated: the truth now holds a wandering bias's end value and mean
        self.truth = p.truth()

    def fraction_done(self, chunk_index: int) -> float:
        return min(1.0, (chunk_index + 1) * self.chunk_epochs / self._plan.n_ep)


def simulate_stream(scenario="S1", heading_deg=0.0, grade="paper", duration_s=None, rate_hz=100.0,
                    seed=None, imu_samples=INSTANT, chunk_epochs: int = CHUNK_EPOCHS,
                    piece_s: float = STREAM_PIECE_S, gravity: str = "wgs84", **overrides) -> SimulationStream:
    if int(chunk_epochs) < 2:
        raise ValueError(f"chunk_epochs must be >= 2, got {chunk_epochs}")
    plan = Plan(scenario, heading_deg, grade, duration_s, rate_hz, seed, imu_samples, piece_s, dict(overrides),
                 gravity)
    return SimulationStream(plan, chunk_epochs)


simulate_stream.__doc__ = """The simulation of :func:`simulate`, generated chunk_epochs slave
epochs at a time (memory bounded by the chunk, not the record).
""" + _SIMULATE_DOC + """
    chunk_epochs: slave epochs per chunk. piece_s: the position ODE is integrated in
    pieces of this length, s (None: at once, over the whole record).

    The same seed gives the same numbers as simulate, bit for bit, in the noise, the
    biases, the jitter and the removed samples (every stream is drawn in order, the
    jitter per seeded block). The position comes from an ODE integrated piece by piece
    (knots every piece_s), so the navigation and the IMU differ from simulate's one-piece
    integration by the ODE tolerance only (rtol 1e-13; ~1e-15 m/s^2 in the IMU); with
    piece_s=None and a record of one chunk they are identical.
    """
