"""A fleet of logs: the jobs of `aligner batch`, their execution, resumption and the fleet table.

    jobs = jobs_from_inputs(paths) + jobs_from_manifest("runs.csv")
    request_hash = settings_hash(request)
    run_batch(jobs, work, request, out_dir, workers=2)      # or scheduler="tcp://host:8786"
    write_table(out_dir)                                    # DIR/fleet.csv and DIR/fleet.parquet

A job is one log (a ULog / DataFlash file, a ROS bag) or one CSV pair of a manifest.
`work(job, request) -> record` (the command line's: it runs `aligner estimate`'s steps)
is run on a local process pool or a Dask distributed cluster; this process writes each
finished job's record atomically to DIR/logs/<key>.json (aligner.io.output.atomic_file),
so that an interrupted batch leaves every finished log and nothing half-written. A record
holds the job, its inputs' sha256 and the settings hash: a job whose record has the same
hashes and status "ok" is skipped when the batch runs again (a failed one is tried
again). The fleet table is made from every record in DIR/logs, so a folder collects the
logs of several batches.

The manifest (CSV): columns master, slave, vehicle (required), column_map, imu_samples
(optional); relative paths are taken from the manifest's folder. A bad line is refused
with an InputError naming the manifest, the column and the line.
"""
from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import json
import math
import os
import re
import signal
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from .. import __version__
from ..core import columns as C
from ..core.errors import InputError, did_you_mean
from ..results.provenance import sha256_file

#: the folder of DIR holding one record per log
LOGS_FOLDER = "logs"
FLEET_CSV = "fleet.csv"
FLEET_PARQUET = "fleet.parquet"
MANIFEST_REQUIRED = ("master", "slave", "vehicle")
MANIFEST_OPTIONAL = ("column_map", "imu_samples")
STATUS_OK, STATUS_FAILED = "ok", "failed"


@dataclass(frozen=True)
class Job:
    """One log of a batch. label: how the user names it (the log's path as given, or
    "runs.csv line 3"); key: a file name unique in the batch; log or (master, slave,
    column_map, imu_samples) its inputs; vehicle: the manifest's, else None (the log's
    own system id is used); inputs_sha256: sha256 over its input files' bytes."""

    key: str
    label: str
    log: str | None = None
    master: str | None = None
    slave: str | None = None
    column_map: str | None = None
    imu_samples: str | None = None
    vehicle: str | None = None
    inputs_sha256: str = ""


