"""The C Kalman filter (c/aligner_kf.c) against the Python filter with the same INS
(aligner.estimators.kalman, ins="streaming"), and feedback in the C differential runtime against
the Python differential method (ins="streaming").

Tolerances and where they come from:
- 1e-9 relative on every epoch (the figure the C runtime is held to). The two run the
  same algorithm with the same generated model; the slave INS and the measurements are
  bit for bit the same arithmetic (aligner/runtime/streaming.py is the C strapdown statement for
  statement), the matrix products and the solve of S are not (numpy's BLAS and LAPACK
  against plain loops and a Cholesky): they differ by rounding, ~1e-16 relative per step.
  The filter carries rounding of its inputs into the estimates with a gain that depends
  on how small the biases are against the signals: perturbing the slave's specific force
  by 1e-15 relative moves the Python filter's own estimates by 1e-13 (consumer grade) and
  by up to 1e-9 for the paper grade's 1e-6 rad/s gyro biases with the misalignment
  estimated (measured; a double cannot say more about a bias 1e-7 of the signal). The
  cases below are the ones where that floor is far under 1e-9: the consumer grade with
  15 and 21 states (S4 S-turn, everything observable), and the paper grade's 15-state
  filter in the paper's S1 experiment. Measured on the biases (the tests print them under
  pytest -s): 7e-13 (consumer, 15), 3e-11 (consumer, 21; mu 2.9e-10, the lever arm 9e-12,
  both relative to the largest value of their series, as they pass near zero early;
  against the long-double reference below Python is 3.3e-10 off, C 1.5e-10),
  1e-13 (paper, 15).
- Sigma: the square root of the covariance's diagonal; same rounding argument: 1e-9
  (measured 1.7e-10 at worst, consumer 15 states, gyro).
- The axis matrices and the flexure (up to 39 states, consumer grade, S4 with M and the
  flexure): the same argument, relative to the largest value of each series rather than
  to each epoch's: the poorly determined axis-matrix entries raise the rounding gain, and
  the consumer gyro biases (up to 0.2 rad/s) pass near zero. There the gain can bring a
  double's own rounding to the size of 1e-9: with the axis misalignment and mu (10 s) the
  Python filter against itself with the slave's specific force scaled by 1 +- 2^-52 (one
  ulp or less of every sample) moves by 2.7e-10 of the scale, and against the same filter
  with its covariance, gain and discretisation in 80-bit long double by 5.4e-10; the C
  backend is 1.9e-10 from that reference and 4.8e-10 from Python (the regrouped update
  of an earlier commit had it at 9.8e-10 from Python). So C minus Python is
  there mostly Python's own rounding, and the bound 1e-9 alone would sit at what a double
  allows. _agree holds C to AGREE plus ROUNDING_GAIN times that one-ulp sensitivity of the
  Python filter on the same record (computed only when the difference reaches AGREE).
  The perturbation rounds the input once, the arithmetic rounds at every step: Python's
  distance from the reference is 2.0 times the sensitivity on cross+mu and 7 times on
  the 21-state case (3.3e-10 against 4.7e-11; C 1.5e-10 from the reference there);
  ROUNDING_GAIN = 10 covers that, and a real defect (a wrong term, a skipped entry) moves
  the estimates by 1e-6 or more. benchmarks/c_kalman_reference.py prints these figures;
  benchmarks/c_speed_kalman.py --accuracy-only the worst difference of every quantity on
  the 39-state model.
- Differential with feedback, consumer grade: measured 1e-14 (filtered), 2e-12
  (per-epoch); the bound is 1e-9.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import aligner
from aligner.core.data import ImuData
from aligner.estimators.differential import feedback_starts
from aligner.estimators.kalman.method import kalman_align
from aligner.runtime import c_kalman as CK
from aligner.sim.simulator import simulate

AGREE = 1e-9
#: _agree: how many times the Python filter's own one-ulp sensitivity C may differ by beyond AGREE
#: (the module docstring: Python's own rounding error measured up to 7 times that sensitivity)
ROUNDING_GAIN = 10.0


def _rel_per_epoch(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b) / np.abs(a)))


def _rel_to_scale(a, b):
    """Worst |a - b| relative to the largest |a| of each column over the epochs; a column
    that is zero throughout (an axis-matrix entry that is not a state) must be zero in b."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.abs(a).max(axis=0)
    assert np.all(b[:, scale == 0] == 0)
    return float(np.max(np.abs(a - b)[:, scale > 0] / scale[scale > 0]))


