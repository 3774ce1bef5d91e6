"""`aligner batch` at scale: a simulated fleet of CSV records of mixed lengths, run on a
local pool of 1 and 2 workers and on a Dask LocalCluster of 2 workers.

    python3 -m benchmarks.scale_fleet --logs 200 --write      # the published table (results/scale_fleet.md)
    python3 -m benchmarks.scale_fleet --logs 12               # a quick look, printed

The fleet (aligner.sim.fleet.simulated_fleet, scenario S1, 100 Hz, the lengths of
--durations in turn, 10 vehicles) is written once to a temporary folder; each run is the
command line `aligner batch --manifest runs.csv --out FRESH_DIR --method differential`
in its own process (so its imports and its workers' start are counted), timed from start
to exit. Logs per minute = logs / wall time; CPU s per log from the batch process and its
workers (resource.RUSAGE_CHILDREN); peak memory per worker = the largest peak resident
set size a worker reported with its records (each record carries its worker's pid and
peak RSS). The machine is shared: the load average at each run's start and end is in its
row (2 cores: a load above 2 means other work took some of them), and the CPU time is the
steadier figure.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.harness import RESULTS, command, load_average, machine_line, made_at

PAGE = RESULTS / "scale_fleet.md"


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_once(manifest: Path, out: Path, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "aligner.cli.main", "batch", "--manifest", str(manifest), "--out", str(out),
           "--method", "differential", "--quiet", *extra]
    load0, cpu0, t0 = os.getloadavg()[0], _children_cpu_s(), time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall, load1 = time.perf_counter() - t0, os.getloadavg()[0]
    if r.returncode != 0:
        raise SystemExit(f"batch failed ({r.returncode}): {r.stderr[-2000:]}")
    cpu = _children_cpu_s() - cpu0
    peak: dict = {}
    failed = 0
    for p in (out / "logs").glob("*.json"):
        rec = json.loads(p.read_text())
        failed += rec["status"] != "ok"
        w = rec.get("worker") or {}
        peak[w.get("pid")] = max(peak.get(w.get("pid"), 0.0), float(w.get("peak_rss_mb", 0.0)))
    return {"wall_s": wall, "cpu_s": cpu, "load": (load0, load1), "workers_seen": len(peak), "peak_rss_mb": max(peak.values()),
            "failed": failed, "table": (out / "fleet.csv").read_text()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", type=int, default=200, help="records in the fleet (default 200)")
    ap.add_argument("--durations", default="10,30,60", help="record lengths in s, used in turn (default 10,30,60)")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster run")
    ap.add_argument("--write", action="store_true", help=f"write the table to {PAGE.relative_to(RESULTS.parent.parent)}")
    args = ap.parse_args(argv)
    from aligner.sim.fleet import simulated_fleet

    durations = [float(x) for x in args.durations.split(",")]
    vehicles = 10
    per_vehicle = -(-args.logs // vehicles)
    with tempfile.TemporaryDirectory(prefix="scale_fleet-") as tmp:
        tmp_p = Path(tmp)
        t0 = time.perf_counter()
        manifest = simulated_fleet(tmp_p / "fleet", vehicles=vehicles, logs_per_vehicle=per_vehicle,
                                   durations_s=durations, seed=1)
        lines = manifest.read_text().splitlines()
        manifest.write_text("\n".join(lines[:1 + args.logs]) + "\n")
        print(f"fleet of {args.logs} records written in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        load0 = load_average()
        runs = []
        for label, extra in (("local pool, 1 worker", ["--workers", "1"]), ("local pool, 2 workers", ["--workers", "2"])):
            runs.append((label, run_once(manifest, tmp_p / f"out{len(runs)}", extra)))
            print(f"{label}: {runs[-1][1]['wall_s']:.0f} s", file=sys.stderr)
        if not args.no_dask:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
                # the cluster's workers live until it closes: their CPU is not the batch process's
                res = run_once(manifest, tmp_p / "out_dask", ["--scheduler", cluster.scheduler_address])
            runs.append(("Dask LocalCluster, 2 workers", res))
            print(f"dask: {res['wall_s']:.0f} s", file=sys.stderr)
        same = all(r["table"] == runs[0][1]["table"] for _, r in runs)
        line = machine_line(load0)
    cmd = command("scale_fleet", f"--logs {args.logs}", f"--durations {args.durations}", "--write")
    rows = ["| run | logs | wall s | logs per minute | CPU s per log | peak memory per worker MB | failed | "
            "load average (1 min) at start, end |",
            "|---|---|---|---|---|---|---|---|"]
    for label, r in runs:
        cpu = ("n/a (the cluster's workers)" if "Dask" in label else f"{r['cpu_s'] / args.logs:.2f}")
        rows.append(f"| {label} | {args.logs} | {r['wall_s']:.0f} | {args.logs / r['wall_s'] * 60:.1f} | {cpu} | "
                    f"{r['peak_rss_mb']:.0f} | {r['failed']} | {r['load'][0]:.2f}, {r['load'][1]:.2f} |")
    text = "\n".join([
        "# aligner batch at scale", "",
        f"{args.logs} simulated CSV records (scenario S1, 100 Hz, lengths {args.durations} s in turn, method "
        "differential), each run a fresh `aligner batch` process timed from start to exit (imports and the "
        "workers' start included). CPU s per log: the batch process and its pool's workers; the Dask "
        "workers belong to the cluster, not the batch process, so their CPU is not counted. Peak memory: "
        "the largest peak RSS any worker reported. The machine has 2 cores and is shared: a load average "
        "above the batch's own workers means other work ran beside it.", "",
        *rows, "",
        f"Every run wrote the same fleet table: {'yes' if same else 'NO'}.", "",
        line, "", made_at(cmd), ""])
    print(text)
    if args.write:
        PAGE.write_text(text, encoding="utf-8")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
