/* The Python Kalman filter's per-step arithmetic (aligner/estimators/kalman/steps.py):
 * covariance propagation by given Phi, Qd and Joseph-form updates, the statements of
 * aligner.estimators.kalman.steps.numpy_steps and aligner.estimators.kalman.model.joseph_update
 * in the same order, on the stack (no allocation). */
#include <float.h>
#include <math.h>

#include "aligner_filter_steps.h"
#include "aligner_kalman.h"
#include "aligner_kalman_state.h"

#define NMAX ALIGNER_FILTER_STEPS_MAX_STATE
#define ZMAX ALIGNER_FILTER_STEPS_MAX_Z

/* Every sum below is formed term by term in ascending order of its index from 0.0, as
 * a dot product would, but row by row (c[i][.] += a[i][k] b[k][.]): the terms of one row
 * are independent, so the compiler vectorises them and no sum waits on the one before. */

/* Rows of the products are held padded to PAD(n) columns (a multiple of 8), so that
 * combine_rows makes whole chunks of 8 sums in registers with no tail of single columns;
 * the pad columns' sums are made and never read. A pad column holds a copy of the last
 * real one (not zeros: a loop of zeros, or one split from a copy, is what -O3 makes a
 * call of libc's memset, which the loop must not need; a copy is finite where the
 * matrix is, so no pad sum is slower than a real one or raises anything). */
#define PAD(n) (((n) + 7) / 8 * 8)
#define NPAD PAD(NMAX)

/* combine_rows for rows of 16 columns (9 to 16 states padded): the two chunks of 8 in one
 * pass over the terms, sixteen sums in registers (each column's sum still its own, term
 * by term in the same order: the same bits as the chunks one after the other), so that
 * each term's column and coefficient are read once, not once a chunk */
static void combine_rows16(long cnt, const long *ks, const double *coef, const double *b, long ldb, double *out)
{
    const double *b0 = b + ks[0] * ldb;
    double a = coef[0];
    double s0 = 0.0 + a * b0[0], s1 = 0.0 + a * b0[1], s2 = 0.0 + a * b0[2], s3 = 0.0 + a * b0[3];
    double s4 = 0.0 + a * b0[4], s5 = 0.0 + a * b0[5], s6 = 0.0 + a * b0[6], s7 = 0.0 + a * b0[7];
    double s8 = 0.0 + a * b0[8], s9 = 0.0 + a * b0[9], s10 = 0.0 + a * b0[10], s11 = 0.0 + a * b0[11];
    double s12 = 0.0 + a * b0[12], s13 = 0.0 + a * b0[13], s14 = 0.0 + a * b0[14], s15 = 0.0 + a * b0[15];
    long c;
    for (c = 1; c < cnt; c++) {
        const double *bc = b + ks[c] * ldb;
        a = coef[c];
        s0 += a * bc[0];
        s1 += a * bc[1];
        s2 += a * bc[2];
        s3 += a * bc[3];
        s4 += a * bc[4];
        s5 += a * bc[5];
        s6 += a * bc[6];
        s7 += a * bc[7];
        s8 += a * bc[8];
        s9 += a * bc[9];
        s10 += a * bc[10];
        s11 += a * bc[11];
        s12 += a * bc[12];
        s13 += a * bc[13];
        s14 += a * bc[14];
        s15 += a * bc[15];
    }
    out[0] = s0;
    out[1] = s1;
    out[2] = s2;
    out[3] = s3;
    out[4] = s4;
    out[5] = s5;
    out[6] = s6;
    out[7] = s7;
    out[8] = s8;
    out[9] = s9;
    out[10] = s10;
    out[11] = s11;
    out[12] = s12;
    out[13] = s13;
    out[14] = s14;
    out[15] = s15;
}

/* out[j] = sum over c < cnt of coef[c] b[ks[c]][j] (b row-major, rows of ldb), j < cols
 * (a multiple of 8: every caller passes a padded row length, PAD(n)): each sum 0.0 + its
 * first term, then the others in ascending c, as a dot product adds them. Eight columns
 * at a time with their sums in registers: eight independent sums a term, where one column's sum waits on its last
 * add (each column's sum still its own, term by term in the same order: the same bits
 * as a sum kept in out[j]). */
