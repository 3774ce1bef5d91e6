"""`aligner report DIR`: the fleet report of a batch's folder, DIR/report.html.

    aligner report DIR [--sigma N] [--title TEXT]

Reads DIR/fleet.csv (written by `aligner batch ... --out DIR`) and writes DIR/report.html
(atomically; remade on every run): one self-contained page, per IMU device its biases
over calendar time with 1-sigma bars and its latest log against its own history, the
devices whose latest biases leave their history by more than N sigma named at the top
(aligner.evaluation.fleet_report: the rule).
"""
from __future__ import annotations

import sys
from pathlib import Path


def register(sub) -> None:
    from ...evaluation.fleet_report import DEFAULT_SIGMA_N

    p = sub.add_parser("report", help="the fleet report (HTML) of an `aligner batch` folder")
    p.add_argument("folder", metavar="DIR", help="the folder `aligner batch --out DIR` wrote")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA_N, metavar="N",
                   help=f"name the devices whose latest biases leave their history by more than N sigma "
                        f"(default {DEFAULT_SIGMA_N:g})")
    p.add_argument("--title", default="Fleet report", help="the page's title")
    p.set_defaults(func=run)


def run(args) -> int:
    from ...evaluation.fleet import read_table
    from ...evaluation.fleet_report import fleet_report
    from ...io.output import write_text

    if not (args.sigma > 0):
        raise ValueError(f"--sigma must be a positive number of sigmas, got {args.sigma:g}")
    folder = Path(args.folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder (the --out DIR of `aligner batch`)")
    rows = read_table(folder)
    out = folder / "report.html"
    write_text(out, fleet_report(rows, sigma_n=args.sigma, title=args.title))
    print(f"aligner report: wrote {out} ({len(rows)} row(s))", file=sys.stderr)
    return 0
