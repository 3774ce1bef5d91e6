"""The documentation's cross-references hold: every "docs/formulation.md section N" the
repository cites names a section docs/formulation.md has, every relative link of the
pages and the README reaches a file (and a heading, when it names one), docs/index.md
maps every page, and the defaults the method pages quote are the settings' own.

The design lives in docs/ (not in the wheel: nothing in the package reads it), so the
citations must point there, never to a copy outside the repository."""
from __future__ import annotations

import os
import re
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
FORMULATION = DOCS / "formulation.md"

SOURCE_SUFFIXES = {".py", ".md", ".c", ".h"}

NUM = r"\d+(?:\.\d+)*"
CITATION = re.compile(r"formulation\.md\s+sections?\s+(" + NUM + r"(?:\s*(?:,|-|and)\s*" + NUM + r")*)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def repo_files() -> list[Path]:
    """The repository's .py/.md/.c/.h files, without hidden folders (.git, .venv, caches)
    and build output (pruned, not walked)."""
    out = []
    for top, dirs, files in os.walk(ROOT):
        dirs[:] = [d for d in dirs if not (d.startswith(".") or d in ("build", "dist", "__pycache__")
                                           or d.endswith(".egg-info"))]
        out += [Path(top) / f for f in files if Path(f).suffix in SOURCE_SUFFIXES]
    return sorted(out)


def prose_lines(text: str, code_spans: bool = False):
    """(line number, line) outside fenced code blocks, with inline code spans blanked
    (kept with code_spans=True: a heading's anchor is made of them too)."""
    fenced = False
    for i, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            yield i, line if code_spans else re.sub(r"`[^`]*`", "``", line)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    h = re.sub(r"`", "", heading.strip().lower())
    h = re.sub(r"[^\w\- ]", "", h)
    return h.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a markdown file's headings (repeated headings get -1, -2, ...)."""
    seen: Counter = Counter()
    out = set()
    for _, line in prose_lines(path.read_text(encoding="utf-8"), code_spans=True):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            s = slug(m.group(1))
            out.add(s if not seen[s] else f"{s}-{seen[s]}")
            seen[s] += 1
    return out


def formulation_sections() -> set[str]:
    """The numbers of docs/formulation.md's sections and subsections ("4", "4.2")."""
    out = set()
    for _, line in prose_lines(FORMULATION.read_text(encoding="utf-8")):
        m = re.match(r"^#{2,3}\s+(" + NUM + r")\.?\s", line)
        if m:
            out.add(m.group(1))
    return out


def cited_sections(spec: str) -> list[str]:
    """"1-2" -> ["1", "2"], "7, 8" -> ["7", "8"], "5 and 6" -> ["5", "6"], "4.2" -> ["4.2"]."""
    out = []
    for part in re.split(r"\s*(?:,|and)\s*", spec):
        if "-" in part:
            lo, hi = (int(x) for x in part.split("-"))
            out += [str(n) for n in range(lo, hi + 1)]
        elif part:
            out.append(part)
    return out


def rel(p: Path) -> str:
    return p.relative_to(ROOT).as_posix()


def test_formulation_has_its_sections():
    # the page's own numbering, 1 to 8 with 4.1-4.4: a parse that found none would pass
    # every citation check below vacuously
    assert {"1", "2", "3", "4", "4.1", "4.2", "4.3", "4.4", "5", "6", "7", "8"} <= formulation_sections()


def test_every_formulation_citation_names_a_section_that_exists():
    sections = formulation_sections()
    bad, found = [], 0
    for p in repo_files():
        text = p.read_text(encoding="utf-8", errors="replace")
        for m in CITATION.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            for n in cited_sections(m.group(1)):
                found += 1
                if n not in sections:
                    bad.append(f"{rel(p)}:{line}: formulation.md section {n} (sections: {sorted(sections)})")
    assert found > 100, "the citation pattern matched (almost) nothing"   # ~200 today
    assert not bad, "\n".join(bad)


def test_citations_point_into_the_repository():
    """Outside docs/ (where the page is a neighbour), the page is cited by its path in
    the repository, with a section: "docs/formulation.md section N"; generated/ too,
    whose banners derive/codegen.py writes."""
    bad = []
    for p in repo_files():
        r = rel(p)
        text = p.read_text(encoding="utf-8", errors="replace")
        for m in re.finditer(r"shared/" + "design", text):      # (split: not a hit on itself)
            bad.append(f"{r}:{text.count(chr(10), 0, m.start()) + 1}: cites the design outside the repository")
        # derive/codegen.py writes the banner's template ("section {n}"), not a citation
        if r.startswith("docs/") or r in ("tests/test_docs_links.py", "derive/codegen.py"):
            continue
        for m in re.finditer(r"formulation\.md", text):
            line = text.count("\n", 0, m.start()) + 1
            if text[max(0, m.start() - 5):m.start()] != "docs/":
                bad.append(f"{r}:{line}: cite it as docs/formulation.md section N")
            # a section number follows, or the page is a link's target or text as a whole
            elif not re.match(r"formulation\.md(\s+sections?\s+\d|[\])#])", text[m.start():m.start() + 40]):
                bad.append(f"{r}:{line}: name the section: docs/formulation.md section N")
    assert not bad, "\n".join(bad)


def markdown_pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md")) + [ROOT / "README.md"]


def test_every_relative_link_resolves():
    bad, found = [], 0
    for page in markdown_pages():
        for i, line in prose_lines(page.read_text(encoding="utf-8")):
            for m in LINK.finditer(line):
                target = m.group(1) or m.group(2)
                if re.match(r"^[a-z][a-z0-9+.-]*:", target):      # http:, https:, mailto:
                    continue
                found += 1
                path, _, anchor = target.partition("#")
                dest = (page.parent / path).resolve() if path else page
                where = f"{rel(page)}:{i}: {target}"
                if not dest.exists():
                    bad.append(f"{where}: no such file")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    bad.append(f"{where}: no heading with that anchor in {rel(dest)}")
    assert found > 50, "the link pattern matched (almost) nothing"
    assert not bad, "\n".join(bad)


def test_index_maps_every_page():
    index = DOCS / "index.md"
    linked = set()
    for _, line in prose_lines(index.read_text(encoding="utf-8")):
        for m in LINK.finditer(line):
            target = (m.group(1) or m.group(2)).partition("#")[0]
            if target:
                linked.add((index.parent / target).resolve())
    missing = [rel(p) for p in sorted(DOCS.rglob("*.md")) if p != index and p.resolve() not in linked]
    assert not missing, f"docs/index.md does not list: {missing}"


@pytest.mark.parametrize("method", ["differential", "windowed", "imu", "kalman"])
def test_method_page_quotes_the_settings_defaults(method):
    """A method page writes "`name` (default `value`)": the name must be a setting of the
    method and the value its default, as `aligner estimate --list-settings` has it."""
    from aligner.estimators.registry import describe

    defaults = {row["name"]: row["default"] for row in describe(method)}
    page = DOCS / "methods" / f"{method}.md"
    quoted = re.findall(r"`(\w+)`\s+\(default\s+`([^`]*)`", page.read_text(encoding="utf-8"))
    assert len(quoted) >= 10, f"{rel(page)} quotes (almost) no defaults"
    bad = []
    for name, value in quoted:
        if name not in defaults:
            bad.append(f"{name}: not a setting of method {method}")
            continue
        d = defaults[name]
        if value != (d if isinstance(d, str) else repr(d)):
            bad.append(f"{name}: the page says {value}, the default is {d!r}")
    assert not bad, f"{rel(page)}:\n" + "\n".join(bad)


#: a dotted path into the package as the docs and docstrings name it (aligner.io.ulog,
#: aligner.estimators.kalman.filter.run)
DOTTED = re.compile(r"\baligner(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
#: dotted names that are not paths: prefixes of constant families and dataclass fields
#: set per instance (hasattr on the class cannot see them)
NOT_PATHS = ("aligner.core.columns.OBSERVABLE_", "aligner.core.columns.RESULT_", "aligner.core.data.ImuData.names",
             "aligner.core.data.MasterData.names", "aligner.estimators.segments.SegmentEstimate.information")


def dotted_resolves(name: str) -> bool:
    """True when `name` is a module of the package, or an attribute reached from one."""
    import importlib

    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_dotted_path_in_docs_and_docstrings_resolves():
    """A page or docstring that names aligner.x.y names a module or attribute that exists:
    the package's layout moves code between modules, and a stale path sends a reader
    nowhere. (The generated code, which derive/ writes, is checked by regeneration.)"""
    pages = [*DOCS.rglob("*.md"), ROOT / "README.md", ROOT / "c" / "README.md", ROOT / "benchmarks" / "README.md"]
    sources = [*(ROOT / "aligner").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py")]
    stale = {}
    for path in pages + sources:
        if "generated" in path.relative_to(ROOT).parts[:2]:
            continue
        for m in DOTTED.finditer(path.read_text(encoding="utf-8")):
            name = m.group(0)
            if name.startswith("aligner.generated") or name in NOT_PATHS or dotted_resolves(name):
                continue
            stale.setdefault(name, str(path.relative_to(ROOT)))
    assert not stale, f"dotted paths that name nothing (path: first file naming it): {stale}"
