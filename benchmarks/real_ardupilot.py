"""The ArduPilot section of docs/real-data.md: aligner's biases next to the EKF cores' own:

    python3 -m benchmarks.real_ardupilot [--logs DIR] [--out docs/real-data.md]

Logs: the three DataFlash logs of ../shared/data/ardupilot (README there: sources and
licences), read by aligner.io.dataflash. For each IMU of the 51-s two-IMU loiter log:
the differential and windowed methods' biases against the log's navigation solution
(ATT in the board's axes + NKF1's velocity and position), next to the EKF2 core that
runs on that IMU (its gyro bias GX..GZ and vertical accelerometer bias AZbias, median
and spread over the second half of the log, and its last value); the IMU-to-IMU
method's relative biases (IMU2 minus IMU) next to the cores' difference and the raw mean
difference of the two IMUs. For the two short logs: what each method does with them.
Replaces the text between the markers in the page (appends them the first time) and
writes docs/real-data/ardupilot_results.json.
"""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

from aligner import estimate
from aligner.core.errors import InputError
from aligner.io.dataflash import ekf_bias_of, imu_health, read_messages, record_from_log, result_notes
from benchmarks.harness import real_log_page

REPO = Path(__file__).resolve().parents[1]

BEGIN = "<!-- ardupilot-ekf: written by benchmarks/real_ardupilot.py; do not edit by hand -->"
END = "<!-- /ardupilot-ekf -->"
METHODS = ("differential", "windowed")
LOITER = "copter_loiter_2imu_ekf2.bin"
SHORT = ("plane_1s_2imu.BIN", "copter_4.6_xkf_0.4s.bin")


