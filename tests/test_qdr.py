"""The QDR reader and the DOT-to-DOT calibration on real flights.

Data: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial Sensors",
arXiv:2310.13452, 2023 (CC BY 4.0). Located by aligner.io.qdr.qdr_dir(): $ALIGNER_QDR_DIR, or
<repo>/../shared/data/qdr; every test here that needs it skips, saying so, if it is absent.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats

from aligner.core.errors import InputError
from aligner.io import qdr

ROOT = qdr.qdr_dir()
HAVE_DATA = (ROOT / "StraightLine" / "path_1" / "GT.csv").is_file()
needs_data = pytest.mark.skipif(
    not HAVE_DATA, reason=f"QDR data not found at {ROOT} (set ALIGNER_QDR_DIR to its directory)")

G = 9.79  # m/s^2, normal gravity at 32.8 N near sea level (Somigliana: 9.7950)


def _flight(name):
    return qdr.load_flight(ROOT / name)


def _dot_at(imu_t, x, t):
    return np.column_stack([np.interp(t, imu_t, x[:, j]) for j in range(3)])


# --- the reader ------------------------------------------------------------------------------
@needs_data
def test_reader_units_frames_and_shapes():
    f = _flight("StraightLine/path_1")
    assert set(f.imus) == {1, 2, 3, 4}
    for imu in f.imus.values():
        assert imu.f_b_mps2.shape == imu.w_ib_b_radps.shape == (imu.t_s.size, 3)
        # 120 Hz DOT rate (the reader refuses anything else)
        assert abs(np.median(np.diff(imu.t_s)) - 1 / 120) < 1e-6
        # rad/s: a quadrotor's rates stay well below 10 rad/s; the file's deg/s would not
        assert np.abs(imu.w_ib_b_radps).max() < 10.0
    nav = f.nav
    assert abs(np.median(np.diff(nav.t_s)) - 0.1) < 1e-9  # GT is 10 Hz
    assert np.all(np.abs(nav.rpy_rad[:, 2]) <= math.pi)
    # GTExtended: lat/lon in rad near the field (32.83 N, 34.96 E)
    assert abs(math.degrees(nav.lat_rad[0]) - 32.8257) < 1e-3
    assert abs(math.degrees(nav.lon_rad[0]) - 34.9560) < 1e-3
    assert "GTExtended" in f.velocity_source and "GTExtended" in f.origin_source
    # velocity: xSpeed/ySpeed integrate to the North/East track within 1.5 m over 24 s
    # (the speeds are rounded to 0.1 m/s: a random-walk bound 0.05 m/s * 0.1 s * sqrt(240) = 0.08
    # m plus a constant-rounding drift up to 0.05 m/s * 24 s = 1.2 m)
    pos = np.cumsum(nav.v_ned_mps[:-1, :2] * np.diff(nav.t_s)[:, None], axis=0)
    assert np.abs(pos - (f.ned_m[1:, :2] - f.ned_m[0, :2])).max() < 1.5


@needs_data
def test_reader_without_gtextended_uses_nominal_origin_and_track_velocity():
    f = _flight("Horizontal/path_2")
    assert "nominal origin" in f.origin_source and "Savitzky-Golay" in f.velocity_source
    assert abs(math.degrees(f.nav.lat_rad[0]) - qdr.NOMINAL_ORIGIN[0]) < 1e-9
    # the differentiated track integrates back to the track (trapezoid; within 0.3 m: the
    # Savitzky-Golay fit's end effects over 0.5 s at <= 4 m/s^2 are (4 * 0.5^2)/2 = 0.5 m at
    # worst, the interior error is far smaller)
    v = f.nav.v_ned_mps
    pos = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:, 0] + v[:-1, 0]) * np.diff(f.nav.t_s))])
    assert np.abs(pos - (f.ned_m[:, 0] - f.ned_m[0, 0]))[5:-5].max() < 0.3


@needs_data
def test_dropped_packet_rows_are_removed():
    # Horizontal/path_3 IMU_4.csv repeats the stamp 18.424263 (lines 2211-2212), the second
    # row a made-up filler (-4, 0.1, 4, 35, -3, -2)
    f = _flight("Horizontal/path_3")
    assert list(f.dropped[4]) == [2209, 2210]  # 0-based data rows = file lines 2211, 2212
    assert all(f.dropped[k].size == 0 for k in (1, 2, 3))
    assert np.all(np.diff(f.imus[4].t_s) > 0)


def test_reader_errors_name_file_and_column(tmp_path):
    d = tmp_path / "path_x"
    d.mkdir()
    with pytest.raises(InputError, match="GT.csv"):
        qdr.load_flight(d)
    (d / "GT.csv").write_text("time,North,East\n0,0,0\n0.1,0,0\n")
    with pytest.raises(InputError) as e:
        qdr.load_flight(d)
    assert e.value.column == "compass_heading(degrees)" and e.value.path.endswith("GT.csv")


# --- the axis mapping --------------------------------------------------------------------------
def test_mapping_matrix_is_a_proper_rotation():
    c = qdr.DOT_TO_BODY
    assert np.allclose(c @ c.T, np.eye(3)) and np.isclose(np.linalg.det(c), 1.0)
    # DOT z up -> body z down; DOT x forward -> body x forward
    assert np.allclose(c @ [0, 0, 1], [0, 0, -1]) and np.allclose(c @ [1, 0, 0], [1, 0, 0])


@needs_data
def test_gravity_on_body_z_in_level_flight():
    """StraightLine/path_4, 5.8 to 14.8 s: |roll|, |pitch| < 4 deg (the only such stretch
    longer than a second in the data). Specific force must be about (0, 0, -g)."""
    f = _flight("StraightLine/path_4")
    nav = f.nav
    m = (nav.t_s >= 5.8) & (nav.t_s <= 14.8)
    assert np.abs(np.rad2deg(nav.rpy_rad[m, :2])).max() < 4.0
    for k, imu in f.imus.items():
        sel = (imu.t_s >= 5.8) & (imu.t_s <= 14.8)
        fm = imu.f_b_mps2[sel].mean(0)
        # z: -g within 0.8 m/s^2 (README: DOT-to-DOT raw z differences up to 0.47 m/s^2;
        # a DOT's own bias/scale adds a few tenths). x, y: g sin(4 deg) = 0.68 m/s^2 of
        # tilt plus a few tenths of bias -> 1.0 m/s^2.
        assert abs(fm[2] + G) < 0.8, (k, fm)
        assert abs(fm[0]) < 1.0 and abs(fm[1]) < 1.0, (k, fm)


@needs_data
def test_pitch_convention_from_cruise():
    """StraightLine/path_3 cruises forward at 5-8 m/s with GT pitch about -20 deg: the
    drone flies where it heads, nose down (a multirotor tilts into its thrust), so GT
    pitch is nose-up positive, the project's sign. The mapped f_x = g sin(pitch) agrees."""
    f = _flight("StraightLine/path_3")
    nav = f.nav
    v = nav.v_ned_mps
    track = np.arctan2(v[:, 1], v[:, 0])
    fast = np.linalg.norm(v[:, :2], axis=1) > 3.0
    dpsi = np.angle(np.exp(1j * (track[fast] - nav.rpy_rad[fast, 2])))
    assert np.rad2deg(np.abs(dpsi)).max() < 10.0  # flies forward (10 deg: crab + 0.1 m/s rounding)
    theta = nav.rpy_rad[:, 1].mean()
    assert math.degrees(theta) < -15.0
    for imu in f.imus.values():
        fx = imu.f_b_mps2[:, 0].mean()
        # g sin(-20 deg) = -3.4 m/s^2; within 1 m/s^2 (bias, drag changes, 3 deg mount pitch)
        assert abs(fx - G * math.sin(theta)) < 1.0, fx


