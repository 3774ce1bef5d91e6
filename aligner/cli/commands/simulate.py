"""`aligner simulate`: write a simulated master/slave data set (aligner.sim.simulator.simulate).

    aligner simulate --scenario S1 --heading-deg 45 --grade paper --duration-s 60 \
        --rate-hz 100 --seed 1 [--imu-samples instant] --out DIR

DIR/master.csv: columns.MASTER_NAV then the master's ideal IMU (columns.IMU_ACCEL,
columns.IMU_GYRO); DIR/slave.csv: columns.IMU; both in full double precision ('%.17g',
which round-trips every float64), the time column absolute (time_origin_s + t_s, every
digit kept) when --set time_origin_s=... is given (aligner.io.row_writer). The record is
generated and written a chunk at a time (aligner.sim.simulator.simulate_stream), so a 10-h 100-Hz
record needs no more memory than a short one. How real the record looks: --set
time_origin_s=1700000000, slave_jitter_s / master_jitter_s (s), master_rate_hz,
drop_slave / drop_master (counts), slave_gaps / master_gaps (e.g. [[20, 1.5]]: start_s,
length_s); see aligner.sim.simulator.simulate.
DIR/truth.json: the slave's biases (bias_acc_mps2, bias_gyro_radps) and every parameter
drawn or set (aligner.io.truth). --scenario also takes a JSON file holding a list of
segments (see aligner.sim.trajectory.build_trajectory); --set NAME=VALUE passes any other override
of aligner.sim.simulator.simulate (VALUE is JSON, or comma-separated numbers). The slave's axis
matrices and flexure (docs/sensor-model.md): --set axis_matrix_acc=[[1e-3,2e-4,0],
[2e-4,0,0],[0,0,-5e-4]] (symmetric 3x3, or the six entries xx,yy,zz,xy,xz,yz), likewise
axis_matrix_gyro; --set draw_axis_matrices=true (both drawn from the grade's sizes); --set
flexure_sigma_rad=1e-3 [flexure_freq_hz=2 flexure_damping=0.1] (a second-order
Gauss-Markov flexure of the mounting); truth.json records the matrices and the flexure
parameters. Wandering biases: --set bias_rw_gyro_radps_rts=1e-6 (and bias_rw_acc_mps2_rts;
random-walk densities), gm_sigma_*/gm_tau_s (Gauss-Markov), bias_ramp_acc_mps2 /
bias_ramp_gyro_radps / bias_ramp_tau_s (a temperature-like warm-up ramp); truth.json then
adds bias_*_end_* (at the last sample) and bias_*_mean_* (over the record). DIR is checked
before the run; files already in it are overwritten only with --force, and each file is
written atomically (aligner.io.output).
"""
from __future__ import annotations

import os

import numpy as np

from ...core.columns import IMU, IMU_ACCEL, IMU_GYRO, IMU_SAMPLES, INSTANT, MASTER_NAV
from ...core.grades import GRADES
from ...io.output import check_dir, staged_outputs
from ...io.row_writer import RowWriter
from ..progress import ProgressBar
from .options import parse_set

#: the files written to --out DIR
OUTPUT_FILES = ("master.csv", "slave.csv", "truth.json")
#: runs at least this long (epochs) show a progress bar unless --quiet.
PROGRESS_MIN_EPOCHS = 100_000


