"""Online (sample-by-sample) transfer alignment: the differential method and the Kalman
filter fed one master solution and one slave IMU sample at a time, for live use (a ROS 2
node, a companion computer, a test stand). docs/online.md has the contract and a ROS 2
example.

    est = aligner.online.Kalman({"grade": "consumer", "passes": 1, "sigma_velocity_mps": 0.02,
                                 "sigma_attitude_rad": 1e-4, "sigma_position_m": 1.0}, rate_hz=100.0)
    est.push_master(t, rpy_rad, v_ned_mps, lat_rad, lon_rad, h_m)   # the master INS's solution
    est.push_slave(t, f_b_mps2, w_ib_b_radps)                       # the slave IMU
    e = est.estimate()          # OnlineEstimate: the latest biases with sigma, or None
    est.finish()                # end of record (the last epoch); est.reset() starts again

Contract:
- The master's solution is needed at every slave epoch (the same t_s): the runtimes
  compare the two there (a navigation system usually outputs at its IMU's epochs;
  resample upstream otherwise). The two streams may arrive in any interleaving: a slave
  sample waits until the master at its time arrives, and the other way round (late
  samples are buffered). Every sample is checked before it is buffered
  (aligner.core.validate, the ranges every reader and the C runtime share; stamps finite,
  increasing within the stream and within MAX_STREAM_JUMP_S of both streams' latest): a
  refused sample raises InputError naming the stream, field and time, its epoch is
  dropped (its pair in the other stream too) and the estimator's state is unchanged (as
  if the epoch had never been pushed): the caller may log it and go on. So is a master
  solution at a time no slave sample has, and a slave sample whose master never comes
  (detected when the other stream has moved past it). A gap (a step longer than
  gap_s(), aligner.records.gaps's rule) restarts the alignment, as the batch splits the
  record there; estimate() combines the segments. A breakdown is EstimationError.
- Backend: the C runtimes (c/aligner_runtime.c, c/aligner_kf.c, through ctypes) when
  the library is built or can be built; otherwise Python (backend="python"), which
  recomputes the record so far with the batch Python method at each estimate() (the same
  numbers as the C runtime to 1e-9, tests/test_online.py; O(record) per estimate()).
- The estimates are those of the batch method with the same settings, epoch for epoch:
  aligner.estimate(..., backend="c"), or backend="python" with ins="streaming" (the
  online estimators run the streaming INS). What the batch method measures from the
  record is required here (the Kalman filter's noise and bias prior without a grade,
  and the master's errors sigma_velocity_mps, sigma_attitude_rad, sigma_position_m) or
  taken by a rule the batch shares (passes=None: aligner.estimators.kalman.filter.automatic_passes, refused
  where it picks two; the IMU step: 1 / rate_hz for the median step); docs/online.md
  ("One answer") lists them. estimate() returns the latest epoch estimated so far: the differential method
  estimates epoch k when sample k+1 arrives (central differences); the Kalman filter at
  each update epoch (with mean-prev samples and the lever arm: one sample later).
- sigma: the Kalman filter's covariance; for the differential method the batch method's
  noise propagation with the noise density measured (Allan variance at 0.2 s clusters)
  from the per-epoch estimates so far, so that at the end it is the batch's sigma.
"""
from __future__ import annotations

import contextlib
import ctypes
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .core import validate
from .core.columns import INSTANT, MEAN_PREV
from .core.data import ImuData, MasterData, NavSolution
from .core.errors import EstimationError, InputError, refuse
from .diagnostics.consistency import CORRELATION_LAGS, correction_factor
from .generated import kalman_state as S
from .generated.kalman_state import B_G
from .runtime import c_backend
from .runtime.c_backend import SAMPLES, require_wgs84
from .runtime.c_kalman import D3, Estimate, Imu, KfEstimate, Nav, error_message, library, make_config

__all__ = ["Differential", "Kalman", "OnlineEstimate"]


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


def _vec3(name, v) -> tuple:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 components, got {v!r}")
    return tuple(float(x) for x in a)


#: a stamp further than this from its stream's previous sample or from the other stream's
#: latest is refused as a wrong stamp (1e9 s in a stream at 10 s), not waited for: longer
#: than any pause a live alignment goes on over (a sensor's reboot, a link's outage); after
#: a longer pause, reset() starts a new alignment
MAX_STREAM_JUMP_S = 600.0
#: the C runtime's shortest and longest strapdown steps (c/aligner_ins.h ALIGNER_MIN_DT_S,
#: ALIGNER_MAX_DT_S): a shorter step is refused, a longer one is a gap
MIN_STEP_S = 1e-6
#: the times of the latest refused samples kept per stream, to drop the other stream's
#: sample of the same epoch when it comes (a live stream buffers a few samples, not more)
REFUSED_KEPT = 256
#: the C runtime's return codes for a bad sample (c/aligner_ins.h: ALIGNER_ERR_NONFINITE,
#: _TIME, _LATITUDE, _DT, _RANGE); the others are breakdowns
C_INPUT_CODES = (-2, -3, -6, -8, -9)
MAX_STEP_S = 1.0
_VECTORS = ("bias_acc_mps2", "bias_gyro_radps", "misalignment_rad", "lever_arm_m")
_PRIOR_SLICES = {"bias_acc_mps2": S.B_A, "bias_gyro_radps": S.B_G, "misalignment_rad": S.MU, "lever_arm_m": S.LEVER}


