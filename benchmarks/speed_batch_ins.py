"""CPU time per epoch of the batch strapdown (aligner.core.ins.integrate), compiled kernels
against the numpy path, on the segment lengths the methods run it over.

    python3 -m benchmarks.speed_batch_ins [--repeats 5]

Record: S4 (S-turns), paper grade, 100 Hz, instant and mean-prev samples. Rows: one
60-s record (6001 epochs: a differential or windowed segment's INS, blocks of 512 epochs)
and 1-s segments (101 epochs, run one after another over 60 s: the Kalman filter's
feedback segments and its noise pass). CPU time (time.process_time) of the whole
integrate call, per integrated epoch, best of --repeats; the numpy path is taken by
replacing aligner.core.ins_kernel.library with one that returns None.
"""
from __future__ import annotations

import argparse
import time

from aligner.core import ins, ins_kernel
from aligner.sim.simulator import simulate
from benchmarks.harness import load_average, machine_line


def cpu_per_epoch_us(runs, repeats: int) -> float:
    """Best over repeats of the CPU time of all runs (callables), per integrated epoch, us."""
    epochs = sum(n - 1 for _, n in runs)
    best = float("inf")
    for _ in range(repeats):
        c0 = time.process_time()
        for fn, _n in runs:
            fn()
        best = min(best, time.process_time() - c0)
    return best / epochs * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    if ins_kernel.library() is None:
        print("the compiled kernels cannot be built here (no C compiler): nothing to compare")
        return 1
    load0 = load_average()
    rows = []
    for samples in ("instant", "mean-prev"):
        sim = simulate("S4", heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1, imu_samples=samples)
        s, nav = sim.slave, sim.master.nav

        def run(a, b, s=s, nav=nav, samples=samples):
            return lambda: ins.integrate(s.t_s[a:b], s.f_b_mps2[a:b], s.w_ib_b_radps[a:b], nav.at(a),
                                         imu_samples=samples)

        whole = [(run(0, 6001), 6001)]
        segments = [(run(a, a + 101), 101) for a in range(0, 6000, 100)]
        for name, runs in (("one 6001-epoch record", whole), ("60 segments of 101 epochs", segments)):
            compiled = cpu_per_epoch_us(runs, args.repeats)
            library = ins_kernel.library
            ins_kernel.library = lambda: None
            try:
                numpy_path = cpu_per_epoch_us(runs, args.repeats)
            finally:
                ins_kernel.library = library
            rows.append((samples, name, numpy_path, compiled))
    print(machine_line(load0))
    print(f"| samples | run | numpy path, CPU us per epoch | compiled, CPU us per epoch | ratio |  (best of {args.repeats})")
    print("|---|---|---|---|---|")
    for samples, name, a, b in rows:
        print(f"| {samples} | {name} | {a:.1f} | {b:.2f} | {a / b:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
