"""The compiled helpers' instruction set ($ALIGNER_C_SIMD, aligner.core.cbuild.simd_flags):
the choice read from the environment, the baseline build for a compiler that refuses the
flags, and AVX2 builds giving the SSE2 builds' numbers bit for bit (AVX2 without FMA:
the same IEEE operations on wider vectors)."""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from aligner.core import cbuild

#: a small translation unit of the C runtime (no main: a shared library of it links)
SOURCE = ("aligner_earth.c",)


@pytest.mark.parametrize("value, want", [("none", ()), ("NONE", ()), ("avx2", cbuild.AVX2_FLAGS),
                                         (" avx2 ", cbuild.AVX2_FLAGS)])
def test_the_instruction_set_is_the_environments_choice(monkeypatch, value, want):
    monkeypatch.setenv(cbuild.SIMD_ENV, value)
    assert cbuild.simd_flags() == want


@pytest.mark.parametrize("value", [None, "", "auto"])
def test_auto_builds_for_avx2_where_the_processor_has_it(monkeypatch, value):
    if value is None:
        monkeypatch.delenv(cbuild.SIMD_ENV, raising=False)
    else:
        monkeypatch.setenv(cbuild.SIMD_ENV, value)
    assert cbuild.simd_flags() == (cbuild.AVX2_FLAGS if cbuild.cpu_has_avx2() else ())


def test_an_unknown_choice_is_refused_naming_the_variable(monkeypatch):
    monkeypatch.setenv(cbuild.SIMD_ENV, "avx512")
    with pytest.raises(ValueError, match=r"\$ALIGNER_C_SIMD='avx512' is not one of auto, avx2, none"):
        cbuild.simd_flags()


def test_a_compiler_refusing_the_simd_flags_gets_the_baseline_build(tmp_path, monkeypatch):
    """A $CC that fails on -mavx2 (as a compiler for another processor would): build() gives
    the baseline library (the cache name of the flags without them), and it loads."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    cc = tmp_path / "cc"
    cc.write_text(f'#!/bin/sh\nfor a in "$@"; do [ "$a" = -mavx2 ] && {{ echo "no avx2 here" >&2; exit 1; }}; done\n'
                  f'exec {gcc} "$@"\n')
    cc.chmod(0o755)
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv(cbuild.SIMD_ENV, "avx2")
    path = cbuild.build(SOURCE, "simdtest")
    units, headers = cbuild.source_files(SOURCE)
    assert path.name == f"libsimdtest-{cbuild.digest(str(cc), units, headers, cbuild.CFLAGS)}.so"
    ctypes.CDLL(str(path))
    assert sorted(p.name for p in (tmp_path / "cache").iterdir() if p.suffix == ".so") == [path.name]


#: every compiled path of a run: the differential method (Python with its generated kernels
#: and batch strapdown, the C backend), the Kalman filter (Python steps, C), imu, windowed,
#: and one record read from CSV files (the compiled CSV parse, the glitch screen's scores,
#: the diagnostics' loops); each result whole, series included, but its provenance
RUN = textwrap.dedent("""
    import json, sys, tempfile, warnings
    from pathlib import Path
    warnings.simplefilter("ignore")
    import aligner
    from aligner.sim.simulator import simulate
    from benchmarks.harness import write_record
    sim = simulate("S2", heading_deg=30, grade="tactical", duration_s=30, rate_hz=100, seed=4)
    runs = [("differential", {}), ("differential", {"backend": "c"}), ("kalman", {}),
            ("kalman", {"backend": "c"}), ("imu", {}), ("windowed", {})]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        m, s = write_record(Path(tmp), sim)
        for i, (method, kw) in enumerate(runs + [("differential", {"backend": "c"})]):
            data = (str(m), str(s)) if i == len(runs) else (sim.master, sim.slave)
            d = aligner.estimate(*data, method=method, **kw).to_dict(include_series=True)
            d.pop("provenance", None)
            out[f"{i} {method} {kw}"] = d
    sys.stdout.write(json.dumps(out, sort_keys=True, default=str))
""")


@pytest.mark.slow
def test_avx2_builds_give_the_sse2_builds_numbers_bit_for_bit(tmp_path):
    """The same runs in two processes, one with every library built for SSE2 and one for
    AVX2 (each its own cache): the same JSON text, every float written to the bit (repr).
    Where this processor has no AVX2 the AVX2 build could not run: skipped."""
    if not cbuild.cpu_has_avx2() or shutil.which("gcc") is None:
        pytest.skip("needs an x86-64 processor with AVX2 and gcc")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    texts = []
    for choice in ("none", "avx2"):
        env = {**os.environ, cbuild.SIMD_ENV: choice, "ALIGNER_CACHE_DIR": str(tmp_path / choice),
               "ALIGNER_JIT_OPT": os.environ.get("ALIGNER_JIT_OPT", "-O0"), "CC": "gcc"}
        env.pop("ALIGNER_C_LIBRARY", None)
        proc = subprocess.run([sys.executable, "-c", RUN], cwd=root, env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        texts.append(proc.stdout)
    built = [sorted(p.name for p in (tmp_path / c).iterdir() if p.suffix == ".so") for c in ("none", "avx2")]
    assert built[0] and len(built[0]) == len(built[1]) and not set(built[0]) & set(built[1]), built
    # the C runtime among them, unless a checkout's `make c` library stands in for it
    # (aligner.core.cbuild.library_path)
    prebuilt = cbuild.source_dir(cbuild.SOURCE_PACKAGES[0]) / "build" / "libaligner_runtime.so"
    assert prebuilt.exists() or all(any(n.startswith("libaligner_runtime-") for n in b) for b in built), built
    assert len(texts[0]) > 100_000 and texts[0] == texts[1]
