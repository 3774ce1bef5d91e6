"""Master/slave simulator: trajectories, the master's ideal IMU, the slave's error model.

Trajectory (docs/formulation.md section 6). The motion is given by four smooth channels of
time, each a start value plus analytic terms with exact first and second derivatives:

    V(t)    horizontal ground speed, m/s        chi(t)  track = heading (yaw), rad
    vd(t)   down velocity, m/s                  rho(t)  roll added to the bank, rad

    v_ned = (V cos chi, V sin chi, vd); yaw = chi; pitch = atan2(-vd, V) (body x along
    the velocity: no angle of attack or sideslip); roll = atan(V chi' / g0) + rho, the
    bank of a coordinated turn over the ground (g0: normal gravity at the start), so the
    lateral specific force is zero up to the Coriolis/transport terms (~2 W V ~ 7e-3 m/s^2).

Position (lat, lon, h) solves the WGS-84 position ODE (aligner.core.earth.position_rate) by
DOP853 at rtol 1e-13, piecewise between the channels' breakpoints, from the start
position at t = 0 (forwards and backwards, so samples before t = 0 exist too).

The master's ideal IMU is the exact inverse of the mechanization:

    f_b = C^T (v' + (2 w_ie + w_en) x v - g),   w_ib_b = w_nb_b + C^T (w_ie + w_en)

with w_nb_b from the Euler-angle rates, evaluated with the generated Earth model;
interval-mean samples are 8-point Gauss-Legendre means of these continuous rates
(intervals that contain a breakpoint are split there).

Slave (docs/formulation.md section 1, docs/sensor-model.md), per axis of the slave frame s:

    f_s(t) = (I + M_a) C_sb [f_b + w' x r + w x (w x r)](t - dt_s) + b_a + d_a(t) + n_a
    w_s(t) = (I + M_g) C_sb  w_ib_b(t - dt_s)                      + b_g + d_g(t) + n_g

M_a, M_g: the axis matrices, 3x3 symmetric (the gauge of docs/sensor-model.md section 2),
dimensionless: "axis_matrix_acc"/"axis_matrix_gyro" (3x3, or the six entries xx, yy, zz,
xy, xz, yz of aligner.records.segments.SYM_ORDER; a non-symmetric matrix is refused), or
"scale_factor_acc"/"scale_factor_gyro" (their diagonal alone; giving both for one triad
is refused), or drawn per run ("draw_axis_matrices": each of the six entries of each
matrix zero-mean normal with the grade's one-sigma sizes, aligner.core.grades
SensorGrade.axis_sigma_acc / axis_sigma_gyro; an explicit matrix or scale factor replaces
its triad's draw). C_sb = expm(-[mu x]) (the exact rotation; "misalignment_form"="linear"
gives I - [mu x]); r the lever arm from the master to the slave in body axes, m; w' by a 4th
order central difference (step 1 ms); dt_s = "time_offset_s": a slave sample stamped t
measured the motion at t - dt_s (positive: the slave lags). b: the constant biases (the
truth); d(t): bias instability, a first-order Gauss-Markov process (steady-state sigma,
correlation time) and/or a random walk, both starting at 0 so that b stays the turn-on
bias; n: white noise with density N (VRW m/s/sqrt(s), ARW rad/sqrt(s)), per-sample std
N sqrt(rate) for instant and interval-mean samples alike. Every random draw comes from
its own stream of numpy.random.SeedSequence(seed).

Flexure ("flexure_sigma_rad" > 0): the slave's mounting moves with a flexure angle
theta(t) per body axis, a second-order Gauss-Markov process

    theta'' = -2 zeta omega theta' - omega^2 theta + w,   omega = 2 pi flexure_freq_hz,
    zeta = flexure_damping, w white with density 4 zeta omega^3 sigma^2,

stationary from t = 0 (theta(0), theta'(0) drawn from N(0, sigma^2), N(0, (omega
sigma)^2)); the defaults are aligner.core.grades.FLEXURE_FREQ_HZ, FLEXURE_DAMPING (the Kalman
filter's flexure settings use the same). The mounting is then C_sb(t) = expm(-[phi x]),
phi(t) = mu + theta(t), and the slave frame turns against the body: with
C_bs = expm([phi x]), C_bs^T C_bs' = [(J_r(phi) phi') x] (J_r the right Jacobian of
SO(3), :func:`right_jacobian`), so the slave's rate relative to the body, in its axes, is
J_r(mu + theta) theta' and

    f_s = (I + M_a) C_sb(t) f + ...,   w_s = (I + M_g) (C_sb(t) w + J_r(mu + theta) theta') + ...

(to first order, and as in the Kalman filter's model, J_r ~ I: w_s = (I + M_g)(C_sb(t) w +
theta'); the difference is below |mu + theta| |theta'| / 2). The accelerometer sees the
rotated specific force only: the linear acceleration of the slave that the flexure itself
causes (theta'' times the distance from the flex axis, ~omega^2 sigma l) is neglected.
theta is indexed by the slave's clock (its stamps). It is generated exactly in discrete
time (:func:`flexure_transition`: the closed-form transition and step covariance) at
every node the sample is made of: the stamp for instant samples, the 8 Gauss-Legendre
nodes of the interval (split at breakpoints) for interval means, so that the means of
C_sb(t) f and of the gyro term are the same quadrature as the motion's; a record
generated in chunks (simulate_stream) carries the state across them and is the same.

Real records (RECORD_OPTIONS, all off by default): a whole-second time origin (Unix or
GPS seconds), jitter on each stream's instants (samples taken and stamped there;
interval means over the jittered intervals), the master at its own rate, dropped single
samples and gaps; what was removed is listed in truth.params.

The public entry points are :func:`simulate` (the whole record in memory) and
:func:`simulate_stream` (the same record a chunk at a time, for long ones: the noise
streams drawn in order and the position ODE integrated in pieces; `aligner simulate`
writes through it).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ..core import earth
from ..core.columns import IMU_SAMPLES, INSTANT, MEAN_NEXT, MEAN_PREV
from ..core.data import ImuData, MasterData, NavSolution, Truth
from ..core.grades import (  # noqa: F401  (GRADES and the unit constants: re-exported)
    DEG,
    DEG_PER_H_RADPS,
    DEG_PER_RTH_RAD_RTS,
    FLEXURE_DAMPING,
    FLEXURE_FREQ_HZ,
    FT_M,
    G0_MPS2,
    GRADES,
    MG_MPS2,
    UG_MPS2,
    draw_signed,
)
from ..core.grades import grade as sensor_grade
from ..core.rotations import mounting_dcm
from ..records.plausibility import PlausibilityWarning
from ..records.segments import SYM_ORDER

SCENARIOS = ("S1", "S2", "S3", "S4")
#: a motion faster than this (m/s, about Mach 3 at altitude) gives a PlausibilityWarning
#: before the run: S1 (2 m/s^2 from 50 m/s) passes it after 475 s.
MAX_PLAUSIBLE_SPEED_MPS = 1000.0
SEGMENT_KINDS = ("cruise", "accelerate", "turn", "climb", "roll_sweep")

#: every override simulate() accepts, with its default (None: from the grade / unused).
_TRAJECTORY_DEFAULTS = dict(
    lat_deg=35.7, lon_deg=51.4, h_m=1000.0, speed_mps=50.0,
    accel_mps2=2.0,                                   # S1
    roll_amplitude_deg=20.0, roll_freq_hz=0.25,       # S3
    heading_amplitude_deg=30.0, heading_freq_hz=0.05,  # S4
)
_SENSOR_DEFAULTS = dict(
    bias_acc_mps2=None, bias_gyro_radps=None,
    vrw_mps_rts=None, arw_rad_rts=None, noise_std_acc_mps2=None, noise_std_gyro_radps=None,
    gm_sigma_acc_mps2=0.0, gm_sigma_gyro_radps=0.0, gm_tau_s=100.0,
    rw_acc_mps2_rts=0.0, rw_gyro_radps_rts=0.0,
    scale_factor_acc=0.0, scale_factor_gyro=0.0,
    axis_matrix_acc=None, axis_matrix_gyro=None, draw_axis_matrices=False,
    flexure_sigma_rad=0.0, flexure_freq_hz=FLEXURE_FREQ_HZ, flexure_damping=FLEXURE_DAMPING,
    misalignment_rad=0.0, misalignment_form="exp", lever_arm_m=0.0, time_offset_s=0.0,
)
OVERRIDES = tuple(_TRAJECTORY_DEFAULTS) + tuple(_SENSOR_DEFAULTS)
_VECTOR_KEYS = ("bias_acc_mps2", "bias_gyro_radps", "vrw_mps_rts", "arw_rad_rts",
                "noise_std_acc_mps2", "noise_std_gyro_radps", "gm_sigma_acc_mps2",
                "gm_sigma_gyro_radps", "rw_acc_mps2_rts", "rw_gyro_radps_rts",
                "scale_factor_acc", "scale_factor_gyro", "misalignment_rad", "lever_arm_m")


@dataclass
class Simulation:
    """What :func:`simulate` returns.

    master: the master's navigation solution at the epochs and its ideal (error-free)
        IMU in the requested sample meaning. slave: the slave IMU (slave axes).
    truth: the slave's constant biases and every parameter drawn or set (truth.json).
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


# ------------------------------------------------------------------------ channels