def _compare(py, c, per_epoch: bool = True):
    """Worst relative difference per quantity over every estimate after the prior (the
    biases and their sigmas relative to each epoch's own value, or with per_epoch False
    to the largest value of their series). The prior rows: the same sigmas exactly; the
    biases the pass starts from (zero, or the previous pass's final estimate) to the
    same tolerance."""
    assert np.array_equal(py.t_s, c.t_s)
    np.testing.assert_allclose(c.bias_acc_mps2[0], py.bias_acc_mps2[0], rtol=AGREE, atol=0)
    np.testing.assert_array_equal(py.sigma_bias_gyro_radps[0], c.sigma_bias_gyro_radps[0])
    out = {}
    rel = _rel_per_epoch if per_epoch else _rel_to_scale
    for name in ("bias_acc_mps2", "bias_gyro_radps", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        out[name] = rel(getattr(py, name)[1:], getattr(c, name)[1:])
    for name in ("misalignment_rad", "lever_arm_m", "sigma_misalignment_rad", "sigma_lever_arm_m",
                 "axis_matrix_acc", "axis_matrix_gyro", "flexure_rad", "sigma_flexure_rad"):
        assert (getattr(py, name) is None) == (getattr(c, name) is None), name
        if getattr(py, name) is not None:
            out[name] = _rel_to_scale(getattr(py, name)[1:], getattr(c, name)[1:])
    for name in ("sigma_axis_matrix_acc", "sigma_axis_matrix_gyro"):
        if getattr(py, name) is not None:       # NaN where an entry is not a state
            a, b = getattr(py, name)[1:], getattr(c, name)[1:]
            assert np.array_equal(np.isnan(a), np.isnan(b)), name
            kept = ~np.isnan(a[0])
            out[name] = rel(a[:, kept], b[:, kept])
    return out


@pytest.fixture(scope="module")
def s4_consumer():
    r = np.array([1.0, -0.5, 0.3])
    mu = np.array([1e-3, -2e-3, 1.5e-3])
    return simulate("S4", heading_deg=30.0, grade="consumer", duration_s=20.0, seed=5, lever_arm_m=r,
                    misalignment_rad=mu)


@pytest.mark.slow
@pytest.mark.parametrize("states", [15, 21])
def test_c_kalman_agrees_with_python_on_every_epoch_consumer_grade(s4_consumer, states):
    sim = s4_consumer
    kw = {"grade": "consumer"}
    if states == 21:
        kw.update(estimate_misalignment=True, estimate_lever_arm=True)
    py = kalman_align(sim.master, sim.slave, {"ins": "streaming", **kw})
    c = kalman_align(sim.master, sim.slave, {"backend": "c", **kw})
    assert len(c.details.state_index) == states and c.details.passes == py.details.passes >= 2
    worst = _compare(py.details, c.details)
    print(f"\nC vs Python, consumer, {states} states: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert max(worst.values()) < AGREE, worst
    # the result built from them: the same numbers, flags and settings
    np.testing.assert_allclose(c.bias_gyro_radps, py.bias_gyro_radps, rtol=AGREE, atol=0)
    assert c.observable == py.observable
    assert c.settings["backend"] == "c"
    np.testing.assert_allclose(c.details.P_final, py.details.P_final, rtol=1e-9,
                               atol=1e-9 * np.abs(py.details.P_final).max())


@pytest.mark.slow
def test_c_kalman_agrees_with_python_paper_experiment():
    """The paper's S1 experiment, paper grade, the default 15-state filter, 20 s."""
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=20.0, seed=1)
    py = kalman_align(sim.master, sim.slave, {"ins": "streaming", "grade": "paper"}).details
    c = kalman_align(sim.master, sim.slave, {"backend": "c", "grade": "paper"}).details
    worst = _compare(py, c)
    print("\nC vs Python, paper, S1, 15 states: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert max(worst.values()) < AGREE, worst


@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev", "mean-next"])
def test_c_kalman_weighs_bridged_samples_as_python_does(samples):
    """Bridged slave samples (ImuData.bridged: a drop-out's or a glitch's): the steps they
    enter get the white noises times BRIDGED_VARIANCE_FACTOR in C too
    (aligner_kf_run_bridged; which steps depends on the sample meaning), so C and Python
    agree on every epoch to AGREE; with the flags dropped in C they differed by 9e-4 on the
    sigmas. Paper grade, S1, 10 s, three runs of flagged samples."""
    import dataclasses

    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=10.0, seed=1, imu_samples=samples)
    flags = np.zeros(len(sim.slave.t_s), bool)
    flags[[200, 201, 202, 500, 777]] = True
    slave = dataclasses.replace(sim.slave, bridged=flags)
    py = kalman_align(sim.master, slave, {"ins": "streaming", "grade": "paper"}).details
    c = kalman_align(sim.master, slave, {"backend": "c", "grade": "paper"}).details
    worst = _compare(py, c)
    assert max(worst.values()) < AGREE, worst
    # the flags change the filter (the comparison is not vacuous)
    clean = kalman_align(sim.master, sim.slave, {"backend": "c", "grade": "paper"}).details
    assert _rel_per_epoch(clean.sigma_bias_gyro_radps[1:], c.sigma_bias_gyro_radps[1:]) > 1e3 * AGREE


@pytest.mark.parametrize("kw", [
    {"mode": "feedforward"},
    {"measurements": "attitude+velocity+position", "attitude_form": "euler"},
    {"estimate_lever_arm": True, "samples": "mean-prev"},    # the update that waits for the next sample
    {"estimate_lever_arm": True, "samples": "mean-next", "measurement_rate_hz": 25.0, "feedback_interval_s": 0.4},
])
@pytest.mark.slow
def test_c_kalman_variants(kw):
    """Modes, measurement sets and orders, the Euler attitude form, sample meanings (with
    the lever arm, whose H takes the body rate at the epoch), other rates."""
    kw = dict(kw)
    samples = kw.pop("samples", "instant")
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=8.0, seed=3, lever_arm_m=[0.5, 0.2, -0.1])
    slave = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, samples)
    py = kalman_align(sim.master, slave, {"ins": "streaming", "grade": "paper", **kw}).details
    c = kalman_align(sim.master, slave, {"backend": "c", "grade": "paper", **kw}).details
    worst = _compare(py, c)
    assert max(worst.values()) < AGREE, (kw, samples, worst)
    np.testing.assert_array_equal(py.feedback_at_s, c.feedback_at_s)


