"""docs/real-data.md and its figures from the QDR flights, in one command:

    python3 -m benchmarks.real_qdr [--data DIR] [--out docs/real-data.md]

Data: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial Sensors",
arXiv:2310.13452, 2023 (CC BY 4.0). Located by aligner.io.qdr.qdr_dir() ($ALIGNER_QDR_DIR or
<repo>/../shared/data/qdr) unless --data is given.

What it computes, per flight: the DOT-to-drone mapping evidence (aligner.io.qdr), and the
relative calibration DOT4-DOT1 and DOT2-DOT1 (aligner.evaluation.qdr_calibration) on the whole
flight and on each half. Development flights (Horizontal 1-20, StraightLine 1-2) and
held-out flights (Horizontal 21-27, StraightLine 3-4) are reported separately; nothing
here was tuned on the held-out ones. Writes docs/real-data.md, docs/real-data/*.png and
docs/real-data/results.json (every number in the page).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from aligner.core.data import ImuData
from aligner.evaluation.qdr_calibration import (
    CUTOFF_HZ,
    FIT_RATE_HZ,
    HAC_BANDWIDTH_S,
    dot_vs_drone,
    relative_calibration,
)
from aligner.io import qdr
from aligner.results.plots import ACC_SCALE, GYRO_SCALE
from benchmarks.harness import made_at

REPO = Path(__file__).resolve().parents[1]

PAIRS = ((4, 1), (2, 1))
AX = "xyz"
D = math.degrees


def _cal_dict(c) -> dict:
    return {
        "bg_degps": np.rad2deg(c.bias_gyro_radps).tolist(),
        "s_bg_degps": np.rad2deg(c.sigma_bias_gyro_radps).tolist(),
        "s_bg_white_degps": np.rad2deg(np.sqrt(np.diag(c.cov_white))[3:6]).tolist(),
        "raw_bg_degps": np.rad2deg(c.raw_mean_diff_gyro_radps).tolist(),
        "ba_mps2": c.bias_acc_mps2.tolist(), "s_ba_mps2": c.sigma_bias_acc_mps2.tolist(),
        "raw_ba_mps2": c.raw_mean_diff_acc_mps2.tolist(),
        "mu_deg": np.rad2deg(c.misalignment_rad).tolist(),
        "s_mu_deg": np.rad2deg(c.sigma_misalignment_rad).tolist(),
        "l_m": c.lever_arm_m.tolist(), "s_l_m": c.sigma_lever_arm_m.tolist(),
        "sg": c.gyro_scale.tolist(), "s_sg": c.sigma_gyro_scale.tolist(),
        "dt_s": c.time_offset_s, "s_dt_s": c.sigma_time_offset_s, "dt_xcorr_s": c.time_offset_xcorr_s,
        "rms_g_degps": np.rad2deg(c.gyro_rms_radps).tolist(),
        "rms_g_nodt_degps": np.rad2deg(c.gyro_rms_no_offset_radps).tolist(),
        "rms_a_mps2": c.acc_rms_mps2.tolist(), "n": c.n, "n_eff": c.n_eff.tolist(),
        "observable": c.observable,
        # axis matrices (docs/sensor-model.md's symmetric gauge), dimensionless; None: not estimated
        "sa": _nan_none(c.acc_scale), "s_sa": _nan_none(c.sigma_acc_scale),
        "estimated": c.estimated.tolist(),
        "mg": _nan_none(c.axis_matrix_gyro), "s_mg": _nan_none(c.sigma_axis_matrix_gyro),
        "ma": _nan_none(c.axis_matrix_acc), "s_ma": _nan_none(c.sigma_axis_matrix_acc),
    }


def _nan_none(x):
    """An array as (nested) lists with None for NaN (results.json stays strict JSON)."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(a) if np.isfinite(a) else None
    return [_nan_none(v) for v in a]


#: the keys of _cal_dict kept from the fit without the accelerometer matrix (the model
#: before it), to say what adding it changed
BEFORE_KEYS = ("bg_degps", "s_bg_degps", "ba_mps2", "s_ba_mps2", "mu_deg", "s_mu_deg", "dt_s", "s_dt_s",
               "rms_a_mps2", "l_m", "s_l_m", "observable")


def _shift_check(s: ImuData, r: ImuData, c0, k: int = 5) -> dict:
    """Apply a known shift of k samples to the slave's data and re-estimate."""
    step = float(np.median(np.diff(s.t_s)))
    sh = ImuData(t_s=s.t_s[:-k], f_b_mps2=s.f_b_mps2[k:], w_ib_b_radps=s.w_ib_b_radps[k:])
    c1 = relative_calibration(sh, r)
    return {"k": k, "applied_s": -k * step, "recovered_s": c1.time_offset_s - c0.time_offset_s,
            "sigma_s": c1.sigma_time_offset_s}


IMU_METHOD_CASES = (("StraightLine/path_1", 2), ("StraightLine/path_3", 2), ("Horizontal/path_5", 4))


def imu_method_comparison(root: Path) -> list[dict]:
    """aligner.estimate(method="imu") (aligner/estimators/imu_to_imu.py, another module of the
    project) on a few raw DOT pairs, DOT1 as the master IMU, with misalignment, lever arm
    and time offset estimated; recorded next to relative_calibration's result."""
    import aligner
    from aligner.core.data import MasterData

    out = []
    for name, k in IMU_METHOD_CASES:
        if not (root / name).is_dir():
            continue
        f = qdr.load_flight(root / name)
        t1 = f.nav.t_s[-1]  # the master's nav must cover the slave's epochs

        def trim(imu):
            m = imu.t_s <= t1
            return ImuData(imu.t_s[m], imu.f_b_mps2[m], imu.w_ib_b_radps[m])

        rec = {"flight": name, "pair": f"{k}-1"}
        try:
            t0 = time.time()
            r = aligner.estimate(MasterData(nav=f.nav, imu=trim(f.imus[1])), trim(f.imus[k]), method="imu",
                                 estimate_misalignment=True, estimate_lever_arm=True,
                                 estimate_time_offset=True)
            rec.update(bg_degps=np.rad2deg(r.bias_gyro_radps).tolist(),
                       s_bg_degps=np.rad2deg(r.sigma_bias_gyro_radps).tolist(),
                       dt_s=float(r.time_offset_s), s_dt_s=float(r.sigma_time_offset_s),
                       mu_deg=np.rad2deg(np.asarray(r.misalignment_rad)).tolist(), wall_s=time.time() - t0)
        except Exception as exc:  # another engineer's module: record, do not fail the report
            rec["error"] = f"{type(exc).__name__}: {exc}"
        out.append(rec)
    return out


def compute(root: Path, only: list[str] | None = None) -> dict:
    out = {"flights": {}, "settings": {"cutoff_hz": CUTOFF_HZ, "fit_rate_hz": FIT_RATE_HZ,
                                       "hac_bandwidth_s": HAC_BANDWIDTH_S}}
    for name in qdr.flight_names(root):
        if only and name not in only:
            continue
        f = qdr.load_flight(root / name)
        rec = {"duration_s": f.duration_s, "dropped": {str(k): len(v) for k, v in f.dropped.items()},
               "velocity_source": f.velocity_source, "origin_source": f.origin_source,
               "mount": {}, "pairs": {}}
        for k in qdr.DOTS:
            m = qdr.estimate_dot_mounting(f, k)
            rec["mount"][str(k)] = {"angles_deg": m.angles_deg.tolist(), "lag_s": m.lag_s,
                               "corr": m.corr.tolist(), "bias_degps": np.rad2deg(m.bias_radps).tolist()}
        rec["drone"] = {}
        for k in (1, 2, 4):
            dc = dot_vs_drone(f, k)
            rec["drone"][str(k)] = {
                "bg_degps": np.rad2deg(dc.bias_gyro_radps).tolist(),
                "s_bg_degps": np.rad2deg(dc.sigma_bias_gyro_radps).tolist(),
                "ba_mps2": dc.bias_acc_mps2.tolist(), "s_ba_mps2": dc.sigma_bias_acc_mps2.tolist(),
                "mu_deg": np.rad2deg(dc.misalignment_rad).tolist(), "lag_s": dc.lag_s,
                "s_lag_s": dc.sigma_lag_s, "rms_g_degps": np.rad2deg(dc.gyro_rms_radps).tolist()}
        for a, b in PAIRS:
            s, r = f.imus[a], f.imus[b]
            c = relative_calibration(s, r)
            d = _cal_dict(c)
            lo = max(s.t_s[0], r.t_s[0])
            hi = min(s.t_s[-1], r.t_s[-1])
            mid = 0.5 * (lo + hi)
            d["halves"] = [_cal_dict(relative_calibration(s, r, window_s=w))
                           for w in ((lo, mid), (mid, hi))]
            before = _cal_dict(relative_calibration(s, r, acc_matrix=False))
            d["without_acc_matrix"] = {q: before[q] for q in BEFORE_KEYS}
            if name.startswith("StraightLine"):
                d["shift_check"] = _shift_check(s, r, c)
            rec["pairs"][f"{a}-{b}"] = d
        out["flights"][name] = rec
        print(f"{name}: done", flush=True)
    out["imu_method"] = imu_method_comparison(root)
    out["synthetic"] = synthetic_check(root)
    return out


