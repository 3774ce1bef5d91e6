"""Rotations, one home (docs/formulation.md sections 1-2): DCMs, Euler angles, rotation
vectors, the skew matrix and the mounting rotation expm(-[mu x]).

Conventions: Euler angles are roll, pitch, yaw (ZYX: C_b^n = Rz(yaw) Ry(pitch) Rx(roll)),
rad; a rotation vector phi stands for expm([phi x]); [v x] is the skew (cross-product)
matrix of v. The numeric functions take numpy arrays (..., 3); :func:`expm_neg_skew_sx`
is the CasADi (symbolic) twin of :func:`mounting_dcm` for the least-squares models.
"""
from __future__ import annotations

import numpy as np

from ..generated import misalignment as _gen


def _rotation():
    # scipy.spatial takes longer to import than numpy itself: `import aligner` leaves it
    # until a rotation is first converted
    from scipy.spatial.transform import Rotation

    return Rotation


def wrap_pi(a):
    """Angles wrapped to [-pi, pi]. Values already inside are returned untouched: the
    modulo would round a small difference to a multiple of ulp(pi) = 4e-16 rad."""
    a = np.asarray(a, dtype=float)
    return np.where(np.abs(a) <= np.pi, a, (a + np.pi) % (2 * np.pi) - np.pi)


def dcm_from_euler(rpy_rad) -> np.ndarray:
    """C_b^n = Rz(yaw) Ry(pitch) Rx(roll) for rpy_rad (..., 3); returns (..., 3, 3)."""
    return _gen.dcm_from_euler(rpy_rad)


def euler_from_dcm(c, degrees: bool = False) -> np.ndarray:
    """Roll, pitch, yaw (ZYX) of C_b^n (..., 3, 3), rad (deg with degrees); inverse of
    :func:`dcm_from_euler` for |pitch| < 90 deg."""
    return _rotation().from_matrix(c).as_euler("ZYX", degrees=degrees)[..., ::-1]


def dcm_from_rotvec(phi) -> np.ndarray:
    """expm([phi x]) for rotation vectors phi (..., 3), rad; (..., 3, 3)."""
    return _rotation().from_rotvec(phi).as_matrix()


def rotvec_from_dcm(c) -> np.ndarray:
    """The rotation vector phi (rad) with expm([phi x]) = c; inverse of dcm_from_rotvec."""
    return _rotation().from_matrix(c).as_rotvec()


def rotvec_from_step_dcm(c) -> np.ndarray:
    """rotvec_from_dcm for DCMs c (M, 3, 3) that are mostly small rotations (the steps of
    an attitude series), vectorised: phi = atan2(s, (tr c - 1) / 2) / s * v with v the
    vector of (c - c^T) / 2 and s = |v| = sin |phi|. Its error is a few eps rad, as
    scipy's, up to 90 deg (there s >= |phi| 2 / pi, so v's rounding of an eps or so does
    not grow; a step of exactly zero gives 0); larger rotations go through
    rotvec_from_dcm (scipy), a rotation near 180 deg being ill-posed in v."""
    c = np.asarray(c, dtype=float)
    v = 0.5 * np.stack([c[:, 2, 1] - c[:, 1, 2], c[:, 0, 2] - c[:, 2, 0], c[:, 1, 0] - c[:, 0, 1]], axis=-1)
    cos_t = 0.5 * (c[:, 0, 0] + c[:, 1, 1] + c[:, 2, 2] - 1.0)
    s = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
    ratio = np.where(s > 0.0, np.arctan2(s, cos_t) / np.where(s > 0.0, s, 1.0), 1.0)
    phi = v * ratio[:, None]
    rest = ~(cos_t > 0.0)                       # NaN as well
    if np.any(rest):
        phi[rest] = rotvec_from_dcm(c[rest])
    return phi


