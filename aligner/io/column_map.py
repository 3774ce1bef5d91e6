"""Any CSV through a column map (TOML): names, units, time origin and axes of each file.

A column map says, for the master file and the slave file, which column holds what, in
which unit (aligner.core.units), how time is counted and how the file's sensor axes map to
aligner's (x forward, y right, z down). Example (docs/formats.md has the full reference):

    [slave]
    samples = "mean-prev"                    # optional, what an IMU sample means
    time  = { column = "time_ms", unit = "ms", origin = "epoch" }
    accel = { columns = { x = "ax", y = "ay", z = "az" }, unit = "mg", axes = { x = "-y", y = "x", z = "z" } }
    gyro  = { columns = { x = "gx", y = "gy", z = "gz" }, unit = "deg/h", axes = { x = "-y", y = "x", z = "z" } }

    [master]
    time     = { column = "time_ms", unit = "ms", origin = "epoch" }
    attitude = { columns = { roll = "roll", pitch = "pitch", yaw = "heading" }, unit = "deg" }
    velocity = { columns = { north = "vn", east = "ve", down = "vd" }, unit = "knots" }
    position = { columns = { lat = "lat", lon = "lon", h = "alt" }, angle_unit = "deg", height_unit = "ft" }

Axes: `x = "-y"` means aligner's x is minus the file's y (the column named under
columns.y). Velocity columns are north/east/down, or east/north/up (ENU: down = -up).
Attitude is ZYX Euler of the body (x forward, y right, z down) in NED, as everywhere in
aligner. Time: origin "relative" takes t_s = value * unit; origin "epoch" (a count
since 1970-01-01 UTC, or any fixed origin far from the record) takes t_s = (value -
zero) * unit, where zero is the map's `zero` (same unit as the column) or else the
master file's first time value, so that both files keep one origin. The time text is
split exactly into a whole count and a fraction (aligner.io.timestamps.split_seconds) before any
float arithmetic, so a large count with decimals (1700000000123.456 ms) loses nothing:
time_origin_s is the zero's whole second (computed in decimal), t_s the time after it.
A zero that is a whole second (integer counts of ms since 1970 at a whole second) gives
exactly t_s = (value - zero) * unit. A "relative" time of absolute size (at least
aligner.io.timestamps.ABSOLUTE_TIME_S seconds, e.g. Unix seconds) is read the same way, its first
stamp as the zero.

The mapped arrays then go through aligner.io.csv_files.load_master / load_imu, which check
them; an error names the CSV file, the file's own column name and its line.
"""
from __future__ import annotations

import csv
import dataclasses
import decimal
import io
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData
from ..core.errors import InputError, did_you_mean
from ..core.units import factor
from .csv_files import DEGREE_HINT, load_imu, load_master
from .timestamps import ABSOLUTE_TIME_S, split_seconds

ORIGINS = ("relative", "epoch")
_AXES = ("x", "y", "z")
_ATTITUDE = dict(zip(("roll", "pitch", "yaw"), C.MASTER_ATTITUDE))


def load_map(path) -> dict:
    """Parse and check a column map TOML file; InputError naming the file and key."""
    p = str(path)
    try:
        m = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(p, None, None, f"not valid TOML: {exc}", kind="key") from None
    except UnicodeDecodeError as exc:
        raise InputError(p, None, None, f"not a text file (UTF-8): byte {exc.object[exc.start]:#04x} at "
                         f"offset {exc.start} cannot be decoded", kind="key") from None
    for section in m:
        if section not in ("master", "slave"):
            raise InputError(p, section, None, f"unknown section{did_you_mean(section, ('master', 'slave'))}; a "
                             "column map has [master] and [slave]", kind="key")
    for kind in ("master", "slave"):
        if kind in m:
            _check_section(p, kind, m[kind])
    return m


#: the keys each table of a section may hold (a misspelt or unknown key is refused, not
#: ignored: `heightunit` left out would read feet as metres)
TABLE_KEYS = {
    "time": ("column", "unit", "origin", "zero"),
    "accel": ("columns", "unit", "axes"),
    "gyro": ("columns", "unit", "axes"),
    "attitude": ("columns", "unit"),
    "velocity": ("columns", "unit"),
    "position": ("columns", "angle_unit", "height_unit"),
}


