"""The PX4 section of docs/real-data.md: aligner's biases against EKF2's own, in one command:

    python3 -m benchmarks.real_px4 [--logs DIR] [--out docs/real-data.md]

Logs: the three PX4 sample logs of the pyulog repository (BSD 3-Clause), by default in
<repo>/../shared/data/ulog. For the two software-in-the-loop logs, per stretch of valid,
reset-free reference ("longest" and "last", aligner.io.ulog): the differential method's
gyro and accelerometer biases of sensor_combined against the autopilot's navigation
solution (vehicle_attitude + vehicle_local_position), next to EKF2's
estimator_sensor_bias for the same IMU (by device id) at the end of the log and averaged
over the stretch, both with their one-sigma, and EKF2's own velocity consistency: the
mean, over the stretch, of its velocity change minus the integral of its bias-corrected
IMU (C_b^n (f - b_EKF2) + g), which is zero when its velocity is the integration of the
IMU and not zero when its measurement updates move the velocity (what a transfer
alignment reads as accelerometer bias). For the real-hardware log sample.ulg: its
drop-outs and the result's flags. For the real-hardware GPS log quadrotor_local_v6c.ulg
(when present): per stretch, each method's gyro biases with the sigma that includes the
walk found, its own sigma, the walk and the consistency statistic, beside EKF2's. Replaces the text between the markers in the page
(appends them the first time) and writes docs/real-data/px4_results.json.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from aligner import estimate
from aligner.core.earth import normal_gravity_mps2
from aligner.core.errors import EstimationError, InputError
from aligner.io.ulog import apply_reference_flags, ekf2_sensor_bias, read_imu, read_ulog, seconds
from aligner.records.gaps import gap_counts
from benchmarks.harness import real_log_page

REPO = Path(__file__).resolve().parents[1]

BEGIN = "<!-- px4-ekf2: written by benchmarks/real_px4.py; do not edit by hand -->"
END = "<!-- /px4-ekf2 -->"
METHODS = ("differential", "windowed")
SITL = ("sample_px4_events.ulg", "sample_logging_tagged_and_default_params.ulg")
REAL = "sample.ulg"
#: the real-hardware log with GPS (PX4_FMU_V6C, Auterion/px4-ulog-rs, MIT)
HARDWARE = "quadrotor_local_v6c.ulg"


def _ekf2_series(path, device_id: int) -> dict:
    from pyulog import ULog

    u = ULog(str(path))
    for d in u.data_list:
        if d.name == "estimator_sensor_bias" and int(d.data["gyro_device_id"][-1]) == device_id:
            t = seconds(d.data["timestamp_sample"], u.start_timestamp)
            vec = lambda p: np.column_stack([d.data[f"{p}[{i}]"].astype(float) for i in range(3)])  # noqa: E731
            return {"t_s": t, "gyro": vec("gyro_bias"), "acc": vec("accel_bias")}
    raise LookupError(device_id)


def _velocity_consistency(rec, ekf: dict) -> tuple[np.ndarray, np.ndarray]:
    """Mean over the master's stretch of dv_EKF2/dt - (C (f - b_EKF2) + g), NED, m/s^2, and
    the mean of C = C_b^n over the same samples."""
    nav, imu = rec.master.nav, rec.slave
    t0, t1 = float(nav.t_s[0]), float(nav.t_s[-1])
    m = (imu.t_s > t0) & (imu.t_s <= t1)
    t = imu.t_s[m]
    rot = Slerp(nav.t_s, Rotation.from_euler("ZYX", nav.rpy_rad[:, ::-1]))(t)
    b = np.column_stack([np.interp(t, ekf["t_s"], ekf["acc"][:, i]) for i in range(3)])
    f_n = rot.apply(imu.f_b_mps2[m] - b)
    g = normal_gravity_mps2(np.asarray(nav.lat_rad[0]), np.asarray(nav.h_m[0]))
    dt = np.diff(np.concatenate([[t0], t]))  # mean-prev samples: each covers the step before it
    dv_imu = np.sum(f_n * dt[:, None], axis=0) + np.array([0.0, 0.0, float(g)]) * (t1 - t0)
    dv_nav = nav.v_ned_mps[-1] - nav.v_ned_mps[0]
    return (dv_nav - dv_imu) / (t1 - t0), rot.as_matrix().mean(axis=0)


def compute(logs: Path) -> dict:
    out = {"sitl": [], "real": None}
    for name in SITL:
        path = logs / name
        for stretch in ("longest", "last"):
            rec = read_ulog(path, stretch=stretch)
            t0, t1 = rec.notes["nav"]["master_interval_s"]
            results = {}
            for method in METHODS:
                try:
                    results[method] = apply_reference_flags(estimate(rec.master, rec.slave, method=method), rec.notes)
                except InputError as exc:  # a stretch too short for the method: say so, with the reason
                    results[method] = exc.detail
            if all(isinstance(r, str) for r in results.values()):
                out["sitl"].append({"log": name, "stretch": stretch, "interval_s": [t0, t1],
                                    "error": next(iter(results.values()))})
                continue
            dev = rec.notes["slave"]["device_id"]["gyro"]
            ekf = ekf2_sensor_bias(path, dev)
            series = _ekf2_series(path, dev)
            inside = (series["t_s"] >= t0) & (series["t_s"] <= t1)
            nav = rec.master.nav
            resid, c_mean = _velocity_consistency(rec, series)
            b_mean = series["acc"][inside].mean(axis=0)
            row = {
                "log": name, "stretch": stretch, "interval_s": [t0, t1], "device_id": dev,
                "horizontal_reference_valid": rec.notes["nav"]["horizontal_reference_valid"],
                "max_rate_radps": float(np.abs(rec.slave.w_ib_b_radps).max()),
                "vd_range_mps": [float(nav.v_ned_mps[:, 2].min()), float(nav.v_ned_mps[:, 2].max())],
                "ekf2_end": {k: ekf[k] for k in ("t_s", "bias_gyro_radps", "sigma_bias_gyro_radps",
                                                 "bias_acc_mps2", "sigma_bias_acc_mps2")},
                "ekf2_mean_over_stretch": {"bias_gyro_radps": series["gyro"][inside].mean(axis=0),
                                           "bias_acc_mps2": b_mean, "samples": int(inside.sum())},
                "ekf2_velocity_residual_ned_mps2": resid,
                # the constant bias with which EKF2's own velocity is the integral of the IMU
                "acc_bias_implied_by_ekf2_velocity_mps2": b_mean - np.linalg.solve(c_mean, resid),
                "methods": {},
            }
            for method, res in results.items():
                if isinstance(res, str):
                    row["methods"][method] = {"error": res}
                    continue
                m = {"filter": res.settings.get("filter"), "bias_gyro_radps": res.bias_gyro_radps,
                     "sigma_bias_gyro_radps": res.sigma_bias_gyro_radps, "bias_acc_mps2": res.bias_acc_mps2, "sigma_bias_acc_mps2": res.sigma_bias_acc_mps2}
                for q in ("gyro_radps", "acc_mps2"):
                    d = m[f"bias_{q}"] - ekf[f"bias_{q}"]
                    m[f"z_{q}"] = d / np.hypot(m[f"sigma_bias_{q}"], ekf[f"sigma_bias_{q}"])
                row["methods"][method] = m
            out["sitl"].append(row)
    refused = {}
    for inst in (1, 2):
        try:
            read_imu(logs / SITL[1], inst)
        except InputError as exc:
            refused[inst] = exc.detail
    out["other_instances"] = refused
    path = logs / REAL
    rec = read_ulog(path)
    res = apply_reference_flags(estimate(rec.master, rec.slave, method="differential"), rec.notes)
    out["real"] = {"log": REAL, "gaps": res.gaps, "gap_counts": gap_counts(res.gaps),
                   "samples_bridged": res.samples_bridged, "segments": res.segments,
                   "stretch": rec.notes["stretch"], "observable": res.observable, "bias_gyro_radps": res.bias_gyro_radps,
                   "sigma_bias_gyro_radps": res.sigma_bias_gyro_radps, "bias_acc_mps2": res.bias_acc_mps2,
                   "interval_s": rec.notes["nav"]["master_interval_s"], "notes": rec.notes["nav"]}
    if (logs / HARDWARE).exists():
        out["hardware"] = hardware_rows(logs / HARDWARE)
    return out


def hardware_rows(path: Path) -> list[dict]:
    """Per stretch and method on the real-hardware GPS log: the gyro biases at the end with the
    result's sigma (the random walk found in the stretch included), the method's own sigma
    without it, the walk found (bias_instability), the consistency statistic, and EKF2's
    bias at the end with its sigma; an error where a method cannot run on the stretch."""
    rows = []
    for stretch in ("longest", "last"):
        rec = read_ulog(path, stretch=stretch)
        dev = rec.notes["slave"]["device_id"]["gyro"]
        ekf = ekf2_sensor_bias(path, dev)
        row: dict = {"log": path.name, "stretch": stretch, "interval_s": rec.notes["nav"]["master_interval_s"],
                     "horizontal_reference_valid": rec.notes["nav"]["horizontal_reference_valid"],
                     "horizontal_reference_note": rec.notes["nav"].get("horizontal_reference_note"),
                     "ekf2_end": {k: ekf[k] for k in ("t_s", "bias_gyro_radps", "sigma_bias_gyro_radps")},
                     "methods": {}}
        for method in METHODS:
            try:
                res = apply_reference_flags(estimate(rec.master, rec.slave, method=method), rec.notes)
            except (InputError, EstimationError) as exc:
                row["methods"][method] = {"error": getattr(exc, "detail", None) or str(exc)}
                continue
            gi = (res.bias_instability or {}).get("gyro") or {}
            d = res.bias_gyro_radps - ekf["bias_gyro_radps"]
            row["methods"][method] = {
                "bias_gyro_radps": res.bias_gyro_radps, "sigma_bias_gyro_radps": res.sigma_bias_gyro_radps,
                "sigma_method_gyro_radps": gi.get("sigma_method", [float("nan")] * 3),
                "q_gyro_radps_rts": gi.get("q", [float("nan")] * 3),
                "consistency": {k: res.consistency[k] for k in ("statistic", "band", "consistent")},
                "z_gyro_radps": d / np.hypot(res.sigma_bias_gyro_radps, ekf["sigma_bias_gyro_radps"])}
        rows.append(row)
    return rows


def _hardware_section(rows: list[dict]) -> list[str]:
    L = ["", f"### The real-hardware log with GPS {HARDWARE}", "",
         "PX4_FMU_V6C, 92.5 s of real flight (Auterion/px4-ulog-rs test fixture, MIT; ../shared/data/ulog/README.md). "
         "Gyro in mrad/s at the end of the stretch, ± the result's sigma, which includes the random walk the "
         "stretch cannot exclude (`bias_instability`: the walk found, q, or its upper limit q_cover where larger); "
         "\"own σ\": the method's sigma without it; q: the walk found "
         "(mrad/s/√s); consistency: the method's statistic and its 95 % band; z: (aligner − EKF2 at the end) "
         "/ combined sigma.", "",
         "| stretch (s) | method | aligner b_g | own σ | q | consistency | EKF2 b_g at end | z gyro |",
         "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        span = f"{r['stretch']} {r['interval_s'][0]:.1f}-{r['interval_s'][1]:.1f}"
        e = r["ekf2_end"]
        for method, a in r["methods"].items():
            if "error" in a:
                L.append(f"| {span} | {method} | not estimated: {a['error']} | | | | | |")
                continue
            c = a["consistency"]
            L.append(f"| {span} | {method} | {_pm(a['bias_gyro_radps'], a['sigma_bias_gyro_radps'], 1e3)} | "
                     f"{_v(a['sigma_method_gyro_radps'], 1e3, '{:.3f}')} | {_v(a['q_gyro_radps_rts'], 1e3, '{:.3f}')} | "
                     f"{c['statistic']:.1f} [{c['band'][0]:.2f}, {c['band'][1]:.2f}] | "
                     f"{_pm(e['bias_gyro_radps'], e['sigma_bias_gyro_radps'], 1e3)} | {_v(a['z_gyro_radps'], 1, '{:+.1f}')} |")
    # the reading is of the longest stretch: the last one (about a second at the log's end) holds
    # too little motion for either method to say much, its row shows what they give there
    longest = [r for r in rows if r["stretch"] == "longest"]
    ok = [a for r in longest for a in r["methods"].values() if "error" not in a]
    notes = sorted({r["horizontal_reference_note"] for r in longest if not r["horizontal_reference_valid"]
                    and r["horizontal_reference_note"]})
    if ok:
        zmax = max(float(np.nanmax(np.abs(a["z_gyro_radps"]))) for a in ok)
        ratio = [float(np.nanmin(np.asarray(a["sigma_bias_gyro_radps"]) / np.asarray(rows[0]["ekf2_end"]["sigma_bias_gyro_radps"])))
                 for a in ok]
        stat = min(float(a["consistency"]["statistic"]) for a in ok)
        L += ["", f"Reading it (the longest stretch): aligner and EKF2 agree (|z| <= {zmax:.1f}), but only because aligner's sigma is "
              f"{min(ratio):.0f} or more times EKF2's: the consistency statistic ({stat:.0f} or more against a band "
              "near 1) says the residuals are far above white noise, and the walk analysis takes what moves the "
              "estimate for a bias instability and widens the sigma to cover it. Part of it is the reference: "
              + (" ".join(notes) if notes else "") + " — on a vehicle that moved about 740 m north and 300 m east (the data's README), a "
              "horizontal velocity taken as 0 is a model error, not an instability, so this log cannot tell how large the "
              "gyro's own instability is, only that the sigma covers what the stretch shows."]
    return L


def _v(a, fac=1.0, fmt="{:+.3f}"):
    return ", ".join("n/a" if not np.isfinite(x) else fmt.format(x * fac) for x in np.asarray(a, float))


def _pm(v, s, fac, fmt="{:+.3f}", sfmt="{:.3f}"):
    return ", ".join("not determined" if not np.isfinite(x) else f"{fmt.format(x * fac)} ± {sfmt.format(y * fac)}"
                     for x, y in zip(np.asarray(v, float), np.asarray(s, float)))


def _reading(res: dict) -> list[str]:
    """The findings, in words, from the numbers of this run."""
    rows = [r for r in res["sitl"] if "error" not in r]
    zg = max(float(np.nanmax(np.abs(m["z_gyro_radps"]))) for r in rows for m in r["methods"].values() if "error" not in m)
    zxy = max(float(np.nanmax(np.abs(m["z_acc_mps2"][:2]))) for r in rows for m in r["methods"].values()
              if "error" not in m and np.all(np.isfinite(m["z_acc_mps2"][:2])))
    ev = [r for r in rows if r["horizontal_reference_valid"]]
    dwin = max(float(np.max(np.abs(r["methods"]["windowed"]["bias_acc_mps2"] - r["acc_bias_implied_by_ekf2_velocity_mps2"])))
               for r in ev if "error" not in r["methods"]["windowed"])
    zz = max(abs(float(m["z_acc_mps2"][2])) for r in ev for m in r["methods"].values() if "error" not in m)
    last = next(r for r in ev if r["stretch"] == "last")
    tag = next(r for r in rows if not r["horizontal_reference_valid"])
    se = np.array([r["ekf2_end"]["sigma_bias_gyro_radps"] for r in rows]) * 1e3
    sa = np.array([m["sigma_bias_gyro_radps"] for r in rows for m in r["methods"].values() if "error" not in m]) * 1e3
    sxy = min(float(np.min(r["ekf2_end"]["sigma_bias_acc_mps2"][:2])) for r in ev)
    g0 = float(normal_gravity_mps2(np.asarray(0.0), np.asarray(0.0)))
    return [
        f"- Gyro biases: aligner and EKF2 agree within their combined uncertainty on every stretch and "
        f"method (|z| <= {zg:.1f}). EKF2's final sigma is {se[:, :2].min():.2f} to {se[:, :2].max():.2f} mrad/s "
        f"on x and y and {se[:, 2].min():.1f} to {se[:, 2].max():.1f} mrad/s on z (heading is weakly observable "
        f"on a hovering drone), aligner's {sa.min():.2f} to {sa.max():.2f} mrad/s; neither log holds enough "
        "rotation to say more.",
        f"- Accelerometer x, y (logs with a horizontal reference): agree (|z| <= {zxy:.1f}); EKF2's own sigma "
        f"there, {sxy:.3f} m/s² or more, says it has hardly learnt them.",
        f"- Accelerometer z: they do not agree (|z| up to {zz:.1f}). The evidence says why: the bias "
        "with which EKF2's own velocity is the integral of its IMU (last column; from EKF2's velocity, "
        "attitude and bias history alone, no aligner estimator involved) equals aligner's windowed "
        f"estimate within {dwin:.4f} m/s² on both stretches, so aligner recovers what the reference "
        "says. EKF2's velocity is not the integral of its bias-corrected IMU: in the take-off stretch "
        f"({last['interval_s'][0]:.1f}-{last['interval_s'][1]:.1f} s) its down velocity runs "
        f"{last['ekf2_velocity_residual_ned_mps2'][2]:+.4f} m/s² (mean) away from it, the measurement "
        "updates (EKF2 fuses barometer and GPS) moving the velocity without passing through the bias state, "
        "and its z bias itself moves over the log (mean over the stretch "
        f"{last['ekf2_mean_over_stretch']['bias_acc_mps2'][2]:+.4f}, at the end "
        f"{last['ekf2_end']['bias_acc_mps2'][2]:+.4f} m/s²). A transfer alignment against EKF2's "
        "velocity reads those updates as accelerometer bias. " + _final_value(last),
        f"- {tag['log']}: EKF2 had no horizontal aiding (v_xy_valid false), so aligner reports the "
        "accelerometer biases not determined; the bias implied by EKF2's velocity, "
        f"{tag['acc_bias_implied_by_ekf2_velocity_mps2'][2]:+.4f} m/s² on z against EKF2's "
        f"{tag['ekf2_end']['bias_acc_mps2'][2]:+.4f}, carries aligner's gravity at the latitude taken as 0 "
        f"({g0:.4f} m/s²) where EKF2 uses the constant 9.80665 m/s²: {9.80665 - g0:.4f} m/s² of the difference.",
    ]


def _final_value(row: dict) -> str:
    """What the differential method's final value is, from the filter setting it ran with,
    and how far it is from the windowed method's on z in this stretch."""
    diff, win = row["methods"]["differential"], row["methods"]["windowed"]
    dz = abs(float(diff["bias_acc_mps2"][2]) - float(win["bias_acc_mps2"][2]))
    if diff["filter"] == "mean":
        what = ("the time-weighted mean of its per-epoch estimates over the stretch (`filter` = mean), which "
                "weighs the stretch evenly, as the windowed least squares and the residual do")
    else:
        what = (f"its {diff['filter']} filter's output, whose time constant grows with t and so weights the last "
                "seconds more than the first, where the windowed least squares and the residual weigh the "
                "whole stretch evenly")
    return (f"The differential method's final value is {what}; on z the two methods differ by {dz:.4f} m/s² "
            "in that stretch.")


