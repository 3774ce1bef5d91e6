/*
 * aligner_batch_internal: the small algebra the batch strapdown's two files share
 * (aligner_batch_body.c, the body part; aligner_batch_ins.c, the navigation part): vector
 * and quaternion helpers, the Lagrange basis of a stencil's nodes and its cache, the
 * stencil sums. Internal to those two files (static inline, no symbols of its own).
 */
#ifndef ALIGNER_BATCH_INTERNAL_H
#define ALIGNER_BATCH_INTERNAL_H

#include <math.h>

#include "aligner_batch_ins.h"
#include "aligner_ins.h"

/* |x|^2 below which sin(x)/x and (1 - cos x)/x^2 are their series to x^6 (error < x^8/9! ~ 3e-22) */
#define SERIES_TH2 1e-4
/* the rotation-vector quaternion's series below this angle (scipy's rule; error ~ angle^6/5e4) */
#define QUAT_SERIES_RAD 1e-3

/* small helpers the hot loops call: inlined where the compiler allows it */
#if defined(__GNUC__)
#define HOT static inline __attribute__((always_inline))
#else
#define HOT static inline
#endif

#define MAX_NODES 4
#define N_OUT 5
#define N_IN 4
#define BLOCK ALIGNER_BATCH_BLOCK_EPOCHS
/* window epochs of a block: its intervals' epochs plus two before it (ins.py lo = a - 2) and epoch a */
#define WINDOW (BLOCK + 3)

/* ------------------------------------------------------------------ small algebra */

/* (the small helpers load their inputs into locals before they store: out may alias an
 * input as far as the compiler knows, which would reload after every store) */
HOT void cross3(const double a[3], const double b[3], double out[3])
{
    const double a0 = a[0], a1 = a[1], a2 = a[2], b0 = b[0], b1 = b[1], b2 = b[2];
    out[0] = a1 * b2 - a2 * b1;
    out[1] = a2 * b0 - a0 * b2;
    out[2] = a0 * b1 - a1 * b0;
}

/* exp([phi x]) x (ins.py _rot_apply) */
HOT void rot_apply(const double phi[3], const double x[3], double out[3])
{
    const double th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2];
    double a, b, c1[3], c2[3];
    int i;
    if (th2 < SERIES_TH2) {
        a = 1.0 - th2 * (1.0 / 6.0) * (1.0 - th2 * (1.0 / 20.0) * (1.0 - th2 * (1.0 / 42.0)));
        b = 0.5 - th2 * (1.0 / 24.0) * (1.0 - th2 * (1.0 / 30.0) * (1.0 - th2 * (1.0 / 56.0)));
    } else {
        const double th = sqrt(th2);
        const double s = sin(0.5 * th);
        a = sin(th) / th;
        b = 2.0 * s * s / th2;
    }
    cross3(phi, x, c1);
    cross3(phi, c1, c2);
    for (i = 0; i < 3; i++) {
        c1[i] = x[i] + a * c1[i] + b * c2[i];
    }
    for (i = 0; i < 3; i++) {
        out[i] = c1[i];
    }
}

/* scalar-last quaternion of a rotation vector (scipy's Rotation.from_rotvec) */
static inline void quat_from_rotvec(const double v[3], double q[4])
{
    const double a2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    const double angle = sqrt(a2);
    double scale, w;
    if (angle <= QUAT_SERIES_RAD) {
        scale = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0;
        w = 1.0 - a2 / 8.0 + a2 * a2 / 384.0;
    } else {
        scale = sin(0.5 * angle) / angle;
        w = cos(0.5 * angle);
    }
    q[0] = scale * v[0];
    q[1] = scale * v[1];
    q[2] = scale * v[2];
    q[3] = w;
}

/* Hamilton product p q, scalar-last (ins.py _qmul) */
HOT void qmul(const double p[4], const double q[4], double out[4])
{
    const double x1 = p[0], y1 = p[1], z1 = p[2], w1 = p[3];
    const double x2 = q[0], y2 = q[1], z2 = q[2], w2 = q[3];
    out[0] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2;
    out[1] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2;
    out[2] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2;
    out[3] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2;
}

static inline void qnormalize(const double q[4], double out[4])
{
    const double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    int i;
    for (i = 0; i < 4; i++) {
        out[i] = q[i] / n;
    }
}

/* row-major C_b^n of a scalar-last quaternion, normalised first (scipy's from_quat) */
static inline void dcm_from_quat(const double q_in[4], double c[9])
{
    double q[4];
    qnormalize(q_in, q);
    {
        const double wxyz[4] = {q[3], q[0], q[1], q[2]};
        aligner_dcm_of_quat(wxyz, c);
    }
}

/* The Lagrange basis of the nodes x[0..m-1] as polynomial coefficients:
 * L_j(s) = sum_p vinv[p * m + j] s^p (ins.py's inverse Vandermonde matrix). */