@needs_data
@pytest.mark.parametrize("name,axis", [("Horizontal/path_5", 0), ("Horizontal/path_5", 1),
                                       ("StraightLine/path_1", 2)])
def test_rate_signs_match_drone_attitude(name, axis):
    """Mapped DOT gyro vs the body rate implied by GT's attitude, axis by axis, with no
    rotation fitted: correlation > 0.9 (a flipped sign gives < -0.9; measured 0.97-1.00).
    Roll and pitch from a horizontal flight (rates to 190 / 60 deg/s), yaw from
    StraightLine path 1 (heading rate to 14 deg/s; the horizontal flights barely turn)."""
    f = _flight(name)
    nav = f.nav
    wb = qdr.lowpass(nav.t_s, qdr.body_rate_from_attitude(nav.t_s, nav.rpy_rad), 1.0)
    for k, imu in f.imus.items():
        lag = qdr.estimate_dot_mounting(f, k).lag_s
        wd = _dot_at(imu.t_s, qdr.lowpass(imu.t_s, imu.w_ib_b_radps, 1.0), nav.t_s + lag)
        m = slice(10, -10)  # 1 s ends: filter edge effects
        r = np.corrcoef(wd[m, axis], wb[m, axis])[0, 1]
        assert r > 0.9, (k, axis, r)


