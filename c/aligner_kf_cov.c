/*
 * aligner_kf_cov: the Kalman filter's covariance propagation: the initial covariance, the
 * propagation over the structure aligner_kf_structure.c finds, and the blocked product
 * both it and the update (aligner_kf_update.c) use.
 * C99, <math.h> only, no allocation, no global state.
 */
#include <stddef.h>

#include "aligner_kf_internal.h"

/* three output rows (c0, c1, c2 of coef; o0, o1, o2 of out) times the rows src over the
 * columns j .. j + W - 1, for each j = j, j + W, .. while the block fits in ncol: 3 W sums
 * in registers, each from +0.0 over u ascending (the plain loop's order) */
#define ROWS3_BLOCKS(W)                                                          \
    for (; j + (W) <= ncol; j += (W)) {                                          \
        double s0[W] = {0.0}, s1[W] = {0.0}, s2[W] = {0.0};                      \
        for (u = 0; u < m; u++) {                                                \
            const double *pl = src[u] + j, e0 = c0[u], e1 = c1[u], e2 = c2[u];   \
            for (q = 0; q < (W); q++) {                                          \
                s0[q] += e0 * pl[q];                                             \
                s1[q] += e1 * pl[q];                                             \
                s2[q] += e2 * pl[q];                                             \
            }                                                                    \
        }                                                                        \
        for (q = 0; q < (W); q++) {                                              \
            o0[j + q] = s0[q];                                                   \
            o1[j + q] = s1[q];                                                   \
            o2[j + q] = s2[q];                                                   \
        }                                                                        \
    }

/* out[r * ostride + j] = the sum over u = 0, 1, .. m - 1 (ascending, from +0.0) of
 * coef[r * cstride + u] src[u][j], for r < nr (1 or 3) and j < ncol: the product of a few
 * rows with a list of rows, three output rows and a block of columns at a time in
 * registers (ROWS3_BLOCKS): with AVX's sixteen 4-wide registers blocks of 12, then 8 and
 * 4 columns (9 accumulators, 3 broadcast coefficients, 3 rows' loads); with SSE2's 2-wide
 * ones 6, 4 and 2; then one at a time. Each entry's sum is in the plain loop's order, so
 * the bits of the entry do not depend on the blocking (nor on the instruction set). */
void aligner_kf_rows_times(int nr, const double *coef, int cstride, int m, const double *const *src, int ncol,
                           double *out, int ostride)
{
    int j = 0, u, q;
    if (nr == 3) {
        const double *c0 = coef, *c1 = coef + cstride, *c2 = coef + 2 * cstride;
        double *o0 = out, *o1 = out + ostride, *o2 = out + 2 * ostride;
#if defined(__AVX__)
        ROWS3_BLOCKS(12)
        ROWS3_BLOCKS(8)
        ROWS3_BLOCKS(4)
#else
        ROWS3_BLOCKS(6)
        ROWS3_BLOCKS(4)
        ROWS3_BLOCKS(2)
#endif
        for (; j < ncol; j++) {
            double s0 = 0.0, s1 = 0.0, s2 = 0.0;
            for (u = 0; u < m; u++) {
                const double pv = src[u][j];
                s0 += c0[u] * pv;
                s1 += c1[u] * pv;
                s2 += c2[u] * pv;
            }
            o0[j] = s0;
            o1[j] = s1;
            o2[j] = s2;
        }
        return;
    }
    for (j = 0; j + 4 <= ncol; j += 4) {
        double s0[4] = {0.0, 0.0, 0.0, 0.0};
        for (u = 0; u < m; u++) {
            const double *pl = src[u] + j, e = coef[u];
            for (q = 0; q < 4; q++) {
                s0[q] += e * pl[q];
            }
        }
        for (q = 0; q < 4; q++) {
            out[j + q] = s0[q];
        }
    }
    for (; j + 2 <= ncol; j += 2) {
        double s0[2] = {0.0, 0.0};
        for (u = 0; u < m; u++) {
            const double *pl = src[u] + j, e = coef[u];
            for (q = 0; q < 2; q++) {
                s0[q] += e * pl[q];
            }
        }
        for (q = 0; q < 2; q++) {
            out[j + q] = s0[q];
        }
    }
    for (; j < ncol; j++) {
        double s0 = 0.0;
        for (u = 0; u < m; u++) {
            s0 += coef[u] * src[u][j];
        }
        out[j] = s0;
    }
}

