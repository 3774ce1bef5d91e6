"""aligner_stream's CSV reader (c/csv_io.c) against the Python loader: a byte-order
mark, gaps, blank lines, hex numbers, long lines, repeated columns; its error paths
leak nothing (valgrind, where installed)."""
from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
from stream_helpers import c_location, python_verdict, series, stream

from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.sim.simulator import simulate


@pytest.fixture(scope="module")
def exe(aligner_stream_exe):
    e = aligner_stream_exe            # built once a session (conftest.py)
    if e is None:
        pytest.skip("make and gcc are needed to build aligner_stream")
    return e


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=4, seed=1)
    m, s = d / "master.csv", d / "slave.csv"
    write_master_csv(m, sim.master)
    write_imu_csv(s, sim.slave)
    return m, s


def _lines(p):
    return p.read_bytes().decode().split("\n")[:-1]


def _put(tmp_path, name, lines, prefix=b""):
    p = tmp_path / name
    p.write_bytes(prefix + ("\n".join(lines) + "\n").encode())
    return p


def _both_refuse_at(exe, m, s, path, line):
    """Python and aligner_stream both refuse, at `line` of `path` (or of any of a tuple of
    paths: Python reads the master first, the C program reads both row by row)."""
    paths = {str(p) for p in (path if isinstance(path, tuple) else (path,))}
    py = python_verdict(m, s)
    assert py is not None and py.path in paths and py.line == line, py
    proc = stream(exe, m, s)
    assert proc.returncode == 2, proc.stderr
    loc = c_location(proc.stderr)
    assert loc is not None and loc[0] in paths and loc[1] == line, proc.stderr
    return py, proc


def test_clean_files_agree_with_the_reference(exe, files):
    proc = stream(exe, *files)
    assert proc.returncode == 0, proc.stderr
    assert python_verdict(*files) is None


def test_byte_order_mark_is_skipped(exe, files, tmp_path):
    m, s = files
    bom = _put(tmp_path, "bom.csv", _lines(s), prefix=b"\xef\xbb\xbf")
    assert python_verdict(m, bom) is None
    a, b = stream(exe, m, s), stream(exe, m, bom)
    assert b.returncode == 0, b.stderr
    assert np.array_equal(series(a.stdout), series(b.stdout))  # bit for bit: the same numbers


def test_two_second_gap_is_read_by_python_and_refused_by_the_streaming_program(exe, files, tmp_path):
    """A gap is a segment boundary for the Python estimators (aligner.records.gaps), which read it;
    the C streaming program runs one segment and refuses it, naming the line."""
    m, s = files
    cut = slice(150, 350)  # data lines 150..349 = 2 s at 100 Hz
    ml, sl = _lines(m), _lines(s)
    gm = _put(tmp_path, "gm.csv", ml[:cut.start] + ml[cut.stop:])
    gs = _put(tmp_path, "gs.csv", sl[:cut.start] + sl[cut.stop:])
    assert python_verdict(gm, gs) is None
    proc = stream(exe, gm, gs)
    assert proc.returncode == 2, proc.stderr
    loc = c_location(proc.stderr)
    assert loc is not None and loc[0] in {str(gm), str(gs)} and loc[1] == cut.start + 1, proc.stderr
    assert "gap" in proc.stderr


def test_blank_line_inside_the_data_is_refused_but_not_at_the_end(exe, files, tmp_path):
    m, s = files
    sl = _lines(s)
    blank = _put(tmp_path, "blank.csv", sl[:40] + ["   "] + sl[40:])
    _both_refuse_at(exe, m, blank, blank, 41)
    tail = _put(tmp_path, "tail.csv", sl + ["", " "])
    assert python_verdict(m, tail) is None
    assert stream(exe, m, tail).returncode == 0


@pytest.mark.parametrize("text", ["0x1p-3", "0X10", "-0x1", "1_0", "1e", "nan", "inf", ""])
def test_numbers_that_are_not_plain_decimals_are_refused(exe, files, tmp_path, text):
    m, s = files
    sl = _lines(s)
    fields = sl[60].split(",")
    fields[1] = text
    sl[60] = ",".join(fields)
    bad = _put(tmp_path, "num.csv", sl)
    py, proc = _both_refuse_at(exe, m, bad, bad, 61)
    assert py.column == "fx_mps2" and "column fx_mps2" in proc.stderr


