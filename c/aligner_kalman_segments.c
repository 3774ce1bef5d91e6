/* A run of the Python Kalman filter's feedback segments in one call (aligner_kalman_segments.h):
 * the statements of aligner.estimators.kalman.filter.run's loop and of the Python helpers
 * it calls (aligner.runtime.streaming's quaternion functions, as Python floats there: the
 * C runtime's aligner_ins.h functions, the same arithmetic), in the same order; the strapdown and the model steps by the compiled functions the
 * loop calls through ctypes. */
#include <math.h>

#include "aligner_batch_ins.h"
#include "aligner_filter_steps.h"
#include "aligner_ins.h"
#include "aligner_kalman_segments.h"
#include "aligner_kalman_state.h"

#define NS ALIGNER_KALMAN_STATE_N
#define NCORR 21
/* whether aligner.runtime.streaming.euler_from_quat(q) is finite (the check
 * aligner.core.ins.integrate makes of the start's Euler angles) */
static int euler_finite(const double *q)
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double c0 = 1.0 - 2.0 * (y * y + z * z), c3 = 2.0 * (x * y + w * z), c6 = 2.0 * (x * z - w * y);
    double c7 = 2.0 * (y * z + w * x), c8 = 1.0 - 2.0 * (x * x + y * y);
    return isfinite(atan2(c7, c8)) && isfinite(atan2(-c6, sqrt(c7 * c7 + c8 * c8))) && isfinite(atan2(c3, c0));
}

/* the work buffer's parts for segments of at most e epochs, m rows: f, w corrected (e x 3),
 * q_att (e x 4), v, dpos (e x 3), f, w at the midpoints (e x 3), z (e x m), the
 * strapdown's work */
static long fixed_doubles(long e, long m)
{
    return e * (3 + 3 + 4 + 3 + 3 + 3 + 3 + m);
}

long aligner_kalman_segments_work_doubles(long max_epochs, long m)
{
    if (max_epochs < 2 || max_epochs > ALIGNER_SEGMENTS_MAX_STEPS + 1 || m < 1 || m > ALIGNER_FILTER_STEPS_MAX_Z)
        return 0;
    return fixed_doubles(max_epochs, m) + aligner_batch_integrate_work_doubles(max_epochs);
}

