"""aligner.io.csv_files: reading with validation; aligner.records.resample: resampling the master; aligner.io.csv_writers: writing bit-exact CSV."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import aligner
from aligner.core import columns as C
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.errors import InputError
from aligner.io import csv_files as io
from aligner.io import csv_writers
from aligner.records import resample

# --- test data ------------------------------------------------------------------------------
N = 50  # records in the small test files
DT = 0.01  # s, 100 Hz


def master_dict(n: int = N, dt: float = DT, imu: bool = True) -> dict:
    """A plausible master record: level flight at 35.7 N with gentle motion, SI units."""
    t = np.arange(n) * dt
    d = {
        C.TIME: t,
        "roll_rad": 0.1 * np.sin(t), "pitch_rad": 0.05 * np.cos(t), "yaw_rad": 0.3 + 0.01 * t,
        "vn_mps": 50.0 + 2.0 * t, "ve_mps": 0.5 * t, "vd_mps": 0.0 * t,
        "lat_rad": np.deg2rad(35.7) + 1e-6 * t, "lon_rad": np.deg2rad(51.4) + 1e-6 * t,
        "h_m": 1000.0 + 0.0 * t,
    }
    if imu:
        d.update({"fx_mps2": 2.0 + 0 * t, "fy_mps2": 0.01 * t, "fz_mps2": -9.8 + 0 * t,
                  "wx_radps": 0.1 * np.cos(t), "wy_radps": -0.05 * np.sin(t), "wz_radps": 0.01 + 0 * t})
    return d


def imu_dict(n: int = N, dt: float = DT, t0: float = 0.0) -> dict:
    t = t0 + np.arange(n) * dt
    return {C.TIME: t, "fx_mps2": 2.0 + 0 * t, "fy_mps2": 0 * t, "fz_mps2": -9.8 + 0 * t,
            "wx_radps": 0.1 * np.cos(t), "wy_radps": 0 * t, "wz_radps": 0.01 + 0 * t}


def write_dict_csv(path, d: dict) -> None:
    names = list(d)
    rows = np.column_stack([np.asarray(d[k], dtype=float) for k in names])
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for r in rows:
            f.write(",".join("%.17g" % v for v in r) + "\n")


def set_field(path, line: int, column: str, text: str) -> None:
    """Replace the field `column` on file line `line` (header = line 1) by `text`."""
    lines = open(path).read().splitlines()
    j = lines[0].split(",").index(column)
    fields = lines[line - 1].split(",")
    fields[j] = text
    lines[line - 1] = ",".join(fields)
    open(path, "w").write("\n".join(lines) + "\n")


def expect(exc: InputError, path, column, line) -> None:
    """The error carries and names the file, the column and the line."""
    msg = str(exc)
    assert exc.path == str(path)
    assert str(path) in msg
    assert exc.column == column
    assert f"column {column!r}" in msg
    assert exc.line == line
    if line == 1:
        assert "line 1 (header)" in msg
    else:
        assert f"line {line}:" in msg or f"line {line} " in msg


@pytest.fixture
def master_csv(tmp_path):
    p = tmp_path / "master.csv"
    write_dict_csv(p, master_dict())
    return p


@pytest.fixture
def slave_csv(tmp_path):
    p = tmp_path / "slave.csv"
    write_dict_csv(p, imu_dict())
    return p


# --- good input -------------------------------------------------------------------------------
def test_load_master_reads_columns_into_containers(master_csv):
    m = aligner.load_master(master_csv)
    d = master_dict()
    assert isinstance(m, MasterData) and m.source == str(master_csv)
    np.testing.assert_array_equal(m.nav.t_s, d[C.TIME])
    np.testing.assert_array_equal(m.nav.rpy_rad, np.column_stack([d[c] for c in C.MASTER_ATTITUDE]))
    np.testing.assert_array_equal(m.nav.v_ned_mps, np.column_stack([d[c] for c in C.MASTER_VELOCITY]))
    np.testing.assert_array_equal(m.nav.lat_rad, d["lat_rad"])
    np.testing.assert_array_equal(m.imu.f_b_mps2, np.column_stack([d[c] for c in C.IMU_ACCEL]))
    np.testing.assert_array_equal(m.imu.w_ib_b_radps, np.column_stack([d[c] for c in C.IMU_GYRO]))
    assert m.imu.samples == "instant"
    assert aligner.load_master(master_csv, imu_samples="mean-prev").imu.samples == "mean-prev"


def test_master_without_imu_and_extra_columns_ignored(tmp_path):
    d = master_dict(imu=False)
    d["status_word"] = np.ones(N)  # far from every known name: ignored
    p = tmp_path / "m.csv"
    write_dict_csv(p, d)
    m = aligner.load_master(p)
    assert m.imu is None
    assert len(m.nav) == N


def test_degree_variants_converted(tmp_path):
    d = master_dict()
    deg = {}
    for k, v in d.items():
        if k in C.DEGREE_VARIANTS:
            deg[C.DEGREE_VARIANTS[k]] = np.rad2deg(v)
        else:
            deg[k] = v
    p = tmp_path / "master_deg.csv"
    write_dict_csv(p, deg)
    m = aligner.load_master(p)
    # the reader converts with np.deg2rad: bit-equal to converting the file's degrees here
    np.testing.assert_array_equal(m.nav.rpy_rad[:, 0], np.deg2rad(deg["roll_deg"]))
    np.testing.assert_array_equal(m.nav.lon_rad, np.deg2rad(deg["lon_deg"]))
    np.testing.assert_array_equal(m.imu.w_ib_b_radps[:, 2], np.deg2rad(deg["wz_degps"]))
    # and equal to the radians we started from to a few ulp (rad2deg then deg2rad)
    np.testing.assert_allclose(m.nav.rpy_rad, np.column_stack([d[c] for c in C.MASTER_ATTITUDE]),
                               rtol=4e-16, atol=1e-17)
    s = {k if k not in C.DEGREE_VARIANTS else C.DEGREE_VARIANTS[k]:
         (np.rad2deg(v) if k in C.DEGREE_VARIANTS else v) for k, v in imu_dict().items()}
    imu = aligner.load_imu(s)
    np.testing.assert_array_equal(imu.w_ib_b_radps[:, 0], np.deg2rad(s["wx_degps"]))


def test_dict_input_same_as_csv(master_csv, slave_csv):
    from_csv = aligner.load_master(master_csv)
    from_dict = aligner.load_master(master_dict())
    assert from_dict.source == "<dict>"
    for a, b in [(from_csv.nav.rpy_rad, from_dict.nav.rpy_rad), (from_csv.nav.h_m, from_dict.nav.h_m),
                 (from_csv.imu.w_ib_b_radps, from_dict.imu.w_ib_b_radps)]:
        np.testing.assert_array_equal(a, b)
    imu = aligner.load_imu(imu_dict(), "mean-prev", path_hint="slave[run 3]")
    assert isinstance(imu, ImuData) and imu.samples == "mean-prev"
    assert io.source_of(imu) == "slave[run 3]"
    np.testing.assert_array_equal(imu.t_s, aligner.load_imu(slave_csv).t_s)


def test_dict_errors_name_dict_column_and_row():
    d = master_dict()
    d["vn_mps"] = d["vn_mps"].copy()
    d["vn_mps"][7] = np.nan
    with pytest.raises(InputError) as e:
        aligner.load_master(d)
    err = e.value
    assert (err.path, err.column, err.row, err.line) == ("<dict>", "vn_mps", 8, None)
    assert str(err).startswith("<dict>: column 'vn_mps', row 8 (index 7):")
    with pytest.raises(InputError, match=r"^<run 7>: column 'vn_mps', row 8 \(index 7\)"):
        aligner.load_master(d, path_hint="<run 7>")
    # a file name as the hint: the arrays were read from it row for row, so lines are quoted
    with pytest.raises(InputError, match=r"^run7.csv: column 'vn_mps', line 9:"):
        aligner.load_master(d, path_hint="run7.csv")


def test_dict_length_mismatch():
    d = master_dict()
    d["h_m"] = d["h_m"][:-1]
    with pytest.raises(InputError, match=r"<dict>: column 'h_m': has 49 values but 't_s' has 50"):
        aligner.load_master(d)


# --- bad columns --------------------------------------------------------------------------------
def test_missing_column(tmp_path):
    d = master_dict()
    del d["h_m"]
    p = tmp_path / "master.csv"
    write_dict_csv(p, d)
    with pytest.raises(InputError) as e:
        aligner.load_master(p)
    expect(e.value, p, "h_m", 1)
    assert "required column 'h_m' is missing" in str(e.value)


def test_misspelt_column_suggests_closest(tmp_path):
    d = {("ptich_rad" if k == "pitch_rad" else k): v for k, v in master_dict().items()}
    p = tmp_path / "master.csv"
    write_dict_csv(p, d)
    with pytest.raises(InputError) as e:
        aligner.load_master(p)
    expect(e.value, p, "ptich_rad", 1)
    assert "did you mean 'pitch_rad'?" in str(e.value)


def test_misspelt_degree_column_suggests_degree_name(tmp_path):
    d = imu_dict()
    d["wz_degs"] = np.rad2deg(d.pop("wz_radps"))
    p = tmp_path / "slave.csv"
    write_dict_csv(p, d)
    with pytest.raises(InputError) as e:
        aligner.load_imu(p)
    expect(e.value, p, "wz_degs", 1)
    assert "did you mean 'wz_degps'?" in str(e.value)


def test_partial_master_imu(tmp_path):
    d = master_dict()
    del d["wy_radps"]
    p = tmp_path / "master.csv"
    write_dict_csv(p, d)
    with pytest.raises(InputError) as e:
        aligner.load_master(p)
    expect(e.value, p, "wy_radps", 1)
    assert "go together" in str(e.value)


def test_both_radian_and_degree_column(tmp_path):
    d = master_dict()
    d["yaw_deg"] = np.rad2deg(d["yaw_rad"])
    p = tmp_path / "master.csv"
    write_dict_csv(p, d)
    with pytest.raises(InputError) as e:
        aligner.load_master(p)
    expect(e.value, p, "yaw_deg", 1)


# --- bad values ----------------------------------------------------------------------------------
@pytest.mark.parametrize("text", ["nan", "inf", "-inf"])
def test_non_finite_value(master_csv, text):
    set_field(master_csv, 17, "pitch_rad", text)
    with pytest.raises(InputError) as e:
        aligner.load_master(master_csv)
    expect(e.value, master_csv, "pitch_rad", 17)
    assert "not finite" in str(e.value)


def test_earliest_bad_value_reported(master_csv):
    set_field(master_csv, 30, "roll_rad", "nan")
    set_field(master_csv, 12, "h_m", "nan")
    with pytest.raises(InputError) as e:
        aligner.load_master(master_csv)
    expect(e.value, master_csv, "h_m", 12)


def test_not_a_number(master_csv):
    set_field(master_csv, 9, "ve_mps", "1.2.3")
    with pytest.raises(InputError) as e:
        aligner.load_master(master_csv)
    expect(e.value, master_csv, "ve_mps", 9)
    assert "'1.2.3' is not a number" in str(e.value)


def test_wrong_field_count(master_csv):
    lines = open(master_csv).read().splitlines()
    lines[5] = lines[5].rsplit(",", 1)[0]  # line 6 loses its last field
    open(master_csv, "w").write("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"master.csv: line 6: 15 fields, but the header names 16"):
        aligner.load_master(master_csv)


def test_blank_line_inside_data(master_csv):
    lines = open(master_csv).read().splitlines()
    lines.insert(10, "")  # becomes line 11
    open(master_csv, "w").write("\n".join(lines) + "\n\n")  # trailing blank lines are fine
    with pytest.raises(InputError, match=r"master.csv: line 11: blank line inside the data"):
        aligner.load_master(master_csv)


@pytest.mark.parametrize("dt_bad", [0.0, -0.005])  # repeated time, time going back
def test_non_increasing_time(slave_csv, dt_bad):
    t_prev = 20 * DT  # record 21 is on line 22; line 23 repeats / precedes it
    set_field(slave_csv, 23, C.TIME, "%.17g" % (t_prev + dt_bad))
    with pytest.raises(InputError) as e:
        aligner.load_imu(slave_csv)
    expect(e.value, slave_csv, C.TIME, 23)
    assert "must increase strictly" in str(e.value) and "line 22" in str(e.value)


def test_gap_is_no_error_for_the_loader(slave_csv):
    """Gaps are aligner.records.gaps' business (bridged or split before an estimator runs)."""
    d = imu_dict()
    d[C.TIME] = d[C.TIME].copy()
    d[C.TIME][30:] += 1.5 * DT  # step 29 -> 30 is 2.5 median steps
    d[C.TIME][40:] += 2.0       # and a 2-s gap
    write_dict_csv(slave_csv, d)
    imu = aligner.load_imu(slave_csv)
    assert len(imu) == N and imu.time_origin_s == 0.0
    np.testing.assert_array_equal(imu.t_s, d[C.TIME])


