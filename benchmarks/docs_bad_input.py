"""The bad-input case table: what each interface answers to each bad input.

    python3 -m benchmarks.docs_bad_input [--write docs/bad-input.md]

Builds every case from one simulated record (S1, heading 45 deg, seed 1, 10 s at
100 Hz; two cases need a turning master: S3, industrial grade, 20 s) or from a copy of a
real log in ../shared/data mutated byte by byte (the cases of column maps, run
configurations, ULog, ROS bags, DataFlash and outputs are in
benchmarks/bad_input_surfaces.py) in a scratch folder, runs it through its interface
(`aligner estimate`, `aligner simulate`, the C example program aligner_stream, or the
Python API) and prints the counts per surface and outcome, computed from the case list,
then the table: case, surface, interface, exit code (or the exception for the Python
API), and the message on stderr (file names relative to the scratch folder, real logs
relative to ../shared/data). --write also writes it as the Markdown page. A few
minutes, most of it the open-loop 10-hour record and the real logs.
"""
from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from aligner.cli.main import main as cli
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.io import csv_files as io
from aligner.io import csv_writers
from benchmarks.bad_input_surfaces import CASES, SURFACES, M, S, est, lines, put, run_cli
from benchmarks.bad_input_surfaces import case as surface_case
from benchmarks.harness import REPO as ROOT
from benchmarks.harness import made_at, tests_module

stream_helpers = tests_module("stream_helpers")   # the C example's build and run, as the tests use them


def case(name: str, interface: str, surface: str | None = None):
    """Register a case of this module; its surface from its interface unless given."""
    return surface_case(name, interface, surface or {
        "aligner estimate": "CSV files", "aligner simulate": "simulate", "aligner_stream": "C stream reader",
        "aligner.online.Kalman": "online API"}.get(interface, "Python API"))


def run_stream(master, slave) -> tuple[str, str]:
    proc = stream_helpers.stream(EXE, master, slave)
    return str(proc.returncode), " / ".join(ln for ln in proc.stderr.splitlines() if ln.strip())


def run_api(fn) -> tuple[str, str]:
    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            fn()
    except Exception as exc:  # the table shows what the API raises
        return f"raises {type(exc).__name__}", str(exc)
    return "returns", " / ".join(f"{type(x.message).__name__}: {x.message}" for x in w)


def set_field(rows, col, row, value):
    rows = list(rows)
    j = rows[0].split(",").index(col)
    f = rows[row].split(",")
    f[j] = value
    rows[row] = ",".join(f)
    return rows


EST = ["estimate", "--method", "differential"]


def scaled_time(name, scale, which="both"):
    m, s = io.load_master(M), io.load_imu(S)
    n = m.nav
    nav = NavSolution(n.t_s * scale, n.rpy_rad, n.v_ned_mps, n.lat_rad, n.lon_rad, n.h_m)
    os.makedirs(name, exist_ok=True)
    csv_writers.write_master_csv(f"{name}/master.csv", MasterData(nav=nav, imu=ImuData(
        m.imu.t_s * scale, m.imu.f_b_mps2, m.imu.w_ib_b_radps)))
    csv_writers.write_imu_csv(f"{name}/slave.csv", ImuData(s.t_s * scale, s.f_b_mps2, s.w_ib_b_radps))
    return f"{name}/master.csv", f"{name}/slave.csv"


def slave_with(name, f=None, w=None):
    s = io.load_imu(S)
    csv_writers.write_imu_csv(name, ImuData(s.t_s, s.f_b_mps2 if f is None else f(s.f_b_mps2),
                                   s.w_ib_b_radps if w is None else w(s.w_ib_b_radps)))
    return name


# --- aligner estimate -----------------------------------------------------------------------
@case("clean record", "aligner estimate")
def _():
    return est()


@case("a second fx_mps2 column (of zeros)", "aligner estimate")
def _():
    r = lines(S)
    return est(M, put("dup.csv", [r[0] + ",fx_mps2"] + [x + ",0" for x in r[1:]]))


@case("semicolon delimiter", "aligner estimate")
def _():
    return est(M, put("semi.csv", [x.replace(",", ";") for x in lines(S)]))


@case("tab delimiter", "aligner estimate")
def _():
    return est(M, put("tab.csv", [x.replace(",", "\t") for x in lines(S)]))


