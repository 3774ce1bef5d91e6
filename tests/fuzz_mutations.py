"""File mutations for the input fuzz suite (tests/test_fuzz_inputs.py) and its longer run
(benchmarks/inputs_fuzz.py): hypothesis strategies that damage, or harmlessly reformat,
a clean master/slave CSV pair, and (map_mutations, at the end) a clean column map.

A mutation is `Mutation(kind, benign, apply)`: apply(files) takes {"master": bytes,
"slave": bytes} and returns the mutated pair plus which file(s) a refusal may name. A
benign mutation (a byte-order mark, CRLF, a trailing comma, an unknown text column,
blanks around fields, quoted names, numbers written another way, columns reordered,
blank lines at the end) must give the clean result bit for bit; any other must be
refused with exit 2 and the file and line. A gap in time is no damage: the Python
loaders read it and aligner.records.gaps bridges or splits there (tests/test_gaps.py);
aligner_stream's own refusal of gaps is tests/test_stream_reader.py's.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from hypothesis import strategies as st

from aligner.core import columns as C
from aligner.io.csv_files import LIMITS

Files = dict  # {"master": bytes, "slave": bytes}


@dataclass(frozen=True)
class Mutation:
    kind: str
    benign: bool
    apply: Callable[[Files], tuple[Files, tuple[str, ...], frozenset | None]]
    # apply -> (mutated files, the file(s) a refusal may name, the lines it may name;
    # None: any line, as long as the Python loader and aligner_stream name the same)


def _lines(b: bytes) -> list[str]:
    return b.decode("utf-8").split("\n")[:-1]


def _join(lines: list[str], eol: str = "\n") -> bytes:
    return (eol.join(lines) + eol).encode("utf-8")


def _cells(files: Files, which: str):
    lines = _lines(files[which])
    return lines[0].split(","), [ln.split(",") for ln in lines[1:]]


def _from_cells(header, rows) -> bytes:
    return _join([",".join(header)] + [",".join(r) for r in rows])


def _known(which: str) -> tuple[str, ...]:
    return C.MASTER_NAV if which == "master" else C.IMU


# --- benign -------------------------------------------------------------------------------------
def _benign(draw) -> Mutation:
    which = draw(st.sampled_from(("master", "slave")))
    kind = draw(st.sampled_from(("bom", "crlf", "trailing_comma", "unknown_column", "blanks", "quoted_header",
                                 "number_format", "reorder", "blank_tail", "no_final_newline")))
    seed = draw(st.integers(0, 2**31 - 1))
    fmt = draw(st.sampled_from(("%.17e", "%+.17g", "%.17E", "%.25g")))
    col_name = draw(st.sampled_from(("status", "comment", "gps_fix_type", "operator_note")))
    filler = draw(st.sampled_from(("OK", "", "n/a", "1e999", "0x10", " text with spaces ")))
    blank = draw(st.sampled_from((" ", "\t", "  \t ")))

    def apply(files: Files):
        out = dict(files)
        b = files[which]
        if kind == "bom":
            out[which] = b"\xef\xbb\xbf" + b
        elif kind == "crlf":
            out[which] = b.replace(b"\n", b"\r\n")
        elif kind == "trailing_comma":
            out[which] = _join([ln + "," for ln in _lines(b)])
        elif kind == "blank_tail":
            out[which] = b + b"\n \n\n"
        elif kind == "no_final_newline":
            out[which] = b[:-1]
        else:
            header, rows = _cells(files, which)
            if kind == "unknown_column":
                j = seed % (len(header) + 1)
                header = header[:j] + [col_name] + header[j:]
                rows = [r[:j] + [filler] + r[j:] for r in rows]
            elif kind == "blanks":
                header = [blank + h + blank for h in header]
                rows = [[blank + x + blank for x in r] for r in rows]
            elif kind == "quoted_header":
                header = [f'"{h}"' for h in header]
            elif kind == "number_format":
                rows = [[fmt % float(x) for x in r] for r in rows]
            elif kind == "reorder":
                order = list(range(len(header)))
                rot = 1 + seed % (len(header) - 1)
                order = order[rot:] + order[:rot]
                header = [header[j] for j in order]
                rows = [[r[j] for j in order] for r in rows]
            out[which] = _from_cells(header, rows)
        return out, (which,), None

    return Mutation(f"{kind}:{which}", True, apply)


def _one(line: int) -> frozenset:
    return frozenset((line,))


# --- damaging -----------------------------------------------------------------------------------
def _damaging(draw) -> Mutation:
    which = draw(st.sampled_from(("master", "slave")))
    kind = draw(st.sampled_from(("junk", "nonfinite", "empty_field", "hex", "separator", "extra_field",
                                 "missing_field", "blank_line", "comment", "duplicate", "missing_column",
                                 "time_back", "out_of_range", "semicolon", "tab", "nul", "bad_utf8",
                                 "empty_header_field")))
    row_frac = draw(st.floats(0.05, 0.95))
    col_pick = draw(st.integers(0, 10**6))
    junk = draw(st.sampled_from(("abc", "1.2.3", "1,5", "--1", "1e", "e5", "0x1p3", "1_000", "nan(1)", "TRUE")))
    nonfinite = draw(st.sampled_from(("nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e999")))

    def apply(files: Files):
        out = dict(files)
        header, rows = _cells(files, which)
        n = len(rows)
        r = min(n - 2, max(1, int(row_frac * n)))  # an interior data row (0-based)
        known = [h for h in header if h in _known(which)]
        col = header.index(known[col_pick % len(known)])
        line = r + 2  # the file line of data row r (header = line 1)
        paths = (which,)
        if kind in ("junk", "nonfinite", "empty_field", "hex"):
            rows[r][col] = {"junk": junk, "nonfinite": nonfinite, "empty_field": "", "hex": "0x1.8p1"}[kind]
        elif kind == "separator":
            rows[r][col] = rows[r][col] + ";" + rows[r][col]
        elif kind == "extra_field":
            rows[r].append("0")
        elif kind == "missing_field":
            del rows[r][col]
        elif kind == "blank_line":
            rows.insert(r, [" "])
        elif kind == "comment":
            rows.insert(r, ["# paused here"])
        elif kind == "duplicate":
            header.append(header[col])
            for row in rows:
                row.append(row[col])
            line = 1
        elif kind == "missing_column":
            header[col] = header[col] + "_x"  # no longer a known name
            line = 1
        elif kind == "empty_header_field":
            header[col] = ""
            # line 1, or line 2 when it is the last field: 'a,b,' ends in a trailing comma,
            # so the data lines hold one field too many (Python counts fields before it
            # looks for columns; aligner_stream finds the missing column first)
            out[which] = _from_cells(header, rows)
            return out, paths, frozenset((1, 2))
        elif kind == "time_back":
            t = header.index(C.TIME)
            rows[r][t], rows[r + 1][t] = rows[r + 1][t], rows[r][t]
            # the row whose time is not after its predecessor's; aligner_stream, which reads
            # both files row by row, sees the two files' times differ one row before, and
            # names either file
            out[which] = _from_cells(header, rows)
            return out, ("master", "slave"), frozenset((r + 2, r + 3))
        elif kind == "out_of_range":
            bounded = [h for h in known if h in LIMITS]
            col = header.index(bounded[col_pick % len(bounded)])
            rows[r][col] = "1e7"
        elif kind == "semicolon":
            out[which] = _join([ln.replace(",", ";") for ln in _lines(files[which])])
            return out, paths, _one(1)
        elif kind == "tab":
            out[which] = _join([ln.replace(",", "\t") for ln in _lines(files[which])])
            return out, paths, _one(1)
        elif kind == "nul":
            lines = _lines(files[which])
            lines[r + 1] = lines[r + 1][:3] + "\0" + lines[r + 1][3:]
            out[which] = _join(lines)
            return out, paths, _one(line)
        elif kind == "bad_utf8":
            lines = _lines(files[which])
            head = _join(lines[:r + 1])
            out[which] = head + lines[r + 1].encode() + b"\xff\xfe" + b"\n" + _join(lines[r + 2:])
            return out, paths, _one(line)
        out[which] = _from_cells(header, rows)
        return out, paths, None if line is None else _one(line)

    return Mutation(f"{kind}:{which}", False, apply)


@st.composite
def mutations(draw, benign: bool | None = None) -> Mutation:
    """A Mutation; benign=True/False forces the class, None draws it."""
    if benign is None:
        benign = draw(st.booleans())
    return _benign(draw) if benign else _damaging(draw)


# --- column maps ----------------------------------------------------------------------------------
#: a clean column map, as nested dicts: {section: {table: {key: value or {key: value}}}}
CLEAN_MAP: dict = {
    "slave": {
        "samples": "instant",
        "time": {"column": "t", "unit": "s"},
        "accel": {"columns": {"x": "ax", "y": "ay", "z": "az"}, "unit": "m/s^2", "axes": {"x": "-y", "y": "x", "z": "z"}},
        "gyro": {"columns": {"x": "gx", "y": "gy", "z": "gz"}, "unit": "rad/s", "axes": {"x": "-y", "y": "x", "z": "z"}},
    },
    "master": {
        "time": {"column": "t", "unit": "s", "origin": "epoch", "zero": 0},
        "attitude": {"columns": {"roll": "r", "pitch": "p", "yaw": "y"}, "unit": "rad"},
        "velocity": {"columns": {"north": "vn", "east": "ve", "down": "vd"}, "unit": "m/s"},
        "position": {"columns": {"lat": "lat", "lon": "lon", "h": "h"}, "angle_unit": "rad", "height_unit": "m"},
    },
}


def _toml_value(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float) and v != v:
        return "nan"
    if isinstance(v, float) and v in (float("inf"), float("-inf")):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def map_text(m: dict, comments: bool = False, pad: str = " ") -> str:
    """The TOML text of a map of CLEAN_MAP's shape (inline tables, one line each)."""
    out = []
    for section, tables in m.items():
        out += (["# the " + section + " file"] if comments else []) + [f"[{section}]"]
        for key, v in tables.items():
            out.append(f"{key}{pad}={pad}{_toml_value(v)}" + ("   # " + key if comments else ""))
        out.append("")
    return "\n".join(out) + "\n"


