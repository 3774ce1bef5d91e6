/* The Python Kalman filter's per-step arithmetic (aligner/estimators/kalman/steps.py):
 * covariance propagation by given Phi, Qd and Joseph-form updates, the statements of
 * aligner.estimators.kalman.steps.numpy_steps and aligner.estimators.kalman.model.joseph_update
 * in the same order, on the stack (no allocation). */
#include <math.h>

#include "aligner_filter_steps.h"
#include "aligner_kalman.h"
#include "aligner_kalman_state.h"

#define NMAX ALIGNER_FILTER_STEPS_MAX_STATE
#define ZMAX ALIGNER_FILTER_STEPS_MAX_Z

/* Every sum below is formed term by term in ascending order of its index from 0.0, as
 * a dot product would, but row by row (c[i][.] += a[i][k] b[k][.]): the terms of one row
 * are independent, so the compiler vectorises them and no sum waits on the one before. */

/* out[j] = sum over c < cnt of coef[c] b[ks[c]][j] (b row-major, rows of ldb), j < cols:
 * each sum 0.0 + its first term, then the others in ascending c, as a dot product adds
 * them. Four columns at a time with their sums in registers (each column's sum still
 * its own, term by term in the same order: the same bits as a sum kept in out[j]). */
static void combine_rows(long cols, long cnt, const long *ks, const double *coef, const double *b, long ldb,
                         double *out)
{
    long j, c;
    for (j = 0; j + 4 <= cols; j += 4) {
        const double *b0 = b + ks[0] * ldb + j;
        double a = coef[0];
        double s0 = 0.0 + a * b0[0], s1 = 0.0 + a * b0[1], s2 = 0.0 + a * b0[2], s3 = 0.0 + a * b0[3];
        for (c = 1; c < cnt; c++) {
            const double *bc = b + ks[c] * ldb + j;
            a = coef[c];
            s0 += a * bc[0];
            s1 += a * bc[1];
            s2 += a * bc[2];
            s3 += a * bc[3];
        }
        out[j] = s0;
        out[j + 1] = s1;
        out[j + 2] = s2;
        out[j + 3] = s3;
    }
    for (; j < cols; j++) {
        double acc = 0.0 + coef[0] * b[ks[0] * ldb + j];
        for (c = 1; c < cnt; c++)
            acc += coef[c] * b[ks[c] * ldb + j];
        out[j] = acc;
    }
}

/* x <- Phi x, P <- (Phi P) Phi^T + Qd, the sums over the nonzero entries of Phi only
 * (about half of them at 15 states: the bias rows are the identity's), in the same
 * ascending order: a product 0 x v adds a zero, which changes no sum of finite terms,
 * so the result is the dense loop's to the bit while P and x are finite. A row of
 * zeros keeps its first term (k = 0, a zero product) added to 0.0, as a dot product. */
static void propagate(long n, const double *phi, const double *qd, double *x, double *p)
{
    double xt[NMAX], t[NMAX * NMAX], tt[NMAX * NMAX], u[NMAX * NMAX], coef[NMAX * NMAX];
    long nz[NMAX * NMAX], cnt[NMAX];
    long i, j, k, c;
    for (i = 0; i < n; i++) {
        long m = 0;
        for (k = 0; k < n; k++)
            if (phi[i * n + k] != 0.0) {
                nz[i * n + m] = k;
                coef[i * n + m++] = phi[i * n + k];
            }
        if (!m) {
            nz[i * n] = 0;
            coef[i * n] = phi[i * n];
            m = 1;
        }
        cnt[i] = m;
    }
    for (i = 0; i < n; i++) {
        double acc = 0.0;
        for (c = 0; c < cnt[i]; c++)
            acc += coef[i * n + c] * x[nz[i * n + c]];
        xt[i] = acc;
    }
    for (i = 0; i < n; i++) {                   /* t = Phi P, row i */
        x[i] = xt[i];
        combine_rows(n, cnt[i], nz + i * n, coef + i * n, p, n, t + i * n);
    }
    for (i = 0; i < n; i++)                     /* t^T, so that t Phi^T is made by rows too */
        for (j = 0; j < n; j++)
            tt[j * n + i] = t[i * n + j];
    for (j = 0; j < n; j++)                     /* u = (t Phi^T)^T, row j: sum over k of phi[j][k] t^T[k][.] */
        combine_rows(n, cnt[j], nz + j * n, coef + j * n, tt, n, u + j * n);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            p[i * n + j] = u[j * n + i] + qd[i * n + j];
}

/* One Joseph-form update (aligner.estimators.kalman.model.joseph_update); white (m) and
 * the NIS written; -2 when S is not positive definite (x, p untouched then). */