def _combine(parts) -> OnlineEstimate:
    """The segments' estimates combined per axis, information adding as in
    aligner.estimators.segments.combine: information 1/sigma^2, less the prior's 1/prior^2
    for a filter (what the segment's data added, as the batch C filter's segments give it);
    x = sum I_i x_i / sum I_i, sigma = (sum I_i)^-1/2. The per-axis (diagonal) form: the
    online estimators report sigmas, not covariances. An axis no segment informs keeps the
    latest segment's value and sigma. parts: [(OnlineEstimate, prior sigma (N_STATE,) or None)]."""
    latest = parts[-1][0]
    out = {}
    for name in _VECTORS:
        if getattr(latest, name) is None:
            continue
        xs = np.array([getattr(e, name) for e, _ in parts], dtype=float)
        sig = np.array([getattr(e, "sigma_" + name) for e, _ in parts], dtype=float)
        prior = np.array([np.zeros(3) if p is None else 1.0 / p[_PRIOR_SLICES[name]] ** 2 for _, p in parts])
        ok = np.isfinite(xs) & np.isfinite(sig) & (sig > 0)
        info = np.where(ok, 1.0 / np.where(ok, sig, 1.0) ** 2 - prior, 0.0)
        info = np.where(info > 0, info, 0.0)
        total = info.sum(axis=0)
        has = total > 0
        x = np.where(has, np.sum(info * np.where(ok, xs, 0.0), axis=0) / np.where(has, total, 1.0), xs[-1])
        s = np.where(has, 1.0 / np.sqrt(np.where(has, total, 1.0)), sig[-1])
        out[name], out["sigma_" + name] = x, s
    return replace(latest, **out)


def _c_available() -> bool:
    try:
        from .runtime import c_kalman
        c_kalman.library()
        return True
    except (OSError, RuntimeError):
        return False


