"""Every method on a real-like record against the same record clean: error and sigma ratio.

    python3 -m benchmarks.accuracy_real_like [--methods differential,windowed,imu,kalman]
        [--grades paper,tactical] [--seed 1]
    python3 -m benchmarks.accuracy_real_like --by-feature windowed paper   (each feature alone)

The real-like record (REAL_LIKE): what a vehicle's log looks like — Unix-epoch stamps
(time_origin_s 1.7e9), +-0.3 ms jitter on both streams, the master (navigation and IMU)
at 50 Hz beside the 100-Hz slave, 25 single slave samples dropped and a 1.5-s slave gap
at 30 s. The clean record: the same scenario, grade and seed without any of it (S4
S-turns, 60 s, instant samples), so the slave's biases and noise are the same draws.
Both through aligner.estimate (the master IMU is in the master, for the imu method).

Columns per method and grade: the largest |estimate - truth| / sigma over the six bias
axes on the real-like and on the clean record; the sigma ratio real-like / clean (acc,
gyro: the largest over the axes); and the ratio the lost time and the restart explain:

- lost time: the gap and the drop-outs leave T_used = 60 - 1.5 - 25 x 0.01 = 58.25 s of
  the clean record's T_clean = 60 s; an estimate whose information grows in proportion
  to the time (white noise on every sample) has sigma ratio sqrt(T_clean / T_used) =
  1.015 (the bridged samples are counted as lost: an upper bound);
- restart: after the gap the record is two segments, [0, 30] s and [31.5, 60] s, each
  estimated on its own (the INS-based methods restart the slave INS from the master)
  and combined by information. What a restart costs depends on the method (an
  estimate that draws on a drift growing over the whole record, e.g. a tilt from the
  gyro bias, has information growing faster than the time and loses more by the
  split; a sigma estimated from the residuals moves with the stretch it sees), so it
  is measured, not assumed: each segment of the CLEAN record is estimated alone and
  the two combined per axis, sigma_2seg = (sigma_A^-2 + sigma_B^-2)^-1/2; "expected" =
  sigma_2seg / sigma_clean. For the imu method (a regression on every sample, whose
  information is proportional to the time) it is sqrt(60 / 58.5) = 1.013, the
  lost-time ratio of the gap alone, as derived above.
Every method measures the slave's noise from the record it is given (or takes the
grade's), and its sigma scales with that density N; a re-measurement on a record that
differs in its grid or its length moves N by a few % up to ~15 % (an Allan variance
from a minute of data), which is the noise estimate's scatter, not information. So the
ratios compare sigma / N (each estimate's own reported N): "sigma ratio" in the table is
the raw one, "per noise density" and "expected" are normalised.
The check (tests/test_real_records.py): |error| <= 3 sigma on every axis, and the
real-like ratio per noise density within a factor ALLOWANCE = 1.05 of the expected one
on every axis.
The real-like record is that two-segment record plus the jitter, the 50-Hz master and
the 25 drop-outs, on the same noise draws; the allowance, 5 %, covers what the
reference leaves out: the bridged samples (+0.2 % in sigma if they carried nothing),
the normalisation by each axis's own density (an INS-based method's accelerometer
sigma also owes something to the gyro noise, through the tilt) and combining per axis
rather than by the full information (the axes' correlations differ between the
segments). Measured: after the normalisation every method's expected ratio is the
lost-time ratio of the gap, sqrt(60 / 58.5) = 1.013, to 0.6 % (python3
benchmarks/accuracy_real_like.py), so the restart costs no information beyond the
time lost, for these methods on S4 in a minute.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

import aligner
from aligner.core.data import MasterData, NavSolution
from aligner.estimators.wander import method_sigmas
from aligner.sim.simulator import simulate

METHODS = ("differential", "windowed", "imu", "kalman")
GRADES = ("paper", "tactical")
SCENARIO = "S4"
DURATION_S = 60.0
RATE_HZ = 100.0
GAP = (30.0, 1.5)
DROPS = 25
REAL_LIKE = dict(time_origin_s=1_700_000_000, slave_jitter_s=3e-4, master_jitter_s=3e-4, master_rate_hz=50.0,
                 drop_slave=DROPS, slave_gaps=[list(GAP)])
T_USED_S = DURATION_S - GAP[1] - DROPS / RATE_HZ
LOST_TIME_RATIO = math.sqrt(DURATION_S / T_USED_S)
ALLOWANCE = 1.05
AXES = ("acc x", "acc y", "acc z", "gyro x", "gyro y", "gyro z")


def _cut(sim, lo, hi):
    """The clean simulation's master and slave over lo <= t <= hi (s)."""
    m, s = sim.master, sim.slave
    km = (m.nav.t_s >= lo - 1e-9) & (m.nav.t_s <= hi + 1e-9)
    nav = NavSolution(t_s=m.nav.t_s[km], rpy_rad=m.nav.rpy_rad[km], v_ned_mps=m.nav.v_ned_mps[km],
                      lat_rad=m.nav.lat_rad[km], lon_rad=m.nav.lon_rad[km], h_m=m.nav.h_m[km])
    master = MasterData(nav=nav, imu=m.imu.subset(km), source=m.source)
    ks = (s.t_s >= lo - 1e-9) & (s.t_s <= hi + 1e-9)
    return master, s.subset(ks)