def _key(label: str, ident: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", label)[-60:].strip("._") or "log"
    return f"{stem}-{hashlib.sha256(ident.encode()).hexdigest()[:10]}"


def inputs_hash(paths) -> str:
    """sha256 over the bytes of the files (a folder: every file in it, by relative path)."""
    h = hashlib.sha256()
    for path in paths:
        if path is None:
            h.update(b"-")
            continue
        p = Path(path)
        files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
        for f in files:
            h.update(str(f.relative_to(p) if p.is_dir() else f.name).encode())
            h.update(sha256_file(f).encode())
    return h.hexdigest()


def jobs_from_inputs(paths) -> list[Job]:
    """A job per log path (a file, or a ROS 2 bag folder); FileNotFoundError naming a missing one."""
    jobs = []
    for path in paths:
        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(f"{path}: no such log file or folder")
        jobs.append(Job(key=_key(p.name, str(p.resolve())), label=str(path), log=str(path),
                        inputs_sha256=inputs_hash([p])))
    return jobs


def jobs_from_manifest(path) -> list[Job]:
    """A job per data line of the manifest (module docstring); InputError naming the
    manifest, its column and its line for a missing column, an empty cell, a missing
    file or an unknown imu_samples."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{path}: no such manifest file")
    folder = p.parent
    with open(p, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        for name in MANIFEST_REQUIRED:
            if name not in header:
                raise InputError(str(path), name, 0, f"missing; a manifest has the columns "
                                 f"{', '.join(MANIFEST_REQUIRED)} (and optionally {', '.join(MANIFEST_OPTIONAL)})")
        for name in header:
            if name not in MANIFEST_REQUIRED + MANIFEST_OPTIONAL:
                raise InputError(str(path), name, 0, "no column of a manifest"
                                 f"{did_you_mean(name, MANIFEST_REQUIRED + MANIFEST_OPTIONAL)}; the columns: "
                                 f"{', '.join(MANIFEST_REQUIRED + MANIFEST_OPTIONAL)}")
        jobs = []
        for row_no, raw in enumerate(reader, start=1):
            row = {(k or "").strip(): (v or "").strip() for k, v in raw.items() if k is not None}
            if None in raw:
                raise InputError(str(path), None, row_no, f"{len(header) + len(raw[None])} cells, the header has "
                                 f"{len(header)}")
            if not any(row.values()):
                continue
            files = {}
            for name in ("master", "slave", "column_map"):
                text = row.get(name, "")
                if not text:
                    if name == "column_map":
                        continue
                    raise InputError(str(path), name, row_no, "empty; give the file's path")
                f = Path(text) if Path(text).is_absolute() else folder / text
                if not f.is_file():
                    raise InputError(str(path), name, row_no, f"no such file {text!r} (looked for {str(f)!r})")
                files[name] = str(f)
            if not row.get("vehicle"):
                raise InputError(str(path), "vehicle", row_no, "empty; name the vehicle the record comes from")
            samples = row.get("imu_samples") or None
            if samples is not None and samples not in C.IMU_SAMPLES:
                raise InputError(str(path), "imu_samples", row_no, f"{samples!r} is none of "
                                 f"{', '.join(C.IMU_SAMPLES)}{did_you_mean(samples, C.IMU_SAMPLES)}")
            label = f"{path} line {row_no + 1}"
            ident = "|".join([str(Path(files["master"]).resolve()), str(Path(files["slave"]).resolve()),
                              str(files.get("column_map", "")), samples or "", row["vehicle"]])
            jobs.append(Job(key=_key(f"{row['vehicle']}_{Path(files['slave']).stem}", ident), label=label,
                            master=files["master"], slave=files["slave"], column_map=files.get("column_map"),
                            imu_samples=samples, vehicle=row["vehicle"],
                            inputs_sha256=inputs_hash([files["master"], files["slave"], files.get("column_map")])))
    if not jobs:
        raise InputError(str(path), None, None, "no data line: one line per record (master, slave, vehicle)")
    return jobs


def settings_hash(request: dict) -> str:
    """sha256 of the canonical JSON of what a batch runs every log with (method, settings, options)."""
    return hashlib.sha256(json.dumps(request, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------- rows of the table
def motion_summary(f_b_mps2, w_ib_b_radps) -> dict:
    """The table's motion columns from a record's slave samples (N, 3) arrays: RMS of
    |w_ib^b| (rad/s) and standard deviation of |f_b| (m/s^2)."""
    import numpy as np

    w = np.linalg.norm(np.asarray(w_ib_b_radps, float), axis=1)
    f = np.linalg.norm(np.asarray(f_b_mps2, float), axis=1)
    return {C.FLEET_MOTION[0]: float(np.sqrt(np.mean(w ** 2))) if w.size else None,
            C.FLEET_MOTION[1]: float(np.std(f)) if f.size else None}


def start_fields(start_unix_s: float | None) -> dict:
    if start_unix_s is None or not math.isfinite(start_unix_s):
        return {C.FLEET_START: None, C.FLEET_START_UNIX: None}
    t = _dt.datetime.fromtimestamp(float(start_unix_s), _dt.timezone.utc)
    return {C.FLEET_START: t.isoformat(timespec="seconds").replace("+00:00", "Z"),
            C.FLEET_START_UNIX: float(start_unix_s)}


def _number(x):
    x = float(x)
    return x if math.isfinite(x) else None


def result_row(res, meta: dict) -> dict:
    """A row of the table from an EstimateResult and the log's meta (the FLEET_* keys
    the result does not hold: log, vehicle, IMU, start, duration, motion, hashes)."""
    row: dict = {c: None for c in C.FLEET_COLUMNS}
    row.update({k: v for k, v in meta.items() if k in row})
    bias = list(res.bias_acc_mps2) + list(res.bias_gyro_radps)
    sigma = list(res.sigma_bias_acc_mps2) + list(res.sigma_bias_gyro_radps)
    row.update({c: _number(v) for c, v in zip(C.SERIES_BIAS, bias)})
    row.update({c: _number(v) for c, v in zip(C.SERIES_SIGMA, sigma)})
    obs = list(res.observable.get(C.OBSERVABLE_BIAS_ACC, [None] * 3)) + \
        list(res.observable.get(C.OBSERVABLE_BIAS_GYRO, [None] * 3))
    row.update({c: (None if v is None else bool(v)) for c, v in zip(C.FLEET_OBSERVABLE, obs)})
    instability = getattr(res, "bias_instability", None)
    row[C.FLEET_BIAS_INSTABILITY] = json.dumps(instability, sort_keys=True, default=str) if instability else None
    consistent = (res.consistency or {}).get("consistent")
    row[C.FLEET_CONSISTENT] = None if consistent is None else bool(consistent)
    row[C.FLEET_METHOD] = res.method
    row[C.FLEET_VERSION] = __version__
    row[C.FLEET_STATUS] = STATUS_OK
    return row


def failed_row(meta: dict, error: str) -> dict:
    row: dict = {c: None for c in C.FLEET_COLUMNS}
    row.update({k: v for k, v in meta.items() if k in row})
    row.update({C.FLEET_VERSION: __version__, C.FLEET_STATUS: STATUS_FAILED, C.FLEET_ERROR: error})
    return row


# ---------------------------------------------------------------- records on disk
def record_path(out_dir, job: Job) -> Path:
    return Path(out_dir) / LOGS_FOLDER / f"{job.key}.json"


def read_record(path) -> dict | None:
    """A job's record, or None when it is missing or unreadable (then the job runs again)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_done(out_dir, job: Job, settings_sha256: str) -> bool:
    """True when the job's record says it finished with these inputs and settings."""
    rec = read_record(record_path(out_dir, job))
    return (rec is not None and rec.get("status") == STATUS_OK and rec.get("inputs_sha256") == job.inputs_sha256
            and rec.get("settings_sha256") == settings_sha256)