static void combine_rows(long cols, long cnt, const long *ks, const double *coef, const double *b, long ldb,
                         double *out)
{
    long j, c;
    if (cols == 16) {
        combine_rows16(cnt, ks, coef, b, ldb, out);
        return;
    }
    for (j = 0; j + 8 <= cols; j += 8) {
        const double *b0 = b + ks[0] * ldb + j;
        double a = coef[0];
        double s0 = 0.0 + a * b0[0], s1 = 0.0 + a * b0[1], s2 = 0.0 + a * b0[2], s3 = 0.0 + a * b0[3];
        double s4 = 0.0 + a * b0[4], s5 = 0.0 + a * b0[5], s6 = 0.0 + a * b0[6], s7 = 0.0 + a * b0[7];
        for (c = 1; c < cnt; c++) {
            const double *bc = b + ks[c] * ldb + j;
            a = coef[c];
            s0 += a * bc[0];
            s1 += a * bc[1];
            s2 += a * bc[2];
            s3 += a * bc[3];
            s4 += a * bc[4];
            s5 += a * bc[5];
            s6 += a * bc[6];
            s7 += a * bc[7];
        }
        out[j] = s0;
        out[j + 1] = s1;
        out[j + 2] = s2;
        out[j + 3] = s3;
        out[j + 4] = s4;
        out[j + 5] = s5;
        out[j + 6] = s6;
        out[j + 7] = s7;
    }
}

/* combine_rows' sums written as a column: out[j os] (os the rows' length of a transpose) */
static void combine_column(long cols, long cnt, const long *ks, const double *coef, const double *b, long ldb,
                           double *out, long os)
{
    double row[NPAD];
    long j;
    combine_rows(cols, cnt, ks, coef, b, ldb, row);
    for (j = 0; j < cols; j++)
        out[j * os] = row[j];
}

/* dst (rows x ld) = src (rows x cols, rows of lds), the pad columns cols..ld-1 copies of
 * the last (one loop a row: no copy loop of its own that the optimiser would make a call
 * of libc's memcpy) */
static void pad_rows(long rows, long cols, const double *src, long lds, double *dst, long ld)
{
    long i, j;
    for (i = 0; i < rows; i++)
        for (j = 0; j < ld; j++)
            dst[i * ld + j] = src[i * lds + (j < cols ? j : cols - 1)];
}

/* dst (cols x ld) = src^T (src: rows x cols, rows of lds), the pad columns rows..ld-1 copies of the last */
static void pad_transpose(long rows, long cols, const double *src, long lds, double *dst, long ld)
{
    long i, j;
    for (j = 0; j < cols; j++) {
        for (i = 0; i < rows; i++)
            dst[j * ld + i] = src[i * lds + j];
        for (; i < ld; i++)
            dst[j * ld + i] = dst[j * ld + rows - 1];
    }
}

/* a (rows x ld): the pad columns cols..ld-1 of each row copies of its last */
static void pad_columns(long rows, long cols, double *a, long ld)
{
    long i, j;
    for (i = 0; i < rows; i++)
        for (j = cols; j < ld; j++)
            a[i * ld + j] = a[i * ld + cols - 1];
}

/* The nonzero entries of the row a (length inner) in ascending order: their columns ks
 * and values coef, their count returned; a row of zeros keeps its entry zero_k (a zero
 * product added to 0.0, as a dot product's first term), so that the count is >= 1. */
static long row_terms(long inner, const double *a, long zero_k, long *ks, double *coef)
{
    long k, m = 0;
    for (k = 0; k < inner; k++)
        if (a[k] != 0.0) {
            ks[m] = k;
            coef[m++] = a[k];
        }
    if (!m) {
        ks[0] = zero_k;
        coef[0] = a[zero_k];
        m = 1;
    }
    return m;
}

/* x <- Phi x, P <- (Phi P) Phi^T + Qd, the sums over the nonzero entries of Phi only
 * (about half of them at 15 states: the bias rows are the identity's), in the same
 * ascending order: a product 0 x v adds a zero, which changes no sum of finite terms,
 * so the result is the dense loop's to the bit while P and x are finite. A row of
 * zeros keeps one term (a zero product) added to 0.0, as a dot product. */
