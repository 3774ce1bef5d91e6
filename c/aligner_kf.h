/*
 * aligner_kf: the error-state Kalman filter of transfer alignment as an embeddable C99
 * runtime (aligner/kalman.py's filter with ins="streaming", statement for statement;
 * c/README.md). Every configuration of the one state the Python filter runs: the
 * navigation errors and the two biases (15), plus the mounting misalignment mu, the lever
 * arm, the axis matrices' diagonals (scale factors) and off-diagonal entries, the flexure
 * (up to 39; layout and every configuration's offsets: generated/c/aligner_kalman_state.h,
 * derived in derive/kalman.py). The model is the generated code (aligner_kalman.h: F, G,
 * H); this file is the driver: the slave INS (aligner_ins.h, the streaming strapdown),
 * the discretisation (derive/kalman.py's second-order series, the flexure blocks exactly),
 * the covariance propagation, velocity / attitude / position matching every
 * measurement_stride IMU epochs (or by time: measurement_interval_s) with a Joseph-form
 * update, and the feedback. Each step is propagated with its own dt (t_k - t_k-1).
 *
 * Frames and units as aligner_ins.h; errors slave minus master; biases in the slave's
 * body axes (accelerometer m/s^2, gyro rad/s).
 *
 * Per IMU epoch k (step): propagate the slave INS and the covariance from k-1 to k
 * (F, G at the step's midpoint: master halfway, IMU at the midpoint, as
 * aligner.kalman.discrete_model); at a measurement epoch (k a multiple of
 * measurement_stride) the update; at a feedback epoch (a multiple of feedback_stride)
 * the estimate is fed back: the slave IMU is corrected (f = C_sb_hat^T (f_s - b_a_hat),
 * w likewise; with the axis matrices or the flexure also by (I + M_hat)^-1, and the bias
 * and axis-matrix states are then the raw sensor's additive errors, as in
 * aligner/kalman.py), the slave INS restarts from its own state minus the estimated
 * errors and the error, bias and axis-matrix states are reset (mu, the lever arm and the
 * flexure stay states: mu's linearisation point, start_misalignment_rad, is the pass's).
 *
 * Latency: the update at epoch k is made by the step that receives sample k, except
 * with mean-prev samples and the lever arm estimated: its H needs the body rate at t_k,
 * the mean of samples k and k+1, so that update is made by the step that receives
 * sample k+1 (and by aligner_kf_finish for the last epoch).
 *
 * Memory: everything lives in aligner_kf_t (fixed size, caller-owned, no allocation,
 * no global state); a step uses about 90 KB of stack (the 39 x 39 matrices). The
 * library uses only <math.h>.
 */
#ifndef ALIGNER_KF_H
#define ALIGNER_KF_H

#include "aligner_ins.h"
#include "aligner_kalman_state.h"