def test_long_lines_keep_their_line_numbers(exe, files, tmp_path):
    m, s = files
    sl = _lines(s)
    pad = " " * 9000  # beyond the old 8191-character buffer
    sl = [sl[0] + ",pad"] + [ln + "," + pad for ln in sl[1:]]
    ok = _put(tmp_path, "long.csv", sl)
    assert python_verdict(m, ok) is None
    assert stream(exe, m, ok).returncode == 0
    sl[300] = sl[300].replace(",", ",x", 1)
    bad = _put(tmp_path, "longbad.csv", sl)
    _both_refuse_at(exe, m, bad, bad, 301)


def test_repeated_column_is_refused(exe, files, tmp_path):
    m, s = files
    sl = _lines(s)
    dup = _put(tmp_path, "dup.csv", [sl[0] + ",fx_mps2"] + [ln + ",0" for ln in sl[1:]])
    _, proc = _both_refuse_at(exe, m, dup, dup, 1)
    assert "twice" in proc.stderr


def test_trailing_comma_and_unknown_text_column_are_accepted(exe, files, tmp_path):
    m, s = files
    sl = _lines(s)
    ok = _put(tmp_path, "extra.csv", [sl[0] + ",status,"] + [ln + ",OK," for ln in sl[1:]])
    assert python_verdict(m, ok) is None
    a, b = stream(exe, m, s), stream(exe, m, ok)
    assert b.returncode == 0, b.stderr
    assert np.array_equal(series(a.stdout), series(b.stdout))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["missing", "directory", "empty", "dup", "semicolon", "comment", "nocol"])
def test_open_error_paths_close_the_file(exe, files, tmp_path, case):
    """Every csv_open failure exits 2 with the file named, and (under valgrind) leaves
    no open FILE or buffer behind."""
    m, s = files
    sl = _lines(s)
    target = {
        "missing": tmp_path / "nope.csv",
        "directory": tmp_path,
        "empty": _put(tmp_path, "empty.csv", []),
        "dup": _put(tmp_path, "d.csv", [sl[0] + ",t_s"] + [ln + ",0" for ln in sl[1:]]),
        "semicolon": _put(tmp_path, "semi.csv", [ln.replace(",", ";") for ln in sl]),
        "comment": _put(tmp_path, "hash.csv", ["# bench run"] + sl),
        "nocol": _put(tmp_path, "nocol.csv", [sl[0].replace("wz_radps", "wz")] + sl[1:]),
    }[case]
    vg = shutil.which("valgrind") is not None
    proc = stream(exe, m, target, valgrind=vg)
    assert proc.returncode == 2, proc.stderr
    assert str(target) in proc.stderr
    assert python_verdict(m, target) is not None


def test_unwritable_output_is_exit_1_with_a_message(exe, files):
    if not os.path.exists("/dev/full") or os.path.isfile("/dev/full"):
        pytest.skip("no /dev/full device")
    with open("/dev/full", "w") as full:
        proc = subprocess.run([str(exe), *map(str, files)], stdout=full, stderr=subprocess.PIPE, text=True)
    assert proc.returncode == 1 and "cannot write the output: No space left on device" in proc.stderr


def test_a_pipe_is_read_without_the_gap_check_and_says_so(exe, files):
    m, s = files
    proc = subprocess.run([str(exe), str(m), "/dev/stdin"], input=s.read_text(), capture_output=True,
                          text=True)  # input= goes through a pipe
    assert proc.returncode == 0, proc.stderr
    assert "not a regular file; the check for gaps in time is off" in proc.stderr
    assert proc.stdout == stream(exe, m, s).stdout


def test_no_non_finite_estimate_is_ever_printed(exe, files, tmp_path):
    """Time steps of 1e-302 s pass the reader (increasing, no gap) but not the runtime's
    arithmetic: the program stops with exit 2 and the line, and what it printed before is
    all finite."""
    out = []
    for p in files:
        rows = _lines(p)
        scaled = [rows[0]]
        for ln in rows[1:]:
            f = ln.split(",")
            f[0] = repr(float(f[0]) * 1e-300)
            scaled.append(",".join(f))
        out.append(_put(tmp_path, "tiny_" + p.name, scaled))
    proc = stream(exe, *out)
    assert proc.returncode == 2 and c_location(proc.stderr) is not None, proc.stderr
    body = proc.stdout.strip().splitlines()[1:]
    assert all(np.isfinite(float(x)) for ln in body for x in ln.split(","))
