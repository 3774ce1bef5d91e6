/*
 * aligner_kf_interval: the Kalman filter's covariance propagated once per measurement
 * interval (cfg.propagate_per_update): the interval's steps summed as they come, then one
 * step of the interval's length with F and G at its mean point (aligner_kf_propagate_at),
 * Qd with its third-order term F Qc F^T T^3 / 3 (without it the series' Qd over an interval
 * is indefinite where P is tight). An interval of one step is that step of the per-step
 * propagation, bit for bit (the sums are not used there, nor the third-order term).
 * C99, <math.h> only, no allocation, no global state.
 */
#include "aligner_kf_internal.h"

void aligner_kf_interval_add(const aligner_kf_t *kf, aligner_kf_interval_t *acc, const aligner_nav_t *m0,
                             const aligner_nav_t *m1, const double f0[3], const double w0[3], const double f1[3],
                             const double w1[3], const double *fm0, const double *wm0, const double *fm1,
                             const double *wm1, double white_scale)
{
    const double dt = m1->t_s - m0->t_s;
    int i;
    if (acc->n == 0) {
        acc->m0 = *m0;
        acc->t_s = 0.0;
        acc->white_dt = 0.0;
        for (i = 0; i < 3; i++) {
            acc->f_dt[i] = 0.0;
            acc->w_dt[i] = 0.0;
            acc->fm_dt[i] = 0.0;
            acc->wm_dt[i] = 0.0;
        }
    }
    aligner_kf_midpoint_imu(kf->cfg.imu_samples, f0, f1, acc->f);
    aligner_kf_midpoint_imu(kf->cfg.imu_samples, w0, w1, acc->w);
    if (fm0) {
        aligner_kf_midpoint_imu(kf->cfg.imu_samples, fm0, fm1, acc->fm);
        aligner_kf_midpoint_imu(kf->cfg.imu_samples, wm0, wm1, acc->wm);
    }
    acc->white = white_scale;
    for (i = 0; i < 3; i++) {
        acc->f_dt[i] += acc->f[i] * dt;
        acc->w_dt[i] += acc->w[i] * dt;
        if (fm0) {
            acc->fm_dt[i] += acc->fm[i] * dt;
            acc->wm_dt[i] += acc->wm[i] * dt;
        }
    }
    acc->white_dt += white_scale * dt;
    acc->t_s += dt;
    acc->n++;
}

int aligner_kf_interval_propagate(const aligner_kf_t *kf, aligner_kf_work_t *restrict work,
                                  aligner_kf_interval_t *acc, const aligner_nav_t *m1, double *x,
                                  const double *p_src, double *p_dst)
{
    const aligner_nav_t *m0 = &acc->m0;
    double rpy[3], v[3], f[3], w[3], fm[3], wm[3], white;
    const int one = acc->n == 1, model = kf->cfg.model_imu;
    int i;
    if (acc->n == 0) {
        return 0;
    }
    /* the masters' midpoint (as a step's), the IMU values' time-weighted means */
    for (i = 0; i < 3; i++) {
        rpy[i] = m0->rpy_rad[i] + 0.5 * aligner_wrap_pi(m1->rpy_rad[i] - m0->rpy_rad[i]);
        v[i] = 0.5 * (m0->v_ned_mps[i] + m1->v_ned_mps[i]);
        f[i] = one ? acc->f[i] : acc->f_dt[i] / acc->t_s;
        w[i] = one ? acc->w[i] : acc->w_dt[i] / acc->t_s;
        fm[i] = one ? acc->fm[i] : acc->fm_dt[i] / acc->t_s;
        wm[i] = one ? acc->wm[i] : acc->wm_dt[i] / acc->t_s;
    }
    white = one ? acc->white : acc->white_dt / acc->t_s;
    aligner_kf_propagate_at(kf, work, rpy, v, 0.5 * (m0->lat_rad + m1->lat_rad), 0.5 * (m0->h_m + m1->h_m),
                            m1->t_s - m0->t_s, f, w, model ? fm : 0, model ? wm : 0, white, !one, 1, x, p_src,
                            p_dst);
    acc->n = 0;
    return 1;
}
