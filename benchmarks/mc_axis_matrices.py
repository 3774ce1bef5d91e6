"""Monte Carlo of the axis matrices M_a, M_g (scale factors and axis misalignments) in the
methods that estimate them -- imu, windowed, kalman -- on records the simulator draws
with its own slave model, against the Cramer-Rao bound.

    nice -n 10 .venv/bin/python -m benchmarks.mc_axis_matrices [--seeds 40] [--flag-seeds 8] \
        [--methods imu windowed kalman] [--scenarios S1 S2 S3 S4] [--grades industrial consumer] \
        [--workers 2] [--out benchmarks/results/axis_matrix_mc.jsonl] [--fresh] [--report-only] \
        [--no-bias-instability] [--write]

The full campaign (640 records of about 3.6 CPU s each for the three methods: about 19 min
on 2 idle cores):

    nice -n 10 .venv/bin/python -m benchmarks.mc_axis_matrices --seeds 150 --flag-seeds 10 \
        --workers 2 --fresh --write

The records: aligner.sim.simulator.simulate(scenario, grade=..., draw_axis_matrices=True), 60 s at
100 Hz, instant samples, a random heading per run, everything else the grade's: its
biases (and the industrial grade's Gauss-Markov gyro-bias instability), its white noise,
its axis-matrix sizes (aligner.core.grades, docs/sensor-model.md section 4). One record per
(scenario, grade, seed) is shared by the methods. Each method runs through
aligner.estimate(method=..., estimate_scale_factor=True, estimate_axis_misalignment=True)
with its default settings otherwise (no grade given: the noise comes from the record).
--seeds runs per case on S3 and S4 (the accuracy claims), --flag-seeds on S1 and S2
(their purpose is the observability flags).

Per run (one JSON line per method, appended as soon as the record's methods finish, so
that a stopped campaign keeps what it did; a second call skips the runs already in the
file, --fresh starts over): the truth (the drawn biases -- the gyro's the record mean of
its series, which the Gauss-Markov instability moves -- and the drawn M), the estimate,
its sigma and flags, the Cramer-Rao bound of each entry of M from
aligner.evaluation.observability.axis_matrix_bounds on the record's master IMU with the
simulator's true noise densities (what `aligner observability --estimate-scale-factor
--estimate-axis-misalignment` reports for the maneuver) and its flags, the NEES of the
observable unknowns, the wall time; a method that raises gets a row with
status="failed" and the error, and the campaign goes on.

The NEES: e_o^T I_o e_o over the unknowns o the method flags observable (biases and
entries of M), I_o their marginal Fisher information (the Schur complement of the
method's segment information, aligner.estimators.segments.SegmentEstimate.information, over the
unknowns it does not flag); mean over the runs / k is expected 1, the 95 % band that of
chi2(sum k) / sum k. The segment information is read by wrapping
aligner.estimators.segments.estimate for the call (the estimate itself is untouched); the record is
one segment (60 s < segment_s).

The report (printed; --write puts it in benchmarks/results/axis_matrices.md between the
axis_matrix_mc markers), per method, scenario and grade: per entry of M the RMS of
error / CRB and of error / own sigma over the runs that flag it observable, the largest
|error| / sigma, the count beyond 3 sigma (expected 0.27 % of the samples), the NEES, and
the agreement of the method's flags with the bound's (S1 and S2 above all, where the
entries are partly unobservable). The sampling spread of an RMS ratio of n unit normals
is about 1 / sqrt(2 n).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import json
import math
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")      # one core per worker process

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

import aligner  # noqa: E402
import aligner.estimators.segments as segments  # noqa: E402
from aligner.core.grades import GRADES  # noqa: E402
from aligner.estimators.segments import layout, matrix_to_sym  # noqa: E402
from aligner.evaluation.observability import axis_matrix_bounds  # noqa: E402
from aligner.sim.simulator import simulate  # noqa: E402
from benchmarks.harness import REPO as ROOT  # noqa: E402
from benchmarks.harness import RESULTS, splice  # noqa: E402

RATE_HZ = 100.0
DURATION_S = 60.0
METHODS = ("imu", "windowed", "kalman")
SCENARIOS = ("S1", "S2", "S3", "S4")
ACCURACY_SCENARIOS = ("S3", "S4")
FLAG_SCENARIOS = ("S1", "S2")
GRADE_NAMES = ("industrial", "consumer")
SYM = ("xx", "yy", "zz", "xy", "xz", "yz")
BIAS_NAMES = tuple(f"b_a_{a}" for a in "xyz") + tuple(f"b_g_{a}" for a in "xyz")
M_NAMES = tuple(f"M_a_{s}" for s in SYM) + tuple(f"M_g_{s}" for s in SYM)
NAMES = BIAS_NAMES + M_NAMES           # the SegmentEstimate order of the four unknowns
UNKNOWNS = ("bias_acc", "bias_gyro", "axis_matrix_acc", "axis_matrix_gyro")
OUT = ROOT / "benchmarks" / "results" / "axis_matrix_mc.jsonl"
README = RESULTS / "axis_matrices.md"
BEGIN, END = "<!-- axis_matrix_mc:begin -->", "<!-- axis_matrix_mc:end -->"


# ------------------------------------------------------------------------- one record
def sim_seed(scenario: str, grade: str, seed: int) -> int:
    """The simulator's seed of a (scenario, grade, seed) record: distinct streams per case."""
    return int(np.random.SeedSequence([seed, SCENARIOS.index(scenario), list(GRADES).index(grade)])
               .generate_state(1)[0])


