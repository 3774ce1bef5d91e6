/*
 * aligner_runtime: embeddable streaming version of aligner's differential transfer
 * alignment (docs/formulation.md section 4.1; algorithm in c/README.md).
 *
 * A master INS and a slave IMU ride on one vehicle. The runtime integrates the slave
 * IMU from the master's initial state (causal strapdown), forms the misalignment eps
 * (rad, NED) and velocity error dv (m/s, NED) against the master every epoch,
 * differentiates them, solves the six bias equations (generated/c/aligner_bias_solve)
 * and low-pass filters the per-epoch estimates.
 *
 * Frames and units: body b = x forward, y right, z down; n = local-level NED on WGS-84;
 * attitude ZYX Euler (roll, pitch, yaw) rad with C_b^n = Rz(yaw) Ry(pitch) Rx(roll);
 * specific force m/s^2 and angular rate w_ib^b rad/s in body axes; errors slave minus
 * master; biases in the slave's body axes (accelerometer m/s^2, gyro rad/s).
 *
 * Latency: the rate of eps and dv at epoch k is a central difference of epochs k-1,
 * k, k+1 (numpy.gradient's second-order formula, any steps), so the estimate for epoch
 * k is produced by the step that receives sample k+1. The step with sample 2 produces
 * epochs 0 (one-sided second-order difference) and 1; aligner_runtime_finish produces
 * the last epoch (one-sided) when the record ends.
 *
 * Memory: everything lives in aligner_runtime_t (fixed size, caller-owned, no
 * allocation, no global state; one runtime per stream, re-entrant across runtimes).
 * The library uses only <math.h>.
 */
#ifndef ALIGNER_RUNTIME_H
#define ALIGNER_RUNTIME_H

