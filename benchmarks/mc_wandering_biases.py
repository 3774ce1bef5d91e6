"""Every method on records whose biases wander: the bias at the end of the record against its sigma.

Records: scenarios S3 and S4, the paper grade and the industrial (STIM300-class MEMS)
grade, its own Gauss-Markov instability off; each bias a random walk of density N/20 per
sqrt(s) (N the grade's white-noise density of that sensor) on top of its turn-on value,
drawn by the simulator (bias_rw_acc_mps2_rts, bias_rw_gyro_radps_rts). Every method at
its defaults (aligner.estimate), records of --duration-s (default 60 s and 600 s).

Per method and case: the RMS over runs and axes of (end estimate - true end value) /
sigma, the largest |error| / sigma, the fraction of axes with a random walk found
(bias_instability q > 0), and on the constant-bias twin records (same seeds, no walk)
the RMS error / Cramér-Rao-like sigma of today's estimate (the estimate is not changed
by the wander analysis, only its sigma and the mean's), and the sigma growth: the end
value's sigma over the method's own (median and largest), the price of covering the walk
the record cannot exclude (bias_instability q_cover).

    python3 -m benchmarks.mc_wandering_biases [--runs 4] [--durations 60,600] [--methods ...] [--biases walk]

writes benchmarks/results/mc_wandering_biases.md.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

import aligner
from aligner.core.grades import grade as sensor_grade
from aligner.sim.simulator import simulate

from .harness import RESULTS, command, machine_line, made_at

METHODS = ("differential", "imu", "kalman", "windowed")
SCENARIOS = ("S3", "S4")
GRADES = ("paper", "industrial")
#: the random walk's density over the white-noise density
RW_FRACTION = 1.0 / 20.0


def densities(grade: str, rate_hz: float) -> tuple[float, float]:
    """The grade's white-noise densities (acc m/s/sqrt(s), gyro rad/sqrt(s))."""
    g = sensor_grade(grade)
    n_a = g.vrw_mps_rts if g.vrw_mps_rts is not None else g.noise_std_acc_mps2 / math.sqrt(rate_hz)
    n_g = g.arw_rad_rts if g.arw_rad_rts is not None else g.noise_std_gyro_radps / math.sqrt(rate_hz)
    return float(n_a), float(n_g)


def one(method, scenario, grade, seed, duration_s, wander: bool):
    n_a, n_g = densities(grade, 100.0)
    kw = dict(gm_sigma_gyro_radps=0.0)
    if wander:
        kw.update(bias_rw_acc_mps2_rts=RW_FRACTION * n_a, bias_rw_gyro_radps_rts=RW_FRACTION * n_g)
    sim = simulate(scenario, heading_deg=45.0 * (seed % 8), grade=grade, duration_s=duration_s, seed=seed, **kw)
    res = aligner.estimate(sim.master, sim.slave, method=method)
    end = np.r_[sim.bias_acc_series_mps2[-1], sim.bias_gyro_series_radps[-1]]
    mean = np.r_[sim.bias_acc_series_mps2.mean(axis=0), sim.bias_gyro_series_radps.mean(axis=0)]
    est = np.r_[res.bias_acc_mps2, res.bias_gyro_radps]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    bm = res.bias_mean
    est_m = np.r_[bm["bias_acc_mean_mps2"], bm["bias_gyro_mean_radps"]]
    sig_m = np.r_[bm["sigma_bias_acc_mean_mps2"], bm["sigma_bias_gyro_mean_radps"]]
    crb = np.r_[[n_a] * 3, [n_g] * 3] / math.sqrt(duration_s)
    q = np.r_[res.bias_instability["acc"]["q"], res.bias_instability["gyro"]["q"]]
    sig0 = np.r_[res.bias_instability["acc"]["sigma_method"], res.bias_instability["gyro"]["sigma_method"]]
    return dict(z_end=(est - end) / sig, z_before=(est - end) / sig0, z_mean=(est_m - mean) / sig_m, err_crb=(est - end) / crb,
                found=q > 0, growth=sig / sig0)


