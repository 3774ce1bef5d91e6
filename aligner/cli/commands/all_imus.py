"""`aligner estimate --log FILE --all-imus`: every IMU of a log, in one table and one JSON.

Each IMU the log lists (aligner.io.logs.list_imus) is estimated against the log's
navigation solution (the method of --method, default differential) and, every one but
the primary, against the primary (method imu: relative biases, this IMU minus the
primary), each with its saturated and crash spans left out (aligner.records.saturation).
An IMU the log does not hold at full rate (PX4 logs only the selected one in
sensor_combined; the others at 1-2 Hz in vehicle_imu) cannot be estimated sample by
sample: it is compared through the autopilot's own bias estimate for it (EKF2's
estimator_sensor_bias), its relative biases as the difference of two such estimates, and
the row says so. An estimate a method refuses (a log too short for it, say) is a row
"not estimated" with the reason, and the others go on; only a log of which nothing can
be estimated is refused, with the first reason. When any IMU is compared that way, the standing-out rule compares every
IMU through the autopilot's estimate, so that like is set against like.

The standing-out rule (STAND_OUT_K): with three or more IMUs, IMU i stands out on an
axis when its bias differs from every other IMU's by more than K combined sigmas,
|b_i - b_j| > K sqrt(s_i^2 + s_j^2) for all j != i; with two, which one is off cannot be
told, so both are named when they differ so. An IMU whose consistency check fails while
the others' pass is named too.
"""
from __future__ import annotations

import json

import numpy as np

#: combined sigmas beyond which two IMUs' biases differ (3: a 0.27 % chance per axis for
#: Gaussian errors)
STAND_OUT_K = 3.0
AXES = [f"acc_{a}" for a in "xyz"] + [f"gyro_{a}" for a in "xyz"]


def _vec(res) -> tuple[np.ndarray, np.ndarray]:
    return (np.concatenate([res["bias_acc_mps2"], res["bias_gyro_radps"]]),
            np.concatenate([res["sigma_bias_acc_mps2"], res["sigma_bias_gyro_radps"]]))


def _entry(source: str, b_acc, s_acc, b_gyro, s_gyro, consistent=None, note="", left_out=None) -> dict:
    return {"source": source, "bias_acc_mps2": [float(x) for x in b_acc], "sigma_bias_acc_mps2": [float(x) for x in s_acc],
            "bias_gyro_radps": [float(x) for x in b_gyro], "sigma_bias_gyro_radps": [float(x) for x in s_gyro],
            "consistent": consistent, "note": note, "left_out": left_out or []}


def _from_result(source: str, res, spans) -> dict:
    return _entry(source, res.bias_acc_mps2, res.sigma_bias_acc_mps2, res.bias_gyro_radps, res.sigma_bias_gyro_radps,
                  res.consistency.get("consistent") if res.consistency else None,
                  left_out=[s.to_dict() for s in spans])


def _failed(source: str, exc: Exception) -> dict:
    """The entry of an estimate the method refused: no numbers, the reason in its note."""
    nan = [float("nan")] * 3
    entry = _entry(source, nan, nan, nan, nan, note=f"not estimated: {getattr(exc, 'detail', None) or exc}")
    entry["error"] = str(exc)
    return entry


def _estimated(entry: dict) -> bool:
    return "error" not in entry


def _ekf(path, imu) -> dict:
    from ...io.logs import ekf_bias

    e = ekf_bias(path, imu["device_id"])
    return _entry(f"EKF2 estimator_sensor_bias[{e['instance']}] at t = {e['t_s']:.1f} s", e["bias_acc_mps2"],
                  e["sigma_bias_acc_mps2"], e["bias_gyro_radps"], e["sigma_bias_gyro_radps"],
                  note="the autopilot's own estimate")


