/*
 * aligner_kf: the error-state Kalman filter's driver (see aligner_kf.h, c/README.md).
 * C99, <math.h> only, no allocation, no global state. The model is generated
 * (aligner_kalman.c from derive/kalman.py: F, G, H over the one 39-state layout); the
 * configuration's states are picked from the generated layout table
 * (aligner_kalman_state.h); aligner/kalman.py (ins="streaming") is the same filter in
 * Python and the reference tests/test_c_kalman.py compares it with.
 */
#include "aligner_kf.h"

#include <math.h>

/* The library uses nothing from libc but <math.h>: GCC would turn the copy and zeroing
 * loops into calls of memcpy / memset (tests/test_c_runtime.py checks with nm). */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-tree-loop-distribute-patterns")
/* the matrix loops run over the number of states kept (15..21, not known when compiling):
 * GCC's -O2 vectorises only loops whose trip count needs no remainder; with the dynamic
 * cost model it vectorises these too (about 1.5x faster on x86-64) */
#pragma GCC optimize("vect-cost-model=dynamic")
/* and unrolled: the loops are short (a row of 15..39), their control a third of the
 * instructions otherwise (c/bench_runtime --kalman 21 under callgrind: 8 % fewer) */
#pragma GCC optimize("unroll-loops")
#endif

#include "aligner_earth.h"
#include "aligner_kalman.h"
#include "aligner_misalignment.h"

#define N ALIGNER_KF_N
#define NW ALIGNER_KALMAN_STATE_N_NOISE
#define MA_ ALIGNER_KALMAN_STATE_M_A
#define MG_ ALIGNER_KALMAN_STATE_M_G
#define THETA_ ALIGNER_KALMAN_STATE_THETA
#define ND_MAX (ALIGNER_KALMAN_STATE_B_A + ALIGNER_KALMAN_STATE_THETA_SIZE + ALIGNER_KALMAN_STATE_THETA_DOT_SIZE)
#define EPS_ ALIGNER_KALMAN_STATE_EPS
#define DV_ ALIGNER_KALMAN_STATE_DV
#define DP_ ALIGNER_KALMAN_STATE_DP
#define BA_ ALIGNER_KALMAN_STATE_B_A
#define BG_ ALIGNER_KALMAN_STATE_B_G
#define MU_ ALIGNER_KALMAN_STATE_MU
#define LEVER_ ALIGNER_KALMAN_STATE_LEVER


/* all of a[0..n-1] finite: x - x is 0 for a finite x and NaN otherwise (one branch, vectorisable) */
static int finite_n(const double *a, int n)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; i++) {
        s += a[i] - a[i];
    }
    return s == 0.0;
}

/* out = c x (c row-major 3x3) */
static void mat3_vec(const double c[9], const double x[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        out[i] = c[3 * i] * x[0] + c[3 * i + 1] * x[1] + c[3 * i + 2] * x[2];
    }
}

/* out = c^T x */
static void mat3t_vec(const double c[9], const double x[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        out[i] = c[i] * x[0] + c[3 + i] * x[1] + c[6 + i] * x[2];
    }
}

/* the rotation matrix of the rotation vector v */
static void dcm_from_rotvec(const double v[3], double c[9])
{
    double q[4];
    aligner_rotvec_quat(v, q);
    aligner_dcm_from_quat(q, c);
}

/* out = a b (row-major 3x3) */
static void mat3_mul(const double a[9], const double b[9], double out[9])
{
    int i, j;
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            out[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
        }
    }
}

/* (I + M)^-1 of the symmetric M of six entries (xx yy zz xy xz yz), by the adjugate */
static void inv_identity_plus_sym(const double m[6], double out[9])
{
    const double a = 1.0 + m[0], e = 1.0 + m[1], k = 1.0 + m[2], b = m[3], c = m[4], f = m[5];
    const double c00 = e * k - f * f, c01 = c * f - b * k, c02 = b * f - c * e;
    const double det = a * c00 + b * c01 + c * c02;
    out[0] = c00 / det;
    out[1] = c01 / det;
    out[2] = c02 / det;
    out[3] = c01 / det;
    out[4] = (a * k - c * c) / det;
    out[5] = (b * c - a * f) / det;
    out[6] = c02 / det;
    out[7] = out[5];
    out[8] = (a * e - b * b) / det;
}

/* The IMU correction from the running estimate: rot_mu = C_sb_hat^T = exp([mu_hat x]);
 * a_acc = rot_mu, or rot_mu (I + M_a_hat)^-1 with additive states (the axis matrices or
 * the flexure, aligner/kalman.py), a_gyro likewise */
static void correction(int additive, const double mu[3], const double ma[6], const double mg[6], double rot_mu[9],
                       double a_acc[9], double a_gyro[9])
{
    double inv[9];
    int i;
    dcm_from_rotvec(mu, rot_mu);
    if (!additive) {
        for (i = 0; i < 9; i++) {
            a_acc[i] = rot_mu[i];
            a_gyro[i] = rot_mu[i];
        }
        return;
    }
    inv_identity_plus_sym(ma, inv);
    mat3_mul(rot_mu, inv, a_acc);
    inv_identity_plus_sym(mg, inv);
    mat3_mul(rot_mu, inv, a_gyro);
}

/* the IMU sample corrected: f_c = a_acc (f - corr_a), w_c = a_gyro (w - corr_g) */
static void correct_with(const double corr_a[3], const double corr_g[3], const double a_acc[9],
                         const double a_gyro[9], const aligner_imu_t *raw, aligner_imu_t *out)
{
    double a[3], g[3];
    int i;
    for (i = 0; i < 3; i++) {
        a[i] = raw->f_b_mps2[i] - corr_a[i];
        g[i] = raw->w_ib_b_radps[i] - corr_g[i];
    }
    out->t_s = raw->t_s;
    mat3_vec(a_acc, a, out->f_b_mps2);
    mat3_vec(a_gyro, g, out->w_ib_b_radps);
}

static void correct(const aligner_kf_t *kf, const aligner_imu_t *raw, aligner_imu_t *out)
{
    correct_with(kf->corr_a, kf->corr_g, kf->a_acc, kf->a_gyro, raw, out);
}

/* e = expm(a) (row-major 4x4) by scaling and squaring: a / 2^s of norm <= 1/2, its
 * Taylor series to the 20th power (remainder below 2^-21 / 21! ~ 1e-26), squared s times */
static void expm4(const double a[16], double e[16])
{
    double b[16], term[16], t2[16], norm = 0.0, scale;
    int i, j, l, s = 0, k;
    for (i = 0; i < 4; i++) {
        double row = 0.0;
        for (j = 0; j < 4; j++) {
            row += fabs(a[4 * i + j]);
        }
        norm = row > norm ? row : norm;
    }
    scale = 1.0;
    while (norm > 0.5 && s < 64) {
        norm *= 0.5;
        scale *= 0.5;           /* 2^-s, exact */
        s++;
    }
    for (i = 0; i < 16; i++) {
        b[i] = a[i] * scale;
        e[i] = (i % 5 == 0) ? 1.0 : 0.0;
        term[i] = e[i];
    }
    for (k = 1; k <= 20; k++) {
        for (i = 0; i < 4; i++) {
            for (j = 0; j < 4; j++) {
                double v = 0.0;
                for (l = 0; l < 4; l++) {
                    v += term[4 * i + l] * b[4 * l + j];
                }
                t2[4 * i + j] = v / k;
            }
        }
        for (i = 0; i < 16; i++) {
            term[i] = t2[i];
            e[i] += term[i];
        }
    }
    for (k = 0; k < s; k++) {
        for (i = 0; i < 4; i++) {
            for (j = 0; j < 4; j++) {
                double v = 0.0;
                for (l = 0; l < 4; l++) {
                    v += e[4 * i + l] * e[4 * l + j];
                }
                t2[4 * i + j] = v;
            }
        }
        for (i = 0; i < 16; i++) {
            e[i] = t2[i];
        }
    }
}

/* The flexure's exact (Phi, Qd) (row-major 2x2, state (theta, theta')) of one axis over
 * dt (aligner.kalman.flexure_discrete): Phi = expm(A dt), Qd by Van Loan's block
 * exponential of [[-A, B q B^T], [0, A^T]] dt, A = [[0, 1], [-omega^2, -2 zeta omega]] */
static void flexure_discrete(double omega, double zeta, double q, double dt, double phi[4], double qd[4])
{
    double vl[16], e[16], q01;
    int i, j;
    const double a[4] = {0.0, 1.0, -omega * omega, -2.0 * zeta * omega};
    for (i = 0; i < 16; i++) {
        vl[i] = 0.0;
    }
    for (i = 0; i < 2; i++) {
        for (j = 0; j < 2; j++) {
            vl[4 * i + j] = -a[2 * i + j] * dt;
            vl[4 * (2 + i) + 2 + j] = a[2 * j + i] * dt;
        }
    }
    vl[4 * 1 + 3] = q * dt;
    expm4(vl, e);
    for (i = 0; i < 2; i++) {
        for (j = 0; j < 2; j++) {
            phi[2 * i + j] = e[4 * (2 + j) + 2 + i];      /* e[2:, 2:]^T */
        }
    }
    for (i = 0; i < 2; i++) {
        for (j = 0; j < 2; j++) {
            qd[2 * i + j] = phi[2 * i] * e[4 * 0 + 2 + j] + phi[2 * i + 1] * e[4 * 1 + 2 + j];
        }
    }
    q01 = 0.5 * (qd[1] + qd[2]);
    qd[1] = q01;
    qd[2] = q01;
}

/* the IMU value over a step [k-1, k] (aligner.kalman._midpoint_imu): the mean of two
 * instant samples, else the interval mean itself */
