"""Plausibility of what the data give away (aligner.records.plausibility): velocity and height
units against the master's own positions, each slave axis's sign (and g) against the
master, attitude units; clean simulated records of every grade and scenario pass."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from aligner.cli.main import main
from aligner.core.errors import InputError
from aligner.core.grades import GRADES
from aligner.core.units import G0_MPS2, KNOT_MPS
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.records.plausibility import check_inputs
from aligner.sim.simulator import simulate
from aligner.sim.trajectory import SCENARIOS

#: a climb of 100 m between two cruises: vertical motion for the height check
CLIMB = [{"kind": "cruise", "duration_s": 3}, {"kind": "climb", "duration_s": 12, "dh_m": 100},
         {"kind": "cruise", "duration_s": 3}]


def _quiet_check(master, slave):
    """check_inputs; the warnings it gives (their texts)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_inputs(master, slave)
    return [str(w.message) for w in caught]


def _cli_refuses(tmp_path, master, slave, capsys, *words):
    """`aligner estimate` on the pair written as CSV: exit 2, no traceback, every word in
    the message (the user's column, the cause)."""
    write_master_csv(tmp_path / "master.csv", master)
    write_imu_csv(tmp_path / "slave.csv", slave)
    rc = main(["estimate", "--master", str(tmp_path / "master.csv"), "--slave", str(tmp_path / "slave.csv"),
               "--method", "differential", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    return err


def _nav(master, **changes):
    return dataclasses.replace(master, nav=dataclasses.replace(master.nav, **changes))


@pytest.fixture(scope="module")
def s3():
    return simulate("S3", heading_deg=30, grade="industrial", duration_s=12, seed=2)


@pytest.fixture(scope="module")
def climb():
    return simulate(CLIMB, heading_deg=30, grade="consumer", duration_s=18, seed=2)


# --- clean records pass --------------------------------------------------------------------
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_clean_records_pass_without_a_warning(scenario):
    for grade, heading in (("paper", 0.0), ("consumer", 250.0)):
        sim = simulate(scenario, heading_deg=heading, grade=grade, duration_s=10, seed=3)
        assert _quiet_check(sim.master, sim.slave) == []


@pytest.mark.slow
@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("grade", sorted(GRADES))
def test_every_grade_and_scenario_passes_mounted_off_and_away(scenario, grade):
    # a mounting misalignment of about 5 deg and a 1-m lever arm: what a sound installation
    # may have; no refusal on any heading (the per-axis bound of plausibility.check_axes)
    for heading, seed in ((0.0, 1), (135.0, 2), (250.0, 3)):
        for kw in ({}, {"misalignment_rad": (0.05, -0.08, 0.09), "lever_arm_m": (1.0, -0.5, 0.3)}):
            sim = simulate(scenario, heading_deg=heading, grade=grade, duration_s=20, seed=seed, **kw)
            _quiet_check(sim.master, sim.slave)           # raises on a refusal


def test_clean_climb_passes(climb):
    assert _quiet_check(climb.master, climb.slave) == []


# --- what the data give away ------------------------------------------------------------------
def test_height_in_feet_under_h_m_is_refused(climb, tmp_path, capsys):
    bad = _nav(climb.master, h_m=climb.master.nav.h_m / 0.3048)
    _cli_refuses(tmp_path, bad, climb.slave, capsys, "'h_m'", "feet")


@pytest.mark.parametrize("unit,factor", [("knots", 1 / KNOT_MPS), ("km/h", 3.6)])
def test_velocity_in_knots_or_kmh_is_refused(s3, tmp_path, capsys, unit, factor):
    bad = _nav(s3.master, v_ned_mps=s3.master.nav.v_ned_mps * factor)
    err = _cli_refuses(tmp_path, bad, s3.slave, capsys, "'vn_mps'", unit)
    # the velocities also travel other than the positions over t_s: no warning about t_s
    # before the refusal that names the cause
    assert "is t_s in seconds" not in err and "warning" not in err, err


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_flipped_slave_axis_is_refused(s3, tmp_path, capsys, axis):
    # the whole axis flipped (accelerometer and gyro): on S3 the roll rate shows x, gravity
    # y and z; the message names one of the axis's columns and says flipped
    f, w = s3.slave.f_b_mps2.copy(), s3.slave.w_ib_b_radps.copy()
    f[:, axis] *= -1
    w[:, axis] *= -1
    err = _cli_refuses(tmp_path, s3.master, dataclasses.replace(s3.slave, f_b_mps2=f, w_ib_b_radps=w), capsys,
                       "flipped")
    assert f"'f{'xyz'[axis]}_mps2'" in err or f"'w{'xyz'[axis]}_radps'" in err, err


def test_a_flipped_gyro_axis_alone_is_refused(s3):
    w = s3.slave.w_ib_b_radps.copy()
    w[:, 0] *= -1
    with pytest.raises(InputError, match=r"'wx_radps'.*flipped"):
        check_inputs(s3.master, dataclasses.replace(s3.slave, w_ib_b_radps=w))


def test_one_accelerometer_axis_in_g_is_refused(s3, tmp_path, capsys):
    f = s3.slave.f_b_mps2.copy()
    f[:, 1] /= G0_MPS2
    _cli_refuses(tmp_path, s3.master, dataclasses.replace(s3.slave, f_b_mps2=f), capsys, "'fy_mps2'", "g (")


def test_master_attitude_in_mrad_is_refused(s3):
    # mrad under '_rad': the attitude rates a thousand times the gyros' (or beyond pi: the range)
    rpy = s3.master.nav.rpy_rad * 1e3
    rpy[:, 2] = s3.master.nav.rpy_rad[:, 2]
    with pytest.raises(InputError, match=r"roll_rad|pitch_rad"):
        check_inputs(_nav(s3.master, rpy_rad=rpy), s3.slave)


def test_gyros_that_do_not_line_up_with_the_master_are_no_unit_mistake(s3):
    """Real logs (two IMUs of one vehicle with a time offset between their clocks): the
    slave's rates have the master's size but the fit between them is poor (slope near 0).
    No unit is named (a unit scales the size too); the check warns that the two do not line
    up. A shift of a quarter of the wing rock's 4-s period (1 s, 100 samples) puts the
    slope at 0.001 with the sizes equal to 1e-3."""
    from aligner.records.plausibility import PlausibilityWarning, check_gyro_scale

    w = np.roll(s3.slave.w_ib_b_radps, 100, axis=0)
    with pytest.warns(PlausibilityWarning, match="do not line up"):
        check_gyro_scale(s3.master, dataclasses.replace(s3.slave, w_ib_b_radps=w))
    # the real unit mistake is still named: deg/s under '_radps'
    with pytest.raises(InputError, match="deg/s"):
        check_gyro_scale(s3.master, dataclasses.replace(s3.slave, w_ib_b_radps=np.rad2deg(s3.slave.w_ib_b_radps)))


def test_row_dots_and_norms_are_numpys_bit_for_bit():
    """plausibility.row_dots / row_norms against numpy.sum(a * b, axis=1) and
    numpy.linalg.norm(axis=1): 1 to 7 columns (numpy sums such short rows in order), C and
    Fortran order, a strided view, magnitudes from 1e-10 to 1e7, no rows."""
    from aligner.records.plausibility import row_dots, row_norms

    rng = np.random.default_rng(11)
    for t in range(60):
        k, n = 1 + t % 7, int(rng.integers(0, 2000))
        a = rng.normal(size=(n, k)) * 10.0 ** rng.integers(-10, 8)
        b = rng.normal(size=(n, k)) * 10.0 ** rng.integers(-10, 8)
        a = (a, np.asfortranarray(a), np.repeat(a, 2, axis=0)[::2])[t % 3]
        assert np.array_equal(row_dots(a, b).view(np.int64), np.sum(a * b, axis=1).view(np.int64))
        assert np.array_equal(row_norms(a).view(np.int64), np.linalg.norm(a, axis=1).view(np.int64))


def test_unwrapped_is_numpys_unwrap_bit_for_bit():
    """plausibility.unwrapped (no modulo where no step reaches pi) against numpy.unwrap:
    longitudes without a wrap, with signed zeros, take the fast path (lon, -lon, lon[:2]);
    a wrap at 180 deg, a NaN and a single sample are handed to numpy.unwrap itself, and
    are here to show that the fast path is not taken for them."""
    from aligner.records.plausibility import unwrapped
    rng = np.random.default_rng(2)
    lon = np.cumsum(rng.normal(size=5000) * 1e-3)
    lon[::9] = -0.0
    wrapped = np.angle(np.exp(1j * (3.1 + np.cumsum(np.full(5000, 1e-4)))))
    nan = lon.copy()
    nan[77] = np.nan
    for p in (lon, -lon, wrapped, nan, lon[:1], lon[:2]):
        assert np.array_equal(unwrapped(p).view(np.int64), np.unwrap(p).view(np.int64))