static void propagate(long n, const double *phi, const double *qd, double *x, double *p)
{
    double xt[NMAX], pp[NMAX * NPAD], tt[NPAD * NPAD], ut[NPAD * NPAD], coef[NMAX * NMAX];
    long nz[NMAX * NMAX], cnt[NMAX];
    long i, j, c, ld = PAD(n);
    for (i = 0; i < n; i++)
        cnt[i] = row_terms(n, phi + i * n, 0, nz + i * n, coef + i * n);
    for (i = 0; i < n; i++) {
        double acc = 0.0;
        for (c = 0; c < cnt[i]; c++)
            acc += coef[i * n + c] * x[nz[i * n + c]];
        xt[i] = acc;
    }
    pad_rows(n, n, p, n, pp, ld);               /* P, padded */
    for (i = 0; i < n; i++) {                   /* t = Phi P, row i, written as column i of t^T (so that t Phi^T is
                                                 * made by rows too; x set here: a loop of its own would be memcpy) */
        x[i] = xt[i];
        combine_column(ld, cnt[i], nz + i * n, coef + i * n, pp, ld, tt + i, ld);
    }
    pad_columns(n, n, tt, ld);
    for (j = 0; j < n; j++)                     /* u = t Phi^T, column j as row j of u^T: the sum over k of
                                                 * phi[j][k] t^T[k][.] */
        combine_rows(ld, cnt[j], nz + j * n, coef + j * n, tt, ld, ut + j * ld);
    for (i = 0; i < n; i++)                     /* u^T read by columns: no column of u written apart */
        for (j = 0; j < n; j++)
            p[i * n + j] = ut[j * ld + i] + qd[i * n + j];
}

/* One Joseph-form update (aligner.estimators.kalman.model.joseph_update); white (m) and
 * the NIS written; -2 when S is not positive definite (x, p untouched then). */
