/* The glitch screen's scores where only those above a level are read (aligner_glitch_level.h).
 *
 * The scale of a sample is max(mad_to_sigma x med, upper / upper_to_sigma), med and upper
 * two order statistics of the window around it. A rank r among `size` values is at least
 * v when at least size - r of them are at least v (at most r below it), so counting, per
 * window, the values at or above a few fixed levels gives a lower bound of each rank: the
 * highest level with enough values at or above it. A lower bound of the scale gives an
 * upper bound of the score (the same operations on smaller operands: IEEE rounding is
 * monotone), and a sample whose bound is at or below the level is done; the others, a few
 * in a thousand on Gaussian noise, have their two ranks selected from their window. The
 * counts come from a histogram of the window over the levels, one value in and one out
 * per sample. */
#include "aligner_glitch_level.h"

#include "aligner_glitch_scores.h"
#include "aligner_rank.h"

/* the levels a window's values are counted against: the values of the column at these
 * fractions of its order (of a sample of at most SAMPLE_MAX values: any levels give a
 * valid bound, ones near the window's ranks a close one); 15, so that a value's level is
 * four comparisons (level_of) */
#define LEVELS 15
#define SAMPLE_MAX 128
static const double FRACTIONS[LEVELS] = {0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7,
                                         0.75, 0.8, 0.84, 0.87, 0.9, 0.93, 0.96};
/* the samples bounded together: the values every window of a run of BLOCK samples holds
 * (a window less BLOCK - 1 values) are counted once for the run */
#define BLOCK 32
/* a sample left above the level costs about as much as this many samples of the running
 * ranks (its window copied, two selections): a column with more such samples than n /
 * CANDIDATE_COST takes the running ranks whole */
#define CANDIDATE_COST 32

/* the k-th smallest (0-based) of w[0..m-1], w reordered (Wirth's selection: Hoare's
 * partition about w[k] until it holds k's place; equal values go to either side) */
static double select_rank(double *w, long m, long k)
{
    long lo = 0, hi = m - 1;
    while (lo < hi) {
        const double x = w[k];
        long i = lo, j = hi;
        do {
            while (w[i] < x)
                i++;
            while (x < w[j])
                j--;
            if (i <= j) {
                const double t = w[i];
                w[i] = w[j];
                w[j] = t;
                i++;
                j--;
            }
        } while (i <= j);
        if (j < k)
            lo = i;
        if (k < i)
            hi = j;
    }
    return w[k];
}

static void sort_values(double *v, long m)
{
    long i, p;
    for (i = 1; i < m; i++) {
        const double x = v[i];
        for (p = i; p > 0 && v[p - 1] > x; p--)
            v[p] = v[p - 1];
        v[p] = x;
    }
}

/* how many of the levels lv[0..14] (ascending) v is at or above: a binary search of
 * four comparisons */
static int level_of(const double *lv, double v)
{
    int p = 0;
    p += (v >= lv[p + 7]) ? 8 : 0;
    p += (v >= lv[p + 3]) ? 4 : 0;
    p += (v >= lv[p + 1]) ? 2 : 0;
    p += (v >= lv[p]) ? 1 : 0;
    return p;
}

/* aligner_glitch_scale_scores's score from the two ranks: numpy.maximum(mad_to_sigma x
 * med, upper / upper_to_sigma), then a / numpy.maximum(that, floor), the same operations */
static double score_of(double a, double med, double upper, double mad_to_sigma, double upper_to_sigma, double fl)
{
    const double s = mad_to_sigma * med, u = upper / upper_to_sigma;
    const double sigma = u > s ? u : s;
    return a / (fl > sigma ? fl : sigma);
}

void aligner_glitch_level_scores_scratch(long n, long size, long *doubles, long *ints)
{
    long rd, ri;
    aligner_running_ranks_scratch(n, size, 2, &rd, &ri);
    *doubles = (n + size) + size + SAMPLE_MAX + 2 * n + rd;
    *ints = (n + size) + ri;
}

