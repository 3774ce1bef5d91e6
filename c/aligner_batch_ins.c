/*
 * aligner_batch_ins: the batch (4th-order) strapdown's compiled kernels, the loops of
 * aligner/core/ins.py's numpy path written out per epoch (the algorithm is in that
 * module's docstring; the names below follow its functions). C99, <math.h> only, no
 * allocation, no global state. Same arithmetic up to the order of rounding: the 4x4
 * Vandermonde solves are Lagrange bases here, the quaternion prefix products are
 * sequential, the small-angle rotations use their series (exact to double precision).
 */
#include "aligner_batch_ins.h"

#include <math.h>

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-tree-loop-distribute-patterns")
#endif

#include "aligner_earth.h"

/* WGS-84 and gravity constants of aligner/core/earth.py */
#define A_M 6378137.0
#define E2 0.0066943799901413165
#define OMEGA_IE_RADPS 7.2921151467e-5
#define GM_M3PS2 3.986004418e14
#define GAMMA_EQUATOR_MPS2 9.7803253359
#define K_SOMIGLIANA 0.00193185265241
#define J2 1.082626683e-3
#define FREE_AIR_GRADIENT_PS2 3.086e-6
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
static void quat_from_rotvec(const double v[3], double q[4])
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

static void qnormalize(const double q[4], double out[4])
{
    const double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    int i;
    for (i = 0; i < 4; i++) {
        out[i] = q[i] / n;
    }
}

/* row-major C_b^n of a scalar-last quaternion, normalised first (scipy's from_quat) */
static void dcm_from_quat(const double q_in[4], double c[9])
{
    double q[4];
    double x, y, z, w;
    qnormalize(q_in, q);
    x = q[0];
    y = q[1];
    z = q[2];
    w = q[3];
    c[0] = 1.0 - 2.0 * (y * y + z * z);
    c[1] = 2.0 * (x * y - z * w);
    c[2] = 2.0 * (x * z + y * w);
    c[3] = 2.0 * (x * y + z * w);
    c[4] = 1.0 - 2.0 * (x * x + z * z);
    c[5] = 2.0 * (y * z - x * w);
    c[6] = 2.0 * (x * z - y * w);
    c[7] = 2.0 * (y * z + x * w);
    c[8] = 1.0 - 2.0 * (x * x + y * y);
}

/* The Lagrange basis of the nodes x[0..m-1] as polynomial coefficients:
 * L_j(s) = sum_p vinv[p * m + j] s^p (ins.py's inverse Vandermonde matrix). */
static void lagrange_basis(const double *x, int m, double *vinv)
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
static int cache_find(const basis_cache_t *c, const double *x, int m)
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
static double *cache_put(basis_cache_t *c, const double *x, int m)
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
static long stencil_start(long i, int m, long lo, long hi)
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

/* -------------------------------------------------------------------- navigation part */

/* normal gravity vector in NED of the model (aligner.core.earth.gravity_ned_mps2); g_wgs84
 * is the generated WGS-84 value at this latitude and height */
static void gravity_ned(int model, double sl, double cl, double h, double g_wgs84, double g[3])
{
    if (model == ALIGNER_GRAVITY_WGS84) {
        g[0] = 0.0;
        g[1] = 0.0;
        g[2] = g_wgs84;
    } else if (model == ALIGNER_GRAVITY_SOMIGLIANA_LINEAR) {
        const double s2 = sl * sl;
        g[0] = 0.0;
        g[1] = 0.0;
        g[2] = GAMMA_EQUATOR_MPS2 * (1.0 + K_SOMIGLIANA * s2) / sqrt(1.0 - E2 * s2) - FREE_AIR_GRADIENT_PS2 * h;
    } else {
        const double r_e = A_M / sqrt(1.0 - E2 * sl * sl);
        const double x = (r_e + h) * cl;
        const double z = (r_e * (1.0 - E2) + h) * sl;
        const double r2 = x * x + z * z;
        const double r = sqrt(r2);
        const double k = 1.5 * J2 * A_M * A_M / r2;
        const double u = 5.0 * z * z / r2;
        const double gx = -GM_M3PS2 / (r2 * r) * x * (1.0 + k * (1.0 - u)) + OMEGA_IE_RADPS * OMEGA_IE_RADPS * x;
        const double gz = -GM_M3PS2 / (r2 * r) * z * (1.0 + k * (3.0 - u));
        g[0] = -sl * gx + cl * gz;
        g[1] = 0.0;
        g[2] = -cl * gx - sl * gz;
    }
}

