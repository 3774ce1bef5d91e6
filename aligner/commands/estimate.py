"""`aligner estimate`: slave IMU biases from a master file and a slave file.

    aligner estimate --master M.csv --slave S.csv [--method differential]
        [--imu-samples instant|mean-prev|mean-next] [--out result.json]
        [--series series.csv] [--plot DIR] [--truth truth.json] [--set NAME=VALUE ...]
    aligner estimate --list-settings [METHOD]

A thin layer over aligner.estimate(): --out writes the result JSON (formulation.md
section 7; without --out it goes to stdout), --series the estimate series CSV, --plot the
figures (aligner.plots), drawn with the truth of --truth (a truth.json as written by
`aligner simulate`: keys bias_acc_mps2, bias_gyro_radps), which is also compared in the
printed summary. --set passes a method setting (VALUE is JSON, else a string), e.g.
--set lowpass_tau_s=1.0 --set solve=rootfinder; --list-settings prints them all
(aligner.settings). Bad input: exit code 2 and a message naming the file, column and
line. Output paths are checked before any work; an existing file (or figures in --plot)
is overwritten only with --force; every file is written atomically (aligner.output).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..columns import IMU_SAMPLES, RESULT_BIAS_ACC, RESULT_BIAS_GYRO
from ..output import atomic_dir, check_outputs
from .options import parse_set


def register(sub) -> None:
    from ..estimate import known_methods

    p = sub.add_parser("estimate", help="estimate the slave IMU's biases from master and slave files")
    p.add_argument("--master", help="master CSV (navigation solution, optionally its IMU); required")
    p.add_argument("--slave", help="slave IMU CSV; required")
    p.add_argument("--list-settings", nargs="?", const="", default=None, metavar="METHOD",
                   help="print every setting of METHOD (default: of every method) with its unit, default, "
                        "allowed values and meaning, and exit")
    p.add_argument("--method", default=None,
                   help=f"estimator (known: {', '.join(known_methods())}); default: imu when the "
                        "master file has its IMU columns (the direct regression, fastest), else differential")
    p.add_argument("--imu-samples", default=None, choices=IMU_SAMPLES,
                   help="what an IMU sample means, for both IMUs (default instant)")
    p.add_argument("--out", help="write the result JSON here (default: print it)")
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
    p.set_defaults(func=run)


def summary(res, truth: dict | None = None) -> str:
    """A few lines: estimate, sigma (and truth, error) per bias axis."""
    rows = [f"method {res.method}: bias estimates, body axes x y z"]
    for name, val, sig, key, unit, fac in (
            ("accelerometer", res.bias_acc_mps2, res.sigma_bias_acc_mps2, RESULT_BIAS_ACC, "m/s^2", 1.0),
            ("gyro", res.bias_gyro_radps, res.sigma_bias_gyro_radps, RESULT_BIAS_GYRO, "rad/s", 1.0)):
        rows.append(f"  {name:13s} estimate  " + "  ".join(f"{v:+.6e}" for v in val) + f"  {unit}")
        rows.append(f"  {'':13s} sigma     " + "  ".join(f"{v:.6e}" for v in sig))
        if truth is not None:
            tv = np.asarray(truth[key], dtype=float)
            rows.append(f"  {'':13s} truth     " + "  ".join(f"{v:+.6e}" for v in tv))
            rel = (np.asarray(val) - tv) / np.where(tv != 0, np.abs(tv), np.nan)
            rows.append(f"  {'':13s} error %   " + "  ".join(f"{100 * v:+13.4f}" for v in rel))
    return "\n".join(rows)


def list_settings(method: str) -> int:
    from ..estimate import known_methods, method_function
    from ..settings import format_settings, settings_class

    if method:
        method_function(method)          # an unknown method: ValueError listing the known
    names = [method] if method else [m for m in known_methods() if settings_class(m) is not None]
    print("\n\n".join(format_settings(m) for m in names))
    return 0


def run(args) -> int:
    from ..estimate import default_method, estimate
    from ..io import load_imu, load_master
    from ..truth import load_truth

    if args.list_settings is not None:
        return list_settings(args.list_settings)
    missing = [o for o, v in (("--master", args.master), ("--slave", args.slave)) if not v]
    if missing:
        raise ValueError(f"{' and '.join(missing)} required (or --list-settings)")
    check_outputs((args.out, args.series), ((args.plot, "*.png"),), force=args.force)
    settings = parse_set(args.set)
    for flag in ("estimate_misalignment", "estimate_lever_arm", "estimate_time_offset"):
        if getattr(args, flag):
            settings[flag] = True
    truth = load_truth(args.truth) if args.truth else None
    samples = args.imu_samples or "instant"
    master = load_master(args.master, imu_samples=samples)
    slave = load_imu(args.slave, samples)
    if args.method is None:
        method, why = default_method(master)
        print(f"aligner estimate: method {method} ({why}; --method to choose)", file=sys.stderr)
    res = estimate(master, slave, method=args.method, **settings)
    if args.out:
        res.save_json(args.out)
    if args.series:
        res.save_series(args.series)
    if args.plot:
        from ..plots import write_figures

        with atomic_dir(args.plot) as staging:
            paths = write_figures(staging, res, master, slave, truth, label=Path(args.slave).name)
            if res.method in ("windowed", "imu"):
                from ..windowed_plots import write_figures as write_windowed_figures

                paths += write_windowed_figures(staging, res, master, slave, truth, label=Path(args.slave).name)
        print(f"wrote {len(paths)} figures to {args.plot}", file=sys.stderr)
    if args.out:
        print(summary(res, truth))
    else:
        print(res.to_json())
        if truth is not None:
            print(summary(res, truth), file=sys.stderr)
    return 0