@case("'#' comment before the header", "aligner estimate")
def _():
    return est(M, put("hash.csv", ["# bench run 3"] + lines(S)))


@case("'#' comment line inside the data", "aligner estimate")
def _():
    r = lines(S)
    return est(M, put("hash2.csv", r[:100] + ["# pause"] + r[100:]))


@case("a trailing comma on every line", "aligner estimate")
def _():
    return est(M, put("trail.csv", [x + "," for x in lines(S)]))


@case("a text status column and an empty column", "aligner estimate")
def _():
    r = lines(S)
    return est(M, put("status.csv", [r[0] + ",status,note"] + [x + ",OK," for x in r[1:]]))


@case("UTF-8 byte-order mark", "aligner estimate")
def _():
    return est(M, put("bom.csv", lines(S), prefix=b"\xef\xbb\xbf"))


@case("blank line inside the data", "aligner estimate")
def _():
    r = lines(S)
    return est(M, put("blank.csv", r[:50] + [""] + r[50:]))


@case("hex number 0x1p-3", "aligner estimate")
def _():
    return est(M, put("hex.csv", set_field(lines(S), "fx_mps2", 60, "0x1p-3")))


@case("NaN value", "aligner estimate")
def _():
    return est(M, put("nan.csv", set_field(lines(S), "wy_radps", 70, "nan")))


@case("a 2-s gap in both files (no error: split into segments)", "aligner estimate")
def _():
    m, s = lines(M), lines(S)
    return est(put("gap_m.csv", m[:300] + m[500:]), put("gap_s.csv", s[:300] + s[500:]))


@case("a time stamp repeated", "aligner estimate")
def _():
    r = lines(S)
    return est(M, put("dup_t.csv", set_field(r, "t_s", 301, r[300].split(",")[0])))


@case("time going back one step", "aligner estimate")
def _():
    r = lines(S)
    return est(M, put("back_t.csv", set_field(r, "t_s", 301, r[299].split(",")[0])))


@case("vn = 1e300 on one line (windowed)", "aligner estimate")
def _():
    return est(put("vn.csv", set_field(lines(M), "vn_mps", 300, "1e300")), S, method="windowed")


@case("h = 1e300 on one line (differential)", "aligner estimate")
def _():
    return est(put("h.csv", set_field(lines(M), "h_m", 300, "1e300")), S)


@case("radians under yaw_deg", "aligner estimate")
def _():
    return est(put("yawdeg.csv", [lines(M)[0].replace("yaw_rad", "yaw_deg")] + lines(M)[1:]), S)


@case("deg/s under _radps, straight flight (windowed)", "aligner estimate")
def _():
    return est(M, slave_with("dps.csv", w=np.degrees), method="windowed")


def s3():
    if not Path("S3/master.csv").exists():
        cli(["simulate", "--scenario", "S3", "--grade", "industrial", "--heading-deg", "30", "--seed", "2",
             "--duration-s", "20", "--out", "S3", "--quiet"])
    return "S3/master.csv", "S3/slave.csv"


@case("radians under roll_deg (S3 wing rock, industrial grade)", "aligner estimate")
def _():
    m, s = s3()
    return est(put("rolldeg.csv", [lines(m)[0].replace("roll_rad", "roll_deg")] + lines(m)[1:]), s)


@case("deg/s under _radps (S3 wing rock, industrial grade)", "aligner estimate")
def _():
    m, s = s3()
    sl = io.load_imu(s)
    csv_writers.write_imu_csv("s3dps.csv", ImuData(sl.t_s, sl.f_b_mps2, np.degrees(sl.w_ib_b_radps)))
    return est(m, "s3dps.csv")


@case("velocity in knots under vn_mps, ve_mps, vd_mps", "aligner estimate")
def _():
    m = io.load_master(M)
    n = m.nav
    csv_writers.write_master_csv("knots.csv", MasterData(nav=NavSolution(
        n.t_s, n.rpy_rad, n.v_ned_mps / 0.514444, n.lat_rad, n.lon_rad, n.h_m), imu=m.imu))
    return est("knots.csv", S)