class _Online:
    """The buffering and ordering shared by both estimators; subclasses provide the engine."""

    method = ""
    settings: Any       # the subclass's settings dataclass, set before __init__ here runs

    # the engine, per subclass
    def _reset_engine(self) -> None:
        raise NotImplementedError

    def _c_step(self, s, m) -> None:
        raise NotImplementedError

    def _c_finish(self) -> None:
        raise NotImplementedError

    def __init__(self, rate_hz: float, imu_samples: str, backend: str | None):
        if isinstance(rate_hz, bool) or not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz)
                                             and rate_hz > 0):
            raise ValueError(f"rate_hz (the slave IMU's nominal rate, Hz) must be a positive number, got {rate_hz!r}")
        if imu_samples not in SAMPLES:
            raise ValueError(f"imu_samples must be one of {tuple(SAMPLES)}, got {imu_samples!r}")
        if backend is None:      # the C runtime has the wgs84 gravity only
            backend = "c" if _c_available() and self.settings.gravity == "wgs84" else "python"
        if backend not in ("c", "python"):
            raise ValueError(f"backend must be 'c', 'python' or None (C when available), got {backend!r}")
        if backend == "c":
            require_wgs84(self.settings.gravity)
        self.rate_hz = float(rate_hz)
        self.imu_samples = imu_samples
        self.backend = backend
        self.reset()

    # ---------------------------------------------------------------- the streams

    def reset(self) -> None:
        """Forget everything: the next matched pair of samples starts a new alignment."""
        self._slave: deque = deque()
        self._master: deque = deque()
        self._last_slave_t = -math.inf
        self._last_master_t = -math.inf
        self._n = 0                       # epochs stepped
        self._finished = False
        self._records: list = []          # python backend: the (t, f, w, nav) stepped
        self._last_t = -math.inf          # time of the last epoch stepped
        self._segments: list = []         # finished segments: (final OnlineEstimate, prior sigma or None)
        self._epoch0 = 0                  # epochs of the segments before the current one
        self.gaps: list = []              # (t_from_s, t_to_s) of every gap the alignment restarted at
        self.refused = {"slave": 0, "master": 0}    # samples refused (InputError) per stream
        self._refused_t: dict[str, deque] = {"slave": deque(maxlen=REFUSED_KEPT), "master": deque(maxlen=REFUSED_KEPT)}
        self._lost = {"slave": 0, "master": 0}       # samples refused for a corrupt stamp, pair not yet dropped
        self._reset_engine()

    def gap_s(self) -> float:
        """A step between two epochs longer than this is a gap (aligner.records.gaps's rule:
        max_gap_s or GAP_STEPS nominal steps, whichever is longer; at most the C runtime's
        longest strapdown step, 1 s): the alignment restarts there."""
        from .records.gaps import GAP_STEPS

        return min(max(float(self.settings.max_gap_s), GAP_STEPS / self.rate_hz), MAX_STEP_S)

    def _stream(self, which: str) -> str:
        """The name of a stream in messages ("online kalman: slave stream")."""
        return f"{self.method}: {which} stream"

    def _check_time(self, which: str, t: float, last: float, other: float) -> None:
        """InputError for a stamp that is not finite, not after the stream's previous one, or
        more than MAX_STREAM_JUMP_S away from the stream's previous sample or the other
        stream's latest (a stamp of 1e9 s in a stream at 10 s: refused, not waited for)."""
        stream = self._stream(which)
        if not math.isfinite(t):
            raise InputError(stream, "t_s", None, f"time stamp {t!r} is not finite: refused", kind="field")
        if not t > last:
            raise InputError(stream, "t_s", None, f"time {t!r} s is not after the previous sample's ({last!r} s): "
                             "out of order, refused", kind="field", t_s=t)
        for ref, what in ((last, f"the {which} stream's previous sample"), (other, "the other stream's latest")):
            if math.isfinite(ref) and abs(t - ref) > MAX_STREAM_JUMP_S:
                raise InputError(stream, "t_s", None, f"time {t!r} s is {t - ref:+.6g} s from {what} ({ref!r} s), "
                                 f"more than {MAX_STREAM_JUMP_S:g} s: a wrong stamp, refused (after a pause this "
                                 "long, reset() starts a new alignment)", kind="field", t_s=t)

    def push_slave(self, t_s: float, f_b_mps2, w_ib_b_radps) -> None:
        """One slave IMU sample at t_s (s): specific force f_b_mps2 (m/s^2) and angular rate
        w_ib_b_radps (rad/s), body axes (x forward, y right, z down). A refused sample
        (InputError: a stamp not finite, out of order or far off, a value not finite or out
        of aligner.core.validate's range) changes nothing."""
        t = float(t_s)
        if self._finished:
            raise ValueError(f"{self.method}: finished; reset() to start again")
        f, w = _vec3("f_b_mps2", f_b_mps2), _vec3("w_ib_b_radps", w_ib_b_radps)
        with self._refusing("slave", t):
            self._check_time("slave", t, self._last_slave_t, self._last_master_t)
            validate.check_imu_sample(self._stream("slave"), t, f, w)
        self._slave.append((t, f, w))
        self._last_slave_t = t
        self._drain()

    def push_master(self, t_s: float, rpy_rad, v_ned_mps, lat_rad: float, lon_rad: float, h_m: float) -> None:
        """The master's navigation solution at t_s (s): roll, pitch, yaw (rad, ZYX), NED
        velocity (m/s), geodetic latitude and longitude (rad), height (m, WGS-84). Refused
        as push_slave refuses (a latitude at a pole too)."""
        t = float(t_s)
        if self._finished:
            raise ValueError(f"{self.method}: finished; reset() to start again")
        rpy, v = _vec3("rpy_rad", rpy_rad), _vec3("v_ned_mps", v_ned_mps)
        with self._refusing("master", t):
            self._check_time("master", t, self._last_master_t, self._last_slave_t)
            validate.check_nav_sample(self._stream("master"), t, rpy, v, float(lat_rad), float(lon_rad), float(h_m))
        self._master.append((t, rpy, v, float(lat_rad), float(lon_rad), float(h_m)))
        self._last_master_t = t
        self._drain()

    @contextlib.contextmanager
    def _refusing(self, which: str, t: float):
        """Counts a refused sample and keeps its time: the other stream's sample of that
        epoch is then dropped without a word (the pair of a refused sample is dropped)."""
        try:
            yield
        except InputError as exc:
            self.refused[which] += 1
            if exc.column == "t_s" and "out of order" not in exc.detail:
                self._lost[which] += 1           # a corrupt stamp: its epoch is not known
            elif math.isfinite(t):
                self._refused_t[which].append(t)
            raise

    def _drain(self) -> None:
        while self._slave and self._master:
            s, m = self._slave[0], self._master[0]
            if s[0] == m[0]:
                self._slave.popleft()
                self._master.popleft()
                self._step(s, m)
            elif m[0] < s[0] and (m[0] in self._refused_t["slave"] or self._lost["slave"]):
                self._master.popleft()           # the pair of a refused slave sample
                if m[0] not in self._refused_t["slave"]:
                    self._lost["slave"] -= 1
            elif s[0] < m[0] and (s[0] in self._refused_t["master"] or self._lost["master"]):
                self._slave.popleft()            # the pair of a refused master solution
                if s[0] not in self._refused_t["master"]:
                    self._lost["master"] -= 1
            elif m[0] < s[0]:
                self._master.popleft()
                raise InputError(self._stream("master"), "t_s", None, "no slave sample at its time (the master is "
                                 "needed at the slave's epochs; resample it upstream): refused", kind="field",
                                 t_s=m[0])
            else:
                self._slave.popleft()
                raise InputError(self._stream("slave"), "t_s", None, "no master solution at its time (the master's "
                                 f"next one is at t = {m[0]!r} s): refused", kind="field", t_s=s[0])

    def _step(self, s, m) -> None:
        dt = s[0] - self._last_t
        if self._n and dt < MIN_STEP_S:
            raise InputError(self._stream("slave"), "t_s", None, f"time step {dt:.3g} s is shorter than "
                             f"{MIN_STEP_S:g} s (IMU rates up to 1 MHz): refused", kind="field", t_s=s[0])
        if self._n and dt > self.gap_s():
            self._restart(s[0])
        if self.backend == "python":
            self._records.append((s, m))
        else:
            self._c_step(s, m)
        self._n += 1
        self._last_t = s[0]

    def _restart(self, t_next: float) -> None:
        """A gap: the segment so far is finished (its final estimate kept, unless it is
        shorter than the batch's shortest segment) and the next epoch starts a new one,
        the slave INS from the master again; estimate() combines the segments."""
        from .records.gaps import MIN_SEGMENT_SAMPLES

        e = self._segment_final()
        if e is not None and self._n >= MIN_SEGMENT_SAMPLES:
            self._segments.append((replace(e, epoch=e.epoch + self._epoch0), self._prior_sigma()))
        self.gaps.append((self._last_t, t_next))
        self._epoch0 += self._n
        self._n = 0
        self._records = []
        self._reset_engine()

    def _segment_final(self) -> OnlineEstimate | None:
        """The current segment's estimate at its end (what finish() gives)."""
        if self.backend == "c":
            if self._n:
                self._guarded(self._c_finish)
            return self._guarded(self._segment_estimate)
        self._finished = True
        try:
            return self._guarded(self._segment_estimate)
        finally:
            self._finished = False

    def _prior_sigma(self) -> np.ndarray | None:
        """The one-sigma prior of the estimated states (a filter's), for the segments'
        information (posterior minus prior), else None."""
        return None

    def _guarded(self, fn):
        """fn() with a numerical breakdown (a bare ValueError, LinAlgError, a domain error)
        turned into EstimationError naming the method: never a bare traceback."""
        try:
            return fn()
        except (InputError, EstimationError):
            raise
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise EstimationError(self.method, [f"{self.method} streams"], f"{type(exc).__name__}: {exc}",
                                  "samples that pass the checks but drive the slave INS away from the master "
                                  "(a wrong axis, unit or sign in one stream); reset() and check the streams") from None

    def estimate(self) -> OnlineEstimate | None:
        """The latest estimate: the current segment's, combined with the earlier segments'
        (information-weighted, as aligner.estimators.segments.combine weighs the batch's
        segments) after a gap; None before the first."""
        e = self._guarded(self._segment_estimate)
        if e is not None and self._epoch0:
            e = replace(e, epoch=e.epoch + self._epoch0)
        if not self._segments:
            return e
        parts = self._segments + ([(e, self._prior_sigma())] if e is not None else [])
        return _combine(parts)

    def _segment_estimate(self) -> OnlineEstimate | None:
        raise NotImplementedError

    def finish(self) -> OnlineEstimate | None:
        """End of the record: estimates the last epoch(s); no sample is taken afterwards.
        A numerical breakdown raises EstimationError (never a bare ValueError)."""
        if self._finished:
            raise ValueError(f"{self.method}: already finished")
        if self.backend == "c" and self._n:
            self._guarded(self._c_finish)
        self._finished = True
        return self.estimate()

    # python backend: the buffered record as data objects
    def _record(self):
        t = np.array([s[0] for s, _ in self._records])
        f = np.array([s[1] for s, _ in self._records])
        w = np.array([s[2] for s, _ in self._records])
        nav = NavSolution(t, np.array([m[1] for _, m in self._records]), np.array([m[2] for _, m in self._records]),
                          np.array([m[3] for _, m in self._records]), np.array([m[4] for _, m in self._records]),
                          np.array([m[5] for _, m in self._records]))
        slave = ImuData(t, f, w, self.imu_samples)
        slave.source = f"online {self.method}"
        return MasterData(nav), slave

    def _raise_c(self, rc: int, s) -> None:
        """The C runtime's refusal of the pair at s's time: InputError for bad input (the
        codes of c/aligner_ins.h that concern a sample: not finite, time, step, pole,
        range), EstimationError for a breakdown (a diverged slave INS, a numerical one)."""
        text = f"refused by the C runtime: {error_message(rc)}"
        if rc in C_INPUT_CODES:
            raise InputError(self._stream("slave"), None, None, text, t_s=s[0])
        raise EstimationError(self.method, [f"{self.method} streams"], f"at t = {s[0]!r} s {text}",
                              "samples that pass the checks but drive the slave INS away from the master (a wrong "
                              "axis, unit or sign in one stream); reset() and check the streams")

    @staticmethod
    def _structs(s, m):
        return Imu(s[0], D3(*s[1]), D3(*s[2])), Nav(m[0], D3(*m[1]), D3(*m[2]), m[3], m[4], m[5])