static void midpoint_imu(int samples, const double a0[3], const double a1[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        out[i] = samples == ALIGNER_SAMPLES_INSTANT ? 0.5 * (a0[i] + a1[i])
                 : samples == ALIGNER_SAMPLES_MEAN_PREV ? a1[i] : a0[i];
    }
}

/* ------------------------------------------------------------------ covariance */

/* P0 (scaled, reduced) from the prior and the lever-arm correlation of the transfer
 * (aligner.kalman._initial_covariance): x0 = A n, A = I with A[eps, r] = -H_att[:, r],
 * A[dv, r] = -H_vel[:, r], A[dp, r] = -H_pos[:, dp]^-1 H_pos[:, r] (H_pos[:, dp] is
 * diagonal). w0: the slave's rate at t_0 as a point value. */
static void initial_covariance(const aligner_kf_t *kf, const double w0[3], double *p)
{
    double a[N * N], pf[N * N], hv[3 * N], ha[3 * N], he[3 * N], hp[3 * N];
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

/* x <- Phi x, P <- Phi P Phi^T + Qd over [k-1, k] (scaled, reduced), from F, G of the
 * generated model at the step's midpoint (aligner.kalman.discrete_model): the columns
 * of the axis matrices and the flexure from the model IMU (cfg.model_imu: fm, wm, else
 * NULL), with additive states the bias, axis-matrix and white-noise columns turned by
 * C A C^T (A the IMU correction, C = C_b^n); then the configuration's rows and columns,
 * the series Phi = I + F dt + (F dt)^2/2, Qd = Qc dt + (F Qc + Qc F^T) dt^2/2, Qc = G
 * diag(q) G^T (aligner.kalman.series_discretise), the flexure's 2x2 blocks exact. Only
 * the rows of the navigation errors and the flexure (the dyn states) are dynamic; the
 * biases, mu, the lever arm and the axis matrices are constants, so their rows of Phi
 * are unit rows (F's rows are zero there: tests/test_derive_kalman.py checks it). In
 * blocks, d = dynamic and c = constant states, with A = Phi_d. P:
 *     P'_dd = A Phi_d.^T,   P'_dc = A_.c,   P'_cc = P_cc,   plus Qd,
 * instead of the 2 n^3 of the dense product. P' is symmetric by construction (the dense
 * product is, to rounding). */
static void propagate(const aligner_kf_t *kf, const aligner_nav_t *m0, const aligner_nav_t *m1, const double f0[3],
                      const double w0[3], const double f1[3], const double w1[3], const double *fm0,
                      const double *wm0, const double *fm1, const double *wm1, double white_scale, double *x,
                      double *p)
{
    double fj[N * N], gj[N * NW], cols[N * (N - MA_)], fd[ND_MAX * N], qc[N * N], qd[N * N], q_psd[NW];
    double phi[ND_MAX * N], a[ND_MAX * N], fq[ND_MAX * N], fdt[ND_MAX * N], xn[ND_MAX];
    double sink[N], rpy[3], v[3], f[3], w[3], lat, h, dt, half_dt2;
    int dyn_of[N], in_row[N], consts[N], nconst = 0;
    const int n = kf->n, nd = kf->n_dyn, nq = kf->nq, nw = kf->nw;
    const int *noisy = kf->noisy, *in_q = kf->in_q, *wset = kf->wset;
    int i, j, l, di, u, v2;
    for (i = 0; i < 3; i++) {
        rpy[i] = m0->rpy_rad[i] + 0.5 * aligner_wrap_pi(m1->rpy_rad[i] - m0->rpy_rad[i]);
        v[i] = 0.5 * (m0->v_ned_mps[i] + m1->v_ned_mps[i]);
    }
    lat = 0.5 * (m0->lat_rad + m1->lat_rad);
    h = 0.5 * (m0->h_m + m1->h_m);
    dt = m1->t_s - m0->t_s;
    if (fm0) {
        midpoint_imu(kf->cfg.imu_samples, fm0, fm1, f);
        midpoint_imu(kf->cfg.imu_samples, wm0, wm1, w);
        aligner_kalman_jacobians(rpy, v, lat, h, f, w, kf->cfg.flexure_omega_radps, kf->cfg.flexure_zeta, fj, gj);
        for (i = 0; i < N; i++) {
            for (j = MA_; j < N; j++) {
                cols[i * (N - MA_) + j - MA_] = fj[i * N + j];
            }
        }
    }
    midpoint_imu(kf->cfg.imu_samples, f0, f1, f);
    midpoint_imu(kf->cfg.imu_samples, w0, w1, w);
    aligner_kalman_jacobians(rpy, v, lat, h, f, w, kf->cfg.flexure_omega_radps, kf->cfg.flexure_zeta, fj, gj);
    if (fm0) {
        for (i = 0; i < N; i++) {
            for (j = MA_; j < N; j++) {
                fj[i * N + j] = cols[i * (N - MA_) + j - MA_];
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
            mat3_mul(c, am, ca);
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
                    col[r] = fj[(row + r) * N + fcols[k]];
                }
                for (r = 0; r < 3; r++) {
                    fj[(row + r) * N + fcols[k]] = t[3 * r] * col[0] + t[3 * r + 1] * col[1] + t[3 * r + 2] * col[2];
                }
            }
            for (k = 0; k < 3; k++) {
                double col[3];
                for (r = 0; r < 3; r++) {
                    col[r] = gj[(row + r) * NW + noise + k];
                }
                for (r = 0; r < 3; r++) {
                    gj[(row + r) * NW + noise + k] = t[3 * r] * col[0] + t[3 * r + 1] * col[1] + t[3 * r + 2] * col[2];
                }
            }
        }
    }
    /* the configuration's rows and columns: F's dynamic rows (zero off their structure,
     * model_structure) */
    for (i = 0; i < n; i++) {
        dyn_of[i] = -1;
    }
    for (di = 0; di < nd; di++) {
        const double *frow = fj + kf->keep[kf->dyn[di]] * N;
        const int *nzr = kf->fnz + di * N;
        dyn_of[kf->dyn[di]] = di;
        for (j = 0; j < n; j++) {
            fdt[di * n + j] = 0.0;
        }
        for (u = 0; u < kf->fnzc[di]; u++) {
            j = nzr[u];
            fd[di * n + j] = frow[kf->keep[j]];
            fdt[di * n + j] = fd[di * n + j] * dt;
        }
    }
    /* the step's densities: the white noises (VRW, ARW) times white_scale on a step a bridged
     * sample enters (aligner.estimators.kalman.filter.bridged_psd), the walks as configured */
    for (l = 0; l < NW; l++) {
        q_psd[l] = kf->cfg.q_psd[l];
    }
    if (white_scale != 1.0) {
        for (l = 0; l < 3; l++) {
            q_psd[ALIGNER_KALMAN_STATE_N_ACC + l] *= white_scale;
            q_psd[ALIGNER_KALMAN_STATE_N_GYRO + l] *= white_scale;
        }
    }
    /* Qc = G diag(q) G^T: nonzero only on the rows (and columns) G diag(q) drives, the
     * noisy states (aligner_kf_init: the navigation errors, the biases with a random
     * walk, theta'), over each one's noise columns */
    for (u = 0; u < nq; u++) {
        const int r = kf->noisy[u];
        const double *gr_r = gj + kf->keep[r] * NW;
        for (v2 = 0; v2 <= u; v2++) {
            const int c = kf->noisy[v2];
            const double *gr_c = gj + kf->keep[c] * NW;
            double sq = 0.0;
            int c2;
            for (c2 = 0; c2 < kf->nzc[r]; c2++) {
                l = kf->nz[r * NW + c2];
                sq += gr_r[l] * q_psd[l] * gr_c[l];
            }
            qc[r * n + c] = sq;
            qc[c * n + r] = sq;
        }
    }
    /* Phi's dynamic rows: I + F dt + (F dt)^2 / 2 (F is zero off the dynamic rows), on
     * their structure (pnz; the rest of a row is zero) */
    for (di = 0; di < nd; di++) {
        double s2[N];
        const int *nzr = kf->fnz + di * N, *pr = kf->pnz + di * N;
        for (j = 0; j < n; j++) {
            s2[j] = 0.0;
        }
        for (u = 0; u < kf->fnzc[di]; u++) {
            const int dl = dyn_of[nzr[u]];
            const double e = fdt[di * n + nzr[u]];
            int t;
            if (dl < 0) {
                continue;
            }
            for (t = 0; t < n; t++) {
                s2[t] += e * fdt[dl * n + t];
            }
        }
        for (j = 0; j < n; j++) {
            phi[di * n + j] = 0.0;
        }
        for (u = 0; u < kf->pnzc[di]; u++) {
            j = pr[u];
            phi[di * n + j] = fdt[di * n + j] + s2[j] / 2;
        }
        /* (I + F dt) + (F dt)^2 / 2 on the diagonal, as aligner.kalman.series_discretise */
        phi[di * n + kf->dyn[di]] = (1.0 + fdt[di * n + kf->dyn[di]]) + s2[kf->dyn[di]] / 2;
    }
    /* Qd = Qc dt + (F Qc + Qc F^T) dt^2 / 2: F Qc on its dynamic rows and the noisy
     * columns (over F's noisy nonzero columns, fqz); Qd nonzero on the dynamic and the
     * noisy states only (the set w), symmetric (its lower triangle mirrored) */
    for (di = 0; di < nd; di++) {
        const int *qr = kf->fqz + di * N;
        for (v2 = 0; v2 < nq; v2++) {
            const int c = noisy[v2];
            double sf = 0.0;
            for (u = 0; u < kf->fqc[di]; u++) {
                sf += fd[di * n + qr[u]] * qc[qr[u] * n + c];
            }
            fq[di * n + c] = sf;
        }
    }
    half_dt2 = dt * dt / 2;
    for (u = 0; u < nw; u++) {
        const int r = wset[u];
        for (v2 = 0; v2 <= u; v2++) {
            const int c = wset[v2];
            const double a_rc = dyn_of[r] >= 0 && in_q[c] ? fq[dyn_of[r] * n + c] : 0.0;
            const double a_cr = dyn_of[c] >= 0 && in_q[r] ? fq[dyn_of[c] * n + r] : 0.0;
            const double q_rc = in_q[r] && in_q[c] ? qc[r * n + c] : 0.0;
            qd[r * n + c] = q_rc * dt + (a_rc + a_cr) * half_dt2;
            qd[c * n + r] = qd[r * n + c];
        }
    }
    if (kf->theta >= 0) {
        /* the flexure's blocks (theta_i, theta'_i) exact */
        for (i = 0; i < 3; i++) {
            double pf[4], qf[4];
            const int r[2] = {kf->theta + i, kf->theta + 3 + i};
            flexure_discrete(kf->cfg.flexure_omega_radps[i], kf->cfg.flexure_zeta[i],
                             kf->cfg.q_psd[ALIGNER_KALMAN_STATE_U_FLEX + i], dt, pf, qf);
            for (u = 0; u < 2; u++) {
                for (v2 = 0; v2 < 2; v2++) {
                    phi[dyn_of[r[u]] * n + r[v2]] = pf[2 * u + v2];
                    qd[r[u] * n + r[v2]] = qf[2 * u + v2];
                }
            }
        }
    }
    /* scaled: D^-1 Phi D; x <- Phi x on the dynamic rows */
    for (di = 0; di < nd; di++) {
        const double inv_d = 1.0 / kf->d[kf->dyn[di]];
        const int *pr = kf->pnz + di * N;
        double sx = 0.0;
        for (u = 0; u < kf->pnzc[di]; u++) {
            j = pr[u];
            phi[di * n + j] = phi[di * n + j] * inv_d * kf->d[j];
            sx += phi[di * n + j] * x[j];
        }
        xn[di] = sx;
    }
    for (di = 0; di < nd; di++) {
        x[kf->dyn[di]] = xn[di];
    }
    /* a = Phi_d. P over Phi's structure, three rows at a time (each p row read once for
     * the three, over the union of their structures: a zero of one row adds 0) */
    for (di = 0; di < nd; di += 3) {
        const int rows = nd - di < 3 ? nd - di : 3;
        const double *e0 = phi + di * n, *e1 = rows > 1 ? e0 + n : e0, *e2 = rows > 2 ? e0 + 2 * n : e1;
        double *a0 = a + di * n, *a1 = rows > 1 ? a0 + n : sink, *a2 = rows > 2 ? a0 + 2 * n : sink;
        int cols[N], nc = 0, t;
        for (j = 0; j < n; j++) {
            in_row[j] = 0;
            a0[j] = 0.0;
            a1[j] = 0.0;
            a2[j] = 0.0;
        }
        for (t = 0; t < rows; t++) {
            for (u = 0; u < kf->pnzc[di + t]; u++) {
                in_row[kf->pnz[(di + t) * N + u]] = 1;
            }
        }
        for (j = 0; j < n; j++) {
            if (in_row[j]) {
                cols[nc++] = j;
            }
        }
        for (u = 0; u < nc; u++) {
            const double f0 = e0[cols[u]], f1 = e1[cols[u]], f2 = e2[cols[u]];
            const double *pl = p + cols[u] * N;
            for (j = 0; j < n; j++) {
                const double pv = pl[j];
                a0[j] += f0 * pv;
                a1[j] += f1 * pv;
                a2[j] += f2 * pv;
            }
        }
    }
    /* P'_dd = a Phi_d.^T, P'_dc = a_.c (and P'_cd its transpose), P'_cc unchanged */
    for (j = 0; j < n; j++) {
        if (dyn_of[j] < 0) {
            consts[nconst++] = j;
        }
    }
    for (di = 0; di < nd; di++) {
        const int i1 = kf->dyn[di];
        int dj;
        for (dj = 0; dj <= di; dj++) {
            double sp = 0.0;
            for (j = 0; j < n; j++) {
                sp += a[di * n + j] * phi[dj * n + j];
            }
            p[i1 * N + kf->dyn[dj]] = sp;
            p[kf->dyn[dj] * N + i1] = sp;
        }
        for (u = 0; u < nconst; u++) {
            j = consts[u];
            p[i1 * N + j] = a[di * n + j];
            p[j * N + i1] = a[di * n + j];
        }
    }
    /* + Qd, scaled: D^-1 Qd D^-1 (its nonzero entries, on the set w) */
    for (u = 0; u < nw; u++) {
        const int r = wset[u];
        for (v2 = 0; v2 < nw; v2++) {
            const int c = wset[v2];
            const double q = qd[r * n + c];
            if (q != 0.0) {
                p[r * N + c] += q / (kf->d[r] * kf->d[c]);
            }
        }
    }
}

