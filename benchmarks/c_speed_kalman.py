"""Speed of the C Kalman filter (c/aligner_kf.c) against the Python filter, and the
per-sample overhead of the online API (aligner.online).

    python3 -m benchmarks.c_speed_kalman [--epochs 1000000] [--repeats 3] [--accuracy-only]

Data: S1 paper grade, heading 45 deg, 60 s at 100 Hz (6001 epochs), written to a
temporary directory as master/slave CSV files. Updates at 10 Hz (velocity + attitude),
feedback every second, one pass (the relinearisation passes multiply every row alike).

Rows:
- C step: c/bench_runtime --kalman STATES (built by c/Makefile, -std=c99 -O2) streams
  the record from memory through init / step / read / finish until at least --epochs
  epochs have been stepped; only that loop is timed (the thread's CPU clock). Best and
  median of --repeats runs.
- C backend: aligner.estimate(..., method="kalman", backend="c", passes=1), the whole
  Python call (the C run through ctypes, the result built in Python).
- Python: the same filter in aligner/estimators/kalman/filter.py (numpy), the default batch INS and the
  streaming INS (the C runtime's algorithm in Python).
- online: aligner.online.Kalman / Differential (C backend) fed push_master + push_slave
  per epoch and estimate() after each; overhead = its time per epoch minus the C step's.
  Then the online table: the whole record pushed by push_master_many + push_slave_many
  (one call each) and by push_master + push_slave per sample, finish() at the end; the
  overhead per sample over the C step of c/bench_runtime in the same run (15 states for
  the Kalman filter, the differential step without --kalman).
Speed-up = the Python filter's CPU time (default INS) / the row's. CPU time on one core;
the machine is shared, so the wall clock is longer. The states: 15, 21 (mu and the lever
arm) and 39 (also M_a, M_g and the flexure; c/bench_runtime --kalman 39 evaluates their
columns with the slave's own samples, the Python rows with the master's IMU).

Accuracy (also alone with --accuracy-only): the C backend against the Python filter with
the same INS (ins="streaming") on the 39-state model, every estimate of every epoch:
S4 S-turn, consumer grade, 20 s at 100 Hz with the axis matrices (M_a entries 0.5 to 2
mrad, M_g 0.2 to 2 mrad) and a 1 mrad, 2 Hz flexure simulated, two passes. Per quantity
the largest |C - Python| over all epochs and entries, and that relative to the largest
|Python| of its entry's series (tests/test_c_kalman.py holds this to 1e-9).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


import numpy as np  # noqa: E402

import aligner  # noqa: E402
from aligner import online  # noqa: E402
from aligner.core.settings import KalmanSettings  # noqa: E402
from aligner.io.csv_writers import write_imu_csv, write_master_csv  # noqa: E402
from aligner.sim.simulator import simulate  # noqa: E402
from benchmarks.harness import build_bench_runtime, c_step_ns, cpu_best, cpu_model  # noqa: E402

#: the users' floor for the 21-state C Kalman step, ns of CPU time per IMU epoch
KALMAN_21_FLOOR_NS = 2000.0

def _feed_many(est, sim):
    """The whole record through push_master_many + push_slave_many, then finish()."""
    nav, sl = sim.master.nav, sim.slave
    est.push_master_many(nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad, nav.h_m)
    est.push_slave_many(sl.t_s, sl.f_b_mps2, sl.w_ib_b_radps)
    est.finish()


def _feed_each(est, sim, estimate_each: bool = False):
    """One push_master + push_slave per epoch (and estimate() after each if estimate_each),
    finish() at the end."""
    nav, sl = sim.master.nav, sim.slave
    t, rpy, v, lat, lon, h = nav.t_s, nav.rpy_rad, nav.v_ned_mps, nav.lat_rad, nav.lon_rad, nav.h_m
    f, w = sl.f_b_mps2, sl.w_ib_b_radps
    for k in range(len(t)):
        est.push_master(t[k], rpy[k], v[k], lat[k], lon[k], h[k])
        est.push_slave(t[k], f[k], w[k])
        if estimate_each:
            est.estimate()
    est.finish()


#: every option of the one state: 39 states
ALL_OPTIONS = dict(estimate_misalignment=True, estimate_lever_arm=True, estimate_scale_factor=True,
                   estimate_axis_misalignment=True, flexure="gauss-markov")
STATES = {15: {}, 21: {"estimate_misalignment": True, "estimate_lever_arm": True}, 39: ALL_OPTIONS}


def accuracy():
    """The accuracy table (module docstring): rows (quantity, max |C - Python|, relative)."""
    from aligner.estimators.kalman.method import kalman_align

    m_acc = [2e-3, -1e-3, 1.5e-3, 5e-4, -4e-4, 3e-4]
    m_gyro = [1e-3, -2e-3, 5e-4, 6e-4, -3e-4, 2e-4]
    sim = simulate("S4", heading_deg=30.0, grade="consumer", duration_s=20.0, seed=5, lever_arm_m=[1.0, -0.5, 0.3],
                   misalignment_rad=[1e-3, -2e-3, 1.5e-3], axis_matrix_acc=m_acc, axis_matrix_gyro=m_gyro,
                   flexure_sigma_rad=1e-3, flexure_freq_hz=2.0, flexure_damping=0.1)
    kw = {"grade": "consumer", **ALL_OPTIONS}
    py = kalman_align(sim.master, sim.slave, {"ins": "streaming", **kw}).details
    c = kalman_align(sim.master, sim.slave, {"backend": "c", **kw}).details
    assert np.array_equal(py.t_s, c.t_s) and len(c.state_index) == 39
    rows = []
    for name in ("bias_acc_mps2", "bias_gyro_radps", "misalignment_rad", "lever_arm_m", "axis_matrix_acc",
                 "axis_matrix_gyro", "flexure_rad", "sigma_bias_acc_mps2", "sigma_bias_gyro_radps",
                 "sigma_misalignment_rad", "sigma_lever_arm_m", "sigma_axis_matrix_acc", "sigma_axis_matrix_gyro",
                 "sigma_flexure_rad"):
        a, b = getattr(py, name)[1:], getattr(c, name)[1:]
        diff = np.abs(a - b)
        scale = np.abs(a).max(axis=0)
        rows.append((name, float(diff.max()), float((diff / scale).max())))
    p_rel = float(np.abs(py.P_final - c.P_final).max() / np.abs(py.P_final).max())
    return rows, len(py.t_s) - 1, py.passes, p_rel


def rounding_floor_s1():
    """The Python filter against itself with the slave's f scaled by 1 + 1e-15, every
    option on, on a record that does not determine M (S1 paper grade, level flight at a
    steady f, 5 s): b_a's largest change relative to its series' largest value, and the
    C backend's difference on the same record, likewise."""
    from aligner.core.data import ImuData
    from aligner.estimators.kalman.filter import run

    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=5, rate_hz=100, seed=1)
    kw = dict(passes=1, grade="paper", **ALL_OPTIONS)
    sl = sim.slave
    py = run(sim.master, sl, KalmanSettings(**kw, ins="streaming"))
    pert = run(sim.master, ImuData(sl.t_s, sl.f_b_mps2 * (1 + 1e-15), sl.w_ib_b_radps, sl.samples),
               KalmanSettings(**kw, ins="streaming"))
    c = run(sim.master, sl, KalmanSettings(**kw, backend="c"))
    scale = np.abs(py.bias_acc_mps2).max()
    return (float(np.abs(pert.bias_acc_mps2 - py.bias_acc_mps2).max() / scale),
            float(np.abs(c.bias_acc_mps2 - py.bias_acc_mps2).max() / scale))