#ifdef __cplusplus
extern "C" {
#endif

#define ALIGNER_KF_N ALIGNER_KALMAN_STATE_N /* the full state (39) */

/* Measurements (the order of cfg.measurements is the order of z). */
#define ALIGNER_KF_VELOCITY 0 /* v_slave - v_master, m/s NED */
#define ALIGNER_KF_ATTITUDE 1 /* eps (rotvec form) or the wrapped Euler differences, rad */
#define ALIGNER_KF_POSITION 2 /* ((R_N+h) dL, (R_E+h) cos L dlon, -dh), m NED */
#define ALIGNER_KF_MAX_Z 9

#define ALIGNER_KF_ROTVEC 0 /* attitude z = vee(log(C_slave C_master^T)) */
#define ALIGNER_KF_EULER 1  /* attitude z = rpy_slave - rpy_master, wrapped (singular at pitch +-90 deg) */

/* Settings (aligner.kalman.KalmanSettings; the Python binding derives the integers and
 * the noise from them and the record). */
typedef struct {
    int estimate_misalignment;   /* 0 | 1: add mu (3 states) */
    int estimate_lever_arm;      /* 0 | 1: add the lever arm (3 states) */
    int n_measurements;          /* 1..3 */
    int measurements[3];         /* ALIGNER_KF_VELOCITY | ATTITUDE | POSITION, distinct */
    int attitude_form;           /* ALIGNER_KF_ROTVEC | ALIGNER_KF_EULER */
    int imu_samples;             /* ALIGNER_SAMPLES_* */
    long measurement_stride;     /* IMU epochs between updates, >= 1 */
    long feedback_stride;        /* IMU epochs between feedbacks, a multiple of measurement_stride;
                                  * 0 = feedforward (no feedback) */
    double q_psd[ALIGNER_KALMAN_STATE_N_NOISE]; /* PSD of w (layout aligner_kalman_state.h): VRW^2
                                  * m^2/s^3, ARW^2 rad^2/s, acc / gyro bias random walk^2 */
    double sigma_velocity_mps;   /* measurement noise and initial error, > 0 */
    double sigma_attitude_rad;
    double sigma_position_m;
    double sigma_bias_acc_mps2[3];     /* prior sigma, > 0 */
    double sigma_bias_gyro_radps[3];
    double sigma_misalignment_rad[3];
    double sigma_lever_arm_m[3];
    double start_acc_mps2[3];          /* the IMU correction at the start (a relinearisation */
    double start_gyro_radps[3];        /* pass starts at the previous pass's estimate); 0 */
    double start_misalignment_rad[3];
    double measurement_interval_s;     /* 0: updates by index (measurement_stride); > 0: by time, s:
                                        * an update at the first epoch at or after each edge
                                        * t_0 + i measurement_interval_s (within
                                        * ALIGNER_KF_SCHEDULE_TOLERANCE of it), a feedback at every
                                        * (feedback_stride / measurement_stride)-th update (a
                                        * non-uniform record: jitter, bridged drop-outs) */
    /* the optional blocks beyond mu and the lever arm (aligner_kalman_state.h OPTIONS) */
    int estimate_scale_factor;         /* 0 | 1: M_a's and M_g's diagonals (6 states) */
    int estimate_axis_misalignment;    /* 0 | 1: their off-diagonal entries xy, xz, yz (6 states) */
    int flexure;                       /* 0 | 1: theta, theta' per body axis (6 states, 2nd-order Gauss-Markov;
                                        * its driver's PSD is q_psd[ALIGNER_KALMAN_STATE_U_FLEX..]) */
    int model_imu;                     /* 0 | 1: the axis matrices' and the flexure's columns of F from a model
                                        * IMU given with every sample (aligner_kf_step_model: the master's own
                                        * IMU, aligner.kalman.model_signal), else from the corrected slave's */
    double sigma_axis_matrix_acc[6];   /* prior sigma of M_a's entries, xx yy zz xy xz yz (> 0 where kept) */
    double sigma_axis_matrix_gyro[6];  /* of M_g's */
    double sigma_flexure_rad[3];       /* prior sigma of theta, rad (> 0 with the flexure) */
    double sigma_flexure_rate_radps[3]; /* of theta', rad/s */
    double flexure_omega_radps[3];     /* natural frequency per body axis, rad/s (> 0 with the flexure) */
    double flexure_zeta[3];            /* damping ratio per body axis (> 0 with the flexure) */
    double start_axis_matrix_acc[6];   /* the IMU correction's M_a, M_g at the start (a relinearisation */
    double start_axis_matrix_gyro[6];  /* pass starts at the previous pass's estimate); 0 */
    long propagate_per_update;         /* (a long: no padding bytes in the struct, which callers may memcmp)
                                        * 0 (default): P (and x) propagated every IMU step;
                                        * 1: once per measurement interval, by one step of the interval's
                                        * length with F, G at its mean point (the masters' midpoint, the
                                        * time-weighted mean of the steps' IMU values and white-noise
                                        * scales): fewer operations, another discrete model (its accuracy:
                                        * benchmarks/c_kalman_interval.py); not with the flexure, whose
                                        * time scale is shorter than an interval (ALIGNER_ERR_ARG) */
    long prior_at_zero;                /* 0 (default): the prior of the biases, mu and the axis matrices is
                                        * centred at the start correction (start_*: a filter started from an
                                        * earlier estimate taken as its prior), the states starting at 0;
                                        * 1: centred at zero, the states starting at minus the start
                                        * correction, so that only the linearisation point moves (a
                                        * relinearisation pass: the prior keeps its mean in the directions
                                        * the record does not determine) */
} aligner_kf_config_t;

/* an epoch counts as at an update edge within this fraction of measurement_interval_s */
#define ALIGNER_KF_SCHEDULE_TOLERANCE 1e-6

/* The estimate at one measurement epoch (or the prior, epoch 0). */
typedef struct {
    long epoch;                  /* IMU epoch (0 = the init epoch) */
    double t_s;                  /* its time, s */
    double x[ALIGNER_KF_N];      /* full layout: errors of the current INS segment; b_a, b_g, mu, M_a,
                                  * M_g the total (fed back plus state); lever arm, flexure; 0 if not
                                  * estimated */
    double sigma[ALIGNER_KF_N];  /* one-sigma (sqrt of the diagonal of P); NaN if not estimated */
    double nis;                  /* normalised innovation squared of the update (NaN for the prior) */
    long nis_dof;                /* its degrees of freedom (the size of z; a long: no padding) */
    double innov_white[ALIGNER_KF_MAX_Z]; /* the whitened innovation L^-1 (z - H x), S = L L^T (lower
                                  * Cholesky): its squares sum to nis; NaN for the prior and past nis_dof */
} aligner_kf_estimate_t;

/* The sums of a measurement interval's steps (propagate_per_update; treat as private). */
typedef struct {
    long n;                      /* steps in the interval so far (0: empty) */
    aligner_nav_t m0;            /* the master at the interval's start */
    double t_s;                  /* its length so far, s */
    double f_dt[3], w_dt[3], fm_dt[3], wm_dt[3]; /* the steps' IMU values (midpoints) times their dt */
    double white_dt;             /* the steps' white-noise scales times their dt */
    double f[3], w[3], fm[3], wm[3], white; /* the last step's own (an interval of one step is that step) */
} aligner_kf_interval_t;

/* The scratch of one step's covariance propagation, of one update, of the first step's
 * initial covariance and of aligner_kf_init's structure finding (private; one at a time,
 * so a union): kept in
 * aligner_kf_t, so that a step's stack holds only small locals (c/README.md, "Stack use").
 * Sized for the full state whatever the configuration, as the stack arrays were. */
#define ALIGNER_KF_DYN_MAX (ALIGNER_KALMAN_STATE_B_A + ALIGNER_KALMAN_STATE_THETA_SIZE + \
                            ALIGNER_KALMAN_STATE_THETA_DOT_SIZE) /* dynamic states at most */