# ------------------------------------------------------------------ the axis matrices and the flexure
#: the S4 S-turn record with axis matrices and the flexure (docs/sensor-model.md): sizes
#: of a consumer-grade triad's, the filter's default flexure model
M_ACC = np.array([2e-3, -1e-3, 1.5e-3, 5e-4, -4e-4, 3e-4])
M_GYRO = np.array([1e-3, -2e-3, 5e-4, 6e-4, -3e-4, 2e-4])
ALL_OPTIONS = dict(estimate_misalignment=True, estimate_lever_arm=True, estimate_scale_factor=True,
                   estimate_axis_misalignment=True, flexure="gauss-markov")


def _s4_axis_flexure(duration_s):
    return simulate("S4", heading_deg=30.0, grade="consumer", duration_s=duration_s, seed=5,
                    lever_arm_m=[1.0, -0.5, 0.3], misalignment_rad=[1e-3, -2e-3, 1.5e-3], axis_matrix_acc=M_ACC,
                    axis_matrix_gyro=M_GYRO, flexure_sigma_rad=1e-3, flexure_freq_hz=2.0, flexure_damping=0.1)


def _rounding_sensitivity(master, slave, kw) -> float:
    """The Python filter against itself with the slave's specific force scaled by 1 + 2^-52
    and 1 - 2^-52 (one ulp or less of each sample): the larger worst difference (_compare,
    relative to each series' largest value), what a double's rounding alone moves the
    estimates by on this record."""
    py = kalman_align(master, slave, {"ins": "streaming", **kw}).details
    out = 0.0
    for eps in (2.0**-52, -(2.0**-52)):
        pert = ImuData(slave.t_s, slave.f_b_mps2 * (1.0 + eps), slave.w_ib_b_radps, slave.samples)
        moved = _compare(py, kalman_align(master, pert, {"ins": "streaming", **kw}).details, per_epoch=False)
        out = max(out, max(moved.values()))
    return out


