"""Fisher information of a window: Cramer-Rao bound, unobservable directions.

For whitened residuals r(theta) with Jacobian J, the Fisher information of the window is
H = J^T J (= J^T W J unwhitened) and the Cramer-Rao bound on unknown i is
sqrt((H^-1)_ii). Which directions of theta does the maneuver determine?

Criterion (Belsley, Kuh & Welsch, "Regression Diagnostics", 1980, ch. 3): scale H to
unit diagonal, H~ = D^-1/2 H D^-1/2 with D = diag(H) (each unknown's information were it
the only one: the criterion is then free of units and of the noise level), and take
its eigen-decomposition H~ = V diag(l) V^T. The condition index of direction j is
k_j = sqrt(l_max / l_j): 1/l_j is the factor by which the collinearity of the unknowns
inflates the variance of that combination. BKW find that k > 30 marks a strong
dependence (the combination is determined more than 30 times worse in sigma than the
unknowns' own information would allow); such a direction is reported unobservable, by
name ("b_a_y with mu_x, mu_z": the unknowns with weight >= 0.1 of its largest in the
scaled eigenvector). An unknown is unobservable when the unobservable directions carry
more than half of its variance (BKW's variance-decomposition proportion
sum_j in bad V_ij^2 / l_j / sum_k V_ik^2 / l_k > 0.5), when it has no information at all
(D_ii = 0), or when its bound exceeds half the physical scale in ABSOLUTE_SCALES (the
window does not even halve a generous a-priori range; that range also enters as a weak
prior, see :func:`analyse`). Unobservable unknowns are reported with
NaN value and sigma (null in JSON) and flag False, never as numbers.

The solve uses the pseudo-inverse that drops only numerically singular directions
(condition index > 1e5, i.e. l < 1e-10 l_max: the information there is at the rounding
level of the scaled matrix); sigma is sqrt of its diagonal, which for an observable
unknown includes the contribution of its weakly determined directions.

Public: :func:`analyse` (an :class:`Observability` of one Fisher matrix),
:func:`unknown_group`, :func:`absolute_scales`. The bound of a maneuver growing with the window, and the
`aligner observability` table, are in aligner.evaluation.observability.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

#: condition index above which a direction is unobservable (BKW: > 30 is strong dependence)
CONDITION_INDEX_LIMIT = 30.0
#: condition index above which a direction is dropped from the solve (rounding level)
SINGULAR_CONDITION_INDEX = 1e5
#: variance-decomposition proportion above which an unknown is unobservable (BKW)
PROPORTION_LIMIT = 0.5
#: weight (relative to the largest) for naming an unknown in a combination
NAME_WEIGHT = 0.1
#: bound above which an unknown is unobservable whatever the collinearity: the window
#: then says less than a generous a-priori range (b_a 1 m/s^2 ~ 0.1 g; b_g 0.5 rad/s ~
#: 29 deg/s, beyond consumer MEMS; mu 0.5 rad, the simulator's limit; lever arm 100 m;
#: time offset 10 s, the simulator's limit; an entry of the axis matrices M_a, M_g
#: (names "M_a_xx" ... "M_g_yz", docs/sensor-model.md) 0.05, dimensionless: three to
#: five times the uncalibrated consumer grade's 1.5 % scale factor and 10 mrad axis
#: misalignment, docs/sensor-model.md section 4).
ABSOLUTE_SCALES = {"b_a": 1.0, "b_g": 0.5, "mu": 0.5, "r": 100.0, "tau": 10.0, "M_a": 0.05, "M_g": 0.05}


@dataclass
class Observability:
    """Observability of one window.

    names: the unknowns (e.g. "b_a_x", "mu_z"). fisher: (p, p) Fisher information in SI.
    pinv: (p, p) covariance bound (pseudo-inverse, see the module docstring).
    sigma: (p,) Cramer-Rao bound per unknown, SI; NaN where unobservable.
    observable: (p,) bool. condition_index: (p,) of the scaled eigen-directions, sorted
    descending; combinations: names of the unobservable directions; directions: their
    scaled eigenvectors (rows), for the same directions; threshold: the limit used.
    """

    names: list
    fisher: np.ndarray
    pinv: np.ndarray
    sigma: np.ndarray
    observable: np.ndarray
    condition_index: np.ndarray
    combinations: list = field(default_factory=list)
    directions: np.ndarray | None = None
    threshold: float = CONDITION_INDEX_LIMIT

    def as_dict(self) -> dict:
        return dict(names=list(self.names), sigma=[None if not np.isfinite(s) else float(s) for s in self.sigma],
                    observable=[bool(b) for b in self.observable], combinations=list(self.combinations),
                    condition_index=[float(c) for c in self.condition_index],
                    condition_index_threshold=self.threshold)


def unknown_group(name: str) -> str:
    """The group of an unknown's name: \"b_a_x\" -> \"b_a\", \"mu_z\" -> \"mu\", \"tau\" -> \"tau\",
    \"M_a_xy\" -> \"M_a\"."""
    return name.rsplit("_", 1)[0] if name.count("_") >= 1 and name != "tau" else name


