"""Misalignment between the master's and the slave's frames (paper eq. 1-5).

eps is the rotation from the master's (true) navigation frame to the slave's computed one,
resolved in n (docs/formulation.md section 2):

    C_hat_b^n = exp([eps x]) C_b^n,    [eps x] ~= C_hat (C)^T - I     (paper eq. 1-3)

with C from the master's Euler angles and C_hat from the slave's. Three forms:
  exact         vee(log(C_hat C^T))                                  (eq. 3, no truncation)
  first order   linear in d = rpy_slave - rpy_master at the master's attitude, error O(d^2)
  second order  the eq. 5 expansion with its products of d, error O(d^3)

The first- and second-order forms come from the series of log(C(a + t d) C(a)^T) in t:
with C(a + t d) C(a)^T = I + A1 t + A2 t^2 + O(t^3), log = A1 t + (A2 - A1^2 / 2) t^2 + O(t^3),
and the rotation identities reduced exactly by trig_reduce.
"""
from __future__ import annotations

import sympy as sp

from .codegen import Arg, Family, GenFunction
from .symbolic import dcm_from_euler, trig_reduce, vee

RPY_M = sp.Matrix(sp.symbols("phi theta psi", real=True))
RPY_S = sp.Matrix(sp.symbols("phi_hat theta_hat psi_hat", real=True))
D_RPY = sp.Matrix(sp.symbols("d_phi d_theta d_psi", real=True))
C_M = sp.Matrix(3, 3, sp.symbols("cm0:9", real=True))
C_S = sp.Matrix(3, 3, sp.symbols("cs0:9", real=True))

_DOC_M = "master (true) roll, pitch, yaw, rad (ZYX)"
_DOC_S = "slave (computed) roll, pitch, yaw, rad (ZYX)"
_DOC_D = "slave minus master roll, pitch, yaw, rad, each wrapped to (-pi, pi]"
_DOC_EPS = "misalignment eps, rad, resolved in NED (slave's computed frame relative to master's)"


def dcm_from_euler_expr() -> sp.Matrix:
    """C_b^n = Rz(psi) Ry(theta) Rx(phi) at the master's angles."""
    return dcm_from_euler(RPY_M)


def misalignment_exact_expr() -> sp.Matrix:
    """eps = vee(log(C_hat C^T)) exactly: R = C_hat C^T, s = vee(R - R^T)/2 = sin(t) u,
    cos(t) = (tr R - 1)/2, t = atan2(|s|, cos t), eps = (t / |s|) s; t/|s| = asin(x)/x
    by its series below |s|^2 = 1e-6 (next term 5 x^6/112 < 1e-19). Valid for t < pi."""
    return _log_rotation(dcm_from_euler(RPY_S) * dcm_from_euler(RPY_M).T)


def misalignment_exact_dcm_expr() -> sp.Matrix:
    """misalignment_exact from the two DCMs themselves (C_hat C^T of their entries): the
    same formula, for a caller that has the matrices (the C runtime's slave INS keeps a
    quaternion, so its Euler angles and their sines need not be computed)."""
    return _log_rotation(C_S * C_M.T)


def _log_rotation(r: sp.Matrix) -> sp.Matrix:
    """vee(log(r)) of a rotation matrix r below pi (misalignment_exact_expr's formula)."""
    s = vee(r)
    c = (r.trace() - 1) / 2
    x2 = (s.T * s)[0]
    x = sp.sqrt(x2)
    k = sp.Piecewise((1 + x2 / 6 + 3 * x2**2 / 40, sp.StrictLessThan(x2, sp.Float("1e-6"))),
                     (sp.atan2(x, c) / x, True))
    return k * s


def _log_series():
    """A1 and A2 - A1^2/2 of log(C(a + t d) C(a)^T), reduced, in d = D_RPY (slave - master)."""
    t = sp.Symbol("t", real=True)
    d = D_RPY
    c_m = dcm_from_euler(RPY_M)
    c_t = dcm_from_euler(RPY_M + t * d)
    prod = c_t * c_m.T
    a1 = prod.diff(t).subs(t, 0)
    a2 = prod.diff(t, 2).subs(t, 0) / 2
    angles = list(RPY_M)
    a1 = trig_reduce(a1, angles)
    second = trig_reduce(a2 - a1 * a1 / 2, angles)
    return a1, second


def misalignment_first_order_expr() -> sp.Matrix:
    """eps to first order in d: vee(A1). Reduces to
    eps = [cos psi cos theta dphi - sin psi dtheta, sin psi cos theta dphi + cos psi dtheta,
    -sin theta dphi + dpsi] (checked in tests/test_derive_misalignment.py)."""
    a1, _ = _log_series()
    assert trig_reduce(a1 + a1.T, list(RPY_M)) == sp.zeros(3, 3), "A1 must be skew"
    return trig_reduce(vee(a1), list(RPY_M))


def misalignment_second_order_expr() -> sp.Matrix:
    """eps to second order in d (paper eq. 5): vee(A1 + A2 - A1^2/2)."""
    a1, second = _log_series()
    angles = list(RPY_M)
    assert trig_reduce(second + second.T, angles) == sp.zeros(3, 3), "log series term must be skew"
    return trig_reduce(vee(a1) + vee(second), angles)


def misalignment() -> Family:
    """The misalignment family: dcm, exact, first and second order."""
    inputs = [Arg("rpy_master_rad", RPY_M, _DOC_M), Arg("rpy_slave_rad", RPY_S, _DOC_S)]
    # the truncated forms take the Euler difference itself: no cancellation in
    # rpy_slave - rpy_master inside the expressions, and the caller wraps it across +-pi.
    inputs_d = [Arg("rpy_master_rad", RPY_M, _DOC_M), Arg("d_rpy_rad", D_RPY, _DOC_D)]
    return Family(
        name="misalignment",
        doc="Misalignment eps between master and slave frames (paper eq. 1-5), C_hat = exp([eps x]) C.",
        functions=[
            GenFunction("dcm_from_euler", "C_b^n = Rz(yaw) Ry(pitch) Rx(roll) (paper's [T]^NB).",
                        [Arg("rpy_rad", RPY_M, "roll, pitch, yaw, rad (ZYX)")],
                        [Arg("dcm_bn", dcm_from_euler_expr(), "C_b^n, body to NED")]),
            GenFunction("misalignment_exact", "eps = vee(log(C_hat C^T)), exact for rotations below pi.",
                        inputs, [Arg("eps_rad", misalignment_exact_expr(), _DOC_EPS)]),
            GenFunction("misalignment_exact_dcm", "misalignment_exact from C_b^n of the master and of the slave.",
                        [Arg("dcm_master", C_M, "master C_b^n, body to NED (row-major)"),
                         Arg("dcm_slave", C_S, "slave C_b^n, body to NED (row-major)")],
                        [Arg("eps_rad", misalignment_exact_dcm_expr(), _DOC_EPS)]),
            GenFunction("misalignment_first_order",
                        "eps linear in the Euler differences at the master's attitude; error O(d^2).",
                        inputs_d, [Arg("eps_rad", misalignment_first_order_expr(), _DOC_EPS)]),
            GenFunction("misalignment_second_order",
                        "eps to second order in the Euler differences (paper eq. 5); error O(d^3).",
                        inputs_d, [Arg("eps_rad", misalignment_second_order_expr(), _DOC_EPS)]),
        ],
    )