class Differential(_Online):
    """The differential method online (aligner.estimators.differential; the C runtime
    c/aligner_runtime.c). settings: DifferentialSettings fields (a dict or the
    dataclass; differentiator "central", solve "nonlinear" or "linear", the feedback
    interval at least 3 samples, ins "streaming": left out of a dict it is); rate_hz: the slave IMU's nominal rate (the noise
    density's cluster length and the feedback check use it); imu_samples: what a slave
    sample means; backend: "c", "python" or None (C when available)."""

    method = "online differential"

    def __init__(self, settings=None, *, rate_hz: float, imu_samples: str = INSTANT, backend: str | None = None):
        from .estimators.differential import DifferentialSettings

        # ins left out: the streaming INS, as aligner.estimate(..., backend="c") takes it
        s = DifferentialSettings.of(settings, ins="streaming")
        if s.ins != "streaming":
            refuse(f"ins={s.ins!r}", "to the online differential method (it runs the streaming, causal INS; give "
                   "ins='streaming', or leave it out)")
        if s.differentiator != "central" or s.solve == "rootfinder":
            refuse(f"differentiator={s.differentiator!r}" if s.differentiator != "central" else "solve='rootfinder'",
                   "to the online differential method (it differentiates by central differences and solves in "
                   "closed form: differentiator='central', solve='nonlinear' or 'linear')")
        if s.feedback_interval_s is not None and s.feedback_interval_s * rate_hz < 3 * (1 - 1e-9):
            raise ValueError(f"feedback_interval_s = {s.feedback_interval_s:g} s is shorter than 3 IMU steps")
        self.settings = s
        super().__init__(rate_hz, imu_samples, backend)

    def _reset_engine(self) -> None:
        self._rt: ctypes.Array[ctypes.c_char] | None = None
        self._emitted: list = []            # (epoch, t, y (6,), raw (6,), memory s)
        self._tracker = _SigmaTracker(self.settings, 1.0 / self.rate_hz)
        self._tracked = 0                   # rows the tracker has seen

    def _c_step(self, s, m) -> None:
        lib = library()
        imu, nav = self._structs(s, m)
        if self._rt is None:
            st = self.settings
            cfg = c_backend.make_config(st.lowpass_tau_s, st.lowpass_growth, st.lowpass_init, st.misalignment_order,
                                        st.solve, self.imu_samples, st.feedback_interval_s, filter=st.filter)
            buf = ctypes.create_string_buffer(lib.aligner_runtime_state_size())
            rc = lib.aligner_runtime_init(buf, ctypes.byref(cfg), ctypes.byref(nav))
            if rc != 0:
                self._raise_c(rc, s)
            self._rt = buf
        rc = lib.aligner_runtime_step(self._rt, ctypes.byref(imu), ctypes.byref(nav))
        if rc < 0:
            if self._n == 0:
                self._rt = None
            self._raise_c(rc, s)
        self._collect(rc)

    def _collect(self, count: int) -> None:
        lib = library()
        e = Estimate()
        for back in range(count - 1, -1, -1):
            lib.aligner_runtime_read(self._rt, back, ctypes.byref(e))
            self._emitted.append((e.epoch, e.t_s, np.r_[e.bias_acc_mps2[:], e.bias_gyro_radps[:]],
                                  np.r_[e.raw_acc_mps2[:], e.raw_gyro_radps[:]], e.tau_s))

    def _c_finish(self) -> None:
        rc = library().aligner_runtime_finish(self._rt)
        if rc < 0:
            raise ValueError(f"{self.method}: finish: {error_message(rc)}")
        self._collect(rc)

    def _segment_estimate(self) -> OnlineEstimate | None:
        """The latest estimate (None before the first: the differential method needs 3 epochs)."""
        if self.backend == "python":
            rows = self._python_rows()
        else:
            rows = self._emitted
        if not rows:
            return None
        return self._with_sigma(rows)

    def _python_rows(self):
        from .estimators.differential import minimum_duration_s, run

        n = len(self._records)
        s = self.settings
        if n < 3 or self._records[-1][0][0] - self._records[0][0][0] < minimum_duration_s(s, 1.0 / self.rate_hz)[0]:
            return []                  # the batch method needs its shortest record
        master, slave = self._record()
        out = run(master, slave, replace(s, ins="streaming"))
        last = n - 1 if self._finished else n - 2
        raw = np.hstack([out.raw_acc_mps2, out.raw_gyro_radps])
        y = np.hstack([out.acc_mps2, out.gyro_radps])
        return [(k, out.t_s[k], y[k], raw[k], out.tau_s[k]) for k in range(last + 1)]

    def _with_sigma(self, rows) -> OnlineEstimate:
        """The latest row with its sigma (_SigmaTracker), O(1) per new row for the C backend."""
        if self.backend == "python":
            tracker = _SigmaTracker(self.settings, 1.0 / self.rate_hz)
            for r in rows:
                tracker.add(r[1], r[2], r[3], r[4])
        else:
            tracker = self._tracker
            for r in rows[self._tracked:]:
                tracker.add(r[1], r[2], r[3], r[4])
            del rows[:-1]                   # the tracker holds what the sigma needs: memory stays bounded
            self._tracked = 1
        k, tk, y = rows[-1][0], rows[-1][1], rows[-1][2]
        sig = tracker.sigma(y, rows[-1][4])
        return OnlineEstimate(epoch=int(k), t_s=float(tk), bias_acc_mps2=y[:3].copy(),
                              bias_gyro_radps=y[3:].copy(), sigma_bias_acc_mps2=sig[:3],
                              sigma_bias_gyro_radps=sig[3:], misalignment_rad=None, sigma_misalignment_rad=None,
                              lever_arm_m=None, sigma_lever_arm_m=None, backend=self.backend)


