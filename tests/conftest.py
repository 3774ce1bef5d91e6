"""Test isolation: every compiled library of a test session (the C runtime,
aligner.c_backend.build; the windowed method's JIT step, aligner.windowed) goes to one
temporary folder of the session, never to the user's ~/.cache/aligner nor to a folder
$ALIGNER_CACHE_DIR names outside the tests. Both builds read aligner.c_backend.cache_dir(),
which takes $ALIGNER_CACHE_DIR first; the variable is set in os.environ, so a CLI or
make run in a subprocess by a test inherits it. Within a session each library is
compiled once and shared by every test (the cache is keyed by source, compiler and
flags)."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def session_compile_cache(tmp_path_factory):
    """$ALIGNER_CACHE_DIR -> a folder of this session's temporary tree (pytest keeps the
    last few sessions' trees and removes older ones)."""
    cache = tmp_path_factory.mktemp("aligner-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ALIGNER_CACHE_DIR", str(cache))
        yield cache


@pytest.fixture(scope="session")
def aligner_stream_exe(tmp_path_factory):
    """c/'s aligner_stream (stream_helpers.build: make, strict flags, -O2), built once a
    session for every module that runs it; None without make or gcc."""
    from stream_helpers import build

    return build(tmp_path_factory.mktemp("aligner-stream"))
