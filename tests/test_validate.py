"""The one validation layer (aligner.core.validate): the same ranges and the same InputError
(source, the user's column or field, line or time, the value, the range) for every reader
and the online API."""
from __future__ import annotations

import math

import numpy as np
import pytest

from aligner.core import validate
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.core.errors import InputError
from aligner.io.csv_files import load_imu


def _imu(n=5, names=None, source="<log>"):
    t = np.arange(n) * 0.01
    f = np.tile([0.0, 0.0, -9.8], (n, 1))
    return ImuData(t, f, np.zeros((n, 3)), source=source, names=names or {})


def test_a_log_field_is_named_as_the_log_names_it():
    imu = _imu(names={"fz_mps2": ("field", "sensor_combined.accelerometer_m_s2[2]")})
    imu.f_b_mps2[3, 2] = 1e6
    with pytest.raises(InputError) as err:
        validate.check_imu(imu)
    e = err.value
    assert (e.path, e.kind, e.column, e.row) == ("<log>", "field", "sensor_combined.accelerometer_m_s2[2]", 4)
    assert "value 1e+06 cannot be m/s^2 (|fz| > 600 m/s^2" in str(e)


def test_time_going_back_in_a_container_is_refused():
    imu = _imu()
    imu.t_s[3] = imu.t_s[1]
    with pytest.raises(InputError, match="time 0.01 s is not after 0.02 s: time must increase strictly"):
        validate.check_imu(imu)


def test_the_csv_reader_and_the_container_check_give_one_message(tmp_path):
    """The same value out of range: the CSV reader's message (its line) and the container
    check's (its row) say the same after the position."""
    imu = _imu(source="<memory>")
    imu.w_ib_b_radps[2, 1] = 60.0
    p = tmp_path / "slave.csv"
    rows = ["t_s,fx_mps2,fy_mps2,fz_mps2,wx_radps,wy_radps,wz_radps"]
    rows += [",".join(repr(float(v)) for v in (t, *f, *w)) for t, f, w in zip(imu.t_s, imu.f_b_mps2, imu.w_ib_b_radps)]
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError) as a:
        load_imu(p)
    with pytest.raises(InputError) as b:
        validate.check_imu(imu)
    assert a.value.line == 4 and b.value.row == 3
    assert a.value.detail == b.value.detail == "value 60 cannot be rad/s (|wy| > 50 rad/s); if it is in degrees, name the column 'wy_degps'"


def test_master_heights_latitudes_and_quaternions():
    n = 4
    nav = NavSolution(np.arange(n) * 0.1, np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, 0.7), np.zeros(n), np.zeros(n))
    nav.h_m[2] = -2e4                        # below the deepest ocean
    with pytest.raises(InputError, match=r"line 4: value -20000 m is out of range \(-12 km <= h <= 1000 km\)"):
        validate.check_master(MasterData(nav, source="m.csv"))
    nav.h_m[2] = 0.0
    nav.lat_rad[1] = math.pi / 2
    with pytest.raises(InputError, match="within 1e-06 rad of a pole"):
        validate.check_master(MasterData(nav, source="m.csv"))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    validate.check_quaternions("<bag>", "/att orientation", q)
    q[1] = 0.0
    with pytest.raises(InputError, match=r"field '/att orientation', row 2 \(index 1\): quaternion .* has norm 0"):
        validate.check_quaternions("<bag>", "/att orientation", q)


def test_one_stream_sample():
    validate.check_imu_sample("s", 1.0, [0, 0, -9.8], [0, 0, 0])
    with pytest.raises(InputError, match=r"^s: field 'w_ib_b_radps\[1\]', t = 1.0 s: value inf is not finite$"):
        validate.check_imu_sample("s", 1.0, [0, 0, -9.8], [0, math.inf, 0])
    with pytest.raises(InputError, match=r"field 'rpy_rad\[0\]', t = 2.0 s: value 100 cannot be radians \(\|roll\| > "
                       r"pi\); is it in degrees\? \(the call takes radians\)$"):
        validate.check_nav_sample("m", 2.0, [100.0, 0, 0], [0, 0, 0], 0.7, 0.0, 0.0)


def test_out_of_range_is_not_finite_or_beyond_the_limit_for_every_column():
    """out_of_range's one comparison gives the booleans of its definition (not finite, or
    |value| beyond the column's limit, or below its lower bound) at and around every
    column's limits, and first_bad the first of them."""
    import math

    import numpy as np

    from aligner.core import validate as V
    for column in list(V.LIMITS) + ["t_s"]:
        limit = V.limit_of(column)
        edge = [limit, -limit, np.nextafter(limit, np.inf), np.nextafter(-limit, -np.inf)] if math.isfinite(limit) \
            else [1e300, -1e300]
        values = np.array(edge + [0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, -1.0, 1e9, -1e9])
        want = ~np.isfinite(values) | (np.abs(values) > limit)
        if column in V.LOWER:
            want |= values < V.LOWER[column][0]
        assert np.array_equal(V.out_of_range(column, values), want), column
        first = np.flatnonzero(want)
        assert V.first_bad(column, values) == (int(first[0]) if first.size else None)
        assert V.first_bad(column, values[:0]) is None and V.first_bad(column, np.zeros(3)) is None
