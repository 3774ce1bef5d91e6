/* Running order statistics over a sliding window (aligner_rank.h). A window of up to
 * SHORT_WINDOW values is kept sorted, one value out and one in per sample by sliding the
 * new value into place (the median of 9 by a selection network); a longer one (the glitch
 * screen's 201) by the block algorithm below: a sort per block of `size` values and O(1)
 * linked-list steps per sample, not O(size) moves. */
#include "aligner_rank.h"

#include <limits.h>
#include <math.h>

/* up to this size the window is kept sorted and the new value slid into place one value
 * at a time (a few moves); above it, the block algorithm (block_ranks) */
#define SHORT_WINDOW 32

/* first position in w[0..m-1] (sorted, m >= 1) whose value is not below v; the
 * halving written without a branch on the data (a conditional move), as the values
 * are noise and a branch on them would be mispredicted half the time */
static long lower_bound(const double *w, long m, double v)
{
    const double *base = w;
    while (m > 1) {
        long half = m / 2;
        base = (base[half - 1] < v) ? base + half : base;
        m -= half;
    }
    return (base - w) + (*base < v);
}

/* the median of p[0..8], by the 19-exchange selection network (Paeth; Devillard's
 * opt_med9): minima and maxima written as SSE2's minsd / maxsd read them (a < b ? a : b,
 * a > b ? a : b), so compiled without a branch and exact (one of the values; two equal
 * values both come out as b: the same number), several times faster than a sorted window
 * of 9 moved one value at a time */
#define SORT2(a, b)                       \
    do {                                  \
        double lo_ = a < b ? a : b;       \
        double hi_ = a > b ? a : b;       \
        a = lo_;                          \
        b = hi_;                          \
    } while (0)
static double median9(double p0, double p1, double p2, double p3, double p4, double p5, double p6, double p7,
                      double p8)
{
    SORT2(p1, p2); SORT2(p4, p5); SORT2(p7, p8);
    SORT2(p0, p1); SORT2(p3, p4); SORT2(p6, p7);
    SORT2(p1, p2); SORT2(p4, p5); SORT2(p7, p8);
    SORT2(p0, p3); SORT2(p5, p8); SORT2(p4, p7);
    SORT2(p3, p6); SORT2(p1, p4); SORT2(p2, p5);
    SORT2(p4, p7); SORT2(p4, p2); SORT2(p6, p4);
    SORT2(p4, p2);
    (void)p0; (void)p1; (void)p3; (void)p5; (void)p6; (void)p7; (void)p8;
    return p4;
}

/* running median of 9 (every rank asked for is 4): median9 per sample */
static void running_median9(long n, const double *col, double *out)
{
    long i;
    for (i = 0; i < n; i++) {
        const long a = i - 4;
        if (a >= 0 && a + 8 < n) {
            const double *q = col + a;
            out[i] = median9(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8]);
        } else {
            out[i] = median9(col[aligner_mirror_index(a, n)], col[aligner_mirror_index(a + 1, n)], col[aligner_mirror_index(a + 2, n)],
                             col[aligner_mirror_index(a + 3, n)], col[aligner_mirror_index(a + 4, n)], col[aligner_mirror_index(a + 5, n)],
                             col[aligner_mirror_index(a + 6, n)], col[aligner_mirror_index(a + 7, n)], col[aligner_mirror_index(a + 8, n)]);
        }
    }
}

/* --- windows longer than SHORT_WINDOW: the block algorithm -----------------------------
 * Suomela's sort-based running median ("Median filtering is equivalent to sorting",
 * 2014), for any ranks: the mirrored column is cut into blocks of `size` values; each
 * block is sorted once (a merge sort) into a doubly linked list in value order, and the
 * window, the last values of one block (A) and the first of the next (B), slides by
 * deleting A's oldest value from A's list and putting B's next value back into B's list
 * (B's list built whole, then emptied in reverse, so each value goes back in O(1)). Per
 * rank r, two pointers a (in A's list) and b (in B's list) mark the s smallest values of
 * the window (those before a and before b), s kept at r by moving the pointers one value
 * at a time: the r-th smallest is the smaller of a and b. O(log size) per sample for the
 * sort, O(1) for the rest, against O(size) for a sorted window.
 *
 * Order: by value, ties by block (A before B) and within a block by the sorted position,
 * a total order; the value picked is the r-th smallest, as a sorted window gives it. */

