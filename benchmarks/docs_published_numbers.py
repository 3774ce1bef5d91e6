"""The published numbers a cheap command makes, each spliced into its page between markers.

    python3 -m benchmarks.docs_published_numbers [NAME ...]          # re-make them (make docs-numbers)
    python3 -m benchmarks.docs_published_numbers --check [NAME ...]  # exit 1 with a diff where a page differs

NAME: one of GENERATORS (default: all). Each is deterministic (fixed seeds, fixed inputs,
no time of the run in its text), so the page must hold the text the current code makes:
tests/test_published_numbers.py compares it word for word, each number to one unit of its
last printed digit (harness.same_but_last_digit says why that unit). The expensive tables (minutes) are not here: each carries the commit it was made
at; docs/published-numbers.md lists every table and figure of README.md and docs/ with
its command.

- demo: README.md's table of the demo (`aligner demo --out docs/demo`: S1, paper grade,
  eight headings; also docs/demo/table.md, and with the writing run the figures).
- bounds: README.md's Cramer-Rao table (`aligner demo --bounds --markdown`).
- gravity: docs/gravity.md's table of the three gravity models (aligner.core.earth).
- px4: docs/real-data.md's PX4 section (`python3 -m benchmarks.real_px4`: the
  three PX4 sample logs of ../shared/data/ulog; also docs/real-data/px4_results.json).
- ardupilot: docs/real-data.md's ArduPilot section (`python3 -m benchmarks.real_ardupilot`:
  the three DataFlash logs of ../shared/data/ardupilot; also
  docs/real-data/ardupilot_results.json).
"""
from __future__ import annotations

import argparse
import contextlib
import difflib
import io
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from benchmarks.harness import same_but_last_digit, section_of, splice

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

ULOGS = REPO / ".." / "shared" / "data" / "ulog"
DEMO_DIR = REPO / "docs" / "demo"


@dataclass(frozen=True)
class Generator:
    """page (relative to the repository), its markers, the user's command that makes the
    numbers, make() -> the section (begin ... end) from the current code, write() -> re-make
    the section and every file the command writes, needs: a path the generator reads (absent:
    it cannot run)."""

    page: str
    begin: str
    end: str
    command: str
    make: Callable[[], str]
    write: Callable[[], None]
    needs: Path | None = None


# --- demo: the README's table of the paper's experiment ----------------------------------
DEMO_BEGIN, DEMO_END = "<!-- demo-table:begin -->", "<!-- demo-table:end -->"


def demo_runs():
    """The demo's runs with its default options (aligner demo): S1, paper grade, eight headings."""
    from aligner.cli.commands.demo import EXPERIMENT_DEFAULTS as D
    from aligner.evaluation import experiment as X

    headings = [float(h) for h in D["headings"].split(",")]
    runs = X.run_experiment(D["scenario"], D["grade"], headings, D["duration_s"], D["seed"], {},
                            keep=headings[0])
    return D, headings, runs


def demo_rows():
    from aligner.evaluation import experiment as X

    return X.table_rows(demo_runs()[2])


def demo_section(rows=None) -> str:
    from aligner.evaluation import experiment as X

    rows = demo_rows() if rows is None else rows
    n = len({r["heading_deg"] for r in rows})
    return "\n".join([
        DEMO_BEGIN, X.format_summary(rows).replace("\n", "  \n"), "",
        f"<details><summary>The full table ({n} headings x {len(rows) // n} biases)</summary>", "",
        X.format_table(rows, markdown=True), "", "</details>", DEMO_END])


def demo_table_md(rows) -> str:
    """docs/demo/table.md as aligner.evaluation.experiment.write_tables writes it."""
    from aligner.evaluation import experiment as X

    return X.format_table(rows, markdown=True) + "\n\n" + X.format_summary(rows).replace("\n", "  \n") + "\n"


def demo_write() -> None:
    """What `aligner demo --out docs/demo` writes (tables and figures), and the README's section."""
    from aligner.evaluation import experiment as X
    from aligner.io.output import atomic_dir

    d, headings, runs = demo_runs()
    rows = X.table_rows(runs)
    with atomic_dir(DEMO_DIR) as staging:
        X.write_tables(staging, rows)
        X.write_figures(staging, runs, rows, d["scenario"], d["grade"], headings[0])
    splice(REPO / "README.md", demo_section(rows), DEMO_BEGIN, DEMO_END)


# --- bounds: the README's Cramer-Rao table -----------------------------------------------
BOUNDS_BEGIN, BOUNDS_END = "<!-- bounds:begin -->", "<!-- bounds:end -->"


def bounds_section() -> str:
    from aligner.evaluation import experiment as X

    return "\n".join([BOUNDS_BEGIN, X.format_bounds(X.cramer_rao_rows(), markdown=True), BOUNDS_END])


# --- gravity: docs/gravity.md's table of the three models --------------------------------
GRAVITY_BEGIN, GRAVITY_END = "<!-- gravity-table:begin -->", "<!-- gravity-table:end -->"


