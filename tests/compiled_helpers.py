"""Shared by the tests of the package's compiled helpers (aligner.core.cbuild.CompiledLibrary
users): the helper's library built afresh, or the test skipped where no C compiler is."""
from __future__ import annotations

import pytest


def built_library(module):
    """module.library() after module.forget_library() (a build with this process's $CC),
    or pytest.skip when it cannot be built."""
    module.forget_library()
    lib = module.library()
    if lib is None:
        pytest.skip(f"{module.__name__}: the compiled helper could not be built (no C compiler)")
    return lib
