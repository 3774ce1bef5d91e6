/* CSV reading for aligner_stream and bench_runtime (see csv_io.h). */
#include "csv_io.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

const char *const CSV_MASTER_NAMES[10] = {"t_s", "roll_rad", "pitch_rad", "yaw_rad", "vn_mps",
                                          "ve_mps", "vd_mps", "lat_rad", "lon_rad", "h_m"};
const char *const CSV_MASTER_DEG[10] = {NULL, "roll_deg", "pitch_deg", "yaw_deg", NULL,
                                        NULL, NULL, "lat_deg", "lon_deg", NULL};
const char *const CSV_SLAVE_NAMES[7] = {"t_s", "fx_mps2", "fy_mps2", "fz_mps2",
                                        "wx_radps", "wy_radps", "wz_radps"};
const char *const CSV_SLAVE_DEG[7] = {NULL, NULL, NULL, NULL, "wx_degps", "wy_degps", "wz_degps"};

#define PI 3.14159265358979323846
/* aligner.core.validate.LIMITS (SI units; the runtime refuses at the same, aligner_ins.h) and its
 * slack on angles for values rounded when written */
#define ANGLE_SLACK_RAD 1e-9

static const struct {
    const char *name;
    double limit;
    const char *text;
} LIMITS[] = {
    {"roll_rad", PI, "pi"},           {"pitch_rad", PI / 2, "pi/2"},    {"yaw_rad", 2 * PI, "2 pi"},
    {"lat_rad", PI / 2, "pi/2"},      {"lon_rad", 2 * PI, "2 pi"},      {"wx_radps", 50.0, "50 rad/s"},
    {"wy_radps", 50.0, "50 rad/s"},   {"wz_radps", 50.0, "50 rad/s"},   {"fx_mps2", 600.0, "600 m/s^2"},
    {"fy_mps2", 600.0, "600 m/s^2"},  {"fz_mps2", 600.0, "600 m/s^2"},  {"vn_mps", 1.2e4, "12 km/s"},
    {"ve_mps", 1.2e4, "12 km/s"},     {"vd_mps", 1.2e4, "12 km/s"},     {"h_m", 1e6, "1000 km"},
};

static int is_space(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f' || c == '\n';
}

static char *trim(char *s)
{
    char *e;
    while (is_space(*s)) {
        s++;
    }
    e = s + strlen(s);
    while (e > s && is_space(e[-1])) {
        e--;
    }
    *e = '\0';
    return s;
}

static int blank(const char *s)
{
    while (is_space(*s)) {
        s++;
    }
    return *s == '\0';
}

/* well-formed UTF-8 (what Python's strict decoder accepts): 0 if not */
static int utf8_ok(const unsigned char *s, size_t n)
{
    size_t i = 0;
    while (i < n) {
        const unsigned char c = s[i];
        size_t k, len;
        unsigned char lo = 0x80, hi = 0xBF;
        if (c < 0x80) {
            i++;
            continue;
        }
        if (c >= 0xC2 && c <= 0xDF) {
            len = 1;
        } else if (c >= 0xE0 && c <= 0xEF) {
            len = 2;
            lo = c == 0xE0 ? 0xA0 : 0x80; /* no overlong forms */
            hi = c == 0xED ? 0x9F : 0xBF; /* no surrogates */
        } else if (c >= 0xF0 && c <= 0xF4) {
            len = 3;
            lo = c == 0xF0 ? 0x90 : 0x80;
            hi = c == 0xF4 ? 0x8F : 0xBF;
        } else {
            return 0;
        }
        if (i + len >= n) {
            return 0; /* truncated sequence */
        }
        for (k = 1; k <= len; k++) {
            const unsigned char d = s[i + k];
            if (d < (k == 1 ? lo : 0x80) || d > (k == 1 ? hi : 0xBF)) {
                return 0;
            }
        }
        i += len + 1;
    }
    return 1;
}

/* The next line into r->buf without its "\n" or "\r\n": 1, 0 at end of file, or an error.
 * Lines of any length; a NUL byte or malformed UTF-8 is refused (the Python loader
 * reads UTF-8 text). */
