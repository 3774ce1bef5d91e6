"""Figures of an estimate (matplotlib, Agg backend, PNG): the paper's figures 1-8.

- imu.png: the slave's IMU samples, with the master's where recorded (paper fig. 1-2).
- misalignment.png: eps against time, NED, microradians (fig. 3).
- misalignment_rate.png: eps' against time, deg/h (the gyro-bias unit: eps' is the
  gyro bias seen through the attitude) (fig. 4).
- bias_acc.png, bias_gyro.png: the per-epoch bias estimates (left, when the method has
  them) and the method's estimate series with its one-sigma band (right), the truth
  dashed when given (fig. 5-8). The labels name what the series is under the settings
  used (:func:`estimate_label`: the expanding mean, the low-pass filter with its time
  constant, the Kalman filter, the growing or sliding window). The estimate panels are
  zoomed on the second half of the record, so that the final error can be seen; the
  per-epoch panels are autoscaled.
- bias_error_band.png (every method, when the truth is known): |estimate - truth| with
  the reported 1-sigma and 3-sigma of the estimate, and the Cramer-Rao bound N/sqrt(t)
  when the truth carries the noise densities, log-log (the convergence N/sqrt(t) is a
  straight line); each panel's title gives the final |error| in sigmas.
- optional_unknowns.png: mounting misalignment, lever arm and time offset series with
  their bands, when the method estimated them (result.extra["series_optional"]).
- misalignment.png, velocity_error.png for method "windowed": the slave INS's eps (urad)
  and dv (m/s), NED, against the master: the data the windowed estimator fits.

Units, the same on every figure (and on the axis labels): angular rates of motion in
deg/s (RATE_SCALE), gyro biases and the misalignment rate in deg/h (GYRO_SCALE),
accelerometer biases in mm/s^2 (ACC_SCALE), specific force in m/s^2.

Time: every figure of one record has the same time axis, the record's own time (a log's
time from its start, a CSV file's stamps: :func:`record_time_axis`); the time-series
panels span the whole record, and when the estimate used only a stretch of it, the
record outside the stretch is shaded and the stretch's ends are marked (dotted).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..core import columns as C

#: display scales: (factor from SI, unit label). Accelerometer biases in mm/s^2, gyro
#: biases (and the misalignment rate, the gyro bias seen through the attitude) in deg/h,
#: angular rates of motion in deg/s, specific force in m/s^2: one unit each on every figure.
ACC_SCALE = (1e3, "mm/s$^2$")
GYRO_SCALE = (180.0 / np.pi * 3600.0, "deg/h")
RATE_SCALE = (180.0 / np.pi, "deg/s")
FORCE_SCALE = (1.0, "m/s$^2$")
EPS_SCALE = (1e6, "$\\mu$rad")
EPS_RATE_SCALE = GYRO_SCALE
#: the x label of every time axis: the record's own time (a log's from its start, a CSV
#: file's stamps), s
TIME_LABEL = "record time, s"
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
    """(bias_acc_mps2 (3,), bias_gyro_radps (3,)) from an aligner.core.data.Truth, a dict with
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


@dataclass(frozen=True)
class TimeAxis:
    """The time axis every figure of one record shares.

    origin_s: the time drawn as 0, s in the record's own time (0: that time as it is).
    label: the axis label. span_s: (first, last)
    sample of the whole record, s in the record's time, or None (the series' own span).
    used_s: (first, last) epoch the estimate used, s: when it is not the whole span, the
    record outside it is shaded and its ends are marked.
    """

    origin_s: float = 0.0
    label: str = TIME_LABEL
    span_s: tuple[float, float] | None = None
    used_s: tuple[float, float] | None = None

    def x(self, t_s) -> np.ndarray:
        """Times t_s (s, the record's time) on this axis."""
        return np.asarray(t_s, dtype=float) - self.origin_s

    def apply(self, ax) -> None:
        """The span as x limits, on a linear time axis; when the estimate used a stretch
        only, the record outside it shaded and the stretch's ends marked (dotted)."""
        if self.span_s is not None and self.span_s[1] > self.span_s[0]:
            ax.set_xlim(self.span_s[0] - self.origin_s, self.span_s[1] - self.origin_s)
        if self.stretch_shown():
            # each artist carries its kind as gid; only the first of a kind is labelled (one legend entry)
            assert self.span_s is not None and self.used_s is not None  # stretch_shown() says both are set
            (s0, s1), (u0, u1) = self.span_s, self.used_s
            for k, (a, b) in enumerate(p for p in ((s0, u0), (u1, s1)) if p[1] > p[0]):
                ax.axvspan(a - self.origin_s, b - self.origin_s, color="0.5", alpha=0.15, lw=0, zorder=0,
                           label=OUTSIDE_LABEL if k == 0 else "_" + OUTSIDE_LABEL, gid=OUTSIDE_LABEL)
            for k, u in enumerate((u0, u1)):
                ax.axvline(u - self.origin_s, color="0.4", ls=":", lw=0.9, zorder=0,
                           label=STRETCH_LABEL if k == 0 else "_" + STRETCH_LABEL, gid=STRETCH_LABEL)

    def stretch_shown(self) -> bool:
        """True when the estimate used a part of the record only (the shading is drawn)."""
        if self.span_s is None or self.used_s is None:
            return False
        tol = 1e-6 * max(self.span_s[1] - self.span_s[0], 1e-9)
        return self.used_s[0] > self.span_s[0] + tol or self.used_s[1] < self.span_s[1] - tol


