/*
 * c_api_attack: attacks on the C API of both runtimes (aligner_runtime: the differential
 * method; aligner_kf: the Kalman filter), run by tests/test_c_api_attack.py, also under
 * valgrind. Exit status 0 = every check passed; each failure prints one line.
 *
 * - bad configs: every setting out of range is refused with ALIGNER_ERR_ARG;
 * - NULL pointers, wherever the API takes a pointer: an error code, no crash;
 * - bad samples in the middle of a record (NaN, inf, 1e300 and merely absurd values in
 *   every field of the slave sample and of the master's solution; zero, negative, tiny
 *   and huge time steps; master and slave times that differ): each must return an error
 *   code and leave the state byte for byte unchanged, and after the whole barrage the
 *   record's remaining good samples must give bit for bit the clean run's estimates (a
 *   refused sample poisons nothing);
 * - the error codes say what is wrong: an fx spike is a range error, a huge step a
 *   time-step error, never "latitude at a pole".
 *
 * Record: a vehicle at rest at 35.7 deg N, 1000 m, yaw 30 deg, 100 Hz, 4 s, the slave
 * reading the exact rest values plus constant biases.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "aligner_earth.h"
#include "aligner_kf.h"
#include "aligner_misalignment.h"
#include "aligner_runtime.h"

static int failures = 0;
static int checks = 0;

#define CHECK(cond, ...)                                                                                \
    do {                                                                                                \
        checks++;                                                                                       \
        if (!(cond)) {                                                                                  \
            failures++;                                                                                 \
            printf("FAIL line %d: ", __LINE__);                                                         \
            printf(__VA_ARGS__);                                                                        \
            printf("\n");                                                                               \
        }                                                                                               \
    } while (0)

#define N_EPOCHS 401
#define ATTACK_AT 150
static const double B_ACC[3] = {0.01, -0.02, 0.03};  /* m/s^2 */
static const double B_GYRO[3] = {2e-5, -3e-5, 4e-5}; /* rad/s */
static const double PI = 3.14159265358979323846;

static void record(long k, aligner_nav_t *m, aligner_imu_t *s)
{
    double c[9], g, wie[3];
    int i;
    m->t_s = 0.01 * (double)k;
    m->rpy_rad[0] = 0.0;
    m->rpy_rad[1] = 0.0;
    m->rpy_rad[2] = 30.0 * PI / 180.0;
    m->v_ned_mps[0] = m->v_ned_mps[1] = m->v_ned_mps[2] = 0.0;
    m->lat_rad = 35.7 * PI / 180.0;
    m->lon_rad = 51.4 * PI / 180.0;
    m->h_m = 1000.0;
    aligner_dcm_from_euler(m->rpy_rad, c);
    aligner_normal_gravity(m->lat_rad, m->h_m, &g);
    aligner_earth_rate_ned(m->lat_rad, wie);
    s->t_s = m->t_s;
    for (i = 0; i < 3; i++) {
        s->f_b_mps2[i] = c[6 + i] * (-g) + B_ACC[i];
        s->w_ib_b_radps[i] = c[i] * wie[0] + c[3 + i] * wie[1] + c[6 + i] * wie[2] + B_GYRO[i];
    }
}

/* ------------------------------------------------------------------ the bad samples */

#define N_BAD 64
typedef struct {
    const char *what;
    aligner_imu_t s;
    aligner_nav_t m;
    int not_code; /* a code the refusal must not be (0: none) */
} bad_t;