def gravity_section() -> str:
    """The models' gravity and differences, m/s^2, at 0 and 60 deg, 0, 1 and 10 km (aligner.core.earth)."""
    import numpy as np

    from aligner.core import earth

    def diff(x: float) -> str:
        return "0" if abs(x) < 1e-12 else f"{x:+.2e}"      # below 1e-12 m/s^2: zero to float rounding

    rows = ["| latitude | height | wgs84 | somigliana-linear - wgs84 | j2 down - wgs84 | j2 north |",
            "|---|---|---|---|---|---|"]
    for lat_deg in (0, 60):
        for h_m in (0.0, 1000.0, 10000.0):
            lat = np.deg2rad(lat_deg)
            w = float(earth.normal_gravity_mps2(lat, h_m))
            lin = float(earth.normal_gravity_mps2(lat, h_m, "somigliana-linear"))
            j2 = earth.gravity_ned_mps2(lat, h_m, "j2")
            rows.append(f"| {lat_deg} deg | {h_m / 1000:g} km | {w:.7f} | {diff(lin - w)} | "
                        f"{diff(float(j2[2]) - w)} | {diff(float(j2[0]))} |")
    return "\n".join([GRAVITY_BEGIN, *rows, GRAVITY_END])


# --- px4: docs/real-data.md's PX4 section ------------------------------------------------
def _px4():
    from benchmarks import real_px4

    return real_px4


def px4_section() -> str:
    m = _px4()
    return m.markdown(m.compute(ULOGS))


def px4_write() -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        _px4().main(["--logs", str(ULOGS)])


# --- ardupilot: docs/real-data.md's ArduPilot section --------------------------------------
ARDUPILOT_LOGS = REPO / ".." / "shared" / "data" / "ardupilot"


def _ardupilot():
    from benchmarks import real_ardupilot

    return real_ardupilot


def ardupilot_section() -> str:
    m = _ardupilot()
    return m.markdown(m.compute(ARDUPILOT_LOGS))


def ardupilot_write() -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        _ardupilot().main(["--logs", str(ARDUPILOT_LOGS)])


GENERATORS = {
    "demo": Generator("README.md", DEMO_BEGIN, DEMO_END, "aligner demo --out docs/demo", demo_section, demo_write),
    "bounds": Generator("README.md", BOUNDS_BEGIN, BOUNDS_END, "aligner demo --bounds --markdown", bounds_section,
                        lambda: splice(REPO / "README.md", bounds_section(), BOUNDS_BEGIN, BOUNDS_END)),
    "gravity": Generator("docs/gravity.md", GRAVITY_BEGIN, GRAVITY_END, "python3 -m benchmarks.docs_published_numbers "
                         "gravity", gravity_section,
                         lambda: splice(REPO / "docs" / "gravity.md", gravity_section(), GRAVITY_BEGIN, GRAVITY_END)),
    "px4": Generator("docs/real-data.md", "<!-- px4-ekf2: written by benchmarks/real_px4.py; do not edit "
                     "by hand -->", "<!-- /px4-ekf2 -->", "python3 -m benchmarks.real_px4", px4_section,
                     px4_write, needs=ULOGS / "sample.ulg"),
    "ardupilot": Generator("docs/real-data.md", "<!-- ardupilot-ekf: written by benchmarks/real_ardupilot.py; do not "
                           "edit by hand -->", "<!-- /ardupilot-ekf -->", "python3 -m benchmarks.real_ardupilot",
                           ardupilot_section, ardupilot_write, needs=ARDUPILOT_LOGS / "copter_loiter_2imu_ekf2.bin"),
}


def difference(name: str, made: str | None = None) -> str:
    """'' when the page holds what the generator makes now (the same text, each number equal
    or one unit apart in its last printed digit: harness.same_but_last_digit), else a unified diff
    (page's text -> the current code's) naming the page and the command that re-makes it."""
    g = GENERATORS[name]
    made = g.make() if made is None else made
    page = REPO / g.page
    have = section_of(page.read_text(encoding="utf-8"), g.begin, g.end) if page.exists() else None
    if have is None:
        return f"{g.page} has no section {g.begin} ... {g.end}; `make docs-numbers` writes it"
    what = same_but_last_digit(have, made)
    if not what:
        return ""
    diff = difflib.unified_diff(have.splitlines(), made.splitlines(), f"{g.page} (as published)",
                                f"{g.page} (as `{g.command}` makes it now)", lineterm="", n=1)
    return (f"{g.page}: the numbers of `{g.command}` are stale ({what}); re-make them with `make docs-numbers` "
            f"(or python3 -m benchmarks.docs_published_numbers {name})\n" + "\n".join(diff))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", choices=[[], *GENERATORS], metavar="NAME",
                    help=f"generators to run: {', '.join(GENERATORS)} (default all)")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 with a diff where a page differs")
    args = ap.parse_args(argv)
    stale = 0
    for name in args.names or list(GENERATORS):
        g = GENERATORS[name]
        if g.needs is not None and not g.needs.exists():
            print(f"{name}: skipped, {g.needs} not found", file=sys.stderr)
            continue
        if args.check:
            d = difference(name)
            stale += bool(d)
            print(d or f"{name}: {g.page} is current", file=sys.stderr)
        else:
            g.write()
            print(f"{name}: wrote {g.page} (`{g.command}`)", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
