"""Test isolation: every compiled library of a test session (the C runtime,
aligner.runtime.c_backend.build; the windowed method's JIT step, aligner.runtime.casadi_jit) goes to a
folder the tests own, never to the user's ~/.cache/aligner nor to a folder
$ALIGNER_CACHE_DIR names outside the tests. Both builds read aligner.runtime.c_backend.cache_dir(),
which takes $ALIGNER_CACHE_DIR first; the variable is set in os.environ, so a CLI or
make run in a subprocess by a test inherits it.

The folder is pytest's own cache of this checkout (.pytest_cache/d/aligner-build), so a
developer's second run of the fast tier loads what the first compiled (the windowed JIT
takes 30-50 s per set of unknowns on a loaded 2-core machine) instead of compiling it
again; `pytest --cache-clear` starts it empty, and with the cache provider off
(`-p no:cacheprovider`) it is a temporary folder of the session. Sharing it between runs
is sound because every library in it is keyed by the hash of its source, compiler and
flags: an edited source is a new key, never a stale library. A fresh clone (CI) starts
empty and compiles everything. The session builds the windowed JIT at -O0
($ALIGNER_JIT_OPT, unless set), a fifth of the default -O1's build time for the same
numbers bit for bit (tests/test_windowed.py compares the two builds); the -O0 step runs
slower, so a warm cache runs the windowed tests faster with ALIGNER_JIT_OPT=-O1."""
from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def session_compile_cache(request, tmp_path_factory):
    """$ALIGNER_CACHE_DIR -> .pytest_cache/d/aligner-build of this checkout, or a folder of
    this session's temporary tree when pytest's cache provider is off."""
    store = getattr(request.config, "cache", None)
    cache = store.mkdir("aligner-build") if store is not None else tmp_path_factory.mktemp("aligner-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ALIGNER_CACHE_DIR", str(cache))
        # the windowed JIT built at -O0: a fifth of -O1's build time (30-50 s per set of
        # unknowns on a loaded 2-core machine), the same numbers bit for bit
        # (tests/test_windowed.py compares the two builds; users get -O1)
        # (a level set in the environment is kept: -O1 runs the warm fast tier faster)
        mp.setenv("ALIGNER_JIT_OPT", os.environ.get("ALIGNER_JIT_OPT") or "-O0")
        yield cache


@pytest.fixture(scope="session")
def aligner_stream_exe(tmp_path_factory):
    """c/'s aligner_stream (stream_helpers.build: make, strict flags, -O2), built once a
    session for every module that runs it; None without make or gcc."""
    from stream_helpers import build

    return build(tmp_path_factory.mktemp("aligner-stream"))
