/* The local-level model's Kalman recursion over a series of stretch estimates, for a grid of
 * ratios at once: the bias-instability pass's likelihood (aligner/diagnostics/instability.py,
 * local_level_loglik; built alone by aligner/diagnostics/level_c.py). */
#ifndef ALIGNER_LEVEL_H
#define ALIGNER_LEVEL_H

/* For each of the a series (series s: y[s*m + j], var[s*m + j], dur[s*m + j] for the m
 * stretches j, dt[s*(m-1) + j] the time between stretches j and j+1) and each of its k
 * ratios r[s*k + i] (q^2 / c), the local-level filter started at the first stretch:
 *   x = y_0, p = var_0 + r dur_0 / 12; for j = 1 .. m-1:
 *   p += r dt_j-1, s = p + var_j + r dur_j / 12, nu = y_j - x,
 *   ssq += nu^2 / s, logdet += log(s), g = p / s, x += g nu, p = (1 - g) p;
 * ssq and logdet written to ssq[s*k + i], logdet[s*k + i]. The operations and their order
 * are those of the numpy recursion, element by element, so the numbers are the same when
 * the compiler does not fuse a multiply and an add (GCC in -std=c99, as aligner.core.cbuild
 * builds). x, p: k doubles of scratch each (no allocation here).
 * Returns 0, or -1 for m < 1, a < 0 or k < 0 (nothing written). */
int aligner_local_level(long m, long a, long k, const double *y, const double *var, const double *dt,
                        const double *dur, const double *r, double *ssq, double *logdet, double *x, double *p);

#endif