/* Cholesky factor L (lower, row-major m x m) of s; 0 if s is not positive definite */
static int cholesky(const double *s, int m, double *l)
{
    int i, j, c;
    for (i = 0; i < m; i++) {
        for (j = 0; j <= i; j++) {
            double v = s[i * m + j];
            for (c = 0; c < j; c++) {
                v -= l[i * m + c] * l[j * m + c];
            }
            if (i == j) {
                if (!(v > 0.0)) {
                    return 0;
                }
                l[i * m + i] = sqrt(v);
            } else {
                l[i * m + j] = v / l[j * m + j];
            }
        }
        for (j = i + 1; j < m; j++) {
            l[i * m + j] = 0.0;
        }
    }
    return 1;
}

/* solve L L^T u = b in place */
static void chol_solve(const double *l, int m, double *b)
{
    int i, c;
    for (i = 0; i < m; i++) {
        for (c = 0; c < i; c++) {
            b[i] -= l[i * m + c] * b[c];
        }
        b[i] /= l[i * m + i];
    }
    for (i = m - 1; i >= 0; i--) {
        for (c = i + 1; c < m; c++) {
            b[i] -= l[c * m + i] * b[c];
        }
        b[i] /= l[i * m + i];
    }
}

/* The measurement update at master epoch `m` with the slave INS at (q, v, pos) and the
 * slave's (corrected) body rate w_pt there (aligner.kalman._measurement and
 * joseph_update): x, p updated, *nis, white[kf->m] the whitened innovation L^-1 innov.
 * ALIGNER_OK or ALIGNER_ERR_NUMERIC. */
