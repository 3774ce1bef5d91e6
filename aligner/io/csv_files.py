"""Reading and checking the master, slave and series CSV files (and dicts of arrays).

File formats are docs/formulation.md section 7; column names and units come from
aligner.core.columns. Every reader validates before anything is computed and raises
aligner.core.errors.InputError naming the file, the column and the line (header = line 1;
for a dict of arrays, the row) of the first problem found:

- a required column missing, or a header name that is not a known column but is close
  to one (a misspelling: the closest valid name is suggested, difflib ratio >= 0.75);
  both the radian and the degree variant of one quantity; half of an optional group
  (the master IMU needs all six of fx..wz or none). Header names far from every known
  column are ignored (a file may carry extra columns such as a status word).
- a value that is not a number (plain decimal: no hex, no digit separators), NaN or
  infinite; a line with the wrong number of fields; a blank line inside the data.
- a file layout aligner does not read, with a hint: a header of one field holding
  semicolons or tabs (another delimiter), a `#` comment line, an empty header field,
  a column name given twice. A trailing comma at the end of the lines is no column and
  is accepted. Only the columns a reader uses are converted to numbers: any other
  column (text, empty fields) is ignored.
- time not strictly increasing (a repeated stamp, or time going back). Gaps and
  drop-outs are no error: aligner.records.gaps bridges or splits at them before an estimator
  runs, and reports them.
- a value out of the physically possible range for its unit (aligner.core.validate.LIMITS): this catches
  degrees written in a `_rad` column, deg/s in a `_radps` column, mg in a `_mps2`.
- fewer than two records (`require_duration` enforces the estimators' own needs).

Evidence across columns and files (a time unit, gravity, rates against attitude) is
aligner.records.plausibility's, which aligner.estimate runs after reading.

Time: t_s is kept relative to a whole-second `time_origin_s` (the containers' field).
Stamps below aligner.io.timestamps.ABSOLUTE_TIME_S (e.g. a record counted from 0) are read as they are, origin
0. Larger ones (Unix or GPS seconds, 1.7e9) would lose their microseconds in one float64
(its spacing at 1.7e9 is 2.4e-7 s), so the text of a CSV time field is split into whole
seconds (int64, exact) and fraction: time_origin_s = the first stamp's whole second and
t_s = (whole - origin) + fraction, exact to the float64 spacing of the relative time
(1e-15 s over an hour). The writers (aligner.io.csv_writers) put the origin back the same
way (aligner.io.timestamps.format_times: the whole seconds, then the fraction's shortest
decimal), so a file round-trips bit for bit (aligner.io.timestamps.split_seconds). A dict of arrays
holds float64 already: large stamps get the same origin, t_s = t - origin (exact), but
what float64 lost on the way in stays lost.

Angles: `_deg` / `_degps` columns (aligner.core.columns.DEGREE_VARIANTS) are converted to
radians on reading; the containers always hold SI units.
"""
from __future__ import annotations

import difflib
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InputError, where

# the physical range of each column (SI) is the one validation layer's, which every reader and
# the online API share; LIMITS and DEGREE_HINT are re-exported for the readers built on this one
from ..core.validate import DEGREE_HINT, LIMITS, out_of_range, range_detail  # noqa: F401
from . import csv_floats
from .timestamps import ABSOLUTE_TIME_S, split_seconds, stamp_text

#: a header name at least this similar (difflib ratio) to a valid name absent from the
#: header is taken for a misspelling of it: 'ptich_rad' ~ 'pitch_rad' is 0.89,
#: 'pitch_rad' ~ 'yaw_rad' only 0.62.
_MISSPELT_RATIO = 0.75


_DEG_TO_RAD = {deg: rad for rad, deg in C.DEGREE_VARIANTS.items()}