static int joseph(long n, long m, const double *h, const double *z, const double *r, double *x, double *p,
                  double *white, double *nis)
{
    double ph[NMAX * ZMAX], s[ZMAX * ZMAX], l[ZMAX * ZMAX], li[ZMAX * ZMAX], innov[ZMAX];
    double lhp[ZMAX * NMAX], kt[ZMAX * NPAD], ktr[ZMAX * NMAX], ikh[NMAX * NMAX];
    double pp[NMAX * NPAD], tt[NPAD * NPAD], vt[NPAD * NPAD], kr[NMAX * NPAD];
    double hcoef[ZMAX * NMAX], coef[NMAX], icoef[NMAX * NMAX];
    long hk[ZMAX * NMAX], hcnt[ZMAX], iks[NMAX * NMAX], icnt[NMAX], ak[ZMAX];
    unsigned char hcol[NMAX];
    long i, j, k, a, b, c, ld = PAD(n);
    /* H's nonzero entries by rows (a few a row: the sums below over them only, in the
     * same ascending order, the dense loop's bits while x and P are finite), and the
     * columns where H has one (elsewhere K H is a sum of zeros, 0.0) */
    for (a = 0; a < m; a++) {
        hcnt[a] = row_terms(n, h + a * n, 0, hk + a * n, hcoef + a * n);
        ak[a] = a;
    }
    for (j = 0; j < n; j++) {
        unsigned char any = 0;
        for (a = 0; a < m; a++)
            any |= h[a * n + j] != 0.0;
        hcol[j] = any;
    }
    for (a = 0; a < m; a++) {                   /* z - H x */
        double acc = 0.0;
        for (c = 0; c < hcnt[a]; c++)
            acc += hcoef[a * n + c] * x[hk[a * n + c]];
        innov[a] = z[a] - acc;
    }
    for (i = 0; i < n; i++)                     /* P H^T (n x m) */
        for (a = 0; a < m; a++) {
            double acc = 0.0;
            for (c = 0; c < hcnt[a]; c++)
                acc += p[i * n + hk[a * n + c]] * hcoef[a * n + c];
            ph[i * m + a] = acc;
        }
    for (a = 0; a < m; a++)                     /* S = H P H^T + R */
        for (b = 0; b < m; b++) {
            double acc = 0.0;
            for (c = 0; c < hcnt[a]; c++)
                acc += hcoef[a * n + c] * ph[hk[a * n + c] * m + b];
            s[a * m + b] = acc;
        }
    for (a = 0; a < m; a++)
        s[a * m + a] += r[a];
    for (a = 0; a < m; a++)                     /* symmetrised: 0.5 (S + S^T) */
        for (b = 0; b < a; b++) {
            double v = 0.5 * (s[a * m + b] + s[b * m + a]);
            s[a * m + b] = v;
            s[b * m + a] = v;
        }
    for (j = 0; j < m; j++) {                   /* Cholesky, lower: S = L L^T */
        double d = s[j * m + j];
        for (k = 0; k < j; k++)
            d -= l[j * m + k] * l[j * m + k];
        if (!(d > 0.0))
            return -2;
        l[j * m + j] = sqrt(d);
        for (i = j + 1; i < m; i++) {
            double v = s[i * m + j];
            for (k = 0; k < j; k++)
                v -= l[i * m + k] * l[j * m + k];
            l[i * m + j] = v / l[j * m + j];
        }
    }
    for (j = 0; j < m; j++) {                   /* L^-1, lower triangular */
        for (i = 0; i < j; i++)
            li[i * m + j] = 0.0;
        li[j * m + j] = 1.0 / l[j * m + j];
        for (i = j + 1; i < m; i++) {
            double acc = 0.0;
            for (k = j; k < i; k++)
                acc += l[i * m + k] * li[k * m + j];
            li[i * m + j] = -acc / l[i * m + i];
        }
    }
    *nis = 0.0;
    for (a = 0; a < m; a++) {                   /* w = L^-1 innov */
        double acc = 0.0;
        for (b = 0; b <= a; b++)
            acc += li[a * m + b] * innov[b];
        white[a] = acc;
        *nis += acc * acc;
    }
    for (a = 0; a < m; a++)                     /* L^-1 H P (m x n) */
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (b = 0; b <= a; b++)
                acc += li[a * m + b] * ph[i * m + b];
            lhp[a * n + i] = acc;
        }
    for (a = 0; a < m; a++) {                   /* K^T = L^-T L^-1 H P (rows of ld, the pad the last column's) */
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (b = a; b < m; b++)
                acc += li[b * m + a] * lhp[b * n + i];
            kt[a * ld + i] = acc;
        }
        for (; i < ld; i++)
            kt[a * ld + i] = kt[a * ld + n - 1];
    }
    for (i = 0; i < n; i++) {                   /* x + (L^-1 H P)^T w */
        double acc = 0.0;
        for (a = 0; a < m; a++)
            acc += white[a] * lhp[a * n + i];
        x[i] += acc;
    }
    for (i = 0; i < n; i++)                     /* I - K H */
        for (j = 0; j < n; j++) {
            double acc = 0.0;
            if (hcol[j])
                for (a = 0; a < m; a++)
                    acc += kt[a * ld + i] * h[a * n + j];
            ikh[i * n + j] = (i == j ? 1.0 : 0.0) - acc;
        }
    pad_rows(n, n, p, n, pp, ld);               /* P, padded */
    for (i = 0; i < n; i++) {                   /* t = (I - K H) P over the row's nonzero entries, as t^T */
        icnt[i] = row_terms(n, ikh + i * n, 0, iks + i * n, icoef + i * n);
        combine_column(ld, icnt[i], iks + i * n, icoef + i * n, pp, ld, tt + i, ld);
    }
    pad_columns(n, n, tt, ld);
    for (j = 0; j < n; j++)                     /* v = t (I - K H)^T, column j as row j of v^T: the sum over k
                                                 * of ikh[j][k] t^T[k][.] (the row's terms found above) */
        combine_rows(ld, icnt[j], iks + j * n, icoef + j * n, tt, ld, vt + j * ld);
    for (a = 0; a < m; a++)                     /* K^T diag(r): K R K^T as (kt r) kt */
        for (i = 0; i < n; i++)
            ktr[a * n + i] = kt[a * ld + i] * r[a];
    for (i = 0; i < n; i++) {                   /* K R K^T, row i: sum over a of (kt[a][i] r[a]) kt[a][.] */
        for (a = 0; a < m; a++)
            coef[a] = ktr[a * n + i];
        combine_rows(ld, m, ak, coef, kt, ld, kr + i * ld);
    }
    for (i = 0; i < n; i++)                     /* (I - K H) P (I - K H)^T + K R K^T, v^T read by columns */
        for (j = 0; j < n; j++)
            p[i * n + j] = vt[j * ld + i] + kr[i * ld + j];
    for (i = 0; i < n; i++)                     /* symmetrised */
        for (j = 0; j < i; j++) {
            double v = 0.5 * (p[i * n + j] + p[j * n + i]);
            p[i * n + j] = v;
            p[j * n + i] = v;
        }
    return 0;
}

