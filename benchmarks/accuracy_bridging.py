"""What bridging drop-outs is worth: estimates on a clean record, the same with 5 % of the
slave's interval-mean samples dropped (single drop-outs, the longer steps used as they
are), and that record conditioned by aligner.records.gaps.condition (the missing means put back).

    python3 -m benchmarks.accuracy_bridging [--seeds 4] [--methods differential,kalman]

S4 S-turn, 60 s at 100 Hz, paper grade, mean-prev samples; per seed and method the
largest |error| / sigma over the three axes of the gyro and of the accelerometer biases.
An unbridged mean-prev sample after a drop-out is taken for the mean over the whole
longer step, a model error the estimators do not know about. About 20 s per seed for the
two default methods.

Measured (4 seeds, the methods as on main before the segment runner): differential
gyro/accel 0.78-2.10 / 0.29-1.09 sigma clean, 1.69-2.69 / 0.62-2.60 with the drop-outs
raw, 0.73-1.82 / 0.25-1.08 bridged; kalman 0.79-2.05 / 0.37-1.18 clean, 2.89-4.91 /
1.76-4.76 raw, 0.74-1.83 / 0.32-1.12 bridged.
"""
from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

from aligner.records.gaps import condition
from aligner.sim.simulator import simulate

#: fraction of the slave's samples dropped (isolated single drop-outs)
DROPPED = 0.05


def run(method: str, master, slave):
    """The method on one record as it is: its estimate_segment when it has one (so that
    aligner.estimators.segments does not condition the raw record), else its estimate function."""
    from aligner.estimators.estimate import method_function
    from aligner.estimators.registry import settings_class

    fn = method_function(method)
    seg = getattr(sys.modules[fn.__module__], "estimate_segment", None)
    if seg is None:
        return fn(master, slave)
    return seg(master, slave, settings_class(method).from_kwargs(), None).result


def worst(r, truth) -> tuple[float, float]:
    """Largest |error| / sigma over the axes: gyro, accelerometer."""
    g = np.abs((r.bias_gyro_radps - truth.bias_gyro_radps) / r.sigma_bias_gyro_radps).max()
    a = np.abs((r.bias_acc_mps2 - truth.bias_acc_mps2) / r.sigma_bias_acc_mps2).max()
    return float(g), float(a)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--methods", default="differential,kalman")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")
    print("| seed | method | clean gyro / accel | drop-outs raw | bridged |")
    print("|---|---|---|---|---|")
    for seed in range(args.seeds):
        sim = simulate("S4", duration_s=60, rate_hz=100, seed=seed, imu_samples="mean-prev", grade="paper")
        m, s = sim.master, sim.slave
        rng = np.random.default_rng(seed)
        keep = np.ones(len(s), bool)
        keep[rng.choice(np.arange(5, len(s) - 5), int(DROPPED * len(s)), replace=False)] = False
        raw = s.subset(keep)
        (mb, sb), = condition(m, raw, 0.1).segments
        for method in args.methods.split(","):
            cells = []
            for mm, ss in ((m, s), (m, raw), (mb, sb)):
                try:
                    cells.append("%.2f / %.2f" % worst(run(method, mm, ss), sim.truth))
                except ValueError as exc:
                    cells.append(f"n/a ({exc})")
            print(f"| {seed} | {method} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