/* one block's list: rank = sorted position of each of its values (the sentinel, index
 * size, ranks last), next / prev = links in value order through the sentinel */
struct rank_block {
    int *rank;
    int *next;
    int *prev;
};

/* the per-sample step inlined into its loop (GCC and clang; elsewhere the compiler
 * decides), so the two ranks' pointers stay in registers */
#if defined(__GNUC__)
#define RANK_INLINE inline __attribute__((always_inline))
#else
#define RANK_INLINE inline
#endif

/* c ? x : y for c in {0, 1}, by masks: no branch the compiler could make of a select on
 * the noise (a mispredicted branch costs more than the few integer operations) */
static int pick(int c, int x, int y)
{
    return y ^ ((x ^ y) & -c);
}

static double pick_value(int c, double x, double y)
{
    union {
        double d;
        unsigned long long u;
    } a, b;
    a.d = x;
    b.d = y;
    b.u ^= (a.u ^ b.u) & (0ULL - (unsigned long long)c);
    return b.d;
}

/* values sv[p], sv[q] (p < q) and their indices si put in order, by pick: the values
 * moved whole (bit for bit) */
static inline void exchange(double *sv, int *si, long p, long q)
{
    const double x = sv[p], y = sv[q];
    const int ix = si[p], iy = si[q];
    const int swap = y < x;
    sv[p] = pick_value(swap, y, x);
    sv[q] = pick_value(swap, x, y);
    si[p] = pick(swap, iy, ix);
    si[q] = pick(swap, ix, iy);
}

/* v[0..m-1] sorted by a bottom-up merge sort (branchless merge: the noise's comparisons
 * would mispredict a branch half the time) into the list of `blk`; sentinel index `sent`
 * (>= m). Returns the sorted indices (one of si, ti). */
static int *sort_block(const double *v, long m, long sent, struct rank_block *blk, double *sv, double *tv, int *si,
                       int *ti)
{
    long width, p;
    for (p = 0; p < m; p++) {
        sv[p] = v[p];
        si[p] = (int)p;
    }
    /* runs of 4 sorted by a 5-exchange network, the tail's 1 to 3 by 0 to 3 exchanges */
    for (p = 0; p + 4 <= m; p += 4) {
        exchange(sv, si, p, p + 1);
        exchange(sv, si, p + 2, p + 3);
        exchange(sv, si, p, p + 2);
        exchange(sv, si, p + 1, p + 3);
        exchange(sv, si, p + 1, p + 2);
    }
    if (m - p >= 2)
        exchange(sv, si, p, p + 1);
    if (m - p == 3) {
        exchange(sv, si, p + 1, p + 2);
        exchange(sv, si, p, p + 1);
    }
    for (width = 4; width < m; width *= 2) {
        long lo;
        double *dv;
        int *di;
        for (lo = 0; lo < m; lo += 2 * width) {
            const long mid = lo + width < m ? lo + width : m;
            const long hi = lo + 2 * width < m ? lo + 2 * width : m;
            if (mid < hi) {
                /* the stable merge of sv[lo..mid-1] and sv[mid..hi-1] (ties: the first run's
                 * value first), written from both ends at once: its first half taking the
                 * smaller front value (the second run's only when strictly smaller), its
                 * second half the larger back value (the first run's only when strictly
                 * larger), two independent chains of loads and compares where one merge
                 * from the front is one chain, and the same output (a stable merge is one
                 * sequence). Each half stops at its own count, so neither passes a run's end:
                 * the front takes at most hi - lo - back values, the back the rest. */
                const long total_o = hi - lo, front = total_o / 2;
                long i = lo, j = mid, o = lo, ib = mid - 1, jb = hi - 1, ob = hi - 1, t;
                for (t = 0; t < front; t++) {
                    /* the sources chosen by masks, not selects the compiler might branch on;
                     * a run used up (i at mid, j at hi) is never chosen again: front +
                     * back values are all there are, so each side stays within its run
                     * while it has values left, and an exhausted run's index points at
                     * the other run's first value or past the end (guarded below) */
                    const long take_j = (j < hi) & ((i >= mid) | (sv[j] < sv[i < mid ? i : lo]));
                    const long src = i ^ ((i ^ j) & -take_j);
                    const long take_ib = (ib >= lo) & ((jb < mid) | (sv[ib] > sv[jb >= mid ? jb : hi - 1]));
                    const long srcb = jb ^ ((jb ^ ib) & -take_ib);
                    tv[o] = sv[src];
                    ti[o] = si[src];
                    tv[ob] = sv[srcb];
                    ti[ob] = si[srcb];
                    j += take_j;
                    i += 1 - take_j;
                    ib -= take_ib;
                    jb -= 1 - take_ib;
                    o++;
                    ob--;
                }
                if (o == ob) {         /* an odd count: the middle value, by the front's rule */
                    const long take_j = (j < hi) & ((i >= mid) | (sv[j] < sv[i < mid ? i : lo]));
                    const long src = i ^ ((i ^ j) & -take_j);
                    tv[o] = sv[src];
                    ti[o] = si[src];
                }
            } else {
                long o;
                for (o = lo; o < hi; o++) {
                    tv[o] = sv[o];
                    ti[o] = si[o];
                }
            }
        }
        dv = sv; sv = tv; tv = dv;
        di = si; si = ti; ti = di;
    }
    for (p = 0; p < m; p++) {
        const int e = si[p];
        blk->rank[e] = (int)p;
        blk->next[e] = p + 1 < m ? si[p + 1] : (int)sent;
        blk->prev[e] = p > 0 ? si[p - 1] : (int)sent;
    }
    blk->rank[sent] = (int)sent;
    blk->next[sent] = m > 0 ? si[0] : (int)sent;
    blk->prev[sent] = m > 0 ? si[m - 1] : (int)sent;
    return si;
}

