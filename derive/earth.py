"""WGS-84 Earth model and the NED strapdown mechanization (paper eq. 6-9's starting point).

    L' = vn / (RN + h),  lon' = ve / ((RE + h) cos L),  h' = -vd
    C' = C [w_ib x] - [w_in x] C,  w_in = w_ie + w_en
    v' = C f - (2 w_ie + w_en) x v + g,  g = [0, 0, gamma(L, h)]

RN, RE: meridian and prime-vertical radii; gamma: Somigliana normal gravity with the
second-order height term of NIMA TR8350.2 eq. 4-3 (normal gravity is taken along the
ellipsoid normal; its sub-microgal north component above the ellipsoid is neglected).
The functions below are the symbolic source used by every other derivation. The frames,
the ellipsoid and the gravity model are docs/formulation.md section 2; the mechanization is
the starting point of its section 3.
"""
from __future__ import annotations

import sympy as sp

from .codegen import Arg, Family, GenFunction
from .symbolic import A_WGS84, E2_WGS84, F_WGS84, GAMMA_E, K_SOMIGLIANA, M_GRAV, OMEGA_IE, skew, vec

LAT = sp.Symbol("lat_rad", real=True)
H = sp.Symbol("h_m", real=True)


def radii(lat):
    """(RN, RE), m: meridian and prime-vertical radii of curvature of the WGS-84 ellipsoid."""
    w2 = 1 - E2_WGS84 * sp.sin(lat) ** 2
    rn = A_WGS84 * (1 - E2_WGS84) / w2 ** sp.Rational(3, 2)
    re = A_WGS84 / sp.sqrt(w2)
    return rn, re


def gravity(lat, h):
    """Normal gravity magnitude, m/s^2: Somigliana on the ellipsoid, times the height
    series 1 - 2/a (1 + f + m - 2 f sin^2 L) h + 3 h^2 / a^2."""
    s2 = sp.sin(lat) ** 2
    g0 = GAMMA_E * (1 + K_SOMIGLIANA * s2) / sp.sqrt(1 - E2_WGS84 * s2)
    return g0 * (1 - 2 / A_WGS84 * (1 + F_WGS84 + M_GRAV - 2 * F_WGS84 * s2) * h + 3 * h**2 / A_WGS84**2)


def earth_rate(lat) -> sp.Matrix:
    """w_ie^n, rad/s."""
    return OMEGA_IE * sp.Matrix([sp.cos(lat), 0, -sp.sin(lat)])


def transport_rate(lat, h, v) -> sp.Matrix:
    """w_en^n, rad/s, for NED velocity v."""
    rn, re = radii(lat)
    return sp.Matrix([v[1] / (re + h), -v[0] / (rn + h), -v[1] * sp.tan(lat) / (re + h)])


def gravity_vector(lat, h) -> sp.Matrix:
    return sp.Matrix([0, 0, gravity(lat, h)])


def attitude_rate(c, w_ib_b, lat, h, v) -> sp.Matrix:
    """C' = C [w_ib x] - [w_in x] C (the mechanization of docs/formulation.md section 3)."""
    w_in = earth_rate(lat) + transport_rate(lat, h, v)
    return c * skew(w_ib_b) - skew(w_in) * c


def velocity_rate(c, f_b, lat, h, v) -> sp.Matrix:
    """v' = C f - (2 w_ie + w_en) x v + g (the mechanization of docs/formulation.md section 3)."""
    cor = 2 * earth_rate(lat) + transport_rate(lat, h, v)
    return c * f_b - cor.cross(v) + gravity_vector(lat, h)


def position_rate(lat, h, v) -> sp.Matrix:
    """(L', lon', h') (the mechanization of docs/formulation.md section 3)."""
    rn, re = radii(lat)
    return sp.Matrix([v[0] / (rn + h), v[1] / ((re + h) * sp.cos(lat)), -v[2]])


SIN_LAT, COS_LAT = sp.symbols("sin_lat cos_lat", real=True)


def with_lat_trig(expr):
    """expr with sin(lat), cos(lat) as the inputs SIN_LAT, COS_LAT (tan = sin / cos), lat
    itself not an input."""
    out = sp.sympify(expr).xreplace({sp.tan(LAT): SIN_LAT / COS_LAT}).xreplace(
        {sp.sin(LAT): SIN_LAT, sp.cos(LAT): COS_LAT})
    assert not out.has(LAT), "the latitude must enter through its sine and cosine only"
    return out