@case("height in ft under h_m (a 100-m climb, consumer grade)", "aligner estimate")
def _():
    from aligner.sim.simulator import simulate

    sim = simulate([{"kind": "cruise", "duration_s": 3}, {"kind": "climb", "duration_s": 12, "dh_m": 100},
                    {"kind": "cruise", "duration_s": 3}], heading_deg=30, grade="consumer", duration_s=18, seed=2)
    n = sim.master.nav
    csv_writers.write_master_csv("ft.csv", MasterData(nav=NavSolution(
        n.t_s, n.rpy_rad, n.v_ned_mps, n.lat_rad, n.lon_rad, n.h_m / 0.3048), imu=sim.master.imu))
    csv_writers.write_imu_csv("climb_slave.csv", sim.slave)
    return est("ft.csv", "climb_slave.csv")


@case("slave x axis flipped, accelerometer and gyro (S3 wing rock, industrial grade)", "aligner estimate")
def _():
    m, s = s3()
    sl = io.load_imu(s)
    flip = np.array([-1.0, 1.0, 1.0])
    csv_writers.write_imu_csv("xflip.csv", ImuData(sl.t_s, sl.f_b_mps2 * flip, sl.w_ib_b_radps * flip))
    return est(m, "xflip.csv")


@case("fy alone in g under fy_mps2 (S3 wing rock, industrial grade)", "aligner estimate")
def _():
    m, s = s3()
    sl = io.load_imu(s)
    csv_writers.write_imu_csv("fyg.csv", ImuData(sl.t_s, sl.f_b_mps2 / np.array([1.0, 9.80665, 1.0]),
                                                 sl.w_ib_b_radps))
    return est(m, "fyg.csv")


@case("fx in mg under fx_mps2", "aligner estimate")
def _():
    return est(M, slave_with("mg.csv", f=lambda f: f * np.array([1000 / 9.80665, 1, 1])))


@case("specific force in g under _mps2", "aligner estimate")
def _():
    return est(M, slave_with("g.csv", f=lambda f: f / 9.80665))


@case("times in ms", "aligner estimate")
def _():
    return est(*scaled_time("ms", 1000.0))


@case("times x 1e-9 (imu method)", "aligner estimate")
def _():
    return est(*scaled_time("ns", 1e-9), method="imu")


@case("time step 1e4 s", "aligner estimate")
def _():
    return est(*scaled_time("big", 1e6))


@case("time steps of 1e-302 s", "aligner estimate")
def _():
    return est(*scaled_time("tiny", 1e-300))


@case("latitude 90 deg from line 6 on", "aligner estimate")
def _():
    r = lines(M)
    for k in range(5, len(r)):
        r = set_field(r, "lat_rad", k, repr(np.pi / 2))
    return est(put("pole.csv", r), S)


@case("--slave given a directory", "aligner estimate")
def _():
    return est(M, "B")


@case("--out a directory", "aligner estimate", "outputs")
def _():
    return est(M, S, "--out", "B")


@case("--out inside a file (afile/r.json)", "aligner estimate", "outputs")
def _():
    return est(M, S, "--out", "B/slave.csv/r.json")


@case("--series in a missing folder (with --out)", "aligner estimate", "outputs")
def _():
    rc, msg = est(M, S, "--out", "r_series.json", "--series", "nodir/s.csv")
    return rc, msg + f" (r_series.json written: {Path('r_series.json').exists()})"


@case("--out an existing file, no --force", "aligner estimate", "outputs")
def _():
    Path("exists.json").write_text("{}")
    return est(M, S, "--out", "exists.json")


@case("--out /dev/full (disk full)", "aligner estimate", "outputs")
def _():
    return est(M, S, "--out", "/dev/full")


@case("file-size limit while the series is written", "aligner estimate", "outputs")
def _():
    import resource

    proc = subprocess.run([sys.executable, "-m", "aligner.cli.main", *EST, "--master", M, "--slave", S,
                           "--series", "big_series.csv", "--quiet"],    # --quiet: no progress bar (a loaded machine's)
                          capture_output=True, text=True,
                          preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000)))
    return str(proc.returncode), proc.stderr.strip() + f" (big_series.csv left: {Path('big_series.csv').exists()})"


