/*
 * CSV reading for the example program and the benchmark harness (not part of the
 * embeddable library: it uses stdio/stdlib). Columns are found by header name; a
 * column may be given in degrees by its `_deg` / `_degps` twin (converted to rad).
 *
 * The reader refuses what the Python loader (aligner/io.py) refuses, with the file and
 * line (header = line 1): a header that is not comma-separated (one field holding ';',
 * tab or '|'), a '#' comment line, an empty or repeated column name, a missing column;
 * a line with another number of fields than the header (a trailing comma is no field),
 * a blank line inside the data; a value that is not a plain decimal number (no hex, no
 * digit separators), NaN or infinite, or beyond the range its unit allows (aligner.io
 * LIMITS: |roll| <= pi, |pitch| <= pi/2, ... |w| <= 50 rad/s, |f| <= 600 m/s^2, |v| <=
 * 12 km/s, |h| <= 1000 km); time
 * not increasing, or a gap longer than twice the median time step (csv_scan_steps). A
 * UTF-8 byte-order mark is skipped; lines may be of any length. Columns the reader is
 * not asked for are not read (a text status column is ignored, as in Python); unlike
 * Python it neither suggests the closest name for a misspelt header nor checks the
 * master's IMU columns, which aligner_stream does not use.
 */
#ifndef ALIGNER_CSV_IO_H
#define ALIGNER_CSV_IO_H

#include <stdio.h>

#define CSV_MAX_WANT 16

/* return codes besides 0 / 1 */
#define CSV_ERR_INPUT (-1) /* bad input: the reason was printed with file and line */
#define CSV_ERR_NOMEM (-2) /* out of memory (printed) */

typedef struct {
    FILE *fp;
    const char *path;
    long line;                  /* line number of the last line read (1 = header) */
    int n_want;
    int n_fields;               /* the header's fields */
    int idx[CSV_MAX_WANT];      /* column index of each wanted name */
    double scale[CSV_MAX_WANT]; /* 1, or pi/180 for a degree twin */
    double limit[CSV_MAX_WANT]; /* largest |value| in SI units, or 0 for no limit */
    const char *shown[CSV_MAX_WANT]; /* each wanted column's name as in the file */
    char *buf;                  /* the current line (grown as needed) */
    size_t cap;
    char **fields;
    int fields_cap;
    long blank;                 /* line number of a blank line not yet followed by data, 0 if none */
    long rows;                  /* data rows returned so far */
    double t_prev;              /* time of the previous row (column 0 is the time) */
    double max_step;            /* a step beyond this is a gap (2 x median step); 0 = unchecked */
    double median_step;
} csv_reader_t;

/* Open `path` and find the columns `names[0..n-1]` (each, or its degree twin
 * `deg_names[i]` when not NULL); names[0] must be the time column. Returns 0, or
 * CSV_ERR_INPUT / CSV_ERR_NOMEM after printing why to stderr (the file is closed then;
 * csv_close is still safe to call). */
int csv_open(csv_reader_t *r, const char *path, const char *const *names, const char *const *deg_names, int n);

/* Read the time column through to the end, take the median step and rewind: later
 * csv_next calls refuse a gap longer than twice that step, as the Python loader does.
 * Returns 0 (also when the file cannot be rewound, e.g. a pipe: the gap check is then
 * off and a note is printed), or CSV_ERR_NOMEM. Call right after csv_open. */
int csv_scan_steps(csv_reader_t *r);

/* Next row into vals[0..n-1]: 1 = a row, 0 = end of file, CSV_ERR_INPUT / CSV_ERR_NOMEM
 * = error (printed). */
int csv_next(csv_reader_t *r, double *vals);

void csv_close(csv_reader_t *r);

/* The master (t_s + 9 navigation columns) and slave (t_s + 6 IMU columns) layouts. */
extern const char *const CSV_MASTER_NAMES[10];
extern const char *const CSV_MASTER_DEG[10];
extern const char *const CSV_SLAVE_NAMES[7];
extern const char *const CSV_SLAVE_DEG[7];

#endif
