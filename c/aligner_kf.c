/*
 * aligner_kf: the error-state Kalman filter's driver: its configuration, init (the
 * states picked), step (schedule, feedback), finish and read (see aligner_kf.h,
 * c/README.md); the covariance is in aligner_kf_cov.c (the structure it runs over in
 * aligner_kf_structure.c), the IMU corrections in
 * aligner_kf_corr.c, the whole-record entry points in aligner_kf_run.c. C99, <math.h>
 * only, no allocation, no global state. The model is generated (aligner_kalman.c from
 * derive/kalman.py: F, G, H over the one 39-state layout); the configuration's states
 * are picked from the generated layout table (aligner_kalman_state.h);
 * aligner/kalman.py (ins="streaming") is the same filter in Python and the reference
 * tests/test_c_kalman.py compares it with.
 */
#include "aligner_kf_internal.h"

/* all of a[0..n-1] finite: x - x is 0 for a finite x and NaN otherwise (one branch, vectorisable) */
int aligner_kf_finite_n(const double *a, int n)
{
    /* x - x is +0.0 for a finite x and NaN for an infinity or a NaN, and a NaN stays in
     * any sum: four independent sums (vector lanes) say what one would */
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i;
    for (i = 0; i + 4 <= n; i += 4) {
        s0 += a[i] - a[i];
        s1 += a[i + 1] - a[i + 1];
        s2 += a[i + 2] - a[i + 2];
        s3 += a[i + 3] - a[i + 3];
    }
    for (; i < n; i++) {
        s0 += a[i] - a[i];
    }
    return (s0 + s1) + (s2 + s3) == 0.0;
}

/* P (the first n rows and columns, row stride N) finite with a diagonal >= 0: its lower
 * triangle checked (P is symmetric, its upper triangle a copy of the lower), in four lanes
 * in one loop (x - x is +0.0 for a finite x, NaN otherwise, and a NaN stays in any sum) */
static int p_finite(const double *p, int n)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i, j;
    for (i = 0; i < n; i++) {
        const double *r = p + i * N;
        for (j = 0; j + 4 <= i + 1; j += 4) {
            s0 += r[j] - r[j];
            s1 += r[j + 1] - r[j + 1];
            s2 += r[j + 2] - r[j + 2];
            s3 += r[j + 3] - r[j + 3];
        }
        for (; j <= i; j++) {
            s0 += r[j] - r[j];
        }
        if (!(r[i] >= 0.0)) {
            return 0;
        }
    }
    return (s0 + s1) + (s2 + s3) == 0.0;
}

/* dst = src on the first n rows and columns (row stride N) */
static void copy_p(int n, const double *src, double *dst)
{
    int i, j;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            dst[i * N + j] = src[i * N + j];
        }
    }
}

/* the estimate of epoch k (total biases, mu and axis matrices: fed back plus state) */
static void make_estimate(const aligner_kf_t *kf, long k, double t_s, const double *x, const double *p, double nis,
                          const double *white, aligner_kf_estimate_t *o)
{
    int i;
    o->epoch = k;
    o->t_s = t_s;
    o->nis = nis;
    o->nis_dof = kf->m;
    for (i = 0; i < ALIGNER_KF_MAX_Z; i++) {
        o->innov_white[i] = (white && i < kf->m) ? white[i] : NAN;
    }
    for (i = 0; i < N; i++) {
        o->x[i] = 0.0;
        o->sigma[i] = NAN;
    }
    for (i = 0; i < kf->n; i++) {
        const double pii = p[i * N + i];
        o->x[kf->keep[i]] = kf->d[i] * x[i];
        o->sigma[kf->keep[i]] = kf->d[i] * sqrt(pii > 0.0 ? pii : 0.0);
    }
    for (i = 0; i < 3; i++) {
        o->x[BG_ + i] += kf->corr_g[i];
        o->x[BA_ + i] += kf->corr_a[i];
        o->x[MU_ + i] += kf->corr_mu[i];
    }
    for (i = 0; i < 6; i++) {
        o->x[MA_ + i] += kf->corr_ma[i];
        o->x[MG_ + i] += kf->corr_mg[i];
    }
}

/* ------------------------------------------------------------------ API */

