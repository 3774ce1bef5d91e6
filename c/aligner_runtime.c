/*
 * aligner_runtime: streaming differential transfer alignment (see aligner_runtime.h and
 * c/README.md for the algorithm). C99, <math.h> only, no allocation, no global state.
 * The slave INS is aligner_ins.c's streaming strapdown.
 *
 * aligner/streaming.py and aligner/differential.py (ins="streaming") are the same
 * algorithm in Python; keep them in step (tests/test_c_runtime.py compares them to 1e-9).
 */
#include "aligner_runtime.h"

#include <math.h>

/* The library uses nothing from libc but <math.h>: GCC would turn the copy and zeroing
 * loops into calls of memcpy / memset (tests/test_c_runtime.py checks with nm). */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-tree-loop-distribute-patterns")
#endif

#include "aligner_bias_solve.h"
#include "aligner_misalignment.h"

/* |eps| beyond which the misalignment is refused (aligner.misalignment.EXACT_LIMIT_RAD) */
#define EXACT_LIMIT_RAD 3.0
/* |pitch| beyond which the Euler-difference forms are refused (PITCH_LIMIT_RAD, 89 deg) */
#define PITCH_LIMIT_RAD (89.0 * 3.14159265358979323846 / 180.0)



/* aligner_wrap_pi with its usual case (|a| <= pi, returned untouched) inline */
static double wrap_pi(double a)
{
    return fabs(a) <= 3.14159265358979323846 ? a : aligner_wrap_pi(a);
}

/* C_b^n = Rz(yaw) Ry(pitch) Rx(roll) (aligner_dcm_from_euler) from the angles' sines s
 * and cosines c */
static void dcm_from_trig(const double s[3], const double c[3], double d[9])
{
    /* the products grouped as generated/c/aligner_misalignment.c groups them */
    d[0] = c[2] * c[1];
    d[1] = -s[2] * c[0] + s[1] * (c[2] * s[0]);
    d[2] = s[1] * (c[2] * c[0]) + s[2] * s[0];
    d[3] = c[1] * s[2];
    d[4] = s[1] * (s[2] * s[0]) + c[2] * c[0];
    d[5] = s[2] * c[0] * s[1] - c[2] * s[0];
    d[6] = -s[1];
    d[7] = c[1] * s[0];
    d[8] = c[1] * c[0];
}

/* errors slave minus master of the INS state (q, v, lat, lon, h) against m */
static int errors(const aligner_runtime_t *rt, const double q[4], const double v[3], double lat,
                  double lon, double h, const aligner_nav_t *m, aligner_epoch_t *e)
{
    double rpy[3];
    int i;
    /* the master's sines and cosines, once: the misalignment and this epoch's bias solve */
    {
        const double ang[4] = {m->rpy_rad[0], m->rpy_rad[1], m->rpy_rad[2], m->lat_rad};
        aligner_sincos4(ang, e->sin4, e->cos4);
    }
    /* the slave's DCM, kept with the epoch for the next strapdown step */
    aligner_dcm_of_quat(q, e->c_slave);
    if (rt->cfg.misalignment_order == ALIGNER_MISALIGNMENT_EXACT) {
        /* from the two DCMs: the slave's Euler angles (three atan2) and their sines are
         * not needed */
        double c_m[9];
        dcm_from_trig(e->sin4, e->cos4, c_m);
        aligner_misalignment_exact_dcm(c_m, e->c_slave, e->err);
        if (!(sqrt(e->err[0] * e->err[0] + e->err[1] * e->err[1] + e->err[2] * e->err[2])
              <= EXACT_LIMIT_RAD)) {
            return ALIGNER_ERR_DIVERGED;
        }
    } else {
        double d[3];
        aligner_euler_from_dcm(e->c_slave, rpy); /* = aligner_euler_from_quat(q, rpy) */
        if (fabs(m->rpy_rad[1]) > PITCH_LIMIT_RAD || fabs(rpy[1]) > PITCH_LIMIT_RAD) {
            return ALIGNER_ERR_DIVERGED;
        }
        for (i = 0; i < 3; i++) {
            d[i] = wrap_pi(rpy[i] - m->rpy_rad[i]);
        }
        if (rt->cfg.misalignment_order == ALIGNER_MISALIGNMENT_FIRST) {
            aligner_misalignment_first_order(m->rpy_rad, d, e->err);
        } else {
            aligner_misalignment_second_order(m->rpy_rad, d, e->err);
        }
    }
    for (i = 0; i < 3; i++) {
        e->err[3 + i] = v[i] - m->v_ned_mps[i];
    }
    e->err[6] = lat - m->lat_rad;
    e->err[7] = wrap_pi(lon - m->lon_rad);
    e->err[8] = h - m->h_m;
    /* dv and dp are finite: differences of values the checks have bounded (the master's by
     * aligner_check_nav, the INS's by aligner_check_ins or its restart from the master); in the
     * exact form the norm test above has refused a NaN or infinite eps already */
    return rt->cfg.misalignment_order == ALIGNER_MISALIGNMENT_EXACT || aligner_finite3(e->err) ? ALIGNER_OK
                                                                                              : ALIGNER_ERR_DIVERGED;
}