@dataclass(frozen=True)
class _Term:
    """One analytic contribution to a channel.

    kind: "rate" (amount is a rate, unbounded: amount (t - t0) for all t);
    "ramp" (change by amount over [t0, t1] along the C4 smoothstep S(u));
    "linear" (change by amount at a constant rate over [t0, t1]);
    "bump" (value amount/T S'(u) on [t0, t1]: its integral over it is amount);
    "sine" (amount sin(2 pi f (t - t0)), for all t when unbounded, else tapered to zero
    over taper_s at both ends of [t0, t1]).
    """

    kind: str
    t0: float
    t1: float = math.inf
    amount: float = 0.0
    freq_hz: float = 0.0
    taper_s: float = 0.0

    def eval(self, t):
        t = np.asarray(t, dtype=float)
        z = np.zeros_like(t)
        if self.kind == "rate":
            return self.amount * (t - self.t0), z + self.amount, z
        if self.kind == "sine" and math.isinf(self.t1):
            w = 2 * math.pi * self.freq_hz
            x = w * (t - self.t0)
            a = self.amount
            return a * np.sin(x), a * w * np.cos(x), -a * w * w * np.sin(x)
        big_t = self.t1 - self.t0
        u = np.clip((t - self.t0) / big_t, 0.0, 1.0)
        inside = (t > self.t0) & (t < self.t1)
        a, tp = self.amount, 2 * math.pi
        if self.kind == "linear":
            return a * u, np.where(inside, a / big_t, 0.0), z
        if self.kind == "ramp":
            s0, s1, s2, _ = _smoothstep(u)
            return (a * s0, np.where(inside, a / big_t * s1, 0.0), np.where(inside, a / big_t**2 * s2, 0.0))
        if self.kind == "bump":
            _, s1, s2, s3 = _smoothstep(u)
            return (np.where(inside, a / big_t * s1, 0.0), np.where(inside, a / big_t**2 * s2, 0.0),
                    np.where(inside, a / big_t**3 * s3, 0.0))
        if self.kind == "sine":
            tau = np.clip(t - self.t0, 0.0, big_t)
            w = tp * self.freq_hz
            s, c = np.sin(w * tau), np.cos(w * tau)
            e, e1, e2 = _taper(tau, big_t, self.taper_s)
            val = a * e * s
            d1 = a * (e1 * s + e * w * c)
            d2 = a * (e2 * s + 2 * e1 * w * c - e * w * w * s)
            return val, np.where(inside, d1, 0.0), np.where(inside, d2, 0.0)
        raise AssertionError(self.kind)

    def breakpoints(self):
        out = [] if math.isinf(self.t1) else [self.t0, self.t1]
        if self.kind == "sine" and self.taper_s > 0 and not math.isinf(self.t1):
            out += [self.t0 + self.taper_s, self.t1 - self.taper_s]
        return out


def _smoothstep(u):
    """The C4 smoothstep S(u) = u^5 (126 - 420u + 540u^2 - 315u^3 + 70u^4) on [0, 1]
    and its first three derivatives; S' = 630 u^4 (1-u)^4, and the derivatives one to
    four all vanish at both ends.

    C4 is what the integrator needs to stay fourth order across segment boundaries: a
    heading ramp feeds the bank through chi', so the body rate sees chi'' and its third
    derivative (the fifth of S) is the first to jump. A jump in the k-th derivative of a
    sampled rate costs the cubic sample model O(dt^(k+1)) at that interval, so k = 3
    keeps the global O(dt^4) (k = 2, a C3 step, measurably gives O(dt^3)).
    """
    u = np.asarray(u, dtype=float)
    v = 1.0 - u
    # S(u) = 1 - S(1 - u): evaluate the small end, where the polynomial does not cancel
    # (its coefficients sum to 1 from terms of ~500, which would cost ~1e-13 near u = 1).
    x = np.minimum(u, v)
    s_small = x**5 * (126.0 + x * (-420.0 + x * (540.0 + x * (-315.0 + 70.0 * x))))
    s0 = np.where(u <= 0.5, s_small, 1.0 - s_small)
    s1 = 630.0 * (u * v) ** 4
    s2 = 2520.0 * (u * v) ** 3 * (1.0 - 2.0 * u)
    s3 = 2520.0 * (u * v) ** 2 * (3.0 - 14.0 * u + 14.0 * u * u)
    return s0, s1, s2, s3


def _taper(tau, big_t, taper_s):
    """Envelope rising 0 -> 1 over taper_s and falling back over the last taper_s of
    [0, big_t], along the C4 smoothstep; value and two derivatives (taper_s <= big_t/2)."""
    one = np.ones_like(tau)
    if taper_s <= 0:
        return one, 0 * one, 0 * one
    e, e1, e2 = one.copy(), 0 * one, 0 * one
    for x, sign in ((tau / taper_s, 1.0), ((big_t - tau) / taper_s, -1.0)):
        m = x < 1.0
        s0, s1, s2, _ = _smoothstep(np.clip(x[m], 0.0, 1.0))
        # the rising and falling regions do not overlap, so the derivatives just add
        e[m] *= s0
        e1[m] += sign * s1 / taper_s
        e2[m] += s2 / taper_s**2
    return e, e1, e2


@dataclass
class _Channel:
    start: float
    terms: list = field(default_factory=list)

    def eval(self, t):
        t = np.asarray(t, dtype=float)
        v, d1, d2 = np.full_like(t, self.start), np.zeros_like(t), np.zeros_like(t)
        for term in self.terms:
            a, b, c = term.eval(t)
            v, d1, d2 = v + a, d1 + b, d2 + c
        return v, d1, d2


# ---------------------------------------------------------------------- trajectory

class Trajectory:
    """Continuous motion over [t_lo_s, t_hi_s] (see the module docstring for the model).

    All methods take an array of times t (s) and are vectorised over it.
    """

    gravity_model = "wgs84"      # the gravity of the ideal IMU (aligner.core.earth.GRAVITY_MODELS)

    def __init__(self, lat_rad, lon_rad, h_m, speed_mps, heading_rad, t_lo_s, t_hi_s,
                 speed_terms=(), heading_terms=(), vd_terms=(), roll_terms=(), piece_s=None):
        self.lat0_rad, self.lon0_rad, self.h0_m = float(lat_rad), float(lon_rad), float(h_m)
        self.t_lo_s, self.t_hi_s = float(t_lo_s), float(t_hi_s)
        self.speed = _Channel(float(speed_mps), list(speed_terms))
        self.heading = _Channel(float(heading_rad), list(heading_terms))
        self.vd = _Channel(0.0, list(vd_terms))
        self.roll = _Channel(0.0, list(roll_terms))
        self.g0_mps2 = float(earth.normal_gravity_mps2(self.lat0_rad, self.h0_m))
        bps = set()
        for ch in (self.speed, self.heading, self.vd, self.roll):
            for term in ch.terms:
                bps.update(term.breakpoints())
        self.breakpoints_s = np.array(sorted(b for b in bps if self.t_lo_s < b < self.t_hi_s))
        self.piece_s = None if piece_s is None else float(piece_s)
        if self.piece_s is None:
            self._pos = self._integrate_position()
        else:
            self._start_pieces()

    # -- kinematics from the channels
    def kinematics(self, t):
        """v_ned (M,3) m/s, v_dot (M,3) m/s^2, rpy (M,3) rad, rpy_dot (M,3) rad/s."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        sp, sp1, _ = self.speed.eval(t)
        chi, chi1, chi2 = self.heading.eval(t)
        vd, vd1, _ = self.vd.eval(t)
        rho, rho1, _ = self.roll.eval(t)
        c, s = np.cos(chi), np.sin(chi)
        v = np.stack([sp * c, sp * s, vd], axis=-1)
        v_dot = np.stack([sp1 * c - sp * chi1 * s, sp1 * s + sp * chi1 * c, vd1], axis=-1)
        pitch = np.arctan2(-vd, sp) + 0.0          # + 0.0: no "-0" in level flight
        den = sp * sp + vd * vd
        with np.errstate(invalid="ignore", divide="ignore"):
            pitch1 = np.where(den > 0, (-vd1 * sp + vd * sp1) / np.where(den > 0, den, 1.0), 0.0)
        tb = sp * chi1 / self.g0_mps2
        bank = np.arctan(tb)
        bank1 = (sp1 * chi1 + sp * chi2) / self.g0_mps2 / (1 + tb * tb)
        rpy = np.stack([bank + rho, pitch, chi], axis=-1)
        rpy_dot = np.stack([bank1 + rho1, pitch1, chi1], axis=-1)
        return v, v_dot, rpy, rpy_dot

    def velocity(self, t):
        return self.kinematics(t)[0]

    # -- position by the ODE
    def _rhs(self, tt, y):
        v = self.velocity(tt)[0]
        return earth.position_rate(self.lat0_rad + y[0], self.h0_m + y[2], v)

    def _solve(self, a, b, y):
        sol = solve_ivp(self._rhs, (a, b), y, method="DOP853", rtol=1e-13,
                        atol=[1e-17, 1e-17, 1e-10], dense_output=True)
        if not sol.success:
            raise RuntimeError(f"position integration failed: {sol.message}")
        return (min(a, b), max(a, b), sol.sol), sol.y[:, -1]

    def _integrate_position(self):
        pieces = []
        for lo, hi in ((0.0, self.t_hi_s), (0.0, self.t_lo_s)):
            if hi == lo:
                continue
            inner = self.breakpoints_s[(self.breakpoints_s > min(lo, hi)) & (self.breakpoints_s < max(lo, hi))]
            knots = [lo] + sorted(inner, reverse=hi < lo) + [hi]
            y = np.zeros(3)
            for a, b in zip(knots[:-1], knots[1:]):
                piece, y = self._solve(a, b, y)
                pieces.append(piece)
        pieces.sort(key=lambda p: p[0])
        return pieces

    # -- position in pieces (piece_s given): integrated forwards on demand, and the
    # pieces behind the caller forgotten (forget_before), so a long record's dense
    # output is never held whole. The knots are the breakpoints and the multiples of
    # piece_s, so the numbers differ from the one-piece integration by the ODE's
    # tolerance only (rtol 1e-13: ~1e-13 rad, ~1e-7 m over hours), not bit for bit.
    def _start_pieces(self):
        self._pos = []
        if self.t_lo_s < 0.0:
            inner = self.breakpoints_s[(self.breakpoints_s > self.t_lo_s) & (self.breakpoints_s < 0.0)]
            knots = [0.0] + sorted(inner, reverse=True) + [self.t_lo_s]
            y = np.zeros(3)
            for a, b in zip(knots[:-1], knots[1:]):
                piece, y = self._solve(a, b, y)
                self._pos.append(piece)
            self._pos.sort(key=lambda p: p[0])
        n = int(math.ceil(self.t_hi_s / self.piece_s)) if self.t_hi_s > 0 else 0
        grid = {min(self.piece_s * k, self.t_hi_s) for k in range(1, n + 1)}
        grid.update(b for b in self.breakpoints_s if b > 0.0)
        self._knots = sorted(b for b in grid if 0.0 < b <= self.t_hi_s)
        self._fwd_t, self._fwd_y = 0.0, np.zeros(3)

    def _extend_to(self, t_s):
        while self._knots and self._fwd_t < t_s:
            b = self._knots.pop(0)
            piece, self._fwd_y = self._solve(self._fwd_t, b, self._fwd_y)
            self._pos.append(piece)
            self._fwd_t = b

    def forget_before(self, t_s):
        """Drop the position pieces that end before t_s (pieces mode only); later calls
        of position() before t_s then raise ValueError."""
        if self.piece_s is not None:
            self._pos = [p for p in self._pos if p[1] >= t_s]

    def position(self, t):
        """(M, 3): lat rad, lon rad, h m."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if len(t) and (t.min() < self.t_lo_s - 1e-9 or t.max() > self.t_hi_s + 1e-9):
            raise ValueError(f"time outside the trajectory's span [{self.t_lo_s}, {self.t_hi_s}] s")
        if self.piece_s is not None and len(t):
            self._extend_to(t.max())
            if not self._pos or t.min() < self._pos[0][0] - 1e-9:
                raise ValueError(f"time {t.min()} s is before the position pieces kept")
        off = np.zeros((len(t), 3))
        if not self._pos:
            pass
        else:
            starts = np.array([p[0] for p in self._pos])
            which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self._pos) - 1)
            for j in np.unique(which):
                m = which == j
                off[m] = self._pos[j][2](t[m]).T
        return off + np.array([self.lat0_rad, self.lon0_rad, self.h0_m])

    # -- navigation solution and ideal IMU
    def nav(self, t) -> NavSolution:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v, _, rpy, _ = self.kinematics(t)
        p = self.position(t)
        # yaw within (-pi, pi] as a navigation system writes it (a heading weave about 348
        # deg would otherwise pass 2 pi, which the readers refuse as degrees in disguise);
        # inside that range it is left as it is, bit for bit
        yaw = rpy[:, 2]
        out = np.abs(yaw) > np.pi
        if out.any():
            rpy = rpy.copy()
            rpy[out, 2] = -np.remainder(-yaw[out] + np.pi, 2 * np.pi) + np.pi
        return NavSolution(t_s=t.copy(), rpy_rad=rpy, v_ned_mps=v,
                           lat_rad=p[:, 0], lon_rad=p[:, 1], h_m=p[:, 2])

    def imu(self, t):
        """Ideal body specific force f_b (M,3) m/s^2 and rate w_ib_b (M,3) rad/s at t,
        by the exact inverse of the NED mechanization."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v, v_dot, rpy, rpy_dot = self.kinematics(t)
        p = self.position(t)
        lat, hgt = p[:, 0], p[:, 2]
        c_bn = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
        w_ie = earth.earth_rate_ned_radps(lat)
        w_en = earth.transport_rate_ned_radps(lat, hgt, v)
        f_n = v_dot + np.cross(2 * w_ie + w_en, v) - earth.gravity_ned_mps2(lat, hgt, self.gravity_model)
        f_b = np.einsum("nji,nj->ni", c_bn, f_n)
        roll, pitch = rpy[:, 0], rpy[:, 1]
        r1, p1, y1 = rpy_dot.T
        sr, cr, sp_, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
        w_nb_b = np.stack([r1 - y1 * sp_, p1 * cr + y1 * sr * cp, -p1 * sr + y1 * cr * cp], axis=-1)
        w_b = w_nb_b + np.einsum("nji,nj->ni", c_bn, w_ie + w_en)
        return f_b, w_b

    def angular_acceleration(self, t, step_s=1e-3):
        """d/dt w_ib_b, rad/s^2, by a 4th-order central difference (truncation
        ~step^4 w^(5)/30, rounding ~1e-16 |w| / step)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ws = [self.imu(t + k * step_s)[1] for k in (-2, -1, 1, 2)]
        return (ws[0] - 8 * ws[1] + 8 * ws[2] - ws[3]) / (12 * step_s)