#: the legend entries of the stretch's ends (dotted lines) and of the record outside it (shaded)
STRETCH_LABEL = "ends of the stretch the estimate used"
OUTSIDE_LABEL = "not used by the estimate"


def default_time_axis(t_s) -> TimeAxis:
    """A TimeAxis of the record's own time (origin 0), spanning t_s (s)."""
    t = np.asarray(t_s, dtype=float)
    return TimeAxis(span_s=(float(t[0]), float(t[-1])))


def imu_figure(t_s, slave_f_mps2, slave_w_radps, master_f_mps2=None, master_w_radps=None,
             title: str = "IMU data", time: TimeAxis | None = None):
    """Slave (and master) specific force, m/s^2 (FORCE_SCALE), and angular rate, deg/s
    (RATE_SCALE), body axes, against time (TimeAxis; default from t_s[0])."""
    plt = pyplot()
    ta = time or default_time_axis(t_s)
    fig, axs = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    t = ta.x(t_s)
    for j in range(3):
        for row, (s, m, lab, (fac, unit)) in enumerate(((slave_f_mps2, master_f_mps2, "f", FORCE_SCALE),
                                                        (slave_w_radps, master_w_radps, "w", RATE_SCALE))):
            ax = axs[row, j]
            ax.plot(t, np.asarray(s)[:, j] * fac, lw=0.6, color="tab:red", label="slave")
            if m is not None:
                ax.plot(t, np.asarray(m)[:, j] * fac, lw=1.0, color="k", ls="--", label="master")
            ax.set_ylabel(f"{lab}$_{AXES[j]}$, {unit}")
            ax.grid(alpha=0.3)
            ax.ticklabel_format(axis="y", useOffset=False)
            ta.apply(ax)
    for ax in axs[1]:
        ax.set_xlabel(ta.label)
    fig.suptitle(title)
    handles, labels = axs[0, 0].get_legend_handles_labels()
    legend_below(fig, handles, labels)
    return fig


def plot_imu(path, *args, **kwargs) -> str:
    """:func:`imu_figure` written to path (PNG); the path."""
    return save_figure(imu_figure(*args, **kwargs), path)


def vectors_figure(t_s, x, scale, ylabel: str, names=NED, title: str = "",
                 time: TimeAxis | None = None):
    """Three components of x (N, 3) against time (TimeAxis), one panel each."""
    plt = pyplot()
    ta = time or default_time_axis(t_s)
    fac, unit = scale
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = ta.x(t_s)
    for j, ax in enumerate(axs):
        ax.plot(t, np.asarray(x)[:, j] * fac, lw=0.8, color=AXIS_COLORS[j])
        ax.set_ylabel(f"{ylabel} {names[j]}, {unit}")
        ax.grid(alpha=0.3)
        ta.apply(ax)
    axs[-1].set_xlabel(ta.label)
    fig.suptitle(title)
    handles, labels = axs[0].get_legend_handles_labels()
    if handles:
        legend_below(fig, handles, labels, bottom=0.05)
    else:
        fig.tight_layout()
    return fig


def plot_vectors(path, *args, **kwargs) -> str:
    """:func:`vectors_figure` written to path (PNG); the path."""
    return save_figure(vectors_figure(*args, **kwargs), path)


