"""The gravity models (aligner.core.earth; the `gravity` setting, docs/gravity.md)."""
from __future__ import annotations

import typing

import numpy as np
import pytest
from aligner.generated import earth as generated

from aligner.core import earth
from aligner.core.data import NavState
from aligner.core.ins import integrate
from aligner.core.rotations import dcm_from_euler
from aligner.core.settings import Gravity
from aligner.estimators.estimate import estimate
from aligner.estimators.wander import method_sigmas
from aligner.runtime.streaming import integrate as integrate_streaming
from aligner.sim.simulator import simulate

DEG = np.pi / 180
#: J4 of the WGS-84 ellipsoid's normal field (NIMA TR8350.2: normalised C40 =
#: 0.790303733511e-6, J4 = -3 C40): the first term the J2 model leaves out
J4_NORMAL = -2.37091222e-6


def test_models_are_the_setting():
    assert earth.GRAVITY_MODELS == typing.get_args(Gravity)
    with pytest.raises(ValueError, match="gravity must be one of"):
        earth.gravity_ned_mps2(0.3, 100.0, "egm2008")


def test_wgs84_is_the_generated_model():
    lat, h = np.linspace(-1.4, 1.4, 7), np.linspace(-100, 12000, 7)
    np.testing.assert_array_equal(earth.normal_gravity_mps2(lat, h), generated.normal_gravity(lat, h))
    np.testing.assert_array_equal(earth.gravity_ned_mps2(lat, h)[:, 2], generated.normal_gravity(lat, h))


def test_somigliana_linear():
    """On the ellipsoid it is Somigliana's formula, which the generated model also starts
    from (1e-15: the same formula evaluated twice); above it falls by exactly
    FREE_AIR_GRADIENT_PS2 per metre (float precision on a 10 m/s^2 value)."""
    lat = np.linspace(-1.4, 1.4, 9)
    np.testing.assert_allclose(earth.normal_gravity_mps2(lat, 0.0, "somigliana-linear"),
                               earth.normal_gravity_mps2(lat, 0.0), rtol=1e-15)
    dg = earth.normal_gravity_mps2(lat, 0.0, "somigliana-linear") - earth.normal_gravity_mps2(
        lat, 5000.0, "somigliana-linear")
    np.testing.assert_allclose(dg, 5000.0 * earth.FREE_AIR_GRADIENT_PS2, rtol=1e-10)


def test_j2_against_somigliana_is_the_j4_term():
    """On the equator the J2 model lacks the J4 term of the normal field, whose radial
    gravity there is -5 J4 P4(0) GM / a^2 = +4.36e-5 m/s^2 (P4(0) = 3/8): J2 minus
    Somigliana equals minus that to the J6 term (7 J6 P6(0) GM/a^2 ~ 1.3e-7, J6 =
    6.08e-9: tolerance 3e-7). No north component on the equator (symmetry, 1e-12)."""
    g = earth.gravity_ned_mps2(0.0, 0.0, "j2")
    j4_term = -5.0 * J4_NORMAL * 0.375 * earth.GM_M3PS2 / earth.A_M ** 2
    assert abs((g[2] - earth.normal_gravity_mps2(0.0, 0.0)) + j4_term) < 3e-7
    assert abs(g[0]) < 1e-12 and g[1] == 0.0


def test_model_differences_stated_in_the_docs():
    """The table of docs/gravity.md (m/s^2, rounded to 2 digits there): measured here to
    5 % (rounding)."""
    table = {  # (lat deg, h m): (somigliana-linear - wgs84, j2 down - wgs84, j2 north)
        (0, 1000): (9.7e-7, -4.38e-5, 0.0), (60, 1000): (-2.25e-6, -1.89e-6, -6.41e-5),
        (0, 10000): (-5.52e-5, -4.40e-5, 0.0), (60, 10000): (-8.77e-5, -2.14e-6, -1.27e-4)}
    for (lat, h), want in table.items():
        w = earth.normal_gravity_mps2(lat * DEG, h)
        got = (earth.normal_gravity_mps2(lat * DEG, h, "somigliana-linear") - w,
               earth.gravity_ned_mps2(lat * DEG, h, "j2")[2] - w, earth.gravity_ned_mps2(lat * DEG, h, "j2")[0])
        np.testing.assert_allclose(got, want, rtol=0.05, atol=1e-12)