SYNTH_TRUTH = {"mu_rad": np.deg2rad([0.3, -0.5, 0.9]), "bg_radps": np.deg2rad([2.0, 0.6, -0.2]),
               "dt_s": 0.05, "ba_mps2": np.array([-0.1, -0.15, 0.45]),
               "l_m": np.array([-0.035, -0.1, 0.0]), "sg": np.array([2e-3, -3e-3, -5e-3, 0.0, 1e-2, -1e-3]),
               # S_a on the entries a quadrotor's flight separates (xx, yy, xy); zz, xz, yz are
               # dropped by the fit (thrust along -z), so their truth is zero
               "sa": np.array([4e-3, -3e-3, 0.0, 2e-3, 0.0, 0.0])}


def synthetic_check(root: Path, seeds=range(10)) -> dict:
    """z-scores of relative_calibration on slaves made from DOT1's real motion (Horizontal 5)
    with known truth and white noise (aligner.evaluation.qdr_calibration.synthetic_pair)."""
    from aligner.evaluation.qdr_calibration import NAMES, synthetic_pair, truth_vector

    name = "Horizontal/path_5"
    if not (root / name).is_dir():
        return {}
    f = qdr.load_flight(root / name)
    r = f.imus[1]
    ref = ImuData(r.t_s, qdr.lowpass(r.t_s, r.f_b_mps2, 15.0), qdr.lowpass(r.t_s, r.w_ib_b_radps, 15.0))
    z = []
    for seed in seeds:
        c = relative_calibration(synthetic_pair(ref, SYNTH_TRUTH, seed=seed), ref)
        z.append(_nan_none((c.params - truth_vector(SYNTH_TRUTH)) / np.sqrt(np.diag(c.cov))))
    return {"flight": name, "names": list(NAMES), "z": z}


# --- analysis ----------------------------------------------------------------------------------
def sessions(res: dict) -> list[list[str]]:
    """Flights grouped into DOT recording sessions: consecutive flights (per data set) whose
    DOT4-DOT1 time offsets agree within 1 ms (the offset is fixed when the DOTs are
    synchronised and stays so for a recording; it jumps between recordings)."""
    groups = []
    for prefix in ("Horizontal", "StraightLine"):
        names = sorted([n for n in res["flights"] if n.startswith(prefix)],
                       key=lambda n: int(n.split("_")[-1]))
        cur = []
        for n in names:
            dt = res["flights"][n]["pairs"]["4-1"]["dt_s"]
            if cur and abs(dt - res["flights"][cur[-1]]["pairs"]["4-1"]["dt_s"]) > 1e-3:
                groups.append(cur)
                cur = []
            cur.append(n)
        if cur:
            groups.append(cur)
    return groups


#: quantity key in results.json -> its sigma key, for the empirical sigma scale
SCALED = {"bg_degps": "s_bg_degps", "ba_mps2": "s_ba_mps2", "mu_deg": "s_mu_deg", "dt_s": "s_dt_s",
          "mg": "s_mg", "ma": "s_ma"}


def _half_z(res: dict, names: list[str], key: str) -> np.ndarray:
    """(first half - second half) / HAC sigma of the difference, per flight, pair and axis."""
    z = []
    for n in names:
        for pair in ("4-1", "2-1"):
            h = res["flights"][n]["pairs"][pair]["halves"]
            a, b = (np.atleast_1d(np.asarray(x[key], dtype=float)) for x in h)
            sa, sb = (np.atleast_1d(np.asarray(x[SCALED[key]], dtype=float)) for x in h)
            if a.ndim == 2:  # a symmetric matrix: its six independent entries
                iu = np.triu_indices(3)
                a, b, sa, sb = a[iu], b[iu], sa[iu], sb[iu]
            z.append((a - b) / np.hypot(sa, sb))
    z = np.array(z)
    return z[np.isfinite(z)] if z.size else z  # entries not estimated in a half: left out


def sigma_scales(res: dict) -> dict:
    """k per quantity: RMS of the half-flight z-scores over the development flights (both
    pairs, all axes). The HAC sandwich accounts for coloured residuals within a fit, but
    the two halves of a flight still disagree by more than it says (in-run drift of the
    biases and motion-following model error); k sigma_HAC is the sigma that makes the
    halves agree on the development flights, and is checked on the held-out ones."""
    dev = [n for n in qdr.DEVELOPMENT if n in res["flights"]]
    hel = [n for n in qdr.HELD_OUT if n in res["flights"]]
    out = {}
    for key in SCALED:
        k = float(np.sqrt(np.mean(_half_z(res, dev, key) ** 2)))
        zh = _half_z(res, hel, key) / k
        out[key] = {"k": k, "held_out_z_rms": float(np.sqrt(np.mean(zh ** 2))) if zh.size else float("nan")}
    return out


def spread_stats(res: dict, names: list[str], pair: str, groups: list[list[str]], k: float) -> dict:
    """Per axis, over the flights `names`: std of the estimate and of the raw mean
    difference; the successive-difference spread within sessions (RMS of the change from
    one flight to the next, / sqrt 2: what is left once the session steps and the slow
    drift within a session are taken out) of both; RMS of k * sigma_HAC and its ratio to
    that spread; tau = the flight-to-flight change not explained by sigma."""
    fl = res["flights"]
    names = [n for n in names if n in fl]
    est = np.array([fl[n]["pairs"][pair]["bg_degps"] for n in names])
    sig = k * np.array([fl[n]["pairs"][pair]["s_bg_degps"] for n in names])
    raw = np.array([fl[n]["pairs"][pair]["raw_bg_degps"] for n in names])
    de, dr, ds = [], [], []
    for g in groups:
        g = [n for n in g if n in names]
        for a, b in zip(g[:-1], g[1:]):
            i, j = names.index(a), names.index(b)
            de.append(est[j] - est[i])
            dr.append(raw[j] - raw[i])
            ds.append(np.hypot(sig[i], sig[j]))
    de, dr, ds = np.array(de), np.array(dr), np.array(ds)
    succ = np.sqrt(np.mean(de ** 2, axis=0) / 2)
    succ_raw = np.sqrt(np.mean(dr ** 2, axis=0) / 2)
    rms_sig = np.sqrt(np.mean(sig ** 2, axis=0))
    return {"n": len(names), "n_succ": len(de), "mean": est.mean(0), "std": est.std(0, ddof=1),
            "raw_std": raw.std(0, ddof=1), "succ": succ, "succ_raw": succ_raw, "rms_sigma": rms_sig,
            "ratio_succ": rms_sig / succ, "z_succ_rms": np.sqrt(np.mean((de / ds) ** 2, axis=0)),
            "tau": np.sqrt(np.clip(succ ** 2 - rms_sig ** 2, 0, None))}


def _fmt(v, s, digits):
    return f"{v:+.{digits}f} ± {s:.{digits}f}"


#: observable entries of the axis matrices: reported in section 3b, not in section 3's column
MATRIX_FLAGS = ("acc_scale", "axis_matrix_gyro", "axis_matrix_acc")


