"""aligner.core.earth: WGS-84 values against published numbers and independent formulas."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core import earth

DEG = np.pi / 180.0


def test_somigliana_gravity_at_equator_and_pole_matches_published_values():
    # NIMA TR8350.2 table 3.4 gives 10 significant digits; the generated formula carries
    # the same constants, so agreement is to float64 rounding (~1e-15 relative); 1e-9 is
    # the tolerance of the published digits.
    g = earth.normal_gravity_mps2(np.array([0.0, np.pi / 2, -np.pi / 2]), np.zeros(3))
    assert abs(g[0] - 9.7803253359) < 1e-9
    assert abs(g[1] - 9.8321849378) < 1e-9
    assert abs(g[2] - 9.8321849378) < 1e-9
    assert earth.GAMMA_EQUATOR_MPS2 == 9.7803253359 and earth.GAMMA_POLE_MPS2 == 9.8321849378


def test_gravity_on_ellipsoid_matches_somigliana_closed_form():
    # Somigliana's closed form in its original shape, from a, b and the two published
    # gravities only: gamma = (a ge cos^2 L + b gp sin^2 L) / sqrt(a^2 cos^2 L + b^2 sin^2 L).
    # The generated code uses the (e2, k) form with k printed to 12 digits; the two agree
    # to ~1e-14 relative, so 1e-9 m/s^2 (the published digits) is a safe tolerance.
    a, b = earth.A_M, earth.B_M
    ge, gp = earth.GAMMA_EQUATOR_MPS2, earth.GAMMA_POLE_MPS2
    lat = np.linspace(-np.pi / 2, np.pi / 2, 37)
    c2, s2 = np.cos(lat) ** 2, np.sin(lat) ** 2
    ref = (a * ge * c2 + b * gp * s2) / np.sqrt(a**2 * c2 + b**2 * s2)
    np.testing.assert_allclose(earth.normal_gravity_mps2(lat, 0.0), ref, rtol=0, atol=1e-9)


def test_free_air_gradient():
    # Free-air gradient near the surface: -2 gamma/a (1 + f + m - 2 f sin^2 L), about
    # -3.086e-6 s^-2 at 45 deg (TR8350.2 eq. 4-3). Over 100 m the h^2 term contributes
    # 3 gamma (100/a)^2 ~ 7e-12 relative, far below the 1e-9 s^-2 tolerance, which is
    # set by the 4-digit textbook value -3.086e-6.
    lat = 45 * DEG
    grad = (earth.normal_gravity_mps2(lat, 100.0) - earth.normal_gravity_mps2(lat, 0.0)) / 100.0
    assert abs(grad - (-3.086e-6)) < 1e-9


def test_gravity_height_series_written_out_independently():
    # TR8350.2 eq. 4-1 (Somigliana) times eq. 4-3 (height series), coded here from the
    # published constants; float64 agreement to a few ulp (tolerance 1e-13 m/s^2).
    a, f, m = 6378137.0, 1 / 298.257223563, 0.00344978650684
    e2, k, ge = f * (2 - f), 0.00193185265241, 9.7803253359
    lat = np.linspace(-1.5, 1.5, 13)[:, None]
    h = np.array([-400.0, 0.0, 1000.0, 12000.0])[None, :]
    s2 = np.sin(lat) ** 2
    g0 = ge * (1 + k * s2) / np.sqrt(1 - e2 * s2)
    ref = g0 * (1 - 2 / a * (1 + f + m - 2 * f * s2) * h + 3 * h**2 / a**2)
    np.testing.assert_allclose(earth.normal_gravity_mps2(lat, h), ref, rtol=0, atol=1e-13)
    gv = earth.gravity_ned_mps2(lat, h)
    assert gv.shape == (13, 4, 3)
    np.testing.assert_array_equal(gv[..., :2], 0.0)
    np.testing.assert_allclose(gv[..., 2], ref, rtol=0, atol=1e-13)


def test_radii_at_equator_and_pole():
    # Published WGS-84 derived values (TR8350.2 table 3.3/ standard): meridian radius at
    # the equator a(1-e2) = 6335439.327 m, polar radius of curvature a^2/b = 6399593.626 m;
    # R_E(0) = a. Tolerance 1e-3 m: the printed digits.
    rn, re = earth.radii_m(np.array([0.0, np.pi / 2]))
    assert abs(rn[0] - 6335439.327) < 1e-3
    assert re[0] == earth.A_M
    assert abs(rn[1] - 6399593.626) < 1e-3 and abs(re[1] - 6399593.626) < 1e-3
    assert abs(earth.A_M**2 / earth.B_M - 6399593.626) < 1e-3


def test_earth_and_transport_rate_against_formulation_page():
    # docs/formulation.md section 3: w_ie = W [cos L, 0, -sin L],
    # w_en = [ve/(RE+h), -vn/(RN+h), -ve tan L/(RE+h)]. Float64 rounding only (1e-18 rad/s).
    rng = np.random.default_rng(0)
    lat = rng.uniform(-1.4, 1.4, 50)
    h = rng.uniform(-100, 20000, 50)
    v = rng.normal(0, 200, (50, 3))
    w = earth.OMEGA_IE_RADPS
    np.testing.assert_allclose(earth.earth_rate_ned_radps(lat),
                               np.stack([w * np.cos(lat), 0 * lat, -w * np.sin(lat)], -1),
                               rtol=0, atol=1e-18)
    rn, re = earth.radii_m(lat)
    ref = np.stack([v[:, 1] / (re + h), -v[:, 0] / (rn + h), -v[:, 1] * np.tan(lat) / (re + h)], -1)
    np.testing.assert_allclose(earth.transport_rate_ned_radps(lat, h, v), ref, rtol=1e-14, atol=1e-20)


def test_position_rate_equals_generated_mechanization_pos_dot():
    rng = np.random.default_rng(1)
    lat = rng.uniform(-1.4, 1.4, 20)
    h = rng.uniform(0, 5000, 20)
    v = rng.normal(0, 100, (20, 3))
    _, _, pos_dot = earth.mechanization_rates(np.eye(3), v, lat, h, np.zeros(3), np.zeros(3))
    # same generated radii, same operations up to association: a few ulp.
    np.testing.assert_allclose(earth.position_rate(lat, h, v), pos_dot, rtol=1e-14, atol=0)


def test_mechanization_rates_vanish_for_a_vehicle_at_rest():
    # At rest on the Earth: f_b = -C^T g, w_ib_b = C^T w_ie -> C' = 0, v' = 0, pos' = 0.
    from scipy.spatial.transform import Rotation

    c = Rotation.from_euler("ZYX", [0.7, 0.1, -0.2]).as_matrix()
    lat, h = 35.7 * DEG, 1000.0
    g = earth.gravity_ned_mps2(lat, h)
    f_b = c.T @ (-g)
    w_b = c.T @ earth.earth_rate_ned_radps(lat)
    c_dot, v_dot, p_dot = earth.mechanization_rates(c, np.zeros(3), lat, h, f_b, w_b)
    # residuals are float rounding of ~10 m/s^2 and ~7e-5 rad/s products.
    assert np.abs(v_dot).max() < 1e-14
    assert np.abs(c_dot).max() < 1e-19
    assert np.abs(p_dot).max() == 0.0


@pytest.mark.parametrize("lat_deg", [0.0, 35.7, -60.0])
def test_scalar_inputs_give_scalar_shapes(lat_deg):
    lat = lat_deg * DEG
    assert np.shape(earth.normal_gravity_mps2(lat, 0.0)) == ()
    assert earth.earth_rate_ned_radps(lat).shape == (3,)
    assert earth.transport_rate_ned_radps(lat, 0.0, np.array([1.0, 2.0, 3.0])).shape == (3,)
    rn, re = earth.radii_m(lat)
    assert np.shape(rn) == () and re >= rn
