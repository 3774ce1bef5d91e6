"""The slave's axis matrices M_g, M_a (docs/sensor-model.md): the DOT-to-DOT relative
calibration recovers known ones from a simulated pair of IMUs, the accelerometer matrix
is dropped where the motion cannot separate it, and the result JSON keys round trip.
No real data needed: the pair is built here from an analytic tumbling motion."""
from __future__ import annotations

import json

import numpy as np
import pytest

from aligner.core import columns as C
from aligner.core.data import ImuData
from aligner.core.rotations import dcm_from_euler, mounting_dcm
from aligner.evaluation.qdr_calibration import (
    SYM_INDEX,
    axis_matrices,
    relative_calibration,
    synthetic_pair,
)
from aligner.results.result import EstimateResult, build_result

G = 9.81  # m/s^2, the simulated gravity (any value: both IMUs see the same one)


def _tumbling_reference(duration_s=60.0, rate_hz=120.0, level=False):
    """An IMU turning in place (no translation): ZYX Euler angles as sums of sines, the
    body rate from the Euler rates, f_b = -C_n^b g_n. level=True keeps roll and pitch
    small (5 deg), so f stays near (0, 0, -g): the accelerometer's axes are not excited."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    a = np.array([0.08, 0.08, 1.5]) if level else np.array([1.2, 0.9, 2.5])  # rad
    fr = np.array([0.11, 0.07, 0.05])  # Hz
    ph = np.array([0.0, 1.0, 2.0])
    ang = a * np.sin(2 * np.pi * fr * t[:, None] + ph)
    dang = a * 2 * np.pi * fr * np.cos(2 * np.pi * fr * t[:, None] + ph)
    phi, th = ang[:, 0], ang[:, 1]
    dphi, dth, dpsi = dang.T
    w = np.column_stack([dphi - dpsi * np.sin(th),
                         dth * np.cos(phi) + dpsi * np.sin(phi) * np.cos(th),
                         -dth * np.sin(phi) + dpsi * np.cos(phi) * np.cos(th)])
    c_bn = dcm_from_euler(ang)
    f = -np.einsum("nji,j->ni", c_bn, np.array([0.0, 0.0, G]))
    return ImuData(t_s=t, f_b_mps2=f, w_ib_b_radps=w)


def _s_of_m(m_sym, mu):
    """S (six entries) in the reference axes of a symmetric M in the slave axes: the fit's
    C (I + S) equals (I + M) C when S = C^T M C."""
    c = mounting_dcm(mu)
    s = c.T @ m_sym @ c
    return np.array([s[i, j] for i, j in SYM_INDEX])


MU = np.deg2rad([0.8, -0.6, 1.9])
# sizes of a low-cost MEMS pair (docs/sensor-model.md: scale 0.1-1 %, axes ~1 mrad; the
# DOTs' gyro pair shows 1e-2 off the diagonal)
M_G = np.array([[2e-3, 1e-3, 8e-3], [1e-3, -3e-3, -2e-3], [8e-3, -2e-3, -6e-3]])
M_A = np.array([[4e-3, -1.5e-3, 2e-3], [-1.5e-3, -5e-3, 1e-3], [2e-3, 1e-3, 3e-3]])


def _truth():
    return {"mu_rad": MU, "bg_radps": np.deg2rad([2.0, 0.6, -0.2]), "dt_s": 0.02,
            "ba_mps2": np.array([-0.1, -0.15, 0.45]), "l_m": np.array([0.03, -0.05, 0.02]),
            "sg": _s_of_m(M_G, MU), "sa": _s_of_m(M_A, MU)}


@pytest.mark.slow
def test_recovers_known_axis_matrices_within_3_sigma():
    """A slave with known M_g, M_a (and rotation, biases, lever arm, 20 ms offset), white
    noise of 0.01 rad/s and 0.05 m/s^2 per 120-Hz sample. With white noise the HAC sigma
    is the estimate's sigma (docs/real-data.md's synthetic check: z RMS 1.07), so each of
    the 2 x 6 independent entries is within 3 sigma (fixed seed; a fresh draw fails one
    of 12 with probability 1 - 0.9973^12 = 3 %), and the sigma itself is small enough to
    mean something (below 1e-3, a tenth of the larger entries)."""
    ref = _tumbling_reference()
    slave = synthetic_pair(ref, _truth(), seed=3, gyro_noise_radps=0.01, acc_noise_mps2=0.05)
    c = relative_calibration(slave, ref)
    assert c.estimated.all(), "a tumbling motion excites every accelerometer axis"
    for est, sig, truth, key in ((c.axis_matrix_gyro, c.sigma_axis_matrix_gyro, M_G, "axis_matrix_gyro"),
                                 (c.axis_matrix_acc, c.sigma_axis_matrix_acc, M_A, "axis_matrix_acc")):
        assert np.allclose(est, est.T) and np.allclose(sig, sig.T)  # the symmetric gauge
        assert np.all(c.observable[key])
        z = (est - truth) / sig
        assert np.all(np.abs(z) < 3.0), (key, z)
        assert np.all(sig < 1e-3), (key, sig)


@pytest.mark.slow
def test_level_motion_drops_the_accelerometer_z_scale():
    """Roll and pitch within 5 deg: f stays within 0.4 % of (0, 0, -g) in direction and
    its z component varies by 0.4 %, so the z scale M_a_zz is the z bias times -g, and
    M_a_xz, M_a_yz are the mounting angles seen through gravity: the variance inflation
    criterion drops them (not estimated: NaN and flagged), the z bias stays observable
    and the gyro matrix, whose rates are excited, is still recovered."""
    ref = _tumbling_reference(level=True)
    slave = synthetic_pair(ref, _truth(), seed=4, gyro_noise_radps=0.01, acc_noise_mps2=0.05)
    c = relative_calibration(slave, ref)
    ma, flags = c.axis_matrix_acc, np.asarray(c.observable["axis_matrix_acc"])
    for i, j in ((2, 2), (0, 2), (1, 2)):
        assert np.isnan(ma[i, j]) and np.isnan(ma[j, i]) and not flags[i, j] and not flags[j, i]
    assert c.observable["bias_acc"][2]
    assert np.all(np.isfinite(c.axis_matrix_gyro))


def test_axis_matrix_of_the_fit_is_c_s_ct():
    """axis_matrices: M = C S C^T, i.e. (I + M) C == C (I + S) to rounding (exact polar
    factors of one map), and an S_a entry not estimated (NaN) blanks its M entries."""
    from aligner.evaluation.qdr_calibration import NAMES, NP, sym

    rng = np.random.default_rng(0)
    p = np.zeros(NP)
    p[:3] = MU
    p[13:19] = rng.normal(0, 1e-2, 6)
    p[19:25] = rng.normal(0, 1e-2, 6)
    p[NAMES.index("sa_zz")] = np.nan
    cov = np.eye(NP) * 1e-8
    mg, smg, ma, sma = axis_matrices(p, cov)
    c = mounting_dcm(MU)
    assert np.allclose((np.eye(3) + mg) @ c, c @ (np.eye(3) + sym(p[13:19])), atol=1e-15)
    assert np.isnan(ma[2, 2]) and np.isnan(sma[2, 2]) and np.isfinite(ma[0, 1])
    assert np.all(smg > 0)


def _result(ma, sma, flags):
    return build_result("qdr-imu-to-imu", bias_acc_mps2=[0.1, 0.2, 0.3], bias_gyro_radps=[1e-3, 2e-3, 3e-3],
                        sigma_bias_acc_mps2=[0.01] * 3, sigma_bias_gyro_radps=[1e-4] * 3,
                        axis_matrix_acc=ma, sigma_axis_matrix_acc=sma, axis_matrix_gyro=M_G,
                        sigma_axis_matrix_gyro=np.full((3, 3), 1e-4),
                        observable={C.OBSERVABLE_AXIS_MATRIX_ACC: flags}, hide_unobservable=True)


def test_json_round_trip_with_null_entries():
    flags = np.ones((3, 3), bool)
    flags[2, 2] = False
    res = _result(M_A, np.full((3, 3), 2e-4), flags)
    d = json.loads(res.to_json())
    assert d[C.RESULT_AXIS_MATRIX_ACC][2][2] is None  # unobservable: null, never a number
    assert d[C.RESULT_AXIS_MATRIX_ACC][0][1] == M_A[0, 1]
    assert d[C.RESULT_OBSERVABLE][C.OBSERVABLE_AXIS_MATRIX_ACC][2] == [True, True, False]
    assert d[C.RESULT_OBSERVABLE][C.OBSERVABLE_AXIS_MATRIX_GYRO] == [[True] * 3] * 3
    assert len(d[C.RESULT_SIGMA_AXIS_MATRIX_GYRO]) == 3 and len(d[C.RESULT_SIGMA_AXIS_MATRIX_GYRO][0]) == 3
    back = EstimateResult.from_json(res.to_json())
    assert back.axis_matrix_acc.shape == (3, 3) and np.isnan(back.axis_matrix_acc[2, 2])
    np.testing.assert_array_equal(back.axis_matrix_gyro, M_G)  # floats written exactly (repr)
    assert back.to_json() == res.to_json()


def test_axis_matrix_shape_and_observable_checks():
    with pytest.raises(ValueError, match="shape"):
        _result(np.zeros(3), np.zeros(3), np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="flags"):
        EstimateResult(bias_acc_mps2=[0, 0, 0], bias_gyro_radps=[0, 0, 0], sigma_bias_acc_mps2=[1] * 3,
                       sigma_bias_gyro_radps=[1] * 3, method="x",
                       observable={"bias_acc": [True] * 3, "bias_gyro": [True] * 3,
                                   C.OBSERVABLE_AXIS_MATRIX_ACC: [True] * 3},
                       axis_matrix_acc=np.zeros((3, 3)), sigma_axis_matrix_acc=np.zeros((3, 3)))
    bad = M_A.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="observable"):  # NaN on an entry flagged observable
        _result(bad, np.full((3, 3), 2e-4), np.ones((3, 3), bool))


@pytest.mark.slow
def test_nothing_kept_is_the_model_without_the_matrix_to_the_bit(monkeypatch):
    """When every M_a entry is dropped the result is the 19-unknown fit without S_a, bit for
    bit (that fit is the first pass, and is kept). The criterion is forced here (a VIF
    limit below 1 drops every entry: a VIF is at least 1); on a record it is the motion
    that decides (test_level_motion_drops_the_accelerometer_z_scale)."""
    import aligner.evaluation.qdr_calibration as qc

    ref = _tumbling_reference(level=True)
    slave = synthetic_pair(ref, _truth(), seed=5, gyro_noise_radps=0.01, acc_noise_mps2=0.05)
    monkeypatch.setattr(qc, "VIF_LIMIT", 0.5)
    c = relative_calibration(slave, ref)
    c0 = relative_calibration(slave, ref, acc_matrix=False)
    assert not c.estimated[19:].any() and np.all(np.isnan(c.axis_matrix_acc))
    np.testing.assert_array_equal(c.params[:19], c0.params[:19])
    np.testing.assert_array_equal(c.cov[:19, :19], c0.cov[:19, :19])