typedef struct {
    double fj[ALIGNER_KF_N * ALIGNER_KF_N], gj[ALIGNER_KF_N * ALIGNER_KALMAN_STATE_N_NOISE];
    double cols[ALIGNER_KF_N * (ALIGNER_KF_N - ALIGNER_KALMAN_STATE_M_A)];
    double fs[ALIGNER_KF_DYN_MAX * ALIGNER_KF_N], fdt[ALIGNER_KF_DYN_MAX * ALIGNER_KF_N];
    double qc[ALIGNER_KF_N * ALIGNER_KF_N], q_psd[ALIGNER_KALMAN_STATE_N_NOISE];
    double qd[ALIGNER_KF_N * (ALIGNER_KF_N + 1) / 2], a[ALIGNER_KF_DYN_MAX * ALIGNER_KF_N];
    double b[ALIGNER_KF_DYN_MAX * ALIGNER_KF_N], bat[ALIGNER_KF_DYN_MAX * ALIGNER_KF_DYN_MAX];
    double fq[ALIGNER_KF_DYN_MAX * ALIGNER_KF_N], xn[ALIGNER_KF_DYN_MAX];
} aligner_kf_propagate_work_t;
typedef struct {
    double hv[3 * ALIGNER_KF_N], ha[3 * ALIGNER_KF_N], he[3 * ALIGNER_KF_N], hp[3 * ALIGNER_KF_N];
    double hs[ALIGNER_KF_MAX_Z * ALIGNER_KF_N], ph[ALIGNER_KF_N * ALIGNER_KF_MAX_Z];
    double kt[ALIGNER_KF_MAX_Z * ALIGNER_KF_N], kg[ALIGNER_KF_N * ALIGNER_KF_MAX_Z];
    double kgrt[ALIGNER_KF_MAX_Z * ALIGNER_KF_N], hst[ALIGNER_KF_N * ALIGNER_KF_MAX_Z];
    double ikt[ALIGNER_KF_N * ALIGNER_KF_N], a[ALIGNER_KF_N * ALIGNER_KF_N], at[ALIGNER_KF_N * ALIGNER_KF_N];
    double krt[ALIGNER_KF_N * ALIGNER_KF_N], cfg[ALIGNER_KF_N * (ALIGNER_KF_N + 3)];
    const double *src[ALIGNER_KF_N + 3];
    int colg[ALIGNER_KF_N * (ALIGNER_KF_N + 3)], ncg[ALIGNER_KF_N];
} aligner_kf_update_work_t;
typedef struct {
    double a[ALIGNER_KF_N * ALIGNER_KF_N], pf[ALIGNER_KF_N * ALIGNER_KF_N];
    double hv[3 * ALIGNER_KF_N], ha[3 * ALIGNER_KF_N], he[3 * ALIGNER_KF_N], hp[3 * ALIGNER_KF_N];
} aligner_kf_initial_work_t;
typedef struct {
    double fj[ALIGNER_KF_N * ALIGNER_KF_N], gj[ALIGNER_KF_N * ALIGNER_KALMAN_STATE_N_NOISE];
    double hv[3 * ALIGNER_KF_N], ha[3 * ALIGNER_KF_N], he[3 * ALIGNER_KF_N], hp[3 * ALIGNER_KF_N];
    unsigned char fnz[ALIGNER_KF_N * ALIGNER_KF_N], hnz[ALIGNER_KF_N];
    unsigned char share[ALIGNER_KF_N * ALIGNER_KF_N], fqs[ALIGNER_KF_N * ALIGNER_KF_N];
    unsigned char fon[ALIGNER_KF_N * ALIGNER_KF_N];
} aligner_kf_structure_work_t;
typedef union {
    aligner_kf_propagate_work_t propagate;
    aligner_kf_update_work_t update;
    aligner_kf_initial_work_t initial;
    aligner_kf_structure_work_t structure;
} aligner_kf_work_t;

