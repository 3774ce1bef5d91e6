"""How often each method's consistency check puts a clean record below and above its band
(the false-alarm rate), against the band's nominal 2.5 % on either side.

    nice -n 10 python3 -m benchmarks.consistency_flag_rates [--records 400] [--duration 20]
        [--methods differential,imu,kalman,windowed] [--backend c] [--workers 2]
        [--walk-fraction 0.2 [--model-walk]] [--label after] [--write]

Each method runs on the same clean records (constant biases -- the grade's own Gauss-Markov
instability off -- and white noise: the model exact):
record k is scenario SCENARIOS[k % 4], grade GRADES[(k // 4) % 5], heading 45 (k % 8) deg,
simulator seed first_seed + k, --duration s at 100 Hz, every method with its default
settings (the noise measured from the record; no grade given), except the differential
method on the consumer grade, which needs feedback (aligner.evaluation.montecarlo.GRADE_SETTINGS).
--walk-fraction F makes the biases wander instead: a random walk of density F times the
grade's white-noise density of each sensor (the simulator's bias_rw_acc_mps2_rts,
bias_rw_gyro_radps_rts); --model-walk (the Kalman filter only) gives the filter those
densities as rw_bias_acc_mps2_rts / rw_bias_gyro_radps_rts, so that its model is exact
again, and without it the walk is left out of every method's model.
--backend c runs the differential method and the Kalman filter on the C runtime (the same
numbers as Python to rounding, several times faster).

Per method: the records whose statistic is below its 95 % two-sided band and above it,
each against the binomial 95 % range of the count at the nominal 2.5 %; the mean of the
statistic. Only a statistic above the band makes a result inconsistent (the check is
upper-only); the rate below says whether the band's lower half means anything too.
--write puts the table into benchmarks/results/consistency_flag_rates.md as the section of
--label (e.g. "before" and "after" a change), with the command, commit, machine and load.
"""
from __future__ import annotations

import argparse
import time
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from benchmarks.harness import RESULTS, command, load_average, machine_line, made_at, splice

SCENARIOS = ("S1", "S2", "S3", "S4")
GRADES = ("paper", "navigation", "tactical", "industrial", "consumer")
METHODS = ("differential", "imu", "kalman", "windowed")
#: the nominal rate on either side of a 95 % two-sided band
NOMINAL = 0.025
OUT = RESULTS / "consistency_flag_rates.md"


