"""Bad input and failures end in exit 2 and one message naming the file, column and line
(or the setting), never in a traceback, a silent wrong result or a half-written file."""
from __future__ import annotations

import importlib
import json
import os
import resource
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import aligner
from aligner.cli.main import main
from aligner.core import columns as C
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.errors import EstimationError, InputError, InsRunawayError, StrapdownDivergedError
from aligner.core.rotations import mounting_dcm
from aligner.estimators.breakdown import run_checked
from aligner.io import csv_files as io
from aligner.io import csv_writers
from aligner.records.plausibility import PlausibilityWarning
from aligner.results.result import EstimateResult

ALIGNER = [sys.executable, "-m", "aligner.cli.main"]


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    """S1, heading 45 deg, paper grade, 10 s at 100 Hz (the issue's record B, shorter)."""
    d = tmp_path_factory.mktemp("B")
    assert main(["simulate", "--scenario", "S1", "--heading-deg", "45", "--seed", "1", "--duration-s", "10",
                 "--out", str(d), "--quiet"]) == 0
    return d


@pytest.fixture(scope="module")
def loaded(rec):
    return io.load_master(rec / "master.csv"), io.load_imu(rec / "slave.csv")


def _estimate(capsys, *argv):
    rc = main(["estimate", *map(str, argv)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _files(tmp_path, master, slave):
    m, s = tmp_path / "master.csv", tmp_path / "slave.csv"
    csv_writers.write_master_csv(m, master)
    csv_writers.write_imu_csv(s, slave)
    return m, s


def _nav(master, **kw):
    n = master.nav
    d = dict(t_s=n.t_s, rpy_rad=n.rpy_rad, v_ned_mps=n.v_ned_mps, lat_rad=n.lat_rad, lon_rad=n.lon_rad, h_m=n.h_m)
    d.update(kw)
    return MasterData(nav=NavSolution(**d))


def _one_line_error(err):
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ": error:" in ln]
    assert len(lines) == 1, err
    return lines[0]


# --- silent wrong results ------------------------------------------------------------------
def test_duplicated_column_is_refused_by_every_method(rec, tmp_path, capsys):
    lines = (rec / "slave.csv").read_text().splitlines()
    dup = tmp_path / "dup.csv"
    dup.write_text("\n".join([lines[0] + ",fx_mps2"] + [ln + ",0" for ln in lines[1:]]) + "\n")
    for method in ("differential", "windowed", "imu", "kalman"):
        rc, out, err = _estimate(capsys, "--master", rec / "master.csv", "--slave", dup, "--method", method)
        assert rc == 2 and out == ""
        assert "column 'fx_mps2', line 1 (header)" in _one_line_error(err)


@pytest.mark.parametrize("column", ["vn_mps", "h_m"])
def test_one_absurd_master_value_is_refused_at_its_line(rec, tmp_path, capsys, column):
    lines = (rec / "master.csv").read_text().splitlines()
    j = lines[0].split(",").index(column)
    row = lines[300].split(",")
    row[j] = "1e300"
    lines[300] = ",".join(row)
    bad = tmp_path / "m.csv"
    bad.write_text("\n".join(lines) + "\n")
    rc, out, err = _estimate(capsys, "--master", bad, "--slave", rec / "slave.csv", "--method", "windowed")
    assert rc == 2 and out == ""
    assert f"column {column!r}, line 301" in _one_line_error(err)


def test_radians_under_yaw_deg_are_refused(rec, tmp_path, capsys):
    text = (rec / "master.csv").read_text()
    bad = tmp_path / "yaw.csv"
    bad.write_text(text.replace("yaw_rad", "yaw_deg", 1))
    rc, _, err = _estimate(capsys, "--master", bad, "--slave", rec / "slave.csv", "--method", "differential")
    assert rc == 2 and "column 'yaw_deg'" in err and "seems to hold radians" in err


@pytest.mark.parametrize("factor, words", [(1 / 9.80665, "in g?"), (1000 / 9.80665, "in mg?"),
                                           (3.28084, "ft/s^2")])
def test_accelerometer_units_are_named(loaded, tmp_path, factor, words):
    master, slave = loaded
    f = slave.f_b_mps2 * np.array([factor, 1, 1]) if factor > 100 else slave.f_b_mps2 * factor
    m, s = _files(tmp_path, master, ImuData(slave.t_s, f, slave.w_ib_b_radps))
    with pytest.raises(InputError) as ei:
        run_checked("differential", lambda *a, **k: None, io.load_master(m), io.load_imu(s), {})
    assert ei.value.path == str(s) and words in str(ei.value), ei.value


@pytest.mark.parametrize("scale, words", [(1000.0, "milliseconds"), (1e-9, "1e+09 times too small"),
                                          (1e6, "outside")])
def test_time_units_are_named(loaded, tmp_path, capsys, scale, words):
    """Times in ms (a strapdown RuntimeError after 76 s before), x 1e-9 (an IndexError in
    the imu method), dt = 1e4 s: refused before any estimator runs."""
    master, slave = loaded
    m = MasterData(nav=_nav(master, t_s=master.nav.t_s * scale).nav,
                   imu=ImuData(master.imu.t_s * scale, master.imu.f_b_mps2, master.imu.w_ib_b_radps))
    mf, sf = _files(tmp_path, m, ImuData(slave.t_s * scale, slave.f_b_mps2, slave.w_ib_b_radps))
    for method in ("differential", "imu"):
        rc, out, err = _estimate(capsys, "--master", mf, "--slave", sf, "--method", method)
        assert rc == 2 and out == ""
        line = _one_line_error(err)
        assert "column 't_s'" in line and words in line, line


def test_master_time_unit_from_positions(loaded):
    """Master times in ms with the velocities in m/s: the positions move 1000 times less
    than the velocities integrate to (checked even when the step check would pass)."""
    from aligner.records.plausibility import check_master_time_unit

    master, _ = loaded
    with pytest.raises(InputError, match="milliseconds"):
        check_master_time_unit(_nav(master, t_s=master.nav.t_s * 1000))
    check_master_time_unit(master)


def test_degps_under_radps_refused_when_the_master_turns(tmp_path):
    from aligner.sim.simulator import simulate

    sim = simulate("S3", heading_deg=0, grade="paper", duration_s=10, seed=3)  # wing rock, 20 deg at 0.25 Hz
    bad = ImuData(sim.slave.t_s, sim.slave.f_b_mps2, np.degrees(sim.slave.w_ib_b_radps))
    with pytest.raises(InputError, match="deg/s under '_radps'"):
        run_checked("differential", lambda *a, **k: None, sim.master, bad, {})
    run_checked("differential", lambda *a, **k: None, sim.master, sim.slave, {})  # the clean one passes


@pytest.mark.slow
def test_windowed_warns_when_the_fit_does_not_fit(loaded):
    """deg/s under _radps in straight flight: no rate variation to see it, but the fit's
    residuals are not white over the record (its consistency check: 14 against a band of
    about [0.66, 1.4]; clean, inside it) and the result says so with a warning."""
    master, slave = loaded
    bad = ImuData(slave.t_s, slave.f_b_mps2, np.degrees(slave.w_ib_b_radps), source="s.csv")
    from aligner.estimators.estimate import estimate

    with pytest.warns(PlausibilityWarning, match="flagged inconsistent"):
        estimate(master, bad, method="windowed")
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlausibilityWarning)
        estimate(master, slave, method="windowed")