/* One step of the filter: x, P propagated by phi, qd (ns x ns), then, where `update`, the
 * Joseph update by the next update's rows of h, z (the *u-th) and its estimate and P's
 * diagonal written to the *u-th rows of x_rows, p_diag_rows (and *u advanced). Returns 0,
 * or -1 where S is not positive definite. */
static int step(long ns, long m, const double *phi, const double *qd, unsigned char update, const double *h,
                const double *z, const double *r_diag, double *x, double *p, double *x_rows, double *p_diag_rows,
                double *nis_rows, double *white_rows, long *u)
{
    long i, k = *u;
    propagate(ns, phi, qd, x, p);
    if (!update)
        return 0;
    if (joseph(ns, m, h + k * m * ns, z + k * m, r_diag, x, p, white_rows + k * m, nis_rows + k) != 0)
        return -1;
    for (i = 0; i < ns; i++) {
        x_rows[k * ns + i] = x[i];
        p_diag_rows[k * ns + i] = p[i * ns + i];
    }
    *u = k + 1;
    return 0;
}

long aligner_filter_steps(long ns, long m, long n_steps, const double *phi, const double *qd,
                          const unsigned char *update, const double *h, const double *z, const double *r_diag,
                          double *x, double *p, double *x_rows, double *p_diag_rows, double *nis_rows,
                          double *white_rows)
{
    long j, u = 0;
    if (ns < 1 || ns > NMAX || m < 1 || m > ZMAX || n_steps < 0)
        return -1;
    for (j = 0; j < n_steps; j++)
        if (step(ns, m, phi + j * ns * ns, qd + j * ns * ns, update[j], h, z, r_diag, x, p, x_rows, p_diag_rows,
                 nis_rows, white_rows, &u) != 0)
            return -2;
    return u;
}

/* c = a b (a: rows x inner, rows of lda; b: inner x cols, rows of ldb; c: rows of ldc;
 * cols a multiple of 8, ldb and ldc >= cols) by rows over a's nonzero entries, each sum
 * from 0.0 in ascending order (the first term: the first nonzero one, or the last of a
 * row of zeros, added to 0.0), by combine_rows */
static void product(long rows, long inner, long lda, long cols, const double *a, const double *b, long ldb,
                    double *c, long ldc)
{
    long ks[NMAX];
    double coef[NMAX];
    long i;
    for (i = 0; i < rows; i++) {
        long m = row_terms(inner, a + i * lda, inner - 1, ks, coef);
        combine_rows(cols, m, ks, coef, b, ldb, c + i * ldc);
    }
}

/* sc: NULL, or Phi and Qd scaled as the filter scales them (struct scaling), each entry
 * as it is made (the same operations as a pass after: the same bits).
 * third: Qd with the term F Qc F^T dt^3 / 3 too (an interval's one step, settings.propagation
 * "update": aligner.estimators.kalman.model.series_discretise). The products' right
 * factors and results are held with rows of PAD(n) (the pad as PAD says). */
/* the filter's scaling of Phi and Qd to its state x = D x_s (aligner_filter_model_steps):
 * d, 1 / d, d_i d_j and where that product is positive and finite (a zero entry of Qd
 * divided by it is that zero, its sign too: not divided) */
struct scaling {
    const double *d, *inv_d, *dd;
    const unsigned char *dd_pos;
};

/* Phi_ij scaled: (Phi_ij (1 / d_i)) d_j */
static double scale_phi(const struct scaling *sc, long i, long j, double v)
{
    return v * sc->inv_d[i] * sc->d[j];
}

/* Qd_ij scaled: Qd_ij / (d_i d_j), a zero left as it is where that product is positive and finite */
static double scale_qd(const struct scaling *sc, long n, long i, long j, double v)
{
    return (v != 0.0 || !sc->dd_pos[i * n + j]) ? v / sc->dd[i * n + j] : v;
}

