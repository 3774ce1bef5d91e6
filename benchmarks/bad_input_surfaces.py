"""The bad-input cases of the readers beyond plain CSV (column maps, run configurations,
ULog, ROS bags, DataFlash) and of the outputs, for benchmarks/docs_bad_input.py; and the
case registry and command-line runner the two modules share.

Each case builds its input in the scratch folder (the current directory when the table
runs) from the simulated record B/ or from a copy of a real log in ../shared/data
mutated byte by byte (tests/log_mutations.py), and runs it through `aligner estimate` as
a user would. A case whose real log is absent is left out of the table.
"""
from __future__ import annotations

import contextlib
import io as sio
from pathlib import Path

import numpy as np

from aligner.cli.main import main as cli
from aligner.io import csv_files as io
from benchmarks.harness import REPO, tests_module

log_mutations = tests_module("log_mutations")

#: every case: (name, interface, surface, function returning (exit or what the API did, message))
CASES: list[tuple[str, str, str, object]] = []
#: the surfaces in the table's order (the summary's rows)
SURFACES = ("CSV files", "column maps", "run configurations", "ULog", "ROS bags", "DataFlash", "outputs",
            "simulate", "C stream reader", "Python API", "online API")

DATA = REPO.parent / "shared" / "data"
ULG = DATA / "ulog" / "sample_px4_events.ulg"       # SITL take-off, 31 s, a valid local position
LOITER = DATA / "ardupilot" / "copter_loiter_2imu_ekf2.bin"
XKF_SHORT = DATA / "ardupilot" / "copter_4.6_xkf_0.4s.bin"


def case(name: str, interface: str, surface: str, needs: Path | None = None):
    """Register a case; `needs`: a real log the case mutates (left out when absent)."""
    assert surface in SURFACES, surface

    def deco(fn):
        if needs is None or needs.exists():
            CASES.append((name, interface, surface, fn))
        return fn
    return deco


def run_cli(*argv) -> tuple[str, str]:
    if argv and argv[0] == "estimate" and "--quiet" not in argv:
        argv = (*argv, "--quiet")    # no progress bar: it shows only on a slow (loaded) machine
    err, out = sio.StringIO(), sio.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = cli([str(a) for a in argv])
    text = err.getvalue().replace(str(DATA) + "/", "")     # real logs named from the data folder
    return str(rc), " / ".join(ln for ln in text.splitlines() if ln.strip())


def lines(p) -> list[str]:
    return Path(p).read_text().split("\n")[:-1]


def put(name, rows, prefix=b"") -> str:
    Path(name).write_bytes(prefix + ("\n".join(rows) + "\n").encode())
    return name


M, S = "B/master.csv", "B/slave.csv"


def est(master=M, slave=S, *extra, method="differential"):
    return run_cli("estimate", "--master", master, "--slave", slave, "--method", method, *extra)


# --- column maps ----------------------------------------------------------------------------
MAP_TOML = """[slave]
time  = { column = "t_s" }
accel = { columns = { x = "fx_mps2", y = "fy_mps2", z = "fz_mps2" }, axes = { x = "x", y = "y", z = "z" } }
gyro  = { columns = { x = "wx_radps", y = "wy_radps", z = "wz_radps" } }
[master]
time     = { column = "t_s" }
attitude = { columns = { roll = "roll_rad", pitch = "pitch_rad", yaw = "yaw_rad" } }
velocity = { columns = { north = "vn_mps", east = "ve_mps", down = "vd_mps" } }
position = { columns = { lat = "lat_rad", lon = "lon_rad", h = "h_m" }, height_unit = "m" }
"""


def mapped(name, old, new):
    assert old in MAP_TOML, old
    put(name, MAP_TOML.replace(old, new, 1).splitlines())
    return est(M, S, "--column-map", name)


MAP = "aligner estimate --column-map"
for _name, _file, _old, _new in (
        ('axis x = "+-y"', "pm.toml", 'x = "x", y = "y"', 'x = "+-y", y = "x"'),
        ("a mirror (x = y, y = x, z = z)", "mirror.toml", 'x = "x", y = "y"', 'x = "y", y = "x"'),
        ('left-handed: one axis negated (x = "-x")', "lefthand.toml", 'x = "x", y = "y"', 'x = "-x", y = "y"'),
        ("two axes from one column", "twice.toml", 'y = "fy_mps2"', 'y = "fx_mps2"'),
        ("misspelt key heightunit", "hu.toml", "height_unit", "heightunit"),
        ("misspelt key axis (for axes)", "axis.toml", "axes = {", "axis = {"),
        ("an unknown key inside a table (gyro scale = 2)", "scale.toml",
         'gyro  = { columns', 'gyro  = { scale = 2, columns'),
        ("time.zero = inf", "zinf.toml", 'time     = { column = "t_s" }',
         'time     = { column = "t_s", origin = "epoch", zero = inf }'),
        ('a unit declared wrong: accel unit = "g" on m/s^2 data', "accg.toml",
         'accel = { columns', 'accel = { unit = "g", columns'),
        ('a unit declared wrong: velocity unit = "knots" on m/s data', "vkn.toml",
         'velocity = { columns', 'velocity = { unit = "knots", columns'),
        ('samples = "mean" (none of instant, mean-prev, mean-next)', "samples.toml",
         "[slave]\ntime", '[slave]\nsamples = "mean"\ntime'),
        ("velocity columns = 5 (no table)", "vcol5.toml",
         'velocity = { columns = { north = "vn_mps", east = "ve_mps", down = "vd_mps" } }', "velocity = { columns = 5 }"),
        ('a unit no one knows: gyro unit = "radian/min"', "radmin.toml",
         'gyro  = { columns', 'gyro  = { unit = "radian/min", columns')):
    case(f"column map: {_name}", MAP, "column maps")(lambda _f=_file, _o=_old, _n=_new: mapped(_f, _o, _n))


