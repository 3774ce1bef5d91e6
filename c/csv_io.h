/*
 * Minimal CSV reading for the example program and the benchmark harness (not part of
 * the embeddable library: it uses stdio/stdlib). Columns are found by header name;
 * a column may be given in degrees by its `_deg` / `_degps` twin (converted to rad).
 */
#ifndef ALIGNER_CSV_IO_H
#define ALIGNER_CSV_IO_H

#include <stdio.h>

#define CSV_MAX_COLS 64
#define CSV_MAX_WANT 16
#define CSV_LINE_MAX 8192

typedef struct {
    FILE *fp;
    const char *path;
    long line;                 /* line number of the last row read (1 = header) */
    int n_want;
    int idx[CSV_MAX_WANT];     /* column index of each wanted name */
    double scale[CSV_MAX_WANT];/* 1, or pi/180 for a degree twin */
    char buf[CSV_LINE_MAX];
} csv_reader_t;

/* Open `path` and find the columns `names[0..n-1]` (each, or its degree twin
 * `deg_names[i]` when not NULL). Returns 0, or -1 after printing why to stderr. */
int csv_open(csv_reader_t *r, const char *path, const char *const *names, const char *const *deg_names, int n);

/* Next row into vals[0..n-1]: 1 = a row, 0 = end of file, -1 = error (printed). */
int csv_next(csv_reader_t *r, double *vals);

void csv_close(csv_reader_t *r);

/* The master (t_s + 9 navigation columns) and slave (t_s + 6 IMU columns) layouts. */
extern const char *const CSV_MASTER_NAMES[10];
extern const char *const CSV_MASTER_DEG[10];
extern const char *const CSV_SLAVE_NAMES[7];
extern const char *const CSV_SLAVE_DEG[7];

#endif
