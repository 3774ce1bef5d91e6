"""Peak memory and time of the chunked CSV reader alone (aligner.records.chunks) against the
record length: bounded, and independent of the length.

    python3 -m benchmarks.cost_chunks_reader [--hours 0.1,1,10] [--data /tmp/aligner-chunks-mem]
        [--segment-s 300] [--regenerate]

Records: a master file (aligner.core.columns.MASTER_NAV plus the master IMU, 16 columns) and a
slave file (aligner.core.columns.IMU, 7 columns) at 100 Hz, written here a block at a time
(synthetic values inside every range aligner.io.csv_files checks: the reader does not look at the
physics), generated once into --data. Each length is read by its own child process,

    CsvRecord(master, slave).windows(segment_s)   (every window, every check)

and the child's own rusage (os.wait4) gives its peak RSS; wall time around it. For
comparison the same child reading both files whole with aligner.io.csv_files.load_master /
load_imu is run for the shortest length. Floors checked (exit code 1 if one fails):
peak RSS of the reader below RSS_FLOOR_MB on every length, and its growth from the
shortest to the longest length below RSS_GROWTH_MB.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from aligner.core import columns as C

RATE_HZ = 100.0
BLOCK_ROWS = 200_000
RSS_FLOOR_MB = 200.0
RSS_GROWTH_MB = 20.0

CHILD = """
import sys, time
from aligner.records.chunks import CsvRecord
from aligner.io.csv_files import load_imu, load_master
mode, master, slave, segment_s = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
rows = 0
if mode == "chunks":
    for c in CsvRecord(master, slave).windows(segment_s):
        rows += len(c.slave.t_s)
else:
    m = load_master(master); s = load_imu(slave); rows = len(s.t_s)
print(rows)
"""


def generate(path_m: Path, path_s: Path, hours: float) -> None:
    n = int(round(hours * 3600 * RATE_HZ)) + 1
    rng = np.random.default_rng(1)
    with open(path_m, "w") as fm, open(path_s, "w") as fs:
        fm.write(",".join(C.MASTER_NAV + C.IMU_ACCEL + C.IMU_GYRO) + "\n")
        fs.write(",".join(C.IMU) + "\n")
        for a in range(0, n, BLOCK_ROWS):
            k = np.arange(a, min(n, a + BLOCK_ROWS))
            t = k / RATE_HZ
            m = len(k)
            rpy = 0.1 * np.sin(np.outer(t, [0.01, 0.02, 0.003]))
            v = np.column_stack([50 + 0 * t, 0 * t, 0 * t])
            pos = np.column_stack([0.6 + 1e-7 * t, 0.9 + 1e-7 * t, 1000 + 0 * t])
            f = np.column_stack([0 * t, 0 * t, -9.8 + 0 * t]) + 0.01 * rng.standard_normal((m, 3))
            w = 1e-3 * rng.standard_normal((m, 3))
            np.savetxt(fm, np.column_stack([t, rpy, v, pos, f, w]), fmt="%.12g", delimiter=",")
            np.savetxt(fs, np.column_stack([t, f + 0.001, w + 1e-6]), fmt="%.12g", delimiter=",")


def run_child(mode: str, pm: Path, ps: Path, segment_s: float) -> tuple[float, float, int]:
    t0 = time.perf_counter()
    proc = subprocess.Popen(["nice", "-n", "10", sys.executable, "-c", CHILD, mode, str(pm), str(ps),
                             str(segment_s)], stdout=subprocess.PIPE, cwd=Path(__file__).resolve().parent.parent)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"{mode} child failed on {pm}")
    return wall, usage.ru_maxrss / 1024.0, int(out.decode().split()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", default="0.1,1,10")
    ap.add_argument("--data", default="/tmp/aligner-chunks-mem")
    ap.add_argument("--segment-s", type=float, default=300.0)
    ap.add_argument("--regenerate", action="store_true")
    args = ap.parse_args()
    hours = [float(h) for h in args.hours.split(",")]
    data = Path(args.data)
    data.mkdir(parents=True, exist_ok=True)
    rows = []
    for h in hours:
        pm, ps = data / f"master-{h:g}h.csv", data / f"slave-{h:g}h.csv"
        if args.regenerate or not (pm.exists() and ps.exists()):
            t0 = time.perf_counter()
            generate(pm, ps, h)
            print(f"generated {h:g} h in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        wall, rss, n = run_child("chunks", pm, ps, args.segment_s)
        mb = (pm.stat().st_size + ps.stat().st_size) / 1e6
        rows.append((h, n, mb, wall, rss))
        print(f"chunks  {h:6g} h {n:9d} rows {mb:8.0f} MB of CSV: {wall:7.1f} s, peak RSS {rss:7.1f} MB",
              flush=True)
    h0 = hours[0]
    pm, ps = data / f"master-{h0:g}h.csv", data / f"slave-{h0:g}h.csv"
    wall, rss, n = run_child("whole", pm, ps, args.segment_s)
    print(f"whole   {h0:6g} h {n:9d} rows (aligner.io.csv_files loaders, for comparison): {wall:7.1f} s, peak RSS {rss:7.1f} MB")
    peak = [r[4] for r in rows]
    ok = max(peak) < RSS_FLOOR_MB and peak[-1] - peak[0] < RSS_GROWTH_MB
    print(f"reader peak RSS {min(peak):.1f} .. {max(peak):.1f} MB over {hours[0]:g} .. {hours[-1]:g} h "
          f"(floor {RSS_FLOOR_MB:g} MB, growth floor {RSS_GROWTH_MB:g} MB): {'OK' if ok else 'FAILED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
