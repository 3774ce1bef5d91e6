/*
 * aligner_batch_body: the batch (4th-order) strapdown's body part, the loops of
 * aligner/core/ins.py's body_increments written out per interval (instant samples and
 * interval means): the rotation vector with its coning correction and the body-frame
 * velocity increments at the outer Gauss nodes. C99, <math.h> only, no allocation, no
 * global state; the navigation part is aligner_batch_ins.c, the shared algebra
 * aligner_batch_internal.h.
 */
#include "aligner_batch_ins.h"

#include <math.h>

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-tree-loop-distribute-patterns")
#endif

#include "aligner_batch_internal.h"

/* ---------------------------------------------------------------------- body part */

/* sum_p c[p][ch] s^p for channels ch0..ch0+2 of an (n_coef, 6) coefficient array (Horner) */
static void poly_eval3(const double c[][6], int n_coef, int ch0, double s, double out[3])
{
    /* the sums in locals: out may alias nothing the compiler can see, so no reload per step */
    double o0 = c[n_coef - 1][ch0], o1 = c[n_coef - 1][ch0 + 1], o2 = c[n_coef - 1][ch0 + 2];
    int p;
    for (p = n_coef - 2; p >= 0; p--) {
        o0 = o0 * s + c[p][ch0];
        o1 = o1 * s + c[p][ch0 + 1];
        o2 = o2 * s + c[p][ch0 + 2];
    }
    out[0] = o0;
    out[1] = o1;
    out[2] = o2;
}

/* The coning integral K(s) = int_0^s alpha x alpha' du as a polynomial in s (ins.py's
 * coning evaluates it by the inner Gauss rule, exact for its degree <= 7): with
 * alpha = sum_{p=1..4} a_p s^p, alpha' = sum_p p a_p s^(p-1),
 *     K(s) = sum_{p<r} (r - p) / (p + r) (a_p x a_r) s^(p+r),
 * coefficients kc[d][k] of s^d, d = 0..7. */
static void coning_poly(const double alpha[][6], double kc[8][3])
{
    int p, r, k, d;
    for (d = 0; d < 8; d++) {
        for (k = 0; k < 3; k++) {
            kc[d][k] = 0.0;
        }
    }
    for (p = 1; p <= MAX_NODES; p++) {
        for (r = p + 1; r <= MAX_NODES; r++) {
            double c[3];
            const double scale = (double)(r - p) / (double)(p + r);
            cross3(alpha[p], alpha[r], c);
            for (k = 0; k < 3; k++) {
                kc[p + r][k] += scale * c[k];
            }
        }
    }
}

static void coning_eval(const double kc[8][3], double s, double out[3])
{
    double o0 = kc[7][0], o1 = kc[7][1], o2 = kc[7][2];
    int d;
    for (d = 6; d >= 0; d--) {
        o0 = o0 * s + kc[d][0];
        o1 = o1 * s + kc[d][1];
        o2 = o2 * s + kc[d][2];
    }
    out[0] = o0;
    out[1] = o1;
    out[2] = o2;
}

/* One interval's body increments from its alpha polynomial (n_alpha coefficients, alpha(0)
 * = 0, rows beyond n_alpha zero) and its rotation increment theta (ins.py after the
 * polynomial: phi = theta + K(1) / 2, u_b at the outer nodes). */
static void body_interval(const double alpha[][6], int n_alpha, const double theta[3], const double *gauss,
                          double phi_rad[3], double *u_b_mps)
{
    const double *s_out = gauss, *w_out = gauss + 5;
    double dalpha[MAX_NODES][6], kc[8][3], k_end[3];
    int p, ch, q, k;
    for (p = 0; p + 1 < n_alpha; p++) {
        for (ch = 0; ch < 6; ch++) {
            dalpha[p][ch] = alpha[p + 1][ch] * (double)(p + 1);
        }
    }
    coning_poly(alpha, kc);
    coning_eval((const double (*)[3])kc, 1.0, k_end);
    for (k = 0; k < 3; k++) {
        phi_rad[k] = theta[k] + 0.5 * k_end[k];
    }
    for (q = 0; q < N_OUT; q++) {
        double a[3], kq[3], phi_q[3], dnu[3], u[3];
        poly_eval3(alpha, n_alpha, 0, s_out[q], a);
        coning_eval((const double (*)[3])kc, s_out[q], kq);
        for (k = 0; k < 3; k++) {
            phi_q[k] = a[k] + 0.5 * kq[k];
        }
        poly_eval3((const double (*)[6])dalpha, n_alpha - 1, 3, s_out[q], dnu);
        rot_apply(phi_q, dnu, u);
        for (k = 0; k < 3; k++) {
            u_b_mps[q * 3 + k] = u[k] * w_out[q];
        }
    }
}

