"""The Kalman filter's model: the configuration settings run (the states kept), F and G discretised per IMU step (the flexure blocks exactly), the flexure model, the measurements' z and H, the Joseph update.

The model is derived once in derive/kalman.py (aligner.generated.kalman; the layout of the
39 states and their optional blocks in aligner.generated.kalman_state); the C filter
(c/aligner_kf.c) evaluates the same. The design: docs/methods/kalman.md.
"""
from __future__ import annotations

import math

import numpy as np

from ...core import settings as KS
from ...core.data import ImuData, MasterData, NavSolution
from ...core.earth import radii_m
from ...core.rotations import dcm_from_euler, wrap_pi
from ...core.samples import at_midpoints as _midpoint_imu
from ...core.settings import KalmanSettings
from ...generated import kalman as _gen
from ...generated import kalman_state as S
from ...generated.kalman_state import B_A, B_G, DV, EPS, M_A, M_G, THETA, THETA_DOT
from ...runtime.streaming import quat_from_euler, rotvec_between


def series_discretise(f, g, q_psd, dt_s, third=None) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Qd (M, n, n) of F (M, n, n), G (M, n, w) held constant over steps dt_s (M,),
    w white of PSD q_psd (w,): derive/kalman.py's truncated series, Phi = I + F dt +
    (F dt)^2/2, Qd = Qc dt + (F Qc + Qc F^T) dt^2/2 with Qc = G diag(q) G^T (local error
    O(dt^3)). The C filter (c/aligner_kf_cov.c) evaluates the same series.
    third: None, or (M,) booleans: those steps' Qd with + (F Qc) F^T dt^3/3 after, the
    exact integral's next term (one step over a measurement interval, propagation
    "update": without it that Qd is indefinite where P is tight, the position driven
    through the velocity; with it, dt (I + F dt/2) Qc (I + F dt/2)^T + F Qc F^T dt^3/12)."""
    # formed in place (the same operations in the same order as the expressions in the
    # docstring, so the same bits): the temporaries of a block are large enough that
    # allocating each anew costs more than the arithmetic on them
    dt = np.asarray(dt_s, dtype=float)
    qc = (g * np.asarray(q_psd, dtype=float)) @ np.swapaxes(g, 1, 2)
    fdt = f * dt[:, None, None]
    sq = fdt @ fdt
    sq *= 0.5                                          # (F dt)^2 / 2, exactly
    phi = fdt.copy()
    phi.reshape(len(phi), -1)[:, ::f.shape[-1] + 1] += 1.0     # I + F dt
    phi += sq
    fq = f @ qc
    qd = fq.copy() if third is not None else fq
    qd += np.swapaxes(qd, 1, 2).copy()
    qd *= (dt**2 / 2)[:, None, None]
    qd += qc * dt[:, None, None]
    if third is not None:
        j = np.flatnonzero(third)
        if j.size:
            qd[j] += (fq[j] @ np.swapaxes(f[j], 1, 2)) * (dt[j]**3 / 3)[:, None, None]
    return phi, qd


def extended(s: KalmanSettings) -> bool:
    """True when the settings ask for the axis matrices or the flexure: the bias and
    axis-matrix states are then the raw sensor's additive errors (docs/methods/kalman.md) and
    the IMU correction enters the model (discrete_model, correction=)."""
    return bool(s.estimate_scale_factor or s.estimate_axis_misalignment or (s.flexure == "gauss-markov"))


#: the settings behind each option of the layout (aligner.generated.kalman_state.OPTIONS)
OPTION_SETTINGS = {"MISALIGNMENT": lambda s: s.estimate_misalignment, "LEVER_ARM": lambda s: s.estimate_lever_arm,
                   "SCALE_FACTOR": lambda s: s.estimate_scale_factor,
                   "AXIS_MISALIGNMENT": lambda s: s.estimate_axis_misalignment,
                   "FLEXURE": lambda s: s.flexure == "gauss-markov"}


def configuration(s: KalmanSettings) -> int:
    """The configuration settings s run (aligner.generated.kalman_state: the mask of the
    OPTIONS' bits the settings turn on); the C filter forms the same from its flags."""
    return sum(bit for name, (bit, _, _) in S.OPTIONS.items() if OPTION_SETTINGS[name](s))


def model_inputs(nav: NavSolution, f_b_mps2, w_ib_b_radps, samples: str) -> tuple[np.ndarray, ...]:
    """What discrete_model evaluates F, G at for every step [t_k, t_k+1] of nav's epochs:
    (dt_s (N-1,), the master's attitude halfway along the wrapped Euler difference (N-1, 3),
    velocity (N-1, 3), latitude, height (N-1,) averaged, the IMU's f, w at the midpoints
    (N-1, 3) (aligner.core.samples.at_midpoints))."""
    return master_inputs(nav) + imu_inputs(f_b_mps2, w_ib_b_radps, samples)


def master_inputs(nav: NavSolution, k0: int = 0, k1: int | None = None) -> tuple[np.ndarray, ...]:
    """model_inputs' master part (dt_s, attitude, velocity, latitude, height) of nav's steps
    k0..k1-1 (k1 None: to the last), each entry an elementwise expression of the step's
    two epochs: the same bits formed for many steps at once as for a block's."""
    stop = len(nav.t_s) if k1 is None else k1 + 1
    t = np.asarray(nav.t_s[k0:stop], dtype=float)
    rpy = np.asarray(nav.rpy_rad[k0:stop], dtype=float)
    v, lat, h = nav.v_ned_mps[k0:stop], nav.lat_rad[k0:stop], nav.h_m[k0:stop]
    return (np.diff(t), rpy[:-1] + 0.5 * wrap_pi(rpy[1:] - rpy[:-1]), 0.5 * (v[:-1] + v[1:]),
            0.5 * (lat[:-1] + lat[1:]), 0.5 * (h[:-1] + h[1:]))


def imu_inputs(f_b_mps2, w_ib_b_radps, samples: str) -> tuple[np.ndarray, np.ndarray]:
    """model_inputs' IMU part: f, w at the steps' midpoints (aligner.core.samples.at_midpoints)."""
    return (_midpoint_imu(np.asarray(f_b_mps2, dtype=float), samples),
            _midpoint_imu(np.asarray(w_ib_b_radps, dtype=float), samples))


def interval_ends(update) -> np.ndarray:
    """(I,) the exclusive ends (step indices) of the measurement intervals of a run of steps
    (update (K,) booleans: an update after step j): each interval ends after an update
    step, the steps after the last update form the last one (propagation "update")."""
    upd = np.asarray(update, dtype=bool)
    ends = np.flatnonzero(upd) + 1
    if len(upd) and (not len(ends) or ends[-1] != len(upd)):
        ends = np.r_[ends, len(upd)]
    return ends


def interval_means(values, dt_s, ends) -> np.ndarray:
    """The time-weighted means (I, ...) of per-step values (K, ...) over the intervals
    ending at `ends` (interval_ends), sum(value dt) / sum(dt) in step order; an interval of
    one step takes that step's value itself (as the C filter, c/aligner_kf_interval.c)."""
    v = np.asarray(values, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    starts = np.r_[0, ends[:-1]]
    shape = (-1,) + (1,) * (v.ndim - 1)
    out = np.add.reduceat(v * dt.reshape(shape), starts, axis=0)
    out /= np.add.reduceat(dt, starts).reshape(shape)
    one = (ends - starts) == 1
    out[one] = v[starts[one]]
    return out


def interval_inputs(nav: NavSolution, f_b_mps2, w_ib_b_radps, samples: str, ends):
    """model_inputs' tuple for one step per measurement interval (the steps of nav's epochs
    grouped at `ends`, interval_ends; propagation "update", c/aligner_kf_interval.c): dt_s
    the interval's length, the master's attitude halfway along the wrapped Euler
    difference between its first and last epochs and velocity, latitude, height their
    means there (as a step's midpoint), the IMU's f, w the time-weighted means of the
    steps' midpoint values (interval_means)."""
    t = np.asarray(nav.t_s, dtype=float)
    rpy = np.asarray(nav.rpy_rad, dtype=float)
    # f and w side by side: one pass of sums for both (each column its own sums, the same bits)
    imu = interval_means(np.concatenate([_midpoint_imu(np.asarray(f_b_mps2, dtype=float), samples),
                                         _midpoint_imu(np.asarray(w_ib_b_radps, dtype=float), samples)], axis=1),
                         np.diff(t), ends)
    i0, i1 = np.r_[0, ends[:-1]], np.asarray(ends)
    return (t[i1] - t[i0], rpy[i0] + 0.5 * wrap_pi(rpy[i1] - rpy[i0]), 0.5 * (nav.v_ned_mps[i0] + nav.v_ned_mps[i1]),
            0.5 * (nav.lat_rad[i0] + nav.lat_rad[i1]), 0.5 * (nav.h_m[i0] + nav.h_m[i1]), imu[:, :3], imu[:, 3:])


def third_order(ends) -> np.ndarray:
    """(I,) booleans: the intervals (ending at `ends`) of more than one step, whose Qd takes
    series_discretise's third-order term (an interval of one step is that step's own model)."""
    return np.diff(np.r_[0, ends]) > 1


def discrete_model(nav: NavSolution, f_b_mps2, w_ib_b_radps, samples: str, q_psd, keep,
                   flex: dict, signal=None, correction=None, compiled=None,
                   intervals=None) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Qd (N-1, n, n) over the kept states `keep` (indices in the layout
    aligner.generated.kalman_state) of every step [t_k, t_k+1] of `nav`'s epochs: F, G
    from the generated kalman_jacobians at the step's midpoint (master attitude halfway
    along the wrapped Euler difference, velocity and position averaged, IMU from
    _midpoint_imu: midpoint evaluation makes the step second order, as the series
    itself is), discretised by series_discretise, the flexure blocks (theta_i, theta'_i)
    replaced by their exact discretisation (flexure_discrete). q_psd: the densities of
    the noise layout (N_NOISE); flex: flexure_model().
    correction: None, or (A_a, A_g) (3, 3) the matrices the slave's IMU is corrected by
    (C_sb_hat^T (I + M_hat)^-1, constant over the block; with the axis matrices or the
    flexure, extended()): the columns of the biases' and the axis matrices' additive
    errors b - b_hat, dM (docs/methods/kalman.md) and of the white sensor noise become C A C^T
    times the generated ones (C = C_b^n at the midpoint).
    signal: None, or (f, w) (N, 3) the specific force and rate the columns of the axis
    matrices and the flexure angle (M f, theta x f, M w, theta x w) are evaluated with
    (model_signal: the master's IMU): with the slave's own samples those columns carry
    its white noise, which is the very noise that drives dv and eps, and the filter then
    reads a spurious correlation into M (on S4, whose f_x is ~0, M_a xx ran to 0.07
    with zero truth).
    States not kept are held at zero (their F rows and columns dropped: exact, as they
    are constants or, for the flexure, kept or dropped together; derive/kalman.py).
    compiled: None (numpy: the generated kalman_jacobians and series_discretise) or
    aligner.estimators.kalman.steps.Compiled: its model (the generated C F, G and the
    series) without signal and correction, else its series after numpy's F, G.
    intervals: None (one Phi, Qd per step), or the ends (interval_ends) of the measurement
    intervals the steps are grouped in (propagation "update"): one Phi, Qd (I, n, n) per
    interval at interval_inputs' point (signal's midpoint values averaged alike), with the
    third-order Qd term where it holds more than one step (third_order); not with the
    flexure states."""
    if intervals is None:
        inputs, third = model_inputs(nav, f_b_mps2, w_ib_b_radps, samples), None
    else:
        inputs, third = interval_inputs(nav, f_b_mps2, w_ib_b_radps, samples, intervals), third_order(intervals)
        if np.any(keep >= THETA.start):
            raise ValueError("one step per measurement interval does not apply with the flexure states")
    dt, rpy_mid, v_mid, lat_mid, h_mid, f_mid, w_mid = inputs
    m = len(dt)
    q = np.asarray(q_psd, dtype=float)
    if compiled is not None and signal is None and correction is None:
        phi, qd = compiled.model(keep, rpy_mid, v_mid, lat_mid, h_mid, f_mid, w_mid,
                                 np.broadcast_to(np.asarray(flex["omega_radps"], dtype=float), (3,)),
                                 np.broadcast_to(np.asarray(flex["zeta"], dtype=float), (3,)), q, dt, third=third)
        return _flexure_blocks(phi, qd, keep, flex, q, dt)
    om, ze = np.broadcast_to(flex["omega_radps"], (m, 3)), np.broadcast_to(flex["zeta"], (m, 3))
    f, g = _gen.kalman_jacobians(rpy_mid, v_mid, lat_mid, h_mid, f_mid, w_mid, om, ze)
    if signal is not None:
        fs = _midpoint_imu(np.asarray(signal[0], dtype=float), samples)
        ws = _midpoint_imu(np.asarray(signal[1], dtype=float), samples)
        if intervals is not None:
            step_dt = np.diff(np.asarray(nav.t_s, dtype=float))
            fs, ws = interval_means(fs, step_dt, intervals), interval_means(ws, step_dt, intervals)
        f_sig, _ = _gen.kalman_jacobians(rpy_mid, v_mid, lat_mid, h_mid, fs, ws, om, ze)
        f[:, :, M_A.start:] = f_sig[:, :, M_A.start:]
    if correction is not None:
        c_bn = dcm_from_euler(rpy_mid)
        for a_mat, rows, b, mm, n in ((correction[0], DV, B_A, M_A, S.N_ACC), (correction[1], EPS, B_G, M_G, S.N_GYRO)):
            t_n = c_bn @ np.asarray(a_mat, dtype=float) @ np.swapaxes(c_bn, 1, 2)
            f[:, rows, b] = t_n @ f[:, rows, b]
            f[:, rows, mm] = t_n @ f[:, rows, mm]
            g[:, rows, n] = t_n @ g[:, rows, n]
    series = series_discretise if compiled is None else compiled.series
    phi, qd = series(f[:, keep[:, None], keep[None, :]], g[:, keep, :], q, dt, third)
    return _flexure_blocks(phi, qd, keep, flex, q, dt)


def _flexure_blocks(phi, qd, keep, flex: dict, q, dt):
    """phi, qd with the kept flexure states' blocks (theta_i, theta'_i) replaced by their
    exact discretisation (flexure_discrete), in place."""
    th = np.flatnonzero((keep >= THETA.start) & (keep < THETA.stop))
    if th.size:
        thd = np.flatnonzero((keep >= THETA_DOT.start) & (keep < THETA_DOT.stop))
        steps, inv = np.unique(dt, return_inverse=True)     # one exponential per distinct step
        pf, qf = (np.array(a) for a in zip(*(flexure_discrete(flex["omega_radps"], flex["zeta"], q[S.U_FLEX],
                                                              float(h)) for h in steps)))
        for i in range(3):
            for r, row in enumerate((th[i], thd[i])):
                for c, col in enumerate((th[i], thd[i])):
                    phi[:, row, col] = pf[inv, i, r, c]
                    qd[:, row, col] = qf[inv, i, r, c]
    return phi, qd


def model_signal(master: MasterData, slave: ImuData):
    """(f (N, 3), w (N, 3)) noise-free enough for the columns of the axis matrices and
    the flexure (discrete_model): the master's own IMU when the master carries one on
    the slave's epochs (body axes, the same sample meaning), else None (the slave's
    corrected samples are used, and the estimate of an M entry whose signal is small
    against the slave's noise is then biased: see discrete_model)."""
    imu = master.imu
    if imu is None or imu.samples != slave.samples or len(imu.t_s) != len(slave.t_s):
        return None
    if not np.allclose(np.asarray(imu.t_s, dtype=float), np.asarray(slave.t_s, dtype=float), rtol=0, atol=1e-9):
        return None
    return np.asarray(imu.f_b_mps2, dtype=float), np.asarray(imu.w_ib_b_radps, dtype=float)


def position_ned_m(lat_m, h_m, dp) -> np.ndarray:
    rn, re = radii_m(lat_m)
    return np.array([(rn + h_m) * dp[0], (re + h_m) * math.cos(lat_m) * dp[1], -dp[2]])


def joseph_update(x, p, h, r_diag, innov):
    """One measurement update (Joseph form, symmetrised). x (n,), p (n, n), h (m, n),
    r_diag (m,), innov (m,) = z - h x. Returns x, p, nis (innov^T S^-1 innov), white (m,):
    the whitened innovation L^-1 innov, S = L L^T (Cholesky, lower), so nis = |white|^2
    (the C filter's aligner_kf.c whitens with the same factor). One factorisation serves
    the gain, the whitening and the NIS: S^-1 = L^-T L^-1, L^-1 of the m x m factor."""
    ph = p @ h.T
    s = h @ ph
    s.flat[::len(s) + 1] += r_diag
    s = 0.5 * (s + s.T)
    li = np.linalg.inv(np.linalg.cholesky(s))
    white = li @ innov
    lhp = li @ ph.T                         # L^-1 H P
    kt = li.T @ lhp                         # K^T = S^-1 H P
    x = x + white @ lhp                     # K innov = (L^-1 H P)^T L^-1 innov
    ikh = -(kt.T @ h)
    ikh.flat[::len(ikh) + 1] += 1.0
    p = ikh @ p @ ikh.T + (kt.T * r_diag) @ kt
    p = 0.5 * (p + p.T)
    return x, p, float(white @ white), white


def flexure_model(s: KalmanSettings) -> dict:
    """The flexure's second-order Gauss-Markov model per body axis (derive/kalman.py):
    omega_radps = 2 pi flexure_freq_hz, zeta = flexure_damping, sigma_rad =
    flexure_sigma_rad (the stationary sigma of theta), sigma_rate_radps = omega sigma (of
    theta'), q_psd = 4 zeta omega^3 sigma^2 (rad^2/s^3, the driver's PSD that makes that
    the stationary variance)."""
    omega = 2.0 * math.pi * KS.vec3(s.flexure_freq_hz)
    zeta = KS.vec3(s.flexure_damping)
    sig = KS.vec3(s.flexure_sigma_rad)
    return {"omega_radps": omega, "zeta": zeta, "sigma_rad": sig, "sigma_rate_radps": omega * sig,
            "q_psd": 4.0 * zeta * omega**3 * sig**2}


def flexure_discrete(omega, zeta, q_psd, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact (Phi, Qd) (3, 2, 2) per axis of theta'' = -2 zeta omega theta' - omega^2 theta
    + u over dt_s, u white of PSD q_psd: Phi = expm(A dt), Qd by Van Loan's block
    exponential of [[-A, B q B^T], [0, A^T]] dt (state (theta, theta'))."""
    from scipy.linalg import expm

    phi, qd = np.empty((3, 2, 2)), np.empty((3, 2, 2))
    for i in range(3):
        a = np.array([[0.0, 1.0], [-omega[i] ** 2, -2.0 * zeta[i] * omega[i]]])
        vl = np.zeros((4, 4))
        vl[:2, :2], vl[:2, 2:], vl[2:, 2:] = -a, np.diag([0.0, q_psd[i]]), a.T
        e = expm(vl * dt_s)
        phi[i] = e[2:, 2:].T
        qd[i] = phi[i] @ e[:2, 2:]
        qd[i] = 0.5 * (qd[i] + qd[i].T)
    return phi, qd


def state_index(s: KalmanSettings) -> np.ndarray:
    """Indices in the full state (aligner.generated.kalman_state) of the states the filter
    keeps with settings s: the blocks of its configuration (configuration(): the core,
    then MU, LEVER, the axis matrices' entries and the flexure as asked), in state order."""
    offsets = S.CONFIG_OFFSETS[configuration(s)]
    return np.concatenate([np.arange(sl.start, sl.stop) for sl, at in zip(S.BLOCKS.values(), offsets) if at >= 0])


def measurement_jacobians(parts, attitude_form, nav: NavSolution, ks, w_ib_b_radps) -> np.ndarray:
    """H (M, m, N_STATE) of the measurements `parts` at master epochs ks (M,), the M
    updates' Jacobians in one call of the generated function. w_ib_b_radps (M, 3): the
    (corrected) slave rate there, which enters the lever-arm columns (LEVER) only: where
    the lever arm is not kept, the filter forms the H of all its updates at once, before
    the slave's corrections are known (every entry an elementwise expression of its own
    epoch's inputs: the same bits in one call as in one call per feedback segment)."""
    ks = np.asarray(ks, dtype=int)
    if not ks.size:
        return np.zeros((0, 3 * len(parts), S.N_STATE))
    hv, ha, he, hp = _gen.kalman_measurement_jacobians(nav.rpy_rad[ks], nav.v_ned_mps[ks], nav.lat_rad[ks],
                                                       nav.h_m[ks], np.asarray(w_ib_b_radps, dtype=float))
    by_part = {"velocity": hv, "attitude": ha if attitude_form == "rotvec" else he, "position": hp}
    return np.concatenate([by_part[part] for part in parts], axis=1)


def master_quaternions(nav: NavSolution, ks) -> list:
    """The master's attitude quaternions (w, x, y, z) at epochs ks, as the rotation-vector
    attitude measurement takes them (measurement_values' q_master)."""
    # (the angles as Python floats: the same arithmetic, without numpy's per-scalar cost)
    return [quat_from_euler(rpy) for rpy in np.asarray(nav.rpy_rad, dtype=float)[np.asarray(ks, dtype=int)].tolist()]


def measurement_values(parts, attitude_form, nav: NavSolution, ks, sol: NavSolution, q_sol, iis,
                       q_master=None) -> np.ndarray:
    """z (M, m) at master epochs ks (M,) / slave-INS epochs iis (M,) (slave minus
    master). q_sol: the slave INS's attitude quaternions (w, x, y, z); q_master: the
    master's at ks (master_quaternions), formed here when None. The rotation-vector
    attitude measurement is formed from the quaternions, not from the slave's Euler
    angles, which lose digits near pitch +-90 deg (roll and yaw are then each the angle
    of two tiny numbers)."""
    ks, iis = np.asarray(ks, dtype=int), np.asarray(iis, dtype=int)
    if not ks.size:
        return np.zeros((0, 3 * len(parts)))
    zs = []
    for part in parts:
        if part == "velocity":
            zs.append(sol.v_ned_mps[iis] - nav.v_ned_mps[ks])
        elif part == "attitude":
            if attitude_form == "rotvec":
                qm = master_quaternions(nav, ks) if q_master is None else q_master
                # the slave's as Python floats: the same arithmetic, without numpy's per-scalar cost
                qs = np.asarray(q_sol, dtype=float)[iis].tolist()
                zs.append(np.array([rotvec_between(q, q_s) for q, q_s in zip(qm, qs)]).reshape(len(ks), 3))
            else:
                zs.append(wrap_pi(sol.rpy_rad[iis] - nav.rpy_rad[ks]))
        else:
            zs.append(np.array([position_ned_m(float(nav.lat_rad[k]), float(nav.h_m[k]), np.array(
                [sol.lat_rad[i] - nav.lat_rad[k], wrap_pi(sol.lon_rad[i] - nav.lon_rad[k]), sol.h_m[i] - nav.h_m[k]]))
                for k, i in zip(ks, iis)]).reshape(len(ks), 3))
    return np.concatenate(zs, axis=1)


def measurements(parts, attitude_form, nav: NavSolution, ks, sol: NavSolution, q_sol, iis, w_ib_b_radps):
    """(z (M, m), H (M, m, N_STATE)) at master epochs ks (M,) / slave-INS epochs iis (M,):
    measurement_values and measurement_jacobians of the M updates of a feedback segment;
    w_ib_b_radps (M, 3): the (corrected) slave rate there, for the lever-arm columns."""
    return (measurement_values(parts, attitude_form, nav, ks, sol, q_sol, iis),
            measurement_jacobians(parts, attitude_form, nav, ks, w_ib_b_radps))
