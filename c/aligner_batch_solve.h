/* The differential method's generated per-epoch functions run over arrays (aligner/core/
 * generated_kernels.py builds this file with generated/c's aligner_bias_solve.c and
 * aligner_misalignment.c; the generated numpy functions stand in when it cannot be built):
 * the nonlinear six-equation bias solve and the exact misalignment, one call per record
 * instead of numpy's dozens of temporaries per expression. The generated C and the
 * generated Python print the same expressions in the same order, so the two paths agree
 * to the bit wherever numpy's sin, cos, tan and sqrt are the C library's (checked by
 * tests/test_generated_kernels.py). Row-major arrays of n rows; no allocation. */
#ifndef ALIGNER_BATCH_SOLVE_H
#define ALIGNER_BATCH_SOLVE_H

/* aligner_bias_solve_nonlinear at each of the n epochs: rpy_master_rad, v_ned_mps, f_b_mps2,
 * eps_rad, dv_mps, dp, eps_dot_radps, dv_dot_mps2 and the outputs b_acc_mps2, b_gyro_radps
 * (n, 3); lat_rad, h_m (n). Returns 0, or -1 for n < 0 (nothing written). */
int aligner_batch_bias_solve_nonlinear(long n, const double *rpy_master_rad, const double *v_ned_mps,
                                       const double *lat_rad, const double *h_m, const double *f_b_mps2,
                                       const double *eps_rad, const double *dv_mps, const double *dp,
                                       const double *eps_dot_radps, const double *dv_dot_mps2,
                                       double *b_acc_mps2, double *b_gyro_radps);

/* aligner_misalignment_exact at each of the n epochs: master_rpy_rad, slave_rpy_rad and
 * eps_rad (n, 3), rad. Returns 0, or -1 for n < 0 (nothing written). */
int aligner_batch_misalignment_exact(long n, const double *master_rpy_rad, const double *slave_rpy_rad,
                                     double *eps_rad);

#endif
