"""One row per method and grade from saved Monte Carlo results (benchmarks/monte_carlo.py
--out DIR, several DIRs pooled): cases, runs (failed), the worst RMS error over the
Cramér-Rao bound at 60 s on any axis, the mean NEES range and how many cases have it in
its 95 % band, the fraction of consistent results (aligner.consistency), and T10 (95th
percentile) on the paper's experiment (S1, paper grade).

    python3 benchmarks/mc_by_method_grade.py DIR_A DIR_B

(the table of benchmarks/README.md's default-settings section).
"""
from __future__ import annotations

import argparse
import json
import math

AXES = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
GRADES = ("paper", "navigation", "tactical", "industrial", "consumer")
METHODS = ("differential", "windowed", "imu", "kalman")


def _num(row: dict, key: str) -> float:
    v = row.get(key)
    return math.nan if v is None else float(v)


def table(dirs) -> str:
    cases = [c for d in dirs for c in json.load(open(f"{d}/mc_summary.json", encoding="utf-8"))["cases"]]
    agg: dict = {}
    for r in cases:
        a = agg.setdefault((r["method"], r["grade"]), dict(cases=0, runs=0, failed=0, eff=[], nees=[], inband=0,
                                                            cons=[], t10=[]))
        a["cases"] += 1
        a["runs"] += int(_num(r, "n_runs"))
        a["failed"] += int(_num(r, "n_failed"))
        a["eff"].append(max(_num(r, f"eff_60s_{x}") for x in AXES))
        a["nees"].append(_num(r, "nees_mean"))
        a["inband"] += bool(r.get("nees_in_band"))
        a["cons"].append(_num(r, "consistent_fraction"))
        if r["scenario"] == "S1" and r["grade"] == "paper":
            a["t10"].append(max(_num(r, f"t10_p95_{x}") for x in AXES))
    lines = ["| method | grade | cases | runs (failed) | worst RMS error / CRB at 60 s, any axis | mean NEES (6 dof) | "
             "NEES in its 95 % band | consistent runs | T10 95th pct, paper S1 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m in METHODS:
        for g in GRADES:
            a = agg.get((m, g))
            if not a:
                continue
            t10 = f"{max(a['t10']):.2f} s" if a["t10"] else "-"
            lines.append(f"| {m} | {g} | {a['cases']} | {a['runs']} ({a['failed']}) | {max(a['eff']):.2f} | "
                         f"{min(a['nees']):.2f}-{max(a['nees']):.2f} | {a['inband']}/{a['cases']} | "
                         f"{100 * min(a['cons']):.0f}-{100 * max(a['cons']):.0f} % | {t10} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", help="results folders of benchmarks/monte_carlo.py --out")
    print(table(ap.parse_args(argv).dirs))


if __name__ == "__main__":
    main()