@case("`aligner estimate ... --json | head -c 10`", "aligner estimate", "outputs")
def _():
    proc = subprocess.run(f"set -o pipefail; {sys.executable} -m aligner.cli.main estimate --method differential "
                          f"--master {M} --slave {S} --quiet --json | head -c 10 > /dev/null", shell=True,
                          capture_output=True, text=True, executable="/bin/bash")
    return str(proc.returncode), proc.stderr.strip()


@case("an unknown method", "aligner estimate")
def _():
    return est(M, S, method="magic")


@case("a bug inside a method (simulated: raises KeyError)", "aligner estimate")
def _():
    E = importlib.import_module("aligner.estimators.estimate")

    def broken(master, slave, **settings):
        raise KeyError("a bug")

    E.METHODS["broken"] = broken
    os.environ["ALIGNER_LOG_DIR"] = os.getcwd()
    try:
        rc, msg = est(M, S, method="broken")
    finally:
        del E.METHODS["broken"]
        del os.environ["ALIGNER_LOG_DIR"]
    head, _, tail = msg.partition("traceback in ")
    return rc, head + "traceback in " + Path(tail.split(";")[0]).name.split("-")[0] + "-<time>-<id>.log;" \
        + tail.split(";", 1)[1]


@case("open loop, 10 h at 1 Hz, S2 (differential)", "aligner estimate")
def _():
    cli(["simulate", "--scenario", "S2", "--duration-s", "36000", "--rate-hz", "1", "--seed", "1",
         "--out", "L", "--quiet"])
    # one segment of the whole record: the default segments restart the INS from the master
    return est("L/master.csv", "L/slave.csv", "--set", "segment_s=40000", "--quiet")


@case("open loop, 10 h at 1 Hz, S2 (windowed)", "aligner estimate")
def _():
    return est("L/master.csv", "L/slave.csv", "--set", "segment_s=40000", "--quiet", method="windowed")


# --- aligner simulate -----------------------------------------------------------------------
@case("S1 for 3600 s (at 1 Hz here)", "aligner simulate")
def _():
    return run_cli("simulate", "--scenario", "S1", "--duration-s", "3600", "--rate-hz", "1", "--out", "long",
                   "--quiet")


@case("--out holding a previous run, no --force", "aligner simulate")
def _():
    return run_cli("simulate", "--out", "B", "--quiet")


# --- aligner_stream -------------------------------------------------------------------------
def nav_only():
    if not Path("Bn/master.csv").exists():
        os.makedirs("Bn", exist_ok=True)
        csv_writers.write_master_csv("Bn/master.csv", MasterData(nav=io.load_master(M).nav))
    return "Bn/master.csv"


@case("clean record", "aligner_stream")
def _():
    return run_stream(nav_only(), S)


@case("UTF-8 byte-order mark", "aligner_stream")
def _():
    return run_stream(nav_only(), put("bom.csv", lines(S), prefix=b"\xef\xbb\xbf"))


@case("a 2-s gap in both files", "aligner_stream")
def _():
    m, s = lines(nav_only()), lines(S)
    return run_stream(put("gap_mn.csv", m[:300] + m[500:]), put("gap_s.csv", s[:300] + s[500:]))


@case("blank line inside the data", "aligner_stream")
def _():
    r = lines(S)
    return run_stream(nav_only(), put("blank.csv", r[:50] + [""] + r[50:]))


@case("hex number 0x1p-3", "aligner_stream")
def _():
    return run_stream(nav_only(), put("hex.csv", set_field(lines(S), "fx_mps2", 60, "0x1p-3")))


@case("9000-character lines, a bad field on line 301", "aligner_stream")
def _():
    r = lines(S)
    r = [r[0] + ",pad"] + [x + "," + " " * 9000 for x in r[1:]]
    r[300] = r[300].replace(",", ",x", 1)
    return run_stream(nav_only(), put("long.csv", r))


@case("a second fx_mps2 column", "aligner_stream")
def _():
    r = lines(S)
    return run_stream(nav_only(), put("dup.csv", [r[0] + ",fx_mps2"] + [x + ",0" for x in r[1:]]))


@case("a trailing comma on every line", "aligner_stream")
def _():
    return run_stream(nav_only(), put("trail.csv", [x + "," for x in lines(S)]))


