"""The embeddable C runtime (c/), its binding (aligner/runtime/c_backend.py) and its Python twin
(aligner/runtime/streaming.py).

Tolerances and where they come from:
- C vs Python streaming, 1e-9 relative on every epoch (the brief's figure). Both run
  the same IEEE-754 double operations in the same order; glibc's sin/cos/atan2/sqrt
  and numpy's agree bit for bit on this machine, tan and pow (inside the generated
  bias solve and transport rate) differ by an ulp in ~0.5 % of arguments, and those
  terms are ~1e-5 of the result: measured 4e-16 on the filtered estimates, 3e-15 on
  the per-epoch ones; eps and dv are bit-identical.
- C vs differential.run(ins="streaming"): the same INS, but numpy.gradient and the
  chunked closed-form filter recursion round differently: measured 4e-14.
- Accuracy against the truth (the paper's targets, 5 % at 3 s and 1 % at 60 s, as in
  tests/test_differential.py): the filter's lag at 3 s is 1.8 %, noise at 60 s 0.2 %
  of the smallest bias; the streaming INS adds nothing visible in S1
  (constant rates: its step is exact up to the O(dt^3) Earth-term extrapolation).
  Measured worst 3.7 % at 3 s and 0.45 % at 60 s over the 8 headings (seeds 100-107),
  the same to 3 digits as the batch Python method on the same data: noise decides.
- C vs the default (4th-order batch INS) Python method at 60 s: same data, same noise,
  so only the INS algorithms differ: measured 4e-6 relative; bound 1e-4.
- Streaming INS order: halving the step divides the velocity error by 4 to 16
  (test_streaming_ins_order_and_accuracy has the measured figures); bound > 3.5.
"""
from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import aligner
from aligner.core import cbuild
from aligner.core.columns import SERIES, SERIES_BIAS
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.misalignment import misalignment
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.runtime import c_backend as CB
from aligner.runtime import streaming as S
from aligner.sim.simulator import simulate

HEADINGS = tuple(range(0, 360, 45))
#: the brief's agreement figure between the C backend and the Python streaming method
AGREE = 1e-9


def _truth(sim):
    return np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def _sub(nav, sl):
    return NavSolution(nav.t_s[sl], nav.rpy_rad[sl], nav.v_ned_mps[sl], nav.lat_rad[sl], nav.lon_rad[sl],
                       nav.h_m[sl])


def _series(res):
    return np.column_stack([res.series[k] for k in SERIES_BIAS])


