"""Every published table a cheap command makes is what the current code makes.

Each generator of benchmarks/published_numbers.py is re-run and its section compared
with the page's. The comparison is exact text: the generators are deterministic (fixed
seeds and inputs, no time of the run in the text), so the tolerance is the printed
digits themselves, and any difference is a stale page (re-made by `make docs-numbers`).
The expensive tables carry the commit they were made at instead
(docs/published-numbers.md).
"""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("published_numbers", REPO / "benchmarks" / "published_numbers.py")
P = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = P          # its dataclass looks its module up there
_spec.loader.exec_module(P)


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


def test_a_stale_number_is_caught_with_a_diff(tmp_path, monkeypatch):
    """The check itself: a page whose section differs by one digit fails, naming the page,
    the command and the line."""
    page = tmp_path / "README.md"
    good = P.bounds_section()
    bad = good.replace("| paper | 1e-05 |", "| paper | 2e-05 |")
    assert bad != good
    page.write_text(f"# x\n\n{bad}\n\ntail\n", encoding="utf-8")
    monkeypatch.setattr(P, "REPO", tmp_path)
    d = P.difference("bounds")
    assert "README.md: the numbers of `aligner demo --bounds --markdown` are stale" in d
    assert "-| paper | 2e-05 |" in d and "+| paper | 1e-05 |" in d
    P.splice(page, good, P.BOUNDS_BEGIN, P.BOUNDS_END)   # the one splicer puts it right
    assert P.difference("bounds") == "" and page.read_text(encoding="utf-8").endswith("\n\ntail\n")


def test_inventory_lists_every_generator_and_make_target_runs_them():
    inv = (REPO / "docs" / "published-numbers.md").read_text(encoding="utf-8")
    for name, g in P.GENERATORS.items():
        assert f"`{g.command}`" in inv and f"`{name}`" in inv, f"docs/published-numbers.md lacks {name}"
    make = (REPO / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^docs-numbers:.*\n\t\$\(PYTHON\) benchmarks/published_numbers.py\s*$", make, re.M)