def _agree(master, slave, kw):
    """Python and C on one record, every epoch to AGREE relative to each series' largest
    value (see the module docstring for why not per epoch here), plus ROUNDING_GAIN times
    the Python filter's own one-ulp sensitivity on the record (measured only when the
    difference reaches AGREE: below it the sum holds whatever the sensitivity)."""
    py = kalman_align(master, slave, {"ins": "streaming", **kw}).details
    c = kalman_align(master, slave, {"backend": "c", **kw}).details
    assert np.array_equal(py.state_index, c.state_index) and py.passes == c.passes
    worst = _compare(py, c, per_epoch=False)
    bound = AGREE
    if max(worst.values()) >= AGREE:
        bound = AGREE + ROUNDING_GAIN * _rounding_sensitivity(master, slave, kw)
    assert max(worst.values()) < bound, (worst, bound)
    np.testing.assert_allclose(c.P_final, py.P_final, rtol=1e-9, atol=1e-9 * np.abs(py.P_final).max())
    return py, c, worst


@pytest.mark.slow  # about 4 s: both filters, two passes, 39 states
def test_c_kalman_39_states_agrees_with_python_on_every_epoch():
    """Every option on (39 states: mu, the lever arm, M_a, M_g, the flexure), the master's
    own IMU as the model signal (model_signal), consumer grade, 4 s of the S-turn with
    feedback: every estimate and sigma on every epoch to AGREE, as for 15 and 21 states
    (the same rounding argument: the flexure's exponential is scipy's Pade against the C's
    Taylor series, both to ~1e-15)."""
    sim = _s4_axis_flexure(4.0)
    assert sim.master.imu is not None
    py, c, worst = _agree(sim.master, sim.slave, {"grade": "consumer", **ALL_OPTIONS})
    assert len(c.state_index) == 39
    print("\nC vs Python, consumer, 39 states: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


@pytest.mark.slow  # several seconds each: both filters over the record, two passes
@pytest.mark.parametrize("kw", [
    {"estimate_scale_factor": True},
    {"estimate_axis_misalignment": True, "estimate_misalignment": True},
    {"flexure": "gauss-markov", "estimate_lever_arm": True, "samples": "mean-prev"},
    # two passes given: feedforward on this short consumer record makes the automatic passes
    # diverge (which pass the rule stops at is not this test's matter: agreement is)
    {**ALL_OPTIONS, "mode": "feedforward", "passes": 2},
    {**ALL_OPTIONS, "model_imu": False, "samples": "mean-next"},
], ids=["scale", "cross+mu", "flexure+lever+mean-prev", "all-feedforward", "all-no-model-imu-mean-next"])
def test_c_kalman_optional_blocks_agree_with_python(kw):
    """Each option on its own and with others, the sample meanings, feedforward, and the
    slave's own corrected samples as the model signal (a master without an IMU): every
    epoch to AGREE over 10 s."""
    from aligner.core.data import MasterData

    kw = dict(kw)
    samples = kw.pop("samples", "instant")
    sim = _s4_axis_flexure(10.0)
    master = sim.master if kw.pop("model_imu", True) else MasterData(sim.master.nav)
    slave = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, samples)
    _agree(master, slave, {"grade": "consumer", **kw})


