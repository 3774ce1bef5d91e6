"""Samples that are no calibration data: an IMU at the end of its range, and the record after a crash.

    spans = detect(master, slave, clips={"vehicle_imu_status[0].accel_clipping": (t_s, counts)})
    master, slave = leave_out(master, slave, spans)

Reader-agnostic: :func:`detect` works on aligner.core.data.ImuData / MasterData and, when
a reader has them, the log's clip counters. Each span it finds is a :class:`LeftOut`
(start_s, end_s on the record's t_s, the reason, the samples it holds); :func:`leave_out`
removes their samples, so the estimate uses the rest: a span inside the record is longer
than the default max_gap_s (it is widened by MARGIN_S on each side), so the record is
split there (aligner.records.gaps) and the INS-based methods restart from the master
after it; the crash span runs to the end of the record.

Saturation (on the slave's IMU, and the master's when it carries one):
- range known (accel_range_mps2 / gyro_range_radps given): every sample with |x| on
  an axis at RANGE_FRACTION of the range or beyond;
- range unknown (a CSV or a bag): a plateau: PLATEAU_MIN_SAMPLES or more consecutive
  samples on one axis at that axis's extreme value over the record (its maximum, or its
  minimum, to a relative 1e-6), the extreme at least MIN_ACC_RANGE_MPS2 (2 g, the
  smallest full scale MEMS accelerometers have) or MIN_GYRO_RANGE_RADPS (125 deg/s, the
  gyros'). A sensor that clips reads its full scale again and again; a smooth signal
  does not repeat its extreme three times in a row. An interval-mean topic (PX4's
  sensor_combined) plateaus only when every raw sample in the mean clipped: its clip
  counters tell the rest.
- clip counters: ``clips`` (slave) and ``master_clips`` (master IMU), each a mapping
  {name: (t_s, count)}: t_s (M,) increasing times on the record's t_s (s), count (M,)
  a cumulative clip count (non-decreasing; several axes' counts summed by the reader).
  Where the count grows between t_s[k-1] and t_s[k], the IMU clipped somewhere in that
  interval: the whole interval is left out (its first count, with no earlier one, marks
  [t_s[0], t_s[0]]). A reader whose log has per-sample flags (PX4 sensor_combined
  accelerometer_clipping, a bit per axis) gives their cumulative sum; one whose log has
  cumulative counters (PX4 vehicle_imu_status accel_clipping[i], ArduPilot VIBE
  Clip0..2, IMU EG/EA error counts) gives them as they are, on the record's time base
  (the name is the log's field, e.g. "VIBE.Clip0", and appears in the reason).

Crash (the end of the record only; ``final=False`` for a window that is not the last):
- impact: the last sample with |f| >= IMPACT_MPS2 (6 g), followed either by the end of
  the record within END_S, or by rest until the end from SETTLE_S after it (every slave
  sample |w| < REST_RADPS and ||f| - g| < REST_MPS2, and the master's speed below
  REST_SPEED_MPS where it has epochs);
- flip: the master's tilt (the angle between its body z axis and down, cos = cos(roll)
  cos(pitch)) beyond 90 deg at its last epoch: the vehicle ends on its side or upside
  down; the flip starts at the first epoch of that final run beyond 90 deg.
  Aerobatics in the middle of a record are no crash: only a flip that lasts to the end.
The crash span starts PRE_CRASH_S before the earlier of the two and runs to the end.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..core.data import ImuData, MasterData, NavSolution

G_MPS2 = 9.80665
#: a reading at this fraction of a known full scale, or beyond, is saturated (16-bit
#: converters resolve 3e-5 of full scale: 1e-3 is well above their last bit)
RANGE_FRACTION = 0.999
#: consecutive samples at an axis's extreme that make a plateau
PLATEAU_MIN_SAMPLES = 3
#: relative tolerance of "at the extreme" (a float32 log rounds to 6e-8)
PLATEAU_RTOL = 1e-6
#: smallest full scale a plateau is looked for at, m/s^2 (2 g) and rad/s (125 deg/s)
MIN_ACC_RANGE_MPS2 = 2.0 * G_MPS2
MIN_GYRO_RANGE_RADPS = np.deg2rad(125.0)
#: each saturation span is widened by this on both sides, s (so it is longer than the
#: default max_gap_s 0.1 s, and the record splits there instead of bridging it)
MARGIN_S = 0.1
#: an impact: |f| at least this, m/s^2 (6 g: above a multirotor's or car's manoeuvres)
IMPACT_MPS2 = 6.0 * G_MPS2
#: an impact this close to the end of the record is a sudden end, s
END_S = 1.0
#: rest after an impact is looked for from this long after it, s
SETTLE_S = 1.0
#: at rest: |w| below this (rad/s, 6 deg/s), ||f| - g| below this (m/s^2), master speed below this (m/s)
REST_RADPS = 0.1
REST_MPS2 = 1.0
REST_SPEED_MPS = 1.0
#: the crash span starts this long before the impact or flip, s
PRE_CRASH_S = 0.5

SATURATION = "saturation"
CRASH = "crash"


@dataclass
class LeftOut:
    """One span of the record left out of the estimate.

    start_s, end_s: the span on the record's t_s, s (inclusive); kind: "saturation" or
    "crash"; reason: one sentence in the user's words; samples: slave samples inside.
    """

    start_s: float
    end_s: float
    kind: str
    reason: str
    samples: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _runs(mask: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """[i0, i1) of every run of True at least min_len long."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b - a >= min_len]


