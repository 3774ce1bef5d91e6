"""The fleet report: one self-contained HTML page from a fleet table (`aligner report DIR`).

    html = fleet_report(rows, sigma_n=DEFAULT_SIGMA_N)     # rows: aligner.evaluation.fleet.read_table

Per IMU device (a vehicle and its IMU device id): its six biases over calendar time with
1-sigma bars (inline SVG drawn by matplotlib: no file, script or font is fetched when the
page is viewed), and its latest log against the device's own history. The devices whose
latest biases leave their history are named at the top.

The rule: a device's history is its earlier logs (those estimated, in calendar order);
with n >= MIN_HISTORY of them, the latest log's distance from the history on an axis is

    t = |b_latest - mean(b_history)| / sqrt(sigma_latest^2 + sd(b_history)^2 (1 + 1/n))

sd the sample standard deviation of the earlier biases (the run-to-run spread, which holds
their estimation noise and the device's own wander) and sigma_latest the latest estimate's
1-sigma. A steady device's t follows Student's t with n - 1 degrees of freedom (a few
earlier logs know the spread poorly), so z, the number of sigmas shown, is the Gaussian
distance of the same two-sided tail probability; the latest log leaves its history when
z > N. N is --sigma (DEFAULT_SIGMA_N = 3: 0.27 % per axis of a steady device, about
1.6 % of steady devices named on one of their six axes, whatever the history's length).
An axis the latest log could not determine is not judged.
"""
from __future__ import annotations

import html
import io
import math

import numpy as np

from ..core import columns as C

DEFAULT_SIGMA_N = 3.0
#: fewer earlier logs than this give no spread to judge the latest against
MIN_HISTORY = 2
#: acc biases shown in mm/s^2, gyro biases in deg/h (the project's figure units)
SCALE = [1e3] * 3 + [180 / math.pi * 3600] * 3
UNIT = ["mm/s^2"] * 3 + ["deg/h"] * 3
AXES = [c.replace("bias_", "").rsplit("_", 1)[0] for c in C.SERIES_BIAS]   # acc_x ... gyro_z