def test_c_kalman_refuses_batch_ins_and_reports_bad_data():
    sim = simulate("S1", heading_deg=0.0, grade="paper", duration_s=3.0, seed=2)
    with pytest.raises(ValueError, match="streaming INS"):
        kalman_align(sim.master, sim.slave, {"backend": "c", "ins": "batch"})
    f = sim.slave.f_b_mps2.copy()
    f[120, 0] = 1e5                      # 10^4 g: a corrupt sample, not a motion
    bad = ImuData(sim.slave.t_s, f, sim.slave.w_ib_b_radps, sim.slave.samples)
    with pytest.raises(ValueError, match=r"outside the physical range.* at epoch 120 "):
        kalman_align(sim.master, bad, {"backend": "c", "grade": "paper"})


def test_c_stream_api_state_unchanged_on_bad_samples():
    """Through ctypes: a NaN sample, a zero and a negative step return an error code and
    the state's bytes are unchanged (the C harness tests every field; this is the binding)."""
    import ctypes

    lib = CK.library()
    sim = simulate("S1", heading_deg=0.0, grade="paper", duration_s=1.0, seed=2)
    from aligner.generated import kalman_state as S

    from aligner.core.settings import KalmanSettings

    s = KalmanSettings(**KalmanSettings.MEASUREMENT_NOISE_FALLBACK)    # make_config needs R given
    prior = np.ones(S.N_STATE) * 1e-3
    cfg = CK.make_config(s, "instant", 10, 100, np.full(S.N_NOISE, 1e-12), prior, ["velocity", "attitude"])
    size = lib.aligner_kf_state_size()
    buf = ctypes.create_string_buffer(size)
    nav = sim.master.nav

    def nav_at(k):
        return CK.Nav(nav.t_s[k], CK.D3(*nav.rpy_rad[k]), CK.D3(*nav.v_ned_mps[k]), nav.lat_rad[k], nav.lon_rad[k],
                      nav.h_m[k])

    def imu_at(k, t=None, f0=None):
        f = list(sim.slave.f_b_mps2[k])
        if f0 is not None:
            f[0] = f0
        return CK.Imu(sim.slave.t_s[k] if t is None else t, CK.D3(*f), CK.D3(*sim.slave.w_ib_b_radps[k]))

    assert lib.aligner_kf_init(buf, ctypes.byref(cfg), ctypes.byref(nav_at(0))) == 0
    for k in range(20):
        assert lib.aligner_kf_step(buf, ctypes.byref(imu_at(k)), ctypes.byref(nav_at(k))) >= 0
    for bad, m in ((imu_at(20, f0=float("nan")), nav_at(20)), (imu_at(20, t=nav.t_s[19]), nav_at(19)),
                   (imu_at(20, t=nav.t_s[18]), nav_at(18))):
        before = buf.raw
        rc = lib.aligner_kf_step(buf, ctypes.byref(bad), ctypes.byref(m))
        assert rc < 0 and buf.raw == before, rc


# ------------------------------------------------------------------ differential with feedback

