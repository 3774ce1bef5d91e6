"""The scenarios and the master's trajectory: segments, the continuous motion, the master's ideal IMU.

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
(intervals that contain a breakpoint are split there; aligner.sim.sensors.sample_rates).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ..core import earth
from ..core.data import NavSolution
from ..core.grades import DEG
from ..records.plausibility import PlausibilityWarning
from .scenarios import SCENARIOS

#: a motion faster than this (m/s, about Mach 3 at altitude) gives a PlausibilityWarning
#: before the run: S1 (2 m/s^2 from 50 m/s) passes it after 475 s.
MAX_PLAUSIBLE_SPEED_MPS = 1000.0
SEGMENT_KINDS = ("cruise", "accelerate", "turn", "climb", "roll_sweep")

#: the trajectory overrides simulate() accepts, with their defaults.
TRAJECTORY_DEFAULTS = dict(
    lat_deg=35.7, lon_deg=51.4, h_m=1000.0, speed_mps=50.0,
    accel_mps2=2.0,                                   # S1
    roll_amplitude_deg=20.0, roll_freq_hz=0.25,       # S3
    heading_amplitude_deg=30.0, heading_freq_hz=0.05,  # S4
)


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


# ---------------------------------------------------------------------- validation

def finite(name, x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x}")
    return x


def vec3(name, x):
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
            out[key] = finite(f"segment {j} ({kind}) {key}", seg[key])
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


def scenario_terms(scenario, p, duration_s):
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


def trajectory_params(params):
    p = dict(TRAJECTORY_DEFAULTS)
    for key, val in params.items():
        if key not in p:
            raise ValueError(f"unknown trajectory parameter {key!r}")
        p[key] = finite(key, val)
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
    p = trajectory_params(params)
    heading = finite("heading_deg", heading_deg) * DEG
    if duration_s is not None:
        duration_s = finite("duration_s", duration_s)
    terms, duration_s, norm = scenario_terms(scenario, p, duration_s)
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
