"""The compile cache ($ALIGNER_CACHE_DIR) shared by processes: two processes that want the
same library at once (two pytest-xdist workers, two users' runs) compile it once
(aligner.core.cbuild.build_lock), and the library appears whole or not at all."""
from __future__ import annotations

import ctypes
import shutil
from concurrent.futures import ThreadPoolExecutor

import pytest

from aligner.runtime import c_backend as CB

#: a small translation unit of the C runtime (no main: a shared library of it links)
SOURCE = ("aligner_earth.c",)

def _logging_cc(tmp_path, seconds: float):
    """A $CC that logs each call, waits `seconds` (a build long enough for the other
    process to want the same library meanwhile), then runs gcc."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    log = tmp_path / "cc.log"
    cc = tmp_path / "cc"
    cc.write_text(f'#!/bin/sh\necho "$@" >> {log}\nsleep {seconds}\nexec {gcc} "$@"\n')
    cc.chmod(0o755)
    return cc, log


@pytest.mark.slow
def test_two_builds_of_one_library_at_once_compile_it_once(tmp_path, monkeypatch):
    """Two builds of the same library start together (two threads: flock's lock belongs to
    the open file, so two opens conflict as two processes' do): the compiler runs once
    (the second waits on the lock, then finds the library), both get the same path, and
    it loads. Without the lock both compile (two log lines)."""
    cc, log = _logging_cc(tmp_path, 0.5)
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    with ThreadPoolExecutor(2) as pool:
        paths = set(pool.map(lambda _: CB.build(SOURCE, "cachetest"), range(2)))
    assert len(paths) == 1, paths
    assert len(log.read_text().splitlines()) == 1
    ctypes.CDLL(str(paths.pop()))
    # nothing else in the cache but the library and its lock file (no temporary left)
    names = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(names) == 2 and names[1] == names[0] + ".lock", names


def test_a_failed_build_leaves_no_library_behind(tmp_path, monkeypatch):
    """A compiler that fails: RuntimeError with its output, and neither the library nor
    a temporary file in the cache (the next run builds again, not a half library)."""
    cc = tmp_path / "cc"
    cc.write_text('#!/bin/sh\necho "no such luck" >&2\nexit 1\n')
    cc.chmod(0o755)
    monkeypatch.setenv("ALIGNER_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    with pytest.raises(RuntimeError, match="no such luck"):
        CB.build(SOURCE, "cachetest")
    # a lock file per build tried (the baseline one too after the SIMD build failed), nothing else
    suffixes = [p.suffix for p in (tmp_path / "cache").iterdir()]
    assert suffixes and set(suffixes) == {".lock"}, suffixes