def stand_out(entries: dict, k: float = STAND_OUT_K) -> list[dict]:
    """[{"imu", "reason"}] of the IMUs that stand out (module docstring: the rule).
    entries: {label: an entry with the biases, sigmas and "consistent"}."""
    labels = list(entries)
    out: list[dict] = []
    if len(labels) < 2:
        return out
    vals = {lab: _vec(entries[lab]) for lab in labels}
    for lab in labels:
        b, s = vals[lab]
        why = []
        for ax in range(6):
            z = []
            for other in labels:
                if other == lab:
                    continue
                bo, so = vals[other]
                z.append(abs(b[ax] - bo[ax]) / np.hypot(s[ax], so[ax]))
            if z and all(np.isfinite(z)) and min(z) > k:
                why.append(f"{AXES[ax]} differs from {'the other' if len(labels) == 2 else 'every other'} IMU's "
                           f"by at least {min(z):.1f} combined sigmas (> {k:g})")
        cons = {other: entries[other].get("consistent") for other in labels}
        if cons[lab] is False and all(c is True for o, c in cons.items() if o != lab):
            why.append("its consistency check fails while the others' pass")
        if why:
            if len(labels) == 2 and len(why) and "consistency" not in why[-1]:
                why.append("with two IMUs which one is off cannot be told")
            out.append({"imu": lab, "reason": "; ".join(why)})
    return out


def run_all_imus(args, config, given, method_settings, screen) -> int:
    """The --all-imus run; method_settings(method, config, given) and screen(args, master,
    slave, notes) are the estimate command's (passed in: no import cycle)."""
    from ...core.data import MasterData
    from ...core.errors import InputError
    from ...estimators.estimate import estimate
    from ...io.logs import list_imus, read_log
    from ...io.output import write_text
    from ...io.ulog import apply_reference_flags

    if args.log is None:
        raise ValueError("--all-imus needs --log FILE (a ULog or DataFlash log)")
    for opt in ("slave_imu", "master_imu"):
        if getattr(args, opt) is not None:
            raise ValueError(f"--all-imus takes every IMU of the log: drop --{opt.replace('_', '-')}")
    if args.series or args.plot or args.truth:
        raise ValueError("--all-imus writes one table or one JSON: --series, --plot and --truth apply to one IMU")
    imus = list_imus(args.log)
    method = args.method or "differential"
    opts = dict(nav=args.nav, gaps=args.gaps, stretch=args.stretch)
    primary = next(i for i in imus if i["primary"])
    rows = []
    records = {}
    refusals: list[Exception] = []

    def attempt(source: str, fn) -> dict:
        try:
            return fn()
        except (InputError, ValueError) as exc:   # this estimate only: the table goes on
            refusals.append(exc)
            return _failed(source, exc)

    for imu in imus:
        row = {k: imu[k] for k in ("label", "instance", "device_id", "rate_hz", "full_rate", "primary")}
        if imu["full_rate"]:
            rec = read_log(args.log, slave_imu=imu["instance"], **opts)
            notes = dict(rec.notes, clips=rec.clips)
            master, slave, spans = screen(args, rec.master, rec.slave, notes)
            records[imu["label"]] = (master, slave, spans)
            source = f"aligner {method} against the navigation solution"

            def against_nav(master=master, slave=slave, spans=spans, rec=rec, source=source) -> dict:
                res = estimate(master, slave, method=method, **method_settings(method, config, given))
                apply_reference_flags(res, rec.notes)
                return _from_result(source, res, spans)
            row["against_nav"] = attempt(source, against_nav)
        else:
            row["against_nav"] = _ekf(args.log, imu)
            row["against_nav"]["note"] += (f"; {imu['label']} is logged at {imu['rate_hz']:.3g} Hz only, "
                                           "not enough to estimate it sample by sample")
        rows.append(row)
    for row, imu in zip(rows, imus):
        if imu["primary"]:
            continue
        if imu["full_rate"] and primary["label"] in records:
            m0, s0, _ = records[primary["label"]]
            m1, s1, spans = records[imu["label"]]
            source = f"aligner imu against {primary['label']}"

            def against_primary(m1=m1, s0=s0, s1=s1, spans=spans, source=source) -> dict:
                res = estimate(MasterData(nav=m1.nav, imu=s0, source=m1.source), s1, method="imu",
                               **method_settings("imu", config, given))
                return _from_result(source, res, spans)
            row["against_primary"] = attempt(source, against_primary)
        else:
            a, p = row["against_nav"], next(r for r in rows if r["primary"])
            p_ekf = p["against_nav"] if not p["against_nav"]["source"].startswith("aligner") else _ekf(args.log, primary)
            diff = {k: (np.asarray(a[k]) - np.asarray(p_ekf[k])) for k in ("bias_acc_mps2", "bias_gyro_radps")}
            sig = {k: np.hypot(a[k], p_ekf[k]) for k in ("sigma_bias_acc_mps2", "sigma_bias_gyro_radps")}
            row["against_primary"] = _entry(f"EKF2 difference, {imu['label']} minus {primary['label']}",
                                            diff["bias_acc_mps2"], sig["sigma_bias_acc_mps2"], diff["bias_gyro_radps"],
                                            sig["sigma_bias_gyro_radps"],
                                            note="difference of the autopilot's two estimates (sigmas combined as "
                                                 "if independent)")
    if refusals and not any(_estimated(r[k]) for r in rows for k in ("against_nav", "against_primary") if k in r):
        raise refusals[0]
    through_ekf = any(not i["full_rate"] for i in imus)
    if through_ekf and len(imus) > 1:
        compared = {r["label"]: (r["against_nav"] if r["against_nav"]["source"].startswith("EKF2") else _ekf(args.log, i))
                    for r, i in zip(rows, imus)}
        basis = ("EKF2's estimator_sensor_bias for every IMU (some IMUs are not logged at full rate, so aligner "
                 "cannot estimate them; like is compared with like)")
    else:
        compared = {r["label"]: r["against_nav"] for r in rows if _estimated(r["against_nav"])}
        basis = f"aligner's {method} estimates against the navigation solution"
    out = {"log": str(args.log), "method": method, "imus": rows, "compared_through": basis,
           "rule": (f"an IMU stands out on an axis when its bias differs from every other IMU's by more than "
                    f"{STAND_OUT_K:g} combined sigmas (with two IMUs both are named); or when its consistency "
                    "check fails while the others' pass"),
           "stand_out": stand_out(compared)}
    text = json.dumps(_no_nan(out), indent=2, allow_nan=False)
    if args.out:
        write_text(args.out, text + "\n")
    print(text if args.json else format_table(out))
    return 0