static int joseph(long n, long m, const double *h, const double *z, const double *r, double *x, double *p,
                  double *white, double *nis)
{
    double ph[NMAX * ZMAX], s[ZMAX * ZMAX], l[ZMAX * ZMAX], li[ZMAX * ZMAX], innov[ZMAX];
    double lhp[ZMAX * NMAX], kt[ZMAX * NMAX], ikh[NMAX * NMAX], t[NMAX * NMAX];
    long i, j, k, a, b;
    for (a = 0; a < m; a++) {                   /* z - H x */
        double acc = 0.0;
        for (k = 0; k < n; k++)
            acc += h[a * n + k] * x[k];
        innov[a] = z[a] - acc;
    }
    for (i = 0; i < n; i++)                     /* P H^T (n x m) */
        for (a = 0; a < m; a++) {
            double acc = 0.0;
            for (k = 0; k < n; k++)
                acc += p[i * n + k] * h[a * n + k];
            ph[i * m + a] = acc;
        }
    for (a = 0; a < m; a++)                     /* S = H P H^T + R */
        for (b = 0; b < m; b++) {
            double acc = 0.0;
            for (i = 0; i < n; i++)
                acc += h[a * n + i] * ph[i * m + b];
            s[a * m + b] = acc;
        }
    for (a = 0; a < m; a++)
        s[a * m + a] += r[a];
    for (a = 0; a < m; a++)                     /* symmetrised: 0.5 (S + S^T) */
        for (b = 0; b < a; b++) {
            double v = 0.5 * (s[a * m + b] + s[b * m + a]);
            s[a * m + b] = v;
            s[b * m + a] = v;
        }
    for (j = 0; j < m; j++) {                   /* Cholesky, lower: S = L L^T */
        double d = s[j * m + j];
        for (k = 0; k < j; k++)
            d -= l[j * m + k] * l[j * m + k];
        if (!(d > 0.0))
            return -2;
        l[j * m + j] = sqrt(d);
        for (i = j + 1; i < m; i++) {
            double v = s[i * m + j];
            for (k = 0; k < j; k++)
                v -= l[i * m + k] * l[j * m + k];
            l[i * m + j] = v / l[j * m + j];
        }
    }
    for (j = 0; j < m; j++) {                   /* L^-1, lower triangular */
        for (i = 0; i < j; i++)
            li[i * m + j] = 0.0;
        li[j * m + j] = 1.0 / l[j * m + j];
        for (i = j + 1; i < m; i++) {
            double acc = 0.0;
            for (k = j; k < i; k++)
                acc += l[i * m + k] * li[k * m + j];
            li[i * m + j] = -acc / l[i * m + i];
        }
    }
    *nis = 0.0;
    for (a = 0; a < m; a++) {                   /* w = L^-1 innov */
        double acc = 0.0;
        for (b = 0; b <= a; b++)
            acc += li[a * m + b] * innov[b];
        white[a] = acc;
        *nis += acc * acc;
    }
    for (a = 0; a < m; a++)                     /* L^-1 H P (m x n) */
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (b = 0; b <= a; b++)
                acc += li[a * m + b] * ph[i * m + b];
            lhp[a * n + i] = acc;
        }
    for (a = 0; a < m; a++)                     /* K^T = L^-T L^-1 H P */
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (b = a; b < m; b++)
                acc += li[b * m + a] * lhp[b * n + i];
            kt[a * n + i] = acc;
        }
    for (i = 0; i < n; i++) {                   /* x + (L^-1 H P)^T w */
        double acc = 0.0;
        for (a = 0; a < m; a++)
            acc += white[a] * lhp[a * n + i];
        x[i] += acc;
    }
    for (i = 0; i < n; i++)                     /* I - K H */
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            for (a = 0; a < m; a++)
                acc += kt[a * n + i] * h[a * n + j];
            ikh[i * n + j] = (i == j ? 1.0 : 0.0) - acc;
        }
    for (i = 0; i < n; i++)                     /* (I - K H) P */
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            for (k = 0; k < n; k++)
                acc += ikh[i * n + k] * p[k * n + j];
            t[i * n + j] = acc;
        }
    for (i = 0; i < n; i++)                     /* ... (I - K H)^T + K R K^T */
        for (j = 0; j < n; j++) {
            double acc = 0.0, kr = 0.0;
            for (k = 0; k < n; k++)
                acc += t[i * n + k] * ikh[j * n + k];
            for (a = 0; a < m; a++)
                kr += kt[a * n + i] * r[a] * kt[a * n + j];
            p[i * n + j] = acc + kr;
        }
    for (i = 0; i < n; i++)                     /* symmetrised */
        for (j = 0; j < i; j++) {
            double v = 0.5 * (p[i * n + j] + p[j * n + i]);
            p[i * n + j] = v;
            p[j * n + i] = v;
        }
    return 0;
}

