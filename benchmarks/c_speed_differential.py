"""Speed of the embeddable C runtime (c/aligner_runtime.c) against the Python API.

    python3 -m benchmarks.c_speed_differential [--epochs 1000000] [--repeats 5]

Data: the paper's experiment, S1 paper grade, heading 45 deg, 60 s at 100 Hz (6001
epochs), written to a temporary directory as master/slave CSV files.

Rows of the table:
- C step: c/bench_runtime (built here by c/Makefile with -std=c99, the strict warning
  flags and benchmarks.harness.bench_opt(): -O2 and the instruction set the Python
  binding builds for on this machine) streams the record from memory through init / step / read / finish,
  again and again until at least --epochs epochs have been stepped; only that loop is
  timed. Best and median of --repeats runs.
- C backend: aligner.estimate(master, slave, backend="c") -- the whole Python call
  (common epochs, the C run through ctypes, sigma and the result built in Python).
- C binding alone: aligner.runtime.c_backend.run (arrays in, arrays out).
- Python API: aligner.estimate(master, slave) with the default batch INS, and with
  ins="streaming" (the C runtime's algorithm in Python, aligner/runtime/streaming.py).
Speed-up = Python API (default) time per record / that row's time per record. Times
are the best of --repeats calls after one warm-up call (which also builds the
library on first use).

--instructions prints only the instructions per epoch of c/bench_runtime (valgrind
--tool=callgrind, 2 records minus 1 record), the differential and the Kalman filter's
steps: a count the machine's load does not change. --scenario S3 (or S2, S4) counts them
on that manoeuvre instead of S1 (the same grade, heading, length and rate).
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import aligner
from aligner.runtime import c_backend
from aligner.sim.simulator import simulate
from benchmarks.harness import bench_opt, build_bench_runtime, c_step_ns, load_average, machine_line, write_record

ROOT = Path(__file__).resolve().parent.parent


#: the users' floor for the differential C step, ns of CPU time per epoch
STEP_FLOOR_NS = 300.0

def _best(fn, repeats):
    """(CPU s, wall s) of one call: the least of `repeats` calls after a warm-up call
    (which also builds the library on first use). CPU = process time, which counts
    the time on a core and not the time the scheduler gave to other processes."""
    fn()
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def instructions(scenario: str = "S1"):
    """Instructions per epoch of c/bench_runtime (valgrind --tool=callgrind, bench_opt()
    as the build makes it on this machine; `ALIGNER_C_SIMD=none` for the SSE2 baseline):
    a run over 2 records minus a run over 1 record (init, loading and
    start-up cancel), divided by the record's epochs; the differential step and the
    Kalman filter's (15, 21 and 39 states, updates at 10 Hz; 15 and 21 with the covariance
    propagated once per update, aligner_kf_config_t.propagate_per_update: not with the
    flexure's 39); on the scenario's record."""
    sim = simulate(scenario, heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1)
    n = len(sim.slave.t_s)
    flag = "" if scenario == "S1" else f" --scenario {scenario}"
    print(f"command: python3 -m benchmarks.c_speed_differential --instructions{flag}")
    print(f"data: {scenario} paper grade, heading 45 deg, 60 s at 100 Hz = {n} epochs; {machine_line(load_average())}")
    print(f"build: OPT={bench_opt()}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mpath, spath = write_record(tmp, sim)
        build = tmp / "build"
        subprocess.run(["make", "-s", "-C", str(ROOT / "c"), f"BUILD={build}", f"OPT={bench_opt()}",
                        f"{build}/bench_runtime"],
                       capture_output=True, text=True, check=True)
        for what, extra in (("differential step", []), ("Kalman filter, 15 states", ["--kalman", "15"]),
                            ("Kalman filter, 21 states", ["--kalman", "21"]),
                            ("Kalman filter, 39 states", ["--kalman", "39"]),
                            ("Kalman filter, 15 states, P once per update", ["--kalman", "15", "--per-update"]),
                            ("Kalman filter, 21 states, P once per update", ["--kalman", "21", "--per-update"])):
            counts = []
            for records in (1, 2):
                out = tmp / f"cg.{records}"
                proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                                       str(build / "bench_runtime"), str(mpath), str(spath), str(records * n),
                                       *extra], capture_output=True, text=True, check=True)
                counts.append(int(proc.stderr.split("Collected :")[1].split()[0]))
            print(f"{what}: {(counts[1] - counts[0]) / n:.0f} instructions per epoch")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=1_000_000, help="epochs stepped per C timing run (>= 1e6)")
    ap.add_argument("--repeats", type=int, default=5, help="timing runs per row")
    ap.add_argument("--instructions", action="store_true",
                    help="only the instructions per epoch (valgrind --tool=callgrind), load-independent")
    ap.add_argument("--scenario", default="S1", choices=("S1", "S2", "S3", "S4"),
                    help="the record of --instructions (default S1, the paper's level flight)")
    args = ap.parse_args(argv)
    if args.instructions:
        instructions(args.scenario)
        return
    load0 = load_average()

    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1)
    n = len(sim.slave.t_s)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mpath, spath = write_record(tmp, sim)
        ns, wall_ns, stepped = c_step_ns(build_bench_runtime(tmp / "build"), mpath, spath, args.epochs, args.repeats)

    t_py = _best(lambda: aligner.estimate(sim.master, sim.slave, method="differential"), args.repeats)
    t_pys = _best(lambda: aligner.estimate(sim.master, sim.slave, method="differential", ins="streaming"), args.repeats)
    t_cb = _best(lambda: aligner.estimate(sim.master, sim.slave, method="differential", backend="c"), args.repeats)
    t_run = _best(lambda: c_backend.run(sim.master.nav, sim.slave), args.repeats)
    t_step = (min(ns) * 1e-9 * n, min(wall_ns) * 1e-9 * n)

    cc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    print(f"command: python3 -m benchmarks.c_speed_differential --epochs {args.epochs} --repeats {args.repeats}")
    print(f"data: S1 paper grade, heading 45 deg, 60 s at 100 Hz = {n} epochs; "
          f"{cc[0] if cc else 'gcc ?'}; one core")
    print(machine_line(load0))
    print()
    rows = [
        (f"C step: c/bench_runtime, {stepped} epochs, best of {len(ns)} (median {statistics.median(ns):.0f} ns)",
         t_step),
        ("C binding alone: aligner.runtime.c_backend.run", t_run),
        ('C backend: aligner.estimate(..., backend="c")', t_cb),
        ("Python API: aligner.estimate(...) (batch INS, default)", t_py),
        ('Python API: aligner.estimate(..., ins="streaming")', t_pys),
    ]
    wd = max(len(r[0]) for r in rows)
    print("CPU time on one core (wall clock in the last column: it includes time the scheduler gave to")
    print("other processes); speed-up = CPU time of the default Python API / CPU time of the row")
    print()
    print(f"| {'what':{wd}s} | {'ns/epoch':>9s} | {'ms/record':>9s} | {'speed-up':>8s} | {'wall ms':>8s} |")
    print(f"|{'-' * (wd + 2)}|{'-' * 11}|{'-' * 11}|{'-' * 10}|{'-' * 10}|")
    for what, (cpu, wall) in rows:
        print(f"| {what:{wd}s} | {cpu / n * 1e9:9.0f} | {cpu * 1e3:9.2f} | {t_py[0] / cpu:7.1f}x | {wall * 1e3:8.2f} |")
    print()
    verdict = "meets" if min(ns) <= STEP_FLOOR_NS else "MISSES"
    print(f"C step: {min(ns):.0f} ns/epoch of CPU time, {verdict} the users' {STEP_FLOOR_NS:.0f} ns/epoch floor; "
          f"{1e9 / min(ns):.3g} "
          f"epochs/s on one core ({t_step[0] * 1e3:.2f} ms for the 60 s record; wall clock "
          f"{min(wall_ns):.0f} ns/epoch at this load)")


if __name__ == "__main__":
    main()