/* the IMU value over a step [k-1, k] (aligner.kalman._midpoint_imu): the mean of two
 * instant samples, else the interval mean itself */
void aligner_kf_midpoint_imu(int samples, const double a0[3], const double a1[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        out[i] = samples == ALIGNER_SAMPLES_INSTANT ? 0.5 * (a0[i] + a1[i])
                 : samples == ALIGNER_SAMPLES_MEAN_PREV ? a1[i] : a0[i];
    }
}

/* P0 (scaled, reduced) from the prior and the lever-arm correlation of the transfer
 * (aligner.kalman._initial_covariance): x0 = A n, A = I with A[eps, r] = -H_att[:, r],
 * A[dv, r] = -H_vel[:, r], A[dp, r] = -H_pos[:, dp]^-1 H_pos[:, r] (H_pos[:, dp] is
 * diagonal). w0: the slave's rate at t_0 as a point value. */
void aligner_kf_initial_covariance(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const double w0[3],
                                   double *p)
{
    aligner_kf_initial_work_t *const ws = &work->initial;
    double *const a = ws->a, *const pf = ws->pf, *const hv = ws->hv, *const ha = ws->ha, *const he = ws->he;
    double *const hp = ws->hp;
    int i, j, l;
    for (i = 0; i < N * N; i++) {
        a[i] = 0.0;
    }
    for (i = 0; i < N; i++) {
        a[i * N + i] = 1.0;
    }
    if (kf->cfg.estimate_lever_arm) {
        aligner_kalman_measurement_jacobians(kf->init.rpy_rad, kf->init.v_ned_mps, kf->init.lat_rad, kf->init.h_m,
                                             w0, hv, ha, he, hp);
        for (i = 0; i < 3; i++) {
            for (j = 0; j < 3; j++) {
                a[(EPS_ + i) * N + LEVER_ + j] = -ha[i * N + LEVER_ + j];
                a[(DV_ + i) * N + LEVER_ + j] = -hv[i * N + LEVER_ + j];
                a[(DP_ + i) * N + LEVER_ + j] = -(hp[i * N + LEVER_ + j] / hp[i * N + DP_ + i]);
            }
        }
    }
    /* pf = A diag(prior^2) A^T */
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) {
            double s = 0.0;
            for (l = 0; l < N; l++) {
                s += a[i * N + l] * (kf->prior[l] * kf->prior[l]) * a[j * N + l];
            }
            pf[i * N + j] = s;
        }
    }
    for (i = 0; i < kf->n; i++) {
        for (j = 0; j < kf->n; j++) {
            p[i * N + j] = pf[kf->keep[i] * N + kf->keep[j]] / (kf->d[i] * kf->d[j]);
        }
    }
}

/* A 3 x 3 block of B A^T: rows b0 (3 rows of B, N apart) against rows a0 (3 rows of A): the
 * sums over the columns t = pr[0..m-1] (A's structure) or, pr NULL, t = j0 .. j0 + m - 1
 * (its span), each ascending from 0.0, nine sums in registers; written to the block's
 * lower triangle in out (rows ND_MAX apart; entry (r, c) where c <= r + off, off the
 * block's row offset minus its column offset). Inlined, so the two kinds of columns are
 * two loops without a test in them. */
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline void bat_block3(const double *b0, const double *a0, const int *pr, int m, int j0, double *out, int off)
{
    const double *b1 = b0 + N, *b2 = b1 + N, *a1 = a0 + N, *a2 = a1 + N;
    double s00 = 0.0, s01 = 0.0, s02 = 0.0, s10 = 0.0, s11 = 0.0, s12 = 0.0;
    double s20 = 0.0, s21 = 0.0, s22 = 0.0;
    int u, r, c;
    for (u = 0; u < m; u++) {
        const int t = pr ? pr[u] : j0 + u;
        const double x0 = b0[t], x1 = b1[t], x2 = b2[t], y0 = a0[t], y1 = a1[t], y2 = a2[t];
        s00 += x0 * y0;
        s01 += x0 * y1;
        s02 += x0 * y2;
        s10 += x1 * y0;
        s11 += x1 * y1;
        s12 += x1 * y2;
        s20 += x2 * y0;
        s21 += x2 * y1;
        s22 += x2 * y2;
    }
    {
        const double blk[9] = {s00, s01, s02, s10, s11, s12, s20, s21, s22};
        for (r = 0; r < 3; r++) {
            for (c = 0; c < 3 && c <= r + off; c++) {
                out[r * ND_MAX + c] = blk[3 * r + c];
            }
        }
    }
}

