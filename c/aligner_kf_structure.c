/*
 * aligner_kf_structure: the Kalman filter's structural zeros in a configuration, found once
 * at aligner_kf_init: the noise's (G's columns with a density, the noisy states), the
 * model's (F's and H's nonzeros, Phi's rows and their groups of three) and the
 * propagation's sparse form built from them (what aligner_kf_cov.c's propagation and
 * aligner_kf_update.c skip). C99, <math.h> only, no allocation, no global state.
 */
#include "aligner_kf_internal.h"

/* The noise's structure in the configuration (what aligner_kf_propagate skips): per
 * kept state the noise columns of G with a nonzero density (G's nonzero pattern, from
 * the generated G at a generic point: an entry zero there is zero everywhere; the IMU
 * correction only mixes the columns of one sensor), the noisy states (rows with any),
 * and the set the discrete Qd can fill (the dynamic and the noisy states). */
void aligner_kf_noise_structure(aligner_kf_t *kf)
{
    aligner_kf_structure_work_t *const ws = &kf->work.structure;   /* kf's scratch, not its stack */
    double *const fj = ws->fj, *const gj = ws->gj;
    const double rpy[3] = {0.3, 0.2, 0.7}, v[3] = {10.0, -3.0, 1.0}, f[3] = {0.3, -0.2, -9.7};
    const double w[3] = {0.01, 0.02, -0.03}, one[3] = {1.0, 1.0, 1.0};
    int i, l, is_dyn;
    aligner_kalman_jacobians(rpy, v, 0.6, 100.0, f, w, one, one, fj, gj);
    kf->nq = 0;
    kf->nw = 0;
    for (i = 0; i < kf->n; i++) {
        kf->nzc[i] = 0;
        for (l = 0; l < NW; l++) {
            if (gj[kf->keep[i] * NW + l] != 0.0 && kf->cfg.q_psd[l] != 0.0) {
                kf->nz[i * NW + kf->nzc[i]++] = l;
            }
        }
        kf->in_q[i] = kf->nzc[i] > 0;
        if (kf->in_q[i]) {
            kf->noisy[kf->nq++] = i;
        }
        is_dyn = kf->keep[i] < BA_ || kf->keep[i] >= THETA_;
        if (is_dyn || kf->in_q[i]) {
            kf->wset[kf->nw++] = i;
        }
    }
}

/* The propagation's sparse form from the structure (aligner_kf_model_structure): the
 * dynamic index of each state and the constant states; per noise input the states it
 * drives and per noisy state the noisy states Qc couples it to (a shared input); the
 * entries of Qd's lower triangle that can be nonzero, with the terms of the series there
 * (Qc, F Qc or its transpose: F's noisy columns coupled by Qc), the flexure's blocks
 * always; the places of the flexure's exact 2x2 blocks in A and in that list; per F
 * nonzero the scaling d[j] / d[i]. */
