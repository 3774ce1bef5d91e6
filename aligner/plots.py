"""Figures of an estimate (matplotlib, Agg backend, PNG): the paper's figures 1-8.

- imu.png: the slave's IMU samples, with the master's where recorded (paper fig. 1-2).
- misalignment.png: eps against time, NED, microradians (fig. 3).
- misalignment_rate.png: eps' against time, microradians per second (fig. 4).
- bias_acc.png, bias_gyro.png: the per-epoch bias estimates before (left) and after
  (right) the low-pass filter, with the truth when given (fig. 5-8). For estimators
  without per-epoch estimates only the series (and its one-sigma band) is drawn. The
  estimate panels are zoomed on the second half of the record, so that the final error
  can be seen; the per-epoch panels are autoscaled.
- bias_error_band.png (every method, when the truth is known): estimate minus truth with
  its +-1 sigma band, and the Cramer-Rao bound N/sqrt(t) when the truth carries the noise
  densities, on a log time axis and a symmetric-log error axis (linear within the final
  sigma, logarithmic beyond), autoscaled so that nothing is clipped; legend below the
  panels, outside the data.
- optional_unknowns.png: mounting misalignment, lever arm and time offset series with
  their bands, when the method estimated them (result.extra["series_optional"]).
- misalignment.png, velocity_error.png for method "windowed": the slave INS's eps (urad)
  and dv (m/s), NED, against the master: the data the windowed estimator fits.

Units on the axes: accelerometer biases in mm/s^2 (1e-3 m/s^2), gyro biases in
microrad/s (1e-6 rad/s), time in s from the record's first epoch.
"""
from __future__ import annotations

import os

import numpy as np

from . import columns as C

#: display scales: (factor from SI, unit label).
ACC_SCALE = (1e3, "mm/s$^2$")
GYRO_SCALE = (1e6, "$\\mu$rad/s")
EPS_SCALE = (1e6, "$\\mu$rad")
EPS_RATE_SCALE = (1e6, "$\\mu$rad/s")
AXES = ("x", "y", "z")
NED = ("north", "east", "down")
#: line colours of the x, y, z axes in every figure
AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green")


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def truth_biases(truth) -> tuple[np.ndarray, np.ndarray] | None:
    """(bias_acc_mps2 (3,), bias_gyro_radps (3,)) from an aligner.data.Truth, a dict with
    those keys (a loaded truth.json) or a pair of arrays; None stays None."""
    if truth is None:
        return None
    if isinstance(truth, dict):
        return (np.asarray(truth[C.RESULT_BIAS_ACC], dtype=float),
                np.asarray(truth[C.RESULT_BIAS_GYRO], dtype=float))
    if hasattr(truth, "bias_acc_mps2"):
        return np.asarray(truth.bias_acc_mps2, dtype=float), np.asarray(truth.bias_gyro_radps, dtype=float)
    a, g = truth
    return np.asarray(a, dtype=float), np.asarray(g, dtype=float)


def save_figure(fig, path) -> str:
    """Write fig to path (PNG, 110 dpi), close it; the path as a string."""
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return str(path)


