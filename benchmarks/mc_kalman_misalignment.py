"""The Kalman filter with the mounting misalignment estimated: error over sigma by grade, with and without a misalignment, told the grade or not.

    python3 -m benchmarks.mc_kalman_misalignment [--seeds 2] [--backend python|c] [--jobs 2] [--write]

Runs aligner.estimators.kalman.method.kalman_align with estimate_misalignment=True and
the automatic passes (passes=None) on 60-s records at 100 Hz: the scenarios S1 (heading 0
and 45 deg), S2, S3 and S4, the grades paper, tactical and consumer, a true mounting
misalignment of zero or MISALIGNMENT_RAD[grade] (body axes, rad), the filter told the
grade or given nothing (the noise and the priors then measured from the record), seeds
0 .. --seeds - 1. Per run: the nine errors over sigma (the biases' and mu's final
estimate minus the truth, over the final sigma; unobservable axes included: the
filter's own values), the consistency check's verdict, the passes run and whether they
settled (aligner.estimators.kalman.filter.AUTOMATIC_PASS_CHANGE_SIGMA).

The table, one row per (grade, true misalignment, grade given): the runs, the RMS and
the largest |error / sigma|, the share within 2 sigma (0.954 for Gaussian errors), the
runs the consistency check called consistent, and the passes (median, largest; the runs
whose passes settled before AUTOMATIC_MAX_PASSES).

--write splices the table into benchmarks/results/kalman_misalignment.md (one section
per backend), stamped with the commit and the command.
"""
from __future__ import annotations

import argparse
import statistics
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from benchmarks.harness import RESULTS, command, load_average, machine_line, made_at, splice

PAGE = RESULTS / "kalman_misalignment.md"
#: the true mounting misalignment of the "set" rows, rad, body axes
MISALIGNMENT_RAD = {"paper": (0.004, -0.003, 0.006), "tactical": (0.004, -0.003, 0.006),
                    "consumer": (0.01, -0.008, 0.015)}
GRADES = ("paper", "tactical", "consumer")
SCENARIOS = (("S1", 0.0), ("S1", 45.0), ("S2", 0.0), ("S3", 0.0), ("S4", 0.0))


def one_run(case: tuple) -> dict:
    """The errors over sigma and the verdicts of one run (module docstring): case = (grade,
    scenario, heading_deg, misalignment "zero" | "set", grade_given, seed, backend)."""
    from aligner.estimators.kalman.method import kalman_align
    from aligner.sim.simulator import simulate

    grade, scenario, heading, mu_kind, given, seed, backend = case
    extra = {} if mu_kind == "zero" else {"misalignment_rad": list(MISALIGNMENT_RAD[grade])}
    sim = simulate(scenario, heading_deg=heading, grade=grade, duration_s=60.0, rate_hz=100.0, seed=seed, **extra)
    settings = {"estimate_misalignment": True, "backend": backend, **({"grade": grade} if given else {})}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = kalman_align(sim.master, sim.slave, settings)
    out, truth = res.details, sim.truth
    mu_true = np.asarray(truth.params["misalignment_rad"], dtype=float)
    z = np.concatenate([(out.bias_acc_mps2[-1] - truth.bias_acc_mps2) / out.sigma_bias_acc_mps2[-1],
                        (out.bias_gyro_radps[-1] - truth.bias_gyro_radps) / out.sigma_bias_gyro_radps[-1],
                        (out.misalignment_rad[-1] - mu_true) / out.sigma_misalignment_rad[-1]])
    return {"key": (grade, mu_kind, given), "z": z, "consistent": bool(res.consistency["consistent"]),
            # getattr: the script also runs on code from before the passes' stopping rule (the page's
            # "before" figures), whose output has no passes_converged (two passes, taken as settled)
            "passes": int(out.passes), "settled": getattr(out, "passes_converged", None) is not False}


def table(rows: list) -> str:
    """The Markdown table of the runs' rows (module docstring)."""
    lines = ["| grade | true mu | grade given | runs | RMS error/sigma | max abs error/sigma | within 2 sigma "
             "| consistent | passes: median, max (settled) |", "|---|---|---|---|---|---|---|---|---|"]
    for grade in GRADES:
        for mu_kind in ("zero", "set"):
            for given in (True, False):
                rs = [r for r in rows if r["key"] == (grade, mu_kind, given)]
                if not rs:
                    continue
                z = np.array([r["z"] for r in rs])
                passes = [r["passes"] for r in rs]
                mu_txt = "0" if mu_kind == "zero" else ", ".join(f"{1e3 * v:g}" for v in MISALIGNMENT_RAD[grade]) + " mrad"
                lines.append(f"| {grade} | {mu_txt} | {'yes' if given else 'no'} | {len(rs)} | "
                             f"{np.sqrt(np.mean(z**2)):.2f} | {np.max(np.abs(z)):.1f} | {np.mean(np.abs(z) < 2):.3f} | "
                             f"{sum(r['consistent'] for r in rs)}/{len(rs)} | {statistics.median(passes):g}, "
                             f"{max(passes)} ({sum(r['settled'] for r in rs)}/{len(rs)}) |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="seeds per case (default 2)")
    ap.add_argument("--backend", choices=("python", "c"), default="python", help="the filter (default python)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--write", action="store_true", help="splice the table into " + str(PAGE.relative_to(RESULTS.parent.parent)))
    a = ap.parse_args(argv)
    if a.seeds < 1 or a.jobs < 1:
        ap.error("--seeds and --jobs must be at least 1")
    load0 = load_average()
    cases = [(g, sc, hd, mu, given, seed, a.backend) for g in GRADES for sc, hd in SCENARIOS
             for mu in ("zero", "set") for given in (True, False) for seed in range(a.seeds)]
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(one_run, cases))
    body = table(rows)
    print(body)
    if a.write:
        begin, end = f"<!-- kalman_misalignment_{a.backend}:begin -->", f"<!-- kalman_misalignment_{a.backend}:end -->"
        cmd = command("mc_kalman_misalignment", f"--seeds {a.seeds}", f"--backend {a.backend}", "--write")
        section = "\n".join([begin, f"## backend={a.backend}", "", made_at(cmd) + " " + machine_line(load0), "",
                             body, end])
        splice(PAGE, section, begin, end, title="Kalman filter, mounting misalignment estimated: error over sigma")


if __name__ == "__main__":
    main()