def record_case(k: int) -> tuple[str, str, float]:
    """(scenario, grade, heading deg) of record k."""
    return SCENARIOS[k % len(SCENARIOS)], GRADES[(k // len(SCENARIOS)) % len(GRADES)], 45.0 * (k % 8)


def one(method: str, k: int, duration_s: float, first_seed: int = 1, backend: str = "python",
        walk_fraction: float = 0.0, model_walk: bool = False) -> dict:
    """The consistency entry (statistic, band, consistent) of `method` on record k: clean, or
    with random-walk biases of walk_fraction times the white-noise densities (given to the
    Kalman filter with model_walk)."""
    from aligner import estimate
    from aligner.evaluation.montecarlo import GRADE_SETTINGS
    from aligner.sim.simulator import simulate
    from benchmarks.mc_wandering_biases import densities

    scenario, grade, heading = record_case(k)
    sim_kw: dict = dict(gm_sigma_acc_mps2=0.0, gm_sigma_gyro_radps=0.0)
    kw = dict(GRADE_SETTINGS.get((method, grade), {}))
    if walk_fraction > 0:
        n_acc, n_gyro = densities(grade, 100.0)
        sim_kw.update(bias_rw_acc_mps2_rts=walk_fraction * n_acc, bias_rw_gyro_radps_rts=walk_fraction * n_gyro)
        if model_walk:
            kw.update(rw_bias_acc_mps2_rts=walk_fraction * n_acc, rw_bias_gyro_radps_rts=walk_fraction * n_gyro)
    sim = simulate(scenario, heading_deg=heading, grade=grade, seed=first_seed + k, duration_s=duration_s,
                   **sim_kw)
    if backend != "python" and method in ("differential", "kalman"):
        kw["backend"] = backend
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = estimate(sim.master, sim.slave, method=method, **kw).consistency
    return {"k": k, "statistic": float(c["statistic"]), "lo": float(c["band"][0]), "hi": float(c["band"][1]),
            "consistent": bool(c["consistent"])}


def _one(args):
    return one(*args)


def binomial_range(n: int, p: float = NOMINAL) -> tuple[int, int]:
    """The central 95 % range of a binomial(n, p) count."""
    from scipy.stats import binom

    return int(binom.ppf(0.025, n, p)), int(binom.ppf(0.975, n, p))


def rates(entries: list[dict]) -> dict:
    """Counts below and above the band, the mean statistic, of a method's entries."""
    s = np.array([e["statistic"] for e in entries])
    lo = np.array([e["lo"] for e in entries])
    hi = np.array([e["hi"] for e in entries])
    return {"n": len(s), "below": int(np.sum(s < lo)), "above": int(np.sum(~(s <= hi))),
            "flagged": int(sum(not e["consistent"] for e in entries)), "mean": float(np.mean(s)),
            "band": (float(np.median(lo)), float(np.median(hi)))}


def table(results: dict) -> list[str]:
    lines = ["| method | records | below band [95 % range] | above band [95 % range] | flagged inconsistent | "
             "mean statistic | median band |", "|---|---|---|---|---|---|---|"]
    for method, r in results.items():
        a, b = binomial_range(r["n"])
        lines.append(f"| {method} | {r['n']} | {r['below']} ({r['below'] / r['n']:.1%}) [{a}, {b}] | "
                     f"{r['above']} ({r['above'] / r['n']:.1%}) [{a}, {b}] | {r['flagged']} | {r['mean']:.4f} | "
                     f"[{r['band'][0]:.3f}, {r['band'][1]:.3f}] |")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--records", type=int, default=400)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--backend", default="python", choices=("python", "c"))
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--walk-fraction", type=float, default=0.0,
                   help="random-walk biases of this fraction of the white-noise density (default 0: constant)")
    p.add_argument("--model-walk", action="store_true", help="give the Kalman filter the walk's densities")
    p.add_argument("--label", default="after")
    p.add_argument("--write", action="store_true", help=f"write the table into {OUT.name}")
    args = p.parse_args(argv)
    if args.walk_fraction < 0:
        p.error(f"--walk-fraction must be >= 0, got {args.walk_fraction:g}")
    if args.model_walk and (args.walk_fraction == 0 or args.methods != "kalman"):
        p.error("--model-walk needs --walk-fraction > 0 and --methods kalman (the only method with a walk in "
                "its model)")
    load0, t0, c0 = load_average(), time.time(), time.process_time()
    results, seconds = {}, {}
    for method in args.methods.split(","):
        if method not in METHODS:
            p.error(f"--methods: unknown method {method!r} (one of {', '.join(METHODS)})")
        tm = time.time()
        jobs = [(method, k, args.duration, args.first_seed, args.backend, args.walk_fraction, args.model_walk)
                for k in range(args.records)]
        if args.workers > 1:
            with ProcessPoolExecutor(args.workers) as ex:
                entries = list(ex.map(_one, jobs, chunksize=4))
        else:
            entries = [_one(j) for j in jobs]
        results[method] = rates(entries)
        seconds[method] = time.time() - tm
        print(table({method: results[method]})[-1], f"({seconds[method]:.0f} s)", flush=True)
    argv_text = [f"--records {args.records}", f"--duration {args.duration:g}", f"--methods {args.methods}",
                 f"--backend {args.backend}", f"--workers {args.workers}",
                 *([f"--walk-fraction {args.walk_fraction:g}"] if args.walk_fraction else []),
                 *(["--model-walk"] if args.model_walk else []), f"--label {args.label}", "--write"]
    biases = ("constant biases" if not args.walk_fraction else
              f"random-walk biases of {args.walk_fraction:g} x the white-noise density, "
              f"{'given to the filter' if args.model_walk else 'left out of the model'}")
    cmd = "nice -n 10 " + command("consistency_flag_rates", *argv_text)
    lines = [f"<!-- flag-rates-{args.label}:begin -->", f"## {args.label}", "",
             f"{args.records} records per method ({biases}, white noise), {args.duration:g} s at 100 Hz, scenarios "
             f"{'/'.join(SCENARIOS)} x grades {'/'.join(GRADES)} x headings 0..315 deg in turn, default settings "
             f"(backend {args.backend} for differential and kalman). {made_at(cmd)}", "",
             *table(results), "",
             f"Wall time {time.time() - t0:.0f} s ({', '.join(f'{m} {s:.0f} s' for m, s in seconds.items())}); "
             f"{machine_line(load0)}; {args.workers} worker(s), main process CPU "
             f"{time.process_time() - c0:.0f} s.", f"<!-- flag-rates-{args.label}:end -->"]
    print("\n".join(lines))
    if args.write:
        splice(OUT, "\n".join(lines), lines[0], lines[-1],
               title="Consistency check: flag rates on clean records\n\nA table of [benchmarks/](../README.md) "
                     "(what each script measures and its command: the README); made by "
                     "`benchmarks/consistency_flag_rates.py` (its docstring says what a record is). The nominal "
                     "rate on either side of the 95 % band is 2.5 %.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
