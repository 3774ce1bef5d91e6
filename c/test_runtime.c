/*
 * test_runtime: checks of the streaming API contract of aligner_runtime (run by
 * tests/test_c_runtime.py, also under valgrind). Exit status 0 = all passed; each
 * failure prints one line.
 *
 * Record: a vehicle at rest at 35.7 deg N, 1000 m, yaw 30 deg, 100 Hz, 20 s; the slave
 * IMU reads the exact rest values (f = C^T (0, 0, -g), w = C^T w_ie) plus constant
 * biases, no noise. The runtime must return them: at rest eps and dv grow from the
 * biases alone, and the filter's lag after 20 s (tau = max(0.75, 0.2 t) = 4 s:
 * (t1/t)^(1/g) of the 3.75 s step response) is the largest error, ~ 1e-3 relative.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "aligner_earth.h"
#include "aligner_misalignment.h"
#include "aligner_runtime.h"

static int failures = 0;

#define CHECK(cond, ...)                                                                                \
    do {                                                                                                \
        if (!(cond)) {                                                                                  \
            failures++;                                                                                 \
            printf("FAIL line %d: ", __LINE__);                                                         \
            printf(__VA_ARGS__);                                                                        \
            printf("\n");                                                                               \
        }                                                                                               \
    } while (0)

#define N 2001
static const double B_ACC[3] = {0.01, -0.02, 0.03};   /* m/s^2 */
static const double B_GYRO[3] = {2e-5, -3e-5, 4e-5};  /* rad/s */

static void record(long k, aligner_nav_t *m, aligner_imu_t *s)
{
    double c[9], g, wie[3];
    int i;
    m->t_s = 0.01 * (double)k;
    m->rpy_rad[0] = 0.0;
    m->rpy_rad[1] = 0.0;
    m->rpy_rad[2] = 30.0 * 3.14159265358979323846 / 180.0;
    m->v_ned_mps[0] = m->v_ned_mps[1] = m->v_ned_mps[2] = 0.0;
    m->lat_rad = 35.7 * 3.14159265358979323846 / 180.0;
    m->lon_rad = 51.4 * 3.14159265358979323846 / 180.0;
    m->h_m = 1000.0;
    aligner_dcm_from_euler(m->rpy_rad, c);
    aligner_normal_gravity(m->lat_rad, m->h_m, &g);
    aligner_earth_rate_ned(m->lat_rad, wie);
    s->t_s = m->t_s;
    for (i = 0; i < 3; i++) {
        /* C^T x: column i of C */
        s->f_b_mps2[i] = c[6 + i] * (-g) + B_ACC[i];
        s->w_ib_b_radps[i] = c[i] * wie[0] + c[3 + i] * wie[1] + c[6 + i] * wie[2] + B_GYRO[i];
    }
}

/* aligner_sincos4 against aligner_sincos_fast bit for bit (its SIMD lanes must be the scalar
 * kernel's operations): a grid over [-1000, 1000] (the kernel's range) with steps that are not
 * a fraction of pi, the multiples of pi/2 there and their neighbours, tiny and signed zeros,
 * and a set with one angle beyond the kernel's range and one NaN (the scalar fallback).
 * Returns the number of values that differ. */
static long sincos4_differences(void)
{
    double x[4], s[4], c[4], s1, c1;
    long n, bad = 0;
    int i;
    for (n = 0; n < 400000; n++) {
        for (i = 0; i < 4; i++) {
            const long m = 4 * n + i;
            switch (m % 4) {
            case 0: x[i] = -1000.0 + 0.00125000037 * (double)(m / 4); break;
            case 1: x[i] = (double)(m / 4 % 1273 - 636) * 1.5707963267948966; break;
            case 2: x[i] = nextafter((double)(m / 4 % 1273 - 636) * 1.5707963267948966, m % 8 < 4 ? 1e9 : -1e9); break;
            default: x[i] = (m / 4 % 2 ? -1.0 : 1.0) * ldexp(1.0, -(int)(m / 4 % 1100)); break;
            }
        }
        if (n == 0) {
            x[0] = 0.0;
            x[1] = -0.0;
            x[2] = 1000.0;
            x[3] = -1000.0;
        } else if (n == 1) {
            x[1] = 1e4;
            x[3] = NAN;
        }
        aligner_sincos4(x, s, c);
        for (i = 0; i < 4; i++) {
            aligner_sincos_fast(x[i], &s1, &c1);
            bad += memcmp(&s1, &s[i], sizeof s1) != 0 || memcmp(&c1, &c[i], sizeof c1) != 0;
        }
    }
    return bad;
}

