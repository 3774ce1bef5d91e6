/*
 * aligner_kalman_segments: a run of the Python Kalman filter's one-second feedback
 * segments in one call (aligner/estimators/kalman/segment_runs.py), each segment what
 * aligner.estimators.kalman.filter.run's loop makes of it, in the same order and with the
 * same arithmetic (the same bits): the slave's IMU corrected by the fed-back biases, its
 * batch strapdown (aligner_batch_integrate_instant), the updates' measurements (velocity,
 * rotation-vector attitude), the compiled model steps (aligner_filter_model_steps) and the
 * feedback. Only for what that loop makes so (the caller checks): instant samples, the
 * batch INS, no misalignment state and its rotation the identity, no axis matrices,
 * flexure or lever arm, the propagation per step, no bridged sample. C99, no allocation
 * (the caller passes the work buffer).
 */
#ifndef ALIGNER_KALMAN_SEGMENTS_H
#define ALIGNER_KALMAN_SEGMENTS_H
#ifdef __cplusplus
extern "C" {
#endif

/* the measurement parts, in the order of aligner.core.settings.KalmanSettings.measurement_list */
#define ALIGNER_SEGMENTS_VELOCITY 0
#define ALIGNER_SEGMENTS_ATTITUDE_ROTVEC 1
/* at most this many IMU steps a segment (aligner.estimators.kalman.filter's BLOCK_STEPS:
 * a longer one is formed in blocks, by the Python loop) */
#define ALIGNER_SEGMENTS_MAX_STEPS 2000

/* Doubles of work buffer aligner_kalman_segments needs for segments of at most
 * max_epochs epochs (2 <= max_epochs <= ALIGNER_SEGMENTS_MAX_STEPS + 1) and m measurement
 * rows; 0 for sizes outside those. */
long aligner_kalman_segments_work_doubles(long max_epochs, long m);

/* Segments 0..n_seg-1 of a filter pass, segment i the epochs bounds[i]..bounds[i+1] of the
 * record (n_epochs epochs: t_s, the slave's f_b_mps2, w_ib_b_radps (n_epochs x 3), the
 * update flags meas (n_epochs), the master's attitude nav_rpy_rad and velocity nav_v_ned_mps
 * (n_epochs x 3)), its updates upd[seg_first[i]..seg_first[i+1]-1] (the update epochs of
 * the pass; the rows' indices).
 * The model inputs of the master (aligner.estimators.kalman.model.master_inputs: dt_s,
 * rpy_mid (x 3), v_mid (x 3), lat_mid, h_mid) from step k0 on; the updates' scaled H
 * (m x n each) from update u0 on; the n_parts measurement parts (ALIGNER_SEGMENTS_*;
 * m = 3 n_parts; the attitude's master quaternion formed from nav_rpy_rad as
 * aligner.runtime.streaming.quat_from_euler forms it).
 * The model: the n kept states keep, flexure omega and zeta (3), q_psd, the scales d (n),
 * r_diag (m): aligner_filter_model_steps'. The INS: the gravity model, gauss
 * (ALIGNER_BATCH_GAUSS), block_seconds, tol_v_mps, tol_pos_m, max_sweeps:
 * aligner_batch_integrate_instant's; pole_limit_rad: the largest |latitude| a segment may start
 * at, exclusive (pi / 2 - aligner.core.earth.POLE_MARGIN_RAD, as aligner.core.ins.integrate forms it).
 * feedback: nonzero for the feedback mode (a feedback after every segment that ends
 * before the record's last epoch).
 * The state, read and written: x (n), p (n x n), corr (21: the gyro, acc, misalignment,
 * M_a, M_g corrections of the slave's IMU; the last 15 only carried), q_start (the next
 * segment's initial attitude, w x y z), start (its velocity (3), latitude, longitude,
 * height). The rows of the updates go to x_rows, p_diag_rows (n each), nis_rows,
 * white_rows (m each) at the updates' indices; seg_corr (n_seg x 21): corr during each
 * segment. work: aligner_kalman_segments_work_doubles(the longest segment's epochs, m)
 * doubles, work_doubles their number.
 * Returns the number of segments made (the state is then that after the last of them):
 * n_seg, or fewer where a segment would have the Python loop raise or take another path
 * (a segment too long for work, a start not finite or at a pole, the strapdown not
 * converging, an S not positive definite, a correction not finite): the caller makes
 * that one; -1 for arguments outside the sizes. */
long aligner_kalman_segments(long n_seg, const long *bounds, const long *seg_first, long n_epochs, const double *t_s,
                             const double *f_b_mps2, const double *w_ib_b_radps, const unsigned char *meas,
                             const long *upd, const double *nav_rpy_rad, const double *nav_v_ned_mps, long k0,
                             const double *dt_s,
                             const double *rpy_mid, const double *v_mid, const double *lat_mid, const double *h_mid,
                             long u0, const double *h, long n_parts, const long *parts, long n,
                             const long *keep, const double *flex_omega_radps, const double *flex_zeta,
                             const double *q_psd, const double *d, const double *r_diag, int gravity_model,
                             const double *gauss, double block_seconds, double tol_v_mps, double tol_pos_m,
                             int max_sweeps, double pole_limit_rad, int feedback, double *x, double *p, double *corr,
                             double *q_start, double *start, double *x_rows, double *p_diag_rows, double *nis_rows,
                             double *white_rows, double *seg_corr, double *work, long work_doubles);

#ifdef __cplusplus
}
#endif
#endif
