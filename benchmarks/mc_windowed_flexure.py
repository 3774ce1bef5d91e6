"""The windowed estimator on a flexing slave: bias error over sigma with the flexure
nuisance (flexure=gauss-markov) against without it (flexure=none), same records.

    nice -n 10 python3 -m benchmarks.mc_windowed_flexure [--runs 20] [--first-seed 0] [--scenario S3]
        [--grade industrial]

Each run: aligner.sim.simulator.simulate(scenario, grade, seed, 60 s, 100 Hz, interval-mean
samples, flexure_sigma_rad = the settings' default 1 mrad at their 2 Hz and damping 0.1):
the simulator's own flexure (docs/sensor-model.md; a 2nd-order Gauss-Markov angle per
axis, the slave's rate against the master in its gyro), the grade's biases and white
noise, its bias instability off (gm_sigma_*=0: constant biases, the windowed model's).
Batch window, the grade's noise densities given. Prints per model: the RMS over runs of
error / sigma per bias axis, the mean NEES of the six biases with its 95 % band
(chi2_{6M} / M), and the mean sigma.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from aligner.core.settings import FLEXURE_DAMPING, FLEXURE_FREQ_HZ, FLEXURE_SIGMA_RAD
from aligner.estimators.windowed.method import estimate_windowed
from aligner.sim.simulator import simulate

ROOT = Path(__file__).resolve().parent.parent

GRADE = "industrial"
AXES = ("b_a_x", "b_a_y", "b_a_z", "b_g_x", "b_g_y", "b_g_z")
#: the simulator's options of every run besides scenario, grade and seed
SIM_OPTIONS = dict(duration_s=60.0, rate_hz=100.0, imu_samples="mean-prev", flexure_sigma_rad=FLEXURE_SIGMA_RAD,
                   flexure_freq_hz=FLEXURE_FREQ_HZ, flexure_damping=FLEXURE_DAMPING, gm_sigma_acc_mps2=0.0,
                   gm_sigma_gyro_radps=0.0)


def run(seed: int, scenario: str, grade: str = GRADE):
    """{model: (error (6,), sigma (6,))} of one seeded flexing record, both models."""
    sim = simulate(scenario, grade=grade, seed=seed, **SIM_OPTIONS)
    truth = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
    out = {}
    for model in ("none", "gauss-markov"):
        r = estimate_windowed(sim.master, sim.slave, window="batch", grade=grade, flexure=model)
        out[model] = (np.r_[r.bias_acc_mps2, r.bias_gyro_radps] - truth,
                      np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + runs - 1")
    ap.add_argument("--scenario", default="S3")
    ap.add_argument("--grade", default=GRADE)
    args = ap.parse_args(argv)
    res = [run(i, args.scenario, args.grade) for i in range(args.first_seed, args.first_seed + args.runs)]
    m = args.runs
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * m) / m
    print(f"{args.scenario}, grade {args.grade}, {m} runs, flexure {FLEXURE_FREQ_HZ} Hz, damping {FLEXURE_DAMPING}, "
          f"{FLEXURE_SIGMA_RAD * 1e3:g} mrad; NEES band (95 %) {lo:.2f}..{hi:.2f}")
    print("| model | " + " | ".join(f"{a} err/sigma RMS" for a in AXES) + " | NEES | sigma b_a (m/s^2) | "
          "sigma b_g (rad/s) | RMS error b_a | RMS error b_g |")
    print("|---" * (len(AXES) + 6) + "|")
    for model in ("none", "gauss-markov"):
        err = np.array([r[model][0] for r in res])
        sig = np.array([r[model][1] for r in res])
        z = err / sig
        nees = float(np.mean(np.sum(z * z, axis=1)))
        inside = "in band" if lo <= nees <= hi else "OUT"
        print(f"| {model} | " + " | ".join(f"{x:.2f}" for x in np.sqrt(np.mean(z * z, axis=0)))
              + f" | {nees:.2f} ({inside}) | {np.mean(sig[:, :3]):.2e} | {np.mean(sig[:, 3:]):.2e} | "
              f"{np.sqrt(np.mean(err[:, :3] ** 2)):.2e} | {np.sqrt(np.mean(err[:, 3:] ** 2)):.2e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