def _known_keys(p: str, key: str, table, known) -> None:
    """InputError naming `key`.k for a key k of `table` not among `known` (near names offered),
    or for a `table` that is no table."""
    if not isinstance(table, dict):
        raise InputError(p, key, None, f"must be a table {{ {', '.join(f'{k} = ...' for k in known)} }}, got "
                         f"{table!r}", kind="key")
    for k in table:
        if k not in known:
            raise InputError(p, f"{key}.{k}", None, f"unknown key{did_you_mean(k, known)}; the keys of {key}: "
                             f"{', '.join(known)}", kind="key")


def _zero(p: str, key: str, z) -> None:
    """A time zero must be a finite number (an integer count, or a float)."""
    if isinstance(z, bool) or not isinstance(z, (int, float)) or not math.isfinite(z):
        raise InputError(p, key, None, f"must be a finite number in the column's unit, got {z!r}", kind="key")


def _check_section(p: str, kind: str, sec: dict) -> None:
    need = ("time", "accel", "gyro") if kind == "slave" else ("time", "attitude", "velocity", "position")
    known = set(need) | {"samples", "accel", "gyro"}
    if not isinstance(sec, dict):
        raise InputError(p, kind, None, f"must be a section [{kind}], got {sec!r}", kind="key")
    for key in sec:
        if key not in known:
            raise InputError(p, f"{kind}.{key}", None, f"unknown key{did_you_mean(key, known)}; the keys of "
                             f"[{kind}]: {', '.join(sorted(known))}", kind="key")
    for key in need:
        if key not in sec:
            raise InputError(p, f"{kind}.{key}", None, "required key is missing", kind="key")
    if "samples" in sec and (not isinstance(sec["samples"], str) or sec["samples"] not in C.IMU_SAMPLES):
        raise InputError(p, f"{kind}.samples", None, f"must be one of {', '.join(C.IMU_SAMPLES)} (what an IMU "
                         f"sample means: docs/formats.md), got {sec['samples']!r}", kind="key")
    for key, table in sec.items():
        if key in TABLE_KEYS:
            _known_keys(p, f"{kind}.{key}", table, TABLE_KEYS[key])
    t = sec["time"]
    if "column" not in t:
        raise InputError(p, f"{kind}.time.column", None, "required key is missing", kind="key")
    if t.get("origin", "relative") not in ORIGINS:
        raise InputError(p, f"{kind}.time.origin", None, f"must be one of {ORIGINS}, got {t['origin']!r}", kind="key")
    if "zero" in t:
        _zero(p, f"{kind}.time.zero", t["zero"])
    _unit(p, f"{kind}.time.unit", "time", t.get("unit", "s"))
    for key, qty in (("accel", "accel"), ("gyro", "rate")):
        if key in sec:
            g = sec[key]
            _unit(p, f"{kind}.{key}.unit", qty, g.get("unit", "m/s^2" if qty == "accel" else "rad/s"))
            _columns(p, f"{kind}.{key}", g, _AXES)
            _axes(p, f"{kind}.{key}.axes", g.get("axes", {}))
    if kind == "slave" and ("accel" in sec) != ("gyro" in sec):
        raise InputError(p, "slave", None, "needs both accel and gyro", kind="key")
    if kind == "master":
        if ("accel" in sec) != ("gyro" in sec):
            raise InputError(p, "master", None, "the master IMU needs both accel and gyro, or neither", kind="key")
        _unit(p, "master.attitude.unit", "angle", sec["attitude"].get("unit", "rad"))
        _columns(p, "master.attitude", sec["attitude"], ("roll", "pitch", "yaw"))
        vel = sec["velocity"]
        _unit(p, "master.velocity.unit", "velocity", vel.get("unit", "m/s"))
        cols = vel.get("columns", {})
        if not isinstance(cols, dict) or set(cols) not in ({"north", "east", "down"}, {"east", "north", "up"}):
            got = sorted(cols) if isinstance(cols, dict) else repr(cols)
            raise InputError(p, "master.velocity.columns", None,
                             f"needs a table of north, east and down (or up) columns, got {got}", kind="key")
        pos = sec["position"]
        _unit(p, "master.position.angle_unit", "angle", pos.get("angle_unit", "rad"))
        _unit(p, "master.position.height_unit", "length", pos.get("height_unit", "m"))
        _columns(p, "master.position", pos, ("lat", "lon", "h"))
    _distinct_columns(p, kind, sec)


