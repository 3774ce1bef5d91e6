"""The C API attack harness (tests/c_api_attack.c) against both C runtimes: bad configs,
NULL pointers, bad samples (NaN, inf, 1e300, absurd values, zero / negative / tiny / huge
time steps) in every field; each refused with an error code that says what is wrong and
with the state left byte for byte unchanged, and the good samples after them giving bit
for bit the clean run's estimates. Compiled with the strict flags from the library's
sources (aligner.runtime.c_backend.RUNTIME_SOURCES), run natively and under valgrind memcheck."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from aligner.core import cbuild
from aligner.runtime import c_backend as CB

HARNESS = Path(__file__).with_name("c_api_attack.c")


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to build the attack harness")
    exe = tmp_path_factory.mktemp("attack") / "c_api_attack"
    units, _ = cbuild.source_files(CB.RUNTIME_SOURCES)
    includes = [f"-I{cbuild.source_dir(p)}" for p in cbuild.SOURCE_PACKAGES]
    cmd = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", *includes,
           str(HARNESS), *map(str, units), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_attack_harness_passes(harness):
    proc = subprocess.run([str(harness)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert "all" in proc.stdout and "checks passed" in proc.stdout, proc.stdout


@pytest.mark.slow  # over a second: the fast tier stays under two minutes
def test_attack_harness_under_valgrind(harness):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed (.ci/run installs it)")
    proc = subprocess.run(["valgrind", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=all",
                           "--track-origins=yes", str(harness)], capture_output=True, text=True)
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-3000:])
    assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-3000:]