/* The whole state: caller-owned, fixed size (aligner_kf_state_size()). Treat the fields as private. */
typedef struct {
    aligner_kf_config_t cfg;
    int config;                  /* the configuration: the mask of ALIGNER_KALMAN_STATE_OPT_* kept */
    int additive;                /* the axis matrices or the flexure: additive bias / M states (aligner_kf.c) */
    int n;                       /* states kept */
    int keep[ALIGNER_KF_N];      /* their indices in the full layout */
    int n_dyn;                   /* states whose F rows are not zero (eps, dv, dp, the flexure) */
    int dyn[ALIGNER_KF_N];       /* their indices in the reduced state */
    int theta;                   /* the reduced index of theta_x (theta' at theta + 3), or -1 */
    int nq, nw;                  /* noisy states (rows G diag(q) drives), states Qd can fill */
    int noisy[ALIGNER_KF_N], in_q[ALIGNER_KF_N], wset[ALIGNER_KF_N]; /* reduced indices; in_q: 0 | 1 */
    int nzc[ALIGNER_KF_N];       /* per reduced state: its noise columns with a density, */
    int nz[ALIGNER_KF_N * ALIGNER_KALMAN_STATE_N_NOISE]; /* listed in nz[i * N_NOISE ..] */
    /* the model's structural zeros in the configuration (aligner_kf_init, from the generated
     * F and H at generic points: what propagate and update skip), reduced indices, ascending */
    int fnzc[ALIGNER_KF_N];      /* per dynamic state (dyn order): its F row's nonzero columns, */
    int fnz[ALIGNER_KF_N * ALIGNER_KF_N]; /* listed in fnz[di * N ..] */
    int fqc[ALIGNER_KF_N];       /* per dynamic state: the noisy states among them, */
    int fqz[ALIGNER_KF_N * ALIGNER_KF_N]; /* in fqz[di * N ..] */
    int pnzc[ALIGNER_KF_N];      /* per dynamic state: the nonzero columns of its row of Phi */
    int pnz[ALIGNER_KF_N * ALIGNER_KF_N]; /* (I + F dt + (F dt)^2 / 2), in pnz[di * N ..]; a group's union */
    int dgrp[ALIGNER_KF_N];      /* per dynamic state: 3 if it starts a group of three rows of one
                                  * structure (pnz: the rows' union), 0 inside one, else 1 */
    int nh;                      /* the states the measurements' H has columns for, */
    int hcols[ALIGNER_KF_N];     /* listed */
    /* the propagation's sparse form (aligner_kf_model_structure): Phi = I + A, A nonzero on
     * the dynamic rows over pnz; Qc = G diag(q) G^T as a sum over the noise inputs */
    int dyn_of[ALIGNER_KF_N];    /* per reduced state: its index in dyn, or -1 (a constant) */
    int n_const;                 /* the constant states (not dyn), */
    int consts[ALIGNER_KF_N];    /* ascending */
    int gnc[ALIGNER_KALMAN_STATE_N_NOISE]; /* per noise input: the states it drives (G's nonzeros */
    int gn[ALIGNER_KALMAN_STATE_N_NOISE * ALIGNER_KF_N]; /* with a density), in gn[l * N ..] */
    int qnc[ALIGNER_KF_N];       /* per noisy state: the noisy states Qc couples it to, */
    int qn[ALIGNER_KF_N * ALIGNER_KF_N]; /* ascending, in qn[i * N ..] */
    int nqd;                     /* the entries (r, c), r >= c, of Qd's lower triangle that can be
                                  * nonzero: qd[3 u], qd[3 u + 1], and qd[3 u + 2] the terms there (1:
                                  * Qc, 2: (F Qc)_rc, 4: (F Qc)_cr, 8: (F Qc F^T)_rc) */
    int nqd3;                    /* with those only (F Qc F^T)_rc fills after them (propagate_per_update) */
    int qd[3 * ALIGNER_KF_N * (ALIGNER_KF_N + 1) / 2];
    int flex_a[12];              /* the flexure's 2x2 blocks: their entries' places in A (row */
    int flex_q[9];               /* di * N + place in pnz) and in the Qd list, per axis */
    double fsc[ALIGNER_KF_N * ALIGNER_KF_N]; /* per F nonzero (fnz): d[j] / d[i] (D^-1 F D) */
    double d[ALIGNER_KF_N];      /* scaling x = d * x_s (the prior sigmas) */
    double prior[ALIGNER_KF_N];  /* prior sigma, full layout */
    int m;                       /* size of z */
    double r_diag[ALIGNER_KF_MAX_Z];
    aligner_nav_t init;
    aligner_ins_t ins;
    double x[ALIGNER_KF_N];      /* scaled state, reduced */
    double p[2][ALIGNER_KF_N * ALIGNER_KF_N]; /* scaled covariance, reduced, row stride ALIGNER_KF_N: */
    int p_cur;                   /* p[p_cur] is the state's, a step works in the other and swaps */
    int p_cc_same;               /* 1: the other buffer's block of the constant states (their rows
                                  * and columns) is the state's, as after a step without an
                                  * update: a propagation into it need not copy that block */
    double corr_a[3], corr_g[3], corr_mu[3], corr_ma[6], corr_mg[6]; /* the IMU correction */
    double rot_mu[9];            /* C_sb_hat^T */
    double a_acc[9], a_gyro[9];  /* f_c = a_acc (f - corr_a), w_c = a_gyro (w - corr_g) */
    aligner_nav_t master_prev;   /* the master at epoch k-1 */
    double f_prev[3], w_prev[3]; /* the corrected sample at k-1 */
    double fm_prev[3], wm_prev[3]; /* the model IMU's sample at k-1 (model_imu) */
    double w0_raw[3];            /* the raw rate of sample 0 (initial covariance) */
    long k;                      /* epochs received */
    int pending;                 /* the update of epoch k-1 is still to be made (latency note) */
    aligner_kf_estimate_t out;   /* the latest estimate */
    long n_out;                  /* estimates produced (the prior included) */
    int finished;
    double sched_count;          /* the time schedule's count at epoch k-1 */
    double t_prev2;              /* the time of epoch k-2 (cell widths of a deferred update) */
    long n_updates;              /* update epochs so far */
    long bridged_prev;           /* sample k-1 was bridged (aligner_kf_step_bridged) */
    aligner_kf_interval_t acc;   /* the steps not yet propagated (propagate_per_update) */
    aligner_kf_work_t work;      /* a step's scratch (propagation, update): no state between calls */
} aligner_kf_t;

