"""Misalignment eps between the master's and the slave's frames (docs/formulation.md section 2).

    C_hat_b^n = exp([eps x]) C_b^n

eps is the rotation from the master's (true) navigation frame to the slave's computed one,
resolved in NED, rad. The generated code (derive/misalignment.py) gives three forms:
"exact" (log map), 1 (first order in the Euler differences, error O(d^2)) and 2 (the
paper's eq. 5 second-order expansion, error O(d^3)).
"""
from __future__ import annotations

import numpy as np

from ..generated import misalignment as _gen
from . import generated_kernels
from .errors import MisalignmentLimitError
from .rotations import wrap_pi

ORDERS = ("exact", 1, 2)

#: |pitch| above which the Euler-difference forms are refused. Near +-90 deg a small
#: rotation shows up as large, opposite roll and yaw differences (gimbal lock), and a
#: series in those differences is meaningless; at 89 deg 1/cos(pitch) is already 57.
PITCH_LIMIT_RAD = np.deg2rad(89.0)

#: the log map is exact below pi; the formula used loses its axis near pi, and nothing
#: near pi is a misalignment.
EXACT_LIMIT_RAD = 3.0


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
        eps = generated_kernels.misalignment_exact(m, s)
        big = np.linalg.norm(eps, axis=-1) > EXACT_LIMIT_RAD
        if np.any(big):
            raise MisalignmentLimitError(np.max(np.linalg.norm(eps, axis=-1)), EXACT_LIMIT_RAD)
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


def misalignment_dcm(master_rpy_rad, slave_dcm, master_dcm=None) -> np.ndarray:
    """misalignment(order="exact") with the slave's attitude as its C_b^n (..., 3, 3)
    instead of its Euler angles (the C runtime's form: its slave INS keeps a quaternion);
    raises as misalignment does where the rotation reaches 3 rad. master_dcm: the
    master's C_b^n if the caller has it (the C runtime's twin makes it from its own sines
    and cosines), else made from master_rpy_rad."""
    m = np.asarray(master_rpy_rad, dtype=float)
    c = np.asarray(slave_dcm, dtype=float)
    if m.shape[-1:] != (3,) or c.shape[-2:] != (3, 3):
        raise ValueError(f"attitudes must have shapes (..., 3) and (..., 3, 3); got {m.shape} and {c.shape}")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(c))):
        raise ValueError("attitudes contain NaN or infinite values")
    eps = _gen.misalignment_exact_dcm(_gen.dcm_from_euler(m) if master_dcm is None else master_dcm, c)
    big = np.linalg.norm(eps, axis=-1) > EXACT_LIMIT_RAD
    if np.any(big):
        raise MisalignmentLimitError(np.max(np.linalg.norm(eps, axis=-1)), EXACT_LIMIT_RAD)
    return eps