@pytest.fixture(scope="module")
def paper():
    """The paper's experiment (S1, paper grade, 60 s at 100 Hz), all 8 headings, run by
    the C backend and by the Python streaming reference."""
    runs = []
    for i, hd in enumerate(HEADINGS):
        sim = simulate("S1", heading_deg=hd, grade="paper", duration_s=60, rate_hz=100, seed=100 + i)
        runs.append((hd, sim, CB.run(sim.master.nav, sim.slave), S.run(sim.master.nav, sim.slave)))
    return runs


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    """c/ built by its Makefile with the strict flags (-std=c99 -Wall -Wextra -Werror
    -pedantic) at -O0 and -O2; returns the -O2 build directory."""
    if shutil.which("make") is None or shutil.which("gcc") is None:
        pytest.skip("make and gcc are needed to build the example program")
    d = tmp_path_factory.mktemp("cbuild")
    proc = subprocess.run(["make", "-C", str(cbuild.source_dir("aligner.csrc")), f"BUILD={d}", "CC=gcc", "check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return d / "check-O2"


# ------------------------------------------------------------------ agreement

@pytest.mark.slow
def test_c_agrees_with_python_streaming_on_every_epoch(paper):
    worst = {}
    for hd, sim, c, py in paper:
        n = len(sim.slave.t_s)
        for key in ("acc_mps2", "gyro_radps", "raw_acc_mps2", "raw_gyro_radps", "eps_rad", "dv_mps"):
            a, b = c[key], getattr(py, key)
            assert a.shape == b.shape == (n, 3)
            ok = b != 0                          # eps, dv are exactly 0 at epoch 0 in both
            assert np.array_equal(a[~ok], b[~ok]), (hd, key)
            r = float(np.max(np.abs(a[ok] - b[ok]) / np.abs(b[ok])))
            worst[key] = max(worst.get(key, 0.0), r)
            assert r <= AGREE, (hd, key, r)
        assert np.array_equal(c["tau_s"], py.tau_s)
    print("\nC vs Python streaming, worst relative difference over 8 headings x 6001 epochs:")
    for key, r in worst.items():
        print(f"  {key:15s} {r:.2e}")


@pytest.mark.slow
def test_c_backend_agrees_with_differential_ins_streaming():
    """aligner.estimate(backend="c") against the Python method with ins="streaming"
    (numpy.gradient and the closed-form filter: rounding only), series and sigma."""
    for i, hd in enumerate((45, 270)):
        sim = simulate("S1", heading_deg=hd, grade="paper", duration_s=60, rate_hz=100, seed=200 + i)
        rc = aligner.estimate(sim.master, sim.slave, method="differential", backend="c")
        rp = aligner.estimate(sim.master, sim.slave, method="differential", ins="streaming")
        assert _rel(_series(rc), _series(rp)) <= AGREE
        assert _rel(np.r_[rc.sigma_bias_acc_mps2, rc.sigma_bias_gyro_radps],
                    np.r_[rp.sigma_bias_acc_mps2, rp.sigma_bias_gyro_radps]) <= AGREE
        assert rc.settings["backend"] == "c" and rc.method == "differential"
        assert set(SERIES) <= set(rc.series)
        assert all(all(v) for v in rc.observable.values())


@pytest.mark.slow
def test_c_weighs_bridged_samples_as_python_does():
    """Bridged samples (a drop-out's or a glitch's, ImuData.bridged): the C runtime leaves
    the per-epoch estimates within BRIDGED_EXCLUDE_EPOCHS of them out of its mean
    (aligner_runtime_run_weighted), as the Python method does, so the two agree to AGREE
    on the series and the sigma; with every epoch at full weight they differed by 3.5e-3
    relative on a glitched record. Three runs of flagged samples, the first one long."""
    import dataclasses

    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=20, rate_hz=100, seed=7)
    flags = np.zeros(len(sim.slave.t_s), bool)
    flags[[400, 401, 402, 403, 1000, 1501]] = True
    slave = dataclasses.replace(sim.slave, bridged=flags)
    rc = aligner.estimate(sim.master, slave, method="differential", backend="c")
    rp = aligner.estimate(sim.master, slave, method="differential", ins="streaming")
    assert _rel(_series(rc), _series(rp)) <= AGREE
    assert _rel(np.r_[rc.sigma_bias_acc_mps2, rc.sigma_bias_gyro_radps],
                np.r_[rp.sigma_bias_acc_mps2, rp.sigma_bias_gyro_radps]) <= AGREE
    # the flags change the mean (the test is not vacuous): the clean record's differs
    clean = aligner.estimate(sim.master, sim.slave, method="differential", backend="c")
    assert _rel(_series(clean), _series(rc)) > 1e3 * AGREE


def test_c_refuses_a_weight_outside_zero_to_one():
    """aligner_runtime_run_weighted: a weight below 0, above 1 or NaN is refused at its
    epoch (ALIGNER_ERR_RANGE / NONFINITE), as a bad sample is."""
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=2, rate_hz=100, seed=1)
    n = len(sim.slave.t_s)
    CB.run(sim.master.nav, sim.slave, np.ones(n))
    for bad in (-0.5, 1.5, np.nan):
        w = np.ones(n)
        w[50] = bad
        with pytest.raises(ValueError, match="at epoch 50"):
            CB.run(sim.master.nav, sim.slave, w)