def heading_deg(scenario: str, grade: str, seed: int) -> float:
    return float(np.random.default_rng(sim_seed(scenario, grade, seed) + 1).uniform(0.0, 360.0))


@contextlib.contextmanager
def captured_segments():
    """Yield a list that receives every SegmentEstimate a method's estimate_segment returns
    inside aligner.estimators.segments.estimate while the context is open (every method of
    aligner.estimate imports that function at call time)."""
    parts: list = []
    original = segments.estimate
    depth = [0]

    def wrapped(master, slave, settings, estimate_segment, *args, **kwargs):
        outer = depth[0] == 0            # a method's own inner passes through it are not its result

        def recording(*a, **k):
            part = estimate_segment(*a, **k)
            if outer:
                parts.append(part)
            return part
        depth[0] += 1
        try:
            return original(master, slave, settings, recording, *args, **kwargs)
        finally:
            depth[0] -= 1

    segments.estimate = wrapped
    try:
        yield parts
    finally:
        segments.estimate = original


def marginal_information(info: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The information of the unknowns `keep` with the others marginalised out (Schur
    complement; the others' block pseudo-inverted after scaling to unit diagonal)."""
    d = np.diag(info)
    other = ~keep & (d > 0)
    i_kk = info[np.ix_(keep, keep)]
    if not other.any():
        return i_kk
    s = 1.0 / np.sqrt(d[other])
    i_oo = info[np.ix_(other, other)] * s[:, None] * s[None, :]
    inv_oo = s[:, None] * np.linalg.pinv(i_oo, rcond=1e-12, hermitian=True) * s[None, :]
    i_ko = info[np.ix_(keep, other)]
    return i_kk - i_ko @ inv_oo @ i_ko.T


def nees_of(part, truth: np.ndarray) -> tuple[float | None, int]:
    """(e_o^T I_o e_o, k) of a SegmentEstimate over the unknowns it flags observable."""
    lay = layout(part.unknowns)
    if tuple(lay) != UNKNOWNS:
        return None, 0
    obs = np.asarray(part.observable, dtype=bool) & np.isfinite(part.x)
    if not obs.any():
        return None, 0
    e = (part.x - truth)[obs]
    i_o = marginal_information(np.asarray(part.information, dtype=float), obs)
    return float(e @ i_o @ e), int(obs.sum())


def _list(v) -> list:
    return [None if (x is None or not np.isfinite(x)) else float(x) for x in np.asarray(v, dtype=float).ravel()]


def _flags(res) -> list[bool]:
    obs = res.observable
    out = [bool(b) for b in np.asarray(obs["bias_acc"]).ravel()] + [bool(b) for b in np.asarray(obs["bias_gyro"]).ravel()]
    for key in ("axis_matrix_acc", "axis_matrix_gyro"):
        out += ([bool(b) for b in matrix_to_sym(np.asarray(obs[key], dtype=bool))] if key in obs else [False] * 6)
    return out


def _values(res, prefix: str = "") -> list:
    vals = np.r_[np.asarray(getattr(res, prefix + "bias_acc_mps2"), dtype=float),
                 np.asarray(getattr(res, prefix + "bias_gyro_radps"), dtype=float)]
    for key in ("axis_matrix_acc", "axis_matrix_gyro"):
        m = getattr(res, prefix + key)
        vals = np.r_[vals, matrix_to_sym(m) if m is not None else np.full(6, np.nan)]
    return _list(vals)


def run_record(scenario: str, grade: str, seed: int, methods: tuple, commit: str,
               bias_instability: bool = True) -> list[dict]:
    """The rows of one record: one per method. bias_instability False: the grade's
    Gauss-Markov gyro-bias instability switched off (constant biases, the estimators'
    model)."""
    t0, c0 = time.perf_counter(), time.process_time()
    head = heading_deg(scenario, grade, seed)
    sim = simulate(scenario, heading_deg=head, grade=grade, duration_s=DURATION_S, rate_hz=RATE_HZ,
                   seed=sim_seed(scenario, grade, seed), draw_axis_matrices=True,
                   **({} if bias_instability else dict(gm_sigma_gyro_radps=0.0)))
    p = sim.truth.params
    b_a = np.asarray(sim.bias_acc_series_mps2, dtype=float).mean(axis=0)
    b_g = np.asarray(sim.bias_gyro_series_radps, dtype=float).mean(axis=0)
    truth = np.r_[b_a, b_g, matrix_to_sym(p["axis_matrix_acc"]), matrix_to_sym(p["axis_matrix_gyro"])]
    n_acc, n_gyro = GRADES[grade].densities(RATE_HZ)
    bounds = axis_matrix_bounds(sim.master, n_acc, n_gyro, [DURATION_S])
    order = [bounds["names"].index(n) for n in M_NAMES]
    crb = [bounds["bounds"][0][i] for i in order]
    crb_obs = [bool(bounds["observable"][0][i]) for i in order]
    base = dict(scenario=scenario, grade=grade, seed=seed, heading_deg=head, commit=commit,
                bias_instability=bool(bias_instability),
                truth=_list(truth), crb=crb, crb_observable=crb_obs, sim_wall_s=time.perf_counter() - t0,
                sim_cpu_s=(time.process_time() - c0) / len(methods))
    rows = []
    for method in methods:
        row = dict(base, method=method)
        t1, c1 = time.perf_counter(), time.process_time()
        try:
            with warnings.catch_warnings(record=True) as caught, captured_segments() as parts:
                warnings.simplefilter("always")
                res = aligner.estimate(sim.master, sim.slave, method=method, estimate_scale_factor=True,
                                       estimate_axis_misalignment=True)
            est, sig, flags = _values(res), _values(res, "sigma_"), _flags(res)
            nees, k = nees_of(parts[0], truth) if len(parts) == 1 else (None, 0)
            row.update(status="ok", estimate=est, sigma=sig, observable=flags, nees=nees, nees_k=k,
                       segments=len(parts), warnings=[str(w.message)[:300] for w in caught],
                       noise={key: res.settings.get(key) for key in ("vrw_mps_rts", "arw_rad_rts")})
        except Exception as exc:      # a failure is a result: recorded, the campaign goes on
            row.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:2000])
        row["wall_s"], row["cpu_s"] = time.perf_counter() - t1, time.process_time() - c1
        rows.append(row)
    return rows


