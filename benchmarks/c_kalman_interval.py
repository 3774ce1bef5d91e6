"""What propagating the C Kalman filter's covariance once per measurement interval does to its accuracy.

    python3 -m benchmarks.c_kalman_interval [--seeds 10]

The C filter (aligner.estimate(..., method="kalman", backend="c"), every other setting
the Monte Carlo campaign's for the grade: aligner.evaluation.montecarlo.method_settings)
run twice on each simulated record: as it is (x and P propagated every IMU step, the
Python filter's model) and with aligner_kf_config_t.propagate_per_update = 1 (one step
of the measurement interval's length with F, G at the interval's mean point: c/aligner_kf_interval.c),
set on the configuration aligner.runtime.c_kalman.run_c hands to run_record. Records:
S1 at headings 0 and 45 deg, S2, S3, S4, each in the paper, tactical and consumer grade,
60 s at 100 Hz (updates at 10 Hz), seeds 0 .. N-1; the filter with its 15 states and with
21 (mu and the lever arm). Per grade and state count, over the records and the six bias
axes with a finite estimate and sigma in both runs (estimate() gives NaN on an axis the
record does not determine): the largest change of an estimate in units of the per-step sigma, the range of the
sigma ratio (per-interval / per-step), and for both models the RMS of (estimate - truth)
/ sigma and the share of axes within 2 sigma of the truth (the sigmas are the method's
own, before the walk's widening: aligner.estimators.wander.method_sigmas).
"""
from __future__ import annotations

import argparse
import contextlib
import warnings

import numpy as np

import aligner.runtime.c_kalman as ck
from aligner.estimators.estimate import estimate
from aligner.estimators.wander import method_sigmas
from aligner.evaluation.montecarlo import method_settings
from aligner.sim.simulator import simulate
from benchmarks.harness import load_average, machine_line

PLACES = (("S1", 0.0), ("S1", 45.0), ("S2", 0.0), ("S3", 0.0), ("S4", 0.0))
GRADES = ("paper", "tactical", "consumer")
STATES = {15: {}, 21: {"estimate_misalignment": True, "estimate_lever_arm": True}}


@contextlib.contextmanager
def per_update():
    """run_c's configurations with propagate_per_update = 1 inside the block."""
    original = ck.run_record

    def patched(cfg, *args, **kwargs):
        cfg.propagate_per_update = 1
        return original(cfg, *args, **kwargs)

    ck.run_record = patched
    try:
        yield
    finally:
        ck.run_record = original


def one(sim, grade: str, extra: dict):
    """(estimate (6,), sigma (6,)) of the C filter's biases on sim."""
    res = estimate(sim.master, sim.slave, method="kalman", backend="c", **method_settings("kalman", grade), **extra)
    return (np.concatenate([res.bias_acc_mps2, res.bias_gyro_radps]), np.concatenate(method_sigmas(res)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per record (0 .. N-1)")
    args = ap.parse_args(argv)
    # estimate()'s plausibility notes (e.g. the paper grade's NIS above its band on these
    # records) are the same for both runs and not what this script measures
    warnings.simplefilter("ignore")
    load0 = load_average()
    rows = []
    for states, extra in STATES.items():
        for grade in GRADES:
            shift, ratio, err_a, err_b = [], [], [], []
            for sc, heading in PLACES:
                for seed in range(args.seeds):
                    sim = simulate(sc, heading_deg=heading, grade=grade, duration_s=60, rate_hz=100, seed=seed)
                    truth = np.concatenate([sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps])
                    est_a, sig_a = one(sim, grade, extra)
                    with per_update():
                        est_b, sig_b = one(sim, grade, extra)
                    shift.append(np.abs(est_b - est_a) / sig_a)
                    ratio.append(sig_b / sig_a)
                    err_a.append((est_a - truth) / sig_a)
                    err_b.append((est_b - truth) / sig_b)
            shift_v, ratio_v = np.array(shift), np.array(ratio)
            ea, eb = np.array(err_a), np.array(err_b)
            ok = np.isfinite(ea) & np.isfinite(eb) & np.isfinite(shift_v) & np.isfinite(ratio_v)
            shift_v, ratio_v, ea, eb = shift_v[ok], ratio_v[ok], ea[ok], eb[ok]
            rows.append((states, grade, ea.size, shift_v.max(), float(np.median(shift_v)), ratio_v.min(), ratio_v.max(),
                         np.sqrt(np.mean(ea ** 2)), np.sqrt(np.mean(eb ** 2)), np.mean(np.abs(ea) <= 2),
                         np.mean(np.abs(eb) <= 2)))
    print(f"command: python3 -m benchmarks.c_kalman_interval --seeds {args.seeds}")
    print(f"data: {', '.join(f'{s}@{h:g}' for s, h in PLACES)} x {', '.join(GRADES)}, 60 s at 100 Hz, seeds 0-"
          f"{args.seeds - 1}; {machine_line(load0)}")
    print()
    print("| states | grade | axes | max shift / sigma | median shift / sigma | sigma ratio min | max "
          "| RMS err/sigma per step | per interval | within 2 sigma per step | per interval |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for st, grade, n, smax, smed, rmin, rmax, rms_a, rms_b, cov_a, cov_b in rows:
        print(f"| {st} | {grade} | {n} | {smax:.2e} | {smed:.2e} | {rmin:.6f} | {rmax:.6f} | {rms_a:.3f} | {rms_b:.3f} "
              f"| {cov_a:.3f} | {cov_b:.3f} |")


if __name__ == "__main__":
    main()