@pytest.mark.parametrize("column, value, limit_text", [
    ("roll_rad", 3.2, "pi"),             # just over pi
    ("pitch_rad", 192.0, "pi/2"),       # degrees in a radian column
    ("pitch_rad", 1.6, "pi/2"),
    ("yaw_rad", 270.0, "2 pi"),
    ("lat_rad", 35.7, "pi/2"),
    ("lon_rad", 51.4, "2 pi"),
])
def test_angle_that_cannot_be_radians(master_csv, column, value, limit_text):
    set_field(master_csv, 17, column, repr(value))
    with pytest.raises(InputError) as e:
        aligner.load_master(master_csv)
    expect(e.value, master_csv, column, 17)
    assert f"cannot be radians (|{column.split('_')[0]}| > {limit_text})" in str(e.value)
    assert C.DEGREE_VARIANTS[column] in str(e.value)  # tells which name degrees need


def test_angle_limits_allow_the_boundaries(tmp_path):
    d = master_dict(imu=False)
    d["roll_rad"] = np.full(N, math.pi)
    d["pitch_rad"] = np.full(N, -math.pi / 2)
    d["yaw_rad"] = np.full(N, 3.1415926536)  # pi rounded up at 10 decimals
    d["lat_rad"] = np.full(N, math.pi / 2)
    p = tmp_path / "m.csv"
    write_dict_csv(p, d)
    assert len(aligner.load_master(p).nav) == N