/* the dynamic rows' coefficients at the columns cols[0 .. m-1] (ascending) of coef (rows N
 * apart, one per dynamic row) times the rows src (aligner_kf_rows_times: each entry the sum over u
 * ascending), a group of rows (aligner_kf_model_structure: three, or one) at a time, into
 * out (rows N apart, one per dynamic row) */
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline void dyn_groups_times(const aligner_kf_t *kf, const double *coef, const int *cols, int m,
                                    const double *const *src, int ncol, double *out)
{
    double cf[3 * N];
    int di, r, u;
    /* cols ascending and distinct: cols[u] = u when its ends are 0 and m - 1, and the rows'
     * own entries are the coefficients, no gather needed */
    const int identity = m > 0 && cols[0] == 0 && cols[m - 1] == m - 1;
    for (di = 0; di < kf->n_dyn; di += kf->dgrp[di]) {
        const int nr = kf->dgrp[di] == 3 ? 3 : 1;
        if (identity) {
            aligner_kf_rows_times(nr, coef + di * N, N, m, src, ncol, out + di * N, N);
            continue;
        }
        for (r = 0; r < nr; r++) {
            for (u = 0; u < m; u++) {
                cf[r * N + u] = coef[(di + r) * N + cols[u]];
            }
        }
        aligner_kf_rows_times(nr, cf, N, m, src, ncol, out + di * N, N);
    }
}

/* dynamic row di's products over the span of its structure (A's exact zeros included)
 * rather than over the structure: the span at most an eighth longer */
static int dense_span(const aligner_kf_t *kf, int di)
{
    const int m = kf->pnzc[di], span = kf->pnz[di * N + m - 1] + 1 - kf->pnz[di * N];
    return 8 * span <= 9 * m;
}

/* x <- Phi x, P <- Phi P Phi^T + Qd over [k-1, k] (scaled, reduced), from F, G of the
 * generated model at the step's midpoint (aligner.kalman.discrete_model): the columns
 * of the axis matrices and the flexure from the model IMU (cfg.model_imu: fm, wm, else
 * NULL), with additive states the bias, axis-matrix and white-noise columns turned by
 * C A C^T (A the IMU correction, C = C_b^n); then the configuration's rows and columns,
 * the series Phi = I + F dt + (F dt)^2/2, Qd = Qc dt + (F Qc + Qc F^T) dt^2/2, Qc = G
 * diag(q) G^T (aligner.kalman.series_discretise), the flexure's 2x2 blocks exact. Only
 * the rows of the navigation errors and the flexure (the dyn states) are dynamic; the
 * biases, mu, the lever arm and the axis matrices are constants, so their rows of Phi
 * are unit rows (F's rows are zero there: tests/test_derive_kalman.py checks it). So
 * Phi = I + A with A = F dt + (F dt)^2 / 2 nonzero on the dynamic rows only, over their
 * structure (pnz), and with B = A P (the dynamic rows)
 *     Phi P Phi^T = P + B + B^T + B A^T,
 * nnz(A) n multiply-adds for B and about nnz(A) (n_dyn + 1) / 2 for B A^T's lower
 * triangle, instead of the 2 n^3 of the dense product: the constant block is P's, the rest formed on the lower triangle and
 * mirrored (P' is symmetric by construction; the dense product is, to rounding); Qd is
 * added on its possible nonzeros. Everything is formed scaled (D^-1 F D, D^-1 G). */