# --- reading tables -------------------------------------------------------------------------
class _Table:
    """Named columns from a CSV file or a dict, with where they came from.

    Values are converted to numbers only for the columns a reader asks for
    (`require`), so a column the reader does not use (a status word in text, an empty
    column) is ignored however it is filled. (A block whose every field is a finite number
    is parsed whole at once, parse_block, which also stands in for its field count checks;
    any other is parsed column by column as asked.)
    """

    def __init__(self, path: str, names: list[str], n: int | None, *, body: list[str] | None = None,
                 values: dict | None = None, bad: dict | None = None, row0: int = 0,
                 origin: float | None = None, text: bytes | None = None, parsed: np.ndarray | None = None):
        self.path = path
        #: the data lines joined by '\n', UTF-8 (csv_block made it for its field counts), for the fast parser
        self._text = text
        #: every column parsed already (parse_block: (nf, n), row j = column j), or None
        self._parsed = parsed
        #: the time origin to use (a block of a longer file: the file's), None = the rule of
        #: the module docstring on this table's first stamp
        self.origin = origin
        #: data rows before this table's first one (a block of a longer file, aligner.records.chunks):
        #: messages quote row0 + the row within the table
        self.row0 = int(row0)
        self.names = names  # in file order
        self.values: dict[str, np.ndarray] = dict(values or {})  # name as in the file -> (n,)
        self.n = n
        self._csv = body is not None or text is not None  # False for a dict
        self._lines = body  # CSV data lines, or None until _body() splits them from the text
        self._bad = dict(bad or {})  # name -> InputError raised when the column is required

    def _body(self) -> list[str]:
        """The CSV data lines (no line ends), split from the text when not given."""
        if self._lines is None:
            assert self._text is not None, "a CSV table holds its lines or its text"
            self._lines = self._text.decode("utf-8").split("\n")
        return self._lines

    def require(self, names) -> None:
        """Convert the columns `names` (as in the file) to float64 arrays in self.values;
        InputError at the first field that is not a number (earliest line, then the
        leftmost column)."""
        todo = [n for n in dict.fromkeys(names) if n not in self.values]
        if not todo:
            return
        if not self._csv:
            for name in todo:
                if name in self._bad:
                    raise self._bad[name]
            return
        idx_sorted = sorted(self.names.index(n) for n in todo)
        if self._parsed is not None:
            for j in idx_sorted:
                self.values[self.names[j]] = self._parsed[j]
            return
        assert self.n is not None, "a CSV table counts its lines"
        data = fast_parse(self._text, self.n, idx_sorted)
        if data is None:
            body = self._body()
            try:
                data = np.loadtxt(body, delimiter=",", comments=None, dtype=float, ndmin=2,
                                  usecols=idx_sorted)
            except ValueError:
                data = _slow_parse(self.path, self.names, body, idx_sorted, self.row0)
        for k, j in enumerate(idx_sorted):
            self.values[self.names[j]] = data[:, k]

    def time(self, name: str) -> tuple[float, np.ndarray]:
        """(time_origin_s, t_s relative to it) of the time column `name` (already
        required and finite): the module docstring's rule."""
        v = self.values[name]
        fixed = self.origin
        if fixed == 0 or (fixed is None and (not v.size or abs(float(v[0])) < ABSOLUTE_TIME_S)):
            return 0.0, v.copy()
        if not self._csv:
            origin = math.floor(float(v[0])) if fixed is None else fixed
            return float(origin), v - origin
        j = self.names.index(name)
        whole, frac = split_seconds([line.split(",")[j] for line in self._body()])
        origin = int(whole[0]) if fixed is None else int(fixed)
        return float(origin), (whole - origin).astype(float) + frac


#: key of the time origin in the checked values of a record
TIME_ORIGIN = "time_origin_s"


#: delimiters other than the comma that a one-field header may reveal, for the hint
_OTHER_DELIMITERS = ((";", "semicolon"), ("\t", "tab"), ("|", "vertical bar"))


def read_text(path, what: str = "CSV") -> str:
    """The UTF-8 text of `path` (a BOM is dropped); InputError naming the file for a
    missing file, a directory, no permission or another OS error, and for non-UTF-8."""
    p = str(path)
    raw = b""
    try:
        # bytes, not read_text: no newline translation, so a lone '\r' stays inside its
        # line (as in the C reader) and line numbers count '\n' only
        raw = Path(path).read_bytes()
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        row = raw.count(b"\n", 0, exc.start)  # the line holding the byte, as a data row
        raise not_utf8(p, row, exc.reason, exc.start, what) from None
    except OSError as exc:
        raise os_error(p, exc, what) from None


def not_utf8(p: str, row: int, reason: str, byte: int, what: str = "CSV") -> InputError:
    """The InputError of a byte that is not UTF-8 at data row `row` (0 = header)."""
    return InputError(p, None, row, f"not a UTF-8 text ({what}) file: {reason} at byte {byte}")