def test_degree_column_out_of_range(tmp_path):
    d = master_dict(imu=False)
    d["pitch_deg"] = np.rad2deg(d.pop("pitch_rad"))
    d["pitch_deg"][16] = 100.0  # data row 17 = line 18
    p = tmp_path / "master.csv"
    write_dict_csv(p, d)
    with pytest.raises(InputError) as e:
        aligner.load_master(p)
    expect(e.value, p, "pitch_deg", 18)
    assert "100 deg is out of range (|pitch| <= pi/2 = 90 deg)" in str(e.value)


def test_gyro_in_degps_under_radps_name(slave_csv):
    set_field(slave_csv, 17, "wy_radps", "57.3")  # 1 rad/s written as deg/s
    with pytest.raises(InputError) as e:
        aligner.load_imu(slave_csv)
    expect(e.value, slave_csv, "wy_radps", 17)
    assert "cannot be rad/s (|wy| > 50 rad/s)" in str(e.value) and "'wy_degps'" in str(e.value)


def test_accelerometer_in_mg(slave_csv):
    set_field(slave_csv, 17, "fz_mps2", "-1000")
    with pytest.raises(InputError) as e:
        aligner.load_imu(slave_csv)
    expect(e.value, slave_csv, "fz_mps2", 17)
    assert "cannot be m/s^2" in str(e.value)