static void unlink_value(struct rank_block *blk, int e)
{
    blk->next[blk->prev[e]] = blk->next[e];
    blk->prev[blk->next[e]] = blk->prev[e];
}

static void relink_value(struct rank_block *blk, int e)
{
    blk->next[blk->prev[e]] = e;
    blk->prev[blk->next[e]] = e;
}

/* value x of A (values va) comes before value y of B (vb) in the order; the sentinel
 * `sent` after every value (va[sent], vb[sent] are read but not used: the column's copy
 * is padded for them). Bitwise, not short-circuit: no branch on the noise. */
static int a_before_b(const double *va, const double *vb, int x, int y, int sent)
{
    return (x != sent) & ((y == sent) | (va[x] <= vb[y]));
}

/* one sample's step of one rank (block_ranks): x is both A's oldest value, going out,
 * and B's next value, coming in (the same position in their blocks); *pa_a, *pb_b, *ps_s
 * the rank's pointers and count, updated; the rank's value written to *outp */
static RANK_INLINE void rank_step(const struct rank_block *blk_a, const struct rank_block *blk_b,
                                  const double *va, const double *vb, int sent, int x, int want, int *pa_a,
                                  int *pb_b, int *ps_s, double *outp)
{
    int a = *pa_a, b = *pb_b, s = *ps_s;
    const int y = x;
    int below, before, more, fewer, step_a, step_b;
    int na, nb, pa_, pb_;
    /* A's oldest value out: one fewer below the pointers if it was below, the
     * next value a if it was a */
    s -= (a != x) & (blk_a->rank[x] < blk_a->rank[a]);
    a = pick(a == x, blk_a->next[x], a);
    /* B's next value in: below both pointers, one more below; between them
     * (after a, before b: then just before b), the new b */
    below = blk_b->rank[y] < blk_b->rank[b];
    before = a_before_b(va, vb, a, y, sent);
    b = pick(below & before, y, b);
    s += below & !before;
    /* s is want - 1, want or want + 1 now: one step back to want, both
     * candidates worked out and one picked (every select by pick: the noise
     * decides them). Too few below: the smaller of a, b goes below; too many:
     * the larger of the values before a and before b goes above. */
    more = s < want;
    fewer = s > want;
    step_a = a_before_b(va, vb, a, b, sent);
    na = blk_a->next[a];
    nb = blk_b->next[b];
    pa_ = blk_a->prev[a];
    pb_ = blk_b->prev[b];
    step_b = (pa_ == sent) | ((pb_ != sent) & a_before_b(va, vb, pa_, pb_, sent));
    a = pick(more & step_a, na, pick(fewer & !step_b, pa_, a));
    b = pick(more & !step_a, nb, pick(fewer & step_b, pb_, b));
    s += more - fewer;
    *outp = pick_value(a_before_b(va, vb, a, b, sent), va[a], vb[b]);
    *pa_a = a;
    *pb_b = b;
    *ps_s = s;
}

