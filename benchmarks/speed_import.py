"""What `import aligner` costs against `import numpy`, in fresh processes.

    python3 -m benchmarks.speed_import [--runs 15] [--markdown]

Each run starts a new interpreter (`python -c "import X"`) for the bare interpreter,
numpy and aligner, interleaved so that a change of the machine's load hits all three
alike; the figure per statement is the median over the runs of the child's CPU time
(user + system, from os.wait4), the steadier figure on a shared machine, with the wall
time beside it. The ratio aligner/numpy is taken on the whole process (what a user
waits for) and on the import alone (less the bare interpreter). It also lists which of
the heavy libraries `import aligner` loads (none should be: they are imported where
they are used). The interpreter is this one; PYTHONPATH is passed on, so
`PYTHONPATH=OTHER_TREE python3 -m benchmarks.speed_import` measures another checkout.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

from .harness import load_average, machine_line

STATEMENTS = {"interpreter": "pass", "numpy": "import numpy", "aligner": "import aligner"}
#: libraries that `import aligner` must leave to the code that uses them
HEAVY = ("scipy", "casadi", "matplotlib", "pyulog", "rosbags", "pymavlink", "dask", "distributed", "pyarrow",
         "sympy", "pandas")


def run_once(statement: str) -> tuple[float, float]:
    """(CPU s, wall s) of a fresh `python -c statement`."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", statement])
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"`python -c {statement!r}` failed ({proc.returncode})")
    return usage.ru_utime + usage.ru_stime, wall


def heavy_loaded() -> list[str]:
    """The HEAVY libraries that `import aligner` loads, in a fresh process."""
    code = ("import sys, aligner; print(' '.join(sorted({m.split('.')[0] for m in sys.modules} & set(%r))))"
            % (HEAVY,))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()


def measure(runs: int) -> dict:
    cpu: dict[str, list[float]] = {k: [] for k in STATEMENTS}
    wall: dict[str, list[float]] = {k: [] for k in STATEMENTS}
    for k in STATEMENTS:             # one warm-up each: the file cache, not the import, is what it pays for
        run_once(STATEMENTS[k])
    for _ in range(runs):
        for k, stmt in STATEMENTS.items():
            c, w = run_once(stmt)
            cpu[k].append(c)
            wall[k].append(w)
    med = {k: (statistics.median(cpu[k]), statistics.median(wall[k])) for k in STATEMENTS}
    base = med["interpreter"][0]
    return dict(median=med, ratio_process=med["aligner"][0] / med["numpy"][0],
                ratio_import=(med["aligner"][0] - base) / (med["numpy"][0] - base), heavy=heavy_loaded())


def markdown(r: dict, runs: int, load: float) -> str:
    rows = ["| statement | CPU, ms (median) | wall, ms (median) |", "|---|---:|---:|"]
    for k, stmt in STATEMENTS.items():
        c, w = r["median"][k]
        rows.append(f"| `python -c \"{stmt}\"` | {c * 1e3:.0f} | {w * 1e3:.0f} |")
    return "\n".join([
        f"`import aligner` against `import numpy`, {runs} fresh processes each, interleaved.", "",
        *rows, "",
        f"- aligner / numpy, whole process (CPU): **{r['ratio_process']:.2f}x**",
        f"- aligner / numpy, the import alone (less the bare interpreter): {r['ratio_import']:.2f}x",
        f"- heavy libraries loaded by `import aligner`: {', '.join(r['heavy']) or 'none'}",
        "", machine_line(load)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = ap.parse_args()
    load = load_average()
    r = measure(args.runs)
    if args.markdown:
        print(markdown(r, args.runs, load))
    else:
        print({k: (round(c, 4), round(w, 4)) for k, (c, w) in r["median"].items()},
              f"ratio {r['ratio_process']:.2f} (import alone {r['ratio_import']:.2f}); heavy: {r['heavy']}")


if __name__ == "__main__":
    main()