@pytest.mark.slow
def test_c_sample_meanings_agree_with_python_streaming():
    """mean-prev / mean-next use other increments and coning terms: the S-turn (S4)
    exercises them; 10 s."""
    for samples in ("instant", "mean-prev", "mean-next"):
        sim = simulate("S4", heading_deg=10, grade="paper", duration_s=10, seed=7, imu_samples=samples)
        c = CB.run(sim.master.nav, sim.slave)
        py = S.run(sim.master.nav, sim.slave)
        assert _rel(c["acc_mps2"], py.acc_mps2) <= AGREE
        assert _rel(c["gyro_radps"], py.gyro_radps) <= AGREE
        for kw in ({"solve": "linear"}, {"misalignment_order": 2}, {"misalignment_order": 1},
                   {"lowpass_init": "first", "lowpass_growth": 0.0, "lowpass_tau_s": 2.0}):
            c = CB.run(sim.master.nav, sim.slave, **kw)
            py = S.run(sim.master.nav, sim.slave, **kw)
            assert _rel(c["acc_mps2"], py.acc_mps2) <= AGREE, kw
            assert _rel(c["gyro_radps"], py.gyro_radps) <= AGREE, kw


@pytest.mark.slow
def test_non_uniform_steps():
    """Every 7th epoch dropped from an S-turn (steps of 10 and 20 ms, instant samples):
    the general Lagrange weights replace the uniform table; C and Python still agree,
    and the paper's targets still hold (measured 2.3 % at 3 s, 0.41 % at 60 s)."""
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=60, seed=5)
    keep = np.ones(len(sim.slave.t_s), bool)
    keep[3::7] = False
    nav = _sub(sim.master.nav, keep)
    slave = ImuData(sim.slave.t_s[keep], sim.slave.f_b_mps2[keep], sim.slave.w_ib_b_radps[keep], "instant")
    c = CB.run(nav, slave)
    py = S.run(nav, slave)
    assert _rel(c["acc_mps2"], py.acc_mps2) <= AGREE and _rel(c["gyro_radps"], py.gyro_radps) <= AGREE
    b = _truth(sim)
    y = np.hstack([c["acc_mps2"], c["gyro_radps"]])
    k3 = int(np.searchsorted(c["t_s"], 3.0 - 1e-9))
    assert np.all(np.abs(y[k3] - b) < 0.05 * np.abs(b)) and np.all(np.abs(y[-1] - b) < 0.01 * np.abs(b))


# ------------------------------------------------------------------ accuracy

@pytest.mark.slow
def test_c_meets_the_paper_targets(paper):
    rows = []
    for hd, sim, c, _ in paper:
        b = _truth(sim)
        y = np.hstack([c["acc_mps2"], c["gyro_radps"]])
        k3 = int(np.searchsorted(c["t_s"], 3.0 - 1e-9))
        rel3, rel60 = (y[k3] - b) / np.abs(b), (y[-1] - b) / np.abs(b)
        rows.append((hd, np.abs(rel3).max(), np.abs(rel60).max()))
        assert np.all(np.abs(rel3) < 0.05), (hd, rel3)
        assert np.all(np.abs(rel60) < 0.01), (hd, rel60)
    print("\nC runtime, S1 paper grade: heading, worst |rel err| at 3 s, at 60 s")
    for hd, r3, r60 in rows:
        print(f"  {hd:4d}  {r3:.4f}  {r60:.5f}")


@pytest.mark.slow
def test_c_meets_the_paper_targets_in_manoeuvres():
    """S2 cruise, S3 wing rock, S4 S-turn, every sample meaning: the causal rate model
    keeps the INS error below the biases' effect (measured worst 2.7 % at 3 s, S3 with
    instant samples, and 0.18 % at 60 s; the batch Python method: 2.1 %, 0.18 %)."""
    for i, scenario in enumerate(("S2", "S3", "S4")):
        for j, samples in enumerate(("instant", "mean-prev", "mean-next")):
            sim = simulate(scenario, heading_deg=60 * j, grade="paper", duration_s=60, seed=40 + 3 * i + j,
                           imu_samples=samples)
            c = CB.run(sim.master.nav, sim.slave)
            b = _truth(sim)
            y = np.hstack([c["acc_mps2"], c["gyro_radps"]])
            k3 = int(np.searchsorted(c["t_s"], 3.0 - 1e-9))
            assert np.all(np.abs(y[k3] - b) < 0.05 * np.abs(b)), (scenario, samples, (y[k3] - b) / b)
            assert np.all(np.abs(y[-1] - b) < 0.01 * np.abs(b)), (scenario, samples, (y[-1] - b) / b)