void aligner_kf_propagate(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const aligner_nav_t *m0,
                          const aligner_nav_t *m1, const double f0[3], const double w0[3], const double f1[3],
                          const double w1[3], const double *fm0, const double *wm0, const double *fm1,
                          const double *wm1, double white_scale, int copy_consts, double *x, const double *p_src,
                          double *p_dst)
{
    double rpy[3], v[3], f[3], w[3], fm[3], wm[3];
    int i;
    for (i = 0; i < 3; i++) {
        rpy[i] = m0->rpy_rad[i] + 0.5 * aligner_wrap_pi(m1->rpy_rad[i] - m0->rpy_rad[i]);
        v[i] = 0.5 * (m0->v_ned_mps[i] + m1->v_ned_mps[i]);
    }
    if (fm0) {
        aligner_kf_midpoint_imu(kf->cfg.imu_samples, fm0, fm1, fm);
        aligner_kf_midpoint_imu(kf->cfg.imu_samples, wm0, wm1, wm);
    }
    aligner_kf_midpoint_imu(kf->cfg.imu_samples, f0, f1, f);
    aligner_kf_midpoint_imu(kf->cfg.imu_samples, w0, w1, w);
    aligner_kf_propagate_at(kf, work, rpy, v, 0.5 * (m0->lat_rad + m1->lat_rad), 0.5 * (m0->h_m + m1->h_m),
                            m1->t_s - m0->t_s, f, w, fm0 ? fm : 0, fm0 ? wm : 0, white_scale, 0, copy_consts, x, p_src,
                            p_dst);
}

/* aligner_kf_propagate over a step of dt at the point (rpy, v, lat, h; the IMU f, w, the
 * model IMU's fm, wm or NULL) its F and G are evaluated at; third: Qd with the term
 * F Qc F^T dt^3 / 3 too (aligner_kf_internal.h) */