@needs_data
def test_dot_mounting_is_near_identity_after_mapping():
    """The rotation between each mapped DOT and the drone body is a few degrees (so DOT x
    is forward): measured over all 31 flights |angle| <= 4 deg; 6 deg allows for GT's
    0.1 deg rounding at 10 Hz on a short flight."""
    f = _flight("Horizontal/path_7")
    for k in qdr.DOTS:
        m = qdr.estimate_dot_mounting(f, k)
        assert np.abs(m.angles_deg).max() < 6.0, (k, m.angles_deg)
        assert m.corr.min() > 0.95


# --- DOT-to-DOT relative calibration ------------------------------------------------------------
from aligner.core.data import ImuData  # noqa: E402
from aligner.evaluation.qdr_calibration import NAMES, relative_calibration  # noqa: E402


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
@needs_data
@pytest.mark.parametrize("name", ["StraightLine/path_1", "StraightLine/path_3"])
def test_time_offset_recovers_applied_shift_and_reduces_residual(name):
    """DOT2 against DOT1 on a straight line (README: 8 to 11 samples apart). Shifting
    DOT2's data by K = 5 samples against its own time column (no interpolation: sample
    i takes the values of sample i + K) makes its motion appear K steps earlier, so the
    estimate must move by -K * 8.33 ms, within its 1-sigma."""
    f = _flight(name)
    s, r = f.imus[2], f.imus[1]
    c0 = relative_calibration(s, r)
    # the README's 8 to 11 samples at 120 Hz: 67 to 92 ms; measured 98 (path 1), 65 (path 3)
    assert 0.06 < c0.time_offset_s < 0.11
    assert c0.observable["time_offset"] and np.isfinite(c0.sigma_time_offset_s)
    # correcting by it reduces the gyro residual on every axis (fit with dt fixed at 0 vs free)
    assert np.all(c0.gyro_rms_radps < c0.gyro_rms_no_offset_radps)
    k = 5
    step = float(np.median(np.diff(s.t_s)))
    shifted = ImuData(t_s=s.t_s[:-k], f_b_mps2=s.f_b_mps2[k:], w_ib_b_radps=s.w_ib_b_radps[k:])
    c1 = relative_calibration(shifted, r)
    err = c1.time_offset_s - (c0.time_offset_s - k * step)
    assert abs(err) < c1.sigma_time_offset_s, (err, c1.sigma_time_offset_s)
    # a sub-sample shift of the time column itself (+3.1 ms) is recovered the same way
    moved = ImuData(t_s=s.t_s + 0.0031, f_b_mps2=s.f_b_mps2, w_ib_b_radps=s.w_ib_b_radps)
    c2 = relative_calibration(moved, r)
    assert abs(c2.time_offset_s - (c0.time_offset_s + 0.0031)) < c2.sigma_time_offset_s


