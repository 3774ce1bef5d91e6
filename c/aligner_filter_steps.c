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

/* x <- Phi x, P <- (Phi P) Phi^T + Qd, the sums over the nonzero entries of Phi only
 * (about half of them at 15 states: the bias rows are the identity's), in the same
 * ascending order: a product 0 x v adds a zero, which changes no sum of finite terms,
 * so the result is the dense loop's to the bit while P and x are finite. */
static void propagate(long n, const double *phi, const double *qd, double *x, double *p)
{
    double xt[NMAX], t[NMAX * NMAX], tt[NMAX * NMAX], u[NMAX * NMAX];
    long nz[NMAX * NMAX], cnt[NMAX];
    long i, j, k, c;
    for (i = 0; i < n; i++) {
        long m = 0;     /* counted here, stored after: a zeroing loop is compiled to libc's memset */
        for (k = 0; k < n; k++)
            if (phi[i * n + k] != 0.0)
                nz[i * n + m++] = k;
        cnt[i] = m;
    }
    for (i = 0; i < n; i++) {
        const long *ki = nz + i * n;
        double acc = 0.0;
        for (c = 0; c < cnt[i]; c++)
            acc += phi[i * n + ki[c]] * x[ki[c]];
        xt[i] = acc;
    }
    for (i = 0; i < n; i++) {                   /* t = Phi P, row i */
        const long *ki = nz + i * n;
        double *ti = t + i * n;
        /* the first term (k = 0 when the row is all zeros: its product is a zero too) added
         * to 0.0 as a dot product adds it: a loop storing 0.0 is compiled to libc's memset */
        long k0 = cnt[i] ? ki[0] : 0;
        double a0 = phi[i * n + k0];
        x[i] = xt[i];   /* inside the row loop: a copy loop of its own is compiled to libc's memcpy */
        for (j = 0; j < n; j++)
            ti[j] = 0.0 + a0 * p[k0 * n + j];
        for (c = 1; c < cnt[i]; c++) {
            double a = phi[i * n + ki[c]];
            const double *pk = p + ki[c] * n;
            for (j = 0; j < n; j++)
                ti[j] += a * pk[j];
        }
    }
    for (i = 0; i < n; i++)                     /* t^T, so that t Phi^T is made by rows too */
        for (j = 0; j < n; j++)
            tt[j * n + i] = t[i * n + j];
    for (j = 0; j < n; j++) {                   /* u = (t Phi^T)^T, row j: sum over k of phi[j][k] t^T[k][.] */
        const long *kj = nz + j * n;
        double *uj = u + j * n;
        long k0 = cnt[j] ? kj[0] : 0;           /* the first term, as for t */
        double b0 = phi[j * n + k0];
        for (i = 0; i < n; i++)
            uj[i] = 0.0 + tt[k0 * n + i] * b0;
        for (c = 1; c < cnt[j]; c++) {
            double b = phi[j * n + kj[c]];
            const double *tk = tt + kj[c] * n;
            for (i = 0; i < n; i++)
                uj[i] += tk[i] * b;
        }
    }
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

long aligner_filter_steps(long ns, long m, long n_steps, const double *phi, const double *qd,
                          const unsigned char *update, const double *h, const double *z, const double *r_diag,
                          double *x, double *p, double *x_rows, double *p_diag_rows, double *nis_rows,
                          double *white_rows)
{
    long j, i, u = 0;
    if (ns < 1 || ns > NMAX || m < 1 || m > ZMAX || n_steps < 0)
        return -1;
    for (j = 0; j < n_steps; j++) {
        propagate(ns, phi + j * ns * ns, qd + j * ns * ns, x, p);
        if (!update[j])
            continue;
        if (joseph(ns, m, h + u * m * ns, z + u * m, r_diag, x, p, white_rows + u * m, nis_rows + u) != 0)
            return -2;
        for (i = 0; i < ns; i++) {
            x_rows[u * ns + i] = x[i];
            p_diag_rows[u * ns + i] = p[i * ns + i];
        }
        u++;
    }
    return u;
}

/* c = a b (a: rows x inner, b: inner x cols, row-major) by rows over a's nonzero entries,
 * each sum from 0.0 in ascending order (the first term, k = 0 for a row of zeros, added to
 * 0.0) */
static void product(long rows, long inner, long cols, const double *a, const double *b, double *c)
{
    long i, j, k, c0;
    for (i = 0; i < rows; i++) {
        const double *ai = a + i * inner;
        double *ci = c + i * cols;
        for (c0 = 0; c0 < inner - 1 && ai[c0] == 0.0; c0++)
            ;
        for (j = 0; j < cols; j++)
            ci[j] = 0.0 + ai[c0] * b[c0 * cols + j];
        for (k = c0 + 1; k < inner; k++) {
            double v = ai[k];
            const double *bk = b + k * cols;
            if (v == 0.0)
                continue;
            for (j = 0; j < cols; j++)
                ci[j] += v * bk[j];
        }
    }
}

static void series_step(long n, long w, const double *fs, const double *gs, const double *q_psd, double dt,
                        double *ph, double *qs)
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
}