/* One step of the filter: x, P propagated by phi, qd (ns x ns), then, where `update`, the
 * Joseph update by the next update's rows of h, z (the *u-th) and its estimate and P's
 * diagonal written to the *u-th rows of x_rows, p_diag_rows (and *u advanced). Returns 0,
 * or -1 where S is not positive definite. */
static int step(long ns, long m, const double *phi, const double *qd, unsigned char update, const double *h,
                const double *z, const double *r_diag, double *x, double *p, double *x_rows, double *p_diag_rows,
                double *nis_rows, double *white_rows, long *u)
{
    long i, k = *u;
    propagate(ns, phi, qd, x, p);
    if (!update)
        return 0;
    if (joseph(ns, m, h + k * m * ns, z + k * m, r_diag, x, p, white_rows + k * m, nis_rows + k) != 0)
        return -1;
    for (i = 0; i < ns; i++) {
        x_rows[k * ns + i] = x[i];
        p_diag_rows[k * ns + i] = p[i * ns + i];
    }
    *u = k + 1;
    return 0;
}

long aligner_filter_steps(long ns, long m, long n_steps, const double *phi, const double *qd,
                          const unsigned char *update, const double *h, const double *z, const double *r_diag,
                          double *x, double *p, double *x_rows, double *p_diag_rows, double *nis_rows,
                          double *white_rows)
{
    long j, u = 0;
    if (ns < 1 || ns > NMAX || m < 1 || m > ZMAX || n_steps < 0)
        return -1;
    for (j = 0; j < n_steps; j++)
        if (step(ns, m, phi + j * ns * ns, qd + j * ns * ns, update[j], h, z, r_diag, x, p, x_rows, p_diag_rows,
                 nis_rows, white_rows, &u) != 0)
            return -2;
    return u;
}

/* c = a b (a: rows x inner, b: inner x cols, row-major) by rows over a's nonzero entries,
 * each sum from 0.0 in ascending order (the first term: the first nonzero one, or the
 * last of a row of zeros, added to 0.0), by combine_rows */
static void product(long rows, long inner, long cols, const double *a, const double *b, double *c)
{
    long ks[NMAX];
    double coef[NMAX];
    long i, k, c0, m;
    for (i = 0; i < rows; i++) {
        const double *ai = a + i * inner;
        for (c0 = 0; c0 < inner - 1 && ai[c0] == 0.0; c0++)
            ;
        ks[0] = c0;
        coef[0] = ai[c0];
        m = 1;
        for (k = c0 + 1; k < inner; k++)
            if (ai[k] != 0.0) {
                ks[m] = k;
                coef[m++] = ai[k];
            }
        combine_rows(cols, m, ks, coef, b, cols, c + i * cols);
    }
}

/* third: Qd with the term F Qc F^T dt^3 / 3 too (an interval's one step, settings.propagation
 * "update": aligner.estimators.kalman.model.series_discretise) */
static void series_step(long n, long w, const double *fs, const double *gs, const double *q_psd, double dt,
                        int third, double *ph, double *qs)
{
    double fdt[NMAX * NMAX], sq[NMAX * NMAX], qc[NMAX * NMAX], fqc[NMAX * NMAX];
    double gq[NMAX * NMAX], gt[NMAX * NMAX];
    double h2 = dt * dt / 2.0;
    long i, j, a;
    if (n < 1 || w < 1)       /* refused by the callers; said here so that the compiler knows every row is set */
        return;
    for (i = 0; i < n * n; i++)
        fdt[i] = fs[i] * dt;
    product(n, n, n, fdt, fdt, sq);
    for (i = 0; i < n; i++)                   /* I + F dt, then + (F dt)^2 / 2 */
        for (j = 0; j < n; j++)
            ph[i * n + j] = (i == j ? fdt[i * n + j] + 1.0 : fdt[i * n + j]) + sq[i * n + j] * 0.5;
    for (i = 0; i < n; i++)                   /* G diag(q), and G^T */
        for (a = 0; a < w; a++) {
            gq[i * w + a] = gs[i * w + a] * q_psd[a];
            gt[a * n + i] = gs[i * w + a];
        }
    product(n, w, n, gq, gt, qc);             /* Qc = (G diag(q)) G^T, by rows */
    product(n, n, n, fs, qc, fqc);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            qs[i * n + j] = (fqc[i * n + j] + fqc[j * n + i]) * h2 + qc[i * n + j] * dt;
    if (third) {
        const double h3 = dt * dt * dt / 3.0;
        for (i = 0; i < n; i++)               /* F^T, into gt (its n x w no longer needed) */
            for (j = 0; j < n; j++)
                gt[j * n + i] = fs[i * n + j];
        product(n, n, n, fqc, gt, sq);        /* (F Qc) F^T */
        for (i = 0; i < n * n; i++)
            qs[i] += sq[i] * h3;
    }
}