def _imu_saturation(imu: ImuData, who: str, accel_range_mps2, gyro_range_radps) -> list[tuple[float, float, str]]:
    t = np.asarray(imu.t_s, dtype=float)
    out = []
    for name, x, rng, floor, unit, scale in (
            ("accelerometer", np.asarray(imu.f_b_mps2, dtype=float), accel_range_mps2, MIN_ACC_RANGE_MPS2, "g",
             1.0 / G_MPS2),
            ("gyro", np.asarray(imu.w_ib_b_radps, dtype=float), gyro_range_radps, MIN_GYRO_RANGE_RADPS, "deg/s",
             float(np.rad2deg(1.0)))):
        for axis in range(3):
            col = x[:, axis]
            if rng is not None:
                runs = _runs(np.abs(col) >= RANGE_FRACTION * float(rng), 1)
                why = f"at its range {float(rng) * scale:.4g} {unit}"
                out += [(t[a], t[b - 1], f"{who} {name} {'xyz'[axis]} {why}") for a, b in runs]
                continue
            for sign in (1.0, -1.0):
                ext = float(np.max(sign * col)) if col.size else 0.0
                if not np.isfinite(ext) or ext < floor:
                    continue
                runs = _runs(sign * col >= ext * (1.0 - PLATEAU_RTOL), PLATEAU_MIN_SAMPLES)
                why = f"on a plateau at {sign * ext * scale:+.4g} {unit} (its extreme, {PLATEAU_MIN_SAMPLES}+ samples in a row)"
                out += [(t[a], t[b - 1], f"{who} {name} {'xyz'[axis]} {why}") for a, b in runs]
    return out


def _clip_spans(clips: Mapping | None, who: str) -> list[tuple[float, float, str]]:
    out = []
    for name, (t_s, count) in (clips or {}).items():
        t = np.asarray(t_s, dtype=float)
        c = np.asarray(count, dtype=float)
        if t.shape != c.shape or t.ndim != 1:
            raise ValueError(f"clip counter {name}: times and counts differ in shape ({t.shape} and {c.shape})")
        if t.size == 0:
            continue
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"clip counter {name}: its times must increase")
        if c[0] > 0:
            out.append((t[0], t[0], f"{who} clip counter {name} at {c[0]:g} at its first sample"))
        for k in np.flatnonzero(np.diff(c) > 0) + 1:
            out.append((t[k - 1], t[k], f"{who} clip counter {name} rose by {c[k] - c[k - 1]:g}"))
    return out


def _tilt_deg(nav: NavSolution) -> np.ndarray:
    r, p = np.asarray(nav.rpy_rad, dtype=float)[:, 0], np.asarray(nav.rpy_rad, dtype=float)[:, 1]
    return np.rad2deg(np.arccos(np.clip(np.cos(r) * np.cos(p), -1.0, 1.0)))


def _crash(master: MasterData | None, slave: ImuData) -> tuple[float, str] | None:
    """(start of the crash, why) or None."""
    t = np.asarray(slave.t_s, dtype=float)
    if t.size < 2:
        return None
    found = []
    fn = np.linalg.norm(np.asarray(slave.f_b_mps2, dtype=float), axis=1)
    hits = np.flatnonzero(fn >= IMPACT_MPS2)
    if hits.size:
        k = int(hits[-1])
        ti = float(t[k])
        if t[-1] - ti <= END_S:
            found.append((ti, f"an impact (|f| {fn[k] / G_MPS2:.3g} g at t = {ti:.3f} s) and the record ends "
                              f"{t[-1] - ti:.3g} s later"))
        else:
            after = t >= ti + SETTLE_S
            wn = np.linalg.norm(np.asarray(slave.w_ib_b_radps, dtype=float)[after], axis=1)
            rest = bool(np.all(wn < REST_RADPS) and np.all(np.abs(fn[after] - G_MPS2) < REST_MPS2))
            if rest and master is not None:
                tm = np.asarray(master.nav.t_s, dtype=float)
                sel = tm >= ti + SETTLE_S
                if np.any(sel):
                    rest = bool(np.all(np.linalg.norm(np.asarray(master.nav.v_ned_mps)[sel], axis=1) < REST_SPEED_MPS))
            if rest:
                found.append((ti, f"an impact (|f| {fn[k] / G_MPS2:.3g} g at t = {ti:.3f} s) and rest until the end"))
    if master is not None and len(master.nav.t_s) >= 1:
        tilt = _tilt_deg(master.nav)
        if tilt[-1] > 90.0:
            upright = np.flatnonzero(tilt <= 90.0)
            j = int(upright[-1]) + 1 if upright.size else 0
            tf = float(master.nav.t_s[j])
            found.append((tf, f"the master's attitude flips beyond 90 deg of tilt at t = {tf:.3f} s and stays "
                              f"there to the end ({tilt[-1]:.0f} deg at the last epoch)"))
    if not found:
        return None
    t0 = min(f[0] for f in found)
    return t0, "crash: " + "; ".join(f[1] for f in sorted(found))


