"""`aligner estimate`: slave IMU biases from a master file and a slave file.

    aligner estimate --master M.csv --slave S.csv [--column-map MAP.toml] [--method differential]
        [--imu-samples instant|mean-prev|mean-next] [--out result.json] [--json]
        [--series series.csv] [--plot DIR] [--truth truth.json] [--set NAME=VALUE ...]
    aligner estimate --log FILE.ulg [--slave-imu N] [--master-imu N | --against-nav] ...
    aligner estimate --log FILE.bin [--slave-imu N] [--master-imu N --method imu] [--attitude ATT|AHR2] ...
    aligner estimate --log BAG --slave-topic T (--master-topic T | --master-odom T |
        --master-pose T --master-twist T) [--origin LAT,LON,H] ...
    aligner estimate --config run.toml [any option]
    aligner estimate --list-settings [METHOD]

A thin layer over aligner.estimate(): stdout gets the summary table; --out writes the
result JSON (docs/formulation.md section 7), --json prints it on stdout instead of the
table, --series the estimate series CSV, --plot the
figures (aligner.results.plots), drawn with the truth of --truth (a truth.json as written by
`aligner simulate`: keys bias_acc_mps2, bias_gyro_radps), which is also compared in the
printed summary. --log reads a PX4 ULog file, an ArduPilot DataFlash log or a ROS bag instead of the two CSVs
(aligner.io.logs); --column-map reads CSVs of any layout (aligner.io.column_map); --config
takes every option and setting from a TOML file (aligner.cli.config). The result JSON
records its provenance (aligner.results.provenance). --set passes a method setting (VALUE is
JSON, else a string), e.g. --set lowpass_tau_s=1.0 --set solve=rootfinder;
--list-settings prints them all (aligner.core.settings). Bad input: exit code 2 and a message
naming the file, column and line. Output paths are checked before any work; an existing
file (or figures in --plot) is overwritten only with --force; every file is written
atomically (aligner.io.output).
"""
from __future__ import annotations

import sys
from pathlib import Path

from ...core.columns import IMU_SAMPLES, INSTANT
from ...core.errors import did_you_mean, near_names
from ...estimators.estimate import known_methods, method_function
from ...estimators.registry import format_settings, settings_class
from ...io.logs import is_dataflash, is_ulog, read_log
from ...io.output import check_outputs, staged_outputs
from ...results.plots import write_figures
from ...results.provenance import provenance
from ...results.report import format_result
from ..config import ConfigSettings, known_settings, load_config
from ..main import build_parser
from ..progress import ProgressBar
from .options import parse_set, refuse


def register(sub) -> None:
    p = sub.add_parser("estimate", help="estimate the slave IMU's biases from master and slave files")
    p.add_argument("--master", help="master CSV (navigation solution, optionally its IMU)")
    p.add_argument("--slave", help="slave IMU CSV")
    p.add_argument("--list-settings", nargs="?", const="", default=None, metavar="METHOD",
                   help="print every setting of METHOD (default: of every method) with its unit, default, "
                        "allowed values and meaning, and exit")
    _add_log_options(p)
    p.add_argument("--method", default=None,
                   help=f"estimator (known: {', '.join(known_methods())}); default: imu when the "
                        "master file has its IMU columns (the direct regression, fastest), else differential")
    p.add_argument("--imu-samples", default=None, choices=IMU_SAMPLES,
                   help="what an IMU sample means, for both IMUs (default instant)")
    p.add_argument("--out", help="write the result JSON here (without it, or --json, the JSON is not written)")
    p.add_argument("--json", action="store_true",
                   help="print the result JSON on stdout instead of the summary table")
    p.add_argument("--series", help="write the estimate series CSV here")
    p.add_argument("--plot", metavar="DIR", help="write the figures (PNG) to DIR")
    p.add_argument("--truth", help="truth.json (from `aligner simulate`) to compare with and plot")
    p.add_argument("--force", action="store_true",
                   help="overwrite existing output files (--out, --series, figures in --plot)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a setting of the method, e.g. --set lowpass_tau_s=1.0")
    p.add_argument("--estimate-misalignment", action="store_true",
                   help="also estimate the mounting misalignment (methods that can)")
    p.add_argument("--estimate-lever-arm", action="store_true",
                   help="also estimate the lever arm (methods that can)")
    p.add_argument("--estimate-time-offset", action="store_true",
                   help="also estimate the slave's time offset (methods that can)")
    p.add_argument("--series-step-s", type=float, default=None, metavar="S",
                   help="one row of the estimate series every S seconds (the series_step_s setting; default: "
                        "every row for records of up to 60,000 epochs, else at most 20,000 rows)")
    p.add_argument("--keep-clipped", action="store_true",
                   help="use saturated samples and the span after a crash too (by default they are found, left "
                        "out and listed in the result's extra.left_out: aligner.records.saturation)")
    p.add_argument("--all-imus", action="store_true",
                   help="with --log: every IMU of the log against the navigation solution and against the primary, "
                        "in one table (or one JSON with --json / --out); an IMU that stands out is named")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (shown on stderr when an estimate runs longer than a few seconds)")
    p.set_defaults(func=run)


