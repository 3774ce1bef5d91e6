"""Monte Carlo harness: many seeds per case, figures of merit of docs/formulation.md section 5.

A case is (scenario, initial heading, sensor grade, method, record length, rate); a run
is one simulated record of a case with one seed, estimated by the method. Every run is
a pure function of (case, seed) -- :func:`run_task` -- so a local process pool and a
Dask cluster give the same numbers (the wall-time fields aside). The simulator's seed is
derived from the run's seed and the record's case (:func:`sim_seed`, SEED_MODES): every
case gets its own noise and biases (the cases are independent experiments), while the
methods of one case see the same records (paired). seed_mode="shared" gives the old
campaigns' records (simulator seed = run seed whatever the case); each run records the
simulator seed it used ("sim_seed").

Per run (:func:`run_task`): the truth, the final estimate and its reported sigma, the
error of the estimate series at CURVE_TIMES_S, T10 per axis (:func:`t10`), the NEES of
the final estimate with the reported sigma (:func:`nees`) and the wall times.

Per case (:func:`summarise`): T10 median and 95th percentile per axis (order
statistics, so that a run that never settles counts as inf and is never interpolated),
RMS error over the seeds divided by the Cramer-Rao bound at each time, the mean NEES
against its 95 % chi-square band, wall time per run.

The bound (:func:`case_bound`, one per scenario/heading/grade, not per seed or method):
aligner.evaluation.observability's Fisher bound of the growing window when that module imports and
works, else the simple bound N / sqrt(T) per axis (white noise of density N on the slave
and nothing else unknown; N = the grade's VRW / ARW as the simulator used them). Both
are kept; "bound_source" says which one the ratios use.

Execution (:func:`execute`): a concurrent.futures process pool on all cores by default,
or a Dask distributed cluster given its scheduler address (workers need aligner
installed), with a progress bar on stderr and an optional stop time after which pending
runs are cancelled (the summary then says how many runs each case has).
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..core import columns as C
from ..core.grades import noise_densities
from ..diagnostics.metrics import nees, nees_band, t10  # noqa: F401  (the figures of merit, re-exported for the harness)
from ..estimators.estimate import known_methods, method_function
from ..estimators.registry import settings_class
from ..estimators.wander import method_sigmas

#: S1 at the paper's eight headings, then S2-S4 at heading 0 (docs/formulation.md section 6)
DEFAULT_SCENARIOS = tuple(("S1", float(h)) for h in range(0, 360, 45)) + (("S2", 0.0), ("S3", 0.0), ("S4", 0.0))
DEFAULT_GRADES = ("paper", "tactical", "consumer")
#: times of the results table, s
TABLE_TIMES_S = (1.0, 3.0, 10.0, 60.0)
#: times at which each run's error is kept (the error-against-bound plots), s
CURVE_TIMES_S = (0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 30.0, 45.0, 60.0)
AXES = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
UNITS = ("m/s^2",) * 3 + ("rad/s",) * 3
#: how a run's simulator seed follows from (case, seed): "per-case" (default) mixes the
#: record's case into it (:func:`sim_seed`); "shared" is the seed itself (the campaigns
#: written before: the same noise in every case)
SEED_MODES = ("per-case", "shared")

#: settings a method needs on a grade, with the reason. The differential estimator
#: refuses open loop on consumer gyro biases (up to 20 deg/s turn the slave INS through
#: pi in seconds) and asks for feedback; 1 s is what tests/test_differential.py's
#: consumer-grade test uses.
GRADE_SETTINGS = {
    ("differential", "consumer"): {"feedback_interval_s": 1.0},
}


@dataclass(frozen=True)
class Case:
    scenario: str
    heading_deg: float
    grade: str
    method: str
    duration_s: float = 60.0
    rate_hz: float = 100.0
    #: whether the method is told the grade (its noise and prior); False: every method
    #: with its default settings, the noise taken from the record
    grade_given: bool = True

    @property
    def place(self) -> str:
        """scenario with its heading, e.g. "S1@045"."""
        return f"{self.scenario}@{int(round(self.heading_deg)) % 360:03d}"

    @property
    def name(self) -> str:
        return f"{self.place}/{self.grade}/{self.method}" + ("" if self.grade_given else "/defaults")

    @property
    def sim_key(self) -> tuple:
        """what the simulated record (and so the bound) depends on."""
        return (self.scenario, float(self.heading_deg), self.grade, float(self.duration_s), float(self.rate_hz))


def case_key(sim_key: tuple) -> str:
    """The record's case as text, e.g. "S1@045/paper/60s/100Hz": what the per-case seed mixes in."""
    scenario, heading, grade, duration, rate = sim_key
    return f"{scenario}@{int(round(float(heading))) % 360:03d}/{grade}/{float(duration):g}s/{float(rate):g}Hz"