/* How the rates of an epoch are differenced (numpy.gradient over the epochs of its
 * feedback segment): central (j-1, j, j+1); first epoch of the segment (one-sided,
 * j, j+1, j+2); last epoch (j-2, j-1, j); a segment of 2 epochs: the two-point
 * difference (numpy.gradient's edge_order=1); of 1 epoch: no rate (zero). */
#define RATE_CENTRAL 0
#define RATE_FIRST 1
#define RATE_LAST 2
#define RATE_TWO_POINT 3
#define RATE_NONE 4

/* Epoch i of the history, or *cur when i is the epoch k being stepped (not yet in the
 * history: it is stored only once its estimates succeeded, so a refused step needs no
 * copy of the slot it would overwrite) */
/* (History indices are never negative: taken unsigned, the modulo by the power of two
 * ALIGNER_HISTORY is a mask, where a signed one needs a correction for negatives.) */
static const aligner_epoch_t *epoch_at(const aligner_runtime_t *rt, long i, long k, const aligner_epoch_t *cur)
{
    return i == k ? cur : &rt->hist[(unsigned long)i % ALIGNER_HISTORY];
}

/* whether y[0..5], x[0..5] and tau are all finite: x * 0 is 0 for every finite x and NaN
 * otherwise (aligner_finite3), and a sum of such terms is 0 in any order exactly when every
 * term is; with GCC or clang the terms run as SIMD pairs (the test's answer does not depend
 * on the order of the sum) */
static int finite13(const double y[6], const double x[6], double tau)
{
#if defined(__GNUC__) || defined(__clang__)
    const aligner_v2d_t y01 = {y[0], y[1]}, y23 = {y[2], y[3]}, y45 = {y[4], y[5]};
    const aligner_v2d_t x01 = {x[0], x[1]}, x23 = {x[2], x[3]}, x45 = {x[4], x[5]};
    const aligner_v2d_t t = {tau, 0.0};
    const aligner_v2d_t s = (((y01 * 0.0 + y23 * 0.0) + (y45 * 0.0 + x01 * 0.0)) + ((x23 * 0.0 + x45 * 0.0) + t * 0.0));
    return s[0] + s[1] == 0.0;
#else
    return y[0] * 0.0 + y[1] * 0.0 + y[2] * 0.0 + y[3] * 0.0 + y[4] * 0.0 + y[5] * 0.0 + x[0] * 0.0 + x[1] * 0.0
               + x[2] * 0.0 + x[3] * 0.0 + x[4] * 0.0 + x[5] * 0.0 + tau * 0.0
           == 0.0;
#endif
}

/* The estimate of epoch j (segment [s0, s1], s1 the last epoch received in it) into
 * *o, filtering with y (updated); epoch k is *cur (epoch_at; k = -1: all in the history).
 * Returns ALIGNER_OK or ALIGNER_ERR_NUMERIC. */