CSS = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: right; }
th { background: #eee; } td.name { text-align: left; }
tr.drift td { background: #fdd; } .alert { background: #fee; border: 2px solid #c00; padding: 0.5em 1em; }
.ok { background: #efe; border: 1px solid #494; padding: 0.5em 1em; } .note { color: #555; font-size: 0.9em; }
"""


def device_of(row: dict) -> tuple[str, str]:
    """(vehicle, IMU) naming a device: the IMU's device id, else its label, else "-"."""
    return (str(row.get(C.FLEET_VEHICLE) or "unknown vehicle"),
            str(row.get(C.FLEET_IMU_DEVICE) or row.get(C.FLEET_IMU_LABEL) or "-"))


def device_name(dev: tuple[str, str]) -> str:
    """"V1 / IMU 2490378", or "V1" for a vehicle whose IMU has no id (a CSV pair)."""
    return dev[0] if dev[1] == "-" else f"{dev[0]} / IMU {dev[1]}"


def _order_key(row: dict, i: int):
    t = row.get(C.FLEET_START_UNIX)
    return (0, float(t), i) if t is not None else (1, 0.0, i)


def judge(history: list[dict], latest: dict, sigma_n: float) -> list[dict]:
    """Per axis {"axis", "latest", "mean", "sd", "sigma", "z", "leaves"} of the latest row
    against the earlier rows (module docstring: the rule); z and leaves None when there
    is too little history or the axis is not determined."""
    from scipy import stats

    out: list[dict] = []
    t_of: dict[int, tuple[float, int]] = {}
    for k, (b, s) in enumerate(zip(C.SERIES_BIAS, C.SERIES_SIGMA)):
        past = np.array([r[b] for r in history if r.get(b) is not None], float)
        x, sx = latest.get(b), latest.get(s)
        entry: dict = {"axis": AXES[k], "latest": x, "sigma": sx, "mean": None, "sd": None, "z": None, "leaves": None}
        if past.size:
            entry["mean"] = float(past.mean())
        if past.size >= MIN_HISTORY and x is not None and sx is not None:
            sd = float(past.std(ddof=1))
            scale = math.sqrt(sx ** 2 + sd ** 2 * (1 + 1 / past.size))
            entry["sd"] = sd
            if scale > 0:
                t_of[k] = (abs(x - float(past.mean())) / scale, past.size - 1)
        out.append(entry)
    if t_of:
        ks = list(t_of)
        t = np.array([t_of[k][0] for k in ks])
        dof = np.array([t_of[k][1] for k in ks])
        tail = stats.t.sf(t, dof)                           # one side
        z = np.where(tail > 0, stats.norm.isf(np.maximum(tail, 1e-300)), np.inf)
        for k, zk in zip(ks, z):
            out[k]["z"] = max(float(zk), 0.0)
            out[k]["leaves"] = bool(out[k]["z"] > sigma_n)
    return out


def _figure_svg(rows: list[dict], dated: bool) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.dates as mdates
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 3, figsize=(11, 4.6), sharex=True)
    x: list
    if dated:
        import datetime as dt

        x = [dt.datetime.fromtimestamp(r[C.FLEET_START_UNIX], dt.timezone.utc) for r in rows]
    else:
        x = list(range(1, len(rows) + 1))
    for k, ax in enumerate(axs.flat):
        y = np.array([np.nan if r.get(C.SERIES_BIAS[k]) is None else r[C.SERIES_BIAS[k]] * SCALE[k] for r in rows])
        e = np.array([0.0 if r.get(C.SERIES_SIGMA[k]) is None else r[C.SERIES_SIGMA[k]] * SCALE[k] for r in rows])
        ax.errorbar(x, y, yerr=e, fmt="o-", ms=3, lw=0.8, capsize=2, color="C0" if k < 3 else "C1")
        if len(rows) > 1:
            ax.plot(x[-1:], y[-1:], "s", ms=6, mfc="none", color="k")
        ax.set_title(f"{AXES[k]} ({UNIT[k]})", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    if dated:
        for ax in axs[1]:
            ax.xaxis.set_major_formatter(mdates.DateFormatter("%Y-%m-%d"))
            for lab in ax.get_xticklabels():
                lab.set_rotation(30)
                lab.set_ha("right")
    else:
        for ax in axs[1]:
            ax.set_xlabel("log, in table order (the logs carry no clock)", fontsize=8)
    fig.tight_layout()
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg"):]            # inline: no XML declaration or DOCTYPE


DRIFT = ' class="drift"'


def _z(z) -> str:
    return "-" if z is None else f"{z:.2f}"


def _fmt(v, k) -> str:
    return "-" if v is None else f"{v * SCALE[k]:.4g}"


def fleet_report(rows: list[dict], sigma_n: float = DEFAULT_SIGMA_N, title: str = "Fleet report") -> str:
    """The report page (module docstring) of the fleet table's rows."""
    ok = [r for r in rows if r.get(C.FLEET_STATUS) == "ok"]
    failed = [r for r in rows if r.get(C.FLEET_STATUS) != "ok"]
    devices: dict = {}
    for i, r in enumerate(ok):
        devices.setdefault(device_of(r), []).append((i, r))
    summary, sections = [], []
    for dev, items in sorted(devices.items()):
        ordered = [r for _, r in sorted(items, key=lambda ir: _order_key(ir[1], ir[0]))]
        verdict = judge(ordered[:-1], ordered[-1], sigma_n)
        leaving = [v for v in verdict if v["leaves"]]
        zs = [v["z"] for v in verdict if v["z"] is not None]
        summary.append({"device": dev, "logs": len(ordered), "latest": ordered[-1], "verdict": verdict,
                        "leaving": leaving, "z_max": max(zs) if zs else None})
        dated = all(r.get(C.FLEET_START_UNIX) is not None for r in ordered)
        cells = "".join(
            f"<tr{DRIFT if v['leaves'] else ''}><td class=\"name\">{v['axis']}</td>"
            f"<td>{_fmt(v['latest'], k)}</td><td>{_fmt(v['sigma'], k)}</td><td>{_fmt(v['mean'], k)}</td>"
            f"<td>{_fmt(v['sd'], k)}</td><td>{_z(v['z'])}</td>"
            f"<td>{UNIT[k]}</td></tr>" for k, v in enumerate(verdict))
        sections.append(
            f"<h2 id=\"{_anchor(dev)}\">{html.escape(device_name(dev))}</h2>"
            f"<p class=\"note\">{len(ordered)} log(s); latest {html.escape(str(ordered[-1].get(C.FLEET_START) or '-'))}"
            f" ({html.escape(str(ordered[-1].get(C.FLEET_LOG)))}), method {html.escape(str(ordered[-1].get(C.FLEET_METHOD)))}"
            f"</p>{_figure_svg(ordered, dated)}"
            "<table class=\"history\"><tr><th>axis</th><th>latest</th><th>sigma</th><th>history mean</th>"
            f"<th>history sd</th><th>z</th><th>unit</th></tr>{cells}</table>")
    drifting = [s for s in summary if s["leaving"]]
    if drifting:
        alert = "<div class=\"alert\" id=\"drifting\"><b>Devices whose latest biases leave their history by more " \
                f"than {sigma_n:g} sigma:</b><ul>" + "".join(
                    f"<li><a href=\"#{_anchor(s['device'])}\">{html.escape(device_name(s['device']))}</a>: "
                    + ", ".join(f"{v['axis']} {v['z']:.1f} sigma" for v in s["leaving"]) + "</li>"
                    for s in drifting) + "</ul></div>"
    else:
        alert = (f"<div class=\"ok\" id=\"drifting\">No device's latest biases leave its history by more than "
                 f"{sigma_n:g} sigma.</div>")
    head_rows = "".join(
        f"<tr{DRIFT if s['leaving'] else ''}><td class=\"name\"><a href=\"#{_anchor(s['device'])}\">"
        f"{html.escape(s['device'][0])}</a></td><td class=\"name\">{html.escape(s['device'][1])}</td>"
        f"<td>{s['logs']}</td><td class=\"name\">{html.escape(str(s['latest'].get(C.FLEET_START) or '-'))}</td>"
        f"<td>{_z(s['z_max'])}</td>"
        f"<td class=\"name\">{'leaves its history' if s['leaving'] else ('too little history' if s['z_max'] is None else 'within')}"
        "</td></tr>" for s in summary)
    fail_html = ""
    if failed:
        fail_html = "<h2>Logs not estimated</h2><table id=\"failed\"><tr><th>log</th><th>IMU</th><th>error</th></tr>" + \
            "".join(f"<tr><td class=\"name\">{html.escape(str(r.get(C.FLEET_LOG)))}</td><td class=\"name\">"
                    f"{html.escape(str(r.get(C.FLEET_IMU_LABEL) or '-'))}</td><td class=\"name\">"
                    f"{html.escape(str(r.get(C.FLEET_ERROR)))}</td></tr>" for r in failed) + "</table>"
    rule = ("z: the distance of a device's latest log from its history (its earlier logs, at least "
            f"{MIN_HISTORY}), |latest - history mean| over sqrt(sigma_latest&sup2; + history sd&sup2; (1 + 1/n)), "
            "read through Student's t with n - 1 degrees of freedom and given as the Gaussian sigmas of the same "
            f"tail probability; the log leaves its history when z &gt; {sigma_n:g}. Bars: 1 sigma; the square "
            "marks the latest log.")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>{alert}<p class=\"note\">{len(rows)} row(s), {len(devices)} device(s), "
            f"{len(failed)} not estimated. {rule}</p>"
            "<table id=\"fleet-devices\"><tr><th>vehicle</th><th>IMU</th><th>logs</th><th>latest log</th>"
            f"<th>largest z</th><th>verdict</th></tr>{head_rows}</table>{fail_html}{''.join(sections)}"
            "</body></html>\n")


def _anchor(dev: tuple[str, str]) -> str:
    import re

    return "dev-" + re.sub(r"[^A-Za-z0-9_-]+", "-", f"{dev[0]}-{dev[1]}")