@case("time steps of 1e-302 s", "aligner_stream")
def _():
    def tiny(src, name):
        r = lines(src)
        out = [r[0]]
        for x in r[1:]:
            f = x.split(",")
            f[0] = repr(float(f[0]) * 1e-300)
            out.append(",".join(f))
        return put(name, out)

    return run_stream(tiny(nav_only(), "tiny_m.csv"), tiny(S, "tiny_s.csv"))


@case("missing file", "aligner_stream")
def _():
    return run_stream(nav_only(), "nope.csv")


# --- Python API -----------------------------------------------------------------------------
def qdr_flight(name, n_gt=30, gyr_x=None):
    d = Path(name)
    d.mkdir(exist_ok=True)
    t = np.arange(n_gt) * 0.1
    put(f"{name}/GT.csv", ["time,compass_heading(degrees),pitch(degrees),roll(degrees),North,East,Down"]
        + [f"{float(x)!r},10,1,2,{0.5 * float(x)!r},0,0" for x in t])
    ti = np.arange(n_gt * 12) / 120.0
    for k in (1, 2, 3, 4):
        rows = ["time,Euler_X,Euler_Y,Euler_Z,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z"]
        rows += [f"{float(x)!r},0,0,0,0,0,9.8,0.1,0,0" for x in ti]
        if gyr_x is not None and k == 2:
            rows[40] = rows[40].replace(",0.1,", f",{gyr_x},")
        put(f"{name}/IMU_{k}.csv", rows)
    return name


@case("QDR flight with a 2-line GT.csv", "aligner.io.qdr.load_flight")
def _():
    from aligner.io.qdr import load_flight

    return run_api(lambda: load_flight(qdr_flight("q2", n_gt=2)))


@case("QDR flight with Gyr_X = 1e300 on one line", "aligner.io.qdr.load_flight")
def _():
    from aligner.io.qdr import load_flight

    return run_api(lambda: load_flight(qdr_flight("q300", gyr_x="1e300")))


@case("mounting misalignment of 1.3e154 rad", "aligner.core.rotations.mounting_dcm")
def _():
    from aligner.core.rotations import mounting_dcm

    return run_api(lambda: mounting_dcm([1.3e154, 0, 0]))


# --- the online API -------------------------------------------------------------------------
ONLINE_AT = 150          # the epoch whose sample is corrupted


def run_online(stream: str, mutate=None, drop=None) -> tuple[str, str]:
    """Feed B's record to aligner.online.Kalman (C backend when it builds), sample by sample;
    at epoch ONLINE_AT the `stream` sample is changed by mutate(args) (its refusal is
    caught, as a live caller would log it, and the feed goes on). drop: epochs left out.
    Returns what the refused push raised (or "returns") and, after finish(), how many
    later samples were taken and the final estimate's error against the truth in sigma."""
    import json

    from aligner import online
    from aligner.core.settings import KalmanSettings

    master, slave = io.load_master("B/master.csv"), io.load_imu("B/slave.csv")
    truth = json.loads(Path("B/truth.json").read_text())
    nav = master.nav
    est = online.Kalman({"grade": "paper", "passes": 1, **KalmanSettings.MEASUREMENT_NOISE_FALLBACK}, rate_hz=100.0)
    said, taken = "returns", 0
    for k in range(len(slave.t_s)):
        if drop is not None and k in drop:
            continue
        m = [nav.t_s[k], np.array(nav.rpy_rad[k]), np.array(nav.v_ned_mps[k]), nav.lat_rad[k], nav.lon_rad[k],
             nav.h_m[k]]
        sv = [slave.t_s[k], np.array(slave.f_b_mps2[k]), np.array(slave.w_ib_b_radps[k])]
        for which, args, push in (("master", m, est.push_master), ("slave", sv, est.push_slave)):
            if k == ONLINE_AT and which == stream and mutate is not None:
                mutate(args)
                try:
                    push(*args)
                except ValueError as exc:
                    said = f"raises {type(exc).__name__}: {exc}"
                continue
            push(*args)
        taken += k > ONLINE_AT
    e = est.finish()
    err = np.r_[e.bias_acc_mps2 - truth["bias_acc_mps2"], e.bias_gyro_radps - truth["bias_gyro_radps"]]
    sig = np.r_[e.sigma_bias_acc_mps2, e.sigma_bias_gyro_radps]
    rc, _, msg = said.partition(": ")
    tail = (f"then {taken} later pairs taken; final error/sigma {np.array2string(err / sig, precision=2)}"
            + (f"; restarted at the gaps {[(round(a, 3), round(b, 3)) for a, b in est.gaps]}" if est.gaps else ""))
    return rc, (msg + " / " if msg else "") + tail