@pytest.mark.slow
def test_c_backend_close_to_the_batch_python_method():
    sim = simulate("S1", heading_deg=135, grade="paper", duration_s=60, seed=31)
    rc = aligner.estimate(sim.master, sim.slave, method="differential", backend="c")
    rb = aligner.estimate(sim.master, sim.slave, method="differential")
    assert _rel(np.r_[rc.bias_acc_mps2, rc.bias_gyro_radps], np.r_[rb.bias_acc_mps2, rb.bias_gyro_radps]) < 1e-4


def noise_free_record(scenario: str, samples: str, rate_hz: float):
    """10 s of `scenario` (heading 10 deg, paper grade, seed 1) with a bias- and
    noise-free slave: what the streaming INS's order tests integrate."""
    return simulate(scenario, heading_deg=10, grade="paper", duration_s=10, rate_hz=rate_hz, seed=1,
                    imu_samples=samples, bias_acc_mps2=0.0, bias_gyro_radps=0.0,
                    noise_std_acc_mps2=0.0, noise_std_gyro_radps=0.0)


@pytest.mark.slow
def test_streaming_ins_order_and_accuracy():
    """Noise- and bias-free slave: the streaming INS against the exact master, 10 s of
    wing rock (S3) and S-turn (S4). Halving the step divides the velocity error by 4 to
    16: the body part is 4th order in steady state; the first steps (fewer samples for
    the causal rate model: 3rd order) and the Earth terms' midpoint extrapolation (2nd
    order, ~1e-8 m/s at 100 Hz) set the global order. Measured ratios 4.0-15.9;
    velocity error at 100 Hz at most 1.1e-5 m/s (S3, instant samples, from the first
    step), bound 2e-5."""
    rows = []
    for scenario in ("S3", "S4"):
        for samples in ("instant", "mean-prev", "mean-next"):
            errs = []
            for rate in (50, 100, 200):
                sim = noise_free_record(scenario, samples, rate)
                m = sim.master.nav
                nav = S.integrate(m.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, m.at(0), samples)
                errs.append(np.abs(nav.v_ned_mps - m.v_ned_mps).max())
                assert np.abs(misalignment(m.rpy_rad, nav.rpy_rad)).max() < 2e-6
            ratios = errs[0] / errs[1], errs[1] / errs[2]
            rows.append((scenario, samples, errs[1], ratios))
            assert all(r > 3.5 for r in ratios), (scenario, samples, errs)
            assert errs[1] < 2e-5, (scenario, samples, errs)
    print("\nstreaming INS, |dv| max over 10 s at 100 Hz and error ratios 50->100->200 Hz")
    for sc, sm, e, r in rows:
        print(f"  {sc} {sm:9s} {e:.2e} m/s  {r[0]:5.1f} {r[1]:5.1f}")


#: the Gauss-Legendre rule on [0, 1] of 5 points (exact to degree 9), the reference for the
#: streaming INS's 2-point velocity quadrature
GL5 = ((0.04691007703066802, 0.23076534494715845, 0.5, 0.7692346550528415, 0.9530899229693319),
       (0.11846344252809454, 0.23931433524968324, 0.28444444444444444, 0.23931433524968324, 0.11846344252809454))


