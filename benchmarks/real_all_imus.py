"""The every-IMU section of docs/real-data.md: `aligner estimate --log FILE --all-imus` on each real log:

    python3 -m benchmarks.real_all_imus [--data DIR] [--out docs/real-data.md]

Logs: the DataFlash logs of ../shared/data/ardupilot and the PX4 logs of
../shared/data/ulog (READMEs there: sources and licences). Each is run exactly as a user
runs it (the `aligner` command, default settings, no option but `--all-imus`); the
section holds its table on stdout, its verdict lines and, for a log it refuses, its
message. Expensive (a CLI run per log, about a minute in all): the section says the
commit it was made at.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.harness import made_at, splice

REPO = Path(__file__).resolve().parents[1]

BEGIN = "<!-- all-imus: written by benchmarks/real_all_imus.py; do not edit by hand -->"
END = "<!-- /all-imus -->"
#: (folder under the data folder, log name), in the order of the page
LOGS = (("ardupilot", "copter_loiter_2imu_ekf2.bin"), ("ardupilot", "plane_1s_2imu.BIN"),
        ("ardupilot", "copter_4.6_xkf_0.4s.bin"), ("ulog", "quadrotor_local_v6c.ulg"),
        ("ulog", "sample.ulg"), ("ulog", "sample_px4_events.ulg"),
        ("ulog", "sample_logging_tagged_and_default_params.ulg"))


def run_log(path: Path) -> tuple[int, str, str, dict | None]:
    """(exit code, stdout, stderr, the JSON written by --out or None) of
    `aligner estimate --log PATH --all-imus --out FILE` (no progress bar)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "all.json"
        cmd = [sys.executable, "-c", "import sys; from aligner.cli.main import main; sys.exit(main(sys.argv[1:]))",
               "estimate", "--log", str(path), "--all-imus", "--out", str(out)]
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=None)
        res = json.loads(out.read_text()) if out.exists() else None
    return p.returncode, p.stdout, p.stderr, res


def left_out_line(res: dict) -> str:
    """What the run left out as no calibration data (saturated samples, a crash), per IMU
    it estimated itself (aligner.records.saturation; the log's clip counters where it has them)."""
    parts = []
    for row in res["imus"]:
        e = row["against_nav"]
        if not e["source"].startswith("aligner"):
            continue
        spans = e.get("left_out") or []
        said = "; ".join(f"{sp['start_s']:.3f}-{sp['end_s']:.3f} s, {sp['samples']} samples, {sp['reason']}"
                         for sp in spans) or "nothing"
        parts.append(f"{row['label']}: {said}")
    return ("left out as no calibration data (saturated samples and the span after a crash, "
            "from the samples and the log's clip counters): " + ("; ".join(parts) or "no IMU estimated by aligner"))


def log_part(name: str, code: int, out: str, err: str, res: dict | None = None) -> list[str]:
    """The page's part for one log: its table and verdicts as printed, or its refusal."""
    lines = [f"### `{name}`", ""]
    body = [ln for ln in out.splitlines() if ln.strip() and not ln.strip().endswith(name)
            and not ln.startswith("wrote ")]
    if code == 0:
        verdicts = [ln for ln in body if not ln.startswith("|")]
        lines += [ln for ln in body if ln.startswith("|")] + [""]
        lines += [f"- {v}" for v in verdicts]
        if res is not None:
            lines.append(f"- {left_out_line(res)}")
    else:
        msg = " ".join(ln.strip() for ln in err.splitlines() if ln.strip() and "warning:" not in ln)
        lines.append(f"Refused (exit code {code}): {msg.replace(str(REPO.parent), '..')}")
    return lines + [""]


def section(data: Path) -> str:
    """The whole section, begin and end markers included."""
    cmd = "python3 -m benchmarks.real_all_imus"
    parts = [BEGIN, "", "## Every IMU of a log at once (`--all-imus`)", "",
             f"{made_at(cmd)} Each log is run as `aligner estimate --log FILE --all-imus` with default "
             "settings: each IMU against the log's navigation solution and against the primary IMU, in one "
             "table (accelerometer biases in mm/s^2, gyro biases in deg/h, ± one sigma; `consistent` is the "
             "result's consistency check), then the rule by which an IMU is named as standing out and the "
             "verdict. A PX4 IMU logged at a few hertz only is compared through its EKF2 instance's "
             "estimate, and the row says so.", ""]
    for folder, name in LOGS:
        path = data / folder / name
        if not path.exists():
            parts += [f"### `{name}`", "", f"(not found under {data / folder})", ""]
            continue
        parts += log_part(name, *run_log(path))
    return "\n".join(parts + [END])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO / ".." / "shared" / "data",
                    help="the folder holding ardupilot/ and ulog/ (default ../shared/data)")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "real-data.md")
    args = ap.parse_args(argv)
    splice(args.out, section(args.data.resolve()), BEGIN, END)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
