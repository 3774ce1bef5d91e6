"""Every method on long records, from CSV through the CLI: wall time, peak memory, accuracy.

    python3 -m benchmarks.cost_long_records [--lengths 1m,1h,10h] [--methods differential,windowed,imu,kalman]
        [--data /tmp/aligner-long] [--real] [--timeout 3600] [--max-mem-mb 8000] [--regenerate]

Records (generated once with `aligner simulate`, then reused from --data): S4 (S-turns,
+-30 deg at 0.05 Hz), paper grade, 100 Hz, seed 1, instant samples; the master file
carries the master's ideal IMU too, so the same pair serves the imu method (IMU-to-IMU)
and the INS-based ones (which use the navigation columns). --real makes them look like
a vehicle's log instead: Unix-epoch stamps (time_origin_s 1.7e9), +-0.3 ms jitter on
both streams, the master at 50 Hz, one dropped slave sample per 240 s (25 in 1 h 40
min; at least one) and a 1.5-s slave gap at 40 % of the record.

Each method runs as its own process,

    aligner estimate --method M --master DIR/master.csv --slave DIR/slave.csv --out OUT.json --force

(niced), and the child's own rusage (os.wait4) gives its peak RSS; its wall time is
measured around it, and its CPU time (user + system, from the same rusage) is given
too: on a shared machine the wall time also counts the other processes. The generation of each record is measured the same way (that is
`aligner simulate`'s time and memory). The table: method, record length, wall time,
wall time per hour of record, peak RSS, and the estimate's error over its sigma per
bias axis (acc x y z, gyro x y z) against truth.json.

Floors checked and reported (the last lines, and the exit code 1 if one fails), in CPU
time (the child's user + system: on a machine shared with other jobs the wall time
counts them too):
  - peak RSS <= 500 MB for every method on the longest record given (10 h is the target);
  - CPU time <= 60 s for every method on the 10-h record (when 10 h is among the lengths);
  - CPU time linear in length: between the two longest lengths of at least 1 h, the
    longer within its length ratio times 1.05 of the shorter (10 h within 10.5x of 1 h;
    shorter records are startup-dominated).
A run that fails or passes --timeout is reported as such (its row says why).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from aligner.core.columns import (
    RESULT_BIAS_ACC,
    RESULT_BIAS_GYRO,
    RESULT_SIGMA_ACC,
    RESULT_SIGMA_GYRO,
)

METHODS = ("differential", "windowed", "imu", "kalman")
#: the `aligner` command, run by this interpreter (the checkout's package, as `aligner` would)
ALIGNER = [sys.executable, "-c", "import sys; from aligner.cli.main import main; sys.exit(main())"]
UNITS_S = {"s": 1.0, "m": 60.0, "h": 3600.0}
RSS_FLOOR_MB = 500.0
#: CPU time allowed on the 10-h record, s
TEN_HOUR_FLOOR_S = 60.0
#: the longer record's CPU time over the shorter's, divided by their length ratio, at most
LINEAR_GROWTH = 1.05
#: the --real options (aligner simulate --set NAME=VALUE)
REAL_ORIGIN_S = 1_700_000_000
REAL_JITTER_S = 3e-4
REAL_MASTER_HZ = 50.0
REAL_DROP_EVERY_S = 240.0
REAL_GAP_S = 1.5


def parse_length(text: str) -> float:
    """'1m' -> 60.0, '10h' -> 36000.0, '90s' or '90' -> 90.0 (seconds)."""
    text = text.strip()
    unit = text[-1] if text[-1] in UNITS_S else "s"
    num = text[:-1] if text[-1] in UNITS_S else text
    try:
        val = float(num) * UNITS_S[unit]
    except ValueError:
        raise SystemExit(f"--lengths: cannot read {text!r} (e.g. 1m, 1h, 10h)") from None
    if val <= 0:
        raise SystemExit(f"--lengths: {text!r} must be > 0")
    return val


def run_child(argv, timeout_s, max_mem_mb=None):
    """Run argv niced (address space capped at max_mem_mb, so a run that would take the
    shared machine's memory fails instead); (returncode or 'timeout', wall s, peak RSS
    MB, CPU s (user + system), stderr tail)."""
    def limit():
        if max_mem_mb:
            import resource

            cap = int(max_mem_mb * 2**20)
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    t0 = time.perf_counter()
    proc = subprocess.Popen(["nice", "-n", "10"] + argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, preexec_fn=limit)
    # stderr could fill its pipe and block the child: read it in a thread
    import threading

    err = []
    reader = threading.Thread(target=lambda: err.append(proc.stderr.read()), daemon=True)
    reader.start()
    deadline = t0 + timeout_s
    status = rusage = None
    while True:
        pid, status, rusage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() > deadline:
            proc.kill()
            _, status, rusage = os.wait4(proc.pid, 0)
            status = "timeout"
            break
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    proc.returncode = status if status == "timeout" else os.waitstatus_to_exitcode(status)
    reader.join(timeout=5)
    # ru_maxrss of the waited-for child: KiB on Linux. `nice` execs the command, so it
    # is the command's own peak.
    return (proc.returncode, wall, rusage.ru_maxrss / 1024.0, rusage.ru_utime + rusage.ru_stime,
            (err[0] if err else "").strip()[-300:])


def record_dir(data: Path, length_s: float, real: bool) -> Path:
    return data / f"S4-paper-100Hz-{int(length_s)}s{'-real' if real else ''}"


def simulate_argv(out: Path, length_s: float, real: bool):
    argv = ALIGNER + ["simulate", "--scenario", "S4", "--grade", "paper",
            "--duration-s", f"{length_s:g}", "--rate-hz", "100", "--seed", "1", "--quiet", "--force",
            "--out", str(out)]
    if real:
        drops = max(1, int(length_s // REAL_DROP_EVERY_S))
        argv += ["--set", f"time_origin_s={REAL_ORIGIN_S}", "--set", f"slave_jitter_s={REAL_JITTER_S}",
                 "--set", f"master_jitter_s={REAL_JITTER_S}", "--set", f"master_rate_hz={REAL_MASTER_HZ}",
                 "--set", f"drop_slave={drops}",
                 "--set", f"slave_gaps=[[{0.4 * length_s:.3f}, {REAL_GAP_S}]]"]
    return argv


def errors_over_sigma(result: dict, truth: dict):
    """(6,) (estimate - truth) / sigma: acc x y z, gyro x y z (nan where missing)."""
    out = []
    for est, sig in ((RESULT_BIAS_ACC, RESULT_SIGMA_ACC), (RESULT_BIAS_GYRO, RESULT_SIGMA_GYRO)):
        for i in range(3):
            try:
                e = float(result[est][i]) - float(truth[est][i])
                s = float(result[sig][i])
                out.append(e / s if s > 0 else float("nan"))
            except (KeyError, TypeError, IndexError, ValueError):
                out.append(float("nan"))
    return out


def fmt_len(length_s: float) -> str:
    for unit in ("h", "m"):
        if length_s >= UNITS_S[unit] and (length_s / UNITS_S[unit]).is_integer():
            return f"{length_s / UNITS_S[unit]:g} {unit}"
    return f"{length_s:g} s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lengths", default="1m,1h,10h", help="record lengths, e.g. 1m,1h,10h (default)")
    ap.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, of {', '.join(METHODS)}")
    ap.add_argument("--data", default="/tmp/aligner-long", help="folder of the generated records (reused)")
    ap.add_argument("--real", action="store_true", help="real-like records (time origin, jitter, 50-Hz master, "
                    "drop-outs, a gap)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per run, s (default 3600)")
    ap.add_argument("--max-mem-mb", type=float, default=8000.0,
                    help="address-space cap per run, MB (default 8000; 0: none)")
    ap.add_argument("--regenerate", action="store_true", help="simulate the records again even if present")
    args = ap.parse_args(argv)
    lengths = sorted(parse_length(x) for x in args.lengths.split(",") if x.strip())
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise SystemExit(f"--methods: unknown {bad}; known {METHODS}")
    data = Path(args.data)
    data.mkdir(parents=True, exist_ok=True)

    print(f"# Long records: S4 paper 100 Hz{' real-like' if args.real else ''}, data in {data}\n")
    print("| record | simulate wall s | CPU s | simulate peak RSS MB |\n|---|---|---|---|")
    dirs = {}
    for length in lengths:
        d = record_dir(data, length, args.real)
        dirs[length] = d
        if args.regenerate or not (d / "truth.json").is_file():
            rc, wall, rss, cpu, err = run_child(simulate_argv(d, length, args.real), args.timeout)
            if rc != 0:
                print(f"| {fmt_len(length)} | failed ({rc}): {err} | | |")
                return 1
            print(f"| {fmt_len(length)} | {wall:.1f} | {cpu:.1f} | {rss:.0f} |", flush=True)
        else:
            print(f"| {fmt_len(length)} | (reused {d.name}) | | |", flush=True)

    print("\n| method | length | wall s | CPU s | wall s per h | peak RSS MB | (est - truth) / sigma: acc x y z; "
          "gyro x y z | status |\n|---|---|---|---|---|---|---|---|")
    rows = {}
    for method in methods:
        for length in lengths:
            d = dirs[length]
            out = d / f"result-{method}.json"
            argv = ALIGNER + ["estimate", "--method", method, "--master", str(d / "master.csv"), "--slave", str(d / "slave.csv"), "--out", str(out), "--force"]
            rc, wall, rss, cpu, err = run_child(argv, args.timeout, args.max_mem_mb)
            z = [float("nan")] * 6
            if rc == 0:
                truth = json.loads((d / "truth.json").read_text())
                z = errors_over_sigma(json.loads(out.read_text()), truth)
                status = "ok"
            else:
                status = f"{'timeout' if rc == 'timeout' else f'exit {rc}'}: {err.splitlines()[-1] if err else ''}"
            rows[(method, length)] = (rc, cpu, rss)
            zs = " ".join(f"{v:+.2f}" for v in z[:3]) + "; " + " ".join(f"{v:+.2f}" for v in z[3:])
            print(f"| {method} | {fmt_len(length)} | {wall:.1f} | {cpu:.1f} | {wall / (length / 3600):.1f} | {rss:.0f} | "
                  f"{zs} | {status} |", flush=True)

    print("\n## Floors")
    failed = False
    longest = lengths[-1]
    for method in methods:
        rc, cpu, rss = rows[(method, longest)]
        ok = rc == 0 and rss <= RSS_FLOOR_MB
        failed |= not ok
        print(f"- {method}: peak RSS {rss:.0f} MB on {fmt_len(longest)} "
              f"{'<=' if ok else 'NOT <='} {RSS_FLOOR_MB:.0f} MB{'' if rc == 0 else f' (run failed: {rc})'}"
              f"{'' if longest >= 36000 else ' (the floor is for 10 h; run --lengths ...,10h)'}")
        if 36000.0 in lengths:
            rc, cpu, _ = rows[(method, 36000.0)]
            ok = rc == 0 and cpu <= TEN_HOUR_FLOOR_S
            failed |= not ok
            print(f"- {method}: 10 h in {cpu:.1f} s CPU {'<=' if ok else 'NOT <='} {TEN_HOUR_FLOOR_S:.0f} s")
        long_ = [x for x in lengths if x >= 3600.0]
        if len(long_) >= 2:
            a, b = long_[-2], long_[-1]
            (ra, ca, _), (rb, cb, _) = rows[(method, a)], rows[(method, b)]
            growth = (cb / b) / (ca / a)
            ok = ra == 0 and rb == 0 and growth <= LINEAR_GROWTH
            failed |= not ok
            print(f"- {method}: CPU time {ca:.1f} s ({fmt_len(a)}) -> {cb:.1f} s ({fmt_len(b)}): x{cb / ca:.2f}, "
                  f"{growth:.2f} of the length ratio {'<=' if ok else 'NOT <='} {LINEAR_GROWTH} (linear)")
    print(f"\n{'some floor fails' if failed else 'every floor holds'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
