/* The Python Kalman filter's per-step arithmetic in one call: covariance propagation by
 * given Phi, Qd and Joseph-form updates by given H, z, and the series that makes Phi, Qd
 * from F, G (aligner/estimators/kalman/steps.py; the numpy code they replace is
 * aligner.estimators.kalman.steps.numpy_steps and aligner.estimators.kalman.model.series_discretise). */
#ifndef ALIGNER_FILTER_STEPS_H
#define ALIGNER_FILTER_STEPS_H

/* the largest state and measurement (aligner.generated.kalman_state: 39 states; three
 * measurements of three rows) */
#define ALIGNER_FILTER_STEPS_MAX_STATE 39
#define ALIGNER_FILTER_STEPS_MAX_Z 9

/* For each step j = 0 .. n_steps-1: x <- Phi_j x, P <- Phi_j P Phi_j^T + Qd_j (Phi_j, Qd_j
 * the ns x ns row-major blocks phi + j ns ns, qd + j ns ns); then, when update[j] is
 * nonzero, the next of the updates u = 0, 1, ...: H_u (m x ns at h + u m ns), z_u (m at
 * z + u m), innovation z_u - H_u x, S = H P H^T + diag(r_diag) (symmetrised), its
 * Cholesky factor L, the whitened innovation w = L^-1 (z_u - H_u x), K^T = L^-T L^-1 H P,
 * x <- x + (L^-1 H P)^T w, P <- (I - K H) P (I - K H)^T + K diag(r) K^T (symmetrised).
 * Written per update u: x_rows[u ns ..] the state after it, p_diag_rows[u ns ..] the
 * diagonal of P after it, nis_rows[u] = w^T w, white_rows[u m ..] = w.
 * x (ns) and p (ns x ns, row-major) are updated in place.
 * Returns the number of updates made, or -1 for sizes outside 1..MAX (nothing done), or
 * -2 when an S is not positive definite (a Cholesky pivot not > 0, NaN included): x, p
 * and the rows are then as far as the steps before went. No allocation. */
long aligner_filter_steps(long ns, long m, long n_steps, const double *phi, const double *qd,
                          const unsigned char *update, const double *h, const double *z, const double *r_diag,
                          double *x, double *p, double *x_rows, double *p_diag_rows, double *nis_rows,
                          double *white_rows);

/* Phi, Qd (each n_steps blocks of n x n, row-major) of F (n_steps blocks n x n), G
 * (n_steps blocks n x w), held over steps dt_s (n_steps), w white inputs of PSD q_psd (w):
 * aligner.estimators.kalman.model.series_discretise's series, Phi = I + F dt + (F dt)^2 / 2,
 * Qd = (F Qc + (F Qc)^T) dt^2 / 2 + Qc dt with Qc = G diag(q) G^T, in its order of
 * operations, each sum over the nonzero terms only, in ascending order; where third is
 * not NULL and third[s] nonzero, step s's Qd with + ((F Qc) F^T) dt^3 / 3 after (the
 * one step of a measurement interval's length, settings.propagation "update").
 * Returns 0, or -1 for n or w outside 1..MAX_STATE or n_steps < 0 (nothing written). */
long aligner_filter_series(long n, long w, long n_steps, const double *f, const double *g, const double *q_psd,
                           const double *dt_s, const unsigned char *third, double *phi, double *qd);

/* Phi, Qd (n_steps blocks of n x n) of the generated model (aligner_kalman_jacobians,
 * generated/c/aligner_kalman.c) at each step's midpoint, rpy_rad, v_ned_mps, f_b_mps2,
 * w_ib_b_radps (n_steps x 3), lat_rad, h_m (n_steps), flexure omega and zeta (3), over the
 * kept states keep (n indices into the 39-state layout): F[keep][keep], G[keep] discretised
 * as aligner_filter_series does (aligner.estimators.kalman.model.discrete_model without the
 * model IMU's columns and the IMU correction; the flexure's exact blocks are the caller's),
 * third as aligner_filter_series'.
 * Returns 0, or -1 for n outside 1..MAX_STATE, a keep outside the layout or n_steps < 0. */
long aligner_filter_model(long n, const long *keep, long n_steps, const double *rpy_rad, const double *v_ned_mps,
                          const double *lat_rad, const double *h_m, const double *f_b_mps2,
                          const double *w_ib_b_radps, const double *flex_omega_radps, const double *flex_zeta,
                          const double *q_psd, const double *dt_s, const unsigned char *third, double *phi,
                          double *qd);

/* aligner_filter_model's Phi, Qd of each step, scaled as the filter scales its state
 * (x = D x_s, D = diag(d), d (n) nonzero: Phi_s = D^-1 Phi D formed as (Phi_ij (1 / d_i)) d_j,
 * Qd_s = D^-1 Qd D^-1 as Qd_ij / (d_i d_j)), then aligner_filter_steps' propagation and
 * updates by them, one step at a time (no Phi, Qd arrays): the two calls' results to the
 * bit. Returns as aligner_filter_steps (-1 also for a keep outside the layout). */
long aligner_filter_model_steps(long n, const long *keep, long n_steps, const double *rpy_rad,
                                const double *v_ned_mps, const double *lat_rad, const double *h_m,
                                const double *f_b_mps2, const double *w_ib_b_radps, const double *flex_omega_radps,
                                const double *flex_zeta, const double *q_psd, const double *dt_s,
                                const unsigned char *third, const double *d,
                                long m, const unsigned char *update, const double *h, const double *z,
                                const double *r_diag, double *x, double *p, double *x_rows, double *p_diag_rows,
                                double *nis_rows, double *white_rows);

#endif