/* Defaults (KalmanSettings' with the paper grade's noise at 100 Hz, 10 Hz updates,
 * velocity + attitude, feedback every 10 updates, 15 states). */
void aligner_kf_config_default(aligner_kf_config_t *cfg);

/* Start at the master's state master0 (its t_s is epoch 0). ALIGNER_OK or an error code. */
int aligner_kf_init(aligner_kf_t *kf, const aligner_kf_config_t *cfg, const aligner_nav_t *master0);

/* One IMU epoch: the slave sample and the master's solution at the same t_s (the first
 * call at the init time). Returns the number of estimates produced (0 or 1; read them
 * with aligner_kf_read) or a negative error code, and then the state is unchanged: NULL
 * pointers (ARG), non-finite or out-of-range samples (NONFINITE, RANGE), a time not
 * after the previous one, a zero or negative step (TIME) or one outside [MIN_DT, MAX_DT]
 * (DT), the master at a pole (LATITUDE), a slave INS out of range (DIVERGED), a
 * non-finite or indefinite update (NUMERIC). */
int aligner_kf_step(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master);

/* n epochs in one call (bindings): aligner_kf_step on imu[i], master[i] for i = 0, 1,
 * ... until one is refused. Returns the number of epochs stepped (n, or the index of the
 * refused one); *n_estimates (if not NULL) gets how many estimates they produced (the
 * latest: aligner_kf_read); *rc (if not NULL) ALIGNER_OK or the refused epoch's code
 * (that epoch changed nothing, as aligner_kf_step). */