def nul_byte(p: str, row: int) -> InputError:
    """The InputError of a NUL byte at data row `row` (0 = header)."""
    return InputError(p, None, row, "a NUL byte: not a text (CSV) file")


def os_error(p: str, exc: OSError, what: str = "CSV") -> InputError:
    """The InputError naming file p for an OSError met opening or reading it."""
    if isinstance(exc, IsADirectoryError):
        return InputError(p, None, None, f"is a directory; expected a {what} file")
    if isinstance(exc, FileNotFoundError):
        return InputError(p, None, None, "no such file")
    if isinstance(exc, PermissionError):
        return InputError(p, None, None, "permission denied (cannot read the file)")
    return InputError(p, None, None, f"cannot read: {exc.strerror or exc}")


def read_table(path):
    """A CSV file as named float64 columns: an object with .path, .names (file order),
    .values {name: (n,) array} and .n rows; InputError (file, column, line) for
    non-UTF-8 text, blank lines, bad numbers or field counts. For readers of other
    formats' CSV files (aligner.io.qdr)."""
    return _read_csv(path)


def _read_csv(path) -> _Table:
    p = str(path)
    if os.path.isdir(p):
        raise InputError(p, None, None, "is a directory; expected a CSV file")
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise os_error(p, exc) from None
    quick = plain_csv_table(p, raw)
    if quick is not None:
        return quick
    text = _decoded(p, raw)
    nul = text.find("\0")
    if nul >= 0:
        raise nul_byte(p, text.count("\n", 0, nul))
    # lines end at '\n' (an '\r' before it is dropped); str.splitlines would also split
    # at '\v', '\f', '\x1c'.., which no CSV writer means as a line end
    lines = text.split("\n")
    if "\r" in text:
        lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise InputError(p, None, 0, "the file is empty; expected a header line of column names")
    names, trailing = csv_header(p, lines[0])
    body = lines[1:]
    if not body:
        raise InputError(p, None, 0, "no data lines after the header")
    return csv_block(p, names, trailing, body)