# ------------------------------------------------------------------ sample meaning

_GX, _GW = np.polynomial.legendre.leggauss(8)
_GS, _GW = (_GX + 1) / 2, _GW / 2


def sample_rates(fn: Callable, t_s, samples: str, step_s: float | np.ndarray, breakpoints_s=(), chunk=20000,
                 progress: Callable | None = None):
    """Sample a continuous vector function of time at epochs t_s in a sample meaning.

    fn(t) -> (M, d). instant: fn(t_k); mean-prev: the mean over [t_k - step_s, t_k];
    mean-next: over [t_k, t_k + step_s]; means by 8-point Gauss-Legendre (exact for
    polynomials of degree 15), intervals containing a breakpoint split there.
    step_s: one step, s, or (N,) steps, one per sample (a jittered record: the length
    of each sample's own interval). Returns (N, d).
    """
    t = np.asarray(t_s, dtype=float)
    per_sample = np.ndim(step_s) > 0
    if per_sample:
        step_s = np.asarray(step_s, dtype=float)
        if step_s.shape != t.shape:
            raise ValueError(f"step_s has shape {step_s.shape} for {t.shape} epochs")
    out = []
    for c0 in range(0, len(t), chunk):
        tc = t[c0:c0 + chunk]
        if samples == INSTANT:
            out.append(fn(tc))
        else:
            h = step_s[c0:c0 + chunk] if per_sample else step_s  # type: ignore[index]  # per_sample: an (N,) array
            a = tc - h if samples == MEAN_PREV else tc
            nodes = a[:, None] + (h[:, None] if per_sample else h) * _GS[None, :]  # type: ignore[index]  # per_sample: an (N,) array
            vals = fn(nodes.ravel()).reshape(len(tc), len(_GS), -1)
            mean = np.einsum("nqd,q->nd", vals, _GW)
            bps = np.asarray(breakpoints_s, dtype=float)
            if len(bps):
                pos = np.searchsorted(bps, a, side="right")
                inside = (pos < len(bps)) & (bps[np.minimum(pos, len(bps) - 1)] < a + h)
                for j in np.flatnonzero(inside):
                    hj = h[j] if per_sample else h  # type: ignore[index]  # per_sample: an (N,) array
                    cuts = np.concatenate([[a[j]], bps[(bps > a[j]) & (bps < a[j] + hj)], [a[j] + hj]])
                    acc = 0.0
                    for lo, hi in zip(cuts[:-1], cuts[1:]):
                        acc = acc + np.einsum("qd,q->d", fn(lo + (hi - lo) * _GS), _GW) * (hi - lo)
                    mean[j] = acc / hj
            out.append(mean)
        if progress is not None:
            progress(min(1.0, (c0 + len(tc)) / len(t)))
    return np.concatenate(out, axis=0)


# ---------------------------------------------------------------------- validation

def _finite(name, x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x}")
    return x