def write_record(out_dir, job: Job, record: dict) -> Path:
    """The job's record written atomically (all of it appears, or none)."""
    from ..io.output import write_text

    path = record_path(out_dir, job)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return path


def job_dict(job: Job) -> dict:
    return asdict(job)


# ---------------------------------------------------------------- execution
def _ignore_interrupt() -> None:
    # a pool worker: Ctrl-C (sent to the whole process group) is this process's to handle;
    # the parent stops the batch and ends its workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_batch(jobs: list[Job], work, request: dict, out_dir, *, workers: int | None = None, scheduler=None,
              on_progress=None) -> dict:
    """Run `work(job_dict, request) -> record` over the jobs not done yet (is_done), on a
    local process pool of `workers` processes (default os.cpu_count()) or on a Dask
    cluster (scheduler: an address "tcp://host:port" or a distributed.Client); write each
    record as it arrives. on_progress(done, failed, remaining, skipped, elapsed_s) is
    called in this process after each. Returns {"done", "failed", "skipped"} counts. On
    Ctrl-C the records written stay, the pending jobs are cancelled, the running ones
    ended, and KeyboardInterrupt is raised."""
    sha = settings_hash(request)
    todo = [j for j in jobs if not is_done(out_dir, j, sha)]
    counts = {"done": 0, "failed": 0, "skipped": len(jobs) - len(todo)}
    start = time.monotonic()

    def keep(job: Job, record: dict) -> None:
        record.update(inputs_sha256=job.inputs_sha256, settings_sha256=sha, job=job_dict(job))
        write_record(out_dir, job, record)
        counts["failed" if record["status"] == STATUS_FAILED else "done"] += 1
        if on_progress is not None:
            on_progress(counts["done"], counts["failed"], len(todo) - counts["done"] - counts["failed"],
                        counts["skipped"], time.monotonic() - start)

    if on_progress is not None:
        on_progress(0, 0, len(todo), counts["skipped"], 0.0)
    if not todo:
        return counts
    if scheduler is None:
        _run_pool(todo, work, request, workers, keep)
    else:
        _run_dask(todo, work, request, scheduler, keep)
    return counts


def _run_pool(todo, work, request, workers, keep) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")        # one process per core: one BLAS thread each
    n = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    before = {p.pid for p in mp.active_children()}
    # spawn: fresh interpreters (no forked BLAS/CasADi thread state), importing `work` by name
    pool = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=_ignore_interrupt)
    futures = {pool.submit(work, job_dict(j), request): j for j in todo}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                keep(futures[f], f.result())
    except BaseException:
        # the pool cancels its pending jobs itself (cancel_futures): a future cancelled here
        # instead would make the pool's own thread fail with a traceback (InvalidStateError)
        # when it then marks the jobs of the ended workers broken
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in mp.active_children():      # the pool's workers: their jobs' records are not written
            if proc.pid not in before:
                proc.terminate()
        raise
    pool.shutdown()


