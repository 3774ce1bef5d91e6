/*
 * aligner_ins: the streaming (causal) strapdown shared by the C runtimes (the
 * differential method, aligner_runtime.c, and the Kalman filter, aligner_kf.c); the
 * algorithm is in c/README.md, its Python twin is aligner/streaming.py. C99, <math.h>
 * only, no allocation, no global state.
 */
#include "aligner_ins.h"

#include <math.h>

/* The library uses nothing from libc but <math.h>: GCC would turn the copy and zeroing
 * loops into calls of memcpy / memset (tests/test_c_runtime.py checks with nm). */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-tree-loop-distribute-patterns")
#endif

#include "aligner_earth.h"

/* a loop unrolled n times (GCC's pragma; other compilers decide for themselves) */
#if defined(__GNUC__) && !defined(__clang__)
#define ALIGNER_PRAGMA(x) _Pragma(#x)
#define ALIGNER_UNROLL(n) ALIGNER_PRAGMA(GCC unroll n)
#else
#define ALIGNER_UNROLL(n)
#endif

#define PI 3.14159265358979323846
/* history indices are never negative: they are taken unsigned in hist[...], where the modulo
 * by the power of two ALIGNER_INS_HISTORY is a mask */
/* |v|^2 below which the rotation-vector quaternion uses its series 1 - |v|^2 / 8 and
 * 1/2 - |v|^2 / 48 (error ~|v|^4/400 < 3e-19). The series' next terms, |v|^4 / 384 and
 * |v|^4 / 3840, are below 2.7e-19, under a quarter of the half ulp of the sums they would
 * join (near 1 and 1/2): added, they leave both unchanged to the bit, so they are not added. */
#define QUAT_SERIES_N2 1e-8
/* |v|^2 below which it uses the Taylor series of cos(|v|/2) and sin(|v|/2)/|v| through |v|^8
 * instead of libm's cos and sin (a manoeuvre's rotation per step, up to 0.1 rad): the first
 * omitted terms, |v|^10 / (4^5 10!) and |v|^10 / (2 4^5 11!), are below 3e-20 of the values */
#define QUAT_TAYLOR_N2 1e-2

/* ------------------------------------------------------------------ small algebra */

/* inlined into the strapdown (GCC and clang; elsewhere the compiler decides) */
#if defined(__GNUC__) || defined(__clang__)
#define ALIGNER_INLINE __attribute__((always_inline)) inline
#else
#define ALIGNER_INLINE inline
#endif

