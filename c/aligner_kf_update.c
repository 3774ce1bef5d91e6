/*
 * aligner_kf_update: the Kalman filter's measurement update: the measurements and their
 * H, the gain by a Cholesky solve of S, and the covariance in Joseph form. C99, <math.h>
 * only, no allocation, no global state.
 */
#include "aligner_kf_internal.h"

/* Cholesky factor L (lower, row-major m x m) of s; 0 if s is not positive definite */
static int cholesky(const double *s, int m, double *l)
{
    int i, j, c;
    for (i = 0; i < m; i++) {
        for (j = 0; j <= i; j++) {
            double v = s[i * m + j];
            for (c = 0; c < j; c++) {
                v -= l[i * m + c] * l[j * m + c];
            }
            if (i == j) {
                if (!(v > 0.0)) {
                    return 0;
                }
                l[i * m + i] = sqrt(v);
            } else {
                l[i * m + j] = v / l[j * m + j];
            }
        }
        for (j = i + 1; j < m; j++) {
            l[i * m + j] = 0.0;
        }
    }
    return 1;
}

/* solve L L^T u = b in place */
static void chol_solve(const double *l, int m, double *b)
{
    int i, c;
    for (i = 0; i < m; i++) {
        for (c = 0; c < i; c++) {
            b[i] -= l[i * m + c] * b[c];
        }
        b[i] /= l[i * m + i];
    }
    for (i = m - 1; i >= 0; i--) {
        for (c = i + 1; c < m; c++) {
            b[i] -= l[c * m + i] * b[c];
        }
        b[i] /= l[i * m + i];
    }
}

/* The columns of rows i .. i + nr - 1 of I - K H (H's and the rows' own, merged
 * ascending) into cols, and the rows' entries there into cf (row r at r * (N + 3)): the
 * entry of column hc[c] from ikt (H's columns of I - K H as rows), 1 at a row's own column
 * outside H, an exact zero at another row's own column. Returns the number of columns. */
static int joseph_columns(const int *hc, int nh, int i, int nr, const double *ikt, int *cols, double *cf)
{
    int nc = 0, c, w, r, t;
    for (c = 0, w = 0; c < nh || w < nr;) {
        const int next_h = c < nh ? hc[c] : N + 1, next_w = w < nr ? i + w : N + 1;
        if (next_h <= next_w) {
            cols[nc++] = next_h;
            c++;
            w += next_h == next_w;
        } else {
            cols[nc++] = next_w;
            w++;
        }
    }
    for (r = 0; r < nr; r++) {
        const int row = i + r;
        for (t = 0, c = 0; t < nc; t++) {
            while (c < nh && hc[c] < cols[t]) {
                c++;
            }
            cf[r * (N + 3) + t] = c < nh && hc[c] == cols[t] ? ikt[c * N + row] : cols[t] == row ? 1.0 : 0.0;
        }
    }
    return nc;
}

/* The measurement update at master epoch `m` with the slave INS at (q, v, pos) and the
 * slave's (corrected) body rate w_pt there (aligner.kalman._measurement and
 * joseph_update): x, p updated, *nis, white[kf->m] the whitened innovation L^-1 innov.
 * ALIGNER_OK or ALIGNER_ERR_NUMERIC. */
