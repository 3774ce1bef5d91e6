"""The CSV reader's fast parser (pyarrow.csv) against numpy.loadtxt, the parser it stands in
for: the same float64 bits on written records, on a real data set's files and on decimals
chosen to be hard to round, and a fall-back to the careful path (None) on every input
that path has to judge, so its messages (file, column, line) stay the ones users see."""
from __future__ import annotations

import numpy as np
import pytest

from aligner.core.errors import InputError
from aligner.io import csv_files as io
from aligner.io import qdr
from aligner.io.csv_writers import write_imu_csv, write_master_csv
from aligner.sim.simulator import simulate


def _loadtxt(lines: list[str], idx: list[int]) -> np.ndarray:
    return np.loadtxt(lines, delimiter=",", comments=None, dtype=float, ndmin=2, usecols=idx)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def _both(lines: list[str]) -> tuple[np.ndarray | None, np.ndarray]:
    idx = list(range(lines[0].count(",") + 1))
    return io.fast_parse("\n".join(lines).encode(), len(lines), idx, min_fields=0), _loadtxt(lines, idx)


def _body(path) -> list[str]:
    lines = path.read_text(encoding="utf-8").split("\n")[1:]
    return [ln for ln in lines if ln]


@pytest.mark.parametrize("scenario,grade", [("S1", "paper"), ("S3", "consumer"), ("S4", "tactical")])
def test_written_records_parse_to_loadtxts_bits(tmp_path, scenario, grade):
    sim = simulate(scenario, heading_deg=30, grade=grade, duration_s=20, rate_hz=100, seed=3)
    write_master_csv(tmp_path / "master.csv", sim.master)
    write_imu_csv(tmp_path / "slave.csv", sim.slave)
    for name in ("master.csv", "slave.csv"):
        fast, ref = _both(_body(tmp_path / name))
        assert fast is not None, f"{name}: the fast path gave up on a plain record"
        assert _same_bits(fast, ref)


def test_a_real_data_sets_files_parse_to_loadtxts_bits():
    root = qdr.qdr_dir()
    files = sorted(root.rglob("*.csv"))[:12] if root is not None and root.is_dir() else []
    if not files:
        pytest.skip(f"QDR data not found at {root} (set ALIGNER_QDR_DIR to its directory)")
    for path in files:
        fast, ref = _both(_body(path))
        assert fast is not None, f"{path}: the fast path gave up"
        assert _same_bits(fast, ref), path


def test_hard_decimals_round_as_loadtxt_rounds_them():
    rng = np.random.default_rng(7)
    x = rng.standard_normal(3000) * 10.0 ** rng.integers(-320, 300, 3000)
    fields = [repr(float(v)) for v in x]                                  # shortest round trip
    fields += [f"{v:.25e}" for v in x[:1000]]                             # more digits than float64 holds
    fields += [f"{v:.3e}" for v in x[1000:2000]]                          # fewer
    # halfway cases: the exact midpoint between two neighbouring doubles, and one digit either side
    a = np.abs(x[:500]) + 1.0
    mid = [f"{(float(v) + float(np.nextafter(v, np.inf))) / 2:.40e}" for v in a]
    fields += mid + [m[:-1] + "1" for m in mid] + [m[:-1] + "9" for m in mid]
    digits = rng.integers(0, 10, (500, 40))
    fields += ["".join(map(str, d[:k])) + "." + "".join(map(str, d[k:])) + f"e{e}"
               for d, k, e in zip(digits, rng.integers(1, 40, 500), rng.integers(-330, 268, 500))]  # finite: inf makes it give up
    fields += ["4.9e-324", "2.4703282292062328e-324", "2.2250738585072011e-308", "1.7976931348623157e308",
               "-0", "0", "+1.5", ".5", "5.", "0001.5", " 1.5", "1.5 ", "1e0001"]
    lines = [",".join(fields[i:i + 3]) for i in range(0, len(fields) - 2, 3)]
    fast, ref = _both(lines)
    assert fast is not None and _same_bits(fast, ref)


GOOD = ["0.0,1.5,2", "0.01,1.25,3", "0.02,1.0,4"]


@pytest.mark.parametrize("bad", [
    "0.03,1.0,",            # an empty field
    "0.03,abc,5",           # not a number
    "0.03,1_000,5",         # a digit separator
    '0.03,"1.0",5',         # a quoted number
    "0.03,1.0,5\r",         # a carriage return
    "0.03,nan,5",           # not finite
    "0.03,inf,5",
    "0.03,1e400,5",         # beyond float64
    "0.03,1.0,5,",          # a trailing comma on one line only
    "0.03,1.0",             # a field missing
    "",                     # a blank line (pyarrow skips it)
])
def test_the_fast_path_gives_up_where_the_careful_one_must_judge(bad):
    lines = GOOD + [bad] + GOOD
    assert io.fast_parse("\n".join(lines).encode(), len(lines), [0, 1, 2], min_fields=0) is None


def test_unused_columns_may_hold_anything_and_stay_unconverted():
    lines = [f"{0.01 * k!r},status {k % 3},{k}.5" for k in range(50)]
    fast = io.fast_parse("\n".join(lines).encode(), len(lines), [0, 2], min_fields=0)
    assert fast is not None and _same_bits(fast, _loadtxt(lines, [0, 2]))


def test_small_tables_wait_for_pyarrow_unless_it_is_imported(monkeypatch):
    import sys

    from aligner.io import csv_floats

    lines = GOOD
    monkeypatch.setattr(csv_floats, "library", lambda: None)     # pyarrow's stage alone (no compiled pass)
    monkeypatch.delitem(sys.modules, "pyarrow", raising=False)
    assert io.fast_parse("\n".join(lines).encode(), 3, [0, 1, 2]) is None            # 9 fields: loadtxt's
    assert io.fast_parse("\n".join(lines).encode(), 3, [0, 1, 2], min_fields=9) is not None