static int read_line(csv_reader_t *r)
{
    size_t len = 0;
    int c;
    if (!r->buf) {
        r->cap = 8192;
        r->buf = malloc(r->cap);
        if (!r->buf) {
            fprintf(stderr, "%s: out of memory\n", r->path);
            return CSV_ERR_NOMEM;
        }
    }
    while ((c = getc(r->fp)) != EOF && c != '\n') {
        if (len + 2 > r->cap) {
            char *b = realloc(r->buf, 2 * r->cap);
            if (!b) {
                fprintf(stderr, "%s:%ld: out of memory for a line of %lu bytes\n", r->path, r->line + 1,
                        (unsigned long)len);
                return CSV_ERR_NOMEM;
            }
            r->buf = b;
            r->cap *= 2;
        }
        if (c == '\0') {
            fprintf(stderr, "%s:%ld: a NUL byte: not a text (CSV) file\n", r->path, r->line + 1);
            return CSV_ERR_INPUT;
        }
        r->buf[len++] = (char)c;
    }
    if (c == EOF && len == 0) {
        if (ferror(r->fp)) {
            fprintf(stderr, "%s:%ld: cannot read: %s\n", r->path, r->line + 1, strerror(errno));
            return CSV_ERR_INPUT;
        }
        return 0;
    }
    r->line++;
    if (len > 0 && r->buf[len - 1] == '\r') {
        len--;
    }
    r->buf[len] = '\0';
    if (r->line == 1 && len >= 3 && memcmp(r->buf, "\xEF\xBB\xBF", 3) == 0) {
        memmove(r->buf, r->buf + 3, len - 2); /* the byte-order mark, with the '\0' */
        len -= 3;
    }
    if (!utf8_ok((const unsigned char *)r->buf, len)) {
        fprintf(stderr, "%s:%ld: not UTF-8 text\n", r->path, r->line);
        return CSV_ERR_INPUT;
    }
    return 1;
}

/* split r->buf in place at commas into r->fields, each trimmed; the field count */
static int split(csv_reader_t *r)
{
    int n = 0;
    char *p = r->buf;
    for (;;) {
        char *end = strchr(p, ',');
        if (n == r->fields_cap) {
            const int cap = r->fields_cap ? 2 * r->fields_cap : 64;
            char **f = realloc(r->fields, sizeof(char *) * (size_t)cap);
            if (!f) {
                fprintf(stderr, "%s:%ld: out of memory\n", r->path, r->line);
                return CSV_ERR_NOMEM;
            }
            r->fields = f;
            r->fields_cap = cap;
        }
        if (end) {
            *end = '\0';
        }
        r->fields[n++] = trim(p);
        if (!end) {
            return n;
        }
        p = end + 1;
    }
}

static int first_char_is_hash(const char *s)
{
    while (is_space(*s)) {
        s++;
    }
    return *s == '#';
}

/* a header name as the Python loader reads it: blanks, then quotes, then blanks stripped */
static char *unquote(char *s)
{
    char *e;
    while (*s == '"') {
        s++;
    }
    e = s + strlen(s);
    while (e > s && e[-1] == '"') {
        e--;
    }
    *e = '\0';
    return trim(s);
}

static int fail(csv_reader_t *r)
{
    csv_close(r);
    return CSV_ERR_INPUT;
}