static int update(const aligner_kf_t *kf, const aligner_nav_t *m, const double q[4], const double v[3],
                  const double pos[3], const double w_pt[3], double *x, double *p, double *nis, double *white)
{
    double hv[3 * N], ha[3 * N], he[3 * N], hp[3 * N], z[ALIGNER_KF_MAX_Z], hs[ALIGNER_KF_MAX_Z * N];
    double ph[N * ALIGNER_KF_MAX_Z], s[ALIGNER_KF_MAX_Z * ALIGNER_KF_MAX_Z], l[ALIGNER_KF_MAX_Z * ALIGNER_KF_MAX_Z];
    double kg[N * ALIGNER_KF_MAX_Z], kgr[N * ALIGNER_KF_MAX_Z], innov[ALIGNER_KF_MAX_Z], u[ALIGNER_KF_MAX_Z];
    double ikh[N * N], ikt[N * N], kgt[ALIGNER_KF_MAX_Z * N], a[N * N], b[N * N], rpy_s[3], radii[2];
    const int n = kf->n, mz = kf->m, nh = kf->nh, *hc = kf->hcols;
    int i, j, c, part, in_h[N];
    for (i = 0; i < n; i++) {
        in_h[i] = 0;
    }
    for (c = 0; c < nh; c++) {
        in_h[hc[c]] = 1;
    }
    aligner_euler_from_quat(q, rpy_s);
    aligner_kalman_measurement_jacobians(m->rpy_rad, m->v_ned_mps, m->lat_rad, m->h_m, w_pt, hv, ha, he, hp);
    for (part = 0; part < kf->cfg.n_measurements; part++) {
        const int kind = kf->cfg.measurements[part];
        const double *hfull = kind == ALIGNER_KF_VELOCITY ? hv
                              : kind == ALIGNER_KF_POSITION ? hp
                              : kf->cfg.attitude_form == ALIGNER_KF_ROTVEC ? ha : he;
        double *zp = z + 3 * part;
        if (kind == ALIGNER_KF_VELOCITY) {
            for (i = 0; i < 3; i++) {
                zp[i] = v[i] - m->v_ned_mps[i];
            }
        } else if (kind == ALIGNER_KF_ATTITUDE) {
            if (kf->cfg.attitude_form == ALIGNER_KF_ROTVEC) {
                /* from the quaternions, not the slave's Euler angles (they lose digits
                 * near pitch +-90 deg) */
                double q_m[4];
                aligner_quat_from_euler(m->rpy_rad, q_m);
                aligner_rotvec_between(q_m, q, zp);
            } else {
                for (i = 0; i < 3; i++) {
                    zp[i] = aligner_wrap_pi(rpy_s[i] - m->rpy_rad[i]);
                }
            }
        } else {
            const double dp0 = pos[0] - m->lat_rad, dp1 = aligner_wrap_pi(pos[1] - m->lon_rad), dp2 = pos[2] - m->h_m;
            aligner_earth_radii(m->lat_rad, radii);
            zp[0] = (radii[0] + m->h_m) * dp0;
            zp[1] = (radii[1] + m->h_m) * cos(m->lat_rad) * dp1;
            zp[2] = -dp2;
        }
        for (i = 0; i < 3; i++) {
            for (j = 0; j < n; j++) {
                hs[(3 * part + i) * N + j] = hfull[i * N + kf->keep[j]] * kf->d[j];
            }
        }
    }
    /* innovation z - H x; PH = P H^T; S = H P H^T + R, symmetrised (the sums over H's
     * columns, hcols: its other entries are zero) */
    for (i = 0; i < mz; i++) {
        double sx = 0.0;
        for (c = 0; c < nh; c++) {
            sx += hs[i * N + hc[c]] * x[hc[c]];
        }
        innov[i] = z[i] - sx;
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j < mz; j++) {
            double sp = 0.0;
            for (c = 0; c < nh; c++) {
                sp += p[i * N + hc[c]] * hs[j * N + hc[c]];
            }
            ph[i * ALIGNER_KF_MAX_Z + j] = sp;
        }
    }
    for (i = 0; i < mz; i++) {
        for (j = 0; j < mz; j++) {
            double ss = 0.0;
            for (c = 0; c < nh; c++) {
                ss += hs[i * N + hc[c]] * ph[hc[c] * ALIGNER_KF_MAX_Z + j];
            }
            s[i * mz + j] = ss;
        }
        s[i * mz + i] += kf->r_diag[i];
    }
    for (i = 0; i < mz; i++) {
        for (j = 0; j < i; j++) {
            const double e = 0.5 * (s[i * mz + j] + s[j * mz + i]);
            s[i * mz + j] = e;
            s[j * mz + i] = e;
        }
    }
    for (i = 0; i < ALIGNER_KF_MAX_Z * ALIGNER_KF_MAX_Z; i++) {
        l[i] = 0.0;
    }
    if (!cholesky(s, mz, l)) {
        return ALIGNER_ERR_NUMERIC;
    }
    /* K = PH S^-1 (row i of K solves S k = row i of PH) */
    for (i = 0; i < n; i++) {
        double *kr = kg + i * ALIGNER_KF_MAX_Z;
        for (j = 0; j < mz; j++) {
            kr[j] = ph[i * ALIGNER_KF_MAX_Z + j];
        }
        chol_solve(l, mz, kr);
    }
    for (i = 0; i < mz; i++) {
        u[i] = innov[i];
    }
    chol_solve(l, mz, u);
    /* white = L^-1 innov (forward substitution) */
    for (i = 0; i < mz; i++) {
        double w = innov[i];
        for (c = 0; c < i; c++) {
            w -= l[i * mz + c] * white[c];
        }
        white[i] = w / l[i * mz + i];
    }
    *nis = 0.0;
    for (i = 0; i < mz; i++) {
        *nis += innov[i] * u[i];
    }
    for (i = 0; i < n; i++) {
        double dx = 0.0;
        for (j = 0; j < mz; j++) {
            dx += kg[i * ALIGNER_KF_MAX_Z + j] * innov[j];
        }
        x[i] += dx;
    }
    /* Joseph form: P = (I - K H) P (I - K H)^T + K R K^T, symmetrised. I - K H differs
     * from I only in H's columns: ikh holds those (row i, column hc[c] at i * N + hc[c]),
     * and the products run over them and the diagonal, in ascending column order (the
     * dense products' sums without their zero terms) */
    for (i = 0; i < n; i++) {
        for (c = 0; c < nh; c++) {
            double kh = 0.0;
            int t;
            j = hc[c];
            for (t = 0; t < mz; t++) {
                kh += kg[i * ALIGNER_KF_MAX_Z + t] * hs[t * N + j];
            }
            ikh[i * N + j] = (i == j ? 1.0 : 0.0) - kh;
        }
        ikh[i * N + i] = in_h[i] ? ikh[i * N + i] : 1.0;
    }
    for (i = 0; i < n; i++) {
        /* the columns of row i of I - K H: H's and i, ascending */
        double *ar = a + i * N;
        int cols[N + 1], nc = 0;
        for (c = 0; c < nh && hc[c] < i; c++) {
            cols[nc++] = hc[c];
        }
        if (!in_h[i]) {
            cols[nc++] = i;
        }
        for (; c < nh; c++) {
            cols[nc++] = hc[c];
        }
        for (j = 0; j < n; j++) {
            ar[j] = 0.0;
        }
        for (c = 0; c < nc; c++) {
            const double e = ikh[i * N + cols[c]];
            const double *pc = p + cols[c] * N;
            for (j = 0; j < n; j++) {
                ar[j] += e * pc[j];
            }
        }
        for (c = 0; c < mz; c++) {
            kgr[i * ALIGNER_KF_MAX_Z + c] = kg[i * ALIGNER_KF_MAX_Z + c] * kf->r_diag[c];
        }
    }
    /* b = a (I - K H)^T + K R K^T row by row: row i of a (I - K H)^T is the sum over c
     * ascending of a_ic times column c of I - K H (H's columns: ikt, its transpose; any
     * other column is e_c: a_ic added to entry c alone), K R K^T's likewise over z */
    for (c = 0; c < nh; c++) {
        for (j = 0; j < n; j++) {
            ikt[c * N + j] = ikh[j * N + hc[c]];
        }
    }
    for (c = 0; c < mz; c++) {
        for (j = 0; j < n; j++) {
            kgt[c * N + j] = kg[j * ALIGNER_KF_MAX_Z + c];
        }
    }
    for (i = 0; i < n; i++) {
        double *br = b + i * N, kr[N];
        const double *ar = a + i * N;
        int t = 0;
        for (j = 0; j < n; j++) {
            br[j] = 0.0;
            kr[j] = 0.0;
        }
        for (c = 0; c < n; c++) {
            if (t < nh && hc[t] == c) {
                const double e = ar[c], *col = ikt + t * N;
                for (j = 0; j < n; j++) {
                    br[j] += e * col[j];
                }
                t++;
            } else {
                br[c] += ar[c] * 1.0;
            }
        }
        for (c = 0; c < mz; c++) {
            const double e = kgr[i * ALIGNER_KF_MAX_Z + c], *col = kgt + c * N;
            for (j = 0; j < n; j++) {
                kr[j] += e * col[j];
            }
        }
        for (j = 0; j < n; j++) {
            br[j] += kr[j];
        }
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j <= i; j++) {
            p[i * N + j] = 0.5 * (b[i * N + j] + b[j * N + i]);
            p[j * N + i] = p[i * N + j];
        }
    }
    return finite_n(x, n) && isfinite(*nis) ? ALIGNER_OK : ALIGNER_ERR_NUMERIC;
}

/* the estimate of epoch k (total biases, mu and axis matrices: fed back plus state) */
static void make_estimate(const aligner_kf_t *kf, long k, double t_s, const double *x, const double *p, double nis,
                          const double *white, aligner_kf_estimate_t *o)
{
    int i;
    o->epoch = k;
    o->t_s = t_s;
    o->nis = nis;
    o->nis_dof = kf->m;
    for (i = 0; i < ALIGNER_KF_MAX_Z; i++) {
        o->innov_white[i] = (white && i < kf->m) ? white[i] : NAN;
    }
    for (i = 0; i < N; i++) {
        o->x[i] = 0.0;
        o->sigma[i] = NAN;
    }
    for (i = 0; i < kf->n; i++) {
        const double pii = p[i * N + i];
        o->x[kf->keep[i]] = kf->d[i] * x[i];
        o->sigma[kf->keep[i]] = kf->d[i] * sqrt(pii > 0.0 ? pii : 0.0);
    }
    for (i = 0; i < 3; i++) {
        o->x[BG_ + i] += kf->corr_g[i];
        o->x[BA_ + i] += kf->corr_a[i];
        o->x[MU_ + i] += kf->corr_mu[i];
    }
    for (i = 0; i < 6; i++) {
        o->x[MA_ + i] += kf->corr_ma[i];
        o->x[MG_ + i] += kf->corr_mg[i];
    }
}

/* ------------------------------------------------------------------ API */

void aligner_kf_config_default(aligner_kf_config_t *cfg)
{
    int i;
    if (!cfg) {
        return;
    }
    cfg->estimate_misalignment = 0;
    cfg->estimate_lever_arm = 0;
    cfg->n_measurements = 2;
    cfg->measurements[0] = ALIGNER_KF_VELOCITY;
    cfg->measurements[1] = ALIGNER_KF_ATTITUDE;
    cfg->measurements[2] = ALIGNER_KF_POSITION;
    cfg->attitude_form = ALIGNER_KF_ROTVEC;
    cfg->imu_samples = ALIGNER_SAMPLES_INSTANT;
    cfg->measurement_stride = 10;
    cfg->feedback_stride = 100;
    cfg->measurement_interval_s = 0.0;
    for (i = 0; i < 3; i++) {
        /* the paper grade at 100 Hz: per-sample std 1e-4 m/s^2 and 1e-7 rad/s over sqrt(100 Hz) */
        cfg->q_psd[ALIGNER_KALMAN_STATE_N_ACC + i] = 1e-10 / 100.0;
        cfg->q_psd[ALIGNER_KALMAN_STATE_N_GYRO + i] = 1e-16 / 100.0;
        cfg->q_psd[ALIGNER_KALMAN_STATE_U_ACC + i] = 0.0;
        cfg->q_psd[ALIGNER_KALMAN_STATE_U_GYRO + i] = 0.0;
        cfg->sigma_bias_acc_mps2[i] = 3e-3;
        cfg->sigma_bias_gyro_radps[i] = 8e-6;
        cfg->sigma_misalignment_rad[i] = 1e-2;
        cfg->sigma_lever_arm_m[i] = 1.0;
        cfg->start_acc_mps2[i] = 0.0;
        cfg->start_gyro_radps[i] = 0.0;
        cfg->start_misalignment_rad[i] = 0.0;
    }
    cfg->sigma_velocity_mps = 1e-5;
    cfg->sigma_attitude_rad = 1e-9;
    cfg->sigma_position_m = 1e-3;
    /* the optional blocks off; their settings KalmanSettings' defaults (sigma 0.03 of each
     * axis-matrix entry; flexure at 2 Hz, damping 0.1, sigma 1 mrad) */
    cfg->estimate_scale_factor = 0;
    cfg->estimate_axis_misalignment = 0;
    cfg->flexure = 0;
    cfg->model_imu = 0;
    for (i = 0; i < 6; i++) {
        cfg->sigma_axis_matrix_acc[i] = 0.03;
        cfg->sigma_axis_matrix_gyro[i] = 0.03;
        cfg->start_axis_matrix_acc[i] = 0.0;
        cfg->start_axis_matrix_gyro[i] = 0.0;
    }
    for (i = 0; i < 3; i++) {
        const double omega = 2.0 * 3.14159265358979323846 * 2.0, zeta = 0.1, sigma = 1e-3;
        cfg->flexure_omega_radps[i] = omega;
        cfg->flexure_zeta[i] = zeta;
        cfg->sigma_flexure_rad[i] = sigma;
        cfg->sigma_flexure_rate_radps[i] = omega * sigma;
        cfg->q_psd[ALIGNER_KALMAN_STATE_U_FLEX + i] = 4.0 * zeta * omega * omega * omega * sigma * sigma;
    }
}

