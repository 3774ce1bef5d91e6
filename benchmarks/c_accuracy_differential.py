"""Accuracy of the C runtime's differential method against the simulated truth (c/README.md).

    python3 -m benchmarks.c_accuracy_differential

Paper grade, 60 s at 100 Hz, default settings with backend="c": S1 at the eight headings
(seeds 100-107, instant samples), S2-S4 at heading 0 (seed 100) with every sample
meaning. Prints the worst relative error of the six biases at 3 s and at 60 s.
"""
from __future__ import annotations

import warnings

import numpy as np

import aligner
from aligner.core import columns as C
from aligner.sim.simulator import simulate


def main() -> None:
    warnings.simplefilter("ignore")          # the consistency warnings of single runs
    for sc, heads, meanings in (("S1", range(0, 360, 45), ("instant",)),
                                ("S2", [0], ("instant", "mean-prev", "mean-next")),
                                ("S3", [0], ("instant", "mean-prev", "mean-next")),
                                ("S4", [0], ("instant", "mean-prev", "mean-next"))):
        w3 = w60 = 0.0
        for i, hd in enumerate(heads):
            for samples in meanings:
                sim = simulate(sc, heading_deg=hd, grade="paper", duration_s=60, seed=100 + i, imu_samples=samples)
                r = aligner.estimate(sim.master, sim.slave, method="differential", backend="c")
                est = np.column_stack([r.series[c] for c in C.SERIES_BIAS])
                t = r.series[C.TIME] - r.series[C.TIME][0]
                tr = np.r_[sim.truth.bias_acc_mps2, sim.truth.bias_gyro_radps]
                k = int(np.searchsorted(t, 3.0 - 1e-9))
                w3 = max(w3, float(np.max(np.abs(est[k] - tr) / np.abs(tr))))
                w60 = max(w60, float(np.max(np.abs(est[-1] - tr) / np.abs(tr))))
        print(f"{sc}: worst {100 * w3:.2f} % at 3 s, {100 * w60:.3f} % at 60 s")


if __name__ == "__main__":
    main()
