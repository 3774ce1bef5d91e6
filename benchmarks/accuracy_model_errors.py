"""What an unmodelled mounting misalignment, lever arm or time offset does to the
differential method, and whether its consistency check flags it.

    python3 -m benchmarks.accuracy_model_errors

Paper grade, heading 0, 60 s at 100 Hz, seed 1; each row one model error in the
simulated slave that the differential method assumes absent. Prints the worst relative
error of the accelerometer and gyro biases, per axis, and the result's consistency
statistic with its band (aligner.diagnostics.consistency).
"""
from __future__ import annotations

import numpy as np

import aligner
from aligner.sim.simulator import simulate

CASES = (
    ("none", "S1", {}),
    ("none", "S4", {}),
    ("mu 0.1 mrad about x", "S1", dict(misalignment_rad=[1e-4, 0, 0])),
    ("mu 0.1 mrad about x", "S4", dict(misalignment_rad=[1e-4, 0, 0])),
    ("mu 0.1 mrad about z", "S4", dict(misalignment_rad=[0, 0, 1e-4])),
    ("lever arm (1, 0.5, 0.2) m", "S1", dict(lever_arm_m=[1.0, 0.5, 0.2])),
    ("lever arm (1, 0.5, 0.2) m", "S4", dict(lever_arm_m=[1.0, 0.5, 0.2])),
    ("time offset 1 ms", "S4", dict(time_offset_s=1e-3)),
)


def main() -> None:
    print("| model error | scenario | acc error % (x, y, z) | gyro error % (x, y, z) | consistency | flagged |")
    print("|---|---|---|---|---|---|")
    for label, sc, kw in CASES:
        sim = simulate(sc, heading_deg=0.0, grade="paper", duration_s=60.0, seed=1, **kw)
        r = aligner.estimate(sim.master, sim.slave, method="differential")
        ea = 100 * (r.bias_acc_mps2 - sim.truth.bias_acc_mps2) / np.abs(sim.truth.bias_acc_mps2)
        eg = 100 * (r.bias_gyro_radps - sim.truth.bias_gyro_radps) / np.abs(sim.truth.bias_gyro_radps)
        c = r.consistency
        print(f"| {label} | {sc} | {', '.join(f'{v:+.3g}' for v in ea)} | {', '.join(f'{v:+.3g}' for v in eg)} | "
              f"{c['statistic']:.3g} in [{c['band'][0]:.2f}, {c['band'][1]:.2f}] | "
              f"{'no' if c['consistent'] else 'yes'} |")


if __name__ == "__main__":
    main()