def sim_seed(sim_key: tuple, seed: int, seed_mode: str = "per-case") -> int:
    """The simulator seed (aligner.sim.simulator.simulate's `seed`) of run `seed` of the record
    sim_key. "per-case": numpy SeedSequence of (seed, the CRC-32 of case_key(sim_key)),
    its first 32-bit word -- a fixed function of (case, seed), different across cases,
    the same on every machine and Python (no hash randomisation). "shared": seed."""
    import zlib

    if seed_mode == "shared":
        return int(seed)
    if seed_mode != "per-case":
        raise ValueError(f"seed_mode must be one of {SEED_MODES}, got {seed_mode!r}")
    key = zlib.crc32(case_key(sim_key).encode("utf-8"))
    return int(np.random.SeedSequence([int(seed), key]).generate_state(1, dtype=np.uint32)[0])


# ------------------------------------------------------------------------- methods
def available_methods(stream=None) -> list[str]:
    """The methods of aligner.estimate's registry whose function imports (a method still
    being written that fails to import is skipped, with a note on `stream`)."""
    out = []
    for name in known_methods():
        try:
            method_function(name)
        except Exception as exc:  # noqa: BLE001 -- any import failure means "not available"
            if stream is not None:
                print(f"monte carlo: method {name!r} skipped: it does not import ({exc})", file=stream)
            continue
        out.append(name)
    return out


def method_settings(method: str, grade: str, grade_given: bool = True) -> dict:
    """Settings for estimate(method=...) on `grade`: GRADE_SETTINGS, plus grade=<grade>
    when grade_given and the method's settings (aligner.estimators.registry.settings_class) have a
    `grade` (the sensor's noise spec, known a priori)."""
    settings: dict = dict(GRADE_SETTINGS.get((method, grade), {}))
    cls = settings_class(method)
    if grade_given and cls is not None and "grade" in cls.names():
        settings["grade"] = grade
    return settings


def campaign_cases(scenarios=DEFAULT_SCENARIOS, grades=DEFAULT_GRADES, methods=None,
                   duration_s: float = 60.0, rate_hz: float = 100.0, grade_given: bool = True) -> list[Case]:
    """Every (scenario, heading) x grade x method; methods None: available_methods()."""
    methods = available_methods(sys.stderr) if methods is None else list(methods)
    return [Case(sc, float(h), g, m, float(duration_s), float(rate_hz), bool(grade_given))
            for (sc, h) in scenarios for g in grades for m in methods]


# --------------------------------------------------------------- figures of merit

def value_at(t_rel, values, t: float) -> np.ndarray:
    """The latest series row with t_rel <= t (the estimate available at time t); NaN rows
    if the series starts after t or t is beyond its end by more than one sample step."""
    t_rel = np.asarray(t_rel, dtype=float)
    values = np.asarray(values, dtype=float)
    i = int(np.searchsorted(t_rel, t + 1e-9, side="right")) - 1
    step = float(np.median(np.diff(t_rel))) if len(t_rel) > 1 else 0.0
    if i < 0 or t - t_rel[-1] > step + 1e-9:
        return np.full(values.shape[1], np.nan)
    return values[i]


# ------------------------------------------------------------------------ one run
def _series_matrix(series: dict, names) -> np.ndarray | None:
    if not all(n in series for n in names):
        return None
    return np.column_stack([np.asarray(series[n], dtype=float) for n in names])


