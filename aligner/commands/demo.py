"""`aligner demo`: the paper's experiment end to end.

    aligner demo [--out DIR] [--scenario S1] [--grade paper] [--headings 0,45,...,315]
                 [--duration-s 60] [--seed 1] [--figure-heading 0] [--set NAME=VALUE ...]

With no arguments: simulate scenario S1 (constant forward acceleration 2 m/s^2, the
paper's maneuver), paper-grade slave, headings 0 to 315 deg in 45-deg steps, 60 s at
100 Hz, seeds seed + heading index; estimate the biases by the differential method
(aligner.estimate, default settings); print a table of the true and estimated biases at
3 s and at the end, the error at the end in units of the Cramer-Rao bound N / sqrt(T)
(N the simulated white-noise density, T the record length), and T10 per bias (the time
after which the estimate stays within 10 % of the truth; formulation.md section 5).
Writes to DIR (default ./demo-out): the paper's figures for one heading (imu.png,
misalignment.png, misalignment_rate.png, bias_acc.png, bias_gyro.png),
relative_errors.png (all headings), table.txt (the printed table) and table.md.
"""
from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

#: the paper's experiment (formulation.md section 6).
DEFAULT_HEADINGS_DEG = tuple(range(0, 360, 45))
DEFAULT_SEED = 1
#: the times the table reports, s (the paper's ~3 s, and the record's end).
EARLY_S = 3.0
#: display units: (factor from SI, name).
UNITS = {"acc": (1e3, "mm/s^2"), "gyro": (1e6, "urad/s")}


def register(sub) -> None:
    from ..sim import GRADES, SCENARIOS

    p = sub.add_parser("demo", help="simulate the paper's experiment and estimate the biases")
    p.add_argument("--out", default="demo-out", help="output folder (default ./demo-out)")
    p.add_argument("--scenario", default="S1", choices=SCENARIOS, help="scenario (default S1, the paper's)")
    p.add_argument("--grade", default="paper", choices=tuple(GRADES), help="slave grade (default paper)")
    p.add_argument("--headings", default=",".join(str(h) for h in DEFAULT_HEADINGS_DEG),
                   help="initial headings, deg, comma-separated (default 0,45,...,315)")
    p.add_argument("--duration-s", type=float, default=60.0, help="record length, s (default 60)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help="base seed; heading i uses seed + i (default 1)")
    p.add_argument("--figure-heading", type=float, default=None,
                   help="heading whose figures are written (default the first)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a differential-method setting, e.g. --set feedback_interval_s=1")
    p.add_argument("--bounds", action="store_true",
                   help="print the Cramer-Rao bounds of every sensor grade (formulation.md 5-6) and exit")
    p.add_argument("--markdown", action="store_true", help="with --bounds: print a Markdown table")
    p.set_defaults(func=run)


def cramer_rao_rows(gyro_bias_radps: float = 1e-6, fraction: float = 0.1, rate_hz: float = 100.0):
    """Per sensor grade of aligner.sim.GRADES: white-noise densities N (VRW m/s/sqrt(s),
    ARW rad/sqrt(s); a per-sample std sigma is N = sigma / sqrt(rate_hz)), the grade's
    largest bias magnitudes, the bound N / sqrt(T) at 3 s and 60 s, and the time
    T = (N / (fraction |b|))^2 at which the bound reaches `fraction` of the grade's bias
    and of a gyro bias of gyro_bias_radps (formulation.md 5: nothing else unknown)."""
    from ..sim import GRADES

    def mag(spec):
        if isinstance(spec, tuple) and spec and spec[0] == "draw":
            return float(spec[2])
        return float(np.max(np.abs(spec)))

    def dens(g, d, std):
        if g.get(d) is not None:
            return float(np.max(g[d]))
        return float(np.max(g[std])) / math.sqrt(rate_hz)

    rows = []
    for name, g in GRADES.items():
        na, ng = dens(g, "vrw_mps_rts", "noise_std_acc_mps2"), dens(g, "arw_rad_rts", "noise_std_gyro_radps")
        ba = float(np.min(np.abs(g["bias_acc_mps2"]))) if not isinstance(g["bias_acc_mps2"], tuple) else mag(g["bias_acc_mps2"])
        bg = float(np.min(np.abs(g["bias_gyro_radps"]))) if not isinstance(g["bias_gyro_radps"], tuple) else mag(g["bias_gyro_radps"])
        rows.append(dict(grade=name, vrw=na, arw=ng, bias_acc=ba, bias_gyro=bg,
                         crb_acc_3=na / math.sqrt(3), crb_acc_60=na / math.sqrt(60),
                         crb_gyro_3=ng / math.sqrt(3), crb_gyro_60=ng / math.sqrt(60),
                         t_acc=(na / (fraction * ba)) ** 2, t_gyro=(ng / (fraction * bg)) ** 2,
                         t_gyro_ref=(ng / (fraction * gyro_bias_radps)) ** 2))
    return rows


def format_bounds(rows, gyro_bias_radps: float = 1e-6, markdown: bool = False) -> str:
    head = ["grade", "VRW m/s/sqrt(s)", "ARW rad/sqrt(s)", "acc bias m/s^2", "CRB acc 3 s", "CRB acc 60 s",
            "T(1 sigma = 10 %) acc s", "gyro bias rad/s", "CRB gyro 3 s", "CRB gyro 60 s",
            "T(1 sigma = 10 %) gyro s", f"T(1 sigma = 10 % of {gyro_bias_radps:g} rad/s) s"]
    body = [[r["grade"], f"{r['vrw']:.3g}", f"{r['arw']:.3g}", f"{r['bias_acc']:.3g}", f"{r['crb_acc_3']:.2g}",
             f"{r['crb_acc_60']:.2g}", f"{r['t_acc']:.3g}", f"{r['bias_gyro']:.3g}", f"{r['crb_gyro_3']:.2g}",
             f"{r['crb_gyro_60']:.2g}", f"{r['t_gyro']:.3g}", f"{r['t_gyro_ref']:.3g}"] for r in rows]
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                         + ["| " + " | ".join(b) + " |" for b in body])
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    fmt = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))
    return "\n".join([fmt(head)] + [fmt(b) for b in body])