def _distinct_columns(p: str, kind: str, sec: dict) -> None:
    """InputError when one column of the file is named for two quantities of `kind`'s
    section (two axes from one column): each quantity has its own column."""
    seen: dict[str, str] = {}
    for key, table in sec.items():
        if not isinstance(table, dict):
            continue
        named = [("column", table["column"])] if key == "time" else list((table.get("columns") or {}).items())
        for sub, col in named:
            where = f"{kind}.{key}." + ("column" if key == "time" else f"columns.{sub}")
            if not isinstance(col, str):
                raise InputError(p, where, None, f"must be a column name (a string), got {col!r}", kind="key")
            if col in seen:
                raise InputError(p, where, None, f"column {col!r} is named by {seen[col]} too: each quantity "
                                 "needs its own column", kind="key")
            seen[col] = where


def _unit(p: str, key: str, qty: str, unit) -> float:
    try:
        return factor(qty, str(unit))
    except ValueError as exc:
        raise InputError(p, key, None, str(exc), kind="key") from None


def _columns(p: str, key: str, sec: dict, names) -> None:
    cols = sec.get("columns")
    if not isinstance(cols, dict) or set(cols) != set(names):
        raise InputError(p, f"{key}.columns", None,
                         f"needs a table with exactly {list(names)}, got {sorted(cols) if isinstance(cols, dict) else cols!r}", kind="key")


def _axes(p: str, key: str, axes: dict) -> list[tuple[str, float]]:
    """[(file axis, sign) for aligner x, y, z]; identity where not given."""
    _known_keys(p, key, axes, _AXES)
    out = []
    for a in _AXES:
        spec = axes.get(a, a)
        m = re.fullmatch(r"\s*([+-]?)\s*([xyz])\s*", spec) if isinstance(spec, str) else None
        if m is None:
            raise InputError(p, f"{key}.{a}", None, f"{spec!r} is not an axis: use x, y, z or -x, -y, -z "
                             "(one sign at most)", kind="key")
        out.append((m.group(2), -1.0 if m.group(1) == "-" else 1.0))
    if sorted(s for s, _ in out) != list(_AXES):
        raise InputError(p, key, None, f"the axes {axes!r} do not use each of x, y, z once", kind="key")
    # the rotation from the file's axes to aligner's must be proper (det +1): a mirror
    # (one axis flipped, or two swapped without a sign) turns a right-handed sensor into a
    # left-handed one, which no mounting does; it is an axis or sign mistake
    rot = np.zeros((3, 3))
    for i, (src, sign) in enumerate(out):
        rot[i, _AXES.index(src)] = sign
    if round(float(np.linalg.det(rot))) != 1:
        raise InputError(p, key, None, f"the axes {axes!r} are a mirror (determinant -1): aligner's x, y, z "
                         "(forward, right, down) are right-handed, and so is any sensor's; one sign too many "
                         "or too few, or two axes swapped without a sign change", kind="key")
    return out


# --- reading ------------------------------------------------------------------------------
class Columns(dict):
    """{header name: float array}, with the file's text rows (`rows`, header first) for
    columns that need their text (time)."""

    rows: list

    def text(self, name: str) -> list[str]:
        j = [h.strip() for h in self.rows[0]].index(name)
        return [r[j] for r in self.rows[1:]]


def read_csv_columns(path) -> tuple[Columns, int]:
    """{header name: float array} of a CSV file (a :class:`Columns`, which keeps the text
    too) and its row count; InputError at a bad field."""
    p = str(path)
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(p, None, line - 1, f"not a text file (UTF-8): byte {raw[exc.start]:#04x} cannot be "
                         "decoded") from None
    rows = list(csv.reader(io.StringIO(text, newline="")))
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    if len(rows) < 2:
        raise InputError(p, None, 0, "needs a header line and at least one data line")
    names = [h.strip() for h in rows[0]]
    out = np.empty((len(rows) - 1, len(names)))
    for i, row in enumerate(rows[1:]):
        if len(row) != len(names):
            raise InputError(p, None, i + 1, f"{len(row)} fields, but the header names {len(names)} columns")
        for j, s in enumerate(row):
            try:
                out[i, j] = float(s)
            except ValueError:
                raise InputError(p, names[j], i + 1, f"{s.strip()!r} is not a number") from None
    table = Columns({n: out[:, j] for j, n in enumerate(names)})
    table.rows = rows
    return table, out.shape[0]


def _col(p: str, table: dict, name: str, key: str) -> np.ndarray:
    if name not in table:
        raise InputError(p, name, 0, f"column named by the map's {key} is not in the header"
                         f"{did_you_mean(name, table)}: {sorted(table)}")
    return table[name]