long aligner_filter_series(long n, long w, long n_steps, const double *f, const double *g, const double *q_psd,
                           const double *dt_s, double *phi, double *qd)
{
    long s;
    if (n < 1 || n > NMAX || w < 1 || w > NMAX || n_steps < 0)
        return -1;
    for (s = 0; s < n_steps; s++)
        series_step(n, w, f + s * n * n, g + s * n * w, q_psd, dt_s[s], phi + s * n * n, qd + s * n * n);
    return 0;
}

/* Phi, Qd (n x n) of step s of the generated model over the kept states (aligner_filter_model's step) */
static void model_step(long n, const long *keep, long s, const double *rpy_rad, const double *v_ned_mps,
                       const double *lat_rad, const double *h_m, const double *f_b_mps2, const double *w_ib_b_radps,
                       const double *flex_omega_radps, const double *flex_zeta, const double *q_psd, const double *dt_s,
                       double *ph, double *qs)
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
    series_step(n, ALIGNER_KALMAN_STATE_N_NOISE, fr, gr, q_psd, dt_s[s], ph, qs);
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
                          const double *q_psd, const double *dt_s, double *phi, double *qd)
{
    long s;
    if (n < 1 || n > NMAX || n_steps < 0 || !keep_in_layout(n, keep))
        return -1;
    for (s = 0; s < n_steps; s++)
        model_step(n, keep, s, rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps, flex_omega_radps, flex_zeta,
                   q_psd, dt_s, phi + s * n * n, qd + s * n * n);
    return 0;
}

long aligner_filter_model_steps(long n, const long *keep, long n_steps, const double *rpy_rad,
                                const double *v_ned_mps, const double *lat_rad, const double *h_m,
                                const double *f_b_mps2, const double *w_ib_b_radps, const double *flex_omega_radps,
                                const double *flex_zeta, const double *q_psd, const double *dt_s, const double *d,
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
                   q_psd, dt_s, ph, qs);
        for (i = 0; i < n; i++)                 /* D^-1 Phi D and D^-1 Qd D^-1, as the filter scales them */
            for (j = 0; j < n; j++) {
                ph[i * n + j] = ph[i * n + j] * inv_d[i] * d[j];
                qs[i * n + j] = qs[i * n + j] / (d[i] * d[j]);
            }
        propagate(n, ph, qs, x, p);
        if (!update[s])
            continue;
        if (joseph(n, m, h + u * m * n, z + u * m, r_diag, x, p, white_rows + u * m, nis_rows + u) != 0)
            return -2;
        for (i = 0; i < n; i++) {
            x_rows[u * n + i] = x[i];
            p_diag_rows[u * n + i] = p[i * n + i];
        }
        u++;
    }
    return u;
}
