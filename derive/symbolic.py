"""Sympy building blocks shared by the derivations: rotations, skew/vee, WGS-84 constants,
and the trigonometric reduction that stands in for `simplify` on rotation products.

Frames and signs are those of docs/formulation.md section 2: body x fwd / y right / z down,
n = NED, C_b^n = Rz(yaw) Ry(pitch) Rx(roll).
"""
from __future__ import annotations

import sympy as sp

# --- WGS-84 and Somigliana constants (NIMA TR8350.2, 3rd ed., tables 3.1-3.4) --------------
# Kept symbolic during the derivation so that the expressions stay readable; replaced by
# their values (CONSTANT_VALUES) only when code is emitted.
A_WGS84 = sp.Symbol("a_wgs84", positive=True)          # semi-major axis, m
E2_WGS84 = sp.Symbol("e2_wgs84", positive=True)        # first eccentricity squared
F_WGS84 = sp.Symbol("f_wgs84", positive=True)          # flattening
OMEGA_IE = sp.Symbol("omega_ie", positive=True)        # Earth rate, rad/s
GAMMA_E = sp.Symbol("gamma_e", positive=True)          # normal gravity at the equator, m/s^2
K_SOMIGLIANA = sp.Symbol("k_somigliana", positive=True)  # Somigliana's constant
M_GRAV = sp.Symbol("m_grav", positive=True)            # omega^2 a^2 b / GM

_F = sp.Integer(1) / sp.Rational("298.257223563")
CONSTANT_VALUES = {
    A_WGS84: sp.Float("6378137.0", 30),
    F_WGS84: sp.Float(_F, 30),
    E2_WGS84: sp.Float(_F * (2 - _F), 30),
    OMEGA_IE: sp.Float("7.2921151467e-5", 30),
    GAMMA_E: sp.Float("9.7803253359", 30),
    K_SOMIGLIANA: sp.Float("0.00193185265241", 30),
    M_GRAV: sp.Float("0.00344978650684", 30),
}


def vec(name: str, n: int = 3) -> sp.Matrix:
    """A column of n real symbols name_0 .. name_{n-1}."""
    return sp.Matrix([sp.Symbol(f"{name}_{i}", real=True) for i in range(n)])


def skew(v) -> sp.Matrix:
    """[v x]: skew(v) * w == v.cross(w)."""
    return sp.Matrix([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def vee(m: sp.Matrix) -> sp.Matrix:
    """The vector of the skew-symmetric part of m (inverse of skew for skew m)."""
    return sp.Matrix([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / 2


def rot_x(a) -> sp.Matrix:
    c, s = sp.cos(a), sp.sin(a)
    return sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a) -> sp.Matrix:
    c, s = sp.cos(a), sp.sin(a)
    return sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a) -> sp.Matrix:
    c, s = sp.cos(a), sp.sin(a)
    return sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dcm_from_euler(rpy) -> sp.Matrix:
    """C_b^n = Rz(yaw) Ry(pitch) Rx(roll) for rpy = (roll, pitch, yaw) (paper's [T]^NB)."""
    return rot_z(rpy[2]) * rot_y(rpy[1]) * rot_x(rpy[0])


def trig_reduce(expr, angles):
    """Canonical form of a polynomial in sin/cos of `angles`: expand, then reduce modulo
    cos^2 + sin^2 - 1 for each angle (a Groebner basis, so the result is unique).

    This is the exact identity behind C C^T = I for a rotation built from those angles,
    applied without sympy's heuristic simplify: fast and deterministic.
    """
    angles = list(angles)
    cs = [sp.Dummy(f"c{i}") for i in range(len(angles))]
    ss = [sp.Dummy(f"s{i}") for i in range(len(angles))]
    fwd = {}
    for a, c, s in zip(angles, cs, ss):
        fwd[sp.cos(a)] = c
        fwd[sp.sin(a)] = s
    back = {v: k for k, v in fwd.items()}
    ideal = [c**2 + s**2 - 1 for c, s in zip(cs, ss)]

    def one(e):
        p = sp.expand(sp.sympify(e).xreplace(fwd))
        if p == 0:
            return sp.Integer(0)
        _, r = sp.reduced(p, ideal, *cs, *ss, order="lex")
        return sp.expand(r).xreplace(back)

    if isinstance(expr, sp.MatrixBase):
        return expr.applyfunc(one)
    return one(expr)


def rodrigues(phi) -> tuple[sp.Matrix, sp.Expr]:
    """exp([phi x]) for a rotation vector phi, exactly, with a series branch near zero.

    Returns (R, theta2). sin(t)/t and (1 - cos t)/t^2 = 2 sin^2(t/2)/t^2 (no cancellation)
    switch to their Taylor series below theta^2 = 1e-6, where the next omitted term is
    below 1e-22 relative.
    """
    t2 = (phi.T * phi)[0]
    t = sp.sqrt(t2)
    small = sp.StrictLessThan(t2, sp.Float("1e-6"))
    a = sp.Piecewise((1 - t2 / 6 + t2**2 / 120, small), (sp.sin(t) / t, True))
    b = sp.Piecewise((sp.Rational(1, 2) - t2 / 24 + t2**2 / 720, small),
                     (2 * sp.sin(t / 2) ** 2 / t2, True))
    e = skew(phi)
    return sp.eye(3) + a * e + b * e * e, t2