def test_pole_latitude_is_refused_with_its_line(loaded):
    master, slave = loaded
    lat = master.nav.lat_rad.copy()
    lat[5:] = np.pi / 2
    with pytest.raises(InputError) as ei:
        run_checked("differential", lambda *a, **k: None, _nav(master, lat_rad=lat), slave, {})
    assert ei.value.column == "lat_rad" and ei.value.row == 6 and "pole" in str(ei.value)


# --- breakdowns --------------------------------------------------------------------------
@pytest.mark.parametrize("exc", [np.linalg.LinAlgError("SVD did not converge"),
                                 ValueError("Found zero norm quaternions in `quat`."),
                                 StrapdownDivergedError("strapdown fixed point did not converge in block t = 1..2 s")])
def test_numerical_breakdowns_name_the_files_and_a_cause(loaded, exc):
    master, slave = loaded

    def fn(*a, **k):
        raise exc

    with pytest.raises(EstimationError) as ei:
        run_checked("windowed", fn, master, slave, {})
    msg = str(ei.value)
    assert master.source in msg and slave.source in msg and "likely cause" in msg


def test_all_null_result_is_an_error_not_an_unobservable_result(loaded):
    master, slave = loaded
    nan3 = np.full(3, np.nan)

    def fn(*a, **k):
        return EstimateResult(nan3, nan3, nan3, nan3, "windowed",
                              {C.OBSERVABLE_BIAS_ACC: [False] * 3, C.OBSERVABLE_BIAS_GYRO: [False] * 3})

    with pytest.raises(EstimationError, match="no bias axis has a finite estimate"):
        run_checked("windowed", fn, master, slave, {})