def _decoded(p: str, raw: bytes) -> str:
    """read_text's decoding of the bytes `raw` of file p (its messages)."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise not_utf8(p, raw.count(b"\n", 0, exc.start), exc.reason, exc.start) from None


#: the bytes str.strip() strips from an ASCII text
ASCII_SPACE = frozenset(b" \t\n\r\x0b\x0c\x1c\x1d\x1e\x1f")


def plain_csv_table(p: str, raw: bytes) -> _Table | None:
    """The table of a file's bytes `raw` straight from the bytes, when that gives what the
    line-by-line path of _read_csv gives: ASCII (so UTF-8 with no BOM), no '\r' and no NUL,
    a header line, and a last data line that is not blank (no blank lines to drop at
    the end); else None (that path then reads and judges the file)."""
    if not raw.isascii() or b"\r" in raw or b"\0" in raw:
        return None
    end = raw.find(b"\n")
    if end < 0:
        return None
    stop = len(raw) - 1 if raw.endswith(b"\n") else len(raw)   # one copy of the data lines
    if stop <= end + 1 or raw[stop - 1] in ASCII_SPACE:
        return None
    body = raw[end + 1:stop]
    names, trailing = csv_header(p, raw[:end].decode("ascii"))
    return csv_text_block(p, names, trailing, body)


def csv_header(p: str, header: str) -> tuple[list[str], bool]:
    """The column names of a CSV header line (file order) and whether the lines end in a
    trailing comma; InputError (file, line 1) for a layout aligner does not read."""
    if header.lstrip().startswith("#"):
        raise InputError(p, None, 0, "the first line starts with '#': comment lines are not read; "
                         "the first line must be the header of column names (remove the comments)")
    names = [h.strip().strip('"').strip() for h in header.split(",")]
    if len(names) == 1:
        for d, label in _OTHER_DELIMITERS:
            if d in header:
                raise InputError(p, None, 0, f"the header is one field holding {label}s: the file seems "
                                 f"to use {d!r} as its delimiter, but aligner reads comma-separated "
                                 "files (replace the delimiter by ',')")
    trailing = len(names) > 1 and names[-1] == ""  # 'a,b,c,': a trailing comma, not a column
    if trailing:
        names = names[:-1]
    for j, name in enumerate(names):
        if not name:
            raise InputError(p, None, 0, f"field {j + 1} of the header is empty: every column needs "
                             "a name")
    seen: dict[str, int] = {}
    for j, name in enumerate(names):
        if name in seen:
            raise InputError(p, name, 0, f"the column name {name!r} appears twice in the header "
                             f"(fields {seen[name] + 1} and {j + 1}); keep one")
        seen[name] = j
    return names, trailing


def csv_block(p: str, names: list[str], trailing: bool, body: list[str], row0: int = 0,
              origin: float | None = None) -> _Table:
    """A table of CSV data lines `body` (no line ends) under the header `names`
    (csv_header), the first line being data row row0 + 1 of file p: InputError (file,
    line) for a blank or comment line or a wrong field count. origin: the time origin
    (s, whole) of the file when the block is not its first, else None (module
    docstring). aligner.records.chunks reads a long file as such blocks and gives them to
    master_from_table / imu_from_table."""
    return _block(p, names, trailing, "\n".join(body).encode("utf-8"), body, row0, origin)


def newlines(text: bytes) -> int:
    """The number of '\n' in `text`: bytes.count's, by a vectorised comparison (about 4
    times faster over a block of a few MB)."""
    return int(np.count_nonzero(np.frombuffer(text, dtype=np.uint8) == 10))


def csv_text_block(p: str, names: list[str], trailing: bool, text: bytes, row0: int = 0,
                   origin: float | None = None, n: int | None = None) -> _Table:
    """csv_block of the data lines given as their UTF-8 bytes `text` joined by '\n' (no
    line end after the last; none holding a '\r'): the same table, the lines split from
    the bytes only when a message or the careful parser needs them. n: the number of
    lines, when the caller has counted them."""
    return _block(p, names, trailing, text, None, row0, origin, n)


def _block(p: str, names: list[str], trailing: bool, text: bytes, body: list[str] | None, row0: int,
           origin: float | None, n: int | None = None) -> _Table:
    """csv_block of the lines `body` joined by '\n' into the UTF-8 `text` (body None: split
    from the text if a message needs them; n, when given, their number)."""
    nf = len(names)
    if n is None:
        n = newlines(text) + 1 if body is None else len(body)
    parsed = parse_block(text, n, nf)
    if parsed is None:
        lines = text.decode("utf-8").split("\n") if body is None else body
        _check_fields(p, nf, trailing, text, lines, row0)
        body = lines
    return _Table(p, names, n, body=body, row0=row0, origin=origin, text=text, parsed=parsed)


def _check_fields(p: str, nf: int, trailing: bool, text: bytes, body: list[str], row0: int) -> None:
    """InputError at the first of the lines `body` (`text` joined) with a field count other than
    the header's nf (a trailing comma's empty field aside), a blank or a comment line."""
    counts = field_counts(text)
    for i in np.flatnonzero(counts != nf).tolist() if len(counts) == len(body) else range(len(body)):
        line = body[i]
        count = line.count(",") + 1
        if count == nf:
            continue
        if not line.strip():
            raise InputError(p, None, row0 + i + 1, "blank line inside the data")
        if line.lstrip().startswith("#"):
            raise InputError(p, None, row0 + i + 1, "a comment line ('#') inside the data: comment lines "
                             "are not read (remove it)")
        if count == nf + 1 and line.rstrip().endswith(","):
            continue  # a trailing comma: the empty last field is no value
        raise InputError(p, None, row0 + i + 1, f"{count} fields, but the header names {nf} columns"
                         + (" (and ends in a comma)" if trailing else ""))


def parse_block(text: bytes, n: int, nf: int) -> np.ndarray | None:
    """Every column of the n '\n'-separated lines `text` under a header of nf names, parsed
    at once by fast_parse ((nf, n) float64, row j = column j), when that also shows the
    lines well formed: nf >= 2 and the first line has nf fields (pyarrow refuses a line
    whose field count differs from the first's and skips blank lines, which fast_parse's
    row count check catches). None when csv_block's checks must judge the lines (or any
    case fast_parse leaves to the careful path: a column that is not all finite numbers,
    a text column, a trailing comma); the fields are parsed again column by column then."""
    if nf < 2 or text[:text.find(b"\n") if b"\n" in text else len(text)].count(b",") + 1 != nf:
        return None
    data = fast_parse(text, n, list(range(nf)))
    return None if data is None else data.T


def field_counts(text: bytes) -> np.ndarray:
    """The number of comma-separated fields of each '\\n'-separated line of the UTF-8 text
    `text` (the commas of a line plus one; no multi-byte character holds the byte of ','
    or '\\n')."""
    b = np.frombuffer(text, dtype=np.uint8)
    ends = np.append(np.flatnonzero(b == 10), len(b))
    before = np.searchsorted(np.flatnonzero(b == 44), ends)      # commas before each line's end
    return np.diff(before, prepend=0) + 1


#: the fields to convert a table must have to be parsed by pyarrow when pyarrow is not yet
#: imported: its import (`python -X importtime -c "import pyarrow.csv"`) is won back by its
#: parse, several times numpy.loadtxt's speed, over a master file of 16 columns and a slave of
#: 7 from a few thousand rows on (tests/test_csv_fast_parse.py makes both parse the same)
FAST_PARSE_MIN_FIELDS = 80_000


def fast_parse(text: bytes | None, n: int, idx: list[int], min_fields: int | None = None) -> np.ndarray | None:
    """(n, len(idx)) the columns idx of the data lines `text` (joined by '\\n', UTF-8) parsed by
    the compiled pass of aligner.io.csv_floats when every line and wanted field is plain
    (the same doubles: both correctly rounded), else by pyarrow.csv on one thread, or None whenever the careful path must decide: no text, a
    '\\r' or a '"' in it (pyarrow would end a line or a field there), a parse error of any
    kind (a field that is not a number, a field count differing between lines), a row
    count other than n (pyarrow skips blank lines), a value that is not finite, or a table
    too small to win pyarrow's import back (fewer than min_fields, default
    FAST_PARSE_MIN_FIELDS, while pyarrow is not imported). Both parsers round each decimal correctly, so
    the floats are numpy.loadtxt's bit for bit (tests/test_csv_fast_parse.py); where the
    fast path gives up, loadtxt and the line-by-line parser give the values or the
    message naming the file, column and line."""
    import sys

    if text is None or n == 0 or b"\r" in text or b'"' in text:
        return None
    width = text[:text.find(b"\n") if b"\n" in text else len(text)].count(b",") + 1
    compiled = csv_floats.parse(text, n, width, sorted(idx)) if list(idx) == sorted(set(idx)) else None
    if compiled is not None:            # every field plain: the same doubles, without pyarrow
        return compiled.T
    least = FAST_PARSE_MIN_FIELDS if min_fields is None else min_fields
    if "pyarrow" not in sys.modules and n * len(idx) < least:
        return None
    try:
        import pyarrow as pa
        import pyarrow.csv as pc
    except ImportError:         # pragma: no cover - a declared dependency; loadtxt still reads
        return None
    names = [str(j) for j in range(width)]
    wanted = [names[j] for j in idx]
    try:
        table = pc.read_csv(
            pa.py_buffer(text),
            read_options=pc.ReadOptions(column_names=names, use_threads=False),
            parse_options=pc.ParseOptions(quote_char=False, escape_char=False, newlines_in_values=False),
            convert_options=pc.ConvertOptions(column_types={c: pa.float64() for c in wanted}, include_columns=wanted,
                                              null_values=[], strings_can_be_null=False,
                                              quoted_strings_can_be_null=False))
    except (pa.ArrowException, ValueError):
        return None
    if table.num_rows != n:
        return None
    out = np.empty((len(idx), n))       # columns contiguous: each is one array, no strided copy
    for k, c in enumerate(wanted):
        col = table.column(c)
        if col.null_count:
            return None
        at = 0
        for chunk in col.chunks:          # no nulls: each chunk is a view of its buffer, copied once
            out[k, at:at + len(chunk)] = chunk.to_numpy(zero_copy_only=True)
            at += len(chunk)
    if not np.all(np.isfinite(out)):
        return None
    return out.T


def _slow_parse(p: str, names: list[str], body: list[str], idx: list[int], row0: int = 0) -> np.ndarray:
    """Parse the columns idx line by line to say where the fast parser failed: InputError
    at the first field (earliest line, then leftmost column) that is not a number."""
    out = np.empty((len(body), len(idx)))
    for i, line in enumerate(body):
        fields = line.split(",")
        for k, j in enumerate(idx):
            s = fields[j].strip()
            try:
                if "_" in s:  # float() reads '1_000'; a CSV number has no separators
                    raise ValueError(s)
                out[i, k] = float(s)
            except ValueError:
                what = "an empty field" if not s else f"{s!r}"
                raise InputError(p, names[j], row0 + i + 1, f"{what} is not a number") from None
    return out


def _read_mapping(source, path: str) -> _Table:
    names = [str(k) for k in source.keys()]
    if not names:
        raise InputError(path, None, None, "no data")
    values: dict[str, np.ndarray] = {}
    bad: dict[str, InputError] = {}
    n = None
    first = None
    for name, key in zip(names, source.keys()):
        try:
            a = np.asarray(source[key], dtype=float)
        except (TypeError, ValueError) as exc:
            bad[name] = InputError(path, name, None, f"values are not numbers ({exc})")
            continue
        if a.ndim != 1:
            bad[name] = InputError(path, name, None, f"expected a 1-D array, got shape {a.shape}")
            continue
        if n is None:
            n, first = a.shape[0], name
        elif a.shape[0] != n:
            bad[name] = InputError(path, name, None, f"has {a.shape[0]} values but {first!r} has {n}")
            continue
        values[name] = a
    if n == 0:
        raise InputError(path, None, None, "no data")
    return _Table(path, names, n, values=values, bad=bad)


def _table(source, path_hint: str | None) -> _Table:
    if isinstance(source, (str, os.PathLike)):
        return _read_csv(source)
    if isinstance(source, Mapping) or hasattr(source, "keys"):
        return _read_mapping(source, path_hint or "<dict>")
    raise TypeError(f"expected a CSV path or a dict of arrays, got {type(source).__name__}")


def read_columns(path, needed: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The columns `needed` of a CSV file as finite float64 arrays (other columns are
    ignored). InputError naming the file, column and line for a missing column, a field
    that is not a number, a non-finite value, or any problem of the file's layout."""
    t = _read_csv(path)
    for c in needed:
        if c not in t.names:
            raise InputError(t.path, c, 0, f"column missing; the header has {t.names}")
    t.require(needed)
    out = {c: t.values[c] for c in needed}
    for c, v in out.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise InputError(t.path, c, int(bad[0]) + 1, f"value {float(v[bad[0]])} is not finite")
    return out