def test_record_too_short_to_have_a_step(tmp_path):
    p = tmp_path / "slave.csv"
    write_dict_csv(p, imu_dict(n=1))
    with pytest.raises(InputError) as e:
        aligner.load_imu(p)
    expect(e.value, p, C.TIME, 2)
    assert "record too short" in str(e.value)


def test_empty_file(tmp_path):
    p = tmp_path / "slave.csv"
    p.write_text("")
    with pytest.raises(InputError, match=r"slave.csv: line 1 \(header\): the file is empty"):
        aligner.load_imu(p)


def test_binary_file(tmp_path):
    p = tmp_path / "slave.csv"
    p.write_bytes(b"t_s,fx\xff\xfe\x00")
    with pytest.raises(InputError, match=r"slave.csv: line 1 \(header\): not a UTF-8 text \(CSV\) file"):
        aligner.load_imu(p)


def test_require_duration(slave_csv):
    imu = aligner.load_imu(slave_csv)
    span = (N - 1) * DT
    assert io.require_duration(imu, 0.4, "test") == pytest.approx(span, rel=1e-12)
    with pytest.raises(InputError) as e:
        io.require_duration(imu, 15.0, "differential estimator's low-pass filter (5 x 3 s)")
    expect(e.value, slave_csv, C.TIME, N + 1)  # the last line
    msg = str(e.value)
    assert "record too short: it spans 0.49 s" in msg and "needs at least 15 s" in msg
    assert "low-pass filter" in msg


