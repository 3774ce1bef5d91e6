/* The glitch screen's arithmetic around its running ranks (aligner_glitch_scores.h): the
 * residual's magnitude, the local scale and the scores, each one loop over the values
 * where numpy makes one pass (and one temporary) per operation; the linear interpolation
 * and step means of the screen's streams, the columns of a row-major array in one pass. */
#include "aligner_glitch_scores.h"

#include <math.h>

#include "aligner_rank.h"

int aligner_glitch_abs_residual(long n, long k, const double *x, long size, long rank, double *a, double *work,
                                int *iwork)
{
    long i;
    int nan = 0;
    if (aligner_running_ranks(n, k, x, size, 1, &rank, a, work, iwork) != 0)
        return -1;
    for (i = 0; i < n * k; i++) {
        /* numpy's cols - median, then abs (fabs: the sign bit cleared, as numpy's) */
        const double e = fabs(x[i] - a[i]);
        a[i] = e;
        nan |= e != e;
    }
    return nan;
}

int aligner_glitch_scale_scores(long n, long k, const double *a, long size, long med_rank, long upper_rank,
                                double mad_to_sigma, double upper_to_sigma, const double *floor, long edge,
                                double *scale, double *scores, double *ranks, double *work, int *iwork)
{
    const long want[2] = {med_rank, upper_rank};
    long c, i;
    if (edge < 0 || 2 * edge > n || aligner_running_ranks(n, k, a, size, 2, want, ranks, work, iwork) != 0)
        return -1;
    for (c = 0; c < k; c++) {
        const double *med = ranks + c * n, *upper = ranks + (k + c) * n, *ac = a + c * n;
        double *sc = scale + c * n, *out = scores + c * n;
        const double fl = floor[c];
        for (i = 0; i < n; i++) {
            /* numpy.maximum(mad_to_sigma * med, upper / upper_to_sigma), then
             * numpy.maximum(that, floor): the first operand where they are equal (the
             * values are >= +0 and not NaN, so equal ones are the same bits) */
            const double s = mad_to_sigma * med[i], u = upper[i] / upper_to_sigma;
            const double sigma = u > s ? u : s;
            sc[i] = sigma;
            out[i] = ac[i] / (fl > sigma ? fl : sigma);
        }
        for (i = 0; i < edge; i++) {
            out[i] = 0.0;
            out[n - 1 - i] = 0.0;
        }
    }
    return 0;
}


/* the j with t[j] <= v < t[j+1] (0 <= j < n-1), -1 below t[0], n - 1 at t[n-1], n above it
 * (numpy.interp's binary_search_with_guess), starting from the guess g */
static long interval(double v, const double *t, long n, long g)
{
    long lo = 0, hi = n - 1;
    if (v > t[n - 1])
        return n;
    if (v < t[0])
        return -1;
    if (g >= 0 && g < n - 1 && t[g] <= v) {
        if (v < t[g + 1])
            return g;
        if (g + 2 < n && v < t[g + 2])
            return g + 1;
        lo = g + 1;
    }
    /* t[lo] <= v, and v < t[hi] or hi == n - 1 with v <= t[hi] */
    if (v >= t[n - 1])
        return n - 1;
    while (hi - lo > 1) {
        const long mid = lo + (hi - lo) / 2;
        if (t[mid] <= v)
            lo = mid;
        else
            hi = mid;
    }
    return lo;
}

int aligner_glitch_interp(long n_to, const double *t_to, long n_from, const double *t_from, long k, const double *x,
                          int extrapolate, double *out)
{
    long i, c, j = 0;
    if (n_from < 2)
        return -1;
    for (i = 0; i < n_to; i++) {
        const double v = t_to[i];
        double *o = out + i * k;
        if (v != v) {
            for (c = 0; c < k; c++)
                o[c] = v;
            continue;
        }
        j = interval(v, t_from, n_from, j);
        if (j < 0 || j >= n_from) {
            const long a = j < 0 ? 0 : n_from - 2, end = j < 0 ? 0 : n_from - 1;
            for (c = 0; c < k; c++) {
                if (extrapolate) {
                    /* interp3: slope = (x[j] - x[i]) / (t[j] - t[i]); x[i] + (t - t[i]) slope */
                    const double slope = (x[(a + 1) * k + c] - x[a * k + c]) / (t_from[a + 1] - t_from[a]);
                    o[c] = x[a * k + c] + (v - t_from[a]) * slope;
                } else {
                    o[c] = x[end * k + c];
                }
            }
            j = j < 0 ? 0 : n_from - 2;
            continue;
        }
        if (j == n_from - 1 || t_from[j] == v) {
            for (c = 0; c < k; c++)
                o[c] = x[j * k + c];
            if (j == n_from - 1)
                j = n_from - 2;
            continue;
        }
        for (c = 0; c < k; c++) {
            const double y0 = x[j * k + c], y1 = x[(j + 1) * k + c];
            const double slope = (y1 - y0) / (t_from[j + 1] - t_from[j]);
            double r = slope * (v - t_from[j]) + y0;
            if (r != r) {
                r = slope * (v - t_from[j + 1]) + y1;
                if (r != r && y0 == y1)
                    r = y0;
            }
            o[c] = r;
        }
    }
    return 0;
}