void aligner_kf_config_default(aligner_kf_config_t *cfg)
{
    int i;
    if (!cfg) {
        return;
    }
    cfg->estimate_misalignment = 0;
    cfg->estimate_lever_arm = 0;
    cfg->n_measurements = 2;
    cfg->measurements[0] = ALIGNER_KF_VELOCITY;
    cfg->measurements[1] = ALIGNER_KF_ATTITUDE;
    cfg->measurements[2] = ALIGNER_KF_POSITION;
    cfg->attitude_form = ALIGNER_KF_ROTVEC;
    cfg->imu_samples = ALIGNER_SAMPLES_INSTANT;
    cfg->measurement_stride = 10;
    cfg->feedback_stride = 100;
    cfg->measurement_interval_s = 0.0;
    for (i = 0; i < 3; i++) {
        /* the paper grade at 100 Hz: per-sample std 1e-4 m/s^2 and 1e-7 rad/s over sqrt(100 Hz) */
        cfg->q_psd[ALIGNER_KALMAN_STATE_N_ACC + i] = 1e-10 / 100.0;
        cfg->q_psd[ALIGNER_KALMAN_STATE_N_GYRO + i] = 1e-16 / 100.0;
        cfg->q_psd[ALIGNER_KALMAN_STATE_U_ACC + i] = 0.0;
        cfg->q_psd[ALIGNER_KALMAN_STATE_U_GYRO + i] = 0.0;
        cfg->sigma_bias_acc_mps2[i] = 3e-3;
        cfg->sigma_bias_gyro_radps[i] = 8e-6;
        cfg->sigma_misalignment_rad[i] = 1e-2;
        cfg->sigma_lever_arm_m[i] = 1.0;
        cfg->start_acc_mps2[i] = 0.0;
        cfg->start_gyro_radps[i] = 0.0;
        cfg->start_misalignment_rad[i] = 0.0;
    }
    cfg->sigma_velocity_mps = 1e-5;
    cfg->sigma_attitude_rad = 1e-9;
    cfg->sigma_position_m = 1e-3;
    /* the optional blocks off; their settings KalmanSettings' defaults (sigma 0.03 of each
     * axis-matrix entry; flexure at 2 Hz, damping 0.1, sigma 1 mrad) */
    cfg->estimate_scale_factor = 0;
    cfg->estimate_axis_misalignment = 0;
    cfg->flexure = 0;
    cfg->model_imu = 0;
    cfg->propagate_per_update = 0;
    cfg->prior_at_zero = 0;
    for (i = 0; i < 6; i++) {
        cfg->sigma_axis_matrix_acc[i] = 0.03;
        cfg->sigma_axis_matrix_gyro[i] = 0.03;
        cfg->start_axis_matrix_acc[i] = 0.0;
        cfg->start_axis_matrix_gyro[i] = 0.0;
    }
    for (i = 0; i < 3; i++) {
        const double omega = 2.0 * 3.14159265358979323846 * 2.0, zeta = 0.1, sigma = 1e-3;
        cfg->flexure_omega_radps[i] = omega;
        cfg->flexure_zeta[i] = zeta;
        cfg->sigma_flexure_rad[i] = sigma;
        cfg->sigma_flexure_rate_radps[i] = omega * sigma;
        cfg->q_psd[ALIGNER_KALMAN_STATE_U_FLEX + i] = 4.0 * zeta * omega * omega * omega * sigma * sigma;
    }
}

static int positive3(const double a[3])
{
    return isfinite(a[0]) && isfinite(a[1]) && isfinite(a[2]) && a[0] > 0.0 && a[1] > 0.0 && a[2] > 0.0;
}

static int config_ok(const aligner_kf_config_t *c)
{
    int i, j, ok = 1;
    if (c->estimate_misalignment < 0 || c->estimate_misalignment > 1 || c->estimate_lever_arm < 0
        || c->estimate_lever_arm > 1 || c->n_measurements < 1 || c->n_measurements > 3 || c->attitude_form < 0
        || c->attitude_form > 1 || c->imu_samples < 0 || c->imu_samples > 2 || c->measurement_stride < 1
        || c->feedback_stride < 0 || (c->feedback_stride > 0 && c->feedback_stride % c->measurement_stride != 0)
        || !(isfinite(c->measurement_interval_s) && c->measurement_interval_s >= 0.0)) {
        return 0;
    }
    for (i = 0; i < c->n_measurements; i++) {
        ok = ok && c->measurements[i] >= 0 && c->measurements[i] <= 2;
        for (j = 0; j < i; j++) {
            ok = ok && c->measurements[i] != c->measurements[j];
        }
    }
    for (i = 0; i < ALIGNER_KALMAN_STATE_N_NOISE; i++) {
        ok = ok && isfinite(c->q_psd[i]) && c->q_psd[i] >= 0.0;
    }
    ok = ok && isfinite(c->sigma_velocity_mps) && c->sigma_velocity_mps > 0.0 && isfinite(c->sigma_attitude_rad)
         && c->sigma_attitude_rad > 0.0 && isfinite(c->sigma_position_m) && c->sigma_position_m > 0.0;
    ok = ok && positive3(c->sigma_bias_acc_mps2) && positive3(c->sigma_bias_gyro_radps)
         && positive3(c->sigma_misalignment_rad) && positive3(c->sigma_lever_arm_m);
    ok = ok && aligner_kf_finite_n(c->start_acc_mps2, 3) && aligner_kf_finite_n(c->start_gyro_radps, 3)
         && aligner_kf_finite_n(c->start_misalignment_rad, 3);
    for (i = 0; i < 2; i++) {
        const int flag = i == 0 ? c->estimate_scale_factor : c->estimate_axis_misalignment;
        ok = ok && flag >= 0 && flag <= 1;
        if (flag) {   /* the entries this option keeps: the diagonal (i = 0) or the off-diagonal ones */
            ok = ok && positive3(c->sigma_axis_matrix_acc + 3 * i) && positive3(c->sigma_axis_matrix_gyro + 3 * i);
        }
    }
    ok = ok && c->flexure >= 0 && c->flexure <= 1 && c->model_imu >= 0 && c->model_imu <= 1
         && c->propagate_per_update >= 0 && c->propagate_per_update <= 1
         && c->prior_at_zero >= 0 && c->prior_at_zero <= 1
         /* the flexure's time scale (1 / omega) is shorter than a measurement interval: the
          * series' terms coupling it to eps are not small over one (P loses its definiteness) */
         && !(c->propagate_per_update && c->flexure);
    if (c->flexure) {
        ok = ok && positive3(c->sigma_flexure_rad) && positive3(c->sigma_flexure_rate_radps)
             && positive3(c->flexure_omega_radps) && positive3(c->flexure_zeta);
    }
    ok = ok && aligner_kf_finite_n(c->start_axis_matrix_acc, 6) && aligner_kf_finite_n(c->start_axis_matrix_gyro, 6);
    return ok;
}