def detect(master: MasterData | None, slave: ImuData, *, clips: Mapping | None = None,
           master_clips: Mapping | None = None, accel_range_mps2: float | None = None,
           gyro_range_radps: float | None = None, final: bool = True) -> list[LeftOut]:
    """The spans of the record to leave out (module docstring: the rules), in time order.

    master: MasterData or None (then only the slave is looked at, and no flip). slave:
    ImuData. clips, master_clips: {name: (t_s, cumulative count)} of the slave's and the
    master IMU's clip counters, or None. accel_range_mps2, gyro_range_radps: the slave's
    full scale (m/s^2, rad/s) when known, else a plateau is looked for. final: whether
    the record ends here (crash rules apply only then). Overlapping spans (after
    widening by MARGIN_S) are merged, their reasons joined.
    """
    t = np.asarray(slave.t_s, dtype=float)
    if t.size == 0:
        return []
    raw = _imu_saturation(slave, "slave", accel_range_mps2, gyro_range_radps) + _clip_spans(clips, "slave")
    if master is not None and master.imu is not None and len(master.imu.t_s):
        raw += _imu_saturation(master.imu, "master", None, None) + _clip_spans(master_clips, "master")
    spans = [(a - MARGIN_S, b + MARGIN_S, SATURATION, why) for a, b, why in raw]
    if final:
        crash = _crash(master, slave)
        if crash is not None:
            spans.append((crash[0] - PRE_CRASH_S, float(t[-1]), CRASH, crash[1]))
    spans.sort()
    merged: list[list] = []
    for a, b, kind, why in spans:
        if merged and a <= merged[-1][1]:
            last = merged[-1]
            last[1] = max(last[1], b)
            last[2] = CRASH if CRASH in (last[2], kind) else kind
            if why not in last[3]:
                last[3].append(why)
        else:
            merged.append([a, b, kind, [why]])
    out = []
    for a, b, kind, whys in merged:
        a, b = max(a, float(t[0])), min(b, float(t[-1])) if kind != CRASH else float(t[-1])
        n = int(np.count_nonzero((t >= a) & (t <= b)))
        reason = "; ".join(whys[:3]) + (f"; and {len(whys) - 3} more" if len(whys) > 3 else "")
        out.append(LeftOut(float(a), float(b), kind, reason, n))
    return out


def _keep_mask(t_s, spans) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    keep = np.ones(t.size, dtype=bool)
    for s in spans:
        keep &= ~((t >= s.start_s) & (t <= s.end_s))
    return keep


def leave_out(master: MasterData, slave: ImuData, spans: list[LeftOut]) -> tuple[MasterData, ImuData]:
    """The record without the spans' samples: every span's slave samples, the master
    IMU's samples in every span, and the master's navigation epochs in a crash span (a
    saturated IMU does not spoil the navigation solution around it). No span: the very
    same objects."""
    if not spans:
        return master, slave
    slave = slave.subset(_keep_mask(slave.t_s, spans))
    if len(slave.t_s) < 2:
        raise ValueError("the samples left after leaving out the saturated and crash spans are fewer than two")
    crash = [s for s in spans if s.kind == CRASH]
    nav = master.nav
    if crash:
        k = _keep_mask(nav.t_s, crash)
        nav = dataclasses.replace(nav, t_s=nav.t_s[k], rpy_rad=nav.rpy_rad[k], v_ned_mps=nav.v_ned_mps[k],
                                  lat_rad=nav.lat_rad[k], lon_rad=nav.lon_rad[k], h_m=nav.h_m[k])
    imu = master.imu
    if imu is not None:
        imu = imu.subset(_keep_mask(imu.t_s, spans))
    return dataclasses.replace(master, nav=nav, imu=imu), slave


def describe(spans: list[LeftOut]) -> str:
    """The spans as one sentence for the user (empty list: "")."""
    if not spans:
        return ""
    parts = [f"{s.start_s:.3f}-{s.end_s:.3f} s ({s.samples} samples; {s.reason})" for s in spans]
    return f"left out {len(spans)} span(s) that are no calibration data: " + "; ".join(parts)
