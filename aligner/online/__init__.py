"""Online (sample-by-sample) transfer alignment: the differential method and the Kalman
filter fed one master solution and one slave IMU sample at a time, for live use (a ROS 2
node, a companion computer, a test stand). docs/online.md has the contract and a ROS 2
example.

    est = aligner.online.Kalman({"grade": "consumer", "passes": 1, "sigma_velocity_mps": 0.02,
                                 "sigma_attitude_rad": 1e-4, "sigma_position_m": 1.0}, rate_hz=100.0)
    est.push_master(t, rpy_rad, v_ned_mps, lat_rad, lon_rad, h_m)   # the master INS's solution
    est.push_slave(t, f_b_mps2, w_ib_b_radps)                       # the slave IMU
    refused = est.push_slave_many(t_s, f_b_mps2, w_ib_b_radps)      # or arrays of samples in one call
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
  where it relinearises; the IMU step: 1 / rate_hz for the median step); docs/online.md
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
import itertools
import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from ..core import validate
from ..core.columns import IMU_ACCEL, IMU_GYRO, INSTANT, MASTER_ATTITUDE, MASTER_POSITION, MASTER_VELOCITY, MEAN_PREV
from ..core.data import ImuData, MasterData, NavSolution
from ..core.earth import POLE_MARGIN_RAD
from ..core.errors import EstimationError, InputError, refuse
from ..generated import kalman_state as S
from ..generated.kalman_state import B_G
from ..runtime import c_backend
from ..runtime.c_backend import SAMPLES, require_wgs84
from ..runtime.c_kalman import D3, IMU_ROW, NAV_ROW, Estimate, Imu, KfEstimate, Nav, error_message, library, make_config
from .samples import IMU_BOUNDS, NAV_BOUNDS, OnlineEstimate, combine, sample_rows, vec3, within
from .sigma import SigmaTracker

__all__ = ["Differential", "Kalman", "OnlineEstimate"]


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
def _c_available() -> bool:
    try:
        from ..runtime import c_kalman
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
        self._gap_s: float | None = None
        self.rate_hz = float(rate_hz)
        self.imu_samples = imu_samples
        self.backend = backend
        self.reset()

    # ---------------------------------------------------------------- the streams

    def reset(self) -> None:
        """Forget everything: the next matched pair of samples starts a new alignment."""
        self._slave: deque = deque()
        self._master: deque = deque()
        self._parked: tuple | None = None   # a batch waiting as an array: (stream, rows)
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
        if self._gap_s is None:
            from ..records.gaps import GAP_STEPS

            self._gap_s = min(max(float(self.settings.max_gap_s), GAP_STEPS / self.rate_hz), MAX_STEP_S)
        return self._gap_s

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
        f, w = vec3("f_b_mps2", f_b_mps2), vec3("w_ib_b_radps", w_ib_b_radps)
        with self._refusing("slave", t):
            self._check_time("slave", t, self._last_slave_t, self._last_master_t)
            if not within(IMU_BOUNDS, f + w):
                validate.check_imu_sample(self._stream("slave"), t, f, w)
        self._unpark()
        self._slave.append((t, *f, *w))       # a row of aligner_imu_t (IMU_ROW)
        self._last_slave_t = t
        self._drain()

    def push_master(self, t_s: float, rpy_rad, v_ned_mps, lat_rad: float, lon_rad: float, h_m: float) -> None:
        """The master's navigation solution at t_s (s): roll, pitch, yaw (rad, ZYX), NED
        velocity (m/s), geodetic latitude and longitude (rad), height (m, WGS-84). Refused
        as push_slave refuses (a latitude at a pole too)."""
        t = float(t_s)
        if self._finished:
            raise ValueError(f"{self.method}: finished; reset() to start again")
        rpy, v = vec3("rpy_rad", rpy_rad), vec3("v_ned_mps", v_ned_mps)
        with self._refusing("master", t):
            self._check_time("master", t, self._last_master_t, self._last_slave_t)
            lat, lon, h = float(lat_rad), float(lon_rad), float(h_m)
            if not (within(NAV_BOUNDS, rpy + v + (lat, lon, h)) and abs(lat) < math.pi / 2 - POLE_MARGIN_RAD):
                validate.check_nav_sample(self._stream("master"), t, rpy, v, lat, lon, h)
        self._unpark()
        self._master.append((t, *rpy, *v, lat, lon, h))   # aligner_nav_t (NAV_ROW)
        self._last_master_t = t
        self._drain()

    # ---------------------------------------------------------------- many samples at once

    def push_slave_many(self, t_s, f_b_mps2, w_ib_b_radps) -> list[InputError]:
        """n slave IMU samples in one call: t_s (n,) s, f_b_mps2 (n, 3) m/s^2, w_ib_b_radps
        (n, 3) rad/s. The same as n push_slave calls in order (the same checks; a refused
        sample changes nothing and the later ones are taken), the epochs they complete
        stepped in one call of the C runtime. Returns the refusals (InputError, in order;
        empty when every sample was taken); a breakdown raises EstimationError."""
        return self._push_many("slave", sample_rows(IMU_ROW, t_s, (f_b_mps2, 3, "f_b_mps2"),
                                                    (w_ib_b_radps, 3, "w_ib_b_radps")))

    def push_master_many(self, t_s, rpy_rad, v_ned_mps, lat_rad, lon_rad, h_m) -> list[InputError]:
        """n master solutions in one call: t_s (n,), rpy_rad (n, 3), v_ned_mps (n, 3),
        lat_rad, lon_rad, h_m (n,); as n push_master calls (push_slave_many)."""
        return self._push_many("master", sample_rows(NAV_ROW, t_s, (rpy_rad, 3, "rpy_rad"), (v_ned_mps, 3, "v_ned_mps"),
                                               (lat_rad, 1, "lat_rad"), (lon_rad, 1, "lon_rad"), (h_m, 1, "h_m")))

    def _push_many(self, which: str, rows: np.ndarray) -> list[InputError]:
        if self._finished:
            raise ValueError(f"{self.method}: finished; reset() to start again")
        if not self._clean(which, rows):     # a sample to refuse: one at a time, push_x's own path
            return self._one_by_one(which, rows)
        if which == "slave":
            self._last_slave_t = float(rows[-1, 0])
        else:
            self._last_master_t = float(rows[-1, 0])
        refusals: list[InputError] = []
        if not self._slave and not self._master:
            # nothing buffered one at a time: the batch waits as an array ("parked"), and
            # the other stream's batch is matched with it array to array
            parked = self._parked
            if parked is None or parked[0] == which:
                self._parked = (which, rows if parked is None else np.concatenate([parked[1], rows]))
                return refusals
            self._parked = None
            other = parked[1]
            k = min(len(other), len(rows))
            same = other[:k, 0] == rows[:k, 0]
            j = k if same.all() else int(np.argmin(same))
            pairs = (rows[:j], other[:j]) if which == "slave" else (other[:j], rows[:j])
            if j == k:                       # the rest of one batch waits for the other stream
                rest = (parked[0], other[j:]) if len(other) > j else (which, rows[j:])
                self._parked = rest if len(rest[1]) else None
                return self._step_many(*pairs)
            refusals = self._step_many(*pairs)
            self._parked = (parked[0], other[j:])
            rows = rows[j:]
        self._unpark()
        (self._slave if which == "slave" else self._master).extend(map(tuple, rows.tolist()))
        while self._slave and self._master:
            k = min(len(self._slave), len(self._master))
            srows = np.array(list(itertools.islice(self._slave, k)))
            mrows = np.array(list(itertools.islice(self._master, k)))
            same = srows[:, 0] == mrows[:, 0]
            j = k if same.all() else int(np.argmin(same))
            if j == 0:                       # the streams differ here: _drain's rules
                try:
                    self._drain()
                except InputError as exc:
                    refusals.append(exc)
                continue
            for _ in range(j):
                self._slave.popleft()
                self._master.popleft()
            refusals.extend(self._step_many(srows[:j], mrows[:j]))
        return refusals

    def _unpark(self) -> None:
        """A parked batch into its stream's buffer (before a sample pushed after it)."""
        if self._parked is not None:
            which, rows = self._parked
            self._parked = None
            (self._slave if which == "slave" else self._master).extend(map(tuple, rows.tolist()))

    def _clean(self, which: str, rows: np.ndarray) -> bool:
        """Whether every row passes push_x's checks (vectorised; False: one at a time)."""
        t = rows[:, 0]
        last, other = ((self._last_slave_t, self._last_master_t) if which == "slave"
                       else (self._last_master_t, self._last_slave_t))
        if not (np.all(np.isfinite(rows)) and t[0] > last and np.all(np.diff(t) > 0)
                and np.all(np.abs(np.diff(t)) <= MAX_STREAM_JUMP_S)):
            return False
        if (math.isfinite(last) and abs(t[0] - last) > MAX_STREAM_JUMP_S) or (
                math.isfinite(other) and np.any(np.abs(t - other) > MAX_STREAM_JUMP_S)):
            return False
        names = (IMU_ACCEL + IMU_GYRO) if which == "slave" else MASTER_ATTITUDE + MASTER_VELOCITY + MASTER_POSITION
        if any(validate.out_of_range(c, rows[:, 1 + i]).any() for i, c in enumerate(names)):
            return False
        return which == "slave" or bool(np.all(np.abs(rows[:, 7]) < math.pi / 2 - POLE_MARGIN_RAD))

    def _one_by_one(self, which: str, rows: np.ndarray) -> list[InputError]:
        refusals = []
        for r in rows.tolist():
            try:
                if which == "slave":
                    self.push_slave(r[0], r[1:4], r[4:7])
                else:
                    self.push_master(r[0], r[1:4], r[4:7], r[7], r[8], r[9])
            except InputError as exc:
                refusals.append(exc)
        return refusals

    def _step_many(self, srows: np.ndarray, mrows: np.ndarray) -> list[InputError]:
        """_step on each matched pair, runs without a gap or a short step in one C call."""
        refusals = []
        i, n = 0, len(srows)
        gap = self.gap_s()
        while i < n:
            dt = np.diff(np.r_[self._last_t, srows[i:, 0]])
            bad = (dt < MIN_STEP_S) | (dt > gap)
            if not self._n:
                bad[0] = False
            j = n if not bad.any() else i + int(np.argmax(bad))
            if j == i or (self.backend == "c" and self._n == 0) or self.backend == "python":
                # a gap, a short step or the segment's first epoch (the C init): _step's own path
                count = 1 if j == i or self.backend == "c" else j - i
                for r in range(i, i + count):
                    try:
                        self._step(tuple(srows[r].tolist()), tuple(mrows[r].tolist()))
                    except InputError as exc:
                        refusals.append(exc)
                i += count
                continue
            stepped, rc = self._c_step_many(srows[i:j], mrows[i:j])
            if stepped:
                self._n += stepped
                self._last_t = float(srows[i + stepped - 1, 0])
            i += stepped
            if rc < 0:                       # the refused pair changed nothing: as _step
                try:
                    self._raise_c(rc, tuple(srows[i].tolist()))
                except InputError as exc:
                    refusals.append(exc)
                i += 1
        return refusals

    def _c_step_many(self, srows: np.ndarray, mrows: np.ndarray) -> tuple[int, int]:
        """The C runtime's step_many on the pairs: (epochs stepped, the refused one's code or 0)."""
        raise NotImplementedError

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
        from ..records.gaps import MIN_SEGMENT_SAMPLES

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
        return combine(parts)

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
        s = np.array([s for s, _ in self._records])
        m = np.array([m for _, m in self._records])
        t = s[:, 0].copy()
        nav = NavSolution(t, m[:, 1:4].copy(), m[:, 4:7].copy(), m[:, 7].copy(), m[:, 8].copy(), m[:, 9].copy())
        slave = ImuData(t, s[:, 1:4].copy(), s[:, 4:7].copy(), self.imu_samples)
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
        return Imu(s[0], D3(*s[1:4]), D3(*s[4:7])), Nav(m[0], D3(*m[1:4]), D3(*m[4:7]), m[7], m[8], m[9])


