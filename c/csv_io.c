/* CSV reading for aligner_stream and bench_runtime (see csv_io.h). */
#include "csv_io.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>

const char *const CSV_MASTER_NAMES[10] = {"t_s", "roll_rad", "pitch_rad", "yaw_rad", "vn_mps",
                                          "ve_mps", "vd_mps", "lat_rad", "lon_rad", "h_m"};
const char *const CSV_MASTER_DEG[10] = {NULL, "roll_deg", "pitch_deg", "yaw_deg", NULL,
                                        NULL, NULL, "lat_deg", "lon_deg", NULL};
const char *const CSV_SLAVE_NAMES[7] = {"t_s", "fx_mps2", "fy_mps2", "fz_mps2",
                                        "wx_radps", "wy_radps", "wz_radps"};
const char *const CSV_SLAVE_DEG[7] = {NULL, NULL, NULL, NULL, "wx_degps", "wy_degps", "wz_degps"};

/* split buf in place at commas; trims blanks and line ends; returns the field count */
static int split(char *buf, char **fields)
{
    int n = 0;
    char *p = buf;
    for (;;) {
        char *end;
        while (*p == ' ' || *p == '\t') {
            p++;
        }
        if (n == CSV_MAX_COLS) {
            return -1;
        }
        fields[n++] = p;
        end = p;
        while (*end && *end != ',' && *end != '\n' && *end != '\r') {
            end++;
        }
        {
            char *t = end;
            while (t > p && (t[-1] == ' ' || t[-1] == '\t')) {
                t--;
            }
            if (*end == ',') {
                *t = '\0';
                p = end + 1;
                continue;
            }
            *t = '\0';
            return n;
        }
    }
}

int csv_open(csv_reader_t *r, const char *path, const char *const *names, const char *const *deg_names, int n)
{
    char *fields[CSV_MAX_COLS];
    int nf, i, j;
    r->path = path;
    r->line = 0;
    r->n_want = n;
    r->fp = fopen(path, "r");
    if (!r->fp) {
        fprintf(stderr, "%s: cannot open: %s\n", path, strerror(errno));
        return -1;
    }
    if (!fgets(r->buf, sizeof r->buf, r->fp)) {
        fprintf(stderr, "%s: empty file (no header row)\n", path);
        return -1;
    }
    r->line = 1;
    nf = split(r->buf, fields);
    if (nf < 0) {
        fprintf(stderr, "%s:1: more than %d columns\n", path, CSV_MAX_COLS);
        return -1;
    }
    for (i = 0; i < n; i++) {
        r->idx[i] = -1;
        for (j = 0; j < nf; j++) {
            if (strcmp(fields[j], names[i]) == 0) {
                r->idx[i] = j;
                r->scale[i] = 1.0;
            } else if (deg_names && deg_names[i] && strcmp(fields[j], deg_names[i]) == 0) {
                r->idx[i] = j;
                r->scale[i] = 3.14159265358979323846 / 180.0;
            }
        }
        if (r->idx[i] < 0) {
            fprintf(stderr, "%s:1: missing column %s%s%s\n", path, names[i],
                    deg_names && deg_names[i] ? " (or " : "", deg_names && deg_names[i] ? deg_names[i] : "");
            if (deg_names && deg_names[i]) {
                fprintf(stderr, "  (the column may also be given as %s)\n", deg_names[i]);
            }
            return -1;
        }
    }
    return 0;
}

int csv_next(csv_reader_t *r, double *vals)
{
    char *fields[CSV_MAX_COLS];
    int nf, i;
    for (;;) {
        if (!fgets(r->buf, sizeof r->buf, r->fp)) {
            return 0;
        }
        r->line++;
        if (r->buf[0] != '\n' && r->buf[0] != '\r' && r->buf[0] != '\0') {
            break;
        }
    }
    nf = split(r->buf, fields);
    for (i = 0; i < r->n_want; i++) {
        char *end;
        const int j = r->idx[i];
        if (nf < 0 || j >= nf) {
            fprintf(stderr, "%s:%ld: too few fields\n", r->path, r->line);
            return -1;
        }
        vals[i] = strtod(fields[j], &end);
        if (end == fields[j] || *end != '\0') {
            fprintf(stderr, "%s:%ld: field %d (\"%s\") is not a number\n", r->path, r->line, j + 1, fields[j]);
            return -1;
        }
        vals[i] *= r->scale[i];
    }
    return 1;
}

void csv_close(csv_reader_t *r)
{
    if (r->fp) {
        fclose(r->fp);
        r->fp = NULL;
    }
}