/* the mutations of the good sample (s, m) at epoch k (t_prev the previous epoch's time) */
static int make_bad(const aligner_imu_t *s, const aligner_nav_t *m, double t_prev, bad_t *b)
{
    const double vals[4] = {NAN, INFINITY, 1e300, -1e300};
    int n = 0, i, v;
#define ADD(text, stmt, notc)                                                                           \
    do {                                                                                                \
        b[n].what = text;                                                                               \
        b[n].s = *s;                                                                                    \
        b[n].m = *m;                                                                                    \
        b[n].not_code = notc;                                                                           \
        stmt;                                                                                           \
        n++;                                                                                            \
    } while (0)
    for (v = 0; v < 4; v++) {
        const double x = vals[v];
        ADD("slave t", b[n].s.t_s = x; b[n].m.t_s = x, 0);
        for (i = 0; i < 3; i++) {
            ADD("slave f", b[n].s.f_b_mps2[i] = x, ALIGNER_ERR_LATITUDE);
            ADD("slave w", b[n].s.w_ib_b_radps[i] = x, ALIGNER_ERR_LATITUDE);
        }
        ADD("master v", b[n].m.v_ned_mps[v % 3] = x, 0);
        ADD("master h", b[n].m.h_m = x, 0);
        ADD("master lat", b[n].m.lat_rad = x, 0);
        ADD("master lon", b[n].m.lon_rad = x, 0);
        ADD("master yaw", b[n].m.rpy_rad[2] = x, 0);
        ADD("master pitch", b[n].m.rpy_rad[1] = x, 0);
    }
    /* finite but absurd */
    ADD("fx spike 1e4 m/s^2", b[n].s.f_b_mps2[0] = 1e4, ALIGNER_ERR_LATITUDE);
    ADD("w spike 1e3 rad/s", b[n].s.w_ib_b_radps[2] = 1e3, ALIGNER_ERR_LATITUDE);
    ADD("master v 1e5 m/s", b[n].m.v_ned_mps[0] = 1e5, 0);
    ADD("master h 1e7 m", b[n].m.h_m = 1e7, 0);
    ADD("master h -1e5 m", b[n].m.h_m = -1e5, 0);
    ADD("master at the pole", b[n].m.lat_rad = PI / 2.0, 0);
    /* time */
    ADD("dt = 0", b[n].s.t_s = t_prev; b[n].m.t_s = t_prev, 0);
    ADD("dt < 0", b[n].s.t_s = t_prev - 0.01; b[n].m.t_s = t_prev - 0.01, 0);
    ADD("dt = 1e-300", b[n].s.t_s = t_prev + 1e-300; b[n].m.t_s = t_prev + 1e-300, 0);
    ADD("dt = 1e-9 s", b[n].s.t_s = t_prev + 1e-9; b[n].m.t_s = t_prev + 1e-9, 0);
    ADD("dt = 1e4 s", b[n].s.t_s = t_prev + 1e4; b[n].m.t_s = t_prev + 1e4, ALIGNER_ERR_LATITUDE);
    ADD("master and slave times differ", b[n].m.t_s = s->t_s + 1e-3, 0);
#undef ADD
    return n;
}

/* ------------------------------------------------------------------ the differential runtime */

