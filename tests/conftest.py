"""Test isolation: every compiled library of a test session (the C runtime,
aligner.runtime.c_backend.build; the windowed method's JIT step, aligner.runtime.casadi_jit) goes to a
folder the tests own, never to the user's ~/.cache/aligner nor to a folder
$ALIGNER_CACHE_DIR names outside the tests. Both builds read aligner.core.cbuild.cache_dir(),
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
slower, so a warm cache runs the windowed tests faster with ALIGNER_JIT_OPT=-O1.

Under pytest-xdist (pyproject.toml's addopts: `--numprocesses=auto`) every worker is a process
with its own session: the folder is the same for all of them (pytest's cache, or the
run's shared temporary root), and two workers wanting the same library build it once
(aligner.core.cbuild.build_lock: the second waits, then loads it; the library is
written to a temporary name and renamed, so nobody reads half of one). aligner_stream is
built once a run the same way. Each worker keeps BLAS to one thread (one process per
core already; two OpenBLAS threads per worker on two cores spin against each other)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

#: the xdist worker's name (gw0, gw1, ...), None in a run without workers
WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if WORKER:
    # one BLAS/OpenMP thread per worker (the workers are one process per core); the
    # variables reach the subprocesses tests start, threadpool_limits the libraries
    # numpy has loaded already
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=int(os.environ["OPENBLAS_NUM_THREADS"] or 1))


def pytest_addoption(parser, pluginmanager):
    """Without pytest-xdist (`-p no:xdist`, or not installed) pyproject.toml's
    `--numprocesses=auto --dist=loadscope` would be unknown options: accept them (and
    ignore them: one process runs the tests)."""
    if not pluginmanager.has_plugin("xdist"):
        group = parser.getgroup("xdist", "pytest-xdist is off: these are accepted and ignored")
        group.addoption("--numprocesses", dest="numprocesses", default=None)
        group.addoption("--dist", dest="dist", default="no")


def run_root(tmp_path_factory) -> Path:
    """A temporary folder every process of this run shares: the xdist workers' common
    parent (each worker's basetemp is ROOT/popen-gwN), else the session's basetemp."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if WORKER else base


@pytest.fixture(scope="session", autouse=True)
def session_compile_cache(request, tmp_path_factory):
    """$ALIGNER_CACHE_DIR -> .pytest_cache/d/aligner-build of this checkout, or a folder of
    this run's temporary tree (run_root: shared by the xdist workers) when pytest's cache
    provider is off."""
    store = getattr(request.config, "cache", None)
    if store is not None:
        cache = store.mkdir("aligner-build")
    else:
        cache = run_root(tmp_path_factory) / "aligner-cache"
        cache.mkdir(exist_ok=True)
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
    run (by the first xdist worker that needs it; the others wait for it) for every
    module that runs it; None without make or gcc."""
    from stream_helpers import build

    from aligner.core.cbuild import build_lock

    folder = run_root(tmp_path_factory) / "aligner-stream"
    with build_lock(folder):
        exe = folder / "aligner_stream"
        if exe.exists():
            return exe
        folder.mkdir(exist_ok=True)
        return build(folder)