def _setter(i, j=None, value=None):
    def mutate(args):
        if j is None:
            args[i] = value
        else:
            args[i][j] = value
    return mutate


for _name, _stream, _mut in (("slave stamp +inf", "slave", _setter(0, value=float("inf"))),
                             ("slave stamp 1e9", "slave", _setter(0, value=1e9)),
                             ("master stamp NaN", "master", _setter(0, value=float("nan"))),
                             ("master roll 100 rad", "master", _setter(1, 0, 100.0)),
                             ("slave |f| = 1e6 m/s^2", "slave", _setter(1, 2, 1e6)),
                             ("slave w = 1e300 rad/s", "slave", _setter(2, 1, 1e300)),
                             ("master at a pole", "master", _setter(3, value=float(np.pi / 2)))):
    case(f"online: {_name} at epoch {ONLINE_AT}", "aligner.online.Kalman")(
        lambda _s=_stream, _m=_mut: run_online(_s, _m))
case("online: a 0.5-s gap in both streams", "aligner.online.Kalman")(
    lambda: run_online("slave", drop=set(range(600, 650))))


# --- the table ------------------------------------------------------------------------------
OUTCOMES = ("refused (exit 2, or the API raises)", "accepted with a warning", "accepted", "internal error (exit 1)")


def outcome(rc: str, msg: str) -> str:
    """The class of a case's answer: refused, accepted with a warning, accepted, or an
    internal error (a traceback log; the table's one such case is a simulated bug)."""
    if rc == "2" or rc.startswith("raises"):
        return OUTCOMES[0]
    if rc == "1":
        return OUTCOMES[3]
    if rc not in ("0", "returns"):
        raise ValueError(f"exit {rc}: neither 0, 1 nor 2")
    return OUTCOMES[1] if "warning" in msg.lower() else OUTCOMES[2]


def summary(results) -> str:
    """The counts of cases per surface and outcome, from the case list just run."""
    counts = {s: dict.fromkeys(OUTCOMES, 0) for s in SURFACES}
    for (_, _, surface, _), (rc, msg) in results:
        counts[surface][outcome(rc, msg)] += 1
    rows = ["| surface | cases | " + " | ".join(OUTCOMES) + " |", "|---|" + "---:|" * (len(OUTCOMES) + 1)]
    for surface, c in counts.items():
        if any(c.values()):
            rows.append(f"| {surface} | {sum(c.values())} | " + " | ".join(str(c[o]) for o in OUTCOMES) + " |")
    total = {o: sum(c[o] for c in counts.values()) for o in OUTCOMES}
    rows.append(f"| **all** | **{sum(total.values())}** | " + " | ".join(f"**{total[o]}**" for o in OUTCOMES) + " |")
    return "\n".join(rows)


def table() -> str:
    """The summary, then every case grouped by surface (in SURFACES order)."""
    order = sorted(CASES, key=lambda c: SURFACES.index(c[2]))
    results = [(c, c[3]()) for c in order]
    rows = ["| case | surface | interface | exit | message on stderr |", "|---|---|---|---|---|"]
    for (name, interface, surface, _), (rc, msg) in results:
        # one table row: a message of several lines (a subprocess's stderr) joined as run_cli joins
        msg = " / ".join(ln for ln in msg.splitlines() if ln.strip()).replace("|", "\\|") if msg else "(none)"
        shown = name.replace("|", "\\|")
        rows.append(f"| {shown} | {surface} | `{interface}` | {rc} | {msg} |")
    return "## Counts\n\n" + summary(results) + "\n\n## Every case\n\n" + "\n".join(rows)