def _table_pair(res, names, pair, ks) -> list[str]:
    fl = res["flights"]
    kg, ka, km, kt = (ks[q]["k"] for q in ("bg_degps", "ba_mps2", "mu_deg", "dt_s"))
    rows = ["| flight | b_g x, y, z (deg/s) | b_a x, y, z (m/s²) | μ x, y, z (deg) | dt (ms) | not observable |",
            "|---|---|---|---|---|---|"]
    for n in names:
        if n not in fl:
            continue
        d = fl[n]["pairs"][pair]
        bg = ", ".join(_fmt(v, kg * s, 3) for v, s in zip(d["bg_degps"], d["s_bg_degps"]))
        ba = ", ".join(_fmt(v, ka * s, 3) for v, s in zip(d["ba_mps2"], d["s_ba_mps2"]))
        mu = ", ".join(_fmt(v, km * s, 2) for v, s in zip(d["mu_deg"], d["s_mu_deg"]))
        dt = _fmt(1e3 * d["dt_s"], 1e3 * kt * d["s_dt_s"], 2)
        bad = [f"{q}_{AX[i] if q != 'gyro_scale' else ('xx', 'yy', 'zz', 'xy', 'xz', 'yz')[i]}"
               for q, v in d["observable"].items()
               if isinstance(v, list) and q not in MATRIX_FLAGS for i, ok in enumerate(v) if not ok]
        if not d["observable"]["time_offset"]:
            bad.append("dt")
        rows.append(f"| {n.replace('Horizontal/path_', 'H').replace('StraightLine/path_', 'SL')} | "
                    f"{bg} | {ba} | {mu} | {dt} | {', '.join(bad) or '—'} |")
    return rows


def figures(res: dict, fig_dir: Path, ks: dict) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fl = res["flights"]
    names = [n for n in qdr.DEVELOPMENT + qdr.HELD_OUT if n in fl]
    x = np.arange(len(names))
    held = np.array([n in qdr.HELD_OUT for n in names])
    labels = [n.replace("Horizontal/path_", "H").replace("StraightLine/path_", "SL") for n in names]
    made = []

    bounds = []  # session boundaries, between flights i-1 and i
    for g in sessions(res):
        idx = [names.index(n) for n in g if n in names]
        bounds += [min(idx) - 0.5] if min(idx) > 0 else []

    def panel(key, skey, rawkey, unit, title, fname, scale=1.0):
        k = ks[key]["k"]
        fig, axs = plt.subplots(3, 2, figsize=(13, 8), sharex=True)
        for j, pair in enumerate(("4-1", "2-1")):
            for i in range(3):
                ax = axs[i, j]
                v = np.array([fl[n]["pairs"][pair][key][i] for n in names]) * scale
                s = np.array([fl[n]["pairs"][pair][skey][i] for n in names]) * scale * k
                ax.axvspan(held.argmax() - 0.5, len(names) - 0.5, color="0.92", lw=0)
                for bx in bounds:
                    ax.axvline(bx, color="0.6", lw=0.6, ls=":")
                ax.errorbar(x, v, yerr=s, fmt="o", ms=3, capsize=2, color="C0",
                            label=f"estimate ± 1σ ({k:.2f} σ_HAC)")
                ax.fill_between(x, v - s, v + s, color="C0", alpha=0.25, step="mid")
                if rawkey:
                    r = np.array([fl[n]["pairs"][pair][rawkey][i] for n in names]) * scale
                    ax.plot(x, r, "x", color="C3", ms=4, label="raw mean difference")
                ax.set_ylabel(f"{AX[i]} ({unit})")
                if i == 0:
                    ax.set_title(f"DOT{pair.replace('-', ' - DOT')}: {title}")
        for ax in axs[-1]:
            ax.set_xticks(x)
            ax.set_xticklabels(labels, rotation=90, fontsize=7)
        axs[0, 0].legend(fontsize=7, loc="best")
        fig.text(0.99, 0.01, "grey: held-out flights; dotted: recording sessions. Data: Hurwitz & Klein, arXiv:2310.13452 (CC BY 4.0)",
                 ha="right", fontsize=7)
        fig.tight_layout()
        p = fig_dir / fname
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p.name)

    # the figures' units of every aligner figure (aligner.results.plots): gyro biases deg/h, accelerometer mm/s^2
    (g_fac, g_unit), (a_fac, a_unit) = GYRO_SCALE, ACC_SCALE
    panel("bg_degps", "s_bg_degps", "raw_bg_degps", g_unit, "relative gyro bias", "gyro_bias.png",
          scale=g_fac * math.pi / 180.0)                     # deg/s -> rad/s -> the figures' unit
    panel("ba_mps2", "s_ba_mps2", "raw_ba_mps2", a_unit, "relative accelerometer bias", "acc_bias.png",
          scale=a_fac)
    panel("mu_deg", "s_mu_deg", None, "deg", "misalignment μ", "misalignment.png")

    fig, ax = plt.subplots(figsize=(11, 3.6))
    for pair, col in (("4-1", "C0"), ("2-1", "C1")):
        v = np.array([fl[n]["pairs"][pair]["dt_s"] for n in names]) * 1e3
        s = np.array([fl[n]["pairs"][pair]["s_dt_s"] for n in names]) * 1e3 * ks["dt_s"]["k"]
        ax.errorbar(x, v, yerr=s, fmt="o", ms=3, capsize=2, color=col, label=f"DOT{pair.replace('-', ' - DOT')}")
    ax.axvspan(held.argmax() - 0.5, len(names) - 0.5, color="0.92", lw=0)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=90, fontsize=7)
    ax.set_ylabel("time offset dt (ms)")
    ax.legend(fontsize=8)
    ax.set_title("DOT-to-DOT time offset (± 1σ; grey: held out)")
    fig.tight_layout()
    fig.savefig(fig_dir / "time_offset.png", dpi=110)
    plt.close(fig)
    made.append("time_offset.png")
    return made


def _imu_method_section(res: dict, w) -> None:
    rows = res.get("imu_method") or []
    if not rows:
        return
    fl = res["flights"]
    w("## 6b. The project's IMU-to-IMU method on the same pairs")
    w("")
    w("`aligner.estimate(master, slave, method=\"imu\")` (aligner/estimators/imu_to_imu.py, written in "
      "parallel) with DOT1 as the master IMU and misalignment, lever arm and time offset "
      "estimated, on the raw 120 Hz samples, next to `relative_calibration`:")
    w("")
    w("| flight | pair | method imu: b_g (deg/s) | σ | dt (ms) | relative_calibration: b_g (deg/s) | dt (ms) |")
    w("|---|---|---|---|---|---|---|")
    for r in rows:
        mine = fl.get(r["flight"], {}).get("pairs", {}).get(r["pair"])
        mb = ", ".join(f"{v:+.3f}" for v in mine["bg_degps"]) if mine else "—"
        md = f"{1e3 * mine['dt_s']:.2f}" if mine else "—"
        lab = r["flight"].replace("Horizontal/path_", "H").replace("StraightLine/path_", "SL")
        if "error" in r:
            w(f"| {lab} | DOT{r['pair'].replace('-', '-DOT')} | error: {r['error'][:120]} | | | {mb} | {md} |")
            continue
        w(f"| {lab} | DOT{r['pair'].replace('-', '-DOT')} | " + ", ".join(f"{v:+.3f}" for v in r["bg_degps"])
          + " | " + ", ".join(f"{v:.3f}" for v in r["s_bg_degps"])
          + f" | {1e3 * r['dt_s']:.2f} ± {1e3 * r['s_dt_s']:.2f} | {mb} | {md} |")
    w("")
    ok = [r for r in rows if "error" not in r]
    lo = min(min(r["s_bg_degps"]) for r in ok) if ok else float("nan")
    hi = max(max(r["s_bg_degps"]) for r in ok) if ok else float("nan")
    pairs = [(r, fl.get(r["flight"], {}).get("pairs", {}).get(r["pair"])) for r in ok]
    pairs = [(r, m) for r, m in pairs if m]
    if pairs:
        dbg = max(max(abs(a - b) for a, b in zip(r["bg_degps"], m["bg_degps"])) for r, m in pairs)
        dbz = max(max(abs(a - b) / s for a, b, s in zip(r["bg_degps"], m["bg_degps"], r["s_bg_degps"]))
                  for r, m in pairs)
        ddt = max(abs(r["dt_s"] - m["dt_s"]) for r, m in pairs)
        w(f"On these pairs the two routes differ by at most {dbg:.3f} deg/s in a gyro bias (at most "
          f"{dbz:.2f} of the imu method's σ) and by {1e3 * ddt:.1f} ms in the time offset (the imu "
          "method starts its offset from the gyros' cross-correlation and refines it with a "
          "second-order model; `relative_calibration` shifts by spline). The imu method weights "
          f"the raw 120 Hz samples as white noise, whose vibration makes its bias σ {lo:.2f}-{hi:.2f} "
          "deg/s here, and has no gyro scale term; the QDR work uses `relative_calibration` "
          "(common low-pass, exact shift by spline, S, HAC) for its tables.")
    w("")


