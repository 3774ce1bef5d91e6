"""ctypes binding of the C Kalman filter (c/aligner_kf.{h,c}): aligner.estimate(...,
method="kalman", backend="c") and aligner.online.Kalman run it; also the sample-by-sample
calls of both C runtimes (aligner_kf_* and aligner_runtime_*) that aligner.online uses.

The C filter is aligner.estimators.kalman's filter with the streaming INS (settings ins="streaming"),
statement for statement, in every configuration of the one state (the axis matrices and
the flexure included): the same generated model (F, G, H of derive/kalman.py) and layout
(aligner.generated.kalman_state), the same discretisation, the same scaling of the state
by the prior sigmas, Joseph-form updates, feedback and relinearisation passes (each pass
is one C run, started at the previous pass's estimate).
What depends on the whole record (the median step, hence the measurement and feedback
strides and the grade's noise per sample) is computed here, as aligner.estimators.kalman.filter.run does,
and handed to the C filter as numbers. The library is aligner.runtime.c_backend.library().
"""
from __future__ import annotations

import ctypes

import numpy as np

from ..generated import kalman_state as S
from . import c_backend

N = S.N_STATE
#: ALIGNER_KF_MAX_Z (c/aligner_kf.h): the largest measurement, the rows of innov_white
MAX_Z = 9
MEASUREMENT_CODES = {"velocity": 0, "attitude": 1, "position": 2}
ATTITUDE_CODES = {"rotvec": 0, "euler": 1}

D3 = ctypes.c_double * 3
#: the settings of the measurement noise, in make_config's order
MEASUREMENT_NOISE_SETTINGS = ("sigma_velocity_mps", "sigma_attitude_rad", "sigma_position_m")
D6 = ctypes.c_double * 6


class KfConfig(ctypes.Structure):
    """aligner_kf_config_t (c/aligner_kf.h)."""
    _fields_ = [("estimate_misalignment", ctypes.c_int), ("estimate_lever_arm", ctypes.c_int),
                ("n_measurements", ctypes.c_int), ("measurements", ctypes.c_int * 3),
                ("attitude_form", ctypes.c_int), ("imu_samples", ctypes.c_int),
                ("measurement_stride", ctypes.c_long), ("feedback_stride", ctypes.c_long),
                ("q_psd", ctypes.c_double * S.N_NOISE),
                ("sigma_velocity_mps", ctypes.c_double), ("sigma_attitude_rad", ctypes.c_double),
                ("sigma_position_m", ctypes.c_double),
                ("sigma_bias_acc_mps2", D3), ("sigma_bias_gyro_radps", D3), ("sigma_misalignment_rad", D3),
                ("sigma_lever_arm_m", D3),
                ("start_acc_mps2", D3), ("start_gyro_radps", D3), ("start_misalignment_rad", D3),
                ("measurement_interval_s", ctypes.c_double),
                ("estimate_scale_factor", ctypes.c_int), ("estimate_axis_misalignment", ctypes.c_int),
                ("flexure", ctypes.c_int), ("model_imu", ctypes.c_int),
                ("sigma_axis_matrix_acc", D6), ("sigma_axis_matrix_gyro", D6),
                ("sigma_flexure_rad", D3), ("sigma_flexure_rate_radps", D3),
                ("flexure_omega_radps", D3), ("flexure_zeta", D3),
                ("start_axis_matrix_acc", D6), ("start_axis_matrix_gyro", D6),
                ("propagate_per_update", ctypes.c_long), ("prior_at_zero", ctypes.c_long)]


class KfEstimate(ctypes.Structure):
    """aligner_kf_estimate_t."""
    _fields_ = [("epoch", ctypes.c_long), ("t_s", ctypes.c_double), ("x", ctypes.c_double * N),
                ("sigma", ctypes.c_double * N), ("nis", ctypes.c_double), ("nis_dof", ctypes.c_long),
                ("innov_white", ctypes.c_double * MAX_Z)]


class Nav(ctypes.Structure):
    """aligner_nav_t."""
    _fields_ = [("t_s", ctypes.c_double), ("rpy_rad", D3), ("v_ned_mps", D3), ("lat_rad", ctypes.c_double),
                ("lon_rad", ctypes.c_double), ("h_m", ctypes.c_double)]


class Imu(ctypes.Structure):
    """aligner_imu_t."""
    _fields_ = [("t_s", ctypes.c_double), ("f_b_mps2", D3), ("w_ib_b_radps", D3)]