int aligner_kf_update(const aligner_kf_t *kf, aligner_kf_work_t *restrict work, const aligner_nav_t *m,
                      const double q[4], const double v[3], const double pos[3], const double w_pt[3], double *x,
                      double *p, double *nis, double *white)
{
    aligner_kf_update_work_t *const ws = &work->update;
    double *const hv = ws->hv, *const ha = ws->ha, *const he = ws->he, *const hp = ws->hp, *const hs = ws->hs;
    double *const ph = ws->ph, *const kt = ws->kt, *const kg = ws->kg, *const kgrt = ws->kgrt, *const hst = ws->hst;
    double *const ikt = ws->ikt, *const a = ws->a, *const at = ws->at, *const krt = ws->krt, *const cfg = ws->cfg;
    double z[ALIGNER_KF_MAX_Z], s[ALIGNER_KF_MAX_Z * ALIGNER_KF_MAX_Z], l[ALIGNER_KF_MAX_Z * ALIGNER_KF_MAX_Z];
    double innov[ALIGNER_KF_MAX_Z], u[ALIGNER_KF_MAX_Z], dx[N], rpy_s[3], radii[2];
    double *const pc = a, *const bt = a; /* P on H's columns, then (I - K H) P, then b^T */
    const double **const src = ws->src;
    const int n = kf->n, mz = kf->m, nh = kf->nh, *hc = kf->hcols;
    int i, j, c, t, part, *const colg = ws->colg, *const ncg = ws->ncg;
    aligner_euler_from_quat(q, rpy_s);
    aligner_kalman_measurement_jacobians(m->rpy_rad, m->v_ned_mps, m->lat_rad, m->h_m, w_pt, hv, ha, he, hp);
    for (part = 0; part < kf->cfg.n_measurements; part++) {
        const int kind = kf->cfg.measurements[part];
        const double *hfull = kind == ALIGNER_KF_VELOCITY ? hv
                              : kind == ALIGNER_KF_POSITION ? hp
                              : kf->cfg.attitude_form == ALIGNER_KF_ROTVEC ? ha : he;
        double *zp = z + 3 * part;
        if (kind == ALIGNER_KF_VELOCITY) {
            for (i = 0; i < 3; i++) {
                zp[i] = v[i] - m->v_ned_mps[i];
            }
        } else if (kind == ALIGNER_KF_ATTITUDE) {
            if (kf->cfg.attitude_form == ALIGNER_KF_ROTVEC) {
                /* from the quaternions, not the slave's Euler angles (they lose digits
                 * near pitch +-90 deg) */
                double q_m[4];
                aligner_quat_from_euler(m->rpy_rad, q_m);
                aligner_rotvec_between(q_m, q, zp);
            } else {
                for (i = 0; i < 3; i++) {
                    zp[i] = aligner_wrap_pi(rpy_s[i] - m->rpy_rad[i]);
                }
            }
        } else {
            const double dp0 = pos[0] - m->lat_rad, dp1 = aligner_wrap_pi(pos[1] - m->lon_rad), dp2 = pos[2] - m->h_m;
            aligner_earth_radii(m->lat_rad, radii);
            zp[0] = (radii[0] + m->h_m) * dp0;
            zp[1] = (radii[1] + m->h_m) * cos(m->lat_rad) * dp1;
            zp[2] = -dp2;
        }
        for (i = 0; i < 3; i++) {
            for (j = 0; j < n; j++) {
                hs[(3 * part + i) * N + j] = hfull[i * N + kf->keep[j]] * kf->d[j];
            }
        }
    }
    /* innovation z - H x (the sums over H's columns, hcols: its other entries are zero) */
    for (i = 0; i < mz; i++) {
        double sx = 0.0;
        for (c = 0; c < nh; c++) {
            sx += hs[i * N + hc[c]] * x[hc[c]];
        }
        innov[i] = z[i] - sx;
    }
    /* PH = P H^T, row i the sum over H's columns c ascending of P_i,hc[c] times row c of
     * H^T (hst, H's columns as rows); pc: P's rows on H's columns */
    for (c = 0; c < nh; c++) {
        for (j = 0; j < mz; j++) {
            hst[c * ALIGNER_KF_MAX_Z + j] = hs[j * N + hc[c]];
        }
        src[c] = hst + c * ALIGNER_KF_MAX_Z;
    }
    for (i = 0; i < n; i++) {
        for (c = 0; c < nh; c++) {
            pc[i * N + c] = p[i * N + hc[c]];
        }
    }
    for (i = 0; i < n; i += i + 3 <= n ? 3 : 1) {
        aligner_kf_rows_times(i + 3 <= n ? 3 : 1, pc + i * N, N, nh, src, mz, ph + i * ALIGNER_KF_MAX_Z,
                              ALIGNER_KF_MAX_Z);
    }
    /* S = H P H^T + R, symmetrised */
    for (i = 0; i < mz; i++) {
        for (j = 0; j < mz; j++) {
            double ss = 0.0;
            for (c = 0; c < nh; c++) {
                ss += hs[i * N + hc[c]] * ph[hc[c] * ALIGNER_KF_MAX_Z + j];
            }
            s[i * mz + j] = ss;
        }
        s[i * mz + i] += kf->r_diag[i];
    }
    for (i = 0; i < mz; i++) {
        for (j = 0; j < i; j++) {
            const double e = 0.5 * (s[i * mz + j] + s[j * mz + i]);
            s[i * mz + j] = e;
            s[j * mz + i] = e;
        }
    }
    for (i = 0; i < ALIGNER_KF_MAX_Z * ALIGNER_KF_MAX_Z; i++) {
        l[i] = 0.0;
    }
    if (!cholesky(s, mz, l)) {
        return ALIGNER_ERR_NUMERIC;
    }
    /* K = PH S^-1: row i of K solves S k = row i of PH, by chol_solve's substitutions,
     * every row at once (kt = K^T: each row's operations those of chol_solve, in its order) */
    for (j = 0; j < mz; j++) {
        for (i = 0; i < n; i++) {
            kt[j * N + i] = ph[i * ALIGNER_KF_MAX_Z + j];
        }
    }
    for (j = 0; j < mz; j++) {
        double *kj = kt + j * N;
        for (c = 0; c < j; c++) {
            const double e = l[j * mz + c], *kc = kt + c * N;
            for (i = 0; i < n; i++) {
                kj[i] -= e * kc[i];
            }
        }
        for (i = 0; i < n; i++) {
            kj[i] /= l[j * mz + j];
        }
    }
    for (j = mz - 1; j >= 0; j--) {
        double *kj = kt + j * N;
        for (c = j + 1; c < mz; c++) {
            const double e = l[c * mz + j], *kc = kt + c * N;
            for (i = 0; i < n; i++) {
                kj[i] -= e * kc[i];
            }
        }
        for (i = 0; i < n; i++) {
            kj[i] /= l[j * mz + j];
        }
    }
    for (i = 0; i < mz; i++) {
        u[i] = innov[i];
    }
    chol_solve(l, mz, u);
    /* white = L^-1 innov (forward substitution) */
    for (i = 0; i < mz; i++) {
        double w = innov[i];
        for (c = 0; c < i; c++) {
            w -= l[i * mz + c] * white[c];
        }
        white[i] = w / l[i * mz + i];
    }
    *nis = 0.0;
    for (i = 0; i < mz; i++) {
        *nis += innov[i] * u[i];
    }
    /* x += K innov (each entry's sum over z ascending) */
    for (i = 0; i < n; i++) {
        dx[i] = 0.0;
    }
    for (j = 0; j < mz; j++) {
        const double e = innov[j], *kj = kt + j * N;
        for (i = 0; i < n; i++) {
            dx[i] += kj[i] * e;
        }
    }
    for (i = 0; i < n; i++) {
        x[i] += dx[i];
    }
    /* Joseph form: P = (I - K H) P (I - K H)^T + K R K^T, symmetrised. I - K H differs
     * from I only in H's columns: ikt holds those as rows (ikt[c * N + i] the entry at row
     * i, column hc[c]), and the products run over them and the diagonal, in ascending
     * column order (the dense products' sums without their zero terms). ikt: row c the
     * sum over z ascending of H_z,hc[c] times row z of K^T, from the identity's */
    for (j = 0; j < mz; j++) {
        src[j] = kt + j * N;
    }
    for (c = 0; c < nh; c += c + 3 <= nh ? 3 : 1) {
        aligner_kf_rows_times(c + 3 <= nh ? 3 : 1, hst + c * ALIGNER_KF_MAX_Z, ALIGNER_KF_MAX_Z, mz, src, n,
                              ikt + c * N, N);
    }
    for (c = 0; c < nh; c++) {
        for (i = 0; i < n; i++) {
            ikt[c * N + i] = (i == hc[c] ? 1.0 : 0.0) - ikt[c * N + i];
        }
    }
    /* a = (I - K H) P, three rows at a time over the union of their columns (H's and the
     * rows' own, ascending: the coefficient of another row's own column is an exact zero,
     * which changes no bit of a sum begun at +0.0) */
    for (i = 0; i < n; i += i + 3 <= n ? 3 : 1) {
        const int nr = i + 3 <= n ? 3 : 1;
        const int nc = joseph_columns(hc, nh, i, nr, ikt, colg + i * (N + 3), cfg + i * (N + 3));
        ncg[i] = nc;
        for (t = 0; t < nc; t++) {
            src[t] = p + colg[i * (N + 3) + t] * N;
        }
        aligner_kf_rows_times(nr, cfg + i * (N + 3), N + 3, nc, src, n, a + i * N, N);
    }
    /* b = a (I - K H)^T + K R K^T, as its transpose bt: row j of a (I - K H)^T's transpose
     * is the sum over the columns c of row j of I - K H (H's and j, ascending) of its entry
     * times row c of a^T, three rows j at a time with the columns and entries found for the
     * product above (the same rows of I - K H); K R K^T's likewise over z of
     * K_jz times row z of (K R)^T. Entry (i, j) is the row-by-row form's: the same terms in
     * the same order (products commute bit for bit) */
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            at[j * N + i] = a[i * N + j];
        }
    }
    for (j = 0; j < mz; j++) {
        for (i = 0; i < n; i++) {
            kgrt[j * N + i] = kt[j * N + i] * kf->r_diag[j];
            kg[i * ALIGNER_KF_MAX_Z + j] = kt[j * N + i];
        }
    }
    for (i = 0; i < n;) {
        const int nr = i + 3 <= n ? 3 : 1, nc = ncg[i];
        for (t = 0; t < nc; t++) {
            src[t] = at + colg[i * (N + 3) + t] * N;
        }
        aligner_kf_rows_times(nr, cfg + i * (N + 3), N + 3, nc, src, n, bt + i * N, N);
        for (t = 0; t < mz; t++) {
            src[t] = kgrt + t * N;
        }
        aligner_kf_rows_times(nr, kg + i * ALIGNER_KF_MAX_Z, ALIGNER_KF_MAX_Z, mz, src, n, krt + i * N, N);
        i += nr;
    }
    for (i = 0; i < n; i++) {
        for (j = 0; j <= i; j++) {
            const double bij = bt[j * N + i] + krt[j * N + i], bji = bt[i * N + j] + krt[i * N + j];
            p[i * N + j] = 0.5 * (bij + bji);
            p[j * N + i] = p[i * N + j];
        }
    }
    return aligner_kf_finite_n(x, n) && isfinite(*nis) ? ALIGNER_OK : ALIGNER_ERR_NUMERIC;
}