@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev", "mean-next"])
def test_c_differential_feedback_agrees_with_python(samples):
    """Consumer grade (50-80 mg, up to 20 deg/s: needs feedback), feedback every second
    and every 0.37 s (edges between samples), every epoch filtered and per-epoch."""
    sim = simulate("S1", heading_deg=45.0, grade="consumer", duration_s=12.0, seed=1)
    slave = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, samples)
    for interval in (1.0, 0.37):
        py = aligner.estimate(sim.master, slave, method="differential", ins="streaming", feedback_interval_s=interval)
        c = aligner.estimate(sim.master, slave, method="differential", backend="c", feedback_interval_s=interval)
        d, o = py.details, c.details
        assert _rel_per_epoch(np.hstack([d.acc_mps2, d.gyro_radps]), np.hstack([o["acc_mps2"], o["gyro_radps"]])) < AGREE
        assert _rel_per_epoch(np.hstack([d.raw_acc_mps2, d.raw_gyro_radps]),
                              np.hstack([o["raw_acc_mps2"], o["raw_gyro_radps"]])) < AGREE
        assert np.abs(d.eps_rad - o["eps_rad"]).max() < 1e-14     # rad; bit-level (rounding of 1e-3 rad)
        np.testing.assert_allclose(c.bias_acc_mps2, py.bias_acc_mps2, rtol=AGREE)


def test_feedback_segments_are_causal():
    """Each segment starts at the first sample at or after its edge, whatever follows: the
    segment a record's end cuts short stays a segment (the C runtime cannot look ahead)."""
    t = np.arange(0, 301) * 0.01
    assert feedback_starts(t, 1.0) == [0, 100, 200, 300]
    assert feedback_starts(t[:302 - 1], 0.37) == [0, 37, 74, 111, 148, 185, 222, 259, 296]


@pytest.mark.parametrize("method", ["differential", "kalman"])
def test_one_absurd_master_value_is_refused_not_poisoning(method):
    """One master velocity of 1e300 (one line of a file): the C runtimes refuse it with
    the epoch instead of integrating it into every later estimate (NaN or null)."""
    import aligner
    from aligner.core.data import MasterData, NavSolution

    sim = simulate("S1", heading_deg=0.0, grade="paper", duration_s=5.0, seed=2)
    nav = sim.master.nav
    v = nav.v_ned_mps.copy()
    v[250, 0] = 1e300
    bad = MasterData(NavSolution(nav.t_s, nav.rpy_rad, v, nav.lat_rad, nav.lon_rad, nav.h_m))
    # aligner.estimate refuses it first, with the loader's ranges (aligner.io.csv_files.LIMITS) ...
    with pytest.raises(ValueError, match=r"row 251 .*out of range"):
        aligner.estimate(bad, sim.slave, method=method, backend="c",
                         **({"grade": "paper"} if method == "kalman" else {}))
    # ... and the C runtime, called behind it, refuses it too, at its epoch
    from aligner.runtime import c_backend as CB

    with pytest.raises(ValueError, match=r"outside the physical range.* at epoch 250 "):
        if method == "differential":
            CB.run(bad.nav, sim.slave)
        else:
            kalman_align(bad, sim.slave, {"backend": "c", "grade": "paper"})


@pytest.mark.slow
def test_c_kalman_whitened_innovations_and_consistency_agree_with_python():
    """The noise measured from the record (no grade: the consistency check is the whitened
    innovations' block test): the C filter's whitened innovations L^-1 (z - H x) agree with
    Python's (streaming INS, the C filter's) to AGREE on their unit scale (measured 3e-12:
    the same Cholesky factor, the innovations formed in the same order), their squares sum
    to its NIS, and the consistency statistic is the same to AGREE (its F and chi-square
    maps are smooth, of slope ~1 in the ratios: measured 3e-13)."""
    sim = simulate("S2", heading_deg=90.0, grade="tactical", duration_s=5.0, seed=7)
    py = kalman_align(sim.master, sim.slave, {"ins": "streaming"})
    c = kalman_align(sim.master, sim.slave, {"backend": "c"})
    wp, wc = py.details.innovations_white, c.details.innovations_white
    assert wp.shape == wc.shape == (len(py.details.t_s), py.details.nis_dof)
    assert np.all(np.isnan(wc[0])) and np.all(np.isfinite(wc[1:]))
    np.testing.assert_allclose(wc[1:], wp[1:], rtol=0, atol=AGREE)
    np.testing.assert_allclose(np.sum(wc[1:] ** 2, axis=1), c.details.nis[1:], rtol=1e-12)
    assert py.consistency["kind"] == c.consistency["kind"] == "innovation_block_chi2_per_dof"
    assert abs(py.consistency["statistic"] - c.consistency["statistic"]) < AGREE