@pytest.mark.slow
def test_streaming_velocity_quadrature_is_fourth_order(monkeypatch):
    """The body velocity increment's 2-point Gauss-Legendre rule (S.GL_X, the C strapdown's)
    against a 5-point rule, noise-free S3 and S4, 10 s: exact for nu'(s), a cubic; the rest
    of the integrand (degree >= 4 in s) is O(dt^5) per step, so the difference falls 16-fold
    at each halving of the step (measured 14.5-17.5) and is at most 2.8e-10 m/s at 100 Hz
    (S3 wing rock with interval means), 1/37 of the INS's own error there
    (test_streaming_ins_order_and_accuracy: 1e-8 to 1e-5 m/s): bounds 12 and 5e-10 m/s."""
    rows = []
    for scenario in ("S3", "S4"):
        for samples in ("instant", "mean-prev", "mean-next"):
            diffs = []
            for rate in (50, 100, 200):
                sim = noise_free_record(scenario, samples, rate)
                m = sim.master.nav
                two = S.integrate(m.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, m.at(0), samples)
                with monkeypatch.context() as mp:
                    mp.setattr(S, "GL_N", 5)
                    mp.setattr(S, "GL_X", GL5[0])
                    mp.setattr(S, "GL_W", GL5[1])
                    five = S.integrate(m.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, m.at(0), samples)
                diffs.append(np.abs(two.v_ned_mps - five.v_ned_mps).max())
            ratios = diffs[0] / diffs[1], diffs[1] / diffs[2]
            rows.append((scenario, samples, diffs[1], ratios))
            assert all(r > 12 for r in ratios), (scenario, samples, diffs)
            assert diffs[1] < 5e-10, (scenario, samples, diffs)
    print("\nstreaming INS, 2-point against 5-point velocity quadrature, max |dv| at 100 Hz, ratios 50->100->200 Hz")
    for sc, sm, d, r in rows:
        print(f"  {sc} {sm:9s} {d:.2e} m/s  {r[0]:5.1f} {r[1]:5.1f}")


# ------------------------------------------------------------------ example program

def _write(tmp_path, sim, name):
    m, s = tmp_path / f"{name}_master.csv", tmp_path / f"{name}_slave.csv"
    write_master_csv(m, sim.master)      # with the master IMU columns, which the program ignores
    write_imu_csv(s, sim.slave)
    return m, s


def _stream(build_dir, *args):
    return subprocess.run([str(build_dir / "aligner_stream"), *map(str, args)], capture_output=True, text=True)


def _read_series(text):
    lines = text.strip().splitlines()
    return lines[0].split(","), np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])


@pytest.mark.slow
def test_example_program_streams_simulated_files(tmp_path, build_dir):
    sim = simulate("S1", heading_deg=90, grade="paper", duration_s=20, seed=5)
    m, s = _write(tmp_path, sim, "s1")
    proc = _stream(build_dir, m, s)
    assert proc.returncode == 0, proc.stderr
    header, data = _read_series(proc.stdout)
    assert tuple(header) == SERIES
    c = CB.run(sim.master.nav, sim.slave)
    assert data.shape == (len(sim.slave.t_s), 7)
    assert np.array_equal(data[:, 0], sim.slave.t_s)
    # the files hold the float64 bits (17 digits) and the program prints 17 digits: the
    # same library code on the same numbers, so equal up to the last printed digit
    np.testing.assert_allclose(data[:, 1:], np.hstack([c["acc_mps2"], c["gyro_radps"]]), rtol=1e-15, atol=0)

    # other settings are passed through
    sim2 = simulate("S4", heading_deg=0, grade="paper", duration_s=5, seed=6, imu_samples="mean-prev")
    m2, s2 = _write(tmp_path, sim2, "s4")
    proc = _stream(build_dir, "--imu-samples", "mean-prev", "--solve", "linear", "--tau", "0.5", "--raw", m2, s2)
    assert proc.returncode == 0, proc.stderr
    header, data = _read_series(proc.stdout)
    assert len(header) == 19 and header[7] == "raw_acc_x_mps2"
    c = CB.run(sim2.master.nav, sim2.slave, solve="linear", lowpass_tau_s=0.5)
    np.testing.assert_allclose(data[:, 1:7], np.hstack([c["acc_mps2"], c["gyro_radps"]]), rtol=1e-15, atol=0)
    np.testing.assert_allclose(data[:, 13:16], c["eps_rad"], rtol=1e-15, atol=0)