int csv_open(csv_reader_t *r, const char *path, const char *const *names, const char *const *deg_names, int n)
{
    int nf, i, j, rc;
    memset(r, 0, sizeof *r);
    r->path = path;
    r->n_want = n;
    if (n < 1 || n > CSV_MAX_WANT) {
        fprintf(stderr, "%s: csv_open: %d columns wanted (1..%d)\n", path, n, CSV_MAX_WANT);
        return CSV_ERR_INPUT;
    }
    r->fp = fopen(path, "rb");
    if (!r->fp) {
        fprintf(stderr, "%s: cannot open: %s\n", path, strerror(errno));
        return CSV_ERR_INPUT;
    }
    rc = read_line(r);
    if (rc < 0) {
        csv_close(r);
        return rc;
    }
    if (rc == 0 || blank(r->buf)) {
        fprintf(stderr, "%s:1: the file is empty or its first line blank; expected a header line of column "
                "names\n", path);
        return fail(r);
    }
    if (first_char_is_hash(r->buf)) {
        fprintf(stderr, "%s:1: the first line starts with '#': comment lines are not read; the first line "
                "must be the header of column names\n", path);
        return fail(r);
    }
    if (!strchr(r->buf, ',')) {
        static const char *const other[3][2] = {{";", "semicolons"}, {"\t", "tabs"}, {"|", "vertical bars"}};
        for (i = 0; i < 3; i++) {
            if (strchr(r->buf, other[i][0][0])) {
                fprintf(stderr, "%s:1: the header is one field holding %s: the file seems to use '%s' as its "
                        "delimiter, but aligner reads comma-separated files\n", path, other[i][1],
                        i == 1 ? "\\t" : other[i][0]);
                return fail(r);
            }
        }
    }
    nf = split(r);
    if (nf < 0) {
        csv_close(r);
        return nf;
    }
    for (j = 0; j < nf; j++) {
        r->fields[j] = unquote(r->fields[j]);
    }
    if (nf > 1 && r->fields[nf - 1][0] == '\0') {
        nf--; /* 'a,b,c,': a trailing comma, not a column */
    }
    for (j = 0; j < nf; j++) {
        if (r->fields[j][0] == '\0') {
            fprintf(stderr, "%s:1: field %d of the header is empty: every column needs a name\n", path, j + 1);
            return fail(r);
        }
        for (i = 0; i < j; i++) {
            if (strcmp(r->fields[i], r->fields[j]) == 0) {
                fprintf(stderr, "%s:1: column %s: the column name appears twice in the header (fields %d and "
                        "%d); keep one\n", path, r->fields[j], i + 1, j + 1);
                return fail(r);
            }
        }
    }
    r->n_fields = nf;
    for (i = 0; i < n; i++) {
        r->idx[i] = -1;
        for (j = 0; j < nf; j++) {
            const int rad = strcmp(r->fields[j], names[i]) == 0;
            const int deg = deg_names && deg_names[i] && strcmp(r->fields[j], deg_names[i]) == 0;
            if (!rad && !deg) {
                continue;
            }
            if (r->idx[i] >= 0) {
                fprintf(stderr, "%s:1: column %s: both %s and %s are given; keep one\n", path, deg_names[i],
                        names[i], deg_names[i]);
                return fail(r);
            }
            r->idx[i] = j;
            r->scale[i] = rad ? 1.0 : PI / 180.0;
            r->shown[i] = rad ? names[i] : deg_names[i];
        }
        if (r->idx[i] < 0) {
            fprintf(stderr, "%s:1: missing column %s%s%s%s\n", path, names[i],
                    deg_names && deg_names[i] ? " (or " : "", deg_names && deg_names[i] ? deg_names[i] : "",
                    deg_names && deg_names[i] ? ")" : "");
            return fail(r);
        }
        r->limit[i] = 0.0;
        for (j = 0; j < (int)(sizeof LIMITS / sizeof LIMITS[0]); j++) {
            if (strcmp(LIMITS[j].name, names[i]) == 0) {
                const size_t len = strlen(names[i]);
                const int angle = len > 4 && strcmp(names[i] + len - 4, "_rad") == 0;
                r->limit[i] = LIMITS[j].limit + (angle ? ANGLE_SLACK_RAD : 0.0);
            }
        }
    }
    return 0;
}

/* a plain decimal number, as the Python loader reads it (strtod also takes hex) */
static int parse_number(const char *s, double *out)
{
    const char *p = s;
    char *end;
    if (*p == '+' || *p == '-') {
        p++;
    }
    if (p[0] == '0' && (p[1] == 'x' || p[1] == 'X')) {
        return 0;
    }
    *out = strtod(s, &end);
    return end != s && *end == '\0';
}

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int csv_scan_steps(csv_reader_t *r)
{
    long pos = ftell(r->fp), nd = 0, cap = 0;
    double *dt = NULL, t_prev = 0.0;
    int have_prev = 0, ok = 1, rc;
    if (pos < 0 || fseek(r->fp, pos, SEEK_SET) != 0) {
        fprintf(stderr, "%s: note: not a regular file; the check for gaps in time is off\n", r->path);
        return 0;
    }
    while ((rc = read_line(r)) == 1) {
        double t;
        int nf;
        if (blank(r->buf)) {
            continue;
        }
        nf = split(r);
        if (nf < 0) {
            free(dt);
            return nf;
        }
        if (r->idx[0] >= nf || !parse_number(r->fields[r->idx[0]], &t) || !isfinite(t)) {
            ok = 0; /* csv_next will refuse this line */
            break;
        }
        if (have_prev) {
            if (nd == cap) {
                double *b;
                cap = cap ? 2 * cap : 4096;
                b = realloc(dt, sizeof(double) * (size_t)cap);
                if (!b) {
                    free(dt);
                    fprintf(stderr, "%s: out of memory\n", r->path);
                    return CSV_ERR_NOMEM;
                }
                dt = b;
            }
            dt[nd++] = t - t_prev;
        }
        t_prev = t;
        have_prev = 1;
    }
    if (rc == CSV_ERR_NOMEM) {
        free(dt);
        return rc;
    }
    if (rc == 0 && ok && nd > 0) {
        qsort(dt, (size_t)nd, sizeof(double), cmp_double);
        r->median_step = nd % 2 ? dt[nd / 2] : (dt[nd / 2 - 1] + dt[nd / 2]) / 2;
        r->max_step = 2 * r->median_step;
    }
    free(dt);
    clearerr(r->fp);
    if (fseek(r->fp, pos, SEEK_SET) != 0) {
        fprintf(stderr, "%s: cannot rewind: %s\n", r->path, strerror(errno));
        return CSV_ERR_INPUT;
    }
    r->line = 1;
    return 0;
}

