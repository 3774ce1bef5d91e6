/*
 * aligner_batch_ins: the batch (4th-order) strapdown's compiled kernels, the loops of
 * aligner/core/ins.py's numpy path written out per epoch (the algorithm is in that
 * module's docstring; the names below follow its functions). C99, <math.h> only, no
 * allocation, no global state. Same arithmetic up to the order of rounding: the 4x4
 * Vandermonde solves are Lagrange bases here, the quaternion prefix products are
 * sequential, the small-angle rotations use their series (exact to double precision).
 * This file holds the navigation part and the one-call entry; the body part is
 * aligner_batch_body.c, the algebra the two share aligner_batch_internal.h.
 */
#include "aligner_batch_ins.h"

#include <math.h>

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-tree-loop-distribute-patterns")
#endif

#include "aligner_batch_internal.h"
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