def print_accuracy():
    rows, n_epochs, passes, p_rel = accuracy()
    print(f"accuracy, 39 states: C backend vs Python (ins=\"streaming\"), S4 consumer grade with axis matrices and "
          f"flexure, 20 s at 100 Hz, {n_epochs} update epochs, {passes} passes")
    print()
    print("| quantity | max abs difference, all epochs | relative to its series' largest value |")
    print("|---|---|---|")
    for name, d, r in rows:
        print(f"| {name} | {d:.1e} | {r:.1e} |")
    print(f"| P_final (39 x 39) | | {p_rel:.1e} (of its largest entry) |")
    print()
    floor, c_s1 = rounding_floor_s1()
    print(f"where M is not determined (S1 paper grade, level flight, 5 s, every option): the Python filter against "
          f"itself with f x (1 + 1e-15) moves b_a by {floor:.1e} of its largest value; C against Python {c_s1:.1e}")
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=1_000_000, help="epochs stepped per C timing run (>= 1e6)")
    ap.add_argument("--repeats", type=int, default=3, help="timing runs per row")
    ap.add_argument("--accuracy-only", action="store_true", help="only the 39-state accuracy table")
    ap.add_argument("--online-only", action="store_true", help="only the online table (and the C steps it needs)")
    args = ap.parse_args(argv)
    if args.accuracy_only:
        print("command: python3 -m benchmarks.c_speed_kalman --accuracy-only")
        print_accuracy()
        return

    sim = simulate("S1", heading_deg=45, grade="paper", duration_s=60, rate_hz=100, seed=1)
    n = len(sim.slave.t_s)
    c_ns = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mpath, spath = tmp / "master.csv", tmp / "slave.csv"
        write_master_csv(mpath, sim.master)
        write_imu_csv(spath, sim.slave)
        bench = build_bench_runtime(tmp / "build")
        for states in ((15,) if args.online_only else STATES):
            c_ns[states], _, stepped = c_step_ns(bench, mpath, spath, args.epochs, args.repeats, "--kalman",
                                                 str(states))
        # the differential C step, for the online rows
        c_ns["differential"] = c_step_ns(bench, mpath, spath, args.epochs, args.repeats)[0]

    if args.online_only:
        print(f"command: python3 -m benchmarks.c_speed_kalman --online-only --epochs {args.epochs} --repeats "
              f"{args.repeats}")
        print(f"data: S1 paper grade, heading 45 deg, 60 s at 100 Hz = {n} epochs; CPU: {cpu_model()}; load average "
              f"{os.getloadavg()[0]:.2f}; one core")
        print_online(online_table(sim, c_ns, args.repeats), n)
        return
    rows = []
    from aligner.estimators.kalman.filter import run

    for states, kw in STATES.items():
        kw = {"passes": 1, "grade": "paper", **kw}   # the grade given: the filter is timed, not a noise pass
        if states < 39:
            call, what = (lambda **k: aligner.estimate(sim.master, sim.slave, method="kalman", **kw, **k)), \
                "aligner.estimate(...{})"
        else:   # on S1's level flight M and the biases are one unknown: estimate()'s result flags them all
            call, what = (lambda **k: run(sim.master, sim.slave, KalmanSettings(**kw, **k))), \
                "aligner.estimators.kalman.filter.run(...{}) (the filter; S1 determines no M)"
        t_py = cpu_best(call, args.repeats)
        t_pys = cpu_best(lambda: call(ins="streaming"), 1)
        t_cb = cpu_best(lambda: call(backend="c"), args.repeats)
        best = min(c_ns[states])
        rows += [
            (f"C step, {states} states: c/bench_runtime --kalman {states}, {stepped} epochs, best of "
             f"{len(c_ns[states])} (median {statistics.median(c_ns[states]):.0f} ns)", best * 1e-9 * n, t_py),
            (f"C backend, {states} states: " + what.format(', backend="c"'), t_cb, t_py),
            (f"Python, {states} states: " + what.format("") + " (batch INS, default)", t_py, t_py),
            (f"Python, {states} states: " + what.format(', ins="streaming"'), t_pys, t_py),
        ]
    # the online filter needs the master's errors: the small ones of a simulated, error-free master
    r_sim = dict(KalmanSettings.MEASUREMENT_NOISE_FALLBACK)
    kal = (lambda: _feed_each(online.Kalman({"passes": 1, "grade": "paper", **r_sim}, rate_hz=100.0, backend="c"), sim,
                               estimate_each=True))
    dif = (lambda: _feed_each(online.Differential(None, rate_hz=100.0, backend="c"), sim, estimate_each=True))
    t_ok = cpu_best(kal, args.repeats)
    t_od = cpu_best(dif, args.repeats)
    online_rows = online_table(sim, c_ns, args.repeats)
    t_dc = cpu_best(lambda: aligner.estimate(sim.master, sim.slave, method="differential", backend="c"),
                      args.repeats)

    cc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    print(f"command: python3 -m benchmarks.c_speed_kalman --epochs {args.epochs} --repeats {args.repeats}")
    print(f"data: S1 paper grade, heading 45 deg, 60 s at 100 Hz = {n} epochs, updates at 10 Hz, feedback every "
          f"1 s, one pass; CPU: {cpu_model()}; {cc[0] if cc else 'gcc ?'}; load average "
          f"{os.getloadavg()[0]:.2f}; one core")
    print()
    wd = max(len(r[0]) for r in rows)
    print(f"| {'what':{wd}s} | {'us/epoch':>9s} | {'ms/record':>9s} | {'speed-up':>8s} |")
    print(f"|{'-' * (wd + 2)}|{'-' * 11}|{'-' * 11}|{'-' * 10}|")
    for what, cpu, ref in rows:
        print(f"| {what:{wd}s} | {cpu / n * 1e6:9.2f} | {cpu * 1e3:9.1f} | {ref / cpu:7.1f}x |")
    print()
    print_accuracy()
    best21 = min(c_ns[21])
    verdict = "meets" if best21 <= KALMAN_21_FLOOR_NS else "MISSES"
    print(f"C Kalman filter, 21 states, 10 Hz updates: {best21 / 1e3:.2f} us per IMU epoch of CPU time, {verdict} "
          f"the users' {KALMAN_21_FLOOR_NS / 1e3:g} us/epoch floor")
    k_step = min(c_ns[15]) * 1e-9
    d_step = t_dc / n
    print(f"online API (C backend), push_master + push_slave + estimate() per epoch: Kalman 15 states "
          f"{t_ok / n * 1e6:.1f} us/epoch (C step {k_step * 1e6:.1f} us: overhead {(t_ok / n - k_step) * 1e6:.1f} us); "
          f"differential {t_od / n * 1e6:.1f} us/epoch (the whole batch C call {d_step * 1e6:.2f} us/epoch: "
          f"overhead {(t_od / n - d_step) * 1e6:.1f} us)")
    print_online(online_rows, n)


