/*
 * aligner_runtime: streaming differential transfer alignment (see aligner_runtime.h and
 * c/README.md for the algorithm). C99, <math.h> only, no allocation, no global state.
 *
 * aligner/streaming.py is the same algorithm in Python, statement for statement; keep
 * the two in step (tests/test_c_runtime.py compares them to 1e-9).
 */
#include "aligner_runtime.h"

#include <math.h>

#include "aligner_bias_solve.h"
#include "aligner_earth.h"
#include "aligner_misalignment.h"

#define PI 3.14159265358979323846
/* |eps| beyond which the misalignment is refused (aligner.misalignment.EXACT_LIMIT_RAD) */
#define EXACT_LIMIT_RAD 3.0
/* |pitch| beyond which the Euler-difference forms are refused (PITCH_LIMIT_RAD, 89 deg) */
#define PITCH_LIMIT_RAD (89.0 * PI / 180.0)
/* latitude limit of the NED mechanization (aligner.ins), rad */
#define POLE_MARGIN_RAD 1e-6
/* |v|^2 below which the rotation-vector quaternion uses its series (error ~|v|^6/1e5) */
#define QUAT_SERIES_N2 1e-8

/* ------------------------------------------------------------------ small algebra */

static void cross3(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void copy3(const double a[3], double out[3])
{
    out[0] = a[0];
    out[1] = a[1];
    out[2] = a[2];
}

static int finite3(const double a[3])
{
    return isfinite(a[0]) && isfinite(a[1]) && isfinite(a[2]);
}

/* angle wrapped to [-pi, pi]; inside values untouched (aligner.misalignment.wrap_pi) */
static double wrap_pi(double a)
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

/* quaternion (w, x, y, z) of the rotation vector v (rad) */
static void quat_from_rotvec(const double v[3], double q[4])
{
    const double n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    double c, s;
    if (n2 < QUAT_SERIES_N2) {
        c = 1.0 - n2 / 8.0 + n2 * n2 / 384.0;
        s = 0.5 - n2 / 48.0 + n2 * n2 / 3840.0;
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
static void quat_mul(const double a[4], const double b[4], double out[4])
{
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

/* q of C_b^n = Rz(yaw) Ry(pitch) Rx(roll) */
static void quat_from_euler(const double rpy[3], double q[4])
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
static void dcm_from_quat(const double q[4], double c[9])
{
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    c[0] = 1.0 - 2.0 * (y * y + z * z);
    c[1] = 2.0 * (x * y - w * z);
    c[2] = 2.0 * (x * z + w * y);
    c[3] = 2.0 * (x * y + w * z);
    c[4] = 1.0 - 2.0 * (x * x + z * z);
    c[5] = 2.0 * (y * z - w * x);
    c[6] = 2.0 * (x * z - w * y);
    c[7] = 2.0 * (y * z + w * x);
    c[8] = 1.0 - 2.0 * (x * x + y * y);
}

/* roll, pitch, yaw (ZYX) of a unit quaternion */
static void euler_from_quat(const double q[4], double rpy[3])
{
    double c[9];
    dcm_from_quat(q, c);
    rpy[0] = atan2(c[7], c[8]);
    rpy[1] = atan2(-c[6], sqrt(c[7] * c[7] + c[8] * c[8]));
    rpy[2] = atan2(c[3], c[0]);
}

/* ------------------------------------------------------------------ pieces */

static int check_nav(const aligner_nav_t *m)
{
    if (!(isfinite(m->t_s) && finite3(m->rpy_rad) && finite3(m->v_ned_mps) && isfinite(m->lat_rad)
          && isfinite(m->lon_rad) && isfinite(m->h_m))) {
        return ALIGNER_ERR_NONFINITE;
    }
    if (fabs(m->lat_rad) >= PI / 2.0 - POLE_MARGIN_RAD) {
        return ALIGNER_ERR_LATITUDE;
    }
    return ALIGNER_OK;
}

/* errors slave minus master of the INS state (q, v, lat, lon, h) against m */
static int errors(const aligner_runtime_t *rt, const double q[4], const double v[3], double lat,
                  double lon, double h, const aligner_nav_t *m, aligner_epoch_t *e)
{
    double rpy[3];
    int i;
    euler_from_quat(q, rpy);
    if (rt->cfg.misalignment_order == ALIGNER_MISALIGNMENT_EXACT) {
        aligner_misalignment_exact(m->rpy_rad, rpy, e->eps);
        if (!(sqrt(e->eps[0] * e->eps[0] + e->eps[1] * e->eps[1] + e->eps[2] * e->eps[2])
              <= EXACT_LIMIT_RAD)) {
            return ALIGNER_ERR_DIVERGED;
        }
    } else {
        double d[3];
        if (fabs(m->rpy_rad[1]) > PITCH_LIMIT_RAD || fabs(rpy[1]) > PITCH_LIMIT_RAD) {
            return ALIGNER_ERR_DIVERGED;
        }
        for (i = 0; i < 3; i++) {
            d[i] = wrap_pi(rpy[i] - m->rpy_rad[i]);
        }
        if (rt->cfg.misalignment_order == ALIGNER_MISALIGNMENT_FIRST) {
            aligner_misalignment_first_order(m->rpy_rad, d, e->eps);
        } else {
            aligner_misalignment_second_order(m->rpy_rad, d, e->eps);
        }
    }
    for (i = 0; i < 3; i++) {
        e->dv[i] = v[i] - m->v_ned_mps[i];
    }
    e->dp[0] = lat - m->lat_rad;
    e->dp[1] = wrap_pi(lon - m->lon_rad);
    e->dp[2] = h - m->h_m;
    return finite3(e->eps) ? ALIGNER_OK : ALIGNER_ERR_NONFINITE;
}

/* Gauss-Legendre nodes and weights on [0, 1], 3 points (exact to degree 5) */
#define GL_N 3
static const double GL_X[GL_N] = {0.1127016653792583, 0.5, 0.8872983346207417};
static const double GL_W[GL_N] = {0.27777777777777785, 0.4444444444444444, 0.27777777777777785};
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

/* The body increments since t_{k-1} as polynomials in s = (tau - t_{k-1}) / dt in
 * [0, 1]: alpha(s) = sum_d a[d] s^d (angle, rad) and nu(s) = sum_d n[d] s^d (velocity,
 * m/s), d = 1..4, from the samples up to k (c/README.md): instant -- the rates'
 * interpolant through the last m <= 4 samples, integrated; mean-prev / mean-next --
 * the interpolant of the running integral through the last m <= 4 interval ends. For
 * m = 4 and steps equal to 1e-9 the nodes are taken as -2, -1, 0, 1 exactly and the
 * basis from the table computed at init. */
static void increment_polys(const aligner_runtime_t *rt, long k, const aligner_imu_t *cur, double a[5][3],
                            double n[5][3])
{
    double sn[4] = {0.0, 0.0, 0.0, 0.0}, t_end[4] = {0.0, 0.0, 0.0, 0.0};
    double yw[4][3] = {{0.0}}, yf[4][3] = {{0.0}}, Tr[4][5];
    const double (*T)[5] = (const double (*)[5])rt->tab4;
    const double t_prev = rt->hist[(k - 1) % ALIGNER_HISTORY].t_s;
    const double dt = cur->t_s - t_prev;
    const int instant = rt->cfg.imu_samples == ALIGNER_SAMPLES_INSTANT;
    const int mean_prev = rt->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV;
    const long avail = instant ? k + 1 : (mean_prev ? k + 2 : k + 1); /* nodes known */
    const int m = avail < 4 ? (int)avail : 4;
    int j, q, d, uniform = m == 4;
    long e;

    /* nodes: epochs k-m+1 .. k (samples for instant data, interval ends for means); for
     * mean-prev, the virtual t_{-1} = t_0 - (t_1 - t_0) */
    for (j = 0; j < m; j++) {
        e = k - m + 1 + j;
        if (e == k) {
            t_end[j] = cur->t_s;
        } else if (e >= 0) {
            t_end[j] = rt->hist[e % ALIGNER_HISTORY].t_s;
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
        T = (const double (*)[5])Tr;
    }

    if (instant) {
        for (j = 0; j < m; j++) {
            e = k - m + 1 + j;
            if (e == k) {
                copy3(cur->w_ib_b_radps, yw[j]);
                copy3(cur->f_b_mps2, yf[j]);
            } else {
                copy3(rt->hist[e % ALIGNER_HISTORY].w, yw[j]);
                copy3(rt->hist[e % ALIGNER_HISTORY].f, yf[j]);
            }
        }
    } else {
        /* running integral, 0 at t_{k-1} (node m-2): forwards over [t_{k-1}, t_k], then
         * backwards interval by interval; for mean-prev sample e covers [t_{e-1}, t_e],
         * for mean-next [t_e, t_{e+1}] */
        const double *w_s = mean_prev ? cur->w_ib_b_radps : rt->hist[(k - 1) % ALIGNER_HISTORY].w;
        const double *f_s = mean_prev ? cur->f_b_mps2 : rt->hist[(k - 1) % ALIGNER_HISTORY].f;
        for (q = 0; q < 3; q++) {
            yw[m - 1][q] = w_s[q] * dt;
            yf[m - 1][q] = f_s[q] * dt;
        }
        for (j = m - 3; j >= 0; j--) {
            const long cover = mean_prev ? k - m + 2 + j : k - m + 1 + j;
            const aligner_epoch_t *h = &rt->hist[cover % ALIGNER_HISTORY];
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
        for (q = 0; q < 3; q++) {
            a[0][q] = 0.0;
            n[0][q] = 0.0;
        }
        for (d = 1; d <= 4; d++) {
            for (q = 0; q < 3; q++) {
                a[d][q] = scale * (T[0][d] * yw[0][q] + T[1][d] * yw[1][q] + T[2][d] * yw[2][q]
                                   + T[3][d] * yw[3][q]);
                n[d][q] = scale * (T[0][d] * yf[0][q] + T[1][d] * yf[1][q] + T[2][d] * yf[2][q]
                                   + T[3][d] * yf[3][q]);
            }
        }
    }
}

/* The strapdown step from epoch k-1 (rt's INS state, hist[k-1]) to epoch k (sample
 * cur). Writes the new state to q, v, pos = (lat, lon, h). */
static void strapdown(const aligner_runtime_t *rt, long k, const aligner_imu_t *cur, double q_out[4],
                      double v_out[3], double pos_out[3])
{
    const aligner_epoch_t *prev = &rt->hist[(k - 1) % ALIGNER_HISTORY];
    const aligner_epoch_t *pp = k >= 2 ? &rt->hist[(k - 2) % ALIGNER_HISTORY] : 0;
    const double dt = cur->t_s - prev->t_s;
    double a[5][3], nu[5][3], cc[8][3], ax[3];
    double phi[3], dvb[3], vm[3], latm, hm, radii[2], g, wie[3], wen[3], zeta[3], c[9];
    double u[3], zu[3], w2[3], cor[3], nz[3], qn[4], qb[4], tmp[4], qn_new[4], nrm;
    int i, j, d, gq;

    /* 1. body part. Rotation vector phi(s) = alpha + 1/2 int_0^s alpha x alpha' (Bortz
     * to the coning term), exactly for the polynomial alpha:
     * sum_{i<j} (j - i) / (2 (i + j)) (a_i x a_j) s^(i+j); cc[p] collects s^p. */
    increment_polys(rt, k, cur, a, nu);
    for (d = 0; d < 8; d++) {
        cc[d][0] = cc[d][1] = cc[d][2] = 0.0;
    }
    for (i = 1; i <= 4; i++) {
        for (j = i + 1; j <= 4; j++) {
            const double fac = (double)(j - i) / (2.0 * (double)(i + j));
            cross3(a[i], a[j], ax);
            for (d = 0; d < 3; d++) {
                cc[i + j][d] = cc[i + j][d] + fac * ax[d];
            }
        }
    }
    for (i = 0; i < 3; i++) {
        dvb[i] = 0.0;
    }
    /* velocity: int_0^1 exp([phi(s) x]) nu'(s) ds by 3-point Gauss-Legendre (exact for
     * the first-order term up to degree 5; the rest is O(dt^6)); exp by its series to
     * |phi|^3 (the next term is |phi|^4 / 120 of f); then phi(1) */
    for (gq = 0; gq <= GL_N; gq++) {
        const double sq = gq < GL_N ? GL_X[gq] : 1.0;
        double pw[8], ph[3], fv[3], pf[3], ppf[3], n2, s1, s2;
        pw[0] = 1.0;
        for (d = 1; d < 8; d++) {
            pw[d] = pw[d - 1] * sq;
        }
        for (i = 0; i < 3; i++) {
            ph[i] = a[1][i] * pw[1] + a[2][i] * pw[2] + a[3][i] * pw[3] + a[4][i] * pw[4]
                    + (cc[3][i] * pw[3] + cc[4][i] * pw[4] + cc[5][i] * pw[5] + cc[6][i] * pw[6]
                       + cc[7][i] * pw[7]);
            fv[i] = nu[1][i] + 2.0 * nu[2][i] * pw[1] + 3.0 * nu[3][i] * pw[2] + 4.0 * nu[4][i] * pw[3];
        }
        if (gq == GL_N) {
            copy3(ph, phi);
            break;
        }
        n2 = ph[0] * ph[0] + ph[1] * ph[1] + ph[2] * ph[2];
        s1 = 1.0 - n2 * INV6;
        s2 = 0.5 - n2 * INV24;
        cross3(ph, fv, pf);
        cross3(ph, pf, ppf);
        for (i = 0; i < 3; i++) {
            dvb[i] = dvb[i] + GL_W[gq] * (fv[i] + s1 * pf[i] + s2 * ppf[i]);
        }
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
        copy3(rt->v, vm);
        latm = rt->lat;
        hm = rt->h;
    }
    aligner_earth_radii(latm, radii);
    aligner_normal_gravity(latm, hm, &g);
    aligner_earth_rate_ned(latm, wie);
    aligner_transport_rate_ned(latm, hm, vm, wen);
    for (i = 0; i < 3; i++) {
        zeta[i] = (wie[i] + wen[i]) * dt;
        w2[i] = 2.0 * wie[i] + wen[i];
    }

    /* 3. velocity: specific force rotated by C_{k-1} and half the n-frame turn, then
     * gravity and Coriolis at the midpoint */
    dcm_from_quat(rt->q, c);
    for (i = 0; i < 3; i++) {
        u[i] = c[3 * i] * dvb[0] + c[3 * i + 1] * dvb[1] + c[3 * i + 2] * dvb[2];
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
    pos_out[1] = rt->lon + dt * 0.5 * (rt->v[1] + v_out[1]) / ((radii[1] + hm) * cos(latm));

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

/* the estimate of epoch j; kind 0: central (j-1, j, j+1), 1: first epoch (0, 1, 2),
 * 2: last epoch (j-2, j-1, j) */
static void emit(aligner_runtime_t *rt, long j, int kind)
{
    const long base = kind == 0 ? j - 1 : (kind == 1 ? 0 : j - 2);
    const aligner_epoch_t *e0 = &rt->hist[base % ALIGNER_HISTORY];
    const aligner_epoch_t *e1 = &rt->hist[(base + 1) % ALIGNER_HISTORY];
    const aligner_epoch_t *e2 = &rt->hist[(base + 2) % ALIGNER_HISTORY];
    const aligner_epoch_t *ej = &rt->hist[j % ALIGNER_HISTORY];
    const double dx1 = e1->t_s - e0->t_s, dx2 = e2->t_s - e1->t_s;
    double ca, cb, cc, eps_dot[3], dv_dot[3], f_at[3], x[6], dt, tau, a;
    aligner_estimate_t *o;
    int i;

    /* numpy.gradient's second-order coefficients (edge_order=2 at the ends) */
    if (kind == 0) {
        ca = -(dx2) / (dx1 * (dx1 + dx2));
        cb = (dx2 - dx1) / (dx1 * dx2);
        cc = dx1 / (dx2 * (dx1 + dx2));
    } else if (kind == 1) {
        ca = -(2.0 * dx1 + dx2) / (dx1 * (dx1 + dx2));
        cb = (dx1 + dx2) / (dx1 * dx2);
        cc = -dx1 / (dx2 * (dx1 + dx2));
    } else {
        ca = (dx2) / (dx1 * (dx1 + dx2));
        cb = -(dx2 + dx1) / (dx1 * dx2);
        cc = (2.0 * dx2 + dx1) / (dx2 * (dx1 + dx2));
    }
    for (i = 0; i < 3; i++) {
        eps_dot[i] = ca * e0->eps[i] + cb * e1->eps[i] + cc * e2->eps[i];
        dv_dot[i] = ca * e0->dv[i] + cb * e1->dv[i] + cc * e2->dv[i];
    }

    /* the slave's specific force as a point value at t_j, O(h^2) (differential._at_epochs) */
    for (i = 0; i < 3; i++) {
        if (rt->cfg.imu_samples == ALIGNER_SAMPLES_INSTANT) {
            f_at[i] = ej->f[i];
        } else if (rt->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV) {
            if (kind == 2) {
                f_at[i] = 1.5 * ej->f[i] - 0.5 * rt->hist[(j - 1) % ALIGNER_HISTORY].f[i];
            } else {
                f_at[i] = 0.5 * (ej->f[i] + rt->hist[(j + 1) % ALIGNER_HISTORY].f[i]);
            }
        } else {
            if (j == 0) {
                f_at[i] = 1.5 * ej->f[i] - 0.5 * rt->hist[1].f[i];
            } else {
                f_at[i] = 0.5 * (rt->hist[(j - 1) % ALIGNER_HISTORY].f[i] + ej->f[i]);
            }
        }
    }

    if (rt->cfg.solve == ALIGNER_SOLVE_LINEAR) {
        aligner_bias_solve_linear(ej->master.rpy_rad, ej->master.v_ned_mps, ej->master.lat_rad,
                                  ej->master.h_m, f_at, ej->eps, ej->dv, ej->dp, eps_dot, dv_dot, x,
                                  x + 3);
    } else {
        aligner_bias_solve_nonlinear(ej->master.rpy_rad, ej->master.v_ned_mps, ej->master.lat_rad,
                                     ej->master.h_m, f_at, ej->eps, ej->dv, ej->dp, eps_dot, dv_dot,
                                     x, x + 3);
    }

    dt = j == 0 ? rt->hist[1].t_s - rt->hist[0].t_s : ej->t_s - rt->hist[(j - 1) % ALIGNER_HISTORY].t_s;
    if (rt->cfg.filter == ALIGNER_FILTER_MEAN) {
        /* expanding-window mean: y_k = y_{k-1} + (dt_k / W_k) (x_k - y_{k-1}), W_k the
         * window; y = x while the first epochs are left out */
        if (j >= ALIGNER_MEAN_START_EPOCHS) {
            rt->window_s += dt;
            a = 1.0 - dt / rt->window_s;
        } else {
            a = 0.0;
        }
        tau = rt->window_s;
    } else {
        /* first-order low-pass, exact for a held input, scheduled time constant */
        tau = rt->cfg.lowpass_growth * (ej->t_s - rt->init.t_s);
        if (tau < rt->cfg.lowpass_tau_s) {
            tau = rt->cfg.lowpass_tau_s;
        }
        a = exp(-dt / tau);
    }
    if (j == 0) {
        for (i = 0; i < 6; i++) {
            rt->y[i] = (rt->cfg.filter == ALIGNER_FILTER_MEAN || rt->cfg.lowpass_init == ALIGNER_LOWPASS_FIRST)
                           ? x[i] : 0.0;
        }
    }
    for (i = 0; i < 6; i++) {
        rt->y[i] = a * rt->y[i] + (1.0 - a) * x[i];
    }

    /* element-wise copies (copy3), not loops: a copy loop may be compiled into a call
     * of libc's memmove, and the library uses nothing from libc but <math.h> */
    o = &rt->out[rt->n_out % 2];
    o->epoch = j;
    o->t_s = ej->t_s;
    o->tau_s = tau;
    copy3(rt->y, o->bias_acc_mps2);
    copy3(rt->y + 3, o->bias_gyro_radps);
    copy3(x, o->raw_acc_mps2);
    copy3(x + 3, o->raw_gyro_radps);
    copy3(ej->eps, o->eps_rad);
    copy3(ej->dv, o->dv_mps);
    rt->n_out++;
}

/* ------------------------------------------------------------------ API */

void aligner_config_default(aligner_config_t *cfg)
{
    if (!cfg) {
        return;
    }
    cfg->lowpass_tau_s = 0.75;
    cfg->lowpass_growth = 0.2;
    cfg->lowpass_init = ALIGNER_LOWPASS_ZERO;
    cfg->filter = ALIGNER_FILTER_MEAN;
    cfg->misalignment_order = ALIGNER_MISALIGNMENT_EXACT;
    cfg->solve = ALIGNER_SOLVE_NONLINEAR;
    cfg->imu_samples = ALIGNER_SAMPLES_INSTANT;
}

int aligner_runtime_init(aligner_runtime_t *rt, const aligner_config_t *cfg, const aligner_nav_t *master0)
{
    int rc, i;
    if (!rt || !cfg || !master0) {
        return ALIGNER_ERR_ARG;
    }
    if (!(isfinite(cfg->lowpass_tau_s) && cfg->lowpass_tau_s > 0.0 && isfinite(cfg->lowpass_growth)
          && cfg->lowpass_growth >= 0.0)
        || cfg->lowpass_init < 0 || cfg->lowpass_init > 1 || cfg->filter < 0 || cfg->filter > 1
        || cfg->misalignment_order < 0
        || cfg->misalignment_order > 2 || cfg->solve < 0 || cfg->solve > 1 || cfg->imu_samples < 0
        || cfg->imu_samples > 2) {
        return ALIGNER_ERR_ARG;
    }
    rc = check_nav(master0);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    rt->cfg = *cfg;
    rt->init = *master0;
    {
        /* the increment table of the uniform nodes -2, -1, 0, 1 (increment_polys) */
        const double s4[4] = {-2.0, -1.0, 0.0, 1.0};
        increment_table(cfg->imu_samples == ALIGNER_SAMPLES_INSTANT, 4, s4, rt->tab4);
    }
    quat_from_euler(master0->rpy_rad, rt->q);
    copy3(master0->v_ned_mps, rt->v);
    rt->lat = master0->lat_rad;
    rt->lon = master0->lon_rad;
    rt->h = master0->h_m;
    rt->n_epochs = 0;
    rt->n_out = 0;
    rt->finished = 0;
    rt->window_s = 0.0;
    for (i = 0; i < 6; i++) {
        rt->y[i] = 0.0;
    }
    return ALIGNER_OK;
}

int aligner_runtime_step(aligner_runtime_t *rt, const aligner_imu_t *imu, const aligner_nav_t *master)
{
    const long k = rt ? rt->n_epochs : 0;
    aligner_epoch_t e;
    double q[4], v[3], pos[3];
    int rc, i;
    if (!rt || !imu || !master) {
        return ALIGNER_ERR_ARG;
    }
    if (rt->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    if (!(isfinite(imu->t_s) && finite3(imu->f_b_mps2) && finite3(imu->w_ib_b_radps))) {
        return ALIGNER_ERR_NONFINITE;
    }
    rc = check_nav(master);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    if (master->t_s != imu->t_s) {
        return ALIGNER_ERR_TIME;
    }
    if (k == 0) {
        if (imu->t_s != rt->init.t_s) {
            return ALIGNER_ERR_TIME;
        }
        for (i = 0; i < 4; i++) {
            q[i] = rt->q[i];
        }
        copy3(rt->v, v);
        pos[0] = rt->lat;
        pos[1] = rt->lon;
        pos[2] = rt->h;
    } else {
        if (!(imu->t_s > rt->hist[(k - 1) % ALIGNER_HISTORY].t_s)) {
            return ALIGNER_ERR_TIME;
        }
        strapdown(rt, k, imu, q, v, pos);
        if (!(finite3(v) && finite3(pos) && isfinite(q[0]))) {
            return ALIGNER_ERR_NONFINITE;
        }
        if (fabs(pos[0]) >= PI / 2.0 - POLE_MARGIN_RAD) {
            return ALIGNER_ERR_LATITUDE;
        }
    }
    e.t_s = imu->t_s;
    copy3(imu->f_b_mps2, e.f);
    copy3(imu->w_ib_b_radps, e.w);
    e.master = *master;
    rc = errors(rt, q, v, pos[0], pos[1], pos[2], master, &e);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    copy3(v, e.v);
    e.lat = pos[0];
    e.h = pos[2];
    /* commit */
    for (i = 0; i < 4; i++) {
        rt->q[i] = q[i];
    }
    copy3(v, rt->v);
    rt->lat = pos[0];
    rt->lon = pos[1];
    rt->h = pos[2];
    rt->hist[k % ALIGNER_HISTORY] = e;
    rt->n_epochs = k + 1;
    if (k == 2) {
        emit(rt, 0, 1);
        emit(rt, 1, 0);
        return 2;
    }
    if (k > 2) {
        emit(rt, k - 1, 0);
        return 1;
    }
    return 0;
}

int aligner_runtime_finish(aligner_runtime_t *rt)
{
    if (!rt) {
        return ALIGNER_ERR_ARG;
    }
    if (rt->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    if (rt->n_epochs < 3) {
        return ALIGNER_ERR_TOO_FEW;
    }
    emit(rt, rt->n_epochs - 1, 2);
    rt->finished = 1;
    return 1;
}

int aligner_runtime_read(const aligner_runtime_t *rt, int back, aligner_estimate_t *est)
{
    if (!rt || !est || back < 0 || back > 1 || rt->n_out <= back) {
        return ALIGNER_ERR_ARG;
    }
    *est = rt->out[(rt->n_out - 1 - back) % 2];
    return ALIGNER_OK;
}

static void put(const aligner_estimate_t *o, double *est, double *raw, double *err, double *tau)
{
    const long r = 6 * o->epoch;
    int i;
    for (i = 0; i < 3; i++) {
        if (est) {
            est[r + i] = o->bias_acc_mps2[i];
            est[r + 3 + i] = o->bias_gyro_radps[i];
        }
        if (raw) {
            raw[r + i] = o->raw_acc_mps2[i];
            raw[r + 3 + i] = o->raw_gyro_radps[i];
        }
        if (err) {
            err[r + i] = o->eps_rad[i];
            err[r + 3 + i] = o->dv_mps[i];
        }
    }
    if (tau) {
        tau[o->epoch] = o->tau_s;
    }
}

int aligner_runtime_run(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                        const double *nav, double *est, double *raw, double *err, double *tau,
                        long *bad_epoch)
{
    aligner_runtime_t rt;
    aligner_estimate_t o = {0};
    aligner_nav_t m;
    aligner_imu_t s;
    long k;
    int rc, j, i;
    if (bad_epoch) {
        *bad_epoch = -1;
    }
    if (!cfg || !t_s || !imu || !nav || n < 3) {
        return n < 3 ? ALIGNER_ERR_TOO_FEW : ALIGNER_ERR_ARG;
    }
    for (k = 0; k < n; k++) {
        const double *p = nav + 9 * k, *u = imu + 6 * k;
        m.t_s = t_s[k];
        for (i = 0; i < 3; i++) {
            m.rpy_rad[i] = p[i];
            m.v_ned_mps[i] = p[3 + i];
            s.f_b_mps2[i] = u[i];
            s.w_ib_b_radps[i] = u[3 + i];
        }
        m.lat_rad = p[6];
        m.lon_rad = p[7];
        m.h_m = p[8];
        s.t_s = t_s[k];
        rc = k == 0 ? aligner_runtime_init(&rt, cfg, &m) : ALIGNER_OK;
        if (rc == ALIGNER_OK) {
            rc = aligner_runtime_step(&rt, &s, &m);
        }
        if (rc < 0) {
            if (bad_epoch) {
                *bad_epoch = k;
            }
            return rc;
        }
        for (j = rc - 1; j >= 0; j--) {
            if (aligner_runtime_read(&rt, j, &o) == ALIGNER_OK) {
                put(&o, est, raw, err, tau);
            }
        }
    }
    rc = aligner_runtime_finish(&rt);
    if (rc < 0) {
        return rc;
    }
    if (aligner_runtime_read(&rt, 0, &o) == ALIGNER_OK) {
        put(&o, est, raw, err, tau);
    }
    return ALIGNER_OK;
}

const char *aligner_runtime_strerror(int code)
{
    switch (code) {
    case ALIGNER_OK:
        return "ok";
    case ALIGNER_ERR_ARG:
        return "bad argument (NULL pointer, setting out of range, or no estimate yet)";
    case ALIGNER_ERR_NONFINITE:
        return "input or state is NaN or infinite";
    case ALIGNER_ERR_TIME:
        return "time not increasing, master and slave times differ, or sample 0 not at the init time";
    case ALIGNER_ERR_DIVERGED:
        return "the slave INS drifted beyond a small misalignment (|eps| > 3 rad, or pitch within 1 deg "
               "of +-90 deg for the Euler-difference forms)";
    case ALIGNER_ERR_TOO_FEW:
        return "fewer than 3 epochs";
    case ALIGNER_ERR_LATITUDE:
        return "latitude within 1e-6 rad of a pole";
    case ALIGNER_ERR_FINISHED:
        return "the runtime was already finished";
    default:
        return "unknown error code";
    }
}
