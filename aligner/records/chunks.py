"""Long CSV records in bounded memory: the master and slave files read together, one time
window at a time.

    record = CsvRecord("master.csv", "slave.csv", imu_samples="instant")
    for chunk in record.windows(segment_s):    # Chunk: .master (MasterData), .slave (ImuData)
        ...

aligner.estimate(master_csv_path, slave_csv_path, ...) passes `record.master` and
`record.slave` (handles naming the files) to the method, whose aligner.estimators.segments.estimate
reads the windows; a 10-h, 100-Hz record (3.6 M rows) is never in memory whole.

Reading. Each file is read in blocks of whole lines (about READ_BYTES bytes), each block
checked by aligner.io.csv_files's own functions (csv_header, csv_block or, for a block of
ASCII lines kept as bytes, csv_text_block, master_from_table, imu_from_table): the same
checks and messages as aligner.io.csv_files.load_master / load_imu, naming the file, the
column and the file's line (a block knows the data row it starts at). Consecutive blocks share one line, so the time checks see every step. As the checks
run block by block, a file with several problems reports the first problem of the first
block that has one (load_* on the whole file may name another kind first), and the step
check of aligner.io.csv_files (a step longer than twice the median) takes the block's median.

Windows. The slave's span [t_first, t_last] (t_last from the file's last line) is cut into
n = ceil(span / segment_s) equal windows (piece_edges; aligner.estimators.segments.cut cuts an
in-memory record at the same edges, so a gap-free record gives the same segments either
way). Window i holds the slave samples in [e_i, e_i+1) (the last one up to t_last) and the
master over them plus aligner.records.gaps.SUPPORT_STEPS master samples beyond each end, or
exactly at the slave's epochs when both files share one clock (master_window). Memory: a
window and a block of each file.

Times: t_s in seconds as in the files (relative to the chunk's time_origin_s).
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from ..core import columns as C
from ..core.data import ImuData, MasterData, NavSolution
from ..core.errors import InputError
from ..io.csv_files import (
    ASCII_SPACE,
    csv_block,
    csv_header,
    csv_text_block,
    imu_from_table,
    load_imu,
    load_master,
    master_from_table,
    newlines,
    not_utf8,
    nul_byte,
    os_error,
)
from ..io.timestamps import split_seconds
from .epochs import master_subset
from .gaps import SUPPORT_STEPS
from .plausibility import MAX_MASTER_STEP_S, check_inputs, check_time_step

#: bytes read from a file at a time (whole lines are parsed): about 25,000 master lines
READ_BYTES = 1 << 22
#: bytes read from a file's end for its last time stamp
TAIL_BYTES = 1 << 16


def piece_edges(t_first: float, t_last: float, segment_s: float) -> list[float]:
    """The inner edges (s) cutting [t_first, t_last] into n = ceil(span / segment_s) equal
    pieces; [] when the span is at most segment_s (to a relative 1e-9, so that rounding
    never makes a piece of its own)."""
    span = float(t_last) - float(t_first)
    if not (math.isfinite(span) and span > segment_s * (1 + 1e-9)):
        return []
    n = math.ceil(span / segment_s - 1e-9)
    return [float(t_first) + span * i / n for i in range(1, n)]


def master_window(master: MasterData, t0: float, t1: float, margin: int = SUPPORT_STEPS,
                  epochs=None) -> MasterData:
    """The master over [t0, t1] (s) plus `margin` samples beyond each end where it has
    them: from the last epoch <= t0 minus margin to the first epoch >= t1 plus margin
    (navigation and IMU each on its own epochs). epochs: the slave's epochs over [t0, t1];
    when they are a run of the master's own (one clock, the IMU on the navigation epochs),
    the master's rows there and no more, as aligner.records.gaps gives a segment: the methods then
    take the master as it is, with no resampling."""
    tm = np.asarray(master.nav.t_s, dtype=float)
    if epochs is not None:
        e = np.asarray(epochs, dtype=float)
        a0 = int(np.searchsorted(tm, t0, side="left"))
        same_imu = master.imu is None or np.array_equal(np.asarray(master.imu.t_s), tm)
        if same_imu and e.size and np.array_equal(tm[a0:a0 + e.size], e):
            return master_subset(master, slice(a0, a0 + e.size))

    def window(t: np.ndarray) -> slice:
        a = int(np.searchsorted(t, t0, side="right")) - 1
        b = int(np.searchsorted(t, t1, side="left"))
        return slice(max(a - margin, 0), min(b + margin, len(t) - 1) + 1)

    nav = master_subset(dataclasses.replace(master, imu=None), window(tm)).nav
    imu = master.imu
    if imu is not None:
        imu = imu.subset(window(np.asarray(imu.t_s, dtype=float)))
    return dataclasses.replace(master, nav=nav, imu=imu)


def _concat_imu(parts: list[ImuData]) -> ImuData:
    if len(parts) == 1:
        return parts[0]
    flags = None
    if any(p.bridged is not None for p in parts):
        flags = np.concatenate([np.zeros(len(p), bool) if p.bridged is None else p.bridged for p in parts])
    return dataclasses.replace(
        parts[0], t_s=np.concatenate([p.t_s for p in parts]),
        f_b_mps2=np.concatenate([p.f_b_mps2 for p in parts]),
        w_ib_b_radps=np.concatenate([p.w_ib_b_radps for p in parts]), bridged=flags)


def _concat_master(parts: list[MasterData]) -> MasterData:
    if len(parts) == 1:
        return parts[0]
    navs = [p.nav for p in parts]
    nav = NavSolution(*(np.concatenate([getattr(n, f.name) for n in navs])
                        for f in dataclasses.fields(NavSolution)))
    imu = None if parts[0].imu is None else _concat_imu([p.imu for p in parts])  # type: ignore[misc]  # one file's blocks: all carry an IMU or none
    return dataclasses.replace(parts[0], nav=nav, imu=imu)


def _length(data) -> int:
    return len(data.nav.t_s) if isinstance(data, MasterData) else len(data.t_s)


def _times(data) -> np.ndarray:
    return np.asarray(data.nav.t_s if isinstance(data, MasterData) else data.t_s, dtype=float)


def _subset(data, index):
    return master_subset(data, index) if isinstance(data, MasterData) else data.subset(index)


class _Text:
    """A block's lines as their UTF-8 bytes joined by '\n' (text, n lines, none holding a
    '\r'; ASCII as _Lines.block makes them): what _Lines.block gives as a list of str,
    without decoding, splitting and joining it again for the parser (csv_text_block takes
    the bytes)."""

    __slots__ = ("text", "n")

    def __init__(self, text: bytes, n: int):
        self.text, self.n = text, n

    def __len__(self) -> int:
        return self.n

    def first(self) -> str:
        end = self.text.find(b"\n")
        return self.text[:end if end >= 0 else len(self.text)].decode("utf-8")

    def after_first(self) -> _Text:
        """The lines after the first (n > 1)."""
        return _Text(self.text[self.text.find(b"\n") + 1:], self.n - 1)

    def last(self) -> str:
        return self.text[self.text.rfind(b"\n") + 1:].decode("utf-8")

    def after(self, line: str) -> _Text:
        """`line` (no line end, no '\r') followed by these lines."""
        return _Text(b"\n".join((line.encode("utf-8"), self.text)), self.n + 1)


class _Lines:
    """The lines of a file, read in blocks of whole lines; the header is row 0, data
    line k row k (aligner.core.errors). A BOM is dropped; '\\r' before '\\n' too."""

    def __init__(self, path: str, read_bytes: int | None = None):
        self.path = path
        try:
            self.fh = open(path, "rb")          # noqa: SIM115 (closed by close() / at the end)
        except OSError as exc:
            raise os_error(path, exc) from None
        self.read_bytes = READ_BYTES if read_bytes is None else int(read_bytes)
        self.size = os.fstat(self.fh.fileno()).st_size
        self.row = 0               # row of the next line
        self.offset = 0            # file offset of the next byte to decode
        self._rest = b""
        self._held: list[str] = []  # blank lines at a block's end: trailing at the end of the file?
        self.eof = False

    def close(self) -> None:
        self.fh.close()

    def block(self) -> tuple[int, list[str] | _Text] | None:
        """(row of the first line, lines) of the next block, None at the end: a list of str,
        or a _Text for a block of ASCII lines. Blank lines at the end of the file are
        dropped (as aligner.io.csv_files does)."""
        while not self.eof:
            if self.fh.closed:                  # closed between reads (CsvRecord keeps its first blocks)
                try:
                    self.fh = open(self.path, "rb")     # noqa: SIM115 (closed by close() / at the end)
                except OSError as exc:
                    raise os_error(self.path, exc) from None
                self.fh.seek(self.offset + len(self._rest))
            try:
                data = self.fh.read(self.read_bytes)
            except OSError as exc:
                raise os_error(self.path, exc) from None
            if not data:
                self.eof = True
                self.close()
                raw, self._rest = self._rest, b""
            else:
                # the lines up to the last line end: the rest before them and the block's
                # bytes up to it copied once (a view of the block, joined)
                cut = data.rfind(b"\n")
                if cut < 0:
                    self._rest += data
                    continue
                raw, self._rest = b"".join((self._rest, memoryview(data)[:cut])), data[cut + 1:]
            start = self.offset
            self.offset += len(raw) + (0 if self.eof else 1)
            if not self._held and raw and raw[-1] not in ASCII_SPACE and raw.isascii() and b"\r" not in raw \
                    and b"\0" not in raw:
                # the usual block, ASCII (valid UTF-8, no BOM), without '\r' or NUL, its last
                # line not blank: its lines are the bytes split at '\n', none to hold
                # back, so they stay the bytes (the same lines, decoded only if needed)
                block = _Text(raw, newlines(raw) + 1)
                row = self.row
                self.row += block.n
                return row, block
            bom = start == 0 and raw.startswith(b"\xef\xbb\xbf")
            try:
                text = raw[3:].decode("utf-8") if bom else raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                at = exc.start + (3 if bom else 0)
                raise not_utf8(self.path, self.row + raw.count(b"\n", 0, at), exc.reason, start + at) from None
            nul = text.find("\0")
            if nul >= 0:
                raise nul_byte(self.path, self.row + text.count("\n", 0, nul))
            if self.eof and not text:
                lines = []
            else:
                lines = text.split("\n")
                if "\r" in text:
                    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
            row = self.row - len(self._held)
            lines = self._held + lines
            self.row += len(lines) - len(self._held)
            keep = len(lines)
            while keep and not lines[keep - 1].strip():
                keep -= 1
            self._held = [] if self.eof else lines[keep:]
            lines = lines[:keep]
            if lines:
                return row, lines
        return None


class _Stream:
    """One CSV file (master or slave) as checked data blocks, read on demand; `data`
    holds the samples read and not yet dropped."""

    def __init__(self, path, kind: str, samples: str):
        self.path, self.kind, self.samples = str(path), kind, samples
        self.lines = _Lines(self.path)
        got = self.lines.block()
        if got is None:
            raise InputError(self.path, None, 0, "the file is empty; expected a header line of column names")
        row, lines = got
        self._pending: tuple[int, list[str] | _Text] | None
        if isinstance(lines, _Text):
            self.names, self.trailing = csv_header(self.path, lines.first())
            self._pending = (row + 1, lines.after_first()) if len(lines) > 1 else None
        else:
            self.names, self.trailing = csv_header(self.path, lines[0])
            self._pending = (row + 1, lines[1:]) if len(lines) > 1 else None
        self._last: tuple[int, str] | None = None     # (row, line) ending the previous block
        self.data: Any = None     # MasterData or ImuData (by kind) once a block is read
        self.origin: float | None = None
        self.done = False
        self.rows_read = 0

    def _next_lines(self):
        if self._pending is not None:
            got, self._pending = self._pending, None
            return got
        return self.lines.block()

    def read(self) -> bool:
        """Read the next block into self.data; False at the end of the file."""
        if self.done:
            return False
        got = self._next_lines()
        if got is None:
            self.done = True
            if self._last is None:
                raise InputError(self.path, None, 0, "no data lines after the header")
            return False
        row, lines = got
        overlap = self._last is not None
        if isinstance(lines, _Text):
            if self._last is not None:
                row, lines = self._last[0], lines.after(self._last[1])
        elif self._last is not None:
            row, lines = self._last[0], [self._last[1]] + lines
        # rows before the block: the block's first line is data row `row`
        if isinstance(lines, _Text):
            table = csv_text_block(self.path, self.names, self.trailing, lines.text, row - 1, origin=self.origin,
                                   n=lines.n)
            last = lines.last()
        else:
            table = csv_block(self.path, self.names, self.trailing, lines, row - 1, origin=self.origin)
            last = lines[-1]
        block = (master_from_table(table, self.samples) if self.kind == "master"
                 else imu_from_table(table, self.samples))
        if self.origin is None:
            self.origin = float(block.time_origin_s)       # the file's: every later block's too
        if overlap:
            block = _subset(block, slice(1, None))
        self._last = (row + len(lines) - 1, last)
        self.rows_read = self._last[0]
        if _length(block):
            self.data = block if self.data is None or not _length(self.data) else \
                (_concat_master if self.kind == "master" else _concat_imu)([self.data, block])  # type: ignore[list-item]  # block is of the stream's kind
        return True

    def times(self) -> np.ndarray:
        return np.zeros(0) if self.data is None else _times(self.data)

    def whole_file(self) -> bool:
        """Whether the one block read so far holds every data line of the file: it ended
        at the file's last byte, a line end (nothing left over, nothing pending, only
        blank lines held, which the file's end drops), and nothing was dropped from it."""
        lines = self.lines
        return (self._pending is None and self._last is not None and self.data is not None
                and self.rows_read == self._last[0] and lines.offset == lines.size and not lines._rest
                and all(not ln.strip() for ln in lines._held) and _length(self.data) == self.rows_read)

    def read_until(self, t: float, after: int = 0) -> None:
        """Read blocks until `after` samples beyond the first sample at or after t are held,
        or the file ends."""
        while True:
            ts = self.times()
            if ts.size and int(np.searchsorted(ts, t, side="left")) + after < ts.size:
                return
            if not self.read():
                return

    def drop_before(self, index: int) -> None:
        if self.data is not None and index > 0:
            self.data = _subset(self.data, slice(index, None))

    def last_time(self) -> float | None:
        """The t_s of the file's last data line (its end read directly), or None when that
        line does not read as a number (the error comes when the reading gets there)."""
        with open(self.path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            fh.seek(max(0, size - TAIL_BYTES))
            tail = fh.read()
        lines = [ln for ln in tail.split(b"\n") if ln.strip()]
        if not lines or C.TIME not in self.names:
            return None
        fields = lines[-1].decode("utf-8", "replace").rstrip("\r").split(",")
        j = self.names.index(C.TIME)
        try:
            if not self.origin:      # the parser of the blocks (aligner.io.csv_files), for the same bits
                return float(np.loadtxt([fields[j]], dtype=float, ndmin=1)[0])
            whole, frac = split_seconds([fields[j]])
            return float((whole - int(self.origin)).astype(float)[0] + frac[0])
        except (IndexError, ValueError):
            return None


@dataclasses.dataclass
class Chunk:
    """One window of a CSV record: master (MasterData over the slave's span plus margin),
    slave (ImuData), index / count (the window's position), and the data rows (1-based,
    as aligner.core.errors counts) of their first samples in the files."""

    master: MasterData
    slave: ImuData
    index: int
    count: int
    master_row: int
    slave_row: int

    def overlaps(self) -> bool:
        """Whether the master has at least 2 epochs and overlaps the slave's span."""
        tm = np.asarray(self.master.nav.t_s, dtype=float)
        ts = np.asarray(self.slave.t_s, dtype=float)
        return tm.size >= 2 and ts.size >= 1 and tm[0] < ts[-1] and tm[-1] > ts[0]

    def check(self, warned: set | None = None) -> None:
        """aligner.records.plausibility's checks on this window; an InputError names the file's
        line (the window's row shifted by where it starts in the file). warned: the
        kinds of warning given for earlier windows (the text without its numbers), so a
        long record warns once per kind, not once per window."""
        import re
        import warnings

        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                check_inputs(self.master, self.slave)
            for w in caught:
                kind = (w.category, re.sub(r"[-+]?\d[\d.e+-]*", "#", str(w.message)))
                if warned is None or kind not in warned:
                    if warned is not None:
                        warned.add(kind)
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        except InputError as exc:
            shift = {self.master.source: self.master_row - 1, self.slave.source: self.slave_row - 1}

            def moved(path, row):
                return row if row is None or row == 0 else row + shift.get(path, 0)

            raise InputError(exc.path, exc.column, moved(exc.path, exc.row), exc.detail,
                             other_path=exc.other_path,
                             other_row=None if exc.other_path is None else moved(exc.other_path, exc.other_row),
                             kind=exc.kind) from exc


class CsvSource:
    """A handle on one file of a CsvRecord, passed where a method takes MasterData /
    ImuData: .source (the path), .record, .role ("master" | "slave");
    aligner.estimators.segments.estimate reads the record a window at a time; load() reads it whole
    (for code that needs the samples in memory)."""

    def __init__(self, record: "CsvRecord", role: str, path: str):
        self.record, self.role, self.source = record, role, path

    @property
    def has_imu(self) -> bool:
        """For the master: whether the file has the master IMU's columns."""
        return self.record.master_has_imu

    def load(self):
        """The whole file as MasterData / ImuData (CsvRecord.load)."""
        master, slave = self.record.load()
        return master if self.role == "master" else slave


class CsvRecord:
    """A master CSV and a slave CSV (aligner.io.csv_files's formats), read a window at a time.

    imu_samples: what an IMU sample means, for both IMUs (aligner.core.columns.IMU_SAMPLES).
    The headers are read and checked on construction (InputError for a missing file, a
    bad header or a missing column).
    """

    def __init__(self, master_path, slave_path, imu_samples: str = C.INSTANT):
        if imu_samples not in C.IMU_SAMPLES:
            raise ValueError(f"imu_samples must be one of {C.IMU_SAMPLES}, got {imu_samples!r}")
        self.master_path, self.slave_path, self.imu_samples = str(master_path), str(slave_path), imu_samples
        self._whole: tuple[MasterData, ImuData] | None = None
        self.master = CsvSource(self, "master", self.master_path)
        self.slave = CsvSource(self, "slave", self.slave_path)
        # the first blocks: the headers' checks and the master IMU's presence, before any work
        m, s = self._open()
        self.master_has_imu = m.data.imu is not None
        m.lines.close()
        s.lines.close()
        # kept for the first windows(): its first blocks are these (a record shorter than a
        # block is then parsed once, not twice); the files reopen where they were left
        self._first: tuple[_Stream, _Stream] | None = (m, s)

    def load(self) -> tuple[MasterData, ImuData]:
        """Both files read whole (aligner.io.csv_files.load_master, load_imu; not in bounded
        memory), kept for the next call. Files that the first blocks (read on construction)
        hold whole are not parsed again: those blocks are the same lines through the same
        checks (csv_block, master_from_table, imu_from_table), so the same data."""
        if self._whole is None:
            first = self._first
            if first is not None and all(st.whole_file() for st in first):
                self._whole = (first[0].data, first[1].data)
                return self._whole
            master = load_master(self.master_path, imu_samples=self.imu_samples)
            self._whole = (master, load_imu(self.slave_path, self.imu_samples))
        return self._whole

    def _open(self) -> tuple[_Stream, _Stream]:
        m = _Stream(self.master_path, "master", self.imu_samples)
        s = _Stream(self.slave_path, "slave", self.imu_samples)
        m.read()
        s.read()
        return m, s

    def windows(self, segment_s: float):
        """The record's Chunks in time order (module docstring: windows of at most
        segment_s seconds of slave samples)."""
        first, self._first = self._first, None
        m, s = first if first is not None else self._open()
        try:
            yield from self._windows(m, s, float(segment_s))
        finally:
            for st in (m, s):
                if not st.lines.eof:
                    st.lines.close()

    def _windows(self, m: _Stream, s: _Stream, segment_s: float):
        # the time step of each file first (a time unit mistake, e.g. ms, is the whole
        # file's: its first block shows it, while a window might hold a single sample)
        check_time_step(s.data)
        check_time_step(m.data, MAX_MASTER_STEP_S)
        t_first = float(s.times()[0])
        t_last = s.last_time()
        if t_last is not None and t_last >= t_first:
            edges = piece_edges(t_first, t_last, segment_s)
            count = len(edges) + 1
            edge = iter(edges + [math.inf])
        else:                                   # fixed windows of segment_s, count unknown
            count = None
            edge = (t_first + segment_s * i for i in range(1, 1 << 62))
        index = 0
        m_row0 = 1                              # data row of m.data's first sample
        s_row0 = 1
        while True:
            e = next(edge)
            s.read_until(e)
            ts = s.times()
            k = int(np.searchsorted(ts, e, side="left"))
            if k == 0:
                if s.done and not ts.size:
                    return
                continue
            slave = s.data.subset(slice(0, k))
            t0, t1 = float(ts[0]), float(ts[k - 1])
            m.read_until(t1, after=SUPPORT_STEPS)
            tm = m.times()
            window = master_window(m.data, t0, t1, epochs=slave.t_s)  # empty when the master ended before
            first = np.asarray(window.nav.t_s)
            row_m = m_row0 + (int(np.searchsorted(tm, first[0], side="left")) if first.size else tm.size)
            yield Chunk(window, slave, index, count if count is not None else index + 2, row_m, s_row0)
            index += 1
            s.drop_before(k)
            s_row0 += k
            # the next window starts after t1: keep the master from SUPPORT_STEPS before it
            last = int(np.searchsorted(tm, t1, side="right")) - 1
            drop = max(last - SUPPORT_STEPS, 0)
            m.drop_before(drop)
            m_row0 += drop
            if s.done and not _length(s.data):
                return
