"""`aligner observability`: what a maneuver can determine, before any estimate.

    aligner observability --scenario S1 [--grade paper] [--heading DEG]
        [--estimate-misalignment] [--estimate-lever-arm] [--estimate-time-offset]
        [--estimate-scale-factor] [--estimate-axis-misalignment]
        [--times 1,3,10,60] [--json OUT.json]
    aligner observability --master M.csv --slave S.csv [--grade G | --vrw V --arw A] ...

Prints, per unknown, the Cramer-Rao bound of the windowed estimator (aligner.estimators.windowed)
after each time, "-" where the unknown is unobservable, then the unobservable
combinations (aligner.evaluation.observability explains the criterion). With
--estimate-scale-factor (the diagonals of the axis matrices M_a, M_g) or
--estimate-axis-misalignment (their off-diagonal entries), a second table gives the
bounds of the entries of M from the IMU-to-IMU regression on the master IMU
(docs/sensor-model.md section 3): scale factors in ppm, axis misalignments (M_ij, an
angle: the axes' non-orthogonality is 2 M_ij) in urad.
"""
from __future__ import annotations

import json
import math
import sys

from ...core.columns import IMU_SAMPLES, INSTANT
from ...core.grades import GRADES
from .options import refuse

#: display factor and unit per unknown group
_DISPLAY = {"b_a": (1e3 / 9.80665, "mg"), "b_g": (180 / math.pi * 3600, "deg/h"), "mu": (180 / math.pi * 3600, "arcsec"),
            "r": (1e3, "mm"), "tau": (1e3, "ms")}


def register(sub) -> None:
    from ...sim.scenarios import SCENARIOS

    p = sub.add_parser("observability", help="Cramer-Rao bounds and unobservable directions of a maneuver")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", choices=SCENARIOS, help="a simulated scenario (docs/formulation.md section 6)")
    src.add_argument("--master", help="master CSV (with --slave)")
    p.add_argument("--slave", help="slave CSV (with --master)")
    p.add_argument("--grade", default=None, choices=tuple(GRADES),
                   help="sensor grade: the noise (and, for --scenario, the simulated slave); default paper "
                        "for --scenario, else the noise is estimated from the files")
    p.add_argument("--heading", type=float, default=None, help="initial heading for --scenario, deg (default 0)")
    p.add_argument("--vrw", type=float, default=None, help="accelerometer noise density, m/s/sqrt(s)")
    p.add_argument("--arw", type=float, default=None, help="gyro noise density, rad/sqrt(s)")
    p.add_argument("--imu-samples", default=INSTANT, choices=IMU_SAMPLES)
    p.add_argument("--times", default="1,3,10,60", help="window lengths, s, comma-separated")
    p.add_argument("--estimate-misalignment", action="store_true", help="mounting misalignment mu unknown")
    p.add_argument("--estimate-lever-arm", action="store_true", help="lever arm unknown")
    p.add_argument("--estimate-time-offset", action="store_true", help="time offset unknown")
    p.add_argument("--estimate-scale-factor", action="store_true",
                   help="axis matrices' diagonals (scale factors) unknown: bounds from the imu regression")
    p.add_argument("--estimate-axis-misalignment", action="store_true",
                   help="axis matrices' off-diagonal entries unknown: bounds from the imu regression")
    p.add_argument("--json", default=None, help="also write the report as JSON to this file")
    p.set_defaults(func=run)


def axis_matrix_display(name: str) -> tuple[float, str]:
    """(factor, unit) of an axis-matrix entry "M_a_xx" ... "M_g_yz" (dimensionless):
    ppm on the diagonal (scale factors), urad off it (axis misalignments)."""
    axes = name.rsplit("_", 1)[1]
    return (1e6, "ppm") if axes[0] == axes[1] else (1e6, "urad")


def _table(head, body) -> list[str]:
    widths = [max(len(h), *(len(r[k]) for r in body)) for k, h in enumerate(head)]
    fmt = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    return [fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in body]