def _headings(text: str) -> list[float]:
    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--headings expects comma-separated numbers, got {text!r}") from None
    if not out:
        raise ValueError("--headings is empty")
    return out


def run_experiment(scenario="S1", grade="paper", headings_deg=DEFAULT_HEADINGS_DEG, duration_s=60.0,
                   seed=DEFAULT_SEED, settings=None, keep=None):
    """Simulate and estimate every heading; returns a list of dict rows, one per heading:
    heading_deg, seed, t_s, est (N, 6: acc m/s^2 then gyro rad/s), truth (6,), density
    (6,: VRW m/s/sqrt(s), ARW rad/sqrt(s)), result (EstimateResult) and, for the heading
    `keep`, the simulation (key "sim")."""
    from .. import columns as C
    from ..estimate import estimate
    from ..sim import simulate

    runs = []
    for i, hd in enumerate(headings_deg):
        sim = simulate(scenario, heading_deg=hd, grade=grade, duration_s=duration_s, rate_hz=100.0,
                       seed=seed + i)
        res = estimate(sim.master, sim.slave, method="differential", **(settings or {}))
        est = np.column_stack([res.series[c] for c in C.SERIES_BIAS])
        p = sim.truth.params
        runs.append(dict(
            heading_deg=hd, seed=seed + i, t_s=res.series[C.TIME], est=est, result=res,
            truth=np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps],
            density=np.r_[np.asarray(p["vrw_mps_rts"], dtype=float), np.asarray(p["arw_rad_rts"], dtype=float)],
            sim=sim if (keep is not None and hd == keep) else None,
        ))
    return runs


def table_rows(runs, early_s=EARLY_S):
    """One row per (heading, bias axis): numbers for the table (SI units)."""
    from ..estimate import settling_time_s

    names = [f"{s}_{a}" for s in ("acc", "gyro") for a in "xyz"]
    rows = []
    for r in runs:
        t = r["t_s"] - r["t_s"][0]
        k_early = min(int(np.searchsorted(t, early_s - 1e-9)), len(t) - 1)
        t10 = settling_time_s(r["t_s"], r["est"], r["truth"], 0.1)
        crb = r["density"] / math.sqrt(t[-1])
        for j, name in enumerate(names):
            tv, e3, ee = r["truth"][j], r["est"][k_early, j], r["est"][-1, j]
            rows.append(dict(
                heading_deg=r["heading_deg"], bias=name, truth=tv, t_early_s=t[k_early], est_early=e3,
                err_early=(e3 - tv) / abs(tv) if tv else math.nan, t_end_s=t[-1], est_end=ee,
                err_end=(ee - tv) / abs(tv) if tv else math.nan,
                err_end_over_crb=(ee - tv) / crb[j] if crb[j] > 0 else math.nan, t10_s=t10[j]))
    return rows


