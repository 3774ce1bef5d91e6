"""The CSV loader's refusals and hints for file-layout mistakes: duplicated columns,
other delimiters, comment lines, trailing commas, unknown columns of text, directories."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core import columns as C
from aligner.core.errors import InputError
from aligner.io import csv_files as io

N = 20


def _imu_lines(n: int = N) -> list[str]:
    rows = [",".join(C.IMU)]
    for k in range(n):
        rows.append(f"{0.01 * k!r},0.1,0.0,-9.8,0.01,0.0,0.001")
    return rows


def _write(tmp_path, lines, name="slave.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def _refused(p) -> InputError:
    with pytest.raises(InputError) as ei:
        io.load_imu(p)
    return ei.value


def test_duplicated_column_is_refused_with_both_fields(tmp_path):
    lines = _imu_lines()
    lines = [lines[0] + ",fx_mps2"] + [ln + ",0" for ln in lines[1:]]
    err = _refused(_write(tmp_path, lines))
    assert err.column == "fx_mps2" and err.line == 1
    assert "appears twice" in str(err) and "fields 2 and 8" in str(err)


@pytest.mark.parametrize("delim, label", [(";", "semicolon"), ("\t", "tab")])
def test_other_delimiter_gets_a_hint(tmp_path, delim, label):
    lines = [ln.replace(",", delim) for ln in _imu_lines()]
    err = _refused(_write(tmp_path, lines))
    assert err.line == 1 and label in str(err) and "comma-separated" in str(err)


def test_comment_lines_get_a_hint(tmp_path):
    lines = _imu_lines()
    err = _refused(_write(tmp_path, ["# recorded on the bench"] + lines))
    assert err.line == 1 and "'#'" in str(err)
    err = _refused(_write(tmp_path, lines[:5] + ["# pause"] + lines[5:]))
    assert err.line == 6 and "comment" in str(err)


def test_trailing_comma_on_every_line_is_read(tmp_path):
    clean = io.load_imu(_write(tmp_path, _imu_lines(), "clean.csv"))
    trailing = io.load_imu(_write(tmp_path, [ln + "," for ln in _imu_lines()]))
    assert np.array_equal(clean.f_b_mps2, trailing.f_b_mps2)
    assert np.array_equal(clean.t_s, trailing.t_s)


def test_trailing_comma_in_data_only_is_read_but_extra_field_is_not(tmp_path):
    lines = _imu_lines()
    ok = io.load_imu(_write(tmp_path, lines[:1] + [ln + "," for ln in lines[1:]]))
    assert ok.t_s.size == N
    lines[3] += ",5"
    err = _refused(_write(tmp_path, lines))
    assert err.line == 4 and err.column is None and "8 fields" in str(err)
    assert "column ''" not in str(err)


def test_empty_header_field_is_named_by_position(tmp_path):
    lines = _imu_lines()
    lines = [lines[0].replace("fy_mps2,", "fy_mps2,,")] + [ln.replace(",0.0,", ",0.0,1,", 1) for ln in lines[1:]]
    err = _refused(_write(tmp_path, lines))
    assert err.line == 1 and "field 4 of the header is empty" in str(err)


def test_unknown_text_and_empty_columns_are_ignored(tmp_path):
    clean = io.load_imu(_write(tmp_path, _imu_lines(), "clean.csv"))
    lines = _imu_lines()
    lines = [lines[0] + ",status,comment"] + [ln + ",OK," for ln in lines[1:]]
    got = io.load_imu(_write(tmp_path, lines))
    assert np.array_equal(clean.w_ib_b_radps, got.w_ib_b_radps)
    # a dict: an unknown key of strings is ignored too, a known one is refused
    d = {c: np.asarray(v) for c, v in zip(C.IMU, np.column_stack([clean.t_s, clean.f_b_mps2,
                                                                  clean.w_ib_b_radps]).T)}
    io.load_imu({**d, "status": ["OK"] * N})
    with pytest.raises(InputError, match="fx_mps2"):
        io.load_imu({**d, "fx_mps2": ["a"] * N})


@pytest.mark.parametrize("text, shown", [("0x1p-3", "'0x1p-3'"), ("1_000", "'1_000'"), ("", "an empty field")])
def test_numbers_are_plain_decimal(tmp_path, text, shown):
    lines = _imu_lines()
    lines[7] = lines[7].replace(",0.1,", f",{text},", 1)
    err = _refused(_write(tmp_path, lines))
    assert err.column == "fx_mps2" and err.line == 8 and f"{shown} is not a number" in str(err)


def test_directory_and_missing_file(tmp_path):
    err = _refused(tmp_path)
    assert "is a directory" in str(err) and str(tmp_path) in str(err)
    err = _refused(tmp_path / "nope.csv")
    assert "no such file" in str(err)