class Estimate(ctypes.Structure):
    """aligner_estimate_t (c/aligner_runtime.h): the differential runtime's estimate."""
    _fields_ = [("epoch", ctypes.c_long), ("t_s", ctypes.c_double), ("bias_acc_mps2", D3),
                ("bias_gyro_radps", D3), ("raw_acc_mps2", D3), ("raw_gyro_radps", D3), ("eps_rad", D3),
                ("dv_mps", D3), ("tau_s", ctypes.c_double)]


#: doubles per row of the sample arrays the batch steps take (aligner_imu_t, aligner_nav_t)
IMU_ROW = ctypes.sizeof(Imu) // 8
NAV_ROW = ctypes.sizeof(Nav) // 8
_declared = False


def library() -> ctypes.CDLL:
    """The C runtime library with the Kalman filter's functions declared."""
    global _declared
    lib = c_backend.library()
    if not _declared:
        dp = ctypes.POINTER(ctypes.c_double)
        lib.aligner_kf_run.argtypes = [ctypes.POINTER(KfConfig), ctypes.c_long, dp, dp, dp, dp, ctypes.c_long, dp,
                                       dp, dp, dp, dp, ctypes.POINTER(ctypes.c_long), dp, ctypes.POINTER(ctypes.c_long)]
        lib.aligner_kf_run.restype = ctypes.c_int
        lib.aligner_kf_run_bridged.argtypes = [ctypes.POINTER(KfConfig), ctypes.c_long, dp, dp, dp, dp,
                                               ctypes.POINTER(ctypes.c_ubyte), ctypes.c_long, dp, dp, dp, dp, dp,
                                               ctypes.POINTER(ctypes.c_long), dp, ctypes.POINTER(ctypes.c_long)]
        lib.aligner_kf_run_bridged.restype = ctypes.c_int
        lib.aligner_kf_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(KfConfig), ctypes.POINTER(Nav)]
        lib.aligner_kf_init.restype = ctypes.c_int
        lib.aligner_kf_step.argtypes = [ctypes.c_void_p, ctypes.POINTER(Imu), ctypes.POINTER(Nav)]
        lib.aligner_kf_step.restype = ctypes.c_int
        lib.aligner_kf_step_model.argtypes = [ctypes.c_void_p, ctypes.POINTER(Imu), ctypes.POINTER(Nav),
                                              ctypes.POINTER(Imu)]
        lib.aligner_kf_step_model.restype = ctypes.c_int
        lib.aligner_kf_finish.argtypes = [ctypes.c_void_p]
        lib.aligner_kf_finish.restype = ctypes.c_int
        lib.aligner_kf_read.argtypes = [ctypes.c_void_p, ctypes.POINTER(KfEstimate)]
        lib.aligner_kf_read.restype = ctypes.c_int
        lib.aligner_kf_covariance.argtypes = [ctypes.c_void_p, dp]
        lib.aligner_kf_covariance.restype = ctypes.c_int
        lib.aligner_kf_state_size.argtypes = []
        lib.aligner_kf_state_size.restype = ctypes.c_long
        lib.aligner_runtime_state_size.argtypes = []
        lib.aligner_runtime_state_size.restype = ctypes.c_long
        lib.aligner_runtime_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(c_backend.Config), ctypes.POINTER(Nav)]
        lib.aligner_runtime_init.restype = ctypes.c_int
        lib.aligner_runtime_step.argtypes = [ctypes.c_void_p, ctypes.POINTER(Imu), ctypes.POINTER(Nav)]
        lib.aligner_runtime_step.restype = ctypes.c_int
        vp, lp, ip = ctypes.c_void_p, ctypes.POINTER(ctypes.c_long), ctypes.POINTER(ctypes.c_int)
        # the sample arrays: float64 (n, 7) rows (t, f, w) and (n, 10) rows (t, rpy, v,
        # lat, lon, h), the layouts of aligner_imu_t and aligner_nav_t (IMU_ROW, NAV_ROW)
        lib.aligner_runtime_step_many.argtypes = [vp, ctypes.c_long, vp, vp, vp, lp, ip]
        lib.aligner_runtime_step_many.restype = ctypes.c_long
        lib.aligner_kf_step_many.argtypes = [vp, ctypes.c_long, vp, vp, lp, ip]
        lib.aligner_kf_step_many.restype = ctypes.c_long
        lib.aligner_runtime_finish.argtypes = [ctypes.c_void_p]
        lib.aligner_runtime_finish.restype = ctypes.c_int
        lib.aligner_runtime_read.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(Estimate)]
        lib.aligner_runtime_read.restype = ctypes.c_int
        lib.aligner_runtime_strerror.argtypes = [ctypes.c_int]
        lib.aligner_runtime_strerror.restype = ctypes.c_char_p
        _declared = True
    return lib