class _SigmaTracker:
    """The differential method's sigma (aligner.estimators.differential: noise_density and
    filtered_sigma), as running sums over the estimates so far: the Allan variance of the
    per-epoch estimates at the method's cluster length, corrected for their correlation
    (estimates_density: aligner.diagnostics.consistency.allan_correction, its autocovariances from
    running lagged products, shifted by the first estimate so that large biases do not
    cancel digits); for filter "mean", density /
    sqrt(window) with the window the estimator reports (its memory); for "lowpass", the
    filter's gain recursion g_k = a_k^2 g_{k-1} + (1 - a_k)^2 / dt_k (the variance is
    density^2 g_k) and the zero start's lag |y| P / (1 - P), P = prod a_k."""

    def __init__(self, settings, step_s: float):
        from .estimators.differential import NOISE_CLUSTER_S

        self.s = settings
        self.h = step_s
        self.m = max(int(round(NOISE_CLUSTER_S / step_s)), 1)
        self.pending: tuple | None = None  # the first row waits for the second (dt_0 = t_1 - t_0)
        self.t0 = self.t_prev = None
        self.g = 0.0
        self.log_p = 0.0
        self.block = np.zeros(6)
        self.in_block = 0
        self.prev_mean: np.ndarray | None = None
        self.sumsq = np.zeros(6)
        self.n_diff = 0
        self.n = 0
        # allan_correction's autocovariances, lags 1..3 q: sums of z_i z_{i+k}, z = raw - raw_0,
        # the sum of z, the first and the latest 3 q values of z
        self.lags = 3 * CORRELATION_LAGS
        self.ref: np.ndarray | None = None
        self.prod = np.zeros((self.lags, 6))
        self.total = np.zeros(6)
        self.head: list = []
        self.tail = np.zeros((self.lags, 6))    # tail[-1] the latest

    def add(self, t, y, raw, memory_s: float = 0.0) -> None:
        if self.n == 0 and self.pending is None:
            self.pending = (t, raw)
            return
        if self.pending is not None:
            t0, raw0 = self.pending
            self.pending = None
            self.t0, self.t_prev = t0, t0 - (t - t0)
            if self.s.lowpass_init != "zero":
                self.g = 1.0 / (t - t0)
            self._row(t0, raw0)
        self._row(t, raw)

    def _row(self, t, raw) -> None:
        dt = t - self.t_prev
        if self.s.filter == "lowpass":       # the mean's sigma needs only its window (sigma())
            tau = max(self.s.lowpass_tau_s, self.s.lowpass_growth * (t - self.t0))
            a = math.exp(-dt / tau)
            self.g = a * a * self.g + (1 - a) ** 2 / dt
            self.log_p += math.log(a)
        self.t_prev = t
        if self.ref is None:
            self.ref = np.array(raw, dtype=float)
        z = np.asarray(raw, dtype=float) - self.ref
        k = min(self.n, self.lags)
        if k:                               # z_new times the previous 1..k values
            self.prod[:k] += z[None, :] * self.tail[::-1][:k]
        self.tail = np.roll(self.tail, -1, axis=0)
        self.tail[-1] = z
        if len(self.head) < self.lags:
            self.head.append(z)
        self.total += z
        self.n += 1
        self.block += raw
        self.in_block += 1
        if self.in_block == self.m:
            mean = self.block / self.m
            if self.prev_mean is not None:
                self.sumsq += (mean - self.prev_mean) ** 2
                self.n_diff += 1
            self.prev_mean = mean
            self.block = np.zeros(6)
            self.in_block = 0

    def sigma(self, y, memory_s: float = 0.0) -> np.ndarray:
        if self.n_diff < 2:                 # fewer than 3 clusters: no density yet
            return np.full(6, np.nan)
        dens2 = 0.5 * self.sumsq / self.n_diff * self.m * self.h * self._correction()
        if self.s.filter == "mean":
            return np.sqrt(dens2 / (memory_s if memory_s > 0 else self.h))
        var = dens2 * self.g
        if self.s.lowpass_init == "zero":
            p = math.exp(self.log_p)
            var = var + (np.abs(y) * p / max(1 - p, 1e-300)) ** 2
        return np.sqrt(var)


    def _correction(self) -> np.ndarray:
        """allan_correction (aligner.diagnostics.consistency) of the estimates so far, from the sums."""
        q, n, m = CORRELATION_LAGS, self.n, self.m
        nb = self.n_diff + 1
        if n < 4 or nb < 3 or m <= q or n <= 4 * q:
            return np.ones(6)
        mu = self.total / n
        head = np.cumsum(np.array(self.head), axis=0)             # sums of the first k values
        tail = np.cumsum(self.tail[::-1], axis=0)                 # sums of the last k values
        k = np.arange(1, self.lags + 1)[:, None]
        # sum_{i < n-k} (z_i - mu)(z_{i+k} - mu) = prod_k - mu (A_k + B_k) + (n - k) mu^2
        a_k = self.total - tail
        b_k = self.total - head
        g = (self.prod - mu * (a_k + b_k) + (n - k) * mu ** 2) / (n - k)
        base = g[q:].mean(axis=0)
        s = np.sum(k[:q] * (g[:q] - base), axis=0)
        return correction_factor(0.5 * self.sumsq / self.n_diff * m, s, m)


