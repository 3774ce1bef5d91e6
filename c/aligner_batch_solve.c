/* The differential method's generated per-epoch functions over arrays: see aligner_batch_solve.h. */
#include "aligner_batch_solve.h"

#include "aligner_bias_solve.h"
#include "aligner_misalignment.h"

int aligner_batch_bias_solve_nonlinear(long n, const double *rpy_master_rad, const double *v_ned_mps,
                                       const double *lat_rad, const double *h_m, const double *f_b_mps2,
                                       const double *eps_rad, const double *dv_mps, const double *dp,
                                       const double *eps_dot_radps, const double *dv_dot_mps2,
                                       double *b_acc_mps2, double *b_gyro_radps)
{
    long i;
    if (n < 0) return -1;
    for (i = 0; i < n; i++) {
        const long k = 3 * i;
        aligner_bias_solve_nonlinear(rpy_master_rad + k, v_ned_mps + k, lat_rad[i], h_m[i], f_b_mps2 + k,
                                     eps_rad + k, dv_mps + k, dp + k, eps_dot_radps + k, dv_dot_mps2 + k,
                                     b_acc_mps2 + k, b_gyro_radps + k);
    }
    return 0;
}

int aligner_batch_misalignment_exact(long n, const double *master_rpy_rad, const double *slave_rpy_rad,
                                     double *eps_rad)
{
    long i;
    if (n < 0) return -1;
    for (i = 0; i < n; i++) aligner_misalignment_exact(master_rpy_rad + 3 * i, slave_rpy_rad + 3 * i, eps_rad + 3 * i);
    return 0;
}