@pytest.mark.slow
def test_example_program_refuses_bad_input(tmp_path, build_dir):
    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=2, seed=9)
    m, s = _write(tmp_path, sim, "ok")
    # master on other epochs
    lines = m.read_text().splitlines()
    bad = tmp_path / "decimated.csv"
    bad.write_text("\n".join(lines[:1] + lines[1::2]) + "\n")
    proc = _stream(build_dir, bad, s)
    assert proc.returncode == 2 and "slave's epochs" in proc.stderr, proc.stderr
    # a missing column
    nocol = tmp_path / "nocol.csv"
    nocol.write_text(m.read_text().replace("yaw_rad", "psi", 1))
    proc = _stream(build_dir, nocol, s)
    assert proc.returncode == 2 and "missing column yaw_rad" in proc.stderr, proc.stderr
    # a field that is not a number, with file and line
    garbled = tmp_path / "garbled.csv"
    rows = s.read_text().splitlines()
    rows[5] = rows[5].replace(",", ",x", 1)
    garbled.write_text("\n".join(rows) + "\n")
    proc = _stream(build_dir, m, garbled)
    assert proc.returncode == 2 and f"{garbled}:6:" in proc.stderr, proc.stderr
    # a truncated slave
    short = tmp_path / "short.csv"
    short.write_text("\n".join(s.read_text().splitlines()[:50]) + "\n")
    proc = _stream(build_dir, m, short)
    assert proc.returncode == 2 and "same epochs" in proc.stderr, proc.stderr
    # usage errors
    assert _stream(build_dir, m).returncode == 2
    assert _stream(build_dir, "--imu-samples", "sometimes", m, s).returncode == 2
    assert _stream(build_dir, "--tau", "-1", m, s).returncode == 2


# ------------------------------------------------------------------ C API and memory

@pytest.mark.slow
def test_c_api_contract(build_dir):
    """c/test_runtime.c: latency (epochs 0 and 1 at step 2, then k-1 at step k), error
    codes, a failed step leaves the state untouched, finish/read rules, biases at rest."""
    proc = subprocess.run([str(build_dir / "test_runtime")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "all checks passed" in proc.stdout


@pytest.mark.slow
def test_library_needs_only_libm(build_dir):
    """The library's objects, built at -O0 and -O2, call nothing outside themselves but
    <math.h> functions (sincos: GCC's fusion of a sin and cos of one argument, in libm;
    floor: the Kalman filter's time schedule on a non-uniform record).
    A copy loop compiled into memmove would show here."""
    if shutil.which("nm") is None:
        pytest.skip("nm (binutils) is not installed")
    libm = {"sin", "cos", "tan", "atan2", "sqrt", "pow", "exp", "fmod", "floor", "sincos"}
    for lib in (build_dir / "libaligner_runtime.a", build_dir.parent / "check-O0" / "libaligner_runtime.a"):
        out = subprocess.run(["nm", "-u", str(lib)], capture_output=True, text=True, check=True).stdout
        undefined = {ln.split()[-1] for ln in out.splitlines() if ln.strip() and not ln.endswith(":")}
        foreign = {u for u in undefined if not u.startswith("aligner_")} - libm
        assert not foreign, (lib, foreign)


@pytest.mark.slow
def test_valgrind_memcheck(tmp_path, build_dir):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed (.ci/run installs it)")
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=3, seed=4)
    m, s = _write(tmp_path, sim, "vg")
    for cmd in ([build_dir / "test_runtime"], [build_dir / "aligner_stream", m, s],
                [build_dir / "bench_runtime", m, s, "1000"],
                [build_dir / "bench_runtime", m, s, "1000", "--kalman", "21", "--imu-samples", "mean-prev"]):
        proc = subprocess.run(["valgrind", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=all",
                               *map(str, cmd)], capture_output=True, text=True)
        assert proc.returncode == 0, (cmd, proc.stderr[-3000:])
        assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-3000:]


# ------------------------------------------------------------------ binding