def run_one(case: Case, seed: int, seed_mode: str = "per-case") -> dict:
    """One run: simulate (case, seed), estimate with case.method, and its figures.

    Returns a flat dict of numbers and strings (see the module docstring); keys starting
    with "wall_" are timings, everything else is a function of (case, seed) alone. A run
    whose estimator raises is kept with ok=False, the error message and NaN figures."""
    return run_group(case.sim_key, seed, (case.method,), case.grade_given, seed_mode)[0]


def run_group(sim_key: tuple, seed: int, methods, grade_given: bool = True, seed_mode: str = "per-case") -> list[dict]:
    """run_one for every method on one simulated record (simulated once: the methods
    see the same data, and the simulation's cost is paid once); grade_given as Case's;
    seed_mode: SEED_MODES (:func:`sim_seed`)."""
    from ..sim.simulator import simulate

    scenario, heading, grade, duration, rate = sim_key
    s_sim = sim_seed(sim_key, seed, seed_mode)
    t0 = time.perf_counter()
    sim = simulate(scenario, heading_deg=heading, grade=grade, duration_s=duration, rate_hz=rate, seed=s_sim)
    wall_sim = time.perf_counter() - t0
    return [_estimate_record(Case(scenario, heading, grade, m, duration, rate, bool(grade_given)), seed, sim, wall_sim,
                             s_sim)
            for m in methods]


def _estimate_record(case: Case, seed: int, sim, wall_sim: float, s_sim: int) -> dict:
    from ..estimators.estimate import estimate

    rec: dict = dict(case=case.name, place=case.place, scenario=case.scenario, heading_deg=case.heading_deg,
                     grade=case.grade, method=case.method, duration_s=case.duration_s, seed=int(seed),
                     sim_seed=int(s_sim))
    t1 = time.perf_counter()
    truth = np.concatenate([sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps])
    est = np.full(6, np.nan)
    sig = np.full(6, np.nan)
    curve = np.full((len(CURVE_TIMES_S), 6), np.nan)
    settle = np.full(6, np.nan)
    error = ""
    consistent = None
    cons_stat = math.nan
    cons_band: tuple[float, ...] = (math.nan, math.nan)
    try:
        res = estimate(sim.master, sim.slave, method=case.method,
                       **method_settings(case.method, case.grade, case.grade_given))
        est = np.concatenate([res.bias_acc_mps2, res.bias_gyro_radps])
        # the method's own sigma (the campaign's biases are constant): the end value's adds
        # the walk the record cannot exclude, conservative on constant biases by design
        # (aligner.estimators.wander; benchmarks/results/mc_wandering_biases.md)
        sig = np.concatenate(method_sigmas(res))
        consistent = (res.consistency or {}).get("consistent")
        cons_stat = float((res.consistency or {}).get("statistic", math.nan))
        cons_band = tuple(float(v) for v in (res.consistency or {}).get("band", (math.nan, math.nan)))
        vals = _series_matrix(res.series, C.SERIES_BIAS)
        if vals is not None and len(vals):
            t_rel = np.asarray(res.series[C.TIME], dtype=float) - float(sim.slave.t_s[0])
            settle = t10(t_rel, vals, truth)
            for k, t in enumerate(CURVE_TIMES_S):
                if t <= case.duration_s + 1e-9:
                    curve[k] = value_at(t_rel, vals, t) - truth
    except Exception as exc:  # noqa: BLE001 -- a failing run is a result, not a crash
        error = f"{type(exc).__name__}: {exc}"
    t2 = time.perf_counter()
    q, dof = nees(est - truth, sig)
    rec.update(ok=not error, error=error, nees=q if dof else math.nan, nees_dof=dof,
               consistent=math.nan if consistent is None else float(bool(consistent)),
               consistency_statistic=cons_stat, consistency_lo=cons_band[0], consistency_hi=cons_band[1])
    for j, ax in enumerate(AXES):
        rec[f"truth_{ax}"] = float(truth[j])
        rec[f"est_{ax}"] = float(est[j])
        rec[f"sigma_{ax}"] = float(sig[j])
        rec[f"t10_{ax}"] = float(settle[j])
        for k, t in enumerate(CURVE_TIMES_S):
            rec[f"err_{t:g}s_{ax}"] = float(curve[k, j])
    rec["wall_sim_s"] = wall_sim
    rec["wall_estimate_s"] = t2 - t1
    return rec