class Differential(_Online):
    """The differential method online (aligner.estimators.differential; the C runtime
    c/aligner_runtime.c). settings: DifferentialSettings fields (a dict or the
    dataclass; differentiator "central", solve "nonlinear" or "linear", the feedback
    interval at least 3 samples, ins "streaming": left out of a dict it is); rate_hz: the slave IMU's nominal rate (the noise
    density's cluster length and the feedback check use it); imu_samples: what a slave
    sample means; backend: "c", "python" or None (C when available)."""

    method = "online differential"

    def __init__(self, settings=None, *, rate_hz: float, imu_samples: str = INSTANT, backend: str | None = None):
        from ..estimators.differential import DifferentialSettings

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
        self._tracker = SigmaTracker(self.settings, 1.0 / self.rate_hz)
        self._pending: list = []            # (t (k,), raw (k, 6)) of the rows the tracker has not seen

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
            raw = np.array(e.raw_acc_mps2[:] + e.raw_gyro_radps[:])
            self._emitted.append((e.epoch, e.t_s, np.array(e.bias_acc_mps2[:] + e.bias_gyro_radps[:]), raw, e.tau_s))
            self._pending.append((np.array([e.t_s]), raw[None, :]))

    def _c_step_many(self, srows: np.ndarray, mrows: np.ndarray) -> tuple[int, int]:
        k = len(srows)
        out = (Estimate * (2 * k + 1))()
        n_out, rc = ctypes.c_long(0), ctypes.c_int(0)
        srows, mrows = np.ascontiguousarray(srows), np.ascontiguousarray(mrows)
        stepped = library().aligner_runtime_step_many(self._rt, k, srows.ctypes.data, mrows.ctypes.data,
                                                      ctypes.addressof(out), ctypes.byref(n_out), ctypes.byref(rc))
        if n_out.value:                     # what _collect keeps, from all the estimates at once
            a = np.ctypeslib.as_array(out)[:n_out.value]
            y = np.concatenate([a["bias_acc_mps2"], a["bias_gyro_radps"]], axis=1)
            raw = np.concatenate([a["raw_acc_mps2"], a["raw_gyro_radps"]], axis=1)
            self._emitted.append((int(a["epoch"][-1]), float(a["t_s"][-1]), y[-1], raw[-1], float(a["tau_s"][-1])))
            self._pending.append((a["t_s"].copy(), raw))
        return int(stepped), rc.value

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
        from ..estimators.differential import minimum_duration_s, run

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
        """The latest row with its sigma (aligner.online.sigma.SigmaTracker), O(1) per new row for the C backend."""
        if self.backend == "python":
            tracker = SigmaTracker(self.settings, 1.0 / self.rate_hz)
            tracker.add_many([r[1] for r in rows], [r[3] for r in rows])
        else:                               # the rows since the last estimate(), in one go
            tracker = self._tracker
            if self._pending:
                tracker.add_many(np.concatenate([b[0] for b in self._pending]),
                                 np.concatenate([b[1] for b in self._pending]))
                self._pending.clear()
            del rows[:-1]                   # the tracker holds what the sigma needs: memory stays bounded
        k, tk, y = rows[-1][0], rows[-1][1], rows[-1][2]
        sig = tracker.sigma(y, rows[-1][4])
        return OnlineEstimate(epoch=int(k), t_s=float(tk), bias_acc_mps2=y[:3].copy(),
                              bias_gyro_radps=y[3:].copy(), sigma_bias_acc_mps2=sig[:3],
                              sigma_bias_gyro_radps=sig[3:], misalignment_rad=None, sigma_misalignment_rad=None,
                              lever_arm_m=None, sigma_lever_arm_m=None, backend=self.backend)


