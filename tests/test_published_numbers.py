"""Every published table a cheap command makes is what the current code makes.

Each generator of benchmarks/docs_published_numbers.py is re-run and its section compared
with the page's. The generators are deterministic (fixed seeds and inputs, no time of the
run in the text), so the page must be the same text, word for word, and each number the
same to its last printed digit, give or take one unit of that digit: a value on a rounding
boundary (6.0045 printed as 6.004 or 6.005) can flip with the numpy or BLAS version the
declared ranges allow (summation order, vectorised libm), with the code and the page in
agreement. Two units, a word, a number added or dropped is a stale page (re-made by
`make docs-numbers`); the comparator itself is tested below.
The expensive tables carry the commit they were made at instead
(docs/published-numbers.md).
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from benchmarks import docs_published_numbers as P
from benchmarks.harness import numbers_within_last_digit, same_but_last_digit

REPO = Path(__file__).resolve().parents[1]


def test_bounds_table_is_current():
    d = P.difference("bounds")
    assert not d, d


def test_gravity_table_is_current():
    d = P.difference("gravity")
    assert not d, d


@pytest.mark.slow
def test_demo_table_in_readme_and_docs_demo_is_current():
    rows = P.demo_rows()
    d = P.difference("demo", P.demo_section(rows))
    assert not d, d
    assert (REPO / "docs" / "demo" / "table.md").read_text(encoding="utf-8") == P.demo_table_md(rows), (
        "docs/demo/table.md is stale: `make docs-numbers` re-makes it")


@pytest.mark.slow
@pytest.mark.skipif(not P.GENERATORS["px4"].needs.exists(), reason="PX4 sample logs not found (../shared absent)")
def test_px4_section_of_real_data_is_current():
    d = P.difference("px4")
    assert not d, d


@pytest.mark.slow
@pytest.mark.skipif(not P.GENERATORS["ardupilot"].needs.exists(), reason="ArduPilot logs not found (../shared absent)")
def test_ardupilot_section_of_real_data_is_current():
    d = P.difference("ardupilot")
    assert not d, d


def test_a_stale_number_is_caught_with_a_diff(tmp_path, monkeypatch):
    """The check itself: a page whose section has a number two units off in its last digit
    fails, naming the page, the command and the line."""
    page = tmp_path / "README.md"
    good = P.bounds_section()
    bad = good.replace("| paper | 1e-05 |", "| paper | 3e-05 |")
    assert bad != good
    page.write_text(f"# x\n\n{bad}\n\ntail\n", encoding="utf-8")
    monkeypatch.setattr(P, "REPO", tmp_path)
    d = P.difference("bounds")
    assert "README.md: the numbers of `aligner demo --bounds --markdown` are stale" in d
    assert "-| paper | 3e-05 |" in d and "+| paper | 1e-05 |" in d
    P.splice(page, good, P.BOUNDS_BEGIN, P.BOUNDS_END)   # the one splicer puts it right
    assert P.difference("bounds") == "" and page.read_text(encoding="utf-8").endswith("\n\ntail\n")


def test_inventory_lists_every_generator_and_make_target_runs_them():
    inv = (REPO / "docs" / "published-numbers.md").read_text(encoding="utf-8")
    for name, g in P.GENERATORS.items():
        assert f"`{g.command}`" in inv and f"`{name}`" in inv, f"docs/published-numbers.md lacks {name}"
    make = (REPO / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^docs-numbers:.*\n\t\$\(PYTHON\) -m benchmarks.docs_published_numbers\s*$", make, re.M)


# ------------------------------------------------------------------ the comparator
PAGE = "| paper | 6.004 | 2.5e-05 | 1,013 rows | -0.42 |\nmean NEES 5.97, inside [5.34, 6.70]"


def test_comparator_passes_the_same_text_and_one_unit_in_the_last_digit():
    assert same_but_last_digit(PAGE, PAGE) == ""
    one_unit = "| paper | 6.005 | 2.4e-05 | 1,014 rows | -0.41 |\nmean NEES 5.96, inside [5.35, 6.71]"
    assert same_but_last_digit(PAGE, one_unit) == ""


@pytest.mark.parametrize("made, why", [
    ("| paper | 6.006 | 2.5e-05 | 1,013 rows | -0.42 |\nmean NEES 5.97, inside [5.34, 6.70]", "6.004 -> 6.006"),
    ("| paper | 6.004 | 2.7e-05 | 1,013 rows | -0.42 |\nmean NEES 5.97, inside [5.34, 6.70]", "2.5e-05 -> 2.7e-05"),
    ("| paper | 6.004 | 2.5e-05 | 1,013 rows | -0.42 |\nmean NEES 5.97, outside [5.34, 6.70]", "the text differs"),
    ("| tactical | 6.004 | 2.5e-05 | 1,013 rows | -0.42 |\nmean NEES 5.97, inside [5.34, 6.70]", "text differs"),
    ("| paper | 6.004 | 2.5e-05 | 1,013 rows | -0.42 | 1 |\nmean NEES 5.97, inside [5.34, 6.70]", "text differs"),
    ("| paper | 6.004 | 2.5e-05 | 1,013 rows | -0.42 |", "lines"),
])
def test_comparator_fails_a_word_a_number_two_units_off_or_a_line(made, why):
    assert why in same_but_last_digit(PAGE, made)


def test_one_unit_is_of_the_last_printed_digit():
    assert numbers_within_last_digit("6.004", "6.005") and numbers_within_last_digit("-0.42", "-0.41")
    assert numbers_within_last_digit("2.5e-05", "2.6e-05") and numbers_within_last_digit("1,013", "1,012")
    assert not numbers_within_last_digit("6.004", "6.006")        # two units
    assert not numbers_within_last_digit("0.25", "0.250")         # another format, not a rounding flip
    assert not numbers_within_last_digit("2.5e-05", "2.5e-04")    # the exponent is a digit too
    assert not numbers_within_last_digit("10", "12")
