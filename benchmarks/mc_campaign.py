"""Monte Carlo campaign of the estimators: figures of merit per case.

    python3 -m benchmarks.mc_campaign --seeds 100 --write

Cases: scenario (S1 at headings 0, 45, ..., 315; S2, S3, S4) x grade (paper, tactical,
consumer) x method (every method of aligner.estimate's registry that imports), each
with --seeds seeds (0 .. N-1); the simulator seed of a run mixes the record's case into
the seed (aligner.evaluation.montecarlo.sim_seed: every case its own noise, the methods of a case
paired), --seed-mode shared gives the seed itself (the campaigns written before). Runs on all cores by a local process pool, or on a Dask
cluster with --scheduler tcp://host:port (workers need aligner installed; the numbers
are the same either way). The logic is aligner.evaluation.montecarlo; this script adds the files:

    benchmarks/results/mc_runs.csv        one row per run (truth, estimate, sigma, errors,
                                          T10, NEES, wall times)
    benchmarks/results/mc_summary.csv     one row per case (every figure, every axis)
    benchmarks/results/mc_summary.json    the same with the bounds and the campaign's facts
    benchmarks/results/mc_table.md        the full per-axis table
    benchmarks/results/mc_<grade>_<method>.png   RMS error against the bound vs time

and with --write the section between <!-- mc:begin --> and <!-- mc:end --> of
benchmarks/results/monte_carlo.md (created if absent; the rest of the file is left alone).
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import gzip
import io
import json
import math
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

from aligner.evaluation import montecarlo as M
from benchmarks.harness import RESULTS, splice

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

BEGIN, END = "<!-- mc:begin -->", "<!-- mc:end -->"
FULL_COMMAND = "python3 -m benchmarks.mc_campaign --seeds 100 --write"
RUNS_FILE = "mc_runs.csv.gz"
#: every finished task, one JSON line each, written as it finishes (a stopped campaign keeps
#: them; --resume runs only the rest)
JOURNAL_FILE = "mc_journal.jsonl"


# ----------------------------------------------------------------------- arguments
def parse_places(text: str):
    """"S1@0,S1@45,S2" -> (("S1", 0.0), ("S1", 45.0), ("S2", 0.0)); "default" -> all."""
    if text == "default":
        return M.DEFAULT_SCENARIOS
    out = []
    for item in text.split(","):
        sc, _, h = item.strip().partition("@")
        out.append((sc, float(h) if h else 0.0))
    return tuple(out)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=100, help="seeds per case (0..N-1; default 100)")
    ap.add_argument("--method-seeds", action="append", default=[], metavar="METHOD=N",
                    help="fewer (or more) seeds for one method, e.g. windowed=30")
    ap.add_argument("--methods", default=None, help="comma list (default: every registered method that imports)")
    ap.add_argument("--grades", default=",".join(M.DEFAULT_GRADES))
    ap.add_argument("--scenarios", default="default", help='e.g. "S1@0,S1@45,S2" (default: S1 x 8 headings, S2-S4)')
    ap.add_argument("--duration", type=float, default=60.0, help="record length, s")
    ap.add_argument("--rate", type=float, default=100.0, help="IMU rate, Hz")
    ap.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://host:port")
    ap.add_argument("--out", default=str(HERE / "results"), help="results folder")
    ap.add_argument("--write", "--write-readme", dest="write_readme", action="store_true", help="rewrite the mc section of benchmarks/results/monte_carlo.md")
    ap.add_argument("--readme", default=str(RESULTS / "monte_carlo.md"), help="the page of --write")
    ap.add_argument("--stop-at", default=None, metavar="HH:MM",
                    help="cancel the runs not started by this local time (the summary counts what ran)")
    ap.add_argument("--defaults", action="store_true",
                    help="run every method with its default settings: no grade given, the noise taken from the record")
    ap.add_argument("--seed-mode", choices=M.SEED_MODES, default="per-case",
                    help="per-case (default): the simulator seed mixes the record's case into the run's seed, so "
                         "every case has its own noise; shared: the seed itself in every case (the campaigns "
                         "written before)")
    ap.add_argument("--resume", action="store_true",
                    help=f"keep the runs in --out/{JOURNAL_FILE} (written as each finishes) and run only the "
                         "rest; without it the journal is started afresh")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--from-results", action="store_true",
                    help="run nothing: re-summarise the runs saved in --out and rewrite the tables, plots "
                         "(and with --write the README section)")
    return ap.parse_args(argv)


def stop_time(text):
    if text is None:
        return None
    h, m = (int(x) for x in text.split(":"))
    now = dt.datetime.now()
    t = now.replace(hour=h, minute=m, second=0, microsecond=0)
    return t if t > now else t + dt.timedelta(days=1)


# ------------------------------------------------------------------------- output
def _num(x, fmt="%.3g"):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return fmt % x


def write_csv(path: Path, rows: list[dict], fmt: str = "%.9g") -> None:
    """rows as CSV (gzip'd when the name ends in .gz, without a time stamp: the same rows
    give the same bytes)."""
    keys = list(rows[0]) if rows else []
    opener = (lambda: io.TextIOWrapper(gzip.GzipFile(path, "wb", mtime=0), encoding="utf-8", newline="")) \
        if path.suffix == ".gz" else (lambda: path.open("w", newline=""))
    with opener() as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow([(fmt % v) if isinstance(v, float) else
                        ("; ".join(v) if isinstance(v, list) else v) for v in (r[k] for k in keys)])


_INT_KEYS = {"seed", "sim_seed", "nees_dof"}
_STR_KEYS = {"case", "place", "scenario", "grade", "method", "error"}


def read_runs(path: Path) -> list[dict]:
    """The runs CSV back as run_one dicts (numbers as float, "inf" / "nan" included)."""
    opener = (lambda: io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8", newline="")) \
        if path.suffix == ".gz" else (lambda: path.open(newline=""))
    out = []
    with opener() as fh:
        for rec in csv.DictReader(fh):
            out.append({k: (v if k in _STR_KEYS else v == "True" if k == "ok" else
                            int(v) if k in _INT_KEYS else float(v)) for k, v in rec.items()})
    return out


def _unjson(x):
    return math.nan if x is None else math.inf if x == "inf" else -math.inf if x == "-inf" else x


def load_results(out: Path):
    """(Campaign, meta) from a results folder written by this script."""
    saved = json.loads((out / "mc_summary.json").read_text())
    meta = saved["meta"]
    places = [tuple(p) for p in meta["places"]]
    cases = M.campaign_cases(places, meta["grades"], meta["methods"], meta["duration_s"], meta["rate_hz"],
                             grade_given=not meta.get("defaults", False))
    bounds = {}
    for b in saved["bounds"]:
        b = dict(b)
        for key in ("simple", "fisher"):
            if b.get(key) is not None:
                b[key] = [[_unjson(v) for v in row] for row in b[key]]
        bounds[tuple(b["sim_key"])] = b
    camp = M.Campaign(runs=read_runs(out / RUNS_FILE), bounds=bounds, cases=cases,
                      seeds={k: list(range(v)) for k, v in meta["seeds_per_method"].items()}, wall_s=meta["wall_s"],
                      seed_mode=meta.get("seed_mode", "shared"))
    return camp, meta


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else (None if math.isnan(x) else ("inf" if x > 0 else "-inf"))
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def full_table(rows: list[dict]) -> str:
    """Every case and axis: T10 median / p95, RMS/CRB at the table times, NEES, wall."""
    ts = M.TABLE_TIMES_S
    head = (["case", "axis", "n", "T10 median s", "T10 p95 s"] + [f"RMS/CRB {t:g} s" for t in ts]
            + ["NEES (6 dof) [95% band]", "ms/run"])
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        for j, ax in enumerate(M.AXES):
            first = j == 0
            nees = f"{_num(r['nees_mean'])} [{_num(r['nees_band_lo'])}, {_num(r['nees_band_hi'])}]" if first else ""
            cells = [r["case"] if first else "", ax, f"{r['n_runs']}" + (f" ({r['n_failed']} failed)" if r["n_failed"] else "")
                     if first else "", _num(r[f"t10_median_{ax}"]), _num(r[f"t10_p95_{ax}"])]
            cells += [_num(r[f"eff_{t:g}s_{ax}"], "%.2g") for t in ts]
            cells += [nees, _num(1e3 * r["wall_run_median_s"], "%.0f") if first else ""]
            out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _triple(r, key, axes, fmt="%.3g"):
    return " ".join(_num(r[key.format(ax=ax)], fmt) for ax in axes)


def readme_tables(rows: list[dict]) -> str:
    acc, gyro = M.AXES[:3], M.AXES[3:]
    ts = M.TABLE_TIMES_S
    parts = []
    for grade in dict.fromkeys(r["grade"] for r in rows):
        g_rows = [r for r in rows if r["grade"] == grade]
        parts.append(f"#### Grade `{grade}`: settling, consistency, speed\n")
        head = ["case", "method", "runs", "T10 median acc x y z (s)", "T10 median gyro x y z (s)",
                "T10 p95 acc x y z (s)", "T10 p95 gyro x y z (s)", "NEES 6 dof [95% band]", "ms/run"]
        parts.append("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for r in g_rows:
            nees = f"{_num(r['nees_mean'])} [{_num(r['nees_band_lo'])}, {_num(r['nees_band_hi'])}]"
            runs = f"{r['n_runs']}" + (f" ({r['n_failed']} failed)" if r["n_failed"] else "")
            parts.append("| " + " | ".join([
                r["place"], r["method"], runs,
                _triple(r, "t10_median_{ax}", acc), _triple(r, "t10_median_{ax}", gyro),
                _triple(r, "t10_p95_{ax}", acc), _triple(r, "t10_p95_{ax}", gyro),
                nees, _num(1e3 * r["wall_run_median_s"], "%.0f")]) + " |")
        parts.append("")
        parts.append(f"#### Grade `{grade}`: RMS error / Cramér-Rao bound at "
                     + ", ".join(f"{t:g}" for t in ts) + " s\n")
        head = ["case", "method"] + list(M.AXES)
        parts.append("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for r in g_rows:
            cells = [r["place"], r["method"]]
            cells += [" / ".join(_num(r[f"eff_{t:g}s_{ax}"], "%.2g") for t in ts) for ax in M.AXES]
            parts.append("| " + " | ".join(cells) + " |")
        parts.append("")
    return "\n".join(parts)


def plots(rows: list[dict], out: Path) -> list[Path]:
    """Per grade and method: RMS error over the seeds against time, one line per case,
    with the bound (dashed); log-log; one panel per axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for grade in dict.fromkeys(r["grade"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            sel = [r for r in rows if r["grade"] == grade and r["method"] == method and r["n_runs"]]
            if not sel:
                continue
            fig, axs = plt.subplots(2, 3, figsize=(13, 7.5), sharex=True)
            cmap = plt.get_cmap("viridis")
            for i, r in enumerate(sel):
                col = cmap(i / max(1, len(sel) - 1))
                for j, ax in enumerate(M.AXES):
                    t = np.array(M.CURVE_TIMES_S)
                    rms = np.array([r.get(f"rms_{x:g}s_{ax}", np.nan) for x in t])
                    a = axs.flat[j]
                    a.loglog(t, rms, "-o", ms=2.5, lw=1, color=col, label=r["place"] if j == 0 else None)
                    if i == 0:
                        crb = np.array([r.get(f"crb_{x:g}s_{ax}", np.nan) for x in t])
                        a.loglog(t, crb, "k--", lw=1.6, label=f"bound ({r['bound_source']})" if j == 0 else None)
            for j, ax in enumerate(M.AXES):
                a = axs.flat[j]
                a.set_title(f"bias {ax.replace('_', ' ')} ({M.UNITS[j]})")
                a.grid(True, which="both", alpha=0.3)
                if j >= 3:
                    a.set_xlabel("time s")
            axs[0, 0].set_ylabel("RMS error over seeds")
            axs[1, 0].set_ylabel("RMS error over seeds")
            axs[0, 0].legend(fontsize=7, ncol=2)
            n = min(r["n_runs"] for r in sel)
            fig.suptitle(f"{method}, grade {grade}: RMS error of the estimate vs the Cramér-Rao bound ({n}+ seeds per case)")
            fig.tight_layout()
            path = out / f"mc_{grade}_{method}.png"
            fig.savefig(path, dpi=90)
            plt.close(fig)
            files.append(path)
    return files


def machine() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    try:
        dirty = [line[3:] for line in subprocess.run(
            ["git", "status", "--porcelain", "--", "aligner", "generated"], cwd=REPO, capture_output=True,
            text=True, check=True).stdout.splitlines() if line.strip()]
    except (OSError, subprocess.CalledProcessError):
        dirty = []
    return dict(nproc=os.cpu_count(), cpu=model, python=platform.python_version(), commit=commit, dirty=dirty)


def bound_t10_text(rows: list[dict]) -> str:
    parts = []
    for grade in dict.fromkeys(r["grade"] for r in rows):
        r = next(x for x in rows if x["grade"] == grade and x["n_runs"])
        parts.append(f"{grade} acc {_triple(r, 't10_bound_median_{ax}', M.AXES[:3], '%.2g')} s, "
                     f"gyro {_triple(r, 't10_bound_median_{ax}', M.AXES[3:], '%.2g')} s")
    return "; ".join(parts)


def readme_section(meta: dict, rows: list[dict], plot_files: list[Path]) -> str:
    m = meta
    wall = m["wall_s"]
    seeds = ", ".join(f"{k}: {v}" for k, v in m["seeds_per_method"].items())
    full = (m["places"] == [list(p) for p in M.DEFAULT_SCENARIOS] and m["grades"] == list(M.DEFAULT_GRADES)
            and all(v >= 100 for v in m["seeds_per_method"].values()) and m["duration_s"] == 60.0
            and not m["cut_short"])
    lines = [BEGIN, "## Monte Carlo campaign (aligner.evaluation.montecarlo)", "",
             "Written by `python3 -m benchmarks.mc_campaign " + m["args"] + "` on " + m["date"]
             + f" at commit `{m['commit']}`: a machine with nproc = {m['nproc']} ({m['cpu'] or 'CPU model unknown'}), "
             + f"{m['executor']}. Campaign wall time {wall / 60:.1f} min for {m['n_runs']} runs "
             + f"({m['n_cases']} cases; seeds per case: {seeds})."
             + (" The working tree differed from that commit in: " + ", ".join(f"`{d}`" for d in m["dirty"])
                + " (estimators being written while the campaign ran)." if m.get("dirty") else ""), ""]
    if not full:
        lines += ["**This is a reduced campaign** (" + "; ".join(m["reduced_because"]) + "). The full one "
                  f"(every case, 100 seeds each): `{FULL_COMMAND}`.", ""]
    lines += [
        "What the figures are (docs/formulation.md section 5; code in `aligner/evaluation/montecarlo.py`):", "",
        f"- Records: {m['duration_s']:g} s at {m['rate_hz']:g} Hz, simulated by `aligner.sim.simulator.simulate` with seed = "
        + ("the run's seed (0 .. N-1) whatever the case (the same noise in every case)"
           if m.get("seed_mode", "shared") == "shared" else
           "`aligner.evaluation.montecarlo.sim_seed(case, seed)` (SeedSequence of the run's seed 0 .. N-1 and the case: "
           "every case its own noise; `sim_seed` in the runs file)")
        + ", the same records for every method. Method settings: the defaults, plus "
        + ("; ".join(f"{k[0]} on {k[1]}: " + ", ".join(f"{a}={b}" for a, b in v.items())
                    for k, v in M.GRADE_SETTINGS.items()) or "none")
        + " (open loop refuses consumer gyro biases), and the grade's noise spec for a method that takes `grade`.",
        "- T10 per axis: the time after which |b_hat - b| <= 0.1 |b| holds to the end of the estimate series; "
        "inf if it does not hold at the end; median and 95th percentile over the seeds are order statistics "
        "(a failed or never-settled run counts as inf).",
        "- RMS/CRB: RMS over the seeds of the error of the latest estimate at 1, 3, 10, 60 s, divided by the "
        "Cramér-Rao bound there. The simple bound is N/sqrt(T) per axis (white noise of density N = the grade's "
        "VRW/ARW on the slave and nothing else unknown); it ignores nuisance states (misalignment, lever arm, "
        "time offset, bias instability). Where `aligner.evaluation.observability` imports, its Fisher bound of the growing "
        "window (biases only, on a bias-free record of the same case) is used instead: bound source "
        f"{', '.join(sorted(set(m['bound_sources'])))}; it differs from N/sqrt(T) by at most "
        f"{m['fisher_vs_simple_max_rel']:.1e} (relative) here, as it should with no nuisance states.",
        "- NEES: sum over the 6 axes of (error / reported sigma)^2 of the final estimate, averaged over the seeds; "
        "the band is the 95 % band of that mean for a consistent estimator, chi2(6 n)/n quantiles.",
        "- ms/run: median wall time of one run (simulation + estimate) in one worker process, "
        "including whatever else the machine ran meanwhile"
        + (f" (1-minute load average {m['loadavg_1min_start_end'][0]:.1f} at the start, "
           f"{m['loadavg_1min_start_end'][1]:.1f} at the end, on {m['nproc']} cores)" if m.get("loadavg_1min_start_end") else "")
        + ".",
        "- Bound-limited T10: (N / (0.1 |b|))^2, the record length at which N/sqrt(T) reaches 10 % of the "
        "bias, median over the seeds (per grade: " + bound_t10_text(rows) + "). Where it exceeds the record, "
        "T10 = inf is expected of any estimator, not a defect.", ""]
    if m.get("rendered"):
        lines += [f"Tables and plots {m['rendered']}.", ""]
    failed: dict = {}
    for r in rows:
        if r["n_failed"]:
            f = failed.setdefault((r["method"], r["grade"]), [0, 0, 0, r["errors"][0] if r["errors"] else ""])
            f[0] += r["n_failed"]
            f[1] += r["n_runs"]
            f[2] += 1
    if failed:
        lines += ["Runs that raised (kept as failures: T10 = inf, left out of the RMS and NEES): "
                  + "; ".join(f"{m} on {g}: {nf} of {nr} runs in {nc} cases (e.g. {err[:100]})"
                              for (m, g), (nf, nr, nc, err) in failed.items()) + ".", ""]
    lines += ["Plots (RMS error over the seeds against the bound, per axis):", ""]
    lines += [f"![{p.stem}]({p.name})" for p in plot_files]
    lines += ["", f"Raw results (beside this page): `{RUNS_FILE}` (one row per run, gzip'd CSV), `mc_summary.csv` / `.json` (one row "
              "per case, every axis and time), the full per-axis table `mc_table.md`.", "",
              readme_tables(rows), END]
    return "\n".join(lines) + "\n"


def write_readme(path: Path, section: str) -> None:
    if not path.exists():
        path.write_text("# Monte Carlo campaign\n", encoding="utf-8")
    splice(path, section, BEGIN, END)


# ------------------------------------------------------------------------- main
def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    if args.from_results:
        camp, meta = load_results(out)
        meta["rendered"] = ("re-summarised from the saved runs by `python3 -m benchmarks.mc_campaign --from-results"
                            + (" --write" if args.write_readme else "") + "`")
        finish(camp, meta, out, args)
        return 0
    methods = args.methods.split(",") if args.methods else M.available_methods(sys.stderr)
    grades = args.grades.split(",")
    places = parse_places(args.scenarios)
    seeds = {m: list(range(args.seeds)) for m in methods}
    for item in args.method_seeds:
        name, _, n = item.partition("=")
        if name in seeds:
            seeds[name] = list(range(int(n)))
    cases = M.campaign_cases(places, grades, methods, args.duration, args.rate, grade_given=not args.defaults)
    print(f"monte carlo: {len(cases)} cases ({len(places)} scenarios x {len(grades)} grades x "
          f"{len(methods)} methods: {', '.join(methods)}), seeds {', '.join(f'{k} {len(v)}' for k, v in seeds.items())}",
          file=sys.stderr)
    t_start = dt.datetime.now()
    where = machine()
    load0 = os.getloadavg()[0]
    out.mkdir(parents=True, exist_ok=True)
    journal = out / JOURNAL_FILE
    if not args.resume and journal.exists():
        journal.unlink()
    camp = M.run_campaign(cases, seeds, workers=args.workers, scheduler=args.scheduler,
                          progress=not args.no_progress, stop_at=stop_time(args.stop_at), seed_mode=args.seed_mode,
                          journal=journal)
    expected = sum(len(seeds[c.method]) for c in cases)
    reduced = []
    if any(len(v) < 100 for v in seeds.values()):
        reduced.append("seeds per case: " + ", ".join(f"{k} {len(v)}" for k, v in seeds.items()))
    if places != M.DEFAULT_SCENARIOS or grades != list(M.DEFAULT_GRADES):
        reduced.append("cases: " + ", ".join(f"{s}@{h:g}" for s, h in places) + " x " + ", ".join(grades))
    if len(camp.runs) < expected:
        reduced.append(f"cut short at {args.stop_at}: {len(camp.runs)} of {expected} runs done")
    if args.duration != 60.0:
        reduced.append(f"{args.duration:g} s records")
    meta = dict(where, date=t_start.strftime("%Y-%m-%d %H:%M"), args=shlex.join(argv if argv is not None else sys.argv[1:]),
                executor=(f"Dask cluster {args.scheduler}" if args.scheduler else
                          f"local process pool of {args.workers or os.cpu_count()} processes"),
                wall_s=camp.wall_s, n_runs=len(camp.runs), n_expected=expected, n_cases=len(cases),
                seeds_per_method={k: len(v) for k, v in seeds.items()}, places=[list(p) for p in places],
                grades=grades, methods=methods, duration_s=args.duration, rate_hz=args.rate, defaults=args.defaults,
                seed_mode=args.seed_mode,
                cut_short=len(camp.runs) < expected, reduced_because=reduced,
                loadavg_1min_start_end=[load0, os.getloadavg()[0]])
    out.mkdir(parents=True, exist_ok=True)
    # 6 significant digits per run (the file stays small); the summary is computed in
    # full precision and written with 9
    write_csv(out / RUNS_FILE, camp.runs, fmt="%.6g")
    finish(camp, meta, out, args)
    print(f"monte carlo: {len(camp.runs)} runs in {camp.wall_s:.1f} s; results in {out}", file=sys.stderr)
    return 0


def finish(camp, meta: dict, out: Path, args) -> None:
    """Summary CSV/JSON, the full table, the plots and (--write) the README section."""
    rows = M.summarise(camp)
    write_csv(out / "mc_summary.csv", rows)
    rel = []
    for b in camp.bounds.values():
        if b.get("fisher") is not None:
            f, s = np.asarray(b["fisher"], float), np.asarray(b["simple"], float)
            rel.append(float(np.nanmax(np.abs(f / s - 1))))
    meta.update(bound_sources=[r["bound_source"] for r in rows],
                fisher_vs_simple_max_rel=max(rel) if rel else math.nan,
                fisher_errors=sorted({b["fisher_error"] for b in camp.bounds.values() if b["fisher_error"]}))
    (out / "mc_summary.json").write_text(json.dumps(_jsonable(dict(
        meta=meta, cases=rows, bounds=[b for b in camp.bounds.values()]))) + "\n")
    (out / "mc_table.md").write_text(full_table(rows))
    plot_files = [] if args.no_plots else plots(rows, out)
    if args.write_readme:
        write_readme(Path(args.readme), readme_section(meta, rows, plot_files))


if __name__ == "__main__":
    sys.exit(main())
