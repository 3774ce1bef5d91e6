/*
 * aligner_kf_run: the Kalman filter over a whole record in arrays (aligner_kf_run,
 * aligner_kf_run_bridged), through the step API of aligner_kf.c. C99, no allocation.
 */
#include "aligner_kf_internal.h"

static void put_row(const aligner_kf_estimate_t *o, long r, double *t_out, double *x_out, double *sigma_out,
                    double *nis_out, double *white_out)
{
    int i;
    t_out[r] = o->t_s;
    nis_out[r] = o->nis;
    if (white_out) {
        for (i = 0; i < ALIGNER_KF_MAX_Z; i++) {
            white_out[r * ALIGNER_KF_MAX_Z + i] = o->innov_white[i];
        }
    }
    for (i = 0; i < N; i++) {
        x_out[r * N + i] = o->x[i];
        sigma_out[r * N + i] = o->sigma[i];
    }
}

int aligner_kf_run(const aligner_kf_config_t *cfg, long n, const double *t_s, const double *imu,
                   const double *model_imu, const double *nav, long max_rows, double *t_out, double *x_out,
                   double *sigma_out, double *nis_out, double *white_out, long *rows, double *p_final,
                   long *bad_epoch)
{
    return aligner_kf_run_bridged(cfg, n, t_s, imu, model_imu, nav, 0, max_rows, t_out, x_out, sigma_out, nis_out,
                                  white_out, rows, p_final, bad_epoch);
}

int aligner_kf_run_bridged(const aligner_kf_config_t *cfg, long n, const double *t_s, const double *imu,
                           const double *model_imu, const double *nav, const unsigned char *bridged, long max_rows,
                           double *t_out, double *x_out, double *sigma_out, double *nis_out, double *white_out,
                           long *rows, double *p_final, long *bad_epoch)
{
    aligner_kf_t kf;
    aligner_kf_estimate_t o = {0};
    aligner_nav_t m;
    aligner_imu_t s, sm;
    long k, r = 0;
    int rc, i;
    if (bad_epoch) {
        *bad_epoch = -1;
    }
    if (rows) {
        *rows = 0;
    }
    if (!cfg || !t_s || !imu || !nav || !t_out || !x_out || !sigma_out || !nis_out || !rows
        || (cfg->model_imu && !model_imu)) {
        return ALIGNER_ERR_ARG;
    }
    if (n < 2 || max_rows < 1) {
        return ALIGNER_ERR_TOO_FEW;
    }
    for (k = 0; k < n; k++) {
        aligner_unpack_epoch(t_s, imu, nav, k, &s, &m);
        for (i = 0; model_imu && i < 3; i++) {
            sm.f_b_mps2[i] = model_imu[6 * k + i];
            sm.w_ib_b_radps[i] = model_imu[6 * k + 3 + i];
        }
        sm.t_s = t_s[k];
        if (k == 0) {
            rc = aligner_kf_init(&kf, cfg, &m);
            if (rc == ALIGNER_OK) {
                aligner_kf_read(&kf, &o);
                put_row(&o, r++, t_out, x_out, sigma_out, nis_out, white_out);
            }
        } else {
            rc = ALIGNER_OK;
        }
        if (rc == ALIGNER_OK) {
            rc = aligner_kf_step_bridged(&kf, &s, &m, cfg->model_imu ? &sm : 0, bridged && bridged[k] ? 1 : 0);
        }
        if (rc > 0) {
            if (r >= max_rows) {
                rc = ALIGNER_ERR_TOO_FEW;
            } else {
                aligner_kf_read(&kf, &o);
                put_row(&o, r++, t_out, x_out, sigma_out, nis_out, white_out);
            }
        }
        if (rc < 0) {
            if (bad_epoch) {
                *bad_epoch = k;
            }
            *rows = r;
            return rc;
        }
    }
    rc = aligner_kf_finish(&kf);
    if (rc > 0 && r < max_rows) {
        aligner_kf_read(&kf, &o);
        put_row(&o, r++, t_out, x_out, sigma_out, nis_out, white_out);
    } else if (rc > 0) {
        rc = ALIGNER_ERR_TOO_FEW;
    }
    *rows = r;
    if (rc < 0) {
        if (bad_epoch) {
            *bad_epoch = n - 1;
        }
        return rc;
    }
    if (p_final) {
        aligner_kf_covariance(&kf, p_final);
    }
    return ALIGNER_OK;
}
