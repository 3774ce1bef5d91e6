"""Monte Carlo of the windowed estimator's axis matrices M_a, M_g against the Cramer-Rao bound.

    nice -n 10 python3 -m benchmarks.mc_windowed_axis_matrices [--runs 20] [--first-seed 0]
        [--scenario S3 S4] [--grade industrial] [--noise-scale 1] [--sandwich]

Each run: aligner.sim.simulator.simulate(scenario, grade, seed, 60 s, 100 Hz, instant samples,
draw_axis_matrices=True): the simulator's own slave model (docs/sensor-model.md), M_a
and M_g drawn from the grade's sizes (industrial: 500 ppm scale factors, 500 urad axis
misalignments), the grade's biases (drawn signs) and white noise; the grade's bias
instability switched off (gm_sigma_*=0: the windowed model's biases are constants).
Batch window, both flags on, the grade's noise densities given. Prints per entry the
efficiency (RMS error over the runs / the mean reported sigma, the bound of the window;
the claim is <= 1.2) with the 95 % band an efficient estimator's ratio falls in at that
many runs (sqrt(chi2_m / m)), the largest |error| / sigma over the runs (3 sigma claim),
how many runs flag it observable, and the mean sigma; then the pooled ratio over every
determined entry.

The scenarios are deterministic: the runs differ by their noise, biases and matrices
only. --noise-scale s simulates the slave's white noise s times the grade's while the
fit still assumes the grade's: with s = 1e-3 the ratios are the model's own error (its
exactness in the matrices and biases, and the convergence of the Gauss-Newton solve) in
sigma, to be ~1e-3, not the noise's. --sandwich: for the first seed only, the standard
deviation the record's own residuals imply against the reported sigma: P (sum_l sum_k
J_k^T Gamma_l J_k+l) P with Gamma_l the residuals' 6x6 autocovariance at lag l (0..5,
measured at the solution; instant samples make neighbouring steps' noise correlated)
and P the reported covariance. A ratio of 1 (to the few % that Gamma, estimated from one
record, is uncertain by) says
the sigma is the estimate's covariance under the noise the record really has.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from aligner.core.grades import noise_densities
from aligner.estimators.segments import matrix_to_sym
from aligner.estimators.windowed.data import prepare
from aligner.estimators.windowed.method import estimate_windowed
from aligner.estimators.windowed.model import PARAM_NAMES, SYM_NAMES
from aligner.estimators.windowed.solve import active_mask, evaluate_steps, gauss_newton
from aligner.sim.simulator import simulate

ROOT = Path(__file__).resolve().parent.parent

GRADE = "industrial"
NAMES = [f"b_a_{a}" for a in "xyz"] + [f"b_g_{a}" for a in "xyz"] + \
    [f"M_a_{s}" for s in SYM_NAMES] + [f"M_g_{s}" for s in SYM_NAMES]
#: the simulator's options of every run besides scenario, grade and seed
SIM_OPTIONS = dict(duration_s=60.0, rate_hz=100.0, draw_axis_matrices=True, gm_sigma_acc_mps2=0.0,
                   gm_sigma_gyro_radps=0.0)


def truth_vector(sim) -> np.ndarray:
    """(18,) the drawn truth: b_a, b_g, then M_a, M_g as their SYM_ORDER entries."""
    p = sim.truth.params
    return np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps, matrix_to_sym(p["axis_matrix_acc"]),
                 matrix_to_sym(p["axis_matrix_gyro"])]


def result_vectors(r):
    """(estimate (18,), sigma (18,)) of a windowed result in the order of NAMES (NaN where
    unobservable)."""
    est = np.r_[r.bias_acc_mps2, r.bias_gyro_radps, matrix_to_sym(r.axis_matrix_acc),
                matrix_to_sym(r.axis_matrix_gyro)]
    sig = np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps, matrix_to_sym(r.sigma_axis_matrix_acc),
                matrix_to_sym(r.sigma_axis_matrix_gyro)]
    return est, sig


def run(seed: int, scenario: str, grade: str = GRADE, noise_scale: float = 1.0):
    """(error (18,), sigma (18,)) of one seeded run (NaN where unobservable); the slave's
    white noise noise_scale times the grade's (the fit assumes the grade's)."""
    n_acc, n_gyro = noise_densities(grade)
    noise = {} if noise_scale == 1.0 else dict(vrw_mps_rts=list(n_acc * noise_scale),
                                                 arw_rad_rts=list(n_gyro * noise_scale))
    sim = simulate(scenario, grade=grade, seed=seed, **SIM_OPTIONS, **noise)
    r = estimate_windowed(sim.master, sim.slave, window="batch", vrw_mps_rts=n_acc, arw_rad_rts=n_gyro,
                          estimate_scale_factor=True, estimate_axis_misalignment=True)
    est, sig = result_vectors(r)
    return est - truth_vector(sim), sig


def sandwich(seed: int, scenario: str, grade: str = GRADE, lags: int = 5):
    """{name: sandwich sigma / reported sigma} of the determined unknowns of one record
    (see the module docstring)."""
    n_acc, n_gyro = noise_densities(grade)
    sim = simulate(scenario, grade=grade, seed=seed, **SIM_OPTIONS)
    act = active_mask(estimate_scale_factor=True, estimate_axis_misalignment=True)
    data = prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=True)
    theta, obs, _ = gauss_newton(data, act)
    r, jac = evaluate_steps(data, theta, 0, len(data.dt_s), act)
    jac = jac[:, :, act]
    n = len(r)
    meat = np.zeros((jac.shape[2], jac.shape[2]))
    for lag in range(lags + 1):
        gamma = r[:n - lag].T @ r[lag:] / n
        a = np.einsum("kai,ab,kbj->ij", jac[:n - lag], gamma, jac[lag:])
        meat += a if lag == 0 else a + a.T
    p = obs.pinv
    ratio = np.sqrt(np.diag(p @ meat @ p) / np.diag(p))
    names = [nm for nm, on in zip(PARAM_NAMES, act) if on]
    return {nm: float(q) for nm, q, ok in zip(names, ratio, obs.observable) if ok}


def band(m: int) -> tuple[float, float]:
    """95 % band of RMS(error / sigma) over m runs when sigma is the true standard deviation."""
    lo, hi = np.sqrt(stats.chi2.ppf([0.025, 0.975], m) / m)
    return float(lo), float(hi)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + runs - 1")
    ap.add_argument("--scenario", nargs="+", default=["S3", "S4"])
    ap.add_argument("--grade", default=GRADE)
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="the simulated white noise over the grade's (the fit assumes the grade's)")
    ap.add_argument("--sandwich", action="store_true",
                    help="the residuals' own covariance against sigma, first seed (module docstring)")
    args = ap.parse_args(argv)
    if args.sandwich:
        for sc in args.scenario:
            q = sandwich(args.first_seed, sc, args.grade)
            print(f"\n{sc}, grade {args.grade}, seed {args.first_seed}: sandwich sigma / reported sigma")
            print("| unknown | ratio |\n|---|---|")
            for name, v in q.items():
                print(f"| {name} | {v:.3f} |")
        return 0
    seeds = range(args.first_seed, args.first_seed + args.runs)
    fmt = ".2f" if args.noise_scale == 1.0 else ".1e"
    for sc in args.scenario:
        out = [run(i, sc, args.grade, args.noise_scale) for i in seeds]
        err, sig = np.array([o[0] for o in out]), np.array([o[1] for o in out])
        scale = "" if args.noise_scale == 1.0 else f", noise {args.noise_scale:g} x the grade's"
        print(f"\n{sc}, grade {args.grade}{scale}, seeds {seeds.start}..{seeds.stop - 1}")
        print("| unknown | observable runs | RMS error / mean sigma (95 % band) | max abs error / sigma | mean sigma |")
        print("|---|---|---|---|---|")
        for k, name in enumerate(NAMES):
            ok = np.isfinite(err[:, k]) & np.isfinite(sig[:, k])
            if not ok.any():
                print(f"| {name} | 0 | - | - | - |")
                continue
            e, s = err[ok, k], sig[ok, k]
            lo, hi = band(int(ok.sum()))
            print(f"| {name} | {ok.sum()} | {np.sqrt(np.mean(e * e)) / np.mean(s):{fmt}} ({lo:.2f}..{hi:.2f}) | "
                  f"{np.max(np.abs(e / s)):{fmt}} | {np.mean(s):.2e} |")
        z = err / sig
        ok = np.isfinite(z)
        lo, hi = band(int(ok.sum()))
        print(f"\npooled over {ok.sum()} determined entries: RMS error / sigma "
              f"{np.sqrt(np.mean(z[ok] ** 2)):{fmt}} (95 % band {lo:.2f}..{hi:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
