"""The Kalman filter's noise and prior measured from the record: the grade's densities, the slave's white noise and a bias prior from a differential first pass, the master's measurement noise, and the modelled flexure's share taken out of them.

With no grade, kalman_align (aligner.estimators.kalman.method) measures what the filter
needs here: noise_from_record (densities, prior, measurement-noise variances; under a
modelled flexure flexure_white_density), fill_measurement_noise (the measurement noise left
None). The design: docs/methods/kalman.md.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ...core.columns import INSTANT
from ...core.data import ImuData, MasterData
from ...core.grades import grade as sensor_grade
from ...core.samples import is_uniform
from ...core.settings import Ins, KalmanSettings
from ..differential import (
    NOISE_CLUSTER_S,
    SEGMENT_END_EPOCHS,
    DifferentialSettings,
    estimates_density,
    feedback_starts,
    raw_estimates,
    segments_density,
)
from ..differential import run as differential_run
from .model import flexure_model, position_ned_m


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


@dataclass
class FirstPass:
    """The differential first pass's arrays the noise is measured from (:func:`first_pass`),
    at its N epochs (the master's and the slave's common ones): t_s (N,) s; raw_acc_mps2,
    raw_gyro_radps (N, 3) the per-epoch bias estimates, acc_mps2, gyro_radps (N, 3) the
    averaged ones (body); eps_rad (N, 3) rad, dv_mps (N, 3) m/s NED, dp (N, 3) (dlat rad,
    dlon rad, dh m): the slave INS's errors, slave minus master, restarting at each
    feedback; segment_starts: the epochs where the slave INS (re)started; master: the
    master on these epochs; slave_f_b_mps2 (N, 3): the slave's specific force (uncorrected);
    noise_density_acc_mps2_rts, noise_density_gyro_radps_rts (3,): the per-epoch estimates'
    density inside the feedback segments (aligner.estimators.differential.segments_density),
    the whole run's (estimates_density) where the segments leave too few clusters."""

    t_s: np.ndarray
    raw_acc_mps2: np.ndarray
    raw_gyro_radps: np.ndarray
    acc_mps2: np.ndarray
    gyro_radps: np.ndarray
    eps_rad: np.ndarray
    dv_mps: np.ndarray
    dp: np.ndarray
    segment_starts: list
    master: MasterData
    slave_f_b_mps2: np.ndarray
    noise_density_acc_mps2_rts: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    noise_density_gyro_radps_rts: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))


def first_pass(master: MasterData, slave: ImuData, ins: Ins | None = None, backend: str = "python") -> FirstPass:
    """The differential first pass of :func:`noise_from_record` (feedback every
    NOISE_PASS_FEEDBACK_S) with the slave INS the filter runs: backend "c", the C runtime
    (c/aligner_runtime.c, its streaming INS: aligner.estimators.differential_c.run_on_epochs_c);
    else the Python method with ins "streaming" (the C runtime's twin statement for
    statement: the two agree to rounding) or, ins None or "batch", its 4th-order batch INS.

    The C runtime takes an interval-mean sample's point value at an epoch as the plain
    mean of the two cells (order 2 on a uniform grid), the Python method by the cells'
    real widths on a non-uniform one (aligner.core.samples.at_epochs): with mean samples
    on a jittered grid the two passes differ (by ~1 % in the measured velocity noise on a
    consumer-grade S4 with 10 % jitter), so there backend "c" runs the Python streaming
    pass, which the Python filter with ins="streaming" runs too."""
    if backend == "c" and (slave.samples == INSTANT or is_uniform(slave.t_s)):
        from ..differential_c import run_on_epochs_c

        dset = DifferentialSettings(feedback_interval_s=NOISE_PASS_FEEDBACK_S, ins="streaming")
        m, sl, c = run_on_epochs_c(master, slave, dset, position=True)
        t = c["t_s"]
        fp = FirstPass(t, c["raw_acc_mps2"], c["raw_gyro_radps"], c["acc_mps2"], c["gyro_radps"], c["eps_rad"],
                       c["dv_mps"], c["dp"], feedback_starts(t, NOISE_PASS_FEEDBACK_S), m,
                       np.asarray(sl.f_b_mps2, dtype=float))
    else:
        dset = DifferentialSettings(feedback_interval_s=NOISE_PASS_FEEDBACK_S,
                                    ins="streaming" if backend == "c" else (ins or "batch"))
        out = differential_run(master, slave, dset, singular_values=False)     # the estimates only
        fp = FirstPass(out.t_s, out.raw_acc_mps2, out.raw_gyro_radps, out.acc_mps2, out.gyro_radps, out.eps_rad,
                       out.dv_mps, out.dp, out.segment_starts, out.master, out.slave_f_b_mps2)
    # the Allan densities corrected for the per-epoch estimates' correlation, inside the
    # feedback segments (aligner.estimators.differential.segments_density: the segments' ends are
    # one-sided differences, ~6 % high in variance over the whole run)
    dens = segments_density(fp)
    if not np.all(np.isfinite(dens)):
        dens = estimates_density(fp.t_s, raw_estimates(fp))
    fp.noise_density_acc_mps2_rts, fp.noise_density_gyro_radps_rts = dens[:3], dens[3:]
    return fp