#: an estimate shows its progress bar once it has run this long, s
PROGRESS_DELAY_S = 3.0
#: --plot: the IMU figure needs the samples in memory; a slave CSV up to this size (bytes,
#: about 300,000 rows) is read whole for it, a larger one gets no IMU figure
PLOT_IMU_MAX_BYTES = 50_000_000


#: options whose values are paths (resolved against a configuration file's folder).
PATH_OPTIONS = ("master", "slave", "log", "column_map", "out", "series", "plot", "truth")


def _add_log_options(p) -> None:
    """The options for logs, column maps and configuration files (formats in docs/formats.md)."""
    p.add_argument("--column-map", metavar="MAP.toml",
                   help="read --master and --slave through a column map: names, units, time, axes")
    p.add_argument("--log", metavar="FILE",
                   help="a PX4 ULog file (.ulg), an ArduPilot DataFlash log (.bin) or a ROS 1 / ROS 2 bag, "
                        "instead of --master and --slave")
    g = p.add_argument_group("ULog (--log FILE.ulg) and DataFlash (--log FILE.bin)")
    g.add_argument("--slave-imu", type=int, metavar="N",
                   help="slave IMU instance N (ULog: vehicle_imu, or sensor_gyro + sensor_accel; default "
                        "sensor_combined. DataFlash: 0 = IMU, 1 = IMU2 or IMU[1], ...; default 0)")
    g.add_argument("--master-imu", type=int, metavar="N",
                   help="master carries IMU instance N too (IMU-to-IMU: with --method imu, slave minus master)")
    g.add_argument("--against-nav", action="store_true",
                   help="master is the autopilot's navigation solution alone (the default without --master-imu)")
    g.add_argument("--nav", choices=("local", "global"), default=None,
                   help="position from vehicle_local_position (default) or vehicle_global_position")
    g.add_argument("--stretch", choices=("longest", "last"), default=None,
                   help="which valid, reset-free stretch of the log to use (default longest)")
    g.add_argument("--gaps", choices=("fill", "error"), default=None,
                   help="IMU drop-outs: bridge them as every record's are and count them in the result (default) or refuse the log")
    g.add_argument("--attitude", choices=("ATT", "AHR2"), default=None,
                   help="DataFlash only: the master's attitude from ATT (the active EKF's, default) or AHR2 (the backup DCM's)")
    g = p.add_argument_group("ROS bag (--log BAG)")
    g.add_argument("--slave-topic", metavar="T", help="slave sensor_msgs/Imu topic")
    g.add_argument("--master-topic", metavar="T", help="master sensor_msgs/Imu topic (IMU-to-IMU)")
    g.add_argument("--master-odom", metavar="T", help="master nav_msgs/Odometry topic")
    g.add_argument("--master-pose", metavar="T", help="master geometry_msgs/PoseStamped topic (with --master-twist)")
    g.add_argument("--master-twist", metavar="T", help="master geometry_msgs/TwistStamped topic")
    g.add_argument("--twist-frame", choices=("body", "world"), default=None,
                   help="frame of --master-twist: body FLU (default) or world ENU")
    g.add_argument("--origin", metavar="LAT,LON,H",
                   help="geodetic origin of the bag's world frame: latitude, longitude deg, height m")
    p.add_argument("--config", metavar="RUN.toml",
                   help="take options and [settings] from a TOML file (the command line wins)")