def test_absurd_master_value_given_in_memory_is_refused_at_its_row():
    """MasterData built in Python bypasses the loaders: one vn = 1e300 made the windowed
    method return an all-null "unobservable" result, exit 0. The plausibility checks
    apply the loaders' ranges to the containers too."""
    from aligner.estimators.estimate import estimate
    from aligner.sim.simulator import simulate

    sim = simulate("S1", grade="paper", seed=5, duration_s=10.0)
    v = sim.master.nav.v_ned_mps.copy()
    v[300, 0] = 1e300
    with pytest.raises(InputError) as ei:
        estimate(_nav(sim.master, v_ned_mps=v), sim.slave, method="windowed")
    assert ei.value.column == "vn_mps" and ei.value.row == 301


def test_infinite_series_value_is_never_written():
    z = np.zeros(3)
    obs = {C.OBSERVABLE_BIAS_ACC: [True] * 3, C.OBSERVABLE_BIAS_GYRO: [True] * 3}
    series = {C.TIME: np.arange(3.0), **{k: np.array([np.nan, 1.0, np.inf]) for k in C.SERIES_BIAS}}
    with pytest.raises(ValueError, match="never infinite"):
        EstimateResult(z, z, z, z, "differential", obs, series=series)


@pytest.mark.slow
def test_open_loop_ten_hour_record_asks_for_feedback(tmp_path, capsys):
    """The free INS's vertical channel runs away (dv_down 968 m/s after 4000 s open loop at
    1 Hz, the height 530 km off): with the user's own feedback too long to hold it
    (5990 s), differential and windowed end with a message naming the slave file and the
    remedy, exit 2. Which check sees the runaway first (the misalignment limit, the
    strapdown fixed point, a non-finite intermediate) depends on the numerical path, so the
    contract is asserted, not the check (test_every_runaway_check_gives_one_remedy covers
    each). With feedback_interval_s not given the differential method feeds back by itself
    (every 4 s here, 4 of the 1-s steps) and says so. 1 Hz keeps it cheap. One segment of
    the whole record (segment_s beyond its length): the default 300-s segments restart the
    INS from the master and never let it run away."""
    d = tmp_path / "long"
    assert main(["simulate", "--scenario", "S2", "--duration-s", "6000", "--rate-hz", "1", "--seed", "1",
                 "--out", str(d), "--quiet"]) == 0
    capsys.readouterr()
    for method, remedy, extra in (("differential", "--set feedback_interval_s=10",
                                   ["--set", "feedback_interval_s=5990"]),
                                  ("windowed", "no restarts", [])):
        rc, out, err = _estimate(capsys, "--master", d / "master.csv", "--slave", d / "slave.csv",
                                 "--method", method, "--set", "segment_s=7000", *extra)
        assert rc == 2 and out == ""
        line = _one_line_error(err)
        assert str(d / "slave.csv") in line and f"the {method} method failed" in line and remedy in line, line
    res = aligner.estimate(d / "master.csv", d / "slave.csv", method="differential", segment_s=7000)
    assert res.settings["feedback_interval_s"] == 4.0
    assert "the open-loop slave INS ran away" in res.extra["feedback_note"]


@pytest.mark.parametrize("exc", [InsRunawayError("s.csv: the slave INS's misalignment to the master reaches 3.140 "
                                                 "rad (> 3.0 rad) between t = 0 and 6000 s", "misalignment", 0, 6000),
                                 InsRunawayError("the slave INS reached a pole at t = 6000 s", "pole", 0, 6000),
                                 StrapdownDivergedError("strapdown fixed point did not converge in block "
                                                        "t = 5220.000..5230.000 s")])