# ------------------------------------------------------------------------- campaign
def git_commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _jsonable(o):
    return o.tolist() if hasattr(o, "tolist") else str(o)


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if line:
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError:
                    continue          # a line cut by a stop mid-write
    return rows


def plan(args, done: set) -> list[tuple]:
    """(scenario, grade, seed, methods still to run) of every record to run, seed by seed
    (a campaign stopped early has every case at about the same count)."""
    tasks = []
    for seed in range(max(args.seeds, args.flag_seeds)):
        for scenario in args.scenarios:
            if seed >= (args.seeds if scenario in ACCURACY_SCENARIOS else args.flag_seeds):
                continue
            for grade in args.grades:
                todo = tuple(m for m in args.methods if (m, scenario, grade, seed) not in done)
                if todo:
                    tasks.append((scenario, grade, seed, todo))
    return tasks


def campaign(args) -> None:
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.fresh and out.exists():
        out.unlink()
    done = {(r["method"], r["scenario"], r["grade"], r["seed"]) for r in read_rows(out)
            if r.get("bias_instability", True) == args.bias_instability}
    tasks = plan(args, done)
    commit = git_commit()
    print(f"{len(tasks)} records to run ({sum(len(t[3]) for t in tasks)} method runs), {args.workers} worker(s), "
          f"rows to {out}", file=sys.stderr)
    t0, n_done = time.time(), 0
    with open(out, "a", encoding="utf-8") as fh:
        def write(rows):
            nonlocal n_done
            for row in rows:
                fh.write(json.dumps(row, default=_jsonable) + "\n")
            fh.flush()
            n_done += 1
            r0 = rows[0]
            print(f"[{n_done}/{len(tasks)} {time.time() - t0:.0f} s] {r0['scenario']} {r0['grade']} seed "
                  f"{r0['seed']}: " + ", ".join(f"{r['method']} {r['status']} {r['wall_s']:.1f} s" for r in rows),
                  file=sys.stderr)

        def failed(task, exc):
            # the record itself could not be made (simulation or bound): every method's row says so
            scenario, grade, seed, methods = task
            return [dict(method=m, scenario=scenario, grade=grade, seed=seed, commit=commit,
                         bias_instability=args.bias_instability, status="failed", wall_s=0.0,
                         error=f"record: {type(exc).__name__}: {exc}"[:2000]) for m in methods]

        if args.workers <= 1:
            for task in tasks:
                try:
                    rows = run_record(*task, commit, args.bias_instability)
                except Exception as exc:
                    rows = failed(task, exc)
                write(rows)
            return
        with cf.ProcessPoolExecutor(max_workers=args.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_record, *task, commit, args.bias_instability): task for task in tasks}
            for fut in cf.as_completed(futures):
                try:
                    rows = fut.result()
                except Exception as exc:
                    rows = failed(futures[fut], exc)
                write(rows)