def _vec3(name, x):
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or 3 numbers, got {x!r}") from None
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ValueError(f"{name} must be a number or 3 numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _check_segment(j, seg):
    if not isinstance(seg, dict):
        raise ValueError(f"segment {j} must be a dict with a 'kind', got {seg!r}")
    kind = seg.get("kind")
    allowed = {
        "cruise": {"duration_s"},
        "accelerate": {"duration_s", "dv_mps", "shape"},
        "turn": {"duration_s", "dheading_deg", "shape"},
        "climb": {"duration_s", "dh_m"},
        "roll_sweep": {"duration_s", "amplitude_deg", "freq_hz", "taper_s"},
    }
    if kind not in allowed:
        raise ValueError(f"segment {j}: unknown kind {kind!r}; kinds are {SEGMENT_KINDS}")
    extra = set(seg) - allowed[kind] - {"kind"}
    if extra:
        raise ValueError(f"segment {j} ({kind}): unknown keys {sorted(extra)}; allowed {sorted(allowed[kind])}")
    if "duration_s" not in seg:
        raise ValueError(f"segment {j} ({kind}): duration_s is required")
    out = {"kind": kind}
    for key in allowed[kind] - {"shape"}:
        if key in seg:
            out[key] = _finite(f"segment {j} ({kind}) {key}", seg[key])
    if out["duration_s"] <= 0:
        raise ValueError(f"segment {j} ({kind}): duration_s must be > 0, got {out['duration_s']}")
    if "shape" in allowed[kind]:
        shape = seg.get("shape", "smooth")
        if shape not in ("smooth", "linear"):
            raise ValueError(f"segment {j} ({kind}): shape must be 'smooth' or 'linear', got {shape!r}")
        out["shape"] = shape
    if kind == "roll_sweep":
        out.setdefault("amplitude_deg", 10.0)
        out.setdefault("freq_hz", 0.25)
        if out["freq_hz"] <= 0:
            raise ValueError(f"segment {j} (roll_sweep): freq_hz must be > 0")
        out.setdefault("taper_s", min(0.5 / out["freq_hz"], out["duration_s"] / 2))
        if not 0 <= out["taper_s"] <= out["duration_s"] / 2:
            raise ValueError(f"segment {j} (roll_sweep): taper_s must be in [0, duration_s/2]")
    for key, default in (("dv_mps", 0.0), ("dheading_deg", 0.0), ("dh_m", 0.0)):
        if key in allowed[kind]:
            out.setdefault(key, default)
    return out


def _scenario_terms(scenario, p, duration_s):
    """Channel terms (speed, heading, vd, roll), the record length and the normalised
    scenario (its name, or the checked segment list)."""
    sp, hd, vd, rl = [], [], [], []
    if isinstance(scenario, str):
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; scenarios are {SCENARIOS} or a list of segments")
        if scenario == "S1":
            sp.append(_Term("rate", 0.0, amount=p["accel_mps2"]))
        elif scenario == "S3":
            if p["roll_freq_hz"] <= 0:
                raise ValueError(f"roll_freq_hz must be > 0, got {p['roll_freq_hz']}")
            rl.append(_Term("sine", 0.0, amount=p["roll_amplitude_deg"] * DEG, freq_hz=p["roll_freq_hz"]))
        elif scenario == "S4":
            if p["heading_freq_hz"] <= 0:
                raise ValueError(f"heading_freq_hz must be > 0, got {p['heading_freq_hz']}")
            hd.append(_Term("sine", 0.0, amount=p["heading_amplitude_deg"] * DEG, freq_hz=p["heading_freq_hz"]))
        return (sp, hd, vd, rl), (60.0 if duration_s is None else duration_s), scenario
    try:
        segs = [_check_segment(j, s) for j, s in enumerate(scenario)]
    except TypeError:
        raise ValueError(f"scenario must be one of {SCENARIOS} or a list of segments, got {scenario!r}") from None
    if not segs:
        raise ValueError("the segment list is empty")
    t0 = 0.0
    for s in segs:
        t1 = t0 + s["duration_s"]
        kind = "ramp" if s.get("shape") == "smooth" else "linear"
        if s["kind"] == "accelerate":
            sp.append(_Term(kind, t0, t1, amount=s["dv_mps"]))
        elif s["kind"] == "turn":
            hd.append(_Term(kind, t0, t1, amount=s["dheading_deg"] * DEG))
        elif s["kind"] == "climb":
            vd.append(_Term("bump", t0, t1, amount=-s["dh_m"]))
        elif s["kind"] == "roll_sweep":
            rl.append(_Term("sine", t0, t1, amount=s["amplitude_deg"] * DEG, freq_hz=s["freq_hz"],
                            taper_s=s["taper_s"]))
        t0 = t1
    return (sp, hd, vd, rl), (t0 if duration_s is None else duration_s), segs


def _trajectory_params(params):
    p = dict(_TRAJECTORY_DEFAULTS)
    for key, val in params.items():
        if key not in p:
            raise ValueError(f"unknown trajectory parameter {key!r}")
        p[key] = _finite(key, val)
    if not -89.0 <= p["lat_deg"] <= 89.0:
        raise ValueError(f"lat_deg must be within [-89, 89] (NED is singular at the poles), got {p['lat_deg']}")
    if p["speed_mps"] < 0:
        raise ValueError(f"speed_mps must be >= 0, got {p['speed_mps']}")
    if not -1.0e4 <= p["h_m"] <= 1.0e6:
        raise ValueError(f"h_m must be within [-1e4, 1e6] m, got {p['h_m']}")
    return p


def build_trajectory(scenario="S1", heading_deg=0.0, duration_s=None, pad_s=0.0, piece_s=None, **params):
    """The Trajectory of a named scenario (S1..S4) or of a list of segment dicts.

    Segments (run one after the other from t = 0; after the last one the state holds):
      {"kind": "cruise", "duration_s"}; {"kind": "accelerate", "duration_s", "dv_mps",
      "shape": "smooth"|"linear"}; {"kind": "turn", "duration_s", "dheading_deg",
      "shape"} (coordinated); {"kind": "climb", "duration_s", "dh_m"} (down velocity a
      smooth bump S'(u), net height change dh_m); {"kind": "roll_sweep", "duration_s",
      "amplitude_deg" (10), "freq_hz" (0.25), "taper_s"} (roll sine with a C4 envelope
      over taper_s at both ends, default half a period). "smooth" changes follow the C4
      smoothstep S(u) (see _smoothstep), so rates and bank start and end at zero with
      continuous derivatives; "linear" ones step the rate (and the IMU) at the
      segment's ends, which the integrator only resolves to O(dt) there.
    params: the trajectory keys of OVERRIDES (lat_deg, lon_deg, h_m, speed_mps,
    accel_mps2, roll_amplitude_deg, roll_freq_hz, heading_amplitude_deg, heading_freq_hz).
    The motion is defined on [-pad_s, duration_s + pad_s]. piece_s: None (the position
    ODE integrated over the whole span at once) or a piece length, s (integrated on
    demand piece by piece; see Trajectory.forget_before). Returns (trajectory,
    duration_s, normalised scenario).
    """
    p = _trajectory_params(params)
    heading = _finite("heading_deg", heading_deg) * DEG
    if duration_s is not None:
        duration_s = _finite("duration_s", duration_s)
    terms, duration_s, norm = _scenario_terms(scenario, p, duration_s)
    if duration_s <= 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    t_lo, t_hi = -float(pad_s), duration_s + float(pad_s)
    _check_motion(terms, p, heading, t_lo, t_hi)
    traj = Trajectory(p["lat_deg"] * DEG, p["lon_deg"] * DEG, p["h_m"], p["speed_mps"], heading,
                      t_lo, t_hi, *terms, piece_s=piece_s)
    return traj, duration_s, norm


def _check_motion(terms, p, heading, t_lo, t_hi):
    """Reject motions the model cannot represent, before integrating anything."""
    sp = _Channel(p["speed_mps"], terms[0])
    hd = _Channel(heading, terms[1])
    vd = _Channel(0.0, terms[2])
    rl = _Channel(0.0, terms[3])
    tg = np.linspace(t_lo, t_hi, 4001)
    speed = sp.eval(tg)[0]
    if speed.min() < 0:
        raise ValueError(f"the speed profile goes negative ({speed.min():.3g} m/s)")
    k = int(np.argmax(speed))
    if speed[k] > MAX_PLAUSIBLE_SPEED_MPS:
        warnings.warn(f"the motion reaches {speed[k] / 1000:.3g} km/s at t = {tg[k]:.6g} s, faster than any "
                      "aircraft or land vehicle (is the duration or the acceleration what you meant? S1 "
                      f"accelerates {p['accel_mps2']:g} m/s^2 throughout)", PlausibilityWarning, stacklevel=3)
    g0 = float(earth.normal_gravity_mps2(p["lat_deg"] * DEG, p["h_m"]))
    pitch = np.arctan2(-vd.eval(tg)[0], speed)
    if np.abs(pitch).max() > 80 * DEG:
        raise ValueError("the climb is too steep for the speed (pitch beyond 80 deg)")
    roll = np.arctan(speed * hd.eval(tg)[1] / g0) + rl.eval(tg)[0]
    if np.abs(roll).max() > 80 * DEG:
        raise ValueError("the turn or roll is too large (roll beyond 80 deg)")


# -------------------------------------------------------------------- slave errors

def _sensor_params(grade, rate_hz, overrides, rng_bias, rng_axis=None):
    preset = sensor_grade(grade).simulator_defaults()
    p = dict(_SENSOR_DEFAULTS)
    p.update(preset)
    for key, val in overrides.items():
        p[key] = val
    out = {}
    for key in ("bias_acc_mps2", "bias_gyro_radps"):
        val = p[key]
        if isinstance(val, tuple) and val and val[0] == "draw":
            out[key] = draw_signed(val[1], val[2], rng_bias)
        else:
            out[key] = _vec3(key, val)
    # white noise: a density, or a per-sample std (N = std / sqrt(rate)); an override
    # beats the grade, and a density and a std may not both be given.
    for dens, std in (("vrw_mps_rts", "noise_std_acc_mps2"), ("arw_rad_rts", "noise_std_gyro_radps")):
        if overrides.get(dens) is not None and overrides.get(std) is not None:
            raise ValueError(f"give {dens} or {std}, not both")
        if overrides.get(dens) is not None:
            spec = ("density", overrides[dens])
        elif overrides.get(std) is not None:
            spec = ("std", overrides[std])
        elif preset.get(dens) is not None:
            spec = ("density", preset[dens])
        elif preset.get(std) is not None:
            spec = ("std", preset[std])
        else:
            spec = ("density", 0.0)
        val = _vec3(dens if spec[0] == "density" else std, spec[1])
        if np.any(val < 0):
            raise ValueError(f"{dens if spec[0] == 'density' else std} must be >= 0, got {val.tolist()}")
        out[dens] = val if spec[0] == "density" else val / math.sqrt(rate_hz)
        out[std] = out[dens] * math.sqrt(rate_hz)
    for key in ("gm_sigma_acc_mps2", "gm_sigma_gyro_radps", "rw_acc_mps2_rts", "rw_gyro_radps_rts"):
        out[key] = _vec3(key, p[key])
        if np.any(out[key] < 0):
            raise ValueError(f"{key} must be >= 0, got {out[key].tolist()}")
    out["gm_tau_s"] = _finite("gm_tau_s", p["gm_tau_s"])
    if out["gm_tau_s"] <= 0:
        raise ValueError(f"gm_tau_s must be > 0, got {out['gm_tau_s']}")
    for key in ("scale_factor_acc", "scale_factor_gyro", "misalignment_rad", "lever_arm_m"):
        out[key] = _vec3(key, p[key])
    if np.any(np.abs(out["scale_factor_acc"]) >= 1) or np.any(np.abs(out["scale_factor_gyro"]) >= 1):
        raise ValueError("scale factors are fractions (ppm * 1e-6) and must be within (-1, 1)")
    _axis_matrices(grade, p, overrides, out, rng_axis)
    _flexure_params(p, out)
    if np.linalg.norm(out["misalignment_rad"]) > 0.5:
        raise ValueError("misalignment_rad must be a small rotation (|mu| <= 0.5 rad)")
    if p["misalignment_form"] not in ("exp", "linear"):
        raise ValueError(f"misalignment_form must be 'exp' or 'linear', got {p['misalignment_form']!r}")
    out["misalignment_form"] = p["misalignment_form"]
    out["time_offset_s"] = _finite("time_offset_s", p["time_offset_s"])
    if abs(out["time_offset_s"]) > 10.0:
        raise ValueError(f"time_offset_s must be within +-10 s, got {out['time_offset_s']}")
    return out


def _axis_matrix(name, val):
    """(3, 3) symmetric axis matrix from a 3x3 (nested, or 9 numbers by rows) or its six
    SYM_ORDER entries (xx, yy, zz, xy, xz, yz); ValueError naming `name` otherwise."""
    try:
        a = np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3x3 symmetric matrix or its 6 entries xx, yy, zz, xy, xz, yz, "
                         f"got {val!r}") from None
    if a.shape == (9,):
        a = a.reshape(3, 3)
    if a.shape == (6,):
        m = np.zeros((3, 3))
        for k, (i, j) in enumerate(SYM_ORDER):
            m[i, j] = m[j, i] = a[k]
        a = m
    if a.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 symmetric matrix or its 6 entries xx, yy, zz, xy, xz, yz, "
                         f"got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    # exact symmetry up to the rounding of a value written in decimal (a few ulp)
    if np.max(np.abs(a - a.T)) > 1e-12 * max(1.0, float(np.max(np.abs(a)))):
        raise ValueError(
            f"{name} must be symmetric (the gauge of docs/sensor-model.md section 2: the antisymmetric "
            f"part of an axis matrix is a rotation, indistinguishable from the mounting misalignment, "
            f"so it belongs in misalignment_rad), got {a.tolist()}")
    a = 0.5 * (a + a.T)
    if np.any(np.abs(a) >= 1):
        raise ValueError(f"{name} entries are fractions and must be within (-1, 1), got {a.tolist()}")
    return a