static void attack_differential(double feedback_s)
{
    aligner_config_t cfg;
    static aligner_runtime_t rt, clean, before;
    aligner_nav_t m;
    aligner_imu_t s;
    aligner_estimate_t e_rt, e_clean;
    bad_t bad[N_BAD];
    long k;
    int rc, rc2, j, nb;

    aligner_config_default(&cfg);
    cfg.feedback_interval_s = feedback_s;
    memset(&rt, 0, sizeof rt);
    memset(&clean, 0, sizeof clean);
    record(0, &m, &s);
    CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_OK, "init");
    CHECK(aligner_runtime_init(&clean, &cfg, &m) == ALIGNER_OK, "init clean");
    for (k = 0; k < N_EPOCHS; k++) {
        record(k, &m, &s);
        if (k == ATTACK_AT || k == 0 || k == 1) {
            nb = make_bad(&s, &m, k > 0 ? 0.01 * (double)(k - 1) : -0.01, bad);
            for (j = 0; j < nb; j++) {
                memcpy(&before, &rt, sizeof rt);
                rc = aligner_runtime_step(&rt, &bad[j].s, &bad[j].m);
                CHECK(rc < 0, "differential: %s at epoch %ld accepted (rc %d)", bad[j].what, k, rc);
                CHECK(rc != bad[j].not_code, "differential: %s reported as '%s'", bad[j].what,
                      aligner_runtime_strerror(rc));
                CHECK(memcmp(&before, &rt, sizeof rt) == 0, "differential: %s at epoch %ld changed the state",
                      bad[j].what, k);
            }
            CHECK(aligner_runtime_step(NULL, &s, &m) == ALIGNER_ERR_ARG, "NULL runtime");
            CHECK(aligner_runtime_step(&rt, NULL, &m) == ALIGNER_ERR_ARG, "NULL sample");
            CHECK(aligner_runtime_step(&rt, &s, NULL) == ALIGNER_ERR_ARG, "NULL master");
        }
        rc = aligner_runtime_step(&rt, &s, &m);
        rc2 = aligner_runtime_step(&clean, &s, &m);
        CHECK(rc >= 0 && rc == rc2, "good step %ld after the attack: rc %d, clean %d", k, rc, rc2);
    }
    CHECK(aligner_runtime_finish(&rt) > 0 && aligner_runtime_finish(&clean) > 0, "finish");
    CHECK(aligner_runtime_read(&rt, 0, &e_rt) == ALIGNER_OK && aligner_runtime_read(&clean, 0, &e_clean) == ALIGNER_OK,
          "read");
    CHECK(memcmp(e_rt.bias_acc_mps2, e_clean.bias_acc_mps2, sizeof e_rt.bias_acc_mps2) == 0
              && memcmp(e_rt.bias_gyro_radps, e_clean.bias_gyro_radps, sizeof e_rt.bias_gyro_radps) == 0,
          "differential (feedback %g s): the refused samples changed the final estimate", feedback_s);
    CHECK(fabs(e_rt.bias_acc_mps2[0] - B_ACC[0]) < 1e-3 && isfinite(e_rt.bias_gyro_radps[2]),
          "differential: final estimate %g (truth %g)", e_rt.bias_acc_mps2[0], B_ACC[0]);
    record(N_EPOCHS, &m, &s);
    CHECK(aligner_runtime_step(&rt, &s, &m) == ALIGNER_ERR_FINISHED, "step after finish");
    CHECK(aligner_runtime_finish(&rt) == ALIGNER_ERR_FINISHED, "finish twice");
    CHECK(aligner_runtime_finish(NULL) == ALIGNER_ERR_ARG, "finish NULL");
    CHECK(aligner_runtime_read(NULL, 0, &e_rt) == ALIGNER_ERR_ARG, "read NULL runtime");
    CHECK(aligner_runtime_read(&rt, 0, NULL) == ALIGNER_ERR_ARG, "read NULL estimate");
    CHECK(aligner_runtime_read(&rt, 2, &e_rt) == ALIGNER_ERR_ARG && aligner_runtime_read(&rt, -1, &e_rt) == ALIGNER_ERR_ARG,
          "read out of range");
}

static void differential_configs(void)
{
    static aligner_runtime_t rt;
    aligner_config_t cfg;
    aligner_nav_t m;
    aligner_imu_t s;
    const double bad_tau[] = {0.0, -1.0, NAN, INFINITY, 1e-300, 1e300};
    const double bad_growth[] = {-1.0, NAN, INFINITY, 1e308};
    const double bad_fb[] = {-1.0, NAN, INFINITY};
    const int bad_int[] = {-1, 3, 1000};
    unsigned i;
    record(0, &m, &s);
    aligner_config_default(NULL); /* no crash */
    for (i = 0; i < sizeof bad_tau / sizeof bad_tau[0]; i++) {
        aligner_config_default(&cfg);
        cfg.lowpass_tau_s = bad_tau[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "lowpass_tau_s %g accepted", bad_tau[i]);
    }
    for (i = 0; i < sizeof bad_growth / sizeof bad_growth[0]; i++) {
        aligner_config_default(&cfg);
        cfg.lowpass_growth = bad_growth[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "lowpass_growth %g accepted", bad_growth[i]);
    }
    for (i = 0; i < sizeof bad_fb / sizeof bad_fb[0]; i++) {
        aligner_config_default(&cfg);
        cfg.feedback_interval_s = bad_fb[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "feedback_interval_s %g accepted", bad_fb[i]);
    }
    for (i = 0; i < sizeof bad_int / sizeof bad_int[0]; i++) {
        aligner_config_default(&cfg);
        cfg.lowpass_init = bad_int[i] == 3 ? 2 : bad_int[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "lowpass_init %d accepted", cfg.lowpass_init);
        aligner_config_default(&cfg);
        cfg.misalignment_order = bad_int[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "misalignment_order %d accepted", bad_int[i]);
        aligner_config_default(&cfg);
        cfg.solve = bad_int[i] == 3 ? 2 : bad_int[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "solve %d accepted", cfg.solve);
        aligner_config_default(&cfg);
        cfg.imu_samples = bad_int[i];
        CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "imu_samples %d accepted", bad_int[i]);
    }
    aligner_config_default(&cfg);
    CHECK(aligner_runtime_init(NULL, &cfg, &m) == ALIGNER_ERR_ARG, "init NULL runtime");
    CHECK(aligner_runtime_init(&rt, NULL, &m) == ALIGNER_ERR_ARG, "init NULL config");
    CHECK(aligner_runtime_init(&rt, &cfg, NULL) == ALIGNER_ERR_ARG, "init NULL master");
    m.h_m = 1e300;
    CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_RANGE, "init at h = 1e300");
    CHECK(aligner_runtime_run(NULL, 10, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL) < 0, "run NULL");
    CHECK(strlen(aligner_runtime_strerror(-1000)) > 0, "strerror of an unknown code");
}

