/*
 * bench_runtime: timing harness for aligner_runtime (benchmarks/c_runtime_bench.py) and
 * for the Kalman filter aligner_kf (benchmarks/c_kalman_bench.py).
 *
 *   bench_runtime MASTER.csv SLAVE.csv [MIN_EPOCHS] [--imu-samples S] [--kalman STATES]
 *                 [--stride K] [--feedback-stride F] [--per-update]
 *
 * --kalman 15|18|21|33|39 times the Kalman filter (18: with the misalignment, 21: and the
 * lever arm, 33: and the axis matrices M_a, M_g, 39: and the flexure; the axis matrices'
 * and the flexure's columns from the slave's own corrected samples, no model IMU) with
 * updates every K epochs (default 10: 10 Hz at 100 Hz) and feedback every F (default 100);
 * --per-update: its covariance propagated once per measurement interval (propagate_per_update).
 *
 * Loads both files (same epochs) into memory, then streams the record through init,
 * one step per epoch, finish and a read of each estimate, again and again until at
 * least MIN_EPOCHS (default 1000000) epochs have been stepped. Only that loop is timed,
 * by the thread's CPU clock (CLOCK_THREAD_CPUTIME_ID: time on a core, not counting
 * time the scheduler gave to other processes) and by the wall clock (CLOCK_MONOTONIC).
 * Prints one line: epochs=.. repeats=.. seconds=.. ns_per_epoch=.. (CPU) wall_seconds=..
 * wall_ns_per_epoch=.. checksum=.. (a sum of estimates, so the work cannot be
 * optimised away) parse_ns_per_epoch=.. parse_checksum=.. (the CPU time of the C library's strtod over every
 * number of the two files after their header lines, the files already in memory, per
 * epoch of the record: the least a program reading the record from these CSV files pays
 * for its numbers, with no check of names, units or order).
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "aligner_kf.h"
#include "aligner_runtime.h"
#include "csv_io.h"

static int load(const char *path, const char *const *names, const char *const *deg, int ncol, double **out, long *n)
{
    csv_reader_t r;
    long cap = 1024, k = 0;
    double *a;
    int rc;
    if (csv_open(&r, path, names, deg, ncol) != 0) {
        return -1;
    }
    a = malloc(sizeof(double) * (size_t)(cap * ncol));
    while (a && (rc = csv_next(&r, a + k * ncol)) == 1) {
        if (++k == cap) {
            double *b;
            cap *= 2;
            b = realloc(a, sizeof(double) * (size_t)(cap * ncol));
            if (!b) {
                free(a);
                a = NULL;
                break;
            }
            a = b;
        }
    }
    csv_close(&r);
    if (!a || rc < 0) {
        free(a);
        fprintf(stderr, "bench_runtime: cannot read %s\n", path);
        return -1;
    }
    *out = a;
    *n = k;
    return 0;
}

/* CPU seconds of strtod over every comma- or newline-separated field of `path` after its
 * first line (the file read into memory first, not timed); *sum collects the numbers so
 * the pass cannot be optimised away. -1.0 when the file cannot be read. */