def _paths(m: dict, depth: int) -> list[tuple]:
    """Every key path of the given depth (1: section, 2: table, 3: a key of a table, 4:
    a key of columns / axes)."""
    found: list[tuple] = []

    def walk(d, path):
        for k, v in d.items():
            if len(path) + 1 == depth:
                found.append((*path, k))
            elif isinstance(v, dict):
                walk(v, (*path, k))
    walk(m, ())
    return found


def _get(m, path):
    for k in path:
        m = m[k]
    return m


#: what a misspelling of a key may not be: a key the same table accepts
_VALID_KEYS = {"column", "unit", "origin", "zero", "columns", "axes", "angle_unit", "height_unit", "samples",
               "time", "accel", "gyro", "attitude", "velocity", "position", "master", "slave",
               "x", "y", "z", "roll", "pitch", "yaw", "north", "east", "down", "up", "lat", "lon", "h"}


@st.composite
def map_mutations(draw, benign: bool | None = None):
    """(kind, benign, TOML text) of CLEAN_MAP mutated: benign ones (comments, spacing) load
    as the clean map; damaging ones (a misspelt or unknown key at any depth, an axis that is
    none, a mirror, one column for two quantities, an unknown unit, a time zero that is no
    finite number, a value of the wrong kind, a required key missing) are refused."""
    import copy

    if benign is None:
        benign = draw(st.booleans())
    m = copy.deepcopy(CLEAN_MAP)
    if benign:
        kind = draw(st.sampled_from(("comments", "spacing")))
        return kind, True, map_text(m, comments=kind == "comments", pad="   " if kind == "spacing" else " ")
    kind = draw(st.sampled_from(("misspelt", "unknown_key", "bad_axis", "mirror", "same_column", "bad_unit",
                                 "bad_zero", "wrong_kind", "missing")))
    if kind == "misspelt":
        depth = draw(st.integers(1, 4))
        path = draw(st.sampled_from(_paths(m, depth)))
        key = path[-1]
        how = draw(st.sampled_from(("drop", "double", "swap", "case")))
        i = draw(st.integers(0, len(key) - 1))
        new = {"drop": key[:i] + key[i + 1:], "double": key[:i] + key[i] + key[i:],
               "swap": key[:i] + key[i + 1:i + 2] + key[i:i + 1] + key[i + 2:], "case": key.upper()}[how]
        if new in _VALID_KEYS or new == key or not new:
            new = key + "_x"
        parent = _get(m, path[:-1])
        parent[new] = parent.pop(key)
    elif kind == "unknown_key":
        path = draw(st.sampled_from([p for p in _paths(m, 2) + _paths(m, 1) if isinstance(_get(m, p), dict)]))
        name = draw(st.sampled_from(("scale", "offset", "sign", "units", "bias", "frame")))
        _get(m, path)[name] = draw(st.sampled_from((2, "x", 1.5)))
    elif kind == "bad_axis":
        sec = draw(st.sampled_from(("accel", "gyro")))
        ax = draw(st.sampled_from(("x", "y", "z")))
        m["slave"][sec]["axes"][ax] = draw(st.sampled_from(("+-y", "xx", "w", "", "-", "x y", "--x", "1")))
    elif kind == "mirror":
        sec = draw(st.sampled_from(("accel", "gyro")))
        ax = draw(st.sampled_from(("x", "y", "z")))
        a = m["slave"][sec]["axes"]
        a[ax] = a[ax][1:] if a[ax].startswith("-") else "-" + a[ax]
    elif kind == "same_column":
        path = draw(st.sampled_from([p for p in _paths(m, 3) if p[2] == "columns"]))
        cols = _get(m, path)
        a, b = draw(st.permutations(list(cols)))[:2]
        cols[b] = cols[a]
    elif kind == "bad_unit":
        path = draw(st.sampled_from([p for p in _paths(m, 3) if p[2].endswith("unit")]))
        _get(m, path[:-1])[path[-1]] = draw(st.sampled_from(("furlong", "", "m/s/s/s", "rad/min", "degrees/sec/s")))
    elif kind == "bad_zero":
        m["master"]["time"]["zero"] = draw(st.sampled_from((float("inf"), float("-inf"), float("nan"), "0", True)))
    elif kind == "wrong_kind":
        path = draw(st.sampled_from([p for p in _paths(m, 3) + _paths(m, 4) + _paths(m, 2)
                                     if p[-1] != "zero"]))      # zero = 5 is a zero
        _get(m, path[:-1])[path[-1]] = draw(st.sampled_from((5, [1, 2], {"a": 1}, True)))
    elif kind == "missing":
        path = draw(st.sampled_from([p for p in _paths(m, 2) if p[1] != "samples"]
                                    + [p for p in _paths(m, 3) if p[2] in ("columns", "column")]))
        del _get(m, path[:-1])[path[-1]]
    return kind, False, map_text(m)