# --- columns -----------------------------------------------------------------------------
def _resolve(t: _Table, required: tuple[str, ...], optional: tuple[str, ...] = (),
             each_optional: tuple[str, ...] = ()) -> dict:
    """Map each canonical (SI) column name to the name used in the table.

    Returns {canonical: name in table}. The `optional` columns are all present or all
    absent; each of `each_optional` may be there or not (it is only checked for
    misspellings; read it from t.values directly).
    """
    wanted = required + optional
    valid = (set(wanted) | set(each_optional)
             | {C.DEGREE_VARIANTS[c] for c in wanted if c in C.DEGREE_VARIANTS})
    present = set(t.names)
    found: dict[str, str] = {}
    for c in wanted:
        hits = [n for n in (c, C.DEGREE_VARIANTS.get(c)) if n is not None and n in present]
        if len(hits) == 2:
            raise InputError(t.path, hits[1], 0,
                             f"both {hits[0]!r} and {hits[1]!r} are given; keep one")
        if hits:
            found[c] = hits[0]
    # a header name that is no valid column but close to one that is absent: misspelt
    absent = sorted(valid - present - {C.DEGREE_VARIANTS.get(c) for c in found}
                    - set(found))
    for name in t.names:
        if name in valid:
            continue
        close = difflib.get_close_matches(name, absent, n=1, cutoff=_MISSPELT_RATIO)
        if close:
            raise InputError(t.path, name, 0,
                             f"{name!r} is not a known column; did you mean {close[0]!r}?")
    for c in required:
        if c not in found:
            alt = f" (or {C.DEGREE_VARIANTS[c]!r})" if c in C.DEGREE_VARIANTS else ""
            raise InputError(t.path, c, 0, f"required column {c!r}{alt} is missing; "
                             f"the header has {t.names}")
    got = [c for c in optional if c in found]
    if got and len(got) != len(optional):
        miss = [c for c in optional if c not in found]
        raise InputError(t.path, miss[0], 0,
                         f"column {miss[0]!r} is missing: the optional columns {list(optional)} "
                         f"go together (found {[found[c] for c in got]})")
    return found