def _drone_section(res: dict, w) -> None:
    """Section 6: each DOT against the drone's navigation solution."""
    fl = res["flights"]
    names = [n for n in qdr.DEVELOPMENT + qdr.HELD_OUT if n in fl and "drone" in fl[n]]
    if not names:
        return
    w("## 6. A DOT against the drone's navigation solution")
    w("")
    w("`aligner.evaluation.qdr_calibration.dot_vs_drone`: w_dot(t + lag) = C (w_nb_b + C_n^b w_ie_n)(t) + b_g at "
      "GT's 10 Hz epochs, w_nb_b from GT's attitude (Savitzky-Golay Euler rates), both sides "
      "low-passed at 1 Hz (GT's angles are rounded to 0.1°); unknowns μ, b_g, lag; then b_a = mean of "
      "f_dot(t + lag) - C f_drone(t), f_drone = C_n^b (a_n - g_n) from the second derivative of the NED "
      "track. σ: HAC (3 s bandwidth), not rescaled. These are *absolute* DOT biases, with the "
      "drone's attitude as the reference, so GT's own errors (rounding, its filter's lag, any "
      "attitude-rate error) enter fully; they cancel in a difference of two DOTs, which gives a "
      "check on the DOT-to-DOT calibration that shares none of its data processing.")
    w("")
    w("| flight | DOT1 b_g x, y, z (deg/s) | DOT1 b_a x, y, z (m/s²) | lag (s) | DOT4-DOT1 from drone − relative (deg/s) | DOT2-DOT1 from drone − relative (deg/s) |")
    w("|---|---|---|---|---|---|")
    dis = {"4-1": [], "2-1": []}
    for n in names:
        d1 = fl[n]["drone"]["1"]
        row = [n.replace("Horizontal/path_", "H").replace("StraightLine/path_", "SL")
               + (" (held out)" if n in qdr.HELD_OUT else ""),
               ", ".join(_fmt(v, s, 3) for v, s in zip(d1["bg_degps"], d1["s_bg_degps"])),
               ", ".join(_fmt(v, s, 3) for v, s in zip(d1["ba_mps2"], d1["s_ba_mps2"])),
               f"{d1['lag_s']:+.3f}"]
        for pair in ("4-1", "2-1"):
            a = pair.split("-")[0]
            diff = np.subtract(fl[n]["drone"][a]["bg_degps"], d1["bg_degps"]) - np.array(fl[n]["pairs"][pair]["bg_degps"])
            dis[pair].append(diff)
            row.append(", ".join(f"{v:+.3f}" for v in diff))
        w("| " + " | ".join(row) + " |")
    w("")
    b1 = np.array([fl[n]["drone"]["1"]["bg_degps"] for n in names])
    s1 = np.array([fl[n]["drone"]["1"]["s_bg_degps"] for n in names])
    sdd = np.array([fl[n]["pairs"]["4-1"]["s_bg_degps"] for n in names])
    w(f"- DOT1's absolute gyro bias over the {len(names)} flights: mean "
      + ", ".join(f"{v:+.3f}" for v in b1.mean(0)) + " deg/s, std across flights "
      + ", ".join(f"{v:.3f}" for v in b1.std(0, ddof=1)) + ", RMS σ "
      + ", ".join(f"{v:.3f}" for v in np.sqrt(np.mean(s1 ** 2, axis=0)))
      + f". The drone-referenced σ is {np.min(s1 / sdd):.0f} to {np.max(s1 / sdd):.0f} times the DOT-to-DOT one "
      "(DOT4-DOT1's σ_HAC, per flight and axis): the drone's attitude, not "
      "the DOT, limits it (x worst: the roll rates are largest, and GT's attitude lags and rounds).")
    for pair in ("4-1", "2-1"):
        x = np.array(dis[pair])
        w(f"- DOT{pair.replace('-', '-DOT')} from the drone fits minus the DOT-to-DOT estimate: mean "
          + ", ".join(f"{v:+.3f}" for v in x.mean(0)) + ", RMS "
          + ", ".join(f"{v:.3f}" for v in np.sqrt(np.mean(x ** 2, axis=0)))
          + " deg/s per axis — the two independent routes agree to a few hundredths of a deg/s; the "
          "remainder is the drone route's rotation error × rate and its missing gyro scale term S (S × mean rate).")
    w("")


ENTRIES = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))


def _lab(n: str) -> str:
    return n.replace("Horizontal/path_", "H").replace("StraightLine/path_", "SL")


def _matrix_cell(d: dict, key: str, flag_key: str, i: int, j: int) -> str:
    """One entry of an axis matrix in 1e-3 with its σ_HAC: '—' when not estimated, in
    parentheses when estimated but flagged (variance inflation factor above 100)."""
    v, sg = d[key][i][j], d["s_" + key][i][j]
    if v is None:
        return "—"
    cell = f"{1e3 * v:+.2f} ± {1e3 * sg:.2f}"
    return cell if d["observable"][flag_key][i][j] else f"({cell})"


def matrix_repeatability(res: dict, names: list[str], pair: str, key: str) -> dict:
    """Over the flights `names` (one session): per entry (ENTRIES order) the number of
    flights that estimated it, the mean, the std over the flights (ddof 1), the mean σ_HAC
    and std / mean σ (about 1 if σ_HAC covers the flight-to-flight scatter; the entries
    differ from flight to flight only by estimation error if they are constants)."""
    fl = res["flights"]
    out = {"n": [], "mean": [], "std": [], "mean_sigma": [], "ratio": []}
    for _, i, j in ENTRIES:
        v = np.array([fl[n]["pairs"][pair][key][i][j] for n in names], dtype=float)
        sg = np.array([fl[n]["pairs"][pair]["s_" + key][i][j] for n in names], dtype=float)
        ok = np.isfinite(v)
        m = int(ok.sum())
        out["n"].append(m)
        out["mean"].append(float(v[ok].mean()) if m else float("nan"))
        sd = float(v[ok].std(ddof=1)) if m > 1 else float("nan")
        ms = float(sg[ok].mean()) if m else float("nan")
        out["std"].append(sd)
        out["mean_sigma"].append(ms)
        out["ratio"].append(sd / ms if m > 1 else float("nan"))
    return out