static int emit(const aligner_runtime_t *rt, long j, long s0, long s1, int kind, double y[7],
                aligner_estimate_t *o, long k, const aligner_epoch_t *cur)
{
    const long base = kind == RATE_CENTRAL ? j - 1 : (kind == RATE_FIRST ? j : (kind == RATE_LAST ? j - 2 : s0));
    /* the usual step's epochs (central rate of j = k - 1: j - 1 and j in the history, k is
     * *cur) without epoch_at's tests */
    const int usual = kind == RATE_CENTRAL && j == k - 1;
    const aligner_epoch_t *e0 = usual ? &rt->hist[(unsigned long)base % ALIGNER_HISTORY] : epoch_at(rt, base, k, cur);
    const aligner_epoch_t *e1 = usual ? &rt->hist[(unsigned long)j % ALIGNER_HISTORY] : epoch_at(rt, base + 1, k, cur);
    const aligner_epoch_t *e2 = usual ? cur : epoch_at(rt, base + 2, k, cur);
    const aligner_epoch_t *ej = usual ? e1 : epoch_at(rt, j, k, cur);
    double ca = 0.0, cb = 0.0, cc = 0.0, rate[6], f_at[3], x[6], dt, tau, a;
    int i;

    /* numpy.gradient's second-order coefficients (edge_order=2 at the ends) */
    if (kind <= RATE_LAST) {
        const double dx1 = e1->t_s - e0->t_s, dx2 = e2->t_s - e1->t_s;
        if (kind == RATE_CENTRAL) {
            ca = -(dx2) / (dx1 * (dx1 + dx2));
            cb = (dx2 - dx1) / (dx1 * dx2);
            cc = dx1 / (dx2 * (dx1 + dx2));
        } else if (kind == RATE_FIRST) {
            ca = -(2.0 * dx1 + dx2) / (dx1 * (dx1 + dx2));
            cb = (dx1 + dx2) / (dx1 * dx2);
            cc = -dx1 / (dx2 * (dx1 + dx2));
        } else {
            ca = (dx2) / (dx1 * (dx1 + dx2));
            cb = -(dx2 + dx1) / (dx1 * dx2);
            cc = (2.0 * dx2 + dx1) / (dx2 * (dx1 + dx2));
        }
        /* eps' (0..2) and dv' (3..5) */
        for (i = 0; i < 6; i++) {
            rate[i] = ca * e0->err[i] + cb * e1->err[i] + cc * e2->err[i];
        }
    } else if (kind == RATE_TWO_POINT) {
        const double h = e1->t_s - e0->t_s;
        for (i = 0; i < 6; i++) {
            rate[i] = (e1->err[i] - e0->err[i]) / h;
        }
    } else {
        for (i = 0; i < 6; i++) {
            rate[i] = 0.0;
        }
    }

    /* the slave's specific force as a point value at t_j, O(h^2) (differential._at_epochs
     * over the segment: one-sided extrapolation at its ends) */
    if (rt->cfg.imu_samples == ALIGNER_SAMPLES_INSTANT || s1 == s0) {
        aligner_copy3(ej->f, f_at);
    } else {
        for (i = 0; i < 3; i++) {
            if (rt->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV) {
                if (j == s1) {
                    f_at[i] = 1.5 * ej->f[i] - 0.5 * epoch_at(rt, j - 1, k, cur)->f[i];
                } else {
                    f_at[i] = 0.5 * (ej->f[i] + epoch_at(rt, j + 1, k, cur)->f[i]);
                }
            } else {
                if (j == s0) {
                    f_at[i] = 1.5 * ej->f[i] - 0.5 * epoch_at(rt, j + 1, k, cur)->f[i];
                } else {
                    f_at[i] = 0.5 * (epoch_at(rt, j - 1, k, cur)->f[i] + ej->f[i]);
                }
            }
        }
    }

    if (rt->cfg.solve == ALIGNER_SOLVE_LINEAR) {
        aligner_bias_solve_linear(ej->master.rpy_rad, ej->master.v_ned_mps, ej->master.lat_rad,
                                  ej->master.h_m, f_at, ej->err, ej->err + 3, ej->err + 6, rate, rate + 3, x,
                                  x + 3);
    } else {
        aligner_bias_solve_nonlinear_trig(ej->sin4, ej->cos4, ej->sin4[3], ej->cos4[3],
                                          ej->master.v_ned_mps, ej->master.h_m, f_at,
                                          ej->err, ej->err + 3, ej->err + 6, rate, rate + 3, x, x + 3);
    }
    /* the per-epoch estimate of the uncorrected IMU: the residual plus the correction */
    for (i = 0; i < 6; i++) {
        x[i] = x[i] + rt->correction[i];
    }

    /* (in the usual step epoch j - 1 is e0) */
    dt = j == 0 ? epoch_at(rt, 1, k, cur)->t_s - rt->hist[0].t_s
                : ej->t_s - (usual ? e0 : epoch_at(rt, j - 1, k, cur))->t_s;
    if (rt->cfg.filter == ALIGNER_FILTER_MEAN) {
        /* expanding-window mean: y_k = y_{k-1} + (dt_k / W_k) (x_k - y_{k-1}), W_k = y[6]
         * the window; the first epochs of each INS run are left out (y kept, or y = x
         * while the window is still empty) */
        if (j - s0 >= ALIGNER_MEAN_START_EPOCHS) {
            /* epoch j weighted by its step times its weight (aligner_runtime_step_weighted;
             * 0: left out, y kept, or y = x while the window is still empty) */
            const double wdt = dt * ej->weight;
            y[6] += wdt;
            a = y[6] > 0.0 ? 1.0 - wdt / y[6] : 0.0;
        } else {
            a = y[6] > 0.0 ? 1.0 : 0.0;
        }
        tau = y[6];
    } else {
        /* first-order low-pass, exact for a held input, scheduled time constant */
        tau = rt->cfg.lowpass_growth * (ej->t_s - rt->init.t_s);
        if (tau < rt->cfg.lowpass_tau_s) {
            tau = rt->cfg.lowpass_tau_s;
        }
        a = exp(-dt / tau);
    }
    if (j == 0) {
        for (i = 0; i < 6; i++) {
            y[i] = (rt->cfg.filter == ALIGNER_FILTER_MEAN || rt->cfg.lowpass_init == ALIGNER_LOWPASS_FIRST)
                       ? x[i] : 0.0;
        }
    }
    for (i = 0; i < 6; i++) {
        y[i] = a * y[i] + (1.0 - a) * x[i];
    }

    /* all finite (finite13); *o is written only when the estimate is good (the step may
     * write it into the state) */
    if (!finite13(y, x, tau)) {
        return ALIGNER_ERR_NUMERIC;
    }
    /* element-wise copies (aligner_copy3), not loops: a copy loop may be compiled into a call
     * of libc's memmove, and the library uses nothing from libc but <math.h> */
    o->epoch = j;
    o->t_s = ej->t_s;
    o->tau_s = tau;
    aligner_copy3(y, o->bias_acc_mps2);
    aligner_copy3(y + 3, o->bias_gyro_radps);
    aligner_copy3(x, o->raw_acc_mps2);
    aligner_copy3(x + 3, o->raw_gyro_radps);
    aligner_copy3(ej->err, o->eps_rad);
    aligner_copy3(ej->err + 3, o->dv_mps);
    return ALIGNER_OK;
}

