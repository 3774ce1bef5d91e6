"""The paper's experiment (docs/formulation.md section 6) and its tables.

`run_experiment` simulates one record per initial heading and estimates the biases by
the differential method; `table_rows` turns the runs into one row per (heading, bias
axis): truth, estimate at ~3 s and at the end, relative error, error in Cramer-Rao
bounds N / sqrt(T) and T10 (docs/formulation.md section 5). `cramer_rao_rows` gives the
bounds of every sensor grade. The `format_*` functions lay the rows out as fixed-width
text or Markdown; `aligner demo` prints and writes them.
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..core import columns as C
from ..core.grades import GRADES
from ..diagnostics.metrics import cramer_rao_bound, settling_time_s, time_to_bound_s
from ..results.plots import plot_relative_errors
from ..results.plots import write_figures as write_result_figures

#: the paper's experiment (docs/formulation.md section 6).
DEFAULT_HEADINGS_DEG = tuple(range(0, 360, 45))
DEFAULT_SEED = 1
#: the times the table reports, s (the paper's ~3 s, and the record's end).
EARLY_S = 3.0
#: display units: (factor from SI, name).
UNITS = {"acc": (1e3, "mm/s^2"), "gyro": (1e6, "urad/s")}
#: the IMU rate of the experiment, Hz.
RATE_HZ = 100.0


def cramer_rao_rows(gyro_bias_radps: float = 1e-6, fraction: float = 0.1, rate_hz: float = RATE_HZ):
    """Per sensor grade of aligner.core.grades.GRADES: white-noise densities N (VRW m/s/sqrt(s),
    ARW rad/sqrt(s); a per-sample std sigma is N = sigma / sqrt(rate_hz)), the grade's
    smallest listed bias (or the top of its drawn range), the bound N / sqrt(T) at 3 s
    and 60 s, and the time T = (N / (fraction |b|))^2 at which the bound reaches
    `fraction` of the grade's bias and of a gyro bias of gyro_bias_radps (docs/formulation.md section 5:
    nothing else unknown)."""
    rows = []
    for name, g in GRADES.items():
        dens_acc, dens_gyro = g.densities(rate_hz)
        na, ng = float(np.max(dens_acc)), float(np.max(dens_gyro))
        ba, bg = g.smallest_bias()
        rows.append(dict(grade=name, vrw=na, arw=ng, bias_acc=ba, bias_gyro=bg,
                         crb_acc_3=float(cramer_rao_bound(na, 3)), crb_acc_60=float(cramer_rao_bound(na, 60)),
                         crb_gyro_3=float(cramer_rao_bound(ng, 3)), crb_gyro_60=float(cramer_rao_bound(ng, 60)),
                         t_acc=float(time_to_bound_s(na, ba, fraction)), t_gyro=float(time_to_bound_s(ng, bg, fraction)),
                         t_gyro_ref=float(time_to_bound_s(ng, gyro_bias_radps, fraction))))
    return rows


BOUNDS_NOTE = ("Cramer-Rao bound N/sqrt(T) on a constant bias, white noise of density N, nothing else "
               "unknown (docs/formulation.md section 5); a grade's bias is its smallest axis, or the top of its drawn range")


def format_bounds(rows, gyro_bias_radps: float = 1e-6, markdown: bool = False) -> str:
    """The rows of :func:`cramer_rao_rows` as fixed-width text, or as a Markdown table."""
    head = ["grade", "VRW m/s/sqrt(s)", "ARW rad/sqrt(s)", "acc bias m/s^2", "CRB acc 3 s", "CRB acc 60 s",
            "T(1 sigma = 10 %) acc s", "gyro bias rad/s", "CRB gyro 3 s", "CRB gyro 60 s",
            "T(1 sigma = 10 %) gyro s", f"T(1 sigma = 10 % of {gyro_bias_radps:g} rad/s) s"]
    body = [[r["grade"], f"{r['vrw']:.3g}", f"{r['arw']:.3g}", f"{r['bias_acc']:.3g}", f"{r['crb_acc_3']:.2g}",
             f"{r['crb_acc_60']:.2g}", f"{r['t_acc']:.3g}", f"{r['bias_gyro']:.3g}", f"{r['crb_gyro_3']:.2g}",
             f"{r['crb_gyro_60']:.2g}", f"{r['t_gyro']:.3g}", f"{r['t_gyro_ref']:.3g}"] for r in rows]
    return _layout(head, body, markdown, rule=False)


def run_experiment(scenario="S1", grade="paper", headings_deg=DEFAULT_HEADINGS_DEG, duration_s=60.0,
                   seed=DEFAULT_SEED, settings=None, keep=None):
    """Simulate and estimate every heading; returns a list of dict rows, one per heading:
    heading_deg, seed, t_s, est (N, 6: acc m/s^2 then gyro rad/s), truth (6,), density
    (6,: VRW m/s/sqrt(s), ARW rad/sqrt(s)), result (EstimateResult) and, for the heading
    `keep`, the simulation (key "sim")."""
    from ..estimators.estimate import estimate
    from ..sim.simulator import simulate

    runs = []
    for i, hd in enumerate(headings_deg):
        sim = simulate(scenario, heading_deg=hd, grade=grade, duration_s=duration_s, rate_hz=RATE_HZ,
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
    return _layout(head, body, markdown, rule=True)


def format_summary(rows) -> str:
    """Worst relative errors per sensor, early and at the end, and the slowest T10."""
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


def write_tables(out_dir, rows) -> list[str]:
    """table.txt (fixed width + summary) and table.md (Markdown) in out_dir; their paths."""
    text, summ = format_table(rows), format_summary(rows)
    paths = [os.path.join(out_dir, "table.txt"), os.path.join(out_dir, "table.md")]
    with open(paths[0], "w", encoding="utf-8") as fh:
        fh.write(text + "\n" + summ + "\n")
    with open(paths[1], "w", encoding="utf-8") as fh:
        fh.write(format_table(rows, markdown=True) + "\n\n" + summ.replace("\n", "  \n") + "\n")
    return paths


def write_figures(out_dir, runs, rows, scenario: str, grade: str, heading_deg: float) -> list[str]:
    """The paper's figures of the kept heading and relative_errors.png of all headings."""
    kept = next(r for r in runs if r["sim"] is not None)
    sim = kept["sim"]
    label = f"{scenario}, {grade}, heading {heading_deg:g} deg"
    paths = write_result_figures(out_dir, kept["result"], sim.master, sim.slave, sim.truth, label=label)
    paths.append(plot_relative_errors(
        os.path.join(out_dir, "relative_errors.png"),
        [(f"{r['heading_deg']:g}", r["t_s"], r["est"], r["truth"], r["density"]) for r in runs],
        marks=((EARLY_S, 0.05), (rows[0]["t_end_s"], 0.01)),
        title=f"differential method, {scenario}, {grade} grade: relative error of the filtered estimates"))
    return paths


def _layout(head, body, markdown: bool, rule: bool) -> str:
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                         + ["| " + " | ".join(b) + " |" for b in body])
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

    def fmt(cells):
        return "  ".join(c.rjust(w) for c, w in zip(cells, widths))

    lines = [fmt(head)] + ([fmt(["-" * w for w in widths])] if rule else [])
    return "\n".join(lines + [fmt(b) for b in body])
