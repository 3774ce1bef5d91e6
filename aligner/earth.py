"""WGS-84 Earth model for the NED mechanization (formulation.md section 2).

Thin, documented wrappers over the code generated from the symbolic derivation in
derive/earth.py (module ``aligner.generated.earth``, regenerate with ``make derive``).
Nothing here re-derives a formula: every function calls the generated one, so the
strapdown integrator (aligner.ins), the simulator (aligner.sim) and the estimators all
use one and the same Earth.

Frames and units: n is local-level NED on the WGS-84 ellipsoid; latitude is geodetic,
rad; height is ellipsoidal, m; rates are rad/s resolved in n. All functions are
vectorised: scalars are arrays of shape (...,), vectors (..., 3), leading axes broadcast.
"""
from __future__ import annotations

import numpy as np

from .generated import earth as _gen

#: WGS-84 semi-major axis, m (NIMA TR8350.2).
A_M = 6378137.0
#: WGS-84 flattening.
FLATTENING = 1.0 / 298.257223563
#: first eccentricity squared.
E2 = FLATTENING * (2.0 - FLATTENING)
#: semi-minor axis, m.
B_M = A_M * (1.0 - FLATTENING)
#: Earth rotation rate, rad/s.
OMEGA_IE_RADPS = 7.2921151467e-5
#: Earth's gravitational constant GM (with atmosphere), m^3/s^2.
GM_M3PS2 = 3.986004418e14
#: Somigliana normal gravity at the equator and at the poles, m/s^2 (TR8350.2 table 3.4).
GAMMA_EQUATOR_MPS2 = 9.7803253359
GAMMA_POLE_MPS2 = 9.8321849378


def radii_m(lat_rad):
    """Radii of curvature of the WGS-84 ellipsoid at geodetic latitude ``lat_rad`` (rad).

    Returns ``(r_n_m, r_e_m)``: the meridian radius R_N and the prime-vertical radius
    R_E, m, each of the shape of ``lat_rad``.
    """
    r = _gen.earth_radii(lat_rad)
    return r[..., 0], r[..., 1]


def normal_gravity_mps2(lat_rad, h_m):
    """Somigliana normal gravity magnitude with the second-order height term, m/s^2.

    lat_rad: geodetic latitude, rad; h_m: ellipsoidal height, m. The vector acts along
    +down in NED (see :func:`gravity_ned_mps2`). Normal gravity already contains the
    centrifugal acceleration of the Earth's rotation.
    """
    return _gen.normal_gravity(lat_rad, h_m)


def gravity_ned_mps2(lat_rad, h_m):
    """Normal gravity vector in NED, m/s^2, shape (..., 3): (0, 0, gamma(lat, h))."""
    g = np.asarray(normal_gravity_mps2(lat_rad, h_m))
    out = np.zeros(g.shape + (3,))
    out[..., 2] = g
    return out


def earth_rate_ned_radps(lat_rad):
    """Earth rate w_ie^n resolved in NED, rad/s, shape (..., 3)."""
    return _gen.earth_rate_ned(lat_rad)


def transport_rate_ned_radps(lat_rad, h_m, v_ned_mps):
    """Transport rate w_en^n (rotation of NED over the ellipsoid), rad/s, shape (..., 3).

    lat_rad: rad; h_m: m; v_ned_mps: (..., 3) NED velocity, m/s.
    """
    return _gen.transport_rate_ned(lat_rad, h_m, v_ned_mps)


def position_rate(lat_rad, h_m, v_ned_mps):
    """(lat', lon', h') in (rad/s, rad/s, m/s), shape (..., 3), from NED velocity.

    lat' = vn / (R_N + h), lon' = ve / ((R_E + h) cos lat), h' = -vd, with the generated
    radii; identical to the ``pos_dot`` of :func:`mechanization_rates` (tests/test_earth.py).
    """
    v = np.asarray(v_ned_mps, dtype=float)
    lat = np.asarray(lat_rad, dtype=float)
    h = np.asarray(h_m, dtype=float)
    rn, re = radii_m(lat)
    out = np.empty(np.broadcast_shapes(lat.shape, h.shape, v.shape[:-1]) + (3,))
    out[..., 0] = v[..., 0] / (rn + h)
    out[..., 1] = v[..., 1] / ((re + h) * np.cos(lat))
    out[..., 2] = -v[..., 2]
    return out


def mechanization_rates(dcm_bn, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps):
    """Continuous NED strapdown mechanization: the time derivatives of the state.

        C' = C [w_ib_b x] - [w_in x] C,  v' = C f_b - (2 w_ie + w_en) x v + g,
        (lat', lon', h') = (vn / (R_N + h), ve / ((R_E + h) cos lat), -vd)

    dcm_bn: (..., 3, 3) C_b^n; v_ned_mps: (..., 3) m/s; lat_rad: rad; h_m: m;
    f_b_mps2: (..., 3) specific force in body, m/s^2; w_ib_b_radps: (..., 3) body rate
    w.r.t. inertial space in body, rad/s.

    Returns ``(dcm_dot (..., 3, 3) 1/s, v_dot (..., 3) m/s^2, pos_dot (..., 3))`` with
    pos_dot = (lat' rad/s, lon' rad/s, h' m/s).
    """
    return _gen.mechanization_rates(dcm_bn, v_ned_mps, lat_rad, h_m, f_b_mps2, w_ib_b_radps)
