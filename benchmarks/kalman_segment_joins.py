"""How the Python and C Kalman filters' whole-record results differ on a record of several segments, and how much of it is the segments' join: the Python filter carrying the earlier segments' estimate (its default), joined as the C filter (carry=False), against the C filter, with either propagation model.

python3 -m benchmarks.kalman_segment_joins [--record DIR] [--segment-s S]

DIR holds master.csv and slave.csv (default: the 10-min S4 record of
benchmarks.cost_long_records, /tmp/aligner-long/S4-paper-100Hz-600s: two 300-s segments).
The runs are aligner.estimate's (the CLI's: `aligner estimate --method kalman --set
ins=streaming` or `--set backend=c`, `--set propagation=...`); carry=False goes through
aligner.estimators.kalman.method.estimate_record. Printed per propagation model: the
largest difference of the final biases over their sigma and relative to their value.
Then why the join matters under the interval model: on simulated 60-s S4 paper-grade
records (one segment, C filter), the model change (update against step) with the IMU
starting uncorrected (passes=1, as every C segment) and corrected by a first pass's
estimate (passes=2, as a carried segment). --linearisation-only: that part alone.
"""
from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

import numpy as np

import aligner
from aligner.core.settings import KalmanSettings
from aligner.estimators.kalman import method as kalman_method
from aligner.sim.simulator import simulate
from benchmarks.harness import machine_line

RECORD = "/tmp/aligner-long/S4-paper-100Hz-600s"


@contextlib.contextmanager
def joined_as_c():
    """aligner.estimate's kalman entry with the segments joined as the C filter joins them."""
    original = kalman_method.estimate_kalman

    def entry(master, slave, **settings):
        return kalman_method.estimate_record(master, slave, KalmanSettings.from_kwargs(**settings), carry=False)

    kalman_method.estimate_kalman = entry
    try:
        yield
    finally:
        kalman_method.estimate_kalman = original


def gap(a, b) -> tuple[float, float]:
    """(largest |a - b| / a's sigma, largest |a - b| / |a|) over the final biases."""
    pull, rel = 0.0, 0.0
    for k in ("bias_acc_mps2", "bias_gyro_radps"):
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        pull = max(pull, float(np.max(np.abs(x - y) / np.asarray(getattr(a, "sigma_" + k)))))
        rel = max(rel, float(np.max(np.abs(x - y) / np.abs(x))))
    return pull, rel


def final_gap(a, b) -> float:
    """Largest |a - b| / a's sigma of the final biases of two filter outputs (KalmanOutput)."""
    return max(float(np.max(np.abs(getattr(a, k)[-1] - getattr(b, k)[-1]) / getattr(a, "sigma_" + k)[-1]))
               for k in ("bias_acc_mps2", "bias_gyro_radps"))


def linearisation(seeds=(2, 3)) -> None:
    """The interval model's change from the per-step one against where the IMU starts."""
    for seed in seeds:
        sim = simulate("S4", heading_deg=30.0, grade="paper", duration_s=60.0, seed=seed)
        moved = []
        for passes in (1, 2):
            out = {p: kalman_method.kalman_align(sim.master, sim.slave, {"backend": "c", "grade": "paper",
                                                                         "passes": passes, "propagation": p}).details
                   for p in ("step", "update")}
            moved.append(final_gap(out["step"], out["update"]))
        print(f"S4 paper 60 s seed {seed}: update against step {moved[0]:.2g} sigma with the IMU starting "
              f"uncorrected (passes=1), {moved[1]:.2g} corrected by the first pass (passes=2)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", default=RECORD)
    ap.add_argument("--segment-s", type=float, default=None, help="segment_s (default: the settings')")
    ap.add_argument("--linearisation-only", action="store_true")
    a = ap.parse_args(argv)
    print(machine_line())
    if a.linearisation_only:
        linearisation()
        return
    master, slave = str(Path(a.record) / "master.csv"), str(Path(a.record) / "slave.csv")
    extra = {} if a.segment_s is None else {"segment_s": a.segment_s}
    runs = {}
    for prop in ("step", "update"):
        kw = {"method": "kalman", "propagation": prop, **extra}
        carried = aligner.estimate(master, slave, ins="streaming", **kw)
        with joined_as_c():
            joined = aligner.estimate(master, slave, ins="streaming", **kw)
        c = aligner.estimate(master, slave, backend="c", **kw)
        runs[prop] = carried, joined, c
        print(f"propagation {prop}: {len(c.segments)} segments; Python (carrying) vs C "
              "{:.2g} sigma, {:.2g} relative; Python joined as C vs C {:.2g} sigma, {:.2g} relative; "
              "Python carrying vs joined as C {:.2g} sigma".format(*gap(carried, c), *gap(joined, c),
                                                                  gap(carried, joined)[0]))
    print("the model change (update against step): Python carrying {:.2g} sigma, joined as C {:.2g}, "
          "C {:.2g}".format(*(gap(runs["step"][i], runs["update"][i])[0] for i in range(3))))
    linearisation()


if __name__ == "__main__":
    main()