def _values(t: _Table, found: dict) -> dict:
    """Checked SI values {canonical: (n,) array}: finite, time strictly increasing, in
    range; t_s relative to the whole-second origin under the key TIME_ORIGIN (module
    docstring). Raises InputError at the first problem (earliest row, then leftmost
    column)."""
    cols = [c for c in found]  # canonical, in spec order
    t.require([found[c] for c in cols])
    # finite
    first_bad: tuple[int, str] | None = None
    for c in sorted(cols, key=lambda c: t.names.index(found[c])):
        a = t.values[found[c]]
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size and (first_bad is None or bad[0] < first_bad[0]):
            first_bad = (int(bad[0]), c)
    if first_bad is not None:
        k, c = first_bad
        raise InputError(t.path, found[c], t.row0 + k + 1, f"value {t.values[found[c]][k]} is not finite")
    assert t.n is not None, "a table without a row count has no usable column: require() raised"
    if t.n < 2:
        raise InputError(t.path, found[C.TIME], t.n,
                         f"record too short: {t.n} record(s); at least 2 are needed for a time step")
    origin, time = t.time(found[C.TIME])
    dt = np.diff(time)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0]) + 1  # index of the offending sample
        raise InputError(t.path, found[C.TIME], t.row0 + k + 1,
                         f"time {stamp_text(origin, time[k])} s is not after {stamp_text(origin, time[k - 1])} s "
                         f"at {where(t.path, t.row0 + k)}: time must increase strictly")
    out = {TIME_ORIGIN: origin, C.TIME: time}
    for c in cols:
        if c == C.TIME:
            continue
        raw = t.values[found[c]]
        si = np.deg2rad(raw) if found[c] in _DEG_TO_RAD else raw.copy()
        if c in LIMITS:
            _check_range(t, c, found[c], raw, si)
        out[c] = si
    return out