/* The work buffer's parts for blocks of at most cap intervals (a window of cap + 3 epochs):
 * quadrature weights (cap, 6, 4); the body attitude change since epoch a (cap, 4); the
 * window's velocity, position offsets, w_in, gravity less Coriolis (cap + 3, 3) each, and
 * (R_N + h, (R_E + h) cos lat, R_N, R_E) (cap + 3, 4); the block's attitudes (cap, 4). */
typedef struct {
    double *jw, *r_blk, *v_w, *p_w, *w_in, *acc, *earth, *q_new;
} work_t;

static long block_capacity(long n)
{
    return n - 1 < BLOCK ? (n - 1 > 1 ? n - 1 : 1) : BLOCK;
}

static long work_size(long cap)
{
    return cap * 6 * MAX_NODES + cap * 4 + 4 * (cap + 3) * 3 + (cap + 3) * 4 + cap * 4;
}

static work_t work_parts(double *work, long cap)
{
    work_t w;
    w.jw = work;
    w.r_blk = w.jw + cap * 6 * MAX_NODES;
    w.v_w = w.r_blk + cap * 4;
    w.p_w = w.v_w + (cap + 3) * 3;
    w.w_in = w.p_w + (cap + 3) * 3;
    w.acc = w.w_in + (cap + 3) * 3;
    w.earth = w.acc + (cap + 3) * 3;
    w.q_new = w.earth + (cap + 3) * 4;
    return w;
}

long aligner_batch_work_doubles(long n)
{
    return n < 1 ? 0 : work_size(block_capacity(n));
}

/* The sweeps' first guess of velocity and position offset at the block's epochs a+1..b
 * (ins.py _guess_block): the Earth terms (w_in, gravity less Coriolis, position rates)
 * held at epoch a's, the nav frame turned at the constant w_in and the body increments
 * to first order. About 1e-2 m/s from the fixed point over a 5-s block where holding
 * epoch a's state is metres per second off, so one sweep fewer reaches the tolerance;
 * the sweeps converge to the same fixed point (to their tolerance) from either guess. */