def online_table(sim, c_ns, repeats):
    """(online estimator, CPU s for the record, its C step s per epoch) per way of pushing."""
    r_sim = dict(KalmanSettings.MEASUREMENT_NOISE_FALLBACK)
    make_k = (lambda: online.Kalman({"passes": 1, "grade": "paper", **r_sim}, rate_hz=100.0, backend="c"))
    make_d = (lambda: online.Differential(None, rate_hz=100.0, backend="c"))
    return [(name, cpu_best(lambda: feed(make(), sim), repeats), step)
            for name, make, step in (("Kalman 15 states", make_k, min(c_ns[15]) * 1e-9),
                                     ("differential", make_d, min(c_ns["differential"]) * 1e-9))
            for feed in (_feed_many, _feed_each)]


def print_online(online_rows, n):
    print()
    print("online API (C backend), CPU time per sample (one master solution and one slave sample), whole record; "
          "overhead = that minus the C step (c/bench_runtime, this run):")
    print()
    print("| online | pushes | us/sample | C step us/epoch | overhead us/sample |")
    print("|---|---|---|---|---|")
    for i, (name, cpu, step) in enumerate(online_rows):
        how = ("push_master_many + push_slave_many (the record in one call each), finish()" if i % 2 == 0 else
               "push_master + push_slave per sample, finish() at the end")
        print(f"| {name} | {how} | {cpu / n * 1e6:.2f} | {step * 1e6:.2f} | {(cpu / n - step) * 1e6:.2f} |")


if __name__ == "__main__":
    main()