static int positive3(const double a[3])
{
    return isfinite(a[0]) && isfinite(a[1]) && isfinite(a[2]) && a[0] > 0.0 && a[1] > 0.0 && a[2] > 0.0;
}

static int config_ok(const aligner_kf_config_t *c)
{
    int i, j, ok = 1;
    if (c->estimate_misalignment < 0 || c->estimate_misalignment > 1 || c->estimate_lever_arm < 0
        || c->estimate_lever_arm > 1 || c->n_measurements < 1 || c->n_measurements > 3 || c->attitude_form < 0
        || c->attitude_form > 1 || c->imu_samples < 0 || c->imu_samples > 2 || c->measurement_stride < 1
        || c->feedback_stride < 0 || (c->feedback_stride > 0 && c->feedback_stride % c->measurement_stride != 0)
        || !(isfinite(c->measurement_interval_s) && c->measurement_interval_s >= 0.0)) {
        return 0;
    }
    for (i = 0; i < c->n_measurements; i++) {
        ok = ok && c->measurements[i] >= 0 && c->measurements[i] <= 2;
        for (j = 0; j < i; j++) {
            ok = ok && c->measurements[i] != c->measurements[j];
        }
    }
    for (i = 0; i < ALIGNER_KALMAN_STATE_N_NOISE; i++) {
        ok = ok && isfinite(c->q_psd[i]) && c->q_psd[i] >= 0.0;
    }
    ok = ok && isfinite(c->sigma_velocity_mps) && c->sigma_velocity_mps > 0.0 && isfinite(c->sigma_attitude_rad)
         && c->sigma_attitude_rad > 0.0 && isfinite(c->sigma_position_m) && c->sigma_position_m > 0.0;
    ok = ok && positive3(c->sigma_bias_acc_mps2) && positive3(c->sigma_bias_gyro_radps)
         && positive3(c->sigma_misalignment_rad) && positive3(c->sigma_lever_arm_m);
    ok = ok && finite_n(c->start_acc_mps2, 3) && finite_n(c->start_gyro_radps, 3)
         && finite_n(c->start_misalignment_rad, 3);
    for (i = 0; i < 2; i++) {
        const int flag = i == 0 ? c->estimate_scale_factor : c->estimate_axis_misalignment;
        ok = ok && flag >= 0 && flag <= 1;
        if (flag) {   /* the entries this option keeps: the diagonal (i = 0) or the off-diagonal ones */
            ok = ok && positive3(c->sigma_axis_matrix_acc + 3 * i) && positive3(c->sigma_axis_matrix_gyro + 3 * i);
        }
    }
    ok = ok && c->flexure >= 0 && c->flexure <= 1 && c->model_imu >= 0 && c->model_imu <= 1;
    if (c->flexure) {
        ok = ok && positive3(c->sigma_flexure_rad) && positive3(c->sigma_flexure_rate_radps)
             && positive3(c->flexure_omega_radps) && positive3(c->flexure_zeta);
    }
    ok = ok && finite_n(c->start_axis_matrix_acc, 6) && finite_n(c->start_axis_matrix_gyro, 6);
    return ok;
}

/* The noise's structure in the configuration (what propagate skips): per kept state the
 * noise columns of G with a nonzero density (G's nonzero pattern, from the generated G
 * at a generic point: an entry zero there is zero everywhere; the IMU correction only
 * mixes the columns of one sensor), the noisy states (rows with any), and the set the
 * discrete Qd can fill (the dynamic and the noisy states). */
static void noise_structure(aligner_kf_t *kf)
{
    double fj[N * N], gj[N * NW];
    const double rpy[3] = {0.3, 0.2, 0.7}, v[3] = {10.0, -3.0, 1.0}, f[3] = {0.3, -0.2, -9.7};
    const double w[3] = {0.01, 0.02, -0.03}, one[3] = {1.0, 1.0, 1.0};
    int i, l, is_dyn;
    aligner_kalman_jacobians(rpy, v, 0.6, 100.0, f, w, one, one, fj, gj);
    kf->nq = 0;
    kf->nw = 0;
    for (i = 0; i < kf->n; i++) {
        kf->nzc[i] = 0;
        for (l = 0; l < NW; l++) {
            if (gj[kf->keep[i] * NW + l] != 0.0 && kf->cfg.q_psd[l] != 0.0) {
                kf->nz[i * NW + kf->nzc[i]++] = l;
            }
        }
        kf->in_q[i] = kf->nzc[i] > 0;
        if (kf->in_q[i]) {
            kf->noisy[kf->nq++] = i;
        }
        is_dyn = kf->keep[i] < BA_ || kf->keep[i] >= THETA_;
        if (is_dyn || kf->in_q[i]) {
            kf->wset[kf->nw++] = i;
        }
    }
}

/* The model's structure in the configuration (what propagate and update skip): an
 * entry of F or H is structurally nonzero if the generated model gives it a nonzero
 * value at either of two generic points (an entry zero at both is zero everywhere: the
 * entries are products of trigonometric and rational functions of the inputs). With
 * additive states the feedback turns the bias and axis-matrix columns of the eps and dv
 * rows by a 3x3 matrix (propagate), so there a column nonzero in one row of the block
 * is counted in all three. F's rows per dynamic state; Phi's rows from F's (I + F +
 * F^2, plus the flexure's exact 2x2 blocks); H's columns over the measurements kept. */
static void model_structure(aligner_kf_t *kf)
{
    static const double rpy[2][3] = {{0.3, 0.2, 0.7}, {-1.1, 0.45, -2.3}};
    static const double v[2][3] = {{10.0, -3.0, 1.0}, {-7.5, 22.0, -0.4}};
    static const double f[2][3] = {{0.3, -0.2, -9.7}, {-1.2, 0.8, -9.1}};
    static const double w[2][3] = {{0.01, 0.02, -0.03}, {-0.2, 0.07, 0.11}};
    static const double lat[2] = {0.6, -0.9}, h[2] = {100.0, 2500.0};
    static const double om[2][3] = {{1.0, 1.0, 1.0}, {12.0, 9.0, 14.0}}, ze[2][3] = {{1.0, 1.0, 1.0}, {0.1, 0.2, 0.3}};
    double fj[N * N], gj[N * NW], hv[3 * N], ha[3 * N], he[3 * N], hp[3 * N];
    unsigned char fnz[N * N], hnz[N];
    const int n = kf->n, nd = kf->n_dyn;
    int pt, i, j, l, di, part;
    for (i = 0; i < N * N; i++) {
        fnz[i] = 0;
    }
    for (i = 0; i < N; i++) {
        hnz[i] = 0;
    }
    for (pt = 0; pt < 2; pt++) {
        aligner_kalman_jacobians(rpy[pt], v[pt], lat[pt], h[pt], f[pt], w[pt], om[pt], ze[pt], fj, gj);
        for (i = 0; i < N * N; i++) {
            fnz[i] |= fj[i] != 0.0;
        }
        aligner_kalman_measurement_jacobians(rpy[pt], v[pt], lat[pt], h[pt], w[pt], hv, ha, he, hp);
        for (part = 0; part < kf->cfg.n_measurements; part++) {
            const int kind = kf->cfg.measurements[part];
            const double *hf = kind == ALIGNER_KF_VELOCITY ? hv
                               : kind == ALIGNER_KF_POSITION ? hp
                               : kf->cfg.attitude_form == ALIGNER_KF_ROTVEC ? ha : he;
            for (i = 0; i < 3; i++) {
                for (j = 0; j < N; j++) {
                    hnz[j] |= hf[i * N + j] != 0.0;
                }
            }
        }
    }
    if (kf->additive) {
        int s, r, c;
        for (s = 0; s < 2; s++) {
            const int row = s == 0 ? DV_ : EPS_, bias = s == 0 ? BA_ : BG_, mm = s == 0 ? MA_ : MG_;
            for (c = 0; c < 9; c++) {
                const int col = c < 3 ? bias + c : mm + c - 3;
                const int any = fnz[row * N + col] | fnz[(row + 1) * N + col] | fnz[(row + 2) * N + col];
                for (r = 0; r < 3; r++) {
                    fnz[(row + r) * N + col] = (unsigned char)any;
                }
            }
        }
    }
    kf->nh = 0;
    for (j = 0; j < n; j++) {
        if (hnz[kf->keep[j]]) {
            kf->hcols[kf->nh++] = j;
        }
    }
    for (di = 0; di < nd; di++) {
        const int row = kf->keep[kf->dyn[di]];
        kf->fnzc[di] = 0;
        kf->fqc[di] = 0;
        for (j = 0; j < n; j++) {
            if (fnz[row * N + kf->keep[j]]) {
                kf->fnz[di * N + kf->fnzc[di]++] = j;
                if (kf->in_q[j]) {
                    kf->fqz[di * N + kf->fqc[di]++] = j;
                }
            }
        }
    }
    for (di = 0; di < nd; di++) {
        const int row = kf->keep[kf->dyn[di]];
        kf->pnzc[di] = 0;
        for (j = 0; j < n; j++) {
            int on = j == kf->dyn[di] || fnz[row * N + kf->keep[j]];
            for (l = 0; !on && l < nd; l++) {
                const int mid = kf->keep[kf->dyn[l]];
                on = fnz[row * N + mid] && fnz[mid * N + kf->keep[j]];
            }
            if (kf->theta >= 0 && row >= THETA_) {   /* the flexure's exact 2x2 block */
                on = on || j == kf->dyn[di] + (row >= ALIGNER_KALMAN_STATE_THETA_DOT ? -3 : 3);
            }
            if (on) {
                kf->pnz[di * N + kf->pnzc[di]++] = j;
            }
        }
    }
}