def table(rows):
    out = ["| record s | biases | method | scenario | grade | runs | RMS z end before | RMS z end | max abs z end | "
           "RMS z mean | walk found | RMS err/CRB | sigma growth median | sigma growth max |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['duration']:g} | {r['biases']} | {r['method']} | {r['scenario']} | {r['grade']} | "
                   f"{r['runs']} | {r['rms_zb']:.2f} | {r['rms_z']:.2f} | {r['max_z']:.2f} | {r['rms_zm']:.2f} | "
                   f"{100 * r['found']:.0f} % | {r['rms_crb']:.3f} | {r['growth_med']:.2f} | {r['growth_max']:.2f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="seeds per case (default 4)")
    ap.add_argument("--durations", default="60,600", help="record lengths, s (default 60,600)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--biases", default="both", choices=("both", "walk", "constant"),
                    help="the random-walk records, their constant twins, or both (default)")
    ap.add_argument("--out", default=str(RESULTS / "mc_wandering_biases.md"))
    a = ap.parse_args(argv)
    durations = [float(x) for x in a.durations.split(",")]
    methods = a.methods.split(",")
    rows = []
    t0 = time.process_time()
    for duration in durations:
        for wander in {"both": (True, False), "walk": (True,), "constant": (False,)}[a.biases]:
            for method in methods:
                for scenario in SCENARIOS:
                    for grade in GRADES:
                        zs, zm, ec, fd, zb, gr = [], [], [], [], [], []
                        # each case its own seeds (independent cases; the twin records share them)
                        base = 1000 * (SCENARIOS.index(scenario) * len(GRADES) + GRADES.index(grade))
                        for seed in range(base + 1, base + a.runs + 1):
                            o = one(method, scenario, grade, seed, duration, wander)
                            zs.append(o["z_end"])
                            zb.append(o["z_before"])
                            zm.append(o["z_mean"])
                            ec.append(o["err_crb"])
                            fd.append(o["found"])
                            gr.append(o["growth"])
                        zs, zm, ec, fd, zb, gr = (np.concatenate(x) for x in (zs, zm, ec, fd, zb, gr))
                        rows.append(dict(duration=duration, biases="random walk N/20" if wander else "constant",
                                         method=method, scenario=scenario, grade=grade, runs=a.runs,
                                         rms_zb=float(np.sqrt(np.mean(zb ** 2))),
                                         rms_z=float(np.sqrt(np.mean(zs ** 2))), max_z=float(np.max(np.abs(zs))),
                                         rms_zm=float(np.sqrt(np.mean(zm ** 2))), found=float(np.mean(fd)),
                                         rms_crb=float(np.sqrt(np.mean(ec ** 2))),
                                         growth_med=float(np.median(gr)), growth_max=float(np.max(gr))))
                        print(table(rows[-1:]).splitlines()[-1], flush=True)
                        write(a, rows, t0)
    print(f"wrote {a.out}")


def write(a, rows, t0):
    cmd = command("mc_wandering_biases", f"--runs {a.runs}", f"--durations {a.durations}",
                  *([f"--methods {a.methods}"] if a.methods != ",".join(METHODS) else []),
                  *([f"--biases {a.biases}"] if a.biases != "both" else []),
                  *([f"--out {a.out}"] if a.out != str(RESULTS / "mc_wandering_biases.md") else []))
    text = "\n".join([
        "# Wandering biases: the end value against its sigma, every method",
        "",
        made_at(cmd),
        f"CPU time {time.process_time() - t0:.0f} s. {machine_line()}",
        "",
        "z end: (estimate - true bias at the last sample) / the result's sigma, over runs x 6 axes; z mean: "
        "the same for bias_*_mean against the true mean over the record; walk found: axes with "
        "bias_instability q > 0; RMS err/CRB: the end value's error over N / sqrt(T) (N the grade's "
        "white-noise density). Sigma growth: the result's sigma of the end value over the method's own (median and largest over runs x 6 axes; the walk the record cannot exclude, bias_instability q_cover). RMS z end before: the same error over the method's own sigma (of its "
        "record estimate, without the walk: what the result said before). Headings 45 deg x seed; each "
        "case its own seeds, the constant-bias records the same seeds without the walk.",
        "",
        table(rows),
        ""])
    with open(a.out, "w", encoding="utf-8") as fh:
        fh.write(text)


if __name__ == "__main__":
    main()
