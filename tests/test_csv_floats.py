"""The CSV reader's compiled number pass (aligner.io.csv_floats) against Python's float():
the same doubles, bit for bit, on every field it accepts (repr of doubles of every
magnitude, fewer and more digits, signs, zeros, spaces, decimals exactly halfway between
two doubles), a refusal (None) on every field of another form, and the reader's fast
parser giving the same numbers with and without it."""
from __future__ import annotations

import re

import numpy as np
import pytest
from compiled_helpers import built_library

from aligner.io import csv_files as io
from aligner.io import csv_floats as F


@pytest.fixture
def lib():
    return built_library(F)


def _one(field: str) -> float | None:
    got = F.parse(field.encode(), 1, 1, [0])
    return None if got is None else float(got[0, 0])


def _same(a: float, b: float) -> bool:
    return np.float64(a).view(np.int64) == np.float64(b).view(np.int64)


def _fields(rng) -> list[str]:
    x = rng.standard_normal(4000) * 10.0 ** rng.integers(-40, 40, 4000)
    out = [repr(float(v)) for v in x]                                 # shortest round trip (to 17 digits)
    out += [f"{v:.18e}" for v in x[:1000]] + [f"{v:.3e}" for v in x[1000:2000]] + [f"{v:.12f}" for v in x[2000:3000]]
    digits = rng.integers(0, 10, (3000, 19))
    for d, k, e in zip(digits, rng.integers(0, 20, 3000), rng.integers(-20, 20, 3000)):
        s = "".join(map(str, d))
        out.append(f"{s[:k]}.{s[k:]}e{e}")
    # decimals exactly halfway between two doubles with few digits (2^53 + 1, ...) and beside them
    for base in (2 ** 53, 2 ** 54, 2 ** 60, 3 * 2 ** 53):
        step = base // 2 ** 52
        for k in range(1, 40, 2):
            mid = base + k * step // 2
            out += [str(mid), str(mid - 1), str(mid + 1), f"-{mid}", f"{mid}e-10"]
    out += ["0", "-0", "+0", "0.0", "-0.0", "0e5", "-0e-99", "+1.5", "-1.5", ".5", "-.5", "5.", "0001.5", "1e0001",
            " 1.5", "1.5 ", "\t2.5\t", "  -3e-3  ", "1E5", "1e+5", "1e-5", "9999999999999999999", "1e27", "1e-27",
            "123456789012345678.9e-10", "0.000000000000000000000000000001234", "1e28", "1e-28", "1e-400",
            "12345678901234567890", "3.4694469519536142e-18", "-2.2204460492503131e-16", "4.9e-324",
            "2.2250738585072011e-308", "1.7976931348623157e308", "0." + "0" * 40 + "1"]
    return out


FORM = re.compile(r"[ \t]*[+-]?(?P<int>\d*)(?:\.(?P<frac>\d*))?(?:[eE](?P<exp>[+-]?\d+))?[ \t]*")


def _in_form(field: str) -> bool:
    """The form aligner_csv_floats.h accepts: a decimal of at most 5 exponent digits and
    127 characters whose value is a finite double."""
    m = FORM.fullmatch(field)
    if m is None or not (m["int"] or m["frac"]) or len((m["exp"] or "").lstrip("+-")) > 5 or len(field.strip()) > 127:
        return False
    return np.isfinite(float(field))


def test_accepted_fields_are_floats_bits(lib):
    rng = np.random.default_rng(11)
    fields = _fields(rng)
    accepted = 0
    for f in fields:
        got = _one(f)
        assert (got is not None) == _in_form(f), f
        if got is not None:
            accepted += 1
            assert _same(got, float(f)), f
    # the written records' forms are all taken (a repr of a double, rounding residues of
    # 1e-18 among them), the midpoints and far decades by strtod
    assert all(_one(repr(float(v))) is not None for v in rng.standard_normal(20000) * 10.0 ** rng.integers(-20, 8, 20000))
    assert accepted > 0.99 * len(fields)


@pytest.mark.parametrize("field", ["nan", "NaN", "inf", "-inf", "infinity", "", " ", "1_000", "0x10", "1e", "e5", ".",
                                   "-", "+", "1.5.2", "1e400", "-2e308", "1.5e5e5", "--1", "1 5", "1,5", "1e123456",
                                   "1.5\r", '"1.5"', "1.5x", "\x00", "1" * 130])
def test_other_fields_are_refused(lib, field):
    assert _one(field) is None


def test_a_midpoint_is_rounded_to_even(lib):
    # 2^53 + 1 is exactly halfway between 2^53 and 2^53 + 2 (the x87 value lands on it:
    # strtod settles it), 2^53 + 3 between 2^53 + 2 and 2^53 + 4
    assert _one("9007199254740993") == 2.0 ** 53
    assert _one("9007199254740995") == 2.0 ** 53 + 4


@pytest.mark.parametrize("text,n,width", [(b"1,2\n3", 2, 2), (b"1,2\n3,4,5", 2, 2), (b"1,2\n3,4\n", 3, 2),
                                          (b"1,2\n\n3,4", 3, 2), (b"1,2", 2, 2), (b"1,2,", 1, 2)])
def test_lines_of_another_shape_are_refused(lib, text, n, width):
    assert F.parse(text, n, width, list(range(width))) is None


def test_unwanted_fields_are_only_counted(lib):
    got = F.parse(b"1.5,abc,2\n-0,,3e-3", 2, 3, [0, 2])
    assert got is not None and got.tolist() == [[1.5, -0.0], [2.0, 0.003]]
    assert np.signbit(got[0, 1])


def test_the_fast_parser_gives_the_same_bits_with_and_without_it(lib, monkeypatch):
    rng = np.random.default_rng(12)
    fields = _fields(rng)
    lines = [",".join(fields[i:i + 3]) for i in range(0, len(fields) - 2, 3)]
    text = "\n".join(lines).encode()
    with_it = io.fast_parse(text, len(lines), [0, 1, 2], min_fields=0)
    plain = "\n".join(",".join(repr(float(v)) for v in row) for row in rng.standard_normal((500, 3))).encode()
    assert F.parse(plain, 500, 3, [0, 1, 2]) is not None          # the compiled pass takes this one
    with_plain = io.fast_parse(plain, 500, [0, 1, 2], min_fields=0)
    monkeypatch.setattr(F, "library", lambda: None)
    without = io.fast_parse(text, len(lines), [0, 1, 2], min_fields=0)
    without_plain = io.fast_parse(plain, 500, [0, 1, 2], min_fields=0)
    for a, b in ((with_it, without), (with_plain, without_plain)):
        assert a is not None and b is not None
        assert np.array_equal(a.view(np.int64), b.view(np.int64))