# ------------------------------------------------------------------------- report
def _rms(z) -> float | None:
    z = np.asarray(z, dtype=float)
    return float(np.sqrt(np.mean(z * z))) if z.size else None


def summarise(rows: list[dict]) -> dict:
    """(method, scenario, grade) -> the figures of the report."""
    groups = defaultdict(list)
    for r in rows:
        groups[(r["method"], r["scenario"], r["grade"])].append(r)
    out = {}
    for key, rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]
        s = dict(runs=len(rs), failed=len(rs) - len(ok), errors=sorted({r.get("error", "")[:160] for r in rs
                                                                         if r["status"] != "ok"}),
                 wall_s=float(np.median([r["wall_s"] for r in rs])) if rs else None,
                 cpu_s=float(np.median([r.get("cpu_s", r["wall_s"]) for r in rs])) if rs else None, entries={})
        for j, name in enumerate(NAMES):
            z_sig, z_crb, n_obs = [], [], 0
            for r in ok:
                est, sig, t = r["estimate"][j], r["sigma"][j], r["truth"][j]
                if not r["observable"][j] or est is None or sig is None or not sig > 0:
                    continue
                n_obs += 1
                z_sig.append((est - t) / sig)
                if j >= 6 and r["crb"][j - 6] is not None:
                    z_crb.append((est - t) / r["crb"][j - 6])
            s["entries"][name] = dict(n_obs=n_obs, n=len(ok), rms_sigma=_rms(z_sig), rms_crb=_rms(z_crb),
                                      max_sigma=float(np.max(np.abs(z_sig))) if z_sig else None,
                                      beyond3=int(np.sum(np.abs(z_sig) > 3.0)), samples=len(z_sig))
        # flags of M against the bound's
        agree, total, disagree = 0, 0, defaultdict(int)
        for r in ok:
            for j, name in enumerate(M_NAMES):
                total += 1
                if bool(r["observable"][6 + j]) == bool(r["crb_observable"][j]):
                    agree += 1
                else:
                    disagree[(name, bool(r["observable"][6 + j]))] += 1
        s.update(flag_agree=agree, flag_total=total, flag_disagree=dict(disagree))
        nees = [(r["nees"], r["nees_k"]) for r in ok if r.get("nees") is not None and r.get("nees_k")]
        if nees:
            tot, k_sum = sum(v for v, _ in nees), sum(k for _, k in nees)
            band = stats.chi2.ppf([0.025, 0.975], k_sum) / k_sum
            outside = sum(1 for v, k in nees if not stats.chi2.ppf(0.025, k) <= v <= stats.chi2.ppf(0.975, k))
            ks = sorted({k for _, k in nees})
            s.update(nees=tot / k_sum, nees_band=band.tolist(), nees_runs=len(nees), nees_outside=outside,
                     nees_k=ks)
        out[key] = s
    return out


