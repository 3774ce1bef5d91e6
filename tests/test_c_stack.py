"""The C runtime's stack use (c/README.md, "Stack use"): the README's table against
`python3 -m benchmarks.c_stack_usage` (GCC's call graph of the library's build), and the
call-graph walk itself on a small graph."""
from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from benchmarks import c_stack_usage as S
from benchmarks.harness import REPO


def test_the_worst_case_is_the_deepest_chain_of_frames():
    frames = {"a": 100, "b": 40, "c": 300, "d": 8}
    calls = {"a": {"b", "c", "sqrt"}, "b": {"d"}, "c": {"d"}}
    assert S.worst_case("a", frames, calls) == (408, ["a", "c", "d"])
    assert S.worst_case("sqrt", frames, calls) == (0, ["sqrt"])      # the C library: no frame known
    with pytest.raises(ValueError, match="recursion through a -> b -> a"):
        S.worst_case("a", frames, {"a": {"b"}, "b": {"a"}})


def _gcc_callgraph() -> bool:
    if shutil.which("gcc") is None:
        return False
    version = subprocess.run(["gcc", "-dumpversion"], capture_output=True, text=True).stdout.strip()
    return bool(version) and int(version.split(".")[0]) >= 10


@pytest.mark.slow
def test_the_readmes_stack_table_is_the_call_graphs():
    """Every row of c/README.md's table within a quarter of what the command measures now
    (another GCC's frames differ by a few per cent: the quarter catches a working array
    added or removed, which moves the Kalman step by kilobytes), every public function
    over 40 bytes in the table, and the ones it leaves out at most 40 bytes."""
    if not _gcc_callgraph():
        pytest.skip("needs GCC 10 or later (-fcallgraph-info)")
    text = (REPO / "c" / "README.md").read_text()
    section = text[text.index("## Stack use"):]
    section = section[:section.index("\n## ", 1)]
    documented = {m.group(1): int(m.group(2).replace(",", ""))
                  for m in re.finditer(r"^\| `(aligner_[a-z0-9_]+)` \| ([\d,]+) \|", section, re.M)}
    measured = {name: depth for name, depth, _ in S.table()}
    assert measured and set(documented) <= set(measured), set(documented) - set(measured)
    for name, depth in measured.items():
        if name in documented:
            assert 0.75 * documented[name] <= depth <= 1.25 * documented[name], (name, depth, documented[name])
        else:
            assert depth <= 40, (name, depth)
    assert measured["aligner_kf_step"] > measured["aligner_runtime_step"] > 0