def case_bound(sim_key: tuple, times_s=CURVE_TIMES_S) -> dict:
    """Cramer-Rao bounds per axis at times_s for one (scenario, heading, grade, duration,
    rate): "simple" N / sqrt(T) from the simulator's VRW/ARW, and "fisher" from
    aligner.evaluation.observability (None if it is absent or fails: "fisher_error" says why).
    The Fisher bound is evaluated on a bias-free record (seed 0): it depends on the
    biases only at second order, and large (consumer) biases would make the open-loop
    slave INS run away before the end of the record."""
    from ..sim.simulator import simulate

    scenario, heading, grade, duration, rate = sim_key
    times = [float(t) for t in times_s if t <= duration + 1e-9]
    sim = simulate(scenario, heading_deg=heading, grade=grade, duration_s=duration, rate_hz=rate, seed=0,
                   bias_acc_mps2=0.0, bias_gyro_radps=0.0)
    dens = np.concatenate([np.asarray(sim.truth.params["vrw_mps_rts"], dtype=float),
                           np.asarray(sim.truth.params["arw_rad_rts"], dtype=float)])
    simple = dens[None, :] / np.sqrt(np.asarray(times))[:, None]
    out = dict(sim_key=list(sim_key), times_s=times, density=dens.tolist(), simple=simple.tolist(),
               fisher=None, fisher_error="")
    try:
        from . import observability as O

        rep = O.report(master=sim.master, slave=sim.slave, grade=grade, times_s=times)
        want = [f"b_a_{a}" for a in "xyz"] + [f"b_g_{a}" for a in "xyz"]
        idx = [rep["names"].index(n) for n in want]
        fisher = np.array([[np.nan if row[i] is None else row[i] for i in idx] for row in rep["bounds"]])
        out["fisher"] = fisher.tolist()
    except Exception as exc:  # noqa: BLE001 -- the module is optional; say why it was not used
        out["fisher_error"] = f"{type(exc).__name__}: {exc}"
    return out


def run_task(task: tuple):
    """("runs", sim_key, seed, methods[, grade_given[, seed_mode]]) -> run_group; ("bound",
    sim_key) -> case_bound. The unit of work shipped to a process or a Dask worker."""
    kind = task[0]
    if kind == "runs":
        return run_group(task[1], task[2], task[3], *task[4:6])
    if kind == "bound":
        return case_bound(task[1])
    raise ValueError(f"unknown task kind {kind!r}")