class Kalman(_Online):
    """The Kalman filter online (aligner.estimators.kalman; the C runtime c/aligner_kf.c), one pass
    (passes must be 1, or None where the batch filter's automatic choice is one pass).
    settings: KalmanSettings fields (a dict or the dataclass), the master's errors
    (sigma_velocity_mps, sigma_attitude_rad, sigma_position_m) among them; rate_hz: the slave IMU's nominal rate (the update and feedback strides
    and the grade's noise per sample come from it, as from the median step in the batch
    method); imu_samples: what a slave sample means; backend: "c", "python" or None."""

    method = "online kalman"

    def __init__(self, settings=None, *, rate_hz: float, imu_samples: str = INSTANT, backend: str | None = None):
        from ..core.settings import KalmanSettings

        s = KalmanSettings.of(settings)
        if s.passes not in (None, 1):
            refuse(f"passes={s.passes}", "to the online Kalman filter (it makes one pass over the data, passes=1)")
        if s.ins == "batch":
            refuse("ins='batch'", "to the online Kalman filter (it runs the streaming, causal INS; the batch INS "
                   "needs the whole record)")
        from ..estimators.kalman.noise import MEASUREMENT_NOISE_NAMES, NO_GRADE_NEEDS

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
        with the first feedback one feedback interval in) must be one pass; where it
        relinearises, the online filter (one pass) would not give the batch's answer: refused."""
        from ..estimators.kalman.filter import automatic_passes, filter_constants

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
            raise ValueError(f"passes=None: the batch Kalman filter relinearises with these settings ({why}: "
                             "two passes or more, until they settle); "
                             "the online filter makes one: give passes=1 (the batch with passes=1 gives the "
                             "online filter's answer)")

    def _reset_engine(self) -> None:
        self._kf: ctypes.Array[ctypes.c_char] | None = None
        self._latest: tuple | None = None
        self._fc = None

    def _constants(self, m):
        from ..estimators.kalman.filter import filter_constants

        if self._fc is None:
            self._fc = filter_constants(self.settings, 1.0 / self.rate_hz, m[7], m[9])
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

    def _c_step_many(self, srows: np.ndarray, mrows: np.ndarray) -> tuple[int, int]:
        n_est, rc = ctypes.c_long(0), ctypes.c_int(0)
        srows, mrows = np.ascontiguousarray(srows), np.ascontiguousarray(mrows)
        stepped = library().aligner_kf_step_many(self._kf, len(srows), srows.ctypes.data, mrows.ctypes.data,
                                                 ctypes.byref(n_est), ctypes.byref(rc))
        if n_est.value:
            self._read()
        return int(stepped), rc.value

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
        from ..estimators.kalman.filter import measurement_epochs, run
        from ..estimators.kalman.model import state_index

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