def test_binding_refuses_what_it_cannot_do():
    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=5, seed=2)
    for kw in ({"solve": "rootfinder"}, {"differentiator": "savgol"},
               {"ins": "batch"}, {"no_such_setting": 1}):
        with pytest.raises(ValueError):
            aligner.estimate(sim.master, sim.slave, method="differential", backend="c", **kw)
    with pytest.raises(ValueError, match="backend"):
        aligner.estimate(sim.master, sim.slave, method="differential", backend="fortran")
    other = _sub(sim.master.nav, slice(0, len(sim.slave.t_s) - 1))
    with pytest.raises(ValueError, match="same epochs"):
        CB.run(other, sim.slave)
    # a slave INS that runs away is the C runtime's error with the epoch
    f = sim.slave.f_b_mps2.copy()
    w = sim.slave.w_ib_b_radps.copy()
    w[:, 2] += 2.0                      # 2 rad/s of yaw bias: beyond 3 rad after 1.5 s
    runaway = ImuData(sim.slave.t_s, f, w, sim.slave.samples)
    with pytest.raises(ValueError, match=r"diverged from the master.* at epoch 15[01] "):
        CB.run(sim.master.nav, runaway)


@pytest.mark.slow
def test_master_on_other_epochs_is_resampled():
    """estimate(backend="c") resamples a master on its own epochs, as the Python method does."""
    sim = simulate("S1", heading_deg=0, grade="paper", duration_s=10, seed=12)
    nav = sim.master.nav
    half = MasterData(nav=_sub(nav, slice(0, None, 2)))
    rc = aligner.estimate(half, sim.slave, method="differential", backend="c")
    rp = aligner.estimate(half, sim.slave, method="differential", ins="streaming")
    assert _rel(_series(rc), _series(rp)) <= AGREE


@pytest.mark.slow
def test_cli_backend_c(tmp_path):
    """`aligner estimate --set backend=c`: the CLI reaches the C backend; the result JSON
    and series CSV carry its estimates."""
    from aligner.cli.main import main
    from aligner.results.result import EstimateResult

    sim = simulate("S1", heading_deg=180, grade="paper", duration_s=10, seed=13)
    m, s = _write(tmp_path, sim, "cli")
    out, series = tmp_path / "res.json", tmp_path / "series.csv"
    # the C backend is the differential method's (the CLI would pick imu for this master file)
    assert main(["estimate", "--master", str(m), "--slave", str(s), "--method", "differential",
                 "--set", "backend=c", "--out", str(out), "--series", str(series)]) == 0
    res = EstimateResult.from_json(out.read_text())
    c = CB.run(sim.master.nav, sim.slave)
    np.testing.assert_array_equal(res.bias_acc_mps2, c["acc_mps2"][-1])
    np.testing.assert_array_equal(res.bias_gyro_radps, c["gyro_radps"][-1])
    assert res.settings["backend"] == "c"
    header = series.read_text().splitlines()[0].split(",")
    assert tuple(header[:7]) == SERIES


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_build_cache_and_missing_compiler(tmp_path):
    with pytest.raises(RuntimeError, match="gcc"):
        CB.build(cc="no-such-compiler-for-aligner", out_dir=tmp_path)
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    p1 = CB.build(cc="gcc", out_dir=tmp_path)
    p2 = CB.build(cc="gcc", out_dir=tmp_path)
    assert p1 == p2 and p1.exists() and p1.parent == tmp_path
    assert len(list(tmp_path.glob("*.so"))) == 1      # no stray temporaries


def test_the_binding_s_divergence_code_is_the_header_s():
    """aligner.runtime.c_backend.ERR_DIVERGED, which turns the C runtime's divergence into the
    runaway the differential method's automatic feedback catches, is aligner_ins.h's value."""
    import re
    from pathlib import Path

    from aligner.runtime import c_backend

    header = (Path(__file__).resolve().parent.parent / "c" / "aligner_ins.h").read_text(encoding="utf-8")
    value = re.search(r"#define ALIGNER_ERR_DIVERGED \((-?\d+)\)", header)
    assert value is not None and int(value.group(1)) == c_backend.ERR_DIVERGED