def estimate_label(method: str, settings: dict | None) -> str:
    """What a method's estimate series is under its settings (the legend of the bias
    figures): the differential method's expanding mean or low-pass filter (with its time
    constant), the Kalman filter (its mode), the windowed fit's window, the regression's."""
    s = settings or {}
    if method == "differential":
        if s.get("filter", "mean") == "lowpass":
            tau, growth = float(s.get("lowpass_tau_s", float("nan"))), float(s.get("lowpass_growth", 0.0))
            sched = f"tau = max({tau:g} s, {growth:g} t)" if growth > 0 else f"fixed tau = {tau:g} s"
            return f"low-pass filtered ({sched})"
        return "expanding mean of the per-epoch estimates"
    if method == "kalman":
        return f"Kalman filter estimate ({s.get('mode', 'feedback')}, measuring {s.get('measurements', '?')})"
    if method == "windowed":
        w = s.get("window", "growing")
        if w == "sliding":
            return f"sliding-window fit (last {float(s.get('window_s', float('nan'))):g} s)"
        if w == "batch":
            return "batch fit (one solve over the record)"
        return f"growing-window fit (every {float(s.get('update_interval_s', float('nan'))):g} s)"
    if method == "imu":
        return f"growing-window regression (every {float(s.get('update_interval_s', float('nan'))):g} s)"
    return f"{method} estimate"


def raw_label(method: str, settings: dict | None) -> str:
    """The legend of the per-epoch estimates (the differential method's), named by what
    takes them: the expanding mean or the low-pass filter."""
    s = settings or {}
    into = "the low-pass filter" if s.get("filter", "mean") == "lowpass" else "the mean"
    return f"per-epoch estimates (input of {into})"


def bias_figure(t_s, filtered, scale, name: str, raw=None, truth=None, sigma=None,
              title: str = "", label: str = "estimate", raw_t_s=None, raw_label_text: str = "per-epoch estimates",
              time: TimeAxis | None = None):
    """Bias estimates (N, 3) body axes: raw per-epoch estimates (left, when given; at
    raw_t_s, default t_s) and the estimate series `label` with its one-sigma band
    (right), the truth (3,) dashed, against time (TimeAxis)."""
    plt = pyplot()
    ta = time or default_time_axis(t_s)
    fac, unit = scale
    ncol = 2 if raw is not None else 1
    fig, axs = plt.subplots(3, ncol, figsize=(6 * ncol, 7), sharex=True, squeeze=False)
    t = ta.x(t_s)
    tr = t if raw_t_s is None else ta.x(raw_t_s)
    for j in range(3):
        panels = [(axs[j, 0], raw, tr, raw_label_text)] if raw is not None else []
        panels.append((axs[j, ncol - 1], filtered, t, label))
        for ax, x, tx, lab in panels:
            y = np.asarray(x)[:, j] * fac
            ax.plot(tx, y, lw=0.5 if x is raw else 1.2, color=AXIS_COLORS[j], label=lab)
            if x is filtered and sigma is not None:
                s = np.asarray(sigma)[:, j] * fac
                ax.fill_between(tx, y - s, y + s, color=AXIS_COLORS[j], alpha=0.2, lw=0,
                                label="$\\pm 1\\sigma$ reported")
            if truth is not None:
                ax.axhline(truth[j] * fac, color="k", ls="--", lw=1.0, label="truth")
            ax.set_ylabel(f"{name} {AXES[j]}, {unit}")
            ax.grid(alpha=0.3)
            if x is filtered:
                ax.set_ylim(*zoom_limits(tx, y, None if sigma is None else s,
                                         None if truth is None else truth[j] * fac))
            ta.apply(ax)
            if j == 0:
                ax.set_title(("estimate" if x is filtered else "per-epoch estimates")
                             + (" (zoomed on the second half)" if x is filtered else ""), fontsize=10)
    handles, labels = axs[0, ncol - 1].get_legend_handles_labels()
    if raw is not None:
        h0, l0 = axs[0, 0].get_legend_handles_labels()
        handles, labels = h0[:1] + handles, l0[:1] + labels
    for ax in axs[-1]:
        ax.set_xlabel(ta.label)
    fig.suptitle(title)
    legend_below(fig, handles, labels, ncol=2, bottom=0.1)
    return fig


def plot_bias(path, *args, **kwargs) -> str:
    """:func:`bias_figure` written to path (PNG); the path."""
    return save_figure(bias_figure(*args, **kwargs), path)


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