int aligner_batch_body_instant(long n, const double *t_s, const double *f_b_mps2, const double *w_ib_b_radps,
                               const double gauss[ALIGNER_BATCH_GAUSS], double *phi_rad, double *u_b_mps)
{
    const int m = n < MAX_NODES ? (int)n : MAX_NODES;
    basis_cache_t cache;
    long i;
    cache.used = cache.next = 0;
    if (n < 2 || !t_s || !f_b_mps2 || !w_ib_b_radps || !gauss || !phi_rad || !u_b_mps) {
        return ALIGNER_BATCH_ERR_ARG;
    }
    for (i = 0; i < n - 1; i++) {
        const long start = stencil_start(i, m, 0, n - 1);
        const double h = t_s[i + 1] - t_s[i];
        double x[MAX_NODES], alpha[MAX_NODES + 1][6], theta[3];
        const double *vinv;
        int j, p, ch, k, slot;
        for (j = 0; j < m; j++) {
            x[j] = (t_s[start + j] - t_s[i]) / h;
        }
        slot = cache_find(&cache, x, m);
        if (slot >= 0) {
            vinv = cache.val[slot];
        } else {
            double *fresh = cache_put(&cache, x, m);
            lagrange_basis(x, m, fresh);
            vinv = fresh;
        }
        /* alpha(s) = h int_0^s rate: the rate polynomial's coefficients shifted up and scaled */
        for (p = 0; p <= MAX_NODES; p++) {
            for (ch = 0; ch < 6; ch++) {
                alpha[p][ch] = 0.0;
            }
        }
        for (p = 0; p < m; p++) {
            const double scale = h / (double)(p + 1);
            double cw[3], cf[3];
            stencil_sum(vinv + p * m, w_ib_b_radps, start, m, cw);
            stencil_sum(vinv + p * m, f_b_mps2, start, m, cf);
            for (k = 0; k < 3; k++) {
                alpha[p + 1][k] = cw[k] * scale;
                alpha[p + 1][3 + k] = cf[k] * scale;
            }
        }
        poly_eval3((const double (*)[6])alpha, m + 1, 0, 1.0, theta);
        body_interval((const double (*)[6])alpha, m + 1, theta, gauss, phi_rad + 3 * i, u_b_mps + 15 * i);
    }
    return ALIGNER_BATCH_OK;
}

int aligner_batch_body_means(long n, const double *nodes_s, const double *f_b_mps2, const double *w_ib_b_radps,
                             int first_interval, const double gauss[ALIGNER_BATCH_GAUSS], double *phi_rad,
                             double *u_b_mps)
{
    const long n_nodes = n + 1;
    const int m = n_nodes < MAX_NODES ? (int)n_nodes : MAX_NODES;
    long r;
    if (n < 2 || !nodes_s || !f_b_mps2 || !w_ib_b_radps || !gauss || !phi_rad || !u_b_mps
        || (first_interval != 0 && first_interval != 1)) {
        return ALIGNER_BATCH_ERR_ARG;
    }
    for (r = 0; r < n - 1; r++) {
        const long i = r + first_interval;
        const long start = stencil_start(i, m, 0, n_nodes - 1);
        const double h = nodes_s[i + 1] - nodes_s[i];
        double x[MAX_NODES], vinv[MAX_NODES * MAX_NODES], alpha[MAX_NODES + 1][6], local[MAX_NODES][6];
        double inc[MAX_NODES - 1][6], theta[3];
        int j, p, ch, k;
        for (j = 0; j < m; j++) {
            x[j] = (nodes_s[start + j] - nodes_s[i]) / h;
        }
        for (j = 0; j + 1 < m; j++) {   /* the exact increments of the stencil's node intervals */
            const double width = nodes_s[start + j + 1] - nodes_s[start + j];
            for (k = 0; k < 3; k++) {
                inc[j][k] = w_ib_b_radps[3 * (start + j) + k] * width;
                inc[j][3 + k] = f_b_mps2[3 * (start + j) + k] * width;
            }
        }
        lagrange_basis(x, m, vinv);
        /* the running integral at the stencil's nodes relative to node i, from <= 3 increments */
        for (ch = 0; ch < 6; ch++) {
            local[0][ch] = 0.0;
            for (j = 1; j < m; j++) {
                local[j][ch] = local[j - 1][ch] + inc[j - 1][ch];
            }
        }
        for (ch = 0; ch < 6; ch++) {
            const double origin = local[i - start][ch];
            for (j = 0; j < m; j++) {
                local[j][ch] -= origin;
            }
        }
        for (p = 0; p <= MAX_NODES; p++) {
            for (ch = 0; ch < 6; ch++) {
                alpha[p][ch] = 0.0;
            }
        }
        /* alpha(s): the running integral's interpolating polynomial, alpha(0) = 0 */
        for (p = 1; p < m; p++) {
            for (ch = 0; ch < 6; ch++) {
                double c = 0.0;
                for (j = 0; j < m; j++) {
                    c += vinv[p * m + j] * local[j][ch];
                }
                alpha[p][ch] = c;
            }
        }
        for (k = 0; k < 3; k++) {
            theta[k] = inc[i - start][k];
        }
        body_interval((const double (*)[6])alpha, m, theta, gauss, phi_rad + 3 * r, u_b_mps + 15 * r);
    }
    return ALIGNER_BATCH_OK;
}