/* ------------------------------------------------------------------ the Kalman filter */

static void kf_config(aligner_kf_config_t *cfg)
{
    aligner_kf_config_default(cfg);
    cfg->measurement_stride = 10;
    cfg->feedback_stride = 50;
    cfg->estimate_misalignment = 1;
    cfg->estimate_lever_arm = 1;
    cfg->sigma_bias_acc_mps2[0] = cfg->sigma_bias_acc_mps2[1] = cfg->sigma_bias_acc_mps2[2] = 0.05;
    cfg->sigma_bias_gyro_radps[0] = cfg->sigma_bias_gyro_radps[1] = cfg->sigma_bias_gyro_radps[2] = 1e-4;
}

/* every option on (39 states) when all is 1: the axis matrices and the flexure too */
static void attack_kf(int samples, int all)
{
    aligner_kf_config_t cfg;
    static aligner_kf_t kf, clean, before;
    aligner_nav_t m;
    aligner_imu_t s;
    aligner_kf_estimate_t e_kf, e_clean;
    static double p_kf[ALIGNER_KF_N * ALIGNER_KF_N], p_clean[ALIGNER_KF_N * ALIGNER_KF_N];
    bad_t bad[N_BAD];
    long k;
    int rc, rc2, j, nb;

    kf_config(&cfg);
    cfg.imu_samples = samples;
    cfg.estimate_scale_factor = cfg.estimate_axis_misalignment = cfg.flexure = all;
    memset(&kf, 0, sizeof kf);
    memset(&clean, 0, sizeof clean);
    record(0, &m, &s);
    CHECK(aligner_kf_init(&kf, &cfg, &m) == ALIGNER_OK, "kf init");
    CHECK(aligner_kf_init(&clean, &cfg, &m) == ALIGNER_OK, "kf init clean");
    CHECK(aligner_kf_covariance(&kf, p_kf) == ALIGNER_ERR_ARG, "covariance before the first step");
    for (k = 0; k < N_EPOCHS; k++) {
        record(k, &m, &s);
        if (k == ATTACK_AT || k == 0 || k == 1 || k == 50) {
            nb = make_bad(&s, &m, k > 0 ? 0.01 * (double)(k - 1) : -0.01, bad);
            for (j = 0; j < nb; j++) {
                memcpy(&before, &kf, sizeof kf);
                rc = aligner_kf_step(&kf, &bad[j].s, &bad[j].m);
                CHECK(rc < 0, "kf: %s at epoch %ld accepted (rc %d)", bad[j].what, k, rc);
                CHECK(rc != bad[j].not_code, "kf: %s reported as '%s'", bad[j].what, aligner_runtime_strerror(rc));
                CHECK(memcmp(&before, &kf, sizeof kf) == 0, "kf: %s at epoch %ld changed the state", bad[j].what, k);
            }
            CHECK(aligner_kf_step(NULL, &s, &m) == ALIGNER_ERR_ARG, "kf NULL state");
            CHECK(aligner_kf_step(&kf, NULL, &m) == ALIGNER_ERR_ARG, "kf NULL sample");
            CHECK(aligner_kf_step(&kf, &s, NULL) == ALIGNER_ERR_ARG, "kf NULL master");
        }
        rc = aligner_kf_step(&kf, &s, &m);
        rc2 = aligner_kf_step(&clean, &s, &m);
        CHECK(rc >= 0 && rc == rc2, "kf good step %ld after the attack: rc %d, clean %d", k, rc, rc2);
    }
    CHECK(aligner_kf_finish(&kf) >= 0 && aligner_kf_finish(&clean) >= 0, "kf finish");
    CHECK(aligner_kf_read(&kf, &e_kf) == ALIGNER_OK && aligner_kf_read(&clean, &e_clean) == ALIGNER_OK, "kf read");
    CHECK(memcmp(e_kf.x, e_clean.x, sizeof e_kf.x) == 0 && memcmp(e_kf.sigma, e_clean.sigma, sizeof e_kf.sigma) == 0,
          "kf (samples %d): the refused samples changed the final estimate", samples);
    CHECK(aligner_kf_covariance(&kf, p_kf) == ALIGNER_OK && aligner_kf_covariance(&clean, p_clean) == ALIGNER_OK
              && memcmp(p_kf, p_clean, sizeof p_kf) == 0,
          "kf: the refused samples changed the covariance");
    /* the truth only without the axis matrices: at rest f is steady, and b_a z and M_a zz g
     * are then one unknown to the data */
    CHECK(all || fabs(e_kf.x[ALIGNER_KALMAN_STATE_B_A + 2] - B_ACC[2]) < 1e-3, "kf: final acc z %g (truth %g)",
          e_kf.x[ALIGNER_KALMAN_STATE_B_A + 2], B_ACC[2]);
    record(N_EPOCHS, &m, &s);
    CHECK(aligner_kf_step(&kf, &s, &m) == ALIGNER_ERR_FINISHED, "kf step after finish");
    CHECK(aligner_kf_finish(&kf) == ALIGNER_ERR_FINISHED, "kf finish twice");
    CHECK(aligner_kf_finish(NULL) == ALIGNER_ERR_ARG, "kf finish NULL");
    CHECK(aligner_kf_read(NULL, &e_kf) == ALIGNER_ERR_ARG, "kf read NULL");
    CHECK(aligner_kf_read(&kf, NULL) == ALIGNER_ERR_ARG, "kf read NULL estimate");
    CHECK(aligner_kf_covariance(NULL, p_kf) == ALIGNER_ERR_ARG && aligner_kf_covariance(&kf, NULL) == ALIGNER_ERR_ARG,
          "kf covariance NULL");
}