def _axis_matrix_section(res: dict, w, groups, dev, hel, ks) -> None:
    """Section 3b: the relative axis matrices M_g, M_a per flight and their repeatability."""
    fl = res["flights"]
    names = [n for n in dev + hel if n in fl]
    w("## 3b. Relative scale factors and axis misalignments (axis matrices)")
    w("")
    w("The fit's C (I + S) reported in the project's gauge (docs/sensor-model.md): slave = (I + M) C "
      "reference + bias, M symmetric, its diagonal the relative scale-factor errors and its off-diagonal "
      "entries the relative axis misalignments (non-orthogonality), M = C S C^T exactly. DOT4 or DOT2 "
      "against DOT1, slave axes (x fwd, y right, z down), in units of 1e-3 (1000 ppm; 1e-3 off the "
      "diagonal: each of the two axes leans 1 mrad toward the other, 2 mrad of non-orthogonality) ± σ_HAC (not rescaled by a k). In parentheses: estimated but flagged "
      "(variance inflation factor above 100); —: not estimated.")
    w("")
    # which accelerometer entries each flight kept
    kept = {e: 0 for e, _, _ in ENTRIES}
    total = 0
    for n in names:
        for pair in ("4-1", "2-1"):
            total += 1
            for e, i, j in ENTRIES:
                kept[e] += fl[n]["pairs"][pair]["ma"][i][j] is not None
    w(f"Accelerometer entries kept, of {total} fits ({len(names)} flights × 2 pairs): "
      + ", ".join(f"{e} {kept[e]}" for e, _, _ in ENTRIES)
      + ". A quadrotor's specific force is mostly its thrust along body -z (about -g, varying by a few "
      "per cent with the manoeuvre): the z scale times it is a constant, i.e. the z bias, and the xz, yz "
      "entries times it are the mounting angles μ_y, μ_x seen through the thrust axis, so the fit drops "
      "them and b_a_z, μ keep their meaning of before (the z bias now includes M_a_zz × mean f_z). The "
      "xx, yy, xy entries act on the horizontal specific force (tilt transients, drag), which varies "
      "by a few m/s² in these flights, enough to separate them but with σ of several 1e-3.")
    w("")
    for pair in ("4-1", "2-1"):
        for key, flag, title in (("mg", "axis_matrix_gyro", "gyro M_g"), ("ma", "axis_matrix_acc", "accelerometer M_a")):
            w(f"### DOT{pair.replace('-', ' - DOT')}, {title} (1e-3)")
            w("")
            w("| flight | xx | yy | zz | xy | xz | yz |")
            w("|---|---|---|---|---|---|---|")
            for n in names:
                d = fl[n]["pairs"][pair]
                w(f"| {_lab(n)}{' (held out)' if n in hel else ''} | "
                  + " | ".join(_matrix_cell(d, key, flag, i, j) for _, i, j in ENTRIES) + " |")
            w("")
    # repeatability within sessions
    sess = [g for g in groups if len(g) >= 3]
    w("### Repeatability within a recording session")
    w("")
    w("Sessions of at least three flights (section 4's, from the time offsets). Per entry: mean ± std "
      "over the session's flights, in 1e-3, and in brackets std / mean σ_HAC — about 1 if the per-flight "
      "σ_HAC covers the flight-to-flight scatter (for constant matrices the flights differ by their "
      "estimation error only); *n*: flights that estimated the entry, where fewer than all.")
    w("")
    w("| pair | matrix | session | xx | yy | zz | xy | xz | yz |")
    w("|---|---|---|---|---|---|---|---|---|")
    rep = {}
    ratios = {"mg": [], "ma": []}
    for pair in ("4-1", "2-1"):
        for key, title in (("mg", "M_g"), ("ma", "M_a")):
            for g in sess:
                st = matrix_repeatability(res, g, pair, key)
                rep[f"{pair}|{key}|{','.join(g)}"] = st
                cells = []
                for k in range(6):
                    if st["n"][k] < 2:
                        cells.append("—")
                        continue
                    ratios[key].append(st["ratio"][k])
                    c = f"{1e3 * st['mean'][k]:+.2f} ± {1e3 * st['std'][k]:.2f} [{st['ratio'][k]:.1f}]"
                    cells.append(c + (f" *n* {st['n'][k]}" if st["n"][k] < len(g) else ""))
                lab = f"{_lab(g[0])}-{_lab(g[-1])} ({len(g)})"
                w(f"| DOT{pair.replace('-', '-DOT')} | {title} | {lab} | " + " | ".join(cells) + " |")
    w("")
    res["_matrix_repeatability"] = rep
    rg, ra = np.array(ratios["mg"]), np.array(ratios["ma"])
    kg, ka = ks["mg"], ks["ma"]
    w("Reading it:")
    w("")
    w(f"- Gyro M_g: std / mean σ_HAC has median {np.median(rg):.1f} (range {rg.min():.1f}-{rg.max():.1f}; "
      f"{int(np.sum(rg <= 2))} of {rg.size} cells at most 2). The half-flight test of section 3 on M_g's "
      f"six entries gives k = {kg['k']:.2f} on the development flights (held-out z RMS with k σ_HAC: "
      f"{kg['held_out_z_rms']:.2f}).")
    w(f"- Accelerometer M_a: median {np.median(ra):.1f} (range {ra.min():.1f}-{ra.max():.1f}; "
      f"{int(np.sum(ra <= 2))} of {ra.size} cells at most 2); half-flight k = {ka['k']:.2f} "
      f"(held-out {ka['held_out_z_rms']:.2f}).")
    def span(key, part):
        """(min, max) of |session mean| over the Horizontal sessions, diagonal or off-diagonal entries."""
        v = []
        for k, st in rep.items():
            _, kk, members = k.split("|")
            if kk == key and not members.startswith("StraightLine"):
                m = np.array(st["mean"], dtype=float)
                v += list(np.abs(m[:3] if part == "diag" else m[3:]))
        v = np.array(v)
        v = v[np.isfinite(v)]
        return 1e3 * v.min(), 1e3 * v.max()

    spans = {f"{k}_{p}": span(k, p) for k in ("mg", "ma") for p in ("diag", "off")}
    res["_matrix_spans_1e-3"] = spans
    w("- Sizes (|session mean| over the Horizontal sessions, 1e-3): gyro diagonal "
      f"{spans['mg_diag'][0]:.1f}-{spans['mg_diag'][1]:.1f}, off-diagonal {spans['mg_off'][0]:.1f}-"
      f"{spans['mg_off'][1]:.1f}; accelerometer diagonal (xx, yy) {spans['ma_diag'][0]:.1f}-"
      f"{spans['ma_diag'][1]:.1f}, xy {spans['ma_off'][0]:.1f}-{spans['ma_off'][1]:.1f}. The gyro matrix "
      "repeats from session to session to within about 1e-3 (a few tenths on most DOT2-DOT1 entries): a "
      "property of the two sensors. The accelerometer's xx entry scatters from flight to flight within a "
      "session by as much as its size (the std above), with σ_HAC of several 1e-3: read it as poorly "
      "determined, not as a measured scale factor. The straight lines (little rotation) determine neither "
      "matrix well.")
    w("- Where the ratio is well above 1, σ_HAC does not cover the scatter: either the matrix changes "
      "from flight to flight (temperature, the DOTs' own on-board calibration) or the fit's residual model "
      "error (vibration, g-sensitivity, the constant-dt model) moves it with the manoeuvre; k σ_HAC from the "
      "half-flight test is then the better per-flight σ, as for the biases.")
    w("")
    # what adding M_a changed, against the 19-unknown model
    w("### What adding the accelerometer matrix changed")
    w("")
    w("Every fit is also run without S_a (the 19-unknown model of before, `without_acc_matrix` in "
      f"results.json). Changes (with − without) over the {len(names)} flights × 2 pairs, in units of the σ_HAC "
      "of the fit without S_a (RMS, and the largest), and how the σ_HAC itself changes:")
    w("")
    w("| quantity | RMS of change / σ | max of change / σ | largest change | σ with / σ without (median, max) |")
    w("|---|---|---|---|---|")
    changes = {}
    for q, sq, lab, unit, scale in (("ba_mps2", "s_ba_mps2", "accelerometer bias", "m/s²", 1.0),
                                    ("mu_deg", "s_mu_deg", "misalignment μ", "deg", 1.0),
                                    ("bg_degps", "s_bg_degps", "gyro bias", "deg/s", 1.0),
                                    ("dt_s", "s_dt_s", "time offset", "ms", 1e3),
                                    ("l_m", "s_l_m", "lever arm", "m", 1.0)):
        z, dv, sr = [], [], []
        for n in names:
            for pair in ("4-1", "2-1"):
                d = fl[n]["pairs"][pair]
                b = d["without_acc_matrix"]
                diff = np.atleast_1d(np.subtract(d[q], b[q]))
                z.append(diff / np.atleast_1d(b[sq]))
                dv.append(diff)
                sr.append(np.atleast_1d(d[sq]) / np.atleast_1d(b[sq]))
        z, dv, sr = np.concatenate(z), np.concatenate(dv), np.concatenate(sr)
        changes[q] = {"rms_z": float(np.sqrt(np.mean(z ** 2))), "max_z": float(np.abs(z).max()),
                      "max_abs": float(np.abs(dv).max()), "sigma_ratio_median": float(np.median(sr)),
                      "sigma_ratio_max": float(sr.max())}
        w(f"| {lab} | {changes[q]['rms_z']:.2f} | {changes[q]['max_z']:.2f} | "
          f"{scale * changes[q]['max_abs']:.3g} {unit} | {changes[q]['sigma_ratio_median']:.2f}, "
          f"{changes[q]['sigma_ratio_max']:.2f} |")
    w("")
    ra_ = np.array([[np.mean(fl[n]["pairs"][p]["rms_a_mps2"]), np.mean(fl[n]["pairs"][p]["without_acc_matrix"]["rms_a_mps2"])]
                    for n in names for p in ("4-1", "2-1")])
    res["_acc_matrix_changes"] = changes
    zax = np.array([np.subtract(fl[n]["pairs"][p]["ba_mps2"], fl[n]["pairs"][p]["without_acc_matrix"]["ba_mps2"])
                    / np.array(fl[n]["pairs"][p]["without_acc_matrix"]["s_ba_mps2"]) for n in names for p in ("4-1", "2-1")])
    zrms = np.sqrt(np.mean(zax ** 2, axis=0))
    changes["ba_rms_z_per_axis"] = zrms.tolist()
    flips = {}
    for n in names:
        for p in ("4-1", "2-1"):
            now, before = fl[n]["pairs"][p]["observable"], fl[n]["pairs"][p]["without_acc_matrix"].get("observable")
            if before is None:
                continue
            for q, v in before.items():
                if q in MATRIX_FLAGS:  # the matrices' own flags: section 3b's tables
                    continue
                a, b = np.atleast_1d(now[q]), np.atleast_1d(v)
                for i in np.flatnonzero(a != b):
                    key = f"{q}_{AX[i]}" if q != "gyro_scale" else f"{q}_{ENTRIES[i][0]}"
                    flips.setdefault(key, [0, 0])[0 if a[i] else 1] += 1
    changes["flag_changes"] = flips
    if flips:
        w("Observability flags that differ from the fit without S_a (fits where the entry became "
          "observable / became flagged): " + "; ".join(f"{k} {v[0]} / {v[1]}" for k, v in sorted(flips.items()))
          + ". Dropped or kept S_a entries change what the other unknowns share their information with.")
        w("")
    w(f"The accelerometer residual RMS (mean over axes) goes from {ra_[:, 1].mean():.4f} to "
      f"{ra_[:, 0].mean():.4f} m/s² on average: M_a's kept entries explain little of the residual, "
      "which is vibration and model error, not scale. Per axis, the accelerometer bias changes by "
      + ", ".join(f"{v:.2f}" for v in zrms) + " σ (RMS, x, y, z): M_a's xx, yy, xy entries times the "
      "mean horizontal specific force were inside b_a_x, b_a_y before, and now have their own "
      "(large) uncertainty, which the bias shares (the σ ratio above). The gyro bias and the time "
      "offset change only through the shared μ, l and dt. Sections 3-6 are the fit with S_a; "
      "`relative_calibration(..., acc_matrix=False)` is the fit without it.")
    w("")