def _check_range(t: _Table, c: str, name: str, raw: np.ndarray, si: np.ndarray) -> None:
    """InputError at the first value of column c beyond its range (aligner.core.validate:
    the limit and the message, quoting the value as written)."""
    bad = np.flatnonzero(out_of_range(c, si))
    if bad.size:
        k = int(bad[0])
        raise InputError(t.path, name, t.row0 + k + 1, range_detail(c, float(raw[k]), name))


# --- public readers ------------------------------------------------------------------------
def load_master(source, *, path_hint: str | None = None, imu_samples: str = C.INSTANT) -> MasterData:
    """Read and check a master file (docs/formulation.md section 7).

    source: a CSV path, or a dict (column name -> 1-D array) checked the same way and
    shown in messages as path_hint or "<dict>" (a hint in angle brackets quotes rows; any
    other hint is taken for the file the arrays were read from row for row, and quotes
    its lines). Columns aligner.core.columns.MASTER_NAV
    (t_s; roll, pitch, yaw rad, ZYX with C_b^n = Rz(yaw) Ry(pitch) Rx(roll); vn, ve, vd
    m/s NED; lat, lon rad, h m WGS-84), optionally the master IMU IMU_ACCEL + IMU_GYRO
    (body frame, m/s^2 and rad/s) whose sample meaning is imu_samples. `_deg` / `_degps`
    variants are converted to radians. Raises InputError on bad input (module docstring).
    """
    if imu_samples not in C.IMU_SAMPLES:
        raise ValueError(f"imu_samples must be one of {C.IMU_SAMPLES}, got {imu_samples!r}")
    return master_from_table(_table(source, path_hint), imu_samples)


def master_from_table(t: _Table, imu_samples: str = C.INSTANT) -> MasterData:
    """The checked MasterData of a table (load_master's checks; csv_block for a block of
    a longer file, whose messages quote the file's lines)."""
    found = _resolve(t, C.MASTER_NAV, C.IMU_ACCEL + C.IMU_GYRO)
    v = _values(t, found)
    time = v[C.TIME]
    nav = NavSolution(
        t_s=time,
        rpy_rad=np.column_stack([v[c] for c in C.MASTER_ATTITUDE]),
        v_ned_mps=np.column_stack([v[c] for c in C.MASTER_VELOCITY]),
        lat_rad=v[C.MASTER_POSITION[0]], lon_rad=v[C.MASTER_POSITION[1]], h_m=v[C.MASTER_POSITION[2]],
    )
    imu = None
    if C.IMU_ACCEL[0] in found:
        imu = ImuData(
            t_s=time.copy(),
            f_b_mps2=np.column_stack([v[c] for c in C.IMU_ACCEL]),
            w_ib_b_radps=np.column_stack([v[c] for c in C.IMU_GYRO]),
            samples=imu_samples, source=t.path, time_origin_s=v[TIME_ORIGIN], names=_renamed(found, C.IMU),
        )
    return MasterData(nav=nav, imu=imu, source=t.path, time_origin_s=v[TIME_ORIGIN],
                      names=_renamed(found, C.MASTER_NAV))