def make_config(s, imu_samples: str, stride: int, feedback_stride: int, q_psd, prior_full, parts,
                start=(np.zeros(3), np.zeros(3), np.zeros(3)), measurement_interval_s: float = 0.0,
                flexure=None, model_imu: bool = False) -> KfConfig:
    """aligner_kf_config_t from KalmanSettings s and what aligner.estimators.kalman.filter.run derived from
    the record; start = (gyro, acc, mu[, M_a, M_g]) the IMU correction starts from;
    measurement_interval_s: 0 (updates every `stride` epochs) or the interval of the
    time schedule, s (aligner.estimators.kalman.filter.measurement_epochs: a non-uniform record);
    flexure: aligner.estimators.kalman.model.flexure_model(s) (omega_radps, zeta), needed when s models
    the flexure; model_imu: the columns of the axis matrices and the flexure from a
    model IMU given with the record (aligner.estimators.kalman.model.model_signal). The states kept are
    the settings' configuration (the layout's OPTIONS), as aligner.estimators.kalman.model.state_index."""
    cfg = KfConfig()
    cfg.estimate_misalignment = int(bool(s.estimate_misalignment))
    cfg.estimate_lever_arm = int(bool(s.estimate_lever_arm))
    cfg.n_measurements = len(parts)
    for i, part in enumerate(parts):
        cfg.measurements[i] = MEASUREMENT_CODES[part]
    cfg.attitude_form = ATTITUDE_CODES[s.attitude_form]
    cfg.imu_samples = c_backend.SAMPLES[imu_samples]
    cfg.measurement_stride = int(stride)
    cfg.feedback_stride = int(feedback_stride)
    cfg.q_psd[:] = [float(v) for v in q_psd]
    # the measurement noise: given, or measured from the record by aligner.estimators.kalman.filter.run
    # before it gets here; the online filter requires it (aligner.online.Kalman). No
    # fallback here: a silent one gave the online C filter another R than the batch's
    missing = [k for k in MEASUREMENT_NOISE_SETTINGS if getattr(s, k) is None]
    if missing:
        raise ValueError(f"the C Kalman filter needs the measurement noise: give {', '.join(missing)}")
    cfg.sigma_velocity_mps = float(s.sigma_velocity_mps)
    cfg.sigma_attitude_rad = float(s.sigma_attitude_rad)
    cfg.sigma_position_m = float(s.sigma_position_m)
    for name, sl in (("sigma_bias_acc_mps2", S.B_A), ("sigma_bias_gyro_radps", S.B_G),
                     ("sigma_misalignment_rad", S.MU), ("sigma_lever_arm_m", S.LEVER)):
        getattr(cfg, name)[:] = [float(v) for v in prior_full[sl]]
    corr_g, corr_a, corr_mu = start[:3]
    cfg.start_gyro_radps[:] = [float(v) for v in corr_g]
    cfg.start_acc_mps2[:] = [float(v) for v in corr_a]
    cfg.start_misalignment_rad[:] = [float(v) for v in corr_mu]
    cfg.measurement_interval_s = float(measurement_interval_s)
    set_optional_blocks(cfg, s, prior_full, start[3:], flexure, model_imu)
    return cfg


def set_optional_blocks(cfg: KfConfig, s, prior_full, start_axis_matrices=(), flexure=None,
                        model_imu: bool = False) -> None:
    """The config's fields of the axis matrices, the flexure and the propagation
    (c/aligner_kf.h) from KalmanSettings s: their flags, prior sigmas (prior_full, the full layout), the
    flexure's omega and zeta (flexure, as make_config), the start correction of M_a,
    M_g (start_axis_matrices: () or their six entries each)."""
    cfg.estimate_scale_factor = int(bool(s.estimate_scale_factor))
    cfg.estimate_axis_misalignment = int(bool(s.estimate_axis_misalignment))
    cfg.flexure = int(s.flexure == "gauss-markov")
    cfg.model_imu = int(bool(model_imu))
    # once per measurement interval (settings.propagation "update"; the config refuses it with the flexure)
    cfg.propagate_per_update = int(getattr(s, "propagation", "step") == "update")
    cfg.sigma_axis_matrix_acc[:] = [float(v) for v in prior_full[S.M_A]]
    cfg.sigma_axis_matrix_gyro[:] = [float(v) for v in prior_full[S.M_G]]
    cfg.sigma_flexure_rad[:] = [float(v) for v in prior_full[S.THETA]]
    cfg.sigma_flexure_rate_radps[:] = [float(v) for v in prior_full[S.THETA_DOT]]
    if flexure is None:
        if cfg.flexure:
            raise ValueError("the C Kalman filter with flexure='gauss-markov' needs the flexure model "
                             "(aligner.estimators.kalman.model.flexure_model)")
        flexure = {"omega_radps": np.ones(3), "zeta": np.ones(3)}     # unused without the flexure states
    cfg.flexure_omega_radps[:] = [float(v) for v in flexure["omega_radps"]]
    cfg.flexure_zeta[:] = [float(v) for v in flexure["zeta"]]
    m_a, m_g = start_axis_matrices if len(start_axis_matrices) else (np.zeros(6), np.zeros(6))
    cfg.start_axis_matrix_acc[:] = [float(v) for v in m_a]
    cfg.start_axis_matrix_gyro[:] = [float(v) for v in m_g]