@functools.lru_cache(maxsize=None)
def difference_gains(order: int, power: int) -> float:
    """Variance of the order-th difference z_{k+n} - n z_{k+n-1} + ... (unit spacing) of
    the power-th integral of unit white noise (power 0: a random walk; 1: an integrated
    random walk): the integral over x of (sum_j c_j (j - x)_+^power / power!)^2, c_j the
    binomial difference coefficients. Exact (Gauss-Legendre per unit interval). Kept per
    (order, power) once computed (a constant: ~0.7 ms each, three per noise pass)."""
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


def measurement_noise_from_record(first, stride: int, order: int = MEASUREMENT_DIFFERENCE_ORDER,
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
    t = np.asarray(first.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    big_t = stride * h
    nav = first.master.nav
    lat, hgt = float(nav.lat_rad[0]), float(nav.h_m[0])
    pos_m = position_ned_m(lat, hgt, np.asarray(first.dp, dtype=float).T).T
    starts = sorted(set(int(i) for i in first.segment_starts)) + [len(t)]
    segs = list(zip(starts[:-1], starts[1:]))
    if len(segs) > 1:
        segs = segs[1:]
    if densities is None:
        densities = np.r_[first.noise_density_acc_mps2_rts, first.noise_density_gyro_radps_rts]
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
            ("sigma_velocity_mps", first.dv_mps, vrw2 * big_t * difference_gains(order, 0)),
            ("sigma_attitude_rad", first.eps_rad, arw2 * big_t * difference_gains(order, 0) + flex_att),
            ("sigma_position_m", pos_m, vrw2 * big_t ** 3 * difference_gains(order, 1))):
        d = strided_differences(z, segs, stride, order)
        out[name] = (float(np.mean(d ** 2)) - slave_var) / white if len(d) else math.nan
    return out


def strided_differences(z, segs, stride: int, order: int) -> np.ndarray:
    """The order-th differences of every stride-th row of z (N, m) within each segment
    (a, b) of segs, one after the other: np.concatenate([np.diff(z[a:b:stride], n=order,
    axis=0) for (a, b) with more than `order` such rows]) to the bit, (0, m) when none. The
    segments' runs of one length are differenced as one (segments, rows, m) array (the
    same subtractions), not one np.diff per segment (a noise pass has a segment per
    second)."""
    z = np.asarray(z, dtype=float)
    sizes = [len(range(a, b, stride)) for a, b in segs]
    pieces, i = [], 0
    while i < len(segs):
        j = i
        while j < len(segs) and sizes[j] == sizes[i]:
            j += 1
        if sizes[i] > order:
            rows = np.asarray([a for a, _ in segs[i:j]])[:, None] + stride * np.arange(sizes[i])
            pieces.append(np.diff(z[rows], n=order, axis=1).reshape(-1, *z.shape[1:]))
        i = j
    return np.concatenate(pieces) if pieces else np.zeros((0,) + z.shape[1:])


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
                      flexure: dict | None = None, ins: Ins | None = None, backend: str = "python") -> RecordNoise:
    """The slave's noise and a prior for its biases, measured from the record by the
    differential method with feedback every NOISE_PASS_FEEDBACK_S (so that it holds for
    every grade, a 20 deg/s gyro bias included), on the filter's slave INS and backend
    (ins, backend: the KalmanSettings ones; :func:`first_pass`).

    Densities: the Allan variance of the per-epoch estimates
    (aligner.estimators.differential.segments_density: the Allan densities inside the feedback
    segments, corrected for their correlation), within a few % of the simulated truth for every
    grade of aligner.core.grades. Prior: PRIOR_FACTOR x sqrt(b^2 + (N / sqrt(PRIOR_SPAN_S))^2)
    per axis, b the first pass's estimate and N its density: ten times what one second of
    data says, so it holds the bias of whatever grade the sensor is, and its information
    is negligible against the record's (a prior as wide as the widest grade's, 0.35 rad/s,
    on a 1e-6 rad/s bias leaves a posterior/prior variance ratio below double precision).
    """
    out = first_pass(master, slave, ins, backend)
    vrw, arw = out.noise_density_acc_mps2_rts, out.noise_density_gyro_radps_rts
    b_a, b_g = out.acc_mps2[-1], out.gyro_radps[-1]
    scale = 1.0 / math.sqrt(PRIOR_SPAN_S)
    t = np.asarray(out.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    rate = KalmanSettings().measurement_rate_hz if measurement_rate_hz is None else float(measurement_rate_hz)
    stride = max(1, int(round(1.0 / (rate * h))))
    clusters = int((t[-1] - t[0]) // NOISE_CLUSTER_S)
    prior_a, prior_g = PRIOR_FACTOR * np.hypot(b_a, vrw * scale), PRIOR_FACTOR * np.hypot(b_g, arw * scale)
    found = flexure_white_density(master, slave, out, flexure, ins, backend) if flexure is not None else None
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
    from ..windowed.flexure import flexure_correlation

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


def flexure_white_density(master: MasterData, slave: ImuData, first: FirstPass, flex: dict,
                          ins: Ins | None = None, backend: str = "python") -> tuple[np.ndarray, dict] | None:
    """(white, flex_used): white (6,) the slave's white-noise densities (acc m/s/sqrt(s),
    gyro rad/sqrt(s)) under the modelled flexure flex (:func:`flexure_model`), from the
    differential pass first (:func:`first_pass` with ins, backend) on master, slave, and flex_used the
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
    n2, n = one_epoch_density2(first)
    if n < 10 or not np.all(np.isfinite(n2)) or np.any(n2 <= 0):
        return None
    t = np.asarray(first.t_s, dtype=float)
    h = float(np.median(np.diff(t)))
    floor = n2 * math.sqrt(2.0 / n)             # the one-epoch statistic's standard error
    share = flexure_density_share(flex, h, first.slave_f_b_mps2)
    # an axis whose gyro holds significantly less than the model's flexure rate (the
    # record flexes less than the model says, or not at all): its flexure is taken out of
    # nothing (the plain one-epoch densities there: conservative, exact without flexure)
    absent = n2[3:] < FLEXURE_ABSENT_FRACTION * share[3:]
    if np.any(absent):
        flex = {**flex, "sigma_rad": np.where(absent, 0.0, flex["sigma_rad"])}
        share = flexure_density_share(flex, h, first.slave_f_b_mps2)
    probe2 = PROBE_FACTOR ** 2 * n2
    rng = np.random.default_rng(PROBE_SEED)
    f_s, w_s = np.asarray(slave.f_b_mps2, dtype=float), np.asarray(slave.w_ib_b_radps, dtype=float)
    std = np.sqrt(probe2 / h)
    noisy = replace(slave, f_b_mps2=f_s + std[:3] * rng.standard_normal(f_s.shape),
                    w_ib_b_radps=w_s + std[3:] * rng.standard_normal(w_s.shape))
    try:
        n2p, _ = one_epoch_density2(first_pass(master, noisy, ins, backend))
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
            rec = noise_from_record(master, slave, s.measurement_rate_hz, flexure=record_flexure(s), ins=s.ins,
                                    backend=s.backend)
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
