"""`aligner demo`: the paper's experiment end to end (aligner.evaluation.experiment).

    aligner demo [--out DIR] [--scenario S1] [--grade paper] [--headings 0,45,...,315]
                 [--duration-s 60] [--seed 1] [--figure-heading 0] [--set NAME=VALUE ...]
    aligner demo --bounds [--markdown]

With no arguments: simulate scenario S1 (constant forward acceleration 2 m/s^2, the
paper's maneuver), paper-grade slave, headings 0 to 315 deg in 45-deg steps, 60 s at
100 Hz, seeds seed + heading index; estimate the biases by the differential method
(aligner.estimate, default settings); print a table of the true and estimated biases at
3 s and at the end, the error at the end in units of the Cramer-Rao bound N / sqrt(T)
(N the simulated white-noise density, T the record length), and T10 per bias (the time
after which the estimate stays within 10 % of the truth; docs/formulation.md section 5).
Writes to DIR (default ./demo-out): the paper's figures for one heading (imu.png,
misalignment.png, misalignment_rate.png, bias_acc.png, bias_gyro.png, bias_error_band.png),
relative_errors.png (all headings), table.txt (the printed table) and table.md.
"""
from __future__ import annotations

import os
import sys
import time

from ...core.grades import GRADES
from ...evaluation import experiment as X
from ...io.output import atomic_dir
from .options import parse_set, refuse


def register(sub) -> None:
    from ...sim.scenarios import SCENARIOS

    p = sub.add_parser("demo", help="simulate the paper's experiment and estimate the biases")
    # None: not given (--bounds refuses the experiment's options); run() fills EXPERIMENT_DEFAULTS
    p.add_argument("--out", default=None, help="output folder (default ./demo-out)")
    p.add_argument("--scenario", default=None, choices=SCENARIOS, help="scenario (default S1, the paper's)")
    p.add_argument("--grade", default=None, choices=tuple(GRADES), help="slave grade (default paper)")
    p.add_argument("--headings", default=None, help="initial headings, deg, comma-separated (default 0,45,...,315)")
    p.add_argument("--duration-s", type=float, default=None, help="record length, s (default 60)")
    p.add_argument("--seed", type=int, default=None, help="base seed; heading i uses seed + i (default 1)")
    p.add_argument("--figure-heading", type=float, default=None,
                   help="heading whose figures are written (default the first)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a differential-method setting, e.g. --set feedback_interval_s=1")
    p.add_argument("--bounds", action="store_true",
                   help="print the Cramer-Rao bounds of every sensor grade (docs/formulation.md sections 5-6) and exit")
    p.add_argument("--markdown", action="store_true", help="with --bounds: print a Markdown table")
    p.set_defaults(func=run)


def _headings(text: str) -> list[float]:
    try:
        out = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--headings expects comma-separated numbers, got {text!r}") from None
    if not out:
        raise ValueError("--headings is empty")
    return out


#: the experiment's options and their defaults when not given
EXPERIMENT_DEFAULTS = dict(out="demo-out", scenario="S1", grade="paper",
                           headings=",".join(str(h) for h in X.DEFAULT_HEADINGS_DEG), duration_s=60.0,
                           seed=X.DEFAULT_SEED, figure_heading=None, set=[])


def run(args) -> int:
    given = [k for k in EXPERIMENT_DEFAULTS if getattr(args, k) not in (None, [])]
    if args.bounds:
        if given:
            refuse("--" + given[0].replace("_", "-"), "with --bounds (it prints the bounds of every grade)")
        print(X.BOUNDS_NOTE)
        print(X.format_bounds(X.cramer_rao_rows(), markdown=args.markdown))
        return 0
    if args.markdown:
        refuse("--markdown", "without --bounds (the experiment's table is written as table.md)")
    for k, v in EXPERIMENT_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    t_start = time.perf_counter()
    headings = _headings(args.headings)
    fig_heading = headings[0] if args.figure_heading is None else args.figure_heading
    if fig_heading not in headings:
        raise ValueError(f"--figure-heading {fig_heading:g} is not one of the headings {headings}")
    settings = parse_set(args.set)
    print(f"aligner demo: scenario {args.scenario}, {args.grade} grade, headings {', '.join(f'{h:g}' for h in headings)} deg, "
          f"{args.duration_s:g} s at {X.RATE_HZ:g} Hz, seeds {args.seed}..{args.seed + len(headings) - 1}; "
          f"differential method{', settings ' + str(settings) if settings else ''}")
    runs = X.run_experiment(args.scenario, args.grade, headings, args.duration_s, args.seed, settings,
                            keep=fig_heading)
    rows = X.table_rows(runs)
    print(X.format_table(rows))
    print(X.format_summary(rows))
    with atomic_dir(args.out) as staging:      # every file appears whole, or none does
        tables = X.write_tables(staging, rows)
        paths = X.write_figures(staging, runs, rows, args.scenario, args.grade, fig_heading)
    print(f"wrote {len(paths) + len(tables)} files to {args.out}: "
          + ", ".join(os.path.basename(p) for p in tables + paths)
          + f" ({time.perf_counter() - t_start:.1f} s)", file=sys.stderr)
    return 0