def transposed_products(a, b) -> np.ndarray:
    """(K, 3, 3) a_k^T b_k of a, b (K, 3, 3): entry (i, l) the sum of a_k[j, i] b_k[j, l]
    from 0.0 over j = 0, 1, 2 in that order, two roundings a term (no fused multiply-add):
    numpy.einsum("kji,kjl->kil", a, b)'s numbers on numpy 2.4 (which does not promise its
    order), at about a fifth of its loop's cost."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for i in range(3):
        for m in range(3):
            s = 0.0 + a[:, 0, i] * b[:, 0, m]
            s += a[:, 1, i] * b[:, 1, m]
            s += a[:, 2, i] * b[:, 2, m]
            out[:, i, m] = s
    return out


#: step_rotations' last attitude series (a copy) and its result
_LAST_STEPS: list = []


def step_rotations(rpy_rad) -> tuple[np.ndarray, np.ndarray]:
    """(C (M, 3, 3), phi (M-1, 3)) of an attitude series rpy_rad (M, 3): its DCMs
    (dcm_from_euler) and the rotation vectors rotvec_from_dcm(C_k^T C_k+1) between
    neighbouring epochs, rad. The last series' result is kept and given again for a series
    equal to it bit for bit (the plausibility checks and the glitch screen take both from
    one master); the arrays are read-only, being shared."""
    rpy = np.asarray(rpy_rad, dtype=float)
    if _LAST_STEPS and _LAST_STEPS[0].shape == rpy.shape and np.array_equal(_LAST_STEPS[0], rpy):
        return _LAST_STEPS[1], _LAST_STEPS[2]
    c = dcm_from_euler(rpy)
    phi = rotvec_from_step_dcm(transposed_products(c[:-1], c[1:]))
    for a in (c, phi):
        a.flags.writeable = False
    _LAST_STEPS[:] = [rpy.copy(), c, phi]
    return c, phi


def skew(v) -> np.ndarray:
    """[v x] for v (3,): skew(v) @ w = cross(v, w)."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])


#: the largest mounting misalignment angle |mu|, rad: beyond pi a rotation vector wraps
#: round, and no mounting is misaligned by half a turn
MAX_MOUNTING_RAD = np.pi


def mounting_dcm(mu_rad, form="exp") -> np.ndarray:
    """C_sb for a mounting misalignment mu (rad, body axes; docs/formulation.md section 1):
    expm(-[mu x]) ("exp", a rotation) or its first order I - [mu x] ("linear").
    ValueError for a mu that is not finite or turns by more than MAX_MOUNTING_RAD."""
    mu = np.asarray(mu_rad, dtype=float)
    if mu.shape != (3,) or not np.all(np.isfinite(mu)):
        raise ValueError(f"the mounting misalignment must be 3 finite angles in rad, got {mu_rad!r}")
    # max-norm first: |mu|^2 overflows beyond 1.3e154 (scipy then returns NaN)
    if np.max(np.abs(mu)) > MAX_MOUNTING_RAD or np.linalg.norm(mu) > MAX_MOUNTING_RAD:
        raise ValueError(f"the mounting misalignment {mu.tolist()} rad turns by more than pi rad: no "
                         "mounting misalignment (are the angles in rad?)")
    if form == "linear":
        return np.eye(3) - skew(mu)
    return dcm_from_rotvec(-mu)


def expm_neg_skew_sx(mu):
    """CasADi: C_sb = expm(-[mu x]) by Rodrigues with the series of sin(a)/a,
    (1-cos a)/a^2 in a^2 = |mu|^2 (no sqrt: smooth at mu = 0; 6 terms, truncation < 1e-16
    for |mu| < 0.3). mu: a CasADi 3-vector."""
    import casadi as ca

    a2 = ca.dot(mu, mu)
    s, c, term_s, term_c = 0, 0, 1.0, 0.5
    for k in range(6):
        s += term_s
        c += term_c
        term_s *= -a2 / ((2 * k + 2) * (2 * k + 3))
        term_c *= -a2 / ((2 * k + 3) * (2 * k + 4))
    k_ = ca.skew(-mu)
    return ca.SX.eye(3) + s * k_ + c * ca.mtimes(k_, k_)