HEAD = """# Bad input: what each interface answers

Every case below is built from one simulated record (`aligner simulate --scenario S1
--heading-deg 45 --seed 1 --duration-s 10 --out B`; the two S3 cases from `aligner
simulate --scenario S3 --grade industrial --heading-deg 30 --seed 2 --duration-s 20`),
or from a copy of a real log of `../shared/data` (`ulog/sample_px4_events.ulg`,
`ardupilot/copter_loiter_2imu_ekf2.bin`) with chosen fields of chosen samples
overwritten or chosen messages left out, every other byte as it was
(`tests/log_mutations.py`), and run through its interface as a user runs it; the counts
and the table are written by

    python3 -m benchmarks.docs_bad_input --write docs/bad-input.md

The counts are computed from the cases as they ran: "refused" is exit 2 (or, for the
Python and online API, an exception), "accepted with a warning" exit 0 with a message
that says "warning", "accepted" exit 0 with notes only or none.

Exit codes of `aligner` and `aligner_stream`: 0 done; 2 bad input, a setting or an output
that cannot be written (one message naming the file, column and line, or the setting);
1 an internal error (one line, and the path of a log file holding the traceback). A
warning ("warning: ...") does not stop the run. Outputs are checked before any work,
written atomically (a temporary file in the same folder, then a rename) and overwritten
only with `--force`.

The plausibility checks (`aligner/records/plausibility.py`) refuse unit mistakes that pass the
per-column ranges: a median time step outside 1e-5 .. 1 s, master positions that do not
move as its velocities say (a time unit; velocities in knots, km/h or ft/s once the
master travels 100 m), a height that changes 3.28 times what the vertical velocity says
(feet, once it climbs 30 m), a median specific force far from 1 g, one accelerometer
axis in g, a slave axis whose specific force or rate is the master's negated (a flipped
axis, where that axis's force or rate varies enough to tell), slave gyro rates a factor
180/pi or 1000 from the master's attitude rates (only when the master turns), a roll or
pitch that explains the gravity the slave feels only after x 180/pi, x pi/180 or x 1e-3,
a yaw that fits the track over ground only after x 180/pi. A straight, level
record shows no rate variation, so deg/s under `_radps` there is seen only by the
windowed fit's chi-square (a warning); a level record shows no climb, so a height in
feet there is not seen.

The readers refuse what they would otherwise read wrongly: a column map's axis that is
not one of x, y, z with at most one sign, a mirror mapping (determinant -1), one column
for two quantities, an unknown or misspelt key in any of its tables (with the near
names), a `time.zero` that is no finite number; a configuration value of the wrong kind
(`out = 5`); a ULog file whose stamps span more than a day or do not fit its clock, a
non-finite velocity or position inside the stretch its flags mark valid, a missing
`ref_lat` with a valid horizontal reference, a quaternion that is not of unit norm
(a cut-off ULog file is read to its last whole message and said so, in a warning and
the result's `extra.ulog.file_warnings`); a bag whose header stamps go back, one topic
given as two, a topic the bag lacks, an `--origin` that is no place, an orientation that
is not of unit norm; a DataFlash log whose time stamps go back, that lacks a message the
run needs (ATT, an IMU instance) or is too short for one stretch, and an option that
does not apply to it (`--imu-samples`: its samples are single readings). A position in
a binary log is its sample's index from 0, as pyulog, pymavlink and rosbags index a
topic's messages, with the sample's time where the check has it. A gap in a log's IMU
is no error: the record is split there and the gap listed in the result's `gaps`. An
output that names a folder (`--out DIR/`) or an input of the run is refused, `--force`
or not.

"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", help="also write the Markdown page here")
    args = ap.parse_args(argv)
    out = Path(args.write).resolve() if args.write else None
    global EXE
    stamp = made_at("python3 -m benchmarks.docs_bad_input --write docs/bad-input.md")  # the code that runs
    with tempfile.TemporaryDirectory(prefix="aligner-bad-") as tmp:
        os.chdir(tmp)
        EXE = stream_helpers.build(Path(tmp) / "cbuild")
        if EXE is None:
            CASES[:] = [c for c in CASES if c[1] != "aligner_stream"]
        cli(["simulate", "--scenario", "S1", "--heading-deg", "45", "--seed", "1", "--duration-s", "10",
             "--out", "B", "--quiet"])
        text = table()
        os.chdir(ROOT)
    print(text)
    if out is not None:
        out.write_text(HEAD + stamp + " Expensive (a few minutes), so no test re-makes it.\n\n" + text + "\n",
                       encoding="utf-8")
        print(f"wrote {out}", file=sys.stderr)
    return 0


EXE = None

if __name__ == "__main__":
    sys.exit(main())
