/* Running order statistics over a sliding window (aligner_rank.h): the window kept sorted,
 * one value out and one in per sample by binary search and memmove (O(size) per sample,
 * a few hundred bytes moved for the glitch screen's 201-sample windows). */
#include "aligner_rank.h"

#include <string.h>

/* index j reflected into 0..n-1 as scipy.ndimage's mode="mirror" does (period 2(n-1)) */
static long mirror_index(long j, long n)
{
    long period;
    if (n == 1)
        return 0;
    period = 2 * (n - 1);
    j %= period;
    if (j < 0)
        j += period;
    return j < n ? j : period - j;
}

/* first position in w[0..m-1] (sorted) whose value is not below v */
static long lower_bound(const double *w, long m, double v)
{
    long lo = 0, hi = m;
    while (lo < hi) {
        long mid = lo + (hi - lo) / 2;
        if (w[mid] < v)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* first position in w[0..m-1] (sorted) whose value is above v */
static long upper_bound(const double *w, long m, double v)
{
    long lo = 0, hi = m;
    while (lo < hi) {
        long mid = lo + (hi - lo) / 2;
        if (w[mid] <= v)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

int aligner_running_ranks(long n, long k, const double *x, long size, long nranks, const long *ranks,
                          double *out, double *window)
{
    long c, i, r, left;
    if (n < 1 || k < 0 || size < 1 || nranks < 0)
        return -1;
    for (r = 0; r < nranks; r++)
        if (ranks[r] < 0 || ranks[r] >= size)
            return -1;
    left = size / 2;
    for (c = 0; c < k; c++) {
        const double *col = x + c * n;
        /* the first window, sorted by insertion */
        for (i = 0; i < size; i++) {
            double v = col[mirror_index(i - left, n)];
            long p = i;
            while (p > 0 && window[p - 1] > v) {
                window[p] = window[p - 1];
                p--;
            }
            window[p] = v;
        }
        for (i = 0;; i++) {
            double in, gone;
            long pout, pin;
            for (r = 0; r < nranks; r++)
                out[(r * k + c) * n + i] = window[ranks[r]];
            if (i + 1 >= n)
                break;
            gone = col[mirror_index(i - left, n)];
            in = col[mirror_index(i + 1 - left + size - 1, n)];
            /* gone is in the window: lower_bound finds it (or a value equal to it) */
            pout = lower_bound(window, size, gone);
            if (in >= gone) {
                /* shift the values in (pout, pin) down one and put `in` at pin - 1 */
                pin = upper_bound(window, size, in);
                memmove(window + pout, window + pout + 1, (size_t)(pin - pout - 1) * sizeof(double));
                window[pin - 1] = in;
            } else {
                /* shift the values in [pin, pout) up one and put `in` at pin */
                pin = lower_bound(window, size, in);
                memmove(window + pin + 1, window + pin, (size_t)(pout - pin) * sizeof(double));
                window[pin] = in;
            }
        }
    }
    return 0;
}
