"""The benchmarks' shared parts: paths, Markdown sections, records on disk, the machine line.

Every benchmark is a module of the package `benchmarks`, run from the repository's root:

    python3 -m benchmarks.NAME [options]        # e.g. python3 -m benchmarks.speed_differential

(tests import them the same way: pytest's pythonpath = ["."]). What is here:

    REPO, BENCH, RESULTS, DOCS             # the repository, benchmarks/, benchmarks/results/, docs/
    command(module, *args)                 # the command line that runs a benchmark, as the docs print it
    splice(path, section, begin, end)      # write `section` (begin ... end) over the old one, or append it
    section_of(text, begin, end)           # the current section, markers included (None if absent)
    made_at(command)                       # "Made at commit <sha> by `<command>`.", for the expensive
                                           # sections that no test re-makes
    same_but_last_digit(have, made)        # the published-numbers comparison: '' or what differs
    write_record(folder, sim, ...)         # a simulated record as master/slave CSV files
    build_bench_runtime(build) / c_step_ns(bench, mpath, spath, epochs, repeats, *options)
                                           # c/bench_runtime built, and the C step's ns per epoch
    machine() / machine_line(load_before)  # CPU model, cores, load average, numpy and its BLAS threads
    tests_module(name)                     # a helper module of tests/ (tests/NAME.py), imported as pytest does
    real_log_page(argv, ...)               # the main() of a real-log section: compute, splice, JSON beside
    cpu_best(fn, repeats)                  # the least process CPU time of `repeats` calls after a warm-up

docs/published-numbers.md lists what each generator writes.
"""
from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "benchmarks"
RESULTS = BENCH / "results"
DOCS = REPO / "docs"
#: the folders whose code makes the numbers: a change there not yet committed is said
CODE = ("aligner", "benchmarks", "derive", "generated", "c")


def command(module: str, *args: str) -> str:
    """The command that runs benchmarks/<module>.py from the repository's root."""
    return " ".join(["python3 -m benchmarks." + module, *args])


# ----------------------------------------------------------------- Markdown sections
def section_of(text: str, begin: str, end: str) -> str | None:
    """The section of `text` from `begin` to `end` (both included), or None without both."""
    if begin not in text or end not in text:
        return None
    a = text.index(begin)
    return text[a:text.index(end, a) + len(end)]


def splice(path, section: str, begin: str, end: str, title: str | None = None) -> None:
    """Write `section` (begin ... end) into the page `path` in place of its old section, or
    at its end when the page has none (a missing page is created, headed `# title` when given)."""
    path = Path(path)
    section = section.rstrip("\n")
    if not (section.startswith(begin) and section.endswith(end)):
        raise ValueError(f"a section for {path} must run from {begin!r} to {end!r}")
    text = path.read_text(encoding="utf-8") if path.exists() else (f"# {title}\n" if title else "")
    old = section_of(text, begin, end)
    if old is not None:
        text = text.replace(old, section, 1)
    else:
        text = text.rstrip("\n") + ("\n\n" if text else "") + section + "\n"
    path.write_text(text, encoding="utf-8")