int aligner_glitch_step_means(long m, const double *t_steps, long n, const double *t_from, long k, const double *x,
                              double *out, double *work)
{
    double *integral = work, *at = work + n * k;
    long i, j, c;
    if (n < 2 || m < 2)
        return -1;
    for (c = 0; c < k; c++)
        integral[c] = 0.0;
    for (i = 1; i < n; i++) {
        const double dt = t_from[i] - t_from[i - 1];
        for (c = 0; c < k; c++) {
            const double term = 0.5 * (x[i * k + c] + x[(i - 1) * k + c]) * dt;
            /* numpy.cumsum: its first value is the first term itself (-0.0 kept) */
            integral[i * k + c] = i == 1 ? term : integral[(i - 1) * k + c] + term;
        }
    }
    if (aligner_glitch_interp(m, t_steps, n, t_from, k, integral, 0, at) != 0)
        return -1;
    for (j = 0; j + 1 < m; j++) {
        const double dt = t_steps[j + 1] - t_steps[j];
        for (c = 0; c < k; c++)
            out[j * k + c] = (at[(j + 1) * k + c] - at[j * k + c]) / dt;
    }
    return 0;
}

/* the kth smallest of v[0..n-1] (no NaN), v reordered: every value before k is <= it */
static double select_kth(double *v, long n, long k)
{
    long lo = 0, hi = n - 1;
    while (hi > lo) {
        const double pivot = v[lo + (hi - lo) / 2];
        long i = lo, j = hi;
        while (i <= j) {
            while (v[i] < pivot)
                i++;
            while (v[j] > pivot)
                j--;
            if (i <= j) {
                const double t = v[i];
                v[i] = v[j];
                v[j] = t;
                i++;
                j--;
            }
        }
        if (k <= j)
            hi = j;
        else if (k >= i)
            lo = i;
        else
            break;
    }
    return v[k];
}

int aligner_glitch_quantum(long n, long k, const double *x, double *out, double *work)
{
    long i, c;
    for (c = 0; c < k; c++) {
        double least = HUGE_VAL, most = 0.0, med, floor_step, kept;
        long m = 0;
        for (i = 1; i < n; i++) {
            const double s = fabs(x[i * k + c] - x[(i - 1) * k + c]);
            if (s != s)
                return 1;
            if (s > 0.0 && s < least)
                least = s;
            if (s > most)
                most = s;
        }
        if (least == HUGE_VAL) {
            out[c] = 0.0;
            continue;
        }
        if (1e-9 * most < least) {
            out[c] = least;
            continue;
        }
        /* the median's case: the nonzero steps' median (numpy.median: the middle one, or
         * the mean of the two, (lo + hi) / 2), then the least step above 1e-9 x it */
        for (i = 1; i < n; i++) {
            const double s = fabs(x[i * k + c] - x[(i - 1) * k + c]);
            if (s > 0.0)
                work[m++] = s;
        }
        med = select_kth(work, m, m / 2);
        if (m % 2 == 0) {
            double lo = work[0];
            for (i = 1; i < m / 2; i++)
                if (work[i] > lo)
                    lo = work[i];
            med = (lo + med) / 2.0;
        }
        floor_step = 1e-9 * med;
        kept = HUGE_VAL;
        for (i = 0; i < m; i++)
            if (work[i] > floor_step && work[i] < kept)
                kept = work[i];
        out[c] = kept == HUGE_VAL ? 0.0 : kept;
    }
    return 0;
}

void aligner_glitch_matmul3(long m, const double *a, const double *b, double *out)
{
    long j;
    int i, c;
    for (j = 0; j < m; j++) {
        const double *aj = a + 9 * j, *bj = b + 9 * j;
        double *o = out + 9 * j;
        for (i = 0; i < 3; i++)
            for (c = 0; c < 3; c++) {
                double s = 0.0 + aj[3 * i] * bj[c];
                s += aj[3 * i + 1] * bj[3 + c];
                s += aj[3 * i + 2] * bj[6 + c];
                o[3 * i + c] = s;
            }
    }
}

void aligner_glitch_matvec3t(long m, const double *a, const double *b, double *out)
{
    long j;
    int i;
    for (j = 0; j < m; j++) {
        const double *aj = a + 9 * j, *bj = b + 3 * j;
        double *o = out + 3 * j;
        for (i = 0; i < 3; i++) {       /* column i of a_j */
            double s = 0.0 + aj[i] * bj[0];
            s += aj[3 + i] * bj[1];
            s += aj[6 + i] * bj[2];
            o[i] = s;
        }
    }
}


double aligner_glitch_median_norm(long n, const double *ref, double *work)
{
    long i;
    double hi, lo;
    for (i = 0; i < n; i++) {
        const double x = ref[3 * i], y = ref[3 * i + 1], z = ref[3 * i + 2];
        work[i] = sqrt(x * x + y * y + z * z);
        if (work[i] != work[i])
            return work[i];
    }
    hi = select_kth(work, n, n / 2);
    if (n % 2)
        return hi;
    /* the largest of the values before n / 2 (all <= hi) */
    lo = work[0];
    for (i = 1; i < n / 2; i++)
        if (work[i] > lo)
            lo = work[i];
    return (lo + hi) / 2.0;
}
