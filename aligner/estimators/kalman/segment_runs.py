"""The Python Kalman filter's feedback segments run many at a time in one compiled call (c/aligner_kalman_segments.c): the loop of aligner.estimators.kalman.filter.run for what it makes the same way each second, the same bits.

Each one-second segment of the loop makes a dozen numpy and ctypes calls around its
compiled strapdown and model steps (the IMU corrected, the measurements, the feedback),
which cost as much as the arithmetic. Where the run is one the compiled call makes the
same way (:func:`prepare`: instant samples, the batch INS, the compiled model steps, no
misalignment, lever arm, axis matrices or flexure states, the propagation per step, no
bridged sample, velocity and rotation-vector attitude measurements) the filter hands it
the segments from the second on (the first starts from the master's Euler angles, which
the loop turns into its quaternion); a segment the compiled call does not make (one
that would raise, or take another path: an S not positive definite) is left to the
loop, which makes it and hands the next ones back. Where the library cannot be built the
loop makes every segment (the fallback; tests/test_kalman_segment_runs.py holds the two
to the bit).
"""
from __future__ import annotations

import bisect
import ctypes

import numpy as np

from ...core import cbuild, earth, ins, ins_kernel
from ...core.cbuild import address
from ...core.columns import INSTANT
from ...core.data import NavSolution, NavState
from ...runtime.streaming import euler_from_quat
from .blocks import MasterInputs, UpdateMatrices
from .steps import UpdateRows

#: the segments' call, its library's model steps, the batch strapdown it calls and the C
#: runtime's quaternion functions (aligner_ins.c: aligner.runtime.streaming's, the same arithmetic)
SOURCES = ("aligner_kalman_segments.c", "aligner_filter_steps.c", "aligner_kalman.c", "aligner_batch_ins.c",
           "aligner_batch_body.c", "aligner_earth.c", "aligner_midpoints.c", "aligner_ins.c")
NAME = "aligner_kalman_segments"
#: c/aligner_kalman_segments.h ALIGNER_SEGMENTS_*: the measurement parts it forms
PART_CODES = {"velocity": 0, "attitude": 1}
#: ALIGNER_SEGMENTS_MAX_STEPS
MAX_STEPS = 2000
#: the corrections' layout (gyro, acc, misalignment, M_a, M_g) of the state it carries
N_CORR = 21


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    vp, lg, it, db = ctypes.c_void_p, ctypes.c_long, ctypes.c_int, ctypes.c_double
    lib.aligner_kalman_segments_work_doubles.argtypes = [lg, lg]
    lib.aligner_kalman_segments_work_doubles.restype = lg
    args = ([lg, vp, vp, lg] + [vp] * 7 + [lg] + [vp] * 5 + [lg, vp, lg, vp, lg] + [vp] * 6
            + [it, vp, db, db, db, it, db, it] + [vp] * 11 + [lg])
    lib.aligner_kalman_segments.argtypes = args  # type: ignore[assignment]  # c_long, c_int, c_double and c_void_p
    lib.aligner_kalman_segments.restype = lg


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


def _longs(a) -> np.ndarray:
    """a as the C long array the library takes."""
    out = np.ascontiguousarray(a, dtype=np.int64)
    return out.astype(np.int32) if ctypes.sizeof(ctypes.c_long) != 8 else out