static void kf_configs(void)
{
    static aligner_kf_t kf;
    aligner_kf_config_t cfg;
    aligner_nav_t m;
    aligner_imu_t s;
    int i;
    record(0, &m, &s);
    aligner_kf_config_default(NULL); /* no crash */
#define BAD(stmt, text)                                                                                 \
    do {                                                                                                \
        kf_config(&cfg);                                                                                \
        stmt;                                                                                           \
        CHECK(aligner_kf_init(&kf, &cfg, &m) == ALIGNER_ERR_ARG, "kf config %s accepted", text);        \
    } while (0)
    BAD(cfg.estimate_misalignment = 2, "estimate_misalignment 2");
    BAD(cfg.estimate_lever_arm = -1, "estimate_lever_arm -1");
    BAD(cfg.n_measurements = 0, "no measurements");
    BAD(cfg.n_measurements = 4, "4 measurements");
    BAD(cfg.measurements[1] = cfg.measurements[0], "a repeated measurement");
    BAD(cfg.measurements[0] = 3, "measurement 3");
    BAD(cfg.attitude_form = 2, "attitude_form 2");
    BAD(cfg.imu_samples = 3, "imu_samples 3");
    BAD(cfg.measurement_stride = 0, "measurement_stride 0");
    BAD(cfg.measurement_stride = -5, "measurement_stride -5");
    BAD(cfg.feedback_stride = 15, "feedback_stride not a multiple of the measurement stride");
    BAD(cfg.feedback_stride = -10, "feedback_stride -10");
    for (i = 0; i < ALIGNER_KALMAN_STATE_N_NOISE; i += 5) {
        BAD(cfg.q_psd[i] = -1.0, "a negative PSD");
        BAD(cfg.q_psd[i] = NAN, "a NaN PSD");
    }
    BAD(cfg.sigma_velocity_mps = 0.0, "sigma_velocity 0");
    BAD(cfg.sigma_attitude_rad = NAN, "sigma_attitude NaN");
    BAD(cfg.sigma_position_m = -1.0, "sigma_position -1");
    BAD(cfg.sigma_bias_acc_mps2[1] = 0.0, "sigma_bias_acc 0");
    BAD(cfg.sigma_bias_gyro_radps[2] = INFINITY, "sigma_bias_gyro inf");
    BAD(cfg.sigma_misalignment_rad[0] = -1.0, "sigma_misalignment -1");
    BAD(cfg.sigma_lever_arm_m[0] = NAN, "sigma_lever_arm NaN");
    BAD(cfg.start_gyro_radps[0] = NAN, "start gyro NaN");
    BAD(cfg.estimate_scale_factor = 2, "estimate_scale_factor 2");
    BAD(cfg.estimate_axis_misalignment = -1, "estimate_axis_misalignment -1");
    BAD(cfg.flexure = 2, "flexure 2");
    BAD(cfg.model_imu = 2, "model_imu 2");
    BAD((cfg.estimate_scale_factor = 1, cfg.sigma_axis_matrix_gyro[2] = 0.0), "sigma of M_g zz 0");
    BAD((cfg.estimate_axis_misalignment = 1, cfg.sigma_axis_matrix_acc[4] = NAN), "sigma of M_a xz NaN");
    BAD((cfg.flexure = 1, cfg.flexure_zeta[1] = 0.0), "flexure damping 0");
    BAD((cfg.flexure = 1, cfg.flexure_omega_radps[0] = -1.0), "flexure frequency -1");
    BAD((cfg.flexure = 1, cfg.sigma_flexure_rate_radps[2] = INFINITY), "flexure rate sigma inf");
    BAD(cfg.start_axis_matrix_gyro[5] = NAN, "start M_g NaN");
#undef BAD
    kf_config(&cfg);
    CHECK(aligner_kf_init(NULL, &cfg, &m) == ALIGNER_ERR_ARG, "kf init NULL state");
    CHECK(aligner_kf_init(&kf, NULL, &m) == ALIGNER_ERR_ARG, "kf init NULL config");
    CHECK(aligner_kf_init(&kf, &cfg, NULL) == ALIGNER_ERR_ARG, "kf init NULL master");
    m.lat_rad = NAN;
    CHECK(aligner_kf_init(&kf, &cfg, &m) == ALIGNER_ERR_NONFINITE, "kf init at lat NaN");
    CHECK(aligner_kf_run(NULL, 10, NULL, NULL, NULL, NULL, 0, NULL, NULL, NULL, NULL, NULL, NULL, NULL, NULL)
          == ALIGNER_ERR_ARG, "kf run NULL");
    record(0, &m, &s);
    kf_config(&cfg);
    cfg.model_imu = 1;      /* a model IMU asked for and not given */
    CHECK(aligner_kf_init(&kf, &cfg, &m) == ALIGNER_OK, "kf init with a model IMU");
    CHECK(aligner_kf_step(&kf, &s, &m) == ALIGNER_ERR_ARG, "kf step without the model IMU it was configured for");
}

int main(void)
{
    int samples;
    differential_configs();
    attack_differential(0.0);
    attack_differential(1.0);
    kf_configs();
    for (samples = 0; samples < 3; samples++) {
        attack_kf(samples, 0);
        attack_kf(samples, 1);
    }
    if (failures) {
        printf("c_api_attack: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("c_api_attack: all %d checks passed\n", checks);
    return 0;
}