int aligner_kf_init(aligner_kf_t *kf, const aligner_kf_config_t *cfg, const aligner_nav_t *master0)
{
    double radii[2];
    int i, b, rc, part;
    if (!kf || !cfg || !master0) {
        return ALIGNER_ERR_ARG;
    }
    if (!config_ok(cfg)) {
        return ALIGNER_ERR_ARG;
    }
    rc = aligner_check_nav(master0);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    kf->cfg = *cfg;
    kf->init = *master0;
    /* prior sigmas: the transfer's initial error is the master's (the measurement sigmas) */
    aligner_earth_radii(master0->lat_rad, radii);
    for (i = 0; i < 3; i++) {
        kf->prior[EPS_ + i] = cfg->sigma_attitude_rad;
        kf->prior[DV_ + i] = cfg->sigma_velocity_mps;
        kf->prior[BA_ + i] = cfg->sigma_bias_acc_mps2[i];
        kf->prior[BG_ + i] = cfg->sigma_bias_gyro_radps[i];
        kf->prior[MU_ + i] = cfg->sigma_misalignment_rad[i];
        kf->prior[LEVER_ + i] = cfg->sigma_lever_arm_m[i];
    }
    kf->prior[DP_] = cfg->sigma_position_m / (radii[0] + master0->h_m);
    kf->prior[DP_ + 1] = cfg->sigma_position_m / ((radii[1] + master0->h_m) * cos(master0->lat_rad));
    kf->prior[DP_ + 2] = cfg->sigma_position_m;
    /* the optional blocks' priors (1 where not kept: never used, but finite) */
    for (i = 0; i < 6; i++) {
        const int on = i < 3 ? cfg->estimate_scale_factor : cfg->estimate_axis_misalignment;
        kf->prior[MA_ + i] = on ? cfg->sigma_axis_matrix_acc[i] : 1.0;
        kf->prior[MG_ + i] = on ? cfg->sigma_axis_matrix_gyro[i] : 1.0;
    }
    for (i = 0; i < 3; i++) {
        kf->prior[THETA_ + i] = cfg->flexure ? cfg->sigma_flexure_rad[i] : 1.0;
        kf->prior[ALIGNER_KALMAN_STATE_THETA_DOT + i] = cfg->flexure ? cfg->sigma_flexure_rate_radps[i] : 1.0;
    }
    /* the configuration's states: its blocks, from the generated layout table */
    kf->config = (cfg->estimate_misalignment ? ALIGNER_KALMAN_STATE_OPT_MISALIGNMENT : 0)
                 | (cfg->estimate_lever_arm ? ALIGNER_KALMAN_STATE_OPT_LEVER_ARM : 0)
                 | (cfg->estimate_scale_factor ? ALIGNER_KALMAN_STATE_OPT_SCALE_FACTOR : 0)
                 | (cfg->estimate_axis_misalignment ? ALIGNER_KALMAN_STATE_OPT_AXIS_MISALIGNMENT : 0)
                 | (cfg->flexure ? ALIGNER_KALMAN_STATE_OPT_FLEXURE : 0);
    kf->additive = cfg->estimate_scale_factor || cfg->estimate_axis_misalignment || cfg->flexure;
    kf->n = aligner_kalman_state_config_n[kf->config];
    for (b = 0; b < ALIGNER_KALMAN_STATE_N_BLOCKS; b++) {
        const int at = aligner_kalman_state_config_offset[kf->config][b];
        for (i = 0; at >= 0 && i < aligner_kalman_state_block_size[b]; i++) {
            kf->keep[at + i] = aligner_kalman_state_block_start[b] + i;
        }
    }
    kf->n_dyn = 0;
    kf->theta = aligner_kalman_state_config_offset[kf->config][ALIGNER_KALMAN_STATE_BLOCK_THETA];
    for (i = 0; i < kf->n; i++) {
        if (kf->keep[i] < BA_ || kf->keep[i] >= THETA_) {
            kf->dyn[kf->n_dyn++] = i;
        }
    }
    for (i = 0; i < kf->n; i++) {
        kf->d[i] = kf->prior[kf->keep[i]];
        kf->x[i] = 0.0;
    }
    aligner_kf_noise_structure(kf);
    aligner_kf_model_structure(kf);
    kf->m = 3 * cfg->n_measurements;
    for (part = 0; part < cfg->n_measurements; part++) {
        const int kind = cfg->measurements[part];
        const double sg = kind == ALIGNER_KF_VELOCITY ? cfg->sigma_velocity_mps
                          : kind == ALIGNER_KF_ATTITUDE ? cfg->sigma_attitude_rad : cfg->sigma_position_m;
        for (i = 0; i < 3; i++) {
            kf->r_diag[3 * part + i] = sg * sg;
        }
    }
    aligner_copy3(cfg->start_acc_mps2, kf->corr_a);
    aligner_copy3(cfg->start_gyro_radps, kf->corr_g);
    aligner_copy3(cfg->start_misalignment_rad, kf->corr_mu);
    for (i = 0; i < 6; i++) {
        kf->corr_ma[i] = cfg->start_axis_matrix_acc[i];
        kf->corr_mg[i] = cfg->start_axis_matrix_gyro[i];
    }
    aligner_kf_correction(kf->additive, kf->corr_mu, kf->corr_ma, kf->corr_mg, kf->rot_mu, kf->a_acc, kf->a_gyro);
    if (cfg->prior_at_zero) {
        /* the prior's mean stays zero: the states hold what the correction has not (minus it) */
        for (i = 0; i < kf->n; i++) {
            const int f = kf->keep[i];
            const double c = f >= BG_ && f < BG_ + 3 ? kf->corr_g[f - BG_]
                             : f >= BA_ && f < BA_ + 3 ? kf->corr_a[f - BA_]
                             : f >= MU_ && f < MU_ + 3 ? kf->corr_mu[f - MU_]
                             : f >= MA_ && f < MA_ + 6 ? kf->corr_ma[f - MA_]
                             : f >= MG_ && f < MG_ + 6 ? kf->corr_mg[f - MG_] : 0.0;
            kf->x[i] = -c / kf->d[i];
        }
    }
    kf->k = 0;
    kf->p_cur = 0;
    kf->p_cc_same = 0;
    kf->pending = 0;
    kf->finished = 0;
    kf->sched_count = 0.0;
    kf->n_updates = 0;
    kf->acc.n = 0;
    /* the prior as the first estimate (P0 itself is formed at the first step, which
     * brings the rate it needs) */
    kf->out.epoch = 0;
    kf->out.t_s = master0->t_s;
    kf->out.nis = NAN;
    kf->out.nis_dof = kf->m;
    for (i = 0; i < ALIGNER_KF_MAX_Z; i++) {
        kf->out.innov_white[i] = NAN;
    }
    for (i = 0; i < N; i++) {
        kf->out.x[i] = 0.0;
        kf->out.sigma[i] = NAN;
    }
    for (i = 0; i < kf->n; i++) {
        kf->out.sigma[kf->keep[i]] = kf->d[i];
    }
    for (i = 0; i < 3 && !cfg->prior_at_zero; i++) {      /* the prior's mean: the correction, or zero */
        kf->out.x[BG_ + i] = kf->corr_g[i];
        kf->out.x[BA_ + i] = kf->corr_a[i];
        kf->out.x[MU_ + i] = kf->corr_mu[i];
    }
    for (i = 0; i < 6 && !cfg->prior_at_zero; i++) {
        kf->out.x[MA_ + i] = kf->corr_ma[i];
        kf->out.x[MG_ + i] = kf->corr_mg[i];
    }
    kf->n_out = 1;
    return ALIGNER_OK;
}

