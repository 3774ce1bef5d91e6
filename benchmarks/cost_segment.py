"""What one segment costs (aligner.estimators.segments: long records are cut every segment_s = 300 s
and the slave INS restarts from the master at each cut), in a fresh process.

    python3 -m benchmarks.cost_segment estimate kalman paper          # one 300-s 100-Hz segment
    python3 -m benchmarks.cost_segment estimate differential consumer --set feedback_interval_s=1
    python3 -m benchmarks.cost_segment vertical paper --duration 300   # the open-loop INS's vertical channel
    python3 -m benchmarks.cost_segment vertical consumer --feedback 1  # and between restarts every 1 s

estimate: simulates the S-turn S4 (duration_s, rate_hz; seed 1), then times
aligner.estimate(method=...) on it (the whole record: one segment) and prints one JSON
line: wall and CPU time of the estimate, s (with --repeat, of each run: the first
carries the one-time imports, ~2 s, and a C build if the sources changed; CPU time is
the steadier figure on a shared machine); peak RSS of the process (resource.getrusage, the
simulation included) and the RSS before the estimate, MB; the bias errors over sigma.
vertical: integrates the slave IMU open loop (aligner.core.ins.integrate from the master's
state at t0, no feedback) over the record and prints the vertical channel's velocity
and height errors at the end, with the horizontal ones for comparison.

Run each in its own process (peak RSS is the process's).
"""
from __future__ import annotations

import argparse
import json
import resource
import time
import warnings

import numpy as np


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _value(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return {"none": None, "true": True, "false": False}.get(text.lower(), text)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("estimate", "vertical"))
    ap.add_argument("args", nargs="+", help="estimate: METHOD GRADE; vertical: GRADE")
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--set", action="append", default=[], help="a setting, name=value")
    ap.add_argument("--feedback", type=float, default=None, help="vertical: also the differential run's slave INS "
                    "with feedback every this many s")
    ap.add_argument("--repeat", type=int, default=1, help="estimate: run it this many times in the process (the "
                    "first carries the imports and the C build check)")
    a = ap.parse_args()
    warnings.simplefilter("ignore")
    import aligner
    from aligner.sim.simulator import simulate

    grade = a.args[-1]
    sim = simulate("S4", heading_deg=30.0, grade=grade, duration_s=a.duration, rate_hz=a.rate, seed=1)
    if a.what == "vertical":
        from aligner.core.ins import integrate

        nav = sim.master.nav
        sol = integrate(sim.slave.t_s, sim.slave.f_b_mps2, sim.slave.w_ib_b_radps, nav.at(0),
                        imu_samples=sim.slave.samples)
        dv = sol.v_ned_mps[-1] - nav.v_ned_mps[-1]
        out = {"grade": grade, "duration_s": a.duration, "open_loop_dv_down_mps": float(dv[2]),
               "open_loop_dh_m": float(sol.h_m[-1] - nav.h_m[-1]), "open_loop_dv_north_mps": float(dv[0]),
               "open_loop_dv_east_mps": float(dv[1])}
        if a.feedback:
            # with feedback the slave INS restarts every interval: its largest error in between
            from aligner.estimators.differential import DifferentialSettings, run

            d = run(sim.master, sim.slave, DifferentialSettings(feedback_interval_s=a.feedback))
            out.update({"feedback_interval_s": a.feedback, "max_abs_dv_down_mps": float(np.abs(d.dv_mps[:, 2]).max()),
                        "max_abs_dh_m": float(np.abs(d.dp[:, 2]).max())})
        print(json.dumps(out))
        return
    method = a.args[0]
    settings = dict(s.split("=", 1) for s in a.set)
    settings = {k: _value(v) for k, v in settings.items()}
    if method == "kalman":
        settings.setdefault("grade", grade)
    before = _rss_mb()
    walls, cpus = [], []
    for _ in range(a.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = aligner.estimate(sim.master, sim.slave, method=method, **settings)
        walls.append(round(time.perf_counter() - t0, 2))
        cpus.append(round(time.process_time() - c0, 2))
    wall = walls[0] if len(walls) == 1 else walls
    cpu = cpus[0] if len(cpus) == 1 else cpus
    truth = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
    est = np.r_[res.bias_acc_mps2, res.bias_gyro_radps]
    sig = np.r_[res.sigma_bias_acc_mps2, res.sigma_bias_gyro_radps]
    print(json.dumps({"method": method, "grade": grade, "settings": settings, "duration_s": a.duration,
                      "rate_hz": a.rate, "wall_s": wall, "cpu_s": cpu, "peak_rss_mb": round(_rss_mb(), 1),
                      "rss_before_estimate_mb": round(before, 1),
                      "error_over_sigma": [round(float(v), 2) for v in (est - truth) / sig]}))


if __name__ == "__main__":
    main()