static void guess_block(const double *t, long a, long b, const double *u_b, const double p0[3], int model,
                        const double q_a[4], const double *r_blk, const double v_a[3], const double p_a[3],
                        double *v_g, double *p_g)
{
    const double lat = p0[0] + p_a[0], hgt = p0[2] + p_a[2];
    const double sl = sin(lat), cl = cos(lat);
    double radii[2], g0, w_ie[3], w_en[3], g[3], w_in[3], w2[3], cor[3], acc[3], rn_h, re_h;
    double v_prev[3], p_prev[3];
    long r;
    int k, q;
    aligner_strapdown_earth_trig(sl, cl, hgt, v_a, radii, &g0, w_ie, w_en);
    gravity_ned(model, sl, cl, hgt, g0, g);
    for (k = 0; k < 3; k++) {
        w_in[k] = w_ie[k] + w_en[k];
        w2[k] = 2.0 * w_ie[k] + w_en[k];
    }
    cross3(w2, v_a, cor);
    for (k = 0; k < 3; k++) {
        acc[k] = g[k] - cor[k];
        v_prev[k] = v_a[k];
        p_prev[k] = p_a[k];
    }
    rn_h = radii[0] + hgt;
    re_h = (radii[1] + hgt) * cl;
    for (r = 0; r < b - a; r++) {
        const long kk = a + 1 + r;
        const double h = t[kk] - t[kk - 1], tau = t[kk - 1] + 0.5 * h - t[a];
        double qc[4], c[9], du[3] = {0.0, 0.0, 0.0}, dv[3], th[3], turn[3], vm[3];
        if (r == 0) {
            for (k = 0; k < 4; k++) {
                qc[k] = q_a[k];
            }
        } else {
            qmul(q_a, r_blk + 4 * (r - 1), qc);
        }
        dcm_from_quat(qc, c);
        for (q = 0; q < N_OUT; q++) {
            const double *u = u_b + ((kk - 1) * N_OUT + q) * 3;
            for (k = 0; k < 3; k++) {
                du[k] += u[k];
            }
        }
        for (k = 0; k < 3; k++) {
            dv[k] = c[3 * k] * du[0] + c[3 * k + 1] * du[1] + c[3 * k + 2] * du[2];
            th[k] = w_in[k] * tau;
        }
        cross3(th, dv, turn);
        for (k = 0; k < 3; k++) {
            v_g[3 * r + k] = v_prev[k] + dv[k] - turn[k] + acc[k] * h;
            vm[k] = 0.5 * (v_prev[k] + v_g[3 * r + k]);
            v_prev[k] = v_g[3 * r + k];
        }
        p_g[3 * r] = p_prev[0] + h * vm[0] / rn_h;
        p_g[3 * r + 1] = p_prev[1] + h * vm[1] / re_h;
        p_g[3 * r + 2] = p_prev[2] - h * vm[2];
        for (k = 0; k < 3; k++) {
            p_prev[k] = p_g[3 * r + k];
        }
    }
}

/* the block's epochs a+1..b by fixed-point sweeps (ins.py _solve_block); returns the
 * sweeps taken, or -1 with the last changes in change[2] */