def _axis_matrices(grade, p, overrides, out, rng_axis):
    """out["axis_matrix_acc"], out["axis_matrix_gyro"] (3, 3) and the scale factors as
    their diagonals. An explicit axis_matrix_* wins; scale_factor_* is its diagonal
    shortcut (giving both for one triad, with a nonzero scale factor, is refused);
    draw_axis_matrices draws both triads from the grade's sizes (acc's six entries, then
    the gyro's, from their own stream), and an explicit matrix or scale factor replaces
    the draw of its triad."""
    draw = p["draw_axis_matrices"]
    if not isinstance(draw, (bool, np.bool_)):
        raise ValueError(f"draw_axis_matrices must be true or false, got {draw!r}")
    drawn = {}
    if draw:
        g = sensor_grade(grade)
        for kind in ("acc", "gyro"):
            drawn[kind] = _axis_matrix(f"drawn axis_matrix_{kind}",
                                       rng_axis.standard_normal(6) * g.axis_matrix_sigmas(kind))
    for kind in ("acc", "gyro"):
        key, sf = f"axis_matrix_{kind}", f"scale_factor_{kind}"
        sf_given = sf in overrides and np.any(out[sf] != 0)
        if p[key] is not None:
            if sf_given:
                raise ValueError(f"give {key} or {sf}, not both ({sf} is the diagonal of {key})")
            m = _axis_matrix(key, p[key])
        elif kind in drawn and not sf_given:
            m = drawn[kind]
        else:
            m = np.diag(out[sf])
        out[key] = m
        out[sf] = np.diag(m).copy()
    out["draw_axis_matrices"] = bool(draw)


def _flexure_params(p, out):
    for key in ("flexure_sigma_rad", "flexure_freq_hz", "flexure_damping"):
        out[key] = _vec3(key, p[key])
    if np.any(out["flexure_sigma_rad"] < 0):
        raise ValueError(f"flexure_sigma_rad must be >= 0 (0: no flexure), got {out['flexure_sigma_rad'].tolist()}")
    if np.any(out["flexure_freq_hz"] <= 0):
        raise ValueError(f"flexure_freq_hz must be > 0, got {out['flexure_freq_hz'].tolist()}")
    if np.any(out["flexure_damping"] <= 0):
        raise ValueError(f"flexure_damping must be > 0, got {out['flexure_damping'].tolist()}")
    if np.any(out["flexure_sigma_rad"] > 0.1):
        raise ValueError(f"flexure_sigma_rad must be a small angle (<= 0.1 rad), got "
                         f"{out['flexure_sigma_rad'].tolist()}")
    if np.any(out["flexure_sigma_rad"] > 0) and p["misalignment_form"] != "exp":
        raise ValueError("flexure needs misalignment_form='exp' (C_sb(t) = expm(-[(mu + theta) x]))")


def flexure_transition(dt_s, freq_hz, damping, sigma_rad):
    """Exact discrete transition of the flexure process theta'' = -2 zeta omega theta'
    - omega^2 theta + w (omega = 2 pi freq_hz, w white, density 4 zeta omega^3 sigma^2,
    so that the stationary std of theta is sigma and of theta' omega sigma).

    dt_s (...,) time steps, s; freq_hz, damping, sigma_rad broadcast with them. Returns
    phi (..., 2, 2) = expm(A dt) in closed form (A = [[0, 1], [-omega^2, -2 zeta omega]]:
    (A - m I)^2 = omega^2 (zeta^2 - 1) I with m = -zeta omega, so expm(A dt) = e^(m dt)
    (c I + s (A - m I)), c, s the cos/sin (cosh/sinh) of the damped frequency) and the
    covariance of the step's noise qd (..., 2, 2) = P - phi P phi^T, P = diag(sigma^2,
    (omega sigma)^2) the stationary covariance (exactly Van Loan's integral of phi Q phi^T
    over the step, by the Lyapunov equation; rounding ~1e-16 sigma^2, relative to the
    smallest entry q dt^3 / 3 ~ 1e-8 at 2 Hz and 1e-4 s steps).
    """
    dt = np.asarray(dt_s, dtype=float)
    w = 2 * math.pi * np.asarray(freq_hz, dtype=float)
    z = np.asarray(damping, dtype=float)
    s = np.asarray(sigma_rad, dtype=float)
    dt, w, z, s = np.broadcast_arrays(dt, w, z, s)
    m = -z * w
    disc = z * z - 1.0
    r = w * np.sqrt(np.abs(disc))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(disc < 0, np.cos(r * dt), np.cosh(r * dt))
        sn = np.where(disc < 0, np.sin(r * dt), np.sinh(r * dt)) / np.where(r > 0, r, 1.0)
    c = np.where(r > 0, c, 1.0)
    sn = np.where(r > 0, sn, dt)
    e = np.exp(m * dt)
    phi = np.empty(dt.shape + (2, 2))
    phi[..., 0, 0] = e * (c - m * sn)
    phi[..., 0, 1] = e * sn
    phi[..., 1, 0] = -e * sn * w * w
    phi[..., 1, 1] = e * (c + m * sn)
    p_inf = np.zeros(dt.shape + (2, 2))
    p_inf[..., 0, 0] = s * s
    p_inf[..., 1, 1] = (w * s) ** 2
    qd = p_inf - phi @ p_inf @ np.swapaxes(phi, -1, -2)
    return phi, 0.5 * (qd + np.swapaxes(qd, -1, -2))


def _chol2(q):
    """Lower Cholesky factors of (..., 2, 2) covariances (rounding negatives clipped)."""
    l11 = np.sqrt(np.maximum(q[..., 0, 0], 0.0))
    l21 = np.where(l11 > 0, q[..., 1, 0] / np.where(l11 > 0, l11, 1.0), 0.0)
    l22 = np.sqrt(np.maximum(q[..., 1, 1] - l21 * l21, 0.0))
    out = np.zeros(q.shape)
    out[..., 0, 0], out[..., 1, 0], out[..., 1, 1] = l11, l21, l22
    return out