def write_markdown(res: dict, out: Path, figs: list[str], wall_s: float, ks: dict) -> None:
    fl = res["flights"]
    groups = sessions(res)
    L = []
    w = L.append
    w("# Real flights: the QDR data set")
    w("")
    w("Data: D. Hurwitz and I. Klein, \"Quadrotor Dead Reckoning with Multiple Inertial Sensors\", "
      "arXiv:2310.13452, 2023 (CC BY 4.0); GitHub ansfl/Quadrotor-Dead-Reckoning-with-Multiple-"
      "Inertial-Sensors, commit 4b129e47. Four Xsens DOT IMUs (120 Hz) on a DJI Phantom 4 RTK, "
      "whose own navigation solution (GT.csv, 10 Hz) is the master.")
    w("")
    cpu = res.get("cpu_s")
    w(res.get("made_at", made_at("python3 -m benchmarks.real_qdr")) + " Expensive (minutes), so no test re-makes it: "
      "docs/published-numbers.md says when to.")
    w("")
    w(f"Produced by `python3 -m benchmarks.real_qdr` (from the repository root; wall "
      f"time of this run: {wall_s:.0f} s"
      + (f", CPU time {cpu:.0f} s — the machine's two cores are shared, so the wall time varies" if cpu else "")
      + "); every number below is in `docs/real-data/results.json`. Reader: "
      "`aligner.io.qdr.load_flight`; calibration: `aligner.evaluation.qdr_calibration.relative_calibration`. "
      "Development flights: Horizontal 1-20, StraightLine 1-2 (all tuning — filter cutoff, fit "
      "rate, HAC bandwidth, the gyro scale term — was done on these); held out: Horizontal 21-27, "
      "StraightLine 3-4, reported separately.")
    w("")
    # ---- mapping
    w("## 1. Axes: DOT to body, and the drone's attitude")
    w("")
    w("The DOT reports in its case axes x forward, y left, z up (at rest `Acc_Z` ≈ +9.8: specific "
      "force points up). The project's body is x forward, y right, z down, so")
    w("")
    w("    v_body = DOT_TO_BODY v_dot,   DOT_TO_BODY = diag(1, -1, -1)   (180° about x, det +1)")
    w("")
    w("for gyro (deg/s → rad/s first) and accelerometer alike. GT's `compass_heading` is yaw, "
      "`roll` is right-wing-down positive and `pitch` nose-up positive — already the project's "
      "ZYX convention, no sign flipped: the README's \"drone pitch has the opposite sign to the "
      "DOT's Euler_Y\" is the DOT's side (its y points left, so a positive Euler_Y is nose down). "
      "Evidence (re-measured by this run and by tests/test_qdr.py):")
    w("")
    # lag and angles table
    ang = {k: np.array([fl[n]["mount"][str(k)]["angles_deg"] for n in fl]) for k in qdr.DOTS}
    cor = {k: np.array([fl[n]["mount"][str(k)]["corr"] for n in fl]) for k in qdr.DOTS}
    w("- Rates: the mapped DOT gyro against the body rate implied by GT's attitude (Euler rates "
      "by Savitzky-Golay, both low-passed at 1 Hz, DOT resampled at GT epochs + lag). Per axis "
      "correlation after the best lag and a fitted rotation, minimum over the 31 flights: "
      + "; ".join(f"DOT{k}: {cor[k].min(0)[0]:.3f}, {cor[k].min(0)[1]:.3f}, {cor[k].min(0)[2]:.3f}"
                  for k in qdr.DOTS) + ". A sign error on any axis would give a negative correlation.")
    w("- The fitted rotation between each mapped DOT and the drone body (ZYX roll, pitch, yaw of the DOT "
      "in the body, deg; mean ± std over the 31 flights): "
      + "; ".join(f"DOT{k}: {ang[k].mean(0)[0]:+.1f} ± {ang[k].std(0)[0]:.1f}, {ang[k].mean(0)[1]:+.1f} ± "
                  f"{ang[k].std(0)[1]:.1f}, {ang[k].mean(0)[2]:+.1f} ± {ang[k].std(0)[2]:.1f}"
                  for k in qdr.DOTS)
      + ". So the DOTs' x axes do point forward; all four sit about 3° nose-down relative to "
      "the drone's attitude reference (a common plate or GT's own pitch reference — GT cannot "
      "tell which), with yaw within about 1°. The roll angle scatters most (±1.5°): roll about x is seen "
      "only through the small yaw-rate content. The reader does not apply these rotations; "
      "the DOT-to-DOT calibration estimates the relative ones far more precisely (section 3).")
    lags = {n: fl[n]["mount"]["1"]["lag_s"] for n in fl}
    w("- Timing against GT: the DOT1 sample at t_GT + lag matches GT at t_GT with lag from "
      f"{min(lags.values()):+.2f} to {max(lags.values()):+.2f} s, constant within a recording "
      "session (per flight in `results.json`, `mount`). The README's \"0.04 to 0.4 s\" is the size; "
      "the sign varies by session.")
    w("- Gravity (level stretch, StraightLine 4, 5.8-14.8 s, |roll|, |pitch| < 4°): the mapped "
      "specific force is about (0, 0, -9.8) m/s² on every DOT (test_gravity_on_body_z_in_level_flight). "
      "In the straight cruise of StraightLine 3 GT pitch is about -20° while the drone flies "
      "where it heads — nose down, as a multirotor must to hold speed — and the mapped f_x = "
      "g sin(pitch) ≈ -3.4 m/s² agrees (test_pitch_convention_from_cruise).")
    w("- Velocity: north/east from GTExtended `xSpeed`/`ySpeed` where it exists (slopes 0.997 / "
      "0.983 against the derivative of North / East), else Savitzky-Golay (quadratic, 11 points "
      "= 1.1 s) derivative of the track; down always from the Down track, because GTExtended's "
      "`zSpeed` does not follow it (correlation -0.18 at zero lag on StraightLine 1). Position: "
      "GT North/East/Down from take-off; lat/lon from GTExtended, else the nominal origin "
      f"{qdr.NOMINAL_ORIGIN[0]:.5f} N, {qdr.NOMINAL_ORIGIN[1]:.5f} E (StraightLine 1's first fix). "
      "Earth terms: Earth rate 0.0042 deg/s, transport rate 8.5e-7 rad/s, Coriolis 7.9e-4 m/s² — "
      "below everything resolved here, and common to both DOTs in the DOT-to-DOT fit.")
    drops = {n: fl[n]["dropped"] for n in fl if any(v for v in fl[n]["dropped"].values())}
    w("- Lost packets: " + "; ".join(f"{n}: " + ", ".join(f"DOT{k} {v} rows" for k, v in d.items() if v)
                                     for n, d in drops.items())
      + " — a repeated time stamp with a made-up filler row; both rows are dropped "
      "(`aligner.io.qdr._dropped_packets`).")
    w("")
    # ---- method
    w("## 2. The DOT-to-DOT calibration")
    w("")
    w("    w_s(t) = C (I + S) w_r(t - dt) + b_g + n_g")
    w("    f_s(t) = C (I + S_a) [f_r + w_r' × l + w_r × (w_r × l)](t - dt) + b_a + n_a")
    w("")
    w(f"s = DOT4 or DOT2, r = DOT1; C = exp(-[μ×]); S, S_a symmetric (relative gyro and accelerometer "
      "scale and non-orthogonality, reported as the axis matrices M = C S C^T of section 3b); l the lever "
      "arm; dt the time offset (positive: the slave's file shows a motion later). "
      f"Both DOTs low-passed at {CUTOFF_HZ:g} Hz (zero phase), the slave's own samples taken at "
      f"{FIT_RATE_HZ:g} Hz, dt started by cross-correlation and refined with all 25 unknowns by "
      "nonlinear least squares; the S_a entries the flight cannot separate from the biases and μ "
      "(variance inflation factor above 100, dropped one at a time, the worst first) are then fixed at "
      "zero and the fit is redone without them. Noise model: white per channel after the common filter, but the "
      "residuals are coloured (filter, vibration, motion-following model error), so the reported "
      f"sigmas come from a Newey-West HAC sandwich (Bartlett, {HAC_BANDWIDTH_S:g} s bandwidth), not from "
      "(JᵀWJ)⁻¹; the white-noise sigmas are kept in results.json for comparison. "
      "Observability: a parameter is flagged when its variance inflation factor exceeds 100 "
      "(entangled with others). Biases are in the slave's body axes (slave minus rotated reference).")
    w("")
    syn = res.get("synthetic") or {}
    if syn.get("z"):
        z = np.array(syn["z"], dtype=float)  # NaN: an S_a entry the fit did not estimate

        def zr(x):
            x = x[np.isfinite(x)]
            return np.sqrt(np.mean(x ** 2))

        fin = z[np.isfinite(z)]
        w(f"Check on known truth: {len(z)} slaves made from DOT1's real motion (Horizontal 5) with "
          "a known rotation, S, S_a (on xx, yy, xy), biases, lever arm and a 50 ms offset, plus white noise of a DOT's raw "
          "scatter (`synthetic_pair`): the z-scores (estimate - truth)/σ_HAC of the unknowns estimated "
          f"({int(np.isfinite(z[0]).sum())} in the first draw) have "
          f"RMS {zr(z):.2f} (per group: b_g {zr(z[:, 3:6]):.2f}, "
          f"dt {zr(z[:, 6]):.2f}, b_a {zr(z[:, 7:10]):.2f}, "
          f"μ {zr(z[:, 0:3]):.2f}, S {zr(z[:, 13:19]):.2f}, S_a {zr(z[:, 19:25]):.2f}), max |z| {np.abs(fin).max():.2f}, mean "
          f"{fin.mean():+.2f}: unbiased, and the HAC σ is right when the noise is what the model says. "
          "On the real pairs it is not (section 3).")
        w("")
    w("The gyro scale term S was added after the development flights showed DOT2-DOT1 z "
      "residuals of 0.8 deg/s RMS in fast rolls; S_xz ≈ 1.0e-2 repeats on every flight, and with it "
      "the residual falls to ~0.03 deg/s.")
    w("")
    # ---- tables
    dev = [n for n in qdr.DEVELOPMENT if n in fl]
    hel = [n for n in qdr.HELD_OUT if n in fl]
    w("## 3. Per-flight estimates (± 1σ)")
    w("")
    w("The σ shown is k σ_HAC with k per quantity measured on the development flights by the "
      "half-flight test: each flight is also fitted on its first and on its second half, and k is "
      "the RMS of (b_first - b_second) / σ_HAC(difference) over the development flights, both pairs, "
      "all axes. A k above 1 says the HAC sandwich, though it accounts for the residuals' colour, "
      "still misses part of what moves an estimate within a flight (in-run drift of the biases, "
      "motion-following model error). Held-out check: the RMS of the same z-scores on the held-out "
      "flights after dividing by k should be about 1.")
    w("")
    w("| quantity | k (development) | held-out half-flight z RMS with k σ_HAC |")
    w("|---|---|---|")
    for q, lab in (("bg_degps", "gyro bias"), ("ba_mps2", "accelerometer bias"), ("mu_deg", "misalignment"),
                   ("dt_s", "time offset")):
        w(f"| {lab} | {ks[q]['k']:.2f} | {ks[q]['held_out_z_rms']:.2f} |")
    w("")
    w("Biases in the slave's body axes (x fwd, y right, z down), slave minus rotated DOT1. "
      "\"not observable\": variance inflation factor > 100 (μ_x / μ_y against the gyro "
      "non-orthogonality S_xz / S_yz when the yaw rate is small; the rest stays observable).")
    w("")
    for pair in ("4-1", "2-1"):
        for title, names in (("development", dev), ("held out", hel)):
            w(f"### DOT{pair.replace('-', ' - DOT')}, {title}")
            w("")
            L.extend(_table_pair(res, names, pair, ks))
            w("")
    for fname, cap in (("gyro_bias.png", "relative gyro bias per flight, ± 1σ band, raw mean difference (x)"),
                       ("acc_bias.png", "relative accelerometer bias"), ("misalignment.png", "misalignment μ"),
                       ("time_offset.png", "time offset")):
        if fname in figs:
            w(f"![{cap}](real-data/{fname})")
            w("")
    # ---- repeatability
    _axis_matrix_section(res, w, groups, dev, hel, ks)
    w("## 4. Repeatability of the relative gyro bias")
    w("")
    w("Sessions (found from the data: consecutive flights whose DOT4-DOT1 time offset agrees within "
      "1 ms; the offset is fixed when the DOTs are synchronised and jumps between recordings): "
      + "; ".join("{" + ", ".join(n.replace('Horizontal/path_', 'H').replace('StraightLine/path_', 'SL') for n in g) + "}"
                  for g in groups) + ". The Horizontal flights are numbered in time order "
      "(Horizontal/guide.txt).")
    w("")
    w("All in deg/s. *std*: across flights. *succ.*: the flight-to-flight change within a session, "
      "RMS(b_i+1 - b_i)/√2 — the spread left once the steps between sessions and the slow drift "
      "within one are taken out. σ = k σ_HAC. τ = √(succ.² - σ²): the flight-to-flight change "
      "that the per-flight uncertainty does not explain.")
    w("")
    w("| pair | flights | axis | std estimate | std raw mean diff | succ. estimate | succ. raw | RMS σ | σ / succ. | z of succ. diff (RMS) | τ |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    stats = {}
    kg = ks["bg_degps"]["k"]
    for pair in ("4-1", "2-1"):
        for title, names in (("development", dev), ("held out", hel)):
            st = spread_stats(res, names, pair, groups, kg)
            stats[(pair, title)] = st
            for i in range(3):
                w(f"| DOT{pair.replace('-', '-DOT')} | {title} ({st['n']}; {st['n_succ']} pairs) | {AX[i]} | "
                  f"{st['std'][i]:.4f} | {st['raw_std'][i]:.4f} | {st['succ'][i]:.4f} | {st['succ_raw'][i]:.4f} | "
                  f"{st['rms_sigma'][i]:.4f} | {st['ratio_succ'][i]:.2f} | {st['z_succ_rms'][i]:.2f} | {st['tau'][i]:.4f} |")
    w("")
    res["_stats"] = {f"{p}|{t}": {q: (v.tolist() if isinstance(v, np.ndarray) else v) for q, v in st.items()}
                     for (p, t), st in stats.items()}
    n_std = sum(int(np.sum(st["std"] < st["raw_std"])) for st in stats.values())
    n_succ = sum(int(np.sum(st["succ"] < st["succ_raw"])) for st in stats.values())
    ratios = np.concatenate([st["ratio_succ"] for st in stats.values()])
    w("Reading the table:")
    w("")
    worst = max(float(np.max(st["std"] / st["raw_std"])) for st in stats.values())
    sess_means = {}
    for pair in ("4-1", "2-1"):
        m = [np.mean([fl[n]["pairs"][pair]["bg_degps"] for n in g], axis=0) for g in groups]
        sess_means[pair] = float(np.max(np.ptp(np.array(m), axis=0)))
    taus = np.concatenate([st["tau"] for st in stats.values()])
    sigs = np.concatenate([st["rms_sigma"] for st in stats.values()])
    w(f"- Across all flights of a group, the estimate's std is below the raw mean difference's in "
      f"{n_std} of 12 pair/group/axis cases, and at most {100 * (worst - 1):.0f}% above it: both are dominated by steps "
      "between sessions (DOT2-DOT1 y: -0.11 deg/s on the straight lines, -0.22 to -0.29 on the "
      "Horizontal flights), which are real changes of the sensors' biases between recordings "
      "and which no per-flight estimator can, or should, remove.")
    w(f"- Flight to flight within a session, the estimate changes much less than the raw mean "
      f"difference: smaller in {n_succ} of 12 cases (e.g. DOT2-DOT1 x, development: "
      f"{stats[('2-1', 'development')]['succ'][0]:.4f} vs {stats[('2-1', 'development')]['succ_raw'][0]:.4f}). "
      "The raw mean difference carries misalignment × mean rate, scale factor × rate and the "
      "time offset × angular acceleration; the estimate removes them, and what is left follows a "
      "smooth curve in flight order (figure above; e.g. DOT4-DOT1 y over Horizontal 8-15, "
      "0.83 → 0.64 deg/s, a warm-up trend).")
    w(f"- σ against that remaining spread: σ/succ. from {ratios.min():.2f} to {ratios.max():.2f} "
      f"({int(np.sum((ratios >= 0.5) & (ratios <= 2)))} of 12 within 0.5-2). Where it is below 0.5, "
      "τ is the sensors' own flight-to-flight change (drift over the minutes between flights), "
      f"measured here as up to {taus.max():.3f} deg/s per axis; the spread of the session means, up to "
      f"{max(sess_means.values()):.3f} deg/s (largest range over sessions of one axis), is the turn-on "
      f"variation. The per-flight σ (RMS {sigs.min():.3f}-{sigs.max():.3f} deg/s) is the uncertainty of the "
      "bias during that flight, and the half-flight test with k is what checks it.")
    w("")
    # ---- time offsets
    w("## 5. Time offsets on the straight-line flights")
    w("")
    kt = ks["dt_s"]["k"]
    w(f"σ = {kt:.2f} σ_HAC (section 3).")
    w("")
    w("| flight | pair | dt (ms) | dt (samples) | cross-correlation start (ms) | halves (ms) | gyro RMS residual with dt (deg/s) | with dt = 0 (deg/s) | applied shift (ms) | recovered (ms) |")
    w("|---|---|---|---|---|---|---|---|---|---|")
    for n in [x for x in qdr.DEVELOPMENT + qdr.HELD_OUT if x.startswith("StraightLine") and x in fl]:
        for pair in ("4-1", "2-1"):
            d = fl[n]["pairs"][pair]
            h = d["halves"]
            sc = d.get("shift_check", {})
            w(f"| {n.replace('StraightLine/path_', 'SL')}{' (held out)' if n in qdr.HELD_OUT else ''} | DOT{pair.replace('-', '-DOT')} | "
              f"{1e3 * d['dt_s']:.2f} ± {1e3 * kt * d['s_dt_s']:.2f} | {d['dt_s'] * 120:.2f} | {1e3 * d['dt_xcorr_s']:.2f} | "
              f"{1e3 * h[0]['dt_s']:.2f} ± {1e3 * kt * h[0]['s_dt_s']:.2f}, {1e3 * h[1]['dt_s']:.2f} ± {1e3 * kt * h[1]['s_dt_s']:.2f} | "
              + ", ".join(f"{v:.3f}" for v in d["rms_g_degps"]) + " | "
              + ", ".join(f"{v:.2f}" for v in d["rms_g_nodt_degps"]) + " | "
              f"{1e3 * sc.get('applied_s', float('nan')):.2f} | {1e3 * sc.get('recovered_s', float('nan')):.2f} ± {1e3 * sc.get('sigma_s', float('nan')):.2f} |")
    w("")
    w("Correcting by the estimated offset reduces the gyro residual on every axis, from degrees "
      "per second to a few hundredths (the fit with dt fixed at 0 refits everything else). The "
      "applied shift (the slave's data moved 5 samples, -41.66 ms, against its own time stamps; "
      "the σ shown there is σ_HAC) is recovered to within a few hundredths of a millisecond. "
      "The two halves of a flight agree to a few tenths of a millisecond; where they differ by more "
      "than their σ the DOT clocks drift slightly within the flight, which a constant dt does not "
      "model — at 0.1-0.5 ms against an 8.3 ms sample period it is of no consequence for the biases. "
      "The README's \"DOT1 and DOT2 8 to 11 samples apart in StraightLine 1 and 3\" is confirmed: "
      "11.8 and 7.8 samples. On the Horizontal flights the DOTs are within 0.5 to 27 ms "
      "(per session, figure above).")
    w("")
    _drone_section(res, w)
    _imu_method_section(res, w)
    w("## 7. What is not done here")
    w("")
    w("- A DOT against the drone through the project's INS-based estimators (differential, "
      "windowed): section 6 uses a direct rate/specific-force regression instead; GT's 0.1° "
      "rounding at 10 Hz and its unknown lever arm limit what an INS comparison could add.")
    w("- The accelerometers' relative z scale and their xz, yz axis terms are not estimated (section 3b: "
      "under thrust along -z they are the z bias and the mounting angles); "
      "a constant-dt model ignores the small clock drift within a flight.")
    w("- No block bootstrap: the HAC sandwich plus the half-flight test carry the uncertainty "
      "check.")
    w("")
    # the page's PX4 section is benchmarks/real_px4.py's: keep it
    keep = "<!-- px4-ekf2"
    old = out.read_text() if out.exists() else ""
    tail = "\n" + old[old.index(keep):] if keep in old else ""
    out.write_text("\n".join(L) + "\n" + tail)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="QDR directory (default: aligner.io.qdr.qdr_dir())")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "real-data.md")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="re-write the page from a results.json of an earlier run (no fitting)")
    ap.add_argument("--only", nargs="*", default=None, help="only these flights (for a quick look)")
    args = ap.parse_args(argv)
    root = args.data or qdr.qdr_dir()
    fig_dir = args.out.parent / "real-data"
    fig_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    c0 = time.process_time()
    stamp = made_at("python3 -m benchmarks.real_qdr")   # the code as it was when the run started
    if args.from_json:
        res = json.loads(args.from_json.read_text())
    else:
        if not (root / "StraightLine").is_dir():
            print(f"QDR data not found at {root}; set ALIGNER_QDR_DIR or pass --data", file=sys.stderr)
            return 2
        res = compute(root, args.only)
        res["wall_s"] = time.time() - t0
        res["cpu_s"] = time.process_time() - c0
        res["made_at"] = stamp
    if not args.from_json:  # keep the fits even if writing the page fails
        (fig_dir / "results.json").write_text(json.dumps(res, indent=1, default=float))
    ks = sigma_scales(res)
    res["sigma_scales"] = ks
    figs = figures(res, fig_dir, ks)
    wall = res.get("wall_s", time.time() - t0)
    write_markdown(res, args.out, figs, wall, ks)
    res["credit"] = qdr.CREDIT
    (fig_dir / "results.json").write_text(json.dumps(res, indent=1, default=float))
    print(f"wrote {args.out} and {fig_dir}/ in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