def test_common_interval_and_non_overlap(tmp_path, master_csv):
    m = aligner.load_master(master_csv)
    p = tmp_path / "slave.csv"
    write_dict_csv(p, imu_dict(t0=0.2))
    t0, t1 = resample.common_interval(m, aligner.load_imu(p))
    assert (t0, t1) == (0.2, (N - 1) * DT)
    write_dict_csv(p, imu_dict(t0=10.0))  # slave starts after the master ends
    slave = aligner.load_imu(p)
    with pytest.raises(InputError) as e:
        resample.common_interval(m, slave)
    err, msg = e.value, str(e.value)
    assert err.path == str(master_csv) and err.other_path == str(p)
    assert str(master_csv) in msg and str(p) in msg
    assert f"column 't_s', line {N + 1} and {p} (line 2)" in msg  # master's end, slave's start
    assert "do not overlap" in msg
    with pytest.raises(InputError) as e:
        resample.common_interval(slave, m)  # either order names both
    assert str(master_csv) in str(e.value) and str(p) in str(e.value)
    write_dict_csv(p, imu_dict(t0=0.45))  # 0.04 s of overlap
    with pytest.raises(InputError, match="by more than 1 s"):
        resample.common_interval(m, aligner.load_imu(p), min_overlap_s=1.0)


# --- round trip -----------------------------------------------------------------------------------
def _bits(a) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def test_master_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(1)
    n = 200
    t = np.cumsum(rng.uniform(0.009, 0.011, n))  # irregular, full-precision times
    nav = NavSolution(t_s=t, rpy_rad=rng.uniform(-1, 1, (n, 3)) * [math.pi, math.pi / 2, math.pi],
                      v_ned_mps=rng.normal(0, 100, (n, 3)), lat_rad=rng.uniform(-1.5, 1.5, n),
                      lon_rad=rng.uniform(-3, 3, n), h_m=rng.normal(1000, 500, n))
    nav.v_ned_mps[0, 2] = -0.0
    nav.h_m[3] = 5e-324  # a subnormal survives too
    imu = ImuData(t.copy(), rng.normal(0, 10, (n, 3)), rng.normal(0, 1, (n, 3)))
    p = tmp_path / "m.csv"
    csv_writers.write_master_csv(p, MasterData(nav, imu))
    back = aligner.load_master(p)
    for a, b in [(nav.t_s, back.nav.t_s), (nav.rpy_rad, back.nav.rpy_rad),
                 (nav.v_ned_mps, back.nav.v_ned_mps), (nav.lat_rad, back.nav.lat_rad),
                 (nav.lon_rad, back.nav.lon_rad), (nav.h_m, back.nav.h_m),
                 (imu.f_b_mps2, back.imu.f_b_mps2), (imu.w_ib_b_radps, back.imu.w_ib_b_radps)]:
        assert _bits(a) == _bits(b)
    assert open(p).readline().strip() == ",".join(C.MASTER_NAV + C.IMU_ACCEL + C.IMU_GYRO)


def test_imu_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(2)
    n = 100
    imu = ImuData(np.arange(n) * 0.01 + 1e-9 * rng.random(n), rng.normal(0, 10, (n, 3)),
                  rng.normal(0, 1, (n, 3)))
    p = tmp_path / "s.csv"
    csv_writers.write_imu_csv(p, imu)
    back = aligner.load_imu(p)
    assert _bits(imu.t_s) == _bits(back.t_s)
    assert _bits(imu.f_b_mps2) == _bits(back.f_b_mps2)
    assert _bits(imu.w_ib_b_radps) == _bits(back.w_ib_b_radps)


def test_series_round_trip_bit_exact(tmp_path):
    rng = np.random.default_rng(3)
    n = 30
    series = {c: rng.normal(0, 1e-3, n) for c in C.SERIES}
    series[C.TIME] = np.arange(n) * 0.1
    series["bias_gyro_z_radps"][:5] = np.nan  # not yet available
    series[C.SERIES_SIGMA[0]] = rng.random(n)
    series[C.SERIES_SIGMA[4]] = rng.random(n)
    p = tmp_path / "series.csv"
    csv_writers.write_series_csv(p, series)
    header = open(p).readline().strip().split(",")
    assert header == list(C.SERIES) + [C.SERIES_SIGMA[0], C.SERIES_SIGMA[4]]
    back = io.load_series(p)
    assert set(back) == set(series)
    for c in series:
        assert _bits(series[c]) == _bits(back[c])  # NaN bits too
    with pytest.raises(ValueError, match="series lacks"):
        csv_writers.write_series_csv(p, {C.TIME: np.zeros(2)})
    with pytest.raises(ValueError, match="unknown series columns"):
        csv_writers.write_series_csv(p, dict(series, bias_accx=np.zeros(n)))


