"""The package's import structure: no private name crosses modules, no import cycle.

(a) Every `from aligner.x import _name` (or `from .x import _name`, at any depth and
inside functions) in aligner/**/*.py outside tests is a private name crossing modules:
a shared helper must be public, or live in the module that shares it.
(b) The graph of intra-package imports (module-level and function-level alike) has no
cycle. aligner/__init__.py is left out: it only re-exports the API (lazily, or as the
light estimate / misalignment functions) and every module imports it implicitly as
the package. The graph is printed (pytest -s shows it).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "aligner"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py")) if "generated" not in p.parts}


def _resolve(current: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = current.split(".") if is_pkg else current.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(name: str, path: Path):
    """(imported module, imported names) for every import statement of the module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, ()
        elif isinstance(node, ast.ImportFrom):
            yield _resolve(name, is_pkg, node), tuple(a.name for a in node.names)


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods if m != "aligner"}
    for name, path in mods.items():
        if name == "aligner":
            continue
        for target, names in _imports(name, path):
            if not target.startswith("aligner"):
                continue
            # `from . import x` / `from .. import x` name submodules
            cands = [f"{target}.{n}" for n in names if f"{target}.{n}" in mods] or [target]
            for c in cands:
                while c not in mods and "." in c:
                    c = c.rsplit(".", 1)[0]
                if c in graph and c != name:
                    graph[name].add(c)
    return graph


@pytest.mark.slow
def test_no_private_name_is_imported_from_another_module():
    mods = _modules()
    crossings = []
    for name, path in mods.items():
        for target, names in _imports(name, path):
            if not target.startswith("aligner") or target == name:
                continue
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    crossings.append(f"{name} imports {target}.{n}")
    assert not crossings, "private names crossing modules:\n  " + "\n  ".join(crossings)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


@pytest.mark.slow
def test_the_intra_package_import_graph_has_no_cycle():
    graph = _graph()
    print("\nimport graph of aligner (module -> the aligner modules it imports, any depth):")
    for m in sorted(graph):
        deps = ", ".join(sorted(d.removeprefix("aligner.") for d in graph[m])) or "-"
        print(f"  {m.removeprefix('aligner.'):24s} -> {deps}")
    cycles = _cycles(graph)
    assert not cycles, f"import cycles: {cycles}"


@pytest.mark.slow
def test_the_checks_see_what_they_must():
    """The scanner itself: a function-level relative import, a private name and a
    two-module cycle are found (guards against a checker that finds nothing)."""
    src = "def f():\n    from .reader import _read_csv\n    from .. import kernel as W\n"
    tree = ast.parse(src)
    found = [(_resolve("aligner.part.module", False, n), tuple(a.name for a in n.names))
             for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert ("aligner.part.reader", ("_read_csv",)) in found and ("aligner", ("kernel",)) in found
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
    assert "aligner.estimators.windowed.solve" in _graph()["aligner.estimators.imu_to_imu"]
