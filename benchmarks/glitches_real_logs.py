"""Glitch detection on every real log of ../shared/data: estimates with it on and off.

    python3 -m benchmarks.glitches_real_logs [--data ../shared/data] [--only qdr,ulog,ardupilot]
        [--out benchmarks/results/glitches_real_logs.md]

The glitch detection (aligner.records.glitches) must leave a real log as it is: no log
refused, few glitches found, and no published number moved beyond its sigma. Per record
and method (the records and methods the real-data benchmarks publish: benchmarks/real_qdr.py,
real_px4.py, real_ardupilot.py; the QDR ones on every flight and both DOT pairs, and
each DOT against the drone's navigation too), aligner.estimate with glitch_detection on
(the default) and off. Columns: the glitches found (bursts, samples, per stream), and the
largest |bias on - bias off| / sigma over the six bias axes (sigma: the off run's, what
was published), with the axis it is on. "refused" in the on column: the detection
refused the record (too many glitches), the failure this benchmark exists to catch.
A method that fails either way (a record too short for it) is listed with its reason.
A run in which the detection finds nothing is the off run itself (the record is passed
on unchanged), so the off run is repeated only with --full.

Data credit: QDR: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple
Inertial Sensors", arXiv:2310.13452, 2023 (CC BY 4.0). PX4 ULog samples: PX4/pyulog
(BSD 3-Clause) and Auterion/px4-ulog-rs (MIT). ArduPilot logs: see
../shared/data/ardupilot/README.md (Apache-2.0, LGPL-3.0, GPL-3.0).
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from aligner import estimate
from aligner.core.data import ImuData, MasterData
from aligner.core.errors import InputError
from benchmarks.harness import load_average, machine_line, made_at

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
OUT = REPO / "benchmarks" / "results" / "glitches_real_logs.md"
BIASES = ("bias_gyro_radps", "bias_acc_mps2")
#: the QDR IMU-to-IMU fit as benchmarks/real_qdr.py runs it
QDR_IMU_OPTIONS = dict(estimate_misalignment=True, estimate_lever_arm=True, estimate_time_offset=True)


def _qdr_cases(root: Path):
    from aligner.io import qdr

    for name in qdr.flight_names(root):
        f = qdr.load_flight(root / name)
        t1 = f.nav.t_s[-1]  # the master's nav must cover the slave's epochs

        def trim(imu):
            m = imu.t_s <= t1
            return ImuData(imu.t_s[m], imu.f_b_mps2[m], imu.w_ib_b_radps[m])

        for k in (2, 4):
            yield (f"qdr {name} DOT{k}-DOT1", "imu", MasterData(nav=f.nav, imu=trim(f.imus[1])), trim(f.imus[k]),
                   QDR_IMU_OPTIONS)
        yield f"qdr {name} DOT4-drone", "differential", MasterData(nav=f.nav), trim(f.imus[4]), {}


def _ulog_cases(root: Path):
    from aligner.io.ulog import read_ulog

    for name in ("sample_px4_events.ulg", "sample_logging_tagged_and_default_params.ulg"):
        for stretch in ("longest", "last"):
            rec = read_ulog(root / name, stretch=stretch)
            for method in ("differential", "windowed"):
                yield f"ulog {name} ({stretch})", method, rec.master, rec.slave, {}
    for name in ("sample.ulg", "quadrotor_local_v6c.ulg"):
        rec = read_ulog(root / name)
        for method in ("differential", "windowed"):
            yield f"ulog {name}", method, rec.master, rec.slave, {}


def _ardupilot_cases(root: Path):
    from aligner.io.dataflash import read_messages, record_from_log

    for name in ("copter_loiter_2imu_ekf2.bin", "plane_1s_2imu.BIN", "copter_4.6_xkf_0.4s.bin"):
        log = read_messages(root / name)
        for inst in (0, 1):
            rec = record_from_log(log, inst)
            for method in ("differential", "windowed"):
                yield f"ardupilot {name} IMU{inst}", method, rec.master, rec.slave, {}
        pair = record_from_log(log, 1, 0)
        yield f"ardupilot {name} IMU1-IMU0", "imu", pair.master, pair.slave, {}


CASES = {"qdr": _qdr_cases, "ulog": _ulog_cases, "ardupilot": _ardupilot_cases}


def _run(master, slave, method, options, detection: bool):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # consistency warnings: not what is compared here
            return estimate(master, slave, method=method, glitch_detection=detection, **options)
    except (InputError, ValueError) as exc:
        return f"{type(exc).__name__}: {getattr(exc, 'detail', None) or exc}"


def compare(master, slave, method, options, full: bool = False) -> dict:
    """One record and method: the on and off results compared (module docstring). A run
    with detection on that finds no glitch estimated the record as given (screen passes
    it on unchanged: aligner.estimators.segments), so its off run is the same computation
    and is made only with full."""
    on = _run(master, slave, method, options, True)
    off = on if not full and not isinstance(on, str) and not on.glitches else _run(master, slave, method, options, False)
    row: dict = {"off_error": off if isinstance(off, str) else None, "on_error": on if isinstance(on, str) else None}
    if isinstance(on, str) or isinstance(off, str):
        row["refused"] = isinstance(on, str) and not isinstance(off, str)
        return row
    z = np.concatenate([np.abs(np.asarray(getattr(on, b)) - np.asarray(getattr(off, b)))
                        / np.asarray(getattr(off, f"sigma_{b}")) for b in BIASES])
    streams: dict = {}
    for g in on.glitches:
        n = streams.setdefault(g["stream"], [0, 0])
        n[0] += 1
        n[1] += g["samples"]
    i = int(np.nanargmax(z)) if np.isfinite(z).any() else 0
    row.update(refused=False, glitches=on.glitches, streams=streams, samples=sum(v[1] for v in streams.values()),
               slave_samples=len(slave.t_s), max_z=float(np.nanmax(z)) if np.isfinite(z).any() else float("nan"),
               axis=("gyro", "acc")[i // 3] + " " + "xyz"[i % 3])
    return row


def _cell_streams(streams: dict) -> str:
    return ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in sorted(streams.items())) or "none"


def markdown(rows: list[dict], command: str, machine: str, wall_s: float) -> str:
    lines = ["# Glitch detection on the real logs: estimates on and off", "",
             made_at(command), "", machine, f"Wall time {wall_s:.0f} s.", "",
             __doc__.split("\n\n")[2].replace("\n", " "), ""]
    ok = [r for r in rows if not r["off_error"] and not r["on_error"]]
    refused = [r for r in rows if r.get("refused")]
    both = [r for r in rows if r["off_error"] and r["on_error"]]
    if ok:
        worst = max(ok, key=lambda r: r["max_z"])
        frac = max(r["samples"] / r["slave_samples"] for r in ok)
        lines += [f"Summary: {len(rows)} record x method runs; {len(ok)} estimated both ways, "
                  f"{len(refused)} refused by the detection, {len(both)} refused with and without it "
                  f"(the method's own reason). Runs with any glitch: {sum(1 for r in ok if r['samples'])}; "
                  f"glitched samples at most {max(r['samples'] for r in ok)} in a run "
                  f"({frac:.2%} of its slave samples at most). Largest |change| / sigma: {worst['max_z']:.3f} "
                  f"({worst['record']}, {worst['method']}, {worst['axis']}).", ""]
    lines += ["| record | method | glitches (stream bursts/samples) | max abs change / sigma (axis) |",
              "|---|---|---|---|"]
    for r in rows:
        if r["on_error"] or r["off_error"]:
            what = ("**refused by the detection**: " + r["on_error"] if r.get("refused")
                    else "fails either way: " + (r["off_error"] or r["on_error"]))
            lines.append(f"| {r['record']} | {r['method']} | {what[:200]} | — |")
            continue
        lines.append(f"| {r['record']} | {r['method']} | {_cell_streams(r['streams'])} | "
                     f"{r['max_z']:.3f} ({r['axis']}) |")
    listed = [(r, g) for r in ok for g in r["glitches"]]
    if listed:
        lines += ["", "The glitches found (start_s in the record's time origin):", "",
                  "| record | method | stream | quantity | start_s | samples | peak sigma |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {r['record']} | {r['method']} | {g['stream']} | {g['quantity']} | {g['start_s']:.3f} | "
                  f"{g['samples']} | {g['peak_sigma']:.1f} |" for r, g in listed]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--only", default="qdr,ulog,ardupilot", help="comma list of qdr, ulog, ardupilot")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--full", action="store_true", help="run with detection off even where it found nothing")
    args = ap.parse_args(argv)
    load, t0 = load_average(), time.time()
    rows = []
    for kind in args.only.split(","):
        for record, method, master, slave, options in CASES[kind](args.data / kind):
            t = time.time()
            row = compare(master, slave, method, options, args.full)
            row.update(record=record, method=method)
            rows.append(row)
            print(f"{record:60s} {method:12s} {time.time() - t:6.1f} s  "
                  + (row["on_error"] or row["off_error"] or f"{_cell_streams(row['streams'])}  {row['max_z']:.3f}"),
                  flush=True)
    cmd = "python3 -m benchmarks.glitches_real_logs" + ("" if argv is None else " " + " ".join(argv))
    if argv is None and len(sys.argv) > 1:
        cmd = "python3 -m benchmarks.glitches_real_logs " + " ".join(sys.argv[1:])
    args.out.write_text(markdown(rows, cmd, machine_line(load), time.time() - t0), encoding="utf-8")
    print(f"wrote {args.out}")
    return 1 if any(r.get("refused") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