long aligner_filter_series(long n, long w, long n_steps, const double *f, const double *g, const double *q_psd,
                           const double *dt_s, const unsigned char *third, double *phi, double *qd)
{
    long s;
    if (n < 1 || n > NMAX || w < 1 || w > NMAX || n_steps < 0)
        return -1;
    for (s = 0; s < n_steps; s++)
        series_step(n, w, f + s * n * n, g + s * n * w, q_psd, dt_s[s], third && third[s], phi + s * n * n,
                    qd + s * n * n);
    return 0;
}

/* Phi, Qd (n x n) of step s of the generated model over the kept states (aligner_filter_model's step) */
static void model_step(long n, const long *keep, long s, const double *rpy_rad, const double *v_ned_mps,
                       const double *lat_rad, const double *h_m, const double *f_b_mps2, const double *w_ib_b_radps,
                       const double *flex_omega_radps, const double *flex_zeta, const double *q_psd, const double *dt_s,
                       const unsigned char *third, double *ph, double *qs)
{
    double ff[ALIGNER_KALMAN_STATE_N * ALIGNER_KALMAN_STATE_N], gg[ALIGNER_KALMAN_STATE_N * ALIGNER_KALMAN_STATE_N_NOISE];
    double fr[NMAX * NMAX], gr[NMAX * ALIGNER_KALMAN_STATE_N_NOISE];
    long i, j;
    aligner_kalman_jacobians(rpy_rad + 3 * s, v_ned_mps + 3 * s, lat_rad[s], h_m[s], f_b_mps2 + 3 * s,
                             w_ib_b_radps + 3 * s, flex_omega_radps, flex_zeta, ff, gg);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++)
            fr[i * n + j] = ff[keep[i] * ALIGNER_KALMAN_STATE_N + keep[j]];
        for (j = 0; j < ALIGNER_KALMAN_STATE_N_NOISE; j++)
            gr[i * ALIGNER_KALMAN_STATE_N_NOISE + j] = gg[keep[i] * ALIGNER_KALMAN_STATE_N_NOISE + j];
    }
    series_step(n, ALIGNER_KALMAN_STATE_N_NOISE, fr, gr, q_psd, dt_s[s], third && third[s], ph, qs);
}

static int keep_in_layout(long n, const long *keep)
{
    long i;
    for (i = 0; i < n; i++)
        if (keep[i] < 0 || keep[i] >= ALIGNER_KALMAN_STATE_N)
            return 0;
    return 1;
}

long aligner_filter_model(long n, const long *keep, long n_steps, const double *rpy_rad, const double *v_ned_mps,
                          const double *lat_rad, const double *h_m, const double *f_b_mps2,
                          const double *w_ib_b_radps, const double *flex_omega_radps, const double *flex_zeta,
                          const double *q_psd, const double *dt_s, const unsigned char *third, double *phi,
                          double *qd)
{
    long s;
    if (n < 1 || n > NMAX || n_steps < 0 || !keep_in_layout(n, keep))
        return -1;
    for (s = 0; s < n_steps; s++)
        model_step(n, keep, s, rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps, flex_omega_radps, flex_zeta,
                   q_psd, dt_s, third, phi + s * n * n, qd + s * n * n);
    return 0;
}

long aligner_filter_model_steps(long n, const long *keep, long n_steps, const double *rpy_rad,
                                const double *v_ned_mps, const double *lat_rad, const double *h_m,
                                const double *f_b_mps2, const double *w_ib_b_radps, const double *flex_omega_radps,
                                const double *flex_zeta, const double *q_psd, const double *dt_s,
                                const unsigned char *third, const double *d,
                                long m, const unsigned char *update, const double *h, const double *z,
                                const double *r_diag, double *x, double *p, double *x_rows, double *p_diag_rows,
                                double *nis_rows, double *white_rows)
{
    double ph[NMAX * NMAX], qs[NMAX * NMAX], inv_d[NMAX];
    long s, i, j, u = 0;
    if (n < 1 || n > NMAX || m < 1 || m > ZMAX || n_steps < 0 || !keep_in_layout(n, keep))
        return -1;
    for (i = 0; i < n; i++)
        inv_d[i] = 1.0 / d[i];
    for (s = 0; s < n_steps; s++) {
        model_step(n, keep, s, rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps, flex_omega_radps, flex_zeta,
                   q_psd, dt_s, third, ph, qs);
        for (i = 0; i < n; i++)                 /* D^-1 Phi D and D^-1 Qd D^-1, as the filter scales them */
            for (j = 0; j < n; j++) {
                ph[i * n + j] = ph[i * n + j] * inv_d[i] * d[j];
                qs[i * n + j] = qs[i * n + j] / (d[i] * d[j]);
            }
        if (step(n, m, ph, qs, update[s], h, z, r_diag, x, p, x_rows, p_diag_rows, nis_rows, white_rows, &u) != 0)
            return -2;
    }
    return u;
}