@functools.lru_cache(maxsize=None)
def _scales(names: tuple) -> np.ndarray:
    return np.array([ABSOLUTE_SCALES.get(unknown_group(n), math.inf) for n in names])


def absolute_scales(names) -> np.ndarray:
    """(p,) the a-priori scale (ABSOLUTE_SCALES, SI) of each named unknown; inf for a
    name without one."""
    return _scales(tuple(names)).copy()


def analyse(fisher: np.ndarray, names, prior: bool = True) -> Observability:
    """Observability of a Fisher information matrix (p, p) over the unknowns `names`.

    prior: add the information of a zero-mean prior of standard deviation
    ABSOLUTE_SCALES to the diagonal first. It changes nothing the data determine (its
    information is ~1e-10 of theirs), but keeps an unknown the data say (almost)
    nothing about (a lever-arm axis along a pure rotation's axis, whose effect is the
    Earth rate squared, 5e-9 s^-2, times r) from being counted collinear with the biases:
    such an unknown comes out with its prior sigma and is unobservable by the absolute
    test, and the biases it would have confused stay observable."""
    h = np.asarray(fisher, dtype=float)
    h = 0.5 * (h + h.T)
    names = list(names)
    p = len(names)
    scales = _scales(tuple(names))
    if prior:
        h = h + np.diag(1.0 / scales ** 2)
    d = np.diag(h).copy()
    info = d > 0  # an unknown with no information at all
    idx = np.flatnonzero(info)
    all_info = idx.size == p
    observable = np.zeros(p, dtype=bool)
    pinv = np.zeros((p, p))
    cond = np.full(p, np.inf)
    combos, dirs = [], []
    if idx.size:
        s = 1.0 / np.sqrt(d[idx])
        hs = (h if all_info else h[np.ix_(idx, idx)]) * s[:, None] * s[None, :]
        lam, vec = np.linalg.eigh(hs)
        lam_max = float(lam[-1])
        # eigenvalues below the rounding level of the scaled matrix (p eps l_max) are
        # noise: floor them there (a floor far below would let a rounding-level loading
        # of an independent unknown on a null direction claim its variance)
        lam_c = np.maximum(lam, lam_max * np.finfo(float).eps * max(len(idx), 1))
        ci = np.sqrt(lam_max / lam_c)
        bad = ci > CONDITION_INDEX_LIMIT
        keep = ci <= SINGULAR_CONDITION_INDEX
        ps = (vec[:, keep] / lam_c[keep]) @ vec[:, keep].T
        if all_info:
            pinv = ps * s[:, None] * s[None, :]
        else:
            pinv[np.ix_(idx, idx)] = ps * s[:, None] * s[None, :]
        contrib = vec ** 2 / lam_c[None, :]
        prop_bad = contrib[:, bad].sum(axis=1) / contrib.sum(axis=1)
        observable[idx] = prop_bad <= PROPORTION_LIMIT
        cond[: len(ci)] = np.sort(ci)[::-1]
        for j in np.flatnonzero(bad)[np.argsort(-ci[bad])]:
            v = vec[:, j]
            order = np.argsort(-np.abs(v))
            big = [int(i) for i in order if abs(v[i]) >= NAME_WEIGHT * abs(v[order[0]])]
            nm = [names[idx[i]] for i in big]
            head = nm[0]
            rest = [n for n in nm[1:]]
            combos.append(head + (" with " + ", ".join(rest) if rest else " alone"))
            full = np.zeros(p)
            full[idx] = v
            dirs.append(full)
    for i in np.flatnonzero(~info):
        combos.append(f"{names[i]} alone (no information)")
    sigma = np.sqrt(np.maximum(np.diag(pinv), 0.0))
    # half the prior sigma: the data must at least halve the a-priori range
    observable &= ~(sigma > 0.5 * scales)
    sigma = np.where(observable, sigma, np.nan)
    return Observability(names=names, fisher=h, pinv=pinv, sigma=sigma, observable=observable,
                         condition_index=cond, combinations=combos,
                         directions=np.array(dirs) if dirs else np.zeros((0, p)))


@dataclass
class Solutions:
    """:func:`analyse` of a stack of K Fisher matrices, the parts a series of estimates
    needs: pinv (K, p, p), sigma (K, p) (NaN where unobservable), observable (K, p)."""

    pinv: np.ndarray
    sigma: np.ndarray
    observable: np.ndarray