# --- run configurations ---------------------------------------------------------------------
def configured(name, rows, *extra):
    put(name, rows)
    return run_cli("estimate", "--config", name, "--master", M, "--slave", S, *extra)


CFG = "aligner estimate --config"
case("configuration file: out = 5", CFG, "run configurations")(lambda: configured("run5.toml", ["out = 5"]))
case("configuration file: an unknown key (mehtod)", CFG, "run configurations")(
    lambda: configured("mehtod.toml", ['mehtod = "kalman"']))
case("configuration file: [settings] passes = 2 with the differential method", CFG, "run configurations")(
    lambda: configured("passes.toml", ['method = "differential"', "[settings]", "passes = 2"]))
case("configuration file: [settings.kalman] a misspelt setting (pases)", CFG, "run configurations")(
    lambda: configured("pases.toml", ['method = "kalman"', "[settings.kalman]", "pases = 2"]))
case("configuration file: [settings] max_gap_s = -1", CFG, "run configurations")(
    lambda: configured("gapneg.toml", ['method = "differential"', "[settings]", "max_gap_s = -1"]))


# --- ULog: a copy of a real log, mutated ------------------------------------------------------
def ulog(name, topic, **how) -> str:
    log_mutations.ulog_mutate(ULG, name, topic, **how)
    return name


def ulog_start_us() -> int:
    from pyulog import ULog

    return int(ULog(str(ULG), message_name_filter_list=["sensor_combined"]).start_timestamp)


def run_log(path, *extra):
    return run_cli("estimate", "--log", path, *extra)


ULOG = "aligner estimate --log FILE.ulg"


@case("ULog: the real log as it is (sample_px4_events.ulg)", ULOG, "ULog", needs=ULG)
def _():
    return run_log(ULG)


@case("ULog: cut off at 60 % of its bytes", ULOG, "ULog", needs=ULG)
def _():
    data = ULG.read_bytes()
    Path("cut.ulg").write_bytes(data[: int(0.6 * len(data)) + 5])
    return run_log("cut.ulg")


@case("ULog: ref_lat NaN in every vehicle_local_position sample", ULOG, "ULog", needs=ULG)
def _():
    n = 400                                   # more samples than the 31-s log holds at 10 Hz
    return run_log(ulog("reflat.ulg", "vehicle_local_position", set={("ref_lat", k): np.nan for k in range(n)}))


@case("ULog: one NaN velocity (vehicle_local_position.vx, sample 150)", ULOG, "ULog", needs=ULG)
def _():
    return run_log(ulog("vx.ulg", "vehicle_local_position", set={("vx", 150): np.nan}))


@case("ULog: a 5-s gap in sensor_combined (12 to 17 s after the start)", ULOG, "ULog", needs=ULG)
def _():
    t0 = ulog_start_us()
    return run_log(ulog("gap5.ulg", "sensor_combined",
                        drop=lambda k, f: 12e6 <= f["timestamp"] - t0 < 17e6))


@case("ULog: the last sensor_combined stamp 2^63 us", ULOG, "ULog", needs=ULG)
def _():
    from pyulog import ULog

    n = len(ULog(str(ULG), message_name_filter_list=["sensor_combined"]).get_dataset("sensor_combined")
            .data["timestamp"])
    return run_log(ulog("t63.ulg", "sensor_combined", set={("timestamp", n - 1): 2**63}))


@case("ULog: one gyro sample NaN (sensor_combined.gyro_rad[2], sample 3000)", ULOG, "ULog", needs=ULG)
def _():
    return run_log(ulog("gnan.ulg", "sensor_combined", set={("gyro_rad[2]", 3000): np.nan}))


# --- ROS bags --------------------------------------------------------------------------------
BAG = "aligner estimate --log FILE.bag"


def bag(name="B.bag") -> str:
    from aligner.io.rosbag import write_bag

    if not Path(name).exists():
        write_bag(name, io.load_master(M), io.load_imu(S), origin=(40.0, 10.0, 100.0), fmt="ros1")
    return name