def _option_defaults() -> dict:
    """Every option of the command and its default (the keys a configuration file may use)."""
    d = vars(build_parser("estimate").parse_args(["estimate"]))
    return {k: v for k, v in d.items() if k not in ("func", "command", "config", "list_settings")}


def _parse_option(name: str, value):
    """A configuration file's value of option `name` as the command line reads it (its
    type and choices): ValueError with argparse's reason when it cannot."""
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            parsed = build_parser("estimate").parse_args(["estimate", "--" + name.replace("_", "-"), str(value)])
    except SystemExit:
        reason = (err.getvalue().strip().splitlines() or [""])[-1].partition("error: ")[2]
        raise ValueError(reason or f"not a value of --{name.replace('_', '-')}: {value!r}") from None
    return getattr(parsed, name)


def _apply_config(args):
    """Fill the options not given on the command line from --config; return its settings
    (an aligner.cli.config.ConfigSettings, empty without --config)."""
    if not args.config:
        return ConfigSettings()

    defaults = _option_defaults()
    options, settings = load_config(args.config, defaults, PATH_OPTIONS, parse=_parse_option)
    for name, value in options.items():
        if getattr(args, name) == defaults[name]:
            setattr(args, name, value)
    return settings


def _check_sources(args) -> None:
    csv = args.master is not None or args.slave is not None
    if args.log is not None and csv:
        refuse("--log", "with --master / --slave: give one or the other")
    if args.log is None and not (args.master and args.slave):
        raise ValueError("give --master and --slave (CSV files), or --log (a ULog file or ROS bag)")
    if args.column_map and args.log:
        refuse("--column-map", "to --log (it maps CSV columns)")
    if args.against_nav and args.master_imu is not None:
        refuse("--against-nav", "with --master-imu: the master is either the navigation solution or an IMU")
    if args.against_nav and not (args.log and (is_ulog(args.log) or is_dataflash(args.log))):
        refuse("--against-nav", "without a ULog file or DataFlash log (--log FILE.ulg or FILE.bin)")


def _origin(text):
    if text is None or isinstance(text, (list, tuple)):
        return text
    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise ValueError(f"--origin expects LAT,LON,H (deg, deg, m), got {text!r}")
    return vals


#: the log readers' keywords as a user of the command line types them
_LOG_OPTION_NAMES = {k: "--" + k.replace("_", "-") for k in (
    "imu_samples", "slave_imu", "master_imu", "nav", "gaps", "stretch", "slave_topic", "master_topic", "master_odom",
    "master_pose", "master_twist", "twist_frame", "origin", "attitude")}


def load_sources(args):
    """(master, slave, notes, inputs) as the options say: CSVs (handles of an
    aligner.records.chunks.CsvRecord), a column map, or a log (both in memory)."""
    if args.log is not None:
        rec = read_log(args.log, imu_samples=args.imu_samples, slave_imu=args.slave_imu,
                       master_imu=args.master_imu, nav=args.nav, gaps=args.gaps, stretch=args.stretch,
                       slave_topic=args.slave_topic, master_topic=args.master_topic,
                       master_odom=args.master_odom, master_pose=args.master_pose,
                       master_twist=args.master_twist, twist_frame=args.twist_frame,
                       origin=_origin(args.origin), attitude=args.attitude, option_names=_LOG_OPTION_NAMES)
        notes = dict(rec.notes)
        if getattr(rec, "clips", None):
            notes["clips"] = rec.clips       # taken out again by screen(), never written
        return rec.master, rec.slave, notes, {"log": args.log}
    inputs = {"master": args.master, "slave": args.slave, "column_map": args.column_map}
    if args.column_map:
        from ...io.column_map import read_pair

        master, slave = read_pair(args.master, args.slave, args.column_map, imu_samples=args.imu_samples)
        return master, slave, {}, inputs
    # two CSV files: read a window at a time by the estimate (aligner.records.chunks), never whole
    from ...records.chunks import CsvRecord

    record = CsvRecord(args.master, args.slave, args.imu_samples or INSTANT)
    return record.master, record.slave, {}, inputs