def format_table(rows, markdown: bool = False) -> str:
    """The table as fixed-width text, or as a Markdown table."""
    if not rows:
        return ""
    te, tend = rows[0]["t_early_s"], rows[0]["t_end_s"]
    head = ["heading deg", "bias", "unit", "truth", f"est {te:g} s", "err %", f"est {tend:g} s", "err %",
            "err/CRB", "T10 s"]
    body = []
    for r in rows:
        fac, unit = UNITS[r["bias"].split("_")[0]]
        body.append([f"{r['heading_deg']:g}", r["bias"], unit, f"{r['truth'] * fac:.4g}",
                     f"{r['est_early'] * fac:.4g}", f"{100 * r['err_early']:+.2f}",
                     f"{r['est_end'] * fac:.5g}", f"{100 * r['err_end']:+.3f}",
                     f"{r['err_end_over_crb']:+.2f}",
                     "never" if math.isinf(r["t10_s"]) else f"{r['t10_s']:.2f}"])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(row[i]) for row in body)) for i, h in enumerate(head)]
    fmt = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(row) for row in body])


def format_summary(rows) -> str:
    def worst(key, prefix):
        vals = [abs(r[key]) for r in rows if r["bias"].startswith(prefix) and math.isfinite(r[key])]
        return max(vals) if vals else math.nan

    te, tend = rows[0]["t_early_s"], rows[0]["t_end_s"]
    t10 = max(r["t10_s"] for r in rows)
    lines = []
    for prefix, name in (("acc", "accelerometer"), ("gyro", "gyro")):
        lines.append(f"{name:13s} worst |error|: {100 * worst('err_early', prefix):.2f} % at {te:g} s, "
                     f"{100 * worst('err_end', prefix):.3f} % at {tend:g} s "
                     f"({worst('err_end_over_crb', prefix):.2f} Cramer-Rao bounds)")
    lines.append(f"slowest T10: {'never' if math.isinf(t10) else f'{t10:.2f} s'}")
    return "\n".join(lines)


def run(args) -> int:
    from ..commands.estimate import parse_settings
    from ..plots import plot_relative_errors, write_figures

    if args.bounds:
        print("Cramer-Rao bound N/sqrt(T) on a constant bias, white noise of density N, nothing else "
              "unknown (formulation.md 5); a grade's bias is its smallest axis, or the top of its drawn range")
        print(format_bounds(cramer_rao_rows(), markdown=args.markdown))
        return 0
    t_start = time.perf_counter()
    headings = _headings(args.headings)
    fig_heading = headings[0] if args.figure_heading is None else args.figure_heading
    if fig_heading not in headings:
        raise ValueError(f"--figure-heading {fig_heading:g} is not one of the headings {headings}")
    settings = parse_settings(args.set)
    print(f"aligner demo: scenario {args.scenario}, {args.grade} grade, headings {', '.join(f'{h:g}' for h in headings)} deg, "
          f"{args.duration_s:g} s at 100 Hz, seeds {args.seed}..{args.seed + len(headings) - 1}; "
          f"differential method{', settings ' + str(settings) if settings else ''}")
    runs = run_experiment(args.scenario, args.grade, headings, args.duration_s, args.seed, settings,
                          keep=fig_heading)
    rows = table_rows(runs)
    text = format_table(rows)
    summ = format_summary(rows)
    print(text)
    print(summ)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "table.txt"), "w", encoding="utf-8") as fh:
        fh.write(text + "\n" + summ + "\n")
    with open(os.path.join(args.out, "table.md"), "w", encoding="utf-8") as fh:
        fh.write(format_table(rows, markdown=True) + "\n\n" + summ.replace("\n", "  \n") + "\n")
    kept = next(r for r in runs if r["sim"] is not None)
    sim = kept["sim"]
    label = f"{args.scenario}, {args.grade}, heading {fig_heading:g} deg"
    paths = write_figures(args.out, kept["result"], sim.master, sim.slave, sim.truth, label=label)
    paths.append(plot_relative_errors(
        os.path.join(args.out, "relative_errors.png"),
        [(f"{r['heading_deg']:g}", r["t_s"], r["est"], r["truth"], r["density"]) for r in runs],
        marks=((EARLY_S, 0.05), (rows[0]["t_end_s"], 0.01)),
        title=f"differential method, {args.scenario}, {args.grade} grade: relative error of the filtered estimates"))
    print(f"wrote {len(paths) + 2} files to {args.out}: table.txt, table.md, "
          + ", ".join(os.path.basename(p) for p in paths)
          + f" ({time.perf_counter() - t_start:.1f} s)", file=sys.stderr)
    return 0
