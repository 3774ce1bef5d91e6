/*
 * aligner_kf_internal: what the Kalman filter's translation units share (aligner_kf.c,
 * aligner_kf_cov.c, aligner_kf_structure.c, aligner_kf_update.c, aligner_kf_corr.c, aligner_kf_run.c); not part of the public API
 * (that is aligner_kf.h), not installed for users, and free to change between versions.
 * Every unit of the filter includes this header first: its GCC pragmas then apply to
 * every function of every unit, as they did when the filter was one file.
 */
#ifndef ALIGNER_KF_INTERNAL_H
#define ALIGNER_KF_INTERNAL_H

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

/* the full state, the noise inputs and the blocks' offsets in it (aligner_kalman_state.h) */
#define N ALIGNER_KF_N
#define NW ALIGNER_KALMAN_STATE_N_NOISE
#define MA_ ALIGNER_KALMAN_STATE_M_A
#define MG_ ALIGNER_KALMAN_STATE_M_G
#define THETA_ ALIGNER_KALMAN_STATE_THETA
#define ND_MAX ALIGNER_KF_DYN_MAX
#define EPS_ ALIGNER_KALMAN_STATE_EPS
#define DV_ ALIGNER_KALMAN_STATE_DV
#define DP_ ALIGNER_KALMAN_STATE_DP
#define BA_ ALIGNER_KALMAN_STATE_B_A
#define BG_ ALIGNER_KALMAN_STATE_B_G
#define MU_ ALIGNER_KALMAN_STATE_MU
#define LEVER_ ALIGNER_KALMAN_STATE_LEVER

/* ------------------------------------------------------------------ aligner_kf.c */

/* all of a[0..n-1] finite */
int aligner_kf_finite_n(const double *a, int n);

/* ------------------------------------------------------------------ aligner_kf_corr.c */

/* out = a b (row-major 3x3) */
void aligner_kf_mat3_mul(const double a[9], const double b[9], double out[9]);
/* out = c^T x (c row-major 3x3) */
void aligner_kf_mat3t_vec(const double c[9], const double x[3], double out[3]);
/* the IMU correction matrices from the running estimate of mu and the axis matrices */
void aligner_kf_correction(int additive, const double mu[3], const double ma[6], const double mg[6],
                           double rot_mu[9], double a_acc[9], double a_gyro[9]);
/* the IMU sample corrected by the given corrections */
void aligner_kf_correct_with(const double corr_a[3], const double corr_g[3], const double a_acc[9],
                             const double a_gyro[9], const aligner_imu_t *raw, aligner_imu_t *out);
/* the IMU sample corrected by the filter's running corrections */
void aligner_kf_correct(const aligner_kf_t *kf, const aligner_imu_t *raw, aligner_imu_t *out);
/* the flexure's exact (Phi, Qd) of one axis over dt */
void aligner_kf_flexure_discrete(double omega, double zeta, double q, double dt, double phi[4], double qd[4]);

/* ------------------------------------------------------------------ aligner_kf_structure.c */

/* the noise's and the model's structure in the configuration (aligner_kf_init) */
void aligner_kf_noise_structure(aligner_kf_t *kf);
void aligner_kf_model_structure(aligner_kf_t *kf);

/* ------------------------------------------------------------------ aligner_kf_cov.c */

/* out[r * ostride + j] = sum over u ascending (from +0.0) of coef[r * cstride + u] src[u][j],
 * r < nr (1 or 3), j < ncol, each entry's sum in that order whatever the blocking */
void aligner_kf_rows_times(int nr, const double *coef, int cstride, int m, const double *const *src, int ncol,
                           double *out, int ostride);
/* P0 (scaled, reduced); w0: the slave's rate at t_0 as a point value; work: its scratch
 * (&kf->work) */
void aligner_kf_initial_covariance(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const double w0[3],
                                   double *p);
/* x <- Phi x, P <- Phi P Phi^T + Qd over [k-1, k] (scaled, reduced): from p_src into
 * p_dst (the same array or another: each entry is written from its own old value;
 * copy_consts 0: p_dst's block of the constant states already is p_src's, as after a step
 * without an update, and is left as it is); work: the propagation's scratch (kf's own, &kf->work: nothing else reads it through kf
 * meanwhile, hence restrict) */
void aligner_kf_propagate(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const aligner_nav_t *m0,
                          const aligner_nav_t *m1, const double f0[3], const double w0[3], const double f1[3],
                          const double w1[3], const double *fm0, const double *wm0, const double *fm1,
                          const double *wm1, double white_scale, int copy_consts, double *x, const double *p_src,
                          double *p_dst);
/* aligner_kf_propagate at the point its F and G are evaluated at (rpy, v, lat, h, the
 * IMU f, w and the model IMU's fm, wm or NULL), over a step of dt. third: Qd with the
 * term F Qc F^T dt^3 / 3 of the exact integral (the per-interval propagation: over an
 * interval the second-order series Qc dt + (F Qc + Qc F^T) dt^2 / 2 is not positive
 * semi-definite where P is tight, e.g. the position driven through the velocity; with the
 * term it is dt (I + F dt / 2) Qc (I + F dt / 2)^T + F Qc F^T dt^3 / 12, a sum of two) */
void aligner_kf_propagate_at(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const double rpy[3],
                             const double v[3], double lat, double h, double dt, const double f[3], const double w[3],
                             const double *fm, const double *wm, double white_scale, int third, int copy_consts,
                             double *x, const double *p_src, double *p_dst);
/* the IMU value over a step [k-1, k] from its samples a0, a1 (ALIGNER_SAMPLES_*) */
void aligner_kf_midpoint_imu(int samples, const double a0[3], const double a1[3], double out[3]);

/* ------------------------------------------------------------------ aligner_kf_interval.c */

/* the covariance propagated once per measurement interval (cfg.propagate_per_update):
 * add the step [k-1, k] (masters m0, m1, the corrected samples, the model IMU's or NULL)
 * to the interval's sums acc */
void aligner_kf_interval_add(const aligner_kf_t *kf, aligner_kf_interval_t *acc, const aligner_nav_t *m0,
                             const aligner_nav_t *m1, const double f0[3], const double w0[3], const double f1[3],
                             const double w1[3], const double *fm0, const double *wm0, const double *fm1,
                             const double *wm1, double white_scale);
/* x, P from the interval's start to m1 (its last master) by one step at the interval's
 * mean point; acc emptied. Nothing when acc holds no step (returns 0, else 1). */
int aligner_kf_interval_propagate(const aligner_kf_t *kf, aligner_kf_work_t *restrict work,
                                  aligner_kf_interval_t *acc, const aligner_nav_t *m1,
                                  double *x, const double *p_src, double *p_dst);

/* ------------------------------------------------------------------ aligner_kf_update.c */

/* the measurement update at master epoch m (Joseph form, on p in place), white[kf->m]
 * the whitened innovation; work: its scratch (&kf->work); ALIGNER_OK or ALIGNER_ERR_NUMERIC */
int aligner_kf_update(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const aligner_nav_t *m,
                      const double q[4], const double v[3], const double pos[3], const double w_pt[3], double *x,
                      double *p, double *nis, double *white);

#endif
