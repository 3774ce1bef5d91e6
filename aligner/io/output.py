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
- `staged_outputs()`: every output of one run committed together. Inside the block,
  `stage.file(path)` and `stage.folder(path)` give temporary names beside each output;
  only when the whole block completes are they moved into place, so a run that fails
  (an error, a full disk, Ctrl-C, SIGTERM) leaves none of its outputs, not the ones it
  wrote first.
- `check_outputs(..., inputs=...)` also refuses an output that is one of the run's
  inputs, and a file name written as a folder (`--out newdir/`).
- `terminate_as_interrupt()`: SIGTERM raises like Ctrl-C, so the temporary files of a
  killed run are removed on the way out.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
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
    if str(path).endswith((os.sep, "/")):   # Path() drops the slash: "newdir/" would write a file "newdir"
        raise OutputError(path, f"names a folder; expected a file name (e.g. {str(path).rstrip('/' + os.sep)}/result.json)")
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


def check_outputs(files=(), folders=(), *, force: bool = False, inputs=()) -> None:
    """Check every output of one run before any work: `files` (paths, None skipped) with
    check_file, `folders` ((path, glob pattern of the files it will hold), path None
    skipped) with check_dir; OutputError also when two outputs name one file, or an
    output is one of the run's `inputs` (paths, None skipped; a folder input also
    refuses an output inside it only when they are the same path), --force or not."""
    read = {}
    for path in inputs:
        if path is not None and Path(path).exists():
            read[Path(path).resolve()] = str(path)
    seen: dict[Path, str] = {}
    for path in files:
        if path is None:
            continue
        p = check_file(path, force=force)
        key = p.resolve()
        if key in read and p.is_file():
            raise OutputError(path, f"is an input of this run ({read[key]!r}); "
                              "writing it would destroy the data: give another output name")
        if key in seen:
            raise OutputError(path, f"named twice as an output (also as {seen[key]!r})")
        seen[key] = str(path)
    for path, pattern in folders:
        if path is not None:
            if Path(path).resolve() in read:
                raise OutputError(path, f"is an input of this run ({read[Path(path).resolve()]!r}); "
                                  "give another output folder")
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


class Stage:
    """The outputs of one run, staged beside their final names (see staged_outputs)."""

    def __init__(self) -> None:
        self._files: list[tuple[Path, Path]] = []      # (temporary, final)
        self._folders: list[tuple[Path, Path]] = []

    def file(self, path) -> str:
        """A temporary file name beside `path` to write the output to; a device or FIFO
        (/dev/stdout) is given back as it is (written in place, not staged)."""
        p = Path(path)
        if p.exists() and not p.is_file() and not p.is_dir():
            return str(p)
        folder = p.parent if str(p.parent) else Path(".")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
        except OSError as exc:
            raise _error(p, exc) from None
        os.close(fd)
        self._files.append((Path(tmp), p))
        return tmp

    def folder(self, path) -> str:
        """A temporary folder beside `path` whose files are moved into `path` (created if
        missing) at the end."""
        p = Path(path)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent))
        except OSError as exc:
            raise _error(p, exc) from None
        self._folders.append((tmp, p))
        return str(tmp)

    def final_name(self, path) -> str:
        """The output name a staged temporary path (or a file inside a staged folder)
        stands for; any other path as it is."""
        p = Path(path)
        for tmp, final in self._files:
            if p == tmp:
                return str(final)
        for tmp, final in self._folders:
            if p == tmp or tmp in p.parents:
                return str(final / p.relative_to(tmp))
        return str(path)

    def commit(self) -> None:
        """Move every staged output into place (os.replace each: the renames, not the
        writing, are all that happens here)."""
        done: list[Path] = []
        try:
            for tmp, final in self._files:
                os.chmod(tmp, 0o666 & ~_umask())
                os.replace(tmp, final)
                done.append(final)
            for tmp, final in self._folders:
                final.mkdir(exist_ok=True)
                for f in sorted(tmp.iterdir()):
                    os.replace(f, final / f.name)
                    done.append(final / f.name)
        except OSError as exc:
            for f in done:              # all or nothing: take back what was moved
                _unlink(str(f))
            self.discard()
            raise _error(final, exc) from None
        self.discard()

    def discard(self) -> None:
        """Remove every temporary file and folder still staged."""
        for tmp, _ in self._files:
            _unlink(str(tmp))
        for tmp, _ in self._folders:
            shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def staged_outputs():
    """Yield a Stage; when the block completes every staged output is moved into place,
    and on any error (or KeyboardInterrupt, or SIGTERM under terminate_as_interrupt)
    every staged file is removed and no output of the run appears."""
    stage = Stage()
    try:
        yield stage
    except OutputError as exc:
        stage.discard()
        raise OutputError(stage.final_name(exc.path), exc.detail) from None   # the user's name, not the staging one
    except BaseException:
        stage.discard()
        raise
    stage.commit()


def terminate_as_interrupt() -> None:
    """Make SIGTERM raise KeyboardInterrupt (as Ctrl-C does), so that the cleanup of
    atomic_file, atomic_dir and staged_outputs runs when a run is killed. Only in the
    main thread (signal handlers can be set nowhere else)."""
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_interrupt)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _unlink(tmp: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
