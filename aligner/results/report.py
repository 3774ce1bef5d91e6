"""The printed summary of an estimate (what `aligner estimate` shows): one block per
unknown the method reported, "unobservable" where the maneuver did not determine an
axis, the combinations it could not separate, and whether the residuals agree with the
noise the method assumed.

Units: accelerometer bias m/s^2, gyro bias rad/s, mounting misalignment rad, lever arm
m, time offset s; body axes x, y, z. The axis matrices M_a, M_g (docs/sensor-model.md,
dimensionless, symmetric) when the result carries them: their diagonal as scale-factor
errors in ppm (xx, yy, zz), their off-diagonal entries as axis misalignments in urad
(xy, xz, yz: M_ij read as an angle, 1e-6 = 1 urad; the two axes' non-orthogonality is
2 M_ij).
"""
from __future__ import annotations

import math

import numpy as np

from ..core import columns as C

#: (attribute, observable key, label, unit) of every unknown a result may carry
UNKNOWNS = (
    (C.RESULT_BIAS_ACC, C.OBSERVABLE_BIAS_ACC, "accelerometer", "m/s^2"),
    (C.RESULT_BIAS_GYRO, C.OBSERVABLE_BIAS_GYRO, "gyro", "rad/s"),
    (C.RESULT_MISALIGNMENT, C.OBSERVABLE_MISALIGNMENT, "misalignment", "rad"),
    (C.RESULT_LEVER_ARM, C.OBSERVABLE_LEVER_ARM, "lever arm", "m"),
    (C.RESULT_TIME_OFFSET, C.OBSERVABLE_TIME_OFFSET, "time offset", "s"),
)
#: (attribute, observable key, label) of the axis matrices; their rows: (label suffix,
#: SYM_ORDER entries as (row, column), display factor, unit text)
MATRICES = (
    (C.RESULT_AXIS_MATRIX_ACC, C.OBSERVABLE_AXIS_MATRIX_ACC, "M_a"),
    (C.RESULT_AXIS_MATRIX_GYRO, C.OBSERVABLE_AXIS_MATRIX_GYRO, "M_g"),
)
MATRIX_ROWS = (
    ("diagonal", ((0, 0), (1, 1), (2, 2)), 1e6, "ppm (scale factors xx yy zz)"),
    ("off-diag", ((0, 1), (0, 2), (1, 2)), 1e6, "urad (axis misalignments xy xz yz)"),
)
#: width of one value column
WIDTH = 14
UNOBSERVABLE = "unobservable"


def _cells(values, flags, fmt: str) -> str:
    out = []
    for v, ok in zip(values, flags):
        if not ok:
            out.append(f"{UNOBSERVABLE:>{WIDTH}s}")
        elif v is None or not math.isfinite(float(v)):
            out.append(f"{'-':>{WIDTH}s}")
        else:
            out.append(f"{v:{fmt}}".rjust(WIDTH))
    return "".join(out)


def unobservable_lines(res) -> list[str]:
    """The combinations of unknowns the maneuver did not separate, one per line, from the
    result's extra (the least-squares methods' unobservable_combinations, the Kalman
    filter's unobservable_directions)."""
    extra = res.extra or {}
    lines = [str(c) for c in extra.get("unobservable_combinations") or []]
    for d in extra.get("unobservable_directions") or []:
        comp = d.get("direction", {}) if isinstance(d, dict) else {}
        ranked = sorted(comp.items(), key=lambda kv: -abs(kv[1]))
        big = [f"{v:+.2f} {k}" for k, v in ranked if abs(v) >= 0.05][:4]
        if big:
            ratio = d.get("sigma_over_prior")
            tail = f" (sigma {ratio:.2f} of its prior)" if isinstance(ratio, (int, float)) else ""
            lines.append(" ".join(big) + tail)
    return lines


def record_line(res) -> str:
    """One line on the record's segments and, per stream, its drop-outs bridged, samples
    bridged and gaps split (aligner.records.gaps.gap_counts, as in the result JSON's gap_counts),
    or "" for a record of one segment without gaps."""
    from ..records.gaps import describe_counts, gap_counts

    segments = list(getattr(res, "segments", None) or [])
    gaps = list(getattr(res, "gaps", None) or [])
    if len(segments) <= 1 and not gaps:
        return ""
    used = [s for s in segments if s.get("used")]
    span = f" ({used[0]['start_s']:.3f}-{used[-1]['end_s']:.3f} s)" if used else ""
    return f"  record: {len(segments)} segment(s), {len(used)} used{span}; {describe_counts(gap_counts(gaps))}"


#: glitches listed one per line in the table, the rest counted
GLITCH_LINES = 10


def glitch_lines(res) -> list[str]:
    """The glitches left out (aligner.records.glitches, the result's glitches): one line with
    their count, then one per burst (stream, quantity, time, samples, peak in sigma), at
    most GLITCH_LINES; [] when there is none."""
    glitches = list(getattr(res, "glitches", None) or [])
    if not glitches:
        return []
    n = sum(int(g["samples"]) for g in glitches)
    rows = [f"  glitches left out: {len(glitches)} burst(s), {n} sample(s) (bridged; the result's glitches)"]
    for g in glitches[:GLITCH_LINES]:
        rows.append(f"    {g['stream']:10s} {g['quantity']:8s} at {g['start_s']:.3f} s, {g['samples']} sample(s), "
                    f"{g['peak_sigma']:.3g} sigma")
    if len(glitches) > GLITCH_LINES:
        rows.append(f"    ... and {len(glitches) - GLITCH_LINES} more")
    return rows


