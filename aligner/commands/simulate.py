"""`aligner simulate`: write a simulated master/slave data set (aligner.sim.simulate).

    aligner simulate --scenario S1 --heading-deg 45 --grade paper --duration-s 60 \
        --rate-hz 100 --seed 1 [--imu-samples instant] --out DIR

DIR/master.csv: columns.MASTER_NAV then the master's ideal IMU (columns.IMU_ACCEL,
columns.IMU_GYRO); DIR/slave.csv: columns.IMU; both in full double precision ('%.17g',
which round-trips every float64). DIR/truth.json: the slave's biases (bias_acc_mps2,
bias_gyro_radps) and every parameter drawn or set. --scenario also takes a JSON file
holding a list of segments (see aligner.sim.build_trajectory); --set NAME=VALUE passes any
other override of aligner.sim.simulate (VALUE is JSON, or comma-separated numbers).
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from ..columns import IMU, IMU_ACCEL, IMU_GYRO, IMU_SAMPLES, MASTER_NAV, RESULT_BIAS_ACC, RESULT_BIAS_GYRO

#: runs at least this long (epochs) show a progress bar unless --quiet.
PROGRESS_MIN_EPOCHS = 100_000
_CHUNK_ROWS = 20_000


def register(sub) -> None:
    from ..sim import GRADES, SCENARIOS

    p = sub.add_parser("simulate", help="simulate a master INS and a slave IMU and write master.csv, slave.csv, truth.json")
    p.add_argument("--scenario", default="S1",
                   help=f"one of {', '.join(SCENARIOS)}, or a JSON file with a list of segments (default S1)")
    p.add_argument("--heading-deg", type=float, default=0.0, help="initial heading, deg (default 0)")
    p.add_argument("--grade", default="paper", choices=tuple(GRADES), help="slave sensor grade (default paper)")
    p.add_argument("--duration-s", type=float, default=None,
                   help="record length, s (default 60, or the segments' total)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="IMU and navigation rate, Hz (default 100)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random draw (default: fresh, recorded in truth.json)")
    p.add_argument("--imu-samples", default="instant", choices=IMU_SAMPLES,
                   help="what an IMU sample means, for both IMUs (default instant)")
    p.add_argument("--lat-deg", type=float, default=None, help="start latitude, deg (default 35.7)")
    p.add_argument("--lon-deg", type=float, default=None, help="start longitude, deg (default 51.4)")
    p.add_argument("--h-m", type=float, default=None, help="start height, m (default 1000)")
    p.add_argument("--speed-mps", type=float, default=None, help="start speed, m/s (default 50)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="any other override of aligner.sim.simulate, e.g. --set lever_arm_m=0.5,0,0.1")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


class ProgressBar:
    """A tiny progress bar on a stream: redrawn in place on a terminal, one line per 10 %
    otherwise (so logs stay short)."""

    def __init__(self, label: str, stream=None, width: int = 30):
        self.label, self.width = label, width
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1

    def __call__(self, fraction: float) -> None:
        pct = int(100 * min(max(fraction, 0.0), 1.0))
        if self.tty:
            if pct != self._last:
                n = pct * self.width // 100
                self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (self.width - n)}] {pct:3d}%")
                if pct == 100:
                    self.stream.write("\n")
                self.stream.flush()
        elif pct // 10 != self._last // 10 or (pct == 100 and self._last != 100):
            self.stream.write(f"{self.label}: {pct}%\n")
            self.stream.flush()
        self._last = pct


def _parse_set(items):
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        name, text = item.split("=", 1)
        name = name.strip()
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            try:
                value = [float(x) for x in text.split(",")]
            except ValueError:
                value = text            # a plain string (e.g. misalignment_form=linear)
            else:
                value = value[0] if len(value) == 1 else value
        out[name] = value
    return out


def _scenario(arg):
    from ..sim import SCENARIOS

    if arg in SCENARIOS:
        return arg
    if os.path.isfile(arg):
        with open(arg, encoding="utf-8") as fh:
            try:
                segs = json.load(fh)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{arg}: not valid JSON ({exc})") from None
        if not isinstance(segs, list):
            raise ValueError(f"{arg}: expected a JSON list of segments")
        return segs
    raise ValueError(f"unknown scenario {arg!r}: give one of {', '.join(SCENARIOS)} or a JSON file of segments")


def _write_csv(path, columns, arrays, progress=None):
    """Plain CSV, one header row, '%.17g' (exact float64 round trip), in chunks."""
    data = np.column_stack(arrays)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(columns) + "\n")
        for c0 in range(0, len(data), _CHUNK_ROWS):
            np.savetxt(fh, data[c0:c0 + _CHUNK_ROWS], fmt="%.17g", delimiter=",")
            if progress is not None:
                progress(min(1.0, (c0 + _CHUNK_ROWS) / len(data)))


def run(args) -> int:
    from ..sim import simulate

    overrides = _parse_set(args.set)
    for key in ("lat_deg", "lon_deg", "h_m", "speed_mps"):
        val = getattr(args, key)
        if val is not None:
            overrides[key] = val
    rate = args.rate_hz
    dur = args.duration_s
    n_guess = (dur if dur is not None else 60.0) * rate if np.isfinite(rate) else 0
    show = not args.quiet and n_guess >= PROGRESS_MIN_EPOCHS
    bar = ProgressBar("simulate") if show else None
    sim = simulate(scenario=_scenario(args.scenario), heading_deg=args.heading_deg, grade=args.grade,
                   duration_s=dur, rate_hz=rate, seed=args.seed, imu_samples=args.imu_samples,
                   progress=bar, **overrides)

    os.makedirs(args.out, exist_ok=True)
    nav, imu, slave = sim.master.nav, sim.master.imu, sim.slave
    write_bar = ProgressBar("write") if show else None
    half = (lambda x: write_bar(0.5 * x)) if write_bar else None
    _write_csv(os.path.join(args.out, "master.csv"), MASTER_NAV + IMU_ACCEL + IMU_GYRO,
               [nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad, nav.h_m,
                imu.f_b_mps2, imu.w_ib_b_radps], half)
    half = (lambda x: write_bar(0.5 + 0.5 * x)) if write_bar else None
    _write_csv(os.path.join(args.out, "slave.csv"), IMU, [slave.t_s, slave.f_b_mps2, slave.w_ib_b_radps], half)
    truth = {RESULT_BIAS_ACC: sim.truth.bias_acc_mps2.tolist(), RESULT_BIAS_GYRO: sim.truth.bias_gyro_radps.tolist()}
    truth.update({k: v for k, v in sim.truth.params.items() if k not in truth})
    truth["files"] = {"master": "master.csv", "slave": "slave.csv"}
    with open(os.path.join(args.out, "truth.json"), "w", encoding="utf-8") as fh:
        json.dump(truth, fh, indent=2, allow_nan=False)
        fh.write("\n")
    if not args.quiet:
        print(f"wrote {len(nav)} epochs ({sim.truth.params['duration_s']} s at {sim.truth.params['rate_hz']} Hz) "
              f"to {args.out}: master.csv, slave.csv, truth.json")
    return 0