def plot_imu(path, t_s, slave_f_mps2, slave_w_radps, master_f_mps2=None, master_w_radps=None,
             title: str = "IMU data") -> str:
    """Slave (and master) specific force, m/s^2, and angular rate, deg/s, body axes."""
    plt = pyplot()
    fig, axs = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    t = np.asarray(t_s) - t_s[0]
    for j in range(3):
        for row, (s, m, lab, fac) in enumerate(((slave_f_mps2, master_f_mps2, "f", 1.0),
                                                (slave_w_radps, master_w_radps, "w", np.rad2deg(1.0)))):
            ax = axs[row, j]
            ax.plot(t, np.asarray(s)[:, j] * fac, lw=0.6, color="tab:red", label="slave")
            if m is not None:
                ax.plot(t, np.asarray(m)[:, j] * fac, lw=1.0, color="k", ls="--", label="master")
            unit = "m/s$^2$" if lab == "f" else "deg/s"
            ax.set_ylabel(f"{lab}$_{AXES[j]}$, {unit}")
            ax.grid(alpha=0.3)
            ax.ticklabel_format(axis="y", useOffset=False)
    for ax in axs[1]:
        ax.set_xlabel("time, s")
    axs[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_vectors(path, t_s, x, scale, ylabel: str, names=NED, title: str = "") -> str:
    """Three components of x (N, 3) against time, one panel each."""
    plt = pyplot()
    fac, unit = scale
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = np.asarray(t_s) - t_s[0]
    for j, ax in enumerate(axs):
        ax.plot(t, np.asarray(x)[:, j] * fac, lw=0.8, color=AXIS_COLORS[j])
        ax.set_ylabel(f"{ylabel} {names[j]}, {unit}")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time, s")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_bias(path, t_s, filtered, scale, name: str, raw=None, truth=None, sigma=None,
              title: str = "") -> str:
    """Bias estimates (N, 3) body axes: raw per-epoch estimates (left, when given) and the
    filtered ones with their one-sigma band (right), the truth (3,) dashed."""
    plt = pyplot()
    fac, unit = scale
    ncol = 2 if raw is not None else 1
    fig, axs = plt.subplots(3, ncol, figsize=(6 * ncol, 7), sharex=True, squeeze=False)
    t = np.asarray(t_s) - t_s[0]
    for j in range(3):
        panels = [(axs[j, 0], raw, "per-epoch (before low-pass)")] if raw is not None else []
        panels.append((axs[j, ncol - 1], filtered, "filtered" if raw is not None else "estimate"))
        for ax, x, lab in panels:
            y = np.asarray(x)[:, j] * fac
            ax.plot(t, y, lw=0.5 if x is raw else 1.2, color=AXIS_COLORS[j], label=lab)
            if x is filtered and sigma is not None:
                s = np.asarray(sigma)[:, j] * fac
                ax.fill_between(t, y - s, y + s, color=AXIS_COLORS[j], alpha=0.2, lw=0, label="1 sigma")
            if truth is not None:
                ax.axhline(truth[j] * fac, color="k", ls="--", lw=1.0, label="truth")
            ax.set_ylabel(f"{name} {AXES[j]}, {unit}")
            ax.grid(alpha=0.3)
            if x is filtered:
                ax.set_ylim(*zoom_limits(t, y, None if sigma is None else s,
                                         None if truth is None else truth[j] * fac))
            if j == 0:
                ax.set_title(lab + (" (zoomed on the second half)" if x is filtered else ""))
    handles, labels = axs[0, ncol - 1].get_legend_handles_labels()
    if raw is not None:
        h0, l0 = axs[0, 0].get_legend_handles_labels()
        handles, labels = h0[:1] + handles, l0[:1] + labels
    for ax in axs[-1]:
        ax.set_xlabel("time, s")
    fig.suptitle(title)
    legend_below(fig, handles, labels)
    return save_figure(fig, path)