@case("ROS bag: the record as a bag (ROS 1)", BAG, "ROS bags")
def _():
    return run_log(bag(), "--slave-topic", "/slave/imu", "--master-odom", "/master/odom", "--origin", "40,10,100")


@case("ROS bag: slave header stamps that go back (messages 300 and 301 swapped)", BAG, "ROS bags")
def _():
    # recorded in order, stamped out of order: the bag's record times stay, the stamps swap
    t_ns = np.round(io.load_imu(S).t_s * 1e9).astype(np.int64)
    log_mutations.bag_restamp(bag(), "back.bag", "/slave/imu", {300: t_ns[301], 301: t_ns[300]})
    return run_log("back.bag", "--slave-topic", "/slave/imu", "--master-odom", "/master/odom", "--origin", "40,10,100")


@case("ROS bag: the same topic as slave and master", BAG, "ROS bags")
def _():
    return run_log(bag(), "--slave-topic", "/slave/imu", "--master-topic", "/slave/imu")


@case("ROS bag: a slave topic not in the bag (/imu)", BAG, "ROS bags")
def _():
    return run_log(bag(), "--slave-topic", "/imu", "--master-odom", "/master/odom", "--origin", "40,10,100")


@case("ROS bag: --origin 95,10,100 (no latitude)", BAG, "ROS bags")
def _():
    return run_log(bag(), "--slave-topic", "/slave/imu", "--master-odom", "/master/odom", "--origin", "95,10,100")


# --- DataFlash: a copy of a real log, mutated -------------------------------------------------
DF = "aligner estimate --log FILE.bin"


@case("DataFlash: the real log as it is (copter_loiter_2imu_ekf2.bin)", DF, "DataFlash", needs=LOITER)
def _():
    return run_log(LOITER)


@case("DataFlash: an IMU time stamp that goes back (IMU sample 500)", DF, "DataFlash", needs=LOITER)
def _():
    first = log_mutations.dataflash_values(LOITER, "IMU", "TimeUS")
    return run_log(log_mutations.dataflash_mutate(LOITER, "imuback.bin", "IMU",
                                                  set={("TimeUS", 500): first[498]}))


@case("DataFlash: an ATT time stamp that goes back (ATT sample 200)", DF, "DataFlash", needs=LOITER)
def _():
    first = log_mutations.dataflash_values(LOITER, "ATT", "TimeUS")
    return run_log(log_mutations.dataflash_mutate(LOITER, "attback.bin", "ATT",
                                                  set={("TimeUS", 200): first[190]}))


@case("DataFlash: no ATT message (all left out)", DF, "DataFlash", needs=LOITER)
def _():
    return run_log(log_mutations.dataflash_mutate(LOITER, "noatt.bin", "ATT", drop=lambda k, v: True))


@case("DataFlash: a NaN gyro sample (IMU2.GyrZ, sample 700)", DF, "DataFlash", needs=LOITER)
def _():
    return run_log(log_mutations.dataflash_mutate(LOITER, "gnan.bin", "IMU2", set={("GyrZ", 700): np.nan}),
                   "--slave-imu", "1")


@case("DataFlash: a 0.4-s log (copter_4.6_xkf_0.4s.bin)", DF, "DataFlash", needs=XKF_SHORT)
def _():
    return run_log(XKF_SHORT)


@case("DataFlash: --slave-imu 5 (the log has IMU 0 and 1)", DF, "DataFlash", needs=LOITER)
def _():
    return run_log(LOITER, "--slave-imu", "5")


@case("DataFlash: --imu-samples mean-prev", DF, "DataFlash", needs=LOITER)
def _():
    return run_log(LOITER, "--imu-samples", "mean-prev")


# --- outputs ---------------------------------------------------------------------------------
OUT = "aligner estimate"


@case("--out newdir/ (a folder that does not exist)", OUT, "outputs")
def _():
    rc, msg = est(M, S, "--out", "newdir/")
    return rc, msg + f" (newdir written: {Path('newdir').exists()})"


@case("--out the slave input, with --force", OUT, "outputs")
def _():
    Path("in_s.csv").write_bytes(Path(S).read_bytes())
    rc, msg = est(M, "in_s.csv", "--out", "in_s.csv", "--force")
    return rc, msg + f" (in_s.csv unchanged: {Path('in_s.csv').read_bytes() == Path(S).read_bytes()})"


@case("--series the master input, with --force", OUT, "outputs")
def _():
    Path("in_m.csv").write_bytes(Path(M).read_bytes())
    rc, msg = est("in_m.csv", S, "--out", "r_in.json", "--series", "in_m.csv", "--force")
    return rc, msg + f" (in_m.csv unchanged: {Path('in_m.csv').read_bytes() == Path(M).read_bytes()})"


@case("--out the log read, with --force", OUT, "outputs", needs=LOITER)
def _():
    Path("in.bin").write_bytes(LOITER.read_bytes())
    rc, msg = run_log("in.bin", "--out", "in.bin", "--force")
    return rc, msg + f" (in.bin unchanged: {Path('in.bin').read_bytes() == LOITER.read_bytes()})"