static int solve_block(const double *t, long a, long b, const double *phi, const double *u_b, const double p0[3],
                       int model, const double *gauss, double tol_v, double tol_pos, int max_sweeps,
                       double *q_att, double *v, double *dpos, const work_t *wk, double change[2])
{
    const double *s_out = gauss;
    const long nb = b - a;
    const long lo = a >= 2 ? a - 2 : 0;
    const long nw = b - lo + 1;
    const int m = (b - lo + 1) < MAX_NODES ? (int)(b - lo + 1) : MAX_NODES;
    double *jw = wk->jw, *r_blk = wk->r_blk, *v_w = wk->v_w, *p_w = wk->p_w;
    double *w_inw = wk->w_in, *acc = wk->acc, *earth = wk->earth, *q_new = wk->q_new;
    int start_rel[BLOCK];
    basis_cache_t cache;
    const double *q_a = q_att + 4 * a;
    double dv_change = 0.0, dp_change = 0.0;
    long r, e;
    int sweep, k, q, j, p;
    double spow[N_OUT + 1][MAX_NODES];   /* int_0^s u^p du = s^(p+1) / (p+1) at s = (outer nodes, 1) */

    for (q = 0; q < N_OUT + 1; q++) {
        const double s = q < N_OUT ? s_out[q] : 1.0;
        double sp = 1.0;
        for (p = 0; p < MAX_NODES; p++) {
            sp *= s;
            spow[q][p] = sp / (double)(p + 1);
        }
    }
    /* quadrature weights: int_{t_{k-1}}^{t_{k-1} + s dt} F ~ dt sum_j jw[q][j] F[idx_j] at s = (outer nodes, 1) */
    cache.used = cache.next = 0;
    for (r = 0; r < nb; r++) {
        const long i = a + r;
        const long start = stencil_start(i, m, lo, b);
        const double h = t[i + 1] - t[i];
        double x[MAX_NODES], vinv[MAX_NODES * MAX_NODES], *w_r = jw + r * 6 * MAX_NODES;
        const double *known;
        int slot;
        start_rel[r] = (int)(start - lo);
        for (j = 0; j < m; j++) {
            x[j] = (t[start + j] - t[i]) / h;
        }
        slot = cache_find(&cache, x, m);
        if (slot >= 0) {
            known = cache.val[slot];
            for (j = 0; j < 6 * MAX_NODES; j++) {
                w_r[j] = known[j];
            }
            continue;
        }
        lagrange_basis(x, m, vinv);
        for (q = 0; q < N_OUT + 1; q++) {
            for (j = 0; j < MAX_NODES; j++) {
                double acc_j = 0.0;
                for (p = 0; j < m && p < m; p++) {
                    acc_j += spow[q][p] * vinv[p * m + j];
                }
                w_r[q * MAX_NODES + j] = acc_j;
            }
        }
        {
            double *fresh = cache_put(&cache, x, m);
            for (j = 0; j < 6 * MAX_NODES; j++) {
                fresh[j] = w_r[j];
            }
        }
    }
    /* body attitude change since epoch a: R_r = q_body_{a} ... q_body_{a+r}, normalised */
    {
        double prod[4] = {0.0, 0.0, 0.0, 1.0};
        for (r = 0; r < nb; r++) {
            double qb[4], tmp[4];
            quat_from_rotvec(phi + 3 * (a + r), qb);
            qmul(prod, qb, tmp);
            for (k = 0; k < 4; k++) {
                prod[k] = tmp[k];
            }
            qnormalize(prod, r_blk + 4 * r);
        }
    }
    /* the window's epochs up to a are final; the block's first guess by guess_block */
    for (e = 0; e + lo <= a; e++) {
        for (k = 0; k < 3; k++) {
            v_w[3 * e + k] = v[3 * (lo + e) + k];
            p_w[3 * e + k] = dpos[3 * (lo + e) + k];
        }
    }
    guess_block(t, a, b, u_b, p0, model, q_a, r_blk, v + 3 * a, dpos + 3 * a, v_w + 3 * (a + 1 - lo),
                p_w + 3 * (a + 1 - lo));
    for (sweep = 0; sweep < max_sweeps; sweep++) {
        double vmax = 0.0, sum_v[3] = {0.0, 0.0, 0.0}, sum_p[3] = {0.0, 0.0, 0.0}, nav[4] = {0.0, 0.0, 0.0, 1.0};
        dv_change = 0.0;
        dp_change = 0.0;
        for (e = 0; e < nw; e++) {
            const double lat = p0[0] + p_w[3 * e], hgt = p0[2] + p_w[3 * e + 2];
            const double sl = sin(lat), cl = cos(lat);
            double radii[2], g0, w_ie[3], w_en[3], g[3], w2[3], cor[3];
            aligner_strapdown_earth_trig(sl, cl, hgt, v_w + 3 * e, radii, &g0, w_ie, w_en);
            gravity_ned(model, sl, cl, hgt, g0, g);
            for (k = 0; k < 3; k++) {
                w_inw[3 * e + k] = w_ie[k] + w_en[k];
                w2[k] = 2.0 * w_ie[k] + w_en[k];
            }
            cross3(w2, v_w + 3 * e, cor);
            for (k = 0; k < 3; k++) {
                acc[3 * e + k] = g[k] - cor[k];
            }
            earth[4 * e] = radii[0] + hgt;
            earth[4 * e + 1] = (radii[1] + hgt) * cl;
            earth[4 * e + 2] = radii[0];
            earth[4 * e + 3] = radii[1];
        }
        for (r = 0; r < nb; r++) {
            const long kk = a + 1 + r;
            const double h = t[kk] - t[kk - 1];
            const double *wq = jw + r * 6 * MAX_NODES;
            const int s0 = start_rel[r];
            double zeta[N_OUT + 1][3], g_int[3], qz[4], tmp[4], q_prev[4], c[9], dv[3], mz[3];
            stencil_sums_scaled(wq, N_OUT + 1, w_inw, s0, m, h, zeta);
            stencil_sum(wq + N_OUT * MAX_NODES, acc, s0, m, g_int);
            for (k = 0; k < 3; k++) {
                g_int[k] *= h;
                mz[k] = -zeta[N_OUT][k];
            }
            /* L_k = exp(-[zeta_k x]) ... exp(-[zeta_{a+1} x]), then C_k = L_k C_a R_k */
            quat_from_rotvec(mz, qz);
            qmul(qz, nav, tmp);
            for (k = 0; k < 4; k++) {
                nav[k] = tmp[k];
            }
            qnormalize(nav, tmp);
            {
                double t2[4];
                qmul(tmp, q_a, t2);
                qmul(t2, r_blk + 4 * r, q_new + 4 * r);
            }
            for (k = 0; k < 4; k++) {
                q_prev[k] = r == 0 ? q_a[k] : q_new[4 * (r - 1) + k];
            }
            dcm_from_quat(q_prev, c);
            /* velocity increment: int exp(-[zeta(tau) x]) C_{k-1} (body integrand) dtau */
            dv[0] = dv[1] = dv[2] = 0.0;
            for (q = 0; q < N_OUT; q++) {
                const double *u = u_b + ((kk - 1) * N_OUT + q) * 3;
                const double u0 = u[0], u1 = u[1], u2 = u[2];
                double xn[3], nz[3], out[3];
                xn[0] = c[0] * u0 + c[1] * u1 + c[2] * u2;
                xn[1] = c[3] * u0 + c[4] * u1 + c[5] * u2;
                xn[2] = c[6] * u0 + c[7] * u1 + c[8] * u2;
                nz[0] = -zeta[q][0];
                nz[1] = -zeta[q][1];
                nz[2] = -zeta[q][2];
                rot_apply(nz, xn, out);
                for (k = 0; k < 3; k++) {
                    dv[k] += out[k];
                }
            }
            for (k = 0; k < 3; k++) {
                const long w_idx = kk - lo;
                double vn;
                sum_v[k] += dv[k] + g_int[k];
                vn = v[3 * a + k] + sum_v[k];
                if (fabs(vn - v_w[3 * w_idx + k]) > dv_change) {
                    dv_change = fabs(vn - v_w[3 * w_idx + k]);
                }
                if (fabs(vn) > vmax) {
                    vmax = fabs(vn);
                }
                v_w[3 * w_idx + k] = vn;
            }
        }
        /* the position rates from this sweep's velocities (Gauss-Seidel), the latitude and
         * height of the sweep's start; reuse acc as their buffer. The stopping rule's change
         * in metres takes the radii at the sweep's start too (ins.py: a relative difference
         * ~1e-7 from the new latitude's, for the rule's sake nothing) */
        for (e = 0; e < nw; e++) {
            acc[3 * e] = v_w[3 * e] / earth[4 * e];
            acc[3 * e + 1] = v_w[3 * e + 1] / earth[4 * e + 1];
            acc[3 * e + 2] = -v_w[3 * e + 2];
        }
        for (r = 0; r < nb; r++) {
            const long kk = a + 1 + r, w_idx = kk - lo;
            const double h = t[kk] - t[kk - 1];
            const double *wq = jw + (r * 6 + N_OUT) * MAX_NODES;
            const int s0 = start_rel[r];
            const double *radii = earth + 4 * w_idx + 2;
            double pn[3], dp;
            stencil_sum(wq, acc, s0, m, pn);
            for (k = 0; k < 3; k++) {
                sum_p[k] += h * pn[k];
                pn[k] = dpos[3 * a + k] + sum_p[k];
            }
            dp = fabs((pn[0] - p_w[3 * w_idx]) * radii[0]);
            if (dp > dp_change) {
                dp_change = dp;
            }
            dp = fabs((pn[1] - p_w[3 * w_idx + 1]) * radii[1]);
            if (dp > dp_change) {
                dp_change = dp;
            }
            dp = fabs(pn[2] - p_w[3 * w_idx + 2]);
            if (dp > dp_change) {
                dp_change = dp;
            }
            for (k = 0; k < 3; k++) {
                p_w[3 * w_idx + k] = pn[k];
            }
        }
        if (sweep > 0 && dv_change < tol_v + 1e-13 * vmax && dp_change < tol_pos) {
            break;
        }
    }
    change[0] = dv_change;
    change[1] = dp_change;
    if (sweep == max_sweeps) {
        return -1;
    }
    for (r = 0; r < nb; r++) {
        const long kk = a + 1 + r, w_idx = kk - lo;
        for (k = 0; k < 4; k++) {
            q_att[4 * kk + k] = q_new[4 * r + k];
        }
        for (k = 0; k < 3; k++) {
            v[3 * kk + k] = v_w[3 * w_idx + k];
            dpos[3 * kk + k] = p_w[3 * w_idx + k];
        }
    }
    return sweep + 1;
}