long aligner_kalman_segments(long n_seg, const long *bounds, const long *seg_first, long n_epochs, const double *t_s,
                             const double *f_b_mps2, const double *w_ib_b_radps, const unsigned char *meas,
                             const long *upd, const double *nav_rpy_rad, const double *nav_v_ned_mps, long k0,
                             const double *dt_s,
                             const double *rpy_mid, const double *v_mid, const double *lat_mid, const double *h_mid,
                             long u0, const double *h, long n_parts, const long *parts, long n,
                             const long *keep, const double *flex_omega_radps, const double *flex_zeta,
                             const double *q_psd, const double *d, const double *r_diag, int gravity_model,
                             const double *gauss, double block_seconds, double tol_v_mps, double tol_pos_m,
                             int max_sweeps, double pole_limit_rad, int feedback, double *x, double *p, double *corr,
                             double *q_start, double *start, double *x_rows, double *p_diag_rows, double *nis_rows,
                             double *white_rows, double *seg_corr, double *work, long work_doubles)
{
    double xn[ALIGNER_FILTER_STEPS_MAX_STATE], pn[ALIGNER_FILTER_STEPS_MAX_STATE * ALIGNER_FILTER_STEPS_MAX_STATE];
    double est[NS], cn[NCORR], qn[4], sn[6], diag[4], p0[3], neg_eps[3], q_eps[4];
    long m = 3 * n_parts, i, j, c;
    if (n_seg < 0 || n < 1 || n > ALIGNER_FILTER_STEPS_MAX_STATE || n_parts < 1 || m > ALIGNER_FILTER_STEPS_MAX_Z)
        return -1;
    for (c = 0; c < n_parts; c++)
        if (parts[c] != ALIGNER_SEGMENTS_VELOCITY && parts[c] != ALIGNER_SEGMENTS_ATTITUDE_ROTVEC)
            return -1;
    for (i = 0; i < n; i++)
        if (keep[i] < 0 || keep[i] >= NS)
            return -1;
    for (i = 0; i < n_seg; i++) {
        long a = bounds[i], b = bounds[i + 1], ne = b - a + 1, n_upd = seg_first[i + 1] - seg_first[i];
        long us = seg_first[i], rc, need = aligner_kalman_segments_work_doubles(ne, m);
        double *fc, *wc, *q_att, *v, *dpos, *fm, *wm, *z, *ins_work;
        int ok;
        if (b <= a || b >= n_epochs || need == 0 || need > work_doubles || n_upd > ne)
            return i;
        fc = work;
        wc = fc + 3 * ne;
        q_att = wc + 3 * ne;
        v = q_att + 4 * ne;
        dpos = v + 3 * ne;
        fm = dpos + 3 * ne;
        wm = fm + 3 * ne;
        z = wm + 3 * ne;
        ins_work = work + fixed_doubles(ne, m);
        /* f_c = (f - corr_a) C_sb_hat, w_c = (w - corr_g) C_sb_hat with C_sb_hat the identity
         * (the caller's condition): each product's sum is its one nonzero term, exactly, but
         * for the sign of a zero (a difference of -0.0, a -0.0 sample less a zero correction,
         * stays -0.0 here where the matrix product's sum with +0.0 terms gives +0.0) */
        for (j = 0; j < ne; j++)
            for (c = 0; c < 3; c++) {
                fc[3 * j + c] = f_b_mps2[3 * (a + j) + c] - corr[3 + c];
                wc[3 * j + c] = w_ib_b_radps[3 * (a + j) + c] - corr[c];
            }
        /* aligner.core.ins.integrate's checks of the start, then the strapdown */
        p0[0] = start[3];
        p0[1] = start[4];
        p0[2] = start[5];
        ok = euler_finite(q_start);
        for (c = 0; c < 6; c++)
            ok = ok && isfinite(start[c]);
        if (!ok || !(fabs(p0[0]) < pole_limit_rad))
            return i;
        q_att[0] = q_start[1];                 /* scalar-last, as the batch strapdown takes it */
        q_att[1] = q_start[2];
        q_att[2] = q_start[3];
        q_att[3] = q_start[0];
        for (c = 0; c < 3; c++) {
            v[c] = start[c];
            dpos[c] = 0.0;
        }
        for (j = 3; j < 3 * ne; j++)
            dpos[j] = 0.0;
        if (aligner_batch_integrate_instant(ne, t_s + a, fc, wc, p0, gravity_model, gauss, block_seconds, tol_v_mps,
                                            tol_pos_m, max_sweeps, q_att, v, dpos, ins_work, diag) != ALIGNER_BATCH_OK)
            return i;
        /* the measurements of the segment's updates (aligner.estimators.kalman.model.measurement_values) */
        for (j = 0; j < n_upd; j++) {
            long u = us + j, k = upd[u], ii = k - a;
            for (c = 0; c < n_parts; c++) {
                double *zr = z + j * m + 3 * c;
                if (parts[c] == ALIGNER_SEGMENTS_VELOCITY) {
                    zr[0] = v[3 * ii] - nav_v_ned_mps[3 * k];
                    zr[1] = v[3 * ii + 1] - nav_v_ned_mps[3 * k + 1];
                    zr[2] = v[3 * ii + 2] - nav_v_ned_mps[3 * k + 2];
                } else {
                    double qs[4], qm[4];
                    aligner_quat_from_euler(nav_rpy_rad + 3 * k, qm);   /* the master's (measurement_values' q_master) */
                    qs[0] = q_att[4 * ii + 3];
                    qs[1] = q_att[4 * ii];
                    qs[2] = q_att[4 * ii + 1];
                    qs[3] = q_att[4 * ii + 2];
                    aligner_rotvec_between(qm, qs, zr);
                }
            }
        }
        /* the IMU at the steps' midpoints (aligner.core.samples.at_midpoints, instant, order 2) */
        for (j = 0; j + 1 < ne; j++)
            for (c = 0; c < 3; c++) {
                fm[3 * j + c] = 0.5 * (fc[3 * j + c] + fc[3 * (j + 1) + c]);
                wm[3 * j + c] = 0.5 * (wc[3 * j + c] + wc[3 * (j + 1) + c]);
            }
        for (j = 0; j < n; j++)
            xn[j] = x[j];
        for (j = 0; j < n * n; j++)
            pn[j] = p[j];
        rc = aligner_filter_model_steps(n, keep, b - a, rpy_mid + 3 * (a - k0), v_mid + 3 * (a - k0),
                                        lat_mid + (a - k0), h_mid + (a - k0), fm, wm, flex_omega_radps, flex_zeta,
                                        q_psd, dt_s + (a - k0), 0, d, m, meas + a + 1, h + (us - u0) * m * n, z,
                                        r_diag, xn, pn, x_rows + us * n, p_diag_rows + us * n, nis_rows + us,
                                        white_rows + us * m);
        if (rc != n_upd)
            return i;
        for (c = 0; c < NCORR; c++)
            cn[c] = corr[c];
        for (c = 0; c < 4; c++)
            qn[c] = q_start[c];
        for (c = 0; c < 6; c++)
            sn[c] = start[c];
        if (feedback && b < n_epochs - 1) {
            const double *q_end = q_att + 4 * (ne - 1);
            double q_sol[4];
            for (j = 0; j < NS; j++)
                est[j] = 0.0;
            for (j = 0; j < n; j++)
                est[keep[j]] = d[j] * xn[j];
            /* C <- exp(-[eps x]) C in quaternions */
            for (c = 0; c < 3; c++)
                neg_eps[c] = -est[ALIGNER_KALMAN_STATE_EPS + c];
            q_sol[0] = q_end[3];
            q_sol[1] = q_end[0];
            q_sol[2] = q_end[1];
            q_sol[3] = q_end[2];
            aligner_rotvec_quat(neg_eps, q_eps);
            aligner_quat_mul(q_eps, q_sol, qn);
            for (c = 0; c < 3; c++) {
                sn[c] = v[3 * (ne - 1) + c] - est[ALIGNER_KALMAN_STATE_DV + c];
                sn[3 + c] = (p0[c] + dpos[3 * (ne - 1) + c]) - est[ALIGNER_KALMAN_STATE_DP + c];
            }
            /* the residual biases mapped back by C_sb_hat^T, the identity: added */
            for (c = 0; c < 3; c++) {
                cn[c] = corr[c] + est[ALIGNER_KALMAN_STATE_B_G + c];
                cn[3 + c] = corr[3 + c] + est[ALIGNER_KALMAN_STATE_B_A + c];
                cn[6 + c] = corr[6 + c] + est[ALIGNER_KALMAN_STATE_MU + c];
            }
            for (c = 0; c < NCORR; c++)
                if (!isfinite(cn[c]))
                    return i;
            for (j = 0; j < n; j++)             /* everything is fed back (no lever arm, no flexure) */
                xn[j] = 0.0;
        }
        /* the segment made: its state committed */
        for (c = 0; c < NCORR; c++)
            seg_corr[i * NCORR + c] = corr[c];
        for (c = 0; c < NCORR; c++)
            corr[c] = cn[c];
        for (c = 0; c < 4; c++)
            q_start[c] = qn[c];
        for (c = 0; c < 6; c++)
            start[c] = sn[c];
        for (j = 0; j < n; j++)
            x[j] = xn[j];
        for (j = 0; j < n * n; j++)
            p[j] = pn[j];
    }
    return n_seg;
}
