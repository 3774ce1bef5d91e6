"""The screenshot of docs/fleet.md: the fleet report of a simulated fleet in which one IMU drifts.

    python3 -m benchmarks.docs_fleet_report          # writes docs/fleet-report.png

Four vehicles, six weekly logs each (aligner.sim.fleet.simulated_fleet, seed 1, 20 s and
40 s records in turn); vehicle V1's IMU drifts before its last log. The fleet goes
through `aligner batch --method differential` and `aligner report` in a temporary
folder, then headless Chromium (Debian's package `chromium`) takes the screenshot at
1200 x 900. Prints the devices the report names at its top.
"""
from __future__ import annotations

import argparse
import contextlib
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.harness import DOCS

PNG = DOCS / "fleet-report.png"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(PNG), help=f"the screenshot (default {PNG.relative_to(DOCS.parent)})")
    args = ap.parse_args(argv)
    from aligner.cli.main import main as aligner
    from aligner.sim.fleet import simulated_fleet

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("no chromium on PATH (Debian: apt-get install chromium)")
    png = Path(args.out).resolve()
    # in the temporary folder, so that the page names its logs "fleet/runs.csv line N"
    with tempfile.TemporaryDirectory(prefix="fleet-report-") as tmp, contextlib.chdir(tmp):
        manifest = simulated_fleet("fleet", vehicles=4, logs_per_vehicle=6, durations_s=(20.0, 40.0),
                                   drifting=("V1",), seed=1)
        out = Path("batch")
        if aligner(["batch", "--manifest", str(manifest), "--out", str(out), "--method", "differential",
                    "--workers", "2"]) != 0:
            return 1
        if aligner(["report", str(out), "--title", "Fleet report: four simulated vehicles"]) != 0:
            return 1
        page = (out / "report.html").read_text(encoding="utf-8")
        top = page[page.index('id="drifting"'):]
        top = top[:top.index("</div>")]            # the alert box alone
        print("named at the top:", re.sub(r"<[^>]+>", " ", top).split(":", 1)[-1].strip())
        r = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                            "--disable-background-networking", "--disable-component-update", "--disable-sync",
                            "--no-first-run", f"--user-data-dir={Path(tmp) / 'profile'}",
                            f"--screenshot={png}", "--window-size=1200,900",
                            (out / "report.html").resolve().as_uri()], capture_output=True, text=True, timeout=300)
        if r.returncode != 0:
            raise SystemExit(f"chromium failed: {r.stderr[-2000:]}")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
