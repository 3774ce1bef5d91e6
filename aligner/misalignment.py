"""Misalignment eps between the master's and the slave's frames (formulation.md section 2).

    C_hat_b^n = exp([eps x]) C_b^n

eps is the rotation from the master's (true) navigation frame to the slave's computed one,
resolved in NED, rad. The generated code (derive/misalignment.py) gives three forms:
"exact" (log map), 1 (first order in the Euler differences, error O(d^2)) and 2 (the
paper's eq. 5 second-order expansion, error O(d^3)).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .generated import misalignment as _gen

ORDERS = ("exact", 1, 2)

#: |pitch| above which the Euler-difference forms are refused. Near +-90 deg a small
#: rotation shows up as large, opposite roll and yaw differences (gimbal lock), and a
#: series in those differences is meaningless; at 89 deg 1/cos(pitch) is already 57.
PITCH_LIMIT_RAD = np.deg2rad(89.0)

#: the log map is exact below pi; the formula used loses its axis near pi, and nothing
#: near pi is a misalignment.
EXACT_LIMIT_RAD = 3.0


def wrap_pi(a):
    """Angles wrapped to [-pi, pi]. Values already inside are returned untouched: the
    modulo would round a small difference to a multiple of ulp(pi) = 4e-16 rad."""
    a = np.asarray(a, dtype=float)
    return np.where(np.abs(a) <= np.pi, a, (a + np.pi) % (2 * np.pi) - np.pi)


def dcm_from_euler(rpy_rad) -> np.ndarray:
    """C_b^n = Rz(yaw) Ry(pitch) Rx(roll) for rpy_rad (..., 3); returns (..., 3, 3)."""
    return _gen.dcm_from_euler(rpy_rad)


#: the largest mounting misalignment angle |mu|, rad: beyond pi a rotation vector wraps
#: round, and no mounting is misaligned by half a turn
MAX_MOUNTING_RAD = np.pi


def mounting_dcm(mu_rad, form="exp") -> np.ndarray:
    """C_sb for a mounting misalignment mu (rad, body axes; formulation.md section 1):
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
        x, y, z = mu
        return np.eye(3) - np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return Rotation.from_rotvec(-mu).as_matrix()


def misalignment(master_rpy_rad, slave_rpy_rad, order="exact") -> np.ndarray:
    """eps (rad, NED) for master and slave attitudes (..., 3) as roll, pitch, yaw in rad.

    order: "exact" (log map of C_hat C^T, any attitude), 1 or 2 (series in the Euler
    differences, which are wrapped to [-pi, pi)). Orders 1 and 2 raise ValueError where
    either pitch is within 1 deg of +-90 deg (gimbal lock makes the Euler differences
    meaningless there); "exact" raises where the rotation reaches 3 rad.
    """
    m = np.asarray(master_rpy_rad, dtype=float)
    s = np.asarray(slave_rpy_rad, dtype=float)
    if m.shape[-1:] != (3,) or s.shape[-1:] != (3,):
        raise ValueError(f"attitudes must have shape (..., 3); got {m.shape} and {s.shape}")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(s))):
        raise ValueError("attitudes contain NaN or infinite values")
    if order == "exact":
        eps = _gen.misalignment_exact(m, s)
        big = np.linalg.norm(eps, axis=-1) > EXACT_LIMIT_RAD
        if np.any(big):
            raise ValueError(f"misalignment reaches {np.max(np.linalg.norm(eps, axis=-1)):.3f} rad "
                             f"(> {EXACT_LIMIT_RAD} rad): not a small misalignment; check the attitude inputs")
        return eps
    if order in (1, 2, "1", "2"):
        pitch = np.maximum(np.abs(m[..., 1]), np.abs(s[..., 1]))
        if np.any(pitch > PITCH_LIMIT_RAD):
            raise ValueError(
                f"order={order}: pitch {np.rad2deg(np.max(pitch)):.3f} deg is within "
                f"{90 - np.rad2deg(PITCH_LIMIT_RAD):.0f} deg of +-90 deg, where Euler-angle "
                "differences are singular; use order='exact'")
        d = wrap_pi(s - m)
        fn = _gen.misalignment_first_order if int(order) == 1 else _gen.misalignment_second_order
        return fn(m, d)
    raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
