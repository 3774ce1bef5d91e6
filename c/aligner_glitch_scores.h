/* The glitch screen's per-sample arithmetic around its running ranks (aligner/records/
 * glitches.py axis_scores), in one pass each, for the compiled path of
 * aligner/records/running_ranks.py: the same IEEE operations in the same order as the
 * numpy path, so the same numbers bit for bit. */
#ifndef ALIGNER_GLITCH_SCORES_H
#define ALIGNER_GLITCH_SCORES_H

/* a = |x - m| per value of the k columns of x (column c at x + c*n, n samples), m the
 * running rank `rank` among `size` values (aligner_running_ranks: the median of 9 for the
 * screen). a: k*n doubles, laid out as x; work, iwork: aligner_running_ranks_scratch's.
 * Returns 0, 1 when some a is NaN (an infinity in x: the caller's order statistics of a
 * then take their NaN path), or -1 for arguments aligner_running_ranks refuses. */
int aligner_glitch_abs_residual(long n, long k, const double *x, long size, long rank, double *a, double *work,
                                int *iwork);

/* From a (k columns of n values >= 0, no NaN): scale = max(mad_to_sigma x med,
 * upper / upper_to_sigma), med and upper the running ranks med_rank and upper_rank among
 * `size` values; scores = a / max(scale, floor[c]) per column c, 0 on the first and last
 * `edge` samples. ranks: 2*k*n doubles of scratch (scale may be ranks and scores
 * ranks + k*n: each value is read before it is written); work, iwork: aligner_running_ranks_scratch's
 * for k columns and 2 ranks. Returns 0, or -1 for arguments aligner_running_ranks refuses
 * or 2 * edge > n. */
int aligner_glitch_scale_scores(long n, long k, const double *a, long size, long med_rank, long upper_rank,
                                double mad_to_sigma, double upper_to_sigma, const double *floor, long edge,
                                double *scale, double *scores, double *ranks, double *work, int *iwork);

/* out (n_to, k) = x (n_from, k), sampled at the increasing t_from, interpolated linearly to
 * t_to (n_to,), row-major: numpy.interp's arithmetic per column (the interval with
 * t_from[j] <= t < t_from[j+1], slope (x[j+1] - x[j]) / (t_from[j+1] - t_from[j]),
 * slope (t - t_from[j]) + x[j], the other end tried when that is NaN; x[j] at a t_from[j]).
 * Beyond the ends: extrapolate != 0, the line through the two end samples
 * (x[0] + (t - t_from[0]) slope, x[n-2] + (t - t_from[n-2]) slope: the screen's interp3);
 * else the end value (numpy.interp's default). A NaN t gives NaN. Returns 0, or -1 for
 * n_from < 2. */
int aligner_glitch_interp(long n_to, const double *t_to, long n_from, const double *t_from, long k, const double *x,
                          int extrapolate, double *out);

/* out (m-1, k): the mean of x (n, k), sampled at the increasing t_from, over each step
 * [t_steps[j], t_steps[j+1]] of t_steps (m,): the difference of x's running trapezoid
 * integral (numpy.cumsum of 0.5 (x[i+1] + x[i]) (t_from[i+1] - t_from[i]) from 0, held at
 * the ends as numpy.interp holds it) over the step's length, row-major; numpy's operations
 * in their order (aligner/records/glitch_rates.py step_means; the steps outside t_from's
 * span are the caller's). work: n*k + m*k doubles. Returns 0, or -1 for n < 2 or m < 2. */
int aligner_glitch_step_means(long m, const double *t_steps, long n, const double *t_from, long k, const double *x,
                              double *out, double *work);

/* out (k,): per column of x (n, k) row-major, n >= 2, glitch_stats.quantum's numbers: the
 * least nonzero |x[i+1] - x[i]| above 1e-9 x the median of the nonzero ones (numpy.median:
 * the middle one, or (lo + hi) / 2), 0 for a column without one; the median not needed
 * when 1e-9 x the largest step is below the least nonzero one (that one is the answer).
 * work: n doubles. Returns 0, or 1 when a step is NaN (the caller takes numpy's path). */
int aligner_glitch_quantum(long n, long k, const double *x, double *out, double *work);

/* out (m, 3, 3) = a_j b_j of a, b (m, 3, 3) row-major: per element 0.0 + a_i0 b_0k, then
 * + a_i1 b_1k, then + a_i2 b_2k (numpy.einsum("kij,kjl->kil")'s order). */
void aligner_glitch_matmul3(long m, const double *a, const double *b, double *out);

/* out (m, 3) = a_j^T b_j of a (m, 3, 3) and b (m, 3) row-major: per element 0.0 + a_0i b_0,
 * then + a_1i b_1, then + a_2i b_2 (numpy.einsum("kji,kj->ki")'s order; its untransposed
 * "kij,kj->ki" sums in another, SIMD, order, and is not done here). */
void aligner_glitch_matvec3t(long m, const double *a, const double *b, double *out);

/* The median of the row norms sqrt(x^2 + y^2 + z^2) of ref (n, 3) row-major, n >= 1
 * (numpy.median: the middle value, or the mean of the two middle ones, (lo + hi) / 2);
 * work: n doubles. Returns NaN when a norm is NaN (numpy.median's answer). */
double aligner_glitch_median_norm(long n, const double *ref, double *work);

#endif