def test_noise_pass_on_the_c_runtime_agrees_with_the_python_streaming_pass():
    """The Kalman filter's noise pass (no grade) runs the filter's own slave INS: backend
    "c" the C differential runtime, ins="streaming" the Python twin. The two run the same
    statements (the rounding of numpy against plain loops, ~1e-16 relative per step), and
    the Allan densities, the prior and the measurement noise (order-5 differences of the
    errors, the position ones from aligner_runtime_run_errors) carry it to ~5e-13
    (measured, S1 paper and S4 consumer); 1e-9 as the other agreements here. The batch
    INS's pass is a different algorithm: its densities differ by ~0.5 %, well inside the
    Allan variance's own scatter on 20 s (~6 % per axis), and are not compared."""
    from aligner.estimators.kalman import noise as K

    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=20.0, seed=5)
    py = K.first_pass(sim.master, sim.slave, ins="streaming")
    c = K.first_pass(sim.master, sim.slave, backend="c")
    assert list(py.segment_starts) == list(c.segment_starts)
    for name in ("raw_acc_mps2", "raw_gyro_radps", "acc_mps2", "gyro_radps", "eps_rad", "dv_mps", "dp",
                 "noise_density_acc_mps2_rts", "noise_density_gyro_radps_rts"):
        a, b = np.asarray(getattr(py, name)), np.asarray(getattr(c, name))
        scale = np.abs(a).max(axis=0)
        assert np.all(np.abs(a - b) <= AGREE * scale), name
    rp = K.noise_from_record(sim.master, sim.slave, ins="streaming")
    rc = K.noise_from_record(sim.master, sim.slave, backend="c")
    for name in ("vrw_mps_rts", "arw_rad_rts", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        np.testing.assert_allclose(getattr(rc, name), getattr(rp, name), rtol=AGREE, atol=0)
    for name, var in rp.measurement_variance.items():
        assert abs(rc.measurement_variance[name] - var) <= AGREE * abs(var), name


# ------------------------------------------------------------------ one propagation per measurement interval
#: KalmanSettings.propagation "update" (the C config's propagate_per_update): the two
#: filters make the same model (the interval's mean point, its dt-weighted means and the
#: third-order Qd term) with their own sums, so they agree to AGREE for the reasons above
#: (measured 4e-15 to 1e-10, the axis matrices 1.3e-9 under _agree's bound: printed under
#: pytest -s); each case also checks that the
#: option moves the estimates from the per-step model's by more than 1e3 times what
#: separates the two filters (_moved)
UPDATE = {"propagation": "update"}


def _py_c(master, slave, kw):
    """(Python, C, Python per-step) filter outputs of one record with settings kw."""
    py = kalman_align(master, slave, {"ins": "streaming", **UPDATE, **kw}).details
    c = kalman_align(master, slave, {"backend": "c", **UPDATE, **kw}).details
    step = kalman_align(master, slave, {"ins": "streaming", **kw}).details
    return py, c, step


def _moved(step, other) -> float:
    """The largest difference of the bias estimates over their sigmas (step's) between two
    runs: what the option moves them by from the per-step model (7e-8 to 8e-4 sigma on
    these records) against what separates Python and C."""
    return max(float(np.max(np.abs(getattr(step, est)[1:] - getattr(other, est)[1:]) / getattr(step, sig)[1:]))
               for est, sig in (("bias_acc_mps2", "sigma_bias_acc_mps2"), ("bias_gyro_radps", "sigma_bias_gyro_radps")))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["paper-S1", "consumer-21", "mean-prev-lever", "mean-next-25Hz", "feedforward"])
