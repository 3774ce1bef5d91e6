"""Errors raised on bad input, each saying which file, which column and where.

Positions: `row` is the 1-based data row (the first record after the header is row 1).
For a CSV file the message quotes the file's *line* number, counting the header as line 1,
so data row r is line r + 1 and a problem with the header itself is row 0, "line 1".
For in-memory input (a dict of arrays, shown as "<dict>" or any name in angle brackets)
there are no lines and the message quotes "row r (index r-1)". A stream of a binary log
(a ULog topic, a DataFlash message, a bag topic: its path is "FILE.ulg:topic" and the like)
has no lines either: the message quotes its sample by index from 0, as pyulog, pymavlink
and rosbags index a stream's messages ("sample r-1" for data row r, and the reader's own
"sample k" for the k-th message of a topic), and the sample's time when the error has it.

A few errors concern two inputs at once (master and slave times that do not overlap);
they carry the second file in `other_path` / `other_row` and name both.
"""
from __future__ import annotations

import difflib
import re
from typing import NoReturn, overload

#: what InputError's `column` names, as its message says it: a CSV column, a key of a
#: TOML file (with its section, "settings.kalman.mode"), a log's topic or a topic's field
#: what InputError.column names: a CSV column, a config key, a log topic, a log field, or
#: a reader's option (its keyword, or the command-line option the caller names it by)
KINDS = ("column", "key", "topic", "field", "option")
#: a name at least this similar (difflib ratio) to a known one is offered as the near name
#: ("lgo" to "log": 0.67), and only the names within NEAR_MARGIN of the closest: a clear
#: closest name ("/slave/imux" to "/slave/imu": 0.95) is offered alone, not with
#: "/master/imu" (0.64)
NEAR_RATIO = 0.6
NEAR_MARGIN = 0.1


def refuse(option: str, reason: str) -> NoReturn:
    """ValueError saying that `option` (a CLI option, or a setting as NAME=VALUE) does not
    apply, and why: "OPTION does not apply REASON". The one form of every refusal of an
    option or setting that the chosen method, backend or other options cannot honour."""
    raise ValueError(f"{option} does not apply {reason}")


def is_in_memory(path: str) -> bool:
    """True for the pseudo-paths of in-memory input ("<dict>", "<memory>", ...)."""
    return path.startswith("<") and path.endswith(">")


#: a stream of a binary log: "flight.ulg", "log.BIN:IMU[0]", "run.bag:/imu", a ROS 2 bag
#: folder's "run:/imu" is named by its topic (a ':' followed by '/')
LOG_STREAM = re.compile(r"\.(ulg|bin|bag|mcap|db3)(:|$)|:/", re.IGNORECASE)


def is_log_stream(path: str) -> bool:
    """True for a stream of a binary log (ULog, DataFlash, ROS bag), which has no lines.
    A Windows drive ("C:/data/run.csv") is not a topic."""
    return bool(LOG_STREAM.search(re.sub(r"^[A-Za-z]:[\\/]", "", path)))


def where(path: str, row: int | None) -> str:
    """The position of data row `row` (1-based; 0 = header) in `path`, for a message.

    "line r+1" for a text file (header = line 1), "sample r-1" for a stream of a binary log
    (its index from 0, as the log libraries index it), "row r" for in-memory input, "" if
    unknown.
    """
    if row is None:
        return ""
    if is_in_memory(path):
        return "keys" if row == 0 else f"row {row} (index {row - 1})"
    if is_log_stream(path):
        return "its fields" if row == 0 else f"sample {row - 1}"
    return "line 1 (header)" if row == 0 else f"line {row + 1}"


def near_names(name: str, known, n: int = 3) -> list[str]:
    """At most n names of `known` closest to `name` (difflib ratio >= NEAR_RATIO and
    within NEAR_MARGIN of the closest), closest first."""
    scored = []
    for k in sorted({str(k) for k in known}):
        m = difflib.SequenceMatcher(None, str(name), k)
        scored.append((m.ratio(), k))
    scored.sort(key=lambda rk: -rk[0])
    if not scored or scored[0][0] < NEAR_RATIO:
        return []
    floor = max(NEAR_RATIO, scored[0][0] - NEAR_MARGIN)
    return [k for r, k in scored[:n] if r >= floor]


def did_you_mean(name: str, known) -> str:
    """" (did you mean 'x'?)" (or "'x' or 'y'") for the near names of `name`, else ""."""
    near = near_names(name, known)
    return f" (did you mean {' or '.join(map(repr, near))}?)" if near else ""


@overload
def user_name(data, column: str) -> tuple[str, str]: ...
@overload
def user_name(data, column: None) -> tuple[str, str | None]: ...
def user_name(data, column: str | None) -> tuple[str, str | None]:
    """(kind, name) by which the user knows aligner's column `column` of `data` (an
    ImuData or MasterData): its `names` entry (a column map's column, a ULog field, a bag
    topic's field), else ("column", column) for a file in aligner's own layout."""
    names = getattr(data, "names", None) or {}
    if column in names:
        kind, name = names[column]
        return kind, name
    return "column", column


def said(data, column: str) -> str:
    """user_name as message text: "'acc3'" for a column, "field 'x.y'" for another kind."""
    kind, name = user_name(data, column)
    return repr(name) if kind == "column" else f"{kind} {name!r}"