def _run(master, slave, method: str) -> dict:
    """A method's biases, sigmas and consistency flag, or {"error": the reason} when it
    refuses or fails (a record too short for it)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # the inconsistency warning: its flag is in the table
            r = estimate(master, slave, method=method)
    except (InputError, ValueError) as exc:
        return {"error": getattr(exc, "detail", str(exc))}
    c = r.consistency or {}
    return {"bias_gyro_radps": r.bias_gyro_radps, "sigma_bias_gyro_radps": r.sigma_bias_gyro_radps,
            "bias_acc_mps2": r.bias_acc_mps2, "sigma_bias_acc_mps2": r.sigma_bias_acc_mps2,
            "consistent": c.get("consistent"), "kind": c.get("kind"), "statistic": c.get("statistic"),
            "band": c.get("band")}


def _second_half(t, x) -> dict:
    """Median, spread (standard deviation) over the second half of the series, and the last value."""
    h = x[t >= t[0] + 0.5 * (t[-1] - t[0])]
    return {"median": np.median(h, axis=0), "spread": np.std(h, axis=0), "last": x[-1], "samples": int(h.shape[0])}


def _motion(rec, log, inst) -> dict:
    nav, imu = rec.master.nav, rec.slave
    h = imu_health(log)[inst]
    return {"interval_s": [float(nav.t_s[0]), float(nav.t_s[-1])], "rate_hz": rec.notes["slave"]["rate_hz"],
            "max_rate_degps": np.rad2deg(np.abs(imu.w_ib_b_radps).max(axis=0)),
            "max_tilt_deg": float(np.rad2deg(np.abs(nav.rpy_rad[:, :2]).max())),
            "max_speed_mps": float(np.linalg.norm(nav.v_ned_mps[:, :2], axis=1).max()),
            "vd_range_mps": [float(nav.v_ned_mps[:, 2].min()), float(nav.v_ned_mps[:, 2].max())],
            "max_abs_f_mps2": float(np.linalg.norm(imu.f_b_mps2, axis=1).max()),
            "clips": int(h["clip"]["count"][-1] - h["clip"]["count"][0]) if "clip" in h else None,
            "errors": [int(h["errors"]["gyro"][-1]), int(h["errors"]["accel"][-1])] if "errors" in h else None,
            "vibration_mps2": ({"field": h["vibration"]["field"], "max": h["vibration"]["level_mps2"].max(axis=0),
                                "median": np.median(h["vibration"]["level_mps2"], axis=0)}
                               if "vibration" in h else None)}


def compute(logs: Path) -> dict:
    log = read_messages(logs / LOITER)
    cores = ekf_bias_of(log)
    by_imu = {c["imu"]: (k, c) for k, c in cores.items()}
    out: dict = {"log": LOITER, "imus": [], "relative": None, "short": []}
    for inst in (0, 1):
        rec = record_from_log(log, inst)
        core, c = by_imu[inst]
        row = {"instance": inst, "message": rec.notes["slave"]["message"], "core": core, "imu_rule": c["imu_rule"],
               "nav": result_notes(rec.notes)["nav"], "motion": _motion(rec, log, inst),
               "ekf_gyro_radps": _second_half(c["t_gyro_s"], c["bias_gyro_radps"]),
               "ekf_acc_z_mps2": _second_half(c["t_acc_s"], c["bias_acc_mps2"][:, 2]),
               "methods": {m: _run(rec.master, rec.slave, m) for m in METHODS}}
        out["imus"].append(row)
    rec = record_from_log(log, 1, 0)
    dg = by_imu[1][1]["bias_gyro_radps"] - by_imu[0][1]["bias_gyro_radps"]
    da = by_imu[1][1]["bias_acc_mps2"][:, 2] - by_imu[0][1]["bias_acc_mps2"][:, 2]
    out["relative"] = {
        "imu": _run(rec.master, rec.slave, "imu"),
        "cores_gyro_radps": _second_half(by_imu[1][1]["t_gyro_s"], dg),
        "cores_acc_z_mps2": _second_half(by_imu[1][1]["t_acc_s"], da),
        "raw_mean_gyro_radps": (rec.slave.w_ib_b_radps - rec.master.imu.w_ib_b_radps).mean(axis=0),
        "raw_mean_acc_mps2": (rec.slave.f_b_mps2 - rec.master.imu.f_b_mps2).mean(axis=0),
        "samples": len(rec.slave)}
    for name in SHORT:
        lg = read_messages(logs / name)
        r = {"log": name, "imus": [], "methods": {}}
        nav_rec = record_from_log(lg, 0)
        r["span_s"] = nav_rec.notes["nav"]["master_interval_s"]
        r["samples_used"] = nav_rec.notes["stretch"]["samples_used"]
        r["filter"] = nav_rec.notes["nav"]["filter"]
        for m in METHODS:
            r["methods"][m] = _run(nav_rec.master, nav_rec.slave, m)
        pair = record_from_log(lg, 1, 0)
        r["methods"]["imu"] = _run(pair.master, pair.slave, "imu")
        cs = ekf_bias_of(lg)
        r["cores_gyro_radps"] = np.median(cs[1]["bias_gyro_radps"] - cs[0]["bias_gyro_radps"], axis=0)
        r["raw_mean_gyro_radps"] = (pair.slave.w_ib_b_radps - pair.master.imu.w_ib_b_radps).mean(axis=0)
        out["short"].append(r)
    return out


def _pm(v, s, fac=1.0, fmt="{:+.3f}", sfmt="{:.3f}"):
    return ", ".join("n/a" if not np.isfinite(x) else f"{fmt.format(x * fac)} ± {sfmt.format(y * fac)}"
                     for x, y in zip(np.asarray(v, float), np.asarray(s, float)))


def _v(a, fac=1.0, fmt="{:+.3f}"):
    return ", ".join("n/a" if not np.isfinite(x) else fmt.format(x * fac) for x in np.atleast_1d(np.asarray(a, float)))


def _flag(m: dict) -> str:
    if m.get("consistent") is None or m.get("statistic") is None or not np.isfinite(m["statistic"]):
        return "not checked"
    lo, hi = m["band"]
    return (("consistent" if m["consistent"] else "NOT consistent")
            + f" ({m['kind']} = {m['statistic']:.2f}, 95 % band [{lo:.2f}, {hi:.2f}])")


def markdown(res: dict) -> str:
    """The page's section (BEGIN ... END) from compute()'s results: the same text for the
    same results (no time of the run in it)."""
    d = 180 / np.pi
    L = [BEGIN, "", "## ArduPilot DataFlash logs: aligner against the EKF cores", "",
         "Produced by `python3 -m benchmarks.real_ardupilot` (a few seconds; tests/test_published_numbers.py "
         "re-makes it and fails when this section differs); every number is in "
         "`docs/real-data/ardupilot_results.json`. Logs: the three DataFlash logs of `../shared/data/ardupilot` "
         "(sources and licences in its README), read by `aligner.io.dataflash` (docs/formats.md). "
         f"`{res['log']}`: ArduCopter in LOITER, two IMUs (`IMU`, `IMU2`), EKF2 with one core on each "
         f"({res['imus'][0]['imu_rule']}). "
         "Master: `ATT` turned into the board's axes by the level trim (AHRS_TRIM_X, AHRS_TRIM_Y), "
         "with `NKF1`'s velocity and position from `ORGN`; methods `differential` and `windowed`, default "
         "settings. The IMU samples are single readings decimated to the logging rate (25 Hz here), "
         "not means (docs/formats.md says what that costs each method).", "",
         "Gyro in deg/s (the unit the EKF logs), accelerometer in m/s², aligner ± one sigma. The EKF "
         "logs no variance of its biases: its column is the median over the second half of the log ± "
         "their spread there (standard deviation), then its last value; EKF2 logs the vertical "
         "accelerometer bias only.", ""]
    L += ["| IMU | method | aligner b_g | EKF core b_g (median ± spread; last) | aligner b_a | EKF core b_a,z "
          "(median ± spread; last) | consistency |", "|---|---|---|---|---|---|---|"]
    for r in res["imus"]:
        eg, ea = r["ekf_gyro_radps"], r["ekf_acc_z_mps2"]
        for m, a in r["methods"].items():
            if "error" in a:
                L.append(f"| {r['message']} | {m} | not estimated: {a['error']} | | | | |")
                continue
            L.append(f"| {r['message']} (core {r['core']}) | {m} | {_pm(a['bias_gyro_radps'], a['sigma_bias_gyro_radps'], d)} | "
                     f"{_pm(eg['median'], eg['spread'], d)}; {_v(eg['last'], d, '{:+.2f}')} | "
                     f"{_pm(a['bias_acc_mps2'], a['sigma_bias_acc_mps2'])} | "
                     f"{_pm([ea['median']], [ea['spread']])}; {_v(ea['last'], 1, '{:+.2f}')} | {_flag(a)} |")
    rel = res["relative"]
    a = rel["imu"]
    L += ["", f"Relative biases, IMU2 minus IMU (`--slave-imu 1 --master-imu 0 --method imu`, "
          f"{rel['samples']} sample pairs at the same time stamps):", "",
          "| | gyro (deg/s) | accelerometer (m/s²) |", "|---|---|---|",
          f"| aligner, imu method | {_pm(a['bias_gyro_radps'], a['sigma_bias_gyro_radps'], d)} | "
          f"{_pm(a['bias_acc_mps2'], a['sigma_bias_acc_mps2'])} |",
          f"| EKF core 1 minus core 0 (median ± spread, second half) | "
          f"{_pm(rel['cores_gyro_radps']['median'], rel['cores_gyro_radps']['spread'], d)} | n/a, n/a, "
          f"{_pm([rel['cores_acc_z_mps2']['median']], [rel['cores_acc_z_mps2']['spread']])} |",
          f"| raw mean of IMU2 − IMU | {_v(rel['raw_mean_gyro_radps'], d)} | {_v(rel['raw_mean_acc_mps2'])} |",
          f"| consistency | {_flag(a)} | |"]
    L += ["", "Reading the tables:", ""] + _reading(res)
    L += ["", "Motion in the loiter log (each IMU):", ""]
    for r in res["imus"]:
        mo = r["motion"]
        L.append(f"- {r['message']}: {mo['interval_s'][0]:.1f}-{mo['interval_s'][1]:.1f} s at {mo['rate_hz']:.1f} Hz; "
                 f"largest body rates {_v(mo['max_rate_degps'], 1, '{:.0f}')} deg/s (x, y, z), tilt up to "
                 f"{mo['max_tilt_deg']:.1f} deg, horizontal speed up to {mo['max_speed_mps']:.1f} m/s, vd "
                 f"{mo['vd_range_mps'][0]:+.1f} to {mo['vd_range_mps'][1]:+.1f} m/s, |f| up to "
                 f"{mo['max_abs_f_mps2']:.1f} m/s²; clips (VIBE) {mo['clips']}, error counts (EG, EA) "
                 f"{mo['errors'][0]}, {mo['errors'][1]}: no clipped or failed samples to leave out"
                 + (f"; vibration ({mo['vibration_mps2']['field']}) median {_v(mo['vibration_mps2']['median'], 1, '{:.1f}')}, "
                    f"up to {_v(mo['vibration_mps2']['max'], 1, '{:.1f}')} m/s² (x, y, z)" if mo["vibration_mps2"] else "")
                 + ".")
    L += ["", "The two short logs (parser tests, not calibration data):", ""]
    for r in res["short"]:
        parts = []
        for m, a in r["methods"].items():
            if "error" in a:
                parts.append(f"{m}: not estimated ({a['error']})")
            else:
                parts.append(f"{m}: gyro {_pm(a['bias_gyro_radps'], a['sigma_bias_gyro_radps'], d)} deg/s")
        L.append(f"- `{r['log']}` ({r['filter']}; {r['samples_used']} slave samples inside the master's "
                 f"{r['span_s'][0]:.2f}-{r['span_s'][1]:.2f} s): " + "; ".join(parts)
                 + f". EKF core 1 minus core 0, gyro: {_v(r['cores_gyro_radps'], d, '{:+.2f}')} deg/s; raw mean "
                 f"IMU2 − IMU: {_v(r['raw_mean_gyro_radps'], d)} deg/s.")
    L += ["", END]
    return "\n".join(L)


def _reading(res: dict) -> list[str]:
    """The findings, in words, from the numbers of this run."""
    d = 180 / np.pi
    flags = {m: [a.get("consistent") for r in res["imus"] for mm, a in r["methods"].items() if mm == m]
             for m in METHODS}
    flagged = ", ".join(f"{m} on {sum(v is False for v in f)} of {len(f)} IMUs" for m, f in flags.items()
                        if any(v is False for v in f)) or "none"
    ok = [m for m, f in flags.items() if f and all(v is True for v in f)]
    passed = " and ".join(ok) + (" is" if len(ok) == 1 else " are") if ok else ""
    rel = res["relative"]
    gap = np.abs(rel["imu"]["bias_gyro_radps"] - rel["cores_gyro_radps"]["median"]) * d
    raw = np.abs(rel["imu"]["bias_gyro_radps"] - rel["raw_mean_gyro_radps"]) * d
    z = [abs(float(m["bias_gyro_radps"][2] - r["ekf_gyro_radps"]["median"][2])) * d
         for r in res["imus"] for m in r["methods"].values() if "error" not in m]
    xy = [float(np.max(np.abs(m["bias_gyro_radps"][:2] - r["ekf_gyro_radps"]["median"][:2]))) * d
          for r in res["imus"] for m in r["methods"].values() if "error" not in m]
    sg = [float(np.max(m["sigma_bias_gyro_radps"][:2])) * d for r in res["imus"] for m in r["methods"].values()
          if "error" not in m]
    # aligner minus the core, per IMU (windowed): the part both IMUs share comes from the reference
    win = [r["methods"]["windowed"] for r in res["imus"]]
    off = [(w["bias_gyro_radps"] - r["ekf_gyro_radps"]["median"]) * d for w, r in zip(win, res["imus"])]
    both = np.hypot(win[0]["sigma_bias_gyro_radps"], win[1]["sigma_bias_gyro_radps"]) * d
    same = [a for a, k in zip("xyz", np.abs(off[0] - off[1]) <= both) if k]
    other = [i for i, a in enumerate("xyz") if a not in same]
    ekf_vs_raw = (rel["cores_gyro_radps"]["median"] - rel["raw_mean_gyro_radps"]) * d
    az = [abs(float(m["bias_acc_mps2"][2] - r["ekf_acc_z_mps2"]["median"])) for r in res["imus"]
          for m in r["methods"].values() if "error" not in m]
    return [
        f"- Relative gyro biases: the IMU-to-IMU method's agree with the EKF cores' difference to "
        f"{gap.max():.2f} deg/s per axis and with the raw mean difference to {raw.max():.4f} deg/s: with "
        "both IMUs sampled at the same instants the common motion cancels sample by sample, so the "
        "decimated single readings cost it nothing but their number.",
        f"- Gyro z against the navigation solution: within {max(z):.2f} deg/s of the core that runs on the "
        f"same IMU on both IMUs and methods. Gyro x and y: within {max(xy):.2f} deg/s, where aligner's "
        f"sigma is up to {max(sg):.2f} deg/s: the loiter's small rotations (a hovering copter) determine "
        "x and y weakly, and the INS methods integrate 25-Hz single readings of a vibrating frame. "
        "Aligner minus the core (windowed) is " + " and ".join(_v(o, 1, "{:+.2f}") for o in off)
        + " deg/s for the two IMUs: on " + (", ".join(same) or "no axis") + " the same on both within "
        "their combined sigma, a part common to both sensors (the reference, or the EKF's bias states' own "
        "error), which the relative biases are free of"
        + "".join(f"; on {'xyz'[i]} the two differ by {off[1][i] - off[0][i]:+.2f} deg/s, where the cores' "
                  f"own difference is {ekf_vs_raw[i]:+.2f} deg/s away from the raw mean difference of the IMUs"
                  for i in other) + ".",
        f"- Accelerometer z: within {max(az):.3f} m/s² of the core's AZbias (logged in steps of 0.01 m/s²). "
        "x and y: EKF2 does not log them; the IMU-to-IMU method's relative x and y are the raw mean "
        "difference.",
        f"- The INS methods' consistency flags ({flagged}): their residuals are larger than white noise "
        "around constant biases predicts (the frame vibrates at a median "
        f"{res['imus'][0]['motion']['vibration_mps2']['median'][2]:.0f} m/s² on z by VIBE, which the 25-Hz "
        "filtered single readings alias, and the attitude comes at 10 Hz: neither is white noise), so "
        "their sigmas understate the error" + (f"; {passed} inside the band on both (its check compares the "
                                               "block sums with the residuals' own variance inside the "
                                               "blocks: noise that is white beyond a 20-step cluster, "
                                               "however large, does not show in it)" if passed else "")
        + ". In the IMU-to-IMU method the vibration common to both IMUs "
        f"cancels; what is left (the lever arm, the two sensors' own filters) puts its statistic at "
        f"{rel['imu']['statistic']:.2f} against a band up to {rel['imu']['band'][1]:.2f}: the relative "
        "biases are the ones to read from this log.",
    ]


def main(argv=None) -> int:
    return real_log_page(argv, description=__doc__.splitlines()[0], logs=REPO / ".." / "shared" / "data" / "ardupilot",
                         needed=LOITER, what="ArduPilot logs", compute=compute, markdown=markdown, begin=BEGIN, end=END,
                         json_name="ardupilot_results.json")


if __name__ == "__main__":
    sys.exit(main())