# ---------------------------------------------------------------------- execution
class Progress:
    """A one-line progress bar on a stream (stderr): done/total, percent, elapsed, ETA."""

    def __init__(self, total: int, stream=sys.stderr, label: str = "monte carlo", width: int = 30,
                 min_interval_s: float = 0.5, enabled: bool = True):
        self.total, self.stream, self.label, self.width = total, stream, label, width
        # a terminal gets a live bar; a log file one line every 30 s
        tty = bool(getattr(stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s if tty else max(min_interval_s, 30.0)
        self.enabled = enabled
        self._cr = "\r" if tty else ""
        self._nl = "" if tty else "\n"
        self.done, self.t0, self._last = 0, time.monotonic(), -math.inf

    def _fmt(self, s: float) -> str:
        if not math.isfinite(s):
            return "--:--"
        s = int(round(s))
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"

    def line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        el = time.monotonic() - self.t0
        eta = el * (1 - frac) / frac if frac > 0 else math.inf
        bar = "#" * int(round(frac * self.width))
        return (f"{self.label} [{bar:<{self.width}}] {self.done}/{self.total} {100 * frac:5.1f}% "
                f"{self._fmt(el)} elapsed, {self._fmt(eta)} left")

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if self.enabled and (now - self._last >= self.min_interval_s or self.done >= self.total):
            self._last = now
            self.stream.write(self._cr + self.line() + self._nl)
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            # the last update() drew the final state already when everything finished
            self.stream.write(("" if self.done >= self.total else self._cr + self.line() + self._nl)
                              + ("\n" if self._cr else ""))
            self.stream.flush()


def _single_threaded_env() -> None:
    # one process per core: keep each worker's BLAS/OpenMP to one thread (set before the
    # workers start; they inherit the environment)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def execute(tasks: list, *, workers: int | None = None, scheduler=None, progress: bool = True,
            stop_at: _dt.datetime | None = None, stream=sys.stderr, on_result=None) -> list:
    """run_task over `tasks`; results in the order of `tasks` (None for a task cancelled
    because stop_at passed). scheduler: None (a local process pool of `workers`
    processes, default os.cpu_count()), a Dask scheduler address "tcp://host:port", or a
    distributed.Client. on_result(task, result), if given, is called in this process as
    each task finishes (e.g. to write it to a journal that outlives a stopped campaign)."""
    results: list = [None] * len(tasks)
    bar = Progress(len(tasks), stream=stream, enabled=progress)

    def keep(i: int, result) -> None:
        results[i] = result
        if on_result is not None:
            on_result(tasks[i], result)

    def expired() -> bool:
        return stop_at is not None and _dt.datetime.now() >= stop_at

    if scheduler is None:
        import multiprocessing as mp

        _single_threaded_env()
        n = workers or os.cpu_count() or 1
        # spawn: fresh interpreters (no forked BLAS/CasADi thread state), importing
        # aligner.evaluation.montecarlo.run_task by name
        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_task, task): i for i, task in enumerate(tasks)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=5.0, return_when=FIRST_COMPLETED)
                for f in done:
                    if not f.cancelled():
                        keep(futures[f], f.result())
                    bar.update()
                if expired() and pending:
                    for f in pending:
                        f.cancel()
                    stream.write(f"\nmonte carlo: stop time {stop_at:%H:%M} reached; pending runs cancelled\n")
                    done, _ = wait(pending)   # the running ones finish
                    for f in done:
                        if not f.cancelled():
                            keep(futures[f], f.result())
                    pending = set()
    else:
        from distributed import Client, as_completed

        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        try:
            dask_futures = client.map(run_task, tasks, pure=False)
            index = {f.key: i for i, f in enumerate(dask_futures)}
            seq = as_completed(dask_futures)
            for f in seq:
                keep(index[f.key], f.result())
                bar.update()
                if expired():
                    stream.write(f"\nmonte carlo: stop time {stop_at:%H:%M} reached; pending runs cancelled\n")
                    rest = [g for g in dask_futures if results[index[g.key]] is None and g.key != f.key]
                    client.cancel(rest)
                    break
        finally:
            if client is not scheduler:
                client.close()
    bar.close()
    return results


@dataclass
class Campaign:
    runs: list            # run_one dicts
    bounds: dict          # sim_key tuple -> case_bound dict
    cases: list           # Case
    seeds: dict           # method -> seeds
    wall_s: float
    seed_mode: str = "per-case"


def task_key(task) -> str:
    """A task's identity in a journal (JSON text of the task: tuples and lists alike)."""
    return json.dumps(list(task))


def read_journal(path) -> dict:
    """{task_key: result} of the tasks a journal (written by run_campaign) holds; a last
    line cut short by a stopped run is skipped."""
    done: dict = {}
    p = Path(path)
    if not p.exists():
        return done
    for line in p.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        done[task_key(row["task"])] = row["result"]
    return done