@pytest.mark.slow
@needs_data
def test_relative_calibration_one_flight_finite_with_flags():
    f = _flight("Horizontal/path_5")
    c = relative_calibration(f.imus[4], f.imus[1])
    for x in (c.bias_gyro_radps, c.bias_acc_mps2, c.misalignment_rad, c.lever_arm_m,
              c.sigma_bias_gyro_radps, c.sigma_bias_acc_mps2, c.sigma_misalignment_rad,
              c.sigma_lever_arm_m):
        assert x.shape == (3,) and np.all(np.isfinite(x))
    assert np.all(c.sigma_bias_gyro_radps > 0) and np.isfinite(c.time_offset_s)
    assert set(c.observable) == {"misalignment", "bias_gyro", "time_offset", "bias_acc",
                                 "lever_arm", "gyro_scale", "acc_scale", "axis_matrix_gyro",
                                 "axis_matrix_acc"}
    # a quadrotor's specific force is mostly thrust along -z: the accelerometer's z scale
    # is the z bias times a constant, and is not estimated (docs/real-data.md section 3b)
    assert not c.estimated[NAMES.index("sa_zz")] and np.isnan(c.axis_matrix_acc[2, 2])
    assert all(isinstance(v, bool) for v in c.observable["bias_gyro"])
    assert all(c.observable["bias_gyro"])  # 32 s of 30-deg rolls determine the gyro biases
    # the README's raw mean difference DOT4 - DOT1 over 31 flights is (2.17, -0.67, 0.16)
    # deg/s in DOT axes, i.e. (2.17, 0.67, -0.16) in body axes (DOT_TO_BODY flips y and z);
    # the flight-to-flight spread of the estimate is <= 0.07 deg/s (docs/real-data.md), so
    # 0.15 deg/s is a loose bound that a wrong axis or sign mapping fails by > 0.3 deg/s
    expect = qdr.DOT_TO_BODY @ np.array([2.17, -0.67, 0.16])
    assert np.abs(np.rad2deg(c.bias_gyro_radps) - expect).max() < 0.15
    # HAC sigmas are not smaller than a tenth of the white ones (they account for colour;
    # the white covariance is the optimistic reference)
    white = np.sqrt(np.diag(c.cov_white))[3:6]
    assert np.all(c.sigma_bias_gyro_radps > 0.1 * white)


@pytest.mark.slow
@needs_data
def test_dot_vs_drone_agrees_with_dot_to_dot_calibration():
    """Two independent routes to DOT4 - DOT1: each DOT against the drone's attitude rate
    (dot_vs_drone), differenced, and the direct DOT-to-DOT fit. Over the 31 flights they
    differ by at most 0.05 deg/s per axis (RMS <= 0.03; docs/real-data.md section 6), while
    either absolute bias alone is uncertain to 0.01-0.6 deg/s."""
    from aligner.evaluation.qdr_calibration import dot_vs_drone

    f = _flight("StraightLine/path_1")
    d1, d4 = dot_vs_drone(f, 1), dot_vs_drone(f, 4)
    assert np.all(np.isfinite(d1.sigma_bias_gyro_radps)) and np.all(d1.sigma_bias_gyro_radps > 0)
    # the DOT-to-drone lag found here is the one estimate_dot_mounting finds (2 ms grid)
    assert abs(d1.lag_s - qdr.estimate_dot_mounting(f, 1).lag_s) < 0.01
    rel = relative_calibration(f.imus[4], f.imus[1])
    diff = np.rad2deg(d4.bias_gyro_radps - d1.bias_gyro_radps - rel.bias_gyro_radps)
    assert np.abs(diff).max() < 0.05, diff


@needs_data
def test_readme_pitch_statement_is_the_dots_side():
    """README: "the drone's pitch has the opposite sign to the DOT's Euler_Y". Measured:
    GT pitch vs Euler_Y correlates at -0.95 to -1.00 and GT roll vs Euler_X at +1.00
    (Horizontal 5, StraightLine 3). Together with test_pitch_convention_from_cruise this
    places the flip on the DOT's FLU Euler angles, not on GT: the reader keeps GT's sign."""
    f = _flight("Horizontal/path_5")
    nav = f.nav
    for k in (1, 4):
        lag = qdr.estimate_dot_mounting(f, k).lag_s
        e = f.dot_euler_rad[k]
        t = f.imus[k].t_s
        m = slice(15, -15)
        ex = np.interp(nav.t_s + lag, t, e[:, 0])[m]
        ey = np.interp(nav.t_s + lag, t, e[:, 1])[m]
        assert np.corrcoef(ex, nav.rpy_rad[m, 0])[0, 1] > 0.9
        assert np.corrcoef(ey, nav.rpy_rad[m, 1])[0, 1] < -0.9


