"""Shared by the aligner_stream tests: build the example program once, run it, and
compare what it accepts with what the Python loader accepts."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from aligner.core.errors import InputError
from aligner.io import csv_files as io

C_DIR = Path(__file__).resolve().parents[1] / "c"
#: aligner_stream's location in its messages: "path:line:"
LOCATION = re.compile(r"^(?P<path>.+?):(?P<line>\d+):", re.M)


def build(tmp_dir: Path) -> Path | None:
    """c/build's aligner_stream built into tmp_dir (strict flags, -O2), or None when make or
    gcc is missing."""
    if shutil.which("make") is None or shutil.which("gcc") is None:
        return None
    proc = subprocess.run(["make", "-C", str(C_DIR), f"BUILD={tmp_dir}", "CC=gcc", f"{tmp_dir}/aligner_stream"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return tmp_dir / "aligner_stream"


def stream(exe: Path, master, slave, *args, valgrind: bool = False) -> subprocess.CompletedProcess:
    cmd = [str(exe), *map(str, args), str(master), str(slave)]
    if valgrind:
        cmd = ["valgrind", "--error-exitcode=99", "--leak-check=full", "--errors-for-leak-kinds=all", "-q", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True)


def c_location(stderr: str) -> tuple[str, int] | None:
    m = LOCATION.search(stderr)
    return (m["path"], int(m["line"])) if m else None


def python_verdict(master, slave):
    """None if the Python loaders accept both files, else the InputError."""
    try:
        io.load_master(master)
        io.load_imu(slave)
    except InputError as exc:
        return exc
    return None


def series(stdout: str) -> np.ndarray:
    lines = stdout.strip().splitlines()
    return np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
