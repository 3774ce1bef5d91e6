"""Speed of the windowed least-squares estimator and the IMU-to-IMU regression, one core.

    python3 -m benchmarks.speed_windowed [--repeat 5] [--markdown]

Pins the process to one CPU (os.sched_setaffinity) and numpy's BLAS to one thread, then
times, on S3 (wing rock) tactical grade, 60 s at 100 Hz (6001 epochs), best of --repeat:

- prepare: slave INS (aligner.core.ins.integrate), eps/dv/dp, the CasADi inputs;
- growing: the growing window fed every 1 s (60 updates, warm-started) plus its final
  Gauss-Newton pass, from prepared data; "growing, total" adds prepare;
- batch: one Gauss-Newton solve over the record;
- sliding: a 10 s sliding window fed every 0.1 s (600 updates), from prepared data;
  real-time factor = 60 s / wall time;
- imu: the IMU-to-IMU regression (method "imu") from the raw records;
each for the six biases, and the growing window also with mu estimated.

The compiled CasADi step (aligner.estimators.windowed.solve._compiled_step) is built before timing (it is
compiled once per machine and cached); its build time is printed separately.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from benchmarks.harness import load_average, machine_line

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")



def best_of(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = ap.parse_args(argv)
    load0 = load_average()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    from aligner.core.grades import noise_densities
    from aligner.estimators.estimate import estimate
    from aligner.estimators.windowed import solve as WS
    from aligner.estimators.windowed.data import prepare
    from aligner.estimators.windowed.solve import active_mask, gauss_newton
    from aligner.estimators.windowed.windows import GrowingWindow, SlidingWindow
    from aligner.sim.simulator import simulate

    sim = simulate("S3", grade="tactical", seed=1, duration_s=60.0)
    duration = float(sim.slave.t_s[-1] - sim.slave.t_s[0])
    n_acc, n_gyro = noise_densities("tactical", 100.0)
    rows = []
    for label, mu in (("biases", False), ("biases + mu", True)):
        active = active_mask(estimate_misalignment=mu)
        t0 = time.perf_counter()
        WS._compiled_step(tuple(bool(a) for a in active))
        build = time.perf_counter() - t0

        def prep():
            return prepare(sim.master, sim.slave, n_acc=n_acc, n_gyro=n_gyro, need_kinematics=mu)

        t_prep, data = best_of(prep, args.repeat)
        n_steps = len(data.dt_s)
        gauss_newton(data, active)  # warm the mapped functions of these sizes

        def growing():
            g = GrowingWindow(data, active)
            for k in list(range(100, n_steps, 100)) + [n_steps]:
                g.update(k)
            g.finish()
            return g

        def sliding():
            s = SlidingWindow(data, active, 1000)
            for k in list(range(10, n_steps, 10)) + [n_steps]:
                s.update(k)
            return s

        t_grow, g = best_of(growing, args.repeat)
        t_batch, _ = best_of(lambda: gauss_newton(data, active), args.repeat)
        rows.append((f"prepare (slave INS, inputs) [{label}]", t_prep, duration / t_prep, ""))
        rows.append((f"growing window, 60 updates + final pass [{label}]", t_grow, duration / t_grow,
                     f"{g.relinearisations} re-linearisations"))
        rows.append((f"growing window, total with prepare [{label}]", t_prep + t_grow, duration / (t_prep + t_grow),
                     "target < 1 s" if not mu else ""))
        rows.append((f"batch Gauss-Newton [{label}]", t_batch, duration / t_batch, ""))
        if not mu:
            t_slide, _ = best_of(sliding, args.repeat)
            rows.append((f"sliding window 10 s, 600 updates [{label}]", t_slide, duration / t_slide,
                         f"{1e3 * t_slide / 600:.2f} ms per update; target > 100x real time"))
        rows.append((f"(compile the CasADi step, once per machine) [{label}]", build, float("nan"), "cached"))

    t_imu, _ = best_of(lambda: estimate(sim.master, sim.slave, method="imu", grade="tactical"), args.repeat)
    rows.append(("imu-to-imu regression, from raw records [biases]", t_imu, duration / t_imu, ""))
    t_imu2, _ = best_of(lambda: estimate(sim.master, sim.slave, method="imu", grade="tactical",
                                         estimate_misalignment=True, estimate_lever_arm=True,
                                         estimate_time_offset=True), args.repeat)
    rows.append(("imu-to-imu regression [biases + mu + lever arm + time offset]", t_imu2, duration / t_imu2, ""))

    print(f"S3 tactical, {duration:g} s at 100 Hz ({len(sim.slave.t_s)} epochs), one core, best of {args.repeat}")
    print(machine_line(load0))
    if args.markdown:
        print("| stage | wall time s | x real time | note |\n|---|---|---|---|")
        for name, t, rt, note in rows:
            print(f"| {name} | {t:.3f} | {'' if rt != rt else f'{rt:.0f}'} | {note} |")
    else:
        w = max(len(r[0]) for r in rows)
        print(f"{'stage':{w}s}  {'wall s':>8s}  {'x real time':>11s}  note")
        for name, t, rt, note in rows:
            print(f"{name:{w}s}  {t:8.3f}  {'' if rt != rt else f'{rt:11.0f}':>11s}  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