void aligner_kf_propagate_at(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const double rpy[3],
                             const double v[3], double lat, double h, double dt, const double f[3], const double w[3],
                             const double *fm, const double *wm, double white_scale, int third, int copy_consts,
                             double *x, const double *p_src, double *p_dst)
{
    /* the step's arrays (F, G, Qc, Qd, A = Phi - I, B = A P, B A^T, F Qc, ...) in kf's scratch
     * (ws->name: one base register and the array's offset in each address, as on a stack) */
    aligner_kf_propagate_work_t *const ws = &work->propagate;
    double half_dt2, third_dt3;
    const int n = kf->n, nd = kf->n_dyn, nq = kf->nq;
    const int q0 = nq > 0 ? kf->noisy[0] : 0, q1 = nq > 0 ? kf->noisy[nq - 1] : -1, q_dense = q1 - q0 + 1 == nq;
    int i, j, l, di, u, v2;
    if (fm) {
        aligner_kalman_jacobians(rpy, v, lat, h, fm, wm, kf->cfg.flexure_omega_radps, kf->cfg.flexure_zeta, ws->fj,
                                 ws->gj);
        for (i = 0; i < N; i++) {
            for (j = MA_; j < N; j++) {
                ws->cols[i * (N - MA_) + j - MA_] = ws->fj[i * N + j];
            }
        }
    }
    aligner_kalman_jacobians(rpy, v, lat, h, f, w, kf->cfg.flexure_omega_radps, kf->cfg.flexure_zeta, ws->fj,
                             ws->gj);
    if (fm) {
        for (i = 0; i < N; i++) {
            for (j = MA_; j < N; j++) {
                ws->fj[i * N + j] = ws->cols[i * (N - MA_) + j - MA_];
            }
        }
    }
    if (kf->additive) {
        /* rows dv (acc) and eps (gyro): the bias, axis-matrix and white-noise columns times C A C^T */
        double c[9], ca[9], t[9];
        int s, r, k;
        aligner_dcm_from_euler(rpy, c);
        for (s = 0; s < 2; s++) {
            const double *am = s == 0 ? kf->a_acc : kf->a_gyro;
            const int row = s == 0 ? DV_ : EPS_, bias = s == 0 ? BA_ : BG_, mm = s == 0 ? MA_ : MG_;
            const int noise = s == 0 ? ALIGNER_KALMAN_STATE_N_ACC : ALIGNER_KALMAN_STATE_N_GYRO;
            int fcols[9];
            aligner_kf_mat3_mul(c, am, ca);
            for (i = 0; i < 3; i++) {          /* t = (C A) C^T */
                for (j = 0; j < 3; j++) {
                    t[3 * i + j] = ca[3 * i] * c[3 * j] + ca[3 * i + 1] * c[3 * j + 1] + ca[3 * i + 2] * c[3 * j + 2];
                }
            }
            for (k = 0; k < 3; k++) {
                fcols[k] = bias + k;
            }
            for (k = 0; k < 6; k++) {
                fcols[3 + k] = mm + k;
            }
            for (k = 0; k < 9; k++) {
                double col[3];
                for (r = 0; r < 3; r++) {
                    col[r] = ws->fj[(row + r) * N + fcols[k]];
                }
                for (r = 0; r < 3; r++) {
                    ws->fj[(row + r) * N + fcols[k]] =
                        t[3 * r] * col[0] + t[3 * r + 1] * col[1] + t[3 * r + 2] * col[2];
                }
            }
            for (k = 0; k < 3; k++) {
                double col[3];
                for (r = 0; r < 3; r++) {
                    col[r] = ws->gj[(row + r) * NW + noise + k];
                }
                for (r = 0; r < 3; r++) {
                    ws->gj[(row + r) * NW + noise + k] =
                        t[3 * r] * col[0] + t[3 * r + 1] * col[1] + t[3 * r + 2] * col[2];
                }
            }
        }
    }
    /* the configuration's rows and columns, scaled (D^-1 F D, D^-1 G): F's dynamic rows
     * (zero off their structure, aligner_kf_model_structure), times dt */
    for (di = 0; di < nd; di++) {
        const double *frow = ws->fj + kf->keep[kf->dyn[di]] * N;
        const int *nzr = kf->fnz + di * N;
        for (j = 0; j < n; j++) {
            ws->fs[di * N + j] = 0.0;
            ws->fdt[di * N + j] = 0.0;
        }
        for (u = 0; u < kf->fnzc[di]; u++) {
            j = nzr[u];
            ws->fs[di * N + j] = frow[kf->keep[j]] * kf->fsc[di * N + u];
            ws->fdt[di * N + j] = ws->fs[di * N + j] * dt;
        }
    }
    /* the step's densities: the white noises (VRW, ARW) times white_scale on a step a bridged
     * sample enters (aligner.estimators.kalman.filter.bridged_psd), the walks as configured */
    for (l = 0; l < NW; l++) {
        ws->q_psd[l] = kf->cfg.q_psd[l];
    }
    if (white_scale != 1.0) {
        for (l = 0; l < 3; l++) {
            ws->q_psd[ALIGNER_KALMAN_STATE_N_ACC + l] *= white_scale;
            ws->q_psd[ALIGNER_KALMAN_STATE_N_GYRO + l] *= white_scale;
        }
    }
    /* Qc = G diag(q) G^T (scaled) on the noisy states, as the sum over the noise inputs
     * (ascending) of q_l g_l g_l^T over the states each drives; lower triangle, mirrored */
    for (u = 0; u < nq; u++) {
        /* the noisy rows zero on the noisy states, over their span where it is them (F Qc
         * then takes the rows dense there) */
        double *restrict qr = ws->qc + kf->noisy[u] * N;
        if (q_dense) {
            for (j = q0; j <= q1; j++) {
                qr[j] = 0.0;
            }
        } else {
            for (v2 = 0; v2 < nq; v2++) {
                qr[kf->noisy[v2]] = 0.0;
            }
        }
    }
    for (l = 0; l < NW; l++) {
        const int *gl = kf->gn + l * N, m = kf->gnc[l];
        double gq[N];
        for (u = 0; u < m; u++) {
            gq[u] = ws->gj[kf->keep[gl[u]] * NW + l] / kf->d[gl[u]];
        }
        for (u = 0; u < m; u++) {
            const double e = gq[u] * ws->q_psd[l];
            for (v2 = 0; v2 <= u; v2++) {
                ws->qc[gl[u] * N + gl[v2]] += e * gq[v2];
            }
        }
    }
    for (u = 0; u < nq; u++) {
        const int r = kf->noisy[u];
        for (v2 = 0; v2 < u; v2++) {
            ws->qc[kf->noisy[v2] * N + r] = ws->qc[r * N + kf->noisy[v2]];
        }
    }
    /* A = Phi - I = F dt + (F dt)^2 / 2 on the dynamic rows, each row dense over the span
     * of its structure (pnz[di * N] to its last; a group's rows share it): a[di * N + j]
     * the entry at column j, exact zeros off the structure. (F dt)^2: each entry the sum
     * over the dynamic columns ascending of its products, exact zero terms included or
     * not (a finite sum begun at +0.0 is never -0.0, so adding +-0.0 changes no bit): with
     * the navigation errors the only dynamic states, (F dt)[dyn rows, dyn columns] (F dt)[dyn
     * rows, :] by the blocked kernel, a group of three rows at a time over every column
     * (zero off the row's structure, which holds that of (F dt)^2) where AVX's 4-wide
     * blocks make that cheaper (21 states: 34,893 -> 33,711 instructions a step); else (the
     * 2-wide SSE2 blocks: 41,613 -> 42,348; the flexure's fifteen dynamic rows) over each
     * row's structure */
#if defined(__AVX__)
    const int dense_square = kf->theta < 0;
#else
    const int dense_square = 0;
#endif
    if (dense_square) {
        const double *rows[ND_MAX];
        for (u = 0; u < nd; u++) {
            rows[u] = ws->fdt + u * N;
        }
        dyn_groups_times(kf, ws->fdt, kf->dyn, nd, rows, n, ws->a);
    } else {
        for (di = 0; di < nd; di++) {
            double *ar = ws->a + di * N;
            const int *nzr = kf->fnz + di * N, j0 = kf->pnz[di * N], j1 = kf->pnz[di * N + kf->pnzc[di] - 1];
            int t;
            for (t = j0; t <= j1; t++) {
                ar[t] = 0.0;
            }
            /* row dl of F dt over the span of its structure, zeros included; that span lies
             * in the row's own */
            for (u = 0; u < kf->fnzc[di]; u++) {
                const int dl = kf->dyn_of[nzr[u]];
                if (dl >= 0 && kf->fnzc[dl] > 0) {
                    const double e = ws->fdt[di * N + nzr[u]], *fl = ws->fdt + dl * N;
                    const int l0 = kf->fnz[dl * N], l1 = kf->fnz[dl * N + kf->fnzc[dl] - 1];
                    for (t = l0; t <= l1; t++) {
                        ar[t] += e * fl[t];
                    }
                }
            }
        }
    }
    for (di = 0; di < nd; di++) {
        double *ar = ws->a + di * N;
        const int j0 = kf->pnz[di * N], j1 = kf->pnz[di * N + kf->pnzc[di] - 1];
        int t;
        for (t = j0; t <= j1; t++) {
            ar[t] = ws->fdt[di * N + t] + ar[t] / 2;
        }
    }
    /* (F Qc)_rc on the dynamic rows: over F's noisy columns, each times its row of Qc over
     * the noisy states' span where they are all of it (the zeros there, off the states Qc
     * couples it to, exact zero terms: no bit of a sum begun at +0.0 changes), else over
     * the states Qc couples it to */
    for (di = 0; !q_dense && di < nd; di++) {
        const int *qr = kf->fqz + di * N;
        for (v2 = 0; v2 < nq; v2++) {
            ws->fq[di * N + kf->noisy[v2]] = 0.0;
        }
        for (u = 0; u < kf->fqc[di]; u++) {
            const int c = qr[u], *qn = kf->qn + c * N;
            const double e = ws->fs[di * N + c];
            int t;
            for (t = 0; t < kf->qnc[c]; t++) {
                ws->fq[di * N + qn[t]] += e * ws->qc[c * N + qn[t]];
            }
        }
    }
    if (q_dense) {
        /* F[dyn, noisy] Qc[noisy, q0..q1] by the blocked kernel, a group of three rows at a
         * time: each entry the sum over the noisy states ascending, F's noisy columns'
         * order with exact zero terms between (no bit changes) */
        const double *rows[N];
        for (v2 = 0; v2 < nq; v2++) {
            rows[v2] = ws->qc + kf->noisy[v2] * N + q0;
        }
        dyn_groups_times(kf, ws->fs, kf->noisy, nq, rows, q1 - q0 + 1, ws->fq + q0);
    }
    /* Qd = Qc dt + (F Qc + Qc F^T) dt^2 / 2 on its lower triangle's possible nonzeros */
    half_dt2 = dt * dt / 2;
    third_dt3 = dt * dt * dt / 3;
    for (u = 0; u < kf->nqd; u++) {
        const int *q = kf->qd + 3 * u, r = q[0], c = q[1], kind = q[2];
        const double q_rc = kind & 1 ? ws->qc[r * N + c] : 0.0;
        const double a_rc = kind & 2 ? ws->fq[kf->dyn_of[r] * N + c] : 0.0;
        const double a_cr = kind & 4 ? ws->fq[kf->dyn_of[c] * N + r] : 0.0;
        ws->qd[u] = q_rc * dt + (a_rc + a_cr) * half_dt2;
    }
    for (u = 0; third && u < kf->nqd3; u++) {
        /* + (F Qc F^T)_rc dt^3 / 3: F Qc's row r times F's row c over the noisy states */
        const int *q = kf->qd + 3 * u, r = q[0], c = q[1];
        if (q[2] & 8) {
            const double *fqr = ws->fq + kf->dyn_of[r] * N, *fsc = ws->fs + kf->dyn_of[c] * N;
            double s3 = 0.0;
            for (v2 = 0; v2 < nq; v2++) {
                s3 += fqr[kf->noisy[v2]] * fsc[kf->noisy[v2]];
            }
            ws->qd[u] = (u < kf->nqd ? ws->qd[u] : 0.0) + s3 * third_dt3;
        }
    }
    if (kf->theta >= 0) {
        /* the flexure's blocks (theta_i, theta'_i) exact, scaled */
        for (i = 0; i < 3; i++) {
            double pf[4], qf[4];
            const int r[2] = {kf->theta + i, kf->theta + 3 + i};
            aligner_kf_flexure_discrete(kf->cfg.flexure_omega_radps[i], kf->cfg.flexure_zeta[i],
                                        kf->cfg.q_psd[ALIGNER_KALMAN_STATE_U_FLEX + i], dt, pf, qf);
            for (u = 0; u < 2; u++) {
                for (v2 = 0; v2 < 2; v2++) {
                    ws->a[kf->flex_a[4 * i + 2 * u + v2]] = u == v2 ? pf[3 * u] - 1.0
                                                        : pf[2 * u + v2] / kf->d[r[u]] * kf->d[r[v2]];
                }
            }
            ws->qd[kf->flex_q[3 * i]] = qf[0] / (kf->d[r[0]] * kf->d[r[0]]);
            ws->qd[kf->flex_q[3 * i + 1]] = qf[2] / (kf->d[r[1]] * kf->d[r[0]]);
            ws->qd[kf->flex_q[3 * i + 2]] = qf[3] / (kf->d[r[1]] * kf->d[r[1]]);
        }
    }
    /* x <- (I + A) x on the dynamic rows (over each row's span: the exact zeros of A
     * there change no bit of the sum) */
    for (di = 0; di < nd; di++) {
        const int j0 = kf->pnz[di * N], j1 = kf->pnz[di * N + kf->pnzc[di] - 1];
        double sx = 0.0;
        for (j = j0; j <= j1; j++) {
            sx += ws->a[di * N + j] * x[j];
        }
        ws->xn[di] = x[kf->dyn[di]] + sx;
    }
    for (di = 0; di < nd; di++) {
        x[kf->dyn[di]] = ws->xn[di];
    }
    /* (I + A) P (I + A)^T = P + B + B^T + B A^T, B = A P (the dynamic rows; a constant
     * row of A is zero): B over A's nonzeros, then the lower triangle of the dynamic rows,
     * mirrored; the constant block is P's */
    for (di = 0; di < nd; di += kf->dgrp[di]) {
        const int nr = kf->dgrp[di] == 3 ? 3 : 1, j0 = kf->pnz[di * N], m = kf->pnzc[di];
        const double *rows[N];
        /* a group's three rows together: each row of P read once for the three; over their
         * span (A's exact zeros there change no bit) where it is at most an eighth more than
         * the structure, else over the structure (coefficients gathered) */
        if (dense_span(kf, di)) {
            for (u = 0; u < kf->pnz[di * N + m - 1] + 1 - j0; u++) {
                rows[u] = p_src + (j0 + u) * N;
            }
            aligner_kf_rows_times(nr, ws->a + di * N + j0, N, u, rows, n, ws->b + di * N, N);
        } else {
            double ac[3 * N];
            int r;
            for (u = 0; u < m; u++) {
                rows[u] = p_src + kf->pnz[di * N + u] * N;
                for (r = 0; r < nr; r++) {
                    ac[r * N + u] = ws->a[(di + r) * N + kf->pnz[di * N + u]];
                }
            }
            aligner_kf_rows_times(nr, ac, N, m, rows, n, ws->b + di * N, N);
        }
    }
    /* B A^T on the lower triangle of the dynamic rows, a group of rows (aligner_kf_model_structure)
     * against a group at a time: entry (di, dj) the sum over the span of row dj of A ascending
     * of B_di,t A_dj,t (A's exact zeros there change no bit) */
    for (di = 0; di < nd; di += kf->dgrp[di]) {
        int dj;
        for (dj = 0; dj <= di; dj += kf->dgrp[dj]) {
            const int j0 = kf->pnz[dj * N], j1 = kf->pnz[dj * N + kf->pnzc[dj] - 1];
            if (kf->dgrp[di] == 3 && kf->dgrp[dj] == 3 && !dense_span(kf, dj)) {
                /* over the structure */
                bat_block3(ws->b + di * N, ws->a + dj * N, kf->pnz + dj * N, kf->pnzc[dj], 0,
                           ws->bat + di * ND_MAX + dj, di - dj);
            } else if (kf->dgrp[di] == 3 && kf->dgrp[dj] == 3) {
                bat_block3(ws->b + di * N, ws->a + dj * N, NULL, j1 - j0 + 1, j0, ws->bat + di * ND_MAX + dj,
                           di - dj);
            } else {
                int r, c, t;
                for (r = 0; r < (kf->dgrp[di] == 3 ? 3 : 1); r++) {
                    const double *br = ws->b + (di + r) * N;
                    for (c = 0; c < (kf->dgrp[dj] == 3 ? 3 : 1) && dj + c <= di + r; c++) {
                        const double *ac = ws->a + (dj + c) * N;
                        double sp = 0.0;
                        for (t = j0; t <= j1; t++) {
                            sp += br[t] * ac[t];
                        }
                        ws->bat[(di + r) * ND_MAX + dj + c] = sp;
                    }
                }
            }
        }
    }
    if (p_dst != p_src && copy_consts) {
        /* the constant states' rows copied whole (their dynamic columns are written below):
         * the constant block is P's. A plain loop: the library calls nothing from libc but
         * <math.h> (the pragma of aligner_kf_internal.h keeps gcc from making it a memcpy) */
        for (u = 0; u < kf->n_const; u++) {
            const double *src = p_src + kf->consts[u] * N;
            double *dst = p_dst + kf->consts[u] * N;
            for (j = 0; j < n; j++) {
                dst[j] = src[j];
            }
        }
    }
    for (di = 0; di < nd; di++) {
        const int i1 = kf->dyn[di];
        const double *br = ws->b + di * N;
        int dj;
        for (dj = 0; dj <= di; dj++) {
            const int j1 = kf->dyn[dj];
            const double e = ((p_src[i1 * N + j1] + br[j1]) + ws->b[dj * N + i1]) + ws->bat[di * ND_MAX + dj];
            p_dst[i1 * N + j1] = e;
            p_dst[j1 * N + i1] = e;
        }
        for (u = 0; u < kf->n_const; u++) {
            const int c = kf->consts[u];
            const double e = p_src[i1 * N + c] + br[c];
            p_dst[i1 * N + c] = e;
            p_dst[c * N + i1] = e;
        }
    }
    /* + Qd (scaled), kept symmetric */
    for (u = 0; u < (third ? kf->nqd3 : kf->nqd); u++) {
        const int r = kf->qd[3 * u], c = kf->qd[3 * u + 1];
        p_dst[r * N + c] += ws->qd[u];
        if (r != c) {
            p_dst[c * N + r] += ws->qd[u];
        }
    }
}