int main(void)
{
    aligner_config_t cfg;
    aligner_runtime_t rt, copy;
    aligner_nav_t m, bad_m;
    aligner_imu_t s, bad_s;
    aligner_estimate_t e, e2;
    long k, expect_epoch = 0;
    int rc, i;

    /* zeroed so that the byte comparison below never reads struct padding uninitialised */
    memset(&rt, 0, sizeof rt);
    memset(&copy, 0, sizeof copy);
    memset(&cfg, 0, sizeof cfg);   /* its tail padding is copied into the state */
    aligner_config_default(&cfg);
    record(0, &m, &s);

    /* settings out of range are refused */
    cfg.lowpass_tau_s = 0.0;
    CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "tau 0 accepted");
    aligner_config_default(&cfg);
    cfg.imu_samples = 3;
    CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_ERR_ARG, "imu_samples 3 accepted");
    aligner_config_default(&cfg);
    CHECK(aligner_runtime_init(NULL, &cfg, &m) == ALIGNER_ERR_ARG, "NULL runtime accepted");
    bad_m = m;
    bad_m.lat_rad = 3.14159265358979323846 / 2.0;
    CHECK(aligner_runtime_init(&rt, &cfg, &bad_m) == ALIGNER_ERR_LATITUDE, "pole accepted");

    CHECK(aligner_runtime_init(&rt, &cfg, &m) == ALIGNER_OK, "init failed");
    CHECK(aligner_runtime_read(&rt, 0, &e) == ALIGNER_ERR_ARG, "read before any estimate");
    CHECK(aligner_runtime_finish(&rt) == ALIGNER_ERR_TOO_FEW, "finish with 0 epochs");

    /* sample 0 must be at the init time */
    bad_s = s;
    bad_s.t_s = 0.005;
    bad_m = m;
    bad_m.t_s = 0.005;
    CHECK(aligner_runtime_step(&rt, &bad_s, &bad_m) == ALIGNER_ERR_TIME, "sample 0 off the init time accepted");

    for (k = 0; k < N; k++) {
        record(k, &m, &s);
        if (k == 100) {
            /* failed steps leave the state unchanged */
            copy = rt;
            bad_s = s;
            bad_s.f_b_mps2[1] = NAN;
            CHECK(aligner_runtime_step(&rt, &bad_s, &m) == ALIGNER_ERR_NONFINITE, "NaN sample accepted");
            bad_m = m;
            bad_m.t_s += 1e-3;
            CHECK(aligner_runtime_step(&rt, &s, &bad_m) == ALIGNER_ERR_TIME, "master/slave time mismatch accepted");
            bad_s = s;
            bad_m = m;
            bad_s.t_s = bad_m.t_s = 0.01 * 98.0;
            CHECK(aligner_runtime_step(&rt, &bad_s, &bad_m) == ALIGNER_ERR_TIME, "time going back accepted");
            bad_m = m;
            bad_m.rpy_rad[2] += 3.1;  /* a master 3.1 rad away: not a small misalignment */
            CHECK(aligner_runtime_step(&rt, &s, &bad_m) == ALIGNER_ERR_DIVERGED, "3.1 rad misalignment accepted");
            {
                const unsigned char *a = (const unsigned char *)&rt, *b = (const unsigned char *)&copy;
                size_t j, diff = 0;
                for (j = 0; j < sizeof rt; j++) {
                    diff += a[j] != b[j];
                }
                CHECK(diff == 0, "a failed step changed %lu bytes of the state", (unsigned long)diff);
            }
        }
        rc = aligner_runtime_step(&rt, &s, &m);
        /* latency: epochs 0 and 1 at step 2, then epoch k-1 at step k */
        CHECK(rc == (k < 2 ? 0 : (k == 2 ? 2 : 1)), "step %ld returned %d", k, rc);
        if (rc == 2) {
            CHECK(aligner_runtime_read(&rt, 1, &e2) == ALIGNER_OK && e2.epoch == 0, "epoch 0 not at back=1");
            expect_epoch = 1;
        }
        if (rc > 0) {
            CHECK(aligner_runtime_read(&rt, 0, &e) == ALIGNER_OK, "read failed");
            CHECK(e.epoch == expect_epoch && e.epoch == k - 1, "step %ld produced epoch %ld", k, e.epoch);
            CHECK(fabs(e.t_s - 0.01 * (double)(k - 1)) < 1e-12, "epoch time %g at step %ld", e.t_s, k);
            expect_epoch++;
        }
    }
    CHECK(aligner_runtime_finish(&rt) == 1, "finish failed");
    CHECK(aligner_runtime_read(&rt, 0, &e) == ALIGNER_OK && e.epoch == N - 1, "last epoch %ld", e.epoch);
    CHECK(aligner_runtime_step(&rt, &s, &m) == ALIGNER_ERR_FINISHED, "step after finish accepted");
    CHECK(aligner_runtime_finish(&rt) == ALIGNER_ERR_FINISHED, "finish twice accepted");
    CHECK(aligner_runtime_read(&rt, 2, &e2) == ALIGNER_ERR_ARG, "read back=2 accepted");

    /* the biases at rest, 20 s: the mean has no lag; 1 % bounds the INS and difference errors */
    for (i = 0; i < 3; i++) {
        CHECK(fabs(e.bias_acc_mps2[i] - B_ACC[i]) < 0.01 * fabs(B_ACC[i]), "acc %d: %.9g vs %.9g", i,
              e.bias_acc_mps2[i], B_ACC[i]);
        CHECK(fabs(e.bias_gyro_radps[i] - B_GYRO[i]) < 0.01 * fabs(B_GYRO[i]), "gyro %d: %.9g vs %.9g", i,
              e.bias_gyro_radps[i], B_GYRO[i]);
        /* the per-epoch solve itself is exact to the INS and difference errors: 1e-4 */
        CHECK(fabs(e.raw_acc_mps2[i] - B_ACC[i]) < 1e-4 * fabs(B_ACC[i]), "raw acc %d: %.12g", i, e.raw_acc_mps2[i]);
        CHECK(fabs(e.raw_gyro_radps[i] - B_GYRO[i]) < 1e-4 * fabs(B_GYRO[i]), "raw gyro %d: %.12g", i,
              e.raw_gyro_radps[i]);
    }
    /* the mean's window: the steps of epochs 2.. (ALIGNER_MEAN_START_EPOCHS = 2 left out), t_end - t_1 */
    CHECK(fabs(e.tau_s - (20.0 - 0.01)) < 1e-9, "tau %.15g", e.tau_s);
    CHECK(aligner_runtime_strerror(-4)[0] != '\0' && aligner_runtime_strerror(12345)[0] == 'u', "strerror");
    /* the master's four sines and cosines in SIMD lanes are the scalar kernel's, bit for bit */
    CHECK(sincos4_differences() == 0, "aligner_sincos4 differs from aligner_sincos_fast in %ld values", sincos4_differences());

    if (failures) {
        printf("%d failure(s)\n", failures);
        return 1;
    }
    printf("test_runtime: all checks passed\n");
    return 0;
}
