/* The glitch screen's arithmetic around its running ranks (aligner_glitch_scores.h): the
 * residual's magnitude, the local scale and the scores, each one loop over the values
 * where numpy makes one pass (and one temporary) per operation. */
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
