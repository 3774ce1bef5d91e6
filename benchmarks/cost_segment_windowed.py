"""Peak memory and wall time of the windowed method on one segment (a long record is
processed a segment, segment_s = 300 s by default, at a time: aligner.estimators.segments).

    python3 -m benchmarks.cost_segment_windowed [--duration 300] [--rate 100] [--grade tactical|none]
                                           [--segments 12] [--window growing] [--set NAME=VALUE]
                                           [--root CHECKOUT]

Simulates S3 (wing rock) once into a cache file (a child process, so the simulation's own
memory is not counted), then in a fresh child process loads it and runs
aligner.estimate(method="windowed") --segments times on it (default settings otherwise;
--grade none: the noise is estimated from the record). Prints the peak RSS of that
process (resource.getrusage(RUSAGE_SELF).ru_maxrss) after loading and after the
estimates, and the wall and CPU time per segment and in all (the CPU time is the
steadier number on a shared machine). One core (sched_setaffinity).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
if "--root" in sys.argv:                 # another checkout's aligner (e.g. the main branch: before/after)
    ROOT = Path(sys.argv[sys.argv.index("--root") + 1]).resolve()


def _simulate(path: str, duration: float, rate: float) -> None:
    import pickle

    from aligner.sim.simulator import simulate

    sim = simulate("S3", grade="tactical", seed=1, duration_s=duration, rate_hz=rate)
    with open(path, "wb") as fh:
        pickle.dump((sim.master, sim.slave), fh)


def _run(path: str, segments: int, grade: str, window: str, extra: dict) -> None:
    import pickle
    import resource

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import aligner
    from aligner.estimators.windowed import solve as WS
    from aligner.estimators.windowed.solve import active_mask

    with open(path, "rb") as fh:
        master, slave = pickle.load(fh)
    WS._compiled_step(tuple(bool(a) for a in active_mask()))   # compiled once per machine, not timed
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kw = dict(extra) if grade == "none" else dict(extra, grade=grade)
    times, cpu, peaks = [], [], []
    for _ in range(segments):
        t0, c0 = time.perf_counter(), time.process_time()
        res = aligner.estimate(master, slave, method="windowed", window=window, **kw)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        peaks.append(round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(dict(epochs=len(slave.t_s), rss_loaded_mb=round(base, 1), rss_peak_mb=round(peak, 1),
                          peak_after_each_mb=peaks, per_segment_s=[round(t, 2) for t in times],
                          total_s=round(sum(times), 2), cpu_per_segment_s=[round(t, 2) for t in cpu],
                          cpu_total_s=round(sum(cpu), 2),
                          series_rows=len(res.series["t_s"]))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--grade", default="tactical")
    ap.add_argument("--window", default="growing")
    ap.add_argument("--segments", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a setting of the method (JSON value), e.g. series_step_s=0.18")
    ap.add_argument("--root", default=str(ROOT), help="checkout whose aligner package is measured (default: this one)")
    ap.add_argument("--_child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._child:
        if args._child[0] == "sim":
            _simulate(args._child[1], args.duration, args.rate)
        else:
            _run(args._child[1], args.segments, args.grade, args.window,
                 {k: json.loads(v) for k, v in (a.split("=", 1) for a in args.set)})
        return 0
    cache = Path(tempfile.gettempdir()) / f"aligner-segment-S3-{args.duration:g}s-{args.rate:g}hz.pkl"
    # the child is this file run by its path, the measured checkout first on its path (--root),
    # so that its aligner package is the one imported
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([args.root, *filter(None, [os.environ.get("PYTHONPATH")])]))
    me = [sys.executable, __file__, "--duration", str(args.duration), "--rate", str(args.rate), "--root", args.root]
    if not cache.exists():
        subprocess.run(me + ["--_child", "sim", str(cache)], check=True, env=env)
    sets = [x for a in args.set for x in ("--set", a)]
    subprocess.run(me + ["--grade", args.grade, "--window", args.window, "--segments", str(args.segments)] + sets
                   + ["--_child", "run", str(cache)], check=True, env=env)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
