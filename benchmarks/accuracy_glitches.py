"""The glitch table: one spike of each kind in a simulated record, every method, the bias
error in sigma with the glitch detection off and on.

    python3 -m benchmarks.accuracy_glitches [--grade tactical] [--duration 30] [--seed 1]
        [--methods differential,windowed,imu,kalman] [--out benchmarks/results/accuracy_glitches.md]

Record: scenario S4 (S-turn) at 100 Hz with the grade's noise and biases (grade, duration
and seed below); the master has its navigation and its IMU. Each row puts one glitch
(KINDS: its stream, quantity, size, samples) at mid-record, inside the physical range,
into that record (mid-record is where S4 reverses its turn: the spike sits on a kink of
the motion both IMUs see); "clean" is the record as simulated. Per method and row: the largest |estimate -
truth| / sigma over the six bias axes (gyro and accelerometer; sigma: the method's own, of its
record estimate, aligner.estimators.wander.method_sigmas, not the end value's: with the
detection off, a spike left in the record widens the end value's sigma by the walk the
record then cannot exclude, up to 250 times, which would hide what the spike did),
with aligner.estimate(glitch_detection=False) ("off") and with the default detection
("on"), and what the detection listed ("found": stream quantity start_s x samples).
A spike moves no estimate beyond its sigma when the "on" column stays at the clean row's
level. About 20 s with the defaults on two shared cores (17 s measured at load 8; 324 and 383 s before the record pipeline's speed-ups).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import aligner
from aligner.core.errors import InputError
from aligner.estimators.wander import method_sigmas
from benchmarks.harness import load_average, machine_line, made_at

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "benchmarks" / "results" / "accuracy_glitches.md"
METHODS = ("differential", "windowed", "imu", "kalman")
SCENARIO = "S4"
RATE_HZ = 100.0
#: name -> (what is changed, axis, added value, samples): sizes a real sensor can read
#: (a gyro to 5 rad/s, an accelerometer to 5 g, an attitude jump of 6 deg, a velocity jump
#: of 1 m/s), far above any grade's noise
KINDS = {
    "slave acc": ("slave f", 2, 40.0, 1),
    "slave gyro": ("slave w", 2, 5.0, 1),
    "slave gyro burst (3)": ("slave w", 0, 3.0, 3),
    "master IMU acc": ("master_imu f", 0, 30.0, 1),
    "master IMU gyro": ("master_imu w", 1, 3.0, 1),
    "master attitude (roll)": ("nav rpy", 0, 0.1, 1),
    "master attitude burst (3)": ("nav rpy", 2, 0.1, 3),
    "master velocity (north)": ("nav v", 0, 1.0, 1),
}


def spiked(sim, kind: str):
    """(master, slave) of the simulated record with the glitch `kind` (KINDS) at mid-record."""
    m, s = sim.master, sim.slave
    if kind == "clean":
        return m, s
    what, axis, value, n = KINDS[kind]
    k = len(s.t_s) // 2
    stream, field = what.split()
    if stream == "slave":
        name = {"f": "f_b_mps2", "w": "w_ib_b_radps"}[field]
        x = getattr(s, name).copy()
        x[k:k + n, axis] += value
        return m, dataclasses.replace(s, **{name: x})
    if stream == "master_imu":
        name = {"f": "f_b_mps2", "w": "w_ib_b_radps"}[field]
        x = getattr(m.imu, name).copy()
        x[k:k + n, axis] += value
        return dataclasses.replace(m, imu=dataclasses.replace(m.imu, **{name: x})), s
    name = {"rpy": "rpy_rad", "v": "v_ned_mps"}[field]
    x = getattr(m.nav, name).copy()
    x[k:k + n, axis] += value
    return dataclasses.replace(m, nav=dataclasses.replace(m.nav, **{name: x})), s


def error_sigma(res, truth) -> float:
    """The largest |estimate - truth| / sigma over the six bias axes, sigma the method's own
    (aligner.estimators.wander.method_sigmas)."""
    sigma_acc, sigma_gyro = method_sigmas(res)
    z = np.r_[(res.bias_gyro_radps - truth.bias_gyro_radps) / sigma_gyro,
              (res.bias_acc_mps2 - truth.bias_acc_mps2) / sigma_acc]
    return float(np.nanmax(np.abs(z)))


def run(sim, kind: str, method: str) -> dict:
    m, s = spiked(sim, kind)
    out: dict = {}
    for key, detection in (("off", False), ("on", True)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = aligner.estimate(m, s, method=method, glitch_detection=detection)
        except (InputError, ValueError) as exc:
            out[key] = f"refused: {getattr(exc, 'detail', None) or exc}"
            continue
        out[key] = error_sigma(res, sim.truth)
        if detection:
            out["found"] = "; ".join(f"{g['stream']} {g['quantity']} {g['start_s']:.2f} s x{g['samples']}"
                                     for g in res.glitches) or "none"
    return out


def _cell(v) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)[:80]


def markdown(rows: dict, methods, args, command: str, machine: str, wall_s: float) -> str:
    lines = ["# The glitch table: one spike of each kind, each method, error / sigma off and on", "",
             made_at(command), "", machine, f"Wall time {wall_s:.0f} s.", "",
             " ".join(__doc__.split("\n\n")[2].split()), "",
             f"Grade {args.grade}, {args.duration:g} s, seed {args.seed}. Cells: max |error| / sigma "
             "off -> on.", ""]
    lines += ["| glitch | found (detection on) | " + " | ".join(methods) + " |",
              "|---|---|" + "---|" * len(methods)]
    for kind, per in rows.items():
        found = next((r["found"] for r in per.values() if "found" in r), "—")
        cells = [f"{_cell(per[m]['off'])} -> {_cell(per[m]['on'])}" for m in methods]
        lines.append(f"| {kind} | {found} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grade", default="tactical")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    load, t0 = load_average(), time.time()
    sim = aligner.simulate(scenario=SCENARIO, grade=args.grade, seed=args.seed, duration_s=args.duration,
                           rate_hz=RATE_HZ)
    rows: dict = {}
    for kind in ("clean", *KINDS):
        rows[kind] = {}
        for method in methods:
            rows[kind][method] = r = run(sim, kind, method)
            print(f"{kind:28s} {method:12s} off {_cell(r['off'])} on {_cell(r['on'])}  {r.get('found', '')}",
                  flush=True)
    cmd = "python3 -m benchmarks.accuracy_glitches" + (" " + " ".join(sys.argv[1:]) if argv is None and
                                                        len(sys.argv) > 1 else "")
    args.out.write_text(markdown(rows, methods, args, cmd, machine_line(load), time.time() - t0), encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