/* the ranks of n windows by the block algorithm: window i is ext[i .. i + size - 1]
 * (ext already mirrored, readable up to ext[n + 2 size - 2]: a sentinel's value is read
 * there, never used), written to out[r * ostride + i]; sv, tv: 2 size doubles of scratch,
 * iw: the ints aligner_running_ranks_scratch says */
static void block_core(long n, const double *ext, long size, long nranks, const long *ranks, double *out,
                       long ostride, double *sv, double *tv, int *iw)
{
    const int sent = (int)size;
    const long total = n + size - 1;
    struct rank_block blk_a, blk_b, tmp;
    int *si = iw + 6 * (size + 1), *ti = si + size;
    int *pa = ti + size, *pb = pa + nranks, *ps = pb + nranks;
    const int *sorted;
    const int want0 = nranks == 2 ? (int)ranks[0] : 0, want1 = nranks == 2 ? (int)ranks[1] : 0;
    int a0 = 0, b0 = 0, s0 = 0, a1 = 0, b1 = 0, s1 = 0;
    long oa, i, j, r;

    blk_a.rank = iw;
    blk_a.next = iw + (size + 1);
    blk_a.prev = iw + 2 * (size + 1);
    blk_b.rank = iw + 3 * (size + 1);
    blk_b.next = iw + 4 * (size + 1);
    blk_b.prev = iw + 5 * (size + 1);
    /* the first window: the first block whole */
    sorted = sort_block(ext, size, sent, &blk_a, sv, tv, si, ti);
    for (r = 0; r < nranks; r++) {
        pa[r] = sorted[ranks[r]];
        pb[r] = sent;
        ps[r] = (int)ranks[r];
        out[r * ostride] = ext[pa[r]];
    }
    for (oa = 0, i = 1; i < n; oa += size) {
        const long ob = oa + size;
        const long m = total - ob < size ? total - ob : size;
        const double *va = ext + oa, *vb = ext + ob;
        sort_block(vb, m, sent, &blk_b, sv, tv, si, ti);
        for (j = m - 1; j >= 0; j--)
            unlink_value(&blk_b, (int)j);
        for (r = 0; r < nranks; r++)
            pb[r] = sent;
        if (nranks == 2) {
            a0 = pa[0]; b0 = pb[0]; s0 = ps[0];
            a1 = pa[1]; b1 = pb[1]; s1 = ps[1];
        }
        for (j = 0; j < m && i < n; j++, i++) {
            const int x = (int)j;
            unlink_value(&blk_a, x);
            relink_value(&blk_b, x);
            if (nranks == 2) {      /* the screen's two ranks: their state in registers */
                rank_step(&blk_a, &blk_b, va, vb, sent, x, want0, &a0, &b0, &s0, out + i);
                rank_step(&blk_a, &blk_b, va, vb, sent, x, want1, &a1, &b1, &s1, out + ostride + i);
                continue;
            }
            for (r = 0; r < nranks; r++)
                rank_step(&blk_a, &blk_b, va, vb, sent, x, (int)ranks[r], pa + r, pb + r, ps + r,
                          out + r * ostride + i);
        }
        if (nranks == 2) {
            pa[0] = a0; pb[0] = b0; ps[0] = s0;
            pa[1] = a1; pb[1] = b1; ps[1] = s1;
        }
        /* A is empty now (or the column done): B is the next A */
        tmp = blk_a; blk_a = blk_b; blk_b = tmp;
        for (r = 0; r < nranks; r++)
            pa[r] = pb[r];
    }
}

/* the ranks of one column col (n values, mirrored) by the block algorithm, written to
 * out[r * ostride + i]; scratch as aligner_running_ranks_scratch says.
 * A column of values > 0 or +0.0 (no negative value, no -0.0: the glitch screen's
 * |residual|, zero where a stream holds its value between updates) has a smallest value
 * +0.0, so every rank asked for is +0.0 in a window holding more zeros than the highest
 * rank: a stretch of such windows as long as a window at least is written as +0.0 and
 * the block algorithm run on the windows between (each stretch its own first block
 * sorted: a stretch skipped saves at least that sort), the same numbers bit for bit. */
