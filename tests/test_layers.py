"""The package's layers: each first-level subpackage of aligner/ imports only the ones below it.

LAYERS, bottom first (the package map of aligner/__init__.py):

    core < diagnostics < io < records < results < runtime < estimators < sim < evaluation < online < cli

- core: data contracts, units, rotations, earth, the INS, settings; imports no layer.
- diagnostics: statistics on estimates (Fisher information, consistency, metrics): maths
  on arrays that reads no record.
- io: every file format, read and written.
- records: from a raw record to the segments every method consumes (resampling, gaps,
  windows of long files, plausibility, the segment combination).
- results: the result container, its report, plots and provenance.
- runtime: the C library (build, bindings) and its Python twin, the streaming pipeline.
- estimators: the methods and their registry, dispatch and C-backend drivers.
- sim: simulated records; evaluation: Monte Carlo and experiments on methods and records.
- online: the sample-by-sample estimator (aligner/online/); cli: the command line.

An import of a layer above is refused whether it is at module level or inside a function
(or under `if TYPE_CHECKING:`): a function-level import hides a dependency, it does not
remove it. Imports within one layer are free (tests/test_imports.py refuses cycles).
aligner/__init__.py, the public face that re-exports across layers, is left out, and the
root package itself (`from .. import __version__`) may be imported from any layer.
The order was derived from the import graph (the lowest order every edge satisfies, given
the architecture above); a new first-level subpackage must be given its place here.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "aligner"

#: first-level subpackages, bottom layer first
LAYERS = ("core", "diagnostics", "io", "records", "results", "runtime", "estimators", "sim", "evaluation",
          "online", "cli")


def layer_of(parts: list[str]) -> str | None:
    """The layer of a module given as ["aligner", "io", "csv_files"]; None for the root."""
    return parts[1] if len(parts) > 1 and parts[0] == "aligner" else None


def imported_modules(path: Path, pkg: Path):
    """(line, imported module as parts) of every import of an aligner module in `path`."""
    here = list(path.relative_to(pkg.parent).parts)[:-1]   # the package holding the module
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split(".")
        elif isinstance(node, ast.ImportFrom):
            base = here[: len(here) - (node.level - 1)] if node.level else []
            mod = base + (node.module.split(".") if node.module else [])
            if node.module:
                yield node.lineno, mod
            else:                     # `from . import x`, `from .. import x`: x may be a module
                for a in node.names:
                    yield node.lineno, mod + [a.name]


def upward_imports(pkg: Path, layers=LAYERS) -> tuple[list[str], set[str]]:
    """(the imports that go up a layer, "file:line: a -> b", and the first-level units
    found) in the package folder `pkg`."""
    rank = {name: k for k, name in enumerate(layers)}
    found: set[str] = set()
    bad = []
    for path in sorted(pkg.rglob("*.py")):
        rel = list(path.relative_to(pkg.parent).with_suffix("").parts)
        src = layer_of(rel)
        if src in (None, "__init__"):
            continue                  # aligner/__init__.py: the public face
        found.add(src)
        for line, target in imported_modules(path, pkg):
            dst = layer_of(target)
            if dst is None or dst == src or not ((pkg / dst).is_dir() or (pkg / f"{dst}.py").is_file()):
                continue              # the root package or a name it defines, or its own layer
            if src not in rank or dst not in rank or rank[dst] > rank[src]:
                bad.append(f"{path.relative_to(pkg.parent)}:{line}: {src} -> {'.'.join(target[1:])}")
    return bad, found


@pytest.mark.slow
def test_every_import_goes_down_the_layers():
    bad, _ = upward_imports(PKG)
    assert not bad, ("imports that go up a layer (order: " + " < ".join(LAYERS) + "):\n  " + "\n  ".join(bad))


@pytest.mark.slow
def test_every_first_level_subpackage_has_a_layer():
    _, found = upward_imports(PKG)
    assert found == set(LAYERS), (f"not in LAYERS: {sorted(found - set(LAYERS))}; "
                                  f"in LAYERS but gone: {sorted(set(LAYERS) - found)}")


def test_the_check_sees_an_upward_import_at_any_depth(tmp_path):
    """The checker itself: an upward import inside a function, a relative one, and a
    `from .. import module` are found; downward and root imports are not."""
    pkg = tmp_path / "aligner"
    for sub in ("core", "io", "estimators"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from .estimators import x\n")   # the public face: left out
    (pkg / "core" / "a.py").write_text("from .. import __version__\n"
                                       "def f():\n    from ..estimators import b\n")
    (pkg / "io" / "c.py").write_text("from ..core import a\nfrom .. import estimators\n")
    (pkg / "estimators" / "b.py").write_text("import aligner.io.c\nfrom ..core.a import f\n")
    bad, found = upward_imports(pkg, ("core", "io", "estimators"))
    assert found == {"core", "io", "estimators"}
    assert bad == ["aligner/core/a.py:3: core -> estimators", "aligner/io/c.py:2: io -> estimators"]
