"""Monte Carlo of the windowed least-squares estimator against the Cramer-Rao bound.

    python3 -m benchmarks.mc_windowed [--runs 200] [--jobs 2] [--json OUT.json]

For S1 and S3 at paper and tactical grade (docs/formulation.md section 6), --runs simulated
runs each (seeds 10000 + 100000 case + i), the growing-window estimate after 1, 3, 10 and 60 s
(aligner.evaluation.montecarlo.growing_window_monte_carlo). Prints per configuration, time and axis:

- efficiency: RMS error over the runs / the Cramer-Rao bound (the estimator's own
  sigma, the bound of the window); the claim is <= 1.2. With M runs an efficient
  estimator's ratio is sqrt(chi2_M / M): its 95 % range is printed alongside;
- NEES: the mean over runs of (theta_hat - theta)^T P^-1 (theta_hat - theta), with its
  95 % band chi2_{6M}(0.025, 0.975) / M;
and then the S3 paper-grade case with the mounting misalignment mu estimated
(1.5x claim), and the same with S1 (where b_a across f is unobservable: not reported).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy import stats

from aligner.diagnostics.metrics import nees_band

TIMES = (1.0, 3.0, 10.0, 60.0)
MU_RAD = [2e-3, -1e-3, 3e-3]


def _one(job):
    from aligner.evaluation.montecarlo import growing_window_monte_carlo

    scenario, grade, seeds, mu = job
    kw = dict(estimate_misalignment=True, misalignment_rad=MU_RAD) if mu else {}
    return growing_window_monte_carlo(scenario, grade, seeds=seeds, times_s=TIMES, **kw)


def run_case(pool, scenario, grade, runs, jobs, mu=False, seed0=10000):
    seeds = list(range(seed0, seed0 + runs))
    parts = [seeds[i::jobs] for i in range(jobs)]
    outs = list(pool.map(_one, [(scenario, grade, p, mu) for p in parts]))
    err = np.concatenate([o["err"] for o in outs])
    sig = np.concatenate([o["sigma"] for o in outs])
    return dict(names=outs[0]["names"], err=err, sigma=sig, observable=outs[0]["observable"])


def summarise(case, runs):
    crb = case["sigma"].mean(axis=0)
    ratio = np.sqrt(np.mean(case["err"] ** 2, axis=0)) / crb
    p = case["err"].shape[2]
    nees = np.mean(np.sum((case["err"] / case["sigma"]) ** 2, axis=2), axis=0)
    band = nees_band(p * runs, runs, level=0.95)
    eff95 = (math.sqrt(stats.chi2.ppf(0.025, runs) / runs), math.sqrt(stats.chi2.ppf(0.975, runs) / runs))
    return ratio, nees, band, eff95


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    report = {}
    with ProcessPoolExecutor(args.jobs) as pool:
        cases = [("S1", "paper", False), ("S1", "tactical", False), ("S3", "paper", False),
                 ("S3", "tactical", False), ("S3", "paper", True)]
        for i, (scenario, grade, mu) in enumerate(cases):
            # distinct seeds per case: the normalised errors of a linear estimator are the
            # same standard normals whatever the grade or scenario, so common seeds would
            # repeat one experiment five times
            case = run_case(pool, scenario, grade, args.runs, args.jobs, mu, seed0=10000 + 100000 * i)
            ratio, nees, band, eff95 = summarise(case, args.runs)
            label = f"{scenario} {grade}" + (" + mu" if mu else "")
            claim = 1.5 if mu else 1.2
            print(f"\n{label}: {args.runs} runs; RMS error / Cramer-Rao bound (claim <= {claim}; "
                  f"an efficient estimator's 95 % range at this M: {eff95[0]:.2f} .. {eff95[1]:.2f})")
            print("  T s   " + "  ".join(f"{n:>6s}" for n in case["names"]) + "    NEES  (95 % band)")
            for i, T in enumerate(TIMES):
                inside = band[0] <= nees[i] <= band[1]
                print(f"  {T:4g}  " + "  ".join(f"{r:6.3f}" for r in ratio[i])
                      + f"  {nees[i]:6.2f}  ({band[0]:.2f} .. {band[1]:.2f}) {'in' if inside else 'OUT'}")
            print(f"  worst ratio {np.nanmax(ratio):.3f}; all <= {claim}: {bool(np.all(ratio <= claim))}")
            report[label] = dict(names=case["names"], times_s=TIMES, efficiency=ratio.tolist(), nees=nees.tolist(),
                                 nees_band=band, efficiency_95=eff95, runs=args.runs)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