static void sparse_structure(aligner_kf_t *kf)
{
    aligner_kf_structure_work_t *const ws = &kf->work.structure;
    unsigned char *const share = ws->share, *const fqs = ws->fqs, *const fon = ws->fon;
    const int n = kf->n, nd = kf->n_dyn;
    int i, j, l, u, v, di, pass, n_series = 0;
    kf->n_const = 0;
    for (i = 0; i < n; i++) {
        kf->dyn_of[i] = -1;
    }
    for (di = 0; di < nd; di++) {
        kf->dyn_of[kf->dyn[di]] = di;
    }
    for (i = 0; i < n; i++) {
        if (kf->dyn_of[i] < 0) {
            kf->consts[kf->n_const++] = i;
        }
    }
    for (l = 0; l < NW; l++) {
        kf->gnc[l] = 0;
    }
    for (i = 0; i < n; i++) {
        for (u = 0; u < kf->nzc[i]; u++) {
            l = kf->nz[i * NW + u];
            kf->gn[l * N + kf->gnc[l]++] = i;
        }
    }
    for (i = 0; i < n * n; i++) {
        share[i] = 0;
        fqs[i] = 0;
        fon[i] = 0;
    }
    for (l = 0; l < NW; l++) {
        for (u = 0; u < kf->gnc[l]; u++) {
            for (v = 0; v < kf->gnc[l]; v++) {
                share[kf->gn[l * N + u] * n + kf->gn[l * N + v]] = 1;
            }
        }
    }
    for (i = 0; i < n; i++) {
        kf->qnc[i] = 0;
        for (j = 0; j < n; j++) {
            if (share[i * n + j]) {
                kf->qn[i * N + kf->qnc[i]++] = j;
            }
        }
    }
    /* (F Qc)_ij can be nonzero: row i dynamic, F_i,c nonzero for a noisy c that Qc couples to j */
    for (di = 0; di < nd; di++) {
        const int i1 = kf->dyn[di];
        for (u = 0; u < kf->fqc[di]; u++) {
            const int c = kf->fqz[di * N + u];
            for (v = 0; v < kf->qnc[c]; v++) {
                fqs[i1 * n + kf->qn[c * N + v]] = 1;
            }
        }
        for (u = 0; u < kf->fnzc[di]; u++) {
            j = kf->fnz[di * N + u];
            kf->fsc[di * N + u] = kf->d[j] / kf->d[i1];
            fon[i1 * n + j] = 1;
        }
    }
    /* the series' entries first (nqd of them), then those only the third-order term of the
     * per-interval propagation fills (up to nqd3) */
    kf->nqd = 0;
    for (pass = 0; pass < 2; pass++) {
        for (u = 0; u < kf->nw; u++) {
            const int r = kf->wset[u];
            for (v = 0; v <= u; v++) {
                const int c = kf->wset[v];
                const int flex = kf->theta >= 0 && c >= kf->theta && r < kf->theta + 6 && (r - c == 0 || r - c == 3);
                int kind = (share[r * n + c] ? 1 : 0) | (fqs[r * n + c] ? 2 : 0) | (fqs[c * n + r] ? 4 : 0);
                /* 8: (F Qc F^T)_rc can be nonzero (the interval's third-order term): r, c
                 * dynamic, F Qc's row r and F's row c share a noisy column */
                for (l = 0; l < kf->nq && kf->dyn_of[r] >= 0 && kf->dyn_of[c] >= 0; l++) {
                    const int jn = kf->noisy[l];
                    if (fqs[r * n + jn] && fon[c * n + jn]) {
                        kind |= 8;
                        break;
                    }
                }
                if (pass == 0 ? (kind & 7) || flex : kind == 8 && !flex) {
                    int *q = kf->qd + 3 * kf->nqd;
                    if (flex) {
                        const int ax = (c - kf->theta) % 3, which = r == c ? (r < kf->theta + 3 ? 0 : 2) : 1;
                        kf->flex_q[3 * ax + which] = kf->nqd;
                    }
                    q[0] = r;
                    q[1] = c;
                    q[2] = kind;
                    kf->nqd++;
                }
            }
        }
        if (pass == 0) {
            n_series = kf->nqd;
        }
    }
    kf->nqd3 = kf->nqd;
    kf->nqd = n_series;
    if (kf->theta >= 0) {
        for (i = 0; i < 3; i++) {
            const int r[2] = {kf->theta + i, kf->theta + 3 + i};
            for (u = 0; u < 2; u++) {
                for (v = 0; v < 2; v++) {
                    const int da = kf->dyn_of[r[u]];
                    kf->flex_a[4 * i + 2 * u + v] = da * N + r[v];
                }
            }
        }
    }
}

/* The model's structure in the configuration (what aligner_kf_propagate and
 * aligner_kf_update skip): an entry of F or H is structurally nonzero if the generated
 * model gives it a nonzero value at either of two generic points (an entry zero at both
 * is zero everywhere: the entries are products of trigonometric and rational functions
 * of the inputs). With additive states the feedback turns the bias and axis-matrix
 * columns of the eps and dv rows by a 3x3 matrix (aligner_kf_propagate), so there a
 * column nonzero in one row of the block is counted in all three. F's rows per dynamic
 * state; Phi's rows from F's (I + F + F^2, plus the flexure's exact 2x2 blocks); H's
 * columns over the measurements kept. */