def right_jacobian(phi):
    """(..., 3, 3) right Jacobian of SO(3) at the rotation vectors phi (..., 3): for
    R = exp([phi x]), R^T R' = [(J_r(phi) phi') x]. J_r = I - (1 - cos a)/a^2 [phi x]
    + (a - sin a)/a^3 [phi x]^2, a = |phi| (series below a = 1e-4)."""
    phi = np.asarray(phi, dtype=float)
    a = np.linalg.norm(phi, axis=-1)
    small = a < 1e-4
    a_ = np.where(small, 1.0, a)
    c1 = np.where(small, 0.5 - a * a / 24.0, (1 - np.cos(a_)) / a_**2)
    c2 = np.where(small, 1.0 / 6.0 - a * a / 120.0, (a_ - np.sin(a_)) / a_**3)
    k = np.zeros(phi.shape + (3,))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -phi[..., 2], phi[..., 1], -phi[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = phi[..., 2], -phi[..., 1], phi[..., 0]
    return np.eye(3) - c1[..., None, None] * k + c2[..., None, None] * (k @ k)


def _sample_nodes(t, samples, h, breakpoints_s):
    """The nodes and weights sample_rates averages over, flattened in time order: (nodes
    (M,), weights (M,), sample index (M,)); the mean of sample k is the sum of its
    weights times the function at its nodes."""
    n = len(t)
    if samples == INSTANT:
        return t.copy(), np.ones(n), np.arange(n)
    hh = np.broadcast_to(np.asarray(h, dtype=float), (n,))
    a = t - hh if samples == MEAN_PREV else t
    nodes = a[:, None] + hh[:, None] * _GS[None, :]
    wts = np.broadcast_to(_GW, nodes.shape)
    which = np.repeat(np.arange(n), len(_GS)).reshape(n, -1)
    bps = np.asarray(breakpoints_s, dtype=float)
    split = []
    if len(bps):
        pos = np.searchsorted(bps, a, side="right")
        split = np.flatnonzero((pos < len(bps)) & (bps[np.minimum(pos, len(bps) - 1)] < a + hh))
    if not len(split):
        return nodes.ravel(), np.array(wts).ravel(), which.ravel()
    out_n, out_w, out_i = [], [], []
    last = 0
    for j in split:
        out_n.append(nodes[last:j].ravel())
        out_w.append(np.array(wts[last:j]).ravel())
        out_i.append(which[last:j].ravel())
        cuts = np.concatenate([[a[j]], bps[(bps > a[j]) & (bps < a[j] + hh[j])], [a[j] + hh[j]]])
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            out_n.append(lo + (hi - lo) * _GS)
            out_w.append(_GW * (hi - lo) / hh[j])
            out_i.append(np.full(len(_GS), j))
        last = j + 1
    out_n.append(nodes[last:].ravel())
    out_w.append(np.array(wts[last:]).ravel())
    out_i.append(which[last:].ravel())
    return np.concatenate(out_n), np.concatenate(out_w), np.concatenate(out_i)


# ------------------------------------------------------------------------ simulate

def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def load_scenario(arg):
    """A scenario for :func:`simulate` from text: a name of SCENARIOS, or the path of a
    JSON file holding a list of segments (see :func:`build_trajectory`). ValueError naming
    the file if it is not a JSON list, or the known names if arg is neither."""
    import json
    import os

    if arg in SCENARIOS:
        return arg
    if os.path.isfile(arg):
        with open(arg, encoding="utf-8") as fh:
            try:
                segs = json.load(fh)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{arg}: not valid JSON ({exc})") from None
        if not isinstance(segs, list):
            raise ValueError(f"{arg}: expected a JSON list of segments")
        return segs
    raise ValueError(f"unknown scenario {arg!r}: give one of {', '.join(SCENARIOS)} or a JSON file of segments")


#: how a real record looks (keyword arguments of simulate and simulate_stream), with
#: their defaults (a clean record: uniform, gap-free, both streams on one grid).
RECORD_DEFAULTS = dict(time_origin_s=0.0, master_rate_hz=None, slave_jitter_s=0.0, master_jitter_s=0.0,
                       drop_slave=0, drop_master=0, slave_gaps=(), master_gaps=())
RECORD_OPTIONS = tuple(RECORD_DEFAULTS)
#: slave epochs generated at once by SimulationStream.chunks (300 s at 100 Hz)
CHUNK_EPOCHS = 30_000
#: the position ODE's piece length when streaming, s
STREAM_PIECE_S = 300.0
#: the largest time origin accepted, s (year ~5100 in Unix seconds; GPS seconds fit too)
MAX_TIME_ORIGIN_S = 1.0e11
#: jitter draws per seeded block: a sample's jitter depends on its index only, not on
#: the chunks the record is generated in
_JITTER_BLOCK = 65536


def _record_options(rec, rate_hz, n_slave, duration_s):
    """Check the record options (RECORD_DEFAULTS); ValueError naming the bad one."""
    out = dict(RECORD_DEFAULTS)
    out.update(rec)
    origin = _finite("time_origin_s", out["time_origin_s"])
    if not (0.0 <= origin <= MAX_TIME_ORIGIN_S and origin.is_integer()):
        raise ValueError(f"time_origin_s must be a whole number of seconds in [0, {MAX_TIME_ORIGIN_S:g}], "
                         f"got {out['time_origin_s']!r}")
    out["time_origin_s"] = origin
    if out["master_rate_hz"] is not None:
        out["master_rate_hz"] = _finite("master_rate_hz", out["master_rate_hz"])
        if out["master_rate_hz"] < 1.0:
            raise ValueError(f"master_rate_hz must be >= 1 Hz, got {out['master_rate_hz']}")
    m_rate = rate_hz if out["master_rate_hz"] is None else out["master_rate_hz"]
    for key, rate in (("slave_jitter_s", rate_hz), ("master_jitter_s", m_rate)):
        out[key] = _finite(key, out[key])
        if not 0.0 <= out[key] < 0.5 / rate:
            raise ValueError(f"{key} must be in [0, half a step = {0.5 / rate:g} s) so that the samples stay "
                             f"in order, got {out[key]}")
    n_master = int(math.floor(duration_s * m_rate + 1e-9)) + 1
    for key, n in (("drop_slave", n_slave), ("drop_master", n_master)):
        val = out[key]
        if isinstance(val, float) and val.is_integer():
            val = int(val)
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 0:
            raise ValueError(f"{key} must be a whole number >= 0, got {out[key]!r}")
        if val > (n - 2) // 4:
            raise ValueError(f"{key} = {val} is too many for {n} samples (at most {(n - 2) // 4})")
        out[key] = int(val)
    for key in ("slave_gaps", "master_gaps"):
        gaps = []
        try:
            items = list(out[key])
        except TypeError:
            raise ValueError(f"{key} must be a list of (start_s, length_s) pairs, got {out[key]!r}") from None
        for g in items:
            try:
                start, length = g
            except (TypeError, ValueError):
                raise ValueError(f"{key}: each gap is a (start_s, length_s) pair, got {g!r}") from None
            start, length = _finite(f"{key} start_s", start), _finite(f"{key} length_s", length)
            if length <= 0 or start < 0 or start + length >= duration_s:
                raise ValueError(f"{key}: the gap ({start:g}, {length:g}) must have length_s > 0 and lie within "
                                 f"the record (0, {duration_s:g}) s")
            gaps.append((start, length))
        gaps.sort()
        for (a0, l0), (a1, _) in zip(gaps[:-1], gaps[1:]):
            if a1 <= a0 + l0:
                raise ValueError(f"{key}: the gaps starting at {a0:g} s and {a1:g} s overlap")
        out[key] = tuple(gaps)
    out["n_master"] = n_master
    out["master_rate_hz_used"] = m_rate
    return out


def _keep_mask(n, rate_hz, gaps, drops, rng):
    """(n,) bool: False at the samples removed by the gaps (nominal time strictly inside
    (start_s, start_s + length_s)) and at `drops` single samples drawn by rng among the
    others, none first or last, none next to another removed one. None if all kept."""
    if not gaps and not drops:
        return None
    keep = np.ones(n, dtype=bool)
    t = np.arange(n) / rate_hz
    for start, length in gaps:
        keep[(t > start + 1e-9) & (t < start + length - 1e-9)] = False
    if drops:
        # a candidate has both neighbours kept; a drawn sample rules out its neighbours
        free = keep.copy()
        free[0] = free[-1] = False
        free[1:] &= keep[:-1]
        free[:-1] &= keep[1:]
        for _ in range(drops):
            cand = np.flatnonzero(free)
            if not len(cand):
                raise ValueError(f"no room for {drops} single drop-outs between the gaps")
            k = int(cand[rng.integers(len(cand))])
            keep[k] = False
            free[max(k - 1, 0):k + 2] = False
    return keep


def _uniform_blocks(ss, amplitude, i0, i1):
    """Uniform draws in (-amplitude, amplitude) for the indices i0..i1-1 (>= -1), each from
    the seeded block it falls in (so they do not depend on how the range is split)."""
    out = np.empty(i1 - i0)
    for b in range((i0 + 1) // _JITTER_BLOCK, i1 // _JITTER_BLOCK + 1):
        first = b * _JITTER_BLOCK - 1                 # the index of the block's first draw
        lo, hi = max(i0, first), min(i1, first + _JITTER_BLOCK)
        if lo >= hi:
            continue
        rng = np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key + (b,)))
        u = rng.uniform(-amplitude, amplitude, _JITTER_BLOCK)
        out[lo - i0:hi - i0] = u[lo - first:hi - first]
    return out


