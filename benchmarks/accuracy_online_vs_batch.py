"""The online estimators (aligner.online) against the batch method with the same settings:
max relative difference of the final biases and of their sigmas.

    python3 -m benchmarks.accuracy_online_vs_batch [--duration 20] [--markdown]

Records: simulated S4 (heading 30 deg, 100 Hz, --duration s, seed 7), paper grade for
the default settings, consumer grade (lever arm 0.8, -0.3, 0.2 m) for the explicit
ones, each written to CSV and read back as a live source would give it. Every sample
is pushed (master and slave at each epoch) and finish() is called; its estimate is
compared with the batch result's last epoch:

- kalman: aligner.estimate(..., method="kalman") details' last row (the filter's
  numbers, before the observability flags), biases (and misalignment, lever arm when
  estimated) and their sigmas;
- differential: the result's biases and sigmas.

Batch references: backend="c", and backend="python" with ins="streaming" (the online
estimators run the streaming INS: the C runtime's). The Kalman filter online needs the
master's errors (sigma_velocity_mps, sigma_attitude_rad, sigma_position_m): the
"default" row gives it what the batch measured from the record (result.settings of a
batch run with them left None), so the row is also the batch with them left None.
relative difference = max over the components of |online - batch| / |batch|.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import aligner
from aligner import online
from aligner.estimators.kalman.noise import MEASUREMENT_NOISE_NAMES
from aligner.io.csv_files import load_imu, load_master
from aligner.records.plausibility import PlausibilityWarning
from aligner.sim.simulator import simulate
from benchmarks.harness import write_record

ROOT = Path(__file__).resolve().parent.parent

RATE_HZ = 100.0


def record(grade: str, duration_s: float, folder: Path, **overrides):
    """(master, slave) of a simulated S4 record through CSV."""
    sim = simulate("S4", heading_deg=30.0, grade=grade, duration_s=duration_s, rate_hz=RATE_HZ, seed=7, **overrides)
    mpath, spath = write_record(folder, sim, f"master_{grade}.csv", f"slave_{grade}.csv")
    return load_master(mpath), load_imu(spath)


def feed(est, master, slave):
    """Every epoch pushed (master first), then finish(): the final OnlineEstimate."""
    nav = master.nav
    for k in range(len(slave.t_s)):
        est.push_master(nav.t_s[k], nav.rpy_rad[k], nav.v_ned_mps[k], nav.lat_rad[k], nav.lon_rad[k], nav.h_m[k])
        est.push_slave(slave.t_s[k], slave.f_b_mps2[k], slave.w_ib_b_radps[k])
    return est.finish()


def online_vectors(e):
    """(values, sigmas) of an OnlineEstimate: biases, then misalignment and lever arm when estimated."""
    vals = [e.bias_acc_mps2, e.bias_gyro_radps]
    sigs = [e.sigma_bias_acc_mps2, e.sigma_bias_gyro_radps]
    for v, s in ((e.misalignment_rad, e.sigma_misalignment_rad), (e.lever_arm_m, e.sigma_lever_arm_m)):
        if v is not None:
            vals.append(v)
            sigs.append(s)
    return np.concatenate(vals), np.concatenate(sigs)


def batch_vectors(method: str, res):
    """The batch result's final values and sigmas in online_vectors' order."""
    if method == "differential":
        # the method's own sigma: the batch widens the end value's by the walk the whole
        # record shows, which the online method cannot know (docs/online.md)
        from aligner.estimators.wander import method_sigmas

        return np.r_[res.bias_acc_mps2, res.bias_gyro_radps], np.r_[method_sigmas(res)]
    d = res.details
    vals = [d.bias_acc_mps2[-1], d.bias_gyro_radps[-1]]
    sigs = [d.sigma_bias_acc_mps2[-1], d.sigma_bias_gyro_radps[-1]]
    for v, s in ((d.misalignment_rad, d.sigma_misalignment_rad), (d.lever_arm_m, d.sigma_lever_arm_m)):
        if v is not None:
            vals.append(v[-1])
            sigs.append(s[-1])
    return np.concatenate(vals), np.concatenate(sigs)


def rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def cases(duration_s: float, folder: Path):
    """(method, label, settings, (master, slave)) of the table's rows."""
    paper = record("paper", duration_s, folder)
    consumer = record("consumer", duration_s, folder, lever_arm_m=[0.8, -0.3, 0.2])
    # what the batch measures from the record when the master's errors are left None
    measured = aligner.estimate(*paper, method="kalman", backend="c", grade="paper").settings
    r = {k: measured[k] for k in MEASUREMENT_NOISE_NAMES}
    kal_explicit = {"grade": "consumer", "passes": 1, "estimate_lever_arm": True,
                    "measurements": "velocity+attitude+position", "measurement_rate_hz": 20.0,
                    "feedback_interval_s": 2.0, "rw_bias_gyro_radps_rts": 1e-5, "sigma_velocity_mps": 0.01,
                    "sigma_attitude_rad": 1e-4, "sigma_position_m": 0.5}
    dif_explicit = {"feedback_interval_s": 1.0, "filter": "lowpass", "lowpass_tau_s": 2.0, "solve": "linear",
                    "misalignment_order": 2}
    return [("kalman", "default", {"grade": "paper", **r}, paper),
            ("kalman", "explicit", kal_explicit, consumer),
            ("differential", "default", {}, paper),
            ("differential", "explicit", dif_explicit, consumer)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="record length, s (default 20)")
    ap.add_argument("--markdown", action="store_true", help="a Markdown table (docs/online.md)")
    args = ap.parse_args(argv)
    # the plausibility checks judge the estimates, not their agreement: not this table's business
    warnings.simplefilter("ignore", PlausibilityWarning)
    t0 = time.perf_counter()
    rows, used = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for method, label, settings, (master, slave) in cases(args.duration, Path(tmp)):
            used.append(f"{method} {label}: {settings or 'none'}")
            ref = {"c": batch_vectors(method, aligner.estimate(master, slave, method=method, backend="c",
                                                               **settings)),
                   "python": batch_vectors(method, aligner.estimate(master, slave, method=method, backend="python",
                                                                    ins="streaming", **settings))}
            cls = online.Kalman if method == "kalman" else online.Differential
            for backend in ("c", "python"):
                got = online_vectors(feed(cls(settings or None, rate_hz=RATE_HZ, backend=backend), master, slave))
                rows.append((method, label, backend,
                             rel(got[0], ref["c"][0]), rel(got[1], ref["c"][1]),
                             rel(got[0], ref["python"][0]), rel(got[1], ref["python"][1])))
    head = ("method", "settings", "online backend", "biases vs batch c", "sigmas vs batch c",
            "biases vs batch python", "sigmas vs batch python")
    if args.markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for r in rows:
            print("| " + " | ".join([r[0], r[1], r[2], *(f"{v:.1e}" for v in r[3:])]) + " |")
    else:
        for r in rows:
            print(f"{r[0]:13s} {r[1]:9s} {r[2]:7s} " + "  ".join(f"{v:.1e}" for v in r[3:]))
    print("\nsettings (the kalman default's master errors: what the batch measured from the record):")
    for u in used:
        print(f"- {u}")
    print(f"\n{args.duration:g}-s records; {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