def _cell(e: dict, which: str) -> str:
    if e["n_obs"] == 0:
        return "unobs."
    v = e[which]
    txt = "-" if v is None else f"{v:.2f}"
    return txt if e["n_obs"] == e["n"] else f"{txt} ({e['n_obs']}/{e['n']})"


def _grades(summary: dict) -> list:
    return sorted({k[2] for k in summary}, key=list(GRADES).index)


def _order(summary: dict, scenarios) -> list:
    return [(m, sc, g) for m in METHODS for sc in scenarios for g in _grades(summary) if (m, sc, g) in summary]


def accuracy_table(summary: dict, which: str) -> str:
    lines = ["| method | scenario | grade | matrix | " + " | ".join(SYM) + " | pooled | max abs err/sigma | "
             "beyond 3 sigma |", "|---|---|---|---|" + "---|" * 9]
    for key in _order(summary, ACCURACY_SCENARIOS):
        s = summary[key]
        for tri, label in (("M_a", "M_a"), ("M_g", "M_g")):
            ents = [s["entries"][f"{tri}_{e}"] for e in SYM]
            cells = [_cell(e, which) for e in ents]
            z2 = [(e[which] ** 2) * e["samples"] for e in ents if e[which] is not None and e["samples"]]
            n = sum(e["samples"] for e in ents if e[which] is not None and e["samples"])
            pooled = f"{math.sqrt(sum(z2) / n):.2f}" if n else "-"
            mx = [e["max_sigma"] for e in ents if e["max_sigma"] is not None]
            b3 = sum(e["beyond3"] for e in ents)
            samples = sum(e["samples"] for e in ents)
            lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {label} | " + " | ".join(cells) +
                         f" | {pooled} | {max(mx):.2f} | {b3} of {samples} |" if mx else
                         f"| {key[0]} | {key[1]} | {key[2]} | {label} | " + " | ".join(cells) + " | - | - | - |")
    return "\n".join(lines)


def bias_nees_table(summary: dict) -> str:
    lines = ["| method | scenario | grade | runs (failed) | " + " | ".join(BIAS_NAMES) + " | NEES / k (k) | 95 % band | "
             "inside | runs outside own band |", "|---|---|---|---|" + "---|" * 10]
    for key in _order(summary, SCENARIOS):
        s = summary[key]
        cells = [_cell(s["entries"][n], "rms_sigma") for n in BIAS_NAMES]
        if "nees" in s:
            lo, hi = s["nees_band"]
            ks = s["nees_k"]
            k_txt = str(ks[0]) if len(ks) == 1 else f"{ks[0]}-{ks[-1]}"
            tail = (f"{s['nees']:.2f} ({k_txt}) | [{lo:.2f}, {hi:.2f}] | {'yes' if lo <= s['nees'] <= hi else 'no'} | "
                    f"{s['nees_outside']} of {s['nees_runs']}")
        else:
            tail = "- | - | - | -"
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {s['runs']} ({s['failed']}) | " + " | ".join(cells)
                     + f" | {tail} |")
    return "\n".join(lines)


def flag_table(summary: dict) -> str:
    lines = ["| method | scenario | grade | runs | M flags agreeing with the bound | disagreeing (entry: flagged "
             "observable by the method / by the bound, runs) |", "|---|---|---|---|---|---|"]
    for key in _order(summary, SCENARIOS):
        s = summary[key]
        dis = "; ".join(f"{name}: {'obs' if mine else 'unobs'} / {'unobs' if mine else 'obs'}, {n}"
                        for (name, mine), n in sorted(s["flag_disagree"].items())) or "none"
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {s['runs'] - s['failed']} | {s['flag_agree']} of "
                     f"{s['flag_total']} | {dis} |")
    return "\n".join(lines)


def timing_table(summary: dict) -> str:
    grades = _grades(summary)
    lines = ["| method | " + " | ".join(f"{sc} {g}" for sc in SCENARIOS for g in grades) + " |",
             "|---|" + "---|" * (len(SCENARIOS) * len(grades))]
    for m in METHODS:
        cells = []
        for sc in SCENARIOS:
            for g in grades:
                s = summary.get((m, sc, g))
                cells.append("-" if s is None or s["wall_s"] is None else f"{s['cpu_s']:.1f} ({s['wall_s']:.1f})")
        if any(c != "-" for c in cells):
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sim_cpu(rows: list[dict]) -> float:
    """Median CPU seconds of a record's simulation and bound (the rows carry equal shares)."""
    per = defaultdict(float)
    for r in rows:
        per[(r["scenario"], r["grade"], r["seed"], r.get("commit"))] += r.get("sim_cpu_s", 0.0)
    return float(np.median(list(per.values()))) if per else 0.0