class SegmentRuns:
    """The compiled segments of one filter run: the record's arrays and the run's constants
    converted and their addresses taken once; :meth:`run` makes segments from one on."""

    def __init__(self, lib: ctypes.CDLL, t_s, f_b_mps2, w_ib_b_radps, meas_u8, upd, nav: NavSolution, bounds,
                 seg_first, parts, keep, flex_omega_radps, flex_zeta, q_psd, d, r_diag, gravity: str,
                 feedback: bool):
        self.lib = lib
        self.arrays = [np.ascontiguousarray(a, dtype=float) for a in (t_s, f_b_mps2, w_ib_b_radps, nav.rpy_rad,
                                                                       nav.v_ned_mps)]
        self.meas = np.ascontiguousarray(meas_u8, dtype=np.uint8)
        self.upd, self.bounds, self.seg_first = _longs(upd), _longs(bounds), _longs(seg_first)
        self.first_list = [int(u) for u in seg_first]
        self.n_seg = len(bounds) - 1
        self.parts = _longs([PART_CODES[p] for p in parts])
        self.keep = _longs(keep)
        self.model = [np.ascontiguousarray(a, dtype=float) for a in (flex_omega_radps, flex_zeta, q_psd, d, r_diag)]
        self.n, self.m = len(self.keep), len(self.model[-1])
        gauss, block_s, tol_v, tol_p, sweeps = ins.instant_kernel_constants()
        self.gauss = np.ascontiguousarray(gauss, dtype=float)
        self.ins_args = (earth.GRAVITY_MODELS.index(gravity), address(self.gauss), block_s, tol_v, tol_p, sweeps,
                         np.pi / 2 - earth.POLE_MARGIN_RAD)
        self.feedback = bool(feedback)
        longest = int(np.max(np.diff(self.bounds))) + 1 if self.n_seg else 2
        self.work_doubles = int(lib.aligner_kalman_segments_work_doubles(min(longest, MAX_STEPS + 1), self.m))
        self.work = np.empty(max(self.work_doubles, 1))
        self.fixed = (address(self.bounds), address(self.seg_first), len(self.arrays[0]),
                      *(address(a) for a in self.arrays[:3]), address(self.meas), address(self.upd),
                      address(self.arrays[3]), address(self.arrays[4]))
        self.model_at = (len(self.parts), address(self.parts), self.n, address(self.keep),
                         *(address(a) for a in self.model))
        self.t = self.arrays[0]

    def run(self, i0: int, x, p, corr: tuple, q_start, start: NavState, pre: UpdateMatrices, master_in: MasterInputs,
            rows: UpdateRows):
        """Segments i0.. of a pass from the state after segment i0 - 1: x (n,), p (n, n)
        (scaled), corr the five corrections (gyro, acc, mu (3,), M_a, M_g (6,)), q_start
        (w, x, y, z) and start (the next segment's initial attitude and state), the H and
        master inputs from pre and master_in, the rows written into rows. Returns (the
        number made, then x, p, corr, q_start, start after them, the corrections during
        each (made, 21), the feedback epochs' times)."""
        xs, ps = np.array(x, dtype=float), np.array(p, dtype=float, order="C")
        cs = np.concatenate(corr).astype(float)
        qs = np.array(q_start, dtype=float)
        st = np.array([*np.asarray(start.v_ned_mps, dtype=float).tolist(), start.lat_rad, start.lon_rad, start.h_m],
                      dtype=float)
        seg_corr = np.empty((self.n_seg - i0, N_CORR))
        state = (address(xs), address(ps), address(cs), address(qs), address(st), *rows.at(0))
        i = i0
        while i < self.n_seg and self.work_doubles:
            u = self.first_list[i]
            if u >= len(pre.upd):
                break
            lo, hi, h = pre.block(u)
            # the segments whose updates all lie in the block
            j = bisect.bisect_right(self.first_list, hi, lo=i + 1) - 1
            if j <= i:
                break
            k0 = int(self.bounds[i])
            a_dt, a_rpy, a_v, a_lat, a_h = master_in.addresses(k0, int(self.bounds[j]))
            # the segments from i on: the C long arrays' addresses advanced by their own item size
            # (4 bytes where a C long is, as on Windows)
            a_bounds = self.fixed[0] + self.bounds.itemsize * i
            a_first = self.fixed[1] + self.seg_first.itemsize * i
            done = int(self.lib.aligner_kalman_segments(
                j - i, a_bounds, a_first, *self.fixed[2:], k0, a_dt, a_rpy, a_v, a_lat,
                a_h, lo, address(h), *self.model_at, *self.ins_args, int(self.feedback), *state,
                address(seg_corr) + (i - i0) * N_CORR * 8, address(self.work), self.work_doubles))
            if done < 0:
                raise ValueError(f"aligner_kalman_segments refused its arguments ({self.n} states, {self.m} rows)")
            i += done
            if done < j - (i - done):      # stopped before the block's end: that segment is the loop's
                break
        made = i - i0
        b = self.bounds[i0 + 1:i + 1]
        fed = [float(v) for v in self.t[b[b < len(self.t) - 1]]] if self.feedback else []
        start_out = NavState(rpy_rad=np.array(euler_from_quat(tuple(qs.tolist()))), v_ned_mps=st[:3].copy(),
                             lat_rad=float(st[3]), lon_rad=float(st[4]), h_m=float(st[5]))
        corr_out = (cs[0:3].copy(), cs[3:6].copy(), cs[6:9].copy(), cs[9:15].copy(), cs[15:21].copy())
        return made, xs, ps, corr_out, tuple(qs.tolist()), start_out, seg_corr[:made], fed


def prepare(*, compiled: bool, model_steps_ready: bool, streaming: bool, samples: str, per_update: bool,
            bridged_any: bool, keep, parts, attitude_form: str, gravity: str, **arrays) -> SegmentRuns | None:
    """SegmentRuns for a run the compiled segments make as the filter's loop does, else None
    (the loop makes every segment): compiled steps asked for and built (model_steps_ready:
    the loop's ModelSteps, so not the extended model), the batch INS (not streaming) on
    instant samples with its compiled kernel, the propagation per step, no bridged sample,
    no misalignment or lever-arm state (the corrections' rotation then stays the identity,
    and H does not need the corrected rate), velocity and rotation-vector attitude
    measurements only. arrays: SegmentRuns' other arguments."""
    from ...generated.kalman_state import LEVER, MU

    kept = np.asarray(keep)
    if not (compiled and model_steps_ready) or streaming or samples != INSTANT or per_update or bridged_any:
        return None
    if np.any((kept >= MU.start) & (kept < LEVER.stop)) or np.any(kept >= LEVER.stop):
        return None
    if not set(parts) <= set(PART_CODES) or ("attitude" in parts and attitude_form != "rotvec"):
        return None
    if gravity not in earth.GRAVITY_MODELS or ins_kernel.library() is None:
        return None
    lib = library()
    if lib is None:
        return None
    return SegmentRuns(lib, keep=keep, parts=parts, gravity=gravity, **arrays)