def markdown(res: dict) -> str:
    """The page's section (BEGIN ... END) from compute()'s results: the same text for the
    same results (no time of the run in it)."""
    L = [BEGIN, "", "## PX4 flight logs: aligner against the autopilot's EKF2", "",
         "Produced by `python3 -m benchmarks.real_px4` (a few seconds; "
         "tests/test_published_numbers.py re-makes it and fails when this section differs); "
         "every number is in `docs/real-data/px4_results.json`. Logs: the three "
         "PX4 sample logs of the pyulog repository (BSD 3-Clause, PX4 Pro Drone Autopilot) and a real-hardware "
         "flight with GPS (last subsection), read by "
         "`aligner.io.ulog` (frames, times, drop-outs and stretches in docs/formats.md). Slave: "
         "`sensor_combined` (the selected, calibrated IMU; the same device id as EKF2's "
         "`estimator_sensor_bias`); master: `vehicle_attitude` + `vehicle_local_position`; methods "
         "`differential` and `windowed`, default settings. A stretch is a run of samples with a valid reference and "
         "no reset counter change (PX4 resets heading and position when GPS fusion starts); "
         "\"longest\" and \"last\" (the one that ends the log, where EKF2's final values belong).", "",
         "Gyro in mrad/s, accelerometer in m/s², ± one sigma (EKF2: the square root of its variance). "
         "z: (aligner − EKF2 at the end) / combined sigma.", ""]
    L += ["| log | stretch (s) | method | aligner b_g | EKF2 b_g at end | EKF2 b_g mean over stretch | z gyro |",
          "|---|---|---|---|---|---|---|"]
    for r in res["sitl"]:
        span = f"{r['stretch']} {r['interval_s'][0]:.1f}-{r['interval_s'][1]:.1f}"
        if "error" in r:
            L.append(f"| {r['log']} | {span} | all | not estimated: {r['error']} | | | |")
            continue
        e = r["ekf2_end"]
        for method, a in r["methods"].items():
            if "error" in a:
                L.append(f"| {r['log']} | {span} | {method} | not estimated: {a['error']} | | | |")
                continue
            L.append(f"| {r['log']} | {span} | {method} | "
                     f"{_pm(a['bias_gyro_radps'], a['sigma_bias_gyro_radps'], 1e3)} | "
                     f"{_pm(e['bias_gyro_radps'], e['sigma_bias_gyro_radps'], 1e3)} | "
                     f"{_v(r['ekf2_mean_over_stretch']['bias_gyro_radps'], 1e3)} | {_v(a['z_gyro_radps'], 1, '{:+.1f}')} |")
    L += ["", "| log | stretch | method | aligner b_a | EKF2 b_a at end | EKF2 b_a mean over stretch | z acc | "
          "implied by EKF2's velocity |", "|---|---|---|---|---|---|---|---|"]
    for r in [r for r in res["sitl"] if "error" not in r]:
        e = r["ekf2_end"]
        for method, a in r["methods"].items():
            if "error" in a:
                continue
            L.append(f"| {r['log']} | {r['stretch']} | {method} | "
                     f"{_pm(a['bias_acc_mps2'], a['sigma_bias_acc_mps2'], 1, '{:+.4f}', '{:.4f}')} | "
                     f"{_pm(e['bias_acc_mps2'], e['sigma_bias_acc_mps2'], 1, '{:+.4f}', '{:.4f}')} | "
                     f"{_v(r['ekf2_mean_over_stretch']['bias_acc_mps2'], 1, '{:+.4f}')} | "
                     f"{_v(a['z_acc_mps2'], 1, '{:+.1f}')} | "
                     f"{_v(r['acc_bias_implied_by_ekf2_velocity_mps2'], 1, '{:+.4f}')} |")
    L += ["", "EKF2's velocity residual (mean over the stretch of its velocity's rate minus its "
          "bias-corrected IMU, C_b^n (f − b_EKF2) + g, NED, m/s²; zero if its velocity were the "
          "integral of the IMU it corrects):", ""]
    for r in [r for r in res["sitl"] if "error" not in r]:
        L.append(f"- {r['log']}, {r['stretch']}: {_v(r['ekf2_velocity_residual_ned_mps2'], 1, '{:+.4f}')}")
    L += ["", "Reading the tables:", ""] + _reading(res)
    L += ["", "Motion in each stretch (largest body rate, range of the down velocity):", ""]
    for r in [r for r in res["sitl"] if "error" not in r]:
        L.append(f"- {r['log']}, {r['stretch']}: {r['max_rate_radps']:.3f} rad/s, vd {r['vd_range_mps'][0]:+.2f} "
                 f"to {r['vd_range_mps'][1]:+.2f} m/s; horizontal reference valid: {r['horizontal_reference_valid']}")
    if res.get("other_instances"):
        L += ["", f"{SITL[1]}'s other IMU instances (EKF2 instances 1 and 2 estimate their biases) cannot be "
              "compared: the reader refuses them, saying why —", ""]
        L += [f"- instance {k}: {v}" for k, v in res["other_instances"].items()]
    rr = res["real"]
    slave = [g for g in rr["gaps"] if g["stream"] == "slave" and g["action"] == "bridged"]
    c, st = rr["gap_counts"], rr["stretch"]
    L += ["", f"### The real-hardware log {rr['log']}", "",
          f"`sensor_combined` has {c['slave']['drop_outs_bridged']} drop-outs (the longest "
          f"{1e3 * max(g['length_s'] for g in slave):.1f} ms) and the navigation solution "
          f"{c['master']['drop_outs_bridged']}; the estimate bridges them as it does every record's "
          f"(aligner.records.gaps: {c['slave']['samples_bridged']} missing 4-ms interval means put back by linear "
          f"interpolation and weighted as bridged; {c['master']['samples_bridged']} navigation samples missing, "
          "the longer steps used as they are), none splits the record, and the result counts them per "
          f"stream (`gap_counts`; {rr['samples_bridged']} samples in all, `samples_bridged`) and lists each "
          f"(`gaps`). The stretch used is {st['used_s'][0]:.1f}-{st['used_s'][1]:.1f} s (`segments`); the "
          f"{st['samples_before']} slave samples before it and {st['samples_after']} after it are left out "
          "(`extra.ulog.stretch`). "
          f"Its `vehicle_local_position` has no valid "
          f"horizontal reference (v_xy_valid, xy_valid false; velocity logged as zero; no reference latitude), "
          f"so the result flags the accelerometer biases unobservable (`observable.bias_acc` = "
          f"{rr['observable']['bias_acc']}, values null) and says why in `extra.ulog.nav`; the gyro biases "
          "come from the attitude alone: "
          f"{_pm(rr['bias_gyro_radps'], rr['sigma_bias_gyro_radps'], 1e3)} mrad/s (latitude unknown: the "
          "Earth-rate term, up to 0.073 mrad/s, is not in that sigma). The same result with the CLI: "
          "`aligner estimate --log sample.ulg --out result.json`."]
    if res.get("hardware"):
        L += _hardware_section(res["hardware"])
    L += ["", END]
    return "\n".join(L)


def main(argv=None) -> int:
    return real_log_page(argv, description=__doc__.splitlines()[0], logs=REPO / ".." / "shared" / "data" / "ulog",
                         needed=REAL, what="PX4 sample logs", compute=compute, markdown=markdown, begin=BEGIN, end=END,
                         json_name="px4_results.json")


if __name__ == "__main__":
    sys.exit(main())
