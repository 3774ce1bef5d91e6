"""The Kalman filter on a flexing slave, with and without the flexure states.

    nice -n 10 python3 -m benchmarks.mc_kalman_flexure --seeds 30 --write
    nice -n 10 python3 -m benchmarks.mc_kalman_flexure --defaults --seeds 20 --write

--defaults: no grade given (the filter's default: its noise, bias prior and measurement
noise measured from the record, aligner.estimators.kalman.noise.noise_from_record; with the flexure states
the model's share is taken out of what the record measures); without it the grade's
noise and bias prior (grade tactical).

Records: aligner.sim.simulator.simulate with flexure_sigma_rad (the simulator's own flexure,
docs/sensor-model.md section 6): S4 (and S3), 60 s at 100 Hz, tactical-grade noise and
biases (the simulator's draw: 1 mg, 1 deg/h per axis, random signs), random heading, no
axis matrices; the slave flexes with the filter's default flexure parameters (2 Hz,
damping 0.1, 1 mrad per axis). Each record runs through the default Kalman filter (feedback, velocity+attitude)
twice: without the flexure states (the 15-state filter) and with flexure="gauss-markov". Per
case: the RMS over seeds of the final bias errors and the mean of their sigma (per
triad) and their ratio, the NEES of the six final bias errors, its mean over seeds
against the 95 % band of the mean of n chi-square(6) variables, and the mean over seeds
of the filter's NIS per degree of freedom (its consistency statistic; 1 when the
innovations are as large as the filter predicts).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from aligner.estimators.kalman.method import kalman_align
from aligner.sim.simulator import simulate
from benchmarks.harness import RESULTS, splice

ROOT = Path(__file__).resolve().parent.parent

GRADE = "tactical"
FLEX = dict(freq_hz=2.0, damping=0.1, sigma_rad=1e-3)
MARKERS = {False: ("<!-- flexure:begin -->", "<!-- flexure:end -->"),
           True: ("<!-- flexure-defaults:begin -->", "<!-- flexure-defaults:end -->")}


def one(scenario: str, seed: int, defaults: bool = False, duration_s: float = 60.0) -> dict:
    rng = np.random.default_rng(10_000 + seed)
    rec = simulate(scenario, heading_deg=float(rng.uniform(0, 360)), grade=GRADE, duration_s=duration_s, seed=seed,
                   flexure_sigma_rad=FLEX["sigma_rad"], flexure_freq_hz=FLEX["freq_hz"],
                   flexure_damping=FLEX["damping"])
    b_a, b_g = np.asarray(rec.truth.bias_acc_mps2), np.asarray(rec.truth.bias_gyro_radps)
    out = {}
    for on in (False, True):
        settings = {"flexure": "gauss-markov" if on else "none", **({} if defaults else {"grade": GRADE})}
        res = kalman_align(rec.master, rec.slave, settings)
        o = res.details
        err = np.r_[o.bias_acc_mps2[-1] - b_a, o.bias_gyro_radps[-1] - b_g]
        idx = np.r_[0:3, 3:6] + 9          # B_A, B_G in the reduced state (the base states come first)
        p = o.P_final[np.ix_(idx, idx)]
        out[on] = dict(err=err, sig=np.r_[o.sigma_bias_acc_mps2[-1], o.sigma_bias_gyro_radps[-1]],
                       nees=float(err @ np.linalg.solve(p, err)), nis=float(res.consistency["statistic"]))
    return out


def table(scenarios, seeds: int, defaults: bool = False, duration_s: float = 60.0) -> str:
    lines = ["| scenario | filter | RMS error acc (m/s^2) | mean sigma acc | sigma / error | RMS error gyro (rad/s) "
             "| mean sigma gyro | sigma / error | mean NEES (6 dof) | 95 % band | inside | mean NIS per dof |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * seeds) / seeds
    for sc in scenarios:
        runs = [one(sc, k, defaults, duration_s) for k in range(seeds)]
        for on, name in ((False, "without flexure states"), (True, "with flexure states")):
            e = np.array([r[on]["err"] for r in runs])
            s = np.array([r[on]["sig"] for r in runs])
            nees = np.array([r[on]["nees"] for r in runs])
            m = float(nees.mean())
            ea, eg = np.sqrt(np.mean(e[:, :3]**2)), np.sqrt(np.mean(e[:, 3:]**2))
            sa, sg = s[:, :3].mean(), s[:, 3:].mean()
            nis = float(np.mean([r[on]["nis"] for r in runs]))
            lines.append(f"| {sc} | {name} | {ea:.3g} | {sa:.3g} | {sa / ea:.3g} | {eg:.3g} | {sg:.3g} | {sg / eg:.3g} "
                         f"| {m:.3g} | [{lo:.2f}, {hi:.2f}] | {'yes' if lo <= m <= hi else 'no'} | {nis:.3g} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--scenarios", default="S4,S3")
    p.add_argument("--defaults", action="store_true",
                   help="no grade given: the filter's noise, bias prior and measurement noise from the record")
    p.add_argument("--duration", type=float, default=60.0, help="record length, s")
    p.add_argument("--write", "--write-readme", dest="write_readme", action="store_true")
    a = p.parse_args(argv)
    t0 = time.time()
    tab = table(a.scenarios.split(","), a.seeds, a.defaults, a.duration)
    begin, end = MARKERS[a.defaults]
    cmd = (f"nice -n 10 python3 -m benchmarks.mc_kalman_flexure{' --defaults' if a.defaults else ''} --seeds {a.seeds}"
           + (f" --duration {a.duration:g}" if a.duration != 60.0 else "") + " --write")
    noise = ("no grade given: the noise densities, bias prior and measurement noise measured from the record "
             "(aligner.estimators.kalman.noise.noise_from_record; with the flexure states, the flexure model's share taken out of "
             "what the record measures)" if a.defaults else
             f"grade {GRADE} given (its noise densities and bias prior)")
    text = (f"{begin}\n## Flexure{', default noise settings' if a.defaults else ''}: `{cmd}`\n\n"
            f"{a.seeds} seeds per scenario: aligner.sim.simulator records (flexure_sigma_rad), {a.duration:g} s at 100 Hz, tactical-grade "
            f"noise and biases (the simulator's draw), random heading, the slave flexing (second-order Gauss-Markov per axis, {FLEX['freq_hz']:g} Hz, damping "
            f"{FLEX['damping']:g}, {FLEX['sigma_rad'] * 1e3:g} mrad; docs/sensor-model.md section 6); the default "
            "Kalman filter (feedback, velocity+attitude at 10 Hz) without and with `flexure=gauss-markov` (the same "
            f"parameters); {noise}. NEES of the six final bias errors against their covariance; the band is the "
            "95 % band of the mean of that many chi-square(6); NIS per dof: the filter's consistency statistic.\n\n"
            f"{tab}\n\n(benchmark wall time {time.time() - t0:.0f} s)\n{end}")
    print(text)
    if a.write_readme:
        splice(RESULTS / "kalman_flexure.md", text, begin, end, title="Kalman filter on a flexing slave")
    return 0


if __name__ == "__main__":
    sys.exit(main())