/* The estimates of the whole segment [s0, s1] that are still due when it closes (its
 * last epoch, or all of a segment shorter than 3 epochs) into out[*n_out]. */
static int close_segment(const aligner_runtime_t *rt, long s0, long s1, double y[7], aligner_estimate_t *out,
                         int *n_out)
{
    const long len = s1 - s0 + 1;
    int rc = ALIGNER_OK;
    if (len >= 3) {
        rc = emit(rt, s1, s0, s1, RATE_LAST, y, &out[(*n_out)++], -1, 0);
    } else if (len == 2) {
        rc = emit(rt, s0, s0, s1, RATE_TWO_POINT, y, &out[(*n_out)++], -1, 0);
        if (rc == ALIGNER_OK) {
            rc = emit(rt, s1, s0, s1, RATE_TWO_POINT, y, &out[(*n_out)++], -1, 0);
        }
    } else {
        rc = emit(rt, s0, s0, s1, RATE_NONE, y, &out[(*n_out)++], -1, 0);
    }
    return rc;
}

/* ------------------------------------------------------------------ API */

void aligner_config_default(aligner_config_t *cfg)
{
    if (!cfg) {
        return;
    }
    cfg->lowpass_tau_s = 0.75;
    cfg->lowpass_growth = 0.2;
    cfg->lowpass_init = ALIGNER_LOWPASS_ZERO;
    cfg->filter = ALIGNER_FILTER_MEAN;
    cfg->misalignment_order = ALIGNER_MISALIGNMENT_EXACT;
    cfg->solve = ALIGNER_SOLVE_NONLINEAR;
    cfg->imu_samples = ALIGNER_SAMPLES_INSTANT;
    cfg->feedback_interval_s = 0.0;
    cfg->reserved = 0;
}

