"""WGS-84 Earth model for the NED mechanization (docs/formulation.md section 2).

Thin, documented wrappers over the code generated from the symbolic derivation in
derive/earth.py (module ``aligner.generated.earth``, regenerate with ``make derive``).
Nothing here re-derives a formula: every function calls the generated one, so the
strapdown integrator (aligner.core.ins), the simulator (aligner.sim.trajectory) and the estimators all
use one and the same Earth.

Frames and units: n is local-level NED on the WGS-84 ellipsoid; latitude is geodetic,
rad; height is ellipsoidal, m; rates are rad/s resolved in n. All functions are
vectorised: scalars are arrays of shape (...,), vectors (..., 3), leading axes broadcast.

Gravity comes in three models (GRAVITY_MODELS; the `gravity` setting, docs/gravity.md):
"wgs84" (the default, generated code), "somigliana-linear" and "j2"; see
:func:`gravity_ned_mps2`.
"""
from __future__ import annotations

import numpy as np

from ..generated import earth as _gen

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
#: latitude margin of the NED mechanization, rad: NED is singular at the poles, so the
#: strapdown (aligner.core.ins, aligner.runtime.streaming, c/aligner_ins.h ALIGNER_POLE_MARGIN_RAD)
#: refuses to run closer and the input check (aligner.records.plausibility) refuses such a master
POLE_MARGIN_RAD = 1e-6
#: Somigliana's constant k = (b gamma_p) / (a gamma_e) - 1 (TR8350.2 eq. 4-1).
K_SOMIGLIANA = 0.00193185265241
#: WGS-84 second degree zonal harmonic J2 of the ellipsoid's normal field (dynamic form
#: factor; TR8350.2: J2 = -sqrt(5) C20, normalised C20 = -0.484166774985e-3; Groves 2nd ed.
#: eq. 2.142 rounds it to 1.082627e-3).
J2 = 1.082626683e-3
#: free-air gradient of the linear height model, s^-2: g(h) = g(0) - FREE_AIR_GRADIENT h
#: (0.3086 mGal/m, the standard free-air correction many INS use).
FREE_AIR_GRADIENT_PS2 = 3.086e-6

#: the gravity models (the `gravity` setting of aligner.core.settings.RecordSettings)
GRAVITY_MODELS = ("wgs84", "somigliana-linear", "j2")


def radii_m(lat_rad):
    """Radii of curvature of the WGS-84 ellipsoid at geodetic latitude ``lat_rad`` (rad).

    Returns ``(r_n_m, r_e_m)``: the meridian radius R_N and the prime-vertical radius
    R_E, m, each of the shape of ``lat_rad``.
    """
    r = _gen.earth_radii(lat_rad)
    return r[..., 0], r[..., 1]


def _check_model(model: str) -> None:
    if model not in GRAVITY_MODELS:
        raise ValueError(f"gravity must be one of {GRAVITY_MODELS}, got {model!r}")


def surface_gravity_mps2(lat_rad):
    """Somigliana's closed formula, normal gravity on the WGS-84 ellipsoid, m/s^2:
    gamma_0 = gamma_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L) (TR8350.2 eq. 4-1)."""
    s2 = np.sin(np.asarray(lat_rad, dtype=float)) ** 2
    return GAMMA_EQUATOR_MPS2 * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)


def _j2_gravity_ned(lat_rad, h_m):
    """Normal gravity from the J2 expansion of the potential plus the centrifugal term,
    resolved in NED, m/s^2, shape (..., 3) (Groves 2nd ed. eqs. 2.142 and 2.133)."""
    lat = np.asarray(lat_rad, dtype=float)
    h = np.asarray(h_m, dtype=float)
    lat, h = np.broadcast_arrays(lat, h)
    sl, cl = np.sin(lat), np.cos(lat)
    r_e = A_M / np.sqrt(1.0 - E2 * sl * sl)
    x = (r_e + h) * cl                  # ECEF at longitude 0 (normal gravity is zonal)
    z = (r_e * (1.0 - E2) + h) * sl
    r2 = x * x + z * z
    r = np.sqrt(r2)
    k = 1.5 * J2 * A_M * A_M / r2
    u = 5.0 * z * z / r2
    gx = -GM_M3PS2 / (r2 * r) * x * (1.0 + k * (1.0 - u)) + OMEGA_IE_RADPS ** 2 * x
    gz = -GM_M3PS2 / (r2 * r) * z * (1.0 + k * (3.0 - u))
    out = np.empty(lat.shape + (3,))
    out[..., 0] = -sl * gx + cl * gz    # north
    out[..., 1] = 0.0
    out[..., 2] = -cl * gx - sl * gz    # down
    return out


def normal_gravity_mps2(lat_rad, h_m, model: str = "wgs84"):
    """Normal gravity along +down, m/s^2, in the chosen model (see :func:`gravity_ned_mps2`).

    lat_rad: geodetic latitude, rad; h_m: ellipsoidal height, m. Normal gravity already
    contains the centrifugal acceleration of the Earth's rotation. For "j2" it is the
    down component of the vector (which also has a small north component).
    """
    _check_model(model)
    if model == "wgs84":
        return _gen.normal_gravity(lat_rad, h_m)
    if model == "somigliana-linear":
        return surface_gravity_mps2(lat_rad) - FREE_AIR_GRADIENT_PS2 * np.asarray(h_m, dtype=float)
    return _j2_gravity_ned(lat_rad, h_m)[..., 2]


def gravity_ned_mps2(lat_rad, h_m, model: str = "wgs84"):
    """Normal gravity vector in NED, m/s^2, shape (..., 3); lat_rad geodetic, rad; h_m
    ellipsoidal height, m. model (docs/gravity.md gives the differences):

    "wgs84" (default): (0, 0, gamma), Somigliana's surface gravity gamma_0(L) =
        gamma_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L) times the second-order height
        series 1 - 2/a (1 + f + m - 2 f sin^2 L) h + 3 h^2 / a^2 (NIMA TR8350.2 eqs.
        4-1 and 4-3; generated code, derive/earth.py).
    "somigliana-linear": (0, 0, gamma_0(L) - 3.086e-6 s^-2 h): the same surface
        gravity with the linear free-air gradient 0.3086 mGal/m (FREE_AIR_GRADIENT_PS2).
    "j2": the gradient of the potential truncated after J2 plus the centrifugal
        acceleration (Groves, Principles of GNSS, Inertial and Multisensor Integrated
        Navigation Systems, 2nd ed., 2013, section 2.4.7, eqs. 2.142 and 2.133;
        Titterton & Weston, Strapdown Inertial Navigation Technology, 2nd ed., 3.7.2):
        gamma_ECEF = -GM / r^3 [r + 1.5 J2 (a / r)^2 ((1 - 5 z^2/r^2) x, (1 - 5 z^2/r^2) y,
        (3 - 5 z^2/r^2) z)], g = gamma_ECEF + omega_ie^2 (x, y, 0), resolved in NED. It
        has a north component (of order 1e-5 m/s^2 at 10 km), which is kept: the
        strapdown integrators use the whole vector.
    """
    _check_model(model)
    if model == "j2":
        return _j2_gravity_ned(lat_rad, h_m)
    g = np.asarray(normal_gravity_mps2(lat_rad, h_m, model))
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