def _bias(res):
    """(estimates, the method's own sigmas) of the six biases: the sigma ratios compare the
    information of the records (the end value's sigma adds the walk each record cannot
    exclude, aligner.estimators.wander)."""
    return (np.concatenate([res.bias_acc_mps2, res.bias_gyro_radps]), np.concatenate(method_sigmas(res)))


def _per_axis(value, weights) -> np.ndarray | None:
    """(3,) density from one (3,) or per-segment [(3,), ...] value; segments combined as
    information adds: N_eff^2 = sum w / sum (w / N_i^2), w the segments' epochs."""
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    if a.ndim <= 1:
        return np.broadcast_to(a, (3,)).astype(float)
    w = np.ones(len(a)) if weights is None or len(weights) != len(a) else np.asarray(weights, dtype=float)
    return np.sqrt(w.sum() / (w[:, None] / a**2).sum(axis=0))


def noise_density(res) -> np.ndarray:
    """(6,) the white-noise densities the estimate's sigma rests on (VRW x y z m/s/sqrt(s),
    ARW x y z rad/sqrt(s)), as the result reports them (settings vrw_mps_rts /
    arw_rad_rts, or extra noise_density_*, per segment under extra["per_segment"]
    combined by their epochs); ones when it reports none."""
    segs = getattr(res, "segments", None) or []
    weights = [g.get("epochs", 1) for g in segs if isinstance(g, dict) and g.get("used", True)] or None
    extra = res.extra or {}
    for src, a, g in ((res.settings or {}, "vrw_mps_rts", "arw_rad_rts"),
                      (extra, "noise_density_acc_mps2_rts", "noise_density_gyro_radps_rts"),
                      (extra.get("per_segment") or {}, "noise_density_acc_mps2_rts", "noise_density_gyro_radps_rts"),
                      (extra.get("per_segment") or {}, "vrw_mps_rts", "arw_rad_rts")):
        na, ng = _per_axis(src.get(a), weights), _per_axis(src.get(g), weights)
        if na is not None and ng is not None:
            n = np.concatenate([na, ng])
            if np.all(np.isfinite(n)) and np.all(n > 0):
                return n
    return np.ones(6)


def compare(method: str, grade: str, seed: int = 1) -> dict:
    """The real-like and the clean record's estimates: errors over sigma (6,), the sigma
    ratio real-like / clean per unit of measured noise density (6,; `raw_ratio` without
    that), the two-segment expected ratio (6,), wall times, s."""
    kw = dict(scenario=SCENARIO, grade=grade, duration_s=DURATION_S, rate_hz=RATE_HZ, seed=seed)
    clean = simulate(**kw)
    real = simulate(**kw, **REAL_LIKE)
    truth = np.concatenate([clean.truth.bias_acc_mps2, clean.truth.bias_gyro_radps])
    out = {"method": method, "grade": grade, "seed": seed}
    t0 = time.perf_counter()
    r_c = aligner.estimate(clean.master, clean.slave, method=method)
    t1 = time.perf_counter()
    r_r = aligner.estimate(real.master, real.slave, method=method)
    t2 = time.perf_counter()
    (x_c, s_c), (x_r, s_r) = _bias(r_c), _bias(r_r)
    n_c, n_r = noise_density(r_c), noise_density(r_r)
    seg = []
    for lo, hi in ((0.0, GAP[0]), (GAP[0] + GAP[1], DURATION_S)):
        r = aligner.estimate(*_cut(clean, lo, hi), method=method)
        seg.append(_bias(r)[1] / noise_density(r))
    s_2seg = (seg[0] ** -2 + seg[1] ** -2) ** -0.5
    out.update(z_real=(x_r - truth) / s_r, z_clean=(x_c - truth) / s_c, z_diff=(x_r - x_c) / s_r,
               ratio=(s_r / n_r) / (s_c / n_c), raw_ratio=s_r / s_c, expected=s_2seg / (s_c / n_c),
               noise_ratio=n_r / n_c, sigma_clean=s_c, sigma_real=s_r, wall_clean_s=t1 - t0, wall_real_s=t2 - t1,
               result_real=r_r)
    return out


