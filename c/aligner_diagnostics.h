/* Compiled loops of the result's diagnostics (aligner/diagnostics/compiled.py builds this file
 * alone; the numpy paths stand in when it cannot be built): the bias-instability pass's
 * local-level recursion (aligner/diagnostics/instability.py, local_level_loglik) and the Allan
 * correction's lagged products (aligner/diagnostics/consistency.py, lagged_means). Each does
 * the numpy path's operations in its order, so the numbers are the same when the compiler
 * does not fuse a multiply and an add (GCC in -std=c99, as aligner.core.cbuild builds; clang
 * is told so by a pragma). */
#ifndef ALIGNER_DIAGNOSTICS_H
#define ALIGNER_DIAGNOSTICS_H

#include <stdint.h>

/* the stretches between renormalisations of aligner_local_level's product of fractions
 * (each fraction at least 1/2: the product stays above 2^-512, far from underflow) */
#define ALIGNER_LOCAL_LEVEL_RENORM 512

/* For each of the a series (series s: y[s*m + j], var[s*m + j], dur[s*m + j] for the m
 * stretches j, dt[s*(m-1) + j] the time between stretches j and j+1) and each of its k
 * ratios r[s*k + i] (q^2 / c), the local-level filter started at the first stretch:
 *   x = y_0, p = var_0 + r dur_0 / 12, f = 1, e = 0; for j = 1 .. m-1:
 *   p += r dt_j-1, s = p + var_j + r dur_j / 12, nu = y_j - x,
 *   ssq += nu^2 / s, (fs, es) = frexp(s), f *= fs, e += es, g = p / s, x += g nu,
 *   p = (1 - g) p; and after stretch j a multiple of ALIGNER_LOCAL_LEVEL_RENORM:
 *   (ff, ef) = frexp(f), f = ff, e += ef;
 * ssq written to ssq[s*k + i], logdet = the sum of log s = e LN2_HI + (log(f) + e LN2_LO)
 * (ln 2 = LN2_HI + LN2_LO, aligner_diagnostics.c) to logdet[s*k + i]: one logarithm per
 * series and ratio instead of one per stretch. x, p, prod, sb: k doubles of scratch each,
 * ebits, fbits: k uint64_t each (no allocation here; none of them may overlap another
 * argument). Returns 0, or -1 for m < 1, a < 0 or k < 0 (nothing written). */
int aligner_local_level(long m, long a, long k, const double *y, const double *var, const double *dt,
                        const double *dur, const double *r, double *ssq, double *logdet, double *x, double *p,
                        double *prod, double *sb, uint64_t *ebits, uint64_t *fbits);

/* sums[(l-1)*m + j] = sum over i = 0 .. n-1-l of d[i*m + j] d[(i+l)*m + j], for the lags
 * l = 1 .. lags and the m columns of d (n rows, row-major), each sum added in order of i
 * from its first product (as numpy sums a C-ordered array along its first axis).
 * Returns 0, or -1 for m < 0, lags < 1 or n <= lags (nothing written). */
int aligner_lagged_sums(long n, long m, long lags, const double *d, double *sums);

#endif
