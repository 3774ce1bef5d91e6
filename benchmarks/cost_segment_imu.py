"""Cost of the IMU-to-IMU regression per segment: time and peak RSS.

    python3 -m benchmarks.cost_segment_imu [--samples mean-prev] [--all-unknowns] [--segments 12]

Simulates one 300-s 100-Hz segment (S4, tactical grade) and writes it to a temporary
pickle; a fresh process then loads it and runs aligner.estimators.imu_to_imu.estimate_segment on it
`--segments` times (the cost of a 1-h record of 12 segments, 300 s each, combined by
aligner.estimators.segments.combine), reporting wall and CPU time and the peak RSS of that process
(resource.getrusage: the record, the imports and the estimate, not the simulator).
"""
from __future__ import annotations

import argparse
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.harness import REPO


def _child(path: str, segments: int, all_unknowns: bool) -> None:
    import scipy.stats  # noqa: F401  (the consistency check's import: not the estimate's cost)

    from aligner.core.settings import ImuSettings
    from aligner.estimators.imu_to_imu import estimate_segment
    from aligner.estimators.segments import combine

    with open(path, "rb") as fh:
        master, slave = pickle.load(fh)
    loaded = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kw = dict(estimate_misalignment=True, estimate_lever_arm=True, estimate_time_offset=True) if all_unknowns else {}
    cfg = ImuSettings.from_kwargs(**kw)
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    parts, prior = [], None
    for _ in range(segments):
        parts.append(estimate_segment(master, slave, cfg, prior))
        prior = combine(parts)
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
    print(f"{slave.samples}, {'all unknowns' if all_unknowns else 'biases'}: {segments} x 300 s at 100 Hz: "
          f"wall {wall:.1f} s, CPU {cpu:.1f} s ({cpu / segments:.2f} s per segment); peak RSS "
          f"{r1.ru_maxrss / 1024:.0f} MB (record and imports loaded: {loaded:.0f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", default="mean-prev", choices=("instant", "mean-prev", "mean-next"))
    ap.add_argument("--all-unknowns", action="store_true", help="misalignment, lever arm and time offset too")
    ap.add_argument("--segments", type=int, default=1)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.child, a.segments, a.all_unknowns)
        return
    from aligner.sim.simulator import simulate

    sim = simulate("S4", grade="tactical", seed=1, duration_s=300.0, rate_hz=100.0, imu_samples=a.samples)
    with tempfile.NamedTemporaryFile(suffix=".pkl", delete=False) as fh:
        pickle.dump((sim.master, sim.slave), fh)
    try:
        cmd = [sys.executable, "-m", "benchmarks.cost_segment_imu", "--child", fh.name, "--segments", str(a.segments)]
        subprocess.run(cmd + (["--all-unknowns"] if a.all_unknowns else []), check=True, cwd=REPO)
    finally:
        Path(fh.name).unlink()


if __name__ == "__main__":
    main()