def commit() -> str:
    """The repository's HEAD (short sha), with "+uncommitted" when the code folders
    (CODE) have changes not committed; "unknown" outside a git checkout. The pages of
    benchmarks/results are outputs, not code: a page not yet committed (the first run
    that writes it) does not mark its own run uncommitted."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *CODE,
                                f":(exclude){RESULTS.relative_to(REPO)}"], cwd=REPO, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("+uncommitted" if dirty else "")


def made_at(command: str) -> str:
    """The stamp line of an expensive section: made at commit <sha> by `<command>`."""
    return f"Made at commit {commit()} by `{command}`."


# ------------------------------------------------- the published-numbers comparison
#: a printed number: optional sign, digits with optional thousands commas, optional
#: decimals, optional exponent ("1,013", "-0.0042", "2.5e-05", "6.004")
NUMBER = re.compile(r"[-+]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _last_digit_unit(text: str) -> tuple[int, int]:
    """(the number as an integer count of its last printed digit's unit, that unit's
    power of ten): "6.004" -> (6004, -3), "2.5e-05" -> (25, -6), "1,013" -> (1013, 0)."""
    mant, _, exp = text.replace(",", "").lower().partition("e")
    whole, _, frac = mant.partition(".")
    return int(whole + frac) if (whole + frac).strip("+-") else 0, (int(exp) if exp else 0) - len(frac)


def numbers_within_last_digit(a: str, b: str) -> bool:
    """Whether two printed numbers differ by at most one unit in their last printed digit
    (both printed to the same digit; "0.25" against "0.250" is a change of format, not within)."""
    (ia, pa), (ib, pb) = _last_digit_unit(a), _last_digit_unit(b)
    return pa == pb and abs(ia - ib) <= 1


def same_but_last_digit(have: str, made: str) -> str:
    """'' when `made` is `have` with, at most, numbers one unit apart in their last printed
    digit; else the first difference, said in words (the line, and the two texts there).

    Why not exact text: a value that sits on a rounding boundary (6.0045 printed with three
    decimals) can print one unit apart with another numpy or BLAS version in the declared
    ranges (summation order, vectorised libm), while the code and the page agree. Anything
    else still fails: a changed word, a number added or dropped, or one two units off."""
    for line, (h, m) in enumerate(zip(have.splitlines(), made.splitlines()), 1):
        if h == m:
            continue
        hs, ms = NUMBER.split(h), NUMBER.split(m)
        hn, mn = NUMBER.findall(h), NUMBER.findall(m)
        if hs != ms or len(hn) != len(mn):
            return f"line {line}: the text differs: {h!r} -> {m!r}"
        for x, y in zip(hn, mn):
            if x != y and not numbers_within_last_digit(x, y):
                return f"line {line}: {x} -> {y}, more than one unit in the last printed digit: {h!r} -> {m!r}"
    nh, nm = len(have.splitlines()), len(made.splitlines())
    if nh != nm:
        return f"the section has {nh} lines as published and {nm} as made now"
    return ""


# -------------------------------------------------------------------- records on disk
def write_record(folder, sim, master: str = "master.csv", slave: str = "slave.csv") -> tuple[Path, Path]:
    """A simulated record (aligner.sim.simulator.simulate's result) as its master and slave CSV files
    in `folder` (aligner.io.csv_writers); returns their paths."""
    from aligner.io.csv_writers import write_imu_csv, write_master_csv

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mpath, spath = folder / master, folder / slave
    write_master_csv(mpath, sim.master)
    write_imu_csv(spath, sim.slave)
    return mpath, spath


# ------------------------------------------------------------------ the C step's timing
def bench_opt() -> str:
    """c/Makefile's OPT for the benchmarks' builds: -O2 and the instruction set of
    aligner.core.cbuild.simd_flags(), the flags the Python binding compiles with on this
    machine."""
    from aligner.core.cbuild import simd_flags

    return " ".join(("-O2",) + simd_flags())


def build_bench_runtime(build) -> Path:
    """c/bench_runtime built by c/Makefile into the folder `build` (-std=c99, OPT=bench_opt());
    its path. SystemExit with the compiler's output when the build fails."""
    build = Path(build)
    proc = subprocess.run(["make", "-s", "-C", str(REPO / "c"), f"BUILD={build}", f"OPT={bench_opt()}",
                           f"{build}/bench_runtime"], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"building c/bench_runtime failed:\n{proc.stdout}{proc.stderr}")
    return build / "bench_runtime"


def c_step_ns(bench, mpath, spath, epochs: int, repeats: int, *extra: str) -> tuple[list, list, int]:
    """The C step's time per epoch: c/bench_runtime (`bench`, build_bench_runtime) streaming
    the record mpath / spath from memory until >= `epochs` epochs are stepped, `repeats`
    runs; extra: its options (e.g. "--kalman", "15"). Returns (CPU ns per epoch of each run,
    wall-clock ns per epoch of each run, epochs stepped per run)."""
    ns, wall = [], []
    stepped = 0
    for _ in range(repeats):
        out = subprocess.run([str(bench), str(mpath), str(spath), str(epochs), *extra],
                             capture_output=True, text=True, check=True).stdout
        fields = dict(kv.split("=") for kv in out.split())
        ns.append(float(fields["ns_per_epoch"]))
        wall.append(float(fields.get("wall_ns_per_epoch", "nan")))
        stepped = int(fields["epochs"])
    return ns, wall, stepped


# --------------------------------------------------------------------- the machine
def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what platform knows."""
    try:
        m = re.search(r"model name\s*:\s*(.+)", Path("/proc/cpuinfo").read_text())
        if m:
            return m.group(1).strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def blas_threads() -> str:
    """numpy's BLAS and its thread count, as threadpoolctl reads them from the loaded
    library (the environment variables alone do not say what the library uses)."""
    import numpy  # noqa: F401  (loads the BLAS, so that threadpoolctl sees it)
    from threadpoolctl import threadpool_info

    libs = [f"{Path(i.get('filepath', '?')).parent.name}: {i.get('internal_api', '?')} {i.get('num_threads', '?')} thread(s)"
            for i in threadpool_info() if i.get("user_api") == "blas"]   # numpy.libs, scipy.libs: each its own
    return ", ".join(libs) or "no BLAS found"


def machine() -> dict:
    """What a timing depends on: CPU model, cores, Python, numpy, its BLAS threads, load average (1 min)."""
    import numpy

    return dict(cpu=cpu_model(), cores=os.cpu_count(), python=platform.python_version(), numpy=numpy.__version__,
                blas=blas_threads(), load_1min=os.getloadavg()[0])


def machine_line(load_before: float | None = None) -> str:
    """The line every timing table carries: "Machine: <CPU>, <n> cores, Python x, numpy y
    (<BLAS> n thread(s)); load average a before, b after" (before = `load_before`, taken
    when the timing started; the machine is shared, so CPU time is the steadier figure)."""
    m = machine()
    load = (f"load average {load_before:.2f} before, {m['load_1min']:.2f} after" if load_before is not None
            else f"load average {m['load_1min']:.2f}")
    from aligner.core.cbuild import simd_flags

    simd = "AVX2" if simd_flags() else "SSE2"
    return (f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']} ({m['blas']}), "
            f"C built for {simd}; {load}")


def load_average() -> float:
    """The 1-minute load average now (pass it to machine_line when a timing starts)."""
    return os.getloadavg()[0]


# ------------------------------------------------------------------ helpers of tests/
def tests_module(name: str):
    """tests/<name>.py imported under its own name, as pytest imports it (the test helpers
    import each other by that name): stream_helpers, fuzz_mutations, test_fuzz_inputs."""
    import importlib.util

    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "tests" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def real_log_page(argv, *, description: str, logs: Path, needed: str, what: str, compute, markdown,
                  begin: str, end: str, json_name: str) -> int:
    """The command line of a real-log section (benchmarks.real_px4, real_ardupilot):
    --logs (default `logs`) and --out (default docs/real-data.md); compute(logs) -> a
    dict, markdown(dict) -> the section spliced between begin and end, the dict written
    to docs/real-data/<json_name>. Exit 2 with a message when `needed` is not in --logs
    (`what` names those logs)."""
    import argparse
    import json
    import time

    import numpy as np

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--logs", type=Path, default=logs)
    ap.add_argument("--out", type=Path, default=DOCS / "real-data.md")
    args = ap.parse_args(argv)
    if not (args.logs / needed).exists():
        print(f"{what} not found in {args.logs}; pass --logs", file=sys.stderr)
        return 2
    t0 = time.time()
    res = compute(args.logs)
    text = markdown(res)
    splice(args.out, text, begin, end)
    js = args.out.parent / "real-data" / json_name
    js.parent.mkdir(parents=True, exist_ok=True)
    js.write_text(json.dumps(res, indent=1, default=lambda x: np.asarray(x).tolist()))
    print(text)
    print(f"wrote {args.out} and {js} in {time.time() - t0:.1f} s", file=sys.stderr)
    return 0


def cpu_best(fn, repeats: int) -> float:
    """The least CPU time (process time, s) of `repeats` calls of fn after a warm-up call
    (which also builds a C library on first use)."""
    import time

    fn()
    best = float("inf")
    for _ in range(repeats):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best