def analyse_many(fishers: np.ndarray, names, prior: bool = True) -> Solutions:
    """:func:`analyse` of each of the Fisher matrices (K, p, p) at once: its pinv, sigma and
    observable flags, by the same operations on the stack (one batched eigendecomposition
    instead of K calls: a growing window's series solves every update_interval_s). A
    matrix with an unknown of no information at all goes through analyse itself."""
    hh = np.asarray(fishers, dtype=float)
    k_n, p = hh.shape[0], hh.shape[-1]
    names = list(names)
    scales = _scales(tuple(names))
    h = 0.5 * (hh + np.swapaxes(hh, 1, 2))
    if prior:
        h = h + np.diag(1.0 / scales ** 2)
    d = np.diagonal(h, axis1=1, axis2=2)
    pinv = np.zeros((k_n, p, p))
    sigma = np.full((k_n, p), np.nan)
    observable = np.zeros((k_n, p), dtype=bool)
    full = np.all(d > 0, axis=1)
    for i in np.flatnonzero(~full):
        o = analyse(hh[i], names, prior=prior)
        pinv[i], sigma[i], observable[i] = o.pinv, o.sigma, o.observable
    if not full.any():
        return Solutions(pinv, sigma, observable)
    h, d = h[full], d[full]
    s = 1.0 / np.sqrt(d)
    hs = h * s[:, :, None] * s[:, None, :]
    lam, vec = np.linalg.eigh(hs)
    lam_max = lam[:, -1:]
    lam_c = np.maximum(lam, lam_max * np.finfo(float).eps * max(p, 1))
    ci = np.sqrt(lam_max / lam_c)
    bad = ci > CONDITION_INDEX_LIMIT
    keep = ci <= SINGULAR_CONDITION_INDEX
    ps = np.where(keep[:, None, :], vec / lam_c[:, None, :], 0.0) @ np.swapaxes(vec, 1, 2)
    pv = ps * s[:, :, None] * s[:, None, :]
    contrib = vec ** 2 / lam_c[:, None, :]
    prop_bad = np.where(bad[:, None, :], contrib, 0.0).sum(axis=2) / contrib.sum(axis=2)
    obs = prop_bad <= PROPORTION_LIMIT
    sg = np.sqrt(np.maximum(np.diagonal(pv, axis1=1, axis2=2), 0.0))
    obs &= ~(sg > 0.5 * scales)
    pinv[full], observable[full], sigma[full] = pv, obs, np.where(obs, sg, np.nan)
    return Solutions(pinv, sigma, observable)


def smallest_singular_values_3x3(j: np.ndarray) -> np.ndarray:
    """Smallest singular value (M,) of each of M 3x3 matrices j (M, 3, 3), vectorised.

    Near a multiple of an orthogonal matrix (a rotation's Jacobian) by a closed form:
    sqrt of the smallest eigenvalue of G = j^T j by the trigonometric form of a symmetric
    3x3 matrix's eigenvalues (O. K. Smith, Comm. ACM 4(4), 1961), G = qI + pB with
    q = tr G / 3, p = ||G - qI||_F / sqrt 6, l_min = q + 2p cos(acos(det B / 2) / 3 +
    2 pi / 3). B's entries carry errors of eps q / p, which the arccos can raise to their
    square root near a double eigenvalue, so l_min's error is at most about eps q +
    sqrt(eps q p): used where p <= NEAR_ORTHOGONAL_P q, that is within 9 eps q, a few ulps
    of sigma. Every other matrix takes LAPACK's SVD (numpy.linalg.svd), about 1.7 us a
    matrix on small matrices where the closed form costs a tenth. A matrix with a NaN or an
    infinity gives NaN.
    """
    g = np.einsum("mki,mkj->mij", j, j)
    q = (g[:, 0, 0] + g[:, 1, 1] + g[:, 2, 2]) / 3.0
    off = g[:, 0, 1] ** 2 + g[:, 0, 2] ** 2 + g[:, 1, 2] ** 2
    d0, d1, d2 = g[:, 0, 0] - q, g[:, 1, 1] - q, g[:, 2, 2] - q
    p = np.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0)
    safe = np.where(p > 0.0, p, 1.0)
    b00, b11, b22 = d0 / safe, d1 / safe, d2 / safe
    b01, b02, b12 = g[:, 0, 1] / safe, g[:, 0, 2] / safe, g[:, 1, 2] / safe
    det_b = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
             + b02 * (b01 * b12 - b11 * b02))
    phi = np.arccos(np.clip(det_b / 2.0, -1.0, 1.0)) / 3.0
    l_min = np.where(p > 0.0, q + 2.0 * p * np.cos(phi + 2.0 * math.pi / 3.0), q)
    out = np.sqrt(np.maximum(l_min, 0.0))
    finite = np.all(np.isfinite(j), axis=(1, 2))
    far = finite & ~(p <= NEAR_ORTHOGONAL_P * q)
    if np.any(far):
        out[far] = np.linalg.svd(j[far], compute_uv=False)[:, -1]
    out[~finite] = np.nan                        # LAPACK would refuse them
    return out


#: p / q below which smallest_singular_values_3x3 uses its closed form (64 eps: an error
#: of at most eps q + sqrt(64) eps q)
NEAR_ORTHOGONAL_P = 64.0 * float(np.finfo(float).eps)
