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

#endif