def method_settings(method: str, config, given: dict) -> dict:
    """The settings `method` runs with: the configuration file's (aligner.cli.config:
    [settings], then [settings.METHOD]), then the --set NAME=VALUE `given`. A --set name
    that is no setting of the method is refused as typed, with the near names."""
    settings = config.for_method(method)
    known = known_settings()
    names = known.get(method)
    for name in given:
        if names is not None and name not in names:
            having = sorted(m for m, n in known.items() if name in n)
            also = f" (a setting of {', '.join(having)})" if having else ""
            near = did_you_mean(name, names)
            if not (having or near):      # a misspelling of another method's setting
                other = {n for m, ns in known.items() if m != method and ns for n in ns}
                hits = near_names(name, other)
                if hits:
                    owners = sorted(m for m, ns in known.items() if ns and hits[0] in ns)
                    near = f" (did you mean {hits[0]!r}, a setting of {', '.join(owners)}?)"
            raise ValueError(f"--set {name}: no setting of method {method}{also}"
                             f"{near}; `aligner estimate --list-settings {method}` lists them")
    settings.update(given)
    return settings


def list_settings(method: str) -> int:
    if method:
        method_function(method)          # an unknown method: ValueError listing the known
    names = [method] if method else [m for m in known_methods() if settings_class(m) is not None]
    print("\n\n".join(format_settings(m) for m in names))
    return 0


def _in_memory_for_plot(master, slave):
    """The master and slave as data for the IMU figure: a CSV record read whole when the
    slave file is at most PLOT_IMU_MAX_BYTES, else (None, None) with a note (no IMU
    figure)."""
    import os

    from ...records.chunks import CsvSource

    if not isinstance(master, CsvSource):
        return master, slave
    if os.path.getsize(slave.source) <= PLOT_IMU_MAX_BYTES:
        return master.record.load()
    print(f"aligner estimate: no IMU figure: {slave.source} is over {PLOT_IMU_MAX_BYTES / 1e6:.0f} MB "
          "(the figure needs the record in memory)", file=sys.stderr)
    return None, None


#: a CSV pair is screened for saturated and crash spans when its slave file is at most
#: this size (bytes, about 300,000 rows): it is read whole for it; a larger one is not
SCREEN_MAX_BYTES = PLOT_IMU_MAX_BYTES


def screen(args, master, slave, notes, *, say_now: bool = True):
    """(master, slave, spans): the record without its saturated and crash spans
    (aligner.records.saturation), the log's clip counters used where the reader gave
    them; --keep-clipped: unchanged, no spans. say_now: print what was left out at once
    (else the caller says it with left_out_sentence, once the estimate is made: a run
    refused later prints its refusal alone)."""
    import os

    from ...estimators.from_log import screen as screen_record
    from ...records.chunks import CsvSource

    clips = notes.pop("clips", {}) if isinstance(notes, dict) else {}
    if args.keep_clipped:
        return master, slave, []
    if isinstance(master, CsvSource):
        if os.path.getsize(slave.source) > SCREEN_MAX_BYTES:
            print(f"aligner estimate: {slave.source} is over {SCREEN_MAX_BYTES / 1e6:.0f} MB: not screened for "
                  "saturated or crash spans (they need the record in memory)", file=sys.stderr)
            return master, slave, []
        master, slave = master.record.load()
    master, slave, spans = screen_record(master, slave, clips)
    if spans and say_now:
        print(f"aligner estimate: {left_out_sentence(spans)}", file=sys.stderr)
    return master, slave, spans


