/* The glitch screen's scores where only those above a level are read (aligner/records/
 * glitches.py axis_scores with a level): exact where they are above it, a bound at or
 * below it elsewhere, without the running ranks of every sample. */
#ifndef ALIGNER_GLITCH_LEVEL_H
#define ALIGNER_GLITCH_LEVEL_H

/* scores (k columns of n, laid out as a) of a (values >= 0, no NaN): on every sample whose
 * score a / max(scale, floor[c]) (aligner_glitch_scale_scores's, its operations) is above
 * `level`, that score bit for bit; on every other sample a number at or below `level` (an
 * upper bound of its score); 0 on the first and last `edge` samples. scale needs the
 * running ranks med_rank and upper_rank among `size` values (scipy's mode="mirror");
 * they are bounded from below by counting, per window, the values above a few levels of
 * the column (a sliding histogram), and a rank is found (selected from the window's
 * values) only on the samples that bound leaves above `level`; a column with many such
 * samples takes aligner_running_ranks whole. work, iwork: the doubles and ints
 * aligner_glitch_level_scores_scratch gives. Returns 0, or -1 for size > n, size < 1, a
 * rank outside 0..size-1, 2 * edge > n, mad_to_sigma or upper_to_sigma not > 0, a floor
 * not > 0 (the bound needs a positive divisor) or level not >= 0. */
int aligner_glitch_level_scores(long n, long k, const double *a, long size, long med_rank, long upper_rank,
                                double mad_to_sigma, double upper_to_sigma, const double *floor, long edge,
                                double level, double *scores, double *work, int *iwork);

/* The scratch aligner_glitch_level_scores needs for n samples and a window of `size`. */
void aligner_glitch_level_scores_scratch(long n, long size, long *doubles, long *ints);

/* aligner_glitch_level_scores of a = |x - m| (aligner_glitch_abs_residual: m the running
 * rank res_rank among res_size values) of the k columns of x (column c at x + c*n), in
 * one call: a kept in work. work, iwork: aligner_glitch_level_axis_scores_scratch's.
 * Returns 0, 1 when some a is NaN (an infinity in x: nothing else done, the caller's
 * numpy path takes it), or -1 for arguments either function refuses. */
int aligner_glitch_level_axis_scores(long n, long k, const double *x, long res_size, long res_rank, long size,
                                     long med_rank, long upper_rank, double mad_to_sigma, double upper_to_sigma,
                                     const double *floor, long edge, double level, double *scores, double *work,
                                     int *iwork);

/* The scratch aligner_glitch_level_axis_scores needs for k columns of n samples, a
 * residual's window of res_size and a scale's of `size`. */
void aligner_glitch_level_axis_scores_scratch(long n, long k, long res_size, long size, long *doubles, long *ints);

#endif