def error_message(code: int) -> str:
    return library().aligner_runtime_strerror(code).decode()


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def run_record(cfg: KfConfig, t_s, imu, nav, source: str = "C Kalman filter", model_imu=None,
               bridged=None) -> dict:
    """One aligner_kf_run over row-major arrays t_s (N,), imu (N, 6), nav (N, 9) and, with
    cfg.model_imu, model_imu (N, 6); bridged: None or (N,) the samples' bridged flags
    (aligner_kf_run_bridged: the steps they enter get the white noises times
    ALIGNER_BRIDGED_VARIANCE_FACTOR, as the Python filter's). Returns t_s (M,), x (M, N_STATE), sigma (M, N_STATE),
    nis (M,), white (M, MAX_Z) the whitened innovations (NaN past nis_dof and at the prior),
    p_final (N_STATE, N_STATE) (the full layout). Raises ValueError with the C
    runtime's message and the epoch on bad data."""
    t = np.ascontiguousarray(t_s, dtype=float)
    n = len(t)
    imu = np.ascontiguousarray(imu, dtype=float)
    model = None if model_imu is None else np.ascontiguousarray(model_imu, dtype=float)
    nav = np.ascontiguousarray(nav, dtype=float)
    max_rows = n // max(1, cfg.measurement_stride) + 2
    if cfg.measurement_interval_s > 0:     # by time: at most one update per interval started
        max_rows = int((t[-1] - t[0]) / cfg.measurement_interval_s) + 3
    t_out, nis = np.empty(max_rows), np.empty(max_rows)
    x, sig = np.empty((max_rows, N)), np.empty((max_rows, N))
    white = np.empty((max_rows, MAX_Z))
    p = np.zeros((N, N))
    rows, bad = ctypes.c_long(0), ctypes.c_long(-1)
    flags = None if bridged is None or not np.any(bridged) else np.ascontiguousarray(bridged, dtype=np.uint8)
    if flags is not None and flags.shape != (n,):
        raise ValueError(f"{source}: bridged must have one flag per epoch ({n}), got shape {flags.shape}")
    rc = library().aligner_kf_run_bridged(ctypes.byref(cfg), n, _ptr(t), _ptr(imu),
                                          None if model is None else _ptr(model), _ptr(nav),
                                          None if flags is None else flags.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)),
                                          max_rows, _ptr(t_out), _ptr(x), _ptr(sig), _ptr(nis), _ptr(white),
                                          ctypes.byref(rows), _ptr(p), ctypes.byref(bad))
    if rc != 0:
        where = f" at epoch {bad.value} (t = {t[bad.value]:g} s)" if 0 <= bad.value < n else ""
        raise ValueError(f"{source}: C runtime: {error_message(rc)}{where}")
    r = rows.value
    return {"t_s": t_out[:r].copy(), "x": x[:r].copy(), "sigma": sig[:r].copy(), "nis": nis[:r].copy(),
            "white": white[:r].copy(), "p_final": p}


def record_arrays(master_nav, slave):
    """(t (N,), imu (N, 6), nav (N, 9)) row-major, for aligner_kf_run / aligner_runtime_run."""
    t = np.asarray(slave.t_s, dtype=float)
    imu = np.hstack([slave.f_b_mps2, slave.w_ib_b_radps])
    nav = np.column_stack([master_nav.rpy_rad, master_nav.v_ned_mps, master_nav.lat_rad, master_nav.lon_rad,
                           master_nav.h_m])
    return t, imu, nav


