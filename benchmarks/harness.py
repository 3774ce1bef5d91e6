"""Sections of a Markdown page that a script writes: between two marker comments.

    splice(path, section, begin, end)  # write `section` (which starts with `begin` and
                                       # ends with `end`) over the old one, or append it
    section_of(text, begin, end)       # the current section, markers included (None if absent)
    made_at(command)                   # "made at commit <sha> by `<command>`", for the
                                       # expensive sections that are not re-made by a test

One splicer for every generator (benchmarks/monte_carlo.py, benchmarks/px4_ekf2_report.py,
benchmarks/published_numbers.py); docs/published-numbers.md lists what each writes.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the folders whose code makes the numbers: a change there not yet committed is said
CODE = ("aligner", "benchmarks", "derive", "generated", "c")


def section_of(text: str, begin: str, end: str) -> str | None:
    """The section of `text` from `begin` to `end` (both included), or None without both."""
    if begin not in text or end not in text:
        return None
    a = text.index(begin)
    return text[a:text.index(end, a) + len(end)]


def splice(path, section: str, begin: str, end: str) -> None:
    """Write `section` (begin ... end) into the page `path` in place of its old section, or
    at its end when the page has none (a missing page is created)."""
    path = Path(path)
    section = section.rstrip("\n")
    if not (section.startswith(begin) and section.endswith(end)):
        raise ValueError(f"a section for {path} must run from {begin!r} to {end!r}")
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    old = section_of(text, begin, end)
    if old is not None:
        text = text.replace(old, section, 1)
    else:
        text = text.rstrip("\n") + ("\n\n" if text else "") + section + "\n"
    path.write_text(text, encoding="utf-8")


def commit() -> str:
    """The repository's HEAD (short sha), with "+uncommitted" when the code folders
    (CODE) have changes not committed; "unknown" outside a git checkout."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *CODE], cwd=REPO, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("+uncommitted" if dirty else "")


def made_at(command: str) -> str:
    """The stamp line of an expensive section: made at commit <sha> by `<command>`."""
    return f"Made at commit {commit()} by `{command}`."