/* the update at epoch k is deferred to the next step (latency note in aligner_kf.h);
 * fb: epoch k is a feedback epoch */
static int defers(const aligner_kf_t *kf, int fb)
{
    return kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV && kf->cfg.estimate_lever_arm && !fb;
}

/* Is the epoch at t_s (the k-th) an update epoch, and a feedback epoch? By index
 * (every measurement_stride-th, feedback every feedback_stride-th) or, with
 * measurement_interval_s > 0, by time: the first epoch at or after each edge
 * t_0 + i interval (floor((t - t_0 + tol) / interval) grows there, tol =
 * ALIGNER_KF_SCHEDULE_TOLERANCE interval; every epoch with measurement_stride 1), feedback at every
 * (feedback_stride / measurement_stride)-th update (aligner.kalman.measurement_epochs,
 * the same arithmetic). *count: the schedule count at t_s (kept by the caller). */
static void schedule(const aligner_kf_t *kf, long k, double t_s, int *meas, int *fb, double *count)
{
    const double iv = kf->cfg.measurement_interval_s;
    if (iv > 0.0) {
        /* stride 1: every epoch (an edge per step would skip the epochs jitter puts early) */
        *count = floor((t_s - kf->init.t_s + ALIGNER_KF_SCHEDULE_TOLERANCE * iv) / iv);
        *meas = kf->cfg.measurement_stride == 1 || *count > kf->sched_count;
        *fb = *meas && kf->cfg.feedback_stride > 0
              && (kf->n_updates + 1) % (kf->cfg.feedback_stride / kf->cfg.measurement_stride) == 0;
    } else {
        *count = 0.0;
        *meas = k % kf->cfg.measurement_stride == 0;
        *fb = kf->cfg.feedback_stride > 0 && k % kf->cfg.feedback_stride == 0;
    }
}