static double strtod_pass(const char *path, double *sum)
{
    FILE *f = fopen(path, "rb");
    long size;
    char *buf, *p;
    struct timespec t0, t1;
    if (!f || fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        if (f) {
            fclose(f);
        }
        return -1.0;
    }
    buf = malloc((size_t)size + 1);
    if (!buf || fread(buf, 1, (size_t)size, f) != (size_t)size) {
        free(buf);
        fclose(f);
        return -1.0;
    }
    fclose(f);
    buf[size] = '\0';
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
    p = strchr(buf, '\n');
    while (p && *p) {
        char *end;
        if (*p == '\n' || *p == ',' || *p == '\r') {
            p++;
            continue;
        }
        *sum += strtod(p, &end);
        p = end == p ? p + 1 : end;
    }
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
    free(buf);
    return (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
}

int main(int argc, char **argv)
{
    double *m = NULL, *s = NULL, checksum = 0.0, secs, wall, parse_m, parse_s, parse_sum = 0.0;
    long nm, ns, min_epochs = 1000000L, repeats, r, k, stepped = 0;
    aligner_config_t cfg;
    aligner_runtime_t rt;
    aligner_kf_config_t kcfg;
    static aligner_kf_t kf;
    int kalman = 0;
    aligner_nav_t *nav;
    aligner_imu_t *imu;
    struct timespec t0, t1, w0, w1;
    int i;
    aligner_config_default(&cfg);
    aligner_kf_config_default(&kcfg);
    if (argc < 3) {
        fprintf(stderr, "usage: bench_runtime MASTER.csv SLAVE.csv [MIN_EPOCHS] [--imu-samples S]\n");
        return 2;
    }
    for (i = 3; i < argc; i++) {
        if (strcmp(argv[i], "--imu-samples") == 0 && i + 1 < argc) {
            const char *v = argv[++i];
            cfg.imu_samples = strcmp(v, "mean-prev") == 0 ? ALIGNER_SAMPLES_MEAN_PREV
                              : strcmp(v, "mean-next") == 0 ? ALIGNER_SAMPLES_MEAN_NEXT
                                                             : ALIGNER_SAMPLES_INSTANT;
            kcfg.imu_samples = cfg.imu_samples;
        } else if (strcmp(argv[i], "--kalman") == 0 && i + 1 < argc) {
            kalman = atoi(argv[++i]);
            kcfg.estimate_misalignment = kalman >= 18;
            kcfg.estimate_lever_arm = kalman >= 21;
            kcfg.estimate_scale_factor = kalman >= 33;
            kcfg.estimate_axis_misalignment = kalman >= 33;
            kcfg.flexure = kalman >= 39;
        } else if (strcmp(argv[i], "--stride") == 0 && i + 1 < argc) {
            kcfg.measurement_stride = atol(argv[++i]);
        } else if (strcmp(argv[i], "--per-update") == 0) {
            kcfg.propagate_per_update = 1;
        } else if (strcmp(argv[i], "--feedback-stride") == 0 && i + 1 < argc) {
            kcfg.feedback_stride = atol(argv[++i]);
        } else {
            min_epochs = atol(argv[i]);
        }
    }
    if (load(argv[1], CSV_MASTER_NAMES, CSV_MASTER_DEG, 10, &m, &nm) != 0
        || load(argv[2], CSV_SLAVE_NAMES, CSV_SLAVE_DEG, 7, &s, &ns) != 0) {
        return 1;
    }
    if (nm != ns || nm < 3) {
        fprintf(stderr, "bench_runtime: the files must hold the same (>= 3) epochs\n");
        return 1;
    }
    parse_m = strtod_pass(argv[1], &parse_sum);
    parse_s = strtod_pass(argv[2], &parse_sum);
    if (parse_m < 0.0 || parse_s < 0.0) {
        fprintf(stderr, "bench_runtime: cannot read the files into memory\n");
        return 1;
    }
    nav = malloc(sizeof *nav * (size_t)nm);
    imu = malloc(sizeof *imu * (size_t)nm);
    if (!nav || !imu) {
        return 1;
    }
    for (k = 0; k < nm; k++) {
        const double *p = m + 10 * k, *q = s + 7 * k;
        nav[k].t_s = p[0];
        imu[k].t_s = q[0];
        for (i = 0; i < 3; i++) {
            nav[k].rpy_rad[i] = p[1 + i];
            nav[k].v_ned_mps[i] = p[4 + i];
            imu[k].f_b_mps2[i] = q[1 + i];
            imu[k].w_ib_b_radps[i] = q[4 + i];
        }
        nav[k].lat_rad = p[7];
        nav[k].lon_rad = p[8];
        nav[k].h_m = p[9];
    }
    repeats = (min_epochs + nm - 1) / nm;
    if (repeats < 1) {
        repeats = 1;
    }
    clock_gettime(CLOCK_MONOTONIC, &w0);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t0);
    for (r = 0; r < repeats && kalman; r++) {
        aligner_kf_estimate_t e;
        if (aligner_kf_init(&kf, &kcfg, &nav[0]) != ALIGNER_OK) {
            fprintf(stderr, "bench_runtime: bad Kalman settings\n");
            return 1;
        }
        for (k = 0; k < nm; k++) {
            const int rc = aligner_kf_step(&kf, &imu[k], &nav[k]);
            if (rc < 0) {
                fprintf(stderr, "bench_runtime: epoch %ld: %s\n", k, aligner_runtime_strerror(rc));
                return 1;
            }
            if (rc > 0 && aligner_kf_read(&kf, &e) == ALIGNER_OK) {
                checksum += e.x[ALIGNER_KALMAN_STATE_B_G + 2];
            }
        }
        aligner_kf_finish(&kf);
        stepped += nm;
    }
    for (r = 0; r < repeats && !kalman; r++) {
        aligner_estimate_t e;
        if (aligner_runtime_init(&rt, &cfg, &nav[0]) != ALIGNER_OK) {
            return 1;
        }
        for (k = 0; k < nm; k++) {
            const int rc = aligner_runtime_step(&rt, &imu[k], &nav[k]);
            if (rc < 0) {
                fprintf(stderr, "bench_runtime: epoch %ld: %s\n", k, aligner_runtime_strerror(rc));
                return 1;
            }
            if (rc > 0 && aligner_runtime_read(&rt, 0, &e) == ALIGNER_OK) {
                checksum += e.bias_gyro_radps[2];
            }
        }
        aligner_runtime_finish(&rt);
        aligner_runtime_read(&rt, 0, &e);
        checksum += e.bias_acc_mps2[0];
        stepped += nm;
    }
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t1);
    clock_gettime(CLOCK_MONOTONIC, &w1);
    secs = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    wall = (double)(w1.tv_sec - w0.tv_sec) + 1e-9 * (double)(w1.tv_nsec - w0.tv_nsec);
    printf("epochs=%ld repeats=%ld seconds=%.6f ns_per_epoch=%.1f wall_seconds=%.6f wall_ns_per_epoch=%.1f "
           "checksum=%.17g parse_ns_per_epoch=%.1f parse_checksum=%.17g\n", stepped, repeats, secs, 1e9 * secs / (double)stepped,
           wall, 1e9 * wall / (double)stepped, checksum, 1e9 * (parse_m + parse_s) / (double)nm, parse_sum);
    free(m);
    free(s);
    free(nav);
    free(imu);
    return 0;
}