def _vector(p, table, spec, qty, key, rename) -> list[np.ndarray]:
    fac = factor(qty, spec.get("unit", "m/s^2" if qty == "accel" else "rad/s"))
    cols = spec["columns"]
    out = []
    for (src, sign), target in zip(_axes(p, f"{key}.axes", spec.get("axes", {})), rename):
        out.append(sign * fac * _col(p, table, cols[src], f"{key}.columns.{src}"))
        rename[target] = cols[src]
    return out


def time_zero(map_, master_csv) -> float | None:
    """The epoch origin both files share (map units), or None for relative time."""
    z = time_zero_parts(map_, master_csv)
    return None if z is None else float(z[0]) + z[1]


def time_zero_parts(map_, master_csv) -> tuple[int, float] | None:
    """time_zero exactly: (whole count, fraction) in map units, or None."""
    t = map_["master"]["time"]
    if t.get("origin", "relative") != "epoch":
        return None
    if "zero" in t:
        return _parts(t["zero"])
    table, _ = read_csv_columns(master_csv)
    first = _col(str(master_csv), table, t["column"], "master.time.column")[0]
    if not math.isfinite(first):
        raise InputError(str(master_csv), t["column"], 1, f"time {first} is not finite: the first time of the "
                         "master file is the epoch origin of both files")
    w, f = split_seconds(table.text(t["column"])[:1])
    return int(w[0]), float(f[0])


def _parts(z) -> tuple[int, float]:
    """A zero given as a number (or (whole, fraction)) as (whole, fraction)."""
    if isinstance(z, tuple):
        return int(z[0]), float(z[1])
    if isinstance(z, int):
        return z, 0.0
    w = math.floor(float(z))
    return int(w), float(z) - w


def _time(p, table, spec, key, zero) -> tuple[np.ndarray, float]:
    """(t_s, time_origin_s) of the time column (module docstring)."""
    raw = _col(p, table, spec["column"], f"{key}.time.column")
    fac = factor("time", spec.get("unit", "s"))
    epoch = spec.get("origin", "relative") == "epoch"
    if not np.all(np.isfinite(raw)) or not (epoch or (raw.size and abs(raw[0]) * fac >= ABSOLUTE_TIME_S)):
        return raw * fac, 0.0                  # (a value that is not finite: the loader names it)
    w, f = split_seconds(table.text(spec["column"]))
    if epoch:
        zw, zf = _parts(spec["zero"]) if "zero" in spec else (
            _parts(zero) if zero is not None else (int(w[0]), float(f[0])))
    else:
        zw, zf = int(w[0]), 0.0
    # the zero in seconds, split exactly: the unit factor as the decimal it stands for
    zero_s = decimal.Decimal(zw) * decimal.Decimal(repr(fac))
    origin = math.floor(zero_s)
    rem = float(zero_s - origin) + zf * fac
    t = ((w - zw).astype(float) + (f - zf)) * fac
    if rem:
        t = t + rem
    return t, float(origin)


def _remapped(exc: InputError, rename: dict) -> InputError:
    """The same error, naming the file's own columns instead of aligner's (in the detail
    too: "largest on 'fz_mps2'" becomes "largest on 'acc3'")."""
    col = rename.get(exc.column, exc.column)
    detail = exc.detail
    head, hint, _ = detail.partition(DEGREE_HINT)
    if hint:                         # a map declares its units; it does not name them
        detail = head + "if it is in degrees, declare it in the column map (unit = \"deg/s\" or \"deg\")"
    for ours, theirs in rename.items():
        detail = detail.replace(repr(ours), repr(theirs))
    return InputError(exc.path, col, exc.row, detail, other_path=exc.other_path, other_row=exc.other_row,
                      kind=exc.kind)


def _names(rename: dict) -> dict:
    """rename as aligner.core.data.ImuData.names: {aligner column: ("column", the file's)}."""
    return {ours: ("column", theirs) for ours, theirs in rename.items()}


def _imu_columns(p: str, table, sec: dict, where: str, cols: dict, rename: dict) -> None:
    """The accelerometer and gyro columns of section `where` ("slave" or "master") into
    cols (aligner's names, SI), and each one's name in the user's file into rename."""
    accel = {c: None for c in C.IMU_ACCEL}
    gyro = {c: None for c in C.IMU_GYRO}
    cols.update(zip(C.IMU_ACCEL, _vector(p, table, sec["accel"], "accel", f"{where}.accel", accel)))
    cols.update(zip(C.IMU_GYRO, _vector(p, table, sec["gyro"], "rate", f"{where}.gyro", gyro)))
    rename.update(accel)
    rename.update(gyro)