def within_bounds(c: dict) -> bool:
    """|error| <= 3 sigma and the sigma ratio within ALLOWANCE of the expected one, on
    every axis."""
    q = c["ratio"] / c["expected"]
    return bool(np.all(np.abs(c["z_real"]) <= 3) and np.all(q <= ALLOWANCE) and np.all(q >= 1 / ALLOWANCE))


def row(c: dict) -> str:
    zr, zc, r, e, q = np.abs(c["z_real"]), np.abs(c["z_clean"]), c["ratio"], c["expected"], c["raw_ratio"]
    dev = c["ratio"] / c["expected"]
    k = int(np.argmax(np.abs(np.log(dev))))
    return (f"| {c['method']} | {c['grade']} | {zr.max():.2f} | {zc.max():.2f} | {q[:3].max():.3f} / {q[3:].max():.3f} "
            f"| {r[:3].max():.3f} / {r[3:].max():.3f} | {e[:3].max():.3f} / {e[3:].max():.3f} "
            f"| {dev[k]:.3f} ({AXES[k]}) | {'yes' if within_bounds(c) else 'NO'} |")


#: the real-like record's features one at a time (--by-feature)
FEATURES = {"time origin": dict(time_origin_s=REAL_LIKE["time_origin_s"]),
            "slave jitter": dict(slave_jitter_s=REAL_LIKE["slave_jitter_s"]),
            "master jitter": dict(master_jitter_s=REAL_LIKE["master_jitter_s"]),
            "master 50 Hz": dict(master_rate_hz=REAL_LIKE["master_rate_hz"]),
            "drop-outs": dict(drop_slave=DROPS), "gap": dict(slave_gaps=[list(GAP)]), "all": REAL_LIKE}


def by_feature(method: str, grade: str, seed: int = 1) -> None:
    """Print, per feature of the real-like record alone, (estimate - truth) / sigma and
    the sigma ratio to the clean record's (raw, and per unit of measured noise density)."""
    kw = dict(scenario=SCENARIO, grade=grade, duration_s=DURATION_S, rate_hz=RATE_HZ, seed=seed)
    clean = simulate(**kw)
    truth = np.concatenate([clean.truth.bias_acc_mps2, clean.truth.bias_gyro_radps])
    r_c = aligner.estimate(clean.master, clean.slave, method=method)
    _, s_c = _bias(r_c)
    n_c = noise_density(r_c)
    print(f"\n{method}, {grade}: per feature (axes {', '.join(AXES)})\n")
    print("| feature | (est - truth) / sigma | sigma ratio | per noise density |\n|---|---|---|---|")
    for name, opts in FEATURES.items():
        sim = simulate(**kw, **opts)
        r = aligner.estimate(sim.master, sim.slave, method=method)
        x, s = _bias(r)
        fmt = " ".join

        print(f"| {name} | {fmt(f'{v:+.2f}' for v in (x - truth) / s)} | {fmt(f'{v:.3f}' for v in s / s_c)} "
              f"| {fmt(f'{v:.3f}' for v in (s / noise_density(r)) / (s_c / n_c))} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--grades", default=",".join(GRADES))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--by-feature", nargs=2, metavar=("METHOD", "GRADE"),
                    help="instead: one method and grade on each feature of the real-like record alone")
    args = ap.parse_args(argv)
    if args.by_feature:
        by_feature(*args.by_feature, seed=args.seed)
        return 0
    print(f"# Real-like against clean: {SCENARIO}, {DURATION_S:g} s at {RATE_HZ:g} Hz, seed {args.seed}\n")
    print(f"sqrt(T_clean / T_used) = {LOST_TIME_RATIO:.3f}\n")
    print("| method | grade | max abs(err)/sigma, real-like | same, clean | sigma ratio acc / gyro "
          "| per noise density | expected (2 segments) | ratio / expected, worst axis | within bounds |")
    print("|---|---|---|---|---|---|---|---|---|")
    bad = 0
    for method in [m for m in args.methods.split(",") if m]:
        for grade in [g for g in args.grades.split(",") if g]:
            try:
                c = compare(method, grade, args.seed)
            except Exception as exc:  # noqa: BLE001  (a table row, not a crash)
                print(f"| {method} | {grade} | failed: {type(exc).__name__}: {str(exc)[:120]} | | | | | | NO |")
                bad += 1
                continue
            line = row(c)
            bad += line.endswith("NO |")
            print(line, flush=True)
    print(f"\nbounds: abs(err) <= 3 sigma per axis; sigma ratio / expected in [1/{ALLOWANCE}, {ALLOWANCE}] per axis")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