static void block_ranks(long n, const double *col, long size, long nranks, const long *ranks, double *out,
                        long ostride, double *dw, int *iw)
{
    const long left = size / 2, total = n + size - 1;
    double *ext = dw, *sv = dw + total + size, *tv = sv + size;
    long j, r, top = -1, zeros = 0, start = 0, held = 0, i;
    int plain = 0;
    for (j = 0; j < total; j++)
        ext[j] = col[aligner_mirror_index(j - left, n)];
    for (; j < total + size; j++)     /* read as a sentinel's value, never used */
        ext[j] = 0.0;
    for (r = 0; r < nranks; r++)
        top = ranks[r] > top ? ranks[r] : top;
    for (j = 0; j < n; j++)           /* no negative value, no -0.0 (a NaN is refused before) */
        plain |= !(col[j] > 0.0) & (col[j] != 0.0 || signbit(col[j]));
    if (plain || nranks == 0) {
        block_core(n, ext, size, nranks, ranks, out, ostride, sv, tv, iw);
        return;
    }
    for (j = 0; j < size; j++)
        zeros += ext[j] == 0.0;
    /* held: how many windows up to i - 1 in a row hold more than `top` zeros */
    for (i = 0; i <= n; i++) {
        const int decided = i < n && zeros > top;
        if (decided) {
            held++;
        } else {
            if (held >= size) {       /* windows i - held .. i - 1: +0.0; those before them by the block algorithm */
                const long d0 = i - held;
                if (d0 > start)
                    block_core(d0 - start, ext + start, size, nranks, ranks, out + start, ostride, sv, tv, iw);
                for (r = 0; r < nranks; r++)
                    for (j = d0; j < i; j++)
                        out[r * ostride + j] = 0.0;
                start = i;
            }
            held = 0;
        }
        if (i + 1 < n)
            zeros += (ext[i + size] == 0.0) - (ext[i] == 0.0);
    }
    if (start < n)
        block_core(n - start, ext + start, size, nranks, ranks, out + start, ostride, sv, tv, iw);
}

void aligner_running_ranks_scratch(long n, long size, long nranks, long *doubles, long *ints)
{
    *doubles = n + 4 * size;
    *ints = 8 * size + 6 + 3 * nranks;
}

int aligner_running_ranks(long n, long k, const double *x, long size, long nranks, const long *ranks,
                          double *out, double *work, int *iwork)
{
    double *window = work;
    long c, i, r, left;
    if (n < 1 || k < 0 || size < 1 || nranks < 0 || size > INT_MAX / 2 - 8)
        return -1;
    for (r = 0; r < nranks; r++)
        if (ranks[r] < 0 || ranks[r] >= size)
            return -1;
    left = size / 2;
    if (size == 9 && nranks > 0) {
        for (r = 0; r < nranks && ranks[r] == 4; r++)
            ;
        if (r == nranks) {   /* medians of 9 only (the residual's) */
            for (c = 0; c < k; c++)
                for (r = 0; r < nranks; r++)
                    running_median9(n, x + c * n, out + (r * k + c) * n);
            return 0;
        }
    }
    if (size > SHORT_WINDOW) {
        for (c = 0; c < k; c++)
            block_ranks(n, x + c * n, size, nranks, ranks, out + c * n, k * n, work, iwork);
        return 0;
    }
    for (c = 0; c < k; c++) {
        const double *col = x + c * n;
        /* the first window, sorted by insertion */
        for (i = 0; i < size; i++) {
            double v = col[aligner_mirror_index(i - left, n)];
            long p = i;
            while (p > 0 && window[p - 1] > v) {
                window[p] = window[p - 1];
                p--;
            }
            window[p] = v;
        }
        for (i = 0;; i++) {
            double in, gone;
            long p;
            for (r = 0; r < nranks; r++)
                out[(r * k + c) * n + i] = window[ranks[r]];
            if (i + 1 >= n)
                break;
            gone = col[aligner_mirror_index(i - left, n)];
            in = col[aligner_mirror_index(i + 1 - left + size - 1, n)];
            /* gone is in the window: lower_bound finds it (or a value equal to it); slide
             * `in` from gone's place to its own, shifting the values passed */
            p = lower_bound(window, size, gone);
            if (in >= gone)
                for (; p + 1 < size && window[p + 1] < in; p++)
                    window[p] = window[p + 1];
            else
                for (; p > 0 && window[p - 1] > in; p--)
                    window[p] = window[p - 1];
            window[p] = in;
        }
    }
    return 0;
}
