/*
 * aligner_stream: stream a master/slave CSV pair (docs/formulation.md section 7) through
 * aligner_runtime and print the estimates as the series CSV (aligner.columns.SERIES).
 *
 *   aligner_stream [options] MASTER.csv SLAVE.csv > series.csv
 *
 * The two files must hold the same epochs, row for row (the runtime takes the master's
 * solution at each slave sample; resample a master on other epochs first, e.g. with the
 * Python API: aligner.estimate(..., backend="c") does). Memory use is constant: one row
 * of each file at a time. Options (defaults = aligner's differential defaults):
 *   --imu-samples instant|mean-prev|mean-next   what an IMU sample means
 *   --tau S         low-pass time constant, s (0.75)
 *   --growth G      tau_k = max(tau, G (t_k - t_0)) (0.2)
 *   --lowpass-init zero|first
 *   --order exact|1|2          misalignment form
 *   --solve nonlinear|linear   per-epoch bias solve
 *   --raw           also print the per-epoch estimates (raw_ columns) and eps, dv
 * Exit status 0; 2 on bad input: usage, or data the reader (csv_io.h) or the runtime
 * refuses, or an estimate that is not finite (never printed), with a message on stderr
 * naming the file and line; 1 when the output cannot be written or memory runs out.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "aligner_runtime.h"
#include "csv_io.h"

static const char *const SERIES[7] = {"t_s", "bias_acc_x_mps2", "bias_acc_y_mps2", "bias_acc_z_mps2",
                                      "bias_gyro_x_radps", "bias_gyro_y_radps", "bias_gyro_z_radps"};

static int usage(const char *msg)
{
    if (msg) {
        fprintf(stderr, "aligner_stream: %s\n", msg);
    }
    fprintf(stderr,
            "usage: aligner_stream [--imu-samples instant|mean-prev|mean-next] [--filter mean|lowpass]\n"
            "                      [--tau S] [--growth G] [--lowpass-init zero|first] [--order exact|1|2]\n"
            "                      [--solve nonlinear|linear]\n"
            "                      [--raw] MASTER.csv SLAVE.csv\n");
    return 2;
}

static int number(const char *s, double *out)
{
    char *end;
    *out = strtod(s, &end);
    return end != s && *end == '\0' && isfinite(*out);
}

/* every number print_estimate writes is finite: a series never holds NaN or inf */
static int finite_estimate(const aligner_estimate_t *e)
{
    int i;
    int ok = isfinite(e->t_s);
    for (i = 0; i < 3; i++) {
        ok = ok && isfinite(e->bias_acc_mps2[i]) && isfinite(e->bias_gyro_radps[i]) && isfinite(e->raw_acc_mps2[i])
             && isfinite(e->raw_gyro_radps[i]) && isfinite(e->eps_rad[i]) && isfinite(e->dv_mps[i]);
    }
    return ok;
}

static void print_estimate(const aligner_estimate_t *e, int raw)
{
    int i;
    printf("%.17g", e->t_s);
    for (i = 0; i < 3; i++) {
        printf(",%.17g", e->bias_acc_mps2[i]);
    }
    for (i = 0; i < 3; i++) {
        printf(",%.17g", e->bias_gyro_radps[i]);
    }
    if (raw) {
        for (i = 0; i < 3; i++) {
            printf(",%.17g", e->raw_acc_mps2[i]);
        }
        for (i = 0; i < 3; i++) {
            printf(",%.17g", e->raw_gyro_radps[i]);
        }
        for (i = 0; i < 3; i++) {
            printf(",%.17g", e->eps_rad[i]);
        }
        for (i = 0; i < 3; i++) {
            printf(",%.17g", e->dv_mps[i]);
        }
    }
    printf("\n");
}