def test_master_csv_needs_common_epochs(tmp_path):
    m = aligner.load_master(master_dict())
    m.imu.t_s = m.imu.t_s + 1e-3
    with pytest.raises(ValueError, match="IMU epochs differ"):
        csv_writers.write_master_csv(tmp_path / "m.csv", m)


# --- resampling -----------------------------------------------------------------------------------
def wrap_pi(a):
    return np.mod(a + math.pi, 2 * math.pi) - math.pi


def analytic_euler(t):
    """Smooth roll, pitch, yaw (rad); yaw passes through +-pi twice within 0..20 s."""
    return np.column_stack([0.3 * np.sin(0.5 * t), 0.2 * np.sin(0.7 * t + 0.3),
                            math.pi - 0.5 + 0.05 * t + 0.4 * np.sin(0.3 * t)])


def analytic_omega(t):
    """Body angular rate (rad/s) of analytic_euler from the ZYX kinematics, Euler rates
    by a central difference (error ~1e-10 rad/s, far below what it is used for)."""
    d = 1e-5
    e = analytic_euler(t)
    de = (analytic_euler(t + d) - analytic_euler(t - d)) / (2 * d)
    ph, th = e[:, 0], e[:, 1]
    dph, dth, dps = de.T
    return np.column_stack([dph - dps * np.sin(th),
                            dth * np.cos(ph) + dps * np.sin(ph) * np.cos(th),
                            -dth * np.sin(ph) + dps * np.cos(ph) * np.cos(th)])


def analytic_master(h: float, T: float = 20.0) -> MasterData:
    tm = np.arange(0.0, T + 1e-9, h)
    e = analytic_euler(tm)
    e[:, 2] = wrap_pi(e[:, 2])  # as a master would record it
    z = 0 * tm
    v = np.column_stack([50 + 2 * tm + 3 * np.sin(0.8 * tm), 1.5 * np.cos(0.6 * tm), 0.2 * np.sin(tm)])
    return MasterData(NavSolution(tm, e, v, 0.6 + 1e-6 * np.sin(0.4 * tm), math.pi - 1e-5 + 2e-6 * tm,
                                  1000 + 10 * np.sin(0.5 * tm) + z), source="analytic.csv")


def attitude_error(rpy, t):
    truth = Rotation.from_euler("ZYX", analytic_euler(t)[:, ::-1])
    return (Rotation.from_euler("ZYX", rpy[:, ::-1]) * truth.inv()).magnitude()


def test_resample_slerp_accuracy_10_to_100_hz():
    """Slerp is linear interpolation of the rotation vector in the chart at the left epoch;
    its error is that of linear interpolation, h^2/8 max|phi''|, and phi'' = dw/dt up to
    terms O(h |w|) relative (|w| <= 0.5 rad/s, h = 0.1 s: a few %). So the bound is
    h^2/8 max|dw/dt|, with 10% allowance for the higher-order terms."""
    t_fine = np.linspace(0, 20, 20001)
    wdot_max = np.linalg.norm(np.gradient(analytic_omega(t_fine), t_fine, axis=0), axis=1).max()
    errs = []
    for h in (0.1, 0.05):
        m = analytic_master(h)
        tq = np.arange(0, 2000) * 0.01  # 100 Hz within the 10 Hz master's span
        r = resample.resample_master(m, tq)
        err = attitude_error(r.nav.rpy_rad, tq)
        bound = h ** 2 / 8 * wdot_max
        assert err.max() <= 1.1 * bound
        assert err.max() >= 0.5 * bound  # the bound is the real size, not a loose cap
        errs.append(err.max())
    order = math.log2(errs[0] / errs[1])
    assert 1.8 < order < 2.2  # second order: halving h quarters the error


