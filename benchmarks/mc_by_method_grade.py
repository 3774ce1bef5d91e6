"""One row per method and grade from saved Monte Carlo results (benchmarks/mc_campaign.py
--out DIR, several DIRs pooled), each figure with the 95 % range it has by chance alone
for the number of runs behind it (an efficient, consistent estimator):

- RMS error / Cramér-Rao bound at 60 s per axis (the worst of the six given) and pooled
  over the six axes: sqrt(mean of (error / bound)^2) over the runs of every case of the
  grade (the cases are independent when the campaign ran with per-case seeds), whose
  range is sqrt(chi2(n) / n) quantiles, n = runs (per axis) or 6 runs (pooled);
- the mean NEES (6 dof) of every run, against the 95 % band of that mean, chi2(6 n) / n;
- consistent runs (aligner.diagnostics.consistency: only a statistic above its band flags), against
  the 95 % binomial range of a 2.5 % false-alarm rate; and the fraction of statistics
  inside their two-sided band (95 % expected: the NIS of the Kalman filter included);
- T10 (95th percentile, worst axis) on the paper's experiment (S1 at heading 0, paper grade).

    python3 -m benchmarks.mc_by_method_grade DIR [DIR ...] [--json OUT.json] [--markdown OUT.md]

(the table of benchmarks/results/monte_carlo_defaults.md).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy.stats import binom, chi2

from aligner.diagnostics.metrics import nees_band

HERE = Path(__file__).resolve().parent

AXES = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
GRADES = ("paper", "navigation", "tactical", "industrial", "consumer")
METHODS = ("differential", "windowed", "imu", "kalman")
#: the false-alarm rate of a consistency check whose 95 % band only flags above
FALSE_ALARM = 0.025


def _num(row: dict, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None or v == "inf" else float(v)


def rms_range(n: int) -> tuple[float, float]:
    """95 % range of sqrt(mean of n squared standard normals)."""
    return (math.sqrt(chi2.ppf(0.025, n) / n), math.sqrt(chi2.ppf(0.975, n) / n)) if n else (math.nan, math.nan)


def load(dirs):
    """(case rows of every mc_summary.json, runs of every mc_runs.csv.gz)."""
    from benchmarks.mc_campaign import RUNS_FILE, read_runs

    rows, runs = [], []
    for d in dirs:
        rows += json.load(open(Path(d) / "mc_summary.json", encoding="utf-8"))["cases"]
        runs += read_runs(Path(d) / RUNS_FILE)
    return rows, runs


def figures(rows, runs) -> list[dict]:
    """One dict per (method, grade) present, in METHODS x GRADES order."""
    crb = {r["case"]: np.array([_num(r, f"crb_60s_{ax}") for ax in AXES]) for r in rows}
    out = []
    for m in METHODS:
        for g in GRADES:
            sel = [r for r in runs if r["method"] == m and r["grade"] == g]
            cases = [r for r in rows if r["method"] == m and r["grade"] == g]
            if not sel:
                continue
            ok = [r for r in sel if r["ok"]]
            z = np.array([[r[f"err_60s_{ax}"] for ax in AXES] for r in ok], dtype=float) \
                / np.array([crb[r["case"]] for r in ok])
            good = np.all(np.isfinite(z), axis=1)
            z = z[good]
            n = len(z)
            per_axis = np.sqrt(np.mean(z ** 2, axis=0)) if n else np.full(6, np.nan)
            pooled = float(np.sqrt(np.mean(z ** 2))) if n else math.nan
            q = np.array([r["nees"] for r in ok], dtype=float)
            q = q[np.isfinite(q)]
            cons = np.array([r.get("consistent", math.nan) for r in sel], dtype=float)
            cons = cons[np.isfinite(cons)]
            st = np.array([[r.get("consistency_statistic", math.nan), r.get("consistency_lo", math.nan),
                            r.get("consistency_hi", math.nan)] for r in sel], dtype=float)
            st = st[np.all(np.isfinite(st), axis=1)]
            t10 = [max(_num(c, f"t10_p95_{ax}") for ax in AXES) for c in cases
                   if c["scenario"] == "S1" and g == "paper" and int(round(c["heading_deg"])) % 360 == 0]
            nc = len(cons)
            out.append(dict(
                method=m, grade=g, cases=len(cases), places=sorted({c["place"] for c in cases}), runs=len(sel),
                failed=len(sel) - len(ok), n=n,
                rms_crb_per_axis=per_axis.tolist(), rms_crb_worst_axis=float(np.max(per_axis)),
                rms_crb_worst_name=AXES[int(np.argmax(per_axis))] if n else "", rms_crb_axis_range=rms_range(n),
                rms_crb_pooled=pooled, rms_crb_pooled_range=rms_range(6 * n),
                nees_mean=float(np.mean(q)) if q.size else math.nan,
                nees_band=list(nees_band(6 * len(q), len(q))) if q.size else [math.nan, math.nan],
                consistent=int(cons.sum()), consistent_of=nc,
                consistent_range=[int(binom.ppf(0.025, nc, 1 - FALSE_ALARM)), int(binom.ppf(0.975, nc, 1 - FALSE_ALARM))]
                if nc else [0, 0],
                statistic_in_band=int(np.sum((st[:, 1] <= st[:, 0]) & (st[:, 0] <= st[:, 2]))), statistic_of=len(st),
                statistic_mean=float(np.mean(st[:, 0])) if len(st) else math.nan,
                t10_p95_paper_s1=max(t10) if t10 else None))
    return out


def markdown(figs) -> str:
    lines = ["| method | grade | runs (failed) | RMS/CRB 60 s, worst axis [95 % chance range] | RMS/CRB 60 s, "
             "6 axes pooled [range] | mean NEES (6 dof) [95 % band] | consistent runs [95 % range at 2.5 % "
             "false alarms] | statistic in its 2-sided band (mean) | T10 p95, paper S1@0 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for f in figs:
        lo, hi = f["rms_crb_axis_range"]
        plo, phi = f["rms_crb_pooled_range"]
        blo, bhi = f["nees_band"]
        clo, chi = f["consistent_range"]
        t10 = "-" if f["t10_p95_paper_s1"] is None else f"{f['t10_p95_paper_s1']:.2f} s"
        lines.append(
            f"| {f['method']} | {f['grade']} | {f['runs']} ({f['failed']}) | {f['rms_crb_worst_axis']:.2f} "
            f"({f['rms_crb_worst_name']}) [{lo:.2f}, {hi:.2f}] | {f['rms_crb_pooled']:.3f} [{plo:.3f}, {phi:.3f}] | "
            f"{f['nees_mean']:.2f} [{blo:.2f}, {bhi:.2f}] | {f['consistent']}/{f['consistent_of']} [{clo}, {chi}] | "
            f"{f['statistic_in_band']}/{f['statistic_of']} ({f['statistic_mean']:.3f}) | {t10} |")
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", help="results folders of benchmarks/mc_campaign.py --out")
    ap.add_argument("--json", default=None, help="also write the figures as JSON here")
    ap.add_argument("--markdown", default=None, help="also write the table here")
    args = ap.parse_args(argv)
    figs = figures(*load(args.dirs))
    text = markdown(figs)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(figs), indent=1) + "\n")
    if args.markdown:
        Path(args.markdown).write_text(text + "\n")


if __name__ == "__main__":
    main()
