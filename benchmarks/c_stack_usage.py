"""The C runtime's worst-case stack use per public function, from the compiler's call graph.

    python3 -m benchmarks.c_stack_usage [--markdown] [--opt "-O2 -mavx2 -mno-fma"]

The runtime library's sources (c/Makefile's LIB_SRC) are compiled as the Makefile does
(-std=c99 -ffp-contract=off and its OPT, by default -O2) with GCC's -fcallgraph-info=su, which writes each
function's frame size and its calls. A public function's worst case is its frame plus the
largest worst case among its callees, over the whole call graph (the runtime has no
recursion and no calls through pointers; calls to the C library, <math.h> only, count
their own stack as zero, and the table names them). Needs GCC 10 or later.

Flight software gives each task a fixed stack: c/README.md ("Stack use") quotes this
table, and tests/test_c_stack.py holds the README's figures to it.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
from pathlib import Path

from benchmarks.harness import REPO

C_DIR = REPO / "c"
#: the public entry points, by header
HEADERS = ("aligner_runtime.h", "aligner_kf.h")

_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"\\]*)\\n[^"]*?(?:\\n(\d+) bytes \(([a-z, ]+)\))?"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def library_sources() -> list[Path]:
    """The runtime library's translation units: c/Makefile's LIB_SRC, paths resolved."""
    text = (C_DIR / "Makefile").read_text()
    line = re.search(r"^LIB_SRC := (.*)$", text, re.M).group(1)
    gen = REPO / "generated" / "c"
    return [gen / Path(w).name if w.startswith("$(GEN)") else C_DIR / w for w in line.split()]


def public_functions() -> list[str]:
    """The functions the public headers declare (a line starting with a type, then
    aligner_name( )."""
    names: list[str] = []
    for h in HEADERS:
        for m in re.finditer(r"^[a-z][^;(]*?\b(aligner_[a-z0-9_]+)\(", (C_DIR / h).read_text(), re.M):
            if m.group(1) not in names:
                names.append(m.group(1))
    return names


def call_graph(cc: str = "gcc", opt: str = "-O2") -> tuple[dict[str, int], dict[str, set[str]], set[str]]:
    """(frame bytes per function, callees per function, functions without a frame: the C
    library's) of the runtime library compiled by `cc` at `opt` with -fcallgraph-info=su.
    RuntimeError with the compiler's output when a compilation fails."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    external: set[str] = set()
    with tempfile.TemporaryDirectory() as tmp:
        for src in library_sources():
            out = Path(tmp) / (src.stem + ".o")
            cmd = [cc, "-std=c99", *opt.split(), "-ffp-contract=off", f"-I{C_DIR}",
                   f"-I{REPO / 'generated' / 'c'}", "-fcallgraph-info=su", "-c", str(src), "-o", str(out)]
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
            if proc.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
            text = (Path(tmp) / (src.stem + ".ci")).read_text()
            for title, _name, size, _kind in _NODE.findall(text):
                if size:
                    frames[title] = int(size)
                else:
                    external.add(title)
            for a, b in _EDGE.findall(text):
                calls.setdefault(a, set()).add(b)
    return frames, calls, external - set(frames)


def worst_case(name: str, frames: dict[str, int], calls: dict[str, set[str]], memo: dict | None = None,
               path: tuple = ()) -> tuple[int, list[str]]:
    """(the worst-case stack bytes of `name` and its callees, the deepest chain). A
    function outside `frames` (the C library) counts 0. ValueError on recursion."""
    memo = {} if memo is None else memo
    if name in memo:
        return memo[name]
    if name in path:
        raise ValueError(f"recursion through {' -> '.join(path + (name,))}: no static bound")
    best, chain = 0, []
    for callee in sorted(calls.get(name, ())):
        depth, sub = worst_case(callee, frames, calls, memo, path + (name,))
        if depth > best:
            best, chain = depth, sub
    memo[name] = (frames.get(name, 0) + best, [name] + chain)
    return memo[name]


def table(cc: str = "gcc", opt: str = "-O2") -> list[tuple[str, int, list[str]]]:
    """(public function, worst-case stack bytes, deepest chain) for every public function
    the library defines, built at `opt`."""
    frames, calls, _ = call_graph(cc, opt)
    return [(f, *worst_case(f, frames, calls)) for f in public_functions() if f in frames]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="a markdown table")
    ap.add_argument("--opt", default="-O2", help="c/Makefile's OPT to build with (default -O2, its own)")
    args = ap.parse_args(argv)
    gcc = subprocess.run(["gcc", "-dumpfullversion"], capture_output=True, text=True).stdout.strip()
    rows = table(opt=args.opt)
    flags = (" --markdown" if args.markdown else "") + (f' --opt "{args.opt}"' if args.opt != "-O2" else "")
    print(f"command: python3 -m benchmarks.c_stack_usage{flags}")
    print(f"build: gcc {gcc}, -std=c99 {args.opt} -ffp-contract=off")
    if args.markdown:
        print("\n| function | worst-case stack, bytes | deepest chain |\n|---|---:|---|")
    for name, depth, chain in rows:
        via = " > ".join(c.rsplit(":", 1)[-1].split(".")[0] for c in chain[1:4])
        if args.markdown:
            print(f"| `{name}` | {depth:,} | {via} |")
        else:
            print(f"{name:32s} {depth:8d}  {via}")


if __name__ == "__main__":
    main()