def test_readers_give_the_same_record_either_way(tmp_path, monkeypatch):
    sim = simulate("S2", heading_deg=10, grade="industrial", duration_s=10, rate_hz=100, seed=5)
    write_master_csv(tmp_path / "master.csv", sim.master)
    write_imu_csv(tmp_path / "slave.csv", sim.slave)
    got = {}
    for least in (0, 10 ** 12):
        monkeypatch.setattr(io, "FAST_PARSE_MIN_FIELDS", least)
        monkeypatch.delitem(__import__("sys").modules, "pyarrow", raising=False)
        m, s = io.load_master(tmp_path / "master.csv"), io.load_imu(tmp_path / "slave.csv")
        got[least] = [m.nav.t_s, m.nav.rpy_rad, m.nav.v_ned_mps, m.nav.lat_rad, m.nav.h_m, m.imu.f_b_mps2,
                      s.t_s, s.f_b_mps2, s.w_ib_b_radps]
    for a, b in zip(got[0], got[10 ** 12]):
        assert _same_bits(np.ascontiguousarray(a), np.ascontiguousarray(b))


_HEADER = "t_s,fx_mps2,fy_mps2,fz_mps2,wx_radps,wy_radps,wz_radps"
_ROWS = [f"{0.01 * k:.2f},0.1,0.2,-9.8,0.001,0.002,0.003" for k in range(60)]


def _layout(rows: list[str], at: int, line: str | None, header: str = _HEADER, end: str = "\n") -> str:
    body = rows[:at] + ([] if line is None else [line]) + rows[at:]
    return header + "\n" + "\n".join(body) + end


@pytest.mark.parametrize("text", [
    _layout(_ROWS, 0, None),                                           # plain
    _layout(_ROWS, 0, None, end=""),                                   # no line end at the end
    _layout(_ROWS, 0, None, end="\n\n  \n"),                           # blank lines at the end
    _layout(_ROWS, 0, None, end="  \n"),                               # spaces ending the last line
    _layout(_ROWS, 0, None).replace("\n", "\r\n"),                     # CRLF
    "\ufeff" + _layout(_ROWS, 0, None),                                # a BOM
    _layout([r + "," for r in _ROWS], 0, None, header=_HEADER + ","),  # trailing commas
    _layout(_ROWS, 30, _ROWS[0] + ","),                                # one trailing comma
    _layout([r + ",OK" for r in _ROWS], 0, None, header=_HEADER + ",status"),  # a text column
    _layout([r + ",é" for r in _ROWS], 0, None, header=_HEADER + ",note"),     # non-ASCII text
    _layout(_ROWS, 30, "0.295,0.1,0.2,-9.8,0.001,0.002"),             # a field missing
    _layout(_ROWS, 30, "0.295,0.1,0.2,-9.8,0.001,0.002,1,2"),         # a field too many
    _layout(_ROWS, 0, "0.0,0.1,0.2"),                                  # the first line short
    _layout(_ROWS, 30, ""),                                            # a blank line
    _layout(_ROWS, 30, "   "),                                         # a line of spaces
    _layout(_ROWS, 30, "# a comment"),                                 # a comment line
    _layout(_ROWS, 30, "#0.295,0.1,0.2,-9.8,0.001,0.002,0.003"),      # a comment with the fields
    _layout(_ROWS, 30, "0.295,nan,0.2,-9.8,0.001,0.002,0.003"),       # not finite
    _layout(_ROWS, 30, "0.295,0x1,0.2,-9.8,0.001,0.002,0.003"),       # not a number
    _layout(_ROWS, 30, "0.295,,0.2,-9.8,0.001,0.002,0.003"),          # an empty field
    _layout(_ROWS, 30, '"0.295",0.1,0.2,-9.8,0.001,0.002,0.003'),     # a quoted field
    _layout(_ROWS, 30, _ROWS[28]),                                     # time going back
    _layout([r.replace(",", ", ") for r in _ROWS], 0, None),          # padded fields
    _layout(_ROWS, 30, "0.295,0.1,0.2,-9.8,0.001,0.002,0.003").replace(_HEADER, _HEADER.replace("fx", "fz")),
    _layout(_ROWS, 30, "1,2").replace("fx_mps2", "fx_mpss"),          # a misspelt name and a short line
    _layout([f"{1_700_000_000 + 0.01 * k:.2f}" + r[r.index(","):] for k, r in enumerate(_ROWS)], 0, None),
])
def test_the_block_short_cut_reads_and_refuses_as_the_careful_checks(tmp_path, monkeypatch, text):
    """parse_block (every column by pyarrow at once, no per-line field counts) and the bytes
    read straight (no lines split) against the line-by-line checks they skip: the same
    bits, or the same message."""
    import pyarrow.csv  # noqa: F401  (imported: small tables take the fast path too)

    path = tmp_path / "slave.csv"
    path.write_bytes(text.encode("utf-8"))

    def read():
        try:
            imu = io.load_imu(path)
        except InputError as exc:
            return str(exc)
        return [imu.time_origin_s, imu.t_s.tobytes(), imu.f_b_mps2.tobytes(), imu.w_ib_b_radps.tobytes()]

    def read_table():
        try:
            return {k: v.tobytes() for k, v in io.read_table(path).values.items()}
        except InputError as exc:
            return str(exc)

    quick = read(), read_table()
    monkeypatch.setattr(io, "parse_block", lambda text, n, nf: None)
    monkeypatch.setattr(io, "plain_csv_table", lambda p, raw: None)
    assert (read(), read_table()) == quick