def total_cpu(rows: list[dict]) -> float:
    """CPU seconds of the rows: each method run plus its share of its record's simulation."""
    return float(sum(r.get("cpu_s", r["wall_s"]) + r.get("sim_cpu_s", 0.0) for r in rows))


def failures(summary: dict) -> str:
    out = []
    for key in _order(summary, SCENARIOS):
        s = summary[key]
        if s["failed"]:
            out.append(f"- {key[0]} {key[1]} {key[2]}: {s['failed']} of {s['runs']} failed: " + " / ".join(s["errors"]))
    return "\n".join(out) if out else "None."


def verdict(summary: dict) -> str:
    """The issue's figures of merit, per method: the largest RMS error / CRB over the S3,
    S4 entries of M any run flags, the samples beyond 3 sigma, the NEES, the S1/S2 flags."""
    lines = []
    for m in METHODS:
        acc = [(k, s) for k, s in summary.items() if k[0] == m and k[1] in ACCURACY_SCENARIOS]
        flg = [(k, s) for k, s in summary.items() if k[0] == m and k[1] in FLAG_SCENARIOS]
        if not acc and not flg:
            continue
        parts = []
        if acc:
            worst = max(((e["rms_crb"], f"{k[1]} {k[2]} {n}") for k, s in acc for n, e in s["entries"].items()
                         if e["rms_crb"] is not None), default=(None, ""))
            b3 = sum(e["beyond3"] for _, s in acc for e in s["entries"].values())
            samples = sum(e["samples"] for _, s in acc for e in s["entries"].values())
            nees_in = sum(1 for _, s in acc if "nees" in s and s["nees_band"][0] <= s["nees"] <= s["nees_band"][1])
            if worst[0] is not None:
                parts.append(f"largest RMS error / CRB on S3, S4 {worst[0]:.2f} ({worst[1]})")
            parts.append(f"{b3} of {samples} estimates beyond 3 own sigma (0.27 % expected: {0.0027 * samples:.1f})")
            parts.append(f"NEES inside its band in {nees_in} of {len(acc)} cases")
        if flg:
            agree = sum(s["flag_agree"] for _, s in flg)
            total = sum(s["flag_total"] for _, s in flg)
            parts.append(f"S1, S2 flags agreeing with the bound {agree} of {total}")
        fails = sum(s["failed"] for _, s in acc + flg)
        parts.append(f"{fails} failed runs")
        lines.append(f"- {m}: " + "; ".join(parts) + ".")
    return "\n".join(lines)