static void cross3(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* angle wrapped to [-pi, pi]; inside values untouched (aligner.misalignment.wrap_pi) */
double aligner_wrap_pi(double a)
{
    double m;
    if (fabs(a) <= PI) {
        return a;
    }
    m = fmod(a + PI, 2.0 * PI);
    if (m < 0.0) {
        m += 2.0 * PI;
    }
    return m - PI;
}

/* sin and cos together (aligner_ins.h: aligner_sincos_kernel has the method and its error) */
void aligner_sincos(double x, double *s, double *c)
{
    if (!(fabs(x) <= ALIGNER_SINCOS_LIMIT)) {
        *s = sin(x);
        *c = cos(x);
        return;
    }
    aligner_sincos_kernel(x, s, c);
}

/* quaternion (w, x, y, z) of the rotation vector v (rad) */
static ALIGNER_INLINE void quat_from_rotvec(const double v[3], double q[4])
{
    const double n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    double c, s;
    if (n2 < QUAT_SERIES_N2) {
        c = 1.0 - n2 / 8.0;
        s = 0.5 - n2 / 48.0;
    } else if (n2 < QUAT_TAYLOR_N2) {
        c = 1.0 - n2 * (0.125 - n2 * (1.0 / 384.0 - n2 * (1.0 / 46080.0 - n2 * (1.0 / 10321920.0))));
        s = 0.5 - n2 * (1.0 / 48.0 - n2 * (1.0 / 3840.0 - n2 * (1.0 / 645120.0 - n2 * (1.0 / 185794560.0))));
    } else {
        const double n = sqrt(n2);
        c = cos(0.5 * n);
        s = sin(0.5 * n) / n;
    }
    q[0] = c;
    q[1] = s * v[0];
    q[2] = s * v[1];
    q[3] = s * v[2];
}

/* out = a * b (Hamilton product) */
static ALIGNER_INLINE void quat_mul(const double a[4], const double b[4], double out[4])
{
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

/* q of C_b^n = Rz(yaw) Ry(pitch) Rx(roll) */
void aligner_quat_from_euler(const double rpy[3], double q[4])
{
    const double cr = cos(0.5 * rpy[0]), sr = sin(0.5 * rpy[0]);
    const double cp = cos(0.5 * rpy[1]), sp = sin(0.5 * rpy[1]);
    const double cy = cos(0.5 * rpy[2]), sy = sin(0.5 * rpy[2]);
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
}

/* C_b^n (row-major) of a unit quaternion */
void aligner_dcm_from_quat(const double q[4], double c[9])
{
    aligner_dcm_of_quat(q, c);
}

/* roll, pitch, yaw (ZYX) of a unit quaternion */
void aligner_euler_from_quat(const double q[4], double rpy[3])
{
    double c[9];
    aligner_dcm_from_quat(q, c);
    aligner_euler_from_dcm(c, rpy);
}

/* Gauss-Legendre nodes and weights on [0, 1], 2 points (exact to degree 3, the degree of
 * nu'(s): the velocity integral's leading term exactly; c/README.md has the order): one
 * SIMD pair (SSE2 holds 2 doubles), no idle lane as a third node would need */
#define GL_LANES 2
static const double GL_X[GL_LANES] = {0.21132486540518713, 0.7886751345948129};
static const double GL_W[GL_LANES] = {0.5, 0.5};
/* 1/6 and 1/24 of the rotation series */
#define INV6 (1.0 / 6.0)
#define INV24 (1.0 / 24.0)

/* L[j][d]: the coefficient of s^d of the Lagrange basis polynomial j through the
 * nodes s[0..m-1] (L_j(s_i) = delta_ij), d < m. */
static void lagrange_basis(int m, const double s[4], double L[4][4])
{
    int j, i, d, deg;
    for (j = 0; j < 4; j++) {
        for (d = 0; d < 4; d++) {
            L[j][d] = 0.0;
        }
    }
    for (j = 0; j < m; j++) {
        double b[4] = {1.0, 0.0, 0.0, 0.0}, den = 1.0;
        deg = 0;
        for (i = 0; i < m; i++) {
            if (i == j) {
                continue;
            }
            /* b(s) <- b(s) (s - s_i) */
            for (d = deg + 1; d >= 1; d--) {
                b[d] = b[d - 1] - s[i] * b[d];
            }
            b[0] = -s[i] * b[0];
            deg++;
            den = den * (s[j] - s[i]);
        }
        for (d = 0; d <= deg; d++) {
            L[j][d] = b[d] / den;
        }
    }
}

/* T[j][d] (d = 1..4): the weight of node j's value in the coefficient of s^d of the
 * increment polynomial, from the Lagrange basis L of the m nodes: instant samples (rate
 * values; the interpolant is integrated, so T[j][d] = L[j][d-1] / d and the result is
 * scaled by dt) or interval means (running-integral values: T[j][d] = L[j][d]). */
static void increment_table(int instant, int m, const double s[4], double T[4][5])
{
    double L[4][4];
    int j, d;
    lagrange_basis(m, s, L);
    for (j = 0; j < 4; j++) {
        T[j][0] = 0.0;
        for (d = 1; d <= 4; d++) {
            T[j][d] = instant ? L[j][d - 1] / (double)d : (d < 4 ? L[j][d] : 0.0);
        }
    }
}

/* V[j][g]: the weight of node j's value in nu'(s) at the Gauss-Legendre node s = GL_X[g]
 * (before the scale of increment_polys), from the increment table T: nu'(s) = sum_d d n[d]
 * s^(d-1) and n[d] = sum_j T[j][d] y_j, so V[j][g] = sum_d d T[j][d] GL_X[g]^(d-1), by Horner.
 * The velocity integrand then needs no coefficients of nu(s) at all: two weighted sums of
 * the four nodes' values per axis instead of four, and no polynomial to evaluate. (The
 * Gauss-Legendre nodes contiguous: increment_polys runs them as one SIMD pair.) */
static void node_weights(const double T[4][5], double V[4][GL_LANES])
{
    int g, j;
    for (g = 0; g < GL_LANES; g++) {
        const double sq = GL_X[g];
        for (j = 0; j < 4; j++) {
            V[j][g] = T[j][1] + sq * (2.0 * T[j][2] + sq * (3.0 * T[j][3] + sq * (4.0 * T[j][4])));
        }
    }
}

/* The body increments since t_{k-1} as polynomials in s = (tau - t_{k-1}) / dt in
 * [0, 1]: alpha(s) = sum_d a[d] s^d (angle, rad), d = 1..4, and of nu(s) = sum_d n[d] s^d
 * (velocity, m/s) only its derivative at the two Gauss-Legendre nodes, fv[g] = nu'(GL_X[g])
 * (node_weights), from the samples up to k (c/README.md): instant -- the rates'
 * interpolant through the last m <= 4 samples, integrated; mean-prev / mean-next --
 * the interpolant of the running integral through the last m <= 4 interval ends. For
 * m = 4 and steps equal to 1e-9 the nodes are taken as -2, -1, 0, 1 exactly and the
 * basis from the table computed at init. */
static void increment_polys(const aligner_ins_t *rt, long k, const aligner_imu_t *cur, double a[restrict 3][5],
                            double fv[restrict 3][GL_LANES])
{
    double sn[4] = {0.0, 0.0, 0.0, 0.0}, t_end[4] = {0.0, 0.0, 0.0, 0.0};
    static const double zero3[3] = {0.0, 0.0, 0.0};
    /* the nodes' values: pointers to the samples (instant) or to the running integrals
     * (means) in yw, yf; nodes j >= m are zeros */
    const double *pw[4] = {zero3, zero3, zero3, zero3}, *pf[4] = {zero3, zero3, zero3, zero3};
    double yw[4][3], yf[4][3], Tr[4][5], Vr[4][GL_LANES];
    const double (*T)[5] = (const double (*)[5])rt->tab4;
    const double (*V)[GL_LANES] = (const double (*)[GL_LANES])rt->fnode4;
    const double t_prev = rt->hist[(unsigned long)(k - 1) % ALIGNER_INS_HISTORY].t_s;
    const double dt = cur->t_s - t_prev;
    const int instant = rt->imu_samples == ALIGNER_SAMPLES_INSTANT;
    const int mean_prev = rt->imu_samples == ALIGNER_SAMPLES_MEAN_PREV;
    const long avail = instant ? k + 1 : (mean_prev ? k + 2 : k + 1); /* nodes known */
    const int m = avail < 4 ? (int)avail : 4;
    int j, q, d, g, uniform = m == 4;
    long e;

    /* nodes: epochs k-m+1 .. k (samples for instant data, interval ends for means); for
     * mean-prev, the virtual t_{-1} = t_0 - (t_1 - t_0) */
    if (m == 4 && k >= 3) {
        /* the usual case, the four nodes in the history and cur: nodes 2 and 3 are t_{k-1}
         * and t_k, whose s are 0 / dt = 0 and dt / dt = 1 exactly, so only nodes 0 and 1 can
         * make the steps non-uniform (the same values and decision as the loop below) */
        t_end[0] = rt->hist[(unsigned long)(k - 3) % ALIGNER_INS_HISTORY].t_s;
        t_end[1] = rt->hist[(unsigned long)(k - 2) % ALIGNER_INS_HISTORY].t_s;
        t_end[2] = t_prev;
        t_end[3] = cur->t_s;
        sn[0] = (t_end[0] - t_prev) / dt;
        sn[1] = (t_end[1] - t_prev) / dt;
        sn[2] = 0.0;
        sn[3] = 1.0;
        uniform = !(fabs(sn[0] - (-2.0)) > 1e-9) && !(fabs(sn[1] - (-1.0)) > 1e-9);
    }
    for (j = m == 4 && k >= 3 ? m : 0; j < m; j++) {
        e = k - m + 1 + j;
        if (e == k) {
            t_end[j] = cur->t_s;
        } else if (e >= 0) {
            t_end[j] = rt->hist[(unsigned long)e % ALIGNER_INS_HISTORY].t_s;
        } else {
            const double t1 = k >= 2 ? rt->hist[1].t_s : cur->t_s;
            t_end[j] = rt->hist[0].t_s - (t1 - rt->hist[0].t_s);
        }
        sn[j] = (t_end[j] - t_prev) / dt;
        if (fabs(sn[j] - (double)(j - 2)) > 1e-9) {
            uniform = 0;
        }
    }
    if (!uniform) {
        increment_table(instant, m, sn, Tr);
        node_weights((const double (*)[5])Tr, Vr);
        T = (const double (*)[5])Tr;
        V = (const double (*)[GL_LANES])Vr;
    }

    if (instant && m == 4) {
        /* the usual case: samples k-3 .. k-1 from the history, k is cur (the loop below's
         * pointers, without its tests) */
        const aligner_ins_node_t *h3 = &rt->hist[(unsigned long)(k - 3) % ALIGNER_INS_HISTORY];
        const aligner_ins_node_t *h2 = &rt->hist[(unsigned long)(k - 2) % ALIGNER_INS_HISTORY];
        const aligner_ins_node_t *h1 = &rt->hist[(unsigned long)(k - 1) % ALIGNER_INS_HISTORY];
        pw[0] = h3->w;
        pw[1] = h2->w;
        pw[2] = h1->w;
        pw[3] = cur->w_ib_b_radps;
        pf[0] = h3->f;
        pf[1] = h2->f;
        pf[2] = h1->f;
        pf[3] = cur->f_b_mps2;
    } else if (instant) {
        for (j = 0; j < m; j++) {
            e = k - m + 1 + j;
            if (e == k) {
                pw[j] = cur->w_ib_b_radps;
                pf[j] = cur->f_b_mps2;
            } else {
                pw[j] = rt->hist[(unsigned long)e % ALIGNER_INS_HISTORY].w;
                pf[j] = rt->hist[(unsigned long)e % ALIGNER_INS_HISTORY].f;
            }
        }
    } else {
        /* running integral, 0 at t_{k-1} (node m-2): forwards over [t_{k-1}, t_k], then
         * backwards interval by interval; for mean-prev sample e covers [t_{e-1}, t_e],
         * for mean-next [t_e, t_{e+1}] */
        const double *w_s = mean_prev ? cur->w_ib_b_radps : rt->hist[(unsigned long)(k - 1) % ALIGNER_INS_HISTORY].w;
        const double *f_s = mean_prev ? cur->f_b_mps2 : rt->hist[(unsigned long)(k - 1) % ALIGNER_INS_HISTORY].f;
        for (j = 0; j < m; j++) {
            pw[j] = yw[j];
            pf[j] = yf[j];
            for (q = 0; q < 3; q++) {
                yw[j][q] = 0.0;
                yf[j][q] = 0.0;
            }
        }
        for (q = 0; q < 3; q++) {
            yw[m - 1][q] = w_s[q] * dt;
            yf[m - 1][q] = f_s[q] * dt;
        }
        for (j = m - 3; j >= 0; j--) {
            const long cover = mean_prev ? k - m + 2 + j : k - m + 1 + j;
            const aligner_ins_node_t *h = &rt->hist[(unsigned long)cover % ALIGNER_INS_HISTORY];
            const double di = t_end[j + 1] - t_end[j];
            for (q = 0; q < 3; q++) {
                yw[j][q] = yw[j + 1][q] - h->w[q] * di;
                yf[j][q] = yf[j + 1][q] - h->f[q] * di;
            }
        }
    }

    /* nodes j >= m hold zeros (and T has zero rows there) */
    {
        const double scale = instant ? dt : 1.0;
        /* a[q][d]: component q of the coefficient of s^d (d = 1..4; a[q][0], the zero
         * constant term, is never read); the loop over d (rows of T are contiguous in d)
         * runs two coefficients at a time in SIMD registers; fv[q][g]: component q of
         * nu' at node g, the two nodes likewise */
        ALIGNER_UNROLL(3)
        for (q = 0; q < 3; q++) {
            const double w0 = pw[0][q], w1 = pw[1][q], w2 = pw[2][q], w3 = pw[3][q];
            const double f0 = pf[0][q], f1 = pf[1][q], f2 = pf[2][q], f3 = pf[3][q];
            for (d = 1; d <= 4; d++) {
                a[q][d] = scale * (T[0][d] * w0 + T[1][d] * w1 + T[2][d] * w2 + T[3][d] * w3);
            }
            for (g = 0; g < GL_LANES; g++) {
                fv[q][g] = scale * (V[0][g] * f0 + V[1][g] * f1 + V[2][g] * f2 + V[3][g] * f3);
            }
        }
    }
}

/* a_i x a_j of the coefficients i, j of increment_polys' layout (a[q][d], component q of s^d);
 * a not const: C99 does not convert double (*)[5] to const double (*)[5] */
static void cross_coef(double a[3][5], int i, int j, double out[3])
{
    out[0] = a[1][i] * a[2][j] - a[2][i] * a[1][j];
    out[1] = a[2][i] * a[0][j] - a[0][i] * a[2][j];
    out[2] = a[0][i] * a[1][j] - a[1][i] * a[0][j];
}

/* The strapdown step from epoch k-1 (rt's INS state, hist[k-1]) to epoch k (sample
 * cur). Writes the new state to q, v, pos = (lat, lon, h). c_prev: C_b^n of rt->q
 * (aligner_dcm_from_quat), when the caller has it; NULL: computed here. */
static void strapdown(const aligner_ins_t *rt, long k, const aligner_imu_t *cur, const double *c_prev,
                      double q_out[4], double v_out[3], double pos_out[3])
{
    const aligner_ins_node_t *prev = &rt->hist[(unsigned long)(k - 1) % ALIGNER_INS_HISTORY];
    const aligner_ins_node_t *pp = k >= 2 ? &rt->hist[(unsigned long)(k - 2) % ALIGNER_INS_HISTORY] : 0;
    const double dt = cur->t_s - prev->t_s;
    double a[3][5], fvn[3][GL_LANES], ph5[3], c12[3], c13[3], c14[3], c23[3];
    double phi[3], dvb[3], vm[3], latm, hm, radii[2], g, sin_latm, cos_latm, wie[3], wen[3], zeta[3], c[9];
    double u[3], zu[3], w2[3], cor[3], nz[3], qn[4], qb[4], tmp[4], qn_new[4], nrm;
    double gx[GL_LANES], gy[GL_LANES], gz[GL_LANES]; /* the nodes' weighted terms of dv_b */
    int i, gq;

    /* 1. body part. Rotation vector phi(s) = alpha + 1/2 int_0^s alpha x alpha' (Bortz
     * to the coning term) for the polynomial alpha:
     * sum_{i<j} (j - i) / (2 (i + j)) (a_i x a_j) s^(i+j), through s^5. The pairs (2,4) and
     * (3,4), of s^6 and s^7, are left out: for a smooth rate a_d is O(dt^d), so they are
     * O(dt^6) and O(dt^7) per step, below the third Bortz term, O(dt^5), which the rotation
     * vector leaves out already (measured at 100 Hz: at most 4e-15 rad per step in S3's wing
     * rock, 1e-12 of phi, and 1e-16 rad summed over 10 s). */
    increment_polys(rt, k, cur, a, fvn);
    /* phi(s)'s coefficients of s^d (d = 1..5): alpha's a[d] plus the coning terms (pairs
     * i < j of 1..4: s^3 from (1,2), s^4 (1,3), s^5 (1,4) and (2,3)), in a itself once the
     * cross products have read it (a[q][3] and a[q][4] then hold phi's, ph5 its s^5);
     * fvn[q][g]: component q of nu' at the Gauss-Legendre node g (increment_polys) */
    cross_coef(a, 1, 2, c12);
    cross_coef(a, 1, 3, c13);
    cross_coef(a, 1, 4, c14);
    cross_coef(a, 2, 3, c23);
    for (i = 0; i < 3; i++) {
        a[i][3] = a[i][3] + (1.0 / 6.0) * c12[i];
        a[i][4] = a[i][4] + 0.25 * c13[i];
        ph5[i] = 0.3 * c14[i] + 0.1 * c23[i];
    }
    /* velocity: int_0^1 exp([phi(s) x]) nu'(s) ds by 2-point Gauss-Legendre (exact for
     * the leading term nu'(s), a cubic; the first-order term's parts of degree >= 4 in s are
     * O(dt^5) per step, the body part's order); exp by its series to |phi|^3 (the next term
     * is |phi|^4 / 120 of f); phi's polynomial by Horner */
    for (gq = 0; gq < GL_LANES; gq++) {
        /* one node per iteration, each value a scalar of that node: a loop the compiler
         * runs two nodes at a time in SIMD registers (SSE2 at -O2) */
        const double sq = GL_X[gq];
        const double p0 = sq * (a[0][1] + sq * (a[0][2] + sq * (a[0][3] + sq * (a[0][4] + sq * ph5[0]))));
        const double p1 = sq * (a[1][1] + sq * (a[1][2] + sq * (a[1][3] + sq * (a[1][4] + sq * ph5[1]))));
        const double p2 = sq * (a[2][1] + sq * (a[2][2] + sq * (a[2][3] + sq * (a[2][4] + sq * ph5[2]))));
        const double f0 = fvn[0][gq], f1 = fvn[1][gq], f2 = fvn[2][gq];
        const double n2 = p0 * p0 + p1 * p1 + p2 * p2;
        const double s1 = 1.0 - n2 * INV6, s2 = 0.5 - n2 * INV24;
        /* pf = pv x fv, ppf = pv x pf */
        const double pf0 = p1 * f2 - p2 * f1, pf1 = p2 * f0 - p0 * f2, pf2 = p0 * f1 - p1 * f0;
        const double ppf0 = p1 * pf2 - p2 * pf1, ppf1 = p2 * pf0 - p0 * pf2, ppf2 = p0 * pf1 - p1 * pf0;
        gx[gq] = GL_W[gq] * (f0 + s1 * pf0 + s2 * ppf0);
        gy[gq] = GL_W[gq] * (f1 + s1 * pf1 + s2 * ppf1);
        gz[gq] = GL_W[gq] * (f2 + s1 * pf2 + s2 * ppf2);
    }
    /* the sum over the nodes in their order (0.0 first, as a running sum from zero) */
    dvb[0] = (0.0 + gx[0]) + gx[1];
    dvb[1] = (0.0 + gy[0]) + gy[1];
    dvb[2] = (0.0 + gz[0]) + gz[1];
    /* then phi(1) */
    for (i = 0; i < 3; i++) {
        phi[i] = a[i][1] + a[i][2] + a[i][3] + a[i][4] + ph5[i];
    }

    /* 2. Earth terms at the interval's midpoint, linearly extrapolated from k-2, k-1 */
    if (pp) {
        const double r = dt / (2.0 * (prev->t_s - pp->t_s));
        for (i = 0; i < 3; i++) {
            vm[i] = rt->v[i] + r * (rt->v[i] - pp->v[i]);
        }
        latm = rt->lat + r * (rt->lat - pp->lat);
        hm = rt->h + r * (rt->h - pp->h);
    } else {
        aligner_copy3(rt->v, vm);
        latm = rt->lat;
        hm = rt->h;
    }
    /* one sine and cosine of the latitude for all of them */
    aligner_sincos_fast(latm, &sin_latm, &cos_latm);
    aligner_strapdown_earth_trig(sin_latm, cos_latm, hm, vm, radii, &g, wie, wen);
    for (i = 0; i < 3; i++) {
        zeta[i] = (wie[i] + wen[i]) * dt;
        w2[i] = 2.0 * wie[i] + wen[i];
    }

    /* 3. velocity: specific force rotated by C_{k-1} and half the n-frame turn, then
     * gravity and Coriolis at the midpoint */
    if (!c_prev) {
        aligner_dcm_from_quat(rt->q, c);
        c_prev = c;
    }
    for (i = 0; i < 3; i++) {
        u[i] = c_prev[3 * i] * dvb[0] + c_prev[3 * i + 1] * dvb[1] + c_prev[3 * i + 2] * dvb[2];
    }
    cross3(zeta, u, zu);
    cross3(w2, vm, cor);
    for (i = 0; i < 3; i++) {
        v_out[i] = rt->v[i] + (u[i] - 0.5 * zu[i]) + (-cor[i]) * dt;
    }
    v_out[2] = v_out[2] + g * dt;

    /* 4. position: trapezoid of the velocity, radii at the midpoint */
    pos_out[2] = rt->h - dt * 0.5 * (rt->v[2] + v_out[2]);
    pos_out[0] = rt->lat + dt * 0.5 * (rt->v[0] + v_out[0]) / (radii[0] + hm);
    pos_out[1] = rt->lon + dt * 0.5 * (rt->v[1] + v_out[1]) / ((radii[1] + hm) * cos_latm);

    /* 5. attitude: q_k = q(-zeta) q_{k-1} q(phi), normalised */
    for (i = 0; i < 3; i++) {
        nz[i] = -zeta[i];
    }
    quat_from_rotvec(nz, qn);
    quat_from_rotvec(phi, qb);
    quat_mul(rt->q, qb, tmp);
    quat_mul(qn, tmp, qn_new);
    nrm = sqrt(qn_new[0] * qn_new[0] + qn_new[1] * qn_new[1] + qn_new[2] * qn_new[2]
               + qn_new[3] * qn_new[3]);
    for (i = 0; i < 4; i++) {
        q_out[i] = qn_new[i] / nrm;
    }
}


/* ------------------------------------------------------------------ API */

void aligner_euler_from_dcm(const double c[9], double rpy[3])
{
    rpy[0] = atan2(c[7], c[8]);
    rpy[1] = atan2(-c[6], sqrt(c[7] * c[7] + c[8] * c[8]));
    rpy[2] = atan2(c[3], c[0]);
}

void aligner_rotvec_quat(const double v[3], double q[4])
{
    quat_from_rotvec(v, q);
}

void aligner_quat_mul(const double a[4], const double b[4], double out[4])
{
    quat_mul(a, b, out);
}

void aligner_rotvec_between(const double q_master[4], const double q_slave[4], double eps[3])
{
    const double m[4] = {q_master[0], -q_master[1], -q_master[2], -q_master[3]};
    double r[4], n, k;
    int i;
    quat_mul(q_slave, m, r);
    if (r[0] < 0.0) {
        for (i = 0; i < 4; i++) {
            r[i] = -r[i];
        }
    }
    n = sqrt(r[1] * r[1] + r[2] * r[2] + r[3] * r[3]);
    k = n > 0.0 ? 2.0 * atan2(n, r[0]) / n : 2.0 / r[0];
    eps[0] = k * r[1];
    eps[1] = k * r[2];
    eps[2] = k * r[3];
}

void aligner_ins_set_attitude(aligner_ins_t *ins, const double q[4])
{
    int i;
    for (i = 0; i < 4; i++) {
        ins->q[i] = q[i];
    }
}

void aligner_ins_start(aligner_ins_t *ins, int imu_samples, const aligner_nav_t *start, const aligner_imu_t *imu0)
{
    const double s4[4] = {-2.0, -1.0, 0.0, 1.0};
    aligner_ins_node_t *n0 = &ins->hist[0];
    int i;
    /* the increment table of the uniform nodes -2, -1, 0, 1 (increment_polys) */
    increment_table(imu_samples == ALIGNER_SAMPLES_INSTANT, 4, s4, ins->tab4);
    node_weights((const double (*)[5])ins->tab4, ins->fnode4);
    ins->imu_samples = imu_samples;
    /* the whole history is defined (only hist[0] is read before it is written): the
     * state is then a deterministic function of its inputs, byte for byte */
    for (i = 1; i < ALIGNER_INS_HISTORY; i++) {
        aligner_ins_node_t *e = &ins->hist[i];
        e->t_s = e->lat = e->h = 0.0;
        e->f[0] = e->f[1] = e->f[2] = e->w[0] = e->w[1] = e->w[2] = e->v[0] = e->v[1] = e->v[2] = 0.0;
    }
    aligner_quat_from_euler(start->rpy_rad, ins->q);
    aligner_copy3(start->v_ned_mps, ins->v);
    ins->lat = start->lat_rad;
    ins->lon = start->lon_rad;
    ins->h = start->h_m;
    n0->t_s = imu0->t_s;
    aligner_copy3(imu0->f_b_mps2, n0->f);
    aligner_copy3(imu0->w_ib_b_radps, n0->w);
    aligner_copy3(ins->v, n0->v);
    n0->lat = ins->lat;
    n0->h = ins->h;
    ins->n = 1;
}

void aligner_ins_propose(const aligner_ins_t *ins, const aligner_imu_t *cur, double q[4], double v[3],
                         double pos[3])
{
    strapdown(ins, ins->n, cur, 0, q, v, pos);
}

void aligner_ins_propose_dcm(const aligner_ins_t *ins, const aligner_imu_t *cur, const double c_prev[9], double q[4],
                             double v[3], double pos[3])
{
    strapdown(ins, ins->n, cur, c_prev, q, v, pos);
}

void aligner_ins_commit(aligner_ins_t *ins, const aligner_imu_t *cur, const double q[4], const double v[3],
                        const double pos[3])
{
    aligner_ins_node_t *e = &ins->hist[(unsigned long)(ins->n) % ALIGNER_INS_HISTORY];
    int i;
    for (i = 0; i < 4; i++) {
        ins->q[i] = q[i];
    }
    aligner_copy3(v, ins->v);
    ins->lat = pos[0];
    ins->lon = pos[1];
    ins->h = pos[2];
    e->t_s = cur->t_s;
    aligner_copy3(cur->f_b_mps2, e->f);
    aligner_copy3(cur->w_ib_b_radps, e->w);
    aligner_copy3(v, e->v);
    e->lat = pos[0];
    e->h = pos[2];
    ins->n++;
}

double aligner_ins_last_time(const aligner_ins_t *ins)
{
    return ins->hist[(unsigned long)(ins->n - 1) % ALIGNER_INS_HISTORY].t_s;
}

/* ------------------------------------------------------------------ input checks */

int aligner_check_nav(const aligner_nav_t *m)
{
    int i;
    /* the usual case in one pass (aligner_nav_good); otherwise the checks below find which code */
    if (aligner_nav_good(m)) {
        return ALIGNER_OK;
    }
    if (!(isfinite(m->t_s) && aligner_finite3(m->rpy_rad) && aligner_finite3(m->v_ned_mps) && isfinite(m->lat_rad)
          && isfinite(m->lon_rad) && isfinite(m->h_m))) {
        return ALIGNER_ERR_NONFINITE;
    }
    if (fabs(m->lat_rad) >= PI / 2.0 - ALIGNER_POLE_MARGIN_RAD) {
        return ALIGNER_ERR_LATITUDE;
    }
    for (i = 0; i < 3; i++) {
        if (fabs(m->v_ned_mps[i]) > ALIGNER_MAX_SPEED_MPS) {
            return ALIGNER_ERR_RANGE;
        }
    }
    if (fabs(m->rpy_rad[0]) > ALIGNER_MAX_ROLL_RAD + ALIGNER_ANGLE_SLACK_RAD
        || fabs(m->rpy_rad[1]) > ALIGNER_MAX_PITCH_RAD + ALIGNER_ANGLE_SLACK_RAD
        || fabs(m->rpy_rad[2]) > ALIGNER_MAX_YAW_RAD + ALIGNER_ANGLE_SLACK_RAD
        || fabs(m->lon_rad) > ALIGNER_MAX_YAW_RAD + ALIGNER_ANGLE_SLACK_RAD || m->h_m < ALIGNER_MIN_HEIGHT_M
        || m->h_m > ALIGNER_MAX_HEIGHT_M) {
        return ALIGNER_ERR_RANGE;
    }
    return ALIGNER_OK;
}

int aligner_check_imu(const aligner_imu_t *s)
{
    int i;
    /* the usual case in one pass (aligner_imu_good) */
    if (aligner_imu_good(s)) {
        return ALIGNER_OK;
    }
    if (!(isfinite(s->t_s) && aligner_finite3(s->f_b_mps2) && aligner_finite3(s->w_ib_b_radps))) {
        return ALIGNER_ERR_NONFINITE;
    }
    for (i = 0; i < 3; i++) {
        if (fabs(s->f_b_mps2[i]) > ALIGNER_MAX_SPECIFIC_FORCE_MPS2 || fabs(s->w_ib_b_radps[i]) > ALIGNER_MAX_RATE_RADPS) {
            return ALIGNER_ERR_RANGE;
        }
    }
    return ALIGNER_OK;
}

int aligner_check_step(double t_prev_s, double t_s)
{
    const double dt = t_s - t_prev_s;
    if (!(dt > 0.0)) {
        return ALIGNER_ERR_TIME;
    }
    if (!(dt >= ALIGNER_MIN_DT_S && dt <= ALIGNER_MAX_DT_S)) {
        return ALIGNER_ERR_DT;
    }
    return ALIGNER_OK;
}

int aligner_check_ins(const double q[4], const double v[3], const double pos[3])
{
    return aligner_ins_good(q, v, pos) ? ALIGNER_OK : ALIGNER_ERR_DIVERGED;
}

int aligner_check_pair(const aligner_imu_t *imu, const aligner_nav_t *master)
{
    int rc = aligner_check_imu(imu);
    if (rc == ALIGNER_OK) {
        rc = aligner_check_nav(master);
    }
    if (rc == ALIGNER_OK && master->t_s != imu->t_s) {
        rc = ALIGNER_ERR_TIME;
    }
    return rc;
}
