"""How a record is made: the record options, the seeded random streams and the plan that generates it in chunks.

Real records (RECORD_OPTIONS, all off by default): a whole-second time origin (Unix or
GPS seconds), jitter on each stream's instants (samples taken and stamped there;
interval means over the jittered intervals), the master at its own rate, dropped single
samples and gaps; what was removed is listed in truth.params.

Plan checks every parameter, draws the slave's constants and the removed samples, and
builds the trajectory before any sample exists; Plan.chunk then generates the master
epochs and slave samples of a stretch of time (the noise, bias instability, jitter and
flexure streams drawn in order, so that chunks give the numbers of one piece).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.columns import IMU_SAMPLES, MEAN_NEXT, MEAN_PREV
from ..core.data import NavSolution, Truth
from ..core.rotations import mounting_dcm
from .sensors import (
    SENSOR_DEFAULTS,
    SENSOR_EXTRAS,
    chol2,
    flexure_transition,
    right_jacobian,
    sample_nodes,
    sample_rates,
    sensor_params,
)
from .trajectory import TRAJECTORY_DEFAULTS, build_trajectory, finite, scenario_terms, trajectory_params

#: every override simulate() accepts (the trajectory's and the slave's).
OVERRIDES = tuple(TRAJECTORY_DEFAULTS) + tuple(SENSOR_DEFAULTS)
#: the further ones, in truth.json only when given (aligner.sim.sensors.SENSOR_EXTRAS)
EXTRA_OVERRIDES = tuple(SENSOR_EXTRAS)

#: how a real record looks (keyword arguments of simulate and simulate_stream), with
#: their defaults (a clean record: uniform, gap-free, both streams on one grid).
RECORD_DEFAULTS = dict(time_origin_s=0.0, master_rate_hz=None, slave_jitter_s=0.0, master_jitter_s=0.0,
                       drop_slave=0, drop_master=0, slave_gaps=(), master_gaps=())
RECORD_OPTIONS = tuple(RECORD_DEFAULTS)
#: the largest time origin accepted, s (year ~5100 in Unix seconds; GPS seconds fit too)
MAX_TIME_ORIGIN_S = 1.0e11
#: jitter draws per seeded block: a sample's jitter depends on its index only, not on
#: the chunks the record is generated in
_JITTER_BLOCK = 65536


def _record_options(rec, rate_hz, n_slave, duration_s):
    """Check the record options (RECORD_DEFAULTS); ValueError naming the bad one."""
    out = dict(RECORD_DEFAULTS)
    out.update(rec)
    origin = finite("time_origin_s", out["time_origin_s"])
    if not (0.0 <= origin <= MAX_TIME_ORIGIN_S and origin.is_integer()):
        raise ValueError(f"time_origin_s must be a whole number of seconds in [0, {MAX_TIME_ORIGIN_S:g}], "
                         f"got {out['time_origin_s']!r}")
    out["time_origin_s"] = origin
    if out["master_rate_hz"] is not None:
        out["master_rate_hz"] = finite("master_rate_hz", out["master_rate_hz"])
        if out["master_rate_hz"] < 1.0:
            raise ValueError(f"master_rate_hz must be >= 1 Hz, got {out['master_rate_hz']}")
    m_rate = rate_hz if out["master_rate_hz"] is None else out["master_rate_hz"]
    for key, rate in (("slave_jitter_s", rate_hz), ("master_jitter_s", m_rate)):
        out[key] = finite(key, out[key])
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
            start, length = finite(f"{key} start_s", start), finite(f"{key} length_s", length)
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


class Plan:
    """Everything simulate decides before generating samples: checked parameters, random
    streams, epochs, removed samples, the trajectory. chunk(k0, k1) generates the slave
    samples k0..k1-1 (nominal indices) and the master epochs over the same time."""

    def __init__(self, scenario, heading_deg, grade, duration_s, rate_hz, seed, imu_samples, piece_s,
                 overrides, gravity="wgs84"):
        record = {k: overrides.pop(k) for k in list(overrides) if k in RECORD_DEFAULTS}
        unknown = set(overrides) - set(OVERRIDES) - set(EXTRA_OVERRIDES)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: "
                             f"{', '.join(OVERRIDES + EXTRA_OVERRIDES + RECORD_OPTIONS)}")
        if imu_samples not in IMU_SAMPLES:
            raise ValueError(f"imu_samples must be one of {IMU_SAMPLES}, got {imu_samples!r}")
        rate_hz = finite("rate_hz", rate_hz)
        if rate_hz < 1.0:
            raise ValueError(f"rate_hz must be >= 1 Hz, got {rate_hz}")
        if duration_s is not None:
            duration_s = finite("duration_s", duration_s)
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

        traj_keys = {k: overrides[k] for k in overrides if k in TRAJECTORY_DEFAULTS}
        sens_keys = {k: overrides[k] for k in overrides if k in SENSOR_DEFAULTS or k in SENSOR_EXTRAS}
        sp = sensor_params(grade, rate_hz, sens_keys, rng_bias, rng_axis)

        step = 1.0 / rate_hz
        p_traj = trajectory_params(traj_keys)
        _, duration_s, _ = scenario_terms(scenario, p_traj, duration_s)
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
        # the bias's history, for truth.json: its sum over the samples kept and its last value,
        # when an override makes the bias wander (a grade's own in-run instability alone keeps
        # the truth file it always had)
        self.wanders = any(k in sens_keys and sens_keys[k] is not None and np.any(np.asarray(sens_keys[k]) != 0)
                           for k in ("gm_sigma_acc_mps2", "gm_sigma_gyro_radps", "rw_acc_mps2_rts",
                                     "rw_gyro_radps_rts", "bias_rw_acc_mps2_rts", "bias_rw_gyro_radps_rts",
                                     "bias_ramp_acc_mps2", "bias_ramp_gyro_radps"))
        self.bias_sum = {"acc": np.zeros(3), "gyro": np.zeros(3)}
        self.bias_last = {"acc": None, "gyro": None}
        self.bias_count = 0
        self.generated_to = 0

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
        ramp_key = f"bias_ramp_{b_key.split('_', 1)[1]}"
        if ramp_key in sp:
            t = np.arange(k0, k0 + n)[:, None] * step
            rw = rw + sp[ramp_key][None, :] * -np.expm1(-t / sp["bias_ramp_tau_s"])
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
        if self.wanders and k0 == self.generated_to and len(t):
            for kind, b in (("acc", bias_acc), ("gyro", bias_gyro)):
                self.bias_sum[kind] = self.bias_sum[kind] + b.sum(axis=0)
                self.bias_last[kind] = b[-1].copy()
            self.bias_count += len(t)
        self.generated_to = max(self.generated_to, k1)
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
        e = np.einsum("kaij,kaj->kai", chol2(qd), self.rng_flex.standard_normal((len(gaps), 3, 2)))
        prev = x0
        for k in range(len(gaps)):
            prev = np.einsum("aij,aj->ai", phi[k], prev) + e[k]
            x[k + start] = prev
        self.flex_t, self.flex_x = float(nodes[-1]), x[-1].copy()
        return x[..., 0], x[..., 1]

    def _flexed(self, t, h):
        """The slave's sensed f, w (N, 3) with the flexure (aligner.sim.sensors), and the
        flexure angle per sample (its value, or its interval mean) (N, 3)."""
        sp = self.sp
        nodes, wts, idx = sample_nodes(t, self.samples, h, self.traj.breakpoints_s + sp["time_offset_s"])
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
        traj_params = dict(TRAJECTORY_DEFAULTS)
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
        if self.wanders and self.generated_to >= self.n_ep and self.bias_count:
            # the wandering bias: its value at the last sample and its mean over the samples
            # (what an estimate's end value and mean are compared with); bias_acc_mps2 and
            # bias_gyro_radps stay the turn-on biases (the value at the first sample)
            for kind, unit in (("acc", "mps2"), ("gyro", "radps")):
                params[f"bias_{kind}_end_{unit}"] = self.bias_last[kind]
                params[f"bias_{kind}_mean_{unit}"] = self.bias_sum[kind] / self.bias_count
            params["bias_history_meaning"] = (
                "bias_*_mps2 / bias_*_radps: the turn-on bias (first sample); bias_*_end_*: the total bias "
                "(turn-on + Gauss-Markov + random walk + ramp) at the last slave sample; bias_*_mean_*: its "
                "mean over the slave samples")
        return Truth(bias_acc_mps2=sp["bias_acc_mps2"].copy(), bias_gyro_radps=sp["bias_gyro_radps"].copy(),
                     params=_jsonable(params))

    def source(self):
        return f"simulate({self.norm if isinstance(self.norm, str) else 'segments'})"