int csv_next(csv_reader_t *r, double *vals)
{
    int nf, i, rc;
    for (;;) {
        rc = read_line(r);
        if (rc <= 0) {
            return rc; /* a blank line just before the end of the file is no error */
        }
        if (!blank(r->buf)) {
            break;
        }
        if (!r->blank) {
            r->blank = r->line;
        }
    }
    if (r->blank) {
        fprintf(stderr, "%s:%ld: blank line inside the data\n", r->path, r->blank);
        return CSV_ERR_INPUT;
    }
    if (first_char_is_hash(r->buf)) {
        fprintf(stderr, "%s:%ld: a comment line ('#') inside the data: comment lines are not read\n", r->path,
                r->line);
        return CSV_ERR_INPUT;
    }
    nf = split(r);
    if (nf < 0) {
        return nf;
    }
    if (nf == r->n_fields + 1 && r->fields[nf - 1][0] == '\0') {
        nf--; /* a trailing comma */
    }
    if (nf != r->n_fields) {
        fprintf(stderr, "%s:%ld: %d fields, but the header names %d columns\n", r->path, r->line, nf,
                r->n_fields);
        return CSV_ERR_INPUT;
    }
    for (i = 0; i < r->n_want; i++) {
        const char *f = r->fields[r->idx[i]];
        double v;
        if (!parse_number(f, &v)) {
            if (f[0] == '\0') {
                fprintf(stderr, "%s:%ld: column %s: an empty field is not a number\n", r->path, r->line,
                        r->shown[i]);
            } else {
                fprintf(stderr, "%s:%ld: column %s: '%s' is not a number\n", r->path, r->line, r->shown[i], f);
            }
            return CSV_ERR_INPUT;
        }
        if (!isfinite(v)) {
            fprintf(stderr, "%s:%ld: column %s: value %s is not finite\n", r->path, r->line, r->shown[i], f);
            return CSV_ERR_INPUT;
        }
        v *= r->scale[i];
        if (r->limit[i] > 0.0 && fabs(v) > r->limit[i]) {
            fprintf(stderr, "%s:%ld: column %s: value %s is out of range (|value| <= %.6g in SI units); is the "
                    "column in another unit (degrees, deg/s, mg)?\n", r->path, r->line, r->shown[i], f,
                    r->limit[i]);
            return CSV_ERR_INPUT;
        }
        vals[i] = v;
    }
    if (r->rows > 0) {
        const double dt = vals[0] - r->t_prev;
        if (!(dt > 0)) {
            fprintf(stderr, "%s:%ld: column %s: time %.17g s is not after %.17g s: time must increase strictly\n",
                    r->path, r->line, r->shown[0], vals[0], r->t_prev);
            return CSV_ERR_INPUT;
        }
        if (r->max_step > 0 && dt > r->max_step) {
            fprintf(stderr, "%s:%ld: column %s: gap of %.6g s after t = %.17g s, more than twice the median "
                    "step %.6g s\n", r->path, r->line, r->shown[0], dt, r->t_prev, r->median_step);
            return CSV_ERR_INPUT;
        }
    }
    r->t_prev = vals[0];
    r->rows++;
    return 1;
}

void csv_close(csv_reader_t *r)
{
    if (r->fp) {
        fclose(r->fp);
        r->fp = NULL;
    }
    free(r->buf);
    r->buf = NULL;
    r->cap = 0;
    free(r->fields);
    r->fields = NULL;
    r->fields_cap = 0;
}