def run_c(master, slave, s, *, stride, feedback_stride, q_psd, prior_full, keep, parts, n_passes,
          measurement_interval_s: float = 0.0, feedback_epochs=None, flexure=None, signal=None, bridged=None,
          log):
    """aligner.estimators.kalman.filter.run's filter in C (called by it for backend="c", after the common
    set-up): every pass one aligner_kf_run; returns the fields of aligner.estimators.kalman.filter.KalmanOutput
    as a dict (aligner.estimators.kalman.filter.run builds it: this module does not import that one).
    measurement_interval_s: make_config's; feedback_epochs: the feedback epochs of that
    schedule (aligner.estimators.kalman.filter.feedback_epochs), else every feedback_stride-th; flexure:
    aligner.estimators.kalman.model.flexure_model(s); signal: None or (f, w) (N, 3) the model IMU
    (aligner.estimators.kalman.model.model_signal); bridged: None or (N,) the slave's bridged
    flags on its epochs (run_record). log: the passes' record and stopping rule
    (aligner.estimators.kalman.filter.PassLog: after(final, sigma) -> "go" | "stop" | "back",
    fields()); at most n_passes run."""
    from ..io.csv_files import source_of

    c_backend.require_wgs84(s.gravity)
    t, imu, nav = record_arrays(master.nav, slave)
    model = None if signal is None else np.hstack([signal[0], signal[1]])
    start = (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(6), np.zeros(6))
    kept: dict = {}                            # the last pass's output (the result of diverging passes)
    for pass_no in range(n_passes):
        cfg = make_config(s, slave.samples, stride, feedback_stride, q_psd, prior_full, parts, start,
                          measurement_interval_s, flexure=flexure, model_imu=model is not None)
        # a relinearisation pass moves the linearisation point only: the prior stays centred at zero
        # (aligner.estimators.kalman.filter.run's passes, docs/methods/kalman.md "Relinearisation")
        cfg.prior_at_zero = int(pass_no > 0)
        out = run_record(cfg, t, imu, nav, source_of(slave), model_imu=model, bridged=bridged)
        final = out["x"][-1]
        start = (final[S.B_G].copy(), final[S.B_A].copy(), final[S.MU].copy(), final[S.M_A].copy(),
                 final[S.M_G].copy())
        action = log.after(final, out["sigma"][-1])
        if action == "back":                   # diverging passes: the result is the pass before this one
            out = kept
        if action != "go":
            break
        kept = out
    est, sig = out["x"], out["sigma"]
    has_mu, has_r = bool(s.estimate_misalignment), bool(s.estimate_lever_arm)
    has_ma = bool(np.any((keep >= S.M_A.start) & (keep < S.M_A.stop)))
    has_mg = bool(np.any((keep >= S.M_G.start) & (keep < S.M_G.stop)))
    has_flex = s.flexure == "gauss-markov"
    p_phys = out["p_final"][np.ix_(keep, keep)]
    if feedback_epochs is not None:
        fb_epochs = np.asarray(feedback_epochs, dtype=int)
    elif feedback_stride > 0:
        fb_epochs = np.arange(feedback_stride, len(t) - 1, feedback_stride)
    else:
        fb_epochs = np.array([], dtype=int)
    return dict(
        t_s=out["t_s"], bias_acc_mps2=est[:, S.B_A], bias_gyro_radps=est[:, S.B_G],
        sigma_bias_acc_mps2=sig[:, S.B_A], sigma_bias_gyro_radps=sig[:, S.B_G],
        misalignment_rad=est[:, S.MU] if has_mu else None,
        sigma_misalignment_rad=sig[:, S.MU] if has_mu else None,
        lever_arm_m=est[:, S.LEVER] if has_r else None,
        sigma_lever_arm_m=sig[:, S.LEVER] if has_r else None,
        axis_matrix_acc=est[:, S.M_A] if has_ma else None, sigma_axis_matrix_acc=sig[:, S.M_A] if has_ma else None,
        axis_matrix_gyro=est[:, S.M_G] if has_mg else None,
        sigma_axis_matrix_gyro=sig[:, S.M_G] if has_mg else None,
        flexure_rad=est[:, S.THETA] if has_flex else None, sigma_flexure_rad=sig[:, S.THETA] if has_flex else None,
        nis=out["nis"], nis_dof=3 * len(parts), innovations_white=out["white"][:, :3 * len(parts)],
        P_final=p_phys, prior_sigma=prior_full[keep],
        state_index=keep, feedback_at_s=t[fb_epochs], settings=s, **log.fields())