@pytest.mark.parametrize("method, remedy", [("differential", "--set feedback_interval_s=10"),
                                            ("windowed", "no restarts")])
def test_every_runaway_check_gives_one_remedy(loaded, exc, method, remedy):
    """A slave INS that runs away is seen by whichever check trips first (the misalignment
    limit, a pole, the strapdown fixed point); each gives the same cause and remedy."""
    master, slave = loaded

    def fn(*a, **k):
        raise exc

    with pytest.raises(EstimationError) as ei:
        run_checked(method, fn, master, slave, {})
    assert ei.value.hint.startswith("the slave INS ran open loop") and remedy in ei.value.hint, ei.value.hint
    assert master.source in str(ei.value) and slave.source in str(ei.value)


# --- outputs -----------------------------------------------------------------------------
def test_output_paths_are_checked_before_the_work(rec, tmp_path, capsys):
    base = ["--master", rec / "master.csv", "--slave", rec / "slave.csv", "--method", "differential"]
    (tmp_path / "adir").mkdir()
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = tmp_path / "r.json"
    for extra, words in ((["--out", tmp_path / "adir"], "is a folder"),
                         (["--out", afile / "r.json"], "is a file, not a folder"),
                         (["--out", out, "--series", tmp_path / "nodir" / "s.csv"], "does not exist"),
                         (["--plot", afile], "is a file; expected a folder"),
                         (["--out", out, "--series", out], "named twice as an output")):
        rc, stdout, err = _estimate(capsys, *base, *extra)
        assert rc == 2 and stdout == "" and words in _one_line_error(err), err
        assert not out.exists()  # nothing written before the check failed


@pytest.mark.slow
def test_existing_output_overwritten_only_with_force(rec, tmp_path, capsys):
    base = ["--master", rec / "master.csv", "--slave", rec / "slave.csv", "--method", "differential"]
    out = tmp_path / "r.json"
    out.write_text("keep me")
    rc, _, err = _estimate(capsys, *base, "--out", out)
    assert rc == 2 and "--force" in err and out.read_text() == "keep me"
    rc, _, err = _estimate(capsys, *base, "--out", out, "--force")
    assert rc == 0, err
    assert json.loads(out.read_text())[C.RESULT_METHOD] == "differential"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temporary file left


