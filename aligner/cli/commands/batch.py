"""`aligner batch`: every log of a fleet through one estimator and one set of settings.

    aligner batch LOG... [--manifest runs.csv] --out DIR [--all-imus] [--config RUN.toml]
        [--method M] [--set NAME=VALUE ...] [--workers N | --scheduler ADDRESS] [--quiet]

Each log (a PX4 ULog, a DataFlash log, a ROS bag: aligner.io.logs by the file's suffix)
and each CSV pair of the manifest (aligner.evaluation.fleet: columns master, slave,
vehicle, optionally column_map, imu_samples) runs the steps of `aligner estimate` on it
(estimate_job: the same reading, screening, method and settings, so the same numbers),
with --all-imus on every IMU of the log. The jobs run on a local process pool
(--workers, default the number of cores) or a Dask cluster (--scheduler). DIR/logs/
gets one record per log as it finishes (written atomically), DIR/fleet.csv and
DIR/fleet.parquet the fleet table at the end (aligner.core.columns.FLEET_COLUMNS). A
log done before with the same inputs and settings is skipped; a log that fails is
recorded with the message `aligner estimate` gives and the batch goes on; Ctrl-C keeps
every finished log's record. `aligner report DIR` draws the table.
"""
from __future__ import annotations

import sys

from ...core.errors import refuse
from .options import parse_set

#: options of `aligner estimate` that name one log's input or output: a batch takes its logs
#: from the command line and --manifest and writes to --out, so a configuration file naming
#: one of them is refused (every other option of the file applies to every log)
PER_LOG_OPTIONS = ("master", "slave", "log", "out", "series", "plot", "truth", "slave_imu", "json", "force",
                   "all_imus", "quiet")