def _run_dask(todo, work, request, scheduler, keep) -> None:
    from distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = [client.submit(work, job_dict(j), request, pure=False) for j in todo]
        by_key = {f.key: j for f, j in zip(futures, todo)}
        try:
            for f in as_completed(futures):
                keep(by_key[f.key], f.result())
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        if client is not scheduler:
            client.close()


# ---------------------------------------------------------------- the table
def table_rows(out_dir) -> list[dict]:
    """Every row of every record in DIR/logs, in a fixed order (row_order)."""
    rows = []
    for path in sorted((Path(out_dir) / LOGS_FOLDER).glob("*.json")):
        rec = read_record(path)
        if rec is None:
            continue
        rows.extend(rec.get("rows", []))
    return sorted(rows, key=row_order)


def _natural(text) -> list:
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", str(text or "")) if t]


def row_order(row: dict) -> tuple:
    """The table's order: vehicle, start time (logs without a clock last), log, IMU;
    numbers in names in numeric order ("line 9" before "line 10")."""
    t = row.get(C.FLEET_START_UNIX)
    return (_natural(row.get(C.FLEET_VEHICLE)), t is None, t or 0.0, _natural(row.get(C.FLEET_LOG)),
            _natural(row.get(C.FLEET_IMU_DEVICE)), _natural(row.get(C.FLEET_IMU_LABEL)))


def _arrow_table(rows: list[dict]):
    import pyarrow as pa

    types = {C.FLEET_DURATION: pa.float64(), C.FLEET_START_UNIX: pa.float64(), C.FLEET_CONSISTENT: pa.bool_()}
    types.update({c: pa.float64() for c in C.SERIES_BIAS + C.SERIES_SIGMA + C.FLEET_MOTION})
    types.update({c: pa.bool_() for c in C.FLEET_OBSERVABLE})
    schema = pa.schema([(c, types.get(c, pa.string())) for c in C.FLEET_COLUMNS])
    data = {c: [r.get(c) for r in rows] for c in C.FLEET_COLUMNS}
    for c in C.FLEET_COLUMNS:
        if types.get(c, pa.string()) == pa.string():
            data[c] = [None if v is None else str(v) for v in data[c]]
    return pa.table(data, schema=schema)


def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)           # every digit: the table reads back to the same numbers
    return str(v)


def write_table(out_dir) -> list[dict]:
    """DIR/fleet.csv and DIR/fleet.parquet from the records (both appear together, or
    neither); the rows."""
    import io

    import pyarrow.parquet as pq

    from ..io.output import staged_outputs

    rows = table_rows(out_dir)
    text = io.StringIO()
    w = csv.writer(text, lineterminator="\n")
    w.writerow(C.FLEET_COLUMNS)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in C.FLEET_COLUMNS])
    table = _arrow_table(rows)
    with staged_outputs() as stage:
        with open(stage.file(Path(out_dir) / FLEET_CSV), "w", encoding="utf-8", newline="") as fh:
            fh.write(text.getvalue())
        pq.write_table(table, stage.file(Path(out_dir) / FLEET_PARQUET))
    return rows


def read_table(out_dir) -> list[dict]:
    """The rows of DIR/fleet.csv with the numbers and flags typed (empty cells None)."""
    p = Path(out_dir) / FLEET_CSV
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no fleet table; `aligner batch ... --out {out_dir}` makes it")
    floats = set(C.SERIES_BIAS + C.SERIES_SIGMA + C.FLEET_MOTION + (C.FLEET_DURATION, C.FLEET_START_UNIX))
    bools = set(C.FLEET_OBSERVABLE + (C.FLEET_CONSISTENT,))
    rows = []
    with open(p, newline="", encoding="utf-8") as fh:
        for line, raw in enumerate(csv.DictReader(fh), start=2):
            row: dict = {}
            for k, v in raw.items():
                if v == "" or v is None:
                    row[k] = None
                elif k in floats:
                    try:
                        row[k] = float(v)
                    except ValueError:
                        raise InputError(str(p), k, line - 1, f"{v!r} is not a number") from None
                elif k in bools:
                    row[k] = v == "true"
                else:
                    row[k] = v
            rows.append(row)
    return rows