def report(rows: list[dict], args, wall_s: float | None) -> str:
    summary = summarise(rows)
    commits = sorted({r.get("commit", "?") for r in rows})
    n_acc = sorted({r["seed"] for r in rows if r["scenario"] in ACCURACY_SCENARIOS})
    n_flag = sorted({r["seed"] for r in rows if r["scenario"] in FLAG_SCENARIOS})
    cmd = ("nice -n 10 .venv/bin/python -m benchmarks.mc_axis_matrices --seeds "
           f"{len(n_acc)} --flag-seeds {len(n_flag)} --workers {args.workers} --write")
    text = [
        BEGIN,
        f"## Axis matrices: `{cmd}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; code "
        f"{', '.join(commits)}. Records from the simulator's own slave model (aligner.sim.simulator, "
        "`draw_axis_matrices=true`): 60 s at 100 Hz, instant samples, random heading, the grade's biases, white noise "
        "and axis-matrix sizes (industrial: 500 ppm / 500 urad; consumer, MPU-6000 class: 1.5 % / 10 mrad; "
        f"docs/sensor-model.md section 4); {len(n_acc)} seeds per case on S3 and S4, {len(n_flag)} on S1 and S2, "
        "the same record for the three methods. Each method: `aligner.estimate(method=..., "
        "estimate_scale_factor=True, estimate_axis_misalignment=True)`, defaults otherwise (noise from the record). "
        "CRB: aligner.evaluation.observability.axis_matrix_bounds on the record with the simulator's true noise densities "
        "(`aligner observability --estimate-scale-factor --estimate-axis-misalignment`). Per-run rows: the JSONL "
        "file of `--out` (default benchmarks/results/axis_matrix_mc.jsonl, not kept in git; the command appends "
        "to it and skips the runs already there, `--fresh` starts over, `--report-only` rebuilds these tables "
        "from it).",
        "",
        "Verdict (the figures of merit: RMS error / CRB <= 1.2 on S3 and S4, every estimate within 3 sigma, "
        "the flags right on S1 and S2):",
        "",
        verdict(summary),
        "",
        "### RMS of error / Cramer-Rao bound, S3 and S4",
        "",
        "Per entry over the runs that flag it observable (their count when not all); 'unobs.': flagged "
        "unobservable in every run; '-': flagged observable by the method in runs where the bound says "
        "unobservable (no bound to divide by). pooled: over the matrix's flagged entries. The last two columns "
        "are against "
        f"the method's own sigma. Sampling spread of an RMS ratio over n runs: about 1 / sqrt(2 n) "
        f"({1 / math.sqrt(2 * max(1, len(n_acc))):.2f} at {len(n_acc)}).",
        "",
        accuracy_table(summary, "rms_crb"),
        "",
        "### RMS of error / own sigma, S3 and S4",
        "",
        accuracy_table(summary, "rms_sigma"),
        "",
        "### Biases (RMS of error / own sigma) and NEES of the observable unknowns, all scenarios",
        "",
        "NEES / k: sum over the runs of e^T I e over the unknowns the method flags observable (biases and "
        "entries of M; I their marginal information) over the sum of their counts k; band: 95 % of "
        "chi2(sum k) / sum k; the last column counts the runs outside their own 95 % chi2(k) band (5 % expected).",
        "",
        bias_nees_table(summary),
        "",
        "### Observability flags of M against the bound",
        "",
        "Per run, the twelve entries' flags of the method against axis_matrix_bounds' on the same record.",
        "",
        flag_table(summary),
        "",
        "### Time per run: CPU s (wall s), medians",
        "",
        "One method on one record; the record's simulation and bound add about "
        f"{sim_cpu(rows):.1f} CPU s. All runs of this "
        f"report: {total_cpu(rows):.0f} CPU s, i.e. about {total_cpu(rows) / 120:.0f} min on 2 idle cores.",
        "",
        timing_table(summary),
        "",
        "Failures:",
        "",
        failures(summary),
        "",
    ]
    if wall_s is not None:
        text.append(f"(campaign wall time {wall_s:.0f} s with {args.workers} worker(s))")
    text.append(END)
    return "\n".join(text)


def write_readme(text: str) -> None:
    """The report into benchmarks/results/axis_matrices.md, between its markers (the rest of the page kept)."""
    splice(README, text, BEGIN, END, title="Axis matrices: imu, windowed, kalman against the Cramer-Rao bound")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=40, help="runs per case on S3 and S4")
    ap.add_argument("--flag-seeds", type=int, default=8, help="runs per case on S1 and S2")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    ap.add_argument("--grades", nargs="+", default=list(GRADE_NAMES), choices=sorted(GRADES))
    ap.add_argument("--workers", type=int, default=1, help="worker processes")
    ap.add_argument("--out", default=str(OUT), help="JSONL file of the runs (appended)")
    ap.add_argument("--fresh", action="store_true", help="delete the runs file first")
    ap.add_argument("--no-bias-instability", dest="bias_instability", action="store_false",
                    help="switch the grade's Gauss-Markov gyro-bias instability off (rows marked so)")
    ap.add_argument("--report-only", action="store_true", help="no runs: the report of the runs file")
    ap.add_argument("--write", "--write-readme", dest="write_readme", action="store_true", help="replace this benchmark's section of "
                    "benchmarks/results/axis_matrices.md")
    args = ap.parse_args(argv)
    t0 = time.time()
    if not args.report_only:
        campaign(args)
    wall = None if args.report_only else time.time() - t0
    rows = [r for r in read_rows(Path(args.out)) if r["method"] in args.methods and r["scenario"] in args.scenarios
            and r["grade"] in args.grades and r.get("bias_instability", True) == args.bias_instability
            and r["seed"] < (args.seeds if r["scenario"] in ACCURACY_SCENARIOS else args.flag_seeds)]
    text = report(rows, args, wall)
    print(text)
    if args.write_readme:
        write_readme(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
