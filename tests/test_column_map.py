"""Any CSV through a column map: units, epoch time and swapped axes give the SI file's estimates."""
from __future__ import annotations

import numpy as np
import pytest

from aligner import estimate
from aligner.core.errors import InputError
from aligner.core.units import G0_MPS2, KNOT_MPS, UNITS, factor
from aligner.io.column_map import load_map, read_pair
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.sim.simulator import simulate

EPS = np.finfo(float).eps
#: a whole millisecond count since 1970 near the end of 2026
EPOCH_MS = 1_797_292_800_000

MAP = """
[slave]
time  = { column = "time_ms", unit = "ms", origin = "epoch" }
accel = { columns = { x = "acc1", y = "acc2", z = "acc3" }, unit = "mg", axes = { x = "-y", y = "x", z = "z" } }
gyro  = { columns = { x = "rate1", y = "rate2", z = "rate3" }, unit = "deg/h", axes = { x = "-y", y = "x", z = "z" } }

[master]
time     = { column = "time_ms", unit = "ms", origin = "epoch" }
attitude = { columns = { roll = "roll", pitch = "pitch", yaw = "heading" }, unit = "deg" }
velocity = { columns = { east = "v_e", north = "v_n", up = "v_u" }, unit = "knots" }
position = { columns = { lat = "lat", lon = "lon", h = "alt" }, angle_unit = "deg", height_unit = "ft" }
"""


def _fmt(a):
    return [f"{v:.17g}" for v in a]


def _write(path, header, cols):
    lines = [",".join(header)] + [",".join(r) for r in zip(*cols)]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    d = tmp_path_factory.mktemp("colmap")
    sim = simulate("S4", heading_deg=30, grade="paper", duration_s=12, seed=5)
    m, s = sim.master, sim.slave
    write_master_csv(d / "master.csv", m)
    write_imu_csv(d / "slave.csv", s)
    # the same record in the user's units: whole ms since the epoch (t_k = k / 100 Hz)
    k = np.rint(m.nav.t_s * 100).astype(np.int64)
    assert np.all(k / 100 == m.nav.t_s)
    t_ms = [str(EPOCH_MS + 10 * int(i)) for i in k]
    nav = m.nav
    deg = np.rad2deg
    _write(d / "master_user.csv", ["time_ms", "roll", "pitch", "heading", "v_n", "v_e", "v_u", "lat", "lon", "alt"],
           [t_ms, *(_fmt(deg(nav.rpy_rad[:, i])) for i in range(3)),
            _fmt(nav.v_ned_mps[:, 0] / KNOT_MPS), _fmt(nav.v_ned_mps[:, 1] / KNOT_MPS),
            _fmt(-nav.v_ned_mps[:, 2] / KNOT_MPS), _fmt(deg(nav.lat_rad)), _fmt(deg(nav.lon_rad)),
            _fmt(nav.h_m / 0.3048)])
    # file axes: file x = aligner y, file y = -aligner x (so aligner x = -file y, y = file x)
    f_mg = s.f_b_mps2 / (1e-3 * G0_MPS2)
    w_dph = s.w_ib_b_radps / factor("rate", "deg/h")
    _write(d / "slave_user.csv", ["time_ms", "acc1", "acc2", "acc3", "rate1", "rate2", "rate3"],
           [t_ms, _fmt(f_mg[:, 1]), _fmt(-f_mg[:, 0]), _fmt(f_mg[:, 2]),
            _fmt(w_dph[:, 1]), _fmt(-w_dph[:, 0]), _fmt(w_dph[:, 2])])
    (d / "map.toml").write_text(MAP)
    return d, sim


def test_units_table_is_si_first_and_factors_known():
    assert factor("accel", "mg") == 1e-3 * 9.80665
    assert factor("rate", "deg/h") == np.pi / 180 / 3600
    assert factor("velocity", "knots") == 1852 / 3600
    assert factor("time", "us") == 1e-6
    for q, table in UNITS.items():
        assert next(iter(table.values())) == 1.0, q
    with pytest.raises(ValueError, match="accepted"):
        factor("rate", "furlongs/fortnight")