int aligner_runtime_init(aligner_runtime_t *rt, const aligner_config_t *cfg, const aligner_nav_t *master0)
{
    int rc, i;
    if (!rt || !cfg || !master0) {
        return ALIGNER_ERR_ARG;
    }
    /* tau at least the shortest step: exp(-dt/tau) must not underflow to a frozen filter */
    if (!(isfinite(cfg->lowpass_tau_s) && cfg->lowpass_tau_s >= ALIGNER_MIN_DT_S && cfg->lowpass_tau_s <= 1e6
          && isfinite(cfg->lowpass_growth) && cfg->lowpass_growth >= 0.0 && cfg->lowpass_growth <= 1e3)
        || cfg->lowpass_init < 0 || cfg->lowpass_init > 1 || cfg->filter < 0 || cfg->filter > 1
        || cfg->misalignment_order < 0
        || cfg->misalignment_order > 2 || cfg->solve < 0 || cfg->solve > 1 || cfg->imu_samples < 0
        || cfg->imu_samples > 2 || !(isfinite(cfg->feedback_interval_s) && cfg->feedback_interval_s >= 0.0)) {
        return ALIGNER_ERR_ARG;
    }
    rc = aligner_check_nav(master0);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    rt->cfg = *cfg;
    rt->init = *master0;
    rt->n_epochs = 0;
    rt->n_out = 0;
    rt->finished = 0;
    rt->seg_start = 0;
    rt->next_edge = 1;
    rt->edge_step_s = (master0->t_s + cfg->feedback_interval_s) - master0->t_s;
    rt->y[6] = 0.0;
    for (i = 0; i < 6; i++) {
        rt->y[i] = 0.0;
        rt->correction[i] = 0.0;
    }
    return ALIGNER_OK;
}

int aligner_runtime_step(aligner_runtime_t *rt, const aligner_imu_t *imu, const aligner_nav_t *master)
{
    return aligner_runtime_step_weighted(rt, imu, master, 1.0);
}