/* The body rate at the update epoch as a point value (aligner.kalman._at_epochs over
 * the INS segment: instant samples themselves, interval means averaged with the
 * neighbour; the last epoch of a segment keeps its own sample). On a non-uniform record
 * (measurement_interval_s > 0) the mean-prev average is weighted by the two cells'
 * widths, c_k = t_k - t_k-1 and c_k+1 (t_prev2, t_k, t_next: epochs k-1, k, k+1), the
 * linear reconstruction's value at t_k; mean-next keeps the plain average (the width of
 * sample k's cell, t_k+1 - t_k, is not known yet when epoch k is updated). */
static void rate_at(const aligner_kf_t *kf, const double w_prev[3], const double w_k[3], const double *w_next,
                    double t_prev2, double t_k, double t_next, double out[3])
{
    int i;
    const int weighted = kf->cfg.measurement_interval_s > 0.0;
    const double ca = t_k - t_prev2, cb = t_next - t_k;
    for (i = 0; i < 3; i++) {
        if (kf->cfg.imu_samples == ALIGNER_SAMPLES_INSTANT) {
            out[i] = w_k[i];
        } else if (kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV) {
            if (!w_next) {
                out[i] = w_k[i];
            } else if (weighted) {
                out[i] = (cb * w_k[i] + ca * w_next[i]) / (ca + cb);
            } else {
                out[i] = 0.5 * (w_k[i] + w_next[i]);
            }
        } else {
            out[i] = 0.5 * (w_prev[i] + w_k[i]);
        }
    }
}

int aligner_kf_step(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master)
{
    return aligner_kf_step_model(kf, imu, master, 0);
}

long aligner_kf_step_many(aligner_kf_t *kf, long n, const aligner_imu_t *imu, const aligner_nav_t *master,
                          long *n_estimates, int *rc)
{
    long i, got = 0;
    int r = ALIGNER_OK;
    if (!kf || !imu || !master || n < 0) {
        r = ALIGNER_ERR_ARG;
        n = 0;
    }
    for (i = 0; i < n; i++) {
        r = aligner_kf_step_model(kf, &imu[i], &master[i], 0);
        if (r < 0) {
            break;
        }
        got += r;
        r = ALIGNER_OK;
    }
    if (n_estimates) {
        *n_estimates = got;
    }
    if (rc) {
        *rc = r;
    }
    return i;
}

int aligner_kf_step_model(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master,
                          const aligner_imu_t *model)
{
    return aligner_kf_step_bridged(kf, imu, master, model, 0);
}

