/* The Python Kalman filter's per-step arithmetic (aligner/estimators/kalman/steps.py):
 * covariance propagation by given Phi, Qd and Joseph-form updates, the statements of
 * aligner.estimators.kalman.steps.numpy_steps and aligner.estimators.kalman.model.joseph_update
 * in the same order, on the stack (no allocation). */
#include <math.h>

#include "aligner_filter_steps.h"

#define NMAX ALIGNER_FILTER_STEPS_MAX_STATE
#define ZMAX ALIGNER_FILTER_STEPS_MAX_Z

/* x <- Phi x, P <- (Phi P) Phi^T + Qd */
static void propagate(long n, const double *phi, const double *qd, double *x, double *p)
{
    double xt[NMAX], t[NMAX * NMAX];
    long i, j, k;
    for (i = 0; i < n; i++) {
        double acc = 0.0;
        for (k = 0; k < n; k++)
            acc += phi[i * n + k] * x[k];
        xt[i] = acc;
    }
    for (i = 0; i < n; i++) {
        x[i] = xt[i];   /* inside the row loop: a copy loop of its own is compiled to libc's memcpy */
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            for (k = 0; k < n; k++)
                acc += phi[i * n + k] * p[k * n + j];
            t[i * n + j] = acc;
        }
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            for (k = 0; k < n; k++)
                acc += t[i * n + k] * phi[j * n + k];
            p[i * n + j] = acc + qd[i * n + j];
        }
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