class _Plan:
    """Everything simulate decides before generating samples: checked parameters, random
    streams, epochs, removed samples, the trajectory. chunk(k0, k1) generates the slave
    samples k0..k1-1 (nominal indices) and the master epochs over the same time."""

    def __init__(self, scenario, heading_deg, grade, duration_s, rate_hz, seed, imu_samples, piece_s,
                 overrides, gravity="wgs84"):
        record = {k: overrides.pop(k) for k in list(overrides) if k in RECORD_DEFAULTS}
        unknown = set(overrides) - set(OVERRIDES)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: "
                             f"{', '.join(OVERRIDES + RECORD_OPTIONS)}")
        if imu_samples not in IMU_SAMPLES:
            raise ValueError(f"imu_samples must be one of {IMU_SAMPLES}, got {imu_samples!r}")
        rate_hz = _finite("rate_hz", rate_hz)
        if rate_hz < 1.0:
            raise ValueError(f"rate_hz must be >= 1 Hz, got {rate_hz}")
        if duration_s is not None:
            duration_s = _finite("duration_s", duration_s)
            if duration_s <= 0:
                raise ValueError(f"duration_s must be > 0, got {duration_s}")
        if seed is None:
            ss = np.random.SeedSequence()
        else:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
            ss = np.random.SeedSequence(int(seed))
        rng_bias, rng_na, rng_ng, rng_da, rng_dg = [np.random.default_rng(s) for s in ss.spawn(5)]
        # the record's own streams come after the five above, so those stay as they were
        ss_sjit, ss_mjit, ss_sdrop, ss_mdrop = ss.spawn(4)
        # the axis-matrix draw and the flexure come after those (the earlier stay as they were)
        rng_axis, rng_flex = [np.random.default_rng(s) for s in ss.spawn(2)]

        traj_keys = {k: overrides[k] for k in overrides if k in _TRAJECTORY_DEFAULTS}
        sens_keys = {k: overrides[k] for k in overrides if k in _SENSOR_DEFAULTS}
        sp = _sensor_params(grade, rate_hz, sens_keys, rng_bias, rng_axis)

        step = 1.0 / rate_hz
        p_traj = _trajectory_params(traj_keys)
        _, duration_s, _ = _scenario_terms(scenario, p_traj, duration_s)
        n_ep = int(round(duration_s * rate_hz)) + 1
        if n_ep < 2:
            raise ValueError(f"duration_s * rate_hz must give at least 2 epochs (got {duration_s} s at {rate_hz} Hz)")
        t_end = (n_ep - 1) / rate_hz
        rec = _record_options(record, rate_hz, n_ep, t_end)
        m_rate = rec["master_rate_hz_used"]
        # span of the continuous motion: one step either side (interval means), the slave's
        # time offset, the lever arm's finite difference and the jitter.
        pad = 2 * max(step, 1.0 / m_rate) + abs(sp["time_offset_s"]) + 0.01 \
            + rec["slave_jitter_s"] + rec["master_jitter_s"]
        traj, _, norm = build_trajectory(scenario, heading_deg, t_end, pad_s=pad, piece_s=piece_s, **traj_keys)
        traj.gravity_model = gravity    # the Earth's gravity in the truth (aligner.core.earth.gravity_ned_mps2)

        self.ss, self.seed = ss, seed
        self.rng_na, self.rng_ng, self.rng_da, self.rng_dg = rng_na, rng_ng, rng_da, rng_dg
        self.rng_ra, self.rng_rg = (self._after_gm(r, n_ep, sp[g], sp[w])
                                    for r, g, w in ((rng_da, "gm_sigma_acc_mps2", "rw_acc_mps2_rts"),
                                                    (rng_dg, "gm_sigma_gyro_radps", "rw_gyro_radps_rts")))
        self.ss_sjit, self.ss_mjit = ss_sjit, ss_mjit
        self.sp, self.rec, self.traj, self.norm, self.pad = sp, rec, traj, norm, pad
        self.rate_hz, self.step, self.m_rate, self.n_ep, self.n_master = rate_hz, step, m_rate, n_ep, rec["n_master"]
        self.samples, self.grade, self.heading_deg, self.duration_s = imu_samples, grade, heading_deg, duration_s
        self.traj_keys = traj_keys
        # both streams on one grid: the master's ideal IMU is also what the slave senses
        self.same_grid = (rec["master_rate_hz"] is None or m_rate == rate_hz) \
            and rec["slave_jitter_s"] == 0.0 and rec["master_jitter_s"] == 0.0
        self.keep_slave = _keep_mask(n_ep, rate_hz, rec["slave_gaps"], rec["drop_slave"],
                                     np.random.default_rng(ss_sdrop))
        self.keep_master = _keep_mask(self.n_master, m_rate, rec["master_gaps"], rec["drop_master"],
                                      np.random.default_rng(ss_mdrop))
        c_sb = mounting_dcm(sp["misalignment_rad"], sp["misalignment_form"])
        self.m_acc = (np.eye(3) + sp["axis_matrix_acc"]) @ c_sb
        self.m_gyro = (np.eye(3) + sp["axis_matrix_gyro"]) @ c_sb
        self.flexure = bool(np.any(sp["flexure_sigma_rad"] > 0))
        self.rng_flex = rng_flex
        self.flex_t, self.flex_x = None, None     # the last node's time and (3, 2) state
        self.last_flexure = None
        self.gm_state = {"acc": np.zeros((1, 3)), "gyro": np.zeros((1, 3))}
        self.rw_state = {"acc": np.zeros(3), "gyro": np.zeros(3)}

    @staticmethod
    def _after_gm(rng, n, gm_sigma, rw_density):
        """The generator the random walk draws from: the bias-instability stream after
        the Gauss-Markov process's n x 3 draws (as if drawn in one piece after it), so
        that a record generated in chunks has the same numbers."""
        if not (np.any(gm_sigma > 0) and np.any(rw_density > 0)):
            return rng
        import copy

        ahead = copy.deepcopy(rng)
        for c0 in range(0, n, 1_000_000):
            ahead.standard_normal((min(1_000_000, n - c0), 3))
        return ahead

    def master_index(self, k):
        """The number of master epochs before the slave's nominal epoch k."""
        if k >= self.n_ep:
            return self.n_master
        if self.same_grid or self.m_rate == self.rate_hz:
            return k
        return min(self.n_master, int(math.ceil(k * self.m_rate / self.rate_hz - 1e-9)))

    def _instants(self, i0, i1, rate, jitter, ss):
        """Stamps (true instants) of samples i0..i1-1 and their interval lengths (a
        scalar step when there is no jitter)."""
        if jitter == 0.0:
            return np.arange(i0, i1) / rate, 1.0 / rate
        u = _uniform_blocks(ss, jitter, i0 - 1, i1 + 1)
        if i0 - 1 <= 0 < i1 + 1:
            # the first sample no earlier than t = 0: every stamp is time_origin_s plus a
            # non-negative t_s, which a writer can put in decimals exactly
            u[1 - i0] = abs(u[1 - i0])
        s = np.arange(i0 - 1, i1 + 1) / rate + u
        t = s[1:-1]
        if self.samples == MEAN_PREV:
            return t, t - s[:-2]
        if self.samples == MEAN_NEXT:
            return t, s[2:] - t
        return t, 1.0 / rate

    #: the slave's parameter names per sensor: constant bias, Gauss-Markov sigma, random walk
    _BIAS_KEYS = {"acc": ("bias_acc_mps2", "gm_sigma_acc_mps2", "rw_acc_mps2_rts"),
                  "gyro": ("bias_gyro_radps", "gm_sigma_gyro_radps", "rw_gyro_radps_rts")}

    def _bias(self, kind, rng_gm, rng_rw, k0, n):
        """(n, 3) total bias of samples k0..k0+n-1: the constant one plus a first-order
        Gauss-Markov process (exact discretisation, x_k = phi x_k-1 + e_k as a linear
        filter whose state carries over between chunks) plus a random walk, both 0 at
        sample 0."""
        sp, step = self.sp, self.step
        b_key, gm_key, rw_key = self._BIAS_KEYS[kind]
        sigma, dens = sp[gm_key], sp[rw_key]
        gm = np.zeros((n, 3))
        if np.any(sigma > 0):
            from scipy.signal import lfilter

            phi = math.exp(-step / sp["gm_tau_s"])
            e = rng_gm.standard_normal((n, 3)) * (sigma * math.sqrt(1 - phi * phi))
            if k0 == 0:
                e[0] = 0.0
            gm, self.gm_state[kind] = lfilter([1.0], [1.0, -phi], e, axis=0, zi=self.gm_state[kind])
        rw = np.zeros((n, 3))
        if np.any(dens > 0):
            e = rng_rw.standard_normal((n, 3)) * dens * math.sqrt(step)
            if k0 == 0:
                e[0] = 0.0
            rw = np.cumsum(np.concatenate([self.rw_state[kind][None], e]), axis=0)[1:]
            self.rw_state[kind] = rw[-1].copy()
        return sp[b_key] + gm + rw

    def chunk(self, k0, k1, progress=None):
        """Slave samples k0..k1-1 and master epochs master_index(k0)..master_index(k1)-1,
        without the removed ones: (nav, master ideal IMU (M, 6), slave t, f, w, bias_acc,
        bias_gyro). Chunks must come in order (the noise streams are sequential)."""
        traj, sp, rec = self.traj, self.sp, self.rec
        t, h = self._instants(k0, k1, self.rate_hz, rec["slave_jitter_s"], self.ss_sjit)
        j0, j1 = self.master_index(k0), self.master_index(k1)
        if self.same_grid:
            tm, hm = t, h
        else:
            tm, hm = self._instants(j0, j1, self.m_rate, rec["master_jitter_s"], self.ss_mjit)
        nav = traj.nav(tm)

        def master_fn(tt):
            f_b, w_b = traj.imu(tt)
            return np.concatenate([f_b, w_b], axis=1)

        prog = (lambda x: progress(0.5 * x)) if progress is not None else None
        ideal = sample_rates(master_fn, tm, self.samples, hm, traj.breakpoints_s, progress=prog)
        lever = sp["lever_arm_m"]
        dt_s = sp["time_offset_s"]
        prog = (lambda x: progress(0.5 + 0.5 * x)) if progress is not None else None
        theta_s = None
        if self.flexure:
            f_s, w_s, theta_s = self._flexed(t, h)
            if prog is not None:
                prog(1.0)
        elif dt_s == 0.0 and not np.any(lever):
            if self.same_grid:
                sensed = ideal          # the maps are linear: averaging commutes with them
            else:
                sensed = sample_rates(master_fn, t, self.samples, h, traj.breakpoints_s, progress=prog)
        else:
            def slave_fn(tt):
                tt = np.asarray(tt) - dt_s
                f_b, w_b = traj.imu(tt)
                if np.any(lever):
                    w_dot = traj.angular_acceleration(tt)
                    f_b = f_b + np.cross(w_dot, lever) + np.cross(w_b, np.cross(w_b, lever))
                return np.concatenate([f_b, w_b], axis=1)

            sensed = sample_rates(slave_fn, t, self.samples, h, traj.breakpoints_s + dt_s, progress=prog)
        if not self.flexure:
            f_s = sensed[:, :3] @ self.m_acc.T
            w_s = sensed[:, 3:] @ self.m_gyro.T

        n = k1 - k0
        bias_acc = self._bias("acc", self.rng_da, self.rng_ra, k0, n)
        bias_gyro = self._bias("gyro", self.rng_dg, self.rng_rg, k0, n)
        noise_a = self.rng_na.standard_normal((n, 3)) * sp["noise_std_acc_mps2"]
        noise_g = self.rng_ng.standard_normal((n, 3)) * sp["noise_std_gyro_radps"]
        if np.ndim(h) > 0:
            # an interval mean over h instead of the nominal step: white noise of density
            # N averages to std N / sqrt(h) = N sqrt(rate) sqrt(step / h)
            scale = np.sqrt(self.step / h)[:, None]
            noise_a, noise_g = noise_a * scale, noise_g * scale
        f_s = f_s + bias_acc + noise_a
        w_s = w_s + bias_gyro + noise_g
        if progress is not None:
            progress(1.0)
        if self.keep_master is not None:
            km = self.keep_master[j0:j1]
            nav = NavSolution(t_s=nav.t_s[km], rpy_rad=nav.rpy_rad[km], v_ned_mps=nav.v_ned_mps[km],
                              lat_rad=nav.lat_rad[km], lon_rad=nav.lon_rad[km], h_m=nav.h_m[km])
            ideal = ideal[km]
        t = t.copy()
        if self.keep_slave is not None:
            ks = self.keep_slave[k0:k1]
            t, f_s, w_s, bias_acc, bias_gyro = t[ks], f_s[ks], w_s[ks], bias_acc[ks], bias_gyro[ks]
            theta_s = None if theta_s is None else (theta_s[0][ks], theta_s[1][ks])
        self.last_flexure = theta_s
        if self.traj.piece_s is not None:
            self.traj.forget_before(k1 / self.rate_hz - self.pad)
        return nav, ideal, t, f_s, w_s, bias_acc, bias_gyro

    def _slave_motion(self, tt):
        """f (M, 3) at the slave (lever terms included) and w (M, 3) in body axes at the
        slave stamps tt (the motion at tt - time_offset_s)."""
        sp = self.sp
        tt = np.asarray(tt) - sp["time_offset_s"]
        f_b, w_b = self.traj.imu(tt)
        lever = sp["lever_arm_m"]
        if np.any(lever):
            w_dot = self.traj.angular_acceleration(tt)
            f_b = f_b + np.cross(w_dot, lever) + np.cross(w_b, np.cross(w_b, lever))
        return f_b, w_b

    def _flexure_at(self, nodes):
        """theta, theta' (M, 3) at the increasing times `nodes` (s, slave clock), the exact
        discretisation of the flexure process continued from the previous chunk's last
        node (the first node of the record: a draw from the stationary distribution)."""
        sp = self.sp
        sig, fr, zt = sp["flexure_sigma_rad"], sp["flexure_freq_hz"], sp["flexure_damping"]
        m = len(nodes)
        x = np.empty((m, 3, 2))
        if self.flex_x is None:
            x0 = self.rng_flex.standard_normal((3, 2)) * np.stack([sig, 2 * math.pi * fr * sig], axis=-1)
            gaps = np.diff(nodes)
            start = 1
            x[0] = x0
        else:
            x0 = self.flex_x
            gaps = np.diff(np.concatenate([[self.flex_t], nodes]))
            start = 0
        phi, qd = flexure_transition(gaps[:, None], fr[None, :], zt[None, :], sig[None, :])
        e = np.einsum("kaij,kaj->kai", _chol2(qd), self.rng_flex.standard_normal((len(gaps), 3, 2)))
        prev = x0
        for k in range(len(gaps)):
            prev = np.einsum("aij,aj->ai", phi[k], prev) + e[k]
            x[k + start] = prev
        self.flex_t, self.flex_x = float(nodes[-1]), x[-1].copy()
        return x[..., 0], x[..., 1]

    def _flexed(self, t, h):
        """The slave's sensed f, w (N, 3) with the flexure (module docstring), and the
        flexure angle per sample (its value, or its interval mean) (N, 3)."""
        sp = self.sp
        nodes, wts, idx = _sample_nodes(t, self.samples, h, self.traj.breakpoints_s + sp["time_offset_s"])
        f_b, w_b = self._slave_motion(nodes)
        theta, theta_dot = self._flexure_at(nodes)
        phi = sp["misalignment_rad"][None, :] + theta
        c_sb = Rotation.from_rotvec(-phi).as_matrix()          # exp(-[phi x])
        f_n = np.einsum("kij,kj->ki", c_sb, f_b)
        w_n = np.einsum("kij,kj->ki", c_sb, w_b) + np.einsum("kij,kj->ki", right_jacobian(phi), theta_dot)
        n = len(t)

        def mean(v):
            return np.stack([np.bincount(idx, weights=wts * v[:, i], minlength=n) for i in range(3)], axis=-1)

        f_s = mean(f_n) @ (np.eye(3) + sp["axis_matrix_acc"]).T
        w_s = mean(w_n) @ (np.eye(3) + sp["axis_matrix_gyro"]).T
        return f_s, w_s, (mean(theta), mean(theta_dot))

    def truth(self):
        sp, rec = self.sp, self.rec
        traj_params = dict(_TRAJECTORY_DEFAULTS)
        traj_params.update({k: float(v) for k, v in self.traj_keys.items()})
        record = {k: rec[k] for k in RECORD_OPTIONS}
        record["slave_samples"] = int(self.n_ep if self.keep_slave is None else self.keep_slave.sum())
        record["master_epochs"] = int(self.n_master if self.keep_master is None else self.keep_master.sum())
        for name, keep, rate in (("slave", self.keep_slave, self.rate_hz), ("master", self.keep_master, self.m_rate)):
            if keep is not None and rec[f"drop_{name}"]:
                # the dropped single samples' nominal times (the gaps' are the gaps)
                gone = np.flatnonzero(~keep)
                single = gone[~np.isin(gone - 1, gone) & ~np.isin(gone + 1, gone)]
                record[f"{name}_dropped_t_s"] = (single / rate).tolist()
        params = dict(
            scenario=self.norm, heading_deg=float(self.heading_deg), grade=self.grade, duration_s=self.duration_s,
            rate_hz=self.rate_hz, n_epochs=self.n_ep, imu_samples=self.samples,
            seed=int(self.ss.entropy) if self.seed is None else int(self.seed),
            **traj_params,
            **{k: v for k, v in sp.items()},
            misalignment_model="C_sb = expm(-[mu x])" if sp["misalignment_form"] == "exp" else "C_sb = I - [mu x]",
            time_offset_meaning="a slave sample stamped t measured the motion at t - time_offset_s",
            lever_arm_meaning="slave position minus master position, body axes (x fwd, y right, z down), m",
            noise_meaning="white noise density N; per-sample std N*sqrt(rate_hz)",
            axis_matrix_meaning=("f_s = (I + axis_matrix_acc) C_sb f + b_a, w_s = (I + axis_matrix_gyro) C_sb w + b_g; "
                                 "symmetric 3x3, dimensionless, rows = slave axes (docs/sensor-model.md)"),
            flexure_model=("theta'' = -2 flexure_damping omega theta' - omega^2 theta + w per body axis, "
                           "omega = 2 pi flexure_freq_hz, stationary std flexure_sigma_rad (0: none); "
                           "C_sb(t) = expm(-[(mu + theta(t)) x]), gyro adds J_r(mu + theta) theta'"),
        )
        if self.rec != _record_options({}, self.rate_hz, self.n_ep, (self.n_ep - 1) / self.rate_hz):
            params.update(record)
            params["record_meaning"] = (
                "t_s in the files is time_origin_s + the sample's true instant (nominal k/rate plus a "
                "uniform jitter of +-*_jitter_s); gaps remove the samples strictly inside (start_s, "
                "start_s + length_s); the master runs at master_rate_hz (null: rate_hz)")
        return Truth(bias_acc_mps2=sp["bias_acc_mps2"].copy(), bias_gyro_radps=sp["bias_gyro_radps"].copy(),
                     params=_jsonable(params))

    def source(self):
        return f"simulate({self.norm if isinstance(self.norm, str) else 'segments'})"


