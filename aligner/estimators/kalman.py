"""The Kalman-filter estimator (method "kalman", the reference): noise, model, run, result.

The design (docs/formulation.md section 4.4) in full is docs/methods/kalman.md: the 15 to
21-state error state (39 with the axis matrices and flexure: one model, optional blocks), its
discretisation per IMU step, the velocity / attitude / position measurements, the Joseph
update on a scaled state, the feedforward and feedback modes, relinearisation passes,
the initial covariance from the transfer, the noise measured from the record, and the
observability flags.

    res = aligner.estimate(master, slave, method="kalman", measurements="velocity+attitude")
    res = kalman_align(master, slave, KalmanSettings(...))        # the same, plain function
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import get_args

import numpy as np
from scipy.spatial.transform import Rotation

from ..core import columns as C
from ..core import settings as KS
from ..core.columns import INSTANT, MEAN_PREV
from ..core.data import ImuData, MasterData, NavSolution, NavState
from ..core.earth import radii_m
from ..core.grades import grade as sensor_grade
from ..core.ins import integrate
from ..core.rotations import dcm_from_euler, wrap_pi
from ..core.samples import at_epochs, is_uniform
from ..core.samples import at_midpoints as _midpoint_imu
from ..diagnostics.consistency import check
from ..generated import kalman as _gen
from ..generated import kalman_state as S
from ..generated.kalman_state import B_A, B_G, DP, DV, EPS, LEVER, M_A, M_G, MU, THETA, THETA_DOT
from ..io.csv_files import require_duration
from ..records.epochs import common_epochs
from ..records.gaps import BRIDGED_VARIANCE_FACTOR, bridged_step_variance
from ..records.segments import SYM_ORDER, SegmentEstimate, sym_to_matrix
from ..results.result import build_result
from ..runtime.streaming import euler_from_quat, quat_from_euler, quat_from_rotvec, quat_mul, rotvec_between
from ..runtime.streaming import integrate as integrate_streaming
from .backends import backend_function
from .differential import (
    NOISE_CLUSTER_S,
    SEGMENT_END_EPOCHS,
    DifferentialSettings,
    flags_on,
    raw_estimates,
    segments_density,
)
from .differential import run as differential_run


def _at_epochs(x, samples: str, t_s=None):
    """Point values at the epochs (aligner.core.samples.at_epochs, order 2) with the end sample
    held at each segment's open end, as the C filter (c/aligner_kf.c rate_at) takes it.

    On a non-uniform grid t_s (N,) the two cells either side of t_k are weighted by their
    real widths, (c_k+1 m_k + c_k m_k+1) / (c_k + c_k+1) (the value at t_k of the linear
    reconstruction; the plain mean is first order in the jitter there: with steps 10 ms
    +-1 ms, 0.5 ms times the rate's derivative), the order-2 rule on any grid, which the
    C filter applies to mean-prev samples alike. (aligner.core.samples.at_epochs(t_s=) is
    order 4; the filter keeps the C filter's order 2, identical on a uniform grid.)
    Mean-next samples use the real width of sample k's cell [t_k, t_k+1] here; the C
    filter, updating epoch k before that sample's end is known, keeps the plain mean."""
    x = np.asarray(x, dtype=float)
    if t_s is None or samples == INSTANT or len(x) < 3 or is_uniform(t_s):
        return at_epochs(x, samples, end="hold")
    t = np.asarray(t_s, dtype=float)
    h = np.diff(t)
    out = x.copy()
    if samples == MEAN_PREV:      # sample k covers [t_k-1, t_k]: width c_k, c_0 = the first step
        c = np.r_[h[0], h]
        out[:-1] = (c[1:, None] * x[:-1] + c[:-1, None] * x[1:]) / (c[:-1] + c[1:])[:, None]
    else:                           # mean-next: sample k covers [t_k, t_k+1], the last as long as the step before
        c = np.r_[h, h[-1]]
        out[1:] = (c[1:, None] * x[:-1] + c[:-1, None] * x[1:]) / (c[:-1] + c[1:])[:, None]
    return out

#: the allowed values of the settings (aligner.core.settings, written once there)
MODES = get_args(KS.KalmanMode)
#: where the filter runs: this module (numpy) or the C runtime (c/aligner_kf.c, aligner/runtime/c_kalman.py)
BACKENDS = get_args(KS.Backend)
#: the slave INS: aligner.core.ins.integrate (4th-order batch) or aligner.runtime.streaming.integrate
#: (the C runtime's causal one; the C backend always runs it)
INS_CHOICES = get_args(KS.Ins)
MEASUREMENTS = get_args(KS.KalmanMeasurement)
ATTITUDE_FORMS = get_args(KS.AttitudeForm)

#: passes=None relinearises (2 passes) when the prior gyro sigma times the interval
#: before the first feedback exceeds this, rad: the neglected second-order terms are then
#: ~ eps b ~ (1e-2 rad) b, which the consumer-grade runs show as NEES far above its band
LINEAR_LIMIT_RAD = 1e-2


def automatic_passes(s, sigma_bias_gyro_radps, first_interval_s: float) -> int:
    """The passes passes=None picks (module docstring, Relinearisation): 2 in feedforward
    mode, with the misalignment or an axis matrix estimated, or when the prior gyro sigma
    sigma_bias_gyro_radps (rad/s, (3,)) times first_interval_s (s: the record's start to
    its first feedback, or to its end) exceeds LINEAR_LIMIT_RAD; else 1. run() and the
    online filter (aligner.online, which refuses what would need 2) share it."""
    if s.mode == "feedforward" or s.estimate_misalignment or s.estimate_scale_factor or s.estimate_axis_misalignment:
        return 2
    return 2 if float(np.max(sigma_bias_gyro_radps)) * float(first_interval_s) > LINEAR_LIMIT_RAD else 1
#: at most this many IMU steps of F (39x39), G and Phi, Qd (n x n) are formed at once (~25 MB per 39x39 array)
_BLOCK_STEPS = 2000


#: the filter's settings: aligner.core.settings.KalmanSettings (re-exported here; the
#: field documentation there, the model in docs/methods/kalman.md)
KalmanSettings = KS.KalmanSettings


# ------------------------------------------------------------------------ noise and prior

def grade_noise(grade: str, rate_hz: float) -> dict:
    """The grade's white-noise densities and bias magnitudes (aligner.core.grades), SI:
    arw_rad_rts, vrw_mps_rts (3,) (a per-sample std is divided by sqrt(rate_hz)),
    bias_gyro_radps, bias_acc_mps2 (3,): the largest magnitude the grade lists or draws,
    used as the prior sigma on every axis."""
    g = sensor_grade(grade)
    vrw, arw = g.densities(rate_hz)
    b_acc, b_gyro = g.bias_magnitude()
    return {"arw_rad_rts": arw, "vrw_mps_rts": vrw, "bias_gyro_radps": np.full(3, b_gyro),
            "bias_acc_mps2": np.full(3, b_acc)}


#: what the filter needs when no grade is given (kalman_align measures them from the record)
NO_GRADE_NEEDS = ("arw_rad_rts", "vrw_mps_rts", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps")


#: feedback of the differential first pass that measures the noise: 1 s keeps the slave
#: INS linear for every grade (a 20 deg/s consumer gyro bias included)
NOISE_PASS_FEEDBACK_S = 1.0
#: the data-scaled prior: PRIOR_FACTOR times what the first pass says of each bias after
#: PRIOR_SPAN_S of record (its magnitude and its sigma then, in quadrature)
PRIOR_FACTOR = 10.0
PRIOR_SPAN_S = 1.0


#: the measurement-noise settings that, left None, are measured from the record
#: (:func:`measurement_noise_from_record`)
MEASUREMENT_NOISE_NAMES = ("sigma_velocity_mps", "sigma_attitude_rad", "sigma_position_m")
#: floor of a measured measurement-noise variance, as a fraction of the slave's own noise
#: over one measurement interval at the densities the filter uses (an error-free master
#: measures ~0: the filter then trusts it, with a variance that stays positive)
MEASUREMENT_NOISE_FLOOR = 1e-3
#: the smallest measured measurement noise, whatever the densities (a noiseless record
#: measures none): far below any real master's error (mm/s, urad, cm), decades above the
#: rounding of the quantities (velocity ~1e-14 m/s, attitude 1e-16 rad, position 1e-9 m)
MEASUREMENT_NOISE_MIN = {"sigma_velocity_mps": 1e-8, "sigma_attitude_rad": 1e-11, "sigma_position_m": 1e-6}
#: the measurement noise where the record cannot say (KalmanSettings.measurement_sigmas)
MEASUREMENT_NOISE_FALLBACK = KalmanSettings.MEASUREMENT_NOISE_FALLBACK


def measurement_sigmas(s) -> dict:
    """KalmanSettings.measurement_sigmas: the settings' measurement noise, the fallback for
    those left None."""
    return s.measurement_sigmas()


@dataclass(frozen=True)
class RecordNoise:
    """What the differential first pass measures on a record (:func:`noise_from_record`):
    white-noise densities vrw_mps_rts, arw_rad_rts (3,), the data-scaled prior sigma of
    the biases, sigma_bias_acc_mps2, sigma_bias_gyro_radps (3,), the master's
    measurement-noise variances (:func:`measurement_noise_from_record`, before the floor
    :func:`measurement_sigmas_from_record` applies) at the measurement interval
    measurement_interval_s; dof_noise: the degrees of freedom of the densities (Allan
    variance: clusters - 1 per axis, six axes); flexure_removed: the densities and R are
    the slave's own with a modelled flexure's share taken out (:func:`flexure_white_density`)."""

    vrw_mps_rts: np.ndarray
    arw_rad_rts: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    measurement_variance: dict = field(default_factory=dict)
    measurement_interval_s: float = math.nan
    dof_noise: float = math.nan
    flexure_removed: bool = False


def difference_gains(order: int, power: int) -> float:
    """Variance of the order-th difference z_{k+n} - n z_{k+n-1} + ... (unit spacing) of
    the power-th integral of unit white noise (power 0: a random walk; 1: an integrated
    random walk): the integral over x of (sum_j c_j (j - x)_+^power / power!)^2, c_j the
    binomial difference coefficients. Exact (Gauss-Legendre per unit interval)."""
    c = np.array([(-1.0) ** (order - j) * math.comb(order, j) for j in range(order + 1)])
    nodes, weights = np.polynomial.legendre.leggauss(power + 2)
    total = 0.0
    for i in range(order):
        x = i + 0.5 * (nodes + 1.0)
        phi = sum(cj * np.where(j > x, np.abs(j - x) ** power, 0.0) for j, cj in enumerate(c)) / math.factorial(power)
        total += 0.5 * float(np.sum(weights * phi ** 2))
    return total


#: order of the differences the measurement noise is measured with: each order divides a
#: smooth error (a bias, an attitude error's growth, an unmodelled misalignment seen
#: through the maneuver at omega) by another 1 / (omega T), while white master error
#: keeps C(2n, n) of its variance
MEASUREMENT_DIFFERENCE_ORDER = 5


def measurement_noise_from_record(first_pass, stride: int, order: int = MEASUREMENT_DIFFERENCE_ORDER,
                                 densities=None, flexure: dict | None = None) -> dict:
    """The measurement noise (the master's error) seen in the slave-minus-master errors of
    a differential pass (aligner.estimators.differential.DifferentialOutput), at the filter's
    measurement interval T = stride steps.

    Within each feedback segment of the pass (the first left out when there are more:
    its correction starts from zero), the errors z_k sampled every T -- velocity dv m/s,
    attitude eps rad, position (R_N+h) dL, (R_E+h) cos L dlon, -dh m -- have order-th
    differences d (order = MEASUREMENT_DIFFERENCE_ORDER). A polynomial of lower degree
    (a bias, a constant rate, an attitude error's growth) cancels in them and a slower
    oscillation is divided by (omega T)^order; the slave's own white noise of density N
    adds N^2 T g0 (velocity from VRW, attitude from ARW: a random walk) or N^2 T^3 g1
    (position: an integrated random walk, VRW), g = :func:`difference_gains`; a white
    master error of variance r adds C(2 order, order) r. So r = (mean d^2 - that) /
    C(2 order, order), pooled over the three axes; :func:`measurement_sigmas_from_record`
    floors it.
    Returns {sigma_velocity_mps, sigma_attitude_rad, sigma_position_m}: r each (a
    variance, m^2/s^2, rad^2, m^2; negative when the slave's noise explains all of d), NaN
    where no segment holds order + 1 measurement epochs."""
    t = np.asarray(first_pass.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    big_t = stride * h
    nav = first_pass.master.nav
    lat, hgt = float(nav.lat_rad[0]), float(nav.h_m[0])
    pos_m = _position_ned_m(lat, hgt, np.asarray(first_pass.dp, dtype=float).T).T
    starts = sorted(set(int(i) for i in first_pass.segment_starts)) + [len(t)]
    segs = list(zip(starts[:-1], starts[1:]))
    if len(segs) > 1:
        segs = segs[1:]
    if densities is None:
        densities = np.r_[first_pass.noise_density_acc_mps2_rts, first_pass.noise_density_gyro_radps_rts]
    densities = np.asarray(densities, dtype=float)
    vrw2, arw2 = float(np.mean(densities[:3] ** 2)), float(np.mean(densities[3:] ** 2))
    white = float(math.comb(2 * order, order))
    # the modelled flexure's share of the attitude differences (eps = C theta + ...; pooled
    # over the axes): sum_ij c_i c_j R_theta((i - j) T), c the difference's coefficients
    coef = [(-1.0) ** (order - j) * math.comb(order, j) for j in range(order + 1)]
    flex_att = 0.0 if flexure is None else float(np.mean(combination_variance(np.arange(order + 1) * big_t, coef,
                                                                                flexure)))
    out = {}
    for name, z, slave_var in (
            ("sigma_velocity_mps", first_pass.dv_mps, vrw2 * big_t * difference_gains(order, 0)),
            ("sigma_attitude_rad", first_pass.eps_rad, arw2 * big_t * difference_gains(order, 0) + flex_att),
            ("sigma_position_m", pos_m, vrw2 * big_t ** 3 * difference_gains(order, 1))):
        z = np.asarray(z, dtype=float)
        d = [np.diff(z[a:b:stride], n=order, axis=0) for a, b in segs if len(z[a:b:stride]) > order]
        out[name] = (float(np.mean(np.concatenate(d) ** 2)) - slave_var) / white if d else math.nan
    return out


def measurement_sigmas_from_record(rec: RecordNoise, vrw_mps_rts, arw_rad_rts) -> dict:
    """{name: sigma} of MEASUREMENT_NOISE_NAMES from rec's measured variances, each floored
    at MEASUREMENT_NOISE_FLOOR times the slave's noise over one measurement interval T at
    the densities the filter uses (vrw_mps_rts, arw_rad_rts, (3,) or scalar): VRW^2 T
    (velocity), ARW^2 T (attitude), VRW^2 T^3 (position), and at MEASUREMENT_NOISE_MIN. A
    variance the record could not give (NaN) takes MEASUREMENT_NOISE_FALLBACK."""
    big_t = rec.measurement_interval_s
    vrw2 = float(np.mean(np.asarray(vrw_mps_rts, dtype=float) ** 2))
    arw2 = float(np.mean(np.asarray(arw_rad_rts, dtype=float) ** 2))
    floors = {"sigma_velocity_mps": vrw2 * big_t, "sigma_attitude_rad": arw2 * big_t,
              "sigma_position_m": vrw2 * big_t ** 3}
    out = {}
    for k in MEASUREMENT_NOISE_NAMES:
        r, floor = rec.measurement_variance.get(k, math.nan), MEASUREMENT_NOISE_FLOOR * floors[k]
        ok = math.isfinite(r) and math.isfinite(floor) and floor > 0
        out[k] = max(math.sqrt(max(r, floor)), MEASUREMENT_NOISE_MIN[k]) if ok else MEASUREMENT_NOISE_FALLBACK[k]
    return out


def noise_from_record(master: MasterData, slave: ImuData, measurement_rate_hz: float | None = None,
                      flexure: dict | None = None) -> RecordNoise:
    """The slave's noise and a prior for its biases, measured from the record by the
    differential method with feedback every NOISE_PASS_FEEDBACK_S (so that it holds for
    every grade, a 20 deg/s gyro bias included).

    Densities: the Allan variance of the per-epoch estimates
    (aligner.estimators.differential.segments_density: the Allan densities inside the feedback
    segments, corrected for their correlation), within a few % of the simulated truth for every
    grade of aligner.core.grades. Prior: PRIOR_FACTOR x sqrt(b^2 + (N / sqrt(PRIOR_SPAN_S))^2)
    per axis, b the first pass's estimate and N its density: ten times what one second of
    data says, so it holds the bias of whatever grade the sensor is, and its information
    is negligible against the record's (a prior as wide as the widest grade's, 0.35 rad/s,
    on a 1e-6 rad/s bias leaves a posterior/prior variance ratio below double precision).
    """
    dset = DifferentialSettings(feedback_interval_s=NOISE_PASS_FEEDBACK_S)
    out = differential_run(master, slave, dset)
    # the Allan densities corrected for the per-epoch estimates' correlation, inside the
    # feedback segments (aligner.estimators.differential.segments_density: the segments' ends are
    # one-sided differences, ~6 % high in variance over the whole run)
    dens = segments_density(out)
    if np.all(np.isfinite(dens)):
        out = replace(out, noise_density_acc_mps2_rts=dens[:3], noise_density_gyro_radps_rts=dens[3:])
    vrw, arw = out.noise_density_acc_mps2_rts, out.noise_density_gyro_radps_rts
    b_a, b_g = out.acc_mps2[-1], out.gyro_radps[-1]
    scale = 1.0 / math.sqrt(PRIOR_SPAN_S)
    t = np.asarray(out.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    rate = KalmanSettings().measurement_rate_hz if measurement_rate_hz is None else float(measurement_rate_hz)
    stride = max(1, int(round(1.0 / (rate * h))))
    clusters = int((t[-1] - t[0]) // NOISE_CLUSTER_S)
    prior_a, prior_g = PRIOR_FACTOR * np.hypot(b_a, vrw * scale), PRIOR_FACTOR * np.hypot(b_g, arw * scale)
    found = flexure_white_density(master, slave, out, flexure, dset) if flexure is not None else None
    if found is None:
        return RecordNoise(vrw, arw, prior_a, prior_g, measurement_variance=measurement_noise_from_record(out, stride),
                           measurement_interval_s=stride * h, dof_noise=float(6 * max(clusters - 1, 1)))
    # under the modelled flexure: its share taken out of the densities and of R; the prior
    # keeps the whole Allan density (what one second of the record says, flexure and all)
    white, flexure = found
    return RecordNoise(white[:3], white[3:], prior_a, prior_g,
                       measurement_variance=measurement_noise_from_record(out, stride, densities=white,
                                                                          flexure=flexure),
                       measurement_interval_s=stride * h, dof_noise=float(6 * max(clusters - 1, 1)),
                       flexure_removed=True)


# ------------------------------------------------------------------------ flexure in the record noise

#: the per-epoch estimates' white density under a modelled flexure is measured at one-epoch
#: clusters (their first differences): the flexure angle is smooth there (its share of the
#: acc estimates' differences falls as (omega h)^2) while white noise keeps its share
FLEXURE_CLUSTER_EPOCHS = 1
#: the probe pass (flexure_record_noise) adds white noise of this many times the measured
#: one-epoch density, so that the pipeline's response to white noise is read to ~3 %
PROBE_FACTOR = 5.0
#: seed of the probe noise (the measured densities are reproducible)
PROBE_SEED = 20261215
#: a gyro axis whose one-epoch density is below this fraction of the model's flexure share
#: there flexes less than the model says (a realisation of the model itself scatters by a
#: few % over a 30-s record; half the model's variance is a sigma 0.7 times the model's)
FLEXURE_ABSENT_FRACTION = 0.5
#: what the noise note adds when the flexure model's share was taken out
FLEXURE_NOISE_NOTE = ("; the flexure model's share taken out (densities from one-epoch differences of the "
                      "per-epoch estimates, an ARW hidden under the flexure rate at most the statistic's standard "
                      "error; R without the flexure's attitude share)")


def flexure_autocovariance(lag_s, flex: dict) -> np.ndarray:
    """R_theta(lag) (L, 3) per body axis, rad^2: the stationary autocovariance of the
    flexure model flex (:func:`flexure_model`) at the lags lag_s (L,) s,
    sigma^2 aligner.estimators.windowed.flexure.flexure_correlation."""
    from .windowed.flexure import flexure_correlation

    lag = np.atleast_1d(np.asarray(lag_s, dtype=float))
    om, ze, sig = (np.broadcast_to(np.asarray(flex[k], dtype=float), (3,)) for k in ("omega_radps", "zeta", "sigma_rad"))
    return np.stack([sig[i] ** 2 * flexure_correlation(lag, om[i] / (2.0 * math.pi), ze[i]) for i in range(3)],
                    axis=-1)


def combination_variance(offsets_s, coeffs, flex: dict) -> np.ndarray:
    """(3,) variance per axis of sum_i c_i theta(t + o_i) for the flexure model flex:
    sum_ij c_i c_j R_theta(o_i - o_j), rad^2 (offsets_s (n,) s, coeffs (n,))."""
    o = np.asarray(offsets_s, dtype=float)
    c = np.asarray(coeffs, dtype=float)
    r = flexure_autocovariance((o[:, None] - o[None, :]).ravel(), flex).reshape(len(o), len(o), 3)
    return np.einsum("i,j,ijk->k", c, c, r)


def flexure_density_share(flex: dict, h_s: float, f_b_mps2) -> np.ndarray:
    """(6,) what the flexure adds to the one-epoch Allan density squared (h AVAR, the
    units of aligner.estimators.differential.noise_density) of the differential method's per-epoch
    estimates (acc m^2/s^3, gyro rad^2/s) at epoch step h_s, from the model alone.

    Gyro: the per-epoch estimate carries theta' as the central difference of theta,
    (theta_k+1 - theta_k-1) / 2h, so its first difference is (theta_k+2 - theta_k+1 -
    theta_k + theta_k-1) / 2h: :func:`combination_variance` / (4 h^2), halved (AVAR).
    Acc: the estimate carries -theta x f (f the body specific force at the epoch,
    f_b_mps2 (N, 3) along the record); the first difference of its axis x, f_y theta_z -
    f_z theta_y, has, theta independent of f and per axis, (f_y,k+1^2 + f_y,k^2)
    R(0) - 2 f_y,k+1 f_y,k R(h) from theta_z and the like from theta_y: averaged over
    the record's steps, halved, times h."""
    h = float(h_s)
    g = combination_variance(np.array([2.0, 1.0, 0.0, -1.0]) * h, [1.0, -1.0, -1.0, 1.0], flex) / (8.0 * h)
    r = flexure_autocovariance([0.0, h], flex)                         # (2, 3)
    f = np.asarray(f_b_mps2, dtype=float)
    a, b = f[1:], f[:-1]
    sq = np.mean(a ** 2 + b ** 2, axis=0)                              # (3,) per f axis
    cross = np.mean(a * b, axis=0)
    var_f_th = sq[:, None] * r[0][None, :] - 2.0 * cross[:, None] * r[1][None, :]   # [f axis, theta axis]
    acc = np.array([var_f_th[1, 2] + var_f_th[2, 1], var_f_th[0, 2] + var_f_th[2, 0], var_f_th[0, 1] + var_f_th[1, 0]])
    return np.r_[0.5 * h * acc, g]


def one_epoch_density2(out) -> tuple[np.ndarray, int]:
    """(h AVAR (6,) at one-epoch clusters of the per-epoch estimates of a differential
    pass out, inside its feedback segments less aligner.estimators.differential.SEGMENT_END_EPOCHS
    at either end; the number of differences per axis)."""
    raw = raw_estimates(out)
    t = np.asarray(out.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    edges = sorted(set(int(i) for i in out.segment_starts)) + [len(t)]
    d = [np.diff(raw[a + SEGMENT_END_EPOCHS:b - SEGMENT_END_EPOCHS], axis=0)
         for a, b in zip(edges[:-1], edges[1:]) if b - a > 2 * SEGMENT_END_EPOCHS + 1]
    if not d:
        return np.full(6, np.nan), 0
    steps = np.concatenate(d)
    return 0.5 * h * np.mean(steps ** 2, axis=0), len(steps)


def flexure_white_density(master: MasterData, slave: ImuData, first_pass, flex: dict,
                          settings=None) -> tuple[np.ndarray, dict] | None:
    """(white, flex_used): white (6,) the slave's white-noise densities (acc m/s/sqrt(s),
    gyro rad/sqrt(s)) under the modelled flexure flex (:func:`flexure_model`), from the
    differential pass first_pass (run with settings) on master, slave, and flex_used the
    model as taken out (sigma 0 on the axes found not to flex, below); None where the
    record cannot give them (the caller keeps the plain Allan densities).

    At NOISE_CLUSTER_S the flexure dwarfs the white noise in the per-epoch estimates (2 Hz,
    1 mrad: theta' ~ 1e4 times a tactical ARW in variance, theta x g ~ 250 times its VRW),
    far below the Allan variance's own scatter. At one-epoch clusters (FLEXURE_CLUSTER_EPOCHS)
    the smooth tilt is a fraction of the white noise there, and the model's share of it
    (:func:`flexure_density_share`, exact for the model) is taken out of what the record
    measures (:func:`one_epoch_density2`): N^2 = (n2 - share) / s, s the pipeline's
    response to white noise at that cluster (the differentiator's stencil and the INS's
    sample weighting: ~0.16 for the central difference), measured on the same record by a
    probe pass with white noise of PROBE_FACTOR times the one-epoch density added
    (seeded: PROBE_SEED), s = (n2_probe - n2) / probe^2. Where the remainder is below the
    statistic's own standard error, n2 sqrt(2 / n) (the gyro under a 1-mrad flexure: its
    ARW is hidden at every cluster), that standard error is taken: an upper bound of what
    the record can hide, so the filter's sigma stays conservative by at most that. Where a
    gyro axis holds less than FLEXURE_ABSENT_FRACTION of the model's flexure rate share, the record does not flex as the model says on that axis (or at all): that axis's
    angle is taken out of nothing (gyro and acc alike), so a flexure model set on a rigid
    mount leaves the plain one-epoch densities, not a density taken out twice."""
    n2, n = one_epoch_density2(first_pass)
    if n < 10 or not np.all(np.isfinite(n2)) or np.any(n2 <= 0):
        return None
    t = np.asarray(first_pass.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    floor = n2 * math.sqrt(2.0 / n)             # the one-epoch statistic's standard error
    share = flexure_density_share(flex, h, first_pass.slave_f_b_mps2)
    # an axis whose gyro holds significantly less than the model's flexure rate (the
    # record flexes less than the model says, or not at all): its flexure is taken out of
    # nothing (the plain one-epoch densities there: conservative, exact without flexure)
    absent = n2[3:] < FLEXURE_ABSENT_FRACTION * share[3:]
    if np.any(absent):
        flex = {**flex, "sigma_rad": np.where(absent, 0.0, flex["sigma_rad"])}
        share = flexure_density_share(flex, h, first_pass.slave_f_b_mps2)
    probe2 = PROBE_FACTOR ** 2 * n2
    rng = np.random.default_rng(PROBE_SEED)
    f_s, w_s = np.asarray(slave.f_b_mps2, dtype=float), np.asarray(slave.w_ib_b_radps, dtype=float)
    std = np.sqrt(probe2 / h)
    noisy = replace(slave, f_b_mps2=f_s + std[:3] * rng.standard_normal(f_s.shape),
                    w_ib_b_radps=w_s + std[3:] * rng.standard_normal(w_s.shape))
    try:
        n2p, _ = one_epoch_density2(differential_run(master, noisy, settings))
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None
    resp = (n2p - n2) / probe2
    if not np.all(np.isfinite(resp)) or np.any(resp <= 0):
        return None
    return np.sqrt(np.maximum(n2 - share, floor) / resp), flex


def record_flexure(s: KalmanSettings) -> dict | None:
    """The flexure model whose share :func:`noise_from_record` takes out of what the record
    measures: flexure_model(s) when the filter models the flexure (flexure="gauss-markov"),
    else None (the record's noise is all the slave's)."""
    return flexure_model(s) if s.flexure == "gauss-markov" else None


def fill_measurement_noise(s: KalmanSettings, master: MasterData, slave: ImuData,
                           rec: RecordNoise | None = None) -> KalmanSettings:
    """s with the measurement noise settings left None (MEASUREMENT_NOISE_NAMES) measured
    from the record (rec, or :func:`noise_from_record` at s.measurement_rate_hz), floored
    at the densities the filter uses (given, the grade's, else the record's); s itself
    when all are given. A record the first pass refuses takes MEASUREMENT_NOISE_FALLBACK
    (the filter itself then says what is wrong with the record)."""
    missing = [k for k in MEASUREMENT_NOISE_NAMES if getattr(s, k) is None]
    if not missing:
        return s
    if rec is None:
        try:
            rec = noise_from_record(master, slave, s.measurement_rate_hz, flexure=record_flexure(s))
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            rec = None
    if rec is None:
        sig = dict(MEASUREMENT_NOISE_FALLBACK)
    else:
        rate = 1.0 / float(np.median(np.diff(np.asarray(slave.t_s, dtype=float))))
        g = grade_noise(s.grade, rate) if s.grade is not None else {}
        vrw = s.vrw_mps_rts if s.vrw_mps_rts is not None else g.get("vrw_mps_rts", rec.vrw_mps_rts)
        arw = s.arw_rad_rts if s.arw_rad_rts is not None else g.get("arw_rad_rts", rec.arw_rad_rts)
        sig = measurement_sigmas_from_record(rec, vrw, arw)
    return replace(s, **{k: sig[k] for k in missing})


@dataclass
class KalmanOutput:
    """What the filter computed. t_s (M,) measurement epochs (t0 first, the prior);
    bias_acc_mps2, bias_gyro_radps (M, 3) estimates (total: fed-back part plus state);
    sigma_* (M, 3); misalignment_rad, sigma_misalignment_rad (M, 3) rad and lever_arm_m,
    sigma_lever_arm_m (M, 3) m, body axes, or None when not estimated;
    nis (M,) normalised innovation squared at each update (NaN at t0), its dimension
    nis_dof; P_final (n, n) the final covariance (physical units) of the states kept,
    state_index (n,) their indices in the full state (aligner.generated.kalman_state: the
    N_BASE first always, then MU, LEVER when estimated); prior_sigma (n,); feedback_at_s: feedback epochs (last pass);
    passes: how many passes ran; settings. All of the last pass."""

    t_s: np.ndarray
    bias_acc_mps2: np.ndarray
    bias_gyro_radps: np.ndarray
    sigma_bias_acc_mps2: np.ndarray
    sigma_bias_gyro_radps: np.ndarray
    misalignment_rad: np.ndarray | None
    sigma_misalignment_rad: np.ndarray | None
    lever_arm_m: np.ndarray | None
    sigma_lever_arm_m: np.ndarray | None
    nis: np.ndarray
    nis_dof: int
    P_final: np.ndarray
    prior_sigma: np.ndarray
    state_index: np.ndarray
    feedback_at_s: np.ndarray
    passes: int
    settings: KalmanSettings
    #: (M, 6) SYM_ORDER entries of M_a, M_g (NaN sigma where not estimated), or None;
    #: flexure_rad (M, 3) the flexure angle's estimate, or None (derive/kalman.py)
    axis_matrix_acc: np.ndarray | None = None
    sigma_axis_matrix_acc: np.ndarray | None = None
    axis_matrix_gyro: np.ndarray | None = None
    sigma_axis_matrix_gyro: np.ndarray | None = None
    flexure_rad: np.ndarray | None = None
    sigma_flexure_rad: np.ndarray | None = None


# ------------------------------------------------------------------------ filter pieces
def series_discretise(f, g, q_psd, dt_s) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Qd (M, n, n) of F (M, n, n), G (M, n, w) held constant over steps dt_s (M,),
    w white of PSD q_psd (w,): derive/kalman.py's truncated series, Phi = I + F dt +
    (F dt)^2/2, Qd = Qc dt + (F Qc + Qc F^T) dt^2/2 with Qc = G diag(q) G^T (local error
    O(dt^3)). The C filter (c/aligner_kf.c) evaluates the same series."""
    dt = np.asarray(dt_s, dtype=float)
    qc = np.einsum("kij,j,klj->kil", g, np.asarray(q_psd, dtype=float), g)
    fdt = f * dt[:, None, None]
    phi = np.eye(f.shape[-1]) + fdt + fdt @ fdt / 2
    fq = f @ qc
    qd = qc * dt[:, None, None] + (fq + np.swapaxes(fq, 1, 2)) * (dt**2 / 2)[:, None, None]
    return phi, qd


def extended(s: KalmanSettings) -> bool:
    """True when the settings ask for the axis matrices or the flexure: the bias and
    axis-matrix states are then the raw sensor's additive errors (module docstring) and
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


def discrete_model(nav: NavSolution, f_b_mps2, w_ib_b_radps, samples: str, q_psd, keep,
                   flex: dict, signal=None, correction=None) -> tuple[np.ndarray, np.ndarray]:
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
    are constants or, for the flexure, kept or dropped together; derive/kalman.py)."""
    t = np.asarray(nav.t_s, dtype=float)
    dt = np.diff(t)
    rpy = np.asarray(nav.rpy_rad, dtype=float)
    rpy_mid = rpy[:-1] + 0.5 * wrap_pi(rpy[1:] - rpy[:-1])
    v_mid = 0.5 * (nav.v_ned_mps[:-1] + nav.v_ned_mps[1:])
    lat_mid = 0.5 * (nav.lat_rad[:-1] + nav.lat_rad[1:])
    h_mid = 0.5 * (nav.h_m[:-1] + nav.h_m[1:])
    f_mid = _midpoint_imu(np.asarray(f_b_mps2, dtype=float), samples)
    w_mid = _midpoint_imu(np.asarray(w_ib_b_radps, dtype=float), samples)
    m = len(dt)
    om, ze = np.broadcast_to(flex["omega_radps"], (m, 3)), np.broadcast_to(flex["zeta"], (m, 3))
    f, g = _gen.kalman_jacobians(rpy_mid, v_mid, lat_mid, h_mid, f_mid, w_mid, om, ze)
    if signal is not None:
        fs = _midpoint_imu(np.asarray(signal[0], dtype=float), samples)
        ws = _midpoint_imu(np.asarray(signal[1], dtype=float), samples)
        f_sig, _ = _gen.kalman_jacobians(rpy_mid, v_mid, lat_mid, h_mid, fs, ws, om, ze)
        f[:, :, M_A.start:] = f_sig[:, :, M_A.start:]
    if correction is not None:
        c_bn = dcm_from_euler(rpy_mid)
        for a_mat, rows, b, mm, n in ((correction[0], DV, B_A, M_A, S.N_ACC), (correction[1], EPS, B_G, M_G, S.N_GYRO)):
            t_n = c_bn @ np.asarray(a_mat, dtype=float) @ np.swapaxes(c_bn, 1, 2)
            f[:, rows, b] = t_n @ f[:, rows, b]
            f[:, rows, mm] = t_n @ f[:, rows, mm]
            g[:, rows, n] = t_n @ g[:, rows, n]
    q = np.asarray(q_psd, dtype=float)
    phi, qd = series_discretise(f[:, keep[:, None], keep[None, :]], g[:, keep, :], q, dt)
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


def _position_ned_m(lat_m, h_m, dp) -> np.ndarray:
    rn, re = radii_m(lat_m)
    return np.array([(rn + h_m) * dp[0], (re + h_m) * math.cos(lat_m) * dp[1], -dp[2]])


def joseph_update(x, p, h, r_diag, innov):
    """One measurement update (Joseph form, symmetrised). x (n,), p (n, n), h (m, n),
    r_diag (m,), innov (m,) = z - h x. Returns x, p, nis (innov^T S^-1 innov)."""
    s = h @ p @ h.T + np.diag(r_diag)
    s = 0.5 * (s + s.T)
    ph = p @ h.T
    k = np.linalg.solve(s, ph.T).T
    x = x + k @ innov
    ikh = np.eye(len(x)) - k @ h
    p = ikh @ p @ ikh.T + (k * r_diag) @ k.T
    p = 0.5 * (p + p.T)
    nis = float(innov @ np.linalg.solve(s, innov))
    return x, p, nis


# ------------------------------------------------------------------------ the filter

@dataclass(frozen=True)
class FilterConstants:
    """What the filter runs with besides the settings, from the IMU step and the start:
    stride (IMU epochs between updates), feedback_stride (epochs between feedbacks, a
    multiple of stride; 0 = feedforward), q_psd (aligner.generated.kalman_state noise
    layout: VRW^2, ARW^2, bias random walks^2), prior_full (N_STATE,) prior sigmas."""

    stride: int
    feedback_stride: int
    q_psd: np.ndarray
    prior_full: np.ndarray


def filter_constants(s: KalmanSettings, dt_s: float, lat0_rad: float, h0_m: float) -> FilterConstants:
    """The filter's constants for an IMU step dt_s (s; the record's median step) and a
    start at latitude lat0_rad, height h0_m (the prior of dp is the position sigma in
    radians there). Used by run() and by the online filter (aligner.online)."""
    rate = 1.0 / dt_s
    if s.measurement_rate_hz > rate * (1 + 1e-9):
        raise ValueError(f"measurement_rate_hz {s.measurement_rate_hz:g} exceeds the slave rate {rate:g} Hz")
    stride = max(1, int(round(rate / s.measurement_rate_hz)))
    fb = max(1, int(round(s.feedback_interval_s / (stride * dt_s)))) * stride if s.mode == "feedback" else 0
    if s.grade is None:
        missing = [k for k in NO_GRADE_NEEDS if getattr(s, k) is None]
        if missing:
            raise ValueError(f"the Kalman filter needs its noise and bias prior: give a grade, or {', '.join(missing)} "
                             "(aligner.estimate(method='kalman') measures them from the record when no grade is "
                             "given)")
        g = {}
    else:
        g = grade_noise(s.grade, rate)
    arw = g["arw_rad_rts"] if s.arw_rad_rts is None else KS.vec3(s.arw_rad_rts)
    vrw = g["vrw_mps_rts"] if s.vrw_mps_rts is None else KS.vec3(s.vrw_mps_rts)
    q_psd = np.zeros(S.N_NOISE)
    q_psd[S.N_ACC], q_psd[S.N_GYRO] = vrw**2, arw**2
    q_psd[S.U_ACC] = KS.vec3(s.rw_bias_acc_mps2_rts)**2
    q_psd[S.U_GYRO] = KS.vec3(s.rw_bias_gyro_radps_rts)**2
    fl = flexure_model(s)
    q_psd[S.U_FLEX] = fl["q_psd"]           # drives theta' only: no effect unless the flexure is kept
    sig_bg = g["bias_gyro_radps"] if s.sigma_bias_gyro_radps is None else KS.vec3(s.sigma_bias_gyro_radps)
    sig_ba = g["bias_acc_mps2"] if s.sigma_bias_acc_mps2 is None else KS.vec3(s.sigma_bias_acc_mps2)
    # initial errors of the transfer = the master's: its attitude, velocity, position sigma
    rn0, re0 = radii_m(lat0_rad)
    meas = measurement_sigmas(s)          # None (no record here): the fallback
    sp_m = meas["sigma_position_m"]
    prior_full = np.empty(S.N_STATE)
    prior_full[EPS], prior_full[DV] = meas["sigma_attitude_rad"], meas["sigma_velocity_mps"]
    prior_full[DP] = [sp_m / (rn0 + h0_m), sp_m / ((re0 + h0_m) * math.cos(lat0_rad)), sp_m]
    prior_full[B_A], prior_full[B_G] = sig_ba, sig_bg
    prior_full[MU], prior_full[LEVER] = KS.vec3(s.sigma_misalignment_rad), KS.vec3(s.sigma_lever_arm_m)
    sym = np.r_[np.full(3, s.sigma_scale_factor), np.full(3, s.sigma_axis_misalignment)]
    prior_full[M_A], prior_full[M_G] = sym, sym
    prior_full[THETA], prior_full[THETA_DOT] = fl["sigma_rad"], fl["sigma_rate_radps"]
    return FilterConstants(stride, fb, q_psd, prior_full)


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


@dataclass(frozen=True)
class KalmanStart:
    """A prior for the filter's unknown states from earlier segments: state_index (m,)
    indices in the full state (aligner.generated.kalman_state: B_A, B_G, then MU, LEVER
    when estimated), mean (m,) and covariance (m, m), physical units (m/s^2, rad/s,
    rad, m)."""

    state_index: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray

    @property
    def mean_full(self) -> np.ndarray:
        """The mean as a full state vector (N_STATE,), zero elsewhere."""
        out = np.zeros(S.N_STATE)
        out[self.state_index] = np.where(np.isfinite(self.mean), self.mean, 0.0)
        return out


#: epochs count as at or after a measurement edge within this fraction of the interval
#: (float rounding of t_0 + i interval against a recorded epoch)
SCHEDULE_TOLERANCE = 1e-6


def measurement_epochs(t_s, stride: int, dt_s: float) -> tuple[np.ndarray, float]:
    """(meas (N,) booleans: the update epochs, interval s: 0 for the uniform schedule).

    On a uniform grid (aligner.core.samples.is_uniform) every `stride`-th epoch, as before.
    Otherwise the schedule follows time: an update at the first epoch at or after each
    edge t_0 + i stride dt_s, i = 1, 2, ... (dt_s the median step), an epoch counting
    as at an edge within SCHEDULE_TOLERANCE of the interval; the C filter decides the
    same way, sample by sample (c/aligner_kf.c), from the same floor((t - t_0 + tol) /
    interval). stride 1: every epoch (the interval is still returned on a non-uniform
    grid: it tells the C filter the grid is not uniform, :func:`_at_epochs`)."""
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    meas = np.zeros(n, dtype=bool)
    if is_uniform(t):
        meas[stride::stride] = True
        return meas, 0.0
    interval = stride * dt_s
    if stride <= 1:
        meas[1:] = True
        return meas, float(interval)
    count = np.floor((t - t[0] + SCHEDULE_TOLERANCE * interval) / interval)
    meas[1:] = np.diff(count) > 0
    return meas, float(interval)


def feedback_epochs(meas: np.ndarray, stride: int, feedback_stride: int) -> np.ndarray:
    """The epochs of the feedbacks (before the record's last epoch): every
    feedback_stride / stride-th update epoch (every feedback_stride-th epoch on the
    uniform schedule); none in feedforward (feedback_stride 0)."""
    n = len(meas)
    if not feedback_stride:
        return np.array([], dtype=int)
    every = feedback_stride // stride
    upd = np.flatnonzero(meas)
    out = upd[every - 1::every]
    return out[out < n - 1]




def bridged_steps(bridged, samples: str) -> np.ndarray:
    """(N-1,) booleans: the steps [t_k, t_k+1] a bridged sample enters (the steps whose
    variance factor aligner.records.gaps.bridged_step_variance puts above 1: instant samples
    enter the two steps either side, mean-prev sample k the step k-1, mean-next sample k
    the step k). Empty without a flagged sample. The filter gives such a step the whole
    BRIDGED_VARIANCE_FACTOR (:func:`bridged_psd`), an instant step's too."""
    v = bridged_step_variance(bridged, samples)
    if v is None:
        return np.zeros(0, dtype=bool)
    return v > 1.0


def bridged_psd(q_psd) -> np.ndarray:
    """The process-noise densities of a step a bridged sample enters: the white noises
    (VRW, ARW) times aligner.records.gaps.BRIDGED_VARIANCE_FACTOR; the bias random walks unchanged."""
    q = np.array(q_psd, dtype=float)
    f = BRIDGED_VARIANCE_FACTOR
    q[S.N_ACC] *= f
    q[S.N_GYRO] *= f
    return q


def run(master: MasterData, slave: ImuData, settings: KalmanSettings | None = None,
        start_prior: KalmanStart | None = None, schedule: str = "time") -> KalmanOutput:
    """The filter on a master record and a slave IMU record (docs/methods/kalman.md).

    master: MasterData (resampled to the slave's epochs if they differ, see
    aligner.records.epochs.common_epochs). slave: ImuData (body axes; f m/s^2, w rad/s); its
    steps may be non-uniform (every step is propagated with its own dt, the updates
    follow time: :func:`measurement_epochs`) and it may carry bridged flags (the steps a
    bridged sample enters get BRIDGED_VARIANCE_FACTOR times the white-noise process
    noise: :func:`bridged_steps`). start_prior: the bias (and misalignment, lever-arm) states'
    prior from earlier segments (:class:`KalmanStart`), else zero with the settings'
    prior sigmas. schedule: "time" (the default: by time on a non-uniform grid) or "index"
    (every stride-th epoch whatever the steps: the causal online filter's rule,
    aligner.online). Raises InputError when the records do not overlap or hold less than
    one measurement interval.
    """
    s = settings or KalmanSettings()
    bridged_full = slave.bridged
    t_full = np.asarray(slave.t_s, dtype=float)
    master, slave = common_epochs(master, slave)
    s = fill_measurement_noise(s, master, slave)       # R left None: measured from the record
    t = np.asarray(slave.t_s, dtype=float)
    n = len(t)
    nav = master.nav
    dt_med = float(np.median(np.diff(t)))
    fc = filter_constants(s, dt_med, float(nav.lat_rad[0]), float(nav.h_m[0]))

    bridged = flags_on(bridged_full, t_full, t)
    stride, q_psd, prior_full, sig_bg = fc.stride, fc.q_psd, fc.prior_full, fc.prior_full[B_G]
    require_duration(slave, stride * dt_med * (1 - 1e-9), f"Kalman filter's measurement interval ({stride} samples)")
    keep = state_index(s)
    ns = len(keep)
    has_mu, has_r = bool(s.estimate_misalignment), bool(s.estimate_lever_arm)
    ext = extended(s)
    flex = flexure_model(s)
    signal = model_signal(master, slave) if ext else None
    has_ma = bool(np.any((keep >= M_A.start) & (keep < M_A.stop)))
    has_mg = bool(np.any((keep >= M_G.start) & (keep < M_G.stop)))
    prior = prior_full[keep]
    d = prior                      # scaling: x = d * x_s (reduced state)
    # entries no feedback removes: the lever arm (nothing in the slave removes it) and the
    # flexure (the wing's state, not an error of the slave INS)
    lever_red = np.flatnonzero(((keep >= LEVER.start) & (keep < LEVER.stop)) | (keep >= THETA.start))

    parts = s.measurement_list()
    sigmas = measurement_sigmas(s)
    r_parts = {"velocity": sigmas["sigma_velocity_mps"], "attitude": sigmas["sigma_attitude_rad"],
               "position": sigmas["sigma_position_m"]}
    r_diag = np.concatenate([np.full(3, r_parts[k] ** 2) for k in parts])

    # epochs: measurements every `stride` samples (on a non-uniform grid: the first epoch
    # at or after each multiple of the interval); feedback every whole number of them
    if schedule not in ("time", "index"):
        raise ValueError(f"schedule must be 'time' or 'index', got {schedule!r}")
    if schedule == "time":
        meas, interval_s = measurement_epochs(t, stride, dt_med)
    else:
        meas, interval_s = np.zeros(n, dtype=bool), 0.0
        meas[stride::stride] = True
    fb = fc.feedback_stride
    fb_epochs = feedback_epochs(meas, stride, fb)
    bounds = sorted(set([0] + [int(k) for k in fb_epochs] + [n - 1]))
    q_scale = bridged_steps(bridged, slave.samples)

    first_interval_s = t[bounds[1]] - t[0]
    n_passes = s.passes
    if n_passes is None:
        if start_prior is not None:
            # the IMU starts corrected by the prior's mean: what is left before the first
            # feedback is the prior's spread, not the settings' (a segment after the first)
            g = np.asarray(start_prior.state_index)
            sd = np.sqrt(np.abs(np.diag(np.asarray(start_prior.covariance, dtype=float))))
            known = (g >= B_G.start) & (g < B_G.stop) & np.isfinite(sd)
            left = sig_bg.copy()
            left[g[known] - B_G.start] = np.minimum(left[g[known] - B_G.start], sd[known])
            sig_bg = left
        n_passes = automatic_passes(s, sig_bg, first_interval_s)

    run_backend = backend_function("kalman", s.backend)     # None: the Python filter below
    if run_backend is not None:
        if start_prior is not None:
            raise ValueError("the C Kalman filter starts from its settings' prior only (backend='c' estimates each "
                             "segment on its own; aligner.estimators.kalman.estimate_segment combines them)")
        return KalmanOutput(**run_backend(master, slave, s, stride=stride, feedback_stride=fb, q_psd=q_psd,
                                          prior_full=prior_full, keep=keep, parts=parts, n_passes=n_passes,
                                          measurement_interval_s=interval_s, feedback_epochs=fb_epochs,
                                          flexure=flex, signal=signal))
    streaming = s.ins == "streaming"
    p0, m0 = _initial_covariance(prior_full, keep, nav, slave, has_r, start_prior)
    p0 = p0 / np.outer(d, d)
    # (gyro, acc, mu) the IMU is corrected by at the start: the prior's mean (zero by default)
    corr0 = (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(6), np.zeros(6)) if start_prior is None else (
        start_prior.mean_full[B_G].copy(), start_prior.mean_full[B_A].copy(),
        start_prior.mean_full[MU].copy(), start_prior.mean_full[M_A].copy(), start_prior.mean_full[M_G].copy())
    for pass_no in range(n_passes):
        corr_g, corr_a, corr_mu, corr_ma, corr_mg = (c.copy() for c in corr0)
        x = np.zeros(ns)
        if start_prior is not None:
            # the prior's mean stays the prior's whatever the linearisation point (corr0):
            # the states hold what is not yet in the correction
            mean = m0.copy()
            mean[B_G] -= corr_g
            mean[B_A] -= corr_a
            mean[MU] -= corr_mu
            mean[M_A] -= corr_ma
            mean[M_G] -= corr_mg
            x = mean[keep] / d
        p = p0.copy()                  # the prior covariance, scaled
        start, q_start = nav.at(0), None      # q_start: the restart's attitude quaternion (w, x, y, z)
        est0 = np.zeros(S.N_STATE)
        est0[B_G], est0[B_A], est0[MU] = corr_g, corr_a, corr_mu
        est0[M_A], est0[M_G] = corr_ma, corr_mg
        sig0 = np.full(S.N_STATE, np.nan)
        sig0[keep] = prior
        rows_t, rows_est, rows_sig, rows_nis = [t[0]], [est0], [sig0], [np.nan]
        feedback_at = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            seg = slice(a, b + 1)
            rot_mu = Rotation.from_rotvec(corr_mu).as_matrix()        # C_sb_hat^T
            if ext:
                # f = C_sb_hat^T (I + M_a_hat)^-1 (f_s - b_a_hat), w likewise (docs/sensor-model.md)
                ia = np.linalg.inv(np.eye(3) + sym_to_matrix(corr_ma))
                ig = np.linalg.inv(np.eye(3) + sym_to_matrix(corr_mg))
                f_c = (slave.f_b_mps2[seg] - corr_a) @ (rot_mu @ ia).T
                w_c = (slave.w_ib_b_radps[seg] - corr_g) @ (rot_mu @ ig).T
            else:
                f_c = (slave.f_b_mps2[seg] - corr_a) @ rot_mu.T
                w_c = (slave.w_ib_b_radps[seg] - corr_g) @ rot_mu.T
            w_pt = _at_epochs(w_c, slave.samples, t[seg])
            if streaming:
                sol, q_sol = integrate_streaming(t[seg], f_c, w_c, start, imu_samples=slave.samples, gravity=s.gravity,
                                                 q0_wxyz=q_start, return_quaternions=True)
            else:
                sol, q_sol = integrate(t[seg], f_c, w_c, start, imu_samples=slave.samples, q0_wxyz=q_start, gravity=s.gravity,
                                       return_quaternions=True)
            mnav = NavSolution(nav.t_s[seg], nav.rpy_rad[seg], nav.v_ned_mps[seg], nav.lat_rad[seg],
                               nav.lon_rad[seg], nav.h_m[seg])
            for c0 in range(0, b - a, _BLOCK_STEPS):
                c1 = min(c0 + _BLOCK_STEPS, b - a)
                sub = NavSolution(*(arr[c0:c1 + 1] for arr in (mnav.t_s, mnav.rpy_rad, mnav.v_ned_mps,
                                                               mnav.lat_rad, mnav.lon_rad, mnav.h_m)))
                sig_blk = None if signal is None else tuple(x[seg][c0:c1 + 1] for x in signal)
                corr = (rot_mu @ ia, rot_mu @ ig) if ext else None
                phi, qd = discrete_model(sub, f_c[c0:c1 + 1], w_c[c0:c1 + 1], slave.samples, q_psd, keep, flex,
                                         sig_blk, corr)
                steps = q_scale[a + c0:a + c1]
                if steps.any():
                    # a bridged sample's step: its white noise BRIDGED_VARIANCE_FACTOR times as large
                    # (Qd is linear in the densities; the block is formed again with them scaled)
                    j_b = np.flatnonzero(steps)
                    qd[j_b] = discrete_model(sub, f_c[c0:c1 + 1], w_c[c0:c1 + 1], slave.samples, bridged_psd(q_psd),
                                             keep, flex, sig_blk, corr)[1][j_b]
                phi = phi * (1.0 / d)[:, None] * d[None, :]   # D^-1 Phi D
                qd = qd / np.outer(d, d)                      # D^-1 Qd D^-1
                for j in range(c1 - c0):
                    x = phi[j] @ x
                    p = phi[j] @ p @ phi[j].T + qd[j]
                    k = a + c0 + j + 1                                         # epoch reached
                    if not meas[k]:
                        continue
                    i = k - a
                    z, h = _measurement(parts, s.attitude_form, nav, k, sol, q_sol, i, w_pt[i])
                    hs = h[:, keep] * d[None, :]
                    x, p, nis = joseph_update(x, p, hs, r_diag, z - hs @ x)
                    rows_t.append(t[k])
                    tot = np.zeros(S.N_STATE)
                    tot[keep] = d * x
                    tot[B_G] += corr_g
                    tot[B_A] += corr_a
                    tot[MU] += corr_mu
                    tot[M_A] += corr_ma
                    tot[M_G] += corr_mg
                    rows_est.append(tot)
                    sig = np.full(S.N_STATE, np.nan)
                    sig[keep] = d * np.sqrt(np.clip(np.diag(p), 0.0, None))
                    rows_sig.append(sig)
                    rows_nis.append(nis)
            if s.mode == "feedback" and b < n - 1:
                est = np.zeros(S.N_STATE)
                est[keep] = d * x
                # C <- exp(-[eps x]) C, in quaternions (no Euler angles: exact at pitch +-90 deg)
                q_start = quat_mul(quat_from_rotvec(tuple(-est[EPS])), tuple(q_sol[-1]))
                dlat, dlon, dh = est[DP]
                start = NavState(rpy_rad=np.array(euler_from_quat(q_start)), v_ned_mps=sol.v_ned_mps[-1] - est[DV],
                                 lat_rad=float(sol.lat_rad[-1] - dlat), lon_rad=float(sol.lon_rad[-1] - dlon),
                                 h_m=float(sol.h_m[-1] - dh))
                # residual bias of the corrected IMU is C_sb_hat^T (b - b_hat): map it back
                if ext:
                    # ... with the axis matrices the states are the raw sensor's additive
                    # errors b - b_hat, M - M_hat (docs/methods/kalman.md): added
                    corr_g, corr_a = corr_g + est[B_G], corr_a + est[B_A]
                    corr_ma, corr_mg = corr_ma + est[M_A], corr_mg + est[M_G]
                else:
                    corr_g = corr_g + rot_mu.T @ est[B_G]
                    corr_a = corr_a + rot_mu.T @ est[B_A]
                corr_mu = corr_mu + est[MU]
                # everything is fed back but the lever arm, which no correction of the
                # slave's IMU or INS removes: it stays a state
                x_lever = x[lever_red].copy()
                x = np.zeros(ns)
                x[lever_red] = x_lever
                feedback_at.append(t[b])

        # relinearise: the next pass starts from this pass's final estimate (see docs/methods/kalman.md)
        final = rows_est[-1]
        corr0 = (final[B_G], final[B_A], final[MU], final[M_A], final[M_G])
    est = np.array(rows_est)
    sig = np.array(rows_sig)
    p_phys = p * np.outer(d, d)
    return KalmanOutput(
        t_s=np.array(rows_t), bias_acc_mps2=est[:, B_A], bias_gyro_radps=est[:, B_G],
        sigma_bias_acc_mps2=sig[:, B_A], sigma_bias_gyro_radps=sig[:, B_G],
        misalignment_rad=est[:, MU] if has_mu else None,
        sigma_misalignment_rad=sig[:, MU] if has_mu else None,
        lever_arm_m=est[:, LEVER] if has_r else None,
        sigma_lever_arm_m=sig[:, LEVER] if has_r else None,
        axis_matrix_acc=est[:, M_A] if has_ma else None, sigma_axis_matrix_acc=sig[:, M_A] if has_ma else None,
        axis_matrix_gyro=est[:, M_G] if has_mg else None, sigma_axis_matrix_gyro=sig[:, M_G] if has_mg else None,
        flexure_rad=est[:, THETA] if (s.flexure == "gauss-markov") else None,
        sigma_flexure_rad=sig[:, THETA] if (s.flexure == "gauss-markov") else None,
        nis=np.array(rows_nis), nis_dof=len(r_diag), P_final=p_phys, prior_sigma=prior,
        state_index=keep, feedback_at_s=np.array(feedback_at), passes=n_passes, settings=s)


def state_index(s: KalmanSettings) -> np.ndarray:
    """Indices in the full state (aligner.generated.kalman_state) of the states the filter
    keeps with settings s: the blocks of its configuration (configuration(): the core,
    then MU, LEVER, the axis matrices' entries and the flexure as asked), in state order."""
    offsets = S.CONFIG_OFFSETS[configuration(s)]
    return np.concatenate([np.arange(sl.start, sl.stop) for sl, at in zip(S.BLOCKS.values(), offsets) if at >= 0])


def _initial_covariance(prior_full, keep, nav: NavSolution, slave: ImuData, has_r: bool,
                        start: KalmanStart | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(P0 (physical units, reduced state), the prior mean (N_STATE,)). The transfer
    copies the master's point, so the errors relative to the slave's point start at the
    master's error minus the lever-arm offsets, x0 = n - (what the measurements would
    show of r): eps0 = n_eps - H_att,r r, dv0 = n_v - H_vel,r r, dp0 = n_p - D^-1 C r (D
    the dp block of H_position). Without the lever arm, diagonal. start: the unknowns'
    prior (mean and covariance of the bias, mu and lever-arm states) replacing the
    settings' (zero mean, prior_full sigmas); the navigation errors keep theirs."""
    p = np.diag(prior_full**2)
    mean = np.zeros(S.N_STATE)
    if start is not None:
        # entries the earlier segments did not determine (NaN) keep the settings' prior
        idx = np.asarray(start.state_index)
        ok = np.isfinite(start.mean) & np.isfinite(np.diag(start.covariance))
        cov = np.where(np.outer(ok, ok), np.nan_to_num(start.covariance), 0.0)
        cov[~ok, ~ok] = prior_full[idx[~ok]] ** 2
        p[np.ix_(idx, idx)] = cov
        mean[idx] = np.where(ok, start.mean, 0.0)
    if has_r:
        w0 = _at_epochs(np.asarray(slave.w_ib_b_radps[:2], dtype=float), slave.samples)[0]
        hv, ha, _, hp = _gen.kalman_measurement_jacobians(nav.rpy_rad[0], nav.v_ned_mps[0], nav.lat_rad[0],
                                                          nav.h_m[0], w0)
        a = np.eye(S.N_STATE)
        a[EPS, LEVER] = -ha[:, LEVER]
        a[DV, LEVER] = -hv[:, LEVER]
        a[DP, LEVER] = -np.linalg.solve(hp[:, DP], hp[:, LEVER])
        p = a @ p @ a.T
        mean = a @ mean
    return p[np.ix_(keep, keep)], mean


def _measurement(parts, attitude_form, nav: NavSolution, k: int, sol: NavSolution, q_sol, i: int, w_ib_b_radps):
    """z (m,) and H (m, N_STATE) at master epoch k / slave-INS epoch i (slave minus master);
    q_sol: the slave INS's attitude quaternions (w, x, y, z); w_ib_b_radps: the (corrected)
    slave rate there, for the lever-arm columns. The rotation-vector attitude measurement
    is formed from the quaternions, not from the slave's Euler angles, which lose digits
    near pitch +-90 deg (roll and yaw are then each the angle of two tiny numbers)."""
    rpy_m = nav.rpy_rad[k]
    hv, ha, he, hp = _gen.kalman_measurement_jacobians(rpy_m, nav.v_ned_mps[k], nav.lat_rad[k], nav.h_m[k],
                                                       w_ib_b_radps)
    zs, hs = [], []
    for part in parts:
        if part == "velocity":
            zs.append(sol.v_ned_mps[i] - nav.v_ned_mps[k])
            hs.append(hv)
        elif part == "attitude":
            if attitude_form == "rotvec":
                zs.append(np.array(rotvec_between(quat_from_euler(rpy_m), q_sol[i])))
                hs.append(ha)
            else:
                zs.append(wrap_pi(sol.rpy_rad[i] - rpy_m))
                hs.append(he)
        else:
            dp = np.array([sol.lat_rad[i] - nav.lat_rad[k], wrap_pi(sol.lon_rad[i] - nav.lon_rad[k]),
                           sol.h_m[i] - nav.h_m[k]])
            zs.append(_position_ned_m(float(nav.lat_rad[k]), float(nav.h_m[k]), dp))
            hs.append(hp)
    return np.concatenate(zs), np.vstack(hs)


# ------------------------------------------------------------------------ result

#: axis names of the full state's entries, for the result's unobservable directions
STATE_AXIS_NAMES = tuple(f"{block}_{axis}" for block, sl in (("eps", EPS), ("dv", DV), ("dp", DP), ("b_acc", B_A),
                                                            ("b_gyro", B_G), ("mu", MU), ("r", LEVER))
                         for axis in "xyz"[:sl.stop - sl.start]) + tuple(
    f"{block}_{e}" for block in ("m_acc", "m_gyro") for e in ("xx", "yy", "zz", "xy", "xz", "yz")) + tuple(
    f"{block}_{axis}" for block in ("theta", "theta_dot") for axis in "xyz")
SIGMA_NOTE = ("sigma: square root of the diagonal of the filter's covariance P (Joseph-form "
              "updates); it is as good as the noise model: the grade's (or the given) ARW/VRW, "
              "bias random walk and measurement sigmas. Lever arm, time offset, scale factors "
              "are not modelled.")


SIGMA_NOTE_EXT = ("sigma: square root of the diagonal of the filter's covariance P (Joseph-form "
                  "updates); it is as good as the noise model: the grade's (or the given) ARW/VRW, "
                  "bias random walk, measurement sigmas and, when estimated, the axis-matrix prior and "
                  "the flexure model (docs/sensor-model.md sections 5, 6). The time offset is not modelled.")


def axis_matrix_data_sigma(p_final, keep, prior, bias_prior: bool = True) -> np.ndarray:
    """The sigma (N_STATE,; inf elsewhere) each kept axis-matrix entry would have from the
    data alone: the unknowns' block of the final covariance (biases, mu, lever arm, M:
    constants, so its inverse is the prior information plus the data's, the navigation
    and flexure states marginalised) with the axis matrices' prior information taken
    out, the priors of the biases, mu and lever arm kept (they are the sensor's and the
    mounting's, not a regulariser). Entries of M whose signal is a constant (M f with f
    steady is a bias) are then undetermined whatever their prior does when two of them
    share a row (S1, f = (2, 0, -g) m/s^2: M_a xx and xz in row x), and their sigma is
    inf; alone in a row they are known as far as the bias prior goes (S2: M_a xz = b_x /
    g), unless bias_prior=False. prior: the settings' prior sigma of the
    kept states; a prior carried from earlier segments counts as data. bias_prior=False:
    the biases' prior information is taken out too, and the biases' data-only sigma is
    returned as well: an entry of M (or a bias) seen only as a bias (M f with f steady) is
    then undetermined, as the Cramer-Rao bound of the data (aligner.evaluation.observability) has it."""
    out = np.full(S.N_STATE, np.inf)
    keep = np.asarray(keep)
    u = np.flatnonzero((keep >= B_A.start) & (keep < THETA.start))
    is_m = keep[u] >= M_A.start
    if not is_m.any():
        return out
    d = np.asarray(prior, dtype=float)[u]
    ps = p_final[np.ix_(u, u)] / np.outer(d, d)
    info = np.linalg.inv(0.5 * (ps + ps.T))
    is_b = keep[u] < MU.start
    info[is_m, is_m] -= 1.0                 # the prior's information, in prior-scaled units
    if not bias_prior:
        info[is_b, is_b] -= 1.0
    w, v = np.linalg.eigh(0.5 * (info + info.T))
    # a direction the data leave undetermined has w ~ 0 (the rounding of the inverse,
    # ~1e-16 of the largest w times the conditioning, well below 1e-9 of it); an entry
    # with a share of its unit vector in those directions above 1e-6 (a component of
    # 1e-3: rounding leaves ~1e-8) is not determined, its variance infinite
    good = w > 1e-9 * max(float(w.max()), 1.0)
    var = (v[:, good] ** 2 / w[good]).sum(axis=1)
    var[(v[:, ~good] ** 2).sum(axis=1) > 1e-6] = np.inf
    sd = d * np.sqrt(var)
    out[keep[u[is_m]]] = sd[is_m]
    if not bias_prior:
        out[keep[u[is_b]]] = sd[is_b]
    return out


def _unobservable_directions(p_bias_scaled: np.ndarray, ratio: float, names) -> list:
    """Unit directions (in prior-normalised bias coordinates) whose posterior variance is
    still above ratio^2 of the prior: eigenvectors of the normalised bias covariance."""
    w, v = np.linalg.eigh(0.5 * (p_bias_scaled + p_bias_scaled.T))
    out = []
    for lam, vec in zip(w[::-1], v[:, ::-1].T):
        if lam <= ratio**2:
            break
        vec = vec * np.sign(vec[np.argmax(np.abs(vec))])
        out.append({"sigma_over_prior": float(math.sqrt(lam)),
                    "direction": {nm: float(c) for nm, c in zip(names, vec) if abs(c) > 1e-3}})
    return out


def kalman_align(master: MasterData, slave: ImuData, settings: KalmanSettings | dict | None = None,
                 noise_source: str | None = None, start_prior: KalmanStart | None = None):
    """The Kalman filter as an aligner.results.result.EstimateResult (method "kalman").

    settings: KalmanSettings, a dict of its fields, or None (defaults). With no grade, the
    noise densities and the bias prior not given are measured from the record first
    (:func:`noise_from_record`); noise_source overrides the note of where the noise came
    from. start_prior: the unknown states' prior from earlier segments (:func:`run`).
    Returns the final
    biases (body axes; m/s^2, rad/s), their one-sigma, observable flags from the
    covariance, the series with sigma columns; with estimate_misalignment also mu
    (misalignment_rad, rad, body axes), with estimate_lever_arm the lever arm
    (lever_arm_m, m, body axes), each with its sigma. The KalmanOutput is attached as
    `.details` (not written to JSON).
    """
    if settings is None:
        s = KalmanSettings()
    elif isinstance(settings, KalmanSettings):
        s = settings
    else:
        s = KalmanSettings.from_kwargs(**dict(settings))
    if noise_source is None:
        noise_source = "given" if s.grade is None else f"grade {s.grade}"
    rec, dof_noise = None, None
    need_q = s.grade is None and any(getattr(s, k) is None for k in NO_GRADE_NEEDS)
    if need_q:
        rec = noise_from_record(master, slave, s.measurement_rate_hz, flexure=record_flexure(s))
    if need_q:
        assert rec is not None      # need_q: read from the record above
        unset = [k for k in NO_GRADE_NEEDS if getattr(s, k) is None]
        s = replace(s, **{k: getattr(rec, k) for k in unset})
        if "arw_rad_rts" in unset or "vrw_mps_rts" in unset:
            noise_source = ("estimated from the record: Allan variance of a differential first pass (feedback "
                            f"every {NOISE_PASS_FEEDBACK_S:g} s); bias prior {PRIOR_FACTOR:g} x what "
                            f"{PRIOR_SPAN_S:g} s of it says")
            if rec.flexure_removed:
                noise_source += FLEXURE_NOISE_NOTE
            dof_noise = rec.dof_noise
    r_given = [k for k in MEASUREMENT_NOISE_NAMES if getattr(s, k) is not None]
    s = fill_measurement_noise(s, master, slave, rec)
    measurement_source = ("given" if len(r_given) == len(MEASUREMENT_NOISE_NAMES) else
                          f"measured from the record (order-{MEASUREMENT_DIFFERENCE_ORDER} differences of a "
                          "differential pass's slave-minus-master errors at the measurement interval, the slave's own "
                          "noise taken out; floored at "
                          f"{MEASUREMENT_NOISE_FLOOR:g} of it)" + (f"; given: {', '.join(r_given)}" if r_given else ""))
    out = run(master, slave, s, start_prior)
    prior = out.prior_sigma
    keep = out.state_index
    # the biases (the base states are the first N_BASE of the reduced state too), their
    # prior and the flags
    bias = slice(B_A.start, B_G.stop)
    final_a, final_g = out.bias_acc_mps2[-1], out.bias_gyro_radps[-1]
    fsig_a, fsig_g = out.sigma_bias_acc_mps2[-1], out.sigma_bias_gyro_radps[-1]
    obs_a = fsig_a <= s.observable_ratio * prior[B_A]
    obs_g = fsig_g <= s.observable_ratio * prior[B_G]
    series = {C.TIME: out.t_s}
    # the series columns: acc x, y, z then gyro x, y, z (aligner.core.columns)
    series.update(zip(C.SERIES_BIAS, np.hstack([out.bias_acc_mps2, out.bias_gyro_radps]).T))
    series.update(zip(C.SERIES_SIGMA, np.hstack([out.sigma_bias_acc_mps2, out.sigma_bias_gyro_radps]).T))
    names = [STATE_AXIS_NAMES[i] for i in keep[bias.start:]]
    sl = slice(bias.start, len(keep))
    p_norm = out.P_final[sl, sl] / np.outer(prior[sl], prior[sl])
    nis_ok = out.nis[np.isfinite(out.nis)]
    extra = {
        "sigma_note": SIGMA_NOTE if not extended(s) else SIGMA_NOTE_EXT,
        "observable_note": (f"an axis is observable when its final sigma is at most {s.observable_ratio:g} of "
                            "its prior sigma; unobservable axes are NaN (the filter's values are in "
                            "filter_*)" + ("; with the axis matrices, an entry of M is observable when the data "
                                           "alone (the priors of M and of the biases taken out) determine it to that "
                                           "ratio, and a bias the data give no information of its own (b + M f with "
                                           "f steady) is unobservable" if extended(s) and (s.estimate_scale_factor or
                                                                                         s.estimate_axis_misalignment)
                                           else "")),
        "filter_bias_gyro_radps": final_g, "filter_bias_acc_mps2": final_a,
        "prior_sigma_bias_gyro_radps": prior[B_G], "prior_sigma_bias_acc_mps2": prior[B_A],
        "unobservable_directions": _unobservable_directions(p_norm, s.observable_ratio, names),
        "mean_nis": float(nis_ok.mean()) if nis_ok.size else None, "nis_dof": out.nis_dof,
        "feedback_at_s": out.feedback_at_s,
        "passes": out.passes,
        "noise_source": noise_source,
        "measurement_noise_source": measurement_source,
        "state": "eps rad NED, dv m/s NED, dL rad, dlon rad, dh m, b_acc m/s^2, b_gyro rad/s"
                 + (", mu rad" if out.misalignment_rad is not None else "")
                 + (", lever arm m" if out.lever_arm_m is not None else "")
                 + (", M_acc (xx yy zz xy xz yz)" if out.axis_matrix_acc is not None else "")
                 + (", M_gyro" if out.axis_matrix_gyro is not None else "")
                 + (", flexure theta rad, theta' rad/s (nuisance)" if (s.flexure == "gauss-markov") else ""),
    }
    n_bridged = 0 if slave.bridged is None else int(np.count_nonzero(slave.bridged))
    if n_bridged:
        extra["bridged_note"] = (
            f"{n_bridged} bridged sample(s): the C filter propagates their steps like any other" if s.backend == "c"
            else f"{n_bridged} bridged sample(s): the white process noise of the steps they enter is "
                 f"{BRIDGED_VARIANCE_FACTOR:g} times the measured samples'")
    kw: dict = {}
    observable = {C.OBSERVABLE_BIAS_ACC: obs_a.tolist(), C.OBSERVABLE_BIAS_GYRO: obs_g.tolist()}
    for key, val, sig, lo, obs_key, skey in (
            ("misalignment_rad", out.misalignment_rad, out.sigma_misalignment_rad, MU.start,
             C.OBSERVABLE_MISALIGNMENT, "sigma_misalignment_rad"),
            ("lever_arm_m", out.lever_arm_m, out.sigma_lever_arm_m, LEVER.start, C.OBSERVABLE_LEVER_ARM,
             "sigma_lever_arm_m")):
        if val is None:
            continue
        v, sv = val[-1], sig[-1]  # type: ignore[index]  # an estimated unknown has its sigma
        at = int(np.searchsorted(keep, lo))
        pri = prior[at:at + len(v)]
        ok = sv <= s.observable_ratio * pri
        kw[key], kw[skey] = np.where(ok, v, np.nan), sv
        observable[obs_key] = ok.tolist()
        extra["filter_" + key] = v
        extra["prior_sigma_" + key] = pri
    # with the axis matrices, an entry is observable when the data alone determine it, as
    # in the Cramer-Rao bound: neither the matrices' prior (a regulariser) nor the biases'
    # (ten times what one second says) may make a combination such as b_a z - g M_a zz
    # under a steady f look determined; a bias in such a combination (no information of
    # the data's own: its data-only sigma infinite) is not observable either
    sigma_data_m = axis_matrix_data_sigma(out.P_final, keep, prior, bias_prior=False)
    if out.axis_matrix_acc is not None or out.axis_matrix_gyro is not None:
        obs_a = obs_a & np.isfinite(sigma_data_m[B_A])
        obs_g = obs_g & np.isfinite(sigma_data_m[B_G])
        observable[C.OBSERVABLE_BIAS_ACC], observable[C.OBSERVABLE_BIAS_GYRO] = obs_a.tolist(), obs_g.tolist()
    for key, val, sig, block, obs_key in (
            (C.RESULT_AXIS_MATRIX_ACC, out.axis_matrix_acc, out.sigma_axis_matrix_acc, M_A,
             C.OBSERVABLE_AXIS_MATRIX_ACC),
            (C.RESULT_AXIS_MATRIX_GYRO, out.axis_matrix_gyro, out.sigma_axis_matrix_gyro, M_G,
             C.OBSERVABLE_AXIS_MATRIX_GYRO)):
        if val is None:
            continue
        # the six SYM_ORDER entries; those not estimated have no sigma (NaN) and are unobservable
        v, sv = val[-1], sig[-1]  # type: ignore[index]  # an estimated unknown has its sigma
        pri = np.full(6, np.nan)
        kept = (keep >= block.start) & (keep < block.stop)
        pri[keep[kept] - block.start] = prior[kept]
        # observable when the data themselves determine the entry (its own and the other
        # entries' prior taken out: axis_matrix_data_sigma), to observable_ratio of its prior
        sd = np.full(6, np.inf)
        sd[keep[kept] - block.start] = sigma_data_m[keep[kept]]
        ok = np.isfinite(sv) & (sd <= s.observable_ratio * pri)
        kw[key], kw["sigma_" + key] = sym_to_matrix(np.where(ok, v, np.nan)), sym_to_matrix(sv)
        observable[obs_key] = sym_to_matrix(ok).tolist()
        extra["filter_" + key] = v
        extra["prior_sigma_" + key] = pri
    if (s.flexure == "gauss-markov"):
        fl = flexure_model(s)
        th = out.flexure_rad[1:]  # type: ignore[index]  # flexure states run: set
        extra["flexure"] = {
            "model": "second-order Gauss-Markov per body axis, theta'' = -2 zeta omega theta' - omega^2 theta + u "
                     "(docs/sensor-model.md section 6); nuisance states",
            "freq_hz": fl["omega_radps"] / (2 * math.pi), "damping": fl["zeta"], "sigma_rad": fl["sigma_rad"],
            "estimated_rms_rad": np.sqrt(np.mean(th**2, axis=0)) if len(th) else np.full(3, np.nan),
            # the angle at the record's end (body axes, rad) and its one-sigma
            "angle_rad": out.flexure_rad[-1], "sigma_angle_rad": out.sigma_flexure_rad[-1]}  # type: ignore[index]  # flexure states run: set
    return build_result(
        "kalman", bias_acc_mps2=final_a, bias_gyro_radps=final_g,
        sigma_bias_acc_mps2=fsig_a, sigma_bias_gyro_radps=fsig_g, observable=observable,
        settings={**s.to_dict(), "imu_samples": slave.samples}, series=series, extra=extra, details=out,
        consistency=nis_consistency(nis_ok, out.nis_dof, noise_source, dof_noise), **kw)


def nis_consistency(nis, nis_dof: int, noise_source: str, dof_noise: float | None = None) -> dict:
    """The consistency entry (aligner.diagnostics.consistency) of a filter run: the normalised
    innovations squared of its updates, summed, over nis_dof times their number
    (chi-square / dof when the filter's noise and model are right); noise_source says
    where the process noise came from, for the note. dof_noise: the degrees of freedom
    of a process noise measured from the same record (RecordNoise.dof_noise): the
    innovations' predicted variance then carries that estimate's scatter, and the band
    is F's (aligner.diagnostics.consistency.chi2_per_dof_band)."""
    nis = np.asarray(nis, dtype=float)
    dof = int(nis_dof) * int(nis.size)
    noise = noise_source
    return check(float(nis.sum() / dof) if dof else float("nan"), dof, "nis_per_dof",
                 f"the filter's noise ({noise}) and measurement noise",
                 "give the slave's noise (arw_rad_rts, vrw_mps_rts) or grade, or leave them out to have them "
                 "estimated; the measurement noise (sigma_velocity_mps, sigma_attitude_rad) is the master's error "
                 "(left out, it is measured from the record); an unmodelled misalignment or lever arm "
                 "(--estimate-misalignment, --estimate-lever-arm) also shows here", dof_noise=dof_noise)


#: the unknowns (aligner.records.segments.UNKNOWNS names) and their states in the filter's layout
UNKNOWN_STATES = (("bias_acc", B_A), ("bias_gyro", B_G), ("misalignment", MU), ("lever_arm", LEVER),
                  ("axis_matrix_acc", M_A), ("axis_matrix_gyro", M_G))


def segment_unknowns(s: KalmanSettings) -> tuple:
    """The unknowns the filter estimates with settings s (aligner.records.segments names; both axis
    matrices, all six entries each, when either estimate_scale_factor or
    estimate_axis_misalignment is on: the entries not estimated get zero information).
    The flexure is a nuisance, not an unknown."""
    m = s.estimate_scale_factor or s.estimate_axis_misalignment
    return ("bias_acc", "bias_gyro") + (("misalignment",) if s.estimate_misalignment else ()) + (
        ("lever_arm",) if s.estimate_lever_arm else ()) + (("axis_matrix_acc", "axis_matrix_gyro") if m else ())


def unknown_state_index(unknowns) -> np.ndarray:
    """Indices in the full state of the unknown vector's entries (aligner.records.segments order)."""
    sl = dict(UNKNOWN_STATES)
    return np.concatenate([np.arange(sl[u].start, sl[u].stop) for u in unknowns])


def scaled_inverse(m: np.ndarray) -> np.ndarray:
    """The pseudo-inverse of a symmetric positive semi-definite m (n, n) in the units of
    its own diagonal (m / sqrt(d d^T), d its diagonal), whose entries differ by orders of
    magnitude (m/s^2 against rad/s); symmetric and finite."""
    m = 0.5 * (m + m.T)
    dg = np.diag(m)
    d = np.sqrt(np.where(dg > 0, dg, 1.0))
    inv = np.linalg.pinv(m / np.outer(d, d), rcond=1e-15, hermitian=True) / np.outer(d, d)
    return 0.5 * (inv + inv.T)


def estimate_segment(master: MasterData, slave: ImuData, settings: KalmanSettings, prior=None,
                     noise_source: str | None = None):
    """The filter on one gap-free segment as an aligner.records.segments.SegmentEstimate.

    The slave INS starts from the master at the segment's first epoch (the navigation
    error states from their initial prior, :func:`_initial_covariance`). prior: the
    aligner.records.segments.Combined estimate of the segments before (x, covariance over the
    same unknown vector) or None. The Python filter starts its bias (and misalignment,
    lever-arm, axis-matrix) states from it -- from its carried state (carried_x,
    carried_covariance: every unknown the previous segment's filter carried, flagged
    observable or not) when it has one, else from x and covariance; the IMU corrected by
    its mean from the start, the covariance block its covariance, entries it leaves
    undetermined (NaN) at the settings' prior -- and returns sequential=True: x the final estimate, information
    the inverse of the unknowns' posterior covariance (:func:`scaled_inverse`), both
    carrying the prior. The C filter (backend "c") starts every segment from the
    settings' prior and returns the segment's own information, posterior minus prior
    information (sequential=False; combined by aligner.records.segments.combine), x the
    segment's estimate (its pull towards the wide prior's zero mean is the prior's
    information, negligible by construction: the prior sigma is PRIOR_FACTOR times what
    one second of data says, or the grade's bias magnitude).

    With no grade the noise comes from the segment's own record (:func:`noise_from_record`)
    unless the settings carry it (:func:`estimate_kalman` fills them in from the first
    segment's; noise_source then says so). observable: the result's flags (final sigma at
    most observable_ratio of the settings' prior sigma; with a prior carried that is the
    whole record's so far). result: the segment's EstimateResult (with a prior: the
    estimate of the record so far).
    """
    s = settings if isinstance(settings, KalmanSettings) else KalmanSettings.from_kwargs(**dict(settings))
    unknowns = segment_unknowns(s)
    idx = unknown_state_index(unknowns)
    start = None
    if prior is not None and s.backend != "c":
        if tuple(prior.unknowns) != unknowns:
            raise ValueError(f"the prior's unknowns {tuple(prior.unknowns)} are not the filter's {unknowns}")
        # the filter's own carried state when the prior is one (every unknown it carried,
        # flagged or not: an unknown not yet flagged keeps what the earlier segments said)
        carried = getattr(prior, "carried_x", None) is not None
        x0 = prior.carried_x if carried else prior.x
        p0 = prior.carried_covariance if carried else prior.covariance
        start = KalmanStart(idx, np.asarray(x0, dtype=float), np.asarray(p0, dtype=float))
    res = kalman_align(master, slave, s, noise_source=noise_source, start_prior=start)
    out = res.details
    # the unknowns the filter kept (all but the axis-matrix entries not estimated): their
    # information from the covariance, zero for the others
    kept = np.isin(idx, out.state_index)
    red = np.searchsorted(out.state_index, idx[kept])      # the kept unknowns in the reduced state
    cov = out.P_final[np.ix_(red, red)]
    info_k = scaled_inverse(cov)
    sequential = s.backend != "c"
    if not sequential:
        # the segment's own information: what the data added to the settings' prior
        # (the unknowns' prior block is diagonal: the lever arm's rows of the transfer's
        # correction are the identity, _initial_covariance)
        info_k = info_k - np.diag(1.0 / out.prior_sigma[red] ** 2)
        info_k = 0.5 * (info_k + info_k.T)
    info = np.zeros((len(idx), len(idx)))
    info[np.ix_(kept, kept)] = info_k
    ex = res.extra
    x = np.concatenate([ex["filter_bias_acc_mps2"], ex["filter_bias_gyro_radps"]]
                       + [ex["filter_" + k] for k in ("misalignment_rad", "lever_arm_m")
                          if "filter_" + k in ex])
    obs = np.concatenate([res.observable[C.OBSERVABLE_BIAS_ACC], res.observable[C.OBSERVABLE_BIAS_GYRO]]
                         + [res.observable[k] for k, u in ((C.OBSERVABLE_MISALIGNMENT, "misalignment"),
                                                          (C.OBSERVABLE_LEVER_ARM, "lever_arm"))
                            if u in unknowns])
    if "axis_matrix_acc" in unknowns:
        xm, om = [], []
        for key, okey in ((C.RESULT_AXIS_MATRIX_ACC, C.OBSERVABLE_AXIS_MATRIX_ACC),
                          (C.RESULT_AXIS_MATRIX_GYRO, C.OBSERVABLE_AXIS_MATRIX_GYRO)):
            flags = np.asarray(res.observable[okey], dtype=bool)
            vals = np.asarray(ex["filter_" + key], dtype=float)
            est = np.isfinite(ex["prior_sigma_" + key])
            xm.append(np.where(est, vals, np.nan))
            om.append(np.array([flags[i, j] for i, j in SYM_ORDER]))
        x = np.concatenate([x, *xm])
        obs = np.concatenate([obs, *om])
    return SegmentEstimate(unknowns, x, info, obs, res, sequential=sequential)


def estimate_kalman(master: MasterData, slave: ImuData, **settings):
    """aligner.estimate(method="kalman") entry: settings are KalmanSettings fields. With no
    grade, the noise densities and the bias prior are measured from the record
    (:func:`noise_from_record`); a grade, the densities or the prior override that.
    estimate_time_offset is refused (not modelled). The record goes through
    aligner.records.segments.estimate (gaps, segments, :func:`estimate_segment` on each).

    Noise measured from the record: on the first segment, and reused for the others (the
    slave's noise and the bias prior are the sensor's, not the segment's): the
    differential pass that measures them costs about as much as the filter itself
    (feedback every NOISE_PASS_FEEDBACK_S: one slave INS run a second), so measuring it
    once halves the cost of a long record; the later segments' noise_source says so."""
    from ..records.segments import estimate

    for flag in ("estimate_time_offset",):
        if settings.pop(flag, False):
            raise ValueError(f"the kalman method cannot {flag.replace('_', ' ')} (not in its state); "
                             "use --method windowed")
    s = KalmanSettings.from_kwargs(**settings)
    first: dict = {}

    def segment(m, sl, st, prior):
        if first:
            return estimate_segment(m, sl, first["settings"], prior, noise_source=first["source"])
        part = estimate_segment(m, sl, st, prior)
        # what the first segment measured from the record: the process noise and bias
        # prior (no grade) and the measurement noise (not given)
        needs = [k for k in MEASUREMENT_NOISE_NAMES if getattr(st, k) is None]
        if st.grade is None:
            needs += [k for k in NO_GRADE_NEEDS if getattr(st, k) is None]
        if needs:
            measured = {k: part.result.settings[k] for k in needs}
            first["settings"] = replace(st, **measured)
            first["source"] = part.result.extra["noise_source"] + " (of the record's first segment)"
        return part

    return estimate(master, slave, s, segment, method="kalman")