def zoom_limits(t_s, y, sigma=None, truth=None, from_fraction: float = 0.5) -> tuple[float, float]:
    """y-limits that show the second half of a series (t >= from_fraction * its span):
    the estimate, its one-sigma band and the truth there, with a margin; at least four
    times the final |error| and final sigma around the truth, so that the error at the
    end of the record is visible. t_s, y, sigma (N,) in the plotted units; truth scalar."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = t >= t[0] + from_fraction * (t[-1] - t[0])
    parts = [y[keep]]
    if sigma is not None:
        sg = np.asarray(sigma, dtype=float)
        parts += [y[keep] - sg[keep], y[keep] + sg[keep]]
    if truth is not None:
        parts.append(np.array([truth]))
    v = np.concatenate(parts)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return -1.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    centre = truth if truth is not None else y[keep][-1] if np.isfinite(y[keep][-1]) else 0.5 * (lo + hi)
    end_err = abs(float(y[-1]) - centre) if np.isfinite(y[-1]) else 0.0
    end_sig = float(sigma[-1]) if sigma is not None and np.isfinite(sigma[-1]) else 0.0
    half = max(4.0 * end_err, 4.0 * end_sig, 0.5 * (hi - lo), 1e-3 * abs(centre), 1e-12)
    lo, hi = min(lo, centre - half), max(hi, centre + half)
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def legend_below(fig, handles, labels, ncol: int | None = None, bottom: float = 0.07) -> None:
    """One legend for the figure, below the panels (outside the data), de-duplicated;
    bottom: the figure fraction kept free for it."""
    seen: dict = {}
    for h, lab in zip(handles, labels):
        seen.setdefault(lab, h)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=ncol or max(len(seen), 1),
               fontsize=8, frameon=False, bbox_to_anchor=(0.5, 0.0))


def log_time(t_s) -> np.ndarray:
    """Time from the first epoch for a log axis: the first epoch moved to half the first
    step (a log axis has no zero), s."""
    t = np.asarray(t_s, dtype=float) - float(t_s[0])
    if len(t) > 1:
        t[0] = 0.5 * t[1]
    else:
        t[0] = 1.0
    return t


def plot_error_band(path, t_s, est, sigma, truth, density=None, title: str = "") -> str:
    """:func:`error_band_figure` written to path (PNG); the path."""
    return save_figure(error_band_figure(t_s, est, sigma, truth, density, title), path)


def error_band_figure(t_s, est, sigma, truth, density=None, title: str = ""):
    """Estimate minus truth and its +-1 sigma band against log time, 2 x 3 panels
    (accelerometer mm/s^2, gyro urad/s), autoscaled on a symmetric-log error axis (linear
    within the final sigma of the axis, logarithmic beyond) so that nothing is clipped.

    t_s (N,) s; est, sigma (N, 6): acc m/s^2 then gyro rad/s, body axes; truth (6,).
    density: optional (6,) white-noise densities (VRW m/s/sqrt(s), ARW rad/sqrt(s)) for
    the Cramer-Rao bound N/sqrt(t) of a constant bias with nothing else unknown.
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.4), sharex=True)
    t = log_time(t_s)
    est = np.asarray(est, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    truth = np.asarray(truth, dtype=float)
    for k, (fac, unit, lab) in enumerate((ACC_SCALE + ("b_a",), GYRO_SCALE + ("b_g",))):
        for j in range(3):
            ax, c = axes[k, j], 3 * k + j
            e = (est[:, c] - truth[c]) * fac
            s = sigma[:, c] * fac
            ax.fill_between(t, -s, s, color=AXIS_COLORS[j], alpha=0.25, lw=0, label="$\\pm 1\\sigma$ reported")
            ax.plot(t, e, color=AXIS_COLORS[j], lw=1, label="estimate - truth")
            if density is not None:
                b = float(density[c]) / np.sqrt(t) * fac
                ax.plot(t, b, color="k", ls="--", lw=0.8, label="$\\pm$ Cramer-Rao bound $N/\\sqrt{t}$")
                ax.plot(t, -b, color="k", ls="--", lw=0.8)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xscale("log")
            fin = np.abs(s[np.isfinite(s) & (s > 0)])
            if fin.size:
                ax.set_yscale("symlog", linthresh=float(fin[-1]))
            ax.set_title(f"{lab}_{'xyz'[j]}")
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3, which="both")
            if k == 1:
                ax.set_xlabel("time from the first epoch, s (log)")
    fig.suptitle(title)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    legend_below(fig, handles, labels)
    return fig


#: the optional unknowns' series keys, display scale, unit and name.
OPTIONAL_SERIES = (("misalignment_rad", 180 / np.pi * 3600, "arcsec", "mounting misalignment mu"),
                   ("lever_arm_m", 1e3, "mm", "lever arm r"),
                   ("time_offset_s", 1e3, "ms", "time offset tau"))