def _journal_value(x):
    if isinstance(x, dict):
        return {k: _journal_value(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_journal_value(v) for v in x]
    if isinstance(x, np.ndarray):
        return _journal_value(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else str(float(x))
    if isinstance(x, np.integer):
        return int(x)
    return x


def _from_journal(x):
    if isinstance(x, dict):
        return {k: _from_journal(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_from_journal(v) for v in x]
    if x in ("nan", "inf", "-inf"):
        return float(x)
    return x


def run_campaign(cases: list[Case], seeds, *, workers=None, scheduler=None, progress=True, stop_at=None,
                 stream=sys.stderr, seed_mode: str = "per-case", journal=None) -> Campaign:
    """All (case, seed) runs and one bound per distinct record, by :func:`execute`.

    seeds: the seeds of every case, or a dict method -> seeds (a slow method may get
    fewer). One task per (record, seed) runs every method that has that seed. Tasks
    are ordered seed by seed (all records for the first seed, then the next, ...) so that
    a campaign cut short by stop_at has about the same number of seeds in every case.
    seed_mode: SEED_MODES (:func:`sim_seed`; "shared" reproduces the campaigns written
    before per-case seeds). journal: a JSON-lines file to which every finished task is
    appended as it finishes ({"task", "result"}); the tasks it already holds are not run
    again (a stopped campaign resumes where it was), their results are read back."""
    if seed_mode not in SEED_MODES:
        raise ValueError(f"seed_mode must be one of {SEED_MODES}, got {seed_mode!r}")
    methods = list(dict.fromkeys(c.method for c in cases))
    per_method = {m: [int(s) for s in (seeds[m] if isinstance(seeds, dict) else seeds)] for m in methods}
    keys = list(dict.fromkeys(c.sim_key for c in cases))
    methods_of = {k: [c.method for c in cases if c.sim_key == k] for k in keys}
    given = {k: all(c.grade_given for c in cases if c.sim_key == k) for k in keys}
    all_seeds = sorted(set().union(*per_method.values())) if per_method else []
    tasks: list[tuple] = [("bound", k) for k in keys]
    for s in all_seeds:
        for k in keys:
            ms = tuple(m for m in methods_of[k] if s in per_method[m])
            if ms:
                tasks.append(("runs", k, s, ms, given[k], seed_mode))
    t0 = time.perf_counter()
    if journal is None:
        out = execute(tasks, workers=workers, scheduler=scheduler, progress=progress, stop_at=stop_at, stream=stream)
    else:
        done = read_journal(journal)
        todo = [t for t in tasks if task_key(t) not in done]
        if len(todo) < len(tasks):
            stream.write(f"monte carlo: {len(tasks) - len(todo)} of {len(tasks)} tasks read back from {journal}\n")
        with open(journal, "a") as fh:
            if Path(journal).stat().st_size and not Path(journal).read_bytes().endswith(b"\n"):
                fh.write("\n")            # a line cut short by a stop: the next one starts afresh
            def write(task, result):
                fh.write(json.dumps({"task": _journal_value(task), "result": _journal_value(result)}) + "\n")
                fh.flush()

            got = execute(todo, workers=workers, scheduler=scheduler, progress=progress, stop_at=stop_at,
                          stream=stream, on_result=write)
        fresh = {task_key(t): r for t, r in zip(todo, got)}
        out = [fresh[task_key(t)] if task_key(t) in fresh else _from_journal(done[task_key(t)]) for t in tasks]
    wall = time.perf_counter() - t0
    bounds = {k: b for k, b in zip(keys, out[:len(keys)]) if b is not None}
    runs = [r for group in out[len(keys):] if group is not None for r in group]
    return Campaign(runs=runs, bounds=bounds, cases=list(cases), seeds=per_method, wall_s=wall, seed_mode=seed_mode)


# ---------------------------------------------------------------------- summary
def _order_stat(x: np.ndarray, q: float) -> float:
    x = np.where(np.isnan(x), np.inf, x)      # a failed run never settled
    return float(np.quantile(x, q, method="inverted_cdf")) if x.size else math.nan


def bound_matrix(bound: dict) -> tuple[np.ndarray, np.ndarray, str]:
    """(times (T,), bound (T, 6), source): the Fisher bound where it exists and is
    finite, else the simple one."""
    times = np.asarray(bound["times_s"], dtype=float)
    simple = np.asarray(bound["simple"], dtype=float)
    if bound.get("fisher") is not None:
        fisher = np.asarray(bound["fisher"], dtype=float)
        if np.all(np.isfinite(fisher)):
            return times, fisher, "fisher"
        return times, np.where(np.isfinite(fisher), fisher, simple), "fisher+simple"
    return times, simple, "simple"


def summarise(campaign: Campaign, times_s=TABLE_TIMES_S) -> list[dict]:
    """One row per case: n, failures, T10 median / p95 per axis, RMS error, bound and
    their ratio per axis at each time, mean NEES with its 95 % band, wall times."""
    rows = []
    by_case: dict = {}
    for r in campaign.runs:
        by_case.setdefault(r["case"], []).append(r)
    for case in campaign.cases:
        runs = by_case.get(case.name, [])
        row: dict = dict(case=case.name, place=case.place, scenario=case.scenario, heading_deg=case.heading_deg,
                         grade=case.grade, method=case.method, n_runs=len(runs),
                         n_failed=sum(not r["ok"] for r in runs),
                         errors=sorted({r["error"] for r in runs if r["error"]})[:3])
        bound = campaign.bounds.get(case.sim_key)
        btimes, bmat, source = bound_matrix(bound) if bound else (np.array([]), np.zeros((0, 6)), "none")
        row["bound_source"] = source
        for ax_i, ax in enumerate(AXES):
            t10s = np.array([r[f"t10_{ax}"] for r in runs], dtype=float)
            row[f"t10_median_{ax}"] = _order_stat(t10s, 0.5)
            row[f"t10_p95_{ax}"] = _order_stat(t10s, 0.95)
            for t in sorted(set(times_s) | set(CURVE_TIMES_S)):
                key = f"err_{t:g}s_{ax}"
                e = np.array([r.get(key, math.nan) for r in runs], dtype=float)
                e = e[np.isfinite(e)]
                rms = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
                k = np.flatnonzero(np.isclose(btimes, t))
                b = float(bmat[k[0], ax_i]) if k.size else math.nan
                row[f"rms_{t:g}s_{ax}"] = rms
                row[f"crb_{t:g}s_{ax}"] = b
                row[f"eff_{t:g}s_{ax}"] = rms / b if b > 0 else math.nan
        q = np.array([r["nees"] for r in runs], dtype=float)
        dof = np.array([r["nees_dof"] for r in runs], dtype=int)
        okq = np.isfinite(q) & (dof > 0)
        row["nees_mean"] = float(np.mean(q[okq])) if okq.any() else math.nan
        row["nees_dof"] = float(np.mean(dof[okq])) if okq.any() else math.nan
        lo, hi = nees_band(int(dof[okq].sum()), int(okq.sum()))
        row["nees_band_lo"], row["nees_band_hi"] = lo, hi
        row["nees_in_band"] = bool(lo <= row["nees_mean"] <= hi) if okq.any() else False
        cons = np.array([r.get("consistent", math.nan) for r in runs], dtype=float)
        row["consistent_fraction"] = float(np.mean(cons[np.isfinite(cons)])) if np.isfinite(cons).any() else math.nan
        wall = np.array([r["wall_sim_s"] + r["wall_estimate_s"] for r in runs], dtype=float)
        west = np.array([r["wall_estimate_s"] for r in runs], dtype=float)
        row["wall_run_median_s"] = float(np.median(wall)) if wall.size else math.nan
        # the bound's own T10: the record length after which N / sqrt(T) = 0.1 |b|, i.e.
        # (N / (0.1 |b|))^2 -- no unbiased estimator settles much sooner on average
        dens = np.asarray(bound["density"], dtype=float) if bound else np.full(6, np.nan)
        for j, ax in enumerate(AXES):
            b = np.abs(np.array([r[f"truth_{ax}"] for r in runs], dtype=float))
            with np.errstate(divide="ignore"):
                tb = (dens[j] / (0.1 * b)) ** 2
            row[f"t10_bound_median_{ax}"] = float(np.median(tb)) if tb.size else math.nan
        row["wall_estimate_median_s"] = float(np.median(west)) if west.size else math.nan
        rows.append(row)
    return rows


def case_from_dict(d: dict) -> Case:
    return Case(**{k: d[k] for k in ("scenario", "heading_deg", "grade", "method", "duration_s", "rate_hz")},
                grade_given=bool(d.get("grade_given", True)))


def case_to_dict(c: Case) -> dict:
    return asdict(c)


# --------------------------------------------------------------- the windowed estimator's growing window
def growing_window_monte_carlo(scenario="S1", grade="paper", seeds=range(20), times_s=(1.0, 3.0, 10.0, 60.0),
                               heading_deg=0.0, estimate_misalignment=False, estimate_lever_arm=False,
                               estimate_time_offset=False, imu_samples=C.INSTANT, **overrides) -> dict:
    """The windowed estimator's growing window over simulated runs (aligner.sim.simulator.simulate,
    one per seed): unlike :func:`run_campaign`'s loop (one aligner.estimate per run and
    method, the final estimate and its series), it feeds one aligner.estimators.windowed.GrowingWindow
    at each of times_s and keeps every unknown, for the Cramer-Rao consistency tests.

    For each seed and each T in times_s: the estimate from [0, T] (the growing window fed
    at those times; the last one after the final Gauss-Newton pass), its sigma (the
    Cramer-Rao bound of the window) and the truth. Returns dict(names, times_s,
    err (M, len(times), p) estimate minus truth, sigma (M, len(times), p), observable
    (len(times), p) of the first run). The truth of mu, r, tau is taken from the
    overrides misalignment_rad, lever_arm_m, time_offset_s (default 0)."""
    from ..estimators.windowed.data import prepare
    from ..estimators.windowed.model import N_THETA, PARAM_NAMES, SLICES
    from ..estimators.windowed.solve import active_mask, full_vectors
    from ..estimators.windowed.windows import GrowingWindow
    from ..sim.simulator import simulate

    times_s = tuple(float(T) for T in times_s)
    active = active_mask(estimate_misalignment, estimate_lever_arm, estimate_time_offset)
    names = [n for n, on in zip(PARAM_NAMES, active) if on]
    errs, sigs, obs0 = [], [], None
    for seed in seeds:
        s = simulate(scenario, heading_deg=heading_deg, grade=grade, duration_s=max(times_s), seed=int(seed),
                     imu_samples=imu_samples, **overrides)
        rate = 1.0 / float(np.median(np.diff(s.slave.t_s)))
        n_acc, n_gyro = noise_densities(grade, rate, vrw_mps_rts=overrides.get("vrw_mps_rts"),
                                        arw_rad_rts=overrides.get("arw_rad_rts"))
        data = prepare(s.master, s.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=bool(active[6:].any()))
        truth = np.zeros(N_THETA)
        truth[SLICES["b_a"]] = s.truth.bias_acc_mps2
        truth[SLICES["b_g"]] = s.truth.bias_gyro_radps
        truth[SLICES["mu"]] = np.broadcast_to(overrides.get("misalignment_rad", 0.0), (3,))
        truth[SLICES["r"]] = np.broadcast_to(overrides.get("lever_arm_m", 0.0), (3,))
        truth[12] = overrides.get("time_offset_s", 0.0)
        est = GrowingWindow(data, active)
        e_run, s_run, o_run = [], [], []
        for i, T in enumerate(times_s):
            k = int(min(np.searchsorted(data.t_s, data.t_s[0] + T - 1e-9), len(data.t_s) - 1))
            th = est.update(k)
            if i == len(times_s) - 1:
                th = est.finish()
            val, sig, ok = full_vectors(th, est.obs, active)
            e_run.append((val - truth)[active])
            s_run.append(sig[active])
            o_run.append(ok[active])
        errs.append(e_run)
        sigs.append(s_run)
        obs0 = o_run if obs0 is None else obs0
    return dict(names=names, times_s=times_s, err=np.array(errs), sigma=np.array(sigs), observable=np.array(obs0))
