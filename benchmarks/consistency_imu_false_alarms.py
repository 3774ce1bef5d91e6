"""How often the imu method's consistency check flags a clean record (its false-alarm
rate), with and without gaps, with and without the axis matrices.

    nice -n 10 python3 -m benchmarks.consistency_imu_false_alarms [--seeds 40] [--duration 30]
        [--noise given,estimated] [--gaps none,split,bridged,dropouts] [--matrices off,on]
        [--scenario S4] [--heading-freq-hz 0.05] [--method imu] [--checks]

Each record: the simulator's S4 S-turn (or --scenario) at 100 Hz, instant samples, the
tactical grade, its own seed: a row's records are seeds first_seed + 1000 i + k, i the
row's index in CONFIG_INDEX, so rows are independent and a row's numbers do not depend
on which others are run. Matrices "on" draws the grade's axis matrices
(draw_axis_matrices=True) and estimates them (estimate_scale_factor,
estimate_axis_misalignment); "off" has none and estimates none: the model is exact in
both. Gaps: "none"; "split": the slave loses 1 s in the middle of the record (longer
than max_gap_s: two segments, combined); "bridged": the slave loses 0.05 s there (4
samples; a drop-out, its longer step used as it is); "dropouts": 5 % of the slave's
samples dropped singly (drop_slave). Noise: "given" (grade=tactical, the simulator's own
densities: the residual chi-square per dof against its chi-square band) or "estimated"
(no noise setting: the block statistic against its F band). The check is upper-only at a
95 % two-sided band, so 2.5 % of clean records are expected above it; the binomial 95 %
range of the count is printed next to it, and the mean of z = (statistic - 1) / (the
band's half width / 1.96) (0 expected, standard error 1 / sqrt(records)). --method runs
another method's check on the same records (windowed), --heading-freq-hz a faster S-turn.

--checks prints, instead of the table, what separates a model error from chance: the
residual chi-square per dof of noise-free records split by a 1-s gap in either stream
(instant samples and interval means, axis matrices on, the tactical noise given: the
squared RMS of the model's error in sigma, at the segment ends included), and the
chi-square per dof of the simulator's own noise draw (the noisy slave minus the
noise-free one, in sigma) on the 120-s S4 record of seed 1 with the matrices drawn.
"""
from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from aligner import estimate
from aligner.sim.simulator import simulate

GRADE = "tactical"
#: the expected false-alarm rate of an upper-only check at a 95 % two-sided band
EXPECTED = 0.025
NOISES, GAPS, MATRICES = ("given", "estimated"), ("none", "split", "bridged", "dropouts"), ("off", "on")
#: each configuration's seed block: seeds first_seed + 1000 * index + k (new
#: configurations are appended, so that the others keep their records)
CONFIG_INDEX = {c: i for i, c in enumerate(
    [(n, g, m) for n in NOISES for g in GAPS[:3] for m in MATRICES]
    + [(n, "dropouts", m) for n in NOISES for m in MATRICES])}
#: fraction of the slave's samples dropped singly in the "dropouts" records
DROPPED = 0.05


def one(seed: int, duration_s: float, noise: str, gap: str, matrices: str, scenario: str = "S4",
        method: str = "imu", **trajectory) -> dict:
    """The consistency entry of the method on one clean record (trajectory: the
    simulator's trajectory overrides, e.g. heading_freq_hz)."""
    gaps = {"none": (), "split": [(duration_s / 2, 1.0)], "bridged": [(duration_s / 2, 0.05)], "dropouts": ()}[gap]
    drop = int(round(DROPPED * duration_s * 100.0)) if gap == "dropouts" else 0
    on = matrices == "on"
    sim = simulate(scenario, grade=GRADE, seed=seed, duration_s=duration_s, draw_axis_matrices=on, slave_gaps=gaps,
                   drop_slave=drop, **trajectory)
    kw = dict(estimate_scale_factor=on, estimate_axis_misalignment=on)
    if noise == "given":
        kw["grade"] = GRADE
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = estimate(sim.master, sim.slave, method=method, **kw)
    return res.consistency