class InputError(ValueError):
    """Bad input data, found before anything is computed from it.

    Attributes: path (str, the file or "<dict>"), column (str or None: a column, or the
    key, topic or field `kind` says), kind (one of KINDS), row (int or None,
    1-based data row; 0 = the header), line (int or None: the file's line number, header =
    line 1; None for in-memory input and a binary log's streams), detail (str, what is wrong), and for errors about
    two inputs other_path / other_row; t_s (float or None: the sample's time in a live
    stream, aligner.online, which has no lines: "t = 1.5 s" in the message; beside the
    sample of a binary log's stream: "sample 3000 (t = 12.004 s)"). str(err)
    names path, column and position, e.g.
    ``master.csv: column 'pitch_rad', line 17: value 1.92e+02 cannot be radians``.
    """

    def __init__(self, path: str, column: str | None, row: int | None, detail: str, *,
                 other_path: str | None = None, other_row: int | None = None, kind: str = "column",
                 t_s: float | None = None) -> None:
        if kind not in KINDS:
            raise ValueError(f"InputError kind must be one of {KINDS}, got {kind!r}")
        self.path = str(path)
        self.column = column
        self.kind = kind
        self.row = row
        self.line = None if (row is None or is_in_memory(self.path) or is_log_stream(self.path)) else row + 1
        self.detail = detail
        self.other_path = None if other_path is None else str(other_path)
        self.other_row = other_row
        #: the time of the sample, s, for a live stream (no lines): "t = 12.5 s" in the message
        self.t_s = None if t_s is None else float(t_s)
        super().__init__(self._message())

    def _message(self) -> str:
        parts = []
        if self.column is not None:
            parts.append(f"{self.kind} {self.column!r}")
        pos = where(self.path, self.row)
        if not pos and self.t_s is not None:
            pos = f"t = {self.t_s!r} s"
        elif pos.startswith("sample") and self.t_s is not None:
            pos += f" (t = {self.t_s:.6g} s)"
        if pos:
            parts.append(pos)
        head = self.path + (": " + ", ".join(parts) if parts else "")
        if self.other_path is not None:
            other = self.other_path
            opos = where(self.other_path, self.other_row)
            if opos:
                other += f" ({opos})"
            head += f" and {other}"
        return f"{head}: {self.detail}"

    @classmethod
    def about(cls, data, column: str | None, row: int | None, detail: str, **kw) -> "InputError":
        """An InputError on aligner's column `column` of `data` (ImuData / MasterData),
        naming the source and the user's name for it (user_name)."""
        kind, name = user_name(data, column)
        return cls(str(getattr(data, "source", "<memory>")), name, row, detail, kind=kind, **kw)

    def renamed(self, say) -> "InputError":
        """The same error with an option's keyword as the caller's user writes it
        (say: keyword -> name, e.g. "slave_imu" -> "--slave-imu"); other kinds unchanged."""
        if self.kind != "option" or self.column is None:
            return self
        out = InputError(self.path, say(self.column), self.row, self.detail, other_path=self.other_path,
                         other_row=self.other_row, kind=self.kind, t_s=self.t_s)
        out.line = self.line
        return out


class EstimationError(ValueError):
    """An estimator that broke down on data that passed the loaders (a numerical failure,
    a slave INS that ran away, no finite estimate). str(err) names the method, the
    files, what failed and the likely cause. Attributes: method, paths (tuple of str),
    detail, hint."""

    def __init__(self, method: str, paths, detail: str, hint: str) -> None:
        self.method = str(method)
        self.paths = tuple(str(p) for p in paths)
        self.detail = detail
        self.hint = hint
        super().__init__(f"{' and '.join(self.paths)}: the {self.method} method failed: {detail}; "
                         f"likely cause: {hint}")


class MisalignmentLimitError(ValueError):
    """Two attitudes further apart than aligner.misalignment's exact limit: not a small
    misalignment. Attributes: max_rad (the largest misalignment), limit_rad."""

    def __init__(self, max_rad: float, limit_rad: float) -> None:
        self.max_rad, self.limit_rad = float(max_rad), float(limit_rad)
        super().__init__(f"misalignment reaches {self.max_rad:.3f} rad (> {self.limit_rad} rad): not a small "
                         "misalignment; check the attitude inputs")


class InsRunawayError(ValueError):
    """The slave INS, integrated from the master's state without a restart, drifted away
    from the master until a check on it broke down: its misalignment beyond the
    small-angle limit, its latitude at a pole, or (ins.StrapdownDivergedError) the
    strapdown fixed point not converging. Which check sees a runaway first depends on
    the numerical path; aligner.estimators.breakdown gives every one the same message and remedy.
    Attributes: detail (what the check saw), check ("misalignment" | "pole" | "diverged", the C
    runtime's ALIGNER_ERR_DIVERGED), t0_s, t1_s
    (the stretch the INS ran open loop, s)."""

    def __init__(self, detail: str, check: str, t0_s: float, t1_s: float) -> None:
        self.detail, self.check, self.t0_s, self.t1_s = detail, check, float(t0_s), float(t1_s)
        super().__init__(detail)

    @classmethod
    def misalignment(cls, source: str, exc: MisalignmentLimitError, t0_s: float, t1_s: float):
        """The runaway a MisalignmentLimitError on the slave INS against the master means."""
        return cls(f"{source}: the slave INS's misalignment to the master reaches {exc.max_rad:.3f} rad "
                   f"(> {exc.limit_rad} rad) between t = {t0_s:g} and {t1_s:g} s", "misalignment", t0_s, t1_s)


class StrapdownDivergedError(RuntimeError):
    """The strapdown integrator's fixed point did not converge in a block (aligner.core.ins):
    a slave INS that ran away, or absurd inputs. A RuntimeError, as it always was;
    aligner.estimators.breakdown treats it as a runaway (InsRunawayError's message). Attributes:
    detail, t0_s (the integration's start), t1_s (the failed block's end), s; nan where
    not known."""

    def __init__(self, detail: str, t0_s: float = float("nan"), t1_s: float = float("nan")) -> None:
        self.detail, self.t0_s, self.t1_s = detail, float(t0_s), float(t1_s)
        super().__init__(detail)
