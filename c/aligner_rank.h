/* Running order statistics over a sliding window, with scipy.ndimage's "mirror" ends:
 * the glitch screen's running medians and percentiles (aligner/records/running_ranks.py). */
#ifndef ALIGNER_RANK_H
#define ALIGNER_RANK_H

/* index j reflected into 0..n-1 as scipy.ndimage's mode="mirror" does (period 2(n-1));
 * inline: the running ranks ask it of every sample of their windows */
static inline long aligner_mirror_index(long j, long n)
{
    long period;
    if (j >= 0 && j < n)  /* inside: no division */
        return j;
    if (n == 1)
        return 0;
    period = 2 * (n - 1);
    j %= period;
    if (j < 0)
        j += period;
    return j < n ? j : period - j;
}

/* For each of the k columns of x (column c is x[c*n .. c*n+n-1], n samples) and each
 * sample i, the ranks[r]-th smallest (0-based) of the `size` values
 * x[i - size/2 .. i - size/2 + size - 1] (scipy.ndimage's window for origin 0), an index
 * j outside 0..n-1 reflected about the end samples without repeating them
 * (scipy's mode="mirror": x[-j], x[2(n-1) - j], folded again while outside; every j is
 * x[0] when n == 1). Written to out[(r*k + c)*n + i].
 * work, iwork: scratch of the doubles and ints aligner_running_ranks_scratch gives (no
 * allocation here).
 * Returns 0, or -1 for n < 1, k < 0, size < 1, nranks < 0, size > INT_MAX / 2 - 8 or a
 * rank outside 0..size-1 (nothing written). The values must not be NaN (they are ordered
 * by <). */
int aligner_running_ranks(long n, long k, const double *x, long size, long nranks, const long *ranks,
                          double *out, double *work, int *iwork);

/* The scratch aligner_running_ranks needs for n samples, a window of `size` and nranks
 * ranks: *doubles doubles (work) and *ints ints (iwork). */
void aligner_running_ranks_scratch(long n, long size, long nranks, long *doubles, long *ints);

#endif
