/* Running order statistics over a sliding window (aligner_rank.h): the window kept sorted,
 * one value out and one in per sample by binary search and memmove (O(size) per sample,
 * a few hundred bytes moved for the glitch screen's 201-sample windows), or for a short
 * window by sliding the new value into place. */
#include "aligner_rank.h"

#include <string.h>

/* up to this size the new value is slid into place one value at a time (a few moves: no
 * second search, no memmove call); above it, found by binary search and memmoved */
#define SHORT_WINDOW 32

/* index j reflected into 0..n-1 as scipy.ndimage's mode="mirror" does (period 2(n-1)) */
static long mirror_index(long j, long n)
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

/* first position in w[0..m-1] (sorted, m >= 1) whose value is not below v; the
 * halving written without a branch on the data (a conditional move), as the values
 * are noise and a branch on them would be mispredicted half the time */
static long lower_bound(const double *w, long m, double v)
{
    const double *base = w;
    while (m > 1) {
        long half = m / 2;
        base = (base[half - 1] < v) ? base + half : base;
        m -= half;
    }
    return (base - w) + (*base < v);
}

/* first position in w[0..m-1] (sorted, m >= 1) whose value is above v (as lower_bound) */
static long upper_bound(const double *w, long m, double v)
{
    const double *base = w;
    while (m > 1) {
        long half = m / 2;
        base = (base[half - 1] <= v) ? base + half : base;
        m -= half;
    }
    return (base - w) + (*base <= v);
}

/* the median of p[0..8], by the 19-exchange selection network (Paeth; Devillard's
 * opt_med9): minima and maxima written as SSE2's minsd / maxsd read them (a < b ? a : b,
 * a > b ? a : b), so compiled without a branch and exact (one of the values; two equal
 * values both come out as b: the same number), several times faster than a sorted window
 * of 9 moved one value at a time */
#define SORT2(a, b)                       \
    do {                                  \
        double lo_ = a < b ? a : b;       \
        double hi_ = a > b ? a : b;       \
        a = lo_;                          \
        b = hi_;                          \
    } while (0)
static double median9(double p0, double p1, double p2, double p3, double p4, double p5, double p6, double p7,
                      double p8)
{
    SORT2(p1, p2); SORT2(p4, p5); SORT2(p7, p8);
    SORT2(p0, p1); SORT2(p3, p4); SORT2(p6, p7);
    SORT2(p1, p2); SORT2(p4, p5); SORT2(p7, p8);
    SORT2(p0, p3); SORT2(p5, p8); SORT2(p4, p7);
    SORT2(p3, p6); SORT2(p1, p4); SORT2(p2, p5);
    SORT2(p4, p7); SORT2(p4, p2); SORT2(p6, p4);
    SORT2(p4, p2);
    (void)p0; (void)p1; (void)p3; (void)p5; (void)p6; (void)p7; (void)p8;
    return p4;
}

/* running median of 9 (every rank asked for is 4): median9 per sample */
static void running_median9(long n, const double *col, double *out)
{
    long i;
    for (i = 0; i < n; i++) {
        const long a = i - 4;
        if (a >= 0 && a + 8 < n) {
            const double *q = col + a;
            out[i] = median9(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8]);
        } else {
            out[i] = median9(col[mirror_index(a, n)], col[mirror_index(a + 1, n)], col[mirror_index(a + 2, n)],
                             col[mirror_index(a + 3, n)], col[mirror_index(a + 4, n)], col[mirror_index(a + 5, n)],
                             col[mirror_index(a + 6, n)], col[mirror_index(a + 7, n)], col[mirror_index(a + 8, n)]);
        }
    }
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
    if (size == 9 && nranks > 0) {
        for (r = 0; r < nranks && ranks[r] == 4; r++)
            ;
        if (r == nranks) {   /* medians of 9 only (the residual's) */
            for (c = 0; c < k; c++)
                for (r = 0; r < nranks; r++)
                    running_median9(n, x + c * n, out + (r * k + c) * n);
            return 0;
        }
    }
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
            if (size <= SHORT_WINDOW) {
                /* slide `in` from gone's place to its own, shifting the values passed */
                long p = pout;
                if (in >= gone)
                    for (; p + 1 < size && window[p + 1] < in; p++)
                        window[p] = window[p + 1];
                else
                    for (; p > 0 && window[p - 1] > in; p--)
                        window[p] = window[p - 1];
                window[p] = in;
            } else if (in >= gone) {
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