int main(int argc, char **argv)
{
    aligner_config_t cfg;
    aligner_runtime_t rt;
    csv_reader_t mr, sr;
    const char *files[2] = {NULL, NULL};
    int nfiles = 0, raw = 0, i, rc;
    long k = 0;
    double mv[10], sv[7];

    aligner_config_default(&cfg);
    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--raw") == 0) {
            raw = 1;
            continue;
        }
        if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
            usage(NULL);
            return 0;
        }
        if (strncmp(a, "--", 2) == 0) {
            if (!val) {
                return usage("option needs a value");
            }
            i++;
            if (strcmp(a, "--imu-samples") == 0) {
                if (strcmp(val, "instant") == 0) {
                    cfg.imu_samples = ALIGNER_SAMPLES_INSTANT;
                } else if (strcmp(val, "mean-prev") == 0) {
                    cfg.imu_samples = ALIGNER_SAMPLES_MEAN_PREV;
                } else if (strcmp(val, "mean-next") == 0) {
                    cfg.imu_samples = ALIGNER_SAMPLES_MEAN_NEXT;
                } else {
                    return usage("--imu-samples must be instant, mean-prev or mean-next");
                }
            } else if (strcmp(a, "--filter") == 0) {
                if (strcmp(val, "mean") == 0) {
                    cfg.filter = ALIGNER_FILTER_MEAN;
                } else if (strcmp(val, "lowpass") == 0) {
                    cfg.filter = ALIGNER_FILTER_LOWPASS;
                } else {
                    return usage("--filter must be mean or lowpass");
                }
            } else if (strcmp(a, "--tau") == 0) {
                if (!number(val, &cfg.lowpass_tau_s) || cfg.lowpass_tau_s <= 0) {
                    return usage("--tau must be a positive number");
                }
            } else if (strcmp(a, "--growth") == 0) {
                if (!number(val, &cfg.lowpass_growth) || cfg.lowpass_growth < 0) {
                    return usage("--growth must be a number >= 0");
                }
            } else if (strcmp(a, "--lowpass-init") == 0) {
                if (strcmp(val, "zero") == 0) {
                    cfg.lowpass_init = ALIGNER_LOWPASS_ZERO;
                } else if (strcmp(val, "first") == 0) {
                    cfg.lowpass_init = ALIGNER_LOWPASS_FIRST;
                } else {
                    return usage("--lowpass-init must be zero or first");
                }
            } else if (strcmp(a, "--order") == 0) {
                if (strcmp(val, "exact") == 0) {
                    cfg.misalignment_order = ALIGNER_MISALIGNMENT_EXACT;
                } else if (strcmp(val, "1") == 0) {
                    cfg.misalignment_order = ALIGNER_MISALIGNMENT_FIRST;
                } else if (strcmp(val, "2") == 0) {
                    cfg.misalignment_order = ALIGNER_MISALIGNMENT_SECOND;
                } else {
                    return usage("--order must be exact, 1 or 2");
                }
            } else if (strcmp(a, "--solve") == 0) {
                if (strcmp(val, "nonlinear") == 0) {
                    cfg.solve = ALIGNER_SOLVE_NONLINEAR;
                } else if (strcmp(val, "linear") == 0) {
                    cfg.solve = ALIGNER_SOLVE_LINEAR;
                } else {
                    return usage("--solve must be nonlinear or linear");
                }
            } else {
                return usage("unknown option");
            }
            continue;
        }
        if (nfiles == 2) {
            return usage("more than two files");
        }
        files[nfiles++] = a;
    }
    if (nfiles != 2) {
        return usage("need MASTER.csv and SLAVE.csv");
    }
    rc = csv_open(&mr, files[0], CSV_MASTER_NAMES, CSV_MASTER_DEG, 10);
    if (rc != 0) {
        return rc == CSV_ERR_NOMEM ? 1 : 2;
    }
    rc = csv_open(&sr, files[1], CSV_SLAVE_NAMES, CSV_SLAVE_DEG, 7);
    if (rc == 0) {
        /* the master must hold the slave's epochs (checked row by row), so one scan for
         * the median step covers both files */
        rc = csv_scan_steps(&sr);
    }
    if (rc != 0) {
        csv_close(&mr);
        csv_close(&sr);
        return rc == CSV_ERR_NOMEM ? 1 : 2;
    }

    printf("%s", SERIES[0]);
    for (i = 1; i < 7; i++) {
        printf(",%s", SERIES[i]);
    }
    if (raw) {
        printf(",raw_acc_x_mps2,raw_acc_y_mps2,raw_acc_z_mps2,raw_gyro_x_radps,raw_gyro_y_radps,"
               "raw_gyro_z_radps,eps_n_rad,eps_e_rad,eps_d_rad,dv_n_mps,dv_e_mps,dv_d_mps");
    }
    printf("\n");

    for (;;) {
        aligner_nav_t m;
        aligner_imu_t s;
        const int rm = csv_next(&mr, mv), rs = csv_next(&sr, sv);
        if (rm < 0 || rs < 0) {
            rc = rm == CSV_ERR_NOMEM || rs == CSV_ERR_NOMEM ? 1 : 2;
            goto done;
        }
        if (rm == 0 || rs == 0) {
            if (rm != rs) {
                fprintf(stderr, "%s:%ld: the file ends here but %s goes on: the files must hold the same "
                        "epochs\n", rm == 0 ? files[0] : files[1], rm == 0 ? mr.line : sr.line,
                        rm == 0 ? files[1] : files[0]);
                rc = 2;
                goto done;
            }
            break;
        }
        if (mv[0] != sv[0]) {
            fprintf(stderr, "%s:%ld: column t_s: %.17g s, but %s:%ld has t_s = %.17g s: the master must be on "
                    "the slave's epochs (resample it first)\n", files[0], mr.line, mv[0], files[1], sr.line, sv[0]);
            rc = 2;
            goto done;
        }
        m.t_s = mv[0];
        for (i = 0; i < 3; i++) {
            m.rpy_rad[i] = mv[1 + i];
            m.v_ned_mps[i] = mv[4 + i];
            s.f_b_mps2[i] = sv[1 + i];
            s.w_ib_b_radps[i] = sv[4 + i];
        }
        m.lat_rad = mv[7];
        m.lon_rad = mv[8];
        m.h_m = mv[9];
        s.t_s = sv[0];
        rc = k == 0 ? aligner_runtime_init(&rt, &cfg, &m) : ALIGNER_OK;
        if (rc == ALIGNER_OK) {
            rc = aligner_runtime_step(&rt, &s, &m);
        }
        if (rc < 0) {
            fprintf(stderr, "%s:%ld: (and %s:%ld, t = %.17g s): %s\n", files[1], sr.line, files[0], mr.line,
                    sv[0], aligner_runtime_strerror(rc));
            rc = 2;
            goto done;
        }
        for (i = rc - 1; i >= 0; i--) {
            aligner_estimate_t e;
            aligner_runtime_read(&rt, i, &e);
            if (!finite_estimate(&e)) {
                fprintf(stderr, "%s:%ld: (and %s:%ld): the estimate at t = %.17g s is not finite: an absurd "
                        "sample or time step in the files; nothing more is written\n", files[1], sr.line,
                        files[0], mr.line, e.t_s);
                rc = 2;
                goto done;
            }
            print_estimate(&e, raw);
        }
        k++;
    }
    rc = k > 0 ? aligner_runtime_finish(&rt) : ALIGNER_ERR_TOO_FEW;
    if (rc < 0) {
        fprintf(stderr, "%s:%ld: (and %s): %s (%ld rows)\n", files[1], sr.line, files[0],
                aligner_runtime_strerror(rc), k);
        rc = 2;
        goto done;
    }
    {
        aligner_estimate_t e;
        aligner_runtime_read(&rt, 0, &e);
        if (!finite_estimate(&e)) {
            fprintf(stderr, "%s:%ld: (and %s): the last estimate is not finite: an absurd sample or time step "
                    "in the files\n", files[1], sr.line, files[0]);
            rc = 2;
            goto done;
        }
        print_estimate(&e, raw);
    }
    rc = 0;
done:
    csv_close(&mr);
    csv_close(&sr);
    if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "aligner_stream: cannot write the output: %s\n", strerror(errno));
        rc = 1;
    }
    return rc;
}