def load_imu(source, samples: str = C.INSTANT, *, path_hint: str | None = None) -> ImuData:
    """Read and check a slave IMU file (docs/formulation.md section 7).

    source: a CSV path or a dict of arrays (shown as path_hint or "<dict>", as in
    load_master). Columns
    aligner.core.columns.IMU: t_s; fx, fy, fz specific force, body frame, m/s^2; wx, wy, wz
    angular rate w_ib^b, rad/s (or `_degps`, converted). samples: what a sample means,
    one of aligner.core.columns.IMU_SAMPLES. The returned ImuData carries the file name in
    its `source` field, for later messages. Raises InputError on bad input.
    """
    if samples not in C.IMU_SAMPLES:
        raise ValueError(f"samples must be one of {C.IMU_SAMPLES}, got {samples!r}")
    return imu_from_table(_table(source, path_hint), samples)


def imu_from_table(t: _Table, samples: str = C.INSTANT) -> ImuData:
    """The checked ImuData of a table (load_imu's checks; see master_from_table)."""
    found = _resolve(t, C.IMU)
    v = _values(t, found)
    imu = ImuData(
        t_s=v[C.TIME],
        f_b_mps2=np.column_stack([v[c] for c in C.IMU_ACCEL]),
        w_ib_b_radps=np.column_stack([v[c] for c in C.IMU_GYRO]),
        samples=samples, source=t.path, time_origin_s=v[TIME_ORIGIN], names=_renamed(found, C.IMU),
    )
    return imu


def _renamed(found: dict, columns) -> dict:
    """{aligner column: ("column", the file's header name)} where they differ (a `_deg`
    variant), for messages (aligner.core.data.ImuData.names)."""
    return {c: ("column", found[c]) for c in columns if c in found and found[c] != c}


def source_of(data) -> str:
    """The file (or "<...>") a MasterData, ImuData or NavSolution came from."""
    return str(getattr(data, "source", "<memory>"))


def times(data) -> np.ndarray:
    """The time stamps t_s (s) of a MasterData (its navigation epochs), ImuData or NavSolution."""
    if isinstance(data, MasterData):
        return np.asarray(data.nav.t_s)
    return np.asarray(data.t_s)


# --- checks the estimators call ----------------------------------------------------------------
def require_duration(data, min_duration_s: float, what: str) -> float:
    """Check that a record spans at least min_duration_s seconds; return its span, s.

    data: MasterData, ImuData or NavSolution. what: who needs it, for the message (e.g.
    "differential estimator's 3 s low-pass filter, settled 5 time constants"). Raises
    InputError naming the file, column t_s and the last line.
    """
    t = times(data)
    path = source_of(data)
    span = float(t[-1] - t[0]) if t.size else 0.0
    if t.size < 2 or span < min_duration_s:
        raise InputError(path, C.TIME, max(t.size, 1),
                         f"record too short: it spans {span:.6g} s ({t.size} records), "
                         f"the {what} needs at least {min_duration_s:.6g} s")
    return span


def load_series(path) -> dict:
    """Read a series CSV written by aligner.io.csv_writers.write_series_csv: {column: (N,) array}. NaN allowed
    in the estimates (not yet available); time must be finite and strictly increasing."""
    t = _read_csv(path)
    found = _resolve(t, C.SERIES, (), C.SERIES_SIGMA)
    t.require([found[c] for c in C.SERIES] + [c for c in C.SERIES_SIGMA if c in t.names])
    out = {c: t.values[found[c]] for c in C.SERIES}
    for c in C.SERIES_SIGMA:
        if c in t.values:
            out[c] = t.values[c]
    time = out[C.TIME]
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        raise InputError(t.path, C.TIME, int(bad[0]) + 1, f"value {float(time[bad[0]])} is not finite")
    bad = np.flatnonzero(np.diff(time) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(t.path, C.TIME, k + 1, f"time {float(time[k])!r} s is not after {float(time[k - 1])!r} s")
    return out