long aligner_kf_step_many(aligner_kf_t *kf, long n, const aligner_imu_t *imu, const aligner_nav_t *master,
                          long *n_estimates, int *rc);

/* aligner_kf_step with the model IMU's sample at the same t_s (cfg.model_imu: the
 * master's own IMU, body axes, the slave's sample meaning; NULL when cfg.model_imu is 0,
 * and aligner_kf_step is this with NULL). ALIGNER_ERR_ARG when cfg.model_imu and
 * model is NULL; the model sample is checked like the slave's. */
int aligner_kf_step_model(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master,
                          const aligner_imu_t *model);

/* the noise variance of a bridged sample over a measured one's (aligner.records.gaps.
 * BRIDGED_VARIANCE_FACTOR: linear interpolation across one missing sample) */
#define ALIGNER_BRIDGED_VARIANCE_FACTOR 1.5

/* aligner_kf_step_model with the sample's bridged flag (0: measured; 1: not measured but
 * bridged, interpolated across a drop-out or a glitch: ImuData.bridged in aligner). A
 * step a bridged sample enters (instant samples: the steps on either side of it;
 * mean-prev sample k: the step from k - 1 to k; mean-next sample k: the step from k to
 * k + 1) is propagated with the white noises' densities (VRW, ARW) times
 * ALIGNER_BRIDGED_VARIANCE_FACTOR, as the Python filter does
 * (aligner.estimators.kalman.filter.bridged_psd); aligner_kf_step_model is bridged = 0.
 * A flag other than 0 or 1 is ALIGNER_ERR_ARG. */