def test_resample_rotation_spline_higher_order_inside():
    """RotationSpline is a C2 cubic on SO(3): O(h^4) away from the ends (measured order
    4.0-4.1 here); its natural end conditions make it O(h^2) within a second of the ends,
    so the interior (2 s in from each end) is what is asserted."""
    tq = np.arange(0, 2000) * 0.01
    inner = (tq > 2) & (tq < 18)
    e = []
    for h in (0.1, 0.05):
        r = resample.resample_master(analytic_master(h), tq, attitude="spline")
        e.append(attitude_error(r.nav.rpy_rad, tq)[inner].max())
    assert math.log2(e[0] / e[1]) > 3.5
    slerp = attitude_error(resample.resample_master(analytic_master(0.1), tq).nav.rpy_rad, tq)[inner].max()
    assert e[0] < 1e-3 * slerp


def test_resample_velocity_position_cubic_accuracy():
    """Not-a-knot cubic spline: Hall and Meyer's bound for the cubic spline interpolant,
    5/384 h^4 max|f''''|, holds away from the ends (the end-condition error decays by
    (2 - sqrt 3) per interval; 3 intervals in it is < 2%); over the whole span the error is
    still fourth order (measured 3.7). Linear interpolation would be h^2/8 max|f''|."""
    tq = np.arange(0, 2000) * 0.01
    vn = 50 + 2 * tq + 3 * np.sin(0.8 * tq)
    full = []
    for h in (0.1, 0.05):
        r = resample.resample_master(analytic_master(h), tq)
        err = np.abs(r.nav.v_ned_mps[:, 0] - vn)
        inner = (tq > 3 * h) & (tq < 20 - 3 * h)
        bound = 5 / 384 * h ** 4 * 3 * 0.8 ** 4
        assert err[inner].max() <= bound
        assert err.max() < 1e-3 * (h ** 2 / 8 * 3 * 0.8 ** 2)  # far better than linear
        full.append(err.max())
        h_err = np.abs(r.nav.h_m - (1000 + 10 * np.sin(0.5 * tq)))
        assert h_err[inner].max() <= 5 / 384 * h ** 4 * 10 * 0.5 ** 4
    assert math.log2(full[0] / full[1]) > 3.5


def test_resample_longitude_across_antimeridian():
    tq = np.arange(0, 2000) * 0.01
    m = analytic_master(0.1)
    m.nav.lon_rad = wrap_pi(m.nav.lon_rad)  # crosses +pi at t = 5 s, recorded wrapped
    assert m.nav.lon_rad.min() < -3 and m.nav.lon_rad.max() > 3
    r = resample.resample_master(m, tq)
    truth = wrap_pi(math.pi - 1e-5 + 2e-6 * tq)
    # linear in time: the spline reproduces it to rounding of ~pi (1e-15 rad, 1e-12 allowed)
    assert np.abs(wrap_pi(r.nav.lon_rad - truth)).max() < 1e-12
    assert np.all(np.abs(r.nav.lon_rad) <= math.pi)


def test_slerp_across_yaw_wrap():
    """Yaw pi - 0.01 -> -pi + 0.01 is a 0.02 rad turn through pi, not 2 pi - 0.02 back
    through 0; the same with yaw in the [0, 2 pi) convention through 0 / 2 pi."""
    for yaw0, yaw1, mid in [(math.pi - 0.01, -math.pi + 0.01, math.pi),
                            (2 * math.pi - 0.01, 0.01, 0.0),
                            (-math.pi + 0.01, math.pi - 0.01, math.pi)]:
        tm = np.array([0.0, 1.0])
        rpy = np.array([[0.05, -0.02, yaw0], [0.05, -0.02, yaw1]])
        z = np.zeros(2)
        m = MasterData(NavSolution(tm, rpy, np.zeros((2, 3)), z + 0.6, z, z))
        tq = np.linspace(0, 1, 11)
        r = resample.resample_master(m, tq)
        # truth: constant roll and pitch, yaw moving uniformly through the short way
        dyaw = wrap_pi(yaw1 - yaw0)
        truth = Rotation.from_euler("ZYX", np.column_stack(
            [yaw0 + dyaw * tq, np.full(11, -0.02), np.full(11, 0.05)]))
        err = (Rotation.from_euler("ZYX", r.nav.rpy_rad[:, ::-1]) * truth.inv()).magnitude()
        # geodesic with fixed roll/pitch equals the yaw-only path only to first order in
        # roll*pitch*dyaw (~2e-5 rad); this is the scale of the allowance
        assert err.max() < 1e-4
        yaw = r.nav.rpy_rad[:, 2]
        assert abs(wrap_pi(yaw[5] - mid)) < 1e-4
        # never the long way round: within the 0.02 rad turn (+ the allowance above)
        assert np.all(np.abs(wrap_pi(yaw - yaw0)) <= abs(dyaw) + 1e-4)
        if yaw0 > math.pi:  # [0, 2 pi) convention in, [0, 2 pi) out
            assert np.all((yaw >= 0) & (yaw < 2 * math.pi))
        else:
            assert np.all(np.abs(yaw) <= math.pi)