static inline void lagrange_basis(const double *x, int m, double *vinv)
{
    int i, j, p;
    for (j = 0; j < m; j++) {
        double poly[MAX_NODES] = {1.0, 0.0, 0.0, 0.0};
        double denom = 1.0;
        int deg = 0;
        for (i = 0; i < m; i++) {
            if (i == j) {
                continue;
            }
            /* poly *= (s - x_i) */
            poly[deg + 1] = poly[deg];
            for (p = deg; p > 0; p--) {
                poly[p] = poly[p - 1] - x[i] * poly[p];
            }
            poly[0] = -x[i] * poly[0];
            deg++;
            denom *= x[j] - x[i];
        }
        for (p = 0; p < m; p++) {
            vinv[p * m + j] = poly[p] / denom;
        }
    }
}

/* The last few stencils' node sets and what was derived from them: on a (nearly) uniform
 * record the scaled nodes take a handful of bitwise values (rounding of the time stamps), so
 * a lookup replaces recomputing the same Lagrange basis (the values stored are the ones
 * computed, so the results are the same bits). */
#define CACHE_SLOTS 4
#define CACHE_VALUES (6 * MAX_NODES)
typedef struct {
    int used, next;
    int m[CACHE_SLOTS];
    double x[CACHE_SLOTS][MAX_NODES];
    double val[CACHE_SLOTS][CACHE_VALUES];
} basis_cache_t;

/* the slot holding nodes x[0..m-1], or -1 */
static inline int cache_find(const basis_cache_t *c, const double *x, int m)
{
    int s, j;
    for (s = 0; s < c->used; s++) {
        if (c->m[s] != m) {
            continue;
        }
        for (j = 0; j < m && c->x[s][j] == x[j]; j++) {
        }
        if (j == m) {
            return s;
        }
    }
    return -1;
}

/* a slot for nodes x[0..m-1] (the oldest one once all are used); the caller fills its values */
static inline double *cache_put(basis_cache_t *c, const double *x, int m)
{
    const int s = c->next;
    int j;
    c->m[s] = m;
    for (j = 0; j < m; j++) {
        c->x[s][j] = x[j];
    }
    c->next = (s + 1) % CACHE_SLOTS;
    if (c->used < CACHE_SLOTS) {
        c->used++;
    }
    return c->val[s];
}

/* the first node of the m-node stencil around node interval i within [lo, hi] (ins.py
 * _stencil_start and _lagrange_integrals) */
static inline long stencil_start(long i, int m, long lo, long hi)
{
    long s = i - (m - 2) / 2;
    if (s > hi - m + 1) {
        s = hi - m + 1;
    }
    if (s < lo) {
        s = lo;
    }
    return s;
}

/* out = sum_j wts[j] rows[s0 + j] over m rows of 3: the stencil sums of both parts, written
 * out for the usual m = 4 (the compiler unrolls the constant loop) */
HOT void stencil_sum(const double *wts, const double *rows, long s0, int m, double out[3])
{
    const double *r = rows + 3 * s0;
    int j;
    if (m == MAX_NODES) {
        const double w0 = wts[0], w1 = wts[1], w2 = wts[2], w3 = wts[3];
        const double o0 = w0 * r[0] + w1 * r[3] + w2 * r[6] + w3 * r[9];
        const double o1 = w0 * r[1] + w1 * r[4] + w2 * r[7] + w3 * r[10];
        const double o2 = w0 * r[2] + w1 * r[5] + w2 * r[8] + w3 * r[11];
        out[0] = o0;
        out[1] = o1;
        out[2] = o2;
        return;
    }
    out[0] = out[1] = out[2] = 0.0;
    for (j = 0; j < m; j++) {
        out[0] += wts[j] * r[3 * j];
        out[1] += wts[j] * r[3 * j + 1];
        out[2] += wts[j] * r[3 * j + 2];
    }
}

/* out[q] = h * (sum_j wts[q][j] rows[s0 + j]) for q < n_q (wts rows of MAX_NODES): stencil_sum
 * then the scaling, the same operations, with the stencil's rows loaded once */
HOT void stencil_sums_scaled(const double *wts, int n_q, const double *rows, long s0, int m, double h,
                             double out[][3])
{
    const double *r = rows + 3 * s0;
    int q, j;
    if (m == MAX_NODES) {
        const double r00 = r[0], r01 = r[1], r02 = r[2], r10 = r[3], r11 = r[4], r12 = r[5];
        const double r20 = r[6], r21 = r[7], r22 = r[8], r30 = r[9], r31 = r[10], r32 = r[11];
        for (q = 0; q < n_q; q++) {
            const double *w = wts + q * MAX_NODES;
            out[q][0] = (w[0] * r00 + w[1] * r10 + w[2] * r20 + w[3] * r30) * h;
            out[q][1] = (w[0] * r01 + w[1] * r11 + w[2] * r21 + w[3] * r31) * h;
            out[q][2] = (w[0] * r02 + w[1] * r12 + w[2] * r22 + w[3] * r32) * h;
        }
        return;
    }
    for (q = 0; q < n_q; q++) {
        stencil_sum(wts + q * MAX_NODES, rows, s0, m, out[q]);
        for (j = 0; j < 3; j++) {
            out[q][j] *= h;
        }
    }
}

#endif
