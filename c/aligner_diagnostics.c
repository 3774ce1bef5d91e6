/* Compiled loops of the result's diagnostics (aligner_diagnostics.h). */
#include "aligner_diagnostics.h"

#include <math.h>

#ifdef __clang__
#pragma STDC FP_CONTRACT OFF
#endif

/* stretch by stretch, the grid's ratios of one series in the inner loop (independent of
 * each other, so the divisions and logarithms of neighbouring ratios overlap) */
int aligner_local_level(long m, long a, long k, const double *y, const double *var, const double *dt,
                        const double *dur, const double *r, double *ssq, double *logdet, double *x, double *p)
{
    long s, i, j;
    if (m < 1 || a < 0 || k < 0)
        return -1;
    for (s = 0; s < a; s++) {
        const double *ys = y + s * m, *vs = var + s * m, *ds = dur + s * m, *ts = dt + s * (m - 1);
        const double *rs = r + s * k;
        double *qs = ssq + s * k, *ls = logdet + s * k;
        for (i = 0; i < k; i++) {
            x[i] = ys[0];
            p[i] = vs[0] + rs[i] * ds[0] / 12.0;
            qs[i] = 0.0;
            ls[i] = 0.0;
        }
        for (j = 1; j < m; j++) {
            const double yj = ys[j], vj = vs[j], dj = ds[j], tj = ts[j - 1];
            for (i = 0; i < k; i++) {
                const double pj = p[i] + rs[i] * tj;
                const double sj = pj + vj + rs[i] * dj / 12.0;
                const double nu = yj - x[i];
                const double g = pj / sj;
                qs[i] = qs[i] + nu * nu / sj;
                ls[i] = ls[i] + log(sj);
                x[i] = x[i] + g * nu;
                p[i] = (1.0 - g) * pj;
            }
        }
    }
    return 0;
}

/* row by row, every lag and column's running sum in the inner loops (lags x m independent
 * additions per row); the rows whose partner d[i + l] is past the end leave lag l */
int aligner_lagged_sums(long n, long m, long lags, const double *d, double *sums)
{
    long i, l, j;
    if (m < 0 || lags < 1 || n <= lags)
        return -1;
    for (l = 1; l <= lags; l++)
        for (j = 0; j < m; j++)
            sums[(l - 1) * m + j] = d[j] * d[l * m + j];
    for (i = 1; i < n - 1; i++) {
        const double *di = d + i * m;
        const long top = (n - 1 - i < lags) ? n - 1 - i : lags;
        for (l = 1; l <= top; l++) {
            const double *dl = di + l * m;
            double *sl = sums + (l - 1) * m;
            for (j = 0; j < m; j++)
                sl[j] = sl[j] + di[j] * dl[j];
        }
    }
    return 0;
}