def plot_optional(path, series: dict, title: str = "") -> str:
    """The optional unknowns' series (keys of OPTIONAL_SERIES, with their "sigma_" twins)
    with their one-sigma bands, time s from the first epoch."""
    plt = pyplot()
    present = [o for o in OPTIONAL_SERIES if o[0] in series]
    fig, axes = plt.subplots(len(present), 1, figsize=(9, 3 * len(present)), sharex=True, squeeze=False)
    t = np.asarray(series[C.TIME], dtype=float)
    t = t - t[0]
    for ax, (key, fac, unit, lab) in zip(axes[:, 0], present):
        v = np.asarray(series[key], dtype=float).reshape(len(t), -1) * fac
        s = np.asarray(series["sigma_" + key], dtype=float).reshape(len(t), -1) * fac
        for j in range(v.shape[1]):
            name = "xyz"[j] if v.shape[1] == 3 else ""
            ax.plot(t, v[:, j], color=AXIS_COLORS[j], lw=1, label=name or lab)
            ax.fill_between(t, v[:, j] - s[:, j], v[:, j] + s[:, j], color=AXIS_COLORS[j], alpha=0.2, lw=0)
            ax.set_ylim(*zoom_limits(t, v[:, j], s[:, j]) if v.shape[1] == 1 else ax.get_ylim())
        ax.set_ylabel(f"{lab}, {unit}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    axes[-1, 0].set_xlabel("time, s")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def write_figures(out_dir, result, master=None, slave=None, truth=None, label: str = "") -> list[str]:
    """Write the figures of `result` (an EstimateResult) to out_dir; return their paths.

    master, slave: the inputs (MasterData / ImuData) for imu.png; truth: Truth, a truth
    dict (truth.json) or (acc, gyro) arrays, drawn on the bias figures and the error
    band. Uses result.details when it is the differential method's DifferentialOutput
    (per-epoch estimates, misalignment figures); every method gets the bias figures, the
    error band (with a truth) and its optional unknowns.
    """
    os.makedirs(out_dir, exist_ok=True)
    tb = truth_biases(truth)
    det = getattr(result, "details", None)
    suffix = f" ({label})" if label else ""
    paths = []
    if slave is not None:
        mf = mw = None
        if master is not None and master.imu is not None:
            from .io import resample_master

            m = master
            if not np.array_equal(master.imu.t_s, slave.t_s):
                try:
                    m = resample_master(master, slave.t_s)
                except ValueError:
                    m = None
            if m is not None:
                mf, mw = m.imu.f_b_mps2, m.imu.w_ib_b_radps
        paths.append(plot_imu(os.path.join(out_dir, "imu.png"), slave.t_s, slave.f_b_mps2,
                              slave.w_ib_b_radps, mf, mw, title="slave and master IMU" + suffix))
    s = result.series
    t = s[C.TIME]
    est = np.column_stack([s[c] for c in C.SERIES_BIAS])
    sig = np.column_stack([s[c] for c in C.SERIES_SIGMA]) if all(c in s for c in C.SERIES_SIGMA) else None
    raw = None
    if det is not None and hasattr(det, "eps_rad"):       # the differential method's per-epoch output
        paths.append(plot_vectors(os.path.join(out_dir, "misalignment.png"), det.t_s, det.eps_rad,
                                  EPS_SCALE, "eps", title="misalignment eps, slave minus master" + suffix))
        paths.append(plot_vectors(os.path.join(out_dir, "misalignment_rate.png"), det.t_s, det.eps_dot_radps,
                                  EPS_RATE_SCALE, "d eps/dt", title="misalignment rate" + suffix))
        raw = np.hstack([det.raw_acc_mps2, det.raw_gyro_radps])
    for k, (name, scale, fname) in enumerate((("b_acc", ACC_SCALE, "bias_acc.png"),
                                               ("b_gyro", GYRO_SCALE, "bias_gyro.png"))):
        cols = slice(3 * k, 3 * k + 3)
        paths.append(plot_bias(
            os.path.join(out_dir, fname), t, est[:, cols], scale, name,
            raw=None if raw is None else raw[:, cols], truth=None if tb is None else tb[k],
            sigma=None if sig is None else sig[:, cols],
            title=("accelerometer" if k == 0 else "gyro") + f" bias, {result.method}" + suffix))
    if tb is not None and sig is not None:
        paths.append(plot_error_band(os.path.join(out_dir, "bias_error_band.png"), t, est, sig,
                                     np.r_[tb[0], tb[1]], density=truth_density(truth),
                                     title=f"{result.method}: error and its reported one-sigma band" + suffix))
    opt = (result.extra or {}).get("series_optional") or {}
    if any(o[0] in opt for o in OPTIONAL_SERIES):
        paths.append(plot_optional(os.path.join(out_dir, "optional_unknowns.png"), opt,
                                   title=f"{result.method}: optional unknowns" + suffix))
    if result.method == "windowed" and master is not None and slave is not None:
        paths += write_slave_error_figures(out_dir, master, slave, label=label)
    return paths


DV_SCALE = (1.0, "m/s")


def write_slave_error_figures(out_dir, master, slave, label: str = "") -> list[str]:
    """misalignment.png and velocity_error.png of the slave INS run from the master at the
    first epoch (MasterData, ImuData), as the windowed estimator sees them; their paths."""
    from .windowed import slave_errors

    os.makedirs(out_dir, exist_ok=True)
    suffix = f" ({label})" if label else ""
    _, sl, _, eps, dv, _ = slave_errors(master, slave)
    return [plot_vectors(os.path.join(out_dir, "misalignment.png"), sl.t_s, eps, EPS_SCALE, "eps",
                         names=NED, title="misalignment eps, slave INS minus master" + suffix),
            plot_vectors(os.path.join(out_dir, "velocity_error.png"), sl.t_s, dv, DV_SCALE, "dv",
                         names=NED, title="velocity error, slave INS minus master" + suffix)]


def truth_density(truth) -> np.ndarray | None:
    """(6,) white-noise densities (VRW m/s/sqrt(s) x3, ARW rad/sqrt(s) x3) from a Truth
    (its params) or a truth.json dict (flat, as aligner simulate writes it) carrying
    vrw_mps_rts / arw_rad_rts; None when absent."""
    params = truth if isinstance(truth, dict) else getattr(truth, "params", None)   # truth.json is flat
    if isinstance(params, dict) and "vrw_mps_rts" not in params:
        params = params.get("params")
    if not isinstance(params, dict) or "vrw_mps_rts" not in params or "arw_rad_rts" not in params:
        return None
    d = np.r_[np.broadcast_to(np.asarray(params["vrw_mps_rts"], dtype=float), (3,)),
              np.broadcast_to(np.asarray(params["arw_rad_rts"], dtype=float), (3,))]
    return d if np.all(np.isfinite(d)) and np.all(d > 0) else None


def plot_relative_errors(path, runs, marks=((3.0, 0.05), (60.0, 0.01)), title: str = "") -> str:
    """|b_hat - b| / |b| against time, log scale, worst axis of each group, several runs.

    runs: list of (label, t_s (N,), estimates (N, 6) acc then gyro, truth (6,)), each
    optionally followed by density (6,): the white-noise densities (VRW m/s/sqrt(s), ARW
    rad/sqrt(s)); with it the Cramer-Rao bound N/sqrt(t) / |b| of the worst axis is drawn
    (the largest over the runs). marks: (time s, tolerance) pairs drawn as targets.
    """
    plt = pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(12, 5.2), sharey=True)
    cmap = plt.get_cmap("viridis")
    bound: list[np.ndarray | None] = [None, None]
    floor = 1e-6
    for i, run in enumerate(runs):
        label, t, est, truth = run[:4]
        rel = np.abs(est - truth) / np.abs(truth)
        tt = log_time(t)
        color = cmap(i / max(len(runs) - 1, 1))
        for k, ax in enumerate(axs):
            worst = np.max(rel[:, 3 * k:3 * k + 3], axis=1)
            ax.loglog(tt, np.maximum(worst, floor), lw=0.9, color=color, label=f"heading {label}")
            if len(run) > 4 and run[4] is not None:
                b = np.max(np.asarray(run[4], dtype=float)[3 * k:3 * k + 3] / np.abs(truth[3 * k:3 * k + 3]))
                curve = b / np.sqrt(tt)
                bound[k] = curve if bound[k] is None else np.maximum(bound[k], curve)  # type: ignore[arg-type]  # not None here
                bound_t = tt
    for k, ax in enumerate(axs):
        if bound[k] is not None:
            ax.loglog(bound_t, bound[k], color="k", ls="--", lw=1.2,
                      label="Cramer-Rao bound N/sqrt(t)/|b|, worst axis")
        for tm, tol in marks:
            ax.plot([tm], [tol], marker="v", color="red", ms=9, ls="none")
            ax.annotate(f"target {tol:.0%} at {tm:g} s", (tm, tol), textcoords="offset points", xytext=(5, 6),
                        color="red", fontsize=8)
        ax.axhline(0.1, color="gray", ls=":", lw=1, label="10 % of the truth (T10 threshold)")
        ax.set_xlabel("time from the first epoch, s (log)")
        ax.set_title(("accelerometer" if k == 0 else "gyro") + " biases: worst axis")
        ax.grid(alpha=0.3, which="both")
        ax.set_ylim(floor, 2)
    axs[0].set_ylabel("|estimate - truth| / |truth|")
    fig.suptitle(title)
    handles, labels = axs[0].get_legend_handles_labels()
    legend_below(fig, handles, labels, ncol=min(len(set(labels)), 6), bottom=0.14)
    return save_figure(fig, path)