int aligner_runtime_step_weighted(aligner_runtime_t *rt, const aligner_imu_t *imu, const aligner_nav_t *master,
                                  double weight)
{
    long k, s0, next_edge;
    aligner_epoch_t e;
    aligner_imu_t cur;
    aligner_ins_t ins_new;
    aligner_estimate_t outs[2];
    double q[4], v[3], pos[3], y[7], corr_new[6];
    const double *corr = rt ? rt->correction : 0; /* the IMU correction (corr_new from a restart on) */
    int rc, i, n_new = 0, restart = 0, in_ring = 0;
    if (!rt || !imu || !master) {
        return ALIGNER_ERR_ARG;
    }
    if (rt->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    k = rt->n_epochs;
    if (!(weight >= 0.0 && weight <= 1.0)) {
        return weight == weight ? ALIGNER_ERR_RANGE : ALIGNER_ERR_NONFINITE;
    }
    rc = aligner_check_pair_inline(imu, master);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    if (k == 0 ? imu->t_s != rt->init.t_s : (rc = aligner_check_step_inline(rt->hist[(unsigned long)(k - 1) % ALIGNER_HISTORY].t_s, imu->t_s)) != ALIGNER_OK) {
        return k == 0 ? ALIGNER_ERR_TIME : rc;
    }
    /* the filter works on a copy (a refused step leaves the state as it was) */
    aligner_copy3(rt->y, y);
    aligner_copy3(rt->y + 3, y + 3);
    y[6] = rt->y[6];
    s0 = rt->seg_start;
    next_edge = rt->next_edge;
    /* feedback: a new segment starts at the first sample at or after the next edge
     * t_0 + i * step (numpy.searchsorted(t, numpy.arange(t_0, ..., interval))) */
    if (k > 0 && rt->cfg.feedback_interval_s > 0.0 && imu->t_s >= rt->init.t_s + (double)next_edge * rt->edge_step_s) {
        restart = 1;
        while (rt->init.t_s + (double)next_edge * rt->edge_step_s <= imu->t_s) {
            next_edge++;
        }
        rc = close_segment(rt, s0, k - 1, y, outs, &n_new);
        if (rc != ALIGNER_OK) {
            return rc;
        }
        /* the correction is the filtered estimate at the segment's last epoch */
        aligner_copy3(outs[n_new - 1].bias_acc_mps2, corr_new);
        aligner_copy3(outs[n_new - 1].bias_gyro_radps, corr_new + 3);
        corr = corr_new;
        s0 = k;
    }
    cur.t_s = imu->t_s;
    for (i = 0; i < 3; i++) {
        cur.f_b_mps2[i] = imu->f_b_mps2[i] - corr[i];
        cur.w_ib_b_radps[i] = imu->w_ib_b_radps[i] - corr[3 + i];
    }
    if (k == 0 || restart) {
        /* the slave INS (re)starts from the master */
        aligner_ins_start(&ins_new, rt->cfg.imu_samples, master, &cur);
        for (i = 0; i < 4; i++) {
            q[i] = ins_new.q[i];
        }
        aligner_copy3(ins_new.v, v);
        pos[0] = ins_new.lat;
        pos[1] = ins_new.lon;
        pos[2] = ins_new.h;
    } else {
        /* the previous epoch's slave DCM is that of the INS's attitude, rt->ins.q */
        aligner_ins_propose_dcm(&rt->ins, &cur, rt->hist[(unsigned long)(k - 1) % ALIGNER_HISTORY].c_slave, q, v, pos);
        if (!aligner_ins_good(q, v, pos)) {
            return ALIGNER_ERR_DIVERGED; /* aligner_check_ins */
        }
    }
    e.t_s = imu->t_s;
    e.weight = weight;
    aligner_copy3(cur.f_b_mps2, e.f);
    e.master = *master;
    rc = errors(rt, q, v, pos[0], pos[1], pos[2], master, &e);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    /* the estimates this epoch completes (epoch k is e, stored in the history on success) */
    if (!restart && k - s0 == 2) {
        rc = emit(rt, s0, s0, k, RATE_FIRST, y, &outs[n_new++], k, &e);
        if (rc == ALIGNER_OK) {
            rc = emit(rt, s0 + 1, s0, k, RATE_CENTRAL, y, &outs[n_new++], k, &e);
        }
    } else if (!restart && k - s0 > 2) {
        /* the usual step's one estimate straight into the output ring: emit writes it only when
         * it succeeds, and nothing after it refuses the step */
        rc = emit(rt, k - 1, s0, k, RATE_CENTRAL, y, &rt->out[(unsigned long)(rt->n_out) % 2], k, &e);
        in_ring = 1;
    }
    if (rc != ALIGNER_OK) {
        return rc;
    }
    /* commit */
    rt->hist[(unsigned long)k % ALIGNER_HISTORY] = e;
    if (k == 0 || restart) {
        rt->ins = ins_new;
    } else {
        aligner_ins_commit(&rt->ins, &cur, q, v, pos);
    }
    rt->n_epochs = k + 1;
    rt->seg_start = s0;
    rt->next_edge = next_edge;
    aligner_copy3(y, rt->y);
    aligner_copy3(y + 3, rt->y + 3);
    rt->y[6] = y[6];
    if (restart) {
        aligner_copy3(corr_new, rt->correction);
        aligner_copy3(corr_new + 3, rt->correction + 3);
    }
    if (in_ring) {
        rt->n_out++;
        return 1;
    }
    for (i = 0; i < n_new; i++) {
        rt->out[(unsigned long)(rt->n_out) % 2] = outs[i];
        rt->n_out++;
    }
    return n_new;
}

long aligner_runtime_step_many(aligner_runtime_t *rt, long n, const aligner_imu_t *imu, const aligner_nav_t *master,
                               aligner_estimate_t *out, long *n_out, int *rc)
{
    long i, got = 0;
    int r = ALIGNER_OK, j;
    if (!rt || !imu || !master || !out || !n_out || n < 0) {
        r = ALIGNER_ERR_ARG;
        n = 0;
    }
    for (i = 0; i < n; i++) {
        r = aligner_runtime_step(rt, &imu[i], &master[i]);
        if (r < 0) {
            break;
        }
        for (j = r - 1; j >= 0; j--) {
            aligner_runtime_read(rt, j, &out[got++]);
        }
        r = ALIGNER_OK;
    }
    if (n_out) {
        *n_out = got;
    }
    if (rc) {
        *rc = r;
    }
    return i;
}

int aligner_runtime_finish(aligner_runtime_t *rt)
{
    aligner_estimate_t outs[2];
    double y[7];
    int rc, i, n_new = 0;
    if (!rt) {
        return ALIGNER_ERR_ARG;
    }
    if (rt->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    if (rt->n_epochs < 3) {
        return ALIGNER_ERR_TOO_FEW;
    }
    for (i = 0; i < 7; i++) {
        y[i] = rt->y[i];
    }
    rc = close_segment(rt, rt->seg_start, rt->n_epochs - 1, y, outs, &n_new);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    for (i = 0; i < 7; i++) {
        rt->y[i] = y[i];
    }
    for (i = 0; i < n_new; i++) {
        rt->out[(unsigned long)(rt->n_out) % 2] = outs[i];
        rt->n_out++;
    }
    rt->finished = 1;
    return n_new;
}

int aligner_runtime_read(const aligner_runtime_t *rt, int back, aligner_estimate_t *est)
{
    if (!rt || !est || back < 0 || back > 1 || rt->n_out <= back) {
        return ALIGNER_ERR_ARG;
    }
    *est = rt->out[(unsigned long)(rt->n_out - 1 - back) % 2];
    return ALIGNER_OK;
}

static void put(const aligner_estimate_t *o, double *est, double *raw, double *err, double *tau)
{
    const long r = 6 * o->epoch;
    int i;
    for (i = 0; i < 3; i++) {
        if (est) {
            est[r + i] = o->bias_acc_mps2[i];
            est[r + 3 + i] = o->bias_gyro_radps[i];
        }
        if (raw) {
            raw[r + i] = o->raw_acc_mps2[i];
            raw[r + 3 + i] = o->raw_gyro_radps[i];
        }
        if (err) {
            err[r + i] = o->eps_rad[i];
            err[r + 3 + i] = o->dv_mps[i];
        }
    }
    if (tau) {
        tau[o->epoch] = o->tau_s;
    }
}

int aligner_runtime_run(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                        const double *nav, double *est, double *raw, double *err, double *tau,
                        long *bad_epoch)
{
    return aligner_runtime_run_weighted(cfg, n, t_s, imu, nav, (const double *)0, est, raw, err, tau, bad_epoch);
}

int aligner_runtime_run_weighted(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                                 const double *nav, const double *weight, double *est, double *raw, double *err,
                                 double *tau, long *bad_epoch)
{
    return aligner_runtime_run_errors(cfg, n, t_s, imu, nav, weight, est, raw, err, (double *)0, tau, bad_epoch);
}

int aligner_runtime_run_errors(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                               const double *nav, const double *weight, double *est, double *raw, double *err,
                               double *dp, double *tau, long *bad_epoch)
{
    aligner_runtime_t rt;
    aligner_estimate_t o = {0};
    aligner_nav_t m;
    aligner_imu_t s;
    long k;
    int rc, j;
    if (bad_epoch) {
        *bad_epoch = -1;
    }
    if (!cfg || !t_s || !imu || !nav || n < 3) {
        return n < 3 ? ALIGNER_ERR_TOO_FEW : ALIGNER_ERR_ARG;
    }
    for (k = 0; k < n; k++) {
        aligner_unpack_epoch(t_s, imu, nav, k, &s, &m);
        rc = k == 0 ? aligner_runtime_init(&rt, cfg, &m) : ALIGNER_OK;
        if (rc == ALIGNER_OK) {
            rc = aligner_runtime_step_weighted(&rt, &s, &m, weight ? weight[k] : 1.0);
        }
        if (rc < 0) {
            if (bad_epoch) {
                *bad_epoch = k;
            }
            return rc;
        }
        if (dp) {
            /* epoch k, stored in the history by its successful step */
            aligner_copy3(rt.hist[(unsigned long)k % ALIGNER_HISTORY].err + 6, dp + 3 * k);
        }
        for (j = rc - 1; j >= 0; j--) {
            if (aligner_runtime_read(&rt, j, &o) == ALIGNER_OK) {
                put(&o, est, raw, err, tau);
            }
        }
    }
    rc = aligner_runtime_finish(&rt);
    if (rc < 0) {
        if (bad_epoch) {
            *bad_epoch = n - 1;
        }
        return rc;
    }
    for (j = rc - 1; j >= 0; j--) {
        if (aligner_runtime_read(&rt, j, &o) == ALIGNER_OK) {
            put(&o, est, raw, err, tau);
        }
    }
    return ALIGNER_OK;
}

const char *aligner_runtime_strerror(int code)
{
    switch (code) {
    case ALIGNER_OK:
        return "ok";
    case ALIGNER_ERR_ARG:
        return "bad argument (NULL pointer, setting out of range, or no estimate yet)";
    case ALIGNER_ERR_NONFINITE:
        return "a sample (time, specific force, rate, or the master's solution) is NaN or infinite";
    case ALIGNER_ERR_TIME:
        return "time not increasing, master and slave times differ, or sample 0 not at the init time";
    case ALIGNER_ERR_DIVERGED:
        return "the slave INS diverged from the master (misalignment beyond 3 rad, pitch within 1 deg of "
               "+-90 deg for the Euler-difference forms, or velocity/height out of range): a spike in the "
               "slave's samples, a bias too large for open loop (use feedback), or a bad time step";
    case ALIGNER_ERR_TOO_FEW:
        return "too few epochs";
    case ALIGNER_ERR_LATITUDE:
        return "the master's latitude is within 1e-6 rad of a pole (NED is singular there)";
    case ALIGNER_ERR_DT:
        return "time step out of range (shorter than 1e-6 s or longer than 1 s: a time unit error or a gap)";
    case ALIGNER_ERR_RANGE:
        return "a sample is outside the physical range (|f| > 600 m/s^2, |w| > 50 rad/s, |v| > 12 km/s, "
               "h outside [-12 km, 1000 km], |roll| > pi, |pitch| > pi/2, |yaw| or |lon| > 2 pi): a unit error "
               "or a corrupt value";
    case ALIGNER_ERR_NUMERIC:
        return "the update produced a non-finite value (state unchanged)";
    case ALIGNER_ERR_FINISHED:
        return "the runtime was already finished";
    default:
        return "unknown error code";
    }
}

long aligner_runtime_state_size(void)
{
    return (long)sizeof(aligner_runtime_t);
}