def plot_error_band(path, t_s, est, sigma, truth, density=None, title: str = "",
                    time: TimeAxis | None = None) -> str:
    """:func:`error_band_figure` written to path (PNG); the path."""
    return save_figure(error_band_figure(t_s, est, sigma, truth, density, title, time=time), path)


def error_band_limits(abs_err, sigma, bound=None) -> tuple[float, float]:
    """Log y-limits of an error panel (plotted units): the top above every |error|, 3
    sigma and bound value (x 2); the bottom below the smallest sigma (/ 3) and the 5th
    percentile of |error| (its dips to zero at sign changes go below), at most 7 decades
    under the top."""
    def positive(a):
        a = np.asarray(a, dtype=float).ravel() if a is not None else np.zeros(0)
        return a[np.isfinite(a) & (a > 0)]

    e, s, b = positive(abs_err), positive(sigma), positive(bound)
    tops = [v.max() for v in (e, 3 * s, b) if v.size]
    if not tops:
        return 1e-3, 1.0
    hi = 2.0 * max(tops)
    lows = [v for v in ((s.min() / 3 if s.size else None), (np.percentile(e, 5) if e.size else None)) if v]
    lo = min(lows) if lows else hi * 1e-3
    return max(lo, hi * 1e-7), hi


def error_band_figure(t_s, est, sigma, truth, density=None, title: str = "", time: TimeAxis | None = None):
    """|estimate - truth| with the reported 1-sigma (shaded) and 3-sigma (dotted) of the
    estimate against time, log-log, 2 x 3 panels (accelerometer mm/s^2, gyro deg/h);
    each panel titled with its final |error| in sigmas (or "unobservable" when the final
    estimate is NaN).

    t_s (N,) s; est, sigma (N, 6): acc m/s^2 then gyro rad/s, body axes; truth (6,).
    density: optional (6,) white-noise densities (VRW m/s/sqrt(s), ARW rad/sqrt(s)) for
    the Cramer-Rao bound N/sqrt(t) of a constant bias with nothing else unknown (t from
    the first epoch). time: the record's TimeAxis (its origin and label; a log axis has
    no zero, so an epoch at the origin is drawn at half the first step).
    """
    plt = pyplot()
    ta = time or default_time_axis(t_s)
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.6), sharex=True)
    elapsed = log_time(t_s)
    x = ta.x(t_s)
    x = np.where(x > 0, x, elapsed)
    est = np.asarray(est, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    truth = np.asarray(truth, dtype=float)
    for k, (fac, unit, lab) in enumerate((ACC_SCALE + ("b_a",), GYRO_SCALE + ("b_g",))):
        for j in range(3):
            ax, c = axes[k, j], 3 * k + j
            e = np.abs(est[:, c] - truth[c]) * fac
            s = sigma[:, c] * fac
            b = None if density is None else float(density[c]) / np.sqrt(elapsed) * fac
            lo, hi = error_band_limits(e, s, b)
            ax.fill_between(x, lo, s, color=AXIS_COLORS[j], alpha=0.25, lw=0, label="1$\\sigma$ reported")
            ax.plot(x, 3 * s, color=AXIS_COLORS[j], ls=":", lw=1.0, label="3$\\sigma$ reported")
            ax.plot(x, e, color=AXIS_COLORS[j], lw=1, label="|estimate - truth|")
            if b is not None:
                ax.plot(x, b, color="k", ls="--", lw=0.8, label="Cramer-Rao bound $N/\\sqrt{t}$")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_ylim(lo, hi)
            if np.isfinite(s[-1]) and s[-1] > 0 and np.isfinite(e[-1]):
                end = f"final |error| = {e[-1] / s[-1]:.2f} $\\sigma$"
            else:                                   # NaN: the method flagged the axis unobservable
                end = "no final estimate (unobservable)"
            ax.set_title(f"{lab}_{'xyz'[j]}: {end}", fontsize=10)
            ax.set_ylabel(f"|error|, {unit}")
            ax.grid(alpha=0.3, which="both")
            if k == 1:
                ax.set_xlabel(ta.label + " (log)")
    fig.suptitle(title)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    legend_below(fig, handles, labels)
    return fig


#: the optional unknowns' series keys, display scale, unit and name.
OPTIONAL_SERIES = (("misalignment_rad", 180 / np.pi * 3600, "arcsec", "mounting misalignment mu"),
                   ("lever_arm_m", 1e3, "mm", "lever arm r"),
                   ("time_offset_s", 1e3, "ms", "time offset tau"))


def optional_figure(series: dict, title: str = "", time: TimeAxis | None = None):
    """The optional unknowns' series (keys of OPTIONAL_SERIES, with their "sigma_" twins)
    with their one-sigma bands, against time (TimeAxis)."""
    plt = pyplot()
    present = [o for o in OPTIONAL_SERIES if o[0] in series]
    fig, axes = plt.subplots(len(present), 1, figsize=(9, 3 * len(present)), sharex=True, squeeze=False)
    ta = time or default_time_axis(series[C.TIME])
    t = ta.x(series[C.TIME])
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
        ta.apply(ax)
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    axes[-1, 0].set_xlabel(ta.label)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_optional(path, *args, **kwargs) -> str:
    """:func:`optional_figure` written to path (PNG); the path."""
    return save_figure(optional_figure(*args, **kwargs), path)


def details_field(det, name: str):
    """Field `name` of a method's details: an attribute (aligner.estimators.differential's
    DifferentialOutput) or a key (the C runtime's dict); None when absent."""
    if det is None:
        return None
    if isinstance(det, dict):
        return det.get(name)
    return getattr(det, name, None)


def record_time_axis(series_t_s, slave=None, t0_s: float = 0.0, time_label: str | None = None,
                     master=None) -> TimeAxis:
    """The TimeAxis of a record's figures: the record's own time (t_s as read: a log's
    time from its start, a CSV file's stamps, less the whole-second time_origin_s of
    absolute stamps, which the label names), t0_s drawn as 0; spanning the slave's samples
    (else the series). The stretch used (marked when it is not the whole span): where the
    master's navigation solution overlaps the slave (the epochs the methods share), else
    the series' span."""
    ts = np.asarray(series_t_s, dtype=float)
    used = (float(ts[0]), float(ts[-1]))
    span = (float(slave.t_s[0]), float(slave.t_s[-1])) if slave is not None else used
    nav = getattr(master, "nav", None)
    if nav is not None and len(nav.t_s):
        lo, hi = max(float(nav.t_s[0]), span[0]), min(float(nav.t_s[-1]), span[1])
        if hi > lo:
            used = (lo, hi)
    origin = float(getattr(slave, "time_origin_s", 0.0) or 0.0) + float(t0_s)
    label = time_label or (TIME_LABEL if origin == 0 else f"record time - {origin:.0f} s, s")
    return TimeAxis(origin_s=float(t0_s), label=label, span_s=(min(span[0], used[0]), max(span[1], used[1])),
                    used_s=used)


def record_figures(result, master=None, slave=None, truth=None, label: str = "",
                   t0_s: float = 0.0, time_label: str | None = None) -> dict:
    """The figures of `result` (an EstimateResult) as matplotlib Figures, {file name: Figure},
    in the order :func:`write_figures` writes them (the caller closes them; save_figure does).

    master, slave: the inputs (MasterData / ImuData) for imu.png; truth: Truth, a truth
    dict (truth.json) or (acc, gyro) arrays, drawn on the bias figures and the error
    band. Uses result.details when it carries the differential method's per-epoch output
    (either backend: the per-epoch estimates, the misalignment figures); every method
    gets the bias figures, the error band (with a truth) and its optional unknowns.
    t0_s: the record time drawn as 0 on every figure, s (default 0: the record's own
    time, :func:`record_time_axis`). time_label: the time axes' label.
    """
    tb = truth_biases(truth)
    det = getattr(result, "details", None)
    suffix = f" ({label})" if label else ""
    s = result.series
    t = s[C.TIME]
    ta = record_time_axis(t, slave, t0_s, time_label, master)
    figs = {}
    if slave is not None:
        mf = mw = None
        if master is not None and master.imu is not None:
            from ..records.resample import resample_master

            m = master
            if not np.array_equal(master.imu.t_s, slave.t_s):
                try:
                    m = resample_master(master, slave.t_s)
                except ValueError:
                    m = None
            if m is not None:
                mf, mw = m.imu.f_b_mps2, m.imu.w_ib_b_radps
        figs["imu.png"] = imu_figure(slave.t_s, slave.f_b_mps2, slave.w_ib_b_radps, mf, mw,
                                     title="slave and master IMU" + suffix, time=ta)
    est = np.column_stack([s[c] for c in C.SERIES_BIAS])
    sig = np.column_stack([s[c] for c in C.SERIES_SIGMA]) if all(c in s for c in C.SERIES_SIGMA) else None
    raw = raw_t = None
    det_t, eps = details_field(det, "t_s"), details_field(det, "eps_rad")
    if det_t is not None and eps is not None:       # the differential method's per-epoch output
        figs["misalignment.png"] = vectors_figure(det_t, eps, EPS_SCALE, "eps",
                                                  title="misalignment eps, slave minus master" + suffix, time=ta)
        eps_dot = details_field(det, "eps_dot_radps")
        if eps_dot is not None:
            figs["misalignment_rate.png"] = vectors_figure(det_t, eps_dot, EPS_RATE_SCALE, "d eps/dt",
                                                           title="misalignment rate" + suffix, time=ta)
        ra, rg = details_field(det, "raw_acc_mps2"), details_field(det, "raw_gyro_radps")
        if ra is not None and rg is not None:
            raw, raw_t = np.hstack([ra, rg]), det_t
    settings = result.settings or {}
    series_label = estimate_label(result.method, settings)
    for k, (name, scale, fname) in enumerate((("b_acc", ACC_SCALE, "bias_acc.png"),
                                               ("b_gyro", GYRO_SCALE, "bias_gyro.png"))):
        cols = slice(3 * k, 3 * k + 3)
        figs[fname] = bias_figure(
            t, est[:, cols], scale, name,
            raw=None if raw is None else raw[:, cols], truth=None if tb is None else tb[k],
            sigma=None if sig is None else sig[:, cols], label=series_label, raw_t_s=raw_t,
            raw_label_text=raw_label(result.method, settings),
            title=("accelerometer" if k == 0 else "gyro") + f" bias, {result.method}" + suffix, time=ta)
    if tb is not None and sig is not None:
        figs["bias_error_band.png"] = error_band_figure(
            t, est, sig, np.r_[tb[0], tb[1]], density=truth_density(truth),
            title=f"{result.method} ({series_label}): |error| and its reported sigma" + suffix, time=ta)
    opt = (result.extra or {}).get("series_optional") or {}
    if any(o[0] in opt for o in OPTIONAL_SERIES):
        figs["optional_unknowns.png"] = optional_figure(opt, title=f"{result.method}: optional unknowns" + suffix,
                                                        time=ta)
    if result.method == "windowed" and master is not None and slave is not None:
        figs.update(slave_error_figures(master, slave, label=label, time=ta))
    return figs


def write_figures(out_dir, result, master=None, slave=None, truth=None, label: str = "",
                  t0_s: float = 0.0, time_label: str | None = None) -> list[str]:
    """Write :func:`record_figures` (same arguments) to out_dir as PNGs; their paths."""
    os.makedirs(out_dir, exist_ok=True)
    figs = record_figures(result, master, slave, truth, label, t0_s, time_label)
    return [save_figure(fig, os.path.join(out_dir, name)) for name, fig in figs.items()]


DV_SCALE = (1.0, "m/s")


def slave_error_figures(master, slave, label: str = "", time: TimeAxis | None = None) -> dict:
    """{"misalignment.png", "velocity_error.png": Figure} of the slave INS run from the
    master at the first epoch (MasterData, ImuData), as the windowed estimator sees
    them, against time (TimeAxis; default from the slave's first epoch used)."""
    from ..records.slave_ins import slave_errors

    suffix = f" ({label})" if label else ""
    _, sl, _, eps, dv, _ = slave_errors(master, slave)
    ta = time or default_time_axis(sl.t_s)
    return {"misalignment.png": vectors_figure(sl.t_s, eps, EPS_SCALE, "eps", names=NED,
                                               title="misalignment eps, slave INS minus master" + suffix, time=ta),
            "velocity_error.png": vectors_figure(sl.t_s, dv, DV_SCALE, "dv", names=NED,
                                                 title="velocity error, slave INS minus master" + suffix, time=ta)}


def write_slave_error_figures(out_dir, master, slave, label: str = "", time: TimeAxis | None = None) -> list[str]:
    """:func:`slave_error_figures` written to out_dir as PNGs; their paths."""
    os.makedirs(out_dir, exist_ok=True)
    return [save_figure(fig, os.path.join(out_dir, name))
            for name, fig in slave_error_figures(master, slave, label, time).items()]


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