int aligner_batch_navigate(long n, const double *t_s, const double *phi_rad, const double *u_b_mps,
                           const double p0[3], int gravity_model, const double gauss[ALIGNER_BATCH_GAUSS],
                           double block_seconds, double tol_v_mps, double tol_pos_m, int max_sweeps,
                           double *q_att, double *v_ned_mps, double *dpos, double *work, double diag[4])
{
    long a = 0;
    int most = 0;
    work_t wk;
    if (n < 1 || !t_s || !phi_rad || !u_b_mps || !p0 || !gauss || !q_att || !v_ned_mps || !dpos || !work || !diag
        || gravity_model < ALIGNER_GRAVITY_WGS84 || gravity_model > ALIGNER_GRAVITY_J2 || max_sweeps < 1) {
        return ALIGNER_BATCH_ERR_ARG;
    }
    diag[0] = diag[1] = diag[2] = diag[3] = 0.0;
    wk = work_parts(work, block_capacity(n));
    while (a < n - 1) {
        /* at most BLOCK epochs and block_seconds, at least one interval (ins.py _navigate):
         * b = the last epoch with t <= t_a + block_seconds */
        const double t_end = t_s[a] + block_seconds;
        long b = a, sweeps;
        double change[2];
        while (b + 1 < n && t_s[b + 1] <= t_end && b + 1 <= a + BLOCK) {
            b++;
        }
        if (b < a + 1) {
            b = a + 1;
        }
        sweeps = solve_block(t_s, a, b, phi_rad, u_b_mps, p0, gravity_model, gauss, tol_v_mps, tol_pos_m,
                             max_sweeps, q_att, v_ned_mps, dpos, &wk, change);
        if (sweeps < 0) {
            diag[0] = (double)a;
            diag[1] = (double)b;
            diag[2] = change[0];
            diag[3] = change[1];
            return ALIGNER_BATCH_ERR_DIVERGED;
        }
        if (sweeps > most) {
            most = (int)sweeps;
        }
        a = b;
    }
    diag[0] = (double)most;
    return ALIGNER_BATCH_OK;
}

