"""The CSV reader's numbers parsed by one compiled pass over a block of data lines
(c/aligner_csv_floats.c, built and cached by aligner.core.cbuild on first use): every
field of the plain decimal form (sign, digits, a point, an exponent; spaces around),
correctly rounded as Python's float() rounds it: up to 19 digits within 27 decades (a
written record's fields) by one x87 extended operation, the rest and the few midpoints
that operation cannot settle by glibc's strtod. Anything else (a field count that
differs, 'nan', 'inf', an empty field, a value beyond the doubles), or no compiler, or a
build whose long double is not the x87 format: None, and aligner.io.csv_files parses the
block as before (pyarrow, loadtxt, the line-by-line parser that names the file, column
and line of a bad field)."""
from __future__ import annotations

import ctypes

import numpy as np

from ..core import cbuild

SOURCES = ("aligner_csv_floats.c",)
NAME = "aligner_csv_floats"


def declare(lib: ctypes.CDLL) -> None:
    """The argtypes and restypes of the library's functions."""
    lib.aligner_csv_floats.argtypes = [ctypes.c_char_p, ctypes.c_long, ctypes.c_long, ctypes.c_long,
                                       ctypes.c_char_p, ctypes.POINTER(ctypes.c_double)]
    lib.aligner_csv_floats.restype = ctypes.c_int


_LIBRARY = cbuild.CompiledLibrary(SOURCES, NAME, declare)
#: the loaded library (built or taken from the cache on first use), or None when it
#: cannot be built (no C compiler, a failed build)
library = _LIBRARY.get
#: drop the loaded (or failed) library, so that the next call tries to build it again
forget_library = _LIBRARY.forget


def parse(text: bytes, n: int, width: int, idx: list[int]) -> np.ndarray | None:
    """(len(idx), n) the fields idx (0-based, increasing) of the n '\\n'-separated lines
    `text`, each of `width` comma-separated fields, one row per column; None when the
    compiled pass cannot give every one of them (module docstring) or is not built."""
    lib = library() if n > 0 and width > 0 and idx else None
    if lib is None or len(set(idx)) != len(idx) or list(idx) != sorted(idx) or idx[-1] >= width or idx[0] < 0:
        return None
    wanted = bytearray(width)
    for j in idx:
        wanted[j] = 1
    out = np.empty((len(idx), n))
    rc = lib.aligner_csv_floats(text, len(text), n, width, bytes(wanted),
                                out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    return out if rc == 0 else None
