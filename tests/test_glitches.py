"""Glitches inside the physical range (aligner.records.glitches): found, left out, listed, refused when too many."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import aligner
from aligner.core.errors import InputError
from aligner.estimators.wander import method_sigmas
from aligner.records.glitches import screen, threshold_sigma

K = 500  # the spike's first sample: mid-record


def _sim(grade="paper", scenario="S4", samples="instant", seed=1):
    return aligner.simulate(scenario=scenario, grade=grade, seed=seed, duration_s=10, imu_samples=samples)


def _spiked(sim, kind, n):
    m, s = sim.master, sim.slave
    if kind == "slave_gyro":
        w = s.w_ib_b_radps.copy()
        w[K:K + n, 2] = 10.0
        s = dataclasses.replace(s, w_ib_b_radps=w)
    elif kind == "slave_acc":
        f = s.f_b_mps2.copy()
        f[K:K + n, 2] = -500.0
        s = dataclasses.replace(s, f_b_mps2=f)
    elif kind == "master_attitude":
        r = m.nav.rpy_rad.copy()
        r[K:K + n, 0] += 0.5
        m = dataclasses.replace(m, nav=dataclasses.replace(m.nav, rpy_rad=r))
    elif kind == "master_velocity":
        v = m.nav.v_ned_mps.copy()
        v[K:K + n, 0] += 1.0
        m = dataclasses.replace(m, nav=dataclasses.replace(m.nav, v_ned_mps=v))
    elif kind == "master_imu_gyro":
        w = m.imu.w_ib_b_radps.copy()
        w[K:K + n, 1] = 3.0
        m = dataclasses.replace(m, imu=dataclasses.replace(m.imu, w_ib_b_radps=w))
    return m, s


WHERE = {"slave_gyro": ("slave", "gyro"), "slave_acc": ("slave", "acc"),
         "master_attitude": ("master_nav", "attitude"), "master_velocity": ("master_nav", "velocity"),
         "master_imu_gyro": ("master_imu", "gyro")}


@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("kind", list(WHERE))
def test_each_kind_is_found_once_at_its_time(kind, n):
    sim = _sim()
    m, s = _spiked(sim, kind, n)
    found = screen(m, s)
    assert [(g.stream, g.quantity, g.start_s, g.samples) for g in found.glitches] == [
        (*WHERE[kind], float(s.t_s[K]), n)]


def test_without_master_imu_the_slave_is_tested_against_the_navigation():
    sim = _sim()
    m, s = _spiked(sim, "slave_gyro", 1)
    found = screen(dataclasses.replace(m, imu=None), s)
    assert [(g.stream, g.quantity) for g in found.glitches] == [("slave", "gyro")]
    assert found.slave.bridged[K] and found.slave.bridged.sum() == 1


@pytest.mark.slow
@pytest.mark.parametrize("grade", ["paper", "navigation", "tactical", "industrial", "consumer"])
def test_no_false_alarm_on_clean_records_of_each_grade(grade):
    """The threshold makes P(one false alarm in a clean segment) <= 1e-3 for Gaussian
    residuals (Bonferroni); over the 4 scenarios x 2 sample kinds x 2 masters here, a
    false alarm anywhere has probability below 16e-3 if the residuals are what the test
    assumes, so this test fails by chance less than once in 60 runs (measured: none in
    40 grade x scenario x sample-kind records of 30 s, with and without the master IMU)."""
    for scenario in ("S1", "S2", "S3", "S4"):
        for samples in ("instant", "mean-prev"):
            sim = _sim(grade, scenario, samples, seed=7)
            assert screen(sim.master, sim.slave).glitches == []
            assert screen(dataclasses.replace(sim.master, imu=None), sim.slave).glitches == []


@pytest.mark.parametrize("seed", [1, 2, 5])
def test_a_mounting_misalignment_is_no_glitch(seed):
    """A clean paper-grade S3 wing rock with a 3.7-mrad mounting misalignment (what a
    transfer alignment estimates): the two IMUs differ by the misalignment times the
    motion, at its kinks too; before the mount floor these seeds gave gyro "glitches" of
    31-41 sigma (seed 2: refused for 12 of them). Nothing is found now."""
    sim = aligner.simulate("S3", grade="paper", seed=seed, duration_s=10.0, misalignment_rad=(2e-3, -1e-3, 3e-3))
    assert screen(sim.master, sim.slave).glitches == []


def test_threshold_follows_the_false_alarm_probability():
    # P(|N(0,1)| > z) = p / n: 5.6 sigma for 1e-3 over 54,000 tests
    assert threshold_sigma(54_000, 1e-3) == pytest.approx(5.625, abs=1e-3)
    assert threshold_sigma(10**8, 1e-3) > threshold_sigma(10**4, 1e-3)


def test_too_many_glitches_are_refused_with_the_count_and_the_remedy():
    sim = _sim()
    s = sim.slave
    w = s.w_ib_b_radps.copy()
    w[100:900:40, 0] += 1.0                            # 20 isolated spikes in 1001 samples
    with pytest.raises(InputError) as err:
        screen(sim.master, dataclasses.replace(s, w_ib_b_radps=w))
    text = str(err.value)
    assert "20 glitched sample(s)" in text and "glitch_max_fraction" in text and "glitch_detection=false" in text


@pytest.mark.slow
@pytest.mark.parametrize("method", ["differential", "imu"])
def test_a_spike_moves_no_estimate_beyond_its_sigma_and_is_listed(method):
    """The spike of the problem report (wz = 10 rad/s, one sample in 10 s): with the
    detection off the imu method ends millions of its own sigmas off (the walk analysis
    then takes the jump for an instability and widens the reported sigma to cover it); on,
    the error is what the clean record gives (within 0.5 sigma of it: one sample of 1001
    bridged)."""
    warnings.simplefilter("ignore")
    sim = _sim()
    m, s = _spiked(sim, "slave_gyro", 1)

    def err(res):
        return np.r_[(res.bias_acc_mps2 - sim.truth.bias_acc_mps2) / res.sigma_bias_acc_mps2,
                     (res.bias_gyro_radps - sim.truth.bias_gyro_radps) / res.sigma_bias_gyro_radps]

    clean = aligner.estimate(sim.master, sim.slave, method=method)
    res = aligner.estimate(m, s, method=method)
    assert np.max(np.abs(err(res) - err(clean))) < 0.5
    assert res.glitches == [{"stream": "slave", "quantity": "gyro", "start_s": 5.0, "samples": 1,
                             "peak_sigma": res.glitches[0]["peak_sigma"]}]
    d = res.to_dict()
    assert d["glitch_count"] == 1 and d["glitches"] == res.glitches
    assert type(res).from_dict(d).glitches == res.glitches
    from aligner.results.report import format_result
    assert "glitches left out: 1 burst(s), 1 sample(s)" in format_result(res)
    if method == "imu":
        off = aligner.estimate(m, s, method=method, glitch_detection=False)
        s_acc, s_gyro = method_sigmas(off)
        own = np.r_[(off.bias_acc_mps2 - sim.truth.bias_acc_mps2) / s_acc,
                    (off.bias_gyro_radps - sim.truth.bias_gyro_radps) / s_gyro]
        assert off.glitches == [] and np.max(np.abs(own)) > 1e3


#: C against Python (ins="streaming"), relative, on biases and sigmas: the figure
#: tests/test_c_kalman.py and tests/test_differential_records.py hold the C runtime to on
#: clean records (same algorithm, same generated model, the two differ by rounding only;
#: its module docstring gives the rounding gain). The glitches are found and bridged in
#: Python before either backend runs (aligner.estimators.segments), so a master glitch
#: leaves both the same input and the same float-precision bound holds. Measured here
#: (paper grade, S4, 10 s): 4e-15 differential, 4e-11 Kalman at worst.
AGREE = 1e-9
#: the reported sigmas: the method's own (AGREE) widened by the walk the record cannot
#: exclude (aligner.diagnostics.instability: q_cover from the scatter of block means less
#: their noise, a difference of near-equal numbers that multiplies the backends' 1e-12 to
#: 1e-11 agreement on the per-epoch estimates by up to ~1e3: 1.1e-9 measured on the Kalman
#: gyro of a slave acc glitch); 1e-7 is 100x what was measured and 1e-3 of a sigma's own
#: Monte Carlo spread
AGREE_WALK = 1e-7


def _backends_agree(c, py, method: str) -> None:
    """C and Python results of `method` agree: estimates and the method's own sigmas to
    AGREE, the reported (walk-widened) sigmas to AGREE_WALK."""
    for key in ("bias_acc_mps2", "bias_gyro_radps"):
        assert _rel(getattr(c, key), getattr(py, key)) <= AGREE, (method, key)
    for kind, a, b in zip(("acc", "gyro"), method_sigmas(c), method_sigmas(py)):
        assert _rel(a, b) <= AGREE, (method, kind, "the method's own sigma")
    for key in ("sigma_bias_acc_mps2", "sigma_bias_gyro_radps"):
        assert _rel(getattr(c, key), getattr(py, key)) <= AGREE_WALK, (method, key)


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.abs(b)))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["master_attitude", "master_velocity", "master_imu_gyro"])
def test_python_and_c_backends_agree_to_float_precision_on_a_master_glitch(kind):
    warnings.simplefilter("ignore")
    sim = _sim()
    m, s = _spiked(sim, kind, 1)
    for method in ("differential", "kalman"):
        py = aligner.estimate(m, s, method=method, ins="streaming")
        c = aligner.estimate(m, s, method=method, backend="c")
        assert [(g["stream"], g["quantity"]) for g in py.glitches] == [WHERE[kind]] and c.glitches == py.glitches
        _backends_agree(c, py, method)


@pytest.mark.slow
def test_python_and_c_backends_see_the_same_cleaned_slave():
    """A slave glitch: both backends get the same bridged samples and weigh them alike (the
    differential method leaves the per-epoch estimates around them out of the mean:
    aligner_runtime_run_weighted in C; the Kalman filter raises the white process noise of
    the steps they enter: aligner_kf_run_bridged), so they agree to float precision
    (AGREE) as on a master glitch. With the C runtime taking them as any other sample they
    differed by 3.5e-3 relative."""
    warnings.simplefilter("ignore")
    sim = _sim()
    m, s = _spiked(sim, "slave_acc", 3)
    for method in ("differential", "kalman"):
        py = aligner.estimate(m, s, method=method, ins="streaming")
        c = aligner.estimate(m, s, method=method, backend="c")
        assert c.glitches == py.glitches and [(g["stream"], g["samples"]) for g in py.glitches] == [("slave", 3)]
        _backends_agree(c, py, method)


def test_a_jolt_both_imus_saw_is_motion():
    """The same one-sample jolt in the master IMU and the slave (a knock both felt, that a
    slower navigation smooths away) is not a glitch of either: each is in line with the
    other IMU (a real log: ArduPilot's two IMUs at 25 Hz in a loiter)."""
    sim = _sim()
    m, s = sim.master, sim.slave
    jolt = np.zeros_like(s.w_ib_b_radps)
    jolt[K, 2] = 10.0                              # rad/s, the spike of the other tests, on both
    m = dataclasses.replace(m, imu=dataclasses.replace(m.imu, w_ib_b_radps=m.imu.w_ib_b_radps + jolt))
    s = dataclasses.replace(s, w_ib_b_radps=s.w_ib_b_radps + jolt)
    assert screen(m, s).glitches == []


def test_a_jolt_the_navigation_integrated_is_motion():
    """A one-sample yaw-rate jolt in the slave that the navigation's attitude integrated
    (its yaw steps by the jolt's angle): without a master IMU, the slave is out of line
    with the navigation's interpolated rate sample by sample, but not over the
    navigation's step, so it is motion, not a glitch; the same jolt with the yaw left
    alone is one."""
    sim = _sim()
    m, s = _spiked(sim, "slave_gyro", 1)
    m = dataclasses.replace(m, imu=None)
    assert [(g.stream, g.quantity) for g in screen(m, s).glitches] == [("slave", "gyro")]
    from aligner.core.rotations import dcm_from_euler, dcm_from_rotvec, euler_from_dcm

    # the jolt's angle about body z, A dt; an instant sample stands for the motion around
    # it, half in the step before, half in the step after (as the test's step means take it)
    angle_rad = (s.w_ib_b_radps[K, 2] - sim.slave.w_ib_b_radps[K, 2]) * float(s.t_s[K + 1] - s.t_s[K])
    turned = np.zeros((len(m.nav.t_s), 3))
    turned[K, 2], turned[K + 1:, 2] = 0.5 * angle_rad, angle_rad
    r = euler_from_dcm(dcm_from_euler(m.nav.rpy_rad) @ dcm_from_rotvec(turned))
    jolted = dataclasses.replace(m, nav=dataclasses.replace(m.nav, rpy_rad=r))
    assert [g for g in screen(jolted, s).glitches if g.stream == "slave"] == []


@pytest.mark.slow
@pytest.mark.parametrize("quantity", ["attitude", "velocity"])
def test_a_navigation_spike_on_a_manoeuvre_kink_is_found(quantity):
    """S4 (30 s, tactical) reverses its turn at 15 s: the master IMU's sample there stands
    out of its own neighbours (a kink of the motion the navigation saw too). A roll spike
    of 0.1 rad or a north velocity spike of 1 m/s on that epoch is the navigation's, and
    is found; the kink alone is no glitch (the clean record has none)."""
    from aligner.records.glitches import FLOORS, axis_scores, lone_outliers, quantum

    sim = aligner.simulate(scenario="S4", grade="tactical", seed=1, duration_s=30.0, rate_hz=100.0)
    m, s = sim.master, sim.slave
    k = len(s.t_s) // 2
    w = m.imu.w_ib_b_radps
    kink = lone_outliers(np.max(axis_scores(w, np.maximum(FLOORS["gyro"], quantum(w))), axis=1), 5.6)
    assert kink[k - 1:k + 2].any()                     # the case this test is about
    assert screen(m, s).glitches == []
    name, axis, size = ("rpy_rad", 0, 0.1) if quantity == "attitude" else ("v_ned_mps", 0, 1.0)
    x = getattr(m.nav, name).copy()
    x[k, axis] += size
    spiked = dataclasses.replace(m, nav=dataclasses.replace(m.nav, **{name: x}))
    assert [(g.stream, g.quantity, g.start_s, g.samples) for g in screen(spiked, s).glitches] == [
        ("master_nav", quantity, float(m.nav.t_s[k]), 1)]


def _quantum_by_median(x):
    """The quantum's definition step by step (each column's nonzero steps, those above 1e-9
    of their median, the least), without the shortcut quantum takes."""
    steps = np.abs(np.diff(x, axis=0))
    out = np.zeros(x.shape[1])
    for i in range(x.shape[1]):
        nz = steps[:, i][steps[:, i] > 0]
        nz = nz[nz > 1e-9 * np.median(nz)] if nz.size else nz
        out[i] = nz.min() if nz.size else 0.0
    return out


def test_the_quantum_is_its_definitions_bit_for_bit():
    """Noise, a quantised column, a constant one, and rounding-sized steps (1e-12 of the
    others: below 1e-9 of the median, so not the quantum) that the shortcut must leave to
    the median: the same numbers exactly."""
    from aligner.records.glitches import quantum

    rng = np.random.default_rng(5)
    noise = rng.normal(size=(500, 3))
    quantised = np.round(noise * 100) / 100
    constant = noise.copy()
    constant[:, 1] = 2.5
    rounding = np.round(noise * 100) / 100
    rounding[::7, 2] += 1e-12
    for x in (noise, quantised, constant, rounding, noise[:2]):
        assert np.array_equal(quantum(x), _quantum_by_median(x))
    assert quantum(rounding)[2] == pytest.approx(0.01)       # the rounding steps left out


def test_the_screens_memo_gives_back_only_the_same_bits():
    """ScreenMemo.scale_ranks: the ranks of an |e| seen before (a new array, equal bits) are
    the ones computed for it; an array that differs in one value, or in a zero's sign only
    (0.0 == -0.0, but the memo compares bits), is computed afresh."""
    from aligner.records.glitches import ScreenMemo, scale_ranks

    rng = np.random.default_rng(6)
    a = np.abs(rng.normal(size=(3, 600)))            # one axis per row, as the screen keeps |e|
    memo = ScreenMemo()
    first = memo.scale_ranks(a)
    assert memo.scale_ranks(a.copy()) is first
    b = a.copy()
    b[1, 300] *= 1.5
    again = memo.scale_ranks(b)
    assert again is not first and all(np.array_equal(x, y.T) for x, y in zip(again, scale_ranks(b.T)))
    z = a.copy()
    z[0, 10] = 0.0
    z_neg = z.copy()
    z_neg[0, 10] = -0.0
    assert memo.scale_ranks(z_neg) is not memo.scale_ranks(z)


def test_the_median_norm_is_numpys_norm_bit_for_bit():
    """median_norm sums the three squares itself: the same bits as numpy.linalg.norm's rows
    (C and Fortran order, a strided view, magnitudes from 1e-12 to 1e5)."""
    from aligner.records.glitches import median_norm

    rng = np.random.default_rng(8)
    for k in range(30):
        x = rng.normal(size=(int(rng.integers(1, 3000)), 3)) * 10.0 ** rng.integers(-12, 6)
        x = (x, np.asfortranarray(x), np.repeat(x, 2, axis=0)[::2])[k % 3]
        norms = np.linalg.norm(x, axis=1)
        x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
        assert np.array_equal(np.sqrt(x0 * x0 + x1 * x1 + x2 * x2).view(np.int64), norms.view(np.int64))
        assert median_norm(x) == float(np.median(norms))


def test_row_max_is_numpys_max_along_rows():
    """row_max against numpy.max(axis=1): noise, no rows, a NaN, one column."""
    from aligner.records.glitches import row_max

    rng = np.random.default_rng(9)
    for a in (rng.normal(size=(500, 3)), np.zeros((0, 3)), np.array([[1.0, np.nan, 0.0], [2.0, 1.0, 3.0]]),
              rng.normal(size=(7, 1))):
        assert np.array_equal(row_max(a), np.max(a, axis=1), equal_nan=True)


def test_axis_scores_are_the_filters_formula_bit_for_bit():
    """axis_scores (kept one axis per row inside) gives |e| / sigma as the module docstring
    writes it with scipy's filters on (N, 3) arrays: e = x - median_9(x), sigma = max(1.4826
    median_201|e|, percentile_90,201|e| / 1.6449, floor), 0 on the first and last 4 samples;
    a per-axis floor and a scalar one, a record longer than the scale window and a shorter
    one (whole-record median and percentile). Elementwise operations on the same order
    statistics: exact."""
    from scipy.ndimage import median_filter, percentile_filter

    from aligner.records import glitches as G

    rng = np.random.default_rng(11)
    for n, floor in ((1500, np.array([1e-8, 0.3, 2.0])), (1500, 1e-8), (150, np.array([0.5, 1e-8, 1e-8]))):
        x = np.cumsum(rng.normal(size=(n, 3)), axis=0) * 0.01 + rng.normal(size=(n, 3))
        x[n // 2, 1] += 30.0
        e = x - np.column_stack([median_filter(x[:, i], size=9, mode="mirror") for i in range(3)])
        a = np.abs(e)
        if n > 201:
            med = np.column_stack([median_filter(a[:, i], size=201, mode="mirror") for i in range(3)])
            up = np.column_stack([percentile_filter(a[:, i], 90, size=201, mode="mirror") for i in range(3)])
        else:
            med, up = np.median(a, axis=0), np.percentile(a, 90, axis=0)
        ref = a / np.maximum(np.maximum(1.4826 * med, up / 1.6449), floor)
        ref[:4] = ref[-4:] = 0.0
        got = G.axis_scores(x, floor)
        assert got.shape == (n, 3) and np.array_equal(got, ref)
        assert np.array_equal(G.local_sigma(e, floor), np.maximum(np.maximum(1.4826 * med, up / 1.6449), floor)
                              * np.ones((n, 3)))
        assert np.array_equal(G.residual(x), e)


def test_rescored_is_axis_scores_bit_for_bit():
    """rescored (the screen's bridged navigation reference) gives axis_scores of the new
    record exactly: rows changed in the interior, within a window of either end (the
    mirror), in clusters closer than the reach and far apart, a per-axis floor; and no
    change gives the old scores back."""
    from aligner.records import glitches as G

    rng = np.random.default_rng(12)
    n = 6000
    x_old = np.cumsum(rng.normal(size=(n, 3)), axis=0) * 0.01 + rng.normal(size=(n, 3))
    floor = np.array([1e-8, 0.05, 1e-8])
    old = G.axis_scores(x_old, floor)
    assert G.rescored(x_old.copy(), x_old, old, floor) is old
    for rows in ([3000], [0, 1], [n - 1], [5, 150, 3000, 3100, 3290, n - 60], [2, 5990], [199, 202, 420]):
        x = x_old.copy()
        x[rows, 1] += rng.normal(size=len(rows)) * 5.0
        x[rows[0], 0] = -x[rows[0], 0]
        assert np.array_equal(G.rescored(x, x_old, old, floor), G.axis_scores(x, floor)), rows


def test_the_mid_step_rotations_are_einsums_bit_for_bit():
    """glitch_rates.matmul3 (nav_rates' C_mid) is the sum of products from 0.0 with j = 0, 1, 2
    in order, to the bit (rotations, random products over six decades and signed zeros:
    0.0 + (-0.0) is +0.0), which is numpy.einsum("kij,kjl->kil")'s order on numpy 2.4 (the
    same bits there); against einsum itself the bound is what any order of a 3-term sum
    may round differently, 2 ulp of the sum of |terms|, so that a numpy that orders its
    sums otherwise does not fail the test."""
    from aligner.core.rotations import dcm_from_rotvec
    from aligner.records.glitch_rates import matmul3

    rng = np.random.default_rng(12)
    n = 20000
    rot = dcm_from_rotvec(rng.normal(size=(n, 3)))
    a = rng.normal(size=(n, 3, 3)) * 10 ** rng.uniform(-3, 3, (n, 3, 3))
    b = rng.normal(size=(n, 3, 3)) * 10 ** rng.uniform(-3, 3, (n, 3, 3))
    a[rng.random(a.shape) < 0.2] = 0.0
    b[rng.random(b.shape) < 0.2] = -0.0
    for x, y in ((rot, rot[::-1].copy()), (a, b), (np.zeros((4, 3, 3)), -np.ones((4, 3, 3)))):
        got = matmul3(x, y)
        want = np.empty_like(got)
        for i in range(3):
            for k in range(3):
                t = [x[:, i, j] * y[:, j, k] for j in range(3)]
                want[:, i, k] = ((0.0 + t[0]) + t[1]) + t[2]
        assert got.flags.c_contiguous and np.array_equal(got.view(np.int64), want.view(np.int64))
        scale = np.einsum("kij,kjl->kil", np.abs(x), np.abs(y))
        assert np.all(np.abs(got - np.einsum("kij,kjl->kil", x, y)) <= 2 * np.spacing(scale))