int aligner_kf_step_bridged(aligner_kf_t *kf, const aligner_imu_t *imu, const aligner_nav_t *master,
                            const aligner_imu_t *model, int bridged);

/* End of record: makes a pending update (latency note). Returns 0 or 1 (estimates
 * produced) or an error code; no step is accepted afterwards. */
int aligner_kf_finish(aligner_kf_t *kf);

/* The latest estimate. ALIGNER_OK or ALIGNER_ERR_ARG. */
int aligner_kf_read(const aligner_kf_t *kf, aligner_kf_estimate_t *est);

/* The covariance P (physical units, full layout, row-major 39 x 39; zero rows and
 * columns for states not estimated). ALIGNER_OK or ALIGNER_ERR_ARG. */
int aligner_kf_covariance(const aligner_kf_t *kf, double p[ALIGNER_KF_N * ALIGNER_KF_N]);

/* sizeof(aligner_kf_t), for callers that allocate the state themselves (bindings). */
long aligner_kf_state_size(void);

/* Whole records (the Python binding and the benchmark): init, n steps, finish on
 * row-major arrays t_s[n], imu[n*6] (f m/s^2, w rad/s), model_imu[n*6] (the model IMU,
 * cfg.model_imu; else NULL), nav[n*9] (roll, pitch, yaw rad, vn, ve, vd m/s, lat, lon rad,
 * h m). Writes up to max_rows estimates (the prior first): t_out[rows],
 * x_out[rows*ALIGNER_KF_N], sigma_out[rows*ALIGNER_KF_N], nis_out[rows],
 * white_out[rows*ALIGNER_KF_MAX_Z] (may be NULL: the rows' innov_white), *rows;
 * p_final[ALIGNER_KF_N*ALIGNER_KF_N] (may be NULL) the final covariance. Returns
 * ALIGNER_OK or an error code (*bad_epoch, if not NULL, the failing epoch;
 * ALIGNER_ERR_TOO_FEW when max_rows is too small). */
int aligner_kf_run(const aligner_kf_config_t *cfg, long n, const double *t_s, const double *imu,
                   const double *model_imu, const double *nav, long max_rows, double *t_out, double *x_out,
                   double *sigma_out, double *nis_out, double *white_out, long *rows, double *p_final,
                   long *bad_epoch);

/* aligner_kf_run with bridged[n] (NULL: none), each sample's flag as aligner_kf_step_bridged
 * takes it (nonzero: bridged). */
int aligner_kf_run_bridged(const aligner_kf_config_t *cfg, long n, const double *t_s, const double *imu,
                           const double *model_imu, const double *nav, const unsigned char *bridged, long max_rows,
                           double *t_out, double *x_out, double *sigma_out, double *nis_out, double *white_out,
                           long *rows, double *p_final, long *bad_epoch);

#ifdef __cplusplus
}
#endif

#endif /* ALIGNER_KF_H */