def left_out_sentence(spans) -> str:
    """What `aligner estimate` says of the saturated and crash spans it left out."""
    from ...records.saturation import describe

    return f"{describe(spans)} (the result's extra.left_out; --keep-clipped uses them)"


def log_notes(res, log, notes) -> list[str]:
    """Put what reading the log noted into the result (aligner.estimators.from_log.
    add_log_notes, as aligner.estimate_log does) and return the sentences `aligner
    estimate` says about it on stderr; nothing for CSV inputs (log None)."""
    if log is None:
        return []
    # the log readers (and the scipy.interpolate they load) only for a log
    from ...estimators.from_log import add_log_notes
    from ...io.ulog import stretch_sentence

    add_log_notes(res, log, notes)
    if is_dataflash(log):
        return [stretch_sentence(notes["stretch"])]
    if not is_ulog(log):
        return []
    said = [notes["nav"][key] for key in ("horizontal_reference_note", "position_note") if key in notes["nav"]]
    return said + [stretch_sentence(notes["stretch"])]


def run(args) -> int:
    from ...estimators.estimate import default_method, estimate, method_function
    from ...io.truth import load_truth

    if args.list_settings is not None:
        return list_settings(args.list_settings)
    config = _apply_config(args)
    given = parse_set(args.set)
    if args.method is not None:
        method_function(args.method)     # an unknown method: refused before any file is read
        settings = method_settings(args.method, config, given)
    _check_sources(args)
    check_outputs((args.out, args.series), ((args.plot, "*.png"),), force=args.force,
                  inputs=(args.master, args.slave, args.log, args.column_map, args.config, args.truth))
    truth = load_truth(args.truth) if args.truth else None
    if args.all_imus:
        from .all_imus import run_all_imus

        return run_all_imus(args, config, given, method_settings, screen)
    master, slave, notes, inputs = load_sources(args)
    master, slave, left_out = screen(args, master, slave, notes, say_now=False)
    method = args.method
    said = []      # what the run says of its input, printed once the estimate is made
    if method is None:
        method, why = default_method(master)
        said.append(f"method {method} ({why}; --method to choose)")
        settings = method_settings(method, config, given)
    if left_out:
        said.append(left_out_sentence(left_out))
    for flag in ("estimate_misalignment", "estimate_lever_arm", "estimate_time_offset"):
        if getattr(args, flag):
            settings[flag] = True
    if args.series_step_s is not None:
        settings["series_step_s"] = args.series_step_s
    bar = None if args.quiet else ProgressBar("estimate", delay_s=PROGRESS_DELAY_S)
    try:
        res = estimate(master, slave, method=method, progress=bar, **settings)
        if bar is not None:
            bar.done()
    finally:
        if bar is not None:
            bar.close()
    if left_out:
        res.extra["left_out"] = [sp.to_dict() for sp in left_out]
    for sentence in said + log_notes(res, args.log, notes):
        print(f"aligner estimate: {sentence}", file=sys.stderr)
    if res.gaps:
        from ...records.gaps import describe_counts, gap_counts

        print(f"aligner estimate: {describe_counts(gap_counts(res.gaps))} (the result's gaps and gap_counts)",
              file=sys.stderr)
    options = {k: v for k, v in vars(args).items() if k not in ("func", "command", "set")}
    inputs.update(config=args.config, truth=args.truth)
    res.provenance = provenance(inputs, {"options": options, "method_settings": res.settings})
    with staged_outputs() as stage:      # every output appears, or none does
        if args.out:
            res.save_json(stage.file(args.out))
        if args.series:
            res.save_series(stage.file(args.series))
        if args.plot:
            master, slave = _in_memory_for_plot(master, slave)
            paths = write_figures(stage.folder(args.plot), res, master, slave, truth,
                                  label=Path(args.slave or args.log).name)
    if args.plot:
        print(f"wrote {len(paths)} figures to {args.plot}", file=sys.stderr)
    if args.json:
        print(res.to_json())
    else:
        print(format_result(res, truth))
        if not args.out:
            print("aligner estimate: the result JSON was not written: --out FILE writes it, --json prints it",
                  file=sys.stderr)
    return 0