def checks() -> None:
    """The --checks lines (module docstring)."""
    from aligner.core.grades import noise_densities

    both = dict(estimate_scale_factor=True, estimate_axis_misalignment=True, grade=GRADE)
    for samples in ("instant", "mean-prev"):
        for stream in ("slave", "master"):
            sim = simulate("S4", grade=GRADE, seed=3, duration_s=30.0, draw_axis_matrices=True, imu_samples=samples,
                           vrw_mps_rts=0.0, arw_rad_rts=0.0, **{f"{stream}_gaps": [(15.0, 1.0)]})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = estimate(sim.master, sim.slave, method="imu", **both)
            print(f"noise-free, 1-s gap in the {stream}, {samples}: {len(res.segments)} segments, "
                  f"chi-square per dof {res.consistency['statistic']:.2e}")
    kw = dict(grade=GRADE, seed=1, duration_s=120.0, draw_axis_matrices=True)
    noisy, clean = simulate("S4", **kw), simulate("S4", vrw_mps_rts=0.0, arw_rad_rts=0.0, **kw)
    n_acc, n_gyro = noise_densities(GRADE, 100.0)
    d_f = (noisy.slave.f_b_mps2 - clean.slave.f_b_mps2) / (n_acc * 10.0)
    d_w = (noisy.slave.w_ib_b_radps - clean.slave.w_ib_b_radps) / (n_gyro * 10.0)
    z = np.concatenate([d_f, d_w], axis=1)
    s = float(np.mean(z ** 2))
    print(f"S4 120 s seed 1: the simulator's noise alone has chi-square per dof {s:.4f} over {z.size} values "
          f"({(s - 1) / np.sqrt(2 / z.size):+.2f} standard deviations)")


def binomial_range(n: int, p: float = EXPECTED) -> tuple[int, int]:
    from scipy.stats import binom

    return int(binom.ppf(0.025, n, p)), int(binom.ppf(0.975, n, p))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=40)
    p.add_argument("--first-seed", type=int, default=1000)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--noise", default=",".join(NOISES))
    p.add_argument("--gaps", default=",".join(GAPS))
    p.add_argument("--matrices", default=",".join(MATRICES))
    p.add_argument("--scenario", default="S4")
    p.add_argument("--method", default="imu", help="another method's check on the same records (e.g. windowed)")
    p.add_argument("--heading-freq-hz", type=float, default=None, help="the S-turn's frequency (S4: 0.05 Hz)")
    p.add_argument("--checks", action="store_true", help="model error or chance: see the module docstring")
    args = p.parse_args(argv)
    if args.checks:
        checks()
        return 0
    traj = {} if args.heading_freq_hz is None else {"heading_freq_hz": args.heading_freq_hz}
    print(f"method {args.method}, {args.scenario} {traj or ''}, {GRADE}, {args.duration:g} s at 100 Hz, {args.seeds} seeds per row from "
          f"{args.first_seed} + 1000 * (the row's index)")
    print("| noise | gaps | matrices | records | flagged | rate | expected count (95 %) | mean statistic | "
          "mean z | s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for noise in args.noise.split(","):
        for gap in args.gaps.split(","):
            for matrices in args.matrices.split(","):
                # every row its own records (independent rows), the same whatever else is run
                first = args.first_seed + 1000 * CONFIG_INDEX[(noise, gap, matrices)]
                t0 = time.time()
                stats, flags, zs = [], 0, []
                for k in range(args.seeds):
                    c = one(first + k, args.duration, noise, gap, matrices, args.scenario, args.method, **traj)
                    stats.append(c["statistic"])
                    flags += not c["consistent"]
                    lo, hi = c["band"]
                    # the statistic's distance from 1 in units of its band's half width / 1.96
                    zs.append((c["statistic"] - 1.0) / ((hi - lo) / (2 * 1.96)))
                lo_n, hi_n = binomial_range(args.seeds)
                print(f"| {noise} | {gap} | {matrices} | {args.seeds} | {flags} | {flags / args.seeds:.1%} | "
                      f"{lo_n}-{hi_n} | {np.mean(stats):.4f} | {np.mean(zs):+.2f} | {time.time() - t0:.0f} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
