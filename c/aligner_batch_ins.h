/*
 * aligner_batch_ins: the compiled kernels of the batch (4th-order) strapdown,
 * aligner/core/ins.py -- the same algorithm as its numpy path (the module docstring
 * there), the loops over epochs written out instead of vectorised. C99, <math.h> only,
 * no allocation (the caller passes the work buffer), no global state.
 *
 * Quaternions are scalar-last (x, y, z, w), body -> NED, as in ins.py.
 */
#ifndef ALIGNER_BATCH_INS_H
#define ALIGNER_BATCH_INS_H

#ifdef __cplusplus
extern "C" {
#endif

/* block limits of the navigation part's fixed-point iteration (ins.py _BLOCK_EPOCHS) */
#define ALIGNER_BATCH_BLOCK_EPOCHS 512
/* the gravity models, in the order of aligner.core.earth.GRAVITY_MODELS */
#define ALIGNER_GRAVITY_WGS84 0
#define ALIGNER_GRAVITY_SOMIGLIANA_LINEAR 1
#define ALIGNER_GRAVITY_J2 2
/* return codes */
#define ALIGNER_BATCH_OK 0
#define ALIGNER_BATCH_ERR_ARG (-1)
#define ALIGNER_BATCH_ERR_DIVERGED (-4)   /* a block's fixed point did not converge: diag says where */

/* The Gauss-Legendre nodes and weights on [0, 1] the kernels use (ins.py passes its own):
 * gauss[0..4] outer nodes, [5..9] outer weights, [10..13] inner nodes, [14..17] inner weights. */
#define ALIGNER_BATCH_GAUSS 18

/* Body part for instant samples (ins.py _body_increments, imu_samples="instant"): for
 * the n - 1 intervals of t (n >= 2), phi (n-1, 3) the body rotation vector, rad, and
 * u_b (n-1, 5, 3) the body-frame velocity integrand at the outer Gauss nodes, m/s.
 * f, w: (n, 3) row-major. */
int aligner_batch_body_instant(long n, const double *t_s, const double *f_b_mps2, const double *w_ib_b_radps,
                               const double gauss[ALIGNER_BATCH_GAUSS], double *phi_rad, double *u_b_mps);

/* Body part for interval means (imu_samples "mean-prev" / "mean-next"): nodes_s (n+1) the
 * edges of the cells the n samples cover (aligner.core.samples.cell_edges), first_interval
 * the node interval of the first epoch interval (1 for mean-prev, 0 for mean-next); the
 * rest as aligner_batch_body_instant. */
int aligner_batch_body_means(long n, const double *nodes_s, const double *f_b_mps2, const double *w_ib_b_radps,
                             int first_interval, const double gauss[ALIGNER_BATCH_GAUSS], double *phi_rad,
                             double *u_b_mps);

/* Doubles of work buffer aligner_batch_navigate needs for n epochs (its blocks hold at most
 * min(n - 1, ALIGNER_BATCH_BLOCK_EPOCHS) intervals: a short record needs a small buffer). */
long aligner_batch_work_doubles(long n);

/* Navigation part (ins.py _navigate): fill q_att (n, 4), v (n, 3), dpos (n, 3) at epochs
 * 1..n-1 from their rows 0 (set by the caller), the body increments phi (n-1, 3) and
 * u_b (n-1, 5, 3), the start position p0 (lat rad, lon rad, h m) and the gravity model.
 * gauss as above; block_seconds, tol_v_mps, tol_pos_m, max_sweeps: ins.py's block and
 * stopping rule. work: aligner_batch_work_doubles(n) doubles. diag[4] on return: for
 * ALIGNER_BATCH_ERR_DIVERGED the block's first and last epoch and the last sweep's changes
 * (m/s, m); else the largest number of sweeps a block took, and zeros. */
int aligner_batch_navigate(long n, const double *t_s, const double *phi_rad, const double *u_b_mps,
                           const double p0[3], int gravity_model, const double gauss[ALIGNER_BATCH_GAUSS],
                           double block_seconds, double tol_v_mps, double tol_pos_m, int max_sweeps,
                           double *q_att, double *v_ned_mps, double *dpos, double *work, double diag[4]);

/* Doubles of work buffer aligner_batch_integrate_instant needs for n epochs (n >= 2). */
long aligner_batch_integrate_work_doubles(long n);

/* The body part for instant samples then the navigation part in one call, the two calls'
 * results to the bit: aligner_batch_body_instant's phi and u_b in the work buffer
 * (aligner_batch_integrate_work_doubles(n) doubles), then aligner_batch_navigate (its
 * arguments and return codes) by them. */
int aligner_batch_integrate_instant(long n, const double *t_s, const double *f_b_mps2, const double *w_ib_b_radps,
                                    const double p0[3], int gravity_model, const double gauss[ALIGNER_BATCH_GAUSS],
                                    double block_seconds, double tol_v_mps, double tol_pos_m, int max_sweeps,
                                    double *q_att, double *v_ned_mps, double *dpos, double *work, double diag[4]);

#ifdef __cplusplus
}
#endif

#endif
