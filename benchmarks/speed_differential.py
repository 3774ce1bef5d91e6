"""Speed of the Python API (docs/formulation.md section 5: epochs per second), one table.

    python3 -m benchmarks.speed_differential [--repeat 5] [--markdown]

Rows: the slave strapdown (aligner.core.ins.integrate), the differential method end to end
(aligner.estimate, closed form and CasADi rootfinder), and the generated numpy kernels
it calls per epoch (vectorised over the record). Paper experiment: S1, paper grade,
60 s at 100 Hz (6001 epochs). Best of --repeat runs, wall clock, one process.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
from aligner.generated import bias_solve, misalignment

import aligner
from aligner.core.ins import integrate
from aligner.sim.simulator import simulate
from benchmarks.harness import load_average, machine_line


def best_of(fn, repeat: int) -> float:
    fn()  # warm-up: imports, CasADi function construction
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)

    load0 = load_average()
    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1)
    s, nav = sim.slave, sim.master.nav
    n = len(s.t_s)
    rng = np.random.default_rng(0)
    eps = rng.normal(scale=1e-4, size=(n, 3))
    small = rng.normal(scale=1e-3, size=(n, 3))
    dp = np.zeros((n, 3))

    rows = [
        ("ins.integrate (slave strapdown)",
         lambda: integrate(s.t_s, s.f_b_mps2, s.w_ib_b_radps, nav.at(0))),
        ("estimate differential (closed form)", lambda: aligner.estimate(sim.master, s, method="differential")),
        ("estimate differential (rootfinder)", lambda: aligner.estimate(sim.master, s, method="differential", solve="rootfinder")),
        ("generated misalignment_exact", lambda: misalignment.misalignment_exact(nav.rpy_rad, nav.rpy_rad + eps)),
        ("generated bias_solve_nonlinear",
         lambda: bias_solve.bias_solve_nonlinear(nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.h_m, s.f_b_mps2,
                                                 eps, small, dp, small * 1e-3, small)),
    ]
    out = []
    for name, fn in rows:
        t = best_of(fn, args.repeat)
        out.append((name, t, n / t))
    cpu = os.cpu_count()
    print(machine_line(load0))
    if args.markdown:
        print(f"| {n} epochs (60 s at 100 Hz), best of {args.repeat}, {cpu} cores | wall s | epochs/s |")
        print("|---|---|---|")
        for name, t, r in out:
            print(f"| {name} | {t:.4f} | {r:,.0f} |")
    else:
        print(f"Python API speed: {n} epochs (S1, 60 s at 100 Hz), best of {args.repeat}, machine with {cpu} cores")
        print(f"{'what':<40s} {'wall s':>9s} {'epochs/s':>12s}")
        for name, t, r in out:
            print(f"{name:<40s} {t:9.4f} {r:12,.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
