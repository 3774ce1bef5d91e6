/*
 * aligner_midpoints: the master attitude at the step midpoints (aligner_midpoints.h).
 * The numpy path's operations in its order, step by step; the 3x3 products summed from
 * j = 0 to 2 (numpy's matmul may take BLAS's order there: the two agree to a few ulp,
 * tests/test_rotations.py).
 */
#include "aligner_midpoints.h"

#include <math.h>

static const double PI = 3.141592653589793;

/* C_b^n = Rz(yaw) Ry(pitch) Rx(roll), generated/python/misalignment.py's dcm_from_euler */
static void dcm_from_euler(const double *rpy, double c[9])
{
    double x0 = cos(rpy[2]), x1 = cos(rpy[1]), x2 = sin(rpy[2]), x3 = cos(rpy[0]);
    double x4 = sin(rpy[1]), x5 = sin(rpy[0]);
    double x6 = x0 * x5, x7 = x2 * x5, x8 = x0 * x3;
    c[0] = x0 * x1;
    c[1] = -x2 * x3 + x4 * x6;
    c[2] = x4 * x8 + x7;
    c[3] = x1 * x2;
    c[4] = x4 * x7 + x8;
    c[5] = x2 * x3 * x4 - x6;
    c[6] = -x4;
    c[7] = x1 * x5;
    c[8] = x1 * x3;
}

/* out = a^T b (transpose_a) or a b, 3x3 row-major, each sum from 0.0 in j order */
static void mul3(const double a[9], const double b[9], int transpose_a, double out[9])
{
    int i, k, j;
    for (i = 0; i < 3; ++i)
        for (k = 0; k < 3; ++k) {
            double s = 0.0;
            for (j = 0; j < 3; ++j)
                s += (transpose_a ? a[3 * j + i] : a[3 * i + j]) * b[3 * j + k];
            out[3 * i + k] = s;
        }
}

/* rotations.rotvec_from_step_dcm: -1 when cos_t is not > 0 (the general path's case) */
static int rotvec_small(const double c[9], double phi[3])
{
    double v0 = 0.5 * (c[7] - c[5]), v1 = 0.5 * (c[2] - c[6]), v2 = 0.5 * (c[3] - c[1]);
    double cos_t = 0.5 * (c[0] + c[4] + c[8] - 1.0);
    double s = sqrt(v0 * v0 + v1 * v1 + v2 * v2);
    double ratio = s > 0.0 ? atan2(s, cos_t) / s : 1.0;
    if (!(cos_t > 0.0))
        return -1;
    phi[0] = v0 * ratio;
    phi[1] = v1 * ratio;
    phi[2] = v2 * ratio;
    return 0;
}

/* numpy's sinc: sin(pi x) / (pi x), x = 0 taken as 1e-20 */
static double sinc(double x)
{
    double y = PI * (x == 0.0 ? 1.0e-20 : x);
    return sin(y) / y;
}

/* rotations.dcm_from_small_rotvec: I + s K + c K^2 */
static void dcm_from_small_rotvec(const double phi[3], double out[9])
{
    double a = sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]);
    double s = sinc(a / PI), h = sinc(a / (2 * PI)), c = 0.5 * (h * h);
    double k[9] = {0.0, -phi[2], phi[1], phi[2], 0.0, -phi[0], -phi[1], phi[0], 0.0};
    double kk[9];
    int i;
    mul3(k, k, 0, kk);
    for (i = 0; i < 9; ++i)
        out[i] = s * k[i] + c * kk[i];
    out[0] += 1.0;
    out[4] += 1.0;
    out[8] += 1.0;
}

/* numpy's float mod for b > 0: fmod, moved into [0, b) */
static double mod_positive(double a, double b)
{
    double r = fmod(a, b);
    if (r != 0.0) {
        if (r < 0.0)
            r += b;
    } else {
        r = copysign(0.0, b);
    }
    return r;
}

int aligner_attitude_midpoints(long m, const double *t_s, const double *rpy_rad, int yaw_2pi, double *work,
                               double *out_rpy_rad)
{
    long k;
    if (m < 4 || !t_s || !rpy_rad || !work || !out_rpy_rad)
        return ALIGNER_MIDPOINTS_ERR_ARG;
    for (k = 0; k < m; ++k)
        dcm_from_euler(rpy_rad + 3 * k, work + 9 * k);
    for (k = 0; k < m - 1; ++k) {
        long j0 = k - 1 < 0 ? 0 : (k - 1 > m - 4 ? m - 4 : k - 1);
        const double *ck = work + 9 * k;
        double rel[9], phi[4][3], tn[4], w[4], phi_mid[3], r[9], cm[9];
        double z;
        int j, i, l;
        for (j = 0; j < 4; ++j) {
            mul3(ck, work + 9 * (j0 + j), 1, rel);
            if (rotvec_small(rel, phi[j]))
                return ALIGNER_MIDPOINTS_ERR_LARGE;
            tn[j] = t_s[j0 + j] - t_s[k];
        }
        /* samples.lagrange_weights(nodes tn, z): products over the other nodes in order */
        z = 0.5 * (t_s[k] + t_s[k + 1]) - t_s[k];
        for (j = 0; j < 4; ++j) {
            double num = 0.0, den = 0.0;
            int first = 1;
            for (l = 0; l < 4; ++l) {
                if (l == j)
                    continue;
                if (first) {
                    num = z - tn[l];
                    den = tn[j] - tn[l];
                    first = 0;
                } else {
                    num *= z - tn[l];
                    den *= tn[j] - tn[l];
                }
            }
            w[j] = num / den;
        }
        for (i = 0; i < 3; ++i)
            phi_mid[i] = w[0] * phi[0][i] + w[1] * phi[1][i] + w[2] * phi[2][i] + w[3] * phi[3][i];
        dcm_from_small_rotvec(phi_mid, r);
        mul3(ck, r, 0, cm);
        out_rpy_rad[3 * k] = atan2(cm[7], cm[8]);
        out_rpy_rad[3 * k + 1] = atan2(-cm[6], hypot(cm[7], cm[8]));
        out_rpy_rad[3 * k + 2] = atan2(cm[3], cm[0]);
        if (yaw_2pi)
            out_rpy_rad[3 * k + 2] = mod_positive(out_rpy_rad[3 * k + 2], 2 * PI);
    }
    return ALIGNER_MIDPOINTS_OK;
}