def read_slave(csv_path, map_, *, zero=None, samples: str | None = None) -> ImuData:
    """The slave IMU from a CSV through map_["slave"] (see the module docstring). zero:
    the epoch origin in the map's time units, a number or (whole, fraction) as
    time_zero_parts gives it; None: the map's `zero` or the file's first time."""
    p = str(csv_path)
    sec = map_["slave"]
    table, _ = read_csv_columns(csv_path)
    rename = {C.TIME: sec["time"]["column"]}
    t_s, origin = _time(p, table, sec["time"], "slave", zero)
    cols = {C.TIME: t_s}
    _imu_columns(p, table, sec, "slave", cols, rename)
    try:
        imu = load_imu(cols, samples or sec.get("samples", C.INSTANT), path_hint=p)
    except InputError as exc:
        raise _remapped(exc, rename) from None
    imu = dataclasses.replace(imu, names=_names(rename))
    return dataclasses.replace(imu, time_origin_s=origin + imu.time_origin_s) if origin else imu


def read_master(csv_path, map_, *, zero=None, imu_samples: str | None = None) -> MasterData:
    """The master from a CSV through map_["master"] (see the module docstring); zero as
    in read_slave."""
    p = str(csv_path)
    sec = map_["master"]
    table, _ = read_csv_columns(csv_path)
    rename = {C.TIME: sec["time"]["column"]}
    t_s, origin = _time(p, table, sec["time"], "master", zero)
    cols = {C.TIME: t_s}
    att = sec["attitude"]
    fa = factor("angle", att.get("unit", "rad"))
    for name, target in _ATTITUDE.items():
        cols[target] = fa * _col(p, table, att["columns"][name], f"master.attitude.columns.{name}")
        rename[target] = att["columns"][name]
    vel = sec["velocity"]
    fv = factor("velocity", vel.get("unit", "m/s"))
    vc = vel["columns"]
    for name, target in zip(("north", "east"), C.MASTER_VELOCITY[:2]):
        cols[target] = fv * _col(p, table, vc[name], f"master.velocity.columns.{name}")
        rename[target] = vc[name]
    down = "down" if "down" in vc else "up"
    cols[C.MASTER_VELOCITY[2]] = (fv if down == "down" else -fv) * _col(p, table, vc[down],
                                                                        f"master.velocity.columns.{down}")
    rename[C.MASTER_VELOCITY[2]] = vc[down]
    pos = sec["position"]
    fang = factor("angle", pos.get("angle_unit", "rad"))
    fh = factor("length", pos.get("height_unit", "m"))
    for name, target, fac in zip(("lat", "lon", "h"), C.MASTER_POSITION, (fang, fang, fh)):
        cols[target] = fac * _col(p, table, pos["columns"][name], f"master.position.columns.{name}")
        rename[target] = pos["columns"][name]
    nav_names = _names(rename)
    if "accel" in sec:
        _imu_columns(p, table, sec, "master", cols, rename)
    try:
        master = load_master(cols, path_hint=p, imu_samples=imu_samples or sec.get("samples", C.INSTANT))
    except InputError as exc:
        raise _remapped(exc, rename) from None
    imu_names = {c: n for c, n in _names(rename).items() if c in C.IMU}
    master = dataclasses.replace(master, names=nav_names, imu=None if master.imu is None else
                                 dataclasses.replace(master.imu, names=imu_names))
    if not origin:
        return master
    origin += master.time_origin_s
    imu = None if master.imu is None else dataclasses.replace(master.imu, time_origin_s=origin)
    return dataclasses.replace(master, imu=imu, time_origin_s=origin)


def read_pair(master_csv, slave_csv, map_path, *, imu_samples: str | None = None) -> tuple[MasterData, ImuData]:
    """Master and slave through one column map file; both share the map's time origin."""
    m = load_map(map_path)
    for kind in ("master", "slave"):
        if kind not in m:
            raise InputError(str(map_path), kind, None, f"the column map has no [{kind}] section", kind="key")
    zero = time_zero_parts(m, master_csv)
    return (read_master(master_csv, m, zero=zero, imu_samples=imu_samples),
            read_slave(slave_csv, m, zero=zero, samples=imu_samples))