#ifdef __cplusplus
extern "C" {
#endif

#include "aligner_ins.h" /* aligner_nav_t, aligner_imu_t, return codes, sample meanings, limits */

#define ALIGNER_MISALIGNMENT_EXACT 0 /* log map of C_hat C^T */
#define ALIGNER_MISALIGNMENT_FIRST 1 /* first order in the Euler differences */
#define ALIGNER_MISALIGNMENT_SECOND 2 /* the paper's eq. 5, second order */

#define ALIGNER_SOLVE_NONLINEAR 0   /* error equations without small-angle truncation */
#define ALIGNER_SOLVE_LINEAR 1      /* first-order error equations (the paper's) */

#define ALIGNER_LOWPASS_ZERO 0      /* filter starts from y = 0 (the paper's figures) */
#define ALIGNER_LOWPASS_FIRST 1     /* filter starts from the first per-epoch estimate */

#define ALIGNER_FILTER_MEAN 0       /* expanding-window time-weighted mean of the per-epoch estimates,
                                     * from epoch ALIGNER_MEAN_START_EPOCHS on */
#define ALIGNER_MEAN_START_EPOCHS 2 /* epochs left out of the mean: the one-sided difference at the
                                     * start and the causal INS's shortest rate models */
#define ALIGNER_FILTER_LOWPASS 1    /* the paper's first-order low-pass filter (lowpass_*) */

/* Settings (aligner.differential.DifferentialSettings of the same names). */
typedef struct {
    double lowpass_tau_s;   /* time constant, s (> 0); default 0.75 */
    double lowpass_growth;  /* tau_k = max(tau, growth (t_k - t_0)), >= 0; default 0.2 */
    int lowpass_init;       /* ALIGNER_LOWPASS_*; default ZERO */
    int misalignment_order; /* ALIGNER_MISALIGNMENT_*; default EXACT */
    int solve;              /* ALIGNER_SOLVE_*; default NONLINEAR */
    int imu_samples;        /* ALIGNER_SAMPLES_*; default INSTANT */
    double feedback_interval_s; /* > 0: every so many seconds the slave IMU is corrected by the
                                 * running estimate and the slave INS restarts from the master
                                 * (the Python method's feedback_interval_s); 0 = open loop
                                 * (default); at least 3 samples long */
    int filter;             /* ALIGNER_FILTER_*; default MEAN (no lag, at the Cramer-Rao bound) */
    int reserved;           /* 0; keeps the struct free of padding, so copies are defined byte for byte */
} aligner_config_t;

/* The estimate at one epoch. */
typedef struct {
    long epoch;               /* index of the epoch (0 = the init epoch) */
    double t_s;               /* its time, s */
    double bias_acc_mps2[3];  /* filtered accelerometer bias, body, m/s^2 */
    double bias_gyro_radps[3];/* filtered gyro bias, body, rad/s */
    double raw_acc_mps2[3];   /* per-epoch (unfiltered) accelerometer bias, m/s^2 */
    double raw_gyro_radps[3]; /* per-epoch gyro bias, rad/s */
    double eps_rad[3];        /* misalignment, NED, rad (slave vs master) */
    double dv_mps[3];         /* velocity error, NED, m/s (slave minus master) */
    double tau_s;             /* the averaging's memory at this epoch, s: the low-pass time
                               * constant, or the mean's window (0 while still empty) */
} aligner_estimate_t;

/* epochs of history kept: the rate model spans 4 samples */
#define ALIGNER_HISTORY 4

/* One epoch of history (internal; exposed only so that the state has a fixed size). */
typedef struct {
    double t_s;
    double f[3];              /* the slave's specific force of this epoch, corrected by the feedback */
    aligner_nav_t master;     /* the master at this epoch */
    double err[9];            /* errors, slave minus master: eps rad (0..2), dv m/s (3..5), dp (6..8:
                               * dlat rad, dlon rad, dh m), one row so that the rates run as SIMD pairs */
    double sin4[4], cos4[4];  /* of the master's roll, pitch, yaw and latitude, for the bias solve */
    double weight;            /* this epoch's weight in the mean (aligner_runtime_step_weighted) */
    double c_slave[9];        /* the slave INS's C_b^n at this epoch (row-major): the misalignment's,
                               * and the next strapdown step's C_{k-1} */
} aligner_epoch_t;

/* The whole state: caller-owned, fixed size. Treat the fields as private. */
typedef struct {
    aligner_config_t cfg;
    aligner_nav_t init;       /* the master's state the slave INS started from */
    aligner_ins_t ins;        /* the slave INS (restarted at each feedback) */
    /* history: epoch k is hist[k % ALIGNER_HISTORY] */
    aligner_epoch_t hist[ALIGNER_HISTORY];
    long n_epochs;            /* samples received */
    /* feedback */
    long seg_start;           /* epoch where the slave INS last (re)started */
    long next_edge;           /* index i of the next feedback edge t_0 + i * edge_step */
    double edge_step_s;       /* (t_0 + feedback_interval_s) - t_0, as numpy.arange spaces its values */
    double correction[6];     /* (acc m/s^2, gyro rad/s) subtracted from the slave IMU */
    /* filter */
    double y[7];              /* the averaged (acc, gyro) estimates and, y[6], the mean's window so
                               * far (sum of the steps averaged), s */
    long n_out;               /* epochs estimated */
    aligner_estimate_t out[2];/* out[n_out % 2]: the latest two estimates */
    int finished;
} aligner_runtime_t;

/* The default settings (the differential method's defaults). */
void aligner_config_default(aligner_config_t *cfg);

/* Start: the slave INS takes the master's state `master0` (its t_s is the first
 * epoch). Returns ALIGNER_OK or an error code. */
int aligner_runtime_init(aligner_runtime_t *rt, const aligner_config_t *cfg, const aligner_nav_t *master0);

/* One epoch: the slave sample at imu->t_s and the master's solution at the same time
 * (master->t_s must equal imu->t_s; the first call's time must equal the init time).
 * Returns the number of epochs whose estimate this step produced (0, 1 or 2; see the
 * latency note above; with feedback, the step that starts a new segment produces the
 * last epochs of the one before) or a negative error code, and then the state is
 * unchanged: NULL pointers (ARG), non-finite or out-of-range samples (NONFINITE,
 * RANGE), a time not after the previous one or a step outside [MIN_DT, MAX_DT]
 * (TIME, DT), the master at a pole (LATITUDE), a slave INS that left the physical range
 * or the small-misalignment regime (DIVERGED), a non-finite estimate (NUMERIC). */
int aligner_runtime_step(aligner_runtime_t *rt, const aligner_imu_t *imu, const aligner_nav_t *master);

/* aligner_runtime_step with a weight in [0, 1] for this epoch's per-epoch estimate in the
 * mean (filter ALIGNER_FILTER_MEAN: the epoch's step times the weight enters the window;
 * the low-pass filter does not use it); aligner_runtime_step is weight 1. A sample that is
 * not measured but bridged (interpolated across a drop-out or a glitch) enters the
 * per-epoch estimates around it: aligner gives weight 0 to the estimates of the epochs
 * within ALIGNER_BRIDGED_EXCLUDE_EPOCHS of a bridged sample (its Python method's
 * aligner.estimators.differential.bridged_weights), so C and Python average the same
 * epochs. The weight of epoch k is given with sample k, before its estimate is produced
 * (at sample k + 1): a caller decides it from the samples up to k + 2, i.e. with the
 * bridge's flags known two samples ahead. A weight outside [0, 1] is ALIGNER_ERR_RANGE
 * (NaN: ALIGNER_ERR_NONFINITE), and the state is unchanged. */
int aligner_runtime_step_weighted(aligner_runtime_t *rt, const aligner_imu_t *imu, const aligner_nav_t *master,
                                  double weight);

/* the epochs on either side of a bridged sample whose per-epoch estimates it enters
 * (aligner_runtime_step_weighted) */
#define ALIGNER_BRIDGED_EXCLUDE_EPOCHS 2

/* n epochs in one call (bindings: one call per batch of samples instead of one per
 * sample): aligner_runtime_step on imu[i], master[i] for i = 0, 1, ... until one is
 * refused. The estimates the steps produce go to out[*n_out], in epoch order (room for
 * 2 n + 1 of them: a step produces at most 2). Returns the number of epochs stepped (n,
 * or the index of the refused one); *rc (if not NULL) gets ALIGNER_OK, or the refused
 * epoch's code (that epoch changed nothing, as aligner_runtime_step). */
long aligner_runtime_step_many(aligner_runtime_t *rt, long n, const aligner_imu_t *imu, const aligner_nav_t *master,
                               aligner_estimate_t *out, long *n_out, int *rc);

/* End of record: produces the last epoch's estimate (one-sided difference). Returns
 * 1 or a negative error code; no step is accepted afterwards. */
int aligner_runtime_finish(aligner_runtime_t *rt);

/* The estimate `back` epochs before the latest (back = 0: the latest; 1: the one
 * before, which a step producing 2 epochs also produced). Returns ALIGNER_OK, or
 * ALIGNER_ERR_ARG when no such estimate exists (yet). */
int aligner_runtime_read(const aligner_runtime_t *rt, int back, aligner_estimate_t *est);

/* Convenience for whole records (used by the Python binding and the benchmark): runs
 * init, n steps and finish on row-major arrays. t_s[n]; imu[n*6] = (f_b m/s^2, w_ib_b
 * rad/s) per row; nav[n*9] = (roll, pitch, yaw rad, vn, ve, vd m/s, lat, lon rad, h m)
 * per row, at the same epochs. Outputs (any may be NULL): est[n*6] filtered (acc m/s^2,
 * gyro rad/s), raw[n*6] per-epoch, err[n*6] (eps rad, dv m/s), tau[n] s. Returns
 * ALIGNER_OK or an error code; *bad_epoch (if not NULL) gets the failing epoch. */
int aligner_runtime_run(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                        const double *nav, double *est, double *raw, double *err, double *tau,
                        long *bad_epoch);

/* aligner_runtime_run with weight[n] (NULL: all 1) for the epochs' per-epoch estimates in
 * the mean (aligner_runtime_step_weighted). */
int aligner_runtime_run_weighted(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                                 const double *nav, const double *weight, double *est, double *raw, double *err,
                                 double *tau, long *bad_epoch);

/* aligner_runtime_run_weighted with dp[n*3] (NULL: not written) too: the position error of
 * each epoch's slave INS, slave minus master (dlat rad, dlon rad, dh m), as the bias solve
 * takes it (the Kalman filter's noise pass measures the master's position noise from it). */
int aligner_runtime_run_errors(const aligner_config_t *cfg, long n, const double *t_s, const double *imu,
                               const double *nav, const double *weight, double *est, double *raw, double *err,
                               double *dp, double *tau, long *bad_epoch);

/* sizeof(aligner_runtime_t), for callers that allocate the state themselves (bindings). */
long aligner_runtime_state_size(void);

/* A static description of a return code (for every runtime: aligner_runtime, aligner_kf). */
const char *aligner_runtime_strerror(int code);

#ifdef __cplusplus
}
#endif

#endif /* ALIGNER_RUNTIME_H */