int aligner_kf_init(aligner_kf_t *kf, const aligner_kf_config_t *cfg, const aligner_nav_t *master0)
{
    double radii[2];
    int i, b, rc, part;
    if (!kf || !cfg || !master0) {
        return ALIGNER_ERR_ARG;
    }
    if (!config_ok(cfg)) {
        return ALIGNER_ERR_ARG;
    }
    rc = aligner_check_nav(master0);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    kf->cfg = *cfg;
    kf->init = *master0;
    /* prior sigmas: the transfer's initial error is the master's (the measurement sigmas) */
    aligner_earth_radii(master0->lat_rad, radii);
    for (i = 0; i < 3; i++) {
        kf->prior[EPS_ + i] = cfg->sigma_attitude_rad;
        kf->prior[DV_ + i] = cfg->sigma_velocity_mps;
        kf->prior[BA_ + i] = cfg->sigma_bias_acc_mps2[i];
        kf->prior[BG_ + i] = cfg->sigma_bias_gyro_radps[i];
        kf->prior[MU_ + i] = cfg->sigma_misalignment_rad[i];
        kf->prior[LEVER_ + i] = cfg->sigma_lever_arm_m[i];
    }
    kf->prior[DP_] = cfg->sigma_position_m / (radii[0] + master0->h_m);
    kf->prior[DP_ + 1] = cfg->sigma_position_m / ((radii[1] + master0->h_m) * cos(master0->lat_rad));
    kf->prior[DP_ + 2] = cfg->sigma_position_m;
    /* the optional blocks' priors (1 where not kept: never used, but finite) */
    for (i = 0; i < 6; i++) {
        const int on = i < 3 ? cfg->estimate_scale_factor : cfg->estimate_axis_misalignment;
        kf->prior[MA_ + i] = on ? cfg->sigma_axis_matrix_acc[i] : 1.0;
        kf->prior[MG_ + i] = on ? cfg->sigma_axis_matrix_gyro[i] : 1.0;
    }
    for (i = 0; i < 3; i++) {
        kf->prior[THETA_ + i] = cfg->flexure ? cfg->sigma_flexure_rad[i] : 1.0;
        kf->prior[ALIGNER_KALMAN_STATE_THETA_DOT + i] = cfg->flexure ? cfg->sigma_flexure_rate_radps[i] : 1.0;
    }
    /* the configuration's states: its blocks, from the generated layout table */
    kf->config = (cfg->estimate_misalignment ? ALIGNER_KALMAN_STATE_OPT_MISALIGNMENT : 0)
                 | (cfg->estimate_lever_arm ? ALIGNER_KALMAN_STATE_OPT_LEVER_ARM : 0)
                 | (cfg->estimate_scale_factor ? ALIGNER_KALMAN_STATE_OPT_SCALE_FACTOR : 0)
                 | (cfg->estimate_axis_misalignment ? ALIGNER_KALMAN_STATE_OPT_AXIS_MISALIGNMENT : 0)
                 | (cfg->flexure ? ALIGNER_KALMAN_STATE_OPT_FLEXURE : 0);
    kf->additive = cfg->estimate_scale_factor || cfg->estimate_axis_misalignment || cfg->flexure;
    kf->n = aligner_kalman_state_config_n[kf->config];
    for (b = 0; b < ALIGNER_KALMAN_STATE_N_BLOCKS; b++) {
        const int at = aligner_kalman_state_config_offset[kf->config][b];
        for (i = 0; at >= 0 && i < aligner_kalman_state_block_size[b]; i++) {
            kf->keep[at + i] = aligner_kalman_state_block_start[b] + i;
        }
    }
    kf->n_dyn = 0;
    kf->theta = aligner_kalman_state_config_offset[kf->config][ALIGNER_KALMAN_STATE_BLOCK_THETA];
    for (i = 0; i < kf->n; i++) {
        if (kf->keep[i] < BA_ || kf->keep[i] >= THETA_) {
            kf->dyn[kf->n_dyn++] = i;
        }
    }
    for (i = 0; i < kf->n; i++) {
        kf->d[i] = kf->prior[kf->keep[i]];
        kf->x[i] = 0.0;
    }
    noise_structure(kf);
    model_structure(kf);
    kf->m = 3 * cfg->n_measurements;
    for (part = 0; part < cfg->n_measurements; part++) {
        const int kind = cfg->measurements[part];
        const double sg = kind == ALIGNER_KF_VELOCITY ? cfg->sigma_velocity_mps
                          : kind == ALIGNER_KF_ATTITUDE ? cfg->sigma_attitude_rad : cfg->sigma_position_m;
        for (i = 0; i < 3; i++) {
            kf->r_diag[3 * part + i] = sg * sg;
        }
    }
    aligner_copy3(cfg->start_acc_mps2, kf->corr_a);
    aligner_copy3(cfg->start_gyro_radps, kf->corr_g);
    aligner_copy3(cfg->start_misalignment_rad, kf->corr_mu);
    for (i = 0; i < 6; i++) {
        kf->corr_ma[i] = cfg->start_axis_matrix_acc[i];
        kf->corr_mg[i] = cfg->start_axis_matrix_gyro[i];
    }
    correction(kf->additive, kf->corr_mu, kf->corr_ma, kf->corr_mg, kf->rot_mu, kf->a_acc, kf->a_gyro);
    kf->k = 0;
    kf->pending = 0;
    kf->finished = 0;
    kf->sched_count = 0.0;
    kf->n_updates = 0;
    /* the prior as the first estimate (P0 itself is formed at the first step, which
     * brings the rate it needs) */
    kf->out.epoch = 0;
    kf->out.t_s = master0->t_s;
    kf->out.nis = NAN;
    kf->out.nis_dof = kf->m;
    for (i = 0; i < ALIGNER_KF_MAX_Z; i++) {
        kf->out.innov_white[i] = NAN;
    }
    for (i = 0; i < N; i++) {
        kf->out.x[i] = 0.0;
        kf->out.sigma[i] = NAN;
    }
    for (i = 0; i < kf->n; i++) {
        kf->out.sigma[kf->keep[i]] = kf->d[i];
    }
    for (i = 0; i < 3; i++) {
        kf->out.x[BG_ + i] = kf->corr_g[i];
        kf->out.x[BA_ + i] = kf->corr_a[i];
        kf->out.x[MU_ + i] = kf->corr_mu[i];
    }
    for (i = 0; i < 6; i++) {
        kf->out.x[MA_ + i] = kf->corr_ma[i];
        kf->out.x[MG_ + i] = kf->corr_mg[i];
    }
    kf->n_out = 1;
    return ALIGNER_OK;
}

/* the update at epoch k is deferred to the next step (latency note in aligner_kf.h);
 * fb: epoch k is a feedback epoch */
static int defers(const aligner_kf_t *kf, int fb)
{
    return kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV && kf->cfg.estimate_lever_arm && !fb;
}

/* Is the epoch at t_s (the k-th) an update epoch, and a feedback epoch? By index
 * (every measurement_stride-th, feedback every feedback_stride-th) or, with
 * measurement_interval_s > 0, by time: the first epoch at or after each edge
 * t_0 + i interval (floor((t - t_0 + tol) / interval) grows there, tol =
 * ALIGNER_KF_SCHEDULE_TOLERANCE interval; every epoch with measurement_stride 1), feedback at every
 * (feedback_stride / measurement_stride)-th update (aligner.kalman.measurement_epochs,
 * the same arithmetic). *count: the schedule count at t_s (kept by the caller). */
static void schedule(const aligner_kf_t *kf, long k, double t_s, int *meas, int *fb, double *count)
{
    const double iv = kf->cfg.measurement_interval_s;
    if (iv > 0.0) {
        /* stride 1: every epoch (an edge per step would skip the epochs jitter puts early) */
        *count = floor((t_s - kf->init.t_s + ALIGNER_KF_SCHEDULE_TOLERANCE * iv) / iv);
        *meas = kf->cfg.measurement_stride == 1 || *count > kf->sched_count;
        *fb = *meas && kf->cfg.feedback_stride > 0
              && (kf->n_updates + 1) % (kf->cfg.feedback_stride / kf->cfg.measurement_stride) == 0;
    } else {
        *count = 0.0;
        *meas = k % kf->cfg.measurement_stride == 0;
        *fb = kf->cfg.feedback_stride > 0 && k % kf->cfg.feedback_stride == 0;
    }
}

/* The body rate at the update epoch as a point value (aligner.kalman._at_epochs over
 * the INS segment: instant samples themselves, interval means averaged with the
 * neighbour; the last epoch of a segment keeps its own sample). On a non-uniform record
 * (measurement_interval_s > 0) the mean-prev average is weighted by the two cells'
 * widths, c_k = t_k - t_k-1 and c_k+1 (t_prev2, t_k, t_next: epochs k-1, k, k+1), the
 * linear reconstruction's value at t_k; mean-next keeps the plain average (the width of
 * sample k's cell, t_k+1 - t_k, is not known yet when epoch k is updated). */