def _no_nan(x):
    """JSON has no NaN: a value not determined (an unobservable axis) is written as null."""
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_no_nan(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def value_sigma(v: float, e: float) -> str:
    """"v +- e" with the sigma to two significant digits (or to the unit, when it is 100 or
    more) and the value to the same decimal place (405 +- 412, 21.1 +- 8.8, -0.31 +- 0.46);
    "n/a" for a value not determined."""
    if not np.isfinite(v):
        return "n/a"
    if not (np.isfinite(e) and e > 0):
        return f"{v:.4g} +- {e:g}"
    d = max(0, 1 - int(np.floor(np.log10(e))))
    return f"{round(v, d) + 0.0:.{d}f} +- {e:.{d}f}"     # + 0.0: no "-0" for a value that rounds to 0


def _fmt(entry: dict) -> list[str]:
    b = np.concatenate([np.asarray(entry["bias_acc_mps2"]) * 1e3, np.rad2deg(entry["bias_gyro_radps"]) * 3600])
    s = np.concatenate([np.asarray(entry["sigma_bias_acc_mps2"]) * 1e3, np.rad2deg(entry["sigma_bias_gyro_radps"]) * 3600])
    return [value_sigma(float(v), float(e)) for v, e in zip(b, s)]


def format_table(out: dict) -> str:
    """The --all-imus result as a Markdown table (acc mm/s^2, gyro deg/h, value +- sigma)."""
    head = "| IMU | rate Hz | against | " + " | ".join(
        [f"{a} mm/s^2" for a in AXES[:3]] + [f"{a} deg/h" for a in AXES[3:]]) + " | consistent | how |"
    lines = [f"{out['log']}", "", head, "|" + "---|" * 11]
    for r in out["imus"]:
        for key, what in (("against_nav", "navigation"), ("against_primary", "primary")):
            if key not in r:
                continue
            e = r[key]
            cons = {True: "yes", False: "no", None: "-"}[e["consistent"]]
            how = e["source"] + (f" ({e['note']})" if e["note"] else "")
            if e["left_out"]:
                how += f"; {len(e['left_out'])} span(s) left out"
            lines.append(f"| {r['label']} | {r['rate_hz']:.4g} | {what} | " + " | ".join(_fmt(e)) + f" | {cons} | {how} |")
    lines += ["", f"compared through {out['compared_through']}; rule: {out['rule']}"]
    lines += [f"stands out: {s['imu']}: {s['reason']}" for s in out["stand_out"]] or ["no IMU stands out"]
    return "\n".join(lines)
