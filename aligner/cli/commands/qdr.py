"""`aligner qdr`: calibrate one IMU of a QDR flight against another, or against the drone.

    aligner qdr --flight StraightLine/path_1 --master-imu 1 --slave-imu 4 [--out result.json]
    aligner qdr --flight DIR --slave-imu 4 --against-nav [--out result.json]

--flight is a flight folder, or a name such as Horizontal/path_5 under the QDR data
directory (ALIGNER_QDR_DIR, else ../shared/data/qdr beside the repo). IMU-to-IMU mode
(default): aligner.evaluation.qdr_calibration.relative_calibration — relative gyro and accelerometer
biases, mounting misalignment, lever arm and time offset of DOT <slave> against DOT
<master>, with HAC 1-sigma and observability flags. --against-nav: DOT <slave> against
the drone's own navigation solution (GT.csv attitude rate and specific force, its lag
estimated). The result JSON has the keys of docs/formulation.md section 7.

Data: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial
Sensors", arXiv:2310.13452, 2023 (CC BY 4.0).
"""
from __future__ import annotations

import numpy as np

from .options import refuse


def register(sub) -> None:
    p = sub.add_parser("qdr", help="calibrate IMUs of a QDR real flight (DOT vs DOT, or DOT vs the drone)",
                       description=__doc__.split("\n\n")[1])
    p.add_argument("--flight", required=True, help="flight folder, or e.g. StraightLine/path_1")
    p.add_argument("--master-imu", type=int, default=None, choices=(1, 2, 3, 4), help="reference DOT (default 1)")
    p.add_argument("--slave-imu", type=int, default=4, choices=(1, 2, 3, 4), help="calibrated DOT (default 4)")
    p.add_argument("--against-nav", action="store_true", help="slave DOT against the drone's navigation solution")
    p.add_argument("--out", help="write the result JSON here")
    p.set_defaults(func=run)


def _row(name, value, sigma, unit, scale, obs=None):
    cells = []
    for i in range(len(value)):
        flag = "" if obs is None or obs[i] else " (not observable)"
        if not np.isfinite(value[i]):  # an accelerometer-matrix entry the fit left out
            cells.append(f"{'not estimated':>21s}")
            continue
        cells.append(f"{value[i] * scale:+10.4f} ± {sigma[i] * scale:.4f}{flag}")
    return f"  {name:<26s} " + "   ".join(cells) + f"  {unit}"


def run(args) -> int:
    from ...evaluation.qdr_calibration import dot_vs_drone, drone_result, relative_calibration, relative_result
    from ...io.output import check_outputs
    from ...io.qdr import flight_dir, load_flight

    if args.against_nav and args.master_imu is not None:
        refuse("--master-imu", "with --against-nav (the reference is the drone's navigation solution)")
    master_imu = 1 if args.master_imu is None else args.master_imu
    if not args.against_nav and master_imu == args.slave_imu:
        raise ValueError("--master-imu and --slave-imu must differ")
    check_outputs((args.out,), force=True, inputs=(args.flight,))   # before the work (--out replaces a file)
    flight = load_flight(flight_dir(args.flight))
    deg = np.rad2deg(1.0)
    if args.against_nav:
        drone_cal = dot_vs_drone(flight, args.slave_imu)
        print(f"{flight.name}: DOT{args.slave_imu} against the drone's navigation solution (x y z, body axes)")
        print(_row("gyro bias", drone_cal.bias_gyro_radps, drone_cal.sigma_bias_gyro_radps, "deg/s", deg))
        print(_row("accelerometer bias", drone_cal.bias_acc_mps2, drone_cal.sigma_bias_acc_mps2, "m/s^2", 1.0))
        print(_row("misalignment", drone_cal.misalignment_rad, drone_cal.sigma_misalignment_rad, "deg", deg))
        print(f"  {'lag (DOT minus GT)':<26s} {drone_cal.lag_s * 1e3:+10.2f} ± {drone_cal.sigma_lag_s * 1e3:.2f}  ms")
        res = drone_result(drone_cal, flight, args.slave_imu)
    else:
        cal = relative_calibration(flight.imus[args.slave_imu], flight.imus[master_imu])
        obs = cal.observable
        print(f"{flight.name}: DOT{args.slave_imu} relative to DOT{master_imu} (x y z, slave body axes)")
        print(_row("relative gyro bias", cal.bias_gyro_radps, cal.sigma_bias_gyro_radps, "deg/s", deg, obs["bias_gyro"]))
        print(_row("relative accelerometer bias", cal.bias_acc_mps2, cal.sigma_bias_acc_mps2, "m/s^2", 1.0, obs["bias_acc"]))
        print(_row("misalignment", cal.misalignment_rad, cal.sigma_misalignment_rad, "deg", deg, obs["misalignment"]))
        print(_row("lever arm", cal.lever_arm_m, cal.sigma_lever_arm_m, "m", 1.0, obs.get("lever_arm")))
        print(f"  {'time offset (slave later)':<26s} {cal.time_offset_s * 1e3:+10.2f} ± "
              f"{cal.sigma_time_offset_s * 1e3:.2f}  ms")
        for label, m, sm, key in (("gyro ", cal.axis_matrix_gyro, cal.sigma_axis_matrix_gyro, "axis_matrix_gyro"),
                                  ("accel", cal.axis_matrix_acc, cal.sigma_axis_matrix_acc, "axis_matrix_acc")):
            # docs/sensor-model.md: diagonal scale factors, off-diagonal axis misalignments (1e-3)
            for name, cells in (("xx yy zz", ((0, 0), (1, 1), (2, 2))), ("xy xz yz", ((0, 1), (0, 2), (1, 2)))):
                print(_row(f"{label[:5]} M {name}", [m[c] for c in cells], [sm[c] for c in cells], "1e-3", 1e3,
                           [obs[key][a][b] for a, b in cells]))
        print(f"  gyro residual RMS {np.round(cal.gyro_rms_radps * deg, 3)} deg/s "
              f"(with the time offset fixed at 0: {np.round(cal.gyro_rms_no_offset_radps * deg, 3)})")
        res = relative_result(cal, flight, master_imu, args.slave_imu)
    if args.out:
        res.save_json(args.out)
        print(f"wrote {args.out}")
    return 0
