/* Compiled loops of the result's diagnostics (aligner_diagnostics.h). */
#include "aligner_diagnostics.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#ifdef __clang__
#pragma STDC FP_CONTRACT OFF
#endif

/* ln 2 in two parts (fdlibm's): the high one with 32 significant bits, so that its product
 * with an exponent sum below 2^21 in magnitude is exact */
#define LN2_HI 6.93147180369123816490e-01
#define LN2_LO 1.90821492927058770002e-10

/* v = f 2^e with f in [0.5, 1), as frexp splits it; e added to *e */
static double split_exponent(double v, double *e)
{
    int ie;
    const double f = frexp(v, &ie);
    *e += (double)ie;
    return f;
}

/* the filter's step for ratio i of one stretch, s kept in sb[i] */
#define LOCAL_LEVEL_STEP(i) do {                                   \
        const double pj = p[i] + rs[i] * tj;                       \
        const double sj = pj + vj + rs[i] * dj / 12.0;             \
        const double nu = yj - x[i];                               \
        const double g = pj / sj;                                  \
        qs[i] = qs[i] + nu * nu / sj;                              \
        sb[i] = sj;                                                \
        x[i] = x[i] + g * nu;                                      \
        p[i] = (1.0 - g) * pj;                                     \
    } while (0)

/* s's bits in fbits[i]: its biased exponent ex (with the sign bit: 0 .. 0xfff) added to
 * ebits[i], fbits[i] left with the fraction's bits (exponent 1022: the fraction in
 * [0.5, 1)). Unless ex is 1 .. 0x7fe (a positive normal s), bit 62 or 63 of ebits[i] is
 * set: ex + 1 has bit 11 or 12 set for ex >= 0x7ff, ex - 1 has bit 12 (and those above)
 * set for ex = 0, shifted up by 51. A sum of exponents reaches 2^62 only after 2^50
 * stretches, so a bit set stays set and none is set otherwise. */
#define SPLIT_BITS(i) do {                                                           \
        const uint64_t b = fbits[i], ex = b >> 52;                                   \
        const uint64_t odd = ((ex + 1u) & 0x1800u) | ((ex - 1u) & ~(uint64_t)0xfffu); \
        ebits[i] = (ebits[i] + ex) | (odd << 51);                                    \
        fbits[i] = (b & 0x000fffffffffffffull) | 0x3fe0000000000000ull;              \
    } while (0)

/* one series's recursion over its k ratios, stretch by stretch, the ratios in the inner
 * loops. Two passes per stretch: the filter's arithmetic, s kept in sb (loops with no call
 * in them, that the compiler can run W ratios at a time: UNROLL writes W of a statement,
 * one vector of W per iteration, the last k % W after); then s's bits split into its
 * fraction (multiplied into prod) and biased exponent (added to ebits, the sum of the
 * exponents plus 1022 per stretch). A zero, subnormal, negative, infinite or NaN s sets
 * bit 62 or 63 of its ratio's ebits: the series is then redone by local_level_frexp.
 * The function NAME returns whether one did (0 or 1); ATTR its attributes (a target). */
#define PROD_STEP(i) (prod[i] = prod[i] * sb[i])
#define UNROLL2(S, i) do { S(i); S((i) + 1); } while (0)
#define UNROLL4(S, i) do { S(i); S((i) + 1); S((i) + 2); S((i) + 3); } while (0)
#define DEFINE_LOCAL_LEVEL_BITS(NAME, ATTR, W, UNROLL)                                                   \
    ATTR static int NAME(long m, long k, const double *ys, const double *vs, const double *ts,           \
                         const double *ds, const double *rs, double *restrict qs, double *restrict ls,   \
                         double *restrict x, double *restrict p, double *restrict prod,                  \
                         double *restrict sb, uint64_t *restrict ebits, uint64_t *restrict fbits)        \
    {                                                                                                    \
        long i, j;                                                                                       \
        uint64_t odd = 0;                                                                                \
        for (j = 1; j < m; j++) {                                                                        \
            const double yj = ys[j], vj = vs[j], dj = ds[j], tj = ts[j - 1];                             \
            for (i = 0; i + (W - 1) < k; i += W)                                                         \
                UNROLL(LOCAL_LEVEL_STEP, i);                                                             \
            for (; i < k; i++)                                                                           \
                LOCAL_LEVEL_STEP(i);                                                                     \
            memcpy(fbits, sb, (size_t)k * sizeof *fbits);                                                \
            for (i = 0; i + (W - 1) < k; i += W)                                                         \
                UNROLL(SPLIT_BITS, i);                                                                   \
            for (; i < k; i++)                                                                           \
                SPLIT_BITS(i);                                                                           \
            memcpy(sb, fbits, (size_t)k * sizeof *sb);                                                   \
            for (i = 0; i + (W - 1) < k; i += W)                                                         \
                UNROLL(PROD_STEP, i);                                                                    \
            for (; i < k; i++)                                                                           \
                PROD_STEP(i);                                                                            \
            if (j % ALIGNER_LOCAL_LEVEL_RENORM == 0)                                                     \
                for (i = 0; i < k; i++)                                                                  \
                    prod[i] = split_exponent(prod[i], &ls[i]);                                           \
        }                                                                                                \
        for (i = 0; i < k; i++)                                                                          \
            odd |= ebits[i] >> 62;                                                                       \
        if (odd)                                                                                         \
            return 1;                                                                                    \
        for (i = 0; i < k; i++)                                                                          \
            ls[i] = ls[i] + ((double)ebits[i] - 1022.0 * (double)(m - 1));                               \
        return 0;                                                                                        \
    }