def dcm_from_small_rotvec(phi) -> np.ndarray:
    """dcm_from_rotvec, vectorised in numpy for rotation vectors phi (M, 3) rad: Rodrigues,
    I + s [phi x] + c [phi x]^2 with s = sin(a)/a and c = (1 - cos a)/a^2 = sin^2(a/2)/(a^2/2)
    written through numpy's sinc (no cancellation near a = |phi| = 0, exact at 0)."""
    phi = np.asarray(phi, dtype=float)
    a = np.sqrt(phi[:, 0] * phi[:, 0] + phi[:, 1] * phi[:, 1] + phi[:, 2] * phi[:, 2])
    s = np.sinc(a / np.pi)
    c = 0.5 * np.sinc(a / (2 * np.pi)) ** 2
    x, y, z = phi[:, 0], phi[:, 1], phi[:, 2]
    k = np.zeros((len(phi), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -z, y, -x
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = z, -y, x
    out = s[:, None, None] * k + c[:, None, None] * (k @ k)
    out[:, [0, 1, 2], [0, 1, 2]] += 1.0
    return out


def attitude_at_midpoints(rpy_rad, t_s, compiled: bool = True) -> np.ndarray:
    """Roll, pitch, yaw (rad, (M-1, 3)) at the step midpoints (t_k + t_k+1) / 2 of the
    attitude series rpy_rad (M, 3) at the epochs t_s (M,), M >= 4: a local fourth-order
    formula on SO(3). With C_j = dcm_from_euler(rpy_j) and the four epochs j nearest the
    step (k-1..k+2, shifted inward at the record's ends), the rotation vectors
    phi_j = log(C_k^T C_j) are interpolated by the cubic through them at the midpoint
    (Lagrange, on the real steps) and C_mid = C_k exp(phi_mid). phi(t) = log(C_k^T C(t)) is
    smooth, so the error is O(h^4) for step h at the ends as well (a rotation spline's
    natural end conditions give O(h^2) there); tests/test_rotations.py measures it. Yaw
    comes back in the series' convention ([0, 2 pi) if any yaw exceeds pi, else
    (-pi, pi]); pitch within +-90 deg. Every rotation phi_j must be below 90 deg.

    compiled: by c/aligner_midpoints.c (aligner.core.ins_kernel.attitude_midpoints) when
    it can be built, the numpy path's operations step by step (its 3x3 products summed in
    index order, numpy's may take BLAS's: a few ulp apart, tests/test_rotations.py); the
    numpy path below when not, or when a rotation phi_j reaches 90 deg."""
    from .samples import lagrange_weights

    rpy = np.asarray(rpy_rad, dtype=float)
    t = np.asarray(t_s, dtype=float)
    m = len(t)
    if m < 4 or rpy.shape != (m, 3):
        raise ValueError(f"need (M, 3) angles at M >= 4 epochs, got {rpy.shape} and {t.shape}")
    yaw_2pi = bool(np.any(rpy[:, 2] > np.pi))
    if compiled:
        from . import ins_kernel

        lib = ins_kernel.library()
        if lib is not None:
            out = ins_kernel.attitude_midpoints(lib, t, rpy, yaw_2pi)
            if out is not None:
                return out
    c = dcm_from_euler(rpy)
    k = np.arange(m - 1)
    idx = np.clip(k - 1, 0, m - 4)[:, None] + np.arange(4)[None, :]      # (M-1, 4) epochs
    rel = np.swapaxes(c[:-1], 1, 2)[:, None] @ c[idx]                     # C_k^T C_j
    phi = rotvec_from_step_dcm(rel.reshape(-1, 3, 3)).reshape(m - 1, 4, 3)
    t_mid = 0.5 * (t[:-1] + t[1:])
    w = lagrange_weights(t[idx] - t[:-1, None], t_mid - t[:-1])          # steps from t_k
    phi_mid = w[:, 0, None] * phi[:, 0] + w[:, 1, None] * phi[:, 1] + w[:, 2, None] * phi[:, 2] + w[:, 3, None] * phi[:, 3]
    c_mid = c[:-1] @ dcm_from_small_rotvec(phi_mid)
    out = np.empty((m - 1, 3))
    out[:, 0] = np.arctan2(c_mid[:, 2, 1], c_mid[:, 2, 2])
    out[:, 1] = np.arctan2(-c_mid[:, 2, 0], np.hypot(c_mid[:, 2, 1], c_mid[:, 2, 2]))
    out[:, 2] = np.arctan2(c_mid[:, 1, 0], c_mid[:, 0, 0])
    if yaw_2pi:
        out[:, 2] = np.mod(out[:, 2], 2 * np.pi)
    return out