def register(sub) -> None:
    p = sub.add_parser("batch", help="estimate every log of a fleet and write one fleet table")
    p.add_argument("inputs", nargs="*", metavar="LOG",
                   help="log files (ULog .ulg, DataFlash .bin, ROS bags and ROS 2 bag folders)")
    p.add_argument("--manifest", metavar="runs.csv",
                   help="CSV pairs: a CSV with the columns master, slave, vehicle (optionally column_map, "
                        "imu_samples); paths relative to the manifest")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the batch's folder: DIR/logs/ one record per log, DIR/fleet.csv and DIR/fleet.parquet")
    p.add_argument("--all-imus", action="store_true", help="every IMU of each log (a row each), not only the primary")
    p.add_argument("--config", metavar="RUN.toml", help="options and [settings] for every log (as aligner estimate)")
    p.add_argument("--method", default=None, help="the estimator for every log (default: as aligner estimate)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a setting of the method")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the number of cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask distributed cluster (tcp://host:8786) instead of the local pool")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)


def build_request(args) -> dict:
    """What every log runs with: {"method", "set", "config" (the file's settings),
    "options" (aligner estimate's options from --config), "all_imus"}; ValueError for a
    --set or configuration the method refuses, before any log is read."""
    from ...estimators.estimate import method_function
    from ..config import ConfigSettings, load_config
    from ..main import build_parser
    from .estimate import PATH_OPTIONS, method_settings

    defaults = {k: v for k, v in vars(build_parser("estimate").parse_args(["estimate"])).items()
                if k not in ("func", "command", "config", "list_settings")}
    options: dict = {}
    config = ConfigSettings()
    if args.config:
        file_options, config = load_config(args.config, defaults, PATH_OPTIONS)
        for name, value in file_options.items():
            if name in PER_LOG_OPTIONS:
                raise ValueError(f"{args.config}: key {name!r} names one log's input or output; a batch takes its "
                                 "logs from the command line and --manifest, and writes to --out")
            options[name] = value
    method = args.method or options.pop("method", None)
    options.pop("method", None)
    given = parse_set(args.set)
    if method is not None:
        method_function(method)
        method_settings(method, config, given)       # a --set the method does not have: refused now
    return {"method": method, "set": given, "options": options, "all_imus": bool(args.all_imus),
            "config": {"path": config.path, "common": config.common, "per_method": config.per_method}}


def _namespace(job: dict, request: dict, slave_imu=None):
    from ..main import build_parser

    args = build_parser("estimate").parse_args(["estimate"])
    for name, value in request["options"].items():
        setattr(args, name, value)
    args.method = request["method"]
    args.log, args.master, args.slave = job["log"], job["master"], job["slave"]
    if job["column_map"]:
        args.column_map = job["column_map"]
    if job["imu_samples"]:
        args.imu_samples = job["imu_samples"]
    args.slave_imu = slave_imu
    return args


def _estimate_one(job: dict, request: dict, slave_imu, meta: dict):
    """(result, meta) of one IMU of one log: the steps of `aligner estimate`'s run."""
    from ...core.data import ImuData
    from ...estimators.estimate import default_method, estimate
    from ...evaluation.fleet import motion_summary, start_fields
    from ..config import ConfigSettings
    from .estimate import load_sources, log_notes, method_settings, screen

    args = _namespace(job, request, slave_imu)
    config = ConfigSettings(**request["config"])
    master, slave, notes, _ = load_sources(args)
    master, slave, left_out = screen(args, master, slave, notes)
    method = args.method or default_method(master)[0]
    settings = method_settings(method, config, dict(request["set"]))
    for flag in ("estimate_misalignment", "estimate_lever_arm", "estimate_time_offset"):
        if getattr(args, flag):
            settings[flag] = True
    if args.series_step_s is not None:
        settings["series_step_s"] = args.series_step_s
    res = estimate(master, slave, method=method, **settings)
    if left_out:
        res.extra["left_out"] = [sp.to_dict() for sp in left_out]
    for sentence in log_notes(res, args.log, notes):
        print(f"aligner estimate: {sentence}", file=sys.stderr)   # the record's notes, as estimate says them
    meta = dict(meta)
    if isinstance(slave, ImuData) and slave.t_s.size:
        meta["duration_s"] = float(slave.t_s[-1] - slave.t_s[0])
        meta.update(motion_summary(slave.f_b_mps2, slave.w_ib_b_radps))
        if meta.get("start_unix_s") is None and slave.time_origin_s > 0:
            meta.update(start_fields(float(slave.time_origin_s) + float(slave.t_s[0])))
    elif res.segments:
        meta["duration_s"] = float(res.segments[-1]["end_s"] - res.segments[0]["start_s"])
    return res, meta


def estimate_job(job: dict, request: dict) -> dict:
    """One log of a batch, run in a worker: {"status", "rows" (the fleet table's, one per
    IMU), "results" (each IMU's result dict, or None), "notes" (what `aligner estimate`
    would have said on stderr), "worker" (its process id and peak resident memory so
    far, MB)}. A failure is caught and recorded with the message the command line gives
    for it (aligner.cli.failures); the batch goes on."""
    import contextlib
    import io
    import warnings

    from ...core import columns as C
    from ...evaluation.fleet import STATUS_FAILED, STATUS_OK, failed_row, result_row, settings_hash, start_fields
    from .. import failures

    def say(exc: BaseException) -> str:
        from ...io.output import OutputError

        if isinstance(exc, (ValueError, OutputError, OSError)):
            return failures.message(exc)
        return f"internal error: {failures.summary(exc)}"

    base = {C.FLEET_LOG: job["label"], C.FLEET_VEHICLE: job["vehicle"], C.FLEET_INPUTS_HASH: job["inputs_sha256"],
            C.FLEET_SETTINGS_HASH: settings_hash(request)}
    rows: list[dict] = []
    results: list[dict | None] = []
    buf = io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stderr(buf):
        warnings.simplefilter("always")
        try:
            imus = [{"instance": None, "label": None, "device_id": None, "full_rate": True}]
            if job["log"] is not None:
                from ...io.log_meta import log_meta
                from ...io.logs import list_imus

                meta = log_meta(job["log"])
                if base[C.FLEET_VEHICLE] is None:
                    base[C.FLEET_VEHICLE] = meta["vehicle"]
                base.update(start_fields(meta["start_unix_s"]))
                try:
                    listed = list_imus(job["log"])
                except ValueError:
                    listed = []                  # a ROS bag: its IMU is the topic of --slave-topic
                if request["all_imus"]:
                    if not listed:
                        raise ValueError(f"{job['log']}: --all-imus reads logs that list their IMUs (ULog, "
                                         "DataFlash); a ROS bag's IMU is the topic given with --slave-topic")
                    imus = listed
                elif listed:
                    imus = [dict(next(i for i in listed if i["primary"]), instance=None)]
            for imu in imus:
                meta = dict(base, **{C.FLEET_IMU_DEVICE: None if imu["device_id"] is None else str(imu["device_id"]),
                                     C.FLEET_IMU_LABEL: imu["label"]})
                if not imu["full_rate"]:
                    rows.append(failed_row(meta, f"{imu['label']} is logged at {imu['rate_hz']:.3g} Hz only, not "
                                                 "enough to estimate it sample by sample"))
                    results.append(None)
                    continue
                try:
                    res, meta = _estimate_one(job, request, imu["instance"], meta)
                except Exception as exc:         # this IMU fails, the others go on
                    rows.append(failed_row(meta, say(exc)))
                    results.append(None)
                    continue
                rows.append(result_row(res, meta))
                results.append(res.to_dict())
        except Exception as exc:                 # the log cannot be read at all
            rows = [failed_row(base, say(exc))]
            results = [None]
    import os
    import resource

    worker = {"pid": os.getpid(), "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    status = STATUS_OK if all(r[C.FLEET_STATUS] == STATUS_OK for r in rows) else STATUS_FAILED
    notes = buf.getvalue().splitlines() + [f"warning: {w.message}" for w in caught]
    return {"status": status, "rows": _plain(rows), "results": _plain(results), "notes": notes, "worker": worker}


def _plain(x):
    """JSON-ready: numpy arrays and scalars as lists and numbers, NaN and inf as None."""
    import math

    import numpy as np

    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    return x


def run(args) -> int:
    from ...evaluation.fleet import jobs_from_inputs, jobs_from_manifest, run_batch, write_table
    from ...io.output import check_dir
    from ..progress import CountProgress

    if not args.inputs and not args.manifest:
        raise ValueError("give the logs (files or ROS 2 bag folders) and/or --manifest runs.csv")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if args.scheduler and args.workers is not None:
        refuse("--workers", "with --scheduler: the cluster has its own workers")
    if args.scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ValueError("--scheduler needs Dask's distributed package: pip install 'aligner[fleet]'") from None
    check_dir(args.out, force=True)
    request = build_request(args)
    jobs = jobs_from_inputs(args.inputs) + (jobs_from_manifest(args.manifest) if args.manifest else [])
    seen: dict = {}
    for j in jobs:
        if j.key in seen:
            raise ValueError(f"{j.label}: the same log as {seen[j.key]}; give each log once")
        seen[j.key] = j.label
    bar = None if args.quiet else CountProgress("aligner batch")
    try:
        counts = run_batch(jobs, estimate_job, request, args.out, workers=args.workers, scheduler=args.scheduler,
                           on_progress=bar)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(f"aligner batch: interrupted; the finished logs' records are in {args.out}/logs: run the same command "
              "again to go on from there", file=sys.stderr)
        return 130                               # the shell's code for Ctrl-C, as the other commands give
    rows = write_table(args.out)
    failed = [r for r in rows if r["status"] != "ok"]
    for r in failed:
        print(f"aligner batch: {r['log']}{' ' + r['imu'] if r.get('imu') else ''}: {r['error']}", file=sys.stderr)
    print(f"aligner batch: {counts['done']} log(s) estimated, {counts['failed']} failed, {counts['skipped']} skipped "
          f"(done before); {len(rows)} row(s) in {args.out}/fleet.csv and fleet.parquet", file=sys.stderr)
    return 0