def test_python_and_c_agree_with_one_propagation_per_interval(case):
    """The default 15 states (paper, S1), 21 states (consumer, S4 with mu and the lever arm),
    the deferred update of mean-prev samples, mean-next at 25 Hz updates with 0.4-s
    feedbacks, and feedforward over 25 s (one segment of 2500 steps: the blocks end at
    interval ends). Every epoch to AGREE."""
    samples = "instant"
    if case == "paper-S1":
        sim, kw = simulate("S1", heading_deg=45.0, grade="paper", duration_s=20.0, seed=1), {"grade": "paper"}
    elif case == "consumer-21":
        sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=20.0, seed=5,
                       lever_arm_m=[1.0, -0.5, 0.3], misalignment_rad=[1e-3, -2e-3, 1.5e-3])
        kw = {"grade": "consumer", "estimate_misalignment": True, "estimate_lever_arm": True}
    else:
        sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=25.0 if case == "feedforward" else 8.0,
                       seed=3, lever_arm_m=[0.5, 0.2, -0.1])
        kw = {"grade": "paper", "estimate_lever_arm": True}
        if case == "mean-prev-lever":
            samples = "mean-prev"
        elif case == "mean-next-25Hz":
            samples, kw = "mean-next", {**kw, "measurement_rate_hz": 25.0, "feedback_interval_s": 0.4}
        else:
            kw = {"grade": "paper", "mode": "feedforward"}
    slave = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, samples)
    py, c, step = _py_c(sim.master, slave, kw)
    worst = _compare(py, c)
    print(f"\nC vs Python, propagation update, {case}: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items())
          + f"; moved from per-step {_moved(step, py):.1e} sigma, C from Python {_moved(c, py):.1e}")
    assert max(worst.values()) < AGREE, worst
    np.testing.assert_array_equal(py.feedback_at_s, c.feedback_at_s)
    np.testing.assert_allclose(c.P_final, py.P_final, rtol=1e-9, atol=1e-9 * np.abs(py.P_final).max())
    assert _moved(step, py) > 1e3 * _moved(c, py)


@pytest.mark.slow
@pytest.mark.parametrize("samples", ["instant", "mean-prev"])
def test_bridged_samples_weigh_an_interval_by_their_share_of_it(samples):
    """Bridged samples (the white noises BRIDGED_VARIANCE_FACTOR times larger on the steps
    they enter): an interval's scale is its steps' dt-weighted mean in both filters."""
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=10.0, seed=1, imu_samples=samples)
    flags = np.zeros(len(sim.slave.t_s), bool)
    flags[[200, 201, 202, 500, 777]] = True
    slave = dataclasses.replace(sim.slave, bridged=flags)
    py, c, step = _py_c(sim.master, slave, {"grade": "paper"})
    worst = _compare(py, c)
    assert max(worst.values()) < AGREE, worst
    clean = kalman_align(sim.master, sim.slave, {"backend": "c", "grade": "paper", **UPDATE}).details
    assert _rel_per_epoch(clean.sigma_bias_gyro_radps[1:], c.sigma_bias_gyro_radps[1:]) > 1e3 * AGREE


@pytest.mark.slow
def test_the_axis_matrices_with_one_propagation_per_interval():
    """Scale factors and axis misalignments (33 states, the master's IMU as the model
    signal, the IMU correction in F and G), the flexure off (it is refused): Python and C
    by test_c_kalman's _agree rule."""
    sim = _s4_axis_flexure(4.0)
    kw = {"grade": "consumer", "estimate_misalignment": True, "estimate_lever_arm": True,
          "estimate_scale_factor": True, "estimate_axis_misalignment": True, **UPDATE}
    py, c, worst = _agree(sim.master, sim.slave, kw)
    print("\nC vs Python, propagation update, axis matrices: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert len(py.state_index) == 33