@pytest.mark.parametrize("integrator", [integrate, integrate_streaming])
def test_ins_at_rest_falls_by_the_model_difference(integrator):
    """A slave INS at rest fed the specific force that holds it still in the wgs84 model,
    integrated with another model, accelerates by the models' difference: after 10 s,
    dv = 10 s (g_X - g_W), 6e-4 .. 9e-4 m/s, to 1e-6 m/s (the fall it causes, v_d up to
    9e-4 m/s, adds Coriolis 2 w_ie cos(lat) v_d, 3e-7 m/s east over the 10 s, and the
    gravity gradient over the 4 mm of height lost, 1e-7 m/s)."""
    lat, h = 60 * DEG, 10000.0
    t = np.arange(0.0, 10.0 + 1e-9, 0.1)
    g_w = earth.gravity_ned_mps2(lat, h)
    w_ie = earth.earth_rate_ned_radps(lat)
    f = np.tile(-g_w, (len(t), 1))                # body = NED at rest (roll = pitch = yaw = 0)
    w = np.tile(w_ie, (len(t), 1))
    start = NavState(rpy_rad=np.zeros(3), v_ned_mps=np.zeros(3), lat_rad=lat, lon_rad=0.0, h_m=h)
    for model in ("somigliana-linear", "j2"):
        ref = integrator(t, f, w, start)
        sol = integrator(t, f, w, start, gravity=model)
        dv = sol.v_ned_mps[-1] - ref.v_ned_mps[-1]
        np.testing.assert_allclose(dv, 10.0 * (earth.gravity_ned_mps2(lat, h, model) - g_w), rtol=0, atol=1e-6)


def _check_master_in_another_gravity(model, **kw):
    sim = simulate("S4", grade="paper", seed=3, duration_s=40.0, gravity=model, h_m=10000.0)
    nav = sim.master.nav
    dg = earth.gravity_ned_mps2(nav.lat_rad, nav.h_m) - earth.gravity_ned_mps2(nav.lat_rad, nav.h_m, model)
    predicted = np.einsum("nji,nj->ni", dcm_from_euler(nav.rpy_rad), dg).mean(0)
    matched = estimate(sim.master, sim.slave, method="differential", gravity=model, **kw)
    default = estimate(sim.master, sim.slave, method="differential", **kw)
    # the method's own sigma: the claims are of the estimate against the noise (the end
    # value's sigma adds the walk the record cannot exclude, which would hide the model's
    # offset the test measures)
    sigma = method_sigmas(matched)[0]
    assert np.all(np.abs(matched.bias_acc_mps2 - sim.truth.bias_acc_mps2) < 3 * sigma)
    assert np.max(np.abs(predicted) / sigma) > 20          # the test can tell
    np.testing.assert_array_less(np.abs(default.bias_acc_mps2 - matched.bias_acc_mps2 - predicted), 0.1 * sigma)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["j2", "somigliana-linear"])
def test_master_in_another_gravity(model):
    """S4 at 10 km simulated with gravity `model`: the differential method with
    gravity=model recovers the accelerometer biases within 3 sigma; with the default
    (wgs84) they are off by the mean over the record of C_bn^T (g_wgs84 - g_model),
    20-40 sigma here, within 0.1 sigma (the same noise in both runs: the difference is
    the model's alone; measured <= 0.02 sigma)."""
    _check_master_in_another_gravity(model)


@pytest.mark.slow
def test_master_in_another_gravity_streaming_ins():
    """The same with the streaming INS (ins="streaming", pure Python: ~5 s) and j2, whose
    north component it adds (measured 0.01 sigma)."""
    _check_master_in_another_gravity("j2", ins="streaming")


def test_c_backend_refuses_another_model():
    sim = simulate("S2", grade="paper", seed=1, duration_s=5.0)
    for method in ("differential", "kalman"):
        with pytest.raises(ValueError, match="gravity='wgs84'"):
            estimate(sim.master, sim.slave, method=method, backend="c", gravity="j2")


def test_online_c_refuses_another_model_and_auto_picks_python():
    from aligner.online import Differential

    with pytest.raises(ValueError, match="gravity='wgs84'"):
        Differential({"gravity": "j2"}, rate_hz=100.0, backend="c")
    assert Differential({"gravity": "j2"}, rate_hz=100.0).backend == "python"
