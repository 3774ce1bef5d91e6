"""Writing output files safely: paths checked before any work, files written atomically.

- `check_outputs(files, folders, force=...)`, `check_file(path, force=...)`,
  `check_dir(path, names, force=...)`: raise OutputError
  before anything is computed when an output cannot be written (its folder missing, a
  file where a folder should be, no write permission, a read-only file system) or
  would overwrite an existing file without `force`.
- `atomic_file(path)`: a context manager giving a file object on a temporary file in
  the same folder, renamed over `path` (os.replace, atomic on POSIX) only when the
  block completes; on any error the temporary file is removed, so a full disk (ENOSPC)
  or a file-size limit (EFBIG) never leaves a truncated output behind, and the error
  is raised as OutputError naming the file. A device or FIFO (/dev/stdout) is written in
  place.
- `atomic_dir(path)`: the same for a folder of files written by someone else (the
  figures): they are written to a temporary folder beside it and moved in at the end.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path


class OutputError(Exception):
    """An output that cannot be written. str(err) is "path: detail"."""

    def __init__(self, path, detail: str) -> None:
        self.path = str(path)
        self.detail = detail
        super().__init__(f"{self.path}: {detail}")


def _nearest_existing(p: Path) -> Path:
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_writable_folder(path: Path, folder: Path, *, create: bool) -> None:
    if not folder.exists():
        if not create:
            raise OutputError(path, f"the folder {str(folder)!r} does not exist")
        folder = _nearest_existing(folder)
    if not folder.is_dir():
        raise OutputError(path, f"{str(folder)!r} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(path, f"cannot write in the folder {str(folder)!r} (no permission, or a "
                          "read-only file system)")


def check_file(path, *, force: bool = False, option: str = "--force") -> Path:
    """Check that the file `path` can be written; return it as a Path.

    Raises OutputError when it is a folder, its folder does not exist or cannot be
    written, or it exists and force is False (the message names `option`).
    """
    p = Path(path)
    if p.is_dir():
        raise OutputError(p, "is a folder; expected a file name")
    _check_writable_folder(p, p.parent if str(p.parent) else Path("."), create=False)
    if p.is_file() and not force:  # a device or FIFO (/dev/null, /dev/stdout) is no file to keep
        raise OutputError(p, f"exists; give {option} to overwrite it")
    return p


def check_dir(path, names=(), *, force: bool = False, pattern: str | None = None,
              option: str = "--force") -> Path:
    """Check that the folder `path` can be created (with its parents) or written; return it.

    Raises OutputError when it is a file, cannot be written, or, without force, already
    holds one of the files `names` or any file matching the glob `pattern`.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(p, "is a file; expected a folder")
    _check_writable_folder(p, p, create=True)
    if p.is_dir() and not force:
        existing = [n for n in names if (p / n).exists()]
        if pattern:
            existing += sorted(q.name for q in p.glob(pattern))
        if existing:
            shown = ", ".join(existing[:3]) + (" ..." if len(existing) > 3 else "")
            raise OutputError(p, f"already holds {shown}; give {option} to overwrite")
    return p


def check_outputs(files=(), folders=(), *, force: bool = False) -> None:
    """Check every output of one run before any work: `files` (paths, None skipped) with
    check_file, `folders` ((path, glob pattern of the files it will hold), path None
    skipped) with check_dir; OutputError also when two outputs name one file."""
    seen: dict[Path, str] = {}
    for path in files:
        if path is None:
            continue
        p = check_file(path, force=force)
        key = p.resolve()
        if key in seen:
            raise OutputError(path, f"named twice as an output (also as {seen[key]!r})")
        seen[key] = str(path)
    for path, pattern in folders:
        if path is not None:
            check_dir(path, pattern=pattern, force=force)


def _error(path, exc: OSError) -> OutputError:
    return OutputError(path, f"cannot write: {exc.strerror or exc}")


@contextlib.contextmanager
def atomic_file(path, mode: str = "w", *, encoding: str | None = "utf-8", newline: str | None = None):
    """Yield a file object writing to a temporary file beside `path`; on success the
    file replaces `path` at once, on any error it is removed (OSError -> OutputError)."""
    p = Path(path)
    if p.exists() and not p.is_file() and not p.is_dir():
        # a device or FIFO (/dev/stdout, a pipe): written in place, never replaced
        try:
            with open(p, mode, encoding=None if "b" in mode else encoding,
                      newline=None if "b" in mode else newline) as fh:
                yield fh
        except OSError as exc:
            raise _error(p, exc) from None
        return
    folder = p.parent if str(p.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise _error(p, exc) from None
    binary = "b" in mode
    try:
        with os.fdopen(fd, mode, encoding=None if binary else encoding,
                       newline=None if binary else newline) as fh:
            yield fh
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except OSError as exc:
        _unlink(tmp)
        raise _error(p, exc) from None
    except BaseException:
        _unlink(tmp)
        raise


def write_text(path, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically."""
    with atomic_file(path) as fh:
        fh.write(text)


@contextlib.contextmanager
def atomic_dir(path):
    """Yield a temporary folder beside `path`; on success every file in it is moved
    into `path` (created if missing), each by os.replace; on any error it is removed."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent))
    except OSError as exc:
        raise _error(p, exc) from None
    try:
        yield tmp
        p.mkdir(exist_ok=True)
        for f in sorted(tmp.iterdir()):
            os.replace(f, p / f.name)
    except OSError as exc:
        raise _error(p, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _unlink(tmp: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