static void series_step(long n, long w, const double *fs, const double *gs, const double *q_psd, double dt,
                        int third, const struct scaling *sc, double *ph, double *qs)
{
    double fdt[NMAX * NPAD], sq[NMAX * NPAD], qc[NMAX * NPAD], fqc[NMAX * NPAD];
    double gq[NMAX * NMAX], gt[NMAX * NPAD], fc[NMAX * NMAX], fdc[NMAX * NMAX];
    double h2 = dt * dt / 2.0;
    long fk[NMAX * NMAX], fcnt[NMAX], gk[NMAX * NMAX], gcnt[NMAX];
    long i, j, c, ld = PAD(n);
    if (n < 1 || w < 1)       /* refused by the callers; said here so that the compiler knows every row is set */
        return;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++)
            fdt[i * ld + j] = fs[i * n + j] * dt;
        for (; j < ld; j++)
            fdt[i * ld + j] = fdt[i * ld + n - 1];
    }
    /* F's nonzero entries by rows, once for both products by F (product's terms of F's rows
     * and of F dt's: an entry of F dt is zero where F's is, so F's terms hold F dt's, and
     * one that underflowed to zero adds a zero product: the same sums while finite) */
    for (i = 0; i < n; i++) {
        fcnt[i] = row_terms(n, fs + i * n, n - 1, fk + i * n, fc + i * n);
        for (c = 0; c < fcnt[i]; c++)
            fdc[i * n + c] = fc[i * n + c] * dt;
    }
    for (i = 0; i < n; i++)                   /* (F dt)^2 */
        combine_rows(ld, fcnt[i], fk + i * n, fdc + i * n, fdt, ld, sq + i * ld);
    for (i = 0; i < n; i++)                   /* I + F dt, then + (F dt)^2 / 2 */
        for (j = 0; j < n; j++) {
            double v = (i == j ? fdt[i * ld + j] + 1.0 : fdt[i * ld + j]) + sq[i * ld + j] * 0.5;
            ph[i * n + j] = sc ? scale_phi(sc, i, j, v) : v;
        }
    /* G diag(q)'s terms by rows over G's nonzero entries (an entry of G diag(q) is zero
     * where G's is; one that is zero by q adds a zero product: the same sums while finite) */
    for (i = 0; i < n; i++) {
        gcnt[i] = row_terms(w, gs + i * w, w - 1, gk + i * w, gq + i * w);
        for (c = 0; c < gcnt[i]; c++)
            gq[i * w + c] = gq[i * w + c] * q_psd[gk[i * w + c]];
    }
    pad_transpose(n, w, gs, w, gt, ld);       /* G^T, padded */
    for (i = 0; i < n; i++)                   /* Qc = (G diag(q)) G^T, by rows */
        combine_rows(ld, gcnt[i], gk + i * w, gq + i * w, gt, ld, qc + i * ld);
    for (i = 0; i < n; i++)                   /* F Qc */
        combine_rows(ld, fcnt[i], fk + i * n, fc + i * n, qc, ld, fqc + i * ld);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            double v = (fqc[i * ld + j] + fqc[j * ld + i]) * h2 + qc[i * ld + j] * dt;
            qs[i * n + j] = sc && !third ? scale_qd(sc, n, i, j, v) : v;
        }
    if (third) {
        const double h3 = dt * dt * dt / 3.0;
        pad_transpose(n, n, fs, n, gt, ld);   /* F^T, padded, into gt (its G^T no longer needed) */
        product(n, n, ld, ld, fqc, gt, ld, sq, ld);   /* (F Qc) F^T */
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                double v = qs[i * n + j] + sq[i * ld + j] * h3;
                qs[i * n + j] = sc ? scale_qd(sc, n, i, j, v) : v;
            }
    }
}

long aligner_filter_series(long n, long w, long n_steps, const double *f, const double *g, const double *q_psd,
                           const double *dt_s, const unsigned char *third, double *phi, double *qd)
{
    long s;
    if (n < 1 || n > NMAX || w < 1 || w > NMAX || n_steps < 0)
        return -1;
    for (s = 0; s < n_steps; s++)
        series_step(n, w, f + s * n * n, g + s * n * w, q_psd, dt_s[s], third && third[s], 0, phi + s * n * n,
                    qd + s * n * n);
    return 0;
}