def test_mapped_record_equals_si_record(record):
    d, sim = record
    master, slave = read_pair(d / "master_user.csv", d / "slave_user.csv", d / "map.toml")
    # time: (count - first count) * 1e-3 against k / 100: one rounding each, 1 ulp of 12 s
    np.testing.assert_allclose(master.nav.t_s, sim.master.nav.t_s, rtol=0, atol=4 * EPS * 12)
    np.testing.assert_allclose(slave.t_s, sim.slave.t_s, rtol=0, atol=4 * EPS * 12)
    # every value went to a unit and back: two roundings, 2 ulp relative (4 for margin)
    np.testing.assert_allclose(slave.f_b_mps2, sim.slave.f_b_mps2, rtol=4 * EPS, atol=0)
    np.testing.assert_allclose(slave.w_ib_b_radps, sim.slave.w_ib_b_radps, rtol=4 * EPS, atol=0)
    np.testing.assert_allclose(master.nav.rpy_rad, sim.master.nav.rpy_rad, rtol=4 * EPS, atol=4 * EPS)
    np.testing.assert_allclose(master.nav.v_ned_mps, sim.master.nav.v_ned_mps, rtol=4 * EPS, atol=4 * EPS)
    np.testing.assert_allclose(master.nav.h_m, sim.master.nav.h_m, rtol=4 * EPS, atol=0)


@pytest.mark.slow
def test_mapped_estimates_equal_si_estimates(record):
    d, sim = record
    master, slave = read_pair(d / "master_user.csv", d / "slave_user.csv", d / "map.toml")
    ref = estimate(str(d / "master.csv"), str(d / "slave.csv"), method="differential")
    got = estimate(master, slave, method="differential")
    # Tolerance from the conversions' float precision: the inputs differ by a few ulp.
    # The gyro bias comes from the attitude difference differentiated over one step h:
    # an angle error of 4 ulp of pi becomes 4 eps pi / h rad/s per epoch, and the
    # low-pass (a weighted mean) keeps that bound. The accelerometer bias likewise from
    # the velocity: 4 eps |v| / h with |v| <= 60 m/s, plus 4 eps |f| from the samples.
    h = 0.01
    tol_gyro = 4 * EPS * np.pi / h
    tol_acc = 4 * EPS * 60 / h + 4 * EPS * 20
    np.testing.assert_allclose(got.bias_gyro_radps, ref.bias_gyro_radps, rtol=0, atol=tol_gyro)
    np.testing.assert_allclose(got.bias_acc_mps2, ref.bias_acc_mps2, rtol=0, atol=tol_acc)
    # and the test means something: the estimates are the biases, far above the tolerance
    assert np.all(np.abs(ref.bias_gyro_radps) > 1e4 * tol_gyro)
    assert np.all(np.abs(ref.bias_acc_mps2) > 1e4 * tol_acc)


def test_map_errors_name_file_and_key(record, tmp_path):
    d, _ = record
    bad = tmp_path / "bad.toml"
    bad.write_text(MAP.replace('unit = "deg/h"', 'unit = "deg/fortnight"'))
    with pytest.raises(InputError, match=r"bad.toml: key 'slave.gyro.unit'.*accepted"):
        load_map(bad)
    bad.write_text(MAP.replace('x = "-y", y = "x"', 'x = "-y", y = "y"', 1))
    with pytest.raises(InputError, match=r"slave.accel.axes.*each of x, y, z once"):
        load_map(bad)
    bad.write_text(MAP.replace('"acc2"', '"acc_two"'))
    with pytest.raises(InputError, match=r"slave_user.csv: column 'acc_two'.*not in the header"):
        read_pair(d / "master_user.csv", d / "slave_user.csv", bad)


def test_check_errors_name_the_files_own_column(record, tmp_path):
    d, _ = record
    text = (d / "slave_user.csv").read_text().splitlines()
    fields = text[5].split(",")
    fields[2] = "1e9"                  # acc2 = 1e9 mg: beyond any accelerometer
    text[5] = ",".join(fields)
    (tmp_path / "slave_user.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(InputError, match=r"slave_user.csv: column 'acc2', line 6"):
        read_pair(d / "master_user.csv", tmp_path / "slave_user.csv", d / "map.toml")