def test_resample_at_master_epochs_is_identity():
    m = analytic_master(0.1)
    r = resample.resample_master(m, m.nav.t_s[5:50])
    for a, b in [(m.nav.rpy_rad[5:50], r.nav.rpy_rad), (m.nav.v_ned_mps[5:50], r.nav.v_ned_mps),
                 (m.nav.lat_rad[5:50], r.nav.lat_rad), (m.nav.lon_rad[5:50], r.nav.lon_rad),
                 (m.nav.h_m[5:50], r.nav.h_m)]:
        assert _bits(a) == _bits(b)
    assert r.source == "analytic.csv"


def test_resample_outside_master_span():
    m = analytic_master(0.1)
    n = len(m.nav)
    with pytest.raises(InputError) as e:
        resample.resample_master(m, np.array([-0.01, 0.0, 0.01]))
    expect(e.value, "analytic.csv", C.TIME, 2)
    assert "before the master's first epoch 0.0 s" in str(e.value)
    with pytest.raises(InputError) as e:
        resample.resample_master(m, np.array([19.9, 20.0, 20.01]))
    expect(e.value, "analytic.csv", C.TIME, n + 1)
    assert "requested epoch 20.01 s (row 3 (index 2) of the requested epochs)" in str(e.value)
    with pytest.raises(InputError, match="not after"):
        resample.resample_master(m, np.array([1.0, 1.0]))


@pytest.mark.parametrize("samples", ["instant", "mean-prev", "mean-next"])
def test_resample_master_imu(samples):
    """Master IMU w = A sin(om t) at 10 Hz -> 100 Hz, sample meaning kept. Instant: cubic
    spline, Hall-Meyer 5/384 h^4 max|x''''|. Mean: spline of the running integral S,
    differenced: the error is a difference quotient of the spline error of S, bounded by
    its derivative bound (sqrt(3)/216 + 1/24) h^3 max|S''''| (Hall and Meyer), with
    S'''' = x'''. Asserted 3 master steps in from the ends (end conditions)."""
    A, om, h = 0.5, 0.8, 0.1

    def S(t):
        return -A / om * np.cos(om * t)

    def means(t, dt_edge):
        if samples == "instant":
            return A * np.sin(om * t)
        if samples == "mean-prev":
            a = np.r_[t[0] - dt_edge, t[:-1]]
            return (S(t) - S(a)) / (t - a)
        b = np.r_[t[1:], t[-1] + dt_edge]
        return (S(b) - S(t)) / (b - t)

    m = analytic_master(h)
    tm = m.nav.t_s
    x = means(tm, h)
    m.imu = ImuData(tm.copy(), np.column_stack([x, 2 * x, 0 * x]), np.column_stack([x, -x, x]), samples)
    tq = np.arange(0, 2000) * 0.01
    r = resample.resample_master(m, tq)
    assert r.imu.samples == samples
    np.testing.assert_array_equal(r.imu.t_s, tq)
    err = np.abs(r.imu.w_ib_b_radps[:, 1] + means(tq, 0.01))
    inner = (tq > 3 * h) & (tq < 20 - 3 * h)
    if samples == "instant":
        bound = 5 / 384 * h ** 4 * A * om ** 4
    else:
        bound = (math.sqrt(3) / 216 + 1 / 24) * h ** 3 * A * om ** 3
    assert err[inner].max() <= bound
    # near the ends (extrapolated half-step, end conditions) still within 4x the bound
    # (measured 1.7x for mean-prev, 2.9x for mean-next)
    assert err.max() <= 4 * bound
    np.testing.assert_allclose(r.imu.f_b_mps2[:, 1], 2 * r.imu.f_b_mps2[:, 0], rtol=1e-12)
