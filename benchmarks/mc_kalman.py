"""Kalman-filter transfer alignment benchmark: speed, NEES and observability of aligner.estimators.kalman.

    python3 -m benchmarks.mc_kalman [--seeds 100] [--jobs 2] [--write]

Prints, and with --write writes between <!-- kalman:begin --> and
<!-- kalman:end --> of benchmarks/results/kalman.md (appended if absent; nothing else touched):

1. Wall time of one 60 s run at 100 Hz with 10 Hz velocity+attitude measurements, per
   mode (median of 5 runs, one process), and the IMU epochs per second that makes.
2. NEES over --seeds seeds, feedback and feedforward modes: S1, 60 s, paper-grade noise, random heading, biases drawn
   from the filter's prior (so the prior is true as well). Mean NEES of the six final
   bias errors, against the 95 % band of the mean of N chi-square(6) variables,
   [chi2.ppf(0.025, 6N) / N, chi2.ppf(0.975, 6N) / N], and per-axis RMS of error/sigma.
3. The paper's experiment: T10 per axis, worst over the eight S1 headings.
4. Velocity-only vs velocity+attitude matching, S1..S4 at 60 s: sigma / prior sigma per
   bias axis and the observable flags (S2 cruise with velocity only: the vertical gyro
   bias stays near its prior).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from aligner.generated import kalman_state as S

from aligner.core import columns as C
from aligner.diagnostics.metrics import nees_band, t10
from aligner.estimators.kalman.method import kalman_align
from aligner.estimators.kalman.noise import grade_noise
from aligner.sim.simulator import simulate
from benchmarks.harness import RESULTS, load_average, machine_line, splice

HERE = Path(__file__).resolve().parent
#: the filter told the sensor's grade: these tables measure the filter, not the noise
#: estimate that a record with no settings first runs (tests/test_honest_defaults.py)
PAPER = {"grade": "paper"}

BEGIN, END = "<!-- kalman:begin -->", "<!-- kalman:end -->"
AXES = ("acc x", "acc y", "acc z", "gyro x", "gyro y", "gyro z")


def wall_times(n_rep=5):
    sim = simulate("S1", heading_deg=45.0, grade="paper", duration_s=60.0, rate_hz=100.0, seed=1)
    rows = []
    cases = (("feedforward", {"mode": "feedforward"}), ("feedback", {"mode": "feedback"}),
             ("feedback, 21 states (mu, lever arm)", {"mode": "feedback", "estimate_misalignment": True,
                                                      "estimate_lever_arm": True}))
    for mode, extra in cases:
        ts, cs = [], []
        for _ in range(n_rep):
            t0, c0 = time.perf_counter(), time.process_time()
            kalman_align(sim.master, sim.slave, {**extra, "measurement_rate_hz": 10.0, **PAPER})
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)
        med, cpu = statistics.median(ts), statistics.median(cs)
        rows.append((mode, med, cpu, len(sim.slave.t_s) / cpu))
    return rows


def _nees_run(args):
    seed, mode = args
    g = grade_noise("paper", 100.0)
    rng = np.random.default_rng(90_000 + seed)
    ba = rng.normal(0.0, g["bias_acc_mps2"])
    bg = rng.normal(0.0, g["bias_gyro_radps"])
    sim = simulate("S1", heading_deg=rng.uniform(0, 360), grade="paper", duration_s=60.0, seed=seed,
                   bias_acc_mps2=ba, bias_gyro_radps=bg)
    out = kalman_align(sim.master, sim.slave, {"mode": mode, **PAPER}).details
    bias = slice(S.B_A.start, S.B_G.stop)     # (acc, gyro): the state's order
    p = out.P_final[bias, bias]
    e = np.r_[out.bias_acc_mps2[-1] - ba, out.bias_gyro_radps[-1] - bg]
    z = e / np.sqrt(np.diag(p))
    return float(e @ np.linalg.solve(p, e)), z


def nees(seeds, jobs, mode):
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        res = list(ex.map(_nees_run, [(k, mode) for k in range(seeds)]))
    vals = np.array([r[0] for r in res])
    z = np.array([r[1] for r in res])
    lo, hi = nees_band(6 * seeds, seeds, level=0.95)
    return vals.mean(), (lo, hi), np.sqrt((z**2).mean(axis=0))


def _paper_run(heading):
    sim = simulate("S1", heading_deg=heading, grade="paper", duration_s=60.0, seed=100 + heading)
    res = kalman_align(sim.master, sim.slave, PAPER)
    est = np.column_stack([res.series[c] for c in C.SERIES_BIAS])
    truth = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
    return t10(res.series[C.TIME], est, truth)


def paper_t10(jobs):
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        return np.max(np.array(list(ex.map(_paper_run, range(0, 360, 45)))), axis=0)


def _obs_run(args):
    scen, meas = args
    sim = simulate(scen, heading_deg=30.0, grade="paper", duration_s=60.0, seed=7)
    res = kalman_align(sim.master, sim.slave, {"measurements": meas, **PAPER})
    ratio = np.r_[res.sigma_bias_acc_mps2 / res.extra["prior_sigma_bias_acc_mps2"],
                  res.sigma_bias_gyro_radps / res.extra["prior_sigma_bias_gyro_radps"]]
    obs = res.observable["bias_acc"] + res.observable["bias_gyro"]
    return scen, meas, ratio, obs


def observability(jobs):
    cases = [(s, m) for s in ("S1", "S2", "S3", "S4") for m in ("velocity", "velocity+attitude")]
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        return list(ex.map(_obs_run, cases))


def report(seeds, jobs) -> str:
    t_start = time.perf_counter()
    lines = [BEGIN, "## Kalman filter: `python3 -m benchmarks.mc_kalman --seeds %d --write`" % seeds, ""]
    load0 = load_average()
    lines.append("")                  # the machine line: written at the end, with the load average after
    machine_at = len(lines) - 1
    lines.append("")
    lines.append("Wall time of one 60 s record at 100 Hz (6001 epochs), velocity+attitude matching at 10 Hz, "
                 "15 states unless stated, default passes (feedback: 1; feedforward and with mu: relinearising until they settle), median of 5:")
    lines.append("")
    lines.append("| mode | wall time per 60 s run | CPU time per run | IMU epochs per CPU second |")
    lines.append("|---|---|---|---|")
    for mode, med, cpu, eps in wall_times():
        lines.append(f"| {mode} | {med:.3f} s | {cpu:.3f} s | {eps:,.0f} |")
    lines.append("")
    for mode in ("feedback", "feedforward"):
        mean, (lo, hi), zrms = nees(seeds, jobs, mode)
        verdict = "inside" if lo <= mean <= hi else "OUTSIDE"
        lines.append(f"NEES of the six final bias errors over {seeds} seeds (S1, 60 s, paper noise, random "
                     f"heading, biases drawn from the prior, {mode} mode, default passes): mean **{mean:.3f}**, "
                     f"{verdict} the 95 % band [{lo:.3f}, {hi:.3f}] of the mean of {seeds} chi-square(6). "
                     "RMS of error/sigma per axis: " + ", ".join(f"{a} {v:.2f}" for a, v in zip(AXES, zrms)) + ".")
        lines.append("")
    settle = paper_t10(jobs)
    lines.append("The paper's experiment (S1, paper grade, headings 0..315 deg, 60 s): T10 per axis, worst of "
                 "the eight headings: " + ", ".join(f"{a} {v:.1f} s" for a, v in zip(AXES, settle)) + ".")
    lines.append("")
    lines.append("Velocity-only vs velocity+attitude matching (60 s, heading 30 deg, paper grade): final "
                 "sigma / prior sigma per bias axis; * = flagged unobservable (sigma > 0.5 prior).")
    lines.append("")
    lines.append("| scenario | matching | " + " | ".join(AXES) + " |")
    lines.append("|---|---|" + "---|" * 6)
    for scen, meas, ratio, obs in observability(jobs):
        cells = [f"{r:.2g}{'' if o else ' *'}" for r, o in zip(ratio, obs)]
        lines.append(f"| {scen} | {meas} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("In S1 (constant forward acceleration a) with velocity matching alone the lateral velocity "
                 "error grows as (a b_gz + g b_gx) t^2 / 2: heading and roll errors act through one "
                 "combination, dominated by g b_gx, so gyro x is partly and gyro z hardly determined; a "
                 "changing specific force (S3 roll, S4 turns) separates them.")
    lines.append("")
    lines.append("In S2 cruise with velocity matching alone the heading error does not reach the velocity "
                 "(f = -g is parallel to it) and only the Earth-rate coupling tells a little in 60 s: the "
                 "vertical gyro bias keeps ~0.9 of its prior sigma. Matching attitude measures it directly.")
    lines.append(f"(benchmark wall time {time.perf_counter() - t_start:.0f} s)")
    lines.append(END)
    lines[machine_at] = (machine_line(load0) + f"; {jobs} worker processes (other work shares the cores: CPU time "
                         "is the steadier figure).")
    return "\n".join(lines)


def write_readme(section: str) -> None:
    """The section into benchmarks/results/kalman.md, between its markers (the rest of the page kept)."""
    splice(RESULTS / "kalman.md", section, BEGIN, END, title="Kalman filter: speed, NEES, observability")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--write", "--write-readme", dest="write_readme", action="store_true")
    args = p.parse_args(argv)
    section = report(args.seeds, args.jobs)
    print(section)
    if args.write_readme:
        write_readme(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