void aligner_kf_model_structure(aligner_kf_t *kf)
{
    static const double rpy[2][3] = {{0.3, 0.2, 0.7}, {-1.1, 0.45, -2.3}};
    static const double v[2][3] = {{10.0, -3.0, 1.0}, {-7.5, 22.0, -0.4}};
    static const double f[2][3] = {{0.3, -0.2, -9.7}, {-1.2, 0.8, -9.1}};
    static const double w[2][3] = {{0.01, 0.02, -0.03}, {-0.2, 0.07, 0.11}};
    static const double lat[2] = {0.6, -0.9}, h[2] = {100.0, 2500.0};
    static const double om[2][3] = {{1.0, 1.0, 1.0}, {12.0, 9.0, 14.0}}, ze[2][3] = {{1.0, 1.0, 1.0}, {0.1, 0.2, 0.3}};
    aligner_kf_structure_work_t *const ws = &kf->work.structure;   /* kf's scratch, not its stack */
    double *const fj = ws->fj, *const gj = ws->gj, *const hv = ws->hv, *const ha = ws->ha, *const he = ws->he;
    double *const hp = ws->hp;
    unsigned char *const fnz = ws->fnz, *const hnz = ws->hnz;
    const int n = kf->n, nd = kf->n_dyn;
    int pt, i, j, l, di, part;
    for (i = 0; i < N * N; i++) {
        fnz[i] = 0;
    }
    for (i = 0; i < N; i++) {
        hnz[i] = 0;
    }
    for (pt = 0; pt < 2; pt++) {
        aligner_kalman_jacobians(rpy[pt], v[pt], lat[pt], h[pt], f[pt], w[pt], om[pt], ze[pt], fj, gj);
        for (i = 0; i < N * N; i++) {
            fnz[i] |= fj[i] != 0.0;
        }
        aligner_kalman_measurement_jacobians(rpy[pt], v[pt], lat[pt], h[pt], w[pt], hv, ha, he, hp);
        for (part = 0; part < kf->cfg.n_measurements; part++) {
            const int kind = kf->cfg.measurements[part];
            const double *hf = kind == ALIGNER_KF_VELOCITY ? hv
                               : kind == ALIGNER_KF_POSITION ? hp
                               : kf->cfg.attitude_form == ALIGNER_KF_ROTVEC ? ha : he;
            for (i = 0; i < 3; i++) {
                for (j = 0; j < N; j++) {
                    hnz[j] |= hf[i * N + j] != 0.0;
                }
            }
        }
    }
    if (kf->additive) {
        int s, r, c;
        for (s = 0; s < 2; s++) {
            const int row = s == 0 ? DV_ : EPS_, bias = s == 0 ? BA_ : BG_, mm = s == 0 ? MA_ : MG_;
            for (c = 0; c < 9; c++) {
                const int col = c < 3 ? bias + c : mm + c - 3;
                const int any = fnz[row * N + col] | fnz[(row + 1) * N + col] | fnz[(row + 2) * N + col];
                for (r = 0; r < 3; r++) {
                    fnz[(row + r) * N + col] = (unsigned char)any;
                }
            }
        }
    }
    kf->nh = 0;
    for (j = 0; j < n; j++) {
        if (hnz[kf->keep[j]]) {
            kf->hcols[kf->nh++] = j;
        }
    }
    for (di = 0; di < nd; di++) {
        const int row = kf->keep[kf->dyn[di]];
        kf->fnzc[di] = 0;
        kf->fqc[di] = 0;
        for (j = 0; j < n; j++) {
            if (fnz[row * N + kf->keep[j]]) {
                kf->fnz[di * N + kf->fnzc[di]++] = j;
                if (kf->in_q[j]) {
                    kf->fqz[di * N + kf->fqc[di]++] = j;
                }
            }
        }
    }
    for (di = 0; di < nd; di++) {
        const int row = kf->keep[kf->dyn[di]];
        kf->pnzc[di] = 0;
        for (j = 0; j < n; j++) {
            int on = j == kf->dyn[di] || fnz[row * N + kf->keep[j]];
            for (l = 0; !on && l < nd; l++) {
                const int mid = kf->keep[kf->dyn[l]];
                on = fnz[row * N + mid] && fnz[mid * N + kf->keep[j]];
            }
            if (kf->theta >= 0 && row >= THETA_) {   /* the flexure's exact 2x2 block */
                on = on || j == kf->dyn[di] + (row >= ALIGNER_KALMAN_STATE_THETA_DOT ? -3 : 3);
            }
            if (on) {
                kf->pnz[di * N + kf->pnzc[di]++] = j;
            }
        }
    }
    /* groups of three dynamic rows (a navigation error's three axes): on the union of
     * their structures when that adds at most a quarter more entries, so that B = A P
     * and B A^T take the three rows together (aligner_kf_propagate); the entries added
     * are zeros of A, which change no bit of the sums (a finite sum begun at +0.0 is
     * never -0.0, and adding +-0.0 to it is exact) */
    for (di = 0; di < nd; di++) {
        kf->dgrp[di] = 1;
    }
    for (di = 0; di + 2 < nd; di += 3) {
        unsigned char on[N];
        int cnt = 0, tot = kf->pnzc[di] + kf->pnzc[di + 1] + kf->pnzc[di + 2], g;
        for (j = 0; j < n; j++) {
            on[j] = 0;
        }
        for (g = 0; g < 3; g++) {
            for (l = 0; l < kf->pnzc[di + g]; l++) {
                on[kf->pnz[(di + g) * N + l]] = 1;
            }
        }
        for (j = 0; j < n; j++) {
            cnt += on[j];
        }
        if (4 * 3 * cnt <= 5 * tot) {
            for (g = 0; g < 3; g++) {
                kf->pnzc[di + g] = 0;
                for (j = 0; j < n; j++) {
                    if (on[j]) {
                        kf->pnz[(di + g) * N + kf->pnzc[di + g]++] = j;
                    }
                }
            }
            kf->dgrp[di] = 3;
            kf->dgrp[di + 1] = 0;
            kf->dgrp[di + 2] = 0;
        }
    }
    sparse_structure(kf);
}
