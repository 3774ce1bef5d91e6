/*
 * aligner_kf_corr: the Kalman filter's IMU corrections (the running estimate of mu, the
 * biases and the axis matrices applied to each sample) and the flexure's exact
 * discretisation (expm4, Van Loan). C99, <math.h> only, no allocation, no global state.
 */
#include "aligner_kf_internal.h"

/* out = c x (c row-major 3x3) */
static void mat3_vec(const double c[9], const double x[3], double out[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        out[i] = c[3 * i] * x[0] + c[3 * i + 1] * x[1] + c[3 * i + 2] * x[2];
    }
}

/* out = c^T x */
void aligner_kf_mat3t_vec(const double c[9], const double x[3], double out[3])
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
void aligner_kf_mat3_mul(const double a[9], const double b[9], double out[9])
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
void aligner_kf_correction(int additive, const double mu[3], const double ma[6], const double mg[6],
                           double rot_mu[9], double a_acc[9], double a_gyro[9])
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
    aligner_kf_mat3_mul(rot_mu, inv, a_acc);
    inv_identity_plus_sym(mg, inv);
    aligner_kf_mat3_mul(rot_mu, inv, a_gyro);
}

/* the IMU sample corrected: f_c = a_acc (f - corr_a), w_c = a_gyro (w - corr_g) */
void aligner_kf_correct_with(const double corr_a[3], const double corr_g[3], const double a_acc[9],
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

void aligner_kf_correct(const aligner_kf_t *kf, const aligner_imu_t *raw, aligner_imu_t *out)
{
    aligner_kf_correct_with(kf->corr_a, kf->corr_g, kf->a_acc, kf->a_gyro, raw, out);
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
void aligner_kf_flexure_discrete(double omega, double zeta, double q, double dt, double phi[4], double qd[4])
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
