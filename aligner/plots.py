"""Figures of an estimate (matplotlib, Agg backend, PNG): the paper's figures 1-8.

- imu.png: the slave's IMU samples, with the master's where recorded (paper fig. 1-2).
- misalignment.png: eps against time, NED, microradians (fig. 3).
- misalignment_rate.png: eps' against time, microradians per second (fig. 4).
- bias_acc.png, bias_gyro.png: the per-epoch bias estimates before (left) and after
  (right) the low-pass filter, with the truth when given (fig. 5-8). For estimators
  without per-epoch estimates only the series (and its one-sigma band) is drawn.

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
            if x is filtered and truth is not None:
                # the filtered estimate starts at zero; zoom on the truth's neighbourhood
                tv = truth[j] * fac
                span = max(0.3 * abs(tv), 4 * float(np.nanmedian(np.abs(s))) if sigma is not None else 0.0)
                lo, hi = min(0.0, tv - span), max(0.0, tv + span)
                ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
            if j == 0:
                ax.set_title(lab)
    axs[0, ncol - 1].legend(loc="lower right", fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("time, s")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def write_figures(out_dir, result, master=None, slave=None, truth=None, label: str = "") -> list[str]:
    """Write the figures of `result` (an EstimateResult) to out_dir; return their paths.

    master, slave: the inputs (MasterData / ImuData) for imu.png; truth: Truth, a truth
    dict (truth.json) or (acc, gyro) arrays, drawn on the bias figures. Uses
    result.details (the differential method's DifferentialOutput) when present for the
    per-epoch estimates and the misalignment figures.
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
    if det is not None:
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
    return paths


def plot_relative_errors(path, runs, marks=((3.0, 0.05), (60.0, 0.01)), title: str = "") -> str:
    """|b_hat - b| / |b| against time, log scale, for several runs.

    runs: list of (label, t_s (N,), estimates (N, 6) acc then gyro, truth (6,)).
    marks: (time s, tolerance) pairs drawn as the targets to meet.
    """
    plt = pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
    cmap = plt.get_cmap("viridis")
    for i, (label, t, est, truth) in enumerate(runs):
        rel = np.abs(est - truth) / np.abs(truth)
        tt = np.asarray(t) - t[0]
        color = cmap(i / max(len(runs) - 1, 1))
        for k, ax in enumerate(axs):
            worst = np.max(rel[:, 3 * k:3 * k + 3], axis=1)
            ax.semilogy(tt, np.maximum(worst, 1e-6), lw=0.9, color=color, label=label)
    for k, ax in enumerate(axs):
        for tm, tol in marks:
            ax.plot([tm], [tol], marker="v", color="red", ms=9, ls="none")
            ax.annotate(f"{tol:.0%} at {tm:g} s", (tm, tol), textcoords="offset points", xytext=(5, 6),
                        color="red", fontsize=8)
        ax.axhline(0.1, color="gray", ls=":", lw=1)
        ax.set_xlabel("time, s")
        ax.set_title(("accelerometer" if k == 0 else "gyro") + " biases: worst axis")
        ax.grid(alpha=0.3, which="both")
        ax.set_ylim(1e-5, 2)
    axs[0].set_ylabel("|estimate - truth| / |truth|")
    axs[1].legend(loc="upper right", fontsize=7, ncol=2, title="heading")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
