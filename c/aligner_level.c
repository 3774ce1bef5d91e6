/* The local-level model's Kalman recursion (aligner_level.h): stretch by stretch, the grid's
 * ratios of one series in the inner loop (independent of each other, so the divisions and
 * logarithms of neighbouring ratios overlap). */
#include "aligner_level.h"

#include <math.h>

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
