"""What the command line says when something fails: clean one-line messages, and a log
file holding the traceback of an internal error.

- `message(exc)`: the text of a bad-input, setting or output error for the user, with
  numpy scalar reprs (``np.float64(nan)``) shown as plain numbers and an OSError's file
  named.
- `write_log(exc, argv)`: write the traceback (and the command line) to a log file in
  ALIGNER_LOG_DIR (default: the system's temporary folder) and return its path.
- `summary(exc)`: one line naming the exception, for the internal-error message.
- `show_warnings_as(name)`: warnings printed as one plain line each.
"""
from __future__ import annotations

import os
import re
import sys
import tempfile
import time
import traceback
import warnings

_NUMPY_SCALAR = re.compile(r"np\.(?:float|int|uint|bool_?|complex)\d*\((?P<v>[^()]*)\)")


def plain(text: str) -> str:
    """`text` with numpy scalar reprs such as np.float64(nan) replaced by their value."""
    return _NUMPY_SCALAR.sub(lambda m: m["v"], text)


def message(exc: BaseException) -> str:
    """A user-facing message for a bad-input, setting or output error."""
    if isinstance(exc, OSError):
        what = exc.strerror or str(exc)
        return plain(f"{exc.filename}: {what}" if exc.filename is not None else what)
    return plain(str(exc))


def show_warnings_as(name: str) -> None:
    """Print every warning (aligner.records.plausibility's, the simulator's) as one line
    "name: warning: text" on stderr, without the source line Python adds."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{name}: warning: {plain(str(message))}", file=sys.stderr if file is None else file)

    warnings.showwarning = show


def summary(exc: BaseException) -> str:
    first = (str(exc).strip().splitlines() or [""])[0]
    return plain(f"{type(exc).__name__}: {first}" if first else type(exc).__name__)


def write_log(exc: BaseException, argv) -> str:
    """Write the traceback of `exc` and the command line to a new log file; its path
    (or a note when no log could be written)."""
    folder = os.environ.get("ALIGNER_LOG_DIR") or tempfile.gettempdir()
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    text = (f"aligner {' '.join(map(str, argv))}\n"
            f"python {sys.version.split()[0]}\n\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    try:
        fd, path = tempfile.mkstemp(prefix=f"aligner-{stamp}-", suffix=".log", dir=folder)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as err:
        return f"<no log: cannot write in {folder}: {err.strerror}>"
    return path