static void rate_at(const aligner_kf_t *kf, const double w_prev[3], const double w_k[3], const double *w_next,
                    double t_prev2, double t_k, double t_next, double out[3])
{
    int i;
    const int weighted = kf->cfg.measurement_interval_s > 0.0;
    const double ca = t_k - t_prev2, cb = t_next - t_k;
    for (i = 0; i < 3; i++) {
        if (kf->cfg.imu_samples == ALIGNER_SAMPLES_INSTANT) {
            out[i] = w_k[i];
        } else if (kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV) {
            if (!w_next) {
                out[i] = w_k[i];
            } else if (weighted) {
                out[i] = (cb * w_k[i] + ca * w_next[i]) / (ca + cb);
            } else {
                out[i] = 0.5 * (w_k[i] + w_next[i]);
            }
        } else {
            out[i] = 0.5 * (w_prev[i] + w_k[i]);
        }
    }
}

int aligner_kf_step(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master)
{
    return aligner_kf_step_model(kf, imu, master, 0);
}

long aligner_kf_step_many(aligner_kf_t *kf, long n, const aligner_imu_t *imu, const aligner_nav_t *master,
                          long *n_estimates, int *rc)
{
    long i, got = 0;
    int r = ALIGNER_OK;
    if (!kf || !imu || !master || n < 0) {
        r = ALIGNER_ERR_ARG;
        n = 0;
    }
    for (i = 0; i < n; i++) {
        r = aligner_kf_step_model(kf, &imu[i], &master[i], 0);
        if (r < 0) {
            break;
        }
        got += r;
        r = ALIGNER_OK;
    }
    if (n_estimates) {
        *n_estimates = got;
    }
    if (rc) {
        *rc = r;
    }
    return i;
}

int aligner_kf_step_model(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master,
                          const aligner_imu_t *model)
{
    return aligner_kf_step_bridged(kf, imu, master, model, 0);
}

