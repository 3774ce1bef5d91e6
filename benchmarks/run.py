"""`make bench`: the quick benchmarks, one after another, each printing its table.

The long campaigns are separate commands (benchmarks/README.md): `make monte-carlo`,
`python3 benchmarks/kalman_bench.py --seeds 100`, `python3 benchmarks/qdr_report.py`.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
QUICK = [
    ["speed.py"],
    ["windowed_speed.py"],
    ["c_runtime_bench.py"],
    ["c_kalman_bench.py"],
]


def main() -> int:
    worst = 0
    for cmd in QUICK:
        script = HERE / cmd[0]
        if not script.exists():
            print(f"== {cmd[0]}: missing, skipped", flush=True)
            continue
        print(f"== python3 benchmarks/{' '.join(cmd)}", flush=True)
        worst = max(worst, subprocess.call([sys.executable, str(script), *cmd[1:]]))
    return worst


if __name__ == "__main__":
    raise SystemExit(main())