def earth() -> Family:
    v = vec("v_ned_mps")
    c = sp.Matrix(3, 3, list(vec("dcm_bn", 9)))
    f = vec("f_b_mps2")
    w = vec("w_ib_b_radps")
    rn, re = radii(LAT)
    a_lat = Arg("lat_rad", LAT, "geodetic latitude, rad")
    a_h = Arg("h_m", H, "height above the WGS-84 ellipsoid, m")
    a_v = Arg("v_ned_mps", v, "velocity, NED, m/s")
    return Family(
        name="earth",
        doc="WGS-84 radii, Somigliana normal gravity, Earth and transport rates, NED mechanization.",
        functions=[
            GenFunction("earth_radii", "Meridian and prime-vertical radii of curvature, m.",
                        [a_lat], [Arg("radii_m", sp.Matrix([rn, re]), "(R_N, R_E), m")]),
            GenFunction("normal_gravity", "Somigliana normal gravity with height, m/s^2, along +down.",
                        [a_lat, a_h], [Arg("g_mps2", gravity(LAT, H), "normal gravity, m/s^2")]),
            GenFunction("earth_rate_ned", "Earth rate w_ie^n, rad/s.",
                        [a_lat], [Arg("w_ie_n_radps", earth_rate(LAT), "w_ie in NED, rad/s")]),
            GenFunction("transport_rate_ned", "Transport rate w_en^n, rad/s.",
                        [a_lat, a_h, a_v], [Arg("w_en_n_radps", transport_rate(LAT, H, v), "w_en in NED, rad/s")]),
            GenFunction(
                "strapdown_earth",
                "The Earth terms of one strapdown step at one latitude: radii, gravity, Earth and transport "
                "rates and cos(lat), from one sine and cosine of the latitude (tan = sin / cos).",
                [a_lat, a_h, a_v],
                [Arg("radii_m", sp.Matrix([rn, re]), "(R_N, R_E), m"),
                 Arg("g_mps2", gravity(LAT, H), "normal gravity, m/s^2"),
                 Arg("w_ie_n_radps", earth_rate(LAT), "w_ie in NED, rad/s"),
                 Arg("w_en_n_radps", transport_rate(LAT, H, v).xreplace({sp.tan(LAT): sp.sin(LAT) / sp.cos(LAT)}),
                     "w_en in NED, rad/s"),
                 Arg("cos_lat", sp.cos(LAT), "cos(lat), for the longitude rate")]),
            GenFunction(
                "strapdown_earth_trig",
                "strapdown_earth with the latitude given by its sine and cosine (the C runtimes' strapdown "
                "takes them from aligner_sincos, which its Python twin reproduces bit for bit).",
                [Arg("sin_lat", SIN_LAT, "sin of the latitude"), Arg("cos_lat", COS_LAT, "cos of the latitude"),
                 a_h, a_v],
                [Arg("radii_m", with_lat_trig(sp.Matrix([rn, re])), "(R_N, R_E), m"),
                 Arg("g_mps2", with_lat_trig(gravity(LAT, H)), "normal gravity, m/s^2"),
                 Arg("w_ie_n_radps", with_lat_trig(earth_rate(LAT)), "w_ie in NED, rad/s"),
                 Arg("w_en_n_radps", with_lat_trig(transport_rate(LAT, H, v)), "w_en in NED, rad/s")]),
            GenFunction(
                "mechanization_rates", "Time derivatives of C_b^n, NED velocity and (lat, lon, h).",
                [Arg("dcm_bn", c, "C_b^n"), a_v, a_lat, a_h,
                 Arg("f_b_mps2", f, "specific force, body, m/s^2"),
                 Arg("w_ib_b_radps", w, "angular rate w_ib^b, rad/s")],
                [Arg("dcm_dot", attitude_rate(c, w, LAT, H, v), "dC_b^n/dt, 1/s"),
                 Arg("v_dot_mps2", velocity_rate(c, f, LAT, H, v), "dv/dt, NED, m/s^2"),
                 Arg("pos_dot", position_rate(LAT, H, v), "(lat', lon', h'): rad/s, rad/s, m/s")]),
        ],
    )
