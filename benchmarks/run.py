"""`make bench`: the quick benchmarks, one after another, each printing its table.

    python3 -m benchmarks.run

The long campaigns are separate commands (benchmarks/README.md): `make monte-carlo`,
`python3 -m benchmarks.mc_kalman --seeds 100`, `python3 -m benchmarks.real_qdr`.
"""
from __future__ import annotations

import subprocess
import sys

from benchmarks.harness import BENCH, REPO

QUICK = [
    ["speed_differential"],
    ["speed_windowed"],
    ["c_speed_differential"],
    ["c_speed_kalman"],
]


def main() -> int:
    worst = 0
    for cmd in QUICK:
        if not (BENCH / f"{cmd[0]}.py").exists():
            print(f"== {cmd[0]}: missing, skipped", flush=True)
            continue
        print(f"== python3 -m benchmarks.{' '.join(cmd)}", flush=True)
        worst = max(worst, subprocess.call([sys.executable, "-m", f"benchmarks.{cmd[0]}", *cmd[1:]], cwd=REPO))
    return worst


if __name__ == "__main__":
    raise SystemExit(main())