int aligner_kf_step_bridged(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master,
                            const aligner_imu_t *model, int bridged)
{
    double x[N], p[N * N], q[4], v[3], pos[3], w_pt[3], nis = NAN, white[ALIGNER_KF_MAX_Z];
    double corr_a[3], corr_g[3], corr_mu[3], rot_mu[9];
    double corr_ma[6], corr_mg[6], a_acc[9], a_gyro[9];
    aligner_imu_t cur;
    aligner_ins_t ins_new;
    aligner_kf_estimate_t est;
    long k;
    int rc, i, j, n_new = 0, restart = 0, pending = 0, is_meas, is_fb;
    double count, white_scale;
    if (!kf || !imu || !master || (bridged != 0 && bridged != 1)) {
        return ALIGNER_ERR_ARG;
    }
    if (kf->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    k = kf->k;
    rc = aligner_check_pair(imu, master);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    if (kf->cfg.model_imu) {
        if (!model) {
            return ALIGNER_ERR_ARG;
        }
        rc = aligner_check_imu(model);
        if (rc != ALIGNER_OK) {
            return rc;
        }
        if (model->t_s != imu->t_s) {
            return ALIGNER_ERR_TIME;
        }
    }
    if (k == 0) {
        if (imu->t_s != kf->init.t_s) {
            return ALIGNER_ERR_TIME;
        }
        correct(kf, imu, &cur);
        aligner_ins_start(&kf->ins, kf->cfg.imu_samples, &kf->init, &cur);
        kf->master_prev = *master;
        kf->t_prev2 = master->t_s;
        aligner_copy3(cur.f_b_mps2, kf->f_prev);
        aligner_copy3(cur.w_ib_b_radps, kf->w_prev);
        aligner_copy3(imu->w_ib_b_radps, kf->w0_raw);
        if (kf->cfg.model_imu) {
            aligner_copy3(model->f_b_mps2, kf->fm_prev);
            aligner_copy3(model->w_ib_b_radps, kf->wm_prev);
        }
        kf->bridged_prev = bridged;
        kf->k = 1;
        return 0;
    }
    rc = aligner_check_step(aligner_ins_last_time(&kf->ins), imu->t_s);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    for (i = 0; i < kf->n; i++) {
        x[i] = kf->x[i];
    }
    if (k == 1) {
        /* P0: the rate at t_0 as a point value of the raw samples */
        double w0[3];
        for (i = 0; i < 3; i++) {
            w0[i] = kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV ? 0.5 * (kf->w0_raw[i] + imu->w_ib_b_radps[i])
                                                                     : kf->w0_raw[i];
        }
        initial_covariance(kf, w0, p);
    } else {
        for (i = 0; i < kf->n; i++) {
            for (j = 0; j < kf->n; j++) {
                p[i * N + j] = kf->p[i * N + j];
            }
        }
    }
    correct(kf, imu, &cur);
    if (kf->pending) {
        /* the deferred update of epoch k-1: the INS is still there */
        rate_at(kf, kf->w_prev, kf->w_prev, cur.w_ib_b_radps, kf->t_prev2, kf->master_prev.t_s, imu->t_s, w_pt);
        rc = update(kf, &kf->master_prev, kf->ins.q, kf->ins.v, (const double[3]){kf->ins.lat, kf->ins.lon, kf->ins.h},
                    w_pt, x, p, &nis, white);
        if (rc != ALIGNER_OK) {
            return rc;
        }
        make_estimate(kf, k - 1, kf->master_prev.t_s, x, p, nis, white, &est);
        n_new = 1;
    }
    /* propagate the slave INS and the covariance to epoch k */
    aligner_ins_propose(&kf->ins, &cur, q, v, pos);
    rc = aligner_check_ins(q, v, pos);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    /* a step a bridged sample enters (aligner.records.gaps.bridged_step_variance: instant
     * samples the steps either side, mean-prev sample k the step to it, mean-next sample
     * k - 1 the step from it): its white noise ALIGNER_BRIDGED_VARIANCE_FACTOR times */
    white_scale = (kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_PREV ? bridged
                   : kf->cfg.imu_samples == ALIGNER_SAMPLES_MEAN_NEXT ? kf->bridged_prev
                   : (bridged || kf->bridged_prev)) ? ALIGNER_BRIDGED_VARIANCE_FACTOR : 1.0;
    if (kf->cfg.model_imu) {
        propagate(kf, &kf->master_prev, master, kf->f_prev, kf->w_prev, cur.f_b_mps2, cur.w_ib_b_radps, kf->fm_prev,
                  kf->wm_prev, model->f_b_mps2, model->w_ib_b_radps, white_scale, x, p);
    } else {
        propagate(kf, &kf->master_prev, master, kf->f_prev, kf->w_prev, cur.f_b_mps2, cur.w_ib_b_radps, 0, 0, 0, 0,
                  white_scale, x, p);
    }
    schedule(kf, k, imu->t_s, &is_meas, &is_fb, &count);
    if (is_meas) {
        if (defers(kf, is_fb)) {
            pending = 1;
        } else {
            rate_at(kf, kf->w_prev, cur.w_ib_b_radps, 0, 0.0, 0.0, 0.0, w_pt);
            rc = update(kf, master, q, v, pos, w_pt, x, p, &nis, white);
            if (rc != ALIGNER_OK) {
                return rc;
            }
            make_estimate(kf, k, imu->t_s, x, p, nis, white, &est);
            n_new = 1;
        }
    }
    if (!finite_n(x, kf->n)) {
        return ALIGNER_ERR_NUMERIC;
    }
    for (i = 0; i < kf->n; i++) {
        if (!finite_n(p + i * N, kf->n) || !(p[i * N + i] >= 0.0)) {
            return ALIGNER_ERR_NUMERIC;
        }
    }
    aligner_copy3(kf->corr_a, corr_a);
    aligner_copy3(kf->corr_g, corr_g);
    aligner_copy3(kf->corr_mu, corr_mu);
    for (i = 0; i < 6; i++) {
        corr_ma[i] = kf->corr_ma[i];
        corr_mg[i] = kf->corr_mg[i];
    }
    for (i = 0; i < 9; i++) {
        rot_mu[i] = kf->rot_mu[i];
        a_acc[i] = kf->a_acc[i];
        a_gyro[i] = kf->a_gyro[i];
    }
    if (is_fb) {
        /* feedback: correct the IMU by the estimate, restart the INS from its own state
         * minus the estimated errors, reset everything but the lever arm */
        double e[N], q_eps[4], q_new[4], neg[3], tmp[3];
        aligner_nav_t start;
        for (i = 0; i < N; i++) {
            e[i] = 0.0;
        }
        for (i = 0; i < kf->n; i++) {
            e[kf->keep[i]] = kf->d[i] * x[i];
        }
        /* C <- exp(-[eps x]) C, in quaternions (no Euler angles: exact at pitch +-90 deg) */
        for (i = 0; i < 3; i++) {
            neg[i] = -e[EPS_ + i];
        }
        aligner_rotvec_quat(neg, q_eps);
        aligner_quat_mul(q_eps, q, q_new);
        start.t_s = imu->t_s;
        aligner_euler_from_quat(q_new, start.rpy_rad);
        for (i = 0; i < 3; i++) {
            start.v_ned_mps[i] = v[i] - e[DV_ + i];
        }
        start.lat_rad = pos[0] - e[DP_];
        start.lon_rad = pos[1] - e[DP_ + 1];
        start.h_m = pos[2] - e[DP_ + 2];
        if (kf->additive) {
            /* the states are the raw sensor's additive errors b - b_hat, M - M_hat: added */
            for (i = 0; i < 3; i++) {
                corr_g[i] += e[BG_ + i];
                corr_a[i] += e[BA_ + i];
            }
            for (i = 0; i < 6; i++) {
                corr_ma[i] += e[MA_ + i];
                corr_mg[i] += e[MG_ + i];
            }
        } else {
            /* the residual bias of the corrected IMU is C_sb_hat^T (b - b_hat): mapped back */
            mat3t_vec(rot_mu, e + BG_, tmp);
            for (i = 0; i < 3; i++) {
                corr_g[i] += tmp[i];
            }
            mat3t_vec(rot_mu, e + BA_, tmp);
            for (i = 0; i < 3; i++) {
                corr_a[i] += tmp[i];
            }
        }
        for (i = 0; i < 3; i++) {
            corr_mu[i] += e[MU_ + i];
        }
        correction(kf->additive, corr_mu, corr_ma, corr_mg, rot_mu, a_acc, a_gyro);
        /* everything is fed back but the lever arm (nothing in the slave removes it) and
         * the flexure (the mount's state, not an error of the slave INS) */
        for (i = 0; i < kf->n; i++) {
            if (kf->keep[i] < LEVER_ || (kf->keep[i] >= MA_ && kf->keep[i] < THETA_)) {
                x[i] = 0.0;
            }
        }
        /* the sample of epoch k starts the new segment, corrected anew */
        correct_with(corr_a, corr_g, a_acc, a_gyro, imu, &cur);
        rc = aligner_check_nav(&start);
        if (rc != ALIGNER_OK) {
            return ALIGNER_ERR_DIVERGED;
        }
        aligner_ins_start(&ins_new, kf->cfg.imu_samples, &start, &cur);
        aligner_ins_set_attitude(&ins_new, q_new);
        restart = 1;
    }
    /* commit */
    if (restart) {
        kf->ins = ins_new;
    } else {
        aligner_ins_commit(&kf->ins, &cur, q, v, pos);
    }
    for (i = 0; i < kf->n; i++) {
        kf->x[i] = x[i];
        for (j = 0; j < kf->n; j++) {
            kf->p[i * N + j] = p[i * N + j];
        }
    }
    aligner_copy3(corr_a, kf->corr_a);
    aligner_copy3(corr_g, kf->corr_g);
    aligner_copy3(corr_mu, kf->corr_mu);
    for (i = 0; i < 6; i++) {
        kf->corr_ma[i] = corr_ma[i];
        kf->corr_mg[i] = corr_mg[i];
    }
    for (i = 0; i < 9; i++) {
        kf->rot_mu[i] = rot_mu[i];
        kf->a_acc[i] = a_acc[i];
        kf->a_gyro[i] = a_gyro[i];
    }
    if (kf->cfg.model_imu) {
        aligner_copy3(model->f_b_mps2, kf->fm_prev);
        aligner_copy3(model->w_ib_b_radps, kf->wm_prev);
    }
    kf->t_prev2 = kf->master_prev.t_s;
    kf->master_prev = *master;
    aligner_copy3(cur.f_b_mps2, kf->f_prev);
    aligner_copy3(cur.w_ib_b_radps, kf->w_prev);
    kf->bridged_prev = bridged;
    kf->pending = pending;
    kf->sched_count = count;
    kf->n_updates += is_meas;
    kf->k = k + 1;
    if (n_new) {
        kf->out = est;
        kf->n_out++;
    }
    return n_new;
}

int aligner_kf_finish(aligner_kf_t *kf)
{
    double x[N], p[N * N], w_pt[3], nis = NAN, white[ALIGNER_KF_MAX_Z];
    int i, j, rc;
    if (!kf) {
        return ALIGNER_ERR_ARG;
    }
    if (kf->finished) {
        return ALIGNER_ERR_FINISHED;
    }
    if (kf->k < 2) {
        return ALIGNER_ERR_TOO_FEW;
    }
    if (!kf->pending) {
        kf->finished = 1;
        return 0;
    }
    for (i = 0; i < kf->n; i++) {
        x[i] = kf->x[i];
        for (j = 0; j < kf->n; j++) {
            p[i * N + j] = kf->p[i * N + j];
        }
    }
    rate_at(kf, kf->w_prev, kf->w_prev, 0, 0.0, 0.0, 0.0, w_pt);
    rc = update(kf, &kf->master_prev, kf->ins.q, kf->ins.v, (const double[3]){kf->ins.lat, kf->ins.lon, kf->ins.h},
                w_pt, x, p, &nis, white);
    if (rc != ALIGNER_OK) {
        return rc;
    }
    for (i = 0; i < kf->n; i++) {
        kf->x[i] = x[i];
        for (j = 0; j < kf->n; j++) {
            kf->p[i * N + j] = p[i * N + j];
        }
    }
    make_estimate(kf, kf->k - 1, kf->master_prev.t_s, x, p, nis, white, &kf->out);
    kf->n_out++;
    kf->pending = 0;
    kf->finished = 1;
    return 1;
}

int aligner_kf_read(const aligner_kf_t *kf, aligner_kf_estimate_t *est)
{
    if (!kf || !est || kf->n_out < 1) {
        return ALIGNER_ERR_ARG;
    }
    *est = kf->out;
    return ALIGNER_OK;
}

int aligner_kf_covariance(const aligner_kf_t *kf, double p[N * N])
{
    int i, j;
    if (!kf || !p || kf->k < 2) {
        return ALIGNER_ERR_ARG;
    }
    for (i = 0; i < N * N; i++) {
        p[i] = 0.0;
    }
    for (i = 0; i < kf->n; i++) {
        for (j = 0; j < kf->n; j++) {
            p[kf->keep[i] * N + kf->keep[j]] = kf->p[i * N + j] * (kf->d[i] * kf->d[j]);
        }
    }
    return ALIGNER_OK;
}

static void put_row(const aligner_kf_estimate_t *o, long r, double *t_out, double *x_out, double *sigma_out,
                    double *nis_out, double *white_out)
{
    int i;
    t_out[r] = o->t_s;
    nis_out[r] = o->nis;
    if (white_out) {
        for (i = 0; i < ALIGNER_KF_MAX_Z; i++) {
            white_out[r * ALIGNER_KF_MAX_Z + i] = o->innov_white[i];
        }
    }
    for (i = 0; i < N; i++) {
        x_out[r * N + i] = o->x[i];
        sigma_out[r * N + i] = o->sigma[i];
    }
}

int aligner_kf_run(const aligner_kf_config_t *cfg, long n, const double *t_s, const double *imu,
                   const double *model_imu, const double *nav, long max_rows, double *t_out, double *x_out,
                   double *sigma_out, double *nis_out, double *white_out, long *rows, double *p_final,
                   long *bad_epoch)
{
    return aligner_kf_run_bridged(cfg, n, t_s, imu, model_imu, nav, 0, max_rows, t_out, x_out, sigma_out, nis_out,
                                  white_out, rows, p_final, bad_epoch);
}

int aligner_kf_run_bridged(const aligner_kf_config_t *cfg, long n, const double *t_s, const double *imu,
                           const double *model_imu, const double *nav, const unsigned char *bridged, long max_rows,
                           double *t_out, double *x_out, double *sigma_out, double *nis_out, double *white_out,
                           long *rows, double *p_final, long *bad_epoch)
{
    aligner_kf_t kf;
    aligner_kf_estimate_t o = {0};
    aligner_nav_t m;
    aligner_imu_t s, sm;
    long k, r = 0;
    int rc, i;
    if (bad_epoch) {
        *bad_epoch = -1;
    }
    if (rows) {
        *rows = 0;
    }
    if (!cfg || !t_s || !imu || !nav || !t_out || !x_out || !sigma_out || !nis_out || !rows
        || (cfg->model_imu && !model_imu)) {
        return ALIGNER_ERR_ARG;
    }
    if (n < 2 || max_rows < 1) {
        return ALIGNER_ERR_TOO_FEW;
    }
    for (k = 0; k < n; k++) {
        const double *pn = nav + 9 * k, *u = imu + 6 * k;
        m.t_s = t_s[k];
        for (i = 0; i < 3; i++) {
            m.rpy_rad[i] = pn[i];
            m.v_ned_mps[i] = pn[3 + i];
            s.f_b_mps2[i] = u[i];
            s.w_ib_b_radps[i] = u[3 + i];
            if (model_imu) {
                sm.f_b_mps2[i] = model_imu[6 * k + i];
                sm.w_ib_b_radps[i] = model_imu[6 * k + 3 + i];
            }
        }
        sm.t_s = t_s[k];
        m.lat_rad = pn[6];
        m.lon_rad = pn[7];
        m.h_m = pn[8];
        s.t_s = t_s[k];
        if (k == 0) {
            rc = aligner_kf_init(&kf, cfg, &m);
            if (rc == ALIGNER_OK) {
                aligner_kf_read(&kf, &o);
                put_row(&o, r++, t_out, x_out, sigma_out, nis_out, white_out);
            }
        } else {
            rc = ALIGNER_OK;
        }
        if (rc == ALIGNER_OK) {
            rc = aligner_kf_step_bridged(&kf, &s, &m, cfg->model_imu ? &sm : 0, bridged && bridged[k] ? 1 : 0);
        }
        if (rc > 0) {
            if (r >= max_rows) {
                rc = ALIGNER_ERR_TOO_FEW;
            } else {
                aligner_kf_read(&kf, &o);
                put_row(&o, r++, t_out, x_out, sigma_out, nis_out, white_out);
            }
        }
        if (rc < 0) {
            if (bad_epoch) {
                *bad_epoch = k;
            }
            *rows = r;
            return rc;
        }
    }
    rc = aligner_kf_finish(&kf);
    if (rc > 0 && r < max_rows) {
        aligner_kf_read(&kf, &o);
        put_row(&o, r++, t_out, x_out, sigma_out, nis_out, white_out);
    } else if (rc > 0) {
        rc = ALIGNER_ERR_TOO_FEW;
    }
    *rows = r;
    if (rc < 0) {
        if (bad_epoch) {
            *bad_epoch = n - 1;
        }
        return rc;
    }
    if (p_final) {
        aligner_kf_covariance(&kf, p_final);
    }
    return ALIGNER_OK;
}

long aligner_kf_state_size(void)
{
    return (long)sizeof(aligner_kf_t);
}