class Kalman(_Online):
    """The Kalman filter online (aligner.estimators.kalman; the C runtime c/aligner_kf.c), one pass
    (passes must be 1, or None where the batch filter's automatic choice is one pass).
    settings: KalmanSettings fields (a dict or the dataclass), the master's errors
    (sigma_velocity_mps, sigma_attitude_rad, sigma_position_m) among them; rate_hz: the slave IMU's nominal rate (the update and feedback strides
    and the grade's noise per sample come from it, as from the median step in the batch
    method); imu_samples: what a slave sample means; backend: "c", "python" or None."""

    method = "online kalman"

    def __init__(self, settings=None, *, rate_hz: float, imu_samples: str = INSTANT, backend: str | None = None):
        from .core.settings import KalmanSettings

        s = KalmanSettings.of(settings)
        if s.passes not in (None, 1):
            refuse(f"passes={s.passes}", "to the online Kalman filter (it makes one pass over the data, passes=1)")
        if s.ins == "batch":
            refuse("ins='batch'", "to the online Kalman filter (it runs the streaming, causal INS; the batch INS "
                   "needs the whole record)")
        from .estimators.kalman.noise import MEASUREMENT_NOISE_NAMES, NO_GRADE_NEEDS

        missing = [k for k in NO_GRADE_NEEDS if getattr(s, k) is None]
        if s.grade is None and missing:
            raise ValueError("the online Kalman filter needs the slave's noise and bias prior before the first "
                             f"sample: give its grade, or {', '.join(missing)} (the batch method measures them "
                             "from the record)")
        missing = [k for k in MEASUREMENT_NOISE_NAMES if getattr(s, k) is None]
        if missing:
            raise ValueError("the online Kalman filter needs the master's errors before the first sample (the "
                             "measurement noise and the transfer's initial error): give "
                             f"{', '.join(missing)} (the batch method measures them from the record; "
                             "aligner.estimate(..., method='kalman') on a recorded stretch reports what it "
                             "measured in result.settings)")
        self.settings = s
        super().__init__(rate_hz, imu_samples, backend)
        self._refuse_two_passes()

    def _refuse_two_passes(self) -> None:
        """passes=None: the batch filter's automatic choice (aligner.estimators.kalman.filter.automatic_passes,
        with the first feedback one feedback interval in) must be one pass; where it is
        two, the online filter (one pass) would not give the batch's answer: refused."""
        from .estimators.kalman.filter import automatic_passes, filter_constants

        s = self.settings
        if s.passes is not None:
            return
        fc = filter_constants(s, 1.0 / self.rate_hz, 0.0, 0.0)     # the gyro prior and strides only
        first_s = fc.feedback_stride / self.rate_hz if fc.feedback_stride else math.inf
        sig_bg = fc.prior_full[B_G]
        if automatic_passes(s, sig_bg, first_s) > 1:
            why = ("feedforward mode" if s.mode == "feedforward" else
                   "the misalignment or an axis matrix estimated" if automatic_passes(s, [0.0], 0.0) > 1 else
                   f"the prior gyro bias sigma {float(np.max(sig_bg)):.3g} rad/s over the {first_s:g} s before "
                   "the first feedback")
            raise ValueError(f"passes=None: the batch Kalman filter makes 2 passes with these settings ({why}); "
                             "the online filter makes one: give passes=1 (the batch with passes=1 gives the "
                             "online filter's answer)")

    def _reset_engine(self) -> None:
        self._kf: ctypes.Array[ctypes.c_char] | None = None
        self._latest: tuple | None = None
        self._fc = None

    def _constants(self, m):
        from .estimators.kalman.filter import filter_constants

        if self._fc is None:
            self._fc = filter_constants(self.settings, 1.0 / self.rate_hz, m[3], m[5])
        return self._fc

    def _c_step(self, s, m) -> None:
        lib = library()
        imu, nav = self._structs(s, m)
        if self._kf is None:
            fc = self._constants(m)
            # updates by time (every stride / rate_hz s from the segment's first epoch), as the
            # batch filter schedules them on a record with drop-outs: by index, a record
            # missing samples updated at uneven times and ended many sigma off
            cfg = make_config(self.settings, self.imu_samples, fc.stride, fc.feedback_stride, fc.q_psd, fc.prior_full,
                              self.settings.measurement_list(), measurement_interval_s=fc.stride / self.rate_hz)
            buf = ctypes.create_string_buffer(lib.aligner_kf_state_size())
            rc = lib.aligner_kf_init(buf, ctypes.byref(cfg), ctypes.byref(nav))
            if rc != 0:
                self._fc = None
                self._raise_c(rc, s)
            self._kf = buf
            self._read()
        rc = lib.aligner_kf_step(self._kf, ctypes.byref(imu), ctypes.byref(nav))
        if rc < 0:
            if self._n == 0:
                self._kf, self._fc = None, None
            self._raise_c(rc, s)
        if rc > 0:
            self._read()

    def _read(self) -> None:
        e = KfEstimate()
        library().aligner_kf_read(self._kf, ctypes.byref(e))
        self._latest = (e.epoch, e.t_s, np.array(e.x[:]), np.array(e.sigma[:]))

    def _c_finish(self) -> None:
        rc = library().aligner_kf_finish(self._kf)
        if rc < 0:
            raise ValueError(f"{self.method}: finish: {error_message(rc)}")
        if rc > 0:
            self._read()

    def _prior_sigma(self) -> np.ndarray | None:
        return None if self._fc is None else np.asarray(self._fc.prior_full, dtype=float)

    def _segment_estimate(self) -> OnlineEstimate | None:
        """The latest estimate: the prior after the first epoch, then each update's."""
        row = self._python_row() if self.backend == "python" else self._latest
        if row is None:
            return None

        k, t, x, sig = row
        has_mu, has_r = bool(self.settings.estimate_misalignment), bool(self.settings.estimate_lever_arm)
        return OnlineEstimate(epoch=int(k), t_s=float(t), bias_acc_mps2=x[S.B_A].copy(),
                              bias_gyro_radps=x[S.B_G].copy(), sigma_bias_acc_mps2=sig[S.B_A].copy(),
                              sigma_bias_gyro_radps=sig[S.B_G].copy(),
                              misalignment_rad=x[S.MU].copy() if has_mu else None,
                              sigma_misalignment_rad=sig[S.MU].copy() if has_mu else None,
                              lever_arm_m=x[S.LEVER].copy() if has_r else None,
                              sigma_lever_arm_m=sig[S.LEVER].copy() if has_r else None, backend=self.backend)

    def _python_row(self):
        """The Python filter (streaming INS, one pass) over the record so far; its latest
        row the C filter would have produced by now."""
        from .estimators.kalman.filter import measurement_epochs, run
        from .estimators.kalman.model import state_index

        n = len(self._records)
        if n == 0:
            return None
        m0 = self._records[0][1]
        fc = self._constants(m0)
        s = replace(self.settings, ins="streaming", passes=1, backend="python")
        if n < fc.stride + 1:          # no update yet: the prior
            keep = state_index(s)
            x = np.zeros(S.N_STATE)
            sig = np.full(S.N_STATE, np.nan)
            sig[keep] = fc.prior_full[keep]
            return (0, m0[0], x, sig)
        master, slave = self._record()
        # the C filter's schedule (by time, from the segment's first epoch) and constants
        # (made for 1 / rate_hz) here
        out = run(master, slave, s, schedule="time", step_s=1.0 / self.rate_hz)
        meas, _ = measurement_epochs(slave.t_s, fc.stride, 1.0 / self.rate_hz)
        updates = np.flatnonzero(meas)
        rows_epochs = np.r_[0, updates][:len(out.t_s)]
        j = len(out.t_s) - 1
        every = fc.feedback_stride // fc.stride if fc.feedback_stride else 0
        last_is_feedback = bool(every) and updates.size > 0 and updates[-1] == n - 1 and updates.size % every == 0
        deferred = (self.imu_samples == MEAN_PREV and s.estimate_lever_arm and not self._finished
                    and rows_epochs[j] == n - 1 and not last_is_feedback)
        if deferred:
            j -= 1
        x = np.zeros(S.N_STATE)
        sig = np.full(S.N_STATE, np.nan)
        x[S.B_A], x[S.B_G] = out.bias_acc_mps2[j], out.bias_gyro_radps[j]
        sig[S.B_A], sig[S.B_G] = out.sigma_bias_acc_mps2[j], out.sigma_bias_gyro_radps[j]
        if out.misalignment_rad is not None:
            x[S.MU], sig[S.MU] = out.misalignment_rad[j], out.sigma_misalignment_rad[j]
        if out.lever_arm_m is not None:
            x[S.LEVER], sig[S.LEVER] = out.lever_arm_m[j], out.sigma_lever_arm_m[j]
        return (int(rows_epochs[j]), float(out.t_s[j]), x, sig)