def _bound_table(rep: dict, times, first: str, display) -> list[str]:
    """The bounds of rep (names, bounds per time, observable per time) as a table: one row
    per unknown, its bound after each T in the unit display(name) = (factor, unit) gives,
    and whether it is observable at the end; first: the first column's title."""
    head = [first, "unit"] + [f"{T:g} s" for T in times] + ["observable"]
    body = []
    for i, name in enumerate(rep["names"]):
        fac, unit = display(name)
        cells = [name, unit]
        for j in range(len(times)):
            b = rep["bounds"][j][i]
            cells.append("-" if b is None else f"{b * fac:.3g}")
        cells.append("yes" if rep["observable"][-1][i] else "NO")
        body.append(cells)
    return _table(head, body)


def _axis_matrix_lines(am: dict, times) -> list[str]:
    lines = ["axis matrices M_a, M_g: Cramer-Rao bound (1 sigma) of the imu regression on the master IMU "
             "after T seconds; '-': unobservable"] + _bound_table(am, times, "entry", axis_matrix_display)
    for j, T in enumerate(times):
        combos = am["combinations"][j]
        lines.append(f"imu regression, unobservable after {T:g} s: " + ("; ".join(combos) if combos else "none"))
    return lines


def format_report(rep: dict) -> str:
    """The report of aligner.evaluation.observability.report as a fixed-width table."""
    from ...evaluation.observability import unknown_group

    times = rep["times_s"]
    lines = ["Cramer-Rao bound (1 sigma) of the windowed estimator after T seconds; '-': unobservable"]
    lines += _bound_table(rep, times, "unknown", lambda name: _DISPLAY[unknown_group(name)])
    for j, T in enumerate(times):
        combos = rep["combinations"][j]
        lines.append(f"unobservable after {T:g} s: " + ("; ".join(combos) if combos else "none"))
    n = rep["noise"]
    lines.append(f"noise ({n['source']}): VRW {', '.join(f'{v:.3g}' for v in n['vrw_mps_rts'])} m/s/sqrt(s), "
                 f"ARW {', '.join(f'{v:.3g}' for v in n['arw_rad_rts'])} rad/sqrt(s)")
    if rep.get("axis_matrices"):
        lines += _axis_matrix_lines(rep["axis_matrices"], times)
    return "\n".join(lines)


def run(args) -> int:
    from ...evaluation.observability import report
    from ...io.csv_files import load_imu, load_master
    from ...io.output import check_outputs, write_text

    try:
        times = [float(x) for x in args.times.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--times expects comma-separated numbers, got {args.times!r}") from None
    if not times or min(times) <= 0:
        raise ValueError("--times needs positive window lengths")
    check_outputs((args.json,), force=True, inputs=(args.master, args.slave))   # before the work (replaces a file, as before)
    common = dict(estimate_misalignment=args.estimate_misalignment, estimate_lever_arm=args.estimate_lever_arm,
                  estimate_time_offset=args.estimate_time_offset, estimate_scale_factor=args.estimate_scale_factor,
                  estimate_axis_misalignment=args.estimate_axis_misalignment, times_s=times, imu_samples=args.imu_samples,
                  vrw_mps_rts=args.vrw, arw_rad_rts=args.arw)
    if args.scenario:
        if args.slave:
            refuse("--slave", "with --scenario (the scenario simulates the slave)")
        rep = report(scenario=args.scenario, grade=args.grade or "paper", heading_deg=args.heading or 0.0, **common)
    else:
        if not args.slave:
            raise ValueError("--master needs --slave")
        if args.heading is not None:
            refuse("--heading", "with --master (the heading is the master file's)")
        if args.grade and args.vrw is not None and args.arw is not None:
            refuse("--grade", "with both --vrw and --arw (the noise is given)")
        master = load_master(args.master, imu_samples=args.imu_samples)
        slave = load_imu(args.slave, args.imu_samples)
        rep = report(master=master, slave=slave, grade=args.grade, **common)
    print(format_report(rep))
    if args.json:
        write_text(args.json, json.dumps(rep, indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