def test_simulate_refuses_to_overwrite_before_running(rec, capsys):
    before = (rec / "slave.csv").stat().st_mtime_ns
    assert main(["simulate", "--out", str(rec), "--duration-s", "2", "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (rec / "slave.csv").stat().st_mtime_ns == before


def test_full_disk_leaves_no_partial_file(rec, capsys):
    if not Path("/dev/full").exists() or Path("/dev/full").is_file():
        pytest.skip("no /dev/full device")
    rc, _, err = _estimate(capsys, "--master", rec / "master.csv", "--slave", rec / "slave.csv",
                           "--method", "differential", "--out", "/dev/full")
    assert rc == 2 and "/dev/full: cannot write: No space left on device" in _one_line_error(err)
    assert not Path("/dev/full").is_file()  # written in place, never replaced by a file


@pytest.mark.slow
def test_file_size_limit_while_writing_the_series(rec, tmp_path):
    """EFBIG half-way through the series: exit 2 naming the file, no truncated series
    left behind (the temporary file is removed), and no result JSON either: a run's
    outputs appear together or not at all."""
    series = tmp_path / "s.csv"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    proc = subprocess.run([*ALIGNER, "estimate", "--master", str(rec / "master.csv"), "--slave",
                           str(rec / "slave.csv"), "--method", "differential", "--series", str(series),
                           "--out", str(tmp_path / "r.json")], capture_output=True, text=True, preexec_fn=limit)
    assert proc.returncode == 2, proc.stderr
    # whichever output reaches the limit first is named (the result JSON, some 20 kB, may)
    said = _one_line_error(proc.stderr)
    assert any(f"{p}: cannot write: File too large" in said for p in (series, tmp_path / "r.json")), said
    assert not series.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.slow
def test_closed_pipe_is_no_error(rec):
    """`aligner estimate ... --json | head`: the JSON on stdout is cut short; no traceback."""
    proc = subprocess.run(f"set -o pipefail; {' '.join(ALIGNER)} estimate --master {rec / 'master.csv'} "
                          f"--slave {rec / 'slave.csv'} --method differential --json | head -c 10", shell=True,
                          capture_output=True, text=True, executable="/bin/bash")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout == '{\n  "bias_'


def test_internal_error_is_one_line_and_a_log(rec, tmp_path, capsys, monkeypatch):
    E = importlib.import_module("aligner.estimators.estimate")

    def broken(master, slave, **settings):
        raise KeyError("a bug")

    monkeypatch.setitem(E.METHODS, "broken", broken)
    monkeypatch.setenv("ALIGNER_LOG_DIR", str(tmp_path))
    rc, out, err = _estimate(capsys, "--master", rec / "master.csv", "--slave", rec / "slave.csv",
                             "--method", "broken")
    assert rc == 1 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "internal error: KeyError" in lines[0] and "Traceback" not in err
    log = Path(lines[0].split("traceback in ")[1].split(";")[0])
    assert log.parent == tmp_path and "Traceback" in log.read_text() and "a bug" in log.read_text()


# --- other interfaces ---------------------------------------------------------------------
def test_slave_given_a_directory(rec, tmp_path, capsys):
    rc, _, err = _estimate(capsys, "--master", rec / "master.csv", "--slave", tmp_path)
    assert rc == 2 and f"{tmp_path}: is a directory" in _one_line_error(err)


def test_imu_method_with_too_few_shared_epochs_names_both_files(loaded):
    from aligner.estimators.imu_to_imu import estimate_imu

    master, slave = loaded
    late = ImuData(slave.t_s + 9.95, slave.f_b_mps2, slave.w_ib_b_radps, source="late.csv")
    with pytest.raises(InputError) as ei:
        estimate_imu(master, late)
    # the record's conditioning (too short a stretch inside the master's span) or the imu
    # method's own overlap check may refuse it: either names both files
    assert {ei.value.path, ei.value.other_path} == {master.source, "late.csv"}


def test_simulate_warns_before_an_implausible_run():
    from aligner.sim.trajectory import build_trajectory

    with pytest.warns(PlausibilityWarning, match=r"7\.25 km/s"):
        build_trajectory("S1", duration_s=3600)


@pytest.mark.parametrize("mu", [[1.3e154, 0, 0], [4.0, 0, 0], [np.nan, 0, 0]])
def test_mounting_dcm_refuses_what_is_no_misalignment(mu):
    with pytest.raises(ValueError, match="mounting misalignment"):
        mounting_dcm(mu)
    np.testing.assert_allclose(mounting_dcm([0, 0, 1e-3]) @ mounting_dcm([0, 0, -1e-3]), np.eye(3), atol=1e-15)


def _qdr_flight(tmp_path, n_gt=30, gyr_x=None):
    d = tmp_path / "flight"
    d.mkdir(parents=True)
    t = np.arange(n_gt) * 0.1
    gt = ["time,compass_heading(degrees),pitch(degrees),roll(degrees),North,East,Down"]
    gt += [f"{float(x)!r},10,1,2,{0.5 * float(x)!r},0,0" for x in t]
    (d / "GT.csv").write_text("\n".join(gt) + "\n")
    ti = np.arange(int(n_gt * 12)) / 120.0
    for k in (1, 2, 3, 4):
        rows = ["time,Euler_X,Euler_Y,Euler_Z,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z"]
        rows += [f"{float(x)!r},0,0,0,0,0,9.8,0.1,0,0" for x in ti]
        if gyr_x is not None and k == 2:
            rows[40] = rows[40].replace(",0.1,", f",{gyr_x},")
        (d / f"IMU_{k}.csv").write_text("\n".join(rows) + "\n")
    return d


def test_qdr_short_ground_truth_and_absurd_gyro(tmp_path):
    from aligner.io.qdr import load_flight

    with pytest.raises(InputError, match="needs at least 11") as ei:
        load_flight(_qdr_flight(tmp_path / "a", n_gt=2))
    assert ei.value.path.endswith("GT.csv") and ei.value.column == "time"
    with pytest.raises(InputError) as ei:
        load_flight(_qdr_flight(tmp_path / "b", gyr_x="1e300"))
    assert ei.value.path.endswith("IMU_2.csv") and ei.value.column == "Gyr_X" and ei.value.line == 41
    load_flight(_qdr_flight(tmp_path / "c"))  # the clean one loads


def test_messages_show_plain_numbers():
    from aligner.cli.failures import message

    assert message(ValueError(f"got {[np.float64('nan'), np.float64(2.5)]!r}")) == "got [nan, 2.5]"
    assert message(FileNotFoundError(2, "No such file or directory", "x.csv")) == "x.csv: No such file or directory"


def test_plot_folder_with_figures_needs_force(rec, tmp_path, capsys):
    figs = tmp_path / "figs"
    figs.mkdir()
    (figs / "old.png").write_bytes(b"png")
    base = ["--master", rec / "master.csv", "--slave", rec / "slave.csv", "--method", "differential"]
    rc, _, err = _estimate(capsys, *base, "--plot", figs)
    assert rc == 2 and "already holds old.png" in err and "--force" in err


def test_atomic_file_keeps_the_old_file_when_writing_fails(tmp_path):
    from aligner.io.output import atomic_file

    p = tmp_path / "series.csv"
    p.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_file(p) as fh:
        fh.write("half of the new")
        raise RuntimeError("the writer fails half-way")
    assert p.read_text() == "old\n" and sorted(x.name for x in tmp_path.iterdir()) == ["series.csv"]
    with atomic_file(p) as fh:
        fh.write("new\n")
    assert p.read_text() == "new\n" and sorted(x.name for x in tmp_path.iterdir()) == ["series.csv"]
    assert (p.stat().st_mode & 0o777) == (0o666 & ~_umask())  # as a plain open() would create it


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


@pytest.mark.parametrize("column, scenario", [
    ("roll_deg", "S3"),                                                   # wing rock, roll 20 deg
    ("pitch_deg", [{"kind": "climb", "duration_s": 20.0, "dh_m": 300.0}]),  # pitch up to ~25 deg
])
def test_radians_under_roll_or_pitch_deg_are_refused(column, scenario):
    """The master's attitude holding radians under a `_deg` name (57 times too small once
    read) no longer explains the direction of gravity the slave feels."""
    from aligner.sim.simulator import simulate

    # industrial grade: RMS angle 0.1 to 0.16 deg clean, 14 to 20 deg with the radians;
    # consumer biases (80 mg) tilt gravity by up to 9 deg RMS in the climb, where the
    # check only warns (the scaled fit is not twice better)
    sim = simulate(scenario, heading_deg=30, grade="industrial", duration_s=20, seed=2)
    n = sim.master.nav
    j = 0 if column == "roll_deg" else 1
    assert np.max(np.abs(n.rpy_rad[:, j])) > np.radians(15)  # the motion has the angle to see
    rpy = n.rpy_rad.copy()
    rpy[:, j] = np.radians(rpy[:, j])
    bad = MasterData(nav=NavSolution(n.t_s, rpy, n.v_ned_mps, n.lat_rad, n.lon_rad, n.h_m))
    with pytest.raises(InputError) as ei:
        run_checked("differential", lambda *a, **k: None, bad, sim.slave, {})
    assert ei.value.column == column and "seem to hold radians" in str(ei.value)
    run_checked("differential", lambda *a, **k: None, sim.master, sim.slave, {})  # the clean one passes


def test_unwritable_folder_is_refused_before_the_work(tmp_path, monkeypatch):
    """A read-only file system (or no permission): os.access says so before any work.
    Simulated, since the tests may run as root, for whom every folder is writable."""
    from aligner.io import output

    real = os.access
    monkeypatch.setattr(output.os, "access", lambda p, mode: False if Path(p) == tmp_path else real(p, mode))
    with pytest.raises(output.OutputError, match="cannot write in the folder .*read-only file system"):
        output.check_file(tmp_path / "r.json")
    with pytest.raises(output.OutputError, match="cannot write in the folder"):
        output.check_dir(tmp_path / "new" / "figs")


def test_log_folder_that_cannot_be_written_is_said(tmp_path, monkeypatch):
    from aligner.cli.failures import write_log

    monkeypatch.setenv("ALIGNER_LOG_DIR", str(tmp_path / "missing"))
    assert write_log(RuntimeError("x"), ["estimate"]).startswith("<no log: cannot write in")