def format_result(res, truth: dict | None = None) -> str:
    """A few lines per unknown: estimate, sigma (and truth, error % with a truth dict as
    truth.json holds it); 'unobservable' on the axes the maneuver did not determine,
    never a number; then the unseparated combinations, the record's segments and gaps
    (record_line) and the consistency check."""
    rows = [f"method {res.method}: estimates, body axes x y z"]
    for attr, obs_key, label, unit in UNKNOWNS:
        val = getattr(res, attr, None)
        if val is None:
            continue
        sig = getattr(res, "sigma_" + attr)
        val, sig = np.atleast_1d(np.asarray(val, dtype=float)), np.atleast_1d(np.asarray(sig, dtype=float))
        flags = list(res.observable.get(obs_key, [True] * len(val)))
        rows.append(f"  {label:13s} estimate " + _cells(val, flags, "+.6e") + f"  {unit}")
        rows.append(f"  {'':13s} sigma    " + _cells(sig, [True] * len(sig), ".6e"))
        # a wandering bias's truth: its value at the end of the record (what the estimate is)
        t_attr = attr.replace("_mps2", "_end_mps2").replace("_radps", "_end_radps") if attr.startswith("bias_") else attr
        t_attr = t_attr if truth is not None and truth.get(t_attr) is not None else attr
        if truth is not None and t_attr in truth and truth[t_attr] is not None:
            tv = np.atleast_1d(np.asarray(truth[t_attr], dtype=float))
            rows.append(f"  {'':13s} truth    " + _cells(tv, [True] * len(tv), "+.6e"))
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = 100 * (val - tv) / np.where(tv != 0, np.abs(tv), np.nan)
            rows.append(f"  {'':13s} error %  " + _cells(rel, flags, "+.4f"))
    rows += _matrix_rows(res, truth)
    rows += flexure_rows(res)
    combos = unobservable_lines(res)
    if combos:
        rows.append("  not separated by this maneuver:")
        rows += [f"    {c}" for c in combos]
    line = record_line(res)
    if line:
        rows.append(line)
    rows += glitch_lines(res)
    c = res.consistency or {}
    if c:
        rows.append(f"  consistency: {'consistent' if c.get('consistent') else 'NOT consistent'} "
                    f"({c.get('kind')} = {c.get('statistic', float('nan')):.3g}, 95 % band "
                    f"[{c['band'][0]:.3g}, {c['band'][1]:.3g}])")
    return "\n".join(rows)


def flexure_rows(res) -> list[str]:
    """The flexure model's rows when the result has one (extra["flexure"]: its frequency,
    damping and sigma per axis; the Kalman filter's angle at the end with its sigma)."""
    fl = (getattr(res, "extra", None) or {}).get("flexure")
    if not fl:
        return []
    ones = [True] * 3
    rows = [f"  {'flexure':13s} freq     " + _cells(np.asarray(fl["freq_hz"], float) * np.ones(3), ones, ".6e") + "  Hz",
            f"  {'':13s} damping  " + _cells(np.asarray(fl["damping"], float) * np.ones(3), ones, ".6e"),
            f"  {'':13s} sigma    " + _cells(np.asarray(fl["sigma_rad"], float) * np.ones(3), ones, ".6e")
            + "  rad (the model's)"]
    if fl.get("angle_rad") is not None:
        rows.append(f"  {'':13s} angle    " + _cells(np.asarray(fl["angle_rad"], float), ones, "+.6e")
                    + "  rad (at the end)")
        rows.append(f"  {'':13s} sigma    " + _cells(np.asarray(fl["sigma_angle_rad"], float), ones, ".6e"))
    return rows


def _matrix_rows(res, truth: dict | None) -> list[str]:
    """The rows of the axis matrices the result carries (MATRIX_ROWS: diagonal in ppm,
    off-diagonal in urad), with sigma beside each and 'unobservable' for a null entry."""
    rows = []
    for attr, obs_key, name in MATRICES:
        val = getattr(res, attr, None)
        if val is None:
            continue
        val = np.asarray(val, dtype=float).reshape(3, 3)
        sig = np.asarray(getattr(res, "sigma_" + attr), dtype=float).reshape(3, 3)
        flags = np.asarray(res.observable.get(obs_key, np.isfinite(val)), dtype=bool).reshape(3, 3)
        tv = None
        if truth is not None and truth.get(attr) is not None:
            tv = np.asarray(truth[attr], dtype=float).reshape(3, 3)
        for part, entries, fac, unit in MATRIX_ROWS:
            ij = tuple(zip(*entries))
            ok = list(flags[ij])
            label = f"{name} {part}"
            rows.append(f"  {label:13s} estimate " + _cells(val[ij] * fac, ok, "+.6e") + f"  {unit}")
            rows.append(f"  {'':13s} sigma    " + _cells(sig[ij] * fac, [True] * 3, ".6e"))
            if tv is not None:
                rows.append(f"  {'':13s} truth    " + _cells(tv[ij] * fac, [True] * 3, "+.6e"))
    return rows