int aligner_kf_step_bridged(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master,
                            const aligner_imu_t *model, int bridged)
{
    double x[N], q[4], v[3], pos[3], w_pt[3], nis = NAN, white[ALIGNER_KF_MAX_Z];
    double corr_a[3], corr_g[3], corr_mu[3], rot_mu[9];
    const double *p_src;
    double *p;
    double corr_ma[6], corr_mg[6], a_acc[9], a_gyro[9];
    aligner_imu_t cur;
    aligner_ins_t ins_new;
    aligner_kf_estimate_t est;
    aligner_kf_interval_t acc;
    long k;
    int rc, i, n_new = 0, restart = 0, pending = 0, is_meas, is_fb, p_new = 0, cc_same, cc_kept = 1;
    double count, white_scale;
    if (!kf || !imu || !master || (bridged != 0 && bridged != 1)) {
        return ALIGNER_ERR_ARG;
    }
    /* whether the other buffer shares the state's constant block (p_cc_same); cc_kept: this
     * step has not changed that block in it. Whatever changes it clears p_cc_same first, so
     * that a step refused afterwards leaves no stale claim; a step refused before writing
     * anything leaves the state as it was, byte for byte */
    cc_same = kf->p_cc_same;
    if (kf->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    k = kf->k;
    rc = aligner_check_pair(imu, master);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    if (kf->cfg.model_imu) {
        if (!model) {
            return ALIGNER_ERR_ARG;
        }
        rc = aligner_check_imu(model);
        if (rc != ALIGNER_OK) {
            return rc;
        }
        if (model->t_s != imu->t_s) {
            return ALIGNER_ERR_TIME;
        }
    }
    if (k == 0) {
        if (imu->t_s != kf->init.t_s) {
            return ALIGNER_ERR_TIME;
        }
        aligner_kf_correct(kf, imu, &cur);
        aligner_ins_start(&kf->ins, kf->cfg.imu_samples, &kf->init, &cur);
        kf->master_prev = *master;
        kf->t_prev2 = master->t_s;
        aligner_copy3(cur.f_b_mps2, kf->f_prev);
        aligner_copy3(cur.w_ib_b_radps, kf->w_prev);
        aligner_copy3(imu->w_ib_b_radps, kf->w0_raw);
        if (kf->cfg.model_imu) {
            aligner_copy3(model->f_b_mps2, kf->fm_prev);
            aligner_copy3(model->w_ib_b_radps, kf->wm_prev);
        }
        kf->bridged_prev = bridged;
        kf->k = 1;
        return 0;
    }
    rc = aligner_check_step(aligner_ins_last_time(&kf->ins), imu->t_s);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    for (i = 0; i < kf->n; i++) {
        x[i] = kf->x[i];
    }
    /* the step works in the other covariance buffer (the state's is kept until the commit) */
    p_src = kf->p[kf->p_cur];
    p = kf->p[1 - kf->p_cur];
    if (kf->cfg.propagate_per_update) {
        acc = kf->acc;
    }
    if (k == 1) {
        /* P0: the rate at t_0 as a point value of the raw samples */
        double w0[3];
        for (i = 0; i < 3; i++) {
            w0[i] = kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV ? 0.5 * (kf->w0_raw[i] + imu->w_ib_b_radps[i])
                                                                     : kf->w0_raw[i];
        }
        kf->p_cc_same = cc_kept = 0;
        aligner_kf_initial_covariance(kf, &kf->work, w0, p);
        p_src = p;
        p_new = 1;
    }
    aligner_kf_correct(kf, imu, &cur);
    if (kf->pending) {
        kf->p_cc_same = cc_kept = 0;     /* the update below changes the constant block too */
        if (p_src != p) {
            copy_p(kf->n, p_src, p);
            p_src = p;
            p_new = 1;
        }
        /* the deferred update of epoch k-1: the INS is still there */
        rate_at(kf, kf->w_prev, kf->w_prev, cur.w_ib_b_radps, kf->t_prev2, kf->master_prev.t_s, imu->t_s, w_pt);
        rc = aligner_kf_update(kf, &kf->work, &kf->master_prev, kf->ins.q, kf->ins.v,
                               (const double[3]){kf->ins.lat, kf->ins.lon, kf->ins.h}, w_pt, x, p, &nis, white);
        if (rc != ALIGNER_OK) {
            return rc;
        }
        make_estimate(kf, k - 1, kf->master_prev.t_s, x, p, nis, white, &est);
        n_new = 1;
    }
    /* propagate the slave INS and the covariance to epoch k */
    aligner_ins_propose(&kf->ins, &cur, q, v, pos);
    rc = aligner_check_ins(q, v, pos);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    /* a step a bridged sample enters (aligner.records.gaps.bridged_step_variance: instant
     * samples the steps either side, mean-prev sample k the step to it, mean-next sample
     * k - 1 the step from it): its white noise ALIGNER_BRIDGED_VARIANCE_FACTOR times */
    white_scale = (kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV ? bridged
                   : kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_NEXT ? kf->bridged_prev
                   : (bridged || kf->bridged_prev)) ? ALIGNER_BRIDGED_VARIANCE_FACTOR : 1.0;
    schedule(kf, k, imu->t_s, &is_meas, &is_fb, &count);
    if (kf->cfg.propagate_per_update) {
        /* the step summed into its interval; x and P propagated over the interval at its end
         * (an update epoch: feedback epochs are among them) */
        const int mi = kf->cfg.model_imu;
        aligner_kf_interval_add(kf, &acc, &kf->master_prev, master, kf->f_prev, kf->w_prev, cur.f_b_mps2,
                                cur.w_ib_b_radps, mi ? kf->fm_prev : 0, mi ? kf->wm_prev : 0,
                                mi ? model->f_b_mps2 : 0, mi ? model->w_ib_b_radps : 0, white_scale);
        if (is_meas) {
            aligner_kf_interval_propagate(kf, &kf->work, &acc, master, x, p_src, p);
            p_src = p;
            p_new = 1;
        }
    } else if (kf->cfg.model_imu) {
        aligner_kf_propagate(kf, &kf->work, &kf->master_prev, master, kf->f_prev, kf->w_prev, cur.f_b_mps2,
                             cur.w_ib_b_radps, kf->fm_prev, kf->wm_prev, model->f_b_mps2, model->w_ib_b_radps,
                             white_scale, !cc_same, x, p_src, p);
        p_new = 1;
    } else {
        aligner_kf_propagate(kf, &kf->work, &kf->master_prev, master, kf->f_prev, kf->w_prev, cur.f_b_mps2,
                             cur.w_ib_b_radps, 0, 0, 0, 0, white_scale, !cc_same, x, p_src, p);
        p_new = 1;
    }
    if (is_meas) {
        if (defers(kf, is_fb)) {
            pending = 1;
        } else {
            rate_at(kf, kf->w_prev, cur.w_ib_b_radps, 0, 0.0, 0.0, 0.0, w_pt);
            kf->p_cc_same = cc_kept = 0;
            rc = aligner_kf_update(kf, &kf->work, master, q, v, pos, w_pt, x, p, &nis, white);
            if (rc != ALIGNER_OK) {
                return rc;
            }
            make_estimate(kf, k, imu->t_s, x, p, nis, white, &est);
            n_new = 1;
        }
    }
    if (!aligner_kf_finite_n(x, kf->n)) {
        return ALIGNER_ERR_NUMERIC;
    }
    /* where the step made a P (not on a step summed into its interval): finite, with a
     * diagonal >= 0 */
    if (p_new && !p_finite(p, kf->n)) {
        return ALIGNER_ERR_NUMERIC;
    }
    aligner_copy3(kf->corr_a, corr_a);
    aligner_copy3(kf->corr_g, corr_g);
    aligner_copy3(kf->corr_mu, corr_mu);
    for (i = 0; i < 6; i++) {
        corr_ma[i] = kf->corr_ma[i];
        corr_mg[i] = kf->corr_mg[i];
    }
    for (i = 0; i < 9; i++) {
        rot_mu[i] = kf->rot_mu[i];
        a_acc[i] = kf->a_acc[i];
        a_gyro[i] = kf->a_gyro[i];
    }
    if (is_fb) {
        /* feedback: correct the IMU by the estimate, restart the INS from its own state
         * minus the estimated errors, reset everything but the lever arm */
        double e[N], q_eps[4], q_new[4], neg[3], tmp[3];
        aligner_nav_t start;
        for (i = 0; i < N; i++) {
            e[i] = 0.0;
        }
        for (i = 0; i < kf->n; i++) {
            e[kf->keep[i]] = kf->d[i] * x[i];
        }
        /* C <- exp(-[eps x]) C, in quaternions (no Euler angles: exact at pitch +-90 deg) */
        for (i = 0; i < 3; i++) {
            neg[i] = -e[EPS_ + i];
        }
        aligner_rotvec_quat(neg, q_eps);
        aligner_quat_mul(q_eps, q, q_new);
        start.t_s = imu->t_s;
        aligner_euler_from_quat(q_new, start.rpy_rad);
        for (i = 0; i < 3; i++) {
            start.v_ned_mps[i] = v[i] - e[DV_ + i];
        }
        start.lat_rad = pos[0] - e[DP_];
        start.lon_rad = pos[1] - e[DP_ + 1];
        start.h_m = pos[2] - e[DP_ + 2];
        if (kf->additive) {
            /* the states are the raw sensor's additive errors b - b_hat, M - M_hat: added */
            for (i = 0; i < 3; i++) {
                corr_g[i] += e[BG_ + i];
                corr_a[i] += e[BA_ + i];
            }
            for (i = 0; i < 6; i++) {
                corr_ma[i] += e[MA_ + i];
                corr_mg[i] += e[MG_ + i];
            }
        } else {
            /* the residual bias of the corrected IMU is C_sb_hat^T (b - b_hat): mapped back */
            aligner_kf_mat3t_vec(rot_mu, e + BG_, tmp);
            for (i = 0; i < 3; i++) {
                corr_g[i] += tmp[i];
            }
            aligner_kf_mat3t_vec(rot_mu, e + BA_, tmp);
            for (i = 0; i < 3; i++) {
                corr_a[i] += tmp[i];
            }
        }
        aligner_kf_correction(kf->additive, corr_mu, corr_ma, corr_mg, rot_mu, a_acc, a_gyro);
        /* everything is fed back but the misalignment (a pass keeps its linearisation point:
         * fed back into the IMU's rotation mid-pass, it takes out the second-order terms of
         * the residual the biases had absorbed, and paper-grade records diverged), the lever
         * arm (nothing in the slave removes it) and the flexure (the mount's state, not an
         * error of the slave INS) */
        for (i = 0; i < kf->n; i++) {
            if (kf->keep[i] < MU_ || (kf->keep[i] >= MA_ && kf->keep[i] < THETA_)) {
                x[i] = 0.0;
            }
        }
        /* the sample of epoch k starts the new segment, corrected anew */
        aligner_kf_correct_with(corr_a, corr_g, a_acc, a_gyro, imu, &cur);
        rc = aligner_check_nav(&start);
        if (rc != ALIGNER_OK) {
            return ALIGNER_ERR_DIVERGED;
        }
        aligner_ins_start(&ins_new, kf->cfg.imu_samples, &start, &cur);
        aligner_ins_set_attitude(&ins_new, q_new);
        restart = 1;
    }
    /* commit */
    if (restart) {
        kf->ins = ins_new;
    } else {
        aligner_ins_commit(&kf->ins, &cur, q, v, pos);
    }
    for (i = 0; i < kf->n; i++) {
        kf->x[i] = x[i];
    }
    if (p_new) {
        kf->p_cur = 1 - kf->p_cur;
        kf->p_cc_same = cc_kept;    /* the other buffer is now the step's source */
    }
    if (kf->cfg.propagate_per_update) {
        kf->acc = acc;
    }
    aligner_copy3(corr_a, kf->corr_a);
    aligner_copy3(corr_g, kf->corr_g);
    aligner_copy3(corr_mu, kf->corr_mu);
    for (i = 0; i < 6; i++) {
        kf->corr_ma[i] = corr_ma[i];
        kf->corr_mg[i] = corr_mg[i];
    }
    for (i = 0; i < 9; i++) {
        kf->rot_mu[i] = rot_mu[i];
        kf->a_acc[i] = a_acc[i];
        kf->a_gyro[i] = a_gyro[i];
    }
    if (kf->cfg.model_imu) {
        aligner_copy3(model->f_b_mps2, kf->fm_prev);
        aligner_copy3(model->w_ib_b_radps, kf->wm_prev);
    }
    kf->t_prev2 = kf->master_prev.t_s;
    kf->master_prev = *master;
    aligner_copy3(cur.f_b_mps2, kf->f_prev);
    aligner_copy3(cur.w_ib_b_radps, kf->w_prev);
    kf->bridged_prev = bridged;
    kf->pending = pending;
    kf->sched_count = count;
    kf->n_updates += is_meas;
    kf->k = k + 1;
    if (n_new) {
        kf->out = est;
        kf->n_out++;
    }
    return n_new;
}

int aligner_kf_finish(aligner_kf_t *kf)
{
    double x[N], *p, w_pt[3], nis = NAN, white[ALIGNER_KF_MAX_Z];
    int i, rc;
    if (!kf) {
        return ALIGNER_ERR_ARG;
    }
    if (kf->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    if (kf->k < 2) {
        return ALIGNER_ERR_TOO_FEW;
    }
    if (!kf->pending) {
        /* the steps since the last update into x and P (propagate_per_update): P at the last epoch */
        if (kf->acc.n > 0) {
            aligner_kf_interval_t acc = kf->acc;
            for (i = 0; i < kf->n; i++) {
                x[i] = kf->x[i];
            }
            p = kf->p[1 - kf->p_cur];
            aligner_kf_interval_propagate(kf, &kf->work, &acc, &kf->master_prev, x, kf->p[kf->p_cur], p);
            if (!aligner_kf_finite_n(x, kf->n)) {
                return ALIGNER_ERR_NUMERIC;
            }
            if (!p_finite(p, kf->n)) {
                return ALIGNER_ERR_NUMERIC;
            }
            for (i = 0; i < kf->n; i++) {
                kf->x[i] = x[i];
            }
            kf->p_cur = 1 - kf->p_cur;
            kf->p_cc_same = 0;
            kf->acc = acc;
        }
        kf->finished = 1;
        return 0;
    }
    for (i = 0; i < kf->n; i++) {
        x[i] = kf->x[i];
    }
    p = kf->p[1 - kf->p_cur];
    copy_p(kf->n, kf->p[kf->p_cur], p);
    rate_at(kf, kf->w_prev, kf->w_prev, 0, 0.0, 0.0, 0.0, w_pt);
    rc = aligner_kf_update(kf, &kf->work, &kf->master_prev, kf->ins.q, kf->ins.v,
                           (const double[3]){kf->ins.lat, kf->ins.lon, kf->ins.h}, w_pt, x, p, &nis, white);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    for (i = 0; i < kf->n; i++) {
        kf->x[i] = x[i];
    }
    kf->p_cur = 1 - kf->p_cur;
    kf->p_cc_same = 0;
    make_estimate(kf, kf->k - 1, kf->master_prev.t_s, x, p, nis, white, &kf->out);
    kf->n_out++;
    kf->pending = 0;
    kf->finished = 1;
    return 1;
}

int aligner_kf_read(const aligner_kf_t *kf, aligner_kf_estimate_t *est)
{
    if (!kf || !est || kf->n_out < 1) {
        return ALIGNER_ERR_ARG;
    }
    *est = kf->out;
    return ALIGNER_OK;
}

int aligner_kf_covariance(const aligner_kf_t *kf, double p[N * N])
{
    int i, j;
    if (!kf || !p || kf->k < 2) {
        return ALIGNER_ERR_ARG;
    }
    for (i = 0; i < N * N; i++) {
        p[i] = 0.0;
    }
    for (i = 0; i < kf->n; i++) {
        for (j = 0; j < kf->n; j++) {
            p[kf->keep[i] * N + kf->keep[j]] = kf->p[kf->p_cur][i * N + j] * (kf->d[i] * kf->d[j]);
        }
    }
    return ALIGNER_OK;
}

long aligner_kf_state_size(void)
{
    return (long)sizeof(aligner_kf_t);
}