int aligner_glitch_level_scores(long n, long k, const double *a, long size, long med_rank, long upper_rank,
                                double mad_to_sigma, double upper_to_sigma, const double *floor, long edge,
                                double level, double *scores, double *work, int *iwork)
{
    const long want[2] = {med_rank, upper_rank};
    const long total = n + size - 1, left = size / 2;
    const long need_med = size - med_rank, need_up = size - upper_rank;
    double *ext = work, *win = ext + (n + size), *sample = win + size, *ranks = sample + SAMPLE_MAX;
    double *rwork = ranks + 2 * n;
    int *lev = iwork, *riwork = iwork + (n + size);
    const long blk = size / 4 < BLOCK ? (size / 4 > 1 ? size / 4 : 1) : BLOCK;
    double lv[LEVELS];
    long c, i, j, l;
    if (n < 1 || k < 0 || size < 1 || size > n || med_rank < 0 || med_rank >= size || upper_rank < 0 ||
        upper_rank >= size || edge < 0 || 2 * edge > n || !(mad_to_sigma > 0.0) || !(upper_to_sigma > 0.0) ||
        !(level >= 0.0))
        return -1;
    for (c = 0; c < k; c++)
        if (!(floor[c] > 0.0))
            return -1;
    for (c = 0; c < k; c++) {
        const double *ac = a + c * n, fl = floor[c];
        double *out = scores + c * n;
        const long stride = (n + SAMPLE_MAX - 1) / SAMPLE_MAX;
        long m = 0, hist[LEVELS + 1], candidates = 0;
        long lo = 0, hi = 0, i0;
        for (j = 0; j < total; j++)
            ext[j] = ac[aligner_mirror_index(j - left, n)];
        for (i = 0; i < n; i += stride)
            sample[m++] = ac[i];
        sort_values(sample, m);
        for (l = 0; l < LEVELS; l++)            /* ascending: the fractions are */
            lv[l] = sample[(long)(FRACTIONS[l] * (double)(m - 1))];
        for (j = 0; j < total; j++)
            lev[j] = level_of(lv, ext[j]);
        for (l = 0; l <= LEVELS; l++)
            hist[l] = 0;
        for (i = 0; i < edge; i++) {
            out[i] = 0.0;
            out[n - 1 - i] = 0.0;
        }
        /* the runs of samples i0 .. i1 - 1: every one's window ext[i .. i + size - 1] holds
         * ext[i1 - 1 .. i0 + size - 1], whose histogram over the levels (hist, of
         * ext[lo .. hi - 1]) bounds all their ranks */
        for (i0 = edge; i0 < n - edge; i0 += blk) {
            const long i1 = i0 + blk < n - edge ? i0 + blk : n - edge;
            double vm = 0.0, vu = 0.0, bs, bu, b, d;
            long above = 0;
            int found_med = 0, found_up = 0;
            while (hi < i0 + size)
                hist[lev[hi++]]++;
            while (lo < i1 - 1)
                hist[lev[lo++]]--;
            /* above: the values at or above level l - 1 (values >= 0: a rank is at least
             * 0 when no level has enough) */
            for (l = LEVELS; l >= 1 && !(found_med & found_up); l--) {
                above += hist[l];
                if (!found_med && above >= need_med) {
                    vm = lv[l - 1];
                    found_med = 1;
                }
                if (!found_up && above >= need_up) {
                    vu = lv[l - 1];
                    found_up = 1;
                }
            }
            bs = mad_to_sigma * vm;
            bu = vu / upper_to_sigma;
            b = bu > bs ? bu : bs;
            d = fl > b ? fl : b;
            for (i = i0; i < i1; i++) {
                const double bound = ac[i] / d;
                const int above_level = !(bound <= level);
                out[i] = above_level ? -1.0 : bound;     /* -1: to be found (every bound is >= 0) */
                candidates += above_level;
            }
        }
        if (candidates * CANDIDATE_COST > n) {
            if (aligner_running_ranks(n, 1, ac, size, 2, want, ranks, rwork, riwork) != 0)
                return -1;
            for (i = edge; i < n - edge; i++)
                out[i] = score_of(ac[i], ranks[i], ranks[n + i], mad_to_sigma, upper_to_sigma, fl);
            continue;
        }
        for (i = edge; i < n - edge && candidates > 0; i++) {
            double med, upper;
            if (!(out[i] < 0.0))
                continue;
            for (j = 0; j < size; j++)
                win[j] = ext[i + j];
            med = select_rank(win, size, med_rank);
            upper = select_rank(win, size, upper_rank);
            out[i] = score_of(ac[i], med, upper, mad_to_sigma, upper_to_sigma, fl);
            candidates--;
        }
    }
    return 0;
}

void aligner_glitch_level_axis_scores_scratch(long n, long k, long res_size, long size, long *doubles, long *ints)
{
    long rd, ri, ld, li;
    aligner_running_ranks_scratch(n, res_size, 1, &rd, &ri);
    aligner_glitch_level_scores_scratch(n, size, &ld, &li);
    *doubles = k * n + (rd > ld ? rd : ld);
    *ints = ri > li ? ri : li;
}

int aligner_glitch_level_axis_scores(long n, long k, const double *x, long res_size, long res_rank, long size,
                                     long med_rank, long upper_rank, double mad_to_sigma, double upper_to_sigma,
                                     const double *floor, long edge, double level, double *scores, double *work,
                                     int *iwork)
{
    double *a = work;
    int rc;
    if (n < 1 || k < 0)
        return -1;
    rc = aligner_glitch_abs_residual(n, k, x, res_size, res_rank, a, work + k * n, iwork);
    if (rc != 0)
        return rc;
    return aligner_glitch_level_scores(n, k, a, size, med_rank, upper_rank, mad_to_sigma, upper_to_sigma, floor,
                                       edge, level, scores, work + k * n, iwork);
}