def register(sub) -> None:
    from ...sim.scenarios import SCENARIOS

    p = sub.add_parser("simulate", help="simulate a master INS and a slave IMU and write master.csv, slave.csv, truth.json")
    p.add_argument("--scenario", default="S1",
                   help=f"one of {', '.join(SCENARIOS)}, or a JSON file with a list of segments (default S1)")
    p.add_argument("--heading-deg", type=float, default=0.0, help="initial heading, deg (default 0)")
    p.add_argument("--grade", default="paper", choices=tuple(GRADES), help="slave sensor grade (default paper)")
    p.add_argument("--duration-s", type=float, default=None,
                   help="record length, s (default 60, or the segments' total)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="IMU and navigation rate, Hz (default 100)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random draw (default: fresh, recorded in truth.json)")
    p.add_argument("--imu-samples", default=INSTANT, choices=IMU_SAMPLES,
                   help="what an IMU sample means, for both IMUs (default instant)")
    p.add_argument("--lat-deg", type=float, default=None, help="start latitude, deg (default 35.7)")
    p.add_argument("--lon-deg", type=float, default=None, help="start longitude, deg (default 51.4)")
    p.add_argument("--h-m", type=float, default=None, help="start height, m (default 1000)")
    p.add_argument("--speed-mps", type=float, default=None, help="start speed, m/s (default 50)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="any other override of aligner.sim.simulator.simulate, e.g. --set lever_arm_m=0.5,0,0.1; how real "
                        "the record looks: time_origin_s (whole s, e.g. 1700000000: absolute stamps), "
                        "slave_jitter_s, master_jitter_s (s), master_rate_hz, drop_slave, drop_master (counts), "
                        "slave_gaps, master_gaps (e.g. [[20,1.5]]: start_s, length_s); axis matrices: "
                        "axis_matrix_acc=XX,YY,ZZ,XY,XZ,YZ (or a symmetric 3x3 JSON list), axis_matrix_gyro=..., draw_axis_matrices=true (from the grade's sizes); "
                        "flexure: --set flexure_sigma_rad=1e-3 [flexure_freq_hz=2 flexure_damping=0.1]; "
                        "wandering biases: bias_rw_acc_mps2_rts, bias_rw_gyro_radps_rts (random-walk densities), "
                        "gm_sigma_acc_mps2, gm_sigma_gyro_radps, gm_tau_s (Gauss-Markov), bias_ramp_acc_mps2, "
                        "bias_ramp_gyro_radps, bias_ramp_tau_s (a warm-up ramp); truth.json then holds the bias at "
                        "the end of the record and its mean")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--force", action="store_true",
                   help="overwrite master.csv, slave.csv, truth.json if DIR already holds them")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from ...io.truth import save_truth
    from ...sim.simulator import simulate_stream
    from ...sim.trajectory import load_scenario

    check_dir(args.out, OUTPUT_FILES, force=args.force)  # before the (possibly long) run
    overrides = parse_set(args.set, comma_lists=True)
    for key in ("lat_deg", "lon_deg", "h_m", "speed_mps"):
        val = getattr(args, key)
        if val is not None:
            overrides[key] = val
    rate = args.rate_hz
    dur = args.duration_s
    n_guess = (dur if dur is not None else 60.0) * rate if np.isfinite(rate) else 0
    show = not args.quiet and n_guess >= PROGRESS_MIN_EPOCHS
    bar = ProgressBar("simulate") if show else None
    # generated and written a chunk at a time: memory does not grow with the record
    stream = simulate_stream(scenario=load_scenario(args.scenario), heading_deg=args.heading_deg, grade=args.grade,
                             duration_s=dur, rate_hz=rate, seed=args.seed, imu_samples=args.imu_samples,
                             **overrides)

    origin = stream.time_origin_s
    with staged_outputs() as stage:      # the three files appear together, or none does
        out = stage.folder(args.out)
        with RowWriter(os.path.join(out, "master.csv"), MASTER_NAV + IMU_ACCEL + IMU_GYRO, origin) as wm, \
                RowWriter(os.path.join(out, "slave.csv"), IMU, origin) as ws:
            for j, part in enumerate(stream.chunks()):
                nav, imu = part.master.nav, part.master.imu
                wm.write(nav.t_s, np.column_stack([nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad, nav.h_m,
                                                   imu.f_b_mps2, imu.w_ib_b_radps]))
                s = part.slave
                ws.write(s.t_s, np.column_stack([s.f_b_mps2, s.w_ib_b_radps]))
                if bar is not None:
                    bar(stream.fraction_done(j))
        save_truth(os.path.join(out, "truth.json"), stream.truth, files={"master": "master.csv", "slave": "slave.csv"})
    if not args.quiet:
        p = stream.truth.params
        what = (f"{wm.rows} epochs" if wm.rows == ws.rows and p.get("master_rate_hz") is None
                else f"{ws.rows} slave samples and {wm.rows} master epochs")
        print(f"wrote {what} ({p['duration_s']} s at {p['rate_hz']} Hz) to {args.out}: "
              "master.csv, slave.csv, truth.json")
    return 0