@pytest.mark.slow
@needs_data
def test_relative_calibration_recovers_known_truth_on_real_motion():
    """DOT1's real motion (Horizontal 5, low-passed at 15 Hz), a slave made from it with a
    known rotation, gyro scale/non-orthogonality, biases, lever arm and a 50 ms offset, plus
    white noise the size of a DOT's raw scatter. With white noise the HAC sigma should be
    right: every one of the n z-scores (n = 19 + the accelerometer-matrix entries kept, 22
    here) within the normal quantile that all n pass with probability 1 - 1e-3 (about 4)
    and their RMS inside sqrt(chi2_n / n)'s 99.9 % interval (about 0.5-1.5)."""
    from aligner.evaluation.qdr_calibration import synthetic_pair, truth_vector

    f = _flight("Horizontal/path_5")
    ref = f.imus[1]
    ref = ImuData(ref.t_s, qdr.lowpass(ref.t_s, ref.f_b_mps2, 15.0),
                  qdr.lowpass(ref.t_s, ref.w_ib_b_radps, 15.0))
    truth = {"mu_rad": np.deg2rad([0.3, -0.5, 0.9]), "bg_radps": np.deg2rad([2.0, 0.6, -0.2]),
             "dt_s": 0.05, "ba_mps2": np.array([-0.1, -0.15, 0.45]),
             "l_m": np.array([-0.035, -0.1, 0.0]), "sg": np.array([2e-3, -3e-3, -5e-3, 0.0, 1e-2, -1e-3])}
    slave = synthetic_pair(ref, truth, seed=1)
    c = relative_calibration(slave, ref)
    # the accelerometer matrix entries the flight cannot separate are not estimated (NaN):
    # the z-scores are those of the unknowns estimated (the 19 of the model without S_a
    # plus the S_a entries kept)
    z = ((c.params - truth_vector(truth)) / np.sqrt(np.diag(c.cov)))[c.estimated]
    n = len(z)
    # every |z| under the normal quantile all n pass with probability 1 - 1e-3;
    # the RMS inside sqrt(chi2_n / n)'s 99.9 % interval
    assert np.all(np.abs(z) < stats.norm.isf(1e-3 / (2 * n))), z
    lo, hi = np.sqrt(stats.chi2.ppf([5e-4, 1 - 5e-4], n) / n)
    assert lo < np.sqrt(np.mean(z ** 2)) < hi, (np.sqrt(np.mean(z ** 2)), lo, hi)


@needs_data
def test_imu_method_keeps_the_mounting_on_a_hover_half():
    """DOT4 against DOT1 on the first half of Horizontal 13 (0 to 25.9 s): the imu method
    with misalignment and time offset estimated. With a unit first weighting (a gyro
    residual in rad/s weighed as an accelerometer one in m/s^2) its first fit slid along
    the hover's valley of accelerometer bias x and tilt y to a mounting 169 deg off and an
    accelerometer z bias of -20.6 m/s^2. The DOTs are mounted within a few degrees of one
    another (test_dot_mounting_is_near_identity_after_mapping), and the whole flight and its
    second half give a z bias of +0.45 and +0.46 m/s^2 (sigma 0.1)."""
    import aligner
    from aligner.core.data import MasterData, NavSolution

    f = _flight("Horizontal/path_13")
    t0 = float(f.nav.t_s[0])
    t1 = 0.5 * (t0 + float(f.nav.t_s[-1]))
    m = (f.nav.t_s >= t0) & (f.nav.t_s <= t1)
    nav = NavSolution(f.nav.t_s[m], f.nav.rpy_rad[m], f.nav.v_ned_mps[m], f.nav.lat_rad[m],
                      f.nav.lon_rad[m], f.nav.h_m[m])
    a, b = float(nav.t_s[0]), float(nav.t_s[-1])

    def cut(imu):
        return imu.subset((imu.t_s >= a) & (imu.t_s <= b))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = aligner.estimate(MasterData(nav=nav, imu=cut(f.imus[1])), cut(f.imus[4]), method="imu",
                             estimate_misalignment=True, estimate_time_offset=True)
    # a few degrees: the mounting the whole flight gives is 1.3 deg about x and z
    assert np.degrees(np.max(np.abs(r.misalignment_rad))) < 5.0
    # the whole flight's z bias, +0.45 m/s^2, within 4 of this half's sigmas (0.14)
    assert abs(r.bias_acc_mps2[2] - 0.45) < 4 * r.sigma_bias_acc_mps2[2]