_SIMULATE_DOC = """
    scenario: "S1" (constant forward acceleration, accel_mps2=2), "S2" (straight level
        cruise), "S3" (wing rock: roll roll_amplitude_deg=20 at roll_freq_hz=0.25), "S4"
        (coordinated S-turn: heading +-heading_amplitude_deg=30 at heading_freq_hz=0.05),
        or a list of segment dicts (see :func:`build_trajectory`).
    heading_deg: initial heading (yaw), deg. grade: one of GRADES.
    duration_s: record length, s (default 60 for S1..S4, the segments' total for a list).
    rate_hz: slave IMU (and, by default, navigation) rate, Hz (>= 1). Nominal epochs
        t_k = k / rate_hz, k = 0..N-1, N = round(duration_s rate_hz) + 1.
    seed: int seed of numpy.random.SeedSequence for every random draw (None: fresh
        entropy; the one used is in truth.params["seed"]).
    imu_samples: "instant" | "mean-prev" | "mean-next", for both IMUs.
    gravity: the Earth's gravity model in the truth (aligner.core.earth.GRAVITY_MODELS).
    overrides (OVERRIDES): trajectory — lat_deg (35.7), lon_deg (51.4), h_m (1000),
        speed_mps (50), accel_mps2, roll_amplitude_deg, roll_freq_hz,
        heading_amplitude_deg, heading_freq_hz; slave — bias_acc_mps2, bias_gyro_radps
        (3 or scalar), vrw_mps_rts (m/s/sqrt(s)) or noise_std_acc_mps2 (per sample),
        arw_rad_rts (rad/sqrt(s)) or noise_std_gyro_radps, gm_sigma_acc_mps2,
        gm_sigma_gyro_radps, gm_tau_s (Gauss-Markov bias instability), rw_acc_mps2_rts,
        rw_gyro_radps_rts (bias random walk densities), scale_factor_acc,
        scale_factor_gyro (fractions: the diagonal of M), axis_matrix_acc,
        axis_matrix_gyro (M: 3x3 symmetric, 9 numbers by rows, or the 6 entries xx, yy,
        zz, xy, xz, yz; not with a scale factor of the same triad), draw_axis_matrices
        (false; true: both M drawn from the grade's sizes, aligner.core.grades, zero for the
        paper grade; an explicit M or scale factor replaces its triad's draw),
        flexure_sigma_rad (0 = none; stationary std of the flexure angle per body axis,
        rad), flexure_freq_hz (2), flexure_damping (0.1) (see the module docstring),
        misalignment_rad (mu), misalignment_form
        ("exp": C_sb = expm(-[mu x]), or "linear": I - [mu x]), lever_arm_m (body axes,
        master to slave), time_offset_s (slave lags by it).
    record options (RECORD_OPTIONS; the defaults give a clean record):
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
    plan = _Plan(scenario, heading_deg, grade, duration_s, rate_hz, seed, imu_samples, None, dict(overrides), gravity)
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

    def __init__(self, plan: _Plan, chunk_epochs: int):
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

    def fraction_done(self, chunk_index: int) -> float:
        return min(1.0, (chunk_index + 1) * self.chunk_epochs / self._plan.n_ep)


def simulate_stream(scenario="S1", heading_deg=0.0, grade="paper", duration_s=None, rate_hz=100.0,
                    seed=None, imu_samples=INSTANT, chunk_epochs: int = CHUNK_EPOCHS,
                    piece_s: float = STREAM_PIECE_S, gravity: str = "wgs84", **overrides) -> SimulationStream:
    if int(chunk_epochs) < 2:
        raise ValueError(f"chunk_epochs must be >= 2, got {chunk_epochs}")
    plan = _Plan(scenario, heading_deg, grade, duration_s, rate_hz, seed, imu_samples, piece_s, dict(overrides),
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
