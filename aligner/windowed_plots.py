"""Figures of the windowed and IMU-to-IMU estimates (matplotlib, Agg, PNG).

aligner.plots.write_figures draws what every method shares (imu.png, bias_acc.png and
bias_gyro.png: the estimate series with its one-sigma band and the truth). This module
adds, for method "windowed" / "imu":

- misalignment.png, velocity_error.png: the slave INS's eps (urad, NED) and dv (m/s,
  NED) against the master: the data the windowed estimator fits (as the differential
  method's misalignment.png);
- bias_error_band.png: estimate minus truth with the +-1 sigma band per bias axis, on a
  log time axis (where the bound N/sqrt(T) is a straight line), when the truth is known;
- optional_unknowns.png: mu (arcsec), lever arm (mm), time offset (ms) series with
  their bands, when estimated.
Units: time s from the record's first epoch.
"""
from __future__ import annotations

import math
import os

import numpy as np

from . import columns as C
from .plots import AXIS_COLORS, NED, plot_vectors, pyplot, save_figure, truth_biases

EPS_SCALE = (1e6, "$\\mu$rad")
DV_SCALE = (1.0, "m/s")
_OPT = (("misalignment_rad", 180 / math.pi * 3600, "arcsec", "mounting misalignment mu"),
        ("lever_arm_m", 1e3, "mm", "lever arm r"),
        ("time_offset_s", 1e3, "ms", "time offset tau"))


def plot_error_band(path, t_s, est, sigma, truth, title: str = "") -> str:
    """(estimate - truth) and +-sigma against log time: 2 x 3 panels (acc mm/s^2,
    gyro urad/s)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    t = np.asarray(t_s, dtype=float)
    t = t - t[0] + (t[1] - t[0] if len(t) > 1 else 1.0)
    for k, (fac, unit, lab) in enumerate(((1e3, "mm/s$^2$", "b_a"), (1e6, "$\\mu$rad/s", "b_g"))):
        for j in range(3):
            ax = axes[k, j]
            e = (est[:, 3 * k + j] - truth[3 * k + j]) * fac
            s = sigma[:, 3 * k + j] * fac
            ax.fill_between(t, -s, s, color=AXIS_COLORS[j], alpha=0.25, lw=0, label="$\\pm 1\\sigma$ (bound)")
            ax.plot(t, e, color=AXIS_COLORS[j], lw=1, label="estimate - truth")
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xscale("log")
            ax.set_title(f"{lab}_{'xyz'[j]}")
            ax.set_ylabel(unit)
            if k == 1:
                ax.set_xlabel("time s")
            fin = s[np.isfinite(s)]
            if fin.size:
                lim = 4 * float(np.nanmedian(fin))
                ax.set_ylim(-lim, lim)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_optional(path, series: dict, title: str = "") -> str:
    """The optional unknowns' series with their one-sigma bands."""
    plt = pyplot()
    present = [o for o in _OPT if o[0] in series]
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
        ax.set_ylabel(f"{lab}, {unit}")
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("time s")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def write_figures(out_dir, result, master=None, slave=None, truth=None, label: str = "") -> list[str]:
    """The extra figures of a windowed / imu result; returns their paths (see module)."""
    os.makedirs(out_dir, exist_ok=True)
    suffix = f" ({label})" if label else ""
    paths = []
    if master is not None and slave is not None and result.method == "windowed":
        from .windowed import slave_errors

        _, sl, _, eps, dv, _ = slave_errors(master, slave)
        paths.append(plot_vectors(os.path.join(out_dir, "misalignment.png"), sl.t_s, eps, EPS_SCALE, "eps",
                                  names=NED, title="misalignment eps, slave INS minus master" + suffix))
        paths.append(plot_vectors(os.path.join(out_dir, "velocity_error.png"), sl.t_s, dv, DV_SCALE, "dv",
                                  names=NED, title="velocity error, slave INS minus master" + suffix))
    s = result.series
    tb = truth_biases(truth)
    if tb is not None and all(c in s for c in C.SERIES_SIGMA):
        est = np.column_stack([s[c] for c in C.SERIES_BIAS])
        sig = np.column_stack([s[c] for c in C.SERIES_SIGMA])
        paths.append(plot_error_band(os.path.join(out_dir, "bias_error_band.png"), s[C.TIME], est, sig,
                                     np.r_[tb[0], tb[1]], title=f"{result.method}: error and bound" + suffix))
    opt = result.extra.get("series_optional") or {}
    if any(o[0] in opt for o in _OPT):
        paths.append(plot_optional(os.path.join(out_dir, "optional_unknowns.png"), opt,
                                   title=f"{result.method}: optional unknowns" + suffix))
    return paths