long aligner_batch_integrate_work_doubles(long n)
{
    return n < 2 ? 0 : (n - 1) * 18 + aligner_batch_work_doubles(n);
}

int aligner_batch_integrate_instant(long n, const double *t_s, const double *f_b_mps2, const double *w_ib_b_radps,
                                    const double p0[3], int gravity_model, const double gauss[ALIGNER_BATCH_GAUSS],
                                    double block_seconds, double tol_v_mps, double tol_pos_m, int max_sweeps,
                                    double *q_att, double *v_ned_mps, double *dpos, double *work, double diag[4])
{
    /* the body part's phi (n-1, 3) and u_b (n-1, 5, 3) at the work buffer's start, the
     * navigation part's work after them */
    double *phi, *u_b;
    int rc;
    if (n < 2 || !work) {
        return ALIGNER_BATCH_ERR_ARG;
    }
    phi = work;
    u_b = work + (n - 1) * 3;
    rc = aligner_batch_body_instant(n, t_s, f_b_mps2, w_ib_b_radps, gauss, phi, u_b);
    if (rc != ALIGNER_BATCH_OK) {
        return rc;
    }
    return aligner_batch_navigate(n, t_s, phi, u_b, p0, gravity_model, gauss, block_seconds, tol_v_mps, tol_pos_m,
                                  max_sweeps, q_att, v_ned_mps, dpos, work + (n - 1) * 18, diag);
}