/* two ratios at a time (SSE2's vectors, every x86-64; elsewhere what the compiler makes of it) */
DEFINE_LOCAL_LEVEL_BITS(local_level_bits_two, , 2, UNROLL2)

#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
/* four ratios at a time, compiled for AVX2 (256-bit vectors: four divisions an instruction
 * where SSE2 does two) and run where the processor has it (local_level_bits asks): the
 * same IEEE operations on each element in the same order (AVX2 brings no fused
 * multiply-add, and the builds pass -ffp-contract=off), so the same numbers */
#define ALIGNER_DIAGNOSTICS_AVX2 1
DEFINE_LOCAL_LEVEL_BITS(local_level_bits_four, __attribute__((target("avx2"))), 4, UNROLL4)
#endif

/* local_level_bits_four where the processor has AVX2, else local_level_bits_two */
static int local_level_bits(long m, long k, const double *ys, const double *vs, const double *ts,
                            const double *ds, const double *rs, double *restrict qs, double *restrict ls,
                            double *restrict x, double *restrict p, double *restrict prod,
                            double *restrict sb, uint64_t *restrict ebits, uint64_t *restrict fbits)
{
#ifdef ALIGNER_DIAGNOSTICS_AVX2
    if (__builtin_cpu_supports("avx2"))
        return local_level_bits_four(m, k, ys, vs, ts, ds, rs, qs, ls, x, p, prod, sb, ebits, fbits);
#endif
    return local_level_bits_two(m, k, ys, vs, ts, ds, rs, qs, ls, x, p, prod, sb, ebits, fbits);
}

/* the same recursion with s split by frexp (any s); ls the exponents' sum */
static void local_level_frexp(long m, long k, const double *ys, const double *vs, const double *ts,
                              const double *ds, const double *rs, double *qs, double *ls, double *x, double *p,
                              double *prod)
{
    long i, j;
    for (j = 1; j < m; j++) {
        const double yj = ys[j], vj = vs[j], dj = ds[j], tj = ts[j - 1];
        for (i = 0; i < k; i++) {
            const double pj = p[i] + rs[i] * tj;
            const double sj = pj + vj + rs[i] * dj / 12.0;
            const double nu = yj - x[i];
            const double g = pj / sj;
            qs[i] = qs[i] + nu * nu / sj;
            prod[i] = prod[i] * split_exponent(sj, &ls[i]);
            x[i] = x[i] + g * nu;
            p[i] = (1.0 - g) * pj;
        }
        if (j % ALIGNER_LOCAL_LEVEL_RENORM == 0)
            for (i = 0; i < k; i++)
                prod[i] = split_exponent(prod[i], &ls[i]);
    }
}

static void local_level_start(long k, const double *ys, const double *vs, const double *ds, const double *rs,
                              double *qs, double *ls, double *x, double *p, double *prod, uint64_t *ebits)
{
    long i;
    for (i = 0; i < k; i++) {
        x[i] = ys[0];
        p[i] = vs[0] + rs[i] * ds[0] / 12.0;
        qs[i] = 0.0;
        ls[i] = 0.0;             /* the exponents' sum until the end */
        prod[i] = 1.0;
        ebits[i] = 0;
    }
}

/* series by series; the sum of log s kept as the product of the fractions of s and the sum
 * of their exponents (no logarithm in the loops), one log per ratio at the end */
int aligner_local_level(long m, long a, long k, const double *y, const double *var, const double *dt,
                        const double *dur, const double *r, double *ssq, double *logdet, double *x, double *p,
                        double *prod, double *sb, uint64_t *ebits, uint64_t *fbits)
{
    long s, i;
    if (m < 1 || a < 0 || k < 0)
        return -1;
    for (s = 0; s < a; s++) {
        const double *ys = y + s * m, *vs = var + s * m, *ds = dur + s * m, *ts = dt + s * (m - 1);
        const double *rs = r + s * k;
        double *qs = ssq + s * k, *ls = logdet + s * k;
        local_level_start(k, ys, vs, ds, rs, qs, ls, x, p, prod, ebits);
        if (local_level_bits(m, k, ys, vs, ts, ds, rs, qs, ls, x, p, prod, sb, ebits, fbits) != 0) {
            local_level_start(k, ys, vs, ds, rs, qs, ls, x, p, prod, ebits);
            local_level_frexp(m, k, ys, vs, ts, ds, rs, qs, ls, x, p, prod);
        }
        for (i = 0; i < k; i++)
            ls[i] = ls[i] * LN2_HI + (log(prod[i]) + ls[i] * LN2_LO);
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