/* Phi, Qd (n x n) of step s of the generated model over the kept states (aligner_filter_model's step) */
static void model_step(long n, const long *keep, long s, const double *rpy_rad, const double *v_ned_mps,
                       const double *lat_rad, const double *h_m, const double *f_b_mps2, const double *w_ib_b_radps,
                       const double *flex_omega_radps, const double *flex_zeta, const double *q_psd, const double *dt_s,
                       const unsigned char *third, const struct scaling *sc, double *ph, double *qs)
{
    double ff[ALIGNER_KALMAN_STATE_N * ALIGNER_KALMAN_STATE_N], gg[ALIGNER_KALMAN_STATE_N * ALIGNER_KALMAN_STATE_N_NOISE];
    double fr[NMAX * NMAX], gr[NMAX * ALIGNER_KALMAN_STATE_N_NOISE];
    long i, j;
    aligner_kalman_jacobians(rpy_rad + 3 * s, v_ned_mps + 3 * s, lat_rad[s], h_m[s], f_b_mps2 + 3 * s,
                             w_ib_b_radps + 3 * s, flex_omega_radps, flex_zeta, ff, gg);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++)
            fr[i * n + j] = ff[keep[i] * ALIGNER_KALMAN_STATE_N + keep[j]];
        for (j = 0; j < ALIGNER_KALMAN_STATE_N_NOISE; j++)
            gr[i * ALIGNER_KALMAN_STATE_N_NOISE + j] = gg[keep[i] * ALIGNER_KALMAN_STATE_N_NOISE + j];
    }
    series_step(n, ALIGNER_KALMAN_STATE_N_NOISE, fr, gr, q_psd, dt_s[s], third && third[s], sc, ph, qs);
}

static int keep_in_layout(long n, const long *keep)
{
    long i;
    for (i = 0; i < n; i++)
        if (keep[i] < 0 || keep[i] >= ALIGNER_KALMAN_STATE_N)
            return 0;
    return 1;
}

long aligner_filter_model(long n, const long *keep, long n_steps, const double *rpy_rad, const double *v_ned_mps,
                          const double *lat_rad, const double *h_m, const double *f_b_mps2,
                          const double *w_ib_b_radps, const double *flex_omega_radps, const double *flex_zeta,
                          const double *q_psd, const double *dt_s, const unsigned char *third, double *phi,
                          double *qd)
{
    long s;
    if (n < 1 || n > NMAX || n_steps < 0 || !keep_in_layout(n, keep))
        return -1;
    for (s = 0; s < n_steps; s++)
        model_step(n, keep, s, rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps, flex_omega_radps, flex_zeta,
                   q_psd, dt_s, third, 0, phi + s * n * n, qd + s * n * n);
    return 0;
}

long aligner_filter_model_steps(long n, const long *keep, long n_steps, const double *rpy_rad,
                                const double *v_ned_mps, const double *lat_rad, const double *h_m,
                                const double *f_b_mps2, const double *w_ib_b_radps, const double *flex_omega_radps,
                                const double *flex_zeta, const double *q_psd, const double *dt_s,
                                const unsigned char *third, const double *d,
                                long m, const unsigned char *update, const double *h, const double *z,
                                const double *r_diag, double *x, double *p, double *x_rows, double *p_diag_rows,
                                double *nis_rows, double *white_rows)
{
    double ph[NMAX * NMAX], qs[NMAX * NMAX], inv_d[NMAX], dd[NMAX * NMAX];
    unsigned char dd_pos[NMAX * NMAX];
    struct scaling sc;
    long s, i, j, u = 0;
    if (n < 1 || n > NMAX || m < 1 || m > ZMAX || n_steps < 0 || !keep_in_layout(n, keep))
        return -1;
    for (i = 0; i < n; i++)
        inv_d[i] = 1.0 / d[i];
    /* d_i d_j, the same product every step, formed once; where it is positive and finite
     * a zero Qd entry divided by it is that zero (its sign too): not divided (most of Qd's
     * entries are zeros, and a division costs as much as a dozen products) */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            dd[i * n + j] = d[i] * d[j];
            dd_pos[i * n + j] = dd[i * n + j] > 0.0 && dd[i * n + j] <= DBL_MAX;
        }
    sc.d = d;
    sc.inv_d = inv_d;
    sc.dd = dd;
    sc.dd_pos = dd_pos;
    for (s = 0; s < n_steps; s++) {
        /* D^-1 Phi D and D^-1 Qd D^-1, as the filter scales them, each entry as it is made */
        model_step(n, keep, s, rpy_rad, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps, flex_omega_radps, flex_zeta,
                   q_psd, dt_s, third, &sc, ph, qs);
        if (step(n, m, ph, qs, update[s], h, z, r_diag, x, p, x_rows, p_diag_rows, nis_rows, white_rows, &u) != 0)
            return -2;
    }
    return u;
}
