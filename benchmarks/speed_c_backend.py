"""Whole runs on the C backend against the C step: file read to result, and the ratio.

    python3 -m benchmarks.speed_c_backend [--epochs 1000000] [--repeats 5] [--write]

Data: S1 paper grade, heading 45 deg, 60 s at 100 Hz (6001 epochs), written to a
temporary directory as master/slave CSV files (benchmarks.harness.write_record), as
benchmarks/c_speed_differential.py and c_speed_kalman.py use it.

Per method (the differential method, the Kalman filter with 15 states, one pass), in
one run on one machine:
- C step: c/bench_runtime (benchmarks.harness.build_bench_runtime, c_step_ns: the same
  build and timing as c_speed_differential / c_speed_kalman) streaming the record from
  memory until >= --epochs epochs are stepped, timed inside C; best of --repeats.
- whole run, API: aligner.estimate(master.csv, slave.csv, method=..., backend="c") from
  the two paths: the CSV read and its checks, the gaps, the glitch screen, the
  plausibility checks, the C run, the sigma and the bias-instability (wander) pass; for
  the Kalman filter with no grade, so the noise pass the filter needs from the record is
  included (passes=1: the C step is one pass).
- whole run, CLI: `aligner estimate --master M --slave S --method ... --set backend=c
  --out result.json` in this process (aligner.cli.main.main): the API call plus the
  result's JSON written.
CPU time of this process (time.process_time: the time on a core, not the time the
scheduler gave to other processes). The shared machine's speed moves by tens of per cent
from one minute to the next, so the measurement is paired: --repeats rounds, each one C
step run then the best of 3 API calls and of 3 CLI calls (after a warm-up call), the
round's ratio = its whole run's CPU time per epoch / its C step's. The table gives each
row's best time, the best over the best C step ("best/best"), and the median and range of
the rounds' paired ratios.

--write splices the table into benchmarks/results/c_backend_whole_run.md (made at commit,
machine and load average before and after).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import tempfile
import warnings
from pathlib import Path

from benchmarks.harness import (
    RESULTS,
    build_bench_runtime,
    c_step_ns,
    command,
    cpu_best,
    load_average,
    machine_line,
    made_at,
    splice,
    write_record,
)

PAGE = RESULTS / "c_backend_whole_run.md"
BEGIN, END = "<!-- c_backend_whole_run:begin -->", "<!-- c_backend_whole_run:end -->"
#: the methods timed: (name, aligner.estimate settings, CLI --set options, c/bench_runtime options)
METHODS = (("differential", {"method": "differential", "backend": "c"}, ["backend=c"], ()),
           ("Kalman filter, 15 states", {"method": "kalman", "backend": "c", "passes": 1},
            ["backend=c", "passes=1"], ("--kalman", "15")))


def measure(epochs: int, repeats: int) -> tuple[list, int, float]:
    """(rows (what, CPU s per record of each round, the C step's s per record of each
    round), epochs, load before): per method a C step row and the API and CLI rows,
    measured in `repeats` rounds (module docstring)."""
    import aligner
    from aligner.cli.main import main as cli
    from aligner.sim.simulator import simulate

    load0 = load_average()
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1)
    n = len(sim.slave.t_s)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mpath, spath = write_record(tmp, sim)
        bench = build_bench_runtime(tmp / "build")
        for name, kw, sets, extra in METHODS:
            def api(kw=kw):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    return aligner.estimate(str(mpath), str(spath), **kw)

            argv = ["estimate", "--master", str(mpath), "--slave", str(spath), "--method", kw["method"],
                    "--out", str(tmp / "result.json"), "--force"]
            for s in sets:
                argv += ["--set", s]

            def run_cli(argv=argv):
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                    rc = cli(argv)
                if rc != 0:
                    raise SystemExit(f"aligner {' '.join(argv)} failed with exit code {rc}")

            steps, apis, clis, ns_all, stepped = [], [], [], [], 0
            for _ in range(repeats):
                ns, _, stepped = c_step_ns(bench, mpath, spath, epochs, 1, *extra)
                ns_all += ns
                steps.append(ns[0] * 1e-9 * n)
                apis.append(cpu_best(api, 3))
                clis.append(cpu_best(run_cli, 3))
            rows += [(f"{name}: C step, c/bench_runtime {' '.join(extra)}".rstrip() +
                      f" ({stepped} epochs, median {statistics.median(ns_all):.0f} ns)", steps, steps),
                     (f'{name}: aligner.estimate(master.csv, slave.csv, {", ".join(f"{k}={v!r}" for k, v in kw.items())})',
                      apis, steps),
                     (f"{name}: aligner estimate ... --set {' --set '.join(sets)} --out result.json", clis, steps)]
    return rows, n, load0


def table(rows, n: int) -> str:
    """The rows as a markdown table: best us per epoch and ms per record, best/best ratio,
    the paired ratios' median and range."""
    wd = max(len(r[0]) for r in rows)
    out = [f"| {'what':{wd}s} | {'us/epoch':>9s} | {'ms/record':>9s} | {'x C step, best/best':>19s} "
           f"| {'x C step, paired: median (range)':>32s} |",
           f"|{'-' * (wd + 2)}|{'-' * 11}|{'-' * 11}|{'-' * 21}|{'-' * 34}|"]
    for what, cpu, step in rows:
        ratios = [c / s for c, s in zip(cpu, step)]
        paired = f"{statistics.median(ratios):.1f}x ({min(ratios):.1f} to {max(ratios):.1f})"
        out.append(f"| {what:{wd}s} | {min(cpu) / n * 1e6:9.2f} | {min(cpu) * 1e3:9.1f} "
                   f"| {min(cpu) / min(step):18.1f}x | {paired:>32s} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=1_000_000, help="epochs stepped per C timing run (>= 1e6)")
    ap.add_argument("--repeats", type=int, default=5, help="paired rounds (a C step run, 3 API and 3 CLI calls each)")
    ap.add_argument("--write", action="store_true", help=f"splice the table into {PAGE.relative_to(RESULTS.parent.parent)}")
    args = ap.parse_args(argv)
    cmd = command("speed_c_backend", "--epochs", str(args.epochs), "--repeats", str(args.repeats))
    rows, n, load0 = measure(args.epochs, args.repeats)
    text = "\n".join([
        f"command: {cmd}",
        f"data: S1 paper grade, heading 45 deg, 60 s at 100 Hz = {n} epochs, from CSV files; one core, CPU time",
        machine_line(load0),
        "",
        table(rows, n),
    ])
    print(text)
    if args.write:
        section = "\n".join([BEGIN, made_at(cmd), "", "```", text, "```", END])
        splice(PAGE, section, BEGIN, END, title="C backend: whole runs against the C step")


if __name__ == "__main__":
    main()
